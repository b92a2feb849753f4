//! Re-assembly during a run (thesis §2.1; `modrob::coordinator::run`, `modrob::coordinator::reassemble`): the emulated arm is
//! changed mid-trajectory by a re-assembly script, the coordinator notices, stops safely,
//! rediscovers, builds a fresh controller for the new chain and resumes the reference where it
//! stopped. Every figure is printed (`--nocapture`).

use modrob::coordinator::bus::{BusCounters, BusError, CanBus, EmuBus, Frame};
use modrob::coordinator::link::Link;
use modrob::coordinator::reassemble::Script;
use modrob::coordinator::run::{run, Hooks, RunReport, RunSpec};
use modrob::model::catalog::load_assembly;
use protocol::can::cyclic::DriveState;
use protocol::Unit;
use std::time::Instant;

/// A 6-DOF kit arm: kit/VI (7 DOF) with its first module, the two-axis `kit-joint2-large`, replaced
/// by the one-axis `kit-joint1`: base, joint1, offset link, two-axis offset, skew link, two-axis
/// small, straight link, joint1 (module 7, the last joint module), angled tool.
fn arm6() -> Vec<modrob::model::ModuleInstance> {
    let mut m = load_assembly("kit/VI", None).unwrap().modules;
    let j1 = modrob::model::catalog::builtin_catalog("kit").unwrap().module("kit-joint1").unwrap().data.clone();
    m[1].data = protocol::ModuleData { identity: protocol::Identity { serial: 111, ..j1.identity.clone() }, ..j1 };
    m
}

/// Largest factor between a measured figure and the threshold that guards it: a 3× regression fails.
const MARGIN: f64 = 3.0;

/// Figures of the two re-assembly runs, realistic emulator (`sim::presets::control`: reality gap
/// seed 1, encoder noise, differenced velocities), measured 2026-12-17 with
/// `cargo test -p modrob-tests --test reassembly -- --nocapture`: the latency from the change on the
/// bus (t = 2.0 s) to the event (s; a module is lost after 3 periods without feedback), the downtime
/// from the event to resumed tracking (s), and max ‖e‖ (rad).
const MEASURED_DETECT_S: f64 = 0.004;
const MEASURED_DOWNTIME_S: f64 = 0.098;
const MEASURED_SWAP_MAX_ERR_RAD: f64 = 2.882e-3;
/// max ‖e‖ of the unplug/plug run before the plug, after the restart, and including the window in
/// which the old controller carries the newly plugged, unknown module (rad).
const MEASURED_PLUG_BEFORE_RAD: f64 = 2.950e-3;
const MEASURED_PLUG_AFTER_RAD: f64 = 2.489e-3;
const MEASURED_PLUG_MAX_ERR_RAD: f64 = 2.950e-3;

fn spec(duration_s: f64) -> RunSpec {
    RunSpec { duration_s: Some(duration_s), ..RunSpec::default() }
}

fn print(name: &str, r: &RunReport, wall: f64) {
    eprintln!("{name}: {} modules, {} DOF at the end, max_err {:.3e} rad, rms {:.3e} rad, {} deadline misses, wall {wall:.1} s", r.modules, r.dof, r.max_err_rad, r.rms_err_rad, r.deadline_misses);
    for a in &r.reassemblies {
        eprintln!("  re-assembly at bus t = {:.3} s (t_ref {:.3} s): {}; stop after {:.1} periods; {} modules, {} DOF; downtime {:.3} s", a.t_bus, a.t_ref, a.cause, a.stop_periods, a.modules, a.dof, a.downtime_s);
    }
    for e in &r.events {
        eprintln!("  event: {e}");
    }
}

