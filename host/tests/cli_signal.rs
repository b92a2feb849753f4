//! Ctrl-C and SIGTERM during `modrob run` on the emulator (issue 11, item 1), through the binary:
//! the run stops the drives safely — the capture shows the quick-stop broadcast, then the
//! disable-voltage one, and every joint's last feedback reports a drive without torque — and
//! exits with 128 + the signal, its JSON naming the reference time it was interrupted at.

use protocol::can::cyclic::{DriveControl, DriveState};
use protocol::can::Message;
use serde_json::Value;
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Telemetry rows (one per control cycle, 1 kHz) written before the signal is sent: half a
/// second of tracking or approach, so that the drives are enabled.
const ROWS_BEFORE_SIGNAL: usize = 500;

fn interrupt_run(signal: i32) {
    let dir = std::env::temp_dir().join(format!("modrob-cli-signal-{}-{signal}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (csv, cap) = (dir.join("run.csv"), dir.join("run.log"));
    let child = Command::new(env!("CARGO_BIN_EXE_modrob"))
        .args(["run", "--bus", "sim:lwa4p", "--duration", "600", "--json", "--csv"])
        .arg(&csv)
        .arg("--capture")
        .arg(&cap)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        let rows = std::fs::read_to_string(&csv).map(|t| t.lines().count()).unwrap_or(0);
        if rows > ROWS_BEFORE_SIGNAL {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "the run never got to {ROWS_BEFORE_SIGNAL} cycles");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: sends a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(128 + signal), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let j: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let t = j["interrupted_at_s"].as_f64().unwrap_or_else(|| panic!("no interrupted_at_s: {j}"));
    assert!(t < 600.0 && j["duration_s"].as_f64().unwrap() < 600.0, "{j}");
    assert!(stdout.contains("INTERRUPTED"), "{stdout}");

    let log = std::fs::read_to_string(&cap).unwrap();
    let records = sim::bus::candump::parse_log(&log).unwrap();
    let mut controls = Vec::new();
    let mut last_drive = BTreeMap::new();
    for r in &records {
        use embedded_can::Frame as _;
        let Some(id) = r.frame.standard_id() else { continue };
        match Message::parse(id, r.frame.data()) {
            Ok(Message::DriveControl(None, c)) => controls.push((r.t_us, c)),
            Ok(Message::Feedback(node, fb)) => {
                last_drive.insert(node.get(), fb.drive);
            }
            _ => {}
        }
    }
    let qs = controls.iter().rposition(|(_, c)| *c == DriveControl::QuickStop).expect("no quick stop sent");
    let dv = controls.iter().rposition(|(_, c)| *c == DriveControl::DisableVoltage).expect("no disable voltage");
    assert!(qs < dv, "{controls:?}");
    assert_eq!(last_drive.len(), j["dof"].as_u64().unwrap() as usize, "{last_drive:?}");
    for (node, d) in &last_drive {
        assert!(!matches!(d, DriveState::OperationEnabled | DriveState::QuickStopActive), "node {node}: {d:?}");
    }
    eprintln!(
        "signal {signal}: interrupted at t_ref = {t:.3} s, quick stop → disable voltage {} µs; wall {:.2} s",
        controls[dv].0 - controls[qs].0,
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_and_sigterm_stop_the_arm_safely() {
    interrupt_run(libc::SIGINT);
    interrupt_run(libc::SIGTERM);
}
