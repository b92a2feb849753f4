//! Model synthesis from module data: `ModRob2DHext` (thesis Alg. 1, eqs. 2.6–2.14) and
//! `ModRob2Dynpar` (eqs. 2.17–2.26), with the interval version of §3.4.3.
//!
//! # Frames
//! For joint unit k let `P''_k` be the frame at the joint connection point `PJ_k` with z along the
//! joint axis and x = x''_pl (fixed to the proximal side), and `D'_k(q) = P''_k R_z(δ^J_k) J_k(q)`
//! the frame at `PJ_k` with x = x'_dl (fixed to the distal side). The synthesis matrix
//! `F'_k = A^dl_k · Π A^l · A^pl_{k+1}` (eq. 2.6) is `P''_{k+1}` seen from `D'_k`; for the last joint
//! the "next axis" is the z axis of the assembly's final output frame (the tool flange), which is
//! how the thesis's tables obtain an N-th D-H row.
//!
//! * DH frame 0 is `P''_1` (φ_0 = 0, Alg. 1 line 1): `base = Π A^l (links before joint 1) · A^pl_1`.
//! * DH frame k is `D'_k F_k T_z(−n_k)` with `F_k = F'_k R_z(φ_k)` (eq. 2.9); hence the D-H row
//!   `d_k = n_{k−1} − p_k` (eq. 2.4), `θ_k = γ_k + q_k` with `γ_k = φ'_k + δ^J_k − φ_{k−1}` (eq. 2.12).
//! * `tool = T_z(n_N) R_z(−φ_N)`: the final output frame seen from DH frame N.
//!
//! # Deviation from the thesis (and from its MATLAB code)
//! Eq. 2.8 sets x_k along `z_k × z_{k−1}`. The public MATLAB code takes an element-wise `abs()` of
//! that cross product, which picks a sign per axis-aligned case (and is how Tab. 3.4's mixed signs
//! of α arise) but breaks perpendicularity for skewed geometry. Here the cross product is kept and
//! only its *sign* is normalised: the first component (x, y, z in `D'_k` coordinates) whose
//! magnitude exceeds [`SIGN_TOL`] is made positive. For axis-aligned cross products this is exactly
//! the MATLAB result; for skewed ones x_k stays on the common normal, so the kinematics are exact.
//!
//! # Dynamics
//! Bodies are accumulated as (mass m, first moment h = m·c, inertia about the current frame
//! origin I_o), which makes the plain sums of eqs. 2.17/2.21 valid and lets the change of frame of
//! eqs. 2.19–2.20 and 2.22–2.24 be written without dividing by a (possibly zero) mass:
//! moving to a frame with rotation R and origin U, `h' = Rᵀ(h − mU)` and
//! `I' = Rᵀ(I_o + (m|U|² − 2h·U)·1 − mUUᵀ + hUᵀ + Uhᵀ)R` (Steiner between two arbitrary points).
//! Only the final centre of mass `c = h/m` and `I_c = I_o − ((h·c)·1 − h cᵀ)` divide.
//! Link modules after the last joint belong to the last arm-link (the MATLAB code drops them).
//! Link modules before the first joint, and the proximal part of the first joint, are fixed to the
//! world and do not enter the dynamics.
//!
//! # Interval bounds (§3.4.3)
//! The parts' Tab. 3.1 bounds carry their inertia about the part's centre of mass
//! ([`RigidBodyBounds`], record version 3). Each part is moved on its own into DH frame i — the
//! rigid transform is known exactly, only the mass properties are uncertain — as
//! `[c'] = R[c] + U` and `[I'_c] = R[I_c]Rᵀ`, every interval entering each entry once (exact for
//! the axis permutations with signs of axis-aligned modules, an enclosure for any rotation). Then:
//! * a link with **one massive part** (mass upper bound > 0) has exactly that part's `[m]`, `[c']`
//!   and `[I'_c]` (plus the rotated inertias of its massless parts): no Steiner term at all, so
//!   Tab. 3.4's link-6 bounds come out as Tab. 3.4 states them;
//! * a link with **several massive parts** sums `I_o = Σ R I_c,k Rᵀ + m_k Sᵀ(c'_k)S(c'_k)` about
//!   the DH origin and moves the sum to the COM (`finish_interval`: COM intersected with the
//!   hull of the parts' COMs), and intersects that with the direct about-COM sum
//!   `Σ R I_c,k Rᵀ + m_k Sᵀ(c'_k − c)S(c'_k − c)` (both enclose the link's inertia; which one is
//!   tighter depends on how far the parts lie from the DH origin and from each other).
//!
//! The nominal path (`f64`) is the composition above; the interval path never feeds back into it.

