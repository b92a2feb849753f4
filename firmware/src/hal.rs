//! The small hardware traits the node is generic over (besides `embedded-can` and
//! `embedded-storage-async`): a monotonic clock, the joint I/O, and the daisy-chain port built
//! from `embedded-hal` digital pins.
//!
//! Boards implement these with their peripherals; unit tests and the emulator with fakes.

use embedded_hal::digital::{InputPin, OutputPin};

/// A bus frame type that can also be built as a CAN FD frame with bit-rate switch.
///
/// `embedded-can` 0.4 has no FD frame API, so the node asks its controller's frame type through
/// this trait when [`crate::Config::fd`] is set. A classic-only controller implements it with the
/// default (`None`): the node then sends classic frames.
pub trait FdFrame: embedded_can::Frame {
    /// An FD data frame with bit-rate switch, identifier `id`, payload `data` (≤ 64 bytes, a valid
    /// FD length); `None` if the controller cannot send FD.
    fn new_fd(id: embedded_can::StandardId, data: &[u8]) -> Option<Self> {
        let _ = (id, data);
        None
    }
}

/// A monotonic clock.
pub trait Clock {
    /// Microseconds since an arbitrary epoch; never decreases.
    fn now_us(&mut self) -> u64;
}

/// What a joint's auxiliary sensor measured at the sample instant (see
/// [`protocol::can::cyclic::AuxKind`] for how it goes on the wire).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aux {
    /// No auxiliary sensor.
    None,
    /// Motor-side encoder of an elastic joint: motor angle θ, rad (motor side, before the gear).
    /// Reported as the link-referred deflection `θ/σ_r − q` (thesis ch. 4, eq. 4.1).
    MotorPosition(f32),
    /// Joint torque sensor, N·m (N for prismatic joints).
    Torque(f32),
    /// Motor current, A.
    Current(f32),
}

/// The motor side of an elastic joint at the sample instant, **link-referred** (thesis ch. 4, eq.
/// 4.1): θ is the motor angle divided by the gear ratio σ_r, so `θ = q` when the joint is not
/// deflected and `τ_e = K(θ − q)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorSample {
    /// Motor position θ, link-referred, rad (m), before the calibration offset is added (the node
    /// adds the joint's offset to θ as to q, so the deflection θ − q is unchanged).
    pub position: f32,
    /// Motor velocity θ̇, link-referred, rad/s (m/s).
    pub velocity: f32,
}

/// One sample of a joint's sensors: link side, and the motor side of an elastic joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSample {
    /// Link-side position q, rad (m), before the calibration offset is added.
    pub position: f32,
    /// Link-side velocity q̇, rad/s (m/s).
    pub velocity: f32,
    /// Auxiliary sensor.
    pub aux: Aux,
    /// Motor side, sampled at the same instant: `Some` for a joint with a motor-side encoder.
    /// The node reports it (a [`protocol::can::cyclic::MotorFeedback`] frame) only for a joint
    /// whose record is elastic; an elastic joint sampled with `None` gets no motor frame and
    /// its feedback's warning bit set. A rigid joint's boards return `None`.
    pub motor: Option<MotorSample>,
}

/// Why a joint sample could not be taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SensorFault;

/// A fault the power stage of a joint reports while it can still act (its protection tripped
/// before damage): the node latches [`protocol::can::cyclic::DriveState::Fault`], runs the joint
/// stop reaction and reports the cause in an emergency (module docs of [`crate::node`],
/// "Drive faults"). A power stage that can no longer act must switch itself off; its brake then
/// holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveFault {
    /// Power stage or motor winding above its temperature limit
    /// ([`protocol::can::nmt::ErrorCode::TEMPERATURE`]).
    OverTemperature,
    /// Motor current above the power stage's trip level
    /// ([`protocol::can::nmt::ErrorCode::OVERCURRENT`]).
    OverCurrent,
}

