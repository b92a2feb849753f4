//! A controlled run of a discovered arm over a bus: discovery → synthesis → controller →
//! enable → cyclic control along a reference → safe stop, with re-assembly when the chain
//! changes (thesis §2.1: "seconds after assembly the arm runs a controller tuned for exactly that
//! assembly").
//!
//! # Phases of one assembly
//!
//! 1. [`crate::coordinator::discovery::discover`] the chain, synthesize the model, build the controller from
//!    it (gains independent of the assembly, [`crate::control`]).
//! 2. [`Cyclic::enable`]: drives enabled while holding the measured pose (gravity compensation).
//! 3. **Approach**: if the measured q is away from the reference start, a quintic joint move to it
//!    (`approach_speed` rad/s on the farthest joint, at least 0.5 s); not counted in the errors.
//!    With [`RunSpec::initial_error`] the move goes to q_d(0) + offset instead (first assembly
//!    only), and the controller is reset when tracking starts: tracking begins from
//!    q(0) − q_d(0) = offset with the controller's initial state (thesis §3.6's IC₂).
//! 4. **Track** the reference from its time `t_ref` (0 on the first assembly; after a re-assembly
//!    the time at which the previous assembly stopped).
//! 5. The run ends at the reference's end (× `repeat`) or `duration_s`, or when
//!    [`Hooks::interrupt`] is set, with a safe stop ([`Cyclic::safe_stop`]). Any other way out
//!    after enabling — an error, a panic — goes through the same stop (`stop::Enabled`).
//!
//! Cycles run on a fixed grid ([`crate::coordinator::grid`]); every cycle's controller,
//! reference and telemetry get its measured time.
//!
//! A supervision event ([`crate::coordinator::cyclic::Event`]: a module lost, appeared or rebooted) while
//! tracking makes the coordinator stop safely, rediscover, re-synthesize and resume: that is a
//! **re-assembly** ([`Reassembly`]). A tracking error above `unstable_rad` stops the run safely
//! and marks it unstable.
//!
//! # Metrics (after the first `settle_s` of tracking of each assembly, 0.5 s by default)
//!
//! `max_err_rad` = max ‖e(t)‖ (with an initial error its transient counts unless `settle_s`
//! outlasts it), `initial_err_rad` = ‖e‖ at the first tracking cycle, `rms_err_rad` = RMS ‖e‖,
//! the first/last third RMS over the reference time (for PBAFC's adaptation, Fig. 2.16), and for
//! task-space runs the largest CLIK errors and the largest actual tool position error.

mod approach;
mod enable;
mod metrics;
mod reference;
mod stop;
mod track;

use crate::control::factory::{make_controller, ControllerKind};
use crate::control::gains::Gains;
use crate::control::trajectory::spec::{TaskSpec, TrajectorySpec};
use crate::control::{FrictionGuess, JointController};
use crate::coordinator::bus::CanBus;
use crate::coordinator::cyclic::{CycleStats, Cyclic, CyclicError, CyclicOptions, Event};
use crate::coordinator::discovery::{discover, DiscoverError, Discovery, Options as DiscoverOptions};
use crate::coordinator::grid::{Jitter, JitterSummary};
use crate::coordinator::link::Link;
use crate::dynamics::DynModel;
use crate::model::MAX_DOF;
use crate::telemetry::Sample as Telemetry;
use approach::Approach;
pub use approach::InitialError;
use enable::enable;
use metrics::{Events, Metrics};
use reference::Reference;
use stop::reset_addresses;
use track::{track, Assembly, Progress, TrackEnd};

/// How long the planned safe stop at the end of an assembly waits for the drives to leave
/// operation, µs of bus time.
const STOP_TIMEOUT_US: u64 = 2_000_000;

/// What to run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub controller: ControllerKind,
    pub gains: Gains,
    pub friction_guess: FrictionGuess,
    pub trajectory: TrajectorySpec,
    /// Task-space reference through CLIK instead of `trajectory`.
    pub task: Option<TaskSpec>,
    /// Start configuration of task runs (default `task_start`).
    pub task_start: Option<Vec<f64>>,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Commands in CAN FD frames.
    pub fd: bool,
    /// Stop after this much reference time, s (default: the reference's duration × `repeat`).
    pub duration_s: Option<f64>,
    /// Run the reference this many times back to back.
    pub repeat: usize,
    /// ‖e‖ above this counts as unstable: the run is stopped safely, rad.
    pub unstable_rad: f64,
    /// Largest joint speed of the approach move, rad/s (m/s); at most half each joint's limit.
    pub approach_speed: f64,
    /// Discovery options (expected module count, timeouts).
    pub discover: DiscoverOptions,
    /// Most re-assemblies before the run gives up.
    pub max_reassemblies: usize,
    /// Online gain changes over reference time (`--gain-schedule`).
    pub gain_schedule: Option<crate::control::schedule::GainSchedule>,
    /// Start tracking with this error (`--initial-error`, thesis §3.6's IC₂; see the module doc).
    pub initial_error: Option<InitialError>,
    /// Reference time of each assembly before its errors count in the metrics, s (≥ 0).
    pub settle_s: f64,
}

