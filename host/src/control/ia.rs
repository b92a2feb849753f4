//! Interval-arithmetic-based robust control, thesis §3.4.1: IA-ID (eqs. 3.3–3.21) and IA-PB
//! (eqs. 3.22–3.40), with the worst-case perturbation \[Φ\] computed every cycle from the model's
//! parameter bounds \[Δ\] — by default in the tight form of [`phi_pb_tight`](crate::dynamics::phi_pb_tight) (each uncertain
//! parameter once: the exact range), optionally by IANEA* as printed (Alg. 4, [`Enclosure::Ianea`]).
//!
//! # IA-ID
//! Eq. 3.3 is missing from the text; eq. 3.4 (M q̈ = M₀ y + n₀ − n − ν + d) fixes it as
//! **u = M₀(q) y + n₀(q, q̇) − ν = NEA(q, q̇, y) − ν** — ν is *not* multiplied by M₀ (the reading
//! u = M₀(y − ν) + n₀ would make eq. 3.5's right-hand side w + M₀ν, not w + ν). Then eq. 3.5 gives
//! M(ë + K_D ė + K_P e) = w_ID + ν, eq. 3.11 ξ̇ = Aξ + BM⁻¹(ν + w) with ξ = (e, ė), and eq. 3.17
//! ν = −κ_P ‖ρ(\[Φ_ID\])‖² BᵀPξ, P from AᵀP + PA = −Q (eq. 3.13). With diagonal K_P = ω_n² I,
//! K_D = 2ζω_n I and Q = q·I, P is block-diagonal with one 2×2 block per joint (closed form in
//! [`lyapunov_2x2`]) and (BᵀPξ)_i = p₁₂ e_i + p₂₂ ė_i. So u = NEA(q, q̇, y) + κ_P‖ρ‖²(p₁₂e + p₂₂ė).
//!
//! # IA-PB
//! Eq. 3.22: u = NEA*(q, q̇, q̇_a, q̈_a) − ν with q̇_a = q̇_d + K_r e, q̈_a = q̈_d + K_r ė,
//! r = ė + K_r e (eq. 3.25), ν = −(κ(t)‖ρ(\[Φ_PB\])‖ + φ(t)) r (eq. 3.32), \[Φ_PB\] with d = 0
//! (the bounds of d are not assumed known, §3.4.1's last part), κ(t) = κ_P + κ_I ∫f(‖e‖),
//! φ(t) = φ_P + φ_I ∫f(‖e‖), f(‖e‖) = 0 inside ε, ‖e‖ outside. The "Λ" of ch. 2's PB (the Λ r term)
//! has no separate place in eq. 3.22: φ(t) r plays its role, and K_r is the gain of r = ė + K_r e
//! (the scenarios print K_r = 30 I, used as is).
//!
//! **Safe stop of the integral actions** ([`IntegralMode::SafeStop`], the default; the thesis's
//! future-work item of §3.6.2/§3.7, Fig. 3.14). The integrals grow only while all three hold:
//! 1. ‖e‖ ≥ ε (as the printed law);
//! 2. the error is not already being removed by the proportional gains: the low-passed ‖e‖
//!    (τ = 50 ms) does not fall faster than e-fold per [`IaPbGains::progress_tau`] (0.5 s). A large
//!    initial error is a transient that κ_P, φ_P remove by themselves; integrating ‖e‖ over it is
//!    what makes the naive gains explode (Fig. 3.14's 10·IC₂). The first 0.15 s after a start
//!    count as a transient while the filters settle;
//! 3. the command is not turning to noise: a high-pass energy detector (two cascaded first-order
//!    high-pass filters at [`IaPbGains::hf_cutoff_hz`], 100 Hz) compares the power of u above the
//!    band with u's power about its running mean (both exponentially averaged over 0.1 s); above
//!    [`IaPbGains::hf_limit`] (0.5 %) the integrals freeze. A cheap stand-in for the FFT block the
//!    thesis suggests: two filter states per joint and no buffer, so it runs every cycle without
//!    allocation; the cascade rejects the trajectory's 0.25–2 Hz content by > 60 dB.
//!
//! [`IntegralMode::Naive`] integrates as printed (to show Fig. 3.14), [`IntegralMode::Off`] keeps
//! κ = κ_P, φ = φ_P (robust stability only).
//!
//! # Coulomb friction
//! As the other model-based laws ([`CoulombSign`]), the nominal command takes β_c sign at the
//! reference velocity (q̇_d for IA-ID, q̇_a for IA-PB) by default. That changes the nominal by the
//! known s = β_c,0 (sign(v_ref) − sign(q̇)), so \[Φ\] is shifted by −s: the perturbation the law
//! must cover is w = NEA(Δ) − NEA(Δ₀) − s − d.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::{CoulombSign, JointController, Saturation};
use crate::control::trajectory::Sample;
use crate::dynamics::enclosure::phi_pb_tight_kin;
use crate::dynamics::rnea::{forward_kinematics, nea_star_kin};
use crate::dynamics::{nea_star, phi_pb, rho, DynModel, NoBounds};
use crate::interval::Interval;
use crate::model::{Model, MAX_DOF};
use crate::scalar::sign0;

