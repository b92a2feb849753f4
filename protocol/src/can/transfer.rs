//! Record upload/download: segmented block transfer in the style of CANopen SDO block transfer
//! (CiA 301 §7.2.4.3.9–.15), with a CRC-32 ([`crate::record::RECORD_CRC`], ISO-HDLC) over the
//! whole transferred record, block acknowledgements and abort codes; and the service mode that
//! guards record writes.
//!
//! # Upload (module → host), pre-operational or operational
//!
//! ```text
//! host                                   module n
//!  ── Request::UploadInit{bs} (0x600+n) ──►
//!  ◄── Response::UploadInitAck{len, bs} ──     (bs ≤ requested)
//!  ── Request::BlockAck{ack 0, bs} ───────►   "start"
//!  ◄── Segment seq 1..=bs (0x480+n) ───────   7 data bytes each, last segment flagged (and
//!                                             zero-padded: every segment frame is 8 bytes)
//!  ── Request::BlockAck{ack, bs} ─────────►   ack = last in-order seq; resend from ack+1
//!  …                                          (seq restarts at 1 in every block)
//!  ◄── Response::UploadEnd{crc} ───────────   after the acknowledged last segment
//! ```
//!
//! # Service mode: challenge–response (host → module)
//!
//! A record write needs service mode, and service mode needs proof that the tool knows the
//! module's secret key ([`crate::auth`]: key derivation, tag). Never while operational or under
//! torque ([`service_unlock_allowed`]).
//!
//! ```text
//!  ── Request::ServiceChallenge{op} ──────►   op = AuthOp::RecordWrite (1)
//!                                             module: counter += 1, written to flash FIRST
//!  ◄── Response::Challenge{part 0..=2} ────   3 frames: the 16-byte nonce, counter ‖ uid
//!  ── Request::ServiceUnlock{part 0..=2} ─►   3 frames: the 16-byte tag (HMAC-SHA256, left 128 bits)
//!  ◄── Response::ServiceAck{Unlock, rev, crc}   or Abort{ACCESS | NO_CHALLENGE | SEQUENCE …}
//! ```
//!
//! Frame layout of both 3-frame messages (8 bytes, identifier `0x580 + n` / `0x600 + n`):
//!
//! ```text
//! byte 0   cmd: 0x53 Challenge (response) / 0x50 ServiceUnlock (request)
//! byte 1   part p = 0, 1, 2 (in this order)
//! 2..8     bytes 6p .. 6p+6 of the 16-byte nonce / tag; part 2 carries bytes 12..16 in its
//!          bytes 2..6, bytes 6 and 7 zero
//! ```
//!
//! Rules of the module (firmware `node::service`):
//!
//! * Each challenge is a fresh nonce: the persistent counter is incremented and written to flash
//!   before any nonce frame is sent (a write failure aborts with `STORE`, no nonce goes out), so a
//!   power cycle never reuses one. The counter never wraps (at `u32::MAX`: `STATE` forever).
//! * A nonce is single-use: the third answer part (right or wrong), an out-of-order part, a new
//!   challenge request, a lock or any reset consume it. An answer without an outstanding nonce
//!   (e.g. a replay of a captured exchange) is refused with [`AbortCode::NO_CHALLENGE`] at its
//!   part 0 (parts 1 and 2 without a challenge are dropped silently); an out-of-order part with
//!   [`AbortCode::SEQUENCE`].
//! * A wrong tag is [`AbortCode::ACCESS`]; wrong tags and answers without a challenge count as
//!   failures. After [`BACKOFF_AFTER`] consecutive failures the module refuses challenges with
//!   [`AbortCode::backoff`]`(s)` (retry after s seconds) for `BACKOFF_BASE_S · 2^(f − 3)` s,
//!   f the consecutive failures, capped at [`BACKOFF_MAX_S`], measured on the node's clock. A
//!   successful unlock resets f. (A real power cycle resets it too; NMT reset does not.)
//! * A module without a provisioned key refuses challenges with [`AbortCode::NO_KEY`]. Its first
//!   key is written only by the factory / first-boot path into its flash, never over the bus.
//!
//! # Download (host → module), only in service mode
//!
//! ```text
//!  (service mode unlocked as above)
//!  ── Request::DownloadInit{len, bs} ─────►
//!  ◄── Response::DownloadInitAck{bs} ──────
//!  ── Segment seq 1..=bs (0x680+n) ───────►
//!  ◄── Response::BlockAck{ack, bs} ────────   …
//!  ── Request::DownloadEnd{crc} ──────────►   module checks CRC, decodes and validates
//!  ◄── Response::DownloadEndAck{crc} ──────   (staged, not yet in flash)
//!  ── Request::ServiceCommit{crc} ────────►   module writes flash, re-reads it
//!  ◄── Response::ServiceAck{Commit, rev, crc}  crc of the record read back from flash
//!  (host uploads the record again and compares: read-back)
//!  ── Request::ServiceLock ───────────────►
//!  ◄── Response::ServiceAck{Lock, rev, crc}
//! ```
//!
//! Either side may send `Abort{code}` at any time; the transfer is then void.

use super::cyclic::{exact, room, DriveState};
use super::nmt::NmtState;
use super::signal::Signal;
use super::FrameError;
use crate::auth::{AuthOp, NONCE_LEN, TAG_LEN};
use crate::record::RECORD_CRC;
use heapless::Vec;

