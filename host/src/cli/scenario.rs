//! `modrob scenario`: the simulation test beds of thesis §3.5 and §4.7.1 (see [`crate::scenario`]).
use super::CmdResult;
use crate::control::factory::ControllerKind;
use crate::control::{Enclosure, IntegralMode};
use crate::scenario::elastic::{ElasticScenarioId, ElasticScenarioSpec};
use crate::scenario::{run, GainSet, ScenarioController, ScenarioGains, ScenarioId, ScenarioSpec, Truth};
use crate::telemetry::plot::{downsample, plot_panels, plot_series, PanelSpec, MAX_POINTS};
use std::path::PathBuf;
use std::process::ExitCode;

/// Run one scenario of a thesis test bed, controller and plant connected directly (no bus).
///
/// S1–S4 (ch. 3): one scenario of Tab. 3.3 on the two-link arm `planar2` (Tab. 3.2): the controller's
/// model is the nominal one synthesized from the records (δ = 0) with their bounds [Δ], the plant
/// (built from the module chain) is the truth (default: the upper corner of [Δ], m₂ = 10 kg,
/// I₂ = 25/12 kg·m², lc₂ = 0.525 m), friction off, reference eq. 3.44 from q(0) = (0.02, −0.02).
/// Controller and plant are connected directly (no bus, zero-order hold at the scenario's rate,
/// plant by RK4).
///
/// S1: 10 kHz, no noise; S2: 1 kHz, velocity noise σ = 3e-3 rad/s; S3: 10 kHz, input disturbance
/// (each component uniform in ±10/√2 N·m, new every 1 ms); S4: 1 kHz, disturbance and σ = 1e-2.
/// Prints the metrics; with --json one JSON line: {"scenario", "controller", "max_err_rad" (t ≥
/// 2 s), "t_enter_s" (after which ‖e‖ < 1e-2 until the end; null if never), "rms_u", "max_u",
/// "tv_u_per_s" (Σ‖u_k − u_{k−1}‖/T), "hf_power_frac" (share of u's power above 100 Hz, t ≥ 2 s,
/// mean removed), "enclosure_rate" (samples with [Φ] ⊇ w at the truth), "enclosure_width_ratio"
/// (mean width of [Φ] over the exact range; both null for non-IA controllers), "diverged_at_s"}.
///
/// e2r, e6r (ch. 4, §4.7.1): the planar elastic-joint arms `planar2-elastic`, `planar6-elastic`
/// (K = 4650 N·m/rad, J = 0.5 kg·m²) tracking three rest-to-rest sin² moves per joint (0 → π/4 →
/// −π/4 → 0, v_max 1.5 rad/s, a_max 3 rad/s²) at 1 kHz; --mismatch X makes the plant's last link
/// heavier by X (0.1 = +10 %), --noise adds §4.7.3's measurement noise, --observer kkf estimates
/// q̈, q⁽³⁾ with the kinematic Kalman filter (--kkf-c). Controllers: reg-pd, reg-pd-gravity,
/// ffwd-fbk, eid, epb, idpb, ffwd-idpb, epd. The JSON adds "mismatch", "noise", "observer",
/// "max_deflection_rad" and "max_err_joint_rad" (per joint); "max_err_rad" is over the whole run.
///
/// e7m (§4.8.2's arm on the same bed): the built-in mixed rigid/elastic 7R `mixed7` on App. B's
/// Tab. B.2 from rest at its first point, no bus, exact sensors unless --noise; the controller
/// treats joints 5–7 (K = 21000 N·m/rad ≥ --rigid-above) as rigid, the plant keeps all seven
/// springs. With --rate 500 --delay it has the emulated bus's rate and one-period command delay,
/// so a law's trouble on the emulated mixed7 can be told apart from the emulator's sensors.
///
/// Exit code 1 if the run diverged.
/// (t, Φ̲, Φ̄, w) of one joint at one sample.
type PhiPoint = (f64, f64, f64, f64);

