//! Drive identification (thesis §2.6.2, with the model's rigid-body torque subtracted as in
//! §4.8.2) and the model check (§2.6.3, Fig. 2.13) of `modrob::identify` on logs of the emulator's
//! physics plant (`sim::plant`, built straight from the module chain: friction
//! `β_v q̇ + β_c tanh(q̇/ε)`, rotor inertia σ_r² I_m), without the CAN bus.
//!
//! Loop as in the real run: control at 1 kHz, the torque of cycle k computed from that cycle's
//! feedback and applied from the next SYNC for one cycle (zero-order hold over ten plant steps at
//! 10 kHz) — what `modrob::telemetry::Sample::tau` documents and `identify::Options::torque_delay`
//! (default 1.5 cycles) assumes. Controller: joint-space PD (ω = 30 rad/s, ζ = 1 on the diagonal
//! inertia at the start pose) plus the model's inverse dynamics at the reference as feedforward.
//! Every figure is printed (`--nocapture`).

use modrob::control::trajectory::{table_b1, JointTrajectory};
use modrob::dynamics::{add_rotor_inertia, joint_matrix, mass_matrix, nea, DynModel};
use modrob::identify::{check_model, excitation, identify_joint, Identified};
use modrob::model::catalog::load_assembly;
use modrob::model::synthesis::synthesize;
use modrob::model::{Model, MAX_DOF};
use modrob::telemetry::Sample;
use protocol::Drive;
use sim::plant::{Plant, PlantOptions};
use std::sync::Arc;

const DT: f64 = 1e-3;
const SUBSTEPS: usize = 10;

fn setup(options: PlantOptions) -> (Model, Plant) {
    let loaded = load_assembly("lwa4p", None).unwrap();
    let model = synthesize(&loaded.modules).unwrap().model;
    let chain: Vec<_> = loaded.modules.iter().map(|m| (m.data.clone(), m.connector)).collect();
    let plant = Plant::from_modules(&chain, options).unwrap();
    assert_eq!(plant.dof(), model.dof());
    (model, plant)
}

/// Runs `traj` on the plant from rest at its start and returns the log, one sample per cycle.
fn run(model: &Model, plant: &mut Plant, traj: &dyn JointTrajectory) -> Vec<Sample> {
    let n = model.dof();
    let dm = DynModel::new(model);
    let s0 = traj.sample(0.0);
    let mut m = joint_matrix();
    mass_matrix(&dm, &s0.derivs[0][..n], &mut m);
    add_rotor_inertia(&dm, &mut m);
    let (w, zeta) = (30.0, 1.0);
    let kp: Vec<f64> = (0..n).map(|i| w * w * m[i][i]).collect();
    let kd: Vec<f64> = (0..n).map(|i| 2.0 * zeta * w * m[i][i]).collect();
    let tmax: Vec<f64> = model.links.iter().map(|l| l.limits.torque_max).collect();
    plant.set_state(&s0.derivs[0][..n], &vec![0.0; n]);
    let cycles = (traj.duration() / DT).round() as usize;
    let mut log = Vec::with_capacity(cycles);
    let mut applied = [0.0; MAX_DOF];
    let mut ff = [0.0; MAX_DOF];
    for k in 0..cycles {
        let t = k as f64 * DT;
        let r = traj.sample(t);
        let (q, qd) = (plant.q().to_vec(), plant.qd().to_vec());
        nea(&dm, &r.derivs[0][..n], &r.derivs[1][..n], &r.derivs[2][..n], &mut ff[..n]);
        let mut s = Sample::zero(n);
        s.t = t;
        s.cycle = k as u64;
        for i in 0..n {
            s.q_d[i] = r.derivs[0][i];
            s.qd_d[i] = r.derivs[1][i];
            s.qdd_d[i] = r.derivs[2][i];
            s.q[i] = q[i];
            s.qd[i] = qd[i];
            s.e[i] = r.derivs[0][i] - q[i];
            let u = ff[i] + kp[i] * s.e[i] + kd[i] * (r.derivs[1][i] - qd[i]);
            s.tau[i] = u.clamp(-tmax[i], tmax[i]);
        }
        // This cycle's plant interval still runs on the previous command (applied at the next SYNC).
        for _ in 0..SUBSTEPS {
            plant.step(&applied[..n], DT / SUBSTEPS as f64);
        }
        applied = s.tau;
        log.push(s);
    }
    log
}

fn rel(est: f64, truth: f64) -> f64 {
    (est - truth) / truth
}

