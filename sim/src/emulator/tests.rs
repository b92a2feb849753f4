//! The emulator with a test-side minimal coordinator: discovery in chain order, record upload,
//! cyclic exchange against the plant, unplugging, the command watchdog.

use super::*;
use crate::plant::arms::{box_body, joint_unit, module};
use embedded_can::nb::Can;
use embedded_can::Frame;
use protocol::can::cyclic::{ClassicCommand, DriveControl, Feedback, Sync, POSITION_LSB};
use protocol::can::discovery::{Command, Reply};
use protocol::can::nmt::{ErrorCode, NmtCommand, NmtCs};
use protocol::can::transfer::{transfer_crc, Request, Response};
use protocol::can::Message;
use protocol::{Drive, Hold, PartKinematics, StopReaction};

/// Three revolute modules with parallel vertical axes (no gravity torque about them), 0.3 m
/// apart; drives with σ_m = 5 N·m/A, 15 A: 75 N·m.
fn scara3() -> Vec<(ModuleData<f64>, usize, u32)> {
    let pk = |a: f64, n: f64| PartKinematics { a, alpha: 0.0, p: 0.0, n, delta: 0.0 };
    (0..3u32)
        .map(|k| {
            let drive =
                Drive { gear_ratio: 100.0, torque_constant: 0.05, rotor_inertia: 1.0e-5, viscous: 0.5, coulomb: 0.3 };
            let m = module(
                &format!("scara-{k}"),
                [joint_unit(
                    JointType::Revolute,
                    pk(0.0, 0.05),
                    0.0,
                    pk(0.3, 0.0),
                    box_body(1.0, [0.0, 0.0, 0.02], [0.08, 0.08, 0.05]),
                    box_body(2.0, [0.15, 0.0, 0.0], [0.3, 0.06, 0.06]),
                    drive,
                    None,
                )],
            );
            (m, 0, 1000 + 7 * k)
        })
        .collect()
}

/// `asm` with module k's (single) joint given the stop reaction `stops[k]`.
fn with_stops(
    mut asm: Vec<(ModuleData<f64>, usize, u32)>,
    stops: &[StopReaction<f64>],
) -> Vec<(ModuleData<f64>, usize, u32)> {
    for ((m, _, _), s) in asm.iter_mut().zip(stops) {
        if let Some(Unit::Joint { stop, .. }) = m.units.get_mut(0) {
            *stop = *s;
        }
    }
    asm
}

fn emulator() -> (Emulator, Vec<(ModuleData<f64>, usize, u32)>) {
    let asm = scara3();
    let emu = Emulator::new(&asm, EmulatorOptions::default()).unwrap();
    (emu, asm)
}

fn n(k: u8) -> NodeId {
    NodeId::new(k).unwrap()
}

/// The test-side coordinator: a host endpoint and everything it received, with timestamps.
struct Host<M: Medium = Ideal> {
    ep: Endpoint<M>,
    /// Received but not yet looked at by [`Host::wait`].
    pending: std::collections::VecDeque<(u64, Message)>,
}

impl<M: Medium + 'static> Host<M> {
    fn new(emu: &Emulator<M>) -> Host<M> {
        Host { ep: emu.bus().endpoint(), pending: Default::default() }
    }
    fn send(&mut self, m: Message) {
        let mut buf = [0u8; 64];
        let (id, len) = m.emit(&mut buf).unwrap();
        let f = crate::bus::CanFrame::standard(id, &buf[..len], false).unwrap();
        nb::block!(self.ep.transmit(&f)).unwrap();
    }
    fn recv(&mut self) -> Vec<(u64, Message)> {
        let mut v: Vec<(u64, Message)> = self.pending.drain(..).collect();
        v.extend(
            self.ep.drain().iter().map(|f| {
                (f.timestamp_us(), Message::parse(f.standard_id().unwrap(), f.data()).expect("parsable frame"))
            }),
        );
        v
    }
    /// Advances in 100 µs steps until `pick` returns something (at most `timeout_us`); every
    /// message received on the way goes to `log`.
    fn wait<T>(
        &mut self,
        emu: &mut Emulator<M>,
        timeout_us: u64,
        log: &mut Vec<(u64, Message)>,
        mut pick: impl FnMut(&Message) -> Option<T>,
    ) -> Option<T> {
        let end = emu.now_us() + timeout_us;
        loop {
            let mut got = self.recv().into_iter();
            while let Some((t, m)) = got.next() {
                let hit = pick(&m);
                log.push((t, m));
                if hit.is_some() {
                    self.pending.extend(got);
                    return hit;
                }
            }
            if emu.now_us() >= end {
                return None;
            }
            emu.advance(100);
        }
    }
}

/// What discovery found per module: address, serial, joints, and when its boot-up arrived.
#[derive(Debug)]
struct Found {
    address: NodeId,
    serial: u32,
    joints: u8,
}

/// Walks the discovery sequence; returns the modules in chain order and the log.
fn discover<M: Medium + 'static>(emu: &mut Emulator<M>, host: &mut Host<M>) -> (Vec<Found>, Vec<(u64, Message)>) {
    let mut log = Vec::new();
    let mut found = Vec::new();
    let (mut address, mut first_joint) = (1u8, 0u8);
    loop {
        host.send(Message::DiscoveryCommand(Command::Query));
        let Some((serial, outputs)) = host.wait(emu, 5_000, &mut log, |m| match m {
            Message::DiscoveryReply(Reply::Identify { serial, outputs, .. }) => Some((*serial, *outputs)),
            _ => None,
        }) else {
            break;
        };
        host.send(Message::DiscoveryCommand(Command::Assign { serial, address: n(address), first_joint }));
        let joints = host
            .wait(emu, 5_000, &mut log, |m| match m {
                Message::DiscoveryReply(Reply::AddressAck { serial: s, joints, .. }) if *s == serial => Some(*joints),
                _ => None,
            })
            .expect("address acknowledged");
        // The boot-up message comes with the acknowledgement (its lower identifier may win).
        let is_boot = |m: &Message| matches!(m, Message::Heartbeat(a, hb) if *a == n(address) && hb.is_boot_up());
        if !log.iter().any(|(_, m)| is_boot(m)) {
            host.wait(emu, 5_000, &mut log, |m| is_boot(m).then_some(())).expect("boot-up message");
        }
        found.push(Found { address: n(address), serial, joints });
        let mut behind = false;
        for c in 0..outputs {
            host.send(Message::DiscoveryCommand(Command::EnableSuccessor { address: n(address), connector: c }));
            let occ = host
                .wait(emu, 5_000, &mut log, |m| match m {
                    Message::DiscoveryReply(Reply::Successor { address: a, occupied, .. }) if *a == n(address) => {
                        Some(*occupied)
                    }
                    _ => None,
                })
                .expect("successor reply");
            if occ & (1 << c) != 0 {
                behind = true;
                break;
            }
        }
        address += joints.max(1);
        first_joint += joints;
        if !behind {
            break;
        }
    }
    (found, log)
}

