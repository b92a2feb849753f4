//! Chapter 2's experiments (§2.6), all on the emulated bus through `modrob run`: the model check
//! (Fig. 2.13), ID vs PB over the kit assemblies (Figs. 2.14, 2.15), adaptive friction
//! compensation (Fig. 2.16), model-based control vs decentralized PID as the assembly grows
//! (Fig. 2.17), task-space CLIK on four assemblies (Figs. 2.18–2.21) and the §2.6.4 execution
//! time. The kit assemblies I–VI stand for the thesis's Fig. 2.11; the task-space figures need six
//! joints, so kit/III-6 and kit/IV-6 stand for III and IV there (`TaskSetup`).
//!
//! Every arm is the realistic emulated one (reality gap seeded by `--seed`, encoder noise 0.5
//! counts, differenced velocities) unless an experiment says otherwise.

use super::{err_norm, run_command, tau_norm, time_panel, Ctx, Experiment, Outcome, Verdict};
use crate::cli::run_cmd::{Finished, GuessArg, RunArgs};
use crate::control::factory::ControllerKind;
use crate::control::gains::Gains;
use crate::coordinator::bus::BusSpec;
use crate::model::catalog;
use crate::telemetry::plot::PanelSpec;
use serde_json::json;
use std::rc::Rc;

/// The kit assemblies standing for the thesis's I–VI (Fig. 2.11).
const KIT: [&str; 6] = ["kit/I", "kit/II", "kit/III", "kit/IV", "kit/V", "kit/VI"];

fn args(assembly: &str, c: ControllerKind, ctx: &Ctx, full_s: Option<f64>, quick_s: f64) -> RunArgs {
    let mut a = RunArgs::new(BusSpec::Sim(assembly.into()), c);
    a.duration = if ctx.quick { Some(quick_s) } else { full_s };
    a.keep_samples = true;
    a
}

fn gains(toml: &str) -> Result<Gains, String> {
    Gains::from_toml(toml).map_err(|e| format!("built-in gains {toml:?}: {e}"))
}

fn conditions(f: &Finished) -> String {
    if f.conditions.is_empty() {
        "emulated arm".into()
    } else {
        format!("emulated {}; CAN FD 1/5 Mbit/s, 1 kHz", f.conditions)
    }
}

/// Max ‖e‖ after 0.5 s of a run, rad; a run stopped as unstable counts as its threshold or more.
fn max_err(f: &Finished) -> f64 {
    f.report.max_err_rad
}

/// Whether the run tracked to its end (not stopped unstable or halted).
fn completed(f: &Finished) -> bool {
    f.report.unstable_at_s.is_none() && f.report.halted.is_none()
}

/// The chapter's experiments in the thesis's order.
pub fn experiments() -> Vec<Experiment> {
    vec![
        Experiment {
            id: "fig2.13",
            title: "Verification of the automatically generated models, assemblies I–VI",
            claim: "The torque the synthesized model predicts from measured motion matches the applied torque on every assembly.",
            cost_s: 20.0,
            run: fig2_13,
        },
        Experiment {
            id: "fig2.14",
            title: "Tracking error of ID vs PB for different assemblies",
            claim: "The tracking error is remarkably insensitive to the assembly, and PB performs better than ID.",
            cost_s: 40.0,
            run: fig2_14,
        },
        Experiment {
            id: "fig2.15",
            title: "Torque commands of ID vs PB in the runs of Fig. 2.14",
            claim: "With the chosen gains ID and PB amplify measurement noise into the torque command similarly (a fair comparison).",
            cost_s: 1.0,
            run: fig2_15,
        },
        Experiment {
            id: "fig2.16",
            title: "Adaptive friction compensation: PB vs PBAFC from a zero friction guess",
            claim: "PBAFC reduces the norm of the tracking error over time when started from a wrong (zero) friction guess.",
            cost_s: 25.0,
            run: fig2_16,
        },
        Experiment {
            id: "fig2.17",
            title: "ID, PBAFC and decentralized PID on assemblies I, II, III",
            claim: "Model-based controllers stay insensitive to the assembly while the untuned decentralized PIDs degrade dramatically, up to instability.",
            cost_s: 30.0,
            run: fig2_17,
        },
        task_experiment("fig2.18", "Task-space tracking (whiteboard), assembly III (kit/III-6)", fig2_18),
        task_experiment("fig2.19", "Task-space tracking (whiteboard), assembly IV (kit/IV-6)", fig2_19),
        task_experiment("fig2.20", "Task-space tracking (whiteboard), assembly V", fig2_20),
        task_experiment("fig2.21", "Task-space tracking (whiteboard), assembly VI", fig2_21),
        Experiment {
            id: "timing2.6.4",
            title: "Execution time of the model-based control command (§2.6.4)",
            claim: "Computing the model-based control commands takes less than 50 µs per cycle.",
            cost_s: 5.0,
            run: timing_2_6_4,
        },
    ]
}

