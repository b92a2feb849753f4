//! `modrob run` and `modrob demo` end to end through the binary: the JSON last line has the
//! documented keys and agrees with the logs the run wrote (MCAP, CSV, candump capture, SVG plots);
//! bad arguments fail with exit code 2 and a message naming the argument.

use serde_json::Value;
use std::process::Command;

fn modrob(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_modrob")).args(args).output().unwrap()
}

fn last_json(out: &std::process::Output) -> Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().expect("some output")).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// `modrob run --bus sim:tum2r/A --controller LAW --trajectory sin2 --reality-seed SEED [--gains
/// FILE] --json` on the realistic emulator, with `gains` (a TOML text, if any) written to a file
/// of its own: the exit code and the JSON line.
fn tum2r_sin2(law: &str, seed: &str, gains: Option<&str>) -> (Option<i32>, Value) {
    let mut args =
        vec!["run", "--bus", "sim:tum2r/A", "--controller", law, "--trajectory", "sin2", "--reality-seed", seed];
    static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let file = std::env::temp_dir().join(format!("modrob-cli-run-gains-{}-{k}.toml", std::process::id()));
    let path = file.to_str().unwrap().to_string();
    if let Some(text) = gains {
        std::fs::write(&file, text).unwrap();
        args.extend(["--gains", path.as_str()]);
    }
    args.push("--json");
    let out = modrob(&args);
    std::fs::remove_file(&file).ok();
    (out.status.code(), last_json(&out))
}