fn boot_ups(log: &[(u64, Message)]) -> Vec<(u64, u8)> {
    log.iter()
        .filter_map(|(t, m)| match m {
            Message::Heartbeat(a, hb) if hb.is_boot_up() => Some((*t, a.get())),
            _ => None,
        })
        .collect()
}

#[test]
fn modules_boot_up_only_when_enabled_in_chain_order() {
    let (mut emu, asm) = emulator();
    let mut host = Host::new(&emu);
    // Powered but not discovered: silence (no boot-up, no heartbeat) for 300 ms.
    emu.advance(300_000);
    assert_eq!(host.recv(), []);
    assert!(emu.enabled(0) && !emu.enabled(1) && !emu.enabled(2));
    let (found, log) = discover(&mut emu, &mut host);
    let serials: Vec<u32> = found.iter().map(|f| f.serial).collect();
    assert_eq!(serials, asm.iter().map(|a| a.2).collect::<Vec<_>>(), "chain order");
    assert!(found.iter().all(|f| f.joints == 1), "valid records, one joint each: {found:?}");
    // Exactly one boot-up per module, in chain order, each after its module was enabled and
    // before its successor answered a query.
    let boots = boot_ups(&log);
    assert_eq!(boots.iter().map(|b| b.1).collect::<Vec<_>>(), [1, 2, 3]);
    let identifies: Vec<u64> = log
        .iter()
        .filter(|(_, m)| matches!(m, Message::DiscoveryReply(Reply::Identify { .. })))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(identifies.len(), 3);
    assert!(boots[0].0 < identifies[1] && boots[1].0 < identifies[2]);
    assert!(emu.enabled(1) && emu.enabled(2));
    for (k, f) in found.iter().enumerate() {
        let (a, nmt, _) = emu.node_state(k).unwrap();
        assert_eq!(a, Some(f.address));
        assert_eq!(nmt, NmtState::PreOperational);
    }
}

/// Uploads module `address`'s record over the transfer protocol.
fn upload<M: Medium + 'static>(emu: &mut Emulator<M>, host: &mut Host<M>, address: NodeId) -> (Vec<u8>, u32) {
    let mut log = Vec::new();
    host.send(Message::Request(address, Request::UploadInit { block_size: 16 }));
    let (len, bs) = host
        .wait(emu, 5_000, &mut log, |m| match m {
            Message::Response(a, Response::UploadInitAck { len, block_size }) if *a == address => {
                Some((*len, *block_size))
            }
            _ => None,
        })
        .expect("upload init ack");
    let mut out = Vec::new();
    host.send(Message::Request(address, Request::BlockAck { ack_seq: 0, block_size: bs }));
    for _ in 0..1000 {
        let mut last = 0;
        let mut end = None;
        let got = host.wait(emu, 20_000, &mut log, |m| match m {
            Message::UploadSegment(a, s) if *a == address => {
                last = s.seq;
                (s.seq == bs || s.last).then_some(())
            }
            Message::Response(a, Response::UploadEnd { crc }) if *a == address => {
                end = Some(*crc);
                Some(())
            }
            _ => None,
        });
        got.expect("segments or end");
        for (_, m) in log.drain(..) {
            if let Message::UploadSegment(a, s) = m {
                if a == address {
                    out.extend_from_slice(&s.data);
                }
            }
        }
        if let Some(crc) = end {
            out.truncate(len as usize);
            return (out, crc);
        }
        host.send(Message::Request(address, Request::BlockAck { ack_seq: last, block_size: bs }));
    }
    panic!("upload did not end");
}

#[test]
fn uploaded_records_decode_equal_to_what_was_flashed() {
    let (mut emu, asm) = emulator();
    let mut host = Host::new(&emu);
    let (found, _) = discover(&mut emu, &mut host);
    assert_eq!(found.len(), 3);
    for (k, f) in found.iter().enumerate() {
        let (bytes, crc) = upload(&mut emu, &mut host, f.address);
        assert_eq!(crc, transfer_crc(&bytes));
        assert_eq!(Some(&bytes), emu.flashed_record(k).as_ref());
        let mut expect: protocol::ModuleRecord = asm[k].0.map(&|x: f64| x as f32);
        expect.identity.serial = asm[k].2;
        assert_eq!(protocol::decode(&bytes).unwrap(), expect);
    }
}

/// Discovery, NMT start, enable operation of every module.
fn enabled_arm() -> (Emulator, Host) {
    enabled(emulator().0)
}

/// [`enabled_arm`] on the three-module emulator `emu`.
fn enabled(mut emu: Emulator) -> (Emulator, Host) {
    let mut host = Host::new(&emu);
    let (found, _) = discover(&mut emu, &mut host);
    assert_eq!(found.len(), 3);
    host.send(Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None }));
    emu.advance(1_000);
    host.send(Message::DriveControl(None, DriveControl::Shutdown));
    emu.advance(1_000);
    host.send(Message::DriveControl(None, DriveControl::EnableOperation));
    emu.advance(1_000);
    host.recv();
    for k in 0..3 {
        assert_eq!(emu.node_state(k).unwrap().2, DriveState::OperationEnabled, "module {k}");
    }
    (emu, host)
}

