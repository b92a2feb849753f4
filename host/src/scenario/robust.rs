//! The simulation test bed of thesis §3.5 (Tab. 3.2, Tab. 3.3, eq. 3.44): the two-link planar arm
//! `planar2` in the vertical plane, controller and plant connected directly (no bus), to compare
//! the robust controllers of ch. 3 under the four scenarios S1–S4.
//!
//! * Controllers' model: synthesized from the `planar2` records (nominal δ = 0: m₂ = 5 kg,
//!   I₂ = 10/12 kg·m², lc₂ = 0.5 m) with their bounds \[Δ\] (δ_m ∈ [0, 5], δ_I ∈ [0, 15/12],
//!   δ_c ∈ [0, 0.025]).
//! * Plant: [`sim::plant::Plant`] built straight from the module chain with link 2's body replaced
//!   by the truth ([`Truth`]; default the upper corner m₂ = 10 kg, I₂ = 25/12 kg·m², lc₂ = 0.525 m,
//!   as §3.5 states), friction off (§3.5 neglects it). Integrated by classical RK4 on the plant's
//!   forward dynamics with step [`ScenarioSpec::plant_step`] (default 10⁻⁴ s, so a 1 kHz scenario
//!   takes 10 steps per sample), the command held (zero-order hold) over each sample.
//! * Tab. 3.3: S1 10 kHz (standing in for "continuous"), no noise; S2 1 kHz, Gaussian velocity
//!   noise σ = 3·10⁻³ rad/s; S3 10 kHz, input disturbance d; S4 1 kHz, d and σ = 10⁻². d: each
//!   component uniform in [−10/√2, 10/√2] N·m (so ‖d‖ ≤ 10), resampled every 1 ms, seeded.
//! * Reference eq. 3.44 read as q_d = (π/4·s, −π/8·s), s = sin(πt/2)·sin(πt); q(0) = (0.02, −0.02),
//!   q̇(0) = 0.
//!
//! Metrics ([`ScenarioReport`]): max‖e‖ after 2 s; the time after which ‖e‖ < ε = 10⁻² until the
//! end; RMS and max of ‖u‖; total variation Σ‖u_k − u_{k−1}‖/T; the share of u's power above
//! 100 Hz (t ≥ 2 s, mean removed, by FFT); for the IA controllers the share of samples whose \[Φ\]
//! contains the true w (computed with the truth's parameters) and the mean ratio of \[Φ\]'s width
//! to the exact range over \[Δ\] (sampled every 10 ms).

// Index loops over the two joints' parallel arrays read more clearly than zipped iterators.
#![allow(clippy::needless_range_loop)]

use super::hf_power_share;
use crate::control::trajectory::Sample;
use crate::control::uncertainty::{estimate_cr_bounds, estimate_ra_bounds, SampleSpace};
use crate::control::{
    ClassicalRobust, CrGains, Enclosure, IaId, IaIdGains, IaPb, IaPbGains, IdGains, InverseDynamics, JointController,
    PhiRecord, RAlphaGains, RAlphaTracker,
};
use crate::dynamics::{enclosure::sampled_range, DynModel};
use crate::model::catalog::load_assembly;
use crate::model::synthesis::synthesize;
use crate::model::{Model, ModuleInstance, MAX_DOF};
use protocol::{Inertia, RigidBody, Unit};
use sim::noise::SplitMix64;
use sim::plant::{Plant, PlantOptions};
use std::f64::consts::PI;

/// Required precision ε of Tab. 3.3, rad.
pub const EPSILON: f64 = 1e-2;
/// Bound of each disturbance component, N·m (‖d‖ ≤ 10 for the two joints).
pub const D_COMPONENT: f64 = 7.071_067_811_865_475; // 10/√2
/// Disturbance resampling period, s.
pub const D_PERIOD: f64 = 1e-3;
/// Start of the steady-state window of max‖e‖ and the HF power share, s.
pub const STEADY_FROM: f64 = 2.0;
/// Band edge of the HF power share, Hz.
pub const HF_EDGE_HZ: f64 = 100.0;

