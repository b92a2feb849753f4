//! Record transfers over `can::transfer`: the block upload a coordinator reads a module's record
//! with, its checks (CRC, decode, serial, validation, joint count), and the service-mode download
//! that rewrites a record in a module's flash (used by `identify --write`), and [`provision`], the
//! whole `modrob write-record` (discover, check, write, rediscover).
//!
//! A record write first unlocks service mode by the challenge–response of
//! [`protocol::can::transfer`] ("Service mode"): the module key is derived from the maker key of
//! [`Options::maker_key`] and the module's serial ([`protocol::auth::module_key`]), the tag is the
//! HMAC of the module's fresh nonce ([`protocol::auth::tag`]).

use crate::coordinator::bus::{BusError, CanBus};
use crate::coordinator::discovery::{DiscoverError, Discovered, Options};
use crate::coordinator::link::Link;
use protocol::can::ids::NodeId;
use protocol::can::transfer::{transfer_crc, Request, Response};
use protocol::can::Message;
use protocol::ModuleRecord;

/// Result of one upload: the bytes and the CRC the module reported.
pub type Upload = (Vec<u8>, u32);

/// Uploads the record of the module at `address` over the block transfer. `None` if the module
/// stops answering; `Some(Err(code))` if it aborts. A block that stops short (a lost segment) is
/// acknowledged up to its last in-order segment, so the module resends the rest, up to
/// `retries` times in a row.
pub fn upload<B: CanBus>(
    link: &mut Link<B>,
    address: NodeId,
    block_size: u8,
    timeout_us: u64,
    retries: u8,
) -> Result<Option<Result<Upload, u32>>, BusError> {
    let init =
        link.ask(&Message::Request(address, Request::UploadInit { block_size }), timeout_us, retries, |m| match m {
            Message::Response(a, Response::UploadInitAck { len, block_size }) if *a == address => {
                Some(Ok((*len, *block_size)))
            }
            Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
            _ => None,
        })?;
    let (len, bs) = match init {
        None => return Ok(None),
        Some(Err(code)) => return Ok(Some(Err(code))),
        Some(Ok(x)) => x,
    };
    let mut out: Vec<u8> = Vec::with_capacity(len as usize);
    let mut ack = 0u8;
    let mut misses = 0u8;
    for _ in 0..(len as usize / 7 + 16) * (retries as usize + 2) {
        link.flush()?;
        link.send(&Message::Request(address, Request::BlockAck { ack_seq: ack, block_size: bs }))?;
        // Collect one block: in-order segments until seq == bs or the last one; or the end.
        let mut block: Vec<u8> = Vec::new();
        let mut next = 1u8;
        let mut seen = false;
        enum Got {
            Block,
            End(u32),
            Abort(u32),
        }
        let got = link.wait(timeout_us, |m| match m {
            Message::UploadSegment(a, s) if *a == address => {
                seen = true;
                if s.seq == next {
                    block.extend_from_slice(&s.data);
                    next += 1;
                    (s.seq == bs || s.last).then_some(Got::Block)
                } else {
                    None
                }
            }
            Message::Response(a, Response::UploadEnd { crc }) if *a == address => Some(Got::End(*crc)),
            Message::Response(a, Response::Abort { code }) if *a == address => Some(Got::Abort(code.0)),
            _ => None,
        })?;
        match got {
            None => {
                misses += 1;
                if misses > retries {
                    return Ok(None);
                }
                // Nothing at all came back: most likely our acknowledgement was lost and the
                // module still waits for it, so repeat it. Else acknowledge the in-order part.
                if seen {
                    out.extend_from_slice(&block);
                    ack = next - 1;
                }
            }
            Some(Got::Abort(code)) => return Ok(Some(Err(code))),
            Some(Got::End(crc)) => {
                out.extend_from_slice(&block);
                out.truncate(len as usize);
                return Ok(Some(Ok((out, crc))));
            }
            Some(Got::Block) => {
                misses = 0;
                out.extend_from_slice(&block);
                ack = next - 1;
            }
        }
    }
    Ok(None)
}