/// One 2 ms cycle: SYNC `c`, then the set-points (Q15 of torque_max); returns the feedback per
/// address with the plant's q at every sub-step boundary of the cycle.
fn cycle<M: Medium + 'static>(
    emu: &mut Emulator<M>,
    host: &mut Host<M>,
    c: u8,
    setpoints: [i16; 3],
) -> (Vec<(u8, Feedback)>, Vec<Vec<f64>>) {
    host.send(Message::Sync(Sync { counter: c }));
    host.send(Message::ClassicCommand(ClassicCommand {
        frame: 0,
        setpoints: protocol::heapless::Vec::from_slice(&setpoints).unwrap(),
    }));
    let mut fb = Vec::new();
    let mut qs = Vec::new();
    for _ in 0..20 {
        emu.advance(100);
        qs.push(emu.q());
        for (_, m) in host.recv() {
            if let Message::Feedback(a, f) = m {
                fb.push((a.get(), f));
            }
        }
    }
    (fb, qs)
}

#[test]
fn a_torque_command_on_joint_1_accelerates_it_and_feedback_equals_the_plant_within_resolution() {
    let (mut emu, mut host) = enabled_arm();
    let q0 = emu.q();
    let lsb = emu.encoder_resolution(0);
    let mut feedbacks = 0;
    // 2 % of torque_max (200 N·m) = 4 N·m on joint 1, nothing on the others, for 100 ms.
    for c in 0..50u8 {
        let (fb, qs) = cycle(&mut emu, &mut host, c, [655, 0, 0]);
        assert_eq!(fb.len(), 3, "one feedback per joint per cycle: {fb:?}");
        for (a, f) in fb {
            let j = (a - 1) as usize;
            assert_eq!(f.drive, DriveState::OperationEnabled);
            // The sample was taken at one sub-step boundary of this cycle.
            let err = qs.iter().map(|q| (f.position_rad() - q[j]).abs()).fold(f64::INFINITY, f64::min);
            assert!(
                err <= lsb / 2.0 + POSITION_LSB,
                "joint {j}: feedback {} vs plant, error {err:e} > {lsb:e}",
                f.position_rad()
            );
            feedbacks += 1;
        }
    }
    assert_eq!(feedbacks, 150);
    let (q, qd) = (emu.q(), emu.qd());
    assert!(qd[0] > 0.05 && q[0] - q0[0] > 1e-3, "joint 1 accelerated positively: q {q:?} qd {qd:?}");
    assert!((emu.drive_torque()[0] - 4.0).abs() < 0.01, "{:?}", emu.drive_torque());
    // The reverse command decelerates it.
    for c in 50..60u8 {
        cycle(&mut emu, &mut host, c, [-655, 0, 0]);
    }
    assert!(emu.qd()[0] < qd[0]);
}

/// [`scara3`] with elastic joints, K = 5000 N·m/rad (thesis ch. 4, the stiffness the motor-velocity
/// resolution of the motor frame is chosen for).
fn scara3_elastic() -> Vec<(ModuleData<f64>, usize, u32)> {
    let mut asm = scara3();
    for (m, _, _) in &mut asm {
        if let Some(Unit::Joint { elastic, .. }) = m.units.get_mut(0) {
            *elastic = Some(protocol::Elasticity { stiffness: 5000.0, link_damping: 0.0 });
        }
    }
    asm
}

/// Runs 40 cycles of 2 ms with 2 % of torque_max (4 N·m) on joint 1 of the elastic arm and checks
/// every joint's motor side against the plant's θ at the sub-step boundaries of its cycle:
/// within `theta_tol` (rad) in position and `theta_d_tol` (rad/s) in velocity. The motor side
/// comes in a motor-feedback frame after each feedback frame on classic CAN, in one 16-byte
/// elastic-feedback frame per joint (and no other) when the nodes send CAN FD. Returns the
/// largest |θ − q| seen in the frames, rad.
fn motor_frames_follow_the_plant(options: EmulatorOptions, theta_tol: f64, theta_d_tol: f64) -> f64 {
    use protocol::can::cyclic::MotorFeedback;
    let fd = options.node.fd;
    let (mut emu, mut host) = enabled(Emulator::new(&scara3_elastic(), options).unwrap());
    let mut max_deflection: f64 = 0.0;
    for c in 0..40u8 {
        host.send(Message::Sync(Sync { counter: c }));
        host.send(Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: protocol::heapless::Vec::from_slice(&[655, 0, 0]).unwrap(),
        }));
        let (mut fb, mut mf, mut plant) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..20 {
            emu.advance(100);
            plant.push((emu.theta(), emu.theta_d()));
            for (_, m) in host.recv() {
                match m {
                    Message::Feedback(a, f) => fb.push((a.get(), f)),
                    Message::MotorFeedback(a, f) => {
                        assert!(!fd, "cycle {c}: a motor-feedback frame on CAN FD");
                        mf.push((a.get(), f))
                    }
                    Message::ElasticFeedback(a, f) => {
                        assert!(fd, "cycle {c}: a 16-byte elastic frame on classic CAN");
                        fb.push((a.get(), f.link));
                        mf.push((a.get(), f.motor()));
                    }
                    _ => {}
                }
            }
        }
        assert_eq!(fb.len(), 3, "cycle {c}: {fb:?}");
        let mf: Vec<(u8, MotorFeedback)> = mf;
        assert_eq!(mf.iter().map(|(a, _)| *a).collect::<Vec<_>>(), [1, 2, 3], "cycle {c}: one motor frame per joint");
        for ((a, m), (_, f)) in mf.iter().zip(&fb) {
            let j = (*a - 1) as usize;
            assert_eq!((m.cycle_mod4, m.drive), (f.cycle_mod4, DriveState::OperationEnabled));
            let err = plant.iter().map(|(th, _)| (m.position_rad() - th[j]).abs()).fold(f64::INFINITY, f64::min);
            assert!(err <= theta_tol, "cycle {c} joint {j}: θ {} off the plant by {err:e}", m.position_rad());
            let err_d = plant.iter().map(|(_, thd)| (m.velocity_rad_s() - thd[j]).abs()).fold(f64::INFINITY, f64::min);
            assert!(err_d <= theta_d_tol, "cycle {c} joint {j}: θ̇ {} off the plant by {err_d:e}", m.velocity_rad_s());
            max_deflection = max_deflection.max((m.position_rad() - f.position_rad()).abs());
        }
    }
    max_deflection
}

