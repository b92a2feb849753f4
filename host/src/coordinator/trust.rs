//! Record authenticity on the coordinator: which makers' signatures it accepts
//! ([`protocol::record::signature`]), the trusted-makers file, and the check every uploaded record
//! passes ([`Trust::check`]).
//!
//! A record decides the controller, so a foreign node answering discovery with a forged record
//! (wrong masses, wrong limits) would make the arm unsafe. Every record a maker writes carries
//! the maker's Ed25519 signature; the coordinator accepts a record only if it is signed by a key
//! it trusts:
//!
//! * the makers of the **trusted-makers file** (`--trusted-makers FILE`, or the file named by
//!   `$MODROB_TRUSTED_MAKERS`; format below);
//! * the built-in **test maker** ([`test_maker_public_key`], the signer of the emulator's records,
//!   derived from the public `sim::emulator::TEST_MAKER_KEY`) — only on the in-process emulator
//!   ([`crate::coordinator::bus::CanBus::in_process_emulator`]); on any other bus (SocketCAN, a
//!   `unix:` socket to `modrob emulate`) it is trusted only when listed in the file, since anyone
//!   can sign with a public key.
//!
//! With `allow_unsigned` (`--allow-unsigned`) a record without a trusted signature (unsigned,
//! unknown maker, or a signature that does not verify) is accepted with a warning that names the
//! module and the reason — for the lab bench, never the default.
//!
//! # Trusted-makers file (TOML)
//!
//! ```toml
//! [[maker]]
//! name = "ACME modules"                     # shown in messages
//! public_key = "d75a9801…511a"              # 64 hexadecimal digits (Ed25519, RFC 8032)
//! ```
//!
//! `modrob record public-key` prints the entry of a maker key (or of the test maker).
use protocol::record::signature::{self, KeyId};
use std::path::Path;

/// Environment variable naming the trusted-makers file when `--trusted-makers` is not given.
pub const ENV_TRUSTED_MAKERS: &str = "MODROB_TRUSTED_MAKERS";
/// Name under which the built-in test maker appears in messages.
pub const TEST_MAKER_NAME: &str = "built-in TEST maker";

/// One maker whose record signatures are accepted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrustedMaker {
    /// Name shown in messages.
    pub name: String,
    /// Ed25519 public key.
    pub public_key: [u8; 32],
}

impl TrustedMaker {
    /// Its key id ([`signature::key_id`]).
    pub fn key_id(&self) -> KeyId {
        signature::key_id(&self.public_key)
    }
}

/// What the coordinator trusts (module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Trust {
    /// Makers from the trusted-makers file.
    pub makers: Vec<TrustedMaker>,
    /// Trust the built-in test maker on the in-process emulator (default `true`).
    pub test_maker_on_emulator: bool,
    /// Accept records without a trusted signature, with a warning (`--allow-unsigned`).
    pub allow_unsigned: bool,
}

impl Default for Trust {
    /// No maker from a file, the test maker on the in-process emulator only, unsigned refused.
    fn default() -> Self {
        Trust { makers: Vec::new(), test_maker_on_emulator: true, allow_unsigned: false }
    }
}

/// How a record passed [`Trust::check`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Authenticity {
    /// Signed by this trusted maker.
    Signed { maker: String },
    /// Not signed by a trusted maker, accepted because of `allow_unsigned`; the reason.
    Unverified { reason: String },
}

impl std::fmt::Display for Authenticity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Authenticity::Signed { maker } => write!(f, "signed by {maker}"),
            Authenticity::Unverified { reason } => write!(f, "NOT VERIFIED ({reason}; accepted by --allow-unsigned)"),
        }
    }
}

/// The test maker's public key: the signer of the emulator's records.
pub fn test_maker_public_key() -> [u8; 32] {
    signature::public_key(&protocol::auth::signing_seed(&test_maker_key()))
}

#[cfg(feature = "emulator")]
fn test_maker_key() -> protocol::auth::Key {
    sim::emulator::TEST_MAKER_KEY
}

