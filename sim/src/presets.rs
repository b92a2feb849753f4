//! Emulator set-ups the coordinator uses (so that the host never names firmware types).

use crate::bus::BusTiming;
use crate::emulator::{EmulatorOptions, VelocitySensing};
use crate::reality::RealityGap;

/// Encoder counts per joint revolution of [`control`]: a 12-bit motor encoder behind a 1:128 gear.
pub const REALISTIC_ENCODER_COUNTS: f64 = 524_288.0;
/// Encoder noise of [`control`], counts (standard deviation).
pub const REALISTIC_ENCODER_NOISE: f64 = 0.5;
/// Cut-off of the drives' velocity filter in [`control`], Hz.
pub const REALISTIC_VELOCITY_CUTOFF_HZ: f64 = 200.0;
/// Seed of the reality gap of [`control`].
pub const REALISTIC_REALITY_SEED: u64 = 1;

/// Emulator options for a control run at `rate_hz` on an arm as imperfect as a real one (issue
/// 11, item 4): the bus and nodes of [`ideal`], plus encoders of [`REALISTIC_ENCODER_COUNTS`]
/// with [`REALISTIC_ENCODER_NOISE`] counts of noise, velocities differenced from them at every
/// sub-step and filtered at [`REALISTIC_VELOCITY_CUTOFF_HZ`] (as a drive does, instead of the
/// plant's true velocity), and a plant that differs from the records by the
/// [`crate::reality::RealityGap`] of seed [`REALISTIC_REALITY_SEED`] (masses ±5 %, COMs ±5 mm,
/// inertias ±10 %, friction ±20 %).
pub fn control(rate_hz: f64, fd: bool) -> EmulatorOptions {
    let o = ideal(rate_hz, fd);
    EmulatorOptions {
        encoder_counts: REALISTIC_ENCODER_COUNTS,
        encoder_noise: REALISTIC_ENCODER_NOISE,
        velocity: VelocitySensing::Differenced { cutoff_hz: REALISTIC_VELOCITY_CUTOFF_HZ },
        plant: RealityGap::seeded(REALISTIC_REALITY_SEED).apply(o.plant.clone()),
        ..o
    }
}

/// Emulator options for a control run at `rate_hz` on a perfect arm (`--ideal`): CAN FD
/// 1 Mbit/s arbitration, 5 Mbit/s data (or classic CAN at 1 Mbit/s when `fd` is false), every
/// node told the SYNC period (so its command watchdog is `watchdog_cycles` periods, at most
/// 10 ms), the plant exactly as the records say, noise-free encoders of 65 536 counts per
/// revolution and the plant's true velocity rounded to the encoder step. What a joint does on a
/// quick stop or fault — brake, or servo hold without a brake — is its record's stop reaction,
/// the firmware's default.
pub fn ideal(rate_hz: f64, fd: bool) -> EmulatorOptions {
    let timing = if fd {
        BusTiming::Fd { nominal: 1_000_000, data: 5_000_000 }
    } else {
        BusTiming::Classic { bitrate: 1_000_000 }
    };
    let d = EmulatorOptions::default();
    let cycle_us = (1e6 / rate_hz.clamp(1.0, 10_000.0)).round() as u32;
    EmulatorOptions { timing, node: firmware::Config { cycle_us, fd, ..d.node }, ..d }
}

/// The nodes' command watchdog for these options: `(cycles, µs)`.
pub fn watchdog(o: &EmulatorOptions) -> (u8, u64) {
    o.node.watchdog()
}
