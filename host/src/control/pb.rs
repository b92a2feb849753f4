//! Passivity-based control, thesis eqs. 2.32–2.35, and the core it shares with the adaptive variant.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::{controller_model, pb_axis_weight, CoulombSign, FrictionGuess, JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::dynamics::{nea_star, DynModel};
use crate::model::{Model, MAX_DOF};
use crate::scalar::sign0;

/// Gains of the passivity-based controllers: diagonal K_r, Λ, K_I (entries 0..N meaningful).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PbGains {
    /// K_r of q̇_a = q̇_d + K_r e, s⁻¹.
    pub kr: [f64; MAX_DOF],
    /// Λ of the Λ r term, N·m·s/rad (N·s/m).
    pub lambda: [f64; MAX_DOF],
    /// K_I of the optional K_I ∫r term, N·m/rad. Default 0.
    pub ki: [f64; MAX_DOF],
}

impl PbGains {
    /// §2.6.4 defaults for N joints: K_r = Λ = 42·diag(w_i) with w_i = [`pb_axis_weight`], K_I = 0.
    pub fn default_for(n: usize) -> Self {
        Self::scaled(n, 42.0, true)
    }
    /// K_r = Λ = `k`·diag(w_i) (`weighted`: w_i of [`pb_axis_weight`], else all 1), K_I = 0; e.g.
    /// `scaled(n, 30.0, false)` is the "roughly tuned" K_r = Λ = 30 I of Fig. 2.16.
    pub fn scaled(n: usize, k: f64, weighted: bool) -> Self {
        let mut g = PbGains { kr: [0.0; MAX_DOF], lambda: [0.0; MAX_DOF], ki: [0.0; MAX_DOF] };
        for i in 0..n.min(MAX_DOF) {
            let w = if weighted { pb_axis_weight(i, n) } else { 1.0 };
            g.kr[i] = k * w;
            g.lambda[i] = k * w;
        }
        g
    }
}

/// The shared passivity-based core: q̇_a, q̈_a, r, NEA*, Λ r, K_I ∫r.
#[derive(Clone, Debug)]
pub(super) struct PbCore {
    pub(super) dm: DynModel,
    pub(super) bc: [f64; MAX_DOF],
    pub(super) sign: CoulombSign,
    pub(super) sat: Saturation,
    pub(super) g: PbGains,
    pub(super) int_r: [f64; MAX_DOF],
    pub(super) qd_a: [f64; MAX_DOF],
    pub(super) qdd_a: [f64; MAX_DOF],
    pub(super) r: [f64; MAX_DOF],
    pub(super) dr: [f64; MAX_DOF],
    pub(super) hit: [bool; MAX_DOF],
}

impl PbCore {
    /// K_r, Λ and K_I per joint, for [`JointController::gains_text`].
    pub(super) fn gains_text(&self, law: &str) -> String {
        let n = self.dm.dof();
        let mut s = format!(
            "{law}: K_r = {} s⁻¹, Λ = {} N·m·s/rad",
            super::fmt_axes(&self.g.kr, n),
            super::fmt_axes(&self.g.lambda, n)
        );
        if self.g.ki[..n].iter().any(|k| *k != 0.0) {
            s += &format!(", K_I = {} N·m/rad", super::fmt_axes(&self.g.ki, n));
        }
        s
    }
    pub(super) fn new(dm: DynModel, bc: [f64; MAX_DOF], sat: Saturation, g: PbGains) -> Self {
        PbCore {
            dm,
            bc,
            sign: CoulombSign::default(),
            sat,
            g,
            int_r: [0.0; MAX_DOF],
            qd_a: [0.0; MAX_DOF],
            qdd_a: [0.0; MAX_DOF],
            r: [0.0; MAX_DOF],
            dr: [0.0; MAX_DOF],
            hit: [false; MAX_DOF],
        }
    }

    /// The velocity whose sign the Coulomb terms use.
    #[inline]
    pub(super) fn sign_of(&self, i: usize, qd: &[f64]) -> f64 {
        sign0(self.sign.pick(self.qd_a[i], qd[i]))
    }

    /// u = NEA*(q, q̇, q̇_a, q̈_a) + β_c sign + Λ r + K_I ∫r (before saturation).
    pub(super) fn torque(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) {
        let n = self.dm.dof();
        for i in 0..n {
            let e = s.derivs[0][i] - q[i];
            let ed = s.derivs[1][i] - qd[i];
            self.qd_a[i] = s.derivs[1][i] + self.g.kr[i] * e;
            self.qdd_a[i] = s.derivs[2][i] + self.g.kr[i] * ed;
            self.r[i] = ed + self.g.kr[i] * e;
            self.dr[i] = self.r[i] * dt;
            self.int_r[i] += self.dr[i];
        }
        nea_star(&self.dm, &q[..n], &qd[..n], &self.qd_a[..n], &self.qdd_a[..n], &mut tau[..n]);
        for i in 0..n {
            tau[i] += self.bc[i] * self.sign_of(i, qd) + self.g.lambda[i] * self.r[i] + self.g.ki[i] * self.int_r[i];
        }
    }

    pub(super) fn saturate(&mut self, tau: &mut [f64]) -> usize {
        let k = self.sat.apply(tau, &mut self.hit);
        for i in 0..self.dm.dof() {
            if self.hit[i] {
                self.int_r[i] -= self.dr[i];
            }
        }
        k
    }
}

/// Passivity-based tracking control, eq. 2.35: u = NEA*(q, q̇, q̇_a, q̈_a) + Λ r (+ K_I ∫r dt).
///
/// NEA* ([`nea_star`]) gives M q̈_a + C(q, q̇) q̇_a + f(q̇) + g + J q̈_a (rotor inertia J of the
/// drives included); f is the model's friction per the [`FrictionGuess`].
#[derive(Clone, Debug)]
pub struct PassivityBased {
    core: PbCore,
}

impl PassivityBased {
    /// From the synthesized model with friction per `guess`, saturation at its limits.
    pub fn new(model: &Model, gains: PbGains, guess: FrictionGuess) -> Self {
        let (dm, bc) = controller_model(model, guess);
        Self::with_model(dm, bc, Saturation::from_model(model), gains)
    }
    /// From a compiled model (whose own Coulomb terms should be zero), the Coulomb coefficients
    /// the controller adds per [`CoulombSign`], and the saturation.
    pub fn with_model(dm: DynModel, coulomb: [f64; MAX_DOF], sat: Saturation, gains: PbGains) -> Self {
        PassivityBased { core: PbCore::new(dm, coulomb, sat, gains) }
    }
    /// Where the Coulomb sign is evaluated (default [`CoulombSign::Reference`]).
    pub fn with_coulomb_sign(mut self, sign: CoulombSign) -> Self {
        self.core.sign = sign;
        self
    }
    /// r = ė + K_r e of the last step.
    pub fn r(&self) -> &[f64] {
        &self.core.r[..self.core.dm.dof()]
    }
}

impl JointController for PassivityBased {
    fn dof(&self) -> usize {
        self.core.dm.dof()
    }
    fn gains_text(&self) -> String {
        self.core.gains_text("PB (eq. 2.35)")
    }
    fn step(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        self.core.torque(q, qd, s, dt, tau);
        self.core.saturate(tau)
    }
    fn reset(&mut self) {
        self.core.int_r = [0.0; MAX_DOF];
    }
}
