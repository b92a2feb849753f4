//! Tight enclosures of the closed-loop perturbation \[Φ_ID\], \[Φ_PB\] (thesis eqs. 3.39, 3.40):
//! each uncertain parameter used once, so that the bound is the exact range of w over \[Δ\] up to
//! rounding, where IANEA* (Alg. 4, [`ianea_star`](super::ianea_star)) is several times wider.
//!
//! # Why IANEA* is wide, and what this does instead
//! Alg. 4 runs the backward recursion with interval parameters: link i's mass enters its force,
//! its moment (through r_C × F) and every moment below it, its centre of mass enters a_C, r_C × F
//! and the moments, and interval arithmetic treats every occurrence as independent (the dependency
//! problem). But the torque that link j's parameters cause at joint k ≤ j has a fixed structure.
//! With the real kinematics of the forward recursion (ω, ω_a, ω̇, the origin acceleration α, all in
//! DH frame j) link j's own force and moment about o_j are (Alg. 3 lines 22–30)
//!
//! * F = m (α + B c), B = S(ω̇) + S(ω) S(ω_a) = S(ω̇) + ω_a ωᵀ − (ω·ω_a) 1,
//! * N = c × F + I_C ω̇ + ω_a × (I_C ω),
//!
//! and joint k sees u_k = a·N + b·F with the real rows a = z_{k−1}, b = z_{k−1} × (o_j − o_{k−1})
//! for a revolute joint (a = 0, b = z_{k−1} for a prismatic one), all in frame j. Expanding,
//!
//! u_k = Σ_{r≤s} Y_rs I_C,rs + m·h(c),  h(c) = b·α + (Bᵀb + α × a)·c + cᵀ sym(BᵀS(a)) c,
//!
//! with Y_rs = a_r ω̇_s + e_r ω_s (+ the (s, r) term off the diagonal), e = a × ω_a. The inertia
//! enters linearly (each entry once: exact), the mass multiplies a quadratic in the centre of mass
//! (the product of two independent ranges: exact given the range of h), and the range of h is
//! exact for every component of c whose bound is non-degenerate by itself (a univariate quadratic:
//! endpoints and vertex); only products of two different uncertain components of c are
//! overestimated. Drive terms add (\[β_v\] − β_v,0) q̇ + (\[β_c\] − β_c,0) sign q̇ + (\[J\] − J₀) q̈
//! at joint j. The contributions of different links are independent and add exactly. So for the
//! Tab. 3.2 and Tab. 3.4 bounds (one uncertain COM component per link) \[Φ\] is the exact range.
//!
//! # Guarantee
//! As for IANEA*: the forward recursion is real (f64, as in Alg. 4), and \[Φ\] contains the
//! exact-arithmetic perturbation NEA*(Δ) − NEA*(Δ₀) − d at those kinematic values for every
//! Δ ∈ \[Δ\], d ∈ \[d\]. The coefficients above are point values, so they are computed in plain
//! f64 with an *a-priori* rounding-error bound instead of rounding-tracked arithmetic: each one
//! carries a shadow (the same expression on absolute values, [`Sh`]) and its error is at most
//! γ·shadow with γ = 5·R·U (Higham §3.1: with R(a·b) = R(a) + R(b) + 1 and R(a ± b) =
//! max(R(a), R(b)) + 1 the exact error is ≤ ((1 + U)^R − 1)·x̄, and the computed shadow is
//! ≥ (1 − 2U)^R·x̄). R = 12n + 96 over-counts the coefficients' ≤ 8n + 16. The ranges are then
//! formed in f64 (endpoints, vertex, products of endpoints) and widened by 3γ times the sum of
//! the shadows they depend on, which also covers their own few roundings, before the endpoints
//! are rounded outward. The drive terms and the sum over links use outward-rounded [`Interval`]
//! arithmetic. A COM component or inertia entry whose bound is exactly its nominal value stays at
//! it (costs nothing); links whose bounds are all degenerate ([`is_wide`]) contribute nothing.
//! The rounding-tracked evaluation this replaced (midpoint-radius coefficients, outward-rounded
//! ranges) is kept as the test oracle.

use super::interval::NoBounds;
use super::nea_star;
use super::rnea::{forward_kinematics, sign0, Kinematics};
use super::{DynModel, LinkParams};
use crate::interval::Interval;
use core::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// Whether a bound is wider than the rounding of the synthesis that produced it: an interval no
/// wider than 16 ulp of its magnitude (plus 10⁻³⁰⁰) is the outward rounding of exact data, not an
/// uncertainty, and its link costs nothing in [`phi_pb_tight`]. (Dropping it changes \[Φ\] by far
/// less than the 10⁻¹³ relative slack of the f64 evaluations around it.)
pub(crate) fn is_wide(i: &Interval) -> bool {
    i.hi - i.lo > 16.0 * f64::EPSILON * i.lo.abs().max(i.hi.abs()) + 1e-300
}