#[test]
fn a_joint_module_swapped_for_a_link_mid_trajectory_gives_a_5_dof_arm_that_resumes_tracking() {
    // Module 7 of `arm6` (the last joint1) becomes a straight link: 5 DOF.
    let m = arm6();
    let mut link = Link::new(modrob::coordinator::bus::emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
    let mut script = Script::parse("2.0 swap 7 kit:kit-link-straight   # joint → link").unwrap();
    let mut tick = |bus: &mut EmuBus, t: f64| script.tick(bus, t);
    let mut hooks = Hooks { tick: Some(&mut tick), ..Hooks::default() };
    let wall = Instant::now();
    let r = run(&mut link, &spec(4.0), &mut hooks).unwrap();
    let wall = wall.elapsed().as_secs_f64();
    print("swap", &r, wall);
    assert_eq!(r.reassemblies.len(), 1, "{r:?}");
    let a = &r.reassemblies[0];
    assert!(a.cause.contains("lost"), "{}", a.cause);
    assert_eq!((a.modules, a.dof), (m.len(), 5));
    assert_eq!((r.modules, r.dof), (m.len(), 5));
    let detect = a.t_bus - 2.0;
    assert!(detect > 0.0 && detect <= MARGIN * MEASURED_DETECT_S, "detected {detect} s after the swap");
    assert!(a.stop_periods <= 5.0, "{}", a.stop_periods);
    assert!(a.downtime_s > 0.0 && a.downtime_s <= MARGIN * MEASURED_DOWNTIME_S, "{}", a.downtime_s);
    assert!(r.max_err_rad <= MARGIN * MEASURED_SWAP_MAX_ERR_RAD, "{}", r.max_err_rad);
    assert!((r.duration_s - 4.0).abs() < 2e-3, "{}", r.duration_s);
    assert!(r.unstable_at_s.is_none());
}

/// The emulated bus with a watch on the drives after an unplug: from the unplug on, after every
/// wait, the first bus time at which no remaining joint module's drive is operation enabled, and
/// at which every remaining joint's brake is engaged.
struct Watch {
    bus: EmuBus,
    armed_us: Option<u64>,
    all_stopped_us: Option<u64>,
    all_braked_us: Option<u64>,
}

impl Watch {
    fn look(&mut self) {
        let Some(t0) = self.armed_us else { return };
        let now = self.bus.now_us();
        if now > t0 + 200_000 || (self.all_stopped_us.is_some() && self.all_braked_us.is_some()) {
            return;
        }
        let emu = self.bus.emulator();
        let joint_modules: Vec<usize> = (0..emu.modules())
            .filter(|&k| {
                emu.is_plugged(k) && emu.module_data(k).0.units.iter().any(|u| matches!(u, Unit::Joint { .. }))
            })
            .collect();
        if self.all_stopped_us.is_none()
            && joint_modules
                .iter()
                .all(|&k| emu.node_state(k).is_none_or(|(_, _, d)| d != DriveState::OperationEnabled))
        {
            self.all_stopped_us = Some(now);
        }
        let n = emu.plant_dof();
        if self.all_braked_us.is_none() && emu.brakes()[..n].iter().all(|b| *b) {
            self.all_braked_us = Some(now);
        }
    }
}

impl CanBus for Watch {
    fn in_process_emulator(&self) -> bool {
        self.bus.in_process_emulator()
    }
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.bus.send(frame)
    }
    fn recv(&mut self) -> Result<Option<Frame>, BusError> {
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

#[test]
fn a_module_unplugged_mid_trajectory_stops_safely_within_5_periods_and_plugged_back_restores_the_arm() {
    let m = arm6();
    let bus = modrob::coordinator::bus::emulate(&m, sim::presets::control(1000.0, true)).unwrap();
    let mut link = Link::new(Watch { bus, armed_us: None, all_stopped_us: None, all_braked_us: None }, 100);
    // Module 7 is the last joint module (joint1); the tool behind it goes too.
    let mut script = Script::parse("2.0 unplug 7\n4.0 plug all").unwrap();
    let bus_t = std::cell::Cell::new(0.0f64);
    let progress = std::sync::atomic::AtomicU64::new(0);
    let mut tick = |w: &mut Watch, t: f64| {
        bus_t.set(t);
        let before = script.log.len();
        script.tick(&mut w.bus, t);
        if before == 0 && !script.log.is_empty() {
            w.armed_us = Some(w.bus.now_us());
        }
    };
    // Per cycle: bus time of the previous cycle's tick (s), reference time tracked (ms), ‖e‖.
    let mut samples: Vec<(f64, u64, f64)> = Vec::new();
    let tele = |s: &modrob::telemetry::Sample| {
        let t_ref_ms = progress.load(std::sync::atomic::Ordering::Relaxed);
        samples.push((bus_t.get(), t_ref_ms, s.err_norm()));
    };
    let mut tele = tele;
    let mut hooks =
        Hooks { tick: Some(&mut tick), telemetry: Some(&mut tele), progress: Some(&progress), ..Hooks::default() };
    let wall = Instant::now();
    let r = run(&mut link, &spec(5.0), &mut hooks).unwrap();
    let wall = wall.elapsed().as_secs_f64();
    print("unplug / plug", &r, wall);
    let w = link.bus();
    let t0 = w.armed_us.unwrap();
    let period_us = 1000;
    let stopped = w.all_stopped_us.map(|t| (t - t0) as f64 / period_us as f64);
    let braked = w.all_braked_us.map(|t| (t - t0) as f64 / period_us as f64);
    eprintln!("  after the unplug at {:.4} s: no remaining drive operation enabled after {stopped:?} periods, every remaining brake engaged after {braked:?} periods", t0 as f64 * 1e-6);
    assert_eq!(r.reassemblies.len(), 2, "{r:?}");
    let (a, b) = (&r.reassemblies[0], &r.reassemblies[1]);
    assert!(a.cause.contains("lost"), "{}", a.cause);
    assert!(a.stop_periods <= 5.0, "{}", a.stop_periods);
    assert!(stopped.is_some_and(|p| p <= 5.0), "{stopped:?}");
    assert_eq!((a.modules, a.dof), (7, 5));
    assert!(b.cause.contains("plugged in"), "{}", b.cause);
    assert_eq!((b.modules, b.dof), (m.len(), 6));
    assert_eq!((r.modules, r.dof), (m.len(), 6));
    // Tracking error per assembly after its first 0.5 s of tracking (as the report's), split at
    // the plug: between mounting the modules (bus t = 4.0 s) and noticing them (the successor
    // probe, every 20 ms) the 5-DOF controller does not know the mass it carries.
    let starts = [0.0, a.t_ref, b.t_ref];
    let (mut before, mut blind, mut after) = (0.0f64, 0.0f64, 0.0f64);
    for (i, &(t, t_ref_ms, e)) in samples.iter().enumerate() {
        let tracking = i > 0 && samples[i - 1].1 != t_ref_ms;
        let t_ref = t_ref_ms as f64 * 1e-3;
        let start = starts.iter().copied().filter(|s| *s <= t_ref + 1e-9).fold(0.0, f64::max);
        if !tracking || t_ref - start < 0.5 {
            continue;
        }
        let x = if t < 4.0 {
            &mut before
        } else if t <= b.t_bus {
            &mut blind
        } else {
            &mut after
        };
        *x = x.max(e);
    }
    eprintln!("  max ‖e‖ after 0.5 s of tracking: {before:.3e} rad before the plug, {blind:.3e} rad between plugging (4.0 s) and noticing it ({:.3} s), {after:.3e} rad after the restart; report max_err {:.3e} rad", b.t_bus, r.max_err_rad);
    assert!(
        before <= MARGIN * MEASURED_PLUG_BEFORE_RAD && after <= MARGIN * MEASURED_PLUG_AFTER_RAD,
        "{before} {after}"
    );
    // Including the window in which the old controller carries the new, unknown module (at most
    // one probe period, `CyclicOptions::probe_us` = 20 ms).
    assert!(r.max_err_rad <= MARGIN * MEASURED_PLUG_MAX_ERR_RAD, "{}", r.max_err_rad);
    assert!(r.unstable_at_s.is_none());
}
