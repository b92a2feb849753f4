//! `modrob eval` end to end: the JSON has the documented shape and its numbers are consistent
//! (τ_rigid = M q̈ + C q̇ + g, τ_star = τ for q̇_a = q̇, [τ] ∋ τ_star, J q̇ = tool twist by finite
//! differences of the pose).

use serde_json::Value;
use std::process::Command;

fn eval(assembly: &str, states: &str, extra: &[&str]) -> Value {
    let dir = std::env::temp_dir().join(format!("modrob-eval-{}-{}", std::process::id(), assembly.replace('/', "_")));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("states.json");
    std::fs::write(&file, states).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_modrob"))
        .args(["eval", "--assembly", assembly, "--states", file.to_str().unwrap(), "--json"])
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn vec(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}
fn mat(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(vec).collect()
}

#[test]
fn eval_output_is_consistent_on_lwa4p_with_bounds() {
    let q = [0.3, -0.7, 1.1, 0.2, -0.4, 0.9];
    let qd = [0.5, -0.2, 0.3, 1.0, -0.8, 0.1];
    let qdd = [1.0, -2.0, 0.5, 3.0, -1.0, 2.0];
    let h = 1e-6;
    let qp: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + h * b).collect();
    let states = format!(
        r#"[{{"q": {q:?}, "qd": {qd:?}, "qdd": {qdd:?}}}, {{"q": {qp:?}, "qd": {qd:?}, "qdd": {qdd:?}, "qd_a": [0,0,0,0,0,0]}}]"#
    );
    let out = eval("lwa4p", &states, &["--bounds"]);
    let s = &out[0];
    let n = 6;
    let (m, c, g) = (mat(&s["mass_matrix"]), mat(&s["coriolis_matrix"]), vec(&s["gravity"]));
    let rigid = vec(&s["tau_rigid"]);
    for i in 0..n {
        let e: f64 = (0..n).map(|j| m[i][j] * qdd[j] + c[i][j] * qd[j]).sum::<f64>() + g[i];
        assert!((rigid[i] - e).abs() < 1e-9 * (1.0 + e.abs()), "τ_rigid[{i}]");
    }
    assert_eq!(vec(&s["tau"]), vec(&s["tau_star"]));
    for (iv, t) in s["tau_interval"].as_array().unwrap().iter().zip(vec(&s["tau_star"])) {
        let iv = vec(iv);
        assert!(iv[0] <= t && t <= iv[1]);
    }
    let (j, jd) = (mat(&s["jacobian"]), mat(&s["jacobian_dot"]));
    assert_eq!((j.len(), j[0].len(), jd.len(), jd[0].len()), (6, n, 6, n));
    // Linear rows: J q̇ = d/dt ee_position.
    let (p0, p1) = (vec(&s["ee_position"]), vec(&out[1]["ee_position"]));
    for r in 0..3 {
        let v: f64 = (0..n).map(|k| j[r][k] * qd[k]).sum();
        assert!((v - (p1[r] - p0[r]) / h).abs() < 1e-5, "row {r}");
    }
    // Angular rows: J_ω q̇ = ω with S(ω) ≈ (R(q + h q̇) R(q)ᵀ − I) / h.
    let (r0, r1) = (mat(&s["ee_rotation"]), mat(&out[1]["ee_rotation"]));
    let a = |i: usize, k: usize| (0..3).map(|l| r1[i][l] * r0[k][l]).sum::<f64>();
    let omega = [(a(2, 1) - a(1, 2)) / (2.0 * h), (a(0, 2) - a(2, 0)) / (2.0 * h), (a(1, 0) - a(0, 1)) / (2.0 * h)];
    for r in 0..3 {
        let w: f64 = (0..n).map(|k| j[3 + r][k] * qd[k]).sum();
        assert!((w - omega[r]).abs() < 1e-5, "angular row {r}: J q̇ = {w}, finite difference {}", omega[r]);
    }
    // J̇ = dJ/dt along q̇: (J(q + h q̇) − J(q)) / h, every entry.
    let j1 = mat(&out[1]["jacobian"]);
    for r in 0..6 {
        for k in 0..n {
            let fd = (j1[r][k] - j[r][k]) / h;
            assert!(
                (jd[r][k] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "J̇[{r}][{k}] = {}, finite difference {fd}",
                jd[r][k]
            );
        }
    }
    let quat = vec(&s["ee_quaternion"]);
    assert!((quat.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12);
    assert_eq!(mat(&s["ee_rotation"]).len(), 3);
    assert!(out[1].get("tau_interval").is_some());
}

#[test]
fn eval_gravity_option_and_planar2_closed_form_gravity() {
    // planar2 at q = 0 with gravity along −z of the world: g₁ = (m₁ lc₁ + m₂ l₁) g + m₂ lc₂ g.
    let z = r#"[{"q": [0, 0], "qd": [0, 0], "qdd": [0, 0]}]"#;
    let a = eval("ref/planar2", z, &[]);
    let g = vec(&a[0]["gravity"]);
    assert!((g[0] - (10.0 * 0.5 + 5.0) * 9.81 - 5.0 * 0.5 * 9.81).abs() < 1e-9, "{g:?}");
    let b = eval("ref/planar2", z, &["--gravity", "0,0,0"]);
    assert!(vec(&b[0]["gravity"]).iter().all(|x| x.abs() < 1e-12));
}
