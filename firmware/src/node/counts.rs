//! The fixed-point counts of the feedback and command frames (protocol `can::cyclic`), computed in
//! single precision so that an M4F needs no soft-float f64.

/// [`Feedback::position_from_rad`] in single precision: `rad · 2²⁰` is exact in f32 (a power of two),
/// so the count equals the f64 computation for every f32 input, without soft-float f64 on an M4F.
pub fn position_counts(rad: f32) -> i32 {
    if !rad.is_finite() {
        return 0;
    }
    let c = libm::roundf(rad * 1_048_576.0);
    // |c| < 2^24 · 2^104: wrap into 24 bits through i64 where it fits, else through the f32 modulo.
    let c = if libm::fabsf(c) < 9.0e18 { c as i64 } else { libm::fmodf(c, 16_777_216.0) as i64 };
    let m = c.rem_euclid(1 << 24);
    (if m >= 1 << 23 { m - (1 << 24) } else { m }) as i32
}

/// [`Feedback::velocity_from_rad_s`] in single precision (`rad/s · 2¹⁰`, saturating).
pub fn velocity_counts(rad_s: f32) -> i16 {
    counts16(rad_s, 1024.0)
}

/// [`MotorFeedback::velocity_from_rad_s`] in single precision (`rad/s · 2¹²`, saturating at ±8
/// rad/s).
pub fn motor_velocity_counts(rad_s: f32) -> i16 {
    counts16(rad_s, 4096.0)
}

/// `x · per_unit` rounded and saturated to i16 (NaN gives 0); `per_unit` a power of two, so the
/// product is exact.
fn counts16(x: f32, per_unit: f32) -> i16 {
    if x.is_nan() {
        return 0;
    }
    libm::roundf(x * per_unit).clamp(i16::MIN as f32, i16::MAX as f32) as i16
}

/// A Q15 fraction (−1 … 1) from its raw value.
pub(super) fn q15(raw: i16) -> f32 {
    raw as f32 / 32768.0
}

/// `x` (−1 … 1) as Q15, saturating (non-finite gives 0).
pub(super) fn to_q15(x: f32) -> i16 {
    if !x.is_finite() {
        return 0;
    }
    libm::roundf(x * 32768.0).clamp(-32767.0, 32767.0) as i16
}
