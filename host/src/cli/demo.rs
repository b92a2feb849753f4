//! `modrob demo`: the main job on the built-in emulator.
use super::run_cmd::{execute, exit_code, summary, RunArgs};
use super::CmdResult;
use crate::control::factory::ControllerKind;
use crate::control::JointController;
use crate::coordinator::bus::BusSpec;
use crate::coordinator::discovery::Discovery;
use protocol::JointType;
use std::fmt::Write;
use std::path::PathBuf;

/// Start the emulator with the built-in `lwa4p` arm (firmware in every module, CAN FD bus,
/// physics plant from the module chain), discover it over the emulated bus, synthesize its model,
/// track Tab. B.1 (quintic via points, App. B) with passivity-based control (eq. 2.35) at 1 kHz,
/// write SVG plots of the joint errors and torques and print a summary. The emulated arm is as
/// imperfect as a real one unless `--ideal` (see `modrob run --help`). Equivalent to `modrob run
/// --bus sim:lwa4p --controller pb --trajectory b1 --rate 1000 --plot DIR`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Directory for the SVG plots.
    #[arg(long, default_value = "modrob-demo")]
    pub plot: PathBuf,
    /// Also write the telemetry as MCAP here.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Print the summary as one JSON document on the last stdout line: `{"modules", "dof",
    /// "controller", "rate_hz", "duration_s", "max_err_rad", "rms_err_rad", "deadline_misses",
    /// "bus_load", "frames_lost", …}` (`max_err_rad`: largest ‖e(t)‖ after the first 0.5 s).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub emu: super::emu_args::EmuArgs,
}

pub fn run(args: &DemoArgs) -> CmdResult {
    let run_args = RunArgs {
        plot: Some(args.plot.clone()),
        log: args.log.clone(),
        emu: args.emu.clone(),
        json: args.json,
        ..RunArgs::new(BusSpec::Sim("lwa4p".into()), ControllerKind::Pb)
    };
    if !args.json {
        println!("modrob demo: the emulated lwa4p arm (firmware in every module, CAN FD 1/5 Mbit/s, physics plant from the module chain).");
        println!("Discovering the chain over the bus, uploading every module's record, synthesizing the model …\n");
    }
    let f = execute(&run_args)?;
    if !args.json {
        print!("{}", f.story);
        println!("3. Tracking Tab. B.1 (quintic via points, App. B) at 1 kHz on the bus:");
    }
    print!("{}", summary(&f));
    if args.json {
        println!("{}", serde_json::to_string(&f.report)?);
    }
    Ok(exit_code(&f))
}

/// What discovery found and what the coordinator made of it, for a newcomer: the modules in
/// chain order (address, name, serial, joints, the connector its successor hangs on), the
/// synthesized D-H table (Alg. 1, eqs. 2.6–2.17) and link masses (eqs. 2.18–2.26), and the
/// generated controller with its gains.
pub fn story(d: &Discovery, controller: &dyn JointController) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "1. Found {} module(s) in chain order ({} joints), each record uploaded, its CRC checked and its maker's signature verified:",
        d.modules.len(),
        d.dof()
    );
    for line in super::discover::modules_table(d).lines() {
        let _ = writeln!(s, "   {line}");
    }
    let _ = writeln!(s, "   (connector: output connector of this module its successor hangs on / outputs it has)\n");
    let m = &d.synthesis.model;
    let _ = writeln!(s, "2. Synthesized model (D-H table at q = 0, link masses; `modrob model --help` for all of it):");
    let _ = writeln!(
        s,
        "   {:>2}  {:<9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "i", "joint", "a m", "α rad", "d m", "θ rad", "mass kg"
    );
    for (i, (j, l)) in m.joints.iter().zip(&m.links).enumerate() {
        let t = match j.joint_type {
            JointType::Revolute => "revolute",
            JointType::Prismatic => "prismatic",
        };
        let _ = writeln!(
            s,
            "   {:>2}  {:<9} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>9.3}",
            i + 1,
            t,
            j.a,
            j.alpha,
            j.d,
            j.theta,
            l.mass
        );
    }
    let total: f64 = m.links.iter().map(|l| l.mass).sum();
    let _ = writeln!(s, "   moving mass {total:.2} kg\n");
    let _ = writeln!(s, "   Controller generated for this assembly, no tuning by hand:");
    let _ = writeln!(s, "   {}\n", controller.gains_text());
    s
}
