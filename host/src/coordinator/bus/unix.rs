//! `--bus unix:PATH`: the coordinator's SocketCAN path against the wall-clock emulator of
//! `modrob emulate` (issue 11, item 5). The emulator listens on a Unix `SOCK_SEQPACKET` socket;
//! each packet is one Linux `struct can_frame` (16 bytes, classic) or `struct canfd_frame`
//! (72 bytes, FD) — the records a SocketCAN raw socket carries — so that [`UnixCanSocket`] is an
//! `embedded_can::nb::Can` over `socketcan`'s frame types and the coordinator drives it through
//! the same [`super::SocketBus`] as a real interface (wall clock, sleep-and-spin waits, transmit
//! retries). The packet layout, in the host's byte order like the kernel's:
//!
//! | bytes | `can_frame` | `canfd_frame` |
//! |---|---|---|
//! | 0–3 | `can_id` (bit 31 extended, 30 remote, 29 error) | `can_id` |
//! | 4 | `len` (0–8) | `len` (0–64) |
//! | 5 | pad | `flags` (0x01 bit-rate switch, 0x02 error state, 0x04 FD) |
//! | 6–7 | reserved | reserved |
//! | 8– | `data[8]` | `data[64]` |

use embedded_can::{ExtendedId, Frame as _, Id, StandardId};
use socketcan::{CanAnyFrame, CanDataFrame, CanFdFrame, CanRemoteFrame};
use std::io::Write;
use std::path::Path;
use std::time::SystemTime;

/// Size of a classic packet (`struct can_frame`).
pub const CAN_MTU: usize = 16;
/// Size of an FD packet (`struct canfd_frame`).
pub const CANFD_MTU: usize = 72;

const EFF_FLAG: u32 = 0x8000_0000;
const RTR_FLAG: u32 = 0x4000_0000;
const ERR_FLAG: u32 = 0x2000_0000;
const CANFD_BRS: u8 = 0x01;
const CANFD_ESI: u8 = 0x02;
const CANFD_FDF: u8 = 0x04;

fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => s.as_raw() as u32,
        Id::Extended(e) => e.as_raw() | EFF_FLAG,
    }
}

/// The packet of `f`: its bytes and their count ([`CAN_MTU`] or [`CANFD_MTU`]); `None` for
/// error frames (never sent).
pub fn encode(f: &CanAnyFrame) -> Option<([u8; CANFD_MTU], usize)> {
    let mut p = [0u8; CANFD_MTU];
    let n = match f {
        CanAnyFrame::Normal(d) => {
            p[..4].copy_from_slice(&raw_id(d.id()).to_ne_bytes());
            p[4] = d.data().len() as u8;
            p[8..8 + d.data().len()].copy_from_slice(d.data());
            CAN_MTU
        }
        CanAnyFrame::Remote(r) => {
            p[..4].copy_from_slice(&(raw_id(r.id()) | RTR_FLAG).to_ne_bytes());
            p[4] = r.dlc() as u8;
            CAN_MTU
        }
        CanAnyFrame::Fd(d) => {
            p[..4].copy_from_slice(&raw_id(d.id()).to_ne_bytes());
            p[4] = d.data().len() as u8;
            let mut flags = CANFD_FDF;
            if d.is_brs() {
                flags |= CANFD_BRS;
            }
            if d.is_esi() {
                flags |= CANFD_ESI;
            }
            p[5] = flags;
            p[8..8 + d.data().len()].copy_from_slice(d.data());
            CANFD_MTU
        }
        CanAnyFrame::Error(_) => return None,
    };
    Some((p, n))
}

/// Why a packet is not a frame.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    #[error("packet of {0} bytes (a frame is {CAN_MTU} or {CANFD_MTU})")]
    Size(usize),
    #[error("frame length {len} above {max}")]
    Length { len: usize, max: usize },
    #[error("identifier {0:#x} out of range")]
    Id(u32),
    #[error("error frame")]
    ErrorFrame,
    #[error("FD length {0} is not a valid FD data length")]
    FdLength(usize),
}

