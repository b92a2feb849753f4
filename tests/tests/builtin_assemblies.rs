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

/// The truth an IA law's \[Φ\] is checked against on the emulator (`modrob run`'s
/// `enclosure_rate`, `coordinator::bus::true_model`) is the plant's: on every rigid built-in
/// assembly with the realistic reality gap and a box payload off the tool axis, the host's
/// Newton-Euler torque of that model (friction left out) equals the plant's spatial RNEA, and the
/// records alone do not — so a payload in the wrong frame, a drive truth on the wrong joint or a
/// part left unperturbed fails here.
#[test]
fn the_emulators_true_model_has_the_plants_dynamics() {
    use modrob::dynamics::{nea, DynModel};
    use modrob::model::ModuleInstance;
    let payload = sim::plant::arms::box_body(1.2, [0.02, -0.03, 0.05], [0.08, 0.05, 0.1]);
    let mut checked = 0;
    for info in builtin_assemblies() {
        let loaded = load_assembly(&info.name, None).unwrap();
        if loaded
            .modules
            .iter()
            .any(|m| m.data.units.iter().any(|u| matches!(u, protocol::Unit::Joint { elastic: Some(_), .. })))
        {
            continue; // the plant's RNEA leaves the rotor of an elastic joint out
        }
        let options = sim::reality::RealityGap::seeded(7)
            .apply(PlantOptions { payload: Some(payload), ..PlantOptions::default() });
        let chain: Vec<_> = loaded.modules.iter().map(|m| (m.data.clone(), m.connector)).collect();
        let plant = Plant::from_modules(&chain, options.clone()).unwrap();
        let records: Vec<ModuleInstance> = loaded.modules.clone();
        let no_friction = |mut dm: DynModel| {
            for i in 0..dm.dof() {
                let mut p = dm.links()[i];
                (p.viscous, p.coulomb) = (0.0, 0.0);
                dm.set_link_params(i, p);
            }
            dm
        };
        let truth = no_friction(modrob::coordinator::bus::true_model(&records, &options).unwrap());
        let nominal = no_friction(DynModel::new(&synthesize(&records).unwrap().model));
        let n = truth.dof();
        let mut worst_nominal = 0.0f64;
        for seed in 0..10 {
            let (q, qd, qdd) = (positions(n, seed), positions(n, seed + 100), positions(n, seed + 200));
            let want = plant.inverse_dynamics(&q, &qd, &qdd);
            let (mut got, mut nom) = (vec![0.0; n], vec![0.0; n]);
            nea(&truth, &q, &qd, &qdd, &mut got);
            nea(&nominal, &q, &qd, &qdd, &mut nom);
            for k in 0..n {
                let tol = 1e-9 * (1.0 + want[k].abs());
                assert!(
                    (got[k] - want[k]).abs() < tol,
                    "{} joint {}: truth {} plant {}",
                    info.name,
                    k + 1,
                    got[k],
                    want[k]
                );
                worst_nominal = worst_nominal.max((nom[k] - want[k]).abs());
            }
        }
        assert!(worst_nominal > 1e-2, "{}: the records alone match the plant to {worst_nominal} N·m", info.name);
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} rigid built-in assemblies");
}
