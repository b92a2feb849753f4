//! Classical robust control of rigid robots (thesis §3.5.1, eq. 3.45, after Sciavicco & Siciliano
//! \[96\]): inverse dynamics with nominal parameters plus a Lyapunov-based robustifying term ν built
//! from offline uncertainty bounds ([`CrBounds`], estimated by [`crate::control::uncertainty`]).
//!
//! | symbol | here | meaning | unit |
//! |---|---|---|---|
//! | e, ė | q_d − q, q̇_d − q̇ | tracking error | rad, rad/s |
//! | ξ | (e, ė) | error state, eq. 3.10 | rad, rad/s |
//! | K_P, K_D | ω_n² I, 2ζω_n I | PD gains of the nominal loop | s⁻², s⁻¹ |
//! | A, B | \[\[0, I\], \[−K_P, −K_D\]\], \[0; I\] | error dynamics, eq. 3.12 | — |
//! | Q, P | `q_diag` I; AᵀP + PA = −Q | Lyapunov pair, eq. 3.13 (one joint's block: [`lyapunov_2x2`]) | Q numerical; p12 ∝ s², p22 ∝ s |
//! | z | BᵀPξ, z_i = p12 e_i + p22 ė_i | switching variable | mixed (numerical SI values) |
//! | δ | `delta` | boundary-layer width on ‖z‖ | as z |
//! | ρ_cr | (α Q_M + α‖(K_P, K_D)‖‖ξ‖ + B_M η + β_d)/(1 − α) | bound of the perturbation | rad/s² |
//! | ν | ρ_cr z/‖z‖ (‖z‖ ≥ δ), ρ_cr z/δ (else) | robustifying acceleration, eq. 3.45 | rad/s² |
//! | u | M₀(q)(q̈_d + K_D ė + K_P e + ν) + n₀(q, q̇) | command | N·m (N) |
//! | B_M, α_cr, η_cr, Q_M | [`CrBounds`] | offline bounds of §3.5.1 | 1/(kg·m²), —, N·m, rad/s² |
//! | β_d | `beta_d` | disturbance share of ρ_cr (B_M times a bound of ‖d‖) | rad/s² |

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::uncertainty::CrBounds;
use super::{controller_model, lyapunov_2x2, CoulombSign, FrictionGuess, JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::dynamics::{nea, DynModel};
use crate::model::{Model, MAX_DOF};

/// Gains of [`ClassicalRobust`]; defaults as §3.5.3 (ω_n = 40, ζ = 0.9, Q = I, δ = 0.04).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrGains {
    /// Natural frequency ω_n of the nominal error dynamics, rad/s: K_P = ω_n² I. Default 40.
    pub omega_n: f64,
    /// Damping ratio ζ: K_D = 2ζω_n I. Default 0.9.
    pub zeta: f64,
    /// Q = `q_diag`·I of the Lyapunov equation AᵀP + PA = −Q (eq. 3.13), per joint the 2×2 block
    /// diag(q, q), solved in closed form by [`lyapunov_2x2`]. Default 1.
    pub q_diag: f64,
    /// Boundary-layer width δ > 0 of eq. 3.45, in units of z = BᵀPξ. Default 0.04.
    pub delta: f64,
    /// β_d ≥ 0, the disturbance share of ρ_cr (B_M times a bound of ‖d‖), rad/s². Default 0.
    pub beta_d: f64,
}

impl Default for CrGains {
    fn default() -> Self {
        CrGains { omega_n: 40.0, zeta: 0.9, q_diag: 1.0, delta: 0.04, beta_d: 0.0 }
    }
}

/// Classical robust control, thesis §3.5.1 / eq. 3.45:
///
/// u = M₀(q)(q̈_d + K_D ė + K_P e + ν) + n₀(q, q̇) = NEA₀(q, q̇, y + ν),
///
/// with ν = ρ_cr(ξ) z/‖z‖ for ‖z‖ ≥ δ and ρ_cr(ξ) z/δ otherwise, z = BᵀPξ (per joint
/// z_i = p12 e_i + p22 ė_i), and ρ_cr(ξ) = (α Q_M + α‖(K_P, K_D)‖‖ξ‖ + B_M η + β_d)/(1 − α), where
/// ‖(K_P, K_D)‖ = √(k_P² + k_D²) is the spectral norm of \[K_P K_D\] for the scalar gains used here.
/// See the module table for the symbols and units.
///
/// M₀, n₀ are the nominal model (Δ₀ with the module data's friction); as in
/// [`InverseDynamics`](super::InverseDynamics) the Coulomb term is added as β_c sign(q̇_d) by
/// default ([`CoulombSign`]). With δ → 0, ν tends to the discontinuous ρ_cr z/‖z‖ (chattering);
/// the error is uniformly ultimately bounded with a bound that shrinks with δ.
#[derive(Clone, Debug)]
pub struct ClassicalRobust {
    dm: DynModel,
    bc: [f64; MAX_DOF],
    sign: CoulombSign,
    sat: Saturation,
    gains: CrGains,
    bounds: CrBounds,
    kp: f64,
    kd: f64,
    p: [[f64; 2]; 2],
    y: [f64; MAX_DOF],
    nu: [f64; MAX_DOF],
    hit: [bool; MAX_DOF],
}