use crate::interval::Interval;
use crate::model::{DhJoint, ExtDh, LinkBounds, LinkDynamics, Model, ModuleInstance, MAX_DOF};
use crate::scalar::Scalar;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use protocol::{JointBounds, JointType, JointUnit, LinkKinematics, PartKinematics, RigidBody, RigidBodyBounds, Unit};

/// Below this `‖z_k × z_{k−1}‖` (the sine of the angle between consecutive axes) the axes are
/// treated as parallel. Module records travel as f32 (rounding ~1e-7 relative), so the tolerances
/// sit above f32 rounding: with 1e-9 a parallel pair from an uploaded record came out skew, with a
/// different (ill-conditioned) D-H parametrization than the catalog's f64 data.
pub const ANGLE_TOL: f64 = 1e-6;
/// Below this distance, m, between parallel axes they are treated as overlapping.
pub const LENGTH_TOL: f64 = 1e-6;
/// Components of the unit cross product below this magnitude do not decide its sign.
pub const SIGN_TOL: f64 = 1e-9;

/// Relative position of consecutive joint axes (the cases of Alg. 1 lines 7–16).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AxisRelation {
    /// Coincident axes: φ = 0.
    Overlapping,
    /// Parallel (or antiparallel) distinct axes: x along the common normal (eq. 2.7).
    Parallel,
    /// Axes meeting in a point: x along the cross product (eq. 2.8), a = 0.
    Intersecting,
    /// Skew axes: x along the cross product (eq. 2.8), a ≠ 0.
    Skew,
}

/// Why no model can be built from an assembly.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SynthesisError {
    #[error("the assembly has no joint")]
    NoJoints,
    #[error("the assembly has {joints} joints, at most {MAX_DOF} are supported")]
    TooManyJoints { joints: usize },
    #[error("module {module}: connector {requested} requested, the module has {available}")]
    MissingConnector { module: usize, requested: usize, available: usize },
    #[error("module {module}: alternative output connectors need a link unit as last unit")]
    ConnectorOnJoint { module: usize },
}

/// Result of the synthesis: the model, and for each D-H row the relation of its two axes.
#[derive(Clone, Debug, PartialEq)]
pub struct Synthesis {
    pub model: Model,
    /// Relation between the axis of joint k and the next axis (joint k+1, or the final output z).
    pub relations: Vec<AxisRelation>,
}

// ---- elementary transforms -------------------------------------------------------------------

fn tz(d: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(0.0, 0.0, d), UnitQuaternion::identity())
}
fn tx(a: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(a, 0.0, 0.0), UnitQuaternion::identity())
}
fn rz(t: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t))
}
fn rx(t: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t))
}

/// `A^pl = R_z(−δ^pl) T_z(−p^pl) T_x(a^pl) R_x(α^pl) T_z(n^pl)`: joint frame `P''` in the input frame
/// (eq. 2.6).
pub fn proximal_transform(k: &PartKinematics<f64>) -> Isometry3<f64> {
    rz(-k.delta) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n)
}

/// `A^dl = T_z(−p^dl) T_x(a^dl) R_x(α^dl) T_z(n^dl) R_z(δ^dl)`: output frame in the joint frame `D'`
/// (eq. 2.6).
pub fn distal_transform(k: &PartKinematics<f64>) -> Isometry3<f64> {
    tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta)
}

/// `A^l = R_z(−δ^in) T_z(−p) T_x(a) R_x(α) T_z(n) R_z(δ^out)`: output frame in the input frame of a
/// link unit (eq. 2.6, eq. 2.18).
pub fn link_transform(k: &LinkKinematics<f64>) -> Isometry3<f64> {
    rz(-k.delta_in) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta_out)
}

