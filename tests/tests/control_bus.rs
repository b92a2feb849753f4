//! The controllers of `modrob::control` run by `modrob::coordinator::run::run` over the emulated CAN FD bus
//! (discovery → synthesis → enable → approach → cyclic control at 1 kHz → safe stop), against the
//! emulator's physics plant (`sim::plant`). Module data = truth unless stated. Issue 6 item 6;
//! thesis §2.6.4, Figs. 2.14, 2.16, 2.17, 2.19–2.21. The same expectations without the bus are in
//! `control.rs`. Every figure is printed with the wall time of the run (`--nocapture`).

use modrob::control::factory::ControllerKind;
use modrob::control::gains::{Gains, PbGainsFile};
use modrob::control::trajectory::spec::{TaskSpec, TrajectorySpec};
use modrob::control::trajectory::{table_b1, JointTrajectory};
use modrob::control::FrictionGuess;
use modrob::coordinator::bus::emulate;
use modrob::coordinator::link::Link;
use modrob::coordinator::run::{run, Hooks, RunReport, RunSpec};
use modrob::model::catalog::load_assembly;
use protocol::{Inertia, RigidBody};
use sim::emulator::EmulatorOptions;
use std::time::Instant;

/// Tab. B.1 on `assembly` (the built-in `b1`), after checking that its peak joint speed stays
/// below the records' `velocity_max` (the modules quick-stop a joint faster than that; Tab. B.1
/// peaks at 1.28 rad/s on joint 2 at t ≈ 13 s, and the catalogs' limit is 1.5 rad/s).
fn b1_within_limits(assembly: &str) -> TrajectorySpec {
    let modules = load_assembly(assembly, None).unwrap().modules;
    let model = modrob::model::synthesis::synthesize(&modules).unwrap().model;
    let n = model.dof();
    let b1 = table_b1().resized(n);
    let mut ratio = 0.0f64;
    for k in 0..=(b1.duration() * 1000.0) as usize {
        let s = b1.sample(k as f64 * 1e-3);
        for j in 0..n {
            ratio = ratio.max(s.derivs[1][j].abs() / model.links[j].limits.velocity_max);
        }
    }
    eprintln!("{assembly}: Tab. B.1 peak speed {ratio:.3} × velocity_max");
    assert!(ratio < 0.95, "{assembly}: Tab. B.1 reaches {ratio:.3} × velocity_max");
    TrajectorySpec::Table(1)
}

/// The realistic emulator ([`sim::presets::control`]: reality gap, encoder noise, differenced
/// velocities) with `payload` at the tool, unknown to the controller.
fn options(payload: Option<RigidBody<f64>>) -> EmulatorOptions {
    let mut o = sim::presets::control(1000.0, true);
    o.plant.payload = payload;
    o
}

/// Runs `spec` on the emulated `assembly` and prints the report's figures.
fn run_on(assembly: &str, spec: &RunSpec, payload: Option<RigidBody<f64>>, label: &str) -> RunReport {
    let modules = load_assembly(assembly, None).unwrap().modules;
    let mut link = Link::new(emulate(&modules, options(payload)).unwrap(), 100);
    let wall = Instant::now();
    let r = run(&mut link, spec, &mut Hooks::default()).unwrap_or_else(|e| panic!("{assembly} {label}: {e}"));
    eprintln!(
        "{assembly} {label}: {} DOF, {:.2} s tracked: max_err_rad {:.3e}, rms_err_rad {:.3e}{}{}{}{}, deadline misses {}, frames lost {}, saturated cycles {}, bus load {:.3} (wall {:.1} s)",
        r.dof,
        r.duration_s,
        r.max_err_rad,
        r.rms_err_rad,
        r.err_first_third_rad.zip(r.err_last_third_rad).map(|(a, b)| format!(", thirds {a:.3e} → {b:.3e} (ratio {:.3})", b / a)).unwrap_or_default(),
        r.ik_pos_err_m.map(|e| format!(", ik_pos_err_m {e:.3e}")).unwrap_or_default(),
        r.ik_ori_err_rad.map(|e| format!(", ik_ori_err_rad {e:.3e}")).unwrap_or_default(),
        r.task_pos_err_m.map(|e| format!(", task_pos_err_m {e:.3e}")).unwrap_or_default()
            + &r.unstable_at_s.map(|t| format!(", UNSTABLE at t = {t:.3} s")).unwrap_or_default(),
        r.deadline_misses,
        r.frames_lost,
        r.saturated_cycles,
        r.bus_load.unwrap_or(f64::NAN),
        wall.elapsed().as_secs_f64()
    );
    r
}

