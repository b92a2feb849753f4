//! Tests of the identification and the model check on synthetic logs with known parameters.

use super::*;
use crate::control::trajectory::JointTrajectory;

#[test]
fn butterworth_has_unit_dc_gain_and_filtfilt_keeps_a_constant() {
    let f = Butterworth2::lowpass(20.0, 1000.0).unwrap();
    assert!(((f.b.iter().sum::<f64>()) / (1.0 + f.a[0] + f.a[1]) - 1.0).abs() < 1e-12);
    let y = f.filtfilt(&[3.25; 500]);
    assert!(y.iter().all(|v| (v - 3.25).abs() < 1e-12));
    let mut z = vec![-1.5; 100];
    f.filter(&mut z);
    assert!(z.iter().all(|v| (v + 1.5).abs() < 1e-12));
}

#[test]
fn filtfilt_passes_a_slow_sine_without_lag_while_the_causal_filter_lags() {
    let (fs, fc, f0) = (1000.0, 20.0, 2.0);
    let w = 2.0 * std::f64::consts::PI * f0;
    let x: Vec<f64> = (0..4000).map(|k| (w * k as f64 / fs).sin()).collect();
    let f = Butterworth2::lowpass(fc, fs).unwrap();
    let y = f.filtfilt(&x);
    let err = x.iter().zip(&y).skip(200).take(3600).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    // |H|² at f0/fc = 0.1 is 1/(1 + 1e-4): amplitude error 1e-4, no phase error.
    assert!(err < 3e-4, "zero-phase error {err}");
    // Correlation lag: the zero-phase output is best aligned at lag 0.
    let corr = |lag: usize| -> f64 { (500..3500).map(|k| x[k] * y[k + lag]).sum() };
    assert!(corr(0) > corr(1) && corr(0) > corr(3));
    let mut c = x.clone();
    f.filter(&mut c);
    let causal_err = x.iter().zip(&c).skip(200).take(3600).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(causal_err > 50.0 * err, "causal {causal_err} vs zero-phase {err}");
    // A sine far above the cutoff is suppressed (|H|² at 10 fc ≈ 1e-4).
    let hi: Vec<f64> = (0..4000).map(|k| (2.0 * std::f64::consts::PI * 200.0 * k as f64 / fs).sin()).collect();
    let yh = f.filtfilt(&hi);
    assert!(yh.iter().skip(200).take(3600).all(|v| v.abs() < 1e-3));
    assert!(Butterworth2::lowpass(500.0, 1000.0).is_err());
}

#[test]
fn central_difference_is_exact_for_a_parabola() {
    let dt = 1e-3;
    let x: Vec<f64> = (0..100).map(|k| 3.0 * (k as f64 * dt).powi(2)).collect();
    let d = central_difference(&x, dt);
    for k in 1..99 {
        assert!((d[k] - 6.0 * k as f64 * dt).abs() < 1e-9);
    }
}

#[test]
fn least_squares_recovers_synthetic_parameters_and_flags_rank_deficiency() {
    let truth = [1.34, 15.68, 7.14];
    let mut phi = Vec::new();
    let mut b = Vec::new();
    let mut seed = 12345u64;
    let mut rnd = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let v = (3.0 * t).sin() + 0.3 * (7.0 * t).cos();
        let a = 3.0 * (3.0 * t).cos() - 2.1 * (7.0 * t).sin();
        if v.abs() < 0.05 {
            continue;
        }
        let r = [a, v, v.signum()];
        phi.push(r);
        b.push(r[0] * truth[0] + r[1] * truth[1] + r[2] * truth[2] + 0.01 * rnd());
    }
    let (x, cond) = least_squares3(&phi, &b).unwrap();
    for i in 0..3 {
        assert!((x[i] - truth[i]).abs() < 1e-3 * truth[i], "{x:?}");
    }
    assert!(cond < 100.0);
    // Constant speed: q̇ and sign(q̇) columns parallel, q̈ = 0.
    let flat = vec![[0.0, 0.5, 1.0]; 100];
    assert!(least_squares3(&flat, &[1.0; 100]).is_err());
    let par: Vec<[f64; 3]> = (0..100).map(|k| [k as f64 * 0.01, 0.5, 1.0]).collect();
    assert!(least_squares3(&par, &[1.0; 100]).is_err());
}

