//! `modrob scenario`: the simulation test bed of thesis §3.5 (see [`crate::scenario`]).
use super::CmdResult;
use crate::control::{Enclosure, IntegralMode};
use crate::scenario::{run, GainSet, ScenarioController, ScenarioGains, ScenarioId, ScenarioSpec, Truth};
use crate::telemetry::plot::{downsample, plot_series, plot_series_log_y, MAX_POINTS};
use std::path::PathBuf;
use std::process::ExitCode;

/// Run one scenario of thesis Tab. 3.3 on the two-link arm `planar2` (Tab. 3.2): the controller's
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
/// Exit code 1 if the run diverged.
/// (t, Φ̲, Φ̄, w) of one joint at one sample.
type PhiPoint = (f64, f64, f64, f64);

#[derive(Debug, clap::Args)]
pub struct ScenarioArgs {
    /// Scenario of Tab. 3.3.
    #[arg(value_enum)]
    pub scenario: ScenarioId,
    /// Controller: id (nominal inverse dynamics), cr (classical robust, eq. 3.45), ia-id, ia-pb
    /// (interval-arithmetic robust control, §3.4.1), ra (r-α tracker, §3.5.2).
    #[arg(long, value_enum)]
    pub controller: ScenarioController,
    /// Duration, s.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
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

/// `--enclosure`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnclosureArg {
    Tight,
    Ianea,
}

pub fn run_cmd(a: &ScenarioArgs) -> CmdResult {
    let mut spec = ScenarioSpec::new(a.scenario, a.controller);
    spec.duration = a.duration;
    spec.seed = a.seed;
    spec.truth = a.truth;
    spec.plant_step = a.plant_step;
    spec.gains = match a.gains {
        GainSet::Default => ScenarioGains::for_scenario(a.scenario),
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
        let eps: Vec<(f64, f64)> = vec![(0.0, crate::scenario::EPSILON), (spec.duration, crate::scenario::EPSILON)];
        plot_series_log_y(
            &dir.join("e_norm.svg"),
            &title,
            "t (s)",
            "‖e‖ (rad)",
            &[("‖e‖", downsample(&trace.e_norm, MAX_POINTS)), ("ε", eps)],
        )?;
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
    let opt = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.4}"));
    println!(
        "scenario {} controller {} (truth {:?}, {:?} gains, seed {})",
        r.scenario.name(),
        r.controller.name(),
        a.truth,
        a.gains,
        a.seed
    );
    println!("  max ‖e‖ (t ≥ 2 s)    {:.3e} rad", r.max_err_rad);
    println!("  t_enter (‖e‖ < 1e-2)  {} s", opt(r.t_enter_s));
    println!("  ‖u‖ rms / max         {:.2} / {:.2} N·m", r.rms_u, r.max_u);
    println!("  total variation of u  {:.1} N·m/s", r.tv_u_per_s);
    println!("  power above 100 Hz    {:.3} %", 100.0 * r.hf_power_frac);
    println!("  [Φ] ⊇ w               {}", opt(r.enclosure_rate));
    println!("  [Φ] width / exact     {}", opt(r.enclosure_width_ratio));
    if let Some(t) = r.diverged_at_s {
        println!("  DIVERGED at t = {t:.3} s");
    }
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    }
    Ok(if r.diverged_at_s.is_some() { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
