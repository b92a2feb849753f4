//! Tests of the plant. Closed forms are written out here; the random-chain properties compare the
//! ABA against the RNEA and the spatial recursions against isometry products.

use super::arms::{box_body, joint_unit, link_unit, lwa4p_like, module, point_mass};
use super::*;
use proptest::prelude::*;
use protocol::strategies::{angle, body, link_kin, part_kin};
use protocol::{Drive, Elasticity, JointType, LinkKinematics, PartKinematics};
use std::f64::consts::{FRAC_PI_2, PI};

const G: f64 = 9.81;

fn pk(a: f64, alpha: f64, p: f64, n: f64, delta: f64) -> PartKinematics<f64> {
    PartKinematics { a, alpha, p, n, delta }
}
fn zero() -> PartKinematics<f64> {
    pk(0.0, 0.0, 0.0, 0.0, 0.0)
}
fn frictionless(gear_ratio: f64, rotor_inertia: f64) -> Drive<f64> {
    Drive { gear_ratio, torque_constant: 0.1, rotor_inertia, viscous: 0.0, coulomb: 0.0 }
}
fn massless() -> RigidBody<f64> {
    RigidBody::default()
}

/// A revolute joint module whose axis is horizontal (`α^pl = π/2` turns z_in = up onto −y_world)
/// and whose distal part ends `reach` m out along the joint frame's x axis. At q the output origin is
/// at `reach·(cos q, 0, sin q)` in the world: q = 0 horizontal, q = −π/2 hanging down.
fn horizontal_joint(reach: f64, distal_body: RigidBody<f64>, drive: Drive<f64>) -> ModuleData<f64> {
    module(
        "hj",
        [joint_unit(
            JointType::Revolute,
            pk(0.0, FRAC_PI_2, 0.0, 0.0, 0.0),
            0.0,
            pk(reach, 0.0, 0.0, 0.0, 0.0),
            // A heavy proximal part: ground, must not change anything.
            box_body(10.0, [0.0, 0.0, 0.05], [0.1, 0.1, 0.1]),
            distal_body,
            drive,
            None,
        )],
    )
}

fn no_friction() -> PlantOptions {
    PlantOptions { friction: false, ..PlantOptions::default() }
}

/// Complete elliptic integral of the first kind K(k) by the arithmetic-geometric mean.
fn elliptic_k(k: f64) -> f64 {
    let (mut a, mut b) = (1.0, (1.0 - k * k).sqrt());
    for _ in 0..30 {
        let an = 0.5 * (a + b);
        b = (a * b).sqrt();
        a = an;
    }
    PI / (2.0 * a)
}

/// Times at which `x` crosses zero (linear interpolation between steps).
fn zero_crossings(samples: &[(f64, f64)]) -> Vec<f64> {
    samples
        .windows(2)
        .filter(|w| w[0].1 != 0.0 && w[0].1.signum() != w[1].1.signum())
        .map(|w| w[0].0 + (w[1].0 - w[0].0) * w[0].1 / (w[0].1 - w[1].1))
        .collect()
}

// ---- closed forms ------------------------------------------------------------------------------

#[test]
fn single_pendulum_from_one_joint_module_matches_elliptic_period() {
    let (l, phi0) = (0.5, 1.0);
    let m = horizontal_joint(l, point_mass(2.0, [0.0; 3]), frictionless(1.0, 0.0));
    let mut plant = Plant::from_modules(&[(m, 0)], no_friction()).unwrap();
    plant.set_state(&[-FRAC_PI_2 + phi0], &[0.0]);
    let dt = 1e-4;
    let mut samples = Vec::new();
    for _ in 0..40_000 {
        plant.step(&[0.0], dt);
        // Sample the speed: its zeros are the turning points, half a period apart.
        samples.push((plant.time(), plant.qd()[0]));
    }
    let z = zero_crossings(&samples);
    assert!(z.len() >= 5, "pendulum did not swing: {z:?}");
    let period = (z[4] - z[0]) / 2.0;
    let exact = 4.0 * (l / G).sqrt() * elliptic_k((phi0 / 2.0).sin());
    let small_angle = 2.0 * PI * (l / G).sqrt();
    assert!((period - exact).abs() / exact < 2e-4, "period {period}, exact {exact}, small-angle {small_angle}");
    // The amplitude matters (the test can tell a large-amplitude pendulum from a linear one).
    assert!((exact - small_angle) / small_angle > 0.05);
}

