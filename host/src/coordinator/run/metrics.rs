//! What a run measures (see the module doc of [`super`]): tracking errors after the first
//! `settle_s` (0.5 s by default) of each assembly, the error at the first tracking cycle, CLIK and
//! task errors, saturation, host computation time, and the supervision events — kept as `Copy`
//! values in buffers reserved before the first cycle, so that the control loop never allocates or
//! formats; they are written out after the run.

use crate::coordinator::cyclic::{is_drive_fault, Event};

/// Most supervision events kept for the report.
const MAX_EVENTS: usize = 100;

/// Accumulators over all assemblies of a run.
#[derive(Default)]
pub(super) struct Metrics {
    /// max ‖e‖ over the settled cycles, rad.
    pub(super) max_err: f64,
    /// ‖e‖ at the run's first tracking cycle, rad.
    pub(super) initial_err: Option<f64>,
    sq: f64,
    count: u64,
    /// Σ‖e‖² and count per third of the reference time (Fig. 2.16).
    thirds: [(f64, u64); 3],
    pub(super) ik_pos: f64,
    pub(super) ik_ori: f64,
    pub(super) task_pos: f64,
    pub(super) saturated_cycles: u64,
    pub(super) compute_max: f64,
    compute_sum: f64,
    compute_n: u64,
}

impl Metrics {
    /// One cycle's host computation time, µs.
    pub(super) fn compute(&mut self, us: f64) {
        self.compute_max = self.compute_max.max(us);
        self.compute_sum += us;
        self.compute_n += 1;
    }

    /// A settled tracking cycle with error norm `err` and `saturated` joints at their limit.
    pub(super) fn settled(&mut self, err: f64, saturated: usize) {
        self.max_err = self.max_err.max(err);
        self.sq += err * err;
        self.count += 1;
        if saturated > 0 {
            self.saturated_cycles += 1;
        }
    }

    /// A settled task cycle: CLIK position and orientation errors and the tool position error.
    pub(super) fn task(&mut self, ik_pos: f64, ik_ori: f64, task_pos: f64) {
        self.ik_pos = self.ik_pos.max(ik_pos);
        self.ik_ori = self.ik_ori.max(ik_ori);
        self.task_pos = self.task_pos.max(task_pos);
    }

    /// A tracking cycle at reference time `t_ref` of a run that ends at `end_ref`, for the thirds.
    pub(super) fn third(&mut self, t_ref: f64, end_ref: f64, err: f64) {
        if end_ref.is_finite() && end_ref > 0.0 {
            let k = ((t_ref / end_ref * 3.0).floor() as usize).min(2);
            self.thirds[k].0 += err * err;
            self.thirds[k].1 += 1;
        }
    }

    /// RMS ‖e‖ over the settled cycles, rad.
    pub(super) fn rms(&self) -> f64 {
        rms((self.sq, self.count))
    }

    /// RMS ‖e‖ over the first (`k = 0`) … last (`k = 2`) third of the reference time, rad.
    pub(super) fn rms_third(&self, k: usize) -> f64 {
        rms(self.thirds[k])
    }

    /// Mean host computation per cycle, µs.
    pub(super) fn compute_mean(&self) -> f64 {
        if self.compute_n > 0 {
            self.compute_sum / self.compute_n as f64
        } else {
            0.0
        }
    }
}

fn rms((s, c): (f64, u64)) -> f64 {
    if c > 0 {
        (s / c as f64).sqrt()
    } else {
        0.0
    }
}

/// Supervision events with their bus time, µs.
pub(super) struct Events {
    noted: Vec<(u64, Event)>,
    /// The event that halted the run (a drive left operation), if any.
    pub(super) halted_by: Option<(u64, Event)>,
}

impl Events {
    pub(super) fn new() -> Self {
        Events { noted: Vec::with_capacity(MAX_EVENTS), halted_by: None }
    }

    /// Keeps `e` at bus time `t_us` for the report (the first [`MAX_EVENTS`]); never allocates.
    pub(super) fn note(&mut self, t_us: u64, e: Event) {
        if self.noted.len() < MAX_EVENTS {
            self.noted.push((t_us, e));
        }
    }

    /// Notes `e` as the event that halts the run.
    pub(super) fn halt(&mut self, t_us: u64, e: Event) {
        self.note(t_us, e);
        self.halted_by = Some((t_us, e));
    }

    /// Notes `e`, an emergency that arrived with or after the halt (bus time `t_us`); if the halt
    /// was a drive leaving operation and `e` is a drive fault ([`is_drive_fault`]) of that joint's
    /// module (`module_of_joint`), `e` says why and becomes the halting event, at the halt's time.
    pub(super) fn explain(&mut self, t_us: u64, e: Event, module_of_joint: impl Fn(usize) -> usize) {
        self.note(t_us, e);
        if let (Some((t, Event::DriveDisabled { joint, .. })), Event::Emergency { module, code, .. }) =
            (self.halted_by, e)
        {
            if is_drive_fault(code) && module_of_joint(joint) == module {
                self.halted_by = Some((t, e));
            }
        }
    }

    /// The report's texts: every noted event, and the halting one.
    pub(super) fn texts(&self) -> (Vec<String>, Option<String>) {
        let text = |(t_us, e): &(u64, Event)| format!("t = {:.3} s: {e}", *t_us as f64 * 1e-6);
        (self.noted.iter().map(text).collect(), self.halted_by.as_ref().map(text))
    }
}
