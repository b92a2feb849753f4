//! The physics plant: the "real arm" of the emulator, built **directly from the module records**.
//!
//! # What it is
//! [`Plant::from_modules`] walks the units of every module from the base to the tip, composing the
//! transforms of Tab. 2.1 exactly as the module-data rustdoc defines them (proximal `A^pl`, joint
//! `R_z(δ^J)·J(q)`, distal `A^dl`, link `A^l`, alternative output connectors) and places every part
//! (proximal/distal part of a joint unit, link unit, payload) as its own rigid body with its own
//! inertia (Tab. 2.2). Parts rigidly connected between two joints ride on the same moving body; their
//! spatial inertias are summed once at construction. Parts before the first joint are ground.
//!
//! It never builds a D-H table: it is an independent computation that must disagree with the host's
//! model whenever the host's synthesis is wrong. This crate does not depend on the host crate.
//!
//! # Dynamics
//! * Forward dynamics: Featherstone's articulated-body algorithm (RBDA Table 7.1) in spatial
//!   algebra ([`spatial`]), revolute and prismatic joints, rotor inertia `σ_r² I_m` of rigid joints
//!   as armature added to `d_i = S_iᵀ I_i^A S_i` (App. A.1 of the thesis).
//! * Inverse dynamics: recursive Newton-Euler in the same spatial algebra ([`Plant::inverse_dynamics`]),
//!   used by the tests to check the ABA.
//! * Friction (link side, per joint, from [`Drive`]): `β_v q̇ + β_c tanh(q̇/ε)` — the thesis's
//!   `β_v q̇ + β_c sign(q̇)` with the sign smoothed over a band `ε` (rad/s or m/s,
//!   [`PlantOptions::friction_epsilon`]). This is **not** a stiction model: below `ε` the Coulomb term
//!   acts as a steep viscous damper `β_c/ε`, so a joint held by a torque smaller than `β_c` creeps at
//!   a speed ≲ ε instead of sticking. The explicit velocity update is stable only while
//!   `dt · β_c/ε < 2 m_eff` for the joint's smallest effective inertia `m_eff` (at least its
//!   armature `σ_r² I_m`): with the default `ε = 1e-3` rad/s at 10 kHz that is
//!   `β_c / m_eff < 20 s⁻²`, which LWA-4P-like drives (`β_c ≈ 1 N·m`, `σ_r² I_m ≈ 0.1–0.3 kg·m²`)
//!   meet. Raise ε for light, high-friction joints.
//! * Elastic joints (§4.2, eq. 4.1, Spong's assumptions): a joint unit whose record carries
//!   [`protocol::Elasticity`] gets motor-side states `θ, θ̇`. Its link side sees
//!   `τ_e − D q̇` with `τ_e = K (θ − q)` and no armature; its motor side obeys
//!   `J θ̈ = u − f(θ̇) − τ_e` with `J = σ_r² I_m` and the drive's friction acting on `θ̇` (eq. 4.1b).
//!   Rigid joints keep `θ = q`.
//!
//! # Integration
//! [`Plant::step`] is semi-implicit Euler: `q̇ ← q̇ + dt q̈(q, q̇, τ)`, then `q ← q + dt q̇` (the same
//! for `θ, θ̇`). One ABA per step, first order; its energy error fluctuates instead of growing
//! steadily: for the free-swinging 6-axis arm of [`arms::lwa4p_like`] at 10 kHz, max |ΔE| / E_kin(0)
//! = 2.9e-3 over 3 s and 5.3e-3 over 10 s, halving with dt (test
//! `energy_is_conserved_without_friction_and_torque`). Use `dt ≤ 1e-4` s (≥ 10 kHz).
//! No heap allocation happens in `step`: every buffer is preallocated in the [`Plant`]; one step of
//! the 6-axis arm costs ≈ 0.8 µs on one core (`examples/plant_rtf.rs`: real-time factor ≈ 120×).
//!
//! Joint limits are not enforced (a real arm would hit its hard stops; the firmware is what must
//! keep it away from them).

pub mod arms;
pub mod spatial;

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3};
use protocol::{Drive, JointType, LinkKinematics, ModuleData, PartKinematics, RigidBody, Unit};
use spatial::{inertia_mul, rigid_inertia, Force, Motion, Xform};
use std::sync::Arc;

/// Which part of which unit of which module a rigid body comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PartId {
    /// Module index in the chain, from the base.
    pub module: usize,
    /// Unit index inside the module.
    pub unit: usize,
    pub kind: PartKind,
}

/// Kind of a module part (Tab. 2.2 rows), plus the payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PartKind {
    /// Proximal part of a joint unit (data in the unit's input frame).
    Proximal,
    /// Distal part of a joint unit (data in the unit's output frame).
    Distal,
    /// Body of a link unit (data in the unit's input frame).
    Link,
}

