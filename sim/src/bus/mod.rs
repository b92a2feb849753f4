//! A bit-timed virtual CAN bus for many nodes in one process, on a virtual clock.
//!
//! The bus is the *phy* of the emulator (STYLE.md, smoltcp `phy/`): a [`Bus`] handle owns the
//! arbitration core and a [`Medium`] — what happens to a frame once it has been sent. The ideal
//! medium ([`Ideal`]) delivers every frame at its end of frame; the [`fault::FaultInjector`] and the
//! [`candump::Capture`] writer are wrappers around any medium, so they stack in either order:
//! `Capture<FaultInjector<Ideal>, _>` records what the receivers got, `FaultInjector<Capture<Ideal,
//! _>>` records the wire.
//!
//! # Timing
//!
//! Time is virtual, in nanoseconds internally (a 5 Mbit/s data bit is 200 ns), advanced only by
//! [`Bus::advance_to`] / [`Bus::run_until_idle`]: tests are deterministic and never sleep. Each
//! frame occupies the bus for its worst-case length from [`protocol::can::timing`] at the
//! configured [`BusTiming`] (classic frames at the nominal rate, FD frames split into nominal and
//! data phase), rounded to the nearest ns — every frame is charged its worst-case stuffing, as the
//! cycle budget is. Frames queued at virtual instant `t` contend when the clock next advances
//! past `t`; whenever the bus is idle, every endpoint's highest-priority pending frame contends
//! and the **lowest identifier wins** (bitwise
//! arbitration; an 11-bit id `x` beats a 29-bit id whose top 11 bits are `x`; equal identifiers
//! from two nodes — a collision on a real bus — go in attach order); a frame queued while another
//! is on the wire waits for its end. Delivered frames carry their completion timestamp. A node
//! thread's frame is queued at the virtual instant at which it calls `transmit`.
//!
//! # Endpoints
//!
//! [`Bus::endpoint`] attaches a node: an [`Endpoint`] implements [`embedded_can::nb::Can`] for
//! classic frames (what the firmware [`firmware::Node`] uses) and offers
//! [`Endpoint::transmit_fd`] / [`Endpoint::receive_fd`] for CAN FD frames up to 64 bytes (what a
//! board with an FD controller hands to [`firmware::Node::handle_frame`]). Endpoints are `Send`:
//! each node can run in its own thread while the emulator advances the clock. A node does not
//! receive its own frames. Transmit side: [`TX_MAILBOXES`] mailboxes; when they are full, a frame
//! of higher priority than the lowest-priority pending one displaces it (`Ok(Some(displaced))`,
//! as `embedded-can` specifies), otherwise `WouldBlock`. Receive side: [`RX_QUEUE`] frames per
//! kind; an overflow loses the new frame and the next `receive` reports
//! [`embedded_can::ErrorKind::Overrun`] once. An endpoint may install an acceptance filter
//! ([`Endpoint::set_acceptance_filter`], as a controller's filter banks): frames it rejects are
//! never queued; [`Bus::port_state`] / [`Endpoint::rx_ready`] tell whether a receive
//! would return something and whether the mailboxes are full or changed.

pub mod candump;
pub mod fault;
#[cfg(test)]
mod tests;

use embedded_can::{ExtendedId, Frame, Id, StandardId};
use protocol::can::timing::{self, IdFormat};
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};

pub use protocol::can::timing::Bus as BusTiming;

/// Transmit mailboxes per endpoint (as bxCAN / FDCAN TX buffers).
pub const TX_MAILBOXES: usize = 3;
/// Received frames buffered per endpoint and kind (classic / FD) before an overrun.
pub const RX_QUEUE: usize = 256;
/// [`Bus::run_until_idle`] gives up after this much virtual time, µs (a babbling node keeps the
/// bus busy forever).
pub const IDLE_LIMIT_US: u64 = 10_000_000;

/// Index of an endpoint on its bus, in attach order from 0.
pub type NodeIndex = usize;

// ---------------------------------------------------------------------------------------------
// Frames
// ---------------------------------------------------------------------------------------------

