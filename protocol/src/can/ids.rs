//! The identifier plan: 11-bit identifiers in the CANopen style `function | node` (CiA 301 §7.3.5
//! "predefined connection set"), so that the lower the identifier the higher the priority.
//!
//! Node addresses are `1..=MAX_NODES` ([`MAX_NODES`] = 32), assigned in chain order by discovery
//! ([`super::discovery`]); address 0 means "not yet assigned" (and, in NMT and drive control, "all
//! nodes"). A module with J joints (J ≥ 2, a complex module) occupies the J consecutive addresses
//! `a .. a + J` and sends the feedback of its joint `j` on `FEEDBACK_BASE + a + j`; it uses only its
//! own address `a` for everything else ([`super::discovery`], "Complex modules"). So every joint on
//! the bus has its own feedback identifier, and joints and joint-less modules share the 32
//! addresses.
//!
//! | identifier         | direction        | message                                    | bytes   |
//! |--------------------|------------------|--------------------------------------------|---------|
//! | `0x000`            | host → nodes     | NMT command ([`super::nmt::NmtCommand`])    | 2       |
//! | `0x080`            | host → all       | SYNC with cycle counter ([`super::cyclic::Sync`]) | 1 |
//! | `0x080 + n`        | node → host      | emergency ([`super::nmt::Emergency`])       | 8       |
//! | `0x100 + k`, k<8   | host → all       | classic command frame k, joints 4k…4k+3 ([`super::cyclic::ClassicCommand`]) | 8 |
//! | `0x108 + l`, l<11  | host → all       | CAN FD command frame, all joints ([`super::cyclic::FdCommand`]) | `COMMAND_FD_LENS[l]`, 2…64 |
//! | `0x180 + n`        | node → host      | feedback of one joint ([`super::cyclic::Feedback`]); joint j of module a: n = a + j | 8 |
//! | `0x1C0 + n`        | node → host      | CAN FD only: feedback of one elastic joint with its motor side ([`super::cyclic::ElasticFeedback`]); n as for `0x180 + n` | 16 |
//! | `0x200 + n`        | host → node(s)   | drive control ([`super::cyclic::DriveControl`]), `0x200` = all | 1 |
//! | `0x280 + n`        | node → host      | motor feedback of one elastic joint ([`super::cyclic::MotorFeedback`]); joint j of module a: n = a + j | 8 |
//! | `0x480 + n`        | node → host      | record upload segment ([`super::transfer::Segment`]) | 8 |
//! | `0x580 + n`        | node → host      | transfer/service response ([`super::transfer::Response`]) | 8 |
//! | `0x600 + n`        | host → node      | transfer/service request ([`super::transfer::Request`]) | 8 |
//! | `0x680 + n`        | host → node      | record download segment ([`super::transfer::Segment`]) | 8 |
//! | `0x700 + n`        | node → host      | heartbeat / boot-up ([`super::nmt::Heartbeat`]) | 2   |
//! | `0x7E4`            | node → host      | discovery reply ([`super::discovery::Reply`]) | 8     |
//! | `0x7E5`            | host → nodes     | discovery command ([`super::discovery::Command`]) | 8 |
//!
//! Every identifier has exactly one payload length (so that `protocol/modrob.dbc`, which can give
//! an identifier only one, describes the wire): short frames are padded, and the FD command frame,
//! whose length follows the number of joints, has one identifier per padded size.
//!
//! The 16-byte elastic feedback of CAN FD has an identifier range of its own (`0x1C0 + n`, the upper
//! half of the feedback's CANopen TPDO1 range, unused with 32 addresses) rather than sharing the
//! feedback's `0x180 + n`: an identifier that carried 8 bytes from a rigid joint and 16 from an
//! elastic one could not be described by the DBC, which gives an identifier one length.
//!
//! SYNC (0x080) and emergencies (0x081…) win arbitration over the cyclic commands, which win over
//! feedback (both forms); management traffic has the lowest priority and cannot delay the cycle by
//! more than one frame (non-preemptive blocking, Davis et al. 2007 §3). The one exception is drive
//! control (0x200…), which outranks the classic motor feedback of elastic joints (0x280…, the CANopen
//! TPDO2 range next to the feedback's TPDO1): the host sends it only on a state change (enable, quick
//! stop), and a quick stop should not wait behind sensor data anyway.

