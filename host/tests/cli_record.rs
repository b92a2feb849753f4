//! Provisioning a module's record through the binary: `modrob record encode` writes a catalog
//! module's record exactly as the firmware stores it, `modrob record show` decodes every field back
//! (and names what is wrong with a corrupt file, exit code 2), `modrob write-record` puts a
//! record into a module of the emulated arm. The `sim:` emulator lives inside one `modrob`
//! process, so a second process (`modrob discover`) starts a fresh arm: that a fresh discovery
//! uploads the written record is checked inside `write-record` itself (it rediscovers the chain
//! and its JSON carries the uploaded record) and, through the library, by
//! `coordinator::records::tests::provision_writes_module_k_counted_from_1_and_a_fresh_discovery_uploads_it`.

use modrob::model::catalog;
use protocol::ModuleRecord;
use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

/// The maker key of these tests (64 hex digits), given to `record encode` through
/// `$MODROB_MAKER_KEY`.
const MAKER: &str = "1111111111111111111111111111111111111111111111111111111111111111";

/// Runs `modrob ARGS` with none of the maker-key and trusted-makers variables set, except that
/// `record encode` gets [`MAKER`] (it signs with it).
fn modrob(args: &[&str]) -> Output {
    modrob_with(args, args.starts_with(&["record", "encode"]).then_some(MAKER))
}

/// Runs `modrob ARGS` with `$MODROB_MAKER_KEY` = `maker_key` (unset for `None`) and no other
/// maker-key or trusted-makers variable.
fn modrob_with(args: &[&str], maker_key: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_modrob"));
    c.args(args);
    for v in ["MODROB_MAKER_KEY", "MODROB_MAKER_KEY_FILE", "MODROB_TRUSTED_MAKERS"] {
        c.env_remove(v);
    }
    if let Some(k) = maker_key {
        c.env("MODROB_MAKER_KEY", k);
    }
    c.output().unwrap()
}

/// `modrob record encode --catalog CATALOG --module MODULE --serial SERIAL -o OUT [EXTRA…]`.
fn encode(catalog: &str, module: &str, serial: &str, out: &str, extra: &[&str]) -> Output {
    let mut args = vec!["record", "encode", "--catalog", catalog, "--module", module, "--serial", serial, "-o", out];
    args.extend_from_slice(extra);
    modrob(&args)
}

/// Asserts that `out` is a usage refusal (exit code 2) whose message contains `needle`.
fn assert_refused(out: &Output, needle: &str) {
    assert_refused_naming(out, &[needle]);
}

/// Asserts that `out` is a usage refusal (exit code 2) whose message contains every `needle`.
fn assert_refused_naming(out: &Output, needles: &[&str]) {
    assert_eq!(out.status.code(), Some(2), "{}", stderr(out));
    for needle in needles {
        assert!(stderr(out).contains(needle), "expected {needle:?} in: {}", stderr(out));
    }
}

/// Bytes of the maker's signature block after the record envelope.
const SIG: usize = protocol::record::signature::SIGNATURE_BLOCK_LEN;

/// A scratch directory of one test, removed when the test ends (passed or not).
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("modrob-cli-record-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

fn json(out: &Output) -> Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}\n{}", String::from_utf8_lossy(&out.stderr)))
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn catalog_record(module: &str, serial: u32) -> ModuleRecord {
    catalog::builtin_catalog("lwa4p").unwrap().module(module).unwrap().data.record(serial)
}

