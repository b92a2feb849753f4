//! Joint-space tracking controllers of thesis §2.5.1 and the decentralized baseline of §2.6.4.
//!
//! Every controller is built once from a synthesized [`Model`] (construction may allocate) and then
//! driven by [`JointController::step`], which allocates nothing: all state lives in fixed arrays of
//! [`MAX_DOF`]. A step reads the measured `q`, `q̇` and the reference [`Sample`] (q_d, q̇_d, q̈_d),
//! writes one drive torque per joint (link side, N·m or N) into the caller's buffer, saturated at
//! the module limits `LinkDynamics::limits.torque_max` ([`Saturation`]), and returns how many joints
//! were saturated. Error convention throughout: **e = q_d − q**.
//!
//! | type | thesis | law |
//! |---|---|---|
//! | [`InverseDynamics`] | eqs. 2.29–2.31 | u = NEA(q, q̇, y), y = q̈_d + K_D ė + K_P e (+ K_I ∫e) |
//! | [`PassivityBased`] | eqs. 2.32–2.35 | u = NEA*(q, q̇, q̇_a, q̈_a) + Λ r (+ K_I ∫r) |
//! | [`PassivityBasedAfc`] | eqs. 2.37–2.39 | PB with f̂ = β̂_v q̇ + β̂_c sign q̇, β̂̇ = K_Δβ⁻¹ Yᵀ r |
//! | [`DecentralizedPid`] | §2.6.4 | per axis: J_i q̈_d + f_i(q̇_d) + J_i (ω² e + 2ζω ė + k_I ∫e) |
//!
//! with q̇_a = q̇_d + K_r e, q̈_a = q̈_d + K_r ė and r = q̇_a − q̇ = ė + K_r e.
//!
//! Integral terms use conditional integration (anti-windup): a joint whose output saturated in a
//! step does not integrate in that step.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

pub mod clik;
pub mod trajectory;

use crate::control::trajectory::Sample;
use crate::dynamics::{nea, nea_star, DynModel, LinkParams};
use crate::model::{Model, MAX_DOF};

/// A joint-space tracking controller: one call per control cycle, no allocation.
pub trait JointController {
    /// Number of joints N.
    fn dof(&self) -> usize;
    /// One control cycle of period `dt` (s): measured `q`, `qd` (≥ N entries), the reference, and
    /// `tau` (≥ N entries) receiving the saturated drive torques. Returns the number of joints
    /// whose command hit the torque limit.
    fn step(&mut self, q: &[f64], qd: &[f64], reference: &Sample, dt: f64, tau: &mut [f64]) -> usize;
    /// Clears the integrators and any adapted estimate back to its initial value.
    fn reset(&mut self);
}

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

/// What the controller's friction model starts from (the CLI's `--friction-guess`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FrictionGuess {
    /// The module data's β_v, β_c.
    #[default]
    Nominal,
    /// β_v = β_c = 0 (a surely wrong guess, as in thesis Fig. 2.16).
    Zero,
}

/// Which velocity the Coulomb term β_c sign(·) of the model-based laws is evaluated at.
///
/// The thesis writes f(q̇), the measured velocity. Sampled at 1 kHz, sign(q̇) switches ±β_c on
/// noise-level velocities around every reversal, while a real (or emulated: `β_c tanh(q̇/ε)`)
/// Coulomb force passes through zero smoothly there; with the LWA-4P's β_c ≈ 7 N·m that mismatch
/// alone costs ID ≈ 8e-3 rad (measured on the emulator, friction band ε = 1e-3 rad/s; 1e-5 rad
/// without friction). Evaluating the sign at the reference velocity q̇_d (ID, PID) or q̇_a (PB,
/// PBAFC) removes the switching on measurement: the default.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CoulombSign {
    /// sign(q̇_d) for ID, sign(q̇_a) for PB/PBAFC.
    #[default]
    Reference,
    /// sign(q̇), literally as in eqs. 2.31, 2.35, 2.38.
    Measured,
}

/// The dynamic model used by a controller: the synthesized model with the friction per `guess`,
/// its Coulomb terms taken out (the controllers add them per [`CoulombSign`]); returns also β_c.
fn controller_model(model: &Model, guess: FrictionGuess) -> (DynModel, [f64; MAX_DOF]) {
    let mut dm = DynModel::new(model);
    if guess == FrictionGuess::Zero {
        zero_friction(&mut dm);
    }
    let mut bc = [0.0; MAX_DOF];
    for i in 0..dm.dof() {
        bc[i] = dm.links()[i].coulomb;
        let p = LinkParams { coulomb: 0.0, ..dm.links()[i] };
        dm.set_link_params(i, p);
    }
    (dm, bc)
}