/// Highest node address (addresses are `1..=MAX_NODES`).
pub const MAX_NODES: usize = 32;

/// NMT command (host → nodes).
pub const NMT: u16 = 0x000;
/// SYNC (host → all).
pub const SYNC: u16 = 0x080;
/// Emergency base; node `n` sends on `EMCY_BASE + n`.
pub const EMCY_BASE: u16 = 0x080;
/// Command frame base; frame `k` is `COMMAND_BASE + k`.
pub const COMMAND_BASE: u16 = 0x100;
/// Number of command-frame identifiers (classic: 4 joints each, 32 joints).
pub const COMMAND_FRAMES: u16 = 8;
/// The CAN FD command frame carrying every joint: the first of its [`COMMAND_FD_LENS`]`.len()`
/// identifiers, one per padded payload size (a DBC, and so every tool that reads one, gives an
/// identifier exactly one length): the frame of size `COMMAND_FD_LENS[l]` is `COMMAND_FD + l`.
pub const COMMAND_FD: u16 = 0x108;
/// The payload sizes of the FD command frame, identifier `COMMAND_FD + index`: the even CAN FD
/// sizes, i.e. `2·N` set-points padded to the next FD size (N = 1…32 joints).
pub const COMMAND_FD_LENS: [u8; 11] = [2, 4, 6, 8, 12, 16, 20, 24, 32, 48, 64];

/// The FD command identifier of a padded payload of `len` bytes, `None` if `len` is not in
/// [`COMMAND_FD_LENS`].
pub fn fd_command_id(len: usize) -> Option<u16> {
    COMMAND_FD_LENS.iter().position(|&l| l as usize == len).map(|p| COMMAND_FD + p as u16)
}

/// The payload length of the FD command identifier `id`, `None` if `id` is not one.
pub fn fd_command_len(id: u16) -> Option<usize> {
    let k = id.checked_sub(COMMAND_FD)? as usize;
    COMMAND_FD_LENS.get(k).map(|&l| l as usize)
}
/// Feedback base; joint `j` of the module at address `a` sends on `FEEDBACK_BASE + a + j`.
pub const FEEDBACK_BASE: u16 = 0x180;
/// Elastic feedback base (CAN FD only, [`super::cyclic::ElasticFeedback`]); elastic joint `j` of
/// the module at address `a` sends on `ELASTIC_FEEDBACK_BASE + a + j` instead of its feedback and
/// motor-feedback frames.
pub const ELASTIC_FEEDBACK_BASE: u16 = 0x1C0;
/// Drive control base; `DRIVE_CONTROL_BASE` itself addresses every node.
pub const DRIVE_CONTROL_BASE: u16 = 0x200;
/// Motor feedback base (elastic joints only); joint `j` of the module at address `a` sends on
/// `MOTOR_FEEDBACK_BASE + a + j`.
pub const MOTOR_FEEDBACK_BASE: u16 = 0x280;
/// Record upload segments, node → host.
pub const UPLOAD_SEGMENT_BASE: u16 = 0x480;
/// Transfer/service responses, node → host.
pub const RESPONSE_BASE: u16 = 0x580;
/// Transfer/service requests, host → node.
pub const REQUEST_BASE: u16 = 0x600;
/// Record download segments, host → node.
pub const DOWNLOAD_SEGMENT_BASE: u16 = 0x680;
/// Heartbeat and boot-up base; node `n` sends on `HEARTBEAT_BASE + n`.
pub const HEARTBEAT_BASE: u16 = 0x700;
/// Discovery replies, node → host.
pub const DISCOVERY_REPLY: u16 = 0x7E4;
/// Discovery commands, host → nodes.
pub const DISCOVERY_COMMAND: u16 = 0x7E5;

/// A valid node address `1..=MAX_NODES`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