/// A scenario of Tab. 3.3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ScenarioId {
    S1,
    S2,
    S3,
    S4,
}

impl ScenarioId {
    /// Control (sampling) rate, Hz.
    pub fn rate_hz(self) -> f64 {
        match self {
            ScenarioId::S1 | ScenarioId::S3 => 10_000.0,
            ScenarioId::S2 | ScenarioId::S4 => 1_000.0,
        }
    }
    /// σ of the Gaussian velocity noise, rad/s.
    pub fn velocity_noise(self) -> f64 {
        match self {
            ScenarioId::S1 | ScenarioId::S3 => 0.0,
            ScenarioId::S2 => 3e-3,
            ScenarioId::S4 => 1e-2,
        }
    }
    /// Whether the input disturbance d acts.
    pub fn disturbed(self) -> bool {
        matches!(self, ScenarioId::S3 | ScenarioId::S4)
    }
    /// The CLI name.
    pub fn name(self) -> &'static str {
        ["s1", "s2", "s3", "s4"][self as usize]
    }
}

/// The controllers of §3.5.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScenarioController {
    /// Nominal inverse dynamics (eq. 2.31).
    Id,
    /// Classical robust control (eq. 3.45).
    Cr,
    /// IA-ID (eqs. 3.3–3.21).
    IaId,
    /// IA-PB (eqs. 3.22–3.40).
    IaPb,
    /// r-α tracker (§3.5.2).
    Ra,
}

impl ScenarioController {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        ["id", "cr", "ia-id", "ia-pb", "ra"][self as usize]
    }
}

/// Where the plant's link 2 lies in \[Δ\] of Tab. 3.2.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Truth {
    /// δ = 0 (the nominal model is exact).
    Lower,
    /// δ at its maximum: m₂ = 10 kg, I₂ = 25/12 kg·m², lc₂ = 0.525 m (§3.5).
    Upper,
    /// Half way.
    Mid,
    /// Each δ uniform in its range, from the seed.
    Seed,
}

/// Which gains: the ones §3.5.3 prints, or the scenario defaults (where the printed ones do not
/// work at the scenario's rate, see [`ScenarioGains::for_scenario`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GainSet {
    Default,
    Printed,
}

/// All controller gains of a scenario run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenarioGains {
    pub id: IdGains,
    pub ia_id: IaIdGains,
    pub ia_pb: IaPbGains,
    pub cr: CrGains,
    pub ra: RAlphaGains,
}

impl ScenarioGains {
    /// §3.5.3 as printed: ID ω_n = 40, ζ = 0.9; IA-ID κ_P = 3.5, Q = I; CR δ = 0.04; IA-PB
    /// ε = 10⁻², κ_P = κ_I = 2, K_r = 30, φ_P = φ_I = 100; r-α r = 10⁻², α = 1, Λ = I, Q = 35 I,
    /// δ_zc = 7·10⁻⁵.
    pub fn printed() -> Self {
        ScenarioGains {
            id: IdGains { omega_n: 40.0, zeta: 0.9, ki: 0.0 },
            ia_id: IaIdGains { omega_n: 40.0, zeta: 0.9, kappa_p: 3.5, q: 1.0, disturbance: 0.0 },
            ia_pb: IaPbGains::default(),
            cr: CrGains::default(),
            ra: RAlphaGains::default(),
        }
    }
    /// The scenario defaults: the printed gains except where they do not meet the scenario's
    /// claim at its rate (measured with `modrob scenario SCENARIO --controller C --gains printed`):
    /// * IA-ID at 1 kHz (S2, S4): κ_P = 1 instead of 3.5 — the printed κ_P drives the 1 kHz loop
    ///   with σ = 3e-3 rad/s velocity noise into saturation (max‖e‖ 0.90 rad, 97 % of u's power
    ///   above 100 Hz); κ_P = 1 gives 8.6e-3 rad.
    /// * IA-PB: κ_I = 200, φ_I = 10⁴ instead of 2 and 100 — with the printed integral gains ‖e‖
    ///   hovers just above ε and the gains grow too slowly to matter in 10 s (t_enter 9.72 s in S3,
    ///   9.75 s in S4); with these, t_enter = 1.39 s in both, and the safe stop keeps them from
    ///   chattering after a large initial error.
    pub fn for_scenario(s: ScenarioId) -> Self {
        let mut g = Self::printed();
        if s.rate_hz() < 5_000.0 {
            g.ia_id.kappa_p = 1.0;
        }
        g.ia_pb.kappa_i = 200.0;
        g.ia_pb.phi_i = 1e4;
        g
    }
}

