//! Tests of the virtual bus, the fault injector and the candump capture.

use super::candump::{self, Capture};
use super::fault::{FaultInjector, Faults};
use super::*;
use embedded_can::nb::Can;
use protocol::can::cyclic::{self, AuxKind, ClassicCommand, DriveState, Feedback};
use protocol::can::ids::{self, NodeId};
use protocol::can::timing::cycle_budget;
use protocol::can::Message;
use std::sync::{Arc, Mutex};

const CLASSIC_1M: BusTiming = BusTiming::Classic { bitrate: 1_000_000 };
const FD_1M_5M: BusTiming = BusTiming::Fd { nominal: 1_000_000, data: 5_000_000 };

fn std_frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::standard(id, data, false).unwrap()
}

fn send<M: Medium>(ep: &mut Endpoint<M>, f: CanFrame) {
    assert!(matches!(ep.transmit(&f), Ok(None)), "send {f:?}");
}

#[test]
fn arbitration_sends_lowest_id_first_when_nodes_send_at_once() {
    let bus = Bus::ideal(CLASSIC_1M);
    let mut listener = bus.endpoint();
    let ids = [0x300u16, 0x181, 0x700, 0x080, 0x100, 0x7E5];
    let mut eps: Vec<_> = ids.iter().map(|_| bus.endpoint()).collect();
    for (ep, &id) in eps.iter_mut().zip(&ids) {
        send(ep, std_frame(id, &[id as u8]));
    }
    // An extended id whose base part equals 0x100 loses against the standard 0x100 but beats 0x181.
    let mut ext = bus.endpoint();
    send(&mut ext, CanFrame::new(raw_id(0x100 << 18 | 5, true).unwrap(), &[]).unwrap());
    bus.run_until_idle();
    let got = listener.drain();
    let order: Vec<String> = got.iter().map(candump::frame_text).collect();
    assert_eq!(order, ["080#80", "100#00", "04000005#", "181#81", "300#00", "700#00", "7E5#E5"]);
    // Back to back: each frame ends exactly one frame time after the previous one. 1-byte 11-bit
    // frames 55 + 10 = 65 bit times, the 0-byte 29-bit frame 80 (see the timing test below), 1 µs each.
    let ends: Vec<u64> = got.iter().map(|f| f.timestamp_ns()).collect();
    let mut t = 0;
    let want: Vec<u64> = [65u64, 65, 80, 65, 65, 65, 65]
        .iter()
        .map(|d| {
            t += d * 1000;
            t
        })
        .collect();
    assert_eq!(ends, want);
}

#[test]
fn a_frame_on_the_wire_is_not_preempted_and_a_node_sends_its_own_mailboxes_by_priority() {
    let bus = Bus::ideal(CLASSIC_1M);
    let mut rx = bus.endpoint();
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    send(&mut a, std_frame(0x500, &[0; 8]));
    bus.advance_to(10); // 0x500 is on the wire (135 µs)
    send(&mut b, std_frame(0x001, &[]));
    send(&mut a, std_frame(0x200, &[]));
    send(&mut a, std_frame(0x180, &[]));
    bus.run_until_idle();
    let got: Vec<u16> = rx.drain().iter().map(|f| f.standard_id().unwrap()).collect();
    assert_eq!(got, [0x500, 0x001, 0x180, 0x200]);
    // Full mailboxes: a lower-priority frame waits, a higher-priority one displaces the worst.
    for id in [0x300, 0x301, 0x302] {
        send(&mut a, std_frame(id, &[]));
    }
    assert_eq!(a.transmit(&std_frame(0x303, &[])), Err(nb::Error::WouldBlock));
    let displaced = a.transmit(&std_frame(0x010, &[])).unwrap().unwrap();
    assert_eq!(displaced.standard_id(), Some(0x302));
    // A node does not receive its own frames.
    bus.run_until_idle();
    let heard: Vec<u16> = a.drain().iter().map(|f| f.standard_id().unwrap()).collect();
    assert_eq!(heard, [0x001]);
    assert_eq!(b.drain().len(), 3 + 3, "a's frames, not its own");
}