impl ClassicalRobust {
    /// From the synthesized model (nominal Δ₀, friction as in the module data), saturation at its
    /// limits, and the offline bounds.
    ///
    /// # Panics
    /// If α_cr ∉ \[0, 1) (no finite ρ_cr exists), or δ, ω_n, ζ or `q_diag` is not > 0.
    pub fn new(model: &Model, gains: CrGains, bounds: CrBounds) -> Self {
        let (dm, bc) = controller_model(model, FrictionGuess::Nominal);
        Self::with_model(dm, bc, Saturation::from_model(model), gains, bounds)
    }

    /// From a compiled nominal model (whose own Coulomb terms should be zero), the Coulomb
    /// coefficients the controller adds per [`CoulombSign`], and the saturation.
    ///
    /// # Panics
    /// As [`ClassicalRobust::new`].
    pub fn with_model(
        dm: DynModel,
        coulomb: [f64; MAX_DOF],
        sat: Saturation,
        gains: CrGains,
        bounds: CrBounds,
    ) -> Self {
        assert!((0.0..1.0).contains(&bounds.alpha), "α_cr = {} must lie in [0, 1)", bounds.alpha);
        assert!(gains.delta > 0.0 && gains.omega_n > 0.0 && gains.zeta > 0.0 && gains.q_diag > 0.0, "{gains:?}");
        let kp = gains.omega_n * gains.omega_n;
        let kd = 2.0 * gains.zeta * gains.omega_n;
        let (p11, p12, p22) = lyapunov_2x2(kp, kd, gains.q_diag);
        let p = [[p11, p12], [p12, p22]];
        ClassicalRobust {
            dm,
            bc: coulomb,
            sign: CoulombSign::default(),
            sat,
            gains,
            bounds,
            kp,
            kd,
            p,
            y: [0.0; MAX_DOF],
            nu: [0.0; MAX_DOF],
            hit: [false; MAX_DOF],
        }
    }

    /// Where the Coulomb sign is evaluated (default [`CoulombSign::Reference`]).
    pub fn with_coulomb_sign(mut self, sign: CoulombSign) -> Self {
        self.sign = sign;
        self
    }

    /// The bounds the law was built with.
    pub fn bounds(&self) -> CrBounds {
        self.bounds
    }

    /// The gains the law was built with.
    pub fn gains(&self) -> CrGains {
        self.gains
    }

    /// (K_P, K_D) per axis, s⁻² and s⁻¹.
    pub fn pd_gains(&self) -> (f64, f64) {
        (self.kp, self.kd)
    }

    /// One joint's 2×2 block of P (eq. 3.13; [`lyapunov_2x2`]), over (e_i, ė_i).
    pub fn lyapunov_p(&self) -> [[f64; 2]; 2] {
        self.p
    }

    /// ρ_cr at ‖ξ‖ = `xi_norm` (rad, rad/s mixed as in ξ), rad/s².
    pub fn rho_cr(&self, xi_norm: f64) -> f64 {
        let b = &self.bounds;
        let k_norm = self.kp.hypot(self.kd);
        (b.alpha * b.q_m + b.alpha * k_norm * xi_norm + b.b_big_m * b.eta + self.gains.beta_d) / (1.0 - b.alpha)
    }

    /// The robustifying term ν of eq. 3.45 for errors `e`, `ed` (N entries), written to `nu`
    /// (rad/s²); returns ρ_cr(ξ).
    pub fn robustifying(&self, e: &[f64], ed: &[f64], nu: &mut [f64]) -> f64 {
        let n = self.dm.dof();
        let (mut xi2, mut z2) = (0.0, 0.0);
        for i in 0..n {
            nu[i] = self.p[0][1] * e[i] + self.p[1][1] * ed[i];
            xi2 += e[i] * e[i] + ed[i] * ed[i];
            z2 += nu[i] * nu[i];
        }
        let rho = self.rho_cr(xi2.sqrt());
        let z_norm = z2.sqrt();
        let k = if z_norm >= self.gains.delta { rho / z_norm } else { rho / self.gains.delta };
        for x in &mut nu[..n] {
            *x *= k;
        }
        rho
    }

    /// ν of the last step, rad/s².
    pub fn nu(&self) -> &[f64] {
        &self.nu[..self.dm.dof()]
    }
}