/// `R_z(δ^J) J(q)`: frame `D'` in frame `P''` at joint position q, with `J = R_z(q)` (revolute) or
/// `T_z(q)` (prismatic).
pub fn joint_motion(unit: &JointUnit<f64>, q: f64) -> Isometry3<f64> {
    match unit.joint_type {
        JointType::Revolute => rz(unit.delta_j + q),
        JointType::Prismatic => rz(unit.delta_j) * tz(q),
    }
}

// ---- Alg. 1 -----------------------------------------------------------------------------------

/// φ_k of Alg. 1 (lines 7–16) and the axis relation, from the synthesis matrix `F'_k`.
pub fn synthesis_angle(f_prime: &Isometry3<f64>) -> (f64, AxisRelation) {
    let r = f_prime.rotation.to_rotation_matrix();
    let u = f_prime.translation.vector;
    let z_next = r.matrix().column(2).into_owned();
    let cross = z_next.cross(&Vector3::z());
    if cross.norm() < ANGLE_TOL {
        if u.xy().norm() < LENGTH_TOL {
            (0.0, AxisRelation::Overlapping)
        } else {
            let v = r.transpose() * u; // eq. 2.7
            (v.y.atan2(v.x), AxisRelation::Parallel)
        }
    } else {
        let mut vp = cross / cross.norm();
        if let Some(first) = vp.iter().copied().find(|c| c.abs() > SIGN_TOL) {
            if first < 0.0 {
                vp = -vp;
            }
        }
        let v = r.transpose() * vp; // eq. 2.8
        let phi = v.y.atan2(v.x);
        // Intersecting or skew: decided by the common-normal length a (eq. 2.11).
        let x = r * Vector3::new(phi.cos(), phi.sin(), 0.0);
        let rel = if u.dot(&x).abs() < LENGTH_TOL { AxisRelation::Intersecting } else { AxisRelation::Skew };
        (phi, rel)
    }
}

/// Extended D-H parameters (a, α, φ', p, n) from the synthesis matrix `F = F' R_z(φ)`:
/// eqs. 2.11, 2.13, 2.14 (φ' is the first term of eq. 2.12).
pub fn ext_dh_from_synthesis_matrix(f: &Isometry3<f64>, parallel: bool) -> (f64, f64, f64, f64, f64) {
    let m = f.to_homogeneous();
    let (rx_, ry_) = (m[(0, 0)], m[(1, 0)]);
    let (sz, tz_) = (m[(2, 1)], m[(2, 2)]);
    let (ux, uy, uz) = (m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    let a = ux * rx_ + uy * ry_;
    let alpha = sz.atan2(tz_);
    let phi_p = ry_.atan2(rx_);
    let (n, p) = if parallel {
        (0.0, -uz) // eq. 2.14
    } else {
        let n = (ux * ry_ - uy * rx_) / sz; // eq. 2.13
        let p = (ux * tz_ * ry_ - uz * sz - uy * tz_ * rx_) / sz;
        (n, p)
    };
    (a, alpha, phi_p, p, n)
}

/// One element of the flattened chain of units (built once per synthesis; boxing the joint
/// variant would buy nothing).
#[allow(clippy::large_enum_variant)]
enum Elem<'a> {
    Joint {
        unit: &'a JointUnit<f64>,
        limits: protocol::JointLimits<f64>,
        elastic: Option<protocol::Elasticity<f64>>,
        bounds: JointBounds<f64>,
        /// The record carries no bounds: the unit's parameters are known exactly.
        exact: bool,
    },
    Link {
        kin: LinkKinematics<f64>,
        body: &'a RigidBody<f64>,
        bounds: RigidBodyBounds<f64>,
        /// The record carries no bounds.
        exact: bool,
    },
}

