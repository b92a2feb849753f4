//! The figures of ch. 4 on the emulated elastic-joint arms tum2r and mixed7 (Figs. 4.6, 4.7,
//! 4.9, 4.11–4.13, Tab. 4.3), through `modrob run` and the model check.

use super::*;

pub(super) fn run_args(asm: &str, c: ControllerKind, trajectory: &str) -> RunArgs {
    let mut a = RunArgs::new(BusSpec::Sim(asm.into()), c);
    a.trajectory = trajectory.into();
    a.keep_samples = true;
    a
}

pub(super) fn completed(f: &Finished) -> bool {
    f.report.unstable_at_s.is_none() && f.report.halted.is_none()
}

pub(super) fn stop_text(f: &Finished) -> String {
    match (&f.report.unstable_at_s, &f.report.halted) {
        (Some(t), _) => format!(" (unstable at {t:.3} s)"),
        (None, Some(h)) => format!(" (halted: {h})"),
        _ => String::new(),
    }
}

/// The run's result in one phrase: max ‖e‖, or where it stopped.
pub(super) fn result_text(f: &Finished) -> String {
    if completed(f) {
        format!("{:.2e} rad", f.report.max_err_rad)
    } else {
        format!("lost at t_ref = {:.3} s{}", f.report.duration_s, stop_text(f))
    }
}

pub(super) fn arm_conditions(f: &Finished, what: &str) -> String {
    let emu = if f.conditions.is_empty() { "emulated arm".to_string() } else { format!("emulated {}", f.conditions) };
    format!("{emu}; {what}")
}

/// The model check of a run (spring torque K(θ − q) of the elastic joints against the link-side
/// model, applied torque of the rigid ones), at control period `dt`.
pub(super) fn model_check(asm: &str, f: &Finished, dt: f64) -> Result<crate::identify::ModelCheck, String> {
    let loaded = catalog::load_assembly(asm, None).map_err(|e| format!("{asm}: {e}"))?;
    let model = crate::model::synthesis::synthesize(&loaded.modules).map_err(|e| format!("{asm}: {e}"))?.model;
    crate::identify::check_model(&model, &f.samples, dt).map_err(|e| format!("{asm}: {e}"))
}

pub(super) fn check_panel(label: &str, c: &crate::identify::ModelCheck, joints: std::ops::Range<usize>) -> PanelSpec {
    let series = (joints.start..c.joints.len().min(joints.end))
        .flat_map(|j| {
            let app: Vec<(f64, f64)> = c.t.iter().zip(&c.applied[j]).map(|(t, u)| (*t, *u)).collect();
            let pre: Vec<(f64, f64)> = c.t.iter().zip(&c.predicted[j]).map(|(t, u)| (*t, *u)).collect();
            [(format!("joint {} measured", j + 1), app), (format!("joint {} model", j + 1), pre)]
        })
        .collect();
    time_panel(label, false, series)
}

