//! The coordinator's start-up: discovery in chain order, record upload, validation, synthesis.
//!
//! # Discovery (protocol `can::discovery`)
//!
//! Module 0's enable-in is driven by the host, so exactly one unaddressed module listens at a time.
//! The coordinator sends `Query`; the enabled module answers `Identify{serial, outputs}`; the
//! coordinator assigns it the next free address and the first joint slot (`Assign`), the module
//! acknowledges with its joint count `J` (it takes `J` consecutive addresses, at least one) and
//! boots up. Then `EnableSuccessor` on each output connector in turn, until one reports a module
//! present (`occupied`); that module is queried next. The chain ends at a module with no module
//! behind any connector. A module that is present behind an enabled connector but does not answer
//! within [`Options::timeout_us`] is *silent*.
//!
//! # Records
//!
//! Each record is uploaded over the block transfer (`can::transfer`), its CRC checked against
//! the module's `UploadEnd`, decoded, its serial compared with the discovered one, validated with
//! `protocol::validate`, and its joint count compared with the address acknowledgement. Then the
//! model is synthesized from the records in chain order.
//!
//! # Lost frames
//!
//! Every request is repeated up to [`Options::retries`] times when unanswered (all discovery and
//! transfer requests are idempotent). A block that stops short is acknowledged up to its last
//! in-order segment, so the module resends the rest; a failed upload or a CRC mismatch restarts
//! the upload. A lost address acknowledgement cannot be asked for again (an addressed module
//! ignores further assignments), so the chain is reset (`Reset`, sent twice) and walked again.

use crate::bus::{BusError, CanBus, Frame};
use crate::model::ModuleInstance;
use crate::synthesis::{synthesize, Synthesis, SynthesisError};
use protocol::can::discovery::{Command, Reply};
use protocol::can::ids::NodeId;
use protocol::can::transfer::{transfer_crc, Request, Response};
use protocol::can::Message;
use protocol::{ModuleData, ModuleRecord};
use std::collections::VecDeque;

/// Discovery options.
#[derive(Clone, Debug)]
pub struct Options {
    /// Number of modules expected in the chain, if known: fewer is [`DiscoverError::Missing`],
    /// more [`DiscoverError::Unexpected`].
    pub expected: Option<usize>,
    /// How long to wait for any one answer, µs.
    pub timeout_us: u64,
    /// Block size requested for record uploads.
    pub block_size: u8,
    /// Poll period while waiting, µs.
    pub poll_us: u64,
    /// How often an unanswered request is repeated (a frame may be lost on the bus); a record
    /// upload that fails is restarted as often.
    pub retries: u8,
}

impl Default for Options {
    fn default() -> Self {
        Options { expected: None, timeout_us: 20_000, block_size: 32, poll_us: 100, retries: 2 }
    }
}

/// One discovered module, in chain order.
#[derive(Clone, Debug, PartialEq)]
pub struct Discovered {
    /// Position in the chain (0-based).
    pub index: usize,
    /// First node address; the module occupies `joints.max(1)` consecutive addresses.
    pub address: NodeId,
    pub serial: u32,
    pub type_id: u16,
    /// Number of output connectors.
    pub outputs: u8,
    /// Output connector the next module hangs on (`None` for the last module).
    pub connector: Option<u8>,
    /// Joint count from the address acknowledgement.
    pub joints: u8,
    /// Index of its first joint in the arm.
    pub first_joint: u8,
    /// The record as uploaded (f32).
    pub record: ModuleRecord,
}

/// Everything discovery found.
#[derive(Clone, Debug)]
pub struct Discovery {
    pub modules: Vec<Discovered>,
    /// Synthesis input: the records as f64 with the connectors found.
    pub instances: Vec<ModuleInstance>,
    pub synthesis: Synthesis,
}

impl Discovery {
    pub fn dof(&self) -> usize {
        self.modules.iter().map(|m| m.joints as usize).sum()
    }
}