fn joint_spec(assembly: &str, controller: ControllerKind) -> RunSpec {
    RunSpec { controller, trajectory: b1_within_limits(assembly), ..RunSpec::default() }
}

/// Largest factor between a measured figure and the threshold that guards it: a 3× regression fails.
const MARGIN: f64 = 3.0;

/// max ‖e‖ after 0.5 s on the whole of Tab. B.1 over the emulated FD bus at 1 kHz, realistic
/// emulator (reality gap seed 1, encoder noise 0.5 counts, differenced velocities), measured
/// 2026-12-17 with `cargo test -p modrob-tests --test control_bus -- --nocapture` (rad). On the
/// ideal emulator (plant = records) the same runs gave 2.992e-4, 1.955e-4, 1.861e-4, 3.323e-4,
/// 1.858e-4, 1.737e-4: the thesis's 2e-3 rad holds there; on the realistic arm none meets it
/// (PBAFC comes closest, 2.5e-3 on kit/VI), and ID, which cancels the model exactly, suffers most
/// from the model's errors.
const MEASURED_B1_BUS_MAX_ERR_RAD: [(&str, &str, f64); 6] = [
    ("lwa4p", "id", 6.043e-3),
    ("lwa4p", "pb", 3.292e-3),
    ("lwa4p", "pbafc", 2.822e-3),
    ("kit/VI", "id", 5.259e-3),
    ("kit/VI", "pb", 2.690e-3),
    ("kit/VI", "pbafc", 2.486e-3),
];

/// The whiteboard task's largest tool position error, same conditions (m): lwa4p, kit/VI.
/// (Ideal emulator: 2.085e-4, 2.142e-4.)
const MEASURED_WHITEBOARD_TASK_POS_ERR_M: [(&str, f64); 2] = [("lwa4p", 7.128e-4), ("kit/VI", 1.044e-3)];

/// ID, PB and PBAFC (default gains, nominal friction) track the whole of Tab. B.1 (18 s,
/// [`b1_within_limits`]) on the realistic lwa4p (6 DOF) and kit/VI (7 DOF), over the bus, within
/// 3× of the measured figures ([`MEASURED_B1_BUS_MAX_ERR_RAD`], which says where the thesis's
/// 2e-3 rad holds).
#[test]
fn model_based_controllers_track_b1_on_the_realistic_arm_over_the_bus() {
    let mut runs = Vec::new();
    for name in ["lwa4p", "kit/VI"] {
        for c in [ControllerKind::Id, ControllerKind::Pb, ControllerKind::Pbafc] {
            runs.push((name, c, run_on(name, &joint_spec(name, c), None, c.name())));
        }
    }
    for (name, c, r) in runs {
        assert!(r.unstable_at_s.is_none(), "{name} {}: {r:?}", c.name());
        let figure = MEASURED_B1_BUS_MAX_ERR_RAD.iter().find(|f| f.0 == name && f.1 == c.name()).unwrap().2;
        assert!(r.max_err_rad <= MARGIN * figure, "{name} {}: {r:?}", c.name());
        // kit/VI: one feedback frame late in every run, outside the tracked cycles (the
        // telemetry of the tracked cycles flags none; enable or safe stop).
        assert!(r.deadline_misses <= 1, "{name} {}: {r:?}", c.name());
    }
}

