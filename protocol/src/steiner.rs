//! The parallel-axis (Steiner) shift between the frame origin and the centre of mass, for nominal
//! bodies and for Tab. 3.1 bounds.
//!
//! A [`RigidBody`] holds its inertia about the frame origin (Tab. 2.2), its [`RigidBodyBounds`]
//! (record version 3 on, see [`crate::record`]) about the centre of mass. Moving *bounds* from the
//! origin to the COM, `[I_c] = [I_o] − [m]([|c|²]·1 − [c][c]ᵀ)` (thesis §3.4.3 with the operations
//! of Definitions 4 and 5), must enclose every `I_o − m(|c|²·1 − ccᵀ)` with `I_o`, `m`, `c` in their
//! ranges *after* floating-point rounding — a bound that is one ulp too tight excludes a parameter
//! set the robust controller must cover. This crate is `no_std` without the host's interval type,
//! so the few operations needed are written here with directed rounding:
//!
//! * sums are computed in round-to-nearest together with their exact error (TwoSum), and an
//!   endpoint is moved one ulp outward (`next_down` / `next_up`) exactly when the rounded sum lies on
//!   the wrong side of the exact one — so a sum with an exact zero (a zero Steiner entry) leaves a
//!   bound untouched;
//! * products are moved one ulp outward whenever both factors are non-zero (without a fused
//!   multiply-add in `core` their error is not cheaply known; one ulp always covers it, also on
//!   gradual underflow) and are exactly zero when a factor is zero.
//!
//! Each of `m`, `c_x`, `c_y`, `c_z` enters every entry at most once (squares as squares), so the
//! entry-wise result is the exact range up to that rounding.

use crate::module_data::{Bound, Inertia, RigidBody, RigidBodyBounds};

/// A closed interval `[lo, hi]` with `lo ≤ hi` (finite ends).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Iv {
    lo: f64,
    hi: f64,
}

/// Rounding error `e` of `s = fl(a + b)`: `a + b = s + e` exactly (TwoSum, finite operands).
fn two_sum_err(a: f64, b: f64, s: f64) -> f64 {
    let bb = s - a;
    (a - (s - bb)) + (b - bb)
}

/// `a + b` rounded towards −∞.
fn add_dn(a: f64, b: f64) -> f64 {
    let s = a + b;
    if s == f64::INFINITY {
        f64::MAX
    } else if two_sum_err(a, b, s) < 0.0 {
        s.next_down()
    } else {
        s
    }
}

/// `a + b` rounded towards +∞.
fn add_up(a: f64, b: f64) -> f64 {
    let s = a + b;
    if s == f64::NEG_INFINITY {
        f64::MIN
    } else if two_sum_err(a, b, s) > 0.0 {
        s.next_up()
    } else {
        s
    }
}

/// `(a·b rounded down, a·b rounded up)`: exact zero if a factor is zero, else one ulp outward of
/// the round-to-nearest product (an overflow to ±∞ keeps its sound side).
fn mul_dn_up(a: f64, b: f64) -> (f64, f64) {
    if a == 0.0 || b == 0.0 {
        return (0.0, 0.0);
    }
    let p = a * b;
    (p.next_down(), p.next_up())
}

impl Iv {
    fn of(b: Bound<f64>) -> Self {
        Iv { lo: b.lo, hi: b.hi }
    }

    fn bound(self) -> Bound<f64> {
        Bound { lo: self.lo, hi: self.hi }
    }

    fn add(self, o: Iv) -> Iv {
        Iv { lo: add_dn(self.lo, o.lo), hi: add_up(self.hi, o.hi) }
    }

    fn sub(self, o: Iv) -> Iv {
        Iv { lo: add_dn(self.lo, -o.hi), hi: add_up(self.hi, -o.lo) }
    }

    fn mul(self, o: Iv) -> Iv {
        let p =
            [mul_dn_up(self.lo, o.lo), mul_dn_up(self.lo, o.hi), mul_dn_up(self.hi, o.lo), mul_dn_up(self.hi, o.hi)];
        let lo = p.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
        let hi = p.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
        Iv { lo, hi }
    }

    /// `{x² : x ∈ self}` (one variable, so tighter than `self.mul(self)` when it straddles 0).
    fn sqr(self) -> Iv {
        let (lo2, hi2) = (mul_dn_up(self.lo, self.lo), mul_dn_up(self.hi, self.hi));
        if self.lo >= 0.0 {
            Iv { lo: lo2.0.max(0.0), hi: hi2.1 }
        } else if self.hi <= 0.0 {
            Iv { lo: hi2.0.max(0.0), hi: lo2.1 }
        } else {
            Iv { lo: 0.0, hi: lo2.1.max(hi2.1) }
        }
    }
}

