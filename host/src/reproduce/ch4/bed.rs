//! The figures of ch. 4 on §4.7.1's planar test beds (Figs. 4.2–4.4, 4.10; no bus).

use super::*;

pub(super) type Bed = (ElasticScenarioSpec, ElasticScenarioReport, ElasticScenarioTrace);

pub(super) fn bed(
    ctx: &Ctx,
    arm: E,
    law: ElasticLaw,
    tweak: impl FnOnce(&mut ElasticScenarioSpec),
) -> Result<Bed, String> {
    let mut spec = ElasticScenarioSpec::new(arm, law);
    spec.seed = ctx.seed;
    if ctx.quick {
        spec.duration = 3.0;
    }
    tweak(&mut spec);
    let (r, t) = run_elastic(&spec).map_err(|e| format!("{}: {e}", bed_command(&spec)))?;
    Ok((spec, r, t))
}

pub(super) fn bed_command(s: &ElasticScenarioSpec) -> String {
    // The duration to 10 ms, as the test bed's runs are given.
    let d = (s.duration * 100.0).round() / 100.0;
    let mut c = super::super::scenario_command(s.scenario.name(), s.law.name(), d, s.seed);
    if s.mismatch != 0.0 {
        c += &format!(" --mismatch {}", s.mismatch);
    }
    if s.noise {
        c += " --noise";
    }
    if let crate::control::elastic::Derivatives::Kkf(d) = s.derivatives {
        c += &format!(" --observer kkf --kkf-c {}", d.c);
    }
    if s.gains.lambda[0] != crate::control::elastic::ElasticGains::default().lambda[0] {
        c += &format!(" --lambda {}", s.gains.lambda[0]);
    }
    c
}

pub(super) fn bed_json(b: &Bed) -> serde_json::Value {
    json!({"command": bed_command(&b.0), "report": b.1})
}

pub(super) fn bed_conditions(arms: &str) -> String {
    format!(
        "bus-free test bed §4.7.1 ({arms}, K = 4650 N·m/rad, J = 0.5 kg·m², 1 kHz ZOH, RK4 plant 1e-4 s, no actuator limits), three sin² moves per joint, §4.7.3's printed gains; the whole 5.44 s reference (the first two moves, 3 s, under --quick)"
    )
}

pub(super) fn err(b: &Bed) -> f64 {
    b.1.tracking.max_err_rad
}

pub(super) fn fig4_2(ctx: &Ctx) -> Result<Outcome, String> {
    let mut rows = Vec::new();
    for m in [0.0, 0.05, 0.10] {
        let id = bed(ctx, E::E2r, ElasticLaw::Eid, |s| s.mismatch = m)?;
        let hy = bed(ctx, E::E2r, ElasticLaw::Idpb, |s| s.mismatch = m)?;
        rows.push((m, id, hy));
    }
    let ratio: Vec<f64> = rows.iter().map(|r| err(&r.2) / err(&r.1)).collect();
    let checks =
        [ratio[1] <= 0.2, ratio[2] <= 0.2, err(&rows[2].2) / err(&rows[0].2) < err(&rows[2].1) / err(&rows[0].1)];
    let mut e = Vec::new();
    for r in &rows {
        e.push((format!("ID +{:.0} %", 100.0 * r.0), r.1 .2.e_norm.clone()));
        e.push((format!("ID/PB +{:.0} %", 100.0 * r.0), r.2 .2.e_norm.clone()));
    }
    let last = &rows[2];
    let u = (0..last.1 .2.u.len())
        .flat_map(|j| {
            [
                (format!("ID u_{}", j + 1), last.1 .2.u[j].clone()),
                (format!("ID/PB u_{}", j + 1), last.2 .2.u[j].clone()),
            ]
        })
        .collect();
    Ok(Outcome {
        panels: vec![time_panel("‖e‖ [rad]", true, e), time_panel("u at +10 % [N·m]", false, u)],
        metrics: json!({"rows": rows.iter().map(|r| json!({"mismatch": r.0, "eid": bed_json(&r.1), "idpb": bed_json(&r.2)})).collect::<Vec<_>>(), "idpb_over_eid": ratio}),
        measured: rows
            .iter()
            .zip(&ratio)
            .map(|(r, q)| format!("+{:.0} %: ID {:.2e}, ID/PB {:.2e} rad (×{q:.2})", 100.0 * r.0, err(&r.1), err(&r.2)))
            .collect::<Vec<_>>()
            .join("; "),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: ID/PB's max ‖e‖ ≤ 0.2× ID's at +5 % ({}) and at +10 % ({}), and grows less from 0 to +10 % than ID's ({})",
            checks[0], checks[1], checks[2]
        ),
        conditions: bed_conditions("e2r = planar2-elastic; the last link heavier by the mismatch"),
    })
}

