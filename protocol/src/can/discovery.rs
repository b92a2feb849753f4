//! Discovery in chain order over the daisy-chain enable line (in the spirit of CiA 305 LSS).
//!
//! Every module has an enable-in pin and one enable-out pin per output connector. At power-up only
//! the first module's enable-in is asserted (by the host); an unaddressed module (address 0)
//! answers discovery commands only while its enable-in is asserted. The host then, for k = 1, 2, …:
//!
//! 1. sends [`Command::Query`]; the one enabled unaddressed module answers [`Reply::Identify`]
//!    (serial, type id, number of output connectors); silence means the chain ends here;
//! 2. sends [`Command::Assign`] (that serial, address k, its first joint index f); the module
//!    stores both and answers [`Reply::AddressAck`] with its number of joints J (0..=[`MAX_UNITS`],
//!    the joint units of its record; 0 for a link module or without a valid record);
//! 3. sends [`Command::EnableSuccessor`] to module k for one output connector; the module asserts
//!    that connector's enable-out and answers [`Reply::Successor`] with the mask of connectors that
//!    sense a module behind them, so the host learns on which connector of a multi-connector link
//!    module the successor hangs (thesis §4.8.1, Tab. 4.1: the connector selects the kinematics).
//!
//! # Complex modules: several joints per module
//!
//! A module with J joint units (the two-axis modules of thesis §2.6.2) serves the **consecutive
//! joint indices** `f .. f + J` (its command slots, 4 per classic command frame by joint index,
//! all in the FD frame) and **occupies the J consecutive addresses** `k .. k + J`: joint `j` of the
//! module sends its feedback on `FEEDBACK_BASE + k + j` ([`super::ids`]). Every other per-node
//! identifier (heartbeat, emergency, drive control, transfer) uses the module's own address `k`
//! only. The host learns J from the acknowledgement and gives the next module the address
//! `k + max(J, 1)` and the first joint index `f + J` (a module without joints gets [`NO_JOINT`] or
//! the next free index; it occupies one address). So the bus carries at most [`MAX_NODES`]
//! addresses *and* joints together; joints whose address or index would exceed the plan are not
//! served (no feedback, no command) — the host must not assign such a chain.
//!
//! [`Command::Reset`] makes every module forget its address and release its enable-outs.
//!
//! Layout (8 bytes both ways): byte 0 command specifier (multiplexer), bytes 1–4 serial (u32 LE),
//! bytes 5–7 per command.

use super::cyclic::{exact, room};
use super::ids::NodeId;
#[cfg(doc)]
use super::ids::MAX_NODES;
use super::signal::Signal;
use super::FrameError;
use crate::MAX_UNITS;

/// Command slot value meaning "this module has no joint".
pub const NO_JOINT: u8 = 0xFF;

const CS: Signal = Signal::uint("Cs", 0, 8).switch();
const SERIAL_Q: Signal = Signal::uint("Serial", 8, 32).when(2);
const ADDR_A: Signal = Signal::uint("Address", 40, 8).when(2);
const SLOT_A: Signal = Signal::uint("FirstJoint", 48, 8).when(2);
const ADDR_E: Signal = Signal::uint("EnableAddress", 40, 8).when(3);
const CONN_E: Signal = Signal::uint("Connector", 48, 8).when(3);
// Query and Reset carry no field; their bytes 1–4 (zero, like the rest) are named only so that
// the DBC defines the multiplexer values 1 and 4 (a DBC tool rejects an undefined value).
const ZERO_Q: Signal = Signal::uint("QueryZero", 8, 32).when(1);
const ZERO_R: Signal = Signal::uint("ResetZero", 8, 32).when(4);
/// Discovery command signals.
pub const COMMAND_SIGNALS: [Signal; 8] = [CS, ZERO_Q, SERIAL_Q, ADDR_A, SLOT_A, ADDR_E, CONN_E, ZERO_R];

/// Host → modules (identifier 0x7E5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// "Enabled unaddressed module, identify yourself." (cs 1)
    Query,
    /// Assign `address` to the module with `serial`; `first_joint` is its first command slot or
    /// [`NO_JOINT`]. (cs 2)
    Assign { serial: u32, address: NodeId, first_joint: u8 },
    /// Module `address`: assert the enable-out of output `connector`. (cs 3)
    EnableSuccessor { address: NodeId, connector: u8 },
    /// All modules: forget the address, release enable-outs. (cs 4)
    Reset,
}

fn node(v: i64, field: &'static str) -> Result<NodeId, FrameError> {
    u8::try_from(v).ok().and_then(NodeId::new).ok_or(FrameError::Value { field })
}

fn zero_from(data: &[u8], from: usize) -> Result<(), FrameError> {
    if data[from..].iter().any(|&b| b != 0) {
        return Err(FrameError::Value { field: "reserved" });
    }
    Ok(())
}

