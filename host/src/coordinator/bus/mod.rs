//! Bus back-ends of the coordinator behind one trait, [`CanBus`]: SocketCAN ([`SocketBus`], wall
//! clock; classic and FD through the `embedded_can` non-blocking traits, so it is unit-tested with
//! a fake socket) and, with the default `emulator` feature, the in-process emulator ([`EmuBus`],
//! virtual clock). A build without that feature links neither the emulator nor the firmware and
//! refuses `sim:` buses with [`no_emulator`].
//!
//! [`BusSpec`] parses the `--bus` argument: `sim:ASSEMBLY`, `socketcan:IFACE` or `unix:PATH`
//! ([`unix`]: the wall-clock emulator of `modrob emulate`, through the same [`SocketBus`]).

#[cfg(feature = "emulator")]
mod emulated;
mod socket;
pub mod unix;

#[cfg(feature = "emulator")]
pub use emulated::{emulate, emulator_chain, sim_serial, true_model, EmuBus, EmuChain, EMU_TX_QUEUE};
pub use socket::{AnyFrame, RxTimestamp, SocketBus, StampedFdSocket, TxError, SPIN_US, TX_RETRY_US};

/// A frame as the coordinator sees it: 11-bit identifier, payload (up to 64 bytes, stored inline
/// so that the cyclic path never allocates), FD or classic, and the receive timestamp (µs of the
/// back-end's clock; 0 on frames to send).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    pub id: u16,
    pub data: heapless::Vec<u8, 64>,
    pub fd: bool,
    pub t_us: u64,
}

impl Frame {
    /// A frame to send; [`BusError::BadFrame`] if `data` is longer than 64 bytes.
    pub fn new(id: u16, data: &[u8], fd: bool) -> Result<Frame, BusError> {
        let data = heapless::Vec::from_slice(data).map_err(|_| BusError::BadFrame {
            id,
            len: data.len(),
            what: "payload above 64 bytes",
        })?;
        Ok(Frame { id, data, fd, t_us: 0 })
    }
}

/// Why a bus operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("frame {id:#x} with {len} bytes cannot be sent ({what})")]
    BadFrame { id: u16, len: usize, what: &'static str },
    #[error("transmit queue full")]
    Full,
    #[error("bus: {0}")]
    Io(String),
}

/// One CAN bus as the coordinator uses it. All calls are non-blocking except
/// [`CanBus::wait_us`], which lets time pass.
pub trait CanBus {
    /// Queues `frame` for transmission.
    fn send(&mut self, frame: &Frame) -> Result<(), BusError>;
    /// The next received frame, if any. Extended-id, remote and error frames are skipped.
    fn recv(&mut self) -> Result<Option<Frame>, BusError>;
    /// Lets `dt_us` pass: the emulator advances its virtual clock, SocketCAN sleeps.
    fn wait_us(&mut self, dt_us: u64);
    /// Lets time pass until the clock reads `t_us` (an absolute deadline; returns at once if it
    /// has passed). SocketCAN sleeps to shortly before it and spins the rest.
    fn wait_until_us(&mut self, t_us: u64) {
        let now = self.now_us();
        if t_us > now {
            self.wait_us(t_us - now);
        }
    }
    /// The back-end's clock, µs.
    fn now_us(&self) -> u64;
    /// Bus statistics since the last [`CanBus::reset_stats`], where the back-end can measure them
    /// (the emulator; `None` on SocketCAN).
    fn stats(&self) -> Option<BusCounters> {
        None
    }
    /// Restarts the statistics.
    fn reset_stats(&mut self) {}
    /// `true` only for the in-process emulator (`sim:` buses): there the coordinator trusts the
    /// emulator's built-in test maker's record signatures ([`crate::coordinator::trust`]).
    /// Every other back-end, and every wrapper that does not forward this, says `false`.
    fn in_process_emulator(&self) -> bool {
        false
    }
}

/// What a back-end can count about the bus itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct BusCounters {
    /// Share of the time the bus was occupied by frames, 0..1.
    pub load: f64,
    /// Frames on the bus.
    pub frames: u64,
    /// Frames lost on the wire (dropped or corrupted: a CRC error at every receiver).
    pub lost: u64,
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        (**self).send(frame)
    }
    fn recv(&mut self) -> Result<Option<Frame>, BusError> {
        (**self).recv()
    }
    fn wait_us(&mut self, dt_us: u64) {
        (**self).wait_us(dt_us)
    }
    fn wait_until_us(&mut self, t_us: u64) {
        (**self).wait_until_us(t_us)
    }
    fn now_us(&self) -> u64 {
        (**self).now_us()
    }
    fn stats(&self) -> Option<BusCounters> {
        (**self).stats()
    }
    fn reset_stats(&mut self) {
        (**self).reset_stats()
    }
    fn in_process_emulator(&self) -> bool {
        (**self).in_process_emulator()
    }
}