#[test]
fn measured_bus_time_per_frame_equals_the_timing_model() {
    // Classic at 1 Mbit/s and 500 kbit/s: 55 + 10 s bit times (80 + 10 s extended), Davis et al. 2007;
    // by hand for 8 B, 11-bit: SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 64 + CRC 15 = 98
    // stuffed bits + ⌊97/4⌋ = 24 stuff + 13 trailer (CRC del, ACK, ACK del, EOF 7, IFS 3) = 135.
    for bitrate in [1_000_000u64, 500_000] {
        let bus = Bus::ideal(BusTiming::Classic { bitrate: bitrate as u32 });
        let mut rx = bus.endpoint();
        let mut tx = bus.endpoint();
        for s in 0..=8usize {
            for ext in [false, true] {
                let start = bus.now_ns();
                let id = if ext { raw_id(0x1234567, true).unwrap() } else { raw_id(0x123, false).unwrap() };
                send(&mut tx, CanFrame::new(id, &vec![0xA5; s]).unwrap());
                bus.run_until_idle();
                let f = rx.receive().unwrap();
                let bits = if ext { 80 } else { 55 } + 10 * s as u64;
                assert_eq!(f.timestamp_ns() - start, bits * 1_000_000_000 / bitrate, "{s} bytes ext {ext}");
            }
        }
    }
    // FD 1/5 Mbit/s (1000 ns nominal bit, 200 ns data bit), 11-bit id, worst-case stuffing, counted by
    // hand from ISO 11898-1:2015 (full working in the FD hand-count test of protocol/src/can/timing.rs):
    // nominal: SOF 1 + ID 11 + RRS 1 + IDE 1 + FDF 1 + res 1 + BRS 1 = 17, + 4 stuff, + CRC delimiter 1
    // + ACK slot 1 + ACK delimiter 1 + EOF 7 + IFS 3 = 34 bits; data: ESI 1 + DLC 4 + 8 s, + stuff
    // ⌊(17 + 5 + 8 s − 1)/4⌋ − 4, + stuff count 4 + CRC-17 17 + 6 fixed stuff bits = 27 (s ≤ 16) or
    // + stuff count 4 + CRC-21 21 + 7 fixed stuff bits = 32 (s > 16).
    //   0 B:  5 +   1 + 27 =  33 →  34 µs +  6.6 µs =  40 600 ns;  no BRS  67 bits =  67 000 ns
    //   8 B:  69 + 17 + 27 = 113 →  34 µs + 22.6 µs =  56 600 ns;  no BRS 147 bits = 147 000 ns
    //  12 B: 101 + 25 + 27 = 153 →  34 µs + 30.6 µs =  64 600 ns;  no BRS 187 bits = 187 000 ns
    //  16 B: 133 + 33 + 27 = 193 →  34 µs + 38.6 µs =  72 600 ns;  no BRS 227 bits = 227 000 ns
    //  20 B: 165 + 41 + 32 = 238 →  34 µs + 47.6 µs =  81 600 ns;  no BRS 272 bits = 272 000 ns
    //  64 B: 517 + 129 + 32 = 678 → 34 µs + 135.6 µs = 169 600 ns;  no BRS 712 bits = 712 000 ns
    let hand: [(usize, u64, u64); 6] = [
        (0, 40_600, 67_000),
        (8, 56_600, 147_000),
        (12, 64_600, 187_000),
        (16, 72_600, 227_000),
        (20, 81_600, 272_000),
        (64, 169_600, 712_000),
    ];
    let bus = Bus::ideal(FD_1M_5M);
    let mut rx = bus.endpoint();
    let mut tx = bus.endpoint();
    let mut busy = 0;
    for (s, with_brs, without_brs) in hand {
        for (brs, ns) in [(true, with_brs), (false, without_brs)] {
            let start = bus.now_ns();
            tx.transmit_fd(0x108, &vec![0x5A; s], brs).unwrap();
            bus.run_until_idle();
            let f = rx.receive_fd().unwrap();
            assert_eq!(f.timestamp_ns() - start, ns, "{s} bytes brs {brs}");
            assert_eq!(f.data().len(), s);
            busy += ns;
        }
    }
    // A 13-byte payload is padded to the 16-byte size and takes as long as a 16-byte frame.
    let start = bus.now_ns();
    tx.transmit_fd(0x108, &[0x5A; 13], true).unwrap();
    bus.run_until_idle();
    assert_eq!(rx.receive_fd().unwrap().timestamp_ns() - start, 72_600);
    busy += 72_600;
    // FEFF (29-bit id), 0 B with BRS: nominal SOF 1 + base ID 11 + SRR 1 + IDE 1 + ID ext 18 + RRS 1 + FDF 1
    // + res 1 + BRS 1 = 36, + ⌊35/4⌋ = 8 stuff, + 13 = 57; data 5 + (⌊40/4⌋ − 8 = 2) + 27 = 34 → 57 000 + 6 800.
    let start = bus.now_ns();
    send(&mut tx, CanFrame::new_fd(raw_id(0x1234567, true).unwrap(), &[], true).unwrap());
    bus.run_until_idle();
    assert_eq!(rx.receive_fd().unwrap().timestamp_ns() - start, 63_800);
    busy += 63_800;
    // Classic frames on an FD bus run at the nominal rate.
    let start = bus.now_ns();
    send(&mut tx, std_frame(0x080, &[1]));
    bus.run_until_idle();
    assert_eq!(rx.receive().unwrap().timestamp_ns() - start, 65_000);
    assert_eq!(bus.stats().busy_ns, busy + 65_000);
    // An FD frame on a classic bus is refused.
    let classic = Bus::ideal(CLASSIC_1M);
    let mut ep = classic.endpoint();
    assert_eq!(ep.transmit_fd(0x108, &[0; 12], true), Err(nb::Error::Other(BusError::FdNotSupported)));
}

/// Runs `cycles` cycles of modrob's cyclic layout for `joints` one-joint modules at `period_us`:
/// SYNC, command frame(s), one feedback frame per joint, all queued at the cycle start. Returns
/// (bus load, frames that could not be queued because the mailboxes were full).
fn cyclic_load(timing: BusTiming, joints: usize, period_us: u64, cycles: u64) -> (f64, u64) {
    let fd = matches!(timing, BusTiming::Fd { .. });
    let bus = Bus::ideal(timing);
    let mut host = bus.endpoint();
    let mut nodes: Vec<_> = (0..joints).map(|_| bus.endpoint()).collect();
    let mut blocked = 0;
    let mut queue = |ep: &mut Endpoint, id: u16, len: usize| {
        let f = CanFrame::standard(id, &vec![0x55; len], fd).unwrap();
        if ep.transmit(&f).is_err() {
            blocked += 1;
        }
    };
    for c in 0..cycles {
        bus.advance_to(c * period_us);
        queue(&mut host, ids::SYNC, cyclic::SYNC_LEN);
        if fd {
            // Padded to the next FD size, on that size's identifier.
            let len = protocol::can::timing::fd_padded_len(2 * joints).unwrap();
            queue(&mut host, ids::fd_command_id(len).unwrap(), len);
        } else {
            // Every classic command frame is 8 bytes (the last one padded).
            for k in 0..joints.div_ceil(cyclic::JOINTS_PER_CLASSIC_COMMAND) {
                queue(&mut host, ids::COMMAND_BASE + k as u16, 2 * cyclic::JOINTS_PER_CLASSIC_COMMAND);
            }
        }
        for (j, ep) in nodes.iter_mut().enumerate() {
            queue(ep, ids::FEEDBACK_BASE + 1 + j as u16, cyclic::FEEDBACK_LEN);
        }
    }
    bus.advance_to(cycles * period_us);
    (bus.stats().load(), blocked)
}