/// The same bytes as `sim::emulator::TEST_MAKER_KEY` (a test pins them equal), for builds
/// without the emulator, which can still talk to `modrob emulate` over a socket.
#[cfg(not(feature = "emulator"))]
fn test_maker_key() -> protocol::auth::Key {
    *b"modrob TEST ONLY maker key, v1!!"
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl Trust {
    /// Checks the stored bytes of a record (envelope and optional signature block): `Ok` with how
    /// it passed, `Err` with why it is refused. `emulated`: the bus is the in-process emulator.
    pub fn check(&self, bytes: &[u8], emulated: bool) -> Result<Authenticity, String> {
        let reason = match self.verify(bytes, emulated) {
            Ok(maker) => return Ok(Authenticity::Signed { maker }),
            Err(r) => r,
        };
        if self.allow_unsigned {
            Ok(Authenticity::Unverified { reason })
        } else {
            Err(format!(
                "{reason}: refused (trust its maker with --trusted-makers FILE or ${ENV_TRUSTED_MAKERS}; `modrob record public-key` prints a maker's entry; --allow-unsigned accepts it anyway)"
            ))
        }
    }

    fn verify(&self, bytes: &[u8], emulated: bool) -> Result<String, String> {
        let (envelope, block) = signature::split(bytes).map_err(|e| format!("not a record: {e}"))?;
        let block = block.ok_or("the record is unsigned")?;
        let test = (self.test_maker_on_emulator && emulated)
            .then(|| TrustedMaker { name: TEST_MAKER_NAME.into(), public_key: test_maker_public_key() });
        let Some(maker) = self.makers.iter().chain(test.as_ref()).find(|m| m.key_id() == block.key_id) else {
            let hint = if block.key_id == signature::key_id(&test_maker_public_key()) {
                " (the built-in TEST maker's key: trusted only on the in-process emulator unless listed)"
            } else {
                ""
            };
            return Err(format!("signed by an untrusted maker key (id {}){hint}", hex(&block.key_id)));
        };
        if signature::verify(&maker.public_key, envelope, &block) {
            Ok(maker.name.clone())
        } else {
            Err(format!(
                "the signature does not verify with the key of {} (id {}): the record was altered after signing, or forged",
                maker.name,
                hex(&block.key_id)
            ))
        }
    }
}

/// Parses a trusted-makers file's text (module docs); `file` names it in errors, which also
/// name the entry (1-based) and the field.
pub fn parse_trusted_makers(text: &str, file: &str) -> Result<Vec<TrustedMaker>, String> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        #[serde(default)]
        maker: Vec<Entry>,
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Entry {
        name: String,
        public_key: String,
    }
    let f: File = toml::from_str(text).map_err(|e| format!("{file}: {}", e.message()))?;
    if f.maker.is_empty() {
        return Err(format!("{file}: no [[maker]] entry"));
    }
    let mut out: Vec<TrustedMaker> = Vec::new();
    for (i, e) in f.maker.into_iter().enumerate() {
        let at = |what: String| format!("{file}: maker {} ({:?}): {what}", i + 1, e.name);
        let t = e.public_key.trim();
        if t.len() != 64 || !t.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(at(format!("public_key: expected 64 hexadecimal digits, got {:?}", e.public_key)));
        }
        let mut key = [0u8; 32];
        for (j, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&t[2 * j..2 * j + 2], 16).map_err(|x| at(x.to_string()))?;
        }
        if !signature::is_public_key(&key) {
            return Err(at("public_key: not an Ed25519 public key (not a curve point)".into()));
        }
        if let Some(d) = out.iter().find(|m| m.public_key == key) {
            return Err(at(format!("public_key: the same key as maker {:?}", d.name)));
        }
        out.push(TrustedMaker { name: e.name.clone(), public_key: key });
    }
    Ok(out)
}

/// Reads a trusted-makers file.
pub fn load_trusted_makers(path: &Path) -> Result<Vec<TrustedMaker>, String> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("trusted-makers file {shown}: {e}"))?;
    parse_trusted_makers(&text, &format!("trusted-makers file {shown}"))
}

