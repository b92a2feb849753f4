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
                "realistic arm (reality gap seed {}, encoder noise {} counts, differenced velocity{}{})",
                self.reality_seed.unwrap_or(1),
                self.encoder_noise.unwrap_or(0.5),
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
