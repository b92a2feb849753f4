//! The simulation test bed of thesis §4.7.1: planar elastic-joint arms in the vertical plane,
//! controller and plant connected directly (no bus), to compare the ch. 4 trackers.
//!
//! * Arms: `e2r` = catalog `planar2-elastic`, `e6r` = `planar6-elastic` (l = 0.5 m, r = 0.025 m,
//!   m = 2.5 kg cylinders; J = 0.5 kg·m², K = 4650 N·m/rad; no friction, no link damping).
//! * Controller's model: synthesized from those records. Plant: [`sim::plant::Plant`] from the same
//!   module chain with the **last link heavier** by the mismatch X in mass and inertia (its density
//!   scaled by 1 + X, so its centre of mass stays; §4.7.3's "additive 5 %/10 % mismatch of the
//!   mass"), integrated by RK4 on (q, q̇, θ, θ̇) with the link side τ = K(θ − q) through the plant's
//!   forward dynamics and the motor side J θ̈ = u − K(θ − q) (eq. 4.1), step
//!   [`ElasticScenarioSpec::plant_step`] (10⁻⁴ s), the command held over each 1 ms sample (ZOH;
//!   `--rate` changes the rate, e.g. to 500 Hz, where the model-based laws lose mixed7).
//!   §4.7.1 names no actuator limits: the catalog's torque limits are lifted (the 6R needs ≈ 220 N·m
//!   at its base to hold itself horizontal, above the records' 200 N·m).
//! * Reference (Fig. 4.1 is not in the text): every joint makes three rest-to-rest sin² moves,
//!   0 → π/4 → −π/4 → 0, all joints together, with v_max = 1.5 rad/s and a_max = 3 rad/s²
//!   ([`Sin2::default_for`](crate::control::trajectory::Sin2::default_for)): moves start at
//!   t = 0, 1.447 s and 3.494 s and the last ends at 4.941 s. The arm starts at rest at q = 0 in
//!   its static equilibrium θ = q + K⁻¹g(q) (of the plant). Runs last until 0.5 s after the end.
//! * `--noise` (§4.7.3): white noise of variance 10⁻⁹ on the measured q and θ, 10⁻⁷ on q̇ and θ̇.
//!   `--observer kkf` estimates q̈ and q⁽³⁾ with the kinematic Kalman filter of §4.7.2 (R =
//!   diag{10⁻⁹, 10⁻⁷, 20}, tuning c); otherwise eqs. 4.38–4.39 from the model.
//!
//! * `e7m` = catalog `mixed7` (§4.8.2's mixed rigid/elastic 7R, standing upright at q = 0) on the
//!   same bed — no bus, exact sensors unless `--noise`, 1 kHz ZOH, the same mismatch of the last
//!   link — so that a law's behaviour on that arm can be told apart from the bus's delay, its
//!   rate and the emulator's encoders. The controller treats joints 5–7 as rigid
//!   (virtual motors, `[elastic] rigid_above`); the plant keeps all seven springs. Its reference is
//!   App. B's Tab. B.2 (septic, 11 s), and the arm starts at rest at its first point in the
//!   plant's static equilibrium. The drives' friction of the records acts on the motor side
//!   (β_v θ̇ + β_c tanh(θ̇/ε), ε = 10⁻³ rad/s) in the plant, as in the emulator.
//!
//! Metrics ([`ElasticScenarioReport`]): the ch. 3 scenario keys with max‖e‖ over the **whole** run
//! (the error starts at 0), plus `max_deflection_rad` = max over joints and time of |θ − q| of the
//! plant.

use super::hf_power_share;
use crate::control::elastic::kkf::{KkfDesign, KkfNoise};
use crate::control::elastic::{Derivatives, ElasticController, ElasticGains, ElasticLaw};
use crate::control::trajectory::{table_b2, JointTrajectory, Sin2};
use crate::control::{JointController, Measurement};
use crate::model::catalog::load_assembly;
use crate::model::synthesis::synthesize;
use crate::model::MAX_DOF;
use protocol::{ModuleData, Unit};
use sim::noise::SplitMix64;
use sim::plant::{scale_body, PartKind, Plant, PlantOptions};
use std::sync::Arc;

