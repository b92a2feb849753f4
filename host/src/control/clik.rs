//! Second-order closed-loop inverse kinematics with unit-quaternion orientation error (thesis
//! §2.5.2, eqs. 2.40–2.42), and task-space reference trajectories (the `whiteboard` writing task).
//!
//! One step computes
//! `q̈_d = J†(q_d)(ν − J̇(q_d, q̇_d) q̇_d) − κ (I − J†J) q̇_d` (eq. 2.40; the thesis prints `J̇ q_d`,
//! a typo: the drift term of the second-order differential kinematics is `J̇ q̇`), with ν of eq. 2.41
//! and the orientation error `e_o = η_fk ε_r − η_r ε_fk − S(ε_r) ε_fk` (eq. 2.42), then integrates
//! q̈_d exactly over the step as a constant: `q_d += (q̇_d + q̈_d dt/2) dt`, `q̇_d += q̈_d dt`.
//!
//! `J†` is the damped least-squares inverse `Jᵀ(JJᵀ + λ²I)⁻¹` with the damping of Chiaverini: λ = 0
//! while the smallest singular value σ_min of J is above ε, `λ² = λ_max² (1 − (σ_min/ε)²)` below it.
//! The null-space term damps the self-motion of redundant assemblies. Nothing allocates.

use crate::control::trajectory::TaskReference;
use crate::model::kinematics::jacobian_dot_and_tool;
use crate::model::{Model, MAX_DOF};
use nalgebra::{Matrix6, SVector, UnitQuaternion, Vector3, Vector6};

/// Gains of eqs. 2.40–2.41 and the damped least-squares parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClikGains {
    /// K_p, 1/s².
    pub kp: f64,
    /// K_v, 1/s.
    pub kv: f64,
    /// K_o, 1/s².
    pub ko: f64,
    /// K_ω, 1/s.
    pub kw: f64,
    /// κ, null-space damping, 1/s.
    pub kappa: f64,
    /// ε: singular-value threshold below which damping starts.
    pub sigma_threshold: f64,
    /// λ_max: damping at a singularity.
    pub lambda_max: f64,
}

impl Default for ClikGains {
    /// ω_n = 30 rad/s, critically damped, for a 1 kHz loop.
    fn default() -> Self {
        ClikGains { kp: 900.0, kv: 60.0, ko: 900.0, kw: 60.0, kappa: 10.0, sigma_threshold: 0.02, lambda_max: 0.05 }
    }
}

/// Orientation error feedback of eq. 2.42 between the reference `r` and the current `fk`.
pub fn orientation_error(r: &UnitQuaternion<f64>, fk: &UnitQuaternion<f64>) -> Vector3<f64> {
    // Same hemisphere: q and −q are the same rotation.
    let fk = if r.coords.dot(&fk.coords) < 0.0 { UnitQuaternion::new_unchecked(-fk.into_inner()) } else { *fk };
    let (eta_r, eps_r) = (r.w, r.imag());
    let (eta_f, eps_f) = (fk.w, fk.imag());
    eps_r * eta_f - eps_f * eta_r - eps_r.cross(&eps_f)
}

/// Errors of the inverse kinematic solution against its reference (position m, orientation rad).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ClikError {
    pub position: f64,
    pub orientation: f64,
}

/// State of the second-order CLIK: the joint reference it integrates.
#[derive(Clone, Copy, Debug)]
pub struct Clik {
    pub gains: ClikGains,
    /// q_d, rad or m.
    pub q: [f64; MAX_DOF],
    /// q̇_d.
    pub qd: [f64; MAX_DOF],
    /// q̈_d of the last step.
    pub qdd: [f64; MAX_DOF],
    dof: usize,
}

impl Clik {
    /// Starts at rest at joint positions `q0`.
    pub fn new(model: &Model, q0: &[f64], gains: ClikGains) -> Self {
        let mut q = [0.0; MAX_DOF];
        q[..model.dof()].copy_from_slice(&q0[..model.dof()]);
        Clik { gains, q, qd: [0.0; MAX_DOF], qdd: [0.0; MAX_DOF], dof: model.dof() }
    }

