//! Record authenticity: the maker's Ed25519 signature that follows a record envelope.
//!
//! A module's controller is generated from its record, so a record must come from the module's
//! maker. The maker signs every record when it is encoded; the stored (and uploaded) bytes are the
//! record envelope ([`super::encode`]) followed by one signature block:
//!
//! | offset | size | content                                                    |
//! |--------|------|------------------------------------------------------------|
//! | 0      | 2    | magic `"SG"` ([`SIGNATURE_MAGIC`])                         |
//! | 2      | 1    | signature format version, [`SIGNATURE_VERSION`]            |
//! | 3      | 8    | key id: the first 8 bytes of SHA-256(maker public key)     |
//! | 11     | 64   | Ed25519 signature (RFC 8032) over the [`signed_digest`]    |
//!
//! The signed message is a 32-byte digest `SHA-256("modrob record v1" ‖ envelope)`: the envelope
//! covers the whole record (its serial included, so a signed record cannot be moved to another
//! module), the label separates it from anything else the maker signs, and the fixed size lets a
//! no-alloc signer sign without buffering. The key id only picks the key to verify with; it proves
//! nothing by itself.
//!
//! Only the coordinator verifies (a module serves whatever its flash holds; the firmware never
//! links the signature code, feature `sign`). An unsigned envelope still decodes ([`super::decode`]
//! accepts both forms): whether an unsigned record is acceptable is the coordinator's decision.
//!
//! The maker's signing key is derived from the maker key by HKDF, like the module keys
//! ([`crate::auth::signing_seed`], feature `keygen`), so a maker keeps one secret.
use super::{DecodeError, CRC_LEN, HEADER_LEN};
use sha2::{Digest, Sha256};

/// First two bytes of a signature block.
pub const SIGNATURE_MAGIC: [u8; 2] = *b"SG";
/// Signature block format version written by this crate.
pub const SIGNATURE_VERSION: u8 = 1;
/// Bytes of a key id.
pub const KEY_ID_LEN: usize = 8;
/// Bytes of an Ed25519 signature.
pub const SIGNATURE_LEN: usize = 64;
/// Bytes of a whole signature block.
pub const SIGNATURE_BLOCK_LEN: usize = 2 + 1 + KEY_ID_LEN + SIGNATURE_LEN;
/// Domain-separation label of the signed digest.
pub const SIGNATURE_LABEL: &[u8] = b"modrob record v1";

/// The identifier of a maker's public key: the first 8 bytes of its SHA-256.
pub type KeyId = [u8; KEY_ID_LEN];

/// A parsed signature block (not yet verified).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SignatureBlock {
    /// Which maker key signed (see [`key_id`]).
    pub key_id: KeyId,
    /// The Ed25519 signature of [`signed_digest`] of the envelope.
    pub signature: [u8; SIGNATURE_LEN],
}

impl SignatureBlock {
    /// Parses exactly [`SIGNATURE_BLOCK_LEN`] bytes; `None` for a wrong length, magic or version.
    pub fn parse(bytes: &[u8]) -> Option<SignatureBlock> {
        if bytes.len() != SIGNATURE_BLOCK_LEN || bytes[..2] != SIGNATURE_MAGIC || bytes[2] != SIGNATURE_VERSION {
            return None;
        }
        let mut key_id = [0u8; KEY_ID_LEN];
        key_id.copy_from_slice(&bytes[3..3 + KEY_ID_LEN]);
        let mut signature = [0u8; SIGNATURE_LEN];
        signature.copy_from_slice(&bytes[3 + KEY_ID_LEN..]);
        Some(SignatureBlock { key_id, signature })
    }

    /// The block's bytes.
    pub fn to_bytes(&self) -> [u8; SIGNATURE_BLOCK_LEN] {
        let mut out = [0u8; SIGNATURE_BLOCK_LEN];
        out[..2].copy_from_slice(&SIGNATURE_MAGIC);
        out[2] = SIGNATURE_VERSION;
        out[3..3 + KEY_ID_LEN].copy_from_slice(&self.key_id);
        out[3 + KEY_ID_LEN..].copy_from_slice(&self.signature);
        out
    }
}

