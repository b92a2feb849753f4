//! `modrob demo`: the main job on the built-in emulator.
use super::run_cmd::{execute, exit_code, summary, RunArgs};
use super::CmdResult;
use crate::control::factory::ControllerKind;
use crate::coordinator::bus::BusSpec;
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
        bus: BusSpec::Sim("lwa4p".into()),
        controller: ControllerKind::Pb,
        trajectory: "b1".into(),
        task: None,
        task_start: None,
        friction_guess: super::run_cmd::GuessArg::Nominal,
        payload: None,
        gains: None,
        gain_schedule: None,
        repeat: 1,
        rate: 1000.0,
        duration: None,
        classic: false,
        emu: args.emu.clone(),
        loss: 0.0,
        unstable_rad: 0.5,
        log: args.log.clone(),
        csv: None,
        capture: None,
        plot: Some(args.plot.clone()),
        reassemble: None,
        json: args.json,
        rt: false,
    };
    let f = execute(&run_args)?;
    print!("{}", summary(&f));
    if args.json {
        println!("{}", serde_json::to_string(&f.report)?);
    }
    Ok(exit_code(&f))
}
