//! Real-time factor of the whole emulator: the 6-axis LWA-4P-like arm of `plant::arms` with one
//! firmware node per module (threads), the virtual bus and the plant at 10 kHz, in two scenarios:
//!
//! * **idle**: powered, nothing discovered, no host traffic (the nodes are silent);
//! * **cyclic 1 kHz**: discovered, NMT operational, drives enabled (gravity off, zero torque);
//!   per 1 ms cycle the host sends SYNC and two command frames and reads the six feedback frames
//!   (plus heartbeats), advancing the emulator in 100 µs steps as the coordinator does.
//!
//! Each scenario runs with the wake-up rule (default) and in the reference mode
//! `EmulatorOptions::poll_every_substep` (every node polled every sub-step, no acceptance
//! filters: the scheme before the wake-up rule). Prints wall time, real-time factor and polls.
//!
//! Measured in one session (2026-12-13) on the shared 2-core build machine with other builds
//! running (load average 6–7, so ±50 % between runs). Before the wake-up rule (commit 056d999:
//! one boxed closure per node per sub-step, this example's idle scenario only): 1.1×, 1.1×, 1.3×.
//! After (three runs each; the reference mode is the old polling scheme with the new hand-off):
//!
//! ```text
//! idle         every sub-step (reference) : real-time factor 1.0x / 1.7x / 0.8x, 8.00 polls/sub-step
//! idle         wake-up rule               : real-time factor 54x / 52x / 60x,     0.00 polls/sub-step
//! cyclic 1 kHz every sub-step (reference) : real-time factor 1.2x / 1.8x / 2.1x, 8.00 polls/sub-step
//! cyclic 1 kHz wake-up rule               : real-time factor 4.5x / 4.6x / 5.6x, 2.75 polls/sub-step
//! ```
//!
//! (On a less loaded moment: cyclic 2.6x → 6.2x.) The 1 kHz cycle of six joints does not fit a
//! classic 1 Mbit/s bus (≈ 4.9 of 6 feedback frames per cycle get through): feedback waits in the
//! nodes' queues behind full mailboxes, which no longer wakes them. What still wakes every node
//! is each SYNC and each command frame (three frames per cycle), one thread hand-off each.
//!
//! `cargo run --release -p modrob-sim --example emulator_rtf`

use embedded_can::nb::Can;
use embedded_can::Frame;
use modrob_sim::bus::{CanFrame, Endpoint};
use modrob_sim::emulator::{Emulator, EmulatorOptions};
use modrob_sim::plant::arms::lwa4p_like;
use protocol::can::cyclic::{ClassicCommand, DriveControl, Sync};
use protocol::can::discovery::{Command, Reply};
use protocol::can::ids::{NodeId, FEEDBACK_BASE};
use protocol::can::nmt::{NmtCommand, NmtCs};
use protocol::can::Message;
use std::time::Instant;

fn send(ep: &mut Endpoint, m: Message) {
    let mut buf = [0u8; 64];
    let (id, len) = m.emit(&mut buf).expect("emits");
    let f = CanFrame::standard(id, &buf[..len], false).expect("classic frame");
    nb::block!(ep.transmit(&f)).expect("sent");
}

/// Advances in 100 µs steps until `pick` finds a message (at most 10 ms).
fn wait<T>(emu: &mut Emulator, ep: &mut Endpoint, mut pick: impl FnMut(&Message) -> Option<T>) -> Option<T> {
    for _ in 0..100 {
        emu.advance(100);
        for f in ep.drain() {
            if let Some(t) = Message::parse(f.standard_id()?, f.data()).ok().as_ref().and_then(&mut pick) {
                return Some(t);
            }
        }
    }
    None
}