/// A classic or FD CAN frame, with the completion timestamp once it has been delivered.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: Id,
    len: u8,
    data: [u8; 64],
    fd: bool,
    brs: bool,
    remote: bool,
    timestamp_ns: u64,
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", candump::frame_text(self))?;
        if self.timestamp_ns != 0 {
            write!(f, " @{} ns", self.timestamp_ns)?;
        }
        Ok(())
    }
}

impl CanFrame {
    /// A CAN FD frame with `data` (up to 64 bytes, zero-padded to the next FD payload size), with
    /// bit-rate switch if `brs`. `None` above 64 bytes.
    pub fn new_fd(id: impl Into<Id>, data: &[u8], brs: bool) -> Option<CanFrame> {
        let len = timing::fd_padded_len(data.len())?;
        let mut d = [0u8; 64];
        d[..data.len()].copy_from_slice(data);
        Some(CanFrame { id: id.into(), len: len as u8, data: d, fd: true, brs, remote: false, timestamp_ns: 0 })
    }

    /// An 11-bit identifier frame: classic if `data` ≤ 8 bytes and not `fd`, else FD with BRS.
    pub fn standard(id: u16, data: &[u8], fd: bool) -> Option<CanFrame> {
        let id = StandardId::new(id)?;
        if fd {
            CanFrame::new_fd(id, data, true)
        } else {
            <CanFrame as Frame>::new(id, data)
        }
    }

    /// Whether this is a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        self.fd
    }
    /// Whether an FD frame's data phase is sent at the data bit rate.
    pub fn is_brs(&self) -> bool {
        self.brs
    }
    /// The 11-bit identifier, `None` for an extended frame.
    pub fn standard_id(&self) -> Option<u16> {
        match self.id {
            Id::Standard(s) => Some(s.as_raw()),
            Id::Extended(_) => None,
        }
    }
    /// End of frame on the bus (or delivery instant with an added delay), ns of virtual time; 0
    /// for a frame that has not been delivered.
    pub fn timestamp_ns(&self) -> u64 {
        self.timestamp_ns
    }
    /// [`CanFrame::timestamp_ns`] in whole µs (rounded down).
    pub fn timestamp_us(&self) -> u64 {
        self.timestamp_ns / 1000
    }
    /// The same frame with timestamp `t_ns`.
    pub fn with_timestamp_ns(mut self, t_ns: u64) -> CanFrame {
        self.timestamp_ns = t_ns;
        self
    }

    /// Arbitration key: the identifier bits in the order they go on the wire (base id, then
    /// SRR/IDE recessive, then the extension), lower wins; a data frame beats a remote frame.
    fn priority(&self) -> u64 {
        let rtr = self.remote as u64;
        match self.id {
            Id::Standard(s) => ((s.as_raw() as u64) << 20) | rtr << 19,
            Id::Extended(e) => {
                let raw = e.as_raw() as u64;
                ((raw >> 18) << 20) | (1 << 19) | ((raw & 0x3FFFF) << 1) | rtr
            }
        }
    }

    /// Worst-case duration on `bus`, ns (see [`protocol::can::timing`]); `None` for an FD frame on
    /// a classic bus.
    pub fn duration_ns(&self, bus: BusTiming) -> Option<u64> {
        let fmt = if self.is_extended() { IdFormat::Extended29 } else { IdFormat::Base11 };
        let data_len = if self.remote { 0 } else { self.len as usize };
        let (nominal, data) = match bus {
            BusTiming::Classic { bitrate } => (bitrate, bitrate),
            BusTiming::Fd { nominal, data } => (nominal, data),
        };
        if nominal == 0 || data == 0 {
            return None;
        }
        let ns = if self.fd {
            if matches!(bus, BusTiming::Classic { .. }) {
                return None;
            }
            timing::fd_frame_bits(fmt, data_len, self.brs).ok()?.duration_ns(nominal, data)
        } else {
            timing::classic_frame_bits(fmt, data_len).ok()? as f64 * 1e9 / nominal as f64
        };
        Some(ns.round() as u64)
    }
}

impl firmware::FdFrame for CanFrame {
    fn new_fd(id: embedded_can::StandardId, data: &[u8]) -> Option<Self> {
        CanFrame::new_fd(id, data, true)
    }
}