/// Data bytes per segment.
pub const SEGMENT_DATA: usize = 7;
/// Largest block size (segments per block), CiA 301.
pub const MAX_BLOCK_SIZE: u8 = 127;
/// Block size a module offers by default.
pub const DEFAULT_BLOCK_SIZE: u8 = 32;
/// Frames of a challenge or of an answer (module docs, "Service mode").
pub const AUTH_PARTS: u8 = 3;
/// Nonce or tag bytes per challenge / answer frame.
pub const PART_BYTES: usize = 6;
/// Consecutive failed answers after which the module backs off.
pub const BACKOFF_AFTER: u32 = 3;
/// First back-off period, s.
pub const BACKOFF_BASE_S: u32 = 1;
/// Longest back-off period, s.
pub const BACKOFF_MAX_S: u32 = 1024;

/// The back-off period after `failures` consecutive failed answers, s (0 below [`BACKOFF_AFTER`]):
/// `BACKOFF_BASE_S · 2^(failures − BACKOFF_AFTER)`, at most [`BACKOFF_MAX_S`].
pub fn backoff_s(failures: u32) -> u32 {
    if failures < BACKOFF_AFTER {
        return 0;
    }
    let e = (failures - BACKOFF_AFTER).min(31);
    BACKOFF_BASE_S.saturating_mul(1u32 << e).min(BACKOFF_MAX_S)
}

/// The 16-byte nonce or tag cut into its [`AUTH_PARTS`] frames of [`PART_BYTES`] (the last one
/// zero-padded).
pub fn split_parts(bytes: &[u8; 16]) -> [[u8; PART_BYTES]; AUTH_PARTS as usize] {
    let mut out = [[0u8; PART_BYTES]; AUTH_PARTS as usize];
    for (i, b) in bytes.iter().enumerate() {
        out[i / PART_BYTES][i % PART_BYTES] = *b;
    }
    out
}

/// Puts part `part` (0-based) into the 16-byte buffer `into`; bytes past 16 are dropped (they are
/// zero: [`Request::parse`] and [`Response::parse`] check it).
pub fn join_part(into: &mut [u8; 16], part: u8, data: &[u8; PART_BYTES]) {
    for (j, b) in data.iter().enumerate() {
        if let Some(slot) = into.get_mut(part as usize * PART_BYTES + j) {
            *slot = *b;
        }
    }
}

const _: () = assert!(NONCE_LEN == 16 && TAG_LEN == 16 && AUTH_PARTS as usize * PART_BYTES >= 16);

/// Whether a module may enter service mode: pre-operational and drive without torque (switch-on
/// disabled, or fault — a bad record must be repairable). Never while operational.
pub fn service_unlock_allowed(nmt: NmtState, drive: DriveState) -> bool {
    nmt == NmtState::PreOperational && matches!(drive, DriveState::SwitchOnDisabled | DriveState::Fault)
}

/// CRC-32 of a transferred record (the same CRC as the record trailer, over all bytes).
pub fn transfer_crc(bytes: &[u8]) -> u32 {
    RECORD_CRC.checksum(bytes)
}

/// Abort code (CiA 301 Tab. 22 values). A newtype so that unknown codes still decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct AbortCode(pub u32);

impl AbortCode {
    /// Timeout.
    pub const TIMEOUT: AbortCode = AbortCode(0x0504_0000);
    /// Command specifier not valid or unknown.
    pub const UNKNOWN_COMMAND: AbortCode = AbortCode(0x0504_0001);
    /// Invalid block size.
    pub const BLOCK_SIZE: AbortCode = AbortCode(0x0504_0002);
    /// Invalid sequence number.
    pub const SEQUENCE: AbortCode = AbortCode(0x0504_0003);
    /// CRC error.
    pub const CRC: AbortCode = AbortCode(0x0504_0004);
    /// Out of memory (record larger than the module can hold).
    pub const OUT_OF_MEMORY: AbortCode = AbortCode(0x0504_0005);
    /// Wrong answer: the service-mode tag does not verify with the module key.
    pub const ACCESS: AbortCode = AbortCode(0x0601_0000);
    /// Write attempted outside service mode.
    pub const READ_ONLY: AbortCode = AbortCode(0x0601_0002);
    /// Length does not match.
    pub const LENGTH: AbortCode = AbortCode(0x0607_0010);
    /// Record decodes but fails validation.
    pub const INVALID_RECORD: AbortCode = AbortCode(0x0609_0030);
    /// Flash write or read-back failed.
    pub const STORE: AbortCode = AbortCode(0x0800_0020);
    /// Not allowed in the present state (e.g. unlock while operational).
    pub const STATE: AbortCode = AbortCode(0x0800_0022);
    /// No module key provisioned: service mode cannot be unlocked (CiA "no data available").
    pub const NO_KEY: AbortCode = AbortCode(0x0800_0024);
    /// modrob: an answer without an outstanding challenge (nonce already used — a replay — or
    /// never issued).
    pub const NO_CHALLENGE: AbortCode = AbortCode(0x0F00_0001);
    /// modrob: base of the back-off codes, `BACKOFF | seconds` ([`AbortCode::backoff`]).
    pub const BACKOFF: AbortCode = AbortCode(0x0F01_0000);

    /// Challenges refused for another `s` seconds (saturated at 65535) after repeated failures.
    pub const fn backoff(s: u32) -> AbortCode {
        AbortCode(Self::BACKOFF.0 | if s > 0xFFFF { 0xFFFF } else { s })
    }
    /// The seconds of a back-off code, `None` for any other code.
    pub const fn backoff_remaining_s(self) -> Option<u32> {
        if self.0 & 0xFFFF_0000 == Self::BACKOFF.0 {
            Some(self.0 & 0xFFFF)
        } else {
            None
        }
    }
}

const SEQ: Signal = Signal::uint("Seq", 0, 7);
const LAST: Signal = Signal::uint("Last", 7, 1);
const D: [Signal; 7] = [
    Signal::uint("D0", 8, 8),
    Signal::uint("D1", 16, 8),
    Signal::uint("D2", 24, 8),
    Signal::uint("D3", 32, 8),
    Signal::uint("D4", 40, 8),
    Signal::uint("D5", 48, 8),
    Signal::uint("D6", 56, 8),
];
/// Segment signals (upload and download).
pub const SEGMENT_SIGNALS: [Signal; 9] = [SEQ, LAST, D[0], D[1], D[2], D[3], D[4], D[5], D[6]];

