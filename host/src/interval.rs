//! Closed real intervals with outward rounding (thesis §3.3, Definitions 4 and 5).
//!
//! Written by hand because the well-kept crate, `inari`, needs x86-64 SIMD and `std` and so cannot
//! follow the controller onto an embedded target; this type uses only `core` float operations.
//! Rounding: every endpoint is computed in round-to-nearest together with its exact rounding error
//! (TwoSum for sums and differences, a fused multiply-add for products and quotients), and is moved
//! one ulp outward (`f64::next_down` / `next_up`) exactly when the rounded value lies on the wrong
//! side of the exact one. So every interval contains the exact result of the set operation — the
//! enclosure survives floating-point rounding — and exact results (sums of zeros, products by 1)
//! are not widened, which keeps zero-width data zero-width and keeps subnormal dust out. Near the
//! underflow range, where the error terms are no longer exact, the endpoint is always widened.

use crate::scalar::Scalar;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A closed interval `[lo, hi]`, `lo ≤ hi`; `lo = −∞` and `hi = +∞` are allowed (unbounded).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

#[inline]
fn down(v: f64) -> f64 {
    v.next_down()
}
#[inline]
fn up(v: f64) -> f64 {
    v.next_up()
}

/// Below this magnitude a product's FMA residual may be inexact (gradual underflow): widen always.
const TINY: f64 = 1e-290;

/// Rounding error e of s = fl(a + b): a + b = s + e exactly (TwoSum; NaN for infinite operands).
#[inline]
fn two_sum_err(a: f64, b: f64, s: f64) -> f64 {
    let bb = s - a;
    (a - (s - bb)) + (b - bb)
}
#[inline]
fn add_down(a: f64, b: f64) -> f64 {
    let s = a + b;
    if s == f64::INFINITY {
        return f64::MAX;
    }
    if two_sum_err(a, b, s) < 0.0 {
        down(s)
    } else {
        s
    }
}
#[inline]
fn add_up(a: f64, b: f64) -> f64 {
    let s = a + b;
    if s == f64::NEG_INFINITY {
        return f64::MIN;
    }
    if two_sum_err(a, b, s) > 0.0 {
        up(s)
    } else {
        s
    }
}
/// (a·b rounded down, a·b rounded up); 0·∞ is taken as 0 (the limit for bounded members).
#[inline]
fn mul_bounds(a: f64, b: f64) -> (f64, f64) {
    if a == 0.0 || b == 0.0 {
        return (0.0, 0.0);
    }
    let p = a * b;
    if !p.is_finite() {
        return if p > 0.0 { (f64::MAX, p) } else { (p, f64::MIN) };
    }
    if p.abs() < TINY {
        return (down(p), up(p));
    }
    let e = a.mul_add(b, -p); // exact: a·b = p + e
    (if e < 0.0 { down(p) } else { p }, if e > 0.0 { up(p) } else { p })
}
/// (a/b rounded down, a/b rounded up) for b ≠ 0.
#[inline]
fn div_bounds(a: f64, b: f64) -> (f64, f64) {
    let q = a / b;
    if !q.is_finite() || q.abs() < TINY || b.abs() < TINY {
        return (down(q), up(q));
    }
    let r = (-q).mul_add(b, a); // exact: a = q·b + r, so a/b = q + r/b
    let sign = r * b.signum();
    (if sign < 0.0 { down(q) } else { q }, if sign > 0.0 { up(q) } else { q })
}

impl Interval {
    /// The whole real line.
    pub const ENTIRE: Interval = Interval { lo: f64::NEG_INFINITY, hi: f64::INFINITY };

