//! Chapter 4's experiments: the elastic-joint trackers on §4.7.1's planar test beds (Figs.
//! 4.2–4.4, [`crate::scenario::elastic`]) and on the emulated elastic-joint arms tum2r and mixed7
//! (Figs. 4.6–4.13, Tab. 4.3, through `modrob run` and `modrob check-model`).

use super::{Experiment, Outcome};

fn pending(_: &super::Ctx) -> Result<Outcome, String> {
    Ok(Outcome::not_reproduced("not wired into `modrob reproduce` yet; `modrob scenario e2r|e6r` runs the test bed"))
}

/// The chapter's experiments in the thesis's order.
pub fn experiments() -> Vec<Experiment> {
    let e = |id, title, claim, cost_s| Experiment { id, title, claim, cost_s, run: pending };
    vec![
        e(
            "fig4.2",
            "ID vs combined ID/PB, 2R elastic arm, 0 / 5 / 10 % mass mismatch",
            "Combined ID/PB tracks far better than ID as the second link's mass mismatch grows.",
            10.0,
        ),
        e(
            "fig4.3",
            "Effect of Λ on combined ID/PB, 2R, 10 % mismatch",
            "A larger Λ reduces the tracking error of combined ID/PB.",
            10.0,
        ),
        e(
            "fig4.4",
            "Effect of the observer, 2R and 6R, 10 % mismatch, noise, KKF c = 20 / 16",
            "With noise and the kinematic Kalman filter, combined ID/PB stays accurate on both arms while ID degrades.",
            20.0,
        ),
        e(
            "fig4.6",
            "Model matching, 2R elastic assemblies (a) and (b)",
            "The automatically generated elastic-joint model matches the measured torques.",
            10.0,
        ),
        e(
            "fig4.7",
            "ID vs combined ID/PB on the 2R arm, with and without payload",
            "Both controllers track acceptably, also with an unmodelled payload.",
            15.0,
        ),
        e(
            "tab4.3",
            "Execution time of the elastic controllers (2R)",
            "No significant computational effort is required for either controller.",
            5.0,
        ),
        e(
            "fig4.9",
            "Model accuracy on the mixed arm, closed-loop test",
            "The generated model predicts the measured torques of the mixed rigid/elastic arm.",
            15.0,
        ),
        e(
            "fig4.10",
            "Acceleration and jerk estimation, axis 2",
            "The estimated acceleration and jerk follow the true ones.",
            10.0,
        ),
        e(
            "fig4.11",
            "Fast trajectory on the mixed arm",
            "The controllers track the fast trajectory despite saturation of joint 1's current.",
            15.0,
        ),
        e(
            "fig4.12",
            "Different payloads on the mixed arm",
            "Tracking stays acceptable for the different payloads.",
            15.0,
        ),
        e(
            "fig4.13",
            "Sawing motion with online reduction of Λ by 25 % / 50 %",
            "Reducing Λ online during motion keeps tracking stable.",
            15.0,
        ),
    ]
}
