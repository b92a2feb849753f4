//! `modrob write-record`: put a record file (`modrob record encode`) into module K of a bus
//! through service mode — [`crate::coordinator::records::provision`]: discover, check the
//! record against the module (serial, joint count, validity), unlock, download, commit, read-back,
//! then a fresh discovery that must upload the new record.
use super::record_cmd::read_record_file;
use super::CmdResult;
use crate::coordinator::bus::{BusSpec, CanBus, SocketBus};
use crate::coordinator::discovery::Options;
use crate::coordinator::link::Link;
use crate::coordinator::records::{provision, Provisioned};
use serde_json::json;
#[cfg(feature = "emulator")]
use sim::emulator::EmulatorOptions;
use std::path::PathBuf;
use std::process::ExitCode;

/// Write a record file into one module's flash over the bus (service mode: unlock, download,
/// commit, read-back), then discover the chain again and check that the module serves it.
/// Refused while the arm is operational. The record must carry the module's serial and joint
/// count (`modrob record encode --serial N`, N as `modrob discover` prints it).
#[derive(Debug, clap::Args)]
pub struct WriteRecordArgs {
    /// `sim:ASSEMBLY` (the emulator: its flash lives as long as this command), `socketcan:IFACE`
    /// or `unix:PATH` (`modrob emulate`).
    #[arg(long)]
    pub bus: BusSpec,
    /// The module to write, counted from 1 in chain order (`modrob discover` lists the chain
    /// from the base and numbers it the same way: K is its `#` column).
    #[arg(long, value_name = "K")]
    pub module: usize,
    /// The record file (`modrob record encode … -o FILE`).
    #[arg(long, value_name = "FILE")]
    pub record: PathBuf,
    /// Number of modules expected (default: the assembly's for `sim:`, none otherwise).
    #[arg(long)]
    pub expect: Option<usize>,
    /// Timeout for each answer, ms.
    #[arg(long, default_value_t = 20)]
    pub timeout_ms: u64,
    #[command(flatten)]
    pub key: super::maker_key::MakerKeyArgs,
    #[command(flatten)]
    pub trust: super::trust_args::TrustArgs,
    /// Emulator only (`sim:`): capture the bus in can-utils candump log format, as `modrob run
    /// --capture` does (discovery, the service-mode challenge–response, download, commit,
    /// read-back and rediscovery).
    #[arg(long, value_name = "FILE")]
    pub capture: Option<PathBuf>,
    /// Print one JSON document: `{"bus", "module", "index", "serial", "name", "type_id",
    /// "name_before", "revision_before", "revision_after", "bytes", "changed", "rediscovered": the record a
    /// fresh discovery uploads after the write, as `record show --json` prints records}`.
    #[arg(long)]
    pub json: bool,
}

fn report(p: &Provisioned, spec: &BusSpec, bytes: usize, as_json: bool) -> String {
    let (b, a) = (&p.before.record, &p.after.record);
    let changed = b != a;
    if as_json {
        let doc = json!({
            "bus": spec.to_string(),
            "module": p.k,
            "index": p.after.index,
            "serial": p.after.serial,
            "name": a.identity.name.as_str(),
            "type_id": a.identity.type_id,
            "name_before": b.identity.name.as_str(),
            "revision_before": b.identity.revision,
            "revision_after": a.identity.revision,
            "bytes": bytes,
            "changed": changed,
            "rediscovered": serde_json::to_value(a).unwrap_or_default(),
        });
        serde_json::to_string_pretty(&doc).unwrap_or_default()
    } else {
        format!(
            "module {} on {spec} (serial {}): {} → {} (type {} → {}, revision {} → {}), {bytes} bytes written, committed and read back{}; a fresh discovery uploads the new record",
            p.k,
            p.after.serial,
            b.identity.name.as_str(),
            a.identity.name.as_str(),
            b.identity.type_id,
            a.identity.type_id,
            b.identity.revision,
            a.identity.revision,
            if changed { "" } else { " (it was already this record)" }
        )
    }
}