#[test]
fn bus_load_of_the_cyclic_pattern_equals_the_timing_model() {
    // 6 joints at 1 kHz. CAN FD 1/5 Mbit/s: 446.8 µs per cycle → 44.68 % load. By hand (frame times as
    // in the test above): SYNC 1 B 34 µs + 43 × 0.2 µs = 42.6, command 12 B 64.6, 6 × feedback 8 B 56.6.
    // 42.6 + 64.6 + 339.6 = 446.8 µs.
    let budget = cycle_budget(6, FD_1M_5M, 1.0).unwrap();
    let (load, blocked) = cyclic_load(FD_1M_5M, 6, 1000, 200);
    assert_eq!(blocked, 0);
    assert!((load - budget.bus_time_us / 1000.0).abs() < 1e-12, "FD load {load} vs {}", budget.bus_time_us / 1000.0);
    assert!((load - 0.4468).abs() < 1e-12, "{load}");
    // Classic 1 Mbit/s: 1145 bit times = 1145 µs per cycle — more than 1 ms: at 1 kHz the offered
    // load is 114.5 %, the bus saturates (load → 100 %) and frames back up in the mailboxes.
    let classic = cycle_budget(6, CLASSIC_1M, 1.0).unwrap();
    assert_eq!(classic.bits_per_cycle, 1145);
    let (load, blocked) = cyclic_load(CLASSIC_1M, 6, 1000, 200);
    assert!(load > 0.999 && load <= 1.0, "classic saturates: {load}");
    assert!(blocked > 0, "the backlog must overflow the mailboxes");
    // At 500 Hz the same pattern fits: load = 1145 µs / 2000 µs.
    let (load, blocked) = cyclic_load(CLASSIC_1M, 6, 2000, 200);
    assert_eq!(blocked, 0);
    assert!((load - classic.bus_time_us / 2000.0).abs() < 1e-12, "{load}");
    // The highest rate the model allows at 100 % load keeps up exactly (873 Hz ⇔ 1145 µs).
    let (load, blocked) = cyclic_load(CLASSIC_1M, 6, 1145, 200);
    assert_eq!(blocked, 0);
    assert!((load - 1.0).abs() < 1e-12, "{load}");
}

#[test]
fn a_full_receive_queue_reports_overrun_once_and_keeps_the_oldest_frames() {
    let bus = Bus::ideal(CLASSIC_1M);
    let mut rx = bus.endpoint();
    let mut tx = bus.endpoint();
    for k in 0..(RX_QUEUE as u32 + 10) {
        send(&mut tx, std_frame(0x181, &k.to_le_bytes()));
        bus.run_until_idle();
    }
    assert_eq!(rx.receive(), Err(nb::Error::Other(BusError::Overrun)));
    let first = rx.receive().unwrap();
    assert_eq!(first.data(), 0u32.to_le_bytes());
    assert_eq!(rx.drain().len(), RX_QUEUE - 1);
}

#[test]
fn a_detached_endpoint_loses_its_pending_frames_and_receives_nothing() {
    let bus = Bus::ideal(CLASSIC_1M);
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    let mut host = bus.endpoint();
    send(&mut a, std_frame(0x181, &[1]));
    send(&mut b, std_frame(0x182, &[2]));
    b.detach();
    assert!(b.is_detached() && !a.is_detached());
    assert_eq!(b.transmit(&std_frame(0x183, &[3])), Err(nb::Error::WouldBlock));
    bus.run_until_idle();
    let got: Vec<u16> = host.drain().iter().map(|f| f.standard_id().unwrap()).collect();
    assert_eq!(got, [0x181], "b's queued frame vanished with it");
    send(&mut host, std_frame(0x100, &[]));
    bus.run_until_idle();
    assert_eq!(b.drain().len(), 0);
    assert_eq!(a.drain().len(), 1);
}

// ---------------------------------------------------------------------------------------------
// Fault injector
// ---------------------------------------------------------------------------------------------

fn run_lossy(seed: u64, n: u64, faults: Faults) -> (u64, Bus<FaultInjector<Ideal>>) {
    let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, faults, seed));
    let mut rx = bus.endpoint();
    let mut tx = bus.endpoint();
    let mut got = 0;
    for k in 0..n {
        send(&mut tx, std_frame(0x181, &k.to_le_bytes()));
        bus.run_until_idle();
        got += rx.drain().len() as u64;
    }
    (got, bus)
}

#[test]
fn fault_injector_drop_rate_is_within_tolerance_for_a_seeded_run() {
    let n = 20_000;
    let p = 0.1;
    let (got, bus) = run_lossy(7, n, Faults { drop_prob: p, ..Faults::default() });
    let lost = n - got;
    let sigma = (n as f64 * p * (1.0 - p)).sqrt();
    assert!((lost as f64 - n as f64 * p).abs() < 4.0 * sigma, "lost {lost} of {n}");
    let s = bus.stats();
    assert_eq!((s.frames, s.dropped, s.delivered), (n, lost, got));
    assert_eq!(bus.with_medium(|m| m.stats().dropped), lost);
    // Dropped frames still occupied the bus.
    assert_eq!(s.busy_ns, n * 135_000);
    // Deterministic: the same seed loses the same frames, another seed others.
    assert_eq!(run_lossy(7, n, Faults { drop_prob: p, ..Faults::default() }).0, got);
    assert_ne!(run_lossy(8, n, Faults { drop_prob: p, ..Faults::default() }).0, got);
}

