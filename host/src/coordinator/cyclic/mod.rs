//! The coordinator's cyclic exchange with the discovered modules (protocol `can::cyclic`,
//! `can::nmt`): enabling the drives, one SYNC → feedback → command round per control period, the
//! safe stop, and the supervision that notices a module going away or a new one appearing.
//!
//! # One cycle (period T)
//!
//! 1. [`Cyclic::sync`] at the cycle start t_k: SYNC with counter `c`. Every module samples its
//!    joints at the SYNC, answers one feedback frame per joint tagged `c mod 4`, and switches to
//!    the set-points of cycle `c − 1`.
//! 2. [`Cyclic::collect`] receives until every joint's feedback of cycle `c` is in or the
//!    deadline `t_k + deadline_us` passes (a **deadline miss**). A joint without fresh feedback keeps
//!    its last velocity and its position is extrapolated by `q̇·T` (a **lost feedback frame**).
//!    The SYNC of cycle k is due at t₀ + k·T on a fixed grid ([`crate::coordinator::grid`]):
//!    lateness never accumulates, an overrun is counted and skips to the next grid point.
//! 3. The controller computes τ from that feedback; [`Cyclic::command`] sends the set-points of
//!    cycle `c` (Q15 of each joint's `torque_max`: four joints per classic frame, or all in one FD
//!    frame); the drives apply them from SYNC `c + 1`, so actuation lags sampling by one period.
//!
//! Positions arrive as 24-bit counts of 2⁻²⁰ rad (±8 rad, wrapping) and are unwrapped here.
//!
//! # Elastic joints
//!
//! A joint whose record carries `protocol::Elasticity` also sends its motor side θ, θ̇,
//! link-referred, of the same sample: on classic CAN in a second frame per cycle
//! (`MotorFeedback`, `0x280 + n`), on CAN FD together with its feedback in one 16-byte frame
//! (`ElasticFeedback`, `0x1C0 + n`); both forms are decoded, whichever a module sends.
//! [`Cyclic::readings`] gives per joint `q, q̇, θ, θ̇` and which joints are elastic; a rigid joint
//! has `θ = q`, `θ̇ = q̇`. The motor side counts like a feedback frame: the cycle is complete only
//! when every elastic joint's motor side is in as well; one missing at the deadline is a deadline
//! miss and a lost feedback frame ([`CycleStats::feedback_lost`], of which
//! [`CycleStats::motor_feedback_lost`]; a lost 16-byte frame is one lost frame, and one lost motor
//! side), and θ is extrapolated by `θ̇·T` as q is. θ is unwrapped like q, starting from the branch
//! nearest the joint's q (the deflection is far below 8 rad).
//!
//! # Supervision ([`Event`])
//!
//! * A module whose joints send no feedback at all (late feedback counts) for
//!   [`CyclicOptions::lost_after`] cycles in a row,
//!   or from which nothing at all (heartbeat every 100 ms, feedback) is heard for [`CyclicOptions::heartbeat_timeout_us`],
//!   is [`Event::Lost`] (unplugged, powered off, or bus-off: a bus-off node is silent).
//! * Every [`CyclicOptions::probe_us`] (20 ms) a discovery [`Command::Query`] is broadcast:
//!   operational modules ignore it (`nmt::accepts`), but an unaddressed module whose enable-in is
//!   asserted — one plugged in behind the last module, whose enable-out discovery left on — answers
//!   (`Identify`): [`Event::Appeared`]. (A module plugged behind a connector other than the last
//!   one discovery enabled stays unnoticed until the next rediscovery.)
//!   A boot-up heartbeat of a known address is [`Event::Rebooted`].
//! * Emergencies are passed on as [`Event::Emergency`]; a drive that leaves operation enabled
//!   between [`Cyclic::enable`] and [`Cyclic::safe_stop`] (its module quick-stopped it: limit,
//!   watchdog, fault) is [`Event::DriveDisabled`].
//!
//! The per-cycle calls allocate nothing (events go to a fixed-capacity queue; `host/tests/no_alloc.rs`).

use crate::coordinator::bus::{BusError, CanBus, Frame};
use crate::coordinator::discovery::Discovery;
use crate::coordinator::grid::Grid;
use crate::model::MAX_DOF;
use protocol::can::cyclic::{
    setpoint_from_fraction, ClassicCommand, DriveControl, DriveState, FdCommand, Feedback, MotorFeedback, Sync,
    JOINTS_PER_CLASSIC_COMMAND, MOTOR_VELOCITY_LSB, POSITION_LSB, VELOCITY_LSB,
};
use protocol::can::discovery::{Command, Reply};
use protocol::can::ids::NodeId;
use protocol::can::nmt::{ErrorCode, NmtCommand, NmtCs, NmtState, HEARTBEAT_PERIOD_MS};
use protocol::can::Message;

mod events;
pub use events::{error_name, is_drive_fault, Event, LATE_CYCLES_LIMIT};

#[cfg(test)]
mod tests;

