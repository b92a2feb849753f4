//! Validation of module data: every number physically consistent, reported with module index,
//! unit index, field and value. Total and allocation-free: problems are handed to a callback, so
//! the firmware can stop at the first and the host can collect them all.
//!
//! # What is checked
//! Per unit (Giusti 2018, Tab. 2.1, Tab. 2.2, Tab. 3.1; SI units throughout):
//! * **Every number is finite** ([`ProblemKind::NonFinite`]): the kinematic parameters of Tab. 2.1
//!   (m, rad) need nothing more.
//! * **Rigid bodies** (Tab. 2.2: mass in kg, centre of mass in m, inertia in kg·m² about the frame
//!   origin): mass ≥ 0; the inertia tensor, once moved to the centre of mass with the
//!   parallel-axis (Steiner) theorem `I_c = I_o − m·(|c|²·1 − c·cᵀ)`, must be positive
//!   semidefinite and its principal moments must satisfy the triangle inequality
//!   `λ_i + λ_j ≥ λ_k`. A zero-mass, zero-inertia part (the fictitious units of §2.6.2) is valid.
//! * **Drive** (Tab. 2.2, row "Joint"): gear ratio σ_r > 0 and torque constant σ_m > 0 (N·m/A);
//!   viscous β_v (N·m·s/rad), Coulomb β_c (N·m) and rotor inertia I_m (kg·m²) ≥ 0.
//! * **Joint limits**: `position_min < position_max` (rad or m); velocity (rad/s), torque (N·m)
//!   and current (A) maxima > 0.
//! * **Elasticity** (ch. 4): stiffness K > 0 (N·m/rad), link damping D ≥ 0 (N·m·s/rad).
//! * **Stop reaction** ([`StopReaction`]): decelerate window ≤ [`MAX_DECELERATE_MS`] ms, its
//!   damping finite, ≥ 0 and > 0 when the window is not 0 (N·m·s/rad); a servo hold has kp > 0
//!   (N·m/rad), kd ≥ 0 (N·m·s/rad) and a time limit of 1..=[`MAX_HOLD_MS`] ms (a brake-less
//!   joint is never let go at once).
//! * **Bounds** (Tab. 3.1): both ends finite, `lo ≤ hi`, the nominal value inside `[lo, hi]`
//!   (with the tolerance below), and `lo ≥ 0` for quantities that cannot be negative (mass:
//!   [`ProblemKind::NegativeMass`]; β_v, β_c, I_m: [`ProblemKind::Negative`]). Inertia bounds are
//!   about the centre of mass ([`RigidBodyBounds`], record version 3), so the nominal value they
//!   must contain is the nominal tensor moved to its centre of mass, `I_c` above; that check is
//!   skipped when the nominal body is already reported (non-finite, negative mass).
//!
//! Per module: at least one unit; extra output connectors ([`ModuleData::alt_outputs`]) only
//! after a link unit, and their kinematics finite. [`validate_connector`] checks a connector
//! index an assembly asks for.
//!
//! Derived checks are skipped when an input they need is already reported (non-finite, or a
//! negative mass for the inertia checks; inverted bounds for the nominal-in-bounds check), so
//! that one bad number gives one problem and NaN never produces a misleading kind.
//!
//! # Tolerances
//! Data may come from `f32` records, so comparisons that can fail by rounding alone use a
//! tolerance of `1e-5 · scale + 1e-12`: for the inertia checks the scale is
//! `|I_xx| + |I_yy| + |I_zz| + 2·|m|·|c|²` (the trace of the stored tensor plus that of the
//! Steiner term, which bounds the rounding error of `I_c`); for the nominal-in-bounds check it is
//! the largest magnitude of nominal, `lo` and `hi` (plus, for inertia entries, the tensor's
//! scale, which bounds the rounding error of the nominal `I_c` they are compared with). Signs
//! (`mass ≥ 0`, `> 0`, `≥ 0`) and `lo ≤ hi` are exact: rounding to the nearest
//! `f32` is monotone and cannot break them.
//!
//! # Field paths
//! [`Problem::field`] names the field as written in the structs of [`crate::module_data`], from
//! the unit (for problems in a unit) or from the [`ModuleData`] (otherwise):
//! * joint unit: `proximal.a` … `proximal.delta`, `delta_j`, `distal.a` … `distal.delta`,
//!   `proximal_body.mass`, `proximal_body.com`, `proximal_body.inertia.xx` … `.yz`,
//!   likewise `distal_body.*`, `drive.gear_ratio`, `drive.torque_constant`,
//!   `drive.rotor_inertia`, `drive.viscous`, `drive.coulomb`, `limits.position_min`,
//!   `limits.position_max`, `limits.velocity_max`, `limits.torque_max`, `limits.current_max`,
//!   `elastic.stiffness`, `elastic.link_damping`, `stop.decelerate_ms`, `stop.damping`,
//!   `stop.hold.kp`, `stop.hold.kd`, `stop.hold.time_ms`;
//! * link unit: `kinematics.a` … `kinematics.delta_out`, `body.mass`, `body.com`,
//!   `body.inertia.xx` …;
//! * bounds (Tab. 3.1): `bounds.` + the nominal field, e.g. `bounds.distal_body.mass`,
//!   `bounds.distal_body.inertia.xy`, `bounds.drive.viscous`, `bounds.body.com` — one path for
//!   both ends of the interval;
//! * the centre of mass is one field (`distal_body.com`): [`Problem::value`] is the offending
//!   component;
//! * whole-tensor problems (positive semidefiniteness, triangle inequality) name the tensor:
//!   `distal_body.inertia`;
//! * module level (`unit: None`): `units` ([`ProblemKind::NoUnits`]), `alt_outputs`
//!   ([`ProblemKind::AltOutputsNeedLinkUnit`], [`ProblemKind::MissingConnector`]),
//!   `alt_outputs[i].a` … `alt_outputs[i].delta_out` (kinematics of output connector `i + 1`);
//! * record decoding ([`decode_problem`]): `record.version`, `record.length`, `record.crc`,
//!   `record.payload`.

use crate::module_data::{
    Bound, Drive, DriveBounds, Elasticity, Hold, JointBounds, JointLimits, JointUnit, LinkKinematics, LinkUnit,
    ModuleData, PartKinematics, RigidBody, RigidBodyBounds, StopReaction, Unit, MAX_DECELERATE_MS, MAX_HOLD_MS,
};
use crate::record::{DecodeError, OLDEST_RECORD_VERSION, RECORD_VERSION};

/// What is wrong with a value. The offending value itself is [`Problem::value`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum ProblemKind {
    /// NaN or ±infinite.
    NonFinite,
    /// A mass (Tab. 2.2, kg) is negative: the nominal mass, or the lower end of a mass bound
    /// (Tab. 3.1).
    NegativeMass,
    /// Must be > 0: gear ratio σ_r, torque constant σ_m (Tab. 2.2), stiffness K (ch. 4),
    /// velocity/torque/current limits.
    NotPositive,
    /// Must be ≥ 0: friction β_v, β_c, rotor inertia I_m (Tab. 2.2, also the lower ends of their
    /// Tab. 3.1 bounds), link damping D.
    Negative,
    /// A 3×3 tensor written in full is not symmetric: value = entry (r, c), `other` = entry (c, r).
    /// Produced by [`check_symmetric`].
    InertiaNotSymmetric { other: f64 },
    /// The inertia tensor moved to the centre of mass has a negative eigenvalue (value = the
    /// smallest eigenvalue, kg·m²).
    InertiaNotPositiveSemidefinite,
    /// The principal moments about the centre of mass violate `λ_i + λ_j ≥ λ_k`
    /// (value = the deficit `λ_k − λ_i − λ_j`, kg·m²).
    TriangleInequality,
    /// A Tab. 3.1 bound with `lo > hi` (value = `lo`).
    BoundsInverted { lo: f64, hi: f64 },
    /// The nominal value (Tab. 2.2) lies outside its Tab. 3.1 bound (value = the nominal value).
    NominalOutsideBounds { lo: f64, hi: f64 },
    /// `position_min ≥ position_max` (value = `position_min`).
    JointLimitsInverted { min: f64, max: f64 },
    /// The record has a format version this build does not read
    /// ([`DecodeError::UnknownVersion`]).
    UnknownRecordVersion { version: u8 },
    /// The record bytes are not a record: any other [`DecodeError`] (length, CRC, payload).
    CorruptRecord,
    /// An assembly uses output connector `requested` of a module that has `available` connectors.
    MissingConnector { requested: usize, available: usize },
    /// `alt_outputs` is non-empty but the module's last unit is not a link unit
    /// (value = number of alternative outputs).
    AltOutputsNeedLinkUnit,
    /// The module has no units.
    NoUnits,
    /// Larger than the largest allowed value `max` (a stop reaction's decelerate window or hold
    /// time, ms).
    AboveMaximum { max: f64 },
}

/// One problem found in module data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Problem {
    /// Index of the module in the assembly (0-based), if known.
    pub module: Option<usize>,
    /// Index of the unit in the module (0-based), if the problem is in a unit.
    pub unit: Option<usize>,
    /// Field path, e.g. `"distal_body.inertia"`; see the [module documentation](self) for the scheme.
    pub field: &'static str,
    /// The offending value (for a tensor: the offending entry or eigenvalue).
    pub value: f64,
    /// What is wrong.
    pub kind: ProblemKind,
}

