//! `modrob check-model`: the offline model check of §2.6.3 (Fig. 2.13) on a logged run: per joint
//! the RMS difference between the applied torques and those the model predicts from the measured
//! motion.
use super::CmdResult;
#[cfg(feature = "emulator")]
use crate::coordinator::bus::emulate;
use crate::coordinator::bus::{BusSpec, SocketBus};
use crate::coordinator::discovery::{discover, Options};
use crate::coordinator::link::Link;
use crate::identify::{check_model, ModelCheck};
use crate::model::catalog;
use crate::model::synthesis::synthesize;
use crate::model::Model;
use crate::telemetry::read_mcap;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Compare the torques of a logged run (MCAP from `modrob run --log`) with the model's prediction.
#[derive(Debug, clap::Args)]
pub struct CheckModelArgs {
    /// The telemetry log, MCAP.
    #[arg(long)]
    pub log: PathBuf,
    /// Built-in assembly name or assembly file whose synthesized model is checked.
    #[arg(long, conflicts_with = "bus", required_unless_present = "bus")]
    pub assembly: Option<String>,
    /// Or the model discovered on a bus: `sim:ASSEMBLY` or `socketcan:IFACE`.
    #[arg(long)]
    pub bus: Option<BusSpec>,
    #[command(flatten)]
    pub trust: super::trust_args::TrustArgs,
    /// Write Fig. 2.13-style SVGs into this directory: per joint the applied and the predicted
    /// torque over time (`torque_check_joint{J}.svg`).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print one JSON document: `{"samples", "dt", "joints": [{"joint", "rms_diff", "rms_applied", "relative"}], "max_relative"}`.
    #[arg(long)]
    pub json: bool,
}

/// Writes one SVG per joint: applied vs predicted torque (Fig. 2.13).
pub fn plot_check(dir: &std::path::Path, c: &ModelCheck) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir).map_err(|e| format!("--plot {}: {e}", dir.display()))?;
    let mut out = Vec::new();
    for (j, (a, p)) in c.applied.iter().zip(&c.predicted).enumerate() {
        let path = dir.join(format!("torque_check_joint{}.svg", j + 1));
        let series = [
            ("applied", c.t.iter().copied().zip(a.iter().copied()).collect::<Vec<_>>()),
            ("predicted by the synthesized model", c.t.iter().copied().zip(p.iter().copied()).collect::<Vec<_>>()),
        ];
        let title = format!(
            "joint {}: applied vs predicted torque (relative RMS error {:.2} %)",
            j + 1,
            100.0 * c.joints[j].relative
        );
        crate::telemetry::plot::plot_series(&path, &title, "t [s]", "torque [N·m]", &series)?;
        out.push(path);
    }
    Ok(out)
}

/// The control period of a log: the median spacing of its sample times, s.
pub fn log_period(t: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).filter(|x| x.is_finite() && *x > 0.0).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

fn model_of(args: &CheckModelArgs) -> Result<Model, Box<dyn std::error::Error>> {
    if let Some(a) = &args.assembly {
        return Ok(synthesize(&catalog::load_assembly(a, None)?.modules)?.model);
    }
    let opt = Options { trust: args.trust.trust()?, ..Options::default() };
    let d = match args.bus.as_ref().ok_or("give --assembly or --bus")? {
        #[cfg(not(feature = "emulator"))]
        BusSpec::Sim(_) => return Err(crate::coordinator::bus::no_emulator(args.bus.as_ref().unwrap()).into()),
        #[cfg(feature = "emulator")]
        BusSpec::Sim(a) => {
            let loaded = catalog::load_assembly(a, None)?;
            let opt = Options { expected: Some(loaded.modules.len()), ..opt };
            discover(
                &mut Link::new(emulate(&loaded.modules, sim::emulator::EmulatorOptions::default())?, opt.poll_us),
                &opt,
            )?
        }
        BusSpec::SocketCan(iface) => discover(&mut Link::new(SocketBus::open(iface)?, opt.poll_us), &opt)?,
        BusSpec::Unix(path) => discover(&mut Link::new(SocketBus::open_unix(path)?, opt.poll_us), &opt)?,
    };
    Ok(d.synthesis.model)
}

