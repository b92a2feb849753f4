//! `modrob record encode` / `show` / `public-key`: a module's record as a file, byte for byte
//! what the firmware keeps in flash ([`protocol::record`]: version, length, postcard payload,
//! CRC-32, then the maker's Ed25519 signature block, [`protocol::record::signature`]).
//! `encode` builds it from a catalog's module type and a serial with
//! [`ModuleData::record`](protocol::ModuleData::record) — the path the emulator flashes its modules
//! with — and signs it with the maker key; `show` decodes and validates one, naming the field of
//! any fault ([`protocol::record::locate_fault`]), and says who signed it; `public-key` prints
//! the trusted-makers entry a coordinator needs to accept a maker's records
//! ([`crate::coordinator::trust`]). `modrob write-record` puts a record file into a module.
use super::CmdResult;
use crate::coordinator::trust;
use crate::model::catalog;
use protocol::record::signature::{self, SignatureBlock};
use protocol::record::{locate_fault, DecodeError, CRC_LEN, HEADER_LEN};
use protocol::{ModuleRecord, Unit};
use serde_json::json;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// A module's record as the firmware stores it: build one from a catalog, or check one.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    #[command(subcommand)]
    pub command: RecordCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum RecordCommand {
    /// Write the record of one module (a module type of a catalog with a serial number) exactly
    /// as the firmware stores it in flash and serves it over CAN: `[version u8][payload length u16
    /// LE][postcard(ModuleData<f32>)][CRC-32 u32 LE]` followed by the maker's 75-byte Ed25519
    /// signature block (`"SG"`, version, key id, signature), signed with the signing key derived
    /// from the maker key (--maker-key FILE, $MODROB_MAKER_KEY or $MODROB_MAKER_KEY_FILE; or
    /// --unsigned). Put it into a module with `modrob write-record`.
    Encode(EncodeArgs),
    /// Decode and validate a record file: identity, then every unit's kinematics, dynamics,
    /// drive, limits, elasticity, stop reaction and Tab. 3.1 bounds. A file that is not a record
    /// (truncated, CRC, a malformed field) is an error naming the field, exit code 2; a record
    /// that decodes but fails validation lists its problems, exit code 1.
    Show(ShowArgs),
    /// Print the trusted-makers file entry (TOML `[[maker]]` with name and Ed25519 public key)
    /// of the maker key (--maker-key FILE, $MODROB_MAKER_KEY or $MODROB_MAKER_KEY_FILE), or of the
    /// emulator's built-in test maker (--test-maker). A coordinator accepts a record only if its
    /// signer is in the file it is given with --trusted-makers (or $MODROB_TRUSTED_MAKERS).
    PublicKey(PublicKeyArgs),
}

#[derive(Debug, clap::Args)]
pub struct PublicKeyArgs {
    /// The maker's name in the entry (shown in the coordinator's messages).
    #[arg(long, value_name = "NAME", default_value = "module maker")]
    pub name: String,
    /// The built-in TEST maker (the signer of the emulator's records; its key is public: trust
    /// it only for emulators, e.g. `modrob emulate` over a unix: socket).
    #[arg(long, conflicts_with = "maker_key")]
    pub test_maker: bool,
    #[command(flatten)]
    pub key: super::maker_key::MakerKeyArgs,
}

