//! Host tests of the node against an in-memory bus, a RAM flash and fake pins, clock and joint.
//! The host side is written from the protocol documentation ([`protocol::can`]), frame by frame.

use crate::hal::{
    Aux, ChainPort, Clock, ControlMode, DaisyChain, DriveFault, JointIo, JointSample, MotorSample, SensorFault,
};
use crate::node::{Config, Node, RecordState};
use crate::ram_flash::RamFlash;
use crate::store::{Aligned, Key, Store, BUFFER_SLACK};
use crate::RecordFault;
use core::cell::{Cell, RefCell};
use core::convert::Infallible;
use embedded_can::{ErrorKind, Frame, Id, StandardId};
use protocol::auth::{self as auth, AuthOp, Nonce};
use protocol::can::cyclic::{
    ClassicCommand, DriveControl, DriveState, ElasticFeedback, FdCommand, Feedback, MotorFeedback, Sync, SETPOINT_NONE,
};
use protocol::can::discovery::{Command, Reply};
use protocol::can::ids::NodeId;
use protocol::can::nmt::{ErrorCode, NmtCommand, NmtCs};
use protocol::can::transfer::{self as xfer, transfer_crc, AbortCode, Request, Response, Segment, ServiceOp};
use protocol::can::Message;
use protocol::validate::ProblemKind;
use protocol::*;
use std::collections::VecDeque;
use std::rc::Rc;
use std::vec::Vec;

// ---------------------------------------------------------------------------------------------
// In-memory bus: every frame sent by one endpoint reaches every other endpoint (endpoint 0 is the
// host). `offline` models bus-off: nothing goes out or comes in.
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct TFrame {
    id: Id,
    data: Vec<u8>,
    remote: bool,
    /// Sent as a CAN FD frame.
    fd: bool,
}

std::thread_local! {
    /// The test controller cannot send CAN FD (`FdFrame::new_fd` gives `None`); per test thread.
    static CLASSIC_ONLY: Cell<bool> = const { Cell::new(false) };
}

impl crate::FdFrame for TFrame {
    fn new_fd(id: StandardId, data: &[u8]) -> Option<Self> {
        let ok = !CLASSIC_ONLY.with(Cell::get) && protocol::can::timing::fd_dlc(data.len()).is_some();
        ok.then(|| TFrame { id: id.into(), data: data.to_vec(), remote: false, fd: true })
    }
}

impl Frame for TFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        (data.len() <= 8).then(|| TFrame { id: id.into(), data: data.to_vec(), remote: false, fd: false })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        (dlc <= 8).then(|| TFrame { id: id.into(), data: std::vec![0; dlc], remote: true, fd: false })
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        self.data.len()
    }
    fn data(&self) -> &[u8] {
        &self.data
    }
}

#[derive(Default)]
struct BusState {
    queues: Vec<VecDeque<TFrame>>,
    offline: bool,
}

type Bus = Rc<RefCell<BusState>>;

struct TestCan {
    bus: Bus,
    me: usize,
}

fn endpoint(bus: &Bus) -> TestCan {
    let mut b = bus.borrow_mut();
    b.queues.push(VecDeque::new());
    TestCan { bus: bus.clone(), me: b.queues.len() - 1 }
}

impl TestCan {
    fn send_raw(&self, id: u16, data: &[u8]) {
        self.send_frame(TFrame::new(StandardId::new(id).unwrap(), data).unwrap());
    }
    fn send_frame(&self, f: TFrame) {
        let mut b = self.bus.borrow_mut();
        for (i, q) in b.queues.iter_mut().enumerate() {
            if i != self.me {
                q.push_back(f.clone());
            }
        }
    }
}

impl embedded_can::nb::Can for TestCan {
    type Frame = TFrame;
    type Error = ErrorKind;
    fn transmit(&mut self, frame: &TFrame) -> nb::Result<Option<TFrame>, ErrorKind> {
        if self.bus.borrow().offline {
            return Err(nb::Error::WouldBlock);
        }
        let Id::Standard(_) = frame.id else { return Err(nb::Error::Other(ErrorKind::Other)) };
        self.send_frame(frame.clone());
        Ok(None)
    }
    fn receive(&mut self) -> nb::Result<TFrame, ErrorKind> {
        let mut b = self.bus.borrow_mut();
        if b.offline {
            return Err(nb::Error::WouldBlock);
        }
        b.queues[self.me].pop_front().ok_or(nb::Error::WouldBlock)
    }
}

// ---------------------------------------------------------------------------------------------
// Fakes: pins, clock, joint.
// ---------------------------------------------------------------------------------------------

/// A wire: an output pin on one side, an input pin on the other.
#[derive(Clone, Default)]
struct Wire(Rc<Cell<bool>>);

impl embedded_hal::digital::ErrorType for Wire {
    type Error = Infallible;
}
impl embedded_hal::digital::InputPin for Wire {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(self.0.get())
    }
    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(!self.0.get())
    }
}
impl embedded_hal::digital::OutputPin for Wire {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.0.set(false);
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        self.0.set(true);
        Ok(())
    }
}

fn wire(v: bool) -> Wire {
    Wire(Rc::new(Cell::new(v)))
}

/// A module with `outputs` connectors out of the 3 pin slots.
struct TestChain(DaisyChain<Wire, Wire, Wire, 3>, u8);

impl ChainPort for TestChain {
    fn outputs(&self) -> u8 {
        self.1
    }
    fn enable_in(&mut self) -> bool {
        self.0.enable_in()
    }
    fn set_enable_out(&mut self, c: u8, on: bool) {
        if c < self.1 {
            self.0.set_enable_out(c, on)
        }
    }
    fn sensed(&mut self, c: u8) -> bool {
        c < self.1 && self.0.sensed(c)
    }
}

#[derive(Clone, Default)]
struct TestClock(Rc<Cell<u64>>);

impl Clock for TestClock {
    fn now_us(&mut self) -> u64 {
        self.0.get()
    }
}

impl TestClock {
    fn advance(&self, us: u64) {
        self.0.set(self.0.get() + us)
    }
}

#[derive(Debug)]
struct JointState {
    position: f32,
    velocity: f32,
    aux: Aux,
    motor: Option<MotorSample>,
    fail: bool,
    /// What the power stage reports ([`JointIo::drive_fault`]).
    drive_fault: Option<DriveFault>,
    samples: usize,
    command: f32,
    brake: bool,
}

/// The joints of one module (index = joint of the module).
#[derive(Clone)]
struct FakeJoint(Rc<RefCell<Vec<JointState>>>);

fn fake_joints(n: usize) -> FakeJoint {
    let one = || JointState {
        position: 0.1,
        velocity: 0.0,
        aux: Aux::None,
        motor: None,
        fail: false,
        drive_fault: None,
        samples: 0,
        command: f32::NAN,
        brake: false,
    };
    FakeJoint(Rc::new(RefCell::new((0..n).map(|_| one()).collect())))
}

fn fake_joint() -> FakeJoint {
    fake_joints(1)
}

impl JointIo for FakeJoint {
    fn sample(&mut self, joint: u8) -> Result<JointSample, SensorFault> {
        let mut all = self.0.borrow_mut();
        let j = &mut all[joint as usize];
        j.samples += 1;
        if j.fail {
            return Err(SensorFault);
        }
        Ok(JointSample { position: j.position, velocity: j.velocity, aux: j.aux, motor: j.motor })
    }
    fn command(&mut self, joint: u8, value: f32) {
        self.0.borrow_mut()[joint as usize].command = value;
    }
    fn set_brake(&mut self, joint: u8, engaged: bool) {
        self.0.borrow_mut()[joint as usize].brake = engaged;
    }
    fn drive_fault(&mut self, joint: u8) -> Option<DriveFault> {
        self.0.borrow()[joint as usize].drive_fault
    }
}

impl FakeJoint {
    /// Joint 0's last command.
    fn command(&self) -> f32 {
        self.command_of(0)
    }
    fn brake(&self) -> bool {
        self.brake_of(0)
    }
    fn set(&self, position: f32, velocity: f32) {
        self.set_of(0, position, velocity)
    }
    fn command_of(&self, j: usize) -> f32 {
        self.0.borrow()[j].command
    }
    fn brake_of(&self, j: usize) -> bool {
        self.0.borrow()[j].brake
    }
    fn set_of(&self, j: usize, position: f32, velocity: f32) {
        let mut all = self.0.borrow_mut();
        all[j].position = position;
        all[j].velocity = velocity;
    }
    /// Joint `j`'s motor side (link-referred θ, θ̇), `None`: no motor encoder.
    fn set_motor_of(&self, j: usize, motor: Option<(f32, f32)>) {
        self.0.borrow_mut()[j].motor = motor.map(|(position, velocity)| MotorSample { position, velocity });
    }
}

// ---------------------------------------------------------------------------------------------
// Records and flash.
// ---------------------------------------------------------------------------------------------

type Flash = RamFlash<4, 4096>;
type TestNode = Node<TestCan, Flash, TestChain, TestClock, FakeJoint>;

/// Torque limit 40 N·m, current limit 8 A, gear ratio σ_r = 64 and motor torque constant σ_m =
/// 3/64 N·m/A (3 N·m/A at the joint, exact in binary): the drive saturates at 24 N·m.
const TORQUE_MAX: f32 = 40.0;
const CURRENT_MAX: f32 = 8.0;
const GEAR_RATIO: f32 = 64.0;
const TORQUE_CONSTANT: f32 = 3.0 / 64.0;
const SATURATION: f32 = 24.0;

fn body(mass: f32) -> RigidBody<f32> {
    // Inertia about the frame origin: I_c + m (c² 1 − c cᵀ) with c = (0, 0, 0.05).
    RigidBody {
        mass,
        com: [0.0, 0.0, 0.05],
        inertia: Inertia { xx: 0.0125, yy: 0.0125, zz: 0.005, xy: 0.0, xz: 0.0, yz: 0.0 },
    }
}

fn joint_record(serial: u32, revision: u16, mass: f32) -> ModuleRecord {
    let unit = JointUnit {
        joint_type: JointType::Revolute,
        proximal: PartKinematics { a: 0.0, alpha: 0.0, p: 0.0, n: 0.08, delta: 0.0 },
        delta_j: 0.0,
        distal: PartKinematics { a: 0.0, alpha: -core::f32::consts::FRAC_PI_2, p: 0.05, n: 0.11, delta: 0.0 },
        proximal_body: body(0.9),
        distal_body: body(mass),
        drive: Drive {
            gear_ratio: GEAR_RATIO,
            torque_constant: TORQUE_CONSTANT,
            rotor_inertia: 1.3e-5,
            viscous: 0.8,
            coulomb: 1.4,
        },
    };
    let mut r = ModuleRecord {
        identity: Identity { type_id: 7, serial, revision, name: heapless::String::try_from("test-joint").unwrap() },
        units: heapless::Vec::new(),
        alt_outputs: heapless::Vec::new(),
    };
    r.units
        .push(Unit::Joint {
            unit,
            limits: JointLimits {
                position_min: -2.9,
                position_max: 2.9,
                velocity_max: 2.0,
                torque_max: TORQUE_MAX,
                current_max: CURRENT_MAX,
            },
            elastic: None,
            bounds: None,
            stop: StopReaction::default(),
        })
        .unwrap();
    r
}

/// [`joint_record`] (serial 42, 2 kg) with the joint's stop reaction `stop`.
fn joint_record_stop(stop: StopReaction<f32>) -> ModuleRecord {
    let mut r = joint_record(42, 1, 2.0);
    if let Unit::Joint { stop: s, .. } = &mut r.units[0] {
        *s = stop;
    }
    r
}

/// A rig whose joint has the stop reaction `stop`.
fn rig_stop(stop: StopReaction<f32>, cfg: Config) -> Rig {
    rig_with(store_with(Some(&bytes(&joint_record_stop(stop)))), cfg)
}

/// Set-point `raw` (Q15 of `TORQUE_MAX`) as the torque the node outputs, N·m.
fn torque_of(raw: i16) -> f32 {
    raw as f32 / 32768.0 * TORQUE_MAX
}