/// Checks one uploaded record: CRC, decode, serial, validation, joint count.
pub fn check_record(
    index: usize,
    serial: u32,
    joints: u8,
    bytes: &[u8],
    crc: u32,
) -> Result<ModuleRecord, DiscoverError> {
    let corrupt = |reason: String| DiscoverError::Corrupt { index, serial, reason };
    let actual = transfer_crc(bytes);
    if actual != crc {
        return Err(corrupt(format!(
            "transfer CRC {actual:#010x} of the {} uploaded bytes, the module reported {crc:#010x}",
            bytes.len()
        )));
    }
    let record = protocol::decode(bytes).map_err(|e| corrupt(format!("does not decode: {e:?}")))?;
    if record.identity.serial != serial {
        return Err(corrupt(format!(
            "record holds serial {}, the module identified as {serial}",
            record.identity.serial
        )));
    }
    let mut problems = Vec::new();
    // The message names the module already (from 1); the problem's own module field stays empty.
    protocol::validate::validate_module(&record, None, &mut |p| problems.push(p));
    if let Some(p) = problems.first() {
        let more =
            if problems.len() > 1 { format!(" (and {} more problem(s))", problems.len() - 1) } else { String::new() };
        return Err(corrupt(format!("invalid: {p}{more}")));
    }
    if record.joint_count() != joints as usize {
        return Err(corrupt(format!(
            "{} joint(s) in the record, {joints} acknowledged at discovery",
            record.joint_count()
        )));
    }
    Ok(record)
}

/// A 32-byte maker key (the secret every module key derives from, [`protocol::auth`]). Its
/// `Debug` output never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct MakerKey(pub protocol::auth::Key);

impl std::fmt::Debug for MakerKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MakerKey(<secret>)")
    }
}

impl MakerKey {
    /// A key from a file's or a variable's contents: exactly 32 raw bytes, or 64 hexadecimal
    /// digits (surrounding whitespace ignored). The error says which form was wrong, never the key.
    pub fn parse(bytes: &[u8]) -> Result<MakerKey, String> {
        let text = std::str::from_utf8(bytes).ok().map(str::trim);
        if let Some(t) = text.filter(|t| t.len() == 64 && t.bytes().all(|b| b.is_ascii_hexdigit())) {
            let mut k = [0u8; 32];
            for (i, b) in k.iter_mut().enumerate() {
                *b = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
            }
            return Ok(MakerKey(k));
        }
        if bytes.len() == 32 {
            let mut k = [0u8; 32];
            k.copy_from_slice(bytes);
            return Ok(MakerKey(k));
        }
        Err(format!(
            "not a maker key: expected 64 hexadecimal digits or 32 raw bytes, got {} bytes",
            text.map_or(bytes.len(), str::len)
        ))
    }

    /// The module key of module `serial` ([`protocol::auth::module_key`]).
    pub fn module_key(&self, serial: u32) -> protocol::auth::Key {
        protocol::auth::module_key(&self.0, serial)
    }

    /// The Ed25519 seed this maker signs records with ([`protocol::auth::signing_seed`]).
    pub fn signing_seed(&self) -> protocol::auth::Key {
        protocol::auth::signing_seed(&self.0)
    }

    /// The public key of [`MakerKey::signing_seed`]: what a trusted-makers file lists.
    pub fn signing_public_key(&self) -> [u8; 32] {
        protocol::record::signature::public_key(&self.signing_seed())
    }
}

/// Why a record write (service-mode download) failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("module {} (serial {serial}): no maker key: a record write needs the key the module was provisioned from (--maker-key FILE, or MODROB_MAKER_KEY / MODROB_MAKER_KEY_FILE)", .index + 1)]
    NoMakerKey { index: usize, serial: u32 },
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("module {} (serial {serial}): no {what} within {timeout_us} µs", .index + 1)]
    NoAnswer { index: usize, serial: u32, what: &'static str, timeout_us: u64 },
    #[error("module {} (serial {serial}): {step} aborted by the module with code {code:#010x} ({})", .index + 1, describe_abort(*code))]
    Aborted { index: usize, serial: u32, step: &'static str, code: u32 },
    #[error("module {} (serial {serial}): the new record does not encode: {reason}", .index + 1)]
    Encode { index: usize, serial: u32, reason: String },
    #[error("module {} (serial {serial}): read-back mismatch: {reason}", .index + 1)]
    ReadBack { index: usize, serial: u32, reason: String },
}

/// What an abort code means, for error messages (with the seconds of a back-off).
fn describe_abort(code: u32) -> String {
    use protocol::can::transfer::AbortCode as A;
    match A(code).backoff_remaining_s() {
        Some(s) => format!("back-off active after repeated wrong answers: retry after {s} s"),
        None => abort_name(code).to_string(),
    }
}

fn abort_name(code: u32) -> &'static str {
    use protocol::can::transfer::AbortCode as A;
    match A(code) {
        A::TIMEOUT => "timeout",
        A::UNKNOWN_COMMAND => "unknown command",
        A::BLOCK_SIZE => "invalid block size",
        A::SEQUENCE => "invalid sequence number",
        A::CRC => "CRC error",
        A::OUT_OF_MEMORY => "record too large",
        A::ACCESS => "wrong key: the answer does not verify with the module's key (is the maker key the one this module was provisioned from?)",
        A::NO_CHALLENGE => "replay refused: no outstanding challenge (its nonce was already used, or never issued)",
        A::NO_KEY => "the module has no service key: a factory-fresh module gets its key only by provisioning in the factory, never over the bus",
        A::READ_ONLY => "write outside service mode",
        A::LENGTH => "length mismatch",
        A::INVALID_RECORD => "record fails validation",
        A::STORE => "flash write or read-back failed",
        A::STATE => "not allowed in this state: the module must be pre-operational with the drive disabled",
        _ => "unknown abort code",
    }
}

