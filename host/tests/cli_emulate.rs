//! The coordinator tested as deployed (issue 11, item 5), through both binaries: `modrob emulate`
//! runs the emulator as its own process on the wall clock behind a Unix socket and `modrob run
//! --bus unix:PATH` drives it through the SocketCAN code path (fixed-grid loop, sleep-and-spin
//! waits, transmit retries). A run completes; `kill -9` of the coordinator mid-run leaves every
//! joint braked with no drive enabled within the modules' command watchdog. Both scenarios run in
//! one test, one after the other: wall-clock runs must not share the two cores with each other.
//! The nodes' watchdog is set to its longest, 10 cycles (10 ms): with the default 5 (5.5 ms) a
//! single scheduler stall of either process on this 2-core machine faults a drive now and then
//! (measured: 100 s runs end by such a fault after 23–44 s), which is a property of the test rig,
//! not of the coordinator. Even 10 ms is not always enough on a busy machine (a CI run on
//! 2026-12-18 saw the coordinator's loop stall 14.2 ms once, 0.37 s into the run, and module 2
//! fault by its watchdog, as it must). A scenario that ends so is repeated, at most
//! [`ATTEMPTS`] times; it is recognised by [`rig_stalled`] from both processes' own
//! measurements, so a halt of any other kind, or a watchdog fault without such a stall, still
//! fails the test at once.
//! Where the machine allows it (root or CAP_SYS_NICE, as on the CI machine) both processes run
//! with `--rt`, as a coordinator is deployed: SCHED_FIFO and locked memory. Without it a CI run on
//! 2026-12-18 saw both processes stall 15–17 ms at the same instant, 0.08 s into tracking, in
//! three attempts in a row (page faults or preemption of the whole rig); with `--rt` on this
//! machine the coordinator's worst period lateness was 0.34 ms and the emulator's 0.40 ms.

use serde_json::Value;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn modrob() -> Command {
    Command::new(env!("CARGO_BIN_EXE_modrob"))
}

/// `["--rt"]` if real-time scheduling and memory locking are allowed here (a short in-process run
/// with `--rt` succeeds), else nothing.
fn rt_args() -> &'static [&'static str] {
    let probe = modrob().args(["run", "--bus", "sim:kit/I", "--duration", "0.01", "--rt"]).output().unwrap();
    if probe.status.success() {
        &["--rt"]
    } else {
        eprintln!(
            "--rt is not allowed here, the rig runs without it: {}",
            String::from_utf8_lossy(&probe.stderr).trim()
        );
        &[]
    }
}

/// Starts `modrob emulate` for `assembly` on `socket` (with `rt`, see [`rt_args`]) and waits
/// until it listens.
fn emulator(assembly: &str, socket: &Path, rt: &[&str]) -> Child {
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
        .args(rt)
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

/// The JSON last line of a process's stdout; a failure shows its stdout and stderr (a run that
/// printed nothing says why only on stderr).
fn last_json(out: &std::process::Output) -> Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap_or("")).unwrap_or_else(|e| {
        panic!("{e}: exit {:?}, stdout: {text}\nstderr: {}", out.status.code(), String::from_utf8_lossy(&out.stderr))
    })
}

/// How many times a scenario is tried when a scheduler stall of the rig faults a drive.
const ATTEMPTS: usize = 3;