/// The frame of a packet (total: any byte string gives a frame or an error naming what is wrong).
pub fn decode(p: &[u8]) -> Result<CanAnyFrame, PacketError> {
    if p.len() != CAN_MTU && p.len() != CANFD_MTU {
        return Err(PacketError::Size(p.len()));
    }
    let raw = u32::from_ne_bytes([p[0], p[1], p[2], p[3]]);
    if raw & ERR_FLAG != 0 {
        return Err(PacketError::ErrorFrame);
    }
    let id: Id = if raw & EFF_FLAG != 0 {
        ExtendedId::new(raw & 0x1FFF_FFFF).map(Id::Extended).ok_or(PacketError::Id(raw))?
    } else {
        StandardId::new((raw & 0x7FF) as u16)
            .filter(|_| raw & 0x1FFF_F800 == 0)
            .map(Id::Standard)
            .ok_or(PacketError::Id(raw))?
    };
    let len = p[4] as usize;
    if p.len() == CAN_MTU {
        if len > 8 {
            return Err(PacketError::Length { len, max: 8 });
        }
        if raw & RTR_FLAG != 0 {
            return CanRemoteFrame::new_remote(id, len)
                .map(CanAnyFrame::Remote)
                .ok_or(PacketError::Length { len, max: 8 });
        }
        return CanDataFrame::new(id, &p[8..8 + len])
            .map(CanAnyFrame::Normal)
            .ok_or(PacketError::Length { len, max: 8 });
    }
    if len > 64 {
        return Err(PacketError::Length { len, max: 64 });
    }
    let mut flags = socketcan::frame::FdFlags::empty();
    if p[5] & CANFD_BRS != 0 {
        flags |= socketcan::frame::FdFlags::BRS;
    }
    if p[5] & CANFD_ESI != 0 {
        flags |= socketcan::frame::FdFlags::ESI;
    }
    CanFdFrame::with_flags(id, &p[8..8 + len], flags).map(CanAnyFrame::Fd).ok_or(PacketError::FdLength(len))
}

/// A connected `SOCK_SEQPACKET` socket carrying CAN frames (see the module doc), non-blocking;
/// each received frame carries the kernel's arrival time (`SO_TIMESTAMPNS`, [`super::RxTimestamp`]).
pub struct UnixCanSocket {
    socket: socket2::Socket,
    /// Control-message buffer of `recvmsg`, allocated once.
    cmsg: Vec<u8>,
    last: Option<SystemTime>,
}

/// Why a Unix CAN socket operation failed.
#[derive(Debug, thiserror::Error)]
pub enum UnixCanError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("bad packet from the peer: {0}")]
    Packet(#[from] PacketError),
    #[error("the peer closed the socket")]
    Closed,
}

impl embedded_can::Error for UnixCanError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

impl super::TxError for UnixCanError {
    fn queue_full(&self) -> bool {
        matches!(self, UnixCanError::Io(e) if e.raw_os_error() == Some(libc::ENOBUFS))
    }
}

fn seqpacket() -> std::io::Result<socket2::Socket> {
    socket2::Socket::new(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None)
}

impl UnixCanSocket {
    /// Connects to the emulator listening at `path`.
    pub fn connect(path: &Path) -> std::io::Result<Self> {
        let s = seqpacket()?;
        s.connect(&socket2::SockAddr::unix(path)?)?;
        Self::from_socket(s)
    }

    /// Wraps a connected socket (made non-blocking, with receive timestamps).
    pub fn from_socket(socket: socket2::Socket) -> std::io::Result<Self> {
        socket.set_nonblocking(true)?;
        nix::sys::socket::setsockopt(&socket, nix::sys::socket::sockopt::ReceiveTimestampns, &true)
            .map_err(std::io::Error::from)?;
        Ok(UnixCanSocket { socket, cmsg: nix::cmsg_space!(nix::sys::time::TimeSpec), last: None })
    }

    /// A listening socket at `path` (an existing socket file there is replaced).
    pub fn listen(path: &Path) -> std::io::Result<socket2::Socket> {
        if std::fs::symlink_metadata(path).is_ok_and(|m| {
            use std::os::unix::fs::FileTypeExt;
            m.file_type().is_socket()
        }) {
            std::fs::remove_file(path)?;
        }
        let s = seqpacket()?;
        s.bind(&socket2::SockAddr::unix(path)?)?;
        s.listen(1)?;
        Ok(s)
    }
}

impl super::RxTimestamp for UnixCanSocket {
    fn last_rx_time(&self) -> Option<SystemTime> {
        self.last
    }
}

impl embedded_can::nb::Can for UnixCanSocket {
    type Frame = CanAnyFrame;
    type Error = UnixCanError;

    fn transmit(&mut self, frame: &CanAnyFrame) -> nb::Result<Option<CanAnyFrame>, UnixCanError> {
        let Some((p, n)) = encode(frame) else { return Ok(None) };
        match (&self.socket).write(&p[..n]) {
            Ok(_) => Ok(None),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Err(nb::Error::WouldBlock),
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(nb::Error::Other(UnixCanError::Closed)),
            Err(e) => Err(nb::Error::Other(e.into())),
        }
    }

