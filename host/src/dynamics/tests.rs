//! Tests of the dynamics algorithms. The independent checks (kinetic energy and potential energy
//! from `DhJoint::transform`, the closed form of eqs. 3.41–3.43, finite differences) share no code
//! with the recursions; the identity checks (τ = M q̈ + C q̇ + g, Ṁ − 2C skew) tie the recursions
//! to each other.

// Golden values are printed by Pinocchio at full double precision; they stay as printed.
#![allow(clippy::excessive_precision)]

use super::examples::{planar2, prismatic4, tab34};
use super::*;
use crate::interval::Interval;
use crate::model::{Model, MAX_DOF};
use crate::scalar::Jet2;
use nalgebra::{Isometry3, Matrix3, Vector3};
use proptest::prelude::*;

/// xorshift64*, deterministic.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn vec(&mut self, n: usize, s: f64) -> [f64; MAX_DOF] {
        let mut v = [0.0; MAX_DOF];
        for x in v.iter_mut().take(n) {
            *x = self.range(-s, s);
        }
        v
    }
}

/// The hand-written reference models and every built-in assembly, synthesized from its modules.
fn models() -> Vec<(String, Model)> {
    let mut v = vec![
        ("ref/planar2".to_string(), planar2()),
        ("tab34".to_string(), tab34()),
        ("prismatic4".to_string(), prismatic4()),
    ];
    for a in crate::model::catalog::builtin_assemblies() {
        let loaded = crate::model::catalog::load_assembly(&a.name, None).expect("built-in assembly loads");
        let syn = crate::model::synthesis::synthesize(&loaded.modules).expect("built-in assembly synthesizes");
        v.push((a.name, syn.model));
    }
    v
}

