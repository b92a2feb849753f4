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

/// A deliberate tracking error at the start of the run (`modrob run --initial-error`, thesis
/// §3.6's IC₂): the approach move goes to q_d(0) + offset instead of q_d(0), so that tracking
/// starts from q(0) − q_d(0) = offset with q̇(0) = 0 (= q̇_d(0) when the reference starts at
/// rest).
#[derive(Clone, Debug, PartialEq)]
pub enum InitialError {
    /// `scale` × IC₂: offset 2ε(1, −1, 1, −1, …) with ε of the `[ia_pb]` gains (1e-2 rad by
    /// default), one entry per joint (rad / m).
    Ic2 { scale: f64 },
    /// One offset per joint, rad (m for a prismatic joint).
    Offsets(Vec<f64>),
}

impl InitialError {
    /// Parses `ic2`, `ic2:SCALE` or comma-separated offsets `RAD,RAD,…`; the error names what is
    /// wrong (non-finite values, a missing number).
    pub fn parse(text: &str) -> Result<InitialError, String> {
        let t = text.trim();
        if let Some(rest) = t.strip_prefix("ic2") {
            let scale = match rest.strip_prefix(':') {
                None if rest.is_empty() => 1.0,
                Some(s) => {
                    s.trim().parse::<f64>().map_err(|_| format!("the scale {s:?} after ic2: is not a number"))?
                }
                None => return Err("expected ic2, ic2:SCALE or RAD,RAD,…".into()),
            };
            if !scale.is_finite() {
                return Err(format!("the scale {scale} after ic2: is not finite"));
            }
            return Ok(InitialError::Ic2 { scale });
        }
        let mut v = Vec::new();
        for (j, s) in t.split(',').enumerate() {
            let x: f64 = s.trim().parse().map_err(|_| {
                format!("joint {}: {s:?} is not a number (expected ic2, ic2:SCALE or RAD,RAD,…)", j + 1)
            })?;
            if !x.is_finite() {
                return Err(format!("joint {}: {x} is not finite", j + 1));
            }
            v.push(x);
        }
        Ok(InitialError::Offsets(v))
    }

    /// The offsets for `model` (rad / m per joint), with IC₂'s ε = `epsilon`; checks the count
    /// and that q_d(0) + offset (`start` = q_d(0)) lies within each joint's position limits.
    pub(super) fn resolve(
        &self,
        model: &Model,
        epsilon: f64,
        start: &[f64; MAX_DOF],
    ) -> Result<[f64; MAX_DOF], String> {
        let n = model.dof();
        let mut out = [0.0; MAX_DOF];
        match self {
            InitialError::Ic2 { scale } => {
                for (j, o) in out.iter_mut().enumerate().take(n) {
                    *o = scale * 2.0 * epsilon * if j % 2 == 0 { 1.0 } else { -1.0 };
                }
            }
            InitialError::Offsets(v) => {
                if v.len() != n {
                    return Err(format!("{} value(s) given, the assembly has {n} joint(s)", v.len()));
                }
                out[..n].copy_from_slice(v);
            }
        }
        for j in 0..n {
            let l = &model.links[j].limits;
            let q = start[j] + out[j];
            if !(l.position_min..=l.position_max).contains(&q) {
                return Err(format!(
                    "joint {}: q_d(0) + {} = {q:.4} is outside its position limits [{}, {}]",
                    j + 1,
                    out[j],
                    l.position_min,
                    l.position_max
                ));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn initial_error_parses_ic2_and_offsets_and_names_bad_values() {
        assert_eq!(InitialError::parse("ic2"), Ok(InitialError::Ic2 { scale: 1.0 }));
        assert_eq!(InitialError::parse("ic2:10"), Ok(InitialError::Ic2 { scale: 10.0 }));
        assert_eq!(InitialError::parse("0.1, -0.2"), Ok(InitialError::Offsets(vec![0.1, -0.2])));
        for (bad, says) in [
            ("ic2:x", "scale"),
            ("ic2x", "expected"),
            ("0.1,nan", "joint 2"),
            ("0.1,,0", "joint 2"),
            ("inf", "joint 1"),
        ] {
            let e = InitialError::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn ic2_alternates_two_epsilon_and_limits_are_checked() {
        let m =
            crate::model::synthesis::synthesize(&crate::model::catalog::load_assembly("lwa4p", None).unwrap().modules)
                .unwrap()
                .model;
        let start = [0.0; MAX_DOF];
        let o = InitialError::Ic2 { scale: 1.0 }.resolve(&m, 1e-2, &start).unwrap();
        assert_eq!(&o[..6], &[0.02, -0.02, 0.02, -0.02, 0.02, -0.02]);
        let e = InitialError::Offsets(vec![0.0; 5]).resolve(&m, 1e-2, &start).unwrap_err();
        assert!(e.contains("5 value(s)") && e.contains("6 joint(s)"), "{e}");
        let mut v = vec![0.0; 6];
        v[2] = 100.0;
        let e = InitialError::Offsets(v).resolve(&m, 1e-2, &start).unwrap_err();
        assert!(e.starts_with("joint 3:") && e.contains("position limits"), "{e}");
    }
}