#[test]
fn static_torque_of_joint_then_heavy_link_module_equals_m_g_r() {
    let (m, r) = (8.0, 0.2);
    let joint = horizontal_joint(0.0, massless(), frictionless(100.0, 1e-5));
    let link = module(
        "heavy",
        [link_unit(
            LinkKinematics { a: 0.4, alpha: 0.0, p: 0.0, n: 0.0, delta_in: 0.0, delta_out: 0.0 },
            point_mass(m, [r, 0.0, 0.0]),
        )],
    );
    let chain = [(joint, 0), (link, 0)];
    let mut plant = Plant::from_modules(&chain, no_friction()).unwrap();
    for q in [-2.0, -0.7, 0.0, 0.3, 1.2] {
        let tau = plant.inverse_dynamics(&[q], &[0.0], &[0.0])[0];
        assert!((tau - m * G * r * q.cos()).abs() < 1e-10, "q {q}: τ {tau} vs {}", m * G * r * q.cos());
    }
    // Holding that torque keeps the arm still in simulation.
    let q0 = 0.3;
    plant.set_state(&[q0], &[0.0]);
    let hold = m * G * r * q0.cos();
    for _ in 0..10_000 {
        plant.step(&[hold], 1e-4);
    }
    assert!((plant.q()[0] - q0).abs() < 1e-9 && plant.qd()[0].abs() < 1e-9);
}

#[test]
fn payload_adds_its_weight_at_the_output_frame() {
    let (m, r, reach, mp, cp) = (3.0, 0.2, 0.4, 1.5, 0.1);
    let joint = horizontal_joint(0.0, massless(), frictionless(1.0, 0.0));
    let link = module(
        "link",
        [link_unit(
            LinkKinematics { a: reach, alpha: 0.0, p: 0.0, n: 0.0, delta_in: 0.0, delta_out: 0.0 },
            point_mass(m, [r, 0.0, 0.0]),
        )],
    );
    let chain = [(joint, 0), (link, 0)];
    let bare = Plant::from_modules(&chain, no_friction()).unwrap();
    let loaded =
        Plant::from_modules(&chain, PlantOptions { payload: Some(point_mass(mp, [cp, 0.0, 0.0])), ..no_friction() })
            .unwrap();
    for q in [-1.0, 0.0, 0.8] {
        let t0 = bare.inverse_dynamics(&[q], &[0.0], &[0.0])[0];
        let t1 = loaded.inverse_dynamics(&[q], &[0.0], &[0.0])[0];
        assert!((t1 - t0 - mp * G * (reach + cp) * q.cos()).abs() < 1e-10, "q {q}: Δτ {}", t1 - t0);
    }
    assert!((loaded.moving_mass() - bare.moving_mass() - mp).abs() < 1e-12);
}

#[test]
fn rotor_inertia_adds_gear_ratio_squared_times_rotor_inertia() {
    let (m, l, sigma, im, tau) = (2.0, 0.3, 120.0, 2e-5, 1.7);
    let opts = PlantOptions { gravity: Vector3::zeros(), ..no_friction() };
    let with = Plant::from_modules(
        &[(horizontal_joint(l, point_mass(m, [0.0; 3]), frictionless(sigma, im)), 0)],
        opts.clone(),
    );
    let without =
        Plant::from_modules(&[(horizontal_joint(l, point_mass(m, [0.0; 3]), frictionless(sigma, 0.0)), 0)], opts);
    let (mut with, mut without) = (with.unwrap(), without.unwrap());
    let mut qdd = [0.0];
    with.forward_dynamics(&[0.4], &[0.0], &[tau], &mut qdd);
    assert!((qdd[0] - tau / (m * l * l + sigma * sigma * im)).abs() < 1e-12, "q̈ {}", qdd[0]);
    without.forward_dynamics(&[0.4], &[0.0], &[tau], &mut qdd);
    assert!((qdd[0] - tau / (m * l * l)).abs() < 1e-12);
    // And the RNEA agrees: τ = (m l² + σ² I_m) q̈.
    assert!((with.inverse_dynamics(&[0.4], &[0.0], &[1.0])[0] - (m * l * l + sigma * sigma * im)).abs() < 1e-12);
}

