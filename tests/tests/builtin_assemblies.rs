//! Every built-in assembly, end to end without the bus: its modules' data survive the wire record
//! (f32, CRC) and the firmware's boot check, and the host's synthesized model agrees with the
//! emulator's plant — which is built straight from the module chain, never from the D-H table —
//! on the tool pose and on every joint axis at random joint positions.

use modrob::model::catalog::{builtin_assemblies, load_assembly};
use modrob::model::kinematics::dh_frames;
use modrob::model::synthesis::synthesize;
use protocol::{decode, encode, MAX_RECORD_LEN};
use sim::plant::{Plant, PlantOptions};

/// Deterministic pseudo-random joint positions in [−2, 2).
fn positions(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 4.0 - 2.0
        })
        .collect()
}

#[test]
fn builtin_module_records_survive_the_wire_and_the_firmware_boot_check() {
    for info in builtin_assemblies() {
        let loaded = load_assembly(&info.name, None).unwrap();
        for (k, m) in loaded.modules.iter().enumerate() {
            let record = m.data.to_f32();
            let mut buf = [0u8; MAX_RECORD_LEN];
            let n = encode(&record, &mut buf).unwrap_or_else(|e| panic!("{} module {k}: {e}", info.name));
            assert_eq!(decode(&buf[..n]).unwrap(), record, "{} module {k}", info.name);
            firmware::load_record(&buf[..n]).unwrap_or_else(|e| panic!("{} module {k}: {e:?}", info.name));
        }
    }
}

#[test]
fn host_model_and_plant_agree_on_every_builtin_assembly() {
    for info in builtin_assemblies() {
        let loaded = load_assembly(&info.name, None).unwrap();
        let model = synthesize(&loaded.modules).unwrap().model;
        let chain: Vec<_> = loaded.modules.iter().map(|m| (m.data.clone(), m.connector)).collect();
        let plant = Plant::from_modules(&chain, PlantOptions::default()).unwrap();
        assert_eq!(plant.dof(), model.dof(), "{}", info.name);
        for seed in 0..20 {
            let q = positions(model.dof(), seed);
            let frames = dh_frames(&model, &q);
            let host_tool = frames.tool(&model).to_homogeneous();
            let plant_tool = plant.output_pose(&q).to_homogeneous();
            assert!(
                (host_tool - plant_tool).amax() < 1e-9,
                "{} at {q:?}: tool poses differ by {}",
                info.name,
                (host_tool - plant_tool).amax()
            );
            for k in 0..model.dof() {
                let (point, axis) = plant.joint_axis(&q, k);
                let f = frames.frames[k];
                let z = f.rotation * nalgebra::Vector3::z();
                assert!((z - axis).norm() < 1e-9, "{} joint {}: axis", info.name, k + 1);
                assert!(
                    (point - f.translation.vector).cross(&z).norm() < 1e-9,
                    "{} joint {}: axis position",
                    info.name,
                    k + 1
                );
            }
        }
    }
}
