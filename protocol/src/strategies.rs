//! Proptest strategies for random module data, shared by the tests of every crate that builds
//! assemblies (host synthesis, emulator plant). Enabled by the `proptest` feature; never part of a
//! firmware build.
//!
//! Values are biased towards the special cases that matter for Alg. 1: angles of 0, ±π/2 and π and
//! zero lengths make consecutive axes exactly parallel, intersecting or overlapping.

use crate::module_data::{Inertia, LinkKinematics, PartKinematics, RigidBody};
use core::f64::consts::{FRAC_PI_2, PI};
use proptest::prelude::*;

/// An angle, rad: 0, π/2, −π/2, π or uniform in (−π, π).
pub fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(FRAC_PI_2), Just(-FRAC_PI_2), Just(PI), -PI..PI]
}

/// A length, m: 0 with probability 2/3, else uniform in (−0.4, 0.4).
pub fn length() -> impl Strategy<Value = f64> {
    prop_oneof![2 => Just(0.0), 1 => -0.4..0.4f64]
}

/// Proximal/distal part kinematics.
pub fn part_kin() -> impl Strategy<Value = PartKinematics<f64>> {
    (length(), angle(), length(), length(), angle()).prop_map(|(a, alpha, p, n, delta)| PartKinematics {
        a,
        alpha,
        p,
        n,
        delta,
    })
}

/// Link-unit kinematics.
pub fn link_kin() -> impl Strategy<Value = LinkKinematics<f64>> {
    (length(), angle(), length(), length(), angle(), angle())
        .prop_map(|(a, alpha, p, n, delta_in, delta_out)| LinkKinematics { a, alpha, p, n, delta_in, delta_out })
}

/// A physically valid body: a solid box (mass 0–5 kg, sides 0.01–0.3 m) rotated by random
/// roll-pitch-yaw angles, its COM anywhere within 0.3 m, inertia about the frame origin.
pub fn body() -> impl Strategy<Value = RigidBody<f64>> {
    (
        0.0..5.0f64,
        proptest::array::uniform3(-0.3..0.3f64),
        proptest::array::uniform3(0.01..0.3f64),
        proptest::array::uniform3(-PI..PI),
    )
        .prop_map(|(mass, com, dims, rpy)| {
            let [x, y, z] = dims.map(|d| d * d);
            let principal = [(y + z) * mass / 12.0, (x + z) * mass / 12.0, (x + y) * mass / 12.0];
            let r = rotation_rpy(rpy);
            let c = com;
            let c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
            // I_o = R diag(principal) Rᵀ + m (|c|² 1 − c cᵀ).
            let entry = |i: usize, j: usize| {
                let rot: f64 = (0..3).map(|k| r[i][k] * principal[k] * r[j][k]).sum();
                let steiner = if i == j { c2 } else { 0.0 } - c[i] * c[j];
                rot + mass * steiner
            };
            RigidBody {
                mass,
                com,
                inertia: Inertia {
                    xx: entry(0, 0),
                    yy: entry(1, 1),
                    zz: entry(2, 2),
                    xy: entry(0, 1),
                    xz: entry(0, 2),
                    yz: entry(1, 2),
                },
            }
        })
}

/// `R_z(yaw) R_y(pitch) R_x(roll)`, row-major.
fn rotation_rpy([roll, pitch, yaw]: [f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = (libm::sin(roll), libm::cos(roll));
    let (sp, cp) = (libm::sin(pitch), libm::cos(pitch));
    let (sy, cy) = (libm::sin(yaw), libm::cos(yaw));
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}