/// Checks the placement of a part's inertia tensor (rotation of the output frame, the tensor-entry
/// sign convention of off-diagonals, Steiner) against the inertia about the joint axis worked out
/// from its definition: `I_axis = n̂ᵀ I_C n̂ + m d²`, with `n̂` the joint axis in the part's axes and
/// `d` the distance of its COM from the axis.
#[test]
fn distal_part_inertia_about_joint_axis_matches_hand_computation() {
    let (m, com, dims) = (2.0, [0.05, 0.02, -0.04], [0.1, 0.2, 0.3]);
    let (a, alpha, n, delta) = (0.3, 0.7, 0.1, 0.4);
    // Vertical joint; A^dl = T_x(a) R_x(α) T_z(n) R_z(δ).
    let unit = joint_unit(
        JointType::Revolute,
        zero(),
        0.0,
        pk(a, alpha, 0.0, n, delta),
        massless(),
        box_body(m, com, dims),
        frictionless(1.0, 0.0),
        None,
    );
    let mut plant =
        Plant::from_modules(&[(module("v", [unit]), 0)], PlantOptions { gravity: Vector3::zeros(), ..no_friction() })
            .unwrap();
    let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), alpha)
        * nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), delta);
    let origin = Vector3::new(a, 0.0, 0.0)
        + nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), alpha) * Vector3::new(0.0, 0.0, n);
    let com_j = origin + rot * Vector3::from(com);
    let axis_in_part = rot.inverse() * Vector3::z();
    let [x, y, z] = dims.map(|d| d * d);
    let i_c = Matrix3::from_diagonal(&Vector3::new(y + z, x + z, x + y)) * (m / 12.0);
    let i_axis = axis_in_part.dot(&(i_c * axis_in_part)) + m * (com_j.x * com_j.x + com_j.y * com_j.y);
    let mut qdd = [0.0];
    plant.forward_dynamics(&[0.7], &[0.0], &[1.0], &mut qdd);
    assert!((qdd[0] - 1.0 / i_axis).abs() < 1e-12, "q̈ {} vs {}", qdd[0], 1.0 / i_axis);
}

#[test]
fn prismatic_joint_under_gravity_accelerates_at_g_cos_angle() {
    for phi in [0.0, 0.5, 1.1, FRAC_PI_2, 2.5] {
        // α^pl = φ tilts the axis φ away from the upward vertical: z = (0, −sin φ, cos φ).
        let m = module(
            "slider",
            [joint_unit(
                JointType::Prismatic,
                pk(0.1, phi, 0.05, 0.02, 0.3),
                0.4,
                pk(0.05, 0.2, 0.0, 0.1, 0.0),
                massless(),
                box_body(1.3, [0.02, -0.01, 0.03], [0.1, 0.05, 0.05]),
                frictionless(1.0, 0.0),
                None,
            )],
        );
        let mut plant = Plant::from_modules(&[(m, 0)], no_friction()).unwrap();
        let mut qdd = [0.0];
        plant.forward_dynamics(&[0.0], &[0.0], &[0.0], &mut qdd);
        assert!((qdd[0] + G * phi.cos()).abs() < 1e-12, "φ {phi}: q̈ {}", qdd[0]);
        // Simulated: q(t) = −½ g cos φ t² (semi-implicit Euler: q_n = −a dt² n(n+1)/2).
        let (dt, n) = (1e-4, 5000);
        for _ in 0..n {
            plant.step(&[0.0], dt);
        }
        let nf = n as f64;
        assert!((plant.q()[0] + G * phi.cos() * dt * dt * nf * (nf + 1.0) / 2.0).abs() < 1e-9);
    }
}

