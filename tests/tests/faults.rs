//! Fault injection on the emulated bus, end to end (`modrob::coordinator::run` / `modrob::coordinator::cyclic` against the
//! firmware nodes of `sim::emulator`): random frame loss, a coordinator that falls silent, a
//! corrupt record, a module going bus-off, and a candump capture of a run decoded with the
//! project's own DBC (`protocol/modrob.dbc`). Every measured figure is printed (`--nocapture`).

use modrob::coordinator::bus::{sim_serial, CanBus, EmuBus};
use modrob::coordinator::cyclic::{Cyclic, CyclicError, CyclicOptions, Event};
use modrob::coordinator::discovery::{discover, DiscoverError, Options};
use modrob::coordinator::link::Link;
use modrob::coordinator::run::{run, torque_limits, Hooks, RunError, RunSpec};
use modrob::dynamics::{gravity, DynModel};
use modrob::model::catalog::load_assembly;
use modrob::model::{ModuleInstance, MAX_DOF};
use protocol::can::cyclic::DriveState;
use protocol::can::ids;
use protocol::can::nmt::ErrorCode;
use protocol::ModuleData;
use sim::bus::candump::{parse_log, Capture};
use sim::bus::fault::{FaultInjector, Faults};
use sim::bus::{Ideal, Medium};
use sim::emulator::Emulator;
use sim::presets::{control, watchdog};
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

type Assembly = Vec<(ModuleData<f64>, usize, u32)>;

/// The modules of a built-in assembly and the emulator's view of it (data, connector, serial).
fn assembly(name: &str) -> (Vec<ModuleInstance>, Assembly) {
    let m = load_assembly(name, None).unwrap().modules;
    let a = m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
    (m, a)
}

fn link_over<M: Medium + 'static>(a: &Assembly, medium: M) -> Link<EmuBus<M>> {
    Link::new(EmuBus::new(Emulator::with_medium(a, control(1000.0, true), medium).unwrap()), 100)
}

/// Indices of the modules that have joints.
fn joint_modules(m: &[ModuleInstance]) -> Vec<usize> {
    (0..m.len()).filter(|&k| m[k].data.joint_count() > 0).collect()
}

fn drive_states<M: Medium + 'static>(emu: &Emulator<M>, modules: &[usize]) -> Vec<DriveState> {
    modules.iter().map(|&k| emu.node_state(k).expect("module powered").2).collect()
}

// ---------------------------------------------------------------------------------------------
// 1. Random frame loss
// ---------------------------------------------------------------------------------------------

#[test]
fn one_percent_random_frame_loss_keeps_tracking() {
    let (m, a) = assembly("lwa4p");
    let faults = Faults { drop_prob: 0.01, ..Faults::default() };
    let mut link = link_over(&a, FaultInjector::new(Ideal, faults, 11));
    let spec = RunSpec {
        duration_s: Some(6.0),
        discover: Options { expected: Some(m.len()), retries: 5, ..Options::default() },
        ..RunSpec::default()
    };
    let wall = Instant::now();
    let r = run(&mut link, &spec, &mut Hooks::default()).unwrap_or_else(|e| panic!("run under 1 % loss: {e}"));
    let fs = link.bus().emulator().bus().with_medium(|f| f.stats());
    eprintln!(
        "1 % loss: max_err {:.3e} rad, rms {:.3e} rad, frames_lost {}, deadline_misses {}, wire: {} frames seen, {} dropped; tracked {:.3} s, wall {:.2} s; events {:?}",
        r.max_err_rad,
        r.rms_err_rad,
        r.frames_lost,
        r.deadline_misses,
        fs.seen,
        fs.dropped,
        r.duration_s,
        wall.elapsed().as_secs_f64(),
        r.events
    );
    assert_eq!((r.modules, r.dof), (m.len(), 6));
    assert!(r.reassemblies.is_empty(), "{:?}", r.reassemblies);
    assert!(r.unstable_at_s.is_none());
    assert!((r.duration_s - 6.0).abs() < 2e-3, "{}", r.duration_s);
    assert!(r.max_err_rad <= MARGIN * MEASURED_LOSS_1PCT_MAX_ERR_RAD, "max_err {}", r.max_err_rad);
    assert!(r.frames_lost > 0, "no feedback frame lost at 1 % loss");
    assert!(fs.dropped > 0);
}