/// A joint whose RMS applied torque is below this share of the assembly's largest carries too
/// little torque for a relative error to mean anything (a light wrist joint: a few hundredths
/// of a N·m of friction mismatch is "950 %").
const SMALL_JOINT_SHARE: f64 = 0.05;

fn fig2_13(ctx: &Ctx) -> Result<Outcome, String> {
    use crate::identify::check_model;
    let mut rows = Vec::new();
    let mut panels = Vec::new();
    let mut cond = String::new();
    let mut commands = Vec::new();
    for asm in KIT {
        let loaded = catalog::load_assembly(asm, None).map_err(|e| format!("{asm}: {e}"))?;
        let model = crate::model::synthesis::synthesize(&loaded.modules).map_err(|e| format!("{asm}: {e}"))?.model;
        let mut worst = [0.0; 2];
        let mut per_joint = Vec::new();
        for (k, ideal) in [false, true].into_iter().enumerate() {
            let mut a = args(asm, ControllerKind::Pb, ctx, None, 2.0);
            a.emu.ideal = ideal;
            let f = ctx.run(&a)?;
            if !ideal {
                cond = conditions(&f);
            }
            commands.push(format!(
                "{} --log RUN.mcap; modrob check-model --log RUN.mcap --assembly {asm}",
                run_command(&a)
            ));
            let c = check_model(&model, &f.samples, 1e-3).map_err(|e| format!("{asm}: {e}"))?;
            let big = c.joints.iter().map(|j| j.rms_applied).fold(0.0, f64::max);
            worst[k] = c
                .joints
                .iter()
                .filter(|j| j.rms_applied >= SMALL_JOINT_SHARE * big)
                .map(|j| j.relative)
                .fold(0.0, f64::max);
            per_joint.push(
                c.joints
                    .iter()
                    .map(|j| json!({"relative": j.relative, "rms_applied": j.rms_applied}))
                    .collect::<Vec<_>>(),
            );
            if asm == "kit/III" && !ideal {
                // The thesis plots applied vs predicted torque; one assembly's joints as an example.
                let series = (0..c.joints.len().min(3))
                    .flat_map(|j| {
                        let app: Vec<(f64, f64)> = c.t.iter().zip(&c.applied[j]).map(|(t, u)| (*t, *u)).collect();
                        let pre: Vec<(f64, f64)> = c.t.iter().zip(&c.predicted[j]).map(|(t, u)| (*t, *u)).collect();
                        [(format!("joint {} applied", j + 1), app), (format!("joint {} predicted", j + 1), pre)]
                    })
                    .collect();
                panels.push(time_panel("τ, kit/III, realistic arm [N·m]", false, series));
            }
        }
        rows.push((asm, worst[0], worst[1], per_joint));
    }
    let bar = |k: usize, name: &str| -> (String, Vec<(f64, f64)>) {
        (
            name.into(),
            rows.iter().enumerate().map(|(i, r)| ((i + 1) as f64, 100.0 * if k == 0 { r.1 } else { r.2 })).collect(),
        )
    };
    panels.insert(
        0,
        PanelSpec {
            x_label: "assembly I … VI".into(),
            y_label: "largest RMS(u − û)/RMS(u) [%]".into(),
            log_y: false,
            series: vec![bar(0, "realistic arm"), bar(1, "ideal arm (plant = records)")],
        },
    );
    let worst_real = rows.iter().map(|r| r.1).fold(0.0, f64::max);
    let worst_ideal = rows.iter().map(|r| r.2).fold(0.0, f64::max);
    // The thesis judges by eye ("significantly good model matching"). Ours: the synthesis itself
    // must be exact (ideal arm ≤ 5 %), and the model must match the realistic arm within 10 %.
    let checks = [worst_ideal <= 0.05, worst_real <= 0.10];
    Ok(Outcome {
        panels,
        metrics: json!({
            "assemblies": rows.iter().map(|r| json!({"assembly": r.0, "worst_realistic": r.1, "worst_ideal": r.2, "joints_realistic_then_ideal": r.3})).collect::<Vec<_>>(),
            "worst_realistic": worst_real, "worst_ideal": worst_ideal,
            "small_joint_share": SMALL_JOINT_SHARE,
            "commands": commands,
        }),
        measured: format!(
            "largest relative torque error, realistic: {}; ideal: {}",
            rows.iter().map(|r| format!("{:.1} %", 100.0 * r.1)).collect::<Vec<_>>().join(", "),
            rows.iter().map(|r| format!("{:.1} %", 100.0 * r.2)).collect::<Vec<_>>().join(", ")
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "synthesis exact to {:.1} % on the ideal arm (≤ 5 %); {:.1} % on the realistic arm (≤ 10 %), whose masses ±5 %, inertias ±10 %, friction ±20 % differ from the records",
            100.0 * worst_ideal,
            100.0 * worst_real
        ),
        conditions: format!("{cond}; and the ideal arm; PB tracking Tab. B.1; check-model's zero-phase filtered acceleration; joints below {:.0} % of the largest RMS torque left out", 100.0 * SMALL_JOINT_SHARE),
    })
}

