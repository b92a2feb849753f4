//! The built-in knot tables of thesis App. B: Tab. B.1 (6 joints, quintic) and Tab. B.2–B.4
//! (7 joints, septic).

use super::{Blend, ViaPoints};
use std::f64::consts::PI;

/// The built-in knot table of thesis Tab. B.1 (6 joints, quintic).
pub fn table_b1() -> ViaPoints {
    let p = PI;
    let n = None;
    let s = Some;
    let times = [0.0, 2.0, 3.0, 4.0, 6.0, 8.0, 9.0, 10.0, 12.0, 14.0, 15.0, 16.0, 18.0];
    let rows = vec![
        vec![s(0.0), s(0.0), s(0.0), s(0.0), s(0.0), s(0.0)],
        vec![n, s(p / 8.0), s(p / 4.0), s(-p / 8.0), s(p / 8.0), s(-p / 4.0)],
        vec![s(-p / 2.0), n, n, n, n, n],
        vec![n, s(p / 4.0), s(p / 8.0), s(p / 8.0), s(-p / 4.0), s(-p / 8.0)],
        vec![s(p / 8.0), s(-p / 8.0), s(0.0), s(-p / 4.0), s(-p / 2.0), s(0.0)],
        vec![n, s(p / 4.0), s(p / 8.0), s(p / 8.0), s(-p / 4.0), s(p / 4.0)],
        vec![s(-p / 4.0), n, n, n, n, n],
        vec![n, s(0.0), s(-p / 8.0), s(p / 6.0), s(0.0), s(-p / 8.0)],
        vec![s(0.0), s(p / 10.0), s(0.0), s(p / 4.0), s(p / 8.0), s(-p / 6.0)],
        vec![n, s(-p / 3.0), s(p / 8.0), s(0.0), s(p / 4.0), s(0.0)],
        vec![s(p / 2.0), n, n, n, n, n],
        vec![n, s(-p / 8.0), s(p / 4.0), s(-p / 4.0), s(0.0), s(p / 6.0)],
        vec![s(0.0), s(0.0), s(0.0), s(0.0), s(0.0), s(0.0)],
    ];
    ViaPoints::from_table(&times, &rows, Blend::Quintic).expect("Tab. B.1 is well formed")
}

fn table7(times: &[f64], rows: &[[f64; 7]]) -> ViaPoints {
    let rows: Vec<Vec<Option<f64>>> = rows.iter().map(|r| r.iter().map(|v| Some(*v)).collect()).collect();
    ViaPoints::from_table(times, &rows, Blend::Septic).expect("Tab. B.2-B.4 are well formed")
}

const B2_ROWS: [[f64; 7]; 8] = {
    let p = PI;
    [
        [0.0, 0.1, 0.0, 0.0, 0.0, 0.0, -p / 8.0],
        [0.0, p / 8.0, 0.0, 0.0, 0.0, 0.0, -p / 8.0],
        [p / 2.0, p / 4.0, 0.0, p / 2.0, -p / 2.0, p / 4.0, -p / 4.0],
        [p / 4.0, p / 2.0, p / 2.0, p / 2.0, p / 2.0, -p / 4.0, -p / 8.0],
        [-p / 4.0, p / 4.0, p / 4.0, p / 4.0, -p / 4.0, p / 4.0, -p / 4.0],
        [p / 2.0, p / 4.0, 0.0, p / 8.0, p / 4.0, -p / 4.0, -p / 10.0],
        [p / 2.0, p / 2.0, p / 2.0, p / 2.0, p / 4.0, p / 4.0, -p / 4.0],
        [0.0, p / 8.0, 0.0, 0.0, 0.0, 0.0, -p / 8.0],
    ]
};

/// Thesis Tab. B.2 (7 joints, septic).
pub fn table_b2() -> ViaPoints {
    table7(&[0.0, 2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 11.0], &B2_ROWS)
}

/// Thesis Tab. B.3 (7 joints, septic): the points of Tab. B.2 with slower timing.
pub fn table_b3() -> ViaPoints {
    table7(&[0.0, 2.0, 5.0, 8.0, 11.0, 14.0, 17.0, 20.0], &B2_ROWS)
}

/// Thesis Tab. B.4 (7 joints, septic): the sawing motion, alternating every 0.5 s from 0 to 20 s.
pub fn table_b4() -> ViaPoints {
    let p = PI;
    let a = [-p / 4.0, p / 8.0, 0.0, p / 2.0, p / 6.0, p / 4.0, -p / 8.0];
    let b = [p / 12.0, p / 8.0, 0.0, p / 4.0, p / 6.0, p / 8.0, -p / 8.0];
    let times: Vec<f64> = (0..=40).map(|k| k as f64 * 0.5).collect();
    let rows: Vec<[f64; 7]> = (0..=40).map(|k| if k % 2 == 0 { a } else { b }).collect();
    table7(&times, &rows)
}
