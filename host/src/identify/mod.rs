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

use crate::control::trajectory::{self, Blend, JointTrajectory};
use crate::dynamics::{nea, nea_rigid, DynModel, LinkParams};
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

// ---------------------------------------------------------------------------------------------
// Filtering and differentiation
// ---------------------------------------------------------------------------------------------

/// A 2nd-order Butterworth low-pass biquad (bilinear transform with pre-warped cutoff), for the
/// zero-phase filtering of §2.6.2/§2.6.3 (footnote 1, ref. \[79\]).
///
/// Written by hand: it is ten lines, and the forward-backward pass with steady-state initial
/// conditions and odd-reflection padding (what `filtfilt` of MATLAB/SciPy does) is not offered by
/// the small biquad crates anyway.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Butterworth2 {
    /// Numerator b₀, b₁, b₂.
    pub b: [f64; 3],
    /// Denominator a₁, a₂ (a₀ = 1).
    pub a: [f64; 2],
}

impl Butterworth2 {
    /// Low-pass with −3 dB cutoff `cutoff_hz` at sampling rate `sample_hz` (both Hz);
    /// `0 < cutoff_hz < sample_hz / 2`. DC gain exactly 1.
    pub fn lowpass(cutoff_hz: f64, sample_hz: f64) -> Result<Self, IdentifyError> {
        if !(cutoff_hz > 0.0 && sample_hz > 0.0 && cutoff_hz < 0.5 * sample_hz) {
            return Err(IdentifyError::InvalidArgument("filter cutoff must be in (0, sample rate / 2)"));
        }
        let k = (std::f64::consts::PI * cutoff_hz / sample_hz).tan();
        let s2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + s2 * k + k * k);
        let b0 = k * k * norm;
        Ok(Butterworth2 { b: [b0, 2.0 * b0, b0], a: [2.0 * (k * k - 1.0) * norm, (1.0 - s2 * k + k * k) * norm] })
    }

    /// Filters `x` in place, causally (transposed direct form II), starting from the steady state
    /// for a constant input equal to `x[0]` (no start-up transient for a signal at rest).
    /// Allocates nothing.
    pub fn filter(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let mut z2 = (b2 - a2) * x0;
        let mut z1 = (b1 - a1) * x0 + z2;
        for v in x.iter_mut() {
            let xi = *v;
            let y = b0 * xi + z1;
            z1 = b1 * xi - a1 * y + z2;
            z2 = b2 * xi - a2 * y;
            *v = y;
        }
    }

    /// Zero-phase filtering: forward, then backward (magnitude response squared, −6 dB at the
    /// cutoff, no phase lag). The signal is extended at both ends by its odd reflection (length
    /// ≈ 3 time constants of the filter, at most `x.len() − 1`) to keep edge transients small.
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n < 2 {
            return x.to_vec();
        }
        // Pole radius → decay length of the impulse response in samples.
        let r = self.a[1].abs().sqrt().clamp(1e-9, 1.0 - 1e-12);
        let decay = (3.0 * (-1.0 / r.ln())).ceil() as usize;
        let pad = decay.clamp(6, n - 1);
        let mut y = Vec::with_capacity(n + 2 * pad);
        y.extend((1..=pad).rev().map(|i| 2.0 * x[0] - x[i]));
        y.extend_from_slice(x);
        y.extend((1..=pad).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
        self.filter(&mut y);
        y.reverse();
        self.filter(&mut y);
        y.reverse();
        y.drain(..pad);
        y.truncate(n);
        y
    }
}

/// Central-difference derivative of a signal sampled every `dt` s: `(x[k+1] − x[k−1]) / 2dt`,
/// one-sided at the two ends. Units: those of `x` per second.
pub fn central_difference(x: &[f64], dt: f64) -> Vec<f64> {
    let n = x.len();
    let mut d = vec![0.0; n];
    if n < 2 {
        return d;
    }
    d[0] = (x[1] - x[0]) / dt;
    d[n - 1] = (x[n - 1] - x[n - 2]) / dt;
    for k in 1..n - 1 {
        d[k] = (x[k + 1] - x[k - 1]) / (2.0 * dt);
    }
    d
}

// ---------------------------------------------------------------------------------------------
// Options and the processed log
// ---------------------------------------------------------------------------------------------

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