fn flatten(modules: &[ModuleInstance]) -> Result<Vec<Elem<'_>>, SynthesisError> {
    let mut out = Vec::new();
    for (mi, m) in modules.iter().enumerate() {
        let available = m.data.connector_count();
        if m.connector >= available {
            return Err(SynthesisError::MissingConnector { module: mi, requested: m.connector, available });
        }
        let last = m.data.units.len().saturating_sub(1);
        for (ui, u) in m.data.units.iter().enumerate() {
            match u {
                Unit::Joint { unit, limits, elastic, bounds, .. } => {
                    if ui == last && !m.data.alt_outputs.is_empty() {
                        return Err(SynthesisError::ConnectorOnJoint { module: mi });
                    }
                    out.push(Elem::Joint {
                        unit,
                        limits: *limits,
                        elastic: *elastic,
                        bounds: unit.bounds_or_exact(bounds),
                        exact: bounds.is_none(),
                    })
                }
                Unit::Link { unit, bounds } => {
                    let kin = if ui == last && m.connector > 0 {
                        m.data.alt_outputs[m.connector - 1]
                    } else {
                        unit.kinematics
                    };
                    out.push(Elem::Link {
                        kin,
                        body: &unit.body,
                        bounds: bounds.unwrap_or_else(|| RigidBodyBounds::exact(&unit.body)),
                        exact: bounds.is_none(),
                    })
                }
            }
        }
    }
    Ok(out)
}

/// Mass properties in some frame, for any scalar: mass, centre of mass, inertia about the origin.
#[derive(Clone, Copy, Debug)]
struct Body<S: Scalar> {
    m: S,
    c: Vector3<S>,
    i: Matrix3<S>,
}

impl Body<f64> {
    fn nominal(b: &RigidBody<f64>) -> Self {
        let t = b.inertia.matrix();
        Body { m: b.mass, c: Vector3::from(b.com), i: Matrix3::from_fn(|r, c| t[r][c]) }
    }
}

/// Tab. 3.1 bounds of one part as intervals (§3.4.3): mass, centre of mass and inertia **about
/// the centre of mass** ([`RigidBodyBounds`], record version 3), in some frame.
#[derive(Clone, Copy, Debug)]
struct PartBounds {
    m: Interval,
    c: Vector3<Interval>,
    ic: Matrix3<Interval>,
}

impl PartBounds {
    fn new(b: &RigidBodyBounds<f64>) -> Self {
        let iv = |x: &protocol::Bound<f64>| Interval::new(x.lo, x.hi);
        let t = b.inertia.matrix();
        PartBounds {
            m: iv(&b.mass),
            c: Vector3::new(iv(&b.com[0]), iv(&b.com[1]), iv(&b.com[2])),
            ic: Matrix3::from_fn(|r, c| iv(&t[r][c])),
        }
    }

    /// The part seen from a frame in which its own frame has rotation `r` and origin `u`:
    /// `[c'] = r[c] + u`, `[I'_c] = r[I_c]rᵀ`. Entry `(a, b)` of the inertia is
    /// `Σ_j r_aj r_bj I_jj + Σ_{j<l} (r_aj r_bl + r_al r_bj) I_jl`: each interval (the symmetric
    /// pair `I_jl = I_lj` as one) enters once, so every entry is the exact range up to outward
    /// rounding — for an axis permutation with signs the entries are just permuted (and negated).
    fn moved(&self, r: &Matrix3<f64>, u: &Vector3<f64>) -> Self {
        let p = Interval::point;
        let c = Vector3::from_fn(|a, _| (0..3).fold(p(u[a]), |s, j| s + self.c[j].scale(r[(a, j)])));
        let mut ic = Matrix3::repeat(p(0.0));
        for a in 0..3 {
            for b in a..3 {
                let mut e = p(0.0);
                for j in 0..3 {
                    e += (p(r[(a, j)]) * p(r[(b, j)])) * self.ic[(j, j)];
                    for l in j + 1..3 {
                        let coef = p(r[(a, j)]) * p(r[(b, l)]) + p(r[(a, l)]) * p(r[(b, j)]);
                        e += coef * self.ic[(j, l)];
                    }
                }
                ic[(a, b)] = e;
                ic[(b, a)] = e;
            }
        }
        PartBounds { m: self.m, c, ic }
    }
}

/// `[m] Sᵀ([v]) S([v]) = [m]([|v|²]·1 − [v][v]ᵀ)` entry by entry, `[m]` and each `[v_k]` used
/// once per entry (squares as squares).
fn steiner(m: Interval, v: &Vector3<Interval>) -> Matrix3<Interval> {
    let sq = v.map(|x| x.sqr());
    let d = |a: usize, b: usize| m * (sq[a] + sq[b]);
    let o = |a: usize, b: usize| -(m * (v[a] * v[b]));
    Matrix3::new(d(1, 2), o(0, 1), o(0, 2), o(0, 1), d(0, 2), o(1, 2), o(0, 2), o(1, 2), d(0, 1))
}

