//! The emulator's realism options, shared by every command that runs a control loop on a `sim:`
//! bus (`run`, `demo`, `identify`, `check-model`). By default the emulated arm is as imperfect as
//! hardware ([`sim::presets::control`]: a seeded reality gap between records and plant, encoder
//! noise, velocities differenced from the encoder); `--ideal` is the perfect arm.

/// Emulator realism (`--bus sim:` only).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct EmuArgs {
    /// Emulator only: a perfect arm — the plant exactly as the records say, noise-free 65 536-count
    /// encoders, the plant's true velocity (an idealization: figures measured so are not results
    /// for a real arm).
    #[arg(long)]
    pub ideal: bool,
    /// Emulator only: seed of the reality gap between records and plant (masses ±5 %, centres of
    /// mass ±5 mm, inertias ±10 %, friction ±20 %; default 1).
    #[arg(long, value_name = "N")]
    pub reality_seed: Option<u64>,
    /// Emulator only: encoder noise, counts (standard deviation; default 0.5 of 524 288 counts
    /// per revolution, 0 with --ideal).
    #[arg(long, value_name = "COUNTS")]
    pub encoder_noise: Option<f64>,
    /// Emulator only: Gaussian noise on the velocity each drive reports, rad/s (m/s) (standard
    /// deviation; default 0).
    #[arg(long, value_name = "SIGMA")]
    pub velocity_noise: Option<f64>,
    /// Emulator only: cut-off of the drives' first-order velocity filter on the differenced
    /// encoder position, Hz (default 200; its lag is 1/(2π·HZ) s, 0.8 ms at 200 Hz). Not with
    /// --ideal, whose drives report the plant's true velocity.
    #[arg(long, value_name = "HZ")]
    pub velocity_cutoff: Option<f64>,
    /// Emulator only: bounded input disturbance on every joint, N·m (N): uniform in ±NM, drawn
    /// anew every 1 ms from the reality seed (thesis §3.6; default 0).
    #[arg(long, value_name = "NM")]
    pub disturbance: Option<f64>,
}

impl EmuArgs {
    /// Whether any option was given (a real bus refuses them).
    pub fn given(&self) -> bool {
        *self != EmuArgs::default()
    }

    /// The emulator options of a control run at `rate_hz` with these options; errors name the
    /// option and value.
    #[cfg(feature = "emulator")]
    pub fn options(&self, rate_hz: f64, fd: bool) -> Result<sim::emulator::EmulatorOptions, String> {
        if self.ideal && self.reality_seed.is_some() {
            return Err("--reality-seed: the --ideal arm has no reality gap; give one of the two".into());
        }
        let mut o = if self.ideal { sim::presets::ideal(rate_hz, fd) } else { sim::presets::control(rate_hz, fd) };
        if let Some(seed) = self.reality_seed {
            o.plant = sim::reality::RealityGap::seeded(seed).apply(o.plant);
        }
        if let Some(c) = self.encoder_noise {
            if !(c.is_finite() && c >= 0.0) {
                return Err(format!("--encoder-noise {c}: must be ≥ 0 counts"));
            }
            o.encoder_noise = c;
        }
        if let Some(s) = self.velocity_noise {
            if !(s.is_finite() && s >= 0.0) {
                return Err(format!("--velocity-noise {s}: must be ≥ 0 rad/s"));
            }
            o.velocity_noise = s;
        }
        if let Some(f) = self.velocity_cutoff {
            if self.ideal {
                return Err(format!(
                    "--velocity-cutoff {f}: the --ideal arm reports the plant's true velocity, no filter; give one of the two"
                ));
            }
            if !(f.is_finite() && f > 0.0) {
                return Err(format!("--velocity-cutoff {f}: must be a finite cut-off > 0 Hz"));
            }
            o.velocity = sim::emulator::VelocitySensing::Differenced { cutoff_hz: f };
        }
        if let Some(d) = self.disturbance {
            if !(d.is_finite() && d >= 0.0) {
                return Err(format!("--disturbance {d}: must be ≥ 0 N·m"));
            }
            o.plant.disturbance = Some((d, self.reality_seed.unwrap_or(1)));
        }
        Ok(o)
    }

    /// One line saying under which conditions a figure was measured.
    pub fn conditions(&self) -> String {
        if self.ideal {
            let mut s = "ideal arm (plant = records, true velocity".to_string();
            if let Some(c) = self.encoder_noise.filter(|c| *c > 0.0) {
                s += &format!(", encoder noise {c} counts");
            }
            if let Some(v) = self.velocity_noise.filter(|v| *v > 0.0) {
                s += &format!(", velocity noise {v} rad/s");
            }
            if let Some(d) = self.disturbance.filter(|d| *d > 0.0) {
                s += &format!(", input disturbance ±{d} N·m");
            }
            s + ")"
        } else {
            format!(
                "realistic arm (reality gap seed {}, encoder noise {} counts, differenced velocity filtered at {} Hz{}{})",
                self.reality_seed.unwrap_or(1),
                self.encoder_noise.unwrap_or(0.5),
                self.velocity_cutoff.unwrap_or(200.0),
                self.velocity_noise
                    .filter(|v| *v > 0.0)
                    .map_or(String::new(), |v| format!(", velocity noise {v} rad/s")),
                self.disturbance
                    .filter(|d| *d > 0.0)
                    .map_or(String::new(), |d| format!(", input disturbance ±{d} N·m"))
            )
        }
    }
}

#[cfg(all(test, feature = "emulator"))]
mod tests {
    use super::EmuArgs;
    use sim::emulator::VelocitySensing;

    #[test]
    fn velocity_cutoff_sets_the_drives_filter_and_bad_values_are_named() {
        let a = EmuArgs { velocity_cutoff: Some(1000.0), ..Default::default() };
        let o = a.options(1000.0, true).unwrap();
        assert_eq!(o.velocity, VelocitySensing::Differenced { cutoff_hz: 1000.0 });
        assert!(a.conditions().contains("filtered at 1000 Hz"), "{}", a.conditions());
        let d = EmuArgs::default().options(1000.0, true).unwrap();
        assert_eq!(d.velocity, VelocitySensing::Differenced { cutoff_hz: sim::presets::REALISTIC_VELOCITY_CUTOFF_HZ });
        for bad in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let e = EmuArgs { velocity_cutoff: Some(bad), ..Default::default() }.options(1000.0, true).unwrap_err();
            assert!(e.starts_with("--velocity-cutoff") && e.contains("> 0 Hz"), "{e}");
        }
        let e = EmuArgs { ideal: true, velocity_cutoff: Some(500.0), ..Default::default() }.options(1000.0, true);
        assert!(e.unwrap_err().contains("--ideal"));
    }
}
