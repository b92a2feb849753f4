//! The controller factory: turns a spec (which controller, the gains file, the friction guess)
//! into a boxed [`JointController`] for the synthesized model of an assembly. The run loop calls
//! it once per assembly and never knows which controller it runs.

use super::elastic::{ElasticController, ElasticLaw};
use super::gains::Gains;
use super::uncertainty::{estimate_cr_bounds, estimate_ra_bounds, SampleSpace};
use super::{
    ClassicalRobust, CrGains, DecentralizedPid, FrictionGuess, IaId, IaIdGains, IaPb, IaPbGains, IdGains,
    InverseDynamics, JointController, PassivityBased, PassivityBasedAfc, PbGains, PidDesign, RAlphaGains,
    RAlphaTracker,
};
use crate::dynamics::DynModel;
use crate::model::Model;

/// `$base` with every field that the gains-file `$section` sets (`field <- key`) replaced: the
/// one place where a gains file's optional keys meet a controller's defaults.
macro_rules! overlay {
    ($base:expr, $section:expr, { $($field:ident <- $key:ident),* $(,)? }) => {{
        let mut g = $base;
        let s = &$section;
        $( if let Some(v) = s.$key { g.$field = v; } )*
        g
    }};
}

/// Which joint-space controller (the CLI's `--controller`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// Inverse dynamics, eq. 2.31.
    Id,
    /// Passivity-based, eq. 2.35.
    Pb,
    /// Passivity-based with adaptive friction compensation, eqs. 2.37–2.39.
    Pbafc,
    /// Decentralized PID with feedforward (§2.6.4 baseline).
    Pid,
    /// Interval-arithmetic inverse dynamics, eqs. 3.3–3.21 (needs the records' bounds).
    #[value(name = "ia-id")]
    #[serde(rename = "ia-id")]
    IaId,
    /// Interval-arithmetic passivity-based, eqs. 3.22–3.40 (needs the records' bounds).
    #[value(name = "ia-pb")]
    #[serde(rename = "ia-pb")]
    IaPb,
    /// Classical robust control, eq. 3.45 (its bounds estimated by sampling the parameter bounds).
    Cr,
    /// r-α tracker of Zenieh and Corless, §3.5.2 (its bounds estimated by sampling the parameter bounds).
    Ra,
    /// Elastic joints: motor-side PD with constant gravity compensation, eq. 4.3.
    #[value(name = "reg-pd")]
    #[serde(rename = "reg-pd")]
    RegPd,
    /// Elastic joints: motor-side PD with online gravity compensation, eq. 4.5.
    #[value(name = "reg-pd-gravity")]
    #[serde(rename = "reg-pd-gravity")]
    RegPdGravity,
    /// Elastic joints: feedforward/feedback tracking, eqs. 4.6–4.10.
    #[value(name = "ffwd-fbk")]
    #[serde(rename = "ffwd-fbk")]
    FfwdFbk,
    /// Elastic joints: inverse-dynamics tracking, eqs. 4.11–4.16 (EJNEA).
    Eid,
    /// Elastic joints: passivity-based tracking, eqs. 4.19–4.28.
    Epb,
    /// Elastic joints: combined ID/PB, eqs. 4.31–4.36 / 4.40.
    Idpb,
    /// Elastic joints: combined feedforward-ID/PB, eqs. 4.37 / 4.41.
    #[value(name = "ffwd-idpb")]
    #[serde(rename = "ffwd-idpb")]
    FfwdIdpb,
    /// Elastic joints: the model-free reduced PD of §4.8.2.
    Epd,
}

impl ControllerKind {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Id => "id",
            ControllerKind::Pb => "pb",
            ControllerKind::Pbafc => "pbafc",
            ControllerKind::Pid => "pid",
            ControllerKind::IaId => "ia-id",
            ControllerKind::IaPb => "ia-pb",
            ControllerKind::Cr => "cr",
            ControllerKind::Ra => "ra",
            k => k.elastic_law().map_or("?", ElasticLaw::name),
        }
    }
    /// The ch. 4 law, for the elastic-joint controllers.
    pub fn elastic_law(self) -> Option<ElasticLaw> {
        Some(match self {
            ControllerKind::RegPd => ElasticLaw::RegPd,
            ControllerKind::RegPdGravity => ElasticLaw::RegPdGravity,
            ControllerKind::FfwdFbk => ElasticLaw::FfwdFbk,
            ControllerKind::Eid => ElasticLaw::Eid,
            ControllerKind::Epb => ElasticLaw::Epb,
            ControllerKind::Idpb => ElasticLaw::Idpb,
            ControllerKind::FfwdIdpb => ElasticLaw::FfwdIdpb,
            ControllerKind::Epd => ElasticLaw::Epd,
            _ => return None,
        })
    }
}