#[test]
fn a_corrupted_frame_is_lost_for_every_receiver() {
    let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, Faults { corrupt_prob: 0.3, ..Faults::default() }, 11));
    let mut rxs: Vec<_> = (0..3).map(|_| bus.endpoint()).collect();
    let mut tx = bus.endpoint();
    let n = 2000u32;
    let mut seqs: Vec<Vec<u32>> = vec![Vec::new(); 3];
    for k in 0..n {
        send(&mut tx, std_frame(0x181, &k.to_le_bytes()));
        bus.run_until_idle();
        for (r, s) in rxs.iter_mut().zip(&mut seqs) {
            s.extend(r.drain().iter().map(|f| u32::from_le_bytes(f.data().try_into().unwrap())));
        }
    }
    assert_eq!(seqs[0], seqs[1]);
    assert_eq!(seqs[0], seqs[2]);
    let crc = bus.stats().crc_errors;
    // 2000 × 0.3 = 600 expected, σ = √(2000 · 0.3 · 0.7) ≈ 20.5: within 4σ.
    assert!(crc.abs_diff(600) < 82, "{crc}");
    assert_eq!(seqs[0].len() as u64, n as u64 - crc);
    assert_eq!(bus.with_medium(|m| m.stats().corrupted), crc);
}

#[test]
fn added_delay_shifts_the_delivery_timestamp() {
    let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, Faults { delay_us: 250, ..Faults::default() }, 1));
    let mut rx = bus.endpoint();
    let mut tx = bus.endpoint();
    send(&mut tx, std_frame(0x080, &[0]));
    bus.advance_to(100);
    assert!(rx.receive().is_err(), "not yet: the frame ends at 65 µs, arrives at 315 µs");
    bus.advance_to(314);
    assert!(rx.receive().is_err());
    bus.advance_to(315);
    assert_eq!(rx.receive().unwrap().timestamp_us(), 65 + 250);
    // The delay does not hold the bus: a second frame follows the first on the wire at once.
    send(&mut tx, std_frame(0x081, &[0]));
    send(&mut tx, std_frame(0x082, &[0]));
    let t0 = bus.now_us();
    bus.run_until_idle();
    let ts: Vec<u64> = rx.drain().iter().map(|f| f.timestamp_us()).collect();
    assert_eq!(ts, [t0 + 65 + 250, t0 + 130 + 250]);
}

#[test]
fn bus_off_silences_a_node_until_it_recovers() {
    let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, Faults::default(), 1));
    let mut host = bus.endpoint();
    let mut node = bus.endpoint();
    let mut other = bus.endpoint();
    bus.with_medium(|m| m.bus_off(node.index(), 5_000));
    let mut from_node = Vec::new();
    let mut refused = 0;
    for ms in 0..10u64 {
        bus.advance_to(ms * 1000);
        assert_eq!(node.state_changed(), (ms == 5).then_some(NodeState::BusOff));
        if ms >= 5 {
            assert_eq!(node.transmit(&std_frame(0x701, &[ms as u8])), Err(nb::Error::WouldBlock), "embedded-can view");
        }
        match node.send(&std_frame(0x701, &[ms as u8])) {
            Ok(_) => {}
            Err(nb::Error::Other(BusError::BusOff)) => refused += 1,
            Err(e) => panic!("{e:?}"),
        }
        send(&mut other, std_frame(0x702, &[ms as u8]));
        send(&mut host, std_frame(0x080, &[ms as u8]));
        bus.advance_to(ms * 1000 + 999);
        for f in host.drain() {
            if f.standard_id() == Some(0x701) {
                from_node.push(f.data()[0]);
            }
        }
        let heard = node.drain();
        if ms >= 5 {
            assert!(heard.is_empty(), "a bus-off node receives nothing");
            assert_eq!(node.state(), NodeState::BusOff);
        } else {
            assert_eq!(heard.len(), 2);
            assert_eq!(node.state(), NodeState::ErrorActive);
        }
        assert_eq!(other.drain().len(), if ms >= 5 { 1 } else { 2 }, "the rest of the bus is unaffected");
    }
    assert_eq!(from_node, [0, 1, 2, 3, 4]);
    assert_eq!(refused, 5);
    bus.with_medium(|m| m.recover(node.index()));
    assert_eq!(node.state(), NodeState::ErrorActive);
    assert_eq!(node.state_changed(), Some(NodeState::ErrorActive));
    send(&mut node, std_frame(0x701, &[99]));
    bus.run_until_idle();
    assert_eq!(host.drain()[0].data(), [99]);
}

#[test]
fn a_frame_queued_before_bus_off_is_discarded() {
    let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, Faults::default(), 1));
    let mut host = bus.endpoint();
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    send(&mut b, std_frame(0x100, &[0; 8])); // on the wire 0..135 µs
    send(&mut a, std_frame(0x181, &[1]));
    bus.with_medium(|m| m.bus_off(a.index(), 100));
    bus.run_until_idle();
    let got: Vec<u16> = host.drain().iter().map(|f| f.standard_id().unwrap()).collect();
    assert_eq!(got, [0x100]);
    assert_eq!(a.pending(), 0);
}

