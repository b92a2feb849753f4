//! The r-α tracker of Zenieh & Corless \[120\], thesis §3.5.2: a model-free (online) robust
//! tracking law whose only model knowledge is four offline bounds ([`RaBounds`], estimated by
//! [`crate::control::uncertainty`]).
//!
//! | symbol | here | meaning | unit |
//! |---|---|---|---|
//! | e, ė | q_d − q, q̇_d − q̇ | tracking error | rad, rad/s |
//! | Λ | `lambda` I | error-filter gain | s⁻¹ |
//! | r | ė + Λe | filtered error (eq. 3.25 with K_r = Λ) | rad/s |
//! | q̇_a, q̈_a | q̇_d + Λe, q̈_d + Λė | reference velocity and acceleration (eq. 3.23) | rad/s, rad/s² |
//! | ρ_zc | β₁‖q̈_a‖ + β₂‖q̇_a‖‖q̇‖ + β₃ | bound of the uncertain torque | N·m |
//! | Q | `q` I | damping gain | N·m·s/rad |
//! | δ_zc | `delta` | smoothing parameter | N·m·rad/s |
//! | r (gain), α | `r`, `alpha` | prescribed ultimate bound of ‖e‖ and convergence rate | rad, s⁻¹ |
//! | u | Q r + ρ² r/(ρ‖r‖ + δ) ([`RAlphaForm::ZeniehCorless`]) | command | N·m |
//!
//! The thesis prints u = Q r + (‖ρ_zc r‖ + δ_zc)⁻¹ ρ_zc r ([`RAlphaForm::Printed`]). That
//! robustifying term is dimensionless and always has norm < 1 (N·m): it cannot counter the β₃ ≈ 200
//! N·m of gravity that ρ_zc is built to bound, and it is inconsistent with the design condition
//! δ_zc ≤ (αr)² λ_min(Q) β₀/β₁, which only makes sense for a term of magnitude ≈ ρ_zc. Zenieh and
//! Corless's own law has ρ² r/(ρ‖r‖ + δ), of norm → ρ as ‖r‖ → ∞ (the smoothed ρ r/‖r‖ of a
//! unit-vector min-max controller, with δ of units N·m·rad/s): that is the default, the printed form
//! is kept selectable for comparison.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::uncertainty::RaBounds;
use super::{JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::model::{Model, MAX_DOF};

/// Which robustifying term the r-α tracker uses (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RAlphaForm {
    /// ρ² r/(ρ‖r‖ + δ): Zenieh & Corless \[120\]; the default.
    #[default]
    ZeniehCorless,
    /// ρ r/(‖ρ r‖ + δ), as printed in thesis §3.5.2 (norm < 1).
    Printed,
}

impl RAlphaForm {
    /// The robustifying term for filtered error `r` (N entries, rad/s), ρ_zc = `rho` (N·m) and
    /// δ_zc = `delta`, written to `out` (N·m).
    pub fn term(self, rho: f64, delta: f64, r: &[f64], out: &mut [f64]) {
        let r_norm = r.iter().map(|x| x * x).sum::<f64>().sqrt();
        let k = match self {
            RAlphaForm::ZeniehCorless => rho * rho / (rho * r_norm + delta),
            RAlphaForm::Printed => rho / (rho * r_norm + delta),
        };
        for (o, x) in out.iter_mut().zip(r) {
            *o = k * x;
        }
    }
}

/// Gains of [`RAlphaTracker`]; defaults as printed in §3.5.3 (r = 10⁻², α = 1, Λ = I, Q = 35 I,
/// δ_zc = 7·10⁻⁵) with the [`RAlphaForm::ZeniehCorless`] term.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RAlphaGains {
    /// The prescribed ultimate bound r on ‖e‖, rad (not the vector r = ė + Λe, which the design
    /// drives into the ball of radius αr, rad/s). Enters only the design condition. Default 10⁻².
    pub r: f64,
    /// The prescribed convergence rate α, s⁻¹. Enters only the design condition. Default 1.
    pub alpha: f64,
    /// Λ = `lambda`·I, s⁻¹; the design needs λ_min(Λ) ≥ α. Default 1.
    pub lambda: f64,
    /// Q = `q`·I, N·m·s/rad; the design needs λ_min(Q) ≥ αβ₁. Default 35.
    pub q: f64,
    /// δ_zc > 0, N·m·rad/s; the design needs δ_zc ≤ (αr)² λ_min(Q) β₀/β₁. Default 7·10⁻⁵.
    pub delta: f64,
    /// The robustifying term. Default [`RAlphaForm::ZeniehCorless`].
    pub form: RAlphaForm,
}