fn zero_friction(dm: &mut DynModel) {
    for i in 0..dm.dof() {
        let p = LinkParams { viscous: 0.0, coulomb: 0.0, ..dm.links()[i] };
        dm.set_link_params(i, p);
    }
}

/// The default PB weight of joint i of N: 1, except 0.5 on the last two joints when N ≥ 4.
///
/// §2.6.4 uses K_r = Λ = 42 diag(1, 1, 1, 1, 0.5, 0.5) on the 6-axis arm: the two distal (wrist)
/// axes carry the smallest inertias and get half the gain. The rule keeps that for any N ≥ 4 (the
/// last two joints are the wrist-like, lightest ones); arms with N ≤ 3 have no wrist and use 1.
pub fn pb_axis_weight(i: usize, n: usize) -> f64 {
    if n >= 4 && i + 2 >= n {
        0.5
    } else {
        1.0
    }
}

#[inline]
fn sign0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

// ---------------------------------------------------------------------------------------------
// Inverse dynamics
// ---------------------------------------------------------------------------------------------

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
    int_e: [f64; MAX_DOF],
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
        for i in 0..n {
            let v = match self.sign {
                CoulombSign::Reference => r.derivs[1][i],
                CoulombSign::Measured => qd[i],
            };
            tau[i] += self.bc[i] * sign0(v);
        }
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

// ---------------------------------------------------------------------------------------------
// Passivity-based
// ---------------------------------------------------------------------------------------------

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
struct PbCore {
    dm: DynModel,
    bc: [f64; MAX_DOF],
    sign: CoulombSign,
    sat: Saturation,
    g: PbGains,
    int_r: [f64; MAX_DOF],
    qd_a: [f64; MAX_DOF],
    qdd_a: [f64; MAX_DOF],
    r: [f64; MAX_DOF],
    dr: [f64; MAX_DOF],
    hit: [bool; MAX_DOF],
}

