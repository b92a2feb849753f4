//! Telemetry of a run: one [`Sample`] per control cycle (fixed size, `Copy`, so the cyclic path
//! hands it to the logger without allocating).
//!
//! Units: s, rad (m for prismatic joints), rad/s, rad/s², N·m (N).

use crate::model::MAX_DOF;

/// Task-space part of a sample (CLIK runs, thesis §2.5.3): reference, CLIK output and the actual
/// tool pose from the measured q.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TaskSample {
    /// Reference tool position, m.
    pub pos_d: [f64; 3],
    /// Reference orientation, unit quaternion `[w, x, y, z]`.
    pub quat_d: [f64; 4],
    /// Actual tool position (forward kinematics of the measured q), m.
    pub pos: [f64; 3],
    /// Actual orientation `[w, x, y, z]`.
    pub quat: [f64; 4],
    /// ‖position error‖ of the CLIK solution (FK of q_d against the reference), m.
    pub clik_pos_err: f64,
    /// ‖orientation error‖ of the CLIK solution (eq. 2.42 vector part ×2), rad.
    pub clik_ori_err: f64,
}

/// One control cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time since the start of the run, s (the SYNC instant of the cycle).
    pub t: f64,
    /// Cycle number since the start of the run.
    pub cycle: u64,
    /// Number of joints; entries `n..` of the arrays are 0.
    pub n: usize,
    /// Desired position, velocity, acceleration.
    pub q_d: [f64; MAX_DOF],
    pub qd_d: [f64; MAX_DOF],
    pub qdd_d: [f64; MAX_DOF],
    /// Measured position and velocity (feedback of this cycle's SYNC).
    pub q: [f64; MAX_DOF],
    pub qd: [f64; MAX_DOF],
    /// Commanded joint torque after saturation, N·m (applied by the drives from the next SYNC).
    pub tau: [f64; MAX_DOF],
    /// Tracking error `q_d − q`.
    pub e: [f64; MAX_DOF],
    /// Not all feedback of this cycle arrived before the deadline.
    pub deadline_miss: bool,
    /// Task-space data (CLIK runs only).
    pub task: Option<TaskSample>,
}

impl Sample {
    /// An all-zero sample for `n` joints.
    pub fn zero(n: usize) -> Self {
        let z = [0.0; MAX_DOF];
        Sample { t: 0.0, cycle: 0, n, q_d: z, qd_d: z, qdd_d: z, q: z, qd: z, tau: z, e: z, deadline_miss: false, task: None }
    }
    /// ‖e‖ over the `n` joints, rad.
    pub fn err_norm(&self) -> f64 {
        self.e[..self.n].iter().map(|x| x * x).sum::<f64>().sqrt()
    }
}
