//! What the supervision of the cyclic exchange reports ([`Event`]) and how it reads: module and
//! joint numbered from 1 as `modrob discover` lists them, emergency codes by name.

use protocol::can::cyclic::DriveState;
use protocol::can::nmt::ErrorCode;

/// Something the supervision noticed (module indices in chain order and joints from 0 in the
/// fields; the messages number both from 1, as `modrob discover` does).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// No feedback / heartbeat from module `module` any more.
    Lost { module: usize, serial: u32, cycles: u32 },
    /// A module is sensed behind the last module's connector (plugged in).
    Appeared { behind: usize },
    /// Module `module` sent a boot-up heartbeat (it was reset or power-cycled).
    Rebooted { module: usize },
    /// Emergency of module `module` from its node `node`: `code` (protocol `nmt::ErrorCode`),
    /// CiA 301 error `register`, and the code's detail `info` (for the drive faults
    /// [`is_drive_fault`] the module's joint index in bits 24–31).
    Emergency { module: usize, node: u8, code: u16, register: u8, info: u32 },
    /// Joint `joint`'s drive reports `state` although operation should be enabled.
    DriveDisabled { joint: usize, state: DriveState },
    /// A joint's feedback missed the deadline in `cycles` consecutive cycles: the controller
    /// would act on stale measurements of it (raised by the run loop's supervision,
    /// [`crate::coordinator::run`], after [`LATE_CYCLES_LIMIT`], [`Cyclic::stale_cycles`]).
    FeedbackLate { cycles: u32, deadline_us: u64 },
}

/// Consecutive cycles in which one joint's feedback missed the deadline after which a run stops
/// the arm ([`Event::FeedbackLate`]). Counted per joint ([`Cyclic::stale_cycles`]): a lost frame
/// now and then leaves one joint one cycle on stale feedback — at 5 % random frame loss a given
/// joint misses ten in a row with probability ≈ 0.1¹⁰ (its frame or the SYNC lost), never in
/// practice — while feedback that is late every cycle (a bus slower than the rate, a delayed
/// medium) stops the arm within 10 periods instead of letting the controller drive it on stale
/// measurements until a joint limit trips. (Counting incomplete *cycles* instead made a 7-joint
/// arm at 5 % loss stop every few minutes: a cycle is then incomplete with probability 0.34.)
pub const LATE_CYCLES_LIMIT: u32 = 10;

impl core::fmt::Display for Event {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Event::Lost { module, serial, cycles } => write!(f, "module {} (serial {serial:#010x}) lost: no feedback or heartbeat for {cycles} cycle(s) (unplugged, powered off or bus-off)", module + 1),
            Event::Appeared { behind } => write!(f, "a module was plugged in behind module {}", behind + 1),
            Event::Rebooted { module } => write!(f, "module {} rebooted", module + 1),
            Event::Emergency { module, node, code, info, .. } if is_drive_fault(*code) => {
                let kind = if ErrorCode(*code) == ErrorCode::ENCODER { "sensor" } else { "drive" };
                write!(f, "module {} joint {} {kind} fault: {} (emergency {code:#06x} from node {node})", module.saturating_add(1), (info >> 24) + 1, error_name(*code))
            }
            Event::Emergency { module, node, code, info, .. } if ErrorCode(*code) == ErrorCode::LIMIT => {
                // The firmware's info: the joint in bits 24–31, its position in 24-bit counts below.
                let counts = ((info << 8) as i32) >> 8;
                write!(f, "module {} joint {} left its position/velocity limits at {:.4} rad: quick stop (emergency {code:#06x} from node {node})", module.saturating_add(1), (info >> 24) + 1, counts as f64 * protocol::can::cyclic::POSITION_LSB)
            }
            Event::Emergency { module, node, code, register, .. } => write!(f, "emergency from module {} (node {node}): code {code:#06x} ({}), register {register:#04x}", module + 1, error_name(*code)),
            Event::DriveDisabled { joint, state } => write!(f, "joint {} drive left operation: {state:?}", joint + 1),
            Event::FeedbackLate { cycles, deadline_us } => write!(f, "a joint's feedback missed the {deadline_us} µs deadline in {cycles} consecutive cycles: stopped rather than control on stale measurements"),
        }
    }
}

/// Whether emergency `code` is a fault of one joint's power stage or sensors that latched its
/// module's drive fault: over-temperature, over-current, encoder (protocol `nmt::ErrorCode`; the
/// joint is in bits 24–31 of the info). Its [`Event::Emergency`] reads "module M joint J drive
/// fault: over-temperature" (M 1-based in chain order as `modrob discover` lists, J 1-based among
/// the module's joints).
pub fn is_drive_fault(code: u16) -> bool {
    matches!(ErrorCode(code), ErrorCode::TEMPERATURE | ErrorCode::OVERCURRENT | ErrorCode::ENCODER)
}

/// Name of an emergency code (protocol `nmt::ErrorCode`).
pub fn error_name(code: u16) -> &'static str {
    match ErrorCode(code) {
        ErrorCode::NO_ERROR => "no error",
        ErrorCode::GENERIC => "generic",
        ErrorCode::OVERCURRENT => "over-current",
        ErrorCode::OVERVOLTAGE => "over-voltage",
        ErrorCode::TEMPERATURE => "over-temperature",
        ErrorCode::STORAGE => "storage",
        ErrorCode::RECORD_INVALID => "record invalid",
        ErrorCode::ENCODER => "encoder",
        ErrorCode::CAN_OVERRUN => "CAN overrun",
        ErrorCode::CAN_PASSIVE => "CAN error passive",
        ErrorCode::HEARTBEAT_LOST => "host heartbeat lost",
        ErrorCode::BUS_OFF_RECOVERED => "recovered from bus-off",
        ErrorCode::COMMAND_TIMEOUT => "command watchdog",
        ErrorCode::HOLD_EXPIRED => "hold time of a brake-less joint expired (zero torque)",
        ErrorCode::LIMIT => "position/velocity limit",
        _ => "unknown",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drive_fault_emergency_names_module_1_based_joint_and_cause() {
        let e =
            |code: ErrorCode, info: u32| Event::Emergency { module: 2, node: 5, code: code.0, register: 0x09, info };
        assert!(e(ErrorCode::TEMPERATURE, 1 << 24)
            .to_string()
            .starts_with("module 3 joint 2 drive fault: over-temperature"));
        assert!(e(ErrorCode::OVERCURRENT, 0).to_string().starts_with("module 3 joint 1 drive fault: over-current"));
        assert!(e(ErrorCode::ENCODER, 0).to_string().starts_with("module 3 joint 1 sensor fault: encoder"));
        // Other emergencies keep their form.
        let t = e(ErrorCode::COMMAND_TIMEOUT, 5).to_string();
        assert!(t.starts_with("emergency from module 3 (node 5): code 0x8250 (command watchdog)"), "{t}");
        assert!(!is_drive_fault(ErrorCode::LIMIT.0) && is_drive_fault(ErrorCode::ENCODER.0));
        // A limit quick stop: joint 2 at −1.5 rad, as the firmware packs it (24-bit counts).
        let counts = (-1.5 / protocol::can::cyclic::POSITION_LSB) as i32 as u32 & 0x00FF_FFFF;
        let t = e(ErrorCode::LIMIT, 1 << 24 | counts).to_string();
        assert!(t.starts_with("module 3 joint 2 left its position/velocity limits at -1.5000 rad"), "{t}");
    }
}
