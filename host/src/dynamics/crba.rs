//! The joint-space inertia matrix M(q) by the composite-rigid-body algorithm in DH frames,
//! O(N²): one backward pass accumulates the composite inertia of links i..N about o_i, and the
//! spatial force it exerts under a unit motion of joint i is carried down to joints i−1..1.

use super::rnea::{add3, cross, joint_frame, Rot};
use super::DynModel;
use crate::model::MAX_DOF;
use crate::scalar::Real;

#[inline(always)]
fn dot<K: Real>(a: [K; 3], b: [K; 3]) -> K {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// M(q) of the rigid links (kg·m², kg·m, kg), without the rotor inertias J (see
/// [`add_rotor_inertia`](super::add_rotor_inertia)); fills `m[r][c]` for `r, c < N`.
pub fn mass_matrix(dm: &DynModel, q: &[f64], m: &mut super::JointMatrix) {
    mass_matrix_generic(dm, q, m);
}

/// [`mass_matrix`] over any kinematic type: with [`Jet2`](crate::scalar::Jet2) positions
/// `(q, q̇, q̈)` it returns `(M, Ṁ, M̈)` along the trajectory.
pub fn mass_matrix_generic<K: Real>(dm: &DynModel, q: &[K], m: &mut [[K; MAX_DOF]; MAX_DOF]) {
    let n = dm.n;
    let q = &q[..n];
    let z = K::zero();
    let z3 = [z; 3];
    let mut rot = [Rot { st: z, ct: z, sa: 0.0, ca: 1.0 }; MAX_DOF];
    let mut r = [z3; MAX_DOF];
    for i in 0..n {
        let (rt, ri) = joint_frame(&dm.joints[i], q[i]);
        rot[i] = rt;
        r[i] = ri;
    }
    // Composite of links i..N (mass, first moment h, inertia about the origin). It is expressed in
    // DH frame i−1 about o_{i−1}, where joint i's motion is simply ω = e_z (revolute) or
    // v = e_z (prismatic), so its spatial force and the entries of M are read off components.
    let mut cm = 0.0;
    let mut ch = z3;
    let mut ci = [z3; 3];
    for i in (0..n).rev() {
        // Add link i (frame i, about o_i) to the composite of links i+1..N (frame i, about o_i).
        let h_own = dm.first_moment[i];
        let io = &dm.inertia_origin[i];
        cm += dm.links[i].mass;
        for a in 0..3 {
            ch[a] += K::from_f64(h_own[a]);
            for b in 0..3 {
                ci[a][b] += K::from_f64(io[a][b]);
            }
        }
        // Carry it to frame i−1 about o_{i−1}: rotate, then shift by p = o_i − o_{i−1}.
        let rn = &rot[i];
        let p = rn.mul(r[i]);
        let hr = rn.mul(ch);
        // R I Rᵀ: rotate the columns, then the rows (I symmetric).
        let c0 = rn.mul([ci[0][0], ci[1][0], ci[2][0]]);
        let c1 = rn.mul([ci[0][1], ci[1][1], ci[2][1]]);
        let c2 = rn.mul([ci[0][2], ci[1][2], ci[2][2]]);
        let ir = [rn.mul([c0[0], c1[0], c2[0]]), rn.mul([c0[1], c1[1], c2[1]]), rn.mul([c0[2], c1[2], c2[2]])];
        // Parallel axes: I + (2 p·h + m p·p) 1 − (p hᵀ + h pᵀ) − m p pᵀ.
        let diag = dot(p, hr) * 2.0 + dot(p, p) * cm;
        for a in 0..3 {
            for b in 0..3 {
                let mut v = ir[a][b] - (p[a] * hr[b] + hr[a] * p[b]) - p[a] * p[b] * cm;
                if a == b {
                    v += diag;
                }
                ci[a][b] = v;
            }
        }
        ch = add3(hr, [p[0] * cm, p[1] * cm, p[2] * cm]);
        // Spatial force (linear fl, angular fa about o_{i−1}) of the composite under the unit
        // motion of joint i: linear momentum m v + ω × h, angular momentum I ω + h × v.
        let (mut fl, mut fa);
        if dm.joints[i].prismatic {
            fl = [z, z, K::from_f64(cm)];
            fa = [ch[1], -ch[0], z];
            m[i][i] = fl[2];
        } else {
            fl = [-ch[1], ch[0], z];
            fa = [ci[0][2], ci[1][2], ci[2][2]];
            m[i][i] = fa[2];
        }
        for jj in (0..i).rev() {
            // From frame jj (about o_jj) to frame jj−1 (about o_{jj−1}), where joint jj's axis is z.
            let rj = &rot[jj];
            fa = rj.mul(add3(fa, cross(r[jj], fl)));
            fl = rj.mul(fl);
            let mji = if dm.joints[jj].prismatic { fl[2] } else { fa[2] };
            m[jj][i] = mji;
            m[i][jj] = mji;
        }
    }
}
