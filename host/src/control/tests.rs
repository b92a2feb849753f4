//! Tests of the joint-space controllers: closed loops against the host model, invariants.

use super::*;
use crate::control::trajectory::{table_b1, JointTrajectory};
use crate::dynamics::nea;
use crate::dynamics::{examples::planar2, forward_dynamics};

fn rest(n: usize, q: &[f64]) -> Sample {
    let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
    s.derivs[0][..n].copy_from_slice(q);
    s
}

/// Closed loop against the host model itself (plant = NEA forward dynamics, semi-implicit
/// Euler at 10 kHz, control at 1 kHz ZOH); returns the largest ‖e‖ after 0.5 s.
fn closed_loop(model: &Model, c: &mut dyn JointController, t_end: f64) -> f64 {
    let dm = DynModel::new(model);
    let n = dm.dof();
    let traj = table_b1().resized(n);
    let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    let mut tau = [0.0; MAX_DOF];
    let mut qdd = [0.0; MAX_DOF];
    let mut worst: f64 = 0.0;
    for k in 0..(t_end * 1000.0) as usize {
        let t = k as f64 * 1e-3;
        let s = traj.sample(t);
        c.step(&q, &qd, &s, 1e-3, &mut tau);
        let e: f64 = (0..n).map(|i| (s.derivs[0][i] - q[i]).powi(2)).sum::<f64>().sqrt();
        if t >= 0.5 {
            worst = worst.max(e);
        }
        for _ in 0..10 {
            forward_dynamics(&dm, &q[..n], &qd[..n], &tau[..n], &mut qdd[..n]).unwrap();
            for i in 0..n {
                qd[i] += 1e-4 * qdd[i];
                q[i] += 1e-4 * qd[i];
            }
        }
    }
    worst
}

