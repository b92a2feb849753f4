//! The reality gap (issue 11, item 4): a plant that differs from its module records the way a real
//! arm differs from CAD data. Each part's mass is off by up to ±[`RealityGap::mass`] (relative),
//! its centre of mass by up to ±[`RealityGap::com_m`] per axis, its inertia about the centre of
//! mass by up to ±[`RealityGap::inertia`] (one factor for the whole tensor, so that the body stays
//! physical), and each drive's viscous and Coulomb friction by up to ±[`RealityGap::friction`] and
//! its rotor inertia by up to ±[`RealityGap::inertia`]. Every factor is uniform in its range,
//! drawn from the seed and the part's place in the chain (module index, unit, part; joint index
//! for drives) only: a seed gives the same arm for every command and every run.
//!
//! The default ranges (±5 % mass, ±5 mm COM, ±10 % inertia, ±20 % friction) are those of the
//! issue and of typical CAD-versus-measured comparisons; [`crate::presets::control`] applies them
//! with seed 1.

use crate::plant::{PartId, PartKind, PlantOptions};
use protocol::{Drive, Inertia, RigidBody};
use std::sync::Arc;

/// Ranges and seed of the plant's deviation from the records (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RealityGap {
    pub seed: u64,
    /// Largest relative mass error.
    pub mass: f64,
    /// Largest centre-of-mass error per axis, m.
    pub com_m: f64,
    /// Largest relative error of the inertia about the centre of mass and of the rotor inertia.
    pub inertia: f64,
    /// Largest relative error of viscous and Coulomb friction.
    pub friction: f64,
}

impl RealityGap {
    /// The default ranges with `seed`.
    pub fn seeded(seed: u64) -> Self {
        RealityGap { seed, mass: 0.05, com_m: 0.005, inertia: 0.10, friction: 0.20 }
    }

    /// `plant` with this gap as its body and drive truth (replacing any it had).
    pub fn apply(self, mut plant: PlantOptions) -> PlantOptions {
        let g = self;
        plant.body_truth = Some(Arc::new(move |id, b| g.body(id, b)));
        plant.drive_truth = Some(Arc::new(move |k, d| g.drive(k, d)));
        plant
    }