fn process(model: &Model, samples: &[Sample], dt: f64, o: &Options) -> Result<Processed, IdentifyError> {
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
        let u: Vec<f64> = samples.iter().map(|s| s.tau[j]).collect();
        let (q, qd, uf) = (f.filtfilt(&q), f.filtfilt(&qd), f.filtfilt(&u));
        let qdd = central_difference(&qd, dt);
        // u acting at instant k was commanded at k − delay: interpolate the filtered u there.
        let mut us = vec![0.0; len];
        for k in 0..len {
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

// ---------------------------------------------------------------------------------------------
// Identification
// ---------------------------------------------------------------------------------------------

/// Drive parameters of one joint identified from a logged run (§2.6.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Identified {
    /// Joint index (0-based).
    pub joint: usize,
    /// Equivalent rotor inertia I_eq = σ_r² I_m reflected to the joint, kg·m² (kg).
    pub rotor_inertia_eq: f64,
    /// The record value I_m = I_eq / σ_r² with the model's gear ratio σ_r, kg·m² (motor side).
    pub rotor_inertia: f64,
    /// Viscous friction β_v, N·m·s/rad (N·s/m).
    pub viscous: f64,
    /// Coulomb friction β_c, N·m (N).
    pub coulomb: f64,
    /// RMS of the regression residual b − Φ θ, N·m (N).
    pub rms_residual: f64,
    /// Samples (rows of Φ) used.
    pub samples_used: usize,
}

impl Identified {
    /// `drive` with β_v, β_c and I_m replaced by the identified values (I_m = I_eq / σ_r² with
    /// `drive.gear_ratio`): the data to write back into the module record (§2.6.2).
    pub fn to_drive(&self, drive: protocol::Drive<f64>) -> protocol::Drive<f64> {
        protocol::Drive {
            rotor_inertia: self.rotor_inertia_eq / (drive.gear_ratio * drive.gear_ratio),
            viscous: self.viscous,
            coulomb: self.coulomb,
            ..drive
        }
    }
}

/// Least squares `θ = argmin ‖Φθ − b‖` for a k×3 regressor (rows `phi`), via the SVD of the
/// column-normalized Φ. Returns θ and the condition number of the normalized Φ, or `Err(condition)`
/// when Φ is numerically rank deficient (condition > 1e8, a zero column, fewer than 3 rows or a
/// `b` of another length: condition ∞).
pub fn least_squares3(phi: &[[f64; 3]], b: &[f64]) -> Result<([f64; 3], f64), f64> {
    let k = phi.len();
    if k < 3 || b.len() != k {
        return Err(f64::INFINITY);
    }
    let mut scale = [0.0f64; 3];
    for r in phi {
        for c in 0..3 {
            scale[c] += r[c] * r[c];
        }
    }
    let scale = scale.map(f64::sqrt);
    if scale.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
        return Err(f64::INFINITY);
    }
    let a = nalgebra::DMatrix::from_fn(k, 3, |r, c| phi[r][c] / scale[c]);
    let bv = nalgebra::DVector::from_column_slice(b);
    let svd = a.svd(true, true);
    let (smax, smin) = (svd.singular_values.max(), svd.singular_values.min());
    let cond = if smin > 0.0 { smax / smin } else { f64::INFINITY };
    if !(cond < 1e8) {
        return Err(cond);
    }
    let x = svd.solve(&bv, 0.0).map_err(|_| f64::INFINITY)?;
    Ok(([x[0] / scale[0], x[1] / scale[1], x[2] / scale[2]], cond))
}

/// [`identify_joint_with`] with the default [`Options`].
pub fn identify_joint(model: &Model, samples: &[Sample], joint: usize, dt: f64) -> Result<Identified, IdentifyError> {
    identify_joint_with(model, samples, joint, dt, &Options::default())
}

/// Identifies I_eq = σ_r² I_m, β_v and β_c of joint `joint` (0-based) from a logged run sampled
/// every `dt` s (§2.6.2, with the rigid-body torque of the model subtracted as in §4.8.2).
///
/// For every usable sample k the model's rigid-body torque `[M q̈ + C q̇ + g]_joint` at the filtered
/// measured (q, q̇, q̈) ([`nea_rigid`]: no friction, no rotor inertia of any joint — the drive terms
/// of the other joints do not reach this joint's torque) is subtracted from the filtered applied
/// torque; the remainder `r = I_eq q̈ + β_v q̇ + β_c sign(q̇)` is fitted by linear least squares
/// ([`least_squares3`]). Samples with |q̇_joint| < [`Options::min_speed`] are skipped.
///
/// Errors: joint out of range, fewer than 50 usable samples, rank-deficient regression (naming
/// the joint), bad `dt` / options, samples of another DOF. Never panics on bad input.
pub fn identify_joint_with(
    model: &Model,
    samples: &[Sample],
    joint: usize,
    dt: f64,
    options: &Options,
) -> Result<Identified, IdentifyError> {
    const NEED: usize = 50;
    let n = model.dof();
    if joint >= n {
        return Err(IdentifyError::JointOutOfRange { joint, dof: n });
    }
    if samples.len() < NEED {
        return Err(IdentifyError::TooFewSamples { joint, got: samples.len(), need: NEED });
    }
    let p = process(model, samples, dt, options)?;
    let dm = DynModel::new(model);
    let (mut q, mut qd, mut qdd, mut rigid) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
    let mut phi = Vec::new();
    let mut b = Vec::new();
    for k in p.first..p.last {
        let v = p.qd[joint][k];
        if v.abs() < options.min_speed || v.abs() == 0.0 {
            continue;
        }
        p.state(n, k, &mut q, &mut qd, &mut qdd);
        nea_rigid(&dm, &q[..n], &qd[..n], &qdd[..n], &mut rigid[..n]);
        phi.push([qdd[joint], v, v.signum()]);
        b.push(p.u[joint][k] - rigid[joint]);
    }
    if phi.len() < NEED {
        return Err(IdentifyError::TooFewSamples { joint, got: phi.len(), need: NEED });
    }
    let (theta, _cond) =
        least_squares3(&phi, &b).map_err(|condition| IdentifyError::RankDeficient { joint, condition })?;
    let ss: f64 = phi
        .iter()
        .zip(&b)
        .map(|(r, bk)| {
            let e = bk - (r[0] * theta[0] + r[1] * theta[1] + r[2] * theta[2]);
            e * e
        })
        .sum();
    let sigma = model.links[joint].drive.gear_ratio;
    Ok(Identified {
        joint,
        rotor_inertia_eq: theta[0],
        rotor_inertia: if sigma != 0.0 { theta[0] / (sigma * sigma) } else { f64::NAN },
        viscous: theta[1],
        coulomb: theta[2],
        rms_residual: (ss / phi.len() as f64).sqrt(),
        samples_used: phi.len(),
    })
}