/// Aggregate (m, h = m·c, I_o) expressed in the current frame.
#[derive(Clone, Copy, Debug)]
struct Aggregate<S: Scalar> {
    m: S,
    h: Vector3<S>,
    io: Matrix3<S>,
}

impl<S: Scalar> Aggregate<S> {
    fn empty() -> Self {
        Aggregate { m: S::zero(), h: Vector3::zeros(), io: Matrix3::zeros() }
    }

    /// Eqs. 2.17 / 2.21: plain sums, valid because every inertia is about the same origin.
    fn add(&mut self, b: &Body<S>) {
        self.m += b.m;
        self.h += b.c * b.m;
        self.io += b.i;
    }

    /// Re-expresses the aggregate in the frame whose pose in the current frame is `child`
    /// (eqs. 2.19–2.20 and 2.22–2.24 in first-moment form).
    fn express_in(&self, child: &Isometry3<f64>) -> Self {
        let rot = child.rotation.to_rotation_matrix().into_inner().map(S::from_f64);
        let u_f = child.translation.vector;
        let u = u_f.map(S::from_f64);
        let h_dot_u = self.h.dot(&u);
        let shift = self.m.scale(u_f.norm_squared()) - h_dot_u - h_dot_u;
        let mut i_new = self.io - (u * u.transpose()) * self.m + self.h * u.transpose() + u * self.h.transpose();
        for k in 0..3 {
            i_new[(k, k)] += shift;
        }
        let rt = rot.transpose();
        Aggregate { m: self.m, h: rt * (self.h - u * self.m), io: rt * i_new * rot }
    }

    /// Mass, centre of mass and inertia about the centre of mass. A zero mass gives c = 0, I_c = I_o.
    fn finish(&self) -> (S, Vector3<S>, Matrix3<S>) {
        if self.m.is_zero() {
            return (self.m, Vector3::zeros(), self.io);
        }
        let c = self.h / self.m;
        let hc = self.h.dot(&c);
        let mut ic = self.io + self.h * c.transpose();
        for k in 0..3 {
            ic[(k, k)] -= hc;
        }
        (self.m, c, ic)
    }
}

impl Aggregate<f64> {
    /// [`Aggregate::finish`] with the inertia made exactly symmetric (rounding in the rotations
    /// and in `h cᵀ` leaves ulp-level asymmetry).
    fn finish_symmetric(&self) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let (m, c, i) = self.finish();
        (m, c, (i + i.transpose()) * 0.5)
    }
}

/// The chain between joint k and the next axis, for the dynamics pass.
struct Segment {
    joint: usize,
    /// Link units after joint k: body index in `elems` and the unit's transform.
    links: Vec<(usize, Isometry3<f64>)>,
    /// Index of joint k+1 in `elems`, if any.
    next: Option<usize>,
    /// Pose of DH frame k in the frame where the segment ends (input of joint k+1, or final output).
    dh_in_end: Isometry3<f64>,
}

/// Composes arm-link k from its parts (eqs. 2.17–2.24): every part is moved on its own, frame by
/// frame, into DH frame k and only there summed. Returns the sum and each part's (mass, centre of
/// mass) in DH frame k. (Generic over the scalar; the interval bounds use [`compose_bounds`].)
fn compose<S: Scalar>(seg: &Segment, body: &impl Fn(usize, Part) -> Body<S>) -> (Aggregate<S>, Vec<(S, Vector3<S>)>) {
    let single = |b: &Body<S>| {
        let mut a = Aggregate::empty();
        a.add(b);
        (a, b.c)
    };
    let mut parts = vec![single(&body(seg.joint, Part::Distal))];
    let move_all = |parts: &mut Vec<(Aggregate<S>, Vector3<S>)>, t: &Isometry3<f64>| {
        let rt = t.rotation.to_rotation_matrix().into_inner().transpose().map(S::from_f64);
        let u = t.translation.vector.map(S::from_f64);
        for (a, c) in parts.iter_mut() {
            *a = a.express_in(t);
            *c = rt * (*c - u);
        }
    };
    for (idx, t) in &seg.links {
        parts.push(single(&body(*idx, Part::Link)));
        move_all(&mut parts, t);
    }
    if let Some(next) = seg.next {
        parts.push(single(&body(next, Part::Proximal)));
    }
    move_all(&mut parts, &seg.dh_in_end);
    let mut sum = Aggregate::empty();
    for (a, _) in &parts {
        sum.m += a.m;
        sum.h += a.h;
        sum.io += a.io;
    }
    (sum, parts.into_iter().map(|(a, c)| (a.m, c)).collect())
}