fn bytes(r: &ModuleRecord) -> Vec<u8> {
    let mut buf = [0u8; MAX_RECORD_LEN];
    let n = encode(r, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// The module key every test store is provisioned with (test only).
const KEY: auth::Key = [0x5A; 32];

/// A store with `record` and the module key [`KEY`].
fn store_with(record: Option<&[u8]>) -> Store<Flash> {
    let mut s = store_without_key(record);
    let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
    s.set_module_key(&KEY, &mut scratch.0).unwrap();
    s
}

/// A store with `record` and no module key (a factory-fresh module).
fn store_without_key(record: Option<&[u8]>) -> Store<Flash> {
    let mut s = Store::new(Flash::new(), 0..Flash::CAPACITY as u32).unwrap();
    if let Some(r) = record {
        let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
        s.write(Key::Record, r, &mut scratch.0).unwrap();
    }
    s
}

// ---------------------------------------------------------------------------------------------
// The host side.
// ---------------------------------------------------------------------------------------------

struct Host {
    can: TestCan,
}

impl Host {
    fn send(&self, m: Message) {
        let mut buf = [0u8; 64];
        let (id, len) = m.emit(&mut buf).unwrap();
        self.can.send_raw(id, &buf[..len]);
    }
    /// Every frame received since the last call, raw: `(identifier, payload)`.
    fn recv_raw(&self) -> Vec<(u16, Vec<u8>)> {
        let mut b = self.can.bus.borrow_mut();
        b.queues[self.can.me]
            .drain(..)
            .map(|f| {
                let Id::Standard(id) = f.id else { panic!("extended frame on the bus") };
                (id.as_raw(), f.data)
            })
            .collect()
    }
    /// Every frame received since the last call: identifier, payload, sent as CAN FD.
    fn recv_frames(&self) -> Vec<(u16, Vec<u8>, bool)> {
        let mut b = self.can.bus.borrow_mut();
        b.queues[self.can.me]
            .drain(..)
            .map(|f| {
                let Id::Standard(id) = f.id else { panic!("extended frame on the bus") };
                (id.as_raw(), f.data, f.fd)
            })
            .collect()
    }
    /// Every message received since the last call, parsed.
    fn recv(&self) -> Vec<Message> {
        let mut b = self.can.bus.borrow_mut();
        b.queues[self.can.me]
            .drain(..)
            .map(|f| {
                let Id::Standard(id) = f.id else { panic!("extended frame on the bus") };
                Message::parse(id.as_raw(), &f.data).expect("a node sent an unparsable frame")
            })
            .collect()
    }
    fn responses(&self, node: u8) -> Vec<Response> {
        self.recv()
            .into_iter()
            .filter_map(|m| match m {
                Message::Response(n, r) if n.get() == node => Some(r),
                _ => None,
            })
            .collect()
    }
    fn one_response(&self, node: &mut TestNode) -> Response {
        node.poll();
        let a = node.address().unwrap().get();
        let r = self.responses(a);
        assert_eq!(r.len(), 1, "expected one response, got {r:?}");
        r[0]
    }
}

fn n(k: u8) -> NodeId {
    NodeId::new(k).unwrap()
}

struct Rig {
    host: Host,
    node: TestNode,
    joint: FakeJoint,
    clock: TestClock,
    bus: Bus,
}

/// A single module whose enable-in is asserted, with `store`, booted and idle.
fn rig_with(store: Store<Flash>, cfg: Config) -> Rig {
    rig_with_joints(store, cfg, fake_joint())
}

/// As [`rig_with`], with the module's joints `joint`.
fn rig_with_joints(store: Store<Flash>, cfg: Config, joint: FakeJoint) -> Rig {
    let bus: Bus = Rc::default();
    let host = Host { can: endpoint(&bus) };
    let clock = TestClock::default();
    let chain = TestChain(
        DaisyChain {
            enable_in: wire(true),
            enable_out: [wire(false), wire(false), wire(false)],
            sense: [wire(false), wire(false), wire(false)],
        },
        1,
    );
    let node = Node::new(endpoint(&bus), store, chain, clock.clone(), joint.clone(), cfg);
    Rig { host, node, joint, clock, bus }
}

fn rig(cfg: Config) -> Rig {
    let rec = bytes(&joint_record(42, 1, 2.0));
    rig_with(store_with(Some(&rec)), cfg)
}

impl Rig {
    /// Discovery as address 1, first joint slot 0.
    fn assign(&mut self) {
        let serial = self.node.serial();
        self.host.send(Message::DiscoveryCommand(Command::Assign { serial, address: n(1), first_joint: 0 }));
        self.node.poll();
        assert_eq!(self.node.address(), Some(n(1)));
        self.host.recv();
    }
    fn nmt(&mut self, cs: NmtCs) {
        self.host.send(Message::Nmt(NmtCommand { cs, node: None }));
        self.node.poll();
    }
    fn drive(&mut self, c: DriveControl) {
        self.host.send(Message::DriveControl(Some(n(1)), c));
        self.node.poll();
    }
    /// Address, NMT start, shutdown, enable operation.
    fn enable(&mut self) {
        self.assign();
        self.nmt(NmtCs::Start);
        self.drive(DriveControl::Shutdown);
        self.drive(DriveControl::EnableOperation);
        assert_eq!(self.node.drive_state(), DriveState::OperationEnabled);
        self.host.recv();
    }
    /// SYNC `c`, returns the feedback the node answered with.
    fn sync(&mut self, c: u8) -> Feedback {
        self.host.send(Message::Sync(Sync { counter: c }));
        self.node.poll();
        let fb: Vec<Feedback> = self
            .host
            .recv()
            .into_iter()
            .filter_map(|m| match m {
                Message::Feedback(_, f) => Some(f),
                _ => None,
            })
            .collect();
        assert_eq!(fb.len(), 1, "one feedback frame per SYNC");
        fb[0]
    }
    fn command(&mut self, raw: i16) {
        self.host.send(Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: heapless::Vec::from_slice(&[raw, 0, 0, 0]).unwrap(),
        }));
        self.node.poll();
    }
    /// One cycle period with an optional command.
    fn cycle(&mut self, c: u8, cmd: Option<i16>) -> Feedback {
        let fb = self.sync(c);
        if let Some(v) = cmd {
            self.command(v);
        }
        self.clock.advance(self.node.config().cycle_us as u64);
        fb
    }
    fn emergencies(&self) -> Vec<ErrorCode> {
        self.host
            .recv()
            .into_iter()
            .filter_map(|m| match m {
                Message::Emergency(_, e) => Some(e.code),
                _ => None,
            })
            .collect()
    }
}

// ---------------------------------------------------------------------------------------------
// Discovery.
// ---------------------------------------------------------------------------------------------

#[test]
fn three_node_daisy_chain_is_discovered_in_chain_order_with_successor_connectors() {
    let bus: Bus = Rc::default();
    let host = Host { can: endpoint(&bus) };
    let clock = TestClock::default();
    // Chain: host → A (serial 300, 1 output) → B (serial 100, 3 outputs, successor on connector 2)
    // → C (serial 200, 1 output, nothing behind). Serial order differs from chain order.
    let lines = [wire(false), wire(false), wire(false)]; // enable-in of A, B, C
    let spec: [(u32, u8, Option<u8>); 3] = [(300, 1, Some(0)), (100, 3, Some(2)), (200, 1, None)];
    let mut nodes: Vec<TestNode> = Vec::new();
    // Attach to the bus in reverse order so that bus order says nothing either.
    for i in (0..3).rev() {
        let (serial, outputs, succ) = spec[i];
        let mut outs = [wire(false), wire(false), wire(false)];
        let sense = [wire(false), wire(false), wire(false)];
        if let Some(c) = succ {
            outs[c as usize] = lines[i + 1].clone();
            sense[c as usize].0.set(true);
        }
        let chain = TestChain(DaisyChain { enable_in: lines[i].clone(), enable_out: outs, sense }, outputs);
        let rec = bytes(&joint_record(serial, 1, 2.0));
        nodes.push(Node::new(
            endpoint(&bus),
            store_with(Some(&rec)),
            chain,
            clock.clone(),
            fake_joint(),
            Config::default(),
        ));
    }
    let run = |nodes: &mut Vec<TestNode>| {
        for _ in 0..4 {
            nodes.iter_mut().for_each(|n| n.poll());
        }
    };
    // Before the host asserts A's enable-in nobody answers.
    host.send(Message::DiscoveryCommand(Command::Query));
    run(&mut nodes);
    assert!(host.recv().is_empty());
    lines[0].0.set(true);

    let mut found = Vec::new();
    for k in 1..=8u8 {
        host.send(Message::DiscoveryCommand(Command::Query));
        run(&mut nodes);
        let ids: Vec<(u32, u8)> = host
            .recv()
            .into_iter()
            .filter_map(|m| match m {
                Message::DiscoveryReply(Reply::Identify { serial, outputs, .. }) => Some((serial, outputs)),
                _ => None,
            })
            .collect();
        if ids.is_empty() {
            break;
        }
        assert_eq!(ids.len(), 1, "only the enabled unaddressed module answers: {ids:?}");
        let (serial, outputs) = ids[0];
        // A wrong serial is not acknowledged.
        host.send(Message::DiscoveryCommand(Command::Assign { serial: serial ^ 1, address: n(k), first_joint: k - 1 }));
        run(&mut nodes);
        assert!(host.recv().is_empty());
        host.send(Message::DiscoveryCommand(Command::Assign { serial, address: n(k), first_joint: k - 1 }));
        run(&mut nodes);
        let got = host.recv();
        assert!(
            got.contains(&Message::DiscoveryReply(Reply::AddressAck { serial, address: n(k), joints: 1 })),
            "{got:?}"
        );
        assert!(
            got.iter()
                .any(|m| matches!(m, Message::Heartbeat(a, hb) if *a == n(k) && hb.is_boot_up() && hb.record_valid)),
            "boot-up message after address assignment: {got:?}"
        );
        let mut succ = None;
        for c in 0..outputs {
            host.send(Message::DiscoveryCommand(Command::EnableSuccessor { address: n(k), connector: c }));
            run(&mut nodes);
            let occ: Vec<u8> = host
                .recv()
                .into_iter()
                .filter_map(|m| match m {
                    Message::DiscoveryReply(Reply::Successor { address, enabled, occupied })
                        if address == n(k) && enabled == c =>
                    {
                        Some(occupied)
                    }
                    _ => None,
                })
                .collect();
            assert_eq!(occ.len(), 1);
            if occ[0] & (1 << c) != 0 {
                succ = Some(c);
                break;
            }
        }
        found.push((k, serial, outputs, succ));
        if succ.is_none() {
            break;
        }
    }
    assert_eq!(found, [(1, 300, 1, Some(0)), (2, 100, 3, Some(2)), (3, 200, 1, None)]);
    // Node k's enable-out drives node k+1's enable-in.
    assert!(lines[1].0.get() && lines[2].0.get());
    // Discovery reset: addresses forgotten, enable-outs released.
    host.send(Message::DiscoveryCommand(Command::Reset));
    run(&mut nodes);
    assert!(nodes.iter().all(|n| n.address().is_none()));
    assert!(!lines[1].0.get() && !lines[2].0.get());
}

// ---------------------------------------------------------------------------------------------
// Record upload and service-mode write.
// ---------------------------------------------------------------------------------------------

/// Uploads the record with block size `bs`; on the first block acknowledges only `short_ack`
/// segments (if given) to force a resend. Returns the bytes and the end CRC.
fn upload(r: &mut Rig, bs: u8, short_ack: Option<u8>) -> (Vec<u8>, u32) {
    r.host.send(Message::Request(n(1), Request::UploadInit { block_size: bs }));
    let Response::UploadInitAck { len, block_size } = r.host.one_response(&mut r.node) else { panic!() };
    assert!(block_size <= bs);
    let mut out: Vec<u8> = Vec::new();
    let mut short = short_ack;
    r.host.send(Message::Request(n(1), Request::BlockAck { ack_seq: 0, block_size }));
    for _ in 0..10_000 {
        r.node.poll();
        let msgs = r.host.recv();
        let mut block: Vec<Segment> = Vec::new();
        for m in msgs {
            match m {
                Message::UploadSegment(a, s) if a == n(1) => block.push(s),
                Message::Response(_, Response::UploadEnd { crc }) => {
                    assert_eq!(out.len(), len as usize);
                    return (out, crc);
                }
                Message::Response(_, other) => panic!("unexpected {other:?}"),
                _ => {}
            }
        }
        if block.is_empty() {
            continue;
        }
        let mut ack = 0u8;
        for (i, s) in block.iter().enumerate() {
            assert_eq!(s.seq as usize, i + 1, "segments are numbered from 1 in every block");
            if short.is_some_and(|k| s.seq > k) {
                continue;
            }
            // The last segment is zero-padded to 8 bytes: take the record's rest of it.
            let bytes = s.record_bytes(out.len(), len as usize).expect("segment fits the record length");
            out.extend_from_slice(bytes);
            ack = s.seq;
        }
        short = None;
        r.host.send(Message::Request(n(1), Request::BlockAck { ack_seq: ack, block_size }));
    }
    panic!("upload did not finish");
}

#[test]
fn record_upload_equals_the_flashed_record_with_block_acks_and_resends() {
    let rec = bytes(&joint_record(42, 1, 2.0));
    let mut r = rig_with(store_with(Some(&rec)), Config::default());
    r.assign();
    let (got, crc) = upload(&mut r, 8, None);
    assert_eq!(got, rec);
    assert_eq!(crc, transfer_crc(&rec));
    // The first block acknowledged only up to segment 3: the node resends from segment 4.
    let (again, _) = upload(&mut r, 8, Some(3));
    assert_eq!(again, rec);
    // A block acknowledgement beyond what was sent aborts with the CiA 301 sequence code; a host
    // abort stops the segments.
    r.host.send(Message::Request(n(1), Request::UploadInit { block_size: 4 }));
    r.host.one_response(&mut r.node);
    r.host.send(Message::Request(n(1), Request::BlockAck { ack_seq: 3, block_size: 4 }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::SEQUENCE });
    r.host.send(Message::Request(n(1), Request::UploadInit { block_size: 4 }));
    r.host.one_response(&mut r.node);
    r.host.send(Message::Request(n(1), Request::Abort { code: AbortCode::TIMEOUT }));
    r.host.send(Message::Request(n(1), Request::BlockAck { ack_seq: 0, block_size: 4 }));
    r.node.poll();
    let after: Vec<Message> = r.host.recv();
    assert_eq!(
        after,
        [Message::Response(n(1), Response::Abort { code: AbortCode::UNKNOWN_COMMAND })],
        "no segments after an abort"
    );
    // Upload is also served while operational.
    r.nmt(NmtCs::Start);
    assert_eq!(upload(&mut r, 127, None).0, rec);
}

/// Downloads `rec` in blocks of 4 (service mode must already be unlocked); returns the
/// DownloadEnd answer.
fn download(r: &mut Rig, rec: &[u8]) -> Response {
    r.host.send(Message::Request(n(1), Request::DownloadInit { len: rec.len() as u16, block_size: 4 }));
    let Response::DownloadInitAck { block_size } = r.host.one_response(&mut r.node) else { panic!() };
    let chunks: Vec<&[u8]> = rec.chunks(7).collect();
    let mut base = 0usize;
    while base < chunks.len() {
        let end = (base + block_size as usize).min(chunks.len());
        for (i, c) in chunks[base..end].iter().enumerate() {
            let seg = Segment {
                seq: i as u8 + 1,
                last: base + i + 1 == chunks.len(),
                data: heapless::Vec::from_slice(c).unwrap(),
            };
            r.host.send(Message::DownloadSegment(n(1), seg));
        }
        let Response::BlockAck { ack_seq, .. } = r.host.one_response(&mut r.node) else { panic!() };
        assert_eq!(ack_seq as usize, end - base);
        base = end;
    }
    r.host.send(Message::Request(n(1), Request::DownloadEnd { crc: transfer_crc(rec) }));
    r.host.one_response(&mut r.node)
}

/// Asks node 1 for a challenge: the nonce of its three `Challenge` frames, or its abort code.
fn challenge(r: &mut Rig) -> Result<Nonce, AbortCode> {
    r.host.send(Message::Request(n(1), Request::ServiceChallenge { op: AuthOp::RecordWrite }));
    r.node.poll();
    let rs = r.host.responses(1);
    if let [Response::Abort { code }] = rs[..] {
        return Err(code);
    }
    assert_eq!(rs.len(), 3, "{rs:?}");
    let mut nonce = [0u8; 16];
    for (i, x) in rs.iter().enumerate() {
        let Response::Challenge { part, data } = x else { panic!("{rs:?}") };
        assert_eq!(*part as usize, i);
        xfer::join_part(&mut nonce, *part, data);
    }
    Ok(Nonce(nonce))
}

/// Sends `tag` as the three answer frames; the node's one response.
fn answer(r: &mut Rig, tag: &[u8; 16]) -> Response {
    for (part, data) in xfer::split_parts(tag).into_iter().enumerate() {
        r.host.send(Message::Request(n(1), Request::ServiceUnlock { part: part as u8, data }));
    }
    r.host.one_response(&mut r.node)
}

