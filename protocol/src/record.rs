//! Record encoding of [`ModuleRecord`]: the bytes a module keeps in flash and serves over CAN.
//!
//! Layout (all little endian):
//!
//! | offset | size | content                                             |
//! |--------|------|-----------------------------------------------------|
//! | 0      | 1    | record format version, [`RECORD_VERSION`] (or 1, 2) |
//! | 1      | 2    | payload length L                                    |
//! | 3      | L    | postcard encoding of the [`ModuleRecord`] (f32)      |
//! | 3 + L  | 4    | CRC-32 (ISO-HDLC, as zlib) over bytes `0 .. 3 + L`   |
//!
//! These 7 + L bytes are the record *envelope*. A signed record (what a maker writes) is the
//! envelope followed by the maker's 75-byte Ed25519 [`signature`] block; the whole of it is what a
//! module stores and serves, and it must fit [`MAX_RECORD_LEN`].
//!
//! postcard writes every `f32` as 4 fixed bytes, enums as a one-byte variant index (varint), and
//! sequences with a one-byte length prefix at the sizes used here, so sizes are predictable; see
//! [`sizes`].
//!
//! # Versions
//!
//! * **3** (written by this crate): the byte layout of version 2; the inertia bounds of every
//!   [`RigidBodyBounds`] (Tab. 3.1, thesis §3.4.3) are about the **part's centre of mass**, axes of
//!   the part frame. Mass and centre-of-mass bounds, and the nominal [`RigidBody`](crate::RigidBody)
//!   (inertia about the frame origin), mean what they meant in version 2. See [`RigidBodyBounds`]
//!   for why.
//! * **2** (still decoded, never written): every joint unit ends with its [`StopReaction`]
//!   (`Unit::Joint::stop`): decelerate window (u16 ms, varint), damping (f32), then the hold —
//!   variant 0 `Brake`, or variant 1 `Servo` with kp, kd (f32) and time limit (u16 ms, varint).
//!   Inertia bounds are about the **frame origin**. Decoding converts them to the version-3 meaning
//!   with [`RigidBodyBounds::about_com_from_origin`]: `[I_c] = [I_o] − [m]([|c|²]·1 − [c][c]ᵀ)`
//!   entry by entry over the record's mass and COM bounds, computed in `f64` with directed
//!   rounding and rounded outward to `f32`, so the decoded bounds contain the about-COM inertia of
//!   every body the old bounds allowed (they are wider than the bounds a version-3 writer would
//!   store for the same part: re-write the record in service mode to tighten them). Bounds that are
//!   not intervals (non-finite, `lo > hi`) are kept as they are, for [`crate::validate`] to report.
//! * **1** (still decoded, never written): version 2 without the stop reaction. A version-1 joint
//!   unit decodes as a **braked joint with no deceleration** ([`StopReaction::default`]): on
//!   any stop the module engages that joint's brake at once — what version-1 firmware did with the
//!   brake-on reaction, and the safe choice when nothing is known about the joint. Re-write such a
//!   record in service mode to give a brake-less joint its servo hold. Its inertia bounds are
//!   converted as those of version 2.
//!
//! A decoded record re-encodes as version 3; decoding that gives the same record.
//!
//! [`decode`] says only [`DecodeError::Payload`] for a payload that is not a record;
//! [`locate_fault`] names the first field it cannot read (unit, field, byte offset, value).

#[cfg(feature = "old-bounds")]
use crate::module_data::RigidBodyBounds;
use crate::module_data::{ModuleRecord, StopReaction, Unit};
use crc::{Crc, CRC_32_ISO_HDLC};

mod fault;
pub mod signature;
pub use fault::{locate_fault, FaultKind, PayloadFault};

/// Record format version written by this crate (versions [`OLDEST_RECORD_VERSION`] ..= this one
/// are decoded).
pub const RECORD_VERSION: u8 = 3;
/// The first version whose inertia bounds are about the centre of mass (see "Versions" above).
pub const COM_BOUNDS_VERSION: u8 = 3;
/// Oldest record format version [`decode`] still reads (see "Versions" above).
pub const OLDEST_RECORD_VERSION: u8 = 1;
/// Header bytes before the payload (version + length).
pub const HEADER_LEN: usize = 3;
/// Trailer bytes after the payload (CRC-32).
pub const CRC_LEN: usize = 4;
/// Largest encoded record, bytes (header, payload and CRC).
pub const MAX_RECORD_LEN: usize = 2048;

/// The CRC-32 used for records and record transfers.
pub const RECORD_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// Why a record could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer is smaller than the encoded record.
    BufferTooSmall,
}

