//! Tests of the joint-space trajectories: derivatives against finite differences, knots, limits.

use super::*;
use std::f64::consts::PI;

/// Central finite differences of derivative d−1 approximate derivative d.
fn check_derivatives(traj: &dyn JointTrajectory, times: &[f64], tol: [f64; 4]) {
    let h = 1e-5;
    for &t in times {
        let (sp, sm, s) = (traj.sample(t + h), traj.sample(t - h), traj.sample(t));
        for d in 1..5 {
            for j in 0..traj.dof() {
                let fd = (sp.derivs[d - 1][j] - sm.derivs[d - 1][j]) / (2.0 * h);
                let an = s.derivs[d][j];
                assert!(
                    (fd - an).abs() <= tol[d - 1] * (1.0 + an.abs()),
                    "t = {t}, joint {j}, derivative {d}: analytic {an}, finite difference {fd}"
                );
            }
        }
    }
}

fn interior_times(end: f64) -> Vec<f64> {
    // Avoid knots, where higher derivatives jump.
    (0..200).map(|k| 0.0137 + k as f64 * end / 200.0).filter(|t| (t * 2.0 - (t * 2.0).round()).abs() > 1e-3).collect()
}

#[test]
fn table_b1_hits_every_knot_at_rest() {
    let b1 = table_b1();
    assert_eq!(b1.dof(), 6);
    assert_eq!(b1.duration(), 18.0);
    let s = b1.sample(3.0);
    assert!((s.q()[0] + PI / 2.0).abs() < 1e-15);
    let s = b1.sample(14.0);
    assert!((s.q()[1] + PI / 3.0).abs() < 1e-15 && (s.q()[4] - PI / 4.0).abs() < 1e-15);
    for t in [0.0, 2.0, 3.0, 4.0, 6.0, 9.0, 12.0, 15.0, 18.0] {
        let s = b1.sample(t);
        for j in 0..6 {
            // Joints with a knot at t are at rest; others pass through with zero velocity only
            // at their own knots.
            let has_knot = b1.knots[j].iter().any(|k| k.0 == t);
            if has_knot {
                assert!(s.qd()[j].abs() < 1e-12 && s.qdd()[j].abs() < 1e-9, "joint {j} at t = {t}");
            }
        }
    }
    // Joint 1 has no knot at t = 2 (a "-" in the table): it is moving there.
    assert!(b1.sample(2.0).qd()[0].abs() > 0.1);
}

#[test]
fn via_point_derivatives_match_finite_differences() {
    check_derivatives(&table_b1(), &interior_times(18.0), [1e-6, 1e-5, 1e-4, 1e-3]);
    check_derivatives(&table_b2(), &interior_times(11.0), [1e-6, 1e-5, 1e-4, 1e-3]);
}

#[test]
fn septic_blend_has_zero_jerk_at_knots_and_quintic_does_not() {
    let b2 = table_b2();
    let s = b2.sample(4.0);
    for j in 0..7 {
        assert!(s.derivs[3][j].abs() < 1e-9);
    }
    assert!(table_b1().sample(2.0).derivs[3][1].abs() > 0.1);
    assert_eq!(table_b4().duration(), 20.0);
    assert!((table_b4().sample(0.5).q()[0] - PI / 12.0).abs() < 1e-15);
    assert_eq!(table_b3().duration(), 20.0);
}

#[test]
fn sin2_respects_limits_and_reaches_waypoints() {
    let w = vec![vec![0.0, 0.0], vec![1.0, -0.5], vec![1.0, -0.5], vec![0.2, 0.3]];
    let tr = Sin2::new(w, 1.5, 3.0).unwrap();
    let mut vmax: f64 = 0.0;
    let mut amax: f64 = 0.0;
    let n = 20000;
    for k in 0..=n {
        let s = tr.sample(tr.duration() * k as f64 / n as f64);
        for j in 0..2 {
            vmax = vmax.max(s.qd()[j].abs());
            amax = amax.max(s.qdd()[j].abs());
        }
    }
    assert!(vmax <= 1.5 + 1e-9 && vmax > 1.0, "peak speed {vmax}");
    assert!(amax <= 3.0 + 1e-9 && amax > 2.9, "peak acceleration {amax}");
    let end = tr.sample(tr.duration() + 1.0);
    assert!((end.q()[0] - 0.2).abs() < 1e-12 && (end.q()[1] - 0.3).abs() < 1e-12);
    let times: Vec<f64> = (0..300).map(|k| 0.011 + k as f64 * tr.duration() / 300.0).collect();
    check_derivatives(&tr, &times, [1e-6, 1e-5, 1e-4, 1e-2]);
    // A short move never reaches v_max: its peak is sqrt(a D / 2).
    let short = Sin2::new(vec![vec![0.0], vec![0.1]], 1.5, 3.0).unwrap();
    let peak = short.sample(short.duration() / 2.0).qd()[0];
    assert!((peak - (3.0f64 * 0.1 / 2.0).sqrt()).abs() < 1e-12);
}

#[test]
fn csv_knot_tables_parse_with_missing_entries_and_angles() {
    let csv = "t,q1,q2\n0,0,0\n1,pi/4,-\n2,-3pi/8,0.5\n";
    let tr = ViaPoints::from_csv(csv, Blend::Quintic).unwrap();
    assert_eq!(tr.dof(), 2);
    assert!((tr.sample(1.0).q()[0] - PI / 4.0).abs() < 1e-15);
    assert!((tr.sample(2.0).q()[0] + 3.0 * PI / 8.0).abs() < 1e-15);
    assert!(tr.sample(1.0).qd()[1].abs() > 0.0);
    assert!(matches!(
        ViaPoints::from_csv("t,q\n0,x\n", Blend::Quintic),
        Err(TrajectoryError::BadEntry { row: 1, column: 1, .. })
    ));
    assert!(matches!(
        ViaPoints::from_csv("t,q\n1,0\n0,1\n", Blend::Quintic),
        Err(TrajectoryError::TimesNotIncreasing { .. })
    ));
    assert!(matches!(ViaPoints::from_csv("t,q\n0,-\n", Blend::Quintic), Err(TrajectoryError::NoKnots { joint: 1 })));
    assert!(matches!(ViaPoints::from_csv("t,q\n0,1\n1,1,2\n", Blend::Quintic), Err(TrajectoryError::Columns { .. })));
}

#[test]
fn resizing_keeps_leading_joints_and_holds_extra_ones_at_zero() {
    let b1 = table_b1().resized(8);
    assert_eq!(b1.dof(), 8);
    let s = b1.sample(5.0);
    assert_eq!(s.q()[6], 0.0);
    assert_eq!(s.q()[0], table_b1().sample(5.0).q()[0]);
    assert_eq!(table_b1().resized(2).dof(), 2);
}
