//! Chapter 3's experiments: the robust controllers on §3.5's two-link test bed (Figs. 3.6–3.9,
//! 3.14, [`crate::scenario::robust`]) and on the emulated arm with an unmodelled payload (Figs.
//! 3.10–3.13, through `modrob run`; IC₂ through `--initial-error`). Fig. 3.14's 10×IC₂ is tried on
//! the arm first and stopped there by the drives' velocity limit, so its figure is the test bed's.
//!
//! The test-bed figures run `planar2` bus-free (controller and plant connected directly, plant by
//! RK4, truth at the upper corner of [Δ], the scenario's default gains, see
//! [`crate::scenario::robust::ScenarioGains::for_scenario`]); the arm figures run the realistic
//! emulated LWA 4P (records with bounds) with §3.6's gains.

use super::{err_norm, run_command, tau_norm, time_panel, Ctx, Experiment, Outcome, Verdict};
use crate::cli::run_cmd::{Finished, RunArgs};
use crate::control::factory::ControllerKind;
use crate::control::gains::Gains;
use crate::control::IntegralMode;
use crate::coordinator::bus::BusSpec;
use crate::model::MAX_DOF;
use crate::scenario::robust::{
    run as run_scenario, ScenarioController as Sc, ScenarioId, ScenarioReport, ScenarioSpec, ScenarioTrace, EPSILON,
};
use crate::scenario::TrackingMetrics;
use crate::telemetry::plot::PanelSpec;
use crate::telemetry::Sample;
use serde_json::json;
use std::rc::Rc;

/// The chapter's experiments in the thesis's order.
pub fn experiments() -> Vec<Experiment> {
    vec![
        Experiment {
            id: "fig3.6",
            title: "IA-ID vs CR vs ID, scenario 1 (no sampling)",
            claim: "Both robust controllers keep ‖e‖ within the 0.01 rad bound that nominal ID exceeds.",
            cost_s: 1.2,
            run: fig3_6,
        },
        Experiment {
            id: "fig3.7",
            title: "IA-ID vs CR vs ID, scenario 2 (1 ms sampling, velocity noise)",
            claim: "With sampling and noise both robust controllers still track, but CR is far more conservative (larger, noisier command) than IA-ID.",
            cost_s: 0.8,
            run: fig3_7,
        },
        Experiment {
            id: "fig3.8",
            title: "IA-PB vs r-α tracker, scenario 3 (0.1 ms sampling, input disturbance)",
            claim: "IA-PB reaches the prescribed tracking bound ε under the input disturbance, as the r-α tracker does.",
            cost_s: 1.1,
            run: fig3_8,
        },
        Experiment {
            id: "fig3.9",
            title: "IA-PB vs r-α tracker, scenario 4 (1 ms sampling, disturbance, noise)",
            claim: "With sampling, disturbance and noise IA-PB still approaches ε with a smoother command than the r-α tracker.",
            cost_s: 0.8,
            run: fig3_9,
        },
        Experiment {
            id: "fig3.10",
            title: "IA-ID vs ID on the arm, 0.5 kg unmodelled payload",
            claim: "IA-ID tracks better than nominal ID with an unmodelled 0.5 kg payload, and [Φ] bounds the perturbation online.",
            cost_s: 13.4,
            run: fig3_10,
        },
        Experiment {
            id: "fig3.11",
            title: "IA-ID vs ID on the arm, 1 kg unmodelled payload",
            claim: "IA-ID tracks better than nominal ID with an unmodelled 1 kg payload.",
            cost_s: 12.0,
            run: fig3_11,
        },
        Experiment {
            id: "fig3.12",
            title: "IA-PB on the arm, 0.5 and 1 kg payload, initial conditions IC1",
            claim: "IA-PB approaches the desired robust performance for both payloads, better than the IA-ID variant.",
            cost_s: 13.3,
            run: fig3_12,
        },
        Experiment {
            id: "fig3.13",
            title: "IA-PB on the arm, 0.5 and 1 kg payload, initial conditions IC2",
            claim: "IA-PB approaches the desired robust performance for both payloads from IC2 as well.",
            cost_s: 22.0,
            run: fig3_13,
        },
        Experiment {
            id: "fig3.14",
            title: "IA-PB naive vs safe-stopped integral action, 1 kg, 10× IC2",
            claim: "Naively integrated κ(t), φ(t) lead to severe chattering; stopping the integral actions avoids it.",
            cost_s: 3.0,
            run: fig3_14,
        },
        Experiment {
            id: "timing3.6",
            title: "IA controller execution time (§3.6)",
            claim: "The IA controller's command takes about 2·10⁻⁵ s per cycle.",
            cost_s: 4.2,
            run: timing3_6,
        },
    ]
}

// ---------------------------------------------------------------------------------------------
// The bus-free test bed (§3.5)

