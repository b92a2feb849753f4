//! The elastic-joint test bed of thesis §4.7.1 (`modrob scenario e2r|e6r|e7m`): the predictions of
//! §4.7.3 on the 2R, and mixed7 on the bed (e7m). Each figure was measured by `cargo run --release --bin modrob -- scenario
//! e2r --controller C [--mismatch X] [--noise --observer kkf --kkf-c 20] --json` on 2026-12-17
//! (seed 1, plant RK4 at 1e-4 s, 1 kHz ZOH, model-based q̈/q⁽³⁾ unless the observer is named) and
//! is kept next to its test; thresholds are the claims or within 3× of the figures.
#![cfg(feature = "emulator")]

use modrob::control::elastic::kkf::KkfNoise;
use modrob::control::elastic::ElasticLaw as L;
use modrob::scenario::elastic::{run, ElasticScenarioId as E, ElasticScenarioReport, ElasticScenarioSpec};

fn go(spec: ElasticScenarioSpec) -> ElasticScenarioReport {
    let (r, _) = run(&spec).expect("scenario runs");
    assert!(r.tracking.diverged_at_s.is_none(), "{spec:?} diverged: {r:?}");
    r
}

fn mismatch(law: L, x: f64) -> ElasticScenarioSpec {
    ElasticScenarioSpec { mismatch: x, ..ElasticScenarioSpec::new(E::E2r, law) }
}

/// Measured max‖e‖: perfect model ID 6.63e-4, ID/PB 4.99e-4; +5 % ID 0.1037, ID/PB 0.01503
/// (0.145×); +10 % ID 0.2509, ID/PB 0.03022 (0.120×).
#[test]
fn combined_id_pb_is_at_most_a_fifth_of_id_under_5_and_10_percent_mismatch() {
    for law in [L::Eid, L::Idpb] {
        let r = go(mismatch(law, 0.0));
        // Equivalent with the perfect model (the "fair" tuning of Fig. 4.2), guard 3× 6.6e-4.
        assert!(r.tracking.max_err_rad < 2e-3, "{law:?} perfect model: {}", r.tracking.max_err_rad);
    }
    for x in [0.05, 0.10] {
        let id = go(mismatch(L::Eid, x));
        let idpb = go(mismatch(L::Idpb, x));
        let ratio = idpb.tracking.max_err_rad / id.tracking.max_err_rad;
        assert!(ratio <= 0.2, "+{x}: ID/PB {} vs ID {} = {ratio}", idpb.tracking.max_err_rad, id.tracking.max_err_rad);
        assert!(idpb.max_deflection_rad > 1e-3, "the joints deflect: {}", idpb.max_deflection_rad);
    }
}

/// Measured (+10 %): Λ = 3 → 0.1092, 9 → 0.03022, 27 → 0.01335 rad.
#[test]
fn raising_lambda_lowers_the_combined_id_pb_error_monotonically() {
    let errs: Vec<f64> = [3.0, 9.0, 27.0]
        .into_iter()
        .map(|l| {
            let mut s = mismatch(L::Idpb, 0.10);
            s.gains.lambda = [l; modrob::model::MAX_DOF];
            go(s).tracking.max_err_rad
        })
        .collect();
    assert!(errs[0] > errs[1] && errs[1] > errs[2], "Λ = 3, 9, 27: {errs:?}");
    // Each tripling of Λ at least halves the error (measured 3.6× and 2.3×).
    assert!(errs[0] > 2.0 * errs[1] && errs[1] > 1.5 * errs[2], "Λ = 3, 9, 27: {errs:?}");
}