/// Most modules the coordinator supervises (the address range).
pub const MAX_MODULES: usize = 32;

/// [`Cyclic::enable`] repeats a lagging module's missing enable step after this long, µs.
const ENABLE_RETRY_US: u64 = 20_000;

/// Options of the cyclic exchange.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CyclicOptions {
    /// Control period T, µs.
    pub period_us: u64,
    /// Feedback deadline after the SYNC, µs (< period).
    pub deadline_us: u64,
    /// Commands in one CAN FD frame (else classic frames of four joints).
    pub fd: bool,
    /// Cycles in a row without any feedback of a module before it counts as lost.
    pub lost_after: u32,
    /// Heartbeat consumer time, µs (default 3.5 heartbeat periods: three heartbeats lost in a row,
    /// 1.25·10⁻⁴ per heartbeat at 5 % frame loss, where 2.5 periods — two lost — made a joint-less
    /// module "lost" every 40 s). Any frame of the module counts as a sign of life, not only its
    /// heartbeat: a joint module is judged by its feedback ([`CyclicOptions::lost_after`]).
    pub heartbeat_timeout_us: u64,
    /// Period of the probe for modules plugged in behind the chain, µs (0 = never).
    pub probe_us: u64,
    /// Receive poll step while waiting, µs.
    pub poll_us: u64,
}

/// Cycles in a row without any frame of a module after which it counts as lost
/// ([`CyclicOptions::lost_after`]): one less than the modules' default command watchdog
/// (firmware `Config::watchdog_cycles`, 5), so that the safe stop of the rest of the arm is out
/// within 5 periods of a module's disappearance. At 5 % random frame loss a one-joint module's
/// frames are all lost 4 cycles in a row with probability 0.05⁴ = 6.3·10⁻⁶ per cycle: a 7-joint
/// arm re-assembles for nothing about once in 23 s at 1 kHz, where 3 cycles (1.25·10⁻⁴) made it
/// do so every 1.1 s.
pub const LOST_AFTER_CYCLES: u32 = 4;

/// Part of every period kept free after the feedback deadline for the controller's computation
/// and the host's scheduling latency, besides the command frames' bus time: at least this many
/// µs, and at least a fifth of the period ([`CyclicOptions::with_deadline_for`]).
pub const COMPUTE_RESERVE_US: u64 = 200;

impl CyclicOptions {
    /// Options for `rate_hz`: deadline at 60 % of the period (before the chain is known; see
    /// [`CyclicOptions::with_deadline_for`]), modules lost after [`LOST_AFTER_CYCLES`] silent
    /// cycles.
    pub fn for_rate(rate_hz: f64, fd: bool) -> Self {
        let period_us = (1e6 / rate_hz).round().max(100.0) as u64;
        CyclicOptions {
            period_us,
            deadline_us: period_us * 6 / 10,
            fd,
            lost_after: LOST_AFTER_CYCLES,
            heartbeat_timeout_us: HEARTBEAT_PERIOD_MS as u64 * 3500,
            probe_us: 20_000,
            poll_us: 100.min(period_us / 4).max(10),
        }
    }

    /// The feedback deadline placed for a chain of `joints` joints: as late as the period allows
    /// while the command frames of `joints` joints (their worst-case bus time,
    /// [`protocol::can::timing::command_time_us`], at 1 Mbit/s classic or 1 / 5 Mbit/s FD) and the
    /// [`COMPUTE_RESERVE_US`] (or a fifth of the period, if longer) still fit before the next
    /// SYNC; never earlier than 60 % of the period. Later feedback costs nothing — the drives
    /// apply the set-points at the next SYNC either way — so a later deadline only tolerates more
    /// latency. 1 kHz, FD, 6 joints: 735 µs; classic CAN, 6 joints: 600 µs (60 %).
    pub fn with_deadline_for(mut self, joints: usize) -> Self {
        use protocol::can::timing::{command_time_us, Bus};
        let bus =
            if self.fd { Bus::Fd { nominal: 1_000_000, data: 5_000_000 } } else { Bus::Classic { bitrate: 1_000_000 } };
        let floor = self.period_us * 6 / 10;
        let Ok(cmd_us) = command_time_us(joints.max(1), bus) else {
            return self;
        };
        let reserve = cmd_us.ceil() as u64 + COMPUTE_RESERVE_US.max(self.period_us / 5);
        self.deadline_us = self.period_us.saturating_sub(reserve).max(floor);
        self
    }
}

