//! IANEA* (thesis Alg. 4, §3.4.2) and the perturbation bounds \[Φ_ID\], \[Φ_PB\] with ρ(·).
//!
//! Enclosure: the forward recursion is real (as in Alg. 4), computed in f64 exactly as in
//! [`nea_star`]; every operation that touches \[Δ\] is an outward-rounded set operation, so the
//! result contains the backward recursion's exact value for every Δ ∈ \[Δ\] at those kinematic
//! values. Friction and rotor terms use \[β_v\], \[β_c\], \[I_m\] too.
//!
//! The set operations run in midpoint-radius form ([`MidRad`]): a product with a real factor —
//! most operations of the backward recursion, whose rotations and kinematic vectors are real —
//! costs two multiplications and no branches, where the infimum-supremum [`Interval`] needs a sign
//! test and two directed roundings. \[Δ\] is converted on entry, \[u\] converted back on exit; both
//! conversions round outward. A midpoint-radius product can be wider than the inf-sup one by at
//! most a factor 1.5 in radius (Rump 1999), never narrower than the true range.

use super::rnea::{newton_euler, JointTerms};
use super::{nea_star, DynModel, LinkParams};
use crate::interval::Interval;
use crate::model::MAX_DOF;
use crate::scalar::Scalar;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// Unit roundoff of f64, 2⁻⁵³: |fl(x) − x| ≤ U·|fl(x)| for round-to-nearest without underflow.
const U: f64 = f64::EPSILON / 2.0;
/// Roundings along any dependency chain of one radius, per joint, in IANEA* — a generous bound
/// (an operation rounds its radius at most 5 times; a link's forward and backward steps chain
/// fewer than 20 operations).
pub const ROUNDINGS_PER_JOINT: usize = 128;
/// Absolute slack for underflow (covers the ≤ 2⁻¹⁰⁷⁵ absolute error of a subnormal result).
/// Far above the subnormal range on purpose: radii are multiplied by small real factors
/// (cos(π/2) ≈ 6·10⁻¹⁷, inertias ≈ 10⁻³), and a radius near `f64::MIN_POSITIVE` would turn
/// subnormal, which costs ~100 cycles per operation on x86. 2⁻⁶⁰⁰ ≈ 2.4·10⁻¹⁸¹ N·m is still
/// negligible next to any torque.
const TINY: f64 = 2.409919865102884e-181; // 2^-600

/// A closed interval in midpoint-radius form `⟨m, r⟩ = [m − r, m + r]`, the force type of
/// IANEA*. Every operation adds the midpoint's rounding error U·|m| + TINY to the radius; the
/// radius itself is a sum of products of non-negative numbers computed in round-to-nearest, so
/// after a chain of at most D roundings it is ≥ (1 − U)^D times its exact value. The deficit is
/// made good once, at the end: [`MidRad::to_interval`] takes D and inflates by 1 + 2(D + 1)U
/// ((1 − U)^D (1 + 2(D+1)U)(1 − U) ≥ 1 for DU ≤ 1/4) before rounding the endpoints outward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MidRad {
    /// Midpoint.
    pub m: f64,
    /// Radius, ≥ 0.
    pub r: f64,
}

impl MidRad {
    #[inline(always)]
    fn rounded(m: f64, r: f64) -> MidRad {
        MidRad { m, r: r + (U * m.abs() + TINY) }
    }
    /// `[lo, hi]` → `⟨m, r⟩` containing it.
    pub fn from_interval(i: Interval) -> MidRad {
        if !(i.lo.is_finite() && i.hi.is_finite()) {
            return MidRad { m: 0.0, r: f64::INFINITY };
        }
        let m = 0.5 * i.lo + 0.5 * i.hi;
        MidRad { m, r: ((i.hi - m).max(m - i.lo) + TINY).next_up() }
    }
    /// `⟨m, r⟩` → the inf-sup interval containing it, given that at most `roundings` roundings
    /// (with `roundings`·U ≤ 1/4) entered the radius since it was exact.
    pub fn to_interval(self, roundings: usize) -> Interval {
        let r = self.r * (1.0 + 2.0 * (roundings as f64 + 1.0) * U);
        Interval::new((self.m - r).next_down(), (self.m + r).next_up())
    }
}

