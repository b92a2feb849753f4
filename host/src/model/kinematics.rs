//! Forward kinematics of the D-H chain (eq. 2.3), end-effector pose, geometric Jacobian and its
//! time derivative (thesis App. A.3, Alg. 5). No allocation: fixed-capacity outputs sized by
//! [`MAX_DOF`].
//!
//! All quantities are in the world frame (the frame in which `Model::base` is given). Jacobian
//! rows 0–2 map q̇ to the linear velocity of the tool-frame origin (m/s), rows 3–5 to the angular
//! velocity (rad/s); column k belongs to joint k+1.

use crate::model::{Model, MAX_DOF};
use nalgebra::{Isometry3, SMatrix, UnitQuaternion, Vector3};
use protocol::JointType;

/// Geometric Jacobian (or its derivative) with room for [`MAX_DOF`] columns; columns ≥ N are 0.
pub type Jacobian = SMatrix<f64, 6, MAX_DOF>;

/// World poses of DH frames 0..=N.
#[derive(Clone, Copy, Debug)]
pub struct Frames {
    /// `frames[k]` = DH frame k in the world frame, k = 0..=N.
    pub frames: [Isometry3<f64>; MAX_DOF + 1],
    /// N.
    pub dof: usize,
}

/// End-effector pose: position of the tool-frame origin (m) and its orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position: Vector3<f64>,
    pub orientation: UnitQuaternion<f64>,
}

/// World poses of all DH frames at joint positions `q` (length ≥ N): `T_k = base · Π A_i^{i−1}(q_i)`.
pub fn dh_frames(model: &Model, q: &[f64]) -> Frames {
    let n = model.dof();
    let mut frames = [Isometry3::identity(); MAX_DOF + 1];
    frames[0] = model.base;
    for k in 0..n {
        frames[k + 1] = frames[k] * model.joints[k].transform(q[k]);
    }
    Frames { frames, dof: n }
}

impl Frames {
    /// Tool frame in the world frame.
    pub fn tool(&self, model: &Model) -> Isometry3<f64> {
        self.frames[self.dof] * model.tool
    }
}

/// Tool frame in the world frame at `q`.
pub fn tool_frame(model: &Model, q: &[f64]) -> Isometry3<f64> {
    dh_frames(model, q).tool(model)
}

/// End-effector position and unit quaternion at `q`.
pub fn tool_pose(model: &Model, q: &[f64]) -> Pose {
    let t = tool_frame(model, q);
    Pose { position: t.translation.vector, orientation: t.rotation }
}

/// Geometric Jacobian of the tool-frame origin at `q`: column k is `[z_{k} × (p_e − o_{k}); z_{k}]`
/// for a revolute joint k+1 and `[z_{k}; 0]` for a prismatic one (z_k, o_k of DH frame k).
pub fn jacobian(model: &Model, q: &[f64]) -> Jacobian {
    let f = dh_frames(model, q);
    let pe = f.tool(model).translation.vector;
    let mut j = Jacobian::zeros();
    for k in 0..model.dof() {
        let z = f.frames[k].rotation * Vector3::z();
        let o = f.frames[k].translation.vector;
        let col = match model.joints[k].joint_type {
            JointType::Revolute => {
                let v = z.cross(&(pe - o));
                [v.x, v.y, v.z, z.x, z.y, z.z]
            }
            JointType::Prismatic => [z.x, z.y, z.z, 0.0, 0.0, 0.0],
        };
        for (r, v) in col.iter().enumerate() {
            j[(r, k)] = *v;
        }
    }
    j
}

/// Geometric Jacobian and its time derivative at `(q, q̇)` (Alg. 5). With ω_k and ȯ_k the angular
/// velocity and origin velocity of DH frame k, `ż_k = ω_k × z_k`, and
/// revolute: `J̇_v = ż_k × (p_e − o_k) + z_k × (ṗ_e − ȯ_k)`, `J̇_ω = ż_k`;
/// prismatic: `J̇_v = ż_k`, `J̇_ω = 0`.
pub fn jacobian_and_dot(model: &Model, q: &[f64], qd: &[f64]) -> (Jacobian, Jacobian) {
    let (j, jd, _) = jacobian_dot_and_tool(model, q, qd);
    (j, jd)
}