    /// A uniform number in [−1, 1] for draw `i` of the item with key `key`.
    fn u(&self, key: u64, i: u64) -> f64 {
        let mut z = self.seed ^ key.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i.wrapping_mul(0xD1B5_4A32_D192_ED03);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// The true body of part `id` recorded as `b` (inertia about the frame origin).
    pub fn body(&self, id: PartId, b: &RigidBody<f64>) -> RigidBody<f64> {
        if b.mass <= 0.0 {
            return *b;
        }
        let kind = match id.kind {
            PartKind::Proximal => 0,
            PartKind::Distal => 1,
            PartKind::Link => 2,
        };
        let key = ((id.module as u64) << 20) | ((id.unit as u64) << 4) | kind;
        let about_com = steiner(&b.inertia, b.mass, &b.com, -1.0);
        let mass = b.mass * (1.0 + self.mass * self.u(key, 0));
        let com = [0, 1, 2].map(|a| b.com[a] + self.com_m * self.u(key, 1 + a as u64));
        let s = 1.0 + self.inertia * self.u(key, 4);
        let inertia = steiner(&about_com.map(&|v| v * s), mass, &com, 1.0);
        RigidBody { mass, com, inertia }
    }

    /// The true drive of joint `k` recorded as `d`.
    pub fn drive(&self, k: usize, d: &Drive<f64>) -> Drive<f64> {
        let key = 0xD000_0000 | k as u64;
        Drive {
            viscous: d.viscous * (1.0 + self.friction * self.u(key, 0)),
            coulomb: d.coulomb * (1.0 + self.friction * self.u(key, 1)),
            rotor_inertia: d.rotor_inertia * (1.0 + self.inertia * self.u(key, 2)),
            ..*d
        }
    }
}

/// The parallel-axis theorem on tensor entries: `I + sign · m (|c|² E − c cᵀ)` (sign −1 moves an
/// origin tensor to the centre of mass, +1 back).
fn steiner(i: &Inertia<f64>, m: f64, c: &[f64; 3], sign: f64) -> Inertia<f64> {
    let k = sign * m;
    Inertia {
        xx: i.xx + k * (c[1] * c[1] + c[2] * c[2]),
        yy: i.yy + k * (c[0] * c[0] + c[2] * c[2]),
        zz: i.zz + k * (c[0] * c[0] + c[1] * c[1]),
        xy: i.xy - k * c[0] * c[1],
        xz: i.xz - k * c[0] * c[2],
        yz: i.yz - k * c[1] * c[2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, SymmetricEigen};

    fn tensor(i: &Inertia<f64>) -> Matrix3<f64> {
        Matrix3::new(i.xx, i.xy, i.xz, i.xy, i.yy, i.yz, i.xz, i.yz, i.zz)
    }

    fn body() -> RigidBody<f64> {
        // A 2 kg box 0.1 × 0.2 × 0.3 m about its COM at (0.05, −0.02, 0.1), moved to the origin.
        let (m, c) = (2.0, [0.05, -0.02, 0.1]);
        let ic = Inertia {
            xx: m / 12.0 * (0.04 + 0.09),
            yy: m / 12.0 * (0.01 + 0.09),
            zz: m / 12.0 * (0.01 + 0.04),
            xy: 0.0,
            xz: 0.0,
            yz: 0.0,
        };
        RigidBody { mass: m, com: c, inertia: steiner(&ic, m, &c, 1.0) }
    }

    /// Every drawn part stays within its ranges and physical (about-COM tensor positive definite
    /// and a scaled copy of the recorded one); the same seed gives the same arm, another seed
    /// another one; the drives' friction and rotor inertia stay within theirs.
    #[test]
    fn parts_stay_within_their_ranges_and_physical() {
        let b = body();
        let g = RealityGap::seeded(7);
        let rec_c = tensor(&steiner(&b.inertia, b.mass, &b.com, -1.0));
        let mut masses = Vec::new();
        for module in 0..20 {
            for kind in [PartKind::Proximal, PartKind::Distal, PartKind::Link] {
                let id = PartId { module, unit: 0, kind };
                let t = g.body(id, &b);
                assert_eq!(t, g.body(id, &b), "deterministic");
                assert!((t.mass / b.mass - 1.0).abs() <= 0.05 + 1e-12);
                for a in 0..3 {
                    assert!((t.com[a] - b.com[a]).abs() <= 0.005 + 1e-12);
                }
                let tc = tensor(&steiner(&t.inertia, t.mass, &t.com, -1.0));
                let s = tc[(0, 0)] / rec_c[(0, 0)];
                assert!((s - 1.0).abs() <= 0.10 + 1e-9, "{s}");
                assert!((tc - rec_c * s).norm() < 1e-12 * rec_c.norm().max(1.0), "not a scaled copy");
                assert!(SymmetricEigen::new(tc).eigenvalues.min() > 0.0);
                masses.push(t.mass);
            }
        }
        // The draws cover the range (not all equal, both signs).
        assert!(masses.iter().any(|m| *m > b.mass * 1.02) && masses.iter().any(|m| *m < b.mass * 0.98));
        let other = RealityGap::seeded(8).body(PartId { module: 0, unit: 0, kind: PartKind::Link }, &b);
        assert_ne!(other, g.body(PartId { module: 0, unit: 0, kind: PartKind::Link }, &b));
        let d = Drive { gear_ratio: 100.0, torque_constant: 0.05, rotor_inertia: 1e-5, viscous: 4.0, coulomb: 2.0 };
        for k in 0..20 {
            let t = g.drive(k, &d);
            assert_eq!((t.gear_ratio, t.torque_constant), (d.gear_ratio, d.torque_constant));
            assert!((t.viscous / d.viscous - 1.0).abs() <= 0.2 + 1e-12);
            assert!((t.coulomb / d.coulomb - 1.0).abs() <= 0.2 + 1e-12);
            assert!((t.rotor_inertia / d.rotor_inertia - 1.0).abs() <= 0.1 + 1e-12);
        }
    }

    #[test]
    fn steiner_round_trips() {
        let b = body();
        let back = steiner(&steiner(&b.inertia, b.mass, &b.com, -1.0), b.mass, &b.com, 1.0);
        assert!((tensor(&back) - tensor(&b.inertia)).norm() < 1e-15);
    }
}
