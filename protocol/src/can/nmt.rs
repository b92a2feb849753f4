//! Network management in the spirit of CANopen NMT (CiA 301 §7.2.8.2): the life cycle of a module,
//! its boot-up and heartbeat messages, and emergency messages with error codes.
//!
//! ```text
//!  power-on / reset ──► BootUp ──(boot-up message, automatic)──► PreOperational ◄─┐
//!                                                      Start │  ▲ EnterPreOp       │ EnterPreOp
//!                                                            ▼  │                  │
//!                                                     Operational ──Stop──► Stopped
//! ```
//!
//! * **Pre-operational**: discovery, record upload, drive control; the service mode for record
//!   writes ([`super::transfer`]) can only be entered here (never while operational).
//! * **Operational**: cyclic traffic — the module answers every SYNC with its feedback frame.
//! * **Stopped**: only NMT and heartbeat.
//!
//! A module sends its **boot-up message** (a heartbeat with state [`NmtState::BootUp`]) once after
//! reset, then a heartbeat every [`HEARTBEAT_PERIOD_MS`]. Values follow CiA 301 (boot-up 0x00,
//! stopped 0x04, operational 0x05, pre-operational 0x7F; commands 0x01, 0x02, 0x80, 0x81, 0x82).

use super::cyclic::{exact, room, DriveState};
use super::ids::{IdKind, NodeId};
use super::signal::Signal;
use super::FrameError;

/// Default heartbeat period, ms.
pub const HEARTBEAT_PERIOD_MS: u32 = 100;

/// NMT state of a module.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtState {
    BootUp = 0x00,
    Stopped = 0x04,
    Operational = 0x05,
    PreOperational = 0x7F,
}

impl NmtState {
    fn from_raw(v: i64) -> Result<NmtState, FrameError> {
        Ok(match v {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return Err(FrameError::Value { field: "State" }),
        })
    }

    /// The state after NMT command `cs`. Reset commands return [`NmtState::BootUp`]: the module
    /// restarts, sends its boot-up message and goes to [`NmtState::PreOperational`] by itself
    /// ([`NmtState::after_boot`]).
    pub fn apply(self, cs: NmtCs) -> NmtState {
        match cs {
            NmtCs::ResetNode | NmtCs::ResetCommunication => NmtState::BootUp,
            _ if self == NmtState::BootUp => NmtState::BootUp,
            NmtCs::Start => NmtState::Operational,
            NmtCs::Stop => NmtState::Stopped,
            NmtCs::EnterPreOperational => NmtState::PreOperational,
        }
    }

    /// The state a module enters by itself after sending its boot-up message.
    pub fn after_boot(self) -> NmtState {
        if self == NmtState::BootUp {
            NmtState::PreOperational
        } else {
            self
        }
    }
}

/// NMT command specifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtCs {
    Start = 0x01,
    Stop = 0x02,
    EnterPreOperational = 0x80,
    ResetNode = 0x81,
    ResetCommunication = 0x82,
}

/// Whether a module in NMT state `state` acts on a received frame of kind `kind` (frames a module
/// sends itself are never "accepted"). The table a node's receive path is built on:
///
/// | received                         | pre-operational | operational | stopped |
/// |----------------------------------|-----------------|-------------|---------|
/// | NMT                              | yes             | yes         | yes     |
/// | discovery command                | yes             | no          | no      |
/// | SYNC, command frames             | no              | yes         | no      |
/// | drive control                    | yes             | yes         | no      |
/// | transfer request, download segment | yes (writes only in service mode) | yes (upload only) | no |
///
/// In [`NmtState::BootUp`] nothing is accepted (the module is sending its boot-up message).
pub fn accepts(state: NmtState, kind: IdKind) -> bool {
    use IdKind as K;
    use NmtState as S;
    match (state, kind) {
        (S::BootUp, _) => false,
        (_, K::Nmt) => true,
        (S::Stopped, _) => false,
        (S::PreOperational, K::DiscoveryCommand) => true,
        (S::Operational, K::Sync | K::Command(_) | K::CommandFd) => true,
        (S::PreOperational | S::Operational, K::DriveControl(_) | K::Request(_) | K::DownloadSegment(_)) => true,
        _ => false,
    }
}