/// One test-bed run: §3.5's setup for `s`, `c` (10 s, 3 s under `--quick`), seeded by the
/// context, then `tweak`.
fn scen(
    ctx: &Ctx,
    s: ScenarioId,
    c: Sc,
    tweak: impl FnOnce(&mut ScenarioSpec),
) -> Result<(ScenarioSpec, ScenarioReport, ScenarioTrace), String> {
    let mut spec = ScenarioSpec::new(s, c);
    spec.duration = ctx.secs(10.0, 3.0);
    spec.seed = ctx.seed;
    tweak(&mut spec);
    let (r, t) = run_scenario(&spec).map_err(|e| format!("{}: {e}", scen_command(&spec)))?;
    Ok((spec, r, t))
}

/// The `modrob scenario` command line of `spec`.
fn scen_command(spec: &ScenarioSpec) -> String {
    let mut s = super::scenario_command(spec.scenario.name(), spec.controller.name(), spec.duration, spec.seed);
    if spec.ic_scale != 1.0 {
        s += &format!(" --ic-scale {}", spec.ic_scale);
    }
    if spec.controller == Sc::IaPb && spec.gains.ia_pb.mode != IntegralMode::SafeStop {
        s += match spec.gains.ia_pb.mode {
            IntegralMode::Naive => " --integral naive",
            _ => " --integral off",
        };
    }
    s
}

fn bed_conditions(s: ScenarioId) -> String {
    format!(
        "bus-free test bed §3.5 (planar2, controller and plant connected directly, RK4 plant 1e-4 s), scenario {} ({} Hz, velocity noise σ = {} rad/s, input disturbance {}), truth at the upper corner of [Δ], default scenario gains",
        s.name().to_uppercase(),
        s.rate_hz(),
        s.velocity_noise(),
        if s.disturbed() { "‖d‖ ≤ 10 N·m" } else { "none" }
    )
}

fn eps_line(t_end: f64) -> (String, Vec<(f64, f64)>) {
    ("ε".into(), vec![(0.0, EPSILON), (t_end, EPSILON)])
}

/// The ‖e‖ and ‖u‖ panels of `runs` (labelled), and the [Φ] panels of the run labelled `phi_of`.
fn bed_panels(runs: &[(&str, &ScenarioReport, &ScenarioTrace)], t_end: f64, phi_of: Option<&str>) -> Vec<PanelSpec> {
    let mut e: Vec<(String, Vec<(f64, f64)>)> = runs.iter().map(|r| (r.0.to_string(), r.2.e_norm.clone())).collect();
    e.push(eps_line(t_end));
    let u = runs.iter().map(|r| (r.0.to_string(), r.2.u_norm.clone())).collect();
    let mut panels = vec![time_panel("‖e‖ [rad]", true, e), time_panel("‖u‖ [N·m]", false, u)];
    if let Some(name) = phi_of {
        if let Some(r) = runs.iter().find(|r| r.0 == name) {
            for (j, s) in r.2.phi.iter().enumerate().filter(|(_, s)| !s.is_empty()) {
                let pick = |f: fn(&(f64, f64, f64, f64)) -> f64| s.iter().map(|p| (p.0, f(p))).collect::<Vec<_>>();
                panels.push(time_panel(
                    &format!("{name}: [Φ_{}] and w_{} [N·m]", j + 1, j + 1),
                    false,
                    vec![
                        ("Φ lower".into(), pick(|p| p.1)),
                        ("Φ upper".into(), pick(|p| p.2)),
                        ("w (truth)".into(), pick(|p| p.3)),
                    ],
                ));
            }
        }
    }
    panels
}

fn report_json(spec: &ScenarioSpec, r: &ScenarioReport) -> serde_json::Value {
    json!({"command": scen_command(spec), "report": r})
}

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("never".into(), |v| format!("{v:.2} s"))
}

fn ok_run(r: &ScenarioReport) -> bool {
    r.tracking.diverged_at_s.is_none()
}

fn fig3_6(ctx: &Ctx) -> Result<Outcome, String> {
    let s = ScenarioId::S1;
    let (si, id, ti) = scen(ctx, s, Sc::Id, |_| {})?;
    let (sc, cr, tc) = scen(ctx, s, Sc::Cr, |_| {})?;
    let (sa, ia, ta) = scen(ctx, s, Sc::IaId, |_| {})?;
    let enc = ia.tracking.enclosure_rate.unwrap_or(0.0);
    let checks = [
        ok_run(&id) && id.tracking.max_err_rad > EPSILON,
        ok_run(&cr) && cr.tracking.max_err_rad <= EPSILON,
        ok_run(&ia) && ia.tracking.max_err_rad <= EPSILON,
        enc == 1.0,
    ];
    Ok(Outcome {
        panels: bed_panels(&[("ID", &id, &ti), ("CR", &cr, &tc), ("IA-ID", &ia, &ta)], si.duration, Some("IA-ID")),
        metrics: json!({"epsilon": EPSILON, "id": report_json(&si, &id), "cr": report_json(&sc, &cr), "ia_id": report_json(&sa, &ia)}),
        measured: format!(
            "max ‖e‖ (t ≥ 2 s) ID {:.2e}, CR {:.2e}, IA-ID {:.2e} rad; t_enter CR {}, IA-ID {}; [Φ] ⊇ w in {:.1} % of samples",
            id.tracking.max_err_rad,
            cr.tracking.max_err_rad,
            ia.tracking.max_err_rad,
            fmt_opt(cr.tracking.t_enter_s),
            fmt_opt(ia.tracking.t_enter_s),
            100.0 * enc
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: ID's max ‖e‖ after 2 s > ε = 0.01 ({}), CR's ≤ ε ({}), IA-ID's ≤ ε ({}), IA-ID's [Φ] contains the true w at every sample ({})",
            checks[0], checks[1], checks[2], checks[3]
        ),
        conditions: bed_conditions(s),
    })
}

