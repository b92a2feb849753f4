//! Property tests over every decoder: arbitrary identifiers and bytes never panic, anything that
//! decodes re-encodes to the very same frame, and every message value survives encode → decode.

use super::cyclic::*;
use super::discovery;
use super::ids::{self, NodeId, MAX_NODES};
use super::nmt::*;
use super::transfer::*;
use super::*;
use proptest::prelude::*;
use std::vec;
use std::vec::Vec as StdVec;

/// Cases per property: `MODROB_FUZZ_CASES` or 20 000.
fn fuzz_cases() -> u32 {
    std::env::var("MODROB_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000)
}

fn plan_ids() -> StdVec<u16> {
    (0u16..0x800).filter(|&id| ids::classify(id).is_some()).collect()
}

fn node() -> impl Strategy<Value = NodeId> {
    (1u8..=MAX_NODES as u8).prop_map(|n| NodeId::new(n).unwrap())
}

fn drive() -> impl Strategy<Value = DriveState> {
    prop_oneof![
        Just(DriveState::SwitchOnDisabled),
        Just(DriveState::ReadyToSwitchOn),
        Just(DriveState::OperationEnabled),
        Just(DriveState::QuickStopActive),
        Just(DriveState::Fault),
    ]
}

fn feedback() -> impl Strategy<Value = Feedback> {
    (drive(), any::<bool>(), 0u8..4, 0u8..4, -(1i32 << 23)..(1i32 << 23), any::<i16>(), any::<i16>()).prop_map(
        |(drive, warning, k, cycle_mod4, position, velocity, aux)| Feedback {
            drive,
            warning,
            aux_kind: [AuxKind::None, AuxKind::Torque, AuxKind::Deflection, AuxKind::Current][k as usize],
            cycle_mod4,
            position,
            velocity,
            aux,
        },
    )
}

fn motor_feedback() -> impl Strategy<Value = MotorFeedback> {
    (drive(), any::<bool>(), 0u8..4, -(1i32 << 23)..(1i32 << 23), any::<i16>()).prop_map(
        |(drive, warning, cycle_mod4, position, velocity)| MotorFeedback {
            drive,
            warning,
            cycle_mod4,
            position,
            velocity,
        },
    )
}

fn elastic_feedback() -> impl Strategy<Value = ElasticFeedback> {
    (feedback(), -(1i32 << 23)..(1i32 << 23), any::<i16>())
        .prop_map(|(link, motor_position, motor_velocity)| ElasticFeedback { link, motor_position, motor_velocity })
}

fn bs() -> impl Strategy<Value = u8> {
    1u8..=MAX_BLOCK_SIZE
}

fn request() -> impl Strategy<Value = Request> {
    prop_oneof![
        bs().prop_map(|block_size| Request::UploadInit { block_size }),
        (any::<u16>(), bs()).prop_map(|(len, block_size)| Request::DownloadInit { len, block_size }),
        (0u8..=MAX_BLOCK_SIZE, bs()).prop_map(|(ack_seq, block_size)| Request::BlockAck { ack_seq, block_size }),
        any::<u32>().prop_map(|crc| Request::DownloadEnd { crc }),
        (0u8..3, any::<[u8; 6]>()).prop_map(|(part, mut data)| {
            if part == 2 {
                data[4..].fill(0);
            }
            Request::ServiceUnlock { part, data }
        }),
        Just(Request::ServiceChallenge { op: crate::auth::AuthOp::RecordWrite }),
        any::<u32>().prop_map(|crc| Request::ServiceCommit { crc }),
        Just(Request::ServiceLock),
        any::<u32>().prop_map(|c| Request::Abort { code: AbortCode(c) }),
    ]
}

fn response() -> impl Strategy<Value = Response> {
    prop_oneof![
        (any::<u16>(), bs()).prop_map(|(len, block_size)| Response::UploadInitAck { len, block_size }),
        bs().prop_map(|block_size| Response::DownloadInitAck { block_size }),
        (0u8..=MAX_BLOCK_SIZE, bs()).prop_map(|(ack_seq, block_size)| Response::BlockAck { ack_seq, block_size }),
        any::<u32>().prop_map(|crc| Response::UploadEnd { crc }),
        any::<u32>().prop_map(|crc| Response::DownloadEndAck { crc }),
        (0usize..3, any::<u16>(), any::<u32>()).prop_map(|(o, revision, crc)| Response::ServiceAck {
            op: [ServiceOp::Unlock, ServiceOp::Commit, ServiceOp::Lock][o],
            revision,
            crc
        }),
        (0u8..3, any::<[u8; 6]>()).prop_map(|(part, mut data)| {
            if part == 2 {
                data[4..].fill(0);
            }
            Response::Challenge { part, data }
        }),
        any::<u32>().prop_map(|c| Response::Abort { code: AbortCode(c) }),
    ]
}

fn segment() -> impl Strategy<Value = Segment> {
    (1u8..=MAX_BLOCK_SIZE, any::<bool>(), proptest::collection::vec(any::<u8>(), 1..=7)).prop_map(
        |(seq, last, mut d)| {
            // A short last segment goes on the wire zero-padded to 8 bytes and parses back as 7
            // data bytes (the receiver cuts it to the record length): generate it padded.
            d.resize(7, 0);
            Segment { seq, last, data: heapless::Vec::from_slice(&d).unwrap() }
        },
    )
}

fn nmt_cs() -> impl Strategy<Value = NmtCs> {
    prop_oneof![
        Just(NmtCs::Start),
        Just(NmtCs::Stop),
        Just(NmtCs::EnterPreOperational),
        Just(NmtCs::ResetNode),
        Just(NmtCs::ResetCommunication),
    ]
}

fn drive_control() -> impl Strategy<Value = DriveControl> {
    prop_oneof![
        Just(DriveControl::DisableVoltage),
        Just(DriveControl::Shutdown),
        Just(DriveControl::EnableOperation),
        Just(DriveControl::DisableOperation),
        Just(DriveControl::QuickStop),
        Just(DriveControl::FaultReset),
    ]
}

fn nmt_state() -> impl Strategy<Value = NmtState> {
    prop_oneof![
        Just(NmtState::BootUp),
        Just(NmtState::Stopped),
        Just(NmtState::Operational),
        Just(NmtState::PreOperational)
    ]
}

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (nmt_cs(), proptest::option::of(node())).prop_map(|(cs, node)| Message::Nmt(NmtCommand { cs, node })),
        any::<u8>().prop_map(|counter| Message::Sync(Sync { counter })),
        (node(), any::<u16>(), any::<u8>(), drive(), any::<u32>()).prop_map(|(n, c, register, drive, info)| {
            Message::Emergency(n, Emergency { code: ErrorCode(c), register, drive, info })
        }),
        // Classic command frames are always 8 bytes: only full ones round-trip as they are (a
        // shorter one parses back padded with SETPOINT_NONE, see cyclic's tests).
        (0u8..8, proptest::collection::vec(any::<i16>(), 4)).prop_map(|(frame, sp)| {
            Message::ClassicCommand(ClassicCommand { frame, setpoints: heapless::Vec::from_slice(&sp).unwrap() })
        }),
        // FD set-point counts that fill their DLC exactly round-trip as they are.
        prop::sample::select(&[1usize, 2, 3, 4, 6, 8, 10, 12, 16, 24, 32][..])
            .prop_flat_map(|n| proptest::collection::vec(any::<i16>(), n))
            .prop_map(|sp| Message::FdCommand(FdCommand { setpoints: heapless::Vec::from_slice(&sp).unwrap() })),
        (node(), feedback()).prop_map(|(n, f)| Message::Feedback(n, f)),
        (node(), motor_feedback()).prop_map(|(n, f)| Message::MotorFeedback(n, f)),
        (node(), elastic_feedback()).prop_map(|(n, f)| Message::ElasticFeedback(n, f)),
        (proptest::option::of(node()), drive_control()).prop_map(|(n, c)| Message::DriveControl(n, c)),
        (node(), segment()).prop_map(|(n, s)| Message::UploadSegment(n, s)),
        (node(), segment()).prop_map(|(n, s)| Message::DownloadSegment(n, s)),
        (node(), response()).prop_map(|(n, r)| Message::Response(n, r)),
        (node(), request()).prop_map(|(n, r)| Message::Request(n, r)),
        (node(), nmt_state(), any::<bool>(), any::<bool>(), drive()).prop_map(
            |(n, state, service_mode, record_valid, drive)| {
                Message::Heartbeat(n, Heartbeat { state, service_mode, record_valid, drive })
            }
        ),
        prop_oneof![
            (any::<u32>(), any::<u16>(), any::<u8>())
                .prop_map(|(serial, type_id, outputs)| discovery::Reply::Identify { serial, type_id, outputs }),
            (any::<u32>(), node(), 0..=crate::MAX_UNITS as u8)
                .prop_map(|(serial, address, joints)| discovery::Reply::AddressAck { serial, address, joints }),
            (node(), any::<u8>(), any::<u8>()).prop_map(|(address, enabled, occupied)| discovery::Reply::Successor {
                address,
                enabled,
                occupied
            }),
        ]
        .prop_map(Message::DiscoveryReply),
        prop_oneof![
            Just(discovery::Command::Query),
            Just(discovery::Command::Reset),
            (any::<u32>(), node(), any::<u8>()).prop_map(|(serial, address, first_joint)| discovery::Command::Assign {
                serial,
                address,
                first_joint
            }),
            (node(), any::<u8>())
                .prop_map(|(address, connector)| discovery::Command::EnableSuccessor { address, connector }),
        ]
        .prop_map(Message::DiscoveryCommand),
    ]
}

