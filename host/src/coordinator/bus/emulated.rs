//! The in-process emulator as a bus back-end ([`EmuBus`], virtual clock); only with the default
//! `emulator` feature.

use super::socket::{from_frame, to_frame, AnyFrame};
use super::{BusCounters, BusError, CanBus, Frame};
use embedded_can::StandardId;
use sim::bus::{Endpoint, Ideal, Medium};
use sim::emulator::{Emulator, EmulatorOptions};

impl AnyFrame for sim::bus::CanFrame {
    fn build(id: StandardId, data: &[u8], fd: bool) -> Option<Self> {
        sim::bus::CanFrame::standard(id.as_raw(), data, fd)
    }
    fn is_fd(&self) -> bool {
        sim::bus::CanFrame::is_fd(self)
    }
}

/// The in-process emulator with a host endpoint on its bus; virtual clock (frame timestamps are
/// the end of frame on the virtual bus).
///
/// Like a SocketCAN interface's transmit queue in front of the controller's mailboxes, frames
/// sent while the host endpoint's [`sim::bus::TX_MAILBOXES`] mailboxes are busy wait in a software
/// queue of [`EMU_TX_QUEUE`] frames (allocated once), moved on to the mailboxes in order as they free
/// up; a full queue is [`BusError::Full`].
pub struct EmuBus<M: Medium + 'static = Ideal> {
    emu: Emulator<M>,
    ep: Endpoint<M>,
    queue: std::collections::VecDeque<sim::bus::CanFrame>,
}

/// Length of [`EmuBus`]'s software transmit queue, frames.
pub const EMU_TX_QUEUE: usize = 64;

impl<M: Medium + 'static> EmuBus<M> {
    pub fn new(emu: Emulator<M>) -> Self {
        let ep = emu.bus().endpoint();
        EmuBus { emu, ep, queue: std::collections::VecDeque::with_capacity(EMU_TX_QUEUE) }
    }

    /// Moves queued frames into free mailboxes, oldest first.
    fn pump(&mut self) -> Result<(), BusError> {
        use embedded_can::nb::Can;
        while let Some(f) = self.queue.front() {
            match self.ep.transmit(f) {
                Ok(displaced) => {
                    self.queue.pop_front();
                    if let Some(d) = displaced {
                        // A lower-priority frame gave its mailbox up: it goes out next.
                        self.queue.push_front(d);
                        return Ok(());
                    }
                }
                Err(nb::Error::WouldBlock) => return Ok(()),
                Err(nb::Error::Other(e)) => {
                    self.queue.pop_front();
                    return Err(BusError::Io(format!("{e:?}")));
                }
            }
        }
        Ok(())
    }
    pub fn emulator(&self) -> &Emulator<M> {
        &self.emu
    }
    pub fn emulator_mut(&mut self) -> &mut Emulator<M> {
        &mut self.emu
    }
}

impl<M: Medium + 'static> CanBus for EmuBus<M> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let f: sim::bus::CanFrame = from_frame(frame)?;
        if self.queue.len() >= EMU_TX_QUEUE {
            return Err(BusError::Full);
        }
        self.queue.push_back(f);
        self.pump()
    }
    fn recv(&mut self) -> Result<Option<Frame>, BusError> {
        use embedded_can::nb::Can;
        loop {
            match self.ep.receive() {
                Ok(f) => {
                    if let Some(g) = to_frame(&f, f.timestamp_us()) {
                        return Ok(Some(g));
                    }
                }
                Err(nb::Error::WouldBlock) => return Ok(None),
                Err(nb::Error::Other(e)) => return Err(BusError::Io(format!("{e:?}"))),
            }
        }
    }
    fn wait_us(&mut self, dt_us: u64) {
        if self.queue.is_empty() {
            self.emu.advance(dt_us);
            return;
        }
        // Step finely while frames wait, so they reach the mailboxes as soon as one frees up.
        let end = self.emu.now_us() + dt_us;
        while self.emu.now_us() < end {
            self.emu.advance((end - self.emu.now_us()).min(100));
            let _ = self.pump();
            if self.queue.is_empty() {
                self.emu.advance(end.saturating_sub(self.emu.now_us()));
            }
        }
    }
    fn now_us(&self) -> u64 {
        self.emu.now_us()
    }
    fn in_process_emulator(&self) -> bool {
        true
    }
    fn stats(&self) -> Option<BusCounters> {
        let s = self.emu.bus().stats();
        Some(BusCounters { load: s.load(), frames: s.frames, lost: s.dropped + s.crc_errors })
    }
    fn reset_stats(&mut self) {
        self.emu.bus().reset_stats();
    }
}

/// Serial number the emulator gives module `k` of an assembly (`sim:` buses): the serial in its
/// data if set, else `0x4D52_0000 + k + 1`.
pub fn sim_serial(m: &crate::model::ModuleInstance, k: usize) -> u32 {
    match m.data.identity.serial {
        0 => 0x4D52_0000 + k as u32 + 1,
        s => s,
    }
}

/// The emulator's view of an assembly: per module its data, the connector its successor hangs
/// on and its serial.
pub type EmuChain = Vec<(protocol::ModuleData<f64>, usize, u32)>;

/// The [`EmuChain`] of `modules`, serials from [`sim_serial`].
pub fn emulator_chain(modules: &[crate::model::ModuleInstance]) -> EmuChain {
    modules.iter().enumerate().map(|(k, m)| (m.data.clone(), m.connector, sim_serial(m, k))).collect()
}

/// Builds the emulator of `modules` on an ideal bus, serials from [`sim_serial`].
pub fn emulate(
    modules: &[crate::model::ModuleInstance],
    options: EmulatorOptions,
) -> Result<EmuBus, sim::emulator::EmulatorError> {
    Ok(EmuBus::new(Emulator::new(&emulator_chain(modules), options)?))
}

/// The emulated plant's true model for the downloaded `records`: the records as the plant sees
/// them (reality gap and payload, [`sim::plant::true_modules`]) synthesized by Alg. 1, with the
/// plant's gravity and no bounds. Taken from the records at their f32 precision rather than from
/// the plant's f64 catalog data: the two differ by < 1e-7 relative, which the degenerate bounds
/// of an exactly known link would count as outside \[Δ\] (1.5e-7 N·m on lwa4p).
pub fn true_model(
    records: &[crate::model::ModuleInstance],
    plant: &sim::plant::PlantOptions,
) -> Result<crate::dynamics::DynModel, String> {
    let chain: Vec<_> = records.iter().map(|m| (m.data.clone(), m.connector)).collect();
    let modules: Vec<crate::model::ModuleInstance> = sim::plant::true_modules(&chain, plant)
        .into_iter()
        .map(|(data, connector)| crate::model::ModuleInstance { data, connector })
        .collect();
    let model =
        crate::model::synthesis::synthesize(&modules).map_err(|e| format!("the emulator's true model: {e}"))?.model;
    let mut dm = crate::dynamics::DynModel::with_gravity(&model, plant.gravity.into());
    dm.set_bounds(None);
    Ok(dm)
}