impl Command {
    /// Parses an 8-byte discovery command; unused bytes must be zero.
    pub fn parse(data: &[u8]) -> Result<Command, FrameError> {
        exact(data, 8)?;
        match CS.get(data)? {
            1 => zero_from(data, 1).map(|_| Command::Query),
            2 => {
                zero_from(data, 7)?;
                Ok(Command::Assign {
                    serial: SERIAL_Q.get(data)? as u32,
                    address: node(ADDR_A.get(data)?, "Address")?,
                    first_joint: SLOT_A.get(data)? as u8,
                })
            }
            3 => {
                zero_from(data, 7)?;
                if data[1..5].iter().any(|&b| b != 0) {
                    return Err(FrameError::Value { field: "reserved" });
                }
                Ok(Command::EnableSuccessor {
                    address: node(ADDR_E.get(data)?, "EnableAddress")?,
                    connector: CONN_E.get(data)? as u8,
                })
            }
            4 => zero_from(data, 1).map(|_| Command::Reset),
            _ => Err(FrameError::Value { field: "Cs" }),
        }
    }
    /// Writes the payload, returns its length (8).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 8)?;
        match *self {
            Command::Query => CS.put(buf, 1)?,
            Command::Assign { serial, address, first_joint } => {
                CS.put(buf, 2)?;
                SERIAL_Q.put(buf, serial as i64)?;
                ADDR_A.put(buf, address.get() as i64)?;
                SLOT_A.put(buf, first_joint as i64)?;
            }
            Command::EnableSuccessor { address, connector } => {
                CS.put(buf, 3)?;
                ADDR_E.put(buf, address.get() as i64)?;
                CONN_E.put(buf, connector as i64)?;
            }
            Command::Reset => CS.put(buf, 4)?,
        }
        Ok(8)
    }
}

const RCS: Signal = Signal::uint("Cs", 0, 8).switch();
const R_SERIAL1: Signal = Signal::uint("Serial", 8, 32).when(0x11);
const R_TYPE: Signal = Signal::uint("TypeId", 40, 16).when(0x11);
const R_CONNS: Signal = Signal::uint("Outputs", 56, 8).when(0x11);
const R_SERIAL2: Signal = Signal::uint("AckSerial", 8, 32).when(0x12);
const R_ADDR2: Signal = Signal::uint("AckAddress", 40, 8).when(0x12);
const R_JOINTS2: Signal = Signal::uint("AckJoints", 48, 8).when(0x12);
const R_ADDR3: Signal = Signal::uint("SuccAddress", 40, 8).when(0x13);
const R_ENABLED: Signal = Signal::uint("EnabledConnector", 48, 8).when(0x13);
const R_OCCUPIED: Signal = Signal::uint("OccupiedMask", 56, 8).when(0x13);
/// Discovery reply signals.
pub const REPLY_SIGNALS: [Signal; 10] =
    [RCS, R_SERIAL1, R_TYPE, R_CONNS, R_SERIAL2, R_ADDR2, R_JOINTS2, R_ADDR3, R_ENABLED, R_OCCUPIED];

/// Module → host (identifier 0x7E4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    /// Answer to [`Command::Query`]: identity and number of output connectors (≥ 1). (cs 0x11)
    Identify { serial: u32, type_id: u16, outputs: u8 },
    /// Address stored; the module has `joints` joints (0..=[`MAX_UNITS`]) with the consecutive
    /// indices from the assigned first joint and occupies the addresses `address .. address +
    /// joints` for their feedback (see the module doc). (cs 0x12)
    AddressAck { serial: u32, address: NodeId, joints: u8 },
    /// Answer to [`Command::EnableSuccessor`]: the connector now enabled, and the bit mask of output
    /// connectors behind which a module is sensed (bit c = connector c). (cs 0x13)
    Successor { address: NodeId, enabled: u8, occupied: u8 },
}

