//! CAN wire protocol of modrob (issue 4): what modules and coordinator say to each other.
//!
//! | module          | content                                                                 |
//! |-----------------|-------------------------------------------------------------------------|
//! | [`ids`]         | identifier plan (11-bit, CANopen-style `function + node`, 32 addresses)  |
//! | [`cyclic`]      | SYNC, command frames (4 joints per classic frame, all in one FD frame), feedback, motor feedback of elastic joints (two 8-byte frames classic, one 16-byte frame FD), CiA-402-like drive state machine |
//! | [`nmt`]         | NMT life cycle, boot-up/heartbeat (100 ms), emergency codes, receive acceptance table |
//! | [`discovery`]   | chain-order discovery over the daisy-chain enable line                   |
//! | [`transfer`]    | SDO-block-style record upload/download with CRC-32, abort codes, service mode |
//! | [`timing`]      | worst-case frame lengths (classic and FD) and the cycle budget           |
//! | [`signal`], [`messages`] | bit-field definitions shared by codecs and `protocol/modrob.dbc` |
//!
//! Every message has a *Repr* (a plain Rust value) with `parse(payload) -> Result<Repr,
//! FrameError>` and `emit(&self, buf) -> Result<len, FrameError>`; parsing is total on any bytes
//! and canonical (whatever parses re-emits to the same bytes, reserved bits must be zero).
//! [`Message`] dispatches any frame by its identifier.
//!
//! # Writing a node on top
//!
//! A module's firmware is a state machine over three states of this crate: its
//! [`nmt::NmtState`], its [`cyclic::DriveState`] and whether it is in service mode. On every
//! received frame: [`Message::parse`]; drop it unless [`nmt::accepts`] says the NMT state takes that
//! [`ids::IdKind`]; then NMT commands move the NMT state ([`nmt::NmtState::apply`]), drive controls
//! the drive state ([`cyclic::DriveState::apply`]), discovery and transfer requests are answered
//! per [`discovery`] and [`transfer`] ([`transfer::Reassembler`] and [`transfer::Segmenter`] do the
//! block bookkeeping). On SYNC `c` it samples its sensors, sends one [`cyclic::Feedback`] per joint
//! tagged `c mod 4` (an elastic joint follows it with its [`cyclic::MotorFeedback`], or on CAN FD
//! sends both sides in one [`cyclic::ElasticFeedback`] instead), and applies
//! the set-points it received during cycle `c − 1`; a cycle without a valid set-point for every
//! one of its joints (none received, or [`cyclic::SETPOINT_NONE`]) counts towards the command
//! watchdog. A module with J joint units serves J consecutive joint indices and
//! J consecutive feedback identifiers ([`discovery`], "Complex modules"). Any
//! fault goes through [`cyclic::DriveState::on_fault`] and an [`nmt::Emergency`].

pub mod cyclic;
pub mod discovery;
pub mod ids;
pub mod messages;
pub mod nmt;
pub mod signal;
pub mod timing;
pub mod transfer;

use ids::{IdKind, NodeId};

/// Why a payload is not a valid message (or a message cannot be emitted).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// Identifier not in the plan (see [`ids`]).
    UnknownId { id: u16 },
    /// Payload length not allowed for this message.
    Length { len: usize },
    /// A field holds a value that is not defined (or does not fit when emitting).
    Value { field: &'static str },
    /// Output buffer too small.
    BufferTooSmall,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::UnknownId { id } => write!(f, "identifier {id:#05x} is not in the modrob plan"),
            FrameError::Length { len } => write!(f, "payload length {len} not allowed for this message"),
            FrameError::Value { field } => write!(f, "field {field} holds an undefined value"),
            FrameError::BufferTooSmall => write!(f, "output buffer too small"),
        }
    }
}

/// Largest payload, bytes (CAN FD).
pub const MAX_PAYLOAD: usize = 64;

/// Any message of the protocol, with the node it comes from or goes to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Message {
    Nmt(nmt::NmtCommand),
    Sync(cyclic::Sync),
    Emergency(NodeId, nmt::Emergency),
    ClassicCommand(cyclic::ClassicCommand),
    FdCommand(cyclic::FdCommand),
    Feedback(NodeId, cyclic::Feedback),
    /// CAN FD: an elastic joint's feedback with its motor side (16 bytes).
    ElasticFeedback(NodeId, cyclic::ElasticFeedback),
    /// `None` = all nodes.
    DriveControl(Option<NodeId>, cyclic::DriveControl),
    MotorFeedback(NodeId, cyclic::MotorFeedback),
    UploadSegment(NodeId, transfer::Segment),
    Response(NodeId, transfer::Response),
    Request(NodeId, transfer::Request),
    DownloadSegment(NodeId, transfer::Segment),
    Heartbeat(NodeId, nmt::Heartbeat),
    DiscoveryReply(discovery::Reply),
    DiscoveryCommand(discovery::Command),
}

