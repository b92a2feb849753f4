//! `modrob run`: a controlled run of the arm on a bus (the emulator or SocketCAN), with telemetry
//! logs, plots and a JSON summary ([`crate::coordinator::run`]).
use super::emu_args::EmuArgs;
use super::CmdResult;
use crate::control::factory::ControllerKind;
use crate::control::gains::Gains;
use crate::control::trajectory::spec::{TaskSpec, TrajectorySpec};
use crate::control::trajectory::{Blend, ViaPoints};
use crate::control::{FrictionGuess, JointController};
#[cfg(feature = "emulator")]
use crate::coordinator::bus::EmuBus;
use crate::coordinator::bus::{BusSpec, CanBus, SocketBus};
use crate::coordinator::discovery::Options as DiscoverOptions;
use crate::coordinator::link::Link;
#[cfg(feature = "emulator")]
use crate::coordinator::reassemble::Script;
use crate::coordinator::run::{run, Hooks, RunError, RunReport, RunSpec, TickHook};
use crate::dynamics::DynModel;
#[cfg(feature = "emulator")]
use crate::model::catalog;
use crate::telemetry::{Recorder, Sample};
#[cfg(feature = "emulator")]
use sim::bus::fault::{FaultInjector, Faults};
#[cfg(feature = "emulator")]
use sim::bus::{Ideal, Medium};
#[cfg(feature = "emulator")]
use sim::emulator::Emulator;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Friction guess of the model-based controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum GuessArg {
    /// The module data's β_v, β_c.
    Nominal,
    /// β_v = β_c = 0 (Fig. 2.16).
    Zero,
}

