//! The recursive Newton-Euler algorithm, written once (thesis Alg. 2 and Alg. 3; with interval
//! parameters it is Alg. 4), and its f64 instantiations NEA, NEA*, g(q) and C(q, q̇).

use super::{DynModel, JointGeom, JointMatrix, LinkParams};
use crate::model::MAX_DOF;
use crate::scalar::{Real, Scalar};
use core::ops::{Add, Mul, Sub};

/// Which joint-side terms the backward recursion adds to the link torque `zᵢᵀnᵢ` (`zᵢᵀfᵢ`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointTerms {
    /// Only the rigid links: M q̈ + C q̇_a + g.
    Rigid,
    /// Drive terms of Alg. 2 line 28: friction β_v q̇ + β_c sign(q̇) (sign(0) = 0) and the rotor
    /// inertia σ_r² I_m q̈.
    Drive,
    /// Link-side damping D q̇ of eq. 4.2 (the h of the elastic-joint model, eq. 4.1a).
    LinkDamping,
}

pub(crate) use crate::scalar::sign0;

/// a × b.
#[inline(always)]
pub(crate) fn cross<A, B, O>(a: [A; 3], b: [B; 3]) -> [O; 3]
where
    A: Copy + Mul<B, Output = O>,
    B: Copy,
    O: Sub<Output = O>,
{
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// a × b, multiplying as `b·a` (for mixed types where only `B: Mul<A>` exists).
#[inline(always)]
pub(crate) fn cross_r<A, B, O>(a: [A; 3], b: [B; 3]) -> [O; 3]
where
    A: Copy,
    B: Copy + Mul<A, Output = O>,
    O: Sub<Output = O>,
{
    [b[2] * a[1] - b[1] * a[2], b[0] * a[2] - b[2] * a[0], b[1] * a[0] - b[0] * a[1]]
}

#[inline(always)]
pub(crate) fn add3<T: Copy + Add<Output = T>>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// sin/cos of θ_i (type K) and of α_i (f64) of one joint: the rotation R_i^{i−1} of eq. 2.3.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rot<K> {
    pub st: K,
    pub ct: K,
    pub sa: f64,
    pub ca: f64,
}

impl<K: Copy> Rot<K> {
    /// R_{i−1}^i v = R_x(α)ᵀ R_z(θ)ᵀ v.
    #[inline(always)]
    pub fn tr<T>(&self, v: [T; 3]) -> [T; 3]
    where
        T: Copy + Add<Output = T> + Sub<Output = T> + Mul<K, Output = T> + Mul<f64, Output = T>,
    {
        let x = v[0] * self.ct + v[1] * self.st;
        let yp = v[1] * self.ct - v[0] * self.st;
        [x, yp * self.ca + v[2] * self.sa, v[2] * self.ca - yp * self.sa]
    }
    /// R_i^{i−1} v = R_z(θ) R_x(α) v.
    #[inline(always)]
    pub fn mul<T>(&self, v: [T; 3]) -> [T; 3]
    where
        T: Copy + Add<Output = T> + Sub<Output = T> + Mul<K, Output = T> + Mul<f64, Output = T>,
    {
        let yp = v[1] * self.ca - v[2] * self.sa;
        let zp = v[1] * self.sa + v[2] * self.ca;
        [v[0] * self.ct - yp * self.st, v[0] * self.st + yp * self.ct, zp]
    }
}

/// Rotation R_i^{i−1} and offset r_{D_{i−1},D_i}^i = (a_i, d_i sin α_i, d_i cos α_i) (eq. 2.26) of
/// joint i at position `q` (Alg. 2 lines 5–8).
#[inline(always)]
pub(crate) fn joint_frame<K: Real>(j: &JointGeom, q: K) -> (Rot<K>, [K; 3]) {
    if j.prismatic {
        let (s, c) = j.theta.sin_cos();
        let d = q + K::from_f64(j.d);
        (Rot { st: K::from_f64(s), ct: K::from_f64(c), sa: j.sa, ca: j.ca }, [K::from_f64(j.a), d * j.sa, d * j.ca])
    } else {
        let (st, ct) = (q + K::from_f64(j.theta)).sin_cos();
        (Rot { st, ct, sa: j.sa, ca: j.ca }, [K::from_f64(j.a), K::from_f64(j.d * j.sa), K::from_f64(j.d * j.ca)])
    }
}