/// Reference time of a `--quick` run of Figs. 2.14/2.15, s.
const QUICK_2_14_S: f64 = 2.5;

/// An assembly's ID run and PB run.
type IdPbRun = (&'static str, Rc<Finished>, Rc<Finished>);

/// The runs of Figs. 2.14/2.15: ID (ω_n = 35, ζ = 0.65) and PB (K_r = Λ = 42·diag(1,1,1,1,½,½)),
/// the §2.6.4 gains (the defaults), on every kit assembly.
fn id_pb_runs(ctx: &Ctx) -> Result<Vec<IdPbRun>, String> {
    KIT.iter()
        .map(|asm| {
            let id = ctx.run(&args(asm, ControllerKind::Id, ctx, None, QUICK_2_14_S))?;
            let pb = ctx.run(&args(asm, ControllerKind::Pb, ctx, None, QUICK_2_14_S))?;
            Ok((*asm, id, pb))
        })
        .collect()
}

fn fig2_14(ctx: &Ctx) -> Result<Outcome, String> {
    let runs = id_pb_runs(ctx)?;
    let mut id_series = Vec::new();
    let mut pb_series = Vec::new();
    for (asm, id, pb) in &runs {
        id_series.push((format!("ID {asm}"), err_norm(&id.samples)));
        pb_series.push((format!("PB {asm}"), err_norm(&pb.samples)));
    }
    let id_max: Vec<f64> = runs.iter().map(|r| max_err(&r.1)).collect();
    let pb_max: Vec<f64> = runs.iter().map(|r| max_err(&r.2)).collect();
    let pb_better = id_max.iter().zip(&pb_max).filter(|(i, p)| p < i).count();
    let spread = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max) / v.iter().cloned().fold(f64::INFINITY, f64::min);
    let (sid, spb) = (spread(&id_max), spread(&pb_max));
    let all_done = runs.iter().all(|r| completed(&r.1) && completed(&r.2));
    // "Insensitive": max ‖e‖ within a factor 3 across I–VI; "better": PB below ID on every one.
    let checks = [all_done && spb <= 3.0, pb_better == runs.len()];
    Ok(Outcome {
        panels: vec![time_panel("‖e‖ ID [rad]", true, id_series), time_panel("‖e‖ PB [rad]", true, pb_series)],
        metrics: json!({
            "assemblies": KIT,
            "id_max_err_rad": id_max, "pb_max_err_rad": pb_max,
            "id_spread": sid, "pb_spread": spb,
            "pb_better_on": pb_better,
            "commands": runs.iter().flat_map(|r| [run_command(&args(r.0, ControllerKind::Id, ctx, None, QUICK_2_14_S)), run_command(&args(r.0, ControllerKind::Pb, ctx, None, QUICK_2_14_S))]).collect::<Vec<_>>(),
        }),
        measured: format!(
            "max ‖e‖ ID {}; PB {} rad (spread ×{sid:.1} / ×{spb:.1})",
            fmt_list(&id_max),
            fmt_list(&pb_max)
        ),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "PB below ID on {pb_better} of {} assemblies; PB's max ‖e‖ varies ×{spb:.1} across I–VI (insensitive: ≤ ×3)",
            runs.len()
        ),
        conditions: format!("{}; Tab. B.1; ID ω_n = 35, ζ = 0.65; PB K_r = Λ = 42·diag(1,1,1,1,½,½)", conditions(&runs[0].1)),
    })
}