/// Maps a part's recorded mass properties to the "true" ones of the plant.
pub type BodyTruth = Arc<dyn Fn(PartId, &RigidBody<f64>) -> RigidBody<f64> + Send + Sync>;
/// Maps joint `k`'s (0-based, from the base) recorded drive data to the true ones.
pub type DriveTruth = Arc<dyn Fn(usize, &Drive<f64>) -> Drive<f64> + Send + Sync>;

/// Options of [`Plant::from_modules`].
#[derive(Clone)]
pub struct PlantOptions {
    /// Gravity in the world frame (= input frame of the first module), m/s². Default `(0, 0, −9.81)`.
    pub gravity: Vector3<f64>,
    /// Payload rigidly fixed to the final output frame; mass properties in that frame, inertia
    /// about its origin (the [`RigidBody`] convention).
    pub payload: Option<RigidBody<f64>>,
    /// Parameter errors: the plant's true mass properties of every part, given the recorded ones.
    /// `None` = the records are the truth. See [`PlantOptions::with_mass_scales`].
    pub body_truth: Option<BodyTruth>,
    /// Parameter errors of the drives (friction, rotor inertia, gear ratio). `None` = records.
    pub drive_truth: Option<DriveTruth>,
    /// Smoothing band ε of the Coulomb friction `β_c tanh(q̇/ε)`, rad/s (m/s). Default `1e-3`.
    pub friction_epsilon: f64,
    /// `false` switches all joint friction (and elastic link damping) off. Default `true`.
    pub friction: bool,
    /// Bounded input disturbance (thesis §3.6): every joint's torque gets d_k, uniform in
    /// [−bound, bound] N·m (N), drawn anew every [`DISTURBANCE_PERIOD`] of plant time from the
    /// seeded generator: `(bound, seed)`. `None` (default) = no disturbance.
    pub disturbance: Option<(f64, u64)>,
}

/// How long one draw of [`PlantOptions::disturbance`] acts, s.
pub const DISTURBANCE_PERIOD: f64 = 1e-3;

impl Default for PlantOptions {
    fn default() -> Self {
        PlantOptions {
            gravity: Vector3::new(0.0, 0.0, -9.81),
            payload: None,
            body_truth: None,
            drive_truth: None,
            friction_epsilon: 1e-3,
            friction: true,
            disturbance: None,
        }
    }
}

impl std::fmt::Debug for PlantOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantOptions")
            .field("gravity", &self.gravity)
            .field("payload", &self.payload)
            .field("body_truth", &self.body_truth.as_ref().map(|_| "fn"))
            .field("drive_truth", &self.drive_truth.as_ref().map(|_| "fn"))
            .field("friction_epsilon", &self.friction_epsilon)
            .field("friction", &self.friction)
            .field("disturbance", &self.disturbance)
            .finish()
    }
}

impl PlantOptions {
    /// Parameter errors as one mass scale factor per part, in the order of [`part_ids`]
    /// for the same modules (parts past the end of `scales` keep their recorded data).
    ///
    /// A scale `s` multiplies mass and inertia about the frame origin and keeps the centre of mass:
    /// the part is made of a denser or lighter material, which keeps the body physically valid.
    pub fn with_mass_scales(mut self, modules: &[(ModuleData<f64>, usize)], scales: &[f64]) -> Self {
        let ids = part_ids(modules);
        let table: Vec<(PartId, f64)> = ids.into_iter().zip(scales.iter().copied()).collect();
        self.body_truth = Some(Arc::new(move |id, b| match table.iter().find(|(i, _)| *i == id) {
            Some((_, s)) => scale_body(b, *s),
            None => *b,
        }));
        self
    }
}

/// A body made of the same shape with `s` times the density.
pub fn scale_body(b: &RigidBody<f64>, s: f64) -> RigidBody<f64> {
    RigidBody { mass: b.mass * s, com: b.com, inertia: b.inertia.map(&|v| v * s) }
}

/// Why a plant could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("the module chain has no joint unit: nothing moves")]
    NoJoints,
    #[error("module {module}: connector {requested} requested, the module has {available}")]
    MissingConnector { module: usize, requested: usize, available: usize },
    #[error("module {module}: alternative output connectors need a link unit as last unit")]
    AltOutputNeedsLinkUnit { module: usize },
    /// A mass property or drive datum that no physical part has (for the payload, `module` is the
    /// number of modules).
    #[error("module {module} unit {unit}: {what}")]
    InvalidParameter { module: usize, unit: usize, what: &'static str },
}