    fn receive(&mut self) -> nb::Result<CanAnyFrame, UnixCanError> {
        use nix::sys::socket::{recvmsg, ControlMessageOwned, MsgFlags, UnixAddr};
        use std::os::fd::AsRawFd;
        let mut p = [0u8; CANFD_MTU + 1];
        let (n, stamp) = {
            let mut iov = [std::io::IoSliceMut::new(&mut p)];
            match recvmsg::<UnixAddr>(self.socket.as_raw_fd(), &mut iov, Some(&mut self.cmsg), MsgFlags::MSG_DONTWAIT) {
                Ok(m) => {
                    let stamp = m.cmsgs().ok().and_then(|mut c| {
                        c.find_map(|c| match c {
                            ControlMessageOwned::ScmTimestampns(t) => Some(t),
                            _ => None,
                        })
                    });
                    (m.bytes, stamp)
                }
                Err(nix::errno::Errno::EAGAIN) => return Err(nb::Error::WouldBlock),
                Err(e) => return Err(nb::Error::Other(UnixCanError::Io(e.into()))),
            }
        };
        if n == 0 {
            return Err(nb::Error::Other(UnixCanError::Closed));
        }
        self.last = stamp.and_then(|t| {
            let (s, ns) = (u64::try_from(t.tv_sec()).ok()?, u32::try_from(t.tv_nsec()).ok()?);
            Some(SystemTime::UNIX_EPOCH + std::time::Duration::new(s, ns))
        });
        decode(&p[..n]).map_err(|e| nb::Error::Other(e.into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Every data frame survives encode → decode; every packet of the two sizes decodes to a
        /// frame or an error, never a panic.
        #[test]
        fn frames_round_trip_and_packets_decode_totally(
            id in 0u16..0x800, data in proptest::collection::vec(any::<u8>(), 0..=64), fd in any::<bool>(),
            junk in proptest::collection::vec(any::<u8>(), 0..100),
        ) {
            let sid = StandardId::new(id).unwrap();
            let f = if fd {
                let n = socketcan::frame::FdFlags::BRS;
                CanFdFrame::with_flags(sid, &data, n).map(CanAnyFrame::Fd)
            } else if data.len() <= 8 {
                CanDataFrame::new(sid, &data).map(CanAnyFrame::Normal)
            } else {
                None
            };
            if let Some(f) = f {
                let (p, n) = encode(&f).unwrap();
                let g = decode(&p[..n]).unwrap();
                prop_assert_eq!(g.id(), f.id());
                prop_assert_eq!(g.data(), f.data());
                prop_assert_eq!(matches!(g, CanAnyFrame::Fd(_)), fd);
            }
            let _ = decode(&junk);
        }
    }

    #[test]
    fn bad_packets_are_named() {
        assert_eq!(decode(&[0; 5]).unwrap_err(), PacketError::Size(5));
        let mut p = [0u8; CAN_MTU];
        p[4] = 9;
        assert_eq!(decode(&p).unwrap_err(), PacketError::Length { len: 9, max: 8 });
        p[..4].copy_from_slice(&ERR_FLAG.to_ne_bytes());
        assert_eq!(decode(&p).unwrap_err(), PacketError::ErrorFrame);
        let mut q = [0u8; CANFD_MTU];
        q[..4].copy_from_slice(&0x800u32.to_ne_bytes());
        assert_eq!(decode(&q).unwrap_err(), PacketError::Id(0x800));
    }

    /// Two connected sockets carry frames both ways; a closed peer is an error, not a hang.
    #[test]
    fn a_socket_pair_carries_frames_and_reports_the_peer_closing() {
        use embedded_can::nb::Can;
        let (a, b) = socket2::Socket::pair(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None).unwrap();
        let (mut a, mut b) = (UnixCanSocket::from_socket(a).unwrap(), UnixCanSocket::from_socket(b).unwrap());
        assert!(matches!(b.receive(), Err(nb::Error::WouldBlock)));
        let f = CanAnyFrame::Fd(
            CanFdFrame::with_flags(StandardId::new(0x108).unwrap(), &[1; 12], socketcan::frame::FdFlags::BRS).unwrap(),
        );
        a.transmit(&f).unwrap();
        let sent = SystemTime::now();
        let g = b.receive().unwrap();
        assert_eq!((g.id(), g.data().len()), (f.id(), 12));
        // The kernel stamped its arrival (between the send and now, within clock granularity).
        let t = super::super::RxTimestamp::last_rx_time(&b).expect("a receive timestamp");
        assert!(
            t <= SystemTime::now() && sent.duration_since(t).unwrap_or_default() < std::time::Duration::from_millis(50)
        );
        drop(a);
        assert!(matches!(b.receive(), Err(nb::Error::Other(UnixCanError::Closed))));
    }
}