/// The interval link parameters of arm-link k (§3.4.3): the parts in the order of [`compose`],
/// each moved by its pose in DH frame k (tracked frame by frame as `compose` moves its COMs), then
/// combined by [`link_from_parts`].
fn compose_bounds(
    seg: &Segment,
    part: &impl Fn(usize, Part) -> PartBounds,
) -> (Interval, Vector3<Interval>, Matrix3<Interval>) {
    // (bounds in the part's own frame, rotation and origin of that frame in the current frame)
    let mut parts = vec![(part(seg.joint, Part::Distal), Matrix3::identity(), Vector3::zeros())];
    let move_all = |parts: &mut Vec<(PartBounds, Matrix3<f64>, Vector3<f64>)>, t: &Isometry3<f64>| {
        let rt = t.rotation.to_rotation_matrix().into_inner().transpose();
        let u = t.translation.vector;
        for (_, r, o) in parts.iter_mut() {
            *r = rt * *r;
            *o = rt * (*o - u);
        }
    };
    for (idx, t) in &seg.links {
        parts.push((part(*idx, Part::Link), Matrix3::identity(), Vector3::zeros()));
        move_all(&mut parts, t);
    }
    if let Some(next) = seg.next {
        parts.push((part(next, Part::Proximal), Matrix3::identity(), Vector3::zeros()));
    }
    move_all(&mut parts, &seg.dh_in_end);
    let moved: Vec<PartBounds> = parts.iter().map(|(b, r, o)| b.moved(r, o)).collect();
    link_from_parts(&moved)
}

/// Mass, centre of mass and inertia about the centre of mass of a link from its parts' bounds,
/// all in DH frame k (see the module documentation, "Interval bounds").
fn link_from_parts(parts: &[PartBounds]) -> (Interval, Vector3<Interval>, Matrix3<Interval>) {
    let zero = Interval::point(0.0);
    let mass = parts.iter().fold(zero, |s, p| s + p.m);
    // Σ R I_c,k Rᵀ: every part's inertia about its own COM (a massless part's about any point).
    let own = parts.iter().fold(Matrix3::repeat(zero), |s, p| s + p.ic);
    let massive: Vec<&PartBounds> = parts.iter().filter(|p| p.m.hi > 0.0).collect();
    match massive[..] {
        // No mass: c = 0 and I_c = I_o, as the nominal `Aggregate::finish`.
        [] => (mass, Vector3::repeat(zero), own),
        // The link's COM is the part's: its inertia moves without a Steiner term.
        [one] => (mass, one.c, own),
        _ => {
            let mut sum = Aggregate::<Interval>::empty();
            sum.io = own;
            for p in parts {
                sum.m += p.m;
                sum.h += p.c * p.m;
                sum.io += steiner(p.m, &p.c);
            }
            let hull_of: Vec<(Interval, Vector3<Interval>)> = parts.iter().map(|p| (p.m, p.c)).collect();
            let (m, c, ic) = finish_interval(&sum, &hull_of);
            let direct = massive.iter().fold(own, |s, p| s + steiner(p.m, &(p.c - c)));
            (m, c, ic.zip_map(&direct, |a, b| a.intersect(&b).unwrap_or(a)))
        }
    }
}

