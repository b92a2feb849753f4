//! The simulation test beds of the thesis, controller and plant connected directly (no bus):
//! [`robust`] — §3.5's two-link arm and the robust controllers of ch. 3 (scenarios S1–S4, re-exported
//! here); [`elastic`] — §4.7.1's planar elastic-joint arms and the trackers of ch. 4 (`e2r`, `e6r`).
//! Both use the emulator's plant ([`sim::plant::Plant`], built from the module chain, never from the
//! host's synthesis) integrated by RK4 under a zero-order-held command.

pub mod elastic;
pub mod robust;

pub use robust::*;

/// The tracking and command metrics both test beds report — the keys of issue 12's JSON line,
/// flattened into each scenario's report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TrackingMetrics {
    /// max‖e‖ over the measured part of the run (ch. 3: t ≥ 2 s; ch. 4: the whole run), rad;
    /// ∞ when the run diverged.
    pub max_err_rad: f64,
    /// The time after which ‖e‖ < ε until the end, s (None if ‖e‖ ≥ ε at the end or it diverged).
    pub t_enter_s: Option<f64>,
    /// RMS of ‖u‖, N·m.
    pub rms_u: f64,
    /// max ‖u‖, N·m.
    pub max_u: f64,
    /// Σ‖u_k − u_{k−1}‖ / T, N·m/s.
    pub tv_u_per_s: f64,
    /// Share of u's power above 100 Hz (mean removed; ch. 3: t ≥ 2 s).
    pub hf_power_frac: f64,
    /// IA controllers: share of samples with \[Φ\] ⊇ w at the plant's truth (None otherwise).
    pub enclosure_rate: Option<f64>,
    /// IA controllers: mean width(\[Φ\]) / exact width over components wider than 1e-9.
    pub enclosure_width_ratio: Option<f64>,
    /// When ‖e‖ exceeded 10 rad or a state turned non-finite, s.
    pub diverged_at_s: Option<f64>,
}

impl TrackingMetrics {
    /// The metrics of a run of `norms.len()` samples every `dt` s: `norms` = ‖u_k‖, `max_err`
    /// its max‖e‖, `last_outside` the last sample time with ‖e‖ ≥ ε (None: never), `diverged`
    /// the divergence time, `tv` = Σ‖u_k − u_{k−1}‖ and `hf_power_frac` the HF share of u.
    /// No enclosure figures (set them for IA controllers).
    pub fn new(
        norms: &[f64],
        dt: f64,
        max_err: f64,
        last_outside: Option<f64>,
        diverged: Option<f64>,
        tv: f64,
        hf_power_frac: f64,
    ) -> Self {
        let t_total = norms.len() as f64 * dt;
        TrackingMetrics {
            max_err_rad: if diverged.is_some() { f64::INFINITY } else { max_err },
            t_enter_s: match (diverged, last_outside) {
                (Some(_), _) => None,
                (None, None) => Some(0.0),
                // ‖e‖ ≥ ε at the last sample: never entered for good.
                (None, Some(t)) if t >= t_total - 1.5 * dt => None,
                (None, Some(t)) => Some(t + dt),
            },
            rms_u: (norms.iter().map(|x| x * x).sum::<f64>() / norms.len().max(1) as f64).sqrt(),
            max_u: norms.iter().cloned().fold(0.0, f64::max),
            tv_u_per_s: if t_total > 0.0 { tv / t_total } else { 0.0 },
            hf_power_frac,
            enclosure_rate: None,
            enclosure_width_ratio: None,
            diverged_at_s: diverged,
        }
    }
}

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