#[test]
fn elastic_joints_put_the_motor_encoder_on_the_bus_within_one_step_of_the_plant() {
    let lsb = 2.0 * std::f64::consts::PI / 65_536.0;
    // Ideal encoders: θ within half a step (+ the wire's 2⁻²⁰ rad), θ̇ rounded to a step.
    let deflection = motor_frames_follow_the_plant(
        EmulatorOptions::default(),
        lsb / 2.0 + POSITION_LSB,
        lsb / 2.0 + protocol::can::cyclic::MOTOR_VELOCITY_LSB,
    );
    // 4 N·m on K = 5000 N·m/rad deflect joint 1 by 0.8 mrad (up to twice that while it
    // oscillates), 8 steps: the frame carries the motor side, not q again.
    assert!(deflection > 4.0 * lsb, "largest |θ − q| on the wire {deflection:e} rad");
    // As the control preset: 0.5 counts of noise, differenced and filtered velocities. θ within
    // one step + 4σ of noise (rounding after the noise: ≤ (0.5 + 4 · 0.5) steps); θ̇ within 3× the
    // largest error of the filtered difference quotient measured here (3.8e-2 rad/s: the 200 Hz
    // filter's lag on the oscillating motor side, `cargo test -p modrob-sim --lib elastic_joints_put`).
    let o = crate::presets::control(500.0, false);
    let step = 2.0 * std::f64::consts::PI / o.encoder_counts;
    let noisy = EmulatorOptions { plant: EmulatorOptions::default().plant, ..o };
    motor_frames_follow_the_plant(noisy, (0.5 + 4.0 * 0.5) * step + POSITION_LSB, 3.0 * 3.8e-2);
}

#[test]
fn on_can_fd_elastic_joints_put_both_sides_in_one_16_byte_frame_within_one_step_of_the_plant() {
    let lsb = 2.0 * std::f64::consts::PI / 65_536.0;
    let o = crate::presets::ideal(500.0, true);
    assert!(o.node.fd);
    let deflection = motor_frames_follow_the_plant(
        o,
        lsb / 2.0 + POSITION_LSB,
        lsb / 2.0 + protocol::can::cyclic::MOTOR_VELOCITY_LSB,
    );
    assert!(deflection > 4.0 * lsb, "largest |θ − q| on the wire {deflection:e} rad");
}

/// Module 0's joints bound to `emu`'s plant: torque mode, 65 536-count encoders with `noise`
/// counts and `velocity_noise` rad/s of noise, PRNG seed `seed`.
fn joints_of<M: Medium + 'static>(emu: &Emulator<M>, noise: f64, velocity_noise: f64, seed: u64) -> EmuJoints {
    EmuJoints {
        world: emu.world.clone(),
        drives: emu.specs[0].drives.clone(),
        mode: ControlMode::Torque,
        counts: 65536.0,
        noise,
        velocity_noise,
        rng: Rng(seed),
        motor_rng: Rng(seed ^ 1),
    }
}

#[test]
fn current_limit_of_the_motor_driver_saturates_the_joint_torque() {
    let (emu, _) = emulator();
    // 100 % of torque_max = 200 N·m asked, 15 A · σ_r σ_m = 15 A · 100 · 0.05 N·m/A = 75 N·m
    // possible: the node saturates
    // at the same limit the driver has.
    let mut j = joints_of(&emu, 0.0, 0.0, 1);
    j.command(0, 200.0);
    assert!((emu.drive_torque()[0] - 75.0).abs() < 1e-9);
    j.mode = ControlMode::Current;
    j.command(0, -3.0);
    assert!((emu.drive_torque()[0] + 15.0).abs() < 1e-9);
}

#[test]
fn encoder_noise_is_seeded_and_quantized() {
    let sample = |seed: u64| {
        let asm = scara3();
        let emu = Emulator::new(&asm, EmulatorOptions { encoder_noise: 2.0, seed, ..Default::default() }).unwrap();
        let mut j = joints_of(&emu, 2.0, 0.0, seed);
        (0..50).map(|_| j.sample(0).unwrap().position as f64).collect::<Vec<_>>()
    };
    let (a, b, c) = (sample(3), sample(3), sample(4));
    assert_eq!(a, b);
    assert_ne!(a, c);
    let lsb = 2.0 * std::f64::consts::PI / 65536.0;
    assert!(a.iter().all(|p| ((p / lsb) - (p / lsb).round()).abs() < 1e-3), "whole counts");
    assert!(a.iter().any(|p| *p != 0.0), "noise present");
}

/// With differenced velocities the drives report what an encoder can tell: a joint set moving
/// reads its speed after the filter has settled (within the filtered quantization), not the
/// plant's exact velocity, and velocity noise adds scatter of the given size.
#[test]
fn differenced_velocity_is_what_the_encoder_tells() {
    let asm = scara3();
    let velocity = VelocitySensing::Differenced { cutoff_hz: 200.0 };
    let read = |velocity_noise: f64| {
        let o = EmulatorOptions {
            velocity,
            velocity_noise,
            plant: PlantOptions { friction: false, ..Default::default() },
            ..Default::default()
        };
        let mut emu = Emulator::new(&asm, o).unwrap();
        let n = emu.plant_dof();
        let mut qd = vec![0.0; n];
        qd[0] = 0.5;
        emu.set_state(&vec![0.0; n], &qd);
        // The nodes boot with the brakes engaged, which would hold the joint at rest; release them
        // (the nodes stay silent without a coordinator, so nothing engages them again).
        lock(&emu.world).brake.iter_mut().for_each(|b| *b = false);
        emu.advance(20_000);
        assert!(emu.qd()[0] > 0.1, "joint 0 is moving: {:?}", emu.qd());
        let mut j = joints_of(&emu, 0.0, velocity_noise, 5);
        let truth = emu.qd()[0];
        let v: Vec<f64> = (0..200).map(|_| j.sample(0).unwrap().velocity as f64).collect();
        (truth, v)
    };
    let (truth, v) = read(0.0);
    let err = (v[0] - truth).abs();
    eprintln!("differenced velocity error {err:.3e} rad/s ({} vs {truth})", v[0]);
    // Measured 2026-12-17 (`cargo test -p modrob-sim --lib differenced_velocity_is -- --nocapture`):
    // 3.74e-2 rad/s after the 200 Hz filter (the difference quotient moves in steps of
    // lsb / 100 µs = 0.96 rad/s); the bound is 3× that. Not the plant's velocity: some error remains.
    assert!(err <= 3.0 * 3.74e-2 && err > 1e-4, "{} vs {truth}", v[0]);
    assert!(v.iter().all(|x| *x == v[0]), "no noise: one reading until the plant moves on");
    let (_, noisy) = read(0.05);
    let mean = noisy.iter().sum::<f64>() / noisy.len() as f64;
    let sd = (noisy.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / noisy.len() as f64).sqrt();
    assert!((sd - 0.05).abs() < 0.015, "velocity noise sd {sd}");
}