#[test]
fn encode_then_show_round_trips_every_field_of_the_catalog_module() {
    let dir = TempDir::new("roundtrip");
    let file = dir.join("elbow.rec");
    let f = file.to_str().unwrap();
    let enc = encode("lwa4p", "lwa4p-elbow", "3003", f, &["--json"]);
    assert!(enc.status.success(), "{}", stderr(&enc));
    let want = catalog_record("lwa4p-elbow", 3003);
    let bytes = std::fs::read(&file).unwrap();
    let mut buf = [0u8; protocol::MAX_RECORD_LEN];
    let n = protocol::encode(&want, &mut buf).unwrap();
    assert_eq!(&bytes[..n], &buf[..n], "the file is the firmware's encoding of the catalog module");
    assert_eq!(bytes.len(), n + SIG, "followed by the maker's signature block");
    let e = json(&enc);
    assert_eq!(
        (e["module"].as_str(), e["type_id"].as_u64(), e["serial"].as_u64()),
        (Some("lwa4p-elbow"), Some(102), Some(3003))
    );
    assert_eq!(
        (e["bytes"].as_u64(), e["version"].as_u64(), e["units"].as_u64(), e["joints"].as_u64()),
        (Some((n + SIG) as u64), Some(3), Some(2), Some(2))
    );
    let crc = u32::from_le_bytes(bytes[n - 4..n].try_into().unwrap());
    assert_eq!(e["crc"], format!("{crc:#010x}"));

    let show = modrob(&["record", "show", f, "--json"]);
    assert!(show.status.success(), "{}", stderr(&show));
    let s = json(&show);
    let decoded: ModuleRecord = serde_json::from_value(s["record"].clone()).unwrap();
    assert_eq!(decoded, want, "every field round-trips");
    assert_eq!(
        (s["bytes"].as_u64(), s["joints"].as_u64(), s["crc"].clone()),
        (Some((n + SIG) as u64), Some(2), e["crc"].clone())
    );
    assert_eq!(s["signature"]["key_id"], e["signed_by"]);
    assert_eq!(
        (s["signature"]["maker"].clone(), s["signature"]["verified"].clone()),
        (Value::Null, Value::Bool(false))
    );
    assert_eq!(s["problems"], serde_json::json!([]));

    let text = modrob(&["record", "show", f]);
    assert!(text.status.success());
    let t = String::from_utf8_lossy(&text.stdout);
    assert!(
        t.starts_with("lwa4p-elbow (type 102, serial 3003, revision 0)")
            && t.contains("viscous 17.89")
            && t.trim_end().ends_with("valid"),
        "{t}"
    );

    // Without -o into a pipe: the same bytes on stdout.
    let piped = modrob(&["record", "encode", "--catalog", "lwa4p", "--module", "lwa4p-elbow", "--serial", "3003"]);
    assert!(piped.status.success(), "{}", stderr(&piped));
    assert_eq!(piped.stdout, bytes);
    let no_o =
        modrob(&["record", "encode", "--catalog", "lwa4p", "--module", "lwa4p-elbow", "--serial", "3", "--json"]);
    assert_refused(&no_o, "give -o FILE");
}

/// `record encode --blob` writes the provisioning blob of exactly the record `record encode`
/// writes (what the node moves into its store on first boot, firmware/ci.sh's QEMU runs); `record
/// show` reads the record inside it; a corrupted blob fails naming the blob's CRC.
#[test]
fn encode_blob_wraps_the_same_record_and_show_reads_it_and_names_a_corrupt_blob() {
    let dir = TempDir::new("blob");
    let (rec, blob) = (dir.join("wrist.rec"), dir.join("wrist.blob"));
    let args = |out: &PathBuf, blob: bool| {
        let mut a = vec!["record", "encode", "--catalog", "lwa4p", "--module", "lwa4p-wrist", "--serial", "4004", "-o"];
        a.push(out.to_str().unwrap());
        a.push("--json");
        if blob {
            a.push("--blob");
        }
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let run = |a: Vec<String>| modrob(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run(args(&rec, false)).status.success());
    let enc = run(args(&blob, true));
    assert!(enc.status.success(), "{}", stderr(&enc));
    let e = json(&enc);
    let (r, b) = (std::fs::read(&rec).unwrap(), std::fs::read(&blob).unwrap());
    assert_eq!(
        (e["format"].as_str(), e["file_bytes"].as_u64(), e["bytes"].as_u64()),
        (Some("blob"), Some(b.len() as u64), Some(r.len() as u64))
    );
    let parsed = protocol::provision::parse_blob(&b).unwrap();
    assert_eq!((parsed.record, parsed.serial), (&r[..], 4004));
    let show = modrob(&["record", "show", blob.to_str().unwrap(), "--json"]);
    assert!(show.status.success(), "{}", stderr(&show));
    assert_eq!(json(&show)["record"]["identity"]["serial"], 4004);
    let mut bad = b.clone();
    bad[12] ^= 0x40;
    std::fs::write(&blob, &bad).unwrap();
    let show = modrob(&["record", "show", blob.to_str().unwrap()]);
    assert_refused(&show, "not a valid provisioning blob: blob CRC-32");
}

#[test]
fn a_corrupt_or_truncated_record_fails_naming_what_is_wrong() {
    let dir = TempDir::new("corrupt");
    let file = dir.join("shoulder.rec");
    let f = file.to_str().unwrap();
    let enc = encode("lwa4p", "lwa4p-shoulder", "2", f, &[]);
    assert!(enc.status.success(), "{}", stderr(&enc));
    let good = std::fs::read(&file).unwrap();
    let bad = dir.join("bad.rec");
    let b = bad.to_str().unwrap();
    let show = |bytes: &[u8]| {
        std::fs::write(&bad, bytes).unwrap();
        let out = modrob(&["record", "show", b]);
        assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stdout));
        stderr(&out)
    };
    // One byte changed: the CRC says so.
    let mut m = good.clone();
    m[60] ^= 0x01;
    let e = show(&m);
    assert!(
        e.contains(&format!(
            "error: {b}: not a valid record: CRC (the 4 bytes after the payload): record CRC mismatch"
        )),
        "{e}"
    );
    // One byte changed and the CRC recomputed: the field is named (unit 0's kind tag).
    let unit0 = 3 + 4 + good[3 + 3] as usize + 1;
    let mut m = good.clone();
    m[unit0] = 7;
    let len = m.len() - SIG;
    let crc = protocol::record::RECORD_CRC.checksum(&m[..len - 4]);
    m[len - 4..len].copy_from_slice(&crc.to_le_bytes());
    let e = show(&m);
    assert!(
        e.contains(&format!("payload: unit 0, kind (0 joint, 1 link) at byte {unit0}: tag 7, at most 1 is defined")),
        "{e}"
    );
    // Truncated, empty, a wrong version byte.
    assert!(show(&good[..good.len() - 10]).contains("payload length (bytes 1–2)"));
    assert!(show(&[]).contains("length: 0 bytes"));
    let mut m = good.clone();
    m[0] = 0;
    assert!(show(&m).contains("version (byte 0): unknown record version 0"));
    // A damaged signature block.
    let mut m = good.clone();
    let at = m.len() - SIG;
    m[at] = b'X';
    assert!(show(&m).contains("signature block (after the CRC)"), "{}", show(&m));
    let missing = modrob(&["record", "show", dir.join("none.rec").to_str().unwrap()]);
    assert_refused(&missing, "none.rec");
}