// ---------------------------------------------------------------------------------------------
// Model check (§2.6.3, Fig. 2.13)
// ---------------------------------------------------------------------------------------------

/// Applied against predicted torque of one joint over a run (§2.6.3, Fig. 2.13).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointCheck {
    /// Joint index (0-based).
    pub joint: usize,
    /// RMS of (applied − predicted) torque, N·m (N).
    pub rms_diff: f64,
    /// RMS of the applied torque, N·m (N).
    pub rms_applied: f64,
    /// `rms_diff / rms_applied` (0 when both are 0, ∞ when only the applied RMS is 0).
    pub relative: f64,
}

/// Result of [`check_model`]: one [`JointCheck`] per joint and the samples compared.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelCheck {
    /// One entry per joint, in joint order.
    pub joints: Vec<JointCheck>,
    /// Samples compared (after trimming the ends).
    pub samples_used: usize,
    /// Per compared sample: its time (s), and per joint the filtered applied and the predicted
    /// torque, N·m (N) — the curves of Fig. 2.13.
    pub t: Vec<f64>,
    pub applied: Vec<Vec<f64>>,
    pub predicted: Vec<Vec<f64>>,
}

impl ModelCheck {
    /// Largest relative error over the joints.
    pub fn max_relative(&self) -> f64 {
        self.joints.iter().map(|j| j.relative).fold(0.0, f64::max)
    }
}

/// [`check_model_with`] with the default [`Options`].
pub fn check_model(model: &Model, samples: &[Sample], dt: f64) -> Result<ModelCheck, IdentifyError> {
    check_model_with(model, samples, dt, &Options::default())
}

/// The model check of §2.6.3 (Fig. 2.13): for every sample the torque the synthesized model
/// predicts, full NEA ([`nea`]: M q̈ + C q̇ + g + β_v q̇ + β_c sign(q̇) + σ_r² I_m q̈) at the filtered
/// measured (q, q̇, q̈), against the filtered applied torque; per joint the RMS difference (N·m)
/// and its ratio to the RMS applied torque. All samples are used.
///
/// One deviation from the literal sign(q̇) (sign(0) = 0): a joint slower than
/// [`Options::rest_speed`] is at rest, and the Coulomb friction of a resting joint is static —
/// any value within ±β_c; the value in that band closest to the applied torque is taken. With the
/// literal sign, the sign of a filtered creeping velocity (|q̇| ~ 1e-6 rad/s) switched the full
/// ±β_c on and off: on the emulator with the rest-to-rest Tab. B.1 motion and a perfect model the
/// check then reported up to 17 % (joint 5, β_c = 2.1 N·m; measured), all of it from the rests.
pub fn check_model_with(
    model: &Model,
    samples: &[Sample],
    dt: f64,
    options: &Options,
) -> Result<ModelCheck, IdentifyError> {
    const NEED: usize = 10;
    let n = model.dof();
    if samples.len() < NEED {
        return Err(IdentifyError::TooFewSamples { joint: 0, got: samples.len(), need: NEED });
    }
    let p = process(model, samples, dt, options)?;
    if p.last <= p.first {
        return Err(IdentifyError::TooFewSamples { joint: 0, got: 0, need: NEED });
    }
    // The Coulomb terms are added outside the NEA (static at rest).
    let mut dm = DynModel::new(model);
    let mut bc = [0.0; MAX_DOF];
    for j in 0..n {
        bc[j] = dm.links()[j].coulomb;
        let l = LinkParams { coulomb: 0.0, ..dm.links()[j] };
        dm.set_link_params(j, l);
    }
    let (mut q, mut qd, mut qdd, mut pred) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
    let (mut sd, mut sa) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    let used = p.last - p.first;
    let mut t = Vec::with_capacity(used);
    let (mut applied, mut predicted) = (vec![Vec::with_capacity(used); n], vec![Vec::with_capacity(used); n]);
    for k in p.first..p.last {
        t.push(samples[k].t);
        p.state(n, k, &mut q, &mut qd, &mut qdd);
        nea(&dm, &q[..n], &qd[..n], &qdd[..n], &mut pred[..n]);
        for j in 0..n {
            let u = p.u[j][k];
            pred[j] += if qd[j].abs() >= options.rest_speed {
                bc[j] * qd[j].signum()
            } else {
                (u - pred[j]).clamp(-bc[j].abs(), bc[j].abs())
            };
            sd[j] += (u - pred[j]) * (u - pred[j]);
            sa[j] += u * u;
            applied[j].push(u);
            predicted[j].push(pred[j]);
        }
    }
    let m = (p.last - p.first) as f64;
    let joints = (0..n)
        .map(|j| {
            let (d, a) = ((sd[j] / m).sqrt(), (sa[j] / m).sqrt());
            let relative = if a > 0.0 {
                d / a
            } else if d == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            JointCheck { joint: j, rms_diff: d, rms_applied: a, relative }
        })
        .collect();
    Ok(ModelCheck { joints, samples_used: used, t, applied, predicted })
}