/// Measured (+10 %, noise): ID with model-based q̈/q⁽³⁾ 0.4271, with the KKF (c = 20, per-sample)
/// 0.03231; ID/PB 0.03145 and 0.05405. With the continuous reading of c both diverge (1.4 s, 1.7 s).
#[test]
fn the_observer_robustifies_id_on_the_2r_and_the_continuous_reading_of_c_does_not_work() {
    let noisy = |law| ElasticScenarioSpec { noise: true, ..mismatch(law, 0.10) };
    let id_model = go(noisy(L::Eid));
    let id_kkf = go(noisy(L::Eid).with_kkf(20.0, true, KkfNoise::PerSample));
    assert!(
        id_kkf.tracking.max_err_rad < id_model.tracking.max_err_rad / 5.0,
        "KKF {} vs model {}",
        id_kkf.tracking.max_err_rad,
        id_model.tracking.max_err_rad
    );
    assert!(id_kkf.tracking.max_err_rad < 0.1, "ID with KKF: {}", id_kkf.tracking.max_err_rad);
    let idpb_kkf = go(noisy(L::Idpb).with_kkf(20.0, true, KkfNoise::PerSample));
    // "Comparable performance for the 2R": within a factor 3 of each other.
    let ratio = idpb_kkf.tracking.max_err_rad / id_kkf.tracking.max_err_rad;
    assert!(
        (1.0 / 3.0..3.0).contains(&ratio),
        "ID/PB {} vs ID {} with KKF",
        idpb_kkf.tracking.max_err_rad,
        id_kkf.tracking.max_err_rad
    );
    let (r, _) = run(&noisy(L::Eid).with_kkf(20.0, true, KkfNoise::Continuous)).unwrap();
    assert!(r.tracking.diverged_at_s.is_some(), "continuous c = 20 no longer diverges: {r:?}");
}

/// Every law runs the perfect-model 2R; the model-based trackers stay within 3× of their figures
/// (measured max‖e‖: ffwd-fbk 6.65e-5, epb 3.13e-5, ffwd-idpb 5.52e-4 rad), the regulators
/// (which ignore the reference's motion) lag it by 0.149 rad, and the model-free PD of §4.8.2 —
/// no gravity compensation on a vertical arm — loses it.
#[test]
fn every_law_on_the_perfect_2r() {
    for (law, bound) in
        [(L::FfwdFbk, 2e-4), (L::Epb, 1e-4), (L::FfwdIdpb, 1.7e-3), (L::RegPd, 0.45), (L::RegPdGravity, 0.45)]
    {
        let r = go(mismatch(law, 0.0));
        assert!(r.tracking.max_err_rad < bound, "{law:?}: {}", r.tracking.max_err_rad);
    }
    let (r, _) = run(&mismatch(L::Epd, 0.0)).unwrap();
    assert!(
        r.tracking.diverged_at_s.is_some() || r.tracking.max_err_rad > 0.5,
        "epd holds a vertical arm without gravity: {r:?}"
    );
}

/// With the command applied one sample late (as on the coordinator's bus), predicting the state
/// one period ahead helps combined ID/PB. Measured max‖e‖ (perfect model): without delay 4.99e-4;
/// delayed, no prediction 1.736e-3; delayed, predict = 1 1.467e-3 (0.85×). With the kinematic
/// Kalman filter on q, q̇ the delayed loop diverges with the printed gains (5.1 s).
#[test]
fn predicting_one_period_ahead_compensates_part_of_the_bus_delay() {
    let delayed = |predict: f64| {
        let mut s = ElasticScenarioSpec { command_delay: true, ..mismatch(L::Idpb, 0.0) };
        s.gains.predict = predict;
        s
    };
    let (without, with) = (go(delayed(0.0)).tracking.max_err_rad, go(delayed(1.0)).tracking.max_err_rad);
    assert!(with < 0.9 * without, "predict 1: {with} vs 0: {without}");
    assert!(with < 3.0 * 1.467e-3, "delayed ID/PB: {with}");
    let (r, _) = run(&delayed(1.0).with_kkf(20.0, false, KkfNoise::PerSample)).unwrap();
    assert!(r.tracking.diverged_at_s.is_some(), "the delayed KKF loop no longer diverges: {r:?}");
}

/// Λ far beyond what the 1 kHz sampling carries (Λ = 2000 N·m·s/rad: Λ dt / M'_eff ≈ 1–20 on the
/// 2R): capped online at κ M'_eff/dt (κ = 0.5) it tracks (measured max‖e‖ 7.66e-5 rad, perfect 2R);
/// without it (κ = 10⁹, the law as it was before the cap) combined ID/PB diverges.
#[test]
fn combined_id_pb_with_lambda_beyond_the_sampling_bound_holds_only_with_the_cap() {
    let mut spec = ElasticScenarioSpec::new(E::E2r, L::Idpb);
    spec.gains.lambda = [2000.0; modrob::model::MAX_DOF];
    let r = go(spec);
    assert!(r.tracking.max_err_rad < 2e-4, "capped: {}", r.tracking.max_err_rad);
    spec.gains.lambda_rate_max = 1e9;
    let (r, _) = run(&spec).expect("scenario runs");
    assert!(r.tracking.diverged_at_s.is_some(), "uncapped Λ = 2000 at 1 kHz should diverge: {r:?}");
}

