//! Proves that the coordinator's cyclic path never touches the heap: `Cyclic::sync` + `collect` +
//! a controller step + `Cyclic::command` (+ `wait_next`), cycle after cycle, over a fake
//! [`CanBus`] whose queues are allocated once and that answers every SYNC with one feedback frame
//! per joint (and sends the modules' heartbeats), counted by a global allocator. An elastic arm's
//! joints answer as the firmware does: one 16-byte elastic-feedback frame on CAN FD, feedback plus
//! motor feedback on classic CAN.

use modrob::control::elastic::{Derivatives, ElasticController, ElasticGains, ElasticLaw};
use modrob::control::trajectory::{table_b1, JointTrajectory};
use modrob::control::Measurement;
use modrob::control::{FrictionGuess, JointController, PassivityBased, PbGains};
use modrob::coordinator::bus::{BusError, CanBus, Frame};
use modrob::coordinator::cyclic::{Cyclic, CyclicOptions};
use modrob::coordinator::discovery::{discover, Discovery, Options};
use modrob::coordinator::link::Link;
use modrob::coordinator::run::torque_limits;
use modrob::model::catalog::load_assembly;
use modrob::model::MAX_DOF;
use protocol::can::cyclic::{AuxKind, DriveState, ElasticFeedback, Feedback, MotorFeedback, POSITION_LSB};
use protocol::can::ids::{self, NodeId};
use protocol::can::nmt::{Heartbeat, NmtState};
use protocol::can::Message;
use std::collections::VecDeque;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

/// Receive queue capacity of the fake bus (allocated once; never exceeded).
const RX_CAPACITY: usize = 256;

/// An in-memory bus standing in for the modules of a discovery: feedback on every SYNC (positions
/// following a slow sine), heartbeats every 100 ms; everything else sent is counted and dropped.
struct FakeBus {
    now_us: u64,
    rx: VecDeque<Frame>,
    /// (feedback node, joint index).
    joints: Vec<(NodeId, usize)>,
    /// First node of every module.
    modules: Vec<NodeId>,
    next_heartbeat_us: u64,
    sent: u64,
    feedback_sent: u64,
    /// Every joint is elastic (sends its motor side); `fd`: as one 16-byte frame.
    elastic: bool,
    fd: bool,
}

impl FakeBus {
    fn new(d: &Discovery) -> Self {
        let mut joints = Vec::new();
        for m in &d.modules {
            for j in 0..m.joints {
                joints.push((NodeId::new(m.address.get() + j).unwrap(), m.first_joint as usize + j as usize));
            }
        }
        FakeBus {
            now_us: 0,
            rx: VecDeque::with_capacity(RX_CAPACITY),
            joints,
            modules: d.modules.iter().map(|m| m.address).collect(),
            next_heartbeat_us: 0,
            sent: 0,
            feedback_sent: 0,
            elastic: false,
            fd: false,
        }
    }

    fn push(&mut self, m: &Message, delay_us: u64) {
        if self.rx.len() >= RX_CAPACITY {
            return; // an overrun: the frame is lost (never a reallocation)
        }
        let mut buf = [0u8; protocol::can::MAX_PAYLOAD];
        let (id, len) = m.emit(&mut buf).unwrap();
        let mut f = Frame::new(id, &buf[..len], len > 8).unwrap();
        f.t_us = self.now_us + delay_us;
        self.rx.push_back(f);
    }
}

impl CanBus for FakeBus {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.sent += 1;
        if frame.id == ids::SYNC {
            let counter = frame.data[0];
            let t = self.now_us as f64 * 1e-6;
            for i in 0..self.joints.len() {
                let (node, j) = self.joints[i];
                let q = 0.3 * (t + j as f64).sin();
                let fb = Feedback {
                    drive: DriveState::OperationEnabled,
                    warning: false,
                    aux_kind: AuxKind::None,
                    cycle_mod4: counter % 4,
                    position: (q / POSITION_LSB).round() as i32,
                    velocity: 0,
                    aux: 0,
                };
                let delay = 40 + 10 * i as u64;
                // The motor side 1 mrad ahead of the link (a spring torque of K·1e-3).
                let motor_position = ((q + 1e-3) / POSITION_LSB).round() as i32;
                match (self.elastic, self.fd) {
                    (false, _) => self.push(&Message::Feedback(node, fb), delay),
                    (true, true) => {
                        let ef = ElasticFeedback { link: fb, motor_position, motor_velocity: 0 };
                        self.push(&Message::ElasticFeedback(node, ef), delay);
                    }
                    (true, false) => {
                        self.push(&Message::Feedback(node, fb), delay);
                        let mf = MotorFeedback {
                            drive: fb.drive,
                            warning: false,
                            cycle_mod4: fb.cycle_mod4,
                            position: motor_position,
                            velocity: 0,
                        };
                        self.push(&Message::MotorFeedback(node, mf), delay + 5);
                    }
                }
                self.feedback_sent += 1;
            }
        }
        Ok(())
    }
    fn recv(&mut self) -> Result<Option<Frame>, BusError> {
        Ok(self.rx.pop_front())
    }
    fn wait_us(&mut self, dt_us: u64) {
        self.now_us += dt_us;
        if self.now_us >= self.next_heartbeat_us {
            self.next_heartbeat_us = self.now_us + 100_000;
            for k in 0..self.modules.len() {
                let hb = Heartbeat {
                    state: NmtState::Operational,
                    service_mode: false,
                    record_valid: true,
                    drive: DriveState::OperationEnabled,
                };
                self.push(&Message::Heartbeat(self.modules[k], hb), 0);
            }
        }
    }
    fn now_us(&self) -> u64 {
        self.now_us
    }
}