impl Default for RunSpec {
    fn default() -> Self {
        RunSpec {
            controller: ControllerKind::Pb,
            gains: Gains::default(),
            friction_guess: FrictionGuess::Nominal,
            trajectory: TrajectorySpec::Table(1),
            task: None,
            task_start: None,
            rate_hz: 1000.0,
            fd: true,
            duration_s: None,
            repeat: 1,
            unstable_rad: 0.5,
            approach_speed: 0.5,
            discover: DiscoverOptions::default(),
            max_reassemblies: 8,
            gain_schedule: None,
            initial_error: None,
            settle_s: 0.5,
        }
    }
}

/// One re-assembly during a run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Reassembly {
    /// Reference time at which it was noticed, s.
    pub t_ref: f64,
    /// Bus time of the event, s.
    pub t_bus: f64,
    /// What was noticed.
    pub cause: String,
    /// Periods from noticing the event to sending the quick stop (the event itself is noticed
    /// [`crate::coordinator::cyclic::LOST_AFTER_CYCLES`] periods after a module's last feedback,
    /// [`CyclicOptions::lost_after`]).
    pub stop_periods: f64,
    /// Modules and joints found by the rediscovery.
    pub modules: usize,
    pub dof: usize,
    /// Bus time from the event to resumed tracking, s.
    pub downtime_s: f64,
}