#[derive(Debug, clap::Args)]
pub struct ScenarioArgs {
    /// Scenario: s1–s4 (Tab. 3.3, ch. 3) or e2r, e6r (§4.7.1, ch. 4), e7m (mixed7 on the §4.7.1 bed).
    #[arg(value_enum)]
    pub scenario: ScenarioName,
    /// Controller. S1–S4: id (nominal inverse dynamics), cr (classical robust, eq. 3.45), ia-id,
    /// ia-pb (interval-arithmetic robust control, §3.4.1), ra (r-α tracker, §3.5.2). e2r/e6r/e7m: the
    /// ch. 4 laws reg-pd, reg-pd-gravity, ffwd-fbk, eid, epb, idpb, ffwd-idpb, epd.
    #[arg(long, value_enum)]
    pub controller: ControllerKind,
    /// Duration, s (default: 10 s for S1–S4; the reference plus 0.5 s: 5.44 s for e2r/e6r, 11.5 s
    /// for e7m).
    #[arg(long)]
    pub duration: Option<f64>,
    /// e2r/e6r/e7m: the plant's last link is heavier by this fraction in mass and inertia (0.1 =
    /// +10 %; negative = lighter).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub mismatch: f64,
    /// e2r/e6r/e7m: measurement noise of §4.7.3 (variance 1e-9 on q, θ; 1e-7 on q̇, θ̇).
    #[arg(long)]
    pub noise: bool,
    /// e2r/e6r/e7m: where q̈ and q⁽³⁾ come from: the model (eqs. 4.38–4.39) or the kinematic Kalman
    /// filter of §4.7.2.
    #[arg(long, value_enum, default_value = "model")]
    pub observer: ObserverArg,
    /// e2r/e6r/e7m with --observer kkf: the filter's tuning c (§4.7.3: 20 and 16).
    #[arg(long, default_value_t = 20.0)]
    pub kkf_c: f64,
    /// e2r/e6r/e7m with --observer kkf: feed only q and q̇ to the filter (no q̈ row from eq. 4.38).
    #[arg(long)]
    pub kkf_no_acc: bool,
    /// e2r/e6r/e7m with --observer kkf: how c is discretized (per-sample: var(w_k) = c, the default;
    /// continuous: c is the PSD of the snap, exact discretization).
    #[arg(long, value_enum, default_value = "per-sample")]
    pub kkf_noise: crate::control::elastic::kkf::KkfNoise,
    /// e2r/e6r/e7m: override Λ of combined ID/PB (every joint; Fig. 4.3 uses 3, 9, 27).
    #[arg(long)]
    pub lambda: Option<f64>,
    /// e2r/e6r/e7m: apply each command one sample late, as the coordinator's bus does (at the next
    /// SYNC); the controller then predicts one period ahead unless --predict says otherwise.
    #[arg(long)]
    pub delay: bool,
    /// e2r/e6r/e7m: the controller's delay compensation, periods (default 1 with --delay, else 0).
    #[arg(long)]
    pub predict: Option<f64>,
    /// e2r/e6r/e7m: the controller treats a joint with stiffness K ≥ this as rigid (virtual
    /// motor, §4.8.2), N·m/rad (default: `[elastic] rigid_above`, 20000 — e7m's joints 5–7).
    #[arg(long)]
    pub rigid_above: Option<f64>,
    /// e2r/e6r/e7m: natural frequency of the controller's virtual motors of rigid joints, rad/s
    /// (default: `[elastic] virtual_omega`, 20).
    #[arg(long)]
    pub virtual_omega: Option<f64>,
    /// e2r/e6r/e7m: control rate, Hz (§4.7.1: 1000); the command is held over each period.
    #[arg(long, default_value_t = crate::scenario::elastic::RATE_HZ)]
    pub rate: f64,
    /// Seed of the noise, the disturbance, the sampled bounds of cr/ra and `--truth seed`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where the plant's link 2 lies in [Δ]: lower (δ = 0), upper (§3.5), mid, seed (uniform).
    #[arg(long, value_enum, default_value = "upper")]
    pub truth: Truth,
    /// Gains: the scenario defaults, or the ones §3.5.3 prints (see the README for both).
    #[arg(long, value_enum, default_value = "default")]
    pub gains: GainSet,
    /// IA-PB: how κ(t), φ(t) integrate (safe-stop, naive as printed, off).
    #[arg(long, value_enum)]
    pub integral: Option<IntegralMode>,
    /// IA controllers: [Φ] by the tight form (default) or by IANEA* as printed.
    #[arg(long, value_enum, default_value = "tight")]
    pub enclosure: EnclosureArg,
    /// Override κ_P (IA-ID eq. 3.17 and IA-PB eq. 3.32).
    #[arg(long)]
    pub kappa_p: Option<f64>,
    /// Override IA-PB's κ_I.
    #[arg(long)]
    pub kappa_i: Option<f64>,
    /// Override IA-PB's φ_P.
    #[arg(long)]
    pub phi_p: Option<f64>,
    /// Override IA-PB's φ_I.
    #[arg(long)]
    pub phi_i: Option<f64>,
    /// Override IA-PB's K_r, s⁻¹.
    #[arg(long)]
    pub kr: Option<f64>,
    /// Scale the initial error q(0) − q_d(0) = (0.02, −0.02) by this.
    #[arg(long, default_value_t = 1.0)]
    pub ic_scale: f64,
    /// RK4 step of the plant, s.
    #[arg(long, default_value_t = 1e-4)]
    pub plant_step: f64,
    /// Write e_norm.svg, u_norm.svg and (IA controllers) phi.svg here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print the metrics as one JSON line.
    #[arg(long)]
    pub json: bool,
}