// ---------------------------------------------------------------------------------------------
// Excitation
// ---------------------------------------------------------------------------------------------

/// One piece of the excited joint's velocity profile: from `v_a` to `v_b` over `dur` with the
/// quintic blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (a hold when `v_a = v_b`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    t0: f64,
    dur: f64,
    q_a: f64,
    v_a: f64,
    v_b: f64,
}

impl Segment {
    /// Position and its derivatives 1–4 at local time `t` ∈ \[0, dur\].
    fn eval(&self, t: f64) -> [f64; 5] {
        let tau = (t / self.dur).clamp(0.0, 1.0);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let dv = self.v_b - self.v_a;
        let big_s = t3 * tau * (2.5 - 3.0 * tau + t2); // ∫s dτ
        let [s, s1, s2, s3, _] = Blend::Quintic.eval(tau);
        let d = self.dur;
        [
            self.q_a + self.v_a * t + dv * d * big_s,
            self.v_a + dv * s,
            dv * s1 / d,
            dv * s2 / (d * d),
            dv * s3 / (d * d * d),
        ]
    }
    fn end_q(&self) -> f64 {
        self.q_a + self.v_a * self.dur + (self.v_b - self.v_a) * self.dur * 0.5
    }
}

/// Excitation of one joint for [`identify_joint`] (§2.6.2's "test motion"): the joint moves, the
/// others hold `q0`. Built by [`excitation`] / [`excitation_at`]; evaluation allocates nothing.
///
/// Profile of the excited joint, from rest at its `q0` to rest at its `q0`: for each speed level
/// v ∈ {0.2, 0.4, 0.6, 0.8} × `velocity_max`, slowest first: down by D at −v, up by 2D at +v, down
/// by D at −v, every start and stop a quintic velocity blend of duration max(1.875 v / 6 rad/s²,
/// 0.15 s) (peak acceleration ≈ 6 rad/s²), the pattern repeated as often as the duration allows
/// with the range |q − q0| ≤ D ≤ min(1 rad, distance to the nearer position limit − 0.05 rad).
/// Velocities, accelerations, jerk and snap are analytic.
#[derive(Clone, Debug, PartialEq)]
pub struct Excitation {
    n: usize,
    joint: usize,
    q0: [f64; MAX_DOF],
    segments: Vec<Segment>,
    duration: f64,
    amplitude: f64,
}

impl Excitation {
    /// The excited joint.
    pub fn joint(&self) -> usize {
        self.joint
    }
    /// D: the largest |q_joint − q0_joint|, rad (m).
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }
    /// The plateau speeds, rad/s (m/s), as fractions of `velocity_max`.
    pub const LEVELS: [f64; 4] = [0.2, 0.4, 0.6, 0.8];
    /// Peak acceleration of the blends aimed at, rad/s² (m/s²).
    pub const ACCELERATION: f64 = 6.0;
    /// Rest at q0 at the start and at the end, s.
    pub const REST: f64 = 0.3;
}

impl JointTrajectory for Excitation {
    fn dof(&self) -> usize {
        self.n
    }
    fn duration(&self) -> f64 {
        self.duration
    }
    fn sample(&self, t: f64) -> trajectory::Sample {
        let mut s = trajectory::Sample { derivs: [[0.0; MAX_DOF]; 5] };
        s.derivs[0] = self.q0;
        let i = self.segments.partition_point(|g| g.t0 <= t);
        if i > 0 {
            let g = &self.segments[i - 1];
            let d = g.eval(t - g.t0);
            for (k, v) in d.iter().enumerate() {
                s.derivs[k][self.joint] = *v;
            }
        }
        s
    }
}

