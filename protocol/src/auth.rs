//! Authenticated service mode: the challenge–response that unlocks a record write
//! ([`crate::can::transfer`], "Service mode"), and the per-module keys.
//!
//! # Keys
//!
//! Every module holds its own 32-byte *module key*, written into its flash at provisioning and
//! never sent on the bus. The maker derives it from a 32-byte *maker (master) key* with
//! HKDF-SHA256 (RFC 5869, [`module_key`], feature `keygen`):
//!
//! ```text
//! module_key = HKDF-SHA256(salt = "modrob maker key v1" (19 ASCII bytes),
//!                          IKM  = maker key (32 bytes),
//!                          info = serial as u32 little endian (4 bytes),
//!                          L    = 32)
//! ```
//!
//! so a tool that knows the maker key can talk to every module, and a module's key (extracted
//! from one module's flash) opens only that module.
//!
//! # Tag
//!
//! The module's challenge is a 16-byte [`Nonce`]: its persistent challenge counter (u32 LE,
//! incremented and written to flash *before* the nonce is sent) followed by the MCU's 96-bit
//! unique id. The answer is the first [`TAG_LEN`] = 16 bytes of
//!
//! ```text
//! HMAC-SHA256(module_key, "modrob service v1" (17 ASCII bytes) ‖ op (1 byte, AuthOp)
//!                         ‖ serial (u32 LE) ‖ nonce (16 bytes))
//! ```
//!
//! Binding the serial and the operation means a tag computed for another module or another
//! operation never verifies; the nonce is used once. The module compares in constant time
//! ([`verify_tag`]: `hmac`'s `verify_truncated_left`).
use hmac::digest::KeyInit;
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Length of a module key and of a maker key, bytes.
pub const KEY_LEN: usize = 32;
/// Length of the challenge nonce, bytes: counter (4) + unique id (12).
pub const NONCE_LEN: usize = 16;
/// Length of the MCU unique id in the nonce, bytes (96 bits).
pub const UID_LEN: usize = 12;
/// Length of the answer tag, bytes: HMAC-SHA256 truncated to its left-most 128 bits.
pub const TAG_LEN: usize = 16;
/// Domain-separation prefix of the tagged message.
pub const TAG_LABEL: &[u8] = b"modrob service v1";
/// HKDF salt of [`module_key`].
pub const KDF_SALT: &[u8] = b"modrob maker key v1";

/// A 32-byte secret key (maker or module).
pub type Key = [u8; KEY_LEN];

/// The persistent operation a challenge is for; the tag covers it, so an answer for one
/// operation never unlocks another. Only record writes can be unlocked over the bus today
/// (calibration and serial are written by the factory path, never over the bus).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum AuthOp {
    /// Unlock service mode for a record download and commit.
    RecordWrite = 1,
}

impl AuthOp {
    /// The operation with wire value `v`, `None` if unknown.
    pub fn from_u8(v: u8) -> Option<AuthOp> {
        match v {
            1 => Some(AuthOp::RecordWrite),
            _ => None,
        }
    }
}

/// A challenge nonce: `counter` (u32 LE) ‖ `uid` (96 bits).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Nonce(pub [u8; NONCE_LEN]);

impl Nonce {
    /// The nonce of challenge number `counter` of the MCU with unique id `uid`.
    pub fn new(counter: u32, uid: &[u8; UID_LEN]) -> Nonce {
        let mut n = [0u8; NONCE_LEN];
        n[..4].copy_from_slice(&counter.to_le_bytes());
        n[4..].copy_from_slice(uid);
        Nonce(n)
    }
    /// The challenge counter in it.
    pub fn counter(&self) -> u32 {
        u32::from_le_bytes([self.0[0], self.0[1], self.0[2], self.0[3]])
    }
}

fn mac(key: &Key, nonce: &Nonce, serial: u32, op: AuthOp) -> Hmac<Sha256> {
    // RFC 2104: a key shorter than the 64-byte block is zero-padded to it, so the block-sized
    // (infallible) constructor with the padded key is HMAC with `key`.
    let mut block = [0u8; 64];
    block[..KEY_LEN].copy_from_slice(key);
    let mut m = <Hmac<Sha256> as KeyInit>::new(&block.into());
    m.update(TAG_LABEL);
    m.update(&[op as u8]);
    m.update(&serial.to_le_bytes());
    m.update(&nonce.0);
    m
}

/// The answer tag of module `serial` with key `key` to `nonce` for `op` (module docs, "Tag").
pub fn tag(key: &Key, nonce: &Nonce, serial: u32, op: AuthOp) -> [u8; TAG_LEN] {
    let full = mac(key, nonce, serial, op).finalize().into_bytes();
    let mut t = [0u8; TAG_LEN];
    t.copy_from_slice(&full[..TAG_LEN]);
    t
}

/// Whether `answer` is the tag of (`key`, `nonce`, `serial`, `op`); constant time in the tag
/// bytes. An answer of another length than [`TAG_LEN`] is refused.
pub fn verify_tag(key: &Key, nonce: &Nonce, serial: u32, op: AuthOp, answer: &[u8]) -> bool {
    answer.len() == TAG_LEN && mac(key, nonce, serial, op).verify_truncated_left(answer).is_ok()
}