impl Default for RAlphaGains {
    fn default() -> Self {
        RAlphaGains { r: 1e-2, alpha: 1.0, lambda: 1.0, q: 35.0, delta: 7e-5, form: RAlphaForm::default() }
    }
}

/// The r-α tracker, thesis §3.5.2 (Zenieh & Corless \[120\]):
///
/// u = Q r + ρ_zc² r/(ρ_zc‖r‖ + δ_zc), ρ_zc = β₁‖q̈_a‖ + β₂‖q̇_a‖‖q̇‖ + β₃,
///
/// with r = ė + Λe, q̇_a = q̇_d + Λe, q̈_a = q̈_d + Λė (or the printed term, [`RAlphaForm`]). No
/// model is evaluated online: a step costs a few norms. With the design conditions of
/// [`RAlphaTracker::design_check`] met, ‖r‖ converges exponentially at rate α into the ball of
/// radius αr, and then ‖e‖ into radius r (the gain). Units in the module table.
///
/// With the §3.5.3 gains the boundary layer δ_zc/ρ_zc is ≈ 10⁻⁷ rad/s: sampled, the term acts as
/// the switching ρ r/‖r‖ and chatters. On the thesis's arm along eq. 3.44 (no disturbance) the
/// measured max ‖e‖ for t ≥ 1 s is ≈ 9·10⁻³ rad at 10 kHz and ≈ 0.1 rad at 1 kHz (this module's
/// tests; cf. thesis Figs. 3.8–3.9).
#[derive(Clone, Debug)]
pub struct RAlphaTracker {
    n: usize,
    sat: Saturation,
    gains: RAlphaGains,
    bounds: RaBounds,
    r: [f64; MAX_DOF],
    rho: f64,
    hit: [bool; MAX_DOF],
}

impl RAlphaTracker {
    /// For the synthesized model's joint count and torque limits (nothing else of the model is
    /// used), with the offline bounds.
    ///
    /// # Panics
    /// If δ_zc, Λ or Q is not > 0.
    pub fn new(model: &Model, gains: RAlphaGains, bounds: RaBounds) -> Self {
        Self::with_saturation(model.dof(), Saturation::from_model(model), gains, bounds)
    }

    /// For `n` joints with the given saturation.
    ///
    /// # Panics
    /// As [`RAlphaTracker::new`], and if `n` > [`MAX_DOF`].
    pub fn with_saturation(n: usize, sat: Saturation, gains: RAlphaGains, bounds: RaBounds) -> Self {
        assert!(n <= MAX_DOF);
        assert!(gains.delta > 0.0 && gains.lambda > 0.0 && gains.q > 0.0, "{gains:?}");
        RAlphaTracker { n, sat, gains, bounds, r: [0.0; MAX_DOF], rho: 0.0, hit: [false; MAX_DOF] }
    }

    /// The bounds the law was built with.
    pub fn bounds(&self) -> RaBounds {
        self.bounds
    }

    /// The gains the law was built with.
    pub fn gains(&self) -> RAlphaGains {
        self.gains
    }

    /// The design conditions of §3.5.2: returns δ_max = (αr)² λ_min(Q) β₀/β₁ (N·m·rad/s) and
    /// whether all three hold: λ_min(Λ) ≥ α, λ_min(Q) ≥ αβ₁ and δ_zc ≤ δ_max.
    pub fn design_check(&self) -> (f64, bool) {
        let (g, b) = (&self.gains, &self.bounds);
        let delta_max = (g.alpha * g.r).powi(2) * g.q * b.beta0 / b.beta1;
        (delta_max, g.lambda >= g.alpha && g.q >= g.alpha * b.beta1 && g.delta <= delta_max)
    }

    /// r = ė + Λe of the last step, rad/s.
    pub fn r(&self) -> &[f64] {
        &self.r[..self.n]
    }

    /// ρ_zc of the last step, N·m.
    pub fn rho(&self) -> f64 {
        self.rho
    }
}