fn table(c: &ModelCheck) -> String {
    let mut s = format!("{:>5}  {:>14}  {:>14}  {:>10}\n", "joint", "rms diff N·m", "rms applied", "relative");
    for j in &c.joints {
        s += &format!(
            "{:>5}  {:>14.4}  {:>14.4}  {:>9.2} %\n",
            j.joint + 1,
            j.rms_diff,
            j.rms_applied,
            100.0 * j.relative
        );
    }
    s + &format!("largest relative error {:.2} % ({} samples)", 100.0 * c.max_relative(), c.samples_used)
}

pub fn run(args: &CheckModelArgs) -> CmdResult {
    let samples = read_mcap(&args.log)?;
    let model = model_of(args)?;
    if let Some(s) = samples.first() {
        if s.n != model.dof() {
            return Err(format!("{}: the log has {} joints, the model {}", args.log.display(), s.n, model.dof()).into());
        }
    }
    let t: Vec<f64> = samples.iter().map(|s| s.t).collect();
    let dt = log_period(&t)
        .ok_or_else(|| format!("{}: cannot tell the control period from the sample times", args.log.display()))?;
    let c = check_model(&model, &samples, dt).map_err(|e| format!("{}: {e}", args.log.display()))?;
    let plots = match &args.plot {
        Some(dir) => plot_check(dir, &c)?,
        None => Vec::new(),
    };
    if args.json {
        let doc = json!({
            "samples": c.samples_used,
            "dt": dt,
            "joints": c.joints.iter().map(|j| json!({"joint": j.joint + 1, "rms_diff": j.rms_diff, "rms_applied": j.rms_applied, "relative": j.relative})).collect::<Vec<_>>(),
            "max_relative": c.max_relative(),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!("{}: {} samples at {:.3} ms", args.log.display(), samples.len(), dt * 1e3);
        println!("{}", table(&c));
        for p in &plots {
            println!("plot: {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coordinator::run::{run as run_arm, Hooks, RunSpec};
    use crate::telemetry::Recorder;

    /// A 3 s PB run of lwa4p on the emulator, logged to MCAP; the check of the right model passes
    /// (relative error < 5 %, Fig. 2.13 as in `tests/identify.rs`), a wrong assembly is refused
    /// naming the joint counts, a missing log names the file.
    #[test]
    fn checks_a_logged_run_and_names_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("modrob-check-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        let loaded = catalog::load_assembly("lwa4p", None).unwrap();
        // The ideal arm: the check must find the synthesized model right where the plant is the
        // records (the realistic arm's reality gap is what the check exists to reveal).
        let mut link = Link::new(emulate(&loaded.modules, sim::presets::ideal(1000.0, true)).unwrap(), 100);
        let rec = Recorder::new(Some(&path), None, false).unwrap();
        let mut sink = |s: &crate::telemetry::Sample| {
            rec.push(s);
        };
        run_arm(
            &mut link,
            &RunSpec { duration_s: Some(3.0), ..RunSpec::default() },
            &mut Hooks { telemetry: Some(&mut sink), ..Hooks::default() },
        )
        .unwrap();
        rec.finish().unwrap();
        let samples = read_mcap(&path).unwrap();
        let t: Vec<f64> = samples.iter().map(|s| s.t).collect();
        assert!((log_period(&t).unwrap() - 1e-3).abs() < 1e-9);
        let model = synthesize(&loaded.modules).unwrap().model;
        let c = check_model(&model, &samples, 1e-3).unwrap();
        eprintln!("{}", table(&c));
        assert!(c.max_relative() < 0.05, "{c:?}");
        let args = |assembly: &str, log: PathBuf| CheckModelArgs {
            log,
            assembly: Some(assembly.into()),
            bus: None,
            plot: None,
            trust: Default::default(),
            json: true,
        };
        assert!(run(&args("lwa4p", path.clone())).is_ok());
        // Fig. 2.13: one plot per joint, applied and predicted curves.
        let plots = plot_check(&dir.join("plots"), &c).unwrap();
        assert_eq!(plots.len(), 6);
        let svg = std::fs::read_to_string(&plots[0]).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("predicted by the synthesized model"));
        assert_eq!(
            (c.t.len(), c.applied[0].len(), c.predicted[5].len()),
            (c.samples_used, c.samples_used, c.samples_used)
        );
        let e = run(&args("kit/I", path.clone())).unwrap_err().to_string();
        assert!(e.contains("the log has 6 joints, the model 2"), "{e}");
        let e = run(&args("lwa4p", dir.join("nope.mcap"))).unwrap_err().to_string();
        assert!(e.contains("nope.mcap"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
