//! The IA laws' \[Φ\] of a run checked against a known truth, off the cyclic path (thesis
//! §3.4.1, Figs. 3.6–3.13: \[Φ\] with the true perturbation w inside it).
//!
//! Every sample of an IA law carries its \[Φ\] and the arguments it was evaluated at
//! ([`crate::control::PhiRecord`]). Given the plant's true model, [`check`] evaluates
//! w = NEA*(…, Δ_truth) − NEA*(…, Δ₀) − s at those arguments ([`PhiRecord::perturbation`]) and
//! counts the cycles with \[Φ\] ∋ w. On the emulator the truth is the plant's own parameters
//! (`sim::plant::true_modules`: the reality gap and the payload), synthesized by the host's
//! Alg. 1 like any records — so this check shares the synthesis with the controller; the plant,
//! built from the module chain, is what catches a synthesis error (`tests/builtin_assemblies.rs`).

use super::Sample;
use crate::control::PhiRecord;
use crate::dynamics::DynModel;
use crate::model::MAX_DOF;

/// The result of [`check`].
#[derive(Clone, Debug, PartialEq)]
pub struct EnclosureCheck {
    /// Samples that carry a \[Φ\].
    pub samples: u64,
    /// Of those, the ones whose \[Φ\] contained w in every component.
    pub inside: u64,
    /// How far w lay outside \[Φ\] at worst, N·m (0 when always inside).
    pub max_excess_nm: f64,
    /// w per sample, aligned with the samples, N·m (N); NaN for samples without \[Φ\].
    pub w: Vec<[f64; MAX_DOF]>,
}

impl EnclosureCheck {
    /// `inside / samples` (1 for no sample: nothing was violated).
    pub fn rate(&self) -> f64 {
        if self.samples == 0 {
            1.0
        } else {
            self.inside as f64 / self.samples as f64
        }
    }
}

/// Checks every sample's \[Φ\] against `truth`, with `nominal` the controller's model (the one
/// \[Φ\] is relative to: [`crate::control::JointController::phi_model`]). `None` when no sample
/// carries a \[Φ\], or when the models' joint counts differ from the samples' (a re-assembled
/// chain).
pub fn check(samples: &[Sample], truth: &DynModel, nominal: &DynModel) -> Option<EnclosureCheck> {
    let n = nominal.dof();
    if truth.dof() != n {
        return None;
    }
    let mut out = EnclosureCheck { samples: 0, inside: 0, max_excess_nm: 0.0, w: Vec::with_capacity(samples.len()) };
    for s in samples {
        let mut w = [f64::NAN; MAX_DOF];
        match &s.phi {
            Some(rec) if s.n == n => {
                let rec: &PhiRecord = rec;
                rec.perturbation(truth, nominal, &mut w[..n]);
                let excess = rec.excess(&w[..n]);
                out.samples += 1;
                out.inside += (excess == 0.0) as u64;
                out.max_excess_nm = out.max_excess_nm.max(excess);
            }
            Some(_) => return None,
            None => {}
        }
        out.w.push(w);
    }
    (out.samples > 0).then_some(out)
}
