//! Record transfers over `can::transfer`: the block upload a coordinator reads a module's record
//! with, its checks (CRC, decode, serial, validation, joint count), and the service-mode download
//! that rewrites a record in a module's flash (used by `identify --write`).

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
