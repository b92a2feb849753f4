//! Dynamics of a serial arm in DH frames: one Newton-Euler recursion generic over its number types
//! (thesis App. A, §3.4.2, §4.5), and the algorithms built on it.
//!
//! | function | thesis | what it returns |
//! |---|---|---|
//! | [`nea`] | Alg. 2 | u = M q̈ + C q̇ + f(q̇) + g + J q̈ |
//! | [`nea_rigid`] | Alg. 2 without drive terms | M q̈ + C q̇ + g |
//! | [`nea_star`] | Alg. 3 | M q̈ + C(q, q̇) q̇_a + f(q̇) + g + J q̈ |
//! | [`gravity`] | | g(q) |
//! | [`mass_matrix`] | composite rigid body, O(N²) | M(q) (links only) |
//! | [`coriolis_matrix`] | Alg. 3 by columns, shared forward pass, O(N²) | C(q, q̇) with Ṁ − 2C skew (eq. 2.2) |
//! | [`forward_dynamics`] | Cholesky of M + J | q̈ |
//! | [`ianea_star`] | Alg. 4 | \[u\] ⊇ {NEA*(Δ) : Δ ∈ \[Δ\]} |
//! | [`phi_id`], [`phi_pb`], [`rho`] | eqs. 3.39, 3.40, 3.7, 3.28 | perturbation bounds (IANEA*, Alg. 4 as printed) |
//! | [`phi_id_tight`], [`phi_pb_tight`] | eqs. 3.39, 3.40 | the same, each uncertain parameter once: the exact range |
//! | [`nea_d1`], [`nea_d2`], [`ejnea`] | §4.5 | NEA', NEA'', EJNEA |
//!
//! Notation: M is the inertia matrix of the rigid links; J = diag(σ_r,i² I_m,i) the rotor
//! inertias reflected through the gears (eq. 4.1's J); f(q̇) = β_v q̇ + β_c sign(q̇) with
//! **sign(0) = 0** (a joint at rest carries no Coulomb torque in the model); g the gravity vector.
//! Units: SI throughout — q in rad (revolute) or m (prismatic), u in N·m or N.
//!
//! The recursion, [`rnea::newton_euler`], is written once over three number types: `K` for the
//! kinematic quantities (f64, or the Taylor jet [`Jet2`](crate::scalar::Jet2)), `P` for the
//! dynamic parameters (f64, or [`Interval`]) and `S` for forces and torques. NEA, NEA*, IANEA*,
//! NEA' and NEA'' are instantiations of it.
//!
//! Nothing here allocates: all storage is fixed-capacity, sized by [`MAX_DOF`]. A [`DynModel`] is
//! built once from a [`Model`] (it precomputes sin/cos of the twists α_i and the link inertias about
//! the DH origins) and is then only read.

// The recursions index several parallel per-link arrays at once; index loops read more clearly
// there than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod crba;
pub mod elastic;
pub mod enclosure;
pub mod examples;
pub mod fd;
pub mod interval;
pub mod rnea;

#[cfg(test)]
mod tests;

pub use crba::{mass_matrix, mass_matrix_generic};
pub use elastic::{ejnea, nea_d1, nea_d2};
pub use enclosure::{phi_id_tight, phi_pb_tight};
pub use fd::{
    add_rotor_inertia, cholesky_factor, cholesky_solve, cholesky_solve_factored, forward_dynamics, NotPositiveDefinite,
};
pub use interval::{ianea_star, phi_id, phi_pb, rho, MidRad, NoBounds};
pub use rnea::{coriolis_matrix, coriolis_matrix_generic, gravity, nea, nea_rigid, nea_star, newton_euler, JointTerms};

use crate::interval::Interval;
use crate::model::{Model, MAX_DOF};
use protocol::JointType;

/// An N×N joint-space matrix in fixed storage; entries `[r][c]` with `r, c < N` are meaningful,
/// the rest are left untouched by the algorithms.
pub type JointMatrix = [[f64; MAX_DOF]; MAX_DOF];

/// A zeroed [`JointMatrix`].
pub const fn joint_matrix() -> JointMatrix {
    [[0.0; MAX_DOF]; MAX_DOF]
}

/// Standard gravity in the world frame, m/s²: (0, 0, −9.81).
pub const GRAVITY_WORLD: [f64; 3] = [0.0, 0.0, -9.81];

/// One D-H row prepared for the recursions: eq. 2.3 with sin/cos of α_i precomputed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointGeom {
    /// Prismatic (d_i = d + q_i) rather than revolute (θ_i = θ + q_i).
    pub prismatic: bool,
    /// a_i, m.
    pub a: f64,
    /// d_i at q_i = 0, m.
    pub d: f64,
    /// θ_i at q_i = 0, rad.
    pub theta: f64,
    /// sin α_i.
    pub sa: f64,
    /// cos α_i.
    pub ca: f64,
}

