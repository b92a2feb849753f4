//! Module catalogs and assemblies as human-editable TOML files, and the built-in ones (issue 2,
//! item 7). A *catalog* is a set of module types with their module data (thesis Tab. 2.1, 2.2 and
//! 3.1, see [`protocol::module_data`]) plus named assemblies; an *assembly* is an ordered list of
//! module types with serial numbers and the output connector each one uses. Resolving an assembly
//! gives the synthesis input, `Vec<`[`ModuleInstance`]`>`.
//!
//! Every function here is total: malformed text, unknown names and physically impossible data are
//! reported as [`CatalogError`] / [`Problem`]s naming the file, the assembly, the module (index and
//! type), the unit, the field and the value. Validation collects *every* problem, it does not stop at
//! the first.
//!
//! Entry points: [`parse_catalog`], [`parse_assembly`], [`load_assembly`] (used by `modrob model`
//! and `modrob urdf`), [`builtin_catalogs`], [`builtin_assemblies`] (`modrob assemblies`),
//! [`validate_catalog`], [`validate_assembly`] and [`validate_files`] (`modrob validate`). Module
//! data checks are [`protocol::validate`]'s; this module adds what only a file or an assembly can
//! get wrong (a non-symmetric 3×3 tensor, too many units, duplicate names, type ids and serials,
//! unknown module types, missing connectors, no or too many joints).
//!
//! # Catalog file
//!
//! All numbers are SI: m, rad, kg, kg·m², N·m (N for prismatic joints), A, s. Field names are those
//! of [`protocol::module_data`]. Fields marked *(angle)* accept a number of radians or a string:
//! `"pi"`, `"-pi/2"`, `"3*pi/4"`, `"2pi"`, `"90deg"`, `"-12.5 deg"`, `"0.3rad"` (see [`parse_angle`]).
//! Omitted kinematic parameters and bodies are zero; omitted bounds are exact (zero width). The
//! position limits of a prismatic joint are lengths: an angle string there is a problem.
//!
//! ```toml
//! name = "kit"                       # catalog name; built-in catalogs are referred to by it
//! description = "free text"
//!
//! [[modules]]
//! type_id = 301                      # u16, unique in the catalog
//! name = "kit-joint1"                # unique, at most 24 bytes
//! revision = 0                       # optional
//! description = "free text"          # optional
//!
//! [[modules.units]]                  # units in order from input to output connector (≤ 4)
//! kind = "joint"
//! joint_type = "revolute"            # or "prismatic"
//! proximal = { a = 0.0, alpha = 0.0, p = -0.04, n = 0.0, delta = 0.0 }   # alpha, delta: angle
//! delta_j = 0.0                      # angle
//! distal = { a = 0.0, alpha = "-pi/2", p = -0.04, n = 0.0, delta = 0.0 }
//! proximal_body = { mass = 0.5, com = [0, 0, 0.02], inertia = [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 5e-4]] }
//! distal_body = { mass = 0.5, com = [0, 0, -0.02], inertia = [[...]], about = "com" }
//! drive = { gear_ratio = 100, torque_constant = 0.1, rotor_inertia = 1.7e-5, viscous = 4.5, coulomb = 2.1 }
//! limits = { position_min = "-170deg", position_max = "170deg", velocity_max = 1.2, torque_max = 20, current_max = 3 }
//! elastic = { stiffness = 4650, link_damping = 0 }        # optional; absent = rigid joint
//! bounds = { distal_body = { mass = [0.5, 1.0] }, drive = { viscous = [4, 5] } }   # optional, Tab. 3.1
//!
//! [[modules.units]]
//! kind = "link"
//! kinematics = { a = 0.1, alpha = "pi/2", p = -0.05, n = 0.02, delta_in = 0, delta_out = 0 }
//! body = { mass = 1.0, com = [0.05, 0, 0.03], inertia = [[...]] }
//! bounds = { mass = [1, 2], com = [[0, 0.1], [0, 0], [0, 0.05]], inertia = [[[lo, hi], ...], ...] }
//!
//! [[modules.alt_outputs]]            # output connectors 1, 2, … (§4.8.1, Tab. 4.1): they replace
//! a = 0.3                            # the kinematics of the last unit, which must be a link unit
//! alpha = "-pi/2"
//!
//! [[assemblies]]                     # named assemblies of this catalog
//! name = "III"                       # referred to as "kit/III" (as "kit" if named like the catalog)
//! description = "free text"
//! modules = [
//!   { type = "kit-base", serial = 1 },
//!   { type = "kit-joint1", serial = 2, connector = 0 },   # connector defaults to 0
//! ]
//! ```
//!
//! Rigid bodies (`proximal_body`, `distal_body`, `body`): `mass` kg, `com` m in the unit's input
//! frame (proximal part, link unit) or output frame (distal part), `inertia` a symmetric 3×3 tensor,
//! row-major, kg·m², whose off-diagonal entries are the *negated* products of inertia
//! (`inertia[0][1] = −I_xy`). By default (`about = "origin"`) the tensor is taken about the frame's
//! origin, which is what the module data store; with `about = "com"` it is taken about the centre of
//! mass (axes parallel to the frame) and converted with Steiner's theorem,
//! `I_o = I_c + m (|c|² 1 − c cᵀ)`.
//!
//! Bounds of a body: `mass = [lo, hi]`, `com = [[lo, hi]; 3]`, `inertia = [[[lo, hi]; 3]; 3]` (a
//! symmetric tensor of intervals); each omitted entry is the exact nominal value. With
//! `about = "com"` the inertia bounds are about the centre of mass and are converted to the origin
//! as the interval enclosure `[I_c] + [m] ([|c|²] 1 − [c][c]ᵀ)` over the given mass and com ranges,
//! evaluated in outward-rounded interval arithmetic ([`Interval`]) — this encloses every
//! `I_c + m Sᵀ(c) S(c)` with `I_c`, `m`, `c` in their ranges. Joint bounds have `proximal_body`,
//! `distal_body` (body bounds as above) and `drive = { viscous, coulomb, rotor_inertia }`.
//!
//! # Assembly file
//!
//! ```toml
//! name = "my-arm"                    # optional, default: the file stem
//! catalog = "kit"                    # a built-in catalog, or a catalog file path (relative to this file)
//! modules = [
//!   { type = "kit-base", serial = 1001 },
//!   { type = "kit-joint2-large", serial = 1002 },
//!   { type = "kit-gripper", serial = 1003 },
//! ]
//! ```
//! (`[[modules]]` tables work as well: it is the same TOML.) An assembly is valid when every module
//! type exists, every connector exists on its module, serials are unique, and it has between 1 and
//! [`MAX_DOF`] joints.
//!
//! # Built-in catalogs (`host/catalogs/*.toml`, compiled in)
//! `lwa4p` (Tab. 3.4), `planar2` (§3.5, Tab. 3.2), `planar2-elastic` and `planar6-elastic`
//! (§4.7.1), `tum2r` (§4.8.1, Tab. 4.1/4.2), `kit` (a heterogeneous kit after Fig. 2.9). Each file
//! documents its modelling choices in its comments.

use crate::interval::Interval;
use crate::model::{ModuleInstance, MAX_DOF};
use protocol::validate as pv;
use protocol::{
    Bound, Drive, DriveBounds, Elasticity, Identity, Inertia, JointBounds, JointLimits, JointType, JointUnit,
    LinkKinematics, LinkUnit, ModuleData, PartKinematics, RigidBody, RigidBodyBounds, Unit, MAX_CONNECTORS,
    MAX_NAME_LEN, MAX_UNITS,
};
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

// =============================================================================================
// Public types
// =============================================================================================

/// A parsed and validated catalog.
#[derive(Clone, Debug, PartialEq)]
pub struct Catalog {
    /// Catalog name (`name = …` in the file).
    pub name: String,
    pub description: String,
    /// Where the catalog came from: a file path or `builtin:NAME`.
    pub origin: String,
    pub modules: Vec<ModuleType>,
    pub assemblies: Vec<Assembly>,
}

/// One module type of a catalog.
#[derive(Clone, Debug, PartialEq)]
pub struct ModuleType {
    pub description: String,
    /// The module data, host precision; `identity.serial` is 0 (serials belong to assemblies).
    pub data: ModuleData<f64>,
}

impl ModuleType {
    /// The module type name.
    pub fn name(&self) -> &str {
        self.data.identity.name.as_str()
    }
}

/// An ordered list of modules, from the base to the end effector.
#[derive(Clone, Debug, PartialEq)]
pub struct Assembly {
    pub name: String,
    pub description: String,
    /// The file the assembly was read from (catalog or assembly file).
    pub origin: String,
    pub modules: Vec<AssemblyEntry>,
}

/// One module of an assembly.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AssemblyEntry {
    /// Module type name in the catalog.
    pub module_type: String,
    /// Serial number of the physical module.
    pub serial: u32,
    /// Output connector its successor (or the tool) is mounted on.
    pub connector: usize,
}

/// A parsed assembly file: the catalog it refers to and the assembly.
#[derive(Clone, Debug, PartialEq)]
pub struct AssemblyFile {
    /// Catalog reference as written: a built-in catalog name or a path (relative to the file).
    pub catalog: String,
    pub assembly: Assembly,
}

/// An assembly resolved against its catalog: the synthesis input.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedAssembly {
    /// Assembly name (`kit/III`, `lwa4p`, or the assembly file's name).
    pub name: String,
    /// Name of the catalog it was resolved against.
    pub catalog: String,
    pub modules: Vec<ModuleInstance>,
}

/// A built-in assembly, as `modrob assemblies --json` lists it.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct AssemblyInfo {
    pub name: String,
    pub dof: usize,
    pub catalog: String,
}

/// One problem found in a catalog or an assembly.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// Catalog or assembly file (or `builtin:NAME`).
    pub origin: String,
    /// Assembly name, for assembly problems.
    pub assembly: Option<String>,
    /// Index of the module: in the catalog's module list, or in the assembly.
    pub module: Option<usize>,
    /// Module type name, when known.
    pub module_type: Option<String>,
    /// Unit index inside the module.
    pub unit: Option<usize>,
    /// Field path, e.g. `distal_body.inertia` or `connector`.
    pub field: String,
    /// The offending value as text.
    pub value: String,
    pub kind: ProblemKind,
}

/// What is wrong.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum ProblemKind {
    /// A module data problem found by [`protocol::validate`].
    Data(pv::ProblemKind),
    /// A module has more than [`MAX_UNITS`] units.
    TooManyUnits { count: usize, max: usize },
    /// A module has more than [`MAX_CONNECTORS`] output connectors.
    TooManyConnectors { count: usize, max: usize },
    /// A name longer than [`MAX_NAME_LEN`] bytes.
    NameTooLong { len: usize, max: usize },
    /// An angle string (`"90deg"`, `"pi"`) given for a length (a prismatic joint's position limit).
    AngleForLength,
    /// Two module types of a catalog have the same name.
    DuplicateModuleType { first: usize },
    /// Two module types of a catalog have the same type id.
    DuplicateTypeId { first: usize },
    /// Two assemblies of a catalog have the same name.
    DuplicateAssembly,
    /// The assembly names a module type the catalog does not have.
    UnknownModuleType,
    /// Two modules of the assembly have the same serial number.
    DuplicateSerial { first: usize },
    /// The assembly has no module.
    EmptyAssembly,
    /// The assembly has no joint.
    NoJoints,
    /// The assembly has more joints than [`MAX_DOF`].
    TooManyJoints { count: usize, max: usize },
}