/// Why bytes are not a valid record. Every decoder path returns one of these, never panics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// Fewer bytes than header plus CRC.
    TooShort { len: usize },
    /// Record format version not known to this build.
    UnknownVersion { version: u8 },
    /// Header length field disagrees with the number of bytes given.
    LengthMismatch { declared: usize, available: usize },
    /// CRC over header and payload does not match the stored one.
    Crc { stored: u32, computed: u32 },
    /// The payload is not a postcard-encoded module record.
    Payload,
    /// The payload decodes but leaves unused bytes.
    TrailingBytes { unused: usize },
    /// Bytes follow the envelope that are not one well-formed maker signature block
    /// ([`signature`]: magic, version, key id, signature).
    SignatureBlock,
    /// A version-1/2 record carries bounds about the frame origin, and this build (without the
    /// `old-bounds` feature: the firmware) cannot convert them to about the COM.
    OldBounds { version: u8 },
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::BufferTooSmall => write!(f, "record does not fit the buffer"),
        }
    }
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::TooShort { len } => write!(f, "record too short: {len} bytes"),
            DecodeError::UnknownVersion { version } => {
                write!(f, "unknown record version {version} (this build reads versions {OLDEST_RECORD_VERSION}..={RECORD_VERSION})")
            }
            DecodeError::LengthMismatch { declared, available } => {
                write!(f, "record length field says {declared} payload bytes, {available} present")
            }
            DecodeError::Crc { stored, computed } => {
                write!(f, "record CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")
            }
            DecodeError::Payload => write!(f, "record payload is not a valid module record"),
            DecodeError::OldBounds { version } => write!(
                f,
                "version-{version} record with bounds about the frame origin: this build cannot convert them (re-provision the module, or decode on the coordinator)"
            ),
            DecodeError::TrailingBytes { unused } => write!(f, "record payload has {unused} unused bytes"),
            DecodeError::SignatureBlock => write!(
                f,
                "the bytes after the record are not a signature block (magic \"SG\", version {}, {} bytes)",
                signature::SIGNATURE_VERSION,
                signature::SIGNATURE_BLOCK_LEN
            ),
        }
    }
}

/// Encodes `record` into `buf`, returning the number of bytes written.
pub fn encode(record: &ModuleRecord, buf: &mut [u8]) -> Result<usize, EncodeError> {
    if buf.len() < HEADER_LEN + CRC_LEN {
        return Err(EncodeError::BufferTooSmall);
    }
    let payload_cap = (buf.len() - HEADER_LEN - CRC_LEN).min(u16::MAX as usize);
    let payload_len = postcard::to_slice(record, &mut buf[HEADER_LEN..HEADER_LEN + payload_cap])
        .map_err(|_| EncodeError::BufferTooSmall)?
        .len();
    buf[0] = RECORD_VERSION;
    buf[1..3].copy_from_slice(&(payload_len as u16).to_le_bytes());
    let end = HEADER_LEN + payload_len;
    let crc = RECORD_CRC.checksum(&buf[..end]);
    buf[end..end + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    Ok(end + CRC_LEN)
}

/// Decodes a record previously written by [`encode`], or a version-1 or version-2 record (their
/// inertia bounds converted to about the centre of mass, a version-1 record's joints as braked
/// joints, see "Versions"). Total: any byte string gives `Ok` or `Err`.
///
/// `bytes` may be the envelope alone or the envelope followed by the maker's signature block
/// ([`signature`]); the signature is not verified here ([`signature::verify`], on the
/// coordinator).
///
/// The record is only *decoded*; call [`crate::validate`] to check its physical consistency.
pub fn decode(bytes: &[u8]) -> Result<ModuleRecord, DecodeError> {
    let (bytes, _) = signature::split(bytes)?;
    let version = bytes[0];
    if !(OLDEST_RECORD_VERSION..=RECORD_VERSION).contains(&version) {
        return Err(DecodeError::UnknownVersion { version });
    }
    let declared = u16::from_le_bytes([bytes[1], bytes[2]]) as usize;
    let available = bytes.len() - HEADER_LEN - CRC_LEN;
    if declared != available {
        return Err(DecodeError::LengthMismatch { declared, available });
    }
    let end = HEADER_LEN + declared;
    let stored = u32::from_le_bytes([bytes[end], bytes[end + 1], bytes[end + 2], bytes[end + 3]]);
    let computed = RECORD_CRC.checksum(&bytes[..end]);
    if stored != computed {
        return Err(DecodeError::Crc { stored, computed });
    }
    let payload = &bytes[HEADER_LEN..end];
    #[cfg_attr(not(feature = "old-bounds"), allow(unused_mut))]
    let (mut record, rest) = if version == 1 {
        let (old, rest) = postcard::take_from_bytes::<v1::Record>(payload).map_err(|_| DecodeError::Payload)?;
        (old.upgrade(), rest)
    } else {
        postcard::take_from_bytes::<ModuleRecord>(payload).map_err(|_| DecodeError::Payload)?
    };
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes { unused: rest.len() });
    }
    if version < COM_BOUNDS_VERSION {
        #[cfg(feature = "old-bounds")]
        inertia_bounds_about_com(&mut record);
        #[cfg(not(feature = "old-bounds"))]
        if record.units.iter().any(|u| match u {
            Unit::Joint { bounds, .. } => bounds.is_some(),
            Unit::Link { bounds, .. } => bounds.is_some(),
        }) {
            return Err(DecodeError::OldBounds { version });
        }
    }
    Ok(record)
}