/// Writes `record` into the flash of discovered module `m` through service mode
/// (`can::transfer`), signed by the maker of `opt.maker_key` ([`protocol::record::signature`]):
/// unlock by the challenge–response with the module key derived from
/// `opt.maker_key` (none: [`WriteError::NoMakerKey`]), download (block transfer, resending from
/// the last acknowledged segment), end with the CRC (the module validates and stages), commit
/// (the module writes flash and reads it back), lock; then the host uploads the record again and
/// compares it byte for byte with what was sent (read-back). The module must be pre-operational
/// with its drive disabled (else the unlock is aborted with `STATE`). Returns the record read back.
/// On any failure after the unlock, service mode is locked again (best effort).
pub fn write_record<B: CanBus>(
    link: &mut Link<B>,
    m: &Discovered,
    record: &ModuleRecord,
    opt: &Options,
) -> Result<ModuleRecord, WriteError> {
    let (index, serial, address) = (m.index, m.serial, m.address);
    let mut buf = [0u8; protocol::MAX_RECORD_LEN];
    let mut len = protocol::encode(record, &mut buf).map_err(|e| WriteError::Encode {
        index,
        serial,
        reason: format!("{e:?}"),
    })?;
    // The maker signs what it writes (the unlock below needs the same key).
    if let Some(maker) = &opt.maker_key {
        use protocol::record::signature;
        let block = signature::sign(&maker.signing_seed(), &buf[..len]);
        len = signature::append(&mut buf, len, &block).ok_or_else(|| WriteError::Encode {
            index,
            serial,
            reason: format!("the signed record exceeds {} bytes", protocol::MAX_RECORD_LEN),
        })?;
    }
    let bytes = &buf[..len];
    let r = write_locked(link, m, bytes, opt);
    let lock =
        link.ask(&Message::Request(address, Request::ServiceLock), opt.timeout_us, opt.retries, |msg| match msg {
            Message::Response(a, Response::ServiceAck { op: protocol::can::transfer::ServiceOp::Lock, .. })
                if *a == address =>
            {
                Some(())
            }
            _ => None,
        });
    r?;
    lock?.ok_or(WriteError::NoAnswer {
        index,
        serial,
        what: "service lock acknowledgement",
        timeout_us: opt.timeout_us,
    })?;
    // Read-back: upload what the module now holds.
    let (back, crc) = match upload(link, address, opt.block_size, opt.timeout_us, opt.retries)? {
        None => {
            return Err(WriteError::NoAnswer { index, serial, what: "read-back upload", timeout_us: opt.timeout_us })
        }
        Some(Err(code)) => return Err(WriteError::Aborted { index, serial, step: "read-back upload", code }),
        Some(Ok(x)) => x,
    };
    if back != bytes {
        return Err(WriteError::ReadBack {
            index,
            serial,
            reason: format!("{} bytes read back differ from the {} written", back.len(), bytes.len()),
        });
    }
    check_record(index, serial, m.joints, &back, crc).map_err(|e| WriteError::ReadBack {
        index,
        serial,
        reason: e.to_string(),
    })
}