const NMT_CS: Signal = Signal::uint("Command", 0, 8);
const NMT_NODE: Signal = Signal::uint("Node", 8, 8);
/// NMT command signals.
pub const NMT_SIGNALS: [Signal; 2] = [NMT_CS, NMT_NODE];

/// NMT command (identifier 0x000): `cs` for `node`, or for all nodes when `None`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NmtCommand {
    pub cs: NmtCs,
    pub node: Option<NodeId>,
}

impl NmtCommand {
    /// Parses a 2-byte NMT payload.
    pub fn parse(data: &[u8]) -> Result<NmtCommand, FrameError> {
        exact(data, 2)?;
        let cs = match NMT_CS.get(data)? {
            0x01 => NmtCs::Start,
            0x02 => NmtCs::Stop,
            0x80 => NmtCs::EnterPreOperational,
            0x81 => NmtCs::ResetNode,
            0x82 => NmtCs::ResetCommunication,
            _ => return Err(FrameError::Value { field: "Command" }),
        };
        let node = match NMT_NODE.get(data)? as u8 {
            0 => None,
            n => Some(NodeId::new(n).ok_or(FrameError::Value { field: "Node" })?),
        };
        Ok(NmtCommand { cs, node })
    }
    /// Writes the payload, returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 2)?;
        NMT_CS.put(buf, self.cs as i64)?;
        NMT_NODE.put(buf, self.node.map_or(0, |n| n.get()) as i64)?;
        Ok(2)
    }
    /// Whether the module with address `me` must act on this command.
    pub fn addresses(&self, me: NodeId) -> bool {
        self.node.is_none_or(|n| n == me)
    }
}

const HB_STATE: Signal = Signal::uint("State", 0, 8);
const HB_SERVICE: Signal = Signal::uint("ServiceMode", 8, 1);
const HB_RECORD_OK: Signal = Signal::uint("RecordValid", 9, 1);
const HB_DRIVE: Signal = Signal::uint("DriveState", 10, 3);
/// Heartbeat signals.
pub const HEARTBEAT_SIGNALS: [Signal; 4] = [HB_STATE, HB_SERVICE, HB_RECORD_OK, HB_DRIVE];

/// Heartbeat and boot-up message (identifier `0x700 + n`, 2 bytes): byte 0 the CiA 301 NMT state,
/// byte 1 module status.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Heartbeat {
    pub state: NmtState,
    /// The module is in service mode (record writes unlocked).
    pub service_mode: bool,
    /// The stored record passed its CRC and validation; if false the module refuses
    /// [`DriveState::OperationEnabled`].
    pub record_valid: bool,
    /// Current drive state.
    pub drive: DriveState,
}

impl Heartbeat {
    /// Parses a 2-byte heartbeat payload; unused status bits must be zero.
    pub fn parse(data: &[u8]) -> Result<Heartbeat, FrameError> {
        exact(data, 2)?;
        if data[1] & 0xE0 != 0 {
            return Err(FrameError::Value { field: "reserved" });
        }
        Ok(Heartbeat {
            state: NmtState::from_raw(HB_STATE.get(data)?)?,
            service_mode: HB_SERVICE.get(data)? == 1,
            record_valid: HB_RECORD_OK.get(data)? == 1,
            drive: DriveState::from_raw(HB_DRIVE.get(data)? as u8)?,
        })
    }
    /// Writes the payload, returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 2)?;
        HB_STATE.put(buf, self.state as i64)?;
        HB_SERVICE.put(buf, self.service_mode as i64)?;
        HB_RECORD_OK.put(buf, self.record_valid as i64)?;
        HB_DRIVE.put(buf, self.drive as i64)?;
        Ok(2)
    }
    /// Whether this is the boot-up message.
    pub fn is_boot_up(&self) -> bool {
        self.state == NmtState::BootUp
    }
}

/// Emergency error code (CiA 301 Tab. 21 / CiA 402 codes where one fits). A newtype so that
/// codes unknown to this build still decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ErrorCode(pub u16);

