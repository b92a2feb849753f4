//! The provisioning blob: a module's record, flashed beside the firmware image at an address the
//! board documents, that the node moves into its store on first boot (issue 14: "first boot from
//! an image") and ignores once its store holds a record.
//!
//! Layout (little endian), [`BLOB_HEADER`] + record + [`BLOB_TRAILER`] bytes:
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 4 | magic `MRPV` ([`BLOB_MAGIC`]) |
//! | 4 | 2 | blob format version ([`BLOB_VERSION`] = 1) |
//! | 6 | 2 | record length L, bytes (1 ..= [`MAX_RECORD_LEN`]) |
//! | 8 | L | the record exactly as the store keeps it ([`crate::record`]: header, postcard payload, CRC-32) |
//! | 8 + L | 4 | CRC-32 ([`RECORD_CRC`]) over bytes 0 .. 8 + L |
//!
//! Flash that was never programmed reads all 0xFF (NOR) or, under QEMU, all 0x00: both are
//! [`BlobError::Empty`] — "no blob", not an error. Anything else that is not a whole, intact blob
//! carrying a record that decodes is refused with the reason; [`parse_blob`] is total.

use crate::record::{decode, DecodeError, MAX_RECORD_LEN, RECORD_CRC};

/// First four bytes of a blob.
pub const BLOB_MAGIC: [u8; 4] = *b"MRPV";
/// The format this crate writes and reads.
pub const BLOB_VERSION: u16 = 1;
/// Magic, version and length, bytes.
pub const BLOB_HEADER: usize = 8;
/// The CRC-32 at the end, bytes.
pub const BLOB_TRAILER: usize = 4;
/// The largest blob, bytes.
pub const MAX_BLOB_LEN: usize = BLOB_HEADER + MAX_RECORD_LEN + BLOB_TRAILER;

/// A parsed blob: the record bytes inside it (decoded once to check them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blob<'a> {
    /// The record, as the store keeps it.
    pub record: &'a [u8],
    /// Its serial number (identity).
    pub serial: u32,
}

/// Why bytes are not a usable blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobError {
    /// Erased or never-programmed flash (the first [`BLOB_HEADER`] bytes all 0xFF or all 0x00).
    Empty,
    /// Not the magic `MRPV`.
    Magic,
    /// A blob format this firmware does not know.
    Version(u16),
    /// The record length field is 0 or above [`MAX_RECORD_LEN`], or the bytes end before the blob.
    Length {
        /// The length field.
        record_len: u16,
        /// Bytes available after the header.
        available: usize,
    },
    /// The blob's CRC-32 does not match its contents (a corrupt or truncated image).
    Crc {
        /// CRC-32 stored in the blob.
        stored: u32,
        /// CRC-32 of the bytes.
        computed: u32,
    },
    /// The record inside does not decode.
    Record(DecodeError),
    /// The output buffer of [`encode_blob`] is too small, or the record too long.
    Capacity {
        /// Bytes needed.
        needed: usize,
    },
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BlobError::Empty => write!(f, "no blob (erased flash)"),
            BlobError::Magic => write!(f, "bytes 0..4: not the magic \"MRPV\""),
            BlobError::Version(v) => write!(f, "bytes 4..6: blob version {v}, this firmware reads {BLOB_VERSION}"),
            BlobError::Length { record_len, available } => write!(
                f,
                "bytes 6..8: record length {record_len} (1..={MAX_RECORD_LEN}) with {available} bytes after the header"
            ),
            BlobError::Crc { stored, computed } => {
                write!(f, "blob CRC-32 {stored:#010x} stored, {computed:#010x} computed (corrupt image)")
            }
            BlobError::Record(e) => write!(f, "the record inside: {e:?}"),
            BlobError::Capacity { needed } => write!(f, "needs {needed} bytes"),
        }
    }
}

/// Parses and checks a blob at the start of `bytes` (trailing bytes after it are ignored: the
/// board reads a whole flash region).
pub fn parse_blob(bytes: &[u8]) -> Result<Blob<'_>, BlobError> {
    let head = bytes.get(..BLOB_HEADER).ok_or(BlobError::Empty)?;
    if head.iter().all(|b| *b == 0xFF) || head.iter().all(|b| *b == 0) {
        return Err(BlobError::Empty);
    }
    if head[..4] != BLOB_MAGIC {
        return Err(BlobError::Magic);
    }
    let version = u16::from_le_bytes([head[4], head[5]]);
    if version != BLOB_VERSION {
        return Err(BlobError::Version(version));
    }
    let record_len = u16::from_le_bytes([head[6], head[7]]);
    let len = record_len as usize;
    let available = bytes.len() - BLOB_HEADER;
    if len == 0 || len > MAX_RECORD_LEN || available < len + BLOB_TRAILER {
        return Err(BlobError::Length { record_len, available });
    }
    let end = BLOB_HEADER + len;
    let t = &bytes[end..end + BLOB_TRAILER];
    let stored = u32::from_le_bytes([t[0], t[1], t[2], t[3]]);
    let computed = RECORD_CRC.checksum(&bytes[..end]);
    if stored != computed {
        return Err(BlobError::Crc { stored, computed });
    }
    let record = &bytes[BLOB_HEADER..end];
    let serial = decode(record).map_err(BlobError::Record)?.identity.serial;
    Ok(Blob { record, serial })
}

