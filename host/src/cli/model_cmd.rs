//! `modrob model`: synthesize and print the model of an assembly.
use super::CmdResult;
use crate::interval::Interval;
use crate::model::catalog;
use crate::model::synthesis::{synthesize, Synthesis};
use nalgebra::Isometry3;
use protocol::JointType;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::ExitCode;

/// Synthesize the kinematic and dynamic model of an assembly from its module data (thesis Alg. 1,
/// eqs. 2.6–2.26, §3.4.3) and print the D-H table, base/tool transforms and link parameters.
#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Built-in assembly name (see `modrob assemblies`) or path to an assembly TOML file.
    #[arg(long, short)]
    pub assembly: String,
    /// Catalog TOML file to resolve the assembly's module types in (default: the catalog the
    /// assembly names).
    #[arg(long, short)]
    pub catalog: Option<PathBuf>,
    /// Print one JSON document on stdout (SI units; matrices row-major).
    #[arg(long)]
    pub json: bool,
}

fn matrix4(t: &Isometry3<f64>) -> Value {
    let m = t.to_homogeneous();
    json!((0..4).map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>())
}

fn interval(i: &Interval) -> Value {
    json!([i.lo, i.hi])
}

/// The JSON document of `modrob model --json` (format in the README).
pub fn model_json(name: &str, syn: &Synthesis) -> Value {
    let m = &syn.model;
    let joints: Vec<Value> = m
        .joints
        .iter()
        .zip(&m.ext_dh)
        .map(|(j, e)| {
            json!({
                "type": match j.joint_type { JointType::Revolute => "revolute", JointType::Prismatic => "prismatic" },
                "a": j.a, "alpha": j.alpha, "d": j.d, "theta": j.theta,
                "gamma": e.gamma, "p": e.p, "n": e.n,
            })
        })
        .collect();
    let links: Vec<Value> = m
        .links
        .iter()
        .map(|l| {
            json!({
                "mass": l.mass,
                "com": [l.com.x, l.com.y, l.com.z],
                "inertia": (0..3).map(|r| (0..3).map(|c| l.inertia[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
                "viscous": l.drive.viscous,
                "coulomb": l.drive.coulomb,
                "rotor_inertia": l.drive.rotor_inertia,
                "gear_ratio": l.drive.gear_ratio,
                "torque_constant": l.drive.torque_constant,
                "stiffness": l.elastic.map(|e| e.stiffness),
            })
        })
        .collect();
    let bounds = m.bounds.as_ref().map(|b| {
        json!({"links": b.iter().map(|l| json!({
            "mass": interval(&l.mass),
            "com": l.com.iter().map(interval).collect::<Vec<_>>(),
            "inertia": l.inertia.iter().map(|row| row.iter().map(interval).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "viscous": interval(&l.viscous),
            "coulomb": interval(&l.coulomb),
            "rotor_inertia": interval(&l.rotor_inertia),
        })).collect::<Vec<_>>()})
    });
    json!({
        "assembly": name,
        "dof": m.dof(),
        "joints": joints,
        "axis_relations": syn.relations,
        "base": matrix4(&m.base),
        "tool": matrix4(&m.tool),
        "links": links,
        "bounds": bounds,
    })
}

/// Readable table of a model.
pub fn model_table(name: &str, syn: &Synthesis) -> String {
    use std::fmt::Write;
    let m = &syn.model;
    let mut s = String::new();
    let _ = writeln!(s, "assembly {name}: {} joints", m.dof());
    let _ = writeln!(s, "\nD-H table (θ and d at q = 0; SI units)");
    let _ = writeln!(
        s,
        "  i  type        a          alpha      d          theta      gamma      p          n          next axis"
    );
    for (i, ((j, e), r)) in m.joints.iter().zip(&m.ext_dh).zip(&syn.relations).enumerate() {
        let t = match j.joint_type {
            JointType::Revolute => "revolute",
            JointType::Prismatic => "prismatic",
        };
        let _ = writeln!(
            s,
            "  {:<2} {:<10} {:>10.6} {:>10.6} {:>10.6} {:>10.6} {:>10.6} {:>10.6} {:>10.6} {:?}",
            i + 1,
            t,
            j.a,
            j.alpha,
            j.d,
            j.theta,
            e.gamma,
            e.p,
            e.n,
            r
        );
    }
    let _ = writeln!(s, "\nlink dynamics (COM in DH frame i, inertia about the COM in DH frame i axes)");
    let _ = writeln!(
        s,
        "  i  mass kg    com m                          Ixx      Iyy      Izz      Ixy      Ixz      Iyz      (kg m²)"
    );
    for (i, l) in m.links.iter().enumerate() {
        let t = &l.inertia;
        let _ = writeln!(
            s,
            "  {:<2} {:>8.4}  [{:>8.4} {:>8.4} {:>8.4}]   {:>8.5} {:>8.5} {:>8.5} {:>8.5} {:>8.5} {:>8.5}",
            i + 1,
            l.mass,
            l.com.x,
            l.com.y,
            l.com.z,
            t[(0, 0)],
            t[(1, 1)],
            t[(2, 2)],
            t[(0, 1)],
            t[(0, 2)],
            t[(1, 2)]
        );
    }
    let _ = writeln!(s, "\ndrives");
    let _ = writeln!(s, "  i  gear     torque-const  rotor-inertia  viscous   coulomb   stiffness");
    for (i, l) in m.links.iter().enumerate() {
        let d = &l.drive;
        let k = l.elastic.map(|e| format!("{}", e.stiffness)).unwrap_or_else(|| "rigid".into());
        let _ = writeln!(
            s,
            "  {:<2} {:>7.2}  {:>12.5}  {:>13.3e}  {:>8.3}  {:>8.3}  {}",
            i + 1,
            d.gear_ratio,
            d.torque_constant,
            d.rotor_inertia,
            d.viscous,
            d.coulomb,
            k
        );
    }
    let _ = writeln!(s, "\nbase (DH frame 0 in world):\n{}", m.base.to_homogeneous());
    let _ = writeln!(s, "tool (in DH frame N):\n{}", m.tool.to_homogeneous());
    if m.bounds.is_some() {
        let _ = writeln!(s, "parameter bounds present: see --json \"bounds\"");
    }
    s
}

pub fn run(args: &ModelArgs) -> CmdResult {
    let loaded = catalog::load_assembly(&args.assembly, args.catalog.as_deref())?;
    let syn = synthesize(&loaded.modules)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&model_json(&loaded.name, &syn))?);
    } else {
        print!("{}", model_table(&loaded.name, &syn));
    }
    Ok(ExitCode::SUCCESS)
}