    /// One step of eqs. 2.40–2.42 and the integration over `dt` (s). Returns the error of the
    /// solution *before* the step (FK of the current q_d against `r`).
    pub fn step(&mut self, model: &Model, r: &TaskReference, dt: f64) -> ClikError {
        let n = self.dof;
        let g = self.gains;
        let (j, jd, tool) = jacobian_dot_and_tool(model, &self.q[..n], &self.qd[..n]);
        let qd = SVector::<f64, MAX_DOF>::from_column_slice(&self.qd);
        let v = j * qd; // [ṗ; ω] of the solution
        let ep = r.position - tool.translation.vector;
        let eo = orientation_error(&r.orientation, &tool.rotation);
        let lin = r.acceleration + (r.velocity - v.fixed_rows::<3>(0)) * g.kv + ep * g.kp;
        let ang = r.angular_acceleration + (r.angular_velocity - v.fixed_rows::<3>(3)) * g.kw + eo * g.ko;
        let nu = Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z);
        let rhs = nu - jd * qd;

        let jjt: Matrix6<f64> = j * j.transpose();
        let lambda2 = damping(&jjt, g.sigma_threshold, g.lambda_max);
        let mut a = jjt;
        for k in 0..6 {
            a[(k, k)] += lambda2;
        }
        let qdd = match a.cholesky() {
            Some(ch) => {
                let y = ch.solve(&rhs);
                // Null-space damping: (I − J†J) q̇ = q̇ − Jᵀ (JJᵀ+λ²I)⁻¹ J q̇.
                let null = qd - j.transpose() * ch.solve(&v);
                j.transpose() * y - null * g.kappa
            }
            // JJᵀ + λ²I is positive definite whenever λ > 0; only λ_max = 0 at a singularity gets here.
            None => -qd * g.kappa,
        };
        for k in 0..n {
            self.qdd[k] = qdd[k];
            self.q[k] += (self.qd[k] + 0.5 * qdd[k] * dt) * dt;
            self.qd[k] += qdd[k] * dt;
        }
        ClikError { position: ep.norm(), orientation: 2.0 * eo.norm().min(1.0).asin() }
    }
}