impl ErrorCode {
    /// Error reset / no error (sent when a fault is cleared).
    pub const NO_ERROR: ErrorCode = ErrorCode(0x0000);
    /// Generic error.
    pub const GENERIC: ErrorCode = ErrorCode(0x1000);
    /// Motor over-current: the power stage's current trip (latched fault). Info: joint index of
    /// the module in bits 24–31.
    pub const OVERCURRENT: ErrorCode = ErrorCode(0x2310);
    /// DC-link over-voltage.
    pub const OVERVOLTAGE: ErrorCode = ErrorCode(0x3210);
    /// Drive over-temperature (power stage or motor; latched fault). Info: joint index of the
    /// module in bits 24–31.
    pub const TEMPERATURE: ErrorCode = ErrorCode(0x4310);
    /// Flash / data storage fault.
    pub const STORAGE: ErrorCode = ErrorCode(0x5530);
    /// Module record failed CRC or validation; operation refused.
    pub const RECORD_INVALID: ErrorCode = ErrorCode(0x6320);
    /// Position encoder fault: a joint's sample failed under torque (latched fault). Info: index
    /// of the first failing joint of the module in bits 24–31.
    pub const ENCODER: ErrorCode = ErrorCode(0x7305);
    /// CAN overrun (frames lost).
    pub const CAN_OVERRUN: ErrorCode = ErrorCode(0x8110);
    /// CAN error passive.
    pub const CAN_PASSIVE: ErrorCode = ErrorCode(0x8120);
    /// Heartbeat of the host lost.
    pub const HEARTBEAT_LOST: ErrorCode = ErrorCode(0x8130);
    /// Recovered from bus-off (torque stays off).
    pub const BUS_OFF_RECOVERED: ErrorCode = ErrorCode(0x8140);
    /// Command watchdog: no valid command for W cycles (CiA 301 "RPDO timeout").
    pub const COMMAND_TIMEOUT: ErrorCode = ErrorCode(0x8250);
    /// Position or velocity limit reached → quick stop (CiA 402 "reference limit").
    pub const LIMIT: ErrorCode = ErrorCode(0x8612);
    /// A brake-less joint's servo hold after a stop ran out its time limit (record
    /// `stop.hold.time_ms`): the joint's drive now outputs zero torque. Info: joint index of the
    /// module in bits 24–31, its position count (2⁻²⁰ rad) in bits 0–23. Device-specific range.
    pub const HOLD_EXPIRED: ErrorCode = ErrorCode(0xFF10);
}

const EM_CODE: Signal = Signal::uint("ErrorCode", 0, 16);
const EM_REG: Signal = Signal::uint("ErrorRegister", 16, 8);
const EM_DRIVE: Signal = Signal::uint("DriveState", 24, 3);
const EM_INFO: Signal = Signal::uint("Info", 32, 32);
/// Emergency signals.
pub const EMCY_SIGNALS: [Signal; 4] = [EM_CODE, EM_REG, EM_DRIVE, EM_INFO];

/// Emergency message (identifier `0x080 + n`, 8 bytes, CiA 301 layout: code, error register,
/// then manufacturer bytes: the drive state and a 32-bit detail, e.g. the joint position count or
/// the watchdog's missed-cycle count).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Emergency {
    pub code: ErrorCode,
    /// CiA 301 error register (bit 0 generic, 1 current, 2 voltage, 3 temperature, 4 communication).
    pub register: u8,
    /// Drive state after the reaction.
    pub drive: DriveState,
    pub info: u32,
}