fn fig2_15(ctx: &Ctx) -> Result<Outcome, String> {
    let runs = id_pb_runs(ctx)?;
    // Noise amplification: RMS of the command's sample-to-sample change, N·m per sample.
    let roughness = |f: &Finished| {
        let s = &f.samples;
        let n = s.len().saturating_sub(1).max(1);
        let sum: f64 =
            s.windows(2).map(|w| (0..w[0].n).map(|j| (w[1].tau[j] - w[0].tau[j]).powi(2)).sum::<f64>()).sum();
        (sum / n as f64).sqrt()
    };
    let id_r: Vec<f64> = runs.iter().map(|r| roughness(&r.1)).collect();
    let pb_r: Vec<f64> = runs.iter().map(|r| roughness(&r.2)).collect();
    let ratio: Vec<f64> = id_r.iter().zip(&pb_r).map(|(i, p)| p / i).collect();
    let similar = ratio.iter().filter(|r| (0.33..=3.0).contains(*r)).count();
    let (asm, id, pb) = &runs[2];
    Ok(Outcome {
        panels: vec![
            time_panel(&format!("‖τ‖ ID, {asm} [N·m]"), false, vec![("ID".into(), tau_norm(&id.samples))]),
            time_panel(&format!("‖τ‖ PB, {asm} [N·m]"), false, vec![("PB".into(), tau_norm(&pb.samples))]),
        ],
        metrics: json!({"assemblies": KIT, "id_tau_step_rms": id_r, "pb_tau_step_rms": pb_r, "pb_over_id": ratio}),
        measured: format!("RMS ‖Δτ‖ per sample PB/ID: {}", fmt_list(&ratio)),
        verdict: Verdict::from_checks(&[similar == runs.len(), similar > 0]),
        reason: format!(
            "the command's sample-to-sample roughness of PB is within ×3 of ID's on {similar} of {} assemblies",
            runs.len()
        ),
        conditions: format!("the runs of fig2.14 ({})", conditions(id)),
    })
}

fn fig2_16(ctx: &Ctx) -> Result<Outcome, String> {
    // §2.6.4: "a roughly-tuned" PB, K_r = Λ = 30 I, K_Δβ = I, friction guess zero.
    let toml = "[pb]\nk = 30.0\nweighted = false\n[pbafc]\nk_viscous = 1.0\nk_coulomb = 1.0\n";
    let g = gains(toml)?;
    let mk = |c| {
        // Quick: one pass of Tab. B.1 (its thirds are different motions, so the ratio says less).
        let mut a = args("lwa4p", c, ctx, None, 18.0);
        a.duration = None;
        a.friction_guess = GuessArg::Zero;
        a.repeat = if ctx.quick { 1 } else { 3 };
        a.gains_inline = Some(g.clone());
        a
    };
    let (pa, aa) = (mk(ControllerKind::Pb), mk(ControllerKind::Pbafc));
    let pb = ctx.run(&pa)?;
    let afc = ctx.run(&aa)?;
    let thirds = |f: &Finished| (f.report.err_first_third_rad, f.report.err_last_third_rad);
    let (a0, a1) = thirds(&afc);
    let (a0, a1) = (a0.ok_or("PBAFC run without error thirds")?, a1.ok_or("PBAFC run without error thirds")?);
    let rms = |f: &Finished, from: f64, to: f64| {
        let v: Vec<f64> = f.samples.iter().filter(|s| s.t >= from && s.t < to).map(|s| s.err_norm().powi(2)).collect();
        (v.iter().sum::<f64>() / v.len().max(1) as f64).sqrt()
    };
    let t_end = pb.samples.last().map_or(0.0, |s| s.t);
    let (p0, p1) = (rms(&pb, 0.5, t_end / 3.0), rms(&pb, 2.0 * t_end / 3.0, t_end));
    let afc_ratio = a1 / a0;
    let pb_ratio = p1 / p0.max(1e-12);
    let checks = [afc_ratio < 0.8, a1 < p1];
    Ok(Outcome {
        panels: vec![time_panel(
            "‖e‖ [rad]",
            true,
            vec![("PB".into(), err_norm(&pb.samples)), ("PBAFC".into(), err_norm(&afc.samples))],
        )],
        metrics: json!({
            "pbafc_rms_first_third": a0, "pbafc_rms_last_third": a1, "pbafc_ratio": afc_ratio,
            "pb_rms_first_third": p0, "pb_rms_last_third": p1, "pb_ratio": pb_ratio,
            "gains_toml": toml, "commands": [run_command(&pa), run_command(&aa)],
        }),
        measured: format!("RMS ‖e‖ last/first third: PBAFC {afc_ratio:.2}, PB {pb_ratio:.2}; last third PBAFC {a1:.2e} vs PB {p1:.2e} rad"),
        verdict: Verdict::from_checks(&checks),
        reason: format!(
            "PBAFC's error falls to {:.0} % of its first third (reduction: < 80 %) and ends {} PB's",
            100.0 * afc_ratio,
            if a1 < p1 { "below" } else { "above" }
        ),
        conditions: format!(
            "{}; lwa4p, Tab. B.1 ×{}; friction guess β = 0; K_r = Λ = 30 I, K_Δβ = I",
            conditions(&pb),
            pa.repeat
        ),
    })
}

