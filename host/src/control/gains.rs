//! The gains file (`--gains FILE`, TOML): every controller's gains, each field optional, the
//! defaults those of thesis §2.6.4 (ch. 2), §3.5.3/§3.6.1 (ch. 3) and §4.7.3 (ch. 4). Per-joint
//! gains of the elastic laws are checked against the assembly when the controller is built.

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
/// [clik]           # second-order CLIK of task runs (eqs. 2.40–2.41); defaults ω_n = 30 rad/s, ζ = 1
/// kp = 900.0       # K_p, 1/s² (the thesis's Figs. 2.18–2.21: 100²)
/// kv = 60.0        # K_v, 1/s (thesis: 200)
/// ko = 900.0       # K_o, 1/s² (thesis: 200)
/// kw = 60.0        # K_ω, 1/s (thesis: 10)
/// kappa = 10.0     # κ, null-space damping, 1/s (thesis: 200)
/// # Elastic-joint laws (ch. 4); a per-joint gain is a number (every joint) or a list.
/// [eid]
/// k_id = [1e6, 140e3, 7e3, 150]   # K_ID0..K_ID3 of eq. 4.15 (every joint)
/// [idpb]                          # also [ffwd_idpb] and [epd]
/// k_hy1 = 40e3                    # eq. 4.34
/// k_hy2 = 6.5e3
/// k_hy3 = 150
/// lambda = [70, 40, 40, 40, 20, 20, 20]
/// [epb]
/// kv = 20.0
/// lambda_q = 20.0
/// lambda_theta = 20.0
/// [reg_pd]                        # also [reg_pd_gravity] and [ffwd_fbk]
/// motor_omega = 30.0              # K_P = J ω², K_D = 2ζJω
/// motor_zeta = 1.0
/// [elastic]                       # every elastic law
/// virtual_omega = 20.0            # virtual motors of rigid joints, rad/s
/// rigid_above = 20000.0           # joints with K ≥ this are treated as rigid, N·m/rad
/// predict = 1.0                   # delay compensation, periods (commands act at the next SYNC)
/// observer = "model"              # or "kkf": q̈, q⁽³⁾ by the kinematic Kalman filter
/// kkf_c = 20.0
/// kkf_acceleration = true         # feed eq. 4.38's q̈ to the filter
/// kkf_r = [1e-9, 1e-7, 20]        # variances of the measured q, q̇, q̈
/// kkf_velocity_filter_hz = 200.0  # the drives' velocity filter, modelled in the q̇ row (absent: none)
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
    #[serde(default)]
    pub eid: EidGainsFile,
    #[serde(default)]
    pub idpb: HyGainsFile,
    #[serde(default)]
    pub ffwd_idpb: HyGainsFile,
    #[serde(default)]
    pub epd: HyGainsFile,
    #[serde(default)]
    pub epb: EpbGainsFile,
    #[serde(default)]
    pub reg_pd: MotorPdGainsFile,
    #[serde(default)]
    pub reg_pd_gravity: MotorPdGainsFile,
    #[serde(default)]
    pub ffwd_fbk: MotorPdGainsFile,
    #[serde(default)]
    pub elastic: ElasticCommonFile,
    #[serde(default)]
    pub clik: ClikGainsFile,
}

/// A per-joint gain in a gains file: one number for every joint, or one per joint.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(untagged)]
pub enum PerJoint {
    All(f64),
    Each(Vec<f64>),
}

impl PerJoint {
    /// Writes the gain of joints `0..n` into `dst`; errors (naming `name`) on a list of the
    /// wrong length or a value that is not finite and > 0.
    pub fn apply(&self, name: &str, n: usize, dst: &mut [f64]) -> Result<(), String> {
        let at = |i: usize| match self {
            PerJoint::All(v) => *v,
            PerJoint::Each(v) => v[i],
        };
        if let PerJoint::Each(v) = self {
            if v.len() != n {
                return Err(format!("{name}: {} values for {n} joints", v.len()));
            }
        }
        for i in 0..n {
            let v = at(i);
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name}[{i}] = {v}: must be finite and > 0"));
            }
            dst[i] = v;
        }
        Ok(())
    }
}

