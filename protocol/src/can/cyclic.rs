//! Cyclic traffic: SYNC with cycle counter, command frames, feedback frames, and the CiA-402-like
//! drive state machine whose state every feedback frame carries.
//!
//! # Timing of one cycle
//!
//! The host sends SYNC (counter `c`), then the command frames for cycle `c`, and every module in
//! operation answers with one feedback frame per joint (a module with J joints sends J frames, on
//! consecutive identifiers, [`super::ids`]). Commands are addressed by joint index: a module's
//! joints have the consecutive indices assigned by discovery ([`super::discovery`]). A module **samples its sensors at the SYNC** and
//! reports that sample in its feedback frame (tagged with `c mod 4`); it **applies the command of
//! cycle `c` at SYNC `c + 1`**, so all joints switch their set-point at the same instant regardless
//! of the order in which command frames arrive.
//!
//! # Set-points
//!
//! A set-point is a Q15 fraction of the joint's limit from its record ([`crate::JointLimits`]):
//! `τ = raw / 32768 · torque_max` (torque-controlled joints) or `i = raw / 32768 · current_max`
//! (current-controlled), so the resolution is `torque_max / 32768` (e.g. 3 mN·m for a 100 N·m joint).
//! [`SETPOINT_NONE`] (`i16::MIN`) marks a slot without a command (padding); a module that receives it
//! treats the cycle as having no valid command.
//!
//! # Feedback resolution (8 bytes, classic and FD)
//!
//! | signal    | bits | resolution                        | range            |
//! |-----------|------|-----------------------------------|------------------|
//! | position  | 24   | 2⁻²⁰ rad (0.95 µrad) or 2⁻²⁰ m     | ±8 rad / ±8 m, wraps (host unwraps) |
//! | velocity  | 16   | 2⁻¹⁰ rad/s (0.98 mrad/s)          | ±32 rad/s        |
//! | aux       | 16   | per [`AuxKind`]: torque Q15 of `torque_max`; deflection 2⁻¹⁶ rad (15 µrad); current Q15 of `current_max` | |
//!
//! Positions and velocities are **link side**. For an elastic joint (ch. 4 of the thesis) the aux
//! field carries the motor side as the deflection `θ/gear_ratio − q` (rad, link-referred) or the
//! measured joint torque; for a rigid joint the measured torque or current.
//!
//! # Motor feedback of an elastic joint (8 bytes, classic and FD)
//!
//! A joint whose record carries [`crate::Elasticity`] sends, right after its feedback frame, a
//! second frame [`MotorFeedback`] on `MOTOR_FEEDBACK_BASE + a + j` (`0x280 +`, the CANopen TPDO2
//! range; [`super::ids`]) with the motor side of the same SYNC sample, so that the coordinator has
//! `q, q̇, θ, θ̇` of one instant (the elastic-joint torque `τ_e = K(θ − q)`, eq. 4.1, and its rate
//! `K(θ̇ − q̇)` follow). A rigid joint sends no motor frame: its traffic is unchanged.
//!
//! | bits  | signal        | resolution                        | range            |
//! |-------|---------------|-----------------------------------|------------------|
//! | 0–2   | DriveState    | as in the feedback frame          |                  |
//! | 3     | Warning       | as in the feedback frame          |                  |
//! | 4–5   | reserved (0)  |                                   |                  |
//! | 6–7   | CycleMod4     | SYNC counter of the sample mod 4  |                  |
//! | 8–31  | MotorPosition | 2⁻²⁰ rad (0.95 µrad), θ link-referred (motor angle / σ_r) | ±8 rad, wraps (host unwraps) |
//! | 32–47 | MotorVelocity | 2⁻¹² rad/s (0.24 mrad/s), θ̇ link-referred | ±8 rad/s, saturates |
//! | 48–63 | reserved (0)  |                                   |                  |
//!
//! **Why 2⁻¹² rad/s and not the link velocity's 2⁻¹⁰.** The motor velocity enters the jerk-level
//! quantities of the elastic-joint laws through `K(θ̇ − q̇)`: with K ≈ 5000 N·m/rad one count of
//! 2⁻¹⁰ rad/s is 4.9 N·m/s of τ̇_e, one count of 2⁻¹² rad/s 1.2 N·m/s. The motor encoder sits
//! before the gear, so its link-referred resolution is σ_r (≈ 100) times finer than the link
//! encoder's, and its differenced velocity is worth the finer step. The price is the range: ±8
//! rad/s link-referred is still more than five times the largest joint velocity limit of the
//! catalogs (1.5 rad/s), and the node quick-stops a joint long before (its link velocity limit);
//! a value beyond it saturates at ±8 rad/s instead of wrapping.
//!
//! # Elastic feedback on CAN FD (16 bytes)
//!
//! On a CAN FD bus an elastic joint sends instead of those two frames **one** 16-byte frame
//! [`ElasticFeedback`] on `ELASTIC_FEEDBACK_BASE + a + j` (`0x1C0 +`, [`super::ids`]; 16 is an FD
//! payload size). Bytes 0–7 are exactly the [`Feedback`] layout; bytes 8–15 carry the motor side
//! with the signals and resolutions of [`MotorFeedback`]. The motor frame's DriveState, Warning and
//! CycleMod4 are dropped, not repeated: one frame is one sample, so the feedback half's fields are
//! the motor side's too (and there is no pair of copies that could disagree). A rigid joint, and
//! every joint on classic CAN, keeps the frames above.
//!
//! | bits    | signal        | resolution                          | range            |
//! |---------|---------------|-------------------------------------|------------------|
//! | 0–63    | as [`Feedback`] (DriveState, Warning, AuxKind, CycleMod4, Position, Velocity, Aux) | | |
//! | 64–87   | MotorPosition | 2⁻²⁰ rad (0.95 µrad), θ link-referred | ±8 rad, wraps (host unwraps) |
//! | 88–103  | MotorVelocity | 2⁻¹² rad/s (0.24 mrad/s), θ̇ link-referred | ±8 rad/s, saturates |
//! | 104–127 | reserved (0)  |                                     |                  |
//!
//! On a bus at 1 / 5 Mbit/s one such frame takes 34 nominal + 193 data bits (CRC-17) against
//! 2 × (34 + 113) for the two 8-byte frames: 72.6 µs instead of 90.4 µs, and one arbitration
//! instead of two ([`super::timing`]).