#[derive(Debug, clap::Args)]
pub struct EncodeArgs {
    /// A catalog file (TOML), or a built-in catalog's name (`lwa4p`, `kit`, …; `modrob
    /// assemblies` lists the built-in assemblies with their catalogs).
    #[arg(long, value_name = "FILE|NAME")]
    pub catalog: String,
    /// Module type: the `name` of one of the catalog's `[[modules]]` (e.g. `lwa4p-elbow`).
    #[arg(long, value_name = "TYPE")]
    pub module: String,
    /// Serial number of the physical module (0 … 4294967295). A module accepts only a record
    /// with its own serial.
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub serial: u32,
    /// Output file. Without it the record goes to stdout, which must then not be a terminal.
    #[arg(short = 'o', long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Write a provisioning blob instead of the bare record: the record wrapped for first boot
    /// from an image (`protocol::provision`: magic `MRPV`, version, length, record, CRC-32). Flash
    /// it at the board's blob address (README, "Provisioning a module"); the node moves the record
    /// into its store on first boot.
    #[arg(long)]
    pub blob: bool,
    /// Also write the module's service-mode key (HKDF-SHA256 of the maker key with the serial,
    /// 64 hex digits and a newline; file mode 0600) to FILE, for the factory / first-boot
    /// provisioning that programs it into the module's flash beside the record (firmware store
    /// key `ModuleKey`). A module gets its key only this way, never over the bus. Needs the
    /// maker key: --maker-key FILE, $MODROB_MAKER_KEY or $MODROB_MAKER_KEY_FILE.
    #[arg(long, value_name = "FILE")]
    pub key_out: Option<PathBuf>,
    #[command(flatten)]
    pub key: super::maker_key::MakerKeyArgs,
    /// Write the record without the maker's signature. A coordinator refuses it unless run with
    /// --allow-unsigned: for lab tests only.
    #[arg(long)]
    pub unsigned: bool,
    /// Print one JSON summary on stdout (needs `-o`): `{"catalog", "module", "type_id", "serial",
    /// "revision", "version", "bytes", "crc", "units", "joints", "output", "key_out", "format":
    /// "record" | "blob", "file_bytes", "signed_by": key id (16 hex digits) or null}` (`bytes`:
    /// the signed record's, `crc`: the envelope's; `file_bytes`: what was written).
    #[arg(long)]
    pub json: bool,
}

/// Writes `key` as 64 hex digits and a newline to `path`, readable by the owner only (Unix).
fn write_key_file(path: &Path, key: &protocol::auth::Key) -> std::io::Result<()> {
    let mut text: String = key.iter().map(|b| format!("{b:02x}")).collect();
    text.push('\n');
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
    o.open(path)?.write_all(text.as_bytes())
}

#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// The record file (as `modrob record encode` writes it).
    pub file: PathBuf,
    #[command(flatten)]
    pub trusted: super::trust_args::TrustedMakersArg,
    /// Print one JSON document: `{"file", "version", "bytes", "crc", "joints", "signature": null
    /// | {"key_id", "maker": name or null, "verified"}, "record": the decoded module data (field
    /// names of protocol::module_data), "problems": […]}`.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &RecordArgs) -> CmdResult {
    match &args.command {
        RecordCommand::Encode(a) => encode(a),
        RecordCommand::Show(a) => show(a),
        RecordCommand::PublicKey(a) => public_key(a),
    }
}

fn public_key(args: &PublicKeyArgs) -> CmdResult {
    let (name, key) = if args.test_maker {
        (trust::TEST_MAKER_NAME.to_string(), trust::test_maker_public_key())
    } else {
        let maker = args.key.explicit()?.ok_or(
            "needs the maker key: --maker-key FILE, $MODROB_MAKER_KEY (64 hex digits) or $MODROB_MAKER_KEY_FILE; or --test-maker",
        )?;
        (args.name.clone(), maker.signing_public_key())
    };
    print!("{}", trust::entry(&name, &key));
    Ok(ExitCode::SUCCESS)
}

