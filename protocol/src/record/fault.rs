//! Where a record payload goes wrong: [`locate_fault`] walks the postcard layout of a
//! [`ModuleRecord`](crate::ModuleRecord) field by field and names the first field it cannot read
//! (unit index, field path, byte offset, the offending value). [`super::decode`] only says
//! [`DecodeError::Payload`](super::DecodeError::Payload); tools (`modrob record show`) call this
//! to say *what* is wrong. It decodes nothing: it mirrors postcard's rules for the types of
//! `module_data` (varints of u16 / u32 / usize with postcard's last-byte check, one-byte option
//! tags, u32-varint enum indices, length-prefixed UTF-8 strings and sequences with a capacity), and
//! a test checks that it accepts exactly the payloads [`super::decode`] accepts.

use crate::module_data::{MAX_CONNECTORS, MAX_NAME_LEN, MAX_UNITS};

/// What is wrong at a [`PayloadFault`]'s field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// The payload ends inside the field (`need` more bytes than are left).
    Truncated { need: usize },
    /// A varint longer than its type allows, or too large for it (u16: ≤ 65 535, u32).
    BadVarint,
    /// An enum variant index or option tag outside `0..=max`.
    BadTag { value: u64, max: u64 },
    /// A sequence or string longer than its capacity.
    TooLong { len: u64, max: usize },
    /// A string that is not UTF-8.
    NotUtf8,
    /// The record is complete before the payload ends: `unused` bytes are left.
    Trailing { unused: usize },
}

/// The first field of a payload that cannot be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PayloadFault {
    /// Byte offset of the field from the start of the record (header included).
    pub offset: usize,
    /// Index of the unit (0-based) when the field is in a unit.
    pub unit: Option<usize>,
    /// Field path, in the names of `module_data` (`identity.name`, `stop.hold`,
    /// `unit.distal_body`, `alt_outputs[1]`, …).
    pub field: &'static str,
    pub kind: FaultKind,
}

impl core::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            FaultKind::Truncated { need } => write!(f, "the payload ends {need} byte(s) short of it"),
            FaultKind::BadVarint => write!(f, "malformed or out-of-range varint"),
            FaultKind::BadTag { value, max } => write!(f, "tag {value}, at most {max} is defined"),
            FaultKind::TooLong { len, max } => write!(f, "length {len}, at most {max}"),
            FaultKind::NotUtf8 => write!(f, "not UTF-8"),
            FaultKind::Trailing { unused } => write!(f, "{unused} unused byte(s) after the record"),
        }
    }
}

impl core::fmt::Display for PayloadFault {
    /// E.g. `unit 1, stop.hold at byte 212: tag 7, at most 1 is defined`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if let Some(u) = self.unit {
            write!(f, "unit {u}, ")?;
        }
        write!(f, "{} at byte {}: {}", self.field, self.offset, self.kind)
    }
}

/// Field groups of `f32`s, by count (a truncation inside one names the group).
const PART_KINEMATICS: usize = 5;
const LINK_KINEMATICS: usize = 6;
const RIGID_BODY: usize = 10;
const DRIVE: usize = 5;
const LIMITS: usize = 5;
const ELASTICITY: usize = 2;
const BODY_BOUNDS: usize = 20;
const DRIVE_BOUNDS: usize = 6;

struct Walker<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// Offset of `bytes[0]` in the record.
    base: usize,
    unit: Option<usize>,
}

type Step<T = ()> = Result<T, PayloadFault>;