fn id_strategy() -> impl Strategy<Value = u16> {
    prop_oneof![any::<u16>(), prop::sample::select(plan_ids())]
}

proptest! {
    // `MODROB_FUZZ_CASES=1000000 cargo test -p modrob-protocol proptests` for a long fuzz run.
    #![proptest_config(ProptestConfig { cases: fuzz_cases(), ..ProptestConfig::default() })]

    #[test]
    fn every_decoder_is_total_and_canonical_on_arbitrary_frames(
        id in id_strategy(),
        data in proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD),
    ) {
        if let Ok(m) = Message::parse(id, &data) {
            // Whatever decodes must re-encode to the same identifier and bytes: no field is
            // silently dropped and reserved bits are enforced.
            let mut buf = [0u8; MAX_PAYLOAD];
            let (eid, len) = m.emit(&mut buf).unwrap();
            prop_assert_eq!(eid, id);
            prop_assert_eq!(&buf[..len], &data[..]);
        }
    }

    #[test]
    fn mutated_valid_frames_decode_canonically_or_fail(
        m in message(), pos in 0usize..MAX_PAYLOAD, val in any::<u8>(), cut in 0usize..3, id_flip in 0u16..16,
    ) {
        // Near-valid inputs reach deep into the decoders: one byte changed, maybe truncated, maybe
        // sent on a neighbouring identifier.
        let mut buf = [0u8; MAX_PAYLOAD];
        let (id, len) = m.emit(&mut buf).unwrap();
        buf[pos % len.max(1)] = val;
        let len = len.saturating_sub(cut);
        let id = if id_flip < 12 { id } else { id ^ (1 << (id_flip - 12)) };
        if let Ok(back) = Message::parse(id, &buf[..len]) {
            let mut out = [0u8; MAX_PAYLOAD];
            let (eid, elen) = back.emit(&mut out).unwrap();
            prop_assert_eq!(eid, id);
            prop_assert_eq!(&out[..elen], &buf[..len]);
        }
    }

    #[test]
    fn every_frame_has_its_dbc_length_and_a_defined_multiplexer_value(
        m in prop_oneof![
            message(),
            // Every set-point count, not only those that fill a frame.
            (0u8..8, proptest::collection::vec(any::<i16>(), 1..=4)).prop_map(|(frame, sp)| {
                Message::ClassicCommand(ClassicCommand { frame, setpoints: heapless::Vec::from_slice(&sp).unwrap() })
            }),
            proptest::collection::vec(any::<i16>(), 1..=MAX_JOINTS)
                .prop_map(|sp| Message::FdCommand(FdCommand { setpoints: heapless::Vec::from_slice(&sp).unwrap() })),
        ],
    ) {
        // What strict DBC tools (cantools `strict=True`, no truncated or excess data) need: the
        // frame is exactly as long as its message in MESSAGES (= protocol/modrob.dbc), and a
        // multiplexed message defines the multiplexer value it carries.
        let mut buf = [0u8; MAX_PAYLOAD];
        let (id, len) = m.emit(&mut buf).unwrap();
        let def = messages::MESSAGES
            .iter()
            .find(|d| if d.per_node { id > d.id && id <= d.id + MAX_NODES as u16 } else { id == d.id })
            .unwrap_or_else(|| panic!("{id:#x} is not in MESSAGES"));
        prop_assert_eq!(len, def.len as usize, "{}", def.name);
        if let Some(switch) = def.signals.iter().find(|s| s.mux == signal::Mux::Switch) {
            let v = switch.get(&buf[..len]).unwrap();
            prop_assert!(
                def.signals.iter().any(|s| s.mux == signal::Mux::Value(v as u8)),
                "{} multiplexer value {:#x} has no signal", def.name, v
            );
        }
    }

    #[test]
    fn every_message_round_trips(m in message()) {
        let mut buf = [0u8; MAX_PAYLOAD];
        let (id, len) = m.emit(&mut buf).unwrap();
        prop_assert!(id < 0x800);
        prop_assert_eq!(Message::parse(id, &buf[..len]), Ok(m));
    }

    #[test]
    fn emit_fails_cleanly_on_small_buffers_and_is_unchanged_on_large_ones(
        m in message(), cap in 0usize..=MAX_PAYLOAD,
    ) {
        let mut full = [0u8; MAX_PAYLOAD];
        let (id, len) = m.emit(&mut full).unwrap();
        // Stale bytes in the buffer must not leak into the frame.
        let mut buf = [0xA5u8; MAX_PAYLOAD];
        match m.emit(&mut buf[..cap]) {
            Ok((eid, elen)) => {
                prop_assert!(cap >= len, "emitted {} bytes into {}", len, cap);
                prop_assert_eq!((eid, elen), (id, len));
                prop_assert_eq!(&buf[..len], &full[..len]);
            }
            Err(e) => {
                prop_assert!(cap < len, "{:?} with room for {} of {} bytes", e, cap, len);
                prop_assert_eq!(e, FrameError::BufferTooSmall);
            }
        }
    }

    #[test]
    fn elastic_feedback_round_trips_and_carries_what_the_two_classic_frames_carry(
        ef in elastic_feedback(), n in node(),
    ) {
        let mut buf = [0u8; MAX_PAYLOAD];
        let (id, len) = Message::ElasticFeedback(n, ef).emit(&mut buf).unwrap();
        prop_assert_eq!((id, len), (ids::ELASTIC_FEEDBACK_BASE + n.get() as u16, ELASTIC_FEEDBACK_LEN));
        prop_assert_eq!(Message::parse(id, &buf[..len]), Ok(Message::ElasticFeedback(n, ef)));
        // Bytes 0–7 are the feedback frame; the motor side decodes to the classic motor frame's
        // values (same positions, same velocity resolution).
        let mut fb = [0u8; 8];
        let mut mf = [0u8; 8];
        ef.link.emit(&mut fb).unwrap();
        ef.motor().emit(&mut mf).unwrap();
        prop_assert_eq!(&buf[..8], &fb[..]);
        prop_assert_eq!(MotorFeedback::parse(&mf), Ok(ef.motor()));
        prop_assert_eq!(&buf[8..13], &mf[1..6]);
        prop_assert!(buf[13..16].iter().all(|&b| b == 0));
    }

    #[test]
    fn every_payload_fits_its_dbc_length(m in message()) {
        let mut buf = [0u8; MAX_PAYLOAD];
        let (id, len) = m.emit(&mut buf).unwrap();
        let def = messages::MESSAGES.iter().find(|d| {
            if d.per_node { id > d.id && id <= d.id + MAX_NODES as u16 } else { id == d.id }
        });
        prop_assert!(def.is_some(), "id {:#x} not in MESSAGES", id);
        prop_assert!(len <= def.unwrap().len as usize);
    }

    #[test]
    fn reassembler_never_panics_on_arbitrary_segments(
        len in 1usize..100, bs in 1u8..=MAX_BLOCK_SIZE,
        segs in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=8), 0..40),
    ) {
        let mut store = [0u8; 128];
        let mut rx = Reassembler::new(&mut store, len, bs).unwrap();
        for s in segs {
            if let Ok(seg) = Segment::parse(&s) {
                if rx.push(&seg).is_err() {
                    break;
                }
            }
        }
        let _ = rx.finish(0);
    }
}