#[cfg(feature = "old-bounds")]
/// Versions 1 and 2 → 3: every rigid-body bound's inertia from about the frame origin to about the
/// centre of mass (enclosing, see "Versions").
fn inertia_bounds_about_com(record: &mut ModuleRecord) {
    let convert = |b: &mut RigidBodyBounds<f32>| *b = b.about_com_from_origin();
    for u in record.units.iter_mut() {
        match u {
            Unit::Joint { bounds: Some(b), .. } => {
                convert(&mut b.proximal_body);
                convert(&mut b.distal_body);
            }
            Unit::Link { bounds: Some(b), .. } => convert(b),
            _ => {}
        }
    }
}

/// The version-1 payload layout: [`ModuleRecord`] without [`StopReaction`] (decoding only).
mod v1 {
    use crate::module_data::*;
    use serde::Deserialize;

    // As large as `Unit`, and only ever on the stack while one record is upgraded.
    #[allow(clippy::large_enum_variant)]
    #[derive(Deserialize)]
    pub(super) enum Unit1 {
        Joint {
            unit: JointUnit<f32>,
            limits: JointLimits<f32>,
            elastic: Option<Elasticity<f32>>,
            bounds: Option<JointBounds<f32>>,
        },
        Link {
            unit: LinkUnit<f32>,
            bounds: Option<RigidBodyBounds<f32>>,
        },
    }

    #[derive(Deserialize)]
    pub(super) struct Record {
        identity: Identity,
        units: heapless::Vec<Unit1, MAX_UNITS>,
        alt_outputs: heapless::Vec<LinkKinematics<f32>, { MAX_CONNECTORS - 1 }>,
    }

    impl Record {
        /// The version-2 record: every joint unit braked, no deceleration (bounds still about the
        /// frame origin).
        pub(super) fn upgrade(self) -> ModuleRecord {
            let mut units = heapless::Vec::new();
            for u in self.units {
                let u = match u {
                    Unit1::Joint { unit, limits, elastic, bounds } => {
                        Unit::Joint { unit, limits, elastic, bounds, stop: super::StopReaction::default() }
                    }
                    Unit1::Link { unit, bounds } => Unit::Link { unit, bounds },
                };
                // Same capacity on both sides: cannot overflow.
                let _ = units.push(u);
            }
            ModuleRecord { identity: self.identity, units, alt_outputs: self.alt_outputs }
        }
    }
}

/// Encoded sizes of the parts of a record, bytes; the budget of §2.4.1 is 148 B for the Tab. 2.1 +
/// Tab. 2.2 content of a single-axis joint unit and 64 B for a link unit.
pub mod sizes {
    use crate::module_data::*;

    fn len<T: serde::Serialize>(v: &T) -> usize {
        let mut buf = [0u8; 512];
        postcard::to_slice(v, &mut buf).map(|s| s.len()).unwrap_or(usize::MAX)
    }