/// The record of module type `module` of `catalog` (a file or a built-in name) with `serial`, and
/// its encoding. Errors name the catalog, the module type (listing the known ones) or the problem.
pub fn encode_record(catalog: &str, module: &str, serial: u32) -> Result<(ModuleRecord, Vec<u8>), String> {
    let cat = catalog::load_catalog(catalog).map_err(|e| format!("--catalog {catalog}: {e}"))?;
    let ty = cat.module(module).ok_or_else(|| {
        let known = cat.modules.iter().map(|m| m.name()).collect::<Vec<_>>().join(", ");
        format!("--module {module}: no such module type in catalog `{}` (module types: {known})", cat.name)
    })?;
    let record = ty.data.record(serial);
    if let Some(p) = problems(&record).first() {
        return Err(format!("--module {module}: the f32 record is invalid: {p}"));
    }
    let mut buf = [0u8; protocol::MAX_RECORD_LEN];
    let n = protocol::encode(&record, &mut buf).map_err(|e| format!("--module {module}: {e}"))?;
    Ok((record, buf[..n].to_vec()))
}

/// Every validation problem of `record` (`unit U, field = value: what`).
fn problems(record: &ModuleRecord) -> Vec<String> {
    let mut out = Vec::new();
    protocol::validate::validate_module(record, None, &mut |p| out.push(p.to_string()));
    out
}

/// The envelope's CRC-32 (of a record with or without its signature block; 0 if the bytes are
/// not a record).
fn trailer_crc(bytes: &[u8]) -> u32 {
    let env = signature::split(bytes).map_or(bytes, |(e, _)| e);
    match env.len() {
        n if n >= 4 => u32::from_le_bytes([env[n - 4], env[n - 3], env[n - 2], env[n - 1]]),
        _ => 0,
    }
}

/// `bytes` (an envelope) with `maker`'s signature block appended.
pub fn signed(bytes: &[u8], maker: &crate::coordinator::records::MakerKey) -> Vec<u8> {
    let block = signature::sign(&maker.signing_seed(), bytes);
    let mut out = bytes.to_vec();
    out.extend_from_slice(&block.to_bytes());
    out
}

