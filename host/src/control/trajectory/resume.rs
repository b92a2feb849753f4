//! Resuming a reference from rest. After a re-assembly (or an approach move) the arm stands still
//! at q_d(t₀) while the reference there may be moving; tracking it at once is a step of q̇_d(t₀)
//! in the velocity error, which saturates the drives (seen in the soak: kit/VI resuming at
//! 0.9 rad/s drove a wrist joint into its velocity limit). Instead the reference time is warped:
//! it advances at the rate ṡ(τ) = B(τ/T), B the septic blend of [`Blend::Septic`] (0 → 1 with zero
//! first, second and third derivatives at both ends), τ the time since tracking resumed, so that
//! the reference starts at rest — velocity, acceleration, jerk and snap zero, as the elastic-joint
//! laws of ch. 4 need them continuous — and joins the original one, delayed by T/2, after T. The
//! added acceleration q′s̈ peaks at 2.19·|q̇_d|/T.

use super::{Blend, Sample};
use crate::model::MAX_DOF;

/// The time warp that resumes a reference from rest over `duration` s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resume {
    duration: f64,
}

impl Resume {
    /// A warp over `duration` s (> 0).
    pub fn new(duration: f64) -> Self {
        Resume { duration: duration.max(f64::MIN_POSITIVE) }
    }

    /// The ramp's length T, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Reference time elapsed after `tau` s of tracking, s: s(τ) = T·I(τ/T) during the ramp with
    /// I(x) = ∫₀ˣ B = 7x⁵ − 14x⁶ + 10x⁷ − 2.5x⁸, and T/2 + (τ − T) after it.
    pub fn elapsed(&self, tau: f64) -> f64 {
        let t = self.duration;
        if tau >= t {
            return 0.5 * t + (tau - t);
        }
        let x = tau.max(0.0) / t;
        t * x.powi(5) * (7.0 - 14.0 * x + 10.0 * x * x - 2.5 * x * x * x)
    }

    /// ṡ, s̈, s⃛, s⁗ at `tau` (1, 0, 0, 0 after the ramp).
    fn rates(&self, tau: f64) -> [f64; 4] {
        let t = self.duration;
        if tau >= t {
            return [1.0, 0.0, 0.0, 0.0];
        }
        let b = Blend::Septic.eval(tau.max(0.0) / t);
        [b[0], b[1] / t, b[2] / (t * t), b[3] / (t * t * t)]
    }

    /// The reference seen through the warp at `tau`, from `r` = the original reference sampled at
    /// reference time s(τ) ([`Resume::elapsed`]): the chain rule up to the fourth derivative,
    /// q̇ = q′ṡ, q̈ = q″ṡ² + q′s̈, q⃛ = q‴ṡ³ + 3q″ṡs̈ + q′s⃛,
    /// q⁗ = q⁗ṡ⁴ + 6q‴ṡ²s̈ + q″(3s̈² + 4ṡs⃛) + q′s⁗ (′ = d/ds). Allocates nothing.
    pub fn warp(&self, tau: f64, r: &Sample) -> Sample {
        let [s1, s2, s3, s4] = self.rates(tau);
        let mut out = *r;
        for j in 0..MAX_DOF {
            let [_, q1, q2, q3, q4] = [0, 1, 2, 3, 4].map(|k| r.derivs[k][j]);
            out.derivs[1][j] = q1 * s1;
            out.derivs[2][j] = q2 * s1 * s1 + q1 * s2;
            out.derivs[3][j] = q3 * s1 * s1 * s1 + 3.0 * q2 * s1 * s2 + q1 * s3;
            out.derivs[4][j] =
                q4 * s1 * s1 * s1 * s1 + 6.0 * q3 * s1 * s1 * s2 + q2 * (3.0 * s2 * s2 + 4.0 * s1 * s3) + q1 * s4;
        }
        out
    }

    /// Whether a reference sample `r` of an `n`-joint arm moves (a joint's velocity or
    /// acceleration not zero): tracking it from rest needs the warp. A jerk or snap alone is the
    /// start of a rest-to-rest blend (the quintic's jerk at τ = 0), which the arm follows as is.
    pub fn needed(r: &Sample, n: usize) -> bool {
        r.derivs[1..3].iter().any(|d| d[..n].iter().any(|x| x.abs() > 1e-9))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// q_d(s) = a·sin(ω s + φ) per joint, with its analytic derivatives.
    fn sine(s: f64, w: f64, phi: f64) -> Sample {
        let mut r = Sample::zero();
        for j in 0..MAX_DOF {
            let (a, p) = (1.0 + j as f64 * 0.1, phi + j as f64);
            let x = w * s + p;
            r.derivs[0][j] = a * x.sin();
            r.derivs[1][j] = a * w * x.cos();
            r.derivs[2][j] = -a * w * w * x.sin();
            r.derivs[3][j] = -a * w * w * w * x.cos();
            r.derivs[4][j] = a * w * w * w * w * x.sin();
        }
        r
    }

    proptest! {
        /// Each warped derivative is the time derivative of the one below it (central
        /// differences of the warped reference q_d(s(τ))): the chain rule and the rates of the
        /// warp are consistent, during the ramp and after it.
        #[test]
        fn warped_derivatives_are_the_derivatives_of_the_warped_reference(
            t_r in 0.2f64..2.0, x in 0.0f64..1.5, w in 0.3f64..4.0, phi in -3.0f64..3.0, t0 in 0.0f64..5.0,
        ) {
            let warp = Resume::new(t_r);
            let tau = x * t_r;
            let at = |tau: f64| warp.warp(tau, &sine(t0 + warp.elapsed(tau), w, phi));
            let h = 1e-5 * t_r;
            let (lo, mid, hi) = (at(tau - h), at(tau), at(tau + h));
            for k in 0..4 {
                for j in 0..MAX_DOF {
                    let fd = (hi.derivs[k][j] - lo.derivs[k][j]) / (2.0 * h);
                    let scale = 1.0 + mid.derivs[k + 1][j].abs() + (w / t_r).powi(k as i32 + 1);
                    prop_assert!((fd - mid.derivs[k + 1][j]).abs() <= 1e-5 * scale,
                        "derivative {} of joint {j} at τ = {tau}: difference {fd}, warp {}", k + 1, mid.derivs[k + 1][j]);
                }
            }
        }
    }

    #[test]
    fn the_warp_starts_at_rest_and_joins_the_reference_delayed_by_half_the_ramp() {
        let warp = Resume::new(0.5);
        let r = sine(1.0, 2.0, 0.3);
        let start = warp.warp(0.0, &r);
        assert_eq!(start.derivs[0], r.derivs[0]);
        for k in 1..5 {
            assert!(start.derivs[k].iter().all(|x| *x == 0.0), "derivative {k} at τ = 0: {:?}", start.derivs[k]);
        }
        assert_eq!(warp.warp(0.5, &r), r, "after the ramp the reference is unchanged");
        assert_eq!(warp.elapsed(0.5), 0.25);
        assert_eq!(warp.elapsed(1.5), 1.25);
        assert!(Resume::needed(&r, 1) && !Resume::needed(&Sample::zero(), MAX_DOF));
        let mut rest = Sample::zero();
        rest.derivs[3][0] = 60.0;
        assert!(!Resume::needed(&rest, 1), "a quintic's start (jerk only) is at rest");
    }
}