pub(super) fn fig4_6(ctx: &Ctx) -> Result<Outcome, String> {
    let mut panels = Vec::new();
    let mut rows = Vec::new();
    let mut cond = String::new();
    for asm in ["tum2r/A", "tum2r/B"] {
        let mut a = run_args(asm, ControllerKind::Idpb, "sin2");
        a.duration = if ctx.quick { Some(2.0) } else { None };
        let f = ctx.run(&a)?;
        cond = arm_conditions(&f, "combined ID/PB on the sin² moves, q̈ and q⁽³⁾ from the model (eqs. 4.38–4.39)");
        let c = model_check(asm, &f, 1e-3)?;
        panels.push(check_panel(&format!("τ_e = K(θ − q), {asm} [N·m]"), &c, 0..2));
        rows.push((
            asm,
            c.joints.iter().map(|j| j.relative).collect::<Vec<_>>(),
            c.max_relative(),
            completed(&f),
            f.report.max_err_rad,
            format!("{} --log RUN.mcap; modrob check-model --log RUN.mcap --assembly {asm}", run_command(&a)),
        ));
    }
    let worst = rows.iter().map(|r| r.2).fold(0.0, f64::max);
    let all_done = rows.iter().all(|r| r.3);
    let verdict = if !all_done {
        Verdict::DoesNotHold
    } else if worst <= 0.10 {
        Verdict::Holds
    } else if worst <= 0.20 {
        Verdict::HoldsInPart
    } else {
        Verdict::DoesNotHold
    };
    Ok(Outcome {
        panels,
        metrics: json!({"assemblies": rows.iter().map(|r| json!({"assembly": r.0, "relative_per_joint": r.1, "max_relative": r.2, "completed": r.3, "max_err_rad": r.4, "command": r.5})).collect::<Vec<_>>()}),
        measured: rows
            .iter()
            .map(|r| format!("{}: {} RMS relative", r.0, r.1.iter().map(|x| format!("{:.2} %", 100.0 * x)).collect::<Vec<_>>().join(" / ")))
            .collect::<Vec<_>>()
            .join("; "),
        verdict,
        reason: format!(
            "worst joint {:.2} % RMS(τ_e − τ̂)/RMS(τ_e) (holds at ≤ 10 %, in part ≤ 20 %); both runs completed: {all_done}",
            100.0 * worst
        ),
        conditions: format!("{cond}; tum2r/A and tum2r/B stand for assemblies (a) and (b); check-model's zero-phase filtered acceleration"),
    })
}

/// One run of Fig. 4.7: controller, payload (kg), arguments, result.
pub(super) type PayloadRun = (ControllerKind, f64, RunArgs, Rc<Finished>);

/// Fig. 4.7's observer: q̈ and q⁽³⁾ from the kinematic Kalman filter, as the thesis's experiments
/// used it (§4.8.1: "the use of the observer has been necessary"), on q, q̇ and eq. 4.38's q̈, with
/// the drives' 200 Hz velocity filter modelled in the q̇ row (`kkf_velocity_filter_hz`). c = 10⁴
/// is the one value for both laws: measured 2026-12-18 on the realistic tum2r/A (reality seed 1,
/// `modrob run --bus sim:tum2r/A --controller eid|idpb --trajectory sin2 --gains GAINS.toml`),
/// ID loses the arm at c = 100 … 5000 and tracks at 10⁴ (3.97e-2 rad), 2·10⁴ (4.28e-2) and 3·10⁴
/// (4.70e-2), ID/PB 7.6e-3 … 8.1e-3 rad for c = 3000 … 10⁴ and 1.15e-2 at 2·10⁴; with the model's
/// q̈, q⁽³⁾ (eqs. 4.38–4.39) ID reaches 0.32 rad on seed 1 and is lost on seeds 2 and 3 — its
/// q̈ = M⁻¹(K(θ − q) − n) turns the encoders' quantization into noise, as §4.7's observer
/// discussion says.
pub(super) const GAINS_FIG4_7: &str =
    "[elastic]\nobserver = \"kkf\"\nkkf_c = 1e4\nkkf_acceleration = true\nkkf_velocity_filter_hz = 200\n";

/// Fig. 4.7's runs: ID and ID/PB on tum2r/A, without and with a 2 kg payload, with the observer of
/// [`GAINS_FIG4_7`].
pub(super) fn fig4_7_runs(ctx: &Ctx) -> Result<Vec<PayloadRun>, String> {
    let mut v = Vec::new();
    for kg in [0.0, 2.0] {
        for c in [ControllerKind::Eid, ControllerKind::Idpb] {
            let mut a = run_args("tum2r/A", c, "sin2");
            a.duration = if ctx.quick { Some(2.0) } else { None };
            a.gains_inline = Some(Gains::from_toml(GAINS_FIG4_7).map_err(|e| format!("built-in gains: {e}"))?);
            if kg > 0.0 {
                a.payload = Some(kg);
            }
            let f = ctx.run(&a)?;
            v.push((c, kg, a, f));
        }
    }
    Ok(v)
}