impl core::fmt::Display for ProblemKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            ProblemKind::NonFinite => write!(f, "not a finite number"),
            ProblemKind::NegativeMass => write!(f, "mass is negative"),
            ProblemKind::NotPositive => write!(f, "must be positive"),
            ProblemKind::Negative => write!(f, "must not be negative"),
            ProblemKind::InertiaNotSymmetric { other } => {
                write!(f, "tensor is not symmetric, the transposed entry is {other}")
            }
            ProblemKind::InertiaNotPositiveSemidefinite => {
                write!(f, "inertia about the centre of mass has a negative eigenvalue")
            }
            ProblemKind::TriangleInequality => {
                write!(f, "principal moments about the centre of mass violate the triangle inequality by this much")
            }
            ProblemKind::BoundsInverted { lo, hi } => write!(f, "bound [{lo}, {hi}] has lo > hi"),
            ProblemKind::NominalOutsideBounds { lo, hi } => write!(f, "nominal value outside its bound [{lo}, {hi}]"),
            ProblemKind::JointLimitsInverted { min, max } => {
                write!(f, "position_min {min} is not below position_max {max}")
            }
            ProblemKind::UnknownRecordVersion { version } => {
                write!(f, "unknown record version {version} (this build reads versions {OLDEST_RECORD_VERSION}..={RECORD_VERSION})")
            }
            ProblemKind::CorruptRecord => write!(f, "record is corrupt"),
            ProblemKind::MissingConnector { requested, available } => {
                write!(f, "connector {requested} requested, the module has {available}")
            }
            ProblemKind::AltOutputsNeedLinkUnit => {
                write!(f, "extra output connectors need the module's last unit to be a link unit")
            }
            ProblemKind::NoUnits => write!(f, "module has no units"),
            ProblemKind::AboveMaximum { max } => write!(f, "must be at most {max}"),
        }
    }
}

impl core::fmt::Display for Problem {
    /// E.g. `module 3, unit 1, distal_body.mass = -1: mass is negative`; the module and unit parts
    /// are left out when unknown.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if let Some(m) = self.module {
            write!(f, "module {m}, ")?;
        }
        if let Some(u) = self.unit {
            write!(f, "unit {u}, ")?;
        }
        write!(f, "{} = {}: {}", self.field, self.value, self.kind)
    }
}

// ---------------------------------------------------------------------------------------------
// Field names
// ---------------------------------------------------------------------------------------------

/// Field paths of one rigid body (or of its bounds).
struct BodyFields {
    mass: &'static str,
    com: &'static str,
    /// xx, yy, zz, xy, xz, yz.
    inertia: [&'static str; 6],
    tensor: &'static str,
}

macro_rules! body_fields {
    ($p:literal) => {
        BodyFields {
            mass: concat!($p, ".mass"),
            com: concat!($p, ".com"),
            inertia: [
                concat!($p, ".inertia.xx"),
                concat!($p, ".inertia.yy"),
                concat!($p, ".inertia.zz"),
                concat!($p, ".inertia.xy"),
                concat!($p, ".inertia.xz"),
                concat!($p, ".inertia.yz"),
            ],
            tensor: concat!($p, ".inertia"),
        }
    };
}

const PROXIMAL_BODY: BodyFields = body_fields!("proximal_body");
const DISTAL_BODY: BodyFields = body_fields!("distal_body");
const LINK_BODY: BodyFields = body_fields!("body");
const BOUNDS_PROXIMAL_BODY: BodyFields = body_fields!("bounds.proximal_body");
const BOUNDS_DISTAL_BODY: BodyFields = body_fields!("bounds.distal_body");
const BOUNDS_LINK_BODY: BodyFields = body_fields!("bounds.body");

macro_rules! part_fields {
    ($p:literal) => {
        [concat!($p, ".a"), concat!($p, ".alpha"), concat!($p, ".p"), concat!($p, ".n"), concat!($p, ".delta")]
    };
}
macro_rules! link_fields {
    ($p:literal) => {
        [
            concat!($p, ".a"),
            concat!($p, ".alpha"),
            concat!($p, ".p"),
            concat!($p, ".n"),
            concat!($p, ".delta_in"),
            concat!($p, ".delta_out"),
        ]
    };
}

const PROXIMAL: [&str; 5] = part_fields!("proximal");
const DISTAL: [&str; 5] = part_fields!("distal");
const LINK_KINEMATICS: [&str; 6] = link_fields!("kinematics");
const ALT_OUTPUTS: [[&str; 6]; 3] =
    [link_fields!("alt_outputs[0]"), link_fields!("alt_outputs[1]"), link_fields!("alt_outputs[2]")];
// `alt_outputs` holds MAX_CONNECTORS − 1 entries; keep the table in step.
const _: () = assert!(ALT_OUTPUTS.len() == crate::module_data::MAX_CONNECTORS - 1);

// ---------------------------------------------------------------------------------------------
// Numerics
// ---------------------------------------------------------------------------------------------

/// Relative tolerance for comparisons that f32 rounding can break.
const REL_TOL: f64 = 1e-5;
/// Absolute tolerance added to the relative one.
const ABS_TOL: f64 = 1e-12;

fn tol(scale: f64) -> f64 {
    REL_TOL * scale + ABS_TOL
}

/// `(cos x, sin x)` for `0 ≤ x ≤ π/3` by their Taylor series to x²¹ (truncation error below
/// 1.05²²/22! < 10⁻²⁰, so as accurate as `libm::cos`/`sin` to a few ulp on this interval). The
/// general `libm::cos` with its argument reduction costs ~3.5 KiB of flash on the module
/// firmware, which validates its record at boot.
const SQRT_3: f64 = 1.732_050_807_568_877_2;

fn cos_sin_0_to_pi_3(x: f64) -> (f64, f64) {
    let x2 = x * x;
    // Horner from the highest term: cos = Σ (−x²)^k/(2k)!, sin = x Σ (−x²)^k/(2k+1)!, k ≤ 10.
    let (mut c, mut s) = (1.0f64, 1.0f64);
    let mut k = 10u32;
    while k > 0 {
        let n = (2 * k) as f64;
        c = 1.0 - x2 / ((n - 1.0) * n) * c;
        s = 1.0 - x2 / (n * (n + 1.0)) * s;
        k -= 1;
    }
    (c, x * s)
}

/// Eigenvalues of the symmetric 3×3 matrix `a`, largest first, by the trigonometric (Smith 1961)
/// closed form. `None` if an entry is not finite. The matrix is scaled by its largest entry
/// first, so finite input cannot overflow.
fn symmetric_eigenvalues(a: &[[f64; 3]; 3]) -> Option<[f64; 3]> {
    let mut s = 0.0f64;
    for row in a {
        for v in row {
            if !v.is_finite() {
                return None;
            }
            s = s.max(v.abs());
        }
    }
    if s == 0.0 {
        return Some([0.0; 3]);
    }
    let b = a.map(|row| row.map(|v| v / s));
    let p1 = b[0][1] * b[0][1] + b[0][2] * b[0][2] + b[1][2] * b[1][2];
    let mut e = if p1 == 0.0 {
        [b[0][0], b[1][1], b[2][2]]
    } else {
        let q = (b[0][0] + b[1][1] + b[2][2]) / 3.0;
        let (d0, d1, d2) = (b[0][0] - q, b[1][1] - q, b[2][2] - q);
        let p = libm::sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1) / 6.0);
        // C = (B − q·1) / p; r = det(C) / 2.
        let (c00, c11, c22) = (d0 / p, d1 / p, d2 / p);
        let (c01, c02, c12) = (b[0][1] / p, b[0][2] / p, b[1][2] / p);
        let det = c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) + c02 * (c01 * c12 - c11 * c02);
        let r = (det / 2.0).clamp(-1.0, 1.0);
        let phi = libm::acos(r) / 3.0;
        // cos(φ + 2π/3) = −cos φ / 2 − (√3/2) sin φ, with φ ∈ [0, π/3].
        let (cos, sin) = cos_sin_0_to_pi_3(phi);
        let e0 = q + 2.0 * p * cos;
        let e2 = q + 2.0 * p * (-0.5 * cos - 0.5 * SQRT_3 * sin);
        [e0, 3.0 * q - e0 - e2, e2]
    };
    // Sort descending (three elements).
    if e[0] < e[1] {
        e.swap(0, 1);
    }
    if e[1] < e[2] {
        e.swap(1, 2);
    }
    if e[0] < e[1] {
        e.swap(0, 1);
    }
    Some(e.map(|v| v * s))
}

// ---------------------------------------------------------------------------------------------
// The checker
// ---------------------------------------------------------------------------------------------

struct Checker<'a, F: FnMut(Problem)> {
    module: Option<usize>,
    unit: Option<usize>,
    sink: &'a mut F,
}

