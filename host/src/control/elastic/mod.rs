//! Elastic-joint control, thesis ch. 4: the regulators of §4.3, the trackers of §4.4 evaluated as
//! §4.5 describes (Newton-Euler on jets — EJNEA, NEA', NEA'', NEA*₀ — never a symbolic model),
//! the model-based acceleration/jerk of eqs. 4.38–4.39 and the kinematic Kalman filter of §4.7.2.
//!
//! Every law is built from the synthesized [`Model`](crate::model::Model): the link side from the
//! records as in ch. 2, the motor side from the records' stiffness K, J = σ_r² I_m and drive
//! friction. Mixed rigid/elastic arms work: a rigid joint's motor side is realized virtually in the
//! controller ([`ElasticModel`]). A law sees θ, θ̇ through
//! [`JointController::step_measured`](super::JointController::step_measured) and allocates nothing
//! per step.
//!
//! | `--controller` | thesis | law (e = q_d − q; ë, e⁽³⁾ from the estimated q̈, q⁽³⁾) |
//! |---|---|---|
//! | `reg-pd` | eq. 4.3 | u = K_P(θ_d − θ) − K_D θ̇ + g(q_d), θ_d = q_d + K⁻¹g(q_d) |
//! | `reg-pd-gravity` | eq. 4.5 | u = K_P(θ_d − θ) − K_D θ̇ + g(θ − K⁻¹g(q_d)) (see [`ElasticLaw::RegPdGravity`]) |
//! | `ffwd-fbk` | eqs. 4.6–4.10 | u = J θ̈_d + f(θ̇_d) + NEA(q_d, q̇_d, q̈_d) + K_P(θ_d − θ) + K_D(θ̇_d − θ̇) |
//! | `eid` | eqs. 4.11, 4.15 | u = EJNEA(q, q̇, q̈, q⁽³⁾, y), y = q_d⁽⁴⁾ + K_ID3 e⁽³⁾ + K_ID2 ë + K_ID1 ė + K_ID0 e |
//! | `epb` | eqs. 4.24–4.27 | motor-side PB on θ_d from NEA* jets (signs corrected, see [`ElasticLaw::Epb`]) |
//! | `idpb` | eqs. 4.31–4.34, 4.40 | u = EJNEA(q, q̇, q̈, q⁽³⁾, 0) + J K⁻¹(NEA*₀(q, q̇, r, q_a⁽⁴⁾) + Λ r) + f(θ̇) |
//! | `ffwd-idpb` | eqs. 4.37, 4.41 | u = u_d,ID(q_d…) + J K⁻¹(NEA*₀(q, q̇, q_a⁽³⁾, q_a⁽⁴⁾) + Λ r) + f(θ̇) |
//! | `epd` | §4.8.2 | u = J K⁻¹ Λ (K_HY2 ė + K_HY1 e) + f(θ̇) |
//!
//! with r = e⁽³⁾ + K_HY3 ë + K_HY2 ė + K_HY1 e, q_a⁽³⁾ = q_d⁽³⁾ + K_HY3 ë + K_HY2 ė + K_HY1 e,
//! q_a⁽⁴⁾ = q_d⁽⁴⁾ + K_HY3 e⁽³⁾ + K_HY2 ë + K_HY1 ė (eq. 4.34). Here EJNEA excludes the friction
//! term: f(θ̇) = β_v θ̇ + β_c sign(q̇_d) is added at the **measured** θ̇ (the explicit f(θ̇) of
//! eq. 4.40; EJNEA's own f would count it twice).
//! In `idpb`, `ffwd-idpb` and `epd` each Λ_i is capped online at κ M'_eff,i(q)/dt so that the
//! sampled r-dynamics of eq. 4.35 stay stable ([`ElasticGains::lambda_rate_max`]).
//!
//! Measurements each law needs: `reg-pd`, `reg-pd-gravity`, `ffwd-fbk` — θ, θ̇ only (q for the
//! virtual motors of rigid joints); `epd` — q, q̇ (and θ̇ for friction); `eid`, `epb`, `idpb`,
//! `ffwd-idpb` — q, q̇, θ, θ̇ and the link acceleration and jerk, from the model (eqs. 4.38–4.39,
//! default) or from a [`kkf::Kkf`] per joint.

pub mod kkf;
mod law;
mod model;

#[cfg(test)]
mod tests;

pub use law::{Derivatives, ElasticController, ElasticGains, M_EFF_REFRESH};
pub use model::{ElasticModel, MIN_VIRTUAL_INERTIA};