impl Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut d = [0u8; 64];
        d[..data.len()].copy_from_slice(data);
        Some(CanFrame {
            id: id.into(),
            len: data.len() as u8,
            data: d,
            fd: false,
            brs: false,
            remote: false,
            timestamp_ns: 0,
        })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(CanFrame {
            id: id.into(),
            len: dlc as u8,
            data: [0; 64],
            fd: false,
            brs: false,
            remote: true,
            timestamp_ns: 0,
        })
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        if self.fd {
            timing::fd_dlc(self.len as usize).unwrap_or(0) as usize
        } else {
            self.len as usize
        }
    }
    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.len as usize]
        }
    }
}

/// Builds an [`Id`] from a raw value: standard if `extended` is false.
pub fn raw_id(raw: u32, extended: bool) -> Option<Id> {
    if extended {
        ExtendedId::new(raw).map(Id::Extended)
    } else {
        u16::try_from(raw).ok().and_then(StandardId::new).map(Id::Standard)
    }
}

// ---------------------------------------------------------------------------------------------
// Medium: what happens to a frame once it is on the wire
// ---------------------------------------------------------------------------------------------

/// A frame that won arbitration and occupied the bus from `start_ns` to `end_ns`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transfer {
    /// The sending endpoint, `None` for a frame injected by the medium (a babbling node).
    pub sender: Option<NodeIndex>,
    /// The frame (timestamp = `end_ns`).
    pub frame: CanFrame,
    pub start_ns: u64,
    pub end_ns: u64,
}

/// What the receivers get of a [`Transfer`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Every receiver gets the frame at `at_ns` (≥ end of frame).
    Deliver { at_ns: u64 },
    /// Lost for every receiver without a trace (counted as dropped).
    Drop,
    /// Corrupted on the wire: every receiver's CRC check fails, the frame is lost for all of them
    /// (counted as a CRC error).
    Corrupt,
}

/// The medium of a [`Bus`]: decides the [`Fate`] of every frame, may silence endpoints (bus-off)
/// and may inject frames of its own (a babbling node). Wrappers forward to an inner medium.
pub trait Medium: Send {
    /// The fate of `t`, just completed on the wire.
    fn on_wire(&mut self, t: &Transfer) -> Fate;
    /// Whether endpoint `node` is bus-off at `now_ns` (its sends fail, it receives nothing).
    fn is_bus_off(&self, _node: NodeIndex, _now_ns: u64) -> bool {
        false
    }
    /// A frame the medium itself wants to send at `now_ns` (contends in arbitration like any
    /// endpoint's frame).
    fn contender(&mut self, _now_ns: u64) -> Option<CanFrame> {
        None
    }
    /// The earliest instant after `now_ns` at which [`Medium::contender`] or
    /// [`Medium::is_bus_off`] may change (the clock stops there while the bus is idle).
    fn next_change_ns(&self, _now_ns: u64) -> Option<u64> {
        None
    }
}

/// The ideal medium: every frame reaches every receiver at its end of frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct Ideal;

impl Medium for Ideal {
    fn on_wire(&mut self, t: &Transfer) -> Fate {
        Fate::Deliver { at_ns: t.end_ns }
    }
}

impl<M: Medium + ?Sized> Medium for Box<M> {
    fn on_wire(&mut self, t: &Transfer) -> Fate {
        (**self).on_wire(t)
    }
    fn is_bus_off(&self, node: NodeIndex, now_ns: u64) -> bool {
        (**self).is_bus_off(node, now_ns)
    }
    fn contender(&mut self, now_ns: u64) -> Option<CanFrame> {
        (**self).contender(now_ns)
    }
    fn next_change_ns(&self, now_ns: u64) -> Option<u64> {
        (**self).next_change_ns(now_ns)
    }
}

// ---------------------------------------------------------------------------------------------
// Core
// ---------------------------------------------------------------------------------------------

/// Why an endpoint operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BusError {
    /// The node is bus-off: nothing is sent (its pending frames are discarded).
    BusOff,
    /// Received frames were lost because the receive queue was full.
    Overrun,
    /// An FD frame on a classic bus.
    FdNotSupported,
}

