//! Joint-space controllers of `modrob::control` in closed loop with the emulator's physics plant
//! (`sim::plant`, built straight from the module chain, friction `β_v q̇ + β_c tanh(q̇/ε)` and
//! rotor inertia included), without the CAN bus: control at 1 kHz, torque held (zero-order hold)
//! over ten plant steps at 10 kHz. Module data = truth unless stated. Thesis §2.6.4, Figs.
//! 2.14, 2.16, 2.17; issue 6 item 6. Every figure is printed (`--nocapture`).

use modrob::control::trajectory::{table_b1, JointTrajectory};
use modrob::control::{
    CoulombSign, DecentralizedPid, FrictionGuess, IdGains, InverseDynamics, JointController, PassivityBased,
    PassivityBasedAfc, PbGains, PidDesign,
};
use modrob::model::catalog::load_assembly;
use modrob::model::synthesis::synthesize;
use modrob::model::{Model, MAX_DOF};
use sim::plant::{Plant, PlantOptions};

// The host's counting allocator, one copy for every no-allocation test.
#[path = "../../host/tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

const DT_CONTROL: f64 = 1e-3;
const PLANT_SUBSTEPS: usize = 10;
/// Above this ‖e‖ the run counts as unstable and is stopped.
const UNSTABLE_RAD: f64 = 0.5;

fn setup(name: &str) -> (Model, Plant) {
    let loaded = load_assembly(name, None).unwrap();
    let model = synthesize(&loaded.modules).unwrap().model;
    let chain: Vec<_> = loaded.modules.iter().map(|m| (m.data.clone(), m.connector)).collect();
    let plant = Plant::from_modules(&chain, PlantOptions::default()).unwrap();
    assert_eq!(plant.dof(), model.dof());
    (model, plant)
}

#[derive(Debug)]
struct Run {
    /// Largest ‖e‖ after 0.5 s, rad.
    max_err: f64,
    /// RMS ‖e‖ over the first and last third of the run, rad.
    rms_first: f64,
    rms_last: f64,
    /// Time at which ‖e‖ exceeded [`UNSTABLE_RAD`] and the run was stopped.
    unstable_at: Option<f64>,
    /// Control cycles with at least one saturated joint.
    saturated_cycles: usize,
}

/// Tracks `table_b1()` resized to the DOF, `repeats` times back to back (b1 is rest-to-rest at 0,
/// so the repetition is smooth).
fn run(plant: &mut Plant, c: &mut dyn JointController, repeats: usize) -> Run {
    let n = plant.dof();
    let traj = table_b1().resized(n);
    let period = traj.duration();
    let t_end = period * repeats as f64;
    let cycles = (t_end / DT_CONTROL).round() as usize;
    plant.set_state(&vec![0.0; n], &vec![0.0; n]);
    let mut tau = [0.0; MAX_DOF];
    let (mut max_err, mut sq_first, mut sq_last, mut n_first, mut n_last) = (0.0f64, 0.0, 0.0, 0usize, 0usize);
    let mut saturated_cycles = 0;
    let mut unstable_at = None;
    for k in 0..cycles {
        let t = k as f64 * DT_CONTROL;
        let s = traj.sample(t % period);
        let (q, qd) = (plant.q(), plant.qd());
        let e2: f64 = (0..n).map(|i| (s.derivs[0][i] - q[i]).powi(2)).sum();
        let e = e2.sqrt();
        if !e.is_finite() || e > UNSTABLE_RAD {
            unstable_at = Some(t);
            break;
        }
        if t >= 0.5 {
            max_err = max_err.max(e);
        }
        if t < t_end / 3.0 {
            sq_first += e2;
            n_first += 1;
        } else if t >= 2.0 * t_end / 3.0 {
            sq_last += e2;
            n_last += 1;
        }
        let mut saturated = 0;
        let allocated = allocations(|| saturated = c.step(q, qd, &s, DT_CONTROL, &mut tau));
        assert_eq!(allocated, 0, "a controller step allocated");
        if saturated > 0 {
            saturated_cycles += 1;
        }
        for _ in 0..PLANT_SUBSTEPS {
            plant.step(&tau[..n], DT_CONTROL / PLANT_SUBSTEPS as f64);
        }
    }
    let rms = |s: f64, n: usize| if n > 0 { (s / n as f64).sqrt() } else { f64::NAN };
    Run { max_err, rms_first: rms(sq_first, n_first), rms_last: rms(sq_last, n_last), unstable_at, saturated_cycles }
}

/// Largest factor between a measured figure and the threshold that guards it: a 3× regression fails.
const MARGIN: f64 = 3.0;

/// max ‖e‖ after 0.5 s on Tab. B.1, plant driven directly (no bus), ideal emulator (plant = records,
/// no encoder noise), measured 2026-12-17 with `cargo test -p modrob-tests --test control -- --nocapture`
/// (rad). The thesis's claim is 2e-3 rad; each threshold is `MARGIN ×` its figure.
const MEASURED_B1_MAX_ERR_RAD: [(&str, &str, f64); 6] = [
    ("lwa4p", "ID", 2.519e-4),
    ("lwa4p", "PB", 9.675e-5),
    ("lwa4p", "PBAFC", 9.374e-5),
    ("kit/VI", "ID", 2.895e-4),
    ("kit/VI", "PB", 8.168e-5),
    ("kit/VI", "PBAFC", 7.888e-5),
];

fn measured(name: &str, controller: &str) -> f64 {
    MEASURED_B1_MAX_ERR_RAD.iter().find(|(a, c, _)| *a == name && *c == controller).map(|f| f.2).unwrap()
}