#[test]
fn elastic_joint_oscillates_at_two_mass_frequency_and_conserves_energy() {
    let (m, l, sigma, im, k) = (2.0, 0.3, 100.0, 2e-5, 500.0);
    let unit = joint_unit(
        JointType::Revolute,
        pk(0.0, FRAC_PI_2, 0.0, 0.0, 0.0),
        0.0,
        pk(l, 0.0, 0.0, 0.0, 0.0),
        massless(),
        point_mass(m, [0.0; 3]),
        frictionless(sigma, im),
        Some(Elasticity { stiffness: k, link_damping: 0.0 }),
    );
    let opts = PlantOptions { gravity: Vector3::zeros(), ..no_friction() };
    let mut plant = Plant::from_modules(&[(module("ej", [unit]), 0)], opts).unwrap();
    assert!(plant.is_elastic(0));
    plant.set_state(&[0.0], &[0.0]);
    plant.set_motor_state(&[0.01], &[0.0]);
    let e0 = plant.energy();
    let (jm, il) = (sigma * sigma * im, m * l * l);
    let omega = (k * (1.0 / jm + 1.0 / il)).sqrt();
    let dt = 1e-5;
    let mut samples = Vec::new();
    let mut max_de: f64 = 0.0;
    for _ in 0..(5.0 * 2.0 * PI / omega / dt) as usize {
        plant.step(&[0.0], dt);
        samples.push((plant.time(), plant.theta()[0] - plant.q()[0]));
        max_de = max_de.max((plant.energy() - e0).abs());
    }
    let z = zero_crossings(&samples);
    let period = (z[4] - z[0]) / 2.0;
    let expected = 2.0 * PI / omega;
    assert!((period - expected).abs() / expected < 1e-3, "period {period}, expected {expected}");
    assert!(max_de / e0 < 1e-2, "energy error {}", max_de / e0);
}

#[test]
fn elastic_joint_at_rest_deflects_by_gravity_torque_over_stiffness() {
    let (m, l, k) = (2.0, 0.3, 2000.0);
    let unit = joint_unit(
        JointType::Revolute,
        pk(0.0, FRAC_PI_2, 0.0, 0.0, 0.0),
        0.0,
        pk(l, 0.0, 0.0, 0.0, 0.0),
        massless(),
        point_mass(m, [0.0; 3]),
        Drive { gear_ratio: 100.0, torque_constant: 0.1, rotor_inertia: 2e-5, viscous: 5.0, coulomb: 0.0 },
        Some(Elasticity { stiffness: k, link_damping: 2.0 }),
    );
    let mut plant = Plant::from_modules(&[(module("ej", [unit]), 0)], PlantOptions::default()).unwrap();
    // Motor held at θ = 0 by a stiff PD on the motor side: the link sags until K(θ − q) = m g l cos q.
    for _ in 0..100_000 {
        let u = -2000.0 * plant.theta()[0] - 50.0 * plant.theta_d()[0];
        plant.step(&[u], 1e-4);
    }
    let (q, th) = (plant.q()[0], plant.theta()[0]);
    assert!((k * (th - q) - m * G * l * q.cos()).abs() < 1e-6, "τ_e {} vs g {}", k * (th - q), m * G * l * q.cos());
    assert!(q < -1e-3, "the link must sag: q {q}");
}

#[test]
fn viscous_and_coulomb_friction_set_the_terminal_speed() {
    let d = Drive { gear_ratio: 1.0, torque_constant: 0.1, rotor_inertia: 0.0, viscous: 0.8, coulomb: 0.5 };
    let opts = PlantOptions { gravity: Vector3::zeros(), ..PlantOptions::default() };
    let mut plant = Plant::from_modules(&[(horizontal_joint(0.3, point_mass(1.0, [0.0; 3]), d), 0)], opts).unwrap();
    for _ in 0..50_000 {
        plant.step(&[2.1], 1e-4);
    }
    assert!((plant.qd()[0] - (2.1 - 0.5) / 0.8).abs() < 1e-6, "q̇ {}", plant.qd()[0]);
}

#[test]
fn mass_scale_errors_scale_the_static_torque() {
    let joint = horizontal_joint(0.0, massless(), frictionless(1.0, 0.0));
    let link =
        module("link", [link_unit(LinkKinematics { a: 0.4, ..Default::default() }, point_mass(4.0, [0.25, 0.0, 0.0]))]);
    let chain = [(joint, 0), (link, 0)];
    // Parts in order: joint proximal, joint distal, link body.
    assert_eq!(part_ids(&chain).len(), 3);
    let truth = Plant::from_modules(&chain, no_friction().with_mass_scales(&chain, &[1.0, 1.0, 1.1])).unwrap();
    let records = Plant::from_modules(&chain, no_friction()).unwrap();
    let t1 = truth.inverse_dynamics(&[0.2], &[0.0], &[0.0])[0];
    let t0 = records.inverse_dynamics(&[0.2], &[0.0], &[0.0])[0];
    assert!((t1 / t0 - 1.1).abs() < 1e-12);
}