/// Identifies `joint` from an excitation run; returns the estimate and the plant's truth
/// (I_eq = σ_r² I_m, β_v, β_c).
fn identify_on(model: &Model, plant: &mut Plant, truth: &[Drive<f64>], joint: usize) -> (Identified, [f64; 3]) {
    let e = excitation(model, joint, 40.0).unwrap();
    let log = run(model, plant, &e);
    let max_err = log.iter().map(|s| s.err_norm()).fold(0.0, f64::max);
    let saturated = log.iter().filter(|s| (0..s.n).any(|i| s.tau[i].abs() >= model.links[i].limits.torque_max)).count();
    let id = identify_joint(model, &log, joint, DT).unwrap();
    let d = truth[joint];
    let t = [d.gear_ratio * d.gear_ratio * d.rotor_inertia, d.viscous, d.coulomb];
    eprintln!(
        "joint {joint} (D = {:.3} rad, max ‖e‖ {:.2e} rad, {saturated} saturated cycles, {} samples, rms residual {:.3} N·m): \
         I_eq {:.4} vs {:.4} kg·m² ({:+.2} %), β_v {:.3} vs {:.3} N·m·s/rad ({:+.2} %), β_c {:.3} vs {:.3} N·m ({:+.2} %); I_m {:.4e} kg·m²",
        e.amplitude(),
        max_err,
        id.samples_used,
        id.rms_residual,
        id.rotor_inertia_eq,
        t[0],
        100.0 * rel(id.rotor_inertia_eq, t[0]),
        id.viscous,
        t[1],
        100.0 * rel(id.viscous, t[1]),
        id.coulomb,
        t[2],
        100.0 * rel(id.coulomb, t[2]),
        id.rotor_inertia,
    );
    (id, t)
}

fn assert_within(id: &Identified, t: &[f64; 3], tol: f64) {
    let est = [id.rotor_inertia_eq, id.viscous, id.coulomb];
    for (name, (e, t)) in ["I_eq", "β_v", "β_c"].iter().zip(est.iter().zip(t)) {
        assert!(rel(*e, *t).abs() <= tol, "joint {}: {name} {e} vs truth {t}", id.joint);
    }
}

fn record_drives(model: &Model) -> Vec<Drive<f64>> {
    model.links.iter().map(|l| l.drive).collect()
}

/// Joints 1 and 3 of the thesis's numbering (indices 0 and 2), and indices 1 and 3 as well.
const JOINTS: [usize; 4] = [0, 1, 2, 3];

#[test]
fn identification_recovers_the_drive_records_within_5_percent() {
    let (model, mut plant) = setup(PlantOptions::default());
    let truth = record_drives(&model);
    for j in JOINTS {
        let (id, t) = identify_on(&model, &mut plant, &truth, j);
        assert_within(&id, &t, 0.05);
        let back = id.to_drive(truth[j]);
        assert!((back.rotor_inertia - truth[j].rotor_inertia).abs() <= 0.05 * truth[j].rotor_inertia);
    }
}

/// The plant's drives differ from the records (β_v ×1.3, β_c ×0.7, I_m ×1.25 on every joint):
/// the estimates follow the plant, not the records the model was built from.
#[test]
fn identification_follows_the_plant_when_the_records_are_wrong() {
    let scale = |d: &Drive<f64>| Drive {
        viscous: 1.3 * d.viscous,
        coulomb: 0.7 * d.coulomb,
        rotor_inertia: 1.25 * d.rotor_inertia,
        ..*d
    };
    let options = PlantOptions { drive_truth: Some(Arc::new(move |_, d| scale(d))), ..PlantOptions::default() };
    let (model, mut plant) = setup(options);
    let records = record_drives(&model);
    let truth: Vec<Drive<f64>> = records.iter().map(scale).collect();
    for j in JOINTS {
        let (id, t) = identify_on(&model, &mut plant, &truth, j);
        assert_within(&id, &t, 0.05);
        let r = &records[j];
        let rec = [r.gear_ratio * r.gear_ratio * r.rotor_inertia, r.viscous, r.coulomb];
        let est = [id.rotor_inertia_eq, id.viscous, id.coulomb];
        for k in 0..3 {
            assert!(
                rel(est[k], rec[k]).abs() > 0.15,
                "joint {j}: parameter {k} {} stays at the record {}",
                est[k],
                rec[k]
            );
        }
    }
}

/// Fig. 2.13: applied against predicted torque over Tab. B.1 (resized to 6 joints); the model of
/// the records matches the plant, a model with link 3's mass ×1.5 (index 2, 3.9 kg → 5.85 kg)
/// does not.
#[test]
fn model_check_separates_a_right_from_a_wrong_model() {
    let (model, mut plant) = setup(PlantOptions::default());
    let traj = table_b1().resized(model.dof());
    let log = run(&model, &mut plant, &traj);
    let good = check_model(&model, &log, DT).unwrap();
    let mut wrong_model = model.clone();
    wrong_model.links[2].mass *= 1.5;
    let wrong = check_model(&wrong_model, &log, DT).unwrap();
    for (g, w) in good.joints.iter().zip(&wrong.joints) {
        eprintln!(
            "joint {}: rms applied {:.3} N·m; records: rms diff {:.4} N·m ({:.3} %); link 3 mass ×1.5: rms diff {:.4} N·m ({:.3} %)",
            g.joint,
            g.rms_applied,
            g.rms_diff,
            100.0 * g.relative,
            w.rms_diff,
            100.0 * w.relative
        );
    }
    eprintln!(
        "max relative error: records {:.3} %, wrong model {:.3} % ({} samples)",
        100.0 * good.max_relative(),
        100.0 * wrong.max_relative(),
        good.samples_used
    );
    assert!(good.max_relative() < 0.05, "{good:?}");
    assert!(wrong.max_relative() > 0.05, "{wrong:?}");
    let worst = wrong.joints.iter().max_by(|a, b| a.relative.total_cmp(&b.relative)).unwrap();
    assert!(worst.relative > 3.0 * good.joints[worst.joint].relative, "{wrong:?}");
}