/// The tag of module `serial` with [`KEY`] for `nonce`.
fn good_tag(nonce: &Nonce, serial: u32) -> [u8; 16] {
    auth::tag(&KEY, nonce, serial, AuthOp::RecordWrite)
}

/// The whole challenge–response with the right key.
fn unlock(r: &mut Rig) -> Response {
    match challenge(r) {
        Err(code) => Response::Abort { code },
        Ok(nonce) => {
            let t = good_tag(&nonce, r.node.serial());
            answer(r, &t)
        }
    }
}

#[test]
fn service_unlock_needs_the_tag_of_the_module_key_and_refuses_replays() {
    let rec = bytes(&joint_record(42, 1, 2.0));
    let cfg = Config { uid: [7; 12], ..Config::default() };
    let mut r = rig_with(store_with(Some(&rec)), cfg);
    r.assign();
    // Wrong key: refused, counted, not unlocked.
    let n1 = challenge(&mut r).unwrap();
    assert_eq!(n1.0[4..], [7; 12], "the nonce carries the MCU unique id");
    let wrong = auth::tag(&[0x5B; 32], &n1, 42, AuthOp::RecordWrite);
    assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::ACCESS });
    assert_eq!(r.node.auth_failures(), 1);
    assert!(!r.node.service_mode());
    // The nonce is consumed by the wrong answer: the right tag for it now finds no challenge.
    assert_eq!(answer(&mut r, &good_tag(&n1, 42)), Response::Abort { code: AbortCode::NO_CHALLENGE });
    assert_eq!(r.node.auth_failures(), 2);
    // Another node injects a tag computed for another module's serial (same key, same nonce).
    let n2 = challenge(&mut r).unwrap();
    assert_ne!(n2, n1, "every challenge is a fresh nonce");
    assert_eq!(answer(&mut r, &good_tag(&n2, 43)), Response::Abort { code: AbortCode::ACCESS });
    assert_eq!(r.node.auth_failures(), 3);
    // Three failures in a row: back-off. Wait it out (1 s), then the right answer unlocks.
    r.clock.advance(1_000_000);
    let n3 = challenge(&mut r).unwrap();
    let captured = good_tag(&n3, 42);
    assert!(matches!(answer(&mut r, &captured), Response::ServiceAck { op: ServiceOp::Unlock, .. }));
    assert!(r.node.service_mode());
    r.host.send(Message::Request(n(1), Request::ServiceLock));
    r.node.poll();
    r.host.recv();
    // Replay of the captured exchange: without a challenge, and against a fresh nonce.
    assert_eq!(answer(&mut r, &captured), Response::Abort { code: AbortCode::NO_CHALLENGE });
    let n4 = challenge(&mut r).unwrap();
    assert_eq!(answer(&mut r, &captured), Response::Abort { code: AbortCode::ACCESS });
    // A stale nonce's right tag against the fresh one.
    let _n5 = challenge(&mut r).unwrap();
    assert_eq!(answer(&mut r, &good_tag(&n4, 42)), Response::Abort { code: AbortCode::ACCESS });
    assert_eq!(r.node.auth_failures(), 6);
    assert!(!r.node.service_mode());
    // Nothing of it let a download in.
    r.host.send(Message::Request(n(1), Request::DownloadInit { len: 10, block_size: 4 }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::READ_ONLY });
}

#[test]
fn answer_parts_out_of_order_consume_the_nonce() {
    let mut r = rig(Config::default());
    r.assign();
    let nonce = challenge(&mut r).unwrap();
    let parts = xfer::split_parts(&good_tag(&nonce, 42));
    r.host.send(Message::Request(n(1), Request::ServiceUnlock { part: 1, data: parts[1] }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::SEQUENCE });
    assert_eq!(answer(&mut r, &good_tag(&nonce, 42)), Response::Abort { code: AbortCode::NO_CHALLENGE });
    assert!(!r.node.service_mode());
    // A new challenge consumes the outstanding one as well.
    let old = challenge(&mut r).unwrap();
    let _new = challenge(&mut r).unwrap();
    assert_eq!(answer(&mut r, &good_tag(&old, 42)), Response::Abort { code: AbortCode::ACCESS });
    assert!(matches!(unlock(&mut r), Response::ServiceAck { op: ServiceOp::Unlock, .. }));
}

#[test]
fn repeated_wrong_answers_back_off_exponentially_on_the_node_clock() {
    let mut r = rig(Config::default());
    r.assign();
    let wrong = [0u8; 16];
    for _ in 0..3 {
        challenge(&mut r).unwrap();
        assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::ACCESS });
    }
    // 3 failures: 1 s. Even the right key gets no challenge until it has passed.
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(1)));
    r.clock.advance(999_999);
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(1)));
    // An NMT reset does not clear the back-off.
    r.nmt(NmtCs::ResetNode);
    r.assign();
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(1)));
    r.clock.advance(1);
    challenge(&mut r).unwrap();
    assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::ACCESS });
    // 4 failures: 2 s, then 5: 4 s.
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(2)));
    r.clock.advance(1_999_999);
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(1)));
    r.clock.advance(1);
    challenge(&mut r).unwrap();
    assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::ACCESS });
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(4)));
    assert_eq!(r.node.backoff_until_us(), r.clock.0.get() + 4_000_000);
    // Answers without a challenge count too (and extend the back-off: 6 failures, 8 s).
    assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::NO_CHALLENGE });
    assert_eq!(challenge(&mut r), Err(AbortCode::backoff(8)));
    assert_eq!(r.node.auth_failures(), 6);
    // After it, the right answer unlocks and clears the run: one more failure is no back-off.
    r.clock.advance(8_000_000);
    assert!(matches!(unlock(&mut r), Response::ServiceAck { op: ServiceOp::Unlock, .. }));
    challenge(&mut r).unwrap();
    assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::ACCESS });
    assert!(challenge(&mut r).is_ok());
}

#[test]
fn a_module_without_a_key_refuses_service_mode_until_provisioned_locally() {
    let rec = bytes(&joint_record(42, 1, 2.0));
    let mut r = rig_with(store_without_key(Some(&rec)), Config::default());
    r.assign();
    assert!(!r.node.has_module_key());
    assert_eq!(challenge(&mut r), Err(AbortCode::NO_KEY));
    // No answer can unlock it either (there is no challenge).
    assert_eq!(answer(&mut r, &[0; 16]), Response::Abort { code: AbortCode::NO_CHALLENGE });
    // The factory / first-boot path writes the key into flash; it survives a reset.
    r.node.set_module_key(&KEY).unwrap();
    r.nmt(NmtCs::ResetNode);
    r.assign();
    assert!(r.node.has_module_key());
    assert!(matches!(unlock(&mut r), Response::ServiceAck { op: ServiceOp::Unlock, .. }));
}

#[test]
fn challenges_and_answers_are_refused_while_operational() {
    let mut r = rig(Config::default());
    r.assign();
    r.nmt(NmtCs::Start);
    assert_eq!(challenge(&mut r), Err(AbortCode::STATE));
    // A challenge taken in pre-operational dies with NMT start: its answer finds nothing.
    r.nmt(NmtCs::EnterPreOperational);
    let nonce = challenge(&mut r).unwrap();
    r.nmt(NmtCs::Start);
    assert_eq!(answer(&mut r, &good_tag(&nonce, 42)), Response::Abort { code: AbortCode::NO_CHALLENGE });
    assert!(!r.node.service_mode());
    r.host.send(Message::Request(n(1), Request::DownloadInit { len: 10, block_size: 4 }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::READ_ONLY });
}

/// A copy of `f` (the flash survives the power cycle).
fn copy_flash(f: &mut Flash) -> Flash {
    let mut out = Flash::new();
    for i in 0..Flash::CAPACITY {
        *out.byte_mut(i) = f.byte(i);
    }
    out
}

#[test]
fn the_nonce_counter_survives_power_cycles_and_never_repeats() {
    let rec = bytes(&joint_record(42, 1, 2.0));
    let mut r = rig(Config::default());
    r.assign();
    let mut seen = std::collections::BTreeSet::new();
    for cycle in 0..4 {
        for _ in 0..3 {
            let nonce = challenge(&mut r).unwrap();
            assert!(seen.insert(nonce.counter()), "cycle {cycle}: counter {} reused", nonce.counter());
        }
        // Power cycle: a new node over a copy of the flash (RAM state gone).
        let flash = copy_flash(r.node.store_mut().flash());
        let store = Store::new(flash, 0..Flash::CAPACITY as u32).unwrap();
        r = rig_with(store, Config::default());
        assert_eq!(r.node.record_bytes(), &rec[..]);
        r.assign();
    }
    assert_eq!(seen.len(), 12);
    assert_eq!(*seen.iter().next().unwrap(), 1);
    assert_eq!(*seen.iter().last().unwrap(), 12, "counted on across the power cycles");
}

#[test]
fn nonce_counter_power_loss_sweep_never_returns_a_counter_twice() {
    use sequential_storage::mock_flash::{MockFlashBase, WriteCountCheck};
    type Mock = MockFlashBase<4, 4, 1024>;
    let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
    let rec = bytes(&joint_record(42, 1, 2.0));
    let mut base = Store::new(Mock::new(WriteCountCheck::Twice, None, true), Mock::FULL_FLASH_RANGE).unwrap();
    base.write(Key::Record, &rec, &mut scratch.0).unwrap();
    for _ in 0..5 {
        base.next_nonce_counter(&mut scratch.0).unwrap();
    }
    let image = base.into_flash();
    let mut cut = 0u32;
    loop {
        let mut flash = image.clone();
        flash.bytes_until_shutoff = Some(cut);
        let mut s = Store::new(flash, Mock::FULL_FLASH_RANGE).unwrap();
        let got = s.next_nonce_counter(&mut scratch.0);
        let mut flash = s.into_flash();
        let completed = flash.bytes_until_shutoff.is_some();
        flash.bytes_until_shutoff = None;
        let mut s = Store::new(flash, Mock::FULL_FLASH_RANGE).unwrap();
        let now = s.nonce_counter(&mut scratch.0).unwrap_or_else(|e| panic!("cut {cut}: {e:?}"));
        match got {
            // A counter handed out is in flash: the next one after power-up is larger.
            Ok(c) => {
                assert_eq!((c, now), (6, 6), "cut {cut}");
                assert!(completed);
            }
            // Interrupted: the old or the new value, and the next one is never a counter used before.
            Err(_) => assert!(now == 5 || now == 6, "cut {cut}: {now}"),
        }
        assert!(s.next_nonce_counter(&mut scratch.0).unwrap() > 5, "cut {cut}");
        if completed {
            break;
        }
        cut += 1;
    }
    assert!(cut > 8, "swept {cut} cut points");
}

#[test]
fn service_mode_write_commits_to_flash_and_reads_back() {
    let old = bytes(&joint_record(42, 1, 2.0));
    let new = bytes(&joint_record(42, 2, 2.5));
    let mut r = rig_with(store_with(Some(&old)), Config::default());
    r.assign();
    assert_eq!(unlock(&mut r), Response::ServiceAck { op: ServiceOp::Unlock, revision: 1, crc: transfer_crc(&old) });
    assert!(r.node.service_mode());
    assert_eq!(download(&mut r, &new), Response::DownloadEndAck { crc: transfer_crc(&new) });
    // Staged, not yet in flash.
    assert_eq!(r.node.record_bytes(), &old[..]);
    // A commit naming another CRC is refused.
    r.host.send(Message::Request(n(1), Request::ServiceCommit { crc: transfer_crc(&new) ^ 1 }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::CRC });
    r.host.send(Message::Request(n(1), Request::ServiceCommit { crc: transfer_crc(&new) }));
    assert_eq!(
        r.host.one_response(&mut r.node),
        Response::ServiceAck { op: ServiceOp::Commit, revision: 2, crc: transfer_crc(&new) }
    );
    // Read-back by upload, then lock.
    assert_eq!(upload(&mut r, 32, None).0, new);
    r.host.send(Message::Request(n(1), Request::ServiceLock));
    assert!(matches!(r.host.one_response(&mut r.node), Response::ServiceAck { op: ServiceOp::Lock, revision: 2, .. }));
    assert!(!r.node.service_mode());
    // The flash holds the new record after a power cycle.
    r.nmt(NmtCs::ResetNode);
    assert_eq!(r.node.record_state(), RecordState::Valid);
    assert_eq!(r.node.record_bytes(), &new[..]);
}

#[test]
fn service_mode_write_is_refused_without_unlock_with_a_wrong_key_and_while_operational() {
    let old = bytes(&joint_record(42, 1, 2.0));
    let new = bytes(&joint_record(42, 2, 2.5));
    let mut r = rig_with(store_with(Some(&old)), Config::default());
    r.assign();
    // No unlock: download and commit are read-only.
    r.host.send(Message::Request(n(1), Request::DownloadInit { len: new.len() as u16, block_size: 4 }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::READ_ONLY });
    r.host.send(Message::Request(n(1), Request::ServiceCommit { crc: transfer_crc(&new) }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::READ_ONLY });
    // Wrong key.
    let nonce = challenge(&mut r).unwrap();
    let wrong = auth::tag(&[1; 32], &nonce, 42, AuthOp::RecordWrite);
    assert_eq!(answer(&mut r, &wrong), Response::Abort { code: AbortCode::ACCESS });
    assert!(!r.node.service_mode());
    // Operational: unlock refused.
    r.nmt(NmtCs::Start);
    assert_eq!(unlock(&mut r), Response::Abort { code: AbortCode::STATE });
    // Unlocked in pre-operational, then NMT start locks service mode and voids the staged record.
    r.nmt(NmtCs::EnterPreOperational);
    assert!(matches!(unlock(&mut r), Response::ServiceAck { op: ServiceOp::Unlock, .. }));
    assert_eq!(download(&mut r, &new), Response::DownloadEndAck { crc: transfer_crc(&new) });
    r.nmt(NmtCs::Start);
    assert!(!r.node.service_mode());
    r.host.send(Message::Request(n(1), Request::ServiceCommit { crc: transfer_crc(&new) }));
    assert_eq!(r.host.one_response(&mut r.node), Response::Abort { code: AbortCode::READ_ONLY });
    // A record for another module, or an invalid one, is not staged.
    r.nmt(NmtCs::EnterPreOperational);
    unlock(&mut r);
    assert_eq!(download(&mut r, &bytes(&joint_record(7, 2, 2.5))), Response::Abort { code: AbortCode::INVALID_RECORD });
    assert_eq!(
        download(&mut r, &bytes(&joint_record(42, 2, -1.0))),
        Response::Abort { code: AbortCode::INVALID_RECORD }
    );
    // Nothing reached the flash.
    r.nmt(NmtCs::ResetNode);
    assert_eq!(r.node.record_bytes(), &old[..]);
}