#[test]
fn drive_truth_replaces_the_recorded_rotor_inertia_and_friction() {
    let (m, l, sigma, im) = (2.0, 0.3, 100.0, 1e-5);
    let d = Drive { gear_ratio: sigma, torque_constant: 0.1, rotor_inertia: im, viscous: 0.3, coulomb: 0.2 };
    let truth: DriveTruth =
        Arc::new(|_, d: &Drive<f64>| Drive { rotor_inertia: 3.0 * d.rotor_inertia, viscous: 0.9, ..*d });
    let opts = PlantOptions { gravity: Vector3::zeros(), drive_truth: Some(truth), ..PlantOptions::default() };
    let mut plant = Plant::from_modules(&[(horizontal_joint(l, point_mass(m, [0.0; 3]), d), 0)], opts).unwrap();
    let mut qdd = [0.0];
    plant.forward_dynamics(&[0.0], &[0.0], &[1.0], &mut qdd);
    assert!((qdd[0] - 1.0 / (m * l * l + 3.0 * sigma * sigma * im)).abs() < 1e-12);
    assert!((plant.friction_torque(0, 1.0) - (0.9 + 0.2 * (1.0f64 / 1e-3).tanh())).abs() < 1e-12);
}

#[test]
fn parts_before_the_first_joint_are_ground() {
    let base = module(
        "base",
        [link_unit(
            LinkKinematics { a: 0.3, n: 0.2, alpha: 0.7, ..Default::default() },
            point_mass(50.0, [0.1, 0.0, 0.0]),
        )],
    );
    let j = horizontal_joint(0.4, point_mass(1.0, [0.0; 3]), frictionless(1.0, 0.0));
    let plant = Plant::from_modules(&[(base, 0), (j, 0)], no_friction()).unwrap();
    assert!((plant.moving_mass() - 1.0).abs() < 1e-12);
}

#[test]
fn alternative_connector_moves_the_output_frame() {
    let mut link =
        module("y", [link_unit(LinkKinematics { a: 0.3, ..Default::default() }, point_mass(1.0, [0.1, 0.0, 0.0]))]);
    link.alt_outputs.push(LinkKinematics { n: 0.5, ..Default::default() }).unwrap();
    let j = horizontal_joint(0.0, massless(), frictionless(1.0, 0.0));
    let a = Plant::from_modules(&[(j.clone(), 0), (link.clone(), 0)], no_friction()).unwrap();
    let b = Plant::from_modules(&[(j.clone(), 0), (link.clone(), 1)], no_friction()).unwrap();
    // Connector 0: 0.3 m along the joint frame's x = world x at q = 0; connector 1: 0.5 m along the
    // joint frame's z = −y_world.
    assert!((a.output_pose(&[0.0]).translation.vector - Vector3::new(0.3, 0.0, 0.0)).norm() < 1e-12);
    assert!((b.output_pose(&[0.0]).translation.vector - Vector3::new(0.0, -0.5, 0.0)).norm() < 1e-12);
    assert_eq!(
        Plant::from_modules(&[(j, 0), (link, 2)], no_friction()).unwrap_err(),
        PlantError::MissingConnector { module: 1, requested: 2, available: 2 }
    );
}

#[test]
fn specialised_joint_transform_equals_general_composition() {
    let tree = Xform::from_pose(&Isometry3::from_parts(
        Translation3::new(0.1, -0.3, 0.2),
        UnitQuaternion::from_euler_angles(0.3, -0.8, 1.9),
    ));
    for kind in [JointType::Revolute, JointType::Prismatic] {
        let fast = joint_after_tree(kind, 0.77, &tree);
        let general = joint_xform(kind, 0.77).0.compose(&tree);
        assert!((fast.e - general.e).norm() < 1e-14 && (fast.r - general.r).norm() < 1e-14, "{kind:?}");
    }
}

#[test]
fn chain_without_joints_is_rejected() {
    let link = module("l", [link_unit(LinkKinematics::default(), point_mass(1.0, [0.0; 3]))]);
    assert_eq!(Plant::from_modules(&[(link, 0)], PlantOptions::default()).unwrap_err(), PlantError::NoJoints);
}