/// The ε of `t_enter_s`, rad (as the ch. 3 scenarios).
pub const EPSILON: f64 = 1e-2;
/// Control rate of §4.7.1, Hz (the default of [`ElasticScenarioSpec::rate_hz`]).
pub const RATE_HZ: f64 = 1000.0;
/// Variances of the measurement noise of §4.7.3: positions rad², velocities (rad/s)².
pub const NOISE_VARIANCE: [f64; 2] = [1e-9, 1e-7];

/// The two arms of §4.7.1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ElasticScenarioId {
    E2r,
    E6r,
    E7m,
}

impl ElasticScenarioId {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            ElasticScenarioId::E2r => "e2r",
            ElasticScenarioId::E6r => "e6r",
            ElasticScenarioId::E7m => "e7m",
        }
    }
    /// The built-in assembly.
    pub fn assembly(self) -> &'static str {
        match self {
            ElasticScenarioId::E2r => "planar2-elastic",
            ElasticScenarioId::E6r => "planar6-elastic",
            ElasticScenarioId::E7m => "mixed7",
        }
    }
    /// The reference of the scenario for `n` joints (see the module doc).
    pub fn reference(self, n: usize) -> Box<dyn JointTrajectory> {
        match self {
            ElasticScenarioId::E2r | ElasticScenarioId::E6r => Box::new(reference_trajectory(n)),
            ElasticScenarioId::E7m => Box::new(table_b2()),
        }
    }
}

/// One run of the elastic test bed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElasticScenarioSpec {
    pub scenario: ElasticScenarioId,
    pub law: ElasticLaw,
    /// The plant's last link is heavier by this fraction in mass and inertia (0.05 = +5 %).
    pub mismatch: f64,
    /// Measurement noise of §4.7.3.
    pub noise: bool,
    /// q̈, q⁽³⁾ from the model (eqs. 4.38–4.39) or from the kinematic Kalman filter.
    pub derivatives: Derivatives,
    pub gains: ElasticGains,
    /// Duration, s (default: the reference's 4.94 s plus 0.5 s).
    pub duration: f64,
    pub seed: u64,
    /// RK4 step of the plant, s (rounded down to divide the control period).
    pub plant_step: f64,
    /// Control rate, Hz (§4.7.1: [`RATE_HZ`]); the command is held over each period (ZOH).
    pub rate_hz: f64,
    /// The command computed at sample k acts from sample k + 1 on (as on the coordinator's bus,
    /// which applies it at the next SYNC) instead of at once (§4.7.1's ZOH).
    pub command_delay: bool,
}

impl ElasticScenarioSpec {
    /// §4.7.3's setup: no mismatch, no noise, model-based derivatives, the printed gains.
    pub fn new(scenario: ElasticScenarioId, law: ElasticLaw) -> Self {
        ElasticScenarioSpec {
            scenario,
            law,
            mismatch: 0.0,
            noise: false,
            derivatives: Derivatives::Model,
            gains: ElasticGains::default(),
            duration: scenario.reference(1).duration() + 0.5,
            seed: 1,
            plant_step: 1e-4,
            rate_hz: RATE_HZ,
            command_delay: false,
        }
    }
    /// The kinematic Kalman filter of §4.7.3 with tuning `c` (R = diag{10⁻⁹, 10⁻⁷, 20}, q̈ of
    /// eq. 4.38 measured when `acceleration`); [`run`] designs it for the spec's
    /// [`Self::rate_hz`].
    pub fn with_kkf(mut self, c: f64, acceleration: bool, noise: KkfNoise) -> Self {
        self.derivatives =
            Derivatives::Kkf(KkfDesign { noise, ..KkfDesign::thesis(c, acceleration, 1.0 / self.rate_hz) });
        self
    }
}

/// The metrics of a run (the JSON line of `modrob scenario e2r|e6r`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ElasticScenarioReport {
    pub scenario: ElasticScenarioId,
    pub controller: ElasticLaw,
    pub mismatch: f64,
    pub noise: bool,
    /// "model" or "kkf c=…".
    pub observer: String,
    /// max‖e‖ over the run and the other metrics (no enclosure figures: always null).
    #[serde(flatten)]
    pub tracking: super::TrackingMetrics,
    /// max |θ − q| of the plant over joints and time, rad.
    pub max_deflection_rad: f64,
    /// Per joint, max |e_i| over the run (until a divergence), rad.
    pub max_err_joint_rad: Vec<f64>,
}

