//! The drives' position encoders and velocity estimates (issue 11, item 4: an emulator as
//! imperfect as hardware).
//!
//! A real drive measures no velocity: it differences its encoder at its own sample rate and
//! filters the result. [`VelocitySensing::Differenced`] does that here: after every plant
//! sub-step (the drive's sample rate, 10 kHz by default) each joint's position is quantized to the
//! encoder step (plus Gaussian noise in counts, [`super::EmulatorOptions::encoder_noise`]), the
//! difference quotient of two consecutive samples goes through a first-order low-pass of
//! cut-off f_c, and the node reads the last quantized position and the filtered velocity at its
//! SYNC. [`VelocitySensing::Plant`] is the idealization the emulator had before: the plant's true
//! velocity rounded to one encoder step per second.
//!
//! An elastic joint's drive has a second, motor-side encoder reading the plant's θ, θ̇
//! (link-referred, [`crate::plant::Plant::theta`]). It sits on the motor shaft, before the gear:
//! with as many counts per motor revolution as the link encoder has per link revolution its
//! link-referred step is σ_r times finer (the link encoder's step / gear ratio; 100× for the
//! §4.7.1 arms — which is what makes τ_e = K(θ − q) usable: with the link encoder's step, one count
//! of deflection would be 0.45 N·m at K = 4650 N·m/rad). Same noise in counts and the same
//! velocity sensing, from its own noise stream, so the link side reads exactly what it read
//! before. Rigid joints have none.

use std::f64::consts::PI;

/// How the emulated drives obtain the joint velocity they report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VelocitySensing {
    /// The plant's true q̇ rounded to the encoder step (no real drive can do this: `--ideal`).
    Plant,
    /// Differenced from the quantized position at every sub-step and low-pass filtered with
    /// cut-off `cutoff_hz` (first order): what a drive does.
    Differenced { cutoff_hz: f64 },
}

pub(super) use crate::noise::SplitMix64 as Rng;

#[derive(Clone, Copy, Debug, Default)]
struct Estimate {
    /// Last quantized position, rad (m).
    q: f64,
    /// Filtered velocity, rad/s (m/s).
    v: f64,
    /// `false` until the first sample after a reset.
    init: bool,
}

impl Estimate {
    /// One encoder sample `x` (true velocity `xd`) with `noise` counts, step `lsb`, filter gain
    /// `alpha` after `dt` s.
    fn sample(&mut self, x: f64, xd: f64, lsb: f64, noise: f64, alpha: f64, dt: f64) {
        let xm = (x / lsb + noise).round() * lsb;
        if self.init && dt > 0.0 {
            self.v += alpha * ((xm - self.q) / dt - self.v);
        } else {
            self.v = (xd / lsb).round() * lsb;
            self.init = true;
        }
        self.q = xm;
    }
}

/// The encoders of every joint of the chain (indexed like the plant's joints): the link encoder
/// of every joint, and the motor encoder of every elastic one.
#[derive(Clone, Debug)]
pub(super) struct Encoders {
    /// Encoder step per joint, rad (m).
    lsb: Vec<f64>,
    /// Link-referred step of each joint's motor encoder, rad (m) (unused for rigid joints).
    motor_lsb: Vec<f64>,
    /// Noise, counts (standard deviation).
    noise: f64,
    sensing: VelocitySensing,
    rng: Rng,
    est: Vec<Estimate>,
    /// Per joint: `Some` estimate of the motor encoder of an elastic joint.
    motor: Vec<Option<Estimate>>,
    /// The motor encoders' noise (a stream of its own: the link side is unchanged by them).
    motor_rng: Rng,
}

impl Encoders {
    /// The encoders of joints with steps `lsb`; joint `j` has a motor encoder of link-referred
    /// step `motor_lsb[j]` iff that is `Some`.
    pub(super) fn new(
        lsb: Vec<f64>,
        motor_lsb: &[Option<f64>],
        noise: f64,
        sensing: VelocitySensing,
        seed: u64,
    ) -> Self {
        let est = vec![Estimate::default(); lsb.len()];
        let motor = (0..lsb.len()).map(|j| motor_lsb.get(j).copied().flatten().map(|_| Estimate::default())).collect();
        let motor_steps = (0..lsb.len()).map(|j| motor_lsb.get(j).copied().flatten().unwrap_or(lsb[j])).collect();
        Encoders {
            lsb,
            motor_lsb: motor_steps,
            noise,
            sensing,
            rng: Rng(seed ^ 0x5EED_E4C0_DE12_3457),
            est,
            motor,
            motor_rng: Rng(seed ^ 0x3070_12E4_C0DE_7B1D),
        }
    }

