//! Reference trajectories: joint-space (via points, the App. B tables, sin²), task-space for CLIK,
//! and the specs the CLI builds them from. Uses [`crate::model`], and [`crate::control::clik`] for task specs.
//!
//! Joint-space reference trajectories with analytic derivatives up to the fourth (snap), as the
//! elastic-joint controllers of ch. 4 need q_d … q_d⁽⁴⁾.
//!
//! * [`ViaPoints`]: point-to-point motions through per-joint knots (thesis App. B). Between two
//!   knots of a joint the motion is `q = q_a + (q_b − q_a)·s(τ)`, τ = (t − t_a)/(t_b − t_a), with the
//!   quintic `s = 10τ³ − 15τ⁴ + 6τ⁵` (zero velocity and acceleration at both knots, Tab. B.1) or the
//!   septic `s = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷` (zero jerk too, Tab. B.2–B.4). A joint holds its first
//!   knot before it and its last knot after it. A missing entry ("-" in the tables) means the joint
//!   has no knot at that time.
//! * [`Sin2`]: rest-to-rest moves through a sequence of joint-space waypoints with sin² acceleration
//!   profiles bounded by v_max and a_max (§4.7.1): all joints of a move share its timing, set by the
//!   joint with the longest distance.
//!
//! Evaluation allocates nothing; construction may.

mod resume;
mod sin2;
pub mod spec;
mod tables;
pub mod task;
mod via;

#[cfg(test)]
mod tests;

pub use resume::Resume;
pub use sin2::Sin2;
pub use tables::{table_b1, table_b2, table_b3, table_b4};
pub use task::{TaskFileError, TaskReference, TaskTrajectory, TaskViaPoints, Whiteboard};
pub use via::ViaPoints;

use crate::model::MAX_DOF;

/// Desired joint trajectory sample: position (rad or m) and derivatives up to the fourth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// `derivs[k][j]` = k-th time derivative of joint j (k = 0 position … 4 snap).
    pub derivs: [[f64; MAX_DOF]; 5],
}

impl Sample {
    pub(crate) fn zero() -> Self {
        Sample { derivs: [[0.0; MAX_DOF]; 5] }
    }
    /// q_d.
    pub fn q(&self) -> &[f64; MAX_DOF] {
        &self.derivs[0]
    }
    /// q̇_d.
    pub fn qd(&self) -> &[f64; MAX_DOF] {
        &self.derivs[1]
    }
    /// q̈_d.
    pub fn qdd(&self) -> &[f64; MAX_DOF] {
        &self.derivs[2]
    }
}

/// A joint-space reference that can be sampled at any time.
pub trait JointTrajectory {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Duration, s (the reference is constant afterwards).
    fn duration(&self) -> f64;
    /// The reference at time `t`, s.
    fn sample(&self, t: f64) -> Sample;
}

/// Polynomial blend used between knots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blend {
    /// 5th order, zero velocity and acceleration at the knots.
    Quintic,
    /// 7th order, zero velocity, acceleration and jerk at the knots.
    Septic,
}

impl Blend {
    /// s(τ) and its derivatives with respect to τ, up to the fourth.
    pub fn eval(self, tau: f64) -> [f64; 5] {
        let t = tau;
        match self {
            Blend::Quintic => {
                let (t2, t3) = (t * t, t * t * t);
                [
                    t3 * (10.0 - 15.0 * t + 6.0 * t2),
                    t2 * (30.0 - 60.0 * t + 30.0 * t2),
                    t * (60.0 - 180.0 * t + 120.0 * t2),
                    60.0 - 360.0 * t + 360.0 * t2,
                    -360.0 + 720.0 * t,
                ]
            }
            Blend::Septic => {
                let (t2, t3) = (t * t, t * t * t);
                let t4 = t2 * t2;
                [
                    t4 * (35.0 - 84.0 * t + 70.0 * t2 - 20.0 * t3),
                    t3 * (140.0 - 420.0 * t + 420.0 * t2 - 140.0 * t3),
                    t2 * (420.0 - 1680.0 * t + 2100.0 * t2 - 840.0 * t3),
                    t * (840.0 - 5040.0 * t + 8400.0 * t2 - 4200.0 * t3),
                    840.0 - 10080.0 * t + 25200.0 * t2 - 16800.0 * t3,
                ]
            }
        }
    }
}

/// Why a trajectory cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("joint {joint}: no knot")]
    NoKnots { joint: usize },
    #[error("knot times must increase strictly: row {row} has t = {t} after {prev}")]
    TimesNotIncreasing { row: usize, t: f64, prev: f64 },
    #[error("row {row}, column {column}: `{text}` is not a number, an angle like pi/4, or `-`")]
    BadEntry { row: usize, column: usize, text: String },
    #[error("row {row} has {found} columns, expected {expected}")]
    Columns { row: usize, found: usize, expected: usize },
    #[error("{dof} joints: 1 to {MAX_DOF} supported")]
    Dof { dof: usize },
    #[error("{what} must be finite and > 0, got {value}")]
    Limit { what: &'static str, value: f64 },
}
