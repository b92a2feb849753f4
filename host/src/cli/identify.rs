//! `modrob identify`: identify one joint's drive parameters (I_eq = σ_r² I_m, β_v, β_c; thesis
//! §2.6.2) through the real cyclic loop on a bus, optionally writing them into the module's record
//! through service mode.
use super::CmdResult;
use crate::control::factory::ControllerKind;
use crate::coordinator::bus::{BusSpec, CanBus, SocketBus};
use crate::coordinator::discovery::Options;
use crate::coordinator::link::Link;
use crate::identify::{
    run_identification, write_identified, BusIdentification, BusIdentifyError, BusOptions, IdentifyError,
};
use std::process::ExitCode;

/// Identify a joint's rotor inertia and friction over a bus (excitation of that joint, the others
/// held at 0), print the estimates; the last stdout line is
/// `{"joint": J, "rotor_inertia_eq": …, "viscous": …, "coulomb": …, "rms_residual": …}`.
#[derive(Debug, clap::Args)]
pub struct IdentifyArgs {
    /// `sim:ASSEMBLY` (the emulator at 1 kHz, CAN FD) or `socketcan:IFACE`.
    #[arg(long)]
    pub bus: BusSpec,
    /// Joint to identify, numbered from 1 along the chain.
    #[arg(long)]
    pub joint: usize,
    /// Length of the excitation, s (at least about 12 s).
    #[arg(long, default_value_t = 40.0)]
    pub duration: f64,
    /// Controller tracking the excitation.
    #[arg(long, value_enum, default_value_t = ControllerKind::Pb)]
    pub controller: ControllerKind,
    /// Number of modules expected (default: the assembly's for `sim:`).
    #[arg(long)]
    pub expect: Option<usize>,
    /// Store I_m = I_eq / σ_r², β_v and β_c into the module's record (service mode: download,
    /// commit, read-back).
    #[arg(long)]
    pub write: bool,
    /// With --write: the maker key (service-mode unlock).
    #[command(flatten)]
    pub key: super::maker_key::MakerKeyArgs,
    #[command(flatten)]
    pub trust: super::trust_args::TrustArgs,
    /// Print only the JSON line on stdout (the summary goes to stderr).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub emu: super::emu_args::EmuArgs,
}

/// The result line: `{"joint": J, "rotor_inertia_eq": …, "viscous": …, "coulomb": …, "rms_residual": …}` (J from 1).
pub fn result_line(r: &BusIdentification) -> String {
    let id = &r.identified;
    let num = |x: f64| serde_json::to_string(&x).unwrap_or_else(|_| "null".into());
    format!(
        "{{\"joint\": {}, \"rotor_inertia_eq\": {}, \"viscous\": {}, \"coulomb\": {}, \"rms_residual\": {}}}",
        id.joint + 1,
        num(id.rotor_inertia_eq),
        num(id.viscous),
        num(id.coulomb),
        num(id.rms_residual)
    )
}

fn summary(r: &BusIdentification) -> String {
    let (id, d) = (&r.identified, &r.record_drive);
    let mut s = format!(
        "joint {}: excitation {:.1} s ({} cycles, {} used; max tracking error {:.2e} rad, {} deadline misses)\n",
        id.joint + 1,
        r.report.duration_s,
        r.samples,
        id.samples_used,
        r.report.max_err_rad,
        r.report.deadline_misses
    );
    s += &format!("  {:<34} {:>14} {:>14}\n", "", "identified", "record");
    s += &format!(
        "  {:<34} {:>14.6e} {:>14.6e}\n",
        "I_eq = σ_r² I_m  [kg·m²]",
        id.rotor_inertia_eq,
        d.gear_ratio * d.gear_ratio * d.rotor_inertia
    );
    s += &format!("  {:<34} {:>14.6e} {:>14.6e}\n", "I_m  [kg·m²]", id.rotor_inertia, d.rotor_inertia);
    s += &format!("  {:<34} {:>14.6} {:>14.6}\n", "β_v  [N·m·s/rad]", id.viscous, d.viscous);
    s += &format!("  {:<34} {:>14.6} {:>14.6}\n", "β_c  [N·m]", id.coulomb, d.coulomb);
    s += &format!("  rms residual {:.4} N·m", id.rms_residual);
    s
}

