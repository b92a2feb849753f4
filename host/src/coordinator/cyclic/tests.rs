//! Tests of the cyclic exchange: the deadline arithmetic, and the exchange with an emulated chain.

mod deadline {
    use super::super::*;

    #[test]
    fn the_deadline_leaves_the_command_frames_and_the_reserve_before_the_next_sync() {
        let fd = |joints| CyclicOptions::for_rate(1000.0, true).with_deadline_for(joints).deadline_us;
        // FD 6 joints: a 12-byte command frame, 34 nominal + 153 data bits = 64.6 µs → 65.
        assert_eq!(fd(6), 1000 - 65 - 200);
        let cmd7 = protocol::can::timing::command_time_us(
            7,
            protocol::can::timing::Bus::Fd { nominal: 1_000_000, data: 5_000_000 },
        )
        .unwrap();
        assert_eq!(fd(7), 1000 - cmd7.ceil() as u64 - 200);
        assert!(fd(7) < fd(6));
        // Classic CAN: two 8-byte command frames (270 µs) would put it before 60 %: 60 % it is.
        assert_eq!(CyclicOptions::for_rate(1000.0, false).with_deadline_for(6).deadline_us, 600);
        // 500 Hz: a fifth of the period is the reserve.
        assert_eq!(CyclicOptions::for_rate(500.0, true).with_deadline_for(6).deadline_us, 2000 - 65 - 400);
        // Out of range: unchanged.
        assert_eq!(CyclicOptions::for_rate(1000.0, true).with_deadline_for(10_000).deadline_us, 600);
    }
}

mod exchange {
    use super::super::*;
    use crate::coordinator::bus::emulate;
    use crate::coordinator::discovery::{discover, Options};
    use crate::coordinator::link::Link;
    use crate::model::catalog::load_assembly;
    use protocol::can::ids::{classify, IdKind};

    /// A bus that loses every frame carrying a motor side (the classic motor-feedback frame, the
    /// CAN FD 16-byte elastic feedback) while `drop_motor` is set, and counts the frames it
    /// receives: feedback, motor feedback, elastic feedback.
    struct DropMotor<B> {
        inner: B,
        drop_motor: bool,
        received: [u64; 3],
    }