impl Walker<'_> {
    fn fault(&self, at: usize, field: &'static str, kind: FaultKind) -> PayloadFault {
        PayloadFault { offset: self.base + at, unit: self.unit, field, kind }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Step<&[u8]> {
        let left = self.bytes.len() - self.pos;
        if n > left {
            return Err(self.fault(self.pos, field, FaultKind::Truncated { need: n - left }));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// A postcard varint of at most `max_len` bytes whose last byte is at most `last_max`.
    fn varint(&mut self, max_len: usize, last_max: u8, field: &'static str) -> Step<u64> {
        let start = self.pos;
        let mut out = 0u64;
        for i in 0..max_len {
            let Some(&b) = self.bytes.get(self.pos) else {
                return Err(self.fault(start, field, FaultKind::Truncated { need: 1 }));
            };
            self.pos += 1;
            out |= ((b & 0x7F) as u64) << (7 * i);
            if b & 0x80 == 0 {
                if i == max_len - 1 && b > last_max {
                    return Err(self.fault(start, field, FaultKind::BadVarint));
                }
                return Ok(out);
            }
        }
        Err(self.fault(start, field, FaultKind::BadVarint))
    }

    fn u16(&mut self, field: &'static str) -> Step<u64> {
        self.varint(3, (u16::MAX >> 14) as u8, field)
    }

    fn u32(&mut self, field: &'static str) -> Step<u64> {
        self.varint(5, (u32::MAX >> 28) as u8, field)
    }

    fn usize(&mut self, field: &'static str) -> Step<u64> {
        const BYTES: usize = core::mem::size_of::<usize>();
        self.varint((BYTES * 8).div_ceil(7), (usize::MAX >> (7 * ((BYTES * 8) / 7))) as u8, field)
    }

    fn f32s(&mut self, n: usize, field: &'static str) -> Step {
        self.take(4 * n, field).map(|_| ())
    }

    /// An enum variant index in `0..=max`.
    fn variant(&mut self, max: u64, field: &'static str) -> Step<u64> {
        let at = self.pos;
        let v = self.u32(field)?;
        if v > max {
            return Err(self.fault(at, field, FaultKind::BadTag { value: v, max }));
        }
        Ok(v)
    }

    /// An option tag: `true` for `Some`.
    fn option(&mut self, field: &'static str) -> Step<bool> {
        let at = self.pos;
        match self.take(1, field)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(self.fault(at, field, FaultKind::BadTag { value: v as u64, max: 1 })),
        }
    }

    /// A sequence length at most `max`.
    fn seq_len(&mut self, max: usize, field: &'static str) -> Step<usize> {
        let at = self.pos;
        let len = self.usize(field)?;
        if len > max as u64 {
            return Err(self.fault(at, field, FaultKind::TooLong { len, max }));
        }
        Ok(len as usize)
    }

    fn string(&mut self, max: usize, field: &'static str) -> Step {
        let at = self.pos;
        let len = self.usize(field)?;
        let n = usize::try_from(len).unwrap_or(usize::MAX);
        let s = self.take(n, field)?;
        if core::str::from_utf8(s).is_err() {
            return Err(self.fault(at, field, FaultKind::NotUtf8));
        }
        if n > max {
            return Err(self.fault(at, field, FaultKind::TooLong { len, max }));
        }
        Ok(())
    }

    fn body_bounds(&mut self, field: &'static str) -> Step {
        self.f32s(BODY_BOUNDS, field)
    }

    fn joint(&mut self, version: u8) -> Step {
        self.variant(1, "unit.joint_type")?;
        self.f32s(PART_KINEMATICS, "unit.proximal")?;
        self.f32s(1, "unit.delta_j")?;
        self.f32s(PART_KINEMATICS, "unit.distal")?;
        self.f32s(RIGID_BODY, "unit.proximal_body")?;
        self.f32s(RIGID_BODY, "unit.distal_body")?;
        self.f32s(DRIVE, "unit.drive")?;
        self.f32s(LIMITS, "limits")?;
        if self.option("elastic")? {
            self.f32s(ELASTICITY, "elastic")?;
        }
        if self.option("bounds")? {
            self.body_bounds("bounds.proximal_body")?;
            self.body_bounds("bounds.distal_body")?;
            self.f32s(DRIVE_BOUNDS, "bounds.drive")?;
        }
        if version >= 2 {
            self.u16("stop.decelerate_ms")?;
            self.f32s(1, "stop.damping")?;
            if self.variant(1, "stop.hold")? == 1 {
                self.f32s(2, "stop.hold.kp_kd")?;
                self.u16("stop.hold.time_ms")?;
            }
        }
        Ok(())
    }

    fn link(&mut self) -> Step {
        self.f32s(LINK_KINEMATICS, "unit.kinematics")?;
        self.f32s(RIGID_BODY, "unit.body")?;
        if self.option("bounds")? {
            self.body_bounds("bounds")?;
        }
        Ok(())
    }

    fn record(&mut self, version: u8) -> Step {
        self.u16("identity.type_id")?;
        self.u32("identity.serial")?;
        self.u16("identity.revision")?;
        self.string(MAX_NAME_LEN, "identity.name")?;
        let units = self.seq_len(MAX_UNITS, "units (count)")?;
        for k in 0..units {
            self.unit = Some(k);
            if self.variant(1, "kind (0 joint, 1 link)")? == 0 {
                self.joint(version)?;
            } else {
                self.link()?;
            }
        }
        self.unit = None;
        const ALT: [&str; MAX_CONNECTORS - 1] = ["alt_outputs[0]", "alt_outputs[1]", "alt_outputs[2]"];
        let alt = self.seq_len(MAX_CONNECTORS - 1, "alt_outputs (count)")?;
        for name in ALT.iter().take(alt) {
            self.f32s(LINK_KINEMATICS, name)?;
        }
        let unused = self.bytes.len() - self.pos;
        if unused > 0 {
            return Err(self.fault(self.pos, "end of record", FaultKind::Trailing { unused }));
        }
        Ok(())
    }
}

/// The first field that the payload of record format `version` (`payload` = the bytes between
/// header and CRC) cannot hold, with offsets counted from the start of the record; `None` if the
/// whole payload reads as a record (then [`super::decode`] of the sealed record succeeds, unless
/// the version is not decodable at all). Total: never panics.
pub fn locate_fault(version: u8, payload: &[u8]) -> Option<PayloadFault> {
    let mut w = Walker { bytes: payload, pos: 0, base: super::HEADER_LEN, unit: None };
    w.record(version).err()
}

#[cfg(test)]
mod tests {
    use super::super::tests::{payload_of, rich_sample};
    use super::super::*;
    use super::*;

    fn sealed(payload: &[u8]) -> std::vec::Vec<u8> {
        let mut v = std::vec![RECORD_VERSION];
        v.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        v.extend_from_slice(payload);
        let crc = RECORD_CRC.checksum(&v);
        v.extend_from_slice(&crc.to_le_bytes());
        v
    }

    /// The walker and the decoder agree on `payload` (sealed as the current version).
    fn agree(payload: &[u8]) -> Result<(), std::string::String> {
        let walked = locate_fault(RECORD_VERSION, payload);
        let decoded = decode(&sealed(payload));
        match (walked, decoded) {
            (None, Ok(_)) | (Some(_), Err(DecodeError::Payload | DecodeError::TrailingBytes { .. })) => Ok(()),
            (w, d) => Err(std::format!("walker {w:?}, decoder {d:?}")),
        }
    }

    #[test]
    fn a_valid_payload_has_no_fault_and_every_mutation_is_judged_as_the_decoder_does() {
        let payload = payload_of(&rich_sample());
        assert_eq!(locate_fault(RECORD_VERSION, &payload), None);
        for p in 0..payload.len() {
            for v in [0x00, 0x01, 0x02, 0x7F, 0x80, 0xFF, payload[p] ^ 0x01, payload[p] ^ 0x80] {
                let mut m = payload.clone();
                m[p] = v;
                agree(&m).unwrap_or_else(|e| panic!("byte {p} = {v:#04x}: {e}"));
            }
        }
    }

    #[test]
    fn faults_name_the_unit_the_field_and_the_value() {
        let payload = payload_of(&rich_sample());
        // Identity: type_id (1 varint byte 7), serial 123456 (3 bytes), revision 2, name "joint".
        assert_eq!(&payload[..1], &[7]);
        let name_at = 1 + 3 + 1;
        assert_eq!(payload[name_at], 5);
        let units_at = name_at + 1 + 5;
        assert_eq!(payload[units_at], 2);
        let unit0 = units_at + 1;
        let mut m = payload.clone();
        m[units_at] = 9;
        let f = locate_fault(RECORD_VERSION, &m).unwrap();
        assert_eq!(
            (f.offset, f.unit, f.field, f.kind),
            (HEADER_LEN + units_at, None, "units (count)", FaultKind::TooLong { len: 9, max: MAX_UNITS })
        );
        let mut m = payload.clone();
        m[name_at] = 30;
        let f = locate_fault(RECORD_VERSION, &m).unwrap();
        assert_eq!((f.field, f.kind), ("identity.name", FaultKind::TooLong { len: 30, max: MAX_NAME_LEN }));
        let mut m = payload.clone();
        m[name_at + 1] = 0xFF;
        assert_eq!(locate_fault(RECORD_VERSION, &m).unwrap().kind, FaultKind::NotUtf8);
        // Unit 0's joint type (after the unit tag).
        let mut m = payload.clone();
        m[unit0 + 1] = 5;
        let f = locate_fault(RECORD_VERSION, &m).unwrap();
        assert_eq!((f.unit, f.field, f.kind), (Some(0), "unit.joint_type", FaultKind::BadTag { value: 5, max: 1 }));
        assert_eq!(
            std::string::ToString::to_string(&f),
            std::format!("unit 0, unit.joint_type at byte {}: tag 5, at most 1 is defined", HEADER_LEN + unit0 + 1)
        );
        // Unit 0's elasticity tag, after 36 + 5 floats.
        let elastic_at = unit0 + 2 + 4 * (36 + LIMITS);
        assert_eq!(payload[elastic_at], 1);
        let mut m = payload.clone();
        m[elastic_at] = 2;
        let f = locate_fault(RECORD_VERSION, &m).unwrap();
        assert_eq!((f.unit, f.field, f.offset), (Some(0), "elastic", HEADER_LEN + elastic_at));
        // Unit 1's tag: second unit starts after unit 0's elastic (9), bounds (185) and stop (6).
        let unit1 = elastic_at + 9 + 185 + 6;
        assert_eq!(payload[unit1], 1);
        let mut m = payload.clone();
        m[unit1] = 3;
        let f = locate_fault(RECORD_VERSION, &m).unwrap();
        assert_eq!((f.unit, f.field), (Some(1), "kind (0 joint, 1 link)"));
        // Cut inside unit 1's body: the group is named.
        let cut = unit1 + 1 + 4 * LINK_KINEMATICS + 3;
        let f = locate_fault(RECORD_VERSION, &payload[..cut]).unwrap();
        assert_eq!(
            (f.unit, f.field, f.kind),
            (Some(1), "unit.body", FaultKind::Truncated { need: 4 * RIGID_BODY - 3 })
        );
        // Trailing bytes.
        let mut m = payload.clone();
        m.extend_from_slice(&[0, 0]);
        assert_eq!(locate_fault(RECORD_VERSION, &m).unwrap().kind, FaultKind::Trailing { unused: 2 });
        // A u16 varint that overflows (3rd byte > 3).
        let mut m = payload.clone();
        m.splice(0..1, [0x80, 0x80, 0x04]);
        assert_eq!(locate_fault(RECORD_VERSION, &m).unwrap().field, "identity.type_id");
        assert!(agree(&m).is_ok());
    }

    proptest::proptest! {
        #[test]
        fn walker_and_decoder_agree_on_edited_payloads(
            edits in proptest::collection::vec((0usize..1000, 0u8..3, proptest::num::u8::ANY), 1..6),
        ) {
            let mut payload = payload_of(&rich_sample());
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
            proptest::prop_assert!(agree(&payload).is_ok(), "{:?}", agree(&payload));
        }

        #[test]
        fn walker_is_total_and_agrees_on_arbitrary_payloads(
            payload in proptest::collection::vec(proptest::num::u8::ANY, 0..400),
        ) {
            proptest::prop_assert!(agree(&payload).is_ok(), "{:?}", agree(&payload));
        }
    }
}
