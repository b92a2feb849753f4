//! `modrob discover`: enumerate the modules on a bus in chain order, upload and validate every
//! record, synthesize the model and print what was found.
use super::model_cmd::{model_json, model_table};
use super::CmdResult;
use crate::coordinator::bus::{BusSpec, CanBus, SocketBus};
use crate::coordinator::discovery::{discover, Discovery, Options};
use crate::coordinator::link::Link;
use crate::coordinator::trust::Authenticity;
use serde_json::json;
#[cfg(feature = "emulator")]
use sim::emulator::EmulatorOptions;
use std::process::ExitCode;

/// Discover the modules on a bus: chain order, addresses, serials, connectors, records, D-H table.
#[derive(Debug, clap::Args)]
pub struct DiscoverArgs {
    /// `sim:ASSEMBLY` (the emulator running a built-in assembly or an assembly file) or
    /// `socketcan:IFACE`.
    #[arg(long)]
    pub bus: BusSpec,
    /// Number of modules expected (default: the assembly's for `sim:`, none for SocketCAN).
    #[arg(long)]
    pub expect: Option<usize>,
    /// Timeout for each answer, ms.
    #[arg(long, default_value_t = 20)]
    pub timeout_ms: u64,
    /// Print one JSON document: `{"bus", "modules": [...], "dof", "model": {...}}`.
    #[command(flatten)]
    pub trust: super::trust_args::TrustArgs,
    #[arg(long)]
    pub json: bool,
}

fn modules_json(d: &Discovery) -> serde_json::Value {
    json!(d
        .modules
        .iter()
        .map(|m| json!({
            "index": m.index,
            "address": m.address.get(),
            "serial": m.serial,
            "type_id": m.type_id,
            "name": m.record.identity.name.as_str(),
            "revision": m.record.identity.revision,
            "outputs": m.outputs,
            "connector": m.connector,
            "joints": m.joints,
            "first_joint": m.first_joint,
            "signed_by": match &m.authenticity {
                Authenticity::Signed { maker } => Some(maker.as_str()),
                Authenticity::Unverified { .. } => None,
            },
            "unverified": match &m.authenticity {
                Authenticity::Unverified { reason } => Some(reason.as_str()),
                Authenticity::Signed { .. } => None,
            },
        }))
        .collect::<Vec<_>>())
}

/// The modules in chain order, numbered from 1 as `write-record --module K` counts them.
pub(super) fn modules_table(d: &Discovery) -> String {
    let mut s = format!(
        "{:>3}  {:>4}  {:<24} {:>6}  {:>10}  {:>9}  {:>6}  {}\n",
        "#", "addr", "module", "type", "serial", "connector", "joints", "record"
    );
    for m in &d.modules {
        let conn = m.connector.map_or("-".to_string(), |c| format!("{c}/{}", m.outputs));
        s += &format!(
            "{:>3}  {:>4}  {:<24} {:>6}  {:>10}  {:>9}  {:>6}  {}\n",
            m.index + 1,
            m.address.get(),
            m.record.identity.name.as_str(),
            m.type_id,
            m.serial,
            conn,
            m.joints,
            match &m.authenticity {
                Authenticity::Signed { maker } => format!("signed by {maker}"),
                Authenticity::Unverified { .. } => "NOT VERIFIED (--allow-unsigned)".to_string(),
            }
        );
    }
    s
}

fn run_on<B: CanBus>(bus: B, name: &str, spec: &BusSpec, opt: &Options, as_json: bool) -> CmdResult {
    let mut link = Link::new(bus, opt.poll_us);
    let d = discover(&mut link, opt)?;
    for w in super::trust_args::unverified_warnings(&d) {
        eprintln!("{w}");
    }
    if as_json {
        let doc = json!({
            "bus": spec.to_string(),
            "modules": modules_json(&d),
            "dof": d.dof(),
            "model": model_json(name, &d.synthesis),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "bus {spec}: {} module(s), {} joint(s), discovered at t = {} µs",
            d.modules.len(),
            d.dof(),
            link.bus().now_us()
        );
        print!("{}", modules_table(&d));
        println!();
        print!("{}", model_table(name, &d.synthesis));
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: &DiscoverArgs) -> CmdResult {
    #[cfg_attr(not(feature = "emulator"), allow(unused_mut))]
    let mut opt = super::discovery_options(args.expect, args.timeout_ms, &args.trust)?;
    match &args.bus {
        #[cfg(not(feature = "emulator"))]
        BusSpec::Sim(_) => Err(crate::coordinator::bus::no_emulator(&args.bus).into()),
        #[cfg(feature = "emulator")]
        BusSpec::Sim(assembly) => {
            let (bus, name) = super::emulated(assembly, EmulatorOptions::default(), &mut opt.expected)?;
            run_on(bus, &format!("discovered:{name}"), &args.bus, &opt, args.json)
        }
        BusSpec::SocketCan(iface) => {
            run_on(SocketBus::open(iface)?, &format!("discovered:{iface}"), &args.bus, &opt, args.json)
        }
        BusSpec::Unix(path) => {
            run_on(SocketBus::open_unix(path)?, &format!("discovered:{}", args.bus), &args.bus, &opt, args.json)
        }
    }
}

#[cfg(all(test, feature = "emulator"))]
mod tests {
    use super::*;
    use crate::coordinator::bus::emulate;
    use crate::model::catalog;

    #[test]
    fn json_lists_modules_in_chain_order_and_errors_name_the_module() {
        let loaded = catalog::load_assembly("kit/II", None).unwrap();
        let opt = Options { expected: Some(loaded.modules.len()), ..Options::default() };
        let mut link = Link::new(emulate(&loaded.modules, EmulatorOptions::default()).unwrap(), 100);
        let d = discover(&mut link, &opt).unwrap();
        let j = modules_json(&d);
        let mods = j.as_array().unwrap();
        assert_eq!(mods.len(), loaded.modules.len());
        for (k, m) in mods.iter().enumerate() {
            assert_eq!(m["index"], k);
            assert_eq!(m["name"], loaded.modules[k].data.identity.name.as_str());
        }
        assert!(mods.last().unwrap()["connector"].is_null());
        assert!(modules_table(&d).lines().count() == loaded.modules.len() + 1);
        // One module short of what is expected: the command fails naming the counts.
        let mut short = emulate(&loaded.modules, EmulatorOptions::default()).unwrap();
        short.emulator_mut().unplug(loaded.modules.len() - 1);
        let spec: BusSpec = "sim:kit/II".parse().unwrap();
        let e = run_on(short, "x", &spec, &opt, true).unwrap_err().to_string();
        assert!(
            e.contains(&format!("after {} module(s), {} expected", loaded.modules.len() - 1, loaded.modules.len())),
            "{e}"
        );
    }
}