    impl<B: CanBus> CanBus for DropMotor<B> {
        fn in_process_emulator(&self) -> bool {
            self.inner.in_process_emulator()
        }
        fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
            self.inner.send(frame)
        }
        fn recv(&mut self) -> Result<Option<Frame>, BusError> {
            loop {
                let Some(f) = self.inner.recv()? else { return Ok(None) };
                let k = match classify(f.id) {
                    Some(IdKind::Feedback(_)) => 0,
                    Some(IdKind::MotorFeedback(_)) => 1,
                    Some(IdKind::ElasticFeedback(_)) => 2,
                    _ => return Ok(Some(f)),
                };
                self.received[k] += 1;
                if !(self.drop_motor && k > 0) {
                    return Ok(Some(f));
                }
            }
        }
        fn wait_us(&mut self, dt_us: u64) {
            self.inner.wait_us(dt_us)
        }
        fn now_us(&self) -> u64 {
            self.inner.now_us()
        }
    }

    /// `catalog`'s assembly on the ideal emulator at 500 Hz (CAN FD if `fd`, else classic),
    /// discovered, drives enabled with zero torque.
    fn enabled(catalog: &str, fd: bool) -> (Link<DropMotor<crate::coordinator::bus::EmuBus>>, Cyclic) {
        let m = load_assembly(catalog, None).unwrap().modules;
        let inner = emulate(&m, sim::presets::ideal(500.0, fd)).unwrap();
        let bus = DropMotor { inner, drop_motor: false, received: [0; 3] };
        let mut link = Link::new(bus, 100);
        let d = discover(&mut link, &Options::default()).unwrap();
        let tm: Vec<f64> = d.synthesis.model.links.iter().map(|l| l.limits.torque_max).collect();
        let mut c = Cyclic::new(&d, &tm, CyclicOptions::for_rate(500.0, fd)).unwrap();
        c.enable(link.bus_mut(), 500_000, |_, _, tau| tau.fill(0.0)).unwrap();
        (link, c)
    }

    /// One cycle with zero torque; whether its feedback was complete.
    fn cycle(link: &mut Link<DropMotor<crate::coordinator::bus::EmuBus>>, c: &mut Cyclic) -> bool {
        c.sync(link.bus_mut()).unwrap();
        let complete = c.collect(link.bus_mut()).unwrap();
        c.command(link.bus_mut(), &[0.0; 2]).unwrap();
        c.wait_next(link.bus_mut()).unwrap();
        complete
    }

    /// The elastic arm's readings carry each joint's motor side as the emulated plant has it (the
    /// arm falls under gravity with zero torque, so θ lags q), and a rigid arm's θ, θ̇ are its q, q̇.
    #[test]
    fn readings_carry_the_motor_side_of_elastic_joints_and_q_for_rigid_ones() {
        for fd in [true, false] {
            readings_carry_the_motor_side_of_elastic_joints(fd);
        }
        let (mut link, mut c) = enabled("planar2", true);
        assert_eq!(c.elastic(), [false, false]);
        for _ in 0..5 {
            assert!(cycle(&mut link, &mut c));
            let r = c.readings();
            assert_eq!((r.theta, r.theta_d), (r.q, r.qd));
        }
    }

    /// On CAN FD (`fd`) the motor side comes in each elastic joint's one 16-byte frame, on classic
    /// CAN in a motor-feedback frame after its feedback: the readings are the same either way.
    fn readings_carry_the_motor_side_of_elastic_joints(fd: bool) {
        let (mut link, mut c) = enabled("planar2-elastic", fd);
        assert_eq!(c.elastic(), [true, true]);
        let lsb = 2.0 * std::f64::consts::PI / 65_536.0;
        let mut deflection: f64 = 0.0;
        let before = link.bus().received;
        for k in 0..25 {
            c.sync(link.bus_mut()).unwrap();
            assert!(c.collect(link.bus_mut()).unwrap(), "cycle {k}: feedback and motor feedback complete");
            let (theta, theta_d) = (link.bus().inner.emulator().theta(), link.bus().inner.emulator().theta_d());
            let r = c.readings();
            assert_eq!((r.q, r.qd, r.elastic), (c.q(), c.qd(), c.elastic()));
            for j in 0..2 {
                // Sampled at the SYNC, read after the frames arrived: the plant moved on meanwhile.
                let tol = lsb / 2.0 + POSITION_LSB + theta_d[j].abs() * 2e-3;
                assert!((r.theta[j] - theta[j]).abs() <= tol, "cycle {k} joint {j}: {} vs {}", r.theta[j], theta[j]);
                deflection = deflection.max((r.theta[j] - r.q[j]).abs());
            }
            c.command(link.bus_mut(), &[0.0; 2]).unwrap();
            c.wait_next(link.bus_mut()).unwrap();
        }
        assert!(deflection > 2.0 * lsb, "fd {fd}: θ − q on the wire {deflection:e} rad");
        assert_eq!((c.stats().feedback_lost, c.stats().motor_feedback_lost), (0, 0), "fd {fd}");
        // Per cycle and joint: one 16-byte frame on FD; a feedback and a motor frame on classic.
        let r = link.bus().received;
        let got = [r[0] - before[0], r[1] - before[1], r[2] - before[2]];
        assert_eq!(got, if fd { [0, 0, 50] } else { [50, 50, 0] }, "fd {fd}");
    }

    /// A missing motor frame is handled like a missing feedback frame: the cycle is a deadline
    /// miss, the frame counts as lost (and as a lost motor frame), θ is extrapolated by θ̇·T; the
    /// next complete cycle reads the motor side again. On CAN FD the lost frame is the joint's one
    /// 16-byte frame: one lost frame per joint (a lost motor side too), q extrapolated as well.
    #[test]
    fn a_missing_motor_frame_is_a_lost_feedback_frame_and_theta_is_extrapolated() {
        for fd in [false, true] {
            a_missing_motor_frame_is_a_lost_feedback_frame(fd);
        }
    }

    fn a_missing_motor_frame_is_a_lost_feedback_frame(fd: bool) {
        let (mut link, mut c) = enabled("planar2-elastic", fd);
        assert!(cycle(&mut link, &mut c));
        let before = c.stats();
        link.bus_mut().drop_motor = true;
        let (theta, theta_d) = (c.theta().to_vec(), c.theta_d().to_vec());
        let (q, qd) = (c.q().to_vec(), c.qd().to_vec());
        c.sync(link.bus_mut()).unwrap();
        assert!(!c.collect(link.bus_mut()).unwrap(), "fd {fd}: incomplete without the motor frames");
        let s = c.stats();
        assert_eq!(s.deadline_misses - before.deadline_misses, 1);
        assert_eq!(s.motor_feedback_lost - before.motor_feedback_lost, 2, "fd {fd}");
        // Classic: the link feedback arrived, the motor frames did not. FD: one frame per joint.
        assert_eq!(s.feedback_lost - before.feedback_lost, 2, "fd {fd}");
        let dt = c.dt();
        for j in 0..2 {
            assert!((c.theta()[j] - (theta[j] + theta_d[j] * dt)).abs() < 1e-12, "joint {j} extrapolated");
            assert_eq!(c.theta_d()[j], theta_d[j]);
            if fd {
                assert!((c.q()[j] - (q[j] + qd[j] * dt)).abs() < 1e-12, "joint {j}: q extrapolated on FD");
            } else {
                assert_ne!(c.q()[j], q[j] + qd[j] * dt, "joint {j}: q measured on classic CAN");
            }
        }
        c.command(link.bus_mut(), &[0.0; 2]).unwrap();
        c.wait_next(link.bus_mut()).unwrap();
        link.bus_mut().drop_motor = false;
        assert!(cycle(&mut link, &mut c), "complete again");
        assert_eq!(c.stats().motor_feedback_lost, s.motor_feedback_lost);
        let theta = link.bus().inner.emulator().theta();
        assert!((c.theta()[0] - theta[0]).abs() < 1e-3);
    }

    #[test]
    fn wrap24_is_the_shortest_step_modulo_2_24() {
        assert_eq!(wrap24(5, 3), 2);
        assert_eq!(wrap24(-(1 << 23), (1 << 23) - 1), 1, "across the wrap upwards");
        assert_eq!(wrap24((1 << 23) - 1, -(1 << 23)), -1, "and downwards");
        assert_eq!(wrap24(0, 0), 0);
    }

    /// Feedback that always misses a (too short) deadline still shows the modules alive: deadline
    /// misses and late frames are counted, no module is declared lost. With the deadline back at
    /// 60 % of the period every cycle is complete.
    #[test]
    fn late_feedback_is_a_deadline_miss_not_a_lost_module() {
        let m = load_assembly("kit/I", None).unwrap().modules;
        let mut link = Link::new(emulate(&m, sim::presets::control(1000.0, true)).unwrap(), 100);
        let d = discover(&mut link, &Options::default()).unwrap();
        let tm: Vec<f64> = d.synthesis.model.links.iter().map(|l| l.limits.torque_max).collect();
        for (deadline_us, expect_complete) in [(40, false), (600, true)] {
            let opt = CyclicOptions { deadline_us, ..CyclicOptions::for_rate(1000.0, true) };
            let mut c = Cyclic::new(&d, &tm, opt).unwrap();
            c.nmt(link.bus_mut(), NmtCs::Start).unwrap();
            let mut complete = 0;
            for _ in 0..50 {
                c.sync(link.bus_mut()).unwrap();
                complete += c.collect(link.bus_mut()).unwrap() as u32;
                c.wait_next(link.bus_mut()).unwrap();
            }
            let mut lost = 0;
            while let Some(e) = c.next_event() {
                lost += matches!(e, Event::Lost { .. }) as u32;
            }
            let s = c.stats();
            assert_eq!(lost, 0, "deadline {deadline_us} µs: {s:?}");
            if expect_complete {
                assert_eq!((complete, s.deadline_misses), (50, 0), "{s:?}");
            } else {
                assert_eq!((complete, s.deadline_misses), (0, 50), "{s:?}");
                assert!(s.feedback_late >= 40, "{s:?}");
            }
        }
    }
}