/// What the forward recursion of Alg. 3 (lines 10–23) computes for every link i, in DH frame i:
/// the joint rotation and offset, ω_i, ω_a,i, ω̇_i and the linear acceleration a_i of the DH origin
/// o_i (gravity included as a₀ = −g). It depends on the kinematics only, never on \[Δ\], so the
/// interval algorithms run it once in f64 (as Alg. 4 does).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Kinematics<K> {
    pub rot: [Rot<K>; MAX_DOF],
    /// r_{D_{i−1},D_i}^i, m.
    pub r: [[K; 3]; MAX_DOF],
    /// ω_i, rad/s.
    pub w: [[K; 3]; MAX_DOF],
    /// ω_a,i (= ω_i for Alg. 2), rad/s.
    pub wa: [[K; 3]; MAX_DOF],
    /// ω̇_i, rad/s².
    pub dw: [[K; 3]; MAX_DOF],
    /// a_i, m/s².
    pub a: [[K; 3]; MAX_DOF],
}

/// The forward recursion of Alg. 3 (Alg. 2 when `STAR = false`, then `qd_a` is ignored).
#[inline(always)]
pub(crate) fn forward_kinematics<const STAR: bool, K: Real>(
    dm: &DynModel,
    q: &[K],
    qd: &[K],
    qd_a: &[K],
    qdd: &[K],
    gravity: [f64; 3],
) -> Kinematics<K> {
    let n = dm.n;
    let joints = &dm.joints[..n];
    let (q, qd, qdd) = (&q[..n], &qd[..n], &qdd[..n]);
    let qd_a = if STAR { &qd_a[..n] } else { qd };
    let z = K::zero();
    let z3 = [z; 3];
    let mut k = Kinematics {
        rot: [Rot { st: z, ct: z, sa: 0.0, ca: 1.0 }; MAX_DOF],
        r: [z3; MAX_DOF],
        w: [z3; MAX_DOF],
        wa: [z3; MAX_DOF],
        dw: [z3; MAX_DOF],
        a: [z3; MAX_DOF],
    };
    let (mut w_p, mut wa_p, mut dw_p) = (z3, z3, z3);
    let mut a_p = [K::from_f64(-gravity[0]), K::from_f64(-gravity[1]), K::from_f64(-gravity[2])];
    for i in 0..n {
        let j = &joints[i];
        let (rt, ri) = joint_frame(j, q[i]);
        let (w_i, wa_i, dw_i, a_i);
        if !j.prismatic {
            w_i = rt.tr([w_p[0], w_p[1], w_p[2] + qd[i]]);
            wa_i = if STAR { rt.tr([wa_p[0], wa_p[1], wa_p[2] + qd_a[i]]) } else { w_i };
            // ω̇_{i−1} + q̈ᵢ z₀ + ω_{a,i−1} × q̇ᵢ z₀
            dw_i = rt.tr([dw_p[0] + wa_p[1] * qd[i], dw_p[1] - wa_p[0] * qd[i], dw_p[2] + qdd[i]]);
            a_i = add3(add3(rt.tr(a_p), cross(dw_i, ri)), cross(w_i, cross(wa_i, ri)));
        } else {
            w_i = rt.tr(w_p);
            wa_i = if STAR { rt.tr(wa_p) } else { w_i };
            dw_i = rt.tr(dw_p);
            let zi = [z, K::from_f64(j.sa), K::from_f64(j.ca)];
            let zq = [z, qd[i] * j.sa, qd[i] * j.ca];
            let zqa = if STAR { [z, qd_a[i] * j.sa, qd_a[i] * j.ca] } else { zq };
            let lin = add3(cross(wa_i, zq), cross(w_i, zqa));
            let acc = [zi[0] * qdd[i], zi[1] * qdd[i], zi[2] * qdd[i]];
            a_i = add3(add3(add3(rt.tr(a_p), cross(dw_i, ri)), cross(w_i, cross(wa_i, ri))), add3(lin, acc));
        }
        k.rot[i] = rt;
        k.r[i] = ri;
        k.w[i] = w_i;
        k.wa[i] = wa_i;
        k.dw[i] = dw_i;
        k.a[i] = a_i;
        w_p = w_i;
        wa_p = wa_i;
        dw_p = dw_i;
        a_p = a_i;
    }
    k
}