/// One segment (identifier `0x480 + n` upload, `0x680 + n` download): byte 0 = `seq | last << 7`,
/// then 1–7 data bytes; a segment that is not the last carries 7.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Segment {
    /// Sequence number in its block, `1..=MAX_BLOCK_SIZE`.
    pub seq: u8,
    /// Last segment of the transfer.
    pub last: bool,
    pub data: Vec<u8, SEGMENT_DATA>,
}

impl Segment {
    /// Parses a segment payload (8 bytes; a last segment's data includes its zero padding, see
    /// [`Segment::record_bytes`]).
    pub fn parse(data: &[u8]) -> Result<Segment, FrameError> {
        exact(data, 1 + SEGMENT_DATA)?;
        let seq = SEQ.get(data)? as u8;
        let last = LAST.get(data)? == 1;
        if seq == 0 {
            return Err(FrameError::Value { field: "Seq" });
        }
        let payload = Vec::from_slice(&data[1..]).map_err(|_| FrameError::Length { len: data.len() })?;
        Ok(Segment { seq, last, data: payload })
    }
    /// Writes the payload, returns its length: always 8 (a DBC gives an identifier one length),
    /// a short last segment padded with zeros (the receiver knows the record length from the
    /// init, as in CiA 301 block transfer, and takes [`Segment::record_bytes`]).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        if self.seq == 0 || self.seq > MAX_BLOCK_SIZE {
            return Err(FrameError::Value { field: "Seq" });
        }
        if self.data.is_empty() || (!self.last && self.data.len() != SEGMENT_DATA) {
            return Err(FrameError::Value { field: "data" });
        }
        room(buf, 1 + SEGMENT_DATA)?;
        let len = 1 + self.data.len();
        SEQ.put(buf, self.seq as i64)?;
        LAST.put(buf, self.last as i64)?;
        buf[1..len].copy_from_slice(&self.data);
        Ok(1 + SEGMENT_DATA)
    }
    /// The bytes of a record of `len` bytes that this segment carries when `received` bytes came
    /// before it: all 7 of a segment that is not the last (it must leave some), the rest of the
    /// record from the last one (its padding must be zero); `None` if the lengths disagree.
    pub fn record_bytes(&self, received: usize, len: usize) -> Option<&[u8]> {
        let rest = len.checked_sub(received)?;
        if self.last {
            let (bytes, pad) = self.data.split_at_checked(rest)?;
            (rest > 0 && pad.iter().all(|&b| b == 0)).then_some(bytes)
        } else {
            (self.data.len() == SEGMENT_DATA && rest > SEGMENT_DATA).then_some(&self.data[..])
        }
    }
}

/// The service-mode operation a [`Response::ServiceAck`] confirms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServiceOp {
    Unlock = 0x50,
    Commit = 0x51,
    Lock = 0x52,
}

const Q_CMD: Signal = Signal::uint("Cmd", 0, 8).switch();
const Q_UP_BS: Signal = Signal::uint("UpBlockSize", 8, 8).when(0x10);
const Q_DN_BS: Signal = Signal::uint("DownBlockSize", 8, 8).when(0x20);
const Q_DN_LEN: Signal = Signal::uint("DownLength", 16, 16).when(0x20).scaled(1.0, "B");
const Q_ACK_SEQ: Signal = Signal::uint("AckSeq", 8, 8).when(0x30);
const Q_ACK_BS: Signal = Signal::uint("AckBlockSize", 16, 8).when(0x30);
const Q_END_CRC: Signal = Signal::uint("DownCrc", 32, 32).when(0x40);
const Q_UNLOCK_PART: Signal = Signal::uint("UnlockPart", 8, 8).when(0x50);
const Q_UNLOCK_A: Signal = Signal::uint("UnlockTagA", 16, 32).when(0x50);
const Q_UNLOCK_B: Signal = Signal::uint("UnlockTagB", 48, 16).when(0x50);
const Q_CHALLENGE_OP: Signal = Signal::uint("ChallengeOp", 8, 8).when(0x53);
const Q_COMMIT_CRC: Signal = Signal::uint("CommitCrc", 32, 32).when(0x51);
const Q_ABORT: Signal = Signal::uint("AbortCode", 32, 32).when(0x7F);
// ServiceLock carries no field; its (zero) bytes 4–7 are named only so that the DBC defines the
// multiplexer value 0x52 (a DBC tool rejects an undefined value).
const Q_LOCK_ZERO: Signal = Signal::uint("LockZero", 32, 32).when(0x52);
/// Request signals.
pub const REQUEST_SIGNALS: [Signal; 14] = [
    Q_CMD,
    Q_UP_BS,
    Q_DN_BS,
    Q_DN_LEN,
    Q_ACK_SEQ,
    Q_ACK_BS,
    Q_END_CRC,
    Q_UNLOCK_PART,
    Q_UNLOCK_A,
    Q_UNLOCK_B,
    Q_COMMIT_CRC,
    Q_LOCK_ZERO,
    Q_CHALLENGE_OP,
    Q_ABORT,
];

