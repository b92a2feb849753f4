//! Tests of the ch. 4 model and laws: eqs. 4.38–4.39 against the emulator's plant (an independent
//! articulated-body computation from the module chain), and the closed-loop identities the laws
//! are derived from (q⁽⁴⁾ = y for EID, M ṙ + C r + Λ r = 0 for combined ID/PB, eq. 4.35),
//! checked by differentiating the model's own flow numerically.

use super::*;
use crate::control::trajectory::Sample;
use crate::control::{JointController, Measurement};
use crate::model::catalog::load_assembly;
use crate::model::synthesis::synthesize;
use crate::model::{Model, MAX_DOF};
use crate::scalar::Jet2;
use proptest::prelude::*;

fn model(name: &str) -> (Model, Vec<(protocol::ModuleData<f64>, usize)>) {
    let a = load_assembly(name, None).unwrap();
    let m = synthesize(&a.modules).unwrap().model;
    (m, a.modules.iter().map(|m| (m.data.clone(), m.connector)).collect())
}

/// q̈ of the elastic arm at state (q, q̇, θ) from `em` (eq. 4.38).
fn qdd_of(em: &ElasticModel, q: &[f64], qd: &[f64], th: &[f64]) -> [f64; MAX_DOF] {
    let (mut a, mut j) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    em.accel_jerk(q, qd, th, qd, &mut a, &mut j).unwrap();
    a
}

#[cfg(feature = "emulator")]
proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Eq. 4.38 equals the plant's forward dynamics under τ_e = K(θ − q); eq. 4.39 equals the
    /// central difference of that q̈ along the flow (q̇, q̈, θ̇).
    #[test]
    fn accel_and_jerk_match_the_plant(
        name in prop::sample::select(vec!["planar2-elastic", "planar6-elastic", "tum2r/B"]),
        x in prop::collection::vec(-1.0f64..1.0, 4 * 6),
    ) {
        let (m, chain) = model(name);
        let em = ElasticModel::new(&m, 100.0, f64::INFINITY).unwrap();
        let n = em.dof();
        let mut plant = sim::plant::Plant::from_modules(&chain, sim::plant::PlantOptions { friction: false, ..Default::default() }).unwrap();
        let q: Vec<f64> = x[..n].to_vec();
        let qd: Vec<f64> = x[6..6 + n].to_vec();
        let th: Vec<f64> = (0..n).map(|i| q[i] + 0.01 * x[12 + i]).collect();
        let thd: Vec<f64> = (0..n).map(|i| qd[i] + 0.5 * x[18 + i]).collect();
        let (mut a, mut j) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        em.accel_jerk(&q, &qd, &th, &thd, &mut a, &mut j).unwrap();
        let tau: Vec<f64> = (0..n).map(|i| em.stiffness(i) * (th[i] - q[i])).collect();
        let mut a_plant = vec![0.0; n];
        plant.forward_dynamics(&q, &qd, &tau, &mut a_plant);
        for i in 0..n {
            prop_assert!((a[i] - a_plant[i]).abs() <= 1e-8 * (1.0 + a_plant[i].abs()), "q̈ {i}: {} vs plant {}", a[i], a_plant[i]);
        }
        let h = 1e-6;
        let shift = |s: f64| -> [f64; MAX_DOF] {
            let qs: Vec<f64> = (0..n).map(|i| q[i] + s * qd[i]).collect();
            let qds: Vec<f64> = (0..n).map(|i| qd[i] + s * a[i]).collect();
            let ths: Vec<f64> = (0..n).map(|i| th[i] + s * thd[i]).collect();
            qdd_of(&em, &qs, &qds, &ths)
        };
        let (ap, am) = (shift(h), shift(-h));
        for i in 0..n {
            let fd = (ap[i] - am[i]) / (2.0 * h);
            prop_assert!((j[i] - fd).abs() <= 1e-4 * (1.0 + fd.abs()), "q⁽³⁾ {i}: {} vs difference {fd}", j[i]);
        }
    }
}