#[test]
fn every_builtin_assembly_is_covered() {
    let names: Vec<String> = models().into_iter().map(|(n, _)| n).collect();
    for want in ["lwa4p", "planar2", "kit/VI", "planar6-elastic"] {
        assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn matvec(m: &JointMatrix, v: &[f64], n: usize) -> [f64; MAX_DOF] {
    let mut o = [0.0; MAX_DOF];
    for i in 0..n {
        for j in 0..n {
            o[i] += m[i][j] * v[j];
        }
    }
    o
}

/// τ_rigid = M q̈ + C q̇ + g and τ = (M + J) q̈ + C q̇ + f(q̇) + g, at one state.
fn check_decomposition(dm: &DynModel, q: &[f64], qd: &[f64], qdd: &[f64]) -> Result<(), String> {
    let n = dm.dof();
    let (mut m, mut c) = (joint_matrix(), joint_matrix());
    mass_matrix(dm, q, &mut m);
    coriolis_matrix(dm, q, qd, &mut c);
    let mut g = [0.0; MAX_DOF];
    gravity(dm, q, &mut g);
    let (mq, cq) = (matvec(&m, qdd, n), matvec(&c, qd, n));
    let (mut rigid, mut full) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    nea_rigid(dm, q, qd, qdd, &mut rigid);
    nea(dm, q, qd, qdd, &mut full);
    for i in 0..n {
        let expect = mq[i] + cq[i] + g[i];
        if !close(rigid[i], expect, 1e-10) {
            return Err(format!("rigid[{i}] = {} vs M q̈ + C q̇ + g = {expect}", rigid[i]));
        }
        let l = &dm.links()[i];
        let s = if qd[i] > 0.0 {
            1.0
        } else if qd[i] < 0.0 {
            -1.0
        } else {
            0.0
        };
        let expect = expect + l.rotor * qdd[i] + l.viscous * qd[i] + l.coulomb * s;
        if !close(full[i], expect, 1e-10) {
            return Err(format!("nea[{i}] = {} vs {expect}", full[i]));
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn tau_rigid_equals_m_qdd_plus_c_qd_plus_g_on_random_states(seed in any::<u64>()) {
        let mut rng = Rng(seed | 1);
        for (name, model) in models() {
            let dm = DynModel::new(&model);
            let n = dm.dof();
            let (q, qd, qdd) = (rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 5.0));
            check_decomposition(&dm, &q[..n], &qd[..n], &qdd[..n]).map_err(|e| TestCaseError::fail(format!("{name}: {e}")))?;
        }
    }

    #[test]
    fn nea_star_with_qd_a_equal_qd_equals_nea_and_is_linear_in_qd_a(seed in any::<u64>()) {
        let mut rng = Rng(seed | 1);
        for (name, model) in models() {
            let dm = DynModel::new(&model);
            let n = dm.dof();
            let (q, qd, qdd, qa) = (rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 5.0), rng.vec(n, 2.0));
            let (mut a, mut b) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
            nea(&dm, &q, &qd, &qdd, &mut a);
            nea_star(&dm, &q, &qd, &qd, &qdd, &mut b);
            for i in 0..n {
                prop_assert!(close(a[i], b[i], 1e-12), "{name}: {} vs {}", a[i], b[i]);
            }
            // NEA*(q̇_a) = NEA*(0) + C q̇_a.
            let mut c = joint_matrix();
            coriolis_matrix(&dm, &q, &qd, &mut c);
            let cqa = matvec(&c, &qa, n);
            let zero = [0.0; MAX_DOF];
            nea_star(&dm, &q, &qd, &qa, &qdd, &mut a);
            nea_star(&dm, &q, &qd, &zero, &qdd, &mut b);
            for i in 0..n {
                prop_assert!(close(a[i], b[i] + cqa[i], 1e-10), "{name}");
            }
        }
    }

    #[test]
    fn mass_matrix_is_symmetric_positive_definite(seed in any::<u64>()) {
        let mut rng = Rng(seed | 1);
        for (name, model) in models() {
            let dm = DynModel::new(&model);
            let n = dm.dof();
            let q = rng.vec(n, 3.0);
            let mut m = joint_matrix();
            mass_matrix(&dm, &q, &mut m);
            for i in 0..n {
                for j in 0..n {
                    prop_assert_eq!(m[i][j], m[j][i]);
                }
            }
            let mut l = m;
            let mut b = [1.0; MAX_DOF];
            prop_assert!(cholesky_solve(n, &mut l, &mut b).is_ok(), "{name}: not SPD");
        }
    }

    #[test]
    fn mdot_minus_2c_is_skew_symmetric(seed in any::<u64>()) {
        let mut rng = Rng(seed | 1);
        for (name, model) in models() {
            let dm = DynModel::new(&model);
            let n = dm.dof();
            let (q, qd) = (rng.vec(n, 3.0), rng.vec(n, 2.0));
            let mut jq = [Jet2::constant(0.0); MAX_DOF];
            for i in 0..n {
                jq[i] = Jet2::new(q[i], qd[i], 0.0);
            }
            let mut mj = [[Jet2::constant(0.0); MAX_DOF]; MAX_DOF];
            mass_matrix_generic(&dm, &jq, &mut mj);
            let mut c = joint_matrix();
            coriolis_matrix(&dm, &q, &qd, &mut c);
            for i in 0..n {
                for j in 0..n {
                    let nij = mj[i][j].d1 - 2.0 * c[i][j];
                    let nji = mj[j][i].d1 - 2.0 * c[j][i];
                    prop_assert!((nij + nji).abs() < 1e-10 * (1.0 + nij.abs()), "{name}: N[{i}][{j}] = {nij}, N[{j}][{i}] = {nji}");
                }
            }
        }
    }
}

#[test]
fn mass_matrix_jet_derivative_equals_finite_difference() {
    let mut rng = Rng(7);
    for (name, model) in models() {
        let dm = DynModel::new(&model);
        let n = dm.dof();
        let (q, qd, qdd) = (rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 2.0));
        let mut jq = [Jet2::constant(0.0); MAX_DOF];
        for i in 0..n {
            jq[i] = Jet2::new(q[i], qd[i], qdd[i]);
        }
        let mut mj = [[Jet2::constant(0.0); MAX_DOF]; MAX_DOF];
        mass_matrix_generic(&dm, &jq, &mut mj);
        let h = 1e-4;
        let at = |t: f64| {
            let mut qt = [0.0; MAX_DOF];
            for i in 0..n {
                qt[i] = q[i] + qd[i] * t + 0.5 * qdd[i] * t * t;
            }
            let mut m = joint_matrix();
            mass_matrix(&dm, &qt, &mut m);
            m
        };
        let (mp, m0, mm) = (at(h), at(0.0), at(-h));
        for i in 0..n {
            for j in 0..n {
                assert!(close(mj[i][j].v, m0[i][j], 1e-14), "{name}");
                let d1 = (mp[i][j] - mm[i][j]) / (2.0 * h);
                let d2 = (mp[i][j] - 2.0 * m0[i][j] + mm[i][j]) / (h * h);
                assert!((mj[i][j].d1 - d1).abs() < 1e-6, "{name} Ṁ[{i}][{j}] {} vs {d1}", mj[i][j].d1);
                assert!((mj[i][j].d2 - d2).abs() < 1e-4, "{name} M̈[{i}][{j}] {} vs {d2}", mj[i][j].d2);
            }
        }
    }
}

/// World poses of the DH frames 1..N via `DhJoint::transform` (eq. 2.3) — code the recursions
/// do not use.
fn frames(model: &Model, q: &[f64]) -> Vec<Isometry3<f64>> {
    let mut t = model.base;
    model
        .joints
        .iter()
        .zip(q)
        .map(|(j, &qi)| {
            t *= j.transform(qi);
            t
        })
        .collect()
}

#[test]
fn kinetic_energy_from_forward_kinematics_equals_half_qdt_m_qd() {
    let mut rng = Rng(11);
    for (name, model) in models() {
        let dm = DynModel::new(&model);
        let n = dm.dof();
        for _ in 0..20 {
            let (q, qd) = (rng.vec(n, 3.0), rng.vec(n, 2.0));
            let h = 1e-6;
            let shifted = |s: f64| -> Vec<f64> { (0..n).map(|i| q[i] + s * qd[i]).collect() };
            let (fp, f0, fm) = (frames(&model, &shifted(h)), frames(&model, &q[..n]), frames(&model, &shifted(-h)));
            let mut ke = 0.0;
            for i in 0..n {
                let l = &model.links[i];
                let (cp, cm) = (fp[i] * nalgebra::Point3::from(l.com), fm[i] * nalgebra::Point3::from(l.com));
                let v = (cp - cm) / (2.0 * h);
                let rd: Matrix3<f64> = (fp[i].rotation.to_rotation_matrix().into_inner()
                    - fm[i].rotation.to_rotation_matrix().into_inner())
                    / (2.0 * h);
                let r = f0[i].rotation.to_rotation_matrix().into_inner();
                let wx = rd * r.transpose();
                let w = Vector3::new(wx[(2, 1)], wx[(0, 2)], wx[(1, 0)]);
                let wb = r.transpose() * w;
                ke += 0.5 * l.mass * v.norm_squared() + 0.5 * (wb.transpose() * l.inertia * wb)[0];
            }
            let mut m = joint_matrix();
            mass_matrix(&dm, &q, &mut m);
            let mq = matvec(&m, &qd, n);
            let ke_m: f64 = 0.5 * (0..n).map(|i| qd[i] * mq[i]).sum::<f64>();
            assert!(close(ke, ke_m, 1e-7), "{name}: {ke} vs {ke_m}");
        }
    }
}

#[test]
fn gravity_torques_equal_gradient_of_potential_energy() {
    let mut rng = Rng(13);
    let gw = [0.3, -1.2, -9.7];
    for (name, model) in models() {
        let dm = DynModel::with_gravity(&model, gw);
        let n = dm.dof();
        let potential = |q: &[f64]| -> f64 {
            frames(&model, q)
                .iter()
                .zip(&model.links)
                .map(|(t, l)| -l.mass * Vector3::from(gw).dot(&(t * nalgebra::Point3::from(l.com)).coords))
                .sum()
        };
        for _ in 0..20 {
            let q = rng.vec(n, 3.0);
            let mut g = [0.0; MAX_DOF];
            gravity(&dm, &q, &mut g);
            for i in 0..n {
                let h = 1e-6;
                let (mut qp, mut qm) = (q, q);
                qp[i] += h;
                qm[i] -= h;
                let d = (potential(&qp[..n]) - potential(&qm[..n])) / (2.0 * h);
                assert!(close(g[i], d, 1e-6), "{name}: g[{i}] = {} vs ∂U/∂q = {d}", g[i]);
            }
        }
    }
}

#[test]
fn planar2_matches_closed_form_3_41_to_3_43() {
    let model = planar2();
    let mut dm = DynModel::new(&model);
    // Unequal parameters so that swapped indices show.
    let (m1, m2, i1, i2, lc1, lc2, l1, g) = (10.0, 7.0, 0.9, 0.6, 0.45, 0.35, 1.0, 9.81);
    let mut p0 = dm.links()[0];
    p0.mass = m1;
    p0.com = [lc1 - 1.0, 0.0, 0.0];
    p0.inertia[2][2] = i1;
    let mut p1 = dm.links()[1];
    p1.mass = m2;
    p1.com = [lc2 - 1.0, 0.0, 0.0];
    p1.inertia[2][2] = i2;
    dm.set_link_params(0, p0);
    dm.set_link_params(1, p1);
    let mut rng = Rng(3);
    for _ in 0..100 {
        let (q, qd) = (rng.vec(2, 3.0), rng.vec(2, 2.0));
        let (s2, c2) = q[1].sin_cos();
        let m11 = i1 + i2 + m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2);
        let m12 = i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2);
        let m22 = i2 + m2 * lc2 * lc2;
        let k = m2 * l1 * lc2 * s2;
        let cc = [[-k * qd[1], -k * (qd[0] + qd[1])], [k * qd[0], 0.0]];
        let g1 = (m1 * lc1 + m2 * l1) * g * q[0].cos() + m2 * lc2 * g * (q[0] + q[1]).cos();
        let g2 = m2 * lc2 * g * (q[0] + q[1]).cos();
        let (mut m, mut c) = (joint_matrix(), joint_matrix());
        mass_matrix(&dm, &q, &mut m);
        coriolis_matrix(&dm, &q, &qd, &mut c);
        let mut gv = [0.0; MAX_DOF];
        gravity(&dm, &q, &mut gv);
        let mm = [[m11, m12], [m12, m22]];
        for i in 0..2 {
            for j in 0..2 {
                assert!(close(m[i][j], mm[i][j], 1e-12), "M[{i}][{j}] = {} vs {}", m[i][j], mm[i][j]);
                assert!(close(c[i][j], cc[i][j], 1e-12), "C[{i}][{j}] = {} vs {}", c[i][j], cc[i][j]);
            }
        }
        assert!(close(gv[0], g1, 1e-12) && close(gv[1], g2, 1e-12), "{gv:?} vs {g1}, {g2}");
    }
}