/// Host → module transfer and service requests (identifier `0x600 + n`, 8 bytes, byte 0 = command).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Start a record upload with at most `block_size` segments per block. (0x10)
    UploadInit { block_size: u8 },
    /// Start a record download of `len` bytes. (0x20)
    DownloadInit { len: u16, block_size: u8 },
    /// Upload: acknowledge segments `1..=ack_seq` of the block (0 = start / nothing), next block
    /// size. (0x30)
    BlockAck { ack_seq: u8, block_size: u8 },
    /// Download finished; CRC-32 of the whole record. (0x40)
    DownloadEnd { crc: u32 },
    /// Part `part` (0..=2) of the answer to the outstanding challenge: tag bytes
    /// `6·part..6·part+6` (part 2: bytes 12..16, then two zero bytes). (0x50)
    ServiceUnlock { part: u8, data: [u8; PART_BYTES] },
    /// Ask for a challenge nonce for `op`. (0x53)
    ServiceChallenge { op: AuthOp },
    /// Write the staged record, whose CRC-32 is `crc`, to flash. (0x51)
    ServiceCommit { crc: u32 },
    /// Leave service mode. (0x52)
    ServiceLock,
    /// Abort the transfer. (0x7F)
    Abort { code: AbortCode },
}

fn block_size(v: i64) -> Result<u8, FrameError> {
    if (1..=MAX_BLOCK_SIZE as i64).contains(&v) {
        Ok(v as u8)
    } else {
        Err(FrameError::Value { field: "BlockSize" })
    }
}

fn part(v: i64) -> Result<u8, FrameError> {
    if (0..AUTH_PARTS as i64).contains(&v) {
        Ok(v as u8)
    } else {
        Err(FrameError::Value { field: "Part" })
    }
}

/// The 6 data bytes of a challenge/answer frame; the last part's padding must be zero.
fn part_data(data: &[u8], p: u8) -> Result<[u8; PART_BYTES], FrameError> {
    let mut out = [0u8; PART_BYTES];
    out.copy_from_slice(&data[2..2 + PART_BYTES]);
    let first = p as usize * PART_BYTES;
    if out.iter().enumerate().any(|(j, &b)| first + j >= 16 && b != 0) {
        return Err(FrameError::Value { field: "padding" });
    }
    Ok(out)
}

fn put_part(buf: &mut [u8], p: u8, d: &[u8; PART_BYTES]) -> Result<(), FrameError> {
    part(p as i64)?;
    buf[1] = p;
    buf[2..2 + PART_BYTES].copy_from_slice(d);
    Ok(())
}

fn ack_seq(v: i64) -> Result<u8, FrameError> {
    if v <= MAX_BLOCK_SIZE as i64 {
        Ok(v as u8)
    } else {
        Err(FrameError::Value { field: "AckSeq" })
    }
}

/// Rejects payloads whose unused bits are not zero: a parsed value must re-emit to the same bytes.
fn canonical(data: &[u8], emitted: Result<usize, FrameError>, out: &[u8; 8]) -> Result<(), FrameError> {
    match emitted {
        Ok(8) if out[..] == data[..] => Ok(()),
        _ => Err(FrameError::Value { field: "reserved" }),
    }
}

impl Request {
    /// Parses an 8-byte request; unused bytes must be zero.
    pub fn parse(data: &[u8]) -> Result<Request, FrameError> {
        exact(data, 8)?;
        let r = match Q_CMD.get(data)? {
            0x10 => Request::UploadInit { block_size: block_size(Q_UP_BS.get(data)?)? },
            0x20 => {
                Request::DownloadInit { len: Q_DN_LEN.get(data)? as u16, block_size: block_size(Q_DN_BS.get(data)?)? }
            }
            0x30 => Request::BlockAck {
                ack_seq: ack_seq(Q_ACK_SEQ.get(data)?)?,
                block_size: block_size(Q_ACK_BS.get(data)?)?,
            },
            0x40 => Request::DownloadEnd { crc: Q_END_CRC.get(data)? as u32 },
            0x50 => {
                let p = part(Q_UNLOCK_PART.get(data)?)?;
                Request::ServiceUnlock { part: p, data: part_data(data, p)? }
            }
            0x53 => Request::ServiceChallenge {
                op: AuthOp::from_u8(Q_CHALLENGE_OP.get(data)? as u8)
                    .ok_or(FrameError::Value { field: "ChallengeOp" })?,
            },
            0x51 => Request::ServiceCommit { crc: Q_COMMIT_CRC.get(data)? as u32 },
            0x52 => Request::ServiceLock,
            0x7F => Request::Abort { code: AbortCode(Q_ABORT.get(data)? as u32) },
            _ => return Err(FrameError::Value { field: "Cmd" }),
        };
        let mut out = [0u8; 8];
        canonical(data, r.emit(&mut out), &out)?;
        Ok(r)
    }
    /// Writes the payload, returns its length (8).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 8)?;
        match *self {
            Request::UploadInit { block_size: bs } => {
                Q_CMD.put(buf, 0x10)?;
                Q_UP_BS.put(buf, block_size(bs as i64)? as i64)?;
            }
            Request::DownloadInit { len, block_size: bs } => {
                Q_CMD.put(buf, 0x20)?;
                Q_DN_BS.put(buf, block_size(bs as i64)? as i64)?;
                Q_DN_LEN.put(buf, len as i64)?;
            }
            Request::BlockAck { ack_seq: a, block_size: bs } => {
                Q_CMD.put(buf, 0x30)?;
                Q_ACK_SEQ.put(buf, ack_seq(a as i64)? as i64)?;
                Q_ACK_BS.put(buf, block_size(bs as i64)? as i64)?;
            }
            Request::DownloadEnd { crc } => {
                Q_CMD.put(buf, 0x40)?;
                Q_END_CRC.put(buf, crc as i64)?;
            }
            Request::ServiceUnlock { part: p, data } => {
                Q_CMD.put(buf, 0x50)?;
                buf[1..8].fill(0);
                put_part(buf, p, &data)?;
            }
            Request::ServiceChallenge { op } => {
                Q_CMD.put(buf, 0x53)?;
                Q_CHALLENGE_OP.put(buf, op as i64)?;
            }
            Request::ServiceCommit { crc } => {
                Q_CMD.put(buf, 0x51)?;
                Q_COMMIT_CRC.put(buf, crc as i64)?;
            }
            Request::ServiceLock => Q_CMD.put(buf, 0x52)?,
            Request::Abort { code } => {
                Q_CMD.put(buf, 0x7F)?;
                Q_ABORT.put(buf, code.0 as i64)?;
            }
        }
        Ok(8)
    }
}