/// How \[Φ\] is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Enclosure {
    /// Each uncertain parameter once ([`phi_pb_tight`](crate::dynamics::phi_pb_tight)): the exact range for one uncertain COM
    /// component per link.
    #[default]
    Tight,
    /// IANEA* as printed (Alg. 4, eqs. 3.39–3.40): wider by the dependency problem.
    Ianea,
}

/// The arguments and result of the last \[Φ\] evaluation, for plots and for checking the
/// enclosure against a known truth: w = NEA*(q, q̇, q̇_a, q̈_a, Δ) − NEA*(…, Δ₀) − `shift` − d
/// must lie in `phi` (IA-ID: q̇_a = q̇, q̈_a = y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhiRecord {
    pub q: [f64; MAX_DOF],
    pub qd: [f64; MAX_DOF],
    pub qd_a: [f64; MAX_DOF],
    pub qdd_a: [f64; MAX_DOF],
    /// The known change s of the nominal command by the Coulomb sign choice, N·m.
    pub shift: [f64; MAX_DOF],
    /// \[Φ\], N·m.
    pub phi: [Interval; MAX_DOF],
}

impl Default for PhiRecord {
    /// All arguments 0, \[Φ\] = 0.
    fn default() -> Self {
        Self::new()
    }
}

impl PhiRecord {
    /// The perturbation this record's \[Φ\] must contain when `truth` is the plant's true model
    /// and `nominal` the controller's (the same joints, N = `w.len()` ≤ both models' N):
    /// w = NEA*(q, q̇, q̇_a, q̈_a, Δ_truth) − NEA*(q, q̇, q̇_a, q̈_a, Δ₀) − s, N·m (eqs. 3.5–3.6
    /// and 3.26–3.27 with d = 0: a disturbance, bounded by the \[d\] inside \[Φ\], is not
    /// part of it). Evaluated in f64, at the arguments the law used (measured states).
    pub fn perturbation(&self, truth: &DynModel, nominal: &DynModel, w: &mut [f64]) {
        let n = w.len();
        let (mut wt, mut w0) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        let args = (&self.q[..n], &self.qd[..n], &self.qd_a[..n], &self.qdd_a[..n]);
        nea_star(truth, args.0, args.1, args.2, args.3, &mut wt[..n]);
        nea_star(nominal, args.0, args.1, args.2, args.3, &mut w0[..n]);
        for j in 0..n {
            w[j] = wt[j] - w0[j] - self.shift[j];
        }
    }

    /// How far `w` (N = `w.len()` components) lies outside \[Φ\] at worst, N·m: 0 when
    /// \[Φ\] ∋ w componentwise. w computed in f64 is allowed its own rounding, 1e-9·(1 + |w_j|).
    pub fn excess(&self, w: &[f64]) -> f64 {
        let mut worst = 0.0f64;
        for (j, &wj) in w.iter().enumerate() {
            let tol = 1e-9 * (1.0 + wj.abs());
            let out = (self.phi[j].lo - tol - wj).max(wj - self.phi[j].hi - tol);
            worst = worst.max(if out.is_nan() { f64::INFINITY } else { out });
        }
        worst
    }

    fn new() -> Self {
        PhiRecord {
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            qd_a: [0.0; MAX_DOF],
            qdd_a: [0.0; MAX_DOF],
            shift: [0.0; MAX_DOF],
            phi: [Interval::point(0.0); MAX_DOF],
        }
    }
}

/// P of AᵀP + PA = −q·I for A = [[0, 1], [−k_p, −k_d]] (eq. 3.13, one joint): (p₁₁, p₁₂, p₂₂).
///
/// From the three entries of the equation: −2k_p p₁₂ = −q, p₁₁ − k_d p₁₂ − k_p p₂₂ = 0,
/// 2(p₁₂ − k_d p₂₂) = −q.
pub fn lyapunov_2x2(kp: f64, kd: f64, q: f64) -> (f64, f64, f64) {
    let p12 = q / (2.0 * kp);
    let p22 = (p12 + 0.5 * q) / kd;
    let p11 = kp * p22 + kd * p12;
    (p11, p12, p22)
}

