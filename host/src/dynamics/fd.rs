//! Forward dynamics by a Cholesky solve of (M + J) q̈ = u − NEA(q, q̇, 0) — the controller side's
//! own; the emulator's plant uses an independent formulation.

use super::{mass_matrix, nea, DynModel, JointMatrix};
use crate::model::MAX_DOF;

/// The matrix handed to [`cholesky_solve`] was not (numerically) positive definite.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("mass matrix not positive definite (pivot {pivot} = {value})")]
pub struct NotPositiveDefinite {
    /// Index of the failing pivot.
    pub pivot: usize,
    /// Its value before the square root.
    pub value: f64,
}

/// Adds the reflected rotor inertias J = diag(σ_r² I_m) to the diagonal of `m` (kg·m²): M + J is
/// the inertia matrix of NEA (Alg. 2 line 28).
pub fn add_rotor_inertia(dm: &DynModel, m: &mut JointMatrix) {
    for (i, l) in dm.links().iter().enumerate() {
        m[i][i] += l.rotor;
    }
}

/// Solves `A x = b` for the symmetric positive definite leading n×n block of `a`, in place:
/// `a`'s lower triangle is overwritten by the Cholesky factor L (A = L Lᵀ), `b` by x.
pub fn cholesky_solve(n: usize, a: &mut JointMatrix, b: &mut [f64]) -> Result<(), NotPositiveDefinite> {
    cholesky_factor(n, a)?;
    cholesky_solve_factored(n, a, b);
    Ok(())
}

/// Overwrites the lower triangle of the symmetric positive definite leading n×n block of `a` by
/// its Cholesky factor L (A = L Lᵀ).
pub fn cholesky_factor(n: usize, a: &mut JointMatrix) -> Result<(), NotPositiveDefinite> {
    assert!(n <= MAX_DOF);
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        // `!(d > 0)` is meant: a NaN pivot is not positive definite either.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(d > 0.0) {
            return Err(NotPositiveDefinite { pivot: j, value: d });
        }
        let ljj = d.sqrt();
        a[j][j] = ljj;
        let inv = 1.0 / ljj;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s * inv;
        }
    }
    Ok(())
}

/// Solves `L Lᵀ x = b` in place, with L in the lower triangle of `l` (from [`cholesky_factor`]).
pub fn cholesky_solve_factored(n: usize, l: &JointMatrix, b: &mut [f64]) {
    assert!(n <= MAX_DOF && b.len() >= n);
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * b[k];
        }
        b[i] = s / l[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k][i] * b[k];
        }
        b[i] = s / l[i][i];
    }
}

/// Forward dynamics: q̈ = (M + J)⁻¹ (u − NEA(q, q̇, 0)), rad/s² (m/s²), for joint forces `u`
/// (N·m, N). The inverse of [`nea`]: `nea(q, q̇, forward_dynamics(q, q̇, u)) = u`.
pub fn forward_dynamics(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    u: &[f64],
    qdd: &mut [f64],
) -> Result<(), NotPositiveDefinite> {
    let n = dm.dof();
    let zero = [0.0; MAX_DOF];
    nea(dm, q, qd, &zero, qdd);
    for i in 0..n {
        qdd[i] = u[i] - qdd[i];
    }
    let mut m = [[0.0; MAX_DOF]; MAX_DOF];
    mass_matrix(dm, q, &mut m);
    add_rotor_inertia(dm, &mut m);
    cholesky_solve(n, &mut m, qdd)
}
