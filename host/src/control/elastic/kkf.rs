//! The kinematic Kalman filter of thesis §4.7.2: per joint, state x = [q, q̇, q̈, q⁽³⁾], model
//! ẋ = A x + Γ w (a chain of four integrators driven by the snap surrogate w), measurements
//! y = C x + e with C's rows chosen from {q, q̇, q̈} (the thesis uses all three, q̈ from eq. 4.38,
//! or only q and q̇ "if significant systematic errors in the estimate of the accelerations" exist).
//!
//! # How c is discretized (the thesis does not say)
//! Two readings are implemented ([`KkfNoise`]):
//! * [`KkfNoise::PerSample`] (default): the printed model run at the sample rate,
//!   x_{k+1} = e^{AT} x_k + Γ w_k with the printed Γ = (0, 0, 0, 1)ᵀ and var(w_k) = c, so
//!   Q_d = c Γ Γᵀ: w is a per-sample increment of the jerk.
//! * [`KkfNoise::Continuous`]: w continuous white noise of power spectral density c, exact
//!   discretization (Van Loan) Q_d = ∫₀ᵀ e^{Aτ} Γ c Γᵀ e^{Aᵀτ} dτ,
//!   Q_d,ij = c·T^{a+b+1}/(a! b! (a+b+1)) with a = 3 − i, b = 3 − j.
//!
//! To first order in T the per-sample reading is the continuous one with PSD c/T: at 1 kHz the
//! same c makes it 1000× "rougher", and the filter (bandwidth ∝ PSD^{1/8}) 2.4× faster. With
//! position-only measurements the continuous filter's poles lie on a circle of radius
//! ω₀ = (PSD/(r T))^{1/8} in the Butterworth pattern (r T the position noise's spectral density;
//! test `position_only_poles_are_butterworth`): with §4.7.3's c = 20, r = 10⁻⁹, T = 1 ms that is
//! ω₀ ≈ 110 rad/s per sample and ≈ 46 rad/s continuous. Why the per-sample default: it is the
//! literal reading of the printed Γ, and it is the one with which the thesis's c = 20 and 16 work
//! with its gains — in the continuous reading both ID and combined ID/PB diverge on the 2R test bed
//! within 1.7 s (the filter's lag; `modrob scenario e2r --controller eid --mismatch 0.1 --noise
//! --observer kkf --kkf-noise continuous`). Either way c enters through its 8th root: c = 16
//! instead of 20 moves the poles by 3 %.
//!
//! # A drive's velocity filter
//! A drive that differences its encoder and low-pass filters the result (first order, time
//! constant τ = 1/(2π f_c)) reports ≈ q̇(t) − τ q̈(t) + τ² q⁽³⁾(t), the Taylor series of
//! 1/(1 + τs) up to the filter's last state. With [`KkfDesign::velocity_lag`] = τ the velocity row
//! of C is (0, 1, −τ, τ²) instead of (0, 1, 0, 0), so the filter does not take the lagged q̇ for
//! the present one. The thesis's filter has τ = 0 (`[elastic] kkf_velocity_filter_hz` of the
//! gains file sets τ; the elastic laws then also take the filter's q̇ estimate, the present
//! velocity, instead of the lagged measurement). On the realistic emulated tum2r/A (200 Hz drive
//! filter, τ = 0.80 ms), combined ID/PB with this filter (c = 3000, q and q̇ only) tracks the sin²
//! moves at 7.5e-3 rad with the lag modelled and 0.150 rad (2831 saturated cycles) without
//! (`modrob run --bus sim:tum2r/A --controller idpb --trajectory sin2 --gains FILE`, 2026-12-18;
//! the README).
//!
//! The filter runs with its steady-state gain (the Riccati recursion is iterated to convergence at
//! construction): one 4×3 multiply-add per joint and sample, no allocation.

use nalgebra::{SMatrix, SVector};

/// Which measurements enter the filter (rows of C).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KkfRows {
    pub position: bool,
    pub velocity: bool,
    /// The model-based acceleration of eq. 4.38.
    pub acceleration: bool,
}

/// How the snap surrogate w and its tuning c are discretized (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KkfNoise {
    /// Q_d = c Γ Γᵀ: var(w_k) = c per sample (default).
    #[default]
    PerSample,
    /// Q_d of continuous white noise with PSD c (Van Loan).
    Continuous,
}

/// Design of a [`Kkf`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KkfDesign {
    /// PSD c of the snap surrogate w, (rad/s⁴)²/Hz. §4.7.3 uses 20 and 16.
    pub c: f64,
    /// Per-sample variances of the measured q, q̇, q̈: rad², (rad/s)², (rad/s²)². §4.7.3:
    /// {10⁻⁹, 10⁻⁷, 20}.
    pub r: [f64; 3],
    pub rows: KkfRows,
    pub noise: KkfNoise,
    /// Sample period T, s.
    pub dt: f64,
    /// Time constant τ of a first-order filter the measured q̇ went through (a drive's velocity
    /// filter), s; 0 = q̇ measured directly (the thesis). See the module doc.
    pub velocity_lag: f64,
}