// ---------------------------------------------------------------------------------------------
// Cyclic exchange, watchdog, saturation, limits.
// ---------------------------------------------------------------------------------------------

#[test]
fn cyclic_exchange_samples_on_sync_and_applies_the_command_at_the_next_sync() {
    let mut r = rig(Config::default());
    r.enable();
    r.joint.set(0.5, -0.25);
    let samples = r.joint.0.borrow()[0].samples;
    let fb = r.sync(6);
    assert_eq!(r.joint.0.borrow()[0].samples, samples + 1, "one sample per SYNC");
    assert_eq!((fb.cycle_mod4, fb.drive), (2, DriveState::OperationEnabled));
    assert!((fb.position_rad() - 0.5).abs() < 1e-5 && (fb.velocity_rad_s() + 0.25).abs() < 1e-3);
    assert_eq!(r.joint.command(), 0.0, "enabled without a set-point yet: zero torque");
    assert!(!r.joint.brake());
    // The command of cycle 6 arrives; it is not applied before SYNC 7.
    r.command(8192); // 0.25 · 40 N·m
    r.joint.set(0.6, 0.0);
    assert_eq!(r.joint.command(), 0.0);
    let fb = r.sync(7);
    assert_eq!(r.joint.command(), 10.0);
    assert_eq!(fb.cycle_mod4, 3);
    assert!((fb.position_rad() - 0.6).abs() < 1e-5, "feedback carries the sample of this SYNC");
    // The CAN FD command frame reaches the node through handle_frame: slot 0 of 3.
    let mut buf = [0u8; 64];
    let (id, len) = Message::FdCommand(FdCommand { setpoints: heapless::Vec::from_slice(&[-4096, 5, 6]).unwrap() })
        .emit(&mut buf)
        .unwrap();
    r.node.handle_frame(id, &buf[..len]);
    assert_eq!(r.joint.command(), 10.0);
    r.sync(8);
    assert_eq!(r.joint.command(), -5.0);
    // Padding slots carry no command.
    r.command(SETPOINT_NONE);
    r.sync(9);
    assert_eq!(r.node.missed_cycles(), 1);
}

#[test]
fn setpoints_saturate_at_the_record_limits() {
    let mut r = rig(Config::default());
    r.enable();
    r.cycle(0, Some(32767));
    let fb = r.cycle(1, Some(-32767));
    assert_eq!(r.joint.command(), SATURATION, "min(torque_max, σ_r σ_m · current_max)");
    assert!(fb.warning, "saturation is flagged");
    r.cycle(2, Some(16384));
    assert_eq!(r.joint.command(), -SATURATION);
    let fb = r.cycle(3, None);
    assert_eq!(r.joint.command(), 20.0);
    assert!(!fb.warning);
    // Current mode: set-points are fractions of current_max; limit min(8 A, 40/3 A).
    let mut r = rig(Config { control: ControlMode::Current, ..Config::default() });
    r.enable();
    r.cycle(0, Some(32767));
    r.cycle(1, None);
    assert!((r.joint.command() - CURRENT_MAX * 32767.0 / 32768.0).abs() < 1e-4);
}

/// Runs cycles with commands, then none; returns the number of SYNCs after the last applied
/// command until the drive reports a fault.
fn cycles_to_watchdog(r: &mut Rig) -> usize {
    for c in 0..4 {
        r.cycle(c, Some(1000));
    }
    r.sync(4); // applies the last command
    r.clock.advance(r.node.config().cycle_us as u64);
    for k in 1..=20 {
        let fb = r.cycle(4 + k as u8, None);
        if fb.drive == DriveState::Fault {
            return k;
        }
    }
    panic!("watchdog never tripped");
}

#[test]
fn watchdog_reacts_within_w_plus_one_cycles_with_zero_torque_and_stays_latched() {
    for w in [1u8, 3, 5] {
        let mut r = rig(Config { watchdog_cycles: w, ..Config::default() });
        r.enable();
        let k = cycles_to_watchdog(&mut r);
        assert!(k <= w as usize + 1 && k >= w as usize, "W = {w}: tripped after {k} cycles");
        assert_eq!(r.joint.command(), 0.0);
        // Commands resume, the host re-enables: the fault stays latched, no torque.
        r.drive(DriveControl::EnableOperation);
        for c in 0..5 {
            let fb = r.cycle(c, Some(20000));
            assert_eq!(fb.drive, DriveState::Fault);
            assert_eq!(r.joint.command(), 0.0);
        }
        // Fault reset: switch-on disabled, still no torque until the host enables again.
        r.drive(DriveControl::FaultReset);
        assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled);
        assert!(r.emergencies().contains(&ErrorCode::NO_ERROR));
        r.cycle(5, Some(20000));
        r.cycle(6, Some(20000));
        assert_eq!(r.joint.command(), 0.0);
        assert!(r.joint.brake());
    }
}

#[test]
fn watchdog_reports_command_timeout_and_runs_the_configured_reaction() {
    let mut r = rig(Config::default());
    r.enable();
    for c in 0..3 {
        r.cycle(c, Some(1000));
    }
    let mut codes = Vec::new();
    for c in 3..12 {
        r.host.send(Message::Sync(Sync { counter: c }));
        r.node.poll();
        codes.extend(r.emergencies());
        r.clock.advance(2000);
    }
    assert_eq!(codes, [ErrorCode::COMMAND_TIMEOUT]);
    // Deceleration window: τ_ff − d · q̇, brake released; without one: zero torque, brake engaged.
    let mut r = rig_stop(StopReaction { decelerate_ms: 100, damping: 2.0, hold: Hold::Brake }, Config::default());
    r.enable();
    r.joint.set(0.0, 1.5);
    cycles_to_watchdog(&mut r);
    assert_eq!((r.joint.command(), r.joint.brake()), (torque_of(1000) - 3.0, false));
    let mut r = rig(Config::default());
    r.enable();
    cycles_to_watchdog(&mut r);
    assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true));
}

#[test]
fn silent_bus_trips_the_watchdog_by_clock_within_10_ms() {
    let mut r = rig(Config { cycle_us: 1000, watchdog_cycles: 50, ..Config::default() });
    assert_eq!(r.node.config().watchdog(), (10, 10_000), "W capped at 10 ms");
    r.enable();
    r.cycle(0, Some(30000));
    r.sync(1);
    assert!(r.joint.command() > 0.0);
    // No SYNC, no command: only the clock moves.
    for _ in 0..9 {
        r.clock.advance(1000);
        r.node.poll();
    }
    assert_eq!(r.node.drive_state(), DriveState::OperationEnabled);
    r.clock.advance(1001);
    r.node.poll();
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    assert_eq!(r.joint.command(), 0.0);
    assert!(r.emergencies().contains(&ErrorCode::COMMAND_TIMEOUT));
}

#[test]
fn stop_reaction_keeps_following_the_joint_without_syncs() {
    // Damping after a silent-bus watchdog trip: the torque follows q̇ sampled by the node itself.
    let decelerate = StopReaction { decelerate_ms: 100, damping: 2.0, hold: Hold::Brake };
    let mut r = rig_stop(decelerate, Config::default());
    r.enable();
    r.joint.set(0.0, 1.0);
    r.cycle(0, Some(1000));
    r.sync(1);
    r.clock.advance(12_000);
    r.node.poll();
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    r.joint.set(0.0, 0.25);
    r.clock.advance(2000);
    r.node.poll();
    assert_eq!(r.joint.command(), torque_of(1000) - 0.5);
    // NMT stop while enabled: quick stop, which ends by itself at standstill without SYNCs.
    let mut r = rig_stop(decelerate, Config::default());
    r.enable();
    r.joint.set(0.0, 1.0);
    r.cycle(0, Some(1000));
    r.nmt(NmtCs::Stop);
    assert_eq!(r.node.drive_state(), DriveState::QuickStopActive);
    r.clock.advance(2000);
    r.node.poll();
    assert_eq!(r.joint.command(), -2.0, "no set-point was active yet: τ_ff = 0");
    r.joint.set(0.0, 0.0);
    r.clock.advance(2000);
    r.node.poll();
    assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled);
    assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true));
}

#[test]
fn heartbeat_every_period_and_calibration_offset_in_feedback() {
    let mut r = rig(Config::default());
    r.node.set_calibration(crate::store::Calibration { position_offset: 0.5 }).unwrap();
    r.assign();
    let mut beats = 0;
    for _ in 0..10 {
        r.clock.advance(50_000);
        r.node.poll();
        beats += r
            .host
            .recv()
            .iter()
            .filter(|m| matches!(m, Message::Heartbeat(a, h) if *a == n(1) && !h.is_boot_up()))
            .count();
    }
    assert_eq!(beats, 5, "100 ms heartbeat over 500 ms");
    r.nmt(NmtCs::Start);
    r.joint.set(0.25, 0.0);
    let fb = r.sync(0);
    assert!((fb.position_rad() - 0.75).abs() < 1e-5);
    // The calibration survives a reset (it is in flash).
    r.nmt(NmtCs::ResetNode);
    r.assign();
    r.nmt(NmtCs::Start);
    assert!((r.sync(1).position_rad() - 0.75).abs() < 1e-5);
}

#[test]
fn bus_off_latches_a_fault_and_torque_never_comes_back_by_itself() {
    let mut r = rig(Config::default());
    r.enable();
    r.cycle(0, Some(10000));
    r.cycle(1, Some(10000));
    assert!(r.joint.command() > 0.0);
    // Its successor's enable line is on (as discovery leaves it on the last module).
    r.node.chain_mut().set_enable_out(0, true);
    assert!(r.node.chain_mut().0.enable_out[0].0.get());
    r.bus.borrow_mut().offline = true;
    r.node.bus_off();
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    assert_eq!(r.joint.command(), 0.0);
    assert!(!r.node.chain_mut().0.enable_out[0].0.get(), "a bus-off node releases its successor's enable line");
    r.node.poll();
    r.bus.borrow_mut().offline = false;
    r.node.poll();
    assert!(r.emergencies().contains(&ErrorCode::BUS_OFF_RECOVERED));
    for c in 2..8 {
        assert_eq!(r.cycle(c, Some(10000)).drive, DriveState::Fault);
        assert_eq!(r.joint.command(), 0.0);
    }
    // A reset node comes back switch-on disabled and unaddressed.
    r.nmt(NmtCs::ResetNode);
    assert_eq!((r.node.drive_state(), r.node.address()), (DriveState::SwitchOnDisabled, None));
    assert!(r.joint.brake());
}

#[test]
fn position_or_velocity_limit_triggers_a_quick_stop() {
    let decelerate = StopReaction { decelerate_ms: 100, damping: 1.0, hold: Hold::Brake };
    let mut r = rig_stop(decelerate, Config::default());
    r.enable();
    r.cycle(0, Some(3000));
    r.joint.set(2.95, 0.5);
    let fb = r.cycle(1, Some(3000));
    assert_eq!(fb.drive, DriveState::QuickStopActive);
    // The set-point of cycle 0 was not applied yet (the limit trips before the output of SYNC 1).
    assert_eq!(r.joint.command(), -0.5, "deceleration: τ_ff − d · q̇ with τ_ff = 0");
    // Standstill ends the quick stop.
    r.joint.set(2.95, 0.0);
    assert_eq!(r.cycle(2, Some(3000)).drive, DriveState::SwitchOnDisabled);
    assert!(r.joint.brake());
    // Velocity limit (2 rad/s).
    r.drive(DriveControl::Shutdown);
    r.drive(DriveControl::EnableOperation);
    r.joint.set(0.0, 0.0);
    r.cycle(3, Some(0));
    r.joint.set(0.0, -2.5);
    r.host.send(Message::Sync(Sync { counter: 4 }));
    r.node.poll();
    assert_eq!(r.node.drive_state(), DriveState::QuickStopActive);
    assert!(r.emergencies().contains(&ErrorCode::LIMIT));
}

// ---------------------------------------------------------------------------------------------
// Bad records.
// ---------------------------------------------------------------------------------------------

fn assert_refuses_enable(mut r: Rig) {
    r.assign();
    r.nmt(NmtCs::Start);
    r.drive(DriveControl::Shutdown);
    r.drive(DriveControl::EnableOperation);
    assert_ne!(r.node.drive_state(), DriveState::OperationEnabled);
    assert!(r.emergencies().contains(&ErrorCode::RECORD_INVALID));
    r.clock.advance(200_000);
    r.node.poll();
    let hb: Vec<bool> = r
        .host
        .recv()
        .into_iter()
        .filter_map(|m| match m {
            Message::Heartbeat(_, h) => Some(h.record_valid),
            _ => None,
        })
        .collect();
    assert_eq!(hb, [false]);
    r.command(20000);
    r.host.send(Message::Sync(Sync { counter: 0 }));
    r.node.poll();
    assert_eq!(r.joint.command(), 0.0);
}

#[test]
fn bad_crc_record_is_reported_and_operation_refused() {
    let mut rec = bytes(&joint_record(42, 1, 2.0));
    rec[10] ^= 0x40;
    let r = rig_with(store_with(Some(&rec)), Config::default());
    assert!(matches!(r.node.record_state(), RecordState::Bad(RecordFault::Decode(DecodeError::Crc { .. }))));
    // Reported when discovery gives the node its identifier.
    let mut r = r;
    r.host.send(Message::DiscoveryCommand(Command::Assign { serial: r.node.serial(), address: n(1), first_joint: 0 }));
    r.node.poll();
    assert!(r.emergencies().contains(&ErrorCode::RECORD_INVALID));
    assert_refuses_enable(r);
}

#[test]
fn invalid_record_is_reported_and_operation_refused() {
    let rec = bytes(&joint_record(42, 1, -2.0));
    let r = rig_with(store_with(Some(&rec)), Config::default());
    match r.node.record_state() {
        RecordState::Bad(RecordFault::Invalid(p)) => assert_eq!(p.kind, ProblemKind::NegativeMass),
        other => panic!("{other:?}"),
    }
    assert_refuses_enable(r);
    let r = rig_with(store_with(None), Config::default());
    assert_eq!(r.node.record_state(), RecordState::Missing);
    assert_refuses_enable(r);
}