/// One joint of the plant (and the moving body behind it).
#[derive(Clone, Debug)]
struct Joint {
    kind: JointType,
    /// Parent body index, `None` = ground (world frame).
    parent: Option<usize>,
    /// Pose of the joint's pre-motion frame (joint axis = z) in the parent body frame.
    tree_pose: Isometry3<f64>,
    /// `^pre X_parent`.
    tree: Xform,
    /// Spatial inertia of all parts of the body, about the body frame origin (body frame = joint
    /// frame after the motion `J(q)`).
    inertia: Matrix6<f64>,
    mass: f64,
    /// Centre of mass of the body in the body frame, m.
    com: Vector3<f64>,
    /// `σ_r² I_m`, kg·m² (kg).
    armature: f64,
    viscous: f64,
    coulomb: f64,
    /// `Some((K, D))` for an elastic joint.
    elastic: Option<(f64, f64)>,
    id: (usize, usize),
}

/// The emulated arm: a chain of rigid bodies from the module records, its state and scratch space.
#[derive(Clone, Debug)]
pub struct Plant {
    joints: Vec<Joint>,
    /// Pose of the final output frame in the last body's frame.
    tool_pose: Isometry3<f64>,
    gravity: Vector3<f64>,
    friction: bool,
    epsilon: f64,
    /// Link-side state.
    q: Vec<f64>,
    qd: Vec<f64>,
    /// Motor-side state (equal to the link side for rigid joints).
    theta: Vec<f64>,
    theta_d: Vec<f64>,
    time: f64,
    /// The disturbance's bound, generator, current draw and when it was drawn.
    disturbance: Option<Disturbance>,
    ws: Workspace,
}

#[derive(Clone, Debug)]
struct Disturbance {
    bound: f64,
    rng: crate::noise::SplitMix64,
    d: Vec<f64>,
    slot: Option<u64>,
}

/// Preallocated buffers of the recursions.
#[derive(Clone, Debug)]
struct Workspace {
    xup: Vec<Xform>,
    v: Vec<Motion>,
    c: Vec<Motion>,
    a: Vec<Motion>,
    ia: Vec<Matrix6<f64>>,
    pa: Vec<Force>,
    u_col: Vec<[f64; 6]>,
    d: Vec<f64>,
    u: Vec<f64>,
    tau: Vec<f64>,
    qdd: Vec<f64>,
}

impl Workspace {
    fn new(n: usize) -> Self {
        Workspace {
            xup: vec![Xform::identity(); n],
            v: vec![Motion::ZERO; n],
            c: vec![Motion::ZERO; n],
            a: vec![Motion::ZERO; n],
            ia: vec![Matrix6::zeros(); n],
            pa: vec![Force::ZERO; n],
            u_col: vec![[0.0; 6]; n],
            d: vec![0.0; n],
            u: vec![0.0; n],
            tau: vec![0.0; n],
            qdd: vec![0.0; n],
        }
    }
}

// ---- transforms of Tab. 2.1 --------------------------------------------------------------------

fn rz(t: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t))
}
fn rx(t: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t))
}
fn tz(d: f64) -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, d)
}
fn tx(a: f64) -> Isometry3<f64> {
    Isometry3::translation(a, 0.0, 0.0)
}
/// `A^pl = R_z(−δ) T_z(−p) T_x(a) R_x(α) T_z(n)`: input frame → joint frame at PJ.
fn proximal_tf(k: &PartKinematics<f64>) -> Isometry3<f64> {
    rz(-k.delta) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n)
}
/// `A^dl = T_z(−p) T_x(a) R_x(α) T_z(n) R_z(δ)`: joint frame → output frame (eq. 2.6).
fn distal_tf(k: &PartKinematics<f64>) -> Isometry3<f64> {
    tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta)
}
/// `A^l = R_z(−δ_in) T_z(−p) T_x(a) R_x(α) T_z(n) R_z(δ_out)` (eq. 2.18).
fn link_tf(k: &LinkKinematics<f64>) -> Isometry3<f64> {
    rz(-k.delta_in) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta_out)
}
/// Joint motion `J(q)`: `R_z(q)` or `T_z(q)`.
fn joint_tf(kind: JointType, q: f64) -> Isometry3<f64> {
    match kind {
        JointType::Revolute => rz(q),
        JointType::Prismatic => tz(q),
    }
}

/// Spatial inertia, about the body frame origin, of a part whose data frame has pose `pose` in the
/// body frame.
fn placed_inertia(b: &RigidBody<f64>, pose: &Isometry3<f64>) -> Matrix6<f64> {
    let t = b.inertia.matrix();
    let i_o = Matrix3::from_fn(|r, c| t[r][c]);
    let c = Vector3::from(b.com);
    let steiner = |v: &Vector3<f64>| Matrix3::identity() * v.norm_squared() - v * v.transpose();
    let i_c = i_o - steiner(&c) * b.mass;
    let r = pose.rotation.to_rotation_matrix().into_inner();
    let c_b = pose * nalgebra::Point3::from(c);
    let i_ob = r * i_c * r.transpose() + steiner(&c_b.coords) * b.mass;
    rigid_inertia(b.mass, &c_b.coords, &i_ob)
}

