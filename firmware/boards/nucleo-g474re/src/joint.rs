//! The joint I/O of the board ([`firmware::JointIo`], one rigid joint, index 0): a quadrature
//! encoder on TIM2 (encoder mode) for the link-side position, and a DAC output as the power
//! stage's torque/current reference, with an enable line and a brake-release line.
//!
//! **Out of scope: the power stage itself.** The board outputs a reference signal only — DAC1
//! channel 1 (PA4), 0..3.3 V, mid-scale (code 2048, ≈ 1.65 V) for zero, full scale ±
//! [`REFERENCE_FULL_SCALE`] in the node's control unit (N·m in torque mode, A in current mode) —
//! and the enable line (PB0, high = power stage enabled) that an external motor driver must
//! obey. Both lines are low/high-impedance after reset and while the MCU is held in reset by the
//! watchdog: the driver's enable input needs a pull-down so that it is off then.
//!
//! Enable follows the brake: the node releases the brake exactly while it wants torque
//! (operation enabled, a stop reaction's deceleration or servo hold) and engages it, with zero
//! output, otherwise; so [`JointIo::set_brake`] drives both the brake-release line (PC1, high =
//! released) and the enable line, and an engaged brake also forces the reference to zero.

use embassy_stm32::dac::{DacChannel, Value};
use embassy_stm32::gpio::Output;
use embassy_stm32::mode::Blocking;
use embassy_stm32::peripherals::TIM2;
use embassy_stm32::timer::qei::Qei;
use firmware::{Aux, JointIo, JointSample, SensorFault};

/// Encoder counts per link revolution: a 4096-line (pulses per revolution) incremental encoder on
/// the link side, decoded ×4 by the timer (both edges of A and B). Change it for another
/// encoder.
pub const COUNTS_PER_REV: u32 = 4 * 4096;
/// Link angle per encoder count, rad.
pub const RAD_PER_COUNT: f32 = core::f32::consts::TAU / COUNTS_PER_REV as f32;
/// The commanded value (N·m or A, the node's `ControlMode`) that drives the reference output to
/// full scale (0 V for −, 3.3 V for +); the power stage must be calibrated to the same scale.
/// Values beyond it are clipped (the node has already saturated them with the record's limits).
pub const REFERENCE_FULL_SCALE: f32 = 40.0;
/// DAC code of zero torque (mid-scale of the 12-bit DAC).
pub const REFERENCE_ZERO: u16 = 2048;

/// The board's joint: encoder, reference output, enable and brake lines.
pub struct EncoderJoint {
    qei: Qei<'static, TIM2>,
    reference: DacChannel<'static, Blocking>,
    enable: Output<'static>,
    brake_release: Output<'static>,
    /// The timer count at the last sample (the timer counts 16 bits; the difference of two
    /// samples is taken modulo 2^16, so the joint may turn less than 2^15 counts per sample).
    last_count: u16,
    /// Counts since boot (the encoder is incremental: position 0 is where the joint was at power
    /// up; the record's calibration offset is added by the node).
    counts: i64,
    /// Position and time of the previous sample, for the velocity.
    last: Option<(f32, u64)>,
}

impl EncoderJoint {
    /// Takes the peripherals, drives the reference to zero, the enable line low and the brake
    /// engaged.
    pub fn new(
        qei: Qei<'static, TIM2>,
        reference: DacChannel<'static, Blocking>,
        enable: Output<'static>,
        brake_release: Output<'static>,
    ) -> Self {
        let last_count = qei.count();
        let mut j = EncoderJoint { qei, reference, enable, brake_release, last_count, counts: 0, last: None };
        j.set_brake(0, true);
        j
    }

    /// The DAC code of `value` (N·m or A): mid-scale ± full scale, clipped.
    pub fn reference_code(value: f32) -> u16 {
        let x = if value.is_finite() { (value / REFERENCE_FULL_SCALE).clamp(-1.0, 1.0) } else { 0.0 };
        (REFERENCE_ZERO as f32 + x * 2047.0 + 0.5) as u16
    }
}

impl JointIo for EncoderJoint {
    /// Position from the encoder counts; velocity as the position difference over the time since
    /// the previous sample (once per SYNC); no auxiliary sensor, no motor-side encoder (a rigid
    /// joint).
    fn sample(&mut self, joint: u8) -> Result<JointSample, SensorFault> {
        if joint != 0 {
            return Err(SensorFault);
        }
        let count = self.qei.count();
        self.counts += count.wrapping_sub(self.last_count) as i16 as i64;
        self.last_count = count;
        let position = self.counts as f32 * RAD_PER_COUNT;
        let now = embassy_time::Instant::now().as_micros();
        let velocity = match self.last {
            Some((p, t)) if now > t => (position - p) / ((now - t) as f32 * 1e-6),
            _ => 0.0,
        };
        self.last = Some((position, now));
        Ok(JointSample { position, velocity, aux: Aux::None, motor: None })
    }

    fn command(&mut self, joint: u8, value: f32) {
        if joint == 0 {
            self.reference.set(Value::Bit12Right(Self::reference_code(value)));
        }
    }

    fn set_brake(&mut self, joint: u8, engaged: bool) {
        if joint != 0 {
            return;
        }
        if engaged {
            self.reference.set(Value::Bit12Right(REFERENCE_ZERO));
            self.enable.set_low();
            self.brake_release.set_low();
        } else {
            self.brake_release.set_high();
            self.enable.set_high();
        }
    }
}