impl<F: FnMut(Problem)> Checker<'_, F> {
    fn report(&mut self, field: &'static str, value: f64, kind: ProblemKind) {
        (self.sink)(Problem { module: self.module, unit: self.unit, field, value, kind });
    }

    /// Reports a non-finite value; true if finite.
    fn finite(&mut self, field: &'static str, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.report(field, v, ProblemKind::NonFinite);
            false
        }
    }

    /// Must be finite and > 0.
    fn positive(&mut self, field: &'static str, v: f64) {
        if self.finite(field, v) && v <= 0.0 {
            self.report(field, v, ProblemKind::NotPositive);
        }
    }

    /// Must be finite and ≥ 0.
    fn non_negative(&mut self, field: &'static str, v: f64) {
        if self.finite(field, v) && v < 0.0 {
            self.report(field, v, ProblemKind::Negative);
        }
    }

    fn part_kinematics<S: Copy + Into<f64>>(&mut self, names: &[&'static str; 5], k: &PartKinematics<S>) {
        for (name, v) in names.iter().zip([k.a, k.alpha, k.p, k.n, k.delta]) {
            self.finite(name, v.into());
        }
    }

    fn link_kinematics<S: Copy + Into<f64>>(&mut self, names: &[&'static str; 6], k: &LinkKinematics<S>) {
        for (name, v) in names.iter().zip([k.a, k.alpha, k.p, k.n, k.delta_in, k.delta_out]) {
            self.finite(name, v.into());
        }
    }

    /// Checks a rigid body; returns the scale of its inertia tensor for the bounds tolerance and,
    /// unless an input is already reported, its inertia about the centre of mass (the nominal
    /// value of the inertia bounds).
    fn body(&mut self, names: &BodyFields, b: &RigidBody<f64>) -> (f64, Option<[[f64; 3]; 3]>) {
        let m = b.mass;
        let mut ok = self.finite(names.mass, m);
        if ok && m < 0.0 {
            self.report(names.mass, m, ProblemKind::NegativeMass);
            ok = false;
        }
        for c in b.com {
            ok &= self.finite(names.com, c);
        }
        let i = &b.inertia;
        for (name, v) in names.inertia.iter().zip([i.xx, i.yy, i.zz, i.xy, i.xz, i.yz]) {
            ok &= self.finite(name, v);
        }
        if !ok {
            return (0.0, None);
        }
        let c = b.com;
        let c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        let scale = i.xx.abs() + i.yy.abs() + i.zz.abs() + 2.0 * m.abs() * c2;
        // Parallel-axis theorem: I_c = I_o − m (|c|² 1 − c cᵀ).
        let ic = b.inertia_about_com().matrix();
        let Some(l) = symmetric_eigenvalues(&ic) else {
            // Finite inputs whose shifted tensor overflows: not representable.
            let v = ic.iter().flatten().copied().find(|v| !v.is_finite()).unwrap_or(f64::INFINITY);
            self.report(names.tensor, v, ProblemKind::NonFinite);
            return (scale, None);
        };
        let t = tol(scale);
        if l[2] < -t {
            self.report(names.tensor, l[2], ProblemKind::InertiaNotPositiveSemidefinite);
        } else {
            // With λ0 ≥ λ1 ≥ λ2 only λ1 + λ2 ≥ λ0 can fail. A negative moment always violates it
            // too, so it is only reported for positive semidefinite tensors.
            let deficit = l[0] - l[1] - l[2];
            if deficit > t {
                self.report(names.tensor, deficit, ProblemKind::TriangleInequality);
            }
        }
        (scale, Some(ic))
    }

    /// Checks one Tab. 3.1 bound against its nominal value. `non_negative`: the kind to report if
    /// `lo < 0` for a quantity that cannot be negative.
    fn bound(
        &mut self,
        name: &'static str,
        b: Bound<f64>,
        nominal: f64,
        extra_scale: f64,
        non_negative: Option<ProblemKind>,
    ) {
        let lo_ok = self.finite(name, b.lo);
        let hi_ok = self.finite(name, b.hi);
        if lo_ok && b.lo < 0.0 {
            if let Some(kind) = non_negative {
                self.report(name, b.lo, kind);
            }
        }
        if !(lo_ok && hi_ok) {
            return;
        }
        if b.lo > b.hi {
            self.report(name, b.lo, ProblemKind::BoundsInverted { lo: b.lo, hi: b.hi });
            return;
        }
        if !nominal.is_finite() {
            return; // reported with the nominal field
        }
        let t = tol(nominal.abs().max(b.lo.abs()).max(b.hi.abs()) + extra_scale);
        if nominal < b.lo - t || nominal > b.hi + t {
            self.report(name, nominal, ProblemKind::NominalOutsideBounds { lo: b.lo, hi: b.hi });
        }
    }

    /// Checks the bounds of a body. `scale` and `ic` are what [`Self::body`] returned for the
    /// nominal body: the inertia bounds (about the COM) are checked against `ic`, and only their
    /// own ends (finite, `lo ≤ hi`) when `ic` is `None`.
    fn body_bounds(
        &mut self,
        names: &BodyFields,
        b: &RigidBodyBounds<f64>,
        nominal: &RigidBody<f64>,
        (scale, ic): (f64, Option<[[f64; 3]; 3]>),
    ) {
        self.bound(names.mass, b.mass, nominal.mass, 0.0, Some(ProblemKind::NegativeMass));
        let com_scale = nominal.com.iter().fold(0.0f64, |s, c| if c.is_finite() { s.max(c.abs()) } else { s });
        for (bc, c) in b.com.iter().zip(nominal.com) {
            self.bound(names.com, *bc, c, com_scale, None);
        }
        let bi = &b.inertia;
        let n = ic.unwrap_or([[f64::NAN; 3]; 3]);
        let pairs = [
            (bi.xx, n[0][0]),
            (bi.yy, n[1][1]),
            (bi.zz, n[2][2]),
            (bi.xy, n[0][1]),
            (bi.xz, n[0][2]),
            (bi.yz, n[1][2]),
        ];
        for (name, (bb, n)) in names.inertia.iter().zip(pairs) {
            self.bound(name, bb, n, scale, None);
        }
    }

    fn drive(&mut self, d: &Drive<f64>) {
        self.positive("drive.gear_ratio", d.gear_ratio);
        self.positive("drive.torque_constant", d.torque_constant);
        self.non_negative("drive.rotor_inertia", d.rotor_inertia);
        self.non_negative("drive.viscous", d.viscous);
        self.non_negative("drive.coulomb", d.coulomb);
    }

    fn drive_bounds(&mut self, b: &DriveBounds<f64>, d: &Drive<f64>) {
        let neg = Some(ProblemKind::Negative);
        self.bound("bounds.drive.viscous", b.viscous, d.viscous, 0.0, neg);
        self.bound("bounds.drive.coulomb", b.coulomb, d.coulomb, 0.0, neg);
        self.bound("bounds.drive.rotor_inertia", b.rotor_inertia, d.rotor_inertia, 0.0, neg);
    }

    fn limits(&mut self, l: &JointLimits<f64>) {
        let min_ok = self.finite("limits.position_min", l.position_min);
        let max_ok = self.finite("limits.position_max", l.position_max);
        if min_ok && max_ok && l.position_min >= l.position_max {
            self.report(
                "limits.position_min",
                l.position_min,
                ProblemKind::JointLimitsInverted { min: l.position_min, max: l.position_max },
            );
        }
        self.positive("limits.velocity_max", l.velocity_max);
        self.positive("limits.torque_max", l.torque_max);
        self.positive("limits.current_max", l.current_max);
    }

    fn elastic(&mut self, e: &Elasticity<f64>) {
        self.positive("elastic.stiffness", e.stiffness);
        self.non_negative("elastic.link_damping", e.link_damping);
    }

    fn stop(&mut self, s: &StopReaction<f64>) {
        let window = s.decelerate_ms as f64;
        if s.decelerate_ms > MAX_DECELERATE_MS {
            self.report("stop.decelerate_ms", window, ProblemKind::AboveMaximum { max: MAX_DECELERATE_MS as f64 });
        }
        if s.decelerate_ms > 0 {
            self.positive("stop.damping", s.damping);
        } else {
            self.non_negative("stop.damping", s.damping);
        }
        if let Hold::Servo { kp, kd, time_ms } = s.hold {
            self.positive("stop.hold.kp", kp);
            self.non_negative("stop.hold.kd", kd);
            if time_ms == 0 {
                self.report("stop.hold.time_ms", 0.0, ProblemKind::NotPositive);
            } else if time_ms > MAX_HOLD_MS {
                self.report("stop.hold.time_ms", time_ms as f64, ProblemKind::AboveMaximum { max: MAX_HOLD_MS as f64 });
            }
        }
    }

    fn joint<S: Copy + Into<f64>>(
        &mut self,
        unit: &JointUnit<S>,
        limits: &JointLimits<S>,
        elastic: &Option<Elasticity<S>>,
        bounds: &Option<JointBounds<S>>,
        stop: &StopReaction<S>,
    ) {
        let f = &|v: S| -> f64 { v.into() };
        self.part_kinematics(&PROXIMAL, &unit.proximal);
        self.finite("delta_j", unit.delta_j.into());
        self.part_kinematics(&DISTAL, &unit.distal);
        let proximal = unit.proximal_body.map(f);
        let distal = unit.distal_body.map(f);
        let drive = unit.drive.map(f);
        let proximal_com = self.body(&PROXIMAL_BODY, &proximal);
        let distal_com = self.body(&DISTAL_BODY, &distal);
        self.drive(&drive);
        self.limits(&limits.map(f));
        if let Some(e) = elastic {
            self.elastic(&e.map(f));
        }
        if let Some(b) = bounds {
            let b = b.map(f);
            self.body_bounds(&BOUNDS_PROXIMAL_BODY, &b.proximal_body, &proximal, proximal_com);
            self.body_bounds(&BOUNDS_DISTAL_BODY, &b.distal_body, &distal, distal_com);
            self.drive_bounds(&b.drive, &drive);
        }
        self.stop(&stop.map(f));
    }

    fn link<S: Copy + Into<f64>>(&mut self, unit: &LinkUnit<S>, bounds: &Option<RigidBodyBounds<S>>) {
        let f = &|v: S| -> f64 { v.into() };
        self.link_kinematics(&LINK_KINEMATICS, &unit.kinematics);
        let body = unit.body.map(f);
        let com = self.body(&LINK_BODY, &body);
        if let Some(b) = bounds {
            self.body_bounds(&BOUNDS_LINK_BODY, &b.map(f), &body, com);
        }
    }
}

/// Checks one module's data (Tab. 2.1, 2.2 and 3.1 content, limits, elasticity and connector
/// structure), calling `sink` once per problem found, in the order units → module level. Every
/// problem is reported; never panics. `module` is copied into each [`Problem`].
pub fn validate_module<S: Copy + Into<f64>>(
    data: &ModuleData<S>,
    module: Option<usize>,
    sink: &mut impl FnMut(Problem),
) {
    let mut ck = Checker { module, unit: None, sink };
    for (i, u) in data.units.iter().enumerate() {
        ck.unit = Some(i);
        match u {
            Unit::Joint { unit, limits, elastic, bounds, stop } => ck.joint(unit, limits, elastic, bounds, stop),
            Unit::Link { unit, bounds } => ck.link(unit, bounds),
        }
    }
    ck.unit = None;
    if data.units.is_empty() {
        ck.report("units", 0.0, ProblemKind::NoUnits);
    }
    if !data.alt_outputs.is_empty() && !matches!(data.units.last(), Some(Unit::Link { .. })) {
        ck.report("alt_outputs", data.alt_outputs.len() as f64, ProblemKind::AltOutputsNeedLinkUnit);
    }
    for (names, k) in ALT_OUTPUTS.iter().zip(data.alt_outputs.iter()) {
        ck.link_kinematics(names, k);
    }
}

/// Checks that output connector `connector` (0 = the last unit's own kinematics, `i ≥ 1` =
/// `alt_outputs[i − 1]`, §4.8.1) exists on the module; reports [`ProblemKind::MissingConnector`]
/// (field `alt_outputs`, value = `connector`) otherwise.
pub fn validate_connector<S>(
    data: &ModuleData<S>,
    connector: usize,
    module: Option<usize>,
    sink: &mut impl FnMut(Problem),
) {
    let available = data.connector_count();
    if connector >= available {
        sink(Problem {
            module,
            unit: None,
            field: "alt_outputs",
            value: connector as f64,
            kind: ProblemKind::MissingConnector { requested: connector, available },
        });
    }
}

/// Checks a 3×3 tensor written in full (e.g. an inertia tensor in kg·m² from a catalog file, of
/// which [`Inertia`](crate::module_data::Inertia) keeps only the upper triangle): every entry finite ([`ProblemKind::NonFinite`],
/// value = the entry) and entry (r, c) equal to entry (c, r) within `1e-5 · Σ|diagonal| + 1e-12`
/// ([`ProblemKind::InertiaNotSymmetric`], value = entry (r, c) with r < c). All problems carry
/// `field`, `module` and `unit` as given.
pub fn check_symmetric(
    m: &[[f64; 3]; 3],
    module: Option<usize>,
    unit: Option<usize>,
    field: &'static str,
    sink: &mut impl FnMut(Problem),
) {
    let mut ck = Checker { module, unit, sink };
    let mut all_finite = true;
    for row in m {
        for &v in row {
            all_finite &= ck.finite(field, v);
        }
    }
    let scale = if all_finite { m[0][0].abs() + m[1][1].abs() + m[2][2].abs() } else { 0.0 };
    let t = tol(scale);
    for (r, c) in [(0, 1), (0, 2), (1, 2)] {
        let (a, b) = (m[r][c], m[c][r]);
        if a.is_finite() && b.is_finite() && (a - b).abs() > t {
            ck.report(field, a, ProblemKind::InertiaNotSymmetric { other: b });
        }
    }
}

/// Turns a record decoding error into a [`Problem`] (`unit: None`):
/// [`DecodeError::UnknownVersion`] → [`ProblemKind::UnknownRecordVersion`] (field `record.version`,
/// value = the version; also [`DecodeError::OldBounds`]); every other error → [`ProblemKind::CorruptRecord`] with field
/// `record.length` (value = the length found), `record.crc` (value = the stored CRC),
/// `record.payload` (value = unused bytes, or 0) or `record.signature` (a malformed signature
/// block, value 0).
pub fn decode_problem(e: DecodeError, module: Option<usize>) -> Problem {
    let (field, value, kind) = match e {
        DecodeError::UnknownVersion { version } => {
            ("record.version", version as f64, ProblemKind::UnknownRecordVersion { version })
        }
        DecodeError::TooShort { len } => ("record.length", len as f64, ProblemKind::CorruptRecord),
        DecodeError::LengthMismatch { declared, .. } => ("record.length", declared as f64, ProblemKind::CorruptRecord),
        DecodeError::Crc { stored, .. } => ("record.crc", stored as f64, ProblemKind::CorruptRecord),
        DecodeError::Payload => ("record.payload", 0.0, ProblemKind::CorruptRecord),
        DecodeError::TrailingBytes { unused } => ("record.payload", unused as f64, ProblemKind::CorruptRecord),
        DecodeError::SignatureBlock => ("record.signature", 0.0, ProblemKind::CorruptRecord),
        // A record this build reads only without its bounds: reported as its version.
        DecodeError::OldBounds { version } => {
            ("record.version", version as f64, ProblemKind::UnknownRecordVersion { version })
        }
    };
    Problem { module, unit: None, field, value, kind }
}

/// True if [`validate_module`] finds no problem.
pub fn is_valid<S: Copy + Into<f64>>(data: &ModuleData<S>) -> bool {
    let mut ok = true;
    validate_module(data, None, &mut |_| ok = false);
    ok
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_cos_sin_match_libm_on_0_to_pi_over_3() {
        for i in 0..=1000 {
            let x = core::f64::consts::FRAC_PI_3 * i as f64 / 1000.0;
            let (c, s) = cos_sin_0_to_pi_3(x);
            assert!((c - libm::cos(x)).abs() <= 4.0 * f64::EPSILON, "cos {x}");
            assert!((s - libm::sin(x)).abs() <= 4.0 * f64::EPSILON, "sin {x}");
            let c2 = -0.5 * c - 0.5 * SQRT_3 * s;
            assert!((c2 - libm::cos(x + 2.0 * core::f64::consts::PI / 3.0)).abs() <= 8.0 * f64::EPSILON);
        }
    }
    use crate::module_data::*;
    use crate::record::{decode, encode, MAX_RECORD_LEN, RECORD_CRC};
    use proptest::prelude::*;
    use std::string::ToString;
    use std::vec::Vec;

    // ---- builders -----------------------------------------------------------------------------

    type M3 = [[f64; 3]; 3];

    fn mul(a: &M3, b: &M3) -> M3 {
        let mut c = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..3 {
                    c[i][j] += a[i][k] * b[k][j];
                }
            }
        }
        c
    }

    fn transpose(a: &M3) -> M3 {
        let mut t = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                t[i][j] = a[j][i];
            }
        }
        t
    }

    /// Rotation matrix of the quaternion (w, x, y, z), normalised; identity if (nearly) zero.
    fn rotation(q: [f64; 4]) -> M3 {
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if n < 1e-6 {
            return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        }
        let [w, x, y, z] = q.map(|v| v / n);
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    }

    /// A rigid body with mass `m`, centre of mass `c`, principal moments `moments` about the COM
    /// along the axes rotated by `r`; the stored inertia is about the frame origin (Steiner).
    fn body(m: f64, c: [f64; 3], moments: [f64; 3], r: &M3) -> RigidBody<f64> {
        let d = [[moments[0], 0.0, 0.0], [0.0, moments[1], 0.0], [0.0, 0.0, moments[2]]];
        let ic = mul(&mul(r, &d), &transpose(r));
        let c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        let io = |i: usize, j: usize| ic[i][j] + m * (if i == j { c2 } else { 0.0 } - c[i] * c[j]);
        RigidBody {
            mass: m,
            com: c,
            inertia: Inertia { xx: io(0, 0), yy: io(1, 1), zz: io(2, 2), xy: io(0, 1), xz: io(0, 2), yz: io(1, 2) },
        }
    }

    /// Bound `[v − f|v|, v + f(|v| + 1e-3)]`: contains v, keeps lo ≥ 0 for v ≥ 0.
    fn around(v: f64, f: f64) -> Bound<f64> {
        Bound { lo: v - f * v.abs(), hi: v + f * (v.abs() + 1e-3) }
    }

    /// Bounds `around` the body's mass, COM and inertia about the COM (record version 3).
    fn body_bounds(b: &RigidBody<f64>, f: f64) -> RigidBodyBounds<f64> {
        RigidBodyBounds {
            mass: around(b.mass, f),
            com: b.com.map(|c| around(c, f)),
            inertia: b.inertia_about_com().map(&|v| around(v, f)),
        }
    }

    fn joint(proximal_body: RigidBody<f64>, distal_body: RigidBody<f64>, f: f64) -> Unit<f64> {
        let unit = JointUnit {
            joint_type: JointType::Revolute,
            proximal: PartKinematics { a: 0.0, alpha: 0.0, p: 0.0, n: 0.08, delta: 0.0 },
            delta_j: 0.0,
            distal: PartKinematics { a: 0.0, alpha: -core::f64::consts::FRAC_PI_2, p: 0.05, n: 0.11, delta: 0.3 },
            proximal_body,
            distal_body,
            drive: Drive {
                gear_ratio: 101.0,
                torque_constant: 11.2,
                rotor_inertia: 1.3e-5,
                viscous: 0.8,
                coulomb: 1.4,
            },
        };
        let drive = unit.drive;
        Unit::Joint {
            unit,
            limits: JointLimits {
                position_min: -2.9,
                position_max: 2.9,
                velocity_max: 2.0,
                torque_max: 40.0,
                current_max: 8.0,
            },
            elastic: Some(Elasticity { stiffness: 2.0e4, link_damping: 5.0 }),
            stop: StopReaction::default(),
            bounds: Some(JointBounds {
                proximal_body: body_bounds(&proximal_body, f),
                distal_body: body_bounds(&distal_body, f),
                drive: DriveBounds {
                    viscous: around(drive.viscous, f),
                    coulomb: around(drive.coulomb, f),
                    rotor_inertia: around(drive.rotor_inertia, f),
                },
            }),
        }
    }

    fn link(b: RigidBody<f64>, f: f64) -> Unit<f64> {
        Unit::Link {
            unit: LinkUnit {
                kinematics: LinkKinematics { a: 0.3, alpha: 0.0, p: 0.02, n: 0.04, delta_in: 0.0, delta_out: 1.2 },
                body: b,
            },
            bounds: Some(body_bounds(&b, f)),
        }
    }

    fn module(units: Vec<Unit<f64>>, alt: usize) -> ModuleData<f64> {
        let mut m = ModuleData {
            identity: Identity::default(),
            units: heapless::Vec::new(),
            alt_outputs: heapless::Vec::new(),
        };
        for u in units {
            m.units.push(u).unwrap();
        }
        for i in 0..alt {
            let k = LinkKinematics { a: 0.1 * i as f64, alpha: 1.0, p: 0.0, n: 0.05, delta_in: 0.0, delta_out: 0.0 };
            m.alt_outputs.push(k).unwrap();
        }
        m
    }

    /// Cylinder r = 5 cm, h = 20 cm, 2.1 kg, COM off the origin, axes tilted: a joint's distal part.
    fn distal_part() -> RigidBody<f64> {
        let (m, r, h) = (2.1, 0.05, 0.2);
        let axial = 0.5 * m * r * r;
        let transverse = m * (3.0 * r * r + h * h) / 12.0;
        body(m, [0.0, -0.015, 0.12], [transverse, transverse, axial], &rotation([1.0, 0.2, 0.0, 0.1]))
    }

    fn proximal_part() -> RigidBody<f64> {
        body(0.9, [0.0, 0.0, 0.04], [1.1e-3, 1.0e-3, 6.0e-4], &rotation([1.0, 0.0, 0.0, 0.0]))
    }

    fn link_part() -> RigidBody<f64> {
        // 0.3 m tube along x, 0.7 kg.
        body(0.7, [0.15, 0.0, 0.02], [2.0e-4, 5.3e-3, 5.3e-3], &rotation([1.0, 0.0, 0.05, 0.0]))
    }

    /// Joint unit (with elasticity and bounds), link unit (with bounds) and one alternative output.
    fn realistic() -> ModuleData<f64> {
        module(std::vec![joint(proximal_part(), distal_part(), 0.1), link(link_part(), 0.1)], 1)
    }

    fn problems<S: Copy + Into<f64>>(data: &ModuleData<S>, m: Option<usize>) -> Vec<Problem> {
        let mut v = Vec::new();
        validate_module(data, m, &mut |p| v.push(p));
        v
    }

    fn only(v: Vec<Problem>) -> Problem {
        assert_eq!(v.len(), 1, "expected exactly one problem, got {v:#?}");
        v[0]
    }

    fn joint_mut(
        m: &mut ModuleData<f64>,
    ) -> (&mut JointUnit<f64>, &mut JointLimits<f64>, &mut Elasticity<f64>, &mut JointBounds<f64>) {
        match &mut m.units[0] {
            Unit::Joint { unit, limits, elastic: Some(e), bounds: Some(b), .. } => (unit, limits, e, b),
            _ => unreachable!(),
        }
    }

    // ---- every number with its field path (independent statement of the naming scheme) ---------

    type SetValue = fn(&mut ModuleData<f64>, f64);
    type Mutate = fn(&mut ModuleData<f64>);
    type Visitor<'a> = dyn FnMut(Option<usize>, &'static str, &mut f64) + 'a;

    macro_rules! visit_body {
        ($f:ident, $u:expr, $p:literal, $b:expr) => {{
            let b = $b;
            $f($u, concat!($p, ".mass"), &mut b.mass);
            for c in b.com.iter_mut() {
                $f($u, concat!($p, ".com"), c);
            }
            $f($u, concat!($p, ".inertia.xx"), &mut b.inertia.xx);
            $f($u, concat!($p, ".inertia.yy"), &mut b.inertia.yy);
            $f($u, concat!($p, ".inertia.zz"), &mut b.inertia.zz);
            $f($u, concat!($p, ".inertia.xy"), &mut b.inertia.xy);
            $f($u, concat!($p, ".inertia.xz"), &mut b.inertia.xz);
            $f($u, concat!($p, ".inertia.yz"), &mut b.inertia.yz);
        }};
    }
    macro_rules! visit_bound {
        ($f:ident, $u:expr, $name:expr, $b:expr) => {{
            let b = $b;
            $f($u, $name, &mut b.lo);
            $f($u, $name, &mut b.hi);
        }};
    }
    macro_rules! visit_body_bounds {
        ($f:ident, $u:expr, $p:literal, $b:expr) => {{
            let b = $b;
            visit_bound!($f, $u, concat!($p, ".mass"), &mut b.mass);
            for c in b.com.iter_mut() {
                visit_bound!($f, $u, concat!($p, ".com"), c);
            }
            visit_bound!($f, $u, concat!($p, ".inertia.xx"), &mut b.inertia.xx);
            visit_bound!($f, $u, concat!($p, ".inertia.yy"), &mut b.inertia.yy);
            visit_bound!($f, $u, concat!($p, ".inertia.zz"), &mut b.inertia.zz);
            visit_bound!($f, $u, concat!($p, ".inertia.xy"), &mut b.inertia.xy);
            visit_bound!($f, $u, concat!($p, ".inertia.xz"), &mut b.inertia.xz);
            visit_bound!($f, $u, concat!($p, ".inertia.yz"), &mut b.inertia.yz);
        }};
    }
    macro_rules! visit_link_kinematics {
        ($f:ident, $u:expr, $p:literal, $k:expr) => {{
            let k = $k;
            $f($u, concat!($p, ".a"), &mut k.a);
            $f($u, concat!($p, ".alpha"), &mut k.alpha);
            $f($u, concat!($p, ".p"), &mut k.p);
            $f($u, concat!($p, ".n"), &mut k.n);
            $f($u, concat!($p, ".delta_in"), &mut k.delta_in);
            $f($u, concat!($p, ".delta_out"), &mut k.delta_out);
        }};
    }

    /// Calls `f(unit, field, number)` for every number of the module.
    fn visit(m: &mut ModuleData<f64>, f: &mut Visitor<'_>) {
        for (i, u) in m.units.iter_mut().enumerate() {
            let u_ = Some(i);
            match u {
                Unit::Joint { unit, limits, elastic, bounds, stop } => {
                    f(u_, "stop.damping", &mut stop.damping);
                    if let Hold::Servo { kp, kd, .. } = &mut stop.hold {
                        f(u_, "stop.hold.kp", kp);
                        f(u_, "stop.hold.kd", kd);
                    }
                    for (name, v) in ["proximal.a", "proximal.alpha", "proximal.p", "proximal.n", "proximal.delta"]
                        .into_iter()
                        .zip([
                            &mut unit.proximal.a,
                            &mut unit.proximal.alpha,
                            &mut unit.proximal.p,
                            &mut unit.proximal.n,
                            &mut unit.proximal.delta,
                        ])
                    {
                        f(u_, name, v);
                    }
                    f(u_, "delta_j", &mut unit.delta_j);
                    for (name, v) in
                        ["distal.a", "distal.alpha", "distal.p", "distal.n", "distal.delta"].into_iter().zip([
                            &mut unit.distal.a,
                            &mut unit.distal.alpha,
                            &mut unit.distal.p,
                            &mut unit.distal.n,
                            &mut unit.distal.delta,
                        ])
                    {
                        f(u_, name, v);
                    }
                    visit_body!(f, u_, "proximal_body", &mut unit.proximal_body);
                    visit_body!(f, u_, "distal_body", &mut unit.distal_body);
                    let d = &mut unit.drive;
                    f(u_, "drive.gear_ratio", &mut d.gear_ratio);
                    f(u_, "drive.torque_constant", &mut d.torque_constant);
                    f(u_, "drive.rotor_inertia", &mut d.rotor_inertia);
                    f(u_, "drive.viscous", &mut d.viscous);
                    f(u_, "drive.coulomb", &mut d.coulomb);
                    f(u_, "limits.position_min", &mut limits.position_min);
                    f(u_, "limits.position_max", &mut limits.position_max);
                    f(u_, "limits.velocity_max", &mut limits.velocity_max);
                    f(u_, "limits.torque_max", &mut limits.torque_max);
                    f(u_, "limits.current_max", &mut limits.current_max);
                    if let Some(e) = elastic {
                        f(u_, "elastic.stiffness", &mut e.stiffness);
                        f(u_, "elastic.link_damping", &mut e.link_damping);
                    }
                    if let Some(b) = bounds {
                        visit_body_bounds!(f, u_, "bounds.proximal_body", &mut b.proximal_body);
                        visit_body_bounds!(f, u_, "bounds.distal_body", &mut b.distal_body);
                        visit_bound!(f, u_, "bounds.drive.viscous", &mut b.drive.viscous);
                        visit_bound!(f, u_, "bounds.drive.coulomb", &mut b.drive.coulomb);
                        visit_bound!(f, u_, "bounds.drive.rotor_inertia", &mut b.drive.rotor_inertia);
                    }
                }
                Unit::Link { unit, bounds } => {
                    visit_link_kinematics!(f, u_, "kinematics", &mut unit.kinematics);
                    visit_body!(f, u_, "body", &mut unit.body);
                    if let Some(b) = bounds {
                        visit_body_bounds!(f, u_, "bounds.body", b);
                    }
                }
            }
        }
        for (i, k) in m.alt_outputs.iter_mut().enumerate() {
            match i {
                0 => visit_link_kinematics!(f, None, "alt_outputs[0]", k),
                1 => visit_link_kinematics!(f, None, "alt_outputs[1]", k),
                _ => visit_link_kinematics!(f, None, "alt_outputs[2]", k),
            }
        }
    }

    fn count_numbers(m: &ModuleData<f64>) -> usize {
        let mut m = m.clone();
        let mut n = 0;
        visit(&mut m, &mut |_, _, _| n += 1);
        n
    }

    fn set_number(m: &mut ModuleData<f64>, k: usize, value: f64) -> (Option<usize>, &'static str) {
        let mut i = 0;
        let mut hit = None;
        visit(m, &mut |u, name, v| {
            if i == k {
                *v = value;
                hit = Some((u, name));
            }
            i += 1;
        });
        hit.unwrap()
    }

    fn assert_problem(p: Problem, kind: ProblemKind, module: Option<usize>, unit: Option<usize>, field: &str) {
        assert_eq!((p.kind, p.module, p.unit, p.field), (kind, module, unit, field), "{p:?}");
    }

    // ---- clean data -----------------------------------------------------------------------------

    #[test]
    fn realistic_joint_module_is_clean_in_f64_and_as_decoded_f32_record() {
        let m = realistic();
        assert_eq!(problems(&m, Some(0)), []);
        assert!(is_valid(&m));
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&m.to_f32(), &mut buf).unwrap();
        let record = decode(&buf[..n]).unwrap();
        assert_eq!(problems(&record, Some(0)), []);
        assert_eq!(problems(&record.to_f64(), Some(0)), []);
    }

    #[test]
    fn fictitious_zero_mass_zero_inertia_unit_is_valid() {
        // §2.6.2: unit B of a two-axis module, all kinematics and mass properties zero, but a real
        // drive and limits.
        let mut u = joint(RigidBody::default(), RigidBody::default(), 0.0);
        if let Unit::Joint { unit, .. } = &mut u {
            unit.proximal = PartKinematics::default();
            unit.distal = PartKinematics::default();
        }
        let m = module(std::vec![joint(RigidBody::default(), distal_part(), 0.1), u], 0);
        assert_eq!(problems(&m, None), []);
        assert_eq!(problems(&m.to_f32(), None), []);
    }

    // ---- one test per ProblemKind -------------------------------------------------------------

    #[test]
    fn non_finite_numbers_are_non_finite_with_module_unit_and_field() {
        let mut m = realistic();
        joint_mut(&mut m).0.distal_body.inertia.xy = f64::NAN;
        let p = only(problems(&m, Some(2)));
        assert_problem(p, ProblemKind::NonFinite, Some(2), Some(0), "distal_body.inertia.xy");
        assert!(p.value.is_nan());

        let mut m = realistic();
        if let Unit::Link { unit, .. } = &mut m.units[1] {
            unit.kinematics.alpha = f64::INFINITY;
        }
        let p = only(problems(&m, Some(2)));
        assert_problem(p, ProblemKind::NonFinite, Some(2), Some(1), "kinematics.alpha");
        assert_eq!(p.value, f64::INFINITY);

        let mut m = realistic();
        m.alt_outputs[0].p = f64::NEG_INFINITY;
        assert_problem(only(problems(&m, Some(2))), ProblemKind::NonFinite, Some(2), None, "alt_outputs[0].p");

        let mut m = realistic();
        joint_mut(&mut m).3.distal_body.com[2].hi = f64::NAN;
        assert_problem(only(problems(&m, Some(2))), ProblemKind::NonFinite, Some(2), Some(0), "bounds.distal_body.com");
    }

    #[test]
    fn nan_everywhere_gives_exactly_one_non_finite_problem_per_number_with_its_field() {
        let m = realistic().map(&|_| f64::NAN);
        let got = problems(&m, Some(1));
        assert!(
            got.iter().all(|p| p.kind == ProblemKind::NonFinite && p.value.is_nan() && p.module == Some(1)),
            "{got:#?}"
        );
        let mut got: Vec<_> = got.iter().map(|p| (p.unit, p.field)).collect();
        let mut want = Vec::new();
        visit(&mut m.clone(), &mut |u, name, _| want.push((u, name)));
        got.sort();
        want.sort();
        assert_eq!(got, want);
        // Same with infinities, and in f32.
        let m = realistic().map(&|_| f32::INFINITY);
        let got = problems(&m, None);
        assert_eq!(got.len(), count_numbers(&realistic()));
        assert!(got.iter().all(|p| p.kind == ProblemKind::NonFinite));
    }

    #[test]
    fn negative_nominal_mass_is_negative_mass() {
        let mut m = realistic();
        joint_mut(&mut m).0.proximal_body.mass = -1.0;
        // Bounds of the same body would flag the nominal as outside; drop them to see the one check.
        if let Unit::Joint { bounds, .. } = &mut m.units[0] {
            *bounds = None;
        }
        let p = only(problems(&m, Some(3)));
        assert_problem(p, ProblemKind::NegativeMass, Some(3), Some(0), "proximal_body.mass");
        assert_eq!(p.value, -1.0);
        // Link unit body too.
        let mut m = realistic();
        if let Unit::Link { unit, bounds } = &mut m.units[1] {
            unit.body.mass = -0.1;
            *bounds = None;
        }
        assert_problem(only(problems(&m, None)), ProblemKind::NegativeMass, None, Some(1), "body.mass");
    }

    #[test]
    fn negative_lower_mass_bound_is_negative_mass() {
        let mut m = realistic();
        joint_mut(&mut m).3.distal_body.mass.lo = -0.5;
        let p = only(problems(&m, Some(0)));
        assert_problem(p, ProblemKind::NegativeMass, Some(0), Some(0), "bounds.distal_body.mass");
        assert_eq!(p.value, -0.5);
    }

    #[test]
    fn zero_or_negative_gear_ratio_torque_constant_stiffness_and_limits_are_not_positive() {
        let cases: [(&str, SetValue); 6] = [
            ("drive.gear_ratio", |m, v| joint_mut(m).0.drive.gear_ratio = v),
            ("drive.torque_constant", |m, v| joint_mut(m).0.drive.torque_constant = v),
            ("elastic.stiffness", |m, v| joint_mut(m).2.stiffness = v),
            ("limits.velocity_max", |m, v| joint_mut(m).1.velocity_max = v),
            ("limits.torque_max", |m, v| joint_mut(m).1.torque_max = v),
            ("limits.current_max", |m, v| joint_mut(m).1.current_max = v),
        ];
        for (field, set) in cases {
            for v in [0.0, -0.0, -3.0] {
                let mut m = realistic();
                set(&mut m, v);
                let p = only(problems(&m, Some(5)));
                assert_problem(p, ProblemKind::NotPositive, Some(5), Some(0), field);
                assert_eq!(p.value, v);
            }
        }
    }

    #[test]
    fn negative_friction_rotor_inertia_damping_and_their_lower_bounds_are_negative() {
        let cases: [(&str, Mutate); 7] = [
            // Nominal negative, bound [0, …] so that the bound itself stays valid.
            ("drive.viscous", |m| {
                let (u, _, _, b) = joint_mut(m);
                u.drive.viscous = -0.1;
                b.drive.viscous = Bound { lo: 0.0, hi: 2.0 };
            }),
            ("drive.coulomb", |m| {
                let (u, _, _, b) = joint_mut(m);
                u.drive.coulomb = -0.1;
                b.drive.coulomb = Bound { lo: 0.0, hi: 2.0 };
            }),
            ("drive.rotor_inertia", |m| {
                let (u, _, _, b) = joint_mut(m);
                u.drive.rotor_inertia = -1e-6;
                b.drive.rotor_inertia = Bound { lo: 0.0, hi: 1.0 };
            }),
            ("elastic.link_damping", |m| joint_mut(m).2.link_damping = -0.1),
            ("bounds.drive.viscous", |m| joint_mut(m).3.drive.viscous.lo = -0.1),
            ("bounds.drive.coulomb", |m| joint_mut(m).3.drive.coulomb.lo = -0.1),
            ("bounds.drive.rotor_inertia", |m| joint_mut(m).3.drive.rotor_inertia.lo = -0.1),
        ];
        for (field, set) in cases {
            let mut m = realistic();
            set(&mut m);
            let got = problems(&m, Some(1));
            let negative: Vec<_> = got.iter().filter(|p| p.kind == ProblemKind::Negative).copied().collect();
            let p = only(negative);
            assert_problem(p, ProblemKind::Negative, Some(1), Some(0), field);
            assert!(p.value < 0.0);
            // A negative nominal outside a [0, …] bound is additionally outside its bound; nothing else.
            assert!(
                got.iter().all(|p| matches!(p.kind, ProblemKind::Negative | ProblemKind::NominalOutsideBounds { .. })),
                "{got:#?}"
            );
        }
    }

    #[test]
    fn check_symmetric_reports_each_asymmetric_pair_and_accepts_symmetric_tensors() {
        let good = [[0.02, -1e-4, 3e-4], [-1e-4, 0.03, 0.0], [3e-4, 0.0, 0.01]];
        let mut v = Vec::new();
        check_symmetric(&good, Some(4), Some(1), "distal_body.inertia", &mut |p| v.push(p));
        assert_eq!(v, []);
        // f32 rounding of one side only stays within tolerance.
        let mut rounded = good;
        rounded[2][0] = (good[2][0] as f32) as f64;
        check_symmetric(&rounded, Some(4), Some(1), "distal_body.inertia", &mut |p| v.push(p));
        assert_eq!(v, []);

        let mut bad = good;
        bad[2][0] = -3e-4; // sign typo in the lower triangle
        check_symmetric(&bad, Some(4), Some(1), "distal_body.inertia", &mut |p| v.push(p));
        let p = only(v);
        assert_problem(p, ProblemKind::InertiaNotSymmetric { other: -3e-4 }, Some(4), Some(1), "distal_body.inertia");
        assert_eq!(p.value, 3e-4);

        let mut v = Vec::new();
        let mut nan = good;
        nan[1][0] = f64::NAN;
        check_symmetric(&nan, None, None, "body.inertia", &mut |p| v.push(p));
        assert_problem(only(v), ProblemKind::NonFinite, None, None, "body.inertia");
    }

    #[test]
    fn tensor_positive_at_origin_but_not_about_com_is_not_positive_semidefinite() {
        // I_o = diag(0.01, 0.01, 0.001) is positive definite, but 2 kg at x = 0.1 m carries
        // m(|c|²1 − ccᵀ) = diag(0, 0.02, 0.02): I_c = diag(0.01, −0.01, −0.019).
        let mut m = realistic();
        if let Unit::Joint { unit, bounds, .. } = &mut m.units[0] {
            unit.distal_body = RigidBody {
                mass: 2.0,
                com: [0.1, 0.0, 0.0],
                inertia: Inertia { xx: 0.01, yy: 0.01, zz: 0.001, xy: 0.0, xz: 0.0, yz: 0.0 },
            };
            *bounds = None;
        }
        let p = only(problems(&m, Some(0)));
        assert_problem(p, ProblemKind::InertiaNotPositiveSemidefinite, Some(0), Some(0), "distal_body.inertia");
        assert!((p.value + 0.019).abs() < 1e-12, "{}", p.value);
    }

    #[test]
    fn principal_moments_violating_triangle_inequality_are_reported_with_deficit() {
        // Principal moments (0.01, 0.002, 0.002) about the COM: positive, but 0.002 + 0.002 < 0.01.
        let r = rotation([0.9, 0.3, -0.2, 0.4]);
        let b = body(1.5, [0.02, -0.03, 0.1], [0.002, 0.01, 0.002], &r);
        let mut m = realistic();
        if let Unit::Link { unit, bounds } = &mut m.units[1] {
            unit.body = b;
            *bounds = None;
        }
        let p = only(problems(&m, Some(6)));
        assert_problem(p, ProblemKind::TriangleInequality, Some(6), Some(1), "body.inertia");
        assert!((p.value - 0.006).abs() < 1e-12, "{}", p.value);
        // At the limit (a flat plate, 0.004 + 0.006 = 0.01) it is valid.
        if let Unit::Link { unit, .. } = &mut m.units[1] {
            unit.body = body(1.5, [0.02, -0.03, 0.1], [0.004, 0.01, 0.006], &r);
        }
        assert_eq!(problems(&m, Some(6)), []);
        assert_eq!(problems(&m.to_f32(), Some(6)), []);
    }

    #[test]
    fn inverted_bound_is_bounds_inverted() {
        let mut m = realistic();
        joint_mut(&mut m).3.proximal_body.com[1] = Bound { lo: 0.2, hi: 0.1 };
        let p = only(problems(&m, Some(0)));
        assert_problem(
            p,
            ProblemKind::BoundsInverted { lo: 0.2, hi: 0.1 },
            Some(0),
            Some(0),
            "bounds.proximal_body.com",
        );
        assert_eq!(p.value, 0.2);
    }

    #[test]
    fn nominal_outside_bound_is_reported_but_rounding_at_the_edge_is_not() {
        let mut m = realistic();
        // The inertia bounds are about the COM: the nominal they are checked against is I_c.
        let xx = joint_mut(&mut m).0.distal_body.inertia_about_com().xx;
        joint_mut(&mut m).3.distal_body.inertia.xx = Bound { lo: 1.2 * xx, hi: 1.5 * xx };
        let p = only(problems(&m, Some(0)));
        assert_problem(
            p,
            ProblemKind::NominalOutsideBounds { lo: 1.2 * xx, hi: 1.5 * xx },
            Some(0),
            Some(0),
            "bounds.distal_body.inertia.xx",
        );
        assert_eq!(p.value, xx);
        // A bound that ends a few f32 ulps short of the nominal is accepted.
        let mut m = realistic();
        let v = joint_mut(&mut m).0.drive.coulomb;
        joint_mut(&mut m).3.drive.coulomb = Bound { lo: 0.5 * v, hi: v * (1.0 - 3e-7) };
        assert_eq!(problems(&m, Some(0)), []);
        joint_mut(&mut m).3.drive.coulomb = Bound { lo: 0.5 * v, hi: v * (1.0 - 1e-3) };
        assert_problem(
            only(problems(&m, Some(0))),
            ProblemKind::NominalOutsideBounds { lo: 0.5 * v, hi: v * (1.0 - 1e-3) },
            Some(0),
            Some(0),
            "bounds.drive.coulomb",
        );
    }

    #[test]
    fn equal_or_reversed_position_limits_are_joint_limits_inverted() {
        for (min, max) in [(1.0, 1.0), (1.0, -1.0)] {
            let mut m = realistic();
            let l = joint_mut(&mut m).1;
            l.position_min = min;
            l.position_max = max;
            let p = only(problems(&m, Some(7)));
            assert_problem(p, ProblemKind::JointLimitsInverted { min, max }, Some(7), Some(0), "limits.position_min");
        }
    }

    fn encoded() -> ([u8; MAX_RECORD_LEN], usize) {
        let mut buf = [0u8; MAX_RECORD_LEN];
        let n = encode(&realistic().to_f32(), &mut buf).unwrap();
        (buf, n)
    }

    #[test]
    fn unknown_record_version_is_unknown_record_version() {
        let (mut buf, n) = encoded();
        buf[0] = 7;
        let e = decode(&buf[..n]).unwrap_err();
        let p = decode_problem(e, Some(2));
        assert_problem(p, ProblemKind::UnknownRecordVersion { version: 7 }, Some(2), None, "record.version");
        assert_eq!(p.value, 7.0);
    }

    #[test]
    fn every_other_decode_error_is_corrupt_record() {
        let (buf, n) = encoded();
        let mut crc = buf;
        crc[20] ^= 0x01;
        let mut payload = buf;
        payload[3] = 0xff; // identity.type_id varint, now unterminated garbage → re-seal the CRC
        payload[4] = 0xff;
        payload[5] = 0xff;
        payload[6] = 0xff;
        let c = RECORD_CRC.checksum(&payload[..n - 4]);
        payload[n - 4..n].copy_from_slice(&c.to_le_bytes());
        // One extra payload byte, length and CRC fixed up.
        let mut trailing = buf;
        trailing.copy_within(n - 4..n, n - 3);
        trailing[n - 4] = 0;
        let len = (n - 7 + 1) as u16;
        trailing[1..3].copy_from_slice(&len.to_le_bytes());
        let c = RECORD_CRC.checksum(&trailing[..n - 3]);
        trailing[n - 3..n + 1].copy_from_slice(&c.to_le_bytes());

        let cases: [(&[u8], &str); 5] = [
            (&buf[..3], "record.length"),
            (&buf[..n - 1], "record.length"),
            (&crc[..n], "record.crc"),
            (&payload[..n], "record.payload"),
            (&trailing[..n + 1], "record.payload"),
        ];
        let mut seen = Vec::new();
        for (bytes, field) in cases {
            let e = decode(bytes).unwrap_err();
            seen.push(core::mem::discriminant(&e));
            assert_problem(decode_problem(e, Some(9)), ProblemKind::CorruptRecord, Some(9), None, field);
        }
        seen.dedup();
        assert_eq!(seen.len(), 5, "all five non-version DecodeErrors exercised");
    }

    #[test]
    fn connector_beyond_alt_outputs_is_missing_connector() {
        let m = realistic(); // connectors 0 and 1
        let mut v = Vec::new();
        for c in 0..2 {
            validate_connector(&m, c, Some(3), &mut |p| v.push(p));
        }
        assert_eq!(v, []);
        validate_connector(&m, 2, Some(3), &mut |p| v.push(p));
        let p = only(v);
        assert_problem(p, ProblemKind::MissingConnector { requested: 2, available: 2 }, Some(3), None, "alt_outputs");
        assert_eq!(p.value, 2.0);
    }

    #[test]
    fn alt_outputs_after_a_joint_unit_need_a_link_unit() {
        let m = module(std::vec![joint(proximal_part(), distal_part(), 0.1)], 2);
        let p = only(problems(&m, Some(1)));
        assert_problem(p, ProblemKind::AltOutputsNeedLinkUnit, Some(1), None, "alt_outputs");
        assert_eq!(p.value, 2.0);
        // Without the alternative outputs the same module is clean.
        assert_eq!(problems(&module(std::vec![joint(proximal_part(), distal_part(), 0.1)], 0), Some(1)), []);
    }

    #[test]
    fn module_without_units_is_no_units() {
        let p = only(problems(&module(std::vec![], 0), Some(4)));
        assert_problem(p, ProblemKind::NoUnits, Some(4), None, "units");
        // With alternative outputs there is no last link unit either.
        let got = problems(&module(std::vec![], 1), Some(4));
        let kinds: Vec<_> = got.iter().map(|p| p.kind).collect();
        assert_eq!(kinds, [ProblemKind::NoUnits, ProblemKind::AltOutputsNeedLinkUnit]);
    }

    // ---- reporting ------------------------------------------------------------------------------

    #[test]
    fn every_problem_is_reported_not_just_the_first() {
        let mut m = realistic();
        joint_mut(&mut m).0.drive.gear_ratio = 0.0;
        joint_mut(&mut m).1.current_max = f64::NAN;
        if let Unit::Link { unit, .. } = &mut m.units[1] {
            unit.kinematics.a = f64::NAN;
        }
        m.units.swap(0, 1); // joint last: alt_outputs now invalid too
        let got: Vec<_> = problems(&m, Some(0)).iter().map(|p| (p.unit, p.field, p.kind)).collect();
        assert_eq!(
            got,
            [
                (Some(0), "kinematics.a", ProblemKind::NonFinite),
                (Some(1), "drive.gear_ratio", ProblemKind::NotPositive),
                (Some(1), "limits.current_max", ProblemKind::NonFinite),
                (None, "alt_outputs", ProblemKind::AltOutputsNeedLinkUnit),
            ]
        );
        assert!(!is_valid(&m));
    }

    #[test]
    fn display_names_module_unit_field_value_and_kind() {
        let p = Problem {
            module: Some(3),
            unit: Some(1),
            field: "distal_body.mass",
            value: -1.0,
            kind: ProblemKind::NegativeMass,
        };
        assert_eq!(p.to_string(), "module 3, unit 1, distal_body.mass = -1: mass is negative");
        let p = Problem {
            module: None,
            unit: None,
            field: "alt_outputs",
            value: 4.0,
            kind: ProblemKind::MissingConnector { requested: 4, available: 2 },
        };
        assert_eq!(p.to_string(), "alt_outputs = 4: connector 4 requested, the module has 2");
    }

    #[test]
    fn degenerate_bodies_far_from_the_origin_survive_f32_rounding() {
        // Point mass (I_c = 0), thin rod (0, I, I) and flat plate (a, b, a + b), 1 m from the
        // origin: the Steiner term dominates I_o, so f32 rounding of I_o moves I_c by far more
        // than its own size. None of them may be flagged.
        let r = rotation([0.8, 0.1, -0.4, 0.3]);
        for moments in [[0.0, 0.0, 0.0], [0.0, 0.02, 0.02], [1e-3, 4e-3, 5e-3]] {
            let b = body(3.0, [0.6, -0.7, 0.38], moments, &r);
            let m = module(std::vec![link(b, 0.0)], 0);
            assert_eq!(problems(&m, None), [], "{moments:?}");
            assert_eq!(problems(&m.to_f32(), None), [], "{moments:?}");
        }
    }

    #[test]
    fn closed_form_eigenvalues_match_known_spectra() {
        let r = rotation([0.3, -0.5, 0.7, 0.1]);
        for (l, rot) in [
            ([3.0, 2.0, 1.0], true),
            ([1.0, 1.0, 1.0], true),
            ([2.0, 2.0, -1.0], true),
            ([5.0, 0.0, 0.0], true),
            ([0.0, 0.0, 0.0], false),
            ([1e-9, 4e-3, 7.0], true),
            ([-1.0, 2.0, 0.5], false),
        ] {
            let d = [[l[0], 0.0, 0.0], [0.0, l[1], 0.0], [0.0, 0.0, l[2]]];
            let a = if rot { mul(&mul(&r, &d), &transpose(&r)) } else { d };
            let mut want = l;
            want.sort_by(|a, b| b.partial_cmp(a).unwrap());
            let got = symmetric_eigenvalues(&a).unwrap();
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-9 * (1.0 + w.abs()), "{l:?}: got {got:?}");
            }
        }
        assert_eq!(symmetric_eigenvalues(&[[f64::NAN; 3]; 3]), None);
        let big = symmetric_eigenvalues(&[[1e300, 1e300, 0.0], [1e300, 1e300, 0.0], [0.0, 0.0, 0.0]]).unwrap();
        assert!(big.iter().all(|v| v.is_finite()), "{big:?}");
    }

    #[test]
    fn huge_finite_values_whose_com_shift_overflows_are_non_finite_tensor() {
        let mut m = realistic();
        if let Unit::Link { unit, bounds } = &mut m.units[1] {
            unit.body.mass = 1e300;
            unit.body.com = [1e10, 0.0, 0.0];
            *bounds = None;
        }
        let p = only(problems(&m, None));
        assert_problem(p, ProblemKind::NonFinite, None, Some(1), "body.inertia");
    }

    // ---- properties ---------------------------------------------------------------------------

    fn valid_body() -> impl Strategy<Value = RigidBody<f64>> {
        let second_moment = || prop_oneof![1 => Just(0.0), 4 => 0.0..0.05f64];
        (
            prop_oneof![1 => Just(0.0), 6 => 0.0..20.0f64],
            [-0.5..0.5f64, -0.5..0.5f64, -0.5..0.5f64],
            [second_moment(), second_moment(), second_moment()],
            [-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64],
        )
            .prop_map(|(m, c, s, q)| {
                // Principal moments λ_i = σ_j + σ_k from second moments σ ≥ 0 satisfy the triangle
                // inequality (with equality for planar bodies, σ = 0).
                body(m, c, [s[1] + s[2], s[0] + s[2], s[0] + s[1]], &rotation(q))
            })
    }

    fn valid_module() -> impl Strategy<Value = ModuleData<f64>> {
        (valid_body(), valid_body(), valid_body(), prop_oneof![1 => Just(0.0), 3 => 0.0..0.5f64])
            .prop_map(|(p, d, l, f)| module(std::vec![joint(p, d, f), link(l, f)], 1))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        #[test]
        fn random_physically_valid_bodies_validate_clean_in_f64_and_after_f32_rounding(m in valid_module()) {
            prop_assert_eq!(problems(&m, None), []);
            prop_assert_eq!(problems(&m.to_f32(), None), []);
        }

        #[test]
        fn one_non_finite_number_yields_exactly_one_non_finite_problem_naming_it(
            m in valid_module(),
            k in 0usize..10_000,
            bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        ) {
            let mut m = m;
            let k = k % count_numbers(&m);
            let (unit, field) = set_number(&mut m, k, bad);
            let got = problems(&m, Some(8));
            prop_assert_eq!(got.len(), 1, "{} {:?}: {:#?}", field, unit, got);
            let p = got[0];
            prop_assert_eq!((p.kind, p.module, p.unit, p.field), (ProblemKind::NonFinite, Some(8), unit, field));
            prop_assert!(p.value.is_nan() == bad.is_nan());
            // The f32 record says the same.
            let got32 = problems(&m.to_f32(), Some(8));
            prop_assert_eq!(got32.len(), 1);
            prop_assert_eq!((got32[0].kind, got32[0].unit, got32[0].field), (ProblemKind::NonFinite, unit, field));
        }

        #[test]
        fn validation_is_total_and_reports_every_non_finite_input(
            bits in proptest::collection::vec(proptest::num::f64::ANY, 200),
            connector in 0usize..10,
        ) {
            let mut m = realistic();
            let mut i = 0;
            let mut non_finite = 0;
            visit(&mut m, &mut |_, _, v| {
                *v = bits[i % bits.len()];
                non_finite += usize::from(!v.is_finite());
                i += 1;
            });
            let got = problems(&m, None);
            let reported = got.iter().filter(|p| p.kind == ProblemKind::NonFinite && !p.field.ends_with(".inertia")).count();
            prop_assert_eq!(reported, non_finite);
            let _ = is_valid(&m.to_f32());
            validate_connector(&m, connector, None, &mut |_| {});
        }
    }
}