#[test]
fn forward_dynamics_inverts_nea() {
    let mut rng = Rng(5);
    for (name, model) in models() {
        let dm = DynModel::new(&model);
        let n = dm.dof();
        for _ in 0..50 {
            let (q, qd, u) = (rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 50.0));
            let mut qdd = [0.0; MAX_DOF];
            forward_dynamics(&dm, &q, &qd, &u, &mut qdd).unwrap();
            let mut tau = [0.0; MAX_DOF];
            nea(&dm, &q, &qd, &qdd, &mut tau);
            for i in 0..n {
                assert!(close(tau[i], u[i], 1e-9), "{name}: {} vs {}", tau[i], u[i]);
            }
        }
    }
}

/// Bounds of `model` widened by ±`frac` of each nominal value (plus a small absolute margin).
fn widened(dm: &DynModel, frac: f64) -> Vec<LinkParams<Interval>> {
    let w = |v: f64| Interval::new(v - frac * v.abs() - 1e-3, v + frac * v.abs() + 1e-3);
    let wi = |v: f64| Interval::new(v - frac * v.abs() - 1e-5, v + frac * v.abs() + 1e-5);
    dm.links()
        .iter()
        .map(|l| LinkParams {
            mass: w(l.mass),
            com: l.com.map(w),
            inertia: l.inertia.map(|r| r.map(wi)),
            viscous: w(l.viscous),
            coulomb: w(l.coulomb),
            rotor: wi(l.rotor),
            link_damping: Interval::point(l.link_damping),
        })
        .collect()
}

fn sample(i: Interval, rng: &mut Rng) -> f64 {
    match (rng.next() * 10.0) as u32 {
        0 => i.lo,
        1 => i.hi,
        _ => (i.lo + (i.hi - i.lo) * rng.next()).clamp(i.lo, i.hi),
    }
}

/// A parameter set inside the bounds `bi`, vertices often ([`sample`]); the symmetric inertia
/// entries share one value.
fn sample_link(bi: &LinkParams<Interval>, rng: &mut Rng) -> LinkParams<f64> {
    let mut inertia = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in r..3 {
            inertia[r][c] = sample(bi.inertia[r][c], rng);
            inertia[c][r] = inertia[r][c];
        }
    }
    LinkParams {
        mass: sample(bi.mass, rng),
        com: bi.com.map(|c| sample(c, rng)),
        inertia,
        viscous: sample(bi.viscous, rng),
        coulomb: sample(bi.coulomb, rng),
        rotor: sample(bi.rotor, rng),
        link_damping: bi.link_damping.lo,
    }
}