impl NodeId {
    /// `Some` if `n` is in `1..=MAX_NODES`.
    pub const fn new(n: u8) -> Option<NodeId> {
        if n >= 1 && n as usize <= MAX_NODES {
            Some(NodeId(n))
        } else {
            None
        }
    }
    /// The address as a number, `1..=MAX_NODES`.
    pub const fn get(self) -> u8 {
        self.0
    }
}

/// The kind of a frame identifier, as classified by [`classify`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdKind {
    Nmt,
    Sync,
    Emergency(NodeId),
    /// Classic command frame `k` (0..8).
    Command(u8),
    CommandFd,
    Feedback(NodeId),
    /// CAN FD feedback of the elastic joint with feedback identifier offset `n`, motor side
    /// included.
    ElasticFeedback(NodeId),
    /// `None` = all nodes.
    DriveControl(Option<NodeId>),
    /// Motor feedback of the elastic joint with feedback identifier offset `n`.
    MotorFeedback(NodeId),
    UploadSegment(NodeId),
    Response(NodeId),
    Request(NodeId),
    DownloadSegment(NodeId),
    Heartbeat(NodeId),
    DiscoveryReply,
    DiscoveryCommand,
}

fn node_in(id: u16, base: u16) -> Option<NodeId> {
    if id > base && id <= base + MAX_NODES as u16 {
        NodeId::new((id - base) as u8)
    } else {
        None
    }
}

