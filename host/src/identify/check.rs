//! The offline model check of §2.6.3 / Fig. 2.13: applied torques against the model's prediction.

// Index loops over parallel per-joint arrays read more clearly than zips; `!(x >= a)` is meant:
// it rejects NaN too.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::{process, IdentifyError, Options};
use crate::dynamics::{nea, DynModel, LinkParams};
use crate::model::{Model, MAX_DOF};
use crate::telemetry::Sample;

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
/// and its ratio to the RMS applied torque. All samples are used. On an arm with elastic joints
/// whose log carries the motor side (`/joint_states/motor`), an elastic joint's row compares the
/// measured spring torque τ_e = K(θ − q) with the link side M q̈ + C q̇ + g + D q̇ (Figs. 4.6, 4.9).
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
    let p = process(model, samples, dt, options, true)?;
    if p.last <= p.first {
        return Err(IdentifyError::TooFewSamples { joint: 0, got: 0, need: NEED });
    }
    // The Coulomb terms are added outside the NEA (static at rest). An elastic joint of a log with
    // motor data is checked on its link side (Figs. 4.6, 4.9): measured τ_e = K(θ − q) against
    // M q̈ + C q̇ + g + D q̇ — its row without rotor inertia and drive friction, which act behind the
    // spring.
    let motor = samples.iter().all(|s| s.motor.is_some());
    let mut dm = DynModel::new(model);
    let mut bc = [0.0; MAX_DOF];
    for j in 0..n {
        let l = dm.links()[j];
        let l = if motor && model.links[j].elastic.is_some() {
            LinkParams { coulomb: 0.0, rotor: 0.0, viscous: l.link_damping, ..l }
        } else {
            bc[j] = l.coulomb;
            LinkParams { coulomb: 0.0, ..l }
        };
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