/// The controller model for the IA laws: the synthesized model with its bounds, and β_c,0.
fn ia_model(model: &Model) -> Result<(DynModel, [f64; MAX_DOF]), NoBounds> {
    let dm = DynModel::new(model);
    if dm.bounds().is_none() {
        return Err(NoBounds);
    }
    let mut bc = [0.0; MAX_DOF];
    for i in 0..dm.dof() {
        bc[i] = dm.links()[i].coulomb;
    }
    Ok((dm, bc))
}

/// \[Φ\] (already computed into `rec.phi`) shifted by −s; returns ‖ρ(\[Φ\])‖ (eqs. 3.7, 3.28).
fn shift_and_rho(n: usize, rec: &mut PhiRecord) -> f64 {
    for i in 0..n {
        if rec.shift[i] != 0.0 {
            rec.phi[i] -= Interval::point(rec.shift[i]);
        }
    }
    let mut rh = [0.0; MAX_DOF];
    rho(&rec.phi[..n], &mut rh[..n]);
    rh[..n].iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Gains of [`IaId`] (§3.5.3 / §3.6.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IaIdGains {
    /// ω_n, rad/s (K_P = ω_n² I).
    pub omega_n: f64,
    /// ζ (K_D = 2ζω_n I).
    pub zeta: f64,
    /// κ_P of eq. 3.17, (N·m)⁻².
    pub kappa_p: f64,
    /// Q = q·I of eq. 3.13.
    pub q: f64,
    /// Bound of each component of the input disturbance, |d_i| ≤ `disturbance`, N·m: \[d\] of
    /// eq. 3.39. 0 = none.
    pub disturbance: f64,
}

impl Default for IaIdGains {
    /// §3.6.1 (the arm): ω_n = 15, ζ = 0.65, κ_P = 2, Q = I, no disturbance bound.
    fn default() -> Self {
        IaIdGains { omega_n: 15.0, zeta: 0.65, kappa_p: 2.0, q: 1.0, disturbance: 0.0 }
    }
}

/// What both IA laws share: the controller model with its bounds, the Coulomb handling, how \[Φ\]
/// is computed, the saturation, and the last \[Φ\] with its arguments.
#[derive(Clone, Debug)]
struct IaCore {
    dm: DynModel,
    bc: [f64; MAX_DOF],
    sign: CoulombSign,
    how: Enclosure,
    sat: Saturation,
    /// \[d\] of eqs. 3.39/3.40 (zero for IA-PB, whose d is not assumed bounded).
    d: [Interval; MAX_DOF],
    rec: PhiRecord,
    rho_norm: f64,
    hit: [bool; MAX_DOF],
}

impl IaCore {
    fn new(model: &Model, disturbance: f64) -> Result<Self, NoBounds> {
        let (dm, bc) = ia_model(model)?;
        Ok(IaCore {
            dm,
            bc,
            sign: CoulombSign::default(),
            how: Enclosure::default(),
            sat: Saturation::from_model(model),
            d: [Interval::new(-disturbance, disturbance); MAX_DOF],
            rec: PhiRecord::new(),
            rho_norm: 0.0,
            hit: [false; MAX_DOF],
        })
    }
    /// Stores joint i's arguments of NEA* and the Coulomb shift for the reference velocity `v_ref`.
    #[inline]
    fn set(&mut self, i: usize, q: f64, qd: f64, qd_a: f64, qdd_a: f64, v_ref: f64) {
        self.rec.q[i] = q;
        self.rec.qd[i] = qd;
        self.rec.qd_a[i] = qd_a;
        self.rec.qdd_a[i] = qdd_a;
        let v = match self.sign {
            CoulombSign::Reference => v_ref,
            CoulombSign::Measured => qd,
        };
        self.rec.shift[i] = self.bc[i] * (sign0(v) - sign0(qd));
    }
    /// u = NEA*(stored arguments) + s + gain·`dir`, saturated; \[Φ\] and ‖ρ‖ updated. Returns the
    /// number of saturated joints.
    fn command(&mut self, gain: impl FnOnce(f64) -> f64, dir: &[f64], tau: &mut [f64]) -> usize {
        let n = self.dm.dof();
        let (dm, r) = (&self.dm, &mut self.rec);
        let args = (&r.q[..n], &r.qd[..n], &r.qd_a[..n], &r.qdd_a[..n]);
        let res = match self.how {
            Enclosure::Tight => {
                // One forward pass of Alg. 3 for the nominal NEA* and [Φ].
                let kin = forward_kinematics::<true, f64>(dm, args.0, args.1, args.2, args.3, dm.gravity_dh0());
                nea_star_kin(dm, &kin, args.1, args.3, &mut tau[..n]);
                phi_pb_tight_kin(dm, &kin, args.1, args.3, &self.d[..n], &mut r.phi[..n])
            }
            Enclosure::Ianea => {
                nea_star(dm, args.0, args.1, args.2, args.3, &mut tau[..n]);
                phi_pb(dm, args.0, args.1, args.2, args.3, &self.d[..n], &mut r.phi[..n])
            }
        };
        // The model was checked for bounds at construction.
        debug_assert!(res.is_ok());
        self.rho_norm = shift_and_rho(n, r);
        let g = gain(self.rho_norm);
        for i in 0..n {
            tau[i] += self.rec.shift[i] + g * dir[i];
        }
        self.sat.apply(tau, &mut self.hit)
    }
}

/// The builder and inspection methods both IA controllers share.
macro_rules! ia_common {
    ($t:ty, $phi:literal) => {
        impl $t {
            /// How \[Φ\] is computed (default [`Enclosure::Tight`]).
            pub fn with_enclosure(mut self, how: Enclosure) -> Self {
                self.core.how = how;
                self
            }
            /// Where the Coulomb sign of the nominal command is evaluated (default: the reference
            /// velocity, q̇_d for IA-ID, q̇_a for IA-PB).
            pub fn with_coulomb_sign(mut self, sign: CoulombSign) -> Self {
                self.core.sign = sign;
                self
            }
            /// Saturation (default: the model's limits).
            pub fn with_saturation(mut self, sat: Saturation) -> Self {
                self.core.sat = sat;
                self
            }
            #[doc = concat!("The last \\[", $phi, "\\] and its arguments.")]
            pub fn last_phi(&self) -> &PhiRecord {
                &self.core.rec
            }
            #[doc = concat!("‖ρ(\\[", $phi, "\\])‖ of the last step, N·m.")]
            pub fn rho_norm(&self) -> f64 {
                self.core.rho_norm
            }
        }
    };
}

/// Interval-arithmetic inverse-dynamics control (IA-ID, eqs. 3.3–3.21; see the module docs):
/// u = NEA(q, q̇, y) + κ_P ‖ρ(\[Φ_ID\])‖² BᵀPξ.
#[derive(Clone, Debug)]
pub struct IaId {
    core: IaCore,
    kp: f64,
    kd: f64,
    p12: f64,
    p22: f64,
    kappa: f64,
}

impl IaId {
    /// From a synthesized model that carries bounds \[Δ\] (else [`NoBounds`]).
    pub fn new(model: &Model, g: IaIdGains) -> Result<Self, NoBounds> {
        let kp = g.omega_n * g.omega_n;
        let kd = 2.0 * g.zeta * g.omega_n;
        let (_, p12, p22) = lyapunov_2x2(kp, kd, g.q);
        Ok(IaId { core: IaCore::new(model, g.disturbance)?, kp, kd, p12, p22, kappa: g.kappa_p })
    }
}
ia_common!(IaId, "Φ_ID");

impl JointController for IaId {
    fn dof(&self) -> usize {
        self.core.dm.dof()
    }
    fn gains_text(&self) -> String {
        format!(
            "IA-ID (eqs. 3.3–3.21): K_P = {:.1} s⁻², K_D = {:.2} s⁻¹, κ_P = {}, P from Q = I per joint, [Φ_ID] by interval arithmetic",
            self.kp, self.kd, self.kappa
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], r: &Sample, _dt: f64, tau: &mut [f64]) -> usize {
        let n = self.core.dm.dof();
        let mut z = [0.0; MAX_DOF];
        for i in 0..n {
            let e = r.derivs[0][i] - q[i];
            let ed = r.derivs[1][i] - qd[i];
            // NEA(q, q̇, y) = NEA*(q, q̇, q̇, y).
            self.core.set(i, q[i], qd[i], qd[i], r.derivs[2][i] + self.kd * ed + self.kp * e, r.derivs[1][i]);
            z[i] = self.p12 * e + self.p22 * ed;
        }
        let kappa = self.kappa;
        self.core.command(|rho| kappa * rho * rho, &z[..n], tau)
    }
    fn reset(&mut self) {}
    fn phi(&self) -> Option<&PhiRecord> {
        Some(&self.core.rec)
    }
    fn phi_model(&self) -> Option<&DynModel> {
        Some(&self.core.dm)
    }
}

/// How IA-PB's κ(t), φ(t) integrate f(‖e‖).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegralMode {
    /// Grow only outside ε, while the error is not already decaying and the command's
    /// high-frequency power is below the limit (module docs).
    #[default]
    SafeStop,
    /// As printed: ∫f(‖e‖) always (Fig. 3.14's orange run).
    Naive,
    /// κ = κ_P, φ = φ_P (κ_I = φ_I = 0, Fig. 3.14's blue run).
    Off,
}

/// Gains of [`IaPb`] (§3.5.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IaPbGains {
    /// Required precision ε, rad.
    pub epsilon: f64,
    /// κ_P ≥ 1, (N·m)⁻¹.
    pub kappa_p: f64,
    /// κ_I, (N·m)⁻¹ (rad·s)⁻¹.
    pub kappa_i: f64,
    /// φ_P ≥ 1, N·m·s/rad.
    pub phi_p: f64,
    /// φ_I, N·m/rad².
    pub phi_i: f64,
    /// K_r (every joint), s⁻¹.
    pub kr: f64,
    /// How the integrals grow.
    pub mode: IntegralMode,
    /// Safe stop: e-fold time below which a falling ‖e‖ counts as progress, s.
    pub progress_tau: f64,
    /// Safe stop: corner of the high-pass energy detector, Hz.
    pub hf_cutoff_hz: f64,
    /// Safe stop: share of u's power above the corner that freezes the integrals.
    pub hf_limit: f64,
}