    /// Tab. 2.1 + 2.2 content of a joint unit (36 numbers + joint type).
    pub fn joint_unit() -> usize {
        len(&JointUnit::<f32>::default())
    }
    /// Tab. 2.1 + 2.2 content of a link unit (16 numbers).
    pub fn link_unit() -> usize {
        len(&LinkUnit::<f32>::default())
    }
    /// Joint limits.
    pub fn joint_limits() -> usize {
        len(&JointLimits::<f32>::default())
    }
    /// Elasticity when present (including its `Some` tag).
    pub fn elasticity() -> usize {
        len(&Some(Elasticity::<f32>::default()))
    }
    /// Tab. 3.1 bounds of a joint unit when present (including the `Some` tag).
    pub fn joint_bounds() -> usize {
        len(&Some(JointBounds::<f32>::default()))
    }
    /// Tab. 3.1 bounds of a link unit when present (including the `Some` tag).
    pub fn link_bounds() -> usize {
        len(&Some(RigidBodyBounds::<f32>::default()))
    }
    /// Stop reaction of a braked joint (record version 2).
    pub fn stop_brake() -> usize {
        len(&StopReaction::<f32>::default())
    }
    /// Stop reaction of a brake-less joint with a servo hold of `time_ms` (record version 2; the
    /// time is a varint: 1 byte below 128 ms, 2 below 16 384 ms, else 3).
    pub fn stop_servo(time_ms: u16) -> usize {
        len(&StopReaction::<f32> { decelerate_ms: 0, damping: 0.0, hold: Hold::Servo { kp: 0.0, kd: 0.0, time_ms } })
    }
    /// Kinematics of one additional output connector.
    pub fn alt_output() -> usize {
        len(&LinkKinematics::<f32>::default())
    }
    /// Identity with a name of `name_len` bytes.
    pub fn identity(name_len: usize) -> usize {
        let mut id = Identity::default();
        for _ in 0..name_len {
            let _ = id.name.push('x');
        }
        len(&id)
    }
    /// Envelope: version, length and CRC.
    pub fn envelope() -> usize {
        super::HEADER_LEN + super::CRC_LEN
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::module_data::*;

    fn sample() -> ModuleRecord {
        let mut r = ModuleRecord {
            identity: Identity { type_id: 7, serial: 123456, revision: 2, name: heapless::String::new() },
            units: heapless::Vec::new(),
            alt_outputs: heapless::Vec::new(),
        };
        let _ = r.identity.name.push_str("joint");
        let mut ju = JointUnit::<f32>::default();
        ju.distal.a = 0.35;
        ju.distal_body.mass = 1.5;
        ju.drive.gear_ratio = 160.0;
        let stop = StopReaction::default();
        let _ =
            r.units.push(Unit::Joint { unit: ju, limits: JointLimits::default(), elastic: None, bounds: None, stop });
        r
    }

    #[test]
    fn module_data_record_rounds_to_f32_sets_the_serial_and_round_trips() {
        let mut data = rich_sample().to_f64();
        if let Some(Unit::Joint { unit, .. }) = data.units.first_mut() {
            unit.drive.viscous = 0.1; // not an f32: rounded to nearest
        }
        let r = data.record(4_000_000_000);
        assert_eq!(r.identity.serial, 4_000_000_000);
        assert_eq!((r.identity.type_id, r.identity.name.as_str()), (7, "joint"));
        let Some(Unit::Joint { unit, .. }) = r.units.first() else { panic!("unit 0 is a joint") };
        assert_eq!(unit.drive.viscous, 0.1f32);
        let mut want = data.to_f32();
        want.identity.serial = 4_000_000_000;
        assert_eq!(r, want);
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n]).unwrap(), r);
    }

    #[test]
    fn record_round_trips_and_sizes_meet_thesis_budget() {
        let r = sample();
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n]).unwrap(), r);
        assert_eq!(sizes::joint_unit(), 36 * 4 + 1);
        assert!(sizes::joint_unit() <= 148);
        assert_eq!(sizes::link_unit(), 16 * 4);
        assert!(sizes::link_unit() <= 64);
        // The overheads the README lists.
        assert_eq!(sizes::joint_limits(), 20);
        assert_eq!(sizes::elasticity(), 9);
        assert_eq!(sizes::joint_bounds(), 185);
        assert_eq!(sizes::link_bounds(), 81);
        assert_eq!(sizes::alt_output(), 24);
        assert_eq!(sizes::identity(0), 4);
        assert_eq!(sizes::identity(10), 14);
        assert_eq!(sizes::envelope(), 7);
    }

    #[test]
    fn corrupt_records_are_rejected_with_the_reason() {
        let r = sample();
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        let mut bad = buf;
        bad[10] ^= 0x40;
        assert!(matches!(decode(&bad[..n]), Err(DecodeError::Crc { .. })));
        let mut bad = buf;
        bad[0] = 9;
        assert_eq!(decode(&bad[..n]), Err(DecodeError::UnknownVersion { version: 9 }));
        assert!(matches!(decode(&buf[..n - 1]), Err(DecodeError::LengthMismatch { .. })));
        assert!(matches!(decode(&buf[..3]), Err(DecodeError::TooShort { len: 3 })));
        assert_eq!(encode(&r, &mut [0u8; 20]), Err(EncodeError::BufferTooSmall));
    }

    /// A record that uses every variant and option: a joint unit with elasticity and bounds, a link
    /// unit with bounds, an additional output connector.
    pub(crate) fn rich_sample() -> ModuleRecord {
        let mut r = sample();
        if let Some(Unit::Joint { elastic, bounds, .. }) = r.units.first_mut() {
            *elastic = Some(Elasticity { stiffness: 5000.0, link_damping: 2.0 });
            *bounds = Some(JointBounds::default());
        }
        let mut lu = LinkUnit::<f32>::default();
        lu.kinematics.a = 0.2;
        lu.body.mass = 0.7;
        let _ = r.units.push(Unit::Link { unit: lu, bounds: Some(RigidBodyBounds::default()) });
        let _ = r.alt_outputs.push(LinkKinematics { a: 0.1, ..LinkKinematics::default() });
        r
    }

    /// The payload of `r`'s encoding.
    pub(super) fn payload_of(r: &ModuleRecord) -> std::vec::Vec<u8> {
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(r, &mut buf).unwrap();
        buf[HEADER_LEN..n - CRC_LEN].to_vec()
    }

    /// `payload` in a valid envelope: version, its length, a matching CRC.
    fn sealed(payload: &[u8]) -> std::vec::Vec<u8> {
        let mut v = std::vec![RECORD_VERSION];
        v.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        v.extend_from_slice(payload);
        let crc = RECORD_CRC.checksum(&v);
        v.extend_from_slice(&crc.to_le_bytes());
        v
    }

    /// Decodes `payload` in a valid envelope. The envelope checks must not fire, so the result is a
    /// record or a payload error; a record must re-encode to bytes that decode to the same encoding
    /// (byte-wise: NaN payloads compare unequal as values). Returns the result and, for a record,
    /// whether its re-encoding reproduced the input byte for byte.
    fn decode_sealed(payload: &[u8]) -> (Result<ModuleRecord, DecodeError>, bool) {
        let bytes = sealed(payload);
        let got = decode(&bytes);
        let mut same = false;
        match &got {
            Ok(r) => {
                let mut buf = [0u8; MAX_RECORD_LEN];
                let n = encode(r, &mut buf).expect("a decoded record re-encodes");
                let again = decode(&buf[..n]).expect("a re-encoded record decodes");
                let mut buf2 = [0u8; MAX_RECORD_LEN];
                let n2 = encode(&again, &mut buf2).unwrap();
                assert_eq!(buf[..n], buf2[..n2], "decode ∘ encode is not a fixed point");
                same = buf[..n] == bytes[..];
                // postcard accepts over-long varints (e.g. `C0 C4 00` for `C0 44`): the only way an
                // accepted payload differs from its re-encoding, which is then shorter.
                assert!(same || n < bytes.len(), "accepted bytes re-encode differently at the same length");
            }
            Err(DecodeError::Payload | DecodeError::TrailingBytes { .. }) => {}
            Err(e) => panic!("valid envelope rejected with {e:?}"),
        }
        (got, same)
    }

    #[test]
    fn every_single_byte_mutation_of_a_sealed_payload_decodes_or_fails_on_the_payload() {
        // Exhaustive over positions, a few values per position that hit varint continuation bits,
        // enum/option tags and string lengths.
        let payload = payload_of(&rich_sample());
        assert_eq!(decode_sealed(&payload), (Ok(rich_sample()), true));
        let (mut ok, mut overlong, mut bad) = (0, 0, 0);
        for p in 0..payload.len() {
            for v in [0x00, 0x01, 0x02, 0x7F, 0x80, 0xFF, payload[p] ^ 0x01, payload[p] ^ 0x80] {
                let mut m = payload.clone();
                m[p] = v;
                match decode_sealed(&m) {
                    (Ok(_), true) => ok += 1,
                    (Ok(_), false) => overlong += 1,
                    (Err(_), _) => bad += 1,
                }
            }
        }
        // Both outcomes are reached: float bytes take any value, tags and lengths do not; a
        // mutated varint end byte that becomes 0x00 is accepted as an over-long varint.
        assert!(ok > payload.len() && bad >= 50 && overlong > 0, "ok {ok}, over-long {overlong}, rejected {bad}");
    }

    #[test]
    fn truncated_or_extended_payloads_in_a_valid_envelope_are_payload_errors() {
        let payload = payload_of(&rich_sample());
        for cut in 0..payload.len() {
            assert_eq!(decode_sealed(&payload[..cut]).0, Err(DecodeError::Payload), "cut at {cut}");
        }
        let mut longer = payload.clone();
        longer.extend_from_slice(&[0xAA; 3]);
        assert_eq!(decode_sealed(&longer).0, Err(DecodeError::TrailingBytes { unused: 3 }));
    }

    proptest::proptest! {
        #[test]
        fn decode_is_total_on_sealed_arbitrary_payloads(
            payload in proptest::collection::vec(proptest::num::u8::ANY, 0..600),
        ) {
            // Arbitrary bytes in a valid envelope reach the postcard decoder (raw random bytes would
            // almost never pass the CRC and only test the envelope checks).
            let _ = decode_sealed(&payload);
        }

        #[test]
        fn decode_is_total_on_mutated_valid_records(
            edits in proptest::collection::vec((0usize..1000, 0u8..3, proptest::num::u8::ANY), 1..8),
            rich in proptest::bool::ANY,
        ) {
            // Overwrite, insert or delete payload bytes of a valid record, then re-seal the envelope.
            let mut payload = payload_of(&if rich { rich_sample() } else { sample() });
            for (pos, op, val) in edits {
                let p = pos % (payload.len() + 1);
                match op {
                    0 if p < payload.len() => payload[p] = val,
                    1 => payload.insert(p, val),
                    _ if p < payload.len() => {
                        payload.remove(p);
                    }
                    _ => payload.push(val),
                }
            }
            let _ = decode_sealed(&payload);
        }
    }
}

