//! The identification test motion of one joint: constant-speed plateaus at four levels in both
//! directions joined by quintic velocity ramps, the other joints held.

// Index loops over parallel per-joint arrays read more clearly than zips; `!(x >= a)` is meant:
// it rejects NaN too.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::IdentifyError;
use crate::control::trajectory::{Blend, JointTrajectory, Sample};
use crate::model::{Model, MAX_DOF};

/// One piece of the excited joint's velocity profile: from `v_a` to `v_b` over `dur` with the
/// quintic blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (a hold when `v_a = v_b`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    t0: f64,
    dur: f64,
    q_a: f64,
    v_a: f64,
    v_b: f64,
}

impl Segment {
    /// Position and its derivatives 1–4 at local time `t` ∈ \[0, dur\].
    fn eval(&self, t: f64) -> [f64; 5] {
        let tau = (t / self.dur).clamp(0.0, 1.0);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let dv = self.v_b - self.v_a;
        let big_s = t3 * tau * (2.5 - 3.0 * tau + t2); // ∫s dτ
        let [s, s1, s2, s3, _] = Blend::Quintic.eval(tau);
        let d = self.dur;
        [
            self.q_a + self.v_a * t + dv * d * big_s,
            self.v_a + dv * s,
            dv * s1 / d,
            dv * s2 / (d * d),
            dv * s3 / (d * d * d),
        ]
    }
    fn end_q(&self) -> f64 {
        self.q_a + self.v_a * self.dur + (self.v_b - self.v_a) * self.dur * 0.5
    }
}

/// Excitation of one joint for `identify_joint` (§2.6.2's "test motion"): the joint moves, the
/// others hold `q0`. Built by [`excitation`] / [`excitation_at`]; evaluation allocates nothing.
///
/// Profile of the excited joint, from rest at its `q0` to rest at its `q0`: for each speed level
/// v ∈ {0.2, 0.4, 0.6, 0.8} × `velocity_max`, slowest first: down by D at −v, up by 2D at +v, down
/// by D at −v, every start and stop a quintic velocity blend of duration max(1.875 v / 6 rad/s²,
/// 0.15 s) (peak acceleration ≈ 6 rad/s²), the pattern repeated as often as the duration allows
/// with the range |q − q0| ≤ D ≤ min(1 rad, distance to the nearer position limit − 0.05 rad).
/// Velocities, accelerations, jerk and snap are analytic.
#[derive(Clone, Debug, PartialEq)]
pub struct Excitation {
    n: usize,
    joint: usize,
    q0: [f64; MAX_DOF],
    segments: Vec<Segment>,
    duration: f64,
    amplitude: f64,
}

impl Excitation {
    /// The excited joint.
    pub fn joint(&self) -> usize {
        self.joint
    }
    /// D: the largest |q_joint − q0_joint|, rad (m).
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }
    /// The plateau speeds, rad/s (m/s), as fractions of `velocity_max`.
    pub const LEVELS: [f64; 4] = [0.2, 0.4, 0.6, 0.8];
    /// Peak acceleration of the blends aimed at, rad/s² (m/s²).
    pub const ACCELERATION: f64 = 6.0;
    /// Rest at q0 at the start and at the end, s.
    pub const REST: f64 = 0.3;
}

impl JointTrajectory for Excitation {
    fn dof(&self) -> usize {
        self.n
    }
    fn duration(&self) -> f64 {
        self.duration
    }
    fn sample(&self, t: f64) -> Sample {
        let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        s.derivs[0] = self.q0;
        let i = self.segments.partition_point(|g| g.t0 <= t);
        if i > 0 {
            let g = &self.segments[i - 1];
            let d = g.eval(t - g.t0);
            for (k, v) in d.iter().enumerate() {
                s.derivs[k][self.joint] = *v;
            }
        }
        s
    }
}

/// [`excitation_at`] with all joints held at 0 (the centre of the excited joint's motion).
pub fn excitation(model: &Model, joint: usize, duration: f64) -> Result<Excitation, IdentifyError> {
    excitation_at(model, joint, &[0.0; MAX_DOF][..model.dof()], duration)
}

/// An [`Excitation`] of `joint` lasting `duration` s around the pose `q0` (rad/m, one entry per
/// joint), within `model.links[joint].limits` (position range and `velocity_max`; a non-positive
/// `velocity_max` counts as 1). Fails when `q0` is outside the limits, the range around it is
/// under 0.2 rad, or the duration is too short for one pattern.
pub fn excitation_at(model: &Model, joint: usize, q0: &[f64], duration: f64) -> Result<Excitation, IdentifyError> {
    let n = model.dof();
    if joint >= n {
        return Err(IdentifyError::JointOutOfRange { joint, dof: n });
    }
    if q0.len() != n {
        return Err(IdentifyError::DofMismatch { got: q0.len(), dof: n });
    }
    let fit = |what| IdentifyError::ExcitationDoesNotFit { joint, what };
    let lim = &model.links[joint].limits;
    let c = q0[joint];
    let vmax = if lim.velocity_max > 0.0 { lim.velocity_max } else { 1.0 };
    let room = (c - lim.position_min).min(lim.position_max - c) - 0.05;
    if !(room >= 0.2) {
        return Err(fit("less than 0.25 rad between q0 and a position limit"));
    }
    let d_max = room.min(1.0);
    let levels: Vec<(f64, f64)> = Excitation::LEVELS
        .iter()
        .map(|f| {
            let v = f * vmax;
            (v, (1.875 * v / Excitation::ACCELERATION).max(0.15))
        })
        .collect();
    let ramps: f64 = levels.iter().map(|(_, tr)| 3.0 * tr).sum();
    let inv_v: f64 = levels.iter().map(|(v, _)| 1.0 / v).sum();
    let pass = |d: f64| ramps + 4.0 * d * inv_v;
    let avail = duration - 2.0 * Excitation::REST;
    let d_min = levels.iter().map(|(v, tr)| v * tr).fold(0.0, f64::max);
    if !(avail >= pass(d_min)) {
        return Err(fit("duration too short for one pattern"));
    }
    let mut passes = (avail / pass(d_max)).ceil().max(1.0) as usize;
    let mut d = (avail / passes as f64 - ramps) / (4.0 * inv_v);
    while d < d_min && passes > 1 {
        passes -= 1;
        d = ((avail / passes as f64 - ramps) / (4.0 * inv_v)).min(d_max);
    }
    let mut segs = Vec::new();
    let mut t = Excitation::REST;
    let mut q = c;
    let mut push = |dur: f64, v_a: f64, v_b: f64, t: &mut f64, q: &mut f64| {
        let g = Segment { t0: *t, dur, q_a: *q, v_a, v_b };
        *q = g.end_q();
        *t += dur;
        segs.push(g);
    };
    for _ in 0..passes {
        for &(v, tr) in &levels {
            let h = d / v - tr;
            for (sgn, hold) in [(-1.0, h), (1.0, 2.0 * h + tr), (-1.0, h)] {
                push(tr, 0.0, sgn * v, &mut t, &mut q);
                if hold > 0.0 {
                    push(hold, sgn * v, sgn * v, &mut t, &mut q);
                }
                push(tr, sgn * v, 0.0, &mut t, &mut q);
            }
        }
    }
    // Final rest (a zero-velocity hold), absorbing rounding of q back onto q0.
    push(Excitation::REST, 0.0, 0.0, &mut t, &mut q);
    let mut q0a = [0.0; MAX_DOF];
    q0a[..n].copy_from_slice(q0);
    Ok(Excitation { n, joint, q0: q0a, segments: segs, duration: t, amplitude: d })
}