/// Unlocks service mode of `m` by the challenge–response (`can::transfer`, "Service mode"):
/// asks for a challenge, collects the three nonce frames, answers with the three tag frames and
/// waits for the acknowledgement. An exchange that goes unanswered is restarted with a fresh
/// challenge (never the same answer twice), up to `opt.retries` times.
pub fn unlock_service<B: CanBus>(link: &mut Link<B>, m: &Discovered, opt: &Options) -> Result<(), WriteError> {
    use protocol::auth::{AuthOp, Nonce};
    use protocol::can::transfer::{join_part, split_parts, ServiceOp, AUTH_PARTS};
    let (index, serial, address, t) = (m.index, m.serial, m.address, opt.timeout_us);
    let maker = opt.maker_key.as_ref().ok_or(WriteError::NoMakerKey { index, serial })?;
    let key = maker.module_key(serial);
    let aborted = |step, code: u32| WriteError::Aborted { index, serial, step, code };
    let mut lost = "service challenge";
    for _ in 0..=opt.retries {
        link.flush()?;
        link.send(&Message::Request(address, Request::ServiceChallenge { op: AuthOp::RecordWrite }))?;
        let mut nonce = [0u8; 16];
        let mut complete = true;
        for want in 0..AUTH_PARTS {
            let part = link.wait(t, |msg| match msg {
                Message::Response(a, Response::Challenge { part, data }) if *a == address && *part == want => {
                    Some(Ok(*data))
                }
                Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
                _ => None,
            })?;
            match part {
                None => {
                    complete = false;
                    break;
                }
                Some(Err(c)) => return Err(aborted("service challenge", c)),
                Some(Ok(d)) => join_part(&mut nonce, want, &d),
            }
        }
        if !complete {
            lost = "service challenge";
            continue;
        }
        let tag = protocol::auth::tag(&key, &Nonce(nonce), serial, AuthOp::RecordWrite);
        for (part, data) in split_parts(&tag).into_iter().enumerate() {
            link.send(&Message::Request(address, Request::ServiceUnlock { part: part as u8, data }))?;
        }
        let ack = link.wait(t, |msg| match msg {
            Message::Response(a, Response::ServiceAck { op: ServiceOp::Unlock, .. }) if *a == address => Some(Ok(())),
            Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
            _ => None,
        })?;
        match ack {
            Some(Ok(())) => return Ok(()),
            Some(Err(c)) => return Err(aborted("service unlock", c)),
            None => lost = "service unlock acknowledgement",
        }
    }
    Err(WriteError::NoAnswer { index, serial, what: lost, timeout_us: t })
}

fn write_locked<B: CanBus>(link: &mut Link<B>, m: &Discovered, bytes: &[u8], opt: &Options) -> Result<(), WriteError> {
    use protocol::can::transfer::{Segmenter, ServiceOp};
    let (index, serial, address, t, r) = (m.index, m.serial, m.address, opt.timeout_us, opt.retries);
    let no = |what| WriteError::NoAnswer { index, serial, what, timeout_us: t };
    let aborted = |step, code: u32| WriteError::Aborted { index, serial, step, code };
    let crc = transfer_crc(bytes);
    unlock_service(link, m, opt)?;
    // Download, restarted from the init when a block is not acknowledged.
    let mut attempts = 0;
    'download: loop {
        attempts += 1;
        if attempts > r as usize + 1 {
            return Err(no("download block acknowledgement"));
        }
        let init = link.ask(
            &Message::Request(address, Request::DownloadInit { len: bytes.len() as u16, block_size: opt.block_size }),
            t,
            r,
            |msg| match msg {
                Message::Response(a, Response::DownloadInitAck { block_size }) if *a == address => {
                    Some(Ok(*block_size))
                }
                Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
                _ => None,
            },
        )?;
        let bs = init.ok_or(no("download init acknowledgement"))?.map_err(|c| aborted("download init", c))?;
        let mut seg = Segmenter::new(bytes, bs).map_err(|c| aborted("download init", c.0))?;
        loop {
            link.flush()?;
            for seq in 1..=seg.block_len() {
                let s = seg.segment(seq).expect("segment of the current block");
                link.send(&Message::DownloadSegment(address, s))?;
            }
            let ack = link.wait(t, |msg| match msg {
                Message::Response(a, Response::BlockAck { ack_seq, block_size }) if *a == address => {
                    Some(Ok((*ack_seq, *block_size)))
                }
                Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
                _ => None,
            })?;
            match ack {
                None => continue 'download,
                Some(Err(c)) => return Err(aborted("download", c)),
                Some(Ok((ack_seq, next))) => {
                    if seg.ack(ack_seq, next).map_err(|c| aborted("download", c.0))? {
                        break 'download;
                    }
                }
            }
        }
    }
    let end = link.ask(&Message::Request(address, Request::DownloadEnd { crc }), t, r, |msg| match msg {
        Message::Response(a, Response::DownloadEndAck { crc: c }) if *a == address => Some(Ok(*c)),
        Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
        _ => None,
    })?;
    end.ok_or(no("download end acknowledgement"))?.map_err(|c| aborted("download end", c))?;
    let commit = link.ask(&Message::Request(address, Request::ServiceCommit { crc }), t, r, |msg| match msg {
        Message::Response(a, Response::ServiceAck { op: ServiceOp::Commit, crc: c, .. }) if *a == address => {
            Some(Ok(*c))
        }
        Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
        _ => None,
    })?;
    let flashed = commit.ok_or(no("service commit acknowledgement"))?.map_err(|c| aborted("service commit", c))?;
    if flashed != crc {
        return Err(WriteError::ReadBack {
            index,
            serial,
            reason: format!("the module reports CRC {flashed:#010x} of its flash, {crc:#010x} was written"),
        });
    }
    Ok(())
}