use super::signal::Signal;
use super::FrameError;
use heapless::Vec;

/// SYNC payload, bytes (the cycle counter).
pub const SYNC_LEN: usize = 1;
/// Feedback payload, bytes (classic and CAN FD).
pub const FEEDBACK_LEN: usize = 8;
/// Joints per classic command frame (2 bytes each).
pub const JOINTS_PER_CLASSIC_COMMAND: usize = 4;
/// Most joints one cycle commands (one FD frame of 64 bytes, or 8 classic frames).
pub const MAX_JOINTS: usize = 32;
/// Set-point slot without a command.
pub const SETPOINT_NONE: i16 = i16::MIN;
/// Q15 scale of set-points and torque feedback, 1/32768.
pub const Q15: f64 = 1.0 / 32768.0;
/// Position resolution, rad (or m) per count.
pub const POSITION_LSB: f64 = 1.0 / 1048576.0;
/// Velocity resolution, rad/s (or m/s) per count.
pub const VELOCITY_LSB: f64 = 1.0 / 1024.0;
/// Deflection resolution, rad (or m) per count.
pub const DEFLECTION_LSB: f64 = 1.0 / 65536.0;
/// Motor-velocity resolution of [`MotorFeedback`], rad/s (or m/s) per count, link-referred.
pub const MOTOR_VELOCITY_LSB: f64 = 1.0 / 4096.0;
/// Elastic-feedback payload, bytes (CAN FD only, [`ElasticFeedback`]).
pub const ELASTIC_FEEDBACK_LEN: usize = 16;

const JOINT_NAMES: [&str; 32] = [
    "Tau00", "Tau01", "Tau02", "Tau03", "Tau04", "Tau05", "Tau06", "Tau07", "Tau08", "Tau09", "Tau10", "Tau11",
    "Tau12", "Tau13", "Tau14", "Tau15", "Tau16", "Tau17", "Tau18", "Tau19", "Tau20", "Tau21", "Tau22", "Tau23",
    "Tau24", "Tau25", "Tau26", "Tau27", "Tau28", "Tau29", "Tau30", "Tau31",
];

/// SYNC signals.
pub const SYNC_SIGNALS: [Signal; 1] = [Signal::uint("Counter", 0, 8)];
/// Classic command frame `k` carries joints `4k..4k+4`.
pub const CLASSIC_COMMAND_SIGNALS: [[Signal; 4]; 8] = [
    [
        Signal::int(JOINT_NAMES[0], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[1], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[2], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[3], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[4], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[5], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[6], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[7], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[8], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[9], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[10], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[11], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[12], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[13], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[14], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[15], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[16], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[17], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[18], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[19], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[20], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[21], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[22], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[23], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[24], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[25], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[26], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[27], 48, 16).scaled(Q15, "1"),
    ],
    [
        Signal::int(JOINT_NAMES[28], 0, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[29], 16, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[30], 32, 16).scaled(Q15, "1"),
        Signal::int(JOINT_NAMES[31], 48, 16).scaled(Q15, "1"),
    ],
];
/// The FD command frame carries joints `0..32` (padded to the DLC size).
pub const FD_COMMAND_SIGNALS: [Signal; 32] = [
    Signal::int(JOINT_NAMES[0], 0, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[1], 16, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[2], 32, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[3], 48, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[4], 64, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[5], 80, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[6], 96, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[7], 112, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[8], 128, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[9], 144, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[10], 160, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[11], 176, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[12], 192, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[13], 208, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[14], 224, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[15], 240, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[16], 256, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[17], 272, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[18], 288, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[19], 304, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[20], 320, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[21], 336, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[22], 352, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[23], 368, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[24], 384, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[25], 400, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[26], 416, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[27], 432, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[28], 448, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[29], 464, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[30], 480, 16).scaled(Q15, "1"),
    Signal::int(JOINT_NAMES[31], 496, 16).scaled(Q15, "1"),
];

const FB_STATE: Signal = Signal::uint("DriveState", 0, 3);
const FB_WARNING: Signal = Signal::uint("Warning", 3, 1);
const FB_AUX_KIND: Signal = Signal::uint("AuxKind", 4, 2);
const FB_CYCLE: Signal = Signal::uint("CycleMod4", 6, 2);
const FB_POSITION: Signal = Signal::int("Position", 8, 24).scaled(POSITION_LSB, "rad");
const FB_VELOCITY: Signal = Signal::int("Velocity", 32, 16).scaled(VELOCITY_LSB, "rad/s");
const FB_AUX: Signal = Signal::int("Aux", 48, 16);
/// Feedback signals (the aux scaling depends on `AuxKind`; the DBC gives raw counts).
pub const FEEDBACK_SIGNALS: [Signal; 7] =
    [FB_STATE, FB_WARNING, FB_AUX_KIND, FB_CYCLE, FB_POSITION, FB_VELOCITY, FB_AUX];
