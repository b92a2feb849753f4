//! Tests of catalogs and assemblies: parsing, located errors, validation, the built-ins.

use super::load::*;
use super::parse::*;
use super::*;
use crate::interval::Interval;
use crate::model::MAX_DOF;
use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};

// ---- an independent model of the module chain: module transforms multiplied in order --------

fn rz(t: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t))
}
fn rx(t: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t))
}
fn tz(d: f64) -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, d)
}
fn tx(d: f64) -> Isometry3<f64> {
    Isometry3::translation(d, 0.0, 0.0)
}
fn a_pl(k: &PartKinematics<f64>) -> Isometry3<f64> {
    rz(-k.delta) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n)
}
fn a_dl(k: &PartKinematics<f64>) -> Isometry3<f64> {
    tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta)
}
fn a_l(k: &LinkKinematics<f64>) -> Isometry3<f64> {
    rz(-k.delta_in) * tz(-k.p) * tx(k.a) * rx(k.alpha) * tz(k.n) * rz(k.delta_out)
}

/// A joint axis in world coordinates.
struct Axis {
    point: Point3<f64>,
    dir: Vector3<f64>,
    joint_type: JointType,
}

/// World joint axes and tool pose of an assembly at joint positions `q` (module data only).
fn chain(modules: &[ModuleInstance], q: &[f64]) -> (Vec<Axis>, Isometry3<f64>) {
    let mut t = Isometry3::identity();
    let mut axes = Vec::new();
    for m in modules {
        let last = m.data.units.len() - 1;
        for (u, unit) in m.data.units.iter().enumerate() {
            match unit {
                Unit::Joint { unit: j, .. } => {
                    t *= a_pl(&j.proximal);
                    axes.push(Axis { point: t * Point3::origin(), dir: t * Vector3::z(), joint_type: j.joint_type });
                    let qi = q[axes.len() - 1];
                    let motion = match j.joint_type {
                        JointType::Revolute => rz(qi),
                        JointType::Prismatic => tz(qi),
                    };
                    t = t * rz(j.delta_j) * motion * a_dl(&j.distal);
                }
                Unit::Link { unit: l, .. } => {
                    let k =
                        if u == last && m.connector > 0 { m.data.alt_outputs[m.connector - 1] } else { l.kinematics };
                    t *= a_l(&k);
                }
            }
        }
    }
    (axes, t)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Relation {
    Parallel,
    Intersecting,
    Overlapping,
    Skew,
}

fn relation(a: &Axis, b: &Axis) -> Relation {
    let cross = a.dir.cross(&b.dir);
    let d = b.point - a.point;
    if cross.norm() < 1e-9 {
        if (d - a.dir * d.dot(&a.dir)).norm() < 1e-9 {
            Relation::Overlapping
        } else {
            Relation::Parallel
        }
    } else if (d.dot(&cross) / cross.norm()).abs() < 1e-9 {
        Relation::Intersecting
    } else {
        Relation::Skew
    }
}

fn relations(name: &str) -> Vec<Relation> {
    let a = load_assembly(name, None).unwrap();
    let (axes, _) = chain(&a.modules, &[0.0; MAX_DOF]);
    axes.windows(2).map(|w| relation(&w[0], &w[1])).collect()
}

/// Thesis Tab. 3.4, rows α, a, d, θ − q.
/// Tab. 3.4 drives, per joint: β_v, β_c, I_m, σ_r, σ_m.
const TAB_3_4_DRIVES: [(f64, f64, f64, f64, f64); 6] = [
    (15.68, 7.14, 5.23e-5, 160.0, 0.0429),
    (13.91, 5.1, 5.23e-5, 160.0, 0.0429),
    (17.89, 6.84, 5.23e-5, 160.0, 0.0429),
    (13.63, 6.91, 5.23e-5, 160.0, 0.0429),
    (4.45, 2.12, 1.7e-5, 100.0, 0.1),
    (4.67, 2.33, 1.7e-5, 100.0, 0.1),
];

fn tab_3_4_dh() -> Vec<crate::model::DhJoint> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let rows = [
        (-FRAC_PI_2, 0.0, 0.1013, 0.0),
        (PI, 0.35, 0.1013, -FRAC_PI_2),
        (-FRAC_PI_2, 0.0, 0.1013, -FRAC_PI_2),
        (FRAC_PI_2, 0.0, 0.3012, 0.0),
        (-FRAC_PI_2, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.155, 0.0),
    ];
    rows.iter()
        .map(|&(alpha, a, d, theta)| crate::model::DhJoint { joint_type: JointType::Revolute, a, alpha, d, theta })
        .collect()
}

/// Tab. 3.4 link dynamics: mass, COM, (I_xx, I_xy, I_xz, I_yy, I_yz, I_zz) in 1e-3 kg m².
const TAB_3_4_LINKS: [(f64, [f64; 3], [f64; 6]); 6] = [
    (3.9, [0.0, 0.018, 0.019], [15.3, 0.0, 0.0, 11.6, -5.8, 9.7]),
    (1.62, [-0.175, 0.0, -0.013], [16.8, 0.0, 0.0, 24.4, 0.0, 24.7]),
    (3.9, [0.0, 0.018, 0.019], [15.3, 0.0, 0.0, 11.6, -5.8, 9.7]),
    (1.0, [0.0, -0.129, -0.048], [6.6, 0.0, 0.0, 1.6, 1.8, 5.9]),
    (1.8, [0.0, 0.012, 0.012], [5.4, 0.0, 0.0, 4.1, -1.4, 2.9]),
    (1.5, [0.0, 0.0, -0.042], [1.9, 0.0, 0.0, 1.8, 0.0, 0.63]),
];

/// Tab. 3.4 inertia of link k about its COM as a tensor (off-diagonals = −products).
fn tab_3_4_inertia(k: usize) -> Matrix3<f64> {
    let [xx, pxy, pxz, yy, pyz, zz] = TAB_3_4_LINKS[k].2.map(|v| v * 1e-3);
    Matrix3::new(xx, -pxy, -pxz, -pxy, yy, -pyz, -pxz, -pyz, zz)
}

