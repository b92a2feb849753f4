//! Proves that the dynamics algorithms never touch the heap: a counting global allocator records
//! every allocation, and each algorithm is called on every reference model with the counter armed.

use modrob::dynamics::{self, examples, DynModel};
use modrob::interval::Interval;
use modrob::model::MAX_DOF;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn the_counter_sees_an_allocation() {
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 10]))), 1);
}

#[test]
fn dynamics_algorithms_do_not_allocate() {
    for model in [examples::tab34(), examples::planar2(), examples::prismatic4()] {
        let mut model = model;
        for l in model.links.iter_mut() {
            l.elastic = Some(protocol::Elasticity { stiffness: 3000.0, link_damping: 1.0 });
        }
        let dm = DynModel::new(&model);
        let v = |s: f64| {
            let mut a = [0.0; MAX_DOF];
            for (i, x) in a.iter_mut().enumerate() {
                *x = s * (i as f64 + 1.0).sin();
            }
            a
        };
        let (q, qd, qa, qdd, q3, q4) = (v(1.0), v(0.7), v(-0.4), v(2.0), v(3.0), v(-5.0));
        let n = dm.dof();
        let count = allocations(|| {
            let mut t = [0.0; MAX_DOF];
            let mut ti = [Interval::point(0.0); MAX_DOF];
            let mut m = dynamics::joint_matrix();
            dynamics::nea(&dm, &q[..n], &qd[..n], &qdd[..n], &mut t[..n]);
            dynamics::nea_rigid(&dm, &q[..n], &qd[..n], &qdd[..n], &mut t[..n]);
            dynamics::nea_star(&dm, &q[..n], &qd[..n], &qa[..n], &qdd[..n], &mut t[..n]);
            dynamics::gravity(&dm, &q[..n], &mut t[..n]);
            dynamics::mass_matrix(&dm, &q[..n], &mut m);
            dynamics::coriolis_matrix(&dm, &q[..n], &qd[..n], &mut m);
            dynamics::forward_dynamics(&dm, &q[..n], &qd[..n], &qdd[..n], &mut t[..n]).unwrap();
            dynamics::ianea_star(&dm, &q[..n], &qd[..n], &qa[..n], &qdd[..n], &mut ti[..n]).unwrap();
            let d = [Interval::new(-1.0, 1.0); MAX_DOF];
            dynamics::phi_id(&dm, &q[..n], &qd[..n], &qdd[..n], &d[..n], &mut ti[..n]).unwrap();
            dynamics::phi_pb(&dm, &q[..n], &qd[..n], &qa[..n], &qdd[..n], &d[..n], &mut ti[..n]).unwrap();
            dynamics::phi_id_tight(&dm, &q[..n], &qd[..n], &qdd[..n], &d[..n], &mut ti[..n]).unwrap();
            dynamics::phi_pb_tight(&dm, &q[..n], &qd[..n], &qa[..n], &qdd[..n], &d[..n], &mut ti[..n]).unwrap();
            let mut r = [0.0; MAX_DOF];
            dynamics::rho(&ti[..n], &mut r[..n]);
            dynamics::nea_d1(&dm, &q[..n], &qd[..n], &qdd[..n], &q3[..n], &mut t[..n]);
            dynamics::nea_d2(&dm, &q[..n], &qd[..n], &qdd[..n], &q3[..n], &q4[..n], &mut t[..n]);
            dynamics::ejnea(&dm, &q[..n], &qd[..n], &qdd[..n], &q3[..n], &q4[..n], &mut t[..n]);
            std::hint::black_box((&t, &ti, &m, &r));
        });
        assert_eq!(count, 0, "{count} allocations");
    }
}

#[test]
fn kinematics_trajectories_and_clik_steps_do_not_allocate() {
    use modrob::control::clik::{Clik, ClikGains};
    use modrob::control::trajectory::{table_b1, JointTrajectory, Sin2};
    use modrob::control::trajectory::{TaskTrajectory, Whiteboard};
    use modrob::model::kinematics::{jacobian_and_dot, tool_frame, tool_pose};
    let model = examples::tab34();
    let q0 = [-0.6, -1.2, 1.2, 0.0, -1.2, -1.2];
    let task = Whiteboard::new(&tool_frame(&model, &q0), 1.0);
    let (b1, sin2) = (table_b1(), Sin2::default_for(6));
    let mut clik = Clik::new(&model, &q0, ClikGains::default());
    let count = allocations(|| {
        for k in 0..200 {
            let t = k as f64 * 1e-3;
            let r = task.sample(t);
            std::hint::black_box(clik.step(&model, &r, 1e-3));
            std::hint::black_box(b1.sample(t * 50.0));
            std::hint::black_box(sin2.sample(t * 20.0));
            std::hint::black_box(tool_pose(&model, &q0));
            std::hint::black_box(jacobian_and_dot(&model, &q0, &q0));
        }
    });
    assert_eq!(count, 0, "{count} allocations");
}

