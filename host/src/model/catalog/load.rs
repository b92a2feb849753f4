//! The built-in catalogs (compiled in from `host/catalogs/`) and loading catalogs and
//! assemblies from files or by name.

use super::parse::*;
use super::*;

/// The built-in catalog files, compiled into the binary.
pub(super) const BUILTIN_FILES: [(&str, &str); 7] = [
    ("lwa4p", include_str!("../../../catalogs/lwa4p.toml")),
    ("planar2", include_str!("../../../catalogs/planar2.toml")),
    ("planar2-elastic", include_str!("../../../catalogs/planar2-elastic.toml")),
    ("planar6-elastic", include_str!("../../../catalogs/planar6-elastic.toml")),
    ("tum2r", include_str!("../../../catalogs/tum2r.toml")),
    ("kit", include_str!("../../../catalogs/kit.toml")),
    ("mixed7", include_str!("../../../catalogs/mixed7.toml")),
];

pub(super) fn builtins() -> &'static [Catalog] {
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

/// The built-in catalogs: `lwa4p`, `planar2`, `planar2-elastic`, `planar6-elastic`, `tum2r`, `kit`,
/// `mixed7`.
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

/// A catalog given on the command line: a catalog file, or else a built-in catalog name (a file
/// of that name wins, as for `modrob validate`). An unknown name lists the built-in ones.
pub fn load_catalog(name_or_path: &str) -> Result<Catalog, CatalogError> {
    let path = Path::new(name_or_path);
    if path.is_file() {
        return read_catalog(path);
    }
    builtin_catalog(name_or_path).ok_or_else(|| CatalogError::UnknownCatalog {
        name: name_or_path.to_string(),
        known: builtins().iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", "),
    })
}

/// Reads and parses a catalog file.
pub fn read_catalog(path: &Path) -> Result<Catalog, CatalogError> {
    let text = read(path)?;
    parse_catalog(&text, &path.display().to_string())
}

pub(super) fn read(path: &Path) -> Result<String, CatalogError> {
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
pub(super) fn catalog_ref(reference: &str, base_dir: &Path) -> Result<Catalog, CatalogError> {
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