/// Why [`provision`] did not put a record into a module. Modules are counted from 1 (`k`) here,
/// as on `modrob write-record`'s command line.
#[derive(Debug, thiserror::Error)]
pub enum ProvisionError {
    #[error("discovery: {0}")]
    Discover(#[from] DiscoverError),
    #[error("refused: node {node} is operational (its heartbeat says so): an arm is running on this bus; stop it (its coordinator's safe stop) before writing a record, which needs every module pre-operational with its drives disabled")]
    Operational { node: u8 },
    #[error("--module {k}: the chain has {count} module(s), counted from 1")]
    NoSuchModule { k: usize, count: usize },
    #[error("module {k} ({name}) has serial {module}, the record serial {record}: a module takes only a record with its own serial (encode it with --serial {module})")]
    Serial { k: usize, name: String, module: u32, record: u32 },
    #[error("module {k} ({name}, serial {serial}) has {module} joint(s), the record {record}: its joint count (and so the node addresses of the chain) cannot change by a record write")]
    Joints { k: usize, name: String, serial: u32, module: u8, record: usize },
    #[error("the record is invalid: {0}")]
    Invalid(String),
    #[error("{0}")]
    Write(WriteError),
    #[error("module {k} (serial {serial}): after the write, a fresh discovery uploads a different record ({reason})")]
    Rediscovered { k: usize, serial: u32, reason: String },
}

/// What [`provision`] did.
#[derive(Clone, Debug)]
pub struct Provisioned {
    /// The module (1-based) and its record before the write.
    pub k: usize,
    pub before: Discovered,
    /// The record as a fresh discovery after the write uploads it.
    pub after: Discovered,
}

/// Puts `record` into the flash of module `k` (counted from 1 in chain order) on `link`:
/// discovers the chain; checks that the record is valid and has the module's serial and joint
/// count; writes it with [`write_record`] (service mode, download, commit, read-back); then resets
/// the chain and discovers it again, and checks that the module now serves exactly `record`.
///
/// A chain that does not answer the discovery query is listened to for two heartbeat periods: an
/// operational module is [`ProvisionError::Operational`] (a running arm is never taken out of
/// operation by this); modules that are only left addressed by an earlier session (pre-operational
/// or stopped heartbeats) are reset and discovered again.
pub fn provision<B: CanBus>(
    link: &mut Link<B>,
    k: usize,
    record: &ModuleRecord,
    opt: &Options,
) -> Result<Provisioned, ProvisionError> {
    use crate::coordinator::discovery::{discover, reset_chain};
    let mut problems = Vec::new();
    protocol::validate::validate_module(record, None, &mut |p| problems.push(p.to_string()));
    if !problems.is_empty() {
        return Err(ProvisionError::Invalid(problems.join("; ")));
    }
    let d = match discover(link, opt) {
        Err(DiscoverError::NoModule { timeout_us }) => {
            let window_us = 2 * protocol::can::nmt::HEARTBEAT_PERIOD_MS as u64 * 1000 + 50_000;
            match listen_heartbeats(link, window_us).map_err(DiscoverError::Bus)? {
                Heard::Operational(node) => return Err(ProvisionError::Operational { node }),
                Heard::Addressed => {
                    reset_chain(link).map_err(DiscoverError::Bus)?;
                    discover(link, opt)?
                }
                Heard::Nothing => return Err(DiscoverError::NoModule { timeout_us }.into()),
            }
        }
        r => r?,
    };
    let count = d.modules.len();
    let m = match k.checked_sub(1).and_then(|i| d.modules.get(i)) {
        Some(m) => m.clone(),
        None => return Err(ProvisionError::NoSuchModule { k, count }),
    };
    let name = m.record.identity.name.as_str().to_string();
    if record.identity.serial != m.serial {
        return Err(ProvisionError::Serial { k, name, module: m.serial, record: record.identity.serial });
    }
    if record.joint_count() != m.joints as usize {
        return Err(ProvisionError::Joints {
            k,
            name,
            serial: m.serial,
            module: m.joints,
            record: record.joint_count(),
        });
    }
    write_record(link, &m, record, opt).map_err(ProvisionError::Write)?;
    reset_chain(link).map_err(DiscoverError::Bus)?;
    let again = discover(link, opt)?;
    let after = again.modules.get(k - 1).cloned().ok_or_else(|| ProvisionError::Rediscovered {
        k,
        serial: m.serial,
        reason: format!("the chain now has {} module(s)", again.modules.len()),
    })?;
    if after.serial != m.serial || after.record != *record {
        return Err(ProvisionError::Rediscovered {
            k,
            serial: m.serial,
            reason: format!("serial {}, {:?}", after.serial, after.record.identity),
        });
    }
    Ok(Provisioned { k, before: m, after })
}

enum Heard {
    Operational(u8),
    Addressed,
    Nothing,
}

/// Heartbeats on `link` for `window_us`: the first operational node, else whether any node beat.
fn listen_heartbeats<B: CanBus>(link: &mut Link<B>, window_us: u64) -> Result<Heard, BusError> {
    use protocol::can::nmt::NmtState;
    let mut any = false;
    let op = link.wait(window_us, |m| match m {
        Message::Heartbeat(node, hb) => {
            any = true;
            (hb.state == NmtState::Operational).then_some(node.get())
        }
        _ => None,
    })?;
    Ok(match op {
        Some(node) => Heard::Operational(node),
        None if any => Heard::Addressed,
        None => Heard::Nothing,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coordinator::bus::emulate;
    use crate::coordinator::discovery::tests::{asm, opts};
    use crate::coordinator::discovery::{discover, reset_chain};
    use sim::emulator::EmulatorOptions;
    #[test]
    fn record_checks_catch_crc_decode_and_joint_count() {
        let m = asm("kit/I");
        let mut rec: ModuleRecord = m[0].data.map(&|x: f64| x as f32);
        rec.identity.serial = 7;
        let mut buf = [0u8; protocol::MAX_RECORD_LEN];
        let n = protocol::encode(&rec, &mut buf).unwrap();
        let bytes = &buf[..n];
        let j = rec.joint_count() as u8;
        assert_eq!(check_record(0, 7, j, bytes, transfer_crc(bytes)).unwrap(), rec);
        let crc = |e: DiscoverError| e.to_string();
        assert!(crc(check_record(3, 7, j, bytes, transfer_crc(bytes) ^ 1).unwrap_err())
            .contains("module 4 (serial 7): transfer CRC"));
        let mut flipped = bytes.to_vec();
        flipped[n / 2] ^= 0x40;
        let c = transfer_crc(&flipped);
        assert!(crc(check_record(0, 7, j, &flipped, c).unwrap_err()).contains("does not decode"));
        assert!(crc(check_record(0, 8, j, bytes, transfer_crc(bytes)).unwrap_err()).contains("holds serial 7"));
        assert!(crc(check_record(0, 7, j + 1, bytes, transfer_crc(bytes)).unwrap_err()).contains("acknowledged"));
    }

    /// The emulated kit/III discovered, its second module and that module's record with the
    /// revision raised (a record a write changes).
    fn kit3_second_module_with_a_new_revision(
    ) -> (Link<crate::coordinator::bus::EmuBus>, Options, Discovered, ModuleRecord) {
        let m = asm("kit/III");
        let mut link = Link::new(emulate(&m, EmulatorOptions::default()).unwrap(), 100);
        let opt = opts(Some(m.len()));
        let target = discover(&mut link, &opt).unwrap().modules[1].clone();
        let mut rec = target.record.clone();
        rec.identity.revision += 1;
        (link, opt, target, rec)
    }

    #[test]
    fn write_record_commits_and_reads_back_and_refusals_name_the_module() {
        use protocol::can::nmt::{NmtCommand, NmtCs};
        let (mut link, opt, target, rec) = kit3_second_module_with_a_new_revision();
        let target = &target;
        let back = write_record(&mut link, target, &rec, &opt).unwrap();
        assert_eq!(back, rec);
        assert_eq!(link.bus().emulator().flashed_record(1), Some(stored(&rec)));
        // A record of another serial: the module refuses it at the download end.
        let mut other = rec.clone();
        other.identity.serial ^= 1;
        let e = write_record(&mut link, target, &other, &opt).unwrap_err();
        assert!(matches!(e, WriteError::Aborted { index: 1, step: "download end", .. }), "{e}");
        assert!(e.to_string().contains("fails validation"), "{e}");
        // Operational: service mode is refused.
        link.send(&Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None })).unwrap();
        link.bus_mut().wait_us(5_000);
        let e = write_record(&mut link, target, &rec, &opt).unwrap_err();
        assert!(matches!(e, WriteError::Aborted { index: 1, step: "service challenge", .. }), "{e}");
        assert!(
            e.to_string().contains(&format!("module 2 (serial {})", target.serial))
                && e.to_string().contains("pre-operational"),
            "{e}"
        );
        // After reset_chain the chain is discovered again, with the new record.
        reset_chain(&mut link).unwrap();
        let again = discover(&mut link, &opt).unwrap();
        assert_eq!(again.modules[1].record, rec);
    }

    /// What a module's flash holds after a write of `rec` by the test maker: the envelope and
    /// the test maker's signature.
    fn stored(rec: &ModuleRecord) -> Vec<u8> {
        use protocol::record::signature;
        let mut buf = [0u8; protocol::MAX_RECORD_LEN];
        let n = protocol::encode(rec, &mut buf).unwrap();
        let block = signature::sign(&protocol::auth::signing_seed(&sim::emulator::TEST_MAKER_KEY), &buf[..n]);
        let n = signature::append(&mut buf, n, &block).unwrap();
        buf[..n].to_vec()
    }

    /// The lwa4p on the emulator and the record of its module `k` (from 1) from the catalog.
    fn lwa4p_and_record(k: usize) -> (Link<crate::coordinator::bus::EmuBus>, Options, ModuleRecord) {
        let m = asm("lwa4p");
        let link = Link::new(emulate(&m, EmulatorOptions::default()).unwrap(), 100);
        let rec = m[k - 1].data.record(m[k - 1].data.identity.serial);
        (link, opts(Some(m.len())), rec)
    }

    fn viscous_mut(r: &mut ModuleRecord) -> &mut f32 {
        match r.units.iter_mut().find(|u| matches!(u, protocol::Unit::Joint { .. })) {
            Some(protocol::Unit::Joint { unit, .. }) => &mut unit.drive.viscous,
            _ => panic!("the module has a joint"),
        }
    }

    #[test]
    fn provision_writes_module_k_counted_from_1_and_a_fresh_discovery_uploads_it() {
        let (mut link, opt, mut rec) = lwa4p_and_record(3);
        *viscous_mut(&mut rec) = 7.25;
        let p = provision(&mut link, 3, &rec, &opt).unwrap();
        assert_eq!((p.k, p.before.index, p.after.index), (3, 2, 2));
        assert_ne!(p.before.record, rec);
        assert_eq!(p.after.record, rec);
        assert_eq!(link.bus().emulator().flashed_record(2), Some(stored(&rec)));
        // The other modules are untouched, and a second session (the chain left addressed by
        // this one: pre-operational heartbeats, no answer to the query) is reset and works.
        let again = provision(&mut link, 3, &rec, &opt).unwrap();
        assert_eq!(again.before.record, rec);
    }

    #[test]
    fn provision_refuses_a_wrong_module_serial_joint_count_or_invalid_record_before_writing() {
        let (mut link, opt, rec) = lwa4p_and_record(2);
        let e = |link: &mut Link<_>, k, r: &ModuleRecord| provision(link, k, r, &opt).unwrap_err().to_string();
        assert!(e(&mut link, 0, &rec).contains("--module 0: the chain has 5 module(s), counted from 1"));
        assert!(e(&mut link, 6, &rec).contains("--module 6: the chain has 5 module(s)"));
        let mut other = rec.clone();
        other.identity.serial += 100;
        let msg = e(&mut link, 2, &other);
        assert!(
            msg.contains(&format!("serial {}, the record serial {}", rec.identity.serial, other.identity.serial)),
            "{msg}"
        );
        assert!(msg.contains(&format!("--serial {}", rec.identity.serial)), "{msg}");
        // The base's record (no joint) under module 2's serial.
        let (_, _, base) = lwa4p_and_record(1);
        let mut base = base;
        base.identity.serial = rec.identity.serial;
        let msg = e(&mut link, 2, &base);
        assert!(msg.contains("has 2 joint(s), the record 0"), "{msg}");
        let mut bad = rec.clone();
        *viscous_mut(&mut bad) = -1.0;
        let msg = e(&mut link, 2, &bad);
        assert!(msg.contains("invalid") && msg.contains("viscous = -1"), "{msg}");
        // Nothing was written.
        assert_eq!(link.bus().emulator().flashed_record(1), Some(stored(&rec)));
    }

    #[test]
    fn provision_refuses_a_running_arm_naming_the_operational_node() {
        use protocol::can::nmt::{NmtCommand, NmtCs};
        let (mut link, opt, rec) = lwa4p_and_record(2);
        discover(&mut link, &opt).unwrap();
        link.send(&Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None })).unwrap();
        link.bus_mut().wait_us(5_000);
        let e = provision(&mut link, 2, &rec, &opt).unwrap_err();
        assert!(matches!(e, ProvisionError::Operational { .. }), "{e}");
        assert!(e.to_string().contains("is operational") && e.to_string().contains("stop it"), "{e}");
    }

    #[test]
    fn a_wrong_or_missing_maker_key_is_refused_naming_the_module_and_backs_off() {
        let (mut link, opt, target, rec) = kit3_second_module_with_a_new_revision();
        let target = &target;
        let before = link.bus().emulator().flashed_record(1);
        let none = Options { maker_key: None, ..opt.clone() };
        let e = write_record(&mut link, target, &rec, &none).unwrap_err();
        assert!(matches!(e, WriteError::NoMakerKey { index: 1, .. }), "{e}");
        assert!(e.to_string().contains("--maker-key FILE"), "{e}");
        let wrong = Options { maker_key: Some(MakerKey([9; 32])), ..opt.clone() };
        for _ in 0..3 {
            let e = write_record(&mut link, target, &rec, &wrong).unwrap_err();
            assert!(matches!(e, WriteError::Aborted { index: 1, step: "service unlock", .. }), "{e}");
            let s = e.to_string();
            assert!(s.contains(&format!("module 2 (serial {})", target.serial)) && s.contains("wrong key"), "{s}");
        }
        // Three wrong answers: the module backs off, and says for how long.
        let e = write_record(&mut link, target, &rec, &opt).unwrap_err().to_string();
        assert!(
            e.contains("service challenge") && e.contains("back-off active") && e.contains("retry after 1 s"),
            "{e}"
        );
        assert_eq!(link.bus().emulator().flashed_record(1), before, "nothing was written");
        // After the back-off the right key writes.
        link.bus_mut().wait_us(1_000_000);
        assert_eq!(write_record(&mut link, target, &rec, &opt).unwrap(), rec);
    }

    #[test]
    fn maker_keys_parse_from_hex_or_raw_bytes_and_never_print() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";
        let k = MakerKey::parse(hex.as_bytes()).unwrap();
        assert_eq!(k.0[..3], [0x00, 0x11, 0x22]);
        assert_eq!(k.0[31], 0xFF);
        assert_eq!(MakerKey::parse(&[7u8; 32]).unwrap(), MakerKey([7; 32]));
        assert!(MakerKey::parse(b"0011").unwrap_err().contains("64 hexadecimal digits"));
        assert!(MakerKey::parse(&[0u8; 31]).is_err());
        assert_eq!(format!("{k:?}"), "MakerKey(<secret>)");
        assert_eq!(k.module_key(5), protocol::auth::module_key(&k.0, 5));
    }

    #[test]
    fn write_errors_number_the_module_from_1() {
        let e = WriteError::Aborted { index: 1, serial: 9, step: "service unlock", code: 0 };
        assert!(e.to_string().starts_with("module 2 (serial 9)"));
    }
}
