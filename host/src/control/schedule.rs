//! Online gain changes (`--gain-schedule FILE`, thesis Fig. 4.13: Λ reduced by 25 % and 50 %
//! during a motion).
//!
//! The file is CSV with a header line `time_s,gain,factor` and one row per change: from reference
//! time `time_s` (s) on, gain `gain` is `factor` times its value at construction (for every
//! joint). Rows must be in non-decreasing time order. `#` starts a comment line. Example:
//!
//! ```text
//! time_s,gain,factor
//! 4.0,lambda,0.75
//! 8.0,lambda,0.5
//! ```
//!
//! The names a controller accepts are its [`JointController::scale_gain`] names (the elastic laws:
//! `lambda`, `k_hy1`…`k_hy3`, `k_id0`…`k_id3`, `motor_omega`, `pb_kv`, `pb_lambda_q`,
//! `pb_lambda_theta`); they are checked before the drives are enabled.

use super::JointController;

/// A parsed gain schedule.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GainSchedule {
    rows: Vec<(f64, String, f64)>,
}

/// What is wrong with a schedule file: the line (1-based), the field and the value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}: {field} {value:?}: {why}")]
pub struct ScheduleError {
    pub line: usize,
    pub field: &'static str,
    pub value: String,
    pub why: &'static str,
}

impl GainSchedule {
    /// Parses the CSV text (see the module doc).
    pub fn from_csv(text: &str) -> Result<Self, ScheduleError> {
        let mut rows = Vec::new();
        let mut header = false;
        for (k, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let err = |field, value: &str, why| ScheduleError { line: k + 1, field, value: value.to_string(), why };
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            if !header {
                if cols != ["time_s", "gain", "factor"] {
                    return Err(err("header", line, "expected `time_s,gain,factor`"));
                }
                header = true;
                continue;
            }
            if cols.len() != 3 {
                return Err(err("row", line, "expected three columns: time_s,gain,factor"));
            }
            let t: f64 = cols[0].parse().map_err(|_| err("time_s", cols[0], "not a number"))?;
            if !(t.is_finite() && t >= 0.0) {
                return Err(err("time_s", cols[0], "must be ≥ 0 s"));
            }
            if let Some((t_prev, _, _)) = rows.last() {
                if t < *t_prev {
                    return Err(err("time_s", cols[0], "rows must be in time order"));
                }
            }
            if cols[1].is_empty() {
                return Err(err("gain", cols[1], "empty gain name"));
            }
            let f: f64 = cols[2].parse().map_err(|_| err("factor", cols[2], "not a number"))?;
            if !(f.is_finite() && f > 0.0) {
                return Err(err("factor", cols[2], "must be finite and > 0"));
            }
            rows.push((t, cols[1].to_string(), f));
        }
        if !header {
            return Err(ScheduleError { line: 1, field: "header", value: String::new(), why: "empty file" });
        }
        Ok(GainSchedule { rows })
    }

    /// The rows (time s, gain, factor).
    pub fn rows(&self) -> &[(f64, String, f64)] {
        &self.rows
    }

    /// Checks that `c` knows every gain of the schedule (sets each to factor 1, i.e. unchanged).
    pub fn check(&self, c: &mut dyn JointController) -> Result<(), String> {
        for (_, name, _) in &self.rows {
            c.scale_gain(name, 1.0).map_err(|e| format!("--gain-schedule: {e}"))?;
        }
        Ok(())
    }

    /// Applies the rows due by reference time `t` from `*next` on and advances `*next`; returns
    /// how many were applied. No allocation.
    pub fn apply_due(&self, t: f64, c: &mut dyn JointController, next: &mut usize) -> usize {
        let start = *next;
        while let Some((t_row, name, f)) = self.rows.get(*next) {
            if *t_row > t {
                break;
            }
            // Checked before enabling: a name the controller does not know cannot get here.
            let _ = c.scale_gain(name, *f);
            *next += 1;
        }
        *next - start
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_reports_the_bad_field() {
        let s = GainSchedule::from_csv("# Fig. 4.13\ntime_s,gain,factor\n4.0, lambda, 0.75\n8,lambda,0.5\n").unwrap();
        assert_eq!(s.rows().len(), 2);
        assert_eq!(s.rows()[1], (8.0, "lambda".to_string(), 0.5));
        let e = GainSchedule::from_csv("time_s,gain,factor\n4.0,lambda,-1\n").unwrap_err();
        assert_eq!((e.line, e.field), (2, "factor"));
        let e = GainSchedule::from_csv("time_s,gain,factor\n4.0,lambda,1\n3.0,lambda,1\n").unwrap_err();
        assert_eq!((e.line, e.field, e.why), (3, "time_s", "rows must be in time order"));
        let e = GainSchedule::from_csv("t,g,f\n").unwrap_err();
        assert_eq!(e.field, "header");
        assert_eq!(GainSchedule::from_csv("").unwrap_err().why, "empty file");
        let e = GainSchedule::from_csv("time_s,gain,factor\nx,lambda,1\n").unwrap_err();
        assert_eq!((e.field, e.value.as_str()), ("time_s", "x"));
    }
}