// ---------------------------------------------------------------------------------------------
// --bus
// ---------------------------------------------------------------------------------------------

/// A `--bus` argument.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BusSpec {
    /// `sim:ASSEMBLY`: the emulator running a built-in assembly or an assembly file.
    Sim(String),
    /// `socketcan:IFACE`.
    SocketCan(String),
    /// `unix:PATH`: the socket of a `modrob emulate` process.
    Unix(std::path::PathBuf),
}

/// A SocketCAN frame as the coordinator's [`Frame`] (`None` for extended, remote and error
/// frames, which the coordinator does not use).
pub fn socket_frame(f: &socketcan::CanAnyFrame) -> Option<Frame> {
    socket::to_frame(f, 0)
}

/// The SocketCAN frame of `f` (`None` if it cannot be one).
pub fn any_frame(f: &Frame) -> Option<socketcan::CanAnyFrame> {
    socket::from_frame(f).ok()
}

impl SocketBus<unix::UnixCanSocket> {
    /// Connects to the `modrob emulate` process listening at `path`.
    pub fn open_unix(path: &std::path::Path) -> Result<Self, BusError> {
        let s = unix::UnixCanSocket::connect(path).map_err(|e| {
            BusError::Io(format!(
                "unix:{}: {e} (is `modrob emulate --socket {}` running?)",
                path.display(),
                path.display()
            ))
        })?;
        Ok(SocketBus::new(s))
    }
}

/// Why a `--bus` argument does not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusSpecError {
    #[error("bus `{0}`: expected `sim:ASSEMBLY`, `socketcan:IFACE` or `unix:PATH`")]
    NoScheme(String),
    #[error("bus `{0}`: unknown kind `{1}` (expected `sim`, `socketcan` or `unix`)")]
    UnknownScheme(String, String),
    #[error("bus `{0}`: empty {1}")]
    Empty(String, &'static str),
    #[error("bus `{0}`: interface name must be 1 to 15 characters without `/`, `:` or whitespace")]
    BadIface(String),
}

impl std::str::FromStr for BusSpec {
    type Err = BusSpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (kind, rest) = s.split_once(':').ok_or_else(|| BusSpecError::NoScheme(s.to_string()))?;
        match kind {
            "sim" if rest.trim().is_empty() => Err(BusSpecError::Empty(s.to_string(), "assembly")),
            "sim" => Ok(BusSpec::Sim(rest.to_string())),
            "socketcan" if rest.is_empty() => Err(BusSpecError::Empty(s.to_string(), "interface")),
            "unix" if rest.is_empty() => Err(BusSpecError::Empty(s.to_string(), "socket path")),
            "unix" => Ok(BusSpec::Unix(rest.into())),
            "socketcan" => {
                if rest.len() > 15 || rest.chars().any(|c| c == '/' || c == ':' || c.is_whitespace() || c.is_control())
                {
                    Err(BusSpecError::BadIface(s.to_string()))
                } else {
                    Ok(BusSpec::SocketCan(rest.to_string()))
                }
            }
            other => Err(BusSpecError::UnknownScheme(s.to_string(), other.to_string())),
        }
    }
}

impl std::fmt::Display for BusSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BusSpec::Sim(a) => write!(f, "sim:{a}"),
            BusSpec::SocketCan(i) => write!(f, "socketcan:{i}"),
            BusSpec::Unix(p) => write!(f, "unix:{}", p.display()),
        }
    }
}

/// The error of a `sim:` bus in a coordinator built without the `emulator` feature.
pub fn no_emulator(spec: &BusSpec) -> String {
    format!(
        "bus `{spec}`: this modrob was built without the emulator (cargo feature `emulator`); \
         use `--bus socketcan:IFACE`, or build with default features for `sim:` buses"
    )
}

#[cfg(all(test, feature = "emulator"))]
mod tests {
    use super::*;
    use embedded_can::Frame as _;
    use sim::emulator::EmulatorOptions;
    use std::collections::VecDeque;

    /// A fake socket: what the coordinator sends goes to `tx`, `rx` is what it receives.
    struct FakeSocket<F> {
        tx: Vec<F>,
        rx: VecDeque<F>,
        full: bool,
    }

    impl<F> FakeSocket<F> {
        fn new() -> Self {
            FakeSocket { tx: Vec::new(), rx: VecDeque::new(), full: false }
        }
    }

    impl<F> RxTimestamp for FakeSocket<F> {}

    impl<F: AnyFrame + Clone> embedded_can::nb::Can for FakeSocket<F> {
        type Frame = F;
        type Error = embedded_can::ErrorKind;
        fn transmit(&mut self, frame: &F) -> nb::Result<Option<F>, Self::Error> {
            if self.full {
                return Err(nb::Error::WouldBlock);
            }
            self.tx.push(frame.clone());
            Ok(None)
        }
        fn receive(&mut self) -> nb::Result<F, Self::Error> {
            self.rx.pop_front().ok_or(nb::Error::WouldBlock)
        }
    }