fn heartbeats(log: &[(u64, Message)]) -> Vec<u8> {
    let mut v: Vec<u8> = log
        .iter()
        .filter_map(|(_, m)| match m {
            Message::Heartbeat(a, hb) if !hb.is_boot_up() => Some(a.get()),
            _ => None,
        })
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

#[test]
fn an_unplugged_module_and_its_successors_stop_their_heartbeat_and_reboot_silent_when_plugged() {
    let (mut emu, _) = emulator();
    let mut host = Host::new(&emu);
    discover(&mut emu, &mut host);
    emu.advance(250_000);
    assert_eq!(heartbeats(&host.recv()), [1, 2, 3]);
    emu.unplug(1);
    assert!(!emu.is_plugged(1) && !emu.is_plugged(2) && emu.is_plugged(0));
    emu.advance(500_000);
    assert_eq!(heartbeats(&host.recv()), [1], "only module 0 is left");
    assert_eq!(emu.node_state(1), None);
    // Plugged back: fresh nodes, unaddressed and silent until discovery.
    emu.plug(2);
    emu.advance(300_000);
    assert_eq!(heartbeats(&host.recv()), [1]);
    assert!(emu.node_state(1).unwrap().0.is_none());
    // Module 0 still drives its enable-out: the new module is enabled, but unaddressed it
    // stays silent.
    assert!(emu.enabled(1));
    // A power cycle of module 0 silences address 1 too.
    emu.power_cycle(0);
    emu.advance(300_000);
    assert_eq!(heartbeats(&host.recv()), Vec::<u8>::new());
    // The flash survived: rediscovery finds all three with valid records.
    let (found, _) = discover(&mut emu, &mut host);
    assert_eq!(found.iter().map(|f| f.joints).collect::<Vec<_>>(), [1, 1, 1]);
}

#[test]
fn a_node_whose_commands_stop_quick_stops_within_its_watchdog_time_and_outputs_zero_torque() {
    let (mut emu, mut host) = enabled_arm();
    for c in 0..20u8 {
        cycle(&mut emu, &mut host, c, [655, 328, -164]);
    }
    // Q15 set-points of torque_max = 200 N·m: 655 → 3.998, 328 → 2.002, −164 → −1.001 N·m.
    let want = [655.0, 328.0, -164.0].map(|sp: f64| sp / 32768.0 * 200.0);
    for (t, w) in emu.drive_torque().iter().zip(want) {
        assert!((t - w).abs() < 0.01, "{:?} vs {want:?}", emu.drive_torque());
    }
    // The coordinator goes silent: no SYNC, no commands.
    let (_, limit_us) = emu.options.node.watchdog();
    let t0 = emu.now_us();
    let mut log = Vec::new();
    let mut tripped = None;
    while emu.now_us() < t0 + 50_000 {
        emu.advance(100);
        log.extend(host.recv());
        let states: Vec<DriveState> = (0..3).map(|k| emu.node_state(k).unwrap().2).collect();
        if tripped.is_none() && states.iter().all(|s| *s != DriveState::OperationEnabled) {
            tripped = Some(emu.now_us() - t0);
        }
        if tripped.is_some() {
            assert!(
                emu.drive_torque().iter().all(|t| *t == 0.0),
                "zero torque after the quick stop: {:?}",
                emu.drive_torque()
            );
        }
    }
    let tripped = tripped.expect("quick stop");
    // Last command at the last cycle's start, 2 ms before t0 at most.
    assert!(tripped <= limit_us + emu.options.substep_us, "tripped after {tripped} µs, watchdog {limit_us} µs");
    let timeouts = log
        .iter()
        .filter(|(_, m)| matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::COMMAND_TIMEOUT))
        .count();
    assert_eq!(timeouts, 3, "every module reports the timeout");
    assert!(emu.drive_torque().iter().all(|t| *t == 0.0));
}

#[test]
fn a_booted_node_holds_its_joint_with_the_brake_and_an_enabled_one_releases_it() {
    let (mut emu, _) = emulator();
    assert_eq!(emu.brakes(), [true, true, true], "power-up: brakes engaged");
    emu.set_state(&[0.0; 3], &[0.5, 0.0, 0.0]);
    emu.advance(20_000);
    assert!(emu.qd()[0].abs() < 1e-3, "the brake stopped joint 1: {:?}", emu.qd());
    let (emu, _) = enabled_arm();
    assert_eq!(emu.brakes(), [false, false, false]);
}

/// Plant state after discovery, enable and 30 cycles of torque commands.
fn run_once() -> (Vec<f64>, Vec<f64>, u64) {
    let (mut emu, mut host) = enabled_arm();
    for c in 0..30u8 {
        cycle(&mut emu, &mut host, c, [655, -328, 164]);
    }
    (emu.q(), emu.qd(), emu.bus().stats().frames)
}

#[test]
fn runs_with_node_threads_are_deterministic() {
    let a = run_once();
    assert_eq!(a, run_once());
    assert!(a.0.iter().all(|q| *q != 0.0));
}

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

#[test]
fn a_capture_around_the_emulator_bus_records_the_boot_ups_in_chain_order() {
    let out = SharedBuf::default();
    let medium = crate::bus::candump::Capture::new(Ideal, out.clone());
    let mut emu = Emulator::with_medium(&scara3(), EmulatorOptions::default(), medium).unwrap();
    let mut host = Host::new(&emu);
    let (found, _) = discover(&mut emu, &mut host);
    assert_eq!(found.len(), 3);
    let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
    let recs = crate::bus::candump::parse_log(&text).unwrap();
    let msgs: Vec<Message> =
        recs.iter().map(|r| Message::parse(r.frame.standard_id().unwrap(), r.frame.data()).unwrap()).collect();
    let boots: Vec<u8> = msgs
        .iter()
        .filter_map(|m| match m {
            Message::Heartbeat(a, hb) if hb.is_boot_up() => Some(a.get()),
            _ => None,
        })
        .collect();
    assert_eq!(boots, [1, 2, 3], "{text}");
    // The host's own frames are on the capture too (it records the wire).
    assert!(msgs.iter().any(|m| matches!(m, Message::DiscoveryCommand(Command::Query))));
}