/// The laws of ch. 4 (the CLI's `--controller` names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElasticLaw {
    /// Motor-side PD with constant gravity compensation, eq. 4.3.
    RegPd,
    /// Motor-side PD with online gravity compensation g(θ̃), eq. 4.5, with θ̃ = θ − K⁻¹g(q_d) as in
    /// its source [38] (De Luca, Siciliano, Zollo 2005): the printed θ̃ = θ + K⁻¹g(q_d) would make
    /// u = g(θ_d + K⁻¹g(q_d)) ≠ K(θ_d − q_d) at the desired equilibrium, so q_d would not be one.
    RegPdGravity,
    /// Feedforward/feedback tracking, eqs. 4.6–4.10 (motor reference through the model).
    FfwdFbk,
    /// Inverse-dynamics tracking, eqs. 4.11–4.16 (EJNEA with y).
    Eid,
    /// Passivity-based tracking, eqs. 4.19–4.28. The printed eqs. 4.24–4.25 carry sign slips
    /// (−Λ_θ r_θ, −Λ_q r_q and J(θ̈_d + K_V(θ̇ − θ̇_d)) do not make ψ̄ of eq. 4.23 vanish with
    /// ē = x_d − x); the law implemented is the one that does:
    /// θ_d = q_d + K⁻¹(M q̈_a + C q̇_a + D q̇ + g + Λ_q r_q) and its derivatives (eqs. 4.26–4.27 with
    /// +Λ_q), u = J(θ̈_d + K_V ė_θ) + f(θ̇) + Λ_θ r_θ + K(θ_d − q_d), which gives
    /// M̄ r̄̇ + C̄ r̄ + Λ̄ r̄ + K̄ ē = 0 exactly.
    Epb,
    /// Combined ID/PB, eqs. 4.31–4.36 evaluated by eq. 4.40 (NEA*₀'s velocity argument is
    /// q_a⁽³⁾ − q⁽³⁾ = +r: the printed "−r" would not reproduce eq. 4.33).
    Idpb,
    /// Combined feedforward-ID/PB, eq. 4.37 (eq. 4.41's typo "q_a⁽³⁾ − q_a⁽³⁾" read so that it
    /// equals eq. 4.37: the feedforward EJNEA at the reference minus its C_d q_d⁽³⁾, plus
    /// NEA*₀(q, q̇, q_a⁽³⁾, q_a⁽⁴⁾)).
    FfwdIdpb,
    /// The reduced PD of §4.8.2: all link-side model terms and the acceleration/jerk feedback
    /// removed from combined ID/PB (the printed leading minus would be positive feedback with
    /// e = q_d − q; the sign of the ID/PB law it is derived from is used).
    Epd,
}

impl ElasticLaw {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            ElasticLaw::RegPd => "reg-pd",
            ElasticLaw::RegPdGravity => "reg-pd-gravity",
            ElasticLaw::FfwdFbk => "ffwd-fbk",
            ElasticLaw::Eid => "eid",
            ElasticLaw::Epb => "epb",
            ElasticLaw::Idpb => "idpb",
            ElasticLaw::FfwdIdpb => "ffwd-idpb",
            ElasticLaw::Epd => "epd",
        }
    }
    /// All laws, in the order of the table above.
    pub const ALL: [ElasticLaw; 8] = [
        ElasticLaw::RegPd,
        ElasticLaw::RegPdGravity,
        ElasticLaw::FfwdFbk,
        ElasticLaw::Eid,
        ElasticLaw::Epb,
        ElasticLaw::Idpb,
        ElasticLaw::FfwdIdpb,
        ElasticLaw::Epd,
    ];
    /// Whether the law feeds back the link acceleration and jerk.
    pub fn needs_jerk(self) -> bool {
        matches!(self, ElasticLaw::Eid | ElasticLaw::Epb | ElasticLaw::Idpb | ElasticLaw::FfwdIdpb)
    }
}

/// Why an elastic-joint controller could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ElasticError {
    #[error("no joint of the assembly is elastic (no record carries a stiffness K below `[elastic] rigid_above`, 20000 N·m/rad unless set): use a rigid-joint controller (id, pb, pbafc, pid, ...)")]
    NoElasticJoint,
    #[error("joint {joint} is elastic but its record has no rotor inertia (eq. 4.1b needs J = σ_r² I_m > 0)")]
    NoRotorInertia { joint: usize },
    #[error("gain {name} = {value}: must be finite and > 0")]
    Gain { name: &'static str, value: f64 },
    #[error(transparent)]
    Observer(#[from] kkf::KkfError),
}