#[test]
fn run_writes_logs_and_a_json_summary_that_agree() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let (mcap, csv, cap, plots) = (p("run.mcap"), p("run.csv"), p("run.log"), p("plots"));
    let out = modrob(&[
        "run",
        "--bus",
        "sim:kit/I",
        "--controller",
        "id",
        "--duration",
        "2",
        "--log",
        &mcap,
        "--csv",
        &csv,
        "--capture",
        &cap,
        "--plot",
        &plots,
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out);
    for key in [
        "modules",
        "dof",
        "controller",
        "rate_hz",
        "duration_s",
        "max_err_rad",
        "rms_err_rad",
        "deadline_misses",
        "bus_load",
        "frames_lost",
    ] {
        assert!(j.get(key).is_some(), "missing {key}: {j}");
    }
    assert_eq!(j["controller"], "id");
    assert_eq!(j["rate_hz"], 1000.0);
    let dof = j["dof"].as_u64().unwrap() as usize;
    assert!((j["duration_s"].as_f64().unwrap() - 2.0).abs() < 2e-3);
    let max = j["max_err_rad"].as_f64().unwrap();
    assert!(max > 0.0 && max <= MARGIN * MEASURED_KIT_I_ID_MAX_ERR_RAD, "{j}");
    let load = j["bus_load"].as_f64().unwrap();
    assert!(load > 0.0 && load < 1.0, "{load}");
    // The MCAP holds one sample per cycle and its errors give the reported maximum (kit/I starts
    // at the trajectory start: no approach move, so cycle time = reference time).
    let samples = modrob::telemetry::read_mcap(std::path::Path::new(&mcap)).unwrap();
    assert!(samples.len() >= 2000, "{}", samples.len());
    assert!(samples.iter().all(|s| s.n == dof));
    let t_settle = samples.iter().find(|s| s.t > 0.0).map(|_| 0.5).unwrap();
    let max_logged = samples.iter().filter(|s| s.t >= t_settle + 0.01).map(|s| s.err_norm()).fold(0.0, f64::max);
    let max_json = j["max_err_rad"].as_f64().unwrap();
    assert!((max_logged - max_json).abs() <= 0.05 * max_json + 1e-9, "log {max_logged} vs json {max_json}");
    // CSV: header plus one row per sample.
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("t,cycle,"));
    assert_eq!(text.lines().count(), samples.len() + 1);
    // Capture in candump format, with SYNC frames at 1 kHz.
    let log = std::fs::read_to_string(&cap).unwrap();
    let records = sim::bus::candump::parse_log(&log).unwrap();
    let syncs = records.iter().filter(|r| r.frame.standard_id() == Some(protocol::can::ids::SYNC)).count();
    assert!(syncs >= 2000, "{syncs} SYNC frames");
    for f in ["joint_errors.svg", "error_norm.svg", "torques.svg"] {
        let svg = std::fs::read_to_string(dir.join("plots").join(f)).unwrap();
        assert!(svg.starts_with("<svg"), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_fail_with_exit_code_2_naming_the_argument() {
    for (args, needle) in [
        (vec!["run", "--bus", "sim:kit/I", "--rate", "0"], "--rate"),
        (vec!["run", "--bus", "sim:kit/I", "--trajectory", "/nonexistent.csv"], "--trajectory"),
        (vec!["run", "--bus", "sim:kit/I", "--task", "scribble"], "--task"),
        (vec!["run", "--bus", "sim:kit/I", "--repeat", "0"], "--repeat"),
        (vec!["run", "--bus", "sim:kit/I", "--loss", "1.5"], "--loss"),
        (vec!["run", "--bus", "sim:no-such-assembly"], "no-such-assembly"),
        (vec!["run", "--bus", "sim:kit/I", "--settle", "-1"], "--settle"),
    ] {
        let out = modrob(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// Largest factor between a measured figure and the threshold that guards it: a 3× regression fails.
const MARGIN: f64 = 3.0;

/// The demo's max ‖e‖ (PB, Tab. B.1, 1 kHz, emulated lwa4p over CAN FD) on the realistic arm
/// (the default: reality gap seed 1, encoder noise 0.5 counts of 2¹⁹, differenced velocities)
/// and on the ideal one (`--ideal`: plant = records, true velocity), measured 2026-12-17 with
/// `cargo run --release --bin modrob -- demo --json [--ideal]` (rad). The README quotes both; the
/// thesis's claim, 2e-3 rad, holds on the ideal arm only (the realistic arm's ±5 % masses and ±20 %
/// friction are model errors PB's fixed gains do not remove).
const MEASURED_DEMO_MAX_ERR_RAD: f64 = 3.292e-3;
const MEASURED_DEMO_IDEAL_MAX_ERR_RAD: f64 = 1.955e-4;
/// `modrob run --bus sim:kit/I --controller id --duration 2`, realistic arm, same date and way (rad).
const MEASURED_KIT_I_ID_MAX_ERR_RAD: f64 = 2.200e-3;

/// The README's first command with `--json`, on the realistic and on the ideal arm: max ‖e‖ after
/// 0.5 s on Tab. B.1 with PB at 1 kHz over the emulated lwa4p within 3× of the measured figures
/// (and within the thesis's 2e-3 rad on the ideal arm), the keys, the plots.
#[test]
fn demo_tracks_tab_b1_on_the_realistic_and_the_ideal_arm_and_prints_the_json_line_last() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-demo-{}", std::process::id()));
    let ideal = last_json(&modrob(&["demo", "--ideal", "--json", "--plot", dir.to_str().unwrap()]));
    let ideal_max = ideal["max_err_rad"].as_f64().unwrap();
    assert!(ideal_max > 0.0 && ideal_max <= (MARGIN * MEASURED_DEMO_IDEAL_MAX_ERR_RAD).min(2e-3), "{ideal}");
    let out = modrob(&["demo", "--json", "--plot", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out);
    assert_eq!((j["modules"].as_u64(), j["dof"].as_u64(), j["controller"].as_str()), (Some(5), Some(6), Some("pb")));
    assert_eq!(j["rate_hz"], 1000.0);
    assert!((j["duration_s"].as_f64().unwrap() - 18.0).abs() < 2e-3, "{j}");
    let max = j["max_err_rad"].as_f64().unwrap();
    assert!(max > 0.0 && max <= MARGIN * MEASURED_DEMO_MAX_ERR_RAD, "{j}");
    assert!(j["rms_err_rad"].as_f64().unwrap() <= max);
    assert_eq!(j["deadline_misses"], 0);
    assert_eq!(j["frames_lost"], 0);
    assert!(dir.join("joint_errors.svg").exists() && dir.join("torques.svg").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The plain demo tells the story in order: the bus, the five lwa4p modules in chain order with
/// their addresses, serials and connectors, the synthesized D-H table with the records' masses
/// (link 1: 3.9 kg in the built-in lwa4p catalog), the generated PB controller with the §2.6.4 gains
/// K_r = Λ = 42·diag(1, 1, 1, 1, ½, ½), then the tracking summary and the plots.
#[test]
fn demo_plain_output_tells_modules_model_controller_then_tracking_in_that_order() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-demo-story-{}", std::process::id()));
    let out = modrob(&["demo", "--ideal", "--plot", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let at = |needle: &str| text.find(needle).unwrap_or_else(|| panic!("{needle:?} missing in:\n{text}"));
    let order = [
        at("CAN FD"),
        at("1. Found 5 module(s) in chain order (6 joints)"),
        at("lwa4p-base"),
        at("lwa4p-shoulder"),
        at("lwa4p-elbow"),
        at("lwa4p-wrist"),
        at("lwa4p-gripper"),
        at("2. Synthesized model"),
        at("PB (eq. 2.35): K_r = [42, 42, 42, 42, 21, 21]"),
        at("3. Tracking Tab. B.1"),
        at("tracking (after 0.5 s)"),
        at("plot: "),
    ];
    assert!(order.windows(2).all(|w| w[0] < w[1]), "out of order: {order:?}\n{text}");
    // The module rows: chain position from 1, address, serial, connector "-" on the last.
    let rows: Vec<Vec<&str>> =
        text.lines().filter(|l| l.contains("lwa4p-")).map(|l| l.split_whitespace().collect()).collect();
    assert_eq!(rows.len(), 5, "{text}");
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], (k + 1).to_string(), "{r:?}");
    }
    assert_eq!(rows[4][5], "-", "the last module has no successor: {:?}", rows[4]);
    // D-H row 1: revolute, link mass from the record.
    let dh1 = text.lines().find(|l| l.trim_start().starts_with("1  revolute")).expect("D-H row 1");
    let mass: f64 = dh1.split_whitespace().last().unwrap().parse().unwrap();
    assert!((mass - 3.9).abs() < 1e-3, "{dh1}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// An unstable run is stopped safely and reported with exit code 1 (here: the decentralized PID
/// on the 7-DOF kit/VI against a tight threshold).
#[test]
fn a_run_stopped_as_unstable_exits_with_1_and_says_when() {
    let out = modrob(&["run", "--bus", "sim:kit/VI", "--controller", "pid", "--unstable-rad", "0.005", "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out);
    let t = j["unstable_at_s"].as_f64().expect("unstable_at_s");
    assert!(t > 0.0 && t < 18.0, "{j}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("UNSTABLE"));
}

/// A reference faster than a joint's velocity limit: the module quick-stops that drive, the
/// coordinator halts the whole run safely, names the joint and the emergency, and exits 1.
#[test]
fn a_drive_stopped_by_its_module_halts_the_run_with_exit_code_1() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-halt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("fast.csv");
    // 1.5 rad in 0.5 s: quintic peak 5.6 rad/s, above kit/I's 1.5 rad/s.
    std::fs::write(&csv, "t,q1,q2\n0,0,0\n1,0,0\n1.5,1.5,0\n3,1.5,0\n").unwrap();
    let out = modrob(&["run", "--bus", "sim:kit/I", "--trajectory", csv.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out);
    let why = j["halted"].as_str().expect("halted");
    assert!(why.contains("joint 1 drive left operation"), "{why}");
    let events = j["events"].to_string();
    assert!(events.contains("position/velocity limit"), "{events}");
    assert!(j["duration_s"].as_f64().unwrap() < 1.5, "{j}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// IA-PB over the emulated bus on the realistic LWA 4P with a 1 kg payload the records do not
/// know (the gripper's Tab. 3.4 bounds cover it), Tab. B.1 twice at 1 kHz: measured 2.712e-3 rad
/// (`modrob run --bus sim:lwa4p --controller ia-pb --trajectory b1 --repeat 2 --payload 1
/// --json`, 2026-12-17), where PB measures 7.51e-3. Guarded at 3×, which is also inside ε = 1e-2.
const MEASURED_LWA4P_IA_PB_1KG_MAX_ERR_RAD: f64 = 2.712e-3;

/// The run of the two IA-PB tests on the LWA 4P: Tab. B.1 twice with the unknown 1 kg payload.
const IA_PB_LWA4P_1KG: [&str; 12] = [
    "run",
    "--bus",
    "sim:lwa4p",
    "--controller",
    "ia-pb",
    "--trajectory",
    "b1",
    "--repeat",
    "2",
    "--payload",
    "1",
    "--json",
];

#[test]
fn ia_pb_over_the_bus_stays_within_epsilon_with_an_unknown_1_kg_payload() {
    let out = modrob(&IA_PB_LWA4P_1KG);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let max = last_json(&out)["max_err_rad"].as_f64().unwrap();
    assert!(max <= MARGIN * MEASURED_LWA4P_IA_PB_1KG_MAX_ERR_RAD, "max ‖e‖ {max}");
    // A rigid-joint law on an elastic assembly, and an elastic law on a rigid one, are refused
    // with a clear error before anything is enabled (the missing-bounds refusal is a unit test of
    // the factory).
    for (bus, controller, says) in [
        ("sim:tum2r/A", "ia-id", "are elastic (their records carry a stiffness K)"),
        ("sim:kit/I", "idpb", "no joint of the assembly is elastic"),
    ] {
        let out = modrob(&["run", "--bus", bus, "--controller", controller, "--json"]);
        assert_eq!(out.status.code(), Some(2), "{bus} {controller}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{bus} {controller}: {err}");
    }
}

/// Elastic joints over the emulated bus (thesis §4.8.1's tum2r, realistic emulator, the sin²
/// reference of §4.7.1, the printed gains, q̈/q⁽³⁾ from eqs. 4.38–4.39, one period of delay
/// compensation). Measured 2026-12-17 (`modrob run --bus sim:tum2r/A --controller C --trajectory
/// sin2 [--payload 2] --json`): ID 0.346, ID/PB 0.0118, ffwd-fbk 6.85e-4 rad; with an unknown 2 kg
/// payload ffwd-fbk 0.0442 rad while ID and ID/PB halt within 0.16 s (eq. 4.38's q̈ is biased by
/// the payload; with the KKF instead, ID/PB sags by its static stiffness J K⁻¹ Λ K_HY1 ≈ 39 N·m/rad:
/// README, Fig. 4.7).
#[test]
fn elastic_laws_track_tum2r_over_the_bus() {
    let run = |controller: &str, payload: &str| {
        let out = modrob(&[
            "run",
            "--bus",
            "sim:tum2r/A",
            "--controller",
            controller,
            "--trajectory",
            "sin2",
            "--payload",
            payload,
            "--json",
        ]);
        let j = last_json(&out);
        (out.status.code(), j["max_err_rad"].as_f64().unwrap(), j["halted"].as_str().map(str::to_string))
    };
    let (code, idpb, halted) = run("idpb", "0");
    assert_eq!((code, halted), (Some(0), None), "idpb");
    assert!(idpb <= 3.0 * 0.0118, "idpb {idpb}");
    let (_, id, _) = run("eid", "0");
    assert!(idpb < id / 10.0, "idpb {idpb} vs eid {id}");
    let (code, ffwd, halted) = run("ffwd-fbk", "2");
    assert_eq!((code, halted), (Some(0), None), "ffwd-fbk with 2 kg");
    assert!(ffwd <= 3.0 * 0.0442, "ffwd-fbk with 2 kg: {ffwd}");
}

/// The kinematic Kalman filter on the realistic bus (tum2r/A, combined ID/PB, sin², c = 3000, q and
/// q̇ only): the drives difference their encoders and filter at 200 Hz (τ = 0.80 ms). Modelling
/// that filter in the KKF's q̇ row (`kkf_velocity_filter_hz = 200`; the law then takes the filter's
/// present q̇ instead of the lagged measurement) tracks at 7.51e-3 rad with no saturated cycle
/// (reality seed 2: 6.82e-3 rad, 15 saturated cycles; before the law took the filter's q̇ it was
/// 4.37e-2 there); taking the lagged q̇ as the present one, 0.150 rad with 2831 saturated cycles.
/// Measured 2026-12-18 with `modrob run --bus sim:tum2r/A --controller idpb --trajectory sin2
/// [--reality-seed 2] --gains FILE --json`. Guarded at 3× and by a factor 5 between the two.
#[test]
fn the_kkf_modelling_the_drives_velocity_filter_tracks_tum2r_over_the_bus() {
    let run = |lag: bool, seed: &str| {
        let mut toml = "[elastic]\nobserver = \"kkf\"\nkkf_c = 3000\nkkf_acceleration = false\n".to_string();
        if lag {
            toml += "kkf_velocity_filter_hz = 200\n";
        }
        let (code, j) = tum2r_sin2("idpb", seed, Some(&toml));
        (code, j["max_err_rad"].as_f64().unwrap(), j["saturated_cycles"].as_u64().unwrap())
    };
    for (seed, measured) in [("1", 7.51e-3), ("2", 6.82e-3)] {
        let (code, modelled, sat) = run(true, seed);
        assert_eq!(code, Some(0), "modelled lag, seed {seed}");
        assert!(modelled <= 3.0 * measured && sat <= 50, "seed {seed}: {modelled} rad, {sat} saturated cycles");
    }
    let (_, plain, _) = run(false, "1");
    assert!(plain > 5.0 * 7.51e-3, "unmodelled lag {plain}");
}

/// Inverse-dynamics tracking (eqs. 4.11–4.16) with the kinematic Kalman filter as Fig. 4.7 runs it
/// (realistic tum2r/A, sin², c = 10⁴ on q, q̇ and eq. 4.38's q̈, the drives' 200 Hz velocity filter
/// modelled): 3.97e-2 rad on reality seed 1, 0.146 on seed 2, where the model's q̈, q⁽³⁾
/// (eqs. 4.38–4.39) lose the arm (‖e‖ > 0.5 rad after 0.68 s; seed 1: 0.32 rad). Measured
/// 2026-12-18 with `modrob run --bus sim:tum2r/A --controller eid --trajectory sin2
/// [--reality-seed 2] [--gains FILE] --json`; guarded at 3×.
#[test]
fn inverse_dynamics_tracking_on_tum2r_needs_the_kalman_filter() {
    let kkf = "[elastic]\nobserver = \"kkf\"\nkkf_c = 1e4\nkkf_acceleration = true\nkkf_velocity_filter_hz = 200\n";
    let run = |seed: &str, filter: bool| {
        let (code, j) = tum2r_sin2("eid", seed, filter.then_some(kkf));
        (code, j["max_err_rad"].as_f64().unwrap(), j["unstable_at_s"].as_f64())
    };
    for (seed, measured) in [("1", 3.97e-2), ("2", 0.146)] {
        let (code, err, unstable) = run(seed, true);
        assert_eq!((code, unstable), (Some(0), None), "eid with the filter, seed {seed}");
        assert!(err <= 3.0 * measured, "eid with the filter, seed {seed}: {err} rad");
    }
    let (code, _, unstable) = run("2", false);
    assert_eq!(code, Some(1), "eid with the model's q̈, q⁽³⁾, seed 2, should be lost");
    assert!(unstable.is_some_and(|t| t < 3.0 * 0.68), "eid with the model, seed 2: unstable at {unstable:?}");
}

/// IA-PB from §3.6's IC₂ (`--initial-error ic2`: q(0) − q_d(0) = 2ε(1, −1, 1, −1, 1, −1), ε = 1e-2)
/// on the realistic emulated LWA 4P (reality gap seed 1) with the unknown 1 kg payload, Tab. B.1
/// twice at 1 kHz, default gains: ‖e(0)‖ = 4.900e-2 rad, inside ε after 0.08 s, then max ‖e‖ after
/// the 0.5 s settle 2.813e-3 rad, measured 2026-12-18 with `modrob run --bus sim:lwa4p --controller
/// ia-pb --trajectory b1 --repeat 2 --payload 1 --initial-error ic2 --json` (IC₁ measured 2.740e-3 the
/// same day). Guarded at 3×, which is also inside ε.
const MEASURED_LWA4P_IA_PB_1KG_IC2_MAX_ERR_RAD: f64 = 2.813e-3;

#[test]
fn ia_pb_from_ic2_over_the_bus_stays_within_epsilon_after_its_transient() {
    let out = modrob(&[&IA_PB_LWA4P_1KG[..], &["--initial-error", "ic2"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out);
    // Tracking really started from IC₂: ‖e(0)‖ = 2ε√6.
    let e0 = j["initial_err_rad"].as_f64().unwrap();
    let ic2 = 2.0 * 1e-2 * 6f64.sqrt();
    assert!((e0 - ic2).abs() <= 0.05 * ic2, "‖e(0)‖ {e0} vs {ic2}");
    assert_eq!(j["settle_s"], 0.5);
    let max = j["max_err_rad"].as_f64().unwrap();
    assert!(max > 0.0 && max <= MARGIN * MEASURED_LWA4P_IA_PB_1KG_IC2_MAX_ERR_RAD && max <= 1e-2, "max ‖e‖ {max}");
    // With no settle time the transient itself is the maximum.
    let short = modrob(&[
        "run",
        "--bus",
        "sim:lwa4p",
        "--controller",
        "ia-pb",
        "--duration",
        "1",
        "--initial-error",
        "ic2",
        "--settle",
        "0",
        "--json",
    ]);
    let max0 = last_json(&short)["max_err_rad"].as_f64().unwrap();
    assert!((max0 - ic2).abs() <= 0.05 * ic2, "max ‖e‖ with --settle 0: {max0}");
}

/// A bad `--initial-error` is refused with exit code 2 before any drive moves, the message naming
/// the option and what was wrong: not a number (which joint), not finite, the wrong count for the
/// assembly (kit/I has 2 joints), a joint driven outside its position limits.
#[test]
fn a_bad_initial_error_is_refused_naming_the_joint() {
    for (value, says) in [
        ("0.1,abc", "joint 2: \"abc\" is not a number"),
        ("0.1,inf", "joint 2: inf is not finite"),
        ("ic2:x", "scale"),
        ("0.1,0.1,0.1", "3 value(s) given, the assembly has 2 joint(s)"),
        ("10,0", "joint 1: q_d(0) + 10"),
    ] {
        let out = modrob(&["run", "--bus", "sim:kit/I", "--initial-error", value, "--json"]);
        assert_eq!(out.status.code(), Some(2), "{value}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--initial-error") && err.contains(says), "{value}: {err}");
        assert!(out.stdout.is_empty(), "{value}: nothing ran");
    }
    // A valid one on the same assembly starts tracking with that error.
    let j = last_json(&modrob(&[
        "run",
        "--bus",
        "sim:kit/I",
        "--duration",
        "1",
        "--initial-error",
        "-0.03,0.04",
        "--settle",
        "0",
        "--json",
    ]));
    let e0 = j["initial_err_rad"].as_f64().unwrap();
    assert!((e0 - 0.05).abs() <= 2.5e-3, "‖e(0)‖ {e0}, expected 0.05");
}

/// CLIK position error of the 4 s `--task whiteboard` run below on kit/III-6, m (2026-12-18): with
/// the thesis's CLIK gains of Figs. 2.18–2.21 (`[clik]` K_p = 100², K_v = 200, K_o = 200,
/// K_ω = 10, κ = 200) and with the defaults (K_p = K_o = 900, K_v = K_ω = 60, κ = 10).
const MEASURED_CLIK_THESIS_M: f64 = 2.1e-7;
const MEASURED_CLIK_DEFAULT_M: f64 = 1.8e-6;

#[test]
fn the_gains_file_clik_section_reaches_the_task_run_and_bad_values_are_named() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-clik-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let thesis = dir.join("thesis.toml");
    std::fs::write(&thesis, "[clik]\nkp = 10000\nkv = 200\nko = 200\nkw = 10\nkappa = 200\n").unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[clik]\nkp = 0\n").unwrap();
    let task = [
        "run",
        "--bus",
        "sim:kit/III-6",
        "--task",
        "whiteboard",
        "--task-start",
        "0.3,0.6,0.3,1.2,0.3,0.8",
        "--duration",
        "4",
        "--json",
    ];
    let ik = |extra: &[&str]| {
        let out = modrob(&[&task[..], extra].concat());
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        last_json(&out)["ik_pos_err_m"].as_f64().unwrap()
    };
    let with_thesis = ik(&["--gains", thesis.to_str().unwrap()]);
    let with_default = ik(&[]);
    assert!(with_thesis <= MEASURED_CLIK_THESIS_M * 3.0, "{with_thesis}");
    // The stiffer K_p = 100² is what makes it smaller: the defaults stay above that bound.
    assert!(
        with_default > MEASURED_CLIK_THESIS_M * 3.0 && with_default <= MEASURED_CLIK_DEFAULT_M * 3.0,
        "{with_default}"
    );
    let out = modrob(&[&task[..], &["--gains", bad.to_str().unwrap()]].concat());
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--gains") && err.contains("clik.kp"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// IA-ID's \[Φ\] against the emulator's truth (issue 12, item 5): on the ideal lwa4p the truth
/// is the records plus the payload, so with 1 kg (link 6 at 2.5 kg, inside Tab. 3.4's
/// m₆ ∈ [1.5, 3] kg) every cycle's \[Φ\] contains w; with 2.5 kg (4 kg, outside [Δ]) it cannot.
/// Measured 2026-12-18 (`modrob run --bus sim:lwa4p --controller ia-id --ideal --payload KG
/// --duration 2 --json`): 1 kg rate 1, excess 0; 2.5 kg rate 0.141, worst excess 0.392 N·m.
/// Guarded at 3×. `--plot` draws ‖u‖ and one \[Φ_J\]-with-w file per joint.
#[test]
fn ia_id_phi_contains_the_emulators_true_perturbation_when_the_payload_is_inside_its_bounds() {
    let dir = std::env::temp_dir().join(format!("modrob-phi-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |kg: &str, plot: bool| {
        let mut a = vec![
            "run",
            "--bus",
            "sim:lwa4p",
            "--controller",
            "ia-id",
            "--ideal",
            "--payload",
            kg,
            "--duration",
            "2",
            "--json",
        ];
        if plot {
            a.extend(["--plot", dir.to_str().unwrap()]);
        }
        let out = modrob(&a);
        assert!(out.status.success(), "{kg} kg: {}", String::from_utf8_lossy(&out.stderr));
        last_json(&out)
    };
    let inside = run("1", true);
    assert_eq!(inside["enclosure_rate"].as_f64(), Some(1.0), "{inside}");
    assert_eq!(inside["enclosure_max_excess_nm"].as_f64(), Some(0.0), "{inside}");
    let outside = run("2.5", false);
    let rate = outside["enclosure_rate"].as_f64().unwrap();
    let excess = outside["enclosure_max_excess_nm"].as_f64().unwrap();
    assert!(rate <= 3.0 * 0.141, "rate {rate}");
    assert!(excess >= 0.392 / 3.0, "excess {excess}");
    assert!(dir.join("torque_norm.svg").exists());
    for j in 1..=6 {
        let svg = std::fs::read_to_string(dir.join(format!("phi{j}.svg"))).unwrap();
        assert!(svg.contains("w at the truth"), "phi{j}.svg has no w");
    }
    // A law without [Φ] reports no enclosure.
    let out = modrob(&["run", "--bus", "sim:lwa4p", "--controller", "id", "--duration", "0.5", "--json"]);
    assert!(last_json(&out).get("enclosure_rate").is_none());
    let _ = std::fs::remove_dir_all(&dir);
}
