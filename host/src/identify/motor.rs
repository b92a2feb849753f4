//! Motor-side friction of an elastic joint, thesis §4.8.2: the regression
//! (β_v, β_c)ᵀ = (ΦᵀΦ)⁻¹Φᵀb with rows Φ_k = (θ̇_k, sign θ̇_k) and b_k = u_k − τ_e,k − J θ̈_k
//! (eq. 4.1b: J θ̈ + f(θ̇) + τ_e = u), from a run's log with the motor side.

use super::{central_difference, process, Butterworth2, IdentifyError, Options};
use crate::model::Model;
use crate::telemetry::Sample;

/// The motor-side friction of one elastic joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorFriction {
    /// Joint index (0-based).
    pub joint: usize,
    /// β_v, link-referred, N·m·s/rad.
    pub viscous: f64,
    /// β_c, link-referred, N·m.
    pub coulomb: f64,
    /// RMS of the regression's residual, N·m.
    pub rms_residual: f64,
    /// Samples used.
    pub samples: usize,
}

/// Fits β_v, β_c of elastic joint `joint` (0-based) from `samples` (every `dt` s, with the motor
/// side `Sample::motor`): θ, θ̇ and q zero-phase filtered ([`Options::cutoff_hz`]), θ̈ the central
/// difference of the filtered θ̇, τ_e = K(θ − q) with the record's K, J = σ_r² I_m from the model,
/// u the command shifted by [`Options::torque_delay`]; samples with |θ̇| < [`Options::min_speed`]
/// are skipped. Errors name the joint: not elastic, no motor side in the log, too few samples,
/// a rank-deficient regression (the joint never moved both ways).
pub fn identify_motor_friction(
    model: &Model,
    samples: &[Sample],
    joint: usize,
    dt: f64,
    options: &Options,
) -> Result<MotorFriction, IdentifyError> {
    const NEED: usize = 50;
    let n = model.dof();
    if joint >= n {
        return Err(IdentifyError::JointOutOfRange { joint, dof: n });
    }
    let Some(elastic) = model.links[joint].elastic else {
        return Err(IdentifyError::InvalidArgument("the joint is not elastic: its record carries no stiffness K"));
    };
    if samples.len() < NEED {
        return Err(IdentifyError::TooFewSamples { joint, got: samples.len(), need: NEED });
    }
    let Some(theta) = samples.iter().map(|s| s.motor.map(|m| m.theta[joint])).collect::<Option<Vec<f64>>>() else {
        return Err(IdentifyError::InvalidArgument("the log has no motor side (/joint_states/motor)"));
    };
    let theta_d: Vec<f64> = samples.iter().map(|s| s.motor.map_or(0.0, |m| m.theta_d[joint])).collect();
    let p = process(model, samples, dt, options, false)?;
    let f = Butterworth2::lowpass(options.cutoff_hz, 1.0 / dt)?;
    let (th, thd) = (f.filtfilt(&theta), f.filtfilt(&theta_d));
    let thdd = central_difference(&thd, dt);
    let l = &model.links[joint];
    let j = l.drive.gear_ratio * l.drive.gear_ratio * l.drive.rotor_inertia;
    let (mut a, mut c, mut d, mut r0, mut r1, mut used) = (0.0, 0.0, 0.0, 0.0, 0.0, 0usize);
    let mut rows = Vec::new();
    for k in p.first..p.last {
        if thd[k].abs() < options.min_speed {
            continue;
        }
        let (x, s) = (thd[k], thd[k].signum());
        let b = p.u[joint][k] - elastic.stiffness * (th[k] - p.q[joint][k]) - j * thdd[k];
        a += x * x;
        c += x * s;
        d += s * s;
        r0 += x * b;
        r1 += s * b;
        used += 1;
        rows.push((x, s, b));
    }
    if used < NEED {
        return Err(IdentifyError::TooFewSamples { joint, got: used, need: NEED });
    }
    let det = a * d - c * c;
    let scale = (a * d).max(f64::MIN_POSITIVE);
    if det.is_nan() || det / scale <= 1e-9 {
        return Err(IdentifyError::RankDeficient { joint, condition: scale / det.abs().max(f64::MIN_POSITIVE) });
    }
    let viscous = (d * r0 - c * r1) / det;
    let coulomb = (a * r1 - c * r0) / det;
    let rss: f64 = rows.iter().map(|(x, s, b)| (b - viscous * x - coulomb * s).powi(2)).sum();
    Ok(MotorFriction { joint, viscous, coulomb, rms_residual: (rss / used as f64).sqrt(), samples: used })
}