pub(super) fn fig4_7(ctx: &Ctx) -> Result<Outcome, String> {
    let runs = fig4_7_runs(ctx)?;
    const OK_RAD: f64 = 0.05;
    let acceptable = |f: &Finished| completed(f) && f.report.max_err_rad <= OK_RAD;
    let unloaded = runs.iter().filter(|r| r.1 == 0.0).all(|r| acceptable(&r.3));
    let loaded = runs.iter().filter(|r| r.1 > 0.0).all(|r| acceptable(&r.3));
    let checks = [unloaded, loaded];
    let name = |c: ControllerKind| if c == ControllerKind::Eid { "ID" } else { "ID/PB" };
    let panel = |kg: f64, tau: bool| {
        let s = runs
            .iter()
            .filter(|r| r.1 == kg)
            .map(|r| (name(r.0).to_string(), if tau { tau_norm(&r.3.samples) } else { err_norm(&r.3.samples) }))
            .collect();
        if tau {
            time_panel(&format!("‖u‖, {kg} kg [N·m]"), false, s)
        } else {
            time_panel(&format!("‖e‖, {kg} kg [rad]"), true, s)
        }
    };
    Ok(Outcome {
        panels: vec![panel(0.0, false), panel(2.0, false), panel(0.0, true), panel(2.0, true)],
        metrics: json!({"acceptable_rad": OK_RAD, "gains_toml": GAINS_FIG4_7, "runs": runs.iter().map(|r| json!({"controller": r.0.name(), "payload_kg": r.1, "completed": completed(&r.3), "max_err_rad": r.3.report.max_err_rad, "duration_s": r.3.report.duration_s, "halted": r.3.report.halted, "unstable_at_s": r.3.report.unstable_at_s, "command": run_command(&r.2)})).collect::<Vec<_>>()}),
        measured: runs.iter().map(|r| format!("{} {} kg: {}", name(r.0), r.1, result_text(&r.3))).collect::<Vec<_>>().join("; "),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: both complete with max ‖e‖ ≤ {OK_RAD} rad without payload ({unloaded}) and with the unmodelled 2 kg ({loaded})"
        ),
        conditions: arm_conditions(
            &runs[0].3,
            "tum2r/A (assembly (a)), sin² moves, §4.7.3's gains, q̈ and q⁽³⁾ from the kinematic Kalman filter as in the thesis (c = 10⁴, on q, q̇ and eq. 4.38's q̈, the drives' 200 Hz velocity filter modelled: GAINS.toml in the metrics)",
        ),
    })
}