// ---------------------------------------------------------------------------------------------
// 2. Silent coordinator
// ---------------------------------------------------------------------------------------------

#[test]
fn silent_coordinator_puts_every_module_in_quick_stop_within_its_watchdog() {
    let (m, a) = assembly("lwa4p");
    let opts = control(1000.0, true);
    let (w_cycles, w_us) = watchdog(&opts);
    let mut emu = Emulator::new(&a, opts).unwrap();
    // A pose under gravity load (lwa4p's zero pose is upright): joints 2 and 3 bent.
    let mut q0 = vec![0.0; emu.q().len()];
    q0[1] = 0.6;
    q0[2] = 0.6;
    emu.set_state(&q0, &vec![0.0; q0.len()]);
    let mut link = Link::new(EmuBus::new(emu), 100);
    let d = discover(&mut link, &Options { expected: Some(m.len()), ..Options::default() }).unwrap();
    let model = d.synthesis.model.clone();
    let n = model.dof();
    let copt = CyclicOptions::for_rate(1000.0, true);
    let mut cyc = Cyclic::new(&d, &torque_limits(&d), copt).unwrap();
    let dm = DynModel::new(&model);
    let bus = link.bus_mut();
    cyc.enable(bus, 200_000, |q, _, tau| gravity(&dm, q, tau)).unwrap();
    let mut tau = [0.0; MAX_DOF];
    let mut t_last = 0;
    for k in 0..300 {
        if k > 0 {
            cyc.wait_next(bus).unwrap();
        }
        cyc.sync(bus).unwrap();
        assert!(cyc.collect(bus).unwrap(), "cycle {k}: feedback incomplete");
        gravity(&dm, cyc.q(), &mut tau[..n]);
        cyc.command(bus, &tau[..n]).unwrap();
        t_last = bus.now_us();
    }
    assert!(cyc.all_enabled());
    if let Some(e) = cyc.next_event() {
        panic!("event while holding: {e}");
    }
    let jm = joint_modules(&m);
    let emu = bus.emulator_mut();
    assert!(drive_states(emu, &jm).iter().all(|s| *s == DriveState::OperationEnabled));
    assert!(
        emu.drive_torque().iter().any(|t| t.abs() > 1.0),
        "gravity compensation holds the arm: {:?}",
        emu.drive_torque()
    );
    // The coordinator falls silent: no SYNC, no command. Watch every joint module's drive.
    let bound = w_us + copt.period_us;
    let mut left: Vec<Option<u64>> = vec![None; jm.len()];
    while left.iter().any(|l| l.is_none()) && emu.now_us() <= t_last + bound + 5_000 {
        emu.advance(100);
        let now = emu.now_us();
        for (i, s) in drive_states(emu, &jm).into_iter().enumerate() {
            if left[i].is_none() && s != DriveState::OperationEnabled {
                left[i] = Some(now - t_last);
            }
        }
    }
    let left: Vec<u64> = left.iter().map(|l| l.expect("a drive stayed enabled")).collect();
    eprintln!("silent coordinator: watchdog {w_cycles} cycles = {w_us} µs, bound {bound} µs; drives left operation enabled after {left:?} µs (modules {jm:?})");
    for (i, &dt) in left.iter().enumerate() {
        assert!(dt <= bound, "module {}: drive enabled {dt} µs after the last command (bound {bound} µs)", jm[i]);
    }
    let q_stop = emu.q();
    let states = drive_states(emu, &jm);
    eprintln!("silent coordinator: states {states:?}, torques {:?}, brakes {:?}", emu.drive_torque(), emu.brakes());
    // Stays so for 1 s: no torque, brakes on, the joints where they stopped.
    let end = emu.now_us() + 1_000_000;
    let mut drift = 0.0f64;
    while emu.now_us() < end {
        emu.advance(10_000);
        assert!(emu.drive_torque().iter().all(|t| *t == 0.0), "torque after the stop: {:?}", emu.drive_torque());
        assert!(emu.brakes().iter().all(|b| *b), "brake released: {:?}", emu.brakes());
        let states = drive_states(emu, &jm);
        assert!(
            states.iter().all(|s| !matches!(s, DriveState::OperationEnabled | DriveState::ReadyToSwitchOn)),
            "{states:?}"
        );
        drift = emu.q().iter().zip(&q_stop).map(|(a, b)| (a - b).abs()).fold(drift, f64::max);
    }
    assert!(drift == 0.0, "joints moved by {drift} rad under engaged brakes");
    // Every joint module reported its command watchdog.
    cyc.drain(link.bus_mut()).unwrap();
    let mut timeouts = vec![0; m.len()];
    while let Some(e) = cyc.next_event() {
        if let Event::Emergency { module, code, .. } = e {
            if code == ErrorCode::COMMAND_TIMEOUT.0 && module < m.len() {
                timeouts[module] += 1;
            }
        }
    }
    eprintln!(
        "silent coordinator: command-watchdog emergencies per module {timeouts:?}; joints moved {drift} rad in 1 s"
    );
    for &k in &jm {
        assert!(timeouts[k] >= 1, "module {k} sent no command-watchdog emergency: {timeouts:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Corrupt record
// ---------------------------------------------------------------------------------------------

#[test]
fn corrupt_record_never_enables_control_and_the_error_names_the_module() {
    let (m, mut a) = assembly("lwa4p");
    let k = joint_modules(&m)[2];
    // An invalid value that encodes and passes the firmware's boot check but not the
    // coordinator's validation: a negative velocity limit.
    let protocol::Unit::Joint { limits, .. } =
        a[k].0.units.iter_mut().find(|u| matches!(u, protocol::Unit::Joint { .. })).unwrap()
    else {
        unreachable!()
    };
    limits.velocity_max = -1.0;
    let serial = a[k].2;
    let mut link = link_over(&a, Capture::new(Ideal, Vec::<u8>::new()));
    let ticks = Cell::new(0u64);
    let mut tick = |_: &mut EmuBus<Capture<Ideal, Vec<u8>>>, _: f64| ticks.set(ticks.get() + 1);
    let spec = RunSpec {
        duration_s: Some(1.0),
        discover: Options { expected: Some(m.len()), ..Options::default() },
        ..RunSpec::default()
    };
    let e = run(&mut link, &spec, &mut Hooks { tick: Some(&mut tick), ..Hooks::default() }).unwrap_err();
    let msg = e.to_string();
    eprintln!(
        "corrupt record in module {k} (serial {serial:#010x}): `{msg}` after {} µs of bus time, {} control cycles",
        link.bus().now_us(),
        ticks.get()
    );
    assert!(
        matches!(&e, RunError::Discover(DiscoverError::Corrupt { index, serial: s, .. }) if *index == k && *s == serial),
        "{e:?}"
    );
    assert!(msg.contains(&format!("module {} (serial {serial})", k + 1)), "{msg}");
    assert_eq!(ticks.get(), 0, "control cycles ran");
    // Nothing on the wire ever enabled a drive: no drive control, no SYNC, no command, and no
    // feedback (no joint was ever sampled for control).
    let emu = link.bus().emulator();
    let log = emu.bus().with_medium(|c| String::from_utf8(c.output().clone()).unwrap());
    let records = parse_log(&log).unwrap();
    let cyclic: Vec<u16> = records
        .iter()
        .filter_map(|r| r.frame.standard_id())
        .filter(|&id| {
            id == ids::SYNC
                || matches!(ids::classify(id), Some(ids::IdKind::Command(_) | ids::IdKind::CommandFd))
                || (ids::FEEDBACK_BASE..ids::DRIVE_CONTROL_BASE + 64).contains(&id)
        })
        .collect();
    eprintln!(
        "corrupt record: {} frames on the wire, {} SYNC/command/feedback/drive-control frames",
        records.len(),
        cyclic.len()
    );
    assert!(cyclic.is_empty(), "cyclic frames on the wire: {cyclic:x?}");
    let states = drive_states(emu, &joint_modules(&m));
    assert!(states.iter().all(|s| *s != DriveState::OperationEnabled), "{states:?}");
    assert!(emu.drive_torque().iter().all(|t| *t == 0.0), "{:?}", emu.drive_torque());
}

// ---------------------------------------------------------------------------------------------
// 4. Bus-off
// ---------------------------------------------------------------------------------------------

#[test]
fn bus_off_module_is_detected_reported_and_the_arm_stopped_safely() {
    let (m, a) = assembly("lwa4p");
    let jm = joint_modules(&m);
    let k = jm[2];
    let serial = a[k].2;
    let mut link = link_over(&a, FaultInjector::new(Ideal, Faults::default(), 1));
    let ep = link.bus().emulator().endpoint_index(k);
    let progress = AtomicU64::new(0);
    let off_at = Cell::new(None::<u64>);
    let mut tick = |bus: &mut EmuBus<FaultInjector<Ideal>>, _: f64| {
        if off_at.get().is_none() && progress.load(Ordering::Relaxed) >= 1000 {
            let now = bus.now_us();
            bus.emulator().bus().with_medium(|f| f.bus_off(ep, now));
            off_at.set(Some(now));
        }
    };
    let spec = RunSpec {
        duration_s: Some(5.0),
        max_reassemblies: 1,
        discover: Options { expected: Some(m.len()), ..Options::default() },
        ..RunSpec::default()
    };
    let wall = Instant::now();
    let r = run(&mut link, &spec, &mut Hooks { tick: Some(&mut tick), progress: Some(&progress), ..Hooks::default() });
    let end = link.bus().now_us();
    let off = off_at.get().expect("bus-off injected");
    eprintln!(
        "bus-off of module {k} (endpoint {ep}) at {:.3} s (t_ref {} ms): run ended at {:.3} s bus time ({:.2} s wall): {:?}",
        off as f64 * 1e-6,
        progress.load(Ordering::Relaxed),
        end as f64 * 1e-6,
        wall.elapsed().as_secs_f64(),
        r.as_ref().map_err(|e| e.to_string())
    );
    // The module is lost (no feedback, then no heartbeat): safe stop, re-assembly. It stays
    // bus-off, so the rediscovery cannot find the chain of `expected` modules (the module behind
    // it still has its enable-in: the deaf module never got the discovery reset) and the run
    // fails, naming the lost module.
    let e = r.expect_err("a bus-off module cannot be rediscovered: the run must fail");
    let msg = e.to_string();
    // The bus-off node released its successor's enable line (firmware `Node::bus_off`), so the
    // rediscovery names it silent instead of mistaking its successor for it.
    assert!(
        matches!(&e, RunError::Rediscover { cause, error: DiscoverError::Silent { index, .. } } if cause.contains("lost") && *index == k),
        "{e:?}"
    );
    assert!(msg.contains(&format!("module {} (serial {serial:#010x}) lost", k + 1)), "{msg}");
    assert!(end - off < 1_000_000, "the run took {} µs after the bus-off", end - off);
    // The arm is stopped: no drive enabled, no torque, every brake engaged.
    let emu = link.bus().emulator();
    let states = drive_states(emu, &jm);
    eprintln!("bus-off: drive states {states:?}, torques {:?}, brakes {:?}", emu.drive_torque(), emu.brakes());
    assert!(
        states.iter().all(|s| !matches!(s, DriveState::OperationEnabled | DriveState::QuickStopActive)),
        "{states:?}"
    );
    assert!(emu.drive_torque().iter().all(|t| *t == 0.0), "{:?}", emu.drive_torque());
    assert!(emu.brakes().iter().all(|b| *b), "{:?}", emu.brakes());
}

// ---------------------------------------------------------------------------------------------
// 5. Capture decoded with the DBC
// ---------------------------------------------------------------------------------------------

#[derive(Debug)]
struct DbcSignal {
    name: String,
    /// `None`: always present; `Some(None)`: the multiplexer; `Some(Some(v))`: present when the
    /// multiplexer is `v`.
    mux: Option<Option<u64>>,
    start: usize,
    len: usize,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
}

#[derive(Debug)]
struct DbcMessage {
    id: u16,
    name: String,
    len: usize,
    fd: bool,
    signals: Vec<DbcSignal>,
}

/// A minimal DBC reader: `BO_`, `SG_` (little-endian signals only, as the project's DBC has) and
/// the `VFrameFormat` attribute.
fn parse_dbc(text: &str) -> Vec<DbcMessage> {
    let mut out: Vec<DbcMessage> = Vec::new();
    for line in text.lines() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix("BO_ ") {
            let (head, tail) = rest.split_once(':').unwrap();
            let mut h = head.split_whitespace();
            let id: u16 = h.next().unwrap().parse().unwrap();
            let name = h.next().unwrap().to_string();
            let len = tail.split_whitespace().next().unwrap().parse().unwrap();
            out.push(DbcMessage { id, name, len, fd: false, signals: Vec::new() });
        } else if let Some(rest) = t.strip_prefix("SG_ ") {
            let (head, tail) = rest.split_once(" : ").unwrap();
            let mut h = head.split_whitespace();
            let name = h.next().unwrap().to_string();
            let mux = h.next().map(|m| if m == "M" { None } else { Some(m.trim_start_matches('m').parse().unwrap()) });
            let mut tl = tail.split_whitespace();
            let (start, rest) = tl.next().unwrap().split_once('|').unwrap();
            let (len, order) = rest.split_once('@').unwrap();
            assert!(order.starts_with('1'), "{line}: big-endian signal");
            let (factor, offset) = tl.next().unwrap().trim_matches(|c| c == '(' || c == ')').split_once(',').unwrap();
            let (min, max) = tl.next().unwrap().trim_matches(|c| c == '[' || c == ']').split_once('|').unwrap();
            out.last_mut().unwrap().signals.push(DbcSignal {
                name,
                mux,
                start: start.parse().unwrap(),
                len: len.parse().unwrap(),
                signed: order.ends_with('-'),
                factor: factor.parse().unwrap(),
                offset: offset.parse().unwrap(),
                min: min.parse().unwrap(),
                max: max.parse().unwrap(),
            });
        } else if let Some(rest) = t.strip_prefix("BA_ \"VFrameFormat\" BO_ ") {
            let mut p = rest.trim_end_matches(';').split_whitespace();
            let id: u16 = p.next().unwrap().parse().unwrap();
            let v: u8 = p.next().unwrap().parse().unwrap();
            out.iter_mut().find(|m| m.id == id).unwrap().fd = v == 14 || v == 15;
        }
    }
    out
}

/// Raw little-endian bits `start..start+len` of `data` (sign-extended if `signed`).
fn raw_bits(data: &[u8], start: usize, len: usize, signed: bool) -> i64 {
    let mut v: u64 = 0;
    for i in 0..len {
        let b = start + i;
        if data[b / 8] >> (b % 8) & 1 != 0 {
            v |= 1 << i;
        }
    }
    if signed && len < 64 && v >> (len - 1) & 1 != 0 {
        (v | !0u64 << len) as i64
    } else {
        v as i64
    }
}

/// The physical values of the signals present in `data`: (name, value).
fn decode(m: &DbcMessage, data: &[u8]) -> Vec<(String, f64)> {
    let switch =
        m.signals.iter().find(|s| s.mux == Some(None)).map(|s| raw_bits(data, s.start, s.len, s.signed) as u64);
    m.signals
        .iter()
        .filter(|s| match s.mux {
            None | Some(None) => true,
            Some(Some(v)) => switch == Some(v),
        })
        .filter(|s| s.start + s.len <= data.len() * 8)
        .map(|s| {
            let v = raw_bits(data, s.start, s.len, s.signed) as f64 * s.factor + s.offset;
            assert!(
                v >= s.min - 1e-9 && v <= s.max + 1e-9,
                "{}.{} = {v} outside [{}, {}]",
                m.name,
                s.name,
                s.min,
                s.max
            );
            (s.name.clone(), v)
        })
        .collect()
}

fn value(sig: &[(String, f64)], name: &str) -> f64 {
    sig.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("signal {name} missing")).1
}

/// (bus time µs, q, q̇) of the plant.
type PlantSample = (u64, Vec<f64>, Vec<f64>);

#[test]
fn a_capture_of_a_run_decodes_with_the_projects_dbc() {
    let (m, a) = assembly("lwa4p");
    let mut link = link_over(&a, Capture::new(Ideal, Vec::<u8>::new()));
    // Plant state once per control cycle (after the cycle's feedback is in).
    let plant: RefCell<Vec<PlantSample>> = RefCell::new(Vec::new());
    let mut tick = |bus: &mut EmuBus<Capture<Ideal, Vec<u8>>>, _: f64| {
        let e = bus.emulator();
        plant.borrow_mut().push((bus.now_us(), e.q(), e.qd()));
    };
    let spec = RunSpec {
        duration_s: Some(0.5),
        discover: Options { expected: Some(m.len()), ..Options::default() },
        ..RunSpec::default()
    };
    let r = run(&mut link, &spec, &mut Hooks { tick: Some(&mut tick), ..Hooks::default() }).unwrap();
    let plant = plant.into_inner();
    let emu = link.bus().emulator();
    let lsb = (0..r.dof).map(|j| emu.encoder_resolution(j)).fold(0.0, f64::max);
    // The encoder step plus 6 σ of the realistic emulator's encoder noise.
    let tol = lsb * (1.0 + 6.0 * sim::presets::REALISTIC_ENCODER_NOISE);
    let log = emu.bus().with_medium(|c| String::from_utf8(c.output().clone()).unwrap());
    let records = parse_log(&log).unwrap_or_else(|(line, e)| panic!("capture line {line}: {e}"));
    let dbc = parse_dbc(include_str!("../../protocol/modrob.dbc"));
    // Feedback node address → plant joint (addresses in chain order, a module takes max(1, J)).
    let mut joint_of_node = [None; 64];
    let (mut address, mut joint) = (1usize, 0usize);
    for mi in &m {
        let jc = mi.data.joint_count();
        for j in 0..jc {
            joint_of_node[address + j] = Some(joint + j);
        }
        address += jc.max(1);
        joint += jc;
    }
    let mut per_name: std::collections::BTreeMap<String, u64> = Default::default();
    let mut last_sync: Option<(u64, u8)> = None;
    let (mut syncs, mut feedback, mut compared) = (0u64, 0u64, 0u64);
    let mut max_dev = 0.0f64;
    let mut last_t = 0;
    let mut short_segments = 0;
    for (i, rec) in records.iter().enumerate() {
        assert!(rec.t_us >= last_t, "line {}: time goes back", i + 1);
        last_t = rec.t_us;
        let f = &rec.frame;
        let id = f.standard_id().unwrap_or_else(|| panic!("line {}: extended identifier", i + 1));
        let msg = dbc
            .iter()
            .find(|d| d.id == id)
            .unwrap_or_else(|| panic!("line {}: identifier {id:#x} not in the DBC", i + 1));
        let data = embedded_can::Frame::data(f);
        // The DBC length is the largest payload: an FD command carries the arm's joints only, the
        // last segment of a transfer its remaining bytes; everything else is exactly its length.
        let sig = decode(msg, data);
        if msg.fd {
            assert!(
                data.len() <= msg.len && protocol::can::timing::fd_dlc(data.len()).is_some(),
                "line {}: {} with {} bytes",
                i + 1,
                msg.name,
                data.len()
            );
        } else if msg.name.contains("_SEG_N") && data.len() < msg.len {
            assert!(
                data.len() >= 2 && value(&sig, "Last") == 1.0,
                "line {}: short {} of {} bytes is not the last",
                i + 1,
                msg.name,
                data.len()
            );
            short_segments += 1;
        } else {
            assert_eq!(data.len(), msg.len, "line {}: {} length", i + 1, msg.name);
        }
        *per_name.entry(msg.name.split("_N").next().unwrap().to_string()).or_default() += 1;
        if id == ids::SYNC {
            let c = value(&sig, "Counter") as u8;
            if let Some((_, prev)) = last_sync {
                assert_eq!(c, prev.wrapping_add(1), "line {}: SYNC counter", i + 1);
            }
            last_sync = Some((rec.t_us, c));
            syncs += 1;
        } else if msg.name.starts_with("FEEDBACK_N") {
            feedback += 1;
            let (t_sync, c) = last_sync.expect("feedback before any SYNC");
            assert_eq!(value(&sig, "CycleMod4") as u8, c % 4, "line {}: cycle tag", i + 1);
            let j = joint_of_node[(id - ids::FEEDBACK_BASE) as usize].expect("feedback of a joint node");
            // The node samples at the end of the plant sub-step (100 µs) in which the SYNC
            // arrived; the plant state at the cycle's tick, taken back to that instant.
            let t_sample = t_sync.div_ceil(100) * 100;
            if let Some((t, q, qd)) = plant.iter().find(|(t, ..)| *t >= rec.t_us && *t < t_sync + 1000) {
                let q_sample = q[j] - qd[j] * (*t - t_sample) as f64 * 1e-6;
                let dev = (value(&sig, "Position") - q_sample).abs();
                max_dev = max_dev.max(dev);
                compared += 1;
                assert!(
                    dev <= tol,
                    "line {}: joint {} position {} vs plant {q_sample} (±{tol})",
                    i + 1,
                    j + 1,
                    value(&sig, "Position")
                );
            }
        }
    }
    eprintln!(
        "capture: {} lines, {syncs} SYNC, {feedback} feedback ({compared} compared with the plant, largest deviation {max_dev:.3e} rad, encoder step {lsb:.3e} rad, bound {tol:.3e} rad), {short_segments} short last segments; by message {per_name:?}; run {r:?}",
        records.len()
    );
    assert!(syncs >= 500, "{syncs} SYNCs");
    assert!(compared >= 6 * 450, "{compared} feedback frames compared");
}

/// Bus-off of one endpoint during a time window (set through `Bus::with_medium`), around `M`.
struct BusOffWindow<M> {
    inner: M,
    node: sim::bus::NodeIndex,
    from_ns: u64,
    until_ns: u64,
}

impl<M: Medium> Medium for BusOffWindow<M> {
    fn on_wire(&mut self, t: &sim::bus::Transfer) -> sim::bus::Fate {
        self.inner.on_wire(t)
    }
    fn is_bus_off(&self, node: sim::bus::NodeIndex, now_ns: u64) -> bool {
        (node == self.node && now_ns >= self.from_ns && now_ns < self.until_ns) || self.inner.is_bus_off(node, now_ns)
    }
    fn contender(&mut self, now_ns: u64) -> Option<sim::bus::CanFrame> {
        self.inner.contender(now_ns)
    }
    fn next_change_ns(&self, now_ns: u64) -> Option<u64> {
        [self.from_ns, self.until_ns].into_iter().filter(|&t| t > now_ns).chain(self.inner.next_change_ns(now_ns)).min()
    }
}

#[test]
fn transient_bus_off_rediscovers_but_the_latched_watchdog_fault_stops_the_run_safely() {
    let (m, a) = assembly("lwa4p");
    let k = joint_modules(&m)[1];
    let serial = a[k].2;
    let mut link =
        link_over(&a, BusOffWindow { inner: Ideal, node: usize::MAX, from_ns: u64::MAX, until_ns: u64::MAX });
    let ep = link.bus().emulator().endpoint_index(k);
    let progress = AtomicU64::new(0);
    let off_at = Cell::new(None::<u64>);
    let mut tick = |bus: &mut EmuBus<BusOffWindow<Ideal>>, _: f64| {
        if off_at.get().is_none() && progress.load(Ordering::Relaxed) >= 1000 {
            let now = bus.now_us();
            bus.emulator().bus().with_medium(|w| {
                w.node = ep;
                w.from_ns = now * 1000;
                w.until_ns = (now + 20_000) * 1000;
            });
            off_at.set(Some(now));
        }
    };
    let spec = RunSpec {
        duration_s: Some(3.0),
        max_reassemblies: 2,
        discover: Options { expected: Some(m.len()), ..Options::default() },
        ..RunSpec::default()
    };
    let r = run(&mut link, &spec, &mut Hooks { tick: Some(&mut tick), progress: Some(&progress), ..Hooks::default() });
    eprintln!(
        "transient bus-off (20 ms) of module {k} at {:?} µs: {:?}",
        off_at.get(),
        r.as_ref().map_err(|e| e.to_string())
    );
    // The module is back and rediscovered, but its command watchdog tripped while it was deaf:
    // its drive fault is latched (the coordinator does not reset faults by itself), so enabling
    // fails naming it, and the drives that did enable are stopped safely at once.
    let e = r.expect_err("a latched drive fault must stop the run");
    assert!(
        matches!(&e, RunError::Cyclic(CyclicError::EnableFailed { module, state: Some(DriveState::Fault), .. }) if *module == k),
        "{e:?}"
    );
    assert!(e.to_string().contains(&format!("(module {})", k + 1)), "{e}");
    let emu = link.bus().emulator();
    let jm = joint_modules(&m);
    let states = drive_states(emu, &jm);
    eprintln!(
        "transient bus-off: {serial:#010x}: drive states {states:?}, torques {:?}, brakes {:?}",
        emu.drive_torque(),
        emu.brakes()
    );
    assert!(
        states.iter().all(|s| !matches!(s, DriveState::OperationEnabled | DriveState::QuickStopActive)),
        "{states:?}"
    );
    assert!(emu.drive_torque().iter().all(|t| *t == 0.0), "{:?}", emu.drive_torque());
    assert!(emu.brakes().iter().all(|b| *b), "{:?}", emu.brakes());
}

/// max ‖e‖ of lwa4p PB over 6 s of Tab. B.1 at 1 % frame loss (seed of `one_percent_loss…`), and
/// of the 1 s runs that lost an enable broadcast (seeds 2, 21), realistic emulator otherwise, measured
/// 2026-12-17 with `cargo test -p modrob-tests --test faults -- --nocapture` (rad).
const MEASURED_LOSS_1PCT_MAX_ERR_RAD: f64 = 3.320e-3;
const MEASURED_LOST_ENABLE_MAX_ERR_RAD: f64 = 2.702e-3;
/// Largest factor between a measured figure and the threshold that guards it.
const MARGIN: f64 = 3.0;

/// Seeds under which, at 1 % loss, a broadcast of the enable sequence was lost (seed 2: an NMT
/// start, the module never answered; seed 21: a shutdown, the drive stayed switch-on disabled)
/// and the run failed to enable before `Cyclic::enable` repeated the missing steps.
#[test]
fn enabling_survives_lost_enable_broadcasts() {
    let (m, a) = assembly("lwa4p");
    let mut runs = Vec::new();
    for seed in [2, 21] {
        let faults = Faults { drop_prob: 0.01, ..Faults::default() };
        let mut link = link_over(&a, FaultInjector::new(Ideal, faults, seed));
        let spec = RunSpec {
            duration_s: Some(1.0),
            discover: Options { expected: Some(m.len()), retries: 5, ..Options::default() },
            ..RunSpec::default()
        };
        let r = run(&mut link, &spec, &mut Hooks::default()).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        eprintln!(
            "lost enable broadcasts, seed {seed}: max_err {:.3e} rad, frames_lost {}",
            r.max_err_rad, r.frames_lost
        );
        runs.push((seed, r));
    }
    for (seed, r) in runs {
        assert!(
            r.max_err_rad <= MARGIN * MEASURED_LOST_ENABLE_MAX_ERR_RAD && r.reassemblies.is_empty(),
            "seed {seed}: {r:?}"
        );
    }
}