impl embedded_can::Error for BusError {
    fn kind(&self) -> embedded_can::ErrorKind {
        match self {
            BusError::Overrun => embedded_can::ErrorKind::Overrun,
            BusError::BusOff | BusError::FdNotSupported => embedded_can::ErrorKind::Other,
        }
    }
}

/// The CAN error state of an endpoint as its controller reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeState {
    ErrorActive,
    BusOff,
}

/// Bus statistics since [`Bus::reset_stats`] (or the start).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BusStats {
    /// Frames that occupied the bus (delivered, dropped and corrupted).
    pub frames: u64,
    /// Of `frames`, delivered to the receivers.
    pub delivered: u64,
    /// Of `frames`, dropped by the medium.
    pub dropped: u64,
    /// Of `frames`, corrupted on the wire (CRC error at every receiver).
    pub crc_errors: u64,
    /// Of `frames`, sent by the medium itself (babbling node).
    pub injected: u64,
    /// Time the bus was occupied, ns (a frame in flight counts up to now).
    pub busy_ns: u64,
    /// Virtual time covered, ns.
    pub elapsed_ns: u64,
}

impl BusStats {
    /// Bus load: busy time / elapsed time (0 before any time has passed).
    pub fn load(&self) -> f64 {
        if self.elapsed_ns == 0 {
            0.0
        } else {
            self.busy_ns as f64 / self.elapsed_ns as f64
        }
    }
}

#[derive(Default)]
struct Port {
    /// Pending transmit frames with their queue sequence number (FIFO among equal ids).
    tx: Vec<(u64, CanFrame)>,
    rx: VecDeque<CanFrame>,
    rx_fd: VecDeque<CanFrame>,
    overrun: bool,
    sent: u64,
    received: u64,
    /// Unplugged or powered off ([`Endpoint::detach`]): receives nothing, sends nothing.
    detached: bool,
    /// Receive acceptance filter ([`Endpoint::set_acceptance_filter`]).
    filter: Option<AcceptanceFilter>,
    /// Counts every change of `tx` (queued, displaced, won arbitration, discarded).
    tx_epoch: u64,
}

/// What [`Bus::port_state`] reports of an endpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PortState {
    /// A `receive` would return something (a classic or FD frame, or an overrun error).
    pub rx_ready: bool,
    /// Every transmit mailbox is taken, and the endpoint is attached and not bus-off.
    pub tx_full: bool,
    /// Changes whenever the transmit mailboxes change.
    pub tx_epoch: u64,
    /// The endpoint is bus-off ([`Endpoint::state`]).
    pub bus_off: bool,
}

/// A receive acceptance filter: frames for which it returns `false` are not received
/// (as a CAN controller's identifier filter banks; see [`Endpoint::set_acceptance_filter`]).
pub type AcceptanceFilter = fn(&CanFrame) -> bool;

struct Core<M> {
    timing: BusTiming,
    medium: M,
    now_ns: u64,
    /// Frame on the wire.
    in_flight: Option<Transfer>,
    /// Deliveries held back by the medium, by instant (then order).
    delayed: BTreeMap<(u64, u64), Transfer>,
    ports: Vec<Port>,
    seq: u64,
    stats: BusStats,
    stats_start_ns: u64,
    /// Busy time of completed frames since the stats start (the in-flight part is added on read).
    busy_done_ns: u64,
}

impl<M: Medium> Core<M> {
    fn bus_off(&self, node: NodeIndex) -> bool {
        self.medium.is_bus_off(node, self.now_ns)
    }

    /// Starts the next frame if the bus is idle and someone contends at `now_ns`.
    fn arbitrate(&mut self) {
        if self.in_flight.is_some() {
            return;
        }
        let now = self.now_ns;
        // The medium's own frame (babbler) first, so that it wins ties.
        let mut best: Option<(u64, Option<NodeIndex>, CanFrame)> =
            self.medium.contender(now).map(|f| (f.priority(), None, f));
        for i in 0..self.ports.len() {
            if self.bus_off(i) {
                if !self.ports[i].tx.is_empty() {
                    self.ports[i].tx.clear();
                    self.ports[i].tx_epoch += 1;
                }
                continue;
            }
            let Some(&(_, f)) = self.ports[i].tx.iter().min_by_key(|(s, f)| (f.priority(), *s)) else { continue };
            if best.as_ref().is_none_or(|(p, _, _)| f.priority() < *p) {
                best = Some((f.priority(), Some(i), f));
            }
        }
        let Some((_, sender, frame)) = best else { return };
        let dur = frame.duration_ns(self.timing).unwrap_or(0);
        if let Some(i) = sender {
            let port = &mut self.ports[i];
            let k = port.tx.iter().enumerate().min_by_key(|(_, (s, f))| (f.priority(), *s)).map(|(k, _)| k).unwrap();
            port.tx.remove(k);
            port.tx_epoch += 1;
        }
        let end = now + dur;
        self.in_flight = Some(Transfer { sender, frame: frame.with_timestamp_ns(end), start_ns: now, end_ns: end });
    }