/// One scenario run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenarioSpec {
    pub scenario: ScenarioId,
    pub controller: ScenarioController,
    /// Duration, s.
    pub duration: f64,
    pub seed: u64,
    pub truth: Truth,
    pub gains: ScenarioGains,
    /// IA controllers: how \[Φ\] is computed.
    pub enclosure: Enclosure,
    /// RK4 step of the plant, s (rounded down to divide the sample period).
    pub plant_step: f64,
    /// Initial error q_d(0) − q(0) is scaled by this (1 = §3.5's q(0) = (0.02, −0.02)).
    pub ic_scale: f64,
}

impl ScenarioSpec {
    /// §3.5's setup for `scenario` and `controller`: 10 s, seed 1, truth at the upper corner,
    /// the scenario's default gains, tight enclosure, plant step 10⁻⁴ s.
    pub fn new(scenario: ScenarioId, controller: ScenarioController) -> Self {
        ScenarioSpec {
            scenario,
            controller,
            duration: 10.0,
            seed: 1,
            truth: Truth::Upper,
            gains: ScenarioGains::for_scenario(scenario),
            enclosure: Enclosure::Tight,
            plant_step: 1e-4,
            ic_scale: 1.0,
        }
    }
}

/// The metrics of a run (the JSON line of `modrob scenario`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ScenarioReport {
    pub scenario: ScenarioId,
    pub controller: ScenarioController,
    /// max‖e‖ for t ≥ 2 s and the other metrics.
    #[serde(flatten)]
    pub tracking: super::TrackingMetrics,
}

/// Time series of a run, for plots.
#[derive(Clone, Debug, Default)]
pub struct ScenarioTrace {
    /// (t, ‖e‖) per sample.
    pub e_norm: Vec<(f64, f64)>,
    /// (t, ‖u‖) per sample.
    pub u_norm: Vec<(f64, f64)>,
    /// IA controllers: per joint (t, Φ̲, Φ̄, w).
    pub phi: Vec<Vec<(f64, f64, f64, f64)>>,
}

/// What can go wrong setting a scenario up.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("the planar2 assembly: {0}")]
    Assembly(String),
    #[error("the plant: {0}")]
    Plant(#[from] sim::plant::PlantError),
    #[error("{0}")]
    Spec(String),
}

/// q_d, q̇_d, q̈_d of eq. 3.44 at `t`.
pub fn reference(t: f64) -> Sample {
    let (a, b) = (PI / 2.0, PI);
    let (sa, ca) = (a * t).sin_cos();
    let (sb, cb) = (b * t).sin_cos();
    let s = [sa * sb, a * ca * sb + b * sa * cb, -(a * a + b * b) * sa * sb + 2.0 * a * b * ca * cb];
    let mut out = Sample { derivs: [[0.0; MAX_DOF]; 5] };
    for k in 0..3 {
        out.derivs[k][0] = PI / 4.0 * s[k];
        out.derivs[k][1] = -PI / 8.0 * s[k];
    }
    out
}

/// Link 2's (m, lc, I) for `truth` (Tab. 3.2: m = 5 + δ_m, lc = 0.5 + δ_c, I = 10/12 + δ_I).
pub fn truth_link2(truth: Truth, seed: u64) -> (f64, f64, f64) {
    let (dm, dc, di) = match truth {
        Truth::Lower => (0.0, 0.0, 0.0),
        Truth::Upper => (5.0, 0.025, 15.0 / 12.0),
        Truth::Mid => (2.5, 0.0125, 7.5 / 12.0),
        Truth::Seed => {
            let mut r = SplitMix64(seed ^ 0x7207_4B1D);
            (r.range(0.0, 5.0), r.range(0.0, 0.025), r.range(0.0, 15.0 / 12.0))
        }
    };
    (5.0 + dm, 0.5 + dc, 10.0 / 12.0 + di)
}