fn check_body(b: &RigidBody<f64>, module: usize, unit: usize) -> Result<(), PlantError> {
    let finite = b.mass.is_finite()
        && b.com.iter().all(|v| v.is_finite())
        && [b.inertia.xx, b.inertia.yy, b.inertia.zz, b.inertia.xy, b.inertia.xz, b.inertia.yz]
            .iter()
            .all(|v| v.is_finite());
    if !finite {
        return Err(PlantError::InvalidParameter { module, unit, what: "non-finite mass property" });
    }
    if b.mass < 0.0 {
        return Err(PlantError::InvalidParameter { module, unit, what: "negative mass" });
    }
    Ok(())
}

/// The part ids, in chain order, of the parts [`Plant::from_modules`] builds from `modules`.
pub fn part_ids(modules: &[(ModuleData<f64>, usize)]) -> Vec<PartId> {
    let mut ids = Vec::new();
    for (mi, (m, _)) in modules.iter().enumerate() {
        for (ui, u) in m.units.iter().enumerate() {
            match u {
                Unit::Joint { .. } => {
                    ids.push(PartId { module: mi, unit: ui, kind: PartKind::Proximal });
                    ids.push(PartId { module: mi, unit: ui, kind: PartKind::Distal });
                }
                Unit::Link { .. } => ids.push(PartId { module: mi, unit: ui, kind: PartKind::Link }),
            }
        }
    }
    ids
}

/// The modules as the plant sees them: every part's mass properties replaced by
/// [`PlantOptions::body_truth`] and every drive's data by [`PlantOptions::drive_truth`] (joint
/// index counted from the base over the chain), as [`Plant::from_modules`] applies them; without
/// a truth the records themselves. A [`PlantOptions::payload`] comes last as one more module, on
/// connector 0: a single link unit with identity kinematics whose body is the payload (the body's
/// data frame is then the final output frame, as the payload's is), not touched by the body
/// truth. [`Plant::from_modules`] builds from exactly this chain, so that the mapping cannot
/// drift from the plant. This is what exact records of the emulated arm would say:
/// the reference a host-side check of a model against the plant's truth starts from (e.g. the
/// interval bounds of ch. 3), never an input of the plant's own physics beyond this mapping.
pub fn true_modules(modules: &[(ModuleData<f64>, usize)], options: &PlantOptions) -> Vec<(ModuleData<f64>, usize)> {
    let mut k = 0;
    modules
        .iter()
        .enumerate()
        .map(|(mi, (m, connector))| {
            let mut m = m.clone();
            for (ui, u) in m.units.iter_mut().enumerate() {
                let id = |kind| PartId { module: mi, unit: ui, kind };
                let body = |kind, b: &mut RigidBody<f64>| {
                    if let Some(f) = &options.body_truth {
                        *b = f(id(kind), b);
                    }
                };
                match u {
                    Unit::Joint { unit, .. } => {
                        body(PartKind::Proximal, &mut unit.proximal_body);
                        body(PartKind::Distal, &mut unit.distal_body);
                        if let Some(f) = &options.drive_truth {
                            unit.drive = f(k, &unit.drive);
                        }
                        k += 1;
                    }
                    Unit::Link { unit, .. } => body(PartKind::Link, &mut unit.body),
                }
            }
            (m, *connector)
        })
        .chain(options.payload.map(|p| (payload_module(p), 0)))
        .collect()
}

/// A module made of one link unit with identity kinematics and body `p` (a payload on the
/// output frame of the module before it).
fn payload_module(p: RigidBody<f64>) -> ModuleData<f64> {
    let kinematics = LinkKinematics { a: 0.0, alpha: 0.0, p: 0.0, n: 0.0, delta_in: 0.0, delta_out: 0.0 };
    let mut m = ModuleData { identity: Default::default(), units: Default::default(), alt_outputs: Default::default() };
    // One unit always fits (MAX_UNITS ≥ 1).
    let _ = m.units.push(Unit::Link { unit: protocol::LinkUnit { kinematics, body: p }, bounds: None });
    m
}