fn fig3_7(ctx: &Ctx) -> Result<Outcome, String> {
    let s = ScenarioId::S2;
    let (si, id, ti) = scen(ctx, s, Sc::Id, |_| {})?;
    let (sc, cr, tc) = scen(ctx, s, Sc::Cr, |_| {})?;
    let (sa, ia, ta) = scen(ctx, s, Sc::IaId, |_| {})?;
    let enc = ia.tracking.enclosure_rate.unwrap_or(0.0);
    let (tv_ratio, hf_ratio) = (
        cr.tracking.tv_u_per_s / ia.tracking.tv_u_per_s,
        cr.tracking.hf_power_frac / ia.tracking.hf_power_frac.max(1e-12),
    );
    let conservative = cr.tracking.rms_u > ia.tracking.rms_u && (tv_ratio >= 2.0 || hf_ratio >= 2.0);
    let checks = [
        ok_run(&cr) && cr.tracking.max_err_rad <= EPSILON,
        ok_run(&ia) && ia.tracking.max_err_rad <= EPSILON,
        conservative,
        enc == 1.0,
    ];
    Ok(Outcome {
        panels: bed_panels(&[("ID", &id, &ti), ("CR", &cr, &tc), ("IA-ID", &ia, &ta)], si.duration, Some("IA-ID")),
        metrics: json!({"epsilon": EPSILON, "id": report_json(&si, &id), "cr": report_json(&sc, &cr), "ia_id": report_json(&sa, &ia), "cr_over_ia_tv": tv_ratio, "cr_over_ia_hf": hf_ratio}),
        measured: format!(
            "max ‖e‖ CR {:.2e}, IA-ID {:.2e} (ID {:.2e}) rad; rms ‖u‖ CR {:.0} vs IA-ID {:.0} N·m; tv(u) CR/IA-ID ×{tv_ratio:.0}; HF share CR {:.1} % vs IA-ID {:.2} %",
            cr.tracking.max_err_rad,
            ia.tracking.max_err_rad,
            id.tracking.max_err_rad,
            cr.tracking.rms_u,
            ia.tracking.rms_u,
            100.0 * cr.tracking.hf_power_frac,
            100.0 * ia.tracking.hf_power_frac
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: CR max ‖e‖ ≤ ε ({}), IA-ID ≤ ε ({}), CR far more conservative: larger rms ‖u‖ and ≥ 2× IA-ID's total variation or HF share ({}), [Φ] ⊇ w always ({})",
            checks[0], checks[1], checks[2], checks[3]
        ),
        conditions: bed_conditions(s),
    })
}

/// Figs. 3.8 and 3.9: IA-PB against the r-α tracker in scenario `s`; `judge` turns the two
/// reports (IA-PB, r-α) into the checks, the measured line and the reason.
fn pb_vs_ra(
    ctx: &Ctx,
    s: ScenarioId,
    judge: impl Fn(&TrackingMetrics, &TrackingMetrics) -> (Vec<bool>, String, String),
) -> Result<Outcome, String> {
    let (sp, pb, tp) = scen(ctx, s, Sc::IaPb, |_| {})?;
    let (sr, ra, tr) = scen(ctx, s, Sc::Ra, |_| {})?;
    let (checks, measured, reason) = judge(&pb.tracking, &ra.tracking);
    Ok(Outcome {
        panels: bed_panels(&[("IA-PB", &pb, &tp), ("r-α", &ra, &tr)], sp.duration, Some("IA-PB")),
        metrics: json!({"epsilon": EPSILON, "ia_pb": report_json(&sp, &pb), "ra": report_json(&sr, &ra)}),
        measured,
        verdict: Verdict::from_checks(&checks),
        reason,
        conditions: bed_conditions(s),
    })
}

fn fig3_8(ctx: &Ctx) -> Result<Outcome, String> {
    pb_vs_ra(ctx, ScenarioId::S3, |pb, ra| {
        let enters =
            |m: &TrackingMetrics| m.diverged_at_s.is_none() && m.t_enter_s.is_some() && m.max_err_rad <= EPSILON;
        let checks = vec![enters(pb), enters(ra), pb.enclosure_rate == Some(1.0)];
        let (p, r) = (pb, ra);
        let measured = format!(
            "max ‖e‖ (t ≥ 2 s) IA-PB {:.2e}, r-α {:.2e} rad; t_enter IA-PB {}, r-α {}; HF share IA-PB {:.3} %, r-α {:.0} %",
            p.max_err_rad, r.max_err_rad, fmt_opt(p.t_enter_s), fmt_opt(r.t_enter_s), 100.0 * p.hf_power_frac, 100.0 * r.hf_power_frac
        );
        let reason = format!(
            "checks: IA-PB enters ε = 0.01 and stays (max ‖e‖ after 2 s ≤ ε) ({}), r-α does too ({}), [Φ] ⊇ w always ({})",
            checks[0], checks[1], checks[2]
        );
        (checks, measured, reason)
    })
}

