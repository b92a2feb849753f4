//! The simulation test bed of thesis §3.5 (`modrob scenario`): the predictions of §3.5.3 for the
//! scenarios of Tab. 3.3 on the two-link arm, with the scenario default gains. Each figure the
//! tests guard was measured by `cargo run --release --bin modrob -- scenario SCENARIO
//! --controller C --json` on 2026-12-17 (truth at the upper corner of [Δ], seed 1, plant RK4 at
//! 1e-4 s) and is kept as a constant next to its test; thresholds are the thesis's claims
//! (ε = 1e-2, factors of §3.5.3), which the measured figures meet with the stated margins.
#![cfg(feature = "emulator")]

use modrob::scenario::{run, ScenarioController as C, ScenarioId as S, ScenarioReport, ScenarioSpec};

fn go(s: S, c: C) -> ScenarioReport {
    let (r, _) = run(&ScenarioSpec::new(s, c)).expect("scenario runs");
    assert!(r.tracking.diverged_at_s.is_none(), "{s:?} {c:?} diverged: {r:?}");
    r
}

/// Measured max‖e‖ (t ≥ 2 s): ID S1 1.303e-2, IA-ID S1 6.47e-3, IA-ID S2 8.62e-3 rad.
#[test]
fn nominal_id_misses_1e_2_and_ia_id_meets_it_in_s1_and_s2_with_enclosure_rate_1() {
    let id = go(S::S1, C::Id);
    assert!(id.tracking.max_err_rad > 1e-2, "nominal ID meets 1e-2 in S1: {}", id.tracking.max_err_rad);
    for s in [S::S1, S::S2] {
        let r = go(s, C::IaId);
        assert!(r.tracking.max_err_rad < 1e-2, "IA-ID {s:?}: {}", r.tracking.max_err_rad);
        assert_eq!(r.tracking.enclosure_rate, Some(1.0), "IA-ID {s:?}: [Φ] missed w");
        let ratio = r.tracking.enclosure_width_ratio.unwrap();
        // Measured 1.0000000006 (tight form: the exact range).
        assert!((1.0 - 1e-6..1.05).contains(&ratio), "IA-ID {s:?}: width ratio {ratio}");
    }
}

/// Measured: IA-PB S3 max 9.42e-3, t_enter 1.39 s, HF share 2.9e-5; S4 9.43e-3, 1.39 s, 5.4e-3.
#[test]
fn ia_pb_meets_epsilon_in_s3_and_s4_within_6_s_without_chattering() {
    for s in [S::S3, S::S4] {
        let r = go(s, C::IaPb);
        assert!(r.tracking.max_err_rad < 1e-2, "IA-PB {s:?}: {}", r.tracking.max_err_rad);
        let t = r.tracking.t_enter_s.expect("IA-PB enters ε");
        // The issue asks ≤ 6 s; the guard is 3× the measured 1.39 s.
        assert!(t <= 3.0 * 1.39, "IA-PB {s:?}: t_enter {t}");
        assert!(r.tracking.hf_power_frac < 1e-2, "IA-PB {s:?}: HF share {}", r.tracking.hf_power_frac);
        assert_eq!(r.tracking.enclosure_rate, Some(1.0), "IA-PB {s:?}: [Φ] missed w");
    }
}

/// Measured: CR S1 7.82e-3, S2 8.29e-3 rad with total variation 2.36e5 N·m/s in S2, where IA-ID
/// has 5.95e3 (40× lower; the thesis's claim is ≥ 5×).
#[test]
fn cr_meets_1e_2_in_s1_and_s2_and_ia_id_commands_at_least_5x_smoother_in_s2() {
    for s in [S::S1, S::S2] {
        let r = go(s, C::Cr);
        assert!(r.tracking.max_err_rad < 1e-2, "CR {s:?}: {}", r.tracking.max_err_rad);
    }
    let (cr, ia) = (go(S::S2, C::Cr), go(S::S2, C::IaId));
    // The thesis claims ≥ 5×; the guard is the measured 40× / 3.
    assert!(
        cr.tracking.tv_u_per_s >= 40.0 / 3.0 * ia.tracking.tv_u_per_s,
        "CR tv {} vs IA-ID {}",
        cr.tracking.tv_u_per_s,
        ia.tracking.tv_u_per_s
    );
}

/// Measured: r-α S4 max 0.107 rad, HF share 0.858.
#[test]
fn r_alpha_chatters_and_misses_epsilon_in_s4() {
    let r = go(S::S4, C::Ra);
    assert!(r.tracking.hf_power_frac > 0.5, "r-α S4 HF share {}", r.tracking.hf_power_frac);
    assert!(r.tracking.max_err_rad > 1e-2, "r-α S4 meets ε: {}", r.tracking.max_err_rad);
    assert!(r.tracking.enclosure_rate.is_none() && r.tracking.enclosure_width_ratio.is_none());
}