/// The trusted-makers entry of a maker with `public_key` (what `modrob record public-key` prints).
pub fn entry(name: &str, public_key: &[u8; 32]) -> String {
    format!("[[maker]]\nname = {}\npublic_key = \"{}\"\n", toml_string(name), hex(public_key))
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::record::signature::{append, sign};

    fn record_bytes(maker: Option<&[u8; 32]>) -> Vec<u8> {
        let rec = protocol::ModuleRecord {
            identity: protocol::Identity { serial: 9, ..Default::default() },
            units: Default::default(),
            alt_outputs: Default::default(),
        };
        let mut buf = [0u8; protocol::MAX_RECORD_LEN];
        let mut n = protocol::encode(&rec, &mut buf).unwrap();
        if let Some(m) = maker {
            let b = sign(&protocol::auth::signing_seed(m), &buf[..n]);
            n = append(&mut buf, n, &b).unwrap();
        }
        buf[..n].to_vec()
    }

    fn maker(name: &str, key: &[u8; 32]) -> TrustedMaker {
        TrustedMaker { name: name.into(), public_key: signature::public_key(&protocol::auth::signing_seed(key)) }
    }

    #[test]
    fn the_test_maker_is_the_emulators_and_trusted_on_the_in_process_emulator_only() {
        #[cfg(feature = "emulator")]
        assert_eq!(test_maker_key(), *b"modrob TEST ONLY maker key, v1!!");
        let bytes = record_bytes(Some(&test_maker_key()));
        let t = Trust::default();
        assert_eq!(t.check(&bytes, true), Ok(Authenticity::Signed { maker: TEST_MAKER_NAME.into() }));
        let e = t.check(&bytes, false).unwrap_err();
        assert!(e.contains("untrusted maker key") && e.contains("TEST maker"), "{e}");
        let listed = Trust { makers: vec![maker("test", &test_maker_key())], ..Trust::default() };
        assert_eq!(listed.check(&bytes, false), Ok(Authenticity::Signed { maker: "test".into() }));
        let off = Trust { test_maker_on_emulator: false, ..Trust::default() };
        assert!(off.check(&bytes, true).is_err());
    }

    #[test]
    fn unsigned_unknown_and_altered_records_are_refused_unless_allowed() {
        let acme = [5u8; 32];
        let t = Trust { makers: vec![maker("ACME", &acme)], ..Trust::default() };
        let good = record_bytes(Some(&acme));
        assert_eq!(t.check(&good, false), Ok(Authenticity::Signed { maker: "ACME".into() }));
        let unsigned = record_bytes(None);
        assert!(t.check(&unsigned, true).unwrap_err().starts_with("the record is unsigned: refused"));
        let other = record_bytes(Some(&[6u8; 32]));
        assert!(t.check(&other, false).unwrap_err().contains("untrusted maker key (id "));
        // Altered after signing: one payload byte changed and the CRC recomputed.
        let mut altered = good.clone();
        let end = altered.len() - signature::SIGNATURE_BLOCK_LEN - protocol::record::CRC_LEN;
        altered[end - 1] ^= 1;
        let crc = protocol::record::RECORD_CRC.checksum(&altered[..end]);
        altered[end..end + 4].copy_from_slice(&crc.to_le_bytes());
        assert!(t.check(&altered, false).unwrap_err().contains("does not verify with the key of ACME"));
        let lab = Trust { allow_unsigned: true, ..t.clone() };
        for b in [&unsigned, &other, &altered] {
            assert!(matches!(lab.check(b, false), Ok(Authenticity::Unverified { .. })));
        }
        assert_eq!(lab.check(&good, false), Ok(Authenticity::Signed { maker: "ACME".into() }));
    }

    #[test]
    fn trusted_makers_file_round_trips_and_errors_name_file_entry_and_field() {
        let k = signature::public_key(&[1u8; 32]);
        let text = entry("ACME \"modules\"", &k) + &entry("Other", &signature::public_key(&[2u8; 32]));
        let makers = parse_trusted_makers(&text, "f.toml").unwrap();
        assert_eq!(makers[0], TrustedMaker { name: "ACME \"modules\"".into(), public_key: k });
        assert_eq!(makers.len(), 2);
        let bad = |t: &str| parse_trusted_makers(t, "f.toml").unwrap_err();
        assert!(bad("").contains("f.toml: no [[maker]] entry"));
        assert!(bad("[[maker]]\nname = \"a\"\n").contains("f.toml"));
        let e = bad("[[maker]]\nname = \"a\"\npublic_key = \"12\"\n");
        assert!(e.contains("f.toml: maker 1 (\"a\"): public_key: expected 64 hexadecimal digits"), "{e}");
        let dup = entry("x", &k) + &entry("y", &k);
        assert!(bad(&dup).contains("maker 2 (\"y\"): public_key: the same key as maker \"x\""));
        assert!(bad("[[maker]]\nname = \"a\"\npublic_key = \"00\"\nextra = 1\n").contains("f.toml"));
    }
}