/// The model's q⁽⁴⁾ under command u at state (q, q̇, θ, θ̇): central difference of q⁽³⁾ (eq. 4.39)
/// along the flow, with θ̈ from eq. 4.1b. Also returns q̈, q⁽³⁾.
fn q4_under(em: &ElasticModel, q: &[f64], qd: &[f64], th: &[f64], thd: &[f64], u: &[f64]) -> [[f64; MAX_DOF]; 3] {
    let n = em.dof();
    let (mut a, mut j) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    em.accel_jerk(q, qd, th, thd, &mut a, &mut j).unwrap();
    let thdd: Vec<f64> = (0..n)
        .map(|i| (u[i] - em.motor_friction(i, thd[i], thd[i]) - em.stiffness(i) * (th[i] - q[i])) / em.motor_inertia(i))
        .collect();
    let h = 1e-5;
    let at = |s: f64| {
        let v = |x: &[f64], dx: &[f64]| -> Vec<f64> { (0..n).map(|i| x[i] + s * dx[i]).collect() };
        let (mut a2, mut j2) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        em.accel_jerk(&v(q, qd), &v(qd, &a[..n]), &v(th, thd), &v(thd, &thdd), &mut a2, &mut j2).unwrap();
        j2
    };
    let (jp, jm) = (at(h), at(-h));
    let mut q4 = [0.0; MAX_DOF];
    for i in 0..n {
        q4[i] = (jp[i] - jm[i]) / (2.0 * h);
    }
    [a, j, q4]
}

fn reference(n: usize, x: &[f64]) -> Sample {
    let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
    for k in 0..5 {
        for i in 0..n {
            s.derivs[k][i] = x[k * 6 + i] * [1.0, 1.0, 3.0, 10.0, 30.0][k];
        }
    }
    s
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// EID linearizes the arm: under its command the model's q⁽⁴⁾ equals y of eq. 4.15 (the
    /// derivation of eqs. 4.13–4.14). Combined ID/PB leaves M ṙ + C r + Λ r = 0 (eq. 4.35) with
    /// ṙ = q_a⁽⁴⁾ − q⁽⁴⁾. Exact derivatives (model-based estimation), no saturation.
    #[test]
    fn eid_linearizes_and_idpb_closes_eq_4_35(
        x in prop::collection::vec(-1.0f64..1.0, 5 * 6 + 4 * 6),
    ) {
        let (mut m, _) = model("planar2-elastic");
        for l in &mut m.links {
            l.limits.torque_max = 0.0;
        }
        let n = m.dof();
        let q: Vec<f64> = x[30..30 + n].to_vec();
        let qd: Vec<f64> = x[36..36 + n].to_vec();
        let th: Vec<f64> = (0..n).map(|i| q[i] + 0.01 * x[42 + i]).collect();
        let thd: Vec<f64> = (0..n).map(|i| qd[i] + 0.5 * x[48 + i]).collect();
        let r = reference(n, &x);
        let meas = Measurement { q: &q, qd: &qd, theta: &th, theta_d: &thd };
        let g = ElasticGains::default();
        for law in [ElasticLaw::Eid, ElasticLaw::Idpb] {
            let mut c = ElasticController::new(&m, law, g, Derivatives::Model).unwrap();
            let mut u = [0.0; MAX_DOF];
            c.step_measured(&meas, &r, 1e-3, &mut u);
            let [a, j, q4] = q4_under(c.model(), &q, &qd, &th, &thd, &u[..n]);
            let e: Vec<[f64; 4]> = (0..n)
                .map(|i| [r.derivs[0][i] - q[i], r.derivs[1][i] - qd[i], r.derivs[2][i] - a[i], r.derivs[3][i] - j[i]])
                .collect();
            match law {
                ElasticLaw::Eid => {
                    for i in 0..n {
                        let k = &g.k_id;
                        let y = r.derivs[4][i] + k[3][i] * e[i][3] + k[2][i] * e[i][2] + k[1][i] * e[i][1] + k[0][i] * e[i][0];
                        prop_assert!((q4[i] - y).abs() <= 1e-4 * (1.0 + y.abs()), "EID joint {i}: q⁽⁴⁾ {} vs y {y}", q4[i]);
                    }
                }
                _ => {
                    let (mut rr, mut dr) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
                    for i in 0..n {
                        let (h1, h2, h3) = (g.k_hy[0][i], g.k_hy[1][i], g.k_hy[2][i]);
                        rr[i] = e[i][3] + h3 * e[i][2] + h2 * e[i][1] + h1 * e[i][0];
                        dr[i] = r.derivs[4][i] + h3 * e[i][3] + h2 * e[i][2] + h1 * e[i][1] - q4[i];
                    }
                    // M ṙ + C r = NEA*₀(q, q̇, r, ṙ).
                    let mut lhs = [0.0; MAX_DOF];
                    c.model().star0(&q, &qd, &rr[..n], &dr[..n], &mut lhs);
                    for i in 0..n {
                        let res = lhs[i] + g.lambda[i] * rr[i];
                        let scale = 1.0 + (g.lambda[i] * rr[i]).abs() + lhs[i].abs();
                        prop_assert!(res.abs() <= 1e-4 * scale, "ID/PB joint {i}: M ṙ + C r + Λ r = {res}");
                    }
                }
            }
        }
    }
}