/// Interval version of [`Aggregate::finish`]: the centre of mass h/[m] is intersected with the
/// hull of the parts' centres of mass — a mass-weighted mean with weights ≥ 0 lies in their convex
/// hull — which removes much of the dependency of `[m][c]/[m]`.
fn finish_interval(
    sum: &Aggregate<Interval>,
    parts: &[(Interval, Vector3<Interval>)],
) -> (Interval, Vector3<Interval>, Matrix3<Interval>) {
    if num_traits::Zero::is_zero(&sum.m) {
        return (sum.m, Vector3::zeros(), sum.io);
    }
    let mut c = sum.h / sum.m;
    let massive: Vec<_> = parts.iter().filter(|(m, _)| m.hi > 0.0).collect();
    if let Some(first) = massive.first() {
        for k in 0..3 {
            let hull = massive.iter().fold(first.1[k], |h, (_, pc)| h.hull(&pc[k]));
            c[k] = c[k].intersect(&hull).unwrap_or(c[k]);
        }
    }
    let hc = sum.h.dot(&c);
    let mut ic = sum.io + sum.h * c.transpose();
    for k in 0..3 {
        ic[(k, k)] -= hc;
    }
    // Entries (r, c) and (c, r) enclose the same value: keep their intersection.
    for r in 0..3 {
        for k in r + 1..3 {
            let both = ic[(r, k)].intersect(&ic[(k, r)]).unwrap_or(ic[(r, k)]);
            ic[(r, k)] = both;
            ic[(k, r)] = both;
        }
    }
    (sum.m, c, ic)
}

#[derive(Clone, Copy)]
enum Part {
    Proximal,
    Distal,
    Link,
}