pub(super) fn fig4_3(ctx: &Ctx) -> Result<Outcome, String> {
    let mut rows = Vec::new();
    for l in [3.0, 9.0, 27.0] {
        rows.push((
            l,
            bed(ctx, E::E2r, ElasticLaw::Idpb, |s| {
                s.mismatch = 0.10;
                s.gains.lambda = [l; crate::model::MAX_DOF];
            })?,
        ));
    }
    let v: Vec<f64> = rows.iter().map(|r| err(&r.1)).collect();
    let checks = [v[1] < v[0] && v[2] < v[1], v[2] <= 0.5 * v[0]];
    Ok(Outcome {
        panels: vec![time_panel(
            "‖e‖ ID/PB [rad]",
            true,
            rows.iter().map(|r| (format!("Λ = {}", r.0), r.1 .2.e_norm.clone())).collect(),
        )],
        metrics: json!({"rows": rows.iter().map(|r| json!({"lambda": r.0, "idpb": bed_json(&r.1)})).collect::<Vec<_>>()}),
        measured: format!("max ‖e‖ at Λ = 3, 9, 27: {:.3e}, {:.3e}, {:.3e} rad", v[0], v[1], v[2]),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: max ‖e‖ falls strictly with Λ ({}), Λ = 27 at most half of Λ = 3 ({})",
            checks[0], checks[1]
        ),
        conditions: bed_conditions("e2r, +10 % mass mismatch of link 2, Λ on every joint"),
    })
}

pub(super) fn fig4_4(ctx: &Ctx) -> Result<Outcome, String> {
    #[derive(Clone, Copy)]
    enum Row {
        Clean,
        Kkf(f64),
    }
    let rows =
        [("no noise, model", Row::Clean), ("noise, KKF c = 20", Row::Kkf(20.0)), ("noise, KKF c = 16", Row::Kkf(16.0))];
    let mut panels = Vec::new();
    let mut table = Vec::new();
    for arm in [E::E2r, E::E6r] {
        let mut series = Vec::new();
        let mut vals = Vec::new();
        for (name, row) in rows {
            let set = |s: &mut ElasticScenarioSpec| {
                s.mismatch = 0.10;
                if let Row::Kkf(c) = row {
                    s.noise = true;
                    *s = s.with_kkf(c, true, KkfNoise::PerSample);
                }
            };
            let id = bed(ctx, arm, ElasticLaw::Eid, set)?;
            let hy = bed(ctx, arm, ElasticLaw::Idpb, set)?;
            series.push((format!("ID, {name}"), id.2.e_norm.clone()));
            series.push((format!("ID/PB, {name}"), hy.2.e_norm.clone()));
            vals.push((name, id, hy));
        }
        panels.push(time_panel(&format!("‖e‖ {} [rad]", arm.name()), true, series));
        table.push((arm, vals));
    }
    // Per arm: (ID/PB with KKF c = 20 within 2× its noise-free error; ID worse than ID/PB there).
    let accurate: Vec<bool> =
        table.iter().map(|(_, v)| err(&v[1].2) <= 2.0 * err(&v[0].2) && err(&v[1].2) <= 0.2).collect();
    let id_worse: Vec<bool> = table.iter().map(|(_, v)| err(&v[1].1) > err(&v[1].2)).collect();
    let checks = [accurate[0], accurate[1], id_worse[0], id_worse[1]];
    let line = |(arm, v): &(E, Vec<(&str, Bed, Bed)>)| {
        format!(
            "{}: {}",
            arm.name(),
            v.iter()
                .map(|r| format!("{} ID {:.3} / ID/PB {:.3}", r.0, err(&r.1), err(&r.2)))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    Ok(Outcome {
        panels,
        metrics: json!({"arms": table.iter().map(|(arm, v)| json!({"arm": arm.name(), "rows": v.iter().map(|r| json!({"row": r.0, "eid": bed_json(&r.1), "idpb": bed_json(&r.2)})).collect::<Vec<_>>()})).collect::<Vec<_>>()}),
        measured: format!("max ‖e‖ rad — {}", table.iter().map(line).collect::<Vec<_>>().join("; ")),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: ID/PB with noise + KKF c = 20 within 2× its noise-free error and ≤ 0.2 rad on e2r ({}) and e6r ({}); ID's error above ID/PB's there on e2r ({}) and e6r ({}) — the observer robustifies ID instead",
            checks[0], checks[1], checks[2], checks[3]
        ),
        conditions: bed_conditions(
            "e2r and e6r = planar6-elastic, +10 % mass of the last link; noise = §4.7.3's variances 1e-9 (q, θ) / 1e-7 (q̇, θ̇); KKF per sample with eq. 4.38's q̈ row",
        ),
    })
}

/// RMS(est − truth)/RMS(truth) of `(truth, est)` pairs.
pub(super) fn rel_rms(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut d, mut a) = (0.0, 0.0);
    for (t, e) in pairs {
        d += (e - t) * (e - t);
        a += t * t;
    }
    if a > 0.0 {
        (d / a).sqrt()
    } else {
        f64::INFINITY
    }
}