impl Plant {
    /// Builds the plant from the modules in chain order, each with the output connector its
    /// successor hangs on (0 for single-connector modules; the last module's connector selects the
    /// final output frame, where a payload sits). The world frame is the first module's input frame.
    pub fn from_modules(modules: &[(ModuleData<f64>, usize)], options: PlantOptions) -> Result<Plant, PlantError> {
        let mut joints: Vec<Joint> = Vec::new();
        // Current frame: pose in the frame of the current body (`None` = ground/world).
        let mut body: Option<usize> = None;
        let mut frame = Isometry3::identity();
        // Parts of each moving body: (pose in body frame, true mass properties).
        let mut parts: Vec<Vec<(Isometry3<f64>, RigidBody<f64>)>> = Vec::new();
        // The truth is applied once, by the mapping host-side checks use as well.
        let truthful = true_modules(modules, &options);
        let modules = &truthful[..];
        let add_part = |parts: &mut Vec<Vec<_>>, body: Option<usize>, pose: Isometry3<f64>, b: RigidBody<f64>| {
            if let Some(k) = body {
                parts[k].push((pose, b));
            }
        };

        for (mi, (m, connector)) in modules.iter().enumerate() {
            let available = m.connector_count();
            if *connector >= available {
                return Err(PlantError::MissingConnector { module: mi, requested: *connector, available });
            }
            let last = m.units.len().saturating_sub(1);
            if !m.alt_outputs.is_empty() && !matches!(m.units.last(), Some(Unit::Link { .. })) {
                return Err(PlantError::AltOutputNeedsLinkUnit { module: mi });
            }
            for (ui, u) in m.units.iter().enumerate() {
                match u {
                    Unit::Joint { unit, elastic, .. } => {
                        let (pb, db) = (unit.proximal_body, unit.distal_body);
                        check_body(&pb, mi, ui)?;
                        check_body(&db, mi, ui)?;
                        add_part(&mut parts, body, frame, pb);
                        let pre = frame * proximal_tf(&unit.proximal) * rz(unit.delta_j);
                        let drive = unit.drive;
                        let armature = drive.gear_ratio * drive.gear_ratio * drive.rotor_inertia;
                        if !(armature.is_finite() && armature >= 0.0 && drive.viscous >= 0.0 && drive.coulomb >= 0.0) {
                            return Err(PlantError::InvalidParameter { module: mi, unit: ui, what: "drive data" });
                        }
                        let elastic = match elastic {
                            Some(e) => {
                                if !(e.stiffness > 0.0 && e.link_damping >= 0.0 && armature > 0.0) {
                                    return Err(PlantError::InvalidParameter {
                                        module: mi,
                                        unit: ui,
                                        what: "elastic joint needs K > 0, D ≥ 0 and rotor inertia > 0",
                                    });
                                }
                                Some((e.stiffness, e.link_damping))
                            }
                            None => None,
                        };
                        joints.push(Joint {
                            kind: unit.joint_type,
                            parent: body,
                            tree_pose: pre,
                            tree: Xform::from_pose(&pre),
                            inertia: Matrix6::zeros(),
                            mass: 0.0,
                            com: Vector3::zeros(),
                            armature,
                            viscous: drive.viscous,
                            coulomb: drive.coulomb,
                            elastic,
                            id: (mi, ui),
                        });
                        parts.push(Vec::new());
                        body = Some(joints.len() - 1);
                        frame = distal_tf(&unit.distal);
                        add_part(&mut parts, body, frame, db);
                    }
                    Unit::Link { unit, .. } => {
                        let b = unit.body;
                        check_body(&b, mi, ui)?;
                        add_part(&mut parts, body, frame, b);
                        let k =
                            if ui == last && *connector > 0 { m.alt_outputs[*connector - 1] } else { unit.kinematics };
                        frame *= link_tf(&k);
                    }
                }
            }
        }
        if joints.is_empty() {
            return Err(PlantError::NoJoints);
        }
        for (j, ps) in joints.iter_mut().zip(&parts) {
            j.inertia = ps.iter().map(|(pose, b)| placed_inertia(b, pose)).fold(Matrix6::zeros(), |s, i| s + i);
            j.mass = j.inertia[(5, 5)];
            // h = m c sits in the upper-right block as (m c)×.
            let h = Vector3::new(j.inertia[(2, 4)], j.inertia[(0, 5)], j.inertia[(1, 3)]);
            j.com = if j.mass > 0.0 { h / j.mass } else { Vector3::zeros() };
        }
        let n = joints.len();
        Ok(Plant {
            joints,
            tool_pose: frame,
            gravity: options.gravity,
            friction: options.friction,
            epsilon: options.friction_epsilon,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            theta: vec![0.0; n],
            theta_d: vec![0.0; n],
            time: 0.0,
            disturbance: options.disturbance.filter(|(b, _)| *b > 0.0).map(|(bound, seed)| Disturbance {
                bound,
                rng: crate::noise::SplitMix64(seed ^ 0xD157_0A8B_5EED_0002),
                d: vec![0.0; n],
                slot: None,
            }),
            ws: Workspace::new(n),
        })
    }

