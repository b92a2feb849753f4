//! `modrob validate`: report every problem of a catalog and, optionally, an assembly file.
use super::CmdResult;
use crate::model::catalog;
use std::path::PathBuf;
use std::process::ExitCode;

/// Check a catalog file (or built-in catalog name) and optionally an assembly file against it;
/// print every problem found (module index, unit, field, value). Exit code 1 if any.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// Catalog TOML file, or the name of a built-in catalog.
    #[arg(long, short)]
    pub catalog: PathBuf,
    /// Assembly TOML file to check against the catalog (its own `catalog` reference is ignored).
    #[arg(long, short)]
    pub assembly: Option<PathBuf>,
    /// Print one JSON document: `{"valid": bool, "problems": ["…", …]}`.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &ValidateArgs) -> CmdResult {
    let problems = catalog::validate_files(&args.catalog, args.assembly.as_deref())?;
    if args.json {
        let list: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
        println!("{}", serde_json::json!({"valid": problems.is_empty(), "problems": list}));
    } else if problems.is_empty() {
        println!("{}: valid", args.catalog.display());
    } else {
        for p in &problems {
            println!("{p}");
        }
        println!("{} problem(s)", problems.len());
    }
    Ok(if problems.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
