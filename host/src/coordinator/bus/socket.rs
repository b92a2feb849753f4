//! SocketCAN through the `embedded_can` traits: [`SocketBus`] over any `embedded_can::nb::Can`
//! whose frames can be FD ([`AnyFrame`]), with the wall clock.

use super::{BusError, CanBus, Frame};
use embedded_can::{Frame as _, Id, StandardId};
use std::time::{Duration, Instant, SystemTime};

/// A frame type of an `embedded_can` back-end that can also be FD.
pub trait AnyFrame: embedded_can::Frame {
    /// A data frame with an 11-bit identifier: FD (with bit-rate switch) if `fd`, else classic.
    fn build(id: StandardId, data: &[u8], fd: bool) -> Option<Self>;
    fn is_fd(&self) -> bool;
    /// An error frame (skipped on receive).
    fn is_error(&self) -> bool {
        false
    }
}

impl AnyFrame for socketcan::CanAnyFrame {
    fn build(id: StandardId, data: &[u8], fd: bool) -> Option<Self> {
        if fd {
            socketcan::CanFdFrame::with_flags(id, data, socketcan::frame::FdFlags::BRS).map(socketcan::CanAnyFrame::Fd)
        } else if data.len() <= 8 {
            socketcan::CanDataFrame::new(id, data).map(socketcan::CanAnyFrame::Normal)
        } else {
            None
        }
    }
    fn is_fd(&self) -> bool {
        matches!(self, socketcan::CanAnyFrame::Fd(_))
    }
    fn is_error(&self) -> bool {
        matches!(self, socketcan::CanAnyFrame::Error(_))
    }
}

impl AnyFrame for socketcan::CanFrame {
    fn build(id: StandardId, data: &[u8], fd: bool) -> Option<Self> {
        if fd {
            None
        } else {
            socketcan::CanDataFrame::new(id, data).map(socketcan::CanFrame::Data)
        }
    }
    fn is_fd(&self) -> bool {
        false
    }
    fn is_error(&self) -> bool {
        matches!(self, socketcan::CanFrame::Error(_))
    }
}

pub(super) fn to_frame<F: AnyFrame>(f: &F, t_us: u64) -> Option<Frame> {
    match f.id() {
        Id::Standard(s) if !f.is_remote_frame() && !f.is_error() => {
            heapless::Vec::from_slice(f.data()).ok().map(|data| Frame { id: s.as_raw(), data, fd: f.is_fd(), t_us })
        }
        _ => None,
    }
}

pub(super) fn from_frame<F: AnyFrame>(f: &Frame) -> Result<F, BusError> {
    let bad = |what| BusError::BadFrame { id: f.id, len: f.data.len(), what };
    let id = StandardId::new(f.id).ok_or(bad("identifier above 0x7FF"))?;
    F::build(id, &f.data, f.fd).ok_or(bad(if f.fd {
        "FD payload above 64 bytes or FD unsupported"
    } else {
        "classic payload above 8 bytes"
    }))
}

// ---------------------------------------------------------------------------------------------
// SocketCAN
// ---------------------------------------------------------------------------------------------

/// How long [`SocketBus::send`](CanBus::send) keeps retrying a frame that the kernel's transmit
/// queue refuses (EAGAIN, ENOBUFS) before it reports [`BusError::Full`], µs: a transient full
/// queue costs part of one cycle, not the run.
pub const TX_RETRY_US: u64 = 200;

/// [`CanBus::wait_until_us`] sleeps until this long before the deadline and spins the rest, µs
/// (the scheduler's wake-up latency on an unloaded Linux host is tens of µs).
pub const SPIN_US: u64 = 80;

/// Whether a transmit error of a socket means "queue full, try again" (ENOBUFS on SocketCAN:
/// the interface's queue is full, which the kernel does not report as EAGAIN).
pub trait TxError: core::fmt::Debug {
    fn queue_full(&self) -> bool {
        false
    }
}

impl TxError for socketcan::Error {
    fn queue_full(&self) -> bool {
        matches!(self, socketcan::Error::Io(e) if e.raw_os_error() == Some(libc::ENOBUFS))
    }
}

impl TxError for embedded_can::ErrorKind {}

/// A socket that can say when the kernel received the frame its last `receive` returned.
pub trait RxTimestamp {
    /// The kernel's arrival time of the last received frame (`None`: the socket offers none).
    fn last_rx_time(&self) -> Option<SystemTime> {
        None
    }
}

impl RxTimestamp for socketcan::CanFdSocket {}
impl RxTimestamp for socketcan::CanSocket {}

/// A SocketCAN socket (classic and FD frames) that reads each frame with its kernel arrival time
/// (`SO_TIMESTAMPNS`) where the kernel offers it, so that a frame's time is when it arrived, not
/// when the coordinator got round to reading it. (No transmit time: `socketcan` exposes no
/// transmit timestamps, so a SYNC's time is when its write returned.)
pub struct StampedFdSocket {
    socket: socketcan::CanFdSocket,
    stamped: bool,
    last: Option<SystemTime>,
}

impl embedded_can::nb::Can for StampedFdSocket {
    type Frame = socketcan::CanAnyFrame;
    type Error = socketcan::Error;
    fn transmit(&mut self, frame: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
        embedded_can::nb::Can::transmit(&mut self.socket, frame)
    }
    fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
        use socketcan::Socket;
        if !self.stamped {
            return embedded_can::nb::Can::receive(&mut self.socket);
        }
        // A frame without the control message keeps its read time (`last` = None).
        match self.socket.read_frame_with_timestamps() {
            Ok((f, t)) => {
                self.last = t.socket;
                Ok(f)
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Err(nb::Error::WouldBlock),
            Err(e) => Err(nb::Error::Other(e.into())),
        }
    }
}