#[test]
fn ianea_star_encloses_nea_star_for_10k_parameter_sets() {
    let mut rng = Rng(17);
    let mut cases = vec![];
    let t = tab34();
    cases.push(("tab34", DynModel::new(&t)));
    let mut p = DynModel::new(&prismatic4());
    let b = widened(&p, 0.2);
    p.set_bounds(Some(&b));
    cases.push(("prismatic4 ±20 %", p));
    for (name, model) in models().into_iter().skip(3) {
        let mut dm = DynModel::new(&model);
        if dm.bounds().is_none() {
            let b = widened(&dm, 0.1);
            dm.set_bounds(Some(&b));
        }
        cases.push((Box::leak(name.into_boxed_str()), dm));
    }
    for (name, dm) in cases {
        let n = dm.dof();
        let bounds: Vec<_> = dm.bounds().unwrap().to_vec();
        let (states, sets) =
            if name.starts_with("tab34") || name.starts_with("prismatic4") { (50, 200) } else { (10, 100) };
        for _ in 0..states {
            let (q, qd, qa, qdd) = (rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 2.0), rng.vec(n, 5.0));
            let mut enc = [Interval::point(0.0); MAX_DOF];
            ianea_star(&dm, &q, &qd, &qa, &qdd, &mut enc).unwrap();
            let mut s = dm.clone();
            for _ in 0..sets {
                for (i, bi) in bounds.iter().enumerate() {
                    s.set_link_params(i, sample_link(bi, &mut rng));
                }
                let mut tau = [0.0; MAX_DOF];
                nea_star(&s, &q, &qd, &qa, &qdd, &mut tau);
                for i in 0..n {
                    assert!(enc[i].contains(tau[i]), "{name}: τ[{i}] = {} ∉ {:?}", tau[i], enc[i]);
                }
            }
        }
    }
}

#[test]
fn ianea_star_collapses_to_nea_star_for_zero_width_bounds() {
    let mut rng = Rng(19);
    for (name, model) in models() {
        let mut dm = DynModel::new(&model);
        let b = widened(&dm, 0.0).iter().zip(dm.links()).map(|(_, l)| l.map(Interval::point)).collect::<Vec<_>>();
        dm.set_bounds(Some(&b));
        let n = dm.dof();
        for _ in 0..100 {
            let (q, qd, qa, qdd) = (rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 2.0), rng.vec(n, 5.0));
            let mut enc = [Interval::point(0.0); MAX_DOF];
            ianea_star(&dm, &q, &qd, &qa, &qdd, &mut enc).unwrap();
            let mut tau = [0.0; MAX_DOF];
            nea_star(&dm, &q, &qd, &qa, &qdd, &mut tau);
            for i in 0..n {
                assert!(enc[i].contains(tau[i]), "{name}");
                assert!(enc[i].width() <= 1e-11 * (1.0 + tau[i].abs()), "{name}: width {}", enc[i].width());
            }
            let mut phi = [Interval::point(0.0); MAX_DOF];
            let d = [Interval::point(0.0); MAX_DOF];
            phi_pb(&dm, &q, &qd, &qa, &qdd, &d[..n], &mut phi).unwrap();
            let mut r = [0.0; MAX_DOF];
            rho(&phi[..n], &mut r);
            for i in 0..n {
                assert!(phi[i].contains(0.0) && r[i] < 1e-10 * (1.0 + tau[i].abs()), "{name}");
            }
        }
    }
}

#[test]
fn phi_id_bounds_the_perturbation_of_the_true_parameters() {
    // Eq. 3.39 with the payload of Tab. 3.4: the true last link is at the far end of [Δ].
    let model = tab34();
    let dm = DynModel::new(&model);
    let mut truth = dm.clone();
    let mut l6 = dm.links()[5];
    l6.mass = 3.0;
    l6.com[2] = 0.042;
    truth.set_link_params(5, l6);
    let mut rng = Rng(23);
    for _ in 0..100 {
        let (q, qd, y) = (rng.vec(6, 3.0), rng.vec(6, 2.0), rng.vec(6, 5.0));
        let d = [Interval::new(-0.5, 0.5); 6];
        let mut phi = [Interval::point(0.0); MAX_DOF];
        phi_id(&dm, &q, &qd, &y, &d, &mut phi).unwrap();
        let (mut a, mut b) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        nea(&truth, &q, &qd, &y, &mut a);
        nea(&dm, &q, &qd, &y, &mut b);
        let mut r = [0.0; MAX_DOF];
        rho(&phi[..6], &mut r);
        for i in 0..6 {
            let w = a[i] - b[i];
            assert!(phi[i].contains(w + 0.5) && phi[i].contains(w - 0.5) && r[i] >= w.abs());
        }
    }
    let mut nb = DynModel::new(&planar2());
    nb.set_bounds(None);
    assert_eq!(
        ianea_star(&nb, &[0.0; 2], &[0.0; 2], &[0.0; 2], &[0.0; 2], &mut [Interval::point(0.0); 2]),
        Err(NoBounds)
    );
}

/// Smooth test trajectory q_i(t) = A_i sin(ω_i t + φ_i) and its derivatives up to order 4.
fn trajectory(n: usize, t: f64) -> [[f64; MAX_DOF]; 5] {
    let mut out = [[0.0; MAX_DOF]; 5];
    for i in 0..n {
        let (a, w, ph) = (0.8 + 0.1 * i as f64, 1.3 + 0.4 * i as f64, 0.3 * i as f64);
        let (s, c) = (w * t + ph).sin_cos();
        out[0][i] = a * s;
        out[1][i] = a * w * c;
        out[2][i] = -a * w * w * s;
        out[3][i] = -a * w * w * w * c;
        out[4][i] = a * w * w * w * w * s;
    }
    out
}

/// First and second derivative at the centre of f(−2h), f(−h), f(0), f(h), f(2h) (fourth order).
fn stencil(f: impl Fn(usize) -> f64, h: f64) -> (f64, f64) {
    let d1 = (f(0) - 8.0 * f(1) + 8.0 * f(3) - f(4)) / (12.0 * h);
    let d2 = (-f(0) + 16.0 * f(1) - 30.0 * f(2) + 16.0 * f(3) - f(4)) / (12.0 * h * h);
    (d1, d2)
}

fn with_elastic_joints(mut model: Model) -> Model {
    for (i, l) in model.links.iter_mut().enumerate() {
        if i % 3 != 2 {
            l.elastic =
                Some(protocol::Elasticity { stiffness: 2000.0 + 500.0 * i as f64, link_damping: 0.5 + i as f64 });
        }
    }
    model
}