fn fig2_17(ctx: &Ctx) -> Result<Outcome, String> {
    // §2.6.4: ω_n = 50, ζ = 0.65 for ID and the PIDs; PBAFC K_r = Λ = 50 I, K_Δβ = I.
    let toml = "[id]\nomega_n = 50.0\nzeta = 0.65\n[pid]\nomega_n = 50.0\nzeta = 0.65\n[pb]\nk = 50.0\nweighted = false\n[pbafc]\nk_viscous = 1.0\nk_coulomb = 1.0\n";
    let g = gains(toml)?;
    let mut panels = Vec::new();
    let mut table = Vec::new();
    let mut commands = Vec::new();
    let mut cond = String::new();
    for c in [ControllerKind::Id, ControllerKind::Pbafc, ControllerKind::Pid] {
        let mut series = Vec::new();
        let mut errs = Vec::new();
        for asm in &KIT[..3] {
            let mut a = args(asm, c, ctx, None, 3.0);
            a.gains_inline = Some(g.clone());
            let f = ctx.run(&a)?;
            cond = conditions(&f);
            commands.push(run_command(&a));
            series.push((asm.to_string(), err_norm(&f.samples)));
            errs.push((max_err(&f), completed(&f)));
        }
        panels.push(time_panel(&format!("‖e‖ {} [rad]", c.name()), true, series));
        table.push((c.name(), errs));
    }
    let growth = |errs: &[(f64, bool)]| errs[2].0 / errs[0].0;
    let model_based_ok = table[..2].iter().all(|(_, e)| e.iter().all(|x| x.1) && growth(e) <= 3.0);
    let pid = &table[2].1;
    let pid_degrades = pid.iter().any(|x| !x.1) || growth(pid) > 3.0;
    let fmt = |e: &[(f64, bool)]| {
        e.iter()
            .map(|(v, ok)| if *ok { format!("{v:.2e}") } else { format!("{v:.2e} (stopped)") })
            .collect::<Vec<_>>()
            .join(", ")
    };
    Ok(Outcome {
        panels,
        metrics: json!({
            "assemblies": &KIT[..3],
            "controllers": table.iter().map(|(n, e)| json!({"controller": n, "max_err_rad": e.iter().map(|x| x.0).collect::<Vec<_>>(), "completed": e.iter().map(|x| x.1).collect::<Vec<_>>()})).collect::<Vec<_>>(),
            "gains_toml": toml, "commands": commands,
        }),
        measured: format!(
            "max ‖e‖ on I, II, III — ID {}; PBAFC {}; PID {}",
            fmt(&table[0].1),
            fmt(&table[1].1),
            fmt(&table[2].1)
        ),
        verdict: Verdict::from_checks(&[model_based_ok, pid_degrades]),
        reason: format!(
            "I→III growth of max ‖e‖: ID ×{:.1}, PBAFC ×{:.1} (insensitive: ≤ ×3), PID ×{:.1}{}",
            growth(&table[0].1),
            growth(&table[1].1),
            growth(pid),
            if pid.iter().any(|x| !x.1) { ", PID stopped as unstable" } else { "" }
        ),
        conditions: format!("{cond}; Tab. B.1; ω_n = 50, ζ = 0.65 (ID, PID); PBAFC K_r = Λ = 50 I, K_Δβ = I"),
    })
}

fn task_experiment(id: &'static str, title: &'static str, run: fn(&Ctx) -> Result<Outcome, String>) -> Experiment {
    Experiment {
        id,
        title,
        claim: "The inverse kinematics is solved with high precision, and task-space tracking is not significantly affected by the assembly.",
        cost_s: 3.0,
        run,
    }
}

/// The arm and start configuration of one task-space figure (Figs. 2.18–2.21).
///
/// The thesis writes on the whiteboard with the full 6-D tool pose (eqs. 2.40–2.42) on each of its
/// assemblies III–VI, so every one of them has at least six joints (its assembly III is the 6-DOF
/// arm of Tab. 3.4). Our kit/III (4 joints) and kit/IV (5) cannot follow a 6-D pose: Figs. 2.18
/// and 2.19 run on the six-joint kit assemblies `kit/III-6` and `kit/IV-6` instead (option "new
/// assemblies" rather than a reduced task, so the task and the CLIK are the thesis's on every
/// figure); Figs. 2.13–2.17 keep kit/III and kit/IV.
#[derive(Clone, Copy, Debug)]
struct TaskSetup {
    asm: &'static str,
    /// Start configuration (rad; m for a prismatic joint), `None`: [`task_start`](crate::control::trajectory::spec::task_start).
    start: Option<&'static [f64]>,
    /// What differs from the thesis's setup of this figure, for its conditions.
    note: &'static str,
}

