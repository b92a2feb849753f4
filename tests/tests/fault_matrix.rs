//! The fault matrix (issue 15.2): one table-driven test. Each row is a fault, the phase it strikes
//! in, and the end state the system must reach — written down before the measurement — and the
//! test measures the reaction on the emulated lwa4p (firmware nodes as threads, bit-timed CAN FD
//! at 1 kHz, the realistic arm: reality gap seed 1, encoder noise 0.5 counts, differenced
//! velocities). The README's reliability table is this test's output: the test renders the table
//! and fails when the README's copy (between `<!-- fault-matrix -->` markers) differs; run it with
//! `MODROB_BLESS=1` to rewrite the README after a deliberate change. Everything runs in virtual
//! bus time with seeded faults, so the figures are the same on every machine.
//!
//! Reaction times are bus time from the injection: "stop" = until every drive has left operation
//! with zero torque (sampled every millisecond where the coordinator cannot act: babbling node,
//! coordinator silence), or until the run returned after its safe stop; "re-assembly" = the
//! coordinator's detection latency and downtime.

use modrob::coordinator::bus::{sim_serial, CanBus, EmuBus};
use modrob::coordinator::discovery::Options;
use modrob::coordinator::link::Link;
use modrob::coordinator::run::{run, Hooks, RunReport, RunSpec};
use modrob::model::catalog::load_assembly;
use modrob::model::ModuleInstance;
use protocol::can::cyclic::DriveState;
use protocol::ModuleData;
use sim::bus::fault::{FaultInjector, Faults};
use sim::bus::{CanFrame, Ideal};
use sim::emulator::Emulator;
use sim::presets::{control, watchdog};
use std::cell::{Cell, RefCell};
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

type Bus = EmuBus<FaultInjector<Ideal>>;

/// When the fault strikes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// From the start: discovery and enabling run under it.
    Enable,
    /// At t_ref = 1 s of tracking.
    Tracking,
    /// During the re-assembly that a power cycle at t_ref = 1 s starts.
    Reassembly,
}

#[derive(Clone, Copy, Debug)]
enum Fault {
    Loss(f64),
    Corrupt(f64),
    /// Every frame delivered this much later, µs.
    Delay(u64),
    /// A node flooding identifier 0x001 from the injection on.
    Babble,
    /// One joint module (the third) goes bus-off and stays there.
    BusOff,
    /// One joint module (the second) loses power and boots again.
    PowerCycle,
    /// The last three modules unplugged, plugged back 0.5 s later.
    UnplugReplug,
    /// The coordinator stops sending (hangs) for 200 ms.
    CoordinatorSilence,
}

/// The end state a row must reach.
#[derive(Clone, Copy, Debug)]
enum Expect {
    /// The run completes, no re-assembly, max ‖e‖ within this, rad.
    Tracks(f64),
    /// Every drive leaves operation with zero torque within this many periods of the injection;
    /// the run ends with an error or a halt, never completes as if nothing happened.
    SafeStop(u64),
    /// The run re-assembles (at least once) and completes.
    Reassembles,
    /// The run completes with max ‖e‖ within this, rad; re-assemblies allowed (a module whose
    /// feedback is lost 3 periods in a row is treated as lost and rediscovered).
    TracksOrRecovers(f64),
    /// The coordinator stops tracking (halt or re-assembly) within this many ms of the fault, and
    /// when the run is over every drive is out of operation with zero torque.
    StopsWithin(u64),
}

struct Row {
    fault: Fault,
    phase: Phase,
    expect: Expect,
}

/// What one row measured.
struct Measured {
    /// One line: the reaction.
    reaction: String,
    pass: bool,
}

/// The emulator's view of an assembly: data, connector, serial per module.
type EmuAssembly = Vec<(ModuleData<f64>, usize, u32)>;

fn assembly() -> (Vec<ModuleInstance>, EmuAssembly) {
    let m = load_assembly("lwa4p", None).unwrap().modules;
    let a = m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
    (m, a)
}

fn joint_modules(m: &[ModuleInstance]) -> Vec<usize> {
    (0..m.len()).filter(|&k| m[k].data.joint_count() > 0).collect()
}

/// Every joint drive out of operation with zero torque (a module that is off counts as stopped).
fn all_stopped(emu: &Emulator<FaultInjector<Ideal>>, jm: &[usize]) -> bool {
    jm.iter().all(|&k| {
        emu.node_state(k).is_none_or(|s| !matches!(s.2, DriveState::OperationEnabled | DriveState::QuickStopActive))
    }) && emu.drive_torque().iter().all(|t| *t == 0.0)
}