#[test]
fn nea_d1_d2_equal_finite_differences_of_the_link_side_model() {
    for (name, model) in models() {
        let dm = DynModel::new(&with_elastic_joints(model));
        let n = dm.dof();
        // The link-side model M q̈ + C q̇ + D q̇ + g, assembled from the rigid NEA and D.
        let link_side = |t: f64| {
            let tr = trajectory(n, t);
            let mut tau = [0.0; MAX_DOF];
            nea_rigid(&dm, &tr[0], &tr[1], &tr[2], &mut tau);
            for i in 0..n {
                tau[i] += dm.links()[i].link_damping * tr[1][i];
            }
            tau
        };
        for k in 0..10 {
            let t = 0.37 * k as f64;
            let tr = trajectory(n, t);
            let (mut d1, mut d2) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
            nea_d1(&dm, &tr[0], &tr[1], &tr[2], &tr[3], &mut d1);
            nea_d2(&dm, &tr[0], &tr[1], &tr[2], &tr[3], &tr[4], &mut d2);
            let h = 5e-4;
            let f = [link_side(t - 2.0 * h), link_side(t - h), link_side(t), link_side(t + h), link_side(t + 2.0 * h)];
            for i in 0..n {
                let (f1, f2) = stencil(|k| f[k][i], h);
                assert!(close(d1[i], f1, 1e-7), "{name}: NEA'[{i}] = {} vs {f1}", d1[i]);
                assert!(close(d2[i], f2, 1e-6), "{name}: NEA''[{i}] = {} vs {f2}", d2[i]);
            }
        }
    }
}

#[test]
fn ejnea_equals_the_motor_torque_of_the_elastic_joint_model() {
    // u = J θ̈ + f(θ̇) + K(θ − q) with θ = q + K⁻¹(M q̈ + h) (eq. 4.1), θ̇ and θ̈ by finite
    // differences of θ(t); rigid joints: θ = q, u = (M + J) q̈ + h + f(q̇).
    for (name, model) in models() {
        let dm = DynModel::new(&with_elastic_joints(model));
        let n = dm.dof();
        let theta = |t: f64| {
            let tr = trajectory(n, t);
            let mut tau = [0.0; MAX_DOF];
            nea_rigid(&dm, &tr[0], &tr[1], &tr[2], &mut tau);
            let mut th = [0.0; MAX_DOF];
            for i in 0..n {
                tau[i] += dm.links()[i].link_damping * tr[1][i];
                th[i] = tr[0][i] + dm.compliance()[i] * tau[i];
            }
            (th, tau)
        };
        for k in 0..10 {
            let t = 0.41 * k as f64 + 0.05;
            let tr = trajectory(n, t);
            let mut u = [0.0; MAX_DOF];
            ejnea(&dm, &tr[0], &tr[1], &tr[2], &tr[3], &tr[4], &mut u);
            let h = 5e-4;
            let th = [theta(t - 2.0 * h).0, theta(t - h).0, theta(t).0, theta(t + h).0, theta(t + 2.0 * h).0];
            let (t0, tau0) = theta(t);
            for i in 0..n {
                let l = &dm.links()[i];
                let (thd, thdd) = stencil(|k| th[k][i], h);
                let elastic = if dm.compliance()[i] > 0.0 { (t0[i] - tr[0][i]) / dm.compliance()[i] } else { tau0[i] };
                let expect = l.rotor * thdd + l.viscous * thd + l.coulomb * thd.signum() + elastic;
                assert!(close(u[i], expect, 1e-7), "{name}: u[{i}] = {} vs {expect}", u[i]);
            }
        }
    }
}

proptest! {
    #[test]
    fn midrad_operations_enclose_every_pair_of_members(
        a in -1e3f64..1e3, wa in 0f64..10.0, b in -1e3f64..1e3, wb in 0f64..10.0,
        s in 0f64..=1.0, t in 0f64..=1.0, k in -50f64..50.0,
    ) {
        let (x, y) = (Interval::new(a, a + wa), Interval::new(b, b + wb));
        let (mx, my) = (MidRad::from_interval(x), MidRad::from_interval(y));
        prop_assert!(mx.to_interval(0).encloses(&x));
        let (u, v) = (x.lo + (x.hi - x.lo) * s, y.lo + (y.hi - y.lo) * t);
        prop_assert!((mx + my).to_interval(8).contains(u + v));
        prop_assert!((mx - my).to_interval(8).contains(u - v));
        prop_assert!((mx * my).to_interval(8).contains(u * v));
        prop_assert!((mx * k).to_interval(8).contains(u * k));
        prop_assert!((-mx).to_interval(8).contains(-u));
        // Point operands: the exact sum of two doubles lies strictly inside.
        let p = MidRad::from(a) + MidRad::from(b);
        prop_assert!(p.m - p.r < a + b && a + b < p.m + p.r);
    }
}

#[test]
fn nea_matches_pinocchio_rnea_on_tab34() {
    // Golden values from Pinocchio 4.1 `rnea` (C++, pip wheel `pin`) on the Tab. 3.4 arm built by
    // hand (joint i about z of DH frame i−1, armature σ_r² I_m, no friction): an independent
    // library and an independent frame convention (spatial algebra in joint frames).
    let q = [
        1.7792579057270759,
        0.58110096948033929,
        -0.24450667287490768,
        0.90533084055605251,
        2.6313162862776442,
        0.70488904442182432,
    ];
    let qd = [
        -1.2662608484265261,
        -0.21666896980626627,
        -0.66516555392539489,
        -1.7743536941515425,
        -1.9968849409256697,
        0.44661264988057514,
    ];
    let qdd = [
        2.7969099761266127,
        -4.0002507945615928,
        -3.5713318558383849,
        2.2199877164557336,
        4.9221156425350934,
        -4.9293369135708627,
    ];
    let pin = [
        6.6546858476505228,
        -36.882989274758906,
        4.1783099832277486,
        2.5801036659589816,
        -0.34845963005398028,
        -0.84589740199547947,
    ];
    let dm = DynModel::new(&tab34());
    let mut tau = [0.0; 6];
    nea_rigid(&dm, &q, &qd, &qdd, &mut tau);
    for i in 0..6 {
        let t = tau[i] + dm.links()[i].rotor * qdd[i];
        assert!((t - pin[i]).abs() < 1e-12, "τ[{i}] = {t} vs Pinocchio {}", pin[i]);
    }
}