#[test]
fn bad_record_can_be_repaired_in_service_mode() {
    let mut bad = bytes(&joint_record(42, 1, 2.0));
    bad[12] ^= 1;
    let good = bytes(&joint_record(42, 2, 2.0));
    let mut r = rig_with(store_with(Some(&bad)), Config::default());
    // The factory serial in flash identifies the module even though its record is unreadable.
    r.node.set_serial(42).unwrap();
    r.nmt(NmtCs::ResetNode);
    assert_eq!(r.node.serial(), 42);
    r.assign();
    r.host.recv();
    assert!(matches!(unlock(&mut r), Response::ServiceAck { op: ServiceOp::Unlock, .. }));
    download(&mut r, &good);
    r.host.send(Message::Request(n(1), Request::ServiceCommit { crc: transfer_crc(&good) }));
    assert!(matches!(r.host.one_response(&mut r.node), Response::ServiceAck { op: ServiceOp::Commit, .. }));
    assert_eq!(r.node.record_state(), RecordState::Valid);
    r.host.send(Message::Request(n(1), Request::ServiceLock));
    r.node.poll();
    r.nmt(NmtCs::Start);
    r.drive(DriveControl::Shutdown);
    r.drive(DriveControl::EnableOperation);
    assert_eq!(r.node.drive_state(), DriveState::OperationEnabled);
}

// ---------------------------------------------------------------------------------------------
// Robustness: arbitrary frames.
// ---------------------------------------------------------------------------------------------

#[test]
fn arbitrary_frames_in_every_state_never_panic_nor_enable_torque_without_the_sequence() {
    let mut r = rig(Config::default());
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for round in 0..40_000u32 {
        if round % 10_000 == 0 {
            match round / 10_000 {
                0 => {}
                1 => r.assign(),
                2 => r.nmt(NmtCs::Start),
                _ => r.nmt(NmtCs::EnterPreOperational),
            }
        }
        let x = next();
        // Mostly identifiers of the plan, sometimes anything.
        let id = if x & 1 == 0 {
            [0x000, 0x080, 0x100, 0x108, 0x201, 0x200, 0x601, 0x681, 0x7E5][(x >> 8) as usize % 9]
        } else {
            (x >> 8) as u16 & 0x7FF
        };
        let len = (x >> 24) as usize % 9;
        let data: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        // Never let a random frame reset the node into a state the test did not choose: skip
        // drive enables, they are what the test checks.
        if (id == 0x201 || id == 0x200) && data.first() == Some(&2) {
            continue;
        }
        r.node.handle_frame(id, &data);
        r.node.poll();
        r.clock.advance(100);
        r.host.recv();
        assert_ne!(r.node.drive_state(), DriveState::OperationEnabled);
    }
}

// ---------------------------------------------------------------------------------------------
// Flash power-loss sweep with sequential-storage's mock flash.
// ---------------------------------------------------------------------------------------------

#[test]
fn flash_power_loss_sweep_leaves_old_or_new_record_never_corrupt() {
    use sequential_storage::mock_flash::{MockFlashBase, WriteCountCheck};
    type Mock = MockFlashBase<4, 4, 1024>; // 4 pages of 4 KiB, 4-byte words
    let old = bytes(&joint_record(42, 1, 2.0));
    let new = bytes(&joint_record(42, 2, 2.5));
    let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
    let mut sweeps = 0;
    // Before the rewrite the map holds `fill` earlier writes, so that the sweep also crosses a page
    // change and the erase + migration of the oldest page.
    let mut erasing_sweeps = 0;
    for fill in 0usize..90 {
        let mut base = Store::new(Mock::new(WriteCountCheck::Twice, None, true), Mock::FULL_FLASH_RANGE).unwrap();
        base.set_serial(42, &mut scratch.0).unwrap();
        for i in 0..fill {
            let r = if i % 2 == 0 { &old } else { &new };
            base.write(Key::Record, r, &mut scratch.0).unwrap();
        }
        base.write(Key::Record, &old, &mut scratch.0).unwrap();
        let image = base.into_flash();
        let mut cut = 0u32;
        loop {
            let mut flash = image.clone();
            flash.bytes_until_shutoff = Some(cut);
            let before = flash.stats_snapshot();
            let mut s = Store::new(flash, Mock::FULL_FLASH_RANGE).unwrap();
            let result = s.write(Key::Record, &new, &mut scratch.0);
            let mut flash = s.into_flash();
            let completed = flash.bytes_until_shutoff.is_some();
            if completed && before.compare_to(flash.stats_snapshot()).erases > 0 {
                erasing_sweeps += 1;
            }
            flash.bytes_until_shutoff = None;
            // Power comes back: a new store over the same flash.
            let mut s = Store::new(flash, Mock::FULL_FLASH_RANGE).unwrap();
            let range = s
                .read(Key::Record, &mut scratch.0)
                .unwrap_or_else(|e| panic!("fill {fill} cut {cut}: {e:?}"))
                .expect("record lost");
            let got = scratch.0[range].to_vec();
            assert!(got == old || got == new, "fill {fill} cut {cut}: corrupt record");
            assert!(crate::load_record(&got).is_ok());
            assert_eq!(s.serial(&mut scratch.0), Some(42), "fill {fill} cut {cut}: serial lost");
            if completed {
                assert!(result.is_ok());
                assert_eq!(got, new, "a completed write reads back the new record");
                // A later write after the interrupted one still works.
                s.write(Key::Record, &old, &mut scratch.0).unwrap();
                break;
            }
            // The interrupted write is repaired: the next write succeeds.
            s.write(Key::Record, &new, &mut scratch.0)
                .unwrap_or_else(|e| panic!("fill {fill} cut {cut}: rewrite {e:?}"));
            cut += 1;
            sweeps += 1;
        }
    }
    assert!(sweeps > 90 * old.len(), "swept {sweeps} cut points");
    assert!(erasing_sweeps > 0, "no sweep crossed a page erase");
}

#[test]
fn single_precision_feedback_counts_equal_the_protocol_conversion() {
    use crate::node::{motor_velocity_counts, position_counts, velocity_counts};
    let mut x = 0x9E37_79B9u32;
    let check = |v: f32| {
        assert_eq!(position_counts(v), Feedback::position_from_rad(v as f64), "position {v}");
        assert_eq!(velocity_counts(v), Feedback::velocity_from_rad_s(v as f64), "velocity {v}");
        assert_eq!(motor_velocity_counts(v), MotorFeedback::velocity_from_rad_s(v as f64), "motor velocity {v}");
    };
    for v in [
        0.0,
        -0.0,
        1.0,
        -1.0,
        8.0,
        -8.0,
        7.999_999,
        1e-7,
        -1e-7,
        1e12,
        -1e12,
        f32::MAX,
        f32::MIN,
        f32::NAN,
        f32::INFINITY,
        3.0e38,
    ] {
        check(v);
    }
    for _ in 0..200_000 {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        let v = f32::from_bits(x);
        if v.is_finite() && v.abs() < 1e30 {
            check(v);
            check(v.clamp(-40.0, 40.0) * 0.37);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Elastic joints: the motor-feedback frame.
// ---------------------------------------------------------------------------------------------

/// Stiffness of the elastic test joints, N·m/rad.
const STIFFNESS: f32 = 5000.0;

/// `r` with joint unit `k` elastic.
fn elastic(mut r: ModuleRecord, k: usize) -> ModuleRecord {
    if let Unit::Joint { elastic, .. } = &mut r.units[k] {
        *elastic = Some(Elasticity { stiffness: STIFFNESS, link_damping: 0.0 });
    }
    r
}

#[test]
fn elastic_joint_sends_its_motor_frame_right_after_its_feedback_each_sync() {
    let mut r = rig_with(store_with(Some(&bytes(&elastic(joint_record(42, 1, 2.0), 0)))), Config::default());
    r.node.set_calibration(crate::store::Calibration { position_offset: 0.5 }).unwrap();
    r.enable();
    for (c, q, qd, theta, theta_d) in
        [(6u8, 0.25f32, -0.25f32, 0.2503f32, 1.3f32), (7, -1.0, 0.5, -1.0021, -7.25), (8, 0.0, 0.0, 0.0, 9.5)]
    {
        r.joint.set(q, qd);
        r.joint.set_motor_of(0, Some((theta, theta_d)));
        r.host.send(Message::Sync(Sync { counter: c }));
        r.node.poll();
        let msgs = r.host.recv();
        let [Message::Feedback(a, fb), Message::MotorFeedback(b, mf)] = &msgs[..] else {
            panic!("SYNC {c}: expected feedback then motor feedback, got {msgs:?}")
        };
        assert_eq!((*a, *b), (n(1), n(1)), "the joint's own identifier offset in both ranges");
        assert_eq!((fb.cycle_mod4, mf.cycle_mod4), (c % 4, c % 4), "the same sample");
        assert_eq!((mf.drive, mf.warning), (DriveState::OperationEnabled, false));
        assert_eq!(fb.drive, mf.drive);
        // The calibration offset moves θ with q: the deflection θ − q is the sensor's.
        assert_eq!(mf.position, Feedback::position_from_rad((theta + 0.5) as f64));
        assert_eq!(mf.velocity, MotorFeedback::velocity_from_rad_s(theta_d as f64));
        assert!((mf.position_rad() - fb.position_rad() - (theta - q) as f64).abs() < 2e-6);
        // Half a count of 2⁻¹² rad/s; 9.5 rad/s saturates at the largest count, 8 − 2⁻¹² rad/s.
        let top = i16::MAX as f64 / 4096.0;
        assert!((mf.velocity_rad_s() - (theta_d as f64).clamp(-8.0, top)).abs() <= 1.0 / 8192.0 + 1e-9);
        // τ_e = K (θ − q) from the wire, within K · 2 lsb.
        let tau_e = STIFFNESS as f64 * (mf.position_rad() - fb.position_rad());
        assert!((tau_e - STIFFNESS as f64 * (theta - q) as f64).abs() < 0.02, "{tau_e}");
    }
    // An elastic joint sampled without its motor side: no motor frame, the feedback warns.
    r.joint.set_motor_of(0, None);
    r.host.send(Message::Sync(Sync { counter: 9 }));
    r.node.poll();
    let msgs = r.host.recv();
    let [Message::Feedback(_, fb)] = &msgs[..] else { panic!("{msgs:?}") };
    assert!(fb.warning);
}

#[test]
fn rigid_joint_sends_exactly_the_feedback_frame_it_sent_before() {
    // A rigid joint whose drive happens to report a motor side: the bytes on the bus are those of
    // the feedback frame alone, as without one.
    let mut frames = Vec::new();
    for motor in [None, Some((0.7, 3.0))] {
        let mut r = rig(Config::default());
        r.enable();
        r.joint.set(0.5, -0.25);
        r.joint.set_motor_of(0, motor);
        r.host.send(Message::Sync(Sync { counter: 6 }));
        r.node.poll();
        frames.push(r.host.recv_raw());
    }
    let expected = Feedback {
        drive: DriveState::OperationEnabled,
        warning: false,
        aux_kind: protocol::can::cyclic::AuxKind::None,
        cycle_mod4: 2,
        position: 1 << 19,
        velocity: -256,
        aux: 0,
    };
    let mut buf = [0u8; 8];
    expected.emit(&mut buf).unwrap();
    assert_eq!(frames[0], [(0x181, buf.to_vec())]);
    assert_eq!(frames[1], frames[0]);
}

#[test]
fn two_axis_module_sends_the_motor_frame_of_its_elastic_joint_only() {
    let rec = elastic(two_joint_record(42), 1);
    let mut r = rig_with_joints(store_with(Some(&bytes(&rec))), Config::default(), fake_joints(2));
    r.enable();
    r.joint.set_of(0, 0.1, 0.0);
    r.joint.set_of(1, 0.2, 0.1);
    r.joint.set_motor_of(0, Some((0.3, 0.0)));
    r.joint.set_motor_of(1, Some((0.25, -0.5)));
    r.host.send(Message::Sync(Sync { counter: 1 }));
    r.node.poll();
    let ids: Vec<u16> = r.host.recv_raw().into_iter().map(|(id, _)| id).collect();
    assert_eq!(ids, [0x181, 0x182, 0x282], "joint 0 rigid, joint 1 elastic right after its feedback");
    // A failed sample keeps the last one and warns on both frames.
    r.joint.0.borrow_mut()[1].fail = true;
    r.host.send(Message::Sync(Sync { counter: 2 }));
    r.node.poll();
    let msgs = r.host.recv();
    let mf = msgs.iter().find_map(|m| match m {
        Message::MotorFeedback(a, f) if *a == n(2) => Some(*f),
        _ => None,
    });
    let mf = mf.expect("motor frame of the last good sample");
    assert!(mf.warning);
    assert_eq!((mf.cycle_mod4, mf.velocity), (2, MotorFeedback::velocity_from_rad_s(-0.5)));
}

/// The frames of one SYNC (counter 6) of a one-joint module, elastic or not, on a bus with `cfg`.
fn frames_of_one_sync(cfg: Config, elastic_joint: bool, motor: Option<(f32, f32)>) -> Vec<(u16, Vec<u8>, bool)> {
    let rec = if elastic_joint { elastic(joint_record(42, 1, 2.0), 0) } else { joint_record(42, 1, 2.0) };
    let mut r = rig_with(store_with(Some(&bytes(&rec))), cfg);
    r.enable();
    r.joint.set(0.25, -0.25);
    r.joint.set_motor_of(0, motor);
    r.host.send(Message::Sync(Sync { counter: 6 }));
    r.node.poll();
    r.host.recv_frames()
}

#[test]
fn elastic_joint_on_can_fd_sends_one_16_byte_frame_with_what_the_two_classic_frames_carry() {
    let fd = Config { fd: true, ..Config::default() };
    let motor = Some((0.2503, -1.3));
    let classic = frames_of_one_sync(Config::default(), true, motor);
    let [(0x181, fb, false), (0x281, mf, false)] = &classic[..] else { panic!("{classic:?}") };
    let frames = frames_of_one_sync(fd, true, motor);
    let [(0x1C1, data, true)] = &frames[..] else { panic!("one 16-byte FD frame on 0x1C1: {frames:?}") };
    assert_eq!(data.len(), 16);
    // Bytes 0–7 are the classic feedback frame, byte for byte; the motor side decodes to the
    // classic motor frame.
    assert_eq!(&data[..8], &fb[..]);
    let ef = ElasticFeedback::parse(data).unwrap();
    assert_eq!(Ok(ef.motor()), MotorFeedback::parse(mf));
    assert_eq!(ef.motor_position, Feedback::position_from_rad(0.2503 + 0.0));
    assert_eq!(ef.link.drive, DriveState::OperationEnabled);
    assert!(!ef.link.warning);
    // Without its motor side: the 8-byte feedback frame alone, warning.
    let frames = frames_of_one_sync(fd, true, None);
    let [(0x181, data, true)] = &frames[..] else { panic!("{frames:?}") };
    assert!(Feedback::parse(data).unwrap().warning);
    // A rigid joint on CAN FD: its 8-byte feedback frame, as on classic CAN.
    let rigid = frames_of_one_sync(fd, false, motor);
    let [(0x181, data, true)] = &rigid[..] else { panic!("{rigid:?}") };
    let classic_rigid = frames_of_one_sync(Config::default(), false, motor);
    assert_eq!(data, &classic_rigid[0].1);
}

#[test]
fn elastic_joint_keeps_two_classic_frames_when_the_controller_cannot_send_fd() {
    CLASSIC_ONLY.with(|c| c.set(true));
    let frames = frames_of_one_sync(Config { fd: true, ..Config::default() }, true, Some((0.3, 0.5)));
    CLASSIC_ONLY.with(|c| c.set(false));
    let ids: Vec<(u16, usize, bool)> = frames.iter().map(|(id, d, fd)| (*id, d.len(), *fd)).collect();
    assert_eq!(ids, [(0x181, 8, false), (0x281, 8, false)]);
}

#[test]
fn two_axis_module_on_can_fd_sends_its_elastic_joint_as_one_frame() {
    let rec = elastic(two_joint_record(42), 1);
    let cfg = Config { fd: true, ..Config::default() };
    let mut r = rig_with_joints(store_with(Some(&bytes(&rec))), cfg, fake_joints(2));
    r.enable();
    r.joint.set_motor_of(0, Some((0.3, 0.0)));
    r.joint.set_motor_of(1, Some((0.25, -0.5)));
    r.host.send(Message::Sync(Sync { counter: 1 }));
    r.node.poll();
    let ids: Vec<(u16, usize)> = r.host.recv_frames().into_iter().map(|(id, d, _)| (id, d.len())).collect();
    assert_eq!(ids, [(0x181, 8), (0x1C2, 16)], "joint 0 rigid, joint 1 elastic");
}

// ---------------------------------------------------------------------------------------------
// Complex modules: several joints per node.
// ---------------------------------------------------------------------------------------------

/// Joint 1 of the two-axis module: torque 10 N·m, current 2 A, σ_r σ_m = 3 N·m/A → saturates at 6 N·m;
/// position limits ±1 rad.
const J1_TORQUE_MAX: f32 = 10.0;
const J1_SATURATION: f32 = 6.0;

/// A two-axis module (thesis §2.6.2): the one-joint record plus a second joint unit with its own
/// limits.
fn two_joint_record(serial: u32) -> ModuleRecord {
    let mut r = joint_record(serial, 1, 2.0);
    let Unit::Joint { unit, .. } = r.units[0] else { unreachable!() };
    let limits = JointLimits {
        position_min: -1.0,
        position_max: 1.0,
        velocity_max: 2.0,
        torque_max: J1_TORQUE_MAX,
        current_max: 2.0,
    };
    r.units.push(Unit::Joint { unit, limits, elastic: None, bounds: None, stop: StopReaction::default() }).unwrap();
    r
}

struct Chain2 {
    host: Host,
    a: TestNode,
    b: TestNode,
    ja: FakeJoint,
    jb: FakeJoint,
    clock: TestClock,
}

impl Chain2 {
    fn poll(&mut self) {
        for _ in 0..3 {
            self.a.poll();
            self.b.poll();
        }
    }
    fn send(&mut self, m: Message) {
        self.host.send(m);
        self.poll();
    }
    /// SYNC `c`: the feedback frames by identifier offset (address), in bus order.
    fn sync(&mut self, c: u8) -> Vec<(u8, Feedback)> {
        self.send(Message::Sync(Sync { counter: c }));
        self.clock.advance(2000);
        self.host
            .recv()
            .into_iter()
            .filter_map(|m| match m {
                Message::Feedback(a, f) => Some((a.get(), f)),
                _ => None,
            })
            .collect()
    }
    fn command(&mut self, sp: &[i16]) {
        self.send(Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: heapless::Vec::from_slice(sp).unwrap(),
        }));
    }
    fn commands(&self) -> [f32; 3] {
        [self.ja.command_of(0), self.ja.command_of(1), self.jb.command_of(0)]
    }
}

/// Host → A (two joints, serial 500) → B (one joint, serial 600); discovered, started, enabled.
fn two_joint_chain() -> Chain2 {
    let bus: Bus = Rc::default();
    let host = Host { can: endpoint(&bus) };
    let clock = TestClock::default();
    let line_a = wire(true);
    let line_b = wire(false);
    let chain_a = TestChain(
        DaisyChain {
            enable_in: line_a,
            enable_out: [line_b.clone(), wire(false), wire(false)],
            sense: [wire(true), wire(false), wire(false)],
        },
        1,
    );
    let chain_b = TestChain(
        DaisyChain {
            enable_in: line_b,
            enable_out: [wire(false), wire(false), wire(false)],
            sense: [wire(false), wire(false), wire(false)],
        },
        1,
    );
    let (ja, jb) = (fake_joints(2), fake_joint());
    let a = Node::new(
        endpoint(&bus),
        store_with(Some(&bytes(&two_joint_record(500)))),
        chain_a,
        clock.clone(),
        ja.clone(),
        Config::default(),
    );
    let b = Node::new(
        endpoint(&bus),
        store_with(Some(&bytes(&joint_record(600, 1, 2.0)))),
        chain_b,
        clock.clone(),
        jb.clone(),
        Config::default(),
    );
    let mut c = Chain2 { host, a, b, ja, jb, clock };
    assert_eq!((c.a.joint_count(), c.b.joint_count()), (2, 1));

    // Discovery as the host does it: the acknowledgement's joint count sets the next module's
    // address and first joint index.
    let (mut address, mut first) = (1u8, 0u8);
    let mut found = Vec::new();
    loop {
        c.send(Message::DiscoveryCommand(Command::Query));
        let Some(serial) = c.host.recv().into_iter().find_map(|m| match m {
            Message::DiscoveryReply(Reply::Identify { serial, .. }) => Some(serial),
            _ => None,
        }) else {
            break;
        };
        c.send(Message::DiscoveryCommand(Command::Assign { serial, address: n(address), first_joint: first }));
        let joints = c
            .host
            .recv()
            .into_iter()
            .find_map(|m| match m {
                Message::DiscoveryReply(Reply::AddressAck { serial: s, address: a, joints })
                    if s == serial && a == n(address) =>
                {
                    Some(joints)
                }
                _ => None,
            })
            .expect("address acknowledged");
        found.push((serial, address, first, joints));
        c.send(Message::DiscoveryCommand(Command::EnableSuccessor { address: n(address), connector: 0 }));
        c.host.recv();
        address += joints.max(1);
        first += joints;
    }
    assert_eq!(found, [(500, 1, 0, 2), (600, 3, 2, 1)], "consecutive joint indices and feedback addresses");
    assert_eq!((c.a.address(), c.b.address()), (Some(n(1)), Some(n(3))));

    c.send(Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None }));
    c.send(Message::DriveControl(None, DriveControl::Shutdown));
    c.send(Message::DriveControl(None, DriveControl::EnableOperation));
    assert_eq!((c.a.drive_state(), c.b.drive_state()), (DriveState::OperationEnabled, DriveState::OperationEnabled));
    c.host.recv();
    c
}