const MF_POSITION: Signal = Signal::int("MotorPosition", 8, 24).scaled(POSITION_LSB, "rad");
const MF_VELOCITY: Signal = Signal::int("MotorVelocity", 32, 16).scaled(MOTOR_VELOCITY_LSB, "rad/s");
/// Motor-feedback signals (bits 4–5 and 48–63 are reserved, zero).
pub const MOTOR_FEEDBACK_SIGNALS: [Signal; 5] = [FB_STATE, FB_WARNING, FB_CYCLE, MF_POSITION, MF_VELOCITY];
const EF_POSITION: Signal = Signal::int("MotorPosition", 64, 24).scaled(POSITION_LSB, "rad");
const EF_VELOCITY: Signal = Signal::int("MotorVelocity", 88, 16).scaled(MOTOR_VELOCITY_LSB, "rad/s");
/// Elastic-feedback signals: the [`FEEDBACK_SIGNALS`] in bytes 0–7, the motor side in bytes 8–12
/// (bits 104–127 are reserved, zero).
pub const ELASTIC_FEEDBACK_SIGNALS: [Signal; 9] =
    [FB_STATE, FB_WARNING, FB_AUX_KIND, FB_CYCLE, FB_POSITION, FB_VELOCITY, FB_AUX, EF_POSITION, EF_VELOCITY];
const DC_CONTROL: Signal = Signal::uint("Control", 0, 8);
/// Drive-control signals.
pub const DRIVE_CONTROL_SIGNALS: [Signal; 1] = [DC_CONTROL];

/// SYNC: starts cycle `counter` (wraps at 256).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sync {
    pub counter: u8,
}

impl Sync {
    /// Parses a SYNC payload.
    pub fn parse(data: &[u8]) -> Result<Sync, FrameError> {
        exact(data, SYNC_LEN)?;
        Ok(Sync { counter: SYNC_SIGNALS[0].get(data)? as u8 })
    }
    /// Writes the payload into `buf`, returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, SYNC_LEN)?;
        SYNC_SIGNALS[0].put(buf, self.counter as i64)?;
        Ok(SYNC_LEN)
    }
}

pub(crate) fn exact(data: &[u8], len: usize) -> Result<(), FrameError> {
    if data.len() != len {
        return Err(FrameError::Length { len: data.len() });
    }
    Ok(())
}

pub(crate) fn room(buf: &mut [u8], len: usize) -> Result<(), FrameError> {
    if buf.len() < len {
        return Err(FrameError::BufferTooSmall);
    }
    buf[..len].fill(0);
    Ok(())
}

/// Classic command frame `frame` (identifier `0x100 + frame`): set-points of joints
/// `4·frame .. 4·frame + setpoints.len()`, 1 to 4 of them, sent as 8 bytes (padded with
/// [`SETPOINT_NONE`]; padding slots decode as [`SETPOINT_NONE`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClassicCommand {
    /// Frame index, `0..8`.
    pub frame: u8,
    /// Q15 set-points (see module doc), 1..=4.
    pub setpoints: Vec<i16, JOINTS_PER_CLASSIC_COMMAND>,
}

impl ClassicCommand {
    /// Index of the joint of `setpoints[0]`.
    pub fn first_joint(&self) -> usize {
        self.frame as usize * JOINTS_PER_CLASSIC_COMMAND
    }
    /// Parses frame `frame`'s payload (8 bytes; padding slots decode as [`SETPOINT_NONE`]).
    pub fn parse(frame: u8, data: &[u8]) -> Result<ClassicCommand, FrameError> {
        if frame as usize >= CLASSIC_COMMAND_SIGNALS.len() {
            return Err(FrameError::Value { field: "frame" });
        }
        exact(data, 2 * JOINTS_PER_CLASSIC_COMMAND)?;
        let mut setpoints = Vec::new();
        for s in CLASSIC_COMMAND_SIGNALS[frame as usize].iter().take(data.len() / 2) {
            setpoints.push(s.get(data)? as i16).map_err(|_| FrameError::Length { len: data.len() })?;
        }
        Ok(ClassicCommand { frame, setpoints })
    }
    /// Writes the payload into `buf`, returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        if self.frame as usize >= CLASSIC_COMMAND_SIGNALS.len() {
            return Err(FrameError::Value { field: "frame" });
        }
        if self.setpoints.is_empty() {
            return Err(FrameError::Value { field: "setpoints" });
        }
        // Always 8 bytes (a DBC gives an identifier one length): the slots past the last joint
        // are padded with SETPOINT_NONE.
        let len = 2 * JOINTS_PER_CLASSIC_COMMAND;
        room(buf, len)?;
        for (i, s) in CLASSIC_COMMAND_SIGNALS[self.frame as usize].iter().enumerate() {
            s.put(buf, self.setpoints.get(i).copied().unwrap_or(SETPOINT_NONE) as i64)?;
        }
        Ok(len)
    }
}