/// The module key of module `serial` under maker key `maker` (module docs, "Keys").
#[cfg(feature = "keygen")]
pub fn module_key(maker: &Key, serial: u32) -> Key {
    let hk = hkdf::Hkdf::<Sha256>::new(Some(KDF_SALT), maker);
    let mut okm = [0u8; KEY_LEN];
    // 32 bytes ≤ 255 · 32: `expand` cannot fail.
    if hk.expand(&serial.to_le_bytes(), &mut okm).is_err() {
        okm = [0; KEY_LEN];
    }
    okm
}

/// HKDF `info` of [`signing_seed`]: longer than the 4-byte serial `info` of every module key, so
/// the two derivations never collide.
pub const SIGNING_INFO: &[u8] = b"modrob record signing key v1";

/// The 32-byte Ed25519 seed the maker signs records with ([`crate::record::signature`]), derived
/// from the maker key like the module keys:
/// `HKDF-SHA256(salt = KDF_SALT, IKM = maker key, info = SIGNING_INFO, L = 32)`. The maker
/// publishes the matching public key (`modrob record public-key`) for coordinators to trust.
#[cfg(feature = "keygen")]
pub fn signing_seed(maker: &Key) -> Key {
    let hk = hkdf::Hkdf::<Sha256>::new(Some(KDF_SALT), maker);
    let mut okm = [0u8; KEY_LEN];
    if hk.expand(SIGNING_INFO, &mut okm).is_err() {
        okm = [0; KEY_LEN];
    }
    okm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "keygen")]
    #[test]
    fn the_signing_seed_is_hkdf_with_its_own_info_and_differs_from_every_module_key() {
        let maker = [3u8; 32];
        let mut want = [0u8; 32];
        hkdf::Hkdf::<Sha256>::new(Some(b"modrob maker key v1"), &maker)
            .expand(b"modrob record signing key v1", &mut want)
            .unwrap();
        assert_eq!(signing_seed(&maker), want);
        assert_ne!(signing_seed(&maker), signing_seed(&[4u8; 32]));
        for serial in [0, 1, 7, u32::MAX] {
            assert_ne!(signing_seed(&maker), module_key(&maker, serial));
        }
    }

    #[test]
    fn tag_matches_hmac_sha256_of_the_documented_message() {
        // RFC 4231 test case 2 checks the HMAC itself: key "Jefe", data "what do ya want for nothing?".
        let mut m = <Hmac<Sha256> as Mac>::new_from_slice(b"Jefe").unwrap();
        m.update(b"what do ya want for nothing?");
        let out = m.finalize().into_bytes();
        assert_eq!(out[..4], [0x5b, 0xdc, 0xc1, 0x46]);
        // The tag is the left 16 bytes of the HMAC over label ‖ op ‖ serial ‖ nonce.
        let key = [7u8; 32];
        let nonce = Nonce::new(5, &[9; 12]);
        let mut m = <Hmac<Sha256> as Mac>::new_from_slice(&key).unwrap();
        let mut msg = std::vec::Vec::new();
        msg.extend_from_slice(b"modrob service v1");
        msg.push(1);
        msg.extend_from_slice(&42u32.to_le_bytes());
        msg.extend_from_slice(&nonce.0);
        m.update(&msg);
        let full = m.finalize().into_bytes();
        assert_eq!(tag(&key, &nonce, 42, AuthOp::RecordWrite)[..], full[..16]);
        assert_eq!(nonce.counter(), 5);
    }

    #[test]
    fn a_tag_verifies_only_for_its_key_nonce_serial_and_length() {
        let key = [1u8; 32];
        let n = Nonce::new(1, &[2; 12]);
        let t = tag(&key, &n, 10, AuthOp::RecordWrite);
        assert!(verify_tag(&key, &n, 10, AuthOp::RecordWrite, &t));
        assert!(!verify_tag(&[2u8; 32], &n, 10, AuthOp::RecordWrite, &t), "other key");
        assert!(!verify_tag(&key, &Nonce::new(2, &[2; 12]), 10, AuthOp::RecordWrite, &t), "other nonce");
        assert!(!verify_tag(&key, &n, 11, AuthOp::RecordWrite, &t), "other serial");
        assert!(!verify_tag(&key, &n, 10, AuthOp::RecordWrite, &t[..8]), "truncated answer");
        let mut bad = t;
        bad[15] ^= 1;
        assert!(!verify_tag(&key, &n, 10, AuthOp::RecordWrite, &bad));
    }

    #[cfg(feature = "keygen")]
    #[test]
    fn module_keys_are_hkdf_of_the_maker_key_per_serial() {
        // RFC 5869 A.1 checks the HKDF itself.
        let ikm = [0x0bu8; 22];
        let salt: std::vec::Vec<u8> = (0u8..=0x0c).collect();
        let info: std::vec::Vec<u8> = (0xf0u8..=0xf9).collect();
        let mut okm = [0u8; 42];
        hkdf::Hkdf::<Sha256>::new(Some(&salt), &ikm).expand(&info, &mut okm).unwrap();
        assert_eq!(okm[..4], [0x3c, 0xb2, 0x5f, 0x25]);
        let maker = [3u8; 32];
        let mut want = [0u8; 32];
        hkdf::Hkdf::<Sha256>::new(Some(b"modrob maker key v1"), &maker).expand(&7u32.to_le_bytes(), &mut want).unwrap();
        assert_eq!(module_key(&maker, 7), want);
        assert_ne!(module_key(&maker, 7), module_key(&maker, 8));
        assert_ne!(module_key(&maker, 7), module_key(&[4u8; 32], 7));
    }
}
