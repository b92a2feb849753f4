//! The number types that modrob's generic algorithms run on.
//!
//! Model synthesis (eqs. 2.17–2.24 and their interval form of §3.4.3) and the Newton-Euler
//! recursion are written once, generic over [`Scalar`], and instantiated with `f64` and with the
//! outward-rounded [`Interval`](crate::interval::Interval).

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A field-like number type usable inside nalgebra matrices.
pub trait Scalar:
    Copy
    + Debug
    + PartialEq
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + num_traits::Zero
    + num_traits::One
{
    /// The exact value `v` (a degenerate interval for interval types).
    fn from_f64(v: f64) -> Self;
    /// `self · k` for a real constant `k`.
    fn scale(self, k: f64) -> Self {
        self * Self::from_f64(k)
    }
}

impl Scalar for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    fn scale(self, k: f64) -> Self {
        self * k
    }
}

/// A [`Scalar`] that can also carry the *kinematic* quantities of a recursion: joint positions and
/// everything computed from them (sin/cos of θ_i, angular velocities, accelerations).
///
/// Implemented by `f64` and by the Taylor jet [`Jet2`]; the interval type carries only dynamic
/// parameters and the forces and torques they produce (Alg. 4 keeps the forward recursion real).
pub trait Real: Scalar + core::ops::Mul<f64, Output = Self> {
    /// `(sin x, cos x)`.
    fn sin_cos(self) -> (Self, Self);
    /// The real value (the 0th Taylor coefficient for jets).
    fn value(self) -> f64;
}

impl Real for f64 {
    #[inline]
    fn sin_cos(self) -> (f64, f64) {
        f64::sin_cos(self)
    }
    #[inline]
    fn value(self) -> f64 {
        self
    }
}

/// A second-order Taylor jet in time: a quantity `x(t)` together with `ẋ` and `ẍ` at the same
/// instant. Arithmetic follows the product and chain rules, so a recursion evaluated on jets whose
/// inputs are `(q, q̇, q̈)`, `(q̇, q̈, q⁽³⁾)`, `(q̈, q⁽³⁾, q⁽⁴⁾)` returns `(τ, τ̇, τ̈)` exactly (up to
/// rounding): this gives NEA' and NEA'' of thesis §4.5 from the one Newton-Euler recursion.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Jet2 {
    /// x.
    pub v: f64,
    /// dx/dt.
    pub d1: f64,
    /// d²x/dt².
    pub d2: f64,
}

impl Jet2 {
    /// The jet `(v, d1, d2)`.
    #[inline]
    pub const fn new(v: f64, d1: f64, d2: f64) -> Self {
        Jet2 { v, d1, d2 }
    }
    /// A constant (zero derivatives).
    #[inline]
    pub const fn constant(v: f64) -> Self {
        Jet2 { v, d1: 0.0, d2: 0.0 }
    }
}