/// Record versions: a version-1 record (as version-1 firmware wrote it) still decodes.
#[cfg(test)]
mod version_tests {
    use super::*;
    use crate::module_data::*;

    /// Bytes written by version-1 code (before the stop reaction): a joint unit (proximal n =
    /// 0.08 m, distal a = 0.35 m, distal mass 1.5 kg, σ_r = 160, elastic) and a link unit.
    const V1_RECORD: &str = "01020107c0c407020876312d6a6f696e740200000000000000000000000000000ad7a33d00000000000000003333b33e00000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000c03f0000000000000000000000000ad7a33c0ad7a33c0ad7233c00000000000000000000000000002043cdcc4c3dacc527370000003f0000803e9a9939c09a9939400000004000002042000000410100409c460000a04000019a99993e00000000000000000000000000000000000000000000003f9a99193e00000000000000006f12833a0ad7a33c0ad7a33c000000000000000000000000000004cde6ef";

    fn v1_bytes() -> std::vec::Vec<u8> {
        (0..V1_RECORD.len()).step_by(2).map(|i| u8::from_str_radix(&V1_RECORD[i..i + 2], 16).unwrap()).collect()
    }

    #[test]
    fn version_1_record_still_decodes_as_braked_joints_and_validates() {
        let bytes = v1_bytes();
        assert_eq!(bytes[0], 1);
        let r = decode(&bytes).unwrap();
        // The fault walker reads the version-1 layout (no stop reaction) as such.
        let payload = &bytes[HEADER_LEN..bytes.len() - CRC_LEN];
        assert_eq!(locate_fault(1, payload), None);
        assert!(locate_fault(3, payload).is_some());
        assert_eq!((r.identity.serial, r.identity.revision, r.identity.name.as_str()), (123456, 2, "v1-joint"));
        assert_eq!(r.units.len(), 2);
        let Unit::Joint { unit, limits, elastic, bounds, stop } = &r.units[0] else { panic!("unit 0 is a joint") };
        assert_eq!((unit.proximal.n, unit.distal.a, unit.distal_body.mass), (0.08, 0.35, 1.5));
        assert_eq!((unit.drive.gear_ratio, limits.torque_max), (160.0, 40.0));
        assert_eq!(elastic.map(|e| e.stiffness), Some(2.0e4));
        assert!(bounds.is_none());
        assert_eq!(*stop, StopReaction { decelerate_ms: 0, damping: 0.0, hold: Hold::Brake });
        assert!(stop.has_brake());
        assert!(matches!(&r.units[1], Unit::Link { unit, .. } if unit.kinematics.a == 0.3));
        assert!(crate::validate::is_valid(&r));
        // Re-encoding writes version 3, which decodes to the same record.
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        assert_eq!(buf[0], RECORD_VERSION);
        assert_eq!(RECORD_VERSION, 3);
        assert_eq!(n, bytes.len() + sizes::stop_brake());
        assert_eq!(decode(&buf[..n]).unwrap(), r);
        // A version-1 payload sealed as version 2 or 3 is not such a record (no silent misread).
        for v in [2, 3] {
            assert!(decode(&resealed(&bytes, v)).is_err(), "version {v}");
        }
        // Versions 0 and 4 are unknown.
        for v in [0u8, 4] {
            let mut b = bytes.clone();
            b[0] = v;
            assert_eq!(decode(&b), Err(DecodeError::UnknownVersion { version: v }));
        }
    }