    /// `[lo, hi]`; the endpoints are swapped if given in the wrong order, NaN gives [`Self::ENTIRE`].
    pub fn new(lo: f64, hi: f64) -> Self {
        if lo.is_nan() || hi.is_nan() {
            Self::ENTIRE
        } else if lo <= hi {
            Interval { lo, hi }
        } else {
            Interval { lo: hi, hi: lo }
        }
    }
    /// The degenerate interval `[v, v]`.
    pub const fn point(v: f64) -> Self {
        Interval { lo: v, hi: v }
    }
    /// `hi − lo` (rounded up).
    pub fn width(&self) -> f64 {
        up(self.hi - self.lo)
    }
    /// Midpoint.
    pub fn mid(&self) -> f64 {
        0.5 * self.lo + 0.5 * self.hi
    }
    /// Largest magnitude of a member, `max(|lo|, |hi|)`.
    pub fn mag(&self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }
    /// Whether `v` lies in the interval.
    pub fn contains(&self, v: f64) -> bool {
        self.lo <= v && v <= self.hi
    }
    /// Whether `other ⊆ self`.
    pub fn encloses(&self, other: &Interval) -> bool {
        self.lo <= other.lo && other.hi <= self.hi
    }
    /// Smallest interval containing both.
    pub fn hull(&self, other: &Interval) -> Interval {
        Interval { lo: self.lo.min(other.lo), hi: self.hi.max(other.hi) }
    }
    /// Intersection, `None` if disjoint.
    pub fn intersect(&self, other: &Interval) -> Option<Interval> {
        let lo = self.lo.max(other.lo);
        let hi = self.hi.min(other.hi);
        (lo <= hi).then_some(Interval { lo, hi })
    }
    /// `{x² : x ∈ self}` (tighter than `self * self`, which ignores that both factors are equal).
    pub fn sqr(&self) -> Interval {
        let (a, b) = (mul_bounds(self.lo, self.lo), mul_bounds(self.hi, self.hi));
        if self.lo >= 0.0 {
            Interval { lo: a.0.max(0.0), hi: b.1 }
        } else if self.hi <= 0.0 {
            Interval { lo: b.0.max(0.0), hi: a.1 }
        } else {
            Interval { lo: 0.0, hi: a.1.max(b.1) }
        }
    }
}

impl Add for Interval {
    type Output = Interval;
    fn add(self, r: Interval) -> Interval {
        Interval { lo: add_down(self.lo, r.lo), hi: add_up(self.hi, r.hi) }
    }
}
impl Sub for Interval {
    type Output = Interval;
    fn sub(self, r: Interval) -> Interval {
        Interval { lo: add_down(self.lo, -r.hi), hi: add_up(self.hi, -r.lo) }
    }
}
impl Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        Interval { lo: -self.hi, hi: -self.lo }
    }
}
impl Mul for Interval {
    type Output = Interval;
    fn mul(self, r: Interval) -> Interval {
        let p = [
            mul_bounds(self.lo, r.lo),
            mul_bounds(self.lo, r.hi),
            mul_bounds(self.hi, r.lo),
            mul_bounds(self.hi, r.hi),
        ];
        let lo = p.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
        let hi = p.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
        Interval { lo, hi }
    }
}
impl Div for Interval {
    type Output = Interval;
    /// Division; a divisor containing 0 gives [`Interval::ENTIRE`].
    fn div(self, r: Interval) -> Interval {
        if r.lo <= 0.0 && r.hi >= 0.0 {
            return Interval::ENTIRE;
        }
        let p = [
            div_bounds(self.lo, r.lo),
            div_bounds(self.lo, r.hi),
            div_bounds(self.hi, r.lo),
            div_bounds(self.hi, r.hi),
        ];
        let lo = p.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
        let hi = p.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
        Interval { lo, hi }
    }
}
impl Mul<f64> for Interval {
    type Output = Interval;
    /// `[x]·k` for a real `k` (the fast path of Definition 5 when one factor is degenerate: two
    /// products instead of four).
    #[inline]
    fn mul(self, k: f64) -> Interval {
        self.scale(k)
    }
}
impl Mul<Interval> for f64 {
    type Output = Interval;
    #[inline]
    fn mul(self, x: Interval) -> Interval {
        x.scale(self)
    }
}
impl From<f64> for Interval {
    /// The degenerate interval `[v, v]` (Definition 2).
    #[inline]
    fn from(v: f64) -> Interval {
        Interval::point(v)
    }
}
impl AddAssign for Interval {
    fn add_assign(&mut self, r: Interval) {
        *self = *self + r;
    }
}
impl SubAssign for Interval {
    fn sub_assign(&mut self, r: Interval) {
        *self = *self - r;
    }
}
impl MulAssign for Interval {
    fn mul_assign(&mut self, r: Interval) {
        *self = *self * r;
    }
}
impl DivAssign for Interval {
    fn div_assign(&mut self, r: Interval) {
        *self = *self / r;
    }
}
impl num_traits::Zero for Interval {
    fn zero() -> Self {
        Interval::point(0.0)
    }
    fn is_zero(&self) -> bool {
        self.lo == 0.0 && self.hi == 0.0
    }
}
impl num_traits::One for Interval {
    fn one() -> Self {
        Interval::point(1.0)
    }
}