/// Advances the emulator 1 ms at a time, the coordinator silent, until every drive stopped;
/// returns the periods it took (`None` if not within `limit`).
fn periods_until_stopped(bus: &mut Bus, jm: &[usize], limit: u64) -> Option<u64> {
    for k in 1..=limit {
        bus.emulator_mut().advance(1000);
        if all_stopped(bus.emulator(), jm) {
            return Some(k);
        }
    }
    None
}

fn measure(row: &Row) -> Measured {
    let (m, a) = assembly();
    let jm = joint_modules(&m);
    let opts = control(1000.0, true);
    let (w_cycles, _) = watchdog(&opts);
    let faults = match (row.phase, row.fault) {
        (Phase::Enable, Fault::Loss(p)) => Faults { drop_prob: p, ..Faults::default() },
        _ => Faults::default(),
    };
    let emu = Emulator::with_medium(&a, opts, FaultInjector::new(Ideal, faults, 7)).unwrap();
    let mut link = Link::new(EmuBus::new(emu), 100);
    let progress = AtomicU64::new(0);
    let injected = Cell::new(None::<u64>);
    let replug_at = Cell::new(None::<u64>);
    // Reaction measured inside the tick (coordinator blocked): periods until all stopped.
    let blocked_stop = RefCell::new(None::<Option<u64>>);
    let last_tick = Cell::new(0u64);
    let mut tick = |bus: &mut Bus, _t: f64| {
        let t_ref_ms = progress.load(Ordering::Relaxed);
        let now = bus.now_us();
        last_tick.set(now);
        if injected.get().is_none() && row.phase != Phase::Enable && t_ref_ms >= 1000 {
            injected.set(Some(now));
            let ep = |bus: &Bus, k: usize| bus.emulator().endpoint_index(k);
            match (row.phase, row.fault) {
                (Phase::Reassembly, f) => {
                    bus.emulator_mut().power_cycle(jm[1]);
                    if let Fault::Loss(p) = f {
                        bus.emulator()
                            .bus()
                            .with_medium(|i| i.set_faults(Faults { drop_prob: p, ..Faults::default() }));
                    }
                }
                (_, Fault::Loss(p)) => {
                    bus.emulator().bus().with_medium(|i| i.set_faults(Faults { drop_prob: p, ..Faults::default() }))
                }
                (_, Fault::Corrupt(p)) => {
                    bus.emulator().bus().with_medium(|i| i.set_faults(Faults { corrupt_prob: p, ..Faults::default() }))
                }
                (_, Fault::Delay(us)) => {
                    bus.emulator().bus().with_medium(|i| i.set_faults(Faults { delay_us: us, ..Faults::default() }))
                }
                (_, Fault::Babble) => {
                    let f = CanFrame::standard(0x001, &[0; 8], false).expect("babble frame");
                    bus.emulator().bus().with_medium(|i| i.babble(f, now, u64::MAX));
                    *blocked_stop.borrow_mut() = Some(periods_until_stopped(bus, &jm, 200));
                }
                (_, Fault::BusOff) => {
                    let e = ep(bus, jm[2]);
                    bus.emulator().bus().with_medium(|i| i.bus_off(e, now));
                }
                (_, Fault::PowerCycle) => bus.emulator_mut().power_cycle(jm[1]),
                (_, Fault::UnplugReplug) => {
                    let k = m.len() - 3;
                    bus.emulator_mut().unplug(k);
                    replug_at.set(Some(now + 500_000));
                }
                (_, Fault::CoordinatorSilence) => {
                    *blocked_stop.borrow_mut() = Some(periods_until_stopped(bus, &jm, 200));
                }
            }
        }
        if replug_at.get().is_some_and(|at| now >= at) {
            replug_at.set(None);
            bus.emulator_mut().plug(m.len() - 1);
        }
    };
    let spec = RunSpec {
        duration_s: Some(3.0),
        max_reassemblies: 3,
        discover: Options { expected: None, retries: 5, ..Options::default() },
        ..RunSpec::default()
    };
    let r = run(&mut link, &spec, &mut Hooks { tick: Some(&mut tick), progress: Some(&progress), ..Hooks::default() });
    let end = link.bus().now_us();
    let stopped_at_end = all_stopped(link.bus().emulator(), &jm);
    let since = |t0: Option<u64>| t0.map_or(0.0, |t| (end.saturating_sub(t)) as f64 / 1000.0);
    let outcome = |r: &Result<RunReport, modrob::coordinator::run::RunError>| match r {
        Ok(rep) if rep.halted.is_some() => format!("halted: {}", rep.halted.as_deref().unwrap_or("")),
        Ok(rep) if rep.unstable_at_s.is_some() => "stopped as unstable".to_string(),
        Ok(_) => "completed".to_string(),
        Err(e) => format!("error: {e}"),
    };
    let fs = link.bus().emulator().bus().with_medium(|i| i.stats());
    match row.expect {
        Expect::Tracks(limit) => {
            let ok = matches!(&r, Ok(rep) if rep.halted.is_none() && rep.unstable_at_s.is_none() && rep.reassemblies.is_empty() && rep.max_err_rad <= limit);
            let reaction = match &r {
                Ok(rep) => format!(
                    "{}: max ‖e‖ {:.1e} rad, {} feedback frames lost, {} deadline misses ({} dropped / {} corrupted on the wire)",
                    outcome(&r),
                    rep.max_err_rad,
                    rep.frames_lost,
                    rep.deadline_misses,
                    fs.dropped,
                    fs.corrupted
                ),
                Err(_) => outcome(&r),
            };
            Measured { reaction, pass: ok }
        }
        Expect::SafeStop(limit) => {
            let completed_normally = matches!(&r, Ok(rep) if rep.halted.is_none() && rep.unstable_at_s.is_none() && rep.reassemblies.is_empty());
            match *blocked_stop.borrow() {
                Some(periods) => {
                    let ok = periods.is_some_and(|p| p <= limit) && stopped_at_end && !completed_normally;
                    Measured {
                        reaction: format!(
                            "every drive stopped by its module's watchdog after {} periods (W = {w_cycles}); run: {}",
                            periods.map_or("—".into(), |p| p.to_string()),
                            outcome(&r)
                        ),
                        pass: ok,
                    }
                }
                None => {
                    let ms = since(injected.get());
                    let ok = stopped_at_end && !completed_normally && ms <= limit as f64;
                    Measured {
                        reaction: format!("safe stop, run over {ms:.0} ms after the fault; run: {}", outcome(&r)),
                        pass: ok,
                    }
                }
            }
        }
        Expect::TracksOrRecovers(limit) => {
            let ok = matches!(&r, Ok(rep) if rep.halted.is_none() && rep.unstable_at_s.is_none() && rep.max_err_rad <= limit);
            let reaction = match &r {
                Ok(rep) => format!(
                    "{}: max ‖e‖ {:.1e} rad, {} re-assembl{} on lost modules, {} feedback frames lost ({} dropped on the wire)",
                    outcome(&r),
                    rep.max_err_rad,
                    rep.reassemblies.len(),
                    if rep.reassemblies.len() == 1 { "y" } else { "ies" },
                    rep.frames_lost,
                    fs.dropped
                ),
                Err(_) => outcome(&r),
            };
            Measured { reaction, pass: ok }
        }
        Expect::StopsWithin(limit_ms) => {
            // The last tracking cycle: the coordinator's decision to stop (or to re-assemble).
            let ms = injected.get().map_or(0.0, |t| last_tick.get().saturating_sub(t) as f64 / 1000.0);
            let over = since(injected.get());
            let completed_normally = matches!(&r, Ok(rep) if rep.halted.is_none() && rep.unstable_at_s.is_none() && rep.reassemblies.is_empty());
            let err = match &r {
                Ok(rep) => format!(", max ‖e‖ {:.1e} rad", rep.max_err_rad),
                Err(_) => String::new(),
            };
            Measured {
                reaction: format!(
                    "tracking stopped {ms:.0} ms after the fault, drives {} when the run ended {over:.0} ms after it{err}; run: {}",
                    if stopped_at_end { "all stopped" } else { "NOT all stopped" },
                    outcome(&r)
                ),
                pass: stopped_at_end && !completed_normally && ms <= limit_ms as f64,
            }
        }
        Expect::Reassembles => match &r {
            Ok(rep) if !rep.reassemblies.is_empty() && rep.halted.is_none() => {
                let a = &rep.reassemblies[0];
                Measured {
                    reaction: format!(
                        "{} re-assembl{}: detected {:.0} ms after the fault ({}), downtime {:.0} ms; max ‖e‖ {:.1e} rad",
                        rep.reassemblies.len(),
                        if rep.reassemblies.len() == 1 { "y" } else { "ies" },
                        (a.t_bus * 1e6 - injected.get().unwrap_or(0) as f64).max(0.0) / 1000.0,
                        a.cause,
                        a.downtime_s * 1e3,
                        rep.max_err_rad
                    ),
                    pass: true,
                }
            }
            _ => Measured { reaction: outcome(&r), pass: false },
        },
    }
}