    fn complete(&mut self, t: Transfer) {
        self.busy_done_ns += t.end_ns - t.start_ns.max(self.stats_start_ns).min(t.end_ns);
        self.stats.frames += 1;
        if let Some(s) = t.sender {
            self.ports[s].sent += 1;
        } else {
            self.stats.injected += 1;
        }
        match self.medium.on_wire(&t) {
            Fate::Deliver { at_ns } => {
                self.stats.delivered += 1;
                let at = at_ns.max(t.end_ns);
                self.seq += 1;
                self.delayed.insert((at, self.seq), Transfer { frame: t.frame.with_timestamp_ns(at), ..t });
            }
            Fate::Drop => self.stats.dropped += 1,
            Fate::Corrupt => self.stats.crc_errors += 1,
        }
    }

    fn release_deliveries(&mut self) {
        while let Some((&(at, k), _)) = self.delayed.iter().next() {
            if at > self.now_ns {
                break;
            }
            let t = self.delayed.remove(&(at, k)).unwrap();
            for i in 0..self.ports.len() {
                if Some(i) == t.sender || self.bus_off(i) || self.ports[i].detached {
                    continue;
                }
                let p = &mut self.ports[i];
                if p.filter.is_some_and(|accept| !accept(&t.frame)) {
                    continue;
                }
                let q = if t.frame.fd { &mut p.rx_fd } else { &mut p.rx };
                if q.len() >= RX_QUEUE {
                    p.overrun = true;
                } else {
                    q.push_back(t.frame);
                    p.received += 1;
                }
            }
        }
    }

    fn pending(&self) -> bool {
        self.in_flight.is_some()
            || !self.delayed.is_empty()
            || self.ports.iter().enumerate().any(|(i, p)| !p.tx.is_empty() && !self.bus_off(i))
    }

    /// Advances the clock to `t_ns`, running arbitration, frames and deliveries on the way.
    fn advance_to(&mut self, t_ns: u64) {
        loop {
            self.release_deliveries();
            self.arbitrate();
            // Next event: end of the frame in flight, a held-back delivery, a medium change.
            let mut next = t_ns;
            if let Some(f) = &self.in_flight {
                next = next.min(f.end_ns);
            }
            if let Some((&(at, _), _)) = self.delayed.iter().next() {
                next = next.min(at);
            }
            if self.in_flight.is_none() {
                if let Some(c) = self.medium.next_change_ns(self.now_ns) {
                    if c > self.now_ns {
                        next = next.min(c);
                    }
                }
            }
            let next = next.max(self.now_ns);
            self.now_ns = next;
            if let Some(f) = self.in_flight {
                if f.end_ns <= self.now_ns {
                    self.in_flight = None;
                    self.complete(f);
                    continue;
                }
            }
            if self.now_ns >= t_ns {
                self.release_deliveries();
                break;
            }
        }
    }

    fn stats(&self) -> BusStats {
        let mut s = self.stats;
        s.busy_ns = self.busy_done_ns
            + self.in_flight.map_or(0, |f| self.now_ns.saturating_sub(f.start_ns.max(self.stats_start_ns)));
        s.elapsed_ns = self.now_ns - self.stats_start_ns;
        s
    }
}

// ---------------------------------------------------------------------------------------------
// Bus handle
// ---------------------------------------------------------------------------------------------

/// The virtual bus: a cloneable handle (all clones and endpoints share one core).
pub struct Bus<M: Medium = Ideal> {
    core: Arc<Mutex<Core<M>>>,
}

