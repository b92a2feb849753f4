//! Seeded sampling estimates of the uncertainty bounds that the classical robust controllers of
//! thesis §3.5 need: the constants B_m, B_M, α_cr, η_cr, Q_M of the classical robust control law
//! (§3.5.1, [`CrBounds`], used by [`ClassicalRobust`](super::ClassicalRobust)) and β₀ … β₃ of the
//! r-α tracker (§3.5.2, [`RaBounds`], used by [`RAlphaTracker`](super::RAlphaTracker)).
//!
//! The thesis obtains them "by a sampling procedure … using 10⁵ samples": states (q, q̇) are drawn
//! uniformly from a box ([`SampleSpace`], default 0 ≤ q_i ≤ 2π, 0 ≤ q̇_i ≤ π) and parameter vectors Δ
//! uniformly from the model's interval bounds \[Δ\] ([`DynModel::bounds`]; Δ = Δ₀ without bounds),
//! and each bound is the extreme value seen. These are **estimates from inside**: a sampled maximum
//! never exceeds the true supremum (nor a sampled minimum undercuts the true infimum), so the
//! numbers are slightly optimistic; a caller that needs a guaranteed bound should add a margin.
//! That conservatism problem — bounds over the whole reachable state space, obtained offline — is
//! exactly what the thesis's interval-arithmetic controllers avoid.
//!
//! M always means the joint-space inertia of [`nea`]: the links' M(q, Δ) ([`mass_matrix`]) plus the
//! reflected rotor inertias J ([`add_rotor_inertia`]); n(q, q̇, Δ) = C q̇ + f(q̇) + g = NEA(q, q̇, 0).
//! Norms are Euclidean for vectors and spectral (largest singular value) for matrices.
//!
//! This is offline design code: it allocates freely (nalgebra's dynamic matrices for the
//! eigenvalues and singular values) and is never called on the cyclic path.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use crate::control::trajectory::Sample;
use crate::dynamics::{
    add_rotor_inertia, coriolis_matrix, gravity, joint_matrix, mass_matrix, nea, nea_rigid, DynModel, JointMatrix,
    LinkParams,
};
use crate::interval::Interval;
use crate::model::MAX_DOF;
use core::f64::consts::PI;
use nalgebra::DMatrix;

/// A small seeded pseudo-random generator: SplitMix64 (Steele, Lea & Flood 2014).
///
/// Written here rather than taken from `rand`: `rand` is in Cargo.lock only as a dev-dependency of
/// proptest, not a dependency of this crate, and a 10-line generator whose sequence is fixed by this
/// file keeps the estimates reproducible bit for bit across dependency upgrades. (The emulator's
/// `sim::noise::SplitMix64` is the same algorithm, but `sim` is linked only with the `emulator`
/// feature, and bound estimation must work without it.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator whose sequence is determined by `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in \[0, 1) (53 random mantissa bits).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in \[lo, hi\] (exactly `lo` when `lo == hi`; one draw is consumed either way, so
    /// the sequence does not depend on which bounds are degenerate).
    pub fn uniform(&mut self, x: Interval) -> f64 {
        let u = self.unit();
        if x.lo == x.hi {
            x.lo
        } else {
            x.lo + (x.hi - x.lo) * u
        }
    }
}

/// The box of joint states the bounds are estimated over (thesis §3.5.1): q_i ∈ `q[i]`,
/// q̇_i ∈ `qd[i]`, i = 0..N, in rad and rad/s (m and m/s for prismatic joints).
#[derive(Clone, Debug, PartialEq)]
pub struct SampleSpace {
    /// Joint position range per joint, rad (m).
    pub q: Vec<Interval>,
    /// Joint velocity range per joint, rad/s (m/s).
    pub qd: Vec<Interval>,
}

impl SampleSpace {
    /// The box of §3.5.1 for N joints: 0 ≤ q_i ≤ 2π rad, 0 ≤ q̇_i ≤ π rad/s.
    ///
    /// (Only non-negative velocities, as printed; for a model without friction this loses nothing,
    /// since C(q, q̇) q̇ is even in q̇.)
    pub fn thesis(n: usize) -> Self {
        SampleSpace { q: vec![Interval::new(0.0, 2.0 * PI); n], qd: vec![Interval::new(0.0, PI); n] }
    }
    /// Number of joints N.
    pub fn dof(&self) -> usize {
        self.q.len()
    }
}

