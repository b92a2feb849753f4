//! Chapter 3's experiments: the robust controllers on §3.5's two-link test bed (Figs. 3.6–3.9,
//! 3.14, [`crate::scenario::robust`]) and on the emulated arm with an unmodelled payload (Figs.
//! 3.10–3.13, through `modrob run`).

use super::{Experiment, Outcome};

fn pending(_: &super::Ctx) -> Result<Outcome, String> {
    Ok(Outcome::not_reproduced("not wired into `modrob reproduce` yet; `modrob scenario` runs the test bed"))
}

/// The chapter's experiments in the thesis's order.
pub fn experiments() -> Vec<Experiment> {
    vec![
        Experiment {
            id: "fig3.6",
            title: "IA-ID vs CR vs ID, scenario 1 (no sampling)",
            claim: "Both robust controllers keep ‖e‖ within the 0.01 rad bound that nominal ID exceeds.",
            cost_s: 10.0,
            run: pending,
        },
        Experiment {
            id: "fig3.7",
            title: "IA-ID vs CR vs ID, scenario 2 (1 ms sampling, velocity noise)",
            claim: "With sampling and noise both robust controllers still track, but CR is far more conservative (larger, noisier command) than IA-ID.",
            cost_s: 5.0,
            run: pending,
        },
        Experiment {
            id: "fig3.8",
            title: "IA-PB vs r-α tracker, scenario 3 (0.1 ms sampling, input disturbance)",
            claim: "IA-PB reaches the prescribed tracking bound ε under the input disturbance, as the r-α tracker does.",
            cost_s: 10.0,
            run: pending,
        },
        Experiment {
            id: "fig3.9",
            title: "IA-PB vs r-α tracker, scenario 4 (1 ms sampling, disturbance, noise)",
            claim: "With sampling, disturbance and noise IA-PB still approaches ε with a smoother command than the r-α tracker.",
            cost_s: 5.0,
            run: pending,
        },
        Experiment {
            id: "fig3.10",
            title: "IA-ID vs ID on the arm, 0.5 kg unmodelled payload",
            claim: "IA-ID tracks better than nominal ID with an unmodelled 0.5 kg payload, and [Φ] bounds the perturbation online.",
            cost_s: 20.0,
            run: pending,
        },
        Experiment {
            id: "fig3.11",
            title: "IA-ID vs ID on the arm, 1 kg unmodelled payload",
            claim: "IA-ID tracks better than nominal ID with an unmodelled 1 kg payload.",
            cost_s: 20.0,
            run: pending,
        },
        Experiment {
            id: "fig3.12",
            title: "IA-PB on the arm, 0.5 and 1 kg payload, initial conditions IC1",
            claim: "IA-PB approaches the desired robust performance for both payloads, better than the IA-ID variant.",
            cost_s: 20.0,
            run: pending,
        },
        Experiment {
            id: "fig3.13",
            title: "IA-PB on the arm, 0.5 and 1 kg payload, initial conditions IC2",
            claim: "IA-PB approaches the desired robust performance for both payloads from IC2 as well.",
            cost_s: 20.0,
            run: pending,
        },
        Experiment {
            id: "fig3.14",
            title: "IA-PB naive vs safe-stopped integral action, 1 kg, 10× IC2",
            claim: "Naively integrated κ(t), φ(t) lead to severe chattering; stopping the integral actions avoids it.",
            cost_s: 10.0,
            run: pending,
        },
        Experiment {
            id: "timing3.6",
            title: "IA controller execution time (§3.6)",
            claim: "The IA controller's command takes about 2·10⁻⁵ s per cycle.",
            cost_s: 5.0,
            run: pending,
        },
    ]
}