#[test]
fn a_babbling_node_starves_lower_priority_ids() {
    let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, Faults::default(), 1));
    bus.with_medium(|m| m.babble(std_frame(0x001, &[0xFF; 8]), 1_000, 11_000));
    let mut host = bus.endpoint();
    let mut nmt = bus.endpoint();
    let mut fb = bus.endpoint();
    bus.advance_to(1_000);
    send(&mut nmt, std_frame(ids::NMT, &[1, 0])); // id 0 still beats the babbler
    send(&mut fb, std_frame(0x181, &[0; 8]));
    bus.advance_to(2_000);
    bus.reset_stats();
    bus.advance_to(10_900);
    assert!(bus.stats().load() > 0.999, "the babbler saturates the bus");
    bus.advance_to(11_000 - 1);
    let during = host.drain();
    assert!(during.iter().any(|f| f.standard_id() == Some(0x000)));
    assert!(during.iter().all(|f| f.standard_id() != Some(0x181)), "0x181 starved while the babbler runs");
    assert!(during.iter().filter(|f| f.standard_id() == Some(0x001)).count() > 70);
    bus.advance_to(12_000);
    let after = host.drain();
    let f = after.iter().find(|f| f.standard_id() == Some(0x181)).expect("0x181 gets through once the babbler stops");
    assert!(f.timestamp_us() >= 11_000);
    assert!(bus.with_medium(|m| m.stats().babbled) > 70);
}

// ---------------------------------------------------------------------------------------------
// Capture
// ---------------------------------------------------------------------------------------------

/// A `Write` into a shared buffer (the capture lives inside the bus).
#[derive(Clone, Default)]
struct SharedBuf(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for SharedBuf {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SharedBuf {
    fn text(&self) -> String {
        String::from_utf8(self.0.lock().unwrap().clone()).unwrap()
    }
}

#[test]
fn capture_writes_candump_lines_that_parse_back_to_the_same_frames() {
    let out = SharedBuf::default();
    let bus = Bus::new(FD_1M_5M, Capture::new(Ideal, out.clone()).epoch_us(1_436_509_052_000_000));
    let mut rx = bus.endpoint();
    let mut tx = bus.endpoint();
    let frames = [
        std_frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]),
        std_frame(0x080, &[]),
        CanFrame::new(raw_id(0x1234567, true).unwrap(), &[1, 2, 3]).unwrap(),
        CanFrame::new_remote(raw_id(0x7E5, false).unwrap(), 2).unwrap(),
        CanFrame::new_fd(raw_id(0x108, false).unwrap(), &[0xDE, 0xAD, 0xBE, 0xEF], true).unwrap(),
        CanFrame::new_fd(raw_id(0x108, false).unwrap(), &[7; 13], false).unwrap(), // padded to 16
    ];
    for f in &frames {
        send(&mut tx, *f);
        bus.run_until_idle();
    }
    let delivered = rx.drain();
    let text = out.text();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "(1436509052.000095) vcan0 123#DEADBEEF");
    assert!(lines[1].ends_with(" vcan0 080#"));
    assert!(lines[2].ends_with(" vcan0 01234567#010203"));
    assert!(lines[3].ends_with(" vcan0 7E5#R2"));
    assert!(lines[4].ends_with(" vcan0 108##1DEADBEEF"));
    assert!(lines[5].ends_with(&format!(" vcan0 108##0{}{}", "07".repeat(13), "00".repeat(3))));
    let parsed = candump::parse_log(&text).unwrap();
    assert_eq!(parsed.len(), frames.len());
    for (p, d) in parsed.iter().zip(&delivered) {
        assert_eq!(p.iface, "vcan0");
        assert_eq!(p.t_us, 1_436_509_052_000_000 + d.timestamp_us());
        assert_eq!(p.frame, d.with_timestamp_ns(p.t_us * 1000));
        assert_eq!(candump::line(p.t_us, "vcan0", &p.frame), candump::line(p.t_us, "vcan0", d));
    }
}

#[test]
fn candump_parser_rejects_malformed_lines() {
    for bad in [
        "",
        "(1.5) vcan0 123#00",
        "1.000000 vcan0 123#00",
        "(1.000000) vcan0",
        "(1.000000) vcan0 12#00",
        "(1.000000) vcan0 800#00",
        "(1.000000) vcan0 123#0",
        "(1.000000) vcan0 123#0011223344556677889",
        "(1.000000) vcan0 123#001122334455667788",
        "(1.000000) vcan0 123##4DEAD",
        "(1.000000) vcan0 123##1DEADBEEF00112233FF",
        "(1.000000) vcan0 123#R9",
        "(1.000000) vcan0 12G#00",
        "(1.000000) vcan0 123#ÄÄ",
        "(99999999999999999.000000) vcan0 123#00",
        "(1.000000) vcan0 123#00 extra",
    ] {
        assert!(candump::parse_line(bad).is_err(), "{bad:?}");
    }
    let r = candump::parse_line("(1436509052.249713) can1 123##1DEADBEEF").unwrap();
    assert_eq!(
        (r.t_us, r.iface.as_str(), r.frame.is_fd(), r.frame.is_brs()),
        (1_436_509_052_249_713, "can1", true, true)
    );
    assert_eq!(r.frame.data(), [0xDE, 0xAD, 0xBE, 0xEF]);
    assert!(candump::parse_line("(0.000001) vcan0 123##0").unwrap().frame.data().is_empty());
}

#[test]
fn capture_outside_the_fault_injector_records_what_receivers_got_inside_it_the_wire() {
    let faults = Faults { drop_prob: 1.0, ..Faults::default() };
    let outer = SharedBuf::default();
    let inner = SharedBuf::default();
    let a = Bus::new(CLASSIC_1M, Capture::new(FaultInjector::new(Ideal, faults, 3), outer.clone()));
    let b = Bus::new(CLASSIC_1M, FaultInjector::new(Capture::new(Ideal, inner.clone()), faults, 3));
    let (mut ta, mut tb) = (a.endpoint(), b.endpoint());
    let (_ra, _rb) = (a.endpoint(), b.endpoint());
    for k in 0..5u8 {
        send(&mut ta, std_frame(0x181, &[k]));
        send(&mut tb, std_frame(0x181, &[k]));
        a.run_until_idle();
        b.run_until_idle();
    }
    assert_eq!(outer.text(), "");
    assert_eq!(inner.text().lines().count(), 5);
}