#[test]
fn model_based_controllers_track_b1_within_2e_3_rad() {
    let mut probe = Vec::new();
    assert!(
        allocations(|| probe = std::hint::black_box(vec![1u8; 8])) > 0 && probe.len() == 8,
        "the allocation counter counts"
    );
    for name in ["lwa4p", "kit/VI"] {
        let (model, mut plant) = setup(name);
        let n = model.dof();
        let mut id = InverseDynamics::new(&model, IdGains::default());
        let mut pb = PassivityBased::new(&model, PbGains::default_for(n), FrictionGuess::Nominal);
        let mut afc = PassivityBasedAfc::new(&model, PbGains::default_for(n), FrictionGuess::Nominal);
        let cs: [(&str, &mut dyn JointController); 3] = [("ID", &mut id), ("PB", &mut pb), ("PBAFC", &mut afc)];
        for (cname, c) in cs {
            let r = run(&mut plant, c, 1);
            eprintln!("{name} {cname}: max_err_rad {:.3e} (saturated cycles {})", r.max_err, r.saturated_cycles);
            assert!(r.unstable_at.is_none(), "{name} {cname}: {r:?}");
            assert!(r.max_err <= 2e-3 && r.max_err <= MARGIN * measured(name, cname), "{name} {cname}: {r:?}");
        }
    }
}

/// Fig. 2.16: friction guess zero, roughly tuned K_r = Λ = 30 I, K_Δβ = I, b1 three times.
#[test]
fn adaptive_friction_compensation_reduces_the_error_over_repetitions() {
    let (model, mut plant) = setup("lwa4p");
    let n = model.dof();
    let gains = PbGains::scaled(n, 30.0, false);
    let mut afc = PassivityBasedAfc::new(&model, gains, FrictionGuess::Zero);
    let a = run(&mut plant, &mut afc, 3);
    let mut pb = PassivityBased::new(&model, gains, FrictionGuess::Zero);
    let p = run(&mut plant, &mut pb, 3);
    eprintln!(
        "lwa4p friction guess zero, b1 ×3: PBAFC err_first_third_rad {:.3e} err_last_third_rad {:.3e} (ratio {:.3}); \
         PB {:.3e} → {:.3e} (ratio {:.3}); β̂ after: {:?}",
        a.rms_first,
        a.rms_last,
        a.rms_last / a.rms_first,
        p.rms_first,
        p.rms_last,
        p.rms_last / p.rms_first,
        afc.beta()
    );
    assert!(a.unstable_at.is_none() && p.unstable_at.is_none());
    assert!(a.rms_last <= 0.5 * a.rms_first, "PBAFC: {a:?}");
    assert!(p.rms_last > 0.5 * p.rms_first, "PB: {p:?}");
}

/// Fig. 2.17: from the smallest (kit/I) to the largest (kit/VI) kit assembly, with no retuning
/// (ω_n = 50, ζ = 0.65 for both, as in the thesis's comparison), ID's error stays put while the
/// decentralized PID's grows ≥ 3× or the PID goes unstable (stopped at ‖e‖ > 0.5 rad).
#[test]
fn decentralized_pid_degrades_with_the_assembly_while_inverse_dynamics_does_not() {
    let mut results = Vec::new();
    for name in ["kit/I", "kit/VI"] {
        let (model, mut plant) = setup(name);
        let mut id = InverseDynamics::new(&model, IdGains { omega_n: 50.0, ..IdGains::default() });
        let ri = run(&mut plant, &mut id, 1);
        let mut pid = DecentralizedPid::new(&model, PidDesign::default());
        let rp = run(&mut plant, &mut pid, 1);
        eprintln!(
            "{name}: ID max_err_rad {:.3e}; PID max_err_rad {:.3e}{} (saturated cycles {})",
            ri.max_err,
            rp.max_err,
            rp.unstable_at.map(|t| format!(", UNSTABLE: stopped at t = {t:.3} s")).unwrap_or_default(),
            rp.saturated_cycles
        );
        assert!(ri.unstable_at.is_none(), "{name} ID: {ri:?}");
        results.push((ri, rp));
    }
    let (id_small, pid_small) = &results[0];
    let (id_large, pid_large) = &results[1];
    assert!(pid_small.unstable_at.is_none(), "PID on kit/I: {pid_small:?}");
    eprintln!(
        "growth kit/I → kit/VI: ID ×{:.2}, PID {}",
        id_large.max_err / id_small.max_err,
        if pid_large.unstable_at.is_some() {
            "unstable".to_string()
        } else {
            format!("×{:.2}", pid_large.max_err / pid_small.max_err)
        }
    );
    assert!(id_large.max_err <= 2.0 * id_small.max_err + 1e-4);
    assert!(pid_large.unstable_at.is_some() || pid_large.max_err >= 3.0 * pid_small.max_err);
}

/// Why [`CoulombSign::Reference`] is the default: with the thesis's literal sign(q̇) the sampled
/// Coulomb compensation switches on noise-level velocities at reversals.
#[test]
fn coulomb_sign_at_the_reference_beats_the_measured_sign() {
    let (model, mut plant) = setup("lwa4p");
    let mut lit = InverseDynamics::new(&model, IdGains::default()).with_coulomb_sign(CoulombSign::Measured);
    let m = run(&mut plant, &mut lit, 1);
    let mut rf = InverseDynamics::new(&model, IdGains::default());
    let r = run(&mut plant, &mut rf, 1);
    eprintln!("lwa4p ID max_err_rad: Coulomb sign(q̇) {:.3e}, sign(q̇_d) {:.3e}", m.max_err, r.max_err);
    assert!(m.unstable_at.is_none() && r.max_err < m.max_err);
}
