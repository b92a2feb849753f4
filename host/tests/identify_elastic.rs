//! Motor-side friction of an elastic joint by the regression of thesis §4.8.2, from a logged run
//! on the emulated tum2r/A (the `--ideal` emulator, whose plant carries the records' friction:
//! β_v = 0.2 N·m·s/rad, β_c = 0.3 N·m on both joints). Measured 2026-12-17 (`modrob run --bus
//! sim:tum2r/A --ideal --controller ffwd-fbk --trajectory sin2 --repeat 3 --log F`): β_v 0.1990
//! and 0.2003, β_c 0.2997 and 0.2989 (≤ 0.5 % off; the issue asks for 5 %, the guard is 3× the
//! measured error, 1.5 %).
#![cfg(feature = "emulator")]

use modrob::identify::{identify_motor_friction, Options};
use modrob::model::catalog::load_assembly;
use modrob::model::synthesis::synthesize;
use std::process::Command;

#[test]
fn motor_friction_of_both_tum2r_joints_within_5_percent() {
    let dir = std::env::temp_dir().join(format!("modrob-identify-elastic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("run.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_modrob"))
        .args(["run", "--bus", "sim:tum2r/A", "--ideal", "--controller", "ffwd-fbk", "--trajectory", "sin2"])
        .args(["--repeat", "3", "--log", log.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let samples = modrob::telemetry::read_mcap(&log).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let model = synthesize(&load_assembly("tum2r/A", None).unwrap().modules).unwrap().model;
    for joint in 0..2 {
        let f = identify_motor_friction(&model, &samples, joint, 1e-3, &Options::default()).unwrap();
        let d = model.links[joint].drive;
        println!(
            "joint {}: β_v {} (record {}), β_c {} (record {}), rms {}",
            joint + 1,
            f.viscous,
            d.viscous,
            f.coulomb,
            d.coulomb,
            f.rms_residual
        );
        assert!((f.viscous / d.viscous - 1.0).abs() < 0.015, "joint {}: β_v {} vs {}", joint + 1, f.viscous, d.viscous);
        assert!((f.coulomb / d.coulomb - 1.0).abs() < 0.015, "joint {}: β_c {} vs {}", joint + 1, f.coulomb, d.coulomb);
    }
    let rigid = synthesize(&load_assembly("lwa4p", None).unwrap().modules).unwrap().model;
    assert!(
        identify_motor_friction(&rigid, &samples, 0, 1e-3, &Options::default()).is_err(),
        "a rigid joint is refused"
    );
}