fn run_on<B: CanBus>(bus: B, args: &WriteRecordArgs, opt: &Options) -> CmdResult {
    let (bytes, record) = read_record_file(&args.record).map_err(|e| format!("--record {e}"))?;
    let mut link = Link::new(bus, opt.poll_us);
    let p = provision(&mut link, args.module, &record, opt)?;
    println!("{}", report(&p, &args.bus, bytes.len(), args.json));
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: &WriteRecordArgs) -> CmdResult {
    if args.module == 0 {
        return Err("--module 0: modules are counted from 1".into());
    }
    // Refuse a bad file before touching the bus.
    read_record_file(&args.record).map_err(|e| format!("--record {e}"))?;
    let maker_key = Some(args.key.for_bus(&args.bus)?);
    #[cfg_attr(not(feature = "emulator"), allow(unused_mut))]
    let mut opt = Options { maker_key, ..super::discovery_options(args.expect, args.timeout_ms, &args.trust)? };
    match &args.bus {
        #[cfg(not(feature = "emulator"))]
        BusSpec::Sim(_) => Err(crate::coordinator::bus::no_emulator(&args.bus).into()),
        #[cfg(feature = "emulator")]
        BusSpec::Sim(assembly) => match &args.capture {
            None => {
                let (bus, _) = super::emulated(assembly, EmulatorOptions::default(), &mut opt.expected)?;
                run_on(bus, args, &opt)
            }
            Some(path) => {
                use sim::bus::Ideal;
                let loaded = crate::model::catalog::load_assembly(assembly, None)?;
                opt.expected.get_or_insert(loaded.modules.len());
                let asm = crate::coordinator::bus::emulator_chain(&loaded.modules);
                let medium = super::capture_to(Ideal, path)?;
                let emu = sim::emulator::Emulator::with_medium(&asm, EmulatorOptions::default(), medium)?;
                run_on(crate::coordinator::bus::EmuBus::new(emu), args, &opt)
            }
        },
        _ if args.capture.is_some() => {
            Err("--capture acts on the in-process emulator (sim:); on a real bus use candump".into())
        }
        BusSpec::SocketCan(iface) => run_on(SocketBus::open(iface)?, args, &opt),
        BusSpec::Unix(path) => run_on(SocketBus::open_unix(path)?, args, &opt),
    }
}

#[cfg(all(test, feature = "emulator"))]
mod tests {
    use super::*;

    fn args(module: usize, record: PathBuf) -> WriteRecordArgs {
        WriteRecordArgs {
            bus: "sim:lwa4p".parse().unwrap(),
            module,
            record,
            expect: None,
            timeout_ms: 20,
            key: Default::default(),
            trust: Default::default(),
            capture: None,
            json: true,
        }
    }

    #[test]
    fn bad_arguments_are_named_before_the_bus_is_touched() {
        let e = |a: WriteRecordArgs| run(&a).unwrap_err().to_string();
        assert!(e(args(0, "x.rec".into())).contains("--module 0: modules are counted from 1"));
        let missing = std::env::temp_dir().join("modrob-no-such-record.rec");
        assert!(e(args(1, missing.clone())).starts_with(&format!("--record {}", missing.display())));
        let dir = std::env::temp_dir().join(format!("modrob-write-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let junk = dir.join("junk.rec");
        std::fs::write(&junk, [3u8, 0, 0]).unwrap();
        assert!(e(args(1, junk)).contains("not a valid record: length: 3 bytes"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_report_says_what_changed() {
        let loaded = crate::model::catalog::load_assembly("lwa4p", None).unwrap();
        let opt = Options {
            expected: Some(loaded.modules.len()),
            maker_key: Some(crate::coordinator::records::MakerKey(sim::emulator::TEST_MAKER_KEY)),
            ..Options::default()
        };
        let bus = crate::coordinator::bus::emulate(&loaded.modules, EmulatorOptions::default()).unwrap();
        let mut link = Link::new(bus, 100);
        let mut rec = loaded.modules[1].data.record(loaded.modules[1].data.identity.serial);
        rec.identity.revision = 9;
        let p = provision(&mut link, 2, &rec, &opt).unwrap();
        let spec: BusSpec = "sim:lwa4p".parse().unwrap();
        let j: serde_json::Value = serde_json::from_str(&report(&p, &spec, 300, true)).unwrap();
        assert_eq!(
            (j["module"].as_u64(), j["index"].as_u64(), j["revision_after"].as_u64()),
            (Some(2), Some(1), Some(9))
        );
        assert_eq!(j["changed"], true);
        assert_eq!(j["rediscovered"]["identity"]["revision"], 9);
        let t = report(&p, &spec, 300, false);
        assert!(
            t.starts_with("module 2 on sim:lwa4p (serial 2): lwa4p-shoulder → lwa4p-shoulder")
                && t.contains("revision 0 → 9"),
            "{t}"
        );
    }
}
