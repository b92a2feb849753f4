//! Bad input from files (issue 15.4): every parser of an outside file — catalog and assembly TOML,
//! trajectory and task CSV, gains TOML, gain schedules, re-assembly scripts, MCAP logs, the
//! trusted-makers file and (signed) record files — is fed
//! arbitrary bytes and mutations of a valid file (byte flips, deletions, duplications, inserted
//! structure characters). No input may panic; every refusal is an error with a message, and the
//! catalog's names the file it was given.
//!
//! Cases per parser: `MODROB_FUZZ_CASES` (default 300, what CI runs; the long run is
//! `MODROB_FUZZ_CASES=100000 cargo test --release -p modrob --test fuzz_inputs`).

use modrob::control::gains::Gains;
use modrob::control::schedule::GainSchedule;
use modrob::control::trajectory::{Blend, TaskViaPoints, ViaPoints};
use modrob::coordinator::reassemble::Script;
use modrob::model::catalog::{parse_assembly, parse_catalog};
use modrob::telemetry::{read_mcap, Recorder, Sample};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

fn cases() -> u32 {
    std::env::var("MODROB_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300)
}

/// A mutation of `seed`: up to 8 edits, each a flipped byte, a deleted or duplicated range, or an
/// inserted character that matters to the format.
fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let edit =
        (0u8..4, any::<prop::sample::Index>(), 1usize..64, prop::sample::select(&b"[]{}=,\"#\n.-0e9\x00\xff"[..]));
    prop::collection::vec(edit, 1..8).prop_map(move |edits| {
        let mut b = seed.clone();
        for (kind, at, len, ch) in edits {
            if b.is_empty() {
                b.push(ch);
                continue;
            }
            let i = at.index(b.len());
            let j = (i + len).min(b.len());
            match kind {
                0 => b[i] ^= 1 << (len % 8),
                1 => {
                    b.drain(i..j);
                }
                2 => {
                    let dup: Vec<u8> = b[i..j].to_vec();
                    b.splice(i..i, dup);
                }
                _ => b.insert(i, ch),
            }
        }
        b
    })
}