fn matrix(i: &Inertia<f64>) -> Matrix3<f64> {
    Matrix3::from_row_slice(&i.matrix().concat())
}

fn bodies(data: &ModuleData<f64>) -> Vec<(RigidBody<f64>, Option<RigidBodyBounds<f64>>)> {
    let mut out = Vec::new();
    for u in &data.units {
        match u {
            Unit::Joint { unit, bounds, .. } => {
                let b = unit.bounds_or_exact(bounds);
                out.push((unit.proximal_body, bounds.map(|_| b.proximal_body)));
                out.push((unit.distal_body, bounds.map(|_| b.distal_body)));
            }
            Unit::Link { unit, bounds } => out.push((unit.body, *bounds)),
        }
    }
    out
}

fn pseudo_random(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

// ---- built-ins ---------------------------------------------------------------------------

#[test]
fn builtin_catalogs_parse_and_validate_clean() {
    let catalogs = builtin_catalogs();
    let names: Vec<_> = catalogs.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["lwa4p", "planar2", "planar2-elastic", "planar6-elastic", "tum2r", "kit", "mixed7"]);
    for (c, (file, text)) in catalogs.iter().zip(BUILTIN_FILES) {
        assert_eq!(c.name, file);
        assert!(validate_catalog(c).is_empty(), "{}: {:?}", c.name, validate_catalog(c));
        // Parsing again gives the same catalog (the loader is deterministic).
        assert_eq!(&parse_catalog(text, &c.origin).unwrap(), c);
    }
}

#[test]
fn builtin_bodies_are_physical_and_inside_their_bounds() {
    for c in builtin_catalogs() {
        for m in &c.modules {
            for (k, (body, bounds)) in bodies(&m.data).iter().enumerate() {
                let at = format!("{} body {k}", m.name());
                assert!(body.mass >= 0.0, "{at}");
                let c_ = Vector3::from(body.com);
                let ic =
                    matrix(&body.inertia) - body.mass * (c_.norm_squared() * Matrix3::identity() - c_ * c_.transpose());
                let e = ic.symmetric_eigen().eigenvalues;
                let tol = 1e-12;
                assert!(e.iter().all(|&v| v >= -tol), "{at}: principal moments {e:?}");
                assert!(
                    e[0] + e[1] >= e[2] - tol && e[1] + e[2] >= e[0] - tol && e[0] + e[2] >= e[1] - tol,
                    "{at}: {e:?}"
                );
                if let Some(b) = bounds {
                    let inside = |b: &Bound<f64>, v: f64| b.lo <= v && v <= b.hi;
                    assert!(inside(&b.mass, body.mass), "{at} mass");
                    for i in 0..3 {
                        assert!(inside(&b.com[i], body.com[i]), "{at} com {i}");
                    }
                    // Inertia bounds are about the COM (record version 3): the nominal about the
                    // origin moved back to its COM, within the rounding of that round trip.
                    let (bi, ic) = (&b.inertia, body.inertia_about_com());
                    let slack = 1e-15 * (1.0 + body.mass * c_.norm_squared());
                    let pairs = [
                        (bi.xx, ic.xx),
                        (bi.yy, ic.yy),
                        (bi.zz, ic.zz),
                        (bi.xy, ic.xy),
                        (bi.xz, ic.xz),
                        (bi.yz, ic.yz),
                    ];
                    for (k, (b, v)) in pairs.iter().enumerate() {
                        assert!(b.lo - slack <= *v && *v <= b.hi + slack, "{at} inertia entry {k}: {v} not in {b:?}");
                    }
                }
            }
        }
    }
}

#[test]
fn every_builtin_assembly_resolves_with_its_dof() {
    let dof: Vec<(String, usize)> = builtin_assemblies().into_iter().map(|a| (a.name, a.dof)).collect();
    let expected = [
        ("lwa4p", 6),
        ("planar2", 2),
        ("planar2-elastic", 2),
        ("planar6-elastic", 6),
        ("tum2r/A", 2),
        ("tum2r/B", 2),
        ("tum2r/C", 2),
        ("tum2r/D", 2),
        ("kit/I", 2),
        ("kit/II", 3),
        ("kit/III", 4),
        ("kit/IV", 5),
        ("kit/V", 6),
        ("kit/VI", 7),
        ("kit/III-6", 6),
        ("kit/IV-6", 6),
        ("mixed7", 7),
    ];
    assert_eq!(dof, expected.map(|(n, d)| (n.to_string(), d)));
    for info in builtin_assemblies() {
        let a = load_assembly(&info.name, None).unwrap();
        assert_eq!(a.name, info.name);
        assert_eq!(a.catalog, info.catalog);
        assert_eq!(a.modules.iter().map(|m| m.data.joint_count()).sum::<usize>(), info.dof);
        let serials: std::collections::HashSet<_> = a.modules.iter().map(|m| m.data.identity.serial).collect();
        assert_eq!(serials.len(), a.modules.len(), "{}: serials are set from the assembly", info.name);
    }
    assert!(matches!(load_assembly("kit/VII", None), Err(CatalogError::UnknownAssembly { .. })));
}

#[test]
fn module_data_round_trip_through_the_f32_record_within_f32_precision() {
    let mut buf = [0u8; protocol::MAX_RECORD_LEN];
    for c in builtin_catalogs() {
        for m in &c.modules {
            let len = protocol::encode(&m.data.to_f32(), &mut buf).unwrap();
            let back = protocol::decode(&buf[..len]).unwrap().to_f64();
            assert_eq!(back.identity, m.data.identity);
            // Every number of both, in the same order, through the data types' own `map`.
            let collect = |d: &ModuleData<f64>| {
                let v = std::cell::RefCell::new(Vec::new());
                let _ = d.map(&|x: f64| v.borrow_mut().push(x));
                v.into_inner()
            };
            let (a, b) = (collect(&m.data), collect(&back));
            assert_eq!(a.len(), b.len());
            let close = |a: f64, b: f64| (a - b).abs() <= f32::EPSILON as f64 * a.abs();
            let errs: Vec<_> = a.into_iter().zip(b).filter(|&(a, b)| !close(a, b)).collect();
            assert!(errs.is_empty(), "{}: {errs:?}", m.name());
        }
    }
}