fn fig3_9(ctx: &Ctx) -> Result<Outcome, String> {
    pb_vs_ra(ctx, ScenarioId::S4, |pb, ra| {
        let checks = vec![
            pb.diverged_at_s.is_none() && pb.max_err_rad <= EPSILON,
            pb.tv_u_per_s < ra.tv_u_per_s && pb.hf_power_frac < ra.hf_power_frac,
            pb.max_err_rad < ra.max_err_rad,
        ];
        let (p, r) = (pb, ra);
        let measured = format!(
            "max ‖e‖ IA-PB {:.2e}, r-α {:.2e} rad; tv(u) IA-PB {:.2e}, r-α {:.2e} N·m/s; HF share IA-PB {:.2} %, r-α {:.0} %",
            p.max_err_rad, r.max_err_rad, p.tv_u_per_s, r.tv_u_per_s, 100.0 * p.hf_power_frac, 100.0 * r.hf_power_frac
        );
        let reason = format!(
            "checks: IA-PB's max ‖e‖ after 2 s ≤ ε = 0.01 ({}), its command smoother than r-α's (lower total variation and HF share) ({}), and it tracks closer than r-α ({})",
            checks[0], checks[1], checks[2]
        );
        (checks, measured, reason)
    })
}

fn fig3_14(ctx: &Ctx) -> Result<Outcome, String> {
    let s = ScenarioId::S4;
    let with = |m: IntegralMode| {
        move |sp: &mut ScenarioSpec| {
            sp.ic_scale = 10.0;
            sp.gains.ia_pb.mode = m;
        }
    };
    let (sn, naive, tn) = scen(ctx, s, Sc::IaPb, with(IntegralMode::Naive))?;
    let (ss, safe, ts) = scen(ctx, s, Sc::IaPb, with(IntegralMode::SafeStop))?;
    let (so, off, to) = scen(ctx, s, Sc::IaPb, with(IntegralMode::Off))?;
    // The thesis's own setting first: the emulated arm from 10×IC₂ with 1 kg (both runs end within
    // tens of ms on the drives' velocity limit, so the figure is the test bed's).
    let (arm_naive, arm_safe) = (arm_10x_ic2(ctx, true)?, arm_10x_ic2(ctx, false)?);
    let arm_text = |f: &(RunArgs, Rc<Finished>, String)| {
        if completed(&f.1) {
            format!("completed, max ‖e‖ {:.2e} rad", f.1.report.max_err_rad)
        } else {
            format!("stopped after {:.3} s of tracking{}", f.1.report.duration_s, stop_text(&f.1))
        }
    };
    let arm_line = format!("naive {}; safe stop {}", arm_text(&arm_naive), arm_text(&arm_safe));
    let arm_json: Vec<_> = [&arm_naive, &arm_safe].into_iter().map(|f| json!({"command": run_command(&f.0), "gains_toml": f.2, "completed": completed(&f.1), "tracked_s": f.1.report.duration_s, "initial_err_rad": f.1.report.initial_err_rad, "halted": f.1.report.halted, "unstable_at_s": f.1.report.unstable_at_s, "events": f.1.report.events})).collect();
    let tv_ratio = naive.tracking.tv_u_per_s / safe.tracking.tv_u_per_s;
    let hf_ratio = naive.tracking.hf_power_frac / safe.tracking.hf_power_frac.max(1e-12);
    let checks = [tv_ratio >= 1.5, hf_ratio >= 1.5, naive.tracking.hf_power_frac >= 0.05, ok_run(&safe)];
    Ok(Outcome {
        panels: bed_panels(
            &[("IA-PB naive", &naive, &tn), ("IA-PB safe stop", &safe, &ts), ("IA-PB integral off", &off, &to)],
            sn.duration,
            None,
        ),
        metrics: json!({"naive": report_json(&sn, &naive), "safe_stop": report_json(&ss, &safe), "off": report_json(&so, &off), "naive_over_safe_tv": tv_ratio, "naive_over_safe_hf": hf_ratio,
            "arm_10x_ic2": arm_json}),
        measured: format!(
            "test bed: tv(u) naive {:.2e} / safe stop {:.2e} / off {:.2e} N·m/s; HF share {:.2} / {:.2} / {:.2} %; max ‖e‖ {:.1e} / {:.1e} / {:.1e} rad; arm from 10×IC₂: {arm_line}",
            naive.tracking.tv_u_per_s,
            safe.tracking.tv_u_per_s,
            off.tracking.tv_u_per_s,
            100.0 * naive.tracking.hf_power_frac,
            100.0 * safe.tracking.hf_power_frac,
            100.0 * off.tracking.hf_power_frac,
            naive.tracking.max_err_rad,
            safe.tracking.max_err_rad,
            off.tracking.max_err_rad
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: naive tv(u) ≥ 1.5× safe stop's (×{tv_ratio:.2}: {}), naive HF share ≥ 1.5× (×{hf_ratio:.2}: {}), naive chattering severe: ≥ 5 % of u's power above 100 Hz ({}), safe stop stays stable ({})",
            checks[0], checks[1], checks[2], checks[3]
        ),
        conditions: format!(
            "{}; initial error 10× §3.5's (ic_scale 10) standing for 10× IC₂; the thesis's 1 kg payload is on the arm, here the truth's upper corner of [Δ] (m₂ = 10 kg vs nominal 5 kg) is the unmodelled load. On the realistic emulated lwa4p with 1 kg (`--initial-error ic2:10`, 0.2 rad per joint, IA-PB's printed gains): {arm_line}{}",
            bed_conditions(s),
            if completed(&arm_naive.1) || completed(&arm_safe.1) {
                ""
            } else {
                " — removing 0.2 rad at K_r = 30 asks ≈ 6 rad/s, above the lwa4p modules' 1.5 rad/s velocity limit, whose quick stop (0x8612 in the run's events) halts the arm with either integral mode, so the figure is the test bed's"
            }
        ),
    })
}