/// Bit patterns of the plant state and drive torques.
fn plant_bits<M: Medium + 'static>(emu: &Emulator<M>) -> Vec<u64> {
    emu.q()
        .iter()
        .chain(emu.qd().iter())
        .chain(emu.drive_torque().iter())
        .map(|x| x.to_bits())
        .chain(emu.brakes().iter().map(|b| *b as u64))
        .collect()
}

/// (wire text, host log, plant states, polls) of [`scripted_run`].
type ScriptedRun = (String, Vec<(u64, Message)>, Vec<Vec<u64>>, u64);

/// Everything observable of one scripted run: the wire (candump text with timestamps), what the
/// host received (with timestamps), the plant state and drive torques every 500 µs, the number of
/// polls handed out. Discovery, record upload, enable, torque cycles, a silent bus (watchdog; stop
/// reactions driven by the nodes' own ticks: a braked joint decelerating, a brake-less joint
/// decelerating then servo-held until its time limit, a braked joint braking at once), fault reset
/// and re-enable, NMT stop (quick stop ending at standstill), heartbeats, unplugging and plugging;
/// encoder noise on.
fn scripted_run(poll_every_substep: bool) -> ScriptedRun {
    let out = SharedBuf::default();
    let medium = crate::bus::candump::Capture::new(Ideal, out.clone());
    let node = Config { heartbeat_ms: 40, ..Config::default() };
    let options = EmulatorOptions { node, encoder_noise: 1.5, seed: 7, poll_every_substep, ..Default::default() };
    let stops = [
        StopReaction { decelerate_ms: 20, damping: 3.0, hold: Hold::Brake },
        StopReaction { decelerate_ms: 10, damping: 3.0, hold: Hold::Servo { kp: 30.0, kd: 3.0, time_ms: 15 } },
        StopReaction::default(),
    ];
    let mut emu = Emulator::with_medium(&with_stops(scara3(), &stops), options, medium).unwrap();
    let mut host = Host::new(&emu);
    let mut plant = Vec::new();
    let mut log = Vec::new();
    let run = |emu: &mut Emulator<_>,
               host: &mut Host<_>,
               us: u64,
               plant: &mut Vec<Vec<u64>>,
               log: &mut Vec<(u64, Message)>| {
        for _ in 0..us / 500 {
            emu.advance(500);
            plant.push(plant_bits(emu));
            log.extend(host.recv());
        }
    };
    run(&mut emu, &mut host, 20_000, &mut plant, &mut log);
    let (found, l) = discover(&mut emu, &mut host);
    log.extend(l);
    assert_eq!(found.len(), 3);
    let (bytes, _) = upload(&mut emu, &mut host, found[1].address);
    assert!(!bytes.is_empty());
    host.send(Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None }));
    run(&mut emu, &mut host, 1_000, &mut plant, &mut log);
    let enable =
        |emu: &mut Emulator<_>, host: &mut Host<_>, plant: &mut Vec<Vec<u64>>, log: &mut Vec<(u64, Message)>| {
            for c in [DriveControl::FaultReset, DriveControl::Shutdown, DriveControl::EnableOperation] {
                host.send(Message::DriveControl(None, c));
                emu.advance(700);
                plant.push(plant_bits(emu));
                log.extend(host.recv());
            }
        };
    enable(&mut emu, &mut host, &mut plant, &mut log);
    for c in 0..30u8 {
        let (fb, qs) = cycle(&mut emu, &mut host, c, [600, -400, 300]);
        assert_eq!(fb.len(), 3);
        plant.extend(qs.iter().map(|q| q.iter().map(|x| x.to_bits()).collect()));
    }
    // Silent bus: watchdog, stop reactions driven by the nodes' own ticks.
    run(&mut emu, &mut host, 30_000, &mut plant, &mut log);
    let states: Vec<DriveState> = (0..3).map(|k| emu.node_state(k).unwrap().2).collect();
    assert_eq!(states, [DriveState::Fault; 3], "the watchdog tripped");
    enable(&mut emu, &mut host, &mut plant, &mut log);
    for c in 30..40u8 {
        cycle(&mut emu, &mut host, c, [-600, 400, 0]);
    }
    // A congested bus: SYNC and commands every 400 µs, more frames than fit: feedback waits in
    // the nodes' queues behind full mailboxes.
    for c in 40..100u8 {
        host.send(Message::Sync(Sync { counter: c }));
        host.send(Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: protocol::heapless::Vec::from_slice(&[100, -100, 50]).unwrap(),
        }));
        for _ in 0..4 {
            emu.advance(100);
            plant.push(plant_bits(&emu));
            log.extend(host.recv());
        }
    }
    host.send(Message::Nmt(NmtCommand { cs: NmtCs::Stop, node: None }));
    run(&mut emu, &mut host, 60_000, &mut plant, &mut log);
    host.send(Message::Nmt(NmtCommand { cs: NmtCs::EnterPreOperational, node: None }));
    run(&mut emu, &mut host, 100_000, &mut plant, &mut log);
    emu.unplug(2);
    run(&mut emu, &mut host, 100_000, &mut plant, &mut log);
    emu.plug(2);
    run(&mut emu, &mut host, 100_000, &mut plant, &mut log);
    let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
    (text, log, plant, emu.polls())
}

#[test]
fn skipping_idle_polls_changes_no_frame_and_no_plant_state() {
    let (wire_ref, log_ref, plant_ref, polls_ref) = scripted_run(true);
    let (wire, log, plant, polls) = scripted_run(false);
    assert!(wire_ref.lines().count() > 250, "a busy run: {} frames", wire_ref.lines().count());
    assert!(log_ref.iter().any(|(_, m)| matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::COMMAND_TIMEOUT)));
    // Identical frames (identifiers, data, timestamps) on the wire and at the host.
    for (i, (a, b)) in wire_ref.lines().zip(wire.lines()).enumerate() {
        assert_eq!(a, b, "wire frame {i} differs");
    }
    assert_eq!(wire_ref.lines().count(), wire.lines().count());
    assert_eq!(log_ref, log);
    // Identical plant state, bit for bit.
    assert_eq!(plant_ref.len(), plant.len());
    for (i, (a, b)) in plant_ref.iter().zip(&plant).enumerate() {
        assert_eq!(a, b, "plant state {i} differs");
    }
    assert!(polls * 3 < polls_ref, "most polls skipped: {polls} of {polls_ref}");
}