impl Scalar for Interval {
    fn from_f64(v: f64) -> Self {
        Interval::point(v)
    }
    fn scale(self, k: f64) -> Self {
        if k == 0.0 {
            return Interval::point(0.0);
        }
        let (a, b) = (mul_bounds(self.lo, k), mul_bounds(self.hi, k));
        Interval { lo: a.0.min(b.0), hi: a.1.max(b.1) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn members(i: Interval, t: f64) -> f64 {
        i.lo + (i.hi - i.lo) * t
    }

    proptest! {
        #[test]
        fn operations_enclose_every_pair_of_members(
            a in -1e3f64..1e3, wa in 0f64..10.0, b in -1e3f64..1e3, wb in 0f64..10.0,
            s in 0f64..=1.0, t in 0f64..=1.0, k in -50f64..50.0,
        ) {
            let x = Interval::new(a, a + wa);
            let y = Interval::new(b, b + wb);
            let (u, v) = (members(x, s), members(y, t));
            prop_assert!((x + y).contains(u + v));
            prop_assert!((x - y).contains(u - v));
            prop_assert!((x * y).contains(u * v));
            prop_assert!((-x).contains(-u));
            prop_assert!(x.sqr().contains(u * u));
            prop_assert!(x.scale(k).contains(u * k));
            if !y.contains(0.0) {
                prop_assert!((x / y).contains(u / v));
            }
        }

        /// Endpoints are checked against exact integer arithmetic: a = m₁·2^e₁, b = m₂·2^e₂ are
        /// exact multiples of 2⁻⁶⁰, so a + b is an exact i128 at that scale. The sum interval must
        /// contain it, and must be the single point a + b when that double is exact.
        #[test]
        fn sums_are_outward_rounded_and_exact_when_representable(
            m1 in -(1i64 << 53)..(1i64 << 53), e1 in -60i32..0, m2 in -(1i64 << 53)..(1i64 << 53), e2 in -60i32..0,
        ) {
            let (a, b) = (m1 as f64 * 2f64.powi(e1), m2 as f64 * 2f64.powi(e2));
            let exact = ((m1 as i128) << (e1 + 60)) + ((m2 as i128) << (e2 + 60));
            let at = |v: f64| (v * 2f64.powi(60)) as i128;
            let s = Interval::point(a) + Interval::point(b);
            prop_assert!(at(s.lo) <= exact && exact <= at(s.hi), "{a} + {b}: {s:?}");
            if at(a + b) == exact {
                prop_assert_eq!(s, Interval::point(a + b));
            } else {
                prop_assert!(s.lo < s.hi && s.hi == s.lo.next_up(), "one ulp wide: {s:?}");
            }
            let d = Interval::point(a) - Interval::point(b);
            let exact_d = ((m1 as i128) << (e1 + 60)) - ((m2 as i128) << (e2 + 60));
            prop_assert!(at(d.lo) <= exact_d && exact_d <= at(d.hi));
        }

        /// Products of m₁·2^e₁ and m₂·2^e₂ (|m| < 2³⁰) against exact i128 products at scale 2⁻⁶⁰.
        #[test]
        fn products_are_outward_rounded_and_exact_when_representable(
            m1 in -(1i64 << 30)..(1i64 << 30), e1 in -30i32..0, m2 in -(1i64 << 30)..(1i64 << 30), e2 in -30i32..0,
        ) {
            let (a, b) = (m1 as f64 * 2f64.powi(e1), m2 as f64 * 2f64.powi(e2));
            let exact = ((m1 as i128) * (m2 as i128)) << (e1 + e2 + 60);
            let at = |v: f64| (v * 2f64.powi(60)) as i128;
            let p = Interval::point(a) * Interval::point(b);
            prop_assert!(at(p.lo) <= exact && exact <= at(p.hi), "{a} * {b}: {p:?}");
            if at(a * b) == exact {
                prop_assert_eq!(p, Interval::point(a * b));
            }
            let k = Interval::point(a).scale(b);
            prop_assert!(at(k.lo) <= exact && exact <= at(k.hi));
        }
    }

    #[test]
    fn inexact_results_are_widened_and_zero_stays_zero() {
        let s = Interval::point(0.1) + Interval::point(0.2);
        assert!(s.lo < s.hi && s.contains(0.1 + 0.2));
        let z = Interval::point(0.0) + Interval::point(0.0);
        assert_eq!(z, Interval::point(0.0), "no subnormal dust around exact zeros");
        let q = Interval::point(1.0) / Interval::point(3.0);
        assert!(q.lo < 1.0 / 3.0 || q.hi > 1.0 / 3.0);
        assert!(q.lo * 3.0 <= 1.0 && q.hi * 3.0 >= 1.0);
        assert_eq!(Interval::point(1.0) / Interval::point(4.0), Interval::point(0.25));
    }

    #[test]
    fn division_by_interval_containing_zero_is_entire() {
        assert_eq!(Interval::new(1.0, 2.0) / Interval::new(-1.0, 1.0), Interval::ENTIRE);
        assert_eq!(Interval::new(2.0, 1.0), Interval::new(1.0, 2.0));
        assert_eq!(Interval::new(f64::NAN, 1.0), Interval::ENTIRE);
    }
}