#[test]
fn unknown_module_types_and_bad_serials_are_clear_errors() {
    let unknown = encode("lwa4p", "lwa4p-knee", "1", "/dev/null", &[]);
    assert_refused_naming(&unknown, &["--module lwa4p-knee: no such module type in catalog `lwa4p`", "lwa4p-elbow"]);
    let cat = encode("no-such", "x", "1", "/dev/null", &[]);
    assert_refused(&cat, "unknown catalog `no-such`");
    for serial in ["4294967296", "-1", "twelve"] {
        let out = encode("lwa4p", "lwa4p-elbow", serial, "/dev/null", &[]);
        assert_eq!(out.status.code(), Some(2), "{serial}");
        assert!(stderr(&out).contains(&format!("'{serial}'")) && stderr(&out).contains("--serial"), "{}", stderr(&out));
    }
}

#[test]
fn write_record_puts_a_modified_catalog_module_into_the_emulated_arm_and_a_fresh_discovery_uploads_it() {
    let dir = TempDir::new("write");
    // The lwa4p catalog with the elbow's first joint's viscous friction changed.
    let text = include_str!("../catalogs/lwa4p.toml");
    let old = "rotor_inertia = 5.23e-5, viscous = 17.89, coulomb = 6.84";
    assert_eq!(text.matches(old).count(), 1);
    let cat = dir.join("lwa4p-refit.toml");
    std::fs::write(&cat, text.replace(old, "rotor_inertia = 5.23e-5, viscous = 20.5, coulomb = 6.84")).unwrap();
    let rec = dir.join("elbow.rec");
    let r = rec.to_str().unwrap();
    let enc = encode(cat.to_str().unwrap(), "lwa4p-elbow", "3", r, &[]);
    assert!(enc.status.success(), "{}", stderr(&enc));

    // Before: discover sees the catalog value on module 3 (index 2).
    let before = modrob(&["discover", "--bus", "sim:lwa4p", "--json"]);
    assert!(before.status.success(), "{}", stderr(&before));
    let d = json(&before);
    assert_eq!((d["modules"][2]["name"].as_str(), d["modules"][2]["serial"].as_u64()), (Some("lwa4p-elbow"), Some(3)));

    let out = modrob(&["write-record", "--bus", "sim:lwa4p", "--module", "3", "--record", r, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let w = json(&out);
    assert_eq!((w["module"].as_u64(), w["index"].as_u64(), w["serial"].as_u64()), (Some(3), Some(2), Some(3)));
    assert_eq!(w["changed"], true);
    let after: ModuleRecord = serde_json::from_value(w["rediscovered"].clone()).unwrap();
    let protocol::Unit::Joint { unit, .. } = &after.units[0] else { panic!("unit 0 is a joint") };
    assert_eq!(unit.drive.viscous, 20.5);
    let mut want = catalog_record("lwa4p-elbow", 3);
    if let protocol::Unit::Joint { unit, .. } = &mut want.units[0] {
        unit.drive.viscous = 20.5;
    }
    assert_eq!(after, want, "the fresh discovery uploads exactly the file's record");

    // Refusals: the wrong serial (module 2 has serial 2), a module beyond the chain.
    let wrong = modrob(&["write-record", "--bus", "sim:lwa4p", "--module", "2", "--record", r]);
    assert_refused_naming(&wrong, &["has serial 2, the record serial 3", "--serial 2"]);
    let beyond = modrob(&["write-record", "--bus", "sim:lwa4p", "--module", "9", "--record", r]);
    assert_refused(&beyond, "--module 9: the chain has 5 module(s)");
}

/// `record encode` signs with the maker key (and refuses without one unless `--unsigned`),
/// `record public-key` prints the maker's trusted-makers entry, `record show --trusted-makers`
/// names the maker and verifies, and a record altered after signing (its CRC recomputed, so only
/// the signature can tell) is reported as not verifying, exit code 1.
#[test]
fn encode_signs_show_verifies_against_trusted_makers_and_names_an_altered_record() {
    let dir = TempDir::new("sign");
    let (rec, makers) = (dir.join("elbow.rec"), dir.join("makers.toml"));
    let (r, mk) = (rec.to_str().unwrap(), makers.to_str().unwrap());
    let encode = ["record", "encode", "--catalog", "lwa4p", "--module", "lwa4p-elbow", "--serial", "3", "-o", r];
    let enc = modrob(&encode);
    assert!(enc.status.success(), "{}", stderr(&enc));
    assert!(stderr(&enc).contains("signed by maker key "), "{}", stderr(&enc));
    let out = modrob_with(&encode, None);
    assert_refused_naming(&out, &["needs the maker key to sign the record", "--unsigned"]);
    assert!(std::fs::read(&rec).unwrap().len() > SIG, "the refused command left the signed file alone");

    let key_file = dir.join("maker.key");
    std::fs::write(&key_file, MAKER).unwrap();
    let pk = modrob(&["record", "public-key", "--name", "ACME modules", "--maker-key", key_file.to_str().unwrap()]);
    assert!(pk.status.success(), "{}", stderr(&pk));
    let entry = String::from_utf8_lossy(&pk.stdout).into_owned();
    assert!(entry.starts_with("[[maker]]\nname = \"ACME modules\"\npublic_key = \""), "{entry}");
    std::fs::write(&makers, &entry).unwrap();
    let show = modrob(&["record", "show", r, "--trusted-makers", mk]);
    let t = String::from_utf8_lossy(&show.stdout);
    assert!(show.status.success() && t.contains("verifies, signed by ACME modules"), "{t}");
    let test = modrob(&["record", "public-key", "--test-maker"]);
    assert!(String::from_utf8_lossy(&test.stdout).contains("name = \"built-in TEST maker\""));
    assert_ne!(test.stdout, pk.stdout);

    // Altered after signing: the viscous friction 17.89 changed in its lowest mantissa bit and
    // the CRC recomputed.
    let mut m = std::fs::read(&rec).unwrap();
    let end = m.len() - SIG - 4;
    let at = m.windows(4).position(|w| w == 17.89f32.to_le_bytes()).expect("the viscous friction");
    m[at] ^= 0x01;
    let crc = protocol::record::RECORD_CRC.checksum(&m[..end]);
    m[end..end + 4].copy_from_slice(&crc.to_le_bytes());
    std::fs::write(&rec, &m).unwrap();
    let show = modrob(&["record", "show", r, "--trusted-makers", mk]);
    let t = String::from_utf8_lossy(&show.stdout);
    assert_eq!(show.status.code(), Some(1), "{t}");
    assert!(t.contains("of ACME modules: DOES NOT VERIFY"), "{t}");

    let unsigned = [&encode[..], &["--unsigned", "--json"]].concat();
    let uns = modrob(&unsigned);
    assert_eq!(uns.status.code(), Some(2), "the maker key is set for encode: --unsigned alone is contradictory");
    let out = modrob_with(&unsigned, None);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(json(&out)["signed_by"], Value::Null);
    let show = modrob(&["record", "show", r]);
    assert!(String::from_utf8_lossy(&show.stdout).contains("signature: none (UNSIGNED"));
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[[maker]]\nname = \"x\"\npublic_key = \"00\"\n").unwrap();
    let show = modrob(&["record", "show", r, "--trusted-makers", bad.to_str().unwrap()]);
    assert_refused(&show, "bad.toml: maker 1 (\"x\"): public_key: expected 64 hexadecimal digits");
}