impl JointController for RAlphaTracker {
    fn dof(&self) -> usize {
        self.n
    }
    fn gains_text(&self) -> String {
        let g = &self.gains;
        format!(
            "r-α tracker (§3.5.2): r = {}, α = {}, Λ = {} I, Q = {} I, δ = {}, form {:?}",
            g.r, g.alpha, g.lambda, g.q, g.delta, g.form
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], s: &Sample, _dt: f64, tau: &mut [f64]) -> usize {
        let (n, l) = (self.n, self.gains.lambda);
        let (mut qdd_a2, mut qd_a2, mut qd2) = (0.0, 0.0, 0.0);
        for i in 0..n {
            let e = s.derivs[0][i] - q[i];
            let ed = s.derivs[1][i] - qd[i];
            self.r[i] = ed + l * e;
            let qd_a = s.derivs[1][i] + l * e;
            let qdd_a = s.derivs[2][i] + l * ed;
            qd_a2 += qd_a * qd_a;
            qdd_a2 += qdd_a * qdd_a;
            qd2 += qd[i] * qd[i];
        }
        let b = &self.bounds;
        self.rho = b.beta1 * qdd_a2.sqrt() + b.beta2 * qd_a2.sqrt() * qd2.sqrt() + b.beta3;
        self.gains.form.term(self.rho, self.gains.delta, &self.r[..n], &mut tau[..n]);
        for i in 0..n {
            tau[i] += self.gains.q * self.r[i];
        }
        self.sat.apply(tau, &mut self.hit)
    }
    fn reset(&mut self) {
        self.r = [0.0; MAX_DOF];
        self.rho = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::uncertainty::tests::track_eq_3_44;
    use crate::control::uncertainty::{estimate_ra_bounds, SampleSpace};
    use crate::dynamics::examples::planar2;
    use crate::dynamics::DynModel;

    fn norm(v: &[f64]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    #[test]
    fn zenieh_corless_term_tends_to_rho_and_the_printed_one_stays_below_one() {
        let (rho, delta) = (210.0, 7e-5);
        let mut out = [0.0; 2];
        let mut last = 0.0;
        for s in [1e-9, 1e-6, 1e-3, 1.0, 1e3] {
            let r = [0.6 * s, -0.8 * s];
            RAlphaForm::ZeniehCorless.term(rho, delta, &r, &mut out);
            let zc = norm(&out);
            assert!(zc < rho && zc > last, "‖r‖ = {s}: {zc}");
            assert!((out[0] * r[0] + out[1] * r[1]) > 0.0, "along r");
            last = zc;
            RAlphaForm::Printed.term(rho, delta, &r, &mut out);
            assert!(norm(&out) < 1.0, "printed term {} at ‖r‖ = {s}", norm(&out));
        }
        assert!((last - rho).abs() < 1e-6 * rho, "‖term‖ → ρ: {last}");
        // ρ²‖r‖/(ρ‖r‖ + δ) at ‖r‖ = δ/ρ is exactly ρ/2.
        RAlphaForm::ZeniehCorless.term(rho, delta, &[delta / rho, 0.0], &mut out);
        assert!((norm(&out) - rho / 2.0).abs() < 1e-9 * rho);
    }

    #[test]
    fn design_check_holds_for_the_thesis_gains_and_bounds_and_fails_for_a_large_delta() {
        let model = planar2();
        let c = RAlphaTracker::new(&model, RAlphaGains::default(), RaBounds::THESIS_PLANAR2);
        let (dmax, ok) = c.design_check();
        let want = 1e-4 * 35.0 * 0.86 / 34.27;
        assert!((dmax - want).abs() < 1e-15 && ok, "δ_max {dmax}");
        let big = RAlphaGains { delta: 1e-4, ..RAlphaGains::default() };
        assert!(!RAlphaTracker::new(&model, big, RaBounds::THESIS_PLANAR2).design_check().1);
        let soft = RAlphaGains { q: 30.0, ..RAlphaGains::default() };
        assert!(!RAlphaTracker::new(&model, soft, RaBounds::THESIS_PLANAR2).design_check().1, "Q < αβ₁");
    }

    #[test]
    fn the_step_is_the_printed_law() {
        let b = RaBounds { beta0: 0.5, beta1: 30.0, beta2: 10.0, beta3: 200.0 };
        let g = RAlphaGains { lambda: 2.0, ..RAlphaGains::default() };
        let mut c = RAlphaTracker::new(&planar2(), g, b);
        let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        s.derivs[0][..2].copy_from_slice(&[0.1, 0.2]);
        s.derivs[1][..2].copy_from_slice(&[0.3, -0.4]);
        s.derivs[2][..2].copy_from_slice(&[1.0, 2.0]);
        let (q, qd) = ([0.11, 0.18], [0.25, -0.3]);
        let mut tau = [0.0; 2];
        c.step(&q, &qd, &s, 1e-4, &mut tau);
        let e = [-0.01, 0.02];
        let ed = [0.05, -0.1];
        let r = [ed[0] + 2.0 * e[0], ed[1] + 2.0 * e[1]];
        let qd_a = [0.3 + 2.0 * e[0], -0.4 + 2.0 * e[1]];
        let qdd_a = [1.0 + 2.0 * ed[0], 2.0 + 2.0 * ed[1]];
        let rho = 30.0 * norm(&qdd_a) + 10.0 * norm(&qd_a) * norm(&qd) + 200.0;
        let k = rho * rho / (rho * norm(&r) + 7e-5);
        for i in 0..2 {
            assert!((tau[i] - (35.0 * r[i] + k * r[i])).abs() < 1e-9 * tau[i].abs(), "{tau:?}");
        }
        assert!((c.rho() - rho).abs() < 1e-12 * rho);
    }

    /// Scenario 3 of Tab. 3.3 without its input disturbance: control at 10 kHz, plant at the upper
    /// corner of \[Δ\].
    #[test]
    fn tracks_eq_3_44_within_1e_2_on_the_upper_corner_plant() {
        let model = planar2();
        let mut c = RAlphaTracker::new(&model, RAlphaGains::default(), RaBounds::THESIS_PLANAR2);
        let th = track_eq_3_44(&mut c, 1e-4, 3.0);
        let est = estimate_ra_bounds(&DynModel::new(&model), &SampleSpace::thesis(2), 10.0 / 2f64.sqrt(), 20_000, 1);
        let mut c = RAlphaTracker::new(&model, RAlphaGains::default(), est);
        let own = track_eq_3_44(&mut c, 1e-4, 3.0);
        eprintln!("r-α (Zenieh–Corless), thesis bounds:    {th:?}");
        eprintln!("r-α (Zenieh–Corless), estimated bounds: {own:?} ({est:?}, design {:?})", c.design_check());
        assert!(th.e_after_1s < 1e-2, "max ‖e‖ after 1 s: {}", th.e_after_1s);
        assert!(own.e_after_1s < 1e-2, "max ‖e‖ after 1 s: {}", own.e_after_1s);
    }

    /// Scenario 4's sampling (1 kHz, here without noise and disturbance): the practically
    /// discontinuous term (boundary layer δ/ρ ≈ 3·10⁻⁷ rad/s) chatters and the error leaves the
    /// 10⁻² bound, as the thesis reports for Fig. 3.9 (measured: ≈ 0.10 rad).
    #[test]
    fn at_1_khz_the_zenieh_corless_law_chatters_out_of_the_1e_2_bound() {
        let mut c = RAlphaTracker::new(&planar2(), RAlphaGains::default(), RaBounds::THESIS_PLANAR2);
        let run = track_eq_3_44(&mut c, 1e-3, 3.0);
        eprintln!("r-α (Zenieh–Corless) at 1 kHz: {run:?}");
        assert!(run.e_after_1s > 1e-2 && run.du_max > 100.0, "{run:?}");
    }

    /// The printed law's robustifying term (< 1 N·m) leaves gravity uncompensated: u ≈ Q r alone.
    #[test]
    fn the_printed_form_does_not_track_eq_3_44() {
        let g = RAlphaGains { form: RAlphaForm::Printed, ..RAlphaGains::default() };
        let mut c = RAlphaTracker::new(&planar2(), g, RaBounds::THESIS_PLANAR2);
        let run = track_eq_3_44(&mut c, 1e-4, 3.0);
        eprintln!("r-α (printed), thesis bounds: {run:?}");
        assert!(run.e_after_1s > 0.1, "max ‖e‖ after 1 s: {}", run.e_after_1s);
    }
}