/// The scenario argument.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScenarioName {
    S1,
    S2,
    S3,
    S4,
    E2r,
    E6r,
    E7m,
}

/// `--observer`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObserverArg {
    Model,
    Kkf,
}

/// `--enclosure`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnclosureArg {
    Tight,
    Ianea,
}

pub fn run_cmd(a: &ScenarioArgs) -> CmdResult {
    let robust = match a.scenario {
        ScenarioName::S1 => ScenarioId::S1,
        ScenarioName::S2 => ScenarioId::S2,
        ScenarioName::S3 => ScenarioId::S3,
        ScenarioName::S4 => ScenarioId::S4,
        ScenarioName::E2r => return run_elastic(a, ElasticScenarioId::E2r),
        ScenarioName::E6r => return run_elastic(a, ElasticScenarioId::E6r),
        ScenarioName::E7m => return run_elastic(a, ElasticScenarioId::E7m),
    };
    let controller = match a.controller {
        ControllerKind::Id => ScenarioController::Id,
        ControllerKind::Cr => ScenarioController::Cr,
        ControllerKind::IaId => ScenarioController::IaId,
        ControllerKind::IaPb => ScenarioController::IaPb,
        ControllerKind::Ra => ScenarioController::Ra,
        other => {
            let what = if other.elastic_law().is_some() {
                "is an elastic-joint law (ch. 4) and needs e2r, e6r or e7m"
            } else {
                "is not one of §3.5's controllers"
            };
            return Err(format!(
                "scenario {}: controller {} {what}; S1–S4 take id, cr, ia-id, ia-pb, ra",
                robust.name(),
                other.name()
            )
            .into());
        }
    };
    let mut spec = ScenarioSpec::new(robust, controller);
    spec.duration = a.duration.unwrap_or(10.0);
    spec.seed = a.seed;
    spec.truth = a.truth;
    spec.plant_step = a.plant_step;
    spec.gains = match a.gains {
        GainSet::Default => ScenarioGains::for_scenario(robust),
        GainSet::Printed => ScenarioGains::printed(),
    };
    if let Some(m) = a.integral {
        spec.gains.ia_pb.mode = m;
    }
    let g = &mut spec.gains;
    let p = &mut g.ia_pb;
    for (o, dst) in [
        (a.kappa_p, &mut g.ia_id.kappa_p),
        (a.kappa_p, &mut p.kappa_p),
        (a.kappa_i, &mut p.kappa_i),
        (a.phi_p, &mut p.phi_p),
        (a.phi_i, &mut p.phi_i),
        (a.kr, &mut p.kr),
    ] {
        if let Some(v) = o {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("gain {v}: must be finite and ≥ 0").into());
            }
            *dst = v;
        }
    }
    spec.ic_scale = a.ic_scale;
    spec.enclosure = match a.enclosure {
        EnclosureArg::Tight => Enclosure::Tight,
        EnclosureArg::Ianea => Enclosure::Ianea,
    };
    let (r, trace) = run(&spec)?;
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir).map_err(|e| format!("--plot {}: {e}", dir.display()))?;
        let title = format!("{} {}", r.scenario.name(), r.controller.name());
        plot_error_norm(dir, &title, &trace.e_norm, spec.duration)?;
        plot_series(
            &dir.join("u_norm.svg"),
            &title,
            "t (s)",
            "‖u‖ (N·m)",
            &[("‖u‖", downsample(&trace.u_norm, MAX_POINTS))],
        )?;
        for (j, series) in trace.phi.iter().enumerate().filter(|(_, s)| !s.is_empty()) {
            let pick = |f: fn(&PhiPoint) -> f64| -> Vec<(f64, f64)> {
                downsample(&series.iter().map(|p| (p.0, f(p))).collect::<Vec<_>>(), MAX_POINTS)
            };
            plot_series(
                &dir.join(format!("phi{}.svg", j + 1)),
                &format!("{title}: [Φ_{}] and w_{} at the truth", j + 1, j + 1),
                "t (s)",
                "N·m",
                &[("Φ lower", pick(|p| p.1)), ("Φ upper", pick(|p| p.2)), ("w", pick(|p| p.3))],
            )?;
        }
    }
    println!(
        "scenario {} controller {} (truth {:?}, {:?} gains, seed {})",
        r.scenario.name(),
        r.controller.name(),
        a.truth,
        a.gains,
        a.seed
    );
    print_metrics(&r.tracking, "max ‖e‖ (t ≥ 2 s)   ", &[]);
    finish(a, &r, &r.tracking)
}

