//! References as the CLI and the run loop specify them: a joint-space [`TrajectorySpec`] and a
//! task-space [`TaskSpec`], each rebuilt for the DOF (and the start pose) of every assembly.

use super::{table_b1, table_b2, table_b3, table_b4, JointTrajectory, Sample, Sin2, ViaPoints};
use crate::control::clik::{Clik, ClikGains};
use crate::control::trajectory::{TaskReference, TaskTrajectory, TaskViaPoints, Whiteboard};
use crate::model::kinematics::tool_frame;
use crate::model::{Model, MAX_DOF};
use nalgebra::Vector3;

/// A joint-space reference, rebuilt for the DOF of every assembly (the CLI's `--trajectory`).
#[derive(Clone, Debug, PartialEq)]
pub enum TrajectorySpec {
    /// Tab. B.1 (`1`, quintic) … B.4 (septic): first min(N, 6) columns, further joints held at 0.
    Table(u8),
    /// sin² rest-to-rest moves (§4.7.1): [`Sin2::default_for`].
    Sin2,
    /// Via points from a CSV file (per-joint columns; resized like the tables).
    File(ViaPoints),
    /// Built by a function of the DOF (library callers, e.g. the identification excitation of
    /// `identify::run_identification`).
    Custom(CustomTrajectory),
}

/// The builder of a [`TrajectorySpec::Custom`]: called with the DOF of every assembly. Compares
/// equal only to itself (the same `Arc`).
#[derive(Clone)]
pub struct CustomTrajectory(pub std::sync::Arc<dyn Fn(usize) -> Box<dyn JointTrajectory + Send> + Send + Sync>);

impl std::fmt::Debug for CustomTrajectory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("CustomTrajectory(fn)")
    }
}

impl PartialEq for CustomTrajectory {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
    }
}

impl TrajectorySpec {
    /// The trajectory for the joints of `model`. The built-in tables and sin² moves are in
    /// radians; on a prismatic joint a table value v becomes `c + v · 0.8 h / (π/2)`, with c and h
    /// the middle and half-width of its position limits (so ±π/2 spans 80 % of the stroke). File
    /// trajectories are used as they are (in the joints' own units).
    pub fn for_model(&self, model: &Model) -> Box<dyn JointTrajectory + Send> {
        let n = model.dof();
        let inner = self.build(n);
        if matches!(self, TrajectorySpec::File(_)) {
            return inner;
        }
        let mut offset = [0.0; MAX_DOF];
        let mut scale = [1.0; MAX_DOF];
        let mut any = false;
        for (j, (dh, link)) in model.joints.iter().zip(&model.links).enumerate() {
            if dh.joint_type == protocol::JointType::Prismatic {
                let (lo, hi) = (link.limits.position_min, link.limits.position_max);
                offset[j] = 0.5 * (lo + hi);
                scale[j] = 0.8 * 0.5 * (hi - lo) / std::f64::consts::FRAC_PI_2;
                any = true;
            }
        }
        if !any {
            return inner;
        }
        Box::new(Affine { inner, offset, scale })
    }

    /// The trajectory for `n` joints, unscaled (radians for the built-ins).
    pub fn build(&self, n: usize) -> Box<dyn JointTrajectory + Send> {
        match self {
            TrajectorySpec::Table(k) => Box::new(
                match k {
                    2 => table_b2(),
                    3 => table_b3(),
                    4 => table_b4(),
                    _ => table_b1(),
                }
                .resized(n),
            ),
            TrajectorySpec::Sin2 => Box::new(Sin2::default_for(n)),
            TrajectorySpec::File(v) => Box::new(v.resized(n)),
            TrajectorySpec::Custom(f) => (f.0)(n),
        }
    }
}

/// `offset + scale · inner` per joint (prismatic joints on the built-in references).
struct Affine {
    inner: Box<dyn JointTrajectory + Send>,
    offset: [f64; MAX_DOF],
    scale: [f64; MAX_DOF],
}

impl JointTrajectory for Affine {
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn duration(&self) -> f64 {
        self.inner.duration()
    }
    fn sample(&self, t: f64) -> Sample {
        let mut s = self.inner.sample(t);
        for (k, d) in s.derivs.iter_mut().enumerate() {
            for j in 0..MAX_DOF {
                d[j] = if k == 0 { self.offset[j] + self.scale[j] * d[j] } else { self.scale[j] * d[j] };
            }
        }
        s
    }
}

/// A task-space reference (the CLI's `--task`): built from the tool pose at the start
/// configuration of each assembly.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskSpec {
    /// The built-in whiteboard writing task ([`Whiteboard`], 1 s per stroke), starting at the tool
    /// pose of the start configuration.
    Whiteboard,
    /// Tool poses from a CSV file ([`TaskViaPoints`]); the start configuration is found by CLIK
    /// from `task_start` to the first pose.
    File(TaskViaPoints),
}

impl TaskSpec {
    /// The task for `model` and the joint configuration it starts from: for the whiteboard the
    /// tool pose at `q_guess`, for a file the configuration that CLIK converges to at its first
    /// pose starting from `q_guess` (an error if it does not reach it within 1e-6 m / 1e-5 rad).
    pub fn build(&self, model: &Model, q_guess: &[f64]) -> Result<(Box<dyn TaskTrajectory + Send>, Vec<f64>), String> {
        match self {
            TaskSpec::Whiteboard => Ok((Box::new(Whiteboard::new(&tool_frame(model, q_guess), 1.0)), q_guess.to_vec())),
            TaskSpec::File(v) => {
                let start = v.sample(0.0);
                let rest = TaskReference {
                    velocity: Vector3::zeros(),
                    acceleration: Vector3::zeros(),
                    angular_velocity: Vector3::zeros(),
                    angular_acceleration: Vector3::zeros(),
                    ..start
                };
                let mut clik = Clik::new(model, q_guess, ClikGains::default());
                let mut e = Default::default();
                for _ in 0..20_000 {
                    e = clik.step(model, &rest, 1e-3);
                    if e.position < 1e-7
                        && e.orientation < 1e-6
                        && clik.qd[..model.dof()].iter().all(|v| v.abs() < 1e-6)
                    {
                        break;
                    }
                }
                let e: crate::control::clik::ClikError = e;
                if e.position > 1e-6 || e.orientation > 1e-5 {
                    return Err(format!("the task's first pose is not reached from the start configuration (CLIK error {:.2e} m, {:.2e} rad); give --task-start", e.position, e.orientation));
                }
                Ok((Box::new(v.clone()), clik.q[..model.dof()].to_vec()))
            }
        }
    }
}

/// A well-conditioned start configuration for task-space runs on an N-joint arm (σ_min(J) ≈ 0.15
/// for `lwa4p` and `kit/VI`; host `clik` tests).
pub fn task_start(n: usize) -> Vec<f64> {
    match n {
        7 => vec![-1.2, 0.6, 0.0, -1.2, 0.6, 1.2, -0.6],
        _ => [-0.6, -1.2, 1.2, 0.0, -1.2, -1.2].iter().cycle().take(n).copied().collect(),
    }
}
