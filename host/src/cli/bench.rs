//! `modrob bench`: median ns per call of the kinematics and dynamics algorithms.
use super::eval::load_model;
use super::CmdResult;
use crate::dynamics::{self, DynModel};
use crate::interval::Interval;
use crate::model::kinematics;
use crate::model::MAX_DOF;
use serde_json::json;
use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

/// Time fk, jacobian_and_dot, nea, nea_star, mass_matrix, coriolis_matrix, forward_dynamics,
/// ianea_star, ejnea and the control cycles `control_cycle_pb_clik` (a second-order CLIK step,
/// §2.5.2, feeding a passivity-based controller step, eq. 2.35), `control_cycle_ia_id`/`_ia_pb`
/// (assemblies with bounds) and `control_cycle_idpb` (combined ID/PB, eq. 4.40, q̈, q⁽³⁾ from a
/// kinematic Kalman filter on q, q̇ as in §4.8.2) / `control_cycle_idpb_model` (q̈, q⁽³⁾ from
/// eqs. 4.38–4.39) — a rigid assembly gets 5000 N·m/rad springs for those — on an assembly: median ns per call
/// over ≥ 100 000 calls on varied states, after a warm-up. Build with --release for meaningful
/// figures.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Built-in assembly name or assembly TOML file.
    #[arg(long, default_value = "lwa4p")]
    pub assembly: String,
    /// Calls per algorithm (in batches of 1000; the median batch is reported).
    #[arg(long, default_value_t = 100_000)]
    pub calls: usize,
    /// Print a single JSON document on stdout.
    #[arg(long)]
    pub json: bool,
    /// Instead of the algorithms: time the control loop's grid on the wall clock for this many
    /// cycles (e.g. 100000), with the old sleep-per-period loop as baseline
    /// (`period_jitter_us` p50/p99/max, overruns, drift).
    #[arg(long, value_name = "CYCLES")]
    pub jitter: Option<u64>,
    /// With `--jitter`: loop rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// With `--jitter`: run the loop under SCHED_FIFO with locked memory (as `modrob run --rt`).
    #[arg(long)]
    pub rt: bool,
}

const STATES: usize = dynamics::examples::BENCH_STATES;

/// Calls per timed batch. Batches are short (≈ 0.1–1 ms) so that on a shared machine most of them
/// run without being preempted; the median over batches is then the undisturbed cost.
const BATCH: usize = 1000;

/// Median over batches of [`BATCH`] calls of the mean ns per call of `f(k)`, k cycling through the
/// states; `calls` (≥ 100 000 by default) calls in all, after a warm-up of a tenth of that.
fn median_ns(calls: usize, mut f: impl FnMut(usize)) -> f64 {
    for k in 0..calls / 10 {
        f(k % STATES);
    }
    let batches = calls.div_ceil(BATCH).max(9);
    let mut per = Vec::with_capacity(batches);
    for _ in 0..batches {
        let t0 = Instant::now();
        for k in 0..BATCH {
            f(k % STATES);
        }
        per.push(t0.elapsed().as_nanos() as f64 / BATCH as f64);
    }
    per.sort_by(f64::total_cmp);
    per[per.len() / 2]
}