impl Add for MidRad {
    type Output = MidRad;
    #[inline(always)]
    fn add(self, o: MidRad) -> MidRad {
        MidRad::rounded(self.m + o.m, self.r + o.r)
    }
}
impl Sub for MidRad {
    type Output = MidRad;
    #[inline(always)]
    fn sub(self, o: MidRad) -> MidRad {
        MidRad::rounded(self.m - o.m, self.r + o.r)
    }
}
impl Neg for MidRad {
    type Output = MidRad;
    #[inline(always)]
    fn neg(self) -> MidRad {
        MidRad { m: -self.m, r: self.r }
    }
}
impl Mul for MidRad {
    type Output = MidRad;
    /// ⟨a, α⟩⟨b, β⟩ ⊆ ⟨ab, |a|β + α(|b| + β)⟩.
    #[inline(always)]
    fn mul(self, o: MidRad) -> MidRad {
        MidRad::rounded(self.m * o.m, self.m.abs() * o.r + self.r * (o.m.abs() + o.r))
    }
}
impl Mul<f64> for MidRad {
    type Output = MidRad;
    #[inline(always)]
    fn mul(self, k: f64) -> MidRad {
        MidRad::rounded(self.m * k, self.r * k.abs())
    }
}
impl Mul<MidRad> for f64 {
    type Output = MidRad;
    #[inline(always)]
    fn mul(self, x: MidRad) -> MidRad {
        x * self
    }
}
impl Div for MidRad {
    type Output = MidRad;
    /// Through the inf-sup division (not used on the hot path).
    fn div(self, o: MidRad) -> MidRad {
        MidRad::from_interval(self.to_interval(8) / o.to_interval(8))
    }
}
impl AddAssign for MidRad {
    fn add_assign(&mut self, o: MidRad) {
        *self = *self + o;
    }
}
impl SubAssign for MidRad {
    fn sub_assign(&mut self, o: MidRad) {
        *self = *self - o;
    }
}
impl MulAssign for MidRad {
    fn mul_assign(&mut self, o: MidRad) {
        *self = *self * o;
    }
}
impl DivAssign for MidRad {
    fn div_assign(&mut self, o: MidRad) {
        *self = *self / o;
    }
}
impl num_traits::Zero for MidRad {
    #[inline(always)]
    fn zero() -> Self {
        MidRad { m: 0.0, r: 0.0 }
    }
    fn is_zero(&self) -> bool {
        self.m == 0.0 && self.r == 0.0
    }
}
impl num_traits::One for MidRad {
    fn one() -> Self {
        MidRad { m: 1.0, r: 0.0 }
    }
}
impl From<f64> for MidRad {
    #[inline(always)]
    fn from(v: f64) -> MidRad {
        MidRad { m: v, r: 0.0 }
    }
}
impl Scalar for MidRad {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        MidRad { m: v, r: 0.0 }
    }
    #[inline(always)]
    fn scale(self, k: f64) -> Self {
        self * k
    }
}

pub(crate) fn to_midrad(p: &LinkParams<Interval>) -> LinkParams<MidRad> {
    p.map(MidRad::from_interval)
}

/// The model carries no interval bounds \[Δ\].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the model has no parameter bounds [Δ]")]
pub struct NoBounds;

/// IANEA*_g(q, q̇, q̇_a, q̈, \[Δ\]) (Alg. 4): an interval vector `\[u\]` (N·m, N) containing
/// NEA*(q, q̇, q̇_a, q̈, Δ) for every Δ ∈ \[Δ\] — including friction and rotor inertia.
pub fn ianea_star(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    qd_a: &[f64],
    qdd: &[f64],
    tau: &mut [Interval],
) -> Result<(), NoBounds> {
    if dm.bounds.is_none() {
        return Err(NoBounds);
    }
    let n = dm.dof();
    let p = &dm.bounds_mr;
    let mut t = [MidRad { m: 0.0, r: 0.0 }; MAX_DOF];
    newton_euler::<true, f64, MidRad, MidRad>(dm, p, q, qd, qd_a, qdd, dm.gravity, JointTerms::Drive, &mut t);
    let roundings = ROUNDINGS_PER_JOINT * (n + 1);
    for i in 0..n {
        tau[i] = t[i].to_interval(roundings);
    }
    Ok(())
}

/// \[Φ_ID\] of eq. 3.39: IANEA*(q, q̇, q̇, y, \[Δ\]) ⊖ NEA*(q, q̇, q̇, y, Δ₀) ⊖ \[d\], with `d` the
/// disturbance bounds (N·m); `y` the auxiliary input of the inverse-dynamics law (rad/s²).
pub fn phi_id(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    y: &[f64],
    d: &[Interval],
    phi: &mut [Interval],
) -> Result<(), NoBounds> {
    phi_pb(dm, q, qd, qd, y, d, phi)
}

/// \[Φ_PB\] of eq. 3.40: IANEA*(q, q̇, q̇_a, q̈_a, \[Δ\]) ⊖ NEA*(q, q̇, q̇_a, q̈_a, Δ₀) ⊖ \[d\].
pub fn phi_pb(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    qd_a: &[f64],
    qdd_a: &[f64],
    d: &[Interval],
    phi: &mut [Interval],
) -> Result<(), NoBounds> {
    let n = dm.dof();
    ianea_star(dm, q, qd, qd_a, qdd_a, phi)?;
    let mut nom = [0.0; MAX_DOF];
    nea_star(dm, q, qd, qd_a, qdd_a, &mut nom);
    for i in 0..n {
        phi[i] = phi[i] - Interval::point(nom[i]) - d[i];
    }
    Ok(())
}

/// ρ(\[Φ\]) = max(|Φ̲|, |Φ̄|) element-wise (eqs. 3.7, 3.28), N·m.
pub fn rho(phi: &[Interval], out: &mut [f64]) {
    for (o, p) in out.iter_mut().zip(phi) {
        *o = p.mag();
    }
}