#[test]
fn excitation_stays_within_limits_and_has_both_directions_and_several_speeds() {
    let model = crate::dynamics::examples::tab34();
    let mut model = model;
    for l in model.links.iter_mut() {
        l.limits.position_min = -2.0;
        l.limits.position_max = 2.0;
        l.limits.velocity_max = 1.25;
    }
    let e = excitation(&model, 2, 40.0).unwrap();
    assert!((e.duration() - 40.0).abs() < 1e-6, "{}", e.duration());
    let (mut qmin, mut qmax, mut vmin, mut vmax, mut amax) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut prev = e.sample(0.0);
    for k in 1..=40_000 {
        let t = k as f64 * 1e-3;
        let s = e.sample(t);
        for j in [0, 1, 3, 4, 5] {
            assert_eq!(s.derivs[0][j], 0.0);
        }
        let (q, v, a) = (s.derivs[0][2], s.derivs[1][2], s.derivs[2][2]);
        qmin = qmin.min(q);
        qmax = qmax.max(q);
        vmin = vmin.min(v);
        vmax = vmax.max(v);
        amax = amax.max(a.abs());
        // derivatives consistent with the position
        assert!(((q - prev.derivs[0][2]) / 1e-3 - 0.5 * (v + prev.derivs[1][2])).abs() < 1e-3);
        prev = s;
    }
    assert!(qmin > -2.0 && qmax < 2.0 && qmin < -0.3 && qmax > 0.3, "{qmin} {qmax}");
    assert!(vmax <= 1.25 && vmin >= -1.25 && vmax > 0.9 && vmin < -0.9);
    assert!(amax < 6.5 && amax > 3.0, "{amax}");
    let end = e.sample(40.0);
    assert!(end.derivs[0][2].abs() < 1e-9 && end.derivs[1][2].abs() < 1e-12);
    assert!(excitation(&model, 2, 3.0).is_err());
    assert!(matches!(excitation(&model, 9, 30.0), Err(IdentifyError::JointOutOfRange { joint: 9, dof: 6 })));
}

#[test]
fn identify_reports_errors_instead_of_panicking() {
    let model = crate::dynamics::examples::tab34();
    let s = vec![Sample::zero(6); 1000];
    assert!(matches!(identify_joint(&model, &s, 6, 1e-3), Err(IdentifyError::JointOutOfRange { .. })));
    assert!(matches!(identify_joint(&model, &s[..10], 0, 1e-3), Err(IdentifyError::TooFewSamples { .. })));
    // At rest: no sample above the speed threshold.
    assert!(matches!(identify_joint(&model, &s, 1, 1e-3), Err(IdentifyError::TooFewSamples { joint: 1, .. })));
    // Constant speed: rank deficient, naming the joint.
    let mv: Vec<Sample> = (0..1000)
        .map(|k| {
            let mut x = Sample::zero(6);
            x.q[3] = 0.5 * k as f64 * 1e-3;
            x.qd[3] = 0.5;
            x.tau[3] = 3.0;
            x
        })
        .collect();
    let e = identify_joint(&model, &mv, 3, 1e-3).unwrap_err();
    assert!(matches!(e, IdentifyError::RankDeficient { joint: 3, .. }), "{e:?}");
    assert!(e.to_string().contains("joint 3"));
    assert!(identify_joint(&model, &mv, 3, 0.0).is_err());
    assert!(matches!(
        identify_joint(&model, &vec![Sample::zero(2); 100], 0, 1e-3),
        Err(IdentifyError::DofMismatch { .. })
    ));
}