impl PbCore {
    fn new(dm: DynModel, bc: [f64; MAX_DOF], sat: Saturation, g: PbGains) -> Self {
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
    fn sign_of(&self, i: usize, qd: &[f64]) -> f64 {
        match self.sign {
            CoulombSign::Reference => sign0(self.qd_a[i]),
            CoulombSign::Measured => sign0(qd[i]),
        }
    }

    /// u = NEA*(q, q̇, q̇_a, q̈_a) + β_c sign + Λ r + K_I ∫r (before saturation).
    fn torque(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) {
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

    fn saturate(&mut self, tau: &mut [f64]) -> usize {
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
    fn step(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        self.core.torque(q, qd, s, dt, tau);
        self.core.saturate(tau)
    }
    fn reset(&mut self) {
        self.core.int_r = [0.0; MAX_DOF];
    }
}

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

// ---------------------------------------------------------------------------------------------
// Decentralized PID baseline
// ---------------------------------------------------------------------------------------------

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::trajectory::{table_b1, JointTrajectory};
    use crate::dynamics::{examples::planar2, forward_dynamics};

    fn rest(n: usize, q: &[f64]) -> Sample {
        let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        s.derivs[0][..n].copy_from_slice(q);
        s
    }

    /// Closed loop against the host model itself (plant = NEA forward dynamics, semi-implicit
    /// Euler at 10 kHz, control at 1 kHz ZOH); returns the largest ‖e‖ after 0.5 s.
    fn closed_loop(model: &Model, c: &mut dyn JointController, t_end: f64) -> f64 {
        let dm = DynModel::new(model);
        let n = dm.dof();
        let traj = table_b1().resized(n);
        let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        let mut tau = [0.0; MAX_DOF];
        let mut qdd = [0.0; MAX_DOF];
        let mut worst: f64 = 0.0;
        for k in 0..(t_end * 1000.0) as usize {
            let t = k as f64 * 1e-3;
            let s = traj.sample(t);
            c.step(&q, &qd, &s, 1e-3, &mut tau);
            let e: f64 = (0..n).map(|i| (s.derivs[0][i] - q[i]).powi(2)).sum::<f64>().sqrt();
            if t >= 0.5 {
                worst = worst.max(e);
            }
            for _ in 0..10 {
                forward_dynamics(&dm, &q[..n], &qd[..n], &tau[..n], &mut qdd[..n]).unwrap();
                for i in 0..n {
                    qd[i] += 1e-4 * qdd[i];
                    q[i] += 1e-4 * qd[i];
                }
            }
        }
        worst
    }

    /// Holds q_d = (0.3, −0.5) on planar2 under a constant unmodelled torque `d` on joint 1 for
    /// 4 s; returns |e| at the end.
    fn hold_against_disturbance(c: &mut dyn JointController, d: f64) -> f64 {
        let model = planar2();
        let dm = DynModel::new(&model);
        let s = rest(2, &[0.3, -0.5]);
        let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        q[..2].copy_from_slice(&[0.3, -0.5]);
        let (mut tau, mut qdd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        for _ in 0..4000 {
            c.step(&q, &qd, &s, 1e-3, &mut tau);
            tau[0] += d;
            for _ in 0..10 {
                forward_dynamics(&dm, &q[..2], &qd[..2], &tau[..2], &mut qdd[..2]).unwrap();
                for i in 0..2 {
                    qd[i] += 1e-4 * qdd[i];
                    q[i] += 1e-4 * qd[i];
                }
            }
        }
        ((0.3 - q[0]).powi(2) + (-0.5 - q[1]).powi(2)).sqrt()
    }

    #[test]
    fn integral_action_rejects_a_constant_disturbance() {
        let model = planar2();
        let id0 = hold_against_disturbance(&mut InverseDynamics::new(&model, IdGains::default()), 20.0);
        let id_i = hold_against_disturbance(
            &mut InverseDynamics::new(&model, IdGains { ki: 5000.0, ..IdGains::default() }),
            20.0,
        );
        let mut g = PbGains::default_for(2);
        let pb0 = hold_against_disturbance(&mut PassivityBased::new(&model, g, FrictionGuess::Nominal), 20.0);
        g.ki = [200.0; MAX_DOF];
        let pb_i = hold_against_disturbance(&mut PassivityBased::new(&model, g, FrictionGuess::Nominal), 20.0);
        eprintln!("20 N·m on joint 1 after 4 s: ID |e| {id0:.3e} → with K_I {id_i:.3e}; PB {pb0:.3e} → with K_I {pb_i:.3e} rad");
        assert!(id0 > 1e-3 && pb0 > 1e-3, "the disturbance shows without integral action");
        assert!(id_i < 0.01 * id0 && pb_i < 0.01 * pb0);
    }

    #[test]
    fn id_gains_use_omega_squared() {
        let c = InverseDynamics::new(&planar2(), IdGains::default());
        let (kp, kd, ki) = c.gains();
        assert!((kp - 35.0 * 35.0).abs() < 1e-12 && (kd - 2.0 * 0.65 * 35.0).abs() < 1e-12 && ki == 0.0);
    }

    #[test]
    fn pb_weights_generalize_the_six_axis_rule() {
        let w: Vec<f64> = (0..6).map(|i| pb_axis_weight(i, 6)).collect();
        assert_eq!(w, [1.0, 1.0, 1.0, 1.0, 0.5, 0.5]);
        assert_eq!((0..7).map(|i| pb_axis_weight(i, 7)).collect::<Vec<_>>(), [1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5]);
        assert_eq!((0..2).map(|i| pb_axis_weight(i, 2)).collect::<Vec<_>>(), [1.0, 1.0]);
        let g = PbGains::default_for(6);
        assert_eq!(g.kr[4], 21.0);
        assert_eq!(g.lambda[0], 42.0);
    }

    #[test]
    fn at_the_reference_model_based_laws_give_the_model_torque() {
        // With q = q_d, q̇ = q̇_d every feedback term vanishes: ID and PB both return NEA(q, q̇, q̈_d).
        let model = planar2();
        let dm = DynModel::new(&model);
        let mut s = rest(2, &[0.3, -0.7]);
        s.derivs[1][..2].copy_from_slice(&[0.4, -0.2]);
        s.derivs[2][..2].copy_from_slice(&[1.0, 2.0]);
        let mut want = [0.0; 2];
        nea(&dm, &s.derivs[0][..2], &s.derivs[1][..2], &s.derivs[2][..2], &mut want);
        let (q, qd) = (s.derivs[0], s.derivs[1]);
        let mut tau = [0.0; MAX_DOF];
        let mut id = InverseDynamics::new(&model, IdGains::default());
        id.step(&q, &qd, &s, 1e-3, &mut tau);
        assert!((tau[0] - want[0]).abs() < 1e-9 && (tau[1] - want[1]).abs() < 1e-9);
        let mut pb = PassivityBased::new(&model, PbGains::default_for(2), FrictionGuess::Nominal);
        pb.step(&q, &qd, &s, 1e-3, &mut tau);
        assert!((tau[0] - want[0]).abs() < 1e-9 && (tau[1] - want[1]).abs() < 1e-9);
        let mut afc = PassivityBasedAfc::new(&model, PbGains::default_for(2), FrictionGuess::Nominal);
        afc.step(&q, &qd, &s, 1e-3, &mut tau);
        assert!((tau[0] - want[0]).abs() < 1e-9 && (tau[1] - want[1]).abs() < 1e-9);
    }

    #[test]
    fn saturation_clamps_at_module_limits_and_stops_integration() {
        let mut model = planar2();
        model.links[0].limits.torque_max = 1.0;
        let mut id = InverseDynamics::new(&model, IdGains { ki: 100.0, ..IdGains::default() });
        let s = rest(2, &[1.0, 0.0]);
        let mut tau = [0.0; MAX_DOF];
        let hit = id.step(&[0.0; MAX_DOF], &[0.0; MAX_DOF], &s, 1e-3, &mut tau);
        assert_eq!(hit, 1);
        assert_eq!(tau[0], 1.0);
        assert_eq!(id.int_e[0], 0.0, "a saturated joint does not integrate");
        assert!(id.int_e[1] == 0.0);
    }

    #[test]
    fn afc_adapts_friction_in_the_direction_of_r() {
        // Joint lagging (r > 0) while moving forward: both estimates grow; moving backward with
        // r > 0: the Coulomb estimate shrinks (down to the projection at 0).
        let model = planar2();
        let mut c = PassivityBasedAfc::new(&model, PbGains::default_for(2), FrictionGuess::Zero);
        let mut s = rest(2, &[0.1, 0.0]);
        s.derivs[1][0] = 1.0;
        let mut tau = [0.0; MAX_DOF];
        let mut qd = [0.0; MAX_DOF];
        qd[0] = 0.5;
        c.step(&[0.0; MAX_DOF], &qd, &s, 1e-3, &mut tau);
        let b = c.beta()[0];
        // r = (1 − 0.5) + 42·0.1 = 4.7; β̂̇_v = 0.5·4.7, β̂̇_c = 4.7.
        assert!((b[0] - 1e-3 * 0.5 * 4.7).abs() < 1e-12 && (b[1] - 1e-3 * 4.7).abs() < 1e-12, "{b:?}");
        c.reset();
        assert_eq!(c.beta()[0], [0.0, 0.0]);
    }

    #[test]
    fn pid_design_uses_only_actuator_data() {
        let mut model = planar2();
        model.links[0].drive.gear_ratio = 100.0;
        model.links[0].drive.rotor_inertia = 2e-5;
        let a = DecentralizedPid::new(&model, PidDesign::default());
        model.links[0].mass *= 10.0;
        let b = DecentralizedPid::new(&model, PidDesign::default());
        assert!((a.actuator_inertia()[0] - 0.2).abs() < 1e-12);
        assert_eq!(a.actuator_inertia(), b.actuator_inertia());
    }

    #[test]
    fn model_based_controllers_track_b1_on_the_exact_model() {
        let model = planar2();
        let n = 2;
        let id = closed_loop(&model, &mut InverseDynamics::new(&model, IdGains::default()), 6.0);
        let pb =
            closed_loop(&model, &mut PassivityBased::new(&model, PbGains::default_for(n), FrictionGuess::Nominal), 6.0);
        let afc = closed_loop(
            &model,
            &mut PassivityBasedAfc::new(&model, PbGains::default_for(n), FrictionGuess::Nominal),
            6.0,
        );
        eprintln!("planar2 on its own model, b1 0–6 s: max ‖e‖ ID {id:.3e}, PB {pb:.3e}, PBAFC {afc:.3e} rad");
        assert!(id < 2e-3 && pb < 2e-3 && afc < 2e-3);
    }
}
