//! Chapter 4's experiments: the elastic-joint trackers on §4.7.1's planar test beds (Figs.
//! 4.2–4.4, [`crate::scenario::elastic`]) and on the emulated elastic-joint arms tum2r and mixed7
//! (Figs. 4.6–4.13, Tab. 4.3, through `modrob run` and the model check of `modrob check-model`).
//!
//! The test-bed runs are cheap (< 0.5 s each); `--quick` runs the first 3 s of the reference.
//! `mixed7` runs at 1 kHz: its 7 elastic joints fit that cycle on the emulated CAN FD bus (one
//! 16-byte frame each), and at 500 Hz ffwd-ID/PB and the reduced PD lose the arm at once
//! (`MIXED_RATE_HZ` in `arm.rs`, with the measurement).

use super::{err_norm, run_command, tau_norm, time_panel, Ctx, Experiment, Outcome, Verdict};
use crate::cli::run_cmd::{Finished, RunArgs};
use crate::control::elastic::kkf::KkfNoise;
use crate::control::elastic::ElasticLaw;
use crate::control::factory::ControllerKind;
use crate::control::gains::Gains;
use crate::coordinator::bus::BusSpec;
use crate::model::catalog;
use crate::scenario::elastic::{
    run as run_elastic, ElasticScenarioId as E, ElasticScenarioReport, ElasticScenarioSpec, ElasticScenarioTrace,
};
use crate::telemetry::plot::PanelSpec;
use serde_json::json;
use std::rc::Rc;

/// The chapter's experiments in the thesis's order.
pub fn experiments() -> Vec<Experiment> {
    let e = |id, title, claim, cost_s, run| Experiment { id, title, claim, cost_s, run };
    vec![
        e(
            "fig4.2",
            "ID vs combined ID/PB, 2R elastic arm, 0 / 5 / 10 % mass mismatch",
            "Combined ID/PB tracks far better than ID as the second link's mass mismatch grows.",
            0.7,
            fig4_2,
        ),
        e(
            "fig4.3",
            "Effect of Λ on combined ID/PB, 2R, 10 % mismatch",
            "A larger Λ reduces the tracking error of combined ID/PB.",
            0.4,
            fig4_3,
        ),
        e(
            "fig4.4",
            "Effect of the observer, 2R and 6R, 10 % mismatch, noise, KKF c = 20 / 16",
            "With noise and the kinematic Kalman filter, combined ID/PB stays accurate on both arms while ID degrades.",
            3.0,
            fig4_4,
        ),
        e(
            "fig4.6",
            "Model matching, 2R elastic assemblies (a) and (b)",
            "The automatically generated elastic-joint model matches the measured torques.",
            2.1,
            fig4_6,
        ),
        e(
            "fig4.7",
            "ID vs combined ID/PB on the 2R arm, with and without payload",
            "Both controllers track acceptably, also with an unmodelled payload.",
            1.2,
            fig4_7,
        ),
        e(
            "tab4.3",
            "Execution time of the elastic controllers (2R)",
            "No significant computational effort is required for either controller.",
            1.3,
            tab4_3,
        ),
        e(
            "fig4.9",
            "Model accuracy on the mixed arm, closed-loop test",
            "The generated model predicts the measured torques of the mixed rigid/elastic arm.",
            2.2,
            fig4_9,
        ),
        e(
            "fig4.10",
            "Acceleration and jerk estimation, axis 2",
            "The estimated acceleration and jerk follow the true ones.",
            0.3,
            fig4_10,
        ),
        e(
            "fig4.11",
            "Fast trajectory on the mixed arm",
            "The controllers track the fast trajectory despite saturation of joint 1's current.",
            1.5,
            fig4_11,
        ),
        e(
            "fig4.12",
            "Different payloads on the mixed arm",
            "Tracking stays acceptable for the different payloads.",
            3.4,
            fig4_12,
        ),
        e(
            "fig4.13",
            "Sawing motion with online reduction of Λ by 25 % / 50 %",
            "Reducing Λ online during motion keeps tracking stable.",
            0.7,
            fig4_13,
        ),
    ]
}

// ---------------------------------------------------------------------------------------------
// The bus-free test bed (§4.7.1)

mod arm;
mod bed;
use arm::*;
use bed::*;