/// Run a controller on the arm: discover, synthesize, enable, track a joint-space trajectory
/// (or a task-space one through CLIK), stop safely. Exit code 0 when the run completed, 1 when it
/// was stopped early — the tracking error exceeded `--unstable-rad`, or a module stopped a drive
/// (limit, watchdog, fault) and the whole arm was stopped safely —, 2 on errors, 130 / 143 when
/// Ctrl-C / SIGTERM stopped it (safely: quick stop, brakes, disable voltage; a second signal
/// ends the process at once and leaves the joints to the modules' command watchdog).
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// `sim:ASSEMBLY` (the emulator running a built-in assembly or an assembly file, in virtual
    /// time), `socketcan:IFACE`, or `unix:PATH` (a `modrob emulate --socket PATH` process: the
    /// emulator on the wall clock, driven through the SocketCAN code path).
    #[arg(long, default_value = "sim:lwa4p")]
    pub bus: BusSpec,
    /// Joint-space controller: inverse dynamics (eq. 2.31), passivity-based (eq. 2.35), PB with
    /// adaptive friction compensation (eqs. 2.37–2.39), decentralized PID (§2.6.4).
    #[arg(long, value_enum, default_value_t = ControllerKind::Pb)]
    pub controller: ControllerKind,
    /// Joint trajectory: `b1` (Tab. B.1, quintic), `b2`–`b4` (Tab. B.2–B.4, septic), `sin2`
    /// (sin² moves, §4.7.1) or a CSV file of via points (`t,q1,…,qN`, `-` = no knot). An arm with
    /// N ≠ 6 joints uses the first min(N, 6) columns and holds further joints at 0.
    #[arg(long, default_value = "b1")]
    pub trajectory: String,
    /// Task-space reference through second-order CLIK instead of `--trajectory`: `whiteboard`
    /// (writes "MR" on a vertical board in front of the start pose) or a CSV file of tool poses
    /// (`t,x,y,z,qw,qx,qy,qz` per knot after a header line; world frame, m, unit quaternion).
    #[arg(long)]
    pub task: Option<String>,
    /// Start configuration of a task run, comma-separated joint values (rad / m); default a
    /// well-conditioned pose for 6 or 7 joints.
    #[arg(long, value_delimiter = ',')]
    pub task_start: Option<Vec<f64>>,
    /// Friction the model-based controllers start from.
    #[arg(long, value_enum, default_value_t = GuessArg::Nominal)]
    pub friction_guess: GuessArg,
    /// Payload at the tool, kg (emulator only: added to the plant's truth, unknown to the
    /// controller).
    #[arg(long)]
    pub payload: Option<f64>,
    /// Gains file (TOML, one section per controller, every entry optional: `[id] omega_n, zeta,
    /// ki`, `[pb] k, weighted`, `[pbafc]`, `[pid]`, `[ia_id]`, `[ia_pb]`, `[cr]`, `[ra]`, the CLIK of
    /// `--task` runs `[clik] kp, kv, ko, kw, kappa`, and for the
    /// elastic laws `[eid] k_id`, `[idpb]`/`[ffwd_idpb]`/`[epd]` `k_hy1, k_hy2, k_hy3, lambda,
    /// eq_4_55`, `[epb] kv, lambda_q, lambda_theta`, `[reg_pd]`/`[reg_pd_gravity]`/`[ffwd_fbk]`
    /// `motor_omega, motor_zeta`, `[elastic] virtual_omega, observer, kkf_c, kkf_acceleration`;
    /// see the README).
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Online gain changes: CSV `time_s,gain,factor` (from reference time time_s on, gain =
    /// factor × its initial value; e.g. `4.0,lambda,0.75`). Elastic-joint laws only.
    #[arg(long)]
    pub gain_schedule: Option<PathBuf>,
    /// Run the trajectory K times back to back.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Start tracking with an error q(0) − q_d(0) (thesis §3.6's IC₂): `ic2` = 2ε(1, −1, 1, −1, …)
    /// with ε of the `[ia_pb]` gains (default 1e-2 rad), `ic2:SCALE` = SCALE × that, or one offset
    /// per joint `RAD,RAD,…` (m for a prismatic joint). The approach move goes to q_d(0) + offset
    /// and the controller is reset when tracking starts (q̇(0) = 0: the approach ends at rest);
    /// first assembly only.
    /// Refused when the count differs from the joints or q_d(0) + offset leaves a joint's limits.
    /// The initial transient counts in max ‖e‖ unless `--settle` outlasts it; the JSON's
    /// `initial_err_rad` is ‖e‖ at the first tracking cycle.
    #[arg(long, allow_hyphen_values = true)]
    pub initial_error: Option<String>,
    /// Reference time of tracking before the errors count in max ‖e‖ / RMS ‖e‖, s.
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    pub settle: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Reference time to run, s (default: the trajectory's duration × `--repeat`).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Classic CAN (1 Mbit/s) instead of CAN FD (1 / 5 Mbit/s). Six joints at 1 kHz do not fit
    /// classic CAN (`modrob bus-budget`).
    #[arg(long)]
    pub classic: bool,
    #[command(flatten)]
    pub emu: EmuArgs,
    #[command(flatten)]
    pub trust: super::trust_args::TrustArgs,
    /// Emulator only: probability that a frame is lost on the wire.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// ‖e‖ above which the run counts as unstable and is stopped safely, rad.
    #[arg(long, default_value_t = 0.5)]
    pub unstable_rad: f64,
    /// Telemetry as MCAP (one JSON channel per quantity).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Telemetry as CSV (one row per cycle).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Emulator only: bus capture in can-utils candump log format, stamped with epoch seconds (the
    /// wall clock at the start of the run plus the virtual bus time).
    #[arg(long)]
    pub capture: Option<PathBuf>,
    /// Write SVG plots into this directory: joint errors, error norm, torques, torque norm ‖u‖, task
    /// errors (task runs) and, for ia-id / ia-pb, each [Φ_J] with the true w_J (on a sim: bus).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Emulator only: a re-assembly script of timed `unplug K`, `plug K|all`, `power-cycle K`,
    /// `swap K CATALOG:TYPE`, `replace K MOD…` events (bus time in s, modules 0-based in chain
    /// order; see README). The coordinator notices each change, stops safely, rediscovers,
    /// re-synthesizes and resumes.
    #[arg(long)]
    pub reassemble: Option<PathBuf>,
    /// Print one JSON document (the summary) as the last stdout line.
    #[arg(long)]
    pub json: bool,
    /// Run the control loop under SCHED_FIFO (priority 49) with locked memory; fails with a
    /// message if the system refuses (needs CAP_SYS_NICE and CAP_IPC_LOCK or matching limits).
    #[arg(long)]
    pub rt: bool,
    /// Gains given in code instead of `--gains FILE` (`modrob reproduce`); takes precedence.
    #[arg(skip)]
    pub gains_inline: Option<Gains>,
    /// Keep every sample in [`Finished::samples`] even without `--plot` (`modrob reproduce`).
    #[arg(skip)]
    pub keep_samples: bool,
}

impl RunArgs {
    /// `modrob run`'s defaults on `bus` with `controller` (Tab. B.1 at 1 kHz over CAN FD, the
    /// realistic emulated arm, nothing logged), for commands that run the loop themselves.
    pub fn new(bus: BusSpec, controller: ControllerKind) -> RunArgs {
        RunArgs {
            bus,
            controller,
            trajectory: "b1".into(),
            task: None,
            task_start: None,
            friction_guess: GuessArg::Nominal,
            payload: None,
            gains: None,
            gain_schedule: None,
            repeat: 1,
            initial_error: None,
            settle: 0.5,
            rate: 1000.0,
            duration: None,
            classic: false,
            emu: EmuArgs::default(),
            trust: Default::default(),
            loss: 0.0,
            unstable_rad: 0.5,
            log: None,
            csv: None,
            capture: None,
            plot: None,
            reassemble: None,
            json: true,
            rt: false,
            gains_inline: None,
            keep_samples: false,
        }
    }
}

impl RunArgs {
    /// The run specification of these arguments (reads `--gains` and a trajectory file).
    pub fn spec(&self) -> Result<RunSpec, Box<dyn std::error::Error>> {
        let trajectory = match self.trajectory.as_str() {
            "b1" => TrajectorySpec::Table(1),
            "b2" => TrajectorySpec::Table(2),
            "b3" => TrajectorySpec::Table(3),
            "b4" => TrajectorySpec::Table(4),
            "sin2" => TrajectorySpec::Sin2,
            file => {
                let text = std::fs::read_to_string(file)
                    .map_err(|e| format!("--trajectory {file}: {e} (expected b1, b2, b3, b4, sin2 or a CSV file)"))?;
                TrajectorySpec::File(
                    ViaPoints::from_csv(&text, Blend::Quintic).map_err(|e| format!("--trajectory {file}: {e}"))?,
                )
            }
        };
        let task = match self.task.as_deref() {
            None => None,
            Some("whiteboard") => Some(TaskSpec::Whiteboard),
            Some(file) => {
                let text = std::fs::read_to_string(file)
                    .map_err(|e| format!("--task {file}: {e} (expected `whiteboard` or a CSV file of poses)"))?;
                Some(TaskSpec::File(
                    crate::control::trajectory::TaskViaPoints::from_csv(&text)
                        .map_err(|e| format!("--task {file}: {e}"))?,
                ))
            }
        };
        let gains = match (&self.gains_inline, &self.gains) {
            (Some(g), _) => g.clone(),
            (None, None) => Gains::default(),
            (None, Some(p)) => {
                let text = std::fs::read_to_string(p).map_err(|e| format!("--gains {}: {e}", p.display()))?;
                Gains::from_toml(&text).map_err(|e| format!("--gains {}: {e}", p.display()))?
            }
        };
        let gain_schedule = match &self.gain_schedule {
            None => None,
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| format!("--gain-schedule {}: {e}", p.display()))?;
                Some(
                    crate::control::schedule::GainSchedule::from_csv(&text)
                        .map_err(|e| format!("--gain-schedule {}: {e}", p.display()))?,
                )
            }
        };
        if !(self.rate.is_finite() && self.rate > 0.0 && self.rate <= 10_000.0) {
            return Err(format!("--rate {}: must be in (0, 10000] Hz", self.rate).into());
        }
        if self.repeat == 0 {
            return Err("--repeat 0: must be at least 1".into());
        }
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(format!("--duration {d}: must be a positive number of seconds").into());
            }
        }
        if !(0.0..1.0).contains(&self.loss) {
            return Err(format!("--loss {}: must be in [0, 1)", self.loss).into());
        }
        if let Some(p) = self.payload {
            if !(p.is_finite() && p >= 0.0) {
                return Err(format!("--payload {p}: must be a mass ≥ 0 kg").into());
            }
        }
        if !(self.unstable_rad.is_finite() && self.unstable_rad > 0.0) {
            return Err(format!("--unstable-rad {}: must be > 0", self.unstable_rad).into());
        }
        if !(self.settle.is_finite() && self.settle >= 0.0) {
            return Err(format!("--settle {}: must be ≥ 0 s", self.settle).into());
        }
        let initial_error = match &self.initial_error {
            None => None,
            Some(t) => {
                Some(crate::coordinator::run::InitialError::parse(t).map_err(|e| format!("--initial-error {t}: {e}"))?)
            }
        };
        Ok(RunSpec {
            controller: self.controller,
            gains,
            friction_guess: match self.friction_guess {
                GuessArg::Nominal => FrictionGuess::Nominal,
                GuessArg::Zero => FrictionGuess::Zero,
            },
            trajectory,
            task,
            task_start: self.task_start.clone(),
            rate_hz: self.rate,
            fd: !self.classic,
            duration_s: self.duration,
            repeat: self.repeat,
            unstable_rad: self.unstable_rad,
            gain_schedule,
            initial_error,
            settle_s: self.settle,
            ..RunSpec::default()
        })
    }
}

