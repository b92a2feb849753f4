//! Hand-written reference models for tests, benches and documentation (not synthesized from module
//! data): the two-link planar arm of thesis §3.5 (eqs. 3.41–3.43, Tab. 3.2), the 6-DOF arm of
//! Tab. 3.4, and a mixed prismatic/revolute arm.

use crate::interval::Interval;
use crate::model::{DhJoint, ExtDh, LinkBounds, LinkDynamics, Model};
use core::f64::consts::{FRAC_PI_2, PI};
use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use protocol::{Drive, JointLimits, JointType};

fn model(rows: &[(JointType, f64, f64, f64, f64)], links: Vec<LinkDynamics>, base: Isometry3<f64>) -> Model {
    let joints: Vec<DhJoint> =
        rows.iter().map(|&(joint_type, alpha, a, d, theta)| DhJoint { joint_type, a, alpha, d, theta }).collect();
    let ext_dh = joints.iter().map(|j| ExtDh { a: j.a, alpha: j.alpha, gamma: j.theta, p: 0.0, n: j.d }).collect();
    Model { joints, ext_dh, base, tool: Isometry3::identity(), links, bounds: None }
}

fn link(mass: f64, com: [f64; 3], inertia: Matrix3<f64>, drive: Drive<f64>) -> LinkDynamics {
    LinkDynamics { mass, com: Vector3::from(com), inertia, drive, elastic: None, limits: JointLimits::default() }
}

/// Inertia tensor from the Tab. 3.4 entries (off-diagonals listed as I_xy etc., the tensor holds
/// −I_xy), in 10⁻³ kg·m².
fn tensor_milli(ixx: f64, ixy: f64, ixz: f64, iyy: f64, iyz: f64, izz: f64) -> Matrix3<f64> {
    Matrix3::new(ixx, -ixy, -ixz, -ixy, iyy, -iyz, -ixz, -iyz, izz) * 1e-3
}

/// The two-link planar arm of §3.5 in the vertical plane, nominal Tab. 3.2 values: l₁ = l₂ = 1 m,
/// m₁ = 10 kg, m₂ = 5 kg, I₁ = I₂ = 10/12 kg·m² (about z at the COM), lc₁ = lc₂ = 0.5 m; no
/// friction, no rotors; bounds \[Δ\] of Tab. 3.2 on link 2 (m₂ ∈ [5, 10] kg, I₂ ∈ [10/12, 25/12]
/// kg·m², lc₂ ∈ [0.5, 0.525] m). The base turns DH z₀ horizontal and y₀ up, so with world gravity
/// (0, 0, −9.81) the closed form eqs. 3.41–3.43 holds with q₁ measured from the horizontal.
pub fn planar2() -> Model {
    let rows = [(JointType::Revolute, 0.0, 1.0, 0.0, 0.0), (JointType::Revolute, 0.0, 1.0, 0.0, 0.0)];
    let none = Drive { gear_ratio: 1.0, torque_constant: 1.0, ..Drive::default() };
    let inertia = |i: f64| Matrix3::from_diagonal(&Vector3::new(0.01, i, i));
    let links = vec![
        link(10.0, [0.5 - 1.0, 0.0, 0.0], inertia(10.0 / 12.0), none),
        link(5.0, [0.5 - 1.0, 0.0, 0.0], inertia(10.0 / 12.0), none),
    ];
    let base =
        Isometry3::from_parts(Default::default(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2));
    let mut mdl = model(&rows, links, base);
    let mut bounds: Vec<LinkBounds> = mdl.links.iter().map(point_bounds).collect();
    bounds[1].mass = Interval::new(5.0, 10.0);
    bounds[1].inertia[2][2] = Interval::new(10.0 / 12.0, 25.0 / 12.0);
    bounds[1].com[0] = Interval::new(0.5 - 1.0, 0.525 - 1.0);
    mdl.bounds = Some(bounds);
    mdl
}

