//! The arm's model and where it comes from: module catalogs and assemblies ([`catalog`]), the
//! synthesis of the model from the module chain ([`synthesis`]), kinematics ([`kinematics`]) and
//! URDF export ([`urdf`]). Uses only [`crate::interval`] and `modrob-protocol`'s module data; the
//! dynamics, the controllers and the coordinator build on it, never the other way round.
//!
//! The kinematic and dynamic model of an assembled arm, as synthesized from module data
//! (thesis §2.3.3 and §2.4.2: the tables **DH** and **DynPar**), plus the interval bounds \[Δ\] of
//! §3.4.3.
//!
//! Frames: the *world* frame is the input frame of the first module of the assembly (the mounting
//! face); `base` is DH frame 0 in world coordinates; DH frame i is fixed to arm-link i (moved by
//! joint i), its z axis along the axis of joint i+1; `tool` is the output frame of the last module
//! in DH frame N coordinates.

pub mod catalog;
pub mod kinematics;
pub mod synthesis;
pub mod urdf;

use crate::interval::Interval;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use protocol::{Drive, Elasticity, JointLimits, JointType};

/// Largest number of joints an arm may have; fixed-capacity buffers on the control path use it.
pub const MAX_DOF: usize = 16;

/// Extended D-H parameters of one arm-link (§2.3.1, Fig. 2.2b).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ExtDh {
    /// Common-normal length a_i, m.
    pub a: f64,
    /// Twist α_i, rad.
    pub alpha: f64,
    /// Angular offset γ_i between consecutive x axes at q = 0 (eq. 2.5), rad.
    pub gamma: f64,
    /// z coordinate of PJ_{i−1} measured from o_i', m.
    pub p: f64,
    /// z coordinate of PJ_i measured from o_i, m.
    pub n: f64,
}

/// Standard D-H row of joint i (eq. 2.3), relating DH frame i−1 to DH frame i.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct DhJoint {
    pub joint_type: JointType,
    /// a_i, m.
    pub a: f64,
    /// α_i, rad.
    pub alpha: f64,
    /// d_i at q_i = 0, m (eq. 2.4).
    pub d: f64,
    /// θ_i at q_i = 0, rad (θ_i − q_i for revolute joints, eq. 2.5).
    pub theta: f64,
}

impl DhJoint {
    /// `(d_i, θ_i)` at joint position `q`: eqs. 2.4–2.5.
    #[inline]
    pub fn d_theta(&self, q: f64) -> (f64, f64) {
        match self.joint_type {
            JointType::Revolute => (self.d, self.theta + q),
            JointType::Prismatic => (self.d + q, self.theta),
        }
    }

    /// Pose of DH frame i in DH frame i−1 at joint position `q`, `A_i^{i−1}` of eq. 2.3:
    /// `T_z(d) R_z(θ) T_x(a) R_x(α)`.
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        let (d, theta) = self.d_theta(q);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha);
        let (s, c) = theta.sin_cos();
        Isometry3::from_parts(Translation3::new(self.a * c, self.a * s, d), rot)
    }
}

/// Dynamic parameters of arm-link i (a row of **DynPar**): eqs. 2.21–2.26 plus the drive data of
/// joint i (Tab. 2.2, third row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkDynamics {
    /// m_i, kg.
    pub mass: f64,
    /// Centre of mass r_{D_i,C_i} in DH frame i, m (eq. 2.22).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in DH frame i axes, kg·m² (eq. 2.24).
    pub inertia: Matrix3<f64>,
    /// Drive data of joint i: gear ratio, torque constant, rotor inertia, friction.
    pub drive: Drive<f64>,
    /// Elasticity of joint i (`None` = rigid).
    pub elastic: Option<Elasticity<f64>>,
    /// Limits of joint i.
    pub limits: JointLimits<f64>,
}

/// Interval bounds of the parameters of arm-link i, the link's share of \[Δ\] (§3.2, §3.4.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkBounds {
    /// \[m_i\], kg.
    pub mass: Interval,
    /// \[r_{D_i,C_i}\] in DH frame i, m.
    pub com: [Interval; 3],
    /// \[I_i\] about the centre of mass, DH frame i axes, row-major, kg·m².
    pub inertia: [[Interval; 3]; 3],
    /// \[β_v\], N·m·s/rad.
    pub viscous: Interval,
    /// \[β_c\], N·m.
    pub coulomb: Interval,
    /// \[I_m\], kg·m².
    pub rotor_inertia: Interval,
}

/// The synthesized model of an assembled arm.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// Standard D-H table, one row per joint.
    pub joints: Vec<DhJoint>,
    /// Extended D-H parameters, one row per joint (the source of `joints`).
    pub ext_dh: Vec<ExtDh>,
    /// DH frame 0 in the world frame.
    pub base: Isometry3<f64>,
    /// Tool frame (output frame of the last module) in DH frame N.
    pub tool: Isometry3<f64>,
    /// Dynamic parameters, one per arm-link.
    pub links: Vec<LinkDynamics>,
    /// Interval bounds of the link parameters, when any module carries bounds.
    pub bounds: Option<Vec<LinkBounds>>,
}

impl Model {
    /// Number of joints N.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }
}

/// One module of an assembly as the synthesis sees it: its data (host precision) and which output
/// connector its successor hangs on (0 for single-connector modules).
#[derive(Clone, Debug, PartialEq)]
pub struct ModuleInstance {
    pub data: protocol::ModuleData<f64>,
    /// Output connector index, `0 ..data.connector_count()`.
    pub connector: usize,
}