/// Writes the blob of `record` (encoded record bytes, [`crate::encode`]) into `out`; returns its
/// length. Checks that the record decodes, so that no tool writes a blob the node would refuse.
pub fn encode_blob(record: &[u8], out: &mut [u8]) -> Result<usize, BlobError> {
    if record.is_empty() || record.len() > MAX_RECORD_LEN {
        return Err(BlobError::Length {
            record_len: record.len().min(u16::MAX as usize) as u16,
            available: record.len(),
        });
    }
    decode(record).map_err(BlobError::Record)?;
    let n = BLOB_HEADER + record.len() + BLOB_TRAILER;
    let out = out.get_mut(..n).ok_or(BlobError::Capacity { needed: n })?;
    out[..4].copy_from_slice(&BLOB_MAGIC);
    out[4..6].copy_from_slice(&BLOB_VERSION.to_le_bytes());
    out[6..8].copy_from_slice(&(record.len() as u16).to_le_bytes());
    out[BLOB_HEADER..BLOB_HEADER + record.len()].copy_from_slice(record);
    let crc = RECORD_CRC.checksum(&out[..BLOB_HEADER + record.len()]);
    out[BLOB_HEADER + record.len()..].copy_from_slice(&crc.to_le_bytes());
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn blob_of(rec: &crate::ModuleRecord) -> (heapless::Vec<u8, MAX_RECORD_LEN>, [u8; MAX_BLOB_LEN], usize) {
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = crate::encode(rec, &mut buf).unwrap();
        let record = heapless::Vec::from_slice(&buf[..n]).unwrap();
        let mut out = [0u8; MAX_BLOB_LEN];
        let len = encode_blob(&record, &mut out).unwrap();
        (record, out, len)
    }

    proptest! {
        /// Round trip, and every single-byte corruption of a blob is refused (never parsed as a
        /// different record): the CRC-32 catches every burst error up to 32 bits.
        #[test]
        fn blobs_round_trip_and_every_byte_flip_is_refused(serial in any::<u32>(), at in any::<prop::sample::Index>(), bit in 0u8..8) {
            let mut rec = crate::record::tests::rich_sample();
            rec.identity.serial = serial;
            let (record, out, len) = blob_of(&rec);
            let b = parse_blob(&out[..len]).unwrap();
            prop_assert_eq!(b.record, &record[..]);
            prop_assert_eq!(b.serial, rec.identity.serial);
            // Trailing erased flash after the blob is ignored.
            let mut region = [0xFFu8; MAX_BLOB_LEN + 64];
            region[..len].copy_from_slice(&out[..len]);
            prop_assert_eq!(parse_blob(&region).unwrap().record, &record[..]);
            let mut bad = out;
            bad[at.index(len)] ^= 1 << bit;
            prop_assert!(parse_blob(&bad[..len]).is_err());
            // Truncated anywhere: refused.
            prop_assert!(parse_blob(&out[..at.index(len)]).is_err());
        }

        /// Arbitrary bytes never panic.
        #[test]
        fn arbitrary_bytes_are_refused_without_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
            let _ = parse_blob(&bytes);
        }
    }

    #[test]
    fn erased_flash_is_empty_and_errors_name_the_field() {
        assert_eq!(parse_blob(&[0xFF; 64]), Err(BlobError::Empty));
        assert_eq!(parse_blob(&[0; 64]), Err(BlobError::Empty));
        assert_eq!(parse_blob(&[]), Err(BlobError::Empty));
        let mut b = [0u8; 64];
        b[..4].copy_from_slice(b"MRPX");
        assert_eq!(parse_blob(&b), Err(BlobError::Magic));
        b[..4].copy_from_slice(&BLOB_MAGIC);
        b[4] = 2;
        assert_eq!(parse_blob(&b), Err(BlobError::Version(2)));
        b[4] = 1;
        b[6] = 100;
        assert_eq!(parse_blob(&b), Err(BlobError::Length { record_len: 100, available: 56 }));
        let mut s = heapless::String::<128>::new();
        core::fmt::write(&mut s, format_args!("{}", parse_blob(&b).unwrap_err())).unwrap();
        assert!(s.starts_with("bytes 6..8: record length 100"), "{s}");
        // A blob whose record is garbage but whose CRC is right: the record is refused.
        let mut g = [0u8; 20];
        g[..4].copy_from_slice(&BLOB_MAGIC);
        g[4] = 1;
        g[6] = 8;
        g[8..16].copy_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
        let crc = RECORD_CRC.checksum(&g[..16]);
        g[16..].copy_from_slice(&crc.to_le_bytes());
        assert!(matches!(parse_blob(&g), Err(BlobError::Record(_))));
        assert!(matches!(encode_blob(&[1, 2, 3], &mut [0; 64]), Err(BlobError::Record(_))));
    }
}