/// The result of a run (the JSON of `modrob run` / `modrob demo`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RunReport {
    pub modules: usize,
    pub dof: usize,
    pub controller: &'static str,
    pub rate_hz: f64,
    /// Reference time tracked, s (all assemblies).
    pub duration_s: f64,
    /// max ‖e‖ over the tracking cycles after `settle_s` (0.5 s by default) of each assembly, rad.
    pub max_err_rad: f64,
    /// RMS ‖e‖ over the same cycles, rad.
    pub rms_err_rad: f64,
    /// ‖e‖ at the first tracking cycle, rad: about ‖offset‖ with an initial error (IC₂ on six
    /// joints: 2ε√6 ≈ 0.049 rad), near 0 without.
    pub initial_err_rad: f64,
    /// Reference time before the errors counted, s ([`RunSpec::settle_s`]).
    pub settle_s: f64,
    pub deadline_misses: u64,
    /// Cycles not finished by the next grid point (the loop skipped to the one after,
    /// [`crate::coordinator::grid`]).
    pub overruns: u64,
    /// |measured SYNC time − grid time| over all cycles (enable, approach, tracking, stop), µs.
    /// 0 on the in-process emulator, whose clock is virtual.
    pub period_jitter_us: JitterSummary,
    /// Share of the bus time occupied by frames from the start of tracking to the end (emulator;
    /// `null` on SocketCAN).
    pub bus_load: Option<f64>,
    /// Feedback frames expected but not received in time.
    pub frames_lost: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ik_pos_err_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ik_ori_err_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub task_pos_err_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub err_first_third_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub err_last_third_rad: Option<f64>,
    /// Reference time at which ‖e‖ exceeded the instability threshold (the run was stopped).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unstable_at_s: Option<f64>,
    /// Why the run was stopped early: a drive left operation (its module quick-stopped it on a
    /// limit, its watchdog or a fault), so the whole arm was stopped safely. When the module
    /// reported a drive or sensor fault, the text names module (1-based in chain order), joint
    /// and cause: "module 3 joint 1 drive fault: over-temperature".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub halted: Option<String>,
    /// Reference time at which the run was interrupted (Ctrl-C, SIGTERM: [`Hooks::interrupt`])
    /// and stopped safely, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted_at_s: Option<f64>,
    /// Cycles with at least one joint at its torque limit.
    pub saturated_cycles: u64,
    /// Largest and mean host computation per cycle (receive to command), µs of wall time.
    pub compute_us_max: f64,
    pub compute_us_mean: f64,
    pub reassemblies: Vec<Reassembly>,
    /// Events that did not lead to a re-assembly (emergencies).
    pub events: Vec<String>,
    /// IA laws on the in-process emulator (`modrob run --bus sim:…`, no re-assembly): the share
    /// of cycles whose \[Φ\] contained the perturbation w at the emulator's truth
    /// ([`crate::telemetry::enclosure`]). Guaranteed only when the truth lies inside \[Δ\],
    /// which the realistic emulator's reality gap need not respect. `null` otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub enclosure_rate: Option<f64>,
    /// With `enclosure_rate`: how far w lay outside \[Φ\] at worst, N·m (0 when always inside).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub enclosure_max_excess_nm: Option<f64>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("discovery: {0}")]
    Discover(#[from] DiscoverError),
    #[error("{0}")]
    Cyclic(#[from] CyclicError),
    #[error("bus: {0}")]
    Bus(#[from] crate::coordinator::bus::BusError),
    #[error("{0}")]
    Spec(String),
    /// [`Hooks::interrupt`] was set before any drive was enabled.
    #[error("interrupted before the drives were enabled")]
    Interrupted,
    #[error("too many re-assemblies ({0})")]
    TooManyReassemblies(usize),
    /// The chain could not be discovered again after a re-assembly (e.g. a module lost bus-off).
    #[error("rediscovery after \"{cause}\" failed: {error}")]
    Rediscover { cause: String, error: DiscoverError },
}

/// A per-cycle callback on the bus: `(bus, bus time in s)`.
pub type TickHook<'a, B> = &'a mut dyn FnMut(&mut B, f64);

/// Hooks into a run (all optional): telemetry sink, per-cycle callback on the bus (e.g. the
/// re-assembly script acting on the emulator), a progress counter.
pub struct Hooks<'a, B> {
    /// Called with every cycle's telemetry (must not block: e.g. `Recorder::push`).
    pub telemetry: Option<&'a mut dyn FnMut(&Telemetry)>,
    /// Called once per cycle with the bus and the bus time, s.
    pub tick: Option<TickHook<'a, B>>,
    /// Set to the reference time tracked so far, ms (for a progress bar on another thread).
    pub progress: Option<&'a std::sync::atomic::AtomicU64>,
    /// Polled once per cycle: when set (a Ctrl-C / SIGTERM handler), the run stops the drives
    /// safely and ends with [`RunReport::interrupted_at_s`]; before enabling, it ends with
    /// [`RunError::Interrupted`].
    pub interrupt: Option<&'a std::sync::atomic::AtomicBool>,
    /// Called after every discovery (the first and each re-assembly's), before enabling, with
    /// what was found and the controller generated for it (e.g. for `modrob demo`'s story).
    /// Off the cyclic path.
    pub discovered: Option<DiscoveredHook<'a>>,
}

impl<B> Default for Hooks<'_, B> {
    fn default() -> Self {
        Hooks { telemetry: None, tick: None, progress: None, interrupt: None, discovered: None }
    }
}

/// The [`Hooks::discovered`] callback: what discovery found and the controller made for it.
pub type DiscoveredHook<'a> = &'a mut dyn FnMut(&Discovery, &dyn JointController);