/// Holds q_d = (0.3, −0.5) on planar2 under a constant unmodelled torque `d` on joint 1 for
/// 4 s; returns |e| at the end.
fn hold_against_disturbance(c: &mut dyn JointController, d: f64) -> f64 {
    let model = planar2();
    let dm = DynModel::new(&model);
    let s = rest(2, &[0.3, -0.5]);
    let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    q[..2].copy_from_slice(&[0.3, -0.5]);
    let (mut tau, mut qdd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    for _ in 0..4000 {
        c.step(&q, &qd, &s, 1e-3, &mut tau);
        tau[0] += d;
        for _ in 0..10 {
            forward_dynamics(&dm, &q[..2], &qd[..2], &tau[..2], &mut qdd[..2]).unwrap();
            for i in 0..2 {
                qd[i] += 1e-4 * qdd[i];
                q[i] += 1e-4 * qd[i];
            }
        }
    }
    ((0.3 - q[0]).powi(2) + (-0.5 - q[1]).powi(2)).sqrt()
}

#[test]
fn integral_action_rejects_a_constant_disturbance() {
    let model = planar2();
    let id0 = hold_against_disturbance(&mut InverseDynamics::new(&model, IdGains::default()), 20.0);
    let id_i =
        hold_against_disturbance(&mut InverseDynamics::new(&model, IdGains { ki: 5000.0, ..IdGains::default() }), 20.0);
    let mut g = PbGains::default_for(2);
    let pb0 = hold_against_disturbance(&mut PassivityBased::new(&model, g, FrictionGuess::Nominal), 20.0);
    g.ki = [200.0; MAX_DOF];
    let pb_i = hold_against_disturbance(&mut PassivityBased::new(&model, g, FrictionGuess::Nominal), 20.0);
    eprintln!(
        "20 N·m on joint 1 after 4 s: ID |e| {id0:.3e} → with K_I {id_i:.3e}; PB {pb0:.3e} → with K_I {pb_i:.3e} rad"
    );
    assert!(id0 > 1e-3 && pb0 > 1e-3, "the disturbance shows without integral action");
    assert!(id_i < 0.01 * id0 && pb_i < 0.01 * pb0);
}

#[test]
fn id_gains_use_omega_squared() {
    let c = InverseDynamics::new(&planar2(), IdGains::default());
    let (kp, kd, ki) = c.gains();
    assert!((kp - 35.0 * 35.0).abs() < 1e-12 && (kd - 2.0 * 0.65 * 35.0).abs() < 1e-12 && ki == 0.0);
}

#[test]
fn pb_weights_generalize_the_six_axis_rule() {
    let w: Vec<f64> = (0..6).map(|i| pb_axis_weight(i, 6)).collect();
    assert_eq!(w, [1.0, 1.0, 1.0, 1.0, 0.5, 0.5]);
    assert_eq!((0..7).map(|i| pb_axis_weight(i, 7)).collect::<Vec<_>>(), [1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5]);
    assert_eq!((0..2).map(|i| pb_axis_weight(i, 2)).collect::<Vec<_>>(), [1.0, 1.0]);
    let g = PbGains::default_for(6);
    assert_eq!(g.kr[4], 21.0);
    assert_eq!(g.lambda[0], 42.0);
}

#[test]
fn at_the_reference_model_based_laws_give_the_model_torque() {
    // With q = q_d, q̇ = q̇_d every feedback term vanishes: ID and PB both return NEA(q, q̇, q̈_d).
    let model = planar2();
    let dm = DynModel::new(&model);
    let mut s = rest(2, &[0.3, -0.7]);
    s.derivs[1][..2].copy_from_slice(&[0.4, -0.2]);
    s.derivs[2][..2].copy_from_slice(&[1.0, 2.0]);
    let mut want = [0.0; 2];
    nea(&dm, &s.derivs[0][..2], &s.derivs[1][..2], &s.derivs[2][..2], &mut want);
    let (q, qd) = (s.derivs[0], s.derivs[1]);
    let mut tau = [0.0; MAX_DOF];
    let mut id = InverseDynamics::new(&model, IdGains::default());
    id.step(&q, &qd, &s, 1e-3, &mut tau);
    assert!((tau[0] - want[0]).abs() < 1e-9 && (tau[1] - want[1]).abs() < 1e-9);
    let mut pb = PassivityBased::new(&model, PbGains::default_for(2), FrictionGuess::Nominal);
    pb.step(&q, &qd, &s, 1e-3, &mut tau);
    assert!((tau[0] - want[0]).abs() < 1e-9 && (tau[1] - want[1]).abs() < 1e-9);
    let mut afc = PassivityBasedAfc::new(&model, PbGains::default_for(2), FrictionGuess::Nominal);
    afc.step(&q, &qd, &s, 1e-3, &mut tau);
    assert!((tau[0] - want[0]).abs() < 1e-9 && (tau[1] - want[1]).abs() < 1e-9);
}

#[test]
fn saturation_clamps_at_module_limits_and_stops_integration() {
    let mut model = planar2();
    model.links[0].limits.torque_max = 1.0;
    let mut id = InverseDynamics::new(&model, IdGains { ki: 100.0, ..IdGains::default() });
    let s = rest(2, &[1.0, 0.0]);
    let mut tau = [0.0; MAX_DOF];
    let hit = id.step(&[0.0; MAX_DOF], &[0.0; MAX_DOF], &s, 1e-3, &mut tau);
    assert_eq!(hit, 1);
    assert_eq!(tau[0], 1.0);
    assert_eq!(id.int_e[0], 0.0, "a saturated joint does not integrate");
    assert!(id.int_e[1] == 0.0);
}

#[test]
fn afc_adapts_friction_in_the_direction_of_r() {
    // Joint lagging (r > 0) while moving forward: both estimates grow; moving backward with
    // r > 0: the Coulomb estimate shrinks (down to the projection at 0).
    let model = planar2();
    let mut c = PassivityBasedAfc::new(&model, PbGains::default_for(2), FrictionGuess::Zero);
    let mut s = rest(2, &[0.1, 0.0]);
    s.derivs[1][0] = 1.0;
    let mut tau = [0.0; MAX_DOF];
    let mut qd = [0.0; MAX_DOF];
    qd[0] = 0.5;
    c.step(&[0.0; MAX_DOF], &qd, &s, 1e-3, &mut tau);
    let b = c.beta()[0];
    // r = (1 − 0.5) + 42·0.1 = 4.7; β̂̇_v = 0.5·4.7, β̂̇_c = 4.7.
    assert!((b[0] - 1e-3 * 0.5 * 4.7).abs() < 1e-12 && (b[1] - 1e-3 * 4.7).abs() < 1e-12, "{b:?}");
    c.reset();
    assert_eq!(c.beta()[0], [0.0, 0.0]);
}

#[test]
fn pid_design_uses_only_actuator_data() {
    let mut model = planar2();
    model.links[0].drive.gear_ratio = 100.0;
    model.links[0].drive.rotor_inertia = 2e-5;
    let a = DecentralizedPid::new(&model, PidDesign::default());
    model.links[0].mass *= 10.0;
    let b = DecentralizedPid::new(&model, PidDesign::default());
    assert!((a.actuator_inertia()[0] - 0.2).abs() < 1e-12);
    assert_eq!(a.actuator_inertia(), b.actuator_inertia());
}

#[test]
fn model_based_controllers_track_b1_on_the_exact_model() {
    let model = planar2();
    let n = 2;
    let id = closed_loop(&model, &mut InverseDynamics::new(&model, IdGains::default()), 6.0);
    let pb =
        closed_loop(&model, &mut PassivityBased::new(&model, PbGains::default_for(n), FrictionGuess::Nominal), 6.0);
    let afc =
        closed_loop(&model, &mut PassivityBasedAfc::new(&model, PbGains::default_for(n), FrictionGuess::Nominal), 6.0);
    eprintln!("planar2 on its own model, b1 0–6 s: max ‖e‖ ID {id:.3e}, PB {pb:.3e}, PBAFC {afc:.3e} rad");
    assert!(id < 2e-3 && pb < 2e-3 && afc < 2e-3);
}