/// Which links are uncertain: any bound wider than rounding ([`is_wide`]).
pub(crate) fn is_uncertain(p: &LinkParams<Interval>) -> bool {
    is_wide(&p.mass)
        || p.com.iter().any(is_wide)
        || p.inertia.iter().flatten().any(is_wide)
        || is_wide(&p.viscous)
        || is_wide(&p.coulomb)
        || is_wide(&p.rotor)
}

/// Unit roundoff of f64, 2⁻⁵³.
const U: f64 = f64::EPSILON / 2.0;
/// Added to the shadow of every product, 2⁻⁶⁰⁰: covers the ≤ 2⁻¹⁰⁷⁵ absolute error of a product
/// that underflows (2⁻⁶⁰⁰·U ≫ 2⁻¹⁰⁷⁵), and keeps shadows out of the slow subnormal range. Still
/// ≈ 2.4·10⁻¹⁸¹: negligible next to any torque.
const TAU: f64 = 2.409919865102884e-181;

/// Roundings along any path of the f64 evaluation in [`phi_pb_tight`] (a product counts the
/// roundings of both factors plus its own), for `n` joints, with margin: the rotation chain T
/// takes 4 per joint, o_j − o_{k−1} 5 per joint, the axis 2, b = a × dd 2 more than a and dd
/// together (≤ 9n + 5), the wrench coefficients of link j ≤ 15, a coefficient b·F + a·N 6 more
/// (≤ 9n + 26), the ranges ≤ 12 more: ≤ 9n + 38 < 12n + 96.
#[inline]
fn roundings(n: usize) -> f64 {
    (12 * n + 96) as f64
}

/// γ of the a-priori bound |x̂ − x| ≤ γ·x̄ (module docs): 5·R·U with R = [`roundings`], an
/// over-estimate of ((1 + U)^R − 1)/(1 − 2U)^R for R·U ≤ 10⁻³.
#[inline]
fn gamma(n: usize) -> f64 {
    5.0 * roundings(n) * U
}

/// A value computed in plain f64 together with its *shadow*: the same expression evaluated on
/// absolute values (inputs |x|, a ± b → ā + b̄, a·b → ā·b̄ + [`TAU`]). The shadow over-estimates
/// the exact-arithmetic absolute evaluation x̄, which bounds the rounding error a priori:
/// |x̂ − x| ≤ γ·x̄ (Higham, *Accuracy and Stability of Numerical Algorithms*, §3.1, with γ of
/// [`gamma`]). So no rounding is tracked per operation: three flops per product, two per sum.
#[derive(Clone, Copy, Debug, Default)]
struct Sh {
    v: f64,
    a: f64,
}

impl Sh {
    /// Exact data (a kinematic value of the forward recursion, a parameter).
    #[inline(always)]
    fn exact(v: f64) -> Sh {
        Sh { v, a: v.abs() }
    }
}
impl Add for Sh {
    type Output = Sh;
    #[inline(always)]
    fn add(self, o: Sh) -> Sh {
        Sh { v: self.v + o.v, a: self.a + o.a }
    }
}
impl Sub for Sh {
    type Output = Sh;
    #[inline(always)]
    fn sub(self, o: Sh) -> Sh {
        Sh { v: self.v - o.v, a: self.a + o.a }
    }
}
impl Neg for Sh {
    type Output = Sh;
    #[inline(always)]
    fn neg(self) -> Sh {
        Sh { v: -self.v, a: self.a }
    }
}
impl Mul for Sh {
    type Output = Sh;
    #[inline(always)]
    fn mul(self, o: Sh) -> Sh {
        Sh { v: self.v * o.v, a: self.a * o.a + TAU }
    }
}
impl Mul<f64> for Sh {
    type Output = Sh;
    #[inline(always)]
    fn mul(self, k: f64) -> Sh {
        Sh { v: self.v * k, a: self.a * k.abs() + TAU }
    }
}
impl AddAssign for Sh {
    #[inline(always)]
    fn add_assign(&mut self, o: Sh) {
        *self = *self + o;
    }
}
impl SubAssign for Sh {
    #[inline(always)]
    fn sub_assign(&mut self, o: Sh) {
        *self = *self - o;
    }
}

type V3 = [Sh; 3];
const Z: Sh = Sh { v: 0.0, a: 0.0 };

