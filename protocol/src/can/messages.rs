//! The table of every message of the protocol as it appears in `protocol/modrob.dbc`.

use super::signal::Signal;
/// Who sends a message (DBC node names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sender {
    /// The coordinator, DBC node `Host`.
    Host,
    /// A module, DBC node `Module`.
    Module,
}

/// A message of the identifier plan as it appears in the DBC file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageDef {
    /// DBC name; per-node messages get the suffix `_N<n>`.
    pub name: &'static str,
    /// Identifier, or the base identifier when `per_node` (node `n` uses `id + n`).
    pub id: u16,
    /// One message per node address `1..=MAX_NODES`.
    pub per_node: bool,
    /// Payload, bytes (DBC DLC): every frame on the identifier has exactly this length.
    pub len: u8,
    /// Sent as a CAN FD frame.
    pub fd: bool,
    /// Sender.
    pub sender: Sender,
    /// Its signals.
    pub signals: &'static [Signal],
}

use super::{cyclic, discovery, ids, nmt, transfer};

const FD_COMMAND_SIGNALS: &[Signal] = &cyclic::FD_COMMAND_SIGNALS;

/// The FD command frame of size `ids::COMMAND_FD_LENS[k]` (identifier `COMMAND_FD + k`): one
/// message per size, the set-points of joints `0 .. len/2`.
const fn cmd_fd(name: &'static str, k: usize) -> MessageDef {
    let len = ids::COMMAND_FD_LENS[k];
    MessageDef {
        name,
        id: ids::COMMAND_FD + k as u16,
        per_node: false,
        len,
        // As the host sends it: an FD frame only when it needs more than 8 bytes.
        fd: len > 8,
        sender: Sender::Host,
        signals: FD_COMMAND_SIGNALS.split_at(len as usize / 2).0,
    }
}

/// Every message of the protocol (cyclic and management), in identifier order.
pub const MESSAGES: &[MessageDef] = &[
    MessageDef {
        name: "NMT",
        id: ids::NMT,
        per_node: false,
        len: 2,
        fd: false,
        sender: Sender::Host,
        signals: &nmt::NMT_SIGNALS,
    },
    MessageDef {
        name: "SYNC",
        id: ids::SYNC,
        per_node: false,
        len: 1,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::SYNC_SIGNALS,
    },
    MessageDef {
        name: "EMCY",
        id: ids::EMCY_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Module,
        signals: &nmt::EMCY_SIGNALS,
    },
    MessageDef {
        name: "CMD0",
        id: ids::COMMAND_BASE,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[0],
    },
    MessageDef {
        name: "CMD1",
        id: ids::COMMAND_BASE + 1,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[1],
    },
    MessageDef {
        name: "CMD2",
        id: ids::COMMAND_BASE + 2,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[2],
    },
    MessageDef {
        name: "CMD3",
        id: ids::COMMAND_BASE + 3,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[3],
    },
    MessageDef {
        name: "CMD4",
        id: ids::COMMAND_BASE + 4,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[4],
    },
    MessageDef {
        name: "CMD5",
        id: ids::COMMAND_BASE + 5,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[5],
    },
    MessageDef {
        name: "CMD6",
        id: ids::COMMAND_BASE + 6,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[6],
    },
    MessageDef {
        name: "CMD7",
        id: ids::COMMAND_BASE + 7,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::CLASSIC_COMMAND_SIGNALS[7],
    },
    cmd_fd("CMD_FD2", 0),
    cmd_fd("CMD_FD4", 1),
    cmd_fd("CMD_FD6", 2),
    cmd_fd("CMD_FD8", 3),
    cmd_fd("CMD_FD12", 4),
    cmd_fd("CMD_FD16", 5),
    cmd_fd("CMD_FD20", 6),
    cmd_fd("CMD_FD24", 7),
    cmd_fd("CMD_FD32", 8),
    cmd_fd("CMD_FD48", 9),
    cmd_fd("CMD_FD64", 10),
    MessageDef {
        name: "FEEDBACK",
        id: ids::FEEDBACK_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Module,
        signals: &cyclic::FEEDBACK_SIGNALS,
    },
    MessageDef {
        name: "ELASTIC_FEEDBACK",
        id: ids::ELASTIC_FEEDBACK_BASE,
        per_node: true,
        len: cyclic::ELASTIC_FEEDBACK_LEN as u8,
        fd: true,
        sender: Sender::Module,
        signals: &cyclic::ELASTIC_FEEDBACK_SIGNALS,
    },
    MessageDef {
        name: "DRIVE_ALL",
        id: ids::DRIVE_CONTROL_BASE,
        per_node: false,
        len: 1,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::DRIVE_CONTROL_SIGNALS,
    },
    MessageDef {
        name: "DRIVE",
        id: ids::DRIVE_CONTROL_BASE,
        per_node: true,
        len: 1,
        fd: false,
        sender: Sender::Host,
        signals: &cyclic::DRIVE_CONTROL_SIGNALS,
    },
    MessageDef {
        name: "MOTOR_FEEDBACK",
        id: ids::MOTOR_FEEDBACK_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Module,
        signals: &cyclic::MOTOR_FEEDBACK_SIGNALS,
    },
    MessageDef {
        name: "UP_SEG",
        id: ids::UPLOAD_SEGMENT_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Module,
        signals: &transfer::SEGMENT_SIGNALS,
    },
    MessageDef {
        name: "XFER_RSP",
        id: ids::RESPONSE_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Module,
        signals: &transfer::RESPONSE_SIGNALS,
    },
    MessageDef {
        name: "XFER_REQ",
        id: ids::REQUEST_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &transfer::REQUEST_SIGNALS,
    },
    MessageDef {
        name: "DOWN_SEG",
        id: ids::DOWNLOAD_SEGMENT_BASE,
        per_node: true,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &transfer::SEGMENT_SIGNALS,
    },
    MessageDef {
        name: "HEARTBEAT",
        id: ids::HEARTBEAT_BASE,
        per_node: true,
        len: 2,
        fd: false,
        sender: Sender::Module,
        signals: &nmt::HEARTBEAT_SIGNALS,
    },
    MessageDef {
        name: "DISC_RSP",
        id: ids::DISCOVERY_REPLY,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Module,
        signals: &discovery::REPLY_SIGNALS,
    },
    MessageDef {
        name: "DISC_CMD",
        id: ids::DISCOVERY_COMMAND,
        per_node: false,
        len: 8,
        fd: false,
        sender: Sender::Host,
        signals: &discovery::COMMAND_SIGNALS,
    },
];

#[cfg(test)]
mod tests {
    use super::super::signal::Mux;
    use super::*;

    #[test]
    fn message_signals_fit_their_payload_and_do_not_overlap() {
        for m in MESSAGES {
            // Signals under different multiplexer values may share bits; check per mux value.
            for mux in 0..=255u16 {
                let mut used = [false; 512];
                for s in m.signals.iter() {
                    let present = match s.mux {
                        Mux::None | Mux::Switch => true,
                        Mux::Value(v) => v as u16 == mux,
                    };
                    if !present {
                        continue;
                    }
                    assert!(s.end_byte() <= m.len as usize, "{}.{}", m.name, s.name);
                    for b in s.start..s.start + s.len as u16 {
                        assert!(!used[b as usize], "{}.{} overlaps", m.name, s.name);
                        used[b as usize] = true;
                    }
                }
            }
        }
    }
}
