//! Module data: what every module stores about itself (thesis Tab. 2.1, Tab. 2.2, Tab. 3.1, plus the
//! joint stiffness of ch. 4, joint limits, the joint's stop reaction — brake or servo hold — and
//! identity).
//!
//! # Conventions (these make the plain sums of eqs. 2.17 and 2.21 valid)
//! * Every number is SI: metres, radians, kilograms, kg·m², N·m (N for prismatic joints), amperes.
//! * A module is an ordered list of [`Unit`]s from its input connector to its output connector. A
//!   *complex* module with several axes (the two-axis Powerball-style modules of §2.6.2) is several
//!   consecutive [`JointUnit`]s; the output frame of one unit is the input frame of the next.
//! * Connector frames (§2.3.2): `x_out` of a module coincides with `x_in` of its successor; `z_in`
//!   points into the input connector and `z_out` out of the output connector, so that the two frames
//!   are identical when the modules are connected.
//! * Rigid-body data ([`RigidBody`]) of a proximal part and of a link unit are expressed in the
//!   unit's **input** frame, those of a distal part in its **output** frame (Tab. 2.2). The centre of
//!   mass is a position in that frame; the inertia tensor is taken **about the origin of that frame**
//!   (not about the centre of mass) and expressed in its axes.
//! * Inertia tensors are stored as tensor entries: the off-diagonal entries are the *negated*
//!   products of inertia, `xy = −I_xy`, `xz = −I_xz`, `yz = −I_yz` (§3.2).
//! * The Tab. 3.1 bounds of a rigid part ([`RigidBodyBounds`]) are in the same frame as its
//!   [`RigidBody`], but their inertia bounds are taken **about the centre of mass** (axes of that
//!   frame), not about the origin (record version 3 on, see [`crate::record`]).
//! * The scalar type `S` is `f32` in flash and on the wire ([`ModuleRecord`]) and `f64` on the host.

use serde::{Deserialize, Serialize};

/// Maximum number of units (joint units plus link units) in one module.
pub const MAX_UNITS: usize = 4;
/// Maximum number of output connectors of a module (Tab. 4.1 has four: A–D).
pub const MAX_CONNECTORS: usize = 4;
/// Maximum length of a module type name, bytes of UTF-8.
pub const MAX_NAME_LEN: usize = 24;

/// Joint type of a joint unit (Tab. 2.1, "Joint type").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum JointType {
    /// Rotation about the joint axis; q in rad.
    #[default]
    Revolute,
    /// Translation along the joint axis; q in m.
    Prismatic,
}

/// Kinematic parameters of the proximal or the distal part of a joint unit (Tab. 2.1, rows
/// "Proximal"/"Distal", §2.3.2).
///
/// Proximal part: input frame → joint frame at `PJ` (z along the joint axis),
/// `A^pl = R_z(−δ) T_z(−p) T_x(a) R_x(α) T_z(n)`.
/// Distal part: joint frame at `PJ` → output frame,
/// `A^dl = T_z(−p) T_x(a) R_x(α) T_z(n) R_z(δ)` (eq. 2.6).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PartKinematics<S> {
    /// Length of the common normal between the two z axes, m.
    pub a: S,
    /// Angle between the two z axes about the common normal, rad.
    pub alpha: S,
    /// z coordinate of the first point (o_in, or PJ for the distal part) from the first auxiliary
    /// frame, m.
    pub p: S,
    /// z coordinate of the second point (PJ, or o_out for the distal part) from the second auxiliary
    /// frame, m.
    pub n: S,
    /// δ^pl (angle from x_in to x'_pl) or δ^dl (angle from x''_dl to x_out), rad.
    pub delta: S,
}

/// Kinematic parameters of a link unit for one input→output connector pair (Tab. 2.1, row "Link
/// Module"): `A^l = R_z(−δ^in) T_z(−p) T_x(a) R_x(α) T_z(n) R_z(δ^out)` (eq. 2.18).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkKinematics<S> {
    /// Length of the common normal between z_in and z_out, m.
    pub a: S,
    /// Angle between z_in and z_out about the common normal, rad.
    pub alpha: S,
    /// z coordinate of o_in from o'_l, m.
    pub p: S,
    /// z coordinate of o_out from o''_l, m.
    pub n: S,
    /// Angle from x_in to x'_l, rad.
    pub delta_in: S,
    /// Angle from x''_l to x_out, rad.
    pub delta_out: S,
}