// ---------------------------------------------------------------------------------------------
// The emulated arm (§3.6)

/// §3.6's gains: ID and IA-ID ω_n = 15, ζ = 0.65, κ_P = 2, Q = I, ‖d‖ ≤ 10 in [Φ_ID]; IA-PB as
/// printed (the defaults).
const ARM_GAINS: &str =
    "[id]\nomega_n = 15.0\nzeta = 0.65\n[ia_id]\nomega_n = 15.0\nzeta = 0.65\nkappa_p = 2.0\nq = 1.0\ndisturbance = 10.0\n";

/// Tab. B.1 twice (§3.6: "replicated once to double its duration"), 2.5 s under `--quick`, with
/// `kg` of payload unknown to the controller.
fn arm_args(ctx: &Ctx, c: ControllerKind, kg: f64) -> Result<RunArgs, String> {
    let mut a = RunArgs::new(BusSpec::Sim("lwa4p".into()), c);
    a.repeat = 2;
    a.duration = if ctx.quick { Some(2.5) } else { None };
    a.payload = Some(kg);
    a.keep_samples = true;
    a.gains_inline = Some(Gains::from_toml(ARM_GAINS).map_err(|e| format!("built-in gains: {e}"))?);
    Ok(a)
}

fn arm(ctx: &Ctx, c: ControllerKind, kg: f64) -> Result<(RunArgs, Rc<Finished>), String> {
    let a = arm_args(ctx, c, kg)?;
    let f = ctx.run(&a)?;
    Ok((a, f))
}

/// IA-PB on the arm from 10×IC₂ with 1 kg (Fig. 3.14's setting), naive or safe-stopped
/// integrals; `--unstable-rad 1` (‖10·IC₂‖ = 0.49 rad is at the default 0.5).
/// Returns the arguments, the run and its gains file.
fn arm_10x_ic2(ctx: &Ctx, naive: bool) -> Result<(RunArgs, Rc<Finished>, String), String> {
    let mut a = arm_args(ctx, ControllerKind::IaPb, 1.0)?;
    a.initial_error = Some("ic2:10".into());
    a.unstable_rad = 1.0;
    let toml = if naive { format!("{ARM_GAINS}[ia_pb]\nintegral = \"naive\"\n") } else { ARM_GAINS.to_string() };
    a.gains_inline = Some(Gains::from_toml(&toml).map_err(|e| format!("built-in gains: {e}"))?);
    let f = ctx.run(&a)?;
    Ok((a, f, toml))
}

/// IC₂ of §3.6 on the six joints of lwa4p: q(0) − q_d(0) = 2ε(1, −1, 1, −1, 1, −1), ε = 1e-2.
const IC2: &str = "ic2";

/// ‖IC₂‖ = 2ε√6, rad.
fn ic2_norm() -> f64 {
    2.0 * EPSILON * 6f64.sqrt()
}

/// Reference time from the start of tracking after which ‖e‖ < ε until the end, s (`None` if the
/// last sample is outside ε). Tracking started `duration_s` before the last sample (one assembly).
fn t_enter(f: &Finished) -> Option<f64> {
    let s = &f.samples;
    let last = s.last()?;
    let dt = 1.0 / f.report.rate_hz;
    let t0 = last.t - f.report.duration_s + dt;
    match s.iter().rposition(|x| x.err_norm() >= EPSILON) {
        None => Some(0.0),
        Some(k) if k + 1 == s.len() => None,
        Some(k) => Some((s[k + 1].t - t0).max(0.0)),
    }
}

fn completed(f: &Finished) -> bool {
    f.report.unstable_at_s.is_none() && f.report.halted.is_none()
}

