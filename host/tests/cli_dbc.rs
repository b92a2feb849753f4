//! `protocol/modrob.dbc` describes the wire exactly: captures of the emulator's traffic
//! (`modrob run --capture`: discovery, NMT, heartbeats, record upload, SYNC, cyclic commands and
//! feedback, drive control; CAN FD and classic; an elastic assembly for the elastic feedback (FD)
//! and the motor feedback (classic); and
//! `modrob write-record --capture`: the service-mode challenge–response, download, commit) decode
//! frame by frame with cantools in strict mode (`protocol/tools/dbc_decode_check.py`: a frame whose
//! length differs from the DBC's or whose multiplexer value it does not define fails).
//!
//! The same captures convert with can-utils' `log2asc` frame for frame, their times intact.
//!
//! cantools is Python: the test uses `$MODROB_PYTHON` (`.ci/run` points it at a venv with pip's
//! cantools) or `python3`. Without cantools or `log2asc` a test is skipped with a message —
//! unless `CI` is set, then it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The interpreter with cantools, `None` (skip) if there is none and `CI` is not set.
fn python_with_cantools() -> Option<String> {
    let python = std::env::var("MODROB_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let ok = Command::new(&python).args(["-c", "import cantools"]).output().is_ok_and(|o| o.status.success());
    if ok {
        return Some(python);
    }
    let msg = format!(
        "`{python} -c 'import cantools'` failed: set MODROB_PYTHON to a Python with cantools (`.ci/run` makes one)"
    );
    skip(&msg);
    None
}

fn skip(msg: &str) {
    assert!(std::env::var_os("CI").is_none(), "CI is set and {msg}");
    eprintln!("skipped: {msg}");
}

fn capture(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let path = dir.join(format!("{name}.log"));
    let out = Command::new(env!("CARGO_BIN_EXE_modrob"))
        .args(args)
        .args(["--capture", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    path
}

#[test]
fn every_captured_frame_decodes_with_cantools_strict() {
    let Some(python) = python_with_cantools() else { return };
    let dir = std::env::temp_dir().join(format!("modrob-cli-dbc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A record write: the service-mode challenge–response, download, commit and read-back.
    let rec = dir.join("elbow.rec");
    // Signed with the emulator's test maker key (write-record re-signs with it anyway).
    let test_key: String = sim::emulator::TEST_MAKER_KEY.iter().map(|b| format!("{b:02x}")).collect();
    let enc = Command::new(env!("CARGO_BIN_EXE_modrob"))
        .args(["record", "encode", "--catalog", "lwa4p", "--module", "lwa4p-elbow", "--serial", "3", "-o"])
        .arg(&rec)
        .env("MODROB_MAKER_KEY", test_key)
        .output()
        .unwrap();
    assert!(enc.status.success(), "{}", String::from_utf8_lossy(&enc.stderr));
    let logs = [
        capture(
            &dir,
            "service",
            &["write-record", "--bus", "sim:lwa4p", "--module", "3", "--record", rec.to_str().unwrap()],
        ),
        capture(&dir, "fd", &["run", "--bus", "sim:lwa4p", "--duration", "0.3"]),
        // Six joints at 1 kHz do not fit classic CAN (`modrob bus-budget`): 250 Hz.
        capture(&dir, "classic", &["run", "--bus", "sim:lwa4p", "--duration", "0.3", "--classic", "--rate", "250"]),
        // Elastic joints: on CAN FD one 16-byte frame each, on classic CAN feedback + motor feedback.
        capture(
            &dir,
            "elastic",
            &["run", "--bus", "sim:tum2r/A", "--controller", "idpb", "--trajectory", "sin2", "--duration", "0.3"],
        ),
        capture(
            &dir,
            "elastic-classic",
            &[
                "run",
                "--bus",
                "sim:tum2r/A",
                "--controller",
                "idpb",
                "--trajectory",
                "sin2",
                "--duration",
                "0.3",
                "--classic",
                "--rate",
                "500",
            ],
        ),
    ];
    let root = repo();
    let out = Command::new(&python)
        .arg(root.join("protocol/tools/dbc_decode_check.py"))
        .arg("--dbc")
        .arg(root.join("protocol/modrob.dbc"))
        .args(&logs)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}");
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    // Every kind of traffic of a run is in the captures.
    for kind in [
        "discovery command",
        "discovery reply",
        "nmt",
        "heartbeat",
        "transfer request",
        "transfer response",
        "upload segment",
        "download segment",
        "sync",
        "command classic",
        "command fd",
        "feedback",
        "elastic feedback",
        "motor feedback",
        "drive control",
    ] {
        assert!(text.lines().any(|l| l.starts_with(kind)), "no {kind} frames in the captures:\n{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// (time s, identifier) of every frame of an ASC file (classic `t 1 ID Rx d …`, FD
/// `t CANFD 1 Rx ID …`).
fn asc_frames(text: &str) -> Vec<(f64, String)> {
    text.lines()
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            let t: f64 = w.first()?.parse().ok()?;
            match w.get(1..5)? {
                ["CANFD", _, "Rx", id] => Some((t, id.to_string())),
                [_, id, "Rx", _] => Some((t, id.to_string())),
                _ => None,
            }
        })
        .collect()
}

#[test]
fn captures_convert_with_log2asc_frame_for_frame_with_their_times() {
    if Command::new("log2asc").arg("-?").output().is_err() {
        return skip("no log2asc (Debian package can-utils)");
    }
    let dir = std::env::temp_dir().join(format!("modrob-cli-asc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = capture(&dir, "fd", &["run", "--bus", "sim:lwa4p", "--duration", "0.2"]);
    let asc = dir.join("fd.asc");
    let out = Command::new("log2asc").arg("-I").arg(&log).arg("-O").arg(&asc).arg("vcan0").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let records = sim::bus::candump::parse_log(&std::fs::read_to_string(&log).unwrap()).unwrap();
    let text = std::fs::read_to_string(&asc).unwrap();
    let frames = asc_frames(&text);
    assert_eq!(frames.len(), records.len(), "frames out of log2asc vs in");
    assert_eq!(text.matches("base hex").count(), 1, "one ASC header, not one per frame");
    // Epoch seconds, as candump writes them (log2asc takes 0 s for "no frame yet").
    assert!(records[0].t_us > 1_000_000_000 * 1_000_000, "{}", records[0].t_us);
    for (r, (t, id)) in records.iter().zip(&frames) {
        let rel = (r.t_us - records[0].t_us) as f64 * 1e-6;
        assert!((t - rel).abs() < 1.5e-6, "{t} s in the ASC, {rel} s in the capture");
        let want = format!("{:X}", r.frame.standard_id().unwrap());
        assert_eq!(id.trim_start_matches('0'), want.trim_start_matches('0'));
    }
    eprintln!("log2asc: {} frames in, {} out, last at {:.6} s", records.len(), frames.len(), frames.last().unwrap().0);
    let _ = std::fs::remove_dir_all(&dir);
}