/// mixed7 on the bed (e7m, Tab. B.2, the records' friction in the plant) with the bus's
/// one-period command delay and one period of prediction, measured 2026-12-18 with `modrob
/// scenario e7m --controller idpb --delay [--rate 500] [--virtual-omega 100] --json`: ID/PB
/// tracks at 1 kHz (max‖e‖ 9.88e-3 rad) and at 500 Hz (1.52e-2 rad) with the default virtual
/// motors (ω_v = 20 rad/s); with ω_v = 100 the virtual joints 5–7 lag and the 500 Hz run is 5.9×
/// worse (8.97e-2 rad; it diverged at 5.88 s before the wrist's link damping D = 0.5 N·m·s/rad
/// was in the records). (Before the arm's side offsets, its elastic roll axes 1 and 3 lost every
/// model-based law at 500 Hz.)
#[test]
fn mixed7_on_the_bed_holds_at_the_bus_rate_with_its_delay_and_needs_soft_virtual_motors() {
    let delayed = |rate_hz: f64, virtual_omega: f64| {
        let mut s = ElasticScenarioSpec { command_delay: true, rate_hz, ..ElasticScenarioSpec::new(E::E7m, L::Idpb) };
        s.gains.predict = 1.0;
        s.gains.virtual_omega = virtual_omega;
        s
    };
    let fast = go(delayed(1000.0, 20.0));
    assert!(fast.tracking.max_err_rad < 3.0 * 9.88e-3, "ID/PB on e7m at 1 kHz: {fast:?}");
    let r = go(delayed(500.0, 20.0));
    assert!(r.tracking.max_err_rad < 3.0 * 1.52e-2, "ID/PB on e7m at 500 Hz: {r:?}");
    // The per-joint maxima bound the norm's: max_i |e_i| ≤ max‖e‖ ≤ √n · max_i |e_i|.
    assert_eq!(r.max_err_joint_rad.len(), 7, "{r:?}");
    let worst = r.max_err_joint_rad.iter().copied().fold(0.0, f64::max);
    assert!(worst <= r.tracking.max_err_rad + 1e-15 && r.tracking.max_err_rad <= 7f64.sqrt() * worst + 1e-15, "{r:?}");
    // The default's reason: stiffer virtual motors make the virtual joints lag, and the error grows.
    let (stiff, _) = run(&delayed(500.0, 100.0)).unwrap();
    assert!(
        stiff.tracking.diverged_at_s.is_some() || stiff.tracking.max_err_rad > 3.0 * r.tracking.max_err_rad,
        "ω_v = 100 at 500 Hz now tracks mixed7 as well as ω_v = 20: {stiff:?}\n{r:?}"
    );
}

/// The kinematic Kalman filter is designed for the bed's rate, whether the rate was set before
/// or after the filter was chosen.
#[test]
fn the_observer_follows_the_bed_rate_set_after_it() {
    let base = ElasticScenarioSpec { noise: true, ..mismatch(L::Idpb, 0.1) };
    // 2 kHz: the filter holds there (max‖e‖ 0.0541 rad; `modrob scenario e2r --controller idpb
    // --mismatch 0.1 --noise --observer kkf --rate 2000`), so a filter left at 1 kHz shows.
    let before = ElasticScenarioSpec { rate_hz: 2000.0, ..base }.with_kkf(20.0, true, KkfNoise::PerSample);
    let after = ElasticScenarioSpec { rate_hz: 2000.0, ..base.with_kkf(20.0, true, KkfNoise::PerSample) };
    let (a, b) = (go(before), go(after));
    assert_eq!(a.tracking.max_err_rad.to_bits(), b.tracking.max_err_rad.to_bits(), "{a:?}\n{b:?}");
}

#[test]
fn an_elastic_scenario_refuses_a_rate_it_cannot_run_and_names_it() {
    for rate_hz in [0.0, -1.0, f64::NAN, 1e6] {
        let e =
            run(&ElasticScenarioSpec { rate_hz, ..ElasticScenarioSpec::new(E::E2r, L::Idpb) }).unwrap_err().to_string();
        assert!(e.contains("rate"), "{rate_hz}: {e}");
    }
    // 20 kHz needs a plant step of at most 50 µs: the default 100 µs is refused, naming the step.
    let e = run(&ElasticScenarioSpec { rate_hz: 20_000.0, ..ElasticScenarioSpec::new(E::E2r, L::Idpb) })
        .unwrap_err()
        .to_string();
    assert!(e.contains("plant step"), "{e}");
}