impl Default for IaPbGains {
    /// §3.5.3 as printed: ε = 1e-2, κ_P = κ_I = 2, φ_P = φ_I = 100, K_r = 30; safe stop.
    fn default() -> Self {
        IaPbGains {
            epsilon: 1e-2,
            kappa_p: 2.0,
            kappa_i: 2.0,
            phi_p: 100.0,
            phi_i: 100.0,
            kr: 30.0,
            mode: IntegralMode::SafeStop,
            progress_tau: 0.5,
            hf_cutoff_hz: 100.0,
            hf_limit: 2e-2,
        }
    }
}

/// The safe stop's detectors (module docs), fixed-size state.
#[derive(Clone, Copy, Debug)]
struct SafeStop {
    /// Low-passed ‖e‖ and its previous value.
    e_lp: f64,
    e_prev: f64,
    rate_lp: f64,
    /// Two high-pass stages per joint: (state, previous input) each.
    hp1: [f64; MAX_DOF],
    hp1_in: [f64; MAX_DOF],
    hp2: [f64; MAX_DOF],
    hp2_in: [f64; MAX_DOF],
    mean: [f64; MAX_DOF],
    p_hf: f64,
    p_all: f64,
    started: bool,
    /// Time since the first update, s: the filters settle for [`WARM_UP`] before the integrals may grow.
    age: f64,
}