/// Symmetric inertia tensor stored by its six tensor entries, kg·m². Off-diagonal entries are the
/// negated products of inertia (`xy = −I_xy`), see the module conventions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Inertia<S> {
    pub xx: S,
    pub yy: S,
    pub zz: S,
    /// Tensor entry (0,1) = (1,0) = −I_xy.
    pub xy: S,
    /// Tensor entry (0,2) = (2,0) = −I_xz.
    pub xz: S,
    /// Tensor entry (1,2) = (2,1) = −I_yz.
    pub yz: S,
}

/// Mass properties of one rigid part (Tab. 2.2): mass, centre of mass and inertia tensor about the
/// origin of the frame they are expressed in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigidBody<S> {
    /// Mass, kg.
    pub mass: S,
    /// Centre of mass, m.
    pub com: [S; 3],
    /// Inertia tensor about the frame origin, kg·m².
    pub inertia: Inertia<S>,
}

/// Drive data of a joint (Tab. 2.2, row "Joint"): friction model `f(q̇) = β_v q̇ + β_c sign(q̇)` on the
/// link side, torque constant, rotor inertia and gear ratio. The rotor contributes `σ_r² I_m q̈`
/// (App. A.1) and, for elastic joints, `J = σ_r² I_m` (eq. 4.1b).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Drive<S> {
    /// Gear ratio σ_r (motor turns per joint turn), dimensionless, > 0.
    pub gear_ratio: S,
    /// Motor torque constant σ_m (Tab. 2.2; e.g. 0.0429 N·m/A in Tab. 3.4): motor torque per
    /// ampere, motor side, N·m/A. The joint torque per ampere is σ_r σ_m (N/A for prismatic).
    /// > 0.
    pub torque_constant: S,
    /// Rotor inertia I_m about the motor axis, kg·m².
    pub rotor_inertia: S,
    /// Viscous friction β_v, N·m·s/rad (N·s/m).
    pub viscous: S,
    /// Coulomb friction β_c, N·m (N).
    pub coulomb: S,
}

/// One single-axis joint unit: the Tab. 2.1 and Tab. 2.2 content (36 numbers and the joint type).
///
/// In-module transform at joint position q: `A^pl · R_z(δ^J) · J(q) · A^dl`, with `J(q) = R_z(q)`
/// (revolute) or `T_z(q)` (prismatic).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointUnit<S> {
    pub joint_type: JointType,
    /// Proximal part kinematics (a^pl, α^pl, p^pl, n^pl, δ^pl).
    pub proximal: PartKinematics<S>,
    /// δ^J: angle from x''_pl to x'_dl at q = 0, rad.
    pub delta_j: S,
    /// Distal part kinematics (a^dl, α^dl, p^dl, n^dl, δ^dl).
    pub distal: PartKinematics<S>,
    /// Proximal part mass properties, in the unit's input frame.
    pub proximal_body: RigidBody<S>,
    /// Distal part mass properties, in the unit's output frame.
    pub distal_body: RigidBody<S>,
    pub drive: Drive<S>,
}

/// One link unit: Tab. 2.1 and Tab. 2.2 content (16 numbers). Its kinematics are those of output
/// connector 0; a module's other output connectors are in [`ModuleData::alt_outputs`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkUnit<S> {
    pub kinematics: LinkKinematics<S>,
    /// Mass properties in the unit's input frame.
    pub body: RigidBody<S>,
}

/// Joint limits, link side.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointLimits<S> {
    /// Lowest position, rad (m).
    pub position_min: S,
    /// Highest position, rad (m).
    pub position_max: S,
    /// Largest speed magnitude, rad/s (m/s), > 0.
    pub velocity_max: S,
    /// Largest joint torque magnitude, N·m (N), > 0.
    pub torque_max: S,
    /// Largest motor current magnitude, A, > 0.
    pub current_max: S,
}

/// Joint elasticity (ch. 4, eq. 4.1); absent means a rigid joint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Elasticity<S> {
    /// Joint stiffness K, N·m/rad (N/m), > 0.
    pub stiffness: S,
    /// Link-side viscous damping D of eq. 4.2, N·m·s/rad (N·s/m), ≥ 0.
    pub link_damping: S,
}

/// A closed interval `[lo, hi]` of possible values of a parameter (Tab. 3.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Bound<S> {
    pub lo: S,
    pub hi: S,
}