/// The constants of the classical robust control law, thesis §3.5.1 (SI units):
///
/// * 0 < B_m ≤ ‖M(q, Δ)⁻¹‖ ≤ B_M for all q, Δ ∈ \[Δ\];
/// * ‖I − M(q, Δ)⁻¹ M₀(q)‖ ≤ α_cr ≤ 1;
/// * ‖n₀(q, q̇) − n(q, q̇, Δ)‖ < η_cr;
/// * max ‖q̈_d‖ < Q_M.
///
/// Note on the thesis's printed values for the two-link arm of Tab. 3.2 (B_m = 0.029, B_M = 1.158):
/// B_M ≈ 1/min λ_min(M) as it should be, but B_m ≈ 1/max λ_max(M) = min λ_min(M⁻¹), the smallest
/// *eigenvalue* of M⁻¹, not the smallest *norm* ‖M⁻¹‖ = 1/λ_min(M) (≈ 0.207). [`estimate_cr_bounds`]
/// computes the definition; the control law uses only B_M. Both, and β₀, β₁ of [`RaBounds`], fit
/// eq. 3.41 as printed, with m₁lc₁ (= 5) where m₁lc₁² (= 2.5) belongs; with the physically right
/// term, which the host's model computes, B_M = 1.516, β₀ = 0.660, β₁ = 32.37.
///
/// Sampled estimates come from inside: on that arm 10⁵ samples give η_cr ≈ 12 % and α_cr ≈ 1 %
/// below values the closed form actually attains (140.7 N·m, 0.993), and the thesis's η_cr = 128.35,
/// α_cr = 0.977 are below them too (see this module's tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrBounds {
    /// B_m: lower bound of ‖M⁻¹‖, 1/(kg·m²).
    pub b_m: f64,
    /// B_M: upper bound of ‖M⁻¹‖ (= 1/min λ_min(M)), 1/(kg·m²).
    pub b_big_m: f64,
    /// α_cr: bound of ‖I − M⁻¹M₀‖, dimensionless, < 1 for the law to exist.
    pub alpha: f64,
    /// η_cr: bound of ‖n₀(q, q̇) − n(q, q̇, Δ)‖, N·m.
    pub eta: f64,
    /// Q_M: bound of ‖q̈_d‖ along the reference, rad/s².
    pub q_m: f64,
}

impl CrBounds {
    /// The values printed in §3.5.1 for the two-link arm of Tab. 3.2 and the trajectory of eq. 3.44.
    pub const THESIS_PLANAR2: CrBounds = CrBounds { b_m: 0.029, b_big_m: 1.158, alpha: 0.977, eta: 128.35, q_m: 10.3 };
}

/// The uncertainty bounds of the r-α tracker, thesis §3.5.2 (Zenieh & Corless \[120\]), SI units:
///
/// * λ_min(M(q, Δ)) ≥ β₀ > 0, λ_max(M(q, Δ)) ≤ β₁;
/// * ‖C(q, q̇, Δ)‖ ≤ β₂ ‖q̇‖, via β₂ ≥ √(Σ_i ‖L_i(q, Δ)‖²) where y_i = q̇ᵀ L_i v for y = C(q, q̇, Δ) v;
/// * ‖g(q, Δ) − d‖ ≤ β₃ for every disturbance d in the box |d_i| ≤ d_max.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaBounds {
    /// β₀: lower bound of λ_min(M), kg·m².
    pub beta0: f64,
    /// β₁: upper bound of λ_max(M), kg·m².
    pub beta1: f64,
    /// β₂: bound of ‖C(q, q̇)‖/‖q̇‖, kg·m² (N·m·s²/rad²).
    pub beta2: f64,
    /// β₃: bound of ‖g(q) (+ f(q̇)) − d‖, N·m.
    pub beta3: f64,
}

impl RaBounds {
    /// The values printed in §3.5.2 for the two-link arm of Tab. 3.2 (d_max = 10/√2 N·m).
    pub const THESIS_PLANAR2: RaBounds = RaBounds { beta0: 0.86, beta1: 34.27, beta2: 9.95, beta3: 210.65 };
}

/// Draws one parameter vector Δ uniformly from `dm`'s bounds \[Δ\] into `sample` (a clone of `dm`):
/// every bounded parameter independently, the inertia tensor's upper triangle drawn and mirrored so
/// it stays symmetric; the link-side damping stays nominal. Without bounds, leaves Δ = Δ₀.
///
/// # Panics
/// If a bound is not finite.
pub fn sample_params(dm: &DynModel, rng: &mut SplitMix64, sample: &mut DynModel) {
    let Some(bounds) = dm.bounds() else { return };
    for (i, b) in bounds.iter().enumerate() {
        let mut p: LinkParams<f64> = dm.links()[i];
        let mut u = |x: Interval| {
            assert!(x.lo.is_finite() && x.hi.is_finite(), "link {i}: unbounded parameter interval {x:?}");
            rng.uniform(x)
        };
        p.mass = u(b.mass);
        for k in 0..3 {
            p.com[k] = u(b.com[k]);
        }
        for r in 0..3 {
            for c in r..3 {
                p.inertia[r][c] = u(b.inertia[r][c]);
                p.inertia[c][r] = p.inertia[r][c];
            }
        }
        p.viscous = u(b.viscous);
        p.coulomb = u(b.coulomb);
        p.rotor = u(b.rotor);
        sample.set_link_params(i, p);
    }
}

/// Draws (q, q̇) uniformly from `space`.
fn sample_state(space: &SampleSpace, rng: &mut SplitMix64, q: &mut [f64; MAX_DOF], qd: &mut [f64; MAX_DOF]) {
    for i in 0..space.dof() {
        q[i] = rng.uniform(space.q[i]);
    }
    for i in 0..space.dof() {
        qd[i] = rng.uniform(space.qd[i]);
    }
}

/// M + J of `dm` at `q` as an n×n nalgebra matrix, kg·m².
fn inertia(dm: &DynModel, q: &[f64]) -> DMatrix<f64> {
    let n = dm.dof();
    let mut m = joint_matrix();
    mass_matrix(dm, &q[..n], &mut m);
    add_rotor_inertia(dm, &mut m);
    to_dmatrix(n, &m)
}