/// Synthesizes the model of an assembly: `ModRob2DHext` (Alg. 1), the standard D-H table, and
/// `ModRob2Dynpar` (eqs. 2.17–2.26), plus the interval bounds \[Δ\] of §3.4.3 when any module
/// carries bounds. The module data are assumed validated (see `protocol::validate`).
pub fn synthesize(modules: &[ModuleInstance]) -> Result<Synthesis, SynthesisError> {
    let elems = flatten(modules)?;
    let joints: Vec<usize> =
        elems.iter().enumerate().filter(|(_, e)| matches!(e, Elem::Joint { .. })).map(|(i, _)| i).collect();
    if joints.is_empty() {
        return Err(SynthesisError::NoJoints);
    }
    if joints.len() > MAX_DOF {
        return Err(SynthesisError::TooManyJoints { joints: joints.len() });
    }
    let joint_unit = |i: usize| match &elems[i] {
        Elem::Joint { unit, .. } => *unit,
        Elem::Link { .. } => unreachable!("index comes from the joint list"),
    };

    // Base: link modules before joint 1, then the proximal part of joint 1 (frame 0 = P''_1).
    let mut base = Isometry3::identity();
    for e in &elems[..joints[0]] {
        if let Elem::Link { kin, .. } = e {
            base *= link_transform(kin);
        }
    }
    base *= proximal_transform(&joint_unit(joints[0]).proximal);

    let n = joints.len();
    let mut ext = Vec::with_capacity(n);
    let mut dh = Vec::with_capacity(n);
    let mut relations = Vec::with_capacity(n);
    let mut segments = Vec::with_capacity(n);
    let (mut phi_prev, mut n_prev) = (0.0, 0.0);
    let mut tool = Isometry3::identity();
    for k in 0..n {
        let ju = joint_unit(joints[k]);
        let end = if k + 1 < n { joints[k + 1] } else { elems.len() };
        let mut f_prime = distal_transform(&ju.distal);
        let mut links = Vec::new();
        for (idx, e) in elems.iter().enumerate().take(end).skip(joints[k] + 1) {
            if let Elem::Link { kin, .. } = e {
                let t = link_transform(kin);
                f_prime *= t;
                links.push((idx, t));
            }
        }
        let next = (k + 1 < n).then(|| joints[k + 1]);
        let pl_next = next.map(|j| proximal_transform(&joint_unit(j).proximal)).unwrap_or_else(Isometry3::identity);
        f_prime *= pl_next;

        let (phi, rel) = synthesis_angle(&f_prime);
        let f = f_prime * rz(phi);
        let parallel = matches!(rel, AxisRelation::Parallel | AxisRelation::Overlapping);
        let (a, alpha, phi_p, p, n_k) = ext_dh_from_synthesis_matrix(&f, parallel);
        let gamma = phi_p + ju.delta_j - phi_prev; // eq. 2.12
        ext.push(ExtDh { a, alpha, gamma, p, n: n_k });
        dh.push(DhJoint { joint_type: ju.joint_type, a, alpha, d: n_prev - p, theta: gamma }); // eqs. 2.4–2.5
        relations.push(rel);
        // DH frame k in the segment's end frame: (P''_{k+1} or final output) R_z(φ_k) T_z(−n_k).
        let dh_in_end = pl_next * rz(phi) * tz(-n_k);
        segments.push(Segment { joint: joints[k], links, next, dh_in_end });
        if k + 1 == n {
            tool = tz(n_k) * rz(-phi);
        }
        phi_prev = phi;
        n_prev = n_k;
    }

    // ModRob2Dynpar, nominal.
    let nominal = |idx: usize, part: Part| match (&elems[idx], part) {
        (Elem::Joint { unit, .. }, Part::Distal) => Body::nominal(&unit.distal_body),
        (Elem::Joint { unit, .. }, _) => Body::nominal(&unit.proximal_body),
        (Elem::Link { body, .. }, _) => Body::nominal(body),
    };
    let mut links = Vec::with_capacity(n);
    for seg in &segments {
        let (mass, com, inertia) = compose::<f64>(seg, &nominal).0.finish_symmetric();
        let Elem::Joint { unit, limits, elastic, .. } = &elems[seg.joint] else { unreachable!() };
        links.push(LinkDynamics { mass, com, inertia, drive: unit.drive, elastic: *elastic, limits: *limits });
    }

    // §3.4.3: the interval link parameters from the parts' about-COM bounds, when any module
    // carries bounds.
    let any_bounds = modules.iter().any(|m| {
        m.data.units.iter().any(|u| match u {
            Unit::Joint { bounds, .. } => bounds.is_some(),
            Unit::Link { bounds, .. } => bounds.is_some(),
        })
    });
    let bounds = any_bounds.then(|| {
        let interval = |idx: usize, part: Part| match (&elems[idx], part) {
            (Elem::Joint { bounds, .. }, Part::Distal) => PartBounds::new(&bounds.distal_body),
            (Elem::Joint { bounds, .. }, _) => PartBounds::new(&bounds.proximal_body),
            (Elem::Link { bounds, .. }, _) => PartBounds::new(bounds),
        };
        let exact = |idx: usize| match &elems[idx] {
            Elem::Joint { exact, .. } | Elem::Link { exact, .. } => *exact,
        };
        segments
            .iter()
            .zip(&links)
            .map(|(seg, nominal)| {
                // A link all of whose parts are known exactly is known exactly: its bounds are the
                // nominal values, not the rounding-wide result of interval arithmetic on points
                // (which would make every link "uncertain" to the robust controllers).
                if exact(seg.joint) && seg.links.iter().all(|(i, _)| exact(*i)) && seg.next.is_none_or(exact) {
                    let p = Interval::point;
                    return LinkBounds {
                        mass: p(nominal.mass),
                        com: [p(nominal.com.x), p(nominal.com.y), p(nominal.com.z)],
                        inertia: [0, 1, 2].map(|r| [0, 1, 2].map(|c| p(nominal.inertia[(r, c)]))),
                        viscous: p(nominal.drive.viscous),
                        coulomb: p(nominal.drive.coulomb),
                        rotor_inertia: p(nominal.drive.rotor_inertia),
                    };
                }
                let (mass, com, inertia) = compose_bounds(seg, &interval);
                let Elem::Joint { bounds, .. } = &elems[seg.joint] else { unreachable!() };
                let iv = |b: &protocol::Bound<f64>| Interval::new(b.lo, b.hi);
                LinkBounds {
                    mass,
                    com: [com.x, com.y, com.z],
                    inertia: [0, 1, 2].map(|r| [0, 1, 2].map(|c| inertia[(r, c)])),
                    viscous: iv(&bounds.drive.viscous),
                    coulomb: iv(&bounds.drive.coulomb),
                    rotor_inertia: iv(&bounds.drive.rotor_inertia),
                }
            })
            .collect()
    });

    Ok(Synthesis { model: Model { joints: dh, ext_dh: ext, base, tool, links, bounds }, relations })
}
