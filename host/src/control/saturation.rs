//! Torque saturation at the module limits (Tab. 2.2 `torque_max`), applied by every controller.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use crate::model::{Model, MAX_DOF};

/// Torque saturation at the module limits: |u_i| ≤ `torque_max` of joint i.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Saturation {
    n: usize,
    max: [f64; MAX_DOF],
}

impl Saturation {
    /// The limits `model.links[i].limits.torque_max`; a limit that is not > 0 (unset, as in the
    /// hand-written example models of [`crate::dynamics::examples`]) means no limit.
    pub fn from_model(model: &Model) -> Self {
        let mut max = [f64::INFINITY; MAX_DOF];
        for (m, l) in max.iter_mut().zip(&model.links) {
            if l.limits.torque_max > 0.0 {
                *m = l.limits.torque_max;
            }
        }
        Saturation { n: model.dof(), max }
    }
    /// No limit on any joint.
    pub fn none(n: usize) -> Self {
        Saturation { n, max: [f64::INFINITY; MAX_DOF] }
    }
    /// The limits, N·m (N).
    pub fn limits(&self) -> &[f64] {
        &self.max[..self.n]
    }
    /// Clamps `tau[i]` into ±limit; sets `hit[i]` and returns how many joints were clamped.
    pub fn apply(&self, tau: &mut [f64], hit: &mut [bool; MAX_DOF]) -> usize {
        let mut k = 0;
        for i in 0..self.n {
            let m = self.max[i];
            hit[i] = tau[i] > m || tau[i] < -m;
            if hit[i] {
                tau[i] = tau[i].clamp(-m, m);
                k += 1;
            }
        }
        k
    }
}
