//! The on-target self-test: the board plays the host on the looped-back CAN port, frame by frame
//! as [`protocol::can`] documents it.

use crate::stubs::{BoardFrame, StubCan, StubClock, StubJoint, StubPin};
use embedded_can::{Frame, StandardId};
use firmware::provision::{first_boot, FirstBoot};
use firmware::store::{Aligned, Key, BUFFER_SLACK};
use firmware::{Config, DaisyChain, Node, RamFlash, RecordState, Store};
use protocol::auth::{AuthOp, Nonce};
use protocol::can::cyclic::{ClassicCommand, DriveControl, DriveState, Sync};
use protocol::can::discovery::{Command, Reply};
use protocol::can::ids::NodeId;
use protocol::can::nmt::{ErrorCode, NmtCommand, NmtCs};
use protocol::can::transfer::{self, transfer_crc, AbortCode, Request, Response, Segment, ServiceOp};
use protocol::can::Message;
use protocol::heapless;
use protocol::provision::{parse_blob, BlobError, MAX_BLOB_LEN};

/// Largest record this board holds, bytes.
pub const RECORD_CAP: usize = 512;
const BUF: usize = RECORD_CAP + BUFFER_SLACK;
type BoardFlash = RamFlash<4, 1024>;
type Chain = DaisyChain<StubPin, StubPin, StubPin, 1>;
type BoardNode = Node<StubCan, BoardFlash, Chain, StubClock, StubJoint, BUF>;

/// Where `firmware/ci.sh` puts a provisioning blob for a first-boot run (QEMU's `-device
/// loader,file=BLOB,addr=0x00300000`), in the code memory above the image (memory.x keeps the
/// program below 3 MiB). Without a loader the region reads all zero: no blob.
pub const BLOB_ADDR: usize = 0x0030_0000;

/// The provisioning-blob region, [`MAX_BLOB_LEN`] bytes at [`BLOB_ADDR`].
fn blob_region() -> &'static [u8] {
    // SAFETY: BLOB_ADDR .. + MAX_BLOB_LEN lies in the mps2-an386's 4 MiB code SSRAM, which is
    // always mapped and readable, outside the program (memory.x: FLASH ends at 3 MiB), and
    // nothing writes it while the self-test runs; u8 has no alignment or validity requirement.
    unsafe { core::slice::from_raw_parts(BLOB_ADDR as *const u8, MAX_BLOB_LEN) }
}

/// Serial number of the test module (also in the records built by build.rs).
const SERIAL: u32 = 4711;
/// The module key the self-test provisions (TEST ONLY: a real module gets its own from the maker).
const TEST_MODULE_KEY: protocol::auth::Key = [0x42; 32];
/// The board's stand-in for the MCU unique id (QEMU has none).
const UID: [u8; 12] = *b"qemu-mps2-m4";

/// Records encoded at build time by build.rs (the firmware only decodes records; encoding them on
/// the target would cost flash for the postcard serialiser): revision 1 (a braked joint), revision
/// 2 (heavier distal part, a brake-less joint with a servo hold), and revision 3 with a flipped bit
/// (record CRC fails).
static OLD: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/record_rev1.bin"));
static NEW: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/record_rev2.bin"));
static BAD: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/record_rev3_bad_crc.bin"));

struct Bytes {
    buf: [u8; RECORD_CAP],
    len: usize,
}

