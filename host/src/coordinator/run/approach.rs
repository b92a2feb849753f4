//! The approach move (phase 3 of a run): when the measured pose is away from the reference start,
//! a quintic rest-to-rest joint move brings the arm there before tracking begins. Not counted in
//! the tracking metrics.

use crate::control::trajectory::{Blend, Sample};
use crate::model::{Model, MAX_DOF};

/// Quintic rest-to-rest joint move from `a` to `b` over `t_f` s.
pub(super) struct Approach {
    a: [f64; MAX_DOF],
    b: [f64; MAX_DOF],
    /// Duration, s.
    pub(super) t_f: f64,
}

impl Approach {
    /// The move from the measured `q` (N entries) to the reference start `start`, or `None` when
    /// the farthest joint is within 1 mrad (1 mm). Its duration makes the quintic's peak speed
    /// 1.875 Δ/t_f at most `speed` and half each joint's velocity limit, and is at least 0.5 s.
    pub(super) fn plan(model: &Model, q: &[f64], start: &[f64; MAX_DOF], speed: f64) -> Option<Approach> {
        let n = q.len();
        let mut a = [0.0; MAX_DOF];
        a[..n].copy_from_slice(q);
        let dist = (0..n).map(|j| (start[j] - a[j]).abs()).fold(0.0, f64::max);
        let t_f = (0..n)
            .map(|j| 1.875 * (start[j] - a[j]).abs() / speed.min(0.5 * model.links[j].limits.velocity_max))
            .fold(0.5, f64::max);
        (dist > 1e-3).then_some(Approach { a, b: *start, t_f })
    }

    /// The joint reference at time `t` s after the move began.
    pub(super) fn sample(&self, t: f64) -> Sample {
        let tau = (t / self.t_f).clamp(0.0, 1.0);
        let b = Blend::Quintic.eval(tau);
        let (s, sd, sdd) = (b[0], b[1] / self.t_f, b[2] / (self.t_f * self.t_f));
        let mut out = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        for j in 0..MAX_DOF {
            let d = self.b[j] - self.a[j];
            out.derivs[0][j] = self.a[j] + d * s;
            out.derivs[1][j] = d * sd;
            out.derivs[2][j] = d * sdd;
        }
        out
    }
}
