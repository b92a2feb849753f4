//! The decentralized PID baseline of thesis §2.6.4 (one independent loop per axis).

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::{JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::model::{Model, MAX_DOF};
use crate::scalar::sign0;

/// Design of [`DecentralizedPid`]: every axis gets the same closed-loop ω_n, ζ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidDesign {
    /// Natural frequency of each axis, rad/s. Default 50 (the Fig. 2.17 comparison).
    pub omega_n: f64,
    /// Damping ratio. Default 0.65.
    pub zeta: f64,
    /// Integral pole as a fraction of ω_n: k_I = `integral_ratio`·ω_n³. Default 0.1.
    pub integral_ratio: f64,
}

impl Default for PidDesign {
    fn default() -> Self {
        PidDesign { omega_n: 50.0, zeta: 0.65, integral_ratio: 0.1 }
    }
}

/// The decentralized baseline of §2.6.4: one PID with feedforward per axis, designed from that
/// axis's actuator data only — J_i = σ_r,i² I_m,i, β_v,i, β_c,i — as in Siciliano et al. §8.3.1;
/// the links' inertia, gravity and the couplings are left as disturbances.
///
/// Axis model J_i q̈_i + β_v,i q̇_i + β_c,i sign(q̇_i) = u_i − d_i, law
/// u_i = J_i q̈_d + β_v q̇_d + β_c sign(q̇_d) + J_i (ω_n² e + 2ζω_n ė + k_I ∫e) with
/// k_I = `integral_ratio`·ω_n³ (s³ + 2ζω_n s² + ω_n² s + k_I is Hurwitz for k_I < 2ζω_n³). It
/// gives the designed ω_n, ζ only for the actuator alone: with a link inertia m_i ≫ J_i hanging on
/// the axis the loop is effectively slower and less damped by J_i/(J_i + m_i), so its tracking
/// degrades as the assembly grows (Fig. 2.17).
#[derive(Clone, Debug)]
pub struct DecentralizedPid {
    n: usize,
    sat: Saturation,
    j: [f64; MAX_DOF],
    bv: [f64; MAX_DOF],
    bc: [f64; MAX_DOF],
    kp: f64,
    kd: f64,
    ki: f64,
    int_e: [f64; MAX_DOF],
    hit: [bool; MAX_DOF],
}

impl DecentralizedPid {
    /// From each joint's drive data in `model` (σ_r, I_m, β_v, β_c) and its torque limit.
    pub fn new(model: &Model, design: PidDesign) -> Self {
        let mut j = [0.0; MAX_DOF];
        let mut bv = [0.0; MAX_DOF];
        let mut bc = [0.0; MAX_DOF];
        for (i, l) in model.links.iter().enumerate() {
            j[i] = l.drive.gear_ratio * l.drive.gear_ratio * l.drive.rotor_inertia;
            bv[i] = l.drive.viscous;
            bc[i] = l.drive.coulomb;
        }
        let w = design.omega_n;
        DecentralizedPid {
            n: model.dof(),
            sat: Saturation::from_model(model),
            j,
            bv,
            bc,
            kp: w * w,
            kd: 2.0 * design.zeta * w,
            ki: design.integral_ratio * w * w * w,
            int_e: [0.0; MAX_DOF],
            hit: [false; MAX_DOF],
        }
    }
    /// The actuator inertias J_i = σ_r² I_m the design uses, kg·m² (kg).
    pub fn actuator_inertia(&self) -> &[f64] {
        &self.j[..self.n]
    }
}

impl JointController for DecentralizedPid {
    fn dof(&self) -> usize {
        self.n
    }
    fn gains_text(&self) -> String {
        format!(
            "decentralized PID (§2.6.4): K_P = {:.1} s⁻², K_D = {:.2} s⁻¹, K_I = {:.1} s⁻³ per axis, times each axis's J = {} kg·m²",
            self.kp,
            self.kd,
            self.ki,
            super::fmt_axes(&self.j, self.n)
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        let mut de = [0.0; MAX_DOF];
        for i in 0..self.n {
            let e = s.derivs[0][i] - q[i];
            let ed = s.derivs[1][i] - qd[i];
            de[i] = e * dt;
            self.int_e[i] += de[i];
            let ff = self.j[i] * s.derivs[2][i] + self.bv[i] * s.derivs[1][i] + self.bc[i] * sign0(s.derivs[1][i]);
            tau[i] = ff + self.j[i] * (self.kp * e + self.kd * ed + self.ki * self.int_e[i]);
        }
        let k = self.sat.apply(tau, &mut self.hit);
        for i in 0..self.n {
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