pub(super) fn fig4_10(ctx: &Ctx) -> Result<Outcome, String> {
    // Axis 2 of the 2R test bed with noise and +10 % mismatch, combined ID/PB with the KKF (c = 20):
    // with eq. 4.38's q̈ as a filter measurement (§4.7.3) and on q, q̇ only (§4.8.2's arm).
    const AXIS: usize = 1;
    const MAX_LAG: usize = 20;
    let variants = [("KKF on q, q̇, q̈ (§4.7.3)", true), ("KKF on q, q̇ only (§4.8.2)", false)];
    let mut rows = Vec::new();
    let (mut pa, mut pj) = (Vec::new(), Vec::new());
    for (name, acc) in variants {
        let b = bed(ctx, E::E2r, ElasticLaw::Idpb, |s| {
            s.mismatch = 0.10;
            s.noise = true;
            *s = s.with_kkf(20.0, acc, KkfNoise::PerSample);
        })?;
        let d = &b.2.derivs[AXIS];
        if d.len() < 3 {
            return Err(format!("{}: too few samples", bed_command(&b.0)));
        }
        let dt = d[1].0 - d[0].0;
        // The true jerk by central differences of the plant's q̈ (exact q̈, 1 ms samples).
        let jerk: Vec<(f64, f64, f64)> =
            d.windows(3).map(|w| (w[1].0, (w[2].1 - w[0].1) / (2.0 * dt), w[1].3)).collect();
        let ra = rel_rms(d.iter().map(|p| (p.1, p.2)));
        // The filter lags (the thesis: "an unavoidable phase lag"): the error against the truth
        // delayed by the best lag up to MAX_LAG samples, too.
        let lagged = |lag: usize| rel_rms(jerk[..jerk.len() - lag].iter().zip(&jerk[lag..]).map(|(t, e)| (t.1, e.2)));
        let rj = lagged(0);
        let (best_lag, rj_lag) =
            (0..=MAX_LAG).map(|l| (l, lagged(l))).fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
        let rms = |v: &mut dyn Iterator<Item = f64>| {
            let (s, n) = v.fold((0.0, 0usize), |a, x| (a.0 + x * x, a.1 + 1));
            (s / n.max(1) as f64).sqrt()
        };
        let (rms_true, rms_est) = (rms(&mut jerk.iter().map(|p| p.1)), rms(&mut jerk.iter().map(|p| p.2)));
        if pa.is_empty() {
            pa.push(("true q̈₂".to_string(), d.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>()));
            pj.push(("true q⁽³⁾₂".to_string(), jerk.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>()));
        }
        pa.push((format!("estimate, {name}"), d.iter().map(|p| (p.0, p.2)).collect()));
        pj.push((format!("estimate, {name}"), jerk.iter().map(|p| (p.0, p.2)).collect()));
        rows.push((name, ra, rj, b, best_lag as f64 * dt, rj_lag, rms_true, rms_est));
    }
    let checks: Vec<bool> = rows.iter().flat_map(|r| [r.1 <= 0.2, r.5 <= 0.5]).collect();
    Ok(Outcome {
        panels: vec![time_panel("q̈, axis 2 [rad/s²]", false, pa), time_panel("q⁽³⁾, axis 2 [rad/s³]", false, pj)],
        metrics: json!({"axis": AXIS + 1, "variants": rows.iter().map(|r| json!({"variant": r.0, "acc_rel_rms": r.1, "jerk_rel_rms": r.2, "jerk_best_lag_s": r.4, "jerk_rel_rms_at_best_lag": r.5, "jerk_rms_true": r.6, "jerk_rms_est": r.7, "run": bed_json(&r.3)})).collect::<Vec<_>>()}),
        measured: rows
            .iter()
            .map(|r| {
                format!(
                    "{}: RMS error q̈ {:.1} %, q⁽³⁾ {:.1} % ({:.1} % lagged {:.0} ms; RMS q⁽³⁾ true {:.1}, est {:.1} rad/s³)",
                    r.0,
                    100.0 * r.1,
                    100.0 * r.2,
                    100.0 * r.5,
                    1e3 * r.4,
                    r.6,
                    r.7
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks per variant: RMS(est − true)/RMS(true) of q̈ ≤ 20 %, of q⁽³⁾ ≤ 50 % against the truth delayed by the best lag ≤ {MAX_LAG} ms: {}",
            rows.iter()
                .map(|r| format!("{} ({}, {})", r.0, r.1 <= 0.2, r.5 <= 0.5))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        conditions: bed_conditions(
            "e2r standing for the mixed arm's axis 2 (the arm's telemetry does not carry the estimates), +10 % mass of link 2, §4.7.3's noise, combined ID/PB with KKF c = 20; true q⁽³⁾ by central differences of the plant's q̈",
        ),
    })
}

// ---------------------------------------------------------------------------------------------
// The emulated arms (§4.8)
