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
//! stop = { decelerate_ms = 100, damping = 2.0, hold = "brake" }   # optional; absent = brake at once
//! # a joint without brake: stop = { hold = "servo", kp = 200, kd = 5, time_ms = 3000 }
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
//! Bounds of a body (thesis Tab. 3.1, §3.4.3): `mass = [lo, hi]`, `com = [[lo, hi]; 3]`,
//! `inertia = [[[lo, hi]; 3]; 3]` (a symmetric tensor of intervals); each omitted entry is the
//! exact nominal value. The module data store inertia *bounds* about the part's centre of mass
//! (axes of the part frame; record version 3, see [`protocol::RigidBodyBounds`]), so
//! `about = "com"` — what Tab. 3.4 and CAD tolerances give — is the natural form: the bounds go
//! into the record as written. With `about = "origin"` (the default) the inertia bounds are taken
//! about the frame origin and converted to the about-COM bounds that enclose every
//! `I_o − m (|c|² 1 − c cᵀ)` with `I_o`, `m`, `c` in their ranges (entry-wise, outward rounded:
//! [`protocol::RigidBodyBounds::about_com_from_origin`]); they come out wider than bounds written
//! about the COM, because the box of about-origin values couples `I_o`, `m` and `c`. Joint bounds
//! have `proximal_body`, `distal_body` (body bounds as above) and
//! `drive = { viscous, coulomb, rotor_inertia }`.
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
//! [`MAX_DOF`](crate::model::MAX_DOF) joints.
//!
//! # Built-in catalogs (`host/catalogs/*.toml`, compiled in)
//! `lwa4p` (Tab. 3.4), `planar2` (§3.5, Tab. 3.2), `planar2-elastic` and `planar6-elastic`
//! (§4.7.1), `tum2r` (§4.8.1, Tab. 4.1/4.2), `kit` (a heterogeneous kit after Fig. 2.9). Each file
//! documents its modelling choices in its comments.

mod angle;
mod load;
mod parse;
mod schema;
mod validate;

#[cfg(test)]
mod tests;

pub use angle::parse_angle;
pub use load::{
    builtin_assemblies, builtin_catalog, builtin_catalogs, load_assembly, load_catalog, read_catalog, validate_files,
};
pub use parse::{parse_assembly, parse_catalog};
pub use validate::{validate_assembly, validate_catalog};

use crate::model::ModuleInstance;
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
    /// The assembly has more joints than [`MAX_DOF`](crate::model::MAX_DOF).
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