/// The stop reaction's fields (record version 2).
#[cfg(test)]
mod stop_tests {
    use super::*;
    use crate::module_data::*;
    use std::vec::Vec;

    fn joint_module(stop: StopReaction<f32>) -> ModuleData<f32> {
        let mut unit = JointUnit::<f32>::default();
        unit.drive.gear_ratio = 100.0;
        unit.drive.torque_constant = 0.05;
        let limits = JointLimits {
            position_min: -1.0,
            position_max: 1.0,
            velocity_max: 1.0,
            torque_max: 10.0,
            current_max: 2.0,
        };
        let mut m = ModuleData {
            identity: Identity::default(),
            units: heapless::Vec::new(),
            alt_outputs: heapless::Vec::new(),
        };
        m.units.push(Unit::Joint { unit, limits, elastic: None, bounds: None, stop }).unwrap();
        m
    }

    fn problems(stop: StopReaction<f32>) -> Vec<(&'static str, f64, ProblemKind)> {
        let mut v = Vec::new();
        validate_module(&joint_module(stop), Some(2), &mut |p| {
            assert_eq!((p.module, p.unit), (Some(2), Some(0)));
            v.push((p.field, p.value, p.kind))
        });
        v
    }

    fn servo(kp: f32, kd: f32, time_ms: u16) -> Hold<f32> {
        Hold::Servo { kp, kd, time_ms }
    }