/// Whether a coordinator run (`run`: its JSON report) ended by a module's command watchdog during
/// a stall of the test rig longer than that watchdog: the coordinator's worst period lateness plus
/// the emulator's worst lateness behind the wall clock (`emu`: its JSON report) reached the
/// watchdog, less the one 1 ms period the nodes wait for a command anyway.
fn rig_stalled(run: &Value, emu: &Value) -> bool {
    let watchdog_fault = run["events"]
        .as_array()
        .is_some_and(|ev| ev.iter().any(|e| e.as_str().is_some_and(|e| e.contains("command watchdog"))));
    let stall_us =
        run["period_jitter_us"]["max"].as_u64().unwrap_or(0) + emu["lateness_us"]["max"].as_u64().unwrap_or(0);
    let watchdog_us = emu["watchdog_us"].as_u64().unwrap_or(u64::MAX);
    watchdog_fault && stall_us + 1_000 >= watchdog_us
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
    let rt = rt_args();

    // 1. A run completes over the socket.
    for attempt in 1..=ATTEMPTS {
        let socket = dir.join(format!("a{attempt}.sock"));
        let emu = emulator("kit/I", &socket, rt);
        let unix_bus = format!("unix:{}", socket.display());
        let run = modrob()
            .args(["run", "--bus", &unix_bus, "--duration", "2", "--json"])
            .args(trusted)
            .args(rt)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&run.stdout);
        let j = last_json(&run);
        let e = emu.wait_with_output().unwrap();
        assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
        let ej = last_json(&e);
        if !run.status.success() && attempt < ATTEMPTS && rig_stalled(&j, &ej) {
            eprintln!(
                "attempt {attempt}: a stall of the rig faulted a drive, as it must; again.\n{stdout}\nemulator: {ej}"
            );
            continue;
        }
        assert!(run.status.success(), "{stdout}\n{}\nemulator: {ej}", String::from_utf8_lossy(&run.stderr));
        assert_eq!((j["modules"].as_u64(), j["dof"].as_u64()), (Some(3), Some(2)), "{j}");
        assert!((j["duration_s"].as_f64().unwrap() - 2.0).abs() < 0.01, "{j}");
        assert!(j["bus_load"].is_null(), "a socket bus measures no load: {j}");
        let jitter = &j["period_jitter_us"];
        for k in ["p50", "p99", "max"] {
            assert!(jitter[k].as_u64().is_some(), "{j}");
        }
        eprintln!(
            "run over unix: max_err {} rad, jitter {jitter}, overruns {}, deadline misses {}; emulator: lateness {}, frames in {} / out {} / dropped {}, held {} µs after the coordinator's last frame (watchdog {} µs)",
            j["max_err_rad"], j["overruns"], j["deadline_misses"], ej["lateness_us"], ej["frames_in"], ej["frames_out"], ej["frames_dropped"], ej["held_after_us"], ej["watchdog_us"]
        );
        assert!(ej["frames_in"].as_u64().unwrap() > 2000 && ej["frames_out"].as_u64().unwrap() > 2000, "{ej}");
        break;
    }

    // 2. kill -9 of the coordinator mid-run: the modules hold the arm by themselves.
    // kit/I as in part 1: the wall-clock emulator of a 6-joint arm in a debug build falls behind
    // real time on this 2-core machine when it is busy, its feedback is then late every cycle,
    // and the coordinator's late-feedback supervision (10 incomplete cycles in a row) rightly
    // stops the run before the kill this part is about.
    for attempt in 1..=ATTEMPTS {
        let socket = dir.join(format!("b{attempt}.sock"));
        let emu = emulator("kit/I", &socket, rt);
        let csv = dir.join(format!("b{attempt}.csv"));
        let unix_bus = format!("unix:{}", socket.display());
        let mut coordinator = modrob()
            .args(["run", "--bus", &unix_bus, "--duration", "60", "--json", "--csv"])
            .arg(&csv)
            .args(trusted)
            .args(rt)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let start = Instant::now();
        // Tracking for a while (the CSV holds one row per control cycle; the writer flushes in blocks).
        let mut ended_early = false;
        while std::fs::read_to_string(&csv).map(|t| t.lines().count()).unwrap_or(0) < 1500 {
            assert!(start.elapsed() < Duration::from_secs(60), "the coordinator never got to 1500 cycles");
            if coordinator.try_wait().unwrap().is_some() {
                ended_early = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if ended_early {
            let out = coordinator.wait_with_output().unwrap();
            let j = last_json(&out);
            let e = emu.wait_with_output().unwrap();
            let ej = last_json(&e);
            assert!(
                attempt < ATTEMPTS && rig_stalled(&j, &ej),
                "the coordinator stopped before the kill: {j}\nemulator: {ej}"
            );
            eprintln!("attempt {attempt}: a stall of the rig faulted a drive before the kill, as it must; again.\n{j}\nemulator: {ej}");
            continue;
        }
        coordinator.kill().unwrap(); // SIGKILL: no safe stop from the coordinator
        let _ = coordinator.wait();
        let e = emu.wait_with_output().unwrap();
        assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
        let ej = last_json(&e);
        eprintln!("kill -9: {ej}");
        let held = ej["held_after_us"].as_u64().unwrap_or_else(|| panic!("the joints were not held: {ej}"));
        assert!(held <= hold_bound_us(&ej), "held {held} µs after the last frame: {ej}");
        assert!(ej["brakes"].as_array().unwrap().iter().all(|b| b.as_bool() == Some(true)), "{ej}");
        assert_eq!(ej["drives_enabled"], 0, "{ej}");
        break;
    }
    let _ = std::fs::remove_dir_all(&dir);
}
