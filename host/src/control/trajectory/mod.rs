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

pub mod spec;

use crate::model::catalog::parse_angle;
use crate::model::MAX_DOF;
use std::f64::consts::PI;

/// Desired joint trajectory sample: position (rad or m) and derivatives up to the fourth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// `derivs[k][j]` = k-th time derivative of joint j (k = 0 position … 4 snap).
    pub derivs: [[f64; MAX_DOF]; 5],
}

impl Sample {
    fn zero() -> Self {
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
    fn eval(self, tau: f64) -> [f64; 5] {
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

/// Point-to-point motions through per-joint knots (App. B).
#[derive(Clone, Debug, PartialEq)]
pub struct ViaPoints {
    /// Per joint: (time s, position) knots with strictly increasing times.
    knots: Vec<Vec<(f64, f64)>>,
    blend: Blend,
}

impl ViaPoints {
    /// Builds from a table: `times[r]` and `rows[r][j]` = `Some(q)` for a knot of joint j at time r.
    pub fn from_table(times: &[f64], rows: &[Vec<Option<f64>>], blend: Blend) -> Result<Self, TrajectoryError> {
        let dof = rows.first().map(|r| r.len()).unwrap_or(0);
        if dof == 0 || dof > MAX_DOF {
            return Err(TrajectoryError::Dof { dof });
        }
        for (r, w) in times.windows(2).enumerate() {
            if !(w[1] > w[0]) {
                return Err(TrajectoryError::TimesNotIncreasing { row: r + 1, t: w[1], prev: w[0] });
            }
        }
        let mut knots = vec![Vec::new(); dof];
        for (r, row) in rows.iter().enumerate() {
            if row.len() != dof {
                return Err(TrajectoryError::Columns { row: r, found: row.len(), expected: dof });
            }
            for (j, v) in row.iter().enumerate() {
                if let Some(q) = v {
                    knots[j].push((times[r], *q));
                }
            }
        }
        if let Some(j) = knots.iter().position(|k| k.is_empty()) {
            return Err(TrajectoryError::NoKnots { joint: j + 1 });
        }
        Ok(ViaPoints { knots, blend })
    }

    /// Keeps the first `n` joints and adds joints held at 0 up to `n` (for assemblies with a
    /// different number of joints than the table).
    pub fn resized(&self, n: usize) -> Self {
        let mut knots: Vec<_> = self.knots.iter().take(n).cloned().collect();
        while knots.len() < n {
            knots.push(vec![(0.0, 0.0)]);
        }
        ViaPoints { knots, blend: self.blend }
    }

    /// Parses a knot table in CSV: a header line, then `t, q1, …, qN` per row; entries are numbers,
    /// angles as [`parse_angle`] reads them (`pi/4`, `-3*pi/8`, `45deg`), or `-`/empty for "no knot".
    pub fn from_csv(text: &str, blend: Blend) -> Result<Self, TrajectoryError> {
        let mut times = Vec::new();
        let mut rows = Vec::new();
        let mut expected = None;
        for (r, line) in text.lines().enumerate().skip(1) {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            let n = *expected.get_or_insert(cols.len());
            if cols.len() != n || n < 2 {
                return Err(TrajectoryError::Columns { row: r, found: cols.len(), expected: n.max(2) });
            }
            let parse = |c: usize, s: &str| {
                parse_angle(s).map_err(|_| TrajectoryError::BadEntry { row: r, column: c, text: s.to_string() })
            };
            times.push(parse(0, cols[0])?);
            let mut row = Vec::with_capacity(n - 1);
            for (c, s) in cols.iter().enumerate().skip(1) {
                row.push(if *s == "-" || s.is_empty() { None } else { Some(parse(c, s)?) });
            }
            rows.push(row);
        }
        Self::from_table(&times, &rows, blend)
    }
}

impl JointTrajectory for ViaPoints {
    fn dof(&self) -> usize {
        self.knots.len()
    }
    fn duration(&self) -> f64 {
        self.knots.iter().filter_map(|k| k.last().map(|x| x.0)).fold(0.0, f64::max)
    }
    fn sample(&self, t: f64) -> Sample {
        let mut s = Sample::zero();
        for (j, k) in self.knots.iter().enumerate() {
            // Index of the first knot with time > t.
            let i = k.partition_point(|&(tk, _)| tk <= t);
            if i == 0 || i == k.len() {
                s.derivs[0][j] = if i == 0 { k[0].1 } else { k[k.len() - 1].1 };
                continue;
            }
            let (ta, qa) = k[i - 1];
            let (tb, qb) = k[i];
            let h = tb - ta;
            let b = self.blend.eval((t - ta) / h);
            let dq = qb - qa;
            s.derivs[0][j] = qa + dq * b[0];
            let mut inv = 1.0;
            for d in 1..5 {
                inv /= h; // d^k/dt^k = h^(−k) d^k/dτ^k
                s.derivs[d][j] = dq * b[d] * inv;
            }
        }
        s
    }
}

/// The built-in knot table of thesis Tab. B.1 (6 joints, quintic).
pub fn table_b1() -> ViaPoints {
    let p = PI;
    let n = None;
    let s = Some;
    let times = [0.0, 2.0, 3.0, 4.0, 6.0, 8.0, 9.0, 10.0, 12.0, 14.0, 15.0, 16.0, 18.0];
    let rows = vec![
        vec![s(0.0), s(0.0), s(0.0), s(0.0), s(0.0), s(0.0)],
        vec![n, s(p / 8.0), s(p / 4.0), s(-p / 8.0), s(p / 8.0), s(-p / 4.0)],
        vec![s(-p / 2.0), n, n, n, n, n],
        vec![n, s(p / 4.0), s(p / 8.0), s(p / 8.0), s(-p / 4.0), s(-p / 8.0)],
        vec![s(p / 8.0), s(-p / 8.0), s(0.0), s(-p / 4.0), s(-p / 2.0), s(0.0)],
        vec![n, s(p / 4.0), s(p / 8.0), s(p / 8.0), s(-p / 4.0), s(p / 4.0)],
        vec![s(-p / 4.0), n, n, n, n, n],
        vec![n, s(0.0), s(-p / 8.0), s(p / 6.0), s(0.0), s(-p / 8.0)],
        vec![s(0.0), s(p / 10.0), s(0.0), s(p / 4.0), s(p / 8.0), s(-p / 6.0)],
        vec![n, s(-p / 3.0), s(p / 8.0), s(0.0), s(p / 4.0), s(0.0)],
        vec![s(p / 2.0), n, n, n, n, n],
        vec![n, s(-p / 8.0), s(p / 4.0), s(-p / 4.0), s(0.0), s(p / 6.0)],
        vec![s(0.0), s(0.0), s(0.0), s(0.0), s(0.0), s(0.0)],
    ];
    ViaPoints::from_table(&times, &rows, Blend::Quintic).expect("Tab. B.1 is well formed")
}

fn table7(times: &[f64], rows: &[[f64; 7]]) -> ViaPoints {
    let rows: Vec<Vec<Option<f64>>> = rows.iter().map(|r| r.iter().map(|v| Some(*v)).collect()).collect();
    ViaPoints::from_table(times, &rows, Blend::Septic).expect("Tab. B.2-B.4 are well formed")
}

const B2_ROWS: [[f64; 7]; 8] = {
    let p = PI;
    [
        [0.0, 0.1, 0.0, 0.0, 0.0, 0.0, -p / 8.0],
        [0.0, p / 8.0, 0.0, 0.0, 0.0, 0.0, -p / 8.0],
        [p / 2.0, p / 4.0, 0.0, p / 2.0, -p / 2.0, p / 4.0, -p / 4.0],
        [p / 4.0, p / 2.0, p / 2.0, p / 2.0, p / 2.0, -p / 4.0, -p / 8.0],
        [-p / 4.0, p / 4.0, p / 4.0, p / 4.0, -p / 4.0, p / 4.0, -p / 4.0],
        [p / 2.0, p / 4.0, 0.0, p / 8.0, p / 4.0, -p / 4.0, -p / 10.0],
        [p / 2.0, p / 2.0, p / 2.0, p / 2.0, p / 4.0, p / 4.0, -p / 4.0],
        [0.0, p / 8.0, 0.0, 0.0, 0.0, 0.0, -p / 8.0],
    ]
};

/// Thesis Tab. B.2 (7 joints, septic).
pub fn table_b2() -> ViaPoints {
    table7(&[0.0, 2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 11.0], &B2_ROWS)
}

/// Thesis Tab. B.3 (7 joints, septic): the points of Tab. B.2 with slower timing.
pub fn table_b3() -> ViaPoints {
    table7(&[0.0, 2.0, 5.0, 8.0, 11.0, 14.0, 17.0, 20.0], &B2_ROWS)
}

/// Thesis Tab. B.4 (7 joints, septic): the sawing motion, alternating every 0.5 s from 0 to 20 s.
pub fn table_b4() -> ViaPoints {
    let p = PI;
    let a = [-p / 4.0, p / 8.0, 0.0, p / 2.0, p / 6.0, p / 4.0, -p / 8.0];
    let b = [p / 12.0, p / 8.0, 0.0, p / 4.0, p / 6.0, p / 8.0, -p / 8.0];
    let times: Vec<f64> = (0..=40).map(|k| k as f64 * 0.5).collect();
    let rows: Vec<[f64; 7]> = (0..=40).map(|k| if k % 2 == 0 { a } else { b }).collect();
    table7(&times, &rows)
}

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Central finite differences of derivative d−1 approximate derivative d.
    fn check_derivatives(traj: &dyn JointTrajectory, times: &[f64], tol: [f64; 4]) {
        let h = 1e-5;
        for &t in times {
            let (sp, sm, s) = (traj.sample(t + h), traj.sample(t - h), traj.sample(t));
            for d in 1..5 {
                for j in 0..traj.dof() {
                    let fd = (sp.derivs[d - 1][j] - sm.derivs[d - 1][j]) / (2.0 * h);
                    let an = s.derivs[d][j];
                    assert!(
                        (fd - an).abs() <= tol[d - 1] * (1.0 + an.abs()),
                        "t = {t}, joint {j}, derivative {d}: analytic {an}, finite difference {fd}"
                    );
                }
            }
        }
    }

    fn interior_times(end: f64) -> Vec<f64> {
        // Avoid knots, where higher derivatives jump.
        (0..200)
            .map(|k| 0.0137 + k as f64 * end / 200.0)
            .filter(|t| (t * 2.0 - (t * 2.0).round()).abs() > 1e-3)
            .collect()
    }

    #[test]
    fn table_b1_hits_every_knot_at_rest() {
        let b1 = table_b1();
        assert_eq!(b1.dof(), 6);
        assert_eq!(b1.duration(), 18.0);
        let s = b1.sample(3.0);
        assert!((s.q()[0] + PI / 2.0).abs() < 1e-15);
        let s = b1.sample(14.0);
        assert!((s.q()[1] + PI / 3.0).abs() < 1e-15 && (s.q()[4] - PI / 4.0).abs() < 1e-15);
        for t in [0.0, 2.0, 3.0, 4.0, 6.0, 9.0, 12.0, 15.0, 18.0] {
            let s = b1.sample(t);
            for j in 0..6 {
                // Joints with a knot at t are at rest; others pass through with zero velocity only
                // at their own knots.
                let has_knot = b1.knots[j].iter().any(|k| k.0 == t);
                if has_knot {
                    assert!(s.qd()[j].abs() < 1e-12 && s.qdd()[j].abs() < 1e-9, "joint {j} at t = {t}");
                }
            }
        }
        // Joint 1 has no knot at t = 2 (a "-" in the table): it is moving there.
        assert!(b1.sample(2.0).qd()[0].abs() > 0.1);
    }

    #[test]
    fn via_point_derivatives_match_finite_differences() {
        check_derivatives(&table_b1(), &interior_times(18.0), [1e-6, 1e-5, 1e-4, 1e-3]);
        check_derivatives(&table_b2(), &interior_times(11.0), [1e-6, 1e-5, 1e-4, 1e-3]);
    }

    #[test]
    fn septic_blend_has_zero_jerk_at_knots_and_quintic_does_not() {
        let b2 = table_b2();
        let s = b2.sample(4.0);
        for j in 0..7 {
            assert!(s.derivs[3][j].abs() < 1e-9);
        }
        assert!(table_b1().sample(2.0).derivs[3][1].abs() > 0.1);
        assert_eq!(table_b4().duration(), 20.0);
        assert!((table_b4().sample(0.5).q()[0] - PI / 12.0).abs() < 1e-15);
        assert_eq!(table_b3().duration(), 20.0);
    }

    #[test]
    fn sin2_respects_limits_and_reaches_waypoints() {
        let w = vec![vec![0.0, 0.0], vec![1.0, -0.5], vec![1.0, -0.5], vec![0.2, 0.3]];
        let tr = Sin2::new(w, 1.5, 3.0).unwrap();
        let mut vmax: f64 = 0.0;
        let mut amax: f64 = 0.0;
        let n = 20000;
        for k in 0..=n {
            let s = tr.sample(tr.duration() * k as f64 / n as f64);
            for j in 0..2 {
                vmax = vmax.max(s.qd()[j].abs());
                amax = amax.max(s.qdd()[j].abs());
            }
        }
        assert!(vmax <= 1.5 + 1e-9 && vmax > 1.0, "peak speed {vmax}");
        assert!(amax <= 3.0 + 1e-9 && amax > 2.9, "peak acceleration {amax}");
        let end = tr.sample(tr.duration() + 1.0);
        assert!((end.q()[0] - 0.2).abs() < 1e-12 && (end.q()[1] - 0.3).abs() < 1e-12);
        let times: Vec<f64> = (0..300).map(|k| 0.011 + k as f64 * tr.duration() / 300.0).collect();
        check_derivatives(&tr, &times, [1e-6, 1e-5, 1e-4, 1e-2]);
        // A short move never reaches v_max: its peak is sqrt(a D / 2).
        let short = Sin2::new(vec![vec![0.0], vec![0.1]], 1.5, 3.0).unwrap();
        let peak = short.sample(short.duration() / 2.0).qd()[0];
        assert!((peak - (3.0f64 * 0.1 / 2.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn csv_knot_tables_parse_with_missing_entries_and_angles() {
        let csv = "t,q1,q2\n0,0,0\n1,pi/4,-\n2,-3pi/8,0.5\n";
        let tr = ViaPoints::from_csv(csv, Blend::Quintic).unwrap();
        assert_eq!(tr.dof(), 2);
        assert!((tr.sample(1.0).q()[0] - PI / 4.0).abs() < 1e-15);
        assert!((tr.sample(2.0).q()[0] + 3.0 * PI / 8.0).abs() < 1e-15);
        assert!(tr.sample(1.0).qd()[1].abs() > 0.0);
        assert!(matches!(
            ViaPoints::from_csv("t,q\n0,x\n", Blend::Quintic),
            Err(TrajectoryError::BadEntry { row: 1, column: 1, .. })
        ));
        assert!(matches!(
            ViaPoints::from_csv("t,q\n1,0\n0,1\n", Blend::Quintic),
            Err(TrajectoryError::TimesNotIncreasing { .. })
        ));
        assert!(matches!(
            ViaPoints::from_csv("t,q\n0,-\n", Blend::Quintic),
            Err(TrajectoryError::NoKnots { joint: 1 })
        ));
        assert!(matches!(
            ViaPoints::from_csv("t,q\n0,1\n1,1,2\n", Blend::Quintic),
            Err(TrajectoryError::Columns { .. })
        ));
    }

    #[test]
    fn resizing_keeps_leading_joints_and_holds_extra_ones_at_zero() {
        let b1 = table_b1().resized(8);
        assert_eq!(b1.dof(), 8);
        let s = b1.sample(5.0);
        assert_eq!(s.q()[6], 0.0);
        assert_eq!(s.q()[0], table_b1().sample(5.0).q()[0]);
        assert_eq!(table_b1().resized(2).dof(), 2);
    }
}