/// [`jacobian_and_dot`] together with the tool frame at `q` ([`tool_frame`]), from one forward
/// kinematics pass (a second-order CLIK step needs all three).
pub fn jacobian_dot_and_tool(model: &Model, q: &[f64], qd: &[f64]) -> (Jacobian, Jacobian, Isometry3<f64>) {
    let n = model.dof();
    let f = dh_frames(model, q);
    let tool = f.tool(model);
    let pe = tool.translation.vector;
    // Velocities of the DH frames, base at rest.
    let mut omega = [Vector3::zeros(); MAX_DOF + 1];
    let mut odot = [Vector3::zeros(); MAX_DOF + 1];
    let mut z = [Vector3::zeros(); MAX_DOF + 1];
    let mut o = [Vector3::zeros(); MAX_DOF + 1];
    for k in 0..=n {
        z[k] = f.frames[k].rotation * Vector3::z();
        o[k] = f.frames[k].translation.vector;
    }
    for k in 0..n {
        let (w, lin) = match model.joints[k].joint_type {
            JointType::Revolute => (omega[k] + z[k] * qd[k], Vector3::zeros()),
            JointType::Prismatic => (omega[k], z[k] * qd[k]),
        };
        omega[k + 1] = w;
        odot[k + 1] = odot[k] + w.cross(&(o[k + 1] - o[k])) + lin;
    }
    let pe_dot = odot[n] + omega[n].cross(&(pe - o[n]));
    let mut j = Jacobian::zeros();
    let mut jd = Jacobian::zeros();
    for k in 0..n {
        let zd = omega[k].cross(&z[k]);
        let (col, dcol) = match model.joints[k].joint_type {
            JointType::Revolute => {
                let v = z[k].cross(&(pe - o[k]));
                let vd = zd.cross(&(pe - o[k])) + z[k].cross(&(pe_dot - odot[k]));
                ([v.x, v.y, v.z, z[k].x, z[k].y, z[k].z], [vd.x, vd.y, vd.z, zd.x, zd.y, zd.z])
            }
            JointType::Prismatic => ([z[k].x, z[k].y, z[k].z, 0.0, 0.0, 0.0], [zd.x, zd.y, zd.z, 0.0, 0.0, 0.0]),
        };
        for r in 0..6 {
            j[(r, k)] = col[r];
            jd[(r, k)] = dcol[r];
        }
    }
    (j, jd, tool)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{DhJoint, ExtDh, LinkDynamics};
    use proptest::prelude::*;

    fn random_model(rows: &[(bool, f64, f64, f64, f64)]) -> Model {
        let joints: Vec<DhJoint> = rows
            .iter()
            .map(|&(prismatic, a, alpha, d, theta)| DhJoint {
                joint_type: if prismatic { JointType::Prismatic } else { JointType::Revolute },
                a,
                alpha,
                d,
                theta,
            })
            .collect();
        let n = joints.len();
        let link = LinkDynamics {
            mass: 1.0,
            com: Vector3::zeros(),
            inertia: nalgebra::Matrix3::identity(),
            drive: Default::default(),
            elastic: None,
            limits: Default::default(),
        };
        Model {
            joints,
            ext_dh: vec![ExtDh { a: 0.0, alpha: 0.0, gamma: 0.0, p: 0.0, n: 0.0 }; n],
            base: Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, 0.2, -0.1)),
            tool: Isometry3::new(Vector3::new(0.0, 0.05, 0.12), Vector3::new(-0.2, 0.1, 0.4)),
            links: vec![link; n],
            bounds: None,
        }
    }

    fn rows() -> impl Strategy<Value = Vec<(bool, f64, f64, f64, f64)>> {
        proptest::collection::vec(
            (proptest::bool::weighted(0.25), -0.5..0.5f64, -3.2..3.2f64, -0.5..0.5f64, -3.2..3.2f64),
            1..8,
        )
    }

    /// Twist of the tool from a finite difference of poses: linear velocity and angular velocity.
    fn fd_twist(model: &Model, q: &[f64], qd: &[f64], h: f64) -> [f64; 6] {
        let qp: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a + h * b).collect();
        let qm: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a - h * b).collect();
        let (tp, tm) = (tool_frame(model, &qp), tool_frame(model, &qm));
        let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
        [v.x, v.y, v.z, w.x, w.y, w.z]
    }

    proptest! {
        #[test]
        fn jacobian_maps_joint_velocity_to_finite_difference_twist(
            rows in rows(), seed in proptest::collection::vec(-1.5..1.5f64, 16), vel in proptest::collection::vec(-1.0..1.0f64, 16)
        ) {
            let m = random_model(&rows);
            let n = m.dof();
            let (q, qd) = (&seed[..n], &vel[..n]);
            let j = jacobian(&m, q);
            let fd = fd_twist(&m, q, qd, 1e-6);
            for r in 0..6 {
                let jv: f64 = (0..n).map(|k| j[(r, k)] * qd[k]).sum();
                prop_assert!((jv - fd[r]).abs() < 1e-6, "row {r}: J q̇ = {jv}, finite difference {}", fd[r]);
            }
        }

        #[test]
        fn jacobian_dot_equals_finite_difference_of_jacobian(
            rows in rows(), seed in proptest::collection::vec(-1.5..1.5f64, 16), vel in proptest::collection::vec(-1.0..1.0f64, 16)
        ) {
            let m = random_model(&rows);
            let n = m.dof();
            let (q, qd) = (&seed[..n], &vel[..n]);
            let h = 1e-6;
            let qp: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a + h * b).collect();
            let qm: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a - h * b).collect();
            let fd = (jacobian(&m, &qp) - jacobian(&m, &qm)) / (2.0 * h);
            let (j, jd) = jacobian_and_dot(&m, q, qd);
            prop_assert!((j - jacobian(&m, q)).amax() < 1e-12);
            prop_assert!((jd - fd).amax() < 1e-6, "max deviation {}", (jd - fd).amax());
        }
    }
}
