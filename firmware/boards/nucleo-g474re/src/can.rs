//! The node's CAN port over embassy-stm32's FDCAN driver.
//!
//! Why this adapter exists: embassy's FDCAN driver is async (`Can::write_fd` / `Can::read_fd`
//! are futures woken by the FDCAN interrupt), but the node ([`firmware::Node`]) has no executor
//! and talks to an [`embedded_can::nb::Can`] that answers `WouldBlock` instead of waiting. The
//! adapter polls each future exactly once ([`embassy_futures::poll_once`], a no-op waker) and
//! drops it when pending. That is exact for both directions of the unbuffered driver: the first
//! poll of `write_fd` tries the transmit queue (placing the frame, possibly displacing a
//! lower-priority pending one, which it returns) and is pending only if every mailbox holds a
//! frame of higher or equal priority; the first poll of `read_fd` takes a frame from RX FIFO 0
//! or 1 (or the last protocol error) and is pending only if there is none.
//!
//! Frames: [`BoardFrame`] wraps embassy's [`FdFrame`] so that it can implement the node's
//! [`firmware::FdFrame`] trait. `embedded_can::Frame::new` builds a *classic* frame (≤ 8 bytes;
//! embassy's own `Frame::new` for `FdFrame` would build an FD frame), [`firmware::FdFrame::new_fd`]
//! an FD frame with bit-rate switch.
//!
//! Reception: the board's global filter puts every standard data frame into RX FIFO 0 (3 elements
//! on the G4) and drops extended and remote frames; the main loop polls the node continuously
//! (a pass takes microseconds), so the FIFO does not overflow in operation. A protocol error the
//! controller saw since the last read comes back once as `Err(Other)`; bus-off is read from the
//! controller's status by the main loop ([`FdcanPort::is_bus_off`]).

use core::task::Poll;
use embassy_futures::poll_once;
use embassy_stm32::can::enums::{BusError, BusErrorMode};
use embassy_stm32::can::frame::{FdFrame, Header};
use embassy_stm32::can::Can;
use embedded_can::{ErrorKind, Id, StandardId};

/// A classic or FD frame as the FDCAN moves it (embassy's [`FdFrame`]: header with the FD and
/// BRS flags, up to 64 data bytes).
#[derive(Clone, Copy, Debug)]
pub struct BoardFrame(pub FdFrame);

impl embedded_can::Frame for BoardFrame {
    /// A classic data frame (≤ 8 bytes).
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        FdFrame::new(Header::new(id.into(), data.len() as u8, false), data).ok().map(BoardFrame)
    }
    /// A classic remote frame (DLC ≤ 8).
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        FdFrame::new_remote(id, dlc).ok().map(BoardFrame)
    }
    fn is_extended(&self) -> bool {
        matches!(self.0.id(), Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.0.header().rtr()
    }
    fn id(&self) -> Id {
        *self.0.id()
    }
    /// The payload length in bytes (for an FD frame up to 64, not the DLC code).
    fn dlc(&self) -> usize {
        self.0.header().len() as usize
    }
    fn data(&self) -> &[u8] {
        self.0.data()
    }
}

impl firmware::FdFrame for BoardFrame {
    /// An FD data frame with bit-rate switch; `None` unless `data.len()` is a valid FD length
    /// (0..=8, 12, 16, 20, 24, 32, 48, 64).
    fn new_fd(id: StandardId, data: &[u8]) -> Option<Self> {
        FdFrame::new(Header::new_fd(Id::Standard(id), data.len() as u8, false, true), data).ok().map(BoardFrame)
    }
}

/// A protocol error the FDCAN reported (last error code of its protocol status register).
#[derive(Debug)]
pub struct CanError(pub BusError);

impl embedded_can::Error for CanError {
    fn kind(&self) -> ErrorKind {
        match self.0 {
            BusError::Stuff => ErrorKind::Stuff,
            BusError::Form => ErrorKind::Form,
            BusError::Acknowledge => ErrorKind::Acknowledge,
            BusError::BitRecessive | BusError::BitDominant => ErrorKind::Bit,
            BusError::Crc => ErrorKind::Crc,
            _ => ErrorKind::Other,
        }
    }
}

/// The FDCAN as the node's non-blocking bus (see the module docs for why it exists).
pub struct FdcanPort {
    can: Can<'static>,
}

impl FdcanPort {
    /// Wraps a started (normal-mode) FDCAN.
    pub fn new(can: Can<'static>) -> Self {
        FdcanPort { can }
    }

    /// Whether the controller is bus-off (transmit error counter above 255). embassy-stm32 then
    /// restarts it (`automatic_bus_off_recovery`); the board tells the node once per bus-off.
    pub fn is_bus_off(&self) -> bool {
        matches!(self.can.properties().bus_error_mode(), BusErrorMode::BusOff)
    }
}

impl embedded_can::nb::Can for FdcanPort {
    type Frame = BoardFrame;
    type Error = CanError;

    fn transmit(&mut self, frame: &BoardFrame) -> nb::Result<Option<BoardFrame>, CanError> {
        match poll_once(self.can.write_fd(&frame.0)) {
            Poll::Ready(displaced) => Ok(displaced.map(BoardFrame)),
            Poll::Pending => Err(nb::Error::WouldBlock),
        }
    }

    fn receive(&mut self) -> nb::Result<BoardFrame, CanError> {
        match poll_once(self.can.read_fd()) {
            Poll::Ready(Ok(envelope)) => Ok(BoardFrame(envelope.parts().0)),
            Poll::Ready(Err(e)) => Err(nb::Error::Other(CanError(e))),
            Poll::Pending => Err(nb::Error::WouldBlock),
        }
    }
}
