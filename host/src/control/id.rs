//! Inverse-dynamics control, thesis eqs. 2.29–2.31.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::{controller_model, CoulombSign, FrictionGuess, JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::dynamics::{nea, DynModel};
use crate::model::{Model, MAX_DOF};

/// Gains of [`InverseDynamics`]: the error dynamics ë + K_D ė + K_P e (+ K_I ∫e) = 0 of eq. 2.30.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdGains {
    /// Natural frequency ω_n of every axis, rad/s. Default 35 (§2.6.4).
    pub omega_n: f64,
    /// Damping ratio ζ. Default 0.65 (§2.6.4).
    pub zeta: f64,
    /// Integral gain K_I (same for every axis), s⁻³. Default 0 (no integral action).
    pub ki: f64,
}

impl Default for IdGains {
    fn default() -> Self {
        IdGains { omega_n: 35.0, zeta: 0.65, ki: 0.0 }
    }
}

/// Inverse-dynamics control, eq. 2.31: u = NEA(q, q̇, y) with y of eq. 2.29,
/// y = q̈_d + K_D ė + K_P e (+ K_I ∫e dt).
///
/// K_P = ω_n² I and K_D = 2ζω_n I. The thesis prints K_P = ω_n I, which contradicts the natural
/// frequency of eq. 2.30 (the characteristic polynomial s² + K_D s + K_P has natural frequency
/// √K_P); this implementation uses ω_n² so that ω_n really is the natural frequency.
#[derive(Clone, Debug)]
pub struct InverseDynamics {
    dm: DynModel,
    bc: [f64; MAX_DOF],
    sign: CoulombSign,
    sat: Saturation,
    kp: f64,
    kd: f64,
    ki: f64,
    pub(super) int_e: [f64; MAX_DOF],
    y: [f64; MAX_DOF],
    hit: [bool; MAX_DOF],
}

impl InverseDynamics {
    /// From the synthesized model (friction as in the module data), saturation at its limits.
    pub fn new(model: &Model, gains: IdGains) -> Self {
        let (dm, bc) = controller_model(model, FrictionGuess::Nominal);
        Self::with_model(dm, bc, Saturation::from_model(model), gains)
    }
    /// From a compiled model (whose own Coulomb terms should be zero), the Coulomb coefficients
    /// the controller adds per [`CoulombSign`], and the saturation.
    pub fn with_model(dm: DynModel, coulomb: [f64; MAX_DOF], sat: Saturation, gains: IdGains) -> Self {
        InverseDynamics {
            dm,
            bc: coulomb,
            sign: CoulombSign::default(),
            sat,
            kp: gains.omega_n * gains.omega_n,
            kd: 2.0 * gains.zeta * gains.omega_n,
            ki: gains.ki,
            int_e: [0.0; MAX_DOF],
            y: [0.0; MAX_DOF],
            hit: [false; MAX_DOF],
        }
    }
    /// (K_P, K_D, K_I) per axis.
    pub fn gains(&self) -> (f64, f64, f64) {
        (self.kp, self.kd, self.ki)
    }
    /// Where the Coulomb sign is evaluated (default [`CoulombSign::Reference`]).
    pub fn with_coulomb_sign(mut self, sign: CoulombSign) -> Self {
        self.sign = sign;
        self
    }
}

impl JointController for InverseDynamics {
    fn dof(&self) -> usize {
        self.dm.dof()
    }
    fn gains_text(&self) -> String {
        let wn = self.kp.sqrt();
        format!(
            "ID (eq. 2.31): K_P = {:.1} s⁻², K_D = {:.2} s⁻¹, K_I = {} s⁻³ on every joint (ω_n = {wn:.1} rad/s, ζ = {:.2})",
            self.kp,
            self.kd,
            self.ki,
            if wn > 0.0 { self.kd / (2.0 * wn) } else { 0.0 }
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], r: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        let n = self.dm.dof();
        let mut de = [0.0; MAX_DOF];
        for i in 0..n {
            let e = r.derivs[0][i] - q[i];
            let ed = r.derivs[1][i] - qd[i];
            de[i] = e * dt;
            self.int_e[i] += de[i];
            self.y[i] = r.derivs[2][i] + self.kd * ed + self.kp * e + self.ki * self.int_e[i];
        }
        nea(&self.dm, &q[..n], &qd[..n], &self.y[..n], &mut tau[..n]);
        super::add_coulomb(&mut tau[..n], &self.bc[..n], self.sign, &r.derivs[1][..n], &qd[..n]);
        let k = self.sat.apply(tau, &mut self.hit);
        for i in 0..n {
            if self.hit[i] {
                self.int_e[i] -= de[i];
            }
        }
        k
    }
    fn reset(&mut self) {
        self.int_e = [0.0; MAX_DOF];
    }
}