/// Fig. 2.18: three two-axis modules in line (roll–pitch ×3), shoulder, elbow and wrist bent.
const SETUP_2_18: TaskSetup = TaskSetup {
    asm: "kit/III-6",
    start: Some(&[0.3, 0.6, 0.3, 1.2, 0.3, 0.8]),
    note: "kit/III-6, a 6-joint stand-in for the thesis's assembly III (our kit/III has 4 joints, too few for the 6-D pose)",
};
/// Fig. 2.19: two-axis modules joined by skew and straight links, offset wrist, angled tool.
const SETUP_2_19: TaskSetup = TaskSetup {
    asm: "kit/IV-6",
    start: Some(&[0.3, -0.6, 0.3, -1.2, 0.3, -0.8]),
    note:
        "kit/IV-6, a 6-joint stand-in for the thesis's assembly IV (our kit/IV has 5 joints, too few for the 6-D pose)",
};
/// Fig. 2.20: the lift at mid-stroke (0.15 m of −0.02…0.30 m), the large two-axis module bent
/// (joint 4 at 1.2 rad). The earlier start (0, 0.5, 1.2, 0, 0.8, 0) was singular, σ_min(J) = 0:
/// with joint 4 at 0 the axes of joints 3 and 5 coincide. In the run with our earlier CLIK gains
/// CLIK fell 0.11 m behind the board's strokes; with the figure's gains CLIK alone falls 2.2 cm /
/// 0.13 rad behind at joint speeds 3.9× their limits (test
/// `old_kit_v_start_is_singular_and_the_clik_falls_behind`). The board itself was reachable.
const SETUP_2_20: TaskSetup = TaskSetup {
    asm: "kit/V",
    start: Some(&[0.15, 0.0, -0.6, 1.2, 0.0, -1.2]),
    note: "kit/V, the lift at mid-stroke and joint 4 bent (the earlier start, joint 4 at 0, was singular)",
};
/// Fig. 2.21: the default 7-joint start.
const SETUP_2_21: TaskSetup = TaskSetup { asm: "kit/VI", start: None, note: "kit/VI" };

/// Reference time of a `--quick` task run, s: the four strokes of the "M" (the full task, 12
/// strokes of 1 s, takes ≈ 3× the wall time).
const QUICK_TASK_S: f64 = 4.0;

/// The thesis's gains of the task-space experiments (§2.6.4): PB K_r = Λ = 55·diag(1,1,1,1,½,½),
/// CLIK K_p = 100², K_v = 200, K_o = 200, K_ω = 10, κ = 200 (its K_I = 20 I has no counterpart in
/// our PB).
const TASK_GAINS: &str =
    "[pb]\nk = 55.0\nweighted = true\n[clik]\nkp = 10000.0\nkv = 200.0\nko = 200.0\nkw = 10.0\nkappa = 200.0\n";

fn fig2_18(ctx: &Ctx) -> Result<Outcome, String> {
    task(ctx, SETUP_2_18)
}
fn fig2_19(ctx: &Ctx) -> Result<Outcome, String> {
    task(ctx, SETUP_2_19)
}
fn fig2_20(ctx: &Ctx) -> Result<Outcome, String> {
    task(ctx, SETUP_2_20)
}
fn fig2_21(ctx: &Ctx) -> Result<Outcome, String> {
    task(ctx, SETUP_2_21)
}