/// Bounds of the mass properties of a rigid part (thesis Tab. 3.1, §3.4.3), in the same frame as
/// the nominal [`RigidBody`]: mass (kg) and centre of mass (m, a position in that frame) as there,
/// and the inertia tensor (kg·m², tensor entries) **about the part's centre of mass**, axes of the
/// part frame — unlike the nominal body, whose inertia is about the frame origin.
///
/// Why about the COM: Tab. 3.1 writes `[I^in]` about the frame origin, but the bounds that are
/// known (a payload's inertia, a CAD tolerance, Tab. 3.4's `I_xx ∈ [1.9, 3.8]·10⁻³ kg·m²`) are
/// about the COM, and the arm-link parameters the controller needs (`[I_i]` of §3.4.3) are about
/// the link's COM again. Storing about-origin bounds means enclosing `I_c + m(|c|²·1 − ccᵀ)` over
/// independent `[m]`, `[c]` and, in the synthesis, subtracting that Steiner term again: the
/// dependency problem of interval arithmetic makes the result far too wide (for the LWA 4P's
/// link 6, `I_xx ∈ [−0.0034, 0.0144]` instead of Tab. 3.4's `[0.0019, 0.0038]`). About the COM, a
/// part's bounds move into a link frame by a rotation alone.
///
/// Record versions 1 and 2 stored about-origin inertia bounds; [`crate::record::decode`] converts
/// them ([`RigidBodyBounds::about_com_from_origin`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigidBodyBounds<S> {
    /// Mass, kg.
    pub mass: Bound<S>,
    /// Centre of mass in the part frame, m.
    pub com: [Bound<S>; 3],
    /// Inertia tensor about the centre of mass, axes of the part frame, kg·m² (tensor entries).
    pub inertia: Inertia<Bound<S>>,
}

/// Bounds of the drive parameters that Tab. 3.1 makes uncertain.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DriveBounds<S> {
    pub viscous: Bound<S>,
    pub coulomb: Bound<S>,
    pub rotor_inertia: Bound<S>,
}

/// All bounds of a joint unit (Tab. 3.1, rows of a joint module).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointBounds<S> {
    pub proximal_body: RigidBodyBounds<S>,
    pub distal_body: RigidBodyBounds<S>,
    pub drive: DriveBounds<S>,
}

/// Longest decelerate-to-stop window a record may ask for, ms ([`StopReaction::decelerate_ms`]).
pub const MAX_DECELERATE_MS: u16 = 2000;
/// Longest servo hold a record may ask for, ms ([`Hold::Servo`] `time_ms`).
pub const MAX_HOLD_MS: u16 = 60_000;

/// How a joint is held once its module has stopped it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum Hold<S> {
    /// The joint has a holding brake: at the end of the deceleration the brake is engaged and the
    /// power stage outputs zero.
    #[default]
    Brake,
    /// The joint has no brake: the drive holds it with
    /// `τ = τ_ff + kp · (q_stop − q) − kd · q̇` (saturated at the joint's limits) for at most
    /// `time_ms`, then outputs zero torque and reports an emergency. `τ_ff` is the joint's last
    /// commanded torque before the stop, `q_stop` its position at the end of the deceleration.
    Servo {
        /// Position gain kp, N·m/rad (N/m), > 0.
        kp: S,
        /// Velocity gain kd, N·m·s/rad (N·s/m), ≥ 0.
        kd: S,
        /// Time limit T of the hold, ms, 1..=[`MAX_HOLD_MS`].
        time_ms: u16,
    },
}

/// What a joint does when its module stops it (quick stop, command watchdog, bus-off, fault,
/// reset, any exit from operation enabled): first decelerate, then hold per [`Hold`].
///
/// Deceleration: `τ = τ_ff − damping · q̇` (saturated) until `|q̇|` is below the node's standstill
/// speed or `decelerate_ms` have passed, whichever comes first; skipped (hold at once) when
/// `decelerate_ms` is 0 or the joint's sensor has failed.
///
/// [`Default`] (what a version-1 record decodes as, see [`crate::record`]): a braked joint with
/// no deceleration — brake engaged at once.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StopReaction<S> {
    /// Longest decelerate-to-stop, ms, 0..=[`MAX_DECELERATE_MS`]; 0 = hold at once.
    pub decelerate_ms: u16,
    /// Damping of the deceleration, N·m·s/rad (N·s/m), ≥ 0, and > 0 when `decelerate_ms > 0`.
    pub damping: S,
    /// Brake or servo hold after the deceleration.
    pub hold: Hold<S>,
}

impl<S> StopReaction<S> {
    /// Whether the joint has a holding brake.
    pub fn has_brake(&self) -> bool {
        matches!(self.hold, Hold::Brake)
    }
}