/// Splits stored record bytes into the envelope and its signature block, if any. Total: the
/// envelope's own length field decides where it ends; exactly [`SIGNATURE_BLOCK_LEN`] more bytes
/// must be a well-formed block ([`DecodeError::SignatureBlock`] otherwise), any other count is a
/// [`DecodeError::LengthMismatch`]. The envelope itself is not checked here ([`super::decode`]).
pub fn split(bytes: &[u8]) -> Result<(&[u8], Option<SignatureBlock>), DecodeError> {
    if bytes.len() < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::TooShort { len: bytes.len() });
    }
    let declared = u16::from_le_bytes([bytes[1], bytes[2]]) as usize;
    let envelope = HEADER_LEN + declared + CRC_LEN;
    if bytes.len() == envelope {
        return Ok((bytes, None));
    }
    if bytes.len() == envelope + SIGNATURE_BLOCK_LEN {
        let block = SignatureBlock::parse(&bytes[envelope..]).ok_or(DecodeError::SignatureBlock)?;
        return Ok((&bytes[..envelope], Some(block)));
    }
    Err(DecodeError::LengthMismatch { declared, available: bytes.len() - HEADER_LEN - CRC_LEN })
}

/// The 32-byte message a maker signs for `envelope`: `SHA-256(SIGNATURE_LABEL ‖ envelope)`.
pub fn signed_digest(envelope: &[u8]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(SIGNATURE_LABEL);
    h.update(envelope);
    h.finalize().into()
}

/// The key id of an Ed25519 public key: the first [`KEY_ID_LEN`] bytes of its SHA-256.
pub fn key_id(public_key: &[u8; 32]) -> KeyId {
    let d: [u8; 32] = Sha256::digest(public_key).into();
    let mut id = [0u8; KEY_ID_LEN];
    id.copy_from_slice(&d[..KEY_ID_LEN]);
    id
}

/// The Ed25519 public key of the signing key with 32-byte `seed` (RFC 8032 §5.1.5).
#[cfg(feature = "sign")]
pub fn public_key(seed: &[u8; 32]) -> [u8; 32] {
    ed25519_dalek::SigningKey::from_bytes(seed).verifying_key().to_bytes()
}

/// Whether `key` is an Ed25519 public key (a valid curve point encoding).
#[cfg(feature = "sign")]
pub fn is_public_key(key: &[u8; 32]) -> bool {
    ed25519_dalek::VerifyingKey::from_bytes(key).is_ok()
}

/// Signs `envelope` with the Ed25519 key of `seed`: the block to append to it.
#[cfg(feature = "sign")]
pub fn sign(seed: &[u8; 32], envelope: &[u8]) -> SignatureBlock {
    use ed25519_dalek::Signer;
    let key = ed25519_dalek::SigningKey::from_bytes(seed);
    let signature = key.sign(&signed_digest(envelope)).to_bytes();
    SignatureBlock { key_id: key_id(&key.verifying_key().to_bytes()), signature }
}

/// Whether `block` is a valid signature of `envelope` by `public_key`: the key id must match
/// and the signature verify under RFC 8032's strict rules (`verify_strict`: no small-order keys,
/// no malleable signatures). `false` also for a public key that is not a curve point.
#[cfg(feature = "sign")]
pub fn verify(public_key: &[u8; 32], envelope: &[u8], block: &SignatureBlock) -> bool {
    if block.key_id != key_id(public_key) {
        return false;
    }
    let Ok(key) = ed25519_dalek::VerifyingKey::from_bytes(public_key) else {
        return false;
    };
    let sig = ed25519_dalek::Signature::from_bytes(&block.signature);
    key.verify_strict(&signed_digest(envelope), &sig).is_ok()
}

/// Appends `block` to the `len`-byte envelope at the start of `buf`, returning the new length;
/// `None` if `buf` is too short.
pub fn append(buf: &mut [u8], len: usize, block: &SignatureBlock) -> Option<usize> {
    let end = len.checked_add(SIGNATURE_BLOCK_LEN)?;
    buf.get_mut(len..end)?.copy_from_slice(&block.to_bytes());
    Some(end)
}

#[cfg(all(test, feature = "sign"))]
mod tests {
    use super::*;
    use crate::{encode, ModuleRecord, MAX_RECORD_LEN};
    use proptest::prelude::*;

