//! (f) The exported URDF, read back with urdf-rs, has our kinematics and inertials: FK through the
//! URDF tree (origins, axes, joint types as urdf-rs parsed them) equals `kinematics::dh_frames`, and
//! every link's inertial placed in the world equals the model's arm-link in the world.

use modrob::model::kinematics::dh_frames;
use modrob::model::{DhJoint, ExtDh, LinkDynamics, Model};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use protocol::{Drive, Elasticity, JointLimits, JointType};
use std::collections::HashMap;

fn pose(o: &urdf_rs::Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
        UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
    )
}

/// World pose of every URDF link at joint values `q` (by joint name `q_k`), walking the tree.
fn urdf_fk(robot: &urdf_rs::Robot, q: &[f64]) -> HashMap<String, Isometry3<f64>> {
    let mut poses = HashMap::new();
    poses.insert("world".to_string(), Isometry3::identity());
    loop {
        let mut progressed = false;
        for j in &robot.joints {
            if poses.contains_key(&j.child.link) || !poses.contains_key(&j.parent.link) {
                continue;
            }
            let parent = poses[&j.parent.link];
            let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            let qv = j.name.strip_prefix("q_").and_then(|k| k.parse::<usize>().ok()).map(|k| q[k - 1]).unwrap_or(0.0);
            let motion = match j.joint_type {
                urdf_rs::JointType::Revolute => Isometry3::rotation(axis * qv),
                urdf_rs::JointType::Prismatic => Isometry3::translation(axis.x * qv, axis.y * qv, axis.z * qv),
                urdf_rs::JointType::Fixed => Isometry3::identity(),
                ref other => panic!("unexpected joint type {other:?}"),
            };
            poses.insert(j.child.link.clone(), parent * pose(&j.origin) * motion);
            progressed = true;
        }
        if !progressed {
            return poses;
        }
    }
}

/// One arm-link's mass (kg), centre of mass (m), principal moments (kg·m²) and the roll-pitch-yaw
/// of its principal axes (rad).
type MassRow = (f64, [f64; 3], [f64; 3], [f64; 3]);

fn model(rows: &[(bool, f64, f64, f64, f64)], masses: &[MassRow]) -> Model {
    let joints: Vec<DhJoint> = rows
        .iter()
        .map(|&(p, a, alpha, d, theta)| DhJoint {
            joint_type: if p { JointType::Prismatic } else { JointType::Revolute },
            a,
            alpha,
            d,
            theta,
        })
        .collect();
    let links = joints
        .iter()
        .enumerate()
        .map(|(k, _)| {
            let (mass, com, moments, rpy) = masses[k % masses.len()];
            let r = nalgebra::Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner();
            let inertia = r * Matrix3::from_diagonal(&Vector3::from(moments)) * r.transpose();
            LinkDynamics {
                mass,
                com: Vector3::from(com),
                inertia,
                drive: Drive {
                    gear_ratio: 100.0 + k as f64,
                    torque_constant: 0.1,
                    rotor_inertia: 2e-5,
                    viscous: 1.5,
                    coulomb: 0.7,
                },
                elastic: (k % 2 == 1).then_some(Elasticity { stiffness: 4650.0, link_damping: 0.1 }),
                limits: JointLimits {
                    position_min: -2.9,
                    position_max: 2.9,
                    velocity_max: 1.2,
                    torque_max: 200.0,
                    current_max: 12.0,
                },
            }
        })
        .collect();
    Model {
        ext_dh: vec![ExtDh { a: 0.0, alpha: 0.0, gamma: 0.0, p: 0.0, n: 0.0 }; rows.len()],
        joints,
        base: Isometry3::new(Vector3::new(0.1, 0.0, 0.3), Vector3::new(0.0, 0.4, 0.0)),
        tool: Isometry3::new(Vector3::new(0.0, 0.02, 0.1), Vector3::new(0.3, 0.0, -1.0)),
        links,
        bounds: None,
    }
}

