//! Time derivatives of the link-side dynamics for elastic joints (thesis §4.5): NEA', NEA'' and
//! EJNEA, from one evaluation of the Newton-Euler recursion on second-order Taylor jets.
//!
//! Link side (eq. 4.1a, τ_ext = 0): K(θ − q) = M q̈ + h, with h = C q̇ + D q̇ + g (eq. 4.2).
//! Evaluating NEA on jets `q = (q, q̇, q̈)`, `q̇ = (q̇, q̈, q⁽³⁾)`, `q̈ = (q̈, q⁽³⁾, q⁽⁴⁾)` returns
//! `(M q̈ + h, NEA', NEA'')` with NEA' = M q⁽³⁾ + Ṁ q̈ + ḣ and
//! NEA'' = M q⁽⁴⁾ + 2Ṁ q⁽³⁾ + M̈ q̈ + ḧ.

use super::rnea::{newton_euler, sign0, JointTerms};
use super::{DynModel, LinkParams};
use crate::model::MAX_DOF;
use crate::scalar::Jet2;

/// The jet recursion: `out[i] = (M q̈ + h, NEA', NEA'')_i` with the model's own link parameters
/// and the link damping D of eq. 4.2.
fn link_side_jets(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    q3: &[f64],
    q4: &[f64],
    out: &mut [Jet2; MAX_DOF],
) {
    jets_along(dm, &dm.links, JointTerms::LinkDamping, [q, qd, qdd, q3, q4], out);
}

/// NEA with parameters `params` and joint terms `terms` evaluated on the jets of the trajectory
/// `x = [q, q̇, q̈, q⁽³⁾, q⁽⁴⁾]`: `out[i]` = the torque and its first two time derivatives.
pub(crate) fn jets_along(
    dm: &DynModel,
    params: &[LinkParams<f64>],
    terms: JointTerms,
    x: [&[f64]; 5],
    out: &mut [Jet2; MAX_DOF],
) {
    let n = dm.dof();
    let [q, qd, qdd, q3, q4] = x;
    let z = Jet2::constant(0.0);
    let (mut jq, mut jqd, mut jqdd) = ([z; MAX_DOF], [z; MAX_DOF], [z; MAX_DOF]);
    for i in 0..n {
        jq[i] = Jet2::new(q[i], qd[i], qdd[i]);
        jqd[i] = Jet2::new(qd[i], qdd[i], q3[i]);
        jqdd[i] = Jet2::new(qdd[i], q3[i], q4[i]);
    }
    newton_euler::<false, Jet2, f64, Jet2>(
        dm,
        params,
        &jq[..n],
        &jqd[..n],
        &jqd[..n],
        &jqdd[..n],
        dm.gravity,
        terms,
        &mut out[..n],
    );
}

/// NEA'(q, q̇, q̈, q⁽³⁾) = M q⁽³⁾ + Ṁ q̈ + ḣ (§4.5), N·m/s.
pub fn nea_d1(dm: &DynModel, q: &[f64], qd: &[f64], qdd: &[f64], q3: &[f64], out: &mut [f64]) {
    let mut j = [Jet2::constant(0.0); MAX_DOF];
    let zero = [0.0; MAX_DOF];
    link_side_jets(dm, q, qd, qdd, q3, &zero, &mut j);
    for i in 0..dm.dof() {
        out[i] = j[i].d1;
    }
}

/// NEA''(q, q̇, q̈, q⁽³⁾, q⁽⁴⁾) = M q⁽⁴⁾ + 2Ṁ q⁽³⁾ + M̈ q̈ + ḧ (§4.5), N·m/s².
#[allow(clippy::too_many_arguments)]
pub fn nea_d2(dm: &DynModel, q: &[f64], qd: &[f64], qdd: &[f64], q3: &[f64], q4: &[f64], out: &mut [f64]) {
    let mut j = [Jet2::constant(0.0); MAX_DOF];
    link_side_jets(dm, q, qd, qdd, q3, q4, &mut j);
    for i in 0..dm.dof() {
        out[i] = j[i].d2;
    }
}

/// EJNEA(q, q̇, q̈, q⁽³⁾, q⁽⁴⁾) of §4.5, the motor command of the elastic-joint model (eq. 4.1):
///
/// u = J K⁻¹ NEA'' + (M + J) q̈ + h + f(θ̇),  θ̇ = q̇ + K⁻¹ NEA',
///
/// with J = diag(σ_r² I_m), K the joint stiffnesses, h = C q̇ + D q̇ + g and the drive friction
/// f(θ̇) = β_v θ̇ + β_c sign(θ̇) (sign(0) = 0) evaluated at the motor velocity. A rigid joint
/// (no [`Elasticity`](protocol::Elasticity)) has K⁻¹ = 0, so its row is the rigid NEA's.
#[allow(clippy::too_many_arguments)]
pub fn ejnea(dm: &DynModel, q: &[f64], qd: &[f64], qdd: &[f64], q3: &[f64], q4: &[f64], u: &mut [f64]) {
    let mut j = [Jet2::constant(0.0); MAX_DOF];
    link_side_jets(dm, q, qd, qdd, q3, q4, &mut j);
    let kinv = dm.compliance();
    for (i, l) in dm.links().iter().enumerate() {
        let theta_d = qd[i] + kinv[i] * j[i].d1;
        let f = l.viscous * theta_d + l.coulomb * sign0(theta_d);
        u[i] = l.rotor * (kinv[i] * j[i].d2 + qdd[i]) + j[i].v + f;
    }
}
