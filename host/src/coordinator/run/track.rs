//! The cycles of one assembly (phase 4 of a run, with the approach move before it): SYNC, collect
//! the feedback, the controller's step, the commands, telemetry and metrics, supervision, wait for
//! the next period. Nothing here allocates, formats or blocks on anything but the bus.

use super::approach::Approach;
use super::metrics::{Events, Metrics};
use super::reference::Reference;
use super::stop::Enabled;
use super::{Hooks, RunError, RunSpec};
use crate::control::trajectory::{Resume, Sample};
use crate::control::{JointController, Measurement};
use crate::coordinator::bus::CanBus;
use crate::coordinator::cyclic::{is_drive_fault, Event, LATE_CYCLES_LIMIT};
use crate::model::kinematics::tool_frame;
use crate::model::{Model, MAX_DOF};
use crate::telemetry::{Sample as Telemetry, TaskSample};
use std::sync::atomic::Ordering;
use std::time::Instant;

/// Length of the time warp that resumes a moving joint reference from rest ([`Resume`]), s: after
/// a re-assembly the arm stands at q_d(t_ref) while the reference moves on; the warp adds at most
/// 2.19·|q̇_d| rad/s² of reference acceleration and delays the rest of the run by half of it.
pub const RESUME_S: f64 = 1.0;

/// Why the cycles of an assembly ended.
pub(super) enum TrackEnd {
    /// The reference's end (× repeat) or the run's duration was reached.
    Done,
    /// ‖e‖ exceeded `unstable_rad` (the time is in [`Progress::unstable_at`]).
    Unstable,
    /// A drive left operation or reported a drive fault (the event is in [`Events::halted_by`]).
    Halted,
    /// A module was lost, appeared or rebooted: stop, rediscover and resume.
    Reassemble(Event),
    /// [`Hooks::interrupt`] was set (Ctrl-C, SIGTERM): stop safely and end the run.
    Interrupted,
}

/// What carries over from one assembly to the next.
pub(super) struct Progress {
    /// Reference time tracked so far, s.
    pub(super) t_ref: f64,
    /// Cycles run so far (all assemblies, approach included).
    pub(super) cycle: u64,
    /// Reference time at which the run became unstable, s.
    pub(super) unstable_at: Option<f64>,
    /// Bus time of the run's first SYNC, µs: the origin of the telemetry's time.
    pub(super) t0_us: Option<u64>,
    pub(super) metrics: Metrics,
    pub(super) events: Events,
}

/// What one assembly tracks.
pub(super) struct Assembly<'a> {
    pub(super) model: &'a Model,
    pub(super) controller: &'a mut dyn JointController,
    pub(super) reference: &'a mut Reference,
    /// The reference at the start of tracking, held after the approach.
    pub(super) start: Sample,
    pub(super) approach: Option<Approach>,
    /// Reference time at which the run ends, s.
    pub(super) end_ref: f64,
    /// Reset the controller at the first tracking cycle (the run starts from an initial error).
    pub(super) reset_on_track: bool,
}