const R_CMD: Signal = Signal::uint("Cmd", 0, 8).switch();
const R_UP_BS: Signal = Signal::uint("UpBlockSize", 8, 8).when(0x11);
const R_UP_LEN: Signal = Signal::uint("UpLength", 16, 16).when(0x11).scaled(1.0, "B");
const R_DN_BS: Signal = Signal::uint("DownBlockSize", 8, 8).when(0x21);
const R_ACK_SEQ: Signal = Signal::uint("AckSeq", 8, 8).when(0x31);
const R_ACK_BS: Signal = Signal::uint("AckBlockSize", 16, 8).when(0x31);
const R_UP_CRC: Signal = Signal::uint("UpCrc", 32, 32).when(0x41);
const R_DN_CRC: Signal = Signal::uint("DownCrc", 32, 32).when(0x42);
const R_SVC_OP: Signal = Signal::uint("ServiceOp", 8, 8).when(0x5F);
const R_SVC_REV: Signal = Signal::uint("Revision", 16, 16).when(0x5F);
const R_SVC_CRC: Signal = Signal::uint("RecordCrc", 32, 32).when(0x5F);
const R_CHALLENGE_PART: Signal = Signal::uint("ChallengePart", 8, 8).when(0x53);
const R_CHALLENGE_A: Signal = Signal::uint("NonceA", 16, 32).when(0x53);
const R_CHALLENGE_B: Signal = Signal::uint("NonceB", 48, 16).when(0x53);
const R_ABORT: Signal = Signal::uint("AbortCode", 32, 32).when(0x7F);
/// Response signals.
pub const RESPONSE_SIGNALS: [Signal; 15] = [
    R_CMD,
    R_UP_BS,
    R_UP_LEN,
    R_DN_BS,
    R_ACK_SEQ,
    R_ACK_BS,
    R_UP_CRC,
    R_DN_CRC,
    R_SVC_OP,
    R_SVC_REV,
    R_SVC_CRC,
    R_CHALLENGE_PART,
    R_CHALLENGE_A,
    R_CHALLENGE_B,
    R_ABORT,
];

/// Module → host transfer and service responses (identifier `0x580 + n`, 8 bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Response {
    /// Upload accepted: record of `len` bytes, `block_size` segments per block. (0x11)
    UploadInitAck { len: u16, block_size: u8 },
    /// Download accepted with `block_size`. (0x21)
    DownloadInitAck { block_size: u8 },
    /// Download: segments `1..=ack_seq` of the block received in order; next block size. (0x31)
    BlockAck { ack_seq: u8, block_size: u8 },
    /// Upload finished; CRC-32 of the whole record. (0x41)
    UploadEnd { crc: u32 },
    /// Download received, CRC matched, record decoded and validated; staged. (0x42)
    DownloadEndAck { crc: u32 },
    /// Service operation done: record revision and CRC-32 of the record now in flash. (0x5F)
    ServiceAck { op: ServiceOp, revision: u16, crc: u32 },
    /// Part `part` (0..=2) of the challenge nonce ([`crate::auth::Nonce`]): bytes
    /// `6·part..6·part+6` (part 2: bytes 12..16, then two zero bytes). (0x53)
    Challenge { part: u8, data: [u8; PART_BYTES] },
    /// Abort. (0x7F)
    Abort { code: AbortCode },
}

impl Response {
    /// Parses an 8-byte response; unused bytes must be zero.
    pub fn parse(data: &[u8]) -> Result<Response, FrameError> {
        exact(data, 8)?;
        let r = match R_CMD.get(data)? {
            0x11 => {
                Response::UploadInitAck { len: R_UP_LEN.get(data)? as u16, block_size: block_size(R_UP_BS.get(data)?)? }
            }
            0x21 => Response::DownloadInitAck { block_size: block_size(R_DN_BS.get(data)?)? },
            0x31 => Response::BlockAck {
                ack_seq: ack_seq(R_ACK_SEQ.get(data)?)?,
                block_size: block_size(R_ACK_BS.get(data)?)?,
            },
            0x41 => Response::UploadEnd { crc: R_UP_CRC.get(data)? as u32 },
            0x42 => Response::DownloadEndAck { crc: R_DN_CRC.get(data)? as u32 },
            0x5F => Response::ServiceAck {
                op: match R_SVC_OP.get(data)? {
                    0x50 => ServiceOp::Unlock,
                    0x51 => ServiceOp::Commit,
                    0x52 => ServiceOp::Lock,
                    _ => return Err(FrameError::Value { field: "ServiceOp" }),
                },
                revision: R_SVC_REV.get(data)? as u16,
                crc: R_SVC_CRC.get(data)? as u32,
            },
            0x53 => {
                let p = part(R_CHALLENGE_PART.get(data)?)?;
                Response::Challenge { part: p, data: part_data(data, p)? }
            }
            0x7F => Response::Abort { code: AbortCode(R_ABORT.get(data)? as u32) },
            _ => return Err(FrameError::Value { field: "Cmd" }),
        };
        let mut out = [0u8; 8];
        canonical(data, r.emit(&mut out), &out)?;
        Ok(r)
    }
    /// Writes the payload, returns its length (8).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, FrameError> {
        room(buf, 8)?;
        match *self {
            Response::Challenge { part: p, data } => {
                R_CMD.put(buf, 0x53)?;
                buf[1..8].fill(0);
                put_part(buf, p, &data)?;
            }
            Response::UploadInitAck { len, block_size: bs } => {
                R_CMD.put(buf, 0x11)?;
                R_UP_BS.put(buf, block_size(bs as i64)? as i64)?;
                R_UP_LEN.put(buf, len as i64)?;
            }
            Response::DownloadInitAck { block_size: bs } => {
                R_CMD.put(buf, 0x21)?;
                R_DN_BS.put(buf, block_size(bs as i64)? as i64)?;
            }
            Response::BlockAck { ack_seq: a, block_size: bs } => {
                R_CMD.put(buf, 0x31)?;
                R_ACK_SEQ.put(buf, ack_seq(a as i64)? as i64)?;
                R_ACK_BS.put(buf, block_size(bs as i64)? as i64)?;
            }
            Response::UploadEnd { crc } => {
                R_CMD.put(buf, 0x41)?;
                R_UP_CRC.put(buf, crc as i64)?;
            }
            Response::DownloadEndAck { crc } => {
                R_CMD.put(buf, 0x42)?;
                R_DN_CRC.put(buf, crc as i64)?;
            }
            Response::ServiceAck { op, revision, crc } => {
                R_CMD.put(buf, 0x5F)?;
                R_SVC_OP.put(buf, op as i64)?;
                R_SVC_REV.put(buf, revision as i64)?;
                R_SVC_CRC.put(buf, crc as i64)?;
            }
            Response::Abort { code } => {
                R_CMD.put(buf, 0x7F)?;
                R_ABORT.put(buf, code.0 as i64)?;
            }
        }
        Ok(8)
    }
}