/// The recursive Newton-Euler algorithm of Alg. 3 (Alg. 2 when `STAR = false`, then `qd_a` is
/// ignored and ω_a ≡ ω), generic over the kinematic type `K`, the parameter type `P` and the
/// force type `S`:
///
/// * `f64, f64, f64` — NEA / NEA*;
/// * `f64, Interval, Interval` — IANEA* (Alg. 4: the forward recursion stays real, every
///   operation touching \[Δ\] is a set operation with outward rounding);
/// * `Jet2, f64, Jet2` — NEA' and NEA'' (the time derivatives of the result).
///
/// `gravity` is g in DH frame 0 (m/s²), entering as a₀ = −g (Alg. 2 line 3); `params` holds one
/// entry per joint; `tau` receives u (N·m or N). No allocation.
///
/// # Panics
/// If a slice is shorter than N = `dm.dof()`.
/// The number type of the forces and torques of [`newton_euler`]: a [`Scalar`] into which the
/// kinematic quantities `K` and the link parameters `P` multiply (f64; Taylor jets for the time
/// derivatives; intervals for IANEA*, Alg. 4).
pub trait Torque<K, P>:
    Scalar + From<K> + Mul<K, Output = Self> + Mul<P, Output = Self> + Mul<f64, Output = Self>
{
}

impl<K, P, S> Torque<K, P> for S where
    S: Scalar + From<K> + Mul<K, Output = S> + Mul<P, Output = S> + Mul<f64, Output = S>
{
}

#[allow(clippy::too_many_arguments)]
#[inline]
pub fn newton_euler<const STAR: bool, K, P, S>(
    dm: &DynModel,
    params: &[LinkParams<P>],
    q: &[K],
    qd: &[K],
    qd_a: &[K],
    qdd: &[K],
    gravity: [f64; 3],
    terms: JointTerms,
    tau: &mut [S],
) where
    K: Real + Mul<P, Output = S>,
    P: Scalar,
    S: Torque<K, P>,
{
    let kin = forward_kinematics::<STAR, K>(dm, q, qd, qd_a, qdd, gravity);
    backward(dm, params, &kin, qd, qdd, terms, tau);
}

