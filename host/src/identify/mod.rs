//! Identification and model validation from logged runs. Uses [`crate::model`],
//! [`crate::dynamics`], [`crate::telemetry`]'s samples and, for the runs over the bus, the
//! [`crate::coordinator`].
//!
//! Offline identification of a joint's drive parameters and the offline model check, from a
//! logged run (thesis §2.6.2, §2.6.3 / Fig. 2.13, §4.8.2).
//!
//! * [`excitation`] / [`excitation_at`]: a test motion of one joint, the others held at a fixed
//!   pose — plateaus of constant speed at four levels in both directions (so viscous β_v q̇ and
//!   Coulomb β_c sign(q̇) are separable) joined by smooth ramps (so the inertia term is observable),
//!   inside the joint's position and velocity limits.
//! * [`identify_joint`]: the regression of §2.6.2,
//!   `[I_eq, β_v, β_c]ᵀ = (ΦᵀΦ)⁻¹Φᵀb` with rows `Φ(k) = (q̈_i(k), q̇_i(k), sign q̇_i(k))`. The thesis
//!   identifies each module alone ("without applying the distal part"); on an assembled arm the
//!   rigid-body torque the model predicts from the measured motion is subtracted first, as done
//!   for the motor-side terms in §4.8.2: `b(k) = u_i(k) − [M q̈ + C q̇ + g]_i(k)`
//!   ([`crate::dynamics::nea_rigid`], which contains no drive term of any joint). The thesis's
//!   equation prints `β_v sign(q̇)`; the viscous regressor is q̇ (its own Φ has q̇ in that column).
//! * [`check_model`]: per joint, the RMS difference between the applied torques of a run and those
//!   the model predicts with the full NEA (friction and rotor inertia included) from the measured
//!   motion — the comparison of Fig. 2.13.
//!
//! Signal processing (footnote 1 of §2.6.2, §2.6.3, ref. \[79\]): q, q̇ and the applied torque u are
//! low-pass filtered with the same 2nd-order Butterworth filter run forward and backward
//! ([`Butterworth2::filtfilt`], zero phase, magnitude squared), q̈ is the central difference of
//! the filtered q̇ ([`central_difference`]). Filtering u with the very filter applied to the
//! motion keeps both sides of the (nearly linear) torque balance consistent. The first and last
//! [`Options::trim`] seconds, where the filter's edge transients live, are not used.
//!
//! Timing: a [`Sample`]'s `tau` is computed from that cycle's feedback and applied by the drives
//! from the *next* SYNC for one cycle (zero-order hold), so it acts, on average, at
//! `t + 1.5 dt`; [`Options::torque_delay`] (in cycles, default 1.5) aligns it with the motion.
//!
//! Units: SI — rad, rad/s, rad/s², N·m, kg·m², s (m, N, kg for prismatic joints).

// Index loops over parallel per-joint arrays read more clearly than zips; `!(x >= a)` is meant:
// it rejects NaN too.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::model::{Model, MAX_DOF};
use crate::telemetry::Sample;

/// Why an identification, a model check or an excitation could not be produced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// The joint index is not one of the model's joints.
    #[error("joint {joint} out of range: the model has {dof} joints")]
    JointOutOfRange { joint: usize, dof: usize },
    /// Fewer usable samples than the regression needs.
    #[error("joint {joint}: {got} usable samples, at least {need} needed")]
    TooFewSamples { joint: usize, got: usize, need: usize },
    /// The regressor matrix Φ is (numerically) rank deficient: the motion does not separate
    /// inertia, viscous and Coulomb friction (e.g. a single constant speed).
    #[error("joint {joint}: rank-deficient regression (condition number {condition:.3e}); the motion does not excite I_eq, β_v and β_c separately")]
    RankDeficient { joint: usize, condition: f64 },
    /// The samples do not have the model's number of joints.
    #[error("samples have {got} joints, the model {dof}")]
    DofMismatch { got: usize, dof: usize },
    /// An argument is out of its domain (dt ≤ 0, cutoff at or above Nyquist, …).
    #[error("invalid argument: {0}")]
    InvalidArgument(&'static str),
    /// The requested excitation does not fit: too short, or the joint's range too small.
    #[error("joint {joint}: excitation does not fit: {what}")]
    ExcitationDoesNotFit { joint: usize, what: &'static str },
}

mod bus;
mod check;
mod excitation;
mod filter;
mod lsq;
mod motor;

#[cfg(test)]
mod tests;

pub use bus::{
    record_with_drive, run_identification, write_identified, BusIdentification, BusIdentifyError, BusOptions,
};
pub use check::{check_model, check_model_with, JointCheck, ModelCheck};
pub use excitation::{excitation, excitation_at, Excitation};
pub use filter::{central_difference, Butterworth2};
pub use lsq::{identify_joint, identify_joint_with, least_squares3, Identified};
pub use motor::{identify_motor_friction, MotorFriction};

/// Settings of [`identify_joint_with`] and [`check_model_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Cutoff of the Butterworth low-pass applied forward and backward, Hz. Default 20.
    pub cutoff_hz: f64,
    /// Samples of the identified joint with |q̇| below this are not used (sign(q̇) is undefined
    /// there and the real Coulomb friction passes through zero smoothly), rad/s. Default 0.05.
    pub min_speed: f64,
    /// Cycles from a sample's SYNC to the centre of the interval over which its `tau` acts.
    /// Default 1.5 (applied from the next SYNC for one cycle, [`Sample::tau`]); 0.5 when the
    /// torque is applied at once for one cycle.
    pub torque_delay: f64,
    /// Seconds left out at the start and the end of the log (filter edge transients). Default 0.1.
    pub trim: f64,
    /// [`check_model`] only: below this |q̇| a joint is at rest and its Coulomb friction static
    /// (anywhere within ±β_c), rad/s. Default 1e-3.
    pub rest_speed: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options { cutoff_hz: 20.0, min_speed: 0.05, torque_delay: 1.5, trim: 0.1, rest_speed: 1e-3 }
    }
}