/// A 0.3 m link module (no joint).
fn link_module(serial: u32) -> (ModuleData<f64>, usize, u32) {
    use crate::plant::arms::link_unit;
    let m = module(
        "link-300",
        [link_unit(
            protocol::LinkKinematics { a: 0.3, alpha: 0.0, p: 0.0, n: 0.0, delta_in: 0.0, delta_out: 0.0 },
            box_body(0.5, [0.15, 0.0, 0.0], [0.3, 0.05, 0.05]),
        )],
    );
    (m, 0, serial)
}

#[test]
fn unplugging_takes_the_bodies_off_the_plant_and_plugging_puts_them_back_at_rest() {
    let (mut emu, _) = emulator();
    assert_eq!(emu.plant_dof(), 3);
    emu.set_state(&[0.3, -0.2, 0.1], &[0.5, 0.0, -1.0]);
    emu.unplug(2);
    assert_eq!(emu.plant_dof(), 2);
    assert_eq!((emu.q(), emu.qd()), (vec![0.3, -0.2], vec![0.5, 0.0]), "prefix state kept");
    emu.advance(10_000);
    assert_eq!(emu.q().len(), 2);
    emu.unplug(0);
    assert_eq!((emu.plant_dof(), emu.q()), (0, vec![]));
    emu.advance(1_000);
    emu.plug(1);
    assert_eq!(emu.plant_dof(), 2);
    assert_eq!(emu.q(), vec![0.0, 0.0], "joints mounted afresh start at 0");
    emu.plug(2);
    assert_eq!(emu.plant_dof(), 3);
}

#[test]
fn reassembling_the_tail_rebuilds_the_plant_keeps_the_prefix_and_the_new_modules_are_discovered_after_plugging() {
    let (mut emu, asm) = emulator();
    let mut host = Host::new(&emu);
    discover(&mut emu, &mut host);
    emu.set_state(&[0.3, -0.2, 0.1], &[0.0, 0.4, 0.0]);
    // Module 1 (a joint) is replaced by a link; module 2 goes back on behind it.
    emu.reassemble(1, &[link_module(4242), asm[2].clone()]).unwrap();
    assert_eq!(emu.modules(), 3);
    assert!(emu.is_plugged(0) && !emu.is_plugged(1) && !emu.is_plugged(2), "new modules wait to be plugged");
    assert_eq!((emu.plant_dof(), emu.q(), emu.qd()), (1, vec![0.3], vec![0.0]));
    assert_eq!(emu.brakes().len(), 2);
    emu.plug(2);
    assert_eq!((emu.plant_dof(), emu.q()), (2, vec![0.3, 0.0]));
    assert_eq!(emu.serial(1), 4242);
    // Forget the old addresses (module 0 is still addressed) and walk the new chain.
    for _ in 0..2 {
        host.send(Message::DiscoveryCommand(Command::Reset));
        emu.advance(2_000);
    }
    host.recv();
    let (found, _) = discover(&mut emu, &mut host);
    assert_eq!(found.iter().map(|f| (f.serial, f.joints)).collect::<Vec<_>>(), [(1000, 1), (4242, 0), (1014, 1)]);
    // The new chain's joints are driven: module 2's drive is plant joint 1.
    assert_eq!(emu.encoder_resolution(1), 2.0 * std::f64::consts::PI / 65_536.0);
    // Bad tails change nothing.
    assert!(matches!(emu.reassemble(5, &[]), Err(EmulatorError::Module(5))));
    assert!(matches!(emu.reassemble(0, &[link_module(1)]), Err(EmulatorError::Plant(_))));
    assert_eq!((emu.modules(), emu.plant_dof()), (3, 2));
}

#[test]
fn reassembly_is_deterministic() {
    let run = || {
        let (mut emu, asm) = emulator();
        emu.set_state(&[0.3, -0.2, 0.1], &[0.0, 0.4, 0.2]);
        emu.advance(5_000);
        emu.reassemble(1, &[link_module(4242), asm[2].clone()]).unwrap();
        emu.advance(5_000);
        emu.plug(2);
        emu.advance(20_000);
        emu.unplug(2);
        emu.advance(5_000);
        (
            emu.q().iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            emu.qd().iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        )
    };
    assert_eq!(run(), run());
}

/// One revolute module whose axis is horizontal: a 2 kg link 0.15 m out, ≈ 2.9 N·m of gravity
/// torque at q = 0; no brake, servo hold kp = 200 N·m/rad, kd = 5 N·m·s/rad for 300 ms after a
/// 20 ms deceleration.
fn brake_less_pendulum() -> Vec<(ModuleData<f64>, usize, u32)> {
    let drive = Drive { gear_ratio: 100.0, torque_constant: 0.05, rotor_inertia: 1.0e-5, viscous: 0.5, coulomb: 0.3 };
    let m = module(
        "pendulum",
        [joint_unit(
            JointType::Revolute,
            PartKinematics { a: 0.0, alpha: std::f64::consts::FRAC_PI_2, p: 0.0, n: 0.05, delta: 0.0 },
            0.0,
            PartKinematics { a: 0.3, alpha: 0.0, p: 0.0, n: 0.0, delta: 0.0 },
            box_body(0.5, [0.0, 0.0, 0.02], [0.08, 0.08, 0.05]),
            box_body(2.0, [-0.15, 0.0, 0.0], [0.3, 0.06, 0.06]),
            drive,
            None,
        )],
    );
    let stop = StopReaction { decelerate_ms: 20, damping: 2.0, hold: Hold::Servo { kp: 200.0, kd: 5.0, time_ms: 300 } };
    with_stops(vec![(m, 0, 2024)], &[stop])
}