/// Samples of \[Δ\] × joint space for the offline bounds of `cr` and `ra` (§3.5.1: 10⁵).
pub const BOUND_SAMPLES: usize = 100_000;
/// Seed of those samples.
pub const BOUND_SEED: u64 = 1;

/// Builds the controller `kind` for `model` (gains from `gains`, else the defaults) running every
/// `dt` s. Errors when an interval-arithmetic controller is asked for on a model without bounds
/// \[Δ\], the sampled bounds admit no classical robust law, an elastic-joint law is asked for on
/// an assembly without elastic joints, or a rigid-joint law on one with elastic joints.
pub fn make_controller(
    kind: ControllerKind,
    model: &Model,
    gains: &Gains,
    guess: FrictionGuess,
    dt: f64,
) -> Result<Box<dyn JointController + Send>, String> {
    let elastic: Vec<usize> = (0..model.dof()).filter(|&i| model.links[i].elastic.is_some()).collect();
    if kind.elastic_law().is_none() && !elastic.is_empty() {
        return Err(format!(
            "--controller {}: joints {:?} (0-based) are elastic (their records carry a stiffness K); a rigid-joint law would ignore the springs — use reg-pd, reg-pd-gravity, ffwd-fbk, eid, epb, idpb, ffwd-idpb or epd",
            kind.name(),
            elastic
        ));
    }
    let no_bounds = |name: &str| {
        format!(
            "--controller {name} needs parameter bounds [Δ] in the module records (Tab. 3.1); this assembly has none"
        )
    };
    // A copy of the model with the friction guess, refused when it has no bounds [Δ].
    let bounded = |name: &str| {
        let m = with_friction(model, guess);
        if m.bounds.is_none() {
            Err(no_bounds(name))
        } else {
            Ok(m)
        }
    };
    let n = model.dof();
    let pb = || {
        let d = PbGains::default_for(n);
        match (gains.pb.k, gains.pb.weighted) {
            (None, None) => d,
            (k, w) => PbGains::scaled(n, k.unwrap_or(42.0), w.unwrap_or(true)),
        }
    };
    Ok(match kind {
        ControllerKind::Id => {
            let g = overlay!(IdGains::default(), gains.id, { omega_n <- omega_n, zeta <- zeta, ki <- ki });
            Box::new(InverseDynamics::new(&with_friction(model, guess), g))
        }
        ControllerKind::Pb => Box::new(PassivityBased::new(model, pb(), guess)),
        ControllerKind::Pbafc => {
            let c = PassivityBasedAfc::new(model, pb(), guess);
            Box::new(c.with_k_beta(gains.pbafc.k_viscous.unwrap_or(1.0), gains.pbafc.k_coulomb.unwrap_or(1.0)))
        }
        ControllerKind::Pid => {
            let g = overlay!(PidDesign::default(), gains.pid, { omega_n <- omega_n, zeta <- zeta, integral_ratio <- integral_ratio });
            Box::new(DecentralizedPid::new(&with_friction(model, guess), g))
        }
        ControllerKind::IaId => {
            let g = overlay!(IaIdGains::default(), gains.ia_id, {
                omega_n <- omega_n, zeta <- zeta, kappa_p <- kappa_p, q <- q, disturbance <- disturbance
            });
            Box::new(IaId::new(&with_friction(model, guess), g).map_err(|_| no_bounds("ia-id"))?)
        }
        ControllerKind::IaPb => {
            let g = overlay!(IaPbGains::default(), gains.ia_pb, {
                epsilon <- epsilon, kappa_p <- kappa_p, kappa_i <- kappa_i, phi_p <- phi_p, phi_i <- phi_i,
                kr <- kr, mode <- integral
            });
            Box::new(IaPb::new(&with_friction(model, guess), g).map_err(|_| no_bounds("ia-pb"))?)
        }
        ControllerKind::Cr => {
            let m = bounded("cr")?;
            let g = overlay!(CrGains::default(), gains.cr, {
                omega_n <- omega_n, zeta <- zeta, q_diag <- q, delta <- delta, beta_d <- disturbance
            });
            let b = estimate_cr_bounds(
                &DynModel::new(&m),
                &SampleSpace::thesis(m.dof()),
                gains.cr.q_m.unwrap_or(10.0),
                BOUND_SAMPLES,
                BOUND_SEED,
            );
            if !(0.0..1.0).contains(&b.alpha) {
                return Err(format!(
                    "--controller cr: the bounds [Δ] give α_cr = max ‖I − M⁻¹M₀‖ = {} ≥ 1: no classical robust law exists",
                    b.alpha
                ));
            }
            Box::new(ClassicalRobust::new(&m, g, b))
        }
        ControllerKind::RegPd
        | ControllerKind::RegPdGravity
        | ControllerKind::FfwdFbk
        | ControllerKind::Eid
        | ControllerKind::Epb
        | ControllerKind::Idpb
        | ControllerKind::FfwdIdpb
        | ControllerKind::Epd => {
            let law = kind.elastic_law().ok_or("not an elastic law")?;
            let (g, d) = gains.elastic(law, n, dt).map_err(|e| format!("--gains: {e}"))?;
            let c = ElasticController::new(&with_friction(model, guess), law, g, d)
                .map_err(|e| format!("--controller {}: {e}", kind.name()))?;
            Box::new(c)
        }
        ControllerKind::Ra => {
            let m = bounded("ra")?;
            let g = overlay!(RAlphaGains::default(), gains.ra, {
                r <- r, alpha <- alpha, lambda <- lambda, q <- q, delta <- delta
            });
            let b = estimate_ra_bounds(
                &DynModel::new(&m),
                &SampleSpace::thesis(m.dof()),
                gains.ra.disturbance.unwrap_or(0.0),
                BOUND_SAMPLES,
                BOUND_SEED,
            );
            Box::new(RAlphaTracker::new(&m, g, b))
        }
    })
}