/// Dynamic parameters of arm-link i over a number type `P` (f64 nominal, or [`Interval`] bounds):
/// the row of **DynPar** (eqs. 2.21–2.26) or of \[Δ\] (§3.2) the recursion reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkParams<P> {
    /// m_i, kg.
    pub mass: P,
    /// r_{D_i,C_i} in DH frame i, m.
    pub com: [P; 3],
    /// I_i about the centre of mass, DH frame i axes, row-major, kg·m².
    pub inertia: [[P; 3]; 3],
    /// β_v,i, N·m·s/rad (N·s/m).
    pub viscous: P,
    /// β_c,i, N·m (N).
    pub coulomb: P,
    /// J_i = σ_r,i² I_m,i, the rotor inertia reflected to the joint, kg·m² (kg).
    pub rotor: P,
    /// Link-side damping D_i of eq. 4.2 (0 for rigid joints), N·m·s/rad.
    pub link_damping: P,
}

impl<P: Copy> LinkParams<P> {
    /// Every parameter through `f` (e.g. `Interval::point` for degenerate bounds).
    pub fn map<Q>(&self, f: impl Fn(P) -> Q) -> LinkParams<Q> {
        LinkParams {
            mass: f(self.mass),
            com: self.com.map(&f),
            inertia: self.inertia.map(|r| r.map(&f)),
            viscous: f(self.viscous),
            coulomb: f(self.coulomb),
            rotor: f(self.rotor),
            link_damping: f(self.link_damping),
        }
    }
}

impl<P: crate::scalar::Scalar> LinkParams<P> {
    /// All parameters zero.
    pub fn zero() -> Self {
        let z = P::zero();
        LinkParams { mass: z, com: [z; 3], inertia: [[z; 3]; 3], viscous: z, coulomb: z, rotor: z, link_damping: z }
    }
}

/// A [`Model`] compiled for the recursions: fixed-capacity, built once, then only read.
#[derive(Clone, Debug, PartialEq)]
pub struct DynModel {
    n: usize,
    joints: [JointGeom; MAX_DOF],
    links: [LinkParams<f64>; MAX_DOF],
    /// First moment m_i r_{D_i,C_i} (frame i), kg·m — for the composite-rigid-body pass.
    first_moment: [[f64; 3]; MAX_DOF],
    /// Inertia about the DH origin o_i (frame i axes), kg·m² — for the composite-rigid-body pass.
    inertia_origin: [[[f64; 3]; 3]; MAX_DOF],
    /// 1/K_i for elastic joints, 0 for rigid ones, rad/(N·m).
    compliance: [f64; MAX_DOF],
    bounds: Option<[LinkParams<Interval>; MAX_DOF]>,
    /// \[Δ\] in midpoint-radius form, the parameter type of IANEA*.
    bounds_mr: [LinkParams<interval::MidRad>; MAX_DOF],
    /// Links with at least one non-degenerate bound.
    uncertain: [bool; MAX_DOF],
    /// What of each link's bounds the tight enclosure ranges (from \[Δ\] and Δ₀).
    plans: [enclosure::Plan; MAX_DOF],
    /// Gravity in DH frame 0, m/s².
    gravity: [f64; 3],
}

impl DynModel {
    /// Compiles `model` with gravity [`GRAVITY_WORLD`] given in the world frame.
    ///
    /// # Panics
    /// If the model has more than [`MAX_DOF`] joints.
    pub fn new(model: &Model) -> Self {
        Self::with_gravity(model, GRAVITY_WORLD)
    }

