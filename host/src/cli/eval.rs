//! `modrob eval`: kinematics and dynamics of an assembly at given states, as JSON.
use super::CmdResult;
use crate::dynamics::{self, DynModel};
use crate::interval::Interval;
use crate::model::kinematics;
use crate::model::{Model, MAX_DOF};
use serde::Deserialize;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::ExitCode;

/// Evaluate pose, Jacobians and dynamics of an assembly at the states in a JSON file: one object
/// per state with ee_position, ee_quaternion [w,x,y,z], ee_rotation, jacobian, jacobian_dot (6×N,
/// world frame, rows 0–2 linear), mass_matrix, coriolis_matrix, gravity, tau (full NEA), tau_rigid
/// (M q̈ + C q̇ + g), tau_star (NEA* with qd_a) and, with --bounds, tau_interval (IANEA*).
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Built-in assembly name (see `modrob assemblies`), assembly TOML file, or a reference model
    /// (tab34, prismatic4, ref/planar2).
    #[arg(long)]
    pub assembly: String,
    /// JSON file `[{"q": [..], "qd": [..], "qdd": [..], "qd_a": [..] (optional, default qd)}, ..]`.
    #[arg(long)]
    pub states: PathBuf,
    /// Gravity in the world frame, m/s², as `gx,gy,gz` (default 0,0,-9.81).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    pub gravity: Option<[f64; 3]>,
    /// Add "tau_interval" from IANEA* (Alg. 4) with the assembly's parameter bounds.
    #[arg(long)]
    pub bounds: bool,
    /// Print a single JSON document on stdout (the output is JSON in any case).
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> =
        s.split(',').map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}"))).collect::<Result<_, _>>()?;
    <[f64; 3]>::try_from(v).map_err(|v| format!("expected 3 components, got {}", v.len()))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct State {
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    #[serde(default)]
    qd_a: Option<Vec<f64>>,
}

/// The model of an assembly given by built-in name or file, synthesized from its module data
/// (`catalog::load_assembly` + `synthesis::synthesize`); failing that, one of the hand-written
/// reference models of [`dynamics::examples`]: `tab34`, `prismatic4`, `ref/planar2`.
pub(crate) fn load_model(spec: &str) -> Result<Model, Box<dyn std::error::Error>> {
    match crate::model::catalog::load_assembly(spec, None) {
        Ok(loaded) => Ok(crate::model::synthesis::synthesize(&loaded.modules)?.model),
        Err(e) => match spec {
            "tab34" => Ok(dynamics::examples::tab34()),
            "ref/planar2" => Ok(dynamics::examples::planar2()),
            "prismatic4" => Ok(dynamics::examples::prismatic4()),
            _ => Err(format!("{e} (hand-written reference models: tab34, prismatic4, ref/planar2)").into()),
        },
    }
}

fn rows(m: &dynamics::JointMatrix, n: usize) -> Value {
    json!((0..n).map(|r| m[r][..n].to_vec()).collect::<Vec<_>>())
}

fn jac_rows(j: &kinematics::Jacobian, n: usize) -> Value {
    json!((0..6).map(|r| (0..n).map(|c| j[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>())
}

pub fn run(args: &EvalArgs) -> CmdResult {
    let model = load_model(&args.assembly)?;
    let dm = DynModel::with_gravity(&model, args.gravity.unwrap_or(dynamics::GRAVITY_WORLD));
    let n = dm.dof();
    let text = std::fs::read_to_string(&args.states).map_err(|e| format!("{}: {e}", args.states.display()))?;
    let states: Vec<State> = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", args.states.display()))?;
    if args.bounds && dm.bounds().is_none() {
        return Err(format!("assembly {:?} carries no parameter bounds", args.assembly).into());
    }
    let mut out = Vec::with_capacity(states.len());
    for (k, s) in states.iter().enumerate() {
        let qd_a = s.qd_a.as_ref().unwrap_or(&s.qd);
        for (name, v) in [("q", &s.q), ("qd", &s.qd), ("qdd", &s.qdd), ("qd_a", qd_a)] {
            if v.len() != n {
                return Err(format!("state {k}: {name} has {} entries, the assembly has {n} joints", v.len()).into());
            }
        }
        let pose = kinematics::tool_frame(&model, &s.q);
        let (j, jd) = kinematics::jacobian_and_dot(&model, &s.q, &s.qd);
        let (mut m, mut c) = (dynamics::joint_matrix(), dynamics::joint_matrix());
        dynamics::mass_matrix(&dm, &s.q, &mut m);
        dynamics::coriolis_matrix(&dm, &s.q, &s.qd, &mut c);
        let (mut g, mut tau, mut rigid, mut star) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
        dynamics::gravity(&dm, &s.q, &mut g);
        dynamics::nea(&dm, &s.q, &s.qd, &s.qdd, &mut tau);
        dynamics::nea_rigid(&dm, &s.q, &s.qd, &s.qdd, &mut rigid);
        dynamics::nea_star(&dm, &s.q, &s.qd, qd_a, &s.qdd, &mut star);
        let q = pose.rotation.into_inner();
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let mut obj = json!({
            "ee_position": [pose.translation.x, pose.translation.y, pose.translation.z],
            "ee_quaternion": [q.w, q.i, q.j, q.k],
            "ee_rotation": (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect::<Vec<_>>(),
            "jacobian": jac_rows(&j, n),
            "jacobian_dot": jac_rows(&jd, n),
            "mass_matrix": rows(&m, n),
            "coriolis_matrix": rows(&c, n),
            "gravity": g[..n].to_vec(),
            "tau": tau[..n].to_vec(),
            "tau_rigid": rigid[..n].to_vec(),
            "tau_star": star[..n].to_vec(),
        });
        if args.bounds {
            let mut ti = [Interval::point(0.0); MAX_DOF];
            dynamics::ianea_star(&dm, &s.q, &s.qd, qd_a, &s.qdd, &mut ti)?;
            obj["tau_interval"] = json!(ti[..n].iter().map(|i| [i.lo, i.hi]).collect::<Vec<_>>());
        }
        out.push(obj);
    }
    println!("{}", serde_json::to_string(&out)?);
    Ok(ExitCode::SUCCESS)
}
