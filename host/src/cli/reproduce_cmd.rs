//! `modrob reproduce`: every experiment of the thesis's chapters 2–4 in one command
//! ([`crate::reproduce`]), with a report page.
use super::CmdResult;
use crate::reproduce::{self, report, Ctx, Done, Experiment, Verdict};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

/// Run the thesis's experiments (Figs. 2.13–2.21, 3.6–3.14, 4.2–4.13 and the timing figures)
/// in emulation, each with the thesis's setup, and write per figure an SVG (`ID.svg`) and its
/// numbers (`ID.json`: claim, verdict, reason, conditions, metrics, wall time, command) into
/// `--out`, plus `report.html` (one static page: summary table, every plot inline, the verdicts
/// and the command of each figure). A figure that cannot run yet is listed as "not reproduced"
/// with the reason.
///
/// Progress: a bar with the current experiment and an ETA on a terminal, plain lines otherwise
/// (stderr). Exit code 0 when every experiment ran (whatever its verdict), 1 when one failed with
/// an error, 2 on bad arguments.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// Only these experiments (e.g. `--only fig2.14 fig3.7`); `--list` shows the IDs.
    #[arg(long, num_args = 1.., value_name = "ID")]
    pub only: Vec<String>,
    /// Output directory (created if missing).
    #[arg(long, default_value = "modrob-reproduce")]
    pub out: PathBuf,
    /// Shortened runs on the same code path (CI: about a minute in all).
    #[arg(long)]
    pub quick: bool,
    /// Seed of the emulator's reality gap, the noise and every random draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the summary as one JSON document on stdout: `{"seed", "quick", "wall_s",
    /// "experiments": [{"id", "title", "claim", "verdict", "reason", "measured", "conditions",
    /// "metrics", "command", "wall_s", "svg"}]}`.
    #[arg(long)]
    pub json: bool,
    /// List the experiments (ID, title) and exit.
    #[arg(long)]
    pub list: bool,
}

/// The progress display: an indicatif bar on a terminal, plain lines otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: usize,
}

impl Progress {
    fn new(cost_s: f64, total: usize) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new((cost_s * 1000.0) as u64);
            if let Ok(style) =
                indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} ETA {eta} {msg}")
            {
                b.set_style(style);
            }
            b.enable_steady_tick(std::time::Duration::from_millis(200));
            b
        });
        Progress { bar, total }
    }

    fn update(&self, k: usize, e: &Experiment, d: Option<&Done>) {
        match (&self.bar, d) {
            (Some(b), None) => b.set_message(format!("[{}/{}] {}: {}", k + 1, self.total, e.id, e.title)),
            (Some(b), Some(d)) => {
                b.inc((e.cost_s * 1000.0) as u64);
                b.println(format!("{}: {} ({:.1} s)", d.id, d.outcome.verdict.label(), d.wall_s));
            }
            (None, None) => eprintln!("[{}/{}] {}: {} …", k + 1, self.total, e.id, e.title),
            (None, Some(d)) => eprintln!(
                "[{}/{}] {}: {} in {:.1} s — {}",
                k + 1,
                self.total,
                d.id,
                d.outcome.verdict.label(),
                d.wall_s,
                d.outcome.reason
            ),
        }
    }
}

pub fn run(args: &ReproduceArgs) -> CmdResult {
    let all = reproduce::experiments();
    if args.list {
        for e in &all {
            println!("{:<10} {}", e.id, e.title);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let selected: Vec<&Experiment> = if args.only.is_empty() {
        all.iter().collect()
    } else {
        let mut v = Vec::new();
        for id in &args.only {
            match all.iter().find(|e| e.id == id.as_str()) {
                Some(e) => v.push(e),
                None => {
                    let ids: Vec<&str> = all.iter().map(|e| e.id).collect();
                    return Err(format!("--only {id}: no such experiment; known: {}", ids.join(", ")).into());
                }
            }
        }
        v
    };
    let ctx = Ctx::new(args.quick, args.seed);
    let cost: f64 = selected.iter().map(|e| e.cost_s * if args.quick { 0.2 } else { 1.0 }).sum();
    let progress = Progress::new(cost, selected.len());
    let t0 = std::time::Instant::now();
    let done = reproduce::run(&selected, &ctx, &args.out, &mut |k, e, d| progress.update(k, e, d))?;
    if let Some(b) = &progress.bar {
        b.finish_and_clear();
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let page = report::html(&done, &ctx, wall_s)?;
    let html = args.out.join("report.html");
    std::fs::write(&html, page).map_err(|e| format!("{}: {e}", html.display()))?;
    if args.json {
        let doc = serde_json::json!({ "seed": ctx.seed, "quick": ctx.quick, "wall_s": wall_s, "experiments": done });
        println!("{}", serde_json::to_string(&doc)?);
    } else {
        println!("{:<10} {:<15} measured", "figure", "verdict");
        for d in &done {
            println!("{:<10} {:<15} {}", d.id, d.outcome.verdict.label(), d.outcome.measured);
        }
        println!("{} experiments in {wall_s:.1} s; report: {}", done.len(), html.display());
    }
    let failed = done.iter().any(|d| d.outcome.verdict == Verdict::Failed);
    Ok(if failed { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