/// Sender side of a block transfer: cuts `record` into segments block by block and moves on by
/// the receiver's acknowledgements (resending what was not acknowledged).
#[derive(Clone, Debug)]
pub struct Segmenter<'a> {
    record: &'a [u8],
    block_size: u8,
    /// Index of the first segment of the current block.
    base: usize,
}

impl<'a> Segmenter<'a> {
    /// A sender for `record` (1..=u16::MAX bytes) with `block_size` segments per block.
    pub fn new(record: &'a [u8], block_size: u8) -> Result<Segmenter<'a>, AbortCode> {
        if record.is_empty() || record.len() > u16::MAX as usize {
            return Err(AbortCode::LENGTH);
        }
        if block_size == 0 || block_size > MAX_BLOCK_SIZE {
            return Err(AbortCode::BLOCK_SIZE);
        }
        Ok(Segmenter { record, block_size, base: 0 })
    }
    fn total(&self) -> usize {
        self.record.len().div_ceil(SEGMENT_DATA)
    }
    /// Segment `seq` (1-based) of the current block, `None` past the block or the record.
    pub fn segment(&self, seq: u8) -> Option<Segment> {
        if seq == 0 || seq > self.block_size {
            return None;
        }
        let i = self.base + seq as usize - 1;
        let start = i.checked_mul(SEGMENT_DATA)?;
        if start >= self.record.len() {
            return None;
        }
        let end = (start + SEGMENT_DATA).min(self.record.len());
        Some(Segment { seq, last: end == self.record.len(), data: Vec::from_slice(&self.record[start..end]).ok()? })
    }
    /// Segments in the current block.
    pub fn block_len(&self) -> u8 {
        (self.total() - self.base).min(self.block_size as usize) as u8
    }
    /// Applies a block acknowledgement; `Ok(true)` when the whole record is acknowledged.
    pub fn ack(&mut self, ack_seq: u8, next_block_size: u8) -> Result<bool, AbortCode> {
        if ack_seq > self.block_len() {
            return Err(AbortCode::SEQUENCE);
        }
        if next_block_size == 0 || next_block_size > MAX_BLOCK_SIZE {
            return Err(AbortCode::BLOCK_SIZE);
        }
        self.base += ack_seq as usize;
        self.block_size = next_block_size;
        Ok(self.base == self.total())
    }
    /// CRC-32 of the record for the end message.
    pub fn crc(&self) -> u32 {
        transfer_crc(self.record)
    }
}

/// Receiver side of a block transfer into a caller-provided buffer (no allocation): accepts
/// in-order segments, ignores out-of-order ones, says when to acknowledge, checks length and CRC.
#[derive(Debug)]
pub struct Reassembler<'a> {
    buf: &'a mut [u8],
    len: usize,
    received: usize,
    block_size: u8,
    last_good: u8,
    done: bool,
}