#[test]
fn lwa4p_module_chain_equals_the_tab_3_4_dh_kinematics() {
    let a = load_assembly("lwa4p", None).unwrap();
    let dh = tab_3_4_dh();
    let mut seed = 7;
    for _ in 0..50 {
        let q: Vec<f64> = (0..6).map(|_| (pseudo_random(&mut seed) - 0.5) * 6.0).collect();
        let (_, tool) = chain(&a.modules, &q);
        let fk = dh.iter().zip(&q).fold(Isometry3::identity(), |t, (j, &qi)| t * j.transform(qi));
        assert!((tool.to_homogeneous() - fk.to_homogeneous()).abs().max() < 1e-12, "q = {q:?}");
    }
}

#[test]
fn lwa4p_link_bodies_equal_tab_3_4_about_the_com() {
    let a = load_assembly("lwa4p", None).unwrap();
    // Link k's body: joint k's distal body (k = 1..5), the end effector's body (k = 6).
    let mut links = Vec::new();
    for m in &a.modules {
        for (b, _) in bodies(&m.data) {
            if b.mass > 0.0 {
                links.push(b);
            }
        }
    }
    assert_eq!(links.len(), 6);
    for (k, b) in links.iter().enumerate() {
        let (mass, com, _) = TAB_3_4_LINKS[k];
        assert_eq!(b.mass, mass);
        assert_eq!(b.com, com);
        let c = Vector3::from(com);
        let ic = matrix(&b.inertia) - mass * (c.norm_squared() * Matrix3::identity() - c * c.transpose());
        assert!((ic - tab_3_4_inertia(k)).abs().max() < 1e-15, "link {}", k + 1);
    }
    // Drive data of Tab. 3.4.
    let drives: Vec<Drive<f64>> = a
        .modules
        .iter()
        .flat_map(|m| m.data.units.iter())
        .filter_map(|u| match u {
            Unit::Joint { unit, .. } => Some(unit.drive),
            _ => None,
        })
        .collect();
    let tab = TAB_3_4_DRIVES;
    for (d, t) in drives.iter().zip(tab) {
        assert_eq!((d.viscous, d.coulomb, d.rotor_inertia, d.gear_ratio, d.torque_constant), t);
    }
}

#[test]
fn lwa4p_end_effector_bounds_are_the_tab_3_4_ranges_about_the_com() {
    // `about = "com"` bounds go into the module data as written (record version 3).
    let c = builtin_catalog("lwa4p").unwrap();
    let Unit::Link { bounds: Some(b), .. } = c.module("lwa4p-gripper").unwrap().data.units[0] else { panic!() };
    let pair = |b: Bound<f64>| (b.lo, b.hi);
    assert_eq!(pair(b.mass), (1.5, 3.0));
    assert_eq!(b.com.map(pair), [(0.0, 0.0), (0.0, 0.0), (-0.042, 0.042)]);
    let i = &b.inertia;
    assert_eq!([i.xx, i.yy, i.zz].map(pair), [(1.9e-3, 3.8e-3), (1.8e-3, 3.6e-3), (0.63e-3, 1.26e-3)]);
    assert_eq!([i.xy, i.xz, i.yz].map(pair), [(0.0, 0.0); 3]);
}

/// A catalog body with `about = "origin"` bounds: the loader stores the about-COM bounds that
/// enclose every `I_o − m(|c|²1 − ccᵀ)` over the written ranges.
#[test]
fn about_origin_bounds_are_converted_to_enclosing_about_com_bounds() {
    let bounds = "bounds = { mass = [1, 2], com = [[0, 0], [0, 0.1], [0, 0]], \
                  inertia = [[[0.05, 0.06], [0, 0], [0, 0]], [[0, 0], [0.04, 0.05], [0, 0]], [[0, 0], [0, 0], [0.03, 0.04]]] }";
    let body = "body = { mass = 1.5, com = [0, 0.05, 0], inertia = [[0.055, 0, 0], [0, 0.045, 0], [0, 0, 0.035]] }";
    let text = with(
        GOOD,
        "kind = \"link\"\nkinematics = { p = -0.1 }",
        &format!("kind = \"link\"\nkinematics = {{ p = -0.1 }}\n{body}\n{bounds}"),
    );
    let c = parse_catalog(&text, "t.toml").unwrap();
    let Unit::Link { bounds: Some(b), .. } = c.modules[2].data.units[0] else { panic!() };
    // c_x = c_z = 0: I_c,xx = I_o,xx − m c_y² ∈ [0.05 − 2 · 0.01, 0.06], yy unchanged, zz like xx.
    let (i, eps) = (&b.inertia, 1e-16);
    assert!(i.xx.lo <= 0.03 && 0.03 - i.xx.lo < eps && i.xx.hi == 0.06, "{:?}", i.xx);
    assert_eq!((i.yy.lo, i.yy.hi), (0.04, 0.05));
    assert!(i.zz.lo <= 0.01 && 0.01 - i.zz.lo < eps && i.zz.hi == 0.04, "{:?}", i.zz);
    assert_eq!([i.xy, i.xz, i.yz].map(|b| (b.lo, b.hi)), [(0.0, 0.0); 3]);
    // Written about the COM instead, the same numbers are stored as they are.
    let text = text.replace("[0, 0], [0, 0], [0.03, 0.04]]] }", "[0, 0], [0, 0], [0.03, 0.04]]], about = \"com\" }");
    let c = parse_catalog(&text, "t.toml").unwrap();
    let Unit::Link { bounds: Some(b), .. } = c.modules[2].data.units[0] else { panic!() };
    assert_eq!((b.inertia.xx.lo, b.inertia.xx.hi, b.inertia.zz.lo), (0.05, 0.06, 0.03));
}