fn arm_conditions(f: &Finished) -> String {
    let emu = if f.conditions.is_empty() { "emulated arm".to_string() } else { format!("emulated {}", f.conditions) };
    format!(
        "{emu}; lwa4p, Tab. B.1 ×2; payload unknown to the controller; ID/IA-ID ω_n = 15, ζ = 0.65, κ_P = 2, Q = I, ‖d‖ ≤ 10 N·m; IA-PB gains as printed (§3.5.3)"
    )
}

/// RMS of the command's sample-to-sample change, N·m per sample (noise amplification).
fn roughness(f: &Finished) -> f64 {
    let s = &f.samples;
    let n = s.len().saturating_sub(1).max(1);
    let sum: f64 = s.windows(2).map(|w| (0..w[0].n).map(|j| (w[1].tau[j] - w[0].tau[j]).powi(2)).sum::<f64>()).sum();
    (sum / n as f64).sqrt()
}

fn stop_text(f: &Finished) -> String {
    match (&f.report.unstable_at_s, &f.report.halted) {
        (Some(t), _) => format!(" (stopped unstable at {t:.2} s)"),
        (None, Some(h)) => format!(" (halted: {h})"),
        _ => String::new(),
    }
}

/// The joint whose \[Φ\] the arm figures draw: the shoulder, which carries the payload's moment.
const PHI_JOINT: usize = 1;

/// \[Φ_J\]'s bounds and w_J at the emulator's truth over time (Figs. 3.6–3.13), joint index `j`.
fn phi_panel(samples: &[Sample], truth_w: &[[f64; MAX_DOF]], j: usize) -> PanelSpec {
    let pick = |f: &dyn Fn(usize, &Sample) -> Option<f64>| -> Vec<(f64, f64)> {
        samples.iter().enumerate().filter_map(|(k, s)| f(k, s).map(|v| (s.t, v))).collect()
    };
    time_panel(
        &format!("[Φ_{}], w_{} [N·m]", j + 1, j + 1),
        false,
        vec![
            ("Φ lower".into(), pick(&|_, s| s.phi.as_ref().map(|r| r.phi[j].lo))),
            ("Φ upper".into(), pick(&|_, s| s.phi.as_ref().map(|r| r.phi[j].hi))),
            ("w at the truth".into(), pick(&|k, _| truth_w.get(k).map(|w| w[j]).filter(|v| v.is_finite()))),
        ],
    )
}

fn ia_id_vs_id(ctx: &Ctx, kg: f64, with_noise_check: bool) -> Result<Outcome, String> {
    let (ai, id) = arm(ctx, ControllerKind::Id, kg)?;
    let (aa, ia) = arm(ctx, ControllerKind::IaId, kg)?;
    let (ei, ea) = (id.report.max_err_rad, ia.report.max_err_rad);
    let ratio = ea / ei;
    let rough = roughness(&ia) / roughness(&id).max(1e-12);
    let mut checks = vec![completed(&id) && completed(&ia) && ea < ei, ratio <= 0.5];
    let enc = ia.enclosure.as_ref();
    if with_noise_check {
        checks.push(rough <= 3.0);
        // Fig. 3.10's claim includes "[Φ] bounds the perturbation online".
        checks.push(enc.is_some_and(|c| c.rate() == 1.0));
    }
    let mut panels = vec![
        time_panel(
            "‖e‖ [rad]",
            true,
            vec![("ID".into(), err_norm(&id.samples)), ("IA-ID".into(), err_norm(&ia.samples))],
        ),
        time_panel(
            "‖τ‖ [N·m]",
            false,
            vec![("ID".into(), tau_norm(&id.samples)), ("IA-ID".into(), tau_norm(&ia.samples))],
        ),
    ];
    if enc.is_some() {
        panels.push(phi_panel(&ia.samples, &ia.truth_w, PHI_JOINT));
    }
    let enclosure_text = match enc {
        Some(c) => format!(
            "[Φ_ID] ⊇ w at the emulator's truth in {:.1} % of the cycles (worst excess {:.2e} N·m; w includes the reality gap of links 1–5, which carry no bounds: [Φ_ID]'s ‖d‖ ≤ 10 N·m stands for it, as in §3.6)",
            100.0 * c.rate(),
            c.max_excess_nm
        ),
        None => "[Φ] was not checked (no truth)".into(),
    };
    Ok(Outcome {
        panels,
        metrics: json!({
            "payload_kg": kg, "id_max_err_rad": ei, "ia_id_max_err_rad": ea, "ia_over_id": ratio,
            "id_rms_err_rad": id.report.rms_err_rad, "ia_id_rms_err_rad": ia.report.rms_err_rad,
            "ia_over_id_tau_step_rms": rough,
            "enclosure_rate": enc.map(|c| c.rate()), "enclosure_max_excess_nm": enc.map(|c| c.max_excess_nm),
            "saturated_cycles": {"id": id.report.saturated_cycles, "ia_id": ia.report.saturated_cycles},
            "gains_toml": ARM_GAINS, "commands": [run_command(&ai), run_command(&aa)],
        }),
        measured: format!(
            "max ‖e‖ ID {ei:.2e}{}, IA-ID {ea:.2e}{} rad (×{ratio:.2}); command roughness IA-ID/ID ×{rough:.2}",
            stop_text(&id),
            stop_text(&ia)
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: IA-ID below ID ({}), at most half of ID's max ‖e‖ as in the thesis's plots (×{ratio:.2}: {}){}; {enclosure_text}",
            checks[0],
            checks[1],
            if with_noise_check {
                format!(", noise amplification not significantly higher: RMS Δτ per sample ≤ 3× ID's ({}), [Φ_ID] contains w in every cycle ({})", checks[2], checks[3])
            } else {
                String::new()
            }
        ),
        conditions: arm_conditions(&ia),
    })
}

