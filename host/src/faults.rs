//! The fault matrix (issue 15): faults the emulator can inject, when they strike, the end state
//! each must reach, and [`measure`], which runs one on the emulated lwa4p (firmware nodes as
//! threads, bit-timed CAN FD at 1 kHz, the realistic arm) and judges it. Used by the table-driven
//! test `tests/tests/fault_matrix.rs` (whose output is the README's reliability table) and by
//! `modrob soak` (random schedules of these faults, many runs in a row). Emulator only; nothing
//! here is on a cyclic path (the faults are injected from the run loop's tick hook).
//!
//! The joint faults (sensor, over-temperature, over-current) strike joint 1 of the third joint
//! module ([`sim::emulator::Emulator::inject_joint_fault`]); their rows also require the run to
//! say why it stopped, naming that module (1-based in chain order, as `modrob discover` lists it),
//! the joint and the cause.
//!
//! Reaction times are bus time from the injection: "stop" = until every drive has left operation
//! with zero torque (sampled every millisecond where the coordinator cannot act: babbling node,
//! coordinator silence), or the last tracking cycle (the coordinator's decision); "re-assembly" =
//! the coordinator's detection latency and downtime.

use crate::coordinator::bus::{CanBus, EmuBus};
use crate::coordinator::discovery::Options;
use crate::coordinator::link::Link;
use crate::coordinator::run::{run, Hooks, RunError, RunReport, RunSpec};
use crate::model::catalog::load_assembly;
use crate::model::ModuleInstance;
use protocol::can::cyclic::DriveState;
use sim::bus::fault::{FaultInjector, Faults};
use sim::bus::{CanFrame, Ideal};
use sim::emulator::{Emulator, JointFault};
use sim::presets::{control, watchdog};
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicU64, Ordering};

type Bus = EmuBus<FaultInjector<Ideal>>;

/// When the fault strikes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// From the start: discovery and enabling run under it.
    Enable,
    /// At t_ref = 1 s of tracking.
    Tracking,
    /// During the re-assembly that a power cycle at t_ref = 1 s starts.
    Reassembly,
}

#[derive(Clone, Copy, Debug)]
pub enum Fault {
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
    /// The encoder of joint 1 of the third joint module fails for good (every sample an error).
    SensorFault,
    /// The power stage of joint 1 of the third joint module reports over-temperature from then on.
    OverTemperature,
    /// The power stage of joint 1 of the third joint module reports over-current from then on.
    OverCurrent,
}

impl Fault {
    /// The emulator's joint fault behind this fault, if it is one.
    fn joint_fault(self) -> Option<JointFault> {
        match self {
            Fault::SensorFault => Some(JointFault::Sensor),
            Fault::OverTemperature => Some(JointFault::OverTemperature),
            Fault::OverCurrent => Some(JointFault::OverCurrent),
            _ => None,
        }
    }
}

/// The end state a row must reach.
#[derive(Clone, Copy, Debug)]
pub enum Expect {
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

/// One row of the matrix.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub fault: Fault,
    pub phase: Phase,
    pub expect: Expect,
}

/// What one row measured.
#[derive(Clone, Debug)]
pub struct Measured {
    /// One line: the reaction.
    pub reaction: String,
    /// Whether the specified end state was reached.
    pub pass: bool,
    /// Reaction time, ms (detection, stop or re-assembly; periods of 1 ms for the module-side
    /// stops), when the row has one.
    pub reaction_ms: Option<f64>,
    /// The run's supervision events (emergencies, lost modules, …; the report's `events`), for
    /// explaining a missed end state.
    pub events: Vec<String>,
}

