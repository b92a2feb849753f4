//! Discovery over the emulated bus: for every `kit` assembly, the coordinator finds the modules in
//! chain order and uploads records equal to the catalog's module data (f32 on the wire), and the
//! synthesized model has the catalog assembly's degrees of freedom and D-H parameters.

use modrob::cli::model_cmd::model_json;
use modrob::coordinator::bus::{emulate, sim_serial};
use modrob::coordinator::discovery::{discover, Options};
use modrob::coordinator::link::Link;
use modrob::model::catalog::{builtin_assemblies, load_assembly};
use modrob::model::synthesis::synthesize;
use protocol::ModuleRecord;
use sim::emulator::EmulatorOptions;

#[test]
fn every_kit_assembly_is_discovered_with_catalog_records_and_dof() {
    let kits: Vec<_> = builtin_assemblies().into_iter().filter(|a| a.catalog == "kit").collect();
    assert!(kits.len() >= 6, "{kits:?}");
    for info in kits {
        let loaded = load_assembly(&info.name, None).unwrap();
        let m = &loaded.modules;
        let mut link = Link::new(emulate(m, EmulatorOptions::default()).unwrap(), 100);
        let d = discover(&mut link, &Options { expected: Some(m.len()), ..Options::default() })
            .unwrap_or_else(|e| panic!("{}: {e}", info.name));
        assert_eq!(d.modules.len(), m.len(), "{}", info.name);
        assert_eq!(d.dof(), info.dof, "{}", info.name);
        assert_eq!(d.synthesis.model.dof(), info.dof, "{}", info.name);
        for (k, (f, c)) in d.modules.iter().zip(m).enumerate() {
            let expect: ModuleRecord = c.data.map(&|x: f64| x as f32);
            assert_eq!(f.serial, sim_serial(c, k), "{} module {k}", info.name);
            assert_eq!(f.record, expect, "{} module {k}: record equal to the catalog within f32", info.name);
            assert_eq!(f.type_id, c.data.identity.type_id, "{} module {k}", info.name);
            assert_eq!(f.joints as usize, c.data.joint_count(), "{} module {k}", info.name);
            if k + 1 < m.len() {
                assert_eq!(f.connector, Some(c.connector as u8), "{} module {k}: connector", info.name);
            }
        }
        // The model from the uploaded records matches the catalog's within f32 rounding.
        let want = synthesize(m).unwrap();
        close(&model_json("x", &want), &model_json("x", &d.synthesis), &info.name);
    }
}

fn close(a: &serde_json::Value, b: &serde_json::Value, what: &str) {
    use serde_json::Value::*;
    match (a, b) {
        (Number(x), Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let angle = ["alpha", "theta", "gamma"].iter().any(|k| what.ends_with(k));
            let mut d = x - y;
            if angle {
                // ±π are the same angle: f32 rounding may land on either side.
                d = (d + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
            }
            assert!(d.abs() <= 1e-5 * (1.0 + x.abs()), "{what}: {x} vs {y}");
        }
        (Array(x), Array(y)) => {
            assert_eq!(x.len(), y.len(), "{what}");
            x.iter().zip(y).for_each(|(x, y)| close(x, y, what));
        }
        (Object(x), Object(y)) => {
            for (k, v) in x {
                if k != "name" {
                    close(v, &y[k], &format!("{what}.{k}"));
                }
            }
        }
        _ => assert_eq!(a, b, "{what}"),
    }
}
