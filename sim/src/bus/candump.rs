//! can-utils candump log format (`candump -L`, read by `canplayer`, `log2asc`, Wireshark…):
//!
//! ```text
//! (1436509052.249713) vcan0 123#DEADBEEF       classic, 11-bit id (3 hex digits)
//! (1436509052.250101) vcan0 12345678#01        classic, 29-bit id (8 hex digits)
//! (1436509052.250500) vcan0 123#R              remote frame (optionally R<dlc>)
//! (1436509052.251000) vcan0 108##1DEADBEEF     CAN FD: flags nibble after '##' (1 = BRS, 2 = ESI)
//! ```
//!
//! [`Capture`] is a [`Medium`] wrapper (smoltcp's `phy::PcapWriter` for a CAN bus) that writes
//! one line per frame the inner medium delivers, stamped with its delivery time (virtual seconds
//! since the bus started, plus a configurable epoch). [`parse_line`] reads the same lines back;
//! it is total (malformed input is an `Err`, never a panic).

use super::{raw_id, CanFrame, Fate, Medium, NodeIndex, Transfer};
use embedded_can::{Frame, Id};
use std::fmt::Write as _;
use std::io::Write;

/// FD flag: bit-rate switch.
pub const CANFD_BRS: u8 = 0x1;
/// FD flag: error-state indicator.
pub const CANFD_ESI: u8 = 0x2;

/// The `ID#DATA` / `ID##FDATA` part of a line.
pub fn frame_text(f: &CanFrame) -> String {
    let mut s = String::new();
    match f.id() {
        Id::Standard(id) => write!(s, "{:03X}", id.as_raw()),
        Id::Extended(id) => write!(s, "{:08X}", id.as_raw()),
    }
    .unwrap();
    if f.is_fd() {
        write!(s, "##{:X}", if f.is_brs() { CANFD_BRS } else { 0 }).unwrap();
    } else {
        s.push('#');
        if f.is_remote_frame() {
            s.push('R');
            if f.dlc() > 0 {
                write!(s, "{}", f.dlc()).unwrap();
            }
            return s;
        }
    }
    for b in f.data() {
        write!(s, "{b:02X}").unwrap();
    }
    s
}

/// One full log line (without newline): `(sec.usec) iface ID#DATA`, from time `t_us`.
pub fn line(t_us: u64, iface: &str, f: &CanFrame) -> String {
    format!("({}.{:06}) {} {}", t_us / 1_000_000, t_us % 1_000_000, iface, frame_text(f))
}

/// A parsed log line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    /// Timestamp, µs.
    pub t_us: u64,
    pub iface: String,
    /// The frame, with `timestamp_ns = t_us · 1000`.
    pub frame: CanFrame,
}

/// Why a line is not a candump log line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ParseError {
    Timestamp,
    Interface,
    Identifier,
    Data,
    Flags,
    Length,
}

impl core::fmt::Display for ParseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "candump line: bad {}",
            match self {
                ParseError::Timestamp => "timestamp",
                ParseError::Interface => "interface",
                ParseError::Identifier => "identifier",
                ParseError::Data => "data",
                ParseError::Flags => "FD flags",
                ParseError::Length => "length",
            }
        )
    }
}

impl std::error::Error for ParseError {}

fn hex_bytes(s: &str) -> Result<Vec<u8>, ParseError> {
    if !s.len().is_multiple_of(2) || !s.is_ascii() {
        return Err(ParseError::Data);
    }
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).map_err(|_| ParseError::Data)).collect()
}

