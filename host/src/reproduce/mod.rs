//! `modrob reproduce`: the experiments of the thesis's chapters 2–4, each with the thesis's setup,
//! run in emulation and judged against the claim the thesis makes for it.
//!
//! This folder owns the experiment registry ([`experiments`]), the runner ([`run`]: per figure
//! an SVG of the quantities the thesis's caption and text name, a metrics JSON, a verdict) and the
//! report page ([`report`]). It *uses* the rest of the crate as a user would: `modrob run`'s
//! [`crate::cli::run_cmd::execute`] for experiments on the emulated bus (ch. 2, the arm
//! experiments of ch. 3–4), the bus-free test beds of [`crate::scenario`] for the thesis's
//! simulations (§3.5, §4.7), the model check of [`crate::identify`]. Nothing here is on a cyclic
//! path.
//!
//! Every figure the issue lists appears in the report: one that cannot be run yet has the
//! verdict [`Verdict::NotReproduced`] and says why — never silently skipped.
//!
//! Files written into the output directory: `<id>.svg`, `<id>.json` (the [`Done`] record:
//! claim, verdict, reason, conditions, the numbers, wall time, the command) and `report.html`.

pub mod ch2;
pub mod ch3;
pub mod ch4;
pub mod report;

use crate::cli::run_cmd::{execute, Finished, RunArgs};
use crate::telemetry::plot::{plot_panels, PanelSpec};
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// What the runs of one invocation share.
#[derive(Default)]
pub struct Ctx {
    /// Shortened runs, same code path (CI).
    pub quick: bool,
    /// Seed of every random choice (the emulator's reality gap, noise, scenario draws).
    pub seed: u64,
    /// Runs already made in this invocation, by their `modrob run` command line (Figs. 2.14 and
    /// 2.15 are two views of the same runs).
    runs: RefCell<HashMap<String, Rc<Finished>>>,
}

impl Ctx {
    /// A context for `quick` runs under `seed`.
    pub fn new(quick: bool, seed: u64) -> Ctx {
        Ctx { quick, seed, runs: RefCell::default() }
    }

    /// `modrob run` with `args` on the emulator (`args.emu.reality_seed` set from the seed when
    /// the arm is realistic), or its earlier result under the same arguments. The key is the
    /// equivalent command line, which the caller reports.
    pub fn run(&self, args: &RunArgs) -> Result<Rc<Finished>, String> {
        let mut args = args.clone();
        if !args.emu.ideal && args.emu.reality_seed.is_none() {
            args.emu.reality_seed = Some(self.seed);
        }
        // Inline gains show as `--gains GAINS.toml` in the command: their content is in the key.
        let key = format!("{} {:?}", run_command(&args), args.gains_inline);
        if let Some(f) = self.runs.borrow().get(&key) {
            return Ok(f.clone());
        }
        let f = Rc::new(execute(&args).map_err(|e| format!("{}: {e}", run_command(&args)))?);
        self.runs.borrow_mut().insert(key, f.clone());
        Ok(f)
    }

    /// `full` s of reference, or `quick` s under `--quick`.
    pub fn secs(&self, full: f64, quick: f64) -> f64 {
        if self.quick {
            quick
        } else {
            full
        }
    }
}

/// Whether the thesis's claim holds in our measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    Holds,
    HoldsInPart,
    DoesNotHold,
    /// The experiment cannot run yet (the reason says why).
    NotReproduced,
    /// The experiment was run and failed with an error (the reason has it).
    Failed,
}

impl Verdict {
    /// The report's wording.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::HoldsInPart => "holds in part",
            Verdict::DoesNotHold => "does not hold",
            Verdict::NotReproduced => "not reproduced",
            Verdict::Failed => "failed",
        }
    }

    /// `Holds` when every check passes, `HoldsInPart` when some do, `DoesNotHold` when none do.
    pub fn from_checks(checks: &[bool]) -> Verdict {
        let n = checks.iter().filter(|c| **c).count();
        if n == checks.len() {
            Verdict::Holds
        } else if n > 0 {
            Verdict::HoldsInPart
        } else {
            Verdict::DoesNotHold
        }
    }
}

