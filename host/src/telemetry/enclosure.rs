//! The IA laws' \[Φ\] of a run checked against a known truth (thesis §3.4.1, Figs. 3.6–3.13:
//! \[Φ\] with the true perturbation w inside it).
//!
//! Every sample of an IA law carries its \[Φ\] and the arguments it was evaluated at
//! ([`crate::control::PhiRecord`]). Given the plant's true model, [`perturbation`] evaluates
//! w = NEA*(…, Δ_truth) − NEA*(…, Δ₀) − s at those arguments ([`PhiRecord::perturbation`]) and
//! [`EnclosureCheck::add`] counts the cycles with \[Φ\] ∋ w, one sample at a time: `modrob run`
//! feeds it from its telemetry sink, so that a long run needs no stored samples (two NEA* per
//! cycle, no allocation; only on the in-process emulator, whose clock is virtual). On the
//! emulator the truth is the plant's own parameters (`sim::plant::true_modules`: the reality gap
//! and the payload), synthesized by the host's Alg. 1 like any records — so this check shares the
//! synthesis with the controller; the plant, built from the module chain, is what catches a
//! synthesis error (`tests/tests/builtin_assemblies.rs`).

use super::Sample;
use crate::control::PhiRecord;
use crate::dynamics::DynModel;
use crate::model::MAX_DOF;

/// Counts of the cycles whose \[Φ\] contained w ([`EnclosureCheck::add`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnclosureCheck {
    /// Samples that carried a \[Φ\] for the models' joints.
    pub samples: u64,
    /// Of those, the ones whose \[Φ\] contained w in every component.
    pub inside: u64,
    /// How far w lay outside \[Φ\] at worst, N·m (0 when always inside).
    pub max_excess_nm: f64,
}

impl EnclosureCheck {
    /// Adds sample `s` (nothing when it carries no \[Φ\] for these models); returns its w.
    pub fn add(&mut self, s: &Sample, truth: &DynModel, nominal: &DynModel) -> Option<[f64; MAX_DOF]> {
        let (w, rec) = perturbation(s, truth, nominal)?;
        let excess = rec.excess(&w[..s.n]);
        self.samples += 1;
        self.inside += (excess == 0.0) as u64;
        self.max_excess_nm = self.max_excess_nm.max(excess);
        Some(w)
    }

    /// `inside / samples` (1 for no sample: nothing was violated).
    pub fn rate(&self) -> f64 {
        if self.samples == 0 {
            1.0
        } else {
            self.inside as f64 / self.samples as f64
        }
    }
}

/// w of sample `s` (entries ≥ N are NaN) and its record, when `s` carries a \[Φ\] and the two
/// models have the sample's N joints (`nominal` is the model \[Φ\] is relative to:
/// [`crate::control::JointController::phi_model`]).
pub fn perturbation<'a>(
    s: &'a Sample,
    truth: &DynModel,
    nominal: &DynModel,
) -> Option<([f64; MAX_DOF], &'a PhiRecord)> {
    let rec = s.phi.as_ref()?;
    let n = s.n;
    if truth.dof() != n || nominal.dof() != n {
        return None;
    }
    let mut w = [f64::NAN; MAX_DOF];
    rec.perturbation(truth, nominal, &mut w[..n]);
    Some((w, rec))
}

/// w per sample, aligned with `samples` (NaN rows where a sample carries no \[Φ\]): what
/// `--plot` draws inside \[Φ\].
pub fn perturbations(samples: &[Sample], truth: &DynModel, nominal: &DynModel) -> Vec<[f64; MAX_DOF]> {
    samples.iter().map(|s| perturbation(s, truth, nominal).map_or([f64::NAN; MAX_DOF], |(w, _)| w)).collect()
}