/// Classifies an 11-bit identifier; `None` if it is not part of the plan.
pub fn classify(id: u16) -> Option<IdKind> {
    type Ctor = fn(NodeId) -> IdKind;
    let per_node: [(u16, Ctor); 10] = [
        (EMCY_BASE, IdKind::Emergency),
        (FEEDBACK_BASE, IdKind::Feedback),
        (ELASTIC_FEEDBACK_BASE, IdKind::ElasticFeedback),
        (DRIVE_CONTROL_BASE, |n| IdKind::DriveControl(Some(n))),
        (MOTOR_FEEDBACK_BASE, IdKind::MotorFeedback),
        (UPLOAD_SEGMENT_BASE, IdKind::UploadSegment),
        (RESPONSE_BASE, IdKind::Response),
        (REQUEST_BASE, IdKind::Request),
        (DOWNLOAD_SEGMENT_BASE, IdKind::DownloadSegment),
        (HEARTBEAT_BASE, IdKind::Heartbeat),
    ];
    match id {
        NMT => return Some(IdKind::Nmt),
        SYNC => return Some(IdKind::Sync),
        DRIVE_CONTROL_BASE => return Some(IdKind::DriveControl(None)),
        DISCOVERY_REPLY => return Some(IdKind::DiscoveryReply),
        DISCOVERY_COMMAND => return Some(IdKind::DiscoveryCommand),
        _ => {}
    }
    if (COMMAND_BASE..COMMAND_BASE + COMMAND_FRAMES).contains(&id) {
        return Some(IdKind::Command((id - COMMAND_BASE) as u8));
    }
    if fd_command_len(id).is_some() {
        return Some(IdKind::CommandFd);
    }
    per_node.iter().find_map(|&(base, f)| node_in(id, base).map(f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifier_plan_has_no_collisions_and_fits_11_bits() {
        let mut seen = [false; 0x800];
        let mut count = 0;
        for id in 0u16..0x800 {
            if classify(id).is_some() {
                count += 1;
                assert!(!seen[id as usize]);
                seen[id as usize] = true;
            }
        }
        // 5 singletons + 8 classic command frames + 11 FD command sizes + 10 per-node functions × MAX_NODES.
        assert_eq!(count, 5 + COMMAND_FRAMES as usize + COMMAND_FD_LENS.len() + 10 * MAX_NODES);
        assert_eq!(classify(0x1C1), Some(IdKind::ElasticFeedback(NodeId::new(1).unwrap())));
        assert_eq!(classify(0x1E0), Some(IdKind::ElasticFeedback(NodeId::new(32).unwrap())));
        assert_eq!((classify(0x1C0), classify(0x1E1)), (None, None));
        // The elastic feedback lies between feedback and drive control, clear of both.
        assert!(FEEDBACK_BASE + (MAX_NODES as u16) < ELASTIC_FEEDBACK_BASE);
        assert!(ELASTIC_FEEDBACK_BASE + (MAX_NODES as u16) < DRIVE_CONTROL_BASE);
        assert_eq!(classify(0x281), Some(IdKind::MotorFeedback(NodeId::new(1).unwrap())));
        assert_eq!(classify(0x2A0), Some(IdKind::MotorFeedback(NodeId::new(32).unwrap())));
        assert_eq!((classify(0x280), classify(0x2A1)), (None, None));
        // The motor range lies between drive control and the upload segments, clear of both.
        assert!(DRIVE_CONTROL_BASE + (MAX_NODES as u16) < MOTOR_FEEDBACK_BASE);
        assert!(MOTOR_FEEDBACK_BASE + (MAX_NODES as u16) < UPLOAD_SEGMENT_BASE);
        const { assert!(MAX_NODES >= 16) };
        assert_eq!(classify(0x181), Some(IdKind::Feedback(NodeId::new(1).unwrap())));
        assert_eq!(classify(0x180), None);
        assert_eq!(classify(0x180 + 33), None);
        assert_eq!(classify(0x080), Some(IdKind::Sync));
        assert_eq!(classify(0x0A0), Some(IdKind::Emergency(NodeId::new(32).unwrap())));
        assert_eq!(classify(0x107), Some(IdKind::Command(7)));
        assert_eq!(classify(0x108), Some(IdKind::CommandFd));
        assert_eq!(classify(0x112), Some(IdKind::CommandFd));
        assert_eq!(classify(0x113), None);
        assert!(COMMAND_FD + (COMMAND_FD_LENS.len() as u16) < FEEDBACK_BASE);
        assert!(NodeId::new(0).is_none() && NodeId::new(33).is_none());
    }

    #[test]
    fn every_even_fd_size_has_one_fd_command_identifier() {
        for len in (2..=64).step_by(2) {
            let id = fd_command_id(len);
            assert_eq!(id.is_some(), super::super::timing::fd_dlc(len).is_some(), "{len}");
            if let Some(id) = id {
                assert_eq!(fd_command_len(id), Some(len));
            }
        }
        assert_eq!((fd_command_id(12), fd_command_len(0x107), fd_command_len(0x113)), (Some(0x10C), None, None));
    }

    #[test]
    fn cyclic_traffic_outranks_management() {
        // Lower identifier wins arbitration: every cyclic id (SYNC, commands, feedback, motor
        // feedback) and every emergency must beat every management id except NMT and drive
        // control (which only the motor feedback yields to, see the module doc).
        let all = || (0u16..0x800).filter_map(|id| classify(id).map(|k| (id, k)));
        let cyclic = |k: &IdKind| {
            matches!(
                k,
                IdKind::Sync
                    | IdKind::Command(_)
                    | IdKind::CommandFd
                    | IdKind::Feedback(_)
                    | IdKind::ElasticFeedback(_)
                    | IdKind::MotorFeedback(_)
                    | IdKind::Emergency(_)
            )
        };
        let exempt = |k: &IdKind| matches!(k, IdKind::Nmt | IdKind::DriveControl(_));
        let worst_cyclic = all().filter(|(_, k)| cyclic(k)).map(|(id, _)| id).max().unwrap();
        let best_mgmt = all().filter(|(_, k)| !cyclic(k) && !exempt(k)).map(|(id, _)| id).min().unwrap();
        assert_eq!(worst_cyclic, MOTOR_FEEDBACK_BASE + MAX_NODES as u16);
        assert!(worst_cyclic < best_mgmt, "{worst_cyclic:#x} vs {best_mgmt:#x}");
        // Without the classic motor frames the old rule holds: feedback (the FD elastic form
        // included) beats drive control too.
        let worst_link = all().filter(|(_, k)| cyclic(k) && !matches!(k, IdKind::MotorFeedback(_))).map(|(id, _)| id);
        assert!(worst_link.max().unwrap() < DRIVE_CONTROL_BASE);
    }
}