/// The `planar2` modules with link 2's body set to (m, lc, I): COM (lc, 0, 0) in the link
/// module's input frame, I about the COM diag(0.01, I, I) (the catalog's slender bar), stored
/// about the frame origin (the [`RigidBody`] convention).
fn with_link2(modules: &[ModuleInstance], (m, lc, i): (f64, f64, f64)) -> Result<Vec<ModuleInstance>, ScenarioError> {
    let mut out = modules.to_vec();
    let link2 = out
        .iter_mut()
        .find(|mi| mi.data.identity.name.as_str() == "planar2-link2")
        .ok_or_else(|| ScenarioError::Assembly("no module planar2-link2".into()))?;
    let Some(Unit::Link { unit, .. }) = link2.data.units.first_mut() else {
        return Err(ScenarioError::Assembly("planar2-link2 is not a link module".into()));
    };
    let steiner = m * lc * lc;
    unit.body = RigidBody {
        mass: m,
        com: [lc, 0.0, 0.0],
        inertia: Inertia { xx: 0.01, yy: i + steiner, zz: i + steiner, xy: 0.0, xz: 0.0, yz: 0.0 },
    };
    Ok(out)
}

// One per run: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
enum Ctrl {
    Id(InverseDynamics),
    IaId(IaId),
    IaPb(IaPb),
    Cr(ClassicalRobust),
    Ra(RAlphaTracker),
}

impl Ctrl {
    fn as_dyn(&mut self) -> &mut dyn JointController {
        match self {
            Ctrl::Id(c) => c,
            Ctrl::IaId(c) => c,
            Ctrl::IaPb(c) => c,
            Ctrl::Cr(c) => c,
            Ctrl::Ra(c) => c,
        }
    }
    fn phi(&self) -> Option<&PhiRecord> {
        match self {
            Ctrl::IaId(c) => Some(c.last_phi()),
            Ctrl::IaPb(c) => Some(c.last_phi()),
            _ => None,
        }
    }
}

/// Max ‖q̈_d‖ of eq. 3.44 over one period (4 s), rad/s² — Q_M of §3.5.1.
pub fn reference_qdd_max() -> f64 {
    (0..=40_000).map(|k| reference(k as f64 * 1e-4)).map(|s| s.derivs[2][0].hypot(s.derivs[2][1])).fold(0.0, f64::max)
}

fn build(spec: &ScenarioSpec, model: &Model) -> Result<Ctrl, ScenarioError> {
    let g = &spec.gains;
    let nb = |e: crate::dynamics::NoBounds| ScenarioError::Spec(format!("{e}"));
    Ok(match spec.controller {
        ScenarioController::Id => Ctrl::Id(InverseDynamics::new(model, g.id)),
        ScenarioController::IaId => Ctrl::IaId(IaId::new(model, g.ia_id).map_err(nb)?.with_enclosure(spec.enclosure)),
        ScenarioController::IaPb => Ctrl::IaPb(IaPb::new(model, g.ia_pb).map_err(nb)?.with_enclosure(spec.enclosure)),
        ScenarioController::Cr => {
            let dm = DynModel::new(model);
            let b = estimate_cr_bounds(&dm, &SampleSpace::thesis(2), reference_qdd_max(), 100_000, spec.seed);
            if !(0.0..1.0).contains(&b.alpha) {
                return Err(ScenarioError::Spec(format!(
                    "classical robust control needs α_cr = max ‖I − M(q,Δ)⁻¹M₀(q)‖ < 1; the bounds [Δ] give α_cr = {} (B_M = {})",
                    b.alpha, b.b_big_m
                )));
            }
            Ctrl::Cr(ClassicalRobust::new(model, g.cr, b))
        }
        ScenarioController::Ra => {
            let dm = DynModel::new(model);
            let b = estimate_ra_bounds(&dm, &SampleSpace::thesis(2), D_COMPONENT, 100_000, spec.seed);
            Ctrl::Ra(RAlphaTracker::new(model, g.ra, b))
        }
    })
}