    /// Degrees of freedom (joint units in the chain).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }
    /// `(module, unit)` of joint `k`.
    pub fn joint_unit(&self, k: usize) -> (usize, usize) {
        self.joints[k].id
    }
    /// Whether joint `k` is elastic (has motor-side states).
    pub fn is_elastic(&self, k: usize) -> bool {
        self.joints[k].elastic.is_some()
    }
    /// Link-side positions q, rad (m).
    pub fn q(&self) -> &[f64] {
        &self.q
    }
    /// Link-side velocities q̇.
    pub fn qd(&self) -> &[f64] {
        &self.qd
    }
    /// Motor-side positions θ (link-side units, i.e. after the gear); `= q` for rigid joints.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }
    /// Motor-side velocities θ̇; `= q̇` for rigid joints.
    pub fn theta_d(&self) -> &[f64] {
        &self.theta_d
    }
    /// Simulated time since construction or the last [`Plant::set_state`], s.
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Sets the link-side state; the motor side of elastic joints is put deflection-free
    /// (`θ = q`, `θ̇ = q̇`). Resets the time.
    ///
    /// # Panics
    /// If a slice length differs from [`Plant::dof`] (also for [`Plant::set_motor_state`]).
    pub fn set_state(&mut self, q: &[f64], qd: &[f64]) {
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        self.theta.copy_from_slice(q);
        self.theta_d.copy_from_slice(qd);
        self.time = 0.0;
    }
    /// Sets the motor-side state of the elastic joints (ignored for rigid ones).
    pub fn set_motor_state(&mut self, theta: &[f64], theta_d: &[f64]) {
        for k in 0..self.dof() {
            if self.joints[k].elastic.is_some() {
                self.theta[k] = theta[k];
                self.theta_d[k] = theta_d[k];
            }
        }
    }

    /// Joint friction of joint `k` at speed `v`: `β_v v + β_c tanh(v/ε)` (0 with friction off).
    pub fn friction_torque(&self, k: usize, v: f64) -> f64 {
        if !self.friction {
            return 0.0;
        }
        let j = &self.joints[k];
        j.viscous * v + j.coulomb * (v / self.epsilon).tanh()
    }

    /// Advances the state by `dt` seconds under the drive torques `tau` (semi-implicit Euler).
    ///
    /// `tau[k]` is the torque (force) the drive of joint `k` produces, in link-side units (the
    /// motor torque times the gear ratio): for a rigid joint it acts on the link and friction is
    /// subtracted; for an elastic joint it is `u` of eq. 4.1b and acts on the rotor.
    ///
    /// # Panics
    /// If `tau.len() != self.dof()`.
    pub fn step(&mut self, tau: &[f64], dt: f64) {
        let n = self.dof();
        assert_eq!(tau.len(), n, "one torque per joint");
        let mut ws_tau = std::mem::take(&mut self.ws.tau);
        if let Some(dist) = &mut self.disturbance {
            let slot = (self.time / DISTURBANCE_PERIOD + 1e-9).floor() as u64;
            if dist.slot != Some(slot) {
                dist.slot = Some(slot);
                for d in dist.d.iter_mut() {
                    *d = dist.rng.range(-dist.bound, dist.bound);
                }
            }
        }
        for k in 0..n {
            let tau_k = tau[k] + self.disturbance.as_ref().map_or(0.0, |d| d.d[k]);
            ws_tau[k] = match self.joints[k].elastic {
                None => tau_k - self.friction_torque(k, self.qd[k]),
                Some((stiff, damp)) => {
                    let tau_e = stiff * (self.theta[k] - self.q[k]);
                    let d = if self.friction { damp } else { 0.0 };
                    // Motor side, eq. 4.1b: J θ̈ = u − f(θ̇) − τ_e.
                    let thdd = (tau_k - self.friction_torque(k, self.theta_d[k]) - tau_e) / self.joints[k].armature;
                    self.theta_d[k] += dt * thdd;
                    self.theta[k] += dt * self.theta_d[k];
                    tau_e - d * self.qd[k]
                }
            };
        }
        let mut qdd = std::mem::take(&mut self.ws.qdd);
        aba(&self.joints, &self.gravity, &self.q, &self.qd, &ws_tau, &mut qdd, &mut self.ws);
        for (k, qdd_k) in qdd.iter().enumerate() {
            self.qd[k] += dt * qdd_k;
            self.q[k] += dt * self.qd[k];
            if self.joints[k].elastic.is_none() {
                self.theta[k] = self.q[k];
                self.theta_d[k] = self.qd[k];
            }
        }
        self.ws.tau = ws_tau;
        self.ws.qdd = qdd;
        self.time += dt;
    }

    /// Link-side forward dynamics `q̈ = M⁻¹(τ − C q̇ − g)` by the ABA, without friction, at any
    /// state (rotor inertia of rigid joints included as armature). `tau` are link-side joint
    /// torques (for elastic joints: the torque transmitted to the link).
    pub fn forward_dynamics(&mut self, q: &[f64], qd: &[f64], tau: &[f64], qdd: &mut [f64]) {
        aba(&self.joints, &self.gravity, q, qd, tau, qdd, &mut self.ws);
    }