impl JointController for ClassicalRobust {
    fn dof(&self) -> usize {
        self.dm.dof()
    }
    fn gains_text(&self) -> String {
        let g = &self.gains;
        format!(
            "CR (eq. 3.45): ω_n = {} rad/s, ζ = {}, Q = {} I, δ = {}, β_d = {} N·m",
            g.omega_n, g.zeta, g.q_diag, g.delta, g.beta_d
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], r: &Sample, _dt: f64, tau: &mut [f64]) -> usize {
        let n = self.dm.dof();
        let (mut e, mut ed) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        for i in 0..n {
            e[i] = r.derivs[0][i] - q[i];
            ed[i] = r.derivs[1][i] - qd[i];
        }
        let mut nu = [0.0; MAX_DOF];
        self.robustifying(&e[..n], &ed[..n], &mut nu[..n]);
        self.nu = nu;
        for i in 0..n {
            self.y[i] = r.derivs[2][i] + self.kd * ed[i] + self.kp * e[i] + nu[i];
        }
        nea(&self.dm, &q[..n], &qd[..n], &self.y[..n], &mut tau[..n]);
        super::add_coulomb(&mut tau[..n], &self.bc[..n], self.sign, &r.derivs[1][..n], &qd[..n]);
        self.sat.apply(tau, &mut self.hit)
    }
    fn reset(&mut self) {
        self.nu = [0.0; MAX_DOF];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::uncertainty::tests::{eq_3_44, track_eq_3_44};
    use crate::control::uncertainty::{estimate_cr_bounds, max_norm_qdd, SampleSpace};
    use crate::dynamics::examples::planar2;
    use crate::dynamics::{joint_matrix, mass_matrix};
    use nalgebra::{Matrix2, Matrix4};

    fn thesis() -> ClassicalRobust {
        ClassicalRobust::new(&planar2(), CrGains::default(), CrBounds::THESIS_PLANAR2)
    }

    fn norm(v: &[f64]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    #[test]
    fn lyapunov_solution_satisfies_the_equation_and_is_positive_definite() {
        for (kp, kd, q) in [(1600.0, 72.0, 1.0), (3.0, 0.4, 2.5), (1e4, 300.0, 0.1), (0.5, 20.0, 7.0)] {
            let (p11, p12, p22) = lyapunov_2x2(kp, kd, q);
            let (a, pm) = (Matrix2::new(0.0, 1.0, -kp, -kd), Matrix2::new(p11, p12, p12, p22));
            let res = a.transpose() * pm + pm * a + q * Matrix2::identity();
            let scale = 1.0 + kp * pm.abs().max();
            assert!(res.abs().max() < 1e-12 * scale, "kp {kp} kd {kd}: residual {res}");
            assert!(pm.symmetric_eigenvalues().min() > 0.0, "P not positive definite: {pm}");
        }
        // The full 2N×2N equation of eq. 3.13 for N = 2 with the block P of ClassicalRobust.
        let c = thesis();
        let ((kp, kd), p) = (c.pd_gains(), c.lyapunov_p());
        let a = Matrix4::new(0., 0., 1., 0., 0., 0., 0., 1., -kp, 0., -kd, 0., 0., -kp, 0., -kd);
        let (p11, p12, p22) = (p[0][0], p[0][1], p[1][1]);
        let pm = Matrix4::new(p11, 0., p12, 0., 0., p11, 0., p12, p12, 0., p22, 0., 0., p12, 0., p22);
        let res = a.transpose() * pm + pm * a + Matrix4::identity();
        assert!(res.abs().max() < 1e-12 * kp * p11, "{res}");
    }

    #[test]
    fn nu_is_continuous_at_the_boundary_layer() {
        let c = thesis();
        let p22 = c.lyapunov_p()[1][1];
        let delta = c.gains().delta;
        // z = p22 ė along (3, 4)/5 with ‖z‖ = δ(1 ± ε); e = 0 so ρ_cr varies only with ‖ė‖.
        let at = |s: f64| {
            let ed = [0.6 * delta * s / p22, 0.8 * delta * s / p22];
            let mut nu = [0.0; 2];
            let rho = c.robustifying(&[0.0, 0.0], &ed, &mut nu);
            (nu, rho)
        };
        let ((below, rho), (above, _)) = (at(1.0 - 1e-9), at(1.0 + 1e-9));
        let jump = ((below[0] - above[0]).powi(2) + (below[1] - above[1]).powi(2)).sqrt();
        assert!(jump < 1e-6 * rho, "jump {jump} at ‖z‖ = δ, ρ = {rho}");
        assert!((norm(&below) - rho).abs() < 1e-6 * rho);
    }

    #[test]
    fn outside_the_layer_nu_points_along_z_with_norm_rho() {
        let c = thesis();
        let p = c.lyapunov_p();
        for (e, ed) in [([0.3, -0.1], [2.0, 7.0]), ([-4.0, 0.0], [-9.0, 1.0]), ([200.0, 100.0], [0.0, 0.0])] {
            let z = [p[0][1] * e[0] + p[1][1] * ed[0], p[0][1] * e[1] + p[1][1] * ed[1]];
            assert!(norm(&z) >= c.gains().delta);
            let mut nu = [0.0; 2];
            let rho = c.robustifying(&e, &ed, &mut nu);
            let xi = (e[0] * e[0] + e[1] * e[1] + ed[0] * ed[0] + ed[1] * ed[1]).sqrt();
            assert!((rho - c.rho_cr(xi)).abs() < 1e-12 * rho);
            assert!((norm(&nu) - rho).abs() < 1e-12 * rho);
            let cos = (nu[0] * z[0] + nu[1] * z[1]) / (norm(&nu) * norm(&z));
            assert!(cos > 1.0 - 1e-12, "ν not along z: cos = {cos}");
        }
    }

    #[test]
    fn rho_cr_is_the_printed_formula() {
        let b = CrBounds::THESIS_PLANAR2;
        let c = thesis();
        let k = 1600f64.hypot(72.0);
        let want = (b.alpha * b.q_m + b.alpha * k * 0.25 + b.b_big_m * b.eta) / (1.0 - b.alpha);
        assert!((c.rho_cr(0.25) - want).abs() < 1e-9 * want);
    }

    #[test]
    fn with_a_tiny_layer_the_law_switches_by_twice_rho_across_z_equal_zero() {
        let model = planar2();
        let gains = CrGains { delta: 1e-12, ..CrGains::default() };
        let mut c = ClassicalRobust::new(&model, gains, CrBounds::THESIS_PLANAR2);
        let rho0 = c.rho_cr(0.0);
        // At rest on the reference (q = q_d = (0.3, −0.5)), joint 1's ė = ±ε: z = ±p22 ε e₁.
        let q = [0.3, -0.5];
        let mut r = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        r.derivs[0][..2].copy_from_slice(&q);
        let eps = 1e-9;
        let (mut up, mut dn) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        c.step(&q, &[-eps, 0.0], &r, 1e-4, &mut up);
        c.step(&q, &[eps, 0.0], &r, 1e-4, &mut dn);
        // u⁺ − u⁻ = M₀ (2ρ e₁) + O(ε): the first column of M₀ times 2ρ.
        let mut m0 = joint_matrix();
        mass_matrix(&DynModel::new(&model), &q, &mut m0);
        for i in 0..2 {
            let want = 2.0 * rho0 * m0[i][0];
            assert!((up[i] - dn[i] - want).abs() < 1e-6 * want.abs(), "joint {i}: {} vs {want}", up[i] - dn[i]);
        }
        eprintln!(
            "δ = 1e-12: jump of u across z = 0: {:.1} N·m (2ρ₀ = {:.1} rad/s²)",
            norm(&[up[0] - dn[0], up[1] - dn[1]]),
            2.0 * rho0
        );
        // The default δ = 0.04 makes the same step continuous.
        let mut smooth = thesis();
        smooth.step(&q, &[-eps, 0.0], &r, 1e-4, &mut up);
        smooth.step(&q, &[eps, 0.0], &r, 1e-4, &mut dn);
        assert!(norm(&[up[0] - dn[0], up[1] - dn[1]]) < 1e-3);
    }

    #[test]
    #[should_panic(expected = "α_cr")]
    fn alpha_of_one_has_no_robustifying_bound() {
        let b = CrBounds { alpha: 1.0, ..CrBounds::THESIS_PLANAR2 };
        let _ = ClassicalRobust::new(&planar2(), CrGains::default(), b);
    }

    /// Scenario 1 of Tab. 3.3 (no disturbance), control at 10 kHz, plant at the upper corner of \[Δ\].
    #[test]
    fn tracks_eq_3_44_within_1e_2_on_the_upper_corner_plant() {
        let model = planar2();
        let mut c = thesis();
        let th = track_eq_3_44(&mut c, 1e-4, 3.0);
        let space = SampleSpace::thesis(2);
        let q_m = max_norm_qdd(&eq_3_44, 2, 4.0, 1e-3);
        let est = estimate_cr_bounds(&DynModel::new(&model), &space, q_m, 20_000, 1);
        let mut c = ClassicalRobust::new(&model, CrGains::default(), est);
        let own = track_eq_3_44(&mut c, 1e-4, 3.0);
        eprintln!("CR, thesis bounds:    {th:?}");
        eprintln!("CR, estimated bounds: {own:?} ({est:?})");
        assert!(th.e_after_1s < 1e-2, "max ‖e‖ after 1 s: {}", th.e_after_1s);
        assert!(own.e_after_1s < 1e-2, "max ‖e‖ after 1 s: {}", own.e_after_1s);
    }
}
