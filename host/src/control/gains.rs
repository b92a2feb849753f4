//! The gains file (`--gains FILE`, TOML): every controller's gains, each field optional, the
//! defaults those of thesis §2.6.4.

/// Controller gains (the CLI's `--gains FILE`, TOML; every field optional, defaults of §2.6.4).
///
/// ```toml
/// [id]
/// omega_n = 35.0   # rad/s
/// zeta = 0.65
/// ki = 0.0         # 1/s³
/// [pb]
/// k = 42.0         # K_r = Λ = k·diag(w), w = 1 except 0.5 on the last two of ≥ 4 joints
/// weighted = true
/// [pbafc]
/// k_viscous = 1.0  # K_Δβ, adaptation gains
/// k_coulomb = 1.0
/// [pid]
/// omega_n = 50.0
/// zeta = 0.65
/// integral_ratio = 0.1
/// ```
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    #[serde(default)]
    pub id: IdGainsFile,
    #[serde(default)]
    pub pb: PbGainsFile,
    #[serde(default)]
    pub pbafc: PbafcGainsFile,
    #[serde(default)]
    pub pid: PidGainsFile,
    #[serde(default)]
    pub ia_id: IaIdGainsFile,
    #[serde(default)]
    pub ia_pb: IaPbGainsFile,
    #[serde(default)]
    pub cr: CrGainsFile,
    #[serde(default)]
    pub ra: RaGainsFile,
}

/// `[ia_id]` of a gains file (IA-ID, eq. 3.17; defaults of §3.6.1).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IaIdGainsFile {
    /// ω_n, rad/s (default 15).
    pub omega_n: Option<f64>,
    /// ζ (default 0.65).
    pub zeta: Option<f64>,
    /// κ_P, (N·m)⁻² (default 2).
    pub kappa_p: Option<f64>,
    /// Q = q·I of eq. 3.13 (default 1).
    pub q: Option<f64>,
    /// Bound of each input-disturbance component, N·m (default 0; §3.6 uses ‖d‖ ≤ 10).
    pub disturbance: Option<f64>,
}
/// `[ia_pb]` of a gains file (IA-PB, eq. 3.32; defaults of §3.5.3).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IaPbGainsFile {
    /// ε, rad (default 1e-2).
    pub epsilon: Option<f64>,
    pub kappa_p: Option<f64>,
    pub kappa_i: Option<f64>,
    pub phi_p: Option<f64>,
    pub phi_i: Option<f64>,
    /// K_r, s⁻¹ (default 30).
    pub kr: Option<f64>,
    /// "safe-stop" (default), "naive" or "off".
    pub integral: Option<crate::control::IntegralMode>,
}
/// `[cr]` of a gains file (classical robust control, eq. 3.45; defaults of §3.5.3).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrGainsFile {
    pub omega_n: Option<f64>,
    pub zeta: Option<f64>,
    /// Q = q·I (default 1).
    pub q: Option<f64>,
    /// Smoothing width δ (default 0.04).
    pub delta: Option<f64>,
    /// β_d, the disturbance bound in ρ_cr, N·m (default 0).
    pub disturbance: Option<f64>,
    /// Q_M ≥ max‖q̈_d‖ of the reference, rad/s² (default 10).
    pub q_m: Option<f64>,
}
/// `[ra]` of a gains file (r-α tracker, §3.5.2; defaults of §3.5.3).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RaGainsFile {
    pub r: Option<f64>,
    pub alpha: Option<f64>,
    pub lambda: Option<f64>,
    pub q: Option<f64>,
    pub delta: Option<f64>,
    /// Bound of each disturbance component in β₃, N·m (default 0).
    pub disturbance: Option<f64>,
}

/// `[id]` of a gains file.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdGainsFile {
    pub omega_n: Option<f64>,
    pub zeta: Option<f64>,
    pub ki: Option<f64>,
}
/// `[pb]` of a gains file.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PbGainsFile {
    pub k: Option<f64>,
    pub weighted: Option<bool>,
}
/// `[pbafc]` of a gains file.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PbafcGainsFile {
    pub k_viscous: Option<f64>,
    pub k_coulomb: Option<f64>,
}
/// `[pid]` of a gains file.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGainsFile {
    pub omega_n: Option<f64>,
    pub zeta: Option<f64>,
    pub integral_ratio: Option<f64>,
}

impl Gains {
    /// Parses a gains file; every value must be finite and positive (ki, integral ratio ≥ 0).
    pub fn from_toml(text: &str) -> Result<Gains, String> {
        let g: Gains = toml::from_str(text).map_err(|e| e.to_string())?;
        let check = |name: &str, v: Option<f64>, zero_ok: bool| -> Result<(), String> {
            match v {
                Some(x) if !x.is_finite() || x < 0.0 || (x == 0.0 && !zero_ok) => {
                    Err(format!("{name} = {x}: must be finite and {}", if zero_ok { "≥ 0" } else { "> 0" }))
                }
                _ => Ok(()),
            }
        };
        check("id.omega_n", g.id.omega_n, false)?;
        check("id.zeta", g.id.zeta, false)?;
        check("id.ki", g.id.ki, true)?;
        check("pb.k", g.pb.k, false)?;
        check("pbafc.k_viscous", g.pbafc.k_viscous, true)?;
        check("pbafc.k_coulomb", g.pbafc.k_coulomb, true)?;
        check("pid.omega_n", g.pid.omega_n, false)?;
        check("pid.zeta", g.pid.zeta, false)?;
        check("pid.integral_ratio", g.pid.integral_ratio, true)?;
        let (a, b, c, r) = (&g.ia_id, &g.ia_pb, &g.cr, &g.ra);
        for (name, v, zero_ok) in [
            ("ia_id.omega_n", a.omega_n, false),
            ("ia_id.zeta", a.zeta, false),
            ("ia_id.kappa_p", a.kappa_p, true),
            ("ia_id.q", a.q, false),
            ("ia_id.disturbance", a.disturbance, true),
            ("ia_pb.epsilon", b.epsilon, false),
            ("ia_pb.kappa_p", b.kappa_p, true),
            ("ia_pb.kappa_i", b.kappa_i, true),
            ("ia_pb.phi_p", b.phi_p, true),
            ("ia_pb.phi_i", b.phi_i, true),
            ("ia_pb.kr", b.kr, false),
            ("cr.omega_n", c.omega_n, false),
            ("cr.zeta", c.zeta, false),
            ("cr.q", c.q, false),
            ("cr.delta", c.delta, false),
            ("cr.disturbance", c.disturbance, true),
            ("cr.q_m", c.q_m, true),
            ("ra.r", r.r, false),
            ("ra.alpha", r.alpha, false),
            ("ra.lambda", r.lambda, false),
            ("ra.q", r.q, false),
            ("ra.delta", r.delta, false),
            ("ra.disturbance", r.disturbance, true),
        ] {
            check(name, v, zero_ok)?;
        }
        Ok(g)
    }
}
