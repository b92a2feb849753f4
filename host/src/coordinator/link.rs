//! The coordinator's view of a bus: sends protocol messages, waits for answers, keeps what it
//! received but has not consumed yet. Discovery, record transfers and the cyclic exchange share it.

use crate::coordinator::bus::{BusError, CanBus, Frame};
use protocol::can::Message;
use std::collections::VecDeque;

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