fn encode(args: &EncodeArgs) -> CmdResult {
    let maker = args.key.explicit()?;
    if maker.is_none() && !args.unsigned {
        return Err("needs the maker key to sign the record: --maker-key FILE, $MODROB_MAKER_KEY (64 hex digits) or $MODROB_MAKER_KEY_FILE (or --unsigned: a coordinator refuses such a record unless run with --allow-unsigned)".into());
    }
    if args.unsigned && args.key_out.is_none() && maker.is_some() {
        return Err("--unsigned: the maker key is given (option or environment) but only --key-out would use it; drop --unsigned to sign".into());
    }
    if args.key_out.is_some() && maker.is_none() {
        return Err("--key-out: needs the maker key: --maker-key FILE, $MODROB_MAKER_KEY (64 hex digits) or $MODROB_MAKER_KEY_FILE".into());
    }
    let (record, envelope) = encode_record(&args.catalog, &args.module, args.serial)?;
    let bytes = match (&maker, args.unsigned) {
        (Some(m), false) => signed(&envelope, m),
        _ => envelope,
    };
    if bytes.len() > protocol::MAX_RECORD_LEN {
        return Err(format!(
            "--module {}: the signed record has {} bytes, a module holds at most {}",
            args.module,
            bytes.len(),
            protocol::MAX_RECORD_LEN
        )
        .into());
    }
    let file = if args.blob {
        let mut out = vec![0u8; protocol::provision::MAX_BLOB_LEN];
        let n = protocol::provision::encode_blob(&bytes, &mut out).map_err(|e| format!("provisioning blob: {e}"))?;
        out.truncate(n);
        out
    } else {
        bytes.clone()
    };
    if let (Some(path), Some(maker)) = (&args.key_out, &maker) {
        write_key_file(path, &maker.module_key(args.serial))
            .map_err(|e| format!("--key-out {}: {e}", path.display()))?;
    }
    match &args.output {
        Some(path) => std::fs::write(path, &file).map_err(|e| format!("-o {}: {e}", path.display()))?,
        None if args.json => {
            return Err("--json prints the summary on stdout: give -o FILE for the record".into());
        }
        None if std::io::stdout().is_terminal() => {
            return Err("the record is binary: give -o FILE, or redirect stdout to a file".into());
        }
        None => {
            let mut out = std::io::stdout().lock();
            out.write_all(&file)?;
            out.flush()?;
        }
    }
    let block = signature::split(&bytes).ok().and_then(|(_, b)| b);
    let signed_by = block.map(|b| hex(&b.key_id));
    let summary = format!(
        "{} (type {}, serial {}, revision {}): record version {}, {} bytes, CRC {:#010x}, {} unit(s), {} joint(s), {}",
        record.identity.name.as_str(),
        record.identity.type_id,
        record.identity.serial,
        record.identity.revision,
        bytes[0],
        bytes.len(),
        trailer_crc(&bytes),
        record.units.len(),
        record.joint_count(),
        signed_by.as_ref().map_or("UNSIGNED".to_string(), |id| format!("signed by maker key {id}"))
    );
    if args.json {
        let doc = json!({
            "catalog": args.catalog,
            "module": record.identity.name.as_str(),
            "type_id": record.identity.type_id,
            "serial": record.identity.serial,
            "revision": record.identity.revision,
            "version": bytes[0],
            "bytes": bytes.len(),
            "crc": format!("{:#010x}", trailer_crc(&bytes)),
            "units": record.units.len(),
            "joints": record.joint_count(),
            "output": args.output.as_ref().map(|p| p.display().to_string()),
            "format": if args.blob { "blob" } else { "record" },
            "file_bytes": file.len(),
            "key_out": args.key_out.as_ref().map(|p| p.display().to_string()),
            "signed_by": signed_by,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        // stdout may carry the record itself.
        eprintln!("{summary}");
    }
    Ok(ExitCode::SUCCESS)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Decodes one record (with or without its signature block); the error names the part of the
/// record that is wrong and the value.
pub fn decode_bytes(bytes: &[u8]) -> Result<ModuleRecord, String> {
    protocol::decode(bytes).map_err(|e| match e {
        DecodeError::TooShort { len } => {
            format!("length: {len} bytes, a record has at least {} (header and CRC)", HEADER_LEN + CRC_LEN)
        }
        DecodeError::UnknownVersion { .. } | DecodeError::OldBounds { .. } => format!("version (byte 0): {e}"),
        DecodeError::LengthMismatch { .. } => format!("payload length (bytes 1–2): {e}"),
        DecodeError::Crc { .. } => format!(
            "CRC (the {CRC_LEN} bytes after the payload): {e}; a byte of the {} bytes is changed, or the file is not a record",
            bytes.len()
        ),
        DecodeError::SignatureBlock => format!("signature block (after the CRC): {e}"),
        DecodeError::Payload | DecodeError::TrailingBytes { .. } => {
            let env = signature::split(bytes).map_or(bytes, |(env, _)| env);
            match env.get(HEADER_LEN..env.len().saturating_sub(CRC_LEN)).and_then(|p| locate_fault(env[0], p)) {
                Some(f) => format!("payload: {f}"),
                None => format!("payload: {e}"),
            }
        }
    })
}

/// Who signed `bytes` (a decodable record): `None` if unsigned, else the block, the name of the
/// trusted maker (of `makers`, or the built-in test maker) whose key id it names, and whether
/// the signature verifies with that maker's key.
fn signer(bytes: &[u8], makers: &[trust::TrustedMaker]) -> Option<(SignatureBlock, Option<String>, bool)> {
    let (env, block) = signature::split(bytes).ok()?;
    let block = block?;
    let test = trust::TrustedMaker { name: trust::TEST_MAKER_NAME.into(), public_key: trust::test_maker_public_key() };
    let maker = makers.iter().chain(std::iter::once(&test)).find(|m| m.key_id() == block.key_id);
    let verified = maker.is_some_and(|m| signature::verify(&m.public_key, env, &block));
    Some((block, maker.map(|m| m.name.clone()), verified))
}

fn signer_text(s: &Option<(SignatureBlock, Option<String>, bool)>) -> String {
    match s {
        None => "signature: none (UNSIGNED: a coordinator refuses it unless run with --allow-unsigned)".into(),
        Some((b, None, _)) => format!(
            "signature: Ed25519, maker key id {} (not in the trusted-makers file: --trusted-makers FILE)",
            hex(&b.key_id)
        ),
        Some((b, Some(name), true)) => {
            format!("signature: Ed25519, maker key id {}: verifies, signed by {name}", hex(&b.key_id))
        }
        Some((b, Some(name), false)) => format!(
            "signature: Ed25519, maker key id {} of {name}: DOES NOT VERIFY (altered after signing, or forged)",
            hex(&b.key_id)
        ),
    }
}

/// Reads and decodes a record file, or the record inside a provisioning blob (`record encode
/// --blob`, recognised by its magic `MRPV`); errors name the file.
pub fn read_record_file(path: &Path) -> Result<(Vec<u8>, ModuleRecord), String> {
    let mut bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if bytes.starts_with(&protocol::provision::BLOB_MAGIC) {
        let inner = protocol::provision::parse_blob(&bytes)
            .map_err(|e| format!("{}: not a valid provisioning blob: {e}", path.display()))?
            .record
            .to_vec();
        bytes = inner;
    }
    let record = decode_bytes(&bytes).map_err(|e| format!("{}: not a valid record: {e}", path.display()))?;
    Ok((bytes, record))
}

fn show(args: &ShowArgs) -> CmdResult {
    let makers = args.trusted.makers()?;
    let (bytes, record) = read_record_file(&args.file)?;
    let mut problems = problems(&record);
    let signer = signer(&bytes, &makers);
    if let Some((_, Some(name), false)) = &signer {
        problems.push(format!("signature: does not verify with the key of {name}"));
    }
    if args.json {
        let doc = json!({
            "file": args.file.display().to_string(),
            "version": bytes[0],
            "bytes": bytes.len(),
            "crc": format!("{:#010x}", trailer_crc(&bytes)),
            "joints": record.joint_count(),
            "signature": signer.as_ref().map(|(b, maker, verified)| json!({
                "key_id": hex(&b.key_id), "maker": maker, "verified": verified,
            })),
            "record": serde_json::to_value(&record)?,
            "problems": problems,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print!("{}", record_text(&record, &bytes));
        println!("{}", signer_text(&signer));
        if problems.is_empty() {
            println!("valid");
        } else {
            println!("{} problem(s):", problems.len());
            for p in &problems {
                println!("  {p}");
            }
        }
    }
    Ok(if problems.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// The human-readable record: identity, then every unit.
pub fn record_text(r: &ModuleRecord, bytes: &[u8]) -> String {
    use protocol::{Bound, Hold, Inertia, JointType, RigidBody, RigidBodyBounds};
    let id = &r.identity;
    let mut s = format!(
        "{} (type {}, serial {}, revision {}): record version {}, {} bytes, CRC {:#010x}\n",
        id.name.as_str(),
        id.type_id,
        id.serial,
        id.revision,
        bytes.first().copied().unwrap_or(0),
        bytes.len(),
        if bytes.len() >= 4 { trailer_crc(bytes) } else { 0 }
    );
    s += &format!(
        "{} unit(s), {} joint(s), {} output connector(s)\n",
        r.units.len(),
        r.joint_count(),
        r.connector_count()
    );
    let inertia = |i: &Inertia<f32>| format!("xx {} yy {} zz {} xy {} xz {} yz {}", i.xx, i.yy, i.zz, i.xy, i.xz, i.yz);
    let body = |b: &RigidBody<f32>| {
        format!(
            "mass {} kg, com [{}, {}, {}] m, inertia (about the origin) {} kg·m²",
            b.mass,
            b.com[0],
            b.com[1],
            b.com[2],
            inertia(&b.inertia)
        )
    };
    let bound = |b: &Bound<f32>| format!("[{}, {}]", b.lo, b.hi);
    let body_bounds = |b: &RigidBodyBounds<f32>| {
        let i = &b.inertia;
        format!(
            "mass {} kg, com [{}, {}, {}] m, inertia (about the COM) xx {} yy {} zz {} xy {} xz {} yz {} kg·m²",
            bound(&b.mass),
            bound(&b.com[0]),
            bound(&b.com[1]),
            bound(&b.com[2]),
            bound(&i.xx),
            bound(&i.yy),
            bound(&i.zz),
            bound(&i.xy),
            bound(&i.xz),
            bound(&i.yz)
        )
    };
    for (k, u) in r.units.iter().enumerate() {
        match u {
            Unit::Joint { unit, limits, elastic, bounds, stop } => {
                let (ty, q, tau) = match unit.joint_type {
                    JointType::Revolute => ("revolute", "rad", "N·m"),
                    JointType::Prismatic => ("prismatic", "m", "N"),
                };
                let part = |p: &protocol::PartKinematics<f32>| {
                    format!("a {} m, alpha {} rad, p {} m, n {} m, delta {} rad", p.a, p.alpha, p.p, p.n, p.delta)
                };
                let d = &unit.drive;
                s += &format!("unit {k}: joint ({ty})\n");
                s += &format!("  proximal       {}\n", part(&unit.proximal));
                s += &format!("  delta_j        {} rad\n", unit.delta_j);
                s += &format!("  distal         {}\n", part(&unit.distal));
                s += &format!("  proximal_body  {}\n", body(&unit.proximal_body));
                s += &format!("  distal_body    {}\n", body(&unit.distal_body));
                s += &format!(
                    "  drive          gear_ratio {}, torque_constant {} N·m/A, rotor_inertia {} kg·m², viscous {} {tau}·s/{q}, coulomb {} {tau}\n",
                    d.gear_ratio, d.torque_constant, d.rotor_inertia, d.viscous, d.coulomb
                );
                s += &format!(
                    "  limits         position [{}, {}] {q}, velocity_max {} {q}/s, torque_max {} {tau}, current_max {} A\n",
                    limits.position_min, limits.position_max, limits.velocity_max, limits.torque_max, limits.current_max
                );
                s += &match elastic {
                    None => "  elastic        none (rigid joint)\n".to_string(),
                    Some(e) => format!(
                        "  elastic        stiffness {} {tau}/{q}, link_damping {} {tau}·s/{q}\n",
                        e.stiffness, e.link_damping
                    ),
                };
                s += &format!(
                    "  stop           decelerate {} ms, damping {}, hold {}\n",
                    stop.decelerate_ms,
                    stop.damping,
                    match stop.hold {
                        Hold::Brake => "brake".to_string(),
                        Hold::Servo { kp, kd, time_ms } => format!("servo kp {kp}, kd {kd}, {time_ms} ms"),
                    }
                );
                match bounds {
                    None => s += "  bounds         none (exact)\n",
                    Some(b) => {
                        s += &format!("  bounds         proximal_body {}\n", body_bounds(&b.proximal_body));
                        s += &format!("                 distal_body {}\n", body_bounds(&b.distal_body));
                        s += &format!(
                            "                 drive viscous {}, coulomb {}, rotor_inertia {}\n",
                            bound(&b.drive.viscous),
                            bound(&b.drive.coulomb),
                            bound(&b.drive.rotor_inertia)
                        );
                    }
                }
            }
            Unit::Link { unit, bounds } => {
                let k_ = &unit.kinematics;
                s += &format!("unit {k}: link\n");
                s += &format!(
                    "  kinematics     a {} m, alpha {} rad, p {} m, n {} m, delta_in {} rad, delta_out {} rad\n",
                    k_.a, k_.alpha, k_.p, k_.n, k_.delta_in, k_.delta_out
                );
                s += &format!("  body           {}\n", body(&unit.body));
                s += &match bounds {
                    None => "  bounds         none (exact)\n".to_string(),
                    Some(b) => format!("  bounds         {}\n", body_bounds(b)),
                };
            }
        }
    }
    for (i, k) in r.alt_outputs.iter().enumerate() {
        s += &format!(
            "output connector {}: a {} m, alpha {} rad, p {} m, n {} m, delta_in {} rad, delta_out {} rad\n",
            i + 1,
            k.a,
            k.alpha,
            k.p,
            k.n,
            k.delta_in,
            k.delta_out
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_record_is_the_catalog_module_as_f32_with_the_serial() {
        let (rec, bytes) = encode_record("lwa4p", "lwa4p-elbow", 77).unwrap();
        let cat = catalog::builtin_catalog("lwa4p").unwrap();
        assert_eq!(rec, cat.module("lwa4p-elbow").unwrap().data.record(77));
        assert_eq!(protocol::decode(&bytes).unwrap(), rec);
        assert_eq!(bytes[0], protocol::RECORD_VERSION);
        let e = encode_record("lwa4p", "nope", 1).unwrap_err();
        assert!(e.contains("--module nope") && e.contains("lwa4p-base, lwa4p-shoulder"), "{e}");
        assert!(encode_record("nope", "x", 1).unwrap_err().contains("--catalog nope: unknown catalog"));
    }

    #[test]
    fn decode_errors_name_the_part_of_the_record() {
        let (_, bytes) = encode_record("lwa4p", "lwa4p-shoulder", 2).unwrap();
        assert!(decode_bytes(&bytes[..5]).unwrap_err().starts_with("length: 5 bytes"));
        let mut b = bytes.clone();
        b[0] = 9;
        assert!(decode_bytes(&b).unwrap_err().starts_with("version (byte 0): unknown record version 9"));
        let e = decode_bytes(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(e.starts_with("payload length (bytes 1–2)"), "{e}");
        let mut b = bytes.clone();
        b[40] ^= 0x10;
        assert!(decode_bytes(&b).unwrap_err().starts_with("CRC (the 4 bytes after the payload): record CRC mismatch"));
        // A unit tag out of range under a valid CRC: the walker names unit 0's tag.
        let mut b = bytes.clone();
        let name_len = b[HEADER_LEN + 3] as usize; // type_id 101 (1 B), serial 2, revision 0
        let unit0 = HEADER_LEN + 4 + name_len + 1;
        b[unit0] = 2;
        let n = b.len();
        let crc = protocol::record::RECORD_CRC.checksum(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&crc.to_le_bytes());
        let e = decode_bytes(&b).unwrap_err();
        assert_eq!(e, format!("payload: unit 0, kind (0 joint, 1 link) at byte {unit0}: tag 2, at most 1 is defined"));
    }

    #[test]
    fn text_shows_every_unit_with_its_parts() {
        let (rec, bytes) = encode_record("lwa4p", "lwa4p-shoulder", 2).unwrap();
        let t = record_text(&rec, &bytes);
        assert!(t.starts_with("lwa4p-shoulder (type 101, serial 2, revision 0): record version 3"), "{t}");
        for part in ["unit 0: joint (revolute)", "unit 1: joint (revolute)", "drive ", "limits ", "stop ", "bounds "] {
            assert!(t.contains(part), "{part}: {t}");
        }
        let (rec, bytes) = encode_record("lwa4p", "lwa4p-base", 1).unwrap();
        assert!(record_text(&rec, &bytes).contains("unit 0: link"));
    }

    #[test]
    fn problems_are_listed_with_field_and_value() {
        let (mut rec, _) = encode_record("lwa4p", "lwa4p-shoulder", 2).unwrap();
        if let Some(Unit::Joint { limits, .. }) = rec.units.first_mut() {
            limits.torque_max = -3.0;
        }
        let p = problems(&rec);
        assert!(p.iter().any(|p| p.contains("unit 0") && p.contains("torque_max = -3")), "{p:?}");
    }
}