fn run_on<B: CanBus>(bus: B, args: &IdentifyArgs, opt: &Options) -> CmdResult {
    let mut link = Link::new(bus, opt.poll_us);
    let options = BusOptions {
        duration_s: args.duration,
        controller: args.controller,
        discover: opt.clone(),
        ..BusOptions::default()
    };
    let r = run_identification(&mut link, args.joint - 1, &options).map_err(|e| match e {
        BusIdentifyError::Identify(IdentifyError::JointOutOfRange { dof, .. }) => format!("--joint {}: the arm on the bus has {dof} joint(s)", args.joint),
        // The library's messages count joints from 0: say it in the CLI's numbering.
        BusIdentifyError::Identify(IdentifyError::ExcitationDoesNotFit { what, .. }) => {
            format!("joint {}: the excitation does not fit (--duration {} s): {what}", args.joint, args.duration)
        }
        BusIdentifyError::Identify(IdentifyError::TooFewSamples { got, need, .. }) => format!("joint {}: {got} usable samples, at least {need} needed", args.joint),
        BusIdentifyError::Identify(IdentifyError::RankDeficient { condition, .. }) => {
            format!("joint {}: rank-deficient regression (condition number {condition:.3e}): the motion does not excite I_eq, β_v and β_c separately", args.joint)
        }
        e => format!("joint {}: {e}", args.joint),
    })?;
    let say = |s: &str| if args.json { eprintln!("{s}") } else { println!("{s}") };
    say(&summary(&r));
    if args.write {
        let (k, back) = write_identified(&mut link, &r.discovery, &r.identified, opt)?;
        let m = &r.discovery.modules[k];
        say(&format!(
            "written: module {} ({}, serial {}) record revision {} → {}, committed and read back",
            k + 1,
            m.record.identity.name.as_str(),
            m.serial,
            m.record.identity.revision,
            back.identity.revision
        ));
    }
    println!("{}", result_line(&r));
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: &IdentifyArgs) -> CmdResult {
    if args.joint == 0 {
        return Err("--joint: joints are numbered from 1".into());
    }
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!("--duration {}: must be a positive number of seconds", args.duration).into());
    }
    // The key is checked before the excitation runs: a write that cannot unlock is refused first.
    let maker_key = if args.write { Some(args.key.for_bus(&args.bus)?) } else { None };
    #[cfg_attr(not(feature = "emulator"), allow(unused_mut))]
    let mut opt = Options { expected: args.expect, maker_key, trust: args.trust.trust()?, ..Options::default() };
    match &args.bus {
        #[cfg(not(feature = "emulator"))]
        BusSpec::Sim(_) => Err(crate::coordinator::bus::no_emulator(&args.bus).into()),
        #[cfg(feature = "emulator")]
        BusSpec::Sim(assembly) => {
            let (bus, _) = super::emulated(assembly, args.emu.options(1000.0, true)?, &mut opt.expected)?;
            run_on(bus, args, &opt)
        }
        BusSpec::SocketCan(_) | BusSpec::Unix(_) if args.emu.given() => {
            Err("--ideal, --reality-seed, --encoder-noise and --velocity-noise act on the emulator; use a sim: bus"
                .into())
        }
        BusSpec::SocketCan(iface) => run_on(SocketBus::open(iface)?, args, &opt),
        BusSpec::Unix(path) => run_on(SocketBus::open_unix(path)?, args, &opt),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(bus: &str, joint: usize, duration: f64, write: bool) -> IdentifyArgs {
        IdentifyArgs {
            bus: bus.parse().unwrap(),
            joint,
            duration,
            controller: ControllerKind::Pb,
            expect: None,
            write,
            key: Default::default(),
            trust: Default::default(),
            json: true,
            emu: Default::default(),
        }
    }

    #[test]
    fn bad_input_is_named() {
        let e = |a: IdentifyArgs| run(&a).unwrap_err().to_string();
        assert!(e(args("sim:lwa4p", 0, 40.0, false)).contains("numbered from 1"));
        assert!(e(args("sim:lwa4p", 1, -1.0, false)).contains("--duration -1"));
        assert!(e(args("sim:lwa4p", 7, 40.0, false)).contains("--joint 7: the arm on the bus has 6 joint(s)"));
        assert!(e(args("sim:lwa4p", 1, 5.0, false)).contains("joint 1: the excitation does not fit (--duration 5 s)"));
        assert!(e(args("sim:nope", 1, 40.0, false)).contains("nope"));
        let noisy = IdentifyArgs {
            emu: crate::cli::emu_args::EmuArgs { velocity_noise: Some(-1.0), ..Default::default() },
            ..args("sim:lwa4p", 1, 40.0, false)
        };
        assert!(e(noisy).contains("--velocity-noise -1"));
        let both = IdentifyArgs {
            emu: crate::cli::emu_args::EmuArgs { ideal: true, reality_seed: Some(3), ..Default::default() },
            ..args("sim:lwa4p", 1, 40.0, false)
        };
        assert!(e(both).contains("--reality-seed"));
    }

    /// The whole command on the emulator, with the write-back (service mode, commit, read-back).
    #[test]
    fn identifies_and_writes_joint_3_of_lwa4p_on_the_emulator() {
        let r = run(&args("sim:lwa4p", 3, 20.0, true));
        assert!(r.is_ok(), "{:?}", r.err().map(|e| e.to_string()));
    }
}