pub fn run(args: &BenchArgs) -> CmdResult {
    if let Some(cycles) = args.jitter {
        return super::jitter::run(cycles, args.rate, args.rt, args.json);
    }
    let (n, res) = measure(&args.assembly, args.calls)?;
    if args.json {
        let mut ns = serde_json::Map::new();
        for (k, v) in &res {
            ns.insert((*k).into(), json!((v * 10.0).round() / 10.0));
        }
        println!("{}", json!({"assembly": args.assembly, "dof": n, "ns_per_call": ns}));
    } else {
        println!("{} ({n} DOF), median ns per call:", args.assembly);
        for (k, v) in &res {
            println!("  {k:<21} {v:>9.1}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `(algorithm, median ns per call)` in the order `modrob bench` prints them.
pub type Timings = Vec<(&'static str, f64)>;

/// What `modrob bench` measures on `assembly` (a built-in name or an assembly file) with `calls`
/// calls per algorithm: the joint count and `(algorithm, median ns per call)` in the order
/// printed, all in this process (so that ratios between them are meaningful).
pub fn measure(assembly: &str, calls: usize) -> Result<(usize, Timings), Box<dyn std::error::Error>> {
    let mut model = load_model(assembly)?;
    // The control cycle runs on the model as synthesized (no stiffness added).
    let rigid_model = model.clone();
    // ejnea needs stiffnesses; give rigid joints a nominal one for timing only.
    for l in model.links.iter_mut() {
        if l.elastic.is_none() {
            l.elastic = Some(protocol::Elasticity { stiffness: 5000.0, link_damping: 1.0 });
        }
    }
    let mut dm = DynModel::new(&model);
    if dm.bounds().is_none() {
        // IANEA* timing with degenerate bounds at the nominal values (same cost as wide ones).
        let b: Vec<_> = dm.links().iter().map(|l| l.map(Interval::point)).collect();
        dm.set_bounds(Some(&b));
    }
    let n = dm.dof();
    let st = dynamics::examples::bench_states(n);
    let calls = calls.max(1);
    let mut t = [0.0; MAX_DOF];
    let mut ti = [Interval::point(0.0); MAX_DOF];
    let mut m = dynamics::joint_matrix();
    let mut res: Vec<(&'static str, f64)> = Vec::new();
    res.push((
        "fk",
        median_ns(calls, |k| {
            black_box(kinematics::tool_frame(&model, &st[k][0][..n]));
        }),
    ));
    res.push((
        "jacobian_and_dot",
        median_ns(calls, |k| {
            black_box(kinematics::jacobian_and_dot(&model, &st[k][0][..n], &st[k][1][..n]));
        }),
    ));
    res.push((
        "nea",
        median_ns(calls, |k| {
            let s = &st[k];
            dynamics::nea(&dm, &s[0][..n], &s[1][..n], &s[3][..n], &mut t);
            black_box(&t);
        }),
    ));
    res.push((
        "nea_star",
        median_ns(calls, |k| {
            let s = &st[k];
            dynamics::nea_star(&dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &mut t);
            black_box(&t);
        }),
    ));
    res.push((
        "mass_matrix",
        median_ns(calls, |k| {
            dynamics::mass_matrix(&dm, &st[k][0][..n], &mut m);
            black_box(&m);
        }),
    ));
    res.push((
        "coriolis_matrix",
        median_ns(calls, |k| {
            dynamics::coriolis_matrix(&dm, &st[k][0][..n], &st[k][1][..n], &mut m);
            black_box(&m);
        }),
    ));
    res.push((
        "forward_dynamics",
        median_ns(calls, |k| {
            let s = &st[k];
            let _ = dynamics::forward_dynamics(&dm, &s[0][..n], &s[1][..n], &s[3][..n], &mut t);
            black_box(&t);
        }),
    ));
    res.push((
        "ianea_star",
        median_ns(calls, |k| {
            let s = &st[k];
            let _ = dynamics::ianea_star(&dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &mut ti);
            black_box(&ti);
        }),
    ));
    res.push((
        "ejnea",
        median_ns(calls, |k| {
            let s = &st[k];
            dynamics::ejnea(&dm, &s[0][..n], &s[1][..n], &s[3][..n], &s[4][..n], &s[5][..n], &mut t);
            black_box(&t);
        }),
    ));
    {
        // One control cycle of a CLIK run: CLIK step to the task reference (whiteboard task around
        // the pose q0 of Tab. 3.4's tests), then the PB controller tracking the CLIK output from a
        // measured state near it. References precomputed; the cycle itself allocates nothing
        // (host/tests/no_alloc.rs).
        use crate::control::clik::{Clik, ClikGains};
        use crate::control::trajectory::{TaskTrajectory, Whiteboard};
        use crate::control::{FrictionGuess, JointController, PassivityBased, PbGains};
        let model = &rigid_model;
        let mut q0 = [0.0; MAX_DOF];
        for (x, v) in q0.iter_mut().zip([-0.6, -1.2, 1.2, 0.0, -1.2, -1.2]).take(n) {
            *x = v;
        }
        let task = Whiteboard::new(&kinematics::tool_frame(model, &q0[..n]), 1.0);
        let refs: Vec<_> = (0..STATES).map(|k| task.sample(k as f64 * 1e-3)).collect();
        let mut clik = Clik::new(model, &q0[..n], ClikGains::default());
        let mut pb = PassivityBased::new(model, PbGains::default_for(n), FrictionGuess::Nominal);
        let mut r = crate::control::trajectory::Sample { derivs: [[0.0; MAX_DOF]; 5] };
        let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        res.push((
            "control_cycle_pb_clik",
            median_ns(calls, |k| {
                black_box(clik.step(model, &refs[k], 1e-3));
                r.derivs[0] = clik.q;
                r.derivs[1] = clik.qd;
                r.derivs[2] = clik.qdd;
                for i in 0..n {
                    q[i] = clik.q[i] + 1e-3 * st[k][0][i];
                    qd[i] = clik.qd[i] + 1e-2 * st[k][1][i];
                }
                black_box(pb.step(&q[..n], &qd[..n], &r, 1e-3, &mut t));
                black_box(&t);
            }),
        ));
    }
    if dm.bounds().is_some() {
        // One full step of each interval-arithmetic controller (§3.6: about 2·10⁻⁵ s for the whole
        // IA controller): nominal NEA/NEA*, the tight [Φ] over the uncertain links only (degenerate
        // bounds cost nothing), the robust term.
        use crate::control::{IaId, IaIdGains, IaPb, IaPbGains, JointController};
        let mut r = crate::control::trajectory::Sample { derivs: [[0.0; MAX_DOF]; 5] };
        let model = &rigid_model;
        if let (Ok(mut ia_id), Ok(mut ia_pb)) =
            (IaId::new(model, IaIdGains::default()), IaPb::new(model, IaPbGains::default()))
        {
            res.push((
                "control_cycle_ia_id",
                median_ns(calls, |k| {
                    let s = &st[k];
                    r.derivs[0][..n].copy_from_slice(&s[2][..n]);
                    black_box(ia_id.step(&s[0][..n], &s[1][..n], &r, 1e-3, &mut t));
                    black_box(&t);
                }),
            ));
            res.push((
                "control_cycle_ia_pb",
                median_ns(calls, |k| {
                    let s = &st[k];
                    r.derivs[0][..n].copy_from_slice(&s[2][..n]);
                    black_box(ia_pb.step(&s[0][..n], &s[1][..n], &r, 1e-3, &mut t));
                    black_box(&t);
                }),
            ));
        }
    }
    {
        // One step of combined ID/PB (eq. 4.40, §4.5) with q̈, q⁽³⁾ from eqs. 4.38–4.39: on the
        // assembly's own elastic joints, or (a rigid assembly) on the nominal stiffnesses above.
        use crate::control::elastic::{Derivatives, ElasticController, ElasticGains, ElasticLaw};
        use crate::control::{JointController, Measurement};
        let own = rigid_model.links.iter().any(|l| l.elastic.is_some());
        let m = if own { &rigid_model } else { &model };
        let mut r = crate::control::trajectory::Sample { derivs: [[0.0; MAX_DOF]; 5] };
        let mut th = [0.0; MAX_DOF];
        // §4.8.2's configuration (a kinematic Kalman filter on q, q̇ only) and eqs. 4.38–4.39.
        let kkf = Derivatives::Kkf(crate::control::elastic::kkf::KkfDesign::thesis(20.0, false, 1e-3));
        for (name, d) in [("control_cycle_idpb", kkf), ("control_cycle_idpb_model", Derivatives::Model)] {
            let mut c = ElasticController::new(m, ElasticLaw::Idpb, ElasticGains::default(), d)
                .map_err(|e| format!("{name}: {e}"))?;
            res.push((
                name,
                median_ns(calls, |k| {
                    let s = &st[k];
                    for i in 0..n {
                        r.derivs[0][i] = s[2][i];
                        th[i] = s[0][i] + 1e-3 * s[4][i];
                    }
                    let meas = Measurement { q: &s[0][..n], qd: &s[1][..n], theta: &th[..n], theta_d: &s[1][..n] };
                    black_box(c.step_measured(&meas, &r, 1e-3, &mut t));
                    black_box(&t);
                }),
            ));
        }
    }
    Ok((n, res))
}