    #[test]
    fn socketcan_frames_classic_and_fd_round_trip_through_embedded_can() {
        let mut bus = SocketBus::new(FakeSocket::<socketcan::CanAnyFrame>::new());
        bus.send(&Frame::new(0x123, &[1, 2, 3], false).unwrap()).unwrap();
        let fd: Vec<u8> = (0..24).collect();
        bus.send(&Frame::new(0x200, &fd, true).unwrap()).unwrap();
        let s = bus.socket_mut();
        assert_eq!(s.tx.len(), 2);
        assert!(matches!(s.tx[0], socketcan::CanAnyFrame::Normal(_)));
        let socketcan::CanAnyFrame::Fd(f) = s.tx[1] else { panic!("FD frame") };
        assert!(f.is_brs());
        // Loop back what was sent, plus an extended-id frame and an error frame that are skipped.
        let sent: Vec<_> = s.tx.drain(..).collect();
        let ext = socketcan::CanAnyFrame::new(embedded_can::ExtendedId::new(0x1234).unwrap(), &[9]).unwrap();
        s.rx.push_back(ext);
        s.rx.push_back(socketcan::CanAnyFrame::Error(socketcan::CanErrorFrame::new_error(0x4, &[0; 8]).unwrap()));
        s.rx.extend(sent);
        let a = bus.recv().unwrap().unwrap();
        assert_eq!((a.id, &a.data[..], a.fd), (0x123, &[1u8, 2, 3][..], false));
        let b = bus.recv().unwrap().unwrap();
        assert_eq!((b.id, &b.data[..], b.fd), (0x200, &fd[..], true));
        assert!(b.t_us >= a.t_us);
        assert_eq!(bus.recv().unwrap(), None);
    }

    #[test]
    fn socketcan_rejects_bad_frames_and_reports_a_full_queue() {
        let mut bus = SocketBus::new(FakeSocket::<socketcan::CanAnyFrame>::new());
        assert!(matches!(bus.send(&Frame::new(0x800, &[0], false).unwrap()), Err(BusError::BadFrame { .. })));
        assert!(matches!(bus.send(&Frame::new(0x100, &[0; 9], false).unwrap()), Err(BusError::BadFrame { .. })));
        assert!(matches!(Frame::new(0x100, &[0; 65], true), Err(BusError::BadFrame { .. })));
        bus.socket_mut().full = true;
        assert!(matches!(bus.send(&Frame::new(0x100, &[0], false).unwrap()), Err(BusError::Full)));
        // A classic-only socket refuses FD frames.
        let mut classic = SocketBus::new(FakeSocket::<socketcan::CanFrame>::new());
        assert!(matches!(classic.send(&Frame::new(0x100, &[0; 12], true).unwrap()), Err(BusError::BadFrame { .. })));
        classic.send(&Frame::new(0x100, &[7; 8], false).unwrap()).unwrap();
        assert_eq!(classic.socket_mut().tx[0].data(), &[7; 8]);
    }

    #[test]
    fn bus_spec_parses_totally_with_clear_errors() {
        assert_eq!("sim:kit/IV".parse(), Ok(BusSpec::Sim("kit/IV".into())));
        assert_eq!("socketcan:can0".parse(), Ok(BusSpec::SocketCan("can0".into())));
        assert_eq!("sim:a:b".parse::<BusSpec>().unwrap().to_string(), "sim:a:b");
        for bad in [
            "",
            "sim",
            "can0",
            "sim:",
            "sim: ",
            "socketcan:",
            "socketcan:averyveryverylongname",
            "socketcan:a/b",
            "pcan:x",
            ":x",
        ] {
            let e = bad.parse::<BusSpec>().unwrap_err();
            assert!(e.to_string().contains(&format!("`{bad}`")), "{e}");
        }
        assert!(matches!("pcan:x".parse::<BusSpec>(), Err(BusSpecError::UnknownScheme(_, k)) if k == "pcan"));
    }

    #[test]
    fn emulator_bus_lets_virtual_time_pass() {
        let asm = crate::model::catalog::load_assembly("kit/II", None).unwrap();
        let mut bus = emulate(&asm.modules, EmulatorOptions::default()).unwrap();
        assert_eq!(bus.now_us(), 0);
        bus.wait_us(1_000);
        assert_eq!(bus.now_us(), 1_000);
        assert_eq!(bus.recv().unwrap(), None, "undiscovered modules are silent");
        // A discovery query is answered by module 0, timestamped on the virtual clock.
        bus.send(&Frame::new(protocol::can::ids::DISCOVERY_COMMAND, &[1, 0, 0, 0, 0, 0, 0, 0], false).unwrap())
            .unwrap();
        bus.wait_us(2_000);
        let f = bus.recv().unwrap().expect("identify");
        assert_eq!(f.id, protocol::can::ids::DISCOVERY_REPLY);
        assert!((1_000..=3_000).contains(&f.t_us));
    }
}