/// What one experiment measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Outcome {
    /// The figure's panels, top to bottom (empty for a figure not reproduced).
    #[serde(skip)]
    pub panels: Vec<PanelSpec>,
    /// The numbers behind the verdict (written to `<id>.json`).
    pub metrics: serde_json::Value,
    /// Our key numbers in one line (the report's "measured" column).
    pub measured: String,
    pub verdict: Verdict,
    /// Why this verdict, in one line.
    pub reason: String,
    /// Under which conditions the numbers were measured (emulator realism, noise, …).
    pub conditions: String,
}

impl Outcome {
    /// A figure that cannot run yet.
    pub fn not_reproduced(reason: &str) -> Outcome {
        Outcome {
            panels: Vec::new(),
            metrics: serde_json::Value::Null,
            measured: "—".into(),
            verdict: Verdict::NotReproduced,
            reason: reason.into(),
            conditions: String::new(),
        }
    }
}

/// A thesis experiment.
pub struct Experiment {
    /// `fig2.14`, `tab4.3`, …
    pub id: &'static str,
    /// The figure's caption, shortened.
    pub title: &'static str,
    /// The thesis's claim for it, one sentence.
    pub claim: &'static str,
    /// Expected wall time of the full run, s (for the ETA).
    pub cost_s: f64,
    pub run: fn(&Ctx) -> Result<Outcome, String>,
}

/// One experiment as run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Done {
    pub id: &'static str,
    pub title: &'static str,
    pub claim: &'static str,
    #[serde(flatten)]
    pub outcome: Outcome,
    /// The command that reproduces this figure alone.
    pub command: String,
    pub wall_s: f64,
    /// The SVG written (none for a figure not reproduced).
    pub svg: Option<PathBuf>,
}

/// Every experiment, in the thesis's order.
pub fn experiments() -> Vec<Experiment> {
    let mut v = ch2::experiments();
    v.extend(ch3::experiments());
    v.extend(ch4::experiments());
    v
}

/// The command that reproduces `id` alone under `ctx`.
pub fn command(id: &str, ctx: &Ctx) -> String {
    format!("modrob reproduce --only {id} --seed {}{}", ctx.seed, if ctx.quick { " --quick" } else { "" })
}

/// Runs `selected` in order, writing `<id>.svg` and `<id>.json` into `out`; `progress` is called
/// before each experiment with (index, experiment) and after it with the result. An experiment
/// that returns an error is recorded as [`Verdict::Failed`] and the run goes on.
pub fn run(
    selected: &[&Experiment],
    ctx: &Ctx,
    out: &Path,
    progress: &mut dyn FnMut(usize, &Experiment, Option<&Done>),
) -> Result<Vec<Done>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("--out {}: {e}", out.display()))?;
    let mut done = Vec::with_capacity(selected.len());
    for (k, e) in selected.iter().enumerate() {
        progress(k, e, None);
        let t0 = std::time::Instant::now();
        let outcome = (e.run)(ctx).unwrap_or_else(|err| Outcome {
            panels: Vec::new(),
            metrics: serde_json::Value::Null,
            measured: "—".into(),
            verdict: Verdict::Failed,
            reason: err,
            conditions: String::new(),
        });
        let mut outcome = outcome;
        let svg = if outcome.panels.is_empty() {
            None
        } else {
            let p = out.join(format!("{}.svg", e.id));
            match plot_panels(&p, &format!("{} — {}", e.id, e.title), &outcome.panels) {
                Ok(()) => Some(p),
                Err(err) => {
                    outcome.reason = format!("{} (and its plot failed: {err})", outcome.reason);
                    outcome.verdict = Verdict::Failed;
                    None
                }
            }
        };
        let d = Done {
            id: e.id,
            title: e.title,
            claim: e.claim,
            outcome,
            command: command(e.id, ctx),
            wall_s: t0.elapsed().as_secs_f64(),
            svg,
        };
        let json = out.join(format!("{}.json", e.id));
        let text = serde_json::to_string_pretty(&d).map_err(|err| err.to_string())?;
        std::fs::write(&json, text).map_err(|err| format!("{}: {err}", json.display()))?;
        progress(k, e, Some(&d));
        done.push(d);
    }
    Ok(done)
}

