//! The model check on an elastic arm (thesis Figs. 4.6, 4.9): a run's MCAP carries the motor side
//! (`/joint_states/motor`), and `check-model` compares each elastic joint's measured spring torque
//! τ_e = K(θ − q) with the link-side model M q̈ + C q̇ + g + D q̇. Measured 2026-12-17 (`modrob run
//! --bus sim:tum2r/A --controller C --trajectory sin2 [--payload 2] --log F`, realistic emulator,
//! then `modrob check-model --log F --assembly tum2r/A --json`): ID/PB 1.68 % / 2.62 % (joints 1,
//! 2); ffwd-fbk with a 2 kg payload the model does not know 53 % / 84 %.
#![cfg(feature = "emulator")]

use serde_json::Value;
use std::process::Command;

fn modrob(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_modrob")).args(args).output().expect("modrob runs")
}

fn check(controller: &str, payload: &str) -> Vec<f64> {
    let dir = std::env::temp_dir().join(format!("modrob-check-elastic-{}-{controller}-{payload}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("run.mcap");
    let log_s = log.to_str().unwrap();
    let mut args: Vec<&str> = "run --bus sim:tum2r/A --trajectory sin2 --controller".split(' ').collect();
    args.extend([controller, "--payload", payload, "--log", log_s]);
    let run = modrob(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let out = modrob(&["check-model", "--log", log_s, "--assembly", "tum2r/A", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    let _ = std::fs::remove_dir_all(&dir);
    j["joints"].as_array().unwrap().iter().map(|x| x["relative"].as_f64().unwrap()).collect()
}

#[test]
fn the_spring_torque_matches_the_link_model_and_an_unknown_payload_shows() {
    let good = check("idpb", "0");
    for (j, r) in good.iter().enumerate() {
        // Measured 1.68 % and 2.62 %.
        assert!(*r < 3.0 * 0.0262, "joint {}: {r}", j + 1);
    }
    let payload = check("ffwd-fbk", "2");
    for (j, r) in payload.iter().enumerate() {
        // Measured 53 % and 84 %: the check sees the unknown 2 kg.
        assert!(*r > 0.2, "joint {}: the unknown payload does not show: {r}", j + 1);
    }
}