/// Chain-order discovery along connector 0; returns the joint count.
fn discover(emu: &mut Emulator, ep: &mut Endpoint) -> u8 {
    let (mut address, mut first_joint) = (1u8, 0u8);
    loop {
        send(ep, Message::DiscoveryCommand(Command::Query));
        let Some(serial) = wait(emu, ep, |m| match m {
            Message::DiscoveryReply(Reply::Identify { serial, .. }) => Some(*serial),
            _ => None,
        }) else {
            return first_joint;
        };
        let a = NodeId::new(address).expect("address");
        send(ep, Message::DiscoveryCommand(Command::Assign { serial, address: a, first_joint }));
        let joints = wait(emu, ep, |m| match m {
            Message::DiscoveryReply(Reply::AddressAck { serial: s, joints, .. }) if *s == serial => Some(*joints),
            _ => None,
        })
        .expect("address ack");
        send(ep, Message::DiscoveryCommand(Command::EnableSuccessor { address: a, connector: 0 }));
        let occupied = wait(emu, ep, |m| match m {
            Message::DiscoveryReply(Reply::Successor { address: x, occupied, .. }) if *x == a => Some(*occupied),
            _ => None,
        })
        .expect("successor reply");
        address += joints.max(1);
        first_joint += joints;
        if occupied & 1 == 0 {
            return first_joint;
        }
    }
}

fn report(name: &str, reference: bool, emu: &Emulator, sim_s: f64, wall: f64, polls: u64, extra: &str) {
    let mode = if reference { "every sub-step (reference)" } else { "wake-up rule" };
    println!(
        "{name:12} {mode:27}: {} modules, {sim_s} s simulated, wall {wall:.3} s, real-time factor {:.1}x, {:.2} polls/sub-step{extra}",
        emu.modules(),
        sim_s / wall,
        polls as f64 / (sim_s * 1e4)
    );
}

fn main() {
    let asm: Vec<_> = lwa4p_like().into_iter().enumerate().map(|(k, (m, c))| (m, c, 100 + k as u32)).collect();
    let sim_s = 2.0;
    for reference in [true, false] {
        let options = EmulatorOptions { poll_every_substep: reference, ..Default::default() };
        let mut emu = Emulator::new(&asm, options).expect("valid modules");
        let p0 = emu.polls();
        let start = Instant::now();
        emu.advance((sim_s * 1e6) as u64);
        report("idle", reference, &emu, sim_s, start.elapsed().as_secs_f64(), emu.polls() - p0, "");
    }
    for reference in [true, false] {
        let mut options = EmulatorOptions { poll_every_substep: reference, ..Default::default() };
        options.plant.gravity = nalgebra::Vector3::zeros();
        options.node.cycle_us = 1000;
        let mut emu = Emulator::new(&asm, options).expect("valid modules");
        let mut ep = emu.bus().endpoint();
        let joints = discover(&mut emu, &mut ep);
        assert_eq!(joints, 6, "six joints discovered");
        send(&mut ep, Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None }));
        emu.advance(1000);
        for c in [DriveControl::Shutdown, DriveControl::EnableOperation] {
            send(&mut ep, Message::DriveControl(None, c));
            emu.advance(1000);
        }
        ep.drain();
        let p0 = emu.polls();
        let mut feedback = 0u64;
        let cycles = (sim_s * 1e3) as u32;
        let start = Instant::now();
        for c in 0..cycles {
            send(&mut ep, Message::Sync(Sync { counter: c as u8 }));
            for frame in 0..2 {
                let setpoints = protocol::heapless::Vec::from_slice(&[0i16; 4]).expect("4 set-points");
                send(&mut ep, Message::ClassicCommand(ClassicCommand { frame, setpoints }));
            }
            for _ in 0..10 {
                emu.advance(100);
                feedback += ep
                    .drain()
                    .iter()
                    .filter(|f| f.standard_id().is_some_and(|id| (FEEDBACK_BASE..FEEDBACK_BASE + 0x80).contains(&id)))
                    .count() as u64;
            }
        }
        let wall = start.elapsed().as_secs_f64();
        report(
            "cyclic 1 kHz",
            reference,
            &emu,
            sim_s,
            wall,
            emu.polls() - p0,
            &format!(", {:.2} feedback frames/cycle", feedback as f64 / cycles as f64),
        );
    }
}