/// Settling time of the safe stop's filters (a few of their 50–100 ms time constants), s.
const WARM_UP: f64 = 0.15;

impl SafeStop {
    fn new() -> Self {
        SafeStop {
            e_lp: 0.0,
            e_prev: 0.0,
            rate_lp: 0.0,
            hp1: [0.0; MAX_DOF],
            hp1_in: [0.0; MAX_DOF],
            hp2: [0.0; MAX_DOF],
            hp2_in: [0.0; MAX_DOF],
            mean: [0.0; MAX_DOF],
            p_hf: 0.0,
            p_all: 0.0,
            started: false,
            age: 0.0,
        }
    }

    /// Feeds one cycle; returns (error decaying, HF share of u's power).
    fn update(&mut self, n: usize, e_norm: f64, u: &[f64], dt: f64, g: &IaPbGains) -> (bool, f64) {
        let lp = |tau: f64| dt / (tau + dt);
        if !self.started {
            self.started = true;
            self.e_lp = e_norm;
            self.e_prev = e_norm;
            for i in 0..n {
                self.hp1_in[i] = u[i];
                self.hp2_in[i] = 0.0;
                self.mean[i] = u[i];
            }
        }
        self.e_prev = self.e_lp;
        self.e_lp += lp(0.05) * (e_norm - self.e_lp);
        self.rate_lp += lp(0.05) * ((self.e_lp - self.e_prev) / dt - self.rate_lp);
        self.age += dt;
        let decaying = self.age < WARM_UP || self.rate_lp < -self.e_lp / g.progress_tau;

        let rc = 1.0 / (2.0 * core::f64::consts::PI * g.hf_cutoff_hz);
        let a = rc / (rc + dt);
        let (mut hf, mut all) = (0.0, 0.0);
        for i in 0..n {
            self.hp1[i] = a * (self.hp1[i] + u[i] - self.hp1_in[i]);
            self.hp1_in[i] = u[i];
            self.hp2[i] = a * (self.hp2[i] + self.hp1[i] - self.hp2_in[i]);
            self.hp2_in[i] = self.hp1[i];
            self.mean[i] += lp(0.1) * (u[i] - self.mean[i]);
            hf += self.hp2[i] * self.hp2[i];
            let dev = u[i] - self.mean[i];
            all += dev * dev;
        }
        self.p_hf += lp(0.1) * (hf - self.p_hf);
        self.p_all += lp(0.1) * (all - self.p_all);
        let share = if self.p_all > 0.0 { self.p_hf / self.p_all } else { 0.0 };
        (decaying, share)
    }
}