/// The CAN FD command frame: set-points of joints `0..setpoints.len()`, the payload padded with
/// [`SETPOINT_NONE`] to the next FD size, on the identifier of that size
/// ([`super::ids::fd_command_id`]: one identifier per length, as a DBC describes a message).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FdCommand {
    /// Q15 set-points, joint 0 first.
    pub setpoints: Vec<i16, MAX_JOINTS>,
}

impl FdCommand {
    /// Parses an FD payload (an even FD size of 2..=64 bytes). Padding slots decode as
    /// [`SETPOINT_NONE`].
    pub fn parse(data: &[u8]) -> Result<FdCommand, FrameError> {
        if data.len() < 2 || !data.len().is_multiple_of(2) || super::timing::fd_dlc(data.len()).is_none() {
            return Err(FrameError::Length { len: data.len() });
        }
        let mut setpoints = Vec::new();
        for s in FD_COMMAND_SIGNALS.iter().take(data.len() / 2) {
            setpoints.push(s.get(data)? as i16).map_err(|_| FrameError::Length { len: data.len() })?;
        }
        Ok(FdCommand { setpoints })
    }
    /// Writes the padded payload into `buf`, returns its length (an FD size).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        if self.setpoints.is_empty() {
            return Err(FrameError::Value { field: "setpoints" });
        }
        let len =
            super::timing::fd_padded_len(2 * self.setpoints.len()).ok_or(FrameError::Value { field: "setpoints" })?;
        room(buf, len)?;
        for (i, s) in FD_COMMAND_SIGNALS.iter().take(len / 2).enumerate() {
            s.put(buf, self.setpoints.get(i).copied().unwrap_or(SETPOINT_NONE) as i64)?;
        }
        Ok(len)
    }
}

/// Converts a set-point fraction of the limit (−1..1) to Q15, saturating; never [`SETPOINT_NONE`]
/// (NaN gives 0).
pub fn setpoint_from_fraction(x: f32) -> i16 {
    if x.is_nan() {
        return 0;
    }
    let v = libm::roundf(x * 32768.0);
    v.clamp(-32767.0, 32767.0) as i16
}

/// State of the CiA-402-like drive state machine (CiA 402 §6.2, "Switched on" merged into
/// "Ready", "Fault reaction active" merged into "Fault"). Only [`DriveState::OperationEnabled`]
/// applies torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveState {
    /// Power stage off; the state after boot, after a fault reset, and after a quick stop ends.
    SwitchOnDisabled = 0,
    /// Power stage ready, no torque.
    ReadyToSwitchOn = 1,
    /// Following set-points.
    OperationEnabled = 2,
    /// Stopping (zero torque, damping or brake, per module configuration).
    QuickStopActive = 3,
    /// Latched fault; torque off until [`DriveControl::FaultReset`].
    Fault = 4,
}

impl DriveState {
    /// From the 3-bit wire value.
    pub fn from_raw(v: u8) -> Result<DriveState, FrameError> {
        Ok(match v {
            0 => DriveState::SwitchOnDisabled,
            1 => DriveState::ReadyToSwitchOn,
            2 => DriveState::OperationEnabled,
            3 => DriveState::QuickStopActive,
            4 => DriveState::Fault,
            _ => return Err(FrameError::Value { field: "DriveState" }),
        })
    }

    /// The state after the host's `control`, or `None` if the transition is not allowed from this
    /// state (the drive then stays where it is). Faults are entered by the module itself
    /// ([`DriveState::on_fault`]), never by the host.
    pub fn apply(self, control: DriveControl) -> Option<DriveState> {
        use DriveControl as C;
        use DriveState as S;
        match (self, control) {
            (S::Fault, C::FaultReset) => Some(S::SwitchOnDisabled),
            (S::Fault, _) => None,
            (_, C::DisableVoltage) => Some(S::SwitchOnDisabled),
            (S::SwitchOnDisabled | S::ReadyToSwitchOn | S::OperationEnabled, C::Shutdown) => Some(S::ReadyToSwitchOn),
            (S::ReadyToSwitchOn | S::OperationEnabled, C::EnableOperation) => Some(S::OperationEnabled),
            (S::OperationEnabled, C::DisableOperation) => Some(S::ReadyToSwitchOn),
            (S::OperationEnabled | S::QuickStopActive, C::QuickStop) => Some(S::QuickStopActive),
            (S::ReadyToSwitchOn, C::QuickStop) => Some(S::SwitchOnDisabled),
            _ => None,
        }
    }

    /// A detected fault (watchdog, limit, bad record, hardware): always latches [`DriveState::Fault`].
    pub fn on_fault(self) -> DriveState {
        DriveState::Fault
    }

    /// Whether the power stage may produce torque in this state.
    pub fn torque_enabled(self) -> bool {
        self == DriveState::OperationEnabled
    }
}

/// Host → module drive control (identifier `0x200 + n`, `0x200` = all modules): the CiA-402
/// control-word commands as one byte.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveControl {
    DisableVoltage = 0,
    Shutdown = 1,
    EnableOperation = 2,
    DisableOperation = 3,
    QuickStop = 4,
    FaultReset = 5,
}

impl DriveControl {
    /// Parses a drive-control payload.
    pub fn parse(data: &[u8]) -> Result<DriveControl, FrameError> {
        exact(data, 1)?;
        Ok(match DC_CONTROL.get(data)? {
            0 => DriveControl::DisableVoltage,
            1 => DriveControl::Shutdown,
            2 => DriveControl::EnableOperation,
            3 => DriveControl::DisableOperation,
            4 => DriveControl::QuickStop,
            5 => DriveControl::FaultReset,
            _ => return Err(FrameError::Value { field: "Control" }),
        })
    }
    /// Writes the payload into `buf`, returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 1)?;
        DC_CONTROL.put(buf, *self as i64)?;
        Ok(1)
    }
}