pub(super) fn tab4_3(ctx: &Ctx) -> Result<Outcome, String> {
    let calls = if ctx.quick { 20_000 } else { 100_000 };
    let (n, res) = crate::cli::bench::measure("tum2r/A", calls).map_err(|e| e.to_string())?;
    let get = |k: &str| res.iter().find(|r| r.0 == k).map(|r| r.1).ok_or(format!("bench has no {k}"));
    let (nea, kkf, model) = (get("nea")?, get("control_cycle_idpb")?, get("control_cycle_idpb_model")?);
    let runs = fig4_7_runs(ctx)?;
    let loop_of = |c: ControllerKind| runs.iter().find(|r| r.0 == c && r.1 == 0.0).map(|r| r.3.clone()).ok_or("no run");
    let (id, hy) = (loop_of(ControllerKind::Eid)?, loop_of(ControllerKind::Idpb)?);
    // The thesis: mean 5.3·10⁻⁵ s, max 1.45·10⁻⁴ s per output (1 ms period).
    let checks = [
        kkf * 1e-3 <= 53.9 && model * 1e-3 <= 53.9,
        id.report.compute_us_max <= 144.9 && hy.report.compute_us_max <= 144.9,
    ];
    Ok(Outcome {
        panels: vec![PanelSpec {
            x_label: "algorithm (1 nea, 2 ID/PB cycle with KKF, 3 ID/PB cycle with eqs. 4.38–4.39)".into(),
            y_label: "median ns per call".into(),
            log_y: false,
            series: vec![("tum2r/A".into(), vec![(1.0, nea), (2.0, kkf), (3.0, model)])],
        }],
        metrics: json!({"dof": n, "calls": calls, "ns_per_call": res.iter().map(|r| (r.0.to_string(), r.1)).collect::<std::collections::BTreeMap<_, _>>(), "loop_us": {"eid_mean": id.report.compute_us_mean, "eid_max": id.report.compute_us_max, "idpb_mean": hy.report.compute_us_mean, "idpb_max": hy.report.compute_us_max}}),
        measured: format!(
            "ID/PB cycle {:.2} µs (KKF) / {:.2} µs (model); in the 1 kHz loop ID mean {:.1} max {:.1} µs, ID/PB mean {:.1} max {:.1} µs",
            kkf * 1e-3,
            model * 1e-3,
            id.report.compute_us_mean,
            id.report.compute_us_max,
            hy.report.compute_us_mean,
            hy.report.compute_us_max
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "checks: bench medians ≤ the thesis's mean 53.9 µs ({}), the loop's worst host cycle (fig4.7's unloaded runs) ≤ its max 144.9 µs ({}); the bench has no ID cycle, the loop compares both",
            checks[0], checks[1]
        ),
        conditions: "this 2-core machine, release build, wall clock; tum2r/A (2 DOF); the loop's max includes the whole host cycle and scheduling noise".into(),
    })
}

pub(super) fn fig4_9(ctx: &Ctx) -> Result<Outcome, String> {
    // The closed-loop test runs the feedforward/feedback tracker, which tracks all of b2.
    let mut a = run_args("mixed7", ControllerKind::FfwdFbk, "b2");
    a.rate = MIXED_RATE_HZ;
    a.duration = ctx.quick.then_some(4.0);
    let f = ctx.run(&a)?;
    let c = model_check("mixed7", &f, 1.0 / a.rate)?;
    let rel: Vec<f64> = c.joints.iter().map(|j| j.relative).collect();
    let rms: Vec<f64> = c.joints.iter().map(|j| j.rms_applied).collect();
    // The wrist's torques are tenths of a N·m or less, where a relative error measures the noise
    // floor: joints with RMS τ ≥ 1 N·m are judged relatively, the others by their absolute misfit.
    const LOADED_NM: f64 = 1.0;
    const SMALL_DIFF_NM: f64 = 0.1;
    let worst = c.joints.iter().filter(|j| j.rms_applied >= LOADED_NM).map(|j| j.relative).fold(0.0, f64::max);
    let small_diff = c.joints.iter().filter(|j| j.rms_applied < LOADED_NM).map(|j| j.rms_diff).fold(0.0, f64::max);
    let checks = [completed(&f), worst <= 0.10, small_diff <= SMALL_DIFF_NM];
    let verdict = Verdict::from_checks(&checks);
    Ok(Outcome {
        panels: vec![
            check_panel("measured τ_e vs model, mixed7 joints 1–4 [N·m]", &c, 0..4),
            check_panel("measured τ_e vs model, mixed7 joints 5–7 [N·m]", &c, 4..7),
        ],
        metrics: json!({"relative_per_joint": rel, "rms_measured_per_joint": rms, "rms_diff_per_joint": c.joints.iter().map(|j| j.rms_diff).collect::<Vec<_>>(), "max_relative": c.max_relative(), "max_relative_loaded": worst, "max_rms_diff_unloaded": small_diff, "completed": completed(&f), "max_err_rad": f.report.max_err_rad, "command": format!("{} --log RUN.mcap; modrob check-model --log RUN.mcap --assembly mixed7", run_command(&a))}),
        measured: format!(
            "RMS relative error per joint {} (of RMS τ {} N·m); tracking {}",
            rel.iter().map(|x| format!("{:.1} %", 100.0 * x)).collect::<Vec<_>>().join(", "),
            rms.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(", "),
            result_text(&f)
        ),
        verdict,
        reason: format!(
            "checks: run completed ({}); joints with RMS τ ≥ {LOADED_NM} N·m within 10 % RMS(τ − τ̂)/RMS(τ) (worst {:.1} %: {}); the lightly loaded others within {SMALL_DIFF_NM} N·m RMS(τ − τ̂) (worst {small_diff:.3} N·m: {})",
            checks[0],
            100.0 * worst,
            checks[1],
            checks[2]
        ),
        conditions: arm_conditions(
            &f,
            &format!("mixed7 at {MIXED_RATE_HZ} Hz (MIXED_RATE_HZ in host/src/reproduce/ch4/arm.rs), feedforward/feedback tracker on Tab. B.2 (4 s of it quick)"),
        ),
    })
}