    /// Inverse dynamics by the recursive Newton-Euler algorithm (RBDA Table 5.1) in spatial form:
    /// `τ = M(q) q̈ + C q̇ + g(q)`, rotor armature of rigid joints included, friction excluded.
    pub fn inverse_dynamics(&self, q: &[f64], qd: &[f64], qdd: &[f64]) -> Vec<f64> {
        let n = self.dof();
        let mut xup = vec![Xform::identity(); n];
        let mut v = vec![Motion::ZERO; n];
        let mut a = vec![Motion::ZERO; n];
        let mut f = vec![Force::ZERO; n];
        let a0 = Motion::new(Vector3::zeros(), -self.gravity);
        for i in 0..n {
            let j = &self.joints[i];
            let (xj, s) = joint_xform(j.kind, q[i]);
            xup[i] = xj.compose(&j.tree);
            let vj = scaled_axis(s, qd[i]);
            let (vp, ap) = match j.parent {
                Some(p) => (v[p], a[p]),
                None => (Motion::ZERO, a0),
            };
            v[i] = xup[i].apply_motion(&vp).add(&vj);
            a[i] = xup[i].apply_motion(&ap).add(&scaled_axis(s, qdd[i])).add(&v[i].cross_motion(&vj));
            let iv = inertia_mul(&j.inertia, &v[i]);
            f[i] = inertia_mul(&j.inertia, &a[i]).add(&v[i].cross_force(&iv));
        }
        let mut tau = vec![0.0; n];
        for i in (0..n).rev() {
            let j = &self.joints[i];
            let (_, s) = joint_xform(j.kind, q[i]);
            tau[i] = force_component(&f[i], s) + if j.elastic.is_none() { j.armature * qdd[i] } else { 0.0 };
            if let Some(p) = j.parent {
                let fp = xup[i].inv_apply_force(&f[i]);
                f[p] = f[p].add(&fp);
            }
        }
        tau
    }

    /// World poses of the body frames at `q` (body `k` = frame right after joint `k`'s motion).
    pub fn body_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut poses: Vec<Isometry3<f64>> = Vec::with_capacity(self.dof());
        for (k, j) in self.joints.iter().enumerate() {
            let parent = j.parent.map(|p| poses[p]).unwrap_or_else(Isometry3::identity);
            poses.push(parent * j.tree_pose * joint_tf(j.kind, q[k]));
        }
        poses
    }

    /// World pose of the final output frame (where a payload or tool sits) at `q`.
    pub fn output_pose(&self, q: &[f64]) -> Isometry3<f64> {
        self.body_poses(q).last().copied().unwrap_or_else(Isometry3::identity) * self.tool_pose
    }

    /// World position of joint `k`'s axis point and its direction at `q`.
    pub fn joint_axis(&self, q: &[f64], k: usize) -> (Vector3<f64>, Vector3<f64>) {
        let poses = self.body_poses(q);
        let j = &self.joints[k];
        let pre = j.parent.map(|p| poses[p]).unwrap_or_else(Isometry3::identity) * j.tree_pose;
        (pre.translation.vector, pre * Vector3::z())
    }

    /// Total mechanical energy of the current state, J: kinetic energy of the bodies and rotors,
    /// gravitational potential (zero at the world origin) and elastic energy `½ K (θ − q)²`.
    pub fn energy(&self) -> f64 {
        let n = self.dof();
        let poses = self.body_poses(&self.q);
        let mut v = vec![Motion::ZERO; n];
        let mut e = 0.0;
        for i in 0..n {
            let j = &self.joints[i];
            let (xj, s) = joint_xform(j.kind, self.q[i]);
            let x = xj.compose(&j.tree);
            let vp = j.parent.map(|p| v[p]).unwrap_or(Motion::ZERO);
            v[i] = x.apply_motion(&vp).add(&scaled_axis(s, self.qd[i]));
            e += 0.5 * v[i].dot(&inertia_mul(&j.inertia, &v[i]));
            let c_world = poses[i] * nalgebra::Point3::from(j.com);
            e -= j.mass * self.gravity.dot(&c_world.coords);
            match j.elastic {
                None => e += 0.5 * j.armature * self.qd[i] * self.qd[i],
                Some((stiff, _)) => {
                    e += 0.5 * j.armature * self.theta_d[i] * self.theta_d[i];
                    e += 0.5 * stiff * (self.theta[i] - self.q[i]).powi(2);
                }
            }
        }
        e
    }

    /// Total moving mass (all bodies behind the first joint, payload included), kg.
    pub fn moving_mass(&self) -> f64 {
        self.joints.iter().map(|j| j.mass).sum()
    }
}

/// `X_J(q) · X_tree` without a general 3×3 product: a rotation about z only mixes the first two
/// rows of `E`; a translation along z moves the origin along the pre-joint frame's z axis.
#[inline]
fn joint_after_tree(kind: JointType, q: f64, tree: &Xform) -> Xform {
    match kind {
        JointType::Revolute => {
            let (s, c) = q.sin_cos();
            let e = &tree.e;
            let mut out = *e;
            for col in 0..3 {
                out[(0, col)] = c * e[(0, col)] + s * e[(1, col)];
                out[(1, col)] = c * e[(1, col)] - s * e[(0, col)];
            }
            Xform { e: out, r: tree.r }
        }
        JointType::Prismatic => {
            let e = &tree.e;
            Xform { e: *e, r: tree.r + Vector3::new(e[(2, 0)], e[(2, 1)], e[(2, 2)]) * q }
        }
    }
}