/// One control cycle of a CLIK run as `modrob bench` times it (`control_cycle_pb_clik`): CLIK step
/// (§2.5.2) then the passivity-based controller step (eq. 2.35) on the 6-axis Tab. 3.4 arm.
#[test]
fn clik_plus_passivity_based_control_cycle_does_not_allocate() {
    use modrob::control::clik::{Clik, ClikGains};
    use modrob::control::trajectory::{TaskTrajectory, Whiteboard};
    use modrob::control::{FrictionGuess, JointController, PassivityBased, PbGains};
    use modrob::model::kinematics::tool_frame;
    let model = examples::tab34();
    let n = model.dof();
    let q0 = [-0.6, -1.2, 1.2, 0.0, -1.2, -1.2];
    let task = Whiteboard::new(&tool_frame(&model, &q0), 1.0);
    let refs: Vec<_> = (0..200).map(|k| task.sample(k as f64 * 1e-3)).collect();
    let mut clik = Clik::new(&model, &q0, ClikGains::default());
    let mut pb = PassivityBased::new(&model, PbGains::default_for(n), FrictionGuess::Nominal);
    let count = allocations(|| {
        let mut r = modrob::control::trajectory::Sample { derivs: [[0.0; MAX_DOF]; 5] };
        let mut tau = [0.0; MAX_DOF];
        for reference in &refs {
            std::hint::black_box(clik.step(&model, reference, 1e-3));
            r.derivs[0] = clik.q;
            r.derivs[1] = clik.qd;
            r.derivs[2] = clik.qdd;
            let q = clik.q;
            std::hint::black_box(pb.step(&q[..n], &clik.qd[..n], &r, 1e-3, &mut tau));
        }
        std::hint::black_box(&tau);
    });
    assert_eq!(count, 0, "{count} allocations");
}

/// The robust controllers of ch. 3 (IA-ID, IA-PB, CR, r-α): a step and a reset allocate nothing
/// (their construction, and the sampled bounds of CR and r-α, may).
#[test]
fn robust_controller_steps_do_not_allocate() {
    use modrob::control::trajectory::Sample;
    use modrob::control::uncertainty::{CrBounds, RaBounds};
    use modrob::control::{
        ClassicalRobust, CrGains, IaId, IaIdGains, IaPb, IaPbGains, JointController, RAlphaGains, RAlphaTracker,
    };
    for model in [examples::planar2(), examples::tab34()] {
        let n = model.dof();
        let mut ctrls: Vec<Box<dyn JointController>> = vec![
            Box::new(IaId::new(&model, IaIdGains::default()).unwrap()),
            Box::new(IaPb::new(&model, IaPbGains::default()).unwrap()),
            Box::new(ClassicalRobust::new(&model, CrGains::default(), CrBounds::THESIS_PLANAR2)),
            Box::new(RAlphaTracker::new(&model, RAlphaGains::default(), RaBounds::THESIS_PLANAR2)),
        ];
        let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        for (i, x) in s.derivs[0].iter_mut().take(n).enumerate() {
            *x = 0.1 * i as f64;
        }
        for c in ctrls.iter_mut() {
            let count = allocations(|| {
                let mut t = [0.0; MAX_DOF];
                for k in 0..200 {
                    let q = [0.01 * k as f64; MAX_DOF];
                    let qd = [0.02; MAX_DOF];
                    if k == 100 {
                        // The run loop resets the controller when tracking starts from an initial
                        // error (`--initial-error`): on the cyclic path too.
                        c.reset();
                    }
                    std::hint::black_box(c.step(&q[..n], &qd[..n], &s, 1e-3, &mut t[..n]));
                }
                std::hint::black_box(&t);
            });
            assert_eq!(count, 0, "{count} allocations in 200 steps");
        }
    }
}

/// The elastic-joint laws of ch. 4, on a fully elastic and on a mixed rigid/elastic arm (virtual
/// motors), with model-based and with Kalman-filtered q̈, q⁽³⁾: a step allocates nothing.
#[test]
fn elastic_controller_steps_do_not_allocate() {
    use modrob::control::elastic::kkf::KkfDesign;
    use modrob::control::elastic::{Derivatives, ElasticController, ElasticGains, ElasticLaw};
    use modrob::control::trajectory::Sample;
    use modrob::control::{JointController, Measurement};
    let mut mixed = examples::tab34();
    for l in mixed.links.iter_mut().take(3) {
        l.elastic = Some(protocol::Elasticity { stiffness: 6000.0, link_damping: 0.5 });
    }
    let mut elastic = examples::planar2();
    for l in elastic.links.iter_mut() {
        l.elastic = Some(protocol::Elasticity { stiffness: 4650.0, link_damping: 0.0 });
        l.drive.rotor_inertia = l.drive.rotor_inertia.max(1e-5);
    }
    for model in [elastic, mixed] {
        let n = model.dof();
        let mut s = Sample { derivs: [[0.0; MAX_DOF]; 5] };
        for k in 0..5 {
            for (i, x) in s.derivs[k].iter_mut().take(n).enumerate() {
                *x = 0.1 * (i + k) as f64;
            }
        }
        for law in ElasticLaw::ALL {
            for d in [Derivatives::Model, Derivatives::Kkf(KkfDesign::thesis(20.0, true, 1e-3))] {
                let mut c = ElasticController::new(&model, law, ElasticGains::default(), d).unwrap();
                let count = allocations(|| {
                    let mut t = [0.0; MAX_DOF];
                    for k in 0..100 {
                        let q = [0.01 * k as f64; MAX_DOF];
                        let th = [0.01 * k as f64 + 1e-3; MAX_DOF];
                        let v = [0.02; MAX_DOF];
                        let m = Measurement { q: &q[..n], qd: &v[..n], theta: &th[..n], theta_d: &v[..n] };
                        std::hint::black_box(c.step_measured(&m, &s, 1e-3, &mut t[..n]));
                    }
                    std::hint::black_box(&t);
                });
                assert_eq!(count, 0, "{law:?} {d:?}: {count} allocations in 100 steps");
            }
        }
    }
}
