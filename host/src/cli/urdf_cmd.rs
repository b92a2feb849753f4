//! `modrob urdf`: write the URDF of an assembled arm.
use super::CmdResult;
use crate::model::catalog;
use crate::model::synthesis::synthesize;
use std::path::PathBuf;
use std::process::ExitCode;

/// Write the URDF of an assembly: one link per D-H frame with its inertial, revolute/prismatic
/// joints with limits and friction, the tool frame as a last fixed link; drive data URDF has no
/// field for in `<!-- modrob: … -->` comments.
#[derive(Debug, clap::Args)]
pub struct UrdfArgs {
    /// Built-in assembly name (see `modrob assemblies`) or path to an assembly TOML file.
    #[arg(long, short)]
    pub assembly: String,
    /// Catalog TOML file to resolve the assembly's module types in.
    #[arg(long, short)]
    pub catalog: Option<PathBuf>,
    /// Output file (default: stdout).
    #[arg(long, short)]
    pub output: Option<PathBuf>,
}

pub fn run(args: &UrdfArgs) -> CmdResult {
    let loaded = catalog::load_assembly(&args.assembly, args.catalog.as_deref())?;
    let syn = synthesize(&loaded.modules)?;
    let text = crate::model::urdf::to_urdf(&syn.model, &loaded.name);
    match &args.output {
        Some(path) => {
            std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