/// Joint transform `X_J(q)` and the index of the motion-subspace axis in a motion vector
/// (2 = angular z for revolute, 5 = linear z for prismatic).
#[inline]
fn joint_xform(kind: JointType, q: f64) -> (Xform, usize) {
    match kind {
        JointType::Revolute => (Xform::rot_z(q), 2),
        JointType::Prismatic => (Xform::trans_z(q), 5),
    }
}

#[inline]
fn scaled_axis(s: usize, v: f64) -> Motion {
    let mut m = Motion::ZERO;
    if s < 3 {
        m.ang[s] = v;
    } else {
        m.lin[s - 3] = v;
    }
    m
}

#[inline]
fn force_component(f: &Force, s: usize) -> f64 {
    if s < 3 {
        f.ang[s]
    } else {
        f.lin[s - 3]
    }
}

/// Articulated-body algorithm (RBDA Table 7.1) with gravity as a fictitious base acceleration
/// `a_0 = −g` and rotor armature added to `D_i`. Writes `q̈` into `qdd`; allocation-free.
fn aba(
    joints: &[Joint],
    gravity: &Vector3<f64>,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
    qdd: &mut [f64],
    ws: &mut Workspace,
) {
    let n = joints.len();
    // Pass 1: velocities, velocity-product accelerations, rigid-body bias forces.
    for i in 0..n {
        let j = &joints[i];
        let s = if j.kind == JointType::Revolute { 2 } else { 5 };
        ws.xup[i] = joint_after_tree(j.kind, q[i], &j.tree);
        let vj = scaled_axis(s, qd[i]);
        ws.v[i] = match j.parent {
            Some(p) => ws.xup[i].apply_motion(&ws.v[p]).add(&vj),
            None => vj,
        };
        ws.c[i] = ws.v[i].cross_motion(&vj);
        ws.ia[i] = j.inertia;
        let iv = inertia_mul(&j.inertia, &ws.v[i]);
        ws.pa[i] = ws.v[i].cross_force(&iv);
    }
    // Pass 2: articulated inertias and bias forces, tip to base.
    for i in (0..n).rev() {
        let j = &joints[i];
        let s = if j.kind == JointType::Revolute { 2 } else { 5 };
        let ia = &ws.ia[i];
        let mut u_col = [0.0; 6];
        for r in 0..6 {
            u_col[r] = ia[(r, s)];
        }
        let armature = if j.elastic.is_none() { j.armature } else { 0.0 };
        let d = u_col[s] + armature;
        let pa_s = if s < 3 { ws.pa[i].ang[s] } else { ws.pa[i].lin[s - 3] };
        let u = tau[i] - pa_s;
        ws.u_col[i] = u_col;
        ws.d[i] = d;
        ws.u[i] = u;
        if let Some(p) = j.parent {
            // I^a = I^A − U Uᵀ / D, p^a = p^A + I^a c + U u / D.
            let inv_d = 1.0 / d;
            let mut ia_art = *ia;
            for col in 0..6 {
                let k = u_col[col] * inv_d;
                for row in 0..6 {
                    ia_art[(row, col)] -= u_col[row] * k;
                }
            }
            let uc = nalgebra::Vector6::from(u_col);
            let c = &ws.c[i];
            let bias = Force::from_vector(&(ia_art * c.to_vector() + uc * (u * inv_d)));
            let pa = ws.pa[i].add(&bias);
            let ip = ws.xup[i].inertia_to_parent(&ia_art);
            ws.ia[p] += ip;
            let fp = ws.xup[i].inv_apply_force(&pa);
            ws.pa[p] = ws.pa[p].add(&fp);
        }
    }
    // Pass 3: accelerations, base to tip.
    let a0 = Motion::new(Vector3::zeros(), -gravity);
    for i in 0..n {
        let j = &joints[i];
        let s = if j.kind == JointType::Revolute { 2 } else { 5 };
        let ap = match j.parent {
            Some(p) => ws.a[p],
            None => a0,
        };
        let a = ws.xup[i].apply_motion(&ap).add(&ws.c[i]);
        let ua: f64 = ws.u_col[i].iter().zip(a.to_vector().iter()).map(|(x, y)| x * y).sum();
        qdd[i] = (ws.u[i] - ua) / ws.d[i];
        let mut a = a;
        if s < 3 {
            a.ang[s] += qdd[i];
        } else {
            a.lin[s - 3] += qdd[i];
        }
        ws.a[i] = a;
    }
}

#[cfg(test)]
mod tests;
