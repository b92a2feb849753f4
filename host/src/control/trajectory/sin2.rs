//! Rest-to-rest moves through joint-space waypoints with sin² acceleration profiles (§4.7.1).

use super::{JointTrajectory, Sample, TrajectoryError};
use crate::model::MAX_DOF;
use std::f64::consts::PI;

/// Rest-to-rest moves through waypoints with sin² acceleration profiles (§4.7.1).
#[derive(Clone, Debug, PartialEq)]
pub struct Sin2 {
    waypoints: Vec<Vec<f64>>,
    /// Per move: start time, acceleration time T_a, cruise time T_c, peak speed of the longest joint,
    /// and the longest distance D (all joints follow D's normalised profile scaled by Δq_j / D).
    moves: Vec<(f64, f64, f64, f64, f64)>,
}

impl Sin2 {
    /// Moves through `waypoints` (each of the same length, the first is the start) with at most
    /// `v_max` (rad/s) and `a_max` (rad/s²) on every joint. §4.7.1 uses v_max = 1.5, a_max = 3.
    pub fn new(waypoints: Vec<Vec<f64>>, v_max: f64, a_max: f64) -> Result<Self, TrajectoryError> {
        for (what, value) in [("v_max", v_max), ("a_max", a_max)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(TrajectoryError::Limit { what, value });
            }
        }
        let dof = waypoints.first().map(|w| w.len()).unwrap_or(0);
        if dof == 0 || dof > MAX_DOF {
            return Err(TrajectoryError::Dof { dof });
        }
        if let Some((r, w)) = waypoints.iter().enumerate().find(|(_, w)| w.len() != dof) {
            return Err(TrajectoryError::Columns { row: r, found: w.len(), expected: dof });
        }
        let mut moves = Vec::new();
        let mut t0 = 0.0;
        for w in waypoints.windows(2) {
            let d = w[0].iter().zip(&w[1]).map(|(a, b)| (b - a).abs()).fold(0.0, f64::max);
            if d == 0.0 {
                continue;
            }
            // Peak speed v with T_a = 2v/a; accel + decel cover v·T_a = 2v²/a.
            let v = v_max.min((a_max * d / 2.0).sqrt());
            let ta = 2.0 * v / a_max;
            let tc = (d - v * ta) / v;
            moves.push((t0, ta, tc.max(0.0), v, d));
            t0 += 2.0 * ta + tc.max(0.0);
        }
        Ok(Sin2 { waypoints, moves })
    }

    /// §4.7.1-style default: every joint goes 0 → π/4 → −π/4 → 0 with v_max = 1.5, a_max = 3.
    pub fn default_for(dof: usize) -> Self {
        let p = PI / 4.0;
        let w = [0.0, p, -p, 0.0].iter().map(|&x| vec![x; dof]).collect();
        Sin2::new(w, 1.5, 3.0).expect("valid limits")
    }
}

/// Normalised profile for a move of length D: distance and derivatives at time t ∈ [0, T].
fn sin2_profile(t: f64, ta: f64, tc: f64, v: f64, d: f64) -> [f64; 5] {
    let a = 2.0 * v / ta; // peak acceleration A: v = A·T_a/2
    let w = 2.0 * PI / ta;
    let acc = |t: f64| -> [f64; 5] {
        let (s, c) = (w * t).sin_cos();
        [
            0.5 * a * (t * t / 2.0 + (c - 1.0) / (w * w)),
            0.5 * a * (t - s / w),
            0.5 * a * (1.0 - c),
            0.5 * a * w * s,
            0.5 * a * w * w * c,
        ]
    };
    let total = 2.0 * ta + tc;
    if t <= 0.0 {
        [0.0; 5]
    } else if t < ta {
        acc(t)
    } else if t <= ta + tc {
        [a * ta * ta / 4.0 + v * (t - ta), v, 0.0, 0.0, 0.0]
    } else if t < total {
        let m = acc(total - t);
        [d - m[0], m[1], -m[2], m[3], -m[4]]
    } else {
        [d, 0.0, 0.0, 0.0, 0.0]
    }
}

impl JointTrajectory for Sin2 {
    fn dof(&self) -> usize {
        self.waypoints[0].len()
    }
    fn duration(&self) -> f64 {
        self.moves.last().map(|m| m.0 + 2.0 * m.1 + m.2).unwrap_or(0.0)
    }
    fn sample(&self, t: f64) -> Sample {
        let mut s = Sample::zero();
        let n = self.dof();
        // The waypoint a move starts from: moves skip zero-length segments, so track by distance.
        let mut start = &self.waypoints[0];
        let mut wi = 0;
        for m in &self.moves {
            // Find the next waypoint that differs from `start`.
            let mut next = wi + 1;
            while next < self.waypoints.len() && self.waypoints[next] == *start {
                next += 1;
            }
            let end = &self.waypoints[next];
            if t < m.0 + 2.0 * m.1 + m.2 {
                let p = sin2_profile(t - m.0, m.1, m.2, m.3, m.4);
                for j in 0..n {
                    let k = (end[j] - start[j]) / m.4;
                    s.derivs[0][j] = start[j] + k * p[0];
                    for d in 1..5 {
                        s.derivs[d][j] = k * p[d];
                    }
                }
                return s;
            }
            start = end;
            wi = next;
        }
        s.derivs[0][..n].copy_from_slice(&start[..n]);
        s
    }
}