/// λ² from the smallest eigenvalue σ_min² of JJᵀ (Chiaverini's damped least squares).
fn damping(jjt: &Matrix6<f64>, eps: f64, lambda_max: f64) -> f64 {
    // σ_min > ε ⇔ JJᵀ − ε²I is positive definite: when its Cholesky factorization succeeds, λ = 0
    // without the eigenvalue iteration (the common, well-conditioned case).
    if (jjt - Matrix6::identity() * (eps * eps)).cholesky().is_some() {
        return 0.0;
    }
    let sigma2_min = jjt.symmetric_eigenvalues().min().max(0.0);
    let s = sigma2_min.sqrt();
    if s >= eps {
        0.0
    } else {
        lambda_max * lambda_max * (1.0 - (s / eps) * (s / eps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::trajectory::{TaskTrajectory, TaskViaPoints, Whiteboard};
    use crate::model::catalog::load_assembly;
    use crate::model::kinematics::tool_frame;
    use crate::model::synthesis::synthesize;

    #[test]
    fn orientation_error_is_zero_at_the_reference_and_points_along_the_rotation_axis() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        assert!(orientation_error(&r, &r).norm() < 1e-15);
        // A small rotation δ about axis a applied to fk gives e_o ≈ (δ/2)·a (eq. 2.42, first order).
        let axis = Vector3::new(1.0, 2.0, -0.5).normalize();
        let fk = UnitQuaternion::from_scaled_axis(axis * -1e-4) * r;
        let e = orientation_error(&r, &fk);
        assert!((e - axis * 0.5e-4).norm() < 1e-8, "{e:?}");
        // q and −q describe the same orientation.
        let neg = UnitQuaternion::new_unchecked(-fk.into_inner());
        assert!((orientation_error(&r, &neg) - e).norm() < 1e-15);
    }

    /// Runs the whiteboard task at 1 kHz from `q0` (a well-conditioned start: σ_min(J) ≈ 0.15) and
    /// returns the largest CLIK error after 0.5 s and the largest joint speed.
    fn run_whiteboard(name: &str, q0: &[f64]) -> (ClikError, f64) {
        let model = synthesize(&load_assembly(name, None).unwrap().modules).unwrap().model;
        let task = Whiteboard::new(&tool_frame(&model, q0), 1.0);
        let mut clik = Clik::new(&model, q0, ClikGains::default());
        let dt = 1e-3;
        let mut worst = ClikError::default();
        let mut qd_max: f64 = 0.0;
        let steps = (task.duration() / dt) as usize;
        for k in 0..=steps {
            let t = k as f64 * dt;
            let e = clik.step(&model, &task.sample(t), dt);
            if t > 0.5 {
                worst.position = worst.position.max(e.position);
                worst.orientation = worst.orientation.max(e.orientation);
            }
            qd_max = clik.qd[..model.dof()].iter().fold(qd_max, |m, v| m.max(v.abs()));
        }
        (worst, qd_max)
    }

    #[test]
    fn whiteboard_on_lwa4p_is_solved_within_1e5_m_and_1e4_rad() {
        let (e, qd_max) = run_whiteboard("lwa4p", &[-0.6, -1.2, 1.2, 0.0, -1.2, -1.2]);
        assert!(e.position <= 1e-5 && e.orientation <= 1e-4, "{e:?}");
        assert!(qd_max < 2.0, "joint speeds stay moderate: {qd_max}");
    }

    #[test]
    fn whiteboard_on_redundant_kit_assembly_is_solved_with_damped_self_motion() {
        let (e, qd_max) = run_whiteboard("kit/VI", &[-1.2, 0.6, 0.0, -1.2, 0.6, 1.2, -0.6]);
        assert!(e.position <= 1e-5 && e.orientation <= 1e-4, "{e:?}");
        assert!(qd_max < 2.0, "null-space damping keeps self-motion bounded: {qd_max}");
    }

    #[test]
    fn whiteboard_reference_derivatives_match_finite_differences() {
        let start = nalgebra::Isometry3::new(Vector3::new(0.4, 0.1, 0.5), Vector3::new(0.0, 1.2, 0.0));
        let w = Whiteboard::new(&start, 0.8);
        let h = 1e-6;
        for k in 0..200 {
            let t = 0.013 + k as f64 * w.duration() / 200.0;
            let (a, b, c) = (w.sample(t - h), w.sample(t), w.sample(t + h));
            assert!(((c.position - a.position) / (2.0 * h) - b.velocity).norm() < 1e-6);
            assert!(((c.velocity - a.velocity) / (2.0 * h) - b.acceleration).norm() < 1e-4);
        }
        assert!((w.sample(0.0).position - start.translation.vector).norm() < 1e-15);
        assert!((w.sample(w.duration()).position - start.translation.vector).norm() < 1e-15);
    }

    #[test]
    fn task_csv_via_points_are_continuous_and_errors_name_the_line() {
        let text = "t,x,y,z,qw,qx,qy,qz\n0,0.4,0,0.5,1,0,0,0\n# corner\n1.5,0.4,0.1,0.5,0.7071067811865476,0,0,0.7071067811865476\n3,0.4,0.1,0.6,1,0,0,0\n";
        let tr = TaskViaPoints::from_csv(text).unwrap();
        assert_eq!(tr.duration(), 3.0);
        // Knots are hit at rest; velocity = derivative of position (central differences).
        let r = tr.sample(1.5);
        assert!((r.position - Vector3::new(0.4, 0.1, 0.5)).norm() < 1e-12 && r.velocity.norm() < 1e-12);
        let h = 1e-5;
        for &t in &[0.3, 1.0, 2.2] {
            let (a, b, m) = (tr.sample(t - h), tr.sample(t + h), tr.sample(t));
            assert!(((b.position - a.position) / (2.0 * h) - m.velocity).norm() < 1e-6);
            // ω from the quaternion derivative: q̇ = ½ ω ⊗ q (world frame).
            let dq = (b.orientation.into_inner() - a.orientation.into_inner()) / (2.0 * h);
            let w = (dq * m.orientation.into_inner().conjugate()) * 2.0;
            assert!((Vector3::new(w.i, w.j, w.k) - m.angular_velocity).norm() < 1e-6, "t {t}");
        }
        for (bad, needle) in [
            ("t,x\n0,1\n", "line 2"),
            ("h\n0,0,0,0,1,0,0,0\n0,0,0,0,1,0,0,0\n", "line 3"),
            ("h\n0,0,0,0,2,0,0,0\n", "norm"),
            ("h\n0,0,zero,0,1,0,0,0\n", "column 3 (y)"),
            ("h\n0,0,0,0,1,0,0,0\n", "at least 2"),
        ] {
            let e = TaskViaPoints::from_csv(bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad:?}: {e}");
        }
    }
}
