//! The controller factory: turns a spec (which controller, the gains file, the friction guess)
//! into a boxed [`JointController`] for the synthesized model of an assembly. The run loop calls
//! it once per assembly and never knows which controller it runs.

use super::gains::Gains;
use super::{
    DecentralizedPid, FrictionGuess, IdGains, InverseDynamics, JointController, PassivityBased, PassivityBasedAfc,
    PbGains, PidDesign,
};
use crate::model::Model;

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
}

impl ControllerKind {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Id => "id",
            ControllerKind::Pb => "pb",
            ControllerKind::Pbafc => "pbafc",
            ControllerKind::Pid => "pid",
        }
    }
}

/// Builds the controller `kind` for `model` (gains from `gains`, else the defaults).
pub fn make_controller(
    kind: ControllerKind,
    model: &Model,
    gains: &Gains,
    guess: FrictionGuess,
) -> Box<dyn JointController + Send> {
    let n = model.dof();
    let pb = || {
        let d = PbGains::default_for(n);
        match (gains.pb.k, gains.pb.weighted) {
            (None, None) => d,
            (k, w) => PbGains::scaled(n, k.unwrap_or(42.0), w.unwrap_or(true)),
        }
    };
    match kind {
        ControllerKind::Id => {
            let d = IdGains::default();
            let g = IdGains {
                omega_n: gains.id.omega_n.unwrap_or(d.omega_n),
                zeta: gains.id.zeta.unwrap_or(d.zeta),
                ki: gains.id.ki.unwrap_or(d.ki),
            };
            Box::new(InverseDynamics::new(&with_friction(model, guess), g))
        }
        ControllerKind::Pb => Box::new(PassivityBased::new(model, pb(), guess)),
        ControllerKind::Pbafc => {
            let c = PassivityBasedAfc::new(model, pb(), guess);
            Box::new(c.with_k_beta(gains.pbafc.k_viscous.unwrap_or(1.0), gains.pbafc.k_coulomb.unwrap_or(1.0)))
        }
        ControllerKind::Pid => {
            let d = PidDesign::default();
            let g = PidDesign {
                omega_n: gains.pid.omega_n.unwrap_or(d.omega_n),
                zeta: gains.pid.zeta.unwrap_or(d.zeta),
                integral_ratio: gains.pid.integral_ratio.unwrap_or(d.integral_ratio),
            };
            Box::new(DecentralizedPid::new(&with_friction(model, guess), g))
        }
    }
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
