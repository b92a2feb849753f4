//! The module node: the state machine of [`protocol::can`] ("Writing a node on top") over the
//! hardware traits of [`crate::hal`], a CAN port and the flash [`Store`].
//!
//! One `Node` type, its methods grouped by responsibility: this file holds the state, boot,
//! polling, frame dispatch, NMT and drive control, and the frames it sends; `chain.rs` the
//! discovery (daisy chain, address); `cyclic.rs` SYNC, feedback and set-points; `stop.rs` the stop
//! reaction and the outputs; `service.rs` the record transfer and service mode; `tests.rs` the
//! tests.
//!
//! # Bus
//!
//! The bus is an [`embedded_can::nb::Can`]: the node never blocks on it. [`Node::poll`] drains the
//! receive side until `WouldBlock` (at most [`RX_PER_POLL`] frames), then hands queued frames to
//! `transmit` until it answers `WouldBlock` (a displaced lower-priority frame goes back to the head
//! of the queue). Cyclic and emergency frames enter the software queue at the head, management
//! frames at the tail. `embedded-can` frames are classic (≤ 8 bytes); a board with a CAN FD
//! controller passes the FD command frame to [`Node::handle_frame`] directly.
//!
//! A caller may skip polls that cannot do anything: [`Node::next_deadline_us`] (with
//! [`Node::timer_deadline_us`] / [`Node::transmit_queued`]) says until when a poll with nothing
//! received is a no-op, and [`accepts_id`] which identifiers a node may act on at all (for the CAN
//! controller's acceptance filter). The emulator (`modrob-sim`) wakes its node threads by these.
//!
//! # States
//!
//! * NMT ([`protocol::can::nmt`]): an unaddressed module is pre-operational and silent except
//!   for discovery replies; it sends its boot-up message as soon as discovery assigns its address
//!   (as a CiA 305 LSS node does after getting its node-ID), then a heartbeat every
//!   [`Config::heartbeat_ms`].
//! * Drive ([`protocol::can::cyclic::DriveState`]): starts in switch-on disabled after every
//!   power-up and reset — the node never re-enables torque by itself. `EnableOperation` is refused
//!   unless NMT operational, the record valid ([`crate::load_record`]), the module has at least one
//!   joint and service mode is locked; a refusal because of the record is reported by an emergency
//!   [`ErrorCode::RECORD_INVALID`].
//! * Service mode ([`protocol::can::transfer`], "Service mode"): entered by the challenge–response
//!   (`ServiceChallenge`, 3 `Challenge` frames with a fresh nonce, 3 `ServiceUnlock` frames with
//!   the HMAC tag under the module key of [`Key::ModuleKey`]) only where
//!   `service_unlock_allowed`; left by `ServiceLock`, a new challenge, NMT start, any reset.
//!   Failed answers are counted ([`Node::auth_failures`]) and, after three in a row, challenges
//!   are refused for an exponentially growing back-off on the node's clock
//!   ([`protocol::can::transfer::backoff_s`]; kept through NMT resets, cleared by a success).
//!
//! # Joints
//!
//! A node serves every joint unit of its record, in record order, up to [`MAX_UNITS`] (the
//! two-axis modules of thesis §2.6.2): joint `j` of the module has the joint index
//! `first_joint + j` (its command slot; `first_joint` from the discovery assignment) and sends its
//! feedback as address `address + j` ([`protocol::can::discovery`], "Complex modules"; the
//! discovery acknowledgement tells the host the joint count). Each joint takes its limits and drive
//! data from its own unit and is addressed by its index in [`JointIo`]. Drive state, watchdog,
//! brake and fault reactions are the module's: they act on all its joints at once. A module
//! without a joint unit (a link module) sends no feedback and refuses `EnableOperation`.
//!
//! # Cycle (on SYNC `c`, NMT operational)
//!
//! 1. the set-points received during cycle `c − 1` become active; a joint without one keeps its
//!    previous set-point and the cycle counts as missed (every joint needs a valid set-point);
//! 2. every joint is sampled; a failed sample under torque → latched fault + emergency
//!    [`ErrorCode::ENCODER`], a power-stage fault in any state → latched fault + its emergency
//!    (*Drive faults* below); any joint's position/velocity outside its unit's limits while
//!    enabled → quick stop of the whole module + emergency [`ErrorCode::LIMIT`] (info: joint in
//!    bits 24–31, position count in bits 0–23);
//! 3. command watchdog: `W` missed cycles while enabled ([`Config::watchdog_cycles`], default 5,
//!    capped so that `W · cycle_us ≤ 10 ms`) → stop reaction (below) and latched
//!    [`DriveState::Fault`] + emergency [`ErrorCode::COMMAND_TIMEOUT`] (info = missed cycles). The same trips in [`Node::poll`] when no valid command arrived for
//!    `W · cycle_us + cycle_us / 2` (at most 10 ms) of clock time, so a silent bus (no SYNC either)
//!    also stops the joints;
//! 4. the output for the drive state goes to each joint, saturated with its own unit's data at
//!    `min(torque_max, σ_r σ_m · current_max)` (torque mode) or `min(current_max, torque_max /
//!    (σ_r σ_m))` (current mode), σ_m the motor torque constant, σ_r the gear ratio;
//! 5. one feedback frame per joint with the drive state, tagged `c mod 4`, joint 0 first; a joint
//!    whose unit is elastic ([`protocol::Elasticity`]) follows its feedback frame with a
//!    [`protocol::can::cyclic::MotorFeedback`] of the same sample (θ, θ̇ link-referred, the
//!    calibration offset added to θ as to q), or, when its frames go out as CAN FD
//!    ([`Config::fd`] and a controller that sends FD), sends both sides in one 16-byte
//!    [`protocol::can::cyclic::ElasticFeedback`] instead; a quick stop ends when every joint's deceleration is
//!    over (standstill or window).
//!
//! # Drive faults
//!
//! After sampling, every SYNC asks each joint's power stage for a fault ([`JointIo::drive_fault`]:
//! [`crate::DriveFault::OverTemperature`], [`crate::DriveFault::OverCurrent`]). The first joint that reports
//! one latches [`DriveState::Fault`] for the module — in every drive state, so a hot drive cannot
//! be enabled either — runs the stop reaction below if the joints were under torque, and sends an
//! emergency with the cause's code ([`ErrorCode::TEMPERATURE`], [`ErrorCode::OVERCURRENT`]) and the
//! joint index in bits 24–31 of the info. Only [`DriveControl::FaultReset`] leaves the fault; a
//! condition that persists latches it again at the next SYNC (with a new emergency). A joint
//! whose sample fails while the joints are under torque is a fault in the same way
//! ([`ErrorCode::ENCODER`], info: the first failing joint in bits 24–31); that joint skips its
//! deceleration and holds without PD.
//!
//! # Stop reaction: joints hold, never fall
//!
//! Whenever the drive leaves operation enabled — quick stop (host command, limit, NMT stop),
//! command watchdog, bus-off, a fault ([`Node::report_fault`], encoder, drive fault), a reset (NMT reset node
//! or communication, discovery reset), or a host command that disables torque — each joint runs
//! the [`StopReaction`] of its record, whatever drive state follows:
//!
//! 1. *decelerate* (if `stop.decelerate_ms > 0` and the joint's sensor works): output
//!    `τ_ff − damping · q̇`, brake released, until `|q̇| ≤` [`Config::standstill_velocity`] or the
//!    window has passed; `τ_ff` is the joint's last output under operation enabled;
//! 2. *hold*: a braked joint ([`Hold::Brake`]) engages its brake with zero output — for good;
//!    a brake-less joint ([`Hold::Servo`]) outputs `τ_ff + kp · (q_stop − q) − kd · q̇` around the
//!    position `q_stop` where the deceleration ended (feedforward only if its sensor has failed),
//!    saturated, for at most `time_ms`;
//! 3. a brake-less joint's hold then ends: zero output (brake line asserted, no effect without a
//!    brake) and emergency [`ErrorCode::HOLD_EXPIRED`] (info: joint in bits 24–31, position count
//!    in bits 0–23; sent only while the node has an address).
//!
//! Only `EnableOperation` ends a running reaction early (the host takes over). Service mode,
//! calibration and serial writes are refused while a reaction runs. A version-1 record's joints
//! are braked joints without deceleration: brake at once ([`protocol::record`]).

