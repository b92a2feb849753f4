//! The fault injector: a [`Medium`] wrapper (smoltcp's `phy::FaultInjector` for a CAN bus).
//!
//! On top of whatever the inner medium decides it adds, from a seeded PRNG (deterministic runs):
//!
//! * **drop** with probability [`Faults::drop_prob`]: the frame occupied the bus but no receiver
//!   gets it;
//! * **corruption** with probability [`Faults::corrupt_prob`]: a bit error on the wire — every
//!   receiver's CRC check fails, so the frame is lost for all of them alike and counted as a CRC
//!   error (no automatic retransmission is modelled: the sender's controller has moved on);
//! * an **added delay** [`Faults::delay_us`] before delivery (timestamps show it);
//! * **bus-off** of a node from an instant on ([`FaultInjector::bus_off`]): its sends fail with
//!   [`super::BusError::BusOff`] (`WouldBlock` through `embedded_can::nb::Can`), its pending
//!   frames are discarded, it receives nothing, and its [`super::Endpoint::state`] reads
//!   [`super::NodeState::BusOff`] until [`FaultInjector::recover`]; [`super::Endpoint::state_changed`]
//!   reports the transition once (what a board loop turns into `Node::bus_off`);
//! * a **babbling node** ([`FaultInjector::babble`]): from an instant on, a frame with a
//!   high-priority identifier contends every time the bus goes idle, starving every larger id.

use super::{CanFrame, Fate, Medium, NodeIndex, Transfer};
use embedded_can::Id;

pub use crate::noise::SplitMix64;

/// Random fault settings (all off by default).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    /// Probability that a frame is lost for every receiver.
    pub drop_prob: f64,
    /// Probability that a frame is corrupted on the wire (CRC error at every receiver).
    pub corrupt_prob: f64,
    /// Added delay between end of frame and delivery, µs.
    pub delay_us: u64,
}

/// What the injector did, since construction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultStats {
    /// Frames seen on the wire.
    pub seen: u64,
    pub dropped: u64,
    pub corrupted: u64,
    pub delayed: u64,
    /// Frames sent by the babbler.
    pub babbled: u64,
}

#[derive(Clone, Copy, Debug)]
struct Babbler {
    frame: CanFrame,
    from_ns: u64,
    until_ns: u64,
}

/// A [`Medium`] wrapper that injects faults into `M`.
pub struct FaultInjector<M> {
    inner: M,
    faults: Faults,
    rng: SplitMix64,
    stats: FaultStats,
    /// (node, from_ns): bus-off from that instant on.
    bus_off: Vec<(NodeIndex, u64)>,
    babbler: Option<Babbler>,
}

impl<M: Medium> FaultInjector<M> {
    /// Wraps `inner` with `faults`, draws from a PRNG seeded with `seed`.
    pub fn new(inner: M, faults: Faults, seed: u64) -> Self {
        FaultInjector {
            inner,
            faults,
            rng: SplitMix64(seed),
            stats: FaultStats::default(),
            bus_off: Vec::new(),
            babbler: None,
        }
    }
    /// The current random fault settings.
    pub fn faults(&self) -> Faults {
        self.faults
    }
    /// Changes the random fault settings.
    pub fn set_faults(&mut self, faults: Faults) {
        self.faults = faults;
    }
    /// What the injector did so far.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }
    /// The wrapped medium.
    pub fn inner_mut(&mut self) -> &mut M {
        &mut self.inner
    }
    /// Node `node` goes bus-off at `at_us` (and stays off until [`FaultInjector::recover`]).
    pub fn bus_off(&mut self, node: NodeIndex, at_us: u64) {
        self.bus_off.retain(|(n, _)| *n != node);
        self.bus_off.push((node, at_us * 1000));
    }
    /// Node `node` is back on the bus (as after the 128 × 11 recessive bits of bus-off recovery).
    pub fn recover(&mut self, node: NodeIndex) {
        self.bus_off.retain(|(n, _)| *n != node);
    }
    /// A babbling node floods `frame` from `from_us` until `until_us` (exclusive; `u64::MAX` =
    /// for ever): it contends every time the bus is idle.
    pub fn babble(&mut self, frame: CanFrame, from_us: u64, until_us: u64) {
        self.babbler =
            Some(Babbler { frame, from_ns: from_us.saturating_mul(1000), until_ns: until_us.saturating_mul(1000) });
    }
    /// Stops the babbler.
    pub fn stop_babbling(&mut self) {
        self.babbler = None;
    }
}

impl<M: Medium> Medium for FaultInjector<M> {
    fn on_wire(&mut self, t: &Transfer) -> Fate {
        self.stats.seen += 1;
        if t.sender.is_none() {
            self.stats.babbled += 1;
        }
        // Draw both every frame so that one setting does not shift the other's sequence.
        let (d, c) = (self.rng.uniform(), self.rng.uniform());
        match self.inner.on_wire(t) {
            Fate::Deliver { at_ns } => {
                if c < self.faults.corrupt_prob {
                    self.stats.corrupted += 1;
                    Fate::Corrupt
                } else if d < self.faults.drop_prob {
                    self.stats.dropped += 1;
                    Fate::Drop
                } else {
                    if self.faults.delay_us > 0 {
                        self.stats.delayed += 1;
                    }
                    Fate::Deliver { at_ns: at_ns + self.faults.delay_us * 1000 }
                }
            }
            other => other,
        }
    }

    fn is_bus_off(&self, node: NodeIndex, now_ns: u64) -> bool {
        self.bus_off.iter().any(|&(n, from)| n == node && now_ns >= from) || self.inner.is_bus_off(node, now_ns)
    }

    fn contender(&mut self, now_ns: u64) -> Option<CanFrame> {
        let own = self.babbler.filter(|b| now_ns >= b.from_ns && now_ns < b.until_ns).map(|b| b.frame);
        match (own, self.inner.contender(now_ns)) {
            (Some(a), Some(b)) => Some(if id_raw(&b) < id_raw(&a) { b } else { a }),
            (a, b) => a.or(b),
        }
    }

    fn next_change_ns(&self, now_ns: u64) -> Option<u64> {
        let mut next = self.inner.next_change_ns(now_ns);
        let mut consider = |t: u64| {
            if t > now_ns {
                next = Some(next.map_or(t, |n| n.min(t)));
            }
        };
        for &(_, from) in &self.bus_off {
            consider(from);
        }
        if let Some(b) = &self.babbler {
            consider(b.from_ns);
            consider(b.until_ns);
        }
        next
    }
}

fn id_raw(f: &CanFrame) -> u32 {
    match embedded_can::Frame::id(f) {
        Id::Standard(s) => (s.as_raw() as u32) << 18,
        Id::Extended(e) => e.as_raw(),
    }
}