    fn envelope() -> ([u8; MAX_RECORD_LEN], usize) {
        let rec = ModuleRecord {
            identity: crate::Identity { serial: 42, ..Default::default() },
            units: Default::default(),
            alt_outputs: Default::default(),
        };
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&rec, &mut buf).unwrap();
        (buf, n)
    }

    #[test]
    fn rfc8032_test_vector_1_public_key() {
        // RFC 8032 §7.1 TEST 1: the public key of this secret key.
        let seed = hex32("9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60");
        assert_eq!(public_key(&seed), hex32("d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a"));
    }

    fn hex32(s: &str) -> [u8; 32] {
        let mut out = [0u8; 32];
        for (i, b) in out.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap();
        }
        out
    }

    #[test]
    fn signed_record_splits_verifies_and_still_decodes() {
        let (mut buf, n) = envelope();
        let seed = [7u8; 32];
        let block = sign(&seed, &buf[..n]);
        let total = append(&mut buf, n, &block).unwrap();
        let (env, got) = split(&buf[..total]).unwrap();
        assert_eq!(env, &buf[..n]);
        assert_eq!(got, Some(block));
        assert!(verify(&public_key(&seed), env, &block));
        assert!(!verify(&public_key(&[8u8; 32]), env, &block), "another maker's key");
        assert_eq!(crate::decode(&buf[..total]).unwrap().identity.serial, 42);
        assert_eq!(split(&buf[..n]).unwrap(), (&buf[..n], None));
    }

    #[test]
    fn a_malformed_block_or_a_wrong_length_is_an_error() {
        let (mut buf, n) = envelope();
        let block = sign(&[1u8; 32], &buf[..n]);
        let total = append(&mut buf, n, &block).unwrap();
        buf[n] = b'X';
        assert_eq!(split(&buf[..total]), Err(DecodeError::SignatureBlock));
        assert_eq!(crate::decode(&buf[..total]), Err(DecodeError::SignatureBlock));
        buf[n] = b'S';
        buf[n + 2] = 9;
        assert_eq!(split(&buf[..total]), Err(DecodeError::SignatureBlock));
        assert!(matches!(split(&buf[..total - 1]), Err(DecodeError::LengthMismatch { .. })));
        assert!(matches!(split(&buf[..n + 1]), Err(DecodeError::LengthMismatch { .. })));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Any single-bit change of the envelope or of the signature fails verification; a change
        /// of the key id too.
        #[test]
        fn every_bit_flip_fails_verification(bit in 0usize..((MAX_RECORD_LEN) * 8), seed in any::<[u8; 32]>()) {
            let (mut buf, n) = envelope();
            let block = sign(&seed, &buf[..n]);
            let total = append(&mut buf, n, &block).unwrap();
            let bit = bit % ((total - 3) * 8);
            // Flip a bit past the magic and version (those make the block unparseable instead).
            let byte = if bit / 8 < n { bit / 8 } else { bit / 8 + 3 };
            buf[byte] ^= 1 << (bit % 8);
            let block = SignatureBlock::parse(&buf[n..total]).unwrap();
            prop_assert!(!verify(&public_key(&seed), &buf[..n], &block));
        }

        /// `split` is total and never reads past the bytes it was given.
        #[test]
        fn split_is_total(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = split(&bytes);
        }
    }
}

#[cfg(test)]
mod budget {
    use super::SIGNATURE_BLOCK_LEN;
    use crate::record::sizes;
    use crate::{MAX_CONNECTORS, MAX_NAME_LEN, MAX_RECORD_LEN, MAX_UNITS};

    /// The largest record there can be — the longest name, the most units, each a joint with
    /// elasticity, bounds and the longest servo hold, every extra output connector — still fits
    /// [`MAX_RECORD_LEN`] with its signature block (so a module's buffers hold any signed record).
    #[test]
    fn the_largest_signed_record_fits_max_record_len() {
        let joint = 1
            + sizes::joint_unit()
            + sizes::joint_limits()
            + sizes::elasticity()
            + sizes::joint_bounds()
            + sizes::stop_servo(u16::MAX);
        let link = 1 + sizes::link_unit() + sizes::link_bounds();
        let largest = sizes::identity(MAX_NAME_LEN)
            + 1
            + MAX_UNITS * joint.max(link)
            + 1
            + (MAX_CONNECTORS - 1) * sizes::alt_output()
            + sizes::envelope();
        assert!(
            largest + SIGNATURE_BLOCK_LEN <= MAX_RECORD_LEN,
            "{largest} + {SIGNATURE_BLOCK_LEN} > {MAX_RECORD_LEN}"
        );
    }
}