impl Emergency {
    /// Parses an 8-byte emergency payload; reserved bits must be zero.
    pub fn parse(data: &[u8]) -> Result<Emergency, FrameError> {
        exact(data, 8)?;
        if data[3] & 0xF8 != 0 {
            return Err(FrameError::Value { field: "reserved" });
        }
        Ok(Emergency {
            code: ErrorCode(EM_CODE.get(data)? as u16),
            register: EM_REG.get(data)? as u8,
            drive: DriveState::from_raw(EM_DRIVE.get(data)? as u8)?,
            info: EM_INFO.get(data)? as u32,
        })
    }
    /// Writes the payload, returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 8)?;
        EM_CODE.put(buf, self.code.0 as i64)?;
        EM_REG.put(buf, self.register as i64)?;
        EM_DRIVE.put(buf, self.drive as i64)?;
        EM_INFO.put(buf, self.info as i64)?;
        Ok(8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmt_life_cycle_follows_cia_301() {
        let s = NmtState::BootUp;
        assert_eq!(s.apply(NmtCs::Start), NmtState::BootUp, "no start before boot-up completes");
        let s = s.after_boot();
        assert_eq!(s, NmtState::PreOperational);
        let s = s.apply(NmtCs::Start);
        assert_eq!(s, NmtState::Operational);
        assert_eq!(s.apply(NmtCs::Stop), NmtState::Stopped);
        assert_eq!(NmtState::Stopped.apply(NmtCs::EnterPreOperational), NmtState::PreOperational);
        assert_eq!(NmtState::Operational.apply(NmtCs::ResetNode), NmtState::BootUp);
    }

    #[test]
    fn only_operational_modules_take_cyclic_traffic_and_stopped_ones_only_nmt() {
        let n = NodeId::new(1).unwrap();
        assert!(accepts(NmtState::Operational, IdKind::Sync));
        assert!(!accepts(NmtState::PreOperational, IdKind::Sync));
        assert!(!accepts(NmtState::PreOperational, IdKind::CommandFd));
        assert!(accepts(NmtState::PreOperational, IdKind::DiscoveryCommand));
        assert!(!accepts(NmtState::Operational, IdKind::DiscoveryCommand));
        for kind in
            [IdKind::Sync, IdKind::Command(0), IdKind::DriveControl(None), IdKind::Request(n), IdKind::DiscoveryCommand]
        {
            assert!(!accepts(NmtState::Stopped, kind));
        }
        assert!(accepts(NmtState::Stopped, IdKind::Nmt));
        assert!(!accepts(NmtState::BootUp, IdKind::Nmt));
        // Frames that modules send are never taken by a module.
        for s in [NmtState::PreOperational, NmtState::Operational] {
            for kind in [
                IdKind::Feedback(n),
                IdKind::ElasticFeedback(n),
                IdKind::MotorFeedback(n),
                IdKind::Heartbeat(n),
                IdKind::Emergency(n),
                IdKind::Response(n),
                IdKind::UploadSegment(n),
                IdKind::DiscoveryReply,
            ] {
                assert!(!accepts(s, kind));
            }
        }
    }

    #[test]
    fn boot_up_and_heartbeat_use_cia_301_state_bytes() {
        let mut buf = [0u8; 8];
        let boot = Heartbeat {
            state: NmtState::BootUp,
            service_mode: false,
            record_valid: true,
            drive: DriveState::SwitchOnDisabled,
        };
        assert_eq!(boot.emit(&mut buf), Ok(2));
        assert_eq!(&buf[..2], &[0x00, 0b10]);
        assert!(Heartbeat::parse(&buf[..2]).unwrap().is_boot_up());
        let op = Heartbeat {
            state: NmtState::PreOperational,
            service_mode: true,
            record_valid: false,
            drive: DriveState::Fault,
        };
        op.emit(&mut buf).unwrap();
        assert_eq!(&buf[..2], &[0x7F, 0b1_0001]);
        assert_eq!(Heartbeat::parse(&buf[..2]), Ok(op));
        assert!(Heartbeat::parse(&[0x06, 0]).is_err());
        assert!(Heartbeat::parse(&[0x05, 0x80]).is_err());
        assert_eq!(HEARTBEAT_PERIOD_MS, 100);
    }

    #[test]
    fn nmt_command_addresses_one_node_or_all() {
        let n3 = NodeId::new(3).unwrap();
        let c = NmtCommand { cs: NmtCs::Start, node: Some(n3) };
        let mut buf = [0u8; 2];
        c.emit(&mut buf).unwrap();
        assert_eq!(buf, [0x01, 3]);
        assert_eq!(NmtCommand::parse(&buf), Ok(c));
        assert!(c.addresses(n3) && !c.addresses(NodeId::new(4).unwrap()));
        assert!(NmtCommand::parse(&[0x81, 0]).unwrap().addresses(n3));
        assert!(NmtCommand::parse(&[0x03, 0]).is_err());
        assert!(NmtCommand::parse(&[0x01, 200]).is_err());
    }

    #[test]
    fn emergency_layout_is_cia_301() {
        let e = Emergency { code: ErrorCode::COMMAND_TIMEOUT, register: 0x10, drive: DriveState::Fault, info: 5 };
        let mut buf = [0u8; 8];
        e.emit(&mut buf).unwrap();
        assert_eq!(buf, [0x50, 0x82, 0x10, 4, 5, 0, 0, 0]);
        assert_eq!(Emergency::parse(&buf), Ok(e));
        assert_eq!(Emergency::parse(&[0x34, 0x12, 0, 0, 0, 0, 0, 0]).unwrap().code, ErrorCode(0x1234));
    }
}
