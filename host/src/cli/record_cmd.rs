//! `modrob record encode` / `modrob record show`: a module's record as a file, byte for byte what
//! the firmware keeps in flash ([`protocol::record`]: version, length, postcard payload, CRC-32).
//! `encode` builds it from a catalog's module type and a serial with
//! [`ModuleData::record`](protocol::ModuleData::record) — the path the emulator flashes its modules
//! with; `show` decodes and validates one, naming the field of any fault
//! ([`protocol::record::locate_fault`]). `modrob write-record` puts such a file into a module.
use super::CmdResult;
use crate::model::catalog;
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
    /// LE][postcard(ModuleData<f32>)][CRC-32 u32 LE]`. Put it into a module with `modrob
    /// write-record`.
    Encode(EncodeArgs),
    /// Decode and validate a record file: identity, then every unit's kinematics, dynamics,
    /// drive, limits, elasticity, stop reaction and Tab. 3.1 bounds. A file that is not a record
    /// (truncated, CRC, a malformed field) is an error naming the field, exit code 2; a record
    /// that decodes but fails validation lists its problems, exit code 1.
    Show(ShowArgs),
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
    /// Print one JSON summary on stdout (needs `-o`): `{"catalog", "module", "type_id", "serial",
    /// "revision", "version", "bytes", "crc", "units", "joints", "output", "key_out", "format":
    /// "record" | "blob", "file_bytes"}` (`bytes`, `crc`: the record's; `file_bytes`: what was
    /// written).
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
    /// Print one JSON document: `{"file", "version", "bytes", "crc", "joints", "record": the
    /// decoded module data (field names of protocol::module_data), "problems": […]}`.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &RecordArgs) -> CmdResult {
    match &args.command {
        RecordCommand::Encode(a) => encode(a),
        RecordCommand::Show(a) => show(a),
    }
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

/// The CRC-32 trailer of an encoded record.
fn trailer_crc(bytes: &[u8]) -> u32 {
    let n = bytes.len();
    u32::from_le_bytes([bytes[n - 4], bytes[n - 3], bytes[n - 2], bytes[n - 1]])
}

fn encode(args: &EncodeArgs) -> CmdResult {
    if args.key.maker_key.is_some() && args.key_out.is_none() {
        return Err("--maker-key: only --key-out uses it here (give --key-out FILE)".into());
    }
    let maker = match &args.key_out {
        None => None,
        Some(_) => Some(args.key.explicit()?.ok_or(
            "--key-out: needs the maker key: --maker-key FILE, $MODROB_MAKER_KEY (64 hex digits) or $MODROB_MAKER_KEY_FILE",
        )?),
    };
    let (record, bytes) = encode_record(&args.catalog, &args.module, args.serial)?;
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
    let summary = format!(
        "{} (type {}, serial {}, revision {}): record version {}, {} bytes, CRC {:#010x}, {} unit(s), {} joint(s)",
        record.identity.name.as_str(),
        record.identity.type_id,
        record.identity.serial,
        record.identity.revision,
        bytes[0],
        bytes.len(),
        trailer_crc(&bytes),
        record.units.len(),
        record.joint_count()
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
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        // stdout may carry the record itself.
        eprintln!("{summary}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Decodes one record; the error names the part of the record that is wrong and the value.
pub fn decode_bytes(bytes: &[u8]) -> Result<ModuleRecord, String> {
    protocol::decode(bytes).map_err(|e| match e {
        DecodeError::TooShort { len } => {
            format!("length: {len} bytes, a record has at least {} (header and CRC)", HEADER_LEN + CRC_LEN)
        }
        DecodeError::UnknownVersion { .. } | DecodeError::OldBounds { .. } => format!("version (byte 0): {e}"),
        DecodeError::LengthMismatch { .. } => format!("payload length (bytes 1–2): {e}"),
        DecodeError::Crc { .. } => format!(
            "CRC (last {CRC_LEN} bytes): {e}; a byte of the {} bytes is changed, or the file is not a record",
            bytes.len()
        ),
        DecodeError::Payload | DecodeError::TrailingBytes { .. } => {
            match locate_fault(bytes[0], &bytes[HEADER_LEN..bytes.len() - CRC_LEN]) {
                Some(f) => format!("payload: {f}"),
                None => format!("payload: {e}"),
            }
        }
    })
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
    let (bytes, record) = read_record_file(&args.file)?;
    let problems = problems(&record);
    if args.json {
        let doc = json!({
            "file": args.file.display().to_string(),
            "version": bytes[0],
            "bytes": bytes.len(),
            "crc": format!("{:#010x}", trailer_crc(&bytes)),
            "joints": record.joint_count(),
            "record": serde_json::to_value(&record)?,
            "problems": problems,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print!("{}", record_text(&record, &bytes));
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
        assert!(decode_bytes(&b).unwrap_err().starts_with("CRC (last 4 bytes): record CRC mismatch"));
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
