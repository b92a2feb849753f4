//! The time grid of the control loop (issue 11, item 3): cycle k is due at t₀ + k·T, an absolute
//! deadline, so lateness never accumulates. A cycle that is not finished by the next grid point is
//! an **overrun**: it is counted, and the loop goes on at the first grid point not yet passed (a
//! late cycle is never made up for by running two back to back). The **period jitter** of a cycle
//! is |measured SYNC time − grid time|, kept in a fixed histogram so that recording it never
//! allocates.
//!
//! t₀ is the time of the first SYNC of a [`crate::coordinator::cyclic::Cyclic`] exchange (one per
//! assembly); every later cycle of that exchange lies on its grid.

/// Resolution and range of the jitter histogram: 1 µs bins up to this many µs; larger values
/// land in the last bin (the exact maximum is kept apart).
pub const JITTER_BINS: usize = 2048;

/// The grid of one exchange.
#[derive(Clone, Debug)]
pub struct Grid {
    period_us: u64,
    t0_us: Option<u64>,
    /// Index of the cycle whose SYNC is due or was sent last.
    k: u64,
    last_sync_us: Option<u64>,
    overruns: u64,
    jitter: Jitter,
}

impl Grid {
    /// A grid of period `period_us` (≥ 1 µs) whose origin is the first SYNC.
    pub fn new(period_us: u64) -> Self {
        Grid { period_us: period_us.max(1), t0_us: None, k: 0, last_sync_us: None, overruns: 0, jitter: Jitter::new() }
    }

    /// The grid time of the current cycle, µs (`None` before the first SYNC).
    pub fn due_us(&self) -> Option<u64> {
        self.t0_us.map(|t0| t0 + self.k * self.period_us)
    }

    /// Records that the SYNC of the current cycle went out at `sent_us` (µs of the bus clock):
    /// its jitter against the grid. Returns the measured time since the previous SYNC, s (the
    /// nominal period for the first one) — the `dt` the controller, the reference and the
    /// telemetry of this cycle get.
    pub fn synced(&mut self, sent_us: u64) -> f64 {
        let due = *self.t0_us.get_or_insert(sent_us) + self.k * self.period_us;
        self.jitter.record(sent_us.abs_diff(due));
        let dt_us = match self.last_sync_us.replace(sent_us) {
            Some(prev) if sent_us > prev => sent_us - prev,
            _ => self.period_us,
        };
        dt_us as f64 * 1e-6
    }

    /// Moves to the next cycle after the current one finished at `now_us` and returns when its
    /// SYNC is due, µs: the next grid point, or — when that has passed already (an overrun,
    /// counted) — the first grid point after `now_us`.
    pub fn advance(&mut self, now_us: u64) -> u64 {
        let Some(t0) = self.t0_us else { return now_us };
        let mut k = self.k + 1;
        if t0 + k * self.period_us < now_us {
            self.overruns += 1;
            k = (now_us - t0).div_ceil(self.period_us);
        }
        self.k = k;
        t0 + k * self.period_us
    }

    /// Cycles that were not finished by the next grid point.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// The jitter of the SYNCs so far.
    pub fn jitter(&self) -> &Jitter {
        &self.jitter
    }
}

/// A histogram of jitter values, µs (1 µs bins, [`JITTER_BINS`] of them) with the exact maximum.
#[derive(Clone, Debug, PartialEq)]
pub struct Jitter {
    bins: Box<[u32; JITTER_BINS]>,
    n: u64,
    max_us: u64,
}

impl Default for Jitter {
    fn default() -> Self {
        Jitter::new()
    }
}

impl Jitter {
    /// An empty histogram (allocates its bins once, here).
    pub fn new() -> Self {
        Jitter { bins: Box::new([0; JITTER_BINS]), n: 0, max_us: 0 }
    }

    /// One value, µs.
    pub fn record(&mut self, us: u64) {
        let b = (us as usize).min(JITTER_BINS - 1);
        self.bins[b] = self.bins[b].saturating_add(1);
        self.n += 1;
        self.max_us = self.max_us.max(us);
    }