#[test]
fn synthesized_lwa4p_has_the_dynamics_of_the_hand_written_tab34_arm() {
    // lwa4p is synthesized from module data (catalog + Alg. 1 + eqs. 2.17–2.26); tab34 is typed in
    // from Tab. 3.4 and checked against Pinocchio above. Same arm, so same NEA and M everywhere.
    let (_, lwa) = models().into_iter().find(|(n, _)| n == "lwa4p").unwrap();
    let (a, b) = (DynModel::new(&lwa), DynModel::new(&tab34()));
    let mut rng = Rng(29);
    for _ in 0..100 {
        let (q, qd, qdd) = (rng.vec(6, 3.0), rng.vec(6, 2.0), rng.vec(6, 5.0));
        let (mut ta, mut tb) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        nea(&a, &q, &qd, &qdd, &mut ta);
        nea(&b, &q, &qd, &qdd, &mut tb);
        for i in 0..6 {
            assert!(close(ta[i], tb[i], 1e-9), "τ[{i}]: lwa4p {} vs Tab. 3.4 {}", ta[i], tb[i]);
        }
    }
}

/// The N-pass formulation of C (the one `coriolis_matrix` replaced), kept as the reference: column
/// j = NEA*(q, q̇, e_j, 0) with gravity off and no drive terms, by the full recursion.
fn coriolis_matrix_n_passes(dm: &DynModel, q: &[f64], qd: &[f64], c: &mut JointMatrix) {
    let n = dm.dof();
    let zero = [0.0; MAX_DOF];
    let mut e = [0.0; MAX_DOF];
    let mut col = [0.0; MAX_DOF];
    for j in 0..n {
        e[j] = 1.0;
        newton_euler::<true, _, _, _>(dm, dm.links(), q, qd, &e, &zero, [0.0; 3], JointTerms::Rigid, &mut col);
        e[j] = 0.0;
        for i in 0..n {
            c[i][j] = col[i];
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn coriolis_matrix_equals_the_n_pass_nea_star_formulation(seed in any::<u64>()) {
        let mut rng = Rng(seed | 1);
        for (name, model) in models() {
            let dm = DynModel::new(&model);
            let n = dm.dof();
            let (q, qd) = (rng.vec(n, 3.0), rng.vec(n, 2.0));
            let (mut c, mut r) = (joint_matrix(), joint_matrix());
            coriolis_matrix(&dm, &q, &qd, &mut c);
            coriolis_matrix_n_passes(&dm, &q, &qd, &mut r);
            for i in 0..n {
                for j in 0..n {
                    prop_assert!(close(c[i][j], r[i][j], 1e-12), "{name}: C[{i}][{j}] = {} vs {}", c[i][j], r[i][j]);
                }
            }
            // Generic over the kinematic type: on jets the value part is the f64 result.
            let (mut jq, mut jqd) = ([Jet2::constant(0.0); MAX_DOF], [Jet2::constant(0.0); MAX_DOF]);
            for i in 0..n {
                jq[i] = Jet2::new(q[i], qd[i], 0.0);
                jqd[i] = Jet2::new(qd[i], 0.0, 0.0);
            }
            let mut cj = [[Jet2::constant(0.0); MAX_DOF]; MAX_DOF];
            coriolis_matrix_generic(&dm, &jq, &jqd, &mut cj);
            for i in 0..n {
                for j in 0..n {
                    prop_assert!(close(cj[i][j].v, c[i][j], 1e-14), "{name}: jet C[{i}][{j}]");
                }
            }
        }
    }
}

#[test]
fn mdot_from_finite_differences_minus_2c_is_skew_symmetric() {
    let mut rng = Rng(17);
    for (name, model) in models() {
        let dm = DynModel::new(&model);
        let n = dm.dof();
        for _ in 0..20 {
            let (q, qd) = (rng.vec(n, 3.0), rng.vec(n, 2.0));
            let h = 1e-5;
            let at = |s: f64| {
                let mut qs = q;
                for i in 0..n {
                    qs[i] += s * qd[i];
                }
                let mut m = joint_matrix();
                mass_matrix(&dm, &qs, &mut m);
                m
            };
            let (mp, mm) = (at(h), at(-h));
            let mut c = joint_matrix();
            coriolis_matrix(&dm, &q, &qd, &mut c);
            for i in 0..n {
                for j in 0..n {
                    let nij = (mp[i][j] - mm[i][j]) / (2.0 * h) - 2.0 * c[i][j];
                    let nji = (mp[j][i] - mm[j][i]) / (2.0 * h) - 2.0 * c[j][i];
                    assert!(
                        (nij + nji).abs() < 1e-6 * (1.0 + nij.abs()),
                        "{name}: N[{i}][{j}] = {nij}, N[{j}][{i}] = {nji}"
                    );
                }
            }
        }
    }
}

/// Rounding slack of the f64 reference w itself (two NEA* evaluations), N·m: the enclosure is
/// guaranteed for the exact-arithmetic w; the sampled w carries its own rounding.
fn w_slack(w: f64) -> f64 {
    1e-10 * (1.0 + w.abs())
}

/// (mean, max) of width(enclosure) / (sampled range) over components whose sampled range exceeds
/// 1e-9, for the tight form and for IANEA* (Alg. 4); asserts soundness of both on the way.
fn width_ratios(dm: &DynModel, states: usize, k: usize, seed: u64) -> ((f64, f64), (f64, f64)) {
    let n = dm.dof();
    let mut rng = Rng(seed);
    let samples = enclosure::grid_samples(dm, k);
    let zero = [Interval::point(0.0); MAX_DOF];
    let (mut tight, mut direct) = (vec![], vec![]);
    for _ in 0..states {
        let s = [rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 2.0), rng.vec(n, 5.0)];
        let (mut pt, mut pd) = ([Interval::point(0.0); MAX_DOF], [Interval::point(0.0); MAX_DOF]);
        phi_pb_tight(dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &zero[..n], &mut pt).unwrap();
        phi_pb(dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &zero[..n], &mut pd).unwrap();
        let ws = enclosure::sampled_w(dm, &samples, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n]);
        for i in 0..n {
            let (lo, hi) = ws.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), w| (l.min(w[i]), h.max(w[i])));
            for w in &ws {
                assert!(
                    pt[i].lo - w_slack(w[i]) <= w[i] && w[i] <= pt[i].hi + w_slack(w[i]),
                    "tight: w[{i}] = {} ∉ {:?}",
                    w[i],
                    pt[i]
                );
                assert!(pd[i].contains(w[i]), "direct: w[{i}] = {} ∉ {:?}", w[i], pd[i]);
            }
            if hi - lo > 1e-9 {
                tight.push(pt[i].width() / (hi - lo));
                direct.push(pd[i].width() / (hi - lo));
            }
        }
    }
    let stats = |v: &[f64]| (v.iter().sum::<f64>() / v.len() as f64, v.iter().cloned().fold(0.0, f64::max));
    (stats(&tight), stats(&direct))
}