/// Interval-arithmetic passivity-based control (IA-PB, eqs. 3.22–3.40; see the module docs):
/// u = NEA*(q, q̇, q̇_a, q̈_a) + (κ(t)‖ρ(\[Φ_PB\])‖ + φ(t)) r.
#[derive(Clone, Debug)]
pub struct IaPb {
    core: IaCore,
    g: IaPbGains,
    integral: f64,
    stop: SafeStop,
}

impl IaPb {
    /// From a synthesized model that carries bounds \[Δ\] (else [`NoBounds`]).
    pub fn new(model: &Model, g: IaPbGains) -> Result<Self, NoBounds> {
        Ok(IaPb { core: IaCore::new(model, 0.0)?, g, integral: 0.0, stop: SafeStop::new() })
    }
    /// (κ(t), φ(t)) now.
    pub fn kappa_phi(&self) -> (f64, f64) {
        (self.g.kappa_p + self.g.kappa_i * self.integral, self.g.phi_p + self.g.phi_i * self.integral)
    }
}
ia_common!(IaPb, "Φ_PB");

impl JointController for IaPb {
    fn dof(&self) -> usize {
        self.core.dm.dof()
    }
    fn gains_text(&self) -> String {
        let g = &self.g;
        format!(
            "IA-PB (eqs. 3.22–3.40): K_r = Λ = {} s⁻¹, ε = {} rad, κ_P = {}, κ_I = {}, φ_P = {}, φ_I = {}, integral action {:?}",
            g.kr, g.epsilon, g.kappa_p, g.kappa_i, g.phi_p, g.phi_i, g.mode
        )
    }
    fn step(&mut self, q: &[f64], qd: &[f64], s: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        let n = self.core.dm.dof();
        let mut r = [0.0; MAX_DOF];
        let mut e2 = 0.0;
        for i in 0..n {
            let e = s.derivs[0][i] - q[i];
            let ed = s.derivs[1][i] - qd[i];
            e2 += e * e;
            let qd_a = s.derivs[1][i] + self.g.kr * e;
            self.core.set(i, q[i], qd[i], qd_a, s.derivs[2][i] + self.g.kr * ed, qd_a);
            r[i] = ed + self.g.kr * e;
        }
        let e_norm = e2.sqrt();
        let (kappa, phi) = self.kappa_phi();
        let k = self.core.command(|rho| kappa * rho + phi, &r[..n], tau);
        let f = if e_norm < self.g.epsilon { 0.0 } else { e_norm };
        match self.g.mode {
            IntegralMode::Off => {}
            IntegralMode::Naive => self.integral += f * dt,
            IntegralMode::SafeStop => {
                let (decaying, hf) = self.stop.update(n, e_norm, &tau[..n], dt, &self.g);
                if f > 0.0 && !decaying && hf < self.g.hf_limit && k == 0 {
                    self.integral += f * dt;
                }
            }
        }
        k
    }
    fn reset(&mut self) {
        self.integral = 0.0;
        self.stop = SafeStop::new();
    }
    fn phi(&self) -> Option<&PhiRecord> {
        Some(&self.core.rec)
    }
    fn phi_model(&self) -> Option<&DynModel> {
        Some(&self.core.dm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::examples::planar2;

    /// How far w lies outside \[Φ\]: 0 inside (up to w's own rounding), the distance to the
    /// nearer bound outside, infinite for a NaN w.
    #[test]
    fn excess_measures_how_far_w_lies_outside_phi() {
        let mut rec = PhiRecord::default();
        rec.phi[0] = Interval::new(-1.0, 2.0);
        rec.phi[1] = Interval::new(0.5, 0.5);
        assert_eq!(rec.excess(&[2.0, 0.5]), 0.0);
        assert_eq!(rec.excess(&[-1.0, 0.5 + 1e-12]), 0.0);
        let e = rec.excess(&[2.25, 0.5]);
        assert!((e - 0.25).abs() < 1e-8, "{e}");
        let e = rec.excess(&[0.0, 0.0]);
        assert!((e - 0.5).abs() < 1e-8, "{e}");
        assert_eq!(rec.excess(&[f64::NAN, 0.5]), f64::INFINITY);
    }

    /// With the truth equal to the nominal model, w is −s (the known Coulomb shift) alone.
    #[test]
    fn perturbation_at_the_nominal_truth_is_minus_the_shift() {
        let model = planar2();
        let dm = DynModel::new(&model);
        let mut rec = PhiRecord::default();
        rec.q[..2].copy_from_slice(&[0.3, -0.4]);
        rec.qd[..2].copy_from_slice(&[0.5, 0.2]);
        rec.qd_a[..2].copy_from_slice(&[0.6, 0.1]);
        rec.qdd_a[..2].copy_from_slice(&[1.0, -2.0]);
        rec.shift[..2].copy_from_slice(&[0.7, -0.1]);
        let mut w = [0.0; 2];
        rec.perturbation(&dm, &dm, &mut w);
        assert_eq!(w, [-0.7, 0.1]);
        // A heavier truth moves w by the difference of the two models' NEA*.
        let mut heavy = dm.clone();
        let mut p = heavy.links()[1];
        p.mass *= 1.5;
        heavy.set_link_params(1, p);
        rec.perturbation(&heavy, &dm, &mut w);
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        nea_star(&heavy, &rec.q[..2], &rec.qd[..2], &rec.qd_a[..2], &rec.qdd_a[..2], &mut a);
        nea_star(&dm, &rec.q[..2], &rec.qd[..2], &rec.qd_a[..2], &rec.qdd_a[..2], &mut b);
        assert!(w[1] != 0.1 && (w[1] - (a[1] - b[1] + 0.1)).abs() < 1e-12, "{w:?}");
    }

    #[test]
    fn lyapunov_solution_solves_eq_3_13() {
        for (kp, kd, q) in [(1600.0, 72.0, 1.0), (225.0, 19.5, 1.0), (4.0, 0.3, 2.5)] {
            let (p11, p12, p22) = lyapunov_2x2(kp, kd, q);
            // AᵀP + PA + Q with A = [[0, 1], [−kp, −kd]].
            let r11 = -2.0 * kp * p12 + q;
            let r12 = p11 - kd * p12 - kp * p22;
            let r22 = 2.0 * (p12 - kd * p22) + q;
            for r in [r11, r12, r22] {
                assert!(r.abs() < 1e-12 * (1.0 + kp), "residual {r}");
            }
            assert!(p11 > 0.0 && p11 * p22 - p12 * p12 > 0.0, "P not positive definite");
        }
    }

    #[test]
    fn ia_controllers_refuse_a_model_without_bounds() {
        let mut m = planar2();
        m.bounds = None;
        assert!(IaId::new(&m, IaIdGains::default()).is_err());
        assert!(IaPb::new(&m, IaPbGains::default()).is_err());
    }

    /// On the nominal model the interval term is the robustifying feedback only: at e = ė = 0,
    /// IA-ID and IA-PB both command exactly NEA(q, q̇, q̈_d), whatever [Φ].
    #[test]
    fn on_the_reference_the_robust_terms_vanish() {
        let m = planar2();
        let dm = DynModel::new(&m);
        let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        s.derivs[0][..2].copy_from_slice(&[0.3, -0.2]);
        s.derivs[1][..2].copy_from_slice(&[0.5, 0.1]);
        s.derivs[2][..2].copy_from_slice(&[-1.0, 2.0]);
        let mut want = [0.0; 2];
        crate::dynamics::nea(&dm, &s.derivs[0][..2], &s.derivs[1][..2], &s.derivs[2][..2], &mut want);
        let mut a = IaId::new(&m, IaIdGains::default()).unwrap();
        let mut b = IaPb::new(&m, IaPbGains::default()).unwrap();
        let (mut ua, mut ub) = ([0.0; 2], [0.0; 2]);
        a.step(&s.derivs[0][..2], &s.derivs[1][..2], &s, 1e-3, &mut ua);
        b.step(&s.derivs[0][..2], &s.derivs[1][..2], &s, 1e-3, &mut ub);
        for i in 0..2 {
            assert!((ua[i] - want[i]).abs() < 1e-9 && (ub[i] - want[i]).abs() < 1e-9, "{ua:?} {ub:?} {want:?}");
        }
        assert!(a.rho_norm() > 1.0 && b.rho_norm() > 1.0, "planar2's [Δ] gives a non-trivial [Φ]");
    }

    /// The robust term pushes along BᵀPξ (IA-ID) and r (IA-PB) with the gains of eqs. 3.17, 3.32.
    #[test]
    fn robust_terms_have_the_printed_gains() {
        let m = planar2();
        let dm = DynModel::new(&m);
        let s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        let (q, qd) = ([0.01, -0.02], [0.03, 0.05]);
        let g = IaIdGains { omega_n: 40.0, zeta: 0.9, kappa_p: 3.5, q: 1.0, disturbance: 0.0 };
        let mut a = IaId::new(&m, g).unwrap();
        let mut u = [0.0; 2];
        a.step(&q, &qd, &s, 1e-3, &mut u);
        let (kp, kd) = (1600.0, 72.0);
        let (_, p12, p22) = lyapunov_2x2(kp, kd, 1.0);
        let y: Vec<f64> = (0..2).map(|i| kd * (-qd[i]) + kp * (-q[i])).collect();
        let mut nom = [0.0; 2];
        crate::dynamics::nea(&dm, &q, &qd, &y, &mut nom);
        let rho2 = a.rho_norm() * a.rho_norm();
        for i in 0..2 {
            let want = nom[i] + 3.5 * rho2 * (p12 * (-q[i]) + p22 * (-qd[i]));
            assert!((u[i] - want).abs() < 1e-9 * (1.0 + want.abs()), "{} vs {want}", u[i]);
        }
        let mut b = IaPb::new(&m, IaPbGains { mode: IntegralMode::Off, ..IaPbGains::default() }).unwrap();
        b.step(&q, &qd, &s, 1e-3, &mut u);
        let qa: Vec<f64> = (0..2).map(|i| 30.0 * (-q[i])).collect();
        let qdda: Vec<f64> = (0..2).map(|i| 30.0 * (-qd[i])).collect();
        crate::dynamics::nea_star(&dm, &q, &qd, &qa, &qdda, &mut nom);
        for i in 0..2 {
            let r = -qd[i] + 30.0 * (-q[i]);
            let want = nom[i] + (2.0 * b.rho_norm() + 100.0) * r;
            assert!((u[i] - want).abs() < 1e-9 * (1.0 + want.abs()), "{} vs {want}", u[i]);
        }
    }

    /// Safe stop: a decaying transient does not integrate, a standing error does, and a command
    /// that turns to high-frequency noise freezes the integral.
    #[test]
    fn safe_stop_integrates_only_a_standing_error() {
        let m = planar2();
        let s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        let dt = 1e-3;
        let g = IaPbGains::default();
        // Decaying: ‖e‖ = 0.2 e^{−t/0.1}.
        let mut c = IaPb::new(&m, g).unwrap();
        let mut u = [0.0; 2];
        for k in 0..300 {
            let e = 0.2 * (-(k as f64) * dt / 0.1).exp();
            c.step(&[-e, 0.0], &[e / 0.1, 0.0], &s, dt, &mut u);
        }
        let decaying = c.integral;
        // Standing: ‖e‖ = 0.02 constant.
        let mut c = IaPb::new(&m, g).unwrap();
        for _ in 0..600 {
            c.step(&[-0.02, 0.0], &[0.0, 0.0], &s, dt, &mut u);
        }
        let standing = c.integral;
        let mut naive = IaPb::new(&m, IaPbGains { mode: IntegralMode::Naive, ..g }).unwrap();
        for k in 0..300 {
            let e = 0.2 * (-(k as f64) * dt / 0.1).exp();
            naive.step(&[-e, 0.0], &[e / 0.1, 0.0], &s, dt, &mut u);
        }
        // 600 cycles of ‖e‖ = 0.02 integrate to (0.6 − 0.15 s warm-up)·0.02 = 9e-3 when nothing blocks.
        assert!(standing > 0.5 * 9e-3, "standing error integrated only {standing}");
        assert!(decaying < 0.1 * naive.integral, "decaying {decaying} vs naive {}", naive.integral);
        // Noise: ±1 mrad alternating velocity at 500 Hz, e = 0.02 standing.
        let mut c = IaPb::new(&m, g).unwrap();
        for k in 0..600 {
            let v = if k % 2 == 0 { 0.5 } else { -0.5 };
            c.step(&[-0.02, 0.0], &[v, -v], &s, dt, &mut u);
        }
        assert!(c.integral < 0.25 * standing, "noisy command still integrates: {} vs {standing}", c.integral);
    }
}