/// [`excitation_at`] with all joints held at 0 (the centre of the excited joint's motion).
pub fn excitation(model: &Model, joint: usize, duration: f64) -> Result<Excitation, IdentifyError> {
    excitation_at(model, joint, &[0.0; MAX_DOF][..model.dof()], duration)
}

/// An [`Excitation`] of `joint` lasting `duration` s around the pose `q0` (rad/m, one entry per
/// joint), within `model.links[joint].limits` (position range and `velocity_max`; a non-positive
/// `velocity_max` counts as 1). Fails when `q0` is outside the limits, the range around it is
/// under 0.2 rad, or the duration is too short for one pattern.
pub fn excitation_at(model: &Model, joint: usize, q0: &[f64], duration: f64) -> Result<Excitation, IdentifyError> {
    let n = model.dof();
    if joint >= n {
        return Err(IdentifyError::JointOutOfRange { joint, dof: n });
    }
    if q0.len() != n {
        return Err(IdentifyError::DofMismatch { got: q0.len(), dof: n });
    }
    let fit = |what| IdentifyError::ExcitationDoesNotFit { joint, what };
    let lim = &model.links[joint].limits;
    let c = q0[joint];
    let vmax = if lim.velocity_max > 0.0 { lim.velocity_max } else { 1.0 };
    let room = (c - lim.position_min).min(lim.position_max - c) - 0.05;
    if !(room >= 0.2) {
        return Err(fit("less than 0.25 rad between q0 and a position limit"));
    }
    let d_max = room.min(1.0);
    let levels: Vec<(f64, f64)> = Excitation::LEVELS
        .iter()
        .map(|f| {
            let v = f * vmax;
            (v, (1.875 * v / Excitation::ACCELERATION).max(0.15))
        })
        .collect();
    let ramps: f64 = levels.iter().map(|(_, tr)| 3.0 * tr).sum();
    let inv_v: f64 = levels.iter().map(|(v, _)| 1.0 / v).sum();
    let pass = |d: f64| ramps + 4.0 * d * inv_v;
    let avail = duration - 2.0 * Excitation::REST;
    let d_min = levels.iter().map(|(v, tr)| v * tr).fold(0.0, f64::max);
    if !(avail >= pass(d_min)) {
        return Err(fit("duration too short for one pattern"));
    }
    let mut passes = (avail / pass(d_max)).ceil().max(1.0) as usize;
    let mut d = (avail / passes as f64 - ramps) / (4.0 * inv_v);
    while d < d_min && passes > 1 {
        passes -= 1;
        d = ((avail / passes as f64 - ramps) / (4.0 * inv_v)).min(d_max);
    }
    let mut segs = Vec::new();
    let mut t = Excitation::REST;
    let mut q = c;
    let mut push = |dur: f64, v_a: f64, v_b: f64, t: &mut f64, q: &mut f64| {
        let g = Segment { t0: *t, dur, q_a: *q, v_a, v_b };
        *q = g.end_q();
        *t += dur;
        segs.push(g);
    };
    for _ in 0..passes {
        for &(v, tr) in &levels {
            let h = d / v - tr;
            for (sgn, hold) in [(-1.0, h), (1.0, 2.0 * h + tr), (-1.0, h)] {
                push(tr, 0.0, sgn * v, &mut t, &mut q);
                if hold > 0.0 {
                    push(hold, sgn * v, sgn * v, &mut t, &mut q);
                }
                push(tr, sgn * v, 0.0, &mut t, &mut q);
            }
        }
    }
    // Final rest (a zero-velocity hold), absorbing rounding of q back onto q0.
    push(Excitation::REST, 0.0, 0.0, &mut t, &mut q);
    let mut q0a = [0.0; MAX_DOF];
    q0a[..n].copy_from_slice(q0);
    Ok(Excitation { n, joint, q0: q0a, segments: segs, duration: t, amplitude: d })
}

// ---------------------------------------------------------------------------------------------
// Identification over the bus, write-back of the identified drive
// ---------------------------------------------------------------------------------------------

/// Settings of [`run_identification`].
#[derive(Clone, Debug)]
pub struct BusOptions {
    /// Length of the excitation ([`excitation`]), s. Default 40.
    pub duration_s: f64,
    /// Controller tracking the excitation (built from the records, nominal friction). Default PB.
    pub controller: crate::control::factory::ControllerKind,
    /// Control rate, Hz. Default 1000.
    pub rate_hz: f64,
    /// Commands in CAN FD frames. Default true.
    pub fd: bool,
    /// Discovery options.
    pub discover: crate::coordinator::discovery::Options,
    /// Signal processing of the identification.
    pub identify: Options,
}

impl Default for BusOptions {
    fn default() -> Self {
        BusOptions {
            duration_s: 40.0,
            controller: crate::control::factory::ControllerKind::Pb,
            rate_hz: 1000.0,
            fd: true,
            discover: crate::coordinator::discovery::Options::default(),
            identify: Options::default(),
        }
    }
}