/// Fig. 2.17 over the bus: from the smallest (kit/I) to the largest (kit/VI) kit assembly with the
/// same gains (ω_n = 50 rad/s, ζ = 0.65 for both), ID's error grows at most 2× + 1e-4 rad, the
/// decentralized PID's ≥ 3× or the PID goes unstable.
#[test]
fn decentralized_pid_degrades_with_the_assembly_over_the_bus_while_inverse_dynamics_does_not() {
    let mut gains = Gains::default();
    gains.id.omega_n = Some(50.0);
    gains.pid.omega_n = Some(50.0);
    let mut results = Vec::new();
    for name in ["kit/I", "kit/VI"] {
        let ri =
            run_on(name, &RunSpec { gains: gains.clone(), ..joint_spec(name, ControllerKind::Id) }, None, "id ω_n 50");
        let rp = run_on(
            name,
            &RunSpec { gains: gains.clone(), ..joint_spec(name, ControllerKind::Pid) },
            None,
            "pid ω_n 50",
        );
        assert!(ri.unstable_at_s.is_none(), "{name} ID: {ri:?}");
        results.push((ri, rp));
    }
    let (id_small, pid_small) = &results[0];
    let (id_large, pid_large) = &results[1];
    assert!(pid_small.unstable_at_s.is_none(), "PID on kit/I: {pid_small:?}");
    eprintln!(
        "growth kit/I → kit/VI: ID ×{:.2}, PID {}",
        id_large.max_err_rad / id_small.max_err_rad,
        if pid_large.unstable_at_s.is_some() {
            "unstable".to_string()
        } else {
            format!("×{:.2}", pid_large.max_err_rad / pid_small.max_err_rad)
        }
    );
    assert!(id_large.max_err_rad <= 2.0 * id_small.max_err_rad + 1e-4);
    assert!(pid_large.unstable_at_s.is_some() || pid_large.max_err_rad >= 3.0 * pid_small.max_err_rad);
}

/// Fig. 2.16 over the bus: friction guess zero, K_r = Λ = 30 I, K_Δβ = I, Tab. B.1 three times:
/// PBAFC's last-third RMS error is at most half its first-third one; plain PB's is not.
#[test]
fn adaptive_friction_compensation_reduces_the_error_over_repetitions_over_the_bus() {
    let gains = Gains { pb: PbGainsFile { k: Some(30.0), weighted: Some(false) }, ..Gains::default() };
    let spec =
        |c| RunSpec { gains: gains.clone(), friction_guess: FrictionGuess::Zero, repeat: 3, ..joint_spec("lwa4p", c) };
    let a = run_on("lwa4p", &spec(ControllerKind::Pbafc), None, "pbafc β̂(0) = 0, k 30, b1 ×3");
    assert!(a.unstable_at_s.is_none(), "{a:?}");
    let (a1, a3) = (a.err_first_third_rad.unwrap(), a.err_last_third_rad.unwrap());
    // The report gives the thirds for PBAFC only; the same split of plain PB's run is not in the
    // report, so PB's is measured here from its telemetry.
    let (p1, p3) = thirds_from_telemetry(&spec(ControllerKind::Pb), "pb β = 0, k 30, b1 ×3");
    eprintln!(
        "lwa4p friction guess zero, b1 ×3: PBAFC thirds ratio {:.3}; PB {p1:.3e} → {p3:.3e} (ratio {:.3})",
        a3 / a1,
        p3 / p1
    );
    assert!(a3 <= 0.5 * a1, "PBAFC: {a:?}");
    assert!(p3 > 0.5 * p1, "PB: {p1} → {p3}");
}