/// `(t, ‖e‖)` of a run's telemetry (t from the start of tracking, s).
pub fn err_norm(samples: &[crate::telemetry::Sample]) -> Vec<(f64, f64)> {
    samples.iter().map(|s| (s.t, s.err_norm())).collect()
}

/// `(t, ‖τ‖)` of a run's telemetry.
pub fn tau_norm(samples: &[crate::telemetry::Sample]) -> Vec<(f64, f64)> {
    samples.iter().map(|s| (s.t, s.tau[..s.n].iter().map(|x| x * x).sum::<f64>().sqrt())).collect()
}

/// A panel over time, s.
pub fn time_panel(y_label: &str, log_y: bool, series: Vec<(String, Vec<(f64, f64)>)>) -> PanelSpec {
    PanelSpec { x_label: "t [s]".into(), y_label: y_label.into(), log_y, series }
}

/// The `modrob run` command line equivalent to `a`; gains given in code appear as `--gains
/// GAINS.toml`, whose text the experiment's metrics carry (`gains_toml`).
pub fn run_command(a: &RunArgs) -> String {
    let mut s =
        format!("modrob run --bus {} --controller {} --trajectory {}", a.bus, a.controller.name(), a.trajectory);
    if let Some(t) = &a.task {
        s += &format!(" --task {t}");
    }
    if let Some(q) = &a.task_start {
        s += &format!(" --task-start {}", q.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","));
    }
    if a.friction_guess != crate::cli::run_cmd::GuessArg::Nominal {
        s += " --friction-guess zero";
    }
    if let Some(p) = a.payload {
        s += &format!(" --payload {p}");
    }
    if a.repeat != 1 {
        s += &format!(" --repeat {}", a.repeat);
    }
    if let Some(e) = &a.initial_error {
        s += &format!(" --initial-error {e}");
    }
    if a.settle != 0.5 {
        s += &format!(" --settle {}", a.settle);
    }
    if a.unstable_rad != 0.5 {
        s += &format!(" --unstable-rad {}", a.unstable_rad);
    }
    if a.rate != 1000.0 {
        s += &format!(" --rate {}", a.rate);
    }
    if let Some(d) = a.duration {
        s += &format!(" --duration {d}");
    }
    if a.emu.ideal {
        s += " --ideal";
    }
    if let Some(r) = a.emu.reality_seed {
        s += &format!(" --reality-seed {r}");
    }
    if let Some(p) = &a.gain_schedule {
        s += &format!(" --gain-schedule {}", p.display());
    }
    if a.gains_inline.is_some() {
        s += " --gains GAINS.toml";
    }
    s
}

/// The start of a `modrob scenario` command line: scenario, controller, duration (s) and seed.
pub(crate) fn scenario_command(scenario: &str, controller: &str, duration: f64, seed: u64) -> String {
    format!("modrob scenario {scenario} --controller {controller} --duration {duration} --seed {seed}")
}

#[cfg(test)]
mod tests {
    /// Every experiment of every chapter has its own id, a title, a claim and a cost.
    #[test]
    fn ids_unique_and_described() {
        let e = super::experiments();
        let mut ids: Vec<_> = e.iter().map(|x| x.id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), e.len());
        assert!(e.iter().all(|x| !x.title.is_empty() && !x.claim.is_empty() && x.cost_s >= 0.0));
    }
}