#[test]
fn kit_assemblies_cover_every_axis_relation_and_a_prismatic_joint() {
    use Relation::*;
    let expect = [
        ("kit/I", vec![Intersecting]),
        ("kit/II", vec![Parallel, Parallel]),
        ("kit/III", vec![Overlapping, Intersecting, Intersecting]),
        ("kit/IV", vec![Skew, Parallel, Intersecting, Intersecting]),
        ("kit/V", vec![Overlapping, Intersecting, Intersecting, Intersecting, Intersecting]),
        ("kit/VI", vec![Intersecting, Skew, Skew, Skew, Intersecting, Intersecting]),
    ];
    for (name, rel) in &expect {
        assert_eq!(&relations(name), rel, "{name}");
    }
    let prismatic = ["kit/II", "kit/V"].iter().all(|n| {
        let a = load_assembly(n, None).unwrap();
        chain(&a.modules, &[0.0; MAX_DOF]).0.iter().any(|x| x.joint_type == JointType::Prismatic)
    });
    assert!(prismatic);
    // tum2r: connector A and C give parallel axes, B and D perpendicular (skew: offset H5).
    assert_eq!(relations("tum2r/A"), [Parallel]);
    assert_eq!(relations("tum2r/C"), [Parallel]);
    assert_eq!(relations("tum2r/B"), [Skew]);
    assert_eq!(relations("tum2r/D"), [Skew]);
}