/// Semi-implicit Euler keeps the energy error small and first order in dt: for the LWA-4P-like arm
/// swinging freely under gravity from a fast start (E_kin(0) ≈ 3 J), measured max |ΔE| / E_kin(0) =
/// 2.9e-3 over 3 s at 10 kHz (5.3e-3 over 10 s; halving dt halves it). Bound set at 5e-3.
#[test]
fn energy_is_conserved_without_friction_and_torque() {
    let mut plant = Plant::from_modules(&lwa4p_like(), no_friction()).unwrap();
    plant.set_state(&[0.2, 0.5, -0.4, 0.9, 0.6, -0.3], &[1.0, -0.8, 1.2, 2.0, -1.5, 2.5]);
    let e0 = plant.energy();
    let mut k = plant.clone();
    k.gravity = Vector3::zeros();
    let kin0 = k.energy();
    let mut max_de: f64 = 0.0;
    for i in 0..30_000 {
        plant.step(&[0.0; 6], 1e-4);
        if i % 10 == 0 {
            max_de = max_de.max((plant.energy() - e0).abs());
        }
    }
    let rel = max_de / kin0;
    println!("relative energy error over 3 s: {rel:.3e} (E_kin(0) = {kin0:.3} J)");
    assert!(rel < 5e-3, "relative energy error {rel}");
    // The arm did move a lot (the test is not vacuous).
    assert!(plant.q().iter().zip([0.2, 0.5, -0.4, 0.9, 0.6, -0.3]).any(|(a, b)| (a - b).abs() > 0.5));
}

// ---- random chains -----------------------------------------------------------------------------

fn random_joint() -> impl Strategy<Value = Unit<f64>> {
    (proptest::bool::weighted(0.25), part_kin(), angle(), part_kin(), body(), body(), 0.0..3e-5f64).prop_map(
        |(pris, proximal, delta_j, distal, pb, db, im)| {
            // Rotor inertia > 0 keeps M(q) invertible even when everything behind a joint is massless.
            joint_unit(
                if pris { JointType::Prismatic } else { JointType::Revolute },
                proximal,
                delta_j,
                distal,
                pb,
                db,
                Drive { gear_ratio: 100.0, torque_constant: 0.1, rotor_inertia: 1e-6 + im, viscous: 1.0, coulomb: 0.5 },
                None,
            )
        },
    )
}
fn random_link() -> impl Strategy<Value = Unit<f64>> {
    (link_kin(), body()).prop_map(|(k, b)| link_unit(k, b))
}
/// 1–6 modules of 1–2 units each, at least one joint; the last unit of a module may be a
/// multi-connector link unit, and a random connector is chosen.
fn assembly() -> impl Strategy<Value = Vec<(ModuleData<f64>, usize)>> {
    let m = (
        proptest::collection::vec(prop_oneof![random_joint(), random_link()], 1..3),
        proptest::collection::vec(link_kin(), 0..3),
        0..3usize,
    )
        .prop_map(|(units, alts, c)| {
            let mut md = module("rand", units);
            if matches!(md.units.last(), Some(Unit::Link { .. })) {
                for k in alts {
                    md.alt_outputs.push(k).unwrap();
                }
            }
            let c = c % md.connector_count();
            (md, c)
        });
    (proptest::collection::vec(m, 1..7), random_joint()).prop_map(|(mut ms, j)| {
        if !ms.iter().any(|(m, _)| m.joint_count() > 0) {
            ms.push((module("j", [j]), 0));
        }
        ms
    })
}

