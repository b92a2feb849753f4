//! # modrob-firmware
//!
//! The module node that runs on every module MCU: keeps the module record in flash, serves it over
//! CAN, takes part in chain-order discovery and reports its joint every cycle — and never leaves a
//! motor energised when the coordinator goes silent. Generic over small hardware traits so the same
//! code runs on the MCU (`firmware/boards/`), in the emulator (`modrob-sim`) and in unit tests.
//! Never depends on host or sim; `no_std`, no heap, no executor.
//!
//! | module        | content                                                                   |
//! |---------------|---------------------------------------------------------------------------|
//! | [`node`]      | [`Node`]: NMT, heartbeat, emergencies, discovery, record upload, service-mode write, cyclic exchange, drive state machine, command watchdog, saturation and limits |
//! | [`hal`]       | the traits the node needs besides `embedded-can` and `embedded-storage-async`: [`Clock`] (µs), [`JointIo`], [`ChainPort`] (with [`DaisyChain`] over `embedded-hal` pins) |
//! | [`store`]     | [`Store`]: power-loss-safe key-value map (`sequential-storage`) with the keys record / calibration / serial |
//! | [`provision`] | [`provision::first_boot`]: a provisioning blob flashed beside the image becomes the store's record on first boot |
//! | [`ram_flash`] | [`RamFlash`]: a RAM-backed NOR flash for boards without one and for tests |
//!
//! The protocol itself (frames, identifiers, NMT, discovery, transfer, cyclic, timing) lives in
//! [`protocol::can`]; read its guide "Writing a node on top" first.
//!
//! Data flow on a module: flash → [`Store`] → record buffer → upload segments on the bus; command
//! frames → set-point → (next SYNC) saturation → [`JointIo::command`]; [`JointIo::sample`] (at SYNC)
//! → feedback frame (and, for an elastic joint, the motor-feedback frame right after it).
#![no_std]
#![forbid(unsafe_code)]

#[cfg(test)]
extern crate std;

pub mod hal;
pub mod node;
pub mod provision;
pub mod ram_flash;
pub mod store;

pub use hal::{
    Aux, ChainPort, Clock, ControlMode, DaisyChain, DriveFault, FdFrame, JointIo, JointSample, MotorSample, SensorFault,
};
pub use node::{Config, Node, RecordState};
pub use ram_flash::RamFlash;
pub use store::{Calibration, Key, Store, StoreError};

use protocol::{decode, validate, DecodeError, ModuleRecord};

/// Why a module refuses to operate with the record in its flash.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RecordFault {
    /// The bytes are not a record (CRC, version, length, payload).
    Decode(DecodeError),
    /// The record decodes but fails validation; the first problem found.
    Invalid(validate::Problem),
}

/// Decodes and validates the record bytes read from flash at boot.
pub fn load_record(bytes: &[u8]) -> Result<ModuleRecord, RecordFault> {
    let record = decode(bytes).map_err(RecordFault::Decode)?;
    let mut first = None;
    validate::validate_module(&record, None, &mut |p| {
        if first.is_none() {
            first = Some(p)
        }
    });
    match first {
        Some(p) => Err(RecordFault::Invalid(p)),
        None => Ok(record),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::validate::ProblemKind;
    use protocol::*;

    fn record(mass: f32) -> ModuleRecord {
        let body = RigidBody {
            mass,
            com: [0.0, 0.0, 0.1],
            inertia: Inertia { xx: 0.02, yy: 0.02, zz: 0.01, xy: 0.0, xz: 0.0, yz: 0.0 },
        };
        let mut r = ModuleRecord {
            identity: Identity::default(),
            units: protocol::heapless::Vec::new(),
            alt_outputs: protocol::heapless::Vec::new(),
        };
        let _ =
            r.units.push(Unit::Link { unit: LinkUnit { kinematics: LinkKinematics::default(), body }, bounds: None });
        r
    }

    fn encoded(r: &ModuleRecord) -> ([u8; MAX_RECORD_LEN], usize) {
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(r, &mut buf).unwrap();
        (buf, n)
    }

    #[test]
    fn valid_record_loads() {
        let r = record(1.0);
        let (buf, n) = encoded(&r);
        assert_eq!(load_record(&buf[..n]), Ok(r));
    }

    #[test]
    fn corrupt_record_is_refused_as_decode_fault() {
        let (mut buf, n) = encoded(&record(1.0));
        buf[5] ^= 1;
        assert!(matches!(load_record(&buf[..n]), Err(RecordFault::Decode(DecodeError::Crc { .. }))));
    }

    #[test]
    fn physically_invalid_record_is_refused_naming_the_field() {
        let (buf, n) = encoded(&record(-1.0));
        match load_record(&buf[..n]) {
            Err(RecordFault::Invalid(p)) => {
                assert_eq!(p.kind, ProblemKind::NegativeMass);
                assert_eq!(p.unit, Some(0));
            }
            other => panic!("expected an invalid-record fault, got {other:?}"),
        }
    }
}