pub(super) const GAINS_4_55: &str = "[idpb]\neq_4_55 = true\n[ffwd_idpb]\neq_4_55 = true\n[epd]\neq_4_55 = true\n";

/// The rate of the mixed arm's runs, Hz. Since an elastic joint sends one 16-byte CAN FD frame
/// 1 kHz fits the emulated bus (`modrob bus-budget --modules 8 --joints 7 --elastic-joints 7
/// --fd-data-bitrate 5000000`: 1203 Hz at 75 % load; the runs load it 66 %). Measured 2026-12-18
/// (`modrob reproduce --only fig4.9 fig4.11 fig4.12 fig4.13`): at 500 Hz ffwd-ID/PB and the
/// reduced PD lose the arm in the first 0.2–1.2 s of every run; at 1 kHz ffwd-ID/PB completes
/// all five of its runs, and ID/PB tracks Tab. B.2 at 2.3e-2 rad instead of 4.5e-2. 1 kHz needs
/// the wrist's link damping (`host/catalogs/mixed7.toml`): with undamped 21 000 N·m/rad springs
/// the wrist roll's link mode rang until joint 7's velocity limit stopped four runs.
pub(super) const MIXED_RATE_HZ: f64 = 1000.0;

pub(super) fn mixed_args(c: ControllerKind, trajectory: &str, ctx: &Ctx, quick_s: f64) -> Result<RunArgs, String> {
    let mut a = run_args("mixed7", c, trajectory);
    a.rate = MIXED_RATE_HZ;
    a.duration = if ctx.quick { Some(quick_s) } else { None };
    a.gains_inline = Some(Gains::from_toml(GAINS_4_55).map_err(|e| format!("built-in gains: {e}"))?);
    Ok(a)
}

pub(super) const MIXED_OK_RAD: f64 = 0.1;

/// What loses the mixed arm's runs (measured 2026-12-18 with `modrob scenario e7m --controller C
/// --delay`: mixed7 on the §4.7.1 bed with the runs' rate and the bus's delay, exact model and
/// sensors, the records' friction; guarded in `host/tests/scenario_elastic.rs`).
pub(super) const MIXED_LIMIT: &str = "bus-free with the exact model at the runs' 1 kHz and one-period delay (modrob scenario e7m --delay), ID/PB (9.9e-3 rad) and ffwd-ID/PB (9.4e-3 rad) hold mixed7 but the reduced PD diverges at 1.6 s (§4.8.2's u_PD, every link-side model term removed: a PD on the link error through the springs; hung from the ceiling, where q = 0 is a stable equilibrium, mixed7 still loses joint 3 under it on the emulated bus); the emulated bus adds quantized encoders and differenced velocities filtered at 200 Hz";

