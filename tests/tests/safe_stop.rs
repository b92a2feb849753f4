//! Every exit from a run after the drives may be enabled goes through the safe stop (issue 11,
//! item 1): a bus that fails one fallible call of the cycle — the SYNC, the collection of the
//! feedback, the command, the wait for the next period — in the first, a middle and the last cycle
//! of tracking makes `run` return the error, and on the way out the guard of
//! `modrob::coordinator::run` sends the quick stop and the disable-voltage broadcasts; in the
//! emulator every joint's brake is on and no drive is operation enabled within 5 periods of the
//! quick stop (the emulated drives brake on quick stop). A panic inside a control cycle unwinds
//! through the same stop. (Ctrl-C and SIGTERM: `host/tests/cli_signal.rs`, through the binary.)

use modrob::coordinator::bus::{BusCounters, BusError, CanBus, EmuBus, Frame};
use modrob::coordinator::link::Link;
use modrob::coordinator::run::{run, Hooks, RunSpec};
use modrob::model::catalog::load_assembly;
use protocol::can::cyclic::{DriveControl, DriveState};
use protocol::can::ids::{fd_command_len, SYNC};
use protocol::can::Message;
use std::cell::Cell;
use std::rc::Rc;

/// Control period of the runs, µs.
const PERIOD_US: u64 = 1000;
/// Largest time from the failed call to every joint braked and no drive enabled, measured
/// 2026-12-17 with `cargo test --workspace --test safe_stop -- --nocapture` on the realistic
/// emulator (500 µs after a failed command, 1000 µs after the other failures and after a panic:
/// the stop's first cycle waits for the next grid point), µs. The specification is the joints'
/// decelerate window (0 for the built-in joints) plus 5 periods; the test holds 3× the figure.
const MEASURED_HELD_US: u64 = 1000;

/// Which call of a cycle fails.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Call {
    /// Sending the SYNC.
    Sync,
    /// Receiving the feedback (between the SYNC and the command).
    Collect,
    /// Sending the command.
    Command,
    /// Receiving while waiting for the next period (after the command).
    Wait,
    /// No bus call fails: the cycle panics (the test's telemetry hook, called inside the cycle
    /// like the controller's step); the failure time is that cycle's SYNC.
    Panic,
}

/// Where the bus is in a cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Collect,
    Wait,
}

/// The emulated bus, failing one call once: `call` in the cycle that starts with SYNC number
/// `at_sync` (counted from 1). Records the drive-control broadcasts sent after the failure and
/// the bus time at which every joint was braked and none operation enabled.
struct Failing {
    bus: EmuBus,
    call: Call,
    at_sync: u64,
    /// SYNCs sent so far, shared with the test's telemetry hook.
    syncs: Rc<Cell<u64>>,
    phase: Phase,
    failed_at_us: Option<u64>,
    stops_after: Vec<DriveControl>,
    held_at_us: Option<u64>,
}

impl Failing {
    fn new(bus: EmuBus, call: Call, at_sync: u64, syncs: Rc<Cell<u64>>) -> Self {
        Failing {
            bus,
            call,
            at_sync,
            syncs,
            phase: Phase::Wait,
            failed_at_us: None,
            stops_after: Vec::new(),
            held_at_us: None,
        }
    }

    fn fail_now(&mut self, call: Call) -> bool {
        if self.failed_at_us.is_none() && self.call == call && self.syncs.get() == self.at_sync {
            self.failed_at_us = Some(self.bus.now_us());
            return true;
        }
        false
    }

    fn look(&mut self) {
        if self.failed_at_us.is_none() || self.held_at_us.is_some() {
            return;
        }
        let emu = self.bus.emulator();
        let n = emu.plant_dof();
        let braked = emu.brakes()[..n].iter().all(|b| *b);
        let none_enabled =
            (0..emu.modules()).all(|k| emu.node_state(k).is_none_or(|(_, _, d)| d != DriveState::OperationEnabled));
        if braked && none_enabled {
            self.held_at_us = Some(self.bus.now_us());
        }
    }
}

impl CanBus for Failing {
    fn in_process_emulator(&self) -> bool {
        self.bus.in_process_emulator()
    }
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        if frame.id == SYNC {
            self.syncs.set(self.syncs.get() + 1);
            self.phase = Phase::Collect;
            if self.fail_now(Call::Sync) {
                return Err(BusError::Full);
            }
            // The SYNC goes out; the cycle it starts panics.
            self.fail_now(Call::Panic);
        }
        if fd_command_len(frame.id).is_some() {
            if self.fail_now(Call::Command) {
                return Err(BusError::Full);
            }
            self.phase = Phase::Wait;
        }
        if self.failed_at_us.is_some() {
            if let Ok(Message::DriveControl(None, c)) = Message::parse(frame.id, &frame.data) {
                self.stops_after.push(c);
            }
        }
        self.bus.send(frame)
    }
    fn recv(&mut self) -> Result<Option<Frame>, BusError> {
        let call = if self.phase == Phase::Collect { Call::Collect } else { Call::Wait };
        if self.fail_now(call) {
            return Err(BusError::Full);
        }
        self.bus.recv()
    }
    fn wait_us(&mut self, dt_us: u64) {
        self.bus.wait_us(dt_us);
        self.look();
    }
    fn now_us(&self) -> u64 {
        self.bus.now_us()
    }
    fn stats(&self) -> Option<BusCounters> {
        self.bus.stats()
    }
    fn reset_stats(&mut self) {
        self.bus.reset_stats()
    }
}

