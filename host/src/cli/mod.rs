//! The `modrob` command line. Every command has `--help`; with `--json` a command prints exactly
//! one JSON document on stdout. Exit codes: 0 success, 1 the command ran and found problems
//! (e.g. `validate`), 2 bad input or an error.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod assemblies;
pub mod bench;
mod bus_budget;
mod check_model;
mod demo;
mod discover;
pub mod emu_args;
#[cfg(feature = "emulator")]
mod emulate;
mod eval;
mod identify;
mod jitter;
pub mod maker_key;
pub mod model_cmd;
pub mod record_cmd;
#[cfg(feature = "emulator")]
mod reproduce_cmd;
pub mod run_cmd;
#[cfg(feature = "emulator")]
mod scenario;
#[cfg(feature = "emulator")]
mod soak;
pub mod trust_args;
mod urdf_cmd;
mod validate_cmd;
mod write_record;

/// Result of a command: its exit code, or an error printed as `error: …` with exit code 2.
pub type CmdResult = Result<ExitCode, Box<dyn std::error::Error>>;

/// modrob: modular reconfigurable robot arms — model synthesis from module data, dynamics and
/// centralized control (after A. Giusti, TUM 2018).
#[derive(Debug, Parser)]
#[command(name = "modrob", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per process: boxing the large argument structs would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the main job on the built-in emulator.
    Demo(demo::DemoArgs),
    /// Discover the modules on a bus, upload and validate their records, synthesize the model.
    Discover(discover::DiscoverArgs),
    /// Run a controller on the arm: discover, synthesize, enable, track, stop safely; logs,
    /// plots, JSON summary. Exit code 1 if the run was stopped early (unstable, or a drive stopped).
    Run(run_cmd::RunArgs),
    /// List the built-in assemblies.
    Assemblies(assemblies::AssembliesArgs),
    /// Synthesize an assembly's model (D-H table, link dynamics, bounds) from its module data.
    Model(model_cmd::ModelArgs),
    /// Write the URDF of an assembly.
    Urdf(urdf_cmd::UrdfArgs),
    /// Check a catalog (and an assembly) and report every problem; exit code 1 if any.
    Validate(validate_cmd::ValidateArgs),
    /// Worst-case CAN cycle budget: frames, bits, cycle time and highest rate for the joints of N
    /// modules (one command slot and one feedback frame per joint; an elastic joint adds a
    /// motor-feedback frame on classic CAN, and sends one 16-byte frame instead on CAN FD).
    BusBudget(bus_budget::BusBudgetArgs),
    /// Evaluate kinematics and dynamics (M, C, g, NEA, NEA*, IANEA*) of an assembly at given states.
    Eval(eval::EvalArgs),
    /// Median ns per call of the kinematics and dynamics algorithms on an assembly; `--jitter`:
    /// the control loop's timing on the wall clock.
    Bench(bench::BenchArgs),
    /// Identify a joint's rotor inertia and friction over a bus (§2.6.2); `--write` stores them
    /// into the module's record through service mode.
    Identify(identify::IdentifyArgs),
    /// Check a model against a logged run (MCAP): per-joint RMS torque difference (§2.6.3).
    CheckModel(check_model::CheckModelArgs),
    /// A module's record as the firmware stores it: `encode` one from a catalog's module type and
    /// a serial, `show` (decode and validate) one.
    Record(record_cmd::RecordArgs),
    /// Write a record file into module K of a bus (service mode: download, commit, read-back),
    /// then check that a fresh discovery uploads it; refused while the arm is operational.
    WriteRecord(write_record::WriteRecordArgs),
    /// Run the emulator as its own process on the wall clock behind a Unix socket, for
    /// `modrob run --bus unix:PATH`; report its lateness and the joints after the coordinator left.
    #[cfg(feature = "emulator")]
    Emulate(emulate::EmulateArgs),
    /// The simulation test bed of thesis §3.5: one scenario (S1–S4 of Tab. 3.3) on the two-link
    /// arm with a robust controller (id, cr, ia-id, ia-pb, ra), no bus; metrics and plots.
    #[cfg(feature = "emulator")]
    Scenario(scenario::ScenarioArgs),
    /// Every experiment of the thesis's chapters 2–4 in emulation, each judged against the
    /// thesis's claim: per figure an SVG and a metrics JSON, and `report.html`.
    #[cfg(feature = "emulator")]
    Reproduce(reproduce_cmd::ReproduceArgs),
    /// Many control cycles on the emulator under a random schedule of the fault matrix's faults:
    /// per fault type count, outcomes and reaction times, panics, and whether memory grew.
    #[cfg(feature = "emulator")]
    Soak(soak::SoakArgs),
}