use crate::hal::{Aux, ChainPort, Clock, ControlMode, FdFrame, JointIo, JointSample, MotorSample};
use crate::store::{Aligned, Calibration, Key, Store, StoreError, BUFFER_SLACK};
use crate::{load_record, RecordFault};
use embedded_can::{nb::Can, Frame, Id, StandardId};
use embedded_storage_async::nor_flash::NorFlash;
use protocol::auth::{AuthOp, Nonce, TAG_LEN, UID_LEN};
use protocol::can::cyclic::{
    AuxKind, DriveControl, DriveState, ElasticFeedback, Feedback, DEFLECTION_LSB, SETPOINT_NONE,
};
use protocol::can::discovery::{self, NO_JOINT};
use protocol::can::ids::{self, NodeId};
use protocol::can::nmt::{self, Emergency, ErrorCode, Heartbeat, NmtCs, NmtState, HEARTBEAT_PERIOD_MS};
use protocol::can::transfer::{
    self, service_unlock_allowed, transfer_crc, AbortCode, Request, Response, Segment, ServiceOp, DEFAULT_BLOCK_SIZE,
    SEGMENT_DATA,
};
use protocol::can::Message;
use protocol::heapless::{self, Deque};
use protocol::{Hold, StopReaction, Unit, MAX_RECORD_LEN, MAX_UNITS};

/// Frames taken from the bus per [`Node::poll`].
pub const RX_PER_POLL: usize = 32;
/// Software transmit queue, frames.
pub const TX_QUEUE: usize = 16;
/// Largest payload the node sends, bytes: the 16-byte CAN FD feedback of an elastic joint
/// (`protocol::can::cyclic::ElasticFeedback`); every other frame it sends has at most 8.
const TX_PAYLOAD: usize = protocol::can::cyclic::ELASTIC_FEEDBACK_LEN;
/// Default record buffer: the largest record plus the flash buffer slack.
pub const DEFAULT_BUF: usize = MAX_RECORD_LEN + BUFFER_SLACK;
/// Hard upper bound of the command watchdog, µs (issue 4: "at most 10 ms").
pub const WATCHDOG_MAX_US: u64 = 10_000;