/// The backward recursion of Alg. 3 (lines 22–34) on the kinematics `kin` of
/// [`forward_kinematics`] (the second half of [`newton_euler`], for callers that share one forward
/// pass between several evaluations). `qd`, `qdd` are the q̇, q̈ the kinematics were computed from
/// (for the drive terms).
#[inline]
pub(crate) fn backward<K, P, S>(
    dm: &DynModel,
    params: &[LinkParams<P>],
    kin: &Kinematics<K>,
    qd: &[K],
    qdd: &[K],
    terms: JointTerms,
    tau: &mut [S],
) where
    K: Real + Mul<P, Output = S>,
    P: Scalar,
    S: Torque<K, P>,
{
    let n = dm.n;
    let joints = &dm.joints[..n];
    let params = &params[..n];
    let (qd, qdd, tau) = (&qd[..n], &qdd[..n], &mut tau[..n]);
    let Kinematics { rot, r, w, wa, dw, a } = kin;
    // a_c,i = a_i + ω̇ᵢ × r_C + ωᵢ × (ω_a,i × r_C)   (Alg. 4 line 22 for interval r_C)
    let mut ac = [[S::zero(); 3]; MAX_DOF];
    for i in 0..n {
        let rc = params[i].com;
        let t: [S; 3] = cross(wa[i], rc);
        let a_i = a[i];
        ac[i] = add3(add3([S::from(a_i[0]), S::from(a_i[1]), S::from(a_i[2])], cross(dw[i], rc)), cross_r(w[i], t));
    }

    // Backward recursion (Alg. 3 lines 25–34).
    let s0 = S::zero();
    let mut f_n = [s0; 3];
    let mut n_n = [s0; 3];
    for i in (0..n).rev() {
        let p = &params[i];
        let big_f = [ac[i][0] * p.mass, ac[i][1] * p.mass, ac[i][2] * p.mass];
        let (f_i, n_i);
        if i + 1 < n {
            let rn = &rot[i + 1];
            f_i = add3(rn.mul(f_n), big_f);
            n_i = rn.mul(n_n);
        } else {
            f_i = big_f;
            n_i = [s0; 3];
        }
        let (wi, dwi) = (w[i], dw[i]);
        let iw: [S; 3] = [
            wi[0] * p.inertia[0][0] + wi[1] * p.inertia[0][1] + wi[2] * p.inertia[0][2],
            wi[0] * p.inertia[1][0] + wi[1] * p.inertia[1][1] + wi[2] * p.inertia[1][2],
            wi[0] * p.inertia[2][0] + wi[1] * p.inertia[2][1] + wi[2] * p.inertia[2][2],
        ];
        let idw: [S; 3] = [
            dwi[0] * p.inertia[0][0] + dwi[1] * p.inertia[0][1] + dwi[2] * p.inertia[0][2],
            dwi[0] * p.inertia[1][0] + dwi[1] * p.inertia[1][1] + dwi[2] * p.inertia[1][2],
            dwi[0] * p.inertia[2][0] + dwi[1] * p.inertia[2][1] + dwi[2] * p.inertia[2][2],
        ];
        let n_i = add3(add3(add3(n_i, cross_r(p.com, big_f)), cross_r(r[i], f_i)), add3(idw, cross_r(wa[i], iw)));
        let j = &joints[i];
        let mut u = if j.prismatic { f_i[1] * j.sa + f_i[2] * j.ca } else { n_i[1] * j.sa + n_i[2] * j.ca };
        match terms {
            JointTerms::Rigid => {}
            JointTerms::Drive => {
                let sg = K::from_f64(sign0(qd[i].value()));
                u = u + qd[i] * p.viscous + sg * p.coulomb + qdd[i] * p.rotor;
            }
            JointTerms::LinkDamping => u += qd[i] * p.link_damping,
        }
        tau[i] = u;
        f_n = f_i;
        n_n = n_i;
    }
}

/// NEA (Alg. 2): u = M q̈ + C q̇ + f(q̇) + g + J q̈ with friction f = β_v q̇ + β_c sign(q̇)
/// (sign(0) = 0) and reflected rotor inertia J = σ_r² I_m; `tau` in N·m (N).
pub fn nea(dm: &DynModel, q: &[f64], qd: &[f64], qdd: &[f64], tau: &mut [f64]) {
    newton_euler::<false, _, _, _>(dm, &dm.links, q, qd, qd, qdd, dm.gravity, JointTerms::Drive, tau);
}

/// The rigid-link part of NEA: u = M q̈ + C q̇ + g, without friction or rotor inertia.
pub fn nea_rigid(dm: &DynModel, q: &[f64], qd: &[f64], qdd: &[f64], tau: &mut [f64]) {
    newton_euler::<false, _, _, _>(dm, &dm.links, q, qd, qd, qdd, dm.gravity, JointTerms::Rigid, tau);
}

/// NEA* (Alg. 3): u = M q̈ + C(q, q̇) q̇_a + f(q̇) + g + J q̈, with the C of eq. 2.2 (Ṁ − 2C
/// skew-symmetric); `nea_star(q, q̇, q̇, q̈) = nea(q, q̇, q̈)`.
pub fn nea_star(dm: &DynModel, q: &[f64], qd: &[f64], qd_a: &[f64], qdd: &[f64], tau: &mut [f64]) {
    newton_euler::<true, _, _, _>(dm, &dm.links, q, qd, qd_a, qdd, dm.gravity, JointTerms::Drive, tau);
}

/// NEA* (Alg. 3) from the forward pass `kin` = `forward_kinematics::<true, f64>(dm, q, q̇, q̇_a,
/// q̈, dm.gravity)`: the same u as [`nea_star`], N·m (N).
pub(crate) fn nea_star_kin(dm: &DynModel, kin: &Kinematics<f64>, qd: &[f64], qdd: &[f64], tau: &mut [f64]) {
    backward(dm, &dm.links, kin, qd, qdd, JointTerms::Drive, tau);
}

