//! `modrob soak`: many control cycles under a random schedule of the fault matrix's faults
//! ([`crate::faults`]), with per-fault outcomes and reaction times, panics, and the process's
//! memory (issue 15.3).
use super::CmdResult;
use crate::faults::{expect_name, fault_name, measure, rows};
use serde_json::json;
use sim::bus::fault::SplitMix64;
use std::collections::BTreeMap;
use std::process::ExitCode;

/// Run `--cycles` control cycles on the emulated `--assembly` as consecutive runs ("segments") of
/// `--segment-cycles` each; every segment draws one row of the fault matrix (README,
/// *Reliability*) and an instant for it from `--seed`, runs it on a fresh emulator and judges the
/// end state the matrix specifies. Reports per fault type: count, how many reached their end
/// state, the largest reaction time; the panics (caught per segment); and the resident memory
/// after the first segment (warm-up), at the end and at its peak (Linux `/proc/self/status`).
/// Exit code 1 if any segment panicked or missed its end state, or memory grew by 1 MiB or more.
#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// Built-in assembly or assembly file (≥ 3 joint modules, ≥ 5 modules).
    #[arg(long, default_value = "lwa4p")]
    pub assembly: String,
    /// Control cycles in all (1 kHz: 1000 per second of reference).
    #[arg(long, default_value_t = 10_000)]
    pub cycles: u64,
    /// Control cycles per segment (≥ 2000: the fault strikes at least 500 cycles in).
    #[arg(long, default_value_t = 5_000)]
    pub segment_cycles: u64,
    /// Seed of the fault schedule and of the faults' own draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON document on stdout: `{"assembly", "cycles", "segments", "seed", "panics",
    /// "unspecified", "faults": {NAME: {"count", "reached", "max_reaction_ms", "end_state",
    /// "outcomes": [...]}}, "rss_kib": {"warm", "end", "peak"}, "rss_growth_kib", "wall_s"}`;
    /// `outcomes`: up to 5 missed end states, each the reaction and the run's events.
    #[arg(long)]
    pub json: bool,
}

/// (current, peak) resident set size of this process, KiB (`None` off Linux).
fn rss_kib() -> Option<(u64, u64)> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| {
        s.lines().find(|l| l.starts_with(name)).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok())
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

#[derive(Default, serde::Serialize)]
struct PerFault {
    count: u64,
    reached: u64,
    max_reaction_ms: Option<f64>,
    end_state: String,
    /// The distinct reactions seen (at most 5 kept).
    outcomes: Vec<String>,
}

pub fn run(args: &SoakArgs) -> CmdResult {
    if args.segment_cycles < 2000 {
        return Err(format!("--segment-cycles {}: must be ≥ 2000", args.segment_cycles).into());
    }
    if args.cycles == 0 {
        return Err("--cycles 0: give at least one segment's worth".into());
    }
    let table = rows();
    let mut rng = SplitMix64(args.seed);
    let segments = args.cycles.div_ceil(args.segment_cycles);
    let seg_s = args.segment_cycles as f64 / 1000.0;
    let mut per: BTreeMap<String, PerFault> = BTreeMap::new();
    let (mut panics, mut unspecified) = (0u64, 0u64);
    let mut warm = None;
    let wall = std::time::Instant::now();
    let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
    for k in 0..segments {
        let row = table[(rng.next_u64() % table.len() as u64) as usize];
        // The fault strikes between 0.5 s in and 1 s before the segment's end.
        let at = 0.5 + (rng.next_u64() % 1000) as f64 * 1e-3 * (seg_s - 1.5).max(0.0);
        let seed = rng.next_u64();
        let name = format!("{} during {:?}", fault_name(row.fault), row.phase).to_lowercase();
        let assembly = args.assembly.clone();
        let result = std::panic::catch_unwind(move || measure(&row, &assembly, seg_s, at, seed));
        let e = per.entry(name.clone()).or_default();
        e.count += 1;
        e.end_state = expect_name(row.expect);
        match result {
            Ok(Ok(m)) => {
                if m.pass {
                    e.reached += 1;
                } else {
                    unspecified += 1;
                }
                if let Some(ms) = m.reaction_ms {
                    e.max_reaction_ms = Some(e.max_reaction_ms.map_or(ms, |x: f64| x.max(ms)));
                }
                if e.outcomes.len() < 5 && !m.pass {
                    // A missed end state with the run's events, to tell why.
                    let events =
                        if m.events.is_empty() { String::new() } else { format!(" [events: {}]", m.events.join("; ")) };
                    // The segment, its instant and seed: `faults::measure` with these repeats it.
                    e.outcomes.push(format!(
                        "segment {} (fault at {at:.3} s, seed {seed:#018x}): {}{events}",
                        k + 1,
                        m.reaction
                    ));
                }
            }
            Ok(Err(err)) => return Err(err.into()),
            Err(_) => {
                panics += 1;
                e.outcomes.push("PANIC".into());
            }
        }
        if k == 0 {
            warm = rss_kib();
        }
        if progress {
            eprint!("\rsegment {}/{segments}: {name:<60}", k + 1);
        }
    }
    if progress {
        eprintln!();
    }
    let end = rss_kib();
    let growth = match (warm, end) {
        (Some((w, _)), Some((e, _))) => Some(e as i64 - w as i64),
        _ => None,
    };
    let wall_s = wall.elapsed().as_secs_f64();
    let leaked = growth.is_some_and(|g| g >= 1024);
    if args.json {
        let doc = json!({
            "assembly": args.assembly, "cycles": segments * args.segment_cycles, "segments": segments, "seed": args.seed,
            "panics": panics, "unspecified": unspecified, "faults": per,
            "rss_kib": {"warm": warm.map(|w| w.0), "end": end.map(|e| e.0), "peak": end.map(|e| e.1)},
            "rss_growth_kib": growth, "wall_s": wall_s,
        });
        println!("{}", serde_json::to_string(&doc)?);
    } else {
        println!(
            "soak: {} cycles on {} in {segments} segments (seed {}), {wall_s:.1} s wall",
            segments * args.segment_cycles,
            args.assembly,
            args.seed
        );
        println!("{:<70} {:>6} {:>8} {:>12}  end state", "fault", "count", "reached", "max reaction");
        for (name, p) in &per {
            println!(
                "{name:<70} {:>6} {:>8} {:>12}  {}",
                p.count,
                p.reached,
                p.max_reaction_ms.map_or("—".into(), |ms| format!("{ms:.0} ms")),
                p.end_state
            );
            for o in &p.outcomes {
                println!("    missed: {o}");
            }
        }
        println!(
            "panics {panics}, unspecified end states {unspecified}; resident memory {} KiB after warm-up, {} KiB at the end (peak {} KiB): growth {} KiB",
            warm.map_or("?".into(), |w| w.0.to_string()),
            end.map_or("?".into(), |e| e.0.to_string()),
            end.map_or("?".into(), |e| e.1.to_string()),
            growth.map_or("?".into(), |g| g.to_string())
        );
    }
    Ok(if panics > 0 || unspecified > 0 || leaked { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
