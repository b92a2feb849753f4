//! Point-to-point motions through per-joint knots (thesis App. B), from a table or a CSV file.

use super::{Blend, JointTrajectory, Sample, TrajectoryError};
use crate::model::catalog::parse_angle;
use crate::model::MAX_DOF;

/// Point-to-point motions through per-joint knots (App. B).
#[derive(Clone, Debug, PartialEq)]
pub struct ViaPoints {
    /// Per joint: (time s, position) knots with strictly increasing times.
    pub(super) knots: Vec<Vec<(f64, f64)>>,
    blend: Blend,
}

impl ViaPoints {
    /// Builds from a table: `times[r]` and `rows[r][j]` = `Some(q)` for a knot of joint j at time r.
    pub fn from_table(times: &[f64], rows: &[Vec<Option<f64>>], blend: Blend) -> Result<Self, TrajectoryError> {
        let dof = rows.first().map(|r| r.len()).unwrap_or(0);
        if dof == 0 || dof > MAX_DOF {
            return Err(TrajectoryError::Dof { dof });
        }
        for (r, w) in times.windows(2).enumerate() {
            // `!(a > b)` is meant: it rejects NaN too.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(w[1] > w[0]) {
                return Err(TrajectoryError::TimesNotIncreasing { row: r + 1, t: w[1], prev: w[0] });
            }
        }
        let mut knots = vec![Vec::new(); dof];
        for (r, row) in rows.iter().enumerate() {
            if row.len() != dof {
                return Err(TrajectoryError::Columns { row: r, found: row.len(), expected: dof });
            }
            for (j, v) in row.iter().enumerate() {
                if let Some(q) = v {
                    knots[j].push((times[r], *q));
                }
            }
        }
        if let Some(j) = knots.iter().position(|k| k.is_empty()) {
            return Err(TrajectoryError::NoKnots { joint: j + 1 });
        }
        Ok(ViaPoints { knots, blend })
    }

    /// Keeps the first `n` joints and adds joints held at 0 up to `n` (for assemblies with a
    /// different number of joints than the table).
    pub fn resized(&self, n: usize) -> Self {
        let mut knots: Vec<_> = self.knots.iter().take(n).cloned().collect();
        while knots.len() < n {
            knots.push(vec![(0.0, 0.0)]);
        }
        ViaPoints { knots, blend: self.blend }
    }

    /// Parses a knot table in CSV: a header line, then `t, q1, …, qN` per row; entries are numbers,
    /// angles as [`parse_angle`] reads them (`pi/4`, `-3*pi/8`, `45deg`), or `-`/empty for "no knot".
    pub fn from_csv(text: &str, blend: Blend) -> Result<Self, TrajectoryError> {
        let mut times = Vec::new();
        let mut rows = Vec::new();
        let mut expected = None;
        for (r, line) in text.lines().enumerate().skip(1) {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            let n = *expected.get_or_insert(cols.len());
            if cols.len() != n || n < 2 {
                return Err(TrajectoryError::Columns { row: r, found: cols.len(), expected: n.max(2) });
            }
            let parse = |c: usize, s: &str| {
                parse_angle(s).map_err(|_| TrajectoryError::BadEntry { row: r, column: c, text: s.to_string() })
            };
            times.push(parse(0, cols[0])?);
            let mut row = Vec::with_capacity(n - 1);
            for (c, s) in cols.iter().enumerate().skip(1) {
                row.push(if *s == "-" || s.is_empty() { None } else { Some(parse(c, s)?) });
            }
            rows.push(row);
        }
        Self::from_table(&times, &rows, blend)
    }
}

impl JointTrajectory for ViaPoints {
    fn dof(&self) -> usize {
        self.knots.len()
    }
    fn duration(&self) -> f64 {
        self.knots.iter().filter_map(|k| k.last().map(|x| x.0)).fold(0.0, f64::max)
    }
    fn sample(&self, t: f64) -> Sample {
        let mut s = Sample::zero();
        for (j, k) in self.knots.iter().enumerate() {
            // Index of the first knot with time > t.
            let i = k.partition_point(|&(tk, _)| tk <= t);
            if i == 0 || i == k.len() {
                s.derivs[0][j] = if i == 0 { k[0].1 } else { k[k.len() - 1].1 };
                continue;
            }
            let (ta, qa) = k[i - 1];
            let (tb, qb) = k[i];
            let h = tb - ta;
            let b = self.blend.eval((t - ta) / h);
            let dq = qb - qa;
            s.derivs[0][j] = qa + dq * b[0];
            let mut inv = 1.0;
            for d in 1..5 {
                inv /= h; // d^k/dt^k = h^(−k) d^k/dτ^k
                s.derivs[d][j] = dq * b[d] * inv;
            }
        }
        s
    }
}