/// Figs. 2.18–2.21: the whiteboard task through second-order CLIK feeding PB, on `setup`'s arm.
fn task(ctx: &Ctx, setup: TaskSetup) -> Result<Outcome, String> {
    // The whole 12 s task; `--quick` writes the "M" only (same code path, same thresholds).
    let mut a = args(setup.asm, ControllerKind::Pb, ctx, None, QUICK_TASK_S);
    a.task = Some("whiteboard".into());
    a.task_start = setup.start.map(<[f64]>::to_vec);
    a.gains_inline = Some(gains(TASK_GAINS)?);
    let f = ctx.run(&a)?;
    let r = &f.report;
    let (ik_p, ik_o, tool) = (
        r.ik_pos_err_m.ok_or("no CLIK error in the report")?,
        r.ik_ori_err_rad.ok_or("no CLIK error in the report")?,
        r.task_pos_err_m.ok_or("no tool error in the report")?,
    );
    let series = |pick: fn(&crate::telemetry::TaskSample) -> f64| -> Vec<(f64, f64)> {
        f.samples.iter().filter_map(|s| s.task.as_ref().map(|t| (s.t, pick(t)))).collect()
    };
    let panels = vec![
        time_panel(
            "position error [m]",
            true,
            vec![
                ("CLIK ‖p_d − p(q_r)‖".into(), series(|t| t.clik_pos_err)),
                ("tool ‖p_d − p(q)‖".into(), series(|t| t.tool_pos_err())),
            ],
        ),
        time_panel("CLIK orientation error [rad]", true, vec![("CLIK".into(), series(|t| t.clik_ori_err))]),
    ];
    // "High precision": CLIK ≤ 1 mm and 10 mrad; the tool within 1 cm (joint-space limited).
    let checks = [completed(&f) && ik_p <= 1e-3 && ik_o <= 1e-2, completed(&f) && tool <= 1e-2];
    let start = match setup.start {
        Some(q) => format!("start q = ({})", q.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ")),
        None => "default start q".into(),
    };
    Ok(Outcome {
        panels,
        metrics: json!({"assembly": setup.asm, "task_start": setup.start, "ik_pos_err_m": ik_p, "ik_ori_err_rad": ik_o, "task_pos_err_m": tool, "max_err_rad": r.max_err_rad, "gains_toml": TASK_GAINS, "command": run_command(&a)}),
        measured: format!("CLIK ≤ {ik_p:.1e} m / {ik_o:.1e} rad; tool ≤ {tool:.1e} m"),
        verdict: Verdict::from_checks(&checks),
        reason: match &r.halted {
            Some(h) => format!("the run was halted ({h}); CLIK error {ik_p:.1e} m, {ik_o:.1e} rad until then"),
            None => format!(
                "CLIK error {ik_p:.1e} m, {ik_o:.1e} rad (precise: ≤ 1 mm, 10 mrad); tool position error {tool:.1e} m (≤ 1 cm)"
            ),
        },
        conditions: format!(
            "{}; {}, {start}; whiteboard task (writes \"MR\", 12 strokes of 1 s{}); the gains of §2.6.4: PB K_r = Λ = 55·diag(1,1,1,1,½,½), CLIK K_p = 100², K_v = 200, K_o = 200, K_ω = 10, κ = 200 (the thesis's K_I = 20 I not used)",
            conditions(&f),
            setup.note,
            if ctx.quick { format!("; --quick: the first {QUICK_TASK_S} s, the \"M\"") } else { String::new() },
        ),
    })
}

fn timing_2_6_4(ctx: &Ctx) -> Result<Outcome, String> {
    let calls = if ctx.quick { 20_000 } else { 100_000 };
    let (n, res) = crate::cli::bench::measure("lwa4p", calls).map_err(|e| e.to_string())?;
    let get = |k: &str| res.iter().find(|r| r.0 == k).map(|r| r.1).ok_or(format!("bench has no {k}"));
    let (nea, cycle) = (get("nea")?, get("control_cycle_pb_clik")?);
    // The loop's own measurement: host compute per cycle (receive to command) in the demo's run.
    let f = ctx.run(&args("lwa4p", ControllerKind::Pb, ctx, None, 3.0))?;
    let us = cycle * 1e-3;
    Ok(Outcome {
        panels: vec![PanelSpec {
            x_label: "algorithm (1 nea, 2 control cycle PB+CLIK)".into(),
            y_label: "median ns per call".into(),
            log_y: false,
            series: vec![("lwa4p".into(), vec![(1.0, nea), (2.0, cycle)])],
        }],
        metrics: json!({"dof": n, "calls": calls, "ns_per_call": res.iter().map(|r| (r.0.to_string(), r.1)).collect::<std::collections::BTreeMap<_, _>>(), "cycle_over_nea": cycle / nea, "run_compute_us_max": f.report.compute_us_max, "run_compute_us_mean": f.report.compute_us_mean}),
        measured: format!(
            "PB+CLIK control cycle {us:.2} µs = {:.1}× one NEA ({nea:.0} ns); in the loop max {:.1} µs, mean {:.1} µs",
            cycle / nea,
            f.report.compute_us_max,
            f.report.compute_us_mean
        ),
        verdict: Verdict::from_checks(&[us < 50.0, f.report.compute_us_max < 50.0]),
        reason: format!(
            "median {us:.2} µs per cycle (modrob bench), worst cycle of a 1 kHz run {:.1} µs, against the thesis's 50 µs",
            f.report.compute_us_max
        ),
        conditions: "this 2-core machine, release build, wall clock; the loop's maximum includes scheduling noise".into(),
    })
}

fn fmt_list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.2e}")).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::clik::Clik;
    use crate::control::trajectory::spec::task_start;
    use crate::control::trajectory::{TaskTrajectory, Whiteboard};
    use crate::model::kinematics::{jacobian, tool_frame};
    use crate::model::synthesis::synthesize;

    /// What CLIK alone (no bus, no plant; the figures' gains) does on the whiteboard task from a
    /// start configuration.
    #[derive(Debug)]
    struct ClikPath {
        /// Largest CLIK position / orientation error after 0.5 s, m / rad.
        pos: f64,
        ori: f64,
        /// Smallest singular value of J(q_d) along the path (m per rad for the position rows).
        sigma_min: f64,
        /// Smallest distance of a joint reference to its position limits, share of the joint's range.
        limit_margin: f64,
        /// Largest |q̇_d| / v_max over the joints.
        speed_share: f64,
    }

    fn clik_path(asm: &str, q0: &[f64]) -> ClikPath {
        let model = synthesize(&catalog::load_assembly(asm, None).unwrap().modules).unwrap().model;
        let n = model.dof();
        let task = Whiteboard::new(&tool_frame(&model, q0), 1.0);
        let mut clik = Clik::new(&model, q0, gains(TASK_GAINS).unwrap().clik());
        let dt = 1e-3;
        let mut p =
            ClikPath { pos: 0.0, ori: 0.0, sigma_min: f64::INFINITY, limit_margin: f64::INFINITY, speed_share: 0.0 };
        for k in 0..=(task.duration() / dt).round() as usize {
            let t = k as f64 * dt;
            let e = clik.step(&model, &task.sample(t), dt);
            if t > 0.5 {
                p.pos = p.pos.max(e.position);
                p.ori = p.ori.max(e.orientation);
            }
            let j = jacobian(&model, &clik.q[..n]);
            p.sigma_min = p.sigma_min.min((j * j.transpose()).symmetric_eigenvalues().min().max(0.0).sqrt());
            for (i, link) in model.links.iter().enumerate() {
                let (lo, hi) = (link.limits.position_min, link.limits.position_max);
                p.limit_margin = p.limit_margin.min((clik.q[i] - lo).min(hi - clik.q[i]) / (hi - lo));
                p.speed_share = p.speed_share.max(clik.qd[i].abs() / link.limits.velocity_max);
            }
        }
        p
    }

    /// Measured `clik_path` figures of the four setups (2026-12-18, `cargo test --release -p
    /// modrob --lib reproduce::ch2 -- --nocapture`), the worst over the four: CLIK position and
    /// orientation error (kit/IV-6, kit/V), σ_min(J) (kit/V), limit margin (kit/V), speed share
    /// (kit/IV-6).
    const MEASURED_POS_M: f64 = 2.1e-7;
    const MEASURED_ORI_RAD: f64 = 3.0e-5;
    const MEASURED_SIGMA_MIN: f64 = 0.034;
    const MEASURED_LIMIT_MARGIN: f64 = 0.086;
    const MEASURED_SPEED_SHARE: f64 = 0.62;

    #[test]
    fn every_task_setup_is_well_conditioned_inside_the_limits_and_solved_precisely() {
        let paths: Vec<(&str, ClikPath)> = [SETUP_2_18, SETUP_2_19, SETUP_2_20, SETUP_2_21]
            .iter()
            .map(|s| {
                let dof =
                    catalog::load_assembly(s.asm, None).unwrap().modules.iter().map(|m| m.data.joint_count()).sum();
                let q0 = s.start.map_or_else(|| task_start(dof), <[f64]>::to_vec);
                assert_eq!(q0.len(), dof, "{}", s.asm);
                (s.asm, clik_path(s.asm, &q0))
            })
            .collect();
        for (asm, p) in &paths {
            eprintln!("{asm}: {p:?}");
        }
        for (asm, p) in &paths {
            assert!(p.pos <= 3.0 * MEASURED_POS_M && p.ori <= 3.0 * MEASURED_ORI_RAD, "{asm}: {p:?}");
            // MEASURED_SIGMA_MIN / 1.7 = 0.02, CLIK's damping threshold ε: above it the solution
            // is the undamped one.
            assert!(p.sigma_min >= MEASURED_SIGMA_MIN / 1.7, "{asm}: {p:?}");
            assert!(p.limit_margin >= MEASURED_LIMIT_MARGIN / 3.0, "{asm}: {p:?}");
            // Every joint reference within its speed limit (1.0 is 1.6× the measured share).
            assert!(p.speed_share <= 1.0, "{asm}: {p:?} (measured up to {MEASURED_SPEED_SHARE})");
        }
    }

    /// Measured: the earlier kit/V start (and the same with the lift at mid-stroke) is singular,
    /// σ_min(J) = 0; CLIK falls behind by (position m, orientation rad).
    const MEASURED_OLD_KIT_V: [(f64, f64); 2] = [(0.022, 0.13), (0.022, 0.13)];

    #[test]
    fn old_kit_v_start_is_singular_and_the_clik_falls_behind() {
        let paths: Vec<_> = [[0.0, 0.5, 1.2, 0.0, 0.8, 0.0], [0.15, 0.5, 1.2, 0.0, 0.8, 0.0]]
            .map(|q0| (q0, clik_path("kit/V", &q0)))
            .into();
        for (q0, p) in &paths {
            eprintln!("kit/V {q0:?}: {p:?}");
        }
        for ((q0, p), (pos, ori)) in paths.iter().zip(MEASURED_OLD_KIT_V) {
            assert!(p.sigma_min < 1e-6, "{q0:?}: {p:?}");
            assert!(p.pos >= pos / 3.0 && p.ori >= ori / 3.0, "{q0:?}: {p:?}");
        }
    }
}