fn bus(call: Call, at_sync: u64, syncs: Rc<Cell<u64>>) -> Link<Failing> {
    let m = load_assembly("lwa4p", None).unwrap().modules;
    let emu = modrob::coordinator::bus::emulate(&m, sim::presets::control(1000.0, true)).unwrap();
    Link::new(Failing::new(emu, call, at_sync, syncs), 100)
}

fn spec() -> RunSpec {
    RunSpec { duration_s: Some(0.3), ..RunSpec::default() }
}

/// SYNC numbers of the first and the last control cycle of a clean run (telemetry is pushed
/// once per control cycle, after that cycle's SYNC).
fn control_cycles() -> (u64, u64) {
    let syncs = Rc::new(Cell::new(0));
    let mut link = bus(Call::Sync, u64::MAX, syncs.clone());
    let (mut first, mut last) = (None, 0);
    let mut hook = |_: &modrob::telemetry::Sample| {
        first.get_or_insert(syncs.get());
        last = syncs.get();
    };
    let r = run(&mut link, &spec(), &mut Hooks { telemetry: Some(&mut hook), ..Hooks::default() }).unwrap();
    assert!(r.halted.is_none() && r.unstable_at_s.is_none(), "{r:?}");
    let first = first.unwrap();
    assert!(last > first + 100, "control cycles from SYNC {first} to {last}");
    (first, last)
}

/// After the failure: quick stop, then disable voltage went out, and every joint was braked with
/// no drive enabled within the bound. Returns how long that took, µs.
fn check_stopped(b: &Failing, what: &str) -> u64 {
    let failed = b.failed_at_us.unwrap_or_else(|| panic!("{what}: the fault never struck"));
    let qs = b.stops_after.iter().position(|c| *c == DriveControl::QuickStop);
    let dv = b.stops_after.iter().rposition(|c| *c == DriveControl::DisableVoltage);
    assert!(
        matches!((qs, dv), (Some(q), Some(d)) if q < d),
        "{what}: stop frames after the failure {:?}",
        b.stops_after
    );
    let held = b.held_at_us.unwrap_or_else(|| panic!("{what}: joints never all braked"));
    eprintln!("{what}: stop frames {:?}; all braked, none enabled {} µs later", b.stops_after, held - failed);
    assert!(
        held - failed <= (3 * MEASURED_HELD_US).min(5 * PERIOD_US),
        "{what}: braked {} µs after the failure (bound 3× the measured figure)",
        held - failed
    );
    held - failed
}

#[test]
fn every_failing_call_of_the_first_middle_and_last_cycle_ends_in_the_safe_stop() {
    let (first, last) = control_cycles();
    for at in [first, (first + last) / 2, last] {
        for call in [Call::Sync, Call::Collect, Call::Command, Call::Wait] {
            // The last cycle ends the run before its wait: its "wait" is the one of the cycle before.
            let at = if call == Call::Wait && at == last { at - 1 } else { at };
            let mut link = bus(call, at, Rc::new(Cell::new(0)));
            let e = run(&mut link, &spec(), &mut Hooks::default()).map(|_| ()).map_err(|e| e.to_string());
            let what = format!("{call:?} failing at SYNC {at} (control cycles {first}..={last}): {e:?}");
            assert!(e.is_err(), "{what}: the run did not report the failed call");
            check_stopped(link.bus(), &what);
        }
    }
}

#[test]
fn a_panic_inside_a_control_cycle_unwinds_through_the_safe_stop() {
    let (first, last) = control_cycles();
    for at in [first, (first + last) / 2, last] {
        let syncs = Rc::new(Cell::new(0));
        let mut link = bus(Call::Panic, at, syncs.clone());
        let mut hook = |_: &modrob::telemetry::Sample| {
            if syncs.get() == at {
                panic!("injected panic in control cycle {at}");
            }
        };
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run(&mut link, &spec(), &mut Hooks { telemetry: Some(&mut hook), ..Hooks::default() }).is_ok()
        }));
        assert!(r.is_err(), "cycle {at}: the panic did not propagate");
        check_stopped(link.bus(), &format!("panic in the cycle of SYNC {at} (control cycles {first}..={last})"));
    }
}