/// Node configuration (not in the record: it is the board's and the integrator's choice).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Nominal SYNC period, µs (default 2000 = 500 Hz).
    pub cycle_us: u32,
    /// Command watchdog W, cycles without a valid command (default 5); capped at
    /// `WATCHDOG_MAX_US / cycle_us` and at least 1 (see [`Config::watchdog`]).
    pub watchdog_cycles: u8,
    /// A joint's deceleration after a stop ends at or below this speed, rad/s (m/s) (default 0.01);
    /// the reaction itself is the record's ([`StopReaction`], module docs "Stop reaction").
    pub standstill_velocity: f32,
    /// Heartbeat period, ms (default [`HEARTBEAT_PERIOD_MS`]).
    pub heartbeat_ms: u32,
    /// Whether set-points and [`JointIo::command`] are torques or currents.
    pub control: ControlMode,
    /// Largest block size the node offers or accepts, 1..=127.
    pub block_size: u8,
    /// Send every frame as CAN FD with bit-rate switch (a CAN FD bus: the 8-byte feedback frames
    /// then take a fraction of a classic frame's time, `protocol::can::timing`, and an elastic
    /// joint sends one 16-byte `ElasticFeedback` instead of its two 8-byte frames). A controller
    /// that cannot send FD ([`FdFrame::new_fd`] gives `None`) sends classic frames, the two-frame
    /// scheme included. Received frames may be classic or FD either way. Default false.
    pub fd: bool,
    /// The MCU's 96-bit unique id (e.g. the STM32 UID registers), the second half of every
    /// service-mode nonce ([`protocol::auth::Nonce`]). Boards without one (QEMU) give a fixed id,
    /// the emulator one derived from the module's serial. Default all zero.
    pub uid: [u8; UID_LEN],
}

impl Default for Config {
    fn default() -> Self {
        Config {
            cycle_us: 2000,
            watchdog_cycles: 5,
            standstill_velocity: 0.01,
            heartbeat_ms: HEARTBEAT_PERIOD_MS,
            control: ControlMode::Torque,
            block_size: DEFAULT_BLOCK_SIZE,
            fd: false,
            uid: [0; UID_LEN],
        }
    }
}

impl Config {
    /// The effective watchdog: `(W cycles, time limit µs)` with `1 ≤ W`, `W · cycle_us ≤ 10 ms`
    /// and time limit `min(W · cycle_us + cycle_us / 2, 10 ms)`.
    pub fn watchdog(&self) -> (u8, u64) {
        let t = self.cycle_us.max(1) as u64;
        let cap = (WATCHDOG_MAX_US / t).clamp(1, 255) as u8;
        let w = self.watchdog_cycles.clamp(1, cap);
        (w, (w as u64 * t + t / 2).min(WATCHDOG_MAX_US))
    }
}

/// What the node knows about the record in its flash.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RecordState {
    /// Decoded and validated.
    Valid,
    /// No record in flash.
    Missing,
    /// The flash could not be read.
    Unreadable,
    /// CRC, decoding or validation failed.
    Bad(RecordFault),
}

/// Joint data the cyclic path needs, taken from one joint unit of the record.
#[derive(Clone, Copy, Debug, PartialEq)]
struct JointData {
    position_min: f32,
    position_max: f32,
    velocity_max: f32,
    torque_max: f32,
    current_max: f32,
    /// Joint torque per ampere of motor current, σ_r σ_m (σ_m is the motor's torque constant,
    /// Tab. 2.2), N·m/A (N/A).
    torque_constant: f32,
    /// σ_r.
    gear_ratio: f32,
    /// The unit is elastic: the joint sends its motor side (a motor-feedback frame, or on CAN FD
    /// the 16-byte elastic feedback).
    elastic: bool,
    /// What the joint does when the module stops it.
    stop: StopReaction<f32>,
}

/// Where one joint is in its stop reaction.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// `τ_ff − damping · q̇` until standstill or the end of the window.
    Decelerate,
    /// Brake engaged, zero output: the end state of a braked joint.
    Braked,
    /// Servo hold around `q` (rad, m) since `since_us`.
    Holding { q: f32, since_us: u64 },
    /// The hold time ran out: zero output.
    Released,
}

/// A running stop reaction (module docs, "Stop reaction").
#[derive(Clone, Copy, Debug)]
struct StopRun {
    /// When the stop began, µs.
    t0_us: u64,
    /// Feedforward of each joint: its last output under operation enabled, N·m (N).
    ff: [f32; MAX_UNITS],
    phase: [Phase; MAX_UNITS],
}

#[derive(Clone, Copy, Debug)]
struct TxFrame {
    id: u16,
    len: u8,
    /// Up to [`TX_PAYLOAD`] bytes: 8, or the 16 of an elastic joint's CAN FD feedback.
    data: [u8; TX_PAYLOAD],
}

