//! The reference of one assembly: a joint-space trajectory, or a task-space one turned into joint
//! references by CLIK every cycle; repeated back to back when the run asks for it.

use super::{RunError, RunSpec};
use crate::control::clik::Clik;
use crate::control::trajectory::spec::task_start;
use crate::control::trajectory::{JointTrajectory, Sample, TaskTrajectory};
use crate::model::{Model, MAX_DOF};

/// A task-space point of a cycle: (CLIK position error m, CLIK orientation error rad, reference
/// position m, reference quaternion [w, x, y, z]).
pub(super) type TaskPoint = (f64, f64, [f64; 3], [f64; 4]);

/// The reference of the current assembly.
pub(super) enum Reference {
    Joint(Box<dyn JointTrajectory + Send>),
    Task { task: Box<dyn TaskTrajectory + Send>, clik: Box<Clik> },
}

impl Reference {
    /// Builds the run's reference for `model`; a task run starts CLIK (gains `spec.gains.clik()`)
    /// at `spec.task_start` (default [`task_start`]) moved onto the task's first pose.
    pub(super) fn build(spec: &RunSpec, model: &Model) -> Result<Reference, RunError> {
        let n = model.dof();
        Ok(match &spec.task {
            None => Reference::Joint(spec.trajectory.for_model(model)),
            Some(task) => {
                let q0 = spec.task_start.clone().unwrap_or_else(|| task_start(n));
                if q0.len() != n {
                    return Err(RunError::Spec(format!("task start has {} values, the arm has {n} joints", q0.len())));
                }
                let (t, q0) = task.build(model, &q0).map_err(RunError::Spec)?;
                Reference::Task { task: t, clik: Box::new(Clik::new(model, &q0, spec.gains.clik())) }
            }
        })
    }

    /// Duration of one pass, s.
    pub(super) fn duration(&self) -> f64 {
        match self {
            Reference::Joint(t) => t.duration(),
            Reference::Task { task, .. } => task.duration(),
        }
    }

    /// The joint reference at reference time `t` (wrapped into one pass when `repeat > 1`) and,
    /// for task runs, the task point. `advance` steps CLIK by `dt` (once per cycle); without it
    /// CLIK's current state is returned (the start of the approach). Allocates nothing.
    pub(super) fn at(
        &mut self,
        t: f64,
        model: &Model,
        repeat: usize,
        dt: f64,
        advance: bool,
    ) -> (Sample, Option<TaskPoint>) {
        let period = self.duration();
        let tt = if period > 0.0 && repeat > 1 { t % period } else { t };
        match self {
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
    }
}
