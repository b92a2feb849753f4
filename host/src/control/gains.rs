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
        Ok(g)
    }
}