/// Runs `spec` on the arm behind `link` (see the module doc).
pub fn run<B: CanBus>(link: &mut Link<B>, spec: &RunSpec, hooks: &mut Hooks<'_, B>) -> Result<RunReport, RunError> {
    if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= 10_000.0) {
        return Err(RunError::Spec(format!("rate {} Hz: must be in (0, 10000]", spec.rate_hz)));
    }
    if spec.repeat == 0 {
        return Err(RunError::Spec("repeat must be at least 1".into()));
    }
    if !(spec.settle_s.is_finite() && spec.settle_s >= 0.0) {
        return Err(RunError::Spec(format!("settle {} s: must be ≥ 0", spec.settle_s)));
    }
    let copt = CyclicOptions::for_rate(spec.rate_hz, spec.fd);
    let dt = copt.period_us as f64 * 1e-6;
    let mut p = Progress {
        t_ref: 0.0,
        cycle: 0,
        unstable_at: None,
        t0_us: None,
        metrics: Metrics::default(),
        events: Events::new(),
    };
    let mut jitter = Jitter::new();
    let mut overruns = 0;
    let mut interrupted_at = None;
    let mut reassemblies: Vec<Reassembly> = Vec::new();
    let mut total_stats = CycleStats::default();
    // Bus time (µs) of the event that started the re-assembly in progress.
    let mut reassembling_since: Option<u64> = None;
    let mut end_ref = f64::INFINITY;
    let (modules, dof) = loop {
        // 1. Discovery, model and controller.
        let d = discover(link, &spec.discover).map_err(|error| match reassemblies.last() {
            Some(r) => RunError::Rediscover { cause: r.cause.clone(), error },
            None => RunError::Discover(error),
        })?;
        let model = d.synthesis.model.clone();
        let n = model.dof();
        if n == 0 || n > MAX_DOF {
            return Err(RunError::Spec(format!("{n} joints: need 1..={MAX_DOF}")));
        }
        let mut cyc = Cyclic::new(&d, &torque_limits(&d), copt.with_deadline_for(d.dof()))?;
        let mut controller =
            make_controller(spec.controller, &model, &spec.gains, spec.friction_guess, dt).map_err(RunError::Spec)?;
        if let Some(s) = &spec.gain_schedule {
            s.check(controller.as_mut()).map_err(RunError::Spec)?;
        }
        if let Some(f) = hooks.discovered.as_mut() {
            f(&d, controller.as_ref());
        }
        let dm = DynModel::new(&model);
        // 3a. Reference of this assembly and the initial error (checked before enabling).
        let mut reference = Reference::build(spec, &model)?;
        let mut start = reference.at(p.t_ref, &model, spec.repeat, dt, false).0;
        let offset = match (&spec.initial_error, reassemblies.is_empty()) {
            (Some(ie), true) => Some(
                ie.resolve(
                    &model,
                    spec.gains.ia_pb.epsilon.unwrap_or(crate::control::IaPbGains::default().epsilon),
                    start.q(),
                )
                .map_err(|e| RunError::Spec(format!("--initial-error: {e}")))?,
            ),
            _ => None,
        };
        if hooks.interrupt.is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed)) {
            return Err(RunError::Interrupted);
        }
        // 2. Enable, holding the measured pose; from here on every exit stops the drives.
        let mut drives = enable(link, &mut cyc, &dm)?;
        {
            let (link, _) = drives.parts();
            if let (Some(since), Some(r)) = (reassembling_since.take(), reassemblies.last_mut()) {
                r.modules = d.modules.len();
                r.dof = n;
                r.downtime_s = link.bus().now_us().saturating_sub(since) as f64 * 1e-6;
            }
            if reassemblies.is_empty() {
                link.bus_mut().reset_stats();
            }
        }
        // 3. The approach to the reference's start (plus the initial error).
        if end_ref.is_infinite() {
            end_ref = spec.duration_s.unwrap_or(reference.duration() * spec.repeat as f64);
        }
        if let Some(o) = &offset {
            for (q, d) in start.derivs[0].iter_mut().zip(o) {
                *q += d;
            }
        }
        let approach = Approach::plan(&model, drives.parts().1.q(), start.q(), spec.approach_speed);
        controller.reset();
        // 4. Cycles.
        let assembly = Assembly {
            model: &model,
            controller: controller.as_mut(),
            reference: &mut reference,
            start,
            approach,
            end_ref,
            reset_on_track: offset.is_some(),
        };
        let end = track(&mut drives, assembly, spec, dt, &mut p, hooks)?;
        // 5. Safe stop.
        let event_us = drives.parts().0.bus().now_us();
        let stopped_at = drives.stop(STOP_TIMEOUT_US)?;
        // Emergencies that explain a halt arrive with or just after the drive state: a drive fault
        // of the module whose drive left operation becomes the reason the run gives.
        while let Some(e) = cyc.next_event() {
            if matches!(e, Event::Emergency { .. }) {
                p.events.explain(event_us, e, |j| cyc.module_of_joint(j));
            }
        }
        let st = cyc.stats();
        total_stats.cycles += st.cycles;
        total_stats.deadline_misses += st.deadline_misses;
        total_stats.feedback_lost += st.feedback_lost;
        jitter.merge(cyc.grid().jitter());
        overruns += cyc.grid().overruns();
        match end {
            TrackEnd::Reassemble(e) => {
                if reassemblies.len() >= spec.max_reassemblies {
                    return Err(RunError::TooManyReassemblies(reassemblies.len()));
                }
                reassemblies.push(Reassembly {
                    t_ref: p.t_ref,
                    t_bus: event_us as f64 * 1e-6,
                    cause: e.to_string(),
                    stop_periods: (stopped_at.saturating_sub(event_us)) as f64 / copt.period_us as f64,
                    modules: 0,
                    dof: 0,
                    downtime_s: 0.0,
                });
                reassembling_since = Some(event_us);
                reset_addresses(link, &mut cyc)?;
            }
            TrackEnd::Interrupted => {
                interrupted_at = Some(p.t_ref);
                break (d.modules.len(), n);
            }
            TrackEnd::Done | TrackEnd::Unstable | TrackEnd::Halted => break (d.modules.len(), n),
        }
    };
    let (events, halted) = p.events.texts();
    let m = &p.metrics;
    let task = spec.task.is_some();
    let pbafc = spec.controller == ControllerKind::Pbafc;
    Ok(RunReport {
        modules,
        dof,
        controller: spec.controller.name(),
        rate_hz: spec.rate_hz,
        duration_s: p.t_ref,
        max_err_rad: m.max_err,
        rms_err_rad: m.rms(),
        initial_err_rad: m.initial_err.unwrap_or(0.0),
        settle_s: spec.settle_s,
        deadline_misses: total_stats.deadline_misses,
        overruns,
        period_jitter_us: jitter.summary(),
        bus_load: link.bus().stats().map(|s| s.load),
        frames_lost: total_stats.feedback_lost,
        ik_pos_err_m: task.then_some(m.ik_pos),
        ik_ori_err_rad: task.then_some(m.ik_ori),
        task_pos_err_m: task.then_some(m.task_pos),
        err_first_third_rad: pbafc.then(|| m.rms_third(0)),
        err_last_third_rad: pbafc.then(|| m.rms_third(2)),
        unstable_at_s: p.unstable_at,
        halted,
        interrupted_at_s: interrupted_at,
        saturated_cycles: m.saturated_cycles,
        compute_us_max: m.compute_max,
        compute_us_mean: m.compute_mean(),
        reassemblies,
        events,
        enclosure_rate: None,
        enclosure_max_excess_nm: None,
    })
}

