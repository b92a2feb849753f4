//! The simulation test beds of the thesis, controller and plant connected directly (no bus):
//! [`robust`] — §3.5's two-link arm and the robust controllers of ch. 3 (scenarios S1–S4, re-exported
//! here); [`elastic`] — §4.7.1's planar elastic-joint arms and the trackers of ch. 4 (`e2r`, `e6r`).
//! Both use the emulator's plant ([`sim::plant::Plant`], built from the module chain, never from the
//! host's synthesis) integrated by RK4 under a zero-order-held command.

pub mod elastic;
pub mod robust;

pub use robust::*;

/// Share of the power of `u` (per joint, mean removed) above `edge_hz`, sampled at `rate_hz`.
pub fn hf_power_share<U: AsRef<[f64]>>(u: &[U], rate_hz: f64, edge_hz: f64) -> f64 {
    use rustfft::{num_complex::Complex, FftPlanner};
    let n = u.len();
    if n < 4 {
        return 0.0;
    }
    let mut planner = FftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(n);
    let (mut hf, mut all) = (0.0, 0.0);
    for j in 0..u[0].as_ref().len() {
        let mean = u.iter().map(|x| x.as_ref()[j]).sum::<f64>() / n as f64;
        let mut buf: Vec<Complex<f64>> = u.iter().map(|x| Complex::new(x.as_ref()[j] - mean, 0.0)).collect();
        fft.process(&mut buf);
        for (k, c) in buf.iter().enumerate() {
            let f = k.min(n - k) as f64 * rate_hz / n as f64;
            let p = c.norm_sqr();
            all += p;
            if f > edge_hz {
                hf += p;
            }
        }
    }
    if all > 0.0 {
        hf / all
    } else {
        0.0
    }
}
