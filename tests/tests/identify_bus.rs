//! Drive identification (thesis §2.6.2) through the real cyclic loop over the emulated CAN FD bus
//! (`modrob::identify::run_identification`: discovery → excitation of one joint tracked by PB at
//! 1 kHz → telemetry → regression), and the write-back of the estimate into the module's record
//! through service mode (`modrob::identify::write_identified`, `modrob::coordinator::records::write_record`).
//! The plant's drives differ from the records (β_v ×1.3, β_c ×0.7, I_m ×1.25 on every joint), so
//! the estimate must follow the plant. Every figure is printed (`--nocapture`).

use modrob::coordinator::bus::emulate;
use modrob::coordinator::discovery::{discover, reset_chain, Options as DiscoverOptions};
use modrob::coordinator::link::Link;
use modrob::identify::{run_identification, write_identified, BusOptions};
use modrob::model::catalog::load_assembly;
use protocol::Drive;
use sim::plant::PlantOptions;
use std::sync::Arc;
use std::time::Instant;

fn scale(d: &Drive<f64>) -> Drive<f64> {
    Drive { viscous: 1.3 * d.viscous, coulomb: 0.7 * d.coulomb, rotor_inertia: 1.25 * d.rotor_inertia, ..*d }
}

fn rel(est: f64, truth: f64) -> f64 {
    (est - truth) / truth
}

/// Joints 1 and 3 (thesis numbering; indices 0 and 2) of lwa4p, identified over the bus within
/// 5 % of the plant; then joint 3's estimate is written into its module: the flash changes, a
/// rediscovery returns the new values.
#[test]
fn identification_over_the_bus_recovers_the_plant_within_5_percent_and_writes_the_record() {
    let modules = load_assembly("lwa4p", None).unwrap().modules;
    let mut o = sim::presets::control(1000.0, true);
    o.plant = PlantOptions { drive_truth: Some(Arc::new(|_, d| scale(d))), ..PlantOptions::default() };
    let mut link = Link::new(emulate(&modules, o).unwrap(), 100);
    let options = BusOptions {
        discover: DiscoverOptions {
            expected: Some(modules.len()),
            // The emulator's modules carry keys from its test maker key (service-mode write).
            maker_key: Some(modrob::coordinator::records::MakerKey(sim::emulator::TEST_MAKER_KEY)),
            ..DiscoverOptions::default()
        },
        ..BusOptions::default()
    };
    let mut last = None;
    for joint in [0, 2] {
        let wall = Instant::now();
        let r = run_identification(&mut link, joint, &options).unwrap();
        let id = r.identified;
        let t = scale(&r.record_drive);
        let truth = [t.gear_ratio * t.gear_ratio * t.rotor_inertia, t.viscous, t.coulomb];
        let est = [id.rotor_inertia_eq, id.viscous, id.coulomb];
        eprintln!(
            "lwa4p joint {} over the bus ({:.0} s excitation, {} samples, {} used, max ‖e‖ {:.2e} rad, deadline misses {}, rms residual {:.3} N·m, wall {:.1} s): \
             I_eq {:.4} vs {:.4} kg·m² ({:+.2} %), β_v {:.3} vs {:.3} N·m·s/rad ({:+.2} %), β_c {:.3} vs {:.3} N·m ({:+.2} %)",
            joint + 1,
            r.report.duration_s,
            r.samples,
            id.samples_used,
            r.report.max_err_rad,
            r.report.deadline_misses,
            id.rms_residual,
            wall.elapsed().as_secs_f64(),
            est[0],
            truth[0],
            100.0 * rel(est[0], truth[0]),
            est[1],
            truth[1],
            100.0 * rel(est[1], truth[1]),
            est[2],
            truth[2],
            100.0 * rel(est[2], truth[2]),
        );
        for (name, (e, t)) in ["I_eq", "β_v", "β_c"].iter().zip(est.iter().zip(&truth)) {
            assert!(rel(*e, *t).abs() <= 0.05, "joint {}: {name} {e} vs plant {t}", joint + 1);
        }
        last = Some(r);
    }
    // Write joint 3's estimate back.
    let r = last.unwrap();
    let before: Vec<Option<Vec<u8>>> = (0..modules.len()).map(|k| link.bus().emulator().flashed_record(k)).collect();
    let (k, back) = write_identified(&mut link, &r.discovery, &r.identified, &options.discover).unwrap();
    let after: Vec<Option<Vec<u8>>> = (0..modules.len()).map(|k| link.bus().emulator().flashed_record(k)).collect();
    for i in 0..modules.len() {
        assert_eq!(before[i] != after[i], i == k, "module {i}'s flash (joint 3 is on module {k})");
    }
    // The flash holds the new record, signed by the maker that wrote it (the test maker).
    let mut buf = [0u8; protocol::MAX_RECORD_LEN];
    let n = protocol::encode(&back, &mut buf).unwrap();
    let stored = after[k].as_deref().unwrap();
    assert_eq!(&stored[..n], &buf[..n]);
    let (envelope, block) = protocol::record::signature::split(stored).unwrap();
    let test_maker = modrob::coordinator::trust::test_maker_public_key();
    assert!(protocol::record::signature::verify(&test_maker, envelope, &block.expect("signed")));
    assert_eq!(back.identity.revision, r.discovery.modules[k].record.identity.revision + 1);
    // Rediscovery: the model carries the new drive of joint 3 (f32 on the wire).
    reset_chain(&mut link).unwrap();
    let d = discover(&mut link, &options.discover).unwrap();
    let drive = d.synthesis.model.links[2].drive;
    let want = r.identified.to_drive(r.record_drive);
    eprintln!(
        "after write (module {k}): record I_m {:.4e} → {:.4e} kg·m², β_v {:.3} → {:.3}, β_c {:.3} → {:.3}",
        r.record_drive.rotor_inertia,
        drive.rotor_inertia,
        r.record_drive.viscous,
        drive.viscous,
        r.record_drive.coulomb,
        drive.coulomb
    );
    for (a, b) in
        [(drive.rotor_inertia, want.rotor_inertia), (drive.viscous, want.viscous), (drive.coulomb, want.coulomb)]
    {
        assert!((a - b).abs() <= 1e-6 * b.abs(), "{a} vs {b}");
    }
    // Another joint's drive is unchanged.
    assert_eq!(d.synthesis.model.links[0].drive, r.discovery.synthesis.model.links[0].drive);
}