/// Gravity torques g(q) = NEA(q, 0, 0) without drive terms, N·m (N).
pub fn gravity(dm: &DynModel, q: &[f64], g: &mut [f64]) {
    let zero = [0.0; MAX_DOF];
    newton_euler::<false, _, _, _>(dm, &dm.links, q, &zero, &zero, &zero, dm.gravity, JointTerms::Rigid, g);
}

/// The Coriolis/centrifugal matrix C(q, q̇) of Alg. 3: column j = NEA*₀(q, q̇, e_j, 0) without
/// drive terms and with gravity off (N·m·s/rad), so that C q̇ = c(q, q̇), NEA*(q, q̇, q̇_a, q̈) =
/// NEA*(q, q̇, 0, q̈) + C q̇_a and Ṁ − 2C is skew-symmetric (eq. 2.2). O(N²); see
/// [`coriolis_matrix_generic`].
pub fn coriolis_matrix(dm: &DynModel, q: &[f64], qd: &[f64], c: &mut JointMatrix) {
    coriolis_matrix_generic(dm, q, qd, c);
}

/// [`coriolis_matrix`] over any kinematic type `K` (f64, or [`Jet2`](crate::scalar::Jet2) for its
/// time derivatives); fills `c[i][j]` for `i, j < N`.
///
/// Alg. 3 is linear in q̇_a, and with q̈ = 0, g = 0 and q̇_a = e_j everything it computes for links
/// before j is zero. So one forward pass computes what all columns share (R_i, r_i, ω_i and two
/// products of link i's parameters with ω_i); then per column j the forward recursion of Alg. 3
/// (ω_a, ω̇, linear acceleration a of the DH origin) runs over links j..N only, with each link's own
/// force and moment taken about its DH origin o_i (h_i = m_i r_C,i, I_o,i = inertia about o_i):
///
/// * F_i = m a + ω̇ × h + (ω·h) ω_a − (ω·ω_a) h  (= m_i a_C,i of Alg. 3 line 22),
/// * N_i = h × a + I_o ω̇ + ω_a × (I_C ω − (ω·h) r_C)  (= r_C × F_i + I_C ω̇ + ω_a × I_C ω),
///
/// and the backward recursion (f_i = R f_{i+1} + F_i, n_i = R n_{i+1} + N_i + r_i × f_i, u_i =
/// z·n_i or z·f_i) runs over all links, carrying only the wrench below link j. ≈ N²/2 link steps
/// instead of the N² of N calls of Alg. 3, and no trigonometry per column.
pub fn coriolis_matrix_generic<K: Real>(dm: &DynModel, q: &[K], qd: &[K], c: &mut [[K; MAX_DOF]; MAX_DOF]) {
    let n = dm.n;
    let joints = &dm.joints[..n];
    let links = &dm.links[..n];
    let (q, qd) = (&q[..n], &qd[..n]);
    let z = K::zero();
    let z3 = [z; 3];
    let mut rot = [Rot { st: z, ct: z, sa: 0.0, ca: 1.0 }; MAX_DOF];
    let mut r = [z3; MAX_DOF];
    let mut w = [z3; MAX_DOF];
    // ω·h and I_C ω − (ω·h) r_C of link i (shared by all columns).
    let mut wh = [z; MAX_DOF];
    let mut kw = [z3; MAX_DOF];
    let mut w_p = z3;
    for i in 0..n {
        let j = &joints[i];
        let (rt, ri) = joint_frame(j, q[i]);
        let w_i = if j.prismatic { rt.tr(w_p) } else { rt.tr([w_p[0], w_p[1], w_p[2] + qd[i]]) };
        let p = &links[i];
        let h = dm.first_moment[i];
        let d = w_i[0] * h[0] + w_i[1] * h[1] + w_i[2] * h[2];
        let ic = &p.inertia;
        for a in 0..3 {
            kw[i][a] = w_i[0] * ic[a][0] + w_i[1] * ic[a][1] + w_i[2] * ic[a][2] - d * p.com[a];
        }
        wh[i] = d;
        rot[i] = rt;
        r[i] = ri;
        w[i] = w_i;
        w_p = w_i;
    }

    let (rot, r, w, wh, kw) = (&rot[..n], &r[..n], &w[..n], &wh[..n], &kw[..n]);
    // Own force and moment (about o_i) of link i ≥ col in the current column col.
    let mut fo = [z3; MAX_DOF];
    let mut no = [z3; MAX_DOF];
    let (fo, no) = (&mut fo[..n], &mut no[..n]);
    for col in 0..n {
        // Forward recursion of Alg. 3 over links col..N with q̇_a = e_col, q̈ = 0, g = 0. At link
        // col nothing moves below: ω_a = z (revolute) or 0, ω̇ = 0, and a is the product of ω with
        // ω_a (or with z q̇_a for a prismatic joint).
        let jc = &joints[col];
        let zc = [z, K::from_f64(jc.sa), K::from_f64(jc.ca)];
        let (mut wa_p, mut dw_p, mut a_p) =
            if jc.prismatic { (z3, z3, cross(w[col], zc)) } else { (zc, z3, cross(w[col], cross(zc, r[col]))) };
        (fo[col], no[col]) = own_wrench(dm, col, w[col], wh[col], kw[col], wa_p, dw_p, a_p);
        for i in col + 1..n {
            let j = &joints[i];
            let rt = &rot[i];
            let (wi, ri) = (w[i], r[i]);
            let wa = rt.tr(wa_p);
            let (dw, a);
            if !j.prismatic {
                dw = rt.tr([dw_p[0] + wa_p[1] * qd[i], dw_p[1] - wa_p[0] * qd[i], dw_p[2]]);
                a = add3(add3(rt.tr(a_p), cross(dw, ri)), cross(wi, cross(wa, ri)));
            } else {
                dw = rt.tr(dw_p);
                let zq = [z, qd[i] * j.sa, qd[i] * j.ca];
                a = add3(add3(add3(rt.tr(a_p), cross(dw, ri)), cross(wi, cross(wa, ri))), cross(wa, zq));
            }
            (fo[i], no[i]) = own_wrench(dm, i, wi, wh[i], kw[i], wa, dw, a);
            wa_p = wa;
            dw_p = dw;
            a_p = a;
        }
        // Backward recursion (Alg. 3 lines 25–34) without drive terms: links N..col carry their own
        // wrench, links below col only pass it on.
        let (mut f_n, mut n_n) = (z3, z3);
        for i in (0..n).rev() {
            let (mut f_i, mut n_i) = if i + 1 < n { (rot[i + 1].mul(f_n), rot[i + 1].mul(n_n)) } else { (z3, z3) };
            if i >= col {
                f_i = add3(f_i, fo[i]);
                n_i = add3(n_i, no[i]);
            }
            n_i = add3(n_i, cross(r[i], f_i));
            let j = &joints[i];
            c[i][col] = if j.prismatic { f_i[1] * j.sa + f_i[2] * j.ca } else { n_i[1] * j.sa + n_i[2] * j.ca };
            f_n = f_i;
            n_n = n_i;
        }
    }
}

