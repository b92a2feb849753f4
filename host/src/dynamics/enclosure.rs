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
//! As for IANEA*: the forward recursion is real (f64, as in Alg. 4); every coefficient above is
//! computed from it in outward-tracked midpoint-radius arithmetic ([`MidRad`]), the ranges in
//! outward-rounded [`Interval`] arithmetic, so \[Φ\] contains the exact-arithmetic perturbation
//! NEA*(Δ) − NEA*(Δ₀) − d at those kinematic values for every Δ ∈ \[Δ\], d ∈ \[d\]. Links whose
//! bounds are all degenerate contribute nothing and cost nothing.

use super::interval::{MidRad, NoBounds, ROUNDINGS_PER_JOINT};
use super::nea_star;
use super::rnea::{forward_kinematics, sign0};
use super::{DynModel, LinkParams};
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
pub fn phi_pb_tight(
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
