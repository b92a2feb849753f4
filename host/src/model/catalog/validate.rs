//! Checks of a catalog and of an assembly against it, beyond the module-data checks of
//! `protocol::validate`: what only a file or an assembly can get wrong.

use super::parse::*;
use super::*;
use crate::model::MAX_DOF;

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