/// What a finished run hands back to the caller (`run`, `demo`).
pub struct Finished {
    pub report: RunReport,
    pub samples: Vec<Sample>,
    pub plots: Vec<PathBuf>,
    /// Wall time of the whole command, s.
    pub wall_s: f64,
    /// Bus label.
    pub bus: String,
    /// The signal (SIGINT 2, SIGTERM 15) that interrupted the run.
    pub signal: Option<i32>,
    /// Under which conditions the figures were measured (the emulator's realism; empty on a real
    /// bus).
    pub conditions: String,
    /// What the first discovery found, as `modrob demo` prints it: the modules in chain order,
    /// the synthesized D-H table and link masses, the controller and its gains.
    pub story: String,
    /// An IA law's \[Φ\] against the emulator's truth (`sim:` buses, one chain).
    pub enclosure: Option<crate::telemetry::enclosure::EnclosureCheck>,
    /// With `enclosure` and kept `samples`: w per sample, aligned with them (NaN rows without
    /// \[Φ\]), N·m; empty otherwise.
    pub truth_w: Vec<[f64; crate::model::MAX_DOF]>,
}

/// A progress bar on stderr fed from an atomic counter by its own thread, so that the control
/// loop never draws (hidden when stderr is not a terminal).
struct Progress {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Progress {
    fn start(total_ms: u64, counter: Arc<AtomicU64>, quiet: bool) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = (!quiet).then(|| {
            std::thread::spawn(move || {
                let bar =
                    indicatif::ProgressBar::with_draw_target(Some(total_ms), indicatif::ProgressDrawTarget::stderr());
                if let Ok(style) = indicatif::ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} ms of reference",
                ) {
                    bar.set_style(style);
                }
                while !s.load(Ordering::Relaxed) {
                    bar.set_position(counter.load(Ordering::Relaxed));
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
                bar.finish_and_clear();
            })
        });
        Progress { stop, thread }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The plant's true model for the records discovery downloaded, when it is known (the
/// in-process emulator): what an IA law's \[Φ\] is checked against.
type TruthFn<'a> = &'a dyn Fn(&[crate::model::ModuleInstance]) -> Result<DynModel, String>;

/// Runs `spec` on `bus`. `truth`: see [`TruthFn`] ([`crate::telemetry::enclosure`]).
fn drive<B: CanBus>(
    bus: B,
    spec: &RunSpec,
    args: &RunArgs,
    expected: Option<usize>,
    label: &str,
    tick: Option<TickHook<'_, B>>,
    truth: Option<TruthFn<'_>>,
) -> Result<Finished, Box<dyn std::error::Error>> {
    let start = std::time::Instant::now();
    let mut spec = spec.clone();
    spec.discover = DiscoverOptions { expected, trust: args.trust.trust()?, ..DiscoverOptions::default() };
    let mut link = Link::new(bus, spec.discover.poll_us);
    let keep = args.plot.is_some() || args.keep_samples;
    let recorder = Recorder::new(args.log.as_deref(), args.csv.as_deref(), keep)?;
    let counter = Arc::new(AtomicU64::new(0));
    let nominal = match &spec.task {
        Some(TaskSpec::Whiteboard) => 12.0,
        Some(TaskSpec::File(v)) => crate::control::trajectory::TaskTrajectory::duration(v),
        None => spec.trajectory.build(1).duration() * spec.repeat as f64,
    };
    let total_ms = (spec.duration_s.unwrap_or(nominal) * 1000.0) as u64;
    let progress = Progress::start(total_ms, counter.clone(), args.json);
    let signals = Signals::install()?;
    if args.rt {
        crate::coordinator::realtime::enter()?;
    }
    let mut story = None;
    // The model the IA law's [Φ] is relative to and the true one, from the first discovery; the
    // sink counts the cycles whose [Φ] contains w (two NEA* per cycle, no allocation, no stored
    // samples: a truth exists only on the emulator, whose clock is virtual).
    let models: std::cell::OnceCell<(DynModel, Result<DynModel, String>)> = std::cell::OnceCell::new();
    let counts = std::cell::RefCell::new(crate::telemetry::enclosure::EnclosureCheck::default());
    let result = {
        let mut sink = |s: &Sample| {
            recorder.push(s);
            if let Some((n0, Ok(t))) = models.get() {
                counts.borrow_mut().add(s, t, n0);
            }
        };
        let mut tick = tick;
        // Shorten the callback's trait-object lifetime to the hooks' one.
        #[allow(clippy::type_complexity)]
        let tick: Option<&mut dyn FnMut(&mut B, f64)> = match tick.as_mut() {
            Some(f) => Some(&mut **f),
            None => None,
        };
        let mut on_discovery = |d: &crate::coordinator::discovery::Discovery, c: &dyn JointController| {
            if story.is_none() {
                // Once, before the first cycle (not on the cyclic path).
                for w in super::trust_args::unverified_warnings(d) {
                    eprintln!("{w}");
                }
                story = Some(super::demo::story(d, c));
                if let (Some(n0), Some(f)) = (c.phi_model(), truth) {
                    let _ = models.set((n0.clone(), f(&d.instances)));
                }
            }
        };
        let mut hooks: Hooks<'_, B> = Hooks {
            telemetry: Some(&mut sink),
            tick,
            progress: Some(&counter),
            interrupt: Some(&signals.stop),
            discovered: Some(&mut on_discovery),
        };
        run(&mut link, &spec, &mut hooks)
    };
    if args.rt {
        crate::coordinator::realtime::leave();
    }
    let signal = signals.finish();
    drop(progress);
    let recording = recorder.finish()?;
    let mut report = result?;
    // [Φ] against the truth, for one chain only (a re-assembled arm has another truth).
    let (enclosure, truth_w) = match models.get() {
        Some((n0, Ok(t))) if report.reassemblies.is_empty() => {
            let c = counts.into_inner();
            // w for the plots and the caller, when the samples are kept anyway.
            let w = crate::telemetry::enclosure::perturbations(&recording.samples, t, n0);
            ((c.samples > 0).then_some(c), w)
        }
        Some((_, Err(e))) => {
            eprintln!("warning: [Φ] not checked against the emulator's truth: {e}");
            (None, Vec::new())
        }
        _ => (None, Vec::new()),
    };
    if let Some(c) = &enclosure {
        report.enclosure_rate = Some(c.rate());
        report.enclosure_max_excess_nm = Some(c.max_excess_nm);
    }
    if recording.dropped > 0 {
        eprintln!("warning: {} telemetry sample(s) dropped (logger too slow)", recording.dropped);
    }
    let plots = match &args.plot {
        Some(dir) => {
            std::fs::create_dir_all(dir).map_err(|e| format!("--plot {}: {e}", dir.display()))?;
            crate::telemetry::plot::plot_run(
                dir,
                &recording.samples,
                &format!("{} on {label}, {} Hz", report.controller, report.rate_hz),
                (enclosure.is_some() && !truth_w.is_empty()).then_some(&truth_w[..]),
            )?
        }
        None => Vec::new(),
    };
    Ok(Finished {
        report,
        samples: recording.samples,
        plots,
        wall_s: start.elapsed().as_secs_f64(),
        bus: label.to_string(),
        signal,
        conditions: String::new(),
        story: story.unwrap_or_default(),
        enclosure,
        truth_w,
    })
}