/// The 6-DOF arm of Tab. 3.4 (Assembly III), with the interval bounds of its last link (payload
/// uncertainty); all other bounds are degenerate at the nominal values.
pub fn tab34() -> Model {
    let r = JointType::Revolute;
    let rows = [
        (r, -FRAC_PI_2, 0.0, 0.1013, 0.0),
        (r, PI, 0.35, 0.1013, -FRAC_PI_2),
        (r, -FRAC_PI_2, 0.0, 0.1013, -FRAC_PI_2),
        (r, FRAC_PI_2, 0.0, 0.3012, 0.0),
        (r, -FRAC_PI_2, 0.0, 0.0, 0.0),
        (r, 0.0, 0.0, 0.155, 0.0),
    ];
    let m = [3.9, 1.62, 3.9, 1.0, 1.8, 1.5];
    let c = [
        [0.0, 0.018, 0.019],
        [-0.175, 0.0, -0.013],
        [0.0, 0.018, 0.019],
        [0.0, -0.129, -0.048],
        [0.0, 0.012, 0.012],
        [0.0, 0.0, -0.042],
    ];
    let i = [
        tensor_milli(15.3, 0.0, 0.0, 11.6, -5.8, 9.7),
        tensor_milli(16.8, 0.0, 0.0, 24.4, 0.0, 24.7),
        tensor_milli(15.3, 0.0, 0.0, 11.6, -5.8, 9.7),
        tensor_milli(6.6, 0.0, 0.0, 1.6, 1.8, 5.9),
        tensor_milli(5.4, 0.0, 0.0, 4.1, -1.4, 2.9),
        tensor_milli(1.9, 0.0, 0.0, 1.8, 0.0, 0.63),
    ];
    let bv = [15.68, 13.91, 17.89, 13.63, 4.45, 4.67];
    let bc = [7.14, 5.1, 6.84, 6.91, 2.12, 2.33];
    let im = [5.23e-5, 5.23e-5, 5.23e-5, 5.23e-5, 1.7e-5, 1.7e-5];
    let sr = [160.0, 160.0, 160.0, 160.0, 100.0, 100.0];
    let sm = [0.0429, 0.0429, 0.0429, 0.0429, 0.1, 0.1];
    let links: Vec<LinkDynamics> = (0..6)
        .map(|k| {
            let drive = Drive {
                gear_ratio: sr[k],
                torque_constant: sm[k],
                rotor_inertia: im[k],
                viscous: bv[k],
                coulomb: bc[k],
            };
            link(m[k], c[k], i[k], drive)
        })
        .collect();
    let mut bounds: Vec<LinkBounds> = links.iter().map(point_bounds).collect();
    let b6 = &mut bounds[5];
    b6.mass = Interval::new(1.5, 3.0);
    b6.com[2] = Interval::new(-0.042, 0.042);
    b6.inertia[0][0] = Interval::new(1.9e-3, 3.8e-3);
    b6.inertia[1][1] = Interval::new(1.8e-3, 3.6e-3);
    b6.inertia[2][2] = Interval::new(0.63e-3, 1.26e-3);
    let mut mdl = model(&rows, links, Isometry3::identity());
    mdl.bounds = Some(bounds);
    mdl
}

/// Degenerate bounds at the nominal parameters of `l`.
pub fn point_bounds(l: &LinkDynamics) -> LinkBounds {
    let p = Interval::point;
    let mut inertia = [[p(0.0); 3]; 3];
    for (r, row) in inertia.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = p(l.inertia[(r, c)]);
        }
    }
    LinkBounds {
        mass: p(l.mass),
        com: [p(l.com.x), p(l.com.y), p(l.com.z)],
        inertia,
        viscous: p(l.drive.viscous),
        coulomb: p(l.drive.coulomb),
        rotor_inertia: p(l.drive.rotor_inertia),
    }
}

/// A 4-DOF P-R-P-R arm with full inertia tensors, friction and rotors, for exercising the
/// prismatic branches (Alg. 2 lines 15–18, Alg. 3 lines 16–21).
pub fn prismatic4() -> Model {
    let (p, r) = (JointType::Prismatic, JointType::Revolute);
    let rows = [
        (p, -FRAC_PI_2, 0.05, 0.3, 0.2),
        (r, FRAC_PI_2, 0.25, 0.02, 0.3),
        (p, -FRAC_PI_2, 0.0, 0.1, -0.4),
        (r, 0.7, 0.1, 0.05, 0.0),
    ];
    let drive =
        |s: f64| Drive { gear_ratio: s, torque_constant: 0.05, rotor_inertia: 2e-5, viscous: 3.0, coulomb: 1.5 };
    let links = vec![
        link(4.0, [0.02, -0.05, 0.1], tensor_milli(40.0, 2.0, -1.0, 35.0, 3.0, 20.0), drive(300.0)),
        link(2.5, [-0.1, 0.03, 0.02], tensor_milli(20.0, -1.0, 0.5, 25.0, 1.0, 15.0), drive(120.0)),
        link(1.5, [0.01, 0.02, -0.08], tensor_milli(12.0, 0.5, 1.0, 10.0, -0.8, 6.0), drive(200.0)),
        link(0.8, [0.03, -0.01, 0.04], tensor_milli(4.0, 0.2, -0.1, 5.0, 0.3, 3.0), drive(80.0)),
    ];
    let base =
        Isometry3::from_parts(Vector3::new(0.1, -0.2, 0.3).into(), UnitQuaternion::from_euler_angles(0.2, -0.3, 0.5));
    let mut mdl = model(&rows, links, base);
    mdl.bounds = Some(mdl.links.iter().map(point_bounds).collect());
    mdl
}

/// Number of states in [`bench_states`].
pub const BENCH_STATES: usize = 64;

/// The ring of [`BENCH_STATES`] varied states the benches cycle through (`modrob bench` and
/// host/benches/dynamics.rs), deterministic (xorshift64 from a fixed seed), for an `n`-joint arm:
/// entry `[k][i]` of a state holds, for k = 0..6, q (±3 rad), q̇ (±2 rad/s), q̇_a (±2 rad/s), q̈
/// (±5 rad/s²), q⁽³⁾ (±10 rad/s³) and q⁽⁴⁾ (±20 rad/s⁴) of joint i (m for prismatic ones),
/// uniform in those ranges; entries i ≥ n are 0.
pub fn bench_states(n: usize) -> Vec<[[f64; crate::model::MAX_DOF]; 6]> {
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..BENCH_STATES)
        .map(|_| {
            let mut s = [[0.0; crate::model::MAX_DOF]; 6];
            for (k, scale) in [3.0, 2.0, 2.0, 5.0, 10.0, 20.0].iter().enumerate() {
                for x in s[k].iter_mut().take(n) {
                    *x = scale * next();
                }
            }
            s
        })
        .collect()
}