/// `[eid]` (eq. 4.15).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EidGainsFile {
    /// K_ID0, K_ID1, K_ID2, K_ID3 for every joint.
    pub k_id: Option<[f64; 4]>,
    pub k_id0: Option<PerJoint>,
    pub k_id1: Option<PerJoint>,
    pub k_id2: Option<PerJoint>,
    pub k_id3: Option<PerJoint>,
}
/// `[idpb]`, `[ffwd_idpb]`, `[epd]` (eqs. 4.33–4.34).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HyGainsFile {
    pub k_hy1: Option<PerJoint>,
    pub k_hy2: Option<PerJoint>,
    pub k_hy3: Option<PerJoint>,
    pub lambda: Option<PerJoint>,
    /// `true`: start from eq. 4.55's 7R gains instead of §4.7.3's.
    pub eq_4_55: Option<bool>,
}
/// `[clik]`: the gains of the second-order CLIK (eqs. 2.40–2.41), each overriding
/// [`ClikGains::default`](crate::control::clik::ClikGains).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClikGainsFile {
    /// K_p, 1/s².
    pub kp: Option<f64>,
    /// K_v, 1/s.
    pub kv: Option<f64>,
    /// K_o, 1/s².
    pub ko: Option<f64>,
    /// K_ω, 1/s.
    pub kw: Option<f64>,
    /// κ, null-space damping, 1/s.
    pub kappa: Option<f64>,
}
/// `[epb]` (eqs. 4.21–4.27).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpbGainsFile {
    pub kv: Option<f64>,
    pub lambda_q: Option<f64>,
    pub lambda_theta: Option<f64>,
}
/// `[reg_pd]`, `[reg_pd_gravity]`, `[ffwd_fbk]`: the motor-side PD.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorPdGainsFile {
    pub motor_omega: Option<f64>,
    pub motor_zeta: Option<f64>,
}
/// `[elastic]`: settings every elastic law shares.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElasticCommonFile {
    pub virtual_omega: Option<f64>,
    /// Joints with K at least this (N·m/rad) are treated as rigid (default 20000).
    pub rigid_above: Option<f64>,
    /// Delay compensation in periods (default 1: the bus applies a command at the next SYNC).
    pub predict: Option<f64>,
    /// κ of `idpb`, `ffwd-idpb`, `epd`: Λ_i ≤ κ M'_eff,i(q)/dt (default 0.5; see
    /// [`ElasticGains::lambda_rate_max`](crate::control::elastic::ElasticGains::lambda_rate_max)).
    pub lambda_rate_max: Option<f64>,
    /// "model" (eqs. 4.38–4.39, default) or "kkf".
    pub observer: Option<ObserverFile>,
    pub kkf_c: Option<f64>,
    /// Per-sample variances of the filter's measured q, q̇, q̈ (default §4.7.3's
    /// [1e-9, 1e-7, 20]); match them to the sensors (differenced velocities are much noisier).
    pub kkf_r: Option<[f64; 3]>,
    pub kkf_acceleration: Option<bool>,
    pub kkf_noise: Option<crate::control::elastic::kkf::KkfNoise>,
    /// Cut-off of the drives' first-order velocity filter, Hz, that the filter models in its q̇
    /// row (τ = 1/(2π f); absent: q̇ taken as measured directly, as the thesis does; the
    /// emulator's realistic drives filter at 200 Hz, `--velocity-cutoff`). See
    /// [`KkfDesign::velocity_lag`](crate::control::elastic::kkf::KkfDesign::velocity_lag).
    pub kkf_velocity_filter_hz: Option<f64>,
}

/// `[elastic] observer`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObserverFile {
    Model,
    Kkf,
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
            ("epb.kv", g.epb.kv, false),
            ("epb.lambda_q", g.epb.lambda_q, false),
            ("epb.lambda_theta", g.epb.lambda_theta, false),
            ("elastic.virtual_omega", g.elastic.virtual_omega, false),
            ("elastic.rigid_above", g.elastic.rigid_above, false),
            ("elastic.predict", g.elastic.predict, true),
            ("elastic.kkf_c", g.elastic.kkf_c, false),
            ("elastic.kkf_velocity_filter_hz", g.elastic.kkf_velocity_filter_hz, false),
            ("clik.kp", g.clik.kp, false),
            ("clik.kv", g.clik.kv, false),
            ("clik.ko", g.clik.ko, false),
            ("clik.kw", g.clik.kw, false),
            ("clik.kappa", g.clik.kappa, true),
        ] {
            check(name, v, zero_ok)?;
        }
        for (sec, f) in [("reg_pd", &g.reg_pd), ("reg_pd_gravity", &g.reg_pd_gravity), ("ffwd_fbk", &g.ffwd_fbk)] {
            check(&format!("{sec}.motor_omega"), f.motor_omega, false)?;
            check(&format!("{sec}.motor_zeta"), f.motor_zeta, false)?;
        }
        if let Some(k) = g.eid.k_id {
            for (i, v) in k.into_iter().enumerate() {
                check(&format!("eid.k_id[{i}]"), Some(v), false)?;
            }
        }
        Ok(g)
    }
}