/// A finite bound with `lo ≤ hi`.
fn is_interval(b: &Bound<f64>) -> bool {
    b.lo.is_finite() && b.hi.is_finite() && b.lo <= b.hi
}

impl RigidBody<f64> {
    /// The inertia tensor about the centre of mass, axes of the body's frame (tensor entries):
    /// `I_c = I_o − m(|c|²·1 − c·cᵀ)`, in round-to-nearest.
    pub fn inertia_about_com(&self) -> Inertia<f64> {
        let (m, [x, y, z]) = (self.mass, self.com);
        let i = &self.inertia;
        Inertia {
            xx: i.xx - m * (y * y + z * z),
            yy: i.yy - m * (x * x + z * z),
            zz: i.zz - m * (x * x + y * y),
            xy: i.xy + m * x * y,
            xz: i.xz + m * x * z,
            yz: i.yz + m * y * z,
        }
    }
}

impl RigidBodyBounds<f64> {
    /// Bounds of exactly `body` (Tab. 3.1 entries of a part known exactly): its mass and centre of
    /// mass as zero-width bounds, and the tightest bounds that enclose its inertia about the
    /// centre of mass, `I_o − m(|c|²·1 − c·cᵀ)` with directed rounding — zero width where the
    /// Steiner term vanishes (a part at its frame origin, a zero-mass part), a few ulps otherwise.
    pub fn exact(body: &RigidBody<f64>) -> Self {
        let b = |v: f64| Bound { lo: v, hi: v };
        RigidBodyBounds { mass: b(body.mass), com: body.com.map(b), inertia: body.inertia.map(&b) }
            .about_com_from_origin()
    }

    /// Reads `self` as bounds whose inertia is about the **frame origin** (records of versions 1
    /// and 2, `about = "origin"` in a catalog) and returns the bounds with the inertia about the
    /// **centre of mass** that enclose every `I_o − m(|c|²·1 − c·cᵀ)` for `I_o`, `m`, `c` in their
    /// bounds (entry-wise, outward rounded, see the module documentation). Mass and COM bounds are
    /// unchanged. Bounds that are not intervals (a non-finite end, `lo > hi`) are returned
    /// unchanged, for [`crate::validate`] to report where they are.
    pub fn about_com_from_origin(&self) -> Self {
        let i = &self.inertia;
        let all = [self.mass, self.com[0], self.com[1], self.com[2], i.xx, i.yy, i.zz, i.xy, i.xz, i.yz];
        if !all.iter().all(is_interval) {
            return *self;
        }
        let m = Iv::of(self.mass);
        let [x, y, z] = self.com.map(Iv::of);
        let io = i.map(&Iv::of);
        let inertia = Inertia {
            xx: io.xx.sub(m.mul(y.sqr().add(z.sqr()))),
            yy: io.yy.sub(m.mul(x.sqr().add(z.sqr()))),
            zz: io.zz.sub(m.mul(x.sqr().add(y.sqr()))),
            xy: io.xy.add(m.mul(x.mul(y))),
            xz: io.xz.add(m.mul(x.mul(z))),
            yz: io.yz.add(m.mul(y.mul(z))),
        };
        RigidBodyBounds { mass: self.mass, com: self.com, inertia: inertia.map(&|v| v.bound()) }
    }
}

/// `v` rounded to an `f32` towards −∞ (`as` rounds to nearest; step down if it went up).
#[cfg(feature = "old-bounds")]
pub(crate) fn f32_dn(v: f64) -> f32 {
    let f = v as f32;
    if (f as f64) > v {
        f.next_down()
    } else {
        f
    }
}

/// `v` rounded to an `f32` towards +∞.
#[cfg(feature = "old-bounds")]
pub(crate) fn f32_up(v: f64) -> f32 {
    let f = v as f32;
    if (f as f64) < v {
        f.next_up()
    } else {
        f
    }
}