impl Bytes {
    fn get(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

struct Tally(u32);

impl Tally {
    fn check(&mut self, ok: bool, name: &str) {
        if ok {
            crate::say(&["selftest: ", name, " ... ok"]);
        } else {
            crate::say(&["selftest: ", name, " ... FAIL"]);
            self.0 += 1;
        }
    }
}

fn n1() -> NodeId {
    NodeId::new(1).unwrap_or_else(|| panic!())
}

fn send(node: &mut BoardNode, m: Message) {
    let mut buf = [0u8; 64];
    if let Ok((id, len)) = m.emit(&mut buf) {
        if let Some(f) = StandardId::new(id).and_then(|s| BoardFrame::new(s, &buf[..len])) {
            let _ = node.bus_mut().to_node.push_back(f);
        }
    }
}

/// Polls the node, then hands every frame it sent to `f`.
fn exchange(node: &mut BoardNode, mut f: impl FnMut(Message)) {
    node.poll();
    while let Some(fr) = node.bus_mut().from_node.pop_front() {
        if let Ok(m) = Message::parse(fr.id, fr.data()) {
            f(m);
        }
    }
}

fn response(node: &mut BoardNode) -> Option<Response> {
    let mut r = None;
    exchange(node, |m| {
        if let Message::Response(_, x) = m {
            r = Some(x);
        }
    });
    r
}

/// Uploads the record; `Some(bytes)` if the transfer ends with a matching CRC.
fn upload(node: &mut BoardNode) -> Option<Bytes> {
    send(node, Message::Request(n1(), Request::UploadInit { block_size: 8 }));
    let Some(Response::UploadInitAck { len, block_size }) = response(node) else { return None };
    let mut out = Bytes { buf: [0; RECORD_CAP], len: 0 };
    send(node, Message::Request(n1(), Request::BlockAck { ack_seq: 0, block_size }));
    for _ in 0..1000 {
        let mut last = 0u8;
        let mut end = None;
        let mut overflow = false;
        exchange(node, |m| match m {
            // The last segment is zero-padded to 8 bytes: take the record's rest of it.
            Message::UploadSegment(_, s) => match s.record_bytes(out.len, len as usize) {
                Some(bytes) if out.len + bytes.len() <= RECORD_CAP => {
                    out.buf[out.len..out.len + bytes.len()].copy_from_slice(bytes);
                    out.len += bytes.len();
                    last = s.seq;
                }
                _ => overflow = true,
            },
            Message::Response(_, Response::UploadEnd { crc }) => end = Some(crc),
            _ => {}
        });
        if overflow {
            return None;
        }
        if let Some(crc) = end {
            return (crc == transfer_crc(out.get()) && out.len == len as usize).then_some(out);
        }
        if last > 0 {
            send(node, Message::Request(n1(), Request::BlockAck { ack_seq: last, block_size }));
        }
    }
    None
}

/// Asks for a challenge; the nonce if all three parts came.
fn challenge(node: &mut BoardNode) -> Option<Nonce> {
    send(node, Message::Request(n1(), Request::ServiceChallenge { op: AuthOp::RecordWrite }));
    let (mut nonce, mut parts) = ([0u8; 16], 0u8);
    exchange(node, |m| {
        if let Message::Response(_, Response::Challenge { part, data }) = m {
            if part == parts {
                transfer::join_part(&mut nonce, part, &data);
                parts += 1;
            }
        }
    });
    (parts == transfer::AUTH_PARTS).then_some(Nonce(nonce))
}

/// Answers a challenge with `key`'s tag; the node's response.
fn answer(node: &mut BoardNode, nonce: &Nonce, key: &protocol::auth::Key) -> Option<Response> {
    let tag = protocol::auth::tag(key, nonce, SERIAL, AuthOp::RecordWrite);
    for (part, data) in transfer::split_parts(&tag).into_iter().enumerate() {
        send(node, Message::Request(n1(), Request::ServiceUnlock { part: part as u8, data }));
    }
    response(node)
}

/// A wrong key is refused; `true` if so.
fn wrong_key_refused(node: &mut BoardNode) -> bool {
    let Some(nonce) = challenge(node) else { return false };
    answer(node, &nonce, &[0x43; 32]) == Some(Response::Abort { code: AbortCode::ACCESS }) && !node.service_mode()
}

/// Unlocks service mode (challenge–response) and writes `rec`; `true` if commit acknowledged with
/// `rec`'s CRC.
fn service_write(node: &mut BoardNode, rec: &[u8]) -> bool {
    let Some(nonce) = challenge(node) else { return false };
    if !matches!(answer(node, &nonce, &TEST_MODULE_KEY), Some(Response::ServiceAck { op: ServiceOp::Unlock, .. })) {
        return false;
    }
    send(node, Message::Request(n1(), Request::DownloadInit { len: rec.len() as u16, block_size: 8 }));
    let Some(Response::DownloadInitAck { block_size }) = response(node) else { return false };
    let total = rec.len().div_ceil(7);
    let mut base = 0;
    while base < total {
        let end = (base + block_size as usize).min(total);
        for i in base..end {
            let data = &rec[i * 7..(i * 7 + 7).min(rec.len())];
            let Ok(data) = heapless::Vec::from_slice(data) else { return false };
            send(
                node,
                Message::DownloadSegment(n1(), Segment { seq: (i - base + 1) as u8, last: i + 1 == total, data }),
            );
            node.poll();
        }
        match response(node) {
            Some(Response::BlockAck { ack_seq, .. }) if ack_seq as usize == end - base => base = end,
            _ => return false,
        }
    }
    let crc = transfer_crc(rec);
    send(node, Message::Request(n1(), Request::DownloadEnd { crc }));
    if response(node) != Some(Response::DownloadEndAck { crc }) {
        return false;
    }
    send(node, Message::Request(n1(), Request::ServiceCommit { crc }));
    let ok = matches!(response(node), Some(Response::ServiceAck { op: ServiceOp::Commit, crc: c, .. }) if c == crc);
    send(node, Message::Request(n1(), Request::ServiceLock));
    response(node);
    ok
}

fn drive(node: &mut BoardNode, c: DriveControl) {
    send(node, Message::DriveControl(Some(n1()), c));
    exchange(node, |_| {});
}

fn nmt(node: &mut BoardNode, cs: NmtCs) {
    send(node, Message::Nmt(NmtCommand { cs, node: None }));
    exchange(node, |_| {});
}

/// One cycle: SYNC `c` (returns the drive state of the feedback), then the command if any, then
/// the clock moves one period.
fn cycle(node: &mut BoardNode, c: u8, cmd: Option<i16>) -> Option<DriveState> {
    send(node, Message::Sync(Sync { counter: c }));
    let mut state = None;
    exchange(node, |m| {
        if let Message::Feedback(_, f) = m {
            state = Some(f.drive);
        }
    });
    if let Some(v) = cmd {
        let mut sp = heapless::Vec::new();
        let _ = sp.push(v);
        send(node, Message::ClassicCommand(ClassicCommand { frame: 0, setpoints: sp }));
        exchange(node, |_| {});
    }
    node.clock_mut().0 += node.config().cycle_us as u64;
    state
}

/// Runs the self-test; returns the number of failed checks.
pub fn run() -> u32 {
    let mut t = Tally(0);
    t.check(
        protocol::decode(OLD).is_ok() && protocol::decode(NEW).is_ok() && protocol::decode(BAD).is_err(),
        "records decode",
    );

    // Factory programming: the record into the RAM flash.
    let mut scratch = Aligned::<BUF>::zeroed();
    let Ok(mut store) = Store::new(BoardFlash::new(), 0..BoardFlash::CAPACITY as u32) else {
        t.check(false, "flash store opens");
        return t.0;
    };
    match parse_blob(blob_region()) {
        Err(BlobError::Empty) => {
            crate::say(&["selftest: blob: none (factory programming)"]);
            t.check(
                first_boot(&mut store, blob_region(), &mut scratch.0) == Ok(FirstBoot::NoBlob),
                "first boot without a blob: nothing to do",
            );
            t.check(store.write(Key::Record, OLD, &mut scratch.0).is_ok(), "record programmed");
        }
        Ok(b) => {
            crate::say(&["selftest: blob: provisioning"]);
            t.check(b.record == OLD, "blob carries the self-test record");
            let first = first_boot(&mut store, blob_region(), &mut scratch.0);
            t.check(
                first == Ok(FirstBoot::Provisioned { len: OLD.len(), serial: SERIAL }),
                "first boot: blob moved into the store",
            );
            let again = first_boot(&mut store, blob_region(), &mut scratch.0);
            t.check(again == Ok(FirstBoot::AlreadyProvisioned), "second boot: store keeps its record, blob ignored");
        }
        Err(_) => return refused_blob(t, store, &mut scratch),
    }
    t.check(store.set_module_key(&TEST_MODULE_KEY, &mut scratch.0).is_ok(), "module key programmed");

    let chain = DaisyChain { enable_in: StubPin(true), enable_out: [StubPin(false)], sense: [StubPin(false)] };
    let joint = StubJoint { position: 0.25, velocity: 0.0, command: f32::NAN, brake: false };
    let node: &'static mut BoardNode = match cortex_m::singleton!(: BoardNode = Node::new(StubCan::new(), store, chain, StubClock(0), joint, Config { uid: UID, ..Config::default() }))
    {
        Some(n) => n,
        None => return t.0 + 1,
    };
    t.check(node.record_state() == RecordState::Valid && node.joint_mut().brake, "boot: record valid, brake on");

    // Discovery.
    send(node, Message::DiscoveryCommand(Command::Query));
    let mut identified = false;
    exchange(node, |m| {
        identified |= matches!(m, Message::DiscoveryReply(Reply::Identify { serial: SERIAL, outputs: 1, .. }))
    });
    t.check(identified, "discovery: identify");
    send(node, Message::DiscoveryCommand(Command::Assign { serial: SERIAL, address: n1(), first_joint: 0 }));
    let (mut acked, mut boot_up) = (false, false);
    exchange(node, |m| match m {
        Message::DiscoveryReply(Reply::AddressAck { .. }) => acked = true,
        Message::Heartbeat(_, h) => boot_up |= h.is_boot_up(),
        _ => {}
    });
    t.check(acked && boot_up && node.address() == Some(n1()), "discovery: address and boot-up");

    // Upload.
    t.check(upload(node).is_some_and(|b| b.get() == OLD), "upload equals flashed record");

    // Braked joint (revision 1: 20 ms deceleration, d = 2 N·m·s/rad): a quick stop under 10 N·m
    // at 0.5 rad/s decelerates with τ_ff − d q̇ = 9 N·m, the brake is on after 20 ms at the latest.
    nmt(node, NmtCs::Start);
    drive(node, DriveControl::Shutdown);
    drive(node, DriveControl::EnableOperation);
    cycle(node, 0, Some(8192));
    cycle(node, 1, Some(8192));
    node.joint_mut().velocity = 0.5;
    drive(node, DriveControl::QuickStop);
    let j = node.joint_mut();
    let decelerating = j.command == 9.0 && !j.brake;
    let mut braked_at = None;
    for ms in 1..=30u32 {
        node.clock_mut().0 += 1000;
        exchange(node, |_| {});
        if braked_at.is_none() && node.joint_mut().brake {
            braked_at = Some(ms);
        }
    }
    t.check(
        decelerating && braked_at == Some(20) && node.joint_mut().command == 0.0,
        "braked joint: decelerate, brake on within the window",
    );
    t.check(node.drive_state() == DriveState::SwitchOnDisabled, "braked joint: quick stop over");
    node.joint_mut().velocity = 0.0;
    nmt(node, NmtCs::EnterPreOperational);

    // Service-mode write: a wrong key is refused, the provisioned one unlocks (HMAC-SHA256).
    t.check(wrong_key_refused(node), "service mode: wrong key refused");
    t.check(service_write(node, NEW), "service write: commit");
    t.check(upload(node).is_some_and(|b| b.get() == NEW), "service write: read-back");

    // Cyclic exchange and saturation.
    nmt(node, NmtCs::Start);
    drive(node, DriveControl::Shutdown);
    drive(node, DriveControl::EnableOperation);
    t.check(node.drive_state() == DriveState::OperationEnabled, "drive enabled");
    cycle(node, 0, Some(8192));
    let before = node.joint_mut().command;
    cycle(node, 1, Some(32767));
    let applied = node.joint_mut().command;
    cycle(node, 2, Some(8192));
    let saturated = node.joint_mut().command;
    // Saturation min(torque_max 40, σ_r σ_m · current_max = 64 · 3/64 · 8) = 24 N·m (build.rs).
    t.check(before == 0.0 && applied == 10.0 && saturated == 24.0, "cyclic: apply at next SYNC, saturate");

    // Watchdog.
    let mut tripped_after = 0;
    for k in 1..=10u8 {
        if cycle(node, 2 + k, None) == Some(DriveState::Fault) {
            tripped_after = k;
            break;
        }
    }
    let (w, _) = node.config().watchdog();
    // Revision 2 is a brake-less joint: at standstill the deceleration is over at once and the
    // drive holds τ_ff = 10 N·m (the last set-point, 8192) plus the PD around q = 0.25 rad.
    let j = node.joint_mut();
    let held = j.command == 10.0 && !j.brake;
    t.check(tripped_after >= 1 && tripped_after <= w + 1 && held, "watchdog: within W+1, brake-less joint held");
    node.joint_mut().position = 0.24;
    let mut pulled_back = false;
    let mut expired_at = None;
    for ms in 1..=60u32 {
        node.clock_mut().0 += 1000;
        let mut expired = false;
        exchange(node, |m| expired |= matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::HOLD_EXPIRED));
        let c = node.joint_mut().command;
        // τ_ff + kp (0.25 − 0.24) = 11 N·m once sampled (f32 rounding of the difference).
        pulled_back |= ms < 40 && (c - 11.0).abs() < 1e-3;
        if expired && expired_at.is_none() {
            expired_at = Some(ms);
        }
    }
    // The hold began when the watchdog tripped, one cycle (2 ms) before the loop: T = 50 ms.
    t.check(pulled_back, "brake-less joint: PD + feedforward hold");
    t.check(
        expired_at == Some(48) && node.joint_mut().command == 0.0,
        "brake-less joint: zero torque + emergency after T",
    );
    drive(node, DriveControl::EnableOperation);
    let latched = (20..25).all(|c| cycle(node, c, Some(20000)) == Some(DriveState::Fault));
    t.check(latched && node.joint_mut().command == 0.0, "watchdog: fault latched");

    // Bad record: refuse operation.
    let _ = node.store_mut().write(Key::Record, BAD, &mut scratch.0);
    nmt(node, NmtCs::ResetNode);
    t.check(matches!(node.record_state(), RecordState::Bad(_)), "bad record detected at boot");
    send(node, Message::DiscoveryCommand(Command::Assign { serial: SERIAL, address: n1(), first_joint: 0 }));
    let mut reported = false;
    exchange(node, |m| reported |= matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::RECORD_INVALID));
    nmt(node, NmtCs::Start);
    drive(node, DriveControl::Shutdown);
    drive(node, DriveControl::EnableOperation);
    t.check(reported && node.drive_state() != DriveState::OperationEnabled, "bad record: reported, enable refused");
    t.0
}