/// Minimal DBC reader, written apart from `protocol/src/can/dbc_check.rs` (which is private to
/// the protocol's tests): `BO_ id name: len sender` and Intel-order `SG_` lines.
/// (name, start bit, length, signed, factor).
type DbcSignal = (String, u16, u8, bool, f64);

fn dbc_messages() -> Vec<(u16, String, Vec<DbcSignal>)> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../protocol/modrob.dbc")).unwrap();
    let mut out: Vec<(u16, String, Vec<DbcSignal>)> = Vec::new();
    for line in text.lines() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix("BO_ ") {
            let mut w = rest.split_whitespace();
            let id = w.next().unwrap().parse().unwrap();
            out.push((id, w.next().unwrap().trim_end_matches(':').to_string(), Vec::new()));
        } else if let Some(rest) = t.strip_prefix("SG_ ") {
            let (head, tail) = rest.split_once(" : ").unwrap();
            let name = head.split_whitespace().next().unwrap().to_string();
            let mut w = tail.split_whitespace();
            let layout = w.next().unwrap();
            let (start, r) = layout.split_once('|').unwrap();
            let (len, order) = r.split_once('@').unwrap();
            assert!(order.starts_with('1'), "Intel byte order");
            let factor = w.next().unwrap().trim_start_matches('(').split(',').next().unwrap().parse().unwrap();
            out.last_mut().unwrap().2.push((
                name,
                start.parse().unwrap(),
                len.parse().unwrap(),
                order.ends_with('-'),
                factor,
            ));
        }
    }
    out
}

fn dbc_decode(data: &[u8], start: u16, len: u8, signed: bool, factor: f64) -> f64 {
    let mut raw = 0u64;
    for b in 0..len as usize {
        let pos = start as usize + b;
        raw |= (((data[pos / 8] >> (pos % 8)) & 1) as u64) << b;
    }
    let v = if signed && (raw >> (len - 1)) & 1 == 1 { raw as i64 - (1i64 << len) } else { raw as i64 };
    v as f64 * factor
}

#[test]
fn a_capture_of_protocol_frames_decodes_with_the_project_dbc() {
    let out = SharedBuf::default();
    let bus = Bus::new(CLASSIC_1M, Capture::new(Ideal, out.clone()));
    let _rx = bus.endpoint();
    let mut tx = bus.endpoint();
    let fb = Feedback {
        drive: DriveState::OperationEnabled,
        warning: false,
        aux_kind: AuxKind::Torque,
        cycle_mod4: 3,
        position: Feedback::position_from_rad(0.75),
        velocity: Feedback::velocity_from_rad_s(-1.5),
        aux: 321,
    };
    let msgs = [
        Message::Sync(cyclic::Sync { counter: 42 }),
        Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: protocol::heapless::Vec::from_slice(&[16384, -8192, 0, 100]).unwrap(),
        }),
        Message::Feedback(NodeId::new(3).unwrap(), fb),
    ];
    for m in &msgs {
        let mut buf = [0u8; 64];
        let (id, len) = m.emit(&mut buf).unwrap();
        send(&mut tx, std_frame(id, &buf[..len]));
    }
    bus.run_until_idle();
    let dbc = dbc_messages();
    let mut decoded = std::collections::HashMap::new();
    for r in candump::parse_log(&out.text()).unwrap() {
        let id = r.frame.standard_id().unwrap();
        let (_, name, sigs) = dbc.iter().find(|m| m.0 == id).unwrap_or_else(|| panic!("{id:#x} not in the DBC"));
        // And the protocol's own parser agrees the frame is what was sent.
        assert!(msgs.contains(&Message::parse(id, r.frame.data()).unwrap()));
        for (s, start, len, signed, factor) in sigs {
            decoded.insert(format!("{name}.{s}"), dbc_decode(r.frame.data(), *start, *len, *signed, *factor));
        }
    }
    assert_eq!(decoded["SYNC.Counter"], 42.0);
    assert_eq!(decoded["FEEDBACK_N3.Position"], 0.75);
    assert_eq!(decoded["FEEDBACK_N3.Velocity"], -1.5);
    assert_eq!(decoded["FEEDBACK_N3.DriveState"], 2.0);
    assert_eq!(decoded["FEEDBACK_N3.CycleMod4"], 3.0);
    assert_eq!(decoded["FEEDBACK_N3.Aux"], 321.0);
    assert_eq!(decoded["CMD0.Tau00"], 0.5);
    assert_eq!(decoded["CMD0.Tau01"], -0.25);
}

// ---------------------------------------------------------------------------------------------
// The real firmware node on the bus
// ---------------------------------------------------------------------------------------------

mod firmware_node {
    use super::*;
    use firmware::{ChainPort, Config, JointIo, JointSample, Node, RamFlash, SensorFault, Store};
    use protocol::can::discovery::{Command, Reply};
    use protocol::can::nmt::ErrorCode;

    type Flash = RamFlash<4, 4096>;

    /// First module of the chain: enable-in asserted by the host, nothing behind it.
    struct FirstInChain;

    impl ChainPort for FirstInChain {
        fn outputs(&self) -> u8 {
            1
        }
        fn enable_in(&mut self) -> bool {
            true
        }
        fn set_enable_out(&mut self, _: u8, _: bool) {}
        fn sensed(&mut self, _: u8) -> bool {
            false
        }
    }

    struct StillJoint;