impl<M: Medium> Clone for Bus<M> {
    fn clone(&self) -> Self {
        Bus { core: self.core.clone() }
    }
}

impl Bus<Ideal> {
    /// An ideal bus at `timing`.
    pub fn ideal(timing: BusTiming) -> Bus<Ideal> {
        Bus::new(timing, Ideal)
    }
}

impl<M: Medium> Bus<M> {
    /// A bus at `timing` over `medium` (e.g. a [`fault::FaultInjector`] or a [`candump::Capture`]
    /// around [`Ideal`]), at virtual time 0.
    pub fn new(timing: BusTiming, medium: M) -> Bus<M> {
        Bus {
            core: Arc::new(Mutex::new(Core {
                timing,
                medium,
                now_ns: 0,
                in_flight: None,
                delayed: BTreeMap::new(),
                ports: Vec::new(),
                seq: 0,
                stats: BusStats::default(),
                stats_start_ns: 0,
                busy_done_ns: 0,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Core<M>> {
        // A node thread that panicked leaves consistent data behind (every update is complete).
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Attaches a new node; its [`NodeIndex`] is the attach order.
    pub fn endpoint(&self) -> Endpoint<M> {
        let mut c = self.lock();
        c.ports.push(Port::default());
        Endpoint { bus: self.clone(), me: c.ports.len() - 1, seen: NodeState::ErrorActive }
    }

    /// The configured bit rates.
    pub fn timing(&self) -> BusTiming {
        self.lock().timing
    }

    /// Virtual time, ns.
    pub fn now_ns(&self) -> u64 {
        self.lock().now_ns
    }
    /// Virtual time, µs (rounded down).
    pub fn now_us(&self) -> u64 {
        self.now_ns() / 1000
    }

    /// Advances the virtual clock to `t_us` (no-op if already later), sending and delivering
    /// every frame whose time has come.
    pub fn advance_to(&self, t_us: u64) {
        self.advance_to_ns(t_us.saturating_mul(1000));
    }

    /// [`Bus::advance_to`] in ns.
    pub fn advance_to_ns(&self, t_ns: u64) {
        let mut c = self.lock();
        if t_ns > c.now_ns {
            c.advance_to(t_ns);
        } else {
            c.release_deliveries();
        }
    }

    /// Advances by `us` microseconds.
    pub fn advance_by(&self, us: u64) {
        let t = self.now_ns() + us * 1000;
        self.advance_to_ns(t);
    }

    /// Runs until no endpoint has a frame pending, none is on the wire and every delivery is
    /// done (at most [`IDLE_LIMIT_US`] of virtual time); returns the time, µs. Frames the medium
    /// injects (a babbler) do not keep it running, but do keep the bus busy.
    pub fn run_until_idle(&self) -> u64 {
        let mut c = self.lock();
        let limit = c.now_ns + IDLE_LIMIT_US * 1000;
        c.arbitrate();
        while c.pending() && c.now_ns < limit {
            let next = match (&c.in_flight, c.delayed.keys().next()) {
                (Some(f), Some(&(at, _))) => f.end_ns.min(at),
                (Some(f), None) => f.end_ns,
                (None, Some(&(at, _))) => at,
                (None, None) => c.now_ns + 1,
            };
            let next = next.max(c.now_ns + 1).min(limit);
            c.advance_to(next);
        }
        c.now_ns / 1000
    }

    /// Statistics since the last [`Bus::reset_stats`].
    pub fn stats(&self) -> BusStats {
        self.lock().stats()
    }

    /// Restarts the statistics at the current instant.
    pub fn reset_stats(&self) {
        let mut c = self.lock();
        c.stats = BusStats::default();
        c.stats_start_ns = c.now_ns;
        c.busy_done_ns = 0;
    }

    /// Runs `f` on the medium (to read a fault injector's counters, change its settings, flush a
    /// capture).
    pub fn with_medium<R>(&self, f: impl FnOnce(&mut M) -> R) -> R {
        f(&mut self.lock().medium)
    }

    /// The [`PortState`] of every endpoint of `nodes`, under one lock; written to `out`.
    pub fn port_state(&self, nodes: &[NodeIndex], out: &mut Vec<PortState>) {
        let c = self.lock();
        out.clear();
        out.extend(nodes.iter().map(|&i| match c.ports.get(i) {
            Some(p) => PortState {
                rx_ready: !p.rx.is_empty() || !p.rx_fd.is_empty() || p.overrun,
                tx_full: p.tx.len() >= TX_MAILBOXES && !p.detached && !c.bus_off(i),
                tx_epoch: p.tx_epoch,
                bus_off: c.bus_off(i),
            },
            None => PortState::default(),
        }));
    }

    /// A [`firmware::Clock`] reading this bus's virtual time.
    pub fn clock(&self) -> BusClock<M> {
        BusClock { bus: self.clone() }
    }
}

/// The bus's virtual clock as a [`firmware::Clock`].
pub struct BusClock<M: Medium = Ideal> {
    bus: Bus<M>,
}

impl<M: Medium> Clone for BusClock<M> {
    fn clone(&self) -> Self {
        BusClock { bus: self.bus.clone() }
    }
}

impl<M: Medium> firmware::Clock for BusClock<M> {
    fn now_us(&mut self) -> u64 {
        self.bus.now_us()
    }
}

// ---------------------------------------------------------------------------------------------
// Endpoint
// ---------------------------------------------------------------------------------------------

/// One node's CAN controller on a [`Bus`].
pub struct Endpoint<M: Medium = Ideal> {
    bus: Bus<M>,
    me: NodeIndex,
    /// The state [`Endpoint::state_changed`] last reported.
    seen: NodeState,
}

impl<M: Medium> Endpoint<M> {
    /// This endpoint's index on the bus.
    pub fn index(&self) -> NodeIndex {
        self.me
    }

    /// The bus this endpoint is attached to.
    pub fn bus(&self) -> &Bus<M> {
        &self.bus
    }

    /// The controller's error state (what a board driver polls to call
    /// [`firmware::Node::bus_off`]).
    pub fn state(&self) -> NodeState {
        if self.bus.lock().bus_off(self.me) {
            NodeState::BusOff
        } else {
            NodeState::ErrorActive
        }
    }

    /// The new state if it changed since the last call (the controller's status-change
    /// interrupt): a board loop calls [`firmware::Node::bus_off`] on `Some(NodeState::BusOff)`.
    pub fn state_changed(&mut self) -> Option<NodeState> {
        let now = self.state();
        (now != self.seen).then(|| {
            self.seen = now;
            now
        })
    }

    /// Takes this controller off the bus for good, as when its module is unplugged or powered
    /// off: pending transmit frames and received frames are discarded (a frame already on the
    /// wire completes), nothing more is delivered to it, and [`Endpoint::send`] answers
    /// `WouldBlock`. A module that powers up again gets a new endpoint.
    pub fn detach(&mut self) {
        let mut c = self.bus.lock();
        let p = &mut c.ports[self.me];
        p.detached = true;
        p.tx.clear();
        p.tx_epoch += 1;
        p.rx.clear();
        p.rx_fd.clear();
        p.overrun = false;
    }

    /// Whether [`Endpoint::detach`] was called.
    pub fn is_detached(&self) -> bool {
        self.bus.lock().ports[self.me].detached
    }

    /// Frames this endpoint got onto the bus, frames it received.
    pub fn counters(&self) -> (u64, u64) {
        let c = self.bus.lock();
        (c.ports[self.me].sent, c.ports[self.me].received)
    }

    /// Installs (`Some`) or removes (`None`) the receive acceptance filter (classic and FD
    /// frames): a frame it rejects is not queued, not counted as received and cannot overrun the
    /// queue. Takes effect for deliveries from now on.
    pub fn set_acceptance_filter(&mut self, filter: Option<AcceptanceFilter>) {
        self.bus.lock().ports[self.me].filter = filter;
    }

    /// Whether [`embedded_can::nb::Can::receive`] would return something now (a classic or FD
    /// frame, or an overrun error).
    pub fn rx_ready(&self) -> bool {
        let c = self.bus.lock();
        let p = &c.ports[self.me];
        !p.rx.is_empty() || !p.rx_fd.is_empty() || p.overrun
    }

    /// Frames waiting in this endpoint's mailboxes.
    pub fn pending(&self) -> usize {
        self.bus.lock().ports[self.me].tx.len()
    }

    /// Queues any frame (classic or FD) for transmission; see the module doc for the mailbox rules.
    /// A bus-off endpoint gets `Err(Other(BusError::BusOff))`.
    pub fn send(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, BusError> {
        let mut c = self.bus.lock();
        if frame.fd && matches!(c.timing, BusTiming::Classic { .. }) {
            return Err(nb::Error::Other(BusError::FdNotSupported));
        }
        if c.bus_off(self.me) {
            return Err(nb::Error::Other(BusError::BusOff));
        }
        if c.ports[self.me].detached {
            return Err(nb::Error::WouldBlock);
        }
        c.seq += 1;
        let seq = c.seq;
        let f = frame.with_timestamp_ns(0);
        let port = &mut c.ports[self.me];
        let mut displaced = None;
        if port.tx.len() >= TX_MAILBOXES {
            let (k, &(_, worst)) = port.tx.iter().enumerate().max_by_key(|(_, (s, f))| (f.priority(), *s)).unwrap();
            if f.priority() >= worst.priority() {
                return Err(nb::Error::WouldBlock);
            }
            port.tx.remove(k);
            displaced = Some(worst);
        }
        port.tx.push((seq, f));
        port.tx_epoch += 1;
        // Arbitration runs when the clock next advances: every frame queued at the same virtual
        // instant contends.
        Ok(displaced)
    }

    /// Queues a CAN FD frame with 11-bit identifier `id` and up to 64 bytes (padded to the next
    /// FD payload size), with bit-rate switch if `brs`.
    pub fn transmit_fd(&mut self, id: u16, data: &[u8], brs: bool) -> nb::Result<Option<CanFrame>, BusError> {
        let f = StandardId::new(id)
            .and_then(|s| CanFrame::new_fd(s, data, brs))
            .ok_or(nb::Error::Other(BusError::FdNotSupported))?;
        self.send(&f)
    }

    /// The next received CAN FD frame.
    pub fn receive_fd(&mut self) -> nb::Result<CanFrame, BusError> {
        let mut c = self.bus.lock();
        let p = &mut c.ports[self.me];
        p.rx_fd.pop_front().ok_or(nb::Error::WouldBlock)
    }

    /// The next received frame of either kind, in delivery order.
    pub fn receive_any(&mut self) -> nb::Result<CanFrame, BusError> {
        let mut c = self.bus.lock();
        let p = &mut c.ports[self.me];
        let fd_first = match (p.rx.front(), p.rx_fd.front()) {
            (Some(a), Some(b)) => b.timestamp_ns < a.timestamp_ns,
            (None, Some(_)) => true,
            _ => false,
        };
        let q = if fd_first { &mut p.rx_fd } else { &mut p.rx };
        q.pop_front().ok_or(nb::Error::WouldBlock)
    }

    /// Every frame received so far (both kinds, in delivery order).
    pub fn drain(&mut self) -> Vec<CanFrame> {
        let mut v = Vec::new();
        while let Ok(f) = self.receive_any() {
            v.push(f);
        }
        v
    }
}

impl<M: Medium> embedded_can::nb::Can for Endpoint<M> {
    type Frame = CanFrame;
    type Error = BusError;

    /// As [`Endpoint::send`], except that a bus-off controller answers `WouldBlock` (its
    /// mailboxes accept nothing until it is back on the bus), so the caller keeps its frames queued
    /// — what the firmware node expects to send its bus-off emergency after recovery.
    fn transmit(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, BusError> {
        match self.send(frame) {
            Err(nb::Error::Other(BusError::BusOff)) => Err(nb::Error::WouldBlock),
            r => r,
        }
    }

    /// The next received frame, classic or FD, in delivery order (an FD controller's receive
    /// FIFO; [`CanFrame`] carries either kind); a receive overrun is reported once.
    fn receive(&mut self) -> nb::Result<CanFrame, BusError> {
        {
            let mut c = self.bus.lock();
            let p = &mut c.ports[self.me];
            if p.overrun {
                p.overrun = false;
                return Err(nb::Error::Other(BusError::Overrun));
            }
        }
        self.receive_any()
    }
}