/// Runs the cycles of one assembly until the run ends, becomes unstable, halts, re-assembles or
/// is interrupted. Each cycle's controller, reference and telemetry get its measured time (the
/// SYNC's send time, [`crate::coordinator::cyclic::Cyclic::dt`]); `period` (s) is the nominal
/// one.
pub(super) fn track<B: CanBus>(
    drives: &mut Enabled<'_, B>,
    a: Assembly<'_>,
    spec: &RunSpec,
    period: f64,
    p: &mut Progress,
    hooks: &mut Hooks<'_, B>,
) -> Result<TrackEnd, RunError> {
    let model = a.model;
    let n = model.dof();
    let t_approach = a.approach.as_ref().map_or(0.0, |a| a.t_f);
    let mut tau = [0.0; MAX_DOF];
    let mut t_local = 0.0f64; // time since enabling
    let t_ref_start = p.t_ref;
    // A joint reference that moves where tracking begins (a resumed run) is entered through the
    // warp; a task reference is not (CLIK integrates its own joint reference from the task's).
    let resume =
        (matches!(a.reference, Reference::Joint(_)) && Resume::needed(&a.start, n)).then(|| Resume::new(RESUME_S));
    // Time tracked since this assembly began tracking, s (= reference time without the warp).
    let mut tau_track = 0.0f64;
    let advance = |p: &mut Progress, tau_track: &mut f64, d: f64| {
        *tau_track += d;
        match &resume {
            Some(w) => p.t_ref = t_ref_start + w.elapsed(*tau_track),
            None => p.t_ref += d,
        }
    };
    // The times advance by the nominal period at the end of a cycle and are corrected by the
    // measured one (`dt − period`) at the start of the next: reference and approach are
    // sampled at the SYNC's measured time.
    let (mut first, mut prev_tracking) = (true, false);
    // The next row of the gain schedule (a new assembly's controller gets every row due again).
    let mut schedule_next = 0;
    loop {
        if hooks.interrupt.is_some_and(|f| f.load(Ordering::Relaxed)) {
            return Ok(TrackEnd::Interrupted);
        }
        let (link, cyc) = drives.parts();
        let bus = link.bus_mut();
        cyc.sync(bus)?;
        let complete = cyc.collect(bus)?;
        let t0 = Instant::now();
        let dt = cyc.dt();
        let t_us = cyc.cycle_start_us();
        if !first {
            t_local += dt - period;
        }
        let tracking = t_local >= t_approach;
        if tracking && prev_tracking {
            advance(p, &mut tau_track, dt - period);
        }
        let track_start = tracking && !prev_tracking;
        if track_start && a.reset_on_track {
            a.controller.reset();
        }
        (first, prev_tracking) = (false, tracking);
        let r = if tracking {
            let r = a.reference.at(p.t_ref, model, spec.repeat, dt, true);
            match &resume {
                Some(w) if tau_track < w.duration() => (w.warp(tau_track, &r.0), r.1),
                _ => r,
            }
        } else {
            (a.approach.as_ref().map(|ap| ap.sample(t_local)).unwrap_or(a.start), None)
        };
        if let Some(s) = &spec.gain_schedule {
            s.apply_due(p.t_ref, a.controller, &mut schedule_next);
        }
        let m = Measurement { q: cyc.q(), qd: cyc.qd(), theta: cyc.theta(), theta_d: cyc.theta_d() };
        let sat = a.controller.step_measured(&m, &r.0, dt, &mut tau[..n]);
        // A non-finite command (a law that diverged numerically; saturation passes NaN) is never
        // sent: the run stops at once as unstable, approach move included.
        if tau[..n].iter().any(|t| !t.is_finite()) {
            p.unstable_at = Some(p.t_ref);
            return Ok(TrackEnd::Unstable);
        }
        cyc.command(bus, &tau[..n])?;
        p.metrics.compute(t0.elapsed().as_secs_f64() * 1e6);
        // Telemetry and metrics.
        let mut s = Telemetry::zero(n);
        s.t = t_us.saturating_sub(*p.t0_us.get_or_insert(t_us)) as f64 * 1e-6;
        s.cycle = p.cycle;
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
        if cyc.elastic().iter().any(|&e| e) {
            let mut m = crate::telemetry::MotorState { theta: [0.0; MAX_DOF], theta_d: [0.0; MAX_DOF] };
            m.theta[..n].copy_from_slice(cyc.theta());
            m.theta_d[..n].copy_from_slice(cyc.theta_d());
            s.motor = Some(m);
        }
        s.phi = a.controller.phi().copied();
        let err = s.err_norm();
        if track_start && p.metrics.initial_err.is_none() {
            p.metrics.initial_err = Some(err);
        }
        let settled = tracking && p.t_ref - t_ref_start >= spec.settle_s;
        if let Some((ik_p, ik_o, pos_d, quat_d)) = r.1 {
            let fk = tool_frame(model, cyc.q());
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
                p.metrics.task(ik_p, ik_o, task_err);
            }
        }
        if settled {
            p.metrics.settled(err, sat);
        }
        if tracking {
            p.metrics.third(p.t_ref, a.end_ref, err);
        }
        if let Some(f) = hooks.telemetry.as_mut() {
            f(&s);
        }
        p.cycle += 1;
        t_local += period;
        if tracking {
            advance(p, &mut tau_track, period);
        }
        if let Some(pr) = hooks.progress {
            pr.store((p.t_ref * 1000.0) as u64, Ordering::Relaxed);
        }
        if tracking && err > spec.unstable_rad {
            p.unstable_at = Some(p.t_ref);
            return Ok(TrackEnd::Unstable);
        }
        if p.t_ref >= a.end_ref - 0.5 * period {
            return Ok(TrackEnd::Done);
        }
        // Supervision.
        let stale = cyc.stale_cycles();
        if stale >= LATE_CYCLES_LIMIT {
            let e = Event::FeedbackLate { cycles: stale, deadline_us: cyc.options().deadline_us };
            p.events.halt(link.bus().now_us(), e);
            return Ok(TrackEnd::Halted);
        }
        while let Some(e) = cyc.next_event() {
            match e {
                Event::Lost { .. } | Event::Appeared { .. } | Event::Rebooted { .. } => {
                    return Ok(TrackEnd::Reassemble(e));
                }
                Event::DriveDisabled { .. } | Event::FeedbackLate { .. } => {
                    // One module stopped its drive (limit, watchdog, fault): the arm cannot be
                    // controlled as modelled, so everything stops safely.
                    p.events.halt(link.bus().now_us(), e);
                    return Ok(TrackEnd::Halted);
                }
                Event::Emergency { code, .. } if is_drive_fault(code) => {
                    // A joint's power stage or sensor failed: its module latched a fault and took
                    // the torque off; the rest of the arm stops too.
                    p.events.halt(link.bus().now_us(), e);
                    return Ok(TrackEnd::Halted);
                }
                Event::Emergency { .. } => p.events.note(link.bus().now_us(), e),
            }
        }
        if let Some(f) = hooks.tick.as_mut() {
            let now = link.bus().now_us() as f64 * 1e-6;
            f(link.bus_mut(), now);
        }
        cyc.wait_next(link.bus_mut())?;
    }
}