#[inline(always)]
fn dot(a: &V3, b: &V3) -> Sh {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn cross(a: &V3, b: &V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// c × v for real data c.
#[inline(always)]
fn cross_data(c: &[f64; 3], v: &V3) -> V3 {
    [v[2] * c[1] - v[1] * c[2], v[0] * c[2] - v[2] * c[0], v[1] * c[0] - v[0] * c[1]]
}

/// e_s × v (exact: a permutation with signs).
#[inline(always)]
fn unit_cross(s: usize, v: &V3) -> V3 {
    match s {
        0 => [Z, -v[2], v[1]],
        1 => [v[2], Z, -v[0]],
        _ => [-v[1], v[0], Z],
    }
}

/// What of link j's bounds is ranged, fixed per link: the COM components whose bound is not
/// exactly the nominal value (with \[t_s\] = \[c_s\] − c_0,s, outward-rounded), the inertia entries
/// likewise (\[I_C,rs\] − I_C0,rs). A component whose bound is exactly the nominal value stays at it.
/// Built when the bounds or the nominal parameters are set ([`DynModel::set_bounds`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Plan {
    ncom: usize,
    com: [usize; 3],
    t: [Interval; 3],
    /// Pairs (s, l), s ≤ l, of ranged COM components, as indices into `com`.
    npair: usize,
    pair: [(usize, usize); 6],
    ninert: usize,
    inert: [(usize, usize); 6],
    d_inert: [Interval; 6],
}

impl Plan {
    /// Nothing ranged.
    pub(crate) const EMPTY: Plan = Plan {
        ncom: 0,
        com: [0; 3],
        t: [Interval::point(0.0); 3],
        npair: 0,
        pair: [(0, 0); 6],
        ninert: 0,
        inert: [(0, 0); 6],
        d_inert: [Interval::point(0.0); 6],
    };

    pub(crate) fn new(pb: &LinkParams<Interval>, p0: &LinkParams<f64>) -> Plan {
        let mut p = Plan::EMPTY;
        for s in 0..3 {
            let t = pb.com[s] - Interval::point(p0.com[s]);
            if t != Interval::point(0.0) {
                p.com[p.ncom] = s;
                p.t[p.ncom] = t;
                p.ncom += 1;
            }
        }
        for a in 0..p.ncom {
            for b in a..p.ncom {
                p.pair[p.npair] = (a, b);
                p.npair += 1;
            }
        }
        for r in 0..3 {
            for s in r..3 {
                // The two stored entries enclose the same value: use their intersection.
                let ival = pb.inertia[r][s].intersect(&pb.inertia[s][r]).unwrap_or(pb.inertia[r][s]);
                let dev = ival - Interval::point(p0.inertia[r][s]);
                if dev != Interval::point(0.0) {
                    p.inert[p.ninert] = (r, s);
                    p.d_inert[p.ninert] = dev;
                    p.ninert += 1;
                }
            }
        }
        p
    }
}

/// Range of G t² + g t over \[t\] for point coefficients: the endpoints and, when it lies inside
/// (with a relative slack of 10⁻¹²: including it is always sound), the vertex −g/(2G). In f64;
/// the caller bounds the rounding.
#[inline(always)]
fn quadratic_hull(g2: f64, g1: f64, t: Interval) -> (f64, f64) {
    let f = |x: f64| (g2 * x + g1) * x;
    let (a, b) = (f(t.lo), f(t.hi));
    let (mut lo, mut hi) = (a.min(b), a.max(b));
    if g2 != 0.0 {
        let ts = -g1 / (2.0 * g2);
        let slack = 1e-12 * (t.hi - t.lo);
        if ts >= t.lo - slack && ts <= t.hi + slack {
            let v = -(g1 * g1) / (4.0 * g2);
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    (lo, hi)
}

/// Hull of the four endpoint products of \[x\]·\[y\] (exact range up to rounding).
#[inline(always)]
fn product_hull(x: Interval, ylo: f64, yhi: f64) -> (f64, f64) {
    let p = [x.lo * ylo, x.lo * yhi, x.hi * ylo, x.hi * yhi];
    (p[0].min(p[1]).min(p[2].min(p[3])), p[0].max(p[1]).max(p[2].max(p[3])))
}

/// \[Φ_PB\] of eq. 3.40 (d = the disturbance bounds, N·m), tight: the exact range over \[Δ\] of
/// NEA*(q, q̇, q̇_a, q̈_a, Δ) − NEA*(q, q̇, q̇_a, q̈_a, Δ₀), minus \[d\] (see the module docs).
/// Allocation-free. Errors if the model carries no bounds.
pub fn phi_pb_tight(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    qd_a: &[f64],
    qdd_a: &[f64],
    d: &[Interval],
    phi: &mut [Interval],
) -> Result<(), NoBounds> {
    dm.bounds().ok_or(NoBounds)?;
    if !dm.any_uncertain() {
        for i in 0..dm.dof() {
            phi[i] = -d[i];
        }
        return Ok(());
    }
    let kin = forward_kinematics::<true, f64>(dm, q, qd, qd_a, qdd_a, dm.gravity_dh0());
    phi_pb_tight_kin(dm, &kin, qd, qdd_a, d, phi)
}

/// [`phi_pb_tight`] on the forward pass `kin` = `forward_kinematics::<true, f64>(dm, q, q̇, q̇_a,
/// q̈_a, dm.gravity_dh0())`, so that a controller computes it once for the nominal NEA* and \[Φ\].
pub(crate) fn phi_pb_tight_kin(
    dm: &DynModel,
    kin: &Kinematics<f64>,
    qd: &[f64],
    qdd_a: &[f64],
    d: &[Interval],
    phi: &mut [Interval],
) -> Result<(), NoBounds> {
    let bounds = dm.bounds().ok_or(NoBounds)?;
    let n = dm.dof();
    for i in 0..n {
        phi[i] = -d[i];
    }
    let joints = dm.joints();
    let gam3 = 3.0 * gamma(n);
    for j in 0..n {
        if !dm.uncertain(j) {
            continue;
        }
        let (pb, p0) = (&bounds[j], &dm.links()[j]);
        // Drive terms of joint j (Alg. 2 line 28), each parameter once.
        let sg = sign0(qd[j]);
        let drive = (pb.viscous - Interval::point(p0.viscous)) * qd[j]
            + (pb.coulomb - Interval::point(p0.coulomb)) * sg
            + (pb.rotor - Interval::point(p0.rotor)) * qdd_a[j];
        phi[j] += drive;
        let plan = dm.plan(j);

        // Link j's coefficient wrenches (F, N) about o_j in frame j (module docs), from
        // F(c) = α + B c, N(c) = c × F(c) at c = c₀ + t.
        let (w, wa, dw, al) =
            (kin.w[j].map(Sh::exact), kin.wa[j].map(Sh::exact), kin.dw[j].map(Sh::exact), kin.a[j].map(Sh::exact));
        // B = S(ω̇) + ω_a ωᵀ − (ω·ω_a) 1, so that B c = ω̇ × c + ω × (ω_a × c).
        let wwa = dot(&w, &wa);
        let mut bm = [[Z; 3]; 3];
        for r in 0..3 {
            for s in 0..3 {
                bm[r][s] = wa[r] * w[s];
            }
            bm[r][r] -= wwa;
        }
        bm[0][1] -= dw[2];
        bm[0][2] += dw[1];
        bm[1][0] += dw[2];
        bm[1][2] -= dw[0];
        bm[2][0] -= dw[1];
        bm[2][1] += dw[0];
        let c0 = p0.com;
        let mut f0 = al;
        for r in 0..3 {
            f0[r] += bm[r][0] * c0[0] + bm[r][1] * c0[1] + bm[r][2] * c0[2];
        }
        let n0 = cross_data(&c0, &f0);
        // Linear in t_s: F = B e_s, N = c₀ × B e_s + e_s × F₀.
        let (mut fl, mut nl) = ([[Z; 3]; 3], [[Z; 3]; 3]);
        for q in 0..plan.ncom {
            let s = plan.com[q];
            fl[q] = [bm[0][s], bm[1][s], bm[2][s]];
            let (u, v) = (cross_data(&c0, &fl[q]), unit_cross(s, &f0));
            nl[q] = [u[0] + v[0], u[1] + v[1], u[2] + v[2]];
        }
        // Quadratic in t_s t_l (s ≤ l): N = e_s × B e_l (+ e_l × B e_s when s ≠ l), F = 0.
        let mut nq = [[Z; 3]; 6];
        for p in 0..plan.npair {
            let (qa, qb) = plan.pair[p];
            nq[p] = unit_cross(plan.com[qa], &fl[qb]);
            if qa != qb {
                let v = unit_cross(plan.com[qb], &fl[qa]);
                nq[p] = [nq[p][0] + v[0], nq[p][1] + v[1], nq[p][2] + v[2]];
            }
        }
        // Inertia: a·(I_C ω̇ + ω_a × I_C ω) = Σ I_C,rs a·v_rs with v_rs = ω̇_s e_r − ω_s (e_r × ω_a)
        // (+ the (s, r) term off the diagonal: I_C is symmetric).
        let mut vi = [[Z; 3]; 6];
        for p in 0..plan.ninert {
            let (r, s) = plan.inert[p];
            let one = |r: usize, s: usize| {
                let x = unit_cross(r, &wa);
                let mut v = [-(x[0] * w[s]), -(x[1] * w[s]), -(x[2] * w[s])];
                v[r] += dw[s];
                v
            };
            vi[p] = one(r, s);
            if r != s {
                let v = one(s, r);
                vi[p] = [vi[p][0] + v[0], vi[p][1] + v[1], vi[p][2] + v[2]];
            }
        }
        let (m, m0) = (pb.mass, p0.mass);
        let mmag = m.mag();

        // Rows of joints k = j, j−1, …, 0 in frame j: T maps frame-k coordinates to frame j,
        // dd = o_j − o_{k−1}.
        let one = Sh::exact(1.0);
        let mut t = [[one, Z, Z], [Z, one, Z], [Z, Z, one]];
        let mut dd = [Z; 3];
        for k in (0..=j).rev() {
            let jk = &joints[k];
            let axis = [
                t[0][1] * jk.sa + t[0][2] * jk.ca,
                t[1][1] * jk.sa + t[1][2] * jk.ca,
                t[2][1] * jk.sa + t[2][2] * jk.ca,
            ];
            let rk = kin.r[k];
            for r in 0..3 {
                dd[r] += t[r][0] * rk[0] + t[r][1] * rk[1] + t[r][2] * rk[2];
            }
            let (a, b) = if jk.prismatic { ([Z; 3], axis) } else { (axis, cross(&axis, &dd)) };

            // h(c₀ + t) = p₀ + Σ p₁,s t_s + Σ_{s≤l} p₂,sl t_s t_l: its range, and the shadow sum
            // s_h that bounds its rounding.
            let p0v = dot(&b, &f0) + dot(&a, &n0);
            let (mut hlo, mut hhi, mut s_h) = (p0v.v, p0v.v, p0v.a);
            let mut p1 = [Z; 3];
            for q in 0..plan.ncom {
                p1[q] = dot(&b, &fl[q]) + dot(&a, &nl[q]);
            }
            for p in 0..plan.npair {
                let (qa, qb) = plan.pair[p];
                let g = dot(&a, &nq[p]);
                let (ta, tb) = (plan.t[qa], plan.t[qb]);
                let (lo, hi) = if qa == qb {
                    s_h += g.a * ta.sqr().hi + p1[qa].a * ta.mag();
                    quadratic_hull(g.v, p1[qa].v, ta)
                } else {
                    s_h += g.a * (ta.mag() * tb.mag());
                    product_hull(ta, g.v * tb.lo, g.v * tb.hi)
                };
                hlo += lo;
                hhi += hi;
            }
            let (mlo, mhi) = product_hull(m, hlo, hhi);
            let hmag = hlo.abs().max(hhi.abs());
            // Inertia deviation: Σ y_rs [ΔI_rs], each entry once.
            let (mut ilo, mut ihi, mut s_i) = (0.0, 0.0, 0.0);
            for p in 0..plan.ninert {
                let y = dot(&a, &vi[p]);
                let di = plan.d_inert[p];
                let (x, z) = (y.v * di.lo, y.v * di.hi);
                ilo += x.min(z);
                ihi += x.max(z);
                s_i += y.a * di.mag();
            }
            let nom = m0 * p0v.v;
            let err = gam3 * (mmag * (s_h + hmag) + m0.abs() * (p0v.a + p0v.v.abs()) + 2.0 * s_i);
            let lo = (mlo - nom + ilo - err).next_down();
            let hi = (mhi - nom + ihi + err).next_up();
            phi[k] += Interval { lo, hi };

            // T ← T R_{k−1}^kᵀ for the next joint down: each row through R_k^{k−1}.
            if k > 0 {
                let rot = &kin.rot[k];
                for row in t.iter_mut() {
                    *row = rot.mul(*row);
                }
            }
        }
    }
    Ok(())
}

/// \[Φ_ID\] of eq. 3.39, tight: [`phi_pb_tight`] with q̇_a = q̇ and q̈_a = y.
pub fn phi_id_tight(
    dm: &DynModel,
    q: &[f64],
    qd: &[f64],
    y: &[f64],
    d: &[Interval],
    phi: &mut [Interval],
) -> Result<(), NoBounds> {
    phi_pb_tight(dm, q, qd, qd, y, d, phi)
}

/// Every combination of `k` evenly spaced values (both ends included, so every vertex) of each
/// uncertain scalar of \[Δ\] (the symmetric inertia entries (r, s), (s, r) share one value): per
/// sample the links that differ from Δ₀ and their parameters. For the exact-range references of
/// tests and reports; allocates. Panics if the grid would exceed 10⁵ samples.
pub fn grid_samples(dm: &DynModel, k: usize) -> Vec<Vec<(usize, LinkParams<f64>)>> {
    let Some(bounds) = dm.bounds() else { return vec![vec![]] };
    let k = k.max(2);
    // (link, slot) of every uncertain scalar; slots 0 mass, 1–3 com, 4–9 inertia (r ≤ s), 10–12 drive.
    let mut axes = vec![];
    for (i, b) in bounds.iter().enumerate() {
        let mut slots: Vec<Interval> = vec![b.mass, b.com[0], b.com[1], b.com[2]];
        for r in 0..3 {
            for s in r..3 {
                slots.push(b.inertia[r][s]);
            }
        }
        slots.extend([b.viscous, b.coulomb, b.rotor]);
        for (s, iv) in slots.iter().enumerate() {
            if is_wide(iv) {
                axes.push((i, s, *iv));
            }
        }
    }
    let total = k.pow(axes.len() as u32);
    assert!(total <= 100_000, "{} uncertain scalars: {total} samples", axes.len());
    let mut out = Vec::with_capacity(total);
    for idx in 0..total {
        let mut links: Vec<(usize, LinkParams<f64>)> = vec![];
        let mut rest = idx;
        for &(i, s, iv) in &axes {
            let t = (rest % k) as f64 / (k - 1) as f64;
            rest /= k;
            let v = if t == 1.0 { iv.hi } else { iv.lo + (iv.hi - iv.lo) * t };
            let pos = match links.iter().position(|(l, _)| *l == i) {
                Some(p) => p,
                None => {
                    links.push((i, dm.links()[i]));
                    links.len() - 1
                }
            };
            let p = &mut links[pos].1;
            match s {
                0 => p.mass = v,
                1..=3 => p.com[s - 1] = v,
                4..=9 => {
                    let (r, c) = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)][s - 4];
                    p.inertia[r][c] = v;
                    p.inertia[c][r] = v;
                }
                10 => p.viscous = v,
                11 => p.coulomb = v,
                _ => p.rotor = v,
            }
        }
        out.push(links);
    }
    out
}

/// NEA*(q, q̇, q̇_a, q̈_a, Δ) − NEA*(…, Δ₀) at every sample of [`grid_samples`]`(dm, k)`.
pub fn sampled_w(
    dm: &DynModel,
    samples: &[Vec<(usize, LinkParams<f64>)>],
    q: &[f64],
    qd: &[f64],
    qd_a: &[f64],
    qdd_a: &[f64],
) -> Vec<[f64; crate::model::MAX_DOF]> {
    let n = dm.dof();
    let mut nominal = [0.0; crate::model::MAX_DOF];
    nea_star(dm, q, qd, qd_a, qdd_a, &mut nominal);
    let mut d = dm.clone();
    samples
        .iter()
        .map(|links| {
            for (i, p) in links {
                d.set_link_params(*i, *p);
            }
            let mut tau = [0.0; crate::model::MAX_DOF];
            nea_star(&d, q, qd, qd_a, qdd_a, &mut tau);
            for (i, _) in links {
                d.set_link_params(*i, dm.links()[*i]);
            }
            let mut w = [0.0; crate::model::MAX_DOF];
            for i in 0..n {
                w[i] = tau[i] - nominal[i];
            }
            w
        })
        .collect()
}

/// The hull of [`sampled_w`] over the `k`-point grid of \[Δ\]: the exact range of w up to the
/// grid's resolution (vertices included), per joint.
pub fn sampled_range(
    dm: &DynModel,
    k: usize,
    q: &[f64],
    qd: &[f64],
    qd_a: &[f64],
    qdd_a: &[f64],
) -> [Interval; crate::model::MAX_DOF] {
    let ws = sampled_w(dm, &grid_samples(dm, k), q, qd, qd_a, qdd_a);
    let mut out = [Interval::point(0.0); crate::model::MAX_DOF];
    for i in 0..dm.dof() {
        let (lo, hi) = ws.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), w| (l.min(w[i]), h.max(w[i])));
        out[i] = Interval::new(lo, hi);
    }
    out
}