pub(super) fn mixed_name(c: ControllerKind) -> &'static str {
    match c {
        ControllerKind::Idpb => "ID/PB",
        ControllerKind::FfwdIdpb => "ffwd-ID/PB",
        ControllerKind::Epd => "PD",
        _ => c.name(),
    }
}

/// Runs `(label, args)` and judges every one: completed with max ‖e‖ ≤ 0.1 rad.
pub(super) fn mixed_outcome(
    ctx: &Ctx,
    runs: Vec<(String, RunArgs)>,
    what: &str,
    extra_commands: &[String],
) -> Result<Outcome, String> {
    let mut done = Vec::new();
    for (label, a) in runs {
        let f = ctx.run(&a)?;
        done.push((label, a, f));
    }
    let ok: Vec<bool> = done.iter().map(|r| completed(&r.2) && r.2.report.max_err_rad <= MIXED_OK_RAD).collect();
    let panels = vec![
        time_panel("‖e‖ [rad]", true, done.iter().map(|r| (r.0.clone(), err_norm(&r.2.samples))).collect()),
        time_panel("‖τ‖ [N·m]", false, done.iter().map(|r| (r.0.clone(), tau_norm(&r.2.samples))).collect()),
    ];
    let mut commands: Vec<String> = done.iter().map(|r| run_command(&r.1)).collect();
    commands.extend(extra_commands.iter().cloned());
    Ok(Outcome {
        panels,
        metrics: json!({"acceptable_rad": MIXED_OK_RAD, "runs": done.iter().map(|r| json!({"run": r.0, "completed": completed(&r.2), "max_err_rad": r.2.report.max_err_rad, "duration_s": r.2.report.duration_s, "halted": r.2.report.halted, "unstable_at_s": r.2.report.unstable_at_s, "saturated_cycles": r.2.report.saturated_cycles})).collect::<Vec<_>>(), "gains_toml": GAINS_4_55, "commands": commands}),
        measured: done.iter().map(|r| format!("{}: {}", r.0, result_text(&r.2))).collect::<Vec<_>>().join("; "),
        verdict: Verdict::from_checks(&ok),
        reason: format!(
            "{} of {} runs complete with max ‖e‖ ≤ {MIXED_OK_RAD} rad (the check per run); a lost run was stopped by the supervision (‖e‖ > 0.5 rad) or a drive's limit (emergency 0x8612); {MIXED_LIMIT}",
            ok.iter().filter(|x| **x).count(),
            ok.len()
        ),
        conditions: arm_conditions(&done[0].2, what),
    })
}

pub(super) fn fig4_11(ctx: &Ctx) -> Result<Outcome, String> {
    let runs = [ControllerKind::Idpb, ControllerKind::FfwdIdpb, ControllerKind::Epd]
        .into_iter()
        .map(|c| Ok((mixed_name(c).to_string(), mixed_args(c, "b2", ctx, 2.0)?)))
        .collect::<Result<Vec<_>, String>>()?;
    let mut runs = runs;
    // The same ID/PB run on the ideal emulator (no reality gap, no noise): does the arm's
    // realism lose it?
    let mut ideal = mixed_args(ControllerKind::Idpb, "b2", ctx, 2.0)?;
    ideal.emu.ideal = true;
    runs.push(("ID/PB, ideal emulator".to_string(), ideal));
    mixed_outcome(
        ctx,
        runs,
        &format!("mixed7 at {MIXED_RATE_HZ} Hz, Tab. B.2 (fast), eq. 4.55's gains, q̈ and q⁽³⁾ from the model; the last run on the ideal emulator"),
        &[],
    )
}

