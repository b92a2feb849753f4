//! The coordinator tested as deployed (issue 11, item 5), through both binaries: `modrob emulate`
//! runs the emulator as its own process on the wall clock behind a Unix socket and `modrob run
//! --bus unix:PATH` drives it through the SocketCAN code path (fixed-grid loop, sleep-and-spin
//! waits, transmit retries). A run completes; `kill -9` of the coordinator mid-run leaves every
//! joint braked with no drive enabled within the modules' command watchdog. Both scenarios run in
//! one test, one after the other: wall-clock runs must not share the two cores with each other.
//! The nodes' watchdog is set to its longest, 10 cycles (10 ms): with the default 5 (5.5 ms) a
//! single scheduler stall of either process on this 2-core machine faults a drive now and then
//! (measured: 100 s runs end by such a fault after 23–44 s), which is a property of the test rig,
//! not of the coordinator.

use serde_json::Value;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn modrob() -> Command {
    Command::new(env!("CARGO_BIN_EXE_modrob"))
}

/// Starts `modrob emulate` for `assembly` on `socket` and waits until it listens.
fn emulator(assembly: &str, socket: &Path) -> Child {
    let child = modrob()
        .args([
            "emulate",
            "--assembly",
            assembly,
            "--json",
            "--linger-ms",
            "300",
            "--watchdog-cycles",
            "10",
            "--socket",
        ])
        .arg(socket)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !socket.exists() {
        assert!(start.elapsed() < Duration::from_secs(30), "modrob emulate never listened on {}", socket.display());
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

fn last_json(out: &[u8]) -> Value {
    let text = String::from_utf8_lossy(out);
    serde_json::from_str(text.lines().last().unwrap_or("")).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// Watchdog of the emulated nodes plus five periods at 1 kHz, µs: the bound on the time from the
/// coordinator's last frame to every joint held (the built-in joints brake at once). Measured
/// 2026-12-17 with `cargo test --workspace --test cli_emulate -- --nocapture`: 5.2 ms after the
/// last frame with the default watchdog (5.5 ms); with the 10 ms one of this test the bound is
/// 15 ms.
fn hold_bound_us(emu: &Value) -> u64 {
    emu["watchdog_us"].as_u64().unwrap() + 5_000
}

#[test]
fn a_run_over_the_wall_clock_emulator_completes_and_kill_9_leaves_the_joints_held() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-emulate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    // The emulator's records are signed by the built-in test maker, which the coordinator
    // trusts only on the in-process emulator: over a socket it must be listed.
    let makers = dir.join("makers.toml");
    let entry = modrob().args(["record", "public-key", "--test-maker"]).output().unwrap();
    assert!(entry.status.success());
    std::fs::write(&makers, &entry.stdout).unwrap();
    let trusted = ["--trusted-makers", makers.to_str().unwrap()];

    // 1. A run completes over the socket.
    let socket = dir.join("a.sock");
    let emu = emulator("kit/I", &socket);
    let unix_bus = format!("unix:{}", socket.display());
    let run = modrob().args(["run", "--bus", &unix_bus, "--duration", "2", "--json"]).args(trusted).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    let j = last_json(&run.stdout);
    assert_eq!((j["modules"].as_u64(), j["dof"].as_u64()), (Some(3), Some(2)), "{j}");
    assert!((j["duration_s"].as_f64().unwrap() - 2.0).abs() < 0.01, "{j}");
    assert!(j["bus_load"].is_null(), "a socket bus measures no load: {j}");
    let jitter = &j["period_jitter_us"];
    for k in ["p50", "p99", "max"] {
        assert!(jitter[k].as_u64().is_some(), "{j}");
    }
    let e = emu.wait_with_output().unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let ej = last_json(&e.stdout);
    eprintln!(
        "run over unix: max_err {} rad, jitter {jitter}, overruns {}, deadline misses {}; emulator: lateness {}, frames in {} / out {} / dropped {}, held {} µs after the coordinator's last frame (watchdog {} µs)",
        j["max_err_rad"], j["overruns"], j["deadline_misses"], ej["lateness_us"], ej["frames_in"], ej["frames_out"], ej["frames_dropped"], ej["held_after_us"], ej["watchdog_us"]
    );
    assert!(ej["frames_in"].as_u64().unwrap() > 2000 && ej["frames_out"].as_u64().unwrap() > 2000, "{ej}");

    // 2. kill -9 of the coordinator mid-run: the modules hold the arm by themselves.
    // kit/I as in part 1: the wall-clock emulator of a 6-joint arm in a debug build falls behind
    // real time on this 2-core machine when it is busy, its feedback is then late every cycle,
    // and the coordinator's late-feedback supervision (10 incomplete cycles in a row) rightly
    // stops the run before the kill this part is about.
    let socket = dir.join("b.sock");
    let emu = emulator("kit/I", &socket);
    let csv = dir.join("b.csv");
    let unix_bus = format!("unix:{}", socket.display());
    let mut coordinator = modrob()
        .args(["run", "--bus", &unix_bus, "--duration", "60", "--csv"])
        .arg(&csv)
        .args(trusted)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    // Tracking for a while (the CSV holds one row per control cycle; the writer flushes in blocks).
    while std::fs::read_to_string(&csv).map(|t| t.lines().count()).unwrap_or(0) < 1500 {
        assert!(start.elapsed() < Duration::from_secs(60), "the coordinator never got to 1500 cycles");
        std::thread::sleep(Duration::from_millis(20));
    }
    coordinator.kill().unwrap(); // SIGKILL: no safe stop from the coordinator
    let _ = coordinator.wait();
    let e = emu.wait_with_output().unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let ej = last_json(&e.stdout);
    eprintln!("kill -9: {ej}");
    let held = ej["held_after_us"].as_u64().unwrap_or_else(|| panic!("the joints were not held: {ej}"));
    assert!(held <= hold_bound_us(&ej), "held {held} µs after the last frame: {ej}");
    assert!(ej["brakes"].as_array().unwrap().iter().all(|b| b.as_bool() == Some(true)), "{ej}");
    assert_eq!(ej["drives_enabled"], 0, "{ej}");
    let _ = std::fs::remove_dir_all(&dir);
}
