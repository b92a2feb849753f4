//! Puts memory.x and an empty device.x where cortex-m-rt's link.x finds them, and encodes the self-test's module records
//! (on the host, with the same `modrob-protocol` encoder the tools use) into OUT_DIR.
use protocol::*;
use std::{env, fs, path::PathBuf};

/// Serial number of the self-test module (`SERIAL` in src/selftest.rs).
const SERIAL: u32 = 4711;

/// Stop reaction of the revision-1 record: a braked joint, decelerating for at most 20 ms with
/// 2 N·m·s/rad (`BRAKED` in src/selftest.rs).
const BRAKED: StopReaction<f32> = StopReaction { decelerate_ms: 20, damping: 2.0, hold: Hold::Brake };
/// Stop reaction of the revision-2 record: a brake-less joint, 10 ms deceleration, then a servo
/// hold kp = 100 N·m/rad, kd = 3 N·m·s/rad for T = 50 ms (`HOLD` in src/selftest.rs).
const HOLD: StopReaction<f32> =
    StopReaction { decelerate_ms: 10, damping: 2.0, hold: Hold::Servo { kp: 100.0, kd: 3.0, time_ms: 50 } };

/// A valid revolute joint module: limits 40 N·m / 8 A, σ_m = 3 N·m/A (saturation at 24 N·m).
fn record(revision: u16, mass: f32, stop: StopReaction<f32>) -> ModuleRecord {
    let body = |m: f32| RigidBody {
        mass: m,
        com: [0.0, 0.0, 0.05],
        inertia: Inertia { xx: 0.0125, yy: 0.0125, zz: 0.005, xy: 0.0, xz: 0.0, yz: 0.0 },
    };
    let unit = JointUnit {
        joint_type: JointType::Revolute,
        proximal: PartKinematics { a: 0.0, alpha: 0.0, p: 0.0, n: 0.08, delta: 0.0 },
        delta_j: 0.0,
        distal: PartKinematics { a: 0.0, alpha: -core::f32::consts::FRAC_PI_2, p: 0.05, n: 0.11, delta: 0.0 },
        proximal_body: body(0.9),
        distal_body: body(mass),
        drive: Drive {
            gear_ratio: 64.0,
            torque_constant: 3.0 / 64.0,
            rotor_inertia: 1.3e-5,
            viscous: 0.8,
            coulomb: 1.4,
        },
    };
    let mut r = ModuleRecord {
        identity: Identity {
            type_id: 7,
            serial: SERIAL,
            revision,
            name: heapless::String::try_from("qemu-joint").unwrap(),
        },
        units: heapless::Vec::new(),
        alt_outputs: heapless::Vec::new(),
    };
    r.units
        .push(Unit::Joint {
            unit,
            limits: JointLimits {
                position_min: -2.9,
                position_max: 2.9,
                velocity_max: 2.0,
                torque_max: 40.0,
                current_max: 8.0,
            },
            elastic: None,
            bounds: None,
            stop,
        })
        .unwrap();
    r
}

fn encoded(r: &ModuleRecord) -> Vec<u8> {
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    let n = encode(r, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").unwrap());
    fs::write(out.join("memory.x"), include_bytes!("memory.x")).unwrap();
    // cortex-m-rt's `device` feature: the interrupt vector is ours (src/main.rs, `__INTERRUPTS`),
    // no named device handlers.
    fs::write(out.join("device.x"), "/* no device interrupt handlers */\n").unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    fs::write(out.join("record_rev1.bin"), encoded(&record(1, 2.0, BRAKED))).unwrap();
    fs::write(out.join("record_rev2.bin"), encoded(&record(2, 2.5, HOLD))).unwrap();
    let mut bad = encoded(&record(3, 2.0, BRAKED));
    bad[9] ^= 0x10;
    fs::write(out.join("record_rev3_bad_crc.bin"), bad).unwrap();
    // Provisioning blobs for firmware/ci.sh's first-boot runs (protocol::provision): one carrying
    // the revision-1 record, and the same with one bit of the record flipped (the blob's CRC-32
    // fails). ci.sh finds them by name under the build directory.
    let rev1 = encoded(&record(1, 2.0, BRAKED));
    let mut blob = vec![0u8; protocol::provision::MAX_BLOB_LEN];
    let n = protocol::provision::encode_blob(&rev1, &mut blob).unwrap();
    blob.truncate(n);
    fs::write(out.join("provision_good.blob"), &blob).unwrap();
    blob[protocol::provision::BLOB_HEADER + 5] ^= 0x04;
    fs::write(out.join("provision_corrupt.blob"), &blob).unwrap();
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
}