/// One unit of a module with the data that go beyond Tab. 2.1/2.2.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Unit<S> {
    Joint {
        unit: JointUnit<S>,
        limits: JointLimits<S>,
        /// `None` = rigid joint.
        elastic: Option<Elasticity<S>>,
        /// `None` = parameters known exactly (zero-width intervals).
        bounds: Option<JointBounds<S>>,
        /// Stop reaction (brake or servo hold); record version 2 on.
        stop: StopReaction<S>,
    },
    Link {
        unit: LinkUnit<S>,
        /// `None` = parameters known exactly.
        bounds: Option<RigidBodyBounds<S>>,
    },
}

/// Module identity.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    /// Module type id: equal ids mean equal module data up to calibration.
    pub type_id: u16,
    /// Serial number of this physical module.
    pub serial: u32,
    /// Content revision, incremented by every service-mode write of the record.
    pub revision: u16,
    /// Human-readable type name, e.g. `"kit-joint2"`.
    pub name: heapless::String<MAX_NAME_LEN>,
}

/// Everything a module stores about itself. `S = f32` in flash and on the wire ([`ModuleRecord`]),
/// `f64` on the host.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModuleData<S> {
    pub identity: Identity,
    /// Units from input connector to output connector.
    pub units: heapless::Vec<Unit<S>, MAX_UNITS>,
    /// Kinematics of output connectors 1, 2, … of a multi-connector module (§4.8.1, Tab. 4.1):
    /// each replaces the kinematics of the module's last unit, which must then be a link unit.
    /// Connector 0 is the last unit's own [`LinkUnit::kinematics`].
    pub alt_outputs: heapless::Vec<LinkKinematics<S>, { MAX_CONNECTORS - 1 }>,
}

/// The module data as stored in flash and sent over CAN: single precision.
pub type ModuleRecord = ModuleData<f32>;

impl<S> ModuleData<S> {
    /// Number of output connectors (≥ 1).
    pub fn connector_count(&self) -> usize {
        1 + self.alt_outputs.len()
    }

    /// Number of joint units (degrees of freedom contributed).
    pub fn joint_count(&self) -> usize {
        self.units.iter().filter(|u| matches!(u, Unit::Joint { .. })).count()
    }
}

// ---------------------------------------------------------------------------------------------
// Scalar conversion (f32 wire data <-> f64 host data), written once with `map`.
// ---------------------------------------------------------------------------------------------

macro_rules! map_struct {
    ($ty:ident { $($field:ident),* $(,)? }) => {
        impl<S: Copy> $ty<S> {
            /// Converts every number with `f`.
            pub fn map<T>(&self, f: &impl Fn(S) -> T) -> $ty<T> {
                $ty { $($field: f(self.$field)),* }
            }
        }
    };
}
map_struct!(PartKinematics { a, alpha, p, n, delta });
map_struct!(LinkKinematics { a, alpha, p, n, delta_in, delta_out });
map_struct!(Drive { gear_ratio, torque_constant, rotor_inertia, viscous, coulomb });
map_struct!(JointLimits { position_min, position_max, velocity_max, torque_max, current_max });
map_struct!(Elasticity { stiffness, link_damping });
map_struct!(Bound { lo, hi });

impl<S: Copy> Inertia<S> {
    /// Converts every entry with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> Inertia<T> {
        Inertia { xx: f(self.xx), yy: f(self.yy), zz: f(self.zz), xy: f(self.xy), xz: f(self.xz), yz: f(self.yz) }
    }
    /// Row-major 3×3 tensor.
    pub fn matrix(&self) -> [[S; 3]; 3] {
        [[self.xx, self.xy, self.xz], [self.xy, self.yy, self.yz], [self.xz, self.yz, self.zz]]
    }
}

impl<S: Copy> RigidBody<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> RigidBody<T> {
        RigidBody { mass: f(self.mass), com: self.com.map(f), inertia: self.inertia.map(f) }
    }
}

impl<S: Copy> RigidBodyBounds<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> RigidBodyBounds<T> {
        RigidBodyBounds {
            mass: self.mass.map(f),
            com: self.com.map(|b| b.map(f)),
            inertia: Inertia {
                xx: self.inertia.xx.map(f),
                yy: self.inertia.yy.map(f),
                zz: self.inertia.zz.map(f),
                xy: self.inertia.xy.map(f),
                xz: self.inertia.xz.map(f),
                yz: self.inertia.yz.map(f),
            },
        }
    }
}