#[test]
fn two_joint_module_gets_consecutive_joints_feedback_per_joint_and_both_commands() {
    let mut c = two_joint_chain();
    c.ja.set_of(0, 0.2, 0.5);
    c.ja.set_of(1, -0.3, -0.25);
    c.jb.set(0.4, 0.0);
    let fb = c.sync(5);
    let ids: Vec<u8> = fb.iter().map(|(a, _)| *a).collect();
    assert_eq!(ids, [1, 2, 3], "one feedback frame per joint, A's joint 1 on address 2");
    for ((_, f), (q, v)) in fb.iter().zip([(0.2, 0.5), (-0.3, -0.25), (0.4, 0.0)]) {
        assert!((f.position_rad() - q).abs() < 1e-5 && (f.velocity_rad_s() - v).abs() < 1e-3, "{f:?}");
        assert_eq!((f.cycle_mod4, f.drive), (1, DriveState::OperationEnabled));
    }
    // Classic frame 0 carries joints 0, 1 (module A) and 2 (module B); applied at the next SYNC.
    c.command(&[8192, -8192, 16384]);
    assert_eq!(c.commands(), [0.0, 0.0, 0.0]);
    c.sync(6);
    assert_eq!(c.commands(), [10.0, -0.25 * J1_TORQUE_MAX, 20.0]);
    // The FD frame: all joints by index.
    let mut buf = [0u8; 64];
    let (id, len) = Message::FdCommand(FdCommand { setpoints: heapless::Vec::from_slice(&[-4096, 16384, 0]).unwrap() })
        .emit(&mut buf)
        .unwrap();
    c.a.handle_frame(id, &buf[..len]);
    c.b.handle_frame(id, &buf[..len]);
    c.sync(7);
    assert_eq!(c.commands(), [-5.0, 0.5 * J1_TORQUE_MAX, 0.0]);
    // A frame with joint 0 only: A misses joint 1's set-point (a missed cycle), B misses its own.
    c.command(&[100]);
    c.sync(8);
    assert_eq!((c.a.missed_cycles(), c.b.missed_cycles()), (1, 1));
    assert_eq!(c.a.drive_state(), DriveState::OperationEnabled);
}

#[test]
fn two_joint_module_saturates_each_joint_at_its_own_limits() {
    let mut c = two_joint_chain();
    c.command(&[32767, 32767, -32767]);
    let fb = c.sync(0);
    // Joint 0: min(40, 3·8) = 24; joint 1: min(10, 3·2) = 6; B: 24.
    assert_eq!(c.commands(), [SATURATION, J1_SATURATION, -SATURATION]);
    assert!(fb.iter().all(|(_, f)| f.warning), "saturation flagged per joint: {fb:?}");
    // 4096/32768 · 10 = 1.25 N·m is inside joint 1's limit; only joint 0 saturates at 24.
    c.command(&[32767, 4096, 0]);
    let fb = c.sync(1);
    assert_eq!(c.commands(), [SATURATION, 1.25, 0.0]);
    assert_eq!(fb.iter().map(|(_, f)| f.warning).collect::<Vec<_>>(), [true, false, false]);
    // Current mode: set-points are fractions of each joint's own current_max (8 A and 2 A).
    let cfg = Config { control: ControlMode::Current, ..Config::default() };
    let mut r = rig_with_joints(store_with(Some(&bytes(&two_joint_record(42)))), cfg, fake_joints(2));
    r.enable();
    r.host.send(Message::ClassicCommand(ClassicCommand {
        frame: 0,
        setpoints: heapless::Vec::from_slice(&[-32767, 32767]).unwrap(),
    }));
    r.node.poll();
    r.host.send(Message::Sync(Sync { counter: 0 }));
    r.node.poll();
    assert!((r.joint.command_of(0) + CURRENT_MAX * 32767.0 / 32768.0).abs() < 1e-4);
    assert!((r.joint.command_of(1) - 2.0 * 32767.0 / 32768.0).abs() < 1e-4, "joint 1 follows its own current_max");
}

#[test]
fn watchdog_zeroes_both_joints_and_a_limit_on_either_joint_stops_the_whole_module() {
    let mut c = two_joint_chain();
    c.command(&[8192, 8192, 8192]);
    c.sync(0);
    assert_eq!(c.commands(), [10.0, 2.5, 10.0]);
    let (w, _) = c.a.config().watchdog();
    let mut k = 1;
    let mut seen = Vec::new();
    while c.a.drive_state() != DriveState::Fault {
        c.send(Message::Sync(Sync { counter: k }));
        c.clock.advance(2000);
        seen.extend(c.host.recv());
        k += 1;
        assert!(k <= w + 2, "watchdog within W+1 cycles");
    }
    assert_eq!(c.commands(), [0.0, 0.0, 0.0], "both joints of A (and B) at zero torque");
    assert_eq!(c.b.drive_state(), DriveState::Fault);
    assert!(seen
        .iter()
        .any(|m| matches!(m, Message::Emergency(a, e) if *a == n(1) && e.code == ErrorCode::COMMAND_TIMEOUT)));

    // Re-enable, then drive A's joint 1 (not joint 0) past its own ±1 rad limit.
    c.send(Message::DriveControl(None, DriveControl::FaultReset));
    c.send(Message::DriveControl(None, DriveControl::Shutdown));
    c.send(Message::DriveControl(None, DriveControl::EnableOperation));
    assert_eq!(c.a.drive_state(), DriveState::OperationEnabled);
    c.command(&[8192, 8192, 8192]);
    c.sync(10);
    c.ja.set_of(1, 1.5, 0.0);
    c.command(&[8192, 8192, 8192]);
    c.send(Message::Sync(Sync { counter: 11 }));
    // Joint 0 at 0.1 rad is inside; 1.5 rad is inside joint 0's ±2.9 but outside joint 1's ±1.
    assert_eq!(c.a.drive_state(), DriveState::SwitchOnDisabled, "quick stop of the whole module (ended at standstill)");
    assert_eq!((c.ja.command_of(0), c.ja.command_of(1)), (0.0, 0.0));
    assert!(c.ja.brake_of(0) && c.ja.brake_of(1));
    let limit = c.host.recv().into_iter().find_map(|m| match m {
        Message::Emergency(a, e) if a == n(1) && e.code == ErrorCode::LIMIT => Some(e.info),
        _ => None,
    });
    assert_eq!(limit.map(|i| i >> 24), Some(1), "the emergency names joint 1");
    assert_eq!(c.b.drive_state(), DriveState::OperationEnabled, "the other module keeps running");
}

// ---------------------------------------------------------------------------------------------
// Idle polls: `next_deadline_us` / `is_idle` and `accepts_id`.
// ---------------------------------------------------------------------------------------------

/// Everything outside the node a poll could touch, plus the node's observable state.
#[derive(Debug, PartialEq)]
struct Observed {
    samples: usize,
    command: u32,
    brake: bool,
    address: Option<NodeId>,
    nmt: protocol::can::nmt::NmtState,
    drive: DriveState,
    missed: u8,
    deadline: Option<u64>,
}

fn observe(r: &Rig) -> Observed {
    let j = r.joint.0.borrow();
    Observed {
        samples: j[0].samples,
        command: j[0].command.to_bits(),
        brake: j[0].brake,
        address: r.node.address(),
        nmt: r.node.nmt_state(),
        drive: r.node.drive_state(),
        missed: r.node.missed_cycles(),
        deadline: r.node.next_deadline_us(),
    }
}

