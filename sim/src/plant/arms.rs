//! Hand-made module data for examples and tests of the plant: builders for one-unit joint and link
//! modules and a 6-axis arm shaped like a Schunk LWA 4P (Powerball-like axes, ≈ 0.35 m upper arm,
//! ≈ 0.3 m forearm, ≈ 17 kg moving mass). The numbers are plausible, not a datasheet; the host's
//! catalog is the place for the real `lwa4p` assembly.

use protocol::{
    Drive, Elasticity, Identity, Inertia, JointLimits, JointType, JointUnit, LinkKinematics, LinkUnit, ModuleData,
    PartKinematics, RigidBody, StopReaction, Unit,
};
use std::f64::consts::FRAC_PI_2;

/// Mass properties of a solid box of `dims` (m) with its centre at `com`, axes aligned with the
/// frame: inertia taken about the frame origin (Steiner), as [`RigidBody`] wants it.
pub fn box_body(mass: f64, com: [f64; 3], dims: [f64; 3]) -> RigidBody<f64> {
    let [x, y, z] = dims.map(|d| d * d);
    let [cx, cy, cz] = com;
    let m12 = mass / 12.0;
    RigidBody {
        mass,
        com,
        inertia: Inertia {
            xx: m12 * (y + z) + mass * (cy * cy + cz * cz),
            yy: m12 * (x + z) + mass * (cx * cx + cz * cz),
            zz: m12 * (x + y) + mass * (cx * cx + cy * cy),
            // Tensor entries are −products of inertia: −m·(−cx cy) … = −m cx cy.
            xy: -mass * cx * cy,
            xz: -mass * cx * cz,
            yz: -mass * cy * cz,
        },
    }
}

/// A point mass at `com`.
pub fn point_mass(mass: f64, com: [f64; 3]) -> RigidBody<f64> {
    box_body(mass, com, [0.0; 3])
}

fn limits() -> JointLimits<f64> {
    JointLimits { position_min: -3.1, position_max: 3.1, velocity_max: 2.0, torque_max: 200.0, current_max: 15.0 }
}

/// A module with the given units and a name.
pub fn module(name: &str, units: impl IntoIterator<Item = Unit<f64>>) -> ModuleData<f64> {
    let mut identity = Identity::default();
    let _ = identity.name.push_str(name);
    let mut m = ModuleData { identity, units: Default::default(), alt_outputs: Default::default() };
    for u in units {
        assert!(m.units.push(u).is_ok(), "at most MAX_UNITS units");
    }
    m
}

/// A single-axis joint unit.
#[allow(clippy::too_many_arguments)]
pub fn joint_unit(
    joint_type: JointType,
    proximal: PartKinematics<f64>,
    delta_j: f64,
    distal: PartKinematics<f64>,
    proximal_body: RigidBody<f64>,
    distal_body: RigidBody<f64>,
    drive: Drive<f64>,
    elastic: Option<Elasticity<f64>>,
) -> Unit<f64> {
    Unit::Joint {
        unit: JointUnit { joint_type, proximal, delta_j, distal, proximal_body, distal_body, drive },
        limits: limits(),
        elastic,
        bounds: None,
        stop: StopReaction::default(),
    }
}

/// A link unit.
pub fn link_unit(kinematics: LinkKinematics<f64>, body: RigidBody<f64>) -> Unit<f64> {
    Unit::Link { unit: LinkUnit { kinematics, body }, bounds: None }
}

fn pk(a: f64, alpha: f64, p: f64, n: f64, delta: f64) -> PartKinematics<f64> {
    PartKinematics { a, alpha, p, n, delta }
}

fn drive(gear_ratio: f64, rotor_inertia: f64, viscous: f64, coulomb: f64) -> Drive<f64> {
    Drive { gear_ratio, torque_constant: 0.1, rotor_inertia, viscous, coulomb }
}