    /// `bytes` with version byte `version` and the CRC recomputed.
    fn resealed(bytes: &[u8], version: u8) -> std::vec::Vec<u8> {
        let mut b = bytes.to_vec();
        b[0] = version;
        let end = b.len() - CRC_LEN;
        let crc = RECORD_CRC.checksum(&b[..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
        b
    }

    fn hex(s: &str) -> std::vec::Vec<u8> {
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    /// Bytes written by version-2 code (inertia bounds about the frame origin): a joint unit whose
    /// distal part (1.5 kg, c = (0, −0.015, 0.12) m) has bounds m ∈ [1.2, 2] kg,
    /// c ∈ [−0.01, 0.01] × [−0.02, −0.01] × [0.1, 0.14] m and about-origin inertia bounds around
    /// its I_o; a link unit (0.7 kg, c = (0.15, 0, 0.02) m) with m ∈ [0.7, 1.7] kg,
    /// c ∈ [0.1, 0.2] × [0, 0] × [0, 0.05] m, I_o,xy = I_o,yz = [0, 0].
    const V2_RECORD: &str = "02090209f1f727050976322d626f756e64730200000000000000000000000000000ad7a33d00000000000000003333b33e00000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000c03f000000008fc275bc8fc2f53de27ad43cabcfd53c0f4faf3a00000000000000807bf2303b00002043cdcc4c3dacc52737000000400000803f000040c000004040000000400000204200000041000100000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000009a99993f000000400ad723bc0ad7233c0ad7a3bc0ad723bccdcccc3d295c0f3e5d8f823c3433133d26e4833c98dd133d9eab2dbaf6b95a3b6f1283ba6f12833a6f1203bb6f12033bc664aabaac8bdb3b0000803f000040400000003f0000c03facc52737acc52737000000000000019a99993e00000000000000000000000000000000000000003333333f9a99193e000000000ad7a33c82a8fb3941bcae3c0d71ac3c0000000027a009bb00000000013333333f9a99d93fcdcccc3dcdcc4c3e000000000000000000000000cdcc4c3d60be3c39ea784c3a9c0c0ebc683f523d04a312bcce19513d0000000000000000143f46bc006f013c000000000000000000f2d33be8";

    #[test]
    fn version_2_record_decodes_with_enclosing_about_com_inertia_bounds() {
        let bytes = hex(V2_RECORD);
        assert_eq!(bytes[0], 2);
        let r = decode(&bytes).unwrap();
        assert_eq!((r.identity.serial, r.identity.name.as_str()), (654321, "v2-bounds"));
        // The same payload read as version 3: the bounds as the version-2 writer stored them.
        let raw = decode(&resealed(&bytes, 3)).unwrap();
        let (Unit::Joint { bounds: Some(jb), .. }, Unit::Joint { bounds: Some(jb_raw), .. }) =
            (&r.units[0], &raw.units[0])
        else {
            panic!("unit 0 is a joint with bounds")
        };
        let (Unit::Link { bounds: Some(lb), unit }, Unit::Link { bounds: Some(lb_raw), .. }) =
            (&r.units[1], &raw.units[1])
        else {
            panic!("unit 1 is a link with bounds")
        };
        // Mass, COM and drive bounds are unchanged; a zero part stays zero.
        assert_eq!((lb.mass, lb.com), (lb_raw.mass, lb_raw.com));
        assert_eq!(
            (jb.distal_body.mass, jb.distal_body.com, jb.drive),
            (jb_raw.distal_body.mass, jb_raw.distal_body.com, jb_raw.drive)
        );
        assert_eq!(jb.proximal_body, RigidBodyBounds::default());
        // Link: c_y = 0, so the xy and yz entries have no Steiner term and are kept exactly; xx
        // loses m c_z² ∈ [0, 1.7 · 0.05²] (upper end exact, lower end rounded down to f32).
        assert_eq!((lb.inertia.xy, lb.inertia.yz), (lb_raw.inertia.xy, lb_raw.inertia.yz));
        assert_eq!(lb.inertia.xx.hi, lb_raw.inertia.xx.hi);
        let want = lb_raw.inertia.xx.lo as f64 - 1.7f32 as f64 * (0.05f32 as f64).powi(2);
        assert!(
            (lb.inertia.xx.lo as f64) <= want
                && want - (lb.inertia.xx.lo as f64) <= 2.0 * f32::EPSILON as f64 * want.abs()
        );
        // The nominal bodies, moved to their COM, lie in the converted bounds; the record validates.
        let ic = unit.body.map(&|v| v as f64).inertia_about_com();
        let inside = |b: crate::Bound<f32>, v: f64| (b.lo as f64) <= v && v <= (b.hi as f64);
        assert!(inside(lb.inertia.xx, ic.xx) && inside(lb.inertia.yy, ic.yy) && inside(lb.inertia.xz, ic.xz));
        assert!(crate::validate::is_valid(&r));
        // Re-encoded as version 3 (same length): decodes to the same record.
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        assert_eq!((buf[0], n), (3, bytes.len()));
        assert_eq!(decode(&buf[..n]).unwrap(), r);
    }

    /// A link-unit record with about-origin bounds `b`, as a version-2 writer would seal it.
    fn v2_link_record(b: RigidBodyBounds<f32>) -> std::vec::Vec<u8> {
        let mut r = ModuleRecord {
            identity: Identity::default(),
            units: heapless::Vec::new(),
            alt_outputs: heapless::Vec::new(),
        };
        let _ = r.units.push(Unit::Link { unit: LinkUnit::default(), bounds: Some(b) });
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        resealed(&buf[..n], 2)
    }

    #[test]
    fn version_2_servo_hold_round_trips_with_its_sizes() {
        let mut r = decode(&v1_bytes()).unwrap();
        let hold = Hold::Servo { kp: 150.0, kd: 4.0, time_ms: 3000 };
        if let Unit::Joint { stop, .. } = &mut r.units[0] {
            *stop = StopReaction { decelerate_ms: 50, damping: 2.5, hold };
        }
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&r, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n]).unwrap(), r);
        assert_eq!(n, v1_bytes().len() + sizes::stop_servo(3000));
        assert_eq!((sizes::stop_brake(), sizes::stop_servo(100), sizes::stop_servo(3000)), (6, 15, 16));
    }