    /// Compiles `model` with gravity `g_world` (m/s², world frame, i.e. the frame `model.base`
    /// is given in); it is stored rotated into DH frame 0.
    pub fn with_gravity(model: &Model, g_world: [f64; 3]) -> Self {
        let n = model.dof();
        assert!(n <= MAX_DOF, "{n} joints exceed MAX_DOF = {MAX_DOF}");
        assert_eq!(model.links.len(), n, "one LinkDynamics per joint");
        let geom0 = JointGeom { prismatic: false, a: 0.0, d: 0.0, theta: 0.0, sa: 0.0, ca: 1.0 };
        let mut dm = DynModel {
            n,
            joints: [geom0; MAX_DOF],
            links: [LinkParams::zero(); MAX_DOF],
            first_moment: [[0.0; 3]; MAX_DOF],
            inertia_origin: [[[0.0; 3]; 3]; MAX_DOF],
            compliance: [0.0; MAX_DOF],
            bounds: None,
            bounds_mr: [LinkParams::zero(); MAX_DOF],
            uncertain: [false; MAX_DOF],
            plans: [enclosure::Plan::EMPTY; MAX_DOF],
            gravity: [0.0; 3],
        };
        for (i, j) in model.joints.iter().enumerate() {
            let (sa, ca) = j.alpha.sin_cos();
            dm.joints[i] =
                JointGeom { prismatic: j.joint_type == JointType::Prismatic, a: j.a, d: j.d, theta: j.theta, sa, ca };
        }
        for (i, l) in model.links.iter().enumerate() {
            let sigma2 = l.drive.gear_ratio * l.drive.gear_ratio;
            let mut inertia = [[0.0; 3]; 3];
            for (r, row) in inertia.iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v = l.inertia[(r, c)];
                }
            }
            let p = LinkParams {
                mass: l.mass,
                com: [l.com.x, l.com.y, l.com.z],
                inertia,
                viscous: l.drive.viscous,
                coulomb: l.drive.coulomb,
                rotor: sigma2 * l.drive.rotor_inertia,
                link_damping: l.elastic.map_or(0.0, |e| e.link_damping),
            };
            dm.compliance[i] = l.elastic.map_or(0.0, |e| 1.0 / e.stiffness);
            dm.set_link_params(i, p);
        }
        if let Some(b) = &model.bounds {
            assert_eq!(b.len(), n, "one LinkBounds per joint");
            let mut bounds = [LinkParams::<Interval>::zero(); MAX_DOF];
            for (i, lb) in b.iter().enumerate() {
                let sigma2 = model.links[i].drive.gear_ratio * model.links[i].drive.gear_ratio;
                bounds[i] = LinkParams {
                    mass: lb.mass,
                    com: lb.com,
                    inertia: lb.inertia,
                    viscous: lb.viscous,
                    coulomb: lb.coulomb,
                    // A degenerate bound stays degenerate (an outward-rounded product would widen it
                    // by an ulp and make the link count as uncertain).
                    rotor: if lb.rotor_inertia.lo == lb.rotor_inertia.hi {
                        Interval::point(sigma2 * lb.rotor_inertia.lo)
                    } else {
                        lb.rotor_inertia * sigma2
                    },
                    link_damping: Interval::point(dm.links[i].link_damping),
                };
            }
            dm.set_bounds(Some(&bounds[..n]));
        }
        dm.set_gravity(model, g_world);
        dm
    }

    /// Sets gravity `g_world` (m/s², world frame).
    pub fn set_gravity(&mut self, model: &Model, g_world: [f64; 3]) {
        let g = model.base.rotation.inverse() * nalgebra::Vector3::from(g_world);
        self.gravity = [g.x, g.y, g.z];
    }

    /// Number of joints N.
    #[inline]
    pub fn dof(&self) -> usize {
        self.n
    }

    /// Gravity in DH frame 0, m/s².
    pub fn gravity_dh0(&self) -> [f64; 3] {
        self.gravity
    }

    /// The prepared D-H rows.
    pub fn joints(&self) -> &[JointGeom] {
        &self.joints[..self.n]
    }

    /// The nominal link parameters Δ₀.
    pub fn links(&self) -> &[LinkParams<f64>] {
        &self.links[..self.n]
    }

    /// Replaces the nominal parameters of link `i` (e.g. to evaluate a sample Δ ∈ \[Δ\]).
    pub fn set_link_params(&mut self, i: usize, p: LinkParams<f64>) {
        let c = p.com;
        let m = p.mass;
        self.first_moment[i] = [m * c[0], m * c[1], m * c[2]];
        let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        let mut io = p.inertia;
        for r in 0..3 {
            for k in 0..3 {
                io[r][k] += m * (if r == k { cc } else { 0.0 } - c[r] * c[k]);
            }
        }
        self.inertia_origin[i] = io;
        self.links[i] = p;
        if let Some(b) = &self.bounds {
            self.plans[i] = enclosure::Plan::new(&b[i], &p);
        }
    }

    /// What of link `i`'s bounds the tight enclosure ranges.
    pub(crate) fn plan(&self, i: usize) -> &enclosure::Plan {
        &self.plans[i]
    }

    /// The interval parameters \[Δ\], when the model carries bounds.
    pub fn bounds(&self) -> Option<&[LinkParams<Interval>]> {
        self.bounds.as_ref().map(|b| &b[..self.n])
    }

    /// Replaces \[Δ\] (`None` removes it).
    pub fn set_bounds(&mut self, bounds: Option<&[LinkParams<Interval>]>) {
        self.bounds = bounds.map(|b| {
            assert_eq!(b.len(), self.n);
            let mut a = [LinkParams::<Interval>::zero(); MAX_DOF];
            a[..self.n].copy_from_slice(b);
            a
        });
        self.uncertain = [false; MAX_DOF];
        if let Some(b) = &self.bounds {
            for i in 0..self.n {
                self.bounds_mr[i] = interval::to_midrad(&b[i]);
                self.uncertain[i] = enclosure::is_uncertain(&b[i]);
                self.plans[i] = enclosure::Plan::new(&b[i], &self.links[i]);
            }
        }
    }

    /// Whether link `i` has a non-degenerate bound (false without bounds).
    pub fn uncertain(&self, i: usize) -> bool {
        self.uncertain[i]
    }

    /// Whether any link has a non-degenerate bound.
    pub fn any_uncertain(&self) -> bool {
        self.uncertain[..self.n].iter().any(|&u| u)
    }

    /// 1/K_i (0 for a rigid joint), rad/(N·m) or m/N.
    pub fn compliance(&self) -> &[f64] {
        &self.compliance[..self.n]
    }
}