proptest! {
    #[test]
    fn urdf_read_back_has_our_kinematics_and_inertials(
        rows in proptest::collection::vec((proptest::bool::weighted(0.3), -0.5..0.5f64, -3.2..3.2f64, -0.5..0.5f64, -3.2..3.2f64), 1..8),
        masses in proptest::collection::vec((0.1..5.0f64, proptest::array::uniform3(-0.2..0.2f64), proptest::array::uniform3(0.001..0.1f64), proptest::array::uniform3(-3.0..3.0f64)), 1..4),
        qs in proptest::collection::vec(-2.0..2.0f64, 8),
    ) {
        let m = model(&rows, &masses);
        let text = modrob::model::urdf::to_urdf(&m, "random");
        let robot = urdf_rs::read_from_string(&text).expect("urdf-rs reads our URDF");
        let q = &qs[..m.dof()];
        let poses = urdf_fk(&robot, q);
        let frames = dh_frames(&m, q);
        for k in 0..=m.dof() {
            let p = poses[&format!("dh_{k}")];
            prop_assert!((p.to_homogeneous() - frames.frames[k].to_homogeneous()).amax() < 1e-9, "dh_{k}");
        }
        prop_assert!((poses["tool"].to_homogeneous() - frames.tool(&m).to_homogeneous()).amax() < 1e-9);
        for (k, l) in m.links.iter().enumerate() {
            let link = robot.links.iter().find(|x| x.name == format!("dh_{}", k + 1)).unwrap();
            let inertial = &link.inertial;
            prop_assert!((inertial.mass.value - l.mass).abs() < 1e-12);
            let frame = poses[&link.name] * pose(&inertial.origin);
            let com_world = frame * Point3::origin();
            let want = frames.frames[k + 1] * Point3::from(l.com);
            prop_assert!((com_world - want).norm() < 1e-9);
            let i = &inertial.inertia;
            let iu = Matrix3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
            let r = frame.rotation.to_rotation_matrix().into_inner();
            let rk = frames.frames[k + 1].rotation.to_rotation_matrix().into_inner();
            prop_assert!((r * iu * r.transpose() - rk * l.inertia * rk.transpose()).amax() < 1e-9);
        }
        // Joint types, limits and friction survive; drive data sit in the documented comment.
        for (k, l) in m.links.iter().enumerate() {
            let j = robot.joints.iter().find(|x| x.name == format!("q_{}", k + 1)).unwrap();
            let want = if m.joints[k].joint_type == JointType::Prismatic { urdf_rs::JointType::Prismatic } else { urdf_rs::JointType::Revolute };
            prop_assert_eq!(&j.joint_type, &want);
            prop_assert_eq!(j.limit.lower, l.limits.position_min);
            prop_assert_eq!(j.limit.upper, l.limits.position_max);
            prop_assert_eq!(j.limit.effort, l.limits.torque_max);
            prop_assert_eq!(j.limit.velocity, l.limits.velocity_max);
            let dynamics = j.dynamics.as_ref().expect("dynamics element");
            prop_assert_eq!(dynamics.damping, l.drive.viscous);
            prop_assert_eq!(dynamics.friction, l.drive.coulomb);
            let comment = text
                .lines()
                .filter_map(|line| line.trim().strip_prefix("<!-- modrob: ").and_then(|c| c.strip_suffix(" -->")))
                .map(|c| serde_json::from_str::<serde_json::Value>(c).expect("modrob comment is JSON"))
                .find(|v| v["joint"] == k + 1)
                .expect("one modrob comment per joint");
            prop_assert_eq!(comment["gear_ratio"].as_f64(), Some(l.drive.gear_ratio));
            prop_assert_eq!(comment["torque_constant"].as_f64(), Some(l.drive.torque_constant));
            prop_assert_eq!(comment["rotor_inertia"].as_f64(), Some(l.drive.rotor_inertia));
            prop_assert_eq!(comment["stiffness"].as_f64(), l.elastic.map(|e| e.stiffness));
        }
    }
}