impl Reply {
    /// Parses an 8-byte discovery reply; unused bytes must be zero.
    pub fn parse(data: &[u8]) -> Result<Reply, FrameError> {
        exact(data, 8)?;
        match RCS.get(data)? {
            0x11 => Ok(Reply::Identify {
                serial: R_SERIAL1.get(data)? as u32,
                type_id: R_TYPE.get(data)? as u16,
                outputs: R_CONNS.get(data)? as u8,
            }),
            0x12 => {
                zero_from(data, 7)?;
                let joints = R_JOINTS2.get(data)? as u8;
                if joints as usize > MAX_UNITS {
                    return Err(FrameError::Value { field: "AckJoints" });
                }
                Ok(Reply::AddressAck {
                    serial: R_SERIAL2.get(data)? as u32,
                    address: node(R_ADDR2.get(data)?, "AckAddress")?,
                    joints,
                })
            }
            0x13 => {
                if data[1..5].iter().any(|&b| b != 0) {
                    return Err(FrameError::Value { field: "reserved" });
                }
                Ok(Reply::Successor {
                    address: node(R_ADDR3.get(data)?, "SuccAddress")?,
                    enabled: R_ENABLED.get(data)? as u8,
                    occupied: R_OCCUPIED.get(data)? as u8,
                })
            }
            _ => Err(FrameError::Value { field: "Cs" }),
        }
    }
    /// Writes the payload, returns its length (8).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 8)?;
        match *self {
            Reply::Identify { serial, type_id, outputs } => {
                RCS.put(buf, 0x11)?;
                R_SERIAL1.put(buf, serial as i64)?;
                R_TYPE.put(buf, type_id as i64)?;
                R_CONNS.put(buf, outputs as i64)?;
            }
            Reply::AddressAck { serial, address, joints } => {
                if joints as usize > MAX_UNITS {
                    return Err(FrameError::Value { field: "AckJoints" });
                }
                RCS.put(buf, 0x12)?;
                R_SERIAL2.put(buf, serial as i64)?;
                R_ADDR2.put(buf, address.get() as i64)?;
                R_JOINTS2.put(buf, joints as i64)?;
            }
            Reply::Successor { address, enabled, occupied } => {
                RCS.put(buf, 0x13)?;
                R_ADDR3.put(buf, address.get() as i64)?;
                R_ENABLED.put(buf, enabled as i64)?;
                R_OCCUPIED.put(buf, occupied as i64)?;
            }
        }
        Ok(8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discovery_messages_have_the_documented_bytes() {
        let mut buf = [0u8; 8];
        let a = Command::Assign { serial: 0x0102_0304, address: NodeId::new(5).unwrap(), first_joint: 2 };
        a.emit(&mut buf).unwrap();
        assert_eq!(buf, [2, 4, 3, 2, 1, 5, 2, 0]);
        assert_eq!(Command::parse(&buf), Ok(a));
        let s = Reply::Successor { address: NodeId::new(5).unwrap(), enabled: 1, occupied: 0b10 };
        s.emit(&mut buf).unwrap();
        assert_eq!(buf, [0x13, 0, 0, 0, 0, 5, 1, 2]);
        assert_eq!(Reply::parse(&buf), Ok(s));
        let a = Reply::AddressAck { serial: 0x0102_0304, address: NodeId::new(5).unwrap(), joints: 2 };
        a.emit(&mut buf).unwrap();
        assert_eq!(buf, [0x12, 4, 3, 2, 1, 5, 2, 0]);
        assert_eq!(Reply::parse(&buf), Ok(a));
        assert!(Reply::parse(&[0x12, 4, 3, 2, 1, 5, 5, 0]).is_err(), "more joints than MAX_UNITS");
        assert!(Reply::AddressAck { serial: 1, address: NodeId::new(5).unwrap(), joints: 5 }.emit(&mut buf).is_err());
        // Address 0 cannot be assigned; unused bytes must be zero.
        assert!(Command::parse(&[2, 4, 3, 2, 1, 0, 2, 0]).is_err());
        assert!(Command::parse(&[1, 0, 0, 0, 0, 0, 0, 1]).is_err());
    }

    /// A chain walk as the host performs it, against a simulated chain: every reply the modules give
    /// is encoded and decoded, and the host learns the connector of each successor.
    #[test]
    fn chain_walk_assigns_addresses_in_order_and_reports_connectors() {
        // (serial, outputs, connector the next module hangs on, joints)
        let chain = [(100u32, 1u8, Some(0u8), 2u8), (200, 3, Some(2), 0), (300, 1, None, 1)];
        let mut found = heapless::Vec::<(u8, u32, Option<u8>, u8), 8>::new();
        let mut buf = [0u8; 8];
        let (mut k, mut first) = (1u8, 0u8);
        // `enabled`: index of the module whose enable-in is asserted and that has no address yet.
        for enabled in 0..8 {
            // Query: only the enabled unaddressed module answers.
            Command::Query.emit(&mut buf).unwrap();
            let Ok(Command::Query) = Command::parse(&buf) else { panic!() };
            let Some(&(serial, outputs, next, joints)) = chain.get(enabled) else { break };
            Reply::Identify { serial, type_id: 1, outputs }.emit(&mut buf).unwrap();
            let Reply::Identify { serial: s, outputs: o, .. } = Reply::parse(&buf).unwrap() else { panic!() };
            let address = NodeId::new(k).unwrap();
            Command::Assign { serial: s, address, first_joint: first }.emit(&mut buf).unwrap();
            assert!(matches!(Command::parse(&buf), Ok(Command::Assign { serial, .. }) if serial == s));
            Reply::AddressAck { serial: s, address, joints }.emit(&mut buf).unwrap();
            let Ok(Reply::AddressAck { joints: j, .. }) = Reply::parse(&buf) else { panic!() };
            // Try each output connector until one has a successor.
            let mut succ = None;
            for c in 0..o {
                Command::EnableSuccessor { address, connector: c }.emit(&mut buf).unwrap();
                let occupied = next.map_or(0, |n| 1u8 << n);
                Reply::Successor { address, enabled: c, occupied }.emit(&mut buf).unwrap();
                let Ok(Reply::Successor { occupied, .. }) = Reply::parse(&buf) else { panic!() };
                if occupied & (1 << c) != 0 {
                    succ = Some(c);
                    break;
                }
            }
            found.push((k, s, succ, first)).unwrap();
            // A J-joint module occupies J addresses and J joint indices.
            k += j.max(1);
            first += j;
            if succ.is_none() {
                break;
            }
        }
        assert_eq!(&found[..], &[(1, 100, Some(0), 0), (3, 200, Some(2), 2), (4, 300, None, 2)]);
    }
}