/// Why a catalog or an assembly could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    /// Not valid TOML, or not of the catalog / assembly shape (unknown or missing field, wrong type,
    /// malformed angle).
    #[error("{origin}: {location}{message}")]
    Toml { origin: String, location: String, message: String },
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Well-formed but physically or logically invalid: every problem found.
    #[error("{}", display_problems(origin, problems))]
    Invalid { origin: String, problems: Vec<Problem> },
    /// No built-in catalog of that name (and no such file).
    #[error("unknown catalog `{name}` (built-in: {known})")]
    UnknownCatalog { name: String, known: String },
    /// No assembly of that name (and no such file).
    #[error("unknown assembly `{name}` (known: {known})")]
    UnknownAssembly { name: String, known: String },
}

impl CatalogError {
    /// The problems of an [`CatalogError::Invalid`] error (empty for the other kinds).
    pub fn problems(&self) -> &[Problem] {
        match self {
            CatalogError::Invalid { problems, .. } => problems,
            _ => &[],
        }
    }
}

fn display_problems(origin: &str, problems: &[Problem]) -> String {
    let mut s = format!("{origin}: {} problem(s)", problems.len());
    for p in problems {
        s.push_str("\n  ");
        s.push_str(&p.to_string());
    }
    s
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:", self.origin)?;
        if let Some(a) = &self.assembly {
            write!(f, " assembly `{a}`,")?;
        }
        if let Some(m) = self.module {
            write!(f, " module #{m}")?;
        }
        if let Some(t) = &self.module_type {
            write!(f, " (`{t}`)")?;
        }
        if let Some(u) = self.unit {
            write!(f, " unit {u}")?;
        }
        write!(f, " {} = {}: {}", self.field, self.value, self.kind)
    }
}

impl fmt::Display for ProblemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProblemKind::Data(k) => write!(f, "{k:?}"),
            ProblemKind::TooManyUnits { count, max } => write!(f, "{count} units, at most {max} allowed"),
            ProblemKind::TooManyConnectors { count, max } => {
                write!(f, "{count} output connectors, at most {max} allowed")
            }
            ProblemKind::NameTooLong { len, max } => write!(f, "name is {len} bytes, at most {max} allowed"),
            ProblemKind::AngleForLength => write!(f, "an angle string where a length in metres is expected"),
            ProblemKind::DuplicateModuleType { first } => {
                write!(f, "module type name already used by module #{first}")
            }
            ProblemKind::DuplicateTypeId { first } => write!(f, "type id already used by module #{first}"),
            ProblemKind::DuplicateAssembly => write!(f, "assembly name used twice"),
            ProblemKind::UnknownModuleType => write!(f, "no such module type in the catalog"),
            ProblemKind::DuplicateSerial { first } => write!(f, "serial already used by module #{first}"),
            ProblemKind::EmptyAssembly => write!(f, "the assembly has no module"),
            ProblemKind::NoJoints => write!(f, "the assembly has no joint"),
            ProblemKind::TooManyJoints { count, max } => write!(f, "{count} joints, at most {max} allowed"),
        }
    }
}

impl Catalog {
    /// The module type called `name`.
    pub fn module(&self, name: &str) -> Option<&ModuleType> {
        self.modules.iter().find(|m| m.name() == name)
    }

    /// Public name of one of this catalog's assemblies: `CATALOG/NAME`, or `CATALOG` when the
    /// assembly is named like the catalog.
    pub fn assembly_name(&self, assembly: &Assembly) -> String {
        if assembly.name == self.name {
            self.name.clone()
        } else {
            format!("{}/{}", self.name, assembly.name)
        }
    }

    /// The assembly called `name`: its public name, `CATALOG/NAME`, or (when `short` is allowed)
    /// its bare name.
    fn find_assembly(&self, name: &str, short: bool) -> Option<&Assembly> {
        self.assemblies.iter().find(|a| {
            self.assembly_name(a) == name || format!("{}/{}", self.name, a.name) == name || (short && a.name == name)
        })
    }

    /// Number of joints of an assembly of this catalog (unknown module types count 0).
    pub fn dof(&self, assembly: &Assembly) -> usize {
        assembly.modules.iter().filter_map(|e| self.module(&e.module_type)).map(|m| m.data.joint_count()).sum()
    }

    /// Resolves one of this catalog's assemblies (or any assembly over it) to module instances.
    pub fn instantiate(&self, assembly: &Assembly) -> Result<Vec<ModuleInstance>, CatalogError> {
        let problems = validate_assembly(self, assembly);
        if !problems.is_empty() {
            return Err(CatalogError::Invalid { origin: assembly.origin.clone(), problems });
        }
        let mut out = Vec::with_capacity(assembly.modules.len());
        for entry in &assembly.modules {
            let Some(module) = self.module(&entry.module_type) else { continue };
            let mut data = module.data.clone();
            data.identity.serial = entry.serial;
            out.push(ModuleInstance { data, connector: entry.connector });
        }
        Ok(out)
    }
}

// =============================================================================================
// Angles
// =============================================================================================

/// Parses an angle: a number of radians (`"1.5708"`, `"0.3rad"`), a multiple of π (`"pi"`,
/// `"-pi/2"`, `"3*pi/4"`, `"3pi/4"`, `"2pi"`) or degrees (`"90deg"`, `"-12.5 deg"`). Spaces are
/// ignored. Total: anything else, and any non-finite result, is an `Err` with the reason.
pub fn parse_angle(text: &str) -> Result<f64, String> {
    let s: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    let (sign, body) = match s.strip_prefix('-') {
        Some(rest) => (-1.0, rest),
        None => (1.0, s.strip_prefix('+').unwrap_or(&s)),
    };
    let number = |t: &str| -> Result<f64, String> {
        // Plain decimal numbers only: no "inf", "nan", no second sign.
        let ok = !t.is_empty()
            && t.chars().all(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '-' | '+'))
            && t.starts_with(|c: char| c.is_ascii_digit() || c == '.');
        if !ok {
            return Err(format!("`{t}` is not a number"));
        }
        t.parse::<f64>().map_err(|e| format!("`{t}`: {e}"))
    };
    let value = if let Some(deg) = body.strip_suffix("deg") {
        number(deg)?.to_radians()
    } else if let Some(rad) = body.strip_suffix("rad") {
        number(rad)?
    } else if let Some((factor, rest)) = body.split_once("pi") {
        let factor = factor.strip_suffix('*').unwrap_or(factor);
        let factor = if factor.is_empty() { 1.0 } else { number(factor)? };
        let divisor = match rest {
            "" => 1.0,
            r => match r.strip_prefix('/') {
                Some(d) => number(d)?,
                None => return Err(format!("unexpected `{r}` after `pi`")),
            },
        };
        factor * std::f64::consts::PI / divisor
    } else {
        number(body)?
    };
    let value = sign * value;
    if value.is_finite() {
        Ok(value)
    } else {
        Err("not a finite angle".into())
    }
}

/// An angle as written in TOML: a number (rad) or a string for [`parse_angle`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Angle {
    rad: f64,
    /// Written as a string (so it was meant as an angle).
    text: bool,
}

impl<'de> Deserialize<'de> for Angle {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Angle;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(r#"an angle: radians, or a string like "pi/2", "-pi", "3*pi/4", "90deg""#)
            }
            fn visit_f64<E>(self, v: f64) -> Result<Angle, E> {
                Ok(Angle { rad: v, text: false })
            }
            fn visit_i64<E>(self, v: i64) -> Result<Angle, E> {
                Ok(Angle { rad: v as f64, text: false })
            }
            fn visit_u64<E>(self, v: u64) -> Result<Angle, E> {
                Ok(Angle { rad: v as f64, text: false })
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Angle, E> {
                parse_angle(v)
                    .map(|rad| Angle { rad, text: true })
                    .map_err(|e| E::custom(format!("invalid angle {v:?}: {e}")))
            }
        }
        d.deserialize_any(V)
    }
}

