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
//! 4. **Track** the reference from its time `t_ref` (0 on the first assembly; after a re-assembly
//!    the time at which the previous assembly stopped).
//! 5. The run ends at the reference's end (× `repeat`) or `duration_s`, with a safe stop
//!    ([`Cyclic::safe_stop`]).
//!
//! A supervision event ([`crate::coordinator::cyclic::Event`]: a module lost, appeared or rebooted) while
//! tracking makes the coordinator stop safely, rediscover, re-synthesize and resume: that is a
//! **re-assembly** ([`Reassembly`]). A tracking error above `unstable_rad` stops the run safely
//! and marks it unstable.
//!
//! # Metrics (after the first 0.5 s of tracking of each assembly)
//!
//! `max_err_rad` = max ‖e(t)‖, `rms_err_rad` = RMS ‖e‖, the first/last third RMS over the
//! reference time (for PBAFC's adaptation, Fig. 2.16), and for task-space runs the largest CLIK
//! errors and the largest actual tool position error.

use crate::control::clik::{Clik, ClikGains};
use crate::control::factory::{make_controller, ControllerKind};
use crate::control::gains::Gains;
use crate::control::trajectory::spec::task_start;
use crate::control::trajectory::spec::{TaskSpec, TrajectorySpec};
use crate::control::trajectory::TaskTrajectory;
use crate::control::trajectory::{Blend, JointTrajectory, Sample};
use crate::control::FrictionGuess;
use crate::coordinator::bus::CanBus;
use crate::coordinator::cyclic::{CycleStats, Cyclic, CyclicError, CyclicOptions, Event};
use crate::coordinator::discovery::{discover, DiscoverError, Discovery, Options as DiscoverOptions};
use crate::coordinator::link::Link;
use crate::dynamics::{gravity, DynModel};
use crate::model::kinematics::tool_frame;
use crate::model::{Model, MAX_DOF};
use crate::telemetry::{Sample as Telemetry, TaskSample};
use std::time::Instant;

/// What to run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub controller: ControllerKind,
    pub gains: Gains,
    pub friction_guess: FrictionGuess,
    pub trajectory: TrajectorySpec,
    /// Task-space reference through CLIK instead of `trajectory`.
    pub task: Option<TaskSpec>,
    /// Start configuration of task runs (default [`task_start`]).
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
    /// Periods from noticing the event to sending the quick stop (the event itself is noticed 3
    /// periods after a module's last feedback, [`CyclicOptions::lost_after`]).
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
    pub max_err_rad: f64,
    pub rms_err_rad: f64,
    pub deadline_misses: u64,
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
    /// limit, its watchdog or a fault), so the whole arm was stopped safely.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub halted: Option<String>,
    /// Cycles with at least one joint at its torque limit.
    pub saturated_cycles: u64,
    /// Largest and mean host computation per cycle (receive to command), µs of wall time.
    pub compute_us_max: f64,
    pub compute_us_mean: f64,
    pub reassemblies: Vec<Reassembly>,
    /// Events that did not lead to a re-assembly (emergencies).
    pub events: Vec<String>,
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
}

impl<B> Default for Hooks<'_, B> {
    fn default() -> Self {
        Hooks { telemetry: None, tick: None, progress: None }
    }
}

/// Quintic rest-to-rest joint move from `a` to `b` over `t_f` s.
struct Approach {
    a: [f64; MAX_DOF],
    b: [f64; MAX_DOF],
    t_f: f64,
}

impl Approach {
    fn sample(&self, t: f64) -> Sample {
        let tau = (t / self.t_f).clamp(0.0, 1.0);
        let b = Blend::Quintic.eval(tau);
        let (s, sd, sdd) = (b[0], b[1] / self.t_f, b[2] / (self.t_f * self.t_f));
        let mut out = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        for j in 0..MAX_DOF {
            let d = self.b[j] - self.a[j];
            out.derivs[0][j] = self.a[j] + d * s;
            out.derivs[1][j] = d * sd;
            out.derivs[2][j] = d * sdd;
        }
        out
    }
}