/// Measured by `cargo test -p modrob --lib tight_enclosure -- --nocapture` (2026-12-17, random
/// states |q| ≤ 3, |q̇|, |q̇_a| ≤ 2, |q̈_a| ≤ 5, exact range from a 5-point grid of every uncertain
/// scalar, all vertices included): planar2 tight mean 1.0000 / max 1.0000, IANEA* mean 2.60 /
/// max 18.4; tab34 (Tab. 3.4 bounds) tight mean 1.0001 / max 1.0024, IANEA* mean 10.5 / max 93.
/// With one uncertain COM component per link the tight form is the exact range (the 0.24 % is the
/// grid missing an interior extremum of h(c)). Asserted: the goals (mean ≤ 1.5, max ≤ 2.5)
/// and that IANEA* is at least 1.3× wider on average (measured 2.6× and 10×: 2× margin on the smaller).
#[test]
fn tight_enclosure_is_the_exact_range_on_planar2_and_tab34() {
    for (name, model, states) in [("planar2", planar2(), 40), ("tab34", tab34(), 12)] {
        let dm = DynModel::new(&model);
        let ((tm, tx), (dmn, dmx)) = width_ratios(&dm, states, 5, 41);
        println!("{name}: tight mean {tm:.4} max {tx:.4}; IANEA* mean {dmn:.3} max {dmx:.3}");
        assert!(tm >= 1.0 - 1e-9, "{name}: tight narrower than the sampled range: {tm}");
        assert!(tm <= 1.5 && tx <= 2.5, "{name}: tight mean {tm}, max {tx}");
        assert!(dmn / tm >= 1.3, "{name}: tight {tm} not clearly tighter than IANEA* {dmn}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Soundness on arms whose every link is uncertain (several COM components each, where the
    /// cross products of two COM components are only enclosed, not exact): every sampled w lies in
    /// the tight \[Φ_PB\]. (It can then be a little wider than IANEA*'s at some joint: 0.5605 vs
    /// 0.5601 N·m in one case found here, so no ordering is asserted.)
    #[test]
    fn tight_enclosure_is_sound_with_every_link_uncertain(seed in 1u64..u64::MAX, rel in 0.05f64..0.4) {
        let mut dm = DynModel::new(&tab34());
        let b = widened(&dm, rel);
        dm.set_bounds(Some(&b));
        let n = dm.dof();
        let mut rng = Rng(seed);
        let zero = [Interval::point(0.0); MAX_DOF];
        let s = [rng.vec(n, 3.0), rng.vec(n, 2.0), rng.vec(n, 2.0), rng.vec(n, 5.0)];
        let mut pt = [Interval::point(0.0); MAX_DOF];
        phi_pb_tight(&dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &zero[..n], &mut pt).unwrap();
        let bounds: Vec<_> = dm.bounds().unwrap().to_vec();
        let samples: Vec<Vec<(usize, LinkParams<f64>)>> = (0..200)
            .map(|_| {
                bounds
                    .iter()
                    .enumerate()
                    .map(|(i, bi)| (i, sample_link(bi, &mut rng)))
                    .collect()
            })
            .collect();
        for w in enclosure::sampled_w(&dm, &samples, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n]) {
            for i in 0..n {
                prop_assert!(pt[i].lo - w_slack(w[i]) <= w[i] && w[i] <= pt[i].hi + w_slack(w[i]),
                    "w[{}] = {} ∉ {:?}", i, w[i], pt[i]);
            }
        }
    }
}

#[test]
fn tight_enclosure_of_degenerate_bounds_is_the_disturbance() {
    let mut dm = DynModel::new(&tab34());
    let b: Vec<_> = dm.links().iter().map(|l| l.map(Interval::point)).collect();
    dm.set_bounds(Some(&b));
    assert!(!dm.any_uncertain());
    let d = [Interval::new(-0.5, 0.25); MAX_DOF];
    let mut phi = [Interval::point(9.0); MAX_DOF];
    phi_pb_tight(&dm, &[0.1; 6], &[0.2; 6], &[0.3; 6], &[0.4; 6], &d[..6], &mut phi).unwrap();
    for p in &phi[..6] {
        assert_eq!(*p, Interval::new(-0.25, 0.5));
    }
    let mut nb = DynModel::new(&planar2());
    nb.set_bounds(None);
    assert_eq!(phi_id_tight(&nb, &[0.0; 2], &[0.0; 2], &[0.0; 2], &d[..2], &mut phi[..2]), Err(NoBounds));
}

/// (mean, max) of width(a-priori \[Φ_PB\]) / width(rounding-tracked \[Φ_PB\]) over components wider
/// than 1e-9, at `states` random states scaled by `scale` (q̇, q̇_a by `scale`, q̈_a by `scale²`);
/// asserts on the way that the a-priori enclosure contains the tracked one's midpoint and, when
/// `exact` (one uncertain COM component per link: both are the exact range up to rounding), that
/// their endpoints agree to 1e-9 of the width plus 1e-12 of the magnitude.
fn a_priori_vs_tracked(dm: &DynModel, states: usize, scale: f64, exact: bool, seed: u64) -> (f64, f64) {
    let n = dm.dof();
    let mut rng = Rng(seed);
    let d = [Interval::new(-0.5, 0.25); MAX_DOF];
    let mut ratios = vec![];
    for _ in 0..states {
        let s = [rng.vec(n, 3.0), rng.vec(n, 2.0 * scale), rng.vec(n, 2.0 * scale), rng.vec(n, 5.0 * scale * scale)];
        let (mut pn, mut po) = ([Interval::point(0.0); MAX_DOF], [Interval::point(0.0); MAX_DOF]);
        phi_pb_tight(dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &d[..n], &mut pn).unwrap();
        enclosure::tracked::phi_pb_tight_tracked(dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &d[..n], &mut po)
            .unwrap();
        for i in 0..n {
            assert!(pn[i].contains(po[i].mid()), "joint {i}: {:?} misses the tracked midpoint of {:?}", pn[i], po[i]);
            let tol = 1e-9 * po[i].width() + 1e-12 * po[i].mag();
            if exact {
                assert!(
                    (pn[i].lo - po[i].lo).abs() <= tol && (pn[i].hi - po[i].hi).abs() <= tol,
                    "joint {i}: a-priori {:?} vs tracked {:?}",
                    pn[i],
                    po[i]
                );
            }
            if po[i].width() > 1e-9 {
                ratios.push(pn[i].width() / po[i].width());
            }
        }
    }
    (ratios.iter().sum::<f64>() / ratios.len() as f64, ratios.iter().cloned().fold(0.0, f64::max))
}

/// Width ratio a-priori / tracked measured by `cargo test --release -p modrob --lib
/// a_priori_enclosure -- --nocapture` (2026-12-18): 1.0000000 (mean and max) on planar2, tab34
/// and lwa4p at ordinary and at 10³× velocities (asserted: ≤ 1 + 10⁻⁹). With every link of tab34
/// uncertain (±30 %, several COM components each) the a-priori form expands h(c) about c₀, where the
/// tracked one used c itself, so the products of two COM components are enclosed differently:
/// mean 0.9989, max 1.0001 (asserted: mean ≤ 1).
const A_PRIORI_OVER_TRACKED_MAX: f64 = 1.0 + 1e-9;

/// The a-priori rounding bound (plain f64 coefficients with shadows) replaces the rounding-tracked
/// evaluation without losing tightness: where both are the exact range (one uncertain COM
/// component per link) they agree to 1e-9 of the width, also at large magnitudes (q̇ ≈ 2·10³,
/// q̈ ≈ 5·10⁶, where rounding is ≈ 10⁶ times larger); the a-priori one always contains the
/// tracked one's midpoint.
#[test]
fn a_priori_enclosure_matches_the_rounding_tracked_one() {
    let loaded = crate::model::catalog::load_assembly("lwa4p", None).unwrap();
    let lwa4p = crate::model::synthesis::synthesize(&loaded.modules).unwrap().model;
    for (name, model) in [("planar2", planar2()), ("tab34", tab34()), ("lwa4p", lwa4p)] {
        let dm = DynModel::new(&model);
        for scale in [1.0, 1e3] {
            let (mean, max) = a_priori_vs_tracked(&dm, 40, scale, true, 7);
            println!("{name} ×{scale}: a-priori / tracked width mean {mean:.7} max {max:.7}");
            assert!(max <= A_PRIORI_OVER_TRACKED_MAX, "{name}: {max}");
        }
    }
    let mut dm = DynModel::new(&tab34());
    let b = widened(&dm, 0.3);
    dm.set_bounds(Some(&b));
    let (mean, max) = a_priori_vs_tracked(&dm, 40, 1.0, false, 9);
    println!("tab34 every link ±30 %: a-priori / tracked width mean {mean:.4} max {max:.4}");
    assert!(mean <= 1.0, "the centred form is wider on average: {mean}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Soundness at large magnitudes, where the f64 rounding of the coefficients is far above the
    /// slack of the sampled reference: every sampled w (q̇ up to 2·10³ rad/s, q̈ up to 5·10⁶
    /// rad/s², evaluated in f64 with its own rounding slack) lies in the a-priori \[Φ_PB\] of lwa4p
    /// with the Tab. 3.4 bounds.
    #[test]
    fn a_priori_enclosure_is_sound_at_large_magnitudes(seed in 1u64..u64::MAX) {
        let loaded = crate::model::catalog::load_assembly("lwa4p", None).unwrap();
        let dm = DynModel::new(&crate::model::synthesis::synthesize(&loaded.modules).unwrap().model);
        let n = dm.dof();
        let mut rng = Rng(seed);
        let s = [rng.vec(n, 3.0), rng.vec(n, 2e3), rng.vec(n, 2e3), rng.vec(n, 5e6)];
        let zero = [Interval::point(0.0); MAX_DOF];
        let mut pt = [Interval::point(0.0); MAX_DOF];
        phi_pb_tight(&dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &zero[..n], &mut pt).unwrap();
        let samples = enclosure::grid_samples(&dm, 3);
        for w in enclosure::sampled_w(&dm, &samples, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n]) {
            for i in 0..n {
                // The f64 reference's own rounding: two NEA* of magnitude ≈ m·|q̈|·1 m.
                let slack = 1e-12 * (1.0 + w[i].abs()) + 1e-13 * 3.0 * 5e6;
                prop_assert!(pt[i].lo - slack <= w[i] && w[i] <= pt[i].hi + slack, "w[{}] = {} ∉ {:?}", i, w[i], pt[i]);
            }
        }
    }
}