/// SIGINT and SIGTERM during a run: the first sets `stop` (the run loop stops the drives safely
/// and ends); once `stop` is set, a further signal takes its default action at once.
struct Signals {
    stop: Arc<AtomicBool>,
    number: Arc<std::sync::atomic::AtomicUsize>,
}

impl Signals {
    fn install() -> Result<Self, Box<dyn std::error::Error>> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let stop = Arc::new(AtomicBool::new(false));
        let number = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        for sig in [SIGINT, SIGTERM] {
            let e = |e: std::io::Error| format!("cannot handle signal {sig}: {e}");
            // Order matters: the conditional default sees `stop` before this signal sets it.
            signal_hook::flag::register_conditional_default(sig, stop.clone()).map_err(e)?;
            signal_hook::flag::register_usize(sig, number.clone(), sig as usize).map_err(e)?;
            signal_hook::flag::register(sig, stop.clone()).map_err(e)?;
        }
        Ok(Signals { stop, number })
    }

    /// The signal that interrupted the run, if any; from now on the next signal ends the process.
    fn finish(&self) -> Option<i32> {
        let n = self.number.load(Ordering::SeqCst);
        self.stop.store(true, Ordering::SeqCst);
        (n != 0).then_some(n as i32)
    }
}

#[cfg(feature = "emulator")]
fn on_emulator<M: Medium + 'static>(
    asm: &[(protocol::ModuleData<f64>, usize, u32)],
    options: sim::emulator::EmulatorOptions,
    medium: M,
    spec: &RunSpec,
    args: &RunArgs,
    label: &str,
) -> Result<Finished, Box<dyn std::error::Error>> {
    // The plant's truth, for an IA law's [Φ] (one chain: not with --reassemble).
    let plant = options.plant.clone();
    let truth = |records: &[crate::model::ModuleInstance]| crate::coordinator::bus::true_model(records, &plant);
    let ia = matches!(args.controller, ControllerKind::IaId | ControllerKind::IaPb);
    let emu = Emulator::with_medium(asm, options, medium)?;
    match &args.reassemble {
        None => drive(EmuBus::new(emu), spec, args, Some(asm.len()), label, None, ia.then_some(&truth as TruthFn)),
        Some(path) => {
            let mut script = Script::from_file(path).map_err(|e| format!("--reassemble {}: {e}", path.display()))?;
            let mut tick = |bus: &mut EmuBus<M>, t: f64| script.tick(bus, t);
            // The chain changes: the module count is not known in advance.
            let f = drive(EmuBus::new(emu), spec, args, None, label, Some(&mut tick), None)?;
            for (t, line, r) in &script.log {
                if let Err(e) = r {
                    eprintln!("warning: --reassemble line {line} at t = {t:.3} s: {e}");
                }
            }
            Ok(f)
        }
    }
}