    /// Forgets the estimates (the plant was rebuilt or its state set): the next sample starts
    /// each joint's estimate at the plant's state.
    pub(super) fn reset(&mut self) {
        for e in self.est.iter_mut().chain(self.motor.iter_mut().flatten()) {
            e.init = false;
        }
    }

    /// Samples every joint after a plant sub-step of `dt` s, positions `q` and true velocities `qd`
    /// of the plant's joints, and the motor encoders of the elastic ones at the plant's motor
    /// side `theta`, `theta_d` (link-referred) (no-op for [`VelocitySensing::Plant`]).
    pub(super) fn update(&mut self, q: &[f64], qd: &[f64], theta: &[f64], theta_d: &[f64], dt: f64) {
        let VelocitySensing::Differenced { cutoff_hz } = self.sensing else { return };
        let alpha = dt / (dt + 1.0 / (2.0 * PI * cutoff_hz));
        for j in 0..q.len().min(self.est.len()) {
            let noise = if self.noise > 0.0 { self.noise * self.rng.gauss() } else { 0.0 };
            self.est[j].sample(q[j], qd[j], self.lsb[j], noise, alpha, dt);
        }
        for j in 0..theta.len().min(theta_d.len()).min(self.motor.len()) {
            let Some(e) = self.motor[j].as_mut() else { continue };
            let noise = if self.noise > 0.0 { self.noise * self.motor_rng.gauss() } else { 0.0 };
            e.sample(theta[j], theta_d[j], self.motor_lsb[j], noise, alpha, dt);
        }
    }

    /// The drive's measurement of joint `j`, `(q, q̇)`, for [`VelocitySensing::Differenced`] once it
    /// has sampled since the last reset; `None` otherwise.
    pub(super) fn read(&self, j: usize) -> Option<(f64, f64)> {
        match self.sensing {
            VelocitySensing::Differenced { .. } => self.est.get(j).filter(|e| e.init).map(|e| (e.q, e.v)),
            VelocitySensing::Plant => None,
        }
    }