#[derive(Clone, Copy, Debug)]
struct Upload {
    /// Index of the first segment of the current block.
    base: usize,
    block_size: u8,
    /// Segments in the block being sent (0 before the start).
    sent: u8,
    /// Next sequence number to queue, 1-based.
    next: u8,
}

/// An outstanding service-mode challenge and the answer parts received so far.
#[derive(Clone, Copy, Debug)]
struct Challenge {
    nonce: Nonce,
    op: AuthOp,
    /// Answer parts received (in order).
    got: u8,
    tag: [u8; TAG_LEN],
}

#[derive(Clone, Copy, Debug)]
struct Download {
    len: usize,
    received: usize,
    block_size: u8,
    last_good: u8,
    done: bool,
}

/// The module node. `N` is the size of each of its two record buffers (the record in RAM and the
/// staging buffer of a download); records up to `N − BUFFER_SLACK` bytes fit.
pub struct Node<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize = DEFAULT_BUF> {
    bus: B,
    store: Store<F>,
    chain: P,
    clock: K,
    joint: J,
    cfg: Config,

    serial: u32,
    type_id: u16,
    revision: u16,
    address: Option<NodeId>,
    first_joint: u8,
    nmt: NmtState,
    drive: DriveState,
    /// The stop reaction, from leaving operation enabled until every joint is braked or released.
    stop: Option<StopRun>,
    /// Each joint's last output under operation enabled, N·m (N) or A per [`Config::control`].
    last_output: [f32; MAX_UNITS],
    /// Bit j: joint j's last sample succeeded.
    sensor_ok: u8,
    service: bool,
    /// The module key from flash, `None` if none was provisioned (service mode then refused).
    module_key: Option<protocol::auth::Key>,
    /// The outstanding challenge (single use).
    challenge: Option<Challenge>,
    /// Consecutive failed answers (cleared by a successful unlock; kept through NMT resets).
    auth_fail_run: u32,
    /// All failed answers since power-up.
    auth_failures: u32,
    /// Challenges are refused before this clock time, µs.
    backoff_until_us: u64,

    record: Aligned<N>,
    record_len: usize,
    record_state: RecordState,
    /// One entry per joint unit of the record, in record order.
    joints: heapless::Vec<JointData, MAX_UNITS>,
    calibration: Calibration,

    stage: Aligned<N>,
    upload: Option<Upload>,
    download: Option<Download>,
    staged: Option<(usize, u32)>,

    pending: [Option<i16>; MAX_UNITS],
    active: [Option<i16>; MAX_UNITS],
    missed: u8,
    last_valid_us: u64,
    last_sample: [JointSample; MAX_UNITS],
    /// Last time the joints were sampled (SYNC or local reaction tick), µs.
    last_tick_us: u64,
    /// Bit j: joint j's output was saturated.
    saturated: u8,

    tx: Deque<TxFrame, TX_QUEUE>,
    next_heartbeat_us: u64,
    overrun_reported: bool,
}

fn register_for(code: ErrorCode) -> u8 {
    match code {
        ErrorCode::NO_ERROR => 0,
        ErrorCode::OVERCURRENT => 0x03,
        ErrorCode::OVERVOLTAGE => 0x05,
        ErrorCode::TEMPERATURE => 0x09,
        c if (c.0 & 0xF000) == 0x8000 => 0x11,
        _ => 0x01,
    }
}