impl<S: Copy> DriveBounds<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> DriveBounds<T> {
        DriveBounds {
            viscous: self.viscous.map(f),
            coulomb: self.coulomb.map(f),
            rotor_inertia: self.rotor_inertia.map(f),
        }
    }
    /// Zero-width bounds around nominal drive data.
    pub fn exact(drive: &Drive<S>) -> Self {
        let b = |v: S| Bound { lo: v, hi: v };
        DriveBounds { viscous: b(drive.viscous), coulomb: b(drive.coulomb), rotor_inertia: b(drive.rotor_inertia) }
    }
}

impl<S: Copy> JointBounds<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> JointBounds<T> {
        JointBounds {
            proximal_body: self.proximal_body.map(f),
            distal_body: self.distal_body.map(f),
            drive: self.drive.map(f),
        }
    }
}

impl<S: Copy> JointUnit<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> JointUnit<T> {
        JointUnit {
            joint_type: self.joint_type,
            proximal: self.proximal.map(f),
            delta_j: f(self.delta_j),
            distal: self.distal.map(f),
            proximal_body: self.proximal_body.map(f),
            distal_body: self.distal_body.map(f),
            drive: self.drive.map(f),
        }
    }
}

impl JointUnit<f64> {
    /// Bounds of this unit: the given ones, or the bounds of exactly the nominal values
    /// ([`RigidBodyBounds::exact`], [`DriveBounds::exact`]).
    pub fn bounds_or_exact(&self, bounds: &Option<JointBounds<f64>>) -> JointBounds<f64> {
        bounds.unwrap_or(JointBounds {
            proximal_body: RigidBodyBounds::exact(&self.proximal_body),
            distal_body: RigidBodyBounds::exact(&self.distal_body),
            drive: DriveBounds::exact(&self.drive),
        })
    }
}

impl<S: Copy> Hold<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> Hold<T> {
        match *self {
            Hold::Brake => Hold::Brake,
            Hold::Servo { kp, kd, time_ms } => Hold::Servo { kp: f(kp), kd: f(kd), time_ms },
        }
    }
}

impl<S: Copy> StopReaction<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> StopReaction<T> {
        StopReaction { decelerate_ms: self.decelerate_ms, damping: f(self.damping), hold: self.hold.map(f) }
    }
}

impl<S: Copy> LinkUnit<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> LinkUnit<T> {
        LinkUnit { kinematics: self.kinematics.map(f), body: self.body.map(f) }
    }
}

impl<S: Copy> Unit<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> Unit<T> {
        match self {
            Unit::Joint { unit, limits, elastic, bounds, stop } => Unit::Joint {
                unit: unit.map(f),
                limits: limits.map(f),
                elastic: elastic.as_ref().map(|e| e.map(f)),
                bounds: bounds.as_ref().map(|b| b.map(f)),
                stop: stop.map(f),
            },
            Unit::Link { unit, bounds } => Unit::Link { unit: unit.map(f), bounds: bounds.as_ref().map(|b| b.map(f)) },
        }
    }
}

impl<S: Copy> ModuleData<S> {
    /// Converts every number with `f`.
    pub fn map<T>(&self, f: &impl Fn(S) -> T) -> ModuleData<T> {
        let mut units = heapless::Vec::new();
        for u in &self.units {
            // Same capacity on both sides: cannot overflow.
            let _ = units.push(u.map(f));
        }
        let mut alt_outputs = heapless::Vec::new();
        for k in &self.alt_outputs {
            let _ = alt_outputs.push(k.map(f));
        }
        ModuleData { identity: self.identity.clone(), units, alt_outputs }
    }
}

impl ModuleData<f32> {
    /// Widens a wire record to host precision (exact).
    pub fn to_f64(&self) -> ModuleData<f64> {
        self.map(&|v| v as f64)
    }
}

impl ModuleData<f64> {
    /// Rounds host data to the wire precision (round to nearest f32).
    pub fn to_f32(&self) -> ModuleData<f32> {
        self.map(&|v| v as f32)
    }

    /// The record a module of this type with serial number `serial` keeps in flash: the data
    /// rounded to f32 with `identity.serial = serial`. This is what the emulator flashes into its
    /// modules and what `modrob record encode` writes ([`crate::encode`] gives the bytes).
    pub fn record(&self, serial: u32) -> ModuleRecord {
        let mut r = self.to_f32();
        r.identity.serial = serial;
        r
    }
}