/// The filtered log: q, q̇, q̈ and u per joint (`[joint][k]`), u already shifted by the torque
/// delay so that index k of every signal refers to the same instant.
struct Processed {
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    qdd: Vec<Vec<f64>>,
    u: Vec<Vec<f64>>,
    /// Usable sample indices `first..last`.
    first: usize,
    last: usize,
}

/// Filters the samples; `u` is the applied torque (the command, shifted by the torque delay), or
/// with `spring_torque` for an elastic joint of a log with motor data the measured spring torque
/// τ_e = K(θ − q) of eq. 4.1 (measured at the sample: no delay).
fn process(
    model: &Model,
    samples: &[Sample],
    dt: f64,
    o: &Options,
    spring_torque: bool,
) -> Result<Processed, IdentifyError> {
    let n = model.dof();
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(IdentifyError::InvalidArgument("dt must be > 0"));
    }
    if !(o.min_speed >= 0.0 && o.torque_delay >= 0.0 && o.trim >= 0.0 && o.rest_speed >= 0.0) {
        return Err(IdentifyError::InvalidArgument("min_speed, torque_delay, trim and rest_speed must be ≥ 0"));
    }
    if let Some(s) = samples.iter().find(|s| s.n != n) {
        return Err(IdentifyError::DofMismatch { got: s.n, dof: n });
    }
    let f = Butterworth2::lowpass(o.cutoff_hz, 1.0 / dt)?;
    let len = samples.len();
    let mut p = Processed { q: Vec::new(), qd: Vec::new(), qdd: Vec::new(), u: Vec::new(), first: 0, last: 0 };
    let delay_i = o.torque_delay.floor() as usize;
    let frac = o.torque_delay - delay_i as f64;
    for j in 0..n {
        let q: Vec<f64> = samples.iter().map(|s| s.q[j]).collect();
        let qd: Vec<f64> = samples.iter().map(|s| s.qd[j]).collect();
        let stiffness = model.links[j].elastic.map(|e| e.stiffness).filter(|_| spring_torque);
        let spring: Option<Vec<f64>> = stiffness
            .and_then(|k| samples.iter().map(|s| s.motor.as_ref().map(|m| k * (m.theta[j] - s.q[j]))).collect());
        let u: Vec<f64> = samples.iter().map(|s| s.tau[j]).collect();
        let (q, qd, uf) = (f.filtfilt(&q), f.filtfilt(&qd), f.filtfilt(spring.as_deref().unwrap_or(&u)));
        let qdd = central_difference(&qd, dt);
        // u acting at instant k was commanded at k − delay: interpolate the filtered u there.
        let mut us = vec![0.0; len];
        for k in 0..len {
            if spring.is_some() {
                us[k] = uf[k];
                continue;
            }
            let a = k.checked_sub(delay_i + 1);
            let b = k.checked_sub(delay_i);
            us[k] = match (a, b) {
                (Some(a), Some(b)) => frac * uf[a] + (1.0 - frac) * uf[b],
                (None, Some(b)) if frac == 0.0 => uf[b],
                _ => 0.0,
            };
        }
        p.q.push(q);
        p.qd.push(qd);
        p.qdd.push(qdd);
        p.u.push(us);
    }
    let trim = (o.trim / dt).round() as usize;
    p.first = (delay_i + usize::from(frac > 0.0)).max(trim).max(1);
    p.last = len.saturating_sub(trim.max(1));
    Ok(p)
}

impl Processed {
    fn state(&self, n: usize, k: usize, q: &mut [f64; MAX_DOF], qd: &mut [f64; MAX_DOF], qdd: &mut [f64; MAX_DOF]) {
        for j in 0..n {
            q[j] = self.q[j][k];
            qd[j] = self.qd[j][k];
            qdd[j] = self.qdd[j][k];
        }
    }
}