pub(super) fn fig4_12(ctx: &Ctx) -> Result<Outcome, String> {
    let mut runs = Vec::new();
    // Under --quick the lightest and the heaviest payload only.
    let payloads: &[f64] = if ctx.quick { &[0.0, 4.0] } else { &[0.0, 2.0, 4.0] };
    for &kg in payloads {
        for c in [ControllerKind::Idpb, ControllerKind::FfwdIdpb] {
            let mut a = mixed_args(c, "b3", ctx, 2.0)?;
            if kg > 0.0 {
                a.payload = Some(kg);
            }
            runs.push((format!("{} {kg} kg", mixed_name(c)), a));
        }
    }
    mixed_outcome(
        ctx,
        runs,
        &format!("mixed7 at {MIXED_RATE_HZ} Hz, Tab. B.3 (slower), payloads 0 / 2 / 4 kg unknown to the controller, eq. 4.55's gains"),
        &[],
    )
}

pub(super) fn fig4_13(ctx: &Ctx) -> Result<Outcome, String> {
    // Tab. B.4 lasts 20 s: full Λ to 8 s, 75 % from 8 s, 50 % from 14 s (2 s quick: 0.7 s, 1.4 s).
    let (t1, t2) = if ctx.quick { (0.7, 1.4) } else { (8.0, 14.0) };
    let text = format!("time_s,gain,factor\n{t1},lambda,0.75\n{t2},lambda,0.5\n");
    let path = std::env::temp_dir().join(format!("modrob-reproduce-fig4.13-{}.csv", std::process::id()));
    std::fs::write(&path, &text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut runs = Vec::new();
    for c in [ControllerKind::FfwdIdpb, ControllerKind::Epd] {
        let mut a = mixed_args(c, "b4", ctx, 2.0)?;
        a.gain_schedule = Some(path.clone());
        runs.push((mixed_name(c).to_string(), a));
    }
    let out = mixed_outcome(
        ctx,
        runs.clone(),
        &format!(
            "mixed7 at {MIXED_RATE_HZ} Hz, Tab. B.4 (sawing), eq. 4.55's gains, Λ × 0.75 from {t1} s and × 0.5 from {t2} s"
        ),
        &[format!("--gain-schedule SCHEDULE.csv with: {}", text.replace('\n', "; "))],
    );
    // The thesis's measure: the error's peak-to-peak oscillation in each phase (its ffwd-ID/PB
    // 0.046 → 0.065 rad, PD 0.128 → 0.205 rad). The runs are cached: no second run.
    let phases = [(0.5, t1), (t1, t2), (t2, f64::INFINITY)];
    let mut pp_all = Vec::new();
    let result = out.and_then(|mut o| {
        for (label, a) in &runs {
            let f = ctx.run(a)?;
            if completed(&f) {
                let pp = phases.map(|(lo, hi)| peak_to_peak(&f.samples, lo, hi));
                o.measured += &format!(
                    "; {label} peak-to-peak joint error at Λ × 1 / 0.75 / 0.5: {:.3} / {:.3} / {:.3} rad",
                    pp[0], pp[1], pp[2]
                );
                pp_all.push(
                    json!({"run": label, "phases_s": phases.map(|p| [p.0, p.1.min(1e9)]), "peak_to_peak_rad": pp}),
                );
            }
        }
        o.metrics["peak_to_peak"] = json!(pp_all);
        Ok(o)
    });
    let _ = std::fs::remove_file(&path);
    result
}

/// The largest peak-to-peak tracking error of any joint, max_j (max e_j − min e_j), over the
/// samples with `lo ≤ t < hi` (s), rad; 0 without samples.
fn peak_to_peak(samples: &[crate::telemetry::Sample], lo: f64, hi: f64) -> f64 {
    let window: Vec<&crate::telemetry::Sample> = samples.iter().filter(|s| s.t >= lo && s.t < hi).collect();
    let n = window.first().map_or(0, |s| s.n);
    (0..n)
        .map(|j| {
            let (mn, mx) =
                window.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(s.e[j]), b.max(s.e[j])));
            mx - mn
        })
        .fold(0.0, f64::max)
}
