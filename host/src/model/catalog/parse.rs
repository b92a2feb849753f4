//! From TOML text to a [`Catalog`] or an [`AssemblyFile`]: deserialization with located errors,
//! unit conversion, the about-COM → about-origin transform of nominal inertias and the about-origin
//! → about-COM one of inertia bounds, collecting every problem.

use super::schema::*;
use super::*;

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
pub(super) fn build_catalog(text: &str, origin: &str) -> Result<(Catalog, Vec<Problem>), CatalogError> {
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

pub(super) fn entries(raw: Vec<EntryToml>) -> Vec<AssemblyEntry> {
    raw.into_iter()
        .map(|e| AssemblyEntry { module_type: e.module_type, serial: e.serial, connector: e.connector })
        .collect()
}

pub(super) fn from_toml<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, CatalogError> {
    toml::from_str(text).map_err(|e| CatalogError::Toml {
        origin: origin.to_string(),
        location: e.span().map(|s| locate(text, s.start)).unwrap_or_default(),
        message: e.to_string(),
    })
}

/// Which module (index and name) and unit, or which named assembly, a byte offset of a catalog
/// file lies in, as text for an error message: counts the `[[modules]]`, `[[modules.units]]` and
/// `[[assemblies]]` headers above it (tables written inline are not resolved further).
pub(super) fn locate(text: &str, offset: usize) -> String {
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
pub(super) struct Cx<'a> {
    pub(super) origin: &'a str,
    pub(super) module: usize,
    pub(super) module_type: &'a str,
    pub(super) problems: &'a mut Vec<Problem>,
}

impl Cx<'_> {
    pub(super) fn push(&mut self, unit: Option<usize>, field: &str, value: String, kind: ProblemKind) {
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

    pub(super) fn data(&mut self, p: pv::Problem) {
        self.push(p.unit, p.field, p.value.to_string(), ProblemKind::Data(p.kind));
    }

    pub(super) fn module(&mut self, m: &ModuleToml) -> ModuleData<f64> {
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

    pub(super) fn joint(&mut self, u: usize, j: &JointToml) -> Unit<f64> {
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
        let stop = j.stop.map(|s| s.0).unwrap_or_default();
        Unit::Joint { unit, limits, elastic, bounds, stop }
    }

    pub(super) fn link(&mut self, u: usize, l: &LinkToml) -> Unit<f64> {
        let body = self.body(u, &l.body, "body.inertia");
        let bounds = l.bounds.as_ref().map(|b| self.body_bounds(u, &body, b, "bounds.body.inertia"));
        Unit::Link { unit: LinkUnit { kinematics: link_kin(&l.kinematics), body }, bounds }
    }

    pub(super) fn body(&mut self, u: usize, b: &BodyToml, field: &'static str) -> RigidBody<f64> {
        pv::check_symmetric(&b.inertia, Some(self.module), Some(u), field, &mut |p| self.data(p));
        let mut body = RigidBody { mass: b.mass, com: b.com, inertia: inertia(&b.inertia) };
        if b.about == About::Com {
            body.inertia = steiner_to_origin(&body.inertia, b.mass, &b.com);
        }
        body
    }

    /// Tab. 3.1 bounds of a body as the record stores them (inertia about the centre of mass):
    /// `about = "com"` inertia bounds as written, `about = "origin"` ones converted to the
    /// enclosing about-COM bounds over the given mass and COM ranges
    /// ([`RigidBodyBounds::about_com_from_origin`]). An omitted entry is the nominal value in the
    /// same form (about the COM, or about the origin and then converted).
    pub(super) fn body_bounds(
        &mut self,
        u: usize,
        nominal: &RigidBody<f64>,
        b: &BodyBoundsToml,
        field: &'static str,
    ) -> RigidBodyBounds<f64> {
        let exact = RigidBodyBounds::exact(nominal);
        let mass = b.mass.map(bound).unwrap_or(exact.mass);
        let com = b.com.map(|c| c.map(bound)).unwrap_or(exact.com);
        let inertia = match (&b.inertia, b.about) {
            (Some(t), _) => {
                for end in 0..2 {
                    let m = t.map(|row| row.map(|e| e[end]));
                    pv::check_symmetric(&m, Some(self.module), Some(u), field, &mut |p| self.data(p));
                }
                let e = |i: usize, j: usize| bound(t[i][j]);
                Inertia { xx: e(0, 0), yy: e(1, 1), zz: e(2, 2), xy: e(0, 1), xz: e(0, 2), yz: e(1, 2) }
            }
            (None, About::Com) => exact.inertia,
            (None, About::Origin) => nominal.inertia.map(&|v| Bound { lo: v, hi: v }),
        };
        // Inverted or non-finite bounds are kept as written (protocol::validate reports them;
        // `about_com_from_origin` leaves such bounds unchanged).
        let bounds = RigidBodyBounds { mass, com, inertia };
        match b.about {
            About::Com => bounds,
            About::Origin => bounds.about_com_from_origin(),
        }
    }
}

pub(super) fn bound(v: [f64; 2]) -> Bound<f64> {
    Bound { lo: v[0], hi: v[1] }
}

pub(super) fn part(p: &PartToml) -> PartKinematics<f64> {
    PartKinematics { a: p.a, alpha: p.alpha.rad, p: p.p, n: p.n, delta: p.delta.rad }
}

pub(super) fn link_kin(k: &LinkKinToml) -> LinkKinematics<f64> {
    LinkKinematics { a: k.a, alpha: k.alpha.rad, p: k.p, n: k.n, delta_in: k.delta_in.rad, delta_out: k.delta_out.rad }
}

/// The upper triangle of a row-major tensor.
pub(super) fn inertia(m: &[[f64; 3]; 3]) -> Inertia<f64> {
    Inertia { xx: m[0][0], yy: m[1][1], zz: m[2][2], xy: m[0][1], xz: m[0][2], yz: m[1][2] }
}

/// `m (|c|² 1 − c cᵀ)`, the Steiner term as tensor entries.
pub(super) fn steiner_term(m: f64, c: &[f64; 3]) -> Inertia<f64> {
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
pub(super) fn steiner_to_origin(ic: &Inertia<f64>, m: f64, c: &[f64; 3]) -> Inertia<f64> {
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