/// The metrics lines shared by both test beds (`extra`: (label, value) lines of one bed). Labels
/// are 20 characters wide: `max_label` comes padded to that.
fn print_metrics(m: &crate::scenario::TrackingMetrics, max_label: &str, extra: &[(&str, String)]) {
    let opt = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.4}"));
    println!("  {max_label}  {:.3e} rad", m.max_err_rad);
    println!("  t_enter (‖e‖ < 1e-2)  {} s", opt(m.t_enter_s));
    println!("  ‖u‖ rms / max         {:.2} / {:.2} N·m", m.rms_u, m.max_u);
    println!("  total variation of u  {:.1} N·m/s", m.tv_u_per_s);
    println!("  power above 100 Hz    {:.3} %", 100.0 * m.hf_power_frac);
    if m.enclosure_rate.is_some() || m.enclosure_width_ratio.is_some() {
        println!("  [Φ] ⊇ w               {}", opt(m.enclosure_rate));
        println!("  [Φ] width / exact     {}", opt(m.enclosure_width_ratio));
    }
    for (label, value) in extra {
        println!("  {label:<21} {value}");
    }
    if let Some(t) = m.diverged_at_s {
        println!("  DIVERGED at t = {t:.3} s");
    }
}

/// The JSON line (with `--json`) and the exit code: 1 when the run diverged.
fn finish(a: &ScenarioArgs, report: &impl serde::Serialize, m: &crate::scenario::TrackingMetrics) -> CmdResult {
    if a.json {
        println!("{}", serde_json::to_string(report)?);
    }
    Ok(if m.diverged_at_s.is_some() { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

/// `DIR/e_norm.svg`: ‖e‖ over t on a logarithmic axis, with the bound ε = 10⁻² as a line.
fn plot_error_norm(
    dir: &std::path::Path,
    title: &str,
    e_norm: &[(f64, f64)],
    duration: f64,
) -> Result<(), crate::telemetry::plot::PlotError> {
    let eps = vec![(0.0, crate::scenario::EPSILON), (duration, crate::scenario::EPSILON)];
    let series = vec![("‖e‖".to_string(), downsample(e_norm, MAX_POINTS)), ("ε".to_string(), eps)];
    let panel = PanelSpec { x_label: "t (s)".into(), y_label: "‖e‖ (rad)".into(), log_y: true, series };
    plot_panels(&dir.join("e_norm.svg"), title, &[panel])
}

/// `modrob scenario e2r|e6r`.
fn run_elastic(a: &ScenarioArgs, id: ElasticScenarioId) -> CmdResult {
    let Some(law) = a.controller.elastic_law() else {
        return Err(format!(
            "scenario {}: {} is a rigid-joint controller; the elastic test bed takes reg-pd, reg-pd-gravity, ffwd-fbk, eid, epb, idpb, ffwd-idpb, epd",
            id.name(),
            a.controller.name(),
        )
        .into());
    };
    let mut spec = ElasticScenarioSpec::new(id, law);
    if let Some(d) = a.duration {
        spec.duration = d;
    }
    spec.seed = a.seed;
    spec.plant_step = a.plant_step;
    spec.rate_hz = a.rate;
    spec.mismatch = a.mismatch;
    spec.noise = a.noise;
    if a.observer == ObserverArg::Kkf {
        spec = spec.with_kkf(a.kkf_c, !a.kkf_no_acc, a.kkf_noise);
    }
    if let Some(l) = a.lambda {
        spec.gains.lambda = [l; crate::model::MAX_DOF];
    }
    if let Some(k) = a.rigid_above {
        spec.gains.rigid_above = k;
    }
    if let Some(w) = a.virtual_omega {
        spec.gains.virtual_omega = w;
    }
    spec.command_delay = a.delay;
    spec.gains.predict = a.predict.unwrap_or(if a.delay { 1.0 } else { 0.0 });
    let (r, trace) = crate::scenario::elastic::run(&spec)?;
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir).map_err(|e| format!("--plot {}: {e}", dir.display()))?;
        let title = format!("{} {} (mismatch {:+.0} %, {})", id.name(), law.name(), 100.0 * a.mismatch, r.observer);
        plot_error_norm(dir, &title, &trace.e_norm, spec.duration)?;
        let names: Vec<String> = (1..=trace.u.len()).map(|i| format!("u{i}")).collect();
        let series: Vec<(&str, Vec<(f64, f64)>)> =
            trace.u.iter().zip(&names).map(|(s, n)| (n.as_str(), downsample(s, MAX_POINTS))).collect();
        plot_series(&dir.join("u.svg"), &title, "t (s)", "u (N·m)", &series)?;
    }
    println!(
        "scenario {} controller {} (mismatch {:+.1} %, noise {}, observer {}, seed {})",
        id.name(),
        law.name(),
        100.0 * r.mismatch,
        if r.noise { "on" } else { "off" },
        r.observer,
        a.seed
    );
    let deflection = format!("{:.3e} rad", r.max_deflection_rad);
    print_metrics(&r.tracking, "max ‖e‖             ", &[("max deflection θ − q", deflection)]);
    finish(a, &r, &r.tracking)
}