/// What the feedback's aux field carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AuxKind {
    /// Nothing (raw 0 expected, ignored).
    None = 0,
    /// Measured joint torque, Q15 of `torque_max`.
    Torque = 1,
    /// Elastic joint: motor side minus link side, link-referred, [`DEFLECTION_LSB`] rad per count.
    Deflection = 2,
    /// Measured motor current, Q15 of `current_max`.
    Current = 3,
}

/// Feedback of one joint (identifier `0x180 + a + j` for joint `j` of the module at address `a`),
/// sampled at the SYNC of the cycle whose counter ends in `cycle_mod4`. Raw counts; see the module
/// doc for units.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Feedback {
    pub drive: DriveState,
    /// A limit is near or a non-fatal condition is present (details by emergency message).
    pub warning: bool,
    pub aux_kind: AuxKind,
    /// SYNC counter of the sample, mod 4 (detects stale feedback).
    pub cycle_mod4: u8,
    /// Link-side position, [`POSITION_LSB`] per count, 24-bit signed (−2²³..2²³).
    pub position: i32,
    /// Link-side velocity, [`VELOCITY_LSB`] per count.
    pub velocity: i16,
    /// Per `aux_kind`.
    pub aux: i16,
}

impl Feedback {
    /// Parses an 8-byte feedback payload.
    pub fn parse(data: &[u8]) -> Result<Feedback, FrameError> {
        exact(data, FEEDBACK_LEN)?;
        let aux_kind = match FB_AUX_KIND.get(data)? {
            0 => AuxKind::None,
            1 => AuxKind::Torque,
            2 => AuxKind::Deflection,
            _ => AuxKind::Current,
        };
        Ok(Feedback {
            drive: DriveState::from_raw(FB_STATE.get(data)? as u8)?,
            warning: FB_WARNING.get(data)? == 1,
            aux_kind,
            cycle_mod4: FB_CYCLE.get(data)? as u8,
            position: FB_POSITION.get(data)? as i32,
            velocity: FB_VELOCITY.get(data)? as i16,
            aux: FB_AUX.get(data)? as i16,
        })
    }
    /// Writes the payload into `buf`, returns its length. `Err` if `position` or `cycle_mod4` is out
    /// of range.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, FEEDBACK_LEN)?;
        FB_STATE.put(buf, self.drive as i64)?;
        FB_WARNING.put(buf, self.warning as i64)?;
        FB_AUX_KIND.put(buf, self.aux_kind as i64)?;
        FB_CYCLE.put(buf, self.cycle_mod4 as i64)?;
        FB_POSITION.put(buf, self.position as i64)?;
        FB_VELOCITY.put(buf, self.velocity as i64)?;
        FB_AUX.put(buf, self.aux as i64)?;
        Ok(FEEDBACK_LEN)
    }
    /// Link-side position, rad (m).
    pub fn position_rad(&self) -> f64 {
        self.position as f64 * POSITION_LSB
    }
    /// Link-side velocity, rad/s (m/s).
    pub fn velocity_rad_s(&self) -> f64 {
        self.velocity as f64 * VELOCITY_LSB
    }
    /// Position count for `rad`, wrapped into the 24-bit range (the host unwraps).
    pub fn position_from_rad(rad: f64) -> i32 {
        if !rad.is_finite() {
            return 0;
        }
        let counts = libm::round(rad / POSITION_LSB);
        let m = libm::fmod(counts, 16777216.0);
        let m = if m < 0.0 { m + 16777216.0 } else { m } as i64;
        (if m >= 1 << 23 { m - (1 << 24) } else { m }) as i32
    }
    /// Velocity count for `rad_s`, saturating at ±32 rad/s.
    pub fn velocity_from_rad_s(rad_s: f64) -> i16 {
        if rad_s.is_nan() {
            return 0;
        }
        libm::round(rad_s / VELOCITY_LSB).clamp(i16::MIN as f64, i16::MAX as f64) as i16
    }
}

/// Motor feedback of an elastic joint (identifier `0x280 + a + j` for joint `j` of the module at
/// address `a`, sent right after that joint's [`Feedback`]), the motor side of the same sample.
/// Raw counts, link-referred (the motor angle divided by the gear ratio σ_r); see the module doc.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MotorFeedback {
    pub drive: DriveState,
    /// As in the joint's [`Feedback`]; also set when the motor-side sample is stale.
    pub warning: bool,
    /// SYNC counter of the sample, mod 4 (equal to the joint's [`Feedback::cycle_mod4`]).
    pub cycle_mod4: u8,
    /// Motor position θ, link-referred, [`POSITION_LSB`] per count, 24-bit signed (wraps).
    pub position: i32,
    /// Motor velocity θ̇, link-referred, [`MOTOR_VELOCITY_LSB`] per count.
    pub velocity: i16,
}