fn to_dmatrix(n: usize, m: &JointMatrix) -> DMatrix<f64> {
    DMatrix::from_fn(n, n, |r, c| m[r][c])
}

/// (λ_min, λ_max) of a symmetric matrix.
fn eig_range(m: &DMatrix<f64>) -> (f64, f64) {
    let ev = m.clone().symmetric_eigenvalues();
    (ev.min(), ev.max())
}

/// The spectral norm (largest singular value).
pub fn spectral_norm(m: &DMatrix<f64>) -> f64 {
    m.singular_values().max()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The start of both estimators: the joint count (checked against `space`), the seeded PRNG
/// and the model that each sample overwrites.
fn start_sampling(dm: &DynModel, space: &SampleSpace, seed: u64) -> (usize, SplitMix64, DynModel) {
    let n = dm.dof();
    assert_eq!(space.dof(), n, "sample space for {} joints, model has {n}", space.dof());
    (n, SplitMix64::new(seed), dm.clone())
}

/// Estimates the constants of §3.5.1 from `samples` draws of (q, q̇) ∈ `space` and Δ ∈ \[Δ\]
/// (seeded by `seed`); Q_M is the caller's `qdd_d_max` (rad/s², e.g. from [`max_norm_qdd`]).
///
/// B_m, B_M are the extremes of ‖M⁻¹‖ = 1/λ_min(M + J), α_cr the largest ‖I − M⁻¹M₀‖ and η_cr the
/// largest ‖NEA₀(q, q̇, 0) − NEA_Δ(q, q̇, 0)‖ seen. A sample whose M is not positive definite (a
/// non-physical Δ in a box-shaped \[Δ\]) gives B_M = α = ∞.
///
/// # Panics
/// If `space` does not have `dm.dof()` joints, or a bound of \[Δ\] is not finite.
pub fn estimate_cr_bounds(dm: &DynModel, space: &SampleSpace, qdd_d_max: f64, samples: usize, seed: u64) -> CrBounds {
    let (n, mut rng, mut sample) = start_sampling(dm, space, seed);
    let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    let zero = [0.0; MAX_DOF];
    let (mut n0, mut nd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    let mut b = CrBounds { b_m: f64::INFINITY, b_big_m: 0.0, alpha: 0.0, eta: 0.0, q_m: qdd_d_max };
    for _ in 0..samples {
        sample_state(space, &mut rng, &mut q, &mut qd);
        sample_params(dm, &mut rng, &mut sample);
        let m0 = inertia(dm, &q);
        let m = inertia(&sample, &q);
        let (lmin, _) = eig_range(&m);
        let inv_norm = if lmin > 0.0 { 1.0 / lmin } else { f64::INFINITY };
        b.b_m = b.b_m.min(inv_norm);
        b.b_big_m = b.b_big_m.max(inv_norm);
        let alpha = match m.clone().cholesky() {
            Some(ch) => spectral_norm(&(DMatrix::identity(n, n) - ch.solve(&m0))),
            None => f64::INFINITY,
        };
        b.alpha = b.alpha.max(alpha);
        nea(dm, &q[..n], &qd[..n], &zero[..n], &mut n0[..n]);
        nea(&sample, &q[..n], &qd[..n], &zero[..n], &mut nd[..n]);
        let diff: f64 = (0..n).map(|i| (n0[i] - nd[i]).powi(2)).sum::<f64>().sqrt();
        b.eta = b.eta.max(diff);
    }
    b
}

/// The matrices L_i(q, Δ) of §3.5.2 (Zenieh & Corless): y_i = q̇ᵀ L_i v for y = C(q, q̇, Δ) v.
/// C of [`coriolis_matrix`] is linear in q̇, so L_i\[j\]\[k\] = C(q, e_j)\[i\]\[k\]. Returns N
/// matrices N×N, kg·m².
pub fn coriolis_forms(dm: &DynModel, q: &[f64]) -> Vec<DMatrix<f64>> {
    let n = dm.dof();
    let mut l = vec![DMatrix::zeros(n, n); n];
    let mut ej = [0.0; MAX_DOF];
    let mut c = joint_matrix();
    for j in 0..n {
        ej[j] = 1.0;
        coriolis_matrix(dm, &q[..n], &ej[..n], &mut c);
        ej[j] = 0.0;
        for (i, li) in l.iter_mut().enumerate() {
            for k in 0..n {
                li[(j, k)] = c[i][k];
            }
        }
    }
    l
}

/// Estimates β₀ … β₃ of §3.5.2 from `samples` draws of (q, q̇) ∈ `space` and Δ ∈ \[Δ\] (seeded by
/// `seed`), for disturbances in the box |d_i| ≤ `d_max` (N·m; the thesis's ‖d‖ ≤ 10 read as
/// d_max = 10/√2).
///
/// β₀ = min λ_min(M + J), β₁ = max λ_max(M + J), β₂ = max √(Σ_i ‖L_i‖²) ([`coriolis_forms`]);
/// β₃ = max ‖g − d‖ over the box, attained at the vertex d = −d_max sign(g): √(Σ (|g_i| + d_max)²).
/// For a model with drive friction, f(q̇, Δ) at the sampled q̇ is added to g (the r-α law has no
/// other term that could cover it); without friction (the thesis's arm) q̇ plays no part.
///
/// # Panics
/// If `space` does not have `dm.dof()` joints, or a bound of \[Δ\] is not finite.
pub fn estimate_ra_bounds(dm: &DynModel, space: &SampleSpace, d_max: f64, samples: usize, seed: u64) -> RaBounds {
    let (n, mut rng, mut sample) = start_sampling(dm, space, seed);
    let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    let zero = [0.0; MAX_DOF];
    let (mut g, mut t_drive, mut t_rigid) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
    let mut b = RaBounds { beta0: f64::INFINITY, beta1: 0.0, beta2: 0.0, beta3: 0.0 };
    for _ in 0..samples {
        sample_state(space, &mut rng, &mut q, &mut qd);
        sample_params(dm, &mut rng, &mut sample);
        let (lmin, lmax) = eig_range(&inertia(&sample, &q));
        b.beta0 = b.beta0.min(lmin);
        b.beta1 = b.beta1.max(lmax);
        let l2: f64 = coriolis_forms(&sample, &q).iter().map(|l| spectral_norm(l).powi(2)).sum();
        b.beta2 = b.beta2.max(l2.sqrt());
        gravity(&sample, &q[..n], &mut g[..n]);
        nea(&sample, &q[..n], &qd[..n], &zero[..n], &mut t_drive[..n]);
        nea_rigid(&sample, &q[..n], &qd[..n], &zero[..n], &mut t_rigid[..n]);
        let worst: f64 = (0..n).map(|i| ((g[i] + t_drive[i] - t_rigid[i]).abs() + d_max).powi(2)).sum::<f64>().sqrt();
        b.beta3 = b.beta3.max(worst);
    }
    b
}

/// Q_M of §3.5.1 for a reference: max ‖q̈_d(t)‖ over its first `n` joints at t = 0, dt, 2dt, … ≤
/// `t_end` (s), rad/s².
pub fn max_norm_qdd(reference: &dyn Fn(f64) -> Sample, n: usize, t_end: f64, dt: f64) -> f64 {
    assert!(dt > 0.0, "time step {dt} s");
    let steps = (t_end / dt).round() as usize;
    (0..=steps).map(|k| norm(&reference(k as f64 * dt).derivs[2][..n])).fold(0.0, f64::max)
}

#[cfg(test)]
pub(crate) mod tests {
    //! Also the shared test bed of §3.5 for the controllers' tests: the reference of eq. 3.44, the
    //! "true" plant at the upper corner of \[Δ\] and the closed loop.
    use super::*;
    use crate::control::JointController;
    use crate::dynamics::examples::planar2;
    use crate::dynamics::forward_dynamics;

    /// s(t) = sin(πt/2) sin(πt) = ½(cos at − cos 3at), a = π/2, and its first two derivatives.
    fn s_eq_3_44(t: f64) -> [f64; 3] {
        let a = PI / 2.0;
        let (c1, c3) = ((a * t).cos(), (3.0 * a * t).cos());
        let (s1, s3) = ((a * t).sin(), (3.0 * a * t).sin());
        [0.5 * (c1 - c3), 0.5 * (-a * s1 + 3.0 * a * s3), 0.5 * (-a * a * c1 + 9.0 * a * a * c3)]
    }

    /// The test trajectory of eq. 3.44: q_d = (π/4 s, −π/8 s), with q̇_d, q̈_d.
    pub(crate) fn eq_3_44(t: f64) -> Sample {
        let s = s_eq_3_44(t);
        let mut r = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        for k in 0..3 {
            r.derivs[k][0] = PI / 4.0 * s[k];
            r.derivs[k][1] = -PI / 8.0 * s[k];
        }
        r
    }

    /// planar2 with the "real" link-2 parameters of §3.5 (the upper corner of \[Δ\]): m₂ = 10 kg,
    /// I₂ = 25/12 kg·m² about z at the COM, lc₂ = 0.525 m.
    pub(crate) fn upper_corner_plant() -> DynModel {
        let mut dm = DynModel::new(&planar2());
        let mut p = dm.links()[1];
        p.mass = 10.0;
        p.com[0] = 0.525 - 1.0;
        p.inertia[2][2] = 25.0 / 12.0;
        dm.set_link_params(1, p);
        dm
    }

    /// Result of [`track_eq_3_44`].
    #[derive(Debug)]
    pub(crate) struct Run {
        /// max ‖e‖ for t ≥ 1 s, rad.
        pub e_after_1s: f64,
        /// max ‖e‖ for t ≥ 2 s, rad.
        pub e_after_2s: f64,
        /// max ‖u‖ over the run, N·m.
        pub u_max: f64,
        /// max ‖u(t_k) − u(t_{k−1})‖ for t ≥ 1 s, N·m.
        pub du_max: f64,
    }

    /// Closed loop of `c` on [`upper_corner_plant`] along eq. 3.44 from q(0) = (0.02, −0.02),
    /// q̇(0) = 0: control sampled every `dt` (zero-order hold), plant integrated by RK4 over the
    /// same step with the host's own [`forward_dynamics`], for `t_end` s.
    pub(crate) fn track_eq_3_44(c: &mut dyn JointController, dt: f64, t_end: f64) -> Run {
        let plant = upper_corner_plant();
        let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        q[0] = 0.02;
        q[1] = -0.02;
        let mut tau = [0.0; MAX_DOF];
        let mut prev = [0.0; MAX_DOF];
        let mut run = Run { e_after_1s: 0.0, e_after_2s: 0.0, u_max: 0.0, du_max: 0.0 };
        let acc = |q: &[f64; MAX_DOF], qd: &[f64; MAX_DOF], tau: &[f64; MAX_DOF]| {
            let mut a = [0.0; MAX_DOF];
            forward_dynamics(&plant, &q[..2], &qd[..2], &tau[..2], &mut a[..2]).unwrap();
            a
        };
        let steps = (t_end / dt).round() as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            let r = eq_3_44(t);
            c.step(&q, &qd, &r, dt, &mut tau);
            let e = ((r.derivs[0][0] - q[0]).powi(2) + (r.derivs[0][1] - q[1]).powi(2)).sqrt();
            if t >= 1.0 {
                run.e_after_1s = run.e_after_1s.max(e);
                if t >= 2.0 {
                    run.e_after_2s = run.e_after_2s.max(e);
                }
                run.du_max = run.du_max.max(((tau[0] - prev[0]).powi(2) + (tau[1] - prev[1]).powi(2)).sqrt());
            }
            run.u_max = run.u_max.max(norm(&tau[..2]));
            prev = tau;
            // RK4 on (q, q̇) with the torque held.
            let shift = |x: &[f64; MAX_DOF], d: &[f64; MAX_DOF], h: f64| {
                let mut y = *x;
                for i in 0..2 {
                    y[i] += h * d[i];
                }
                y
            };
            let k1v = qd;
            let k1a = acc(&q, &qd, &tau);
            let k2v = shift(&qd, &k1a, dt / 2.0);
            let k2a = acc(&shift(&q, &k1v, dt / 2.0), &k2v, &tau);
            let k3v = shift(&qd, &k2a, dt / 2.0);
            let k3a = acc(&shift(&q, &k2v, dt / 2.0), &k3v, &tau);
            let k4v = shift(&qd, &k3a, dt);
            let k4a = acc(&shift(&q, &k3v, dt), &k4v, &tau);
            for i in 0..2 {
                q[i] += dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
                qd[i] += dt / 6.0 * (k1a[i] + 2.0 * k2a[i] + 2.0 * k3a[i] + k4a[i]);
            }
        }
        run
    }

    /// Closed form of eq. 3.41 (with m₁ lc₁², the physically right term; the thesis prints m₁ lc₁)
    /// for link 1 of Tab. 3.2 and link-2 parameters (m₂, I₂, lc₂): (M11, M12, M22).
    fn m_closed(q2: f64, m2: f64, i2: f64, lc2: f64, m1_lc1_term: f64) -> [f64; 3] {
        let (i1, l1) = (10.0 / 12.0, 1.0);
        let c2 = q2.cos();
        [
            i1 + i2 + m1_lc1_term + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2),
            i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2),
            i2 + m2 * lc2 * lc2,
        ]
    }

    /// (λ_min, λ_max) of the symmetric 2×2 (M11, M12, M22).
    fn eig2(m: [f64; 3]) -> (f64, f64) {
        let (h, d) = ((m[0] + m[2]) / 2.0, (((m[0] - m[2]) / 2.0).powi(2) + m[1] * m[1]).sqrt());
        (h - d, h + d)
    }

    /// Extremes of λ_min and λ_max of the closed-form M over q₂ and \[Δ\] of Tab. 3.2:
    /// (min λ_min, max λ_min, max λ_max).
    ///
    /// λ_max is convex in M and M is affine in cos q₂, m₂, I₂ and (for m₂ > 0) matrix-convex in
    /// lc₂, so max λ_max is attained at a vertex with q₂ ∈ {0, π}: the vertices are searched
    /// exactly. λ_min is concave, so its minimum over the affine directions (cos q₂, m₂, I₂) lies on
    /// their vertices, but lc₂ is gridded; its maximum is gridded in every direction.
    fn closed_form_lambda_extremes(m1_lc1_term: f64) -> (f64, f64, f64) {
        let grid = |lo: f64, hi: f64, k: usize| (0..=k).map(move |j| lo + (hi - lo) * j as f64 / k as f64);
        let (mut min_lmin, mut max_lmin, mut max_lmax) = (f64::INFINITY, 0.0f64, 0.0f64);
        for q2 in grid(0.0, PI, 360) {
            for m2 in grid(5.0, 10.0, 20) {
                for i2 in grid(10.0 / 12.0, 25.0 / 12.0, 20) {
                    for lc2 in grid(0.5, 0.525, 20) {
                        let (lmin, lmax) = eig2(m_closed(q2, m2, i2, lc2, m1_lc1_term));
                        min_lmin = min_lmin.min(lmin);
                        max_lmin = max_lmin.max(lmin);
                        max_lmax = max_lmax.max(lmax);
                    }
                }
            }
        }
        (min_lmin, max_lmin, max_lmax)
    }

    /// n = C q̇ + g of the closed form eqs. 3.42–3.43 (link 1 of Tab. 3.2, link 2 (m₂, lc₂)), N·m.
    fn n_closed(q: [f64; 2], qd: [f64; 2], m2: f64, lc2: f64) -> [f64; 2] {
        let (m1, lc1, l1, g) = (10.0, 0.5, 1.0, 9.81);
        let h = m2 * l1 * lc2 * q[1].sin();
        let c = [-h * qd[1] * qd[0] - h * (qd[0] + qd[1]) * qd[1], h * qd[0] * qd[0]];
        let g2 = m2 * lc2 * g * (q[0] + q[1]).cos();
        [c[0] + (m1 * lc1 + m2 * l1) * g * q[0].cos() + g2, c[1] + g2]
    }

    /// Largest ‖n₀ − n‖ of the closed form over a grid of the §3.5.1 box, and where: (value, q, q̇,
    /// m₂, lc₂). n₀ − n is affine in (m₂, m₂ lc₂) and the norm convex, so the four corners of
    /// \[m₂\] × \[lc₂\] suffice for Δ (I₂ does not enter n); (q, q̇) is gridded.
    fn closed_form_eta() -> (f64, [f64; 2], [f64; 2], f64, f64) {
        let k = 48;
        let mut worst = (0.0, [0.0; 2], [0.0; 2], 0.0, 0.0);
        for a in 0..k {
            for b in 0..k {
                let q = [2.0 * PI * a as f64 / k as f64, 2.0 * PI * b as f64 / k as f64];
                for c in 0..=12 {
                    for d in 0..=12 {
                        let qd = [PI * c as f64 / 12.0, PI * d as f64 / 12.0];
                        let n0 = n_closed(q, qd, 5.0, 0.5);
                        for (m2, lc2) in [(5.0, 0.5), (5.0, 0.525), (10.0, 0.5), (10.0, 0.525)] {
                            let nd = n_closed(q, qd, m2, lc2);
                            let v = (n0[0] - nd[0]).hypot(n0[1] - nd[1]);
                            if v > worst.0 {
                                worst = (v, q, qd, m2, lc2);
                            }
                        }
                    }
                }
            }
        }
        worst
    }

    /// Largest ‖I − M⁻¹M₀‖ of the closed form eq. 3.41 over a grid of q₂ and \[Δ\].
    fn closed_form_alpha() -> f64 {
        let grid = |lo: f64, hi: f64, k: usize| (0..=k).map(move |j| lo + (hi - lo) * j as f64 / k as f64);
        let mut worst: f64 = 0.0;
        for q2 in grid(0.0, PI, 180) {
            let m0 = m_closed(q2, 5.0, 10.0 / 12.0, 0.5, 2.5);
            for m2 in grid(5.0, 10.0, 10) {
                for i2 in grid(10.0 / 12.0, 25.0 / 12.0, 10) {
                    for lc2 in grid(0.5, 0.525, 5) {
                        let m = m_closed(q2, m2, i2, lc2, 2.5);
                        let det = m[0] * m[2] - m[1] * m[1];
                        // X = I − M⁻¹M₀ with M⁻¹ = [[m22, −m12], [−m12, m11]]/det.
                        let x = [
                            1.0 - (m[2] * m0[0] - m[1] * m0[1]) / det,
                            -(m[2] * m0[1] - m[1] * m0[2]) / det,
                            -(-m[1] * m0[0] + m[0] * m0[1]) / det,
                            1.0 - (-m[1] * m0[1] + m[0] * m0[2]) / det,
                        ];
                        let f2: f64 = x.iter().map(|v| v * v).sum();
                        let dx = x[0] * x[3] - x[1] * x[2];
                        worst = worst.max(((f2 + (f2 * f2 - 4.0 * dx * dx).max(0.0).sqrt()) / 2.0).sqrt());
                    }
                }
            }
        }
        worst
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b) / b
    }

    /// The estimates of §3.5.1–3.5.2 on the thesis's arm against extremes computed independently
    /// from the closed form eqs. 3.41–3.43, printed next to the thesis's numbers.
    ///
    /// A sampled extreme lies inside the true range (asserted exactly where the true extreme is
    /// known exactly); how close 10⁵ uniform samples come is statistics. Measured over seeds 1–10
    /// (10⁵ samples): β₁ −0.65 … −1.68 % (seed 1, used here, is the worst; 10⁶ samples: −0.37 %),
    /// β₀ +0.25 … +0.85 %, η_cr −8 … −16 % of the value attained at the closed form's grid maximum
    /// (10⁶ samples: −8.5 %): the sampled η_cr is *not* a bound. The tolerances below are set from
    /// that spread.
    #[test]
    fn planar2_bounds_from_1e5_samples_approach_the_closed_form_extremes() {
        let dm = DynModel::new(&planar2());
        let space = SampleSpace::thesis(2);
        let q_m = max_norm_qdd(&eq_3_44, 2, 4.0, 1e-3);
        let cr = estimate_cr_bounds(&dm, &space, q_m, 100_000, 1);
        let d_max = 10.0 / 2f64.sqrt();
        let ra = estimate_ra_bounds(&dm, &space, d_max, 100_000, 1);
        let (tc, tr) = (CrBounds::THESIS_PLANAR2, RaBounds::THESIS_PLANAR2);

        // Independent extremes from the closed form: with m₁lc₁² (= 2.5, physically right, what
        // the host's model computes) and with m₁lc₁ (= 5, eq. 3.41 as printed).
        let (min_lmin, max_lmin, max_lmax) = closed_form_lambda_extremes(10.0 * 0.5 * 0.5);
        let (min_lmin_pr, max_lmin_pr, max_lmax_pr) = closed_form_lambda_extremes(10.0 * 0.5);
        let h_max = 10.0 * 1.0 * 0.525; // max |m₂ l₁ lc₂ sin q₂|
                                        // L₁ = h [[0, −1], [−1, −1]] (norm φ|h|, φ the golden ratio), L₂ = h [[1, 0], [0, 0]].
        let beta2_true = h_max * (((1.0 + 5f64.sqrt()) / 2.0).powi(2) + 1.0).sqrt();
        // |g₁|, |g₂| are largest together, at q = 0 with m₂, lc₂ at their upper ends.
        let (g1, g2) = ((10.0 * 0.5 + 10.0 * 1.0 + 10.0 * 0.525) * 9.81, 10.0 * 0.525 * 9.81);
        let beta3_true = (g1 + d_max).hypot(g2 + d_max);
        let (eta_grid, q_w, qd_w, m2_w, lc2_w) = closed_form_eta();
        // A guaranteed upper bound of ‖n₀ − n‖ term by term: |Δ(m₂l₁ + m₂lc₂)| g, |Δ(m₂lc₂)| g,
        // |Δh| (q̇₁q̇₂ + (q̇₁ + q̇₂)q̇₂) ≤ 2.75·3π², |Δh| q̇₁² ≤ 2.75π².
        let eta_upper = (7.75 * 9.81 + 2.75 * 3.0 * PI * PI).hypot(2.75 * 9.81 + 2.75 * PI * PI);
        let alpha_grid = closed_form_alpha();
        let a = PI / 2.0;
        // max |s̈| = a²/2 · max |36c³ − 28c| (c = cos at) = a²/2 · 56/3 √(7/27).
        let q_m_true = (PI / 4.0).hypot(PI / 8.0) * a * a / 2.0 * 56.0 / 3.0 * (7.0f64 / 27.0).sqrt();

        eprintln!("         estimate   thesis   closed form   closed form with m₁lc₁ (as printed)");
        let row = |name: &str, e: f64, t: f64, c: f64, p: Option<f64>| {
            let p = p.map_or(String::new(), |p| format!("{p:10.4}"));
            eprintln!("{name:8} {e:9.4} {t:8.3} {c:12.4}   {p}");
        };
        row("B_m", cr.b_m, tc.b_m, 1.0 / max_lmin, Some(1.0 / max_lmin_pr));
        row(" 1/maxλ₁", 1.0 / ra.beta1, tc.b_m, 1.0 / max_lmax, Some(1.0 / max_lmax_pr));
        row("B_M", cr.b_big_m, tc.b_big_m, 1.0 / min_lmin, Some(1.0 / min_lmin_pr));
        row("α_cr", cr.alpha, tc.alpha, alpha_grid, None);
        row("η_cr", cr.eta, tc.eta, eta_grid, None);
        row("Q_M", cr.q_m, tc.q_m, q_m_true, None);
        row("β₀", ra.beta0, tr.beta0, min_lmin, Some(min_lmin_pr));
        row("β₁", ra.beta1, tr.beta1, max_lmax, Some(max_lmax_pr));
        row("β₂", ra.beta2, tr.beta2, beta2_true, None);
        row("β₃", ra.beta3, tr.beta3, beta3_true, None);
        eprintln!(
            "(α_cr, η_cr closed form: grid maxima; η_cr at q = {q_w:.3?}, q̇ = {qd_w:.3?}, m₂ = {m2_w}, lc₂ = {lc2_w})"
        );

        // The closed form and the host's model agree where η's grid maximum is attained.
        let mut corner = dm.clone();
        let mut p = corner.links()[1];
        (p.mass, p.com[0]) = (m2_w, lc2_w - 1.0);
        corner.set_link_params(1, p);
        let (mut n0, mut nd) = ([0.0; 2], [0.0; 2]);
        nea(&dm, &q_w, &qd_w, &[0.0; 2], &mut n0);
        nea(&corner, &q_w, &qd_w, &[0.0; 2], &mut nd);
        assert!(((n0[0] - nd[0]).hypot(n0[1] - nd[1]) - eta_grid).abs() < 1e-9 * eta_grid);

        let tol = 1e-9;
        // Inside the true range …
        assert!(rel(ra.beta1, max_lmax) <= tol, "β₁ {} above the exact max {max_lmax}", ra.beta1);
        assert!(rel(ra.beta2, beta2_true) <= tol, "β₂ {} above the exact max {beta2_true}", ra.beta2);
        assert!(rel(ra.beta3, beta3_true) <= tol, "β₃ {} above the exact max {beta3_true}", ra.beta3);
        assert!(cr.eta <= eta_upper, "η {} above the bound {eta_upper}", cr.eta);
        assert!(ra.beta0 > 0.0 && (0.0..1.0).contains(&cr.alpha));
        // … and close to its end (statistics: see the doc comment).
        assert!(rel(ra.beta1, max_lmax) > -0.02, "β₁ {} vs {max_lmax}", ra.beta1);
        assert!(rel(ra.beta2, beta2_true) > -0.01, "β₂ {} vs {beta2_true}", ra.beta2);
        assert!(rel(ra.beta3, beta3_true) > -0.01, "β₃ {} vs {beta3_true}", ra.beta3);
        assert!(rel(ra.beta0, min_lmin).abs() < 0.01, "β₀ {} vs {min_lmin}", ra.beta0);
        assert!(rel(cr.b_big_m, 1.0 / min_lmin).abs() < 0.01, "B_M {} vs {}", cr.b_big_m, 1.0 / min_lmin);
        assert!(rel(cr.b_m, 1.0 / max_lmin).abs() < 0.03, "B_m {} vs {}", cr.b_m, 1.0 / max_lmin);
        assert!(rel(cr.alpha, alpha_grid).abs() < 0.02, "α {} vs {alpha_grid}", cr.alpha);
        assert!(rel(cr.eta, eta_grid) > -0.2, "η {} vs {eta_grid}", cr.eta);
        assert!(rel(cr.q_m, q_m_true).abs() < 1e-4, "Q_M {} vs {q_m_true}", cr.q_m);

        // What the thesis's numbers are consistent with: M11 with m₁lc₁ as printed, and B_m taken
        // as 1/max λ_max(M) (the smallest eigenvalue of M⁻¹), not min ‖M⁻¹‖.
        assert!(rel(tc.b_m, 1.0 / max_lmax_pr).abs() < 0.01 && rel(1.0 / max_lmin, tc.b_m) > 5.0);
        assert!(rel(tr.beta0, min_lmin_pr).abs() < 0.01 && tr.beta1 <= max_lmax_pr && tr.beta1 > max_lmax);
        assert!(rel(tc.b_big_m, 1.0 / min_lmin_pr).abs() < 0.02 && tr.beta0 > 1.2 * min_lmin);
    }

    #[test]
    fn estimates_are_reproducible_from_the_seed_and_vary_with_it() {
        let dm = DynModel::new(&planar2());
        let space = SampleSpace::thesis(2);
        let a = estimate_cr_bounds(&dm, &space, 1.0, 500, 7);
        assert_eq!(a, estimate_cr_bounds(&dm, &space, 1.0, 500, 7));
        assert_ne!(a, estimate_cr_bounds(&dm, &space, 1.0, 500, 8));
        let b = estimate_ra_bounds(&dm, &space, 1.0, 500, 7);
        assert_eq!(b, estimate_ra_bounds(&dm, &space, 1.0, 500, 7));
        assert_ne!(b, estimate_ra_bounds(&dm, &space, 1.0, 500, 8));
    }

    #[test]
    fn without_bounds_the_model_is_exact_so_alpha_and_eta_vanish() {
        let mut dm = DynModel::new(&planar2());
        dm.set_bounds(None);
        let cr = estimate_cr_bounds(&dm, &SampleSpace::thesis(2), 1.0, 200, 3);
        assert!(cr.alpha < 1e-12 && cr.eta == 0.0, "{cr:?}");
        assert!(cr.b_m > 0.0 && cr.b_m <= cr.b_big_m);
    }

    #[test]
    fn sampled_parameters_stay_in_their_bounds_and_fill_them() {
        let dm = DynModel::new(&planar2());
        let mut s = dm.clone();
        let mut rng = SplitMix64::new(11);
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for _ in 0..2000 {
            sample_params(&dm, &mut rng, &mut s);
            let (p, b) = (s.links()[1], dm.bounds().unwrap()[1]);
            assert!(
                b.mass.contains(p.mass) && b.com[0].contains(p.com[0]) && b.inertia[2][2].contains(p.inertia[2][2])
            );
            assert_eq!(s.links()[0], dm.links()[0], "link 1 has point bounds");
            assert_eq!(p.inertia[0][1], p.inertia[1][0]);
            lo = lo.min(p.mass);
            hi = hi.max(p.mass);
        }
        assert!(lo < 5.01 && hi > 9.99, "m₂ sampled in [{lo}, {hi}]");
    }

    #[test]
    fn coriolis_forms_reproduce_c_times_v() {
        let dm = upper_corner_plant();
        let mut rng = SplitMix64::new(5);
        let mut c = joint_matrix();
        for _ in 0..20 {
            let q = [rng.unit() * 6.0, rng.unit() * 6.0];
            let (qd, v) = ([rng.unit() - 0.5, rng.unit() * 3.0], [rng.unit() - 0.2, rng.unit() - 0.7]);
            let l = coriolis_forms(&dm, &q);
            coriolis_matrix(&dm, &q, &qd, &mut c);
            for i in 0..2 {
                let y = c[i][0] * v[0] + c[i][1] * v[1];
                let form: f64 = (0..2).map(|j| (0..2).map(|k| qd[j] * l[i][(j, k)] * v[k]).sum::<f64>()).sum();
                assert!((y - form).abs() < 1e-12 * (1.0 + y.abs()), "row {i}: {y} vs {form}");
            }
        }
    }

    #[test]
    fn uniform_draws_cover_the_unit_interval_evenly() {
        let mut rng = SplitMix64::new(0);
        let mut bins = [0usize; 10];
        for _ in 0..100_000 {
            let u = rng.unit();
            assert!((0.0..1.0).contains(&u));
            bins[(u * 10.0) as usize] += 1;
        }
        assert!(bins.iter().all(|&b| (9_500..10_500).contains(&b)), "{bins:?}");
    }
}