impl KkfDesign {
    /// §4.7.3's filter: c, R = diag{10⁻⁹, 10⁻⁷, 20}, measured q, q̇ and (if `acceleration`) q̈.
    pub fn thesis(c: f64, acceleration: bool, dt: f64) -> Self {
        KkfDesign {
            c,
            r: [1e-9, 1e-7, 20.0],
            rows: KkfRows { position: true, velocity: true, acceleration },
            noise: KkfNoise::PerSample,
            dt,
            velocity_lag: 0.0,
        }
    }
}

/// Why a filter could not be designed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KkfError {
    #[error("kinematic Kalman filter: {what} = {value} must be finite and > 0")]
    Parameter { what: &'static str, value: f64 },
    #[error("kinematic Kalman filter: at least the position must be measured")]
    NoPosition,
    #[error("kinematic Kalman filter: the Riccati recursion did not converge")]
    NoConvergence,
}

/// One joint's steady-state kinematic Kalman filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kkf {
    ad: [[f64; 4]; 4],
    /// Steady-state gain, 4 × (measured rows); unused columns are 0.
    gain: [[f64; 3]; 4],
    /// Rows of C (measured q, q̇, q̈ as functions of the state); unmeasured rows unused.
    cm: [[f64; 4]; 3],
    rows: [bool; 3],
    x: [f64; 4],
    started: bool,
}

type M4 = SMatrix<f64, 4, 4>;

fn factorial(k: usize) -> f64 {
    (1..=k).map(|x| x as f64).product()
}