/// Runs a parsed command line and returns the process exit code.
pub fn main(cli: Cli) -> ExitCode {
    let result = match &cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Discover(a) => discover::run(a),
        Command::Run(a) => run_cmd::run_cmd(a),
        Command::Assemblies(a) => assemblies::run(a),
        Command::Model(a) => model_cmd::run(a),
        Command::Urdf(a) => urdf_cmd::run(a),
        Command::Validate(a) => validate_cmd::run(a),
        Command::BusBudget(a) => bus_budget::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Identify(a) => identify::run(a),
        Command::CheckModel(a) => check_model::run(a),
        Command::Record(a) => record_cmd::run(a),
        Command::WriteRecord(a) => write_record::run(a),
        #[cfg(feature = "emulator")]
        Command::Emulate(a) => emulate::run(a),
        #[cfg(feature = "emulator")]
        Command::Scenario(a) => scenario::run_cmd(a),
        #[cfg(feature = "emulator")]
        Command::Reproduce(a) => reproduce_cmd::run(a),
        #[cfg(feature = "emulator")]
        Command::Soak(a) => soak::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// The discovery options the bus commands share: `expect` modules (None: the assembly's on
/// `sim:`, none otherwise), `timeout_ms` per answer, and the makers `trust` names.
pub(crate) fn discovery_options(
    expect: Option<usize>,
    timeout_ms: u64,
    trust: &trust_args::TrustArgs,
) -> Result<crate::coordinator::discovery::Options, String> {
    Ok(crate::coordinator::discovery::Options {
        expected: expect,
        timeout_us: timeout_ms.max(1) * 1000,
        trust: trust.trust()?,
        ..Default::default()
    })
}

/// `medium` captured into the file `path` (`--capture`) in candump log format, stamped like
/// candump: epoch seconds, the wall clock now plus the virtual bus time (can-utils' log2asc
/// takes a time of 0 s for "no frame yet" and would restart its output at every frame of a
/// capture from 0 s).
#[cfg(feature = "emulator")]
pub(crate) fn capture_to<M: sim::bus::Medium>(
    medium: M,
    path: &std::path::Path,
) -> Result<sim::bus::candump::Capture<M, Box<dyn std::io::Write + Send>>, String> {
    let file = std::fs::File::create(path).map_err(|e| format!("--capture {}: {e}", path.display()))?;
    let out: Box<dyn std::io::Write + Send> = Box::new(std::io::BufWriter::new(file));
    let epoch_us =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
    Ok(sim::bus::candump::Capture::new(medium, out).epoch_us(epoch_us))
}

/// The emulator running `assembly` (a built-in name or an assembly file) for a `sim:` bus; sets
/// `expected` to its module count unless given. Returns the bus and the assembly's name.
#[cfg(feature = "emulator")]
pub(crate) fn emulated(
    assembly: &str,
    options: sim::emulator::EmulatorOptions,
    expected: &mut Option<usize>,
) -> Result<(crate::coordinator::bus::EmuBus, String), Box<dyn std::error::Error>> {
    let loaded = crate::model::catalog::load_assembly(assembly, None)?;
    expected.get_or_insert(loaded.modules.len());
    Ok((crate::coordinator::bus::emulate(&loaded.modules, options)?, loaded.name))
}