#[test]
fn planar_arms_move_in_the_vertical_plane() {
    for name in ["planar2", "planar2-elastic", "planar6-elastic", "tum2r/A"] {
        let a = load_assembly(name, None).unwrap();
        let (axes, _) = chain(&a.modules, &[0.3; MAX_DOF]);
        for x in &axes {
            assert!(x.dir.z.abs() < 1e-12, "{name}: joint axis {:?} is not horizontal", x.dir);
        }
    }
    let a = load_assembly("planar2", None).unwrap();
    let (_, tool) = chain(&a.modules, &[0.0, 0.0]);
    assert!((tool.translation.vector - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
    // Positive q1 lifts the arm (eq. 3.43: g1 ∝ cos q1 with the arm horizontal at q = 0).
    let (_, tool) = chain(&a.modules, &[0.1, 0.0]);
    assert!(tool.translation.vector.z > 0.0);
}

#[test]
fn elastic_arms_have_the_section_4_7_1_parameters() {
    for name in ["planar2-elastic", "planar6-elastic"] {
        let c = builtin_catalog(name).unwrap();
        let Unit::Joint { unit, elastic: Some(e), .. } = c.modules[1].data.units[0] else { panic!() };
        assert_eq!(e.stiffness, 4650.0);
        assert!((unit.drive.gear_ratio.powi(2) * unit.drive.rotor_inertia - 0.5).abs() < 1e-12);
        let Unit::Link { unit: l, .. } = c.modules[2].data.units[0] else { panic!() };
        assert_eq!((l.kinematics.a, l.body.mass), (0.5, 2.5));
        // About the joint axis: m l²/3 + m r²/4 for a solid cylinder.
        assert!((l.body.inertia.zz - (2.5 * 0.25 / 3.0 + 2.5 * 0.025f64.powi(2) / 4.0)).abs() < 1e-15);
    }
}

// ---- through the synthesis --------------------------------------------------------------

fn wrap(a: f64) -> f64 {
    let t = a.rem_euclid(2.0 * std::f64::consts::PI);
    if t > std::f64::consts::PI {
        t - 2.0 * std::f64::consts::PI
    } else {
        t
    }
}

#[test]
fn lwa4p_synthesizes_to_tab_3_4() {
    let a = load_assembly("lwa4p", None).unwrap();
    let m = crate::model::synthesis::synthesize(&a.modules).unwrap().model;
    let tol = 1e-12;
    assert!((m.base.to_homogeneous() - Matrix4::identity()).abs().max() < tol, "base = D-H frame 0 = world");
    assert!((m.tool.to_homogeneous() - Matrix4::identity()).abs().max() < tol, "tool = D-H frame 6");
    for (k, (got, want)) in m.joints.iter().zip(tab_3_4_dh()).enumerate() {
        let at = format!("row {}: {got:?} vs {want:?}", k + 1);
        assert_eq!(got.joint_type, JointType::Revolute, "{at}");
        assert!(wrap(got.alpha - want.alpha).abs() < tol, "α, {at}");
        assert!((got.a - want.a).abs() < tol, "a, {at}");
        assert!((got.d - want.d).abs() < tol, "d, {at}");
        assert!(wrap(got.theta - want.theta).abs() < tol, "θ − q, {at}");
    }
    assert_eq!(m.links.len(), 6);
    for (k, l) in m.links.iter().enumerate() {
        let (mass, com, _) = TAB_3_4_LINKS[k];
        assert!((l.mass - mass).abs() < tol, "m_{}", k + 1);
        assert!((l.com - Vector3::from(com)).abs().max() < tol, "c_{}: {:?}", k + 1, l.com);
        assert!((l.inertia - tab_3_4_inertia(k)).abs().max() < tol, "I_{}: {}", k + 1, l.inertia);
    }
    let d: Vec<_> = m
        .links
        .iter()
        .map(|l| (l.drive.viscous, l.drive.coulomb, l.drive.rotor_inertia, l.drive.gear_ratio, l.drive.torque_constant))
        .collect();
    let tab = TAB_3_4_DRIVES;
    assert_eq!(d, tab, "β_v, β_c, I_m, σ_r, σ_m of Tab. 3.4");
    // [Δ]: only the end effector (link 6) is uncertain. It is link 6's only massive part, so its
    // interval link parameters are the Tab. 3.4 ranges themselves (up to outward rounding).
    let b = m.bounds.expect("the gripper carries bounds");
    for l in &b[..5] {
        assert!(l.mass.width() < 1e-12);
        assert!(l.inertia.iter().flatten().all(|i| i.width() < 1e-15), "{:?}", l.inertia);
    }
    let b6 = &b[5];
    let is = |got: Interval, lo: f64, hi: f64, what: &str| {
        let tol = 1e-12 * lo.abs().max(hi.abs()).max(1e-3);
        assert!(got.encloses(&Interval::new(lo, hi)), "{what} = {got:?} does not enclose [{lo}, {hi}]");
        assert!(lo - got.lo <= tol && got.hi - hi <= tol, "{what} = {got:?}, Tab. 3.4: [{lo}, {hi}]");
    };
    is(b6.mass, 1.5, 3.0, "m6");
    is(b6.com[0], 0.0, 0.0, "c_x6");
    is(b6.com[1], 0.0, 0.0, "c_y6");
    is(b6.com[2], -0.042, 0.042, "c_z6");
    is(b6.inertia[0][0], 1.9e-3, 3.8e-3, "I_xx6");
    is(b6.inertia[1][1], 1.8e-3, 3.6e-3, "I_yy6");
    is(b6.inertia[2][2], 0.63e-3, 1.26e-3, "I_zz6");
    for (r, c) in [(0, 1), (0, 2), (1, 2), (1, 0), (2, 0), (2, 1)] {
        is(b6.inertia[r][c], 0.0, 0.0, "off-diagonal of I6");
    }
}

#[test]
fn planar2_synthesizes_to_the_tab_3_2_arm_with_its_uncertainty() {
    let a = load_assembly("planar2", None).unwrap();
    let m = crate::model::synthesis::synthesize(&a.modules).unwrap().model;
    let tol = 1e-12;
    for j in &m.joints {
        assert!((j.a - 1.0).abs() < tol && j.alpha.abs() < tol && j.d.abs() < tol && j.theta.abs() < tol, "{j:?}");
    }
    // The joint axes are horizontal in the world: gravity acts in the plane of motion.
    assert!((m.base * Vector3::z()).z.abs() < tol);
    for (l, mass) in m.links.iter().zip([10.0, 5.0]) {
        // D-H frame i sits at the end of link i: the COM is 0.5 m behind it.
        assert!((l.mass - mass).abs() < tol);
        assert!((l.com - Vector3::new(-0.5, 0.0, 0.0)).norm() < tol, "{:?}", l.com);
        assert!((l.inertia[(2, 2)] - 10.0 / 12.0).abs() < tol, "{}", l.inertia);
        assert_eq!((l.drive.viscous, l.drive.coulomb, l.drive.rotor_inertia), (0.0, 0.0, 0.0));
    }
    let b = m.bounds.expect("link 2 carries bounds");
    assert!(b[0].mass.width() < tol && b[0].inertia[2][2].width() < tol, "link 1 is exact");
    // Link 2 has one massive part (the link module): Tab. 3.2's ranges moved into D-H frame 2,
    // the same as the hand-written reference model's bounds — m₂ ∈ [5, 10] kg, lc₂ ∈ [0.5, 0.525]
    // m from joint 2, i.e. c_x ∈ [0.5 − 1, 0.525 − 1] m from D-H frame 2 at the link tip,
    // I₂,zz ∈ [10/12, 25/12] kg m².
    let b2 = &b[1];
    let reference = crate::dynamics::examples::planar2().bounds.unwrap();
    let r2 = &reference[1];
    let same = |got: Interval, want: Interval, what: &str| {
        let t = 1e-12 * want.mag();
        assert!(got.encloses(&want) && want.lo - got.lo <= t && got.hi - want.hi <= t, "{what}: {got:?} vs {want:?}");
    };
    same(b2.mass, r2.mass, "m2");
    same(b2.com[0], r2.com[0], "c_x2");
    same(b2.inertia[2][2], r2.inertia[2][2], "I_zz2");
    assert_eq!((r2.com[0].lo, r2.com[0].hi), (0.5 - 1.0, 0.525 - 1.0));
    assert_eq!((r2.inertia[2][2].lo, r2.inertia[2][2].hi), (10.0 / 12.0, 25.0 / 12.0));
    // The other entries: c_y = c_z = 0, I_xx = 0.01 exact, I_yy ∈ [10/12, 25/12] (catalog), no
    // products of inertia.
    for k in [1, 2] {
        same(b2.com[k], Interval::point(0.0), "c_y2, c_z2");
    }
    same(b2.inertia[0][0], Interval::point(0.01), "I_xx2");
    same(b2.inertia[1][1], Interval::new(10.0 / 12.0, 25.0 / 12.0), "I_yy2");
    for (r, c) in [(0, 1), (0, 2), (1, 2)] {
        same(b2.inertia[r][c], Interval::point(0.0), "products of inertia");
    }
}

#[test]
fn builtin_assemblies_synthesize_and_the_kit_covers_every_axis_relation_and_a_prismatic_joint() {
    use crate::model::synthesis::AxisRelation as A;
    let mut seen = Vec::new();
    let mut prismatic = false;
    for info in builtin_assemblies() {
        let a = load_assembly(&info.name, None).unwrap();
        let syn = crate::model::synthesis::synthesize(&a.modules).unwrap_or_else(|e| panic!("{}: {e}", info.name));
        assert_eq!(syn.model.dof(), info.dof, "{}", info.name);
        // Relations between consecutive joint axes (the last entry relates joint N to the tool).
        let joints = &syn.relations[..info.dof - 1];
        // The synthesis agrees with the independent module-chain classification.
        let mine: Vec<_> = relations(&info.name)
            .into_iter()
            .map(|r| match r {
                Relation::Parallel => A::Parallel,
                Relation::Intersecting => A::Intersecting,
                Relation::Overlapping => A::Overlapping,
                Relation::Skew => A::Skew,
            })
            .collect();
        assert_eq!(joints, &mine[..], "{}", info.name);
        if info.catalog != "kit" {
            continue;
        }
        for r in joints {
            if !seen.contains(r) {
                seen.push(*r);
            }
        }
        prismatic |= syn.model.joints.iter().any(|j| j.joint_type == JointType::Prismatic);
    }
    assert_eq!(seen.len(), 4, "{seen:?}");
    assert!(prismatic);
}

// ---- angles --------------------------------------------------------------------------------

#[test]
fn angles_parse_totally() {
    use std::f64::consts::PI;
    for (t, v) in [
        ("pi", PI),
        ("-pi", -PI),
        ("pi/2", PI / 2.0),
        ("-pi/2", -PI / 2.0),
        ("3*pi/4", 3.0 * PI / 4.0),
        ("3pi/4", 3.0 * PI / 4.0),
        ("2pi", 2.0 * PI),
        ("90deg", PI / 2.0),
        ("-12.5 deg", -12.5f64.to_radians()),
        ("0.3rad", 0.3),
        ("1.5", 1.5),
        ("+pi", PI),
        (" - pi / 2 ", -PI / 2.0),
        ("1e-3", 1e-3),
    ] {
        assert_eq!(parse_angle(t), Ok(v), "{t}");
    }
    for t in ["", "pi/0", "nan", "inf", "-inf", "2x", "--1", "pi*2", "deg", "pipi", "1/2", "pi/", "1e400"] {
        assert!(parse_angle(t).is_err(), "{t:?} should be rejected");
    }
}

// ---- bad inputs ------------------------------------------------------------------------------

const GOOD: &str = r#"
name = "t"

[[modules]]
type_id = 1
name = "t-base"

[[modules.units]]
kind = "link"

[[modules]]
type_id = 2
name = "t-joint"

[[modules.units]]
kind = "joint"
joint_type = "revolute"
distal = { p = -0.1 }
distal_body = { mass = 1.0, com = [0, 0, -0.05], inertia = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.005]] }
drive = { gear_ratio = 100, torque_constant = 0.1 }
limits = { position_min = "-pi", position_max = "pi", velocity_max = 1, torque_max = 10, current_max = 1 }