/// A corrupt provisioning blob: refused at first boot, the store stays empty, and the node boots
/// unprovisioned — it takes an address but reports RECORD_INVALID, refuses to enable and sends
/// nothing on the cyclic identifiers.
fn refused_blob(mut t: Tally, mut store: Store<BoardFlash>, scratch: &mut Aligned<BUF>) -> u32 {
    crate::say(&["selftest: blob: corrupt (must be refused)"]);
    let first = first_boot(&mut store, blob_region(), &mut scratch.0);
    t.check(matches!(first, Ok(FirstBoot::Refused(_))), "first boot: corrupt blob refused");
    t.check(matches!(store.read(Key::Record, &mut scratch.0), Ok(None)), "store unchanged: no record");
    let chain = DaisyChain { enable_in: StubPin(true), enable_out: [StubPin(false)], sense: [StubPin(false)] };
    let joint = StubJoint { position: 0.25, velocity: 0.0, command: f32::NAN, brake: false };
    let node: &'static mut BoardNode = match cortex_m::singleton!(: BoardNode = Node::new(StubCan::new(), store, chain, StubClock(0), joint, Config::default()))
    {
        Some(n) => n,
        None => return t.0 + 1,
    };
    t.check(node.record_state() == RecordState::Missing, "boot: unprovisioned");
    send(node, Message::DiscoveryCommand(Command::Query));
    let mut serial = None;
    exchange(node, |m| {
        if let Message::DiscoveryReply(Reply::Identify { serial: s, .. }) = m {
            serial = Some(s);
        }
    });
    let Some(serial) = serial else {
        t.check(false, "unprovisioned node answers discovery");
        return t.0;
    };
    send(node, Message::DiscoveryCommand(Command::Assign { serial, address: n1(), first_joint: 0 }));
    let mut reported = false;
    exchange(node, |m| reported |= matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::RECORD_INVALID));
    t.check(reported, "unprovisioned: RECORD_INVALID reported");
    nmt(node, NmtCs::Start);
    drive(node, DriveControl::Shutdown);
    drive(node, DriveControl::EnableOperation);
    let mut cyclic = 0;
    for c in 0..10u8 {
        send(node, Message::Sync(Sync { counter: c }));
        exchange(node, |m| {
            if matches!(m, Message::Feedback(..) | Message::MotorFeedback(..)) {
                cyclic += 1;
            }
        });
        node.clock_mut().0 += node.config().cycle_us as u64;
    }
    t.check(
        cyclic == 0 && node.drive_state() != DriveState::OperationEnabled,
        "unprovisioned: silent on the cyclic ids, not enabled",
    );
    t.0
}