/// Counters of the exchange.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleStats {
    /// SYNCs sent.
    pub cycles: u64,
    /// Cycles whose feedback was not complete at the deadline.
    pub deadline_misses: u64,
    /// Feedback frames expected but not received by the deadline: per joint its feedback frame,
    /// per elastic joint on classic CAN also its motor-feedback frame (on CAN FD its one 16-byte
    /// frame carries both sides and counts once).
    pub feedback_lost: u64,
    /// Of `feedback_lost`, the frames that carry an elastic joint's motor side (the motor-feedback
    /// frame, or on CAN FD the 16-byte elastic feedback): the cycles in which a θ was extrapolated.
    pub motor_feedback_lost: u64,
    /// Feedback frames (motor feedback and elastic feedback included) of an earlier cycle
    /// received late (ignored).
    pub feedback_late: u64,
    /// Frames that did not parse as protocol messages.
    pub unparsable: u64,
    /// Events dropped because the event queue was full.
    pub events_dropped: u64,
}

#[derive(Clone, Copy, Debug)]
struct JointSlot {
    node: NodeId,
    module: usize,
    torque_max: f64,
    /// The record is elastic: the motor side is expected every cycle.
    elastic: bool,
    /// An elastic joint sends its motor side in its 16-byte CAN FD feedback frame (initially the
    /// bus's mode, [`CyclicOptions::fd`]; then the form the joint last sent).
    combined: bool,
    /// Unwrapped position, counts.
    counts: i64,
    last_raw: i32,
    seen: bool,
    /// Unwrapped motor position, counts (elastic joints).
    motor_counts: i64,
    motor_last_raw: i32,
    motor_seen: bool,
}

/// The 24-bit step from `from` to `to` (raw position counts) that is shortest modulo 2²⁴.
fn wrap24(to: i32, from: i32) -> i64 {
    let d = (to as i64 - from as i64).rem_euclid(1 << 24);
    if d >= 1 << 23 {
        d - (1 << 24)
    } else {
        d
    }
}

/// One cycle's measurement of every joint ([`Cyclic::readings`]), indexed by joint: what the run
/// loop hands the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readings<'a> {
    /// Link positions q, rad (m), unwrapped; extrapolated by `q̇·T` where the feedback was lost.
    pub q: &'a [f64],
    /// Link velocities q̇, rad/s (m/s).
    pub qd: &'a [f64],
    /// Motor positions θ, link-referred (motor angle / σ_r), rad (m): the motor frame's for an
    /// elastic joint (extrapolated by `θ̇·T` where it was lost), `q` for a rigid one.
    pub theta: &'a [f64],
    /// Motor velocities θ̇, link-referred, rad/s (m/s); `q̇` for a rigid joint.
    pub theta_d: &'a [f64],
    /// Whether each joint is elastic (its record carries `protocol::Elasticity`).
    pub elastic: &'a [bool],
}

#[derive(Clone, Copy, Debug)]
struct ModuleSlot {
    first_node: u8,
    nodes: u8,
    joints: u8,
    serial: u32,
    /// Cycles in a row without feedback of any of its joints.
    silent: u32,
    last_heartbeat_us: u64,
    lost: bool,
}

/// Why the cyclic exchange could not proceed.
#[derive(Debug, thiserror::Error)]
pub enum CyclicError {
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("model has {model} joints, discovery found {found}")]
    Dof { model: usize, found: usize },
    #[error("more than {MAX_DOF} joints")]
    TooManyJoints,
    #[error("joint {joint} (module {}): drive did not reach operation enabled within {timeout_ms} ms (state {state:?}){why}", .module + 1)]
    EnableFailed { joint: usize, module: usize, state: Option<DriveState>, timeout_ms: u64, why: String },
    #[error("the feedback of all {joints} joints never arrived within the {deadline_us} µs deadline in {cycles} cycles (last cycle: {missing} frame(s) missing): the bus cannot carry this rate — see `modrob bus-budget`, use CAN FD or a lower --rate")]
    FeedbackIncomplete { joints: usize, deadline_us: u64, cycles: u64, missing: usize },
}

/// The cyclic exchange with one discovered chain (see the module doc).
pub struct Cyclic {
    opt: CyclicOptions,
    joints: heapless::Vec<JointSlot, MAX_DOF>,
    modules: heapless::Vec<ModuleSlot, MAX_MODULES>,
    counter: u8,
    cycle_start_us: u64,
    /// The cycles' time grid: absolute deadlines, overruns, jitter.
    grid: Grid,
    /// Measured time since the previous SYNC, s.
    dt: f64,
    next_probe_us: u64,
    q: [f64; MAX_DOF],
    qd: [f64; MAX_DOF],
    theta: [f64; MAX_DOF],
    theta_d: [f64; MAX_DOF],
    elastic: [bool; MAX_DOF],
    fresh: [bool; MAX_DOF],
    /// Per joint, consecutive finished cycles whose feedback (motor frame included) missed the
    /// deadline.
    stale: [u32; MAX_DOF],
    /// The motor frame of this cycle is in (always `true` for rigid joints).
    motor_fresh: [bool; MAX_DOF],
    /// Some feedback of the module (of this cycle, or a late one of an earlier cycle) arrived since
    /// the last cycle was finished: it is alive even when it misses deadlines.
    heard: [bool; MAX_MODULES],
    drive: [Option<DriveState>; MAX_DOF],
    events: heapless::Deque<Event, 32>,
    stats: CycleStats,
    /// Between a successful [`Cyclic::enable`] and [`Cyclic::safe_stop`]: a drive leaving
    /// operation enabled is an [`Event::DriveDisabled`].
    supervise_drives: bool,
}