/// Result of [`run_identification`].
#[derive(Debug)]
pub struct BusIdentification {
    /// The estimate (joint index 0-based).
    pub identified: Identified,
    /// The drive of the joint in the module record the model was built from (before the run).
    pub record_drive: protocol::Drive<f64>,
    /// The discovery made before the run (modules, records, model).
    pub discovery: crate::coordinator::discovery::Discovery,
    /// The report of the excitation run.
    pub report: crate::coordinator::run::RunReport,
    /// Control cycles logged (samples given to [`identify_joint_with`]).
    pub samples: usize,
}

/// Why an identification over the bus or a write-back failed.
#[derive(Debug, thiserror::Error)]
pub enum BusIdentifyError {
    #[error("discovery: {0}")]
    Discover(#[from] crate::coordinator::discovery::DiscoverError),
    #[error("excitation run: {0}")]
    Run(#[from] crate::coordinator::run::RunError),
    #[error("{0}")]
    Identify(#[from] IdentifyError),
    #[error("excitation run stopped: ‖e‖ above the instability threshold at t = {0:.3} s")]
    Unstable(f64),
    #[error("record write: {0}")]
    Write(#[from] crate::coordinator::records::WriteError),
    #[error("bus: {0}")]
    Bus(#[from] crate::coordinator::bus::BusError),
}

/// Identifies joint `joint` (0-based) of the arm behind `link` through the real cyclic loop
/// (§2.6.2): resets the chain's addresses ([`crate::coordinator::discovery::reset_chain`]), discovers it and
/// synthesizes the model, resets it again and runs the [`excitation`] of that joint
/// (`options.duration_s`, the others held at 0) with [`crate::coordinator::run::run`] (approach, enable,
/// cyclic control, safe stop), logs every cycle's [`Sample`] through `Hooks::telemetry` and
/// fits [`identify_joint_with`] at the control period.
pub fn run_identification<B: crate::coordinator::bus::CanBus>(
    link: &mut crate::coordinator::link::Link<B>,
    joint: usize,
    options: &BusOptions,
) -> Result<BusIdentification, BusIdentifyError> {
    use crate::control::trajectory::spec::{CustomTrajectory, TrajectorySpec};
    use crate::coordinator::run::{run, Hooks, RunSpec};
    // The chain may have been discovered before (a run, an earlier identification): modules with
    // an address do not answer a discovery query.
    crate::coordinator::discovery::reset_chain(link)?;
    let discovery = crate::coordinator::discovery::discover(link, &options.discover)?;
    let model = discovery.synthesis.model.clone();
    let exc = excitation(&model, joint, options.duration_s)?;
    crate::coordinator::discovery::reset_chain(link)?;
    // Built once per assembly; `max_reassemblies: 0` makes a change of the chain end the run with
    // an error, so it is never built for another DOF.
    let build = move |_dof: usize| -> Box<dyn JointTrajectory + Send> { Box::new(exc.clone()) };
    let spec = RunSpec {
        controller: options.controller,
        trajectory: TrajectorySpec::Custom(CustomTrajectory(std::sync::Arc::new(build))),
        rate_hz: options.rate_hz,
        fd: options.fd,
        discover: options.discover.clone(),
        max_reassemblies: 0,
        ..RunSpec::default()
    };
    let mut samples: Vec<Sample> = Vec::with_capacity((options.duration_s * options.rate_hz) as usize + 1000);
    let mut sink = |s: &Sample| samples.push(*s);
    let report = run(link, &spec, &mut Hooks { telemetry: Some(&mut sink), ..Hooks::default() })?;
    if let Some(t) = report.unstable_at_s {
        return Err(BusIdentifyError::Unstable(t));
    }
    let dt = crate::coordinator::cyclic::CyclicOptions::for_rate(options.rate_hz, options.fd).period_us as f64 * 1e-6;
    let identified = identify_joint_with(&model, &samples, joint, dt, &options.identify)?;
    Ok(BusIdentification {
        identified,
        record_drive: model.links[joint].drive,
        discovery,
        report,
        samples: samples.len(),
    })
}

/// The record of discovered module holding joint `joint` (0-based) with that joint's drive
/// replaced by `drive` (f32), the revision incremented, and — where the record carries Tab. 3.1
/// bounds that do not contain a new value — the bound widened to it. Returns the module index
/// and the new record.
pub fn record_with_drive(
    discovery: &crate::coordinator::discovery::Discovery,
    joint: usize,
    drive: &protocol::Drive<f64>,
) -> Result<(usize, protocol::ModuleRecord), IdentifyError> {
    let dof = discovery.dof();
    let m = discovery
        .modules
        .iter()
        .find(|m| (m.first_joint as usize..m.first_joint as usize + m.joints as usize).contains(&joint))
        .ok_or(IdentifyError::JointOutOfRange { joint, dof })?;
    let k = joint - m.first_joint as usize;
    let mut rec = m.record.clone();
    let unit = rec
        .units
        .iter_mut()
        .filter(|u| matches!(u, protocol::Unit::Joint { .. }))
        .nth(k)
        .ok_or(IdentifyError::JointOutOfRange { joint, dof })?;
    let protocol::Unit::Joint { unit, bounds, .. } = unit else { unreachable!() };
    let d = &mut unit.drive;
    d.rotor_inertia = drive.rotor_inertia as f32;
    d.viscous = drive.viscous as f32;
    d.coulomb = drive.coulomb as f32;
    if let Some(b) = bounds {
        let widen = |b: &mut protocol::Bound<f32>, v: f32| {
            b.lo = b.lo.min(v);
            b.hi = b.hi.max(v);
        };
        widen(&mut b.drive.rotor_inertia, d.rotor_inertia);
        widen(&mut b.drive.viscous, d.viscous);
        widen(&mut b.drive.coulomb, d.coulomb);
    }
    rec.identity.revision = rec.identity.revision.wrapping_add(1);
    Ok((m.index, rec))
}

/// Writes the identified I_m (= I_eq / σ_r²), β_v and β_c of `id.joint` into the record of the
/// module that holds it ([`record_with_drive`], [`crate::coordinator::records::write_record`]: service
/// mode, download, commit, read-back). Puts that module into NMT pre-operational first (service
/// mode is refused while operational; its drive must be disabled, as after a run's safe stop).
/// Returns the module index and the record read back.
pub fn write_identified<B: crate::coordinator::bus::CanBus>(
    link: &mut crate::coordinator::link::Link<B>,
    discovery: &crate::coordinator::discovery::Discovery,
    id: &Identified,
    options: &crate::coordinator::discovery::Options,
) -> Result<(usize, protocol::ModuleRecord), BusIdentifyError> {
    use protocol::can::nmt::{NmtCommand, NmtCs};
    use protocol::can::Message;
    let joint = id.joint;
    let drive = id.to_drive(
        discovery
            .synthesis
            .model
            .links
            .get(joint)
            .ok_or(IdentifyError::JointOutOfRange { joint, dof: discovery.dof() })?
            .drive,
    );
    let (k, rec) = record_with_drive(discovery, joint, &drive)?;
    let m = &discovery.modules[k];
    link.send(&Message::Nmt(NmtCommand { cs: NmtCs::EnterPreOperational, node: Some(m.address) }))?;
    link.bus_mut().wait_us(5_000);
    let back = crate::coordinator::records::write_record(link, m, &rec, options)?;
    Ok((k, back))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butterworth_has_unit_dc_gain_and_filtfilt_keeps_a_constant() {
        let f = Butterworth2::lowpass(20.0, 1000.0).unwrap();
        assert!(((f.b.iter().sum::<f64>()) / (1.0 + f.a[0] + f.a[1]) - 1.0).abs() < 1e-12);
        let y = f.filtfilt(&[3.25; 500]);
        assert!(y.iter().all(|v| (v - 3.25).abs() < 1e-12));
        let mut z = vec![-1.5; 100];
        f.filter(&mut z);
        assert!(z.iter().all(|v| (v + 1.5).abs() < 1e-12));
    }

    #[test]
    fn filtfilt_passes_a_slow_sine_without_lag_while_the_causal_filter_lags() {
        let (fs, fc, f0) = (1000.0, 20.0, 2.0);
        let w = 2.0 * std::f64::consts::PI * f0;
        let x: Vec<f64> = (0..4000).map(|k| (w * k as f64 / fs).sin()).collect();
        let f = Butterworth2::lowpass(fc, fs).unwrap();
        let y = f.filtfilt(&x);
        let err = x.iter().zip(&y).skip(200).take(3600).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        // |H|² at f0/fc = 0.1 is 1/(1 + 1e-4): amplitude error 1e-4, no phase error.
        assert!(err < 3e-4, "zero-phase error {err}");
        // Correlation lag: the zero-phase output is best aligned at lag 0.
        let corr = |lag: usize| -> f64 { (500..3500).map(|k| x[k] * y[k + lag]).sum() };
        assert!(corr(0) > corr(1) && corr(0) > corr(3));
        let mut c = x.clone();
        f.filter(&mut c);
        let causal_err = x.iter().zip(&c).skip(200).take(3600).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(causal_err > 50.0 * err, "causal {causal_err} vs zero-phase {err}");
        // A sine far above the cutoff is suppressed (|H|² at 10 fc ≈ 1e-4).
        let hi: Vec<f64> = (0..4000).map(|k| (2.0 * std::f64::consts::PI * 200.0 * k as f64 / fs).sin()).collect();
        let yh = f.filtfilt(&hi);
        assert!(yh.iter().skip(200).take(3600).all(|v| v.abs() < 1e-3));
        assert!(Butterworth2::lowpass(500.0, 1000.0).is_err());
    }

    #[test]
    fn central_difference_is_exact_for_a_parabola() {
        let dt = 1e-3;
        let x: Vec<f64> = (0..100).map(|k| 3.0 * (k as f64 * dt).powi(2)).collect();
        let d = central_difference(&x, dt);
        for k in 1..99 {
            assert!((d[k] - 6.0 * k as f64 * dt).abs() < 1e-9);
        }
    }

    #[test]
    fn least_squares_recovers_synthetic_parameters_and_flags_rank_deficiency() {
        let truth = [1.34, 15.68, 7.14];
        let mut phi = Vec::new();
        let mut b = Vec::new();
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let v = (3.0 * t).sin() + 0.3 * (7.0 * t).cos();
            let a = 3.0 * (3.0 * t).cos() - 2.1 * (7.0 * t).sin();
            if v.abs() < 0.05 {
                continue;
            }
            let r = [a, v, v.signum()];
            phi.push(r);
            b.push(r[0] * truth[0] + r[1] * truth[1] + r[2] * truth[2] + 0.01 * rnd());
        }
        let (x, cond) = least_squares3(&phi, &b).unwrap();
        for i in 0..3 {
            assert!((x[i] - truth[i]).abs() < 1e-3 * truth[i], "{x:?}");
        }
        assert!(cond < 100.0);
        // Constant speed: q̇ and sign(q̇) columns parallel, q̈ = 0.
        let flat = vec![[0.0, 0.5, 1.0]; 100];
        assert!(least_squares3(&flat, &[1.0; 100]).is_err());
        let par: Vec<[f64; 3]> = (0..100).map(|k| [k as f64 * 0.01, 0.5, 1.0]).collect();
        assert!(least_squares3(&par, &[1.0; 100]).is_err());
    }

    #[test]
    fn excitation_stays_within_limits_and_has_both_directions_and_several_speeds() {
        let model = crate::dynamics::examples::tab34();
        let mut model = model;
        for l in model.links.iter_mut() {
            l.limits.position_min = -2.0;
            l.limits.position_max = 2.0;
            l.limits.velocity_max = 1.25;
        }
        let e = excitation(&model, 2, 40.0).unwrap();
        assert!((e.duration() - 40.0).abs() < 1e-6, "{}", e.duration());
        let (mut qmin, mut qmax, mut vmin, mut vmax, mut amax) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut prev = e.sample(0.0);
        for k in 1..=40_000 {
            let t = k as f64 * 1e-3;
            let s = e.sample(t);
            for j in [0, 1, 3, 4, 5] {
                assert_eq!(s.derivs[0][j], 0.0);
            }
            let (q, v, a) = (s.derivs[0][2], s.derivs[1][2], s.derivs[2][2]);
            qmin = qmin.min(q);
            qmax = qmax.max(q);
            vmin = vmin.min(v);
            vmax = vmax.max(v);
            amax = amax.max(a.abs());
            // derivatives consistent with the position
            assert!(((q - prev.derivs[0][2]) / 1e-3 - 0.5 * (v + prev.derivs[1][2])).abs() < 1e-3);
            prev = s;
        }
        assert!(qmin > -2.0 && qmax < 2.0 && qmin < -0.3 && qmax > 0.3, "{qmin} {qmax}");
        assert!(vmax <= 1.25 && vmin >= -1.25 && vmax > 0.9 && vmin < -0.9);
        assert!(amax < 6.5 && amax > 3.0, "{amax}");
        let end = e.sample(40.0);
        assert!(end.derivs[0][2].abs() < 1e-9 && end.derivs[1][2].abs() < 1e-12);
        assert!(excitation(&model, 2, 3.0).is_err());
        assert!(matches!(excitation(&model, 9, 30.0), Err(IdentifyError::JointOutOfRange { joint: 9, dof: 6 })));
    }

    #[test]
    fn identify_reports_errors_instead_of_panicking() {
        let model = crate::dynamics::examples::tab34();
        let s = vec![Sample::zero(6); 1000];
        assert!(matches!(identify_joint(&model, &s, 6, 1e-3), Err(IdentifyError::JointOutOfRange { .. })));
        assert!(matches!(identify_joint(&model, &s[..10], 0, 1e-3), Err(IdentifyError::TooFewSamples { .. })));
        // At rest: no sample above the speed threshold.
        assert!(matches!(identify_joint(&model, &s, 1, 1e-3), Err(IdentifyError::TooFewSamples { joint: 1, .. })));
        // Constant speed: rank deficient, naming the joint.
        let mv: Vec<Sample> = (0..1000)
            .map(|k| {
                let mut x = Sample::zero(6);
                x.q[3] = 0.5 * k as f64 * 1e-3;
                x.qd[3] = 0.5;
                x.tau[3] = 3.0;
                x
            })
            .collect();
        let e = identify_joint(&model, &mv, 3, 1e-3).unwrap_err();
        assert!(matches!(e, IdentifyError::RankDeficient { joint: 3, .. }), "{e:?}");
        assert!(e.to_string().contains("joint 3"));
        assert!(identify_joint(&model, &mv, 3, 0.0).is_err());
        assert!(matches!(
            identify_joint(&model, &vec![Sample::zero(2); 100], 0, 1e-3),
            Err(IdentifyError::DofMismatch { .. })
        ));
    }
}