fn rows() -> Vec<Row> {
    use Expect::*;
    use Fault::*;
    use Phase::*;
    vec![
        Row { fault: Loss(0.01), phase: Tracking, expect: Tracks(0.01) },
        Row { fault: Loss(0.05), phase: Tracking, expect: TracksOrRecovers(0.01) },
        Row { fault: Loss(0.05), phase: Enable, expect: TracksOrRecovers(0.01) },
        Row { fault: Corrupt(0.01), phase: Tracking, expect: Tracks(0.01) },
        Row { fault: Delay(50), phase: Tracking, expect: Tracks(0.01) },
        // Beyond the 600 µs feedback deadline: the supervision stops the arm after
        // LATE_CYCLES_LIMIT = 10 incomplete cycles in a row (before it, the controller drove the
        // arm on stale feedback into joint 1's limit, 470 ms after a 200 µs delay began).
        Row { fault: Delay(200), phase: Tracking, expect: StopsWithin(100) },
        Row { fault: Delay(5000), phase: Tracking, expect: StopsWithin(100) },
        Row { fault: Babble, phase: Tracking, expect: SafeStop(12) },
        Row { fault: BusOff, phase: Tracking, expect: StopsWithin(500) },
        Row { fault: PowerCycle, phase: Tracking, expect: Reassembles },
        Row { fault: UnplugReplug, phase: Tracking, expect: Reassembles },
        Row { fault: CoordinatorSilence, phase: Tracking, expect: SafeStop(12) },
        Row { fault: Loss(0.01), phase: Reassembly, expect: Reassembles },
    ]
}