impl Add for Jet2 {
    type Output = Jet2;
    #[inline]
    fn add(self, r: Jet2) -> Jet2 {
        Jet2::new(self.v + r.v, self.d1 + r.d1, self.d2 + r.d2)
    }
}
impl Sub for Jet2 {
    type Output = Jet2;
    #[inline]
    fn sub(self, r: Jet2) -> Jet2 {
        Jet2::new(self.v - r.v, self.d1 - r.d1, self.d2 - r.d2)
    }
}
impl Neg for Jet2 {
    type Output = Jet2;
    #[inline]
    fn neg(self) -> Jet2 {
        Jet2::new(-self.v, -self.d1, -self.d2)
    }
}
impl Mul for Jet2 {
    type Output = Jet2;
    /// Leibniz rule: (ab)'' = a''b + 2a'b' + ab''.
    #[inline]
    fn mul(self, r: Jet2) -> Jet2 {
        Jet2::new(self.v * r.v, self.d1 * r.v + self.v * r.d1, self.d2 * r.v + 2.0 * self.d1 * r.d1 + self.v * r.d2)
    }
}
impl core::ops::Mul<f64> for Jet2 {
    type Output = Jet2;
    #[inline]
    fn mul(self, k: f64) -> Jet2 {
        Jet2::new(self.v * k, self.d1 * k, self.d2 * k)
    }
}
impl core::ops::Mul<Jet2> for f64 {
    type Output = Jet2;
    #[inline]
    fn mul(self, j: Jet2) -> Jet2 {
        j * self
    }
}
impl Div for Jet2 {
    type Output = Jet2;
    /// Quotient rule; a zero divisor value gives non-finite components.
    #[inline]
    fn div(self, r: Jet2) -> Jet2 {
        let q = self.v / r.v;
        let q1 = (self.d1 - q * r.d1) / r.v;
        let q2 = (self.d2 - 2.0 * q1 * r.d1 - q * r.d2) / r.v;
        Jet2::new(q, q1, q2)
    }
}
impl AddAssign for Jet2 {
    #[inline]
    fn add_assign(&mut self, r: Jet2) {
        *self = *self + r;
    }
}
impl SubAssign for Jet2 {
    #[inline]
    fn sub_assign(&mut self, r: Jet2) {
        *self = *self - r;
    }
}
impl MulAssign for Jet2 {
    #[inline]
    fn mul_assign(&mut self, r: Jet2) {
        *self = *self * r;
    }
}
impl DivAssign for Jet2 {
    #[inline]
    fn div_assign(&mut self, r: Jet2) {
        *self = *self / r;
    }
}
impl num_traits::Zero for Jet2 {
    #[inline]
    fn zero() -> Self {
        Jet2::constant(0.0)
    }
    fn is_zero(&self) -> bool {
        self.v == 0.0 && self.d1 == 0.0 && self.d2 == 0.0
    }
}
impl num_traits::One for Jet2 {
    #[inline]
    fn one() -> Self {
        Jet2::constant(1.0)
    }
}
impl Scalar for Jet2 {
    #[inline]
    fn from_f64(v: f64) -> Self {
        Jet2::constant(v)
    }
    #[inline]
    fn scale(self, k: f64) -> Self {
        self * k
    }
}
impl Real for Jet2 {
    /// Chain rule: sin(x)'' = cos(x) ẍ − sin(x) ẋ².
    #[inline]
    fn sin_cos(self) -> (Jet2, Jet2) {
        let (s, c) = self.v.sin_cos();
        let d1s = self.d1 * self.d1;
        (Jet2::new(s, c * self.d1, c * self.d2 - s * d1s), Jet2::new(c, -s * self.d1, -s * self.d2 - c * d1s))
    }
    #[inline]
    fn value(self) -> f64 {
        self.v
    }
}

/// `sign(x)` with `sign(0) = 0`.
#[inline]
pub fn sign0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod jet_tests {
    use super::*;

    #[test]
    fn jet_of_sin_times_square_matches_closed_form_derivatives() {
        // x(t) = 0.3 + 2t + 0.5·1.5 t², f = sin(x)·x²  at t = 0.
        let x = Jet2::new(0.3, 2.0, 1.5);
        let f = x.sin_cos().0 * x * x;
        let (v, d, dd) = (0.3f64, 2.0f64, 1.5f64);
        let f1 = v.cos() * d * v * v + v.sin() * 2.0 * v * d;
        let f2 = (-v.sin() * d * d + v.cos() * dd) * v * v
            + 2.0 * v.cos() * d * 2.0 * v * d
            + v.sin() * 2.0 * (d * d + v * dd);
        assert!((f.v - v.sin() * v * v).abs() < 1e-15);
        assert!((f.d1 - f1).abs() < 1e-13, "{} {}", f.d1, f1);
        assert!((f.d2 - f2).abs() < 1e-12, "{} {}", f.d2, f2);
        let q = f / x;
        assert!((q.d1 - (v.cos() * d * v + v.sin() * d)).abs() < 1e-12);
    }
}