    impl JointIo for StillJoint {
        fn sample(&mut self, _: u8) -> Result<JointSample, SensorFault> {
            Ok(JointSample { position: 0.0, velocity: 0.0, aux: firmware::Aux::None, motor: None })
        }
        fn command(&mut self, _: u8, _: f32) {}
        fn set_brake(&mut self, _: u8, _: bool) {}
    }

    type TestNode = Node<Endpoint, Flash, FirstInChain, BusClock, StillJoint>;

    fn node_on(bus: &Bus, serial: u32) -> TestNode {
        let store = Store::new(Flash::new(), 0..Flash::CAPACITY as u32).unwrap();
        let mut node = Node::new(bus.endpoint(), store, FirstInChain, bus.clock(), StillJoint, Config::default());
        node.set_serial(serial).unwrap();
        node
    }

    fn host_send(host: &mut Endpoint, m: Message) {
        let mut buf = [0u8; 64];
        let (id, len) = m.emit(&mut buf).unwrap();
        send(host, std_frame(id, &buf[..len]));
    }

    fn parsed(host: &mut Endpoint) -> Vec<(u64, Message)> {
        host.drain()
            .iter()
            .map(|f| (f.timestamp_us(), Message::parse(f.standard_id().unwrap(), f.data()).unwrap()))
            .collect()
    }

    #[test]
    fn a_firmware_node_is_discovered_and_its_boot_up_message_arrives_on_the_bus() {
        let bus = Bus::ideal(CLASSIC_1M);
        let mut host = bus.endpoint();
        let mut node = node_on(&bus, 4711);
        host_send(&mut host, Message::DiscoveryCommand(Command::Query));
        bus.run_until_idle();
        node.poll();
        bus.run_until_idle();
        let got = parsed(&mut host);
        assert!(
            matches!(got[..], [(_, Message::DiscoveryReply(Reply::Identify { serial: 4711, outputs: 1, .. }))]),
            "{got:?}"
        );
        let address = NodeId::new(5).unwrap();
        host_send(&mut host, Message::DiscoveryCommand(Command::Assign { serial: 4711, address, first_joint: 0 }));
        bus.run_until_idle();
        node.poll();
        bus.run_until_idle();
        let got = parsed(&mut host);
        assert!(
            got.iter().any(|(_, m)| matches!(m, Message::DiscoveryReply(Reply::AddressAck { serial: 4711, .. }))),
            "{got:?}"
        );
        let (t_boot, _) = *got
            .iter()
            .find(|(_, m)| matches!(m, Message::Heartbeat(a, hb) if *a == address && hb.is_boot_up()))
            .unwrap_or_else(|| panic!("no boot-up message: {got:?}"));
        // No record in flash: the node says so.
        assert!(got.iter().any(
            |(_, m)| matches!(m, Message::Emergency(a, e) if *a == address && e.code == ErrorCode::RECORD_INVALID)
        ));
        // The node's heartbeat timer runs on the bus's virtual clock: the next heartbeat goes out
        // at the first poll after 100 ms.
        let t = bus.now_us();
        bus.advance_to(t + 99_000);
        node.poll();
        bus.run_until_idle();
        assert!(parsed(&mut host).is_empty());
        bus.advance_to(t + 100_000);
        node.poll();
        bus.run_until_idle();
        let got = parsed(&mut host);
        assert!(
            matches!(got[..], [(ts, Message::Heartbeat(a, _))] if a == address && ts > t_boot + 100_000),
            "{got:?}"
        );
    }

    #[test]
    fn firmware_nodes_run_in_threads_while_the_emulator_advances_the_clock() {
        use std::sync::atomic::{AtomicBool, Ordering};
        let bus = Bus::ideal(CLASSIC_1M);
        let mut host = bus.endpoint();
        let stop = Arc::new(AtomicBool::new(false));
        let threads: Vec<_> = (0..3u32)
            .map(|k| {
                let mut node = node_on(&bus, 100 + k);
                let stop = stop.clone();
                std::thread::spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        node.poll();
                        std::thread::yield_now();
                    }
                })
            })
            .collect();
        host_send(&mut host, Message::DiscoveryCommand(Command::Query));
        let mut serials = Vec::new();
        // Step the virtual clock in 100 µs steps until every node has answered (bounded).
        for _ in 0..100_000 {
            bus.advance_by(100);
            for (_, m) in parsed(&mut host) {
                if let Message::DiscoveryReply(Reply::Identify { serial, .. }) = m {
                    serials.push(serial);
                }
            }
            if serials.len() == 3 {
                break;
            }
            std::thread::yield_now();
        }
        stop.store(true, Ordering::Relaxed);
        for t in threads {
            t.join().unwrap();
        }
        serials.sort_unstable();
        assert_eq!(serials, [100, 101, 102]);
    }
}

mod firmware_bus_off {
    use super::*;
    use firmware::{ChainPort, Config, JointIo, JointSample, Node, RamFlash, SensorFault, Store};
    use protocol::can::discovery::Command;
    use protocol::can::nmt::ErrorCode;

    struct Chain;
    impl ChainPort for Chain {
        fn outputs(&self) -> u8 {
            1
        }
        fn enable_in(&mut self) -> bool {
            true
        }
        fn set_enable_out(&mut self, _: u8, _: bool) {}
        fn sensed(&mut self, _: u8) -> bool {
            false
        }
    }
    struct Joint;
    impl JointIo for Joint {
        fn sample(&mut self, _: u8) -> Result<JointSample, SensorFault> {
            Ok(JointSample { position: 0.0, velocity: 0.0, aux: firmware::Aux::None, motor: None })
        }
        fn command(&mut self, _: u8, _: f32) {}
        fn set_brake(&mut self, _: u8, _: bool) {}
    }

    type Flash = RamFlash<4, 4096>;
    type Faulty = FaultInjector<Ideal>;
    type TestNode = Node<Endpoint<Faulty>, Flash, Chain, BusClock<Faulty>, Joint>;

