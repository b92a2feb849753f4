//! The drive-parameter regression of §2.6.2: `[I_eq, β_v, β_c]ᵀ = (ΦᵀΦ)⁻¹Φᵀb` per joint.

// Index loops over parallel per-joint arrays read more clearly than zips; `!(x >= a)` is meant:
// it rejects NaN too.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::{process, IdentifyError, Options};
use crate::dynamics::{nea_rigid, DynModel};
use crate::model::{Model, MAX_DOF};
use crate::telemetry::Sample;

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
    let p = process(model, samples, dt, options, false)?;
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