    #[test]
    fn valid_stop_reactions_pass() {
        for stop in [
            StopReaction::default(),
            StopReaction { decelerate_ms: 100, damping: 2.0, hold: Hold::Brake },
            StopReaction { decelerate_ms: 0, damping: 0.0, hold: servo(200.0, 0.0, 1) },
            StopReaction { decelerate_ms: MAX_DECELERATE_MS, damping: 0.5, hold: servo(1.0, 3.0, MAX_HOLD_MS) },
        ] {
            assert_eq!(problems(stop), [], "{stop:?}");
        }
    }

    #[test]
    fn bad_stop_reaction_fields_are_reported_with_field_and_value() {
        let p = |decelerate_ms, damping, hold| problems(StopReaction { decelerate_ms, damping, hold });
        let max_d = ProblemKind::AboveMaximum { max: MAX_DECELERATE_MS as f64 };
        assert_eq!(p(2001, 1.0, Hold::Brake), [("stop.decelerate_ms", 2001.0, max_d)]);
        assert_eq!(p(10, 0.0, Hold::Brake), [("stop.damping", 0.0, ProblemKind::NotPositive)]);
        assert_eq!(p(0, -1.0, Hold::Brake), [("stop.damping", -1.0, ProblemKind::Negative)]);
        assert_eq!(p(0, f32::INFINITY, Hold::Brake), [("stop.damping", f64::INFINITY, ProblemKind::NonFinite)]);
        assert_eq!(p(0, 0.0, servo(0.0, 1.0, 10)), [("stop.hold.kp", 0.0, ProblemKind::NotPositive)]);
        assert_eq!(p(0, 0.0, servo(1.0, -2.0, 10)), [("stop.hold.kd", -2.0, ProblemKind::Negative)]);
        assert_eq!(p(0, 0.0, servo(1.0, 1.0, 0)), [("stop.hold.time_ms", 0.0, ProblemKind::NotPositive)]);
        let max_t = ProblemKind::AboveMaximum { max: MAX_HOLD_MS as f64 };
        assert_eq!(p(0, 0.0, servo(1.0, 1.0, 60_001)), [("stop.hold.time_ms", 60_001.0, max_t)]);
        let nan = p(0, 0.0, servo(f32::NAN, f32::NAN, 5));
        assert_eq!(
            nan.iter().map(|x| (x.0, x.2)).collect::<Vec<_>>(),
            [("stop.hold.kp", ProblemKind::NonFinite), ("stop.hold.kd", ProblemKind::NonFinite)]
        );
        // The message names field and value.
        let mut shown = std::string::String::new();
        validate_module(
            &joint_module(StopReaction { decelerate_ms: 0, damping: 0.0, hold: servo(1.0, 1.0, 0) }),
            None,
            &mut |p| shown = std::format!("{p}"),
        );
        assert_eq!(shown, "unit 0, stop.hold.time_ms = 0: must be positive");
    }
}