// =============================================================================================
// TOML shapes
// =============================================================================================

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CatalogToml {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    modules: Vec<ModuleToml>,
    #[serde(default)]
    assemblies: Vec<AssemblyToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModuleToml {
    type_id: u16,
    name: String,
    #[serde(default)]
    revision: u16,
    #[serde(default)]
    description: String,
    units: Vec<UnitToml>,
    #[serde(default)]
    alt_outputs: Vec<LinkKinToml>,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
enum UnitToml {
    Joint(JointToml),
    Link(LinkToml),
}

#[derive(Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum JointTypeToml {
    Revolute,
    Prismatic,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointToml {
    joint_type: JointTypeToml,
    #[serde(default)]
    proximal: PartToml,
    #[serde(default)]
    delta_j: Angle,
    #[serde(default)]
    distal: PartToml,
    #[serde(default)]
    proximal_body: BodyToml,
    #[serde(default)]
    distal_body: BodyToml,
    drive: DriveToml,
    limits: LimitsToml,
    elastic: Option<ElasticToml>,
    bounds: Option<JointBoundsToml>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct PartToml {
    #[serde(default)]
    a: f64,
    #[serde(default)]
    alpha: Angle,
    #[serde(default)]
    p: f64,
    #[serde(default)]
    n: f64,
    #[serde(default)]
    delta: Angle,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkKinToml {
    #[serde(default)]
    a: f64,
    #[serde(default)]
    alpha: Angle,
    #[serde(default)]
    p: f64,
    #[serde(default)]
    n: f64,
    #[serde(default)]
    delta_in: Angle,
    #[serde(default)]
    delta_out: Angle,
}

#[derive(Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase")]
enum About {
    #[default]
    Origin,
    Com,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct BodyToml {
    #[serde(default)]
    mass: f64,
    #[serde(default)]
    com: [f64; 3],
    #[serde(default)]
    inertia: [[f64; 3]; 3],
    #[serde(default)]
    about: About,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DriveToml {
    gear_ratio: f64,
    torque_constant: f64,
    #[serde(default)]
    rotor_inertia: f64,
    #[serde(default)]
    viscous: f64,
    #[serde(default)]
    coulomb: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsToml {
    position_min: Angle,
    position_max: Angle,
    velocity_max: f64,
    torque_max: f64,
    current_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ElasticToml {
    stiffness: f64,
    #[serde(default)]
    link_damping: f64,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct BodyBoundsToml {
    mass: Option<[f64; 2]>,
    com: Option<[[f64; 2]; 3]>,
    inertia: Option<[[[f64; 2]; 3]; 3]>,
    #[serde(default)]
    about: About,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DriveBoundsToml {
    viscous: Option<[f64; 2]>,
    coulomb: Option<[f64; 2]>,
    rotor_inertia: Option<[f64; 2]>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointBoundsToml {
    #[serde(default)]
    proximal_body: BodyBoundsToml,
    #[serde(default)]
    distal_body: BodyBoundsToml,
    #[serde(default)]
    drive: DriveBoundsToml,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkToml {
    #[serde(default)]
    kinematics: LinkKinToml,
    #[serde(default)]
    body: BodyToml,
    bounds: Option<BodyBoundsToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AssemblyToml {
    name: String,
    #[serde(default)]
    description: String,
    modules: Vec<EntryToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryToml {
    #[serde(rename = "type")]
    module_type: String,
    serial: u32,
    #[serde(default)]
    connector: usize,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AssemblyFileToml {
    name: Option<String>,
    catalog: String,
    #[serde(default)]
    description: String,
    modules: Vec<EntryToml>,
}

// =============================================================================================
// Parsing
// =============================================================================================

/// Parses and validates a catalog. `origin` names the source in errors (a path or `builtin:NAME`).
/// Returns [`CatalogError::Toml`] for text that is not a catalog, and [`CatalogError::Invalid`] with
/// every problem found (module data, duplicate names, bad named assemblies) otherwise.
pub fn parse_catalog(text: &str, origin: &str) -> Result<Catalog, CatalogError> {
    let (catalog, problems) = build_catalog(text, origin)?;
    if problems.is_empty() {
        Ok(catalog)
    } else {
        Err(CatalogError::Invalid { origin: origin.to_string(), problems })
    }
}

/// Builds a catalog even when it has problems, and returns them all.
fn build_catalog(text: &str, origin: &str) -> Result<(Catalog, Vec<Problem>), CatalogError> {
    let raw: CatalogToml = from_toml(text, origin)?;
    let mut problems = Vec::new();
    let mut modules = Vec::with_capacity(raw.modules.len());
    for (index, m) in raw.modules.iter().enumerate() {
        let mut cx = Cx { origin, module: index, module_type: &m.name, problems: &mut problems };
        modules.push(ModuleType { description: m.description.clone(), data: cx.module(m) });
    }
    let assemblies = raw
        .assemblies
        .into_iter()
        .map(|a| Assembly {
            name: a.name,
            description: a.description,
            origin: origin.to_string(),
            modules: entries(a.modules),
        })
        .collect();
    let catalog =
        Catalog { name: raw.name, description: raw.description, origin: origin.to_string(), modules, assemblies };
    problems.extend(validate_catalog(&catalog));
    Ok((catalog, problems))
}

/// Parses an assembly file (structure only; [`validate_assembly`] checks it against a catalog).
/// The assembly is named by its `name` field, else by the file stem of `origin`.
pub fn parse_assembly(text: &str, origin: &str) -> Result<AssemblyFile, CatalogError> {
    let raw: AssemblyFileToml = from_toml(text, origin)?;
    let name = raw.name.unwrap_or_else(|| {
        Path::new(origin).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| origin.to_string())
    });
    Ok(AssemblyFile {
        catalog: raw.catalog,
        assembly: Assembly {
            name,
            description: raw.description,
            origin: origin.to_string(),
            modules: entries(raw.modules),
        },
    })
}

fn entries(raw: Vec<EntryToml>) -> Vec<AssemblyEntry> {
    raw.into_iter()
        .map(|e| AssemblyEntry { module_type: e.module_type, serial: e.serial, connector: e.connector })
        .collect()
}

fn from_toml<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, CatalogError> {
    toml::from_str(text).map_err(|e| CatalogError::Toml {
        origin: origin.to_string(),
        location: e.span().map(|s| locate(text, s.start)).unwrap_or_default(),
        message: e.to_string(),
    })
}

/// Which module (index and name) and unit, or which named assembly, a byte offset of a catalog
/// file lies in, as text for an error message: counts the `[[modules]]`, `[[modules.units]]` and
/// `[[assemblies]]` headers above it (tables written inline are not resolved further).
fn locate(text: &str, offset: usize) -> String {
    #[derive(PartialEq)]
    enum Section {
        None,
        Module,
        Assembly,
    }
    let mut section = Section::None;
    let (mut modules, mut assemblies) = (0usize, 0usize);
    let mut name: Option<String> = None;
    let mut unit: Option<usize> = None;
    let mut alt: Option<usize> = None;
    let mut in_head = false; // between a `[[modules]]`/`[[assemblies]]` header and the next header
    let mut pos = 0;
    for line in text.split_inclusive('\n') {
        if pos > offset {
            break;
        }
        pos += line.len();
        let t = line.trim();
        if t.starts_with('[') {
            in_head = false;
            match t {
                "[[modules]]" => {
                    (section, name, unit, alt, in_head) = (Section::Module, None, None, None, true);
                    modules += 1;
                }
                "[[assemblies]]" => {
                    (section, name, unit, alt, in_head) = (Section::Assembly, None, None, None, true);
                    assemblies += 1;
                }
                "[[modules.units]]" => (unit, alt) = (Some(unit.map_or(0, |u| u + 1)), None),
                "[[modules.alt_outputs]]" => alt = Some(alt.map_or(1, |a| a + 1)),
                _ if t.starts_with("[modules.") || t.starts_with("[[modules.") => {}
                _ if t.starts_with("[assemblies.") || t.starts_with("[[assemblies.") => {}
                _ => section = Section::None,
            }
        } else if in_head && name.is_none() {
            if let Some(v) = t.strip_prefix("name").and_then(|v| v.trim_start().strip_prefix('=')) {
                name = Some(v.trim().trim_matches('"').to_string());
            }
        }
    }
    let named = |what: String| match &name {
        Some(n) => format!("{what} (`{n}`)"),
        None => what,
    };
    match section {
        Section::None => String::new(),
        Section::Assembly => named(format!("assembly #{}", assemblies - 1)) + ": ",
        Section::Module => {
            let mut s = named(format!("module #{}", modules - 1));
            if let Some(a) = alt {
                s.push_str(&format!(", output connector {a}"));
            } else if let Some(u) = unit {
                s.push_str(&format!(", unit {u}"));
            }
            s + ": "
        }
    }
}

/// Conversion context of one module type: collects problems with their location.
struct Cx<'a> {
    origin: &'a str,
    module: usize,
    module_type: &'a str,
    problems: &'a mut Vec<Problem>,
}

impl Cx<'_> {
    fn push(&mut self, unit: Option<usize>, field: &str, value: String, kind: ProblemKind) {
        self.problems.push(Problem {
            origin: self.origin.to_string(),
            assembly: None,
            module: Some(self.module),
            module_type: Some(self.module_type.to_string()),
            unit,
            field: field.to_string(),
            value,
            kind,
        });
    }

    fn data(&mut self, p: pv::Problem) {
        self.push(p.unit, p.field, p.value.to_string(), ProblemKind::Data(p.kind));
    }

    fn module(&mut self, m: &ModuleToml) -> ModuleData<f64> {
        let mut name = heapless::String::new();
        if name.push_str(&m.name).is_err() {
            self.push(
                None,
                "name",
                format!("{:?}", m.name),
                ProblemKind::NameTooLong { len: m.name.len(), max: MAX_NAME_LEN },
            );
        }
        if m.units.len() > MAX_UNITS {
            let kind = ProblemKind::TooManyUnits { count: m.units.len(), max: MAX_UNITS };
            self.push(None, "units", m.units.len().to_string(), kind);
        }
        let mut units = heapless::Vec::new();
        for (u, raw) in m.units.iter().enumerate() {
            let unit = match raw {
                UnitToml::Joint(j) => self.joint(u, j),
                UnitToml::Link(l) => self.link(u, l),
            };
            let _ = units.push(unit); // overflow reported above
        }
        let connectors = 1 + m.alt_outputs.len();
        if connectors > MAX_CONNECTORS {
            let kind = ProblemKind::TooManyConnectors { count: connectors, max: MAX_CONNECTORS };
            self.push(None, "alt_outputs", m.alt_outputs.len().to_string(), kind);
        }
        let mut alt_outputs = heapless::Vec::new();
        for k in &m.alt_outputs {
            let _ = alt_outputs.push(link_kin(k));
        }
        ModuleData {
            identity: Identity { type_id: m.type_id, serial: 0, revision: m.revision, name },
            units,
            alt_outputs,
        }
    }

    fn joint(&mut self, u: usize, j: &JointToml) -> Unit<f64> {
        let joint_type = match j.joint_type {
            JointTypeToml::Revolute => JointType::Revolute,
            JointTypeToml::Prismatic => JointType::Prismatic,
        };
        if joint_type == JointType::Prismatic {
            for (field, a) in
                [("limits.position_min", j.limits.position_min), ("limits.position_max", j.limits.position_max)]
            {
                if a.text {
                    self.push(Some(u), field, a.rad.to_string(), ProblemKind::AngleForLength);
                }
            }
        }
        let proximal_body = self.body(u, &j.proximal_body, "proximal_body.inertia");
        let distal_body = self.body(u, &j.distal_body, "distal_body.inertia");
        let d = &j.drive;
        let drive = Drive {
            gear_ratio: d.gear_ratio,
            torque_constant: d.torque_constant,
            rotor_inertia: d.rotor_inertia,
            viscous: d.viscous,
            coulomb: d.coulomb,
        };
        let unit = JointUnit {
            joint_type,
            proximal: part(&j.proximal),
            delta_j: j.delta_j.rad,
            distal: part(&j.distal),
            proximal_body,
            distal_body,
            drive,
        };
        let l = &j.limits;
        let limits = JointLimits {
            position_min: l.position_min.rad,
            position_max: l.position_max.rad,
            velocity_max: l.velocity_max,
            torque_max: l.torque_max,
            current_max: l.current_max,
        };
        let elastic = j.elastic.as_ref().map(|e| Elasticity { stiffness: e.stiffness, link_damping: e.link_damping });
        let bounds = j.bounds.as_ref().map(|b| {
            let exact = unit.bounds_or_exact(&None);
            let db = &b.drive;
            let pick = |v: Option<[f64; 2]>, nominal: Bound<f64>| v.map(bound).unwrap_or(nominal);
            JointBounds {
                proximal_body: self.body_bounds(u, &proximal_body, &b.proximal_body, "bounds.proximal_body.inertia"),
                distal_body: self.body_bounds(u, &distal_body, &b.distal_body, "bounds.distal_body.inertia"),
                drive: DriveBounds {
                    viscous: pick(db.viscous, exact.drive.viscous),
                    coulomb: pick(db.coulomb, exact.drive.coulomb),
                    rotor_inertia: pick(db.rotor_inertia, exact.drive.rotor_inertia),
                },
            }
        });
        Unit::Joint { unit, limits, elastic, bounds, stop: Default::default() }
    }

    fn link(&mut self, u: usize, l: &LinkToml) -> Unit<f64> {
        let body = self.body(u, &l.body, "body.inertia");
        let bounds = l.bounds.as_ref().map(|b| self.body_bounds(u, &body, b, "bounds.body.inertia"));
        Unit::Link { unit: LinkUnit { kinematics: link_kin(&l.kinematics), body }, bounds }
    }

    fn body(&mut self, u: usize, b: &BodyToml, field: &'static str) -> RigidBody<f64> {
        pv::check_symmetric(&b.inertia, Some(self.module), Some(u), field, &mut |p| self.data(p));
        let mut body = RigidBody { mass: b.mass, com: b.com, inertia: inertia(&b.inertia) };
        if b.about == About::Com {
            body.inertia = steiner_to_origin(&body.inertia, b.mass, &b.com);
        }
        body
    }

    fn body_bounds(
        &mut self,
        u: usize,
        nominal: &RigidBody<f64>,
        b: &BodyBoundsToml,
        field: &'static str,
    ) -> RigidBodyBounds<f64> {
        let exact = RigidBodyBounds::exact(nominal);
        let mass = b.mass.map(bound).unwrap_or(exact.mass);
        let com = b.com.map(|c| c.map(bound)).unwrap_or(exact.com);
        let inertia = match &b.inertia {
            Some(t) => {
                for end in 0..2 {
                    let m = t.map(|row| row.map(|e| e[end]));
                    pv::check_symmetric(&m, Some(self.module), Some(u), field, &mut |p| self.data(p));
                }
                let e = |i: usize, j: usize| bound(t[i][j]);
                Inertia { xx: e(0, 0), yy: e(1, 1), zz: e(2, 2), xy: e(0, 1), xz: e(0, 2), yz: e(1, 2) }
            }
            None if b.about == About::Com => {
                let ic = steiner_to_com(&nominal.inertia, nominal.mass, &nominal.com);
                ic.map(&|v| Bound { lo: v, hi: v })
            }
            None => exact.inertia,
        };
        // Inverted or non-finite bounds are kept as written (protocol::validate reports them); the
        // enclosure below reads them as the interval between their ends.
        let inertia = if b.about == About::Com { enclose_origin(&inertia, mass, &com) } else { inertia };
        RigidBodyBounds { mass, com, inertia }
    }
}

fn bound(v: [f64; 2]) -> Bound<f64> {
    Bound { lo: v[0], hi: v[1] }
}

fn part(p: &PartToml) -> PartKinematics<f64> {
    PartKinematics { a: p.a, alpha: p.alpha.rad, p: p.p, n: p.n, delta: p.delta.rad }
}

fn link_kin(k: &LinkKinToml) -> LinkKinematics<f64> {
    LinkKinematics { a: k.a, alpha: k.alpha.rad, p: k.p, n: k.n, delta_in: k.delta_in.rad, delta_out: k.delta_out.rad }
}

/// The upper triangle of a row-major tensor.
fn inertia(m: &[[f64; 3]; 3]) -> Inertia<f64> {
    Inertia { xx: m[0][0], yy: m[1][1], zz: m[2][2], xy: m[0][1], xz: m[0][2], yz: m[1][2] }
}

/// `m (|c|² 1 − c cᵀ)`, the Steiner term as tensor entries.
fn steiner_term(m: f64, c: &[f64; 3]) -> Inertia<f64> {
    let [x, y, z] = *c;
    Inertia {
        xx: m * (y * y + z * z),
        yy: m * (x * x + z * z),
        zz: m * (x * x + y * y),
        xy: -m * x * y,
        xz: -m * x * z,
        yz: -m * y * z,
    }
}

/// Tensor about the centre of mass → about the origin: `I_o = I_c + m (|c|² 1 − c cᵀ)`.
fn steiner_to_origin(ic: &Inertia<f64>, m: f64, c: &[f64; 3]) -> Inertia<f64> {
    let s = steiner_term(m, c);
    Inertia {
        xx: ic.xx + s.xx,
        yy: ic.yy + s.yy,
        zz: ic.zz + s.zz,
        xy: ic.xy + s.xy,
        xz: ic.xz + s.xz,
        yz: ic.yz + s.yz,
    }
}

/// Tensor about the origin → about the centre of mass.
fn steiner_to_com(io: &Inertia<f64>, m: f64, c: &[f64; 3]) -> Inertia<f64> {
    let s = steiner_term(m, c);
    Inertia {
        xx: io.xx - s.xx,
        yy: io.yy - s.yy,
        zz: io.zz - s.zz,
        xy: io.xy - s.xy,
        xz: io.xz - s.xz,
        yz: io.yz - s.yz,
    }
}

/// Interval enclosure of `I_c + m (|c|² 1 − c cᵀ)` over `I_c ∈ [ic]`, `m ∈ [m]`, `c ∈ [c]`.
/// Outward rounded ([`Interval`]), except that terms with an exact zero factor stay exactly zero
/// (so a zero product of inertia stays `[0, 0]` rather than growing by a subnormal).
fn enclose_origin(ic: &Inertia<Bound<f64>>, m: Bound<f64>, c: &[Bound<f64>; 3]) -> Inertia<Bound<f64>> {
    let zero = Interval::new(0.0, 0.0);
    let iv = |b: Bound<f64>| Interval::new(b.lo, b.hi);
    let out = |i: Interval| Bound { lo: i.lo, hi: i.hi };
    let mul = |a: Interval, b: Interval| if a == zero || b == zero { zero } else { a * b };
    let add = |a: Interval, b: Interval| {
        if b == zero {
            a
        } else if a == zero {
            b
        } else {
            a + b
        }
    };
    let sqr = |a: Interval| if a == zero { zero } else { a.sqr() };
    let m = iv(m);
    let [x, y, z] = c.map(iv);
    Inertia {
        xx: out(add(iv(ic.xx), mul(m, add(sqr(y), sqr(z))))),
        yy: out(add(iv(ic.yy), mul(m, add(sqr(x), sqr(z))))),
        zz: out(add(iv(ic.zz), mul(m, add(sqr(x), sqr(y))))),
        xy: out(add(iv(ic.xy), -mul(m, mul(x, y)))),
        xz: out(add(iv(ic.xz), -mul(m, mul(x, z)))),
        yz: out(add(iv(ic.yz), -mul(m, mul(y, z)))),
    }
}

// =============================================================================================
// Validation
// =============================================================================================

/// Every problem of a catalog: each module type's data ([`protocol::validate::validate_module`]),
/// duplicate module type names and type ids, duplicate assembly names, and every problem of every
/// named assembly ([`validate_assembly`]).
pub fn validate_catalog(catalog: &Catalog) -> Vec<Problem> {
    let mut problems = Vec::new();
    for (i, m) in catalog.modules.iter().enumerate() {
        let mut cx = Cx { origin: &catalog.origin, module: i, module_type: m.name(), problems: &mut problems };
        pv::validate_module(&m.data, Some(i), &mut |p| cx.data(p));
        if let Some(first) = catalog.modules[..i].iter().position(|o| o.name() == m.name()) {
            cx.push(None, "name", format!("{:?}", m.name()), ProblemKind::DuplicateModuleType { first });
        }
        let id = m.data.identity.type_id;
        if let Some(first) = catalog.modules[..i].iter().position(|o| o.data.identity.type_id == id) {
            cx.push(None, "type_id", id.to_string(), ProblemKind::DuplicateTypeId { first });
        }
    }
    for (i, a) in catalog.assemblies.iter().enumerate() {
        if catalog.assemblies[..i].iter().any(|o| o.name == a.name) {
            problems.push(Problem {
                origin: catalog.origin.clone(),
                assembly: Some(a.name.clone()),
                module: None,
                module_type: None,
                unit: None,
                field: "name".into(),
                value: format!("{:?}", a.name),
                kind: ProblemKind::DuplicateAssembly,
            });
        }
        problems.extend(validate_assembly(catalog, a));
    }
    problems
}

/// Every problem of an assembly over `catalog`: unknown module types, connectors the module does
/// not have ([`protocol::validate::validate_connector`]), duplicate serials, no module, no joint,
/// more than [`MAX_DOF`] joints. (Too many units or connectors in one module are catalog problems.)
pub fn validate_assembly(catalog: &Catalog, assembly: &Assembly) -> Vec<Problem> {
    let mut problems = Vec::new();
    let problem = |module: Option<usize>, module_type: Option<&str>, unit, field: &str, value: String, kind| Problem {
        origin: assembly.origin.clone(),
        assembly: Some(assembly.name.clone()),
        module,
        module_type: module_type.map(str::to_string),
        unit,
        field: field.to_string(),
        value,
        kind,
    };
    let mut joints = 0;
    for (i, e) in assembly.modules.iter().enumerate() {
        let ty = Some(e.module_type.as_str());
        match catalog.module(&e.module_type) {
            None => problems.push(problem(
                Some(i),
                ty,
                None,
                "type",
                format!("{:?} (catalog `{}`)", e.module_type, catalog.name),
                ProblemKind::UnknownModuleType,
            )),
            Some(m) => {
                joints += m.data.joint_count();
                pv::validate_connector(&m.data, e.connector, Some(i), &mut |p: pv::Problem| {
                    problems.push(problem(
                        p.module,
                        ty,
                        p.unit,
                        "connector",
                        e.connector.to_string(),
                        ProblemKind::Data(p.kind),
                    ))
                });
            }
        }
        if let Some(first) = assembly.modules[..i].iter().position(|o| o.serial == e.serial) {
            problems.push(problem(
                Some(i),
                ty,
                None,
                "serial",
                e.serial.to_string(),
                ProblemKind::DuplicateSerial { first },
            ));
        }
    }
    if assembly.modules.is_empty() {
        problems.push(problem(None, None, None, "modules", "[]".into(), ProblemKind::EmptyAssembly));
    } else if joints == 0 {
        problems.push(problem(None, None, None, "modules", "0 joints".into(), ProblemKind::NoJoints));
    } else if joints > MAX_DOF {
        let kind = ProblemKind::TooManyJoints { count: joints, max: MAX_DOF };
        problems.push(problem(None, None, None, "modules", format!("{joints} joints"), kind));
    }
    problems
}

// =============================================================================================
// Built-ins and loading
// =============================================================================================

/// The built-in catalog files, compiled into the binary.
const BUILTIN_FILES: [(&str, &str); 6] = [
    ("lwa4p", include_str!("../catalogs/lwa4p.toml")),
    ("planar2", include_str!("../catalogs/planar2.toml")),
    ("planar2-elastic", include_str!("../catalogs/planar2-elastic.toml")),
    ("planar6-elastic", include_str!("../catalogs/planar6-elastic.toml")),
    ("tum2r", include_str!("../catalogs/tum2r.toml")),
    ("kit", include_str!("../catalogs/kit.toml")),
];

fn builtins() -> &'static [Catalog] {
    static BUILTINS: OnceLock<Vec<Catalog>> = OnceLock::new();
    BUILTINS.get_or_init(|| {
        BUILTIN_FILES
            .iter()
            .map(|(name, text)| {
                // The built-in files are part of the source and tested (`builtin_catalogs_parse_and_validate_clean`).
                parse_catalog(text, &format!("builtin:{name}"))
                    .unwrap_or_else(|e| panic!("built-in catalog {name}: {e}"))
            })
            .collect()
    })
}

/// The built-in catalogs: `lwa4p`, `planar2`, `planar2-elastic`, `planar6-elastic`, `tum2r`, `kit`.
pub fn builtin_catalogs() -> Vec<Catalog> {
    builtins().to_vec()
}

/// The built-in catalog called `name`.
pub fn builtin_catalog(name: &str) -> Option<Catalog> {
    builtins().iter().find(|c| c.name == name).cloned()
}

/// Every named assembly of every built-in catalog, with its public name and number of joints.
pub fn builtin_assemblies() -> Vec<AssemblyInfo> {
    builtins()
        .iter()
        .flat_map(|c| {
            c.assemblies.iter().map(move |a| AssemblyInfo {
                name: c.assembly_name(a),
                dof: c.dof(a),
                catalog: c.name.clone(),
            })
        })
        .collect()
}

/// Reads and parses a catalog file.
pub fn read_catalog(path: &Path) -> Result<Catalog, CatalogError> {
    let text = read(path)?;
    parse_catalog(&text, &path.display().to_string())
}

fn read(path: &Path) -> Result<String, CatalogError> {
    std::fs::read_to_string(path).map_err(|source| CatalogError::Io { path: path.display().to_string(), source })
}

/// What `modrob validate --catalog FILE [--assembly FILE]` reports: every problem of the catalog
/// (a file, or a built-in catalog name) and, with `assembly`, every problem of that assembly file
/// checked against this catalog (its own `catalog` reference is not followed). `Ok(empty)` means
/// valid; `Err` only for a file that cannot be read or is not a catalog / assembly at all.
pub fn validate_files(catalog: &Path, assembly: Option<&Path>) -> Result<Vec<Problem>, CatalogError> {
    let (catalog, mut problems) = match catalog.to_str().and_then(builtin_catalog) {
        Some(c) if !catalog.is_file() => (c, Vec::new()),
        _ => build_catalog(&read(catalog)?, &catalog.display().to_string())?,
    };
    if let Some(path) = assembly {
        let file = parse_assembly(&read(path)?, &path.display().to_string())?;
        problems.extend(validate_assembly(&catalog, &file.assembly));
    }
    Ok(problems)
}

/// Resolves a catalog reference of an assembly file: a built-in catalog name, else a path relative
/// to `base_dir`.
fn catalog_ref(reference: &str, base_dir: &Path) -> Result<Catalog, CatalogError> {
    if let Some(c) = builtin_catalog(reference) {
        return Ok(c);
    }
    let path: PathBuf = base_dir.join(reference);
    if path.is_file() {
        read_catalog(&path)
    } else {
        let known = builtins().iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ");
        Err(CatalogError::UnknownCatalog { name: reference.to_string(), known })
    }
}

/// Loads an assembly: `name_or_path` is a built-in assembly name (`kit/III`, `lwa4p`), or the path
/// of an assembly file. With `catalog_file`, that catalog is used instead: `name_or_path` may then
/// also name one of its assemblies (`III` or `kit/III`), and an assembly file's own `catalog`
/// reference is ignored.
pub fn load_assembly(name_or_path: &str, catalog_file: Option<&Path>) -> Result<LoadedAssembly, CatalogError> {
    let loaded = |catalog: &Catalog, assembly: &Assembly, name: String| -> Result<LoadedAssembly, CatalogError> {
        Ok(LoadedAssembly { name, catalog: catalog.name.clone(), modules: catalog.instantiate(assembly)? })
    };
    if let Some(cf) = catalog_file {
        let catalog = read_catalog(cf)?;
        if let Some(a) = catalog.find_assembly(name_or_path, true) {
            return loaded(&catalog, a, catalog.assembly_name(a));
        }
        let path = Path::new(name_or_path);
        if !path.is_file() {
            let known = catalog.assemblies.iter().map(|a| catalog.assembly_name(a)).collect::<Vec<_>>().join(", ");
            return Err(CatalogError::UnknownAssembly { name: name_or_path.to_string(), known });
        }
        let file = parse_assembly(&read(path)?, name_or_path)?;
        return loaded(&catalog, &file.assembly, file.assembly.name.clone());
    }
    for c in builtins() {
        if let Some(a) = c.find_assembly(name_or_path, false) {
            return loaded(c, a, c.assembly_name(a));
        }
    }
    let path = Path::new(name_or_path);
    if !path.is_file() {
        let known = builtin_assemblies().into_iter().map(|a| a.name).collect::<Vec<_>>().join(", ");
        return Err(CatalogError::UnknownAssembly { name: name_or_path.to_string(), known });
    }
    let file = parse_assembly(&read(path)?, name_or_path)?;
    let catalog = catalog_ref(&file.catalog, path.parent().unwrap_or(Path::new(".")))?;
    loaded(&catalog, &file.assembly, file.assembly.name.clone())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};

    // ---- an independent model of the module chain: module transforms multiplied in order --------

    fn rz(t: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t))
    }
    fn rx(t: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t))
    }
    fn tz(d: f64) -> Isometry3<f64> {
        Isometry3::translation(0.0, 0.0, d)
    }
    fn tx(d: f64) -> Isometry3<f64> {
        Isometry3::translation(d, 0.0, 0.0)
    }
    fn a_pl(k: &PartKinematics<f64>) -> Isometry3<f64> {
        rz(-k.delta) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n)
    }
    fn a_dl(k: &PartKinematics<f64>) -> Isometry3<f64> {
        tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta)
    }
    fn a_l(k: &LinkKinematics<f64>) -> Isometry3<f64> {
        rz(-k.delta_in) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta_out)
    }

    /// A joint axis in world coordinates.
    struct Axis {
        point: Point3<f64>,
        dir: Vector3<f64>,
        joint_type: JointType,
    }

    /// World joint axes and tool pose of an assembly at joint positions `q` (module data only).
    fn chain(modules: &[ModuleInstance], q: &[f64]) -> (Vec<Axis>, Isometry3<f64>) {
        let mut t = Isometry3::identity();
        let mut axes = Vec::new();
        for m in modules {
            let last = m.data.units.len() - 1;
            for (u, unit) in m.data.units.iter().enumerate() {
                match unit {
                    Unit::Joint { unit: j, .. } => {
                        t *= a_pl(&j.proximal);
                        axes.push(Axis {
                            point: t * Point3::origin(),
                            dir: t * Vector3::z(),
                            joint_type: j.joint_type,
                        });
                        let qi = q[axes.len() - 1];
                        let motion = match j.joint_type {
                            JointType::Revolute => rz(qi),
                            JointType::Prismatic => tz(qi),
                        };
                        t = t * rz(j.delta_j) * motion * a_dl(&j.distal);
                    }
                    Unit::Link { unit: l, .. } => {
                        let k = if u == last && m.connector > 0 {
                            m.data.alt_outputs[m.connector - 1]
                        } else {
                            l.kinematics
                        };
                        t *= a_l(&k);
                    }
                }
            }
        }
        (axes, t)
    }

    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    enum Relation {
        Parallel,
        Intersecting,
        Overlapping,
        Skew,
    }

    fn relation(a: &Axis, b: &Axis) -> Relation {
        let cross = a.dir.cross(&b.dir);
        let d = b.point - a.point;
        if cross.norm() < 1e-9 {
            if (d - a.dir * d.dot(&a.dir)).norm() < 1e-9 {
                Relation::Overlapping
            } else {
                Relation::Parallel
            }
        } else if (d.dot(&cross) / cross.norm()).abs() < 1e-9 {
            Relation::Intersecting
        } else {
            Relation::Skew
        }
    }

    fn relations(name: &str) -> Vec<Relation> {
        let a = load_assembly(name, None).unwrap();
        let (axes, _) = chain(&a.modules, &[0.0; MAX_DOF]);
        axes.windows(2).map(|w| relation(&w[0], &w[1])).collect()
    }

    /// Thesis Tab. 3.4, rows α, a, d, θ − q.
    fn tab_3_4_dh() -> Vec<crate::model::DhJoint> {
        use std::f64::consts::{FRAC_PI_2, PI};
        let rows = [
            (-FRAC_PI_2, 0.0, 0.1013, 0.0),
            (PI, 0.35, 0.1013, -FRAC_PI_2),
            (-FRAC_PI_2, 0.0, 0.1013, -FRAC_PI_2),
            (FRAC_PI_2, 0.0, 0.3012, 0.0),
            (-FRAC_PI_2, 0.0, 0.0, 0.0),
            (0.0, 0.0, 0.155, 0.0),
        ];
        rows.iter()
            .map(|&(alpha, a, d, theta)| crate::model::DhJoint { joint_type: JointType::Revolute, a, alpha, d, theta })
            .collect()
    }

    /// Tab. 3.4 link dynamics: mass, COM, (I_xx, I_xy, I_xz, I_yy, I_yz, I_zz) in 1e-3 kg m².
    const TAB_3_4_LINKS: [(f64, [f64; 3], [f64; 6]); 6] = [
        (3.9, [0.0, 0.018, 0.019], [15.3, 0.0, 0.0, 11.6, -5.8, 9.7]),
        (1.62, [-0.175, 0.0, -0.013], [16.8, 0.0, 0.0, 24.4, 0.0, 24.7]),
        (3.9, [0.0, 0.018, 0.019], [15.3, 0.0, 0.0, 11.6, -5.8, 9.7]),
        (1.0, [0.0, -0.129, -0.048], [6.6, 0.0, 0.0, 1.6, 1.8, 5.9]),
        (1.8, [0.0, 0.012, 0.012], [5.4, 0.0, 0.0, 4.1, -1.4, 2.9]),
        (1.5, [0.0, 0.0, -0.042], [1.9, 0.0, 0.0, 1.8, 0.0, 0.63]),
    ];

    /// Tab. 3.4 inertia of link k about its COM as a tensor (off-diagonals = −products).
    fn tab_3_4_inertia(k: usize) -> Matrix3<f64> {
        let [xx, pxy, pxz, yy, pyz, zz] = TAB_3_4_LINKS[k].2.map(|v| v * 1e-3);
        Matrix3::new(xx, -pxy, -pxz, -pxy, yy, -pyz, -pxz, -pyz, zz)
    }

    fn matrix(i: &Inertia<f64>) -> Matrix3<f64> {
        Matrix3::from_row_slice(&i.matrix().concat())
    }

    fn bodies(data: &ModuleData<f64>) -> Vec<(RigidBody<f64>, Option<RigidBodyBounds<f64>>)> {
        let mut out = Vec::new();
        for u in &data.units {
            match u {
                Unit::Joint { unit, bounds, .. } => {
                    let b = unit.bounds_or_exact(bounds);
                    out.push((unit.proximal_body, bounds.map(|_| b.proximal_body)));
                    out.push((unit.distal_body, bounds.map(|_| b.distal_body)));
                }
                Unit::Link { unit, bounds } => out.push((unit.body, *bounds)),
            }
        }
        out
    }

    fn pseudo_random(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    // ---- built-ins ---------------------------------------------------------------------------

    #[test]
    fn builtin_catalogs_parse_and_validate_clean() {
        let catalogs = builtin_catalogs();
        let names: Vec<_> = catalogs.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["lwa4p", "planar2", "planar2-elastic", "planar6-elastic", "tum2r", "kit"]);
        for (c, (file, text)) in catalogs.iter().zip(BUILTIN_FILES) {
            assert_eq!(c.name, file);
            assert!(validate_catalog(c).is_empty(), "{}: {:?}", c.name, validate_catalog(c));
            // Parsing again gives the same catalog (the loader is deterministic).
            assert_eq!(&parse_catalog(text, &c.origin).unwrap(), c);
        }
    }

    #[test]
    fn builtin_bodies_are_physical_and_inside_their_bounds() {
        for c in builtin_catalogs() {
            for m in &c.modules {
                for (k, (body, bounds)) in bodies(&m.data).iter().enumerate() {
                    let at = format!("{} body {k}", m.name());
                    assert!(body.mass >= 0.0, "{at}");
                    let c_ = Vector3::from(body.com);
                    let ic = matrix(&body.inertia)
                        - body.mass * (c_.norm_squared() * Matrix3::identity() - c_ * c_.transpose());
                    let e = ic.symmetric_eigen().eigenvalues;
                    let tol = 1e-12;
                    assert!(e.iter().all(|&v| v >= -tol), "{at}: principal moments {e:?}");
                    assert!(
                        e[0] + e[1] >= e[2] - tol && e[1] + e[2] >= e[0] - tol && e[0] + e[2] >= e[1] - tol,
                        "{at}: {e:?}"
                    );
                    if let Some(b) = bounds {
                        let inside = |b: &Bound<f64>, v: f64| b.lo <= v && v <= b.hi;
                        assert!(inside(&b.mass, body.mass), "{at} mass");
                        for i in 0..3 {
                            assert!(inside(&b.com[i], body.com[i]), "{at} com {i}");
                        }
                        let bi = &b.inertia;
                        let pairs = [
                            (bi.xx, body.inertia.xx),
                            (bi.yy, body.inertia.yy),
                            (bi.zz, body.inertia.zz),
                            (bi.xy, body.inertia.xy),
                            (bi.xz, body.inertia.xz),
                            (bi.yz, body.inertia.yz),
                        ];
                        for (k, (b, v)) in pairs.iter().enumerate() {
                            assert!(inside(b, *v), "{at} inertia entry {k}: {v} not in {b:?}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn every_builtin_assembly_resolves_with_its_dof() {
        let dof: Vec<(String, usize)> = builtin_assemblies().into_iter().map(|a| (a.name, a.dof)).collect();
        let expected = [
            ("lwa4p", 6),
            ("planar2", 2),
            ("planar2-elastic", 2),
            ("planar6-elastic", 6),
            ("tum2r/A", 2),
            ("tum2r/B", 2),
            ("tum2r/C", 2),
            ("tum2r/D", 2),
            ("kit/I", 2),
            ("kit/II", 3),
            ("kit/III", 4),
            ("kit/IV", 5),
            ("kit/V", 6),
            ("kit/VI", 7),
        ];
        assert_eq!(dof, expected.map(|(n, d)| (n.to_string(), d)));
        for info in builtin_assemblies() {
            let a = load_assembly(&info.name, None).unwrap();
            assert_eq!(a.name, info.name);
            assert_eq!(a.catalog, info.catalog);
            assert_eq!(a.modules.iter().map(|m| m.data.joint_count()).sum::<usize>(), info.dof);
            let serials: std::collections::HashSet<_> = a.modules.iter().map(|m| m.data.identity.serial).collect();
            assert_eq!(serials.len(), a.modules.len(), "{}: serials are set from the assembly", info.name);
        }
        assert!(matches!(load_assembly("kit/VII", None), Err(CatalogError::UnknownAssembly { .. })));
    }

    #[test]
    fn module_data_round_trip_through_the_f32_record_within_f32_precision() {
        let mut buf = [0u8; protocol::MAX_RECORD_LEN];
        for c in builtin_catalogs() {
            for m in &c.modules {
                let len = protocol::encode(&m.data.to_f32(), &mut buf).unwrap();
                let back = protocol::decode(&buf[..len]).unwrap().to_f64();
                assert_eq!(back.identity, m.data.identity);
                // Every number of both, in the same order, through the data types' own `map`.
                let collect = |d: &ModuleData<f64>| {
                    let v = std::cell::RefCell::new(Vec::new());
                    let _ = d.map(&|x: f64| v.borrow_mut().push(x));
                    v.into_inner()
                };
                let (a, b) = (collect(&m.data), collect(&back));
                assert_eq!(a.len(), b.len());
                let close = |a: f64, b: f64| (a - b).abs() <= f32::EPSILON as f64 * a.abs();
                let errs: Vec<_> = a.into_iter().zip(b).filter(|&(a, b)| !close(a, b)).collect();
                assert!(errs.is_empty(), "{}: {errs:?}", m.name());
            }
        }
    }

    #[test]
    fn lwa4p_module_chain_equals_the_tab_3_4_dh_kinematics() {
        let a = load_assembly("lwa4p", None).unwrap();
        let dh = tab_3_4_dh();
        let mut seed = 7;
        for _ in 0..50 {
            let q: Vec<f64> = (0..6).map(|_| (pseudo_random(&mut seed) - 0.5) * 6.0).collect();
            let (_, tool) = chain(&a.modules, &q);
            let fk = dh.iter().zip(&q).fold(Isometry3::identity(), |t, (j, &qi)| t * j.transform(qi));
            assert!((tool.to_homogeneous() - fk.to_homogeneous()).abs().max() < 1e-12, "q = {q:?}");
        }
    }

    #[test]
    fn lwa4p_link_bodies_equal_tab_3_4_about_the_com() {
        let a = load_assembly("lwa4p", None).unwrap();
        // Link k's body: joint k's distal body (k = 1..5), the end effector's body (k = 6).
        let mut links = Vec::new();
        for m in &a.modules {
            for (b, _) in bodies(&m.data) {
                if b.mass > 0.0 {
                    links.push(b);
                }
            }
        }
        assert_eq!(links.len(), 6);
        for (k, b) in links.iter().enumerate() {
            let (mass, com, _) = TAB_3_4_LINKS[k];
            assert_eq!(b.mass, mass);
            assert_eq!(b.com, com);
            let c = Vector3::from(com);
            let ic = matrix(&b.inertia) - mass * (c.norm_squared() * Matrix3::identity() - c * c.transpose());
            assert!((ic - tab_3_4_inertia(k)).abs().max() < 1e-15, "link {}", k + 1);
        }
        // Drive data of Tab. 3.4.
        let drives: Vec<Drive<f64>> = a
            .modules
            .iter()
            .flat_map(|m| m.data.units.iter())
            .filter_map(|u| match u {
                Unit::Joint { unit, .. } => Some(unit.drive),
                _ => None,
            })
            .collect();
        let tab = [
            (15.68, 7.14, 5.23e-5, 160.0, 0.0429),
            (13.91, 5.1, 5.23e-5, 160.0, 0.0429),
            (17.89, 6.84, 5.23e-5, 160.0, 0.0429),
            (13.63, 6.91, 5.23e-5, 160.0, 0.0429),
            (4.45, 2.12, 1.7e-5, 100.0, 0.1),
            (4.67, 2.33, 1.7e-5, 100.0, 0.1),
        ];
        for (d, t) in drives.iter().zip(tab) {
            assert_eq!((d.viscous, d.coulomb, d.rotor_inertia, d.gear_ratio, d.torque_constant), t);
        }
    }

    #[test]
    fn lwa4p_end_effector_bounds_enclose_the_tab_3_4_ranges_about_the_origin() {
        let c = builtin_catalog("lwa4p").unwrap();
        let Unit::Link { bounds: Some(b), .. } = c.module("lwa4p-gripper").unwrap().data.units[0] else { panic!() };
        assert_eq!((b.mass.lo, b.mass.hi), (1.5, 3.0));
        assert_eq!((b.com[2].lo, b.com[2].hi), (-0.042, 0.042));
        let mut seed = 3;
        for _ in 0..1000 {
            let mut r = |lo: f64, hi: f64| lo + (hi - lo) * pseudo_random(&mut seed);
            let m = r(1.5, 3.0);
            let cz = r(-0.042, 0.042);
            let ic = Matrix3::from_diagonal(&Vector3::new(r(1.9e-3, 3.8e-3), r(1.8e-3, 3.6e-3), r(0.63e-3, 1.26e-3)));
            let cv = Vector3::new(0.0, 0.0, cz);
            let io = ic + m * (cv.norm_squared() * Matrix3::identity() - cv * cv.transpose());
            let bm = b.inertia.matrix();
            for i in 0..3 {
                for j in 0..3 {
                    assert!(bm[i][j].lo <= io[(i, j)] && io[(i, j)] <= bm[i][j].hi);
                }
            }
        }
        // The enclosure is tight for this diagonal case: [1.9e-3, 3.8e-3 + 3 · 0.042²].
        assert!((b.inertia.xx.hi - (3.8e-3 + 3.0 * 0.042 * 0.042)).abs() < 1e-15);
        assert!((b.inertia.xx.lo - 1.9e-3).abs() < 1e-15);
    }

    #[test]
    fn kit_assemblies_cover_every_axis_relation_and_a_prismatic_joint() {
        use Relation::*;
        let expect = [
            ("kit/I", vec![Intersecting]),
            ("kit/II", vec![Parallel, Parallel]),
            ("kit/III", vec![Overlapping, Intersecting, Intersecting]),
            ("kit/IV", vec![Skew, Parallel, Intersecting, Intersecting]),
            ("kit/V", vec![Overlapping, Intersecting, Intersecting, Intersecting, Intersecting]),
            ("kit/VI", vec![Intersecting, Skew, Skew, Skew, Intersecting, Intersecting]),
        ];
        for (name, rel) in &expect {
            assert_eq!(&relations(name), rel, "{name}");
        }
        let prismatic = ["kit/II", "kit/V"].iter().all(|n| {
            let a = load_assembly(n, None).unwrap();
            chain(&a.modules, &[0.0; MAX_DOF]).0.iter().any(|x| x.joint_type == JointType::Prismatic)
        });
        assert!(prismatic);
        // tum2r: connector A and C give parallel axes, B and D perpendicular (skew: offset H5).
        assert_eq!(relations("tum2r/A"), [Parallel]);
        assert_eq!(relations("tum2r/C"), [Parallel]);
        assert_eq!(relations("tum2r/B"), [Skew]);
        assert_eq!(relations("tum2r/D"), [Skew]);
    }

    #[test]
    fn planar_arms_move_in_the_vertical_plane() {
        for name in ["planar2", "planar2-elastic", "planar6-elastic", "tum2r/A"] {
            let a = load_assembly(name, None).unwrap();
            let (axes, _) = chain(&a.modules, &[0.3; MAX_DOF]);
            for x in &axes {
                assert!(x.dir.z.abs() < 1e-12, "{name}: joint axis {:?} is not horizontal", x.dir);
            }
        }
        let a = load_assembly("planar2", None).unwrap();
        let (_, tool) = chain(&a.modules, &[0.0, 0.0]);
        assert!((tool.translation.vector - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        // Positive q1 lifts the arm (eq. 3.43: g1 ∝ cos q1 with the arm horizontal at q = 0).
        let (_, tool) = chain(&a.modules, &[0.1, 0.0]);
        assert!(tool.translation.vector.z > 0.0);
    }

    #[test]
    fn elastic_arms_have_the_section_4_7_1_parameters() {
        for name in ["planar2-elastic", "planar6-elastic"] {
            let c = builtin_catalog(name).unwrap();
            let Unit::Joint { unit, elastic: Some(e), .. } = c.modules[1].data.units[0] else { panic!() };
            assert_eq!(e.stiffness, 4650.0);
            assert!((unit.drive.gear_ratio.powi(2) * unit.drive.rotor_inertia - 0.5).abs() < 1e-12);
            let Unit::Link { unit: l, .. } = c.modules[2].data.units[0] else { panic!() };
            assert_eq!((l.kinematics.a, l.body.mass), (0.5, 2.5));
            // About the joint axis: m l²/3 + m r²/4 for a solid cylinder.
            assert!((l.body.inertia.zz - (2.5 * 0.25 / 3.0 + 2.5 * 0.025f64.powi(2) / 4.0)).abs() < 1e-15);
        }
    }

    // ---- through the synthesis --------------------------------------------------------------

    fn wrap(a: f64) -> f64 {
        let t = a.rem_euclid(2.0 * std::f64::consts::PI);
        if t > std::f64::consts::PI {
            t - 2.0 * std::f64::consts::PI
        } else {
            t
        }
    }

    #[test]
    fn lwa4p_synthesizes_to_tab_3_4() {
        let a = load_assembly("lwa4p", None).unwrap();
        let m = crate::synthesis::synthesize(&a.modules).unwrap().model;
        let tol = 1e-12;
        assert!((m.base.to_homogeneous() - Matrix4::identity()).abs().max() < tol, "base = D-H frame 0 = world");
        assert!((m.tool.to_homogeneous() - Matrix4::identity()).abs().max() < tol, "tool = D-H frame 6");
        for (k, (got, want)) in m.joints.iter().zip(tab_3_4_dh()).enumerate() {
            let at = format!("row {}: {got:?} vs {want:?}", k + 1);
            assert_eq!(got.joint_type, JointType::Revolute, "{at}");
            assert!(wrap(got.alpha - want.alpha).abs() < tol, "α, {at}");
            assert!((got.a - want.a).abs() < tol, "a, {at}");
            assert!((got.d - want.d).abs() < tol, "d, {at}");
            assert!(wrap(got.theta - want.theta).abs() < tol, "θ − q, {at}");
        }
        assert_eq!(m.links.len(), 6);
        for (k, l) in m.links.iter().enumerate() {
            let (mass, com, _) = TAB_3_4_LINKS[k];
            assert!((l.mass - mass).abs() < tol, "m_{}", k + 1);
            assert!((l.com - Vector3::from(com)).abs().max() < tol, "c_{}: {:?}", k + 1, l.com);
            assert!((l.inertia - tab_3_4_inertia(k)).abs().max() < tol, "I_{}: {}", k + 1, l.inertia);
        }
        let d: Vec<_> = m
            .links
            .iter()
            .map(|l| {
                (l.drive.viscous, l.drive.coulomb, l.drive.rotor_inertia, l.drive.gear_ratio, l.drive.torque_constant)
            })
            .collect();
        let tab = [
            (15.68, 7.14, 5.23e-5, 160.0, 0.0429),
            (13.91, 5.1, 5.23e-5, 160.0, 0.0429),
            (17.89, 6.84, 5.23e-5, 160.0, 0.0429),
            (13.63, 6.91, 5.23e-5, 160.0, 0.0429),
            (4.45, 2.12, 1.7e-5, 100.0, 0.1),
            (4.67, 2.33, 1.7e-5, 100.0, 0.1),
        ];
        assert_eq!(d, tab, "β_v, β_c, I_m, σ_r, σ_m of Tab. 3.4");
        // [Δ]: only the end effector (link 6) is uncertain, and its interval link parameters
        // enclose the Tab. 3.4 ranges.
        let b = m.bounds.expect("the gripper carries bounds");
        for l in &b[..5] {
            assert!(l.mass.width() < 1e-12);
        }
        let b6 = &b[5];
        assert!(b6.mass.contains(1.5) && b6.mass.contains(3.0));
        assert!(b6.com[2].contains(-0.042) && b6.com[2].contains(0.042));
        assert!(b6.com[2].width() < 0.084 + 1e-12, "the gripper is the only massive part: exact range {:?}", b6.com[2]);
        for (i, (lo, hi)) in [(1.9e-3, 3.8e-3), (1.8e-3, 3.6e-3), (0.63e-3, 1.26e-3)].into_iter().enumerate() {
            assert!(
                b6.inertia[i][i].contains(lo) && b6.inertia[i][i].contains(hi),
                "I6[{i}][{i}] = {:?}",
                b6.inertia[i][i]
            );
        }
    }

    #[test]
    fn planar2_synthesizes_to_the_tab_3_2_arm_with_its_uncertainty() {
        let a = load_assembly("planar2", None).unwrap();
        let m = crate::synthesis::synthesize(&a.modules).unwrap().model;
        let tol = 1e-12;
        for j in &m.joints {
            assert!((j.a - 1.0).abs() < tol && j.alpha.abs() < tol && j.d.abs() < tol && j.theta.abs() < tol, "{j:?}");
        }
        // The joint axes are horizontal in the world: gravity acts in the plane of motion.
        assert!((m.base * Vector3::z()).z.abs() < tol);
        for (l, mass) in m.links.iter().zip([10.0, 5.0]) {
            // D-H frame i sits at the end of link i: the COM is 0.5 m behind it.
            assert!((l.mass - mass).abs() < tol);
            assert!((l.com - Vector3::new(-0.5, 0.0, 0.0)).norm() < tol, "{:?}", l.com);
            assert!((l.inertia[(2, 2)] - 10.0 / 12.0).abs() < tol, "{}", l.inertia);
            assert_eq!((l.drive.viscous, l.drive.coulomb, l.drive.rotor_inertia), (0.0, 0.0, 0.0));
        }
        let b = m.bounds.expect("link 2 carries bounds");
        assert!(b[0].mass.width() < tol && b[0].inertia[2][2].width() < tol, "link 1 is exact");
        let b2 = &b[1];
        assert!(b2.mass.contains(5.0) && b2.mass.contains(10.0), "{:?}", b2.mass);
        // lc₂ ∈ [0.5, 0.525] from joint 2, i.e. 0.5 … 0.475 m behind D-H frame 2 at the link tip.
        assert!(b2.com[0].contains(-0.5) && b2.com[0].contains(-0.475), "{:?}", b2.com[0]);
        assert!(b2.com[0].width() < 0.025 + 1e-12, "a single massive part gives the exact range: {:?}", b2.com[0]);
        assert!(
            b2.inertia[2][2].contains(10.0 / 12.0) && b2.inertia[2][2].contains(25.0 / 12.0),
            "{:?}",
            b2.inertia[2][2]
        );
    }

    #[test]
    fn builtin_assemblies_synthesize_and_the_kit_covers_every_axis_relation_and_a_prismatic_joint() {
        use crate::synthesis::AxisRelation as A;
        let mut seen = Vec::new();
        let mut prismatic = false;
        for info in builtin_assemblies() {
            let a = load_assembly(&info.name, None).unwrap();
            let syn = crate::synthesis::synthesize(&a.modules).unwrap_or_else(|e| panic!("{}: {e}", info.name));
            assert_eq!(syn.model.dof(), info.dof, "{}", info.name);
            // Relations between consecutive joint axes (the last entry relates joint N to the tool).
            let joints = &syn.relations[..info.dof - 1];
            // The synthesis agrees with the independent module-chain classification.
            let mine: Vec<_> = relations(&info.name)
                .into_iter()
                .map(|r| match r {
                    Relation::Parallel => A::Parallel,
                    Relation::Intersecting => A::Intersecting,
                    Relation::Overlapping => A::Overlapping,
                    Relation::Skew => A::Skew,
                })
                .collect();
            assert_eq!(joints, &mine[..], "{}", info.name);
            if info.catalog != "kit" {
                continue;
            }
            for r in joints {
                if !seen.contains(r) {
                    seen.push(*r);
                }
            }
            prismatic |= syn.model.joints.iter().any(|j| j.joint_type == JointType::Prismatic);
        }
        assert_eq!(seen.len(), 4, "{seen:?}");
        assert!(prismatic);
    }

    // ---- angles --------------------------------------------------------------------------------

    #[test]
    fn angles_parse_totally() {
        use std::f64::consts::PI;
        for (t, v) in [
            ("pi", PI),
            ("-pi", -PI),
            ("pi/2", PI / 2.0),
            ("-pi/2", -PI / 2.0),
            ("3*pi/4", 3.0 * PI / 4.0),
            ("3pi/4", 3.0 * PI / 4.0),
            ("2pi", 2.0 * PI),
            ("90deg", PI / 2.0),
            ("-12.5 deg", -12.5f64.to_radians()),
            ("0.3rad", 0.3),
            ("1.5", 1.5),
            ("+pi", PI),
            (" - pi / 2 ", -PI / 2.0),
            ("1e-3", 1e-3),
        ] {
            assert_eq!(parse_angle(t), Ok(v), "{t}");
        }
        for t in ["", "pi/0", "nan", "inf", "-inf", "2x", "--1", "pi*2", "deg", "pipi", "1/2", "pi/", "1e400"] {
            assert!(parse_angle(t).is_err(), "{t:?} should be rejected");
        }
    }

    // ---- bad inputs ------------------------------------------------------------------------------

    const GOOD: &str = r#"
name = "t"

[[modules]]
type_id = 1
name = "t-base"

[[modules.units]]
kind = "link"

[[modules]]
type_id = 2
name = "t-joint"

[[modules.units]]
kind = "joint"
joint_type = "revolute"
distal = { p = -0.1 }
distal_body = { mass = 1.0, com = [0, 0, -0.05], inertia = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.005]] }
drive = { gear_ratio = 100, torque_constant = 0.1 }
limits = { position_min = "-pi", position_max = "pi", velocity_max = 1, torque_max = 10, current_max = 1 }

[[modules]]
type_id = 3
name = "t-fork"

[[modules.units]]
kind = "link"
kinematics = { p = -0.1 }

[[modules.alt_outputs]]
alpha = "90deg"
"#;

    fn with(text: &str, from: &str, to: &str) -> String {
        assert!(text.contains(from), "{from}");
        text.replacen(from, to, 1)
    }

    fn invalid(text: &str) -> Vec<Problem> {
        match parse_catalog(text, "t.toml") {
            Err(CatalogError::Invalid { origin, problems }) => {
                assert_eq!(origin, "t.toml");
                problems
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn good_test_catalog_parses_with_angles_and_alt_outputs() {
        let c = parse_catalog(GOOD, "t.toml").unwrap();
        assert_eq!(c.modules.len(), 3);
        assert_eq!(c.modules[2].data.connector_count(), 2);
        assert_eq!(c.modules[2].data.alt_outputs[0].alpha, std::f64::consts::FRAC_PI_2);
        let Unit::Joint { limits, .. } = c.modules[1].data.units[0] else { panic!() };
        assert_eq!(limits.position_min, -std::f64::consts::PI);
    }

    #[test]
    fn unknown_field_is_a_toml_error_naming_module_unit_and_field() {
        let text = with(GOOD, "drive = { gear_ratio", "stifness = 3\ndrive = { gear_ratio");
        let e = parse_catalog(&text, "t.toml").unwrap_err();
        let CatalogError::Toml { origin, location, message } = &e else { panic!("{e:?}") };
        assert_eq!(origin, "t.toml");
        assert_eq!(location, "module #1 (`t-joint`), unit 0: ");
        assert!(message.contains("stifness"), "{message}");
        assert!(e.to_string().contains("t-joint"));

        let text = with(GOOD, "alpha = \"90deg\"", "alpha = \"90deg\"\nbeta = 1");
        let e = parse_catalog(&text, "t.toml").unwrap_err();
        assert!(
            matches!(&e, CatalogError::Toml { location, .. } if location == "module #2 (`t-fork`), output connector 1: "),
            "{e}"
        );
        let text = format!(
            "{GOOD}\n[[assemblies]]\nname = \"x\"\nmodules = [{{ type = \"t-joint\", serial = 1, conector = 1 }}]\n"
        );
        let e = parse_catalog(&text, "t.toml").unwrap_err();
        assert!(
            matches!(&e, CatalogError::Toml { location, message, .. } if location == "assembly #0 (`x`): " && message.contains("conector")),
            "{e}"
        );
    }

    #[test]
    fn malformed_angle_is_a_toml_error_naming_the_value() {
        let text = with(GOOD, r#"position_max = "pi""#, r#"position_max = "pie""#);
        let e = parse_catalog(&text, "t.toml").unwrap_err();
        assert!(matches!(&e, CatalogError::Toml { location, .. } if location.contains("t-joint")), "{e}");
        assert!(e.to_string().contains("\"pie\""), "{e}");
    }

    #[test]
    fn non_symmetric_inertia_names_module_unit_and_field() {
        let text = with(GOOD, "[0, 0.01, 0], [0, 0, 0.005]", "[0.002, 0.01, 0], [0, 0, 0.005]");
        let p = invalid(&text);
        let hit = p
            .iter()
            .find(|p| matches!(p.kind, ProblemKind::Data(pv::ProblemKind::InertiaNotSymmetric { .. })))
            .unwrap_or_else(|| panic!("{p:?}"));
        assert_eq!((hit.module, hit.module_type.as_deref(), hit.unit), (Some(1), Some("t-joint"), Some(0)));
        assert_eq!(hit.field, "distal_body.inertia");
    }

    #[test]
    fn negative_mass_names_module_unit_and_field() {
        let text = with(GOOD, "mass = 1.0", "mass = -1.0");
        let p = invalid(&text);
        let hit = p.iter().find(|p| p.field.contains("mass")).unwrap_or_else(|| panic!("{p:?}"));
        assert_eq!((hit.module, hit.module_type.as_deref(), hit.unit), (Some(1), Some("t-joint"), Some(0)));
        assert!(hit.field.contains("distal_body"), "{}", hit.field);
        assert_eq!(hit.value, "-1");
        assert!(hit.to_string().contains("t.toml: module #1 (`t-joint`) unit 0 distal_body.mass"), "{hit}");
    }

    #[test]
    fn catalog_level_problems_are_all_collected() {
        let text = with(GOOD, "type_id = 3\nname = \"t-fork\"", "type_id = 2\nname = \"t-joint\"");
        let text = with(&text, "name = \"t-base\"", "name = \"t-base-with-a-name-longer-than-24\"");
        let p = invalid(&text);
        let kinds: Vec<_> = p.iter().map(|p| &p.kind).collect();
        assert!(kinds.contains(&&ProblemKind::DuplicateModuleType { first: 1 }), "{p:?}");
        assert!(kinds.contains(&&ProblemKind::DuplicateTypeId { first: 1 }), "{p:?}");
        assert!(kinds.iter().any(|k| matches!(k, ProblemKind::NameTooLong { .. })), "{p:?}");
    }

    #[test]
    fn angle_string_on_a_prismatic_limit_and_duplicate_assembly_are_problems() {
        let text = with(GOOD, "joint_type = \"revolute\"", "joint_type = \"prismatic\"");
        let p = invalid(&text);
        let fields: Vec<_> =
            p.iter().filter(|p| p.kind == ProblemKind::AngleForLength).map(|p| p.field.as_str()).collect();
        assert_eq!(fields, ["limits.position_min", "limits.position_max"], "{p:?}");
        let asm = "\n[[assemblies]]\nname = \"x\"\nmodules = [{ type = \"t-joint\", serial = 1 }]\n";
        let p = invalid(&format!("{GOOD}{asm}{asm}"));
        assert_eq!(
            p.iter().map(|p| (&p.kind, p.assembly.as_deref())).collect::<Vec<_>>(),
            [(&ProblemKind::DuplicateAssembly, Some("x"))]
        );
    }

    #[test]
    fn too_many_units_and_alt_outputs_on_a_joint_are_problems() {
        let five = "[[modules.units]]\nkind = \"link\"\n".repeat(4);
        let text = with(GOOD, "[[modules.alt_outputs]]", &format!("{five}[[modules.alt_outputs]]"));
        let p = invalid(&text);
        assert!(
            p.iter().any(|p| p.kind == ProblemKind::TooManyUnits { count: 5, max: MAX_UNITS } && p.module == Some(2)),
            "{p:?}"
        );
        let text = format!("{GOOD}\n[[modules.alt_outputs]]\n[[modules.alt_outputs]]\n[[modules.alt_outputs]]\n");
        let p = invalid(&text);
        assert!(p.iter().any(|p| matches!(p.kind, ProblemKind::TooManyConnectors { count: 5, .. })), "{p:?}");
        let text = with(
            GOOD,
            "limits = { position_min = \"-pi\"",
            "[[modules.alt_outputs]]\n[modules.units.limits]\nposition_min = \"-pi\"",
        );
        // (that moves `limits` out of the unit: the unit then misses its limits → a TOML error)
        assert!(matches!(parse_catalog(&text, "t.toml"), Err(CatalogError::Toml { .. })));
    }

    fn assembly_problems(modules: &str) -> Vec<Problem> {
        let catalog = parse_catalog(GOOD, "t.toml").unwrap();
        let file = parse_assembly(&format!("catalog = \"t.toml\"\nmodules = [{modules}]"), "dir/arm.toml").unwrap();
        assert_eq!(file.assembly.name, "arm");
        let problems = validate_assembly(&catalog, &file.assembly);
        assert_eq!(catalog.instantiate(&file.assembly).is_err(), !problems.is_empty());
        problems
    }

    #[test]
    fn assembly_problems_name_module_index_and_field() {
        let ok = r#"{ type = "t-base", serial = 1 }, { type = "t-joint", serial = 2 }, { type = "t-fork", serial = 3, connector = 1 }"#;
        assert_eq!(assembly_problems(ok), []);

        let p = assembly_problems(r#"{ type = "t-base", serial = 1 }, { type = "t-jiont", serial = 2 }"#);
        assert_eq!(p.len(), 2, "{p:?}"); // unknown type, and then no joints
        assert_eq!((p[0].module, p[0].field.as_str(), &p[0].kind), (Some(1), "type", &ProblemKind::UnknownModuleType));
        assert!(p[0].value.contains("t-jiont"));
        assert_eq!(p[1].kind, ProblemKind::NoJoints);

        let p =
            assembly_problems(r#"{ type = "t-joint", serial = 2 }, { type = "t-fork", serial = 3, connector = 2 }"#);
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].kind, ProblemKind::Data(pv::ProblemKind::MissingConnector { requested: 2, available: 2 }));
        assert_eq!((p[0].module, p[0].module_type.as_deref(), p[0].value.as_str()), (Some(1), Some("t-fork"), "2"));
        assert_eq!(p[0].assembly.as_deref(), Some("arm"));

        let p = assembly_problems(r#"{ type = "t-joint", serial = 2 }, { type = "t-joint", serial = 2 }"#);
        assert_eq!(
            p.iter().map(|p| (&p.kind, p.module)).collect::<Vec<_>>(),
            [(&ProblemKind::DuplicateSerial { first: 0 }, Some(1))]
        );

        let many: Vec<String> = (0..17).map(|i| format!("{{ type = \"t-joint\", serial = {i} }}")).collect();
        let p = assembly_problems(&many.join(", "));
        assert_eq!(
            p.iter().map(|p| &p.kind).collect::<Vec<_>>(),
            [&ProblemKind::TooManyJoints { count: 17, max: MAX_DOF }]
        );

        assert_eq!(assembly_problems("").iter().map(|p| &p.kind).collect::<Vec<_>>(), [&ProblemKind::EmptyAssembly]);
    }

    #[test]
    fn bad_named_assembly_makes_the_catalog_invalid() {
        let text = format!(
            "{GOOD}\n[[assemblies]]\nname = \"x\"\nmodules = [{{ type = \"t-joint\", serial = 1, connector = 1 }}]\n"
        );
        let p = invalid(&text);
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].assembly.as_deref(), Some("x"));
        assert!(matches!(
            p[0].kind,
            ProblemKind::Data(pv::ProblemKind::MissingConnector { requested: 1, available: 1 })
        ));
    }

    #[test]
    fn validate_files_reports_catalog_and_assembly_problems_together() {
        let dir = std::env::temp_dir().join(format!("modrob-validate-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("t.toml"), with(GOOD, "mass = 1.0", "mass = -1.0")).unwrap();
        std::fs::write(dir.join("a.toml"), "catalog = \"t.toml\"\nmodules = [{ type = \"t-nope\", serial = 1 }]")
            .unwrap();
        let p = validate_files(&dir.join("t.toml"), Some(&dir.join("a.toml"))).unwrap();
        assert!(p.iter().any(|p| p.field.contains("mass") && p.module_type.as_deref() == Some("t-joint")), "{p:?}");
        assert!(
            p.iter().any(|p| p.kind == ProblemKind::UnknownModuleType && p.assembly.as_deref() == Some("a")),
            "{p:?}"
        );
        assert_eq!(validate_files(Path::new("kit"), None).unwrap(), []);
        assert!(matches!(validate_files(&dir.join("missing.toml"), None), Err(CatalogError::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn assembly_files_load_with_a_builtin_a_relative_or_an_explicit_catalog() {
        let dir = std::env::temp_dir().join(format!("modrob-catalog-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("sub/t.toml"), GOOD).unwrap();
        let arm = r#"{ type = "t-base", serial = 1 }, { type = "t-joint", serial = 2 }"#;
        std::fs::write(dir.join("rel.toml"), format!("catalog = \"sub/t.toml\"\nmodules = [{arm}]")).unwrap();
        std::fs::write(
            dir.join("kit.toml"),
            "name = \"pan-tilt\"\ncatalog = \"kit\"\nmodules = [{ type = \"kit-base\", serial = 1 }, { type = \"kit-joint2-small\", serial = 2 }]",
        )
        .unwrap();

        let a = load_assembly(dir.join("rel.toml").to_str().unwrap(), None).unwrap();
        assert_eq!((a.name.as_str(), a.catalog.as_str(), a.modules.len()), ("rel", "t", 2));
        assert_eq!(a.modules[1].data.identity.serial, 2);

        let a = load_assembly(dir.join("kit.toml").to_str().unwrap(), None).unwrap();
        assert_eq!((a.name.as_str(), a.catalog.as_str()), ("pan-tilt", "kit"));

        // An explicit catalog overrides the file's reference; its named assemblies are found too.
        let a = load_assembly(dir.join("rel.toml").to_str().unwrap(), Some(&dir.join("sub/t.toml"))).unwrap();
        assert_eq!(a.catalog, "t");
        let e = load_assembly(dir.join("kit.toml").to_str().unwrap(), Some(&dir.join("sub/t.toml"))).unwrap_err();
        assert!(e.problems().iter().any(|p| p.kind == ProblemKind::UnknownModuleType), "{e}");
        let e = load_assembly("nope", Some(&dir.join("sub/t.toml"))).unwrap_err();
        assert!(matches!(e, CatalogError::UnknownAssembly { .. }), "{e}");

        std::fs::write(dir.join("bad.toml"), format!("catalog = \"nowhere.toml\"\nmodules = [{arm}]")).unwrap();
        let e = load_assembly(dir.join("bad.toml").to_str().unwrap(), None).unwrap_err();
        assert!(matches!(e, CatalogError::UnknownCatalog { .. }), "{e}");
        let e = load_assembly(dir.join("rel.toml").to_str().unwrap(), Some(&dir.join("missing.toml"))).unwrap_err();
        assert!(matches!(e, CatalogError::Io { .. }), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