#[test]
fn a_rigid_assembly_is_refused_with_a_clear_error() {
    let (m, _) = model("lwa4p");
    let e = ElasticController::new(&m, ElasticLaw::Idpb, ElasticGains::default(), Derivatives::Model).unwrap_err();
    assert_eq!(e, ElasticError::NoElasticJoint);
    assert!(e.to_string().contains("no joint of the assembly is elastic"));
}

#[test]
fn invalid_gains_are_refused_by_name() {
    let (m, _) = model("planar2-elastic");
    let mut g = ElasticGains::default();
    g.lambda[1] = -1.0;
    let e = ElasticController::new(&m, ElasticLaw::Idpb, g, Derivatives::Model).unwrap_err();
    assert_eq!(e, ElasticError::Gain { name: "lambda", value: -1.0 });
}

/// At rest at the static equilibrium (q = q_d, θ = q + K⁻¹g(q)) every model-based law commands
/// the gravity torque: the desired pose is an equilibrium of each closed loop (the model-free
/// `epd` commands nothing).
#[test]
fn at_equilibrium_every_law_commands_gravity() {
    let (m, _) = model("planar2-elastic");
    let em = ElasticModel::new(&m, 100.0, f64::INFINITY).unwrap();
    let n = em.dof();
    let q = [0.3, -0.5];
    let mut g = [0.0; MAX_DOF];
    em.gravity(&q, &mut g);
    let th: Vec<f64> = (0..n).map(|i| q[i] + g[i] / em.stiffness(i)).collect();
    let mut r = Sample { derivs: [[0.0; MAX_DOF]; 5] };
    r.derivs[0][..n].copy_from_slice(&q);
    let meas = Measurement { q: &q, qd: &[0.0; 2], theta: &th, theta_d: &[0.0; 2] };
    for law in ElasticLaw::ALL {
        let mut c = ElasticController::new(&m, law, ElasticGains::default(), Derivatives::Model).unwrap();
        let mut u = [0.0; MAX_DOF];
        c.step_measured(&meas, &r, 1e-3, &mut u);
        let want = |i: usize| if law == ElasticLaw::Epd { 0.0 } else { g[i] };
        for i in 0..n {
            assert!(
                (u[i] - want(i)).abs() < 1e-6 * (1.0 + g[i].abs()),
                "{}: u {:?} vs g {:?}",
                law.name(),
                &u[..n],
                &g[..n]
            );
        }
    }
}

/// With a KKF that models the drives' velocity lag the laws take its q̇ — but only at steps where
/// it ran. `epd` needs no jerk; with `predict = 0` the filter does not run, and the law must then
/// see the measured q̇ (a stale filter estimate would be 0 here): its command moves with q̇ as
/// the same law's does without the filter.
#[test]
fn a_law_that_skips_the_filter_uses_the_measured_velocity() {
    use crate::control::elastic::kkf::KkfDesign;
    let (m, _) = model("planar2-elastic");
    let q = [0.3, -0.5];
    let mut r = Sample { derivs: [[0.0; MAX_DOF]; 5] };
    r.derivs[0][..2].copy_from_slice(&q);
    let gains = ElasticGains { predict: 0.0, ..ElasticGains::default() };
    let lag = Derivatives::Kkf(KkfDesign { velocity_lag: 8e-4, ..KkfDesign::thesis(3000.0, false, 1e-3) });
    let command = |d: Derivatives, qd: [f64; 2]| {
        let mut c = ElasticController::new(&m, ElasticLaw::Epd, gains, d).unwrap();
        let mut u = [0.0; MAX_DOF];
        c.step_measured(&Measurement { q: &q, qd: &qd, theta: &q, theta_d: &qd }, &r, 1e-3, &mut u);
        [u[0], u[1]]
    };
    for qd in [[0.0, 0.0], [0.4, -0.2]] {
        let (with, without) = (command(lag, qd), command(Derivatives::Model, qd));
        assert_eq!(with, without, "q̇ {qd:?}");
    }
    assert_ne!(command(lag, [0.0, 0.0]), command(lag, [0.4, -0.2]), "the command must depend on q̇");
}