#[derive(Default)]
struct Metrics {
    max_err: f64,
    sq: f64,
    count: u64,
    thirds: [(f64, u64); 3],
    ik_pos: f64,
    ik_ori: f64,
    task_pos: f64,
    saturated_cycles: u64,
    compute_max: f64,
    compute_sum: f64,
    compute_n: u64,
}

/// The reference of the current assembly.
enum Reference {
    Joint(Box<dyn JointTrajectory + Send>),
    Task { task: Box<dyn TaskTrajectory + Send>, clik: Box<Clik> },
}

impl Reference {
    fn duration(&self) -> f64 {
        match self {
            Reference::Joint(t) => t.duration(),
            Reference::Task { task, .. } => task.duration(),
        }
    }
}

/// Runs `spec` on the arm behind `link` (see the module doc).
pub fn run<B: CanBus>(link: &mut Link<B>, spec: &RunSpec, hooks: &mut Hooks<'_, B>) -> Result<RunReport, RunError> {
    if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= 10_000.0) {
        return Err(RunError::Spec(format!("rate {} Hz: must be in (0, 10000]", spec.rate_hz)));
    }
    if spec.repeat == 0 {
        return Err(RunError::Spec("repeat must be at least 1".into()));
    }
    let copt = CyclicOptions::for_rate(spec.rate_hz, spec.fd);
    let dt = copt.period_us as f64 * 1e-6;
    let mut m = Metrics::default();
    let mut reassemblies: Vec<Reassembly> = Vec::new();
    // Supervision events with their bus time (µs), kept as `Copy` values in a buffer reserved up
    // front, so that the control loop never allocates or formats; written out after the run.
    const MAX_EVENTS: usize = 100;
    let mut noted: Vec<(u64, Event)> = Vec::with_capacity(MAX_EVENTS);
    let mut halted_by: Option<(u64, Event)> = None;
    let mut t_ref = 0.0f64; // reference time tracked so far
    let mut cycle: u64 = 0;
    let mut unstable_at = None;
    let mut total_stats = CycleStats::default();
    // Bus time (µs) of the event that started the re-assembly in progress.
    let mut reassembling_since: Option<u64> = None;
    let (modules, dof);
    let mut end_ref = f64::INFINITY;
    loop {
        // 1. Discovery and model.
        let d = discover(link, &spec.discover).map_err(|error| match reassemblies.last() {
            Some(r) => RunError::Rediscover { cause: r.cause.clone(), error },
            None => RunError::Discover(error),
        })?;
        let model = d.synthesis.model.clone();
        let n = model.dof();
        if n == 0 || n > MAX_DOF {
            return Err(RunError::Spec(format!("{n} joints: need 1..={MAX_DOF}")));
        }
        let torque_max: Vec<f64> = model.links.iter().map(|l| l.limits.torque_max).collect();
        let mut cyc = Cyclic::new(&d, &torque_max, copt)?;
        let mut controller = make_controller(spec.controller, &model, &spec.gains, spec.friction_guess);
        let dm = DynModel::new(&model);
        let mut g = [0.0; MAX_DOF];
        // 2. Enable, holding the measured pose.
        if let Err(e) = cyc.enable(link.bus_mut(), 200_000, |q, _qd, tau| {
            gravity(&dm, q, &mut g[..q.len()]);
            tau.copy_from_slice(&g[..q.len()]);
        }) {
            // Drives that did enable must not be left to their command watchdogs.
            let _ = cyc.safe_stop(link.bus_mut(), 200_000);
            return Err(e.into());
        }
        if let (Some(since), Some(r)) = (reassembling_since.take(), reassemblies.last_mut()) {
            r.modules = d.modules.len();
            r.dof = n;
            r.downtime_s = link.bus().now_us().saturating_sub(since) as f64 * 1e-6;
        }
        // 3. Reference of this assembly.
        let q_meas: Vec<f64> = cyc.q().to_vec();
        let mut reference = match &spec.task {
            None => Reference::Joint(spec.trajectory.for_model(&model)),
            Some(task) => {
                let q0 = spec.task_start.clone().unwrap_or_else(|| task_start(n));
                if q0.len() != n {
                    return Err(RunError::Spec(format!("task start has {} values, the arm has {n} joints", q0.len())));
                }
                let (t, q0) = task.build(&model, &q0).map_err(RunError::Spec)?;
                Reference::Task { task: t, clik: Box::new(Clik::new(&model, &q0, ClikGains::default())) }
            }
        };
        let period = reference.duration();
        if end_ref.is_infinite() {
            end_ref = spec.duration_s.unwrap_or(period * spec.repeat as f64);
        }
        // The joint reference at reference time t and, for task runs, (CLIK position error, CLIK
        // orientation error, reference position, reference quaternion [w, x, y, z]).
        type TaskPoint = (f64, f64, [f64; 3], [f64; 4]);
        let ref_at = |reference: &mut Reference, t: f64, model: &Model, advance: bool| -> (Sample, Option<TaskPoint>) {
            let tt = if period > 0.0 && spec.repeat > 1 { t % period } else { t };
            match reference {
                Reference::Joint(tr) => (tr.sample(tt), None),
                Reference::Task { task, clik } => {
                    let r = task.sample(tt);
                    let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
                    let e = if advance { clik.step(model, &r, dt) } else { Default::default() };
                    s.derivs[0] = clik.q;
                    s.derivs[1] = clik.qd;
                    s.derivs[2] = clik.qdd;
                    let p = r.position;
                    let qv = r.orientation.into_inner().coords; // [x, y, z, w]
                    (s, Some((e.position, e.orientation, [p.x, p.y, p.z], [qv[3], qv[0], qv[1], qv[2]])))
                }
            }
        };
        let start = ref_at(&mut reference, t_ref, &model, false).0;
        let mut a = [0.0; MAX_DOF];
        a[..n].copy_from_slice(&q_meas);
        // Quintic peak speed 1.875 Δ/t_f: each joint at most `approach_speed` and half its limit.
        let dist = (0..n).map(|j| (start.q()[j] - a[j]).abs()).fold(0.0, f64::max);
        let t_f = (0..n)
            .map(|j| {
                1.875 * (start.q()[j] - a[j]).abs() / spec.approach_speed.min(0.5 * model.links[j].limits.velocity_max)
            })
            .fold(0.5, f64::max);
        let approach = if dist > 1e-3 { Some(Approach { a, b: *start.q(), t_f }) } else { None };
        let t_approach = approach.as_ref().map_or(0.0, |a| a.t_f);
        controller.reset();

        // 4. Cycles.
        let mut tau = [0.0; MAX_DOF];
        let mut t_local = 0.0f64; // time since enabling
        let t_ref_start = t_ref;
        let mut stop_cause: Option<Event> = None;
        if reassemblies.is_empty() {
            link.bus_mut().reset_stats();
        }
        loop {
            let bus = link.bus_mut();
            cyc.sync(bus)?;
            let complete = cyc.collect(bus)?;
            let t0 = Instant::now();
            let tracking = t_local >= t_approach;
            let r = if tracking {
                ref_at(&mut reference, t_ref, &model, true)
            } else {
                (approach.as_ref().map(|a| a.sample(t_local)).unwrap_or(start), None)
            };
            let sat = controller.step(cyc.q(), cyc.qd(), &r.0, dt, &mut tau[..n]);
            cyc.command(bus, &tau[..n])?;
            let compute = t0.elapsed().as_secs_f64() * 1e6;
            m.compute_max = m.compute_max.max(compute);
            m.compute_sum += compute;
            m.compute_n += 1;
            // Telemetry and metrics.
            let mut s = Telemetry::zero(n);
            s.t = cycle as f64 * dt;
            s.cycle = cycle;
            s.q_d[..n].copy_from_slice(&r.0.q()[..n]);
            s.qd_d[..n].copy_from_slice(&r.0.qd()[..n]);
            s.qdd_d[..n].copy_from_slice(&r.0.qdd()[..n]);
            s.q[..n].copy_from_slice(cyc.q());
            s.qd[..n].copy_from_slice(cyc.qd());
            s.tau[..n].copy_from_slice(&tau[..n]);
            for j in 0..n {
                s.e[j] = s.q_d[j] - s.q[j];
            }
            s.deadline_miss = !complete;
            let err = s.err_norm();
            let settled = tracking && t_ref - t_ref_start >= 0.5;
            if let Some((ik_p, ik_o, pos_d, quat_d)) = r.1 {
                let fk = tool_frame(&model, cyc.q());
                let pos = fk.translation.vector;
                let qv = fk.rotation.into_inner().coords;
                let task_err =
                    ((pos.x - pos_d[0]).powi(2) + (pos.y - pos_d[1]).powi(2) + (pos.z - pos_d[2]).powi(2)).sqrt();
                s.task = Some(TaskSample {
                    pos_d,
                    quat_d,
                    pos: [pos.x, pos.y, pos.z],
                    quat: [qv[3], qv[0], qv[1], qv[2]],
                    clik_pos_err: ik_p,
                    clik_ori_err: ik_o,
                });
                if settled {
                    m.ik_pos = m.ik_pos.max(ik_p);
                    m.ik_ori = m.ik_ori.max(ik_o);
                    m.task_pos = m.task_pos.max(task_err);
                }
            }
            if settled {
                m.max_err = m.max_err.max(err);
                m.sq += err * err;
                m.count += 1;
                if sat > 0 {
                    m.saturated_cycles += 1;
                }
            }
            if tracking && end_ref.is_finite() && end_ref > 0.0 {
                let k = ((t_ref / end_ref * 3.0).floor() as usize).min(2);
                m.thirds[k].0 += err * err;
                m.thirds[k].1 += 1;
            }
            if let Some(f) = hooks.telemetry.as_mut() {
                f(&s);
            }
            cycle += 1;
            t_local += dt;
            if tracking {
                t_ref += dt;
            }
            if let Some(p) = hooks.progress {
                p.store((t_ref * 1000.0) as u64, std::sync::atomic::Ordering::Relaxed);
            }
            if tracking && err > spec.unstable_rad {
                unstable_at = Some(t_ref);
                break;
            }
            if t_ref >= end_ref - 0.5 * dt {
                break;
            }
            // Supervision.
            while let Some(e) = cyc.next_event() {
                match e {
                    Event::Lost { .. } | Event::Appeared { .. } | Event::Rebooted { .. } => {
                        stop_cause = Some(e);
                        break;
                    }
                    Event::DriveDisabled { .. } => {
                        // One module stopped its drive (limit, watchdog, fault): the arm cannot be
                        // controlled as modelled, so everything stops safely.
                        let at = (link.bus().now_us(), e);
                        if noted.len() < MAX_EVENTS {
                            noted.push(at);
                        }
                        halted_by = Some(at);
                        break;
                    }
                    Event::Emergency { .. } => {
                        if noted.len() < MAX_EVENTS {
                            noted.push((link.bus().now_us(), e));
                        }
                    }
                }
            }
            if stop_cause.is_some() || halted_by.is_some() {
                break;
            }
            if let Some(f) = hooks.tick.as_mut() {
                let now = link.bus().now_us() as f64 * 1e-6;
                f(link.bus_mut(), now);
            }
            cyc.wait_next(link.bus_mut())?;
        }
        let event_us = link.bus().now_us();
        let stopped_at = cyc.safe_stop(link.bus_mut(), 2_000_000)?;
        // Emergencies that explain a halt arrive with or just after the drive state.
        while let Some(e) = cyc.next_event() {
            if matches!(e, Event::Emergency { .. }) && noted.len() < MAX_EVENTS {
                noted.push((event_us, e));
            }
        }
        let st = cyc.stats();
        total_stats.cycles += st.cycles;
        total_stats.deadline_misses += st.deadline_misses;
        total_stats.feedback_lost += st.feedback_lost;
        match stop_cause {
            Some(e) if unstable_at.is_none() && halted_by.is_none() => {
                if reassemblies.len() >= spec.max_reassemblies {
                    return Err(RunError::TooManyReassemblies(reassemblies.len()));
                }
                reassemblies.push(Reassembly {
                    t_ref,
                    t_bus: event_us as f64 * 1e-6,
                    cause: e.to_string(),
                    stop_periods: (stopped_at.saturating_sub(event_us)) as f64 / copt.period_us as f64,
                    modules: 0,
                    dof: 0,
                    downtime_s: 0.0,
                });
                reassembling_since = Some(event_us);
                // Let the chain settle (a module being plugged boots), then forget all addresses:
                // operational modules ignore discovery commands (`nmt::accepts`), so send them
                // to pre-operational first.
                link.bus_mut().wait_us(50_000);
                cyc.nmt(link.bus_mut(), protocol::can::nmt::NmtCs::EnterPreOperational)?;
                link.bus_mut().wait_us(5_000);
                for _ in 0..2 {
                    link.send(&protocol::can::Message::DiscoveryCommand(protocol::can::discovery::Command::Reset))?;
                    link.bus_mut().wait_us(5_000);
                }
                link.flush()?;
                continue;
            }
            _ => {
                modules = d.modules.len();
                dof = n;
                break;
            }
        }
    }
    let rms = |(s, c): (f64, u64)| if c > 0 { (s / c as f64).sqrt() } else { 0.0 };
    let text = |(t_us, e): &(u64, Event)| format!("t = {:.3} s: {e}", *t_us as f64 * 1e-6);
    let events: Vec<String> = noted.iter().map(text).collect();
    let halted = halted_by.as_ref().map(text);
    let task = spec.task.is_some();
    Ok(RunReport {
        modules,
        dof,
        controller: spec.controller.name(),
        rate_hz: spec.rate_hz,
        duration_s: t_ref,
        max_err_rad: m.max_err,
        rms_err_rad: rms((m.sq, m.count)),
        deadline_misses: total_stats.deadline_misses,
        bus_load: link.bus().stats().map(|s| s.load),
        frames_lost: total_stats.feedback_lost,
        ik_pos_err_m: task.then_some(m.ik_pos),
        ik_ori_err_rad: task.then_some(m.ik_ori),
        task_pos_err_m: task.then_some(m.task_pos),
        err_first_third_rad: (spec.controller == ControllerKind::Pbafc).then(|| rms(m.thirds[0])),
        err_last_third_rad: (spec.controller == ControllerKind::Pbafc).then(|| rms(m.thirds[2])),
        unstable_at_s: unstable_at,
        halted,
        saturated_cycles: m.saturated_cycles,
        compute_us_max: m.compute_max,
        compute_us_mean: if m.compute_n > 0 { m.compute_sum / m.compute_n as f64 } else { 0.0 },
        reassemblies,
        events,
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

    #[test]
    fn pb_tracks_b1_on_lwa4p_over_the_emulated_fd_bus() {
        let m = load_assembly("lwa4p", None).unwrap().modules;
        let mut link = Link::new(emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
        let spec = RunSpec { duration_s: Some(4.0), ..RunSpec::default() };
        let wall = Instant::now();
        let r = run(&mut link, &spec, &mut Hooks::default()).unwrap();
        eprintln!("{r:?}\nwall {:.2} s", wall.elapsed().as_secs_f64());
        assert_eq!((r.modules, r.dof), (m.len(), 6));
        assert!(r.max_err_rad <= 2e-3, "{}", r.max_err_rad);
        assert_eq!(r.deadline_misses, 0);
    }
}

#[cfg(test)]
mod task_tests {
    use super::*;
    use crate::control::trajectory::TaskViaPoints;
    use crate::coordinator::bus::emulate;
    use crate::model::catalog::load_assembly;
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