impl Kkf {
    /// Designs the filter (iterates the Riccati recursion to its steady state).
    pub fn new(d: &KkfDesign) -> Result<Self, KkfError> {
        for (what, value) in [("c", d.c), ("dt", d.dt)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(KkfError::Parameter { what, value });
            }
        }
        if !(d.velocity_lag.is_finite() && d.velocity_lag >= 0.0) {
            return Err(KkfError::Parameter { what: "velocity_lag (≥ 0)", value: d.velocity_lag });
        }
        let rows = [d.rows.position, d.rows.velocity, d.rows.acceleration];
        if !rows[0] {
            return Err(KkfError::NoPosition);
        }
        for (k, what) in ["r_position", "r_velocity", "r_acceleration"].into_iter().enumerate() {
            if rows[k] && !(d.r[k].is_finite() && d.r[k] > 0.0) {
                return Err(KkfError::Parameter { what, value: d.r[k] });
            }
        }
        let t = d.dt;
        let mut ad = [[0.0; 4]; 4];
        let mut q = M4::zeros();
        for i in 0..4 {
            for j in 0..4 {
                if j >= i {
                    ad[i][j] = t.powi((j - i) as i32) / factorial(j - i);
                }
                q[(i, j)] = match d.noise {
                    KkfNoise::PerSample => {
                        if i == 3 && j == 3 {
                            d.c
                        } else {
                            0.0
                        }
                    }
                    KkfNoise::Continuous => {
                        let (a, b) = (3 - i, 3 - j);
                        d.c * t.powi((a + b + 1) as i32) / (factorial(a) * factorial(b) * (a + b + 1) as f64)
                    }
                };
            }
        }
        let a = M4::from_fn(|i, j| ad[i][j]);
        // C (3×4) with the unmeasured rows zero and their R huge: the same gain as dropping them,
        // with fixed sizes.
        let tau = d.velocity_lag;
        let cm = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, -tau, tau * tau], [0.0, 0.0, 1.0, 0.0]];
        let mut c = SMatrix::<f64, 3, 4>::zeros();
        let mut r = SMatrix::<f64, 3, 3>::zeros();
        for k in 0..3 {
            if rows[k] {
                for j in 0..4 {
                    c[(k, j)] = cm[k][j];
                }
                r[(k, k)] = d.r[k];
            } else {
                r[(k, k)] = 1.0;
            }
        }
        let mut p = q;
        let mut gain = SMatrix::<f64, 4, 3>::zeros();
        let mut converged = false;
        for _ in 0..200_000 {
            let pp = a * p * a.transpose() + q;
            let s = c * pp * c.transpose() + r;
            let Some(si) = s.try_inverse() else { return Err(KkfError::NoConvergence) };
            let l = pp * c.transpose() * si;
            let pn = (M4::identity() - l * c) * pp;
            let change = (l - gain).abs().max();
            gain = l;
            p = pn;
            if change <= 1e-13 * gain.abs().max().max(1e-300) {
                converged = true;
                break;
            }
        }
        if !converged || !gain.iter().all(|x| x.is_finite()) {
            return Err(KkfError::NoConvergence);
        }
        let mut g = [[0.0; 3]; 4];
        for i in 0..4 {
            for k in 0..3 {
                g[i][k] = if rows[k] { gain[(i, k)] } else { 0.0 };
            }
        }
        Ok(Kkf { ad, gain: g, cm, rows, x: [0.0; 4], started: false })
    }

    /// One sample: `y` = measured [q, q̇, q̈] (unused entries ignored). Returns the estimate
    /// [q, q̇, q̈, q⁽³⁾]. The first call starts the state at the measurement (jerk 0).
    pub fn update(&mut self, y: [f64; 3]) -> [f64; 4] {
        if !self.started {
            self.started = true;
            self.x = [y[0], if self.rows[1] { y[1] } else { 0.0 }, if self.rows[2] { y[2] } else { 0.0 }, 0.0];
            return self.x;
        }
        let mut xp = [0.0; 4];
        for i in 0..4 {
            xp[i] = (0..4).map(|j| self.ad[i][j] * self.x[j]).sum();
        }
        let mut innov = [0.0; 3];
        for k in 0..3 {
            if self.rows[k] {
                innov[k] = y[k] - (0..4).map(|j| self.cm[k][j] * xp[j]).sum::<f64>();
            }
        }
        for i in 0..4 {
            self.x[i] = xp[i] + (0..3).map(|k| self.gain[i][k] * innov[k]).sum::<f64>();
        }
        self.x
    }

    /// Whether the filter models a lag of the measured q̇ ([`KkfDesign::velocity_lag`] > 0): its
    /// q̇ estimate is then the present velocity, the measurement a lagged one.
    pub fn models_velocity_lag(&self) -> bool {
        self.rows[1] && self.cm[1][2] != 0.0
    }

    /// Whether the filter takes the model-based q̈ (eq. 4.38) as a measurement.
    pub fn uses_acceleration(&self) -> bool {
        self.rows[2]
    }

    /// Forgets the state (the next update restarts at the measurement).
    pub fn reset(&mut self) {
        self.started = false;
    }

    /// The steady-state poles: eigenvalues of (I − L C) A_d, as z-plane (re, im).
    pub fn poles(&self) -> [(f64, f64); 4] {
        let a = M4::from_fn(|i, j| self.ad[i][j]);
        let mut lc = M4::zeros();
        for i in 0..4 {
            for j in 0..4 {
                lc[(i, j)] = (0..3).filter(|&k| self.rows[k]).map(|k| self.gain[i][k] * self.cm[k][j]).sum();
            }
        }
        let f = (M4::identity() - lc) * a;
        let ev: SVector<nalgebra::Complex<f64>, 4> = f.complex_eigenvalues();
        [(ev[0].re, ev[0].im), (ev[1].re, ev[1].im), (ev[2].re, ev[2].im), (ev[3].re, ev[3].im)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s_plane(z: (f64, f64), dt: f64) -> (f64, f64) {
        // s = ln z / T.
        let (r, phi) = (z.0.hypot(z.1), z.1.atan2(z.0));
        (r.ln() / dt, phi / dt)
    }

    #[test]
    fn position_only_poles_are_butterworth() {
        // Only q measured: the continuous filter's poles are the left-half-plane roots of
        // s⁸ = −PSD/(r T) (symmetric root locus of 1/s⁴): radius ω₀, angles 112.5°, 157.5°, ….
        // PSD = c (continuous reading) or c/T (per sample, to first order in T).
        let cases = [(20.0, 1e-9, 1e-3), (16.0, 1e-9, 1e-3), (1e3, 1e-8, 1e-4), (20.0, 1e-9, 1e-4)];
        for ((c, r, dt), noise) in cases.into_iter().flat_map(|x| [(x, KkfNoise::Continuous), (x, KkfNoise::PerSample)])
        {
            let rows = KkfRows { position: true, velocity: false, acceleration: false };
            let f = Kkf::new(&KkfDesign { c, r: [r, 1.0, 1.0], rows, noise, dt, velocity_lag: 0.0 }).unwrap();
            let psd = if noise == KkfNoise::Continuous { c } else { c / dt };
            let w0 = (psd / (r * dt)).powf(0.125);
            let mut angles: Vec<f64> = Vec::new();
            for z in f.poles() {
                assert!(z.0.hypot(z.1) < 1.0, "pole {z:?} outside the unit circle");
                let s = s_plane(z, dt);
                let rad = s.0.hypot(s.1);
                assert!((rad / w0 - 1.0).abs() < 0.05, "c {c} {noise:?}: |s| = {rad}, ω₀ = {w0}");
                angles.push(s.1.atan2(s.0).abs().to_degrees());
            }
            angles.sort_by(|a, b| a.partial_cmp(b).unwrap());
            for (got, want) in angles.iter().zip([112.5, 112.5, 157.5, 157.5]) {
                assert!((got - want).abs() < 3.0, "c {c}: pole angles {angles:?}");
            }
        }
    }

    #[test]
    fn thesis_filter_is_stable_and_reconstructs_a_polynomial_motion() {
        let dt = 1e-3;
        for (acc, noise) in [(false, KkfNoise::PerSample), (true, KkfNoise::PerSample), (true, KkfNoise::Continuous)] {
            let mut f = Kkf::new(&KkfDesign { noise, ..KkfDesign::thesis(20.0, acc, dt) }).unwrap();
            for z in f.poles() {
                assert!(z.0.hypot(z.1) < 1.0);
            }
            // q = t³ (jerk 6): after the transient the jerk estimate converges to 6.
            let mut x = [0.0; 4];
            for k in 0..3000 {
                let t = k as f64 * dt;
                x = f.update([t * t * t, 3.0 * t * t, 6.0 * t]);
            }
            let t = 2999.0 * dt;
            assert!((x[2] - 6.0 * t).abs() < 1e-3 * 6.0 * t, "q̈ {x:?}");
            assert!((x[3] - 6.0).abs() < 0.05, "q⁽³⁾ {x:?} (with q̈ measured: {acc})");
        }
    }

    /// q = t³ (jerk 6) seen through a drive's 200 Hz first-order velocity filter (τ = 0.80 ms,
    /// its exact response): in steady state the filter reports 3(t² − 2τt + 2τ²), which the row
    /// (0, 1, −τ, τ²) reproduces exactly, so the modelled filter converges to the true q̈ and
    /// q⁽³⁾; taken as q̇ itself, the lag biases both. Measured with
    /// `cargo test -p modrob --lib velocity_lag -- --nocapture` (2026-12-18, c = 3000 as the
    /// tum2r/A runs use): unmodelled, q̈ off by 0.83 % and q⁽³⁾ by 75 %; modelled, 3e-12 and 2e-9
    /// (with a delay's τ²/2 in the row instead of the filter's τ²: 9e-7 and 2.4e-4, which fails).
    #[test]
    fn velocity_lag_modelled_in_the_velocity_row_removes_its_bias() {
        let dt = 1e-3;
        let tau = 1.0 / (2.0 * std::f64::consts::PI * 200.0);
        let bias = |lag: f64| {
            let d = KkfDesign { velocity_lag: lag, ..KkfDesign::thesis(3000.0, false, dt) };
            let mut f = Kkf::new(&d).unwrap();
            for z in f.poles() {
                assert!(z.0.hypot(z.1) < 1.0, "lag {lag}: pole {z:?}");
            }
            let mut x = [0.0; 4];
            let mut t = 0.0;
            for k in 1..=4000 {
                t = k as f64 * dt;
                // The filter's exact response to q̇ = 3t² from rest.
                let v_f = 3.0 * (t * t - 2.0 * tau * t + 2.0 * tau * tau) - 6.0 * tau * tau * (-t / tau).exp();
                x = f.update([t * t * t, v_f, 0.0]);
            }
            ((x[2] - 6.0 * t).abs() / (6.0 * t), (x[3] - 6.0).abs() / 6.0)
        };
        let (plain, modelled) = (bias(0.0), bias(tau));
        println!("velocity_lag: relative error of q̈, q⁽³⁾ at t = 4 s: unmodelled {plain:?}, modelled {modelled:?}");
        assert!(plain.0 > 0.004 && plain.1 > 0.3, "the unmodelled lag should bias the estimates: {plain:?}");
        assert!(modelled.0 < 1e-6 && modelled.1 < 1e-6, "modelled lag: {modelled:?}");
    }

    #[test]
    fn bad_designs_are_refused() {
        assert!(matches!(Kkf::new(&KkfDesign::thesis(0.0, true, 1e-3)), Err(KkfError::Parameter { what: "c", .. })));
        assert!(matches!(Kkf::new(&KkfDesign::thesis(20.0, true, f64::NAN)), Err(KkfError::Parameter { .. })));
        let rows = KkfRows { position: false, velocity: true, acceleration: false };
        let d = KkfDesign { c: 1.0, r: [1.0; 3], rows, noise: KkfNoise::PerSample, dt: 1e-3, velocity_lag: 0.0 };
        assert_eq!(Kkf::new(&d), Err(KkfError::NoPosition));
        for lag in [-1e-3, f64::NAN] {
            let d = KkfDesign { velocity_lag: lag, ..KkfDesign::thesis(20.0, false, 1e-3) };
            assert!(matches!(Kkf::new(&d), Err(KkfError::Parameter { what: "velocity_lag (≥ 0)", .. })));
        }
    }
}