impl DriveFault {
    /// The emergency code that reports this fault.
    pub fn code(self) -> protocol::can::nmt::ErrorCode {
        use protocol::can::nmt::ErrorCode;
        match self {
            DriveFault::OverTemperature => ErrorCode::TEMPERATURE,
            DriveFault::OverCurrent => ErrorCode::OVERCURRENT,
        }
    }
}

/// How the power stage is commanded: the unit of [`JointIo::command`] and of the Q15 set-points
/// (fraction of `torque_max` or of `current_max`, [`protocol::can::cyclic`] "Set-points").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlMode {
    /// Joint torque, N·m (N).
    Torque,
    /// Motor current, A.
    Current,
}

/// The joints of a module: per joint its encoders, optional motor-side encoder or torque sensor,
/// power stage and brake. A joint is addressed by its index `0..J` among the module's joint units
/// in record order (J ≤ [`protocol::MAX_UNITS`]); the node only calls indices below J (and index 0
/// while its record is not valid, to hold it safe: zero output, brake engaged). One
/// feedback frame per joint ([`protocol::can::ids`]).
pub trait JointIo {
    /// Samples every sensor of joint `joint` (called once per SYNC for each joint).
    fn sample(&mut self, joint: u8) -> Result<JointSample, SensorFault>;
    /// Sets joint `joint`'s power-stage output: torque in N·m (N) or current in A, per the node's
    /// [`ControlMode`]. `0.0` means no torque. Called once per SYNC (and on every state change);
    /// the value is already saturated by the node with that joint's limits.
    fn command(&mut self, joint: u8, value: f32);
    /// Engages (`true`) or releases the holding brake of joint `joint`.
    fn set_brake(&mut self, joint: u8, engaged: bool);
    /// The fault joint `joint`'s power stage reports now, if any (called once per SYNC for each
    /// joint, after [`JointIo::sample`]). A condition that persists is reported again on every
    /// call: after a fault reset the node latches the fault anew. The default reports none (a
    /// board whose power stage has no fault outputs, or reports through
    /// [`crate::Node::report_fault`]).
    fn drive_fault(&mut self, joint: u8) -> Option<DriveFault> {
        let _ = joint;
        None
    }
}

/// The daisy-chain enable lines of a module (see [`protocol::can::discovery`]): one enable-in, and
/// per output connector an enable-out and a presence sense.
pub trait ChainPort {
    /// Number of output connectors, 1..=8.
    fn outputs(&self) -> u8;
    /// Whether the predecessor (or the host) asserts this module's enable-in. A pin error reads
    /// as `false` (not enabled: the module stays silent).
    fn enable_in(&mut self) -> bool;
    /// Drives the enable-out of output `connector` (ignored when out of range).
    fn set_enable_out(&mut self, connector: u8, on: bool);
    /// Whether a module is sensed behind output `connector`.
    fn sensed(&mut self, connector: u8) -> bool;
}

/// A [`ChainPort`] made of `embedded-hal` pins: enable-in, `C` enable-outs and `C` presence
/// sense inputs (HALs provide type-erased pins for the arrays).
pub struct DaisyChain<I, O, S, const C: usize> {
    pub enable_in: I,
    pub enable_out: [O; C],
    pub sense: [S; C],
}

impl<I: InputPin, O: OutputPin, S: InputPin, const C: usize> ChainPort for DaisyChain<I, O, S, C> {
    fn outputs(&self) -> u8 {
        C.min(8) as u8
    }
    fn enable_in(&mut self) -> bool {
        self.enable_in.is_high().unwrap_or(false)
    }
    fn set_enable_out(&mut self, connector: u8, on: bool) {
        if let Some(p) = self.enable_out.get_mut(connector as usize) {
            let _ = if on { p.set_high() } else { p.set_low() };
        }
    }
    fn sensed(&mut self, connector: u8) -> bool {
        self.sense.get_mut(connector as usize).is_some_and(|p| p.is_high().unwrap_or(false))
    }
}