    /// The motor encoder's measurement of elastic joint `j`, `(θ, θ̇)` link-referred, as [`Encoders::read`];
    /// `None` also for a rigid joint.
    pub(super) fn read_motor(&self, j: usize) -> Option<(f64, f64)> {
        match self.sensing {
            VelocitySensing::Differenced { .. } => {
                self.motor.get(j).copied().flatten().filter(|e| e.init).map(|e| (e.q, e.v))
            }
            VelocitySensing::Plant => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A joint moving at constant speed: the estimate settles to the speed within the encoder
    /// step per sample period (the quantization of a difference quotient), with the filter's lag;
    /// a joint at rest reads 0.
    #[test]
    fn differenced_velocity_follows_a_ramp_and_rests_at_zero() {
        let lsb = 2.0 * PI / 65_536.0;
        let mut enc = Encoders::new(vec![lsb, lsb], &[], 0.0, VelocitySensing::Differenced { cutoff_hz: 200.0 }, 1);
        let (dt, speed) = (1e-4, 0.7);
        for k in 0..2000 {
            let t = k as f64 * dt;
            enc.update(&[speed * t, 0.3], &[speed, 0.0], &[], &[], dt);
        }
        let (q, v) = enc.read(0).unwrap();
        assert!((q - speed * 1999.0 * dt).abs() <= lsb / 2.0 + 1e-12, "{q}");
        // Filtered quantization error of the difference quotient (steps of lsb / dt = 0.96 rad/s):
        // measured 5.16e-2 rad/s (2026-12-17, `cargo test -p modrob-sim --lib encoder`); 3× bound.
        assert!((v - speed).abs() <= 3.0 * 5.16e-2, "{v}");
        assert_eq!(enc.read(1).unwrap().1, 0.0);
        enc.reset();
        assert!(enc.read(0).is_none());
    }

    /// The motor encoder of an elastic joint reads θ as the link encoder reads q (same step, same
    /// filter), from its own noise stream: with it, the link side reads what it read without it,
    /// and a rigid joint has none.
    #[test]
    fn motor_encoder_reads_theta_like_the_link_encoder_and_leaves_the_link_side_unchanged() {
        let lsb = 2.0 * PI / 65_536.0;
        let sensing = VelocitySensing::Differenced { cutoff_hz: 200.0 };
        let mut with = Encoders::new(vec![lsb, lsb], &[None, Some(lsb)], 1.0, sensing, 9);
        let mut without = Encoders::new(vec![lsb, lsb], &[], 1.0, sensing, 9);
        let (dt, speed) = (1e-4, 0.7);
        for k in 0..2000 {
            let t = k as f64 * dt;
            let (q, theta) = ([speed * t, 0.3], [speed * t, 0.3 + 0.01 * t]);
            with.update(&q, &[speed, 0.0], &theta, &[speed, 0.01], dt);
            without.update(&q, &[speed, 0.0], &theta, &[speed, 0.01], dt);
            assert_eq!(with.read(0), without.read(0));
            assert_eq!(with.read(1), without.read(1));
        }
        assert!(with.read_motor(0).is_none() && without.read_motor(1).is_none(), "rigid: no motor encoder");
        let (theta, theta_d) = with.read_motor(1).unwrap();
        let true_theta = 0.3 + 0.01 * 1999.0 * dt;
        // Whole steps, within one step + 4σ of the noise (1 count) of the true θ.
        assert!(((theta / lsb) - (theta / lsb).round()).abs() < 1e-6);
        assert!((theta - true_theta).abs() <= 5.0 * lsb, "{theta} vs {true_theta}");
        assert!(theta_d.abs() < 1.0, "{theta_d}");
        with.reset();
        assert!(with.read_motor(1).is_none());
        assert!(Encoders::new(vec![lsb], &[Some(lsb)], 0.0, VelocitySensing::Plant, 1).read_motor(0).is_none());
    }

    /// The first-order filter's step response: 63 % after one time constant 1/(2π f_c).
    #[test]
    fn the_filter_has_its_time_constant() {
        let lsb = 1e-9;
        let fc = 100.0;
        let mut enc = Encoders::new(vec![lsb], &[], 0.0, VelocitySensing::Differenced { cutoff_hz: fc }, 1);
        let dt = 1e-5;
        enc.update(&[0.0], &[0.0], &[], &[], dt);
        let tau = 1.0 / (2.0 * PI * fc);
        let steps = (tau / dt).round() as usize;
        for k in 1..=steps {
            enc.update(&[k as f64 * dt], &[1.0], &[], &[], dt);
        }
        let v = enc.read(0).unwrap().1;
        assert!((v - (1.0 - (-1.0f64).exp())).abs() < 0.01, "{v}");
    }

    /// Encoder noise makes the estimate noisy but unbiased at rest, and the plant mode reads
    /// nothing here (the node samples the plant directly then).
    #[test]
    fn noise_is_unbiased_and_plant_mode_has_no_estimate() {
        let lsb = 2.0 * PI / 524_288.0;
        let mut enc = Encoders::new(vec![lsb], &[], 1.0, VelocitySensing::Differenced { cutoff_hz: 200.0 }, 3);
        let (mut sum, mut sq, n) = (0.0, 0.0, 20_000);
        for _ in 0..n {
            enc.update(&[0.1], &[0.0], &[], &[], 1e-4);
            let v = enc.read(0).unwrap().1;
            sum += v;
            sq += v * v;
        }
        let (mean, sd) = (sum / n as f64, (sq / n as f64).sqrt());
        assert!(sd > 0.0 && mean.abs() < 0.1 * sd, "mean {mean}, sd {sd}");
        let plant = Encoders::new(vec![lsb], &[], 1.0, VelocitySensing::Plant, 3);
        assert!(plant.read(0).is_none());
    }
}
