//! Passivity-based control with adaptive friction compensation, thesis eqs. 2.37–2.39.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::pb::{PbCore, PbGains};
use super::{zero_friction, CoulombSign, FrictionGuess, JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::dynamics::DynModel;
use crate::model::{Model, MAX_DOF};

/// Passivity-based control with adaptive friction compensation, eqs. 2.37–2.38:
/// u = NEA*₀(q, q̇, q̇_a, q̈_a) + f̂(q̇) + Λ r (+ K_I ∫r), where NEA*₀ is NEA* without friction and
/// f̂_i = β̂_v,i q̇_i + β̂_c,i sign(q̇_i) (sign(0) = 0).
///
/// Adaptive law (below eq. 2.39): β̂̇ = K_Δβ⁻¹ Yᵀ(q̇) r, i.e. per joint
/// β̂̇_v,i = q̇_i r_i / k_v,i and β̂̇_c,i = sign(q̇_i) r_i / k_c,i, integrated in the loop (explicit
/// Euler, one step per control cycle, with the r of that cycle; the sign in Y and f̂ per
/// [`CoulombSign`]). With e = q_d − q the closed loop
/// is M ṙ + C r + Λ r = f − f̂ = −Y Δ_β (the thesis's eq. 2.39 has the opposite sign on the right,
/// which would need e = q − q_d; the adaptive law as printed is the one that makes
/// V = ½ rᵀM r + ½ Δ_βᵀ K_Δβ Δ_β non-increasing with e = q_d − q, so it is kept). The estimates
/// are projected onto β̂ ≥ 0 (physical friction is never negative; projection keeps V̇ ≤ 0).
#[derive(Clone, Debug)]
pub struct PassivityBasedAfc {
    core: PbCore,
    /// K_Δβ diagonal: (viscous, Coulomb) per joint.
    k_beta: [[f64; 2]; MAX_DOF],
    beta0: [[f64; 2]; MAX_DOF],
    beta: [[f64; 2]; MAX_DOF],
}

impl PassivityBasedAfc {
    /// From the synthesized model; β̂(0) per `guess` (module data or zero); K_Δβ = I.
    pub fn new(model: &Model, gains: PbGains, guess: FrictionGuess) -> Self {
        let nominal = DynModel::new(model);
        let mut beta0 = [[0.0; 2]; MAX_DOF];
        if guess == FrictionGuess::Nominal {
            for (b, l) in beta0.iter_mut().zip(nominal.links()) {
                *b = [l.viscous, l.coulomb];
            }
        }
        let mut dm = nominal;
        zero_friction(&mut dm);
        PassivityBasedAfc {
            core: PbCore::new(dm, [0.0; MAX_DOF], Saturation::from_model(model), gains),
            k_beta: [[1.0; 2]; MAX_DOF],
            beta0,
            beta: beta0,
        }
    }
    /// Where the Coulomb sign of f̂ and of the regressor Y is evaluated (default
    /// [`CoulombSign::Reference`]: sign(q̇_a); `Measured` is eq. 2.38 literally).
    pub fn with_coulomb_sign(mut self, sign: CoulombSign) -> Self {
        self.core.sign = sign;
        self
    }
    /// Sets K_Δβ = diag(k_v, k_c) on every joint (default 1, 1). Smaller adapts faster.
    pub fn with_k_beta(mut self, k_v: f64, k_c: f64) -> Self {
        self.k_beta = [[k_v, k_c]; MAX_DOF];
        self
    }
    /// The current estimates (β̂_v,i, β̂_c,i).
    pub fn beta(&self) -> &[[f64; 2]] {
        &self.beta[..self.core.dm.dof()]
    }
}

impl JointController for PassivityBasedAfc {
    fn dof(&self) -> usize {
        self.core.dm.dof()
    }
    fn gains_text(&self) -> String {
        let n = self.core.dm.dof();
        let kv: Vec<f64> = self.k_beta[..n].iter().map(|k| k[0]).collect();
        let kc: Vec<f64> = self.k_beta[..n].iter().map(|k| k[1]).collect();
        format!(
            "{}, K_Δβ = diag(viscous {}, Coulomb {})",
            self.core.gains_text("PBAFC (eqs. 2.37–2.39)"),
            super::fmt_axes(&kv, n),
            super::fmt_axes(&kc, n)
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        let n = self.core.dm.dof();
        self.core.torque(q, qd, s, dt, tau);
        let mut sg = [0.0; MAX_DOF];
        for i in 0..n {
            sg[i] = self.core.sign_of(i, qd);
            tau[i] += self.beta[i][0] * qd[i] + self.beta[i][1] * sg[i];
        }
        let k = self.core.saturate(tau);
        for i in 0..n {
            let r = self.core.r[i];
            self.beta[i][0] = (self.beta[i][0] + dt * qd[i] * r / self.k_beta[i][0]).max(0.0);
            self.beta[i][1] = (self.beta[i][1] + dt * sg[i] * r / self.k_beta[i][1]).max(0.0);
        }
        k
    }
    fn reset(&mut self) {
        self.core.int_r = [0.0; MAX_DOF];
        self.beta = self.beta0;
    }
}