/// Whether a node may act on a frame with 11-bit identifier `id` in some NMT state: its kind is
/// one [`nmt::accepts`] in pre-operational, operational or stopped (NMT, SYNC, command frames,
/// drive control, discovery commands, transfer requests, download segments). [`Node::handle_frame`]
/// drops every other frame (feedback, heartbeats, emergencies, responses, upload segments and
/// discovery replies of other nodes, unknown identifiers) in every state without any effect, so a
/// board may program its CAN controller's acceptance filter with this and such frames need not
/// wake the node. Remote and extended frames are dropped as well.
pub fn accepts_id(id: u16) -> bool {
    ids::classify(id).is_some_and(|k| {
        [NmtState::PreOperational, NmtState::Operational, NmtState::Stopped].iter().any(|&s| nmt::accepts(s, k))
    })
}

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    /// Boots the node: reads serial, calibration and record from `store`, checks the record,
    /// releases every enable-out, switches the power stage off with the brake engaged.
    pub fn new(bus: B, store: Store<F>, chain: P, clock: K, joint: J, cfg: Config) -> Self {
        let mut n = Node {
            bus,
            store,
            chain,
            clock,
            joint,
            cfg,
            serial: 0,
            type_id: 0,
            revision: 0,
            address: None,
            first_joint: NO_JOINT,
            nmt: NmtState::PreOperational,
            drive: DriveState::SwitchOnDisabled,
            stop: None,
            last_output: [0.0; MAX_UNITS],
            sensor_ok: 0,
            service: false,
            module_key: None,
            challenge: None,
            auth_fail_run: 0,
            auth_failures: 0,
            backoff_until_us: 0,
            record: Aligned::zeroed(),
            record_len: 0,
            record_state: RecordState::Missing,
            joints: heapless::Vec::new(),
            calibration: Calibration::default(),
            stage: Aligned::zeroed(),
            upload: None,
            download: None,
            staged: None,
            pending: [None; MAX_UNITS],
            active: [None; MAX_UNITS],
            missed: 0,
            last_valid_us: 0,
            last_sample: [JointSample { position: 0.0, velocity: 0.0, aux: Aux::None, motor: None }; MAX_UNITS],
            last_tick_us: 0,
            saturated: 0,
            tx: Deque::new(),
            next_heartbeat_us: 0,
            overrun_reported: false,
        };
        n.power_on();
        n
    }

    /// Everything a power-up does (also NMT reset node, which keeps a running stop reaction: the
    /// joints are held through the reset).
    fn power_on(&mut self) {
        self.address = None;
        self.first_joint = NO_JOINT;
        self.nmt = NmtState::PreOperational;
        self.drive = DriveState::SwitchOnDisabled;
        self.service = false;
        self.challenge = None;
        self.upload = None;
        self.download = None;
        self.staged = None;
        self.pending = [None; MAX_UNITS];
        self.active = [None; MAX_UNITS];
        self.missed = 0;
        self.tx.clear();
        for c in 0..self.chain.outputs() {
            self.chain.set_enable_out(c, false);
        }
        self.calibration = self.store.calibration(&mut self.stage.0);
        self.load_record_from_flash();
        self.serial = self.store.serial(&mut self.stage.0).unwrap_or(self.serial);
        self.module_key = self.store.module_key(&mut self.stage.0);
        self.write_outputs();
    }

    /// Reads and checks the record in flash; sets record state, identity and joint data.
    fn load_record_from_flash(&mut self) {
        self.joints.clear();
        self.record_len = 0;
        match self.store.read(Key::Record, &mut self.record.0) {
            Ok(Some(r)) => {
                let len = r.len();
                self.record.0.copy_within(r, 0);
                self.record_len = len;
                self.check_record();
            }
            Ok(None) => self.record_state = RecordState::Missing,
            Err(_) => self.record_state = RecordState::Unreadable,
        }
    }

    fn check_record(&mut self) {
        match load_record(&self.record.0[..self.record_len]) {
            Ok(rec) => {
                self.record_state = RecordState::Valid;
                self.serial = rec.identity.serial;
                self.type_id = rec.identity.type_id;
                self.revision = rec.identity.revision;
                self.joints = rec
                    .units
                    .iter()
                    .filter_map(|u| match u {
                        Unit::Joint { unit, limits, stop, elastic, .. } => Some(JointData {
                            position_min: limits.position_min,
                            position_max: limits.position_max,
                            velocity_max: limits.velocity_max,
                            torque_max: limits.torque_max,
                            current_max: limits.current_max,
                            torque_constant: unit.drive.torque_constant * unit.drive.gear_ratio,
                            gear_ratio: unit.drive.gear_ratio,
                            elastic: elastic.is_some(),
                            stop: *stop,
                        }),
                        Unit::Link { .. } => None,
                    })
                    .collect();
            }
            Err(f) => self.record_state = RecordState::Bad(f),
        }
    }

    // ------------------------------------------------------------------------------------------
    // Accessors
    // ------------------------------------------------------------------------------------------

    /// Assigned address, `None` before discovery.
    pub fn address(&self) -> Option<NodeId> {
        self.address
    }
    /// Serial number (factory key in flash, else the record's).
    pub fn serial(&self) -> u32 {
        self.serial
    }
    /// NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }
    /// Drive state.
    pub fn drive_state(&self) -> DriveState {
        self.drive
    }
    /// Whether service mode is unlocked.
    pub fn service_mode(&self) -> bool {
        self.service
    }
    /// Failed service-mode answers (wrong tag, answer without a challenge) since power-up.
    pub fn auth_failures(&self) -> u32 {
        self.auth_failures
    }
    /// Clock time until which challenges are refused (back-off), µs; 0 or past if none.
    pub fn backoff_until_us(&self) -> u64 {
        self.backoff_until_us
    }
    /// Whether a module key is provisioned.
    pub fn has_module_key(&self) -> bool {
        self.module_key.is_some()
    }
    /// State of the record in flash.
    pub fn record_state(&self) -> RecordState {
        self.record_state
    }
    /// The record bytes as last read from flash.
    pub fn record_bytes(&self) -> &[u8] {
        &self.record.0[..self.record_len]
    }
    /// Number of joints the node serves (its record's joint units; 0 without a valid record).
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }
    /// Cycles without a valid command while enabled.
    pub fn missed_cycles(&self) -> u8 {
        self.missed
    }
    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    /// Whether a stop reaction runs (some joint decelerates or is servo-held; module docs "Stop
    /// reaction").
    pub fn stop_reaction_running(&self) -> bool {
        self.stop.is_some()
    }
    /// Operation enabled, or a stop reaction still drives a joint.
    fn under_torque(&self) -> bool {
        self.drive.torque_enabled() || self.stop.is_some()
    }
    /// The joints (tests and boards inspect fakes).
    pub fn joint_mut(&mut self) -> &mut J {
        &mut self.joint
    }
    /// The bus.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }
    /// The chain port.
    pub fn chain_mut(&mut self) -> &mut P {
        &mut self.chain
    }
    /// The clock.
    pub fn clock_mut(&mut self) -> &mut K {
        &mut self.clock
    }
    /// The store (factory programming of serial and calibration).
    pub fn store_mut(&mut self) -> &mut Store<F> {
        &mut self.store
    }
    // ------------------------------------------------------------------------------------------
    // Main loop
    // ------------------------------------------------------------------------------------------

    /// One pass of the main loop: takes received frames, runs the timers (heartbeat, time-based
    /// command watchdog), moves upload segments and queued frames to the bus. Call it often
    /// (at least a few times per cycle).
    pub fn poll(&mut self) {
        for _ in 0..RX_PER_POLL {
            match self.bus.receive() {
                Ok(frame) => {
                    if let (Id::Standard(id), false) = (frame.id(), frame.is_remote_frame()) {
                        // Classic (≤ 8) or FD (≤ 64) payload, e.g. the FD command frame.
                        let mut data = [0u8; protocol::can::MAX_PAYLOAD];
                        let len = frame.data().len().min(data.len());
                        data[..len].copy_from_slice(&frame.data()[..len]);
                        self.handle_frame(id.as_raw(), &data[..len]);
                    }
                }
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(e)) => {
                    if embedded_can::Error::kind(&e) == embedded_can::ErrorKind::Overrun && !self.overrun_reported {
                        self.overrun_reported = true;
                        self.emergency(ErrorCode::CAN_OVERRUN, 0);
                    }
                    break;
                }
            }
        }
        self.timers();
        self.pump_upload();
        self.flush_tx();
    }

    /// The earliest clock time, µs, at which [`Node::poll`] may do anything *without a newly
    /// received frame or receive error*; `None` if it never would. A board (or the emulator) may
    /// skip `poll` while the CAN receive side is empty (no frame, no overrun) and the clock reads
    /// less than this.
    ///
    /// **Invariant** (conservative): if `next_deadline_us()` is `None` or `Some(t)` with
    /// `now < t`, a `poll` at clock time `now` with nothing to receive calls nothing on the joints,
    /// the chain port or the store, hands no frame to `transmit` and leaves every node state
    /// unchanged — skipping it changes nothing. `Some(0)` (or any past time) means "poll now":
    /// the transmit queue holds frames or an upload block has segments left to queue. The
    /// deadlines are those of [`Node::poll`]'s timers: the next heartbeat (addressed node), the
    /// time-based command watchdog (operation enabled: trips when more than the watchdog limit has
    /// passed since the last complete command set) and the tick of a running stop reaction (once
    /// per cycle period, and at the end of each joint's deceleration window or hold time).
    /// The value changes only in `poll`, `handle_frame`, `bus_off` and the setters: read it again
    /// after calling any of them.
    pub fn next_deadline_us(&self) -> Option<u64> {
        if self.transmit_queued() {
            return Some(0);
        }
        self.timer_deadline_us()
    }

    /// Whether frames wait in the software transmit queue. `poll` hands the head to `transmit`
    /// and stops at the first `WouldBlock` with the head back in place (a displaced frame becomes
    /// the new head): so while the controller's mailboxes stay as they were after a `poll` that
    /// left frames queued with every mailbox full (and the controller on the bus), another `poll`
    /// would get `WouldBlock` again and change nothing on the transmit side.
    pub fn transmit_queued(&self) -> bool {
        !self.tx.is_empty()
    }

    /// [`Node::next_deadline_us`] without the frames already queued ([`Node::transmit_queued`]):
    /// `Some(0)` while an upload block has segments left to queue, else the earliest timer.
    pub fn timer_deadline_us(&self) -> Option<u64> {
        if let (Some(_), Some(u)) = (self.address, self.upload) {
            if u.next <= u.sent {
                return Some(0);
            }
        }
        let mut next: Option<u64> = None;
        let mut at = |t: u64| next = Some(next.map_or(t, |n| n.min(t)));
        if self.address.is_some() {
            at(self.next_heartbeat_us);
        }
        if self.drive == DriveState::OperationEnabled {
            let (_, limit_us) = self.cfg.watchdog();
            // `now − last_valid > limit` ⇔ `now ≥ last_valid + limit + 1`.
            at(self.last_valid_us.saturating_add(limit_us).saturating_add(1));
        }
        if let Some(t) = self.stop_deadline_us() {
            at(t);
        }
        next
    }

    /// Next tick of a running stop reaction: a cycle period after the last sample, or earlier the
    /// end of a deceleration window or of a hold.
    fn stop_deadline_us(&self) -> Option<u64> {
        if self.stop.is_none() && self.drive != DriveState::QuickStopActive {
            return None;
        }
        let mut t = self.last_tick_us.saturating_add(self.cfg.cycle_us as u64);
        if let Some(run) = &self.stop {
            for (j, d) in self.joints.iter().enumerate() {
                let end = match run.phase[j] {
                    Phase::Decelerate => run.t0_us.saturating_add(d.stop.decelerate_ms as u64 * 1000),
                    Phase::Holding { since_us, .. } => match d.stop.hold {
                        Hold::Servo { time_ms, .. } => since_us.saturating_add(time_ms as u64 * 1000),
                        Hold::Brake => continue,
                    },
                    _ => continue,
                };
                t = t.min(end);
            }
        }
        Some(t)
    }

    /// Whether a [`Node::poll`] at clock time `now_us` with nothing received would do nothing
    /// (see [`Node::next_deadline_us`]).
    pub fn is_idle(&self, now_us: u64) -> bool {
        self.next_deadline_us().is_none_or(|t| now_us < t)
    }

    /// The board reports a fault it detected with the drives still able to act (over-temperature,
    /// over-voltage, a supervisor, …): latched [`DriveState::Fault`] and emergency `code` with
    /// `info`; under torque the stop reaction runs (module docs). A power stage that can no longer
    /// act must be switched off by the board itself; its brakes then hold.
    pub fn report_fault(&mut self, code: ErrorCode, info: u32) {
        self.fault(code, info);
    }

    /// The board's CAN driver reports bus-off. Under torque this is a fault (reaction, latched);
    /// the emergency [`ErrorCode::BUS_OFF_RECOVERED`] is queued and goes out once the controller is
    /// back on the bus. Torque is never re-enabled by the node. The node also releases every
    /// enable-out: it can no longer take part in discovery, and its successor must not be
    /// mistaken for it (with the line released, discovery reports this module as silent).
    pub fn bus_off(&mut self) {
        self.fault(ErrorCode::BUS_OFF_RECOVERED, 0);
        for c in 0..self.chain.outputs() {
            self.chain.set_enable_out(c, false);
        }
    }

    fn timers(&mut self) {
        let now = self.clock.now_us();
        if self.address.is_some() && now >= self.next_heartbeat_us {
            self.heartbeat(self.nmt);
            self.next_heartbeat_us = now + self.cfg.heartbeat_ms as u64 * 1000;
        }
        let (_, limit_us) = self.cfg.watchdog();
        if self.drive == DriveState::OperationEnabled && now.saturating_sub(self.last_valid_us) > limit_us {
            let missed = self.missed.max(1) as u32;
            self.fault(ErrorCode::COMMAND_TIMEOUT, missed);
        }
        // Without SYNCs (silent bus, NMT not operational) a running stop reaction keeps itself
        // going: sample and update the output once per cycle period and at each phase end, so the
        // damping and hold torques follow the joint and phases end on time.
        if self.stop_deadline_us().is_some_and(|t| now >= t) {
            self.last_tick_us = now;
            self.sample_joints();
            self.advance_stop(now);
            self.write_outputs();
        }
    }

    /// Handles one received frame with 11-bit identifier `id` (classic or FD payload). Frames that
    /// do not parse, are not for this node, or are not accepted in the NMT state are dropped.
    pub fn handle_frame(&mut self, id: u16, data: &[u8]) {
        let Ok(msg) = Message::parse(id, data) else { return };
        let Some(kind) = ids::classify(id) else { return };
        if !nmt::accepts(self.nmt, kind) {
            return;
        }
        let addr = self.address;
        let me = move |n: NodeId| Some(n) == addr;
        match msg {
            Message::Nmt(cmd) if cmd.node.is_none_or(me) => self.on_nmt(cmd.cs),
            Message::Sync(s) => self.on_sync(s.counter),
            Message::ClassicCommand(c) if self.first_joint != NO_JOINT => {
                for j in 0..self.joints.len() {
                    let g = self.first_joint as usize + j;
                    if g / 4 == c.frame as usize {
                        if let Some(&v) = c.setpoints.get(g % 4) {
                            self.on_setpoint(j, v);
                        }
                    }
                }
            }
            Message::FdCommand(c) if self.first_joint != NO_JOINT => {
                for j in 0..self.joints.len() {
                    if let Some(&v) = c.setpoints.get(self.first_joint as usize + j) {
                        self.on_setpoint(j, v);
                    }
                }
            }
            Message::DriveControl(target, ctl) if target.is_none_or(me) => self.on_drive_control(ctl),
            Message::DiscoveryCommand(c) => self.on_discovery(c),
            Message::Request(n, r) if me(n) => self.on_request(r),
            Message::DownloadSegment(n, s) if me(n) => self.on_download_segment(&s),
            _ => {}
        }
    }

    // ------------------------------------------------------------------------------------------
    // NMT, drive control, discovery
    // ------------------------------------------------------------------------------------------

    fn on_nmt(&mut self, cs: NmtCs) {
        match cs {
            NmtCs::ResetNode => {
                // As a power cycle: forget the address, reload the record; torque stays off (a
                // running stop reaction goes on: the joints are held through the reset).
                self.begin_stop();
                self.power_on();
            }
            NmtCs::ResetCommunication => {
                self.stop_motion();
                self.lock_service();
                self.upload = None;
                self.nmt = NmtState::PreOperational;
                self.heartbeat(NmtState::BootUp);
            }
            NmtCs::Start => {
                self.lock_service();
                self.pending = [None; MAX_UNITS];
                self.missed = 0;
                self.nmt = self.nmt.apply(cs);
            }
            NmtCs::Stop | NmtCs::EnterPreOperational => {
                if self.nmt == NmtState::Operational {
                    self.quick_stop_if_moving();
                }
                self.nmt = self.nmt.apply(cs);
            }
        }
    }

    fn on_drive_control(&mut self, ctl: DriveControl) {
        let Some(next) = self.drive.apply(ctl) else { return };
        if next == DriveState::OperationEnabled && self.drive != DriveState::OperationEnabled {
            if self.record_state != RecordState::Valid {
                self.emergency(ErrorCode::RECORD_INVALID, self.record_info());
                return;
            }
            if self.nmt != NmtState::Operational || self.joints.is_empty() || self.service {
                return;
            }
            self.pending = [None; MAX_UNITS];
            self.active = [None; MAX_UNITS];
            self.missed = 0;
            self.last_valid_us = self.clock.now_us();
        }
        let was_fault = self.drive == DriveState::Fault;
        if next == DriveState::OperationEnabled {
            // The host takes over from a running stop reaction.
            self.stop = None;
        } else {
            self.begin_stop();
        }
        self.drive = next;
        if was_fault {
            self.emergency(ErrorCode::NO_ERROR, 0);
        }
        self.write_outputs();
    }

    // ------------------------------------------------------------------------------------------
    // Cyclic path
    // ------------------------------------------------------------------------------------------

    /// Latches a fault (stop reaction if the joints were under torque) and reports it.
    fn fault(&mut self, code: ErrorCode, info: u32) {
        self.begin_stop();
        self.drive = self.drive.on_fault();
        self.emergency(code, info);
        self.write_outputs();
    }

    // ------------------------------------------------------------------------------------------
    // Record transfer and service mode
    // ------------------------------------------------------------------------------------------

    /// Records up to this many bytes fit the buffers.
    pub const fn record_capacity() -> usize {
        N.saturating_sub(BUFFER_SLACK)
    }

    // ------------------------------------------------------------------------------------------
    // Transmit
    // ------------------------------------------------------------------------------------------

    fn heartbeat(&mut self, state: NmtState) {
        if let Some(a) = self.address {
            let hb = Heartbeat {
                state,
                service_mode: self.service,
                record_valid: self.record_state == RecordState::Valid,
                drive: self.drive,
            };
            self.send(&Message::Heartbeat(a, hb), false);
        }
    }

    fn emergency(&mut self, code: ErrorCode, info: u32) {
        if let Some(a) = self.address {
            let e = Emergency { code, register: register_for(code), drive: self.drive, info };
            self.send(&Message::Emergency(a, e), true);
        }
    }

    /// Queues `msg`; `urgent` frames (feedback, emergency) go to the head of the queue. A full
    /// queue drops the new management frame, or the oldest tail frame for an urgent one.
    fn send(&mut self, msg: &Message, urgent: bool) {
        let mut buf = [0u8; protocol::can::MAX_PAYLOAD];
        let Ok((id, len)) = msg.emit(&mut buf) else { return };
        if len > TX_PAYLOAD {
            return;
        }
        let mut data = [0u8; TX_PAYLOAD];
        data[..len].copy_from_slice(&buf[..len]);
        let f = TxFrame { id, len: len as u8, data };
        if urgent {
            if self.tx.is_full() {
                self.tx.pop_back();
            }
            let _ = self.tx.push_front(f);
        } else {
            let _ = self.tx.push_back(f);
        }
    }

    fn flush_tx(&mut self) {
        while let Some(f) = self.tx.pop_front() {
            let Some(sid) = StandardId::new(f.id) else { continue };
            let data = &f.data[..f.len as usize];
            let fd = if self.cfg.fd { B::Frame::new_fd(sid, data) } else { None };
            let Some(frame) = fd.or_else(|| B::Frame::new(sid, data)) else { continue };
            match self.bus.transmit(&frame) {
                Ok(None) => {}
                Ok(Some(displaced)) => {
                    if let Some(back) = to_tx(&displaced) {
                        let _ = self.tx.push_front(back);
                    }
                    break;
                }
                Err(nb::Error::WouldBlock) => {
                    let _ = self.tx.push_front(f);
                    break;
                }
                Err(nb::Error::Other(_)) => break,
            }
            // Keep the upload streaming behind the frames just sent.
            if self.tx.len() < TX_QUEUE / 2 {
                self.pump_upload();
            }
        }
    }
}

fn to_tx<Fr: Frame>(f: &Fr) -> Option<TxFrame> {
    let Id::Standard(id) = f.id() else { return None };
    let len = f.data().len().min(TX_PAYLOAD);
    let mut data = [0u8; TX_PAYLOAD];
    data[..len].copy_from_slice(&f.data()[..len]);
    Some(TxFrame { id: id.as_raw(), len: len as u8, data })
}

mod chain;
mod counts;
mod cyclic;
mod provision;
mod service;
mod stop;

pub use counts::{motor_velocity_counts, position_counts, velocity_counts};
use counts::{q15, to_q15};
#[cfg(test)]
mod tests;