/// Runs one scenario.
pub fn run(spec: &ScenarioSpec) -> Result<(ScenarioReport, ScenarioTrace), ScenarioError> {
    if !(spec.duration > 0.0 && spec.duration.is_finite()) {
        return Err(ScenarioError::Spec(format!("duration {} s: must be > 0", spec.duration)));
    }
    if !(spec.plant_step > 0.0 && spec.plant_step.is_finite()) {
        return Err(ScenarioError::Spec(format!("plant step {} s: must be > 0", spec.plant_step)));
    }
    let loaded = load_assembly("planar2", None).map_err(|e| ScenarioError::Assembly(e.to_string()))?;
    let model = synthesize(&loaded.modules).map_err(|e| ScenarioError::Assembly(e.to_string()))?.model;
    let truth_modules = with_link2(&loaded.modules, truth_link2(spec.truth, spec.seed))?;
    let truth_model = synthesize(&truth_modules).map_err(|e| ScenarioError::Assembly(e.to_string()))?.model;
    let chain: Vec<_> = truth_modules.iter().map(|m| (m.data.clone(), m.connector)).collect();
    let mut plant = Plant::from_modules(&chain, PlantOptions { friction: false, ..PlantOptions::default() })?;
    let (dm0, dm_truth) = (DynModel::new(&model), DynModel::new(&truth_model));
    let mut ctrl = build(spec, &model)?;

    let dt = 1.0 / spec.scenario.rate_hz();
    let sub = (dt / spec.plant_step).ceil().max(1.0) as usize;
    let h = dt / sub as f64;
    let steps = (spec.duration / dt).round() as usize;
    let sigma = spec.scenario.velocity_noise();
    let mut noise = SplitMix64(spec.seed ^ 0x0015_E5CA_7E0F_00D5);
    let mut dist = SplitMix64(spec.seed ^ 0xD157_0A8B_5EED_0001);
    let mut d = [0.0; 2];
    let mut d_slot = usize::MAX;

    let r0 = reference(0.0);
    let mut q = [r0.derivs[0][0] + 0.02 * spec.ic_scale, r0.derivs[0][1] - 0.02 * spec.ic_scale];
    let mut qd = [0.0; 2];
    let mut us: Vec<[f64; 2]> = Vec::with_capacity(steps);
    let mut trace = ScenarioTrace { phi: vec![vec![]; 2], ..ScenarioTrace::default() };
    // The last sample with ‖e‖ ≥ ε (None: never outside).
    let (mut max_err, mut last_outside, mut tv) = (0.0f64, None, 0.0);
    let (mut enc_in, mut enc_all) = (0usize, 0usize);
    let (mut ratio_sum, mut ratio_n) = (0.0, 0usize);
    let ratio_every = ((1e-2 / dt).round() as usize).max(1);
    let mut diverged = None;
    let mut u = [0.0; MAX_DOF];
    let mut fwd = |q: &[f64; 2], qd: &[f64; 2], tau: &[f64; 2]| {
        let mut qdd = [0.0; 2];
        plant.forward_dynamics(q, qd, tau, &mut qdd);
        qdd
    };
    for k in 0..steps {
        let t = k as f64 * dt;
        let s = reference(t);
        let e = [s.derivs[0][0] - q[0], s.derivs[0][1] - q[1]];
        let en = e[0].hypot(e[1]);
        if en.is_nan() || en >= 10.0 || !q.iter().chain(&qd).all(|x| x.is_finite()) {
            diverged = Some(t);
            break;
        }
        if en >= EPSILON {
            last_outside = Some(t);
        }
        if t >= STEADY_FROM {
            max_err = max_err.max(en);
        }
        let qd_meas = [qd[0] + sigma * noise.gauss(), qd[1] + sigma * noise.gauss()];
        ctrl.as_dyn().step(&q, &qd_meas, &s, dt, &mut u);
        let uk = [u[0], u[1]];
        if let Some(prev) = us.last() {
            tv += (uk[0] - prev[0]).hypot(uk[1] - prev[1]);
        }
        us.push(uk);
        trace.e_norm.push((t, en));
        trace.u_norm.push((t, uk[0].hypot(uk[1])));
        if let Some(rec) = ctrl.phi() {
            let mut w = [0.0; 2];
            rec.perturbation(&dm_truth, &dm0, &mut w);
            for j in 0..2 {
                trace.phi[j].push((t, rec.phi[j].lo, rec.phi[j].hi, w[j]));
            }
            enc_all += 1;
            enc_in += (rec.excess(&w) == 0.0) as usize;
            if k % ratio_every == 0 {
                let exact = sampled_range(&dm0, 5, &rec.q[..2], &rec.qd[..2], &rec.qd_a[..2], &rec.qdd_a[..2]);
                for j in 0..2 {
                    if exact[j].width() > 1e-9 {
                        // [Φ] carries the known shift s and d = 0; the width is what is compared.
                        ratio_sum += rec.phi[j].width() / exact[j].width();
                        ratio_n += 1;
                    }
                }
            }
        }
        // Plant over one sample with the command held; d resampled every 1 ms.
        for i in 0..sub {
            let ts = t + i as f64 * h;
            if spec.scenario.disturbed() {
                let slot = (ts / D_PERIOD + 1e-9).floor() as usize;
                if slot != d_slot {
                    d_slot = slot;
                    d = [dist.range(-D_COMPONENT, D_COMPONENT), dist.range(-D_COMPONENT, D_COMPONENT)];
                }
            }
            let tau = [uk[0] + d[0], uk[1] + d[1]];
            let k1v = fwd(&q, &qd, &tau);
            let k1q = qd;
            let q2 = [q[0] + 0.5 * h * k1q[0], q[1] + 0.5 * h * k1q[1]];
            let v2 = [qd[0] + 0.5 * h * k1v[0], qd[1] + 0.5 * h * k1v[1]];
            let k2v = fwd(&q2, &v2, &tau);
            let q3 = [q[0] + 0.5 * h * v2[0], q[1] + 0.5 * h * v2[1]];
            let v3 = [qd[0] + 0.5 * h * k2v[0], qd[1] + 0.5 * h * k2v[1]];
            let k3v = fwd(&q3, &v3, &tau);
            let q4 = [q[0] + h * v3[0], q[1] + h * v3[1]];
            let v4 = [qd[0] + h * k3v[0], qd[1] + h * k3v[1]];
            let k4v = fwd(&q4, &v4, &tau);
            for j in 0..2 {
                q[j] += h / 6.0 * (k1q[j] + 2.0 * v2[j] + 2.0 * v3[j] + v4[j]);
                qd[j] += h / 6.0 * (k1v[j] + 2.0 * k2v[j] + 2.0 * k3v[j] + k4v[j]);
            }
        }
    }
    let norms: Vec<f64> = us.iter().map(|u| u[0].hypot(u[1])).collect();
    let steady = (STEADY_FROM / dt).round() as usize;
    let hf = if us.len() > steady { hf_power_share(&us[steady..], spec.scenario.rate_hz(), HF_EDGE_HZ) } else { 0.0 };
    let is_ia = ctrl.phi().is_some();
    let report = ScenarioReport {
        scenario: spec.scenario,
        controller: spec.controller,
        tracking: super::TrackingMetrics {
            enclosure_rate: is_ia.then(|| enc_in as f64 / enc_all.max(1) as f64),
            enclosure_width_ratio: (is_ia && ratio_n > 0).then(|| ratio_sum / ratio_n as f64),
            ..super::TrackingMetrics::new(&norms, dt, max_err, last_outside, diverged, tv, hf)
        },
    };
    Ok((report, trace))
}