/// Parses one candump log line (surrounding whitespace ignored).
pub fn parse_line(text: &str) -> Result<Record, ParseError> {
    let mut parts = text.split_whitespace();
    let ts = parts.next().ok_or(ParseError::Timestamp)?;
    let ts = ts.strip_prefix('(').and_then(|t| t.strip_suffix(')')).ok_or(ParseError::Timestamp)?;
    let (sec, usec) = ts.split_once('.').ok_or(ParseError::Timestamp)?;
    if usec.len() != 6 || !sec.bytes().all(|b| b.is_ascii_digit()) || !usec.bytes().all(|b| b.is_ascii_digit()) {
        return Err(ParseError::Timestamp);
    }
    let sec: u64 = sec.parse().map_err(|_| ParseError::Timestamp)?;
    let usec: u64 = usec.parse().map_err(|_| ParseError::Timestamp)?;
    let t_us = sec.checked_mul(1_000_000).and_then(|s| s.checked_add(usec)).ok_or(ParseError::Timestamp)?;
    let iface = parts.next().ok_or(ParseError::Interface)?.to_string();
    let body = parts.next().ok_or(ParseError::Identifier)?;
    if parts.next().is_some() {
        return Err(ParseError::Data);
    }
    let (id_text, rest) = body.split_once('#').ok_or(ParseError::Identifier)?;
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        _ => return Err(ParseError::Identifier),
    };
    if !id_text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(ParseError::Identifier);
    }
    let raw = u32::from_str_radix(id_text, 16).map_err(|_| ParseError::Identifier)?;
    let id = raw_id(raw, extended).ok_or(ParseError::Identifier)?;
    let frame = if let Some(fd) = rest.strip_prefix('#') {
        let mut chars = fd.chars();
        let flags = chars.next().and_then(|c| c.to_digit(16)).ok_or(ParseError::Flags)? as u8;
        if flags & !(CANFD_BRS | CANFD_ESI) != 0 {
            return Err(ParseError::Flags);
        }
        let data = hex_bytes(chars.as_str())?;
        if protocol::can::timing::fd_dlc(data.len()).is_none() {
            return Err(ParseError::Length);
        }
        CanFrame::new_fd(id, &data, flags & CANFD_BRS != 0).ok_or(ParseError::Length)?
    } else if let Some(r) = rest.strip_prefix('R') {
        let dlc = if r.is_empty() { 0 } else { r.parse::<usize>().map_err(|_| ParseError::Length)? };
        CanFrame::new_remote(id, dlc).ok_or(ParseError::Length)?
    } else {
        let data = hex_bytes(rest)?;
        <CanFrame as Frame>::new(id, &data).ok_or(ParseError::Length)?
    };
    Ok(Record { t_us, iface, frame: frame.with_timestamp_ns(t_us.saturating_mul(1000)) })
}

/// Parses every non-empty line of a log.
pub fn parse_log(text: &str) -> Result<Vec<Record>, (usize, ParseError)> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_line(l).map_err(|e| (i + 1, e)))
        .collect()
}

/// A [`Medium`] wrapper writing every frame the inner medium delivers to `out` in candump log
/// format. Write errors are counted, not fatal (the bus keeps running).
pub struct Capture<M, W: Write> {
    inner: M,
    out: W,
    iface: String,
    epoch_us: u64,
    lines: u64,
    write_errors: u64,
}

impl<M: Medium, W: Write> Capture<M, W> {
    /// Captures `inner` to `out` as interface `vcan0`, time 0 = `(0.000000)`.
    pub fn new(inner: M, out: W) -> Self {
        Capture { inner, out, iface: "vcan0".to_string(), epoch_us: 0, lines: 0, write_errors: 0 }
    }
    /// Sets the interface name of the lines.
    pub fn iface(mut self, name: &str) -> Self {
        self.iface = name.to_string();
        self
    }
    /// Adds `epoch_us` to every timestamp (e.g. the wall-clock start of a run).
    pub fn epoch_us(mut self, epoch_us: u64) -> Self {
        self.epoch_us = epoch_us;
        self
    }
    /// Lines written, write errors.
    pub fn counters(&self) -> (u64, u64) {
        (self.lines, self.write_errors)
    }
    /// The output.
    pub fn output(&mut self) -> &mut W {
        &mut self.out
    }
    /// The wrapped medium.
    pub fn inner_mut(&mut self) -> &mut M {
        &mut self.inner
    }
    /// Flushes and returns the output.
    pub fn into_output(mut self) -> W {
        let _ = self.out.flush();
        self.out
    }
}

impl<M: Medium, W: Write + Send> Medium for Capture<M, W> {
    fn on_wire(&mut self, t: &Transfer) -> Fate {
        let fate = self.inner.on_wire(t);
        if let Fate::Deliver { at_ns } = fate {
            let l = line(self.epoch_us + at_ns / 1000, &self.iface, &t.frame);
            match writeln!(self.out, "{l}") {
                Ok(()) => self.lines += 1,
                Err(_) => self.write_errors += 1,
            }
        }
        fate
    }
    fn is_bus_off(&self, node: NodeIndex, now_ns: u64) -> bool {
        self.inner.is_bus_off(node, now_ns)
    }
    fn contender(&mut self, now_ns: u64) -> Option<CanFrame> {
        self.inner.contender(now_ns)
    }
    fn next_change_ns(&self, now_ns: u64) -> Option<u64> {
        self.inner.next_change_ns(now_ns)
    }
}