#[test]
fn a_brake_less_joint_is_held_by_its_drive_after_the_coordinator_goes_silent_then_released_after_t() {
    let mut emu = Emulator::new(&brake_less_pendulum(), EmulatorOptions::default()).unwrap();
    let mut host = Host::new(&emu);
    let (found, _) = discover(&mut emu, &mut host);
    assert_eq!(found.len(), 1);
    for m in [
        Message::Nmt(NmtCommand { cs: NmtCs::Start, node: None }),
        Message::DriveControl(None, DriveControl::Shutdown),
        Message::DriveControl(None, DriveControl::EnableOperation),
    ] {
        host.send(m);
        emu.advance(1_000);
    }
    assert_eq!(emu.node_state(0).unwrap().2, DriveState::OperationEnabled);
    assert_eq!(emu.brakes(), [false], "enabled: brake released");
    // The coordinator holds the joint at q = 0 with a PD (torque_max 200 N·m ↔ Q15).
    for c in 0..250u32 {
        let (q, qd) = (emu.q()[0], emu.qd()[0]);
        let tau = 60.0 * (0.0 - q) - 4.0 * qd;
        host.send(Message::Sync(Sync { counter: c as u8 }));
        host.send(Message::ClassicCommand(ClassicCommand {
            frame: 0,
            setpoints: protocol::heapless::Vec::from_slice(&[(tau / 200.0 * 32768.0).round() as i16]).unwrap(),
        }));
        emu.advance(2_000);
    }
    let q_run = emu.q()[0];
    let tau_run = emu.drive_torque()[0];
    assert!(q_run.abs() < 0.1 && tau_run.abs() > 2.0, "held under gravity by the coordinator: q {q_run}, τ {tau_run}");
    host.recv();
    // Silent coordinator: watchdog, deceleration, then the servo hold; the plant has no brake for
    // this joint, only the drive keeps it up.
    let t0 = emu.now_us();
    let mut worst = 0.0f64;
    while emu.now_us() < t0 + 250_000 {
        emu.advance(500);
        worst = worst.max((emu.q()[0] - q_run).abs());
        assert_eq!(emu.brakes(), [false]);
    }
    assert_eq!(emu.node_state(0).unwrap().2, DriveState::Fault);
    assert!(worst < 0.03, "the joint sagged {worst} rad during the hold");
    assert!(emu.drive_torque()[0].abs() > 2.0, "the drive holds against gravity: {:?}", emu.drive_torque());
    let log = host.recv();
    assert!(log.iter().any(|(_, m)| matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::COMMAND_TIMEOUT)));
    assert!(!log.iter().any(|(_, m)| matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::HOLD_EXPIRED)));
    // After T (300 ms from the end of the deceleration) zero torque and an emergency — and the
    // joint, without a brake, falls.
    emu.advance(150_000);
    let log = host.recv();
    assert!(log.iter().any(|(_, m)| matches!(m, Message::Emergency(_, e) if e.code == ErrorCode::HOLD_EXPIRED)));
    assert_eq!(emu.drive_torque(), [0.0]);
    assert_eq!(emu.brakes(), [false], "the brake line does nothing on a joint without a brake");
    emu.advance(300_000);
    assert!((emu.q()[0] - q_run).abs() > 0.3, "released, the joint falls: q {}", emu.q()[0]);
}

#[test]
fn injected_joint_faults_strike_at_their_instant_and_the_module_latches_its_drive_fault_naming_the_cause() {
    for (fault, code) in [
        (JointFault::Sensor, ErrorCode::ENCODER),
        (JointFault::OverTemperature, ErrorCode::TEMPERATURE),
        (JointFault::OverCurrent, ErrorCode::OVERCURRENT),
    ] {
        let (mut emu, mut host) = enabled_arm();
        assert!(matches!(emu.inject_joint_fault(1, 1, fault, 0), Err(EmulatorError::Joint { module: 1, joint: 1 })));
        assert!(matches!(emu.inject_joint_fault(3, 0, fault, 0), Err(EmulatorError::Module(3))));
        let at = emu.now_us() + 10_000;
        emu.inject_joint_fault(1, 0, fault, at).unwrap();
        let mut log = Vec::new();
        let mut c = 0u8;
        // Before its instant: nothing happens.
        while emu.now_us() + 2_000 <= at {
            let (fb, _) = cycle(&mut emu, &mut host, c, [655, 328, -164]);
            assert_eq!(fb.len(), 3, "{fault:?}");
            assert!(fb.iter().all(|(_, f)| f.drive == DriveState::OperationEnabled), "{fault:?}: {fb:?}");
            c = c.wrapping_add(1);
        }
        // From it on: the next SYNC latches module 1's fault, with an emergency naming the cause
        // and joint 0 of the module; the other modules stay enabled (the coordinator stops them).
        for _ in 0..3 {
            host.send(Message::Sync(Sync { counter: c }));
            host.send(Message::ClassicCommand(ClassicCommand {
                frame: 0,
                setpoints: protocol::heapless::Vec::from_slice(&[655, 328, -164]).unwrap(),
            }));
            emu.advance(2_000);
            log.extend(host.recv());
            c = c.wrapping_add(1);
        }
        assert_eq!(emu.node_state(1).unwrap().2, DriveState::Fault, "{fault:?}");
        assert_eq!(emu.node_state(0).unwrap().2, DriveState::OperationEnabled, "{fault:?}");
        assert_eq!(emu.drive_torque()[1], 0.0, "{fault:?}: torque off");
        let ems: Vec<(u8, ErrorCode, u32)> = log
            .iter()
            .filter_map(|(_, m)| match m {
                Message::Emergency(a, e) => Some((a.get(), e.code, e.info)),
                _ => None,
            })
            .collect();
        assert_eq!(ems, [(2, code, 0)], "{fault:?}: one emergency from module 1 (address 2)");
        // Repaired: a fault reset brings it back to switch-on disabled for good.
        emu.clear_joint_faults(1);
        host.send(Message::DriveControl(Some(n(2)), DriveControl::FaultReset));
        for _ in 0..3 {
            cycle(&mut emu, &mut host, c, [0, 0, 0]);
            c = c.wrapping_add(1);
        }
        assert_eq!(emu.node_state(1).unwrap().2, DriveState::SwitchOnDisabled, "{fault:?}");
    }
}