/// Randomized: the host sends random protocol traffic at random instants; whenever the node has
/// nothing to receive and `is_idle(now)` holds, a poll must send nothing and change nothing (the
/// invariant of `Node::next_deadline_us` the emulator's wake-up rule relies on). Frames whose
/// identifier `accepts_id` rejects never change anything either. Also checks that idle polls do
/// happen (the check is not vacuous) and that non-idle ones act.
#[test]
fn idle_polls_change_nothing_and_rejected_identifiers_are_ignored() {
    let mut seed = 0x1234_5678_9ABC_DEF1u64;
    let mut rnd = move |n: u64| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed % n
    };
    let (mut idle_checked, mut acted) = (0, 0);
    for run in 0..40 {
        let stop = [
            StopReaction::default(),
            StopReaction { decelerate_ms: 20, damping: 2.0, hold: Hold::Brake },
            StopReaction { decelerate_ms: 7, damping: 1.0, hold: Hold::Servo { kp: 50.0, kd: 2.0, time_ms: 30 } },
            StopReaction { decelerate_ms: 0, damping: 0.0, hold: Hold::Servo { kp: 50.0, kd: 2.0, time_ms: 3 } },
        ][run % 4];
        let cfg =
            Config { heartbeat_ms: 50 + run as u32, cycle_us: 1000 + 500 * (run as u32 % 3), ..Config::default() };
        let mut r = rig_stop(stop, cfg);
        for step in 0..600u32 {
            // Random host traffic.
            let a = Some(n(1));
            match rnd(24) {
                0 => r.host.send(Message::DiscoveryCommand(Command::Assign {
                    serial: 42,
                    address: n(1),
                    first_joint: 0,
                })),
                1 => r.host.send(Message::DiscoveryCommand(Command::Reset)),
                2 => r.host.send(Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None })),
                3 => r.host.send(Message::Nmt(NmtCommand {
                    cs: [NmtCs::Stop, NmtCs::EnterPreOperational, NmtCs::ResetCommunication][rnd(3) as usize],
                    node: None,
                })),
                4 | 5 => {
                    let c = [
                        DriveControl::Shutdown,
                        DriveControl::EnableOperation,
                        DriveControl::QuickStop,
                        DriveControl::FaultReset,
                        DriveControl::DisableVoltage,
                    ][rnd(5) as usize];
                    r.host.send(Message::DriveControl(a.filter(|_| rnd(2) == 0), c));
                }
                6..=9 => r.host.send(Message::Sync(Sync { counter: (step % 256) as u8 })),
                10..=13 => r.host.send(Message::ClassicCommand(ClassicCommand {
                    frame: 0,
                    setpoints: heapless::Vec::from_slice(&[rnd(2000) as i16 - 1000, 0, 0, 0]).unwrap(),
                })),
                14 => r.host.send(Message::Request(n(1), Request::UploadInit { block_size: 1 + rnd(20) as u8 })),
                15 => r.host.send(Message::Request(
                    n(1),
                    Request::BlockAck { ack_seq: rnd(8) as u8, block_size: 1 + rnd(20) as u8 },
                )),
                16 => r.host.send(Message::DiscoveryCommand(Command::Query)),
                17 => {
                    // A frame some node would never act on: must change nothing, in any state.
                    let id = loop {
                        let id = rnd(0x800) as u16;
                        if !crate::node::accepts_id(id) {
                            break id;
                        }
                    };
                    let len = rnd(9) as usize;
                    let data: Vec<u8> = (0..len).map(|_| rnd(256) as u8).collect();
                    r.host.recv();
                    let before = observe(&r);
                    r.node.handle_frame(id, &data);
                    assert_eq!(observe(&r), before, "frame {id:#x} {data:?} rejected by accepts_id changed the node");
                    assert!(r.host.recv().is_empty(), "frame {id:#x} rejected by accepts_id made the node send");
                }
                _ => {}
            }
            let v = [0.0, 0.005, 0.3, 1.0][rnd(4) as usize];
            r.joint.set(0.1, v);
            // Up to 4 polls at random instants.
            for _ in 0..1 + rnd(4) {
                let now = r.clock.0.get();
                match (rnd(3), r.node.next_deadline_us()) {
                    // Right before or right at the deadline: the boundary the invariant is about.
                    (0, Some(t)) if t > now => r.clock.0.set(t - rnd(2)),
                    _ => r.clock.advance([0, 1, 50, 100, 100, 400, 1000, 3000][rnd(8) as usize]),
                }
                let rx_empty = r.bus.borrow().queues[r.node.bus_mut().me].is_empty();
                let now = r.clock.0.get();
                if rx_empty && r.node.is_idle(now) {
                    r.host.recv();
                    let before = observe(&r);
                    r.node.poll();
                    assert_eq!(observe(&r), before, "run {run} step {step}: an idle poll at {now} µs changed the node");
                    assert!(r.host.recv().is_empty(), "run {run} step {step}: an idle poll at {now} µs sent frames");
                    idle_checked += 1;
                } else {
                    r.node.poll();
                    acted += 1;
                }
            }
        }
    }
    assert!(idle_checked > 1000 && acted > 1000, "idle {idle_checked}, acted {acted}");
}

#[test]
fn deadlines_of_heartbeat_watchdog_and_stop_reaction() {
    let mut r = rig(Config { heartbeat_ms: 100, ..Config::default() });
    assert_eq!(r.node.next_deadline_us(), None, "unaddressed and idle: never");
    r.assign();
    assert_eq!(r.node.next_deadline_us(), Some(100_000), "next heartbeat");
    assert!(r.node.is_idle(99_999) && !r.node.is_idle(100_000));
    r.nmt(NmtCs::Start);
    r.drive(DriveControl::Shutdown);
    r.drive(DriveControl::EnableOperation);
    let (_, limit) = r.node.config().watchdog();
    assert_eq!(r.node.next_deadline_us(), Some(limit + 1), "watchdog (last valid command at 0)");
    r.clock.advance(limit + 1);
    r.node.poll();
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    // A pending frame: poll now.
    r.host.send(Message::Sync(Sync { counter: 0 }));
    r.node.handle_frame(protocol::can::ids::SYNC, &[0]);
    assert_eq!(r.node.next_deadline_us(), Some(0));
}

// ---------------------------------------------------------------------------------------------
// Stop reaction: braked joints brake within the decelerate window, brake-less joints hold.
// ---------------------------------------------------------------------------------------------

/// The events that stop a joint under torque.
#[derive(Clone, Copy, Debug, PartialEq)]
enum StopEvent {
    QuickStop,
    Watchdog,
    BusOff,
    Fault,
    /// The power stage reports a fault at the next SYNC ([`JointIo::drive_fault`]).
    Drive(DriveFault),
    ResetCommunication,
    ResetNode,
}

const STOP_EVENTS: [StopEvent; 8] = [
    StopEvent::QuickStop,
    StopEvent::Watchdog,
    StopEvent::BusOff,
    StopEvent::Fault,
    StopEvent::Drive(DriveFault::OverTemperature),
    StopEvent::Drive(DriveFault::OverCurrent),
    StopEvent::ResetCommunication,
    StopEvent::ResetNode,
];

/// Set-point before the stop: 6000 / 32768 of 40 N·m ≈ 7.32 N·m.
const STOP_CMD: i16 = 6000;

/// Enables the rig, applies [`STOP_CMD`] with the joint moving at 0.3 rad, 0.5 rad/s, then
/// triggers `e`; returns the clock time of the event, µs.
fn run_to_stop(r: &mut Rig, e: StopEvent) -> u64 {
    r.enable();
    r.joint.set(0.3, 0.5);
    r.cycle(0, Some(STOP_CMD));
    r.sync(1);
    r.command(STOP_CMD);
    assert!(r.joint.command() > 0.0 && !r.joint.brake());
    match e {
        StopEvent::QuickStop => r.drive(DriveControl::QuickStop),
        StopEvent::Watchdog => {
            // Silent bus: neither SYNC nor command.
            let (_, limit) = r.node.config().watchdog();
            r.clock.advance(limit + 1);
            r.node.poll();
        }
        StopEvent::BusOff => {
            r.bus.borrow_mut().offline = true;
            r.node.bus_off();
            r.node.poll();
            r.bus.borrow_mut().offline = false;
        }
        StopEvent::Fault => r.node.report_fault(ErrorCode::TEMPERATURE, 7),
        StopEvent::Drive(f) => {
            r.joint.0.borrow_mut()[0].drive_fault = Some(f);
            r.host.send(Message::Sync(Sync { counter: 2 }));
            r.node.poll();
        }
        StopEvent::ResetCommunication => r.nmt(NmtCs::ResetCommunication),
        StopEvent::ResetNode => r.nmt(NmtCs::ResetNode),
    }
    let expected = match e {
        StopEvent::QuickStop => DriveState::QuickStopActive,
        StopEvent::Watchdog | StopEvent::BusOff | StopEvent::Fault | StopEvent::Drive(_) => DriveState::Fault,
        StopEvent::ResetCommunication | StopEvent::ResetNode => DriveState::SwitchOnDisabled,
    };
    assert_eq!(r.node.drive_state(), expected, "{e:?}");
    assert!(r.node.stop_reaction_running() || r.joint.brake(), "{e:?}: reacting or braked");
    r.clock.0.get()
}

/// Advances the clock to `t` µs in 1 ms steps (polling each), no SYNC.
fn poll_until(r: &mut Rig, t: u64) {
    while r.clock.0.get() < t {
        r.clock.advance(1000.min(t - r.clock.0.get()));
        r.node.poll();
    }
}

fn hold_expired(codes: &[(ErrorCode, u32)]) -> Vec<u32> {
    codes.iter().filter(|(c, _)| *c == ErrorCode::HOLD_EXPIRED).map(|(_, i)| *i).collect()
}

impl Rig {
    fn emergencies_with_info(&self) -> Vec<(ErrorCode, u32)> {
        self.host
            .recv()
            .into_iter()
            .filter_map(|m| match m {
                Message::Emergency(_, e) => Some((e.code, e.info)),
                _ => None,
            })
            .collect()
    }
}

#[test]
fn braked_joint_decelerates_then_brakes_within_the_window_for_every_stop_event() {
    let stop = StopReaction { decelerate_ms: 40, damping: 2.0, hold: Hold::Brake };
    for e in STOP_EVENTS {
        let mut r = rig_stop(stop, Config::default());
        let t0 = run_to_stop(&mut r, e);
        // Decelerating: τ_ff − d · q̇ = 7.32 − 2 · 0.5, brake released (the joint still moves).
        let decel = torque_of(STOP_CMD) - 1.0;
        assert_eq!((r.joint.command(), r.joint.brake()), (decel, false), "{e:?} at the event");
        for k in 1..40u64 {
            poll_until(&mut r, t0 + k * 1000);
            assert_eq!((r.joint.command(), r.joint.brake()), (decel, false), "{e:?} at {k} ms");
        }
        // The window ends: brake engaged, zero torque — exactly at t0 + 40 ms.
        poll_until(&mut r, t0 + 40_000);
        assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true), "{e:?} at the end of the window");
        assert!(!r.node.stop_reaction_running(), "{e:?}");
        if e == StopEvent::QuickStop {
            assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled, "the quick stop is over");
        }
        // And stays so, without any hold emergency.
        poll_until(&mut r, t0 + 1_000_000);
        assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true), "{e:?} 1 s later");
        assert!(hold_expired(&r.emergencies_with_info()).is_empty(), "{e:?}");
    }
}

#[test]
fn braked_joint_brakes_at_standstill_before_the_window_ends_and_at_once_without_a_window() {
    let stop = StopReaction { decelerate_ms: 500, damping: 2.0, hold: Hold::Brake };
    let mut r = rig_stop(stop, Config::default());
    let t0 = run_to_stop(&mut r, StopEvent::QuickStop);
    poll_until(&mut r, t0 + 10_000);
    assert!(!r.joint.brake());
    r.joint.set(0.3, 0.0);
    // The next tick (one cycle period at most) sees the standstill.
    poll_until(&mut r, t0 + 12_000);
    assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true));
    assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled);
    // A version-1 record's default: no window, brake at once.
    for e in STOP_EVENTS {
        let mut r = rig(Config::default());
        run_to_stop(&mut r, e);
        assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true), "{e:?}");
    }
    // An encoder fault: the drive cannot decelerate that joint, the brake goes on at once.
    let mut r = rig_stop(stop, Config::default());
    r.enable();
    r.cycle(0, Some(STOP_CMD));
    r.joint.0.borrow_mut()[0].fail = true;
    r.sync(1);
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    assert_eq!((r.joint.command(), r.joint.brake()), (0.0, true));
}

#[test]
fn brake_less_joint_holds_pd_plus_feedforward_then_releases_after_t_with_an_emergency_for_every_stop_event() {
    let (kp, kd) = (100.0f32, 3.0f32);
    let hold = Hold::Servo { kp, kd, time_ms: 200 };
    let stop = StopReaction { decelerate_ms: 10, damping: 2.0, hold };
    let ff = torque_of(STOP_CMD);
    for e in STOP_EVENTS {
        let mut r = rig_stop(stop, Config::default());
        let t0 = run_to_stop(&mut r, e);
        // Deceleration (the joint still moves at 0.5 rad/s), then the hold around q = 0.3 rad
        // where the window ended.
        assert_eq!((r.joint.command(), r.joint.brake()), (ff - 1.0, false), "{e:?} decelerating");
        poll_until(&mut r, t0 + 10_000);
        assert_eq!((r.joint.command(), r.joint.brake()), (ff - kd * 0.5, false), "{e:?} hold starts at q_stop");
        // Pushed away, it is pulled back: τ_ff + kp (q_stop − q) − kd q̇ (from the next tick on).
        r.joint.set(0.28, -0.1);
        for k in 12..210u64 {
            poll_until(&mut r, t0 + k * 1000);
            let want = ff + kp * (0.3 - 0.28) - kd * -0.1;
            assert!((r.joint.command() - want).abs() < 1e-4, "{e:?} at {k} ms: {} ≠ {want}", r.joint.command());
            assert!(!r.joint.brake(), "{e:?}: brake-less joint held by its drive");
        }
        assert!(hold_expired(&r.emergencies_with_info()).is_empty(), "{e:?}: no emergency during the hold");
        // T = 200 ms after the hold began: zero torque and an emergency naming the joint.
        poll_until(&mut r, t0 + 210_000);
        assert_eq!(r.joint.command(), 0.0, "{e:?} after T");
        assert!(!r.node.stop_reaction_running());
        let expired = hold_expired(&r.emergencies_with_info());
        if e == StopEvent::ResetNode {
            assert!(expired.is_empty(), "an unaddressed node sends nothing");
        } else {
            let counts = crate::node::position_counts(0.28) as u32 & 0x00FF_FFFF;
            assert_eq!(expired, [counts], "{e:?}: one HOLD_EXPIRED, joint 0, position count");
        }
        poll_until(&mut r, t0 + 500_000);
        assert_eq!(r.joint.command(), 0.0);
        assert!(hold_expired(&r.emergencies_with_info()).is_empty(), "{e:?}: the emergency is sent once");
    }
}