impl Cyclic {
    /// The exchange with the modules of `d`; `torque_max[i]` is joint i's set-point full scale
    /// (N·m, from its record's limits). Joint i is elastic if its link of the synthesized model is
    /// (`LinkDynamics::elastic`, from the record).
    pub fn new(d: &Discovery, torque_max: &[f64], opt: CyclicOptions) -> Result<Self, CyclicError> {
        let mut joints = heapless::Vec::new();
        let mut modules = heapless::Vec::new();
        for (k, m) in d.modules.iter().enumerate() {
            let _ = modules.push(ModuleSlot {
                first_node: m.address.get(),
                nodes: m.joints.max(1),
                joints: m.joints,
                serial: m.serial,
                silent: 0,
                last_heartbeat_us: 0,
                lost: false,
            });
            for j in 0..m.joints {
                let node = NodeId::new(m.address.get() + j).ok_or(CyclicError::TooManyJoints)?;
                let i = joints.len();
                let tm = *torque_max.get(i).ok_or(CyclicError::Dof { model: torque_max.len(), found: d.dof() })?;
                let elastic = d.synthesis.model.links.get(i).is_some_and(|l| l.elastic.is_some());
                joints
                    .push(JointSlot {
                        node,
                        module: k,
                        torque_max: tm,
                        elastic,
                        combined: elastic && opt.fd,
                        counts: 0,
                        last_raw: 0,
                        seen: false,
                        motor_counts: 0,
                        motor_last_raw: 0,
                        motor_seen: false,
                    })
                    .map_err(|_| CyclicError::TooManyJoints)?;
            }
        }
        if joints.len() != torque_max.len() {
            return Err(CyclicError::Dof { model: torque_max.len(), found: joints.len() });
        }
        let mut elastic = [false; MAX_DOF];
        for (e, s) in elastic.iter_mut().zip(joints.iter()) {
            *e = s.elastic;
        }
        Ok(Cyclic {
            opt,
            joints,
            modules,
            counter: 0,
            cycle_start_us: 0,
            grid: Grid::new(opt.period_us),
            dt: opt.period_us as f64 * 1e-6,
            next_probe_us: 0,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            theta: [0.0; MAX_DOF],
            theta_d: [0.0; MAX_DOF],
            elastic,
            fresh: [false; MAX_DOF],
            motor_fresh: [false; MAX_DOF],
            stale: [0; MAX_DOF],
            heard: [false; MAX_MODULES],
            drive: [None; MAX_DOF],
            events: heapless::Deque::new(),
            stats: CycleStats::default(),
            supervise_drives: false,
        })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }
    /// The options.
    pub fn options(&self) -> &CyclicOptions {
        &self.opt
    }
    /// Measured positions of the last cycle (rad or m), unwrapped; extrapolated where lost.
    pub fn q(&self) -> &[f64] {
        &self.q[..self.joints.len()]
    }
    /// Measured velocities of the last cycle.
    pub fn qd(&self) -> &[f64] {
        &self.qd[..self.joints.len()]
    }
    /// Measured motor positions θ of the last cycle, link-referred (rad or m), unwrapped; `q` for
    /// rigid joints, extrapolated where an elastic joint's motor frame was lost.
    pub fn theta(&self) -> &[f64] {
        &self.theta[..self.joints.len()]
    }
    /// Measured motor velocities θ̇ of the last cycle, link-referred; `q̇` for rigid joints.
    pub fn theta_d(&self) -> &[f64] {
        &self.theta_d[..self.joints.len()]
    }
    /// Whether each joint is elastic (sends a motor-feedback frame).
    pub fn elastic(&self) -> &[bool] {
        &self.elastic[..self.joints.len()]
    }
    /// The last cycle's measurements of every joint: q, q̇, θ, θ̇ and which joints are elastic.
    pub fn readings(&self) -> Readings<'_> {
        Readings { q: self.q(), qd: self.qd(), theta: self.theta(), theta_d: self.theta_d(), elastic: self.elastic() }
    }
    /// Last reported drive state of joint i.
    pub fn drive_state(&self, i: usize) -> Option<DriveState> {
        self.drive.get(i).copied().flatten()
    }
    /// Counters.
    pub fn stats(&self) -> CycleStats {
        self.stats
    }
    /// The next supervision event, if any.
    pub fn next_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }
    /// Start of the current cycle (when its SYNC was sent), µs of the bus clock.
    pub fn cycle_start_us(&self) -> u64 {
        self.cycle_start_us
    }
    /// Measured time from the previous cycle's SYNC to this one's, s (the nominal period on the
    /// first cycle): the `dt` of the controller, the reference and the telemetry.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The time grid of the cycles: overruns and period jitter ([`crate::coordinator::grid`]).
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    fn event(&mut self, e: Event) {
        if self.events.push_back(e).is_err() {
            self.stats.events_dropped += 1;
        }
    }

    fn send<B: CanBus>(&mut self, bus: &mut B, m: &Message) -> Result<(), BusError> {
        let mut buf = [0u8; protocol::can::MAX_PAYLOAD];
        let (id, len) =
            m.emit(&mut buf).map_err(|_| BusError::BadFrame { id: m.id(), len: 0, what: "message does not encode" })?;
        bus.send(&Frame::new(id, &buf[..len], len > 8)?)
    }

    /// Broadcasts a drive control word.
    pub fn drive_control<B: CanBus>(&mut self, bus: &mut B, c: DriveControl) -> Result<(), BusError> {
        self.send(bus, &Message::DriveControl(None, c))
    }

    /// Broadcasts an NMT command.
    pub fn nmt<B: CanBus>(&mut self, bus: &mut B, cs: NmtCs) -> Result<(), BusError> {
        self.send(bus, &Message::Nmt(NmtCommand { cs, node: None }))
    }

    /// Sends the SYNC that starts the next cycle; its send time is the cycle's measured time (the
    /// deadline, [`Cyclic::dt`] and the jitter against the grid are taken from it).
    pub fn sync<B: CanBus>(&mut self, bus: &mut B) -> Result<(), BusError> {
        self.fresh = [false; MAX_DOF];
        self.motor_fresh = [true; MAX_DOF];
        for (f, s) in self.motor_fresh.iter_mut().zip(self.joints.iter()) {
            *f = !s.elastic;
        }
        let counter = self.counter;
        self.send(bus, &Message::Sync(Sync { counter }))?;
        self.cycle_start_us = bus.now_us();
        self.dt = self.grid.synced(self.cycle_start_us);
        self.stats.cycles += 1;
        if self.opt.probe_us > 0 && self.cycle_start_us >= self.next_probe_us {
            self.next_probe_us = self.cycle_start_us + self.opt.probe_us;
            // Operational modules ignore discovery commands: only an unaddressed (pre-operational)
            // module whose enable-in is asserted, i.e. one plugged in behind the chain, answers.
            self.send(bus, &Message::DiscoveryCommand(Command::Query))?;
        }
        Ok(())
    }

    fn module_of_node(&self, node: u8) -> Option<usize> {
        self.modules.iter().position(|m| node >= m.first_node && node < m.first_node + m.nodes)
    }

    fn take(&mut self, f: &Frame) {
        let Ok(m) = Message::parse(f.id, &f.data) else {
            self.stats.unparsable += 1;
            return;
        };
        match m {
            Message::Feedback(node, fb) => self.on_feedback(node, &fb),
            Message::MotorFeedback(node, mf) => {
                self.set_combined(node, false);
                self.on_motor_feedback(node, &mf);
            }
            Message::ElasticFeedback(node, ef) => {
                self.set_combined(node, true);
                self.on_feedback(node, &ef.link);
                // A late frame is counted once, by `on_feedback`.
                if ef.link.cycle_mod4 == self.counter % 4 {
                    self.on_motor_feedback(node, &ef.motor());
                }
            }
            Message::Heartbeat(node, hb) => {
                if let Some(k) = self.module_of_node(node.get()) {
                    self.modules[k].last_heartbeat_us = f.t_us.max(self.modules[k].last_heartbeat_us);
                    if hb.state == NmtState::BootUp && self.modules[k].first_node == node.get() {
                        self.event(Event::Rebooted { module: k });
                    }
                }
            }
            Message::Emergency(node, em) => {
                let module = self.module_of_node(node.get()).unwrap_or(usize::MAX);
                if em.code != ErrorCode::NO_ERROR {
                    let (code, register, info) = (em.code.0, em.register, em.info);
                    self.event(Event::Emergency { module, node: node.get(), code, register, info });
                }
            }
            Message::DiscoveryReply(Reply::Identify { .. }) => {
                let behind = self.modules.len().saturating_sub(1);
                self.event(Event::Appeared { behind });
            }
            _ => {}
        }
    }

    fn on_feedback(&mut self, node: NodeId, fb: &Feedback) {
        let Some(i) = self.joints.iter().position(|s| s.node == node) else { return };
        self.heard[self.joints[i].module] = true;
        if fb.cycle_mod4 != self.counter % 4 {
            self.stats.feedback_late += 1;
            return;
        }
        let s = &mut self.joints[i];
        if s.seen {
            // 24-bit wrap: the shortest step between two samples.
            s.counts += wrap24(fb.position, s.last_raw);
        } else {
            s.counts = fb.position as i64;
            s.seen = true;
        }
        s.last_raw = fb.position;
        self.q[i] = s.counts as f64 * POSITION_LSB;
        self.qd[i] = fb.velocity as f64 * VELOCITY_LSB;
        if !s.elastic {
            self.theta[i] = self.q[i];
            self.theta_d[i] = self.qd[i];
        }
        let was = self.drive[i].replace(fb.drive);
        self.fresh[i] = true;
        if self.supervise_drives
            && was == Some(DriveState::OperationEnabled)
            && fb.drive != DriveState::OperationEnabled
        {
            self.event(Event::DriveDisabled { joint: i, state: fb.drive });
        }
    }

    /// Records which form elastic joint `node` sends its motor side in (16-byte FD frame or not).
    fn set_combined(&mut self, node: NodeId, combined: bool) {
        if let Some(s) = self.joints.iter_mut().find(|s| s.node == node && s.elastic) {
            s.combined = combined;
        }
    }

    fn on_motor_feedback(&mut self, node: NodeId, mf: &MotorFeedback) {
        // A motor frame of a joint that is not elastic (or not ours) is ignored.
        let Some(i) = self.joints.iter().position(|s| s.node == node && s.elastic) else { return };
        self.heard[self.joints[i].module] = true;
        if mf.cycle_mod4 != self.counter % 4 {
            self.stats.feedback_late += 1;
            return;
        }
        let s = &mut self.joints[i];
        if s.motor_seen {
            s.motor_counts += wrap24(mf.position, s.motor_last_raw);
        } else {
            // The first motor sample: the branch nearest the link position (|θ − q| ≪ 8 rad).
            s.motor_counts = if s.seen { s.counts + wrap24(mf.position, s.last_raw) } else { mf.position as i64 };
            s.motor_seen = true;
        }
        s.motor_last_raw = mf.position;
        self.theta[i] = s.motor_counts as f64 * POSITION_LSB;
        self.theta_d[i] = mf.velocity as f64 * MOTOR_VELOCITY_LSB;
        self.motor_fresh[i] = true;
    }

    /// How many of joint i's frames of this cycle are not in: its feedback frame, and an elastic
    /// joint's motor-feedback frame — or on CAN FD its one 16-byte frame, which carries both.
    fn frames_missing(&self, i: usize) -> usize {
        let (link, motor) = (!self.fresh[i], !self.motor_fresh[i]);
        if self.joints[i].combined && link {
            1
        } else {
            link as usize + motor as usize
        }
    }

    /// Whether joint i's frames of this cycle are all in (feedback, and motor feedback if elastic).
    fn joint_complete(&self, i: usize) -> bool {
        self.fresh[i] && self.motor_fresh[i]
    }

    /// Receives everything queued on `bus` now.
    pub fn drain<B: CanBus>(&mut self, bus: &mut B) -> Result<(), BusError> {
        while let Some(f) = bus.recv()? {
            self.take(&f);
        }
        Ok(())
    }

    /// Receives until every joint's feedback of this cycle is in or the deadline passes (see the
    /// module doc). Returns whether the feedback is complete; updates the supervision.
    pub fn collect<B: CanBus>(&mut self, bus: &mut B) -> Result<bool, BusError> {
        let deadline = self.cycle_start_us + self.opt.deadline_us;
        let n = self.joints.len();
        let complete = loop {
            self.drain(bus)?;
            if (0..n).all(|i| self.joint_complete(i)) {
                break true;
            }
            if bus.now_us() >= deadline {
                break false;
            }
            let step = self.opt.poll_us.min(deadline - bus.now_us()).max(1);
            bus.wait_us(step);
        };
        self.finish_cycle(complete, bus.now_us());
        Ok(complete)
    }

    fn finish_cycle(&mut self, complete: bool, now_us: u64) {
        let n = self.joints.len();
        let dt = self.dt;
        if !complete {
            self.stats.deadline_misses += 1;
        }
        for i in 0..n {
            let in_time = self.fresh[i] && (!self.joints[i].elastic || self.motor_fresh[i]);
            self.stale[i] = if in_time { 0 } else { self.stale[i].saturating_add(1) };
            if !self.fresh[i] {
                self.stats.feedback_lost += 1;
                self.q[i] += self.qd[i] * dt;
            }
            if !self.joints[i].elastic {
                self.theta[i] = self.q[i];
                self.theta_d[i] = self.qd[i];
            } else if !self.motor_fresh[i] {
                // The motor side's own frame, unless it is the 16-byte frame already counted.
                self.stats.feedback_lost += (self.frames_missing(i) - !self.fresh[i] as usize) as u64;
                self.stats.motor_feedback_lost += 1;
                self.theta[i] += self.theta_d[i] * dt;
            }
        }
        for k in 0..self.modules.len() {
            let m = self.modules[k];
            if m.lost {
                continue;
            }
            // Late feedback counts: a module that misses deadlines is slow, not gone.
            let heard = self.heard[k];
            let silent = if heard || m.joints == 0 { 0 } else { m.silent + 1 };
            self.modules[k].silent = silent;
            if m.last_heartbeat_us == 0 || heard {
                self.modules[k].last_heartbeat_us = now_us;
            }
            let hb_lost = now_us.saturating_sub(self.modules[k].last_heartbeat_us) > self.opt.heartbeat_timeout_us;
            if silent >= self.opt.lost_after || hb_lost {
                self.modules[k].lost = true;
                let cycles =
                    if hb_lost { (self.opt.heartbeat_timeout_us / self.opt.period_us.max(1)) as u32 } else { silent };
                self.event(Event::Lost { module: k, serial: m.serial, cycles });
            }
        }
        // Frames that come in from now on (late ones included) count towards the next cycle.
        self.heard = [false; MAX_MODULES];
        self.counter = self.counter.wrapping_add(1);
    }

    /// The longest run of consecutive cycles, over the joints, in which a joint's feedback missed
    /// the deadline (0 when every joint's last feedback was in time; [`LATE_CYCLES_LIMIT`]).
    pub fn stale_cycles(&self) -> u32 {
        self.stale[..self.joints.len()].iter().copied().max().unwrap_or(0)
    }

    /// Sends the set-points of this cycle: `tau[i]` N·m (N), clamped to ±`torque_max` by the Q15
    /// encoding.
    pub fn command<B: CanBus>(&mut self, bus: &mut B, tau: &[f64]) -> Result<(), BusError> {
        let n = self.joints.len();
        let mut sp = [0i16; MAX_DOF];
        for (i, (v, s)) in sp.iter_mut().zip(self.joints.iter()).enumerate() {
            *v = setpoint_from_fraction((tau.get(i).copied().unwrap_or(0.0) / s.torque_max) as f32);
        }
        if self.opt.fd {
            let mut c = FdCommand { setpoints: heapless::Vec::new() };
            for &v in &sp[..n] {
                let _ = c.setpoints.push(v);
            }
            self.send(bus, &Message::FdCommand(c))
        } else {
            for (k, chunk) in sp[..n].chunks(JOINTS_PER_CLASSIC_COMMAND).enumerate() {
                let mut c = ClassicCommand { frame: k as u8, setpoints: heapless::Vec::new() };
                for &v in chunk {
                    let _ = c.setpoints.push(v);
                }
                self.send(bus, &Message::ClassicCommand(c))?;
            }
            Ok(())
        }
    }

    /// Waits until the next cycle is due on the grid (t₀ + k·T; after an overrun the first grid
    /// point not yet passed, [`Grid::advance`]), receiving meanwhile.
    pub fn wait_next<B: CanBus>(&mut self, bus: &mut B) -> Result<(), BusError> {
        let due = self.grid.advance(bus.now_us());
        loop {
            let now = bus.now_us();
            if now >= due {
                return Ok(());
            }
            bus.wait_until_us(due.min(now + self.opt.poll_us.max(1) * 10));
            self.drain(bus)?;
        }
    }

    /// Whether every joint reported operation enabled in the last cycle.
    pub fn all_enabled(&self) -> bool {
        (0..self.joints.len()).all(|i| self.drive[i] == Some(DriveState::OperationEnabled))
    }

    /// Module index of joint i.
    pub fn module_of_joint(&self, i: usize) -> usize {
        self.joints[i].module
    }

    /// Enables the drives: NMT start, shutdown → enable operation, then cycles with `hold(q, qd,
    /// tau)` computing the torques (e.g. gravity compensation at the measured q) until every joint
    /// reports operation enabled, at most `timeout_us`; a module still lagging after 20 ms gets
    /// its missing step again (the broadcasts may be lost). Drives that never enable are named,
    /// with any emergency their module sent.
    pub fn enable<B: CanBus>(
        &mut self,
        bus: &mut B,
        timeout_us: u64,
        mut hold: impl FnMut(&[f64], &[f64], &mut [f64]),
    ) -> Result<(), CyclicError> {
        self.drain(bus)?;
        self.nmt(bus, NmtCs::Start)?;
        self.drive_control(bus, DriveControl::Shutdown)?;
        // First feedback (drives ready, brakes on): the measured q before any torque.
        let start = bus.now_us();
        let mut tau = [0.0; MAX_DOF];
        let mut enabled_sent = false;
        let mut ever_complete = false;
        let mut last_retry = start;
        let mut emergencies: Vec<Event> = Vec::new();
        loop {
            self.sync(bus)?;
            let complete = self.collect(bus)?;
            while let Some(e) = self.next_event() {
                if matches!(e, Event::Emergency { .. }) {
                    emergencies.push(e);
                }
            }
            let n = self.dof();
            ever_complete |= complete;
            if complete {
                hold(&self.q[..n], &self.qd[..n], &mut tau[..n]);
                self.command(bus, &tau[..n])?;
                if self.all_enabled() {
                    self.supervise_drives = true;
                    self.wait_next(bus)?;
                    return Ok(());
                }
                if !enabled_sent {
                    // Torques of the measured pose are queued: now release the brakes.
                    self.drive_control(bus, DriveControl::EnableOperation)?;
                    enabled_sent = true;
                    last_retry = bus.now_us();
                }
            }
            if bus.now_us() - last_retry >= ENABLE_RETRY_US {
                // A broadcast may have been lost on the bus: repeat the step each lagging module
                // still needs, to that module only (enable operation once the holding torques
                // have been sent).
                last_retry = bus.now_us();
                self.retry_enable(bus, enabled_sent)?;
            }
            if bus.now_us() - start > timeout_us {
                if !ever_complete {
                    let missing = (0..n).map(|i| self.frames_missing(i)).sum();
                    return Err(CyclicError::FeedbackIncomplete {
                        joints: n,
                        deadline_us: self.opt.deadline_us,
                        cycles: self.stats.cycles,
                        missing,
                    });
                }
                let joint = (0..n).find(|&i| self.drive[i] != Some(DriveState::OperationEnabled)).unwrap_or(0);
                let module = if n > 0 { self.joints[joint].module } else { 0 };
                let why: String = emergencies
                    .iter()
                    .filter(|e| matches!(e, Event::Emergency { module: m, .. } if *m == module))
                    .map(|e| format!("; {e}"))
                    .collect();
                return Err(CyclicError::EnableFailed {
                    joint: joint + 1,
                    module,
                    state: self.drive[joint],
                    timeout_ms: timeout_us / 1000,
                    why,
                });
            }
            self.wait_next(bus)?;
        }
    }

    /// Repeats, to each module whose joints are not all operation enabled, the step it misses:
    /// NMT start (no feedback yet), shutdown and enable operation (switch-on disabled), enable
    /// operation (ready to switch on).
    fn retry_enable<B: CanBus>(&mut self, bus: &mut B, enable: bool) -> Result<(), BusError> {
        for k in 0..self.modules.len() {
            let Some(i) = (0..self.joints.len())
                .find(|&i| self.joints[i].module == k && self.drive[i] != Some(DriveState::OperationEnabled))
            else {
                continue;
            };
            let Some(node) = NodeId::new(self.modules[k].first_node) else { continue };
            match self.drive[i] {
                None => self.send(bus, &Message::Nmt(NmtCommand { cs: NmtCs::Start, node: Some(node) }))?,
                Some(DriveState::SwitchOnDisabled) => {
                    self.send(bus, &Message::DriveControl(Some(node), DriveControl::Shutdown))?;
                    if enable {
                        self.send(bus, &Message::DriveControl(Some(node), DriveControl::EnableOperation))?;
                    }
                }
                Some(DriveState::ReadyToSwitchOn) if enable => {
                    self.send(bus, &Message::DriveControl(Some(node), DriveControl::EnableOperation))?
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Safe stop: broadcast quick stop, keep cycling with zero set-points until every joint
    /// reports a state without torque (or `timeout_us`), then disable voltage. Best effort on a
    /// failing bus: a call that fails does not end the stop — the quick stop is sent again each
    /// cycle until it goes out, the disable-voltage broadcast is tried up to three times, and the
    /// first error is returned at the end. Returns the bus time at which the quick stop was
    /// first tried.
    pub fn safe_stop<B: CanBus>(&mut self, bus: &mut B, timeout_us: u64) -> Result<u64, BusError> {
        fn keep<T>(first: &mut Option<BusError>, r: Result<T, BusError>) -> Option<T> {
            r.map_err(|e| {
                first.get_or_insert(e);
            })
            .ok()
        }
        let t0 = bus.now_us();
        self.supervise_drives = false;
        let mut first = None;
        let mut quick_stop_sent = false;
        let zero = [0.0; MAX_DOF];
        while bus.now_us() - t0 < timeout_us {
            if !quick_stop_sent {
                quick_stop_sent = keep(&mut first, self.drive_control(bus, DriveControl::QuickStop)).is_some();
            }
            // The stop's cycles stay on the grid: the first waits for the grid point after the
            // cycle the exit interrupted.
            keep(&mut first, self.wait_next(bus));
            keep(&mut first, self.sync(bus));
            keep(&mut first, self.collect(bus));
            let n = self.dof();
            keep(&mut first, self.command(bus, &zero[..n]));
            let settled = (0..n).all(|i| {
                self.joints_module_lost(i)
                    || !matches!(self.drive[i], Some(DriveState::OperationEnabled) | Some(DriveState::QuickStopActive))
            });
            if settled && quick_stop_sent {
                break;
            }
        }
        for _ in 0..3 {
            if keep(&mut first, self.drive_control(bus, DriveControl::DisableVoltage)).is_some() {
                break;
            }
            bus.wait_us(self.opt.period_us);
        }
        // One more period, receiving: the broadcast leaves the transmit queue (the emulator
        // transmits only while time passes) before the caller may drop the bus.
        keep(&mut first, self.wait_next(bus));
        match first {
            None => Ok(t0),
            Some(e) => Err(e),
        }
    }

    fn joints_module_lost(&self, i: usize) -> bool {
        self.modules[self.joints[i].module].lost
    }
}