impl<'a> Reassembler<'a> {
    /// A receiver for a record of `len` bytes into `buf`.
    pub fn new(buf: &'a mut [u8], len: usize, block_size: u8) -> Result<Reassembler<'a>, AbortCode> {
        if len == 0 || len > u16::MAX as usize {
            return Err(AbortCode::LENGTH);
        }
        if len > buf.len() {
            return Err(AbortCode::OUT_OF_MEMORY);
        }
        if block_size == 0 || block_size > MAX_BLOCK_SIZE {
            return Err(AbortCode::BLOCK_SIZE);
        }
        Ok(Reassembler { buf, len, received: 0, block_size, last_good: 0, done: false })
    }
    /// Takes one segment. Returns `Ok(Some(ack_seq))` when a block acknowledgement is due (the
    /// block's last sequence number or the transfer's last segment arrived), `Ok(None)` otherwise;
    /// `Err` aborts the transfer.
    pub fn push(&mut self, seg: &Segment) -> Result<Option<u8>, AbortCode> {
        if seg.seq == 0 || seg.seq > self.block_size {
            return Err(AbortCode::SEQUENCE);
        }
        if !self.done && seg.seq == self.last_good + 1 {
            // The last segment must end the record; any other must be full and leave some.
            let bytes = seg.record_bytes(self.received, self.len).ok_or(AbortCode::LENGTH)?;
            let end = self.received + bytes.len();
            self.buf[self.received..end].copy_from_slice(bytes);
            self.received = end;
            self.last_good = seg.seq;
            self.done = seg.last;
        }
        if seg.seq == self.block_size || seg.last {
            let ack = self.last_good;
            self.last_good = 0;
            return Ok(Some(ack));
        }
        Ok(None)
    }
    /// All bytes received.
    pub fn is_complete(&self) -> bool {
        self.done
    }
    /// Checks the sender's CRC-32; `Ok(record bytes)` if complete and matching.
    pub fn finish(self, crc: u32) -> Result<&'a [u8], AbortCode> {
        if !self.done {
            return Err(AbortCode::LENGTH);
        }
        let bytes = &self.buf[..self.len];
        if transfer_crc(bytes) != crc {
            return Err(AbortCode::CRC);
        }
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record_bytes() -> std::vec::Vec<u8> {
        let mut r = crate::ModuleRecord {
            identity: crate::Identity { type_id: 3, serial: 42, revision: 1, name: heapless::String::new() },
            units: heapless::Vec::new(),
            alt_outputs: heapless::Vec::new(),
        };
        let _ = r.units.push(crate::Unit::Joint {
            unit: Default::default(),
            limits: Default::default(),
            elastic: None,
            bounds: None,
            stop: Default::default(),
        });
        let mut buf = [0u8; crate::MAX_RECORD_LEN];
        let n = crate::encode(&r, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    /// Runs a transfer through encode/decode of every frame, dropping the segments whose global
    /// index (counting resends) is in `drop`. Returns the received record and the frames sent.
    fn transfer(record: &[u8], bs: u8, drop: &[usize]) -> (std::vec::Vec<u8>, usize) {
        let mut tx = Segmenter::new(record, bs).unwrap();
        let mut store = [0u8; crate::MAX_RECORD_LEN];
        let mut rx = Reassembler::new(&mut store, record.len(), bs).unwrap();
        let mut sent = 0usize;
        let mut wire = [0u8; 8];
        loop {
            let mut ack = None;
            for seq in 1..=tx.block_len() {
                let seg = tx.segment(seq).unwrap();
                let n = seg.emit(&mut wire).unwrap();
                sent += 1;
                if drop.contains(&(sent - 1)) {
                    continue;
                }
                if let Some(a) = rx.push(&Segment::parse(&wire[..n]).unwrap()).unwrap() {
                    ack = Some(a);
                }
            }
            // A lost last segment of the block means no acknowledgement: the sender times out and
            // the test resends the block (ack 0).
            let a = ack.unwrap_or(0);
            Response::BlockAck { ack_seq: a, block_size: bs }.emit(&mut wire).unwrap();
            let Ok(Response::BlockAck { ack_seq, block_size }) = Response::parse(&wire) else { panic!() };
            if tx.ack(ack_seq, block_size).unwrap() {
                break;
            }
            assert!(sent < 10_000);
        }
        let crc = tx.crc();
        Request::DownloadEnd { crc }.emit(&mut wire).unwrap();
        let Ok(Request::DownloadEnd { crc }) = Request::parse(&wire) else { panic!() };
        (rx.finish(crc).unwrap().to_vec(), sent)
    }

    #[test]
    fn record_transfer_round_trips_and_decodes() {
        let rec = record_bytes();
        let (got, sent) = transfer(&rec, DEFAULT_BLOCK_SIZE, &[]);
        assert_eq!(got, rec);
        assert_eq!(sent, rec.len().div_ceil(7));
        assert!(crate::decode(&got).is_ok());
    }

    #[test]
    fn lost_segments_are_resent_after_the_block_ack() {
        let rec = record_bytes();
        // Drop the 3rd segment and, of the resent block, the 2nd: the acks stop short and the sender
        // resends from the first gap. Block 1 sends segments 1–8 (global 0–7), 3 is lost: ack 2, 6
        // sends wasted. Block 2 resends segments 3–10 (global 8–15), 4 is lost: ack 1, 7 wasted.
        // From segment 4 on everything arrives: N + 6 + 7 sends for the N segments.
        let n = rec.len().div_ceil(7);
        assert!(n >= 11, "the record spans the two dropped blocks");
        let (got, sent) = transfer(&rec, 8, &[2, 9]);
        assert_eq!(got, rec);
        assert_eq!(sent, n + 13);
    }

    #[test]
    fn corrupted_transfer_is_caught_by_the_crc() {
        let rec = record_bytes();
        let mut store = [0u8; 64];
        let mut rx = Reassembler::new(&mut store, 10, 4).unwrap();
        let mut s1 = Segment { seq: 1, last: false, data: Vec::from_slice(&rec[..7]).unwrap() };
        assert_eq!(rx.push(&s1), Ok(None));
        let s2 = Segment { seq: 2, last: true, data: Vec::from_slice(&rec[7..10]).unwrap() };
        assert_eq!(rx.push(&s2), Ok(Some(2)));
        let good = transfer_crc(&rec[..10]);
        assert_eq!(rx.finish(good ^ 1), Err(AbortCode::CRC));
        // Too much data for the announced length.
        let mut rx = Reassembler::new(&mut store, 10, 4).unwrap();
        rx.push(&s1).unwrap();
        s1.seq = 2;
        assert_eq!(rx.push(&s1), Err(AbortCode::LENGTH));
        assert_eq!(Reassembler::new(&mut [0u8; 4], 10, 4).err(), Some(AbortCode::OUT_OF_MEMORY));
    }

    #[test]
    fn service_mode_is_refused_unless_pre_operational_and_without_torque() {
        assert!(service_unlock_allowed(NmtState::PreOperational, DriveState::SwitchOnDisabled));
        assert!(service_unlock_allowed(NmtState::PreOperational, DriveState::Fault));
        assert!(!service_unlock_allowed(NmtState::Operational, DriveState::SwitchOnDisabled));
        assert!(!service_unlock_allowed(NmtState::PreOperational, DriveState::OperationEnabled));
        assert!(!service_unlock_allowed(NmtState::Stopped, DriveState::SwitchOnDisabled));
    }

    #[test]
    fn challenge_and_answer_frames_have_the_documented_bytes() {
        let mut b = [0u8; 8];
        Request::ServiceChallenge { op: AuthOp::RecordWrite }.emit(&mut b).unwrap();
        assert_eq!(b, [0x53, 1, 0, 0, 0, 0, 0, 0]);
        assert!(Request::parse(&[0x53, 2, 0, 0, 0, 0, 0, 0]).is_err(), "unknown op");
        let tag: [u8; 16] = core::array::from_fn(|i| i as u8 + 1);
        let parts = split_parts(&tag);
        assert_eq!(parts[2], [13, 14, 15, 16, 0, 0]);
        let mut back = [0u8; 16];
        for (p, d) in parts.iter().enumerate() {
            Request::ServiceUnlock { part: p as u8, data: *d }.emit(&mut b).unwrap();
            let Ok(Request::ServiceUnlock { part, data }) = Request::parse(&b) else { panic!("{b:?}") };
            join_part(&mut back, part, &data);
        }
        assert_eq!(b, [0x50, 2, 13, 14, 15, 16, 0, 0]);
        assert_eq!(back, tag);
        // Part 3 does not exist; the last part's padding must be zero.
        assert!(Request::parse(&[0x50, 3, 0, 0, 0, 0, 0, 0]).is_err());
        assert!(Request::parse(&[0x50, 2, 1, 2, 3, 4, 5, 0]).is_err());
        assert!(Request::parse(&[0x50, 1, 1, 2, 3, 4, 5, 6]).is_ok());
        Response::Challenge { part: 0, data: [1, 2, 3, 4, 5, 6] }.emit(&mut b).unwrap();
        assert_eq!(b, [0x53, 0, 1, 2, 3, 4, 5, 6]);
        assert_eq!(Response::parse(&b), Ok(Response::Challenge { part: 0, data: [1, 2, 3, 4, 5, 6] }));
        assert!(Response::parse(&[0x53, 2, 1, 2, 3, 4, 0, 9]).is_err());
        assert!(Response::Challenge { part: 3, data: [0; 6] }.emit(&mut b).is_err());
    }

    #[test]
    fn backoff_doubles_after_three_failures_and_is_capped() {
        assert_eq!((0..=5).map(backoff_s).collect::<std::vec::Vec<_>>(), [0, 0, 0, 1, 2, 4]);
        assert_eq!(backoff_s(13), 1024);
        assert_eq!(backoff_s(u32::MAX), BACKOFF_MAX_S);
        assert_eq!(AbortCode::backoff(17).backoff_remaining_s(), Some(17));
        assert_eq!(AbortCode::backoff(1 << 20).backoff_remaining_s(), Some(0xFFFF));
        assert_eq!(AbortCode::ACCESS.backoff_remaining_s(), None);
    }

    #[test]
    fn requests_and_responses_have_the_documented_bytes() {
        let mut b = [0u8; 8];
        Request::DownloadInit { len: 0x0123, block_size: 32 }.emit(&mut b).unwrap();
        assert_eq!(b, [0x20, 32, 0x23, 0x01, 0, 0, 0, 0]);
        Response::Abort { code: AbortCode::CRC }.emit(&mut b).unwrap();
        assert_eq!(b, [0x7F, 0, 0, 0, 0x04, 0x00, 0x04, 0x05]);
        assert_eq!(Response::parse(&b), Ok(Response::Abort { code: AbortCode::CRC }));
        Response::ServiceAck { op: ServiceOp::Commit, revision: 7, crc: 0xDEAD_BEEF }.emit(&mut b).unwrap();
        assert_eq!(b, [0x5F, 0x51, 7, 0, 0xEF, 0xBE, 0xAD, 0xDE]);
        // Non-zero reserved bytes, block size 0 and unknown commands are rejected.
        assert!(Request::parse(&[0x52, 0, 0, 0, 0, 0, 0, 1]).is_err());
        assert!(Request::parse(&[0x10, 0, 0, 0, 0, 0, 0, 0]).is_err());
        assert!(Request::parse(&[0x99, 0, 0, 0, 0, 0, 0, 0]).is_err());
        // Every segment frame is 8 bytes; a short last one is zero-padded and cut by the receiver.
        assert!(Segment::parse(&[0x01, 1, 2]).is_err());
        assert!(Segment::parse(&[0x81, 1, 2]).is_err());
        let last = Segment { seq: 1, last: true, data: Vec::from_slice(&[1, 2]).unwrap() };
        assert_eq!(last.emit(&mut b), Ok(8));
        assert_eq!(b, [0x81, 1, 2, 0, 0, 0, 0, 0]);
        let back = Segment::parse(&b).unwrap();
        assert_eq!((back.last, back.data.len()), (true, 7));
        // 12-byte record, 7 received: the last segment carries 5 bytes, its padding must be zero.
        assert_eq!(back.record_bytes(10, 12), Some(&[1, 2][..]));
        assert_eq!(back.record_bytes(11, 12), None, "padding (the 2) not zero");
        assert_eq!(back.record_bytes(4, 12), None, "last segment short of the record's end");
        let full = Segment { seq: 1, last: false, data: Vec::from_slice(&[9; 7]).unwrap() };
        assert_eq!(full.record_bytes(0, 12), Some(&[9; 7][..]));
        assert_eq!(full.record_bytes(5, 12), None, "a segment that is not the last must leave some");
    }
}