/// Eq. 4.55 with K_HY1 and K_HY3 exchanged ([`ElasticGains::eq_4_55`]): every joint's eq. 4.36
/// filter s³ + K_HY3 s² + K_HY2 s + K_HY1 is Hurwitz (K_HY3 K_HY2 > K_HY1), its poles sum to
/// −K_HY3 with K_HY3 · dt < 1 at mixed7's 500 Hz, and K_HY1 / K_HY2 ≥ 10 rad/s (no pole near 0).
/// As printed (K_HY3 = 2·10⁶, K_HY1 = 50) the last two fail on every joint.
#[test]
fn eq_4_55_filters_are_hurwitz_and_sampleable_at_500_hz() {
    let g = ElasticGains::eq_4_55();
    for i in 0..7 {
        let (k1, k2, k3) = (g.k_hy[0][i], g.k_hy[1][i], g.k_hy[2][i]);
        assert!(k3 * k2 > k1, "joint {}: not Hurwitz", i + 1);
        assert!(k3 * 2e-3 < 1.0, "joint {}: K_HY3 = {k3} s⁻¹ is not sampleable at 500 Hz", i + 1);
        assert!(k1 / k2 >= 10.0, "joint {}: a pole near 0 (K_HY1/K_HY2 = {})", i + 1, k1 / k2);
    }
}