/// Runs `args` and returns the report, the samples kept and the plots written.
pub fn execute(args: &RunArgs) -> Result<Finished, Box<dyn std::error::Error>> {
    let spec = args.spec()?;
    match &args.bus {
        #[cfg(not(feature = "emulator"))]
        BusSpec::Sim(_) => Err(crate::coordinator::bus::no_emulator(&args.bus).into()),
        #[cfg(feature = "emulator")]
        BusSpec::Sim(name) => {
            let loaded = catalog::load_assembly(name, None)?;
            let asm = crate::coordinator::bus::emulator_chain(&loaded.modules);
            let mut options = args.emu.options(spec.rate_hz, spec.fd)?;
            if let Some(kg) = args.payload.filter(|kg| *kg > 0.0) {
                options.plant.payload = Some(sim::plant::arms::point_mass(kg, [0.0; 3]));
            }
            let faults = Faults { drop_prob: args.loss, ..Faults::default() };
            let injector = FaultInjector::new(Ideal, faults, 1);
            let label = format!("sim:{}", loaded.name);
            let finished = match &args.capture {
                Some(path) => on_emulator(&asm, options, super::capture_to(injector, path)?, &spec, args, &label),
                None => on_emulator(&asm, options, injector, &spec, args, &label),
            };
            finished.map(|f| Finished { conditions: args.emu.conditions(), ..f })
        }
        BusSpec::SocketCan(_) | BusSpec::Unix(_) => {
            if args.payload.is_some() || args.loss > 0.0 || args.capture.is_some() || args.emu.given() {
                return Err("--payload, --loss, --capture, --ideal, --reality-seed, --encoder-noise and --velocity-noise act on the in-process emulator; use a sim: bus (for a capture of a real bus use candump; the options of a unix: bus are `modrob emulate`'s)".into());
            }
            if args.reassemble.is_some() {
                return Err("--reassemble acts on the in-process emulator; on a real bus, re-assemble by hand (the coordinator notices it)".into());
            }
            match &args.bus {
                BusSpec::Unix(path) => {
                    drive(SocketBus::open_unix(path)?, &spec, args, None, &args.bus.to_string(), None, None)
                }
                BusSpec::SocketCan(iface) => {
                    drive(SocketBus::open(iface)?, &spec, args, None, &args.bus.to_string(), None, None)
                }
                BusSpec::Sim(_) => unreachable!("matched above"),
            }
        }
    }
}