/// A 6-axis arm shaped like a Schunk LWA 4P from eight hand-made modules (six joint modules, two
/// link modules), every module on connector 0. Axes: 1 vertical, 2 ∥ 3 horizontal (shoulder,
/// elbow), 4 along the forearm, 5 ⊥ 4, 6 along the flange.
pub fn lwa4p_like() -> Vec<(ModuleData<f64>, usize)> {
    let big = drive(161.0, 1.3e-5, 2.0, 1.5);
    let mid = drive(161.0, 8.0e-6, 1.2, 1.0);
    let small = drive(161.0, 5.0e-6, 0.6, 0.5);
    let z = pk(0.0, 0.0, 0.0, 0.0, 0.0);
    let mods = vec![
        // J1: vertical axis 0.1 m above the base flange; output 0.205 m up, z turned horizontal.
        module(
            "lwa-j1",
            [joint_unit(
                JointType::Revolute,
                pk(0.0, 0.0, 0.0, 0.1, 0.0),
                0.0,
                pk(0.0, -FRAC_PI_2, -0.105, 0.0, 0.0),
                box_body(2.0, [0.0, 0.0, 0.05], [0.12, 0.12, 0.1]),
                box_body(3.6, [0.0, 0.02, -0.01], [0.14, 0.12, 0.14]),
                big,
                None,
            )],
        ),
        // J2: shoulder, axis along the input z (horizontal).
        module(
            "lwa-j2",
            [joint_unit(
                JointType::Revolute,
                z,
                0.0,
                pk(0.0, 0.0, 0.0, 0.0, 0.0),
                box_body(0.4, [0.0, 0.0, -0.02], [0.1, 0.1, 0.04]),
                box_body(3.2, [0.03, 0.0, 0.0], [0.14, 0.12, 0.12]),
                big,
                None,
            )],
        ),
        // Upper arm: 0.35 m along x.
        module(
            "lwa-upper-arm",
            [link_unit(
                LinkKinematics { a: 0.35, alpha: 0.0, p: 0.0, n: 0.0, delta_in: 0.0, delta_out: 0.0 },
                box_body(1.6, [0.175, 0.0, 0.0], [0.3, 0.07, 0.07]),
            )],
        ),
        // J3: elbow, parallel to J2.
        module(
            "lwa-j3",
            [joint_unit(
                JointType::Revolute,
                z,
                0.0,
                z,
                box_body(0.3, [0.0, 0.0, -0.02], [0.09, 0.09, 0.04]),
                box_body(2.4, [0.02, 0.0, 0.0], [0.12, 0.1, 0.1]),
                mid,
                None,
            )],
        ),
        // Forearm: 0.305 m along x.
        module(
            "lwa-forearm",
            [link_unit(
                LinkKinematics { a: 0.305, alpha: 0.0, p: 0.0, n: 0.0, delta_in: 0.0, delta_out: 0.0 },
                box_body(1.2, [0.15, 0.0, 0.0], [0.26, 0.06, 0.06]),
            )],
        ),
        // J4: axis turned onto the forearm direction (x_in) by δ^pl = −π/2, α^pl = π/2.
        module(
            "lwa-j4",
            [joint_unit(
                JointType::Revolute,
                pk(0.0, FRAC_PI_2, 0.0, 0.02, -FRAC_PI_2),
                0.0,
                pk(0.0, -FRAC_PI_2, -0.1, 0.0, 0.0),
                box_body(0.3, [0.01, 0.0, 0.0], [0.04, 0.08, 0.08]),
                box_body(1.8, [0.0, 0.03, 0.0], [0.09, 0.1, 0.09]),
                mid,
                None,
            )],
        ),
        // J5: wrist pitch, ⊥ J4; output turned onto the flange axis, 0.1 m out.
        module(
            "lwa-j5",
            [joint_unit(
                JointType::Revolute,
                z,
                0.0,
                pk(0.0, FRAC_PI_2, 0.0, 0.1, 0.0),
                box_body(0.2, [0.0, 0.0, -0.01], [0.07, 0.07, 0.02]),
                box_body(1.1, [0.0, 0.0, -0.04], [0.08, 0.08, 0.09]),
                small,
                None,
            )],
        ),
        // J6: flange rotation.
        module(
            "lwa-j6",
            [joint_unit(
                JointType::Revolute,
                z,
                0.0,
                pk(0.0, 0.0, -0.03, 0.0, 0.0),
                box_body(0.1, [0.0, 0.0, -0.01], [0.06, 0.06, 0.02]),
                box_body(0.5, [0.0, 0.0, -0.015], [0.06, 0.06, 0.03]),
                small,
                None,
            )],
        ),
    ];
    mods.into_iter().map(|m| (m, 0)).collect()
}