[[modules]]
type_id = 3
name = "t-fork"

[[modules.units]]
kind = "link"
kinematics = { p = -0.1 }

[[modules.alt_outputs]]
alpha = "90deg"
"#;

fn with(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from}");
    text.replacen(from, to, 1)
}

fn invalid(text: &str) -> Vec<Problem> {
    match parse_catalog(text, "t.toml") {
        Err(CatalogError::Invalid { origin, problems }) => {
            assert_eq!(origin, "t.toml");
            problems
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn good_test_catalog_parses_with_angles_and_alt_outputs() {
    let c = parse_catalog(GOOD, "t.toml").unwrap();
    assert_eq!(c.modules.len(), 3);
    assert_eq!(c.modules[2].data.connector_count(), 2);
    assert_eq!(c.modules[2].data.alt_outputs[0].alpha, std::f64::consts::FRAC_PI_2);
    let Unit::Joint { limits, .. } = c.modules[1].data.units[0] else { panic!() };
    assert_eq!(limits.position_min, -std::f64::consts::PI);
}

#[test]
fn unknown_field_is_a_toml_error_naming_module_unit_and_field() {
    let text = with(GOOD, "drive = { gear_ratio", "stifness = 3\ndrive = { gear_ratio");
    let e = parse_catalog(&text, "t.toml").unwrap_err();
    let CatalogError::Toml { origin, location, message } = &e else { panic!("{e:?}") };
    assert_eq!(origin, "t.toml");
    assert_eq!(location, "module #1 (`t-joint`), unit 0: ");
    assert!(message.contains("stifness"), "{message}");
    assert!(e.to_string().contains("t-joint"));

    let text = with(GOOD, "alpha = \"90deg\"", "alpha = \"90deg\"\nbeta = 1");
    let e = parse_catalog(&text, "t.toml").unwrap_err();
    assert!(
        matches!(&e, CatalogError::Toml { location, .. } if location == "module #2 (`t-fork`), output connector 1: "),
        "{e}"
    );
    let text = format!(
        "{GOOD}\n[[assemblies]]\nname = \"x\"\nmodules = [{{ type = \"t-joint\", serial = 1, conector = 1 }}]\n"
    );
    let e = parse_catalog(&text, "t.toml").unwrap_err();
    assert!(
        matches!(&e, CatalogError::Toml { location, message, .. } if location == "assembly #0 (`x`): " && message.contains("conector")),
        "{e}"
    );
}

#[test]
fn malformed_angle_is_a_toml_error_naming_the_value() {
    let text = with(GOOD, r#"position_max = "pi""#, r#"position_max = "pie""#);
    let e = parse_catalog(&text, "t.toml").unwrap_err();
    assert!(matches!(&e, CatalogError::Toml { location, .. } if location.contains("t-joint")), "{e}");
    assert!(e.to_string().contains("\"pie\""), "{e}");
}

#[test]
fn non_symmetric_inertia_names_module_unit_and_field() {
    let text = with(GOOD, "[0, 0.01, 0], [0, 0, 0.005]", "[0.002, 0.01, 0], [0, 0, 0.005]");
    let p = invalid(&text);
    let hit = p
        .iter()
        .find(|p| matches!(p.kind, ProblemKind::Data(pv::ProblemKind::InertiaNotSymmetric { .. })))
        .unwrap_or_else(|| panic!("{p:?}"));
    assert_eq!((hit.module, hit.module_type.as_deref(), hit.unit), (Some(1), Some("t-joint"), Some(0)));
    assert_eq!(hit.field, "distal_body.inertia");
}

#[test]
fn negative_mass_names_module_unit_and_field() {
    let text = with(GOOD, "mass = 1.0", "mass = -1.0");
    let p = invalid(&text);
    let hit = p.iter().find(|p| p.field.contains("mass")).unwrap_or_else(|| panic!("{p:?}"));
    assert_eq!((hit.module, hit.module_type.as_deref(), hit.unit), (Some(1), Some("t-joint"), Some(0)));
    assert!(hit.field.contains("distal_body"), "{}", hit.field);
    assert_eq!(hit.value, "-1");
    assert!(hit.to_string().contains("t.toml: module #1 (`t-joint`) unit 0 distal_body.mass"), "{hit}");
}

#[test]
fn catalog_level_problems_are_all_collected() {
    let text = with(GOOD, "type_id = 3\nname = \"t-fork\"", "type_id = 2\nname = \"t-joint\"");
    let text = with(&text, "name = \"t-base\"", "name = \"t-base-with-a-name-longer-than-24\"");
    let p = invalid(&text);
    let kinds: Vec<_> = p.iter().map(|p| &p.kind).collect();
    assert!(kinds.contains(&&ProblemKind::DuplicateModuleType { first: 1 }), "{p:?}");
    assert!(kinds.contains(&&ProblemKind::DuplicateTypeId { first: 1 }), "{p:?}");
    assert!(kinds.iter().any(|k| matches!(k, ProblemKind::NameTooLong { .. })), "{p:?}");
}

#[test]
fn angle_string_on_a_prismatic_limit_and_duplicate_assembly_are_problems() {
    let text = with(GOOD, "joint_type = \"revolute\"", "joint_type = \"prismatic\"");
    let p = invalid(&text);
    let fields: Vec<_> = p.iter().filter(|p| p.kind == ProblemKind::AngleForLength).map(|p| p.field.as_str()).collect();
    assert_eq!(fields, ["limits.position_min", "limits.position_max"], "{p:?}");
    let asm = "\n[[assemblies]]\nname = \"x\"\nmodules = [{ type = \"t-joint\", serial = 1 }]\n";
    let p = invalid(&format!("{GOOD}{asm}{asm}"));
    assert_eq!(
        p.iter().map(|p| (&p.kind, p.assembly.as_deref())).collect::<Vec<_>>(),
        [(&ProblemKind::DuplicateAssembly, Some("x"))]
    );
}

#[test]
fn too_many_units_and_alt_outputs_on_a_joint_are_problems() {
    let five = "[[modules.units]]\nkind = \"link\"\n".repeat(4);
    let text = with(GOOD, "[[modules.alt_outputs]]", &format!("{five}[[modules.alt_outputs]]"));
    let p = invalid(&text);
    assert!(
        p.iter().any(|p| p.kind == ProblemKind::TooManyUnits { count: 5, max: MAX_UNITS } && p.module == Some(2)),
        "{p:?}"
    );
    let text = format!("{GOOD}\n[[modules.alt_outputs]]\n[[modules.alt_outputs]]\n[[modules.alt_outputs]]\n");
    let p = invalid(&text);
    assert!(p.iter().any(|p| matches!(p.kind, ProblemKind::TooManyConnectors { count: 5, .. })), "{p:?}");
    let text = with(
        GOOD,
        "limits = { position_min = \"-pi\"",
        "[[modules.alt_outputs]]\n[modules.units.limits]\nposition_min = \"-pi\"",
    );
    // (that moves `limits` out of the unit: the unit then misses its limits → a TOML error)
    assert!(matches!(parse_catalog(&text, "t.toml"), Err(CatalogError::Toml { .. })));
}

fn assembly_problems(modules: &str) -> Vec<Problem> {
    let catalog = parse_catalog(GOOD, "t.toml").unwrap();
    let file = parse_assembly(&format!("catalog = \"t.toml\"\nmodules = [{modules}]"), "dir/arm.toml").unwrap();
    assert_eq!(file.assembly.name, "arm");
    let problems = validate_assembly(&catalog, &file.assembly);
    assert_eq!(catalog.instantiate(&file.assembly).is_err(), !problems.is_empty());
    problems
}

#[test]
fn assembly_problems_name_module_index_and_field() {
    let ok = r#"{ type = "t-base", serial = 1 }, { type = "t-joint", serial = 2 }, { type = "t-fork", serial = 3, connector = 1 }"#;
    assert_eq!(assembly_problems(ok), []);

    let p = assembly_problems(r#"{ type = "t-base", serial = 1 }, { type = "t-jiont", serial = 2 }"#);
    assert_eq!(p.len(), 2, "{p:?}"); // unknown type, and then no joints
    assert_eq!((p[0].module, p[0].field.as_str(), &p[0].kind), (Some(1), "type", &ProblemKind::UnknownModuleType));
    assert!(p[0].value.contains("t-jiont"));
    assert_eq!(p[1].kind, ProblemKind::NoJoints);

    let p = assembly_problems(r#"{ type = "t-joint", serial = 2 }, { type = "t-fork", serial = 3, connector = 2 }"#);
    assert_eq!(p.len(), 1, "{p:?}");
    assert_eq!(p[0].kind, ProblemKind::Data(pv::ProblemKind::MissingConnector { requested: 2, available: 2 }));
    assert_eq!((p[0].module, p[0].module_type.as_deref(), p[0].value.as_str()), (Some(1), Some("t-fork"), "2"));
    assert_eq!(p[0].assembly.as_deref(), Some("arm"));

    let p = assembly_problems(r#"{ type = "t-joint", serial = 2 }, { type = "t-joint", serial = 2 }"#);
    assert_eq!(
        p.iter().map(|p| (&p.kind, p.module)).collect::<Vec<_>>(),
        [(&ProblemKind::DuplicateSerial { first: 0 }, Some(1))]
    );

    let many: Vec<String> = (0..17).map(|i| format!("{{ type = \"t-joint\", serial = {i} }}")).collect();
    let p = assembly_problems(&many.join(", "));
    assert_eq!(
        p.iter().map(|p| &p.kind).collect::<Vec<_>>(),
        [&ProblemKind::TooManyJoints { count: 17, max: MAX_DOF }]
    );

    assert_eq!(assembly_problems("").iter().map(|p| &p.kind).collect::<Vec<_>>(), [&ProblemKind::EmptyAssembly]);
}

#[test]
fn bad_named_assembly_makes_the_catalog_invalid() {
    let text = format!(
        "{GOOD}\n[[assemblies]]\nname = \"x\"\nmodules = [{{ type = \"t-joint\", serial = 1, connector = 1 }}]\n"
    );
    let p = invalid(&text);
    assert_eq!(p.len(), 1, "{p:?}");
    assert_eq!(p[0].assembly.as_deref(), Some("x"));
    assert!(matches!(p[0].kind, ProblemKind::Data(pv::ProblemKind::MissingConnector { requested: 1, available: 1 })));
}

#[test]
fn validate_files_reports_catalog_and_assembly_problems_together() {
    let dir = std::env::temp_dir().join(format!("modrob-validate-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("t.toml"), with(GOOD, "mass = 1.0", "mass = -1.0")).unwrap();
    std::fs::write(dir.join("a.toml"), "catalog = \"t.toml\"\nmodules = [{ type = \"t-nope\", serial = 1 }]").unwrap();
    let p = validate_files(&dir.join("t.toml"), Some(&dir.join("a.toml"))).unwrap();
    assert!(p.iter().any(|p| p.field.contains("mass") && p.module_type.as_deref() == Some("t-joint")), "{p:?}");
    assert!(p.iter().any(|p| p.kind == ProblemKind::UnknownModuleType && p.assembly.as_deref() == Some("a")), "{p:?}");
    assert_eq!(validate_files(Path::new("kit"), None).unwrap(), []);
    assert!(matches!(validate_files(&dir.join("missing.toml"), None), Err(CatalogError::Io { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn assembly_files_load_with_a_builtin_a_relative_or_an_explicit_catalog() {
    let dir = std::env::temp_dir().join(format!("modrob-catalog-test-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::write(dir.join("sub/t.toml"), GOOD).unwrap();
    let arm = r#"{ type = "t-base", serial = 1 }, { type = "t-joint", serial = 2 }"#;
    std::fs::write(dir.join("rel.toml"), format!("catalog = \"sub/t.toml\"\nmodules = [{arm}]")).unwrap();
    std::fs::write(
        dir.join("kit.toml"),
        "name = \"pan-tilt\"\ncatalog = \"kit\"\nmodules = [{ type = \"kit-base\", serial = 1 }, { type = \"kit-joint2-small\", serial = 2 }]",
    )
    .unwrap();

    let a = load_assembly(dir.join("rel.toml").to_str().unwrap(), None).unwrap();
    assert_eq!((a.name.as_str(), a.catalog.as_str(), a.modules.len()), ("rel", "t", 2));
    assert_eq!(a.modules[1].data.identity.serial, 2);

    let a = load_assembly(dir.join("kit.toml").to_str().unwrap(), None).unwrap();
    assert_eq!((a.name.as_str(), a.catalog.as_str()), ("pan-tilt", "kit"));

    // An explicit catalog overrides the file's reference; its named assemblies are found too.
    let a = load_assembly(dir.join("rel.toml").to_str().unwrap(), Some(&dir.join("sub/t.toml"))).unwrap();
    assert_eq!(a.catalog, "t");
    let e = load_assembly(dir.join("kit.toml").to_str().unwrap(), Some(&dir.join("sub/t.toml"))).unwrap_err();
    assert!(e.problems().iter().any(|p| p.kind == ProblemKind::UnknownModuleType), "{e}");
    let e = load_assembly("nope", Some(&dir.join("sub/t.toml"))).unwrap_err();
    assert!(matches!(e, CatalogError::UnknownAssembly { .. }), "{e}");

    std::fs::write(dir.join("bad.toml"), format!("catalog = \"nowhere.toml\"\nmodules = [{arm}]")).unwrap();
    let e = load_assembly(dir.join("bad.toml").to_str().unwrap(), None).unwrap_err();
    assert!(matches!(e, CatalogError::UnknownCatalog { .. }), "{e}");
    let e = load_assembly(dir.join("rel.toml").to_str().unwrap(), Some(&dir.join("missing.toml"))).unwrap_err();
    assert!(matches!(e, CatalogError::Io { .. }), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_joints_stop_reaction_is_read_from_its_stop_table() {
    use protocol::{Hold, StopReaction};
    let limits = "limits = { position_min";
    let stop_of = |c: &Catalog| match c.modules[1].data.units[0] {
        Unit::Joint { stop, .. } => stop,
        _ => panic!("unit 0 of t-joint is a joint"),
    };
    // Absent: brake at once (what a version-1 record means).
    assert_eq!(stop_of(&parse_catalog(GOOD, "t.toml").unwrap()), StopReaction::default());
    let text = with(GOOD, limits, &format!("stop = {{ decelerate_ms = 150, damping = 2.5 }}\n{limits}"));
    assert_eq!(
        stop_of(&parse_catalog(&text, "t.toml").unwrap()),
        StopReaction { decelerate_ms: 150, damping: 2.5, hold: Hold::Brake }
    );
    let text =
        with(GOOD, limits, &format!("stop = {{ hold = \"servo\", kp = 200, kd = 4, time_ms = 3000 }}\n{limits}"));
    assert_eq!(
        stop_of(&parse_catalog(&text, "t.toml").unwrap()).hold,
        Hold::Servo { kp: 200.0, kd: 4.0, time_ms: 3000 }
    );
    // Inconsistent tables are TOML errors naming the joint and what is wrong.
    for (table, needle) in [
        ("{ hold = \"servo\", kp = 200 }", "needs time_ms"),
        ("{ hold = \"servo\", time_ms = 10 }", "needs kp"),
        ("{ kp = 200 }", "belong to hold = \"servo\""),
        ("{ hold = \"clamp\" }", "clamp"),
        ("{ decelrate_ms = 5 }", "decelrate_ms"),
    ] {
        let text = with(GOOD, limits, &format!("stop = {table}\n{limits}"));
        let e = parse_catalog(&text, "t.toml").unwrap_err();
        assert!(matches!(&e, CatalogError::Toml { location, .. } if location.contains("t-joint")), "{table}: {e}");
        assert!(e.to_string().contains(needle), "{table}: {e}");
    }
    // Out-of-range values are validation problems naming the field and value.
    let text = with(GOOD, limits, &format!("stop = {{ hold = \"servo\", kp = 0, time_ms = 65000 }}\n{limits}"));
    let p = invalid(&text);
    let found: Vec<_> = p.iter().map(|p| (p.module, p.unit, p.field.as_str(), p.value.parse::<f64>().ok())).collect();
    assert!(found.contains(&(Some(1), Some(0), "stop.hold.kp", Some(0.0))), "{found:?}");
    assert!(found.contains(&(Some(1), Some(0), "stop.hold.time_ms", Some(65000.0))), "{found:?}");
}

#[test]
fn load_catalog_takes_a_file_or_a_builtin_name_and_lists_the_builtins_when_unknown() {
    assert_eq!(load_catalog("lwa4p").unwrap().name, "lwa4p");
    let dir = std::env::temp_dir().join(format!("modrob-load-catalog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("mine.toml");
    let text = load::BUILTIN_FILES.iter().find(|(n, _)| *n == "planar2").unwrap().1;
    std::fs::write(&file, text).unwrap();
    assert_eq!(load_catalog(file.to_str().unwrap()).unwrap().name, "planar2");
    let e = load_catalog("no-such-catalog").unwrap_err().to_string();
    assert!(e.contains("unknown catalog `no-such-catalog`") && e.contains("lwa4p, planar2"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