/// Combined ID/PB's Λ cap (ElasticGains::lambda_rate_max) on mixed7 standing upright (q = 0) at
/// 500 Hz with eq. 4.55's Λ: it binds where the effective link inertia is small for the period —
/// the elastic axes 1, 3 and 4 (M'_eff = 0.125, 0.026, 0.112 kg·m²: Λ = 70, 40, 40 would decay r
/// faster than 1/dt) — at exactly κ M'_eff/dt, and not on the loaded shoulder joint 2 (M'_eff =
/// 0.74 kg·m²) nor on the virtual wrist joints, whose rotors sit in M' (≈ 0.1 kg·m², Λ = 20).
#[test]
fn lambda_is_capped_where_the_link_inertia_is_small_for_the_sample_period() {
    let (m, _) = model("mixed7");
    let mut c = ElasticController::new(&m, ElasticLaw::Idpb, ElasticGains::eq_4_55(), Derivatives::Model).unwrap();
    let n = c.dof();
    let mut me = [0.0; MAX_DOF];
    c.model().effective_inertia(&[0.0; MAX_DOF][..n], &mut me);
    let mut g = [0.0; MAX_DOF];
    c.model().gravity(&[0.0; MAX_DOF][..n], &mut g);
    let q = [0.0; MAX_DOF];
    let th: Vec<f64> = (0..n).map(|i| g[i] / c.model().stiffness(i)).collect();
    let meas = Measurement { q: &q[..n], qd: &q[..n], theta: &th, theta_d: &q[..n] };
    let r = Sample { derivs: [[0.0; MAX_DOF]; 5] };
    let (dt, kappa) = (2e-3, ElasticGains::eq_4_55().lambda_rate_max);
    let lambda = ElasticGains::eq_4_55().lambda;
    let mut u = [0.0; MAX_DOF];
    c.step_measured(&meas, &r, dt, &mut u);
    let used = c.lambda_used();
    for i in 0..n {
        let cap = kappa * me[i] / dt;
        assert!(
            (used[i] - lambda[i].min(cap)).abs() < 1e-9,
            "joint {}: Λ {} vs min(Λ, κ M_eff/dt = {cap})",
            i + 1,
            used[i]
        );
    }
    for i in [0, 2, 3] {
        assert!(used[i] < 0.8 * lambda[i], "joint {}: Λ {} of {} does not bind", i + 1, used[i], lambda[i]);
    }
    assert_eq!(used[1], 40.0, "joint 2 keeps eq. 4.55's Λ");
    assert_eq!(&used[4..n], &lambda[4..n], "the wrist keeps eq. 4.55's Λ");

    // The cap's M'_eff is refreshed every M_EFF_REFRESH steps and at the first step after a
    // reset: moved to a pose where joint 3's link inertia differs, the cap follows exactly then.
    let mut q2 = [0.0; MAX_DOF];
    q2[1] = 1.2;
    q2[3] = -1.0;
    let mut me2 = [0.0; MAX_DOF];
    c.model().effective_inertia(&q2[..n], &mut me2);
    assert!((me2[2] - me[2]).abs() > 0.05 * me[2], "joint 3's M'_eff {} vs {}", me2[2], me[2]);
    let meas2 = Measurement { q: &q2[..n], qd: &q[..n], theta: &q2[..n], theta_d: &q[..n] };
    let cap = |me: &[f64; MAX_DOF]| lambda[2].min(kappa * me[2] / dt);
    for k in 1..M_EFF_REFRESH {
        c.step_measured(&meas2, &r, dt, &mut u);
        assert_eq!(c.lambda_used()[2], cap(&me), "step {k}: the cap of the first pose");
    }
    c.step_measured(&meas2, &r, dt, &mut u);
    assert!((c.lambda_used()[2] - cap(&me2)).abs() < 1e-9, "refreshed: {} vs {}", c.lambda_used()[2], cap(&me2));
    c.step_measured(&meas, &r, dt, &mut u);
    c.reset();
    c.step_measured(&meas2, &r, dt, &mut u);
    assert!((c.lambda_used()[2] - cap(&me2)).abs() < 1e-9, "after a reset: {}", c.lambda_used()[2]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// M'_eff,i = 1/(M'⁻¹)_ii from the triangular inverse of the Cholesky factor, against an
    /// independent column of M'⁻¹: the change of eq. 4.38's q̈ when joint i's spring alone
    /// transmits 1 N·m more (θ_i = q_i + 1/K_i), on mixed7 (elastic and virtual joints) and the
    /// all-elastic planar 6R.
    #[test]
    fn effective_inertia_is_the_inverse_of_the_diagonal_of_the_inverse_inertia(
        q in proptest::collection::vec(-2.0f64..2.0, 7),
        qd in proptest::collection::vec(-1.0f64..1.0, 7),
    ) {
        for name in ["mixed7", "planar6-elastic"] {
            let (m, _) = model(name);
            let c = ElasticController::new(&m, ElasticLaw::Idpb, ElasticGains::default(), Derivatives::Model).unwrap();
            let em = c.model();
            let n = em.dof();
            let mut me = [0.0; MAX_DOF];
            em.effective_inertia(&q[..n], &mut me);
            let (mut a0, mut a1, mut j) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
            em.accel_jerk(&q[..n], &qd[..n], &q[..n], &qd[..n], &mut a0, &mut j).unwrap();
            for i in 0..n {
                let mut th = q[..n].to_vec();
                th[i] += 1.0 / em.stiffness(i);
                em.accel_jerk(&q[..n], &qd[..n], &th, &qd[..n], &mut a1, &mut j).unwrap();
                let minv_ii = a1[i] - a0[i];
                prop_assert!((me[i] * minv_ii - 1.0).abs() < 1e-7, "{name} joint {}: M_eff {} vs 1/{}", i + 1, me[i], minv_ii);
            }
        }
    }
}

/// A stiff spring treated as rigid keeps its record's link damping D (eq. 4.2) in the link side:
/// on mixed7 (joints 5–7 have K = 21000 ≥ `rigid_above` and D = 0.5 N·m·s/rad) moving one joint
/// at q̇_j adds exactly D_j q̇_j to row j of M' q̈ + h' against the same model with D = 0, for the
/// elastic joints (D in h' as the link's own damping) and for the rigid ones (β_v + D).
#[test]
fn link_damping_stays_in_the_model_of_a_joint_treated_as_rigid() {
    let (m, _) = model("mixed7");
    let mut undamped = m.clone();
    for l in undamped.links.iter_mut() {
        if let Some(e) = l.elastic.as_mut() {
            e.link_damping = 0.0;
        }
    }
    let (em, em0) =
        (ElasticModel::new(&m, 20.0, 20000.0).unwrap(), ElasticModel::new(&undamped, 20.0, 20000.0).unwrap());
    let n = em.dof();
    let q = [0.3, 0.2, -0.4, 0.9, 0.1, -0.5, 0.7];
    let zero = [0.0; MAX_DOF];
    let mut rigid_seen = false;
    for j in 0..n {
        let d = m.links[j].elastic.map_or(0.0, |e| e.link_damping);
        rigid_seen |= !em.is_elastic(j) && d > 0.0;
        let mut qd = [0.0; MAX_DOF];
        qd[j] = 1.5;
        let (mut a, mut b) = ([Jet2::default(); MAX_DOF], [Jet2::default(); MAX_DOF]);
        em.link_jets(&q, &qd[..n], &zero[..n], &zero[..n], &zero[..n], &mut a);
        em0.link_jets(&q, &qd[..n], &zero[..n], &zero[..n], &zero[..n], &mut b);
        for i in 0..n {
            let want = if i == j { d * qd[j] } else { 0.0 };
            assert!((a[i].v - b[i].v - want).abs() < 1e-9, "joint {j} moving, row {i}: {} vs {want}", a[i].v - b[i].v);
        }
    }
    assert!(rigid_seen, "mixed7 should have a damped spring treated as rigid");
}
