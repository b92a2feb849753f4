//! Zero-phase low-pass filtering and differentiation of logged signals (§2.6.2 footnote 1, ref. \[79\]).

// Index loops over parallel per-joint arrays read more clearly than zips; `!(x >= a)` is meant:
// it rejects NaN too.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::IdentifyError;

/// A 2nd-order Butterworth low-pass biquad (bilinear transform with pre-warped cutoff), for the
/// zero-phase filtering of §2.6.2/§2.6.3 (footnote 1, ref. \[79\]).
///
/// Written by hand: it is ten lines, and the forward-backward pass with steady-state initial
/// conditions and odd-reflection padding (what `filtfilt` of MATLAB/SciPy does) is not offered by
/// the small biquad crates anyway.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Butterworth2 {
    /// Numerator b₀, b₁, b₂.
    pub b: [f64; 3],
    /// Denominator a₁, a₂ (a₀ = 1).
    pub a: [f64; 2],
}

impl Butterworth2 {
    /// Low-pass with −3 dB cutoff `cutoff_hz` at sampling rate `sample_hz` (both Hz);
    /// `0 < cutoff_hz < sample_hz / 2`. DC gain exactly 1.
    pub fn lowpass(cutoff_hz: f64, sample_hz: f64) -> Result<Self, IdentifyError> {
        if !(cutoff_hz > 0.0 && sample_hz > 0.0 && cutoff_hz < 0.5 * sample_hz) {
            return Err(IdentifyError::InvalidArgument("filter cutoff must be in (0, sample rate / 2)"));
        }
        let k = (std::f64::consts::PI * cutoff_hz / sample_hz).tan();
        let s2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + s2 * k + k * k);
        let b0 = k * k * norm;
        Ok(Butterworth2 { b: [b0, 2.0 * b0, b0], a: [2.0 * (k * k - 1.0) * norm, (1.0 - s2 * k + k * k) * norm] })
    }

    /// Filters `x` in place, causally (transposed direct form II), starting from the steady state
    /// for a constant input equal to `x[0]` (no start-up transient for a signal at rest).
    /// Allocates nothing.
    pub fn filter(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let mut z2 = (b2 - a2) * x0;
        let mut z1 = (b1 - a1) * x0 + z2;
        for v in x.iter_mut() {
            let xi = *v;
            let y = b0 * xi + z1;
            z1 = b1 * xi - a1 * y + z2;
            z2 = b2 * xi - a2 * y;
            *v = y;
        }
    }

    /// Zero-phase filtering: forward, then backward (magnitude response squared, −6 dB at the
    /// cutoff, no phase lag). The signal is extended at both ends by its odd reflection (length
    /// ≈ 3 time constants of the filter, at most `x.len() − 1`) to keep edge transients small.
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n < 2 {
            return x.to_vec();
        }
        // Pole radius → decay length of the impulse response in samples.
        let r = self.a[1].abs().sqrt().clamp(1e-9, 1.0 - 1e-12);
        let decay = (3.0 * (-1.0 / r.ln())).ceil() as usize;
        let pad = decay.clamp(6, n - 1);
        let mut y = Vec::with_capacity(n + 2 * pad);
        y.extend((1..=pad).rev().map(|i| 2.0 * x[0] - x[i]));
        y.extend_from_slice(x);
        y.extend((1..=pad).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
        self.filter(&mut y);
        y.reverse();
        self.filter(&mut y);
        y.reverse();
        y.drain(..pad);
        y.truncate(n);
        y
    }
}

/// Central-difference derivative of a signal sampled every `dt` s: `(x[k+1] − x[k−1]) / 2dt`,
/// one-sided at the two ends. Units: those of `x` per second.
pub fn central_difference(x: &[f64], dt: f64) -> Vec<f64> {
    let n = x.len();
    let mut d = vec![0.0; n];
    if n < 2 {
        return d;
    }
    d[0] = (x[1] - x[0]) / dt;
    d[n - 1] = (x[n - 1] - x[n - 2]) / dt;
    for k in 1..n - 1 {
        d[k] = (x[k + 1] - x[k - 1]) / (2.0 * dt);
    }
    d
}