fn fig3_10(ctx: &Ctx) -> Result<Outcome, String> {
    ia_id_vs_id(ctx, 0.5, true)
}

fn fig3_11(ctx: &Ctx) -> Result<Outcome, String> {
    ia_id_vs_id(ctx, 1.0, false)
}

fn fig3_12(ctx: &Ctx) -> Result<Outcome, String> {
    let mut rows = Vec::new();
    let mut e_series = Vec::new();
    let mut u_series = Vec::new();
    let mut commands = Vec::new();
    let mut cond = String::new();
    for kg in [0.5, 1.0] {
        let (ap, pb) = arm(ctx, ControllerKind::IaPb, kg)?;
        let (aa, ia) = arm(ctx, ControllerKind::IaId, kg)?;
        cond = arm_conditions(&pb);
        commands.push(run_command(&ap));
        commands.push(run_command(&aa));
        e_series.push((format!("IA-PB {kg} kg"), err_norm(&pb.samples)));
        e_series.push((format!("IA-ID {kg} kg"), err_norm(&ia.samples)));
        u_series.push((format!("IA-PB {kg} kg"), tau_norm(&pb.samples)));
        let rough = roughness(&pb) / roughness(&ia).max(1e-12);
        rows.push((kg, pb.clone(), ia.clone(), rough));
    }
    let t_end = rows[0].1.samples.last().map_or(1.0, |s| s.t);
    e_series.push(eps_line(t_end));
    let pb_ok = rows.iter().all(|r| completed(&r.1) && r.1.report.max_err_rad <= EPSILON);
    let pb_better = rows.iter().all(|r| r.1.report.max_err_rad < r.2.report.max_err_rad);
    let comparable = rows.iter().all(|r| r.3 <= 3.0);
    let checks = [pb_ok, pb_better, comparable];
    let fmt = |r: &(f64, Rc<Finished>, Rc<Finished>, f64)| {
        format!(
            "{} kg: IA-PB {:.2e}{} vs IA-ID {:.2e} rad ({} saturated cycles, roughness ×{:.2})",
            r.0,
            r.1.report.max_err_rad,
            stop_text(&r.1),
            r.2.report.max_err_rad,
            r.1.report.saturated_cycles,
            r.3
        )
    };
    Ok(Outcome {
        panels: vec![time_panel("‖e‖ [rad]", true, e_series), time_panel("‖τ‖ IA-PB [N·m]", false, u_series)],
        metrics: json!({
            "epsilon": EPSILON,
            "payloads": rows.iter().map(|r| json!({"payload_kg": r.0, "ia_pb_max_err_rad": r.1.report.max_err_rad, "ia_id_max_err_rad": r.2.report.max_err_rad, "ia_pb_saturated_cycles": r.1.report.saturated_cycles, "pb_over_id_tau_step_rms": r.3})).collect::<Vec<_>>(),
            "gains_toml": ARM_GAINS, "commands": commands,
        }),
        measured: rows.iter().map(fmt).collect::<Vec<_>>().join("; "),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: IA-PB's max ‖e‖ (after 0.5 s) ≤ ε = 0.01 with both payloads ({pb_ok}), below IA-ID's ({pb_better}), with comparable noise amplification: RMS Δτ per sample ≤ 3× IA-ID's ({comparable}); IC₁ = starting on the reference"
        ),
        conditions: cond,
    })
}