/// `model` with its drive friction per `guess` (zeroed for [`FrictionGuess::Zero`]).
fn with_friction(model: &Model, guess: FrictionGuess) -> Model {
    let mut m = model.clone();
    if guess == FrictionGuess::Zero {
        for l in &mut m.links {
            l.drive.viscous = 0.0;
            l.drive.coulomb = 0.0;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::catalog::load_assembly;
    use crate::model::synthesis::synthesize;

    fn model(name: &str) -> Model {
        synthesize(&load_assembly(name, None).unwrap().modules).unwrap().model
    }

    #[test]
    fn refusals_name_what_is_missing() {
        let g = Gains::default();
        let mut m = model("planar2");
        m.bounds = None;
        for k in [ControllerKind::IaId, ControllerKind::IaPb, ControllerKind::Cr, ControllerKind::Ra] {
            let e = make_controller(k, &m, &g, FrictionGuess::Nominal, 1e-3).err().unwrap();
            assert!(e.contains("needs parameter bounds"), "{k:?}: {e}");
        }
        let e = make_controller(ControllerKind::Pb, &model("tum2r/A"), &g, FrictionGuess::Nominal, 1e-3).err().unwrap();
        assert!(e.contains("joints [0, 1] (0-based) are elastic"), "{e}");
        let e = make_controller(ControllerKind::Idpb, &model("lwa4p"), &g, FrictionGuess::Nominal, 1e-3).err().unwrap();
        assert!(e.contains("--controller idpb: no joint of the assembly is elastic"), "{e}");
    }

    #[test]
    fn every_elastic_law_builds_on_a_mixed_arm_and_takes_its_gains_section() {
        let mut m = model("lwa4p");
        for l in m.links.iter_mut().take(4) {
            l.elastic = Some(protocol::Elasticity { stiffness: 6000.0, link_damping: 0.0 });
        }
        for k in [
            ControllerKind::RegPd,
            ControllerKind::RegPdGravity,
            ControllerKind::FfwdFbk,
            ControllerKind::Eid,
            ControllerKind::Epb,
            ControllerKind::Idpb,
            ControllerKind::FfwdIdpb,
            ControllerKind::Epd,
        ] {
            assert!(make_controller(k, &m, &Gains::default(), FrictionGuess::Nominal, 1e-3).is_ok(), "{k:?}");
        }
        let g = Gains::from_toml("[idpb]\nlambda = [1, 2, 3]\n").unwrap();
        let e = make_controller(ControllerKind::Idpb, &m, &g, FrictionGuess::Nominal, 1e-3).err().unwrap();
        assert_eq!(e, "--gains: idpb.lambda: 3 values for 6 joints");
        let g = Gains::from_toml("[elastic]\nkkf_c = 16\n").unwrap();
        let e = make_controller(ControllerKind::Eid, &m, &g, FrictionGuess::Nominal, 1e-3).err().unwrap();
        assert!(e.contains("set observer = \"kkf\""), "{e}");
        let g = Gains::from_toml("[elastic]\nobserver = \"kkf\"\nkkf_c = 16\n[eid]\nk_id = [1e6, 1e5, 1e4, 100]\n")
            .unwrap();
        assert!(make_controller(ControllerKind::Eid, &m, &g, FrictionGuess::Nominal, 1e-3).is_ok());
        assert!(Gains::from_toml("[idpb]\nlamda = 3\n").is_err(), "unknown keys are refused");
    }
}