    proptest::proptest! {
        #[test]
        fn mutated_version_1_records_decode_or_fail_without_panic(
            pos in 0usize..258, val in proptest::num::u8::ANY
        ) {
            let mut buf = v1_bytes();
            let n = buf.len();
            let p = HEADER_LEN + pos % (n - HEADER_LEN - CRC_LEN);
            buf[p] = val;
            let crc = RECORD_CRC.checksum(&buf[..n - CRC_LEN]);
            buf[n - CRC_LEN..n].copy_from_slice(&crc.to_le_bytes());
            let _ = decode(&buf);
        }

        #[test]
        fn mutated_version_2_records_decode_or_fail_without_panic(
            pos in 0usize..600, val in proptest::num::u8::ANY
        ) {
            let mut buf = hex(V2_RECORD);
            let n = buf.len();
            buf[HEADER_LEN + pos % (n - HEADER_LEN - CRC_LEN)] = val;
            let _ = decode(&resealed(&buf, 2));
        }

        /// (d) A version-2 record's about-origin bounds decode to about-COM bounds that contain
        /// `I_o − m(|c|²·1 − ccᵀ)` of every body inside the old bounds (vertices included), up to
        /// the rounding of that f64 sample computation itself.
        #[test]
        fn version_2_about_origin_bounds_decode_to_com_bounds_containing_every_sampled_body(
            m in (0.0..10.0f32, 0.0..5.0f32),
            c in proptest::array::uniform3((-0.5..0.5f32, 0.0..0.3f32)),
            io in proptest::array::uniform6((-0.5..0.5f32, 0.0..0.2f32)),
            t in proptest::collection::vec(proptest::prop_oneof![proptest::strategy::Just(0.0), proptest::strategy::Just(1.0), 0.0..1.0f64], 10),
        ) {
            let b = |(lo, w): (f32, f32)| Bound { lo, hi: lo + w };
            let old = RigidBodyBounds {
                mass: b(m),
                com: c.map(b),
                inertia: Inertia { xx: b(io[0]), yy: b(io[1]), zz: b(io[2]), xy: b(io[3]), xz: b(io[4]), yz: b(io[5]) },
            };
            let r = decode(&v2_link_record(old)).unwrap();
            let Unit::Link { bounds: Some(new), .. } = r.units[0] else { panic!("a link unit with bounds") };
            proptest::prop_assert_eq!((new.mass, new.com), (old.mass, old.com));
            let at = |b: Bound<f32>, t: f64| if t == 1.0 { b.hi as f64 } else { b.lo as f64 + (b.hi as f64 - b.lo as f64) * t };
            let o = &old.inertia;
            let body = RigidBody {
                mass: at(old.mass, t[0]),
                com: [at(old.com[0], t[1]), at(old.com[1], t[2]), at(old.com[2], t[3])],
                inertia: Inertia {
                    xx: at(o.xx, t[4]),
                    yy: at(o.yy, t[5]),
                    zz: at(o.zz, t[6]),
                    xy: at(o.xy, t[7]),
                    xz: at(o.xz, t[8]),
                    yz: at(o.yz, t[9]),
                },
            };
            let ic = body.inertia_about_com();
            let c2: f64 = body.com.iter().map(|v| v * v).sum();
            let slack = 8.0 * f64::EPSILON * (1.0 + body.mass * c2);
            let n = &new.inertia;
            for (bnd, v) in [(n.xx, ic.xx), (n.yy, ic.yy), (n.zz, ic.zz), (n.xy, ic.xy), (n.xz, ic.xz), (n.yz, ic.yz)] {
                proptest::prop_assert!(bnd.lo as f64 - slack <= v && v <= bnd.hi as f64 + slack, "{} ∉ {:?}", v, bnd);
            }
        }
    }
}