/// Own force F_i and moment N_i (about o_i, frame i) of link i in one column of
/// [`coriolis_matrix_generic`]: F = m a + ω̇ × h + (ω·h) ω_a − (ω·ω_a) h and
/// N = h × a + I_o ω̇ + ω_a × k, with `wh` = ω·h and `k` = I_C ω − (ω·h) r_C.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn own_wrench<K: Real>(
    dm: &DynModel,
    i: usize,
    w: [K; 3],
    wh: K,
    k: [K; 3],
    wa: [K; 3],
    dw: [K; 3],
    a: [K; 3],
) -> ([K; 3], [K; 3]) {
    let h = dm.first_moment[i];
    let hk = [K::from_f64(h[0]), K::from_f64(h[1]), K::from_f64(h[2])];
    let m = dm.links[i].mass;
    let dwa = w[0] * wa[0] + w[1] * wa[1] + w[2] * wa[2];
    let (dh, ha, wk) = (cross(dw, hk), cross(hk, a), cross(wa, k));
    let io = &dm.inertia_origin[i];
    let mut f = [K::zero(); 3];
    let mut nn = [K::zero(); 3];
    for r in 0..3 {
        f[r] = a[r] * m + dh[r] + wh * wa[r] - dwa * h[r];
        nn[r] = ha[r] + dw[0] * io[r][0] + dw[1] * io[r][1] + dw[2] * io[r][2] + wk[r];
    }
    (f, nn)
}
