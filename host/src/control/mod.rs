//! The controllers and their references: everything between the model and the torque commands.
//! Uses [`crate::model`] and [`crate::dynamics`]; knows nothing of buses or the run loop, which
//! gets a boxed [`JointController`] from [`factory`] and never learns which one it runs.
//!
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
mod cr;
pub mod elastic;
pub mod factory;
pub mod gains;
mod ia;
mod id;
mod pb;
mod pbafc;
mod pid;
mod ralpha;
mod saturation;
pub mod schedule;
pub mod trajectory;
pub mod uncertainty;

#[cfg(test)]
mod tests;

pub use cr::{ClassicalRobust, CrGains};
pub use ia::{lyapunov_2x2, Enclosure, IaId, IaIdGains, IaPb, IaPbGains, IntegralMode, PhiRecord};
pub use id::{IdGains, InverseDynamics};
pub use pb::{PassivityBased, PbGains};
pub use pbafc::PassivityBasedAfc;
pub use pid::{DecentralizedPid, PidDesign};
pub use ralpha::{RAlphaForm, RAlphaGains, RAlphaTracker};
pub use saturation::Saturation;

use crate::control::trajectory::Sample;
use crate::dynamics::{DynModel, LinkParams};
use crate::model::{Model, MAX_DOF};

/// What one control cycle measured, link-referred (thesis eq. 4.1's q and θ): the link side of
/// every joint, and the motor side of the elastic ones.
#[derive(Clone, Copy, Debug)]
pub struct Measurement<'a> {
    /// Link-side positions q, rad (m); ≥ N entries.
    pub q: &'a [f64],
    /// Link-side velocities q̇, rad/s (m/s).
    pub qd: &'a [f64],
    /// Motor positions θ (motor angle / gear ratio), rad (m); = q for rigid joints.
    pub theta: &'a [f64],
    /// Motor velocities θ̇, link-referred, rad/s (m/s); = q̇ for rigid joints.
    pub theta_d: &'a [f64],
}

impl<'a> Measurement<'a> {
    /// A rigid arm's measurement: θ = q, θ̇ = q̇.
    pub fn rigid(q: &'a [f64], qd: &'a [f64]) -> Self {
        Measurement { q, qd, theta: q, theta_d: qd }
    }
}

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
    /// One control cycle with the motor side as well: what the run loop calls. The default (every
    /// rigid-joint law) ignores θ, θ̇ and calls [`JointController::step`]; the elastic-joint laws of
    /// ch. 4 ([`elastic`]) use them.
    fn step_measured(&mut self, m: &Measurement, reference: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        self.step(m.q, m.qd, reference, dt, tau)
    }
    /// Whether the law needs the motor side θ, θ̇ of the elastic joints (ch. 4 laws).
    fn uses_motor_side(&self) -> bool {
        false
    }
    /// The interval bounds \[Φ\] of the closed-loop perturbation that the last step evaluated,
    /// with their arguments (the IA laws of ch. 3, eqs. 3.7 and 3.28); `None` for every other law.
    /// The run loop copies it into the telemetry, so that \[Φ\] can be drawn and checked
    /// against a known truth off the cyclic path ([`PhiRecord::perturbation`]).
    fn phi(&self) -> Option<&PhiRecord> {
        None
    }
    /// The controller model (nominal Δ₀ and bounds \[Δ\]) that [`JointController::phi`]'s
    /// \[Φ\] is relative to; `None` when `phi` is. Not called on the cyclic path.
    fn phi_model(&self) -> Option<&crate::dynamics::DynModel> {
        None
    }
    /// Sets gain `name` to `factor` × its value at construction, for every joint (a
    /// [`schedule::GainSchedule`] row). No allocation on success. The default: no gain can be
    /// scheduled.
    fn scale_gain(&mut self, name: &str, factor: f64) -> Result<(), String> {
        let _ = factor;
        Err(format!("this controller has no schedulable gain (asked for {name:?}); the elastic-joint laws have them"))
    }
    /// The gains in effect, one line in the thesis's symbols and SI units (what `modrob demo`
    /// and `modrob run` print before enabling). Not called on the cyclic path.
    fn gains_text(&self) -> String;
}

/// `v`'s first `n` entries as `[a, b, …]` with 4 significant digits (for
/// [`JointController::gains_text`]).
pub fn fmt_axes(v: &[f64], n: usize) -> String {
    let items: Vec<String> = v.iter().take(n).map(|x| format!("{x:.4}")).map(|s| trim_zeros(&s)).collect();
    if items.windows(2).all(|w| w[0] == w[1]) && !items.is_empty() {
        format!("{} (every joint)", items[0])
    } else {
        format!("[{}]", items.join(", "))
    }
}

fn trim_zeros(s: &str) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s.to_string()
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

impl CoulombSign {
    /// The velocity whose sign the Coulomb terms use: the `reference` one (q̇_d or q̇_a) or the
    /// `measured` q̇.
    #[inline]
    pub fn pick(self, reference: f64, measured: f64) -> f64 {
        match self {
            CoulombSign::Reference => reference,
            CoulombSign::Measured => measured,
        }
    }
}

/// τ += β_c·sign(v) per joint, v picked by `sign` from the reference velocity `qd_ref` and the
/// measured `qd` (the Coulomb term of eqs. 2.31, 3.45). Allocates nothing.
pub(crate) fn add_coulomb(tau: &mut [f64], bc: &[f64], sign: CoulombSign, qd_ref: &[f64], qd: &[f64]) {
    for (i, t) in tau.iter_mut().enumerate() {
        *t += bc[i] * crate::scalar::sign0(sign.pick(qd_ref[i], qd[i]));
    }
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