/// The human summary of a run.
pub fn summary(f: &Finished) -> String {
    let r = &f.report;
    let mut s = format!(
        "{} module(s), {} joint(s) on {}: {} at {} Hz for {:.2} s of reference\n",
        r.modules, r.dof, f.bus, r.controller, r.rate_hz, r.duration_s
    );
    if !f.conditions.is_empty() {
        s += &format!("  emulated: {}\n", f.conditions);
    }
    s += &format!(
        "  tracking (after {} s): max ‖e‖ = {:.3e} rad, RMS ‖e‖ = {:.3e} rad\n",
        r.settle_s, r.max_err_rad, r.rms_err_rad
    );
    if r.initial_err_rad >= 1e-3 {
        s += &format!("  initial error ‖e(0)‖ = {:.3e} rad\n", r.initial_err_rad);
    }
    if let (Some(a), Some(b)) = (r.err_first_third_rad, r.err_last_third_rad) {
        s += &format!(
            "  adaptation: RMS ‖e‖ first third {a:.3e} rad, last third {b:.3e} rad (ratio {:.2})\n",
            if a > 0.0 { b / a } else { 0.0 }
        );
    }
    if let (Some(p), Some(o), Some(t)) = (r.ik_pos_err_m, r.ik_ori_err_rad, r.task_pos_err_m) {
        s += &format!("  task: CLIK error ≤ {p:.2e} m / {o:.2e} rad, tool position error ≤ {t:.2e} m\n");
    }
    s += &format!(
        "  bus: load {}, {} deadline miss(es), {} feedback frame(s) lost; host compute {:.1} µs mean, {:.1} µs max per cycle\n",
        r.bus_load.map_or("n/a".into(), |l| format!("{:.1} %", 100.0 * l)),
        r.deadline_misses,
        r.frames_lost,
        r.compute_us_mean,
        r.compute_us_max
    );
    let j = &r.period_jitter_us;
    s += &format!(
        "  loop: period jitter p50 {} µs, p99 {} µs, max {} µs; {} overrun(s){}\n",
        j.p50,
        j.p99,
        j.max,
        r.overruns,
        if r.bus_load.is_some() { " (virtual clock)" } else { "" }
    );
    if let (Some(rate), Some(x)) = (r.enclosure_rate, r.enclosure_max_excess_nm) {
        s += &format!(
            "  [Φ] ⊇ w at the emulator's truth in {:.2} % of the cycles (worst excess {x:.3e} N·m; guaranteed only for a truth inside [Δ])\n",
            100.0 * rate
        );
    }
    if r.saturated_cycles > 0 {
        s += &format!("  {} cycle(s) with a joint at its torque limit\n", r.saturated_cycles);
    }
    for x in &r.reassemblies {
        s += &format!(
            "  re-assembly at t_ref = {:.3} s: {} → stopped after {:.1} period(s), now {} module(s) / {} joint(s), down {:.3} s\n",
            x.t_ref, x.cause, x.stop_periods, x.modules, x.dof, x.downtime_s
        );
    }
    for e in &r.events {
        s += &format!("  event: {e}\n");
    }
    if let Some(h) = &r.halted {
        s += &format!("  HALTED: {h}; the arm was stopped safely\n");
    }
    if let Some(t) = r.interrupted_at_s {
        s += &format!("  INTERRUPTED at t_ref = {t:.3} s; the arm was stopped safely\n");
    }
    if let Some(t) = r.unstable_at_s {
        s += &format!("  UNSTABLE: ‖e‖ exceeded the threshold at t_ref = {t:.3} s; the arm was stopped safely\n");
    }
    for p in &f.plots {
        s += &format!("  plot: {}\n", p.display());
    }
    s += &format!("  wall time {:.2} s\n", f.wall_s);
    s
}

/// The exit code of a finished run: 128 + the signal if one interrupted it, 1 if it was stopped
/// as unstable or halted.
pub fn exit_code(f: &Finished) -> ExitCode {
    let r = &f.report;
    if let Some(sig) = f.signal {
        ExitCode::from((128 + sig.clamp(1, 127)) as u8)
    } else if r.unstable_at_s.is_some() || r.halted.is_some() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

pub fn run_cmd(args: &RunArgs) -> CmdResult {
    let f = match execute(args) {
        Ok(f) => f,
        Err(e) if matches!(e.downcast_ref::<RunError>(), Some(RunError::Interrupted)) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(130));
        }
        Err(e) => return Err(e),
    };
    print!("{}", summary(&f));
    if args.json {
        println!("{}", serde_json::to_string(&f.report)?);
    }
    Ok(exit_code(&f))
}