#[cfg(feature = "old-bounds")]
impl RigidBodyBounds<f32> {
    /// [`RigidBodyBounds::about_com_from_origin`] for wire data: computed in `f64` (the `f32`
    /// inputs are exact there) and rounded outward to `f32`.
    pub fn about_com_from_origin(&self) -> Self {
        let com = self.map(&|v| v as f64).about_com_from_origin();
        RigidBodyBounds {
            mass: self.mass,
            com: self.com,
            inertia: com.inertia.map(&|b| Bound { lo: f32_dn(b.lo), hi: f32_up(b.hi) }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn directed_rounding_encloses_and_keeps_exact_zeros() {
        // 0.1 + 0.2 is inexact: the ends straddle the exact 0.3000000000000000166…
        let s = Iv { lo: 0.1, hi: 0.1 }.add(Iv { lo: 0.2, hi: 0.2 });
        assert_eq!((s.lo, s.hi), ((0.1f64 + 0.2).next_down(), 0.1 + 0.2));
        // Exact sums and zero factors are not widened.
        let z = Iv { lo: 0.0, hi: 0.0 };
        let a = Iv { lo: 1.5e-3, hi: 3.75e-3 };
        assert_eq!(a.add(z), a);
        assert_eq!(a.sub(z), a);
        assert_eq!(a.mul(z), z);
        assert_eq!(z.sqr(), z);
        assert_eq!(Iv { lo: -2.0, hi: 3.0 }.sqr().lo, 0.0);
        // f32 outward rounding.
        // 0.1f32 = 0.100000001…: above 0.1, so rounding down takes the f32 below it.
        assert_eq!((f32_dn(0.1), f32_up(0.1)), (0.1f32.next_down(), 0.1f32));
        assert_eq!((f32_dn(0.5), f32_up(0.5)), (0.5, 0.5));
        assert_eq!(f32_up(1e300), f32::INFINITY);
        assert_eq!(f32_dn(1e300), f32::MAX);
    }

    #[test]
    fn exact_bounds_of_a_body_at_its_origin_are_zero_width() {
        let b = RigidBody {
            mass: 2.0,
            com: [0.0; 3],
            inertia: Inertia { xx: 0.1, yy: 0.2, zz: 0.3, xy: 0.01, xz: 0.0, yz: -0.02 },
        };
        let e = RigidBodyBounds::exact(&b);
        assert_eq!(e.inertia, b.inertia.map(&|v| Bound { lo: v, hi: v }));
        // Off the origin: a few ulps wide around I_c.
        let b = RigidBody { com: [0.1, -0.2, 0.3], ..b };
        let (e, ic) = (RigidBodyBounds::exact(&b), b.inertia_about_com());
        let pairs = [(e.inertia.xx, ic.xx), (e.inertia.yy, ic.yy), (e.inertia.xy, ic.xy), (e.inertia.yz, ic.yz)];
        for (bound, v) in pairs {
            assert!(bound.lo <= v && v <= bound.hi && bound.hi - bound.lo < 1e-15, "{bound:?} vs {v}");
        }
    }

    fn bound(lo: f64, w: f64) -> Bound<f64> {
        Bound { lo, hi: lo + w }
    }

    proptest! {
        /// Every about-COM value of a body in about-origin bounds (vertices included) lies in the
        /// converted bounds, within the rounding of the sample's own f64 computation.
        #[test]
        fn about_com_from_origin_encloses_every_sampled_body(
            m in (0.0..10.0f64, 0.0..5.0f64),
            c in proptest::array::uniform3((-0.5..0.5f64, 0.0..0.3f64)),
            io in proptest::array::uniform6((-0.5..0.5f64, 0.0..0.2f64)),
            t in proptest::collection::vec(prop_oneof![Just(0.0), Just(1.0), 0.0..1.0f64], 10),
        ) {
            let b = RigidBodyBounds {
                mass: bound(m.0, m.1),
                com: c.map(|(lo, w)| bound(lo, w)),
                inertia: Inertia {
                    xx: bound(io[0].0, io[0].1),
                    yy: bound(io[1].0, io[1].1),
                    zz: bound(io[2].0, io[2].1),
                    xy: bound(io[3].0, io[3].1),
                    xz: bound(io[4].0, io[4].1),
                    yz: bound(io[5].0, io[5].1),
                },
            };
            let com = b.about_com_from_origin();
            prop_assert_eq!((com.mass, com.com), (b.mass, b.com));
            let at = |b: Bound<f64>, t: f64| if t == 1.0 { b.hi } else { b.lo + (b.hi - b.lo) * t };
            let i = &b.inertia;
            let body = RigidBody {
                mass: at(b.mass, t[0]),
                com: [at(b.com[0], t[1]), at(b.com[1], t[2]), at(b.com[2], t[3])],
                inertia: Inertia {
                    xx: at(i.xx, t[4]),
                    yy: at(i.yy, t[5]),
                    zz: at(i.zz, t[6]),
                    xy: at(i.xy, t[7]),
                    xz: at(i.xz, t[8]),
                    yz: at(i.yz, t[9]),
                },
            };
            let ic = body.inertia_about_com();
            let c2: f64 = body.com.iter().map(|v| v * v).sum();
            let slack = 8.0 * f64::EPSILON * (1.0 + body.mass * c2);
            let ci = &com.inertia;
            for (bnd, v) in [(ci.xx, ic.xx), (ci.yy, ic.yy), (ci.zz, ic.zz), (ci.xy, ic.xy), (ci.xz, ic.xz), (ci.yz, ic.yz)] {
                prop_assert!(bnd.lo - slack <= v && v <= bnd.hi + slack, "{} ∉ {:?}", v, bnd);
            }
        }
    }
}