/// RMS ‖e‖ over the first and the last third of the reference time of a run, from its telemetry
/// (tracking samples only: those whose reference has started, i.e. after the approach).
fn thirds_from_telemetry(spec: &RunSpec, label: &str) -> (f64, f64) {
    let modules = load_assembly("lwa4p", None).unwrap().modules;
    let mut link = Link::new(emulate(&modules, options(None)).unwrap(), 100);
    let mut errs: Vec<f64> = Vec::new();
    let mut sink = |s: &modrob::telemetry::Sample| errs.push(s.err_norm());
    let wall = Instant::now();
    let r = run(&mut link, spec, &mut Hooks { telemetry: Some(&mut sink), ..Hooks::default() }).unwrap();
    assert!(r.unstable_at_s.is_none(), "{label}: {r:?}");
    // The tracked part is the last `duration_s / dt` samples (the approach comes first).
    let k = (r.duration_s * 1000.0).round() as usize;
    let tracked = &errs[errs.len() - k.min(errs.len())..];
    let third = tracked.len() / 3;
    let rms = |x: &[f64]| (x.iter().map(|e| e * e).sum::<f64>() / x.len() as f64).sqrt();
    let out = (rms(&tracked[..third]), rms(&tracked[tracked.len() - third..]));
    eprintln!(
        "lwa4p {label} (thirds from telemetry): {:.3e} → {:.3e}, max_err_rad {:.3e} (wall {:.1} s)",
        out.0,
        out.1,
        r.max_err_rad,
        wall.elapsed().as_secs_f64()
    );
    out
}

/// The whiteboard task through CLIK on lwa4p (6 DOF) and on the redundant kit/VI (7 DOF).
#[test]
fn whiteboard_task_over_the_bus_on_lwa4p_and_the_redundant_kit_vi() {
    let spec = RunSpec { task: Some(TaskSpec::Whiteboard), ..RunSpec::default() };
    let runs: Vec<_> = ["lwa4p", "kit/VI"].map(|name| (name, run_on(name, &spec, None, "pb whiteboard"))).into();
    for (name, r) in runs {
        assert!(r.unstable_at_s.is_none(), "{name}: {r:?}");
        assert!(r.ik_pos_err_m.unwrap() <= 1e-5 && r.ik_ori_err_rad.unwrap() <= 1e-4, "{name}: {r:?}");
        let figure = MEASURED_WHITEBOARD_TASK_POS_ERR_M.iter().find(|f| f.0 == name).unwrap().1;
        assert!(r.task_pos_err_m.unwrap() <= MARGIN * figure, "{name}: {r:?}");
    }
}

/// A 1 kg payload at the tool (5 cm out along the tool z axis), in the plant only — the
/// controller's model does not know it: PB stays bounded over Tab. B.1.
#[test]
fn pb_stays_bounded_with_an_unknown_1_kg_payload() {
    let (m, d) = (1.0, 0.05);
    let own = 1e-3; // kg·m², a small body of its own
    let payload = RigidBody {
        mass: m,
        com: [0.0, 0.0, d],
        inertia: Inertia { xx: own + m * d * d, yy: own + m * d * d, zz: own, xy: 0.0, xz: 0.0, yz: 0.0 },
    };
    let plant = Some(payload);
    let nominal = run_on("lwa4p", &joint_spec("lwa4p", ControllerKind::Pb), None, "pb no payload");
    let r =
        run_on("lwa4p", &joint_spec("lwa4p", ControllerKind::Pb), plant, "pb 1 kg payload unknown to the controller");
    eprintln!(
        "lwa4p PB max_err_rad: no payload {:.3e}, 1 kg payload {:.3e} (×{:.2})",
        nominal.max_err_rad,
        r.max_err_rad,
        r.max_err_rad / nominal.max_err_rad
    );
    assert!(r.unstable_at_s.is_none(), "{r:?}");
    assert!(r.max_err_rad.is_finite() && r.max_err_rad <= 0.05, "{r:?}");
}