/// The coordinator's 1 kHz cycle on `bus`: SYNC, collect the feedback, `law(cyc, t, τ)` (t the
/// reference time, s; τ the n joint commands, N·m), command, wait. 10 warm-up cycles outside the
/// count (the first ones set up the position unwrapping), then the allocations of 2000 cycles (2 s)
/// are counted. Returns (allocations, cycles whose feedback missed the deadline); an event fails.
fn counted_cycles(
    bus: &mut FakeBus,
    cyc: &mut Cyclic,
    n: usize,
    mut law: impl FnMut(&Cyclic, f64, &mut [f64]),
) -> (usize, u64) {
    let mut tau = [0.0; MAX_DOF];
    let mut misses = 0u64;
    let mut cycle = |bus: &mut FakeBus, cyc: &mut Cyclic, k: u64| {
        cyc.sync(bus).unwrap();
        if !cyc.collect(bus).unwrap() {
            misses += 1;
        }
        law(cyc, k as f64 * 1e-3, &mut tau[..n]);
        cyc.command(bus, &tau[..n]).unwrap();
        if let Some(e) = cyc.next_event() {
            panic!("event {e}");
        }
        cyc.wait_next(bus).unwrap();
    };
    for k in 0..10 {
        cycle(bus, cyc, k);
    }
    let count = allocations(|| {
        for k in 10..2010 {
            cycle(bus, cyc, k);
        }
    });
    (count, misses)
}

#[test]
fn the_counter_sees_an_allocation() {
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 10]))), 1);
}

#[test]
fn the_cyclic_path_does_not_allocate() {
    let m = load_assembly("lwa4p", None).unwrap().modules;
    let mut link = Link::new(modrob::coordinator::bus::emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
    let d = discover(&mut link, &Options { expected: Some(m.len()), ..Options::default() }).unwrap();
    drop(link);
    let model = d.synthesis.model.clone();
    let n = model.dof();
    for fd in [true, false] {
        let mut bus = FakeBus::new(&d);
        let mut cyc = Cyclic::new(&d, &torque_limits(&d), CyclicOptions::for_rate(1000.0, fd)).unwrap();
        let mut controller = PassivityBased::new(&model, PbGains::default_for(n), FrictionGuess::Nominal);
        let reference = table_b1().resized(n);
        let (count, misses) = counted_cycles(&mut bus, &mut cyc, n, |cyc, t, tau| {
            controller.step(cyc.q(), cyc.qd(), &reference.sample(t), 1e-3, tau);
        });
        let st = cyc.stats();
        eprintln!("fd {fd}: {count} allocations in 2000 cycles; {} frames sent, {} feedback frames, stats {st:?}, misses {misses}", bus.sent, bus.feedback_sent);
        assert_eq!(count, 0, "the cyclic path allocated (fd {fd})");
        assert_eq!(misses, 0);
        assert_eq!(st.feedback_lost, 0);
        assert!(cyc.all_enabled());
        // The exchange really ran: positions follow the fake's sine.
        assert!(cyc.q().iter().any(|q| q.abs() > 1e-3), "{:?}", cyc.q());
    }
}

/// The same for an elastic arm (tum2r/A, thesis §4.8.1) with combined ID/PB (eq. 4.40, q̈ and
/// q⁽³⁾ from eqs. 4.38–4.39) stepping on the motor side as well: the 16-byte CAN FD frame and the
/// classic two-frame form are decoded, unwrapped and fed to the law without an allocation.
#[test]
fn the_cyclic_path_of_an_elastic_arm_does_not_allocate() {
    let m = load_assembly("tum2r/A", None).unwrap().modules;
    let mut link = Link::new(modrob::coordinator::bus::emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
    let d = discover(&mut link, &Options { expected: Some(m.len()), ..Options::default() }).unwrap();
    drop(link);
    let model = d.synthesis.model.clone();
    let n = model.dof();
    for fd in [true, false] {
        let mut bus = FakeBus::new(&d);
        (bus.elastic, bus.fd) = (true, fd);
        let mut cyc = Cyclic::new(&d, &torque_limits(&d), CyclicOptions::for_rate(1000.0, fd)).unwrap();
        assert!(cyc.elastic()[..n].iter().all(|&e| e), "tum2r/A's joints are elastic");
        let mut controller =
            ElasticController::new(&model, ElasticLaw::Idpb, ElasticGains::default(), Derivatives::Model).unwrap();
        let reference = table_b1().resized(n);
        let (count, misses) = counted_cycles(&mut bus, &mut cyc, n, |cyc, t, tau| {
            let meas = Measurement { q: cyc.q(), qd: cyc.qd(), theta: cyc.theta(), theta_d: cyc.theta_d() };
            controller.step_measured(&meas, &reference.sample(t), 1e-3, tau);
        });
        let st = cyc.stats();
        eprintln!("elastic, fd {fd}: {count} allocations in 2000 cycles; stats {st:?}, misses {misses}");
        assert_eq!(count, 0, "the elastic cyclic path allocated (fd {fd})");
        assert_eq!(misses, 0);
        assert_eq!((st.feedback_lost, st.motor_feedback_lost), (0, 0));
        // The motor side really arrived: θ − q is the fake's 1 mrad, not θ = q.
        for j in 0..n {
            let defl = cyc.theta()[j] - cyc.q()[j];
            assert!((defl - 1e-3).abs() < 1e-5, "fd {fd} joint {}: θ − q = {defl}", j + 1);
        }
    }
}
