//! `modrob assemblies`: list the built-in assemblies.
use super::CmdResult;
use crate::model::catalog;
use std::process::ExitCode;

/// List the built-in assemblies with their catalog and number of joints.
#[derive(Debug, clap::Args)]
pub struct AssembliesArgs {
    /// Print one JSON array on stdout: `[{"name", "dof", "catalog"}, …]`.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &AssembliesArgs) -> CmdResult {
    let list = catalog::builtin_assemblies();
    if args.json {
        let v: Vec<_> =
            list.iter().map(|a| serde_json::json!({"name": a.name, "dof": a.dof, "catalog": a.catalog})).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("{:<20} {:>4}  catalog", "assembly", "dof");
        for a in &list {
            println!("{:<20} {:>4}  {}", a.name, a.dof, a.catalog);
        }
    }
    Ok(ExitCode::SUCCESS)
}