#[test]
fn brake_less_hold_in_current_mode_without_window_with_a_failed_sensor_and_until_the_host_takes_over() {
    // Current mode, no window: the hold starts at once; output = τ / (σ_r σ_m).
    let hold = Hold::Servo { kp: 50.0, kd: 0.0, time_ms: 100 };
    let stop = StopReaction { decelerate_ms: 0, damping: 0.0, hold };
    let cfg = Config { control: ControlMode::Current, ..Config::default() };
    let mut r = rig_stop(stop, cfg);
    let t0 = run_to_stop(&mut r, StopEvent::Fault);
    let ff_current = STOP_CMD as f32 / 32768.0 * CURRENT_MAX;
    let kt = GEAR_RATIO * TORQUE_CONSTANT;
    assert!((r.joint.command() - ff_current).abs() < 1e-5, "at q_stop only the feedforward");
    r.joint.set(0.31, 0.0);
    poll_until(&mut r, t0 + 2000);
    assert!((r.joint.command() - (ff_current * kt - 0.5) / kt).abs() < 1e-5, "{}", r.joint.command());
    // The host re-enables: the set-points take over, the hold ends without an emergency.
    r.drive(DriveControl::FaultReset);
    assert!(r.node.stop_reaction_running(), "a fault reset does not end the hold");
    r.drive(DriveControl::Shutdown);
    r.drive(DriveControl::EnableOperation);
    assert_eq!(r.node.drive_state(), DriveState::OperationEnabled);
    assert!(!r.node.stop_reaction_running());
    assert!(hold_expired(&r.emergencies_with_info()).is_empty());

    // A failed sensor: feedforward only (no PD on a position it cannot see), still for T only.
    let mut r = rig_stop(StopReaction { decelerate_ms: 20, damping: 1.0, hold }, Config::default());
    r.enable();
    r.cycle(0, Some(STOP_CMD));
    r.sync(1);
    r.joint.0.borrow_mut()[0].fail = true;
    r.joint.set(0.0, 1.0);
    let fb = r.cycle(2, Some(STOP_CMD));
    assert_eq!(fb.drive, DriveState::Fault);
    let t0 = r.clock.0.get() - 2000;
    assert_eq!((r.joint.command(), r.joint.brake()), (torque_of(STOP_CMD), false), "feedforward only");
    poll_until(&mut r, t0 + 99_000);
    assert_eq!(r.joint.command(), torque_of(STOP_CMD));
    poll_until(&mut r, t0 + 100_000);
    assert_eq!(r.joint.command(), 0.0);
    assert_eq!(hold_expired(&r.emergencies_with_info()).len(), 1);
}

#[test]
fn service_mode_and_calibration_are_refused_while_a_joint_is_held() {
    let hold = Hold::Servo { kp: 50.0, kd: 1.0, time_ms: 100 };
    let mut r = rig_stop(StopReaction { decelerate_ms: 0, damping: 0.0, hold }, Config::default());
    let t0 = run_to_stop(&mut r, StopEvent::ResetCommunication);
    assert_eq!(r.node.nmt_state(), protocol::can::nmt::NmtState::PreOperational);
    assert_eq!(unlock(&mut r), Response::Abort { code: AbortCode::STATE });
    assert!(r.node.set_calibration(crate::store::Calibration { position_offset: 0.1 }).is_err());
    poll_until(&mut r, t0 + 100_000);
    assert!(!r.node.stop_reaction_running());
    assert!(matches!(unlock(&mut r), Response::ServiceAck { .. }));
}

// ---------------------------------------------------------------------------------------------
// First boot from a provisioning blob.
// ---------------------------------------------------------------------------------------------

fn blob(record: &[u8]) -> Vec<u8> {
    let mut out = [0u8; protocol::provision::MAX_BLOB_LEN];
    let n = protocol::provision::encode_blob(record, &mut out).unwrap();
    out[..n].to_vec()
}

/// The blob's record lands in an empty store (with its serial) and the node serves it; a second
/// boot leaves the store alone even with another blob; a corrupt blob or erased flash changes
/// nothing and the node stays unprovisioned.
#[test]
fn first_boot_moves_a_blob_into_an_empty_store_once_and_refuses_a_corrupt_one() {
    use crate::provision::{first_boot, FirstBoot};
    let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
    let rec = bytes(&joint_record(777, 1, 2.0));
    let good = blob(&rec);
    let mut s = store_with(None);
    assert_eq!(first_boot(&mut s, &[0xFF; 64], &mut scratch.0), Ok(FirstBoot::NoBlob));
    let mut corrupt = good.clone();
    corrupt[20] ^= 1;
    assert!(matches!(first_boot(&mut s, &corrupt, &mut scratch.0), Ok(FirstBoot::Refused(_))));
    assert_eq!(s.read(Key::Record, &mut scratch.0), Ok(None));
    assert_eq!(first_boot(&mut s, &good, &mut scratch.0), Ok(FirstBoot::Provisioned { len: rec.len(), serial: 777 }));
    let other = blob(&bytes(&joint_record(778, 2, 2.5)));
    assert_eq!(first_boot(&mut s, &other, &mut scratch.0), Ok(FirstBoot::AlreadyProvisioned));
    let r = s.read(Key::Record, &mut scratch.0).unwrap().unwrap();
    assert_eq!(&scratch.0[r], &rec[..]);
    assert_eq!(s.serial(&mut scratch.0), Some(777));
    let r = rig_with(s, Config::default());
    assert_eq!((r.node.record_state(), r.node.serial()), (RecordState::Valid, 777));
}

/// Power cut at every byte of the first-boot writes: the next boot either finds the whole record
/// or none (and provisions again), never a corrupt one.
#[test]
fn first_boot_power_loss_sweep_ends_provisioned_or_retries() {
    use crate::provision::{first_boot, FirstBoot};
    use sequential_storage::mock_flash::{MockFlashBase, WriteCountCheck};
    type Mock = MockFlashBase<4, 4, 1024>;
    let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
    let rec = bytes(&joint_record(31, 1, 2.0));
    let good = blob(&rec);
    let mut cut = 0u32;
    loop {
        let mut flash = Mock::new(WriteCountCheck::Twice, None, true);
        flash.bytes_until_shutoff = Some(cut);
        let mut s = Store::new(flash, Mock::FULL_FLASH_RANGE).unwrap();
        let result = first_boot(&mut s, &good, &mut scratch.0);
        let mut flash = s.into_flash();
        let completed = flash.bytes_until_shutoff.is_some();
        flash.bytes_until_shutoff = None;
        let mut s = Store::new(flash, Mock::FULL_FLASH_RANGE).unwrap();
        match s.read(Key::Record, &mut scratch.0).unwrap() {
            Some(r) => assert_eq!(&scratch.0[r], &rec[..], "cut {cut}: corrupt record"),
            None => {
                assert!(!completed, "cut {cut}: a completed first boot lost the record");
                // The next boot provisions again.
                let again = first_boot(&mut s, &good, &mut scratch.0);
                assert_eq!(again, Ok(FirstBoot::Provisioned { len: rec.len(), serial: 31 }), "cut {cut}");
            }
        }
        if completed {
            assert!(result.is_ok());
            break;
        }
        cut += 1;
    }
    assert!(cut > 100, "the sweep covered the writes ({cut} bytes)");
}

// ---------------------------------------------------------------------------------------------
// Drive faults and sensor faults (module docs, "Drive faults").
// ---------------------------------------------------------------------------------------------

/// The two-axis module, enabled, both joints under torque ([`STOP_CMD`]); returns the rig.
fn two_axis_enabled() -> Rig {
    let rec = two_joint_record(42);
    let mut r = rig_with_joints(store_with(Some(&bytes(&rec))), Config::default(), fake_joints(2));
    r.enable();
    // Two cycles: the set-points of the first are active from the second SYNC on.
    for c in 0..2 {
        r.sync_all(c);
        r.command_both(STOP_CMD);
    }
    r.host.recv();
    r
}

impl Rig {
    /// Set-point `raw` for joints 0 and 1.
    fn command_both(&mut self, raw: i16) {
        self.host.send(Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: heapless::Vec::from_slice(&[raw, raw, 0, 0]).unwrap(),
        }));
        self.node.poll();
    }
    /// SYNC `c`; every frame the node answered with.
    fn sync_all(&mut self, c: u8) -> Vec<Message> {
        self.host.send(Message::Sync(Sync { counter: c }));
        self.node.poll();
        self.host.recv()
    }
}

fn emergencies_of(msgs: &[Message]) -> Vec<(ErrorCode, u32, DriveState)> {
    msgs.iter()
        .filter_map(|m| match m {
            Message::Emergency(_, e) => Some((e.code, e.info, e.drive)),
            _ => None,
        })
        .collect()
}

fn feedback_states(msgs: &[Message]) -> Vec<DriveState> {
    msgs.iter()
        .filter_map(|m| match m {
            Message::Feedback(_, f) => Some(f.drive),
            _ => None,
        })
        .collect()
}

#[test]
fn drive_fault_of_joint_1_latches_the_fault_names_joint_and_cause_and_only_a_fault_reset_leaves_it() {
    for (f, code) in
        [(DriveFault::OverTemperature, ErrorCode::TEMPERATURE), (DriveFault::OverCurrent, ErrorCode::OVERCURRENT)]
    {
        let mut r = two_axis_enabled();
        assert!(r.joint.command_of(1) > 0.0, "{f:?}: joint 1 under torque before the fault");
        r.joint.0.borrow_mut()[1].drive_fault = Some(f);
        let msgs = r.sync_all(1);
        assert_eq!(r.node.drive_state(), DriveState::Fault, "{f:?}");
        // One emergency: the cause's code, joint 1 in bits 24–31, the drive state after it.
        assert_eq!(emergencies_of(&msgs), [(code, 1 << 24, DriveState::Fault)], "{f:?}");
        assert_eq!(feedback_states(&msgs), [DriveState::Fault, DriveState::Fault], "{f:?}: both joints report it");
        // Torque off per the stop reaction (the default record: brake at once, zero output).
        for j in 0..2 {
            assert_eq!((r.joint.command_of(j), r.joint.brake_of(j)), (0.0, true), "{f:?} joint {j}");
        }
        // The condition clears: still latched; no set-point, shutdown or enable leaves it.
        r.joint.0.borrow_mut()[1].drive_fault = None;
        r.command_both(STOP_CMD);
        for c in [DriveControl::Shutdown, DriveControl::EnableOperation, DriveControl::QuickStop] {
            r.drive(c);
            assert_eq!(r.node.drive_state(), DriveState::Fault, "{f:?}: {c:?} ignored");
        }
        let msgs = r.sync_all(2);
        assert!(emergencies_of(&msgs).is_empty(), "{f:?}: the latched fault is reported once");
        assert_eq!((r.joint.command_of(1), r.joint.brake_of(1)), (0.0, true), "{f:?}");
        // Fault reset: switch-on disabled and the all-clear; the drive can be enabled again.
        r.drive(DriveControl::FaultReset);
        assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled, "{f:?}");
        assert_eq!(r.emergencies(), [ErrorCode::NO_ERROR], "{f:?}");
        r.drive(DriveControl::Shutdown);
        r.drive(DriveControl::EnableOperation);
        assert_eq!(r.node.drive_state(), DriveState::OperationEnabled, "{f:?}: enabled again");
    }
}

#[test]
fn a_persisting_drive_fault_latches_again_after_a_fault_reset_and_a_hot_drive_never_enables() {
    let mut r = two_axis_enabled();
    r.joint.0.borrow_mut()[0].drive_fault = Some(DriveFault::OverTemperature);
    r.sync_all(1);
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    // Reset while still hot: the next SYNC latches it again, with a new emergency.
    r.drive(DriveControl::FaultReset);
    assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled);
    r.host.recv();
    let msgs = r.sync_all(2);
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    assert_eq!(emergencies_of(&msgs), [(ErrorCode::TEMPERATURE, 0, DriveState::Fault)]);
    // Not under torque (ready to switch on, not enabled): a drive fault latches all the same, so
    // the enable that follows is refused.
    let rec = two_joint_record(42);
    let mut r = rig_with_joints(store_with(Some(&bytes(&rec))), Config::default(), fake_joints(2));
    r.assign();
    r.nmt(NmtCs::Start);
    r.drive(DriveControl::Shutdown);
    assert_eq!(r.node.drive_state(), DriveState::ReadyToSwitchOn);
    r.joint.0.borrow_mut()[1].drive_fault = Some(DriveFault::OverCurrent);
    r.host.recv();
    let msgs = r.sync_all(0);
    assert_eq!(emergencies_of(&msgs), [(ErrorCode::OVERCURRENT, 1 << 24, DriveState::Fault)]);
    r.drive(DriveControl::EnableOperation);
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    assert_eq!((r.joint.command_of(1), r.joint.brake_of(1)), (0.0, true));
}

#[test]
fn sensor_fault_of_joint_1_under_torque_is_an_encoder_fault_naming_joint_1() {
    let mut r = two_axis_enabled();
    r.joint.0.borrow_mut()[1].fail = true;
    let msgs = r.sync_all(1);
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    assert_eq!(emergencies_of(&msgs), [(ErrorCode::ENCODER, 1 << 24, DriveState::Fault)]);
    for j in 0..2 {
        assert_eq!((r.joint.command_of(j), r.joint.brake_of(j)), (0.0, true), "joint {j}");
    }
    // The encoder keeps failing: no further emergency; after it recovers only a fault reset
    // leaves the fault.
    assert!(emergencies_of(&r.sync_all(2)).is_empty());
    r.joint.0.borrow_mut()[1].fail = false;
    r.drive(DriveControl::EnableOperation);
    assert_eq!(r.node.drive_state(), DriveState::Fault);
    r.drive(DriveControl::FaultReset);
    assert_eq!(r.node.drive_state(), DriveState::SwitchOnDisabled);
}