impl RxTimestamp for StampedFdSocket {
    fn last_rx_time(&self) -> Option<SystemTime> {
        self.last
    }
}

/// SocketCAN (or any `embedded_can::nb::Can` socket with FD-capable frames); wall clock. The
/// timestamp of a received frame is the kernel's arrival time where the socket offers it
/// ([`RxTimestamp`]), else when [`CanBus::recv`] read it.
pub struct SocketBus<S> {
    socket: S,
    start: Instant,
    /// The wall-clock time at `start`, to place kernel timestamps on the bus clock.
    start_sys: SystemTime,
    /// Frames that needed more than one transmit attempt.
    tx_retries: u64,
}

impl<S> SocketBus<S> {
    pub fn new(socket: S) -> Self {
        SocketBus { socket, start: Instant::now(), start_sys: SystemTime::now(), tx_retries: 0 }
    }
    pub fn socket_mut(&mut self) -> &mut S {
        &mut self.socket
    }
    /// Frames that the transmit queue refused at first and took again within [`TX_RETRY_US`].
    pub fn tx_retries(&self) -> u64 {
        self.tx_retries
    }
}

impl SocketBus<StampedFdSocket> {
    /// Opens `iface` (classic and FD frames), non-blocking, with kernel receive timestamps if
    /// the kernel grants `SO_TIMESTAMPNS`.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        use socketcan::{Socket, SocketOptions};
        let s = socketcan::CanFdSocket::open(iface).map_err(|e| BusError::Io(format!("socketcan {iface}: {e}")))?;
        s.set_nonblocking(true).map_err(|e| BusError::Io(format!("socketcan {iface}: {e}")))?;
        let stamped = s.set_recv_timestamp(true).is_ok();
        Ok(SocketBus::new(StampedFdSocket { socket: s, stamped, last: None }))
    }
}

impl<S> CanBus for SocketBus<S>
where
    S: embedded_can::nb::Can + RxTimestamp,
    S::Frame: AnyFrame,
    S::Error: TxError,
{
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let f: S::Frame = from_frame(frame)?;
        let mut first_refusal: Option<u64> = None;
        loop {
            match self.socket.transmit(&f) {
                Ok(_) => {
                    if first_refusal.is_some() {
                        self.tx_retries += 1;
                    }
                    return Ok(());
                }
                Err(nb::Error::WouldBlock) => {}
                Err(nb::Error::Other(e)) if e.queue_full() => {}
                Err(nb::Error::Other(e)) => return Err(BusError::Io(format!("{e:?}"))),
            }
            let now = self.now_us();
            if now - *first_refusal.get_or_insert(now) >= TX_RETRY_US {
                return Err(BusError::Full);
            }
            std::hint::spin_loop();
        }
    }
    fn recv(&mut self) -> Result<Option<Frame>, BusError> {
        loop {
            match self.socket.receive() {
                Ok(f) => {
                    let now = self.now_us();
                    let t = match self.socket.last_rx_time() {
                        Some(ts) => ts.duration_since(self.start_sys).map_or(0, |d| (d.as_micros() as u64).min(now)),
                        None => now,
                    };
                    if let Some(f) = to_frame(&f, t) {
                        return Ok(Some(f));
                    }
                }
                Err(nb::Error::WouldBlock) => return Ok(None),
                Err(nb::Error::Other(e)) => return Err(BusError::Io(format!("{e:?}"))),
            }
        }
    }
    fn wait_us(&mut self, dt_us: u64) {
        std::thread::sleep(Duration::from_micros(dt_us));
    }
    fn wait_until_us(&mut self, t_us: u64) {
        let now = self.now_us();
        if t_us > now + SPIN_US {
            std::thread::sleep(Duration::from_micros(t_us - now - SPIN_US));
        }
        while self.now_us() < t_us {
            std::hint::spin_loop();
        }
    }
    fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::nb::Can;

    /// A socket whose one frame arrived 1.5 ms after the bus was opened (kernel time).
    struct Stamping {
        at: Option<SystemTime>,
        frame: Option<socketcan::CanFrame>,
    }

    impl Can for Stamping {
        type Frame = socketcan::CanFrame;
        type Error = embedded_can::ErrorKind;
        fn transmit(&mut self, _: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
            Ok(None)
        }
        fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
            self.frame.take().ok_or(nb::Error::WouldBlock)
        }
    }

    impl RxTimestamp for Stamping {
        fn last_rx_time(&self) -> Option<SystemTime> {
            self.at
        }
    }

    /// A kernel timestamp places the frame on the bus clock (when it arrived, not when it was
    /// read), never later than now; without one the frame gets the time it was read.
    #[test]
    fn received_frames_carry_the_kernel_arrival_time() {
        let f = <socketcan::CanFrame as AnyFrame>::build(StandardId::new(0x181).unwrap(), &[1; 8], false).unwrap();
        let mut bus = SocketBus::new(Stamping { at: None, frame: Some(f) });
        bus.socket.at = Some(bus.start_sys + Duration::from_micros(1500));
        std::thread::sleep(Duration::from_millis(5));
        let got = bus.recv().unwrap().unwrap();
        assert!((1499..=1501).contains(&got.t_us), "{}", got.t_us);
        let mut plain = SocketBus::new(Stamping { at: None, frame: Some(f) });
        std::thread::sleep(Duration::from_millis(2));
        let t = plain.recv().unwrap().unwrap().t_us;
        assert!(t >= 2000 && t <= plain.now_us(), "{t}");
    }
}