/// Why discovery failed.
#[derive(Debug, thiserror::Error)]
pub enum DiscoverError {
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("no module answered the discovery query within {timeout_us} µs")]
    NoModule { timeout_us: u64 },
    #[error("missing module: the chain ends after {found} module(s), {expected} expected")]
    Missing { found: usize, expected: usize },
    #[error("unexpected module {index} (serial {serial}): {expected} module(s) expected")]
    Unexpected { index: usize, serial: u32, expected: usize },
    #[error("duplicate serial {serial}: module {index} has the serial of module {first}")]
    Duplicate { index: usize, serial: u32, first: usize },
    #[error("silent module {index}: present behind connector {connector} of module {prev} (serial {prev_serial}), enabled, but no {what} within {timeout_us} µs")]
    Silent { index: usize, prev: usize, prev_serial: u32, connector: u8, what: &'static str, timeout_us: u64 },
    #[error("module {index} (serial {serial}): no {what} within {timeout_us} µs")]
    NoAnswer { index: usize, serial: u32, what: &'static str, timeout_us: u64 },
    #[error("corrupt record of module {index} (serial {serial}): {reason}")]
    Corrupt { index: usize, serial: u32, reason: String },
    #[error("module {index} (serial {serial}): upload aborted by the module with code {code:#010x}")]
    Aborted { index: usize, serial: u32, code: u32 },
    #[error("too many joints: module {index} (serial {serial}) would need addresses beyond the node range")]
    Addresses { index: usize, serial: u32 },
    #[error("synthesis: {0}")]
    Synthesis(#[from] SynthesisError),
}

/// The coordinator's view of a bus: sends messages, waits for answers.
pub struct Link<B> {
    bus: B,
    pending: VecDeque<(u64, Message)>,
    poll_us: u64,
    /// Frames that did not parse as protocol messages.
    pub unparsable: u64,
}

impl<B: CanBus> Link<B> {
    pub fn new(bus: B, poll_us: u64) -> Self {
        Link { bus, pending: VecDeque::new(), poll_us: poll_us.max(1), unparsable: 0 }
    }
    pub fn bus(&self) -> &B {
        &self.bus
    }
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }
    pub fn into_bus(self) -> B {
        self.bus
    }

    pub fn send(&mut self, m: &Message) -> Result<(), BusError> {
        let mut buf = [0u8; protocol::can::MAX_PAYLOAD];
        let (id, len) =
            m.emit(&mut buf).map_err(|_| BusError::BadFrame { id: m.id(), len: 0, what: "message does not encode" })?;
        self.bus.send(&Frame::new(id, &buf[..len], len > 8)?)
    }

    fn fill(&mut self) -> Result<(), BusError> {
        while let Some(f) = self.bus.recv()? {
            match Message::parse(f.id, &f.data) {
                Ok(m) => self.pending.push_back((f.t_us, m)),
                Err(_) => self.unparsable += 1,
            }
        }
        Ok(())
    }

    /// Drops everything received so far (stale answers to earlier requests).
    pub fn flush(&mut self) -> Result<(), BusError> {
        self.fill()?;
        self.pending.clear();
        Ok(())
    }

    /// Sends `m` and waits up to `timeout_us` for an answer `pick` accepts; repeats `m` up to
    /// `retries` times on no answer.
    pub fn ask<T>(
        &mut self,
        m: &Message,
        timeout_us: u64,
        retries: u8,
        mut pick: impl FnMut(&Message) -> Option<T>,
    ) -> Result<Option<T>, BusError> {
        self.flush()?;
        for _ in 0..=retries {
            self.send(m)?;
            if let Some(t) = self.wait(timeout_us, &mut pick)? {
                return Ok(Some(t));
            }
        }
        Ok(None)
    }

    /// Waits up to `timeout_us` for a message `pick` accepts; messages it does not accept are
    /// dropped. `None` on timeout.
    pub fn wait<T>(
        &mut self,
        timeout_us: u64,
        mut pick: impl FnMut(&Message) -> Option<T>,
    ) -> Result<Option<T>, BusError> {
        let end = self.bus.now_us() + timeout_us;
        loop {
            self.fill()?;
            while let Some((_, m)) = self.pending.pop_front() {
                if let Some(t) = pick(&m) {
                    return Ok(Some(t));
                }
            }
            if self.bus.now_us() >= end {
                return Ok(None);
            }
            self.bus.wait_us(self.poll_us);
        }
    }
}

/// What the chain walk found per module before the upload.
struct Walked {
    address: NodeId,
    serial: u32,
    type_id: u16,
    outputs: u8,
    connector: Option<u8>,
    joints: u8,
    first_joint: u8,
}

fn walk<B: CanBus>(link: &mut Link<B>, opt: &Options) -> Result<Vec<Walked>, DiscoverError> {
    let (t, r) = (opt.timeout_us, opt.retries);
    let mut found: Vec<Walked> = Vec::new();
    let (mut address, mut first_joint) = (1usize, 0u8);
    loop {
        let index = found.len();
        let ident = link.ask(&Message::DiscoveryCommand(Command::Query), t, r, |m| match m {
            Message::DiscoveryReply(Reply::Identify { serial, type_id, outputs }) => {
                Some((*serial, *type_id, *outputs))
            }
            _ => None,
        })?;
        let Some((serial, type_id, outputs)) = ident else {
            return Err(match found.last() {
                None => DiscoverError::NoModule { timeout_us: t },
                Some(p) => DiscoverError::Silent {
                    index,
                    prev: index - 1,
                    prev_serial: p.serial,
                    connector: p.connector.unwrap_or(0),
                    what: "answer to the discovery query",
                    timeout_us: t,
                },
            });
        };
        if let Some(first) = found.iter().position(|f| f.serial == serial) {
            return Err(DiscoverError::Duplicate { index, serial, first });
        }
        if let Some(expected) = opt.expected {
            if index >= expected {
                return Err(DiscoverError::Unexpected { index, serial, expected });
            }
        }
        let node =
            u8::try_from(address).ok().and_then(NodeId::new).ok_or(DiscoverError::Addresses { index, serial })?;
        let joints = link
            .ask(
                &Message::DiscoveryCommand(Command::Assign { serial, address: node, first_joint }),
                t,
                r,
                |m| match m {
                    Message::DiscoveryReply(Reply::AddressAck { serial: s, address: a, joints })
                        if *s == serial && *a == node =>
                    {
                        Some(*joints)
                    }
                    _ => None,
                },
            )?
            .ok_or(DiscoverError::NoAnswer { index, serial, what: "address acknowledgement", timeout_us: t })?;
        let mut connector = None;
        for c in 0..outputs {
            let occupied = link
                .ask(&Message::DiscoveryCommand(Command::EnableSuccessor { address: node, connector: c }), t, r, |m| {
                    match m {
                        Message::DiscoveryReply(Reply::Successor { address: a, occupied, .. }) if *a == node => {
                            Some(*occupied)
                        }
                        _ => None,
                    }
                })?
                .ok_or(DiscoverError::NoAnswer { index, serial, what: "successor report", timeout_us: t })?;
            if occupied & (1 << c) != 0 {
                connector = Some(c);
                break;
            }
        }
        found.push(Walked { address: node, serial, type_id, outputs, connector, joints, first_joint });
        address += joints.max(1) as usize;
        first_joint = first_joint.saturating_add(joints);
        if connector.is_none() {
            break;
        }
    }
    if let Some(expected) = opt.expected {
        if found.len() < expected {
            return Err(DiscoverError::Missing { found: found.len(), expected });
        }
    }
    Ok(found)
}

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
    protocol::validate::validate_module(&record, Some(index), &mut |p| problems.push(p));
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

/// Makes every module forget its address so that the chain can be discovered again: NMT
/// enter-pre-operational to all (a module acts on discovery commands only when pre-operational,
/// e.g. not after a run), then discovery `Reset`, sent twice, 5 ms apart; drops what was received
/// meanwhile. Call it with every drive disabled (a run's safe stop).
pub fn reset_chain<B: CanBus>(link: &mut Link<B>) -> Result<(), BusError> {
    use protocol::can::nmt::{NmtCommand, NmtCs};
    link.send(&Message::Nmt(NmtCommand { cs: NmtCs::EnterPreOperational, node: None }))?;
    link.bus_mut().wait_us(2_000);
    for _ in 0..2 {
        link.send(&Message::DiscoveryCommand(Command::Reset))?;
        link.bus_mut().wait_us(5_000);
    }
    link.flush()
}

/// Why a record write (service-mode download) failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("module {index} (serial {serial}): no {what} within {timeout_us} µs")]
    NoAnswer { index: usize, serial: u32, what: &'static str, timeout_us: u64 },
    #[error("module {index} (serial {serial}): {step} aborted by the module with code {code:#010x} ({})", abort_name(*code))]
    Aborted { index: usize, serial: u32, step: &'static str, code: u32 },
    #[error("module {index} (serial {serial}): the new record does not encode: {reason}")]
    Encode { index: usize, serial: u32, reason: String },
    #[error("module {index} (serial {serial}): read-back mismatch: {reason}")]
    ReadBack { index: usize, serial: u32, reason: String },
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
        A::ACCESS => "wrong unlock key",
        A::READ_ONLY => "write outside service mode",
        A::LENGTH => "length mismatch",
        A::INVALID_RECORD => "record fails validation",
        A::STORE => "flash write or read-back failed",
        A::STATE => "not allowed in this state: the module must be pre-operational with the drive disabled",
        _ => "unknown abort code",
    }
}

/// Writes `record` into the flash of discovered module `m` through service mode
/// (`can::transfer`): unlock with `service_key(serial)`, download (block transfer, resending from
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
    let len = protocol::encode(record, &mut buf).map_err(|e| WriteError::Encode {
        index,
        serial,
        reason: format!("{e:?}"),
    })?;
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

fn write_locked<B: CanBus>(link: &mut Link<B>, m: &Discovered, bytes: &[u8], opt: &Options) -> Result<(), WriteError> {
    use protocol::can::transfer::{service_key, Segmenter, ServiceOp};
    let (index, serial, address, t, r) = (m.index, m.serial, m.address, opt.timeout_us, opt.retries);
    let no = |what| WriteError::NoAnswer { index, serial, what, timeout_us: t };
    let aborted = |step, code: u32| WriteError::Aborted { index, serial, step, code };
    let crc = transfer_crc(bytes);
    // Unlock.
    let unlock = link.ask(
        &Message::Request(address, Request::ServiceUnlock { key: service_key(serial) }),
        t,
        r,
        |msg| match msg {
            Message::Response(a, Response::ServiceAck { op: ServiceOp::Unlock, .. }) if *a == address => Some(Ok(())),
            Message::Response(a, Response::Abort { code }) if *a == address => Some(Err(code.0)),
            _ => None,
        },
    )?;
    unlock.ok_or(no("service unlock acknowledgement"))?.map_err(|c| aborted("service unlock", c))?;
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

/// Discovers the chain on `link`, uploads and checks every record, synthesizes the model.
pub fn discover<B: CanBus>(link: &mut Link<B>, opt: &Options) -> Result<Discovery, DiscoverError> {
    // A lost address acknowledgement cannot be asked for again (an addressed module ignores
    // further assignments): reset the chain and walk it again.
    let mut attempt = 0;
    let walked = loop {
        match walk(link, opt) {
            Err(DiscoverError::NoAnswer { .. }) if attempt < opt.retries => {
                attempt += 1;
                for _ in 0..2 {
                    link.send(&Message::DiscoveryCommand(Command::Reset))?;
                    link.bus_mut().wait_us(opt.timeout_us.max(2_000) / 2);
                }
                link.flush()?;
            }
            r => break r?,
        }
    };
    let mut modules = Vec::new();
    for (index, w) in walked.into_iter().enumerate() {
        let mut attempt = 0;
        let (bytes, crc) = loop {
            let e = match upload(link, w.address, opt.block_size, opt.timeout_us, opt.retries)? {
                // A CRC mismatch may be a transfer hiccup: upload again; the last attempt's
                // mismatch is reported by `check_record`.
                Some(Ok((b, c))) if transfer_crc(&b) == c || attempt >= opt.retries => break (b, c),
                Some(Ok(_)) => DiscoverError::Corrupt { index, serial: w.serial, reason: "transfer CRC".into() },
                None => DiscoverError::NoAnswer {
                    index,
                    serial: w.serial,
                    what: "record upload",
                    timeout_us: opt.timeout_us,
                },
                Some(Err(code)) => DiscoverError::Aborted { index, serial: w.serial, code },
            };
            attempt += 1;
            if attempt > opt.retries {
                return Err(e);
            }
        };
        let record = check_record(index, w.serial, w.joints, &bytes, crc)?;
        if let Some(c) = w.connector {
            let mut problems = Vec::new();
            protocol::validate::validate_connector(&record, c as usize, Some(index), &mut |p| problems.push(p));
            if let Some(p) = problems.first() {
                return Err(DiscoverError::Corrupt {
                    index,
                    serial: w.serial,
                    reason: format!("successor on connector {c}: {p}"),
                });
            }
        }
        modules.push(Discovered {
            index,
            address: w.address,
            serial: w.serial,
            type_id: w.type_id,
            outputs: w.outputs,
            connector: w.connector,
            joints: w.joints,
            first_joint: w.first_joint,
            record,
        });
    }
    let instances: Vec<ModuleInstance> = modules
        .iter()
        .map(|m| ModuleInstance {
            data: m.record.map(&|x: f32| x as f64) as ModuleData<f64>,
            connector: m.connector.unwrap_or(0) as usize,
        })
        .collect();
    let synthesis = synthesize(&instances)?;
    Ok(Discovery { modules, instances, synthesis })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::{emulate, sim_serial, EmuBus};
    use crate::catalog::load_assembly;
    use sim::bus::fault::{FaultInjector, Faults};
    use sim::emulator::{Emulator, EmulatorOptions};

    fn asm(name: &str) -> Vec<ModuleInstance> {
        load_assembly(name, None).unwrap().modules
    }

    fn opts(expected: Option<usize>) -> Options {
        Options { expected, timeout_us: 10_000, ..Options::default() }
    }

    #[test]
    fn discovers_kit_iv_in_chain_order_with_addresses_from_joint_counts() {
        let m = asm("kit/IV");
        let mut link = Link::new(emulate(&m, EmulatorOptions::default()).unwrap(), 100);
        let d = discover(&mut link, &opts(Some(m.len()))).unwrap();
        assert_eq!(d.modules.len(), m.len());
        assert_eq!(d.dof(), 5);
        assert_eq!(d.synthesis.model.dof(), 5);
        let mut addr = 1;
        for (k, f) in d.modules.iter().enumerate() {
            assert_eq!(f.serial, sim_serial(&m[k], k));
            assert_eq!(f.address.get() as usize, addr);
            assert_eq!(f.joints as usize, m[k].data.joint_count());
            addr += (f.joints as usize).max(1);
            let expect = if k + 1 < m.len() { Some(m[k].connector as u8) } else { None };
            assert_eq!(f.connector, expect);
        }
    }

    #[test]
    fn discovery_survives_frame_loss() {
        let m = asm("kit/IV");
        let a: Vec<_> = m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        // 3 % of all frames lost: repeated requests, partial block acknowledgements, repeated
        // uploads and a chain reset after a lost address acknowledgement recover (40 seeds
        // checked while writing this; four here).
        let faults = Faults { drop_prob: 0.03, ..Faults::default() };
        for seed in [7, 21, 24, 37] {
            let emu = Emulator::with_medium(
                &a,
                EmulatorOptions::default(),
                FaultInjector::new(sim::bus::Ideal, faults, seed),
            )
            .unwrap();
            let mut link = Link::new(EmuBus::new(emu), 100);
            let d = discover(&mut link, &Options { retries: 5, ..opts(Some(m.len())) })
                .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            assert_eq!(d.dof(), 5);
            for (f, c) in d.modules.iter().zip(&m) {
                assert_eq!(f.record, c.data.map(&|x: f64| x as f32));
            }
            let lost = link.bus().emulator().bus().with_medium(|f| f.stats());
            assert!(lost.dropped > 0, "{lost:?}");
        }
    }

    #[test]
    fn a_missing_module_is_reported_when_the_count_is_given() {
        let m = asm("kit/IV");
        let mut bus = emulate(&m, EmulatorOptions::default()).unwrap();
        bus.emulator_mut().unplug(m.len() - 2);
        let mut link = Link::new(bus, 100);
        let e = discover(&mut link, &opts(Some(m.len()))).unwrap_err();
        assert!(
            matches!(e, DiscoverError::Missing { found, expected } if found == m.len() - 2 && expected == m.len()),
            "{e}"
        );
        // Without an expected count, the shorter chain is what there is.
        let m2 = asm("kit/IV");
        let mut bus = emulate(&m2, EmulatorOptions::default()).unwrap();
        bus.emulator_mut().unplug(m2.len() - 1);
        let mut link = Link::new(bus, 100);
        let d = discover(&mut link, &opts(None)).unwrap();
        assert_eq!(d.modules.len(), m2.len() - 1);
        assert_eq!(d.modules.last().unwrap().connector, None);
    }

    #[test]
    fn a_duplicate_serial_names_both_modules() {
        let m = asm("kit/III");
        let mut a: Vec<_> =
            m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        a[2].2 = a[0].2;
        let mut link = Link::new(EmuBus::new(Emulator::new(&a, EmulatorOptions::default()).unwrap()), 100);
        let e = discover(&mut link, &opts(None)).unwrap_err();
        assert!(matches!(e, DiscoverError::Duplicate { index: 2, first: 0, .. }), "{e}");
        assert!(e.to_string().contains("module 2") && e.to_string().contains("module 0"), "{e}");
    }

    #[test]
    fn a_silent_module_is_named() {
        let m = asm("kit/III");
        let a: Vec<_> = m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        let emu = Emulator::with_medium(
            &a,
            EmulatorOptions::default(),
            FaultInjector::new(sim::bus::Ideal, Faults::default(), 1),
        )
        .unwrap();
        // Module 1 (bus node 1) is bus-off from the start: plugged, enabled, but never heard.
        emu.bus().with_medium(|f| f.bus_off(1, 0));
        let mut link = Link::new(EmuBus::new(emu), 100);
        let e = discover(&mut link, &opts(None)).unwrap_err();
        assert!(matches!(e, DiscoverError::Silent { index: 1, prev: 0, .. }), "{e}");
        assert!(e.to_string().contains(&format!("serial {}", a[0].2)), "{e}");
    }

    #[test]
    fn a_corrupt_record_names_the_module_and_serial() {
        let m = asm("kit/III");
        let mut a: Vec<_> =
            m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        // Flash an invalid record into module 1 (the plant does not use the velocity limit; the
        // validation rejects a negative one).
        let protocol::Unit::Joint { limits, .. } =
            a[1].0.units.iter_mut().find(|u| matches!(u, protocol::Unit::Joint { .. })).unwrap()
        else {
            unreachable!()
        };
        limits.velocity_max = -1.0;
        let serial = a[1].2;
        let mut link = Link::new(EmuBus::new(Emulator::new(&a, EmulatorOptions::default()).unwrap()), 100);
        let e = discover(&mut link, &opts(None)).unwrap_err();
        assert!(
            matches!(&e, DiscoverError::Corrupt { index: 1, serial: s, reason } if *s == serial && reason.contains("invalid")),
            "{e}"
        );
        assert!(e.to_string().contains(&format!("module 1 (serial {serial})")), "{e}");
    }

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
            .contains("module 3 (serial 7): transfer CRC"));
        let mut flipped = bytes.to_vec();
        flipped[n / 2] ^= 0x40;
        let c = transfer_crc(&flipped);
        assert!(crc(check_record(0, 7, j, &flipped, c).unwrap_err()).contains("does not decode"));
        assert!(crc(check_record(0, 8, j, bytes, transfer_crc(bytes)).unwrap_err()).contains("holds serial 7"));
        assert!(crc(check_record(0, 7, j + 1, bytes, transfer_crc(bytes)).unwrap_err()).contains("acknowledged"));
    }

    #[test]
    fn write_record_commits_and_reads_back_and_refusals_name_the_module() {
        use protocol::can::nmt::{NmtCommand, NmtCs};
        let m = asm("kit/III");
        let mut link = Link::new(emulate(&m, EmulatorOptions::default()).unwrap(), 100);
        let opt = opts(Some(m.len()));
        let d = discover(&mut link, &opt).unwrap();
        let target = &d.modules[1];
        let mut rec = target.record.clone();
        rec.identity.revision += 1;
        let back = write_record(&mut link, target, &rec, &opt).unwrap();
        assert_eq!(back, rec);
        let mut buf = [0u8; protocol::MAX_RECORD_LEN];
        let n = protocol::encode(&rec, &mut buf).unwrap();
        assert_eq!(link.bus().emulator().flashed_record(1).as_deref(), Some(&buf[..n]));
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
        assert!(matches!(e, WriteError::Aborted { index: 1, step: "service unlock", .. }), "{e}");
        assert!(
            e.to_string().contains(&format!("module 1 (serial {})", target.serial))
                && e.to_string().contains("pre-operational"),
            "{e}"
        );
        // After reset_chain the chain is discovered again, with the new record.
        reset_chain(&mut link).unwrap();
        let again = discover(&mut link, &opt).unwrap();
        assert_eq!(again.modules[1].record, rec);
    }
}