/// Helper for callers that hold a [`Discovery`] already (tests): the torque limits per joint.
pub fn torque_limits(d: &Discovery) -> Vec<f64> {
    d.synthesis.model.links.iter().map(|l| l.limits.torque_max).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coordinator::bus::emulate;
    use crate::model::catalog::load_assembly;
    use std::time::Instant;

    /// max ‖e‖ of this run (4 s of Tab. B.1, PB, 1 kHz) on the realistic emulator, measured
    /// 2026-12-17 with `cargo test -p modrob --lib pb_tracks -- --nocapture` (rad); the test holds
    /// 3× of it.
    const MEASURED_MAX_ERR_RAD: f64 = 3.075e-3;

    #[test]
    fn pb_tracks_b1_on_lwa4p_over_the_emulated_fd_bus() {
        let m = load_assembly("lwa4p", None).unwrap().modules;
        let mut link = Link::new(emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
        let spec = RunSpec { duration_s: Some(4.0), ..RunSpec::default() };
        let wall = Instant::now();
        let r = run(&mut link, &spec, &mut Hooks::default()).unwrap();
        eprintln!("{r:?}\nwall {:.2} s", wall.elapsed().as_secs_f64());
        assert_eq!((r.modules, r.dof), (m.len(), 6));
        assert!(r.max_err_rad > 0.0 && r.max_err_rad <= 3.0 * MEASURED_MAX_ERR_RAD, "{}", r.max_err_rad);
        assert_eq!(r.deadline_misses, 0);
    }

    /// A law that diverges numerically is stopped at its first non-finite command: combined ID/PB
    /// on mixed7 (ideal emulator, 500 Hz, Tab. B.2) with eq. 4.55's K_HY labels as printed
    /// (K_HY3 = 2·10⁶ s⁻¹) commands NaN in its 7th cycle (measured 2026-12-18: stopped at
    /// t_ref = 0); before this guard the NaN went to the drives until ‖e‖ passed 0.5 rad at
    /// t_ref = 1.124 s.
    #[test]
    fn a_non_finite_command_stops_the_run_at_once() {
        let m = load_assembly("mixed7", None).unwrap().modules;
        let mut link = Link::new(emulate(&m, sim::presets::ideal(500.0, true)).unwrap(), 100);
        let printed = "[idpb]\nk_hy1 = [50, 50, 50, 50, 375, 375, 375]\nk_hy2 = [2e3, 3.5e3, 3.5e3, 3.5e3, 50e3, 50e3, 50e3]\nk_hy3 = [60e3, 120e3, 120e3, 120e3, 2e6, 2e6, 2e6]\nlambda = [70, 40, 40, 40, 20, 20, 20]\n";
        let spec = RunSpec {
            controller: ControllerKind::Idpb,
            gains: Gains::from_toml(printed).unwrap(),
            trajectory: TrajectorySpec::Table(2),
            rate_hz: 500.0,
            ..RunSpec::default()
        };
        let r = run(&mut link, &spec, &mut Hooks::default()).unwrap();
        eprintln!("{r:?}");
        let t = r.unstable_at_s.expect("stopped as unstable");
        assert!(t <= 0.04, "stopped at t_ref = {t} s");
    }
}

#[cfg(test)]
mod task_tests {
    use super::*;
    use crate::control::trajectory::TaskViaPoints;
    use crate::coordinator::bus::emulate;
    use crate::model::catalog::load_assembly;
    use crate::model::kinematics::tool_frame;
    use nalgebra::Vector3;

    #[test]
    fn whiteboard_task_on_lwa4p_approaches_the_start_and_tracks() {
        let m = load_assembly("lwa4p", None).unwrap().modules;
        let mut link = Link::new(emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
        let spec = RunSpec { task: Some(TaskSpec::Whiteboard), duration_s: Some(3.0), ..RunSpec::default() };
        let r = run(&mut link, &spec, &mut Hooks::default()).unwrap();
        eprintln!("{r:?}");
        assert!(r.ik_pos_err_m.unwrap() <= 1e-5 && r.ik_ori_err_rad.unwrap() <= 1e-4, "{r:?}");
        assert!(r.task_pos_err_m.unwrap() <= 2e-3, "{r:?}");
    }

    #[test]
    fn task_runs_take_the_clik_gains_of_the_gains_file() {
        let m = load_assembly("lwa4p", None).unwrap().modules;
        let model = crate::model::synthesis::synthesize(&m).unwrap().model;
        let gains = crate::control::gains::Gains::from_toml("[clik]\nkp = 10000\nkappa = 200\n").unwrap();
        let spec = RunSpec { task: Some(TaskSpec::Whiteboard), gains, ..RunSpec::default() };
        match reference::Reference::build(&spec, &model).unwrap() {
            reference::Reference::Task { clik, .. } => {
                assert_eq!((clik.gains.kp, clik.gains.kappa), (10000.0, 200.0));
                assert_eq!(clik.gains.kv, crate::control::clik::ClikGains::default().kv);
            }
            reference::Reference::Joint(_) => panic!("a task run has a task reference"),
        }
    }

    #[test]
    fn task_file_starts_by_clik_at_its_first_pose_and_tracks() {
        let m = load_assembly("lwa4p", None).unwrap().modules;
        let model = crate::model::synthesis::synthesize(&m).unwrap().model;
        // Knots 3 cm and 5 cm away from the tool pose of a nearby configuration.
        let q = [-0.5, -1.1, 1.3, 0.1, -1.1, -1.3];
        let p0 = tool_frame(&model, &q);
        let (p, r) = (p0.translation.vector, p0.rotation.into_inner());
        let row = |t: f64, dy: f64, dz: f64| {
            format!("{t},{},{},{},{},{},{},{}\n", p.x, p.y + dy, p.z + dz, r.w, r.i, r.j, r.k)
        };
        let text =
            format!("t,x,y,z,qw,qx,qy,qz\n{}{}{}", row(0.0, 0.0, 0.0), row(1.5, 0.03, 0.0), row(3.0, 0.03, 0.05));
        let task = TaskSpec::File(TaskViaPoints::from_csv(&text).unwrap());
        let mut link = Link::new(emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
        let spec = RunSpec { task: Some(task), ..RunSpec::default() };
        let r = run(&mut link, &spec, &mut Hooks::default()).unwrap();
        eprintln!("{r:?}");
        assert!((r.duration_s - 3.0).abs() < 2e-3);
        assert!(r.ik_pos_err_m.unwrap() <= 1e-5 && r.ik_ori_err_rad.unwrap() <= 1e-4, "{r:?}");
        assert!(r.task_pos_err_m.unwrap() <= 2e-3, "{r:?}");
        // The arm really went there: the final tool position is the last knot.
        let q_end = link.bus().emulator().q();
        let end = tool_frame(&model, &q_end).translation.vector;
        assert!((end - Vector3::new(p.x, p.y + 0.03, p.z + 0.05)).norm() < 2e-3, "{end:?}");
    }
}
