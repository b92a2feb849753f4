//! `modrob soak` as CI runs it (issue 15.3): 10⁴ control cycles on the emulated lwa4p under a
//! seeded random schedule of the fault matrix's faults. No segment panics, every fault reaches
//! the end state the matrix specifies, the resident memory after warm-up does not grow by 1 MiB,
//! and the JSON names what was drawn. (The 10⁶-cycle figures of the README come from the same
//! command with `--cycles 1000000`.)

use serde_json::Value;
use std::process::Command;

#[test]
fn a_ten_thousand_cycle_soak_reaches_every_specified_end_state_without_panics_or_growth() {
    let out = Command::new(env!("CARGO_BIN_EXE_modrob"))
        .args(["soak", "--assembly", "lwa4p", "--cycles", "10000", "--segment-cycles", "2500", "--seed", "1", "--json"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let j: Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert!(out.status.success(), "{j}\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!((j["cycles"].as_u64(), j["segments"].as_u64()), (Some(10_000), Some(4)), "{j}");
    assert_eq!((j["panics"].as_u64(), j["unspecified"].as_u64()), (Some(0), Some(0)), "{j}");
    let faults = j["faults"].as_object().unwrap();
    let drawn: u64 = faults.values().map(|f| f["count"].as_u64().unwrap()).sum();
    assert_eq!(drawn, 4, "{j}");
    for (name, f) in faults {
        assert_eq!(f["reached"], f["count"], "{name}: {f}");
        assert!(!f["end_state"].as_str().unwrap().is_empty());
    }
    if let Some(g) = j["rss_growth_kib"].as_i64() {
        assert!(g < 1024, "resident memory grew by {g} KiB");
    }
}

/// Bad arguments are errors with exit code 2 naming the argument.
#[test]
fn soak_refuses_short_segments_and_unknown_assemblies() {
    let run = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_modrob")).args(args).output().unwrap();
    let o = run(&["soak", "--segment-cycles", "100"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--segment-cycles 100"));
    let o = run(&["soak", "--assembly", "nope", "--cycles", "2000", "--segment-cycles", "2000"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"), "{}", String::from_utf8_lossy(&o.stderr));
}