fn fig3_13(ctx: &Ctx) -> Result<Outcome, String> {
    let mut rows = Vec::new();
    let mut e_series = Vec::new();
    let mut u_series = Vec::new();
    let mut commands = Vec::new();
    let mut cond = String::new();
    for kg in [0.5, 1.0] {
        let mut a = arm_args(ctx, ControllerKind::IaPb, kg)?;
        a.initial_error = Some(IC2.into());
        let pb = ctx.run(&a)?;
        // IC₁: fig3.12's run (cached when fig3.12 ran before in the same session).
        let (a1, ic1) = arm(ctx, ControllerKind::IaPb, kg)?;
        cond = arm_conditions(&pb);
        commands.push(run_command(&a));
        commands.push(run_command(&a1));
        e_series.push((format!("IA-PB {kg} kg, IC₂"), err_norm(&pb.samples)));
        u_series.push((format!("IA-PB {kg} kg, IC₂"), tau_norm(&pb.samples)));
        rows.push((kg, pb.clone(), ic1.clone(), t_enter(&pb)));
    }
    let t_end = rows[0].1.samples.last().map_or(1.0, |s| s.t);
    e_series.push(eps_line(t_end));
    let settle = rows[0].1.report.settle_s;
    let ic2 = ic2_norm();
    let applied = rows.iter().all(|r| (r.1.report.initial_err_rad - ic2).abs() <= 0.05 * ic2);
    let entered = rows.iter().all(|r| completed(&r.1) && r.3.is_some_and(|t| t <= settle));
    let pb_ok = rows.iter().all(|r| completed(&r.1) && r.1.report.max_err_rad <= EPSILON);
    let as_ic1 = rows.iter().all(|r| completed(&r.2) && r.1.report.max_err_rad <= 1.5 * r.2.report.max_err_rad);
    let checks = [applied, entered, pb_ok, as_ic1];
    let fmt = |r: &(f64, Rc<Finished>, Rc<Finished>, Option<f64>)| {
        format!(
            "{} kg: ‖e(0)‖ {:.2e} rad, inside ε after {}, then max ‖e‖ {:.2e}{} rad (IC₁ {:.2e})",
            r.0,
            r.1.report.initial_err_rad,
            fmt_opt(r.3),
            r.1.report.max_err_rad,
            stop_text(&r.1),
            r.2.report.max_err_rad
        )
    };
    Ok(Outcome {
        panels: vec![time_panel("‖e‖ [rad]", true, e_series), time_panel("‖τ‖ IA-PB [N·m]", false, u_series)],
        metrics: json!({
            "epsilon": EPSILON, "ic2_norm_rad": ic2, "settle_s": settle,
            "payloads": rows.iter().map(|r| json!({"payload_kg": r.0, "initial_err_rad": r.1.report.initial_err_rad, "t_enter_s": r.3, "ia_pb_max_err_rad": r.1.report.max_err_rad, "ia_pb_ic1_max_err_rad": r.2.report.max_err_rad, "ia_pb_saturated_cycles": r.1.report.saturated_cycles})).collect::<Vec<_>>(),
            "gains_toml": ARM_GAINS, "commands": commands,
        }),
        measured: rows.iter().map(fmt).collect::<Vec<_>>().join("; "),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: tracking started from IC₂, ‖e(0)‖ within 5 % of 2ε√6 = {ic2:.3e} rad with both payloads ({applied}), ‖e‖ entered ε = 0.01 for good within the first {settle} s ({entered}), max ‖e‖ after {settle} s ≤ ε ({pb_ok}) and ≤ 1.5× IC₁'s (fig3.12's run) ({as_ic1}); IC₂ = 2ε(1, −1, 1, −1, 1, −1) on the six joints (`--initial-error ic2`: the approach ends at q_d(0) + IC₂ and the controller starts there)"
        ),
        conditions: cond,
    })
}

fn timing3_6(ctx: &Ctx) -> Result<Outcome, String> {
    let calls = if ctx.quick { 20_000 } else { 100_000 };
    let (n, res) = crate::cli::bench::measure("lwa4p", calls).map_err(|e| e.to_string())?;
    let get = |k: &str| res.iter().find(|r| r.0 == k).map(|r| r.1).ok_or(format!("bench has no {k}"));
    let (nea, ia_id, ia_pb) = (get("nea")?, get("control_cycle_ia_id")?, get("control_cycle_ia_pb")?);
    let (_, f) = arm(ctx, ControllerKind::IaId, 1.0)?;
    let (ui, up) = (ia_id * 1e-3, ia_pb * 1e-3);
    let checks = [ui <= 20.0, up <= 20.0];
    Ok(Outcome {
        panels: vec![PanelSpec {
            x_label: "algorithm (1 nea, 2 control cycle IA-ID, 3 control cycle IA-PB)".into(),
            y_label: "median ns per call".into(),
            log_y: false,
            series: vec![("lwa4p".into(), vec![(1.0, nea), (2.0, ia_id), (3.0, ia_pb)])],
        }],
        metrics: json!({"dof": n, "calls": calls, "ns_per_call": res.iter().map(|r| (r.0.to_string(), r.1)).collect::<std::collections::BTreeMap<_, _>>(), "ia_id_over_nea": ia_id / nea, "ia_pb_over_nea": ia_pb / nea, "ia_id_run_compute_us_max": f.report.compute_us_max, "ia_id_run_compute_us_mean": f.report.compute_us_mean}),
        measured: format!(
            "IA-ID cycle {ui:.2} µs ({:.1}× NEA's {nea:.0} ns), IA-PB cycle {up:.2} µs ({:.1}×); IA-ID in the 1 kHz loop mean {:.1} µs, max {:.1} µs",
            ia_id / nea,
            ia_pb / nea,
            f.report.compute_us_mean,
            f.report.compute_us_max
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "median per control step (modrob bench) IA-ID {ui:.2} µs ≤ 20 µs ({}), IA-PB {up:.2} µs ≤ 20 µs ({}), against the thesis's ≈ 2·10⁻⁵ s; the loop's max includes the whole host cycle and scheduling noise",
            checks[0], checks[1]
        ),
        conditions: "this 2-core machine, release build, wall clock; lwa4p (6 DOF) with its records' bounds".into(),
    })
}