fn fault_name(f: Fault) -> String {
    match f {
        Fault::Loss(p) => format!("frame loss {:.0} %", p * 100.0),
        Fault::Corrupt(p) => format!("corrupted frames {:.0} %", p * 100.0),
        Fault::Delay(us) => format!("every frame delayed {us} µs"),
        Fault::Babble => "babbling node on id 0x001".into(),
        Fault::BusOff => "bus-off of joint module 3".into(),
        Fault::PowerCycle => "power cycle of joint module 2".into(),
        Fault::UnplugReplug => "last 3 modules unplugged, replugged after 0.5 s".into(),
        Fault::CoordinatorSilence => "coordinator silent (hangs)".into(),
    }
}

fn expect_name(e: Expect) -> String {
    match e {
        Expect::Tracks(x) => format!("keeps tracking, max ‖e‖ ≤ {x} rad"),
        Expect::SafeStop(n) => format!("every drive safely stopped within {n} periods"),
        Expect::Reassembles => "re-assembles and completes".into(),
        Expect::TracksOrRecovers(x) => format!("completes, max ‖e‖ ≤ {x} rad (re-assemblies allowed)"),
        Expect::StopsWithin(ms) => format!("tracking stopped within {ms} ms, every drive stopped at the end"),
    }
}

/// The README's copy of the table sits between these markers.
const START: &str = "<!-- fault-matrix: generated by tests/tests/fault_matrix.rs, do not edit -->";
const END: &str = "<!-- fault-matrix end -->";

#[test]
fn fault_matrix_every_fault_reaches_its_specified_end_state_and_the_readme_table_is_this_output() {
    let rows = rows();
    // Two rows at a time (the machine's cores); each row is its own emulator.
    let results: Vec<Measured> = std::thread::scope(|s| {
        let mut out = Vec::new();
        for pair in rows.chunks(2) {
            let handles: Vec<_> = pair.iter().map(|r| s.spawn(move || measure(r))).collect();
            out.extend(handles.into_iter().map(|h| h.join().expect("row panicked")));
        }
        out
    });
    let mut table =
        String::from("| fault | strikes during | specified end state | measured | |\n|---|---|---|---|---|\n");
    for (row, m) in rows.iter().zip(&results) {
        let phase = match row.phase {
            Phase::Enable => "discovery and enabling",
            Phase::Tracking => "tracking (t = 1 s)",
            Phase::Reassembly => "the re-assembly after a power cycle",
        };
        let _ = writeln!(
            table,
            "| {} | {phase} | {} | {} | {} |",
            fault_name(row.fault),
            expect_name(row.expect),
            m.reaction.replace('|', "/"),
            if m.pass { "pass" } else { "FAIL" }
        );
    }
    eprintln!("{table}");
    let failed: Vec<String> = rows
        .iter()
        .zip(&results)
        .filter(|(_, m)| !m.pass)
        .map(|(r, m)| format!("{}: {}", fault_name(r.fault), m.reaction))
        .collect();
    assert!(failed.is_empty(), "rows that missed their end state:\n{}", failed.join("\n"));

    let readme_path = concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md");
    let readme = std::fs::read_to_string(readme_path).unwrap();
    let block = format!("{START}\n{table}{END}");
    let (Some(a), Some(b)) = (readme.find(START), readme.find(END)) else {
        panic!("README.md has no fault-matrix markers; add\n{block}");
    };
    let current = &readme[a..b + END.len()];
    if current != block {
        if std::env::var_os("MODROB_BLESS").is_some() {
            std::fs::write(readme_path, readme.replace(current, &block)).unwrap();
        } else {
            panic!("README.md's fault matrix differs from what the code does; rerun with MODROB_BLESS=1 to update it:\n{table}");
        }
    }
}