impl Message {
    /// Decodes a frame with 11-bit identifier `id` and payload `data`. Total: any input gives `Ok`
    /// or `Err`.
    pub fn parse(id: u16, data: &[u8]) -> Result<Message, FrameError> {
        let kind = ids::classify(id).ok_or(FrameError::UnknownId { id })?;
        Ok(match kind {
            IdKind::Nmt => Message::Nmt(nmt::NmtCommand::parse(data)?),
            IdKind::Sync => Message::Sync(cyclic::Sync::parse(data)?),
            IdKind::Emergency(n) => Message::Emergency(n, nmt::Emergency::parse(data)?),
            IdKind::Command(k) => Message::ClassicCommand(cyclic::ClassicCommand::parse(k, data)?),
            IdKind::CommandFd => {
                if ids::fd_command_len(id) != Some(data.len()) {
                    return Err(FrameError::Length { len: data.len() });
                }
                Message::FdCommand(cyclic::FdCommand::parse(data)?)
            }
            IdKind::Feedback(n) => Message::Feedback(n, cyclic::Feedback::parse(data)?),
            IdKind::ElasticFeedback(n) => Message::ElasticFeedback(n, cyclic::ElasticFeedback::parse(data)?),
            IdKind::DriveControl(n) => Message::DriveControl(n, cyclic::DriveControl::parse(data)?),
            IdKind::MotorFeedback(n) => Message::MotorFeedback(n, cyclic::MotorFeedback::parse(data)?),
            IdKind::UploadSegment(n) => Message::UploadSegment(n, transfer::Segment::parse(data)?),
            IdKind::Response(n) => Message::Response(n, transfer::Response::parse(data)?),
            IdKind::Request(n) => Message::Request(n, transfer::Request::parse(data)?),
            IdKind::DownloadSegment(n) => Message::DownloadSegment(n, transfer::Segment::parse(data)?),
            IdKind::Heartbeat(n) => Message::Heartbeat(n, nmt::Heartbeat::parse(data)?),
            IdKind::DiscoveryReply => Message::DiscoveryReply(discovery::Reply::parse(data)?),
            IdKind::DiscoveryCommand => Message::DiscoveryCommand(discovery::Command::parse(data)?),
        })
    }

    /// The frame identifier of this message.
    pub fn id(&self) -> u16 {
        let n = |n: &NodeId| n.get() as u16;
        match self {
            Message::Nmt(_) => ids::NMT,
            Message::Sync(_) => ids::SYNC,
            Message::Emergency(node, _) => ids::EMCY_BASE + n(node),
            Message::ClassicCommand(c) => ids::COMMAND_BASE + c.frame as u16,
            Message::FdCommand(c) => {
                timing::fd_padded_len(2 * c.setpoints.len()).and_then(ids::fd_command_id).unwrap_or(ids::COMMAND_FD)
            }
            Message::Feedback(node, _) => ids::FEEDBACK_BASE + n(node),
            Message::ElasticFeedback(node, _) => ids::ELASTIC_FEEDBACK_BASE + n(node),
            Message::DriveControl(node, _) => ids::DRIVE_CONTROL_BASE + node.as_ref().map_or(0, n),
            Message::MotorFeedback(node, _) => ids::MOTOR_FEEDBACK_BASE + n(node),
            Message::UploadSegment(node, _) => ids::UPLOAD_SEGMENT_BASE + n(node),
            Message::Response(node, _) => ids::RESPONSE_BASE + n(node),
            Message::Request(node, _) => ids::REQUEST_BASE + n(node),
            Message::DownloadSegment(node, _) => ids::DOWNLOAD_SEGMENT_BASE + n(node),
            Message::Heartbeat(node, _) => ids::HEARTBEAT_BASE + n(node),
            Message::DiscoveryReply(_) => ids::DISCOVERY_REPLY,
            Message::DiscoveryCommand(_) => ids::DISCOVERY_COMMAND,
        }
    }

    /// Encodes the payload into `buf`; returns `(identifier, payload length)`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<(u16, usize), FrameError> {
        let len = match self {
            Message::Nmt(m) => m.emit(buf)?,
            Message::Sync(m) => m.emit(buf)?,
            Message::Emergency(_, m) => m.emit(buf)?,
            Message::ClassicCommand(m) => m.emit(buf)?,
            Message::FdCommand(m) => m.emit(buf)?,
            Message::Feedback(_, m) => m.emit(buf)?,
            Message::ElasticFeedback(_, m) => m.emit(buf)?,
            Message::DriveControl(_, m) => m.emit(buf)?,
            Message::MotorFeedback(_, m) => m.emit(buf)?,
            Message::UploadSegment(_, m) | Message::DownloadSegment(_, m) => m.emit(buf)?,
            Message::Response(_, m) => m.emit(buf)?,
            Message::Request(_, m) => m.emit(buf)?,
            Message::Heartbeat(_, m) => m.emit(buf)?,
            Message::DiscoveryReply(m) => m.emit(buf)?,
            Message::DiscoveryCommand(m) => m.emit(buf)?,
        };
        Ok((self.id(), len))
    }
}

#[cfg(test)]
mod dbc_check;
#[cfg(test)]
mod proptests;