    /// Adds the values of `other`.
    pub fn merge(&mut self, other: &Jitter) {
        for (a, b) in self.bins.iter_mut().zip(other.bins.iter()) {
            *a = a.saturating_add(*b);
        }
        self.n += other.n;
        self.max_us = self.max_us.max(other.max_us);
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The smallest bin value v such that at least a share `p` of the values are ≤ v, µs (exact to
    /// the µs below [`JITTER_BINS`]; the maximum above); 0 when empty.
    pub fn quantile(&self, p: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let need = ((p.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (v, &c) in self.bins.iter().enumerate() {
            seen += c as u64;
            if seen >= need {
                return if v == JITTER_BINS - 1 { self.max_us } else { v as u64 };
            }
        }
        self.max_us
    }

    /// p50, p99 and max, µs (the run JSON's `period_jitter_us`).
    pub fn summary(&self) -> JitterSummary {
        JitterSummary { p50: self.quantile(0.5), p99: self.quantile(0.99), max: self.max_us }
    }
}

/// `"period_jitter_us": {"p50", "p99", "max"}` of the run JSON, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct JitterSummary {
    pub p50: u64,
    pub p99: u64,
    pub max: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A loop on time: each cycle's SYNC goes out `late[k]` µs after it is due (the first one
    /// defines t₀), and the cycle
    /// then works `work[k]` µs. Returns the grid, the SYNC times and the due times.
    fn simulate(period: u64, late: &[u64], work: &[u64]) -> (Grid, Vec<u64>, Vec<u64>) {
        let mut g = Grid::new(period);
        let mut now = 1_000;
        let (mut sent, mut due) = (Vec::new(), Vec::new());
        for (l, w) in late.iter().zip(work) {
            now += l;
            g.synced(now);
            sent.push(now);
            due.push(g.due_us().unwrap());
            now += w;
            let next = g.advance(now);
            now = now.max(next);
        }
        (g, sent, due)
    }

    proptest! {
        /// Every cycle is due on the grid t₀ + k·T, never earlier than the previous cycle's end;
        /// the jitter recorded is exactly the lateness; overruns are the cycles that ran past
        /// the next grid point, and the grid index after them is the first point not passed.
        #[test]
        fn lateness_never_accumulates(
            period in 100u64..2000,
            cycles in proptest::collection::vec((0u64..300, 0u64..3000), 1..200),
        ) {
            let (late, work): (Vec<u64>, Vec<u64>) = cycles.into_iter().unzip();
            let (g, sent, due) = simulate(period, &late, &work);
            let t0 = sent[0];
            let mut overruns = 0;
            for k in 0..sent.len() {
                prop_assert_eq!((due[k] - t0) % period, 0, "cycle {} off the grid", k);
                // The first SYNC defines the grid: its jitter is 0 by construction.
                prop_assert_eq!(sent[k] - due[k], if k == 0 { 0 } else { late[k] });
                if k + 1 < sent.len() {
                    let end = sent[k] + work[k];
                    // Next due: the next grid point, or the first one not passed after an overrun.
                    if due[k] + period < end {
                        overruns += 1;
                        prop_assert!(due[k + 1] >= end && due[k + 1] < end + period);
                    } else {
                        prop_assert_eq!(due[k + 1], due[k] + period);
                    }
                }
            }
            // The last cycle's advance counts too.
            let end = sent[sent.len() - 1] + work[work.len() - 1];
            if due[due.len() - 1] + period < end {
                overruns += 1;
            }
            prop_assert_eq!(g.overruns(), overruns);
            prop_assert_eq!(g.jitter().count(), sent.len() as u64);
            prop_assert_eq!(g.jitter().summary().max, late[1..].iter().copied().max().unwrap_or(0));
        }

        /// Quantiles of the histogram are the sorted values' quantiles (below the last bin).
        #[test]
        fn quantiles_match_sorting(mut v in proptest::collection::vec(0u64..(JITTER_BINS as u64 - 1), 1..500),
                                   p in 0.01f64..1.0) {
            let mut j = Jitter::new();
            for &x in &v {
                j.record(x);
            }
            v.sort_unstable();
            let idx = ((p * v.len() as f64).ceil() as usize).max(1) - 1;
            prop_assert_eq!(j.quantile(p), v[idx]);
        }
    }

    /// With no lateness the loop stays exactly on the grid and dt is the period; a 2.5-period
    /// stall is one overrun and the next SYNC is on the grid again (three periods after).
    #[test]
    fn a_stall_is_one_overrun_and_the_grid_resumes() {
        let mut g = Grid::new(1000);
        assert_eq!(g.synced(5_000), 1e-3);
        assert_eq!(g.advance(5_400), 6_000);
        assert_eq!(g.synced(6_000), 1e-3);
        assert_eq!(g.advance(8_500), 9_000);
        assert_eq!(g.overruns(), 1);
        assert!((g.synced(9_000) - 3e-3).abs() < 1e-12);
        assert_eq!(g.jitter().summary(), JitterSummary { p50: 0, p99: 0, max: 0 });
    }

    #[test]
    fn merged_histograms_count_both() {
        let (mut a, mut b) = (Jitter::new(), Jitter::new());
        a.record(3);
        b.record(5_000);
        a.merge(&b);
        assert_eq!((a.count(), a.summary().max, a.quantile(1.0), a.quantile(0.5)), (2, 5_000, 5_000, 3));
    }
}