impl MotorFeedback {
    /// Parses an 8-byte motor-feedback payload; the reserved bits must be zero.
    pub fn parse(data: &[u8]) -> Result<MotorFeedback, FrameError> {
        exact(data, FEEDBACK_LEN)?;
        // Reserved: bits 4–5 and 48–63 (bytes 6 and 7).
        if data[0] & 0x30 != 0 || data[6] != 0 || data[7] != 0 {
            return Err(FrameError::Value { field: "reserved" });
        }
        Ok(MotorFeedback {
            drive: DriveState::from_raw(FB_STATE.get(data)? as u8)?,
            warning: FB_WARNING.get(data)? == 1,
            cycle_mod4: FB_CYCLE.get(data)? as u8,
            position: MF_POSITION.get(data)? as i32,
            velocity: MF_VELOCITY.get(data)? as i16,
        })
    }
    /// Writes the payload into `buf`, returns its length. `Err` if `position` or `cycle_mod4` is out
    /// of range.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, FEEDBACK_LEN)?;
        FB_STATE.put(buf, self.drive as i64)?;
        FB_WARNING.put(buf, self.warning as i64)?;
        FB_CYCLE.put(buf, self.cycle_mod4 as i64)?;
        MF_POSITION.put(buf, self.position as i64)?;
        MF_VELOCITY.put(buf, self.velocity as i64)?;
        Ok(FEEDBACK_LEN)
    }
    /// Motor position θ, link-referred, rad (m).
    pub fn position_rad(&self) -> f64 {
        self.position as f64 * POSITION_LSB
    }
    /// Motor velocity θ̇, link-referred, rad/s (m/s).
    pub fn velocity_rad_s(&self) -> f64 {
        self.velocity as f64 * MOTOR_VELOCITY_LSB
    }
    /// Velocity count for `rad_s`, saturating at ±8 rad/s (NaN gives 0). The position count is
    /// [`Feedback::position_from_rad`].
    pub fn velocity_from_rad_s(rad_s: f64) -> i16 {
        if rad_s.is_nan() {
            return 0;
        }
        libm::round(rad_s / MOTOR_VELOCITY_LSB).clamp(i16::MIN as f64, i16::MAX as f64) as i16
    }
}

/// Feedback of one elastic joint on CAN FD (identifier `0x1C0 + a + j` for joint `j` of the module
/// at address `a`, 16 bytes), sent instead of its [`Feedback`] and [`MotorFeedback`]: the link side
/// in exactly the [`Feedback`] layout, the motor side of the same sample behind it. Raw counts; see
/// the module doc ("Elastic feedback on CAN FD").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ElasticFeedback {
    /// The link side (bytes 0–7); its drive state, warning and cycle are the motor side's too.
    pub link: Feedback,
    /// Motor position θ, link-referred, [`POSITION_LSB`] per count, 24-bit signed (wraps).
    pub motor_position: i32,
    /// Motor velocity θ̇, link-referred, [`MOTOR_VELOCITY_LSB`] per count.
    pub motor_velocity: i16,
}