fn vals(n: usize, seed: &[f64]) -> Vec<f64> {
    (0..n).map(|k| seed[k % seed.len()] * (1.0 + 0.37 * k as f64).sin().signum()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    /// The ABA inverts the RNEA: ABA(q, q̇, RNEA(q, q̇, q̈)) = q̈ for random chains of random modules.
    #[test]
    fn aba_inverts_rnea_for_random_module_chains(
        mods in assembly(),
        qs in proptest::collection::vec(-3.0..3.0f64, 1..8),
        qds in proptest::collection::vec(-2.0..2.0f64, 1..8),
        qdds in proptest::collection::vec(-5.0..5.0f64, 1..8),
        gz in -10.0..10.0f64,
    ) {
        let opts = PlantOptions { gravity: Vector3::new(1.0, -2.0, gz), ..PlantOptions::default() };
        let mut plant = Plant::from_modules(&mods, opts).unwrap();
        let n = plant.dof();
        let (q, qd, qdd) = (vals(n, &qs), vals(n, &qds), vals(n, &qdds));
        let tau = plant.inverse_dynamics(&q, &qd, &qdd);
        let mut out = vec![0.0; n];
        plant.forward_dynamics(&q, &qd, &tau, &mut out);
        for k in 0..n {
            prop_assert!((out[k] - qdd[k]).abs() < 1e-7 * (1.0 + tau.iter().map(|t| t.abs()).fold(0.0, f64::max)),
                "joint {k}: {} vs {}", out[k], qdd[k]);
        }
    }

    /// The RNEA's gravity torques equal the gradient of the potential energy computed from the
    /// isometry products of `body_poses` (an independent path through the kinematics), and the
    /// kinetic energy is ½ q̇ᵀ M q̇ with M from the RNEA.
    #[test]
    fn rnea_gravity_is_gradient_of_potential_and_energy_matches_mass_matrix(
        mods in assembly(),
        qs in proptest::collection::vec(-3.0..3.0f64, 1..8),
        qds in proptest::collection::vec(-2.0..2.0f64, 1..8),
    ) {
        let mut plant = Plant::from_modules(&mods, PlantOptions::default()).unwrap();
        let n = plant.dof();
        let q = vals(n, &qs);
        let qd = vals(n, &qds);
        let g = plant.inverse_dynamics(&q, &vec![0.0; n], &vec![0.0; n]);
        let potential = |p: &Plant, q: &[f64]| {
            let poses = p.body_poses(q);
            p.joints.iter().zip(&poses).map(|(j, pose)| -j.mass * p.gravity.dot(&(pose * nalgebra::Point3::from(j.com)).coords)).sum::<f64>()
        };
        let h = 1e-6;
        for k in 0..n {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[k] += h;
            qm[k] -= h;
            let grad = (potential(&plant, &qp) - potential(&plant, &qm)) / (2.0 * h);
            prop_assert!((grad - g[k]).abs() < 1e-5 * (1.0 + g[k].abs()), "joint {k}: ∂V/∂q {grad} vs g {}", g[k]);
        }
        // M q̇ = RNEA(q, 0, q̇) − g with gravity off.
        plant.gravity = Vector3::zeros();
        let mqd = plant.inverse_dynamics(&q, &vec![0.0; n], &qd);
        plant.set_state(&q, &qd);
        let ke = 0.5 * qd.iter().zip(&mqd).map(|(a, b)| a * b).sum::<f64>();
        prop_assert!((plant.energy() - ke).abs() < 1e-9 * (1.0 + ke));
    }
}

/// The input disturbance (thesis §3.6): bounded by its bound, one draw per millisecond of plant
/// time, the same draws for the same seed, and it moves the arm (a torque-free arm at rest in a
/// pose where gravity is balanced by nothing still differs from the undisturbed one).
#[test]
fn input_disturbance_is_bounded_redrawn_every_millisecond_and_seeded() {
    let chain = lwa4p_like();
    let opts = |d: Option<(f64, u64)>| PlantOptions { disturbance: d, friction: false, ..PlantOptions::default() };
    let draws = |seed: u64| {
        let mut p = Plant::from_modules(&chain, opts(Some((2.0, seed)))).unwrap();
        let n = p.dof();
        let mut seen: Vec<Vec<f64>> = vec![];
        for _ in 0..50 {
            p.step(&vec![0.0; n], 1e-4);
            let d = p.disturbance.as_ref().unwrap().d.clone();
            if seen.last() != Some(&d) {
                seen.push(d);
            }
        }
        (seen, p.q().to_vec())
    };
    let (a, qa) = draws(7);
    let (b, _) = draws(7);
    let (c, _) = draws(8);
    assert_eq!(a.len(), 5, "50 steps of 0.1 ms: one draw per ms");
    assert!(a.iter().flatten().all(|d| d.abs() <= 2.0) && a.iter().flatten().any(|d| d.abs() > 0.5));
    assert_eq!(a, b);
    assert_ne!(a, c);
    let mut quiet = Plant::from_modules(&chain, opts(None)).unwrap();
    let n = quiet.dof();
    for _ in 0..50 {
        quiet.step(&vec![0.0; n], 1e-4);
    }
    assert!(quiet.q().iter().zip(&qa).any(|(x, y)| (x - y).abs() > 1e-9), "the disturbance did not act");
}