impl Gains {
    /// The CLIK gains of task runs (eqs. 2.40–2.41): [`ClikGains::default`](crate::control::clik::ClikGains)
    /// overridden by `[clik]`.
    pub fn clik(&self) -> crate::control::clik::ClikGains {
        let d = crate::control::clik::ClikGains::default();
        let c = &self.clik;
        crate::control::clik::ClikGains {
            kp: c.kp.unwrap_or(d.kp),
            kv: c.kv.unwrap_or(d.kv),
            ko: c.ko.unwrap_or(d.ko),
            kw: c.kw.unwrap_or(d.kw),
            kappa: c.kappa.unwrap_or(d.kappa),
            ..d
        }
    }

    /// The gains and the q̈/q⁽³⁾ source of elastic law `law` on `n` joints sampled every `dt` s:
    /// §4.7.3's defaults overridden by the law's section and `[elastic]`.
    pub fn elastic(
        &self,
        law: crate::control::elastic::ElasticLaw,
        n: usize,
        dt: f64,
    ) -> Result<(crate::control::elastic::ElasticGains, crate::control::elastic::Derivatives), String> {
        use crate::control::elastic::kkf::KkfDesign;
        use crate::control::elastic::{Derivatives, ElasticGains, ElasticLaw as L};
        let mut g = ElasticGains::default();
        let hy = match law {
            L::Idpb => Some((&self.idpb, "idpb")),
            L::FfwdIdpb => Some((&self.ffwd_idpb, "ffwd_idpb")),
            L::Epd => Some((&self.epd, "epd")),
            _ => None,
        };
        if let Some((f, sec)) = hy {
            if f.eq_4_55 == Some(true) {
                g = ElasticGains::eq_4_55();
            }
            for (k, v, name) in [(0, &f.k_hy1, "k_hy1"), (1, &f.k_hy2, "k_hy2"), (2, &f.k_hy3, "k_hy3")] {
                if let Some(v) = v {
                    v.apply(&format!("{sec}.{name}"), n, &mut g.k_hy[k])?;
                }
            }
            if let Some(v) = &f.lambda {
                v.apply(&format!("{sec}.lambda"), n, &mut g.lambda)?;
            }
        }
        if law == L::Eid {
            if let Some(k) = self.eid.k_id {
                for (j, v) in k.into_iter().enumerate() {
                    g.k_id[j][..n].fill(v);
                }
            }
            for (k, v) in [&self.eid.k_id0, &self.eid.k_id1, &self.eid.k_id2, &self.eid.k_id3].into_iter().enumerate() {
                if let Some(v) = v {
                    v.apply(&format!("eid.k_id{k}"), n, &mut g.k_id[k])?;
                }
            }
        }
        if law == L::Epb {
            let d = g;
            g.pb_kv = self.epb.kv.unwrap_or(d.pb_kv);
            g.pb_lambda_q = self.epb.lambda_q.unwrap_or(d.pb_lambda_q);
            g.pb_lambda_theta = self.epb.lambda_theta.unwrap_or(d.pb_lambda_theta);
        }
        let pd = match law {
            L::RegPd => Some(&self.reg_pd),
            L::RegPdGravity => Some(&self.reg_pd_gravity),
            L::FfwdFbk => Some(&self.ffwd_fbk),
            _ => None,
        };
        if let Some(f) = pd {
            g.motor_omega = f.motor_omega.unwrap_or(g.motor_omega);
            g.motor_zeta = f.motor_zeta.unwrap_or(g.motor_zeta);
        }
        let e = &self.elastic;
        g.virtual_omega = e.virtual_omega.unwrap_or(g.virtual_omega);
        g.rigid_above = e.rigid_above.unwrap_or(g.rigid_above);
        g.lambda_rate_max = e.lambda_rate_max.unwrap_or(g.lambda_rate_max);
        // The coordinator's bus applies every command at the next SYNC.
        g.predict = e.predict.unwrap_or(1.0);
        let d = match e.observer.unwrap_or(ObserverFile::Model) {
            ObserverFile::Model => {
                if e.kkf_c.is_some()
                    || e.kkf_acceleration.is_some()
                    || e.kkf_noise.is_some()
                    || e.kkf_r.is_some()
                    || e.kkf_velocity_filter_hz.is_some()
                {
                    return Err("elastic.kkf_*: set observer = \"kkf\" to use the Kalman filter".into());
                }
                Derivatives::Model
            }
            ObserverFile::Kkf => {
                let t = KkfDesign::thesis(e.kkf_c.unwrap_or(20.0), e.kkf_acceleration.unwrap_or(true), dt);
                let velocity_lag = e.kkf_velocity_filter_hz.map_or(0.0, |f| 1.0 / (2.0 * std::f64::consts::PI * f));
                Derivatives::Kkf(KkfDesign {
                    noise: e.kkf_noise.unwrap_or_default(),
                    r: e.kkf_r.unwrap_or(t.r),
                    velocity_lag,
                    ..t
                })
            }
        };
        Ok((g, d))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::clik::ClikGains;

    #[test]
    fn clik_section_overrides_the_defaults_and_bad_values_name_the_field() {
        assert_eq!(Gains::default().clik(), ClikGains::default());
        // The thesis's gains of Figs. 2.18–2.21; κ = 0 (no null-space damping) is allowed.
        let g = Gains::from_toml("[clik]\nkp = 10000\nkv = 200\nko = 200\nkw = 10\nkappa = 0\n").unwrap().clik();
        assert_eq!((g.kp, g.kv, g.ko, g.kw, g.kappa), (10000.0, 200.0, 200.0, 10.0, 0.0));
        assert_eq!(
            (g.sigma_threshold, g.lambda_max),
            (ClikGains::default().sigma_threshold, ClikGains::default().lambda_max)
        );
        let partial = Gains::from_toml("[clik]\nko = 400\n").unwrap().clik();
        assert_eq!(partial, ClikGains { ko: 400.0, ..ClikGains::default() });
        for (bad, needle) in [
            ("[clik]\nkp = 0\n", "clik.kp"),
            ("[clik]\nkw = -1\n", "clik.kw"),
            ("[clik]\nkappa = -0.5\n", "clik.kappa"),
            ("[clik]\nkp = nan\n", "clik.kp"),
            ("[clik]\nk_p = 1\n", "k_p"),
        ] {
            let e = Gains::from_toml(bad).unwrap_err();
            assert!(e.to_string().contains(needle), "{bad:?}: {e}");
        }
    }

    #[test]
    fn kkf_velocity_filter_sets_the_filters_lag_and_needs_the_filter() {
        use crate::control::elastic::{Derivatives, ElasticLaw};
        let toml = "[elastic]\nobserver = \"kkf\"\nkkf_c = 3000\nkkf_velocity_filter_hz = 200\n";
        let (_, d) = Gains::from_toml(toml).unwrap().elastic(ElasticLaw::Idpb, 2, 1e-3).unwrap();
        let Derivatives::Kkf(k) = d else { panic!("{d:?}") };
        assert!((k.velocity_lag - 1.0 / (2.0 * std::f64::consts::PI * 200.0)).abs() < 1e-15, "{k:?}");
        assert_eq!(k.c, 3000.0);
        let (_, d) =
            Gains::from_toml("[elastic]\nobserver = \"kkf\"\n").unwrap().elastic(ElasticLaw::Idpb, 2, 1e-3).unwrap();
        let Derivatives::Kkf(k) = d else { panic!("{d:?}") };
        assert_eq!(k.velocity_lag, 0.0, "absent: the thesis's filter");
        let e =
            Gains::from_toml("[elastic]\nkkf_velocity_filter_hz = 200\n").unwrap().elastic(ElasticLaw::Idpb, 2, 1e-3);
        assert!(e.unwrap_err().contains("set observer = \"kkf\""));
        for bad in ["0", "-200", "nan"] {
            let e = Gains::from_toml(&format!("[elastic]\nobserver = \"kkf\"\nkkf_velocity_filter_hz = {bad}\n"));
            assert!(e.unwrap_err().to_string().contains("elastic.kkf_velocity_filter_hz"), "{bad}");
        }
    }
}