    /// The board loop: poll the controller status, tell the node, run it.
    fn board_poll(node: &mut TestNode) {
        if node.bus_mut().state_changed() == Some(NodeState::BusOff) {
            node.bus_off();
        }
        node.poll();
    }

    #[test]
    fn a_bus_off_firmware_node_is_silent_and_reports_bus_off_after_recovery() {
        let bus = Bus::new(CLASSIC_1M, FaultInjector::new(Ideal, Faults::default(), 1));
        let mut host = bus.endpoint();
        let store = Store::new(Flash::new(), 0..Flash::CAPACITY as u32).unwrap();
        let mut node = Node::new(bus.endpoint(), store, Chain, bus.clock(), Joint, Config::default());
        node.set_serial(9).unwrap();
        let me = node.bus_mut().index();
        let address = NodeId::new(1).unwrap();
        let mut buf = [0u8; 8];
        let (id, len) =
            Message::DiscoveryCommand(Command::Assign { serial: 9, address, first_joint: 0 }).emit(&mut buf).unwrap();
        send(&mut host, std_frame(id, &buf[..len]));
        bus.run_until_idle();
        board_poll(&mut node);
        bus.run_until_idle();
        assert!(!host.drain().is_empty());
        bus.with_medium(|m| m.bus_off(me, 1_000));
        // 300 ms bus-off: heartbeats are due, nothing comes out.
        for ms in 1..300u64 {
            bus.advance_to(ms * 1000);
            board_poll(&mut node);
        }
        bus.run_until_idle();
        assert!(host.drain().is_empty(), "a bus-off node is silent");
        bus.with_medium(|m| m.recover(me));
        board_poll(&mut node);
        bus.run_until_idle();
        let got: Vec<Message> =
            host.drain().iter().map(|f| Message::parse(f.standard_id().unwrap(), f.data()).unwrap()).collect();
        assert!(
            got.iter().any(
                |m| matches!(m, Message::Emergency(a, e) if *a == address && e.code == ErrorCode::BUS_OFF_RECOVERED)
            ),
            "{got:?}"
        );
    }
}

mod candump_props {
    use super::*;
    use proptest::prelude::*;

    fn any_frame() -> impl Strategy<Value = CanFrame> {
        let id = prop_oneof![
            (0u32..0x800).prop_map(|r| raw_id(r, false).unwrap()),
            (0u32..0x2000_0000).prop_map(|r| raw_id(r, true).unwrap())
        ];
        let classic = (id.clone(), proptest::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(id, d)| CanFrame::new(id, &d).unwrap());
        let remote = (id.clone(), 0usize..=8).prop_map(|(id, dlc)| CanFrame::new_remote(id, dlc).unwrap());
        let fd = (id, proptest::collection::vec(any::<u8>(), 0..=64), any::<bool>())
            .prop_map(|(id, d, brs)| CanFrame::new_fd(id, &d, brs).unwrap());
        prop_oneof![classic, remote, fd]
    }

    proptest! {
        #[test]
        fn candump_line_round_trips(f in any_frame(), t_us in 0u64..10_000_000_000_000_000) {
            let l = candump::line(t_us, "vcan0", &f);
            let r = candump::parse_line(&l).unwrap();
            prop_assert_eq!(r.t_us, t_us);
            prop_assert_eq!(r.frame, f.with_timestamp_ns(t_us * 1000));
        }

        #[test]
        fn candump_parser_is_total(s in "\\PC{0,80}", t in "[0-9A-F#R.()]{0,40}") {
            let _ = candump::parse_line(&s);
            let _ = candump::parse_line(&format!("(1.000000) vcan0 {t}"));
        }
    }
}

#[test]
fn an_acceptance_filter_keeps_rejected_classic_frames_out_and_port_state_tracks_mailboxes() {
    let bus = Bus::ideal(CLASSIC_1M);
    let mut filtered = bus.endpoint();
    let mut plain = bus.endpoint();
    let mut tx = bus.endpoint();
    filtered.set_acceptance_filter(Some(|f: &CanFrame| f.standard_id() == Some(0x080)));
    let mut st = Vec::new();
    bus.port_state(&[filtered.index(), tx.index()], &mut st);
    assert_eq!((st[0].rx_ready, st[1].tx_full), (false, false));
    let epoch0 = st[1].tx_epoch;
    for id in [0x181, 0x080, 0x701] {
        send(&mut tx, std_frame(id, &[1]));
    }
    bus.port_state(&[filtered.index(), tx.index()], &mut st);
    assert!(st[1].tx_full, "three mailboxes taken");
    assert_ne!(st[1].tx_epoch, epoch0);
    let full_epoch = st[1].tx_epoch;
    // A lower-priority frame is refused without changing the mailboxes.
    assert!(matches!(tx.transmit(&std_frame(0x7FF, &[])), Err(nb::Error::WouldBlock)));
    bus.port_state(&[tx.index()], &mut st);
    assert_eq!(st[0].tx_epoch, full_epoch);
    bus.run_until_idle();
    bus.port_state(&[filtered.index(), tx.index()], &mut st);
    assert!(st[0].rx_ready && filtered.rx_ready() && !st[1].tx_full);
    assert_ne!(st[1].tx_epoch, full_epoch, "frames won arbitration");
    let ids = |ep: &mut Endpoint| ep.drain().iter().map(|f| f.standard_id().unwrap()).collect::<Vec<_>>();
    assert_eq!(ids(&mut filtered), [0x080]);
    assert_eq!(ids(&mut plain), [0x080, 0x181, 0x701]);
    assert_eq!(filtered.counters().1, 1, "rejected frames are not counted as received");
    assert!(!filtered.rx_ready());
}