/// The rounding-tracked evaluation that [`phi_pb_tight`] replaced (coefficients in outward-tracked
/// midpoint-radius arithmetic, ranges in outward-rounded intervals, degenerate COM components at
/// their bound's midpoint): the oracle of the tests that the a-priori bound neither loses the
/// guarantee nor widens \[Φ\].
#[cfg(test)]
pub(crate) mod tracked {
    use super::super::interval::{MidRad, ROUNDINGS_PER_JOINT};
    use super::super::rnea::{forward_kinematics, sign0};
    use super::super::DynModel;
    use super::{is_wide, NoBounds};
    use crate::interval::Interval;

    type V3 = [MidRad; 3];

    #[inline(always)]
    fn mr(v: f64) -> MidRad {
        MidRad { m: v, r: 0.0 }
    }

    #[inline(always)]
    fn dot(a: &V3, b: &V3) -> MidRad {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    #[inline(always)]
    fn cross(a: &V3, b: &V3) -> V3 {
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    }

    /// Exact range of G x² + g x over \[x\] for (nearly) point coefficients: the hull of the values at
    /// the endpoints and, when it may lie inside, at the vertex x* = −g/(2G), intersected with the
    /// natural extension (both enclose, so their intersection does).
    fn quadratic_range(g2: Interval, g1: Interval, x: Interval) -> Interval {
        let natural = g2 * x.sqr() + g1 * x;
        if x.lo == x.hi {
            return natural;
        }
        let at = |v: f64| {
            let p = Interval::point(v);
            g2 * (p * p) + g1 * v
        };
        let mut r = at(x.lo).hull(&at(x.hi));
        if g2.contains(0.0) {
            return natural;
        }
        let vertex = -(g1 / (g2 * 2.0));
        if vertex.intersect(&x).is_some() {
            r = r.hull(&(-(g1.sqr() / (g2 * 4.0))));
        }
        r.intersect(&natural).unwrap_or(r)
    }

    /// Range of h(c) = k₀ + g·c + cᵀ G c over the box \[c\] (G symmetric, coefficients in
    /// midpoint-radius form with `roundings` as in [`MidRad::to_interval`]): degenerate components
    /// (`!wide[k]`, value `c[k].mid()`) are folded into the constant and the linear terms in cheap
    /// midpoint-radius arithmetic, each uncertain component's own quadratic is ranged exactly, the
    /// products of two uncertain components naturally.
    fn h_range(
        k0: MidRad,
        g: &V3,
        gm: &[[MidRad; 3]; 3],
        c: &[Interval; 3],
        wide: [bool; 3],
        roundings: usize,
    ) -> Interval {
        let mut konst = k0;
        let mut lin = *g;
        for k in 0..3 {
            if !wide[k] {
                let p = c[k].mid();
                konst += g[k] * p;
                for l in 0..3 {
                    if !wide[l] {
                        konst += gm[k][l] * (p * c[l].mid());
                    } else {
                        // G_lk p_k, twice (G_kl c_k c_l + G_lk c_l c_k).
                        lin[l] += gm[l][k] * (2.0 * p);
                    }
                }
            }
        }
        let iv = |x: MidRad| x.to_interval(roundings);
        let mut h = iv(konst);
        for k in 0..3 {
            if !wide[k] {
                continue;
            }
            h += quadratic_range(iv(gm[k][k]), iv(lin[k]), c[k]);
            for l in k + 1..3 {
                if wide[l] {
                    h += iv(gm[k][l]) * 2.0 * c[k] * c[l];
                }
            }
        }
        h
    }

    /// h(c₀) at a point, in midpoint-radius form.
    fn h_at(k0: MidRad, g: &V3, gm: &[[MidRad; 3]; 3], c: &[f64; 3]) -> MidRad {
        let mut h = k0;
        for k in 0..3 {
            h += g[k] * c[k];
            for l in 0..3 {
                h += gm[k][l] * (c[k] * c[l]);
            }
        }
        h
    }

    /// \[Φ_PB\] of eq. 3.40 (d = the disturbance bounds, N·m), tight: the exact range over \[Δ\] of
    /// NEA*(q, q̇, q̇_a, q̈_a, Δ) − NEA*(q, q̇, q̇_a, q̈_a, Δ₀), minus \[d\] (see the module docs).
    /// Allocation-free. Errors if the model carries no bounds.
    pub(crate) fn phi_pb_tight_tracked(
        dm: &DynModel,
        q: &[f64],
        qd: &[f64],
        qd_a: &[f64],
        qdd_a: &[f64],
        d: &[Interval],
        phi: &mut [Interval],
    ) -> Result<(), NoBounds> {
        let bounds = dm.bounds().ok_or(NoBounds)?;
        let n = dm.dof();
        for i in 0..n {
            phi[i] = -d[i];
        }
        if !dm.any_uncertain() {
            return Ok(());
        }
        let kin = forward_kinematics::<true, f64>(dm, q, qd, qd_a, qdd_a, dm.gravity_dh0());
        let joints = dm.joints();
        let roundings = ROUNDINGS_PER_JOINT * (n + 1);
        let iv = |x: MidRad| x.to_interval(roundings);
        for j in 0..n {
            if !dm.uncertain(j) {
                continue;
            }
            let (pb, p0) = (&bounds[j], &dm.links()[j]);
            // Drive terms of joint j (Alg. 2 line 28), each parameter once.
            let sg = sign0(qd[j]);
            let drive = (pb.viscous - Interval::point(p0.viscous)) * qd[j]
                + (pb.coulomb - Interval::point(p0.coulomb)) * sg
                + (pb.rotor - Interval::point(p0.rotor)) * qdd_a[j];
            phi[j] += drive;

            let (w, wa, dw, al) = (kin.w[j].map(mr), kin.wa[j].map(mr), kin.dw[j].map(mr), kin.a[j].map(mr));
            // B = S(ω̇) + ω_a ωᵀ − (ω·ω_a) 1, so that B c = ω̇ × c + ω × (ω_a × c).
            let wwa = dot(&w, &wa);
            let mut bm = [[mr(0.0); 3]; 3];
            for r in 0..3 {
                for s in 0..3 {
                    bm[r][s] = wa[r] * w[s];
                }
                bm[r][r] -= wwa;
            }
            bm[0][1] -= dw[2];
            bm[0][2] += dw[1];
            bm[1][0] += dw[2];
            bm[1][2] -= dw[0];
            bm[2][0] -= dw[1];
            bm[2][1] += dw[0];
            // Interval parameters of link j: the COM box (which components are uncertain), the mass,
            // and the inertia's deviation from Δ₀ in midpoint-radius form (it enters linearly, so a
            // midpoint-radius sum is its exact range up to rounding).
            let c_b = pb.com;
            let wide = [is_wide(&c_b[0]), is_wide(&c_b[1]), is_wide(&c_b[2])];
            let c0 = p0.com;
            let mut d_inertia = [[mr(0.0); 3]; 3];
            for r in 0..3 {
                for s in r..3 {
                    // The two stored entries enclose the same value: use their intersection.
                    let ival = pb.inertia[r][s].intersect(&pb.inertia[s][r]).unwrap_or(pb.inertia[r][s]);
                    d_inertia[r][s] = MidRad::from_interval(ival - Interval::point(p0.inertia[r][s]));
                }
            }

            // Rows of joints k = j, j−1, …, 0 in frame j: T maps frame-k coordinates to frame j,
            // dd = o_j − o_{k−1}.
            let mut t = [[mr(1.0), mr(0.0), mr(0.0)], [mr(0.0), mr(1.0), mr(0.0)], [mr(0.0), mr(0.0), mr(1.0)]];
            let mut dd = [mr(0.0); 3];
            for k in (0..=j).rev() {
                let jk = &joints[k];
                let axis = [
                    t[0][1] * jk.sa + t[0][2] * jk.ca,
                    t[1][1] * jk.sa + t[1][2] * jk.ca,
                    t[2][1] * jk.sa + t[2][2] * jk.ca,
                ];
                let rk = kin.r[k];
                for r in 0..3 {
                    dd[r] += t[r][0] * rk[0] + t[r][1] * rk[1] + t[r][2] * rk[2];
                }
                let (a, b) = if jk.prismatic { ([mr(0.0); 3], axis) } else { (axis, cross(&axis, &dd)) };

                // h(c) = k0 + g·c + cᵀ G c.
                let k0 = dot(&b, &al);
                let axa = cross(&al, &a);
                let mut g = [mr(0.0); 3];
                for s in 0..3 {
                    g[s] = bm[0][s] * b[0] + bm[1][s] * b[1] + bm[2][s] * b[2] + axa[s];
                }
                // S(a) and M = Bᵀ S(a); G = (M + Mᵀ)/2.
                let sa = [[mr(0.0), -a[2], a[1]], [a[2], mr(0.0), -a[0]], [-a[1], a[0], mr(0.0)]];
                let mut mm = [[mr(0.0); 3]; 3];
                for r in 0..3 {
                    for s in 0..3 {
                        mm[r][s] = bm[0][r] * sa[0][s] + bm[1][r] * sa[1][s] + bm[2][r] * sa[2][s];
                    }
                }
                let mut gm = [[mr(0.0); 3]; 3];
                for r in 0..3 {
                    for s in 0..3 {
                        gm[r][s] = (mm[r][s] + mm[s][r]) * 0.5;
                    }
                }
                let h = h_range(k0, &g, &gm, &c_b, wide, roundings);
                let mh0 = h_at(k0, &g, &gm, &c0) * p0.mass;

                // Inertia: Y_rs = a_r ω̇_s + e_r ω_s, e = a × ω_a; symmetric I_C: (r, s) and (s, r) are one
                // parameter.
                let e = cross(&a, &wa);
                let y = |r: usize, s: usize| a[r] * dw[s] + e[r] * w[s];
                let mut inert = mr(0.0);
                for r in 0..3 {
                    for s in r..3 {
                        let coef = if r == s { y(r, r) } else { y(r, s) + y(s, r) };
                        inert += coef * d_inertia[r][s];
                    }
                }
                phi[k] += pb.mass * h - iv(mh0) + iv(inert);

                // T ← T R_{k−1}^kᵀ for the next joint down: each row through R_k^{k−1}.
                let rot = &kin.rot[k];
                for row in t.iter_mut() {
                    *row = rot.mul(*row);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The a-priori bound of [`Sh`] against exact integer arithmetic: for a, b, c with entries
        /// m·2⁻²⁰ (|m| < 2²⁰) the triple product (a × b)·c is an exact i128 at scale 2⁻⁶⁰; its f64
        /// evaluation (R = 5 roundings: product 1, difference 2, product with c 3, two sums 5)
        /// differs from it by at most ((1 + U)⁵ − 1)·shadow, and [`gamma`]'s factor for any n
        /// is larger still.
        #[test]
        fn shadow_bounds_the_rounding_error_of_a_triple_product(
            m in proptest::collection::vec(-(1i64 << 20)..(1i64 << 20), 9),
        ) {
            let f = |k: usize| m[k] as f64 * 2f64.powi(-20);
            let (a, b, c) = ([f(0), f(1), f(2)], [f(3), f(4), f(5)], [f(6), f(7), f(8)]);
            let sa = a.map(Sh::exact);
            let sb = b.map(Sh::exact);
            let sc = c.map(Sh::exact);
            let x = dot(&cross(&sa, &sb), &sc);
            let (ma, mb, mc) = (&m[0..3], &m[3..6], &m[6..9]);
            let i = |v: i64| v as i128;
            let cr = [
                i(ma[1]) * i(mb[2]) - i(ma[2]) * i(mb[1]),
                i(ma[2]) * i(mb[0]) - i(ma[0]) * i(mb[2]),
                i(ma[0]) * i(mb[1]) - i(ma[1]) * i(mb[0]),
            ];
            let exact = cr[0] * i(mc[0]) + cr[1] * i(mc[1]) + cr[2] * i(mc[2]);
            let err = (x.v * 2f64.powi(60) - exact as f64).abs() * 2f64.powi(-60);
            // (1 + U)⁵ − 1 < 5.0001·U (not computed as written: 1 + U rounds to 1).
            let bound = 5.0001 * U * x.a;
            prop_assert!(err <= bound, "error {err:e} above ((1+U)^5 − 1)·shadow = {bound:e}");
            prop_assert!(gamma(1) * x.a >= bound);
        }
    }
}