impl ElasticFeedback {
    /// Parses a 16-byte elastic-feedback payload; the reserved bits (104–127) must be zero.
    pub fn parse(data: &[u8]) -> Result<ElasticFeedback, FrameError> {
        exact(data, ELASTIC_FEEDBACK_LEN)?;
        if data[13..].iter().any(|&b| b != 0) {
            return Err(FrameError::Value { field: "reserved" });
        }
        Ok(ElasticFeedback {
            link: Feedback::parse(&data[..FEEDBACK_LEN])?,
            motor_position: EF_POSITION.get(data)? as i32,
            motor_velocity: EF_VELOCITY.get(data)? as i16,
        })
    }
    /// Writes the payload into `buf`, returns its length (16). `Err` if a position or `cycle_mod4`
    /// is out of range.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, ELASTIC_FEEDBACK_LEN)?;
        self.link.emit(buf)?;
        EF_POSITION.put(buf, self.motor_position as i64)?;
        EF_VELOCITY.put(buf, self.motor_velocity as i64)?;
        Ok(ELASTIC_FEEDBACK_LEN)
    }
    /// The motor side as the [`MotorFeedback`] the joint would send on classic CAN (drive state,
    /// warning and cycle from the link side).
    pub fn motor(&self) -> MotorFeedback {
        MotorFeedback {
            drive: self.link.drive,
            warning: self.link.warning,
            cycle_mod4: self.link.cycle_mod4,
            position: self.motor_position,
            velocity: self.motor_velocity,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elastic_feedback_is_the_feedback_layout_then_the_motor_side_and_rejects_reserved_bits() {
        let link = Feedback {
            drive: DriveState::OperationEnabled,
            warning: true,
            aux_kind: AuxKind::Deflection,
            cycle_mod4: 3,
            position: -1,
            velocity: 0x1234,
            aux: -2,
        };
        let ef = ElasticFeedback { link, motor_position: -2, motor_velocity: 0x5678 };
        let mut buf = [0xA5u8; 16];
        assert_eq!(ef.emit(&mut buf), Ok(16));
        // Bytes 0–7: byte for byte what the 8-byte feedback frame carries.
        let mut fb = [0u8; 8];
        link.emit(&mut fb).unwrap();
        assert_eq!(buf[..8], fb);
        assert_eq!(buf[..8], [0b1110_1010, 0xFF, 0xFF, 0xFF, 0x34, 0x12, 0xFE, 0xFF]);
        assert_eq!(buf[8..], [0xFE, 0xFF, 0xFF, 0x78, 0x56, 0, 0, 0]);
        assert_eq!(ElasticFeedback::parse(&buf), Ok(ef));
        let mf = ef.motor();
        assert_eq!((mf.drive, mf.warning, mf.cycle_mod4), (link.drive, true, 3));
        assert_eq!((mf.position, mf.velocity), (-2, 0x5678));
        for (byte, bit) in [(13, 0), (14, 3), (15, 7)] {
            let mut bad = buf;
            bad[byte] |= 1 << bit;
            assert_eq!(ElasticFeedback::parse(&bad), Err(FrameError::Value { field: "reserved" }), "{byte}.{bit}");
        }
        let mut bad = buf;
        bad[0] = (bad[0] & !7) | 5;
        assert_eq!(ElasticFeedback::parse(&bad), Err(FrameError::Value { field: "DriveState" }));
        assert_eq!(ElasticFeedback::parse(&buf[..8]), Err(FrameError::Length { len: 8 }));
        assert_eq!(ElasticFeedback::parse(&[0; 20]), Err(FrameError::Length { len: 20 }));
        assert_eq!(ef.emit(&mut buf[..15]), Err(FrameError::BufferTooSmall));
        let far = ElasticFeedback { motor_position: -(1 << 23) - 1, ..ef };
        assert_eq!(far.emit(&mut buf), Err(FrameError::Value { field: "MotorPosition" }));
        let bad_link = ElasticFeedback { link: Feedback { position: 1 << 23, ..link }, ..ef };
        assert_eq!(bad_link.emit(&mut buf), Err(FrameError::Value { field: "Position" }));
        assert_eq!(ELASTIC_FEEDBACK_LEN as u8, super::super::timing::FD_PAYLOAD_SIZES[10]);
    }

    #[test]
    fn motor_feedback_layout_is_byte_exact_and_rejects_reserved_bits() {
        let mf = MotorFeedback {
            drive: DriveState::OperationEnabled,
            warning: true,
            cycle_mod4: 3,
            position: -2,
            velocity: 0x1234,
        };
        let mut buf = [0xA5u8; 8];
        assert_eq!(mf.emit(&mut buf), Ok(8));
        assert_eq!(buf, [0b1100_1010, 0xFE, 0xFF, 0xFF, 0x34, 0x12, 0, 0]);
        assert_eq!(MotorFeedback::parse(&buf), Ok(mf));
        for (byte, bit) in [(0, 4), (0, 5), (6, 0), (7, 7)] {
            let mut bad = buf;
            bad[byte] |= 1 << bit;
            assert_eq!(MotorFeedback::parse(&bad), Err(FrameError::Value { field: "reserved" }), "{byte}.{bit}");
        }
        let mut bad = buf;
        bad[0] = (bad[0] & !7) | 6;
        assert_eq!(MotorFeedback::parse(&bad), Err(FrameError::Value { field: "DriveState" }));
        assert_eq!(MotorFeedback::parse(&buf[..7]), Err(FrameError::Length { len: 7 }));
        assert_eq!(MotorFeedback::parse(&[0; 9]), Err(FrameError::Length { len: 9 }));
        assert_eq!(mf.emit(&mut buf[..7]), Err(FrameError::BufferTooSmall));
        let far = MotorFeedback { position: 1 << 23, ..mf };
        assert_eq!(far.emit(&mut buf), Err(FrameError::Value { field: "MotorPosition" }));
        let bad_cycle = MotorFeedback { cycle_mod4: 4, ..mf };
        assert_eq!(bad_cycle.emit(&mut buf), Err(FrameError::Value { field: "CycleMod4" }));
    }

    #[test]
    fn motor_velocity_has_four_times_the_link_resolution_and_saturates_at_8_rad_s() {
        assert_eq!(MotorFeedback::velocity_from_rad_s(1.0), 4096);
        assert_eq!(MotorFeedback::velocity_from_rad_s(-0.25), -1024);
        assert_eq!(MotorFeedback::velocity_from_rad_s(1e9), i16::MAX);
        assert_eq!(MotorFeedback::velocity_from_rad_s(-9.0), i16::MIN);
        assert_eq!(MotorFeedback::velocity_from_rad_s(f64::NAN), 0);
        let mf = MotorFeedback {
            drive: DriveState::Fault,
            warning: false,
            cycle_mod4: 0,
            position: Feedback::position_from_rad(-0.75),
            velocity: MotorFeedback::velocity_from_rad_s(1.3),
        };
        assert!((mf.position_rad() + 0.75).abs() <= POSITION_LSB / 2.0);
        assert!((mf.velocity_rad_s() - 1.3).abs() <= MOTOR_VELOCITY_LSB / 2.0);
        assert_eq!(MOTOR_VELOCITY_LSB * 4.0, VELOCITY_LSB);
        assert!(i16::MAX as f64 * MOTOR_VELOCITY_LSB > 7.99);
    }

    #[test]
    fn feedback_layout_is_byte_exact() {
        let fb = Feedback {
            drive: DriveState::OperationEnabled,
            warning: true,
            aux_kind: AuxKind::Deflection,
            cycle_mod4: 3,
            position: -1,
            velocity: 0x1234,
            aux: -2,
        };
        let mut buf = [0u8; 8];
        assert_eq!(fb.emit(&mut buf), Ok(8));
        assert_eq!(buf, [0b1110_1010, 0xFF, 0xFF, 0xFF, 0x34, 0x12, 0xFE, 0xFF]);
        assert_eq!(Feedback::parse(&buf), Ok(fb));
        buf[0] = 5; // drive state 5 does not exist
        assert_eq!(Feedback::parse(&buf), Err(FrameError::Value { field: "DriveState" }));
        assert_eq!(Feedback::parse(&buf[..7]), Err(FrameError::Length { len: 7 }));
    }

    #[test]
    fn feedback_resolution_and_wrap() {
        assert_eq!(Feedback::position_from_rad(1.0), 1 << 20);
        assert_eq!(Feedback::position_from_rad(-1.0), -(1 << 20));
        // 8 rad wraps to −8 rad (24-bit modulo).
        assert_eq!(Feedback::position_from_rad(8.0), -(1 << 23));
        assert_eq!(Feedback::position_from_rad(f64::NAN), 0);
        let fb = Feedback {
            position: Feedback::position_from_rad(0.5),
            velocity: Feedback::velocity_from_rad_s(-3.0),
            ..sample_fb()
        };
        assert!((fb.position_rad() - 0.5).abs() <= POSITION_LSB / 2.0);
        assert!((fb.velocity_rad_s() + 3.0).abs() <= VELOCITY_LSB / 2.0);
        assert_eq!(Feedback::velocity_from_rad_s(1e9), i16::MAX);
    }

    fn sample_fb() -> Feedback {
        Feedback {
            drive: DriveState::Fault,
            warning: false,
            aux_kind: AuxKind::None,
            cycle_mod4: 0,
            position: 0,
            velocity: 0,
            aux: 0,
        }
    }

    #[test]
    fn classic_command_packs_four_joints_in_eight_bytes() {
        let c = ClassicCommand { frame: 1, setpoints: Vec::from_slice(&[1, -1, 0x7FFF, SETPOINT_NONE]).unwrap() };
        let mut buf = [0u8; 8];
        assert_eq!(c.emit(&mut buf), Ok(8));
        assert_eq!(buf, [1, 0, 0xFF, 0xFF, 0xFF, 0x7F, 0x00, 0x80]);
        assert_eq!(c.first_joint(), 4);
        assert_eq!(ClassicCommand::parse(1, &buf), Ok(c));
        assert!(ClassicCommand::parse(1, &buf[..3]).is_err());
        assert!(ClassicCommand::parse(8, &buf).is_err());
    }

    #[test]
    fn classic_command_is_always_eight_bytes_padded_with_setpoint_none() {
        let c = ClassicCommand { frame: 1, setpoints: Vec::from_slice(&[5, -6]).unwrap() };
        let mut buf = [0xA5u8; 8];
        assert_eq!(c.emit(&mut buf), Ok(8));
        let back = ClassicCommand::parse(1, &buf).unwrap();
        assert_eq!(&back.setpoints[..], &[5, -6, SETPOINT_NONE, SETPOINT_NONE]);
        assert_eq!(ClassicCommand::parse(1, &buf[..4]), Err(FrameError::Length { len: 4 }));
    }

    #[test]
    fn fd_command_carries_all_joints_and_pads_to_a_dlc_size() {
        let sp: Vec<i16, MAX_JOINTS> = (0..7).map(|j| j * 100 - 300).collect();
        let c = FdCommand { setpoints: sp.clone() };
        let mut buf = [0u8; 64];
        assert_eq!(c.emit(&mut buf), Ok(16));
        let back = FdCommand::parse(&buf[..16]).unwrap();
        assert_eq!(&back.setpoints[..7], &sp[..]);
        assert_eq!(back.setpoints[7], SETPOINT_NONE);
        let all = FdCommand { setpoints: (0..32).collect() };
        assert_eq!(all.emit(&mut buf), Ok(64));
        assert_eq!(FdCommand::parse(&buf), Ok(all));
        assert!(FdCommand::parse(&buf[..14]).is_err(), "14 is not an FD size");
    }

    #[test]
    fn setpoint_conversion_saturates_and_never_yields_none() {
        assert_eq!(setpoint_from_fraction(2.0), 32767);
        assert_eq!(setpoint_from_fraction(-2.0), -32767);
        assert_eq!(setpoint_from_fraction(0.5), 16384);
        assert_eq!(setpoint_from_fraction(f32::NAN), 0);
    }

    #[test]
    fn drive_state_machine_enables_torque_only_through_ready_and_latches_faults() {
        use DriveControl as C;
        use DriveState as S;
        let all_c =
            [C::DisableVoltage, C::Shutdown, C::EnableOperation, C::DisableOperation, C::QuickStop, C::FaultReset];
        let all_s = [S::SwitchOnDisabled, S::ReadyToSwitchOn, S::OperationEnabled, S::QuickStopActive, S::Fault];
        for s in all_s {
            for c in all_c {
                if let Some(n) = s.apply(c) {
                    if n == S::OperationEnabled && s != S::OperationEnabled {
                        assert_eq!((s, c), (S::ReadyToSwitchOn, C::EnableOperation));
                    }
                    if s == S::Fault {
                        assert_eq!((c, n), (C::FaultReset, S::SwitchOnDisabled));
                    }
                    assert_ne!(n, S::Fault, "the host never commands a fault");
                }
            }
        }
        // The normal enable sequence, and a quick stop that cannot be undone by EnableOperation.
        let s = S::SwitchOnDisabled.apply(C::Shutdown).and_then(|s| s.apply(C::EnableOperation));
        assert_eq!(s, Some(S::OperationEnabled));
        let q = S::OperationEnabled.apply(C::QuickStop).unwrap();
        assert_eq!(q.apply(C::EnableOperation), None);
        assert!(!q.torque_enabled());
        assert_eq!(S::OperationEnabled.on_fault().apply(C::EnableOperation), None);
    }
}