/// Runs `check` on arbitrary bytes and on mutations of every seed.
fn fuzz(name: &str, seeds: &[Vec<u8>], check: impl Fn(&[u8])) {
    let cfg = Config { cases: cases(), failure_persistence: None, ..Config::default() };
    let mut runner = TestRunner::new(cfg.clone());
    runner
        .run(&prop::collection::vec(any::<u8>(), 0..512), |b| {
            check(&b);
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{name}, arbitrary bytes: {e}"));
    for (k, seed) in seeds.iter().enumerate() {
        let mut runner = TestRunner::new(cfg.clone());
        runner
            .run(&mutated(seed.clone()), |b| {
                check(&b);
                Ok(())
            })
            .unwrap_or_else(|e| panic!("{name}, mutations of seed {k}: {e}"));
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

const CATALOGS: [&str; 4] = [
    include_str!("../catalogs/lwa4p.toml"),
    include_str!("../catalogs/kit.toml"),
    include_str!("../catalogs/tum2r.toml"),
    include_str!("../catalogs/mixed7.toml"),
];

#[test]
fn catalog_and_assembly_toml_never_panic_and_errors_name_the_file() {
    let seeds: Vec<Vec<u8>> = CATALOGS.iter().map(|c| c.as_bytes().to_vec()).collect();
    fuzz("catalog", &seeds, |b| {
        if let Err(e) = parse_catalog(&text(b), "fuzz.toml") {
            let msg = e.to_string();
            assert!(msg.contains("fuzz.toml"), "the error does not name the file: {msg}");
        }
    });
    let assembly =
        b"name = \"arm\"\ncatalog = \"lwa4p\"\nmodules = [\"lwa4p-base\", \"lwa4p-shoulder\", \"lwa4p-elbow@0#7\"]\n"
            .to_vec();
    fuzz("assembly", &[assembly], |b| {
        if let Err(e) = parse_assembly(&text(b), "arm.toml") {
            assert!(!e.to_string().is_empty());
        }
    });
}

#[test]
fn trajectory_task_gains_schedule_and_script_files_never_panic() {
    let traj = b"t,q1,q2,q3\n0,0,0,0\n1.5,0.5,-,0.2\n3,0,0.1,0\n".to_vec();
    fuzz("trajectory CSV", &[traj], |b| {
        if let Err(e) = ViaPoints::from_csv(&text(b), Blend::Quintic) {
            assert!(!e.to_string().is_empty());
        }
    });
    let task = b"t,x,y,z,qw,qx,qy,qz\n0,0.5,0,0.4,1,0,0,0\n2,0.5,0.1,0.4,1,0,0,0\n".to_vec();
    fuzz("task CSV", &[task], |b| {
        if let Err(e) = TaskViaPoints::from_csv(&text(b)) {
            assert!(!e.to_string().is_empty());
        }
    });
    let gains =
        b"[id]\nomega_n = 35.0\nzeta = 0.65\n[pb]\nk = 42.0\nweighted = true\n[idpb]\nlambda = [9.0, 9.0]\n".to_vec();
    fuzz("gains TOML", &[gains], |b| {
        if let Err(e) = Gains::from_toml(&text(b)) {
            assert!(!e.is_empty());
        }
    });
    let schedule = b"time_s,gain,factor\n4.0,lambda,0.75\n8.0,lambda,0.5\n".to_vec();
    fuzz("gain schedule", &[schedule], |b| {
        if let Err(e) = GainSchedule::from_csv(&text(b)) {
            assert!(!e.to_string().is_empty());
        }
    });
    let script = b"2.0 swap 7 kit:kit-link-straight   # joint -> link\n3.0 unplug 5\n3.5 plug 8\n".to_vec();
    fuzz("re-assembly script", &[script], |b| {
        if let Err(e) = Script::parse(&text(b)) {
            assert!(!e.to_string().is_empty());
        }
    });
}

/// The trusted-makers file (errors name the file) and record files as `record show` reads them
/// (a signed record: envelope and signature block; errors name the part that is wrong). A
/// mutated record that still decodes is checked for its signature too: it must not verify
/// unless the bytes are the original ones.
#[test]
fn trusted_makers_files_and_signed_records_never_panic() {
    use modrob::coordinator::trust::{entry, parse_trusted_makers, test_maker_public_key};
    let makers = (entry("ACME", &test_maker_public_key()) + &entry("Other \"x\"", &[0x11; 32])).into_bytes();
    fuzz("trusted-makers TOML", &[makers], |b| {
        if let Err(e) = parse_trusted_makers(&text(b), "makers.toml") {
            assert!(e.contains("makers.toml"), "the error does not name the file: {e}");
        }
    });
    let (_, envelope) = modrob::cli::record_cmd::encode_record("lwa4p", "lwa4p-elbow", 3).unwrap();
    let maker = modrob::coordinator::records::MakerKey([0x42; 32]);
    let signed = modrob::cli::record_cmd::signed(&envelope, &maker);
    let public = maker.signing_public_key();
    fuzz("record file", &[signed.clone(), envelope], |b| match modrob::cli::record_cmd::decode_bytes(b) {
        Err(e) => assert!(!e.is_empty()),
        Ok(_) => {
            if let Ok((env, Some(block))) = protocol::record::signature::split(b) {
                let verifies = protocol::record::signature::verify(&public, env, &block);
                assert_eq!(verifies, b == signed.as_slice(), "a changed record verified");
            }
        }
    });
}

#[test]
fn mutated_mcap_logs_are_errors_naming_the_file_never_panics() {
    let dir = std::env::temp_dir().join(format!("modrob-fuzz-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.mcap");
    let rec = Recorder::new(Some(&good), None, false).unwrap();
    for k in 0..20 {
        let mut s = Sample::zero(2);
        s.t = k as f64 * 1e-3;
        s.cycle = k;
        s.q[0] = 0.1 * k as f64;
        rec.push(&s);
    }
    rec.finish().unwrap();
    let seed = std::fs::read(&good).unwrap();
    assert_eq!(read_mcap(&good).unwrap().len(), 20);
    let path = dir.join("fuzz.mcap");
    fuzz("MCAP", &[seed], |b| {
        std::fs::write(&path, b).unwrap();
        if let Err(e) = read_mcap(&path) {
            let msg = e.to_string();
            assert!(msg.contains("fuzz.mcap"), "the error does not name the file: {msg}");
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
}