/// The modules of assembly `name` and the emulator's view of them (data, connector, serial).
fn assembly(name: &str) -> Result<(Vec<ModuleInstance>, crate::coordinator::bus::EmuChain), String> {
    let m = load_assembly(name, None).map_err(|e| format!("assembly {name}: {e}"))?.modules;
    let a = crate::coordinator::bus::emulator_chain(&m);
    Ok((m, a))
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

/// Runs `row` once on the emulated `assembly` (built-in name or file; it needs at least three
/// joint modules and five modules) for `duration_s` of reference, the fault at t_ref = `at_s`,
/// fault PRNG seed `seed`, and judges it against its end state. `Err` only if the assembly or the
/// emulator cannot be set up.
pub fn measure(row: &Row, assembly_name: &str, duration_s: f64, at_s: f64, seed: u64) -> Result<Measured, String> {
    let (m, a) = assembly(assembly_name)?;
    let jm = joint_modules(&m);
    if jm.len() < 3 || m.len() < 5 {
        return Err(format!("assembly {assembly_name}: the fault matrix needs ≥ 3 joint modules and ≥ 5 modules"));
    }
    let opts = control(1000.0, true);
    let (w_cycles, _) = watchdog(&opts);
    let faults = match (row.phase, row.fault) {
        (Phase::Enable, Fault::Loss(p)) => Faults { drop_prob: p, ..Faults::default() },
        _ => Faults::default(),
    };
    let mut emu =
        Emulator::with_medium(&a, opts, FaultInjector::new(Ideal, faults, seed)).map_err(|e| e.to_string())?;
    let injected = Cell::new(None::<u64>);
    // A joint fault: joint 1 of the third joint module; the run must name it and its cause.
    let named = row.fault.joint_fault().map(|f| {
        let (kind, cause) = match f {
            JointFault::Sensor => ("sensor", "encoder"),
            JointFault::OverTemperature => ("drive", "over-temperature"),
            JointFault::OverCurrent => ("drive", "over-current"),
        };
        format!("module {} joint 1 {kind} fault: {cause}", jm[2] + 1)
    });
    if let (Phase::Enable, Some(f)) = (row.phase, row.fault.joint_fault()) {
        // Present from power-up: discovery and enabling run with it.
        emu.inject_joint_fault(jm[2], 0, f, 0).map_err(|e| e.to_string())?;
        injected.set(Some(0));
    }
    let mut link = Link::new(EmuBus::new(emu), 100);
    let progress = AtomicU64::new(0);
    let replug_at = Cell::new(None::<u64>);
    // Reaction measured inside the tick (coordinator blocked): periods until all stopped.
    let blocked_stop = RefCell::new(None::<Option<u64>>);
    let last_tick = Cell::new(0u64);
    let mut tick = |bus: &mut Bus, _t: f64| {
        let t_ref_ms = progress.load(Ordering::Relaxed);
        let now = bus.now_us();
        last_tick.set(now);
        if injected.get().is_none() && row.phase != Phase::Enable && t_ref_ms as f64 >= at_s * 1000.0 {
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
                (_, Fault::SensorFault | Fault::OverTemperature | Fault::OverCurrent) => {
                    if let Some(f) = row.fault.joint_fault() {
                        // The module exists (checked above): the injection cannot fail.
                        let _ = bus.emulator_mut().inject_joint_fault(jm[2], 0, f, now);
                    }
                }
            }
        }
        if replug_at.get().is_some_and(|at| now >= at) {
            replug_at.set(None);
            bus.emulator_mut().plug(m.len() - 1);
        }
    };
    let spec = RunSpec {
        duration_s: Some(duration_s),
        max_reassemblies: 3,
        discover: Options { expected: None, retries: 5, ..Options::default() },
        ..RunSpec::default()
    };
    let r = run(&mut link, &spec, &mut Hooks { tick: Some(&mut tick), progress: Some(&progress), ..Hooks::default() });
    let end = link.bus().now_us();
    let stopped_at_end = all_stopped(link.bus().emulator(), &jm);
    let since = |t0: Option<u64>| t0.map_or(0.0, |t| (end.saturating_sub(t)) as f64 / 1000.0);
    let outcome = |r: &Result<RunReport, RunError>| match r {
        Ok(rep) if rep.halted.is_some() => format!("halted: {}", rep.halted.as_deref().unwrap_or("")),
        Ok(rep) if rep.unstable_at_s.is_some() => "stopped as unstable".to_string(),
        Ok(_) => "completed".to_string(),
        Err(e) => format!("error: {e}"),
    };
    let fs = link.bus().emulator().bus().with_medium(|i| i.stats());
    // A joint fault's row also requires the run to say which module, joint and cause.
    let names_it = named.as_ref().is_none_or(|t| outcome(&r).contains(t.as_str()));
    let events = r.as_ref().map(|rep| rep.events.clone()).unwrap_or_default();
    let mut measured = match row.expect {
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
            Measured { events: Vec::new(), reaction, pass: ok, reaction_ms: None }
        }
        Expect::SafeStop(limit) => {
            let completed_normally = matches!(&r, Ok(rep) if rep.halted.is_none() && rep.unstable_at_s.is_none() && rep.reassemblies.is_empty());
            match *blocked_stop.borrow() {
                Some(periods) => {
                    let ok = periods.is_some_and(|p| p <= limit) && stopped_at_end && !completed_normally;
                    Measured {
                        events: Vec::new(),
                        reaction: format!(
                            "every drive stopped by its module's watchdog after {} periods (W = {w_cycles}); run: {}",
                            periods.map_or("—".into(), |p| p.to_string()),
                            outcome(&r)
                        ),
                        pass: ok,
                        reaction_ms: periods.map(|p| p as f64),
                    }
                }
                None => {
                    let ms = since(injected.get());
                    let ok = stopped_at_end && !completed_normally && ms <= limit as f64 && names_it;
                    Measured {
                        events: Vec::new(),
                        reaction: format!("safe stop, run over {ms:.0} ms after the fault; run: {}", outcome(&r)),
                        pass: ok,
                        reaction_ms: Some(ms),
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
            Measured { events: Vec::new(), reaction, pass: ok, reaction_ms: None }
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
                events: Vec::new(),
                reaction: format!(
                    "tracking stopped {ms:.0} ms after the fault, drives {} when the run ended {over:.0} ms after it{err}; run: {}",
                    if stopped_at_end { "all stopped" } else { "NOT all stopped" },
                    outcome(&r)
                ),
                pass: stopped_at_end && !completed_normally && ms <= limit_ms as f64 && names_it,
                reaction_ms: Some(ms),
            }
        }
        Expect::Reassembles => match &r {
            Ok(rep) if !rep.reassemblies.is_empty() && rep.halted.is_none() => {
                let a = &rep.reassemblies[0];
                let detect_ms = (a.t_bus * 1e6 - injected.get().unwrap_or(0) as f64).max(0.0) / 1000.0;
                Measured {
                    events: Vec::new(),
                    reaction_ms: Some(detect_ms),
                    reaction: format!(
                        "{} re-assembl{}: detected {:.0} ms after the fault ({}), downtime {:.0} ms; max ‖e‖ {:.1e} rad",
                        rep.reassemblies.len(),
                        if rep.reassemblies.len() == 1 { "y" } else { "ies" },
                        detect_ms,
                        a.cause,
                        a.downtime_s * 1e3,
                        rep.max_err_rad
                    ),
                    pass: true,
                }
            }
            _ => Measured { events: Vec::new(), reaction: outcome(&r), pass: false, reaction_ms: None },
        },
    };
    measured.events = events;
    Ok(measured)
}

/// max ‖e‖ a row that keeps tracking may reach, rad: within 3× of the 3.1e-3 rad the rows measure
/// (realistic emulated lwa4p, PB on Tab. B.1, `cargo test -p modrob-tests --test fault_matrix --
/// --nocapture`). The stop bounds below are likewise 3× the measured 9 ms (200 µs delay: 10 late
/// cycles) and 3 ms (5 ms delay, bus-off: the lost-module rule, 4 silent cycles).
pub const TRACK_LIMIT_RAD: f64 = 9e-3;

/// The matrix: every fault and phase with its specified end state.
pub fn rows() -> Vec<Row> {
    use Expect::*;
    use Fault::*;
    use Phase::*;
    vec![
        Row { fault: Loss(0.01), phase: Tracking, expect: Tracks(TRACK_LIMIT_RAD) },
        Row { fault: Loss(0.05), phase: Tracking, expect: TracksOrRecovers(TRACK_LIMIT_RAD) },
        Row { fault: Loss(0.05), phase: Enable, expect: TracksOrRecovers(TRACK_LIMIT_RAD) },
        Row { fault: Corrupt(0.01), phase: Tracking, expect: Tracks(TRACK_LIMIT_RAD) },
        Row { fault: Delay(50), phase: Tracking, expect: Tracks(TRACK_LIMIT_RAD) },
        // Beyond the 600 µs feedback deadline: the supervision stops the arm after
        // LATE_CYCLES_LIMIT = 10 incomplete cycles in a row (before it, the controller drove the
        // arm on stale feedback into joint 1's limit, 470 ms after a 200 µs delay began).
        Row { fault: Delay(200), phase: Tracking, expect: StopsWithin(27) },
        Row { fault: Delay(5000), phase: Tracking, expect: StopsWithin(6) },
        Row { fault: Babble, phase: Tracking, expect: SafeStop(12) },
        Row { fault: BusOff, phase: Tracking, expect: StopsWithin(6) },
        Row { fault: PowerCycle, phase: Tracking, expect: Reassembles },
        Row { fault: UnplugReplug, phase: Tracking, expect: Reassembles },
        Row { fault: CoordinatorSilence, phase: Tracking, expect: SafeStop(12) },
        Row { fault: Loss(0.01), phase: Reassembly, expect: Reassembles },
        // Joint faults: the module latches its fault at the next SYNC and the coordinator halts
        // on its emergency. Measured (see TRACK_LIMIT_RAD for the command): the run is over 2 ms
        // after each tracking fault; the hot drive from power-up fails the enable (timeout
        // 200 ms) with the run over 224 ms after power-up. Bounds within 3× of those.
        Row { fault: SensorFault, phase: Tracking, expect: SafeStop(6) },
        Row { fault: OverTemperature, phase: Tracking, expect: SafeStop(6) },
        Row { fault: OverCurrent, phase: Tracking, expect: SafeStop(6) },
        Row { fault: OverTemperature, phase: Enable, expect: SafeStop(600) },
    ]
}

/// The fault in words.
pub fn fault_name(f: Fault) -> String {
    match f {
        Fault::Loss(p) => format!("frame loss {:.0} %", p * 100.0),
        Fault::Corrupt(p) => format!("corrupted frames {:.0} %", p * 100.0),
        Fault::Delay(us) => format!("every frame delayed {us} µs"),
        Fault::Babble => "babbling node on id 0x001".into(),
        Fault::BusOff => "bus-off of joint module 3".into(),
        Fault::PowerCycle => "power cycle of joint module 2".into(),
        Fault::UnplugReplug => "last 3 modules unplugged, replugged after 0.5 s".into(),
        Fault::CoordinatorSilence => "coordinator silent (hangs)".into(),
        Fault::SensorFault => "encoder of joint module 3 fails".into(),
        Fault::OverTemperature => "over-temperature of joint module 3".into(),
        Fault::OverCurrent => "over-current of joint module 3".into(),
    }
}

/// The end state in words.
pub fn expect_name(e: Expect) -> String {
    match e {
        Expect::Tracks(x) => format!("keeps tracking, max ‖e‖ ≤ {x} rad"),
        Expect::SafeStop(n) => format!("every drive safely stopped within {n} periods"),
        Expect::Reassembles => "re-assembles and completes".into(),
        Expect::TracksOrRecovers(x) => format!("completes, max ‖e‖ ≤ {x} rad (re-assemblies allowed)"),
        Expect::StopsWithin(ms) => format!("tracking stopped within {ms} ms, every drive stopped at the end"),
    }
}