/// Time series of a run, for plots.
#[derive(Clone, Debug, Default)]
pub struct ElasticScenarioTrace {
    /// (t, ‖e‖).
    pub e_norm: Vec<(f64, f64)>,
    /// Per joint (t, u_i).
    pub u: Vec<Vec<(f64, f64)>>,
    /// Per joint (t, q̈ of the plant, the controller's q̈ estimate, its q⁽³⁾ estimate) at each
    /// sample (the estimates are 0 for laws that use none; Fig. 4.10).
    pub derivs: Vec<Vec<(f64, f64, f64, f64)>>,
}

/// What can go wrong setting up an elastic scenario.
#[derive(Debug, thiserror::Error)]
pub enum ElasticScenarioError {
    #[error("assembly {0}")]
    Assembly(String),
    #[error("the plant: {0}")]
    Plant(#[from] sim::plant::PlantError),
    #[error(transparent)]
    Controller(#[from] crate::control::elastic::ElasticError),
    #[error("{0}")]
    Spec(String),
}

/// The §4.7.1 reference for `n` joints (see the module doc).
pub fn reference_trajectory(n: usize) -> Sin2 {
    Sin2::default_for(n)
}

/// One elastic joint of the plant (eq. 4.1): stiffness K, N·m/rad; motor inertia J = σ_r² I_m,
/// kg·m²; link damping D, N·m·s/rad; the drive's viscous β_v, N·m·s/rad, and Coulomb β_c, N·m,
/// friction on the motor side.
#[derive(Clone, Copy, Debug)]
struct MotorSide {
    k: f64,
    j: f64,
    d: f64,
    viscous: f64,
    coulomb: f64,
}

/// Smoothing band of the motor-side Coulomb friction, rad/s (as the emulator's plant).
const COULOMB_EPSILON: f64 = 1e-3;

/// The chain's elastic joints in joint order; `None` for a rigid joint.
fn motor_sides(chain: &[(ModuleData<f64>, usize)]) -> Vec<Option<MotorSide>> {
    chain
        .iter()
        .flat_map(|(m, _)| m.units.iter())
        .filter_map(|u| match u {
            Unit::Joint { unit, elastic, .. } => Some(elastic.map(|e| MotorSide {
                k: e.stiffness,
                j: unit.drive.gear_ratio * unit.drive.gear_ratio * unit.drive.rotor_inertia,
                d: e.link_damping,
                viscous: unit.drive.viscous,
                coulomb: unit.drive.coulomb,
            })),
            Unit::Link { .. } => None,
        })
        .collect()
}

/// Runs one elastic scenario.
pub fn run(spec: &ElasticScenarioSpec) -> Result<(ElasticScenarioReport, ElasticScenarioTrace), ElasticScenarioError> {
    if !(spec.duration > 0.0 && spec.duration.is_finite()) {
        return Err(ElasticScenarioError::Spec(format!("duration {} s: must be > 0", spec.duration)));
    }
    if !(spec.rate_hz.is_finite() && (10.0..=100_000.0).contains(&spec.rate_hz)) {
        return Err(ElasticScenarioError::Spec(format!("rate {} Hz: must be in [10, 100000]", spec.rate_hz)));
    }
    if !(spec.plant_step > 0.0 && spec.plant_step <= 1.0 / spec.rate_hz) {
        return Err(ElasticScenarioError::Spec(format!(
            "plant step {} s: must be in (0, {} s] (one control period)",
            spec.plant_step,
            1.0 / spec.rate_hz
        )));
    }
    if !(spec.mismatch.is_finite() && spec.mismatch > -1.0) {
        return Err(ElasticScenarioError::Spec(format!("mismatch {}: must be > −1 (−100 %)", spec.mismatch)));
    }
    let name = spec.scenario.assembly();
    let loaded = load_assembly(name, None).map_err(|e| ElasticScenarioError::Assembly(format!("{name}: {e}")))?;
    let mut model =
        synthesize(&loaded.modules).map_err(|e| ElasticScenarioError::Assembly(format!("{name}: {e}")))?.model;
    for l in &mut model.links {
        l.limits.torque_max = 0.0;
    }
    let chain: Vec<_> = loaded.modules.iter().map(|m| (m.data.clone(), m.connector)).collect();
    let last_link = chain
        .iter()
        .rposition(|(m, _)| m.units.iter().any(|u| matches!(u, Unit::Link { .. })))
        .ok_or_else(|| ElasticScenarioError::Assembly(format!("{name}: no link module")))?;
    let scale = 1.0 + spec.mismatch;
    let truth: sim::plant::BodyTruth =
        Arc::new(
            move |id, b| {
                if id.module == last_link && id.kind == PartKind::Link {
                    scale_body(b, scale)
                } else {
                    *b
                }
            },
        );
    let mut plant = Plant::from_modules(
        &chain,
        PlantOptions { friction: false, body_truth: Some(truth), ..PlantOptions::default() },
    )?;
    let sides = motor_sides(&chain);
    let n = plant.dof();
    let Some(kjd) = sides.iter().copied().collect::<Option<Vec<_>>>() else {
        return Err(ElasticScenarioError::Assembly(format!("{name}: the test bed needs every joint elastic")));
    };
    // The filter is designed for the bed's own period, whatever rate it was built for.
    let derivatives = match spec.derivatives {
        Derivatives::Kkf(d) => Derivatives::Kkf(KkfDesign { dt: 1.0 / spec.rate_hz, ..d }),
        model => model,
    };
    let mut ctrl = ElasticController::new(&model, spec.law, spec.gains, derivatives)?;
    let traj = spec.scenario.reference(n);

    let dt = 1.0 / spec.rate_hz;
    let sub = (dt / spec.plant_step).ceil().max(1.0) as usize;
    let h = dt / sub as f64;
    let steps = (spec.duration / dt).round() as usize;
    let sigma = [NOISE_VARIANCE[0].sqrt(), NOISE_VARIANCE[1].sqrt()];
    let mut rng = SplitMix64(spec.seed ^ 0x0E1A_571C_0000_0001);

    // State x = (q, q̇, θ, θ̇), from rest at q_d(0) in the plant's static equilibrium.
    let mut x = vec![0.0; 4 * n];
    let q0 = traj.sample(0.0).derivs[0][..n].to_vec();
    let g0 = plant.inverse_dynamics(&q0, &vec![0.0; n], &vec![0.0; n]);
    for i in 0..n {
        x[i] = q0[i];
        x[2 * n + i] = q0[i] + g0[i] / kjd[i].k;
    }
    let mut deriv = |x: &[f64], u: &[f64], dx: &mut [f64]| {
        let (q, rest) = x.split_at(n);
        let (qd, rest) = rest.split_at(n);
        let (th, thd) = rest.split_at(n);
        let mut tau = [0.0; MAX_DOF];
        for i in 0..n {
            tau[i] = kjd[i].k * (th[i] - q[i]) - kjd[i].d * qd[i];
        }
        let mut qdd = [0.0; MAX_DOF];
        plant.forward_dynamics(q, qd, &tau[..n], &mut qdd[..n]);
        for i in 0..n {
            let m = kjd[i];
            let friction = m.viscous * thd[i] + m.coulomb * (thd[i] / COULOMB_EPSILON).tanh();
            dx[i] = qd[i];
            dx[n + i] = qdd[i];
            dx[2 * n + i] = thd[i];
            dx[3 * n + i] = (u[i] - m.k * (th[i] - q[i]) - friction) / m.j;
        }
    };

    let mut trace = ElasticScenarioTrace {
        u: vec![Vec::with_capacity(steps); n],
        derivs: vec![Vec::with_capacity(steps); n],
        ..Default::default()
    };
    let mut us: Vec<Vec<f64>> = Vec::with_capacity(steps);
    let (mut max_err, mut max_defl, mut tv) = (0.0f64, 0.0f64, 0.0);
    let mut max_err_joint = vec![0.0f64; n];
    let mut last_outside = None;
    let mut diverged = None;
    let mut u = [0.0; MAX_DOF];
    let (mut k1, mut k2, mut k3, mut k4, mut xs) =
        (vec![0.0; 4 * n], vec![0.0; 4 * n], vec![0.0; 4 * n], vec![0.0; 4 * n], vec![0.0; 4 * n]);
    let (mut qm, mut qdm, mut thm, mut thdm) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
    for step in 0..steps {
        let t = step as f64 * dt;
        let r = traj.sample(t);
        let mut en2 = 0.0;
        for i in 0..n {
            let e = r.derivs[0][i] - x[i];
            en2 += e * e;
            if e.is_finite() {
                max_err_joint[i] = max_err_joint[i].max(e.abs());
            }
            max_defl = max_defl.max((x[2 * n + i] - x[i]).abs());
        }
        let en = en2.sqrt();
        if en.is_nan() || en >= 10.0 || !x.iter().all(|v| v.is_finite()) {
            diverged = Some(t);
            break;
        }
        if en >= EPSILON {
            last_outside = Some(t);
        }
        max_err = max_err.max(en);
        trace.e_norm.push((t, en));
        for i in 0..n {
            let mut noise = |s: f64| if spec.noise { s * rng.gauss() } else { 0.0 };
            qm[i] = x[i] + noise(sigma[0]);
            qdm[i] = x[n + i] + noise(sigma[1]);
            thm[i] = x[2 * n + i] + noise(sigma[0]);
            thdm[i] = x[3 * n + i] + noise(sigma[1]);
        }
        let meas = Measurement { q: &qm[..n], qd: &qdm[..n], theta: &thm[..n], theta_d: &thdm[..n] };
        let mut fresh = [0.0; MAX_DOF];
        ctrl.step_measured(&meas, &r, dt, &mut fresh);
        // The command acting over this sample: the fresh one, or (delayed) the previous one.
        let now = if spec.command_delay { u } else { fresh };
        u = fresh;
        let uk = now[..n].to_vec();
        if let Some(prev) = us.last() {
            tv += prev.iter().zip(&uk).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
        }
        for (series, &ui) in trace.u.iter_mut().zip(&uk) {
            series.push((t, ui));
        }
        us.push(uk);
        for s in 0..sub {
            deriv(&x, &now, &mut k1);
            if s == 0 {
                // The link side's q̈ at the sample (it does not depend on u) against the estimates.
                let (a, j) = ctrl.estimates();
                for (i, series) in trace.derivs.iter_mut().enumerate() {
                    series.push((t, k1[n + i], a[i], j[i]));
                }
            }
            for k in 0..4 * n {
                xs[k] = x[k] + 0.5 * h * k1[k];
            }
            deriv(&xs, &now, &mut k2);
            for k in 0..4 * n {
                xs[k] = x[k] + 0.5 * h * k2[k];
            }
            deriv(&xs, &now, &mut k3);
            for k in 0..4 * n {
                xs[k] = x[k] + h * k3[k];
            }
            deriv(&xs, &now, &mut k4);
            for k in 0..4 * n {
                x[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
            }
        }
    }
    let norms: Vec<f64> = us.iter().map(|u| u.iter().map(|x| x * x).sum::<f64>().sqrt()).collect();
    let report = ElasticScenarioReport {
        scenario: spec.scenario,
        controller: spec.law,
        mismatch: spec.mismatch,
        noise: spec.noise,
        observer: match spec.derivatives {
            Derivatives::Model => "model".into(),
            Derivatives::Kkf(d) => format!(
                "kkf c={}{}{}",
                d.c,
                if d.noise == KkfNoise::Continuous { " continuous" } else { "" },
                if d.rows.acceleration { "" } else { " (q, q̇ only)" }
            ),
        },
        tracking: super::TrackingMetrics::new(
            &norms,
            dt,
            max_err,
            last_outside,
            diverged,
            tv,
            hf_power_share(&us, spec.rate_hz, super::HF_EDGE_HZ),
        ),
        max_deflection_rad: max_defl,
        max_err_joint_rad: max_err_joint,
    };
    Ok((report, trace))
}
