//! Task-space reference trajectories for CLIK ([`crate::control::clik`]): the reference type, the
//! built-in `whiteboard` writing task and via-poses read from a CSV file.

use super::Blend;
use nalgebra::{SMatrix, UnitQuaternion, Vector3};

/// Quintic rest-to-rest blend s(τ), τ clamped to [0, 1], with its first two derivatives.
fn quintic(tau: f64) -> (f64, f64, f64) {
    let s = Blend::Quintic.eval(tau.clamp(0.0, 1.0));
    (s[0], s[1], s[2])
}

/// Task-space reference: position, unit quaternion, and their velocity and acceleration, in the
/// world frame (m, m/s, m/s², rad/s, rad/s²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskReference {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    pub orientation: UnitQuaternion<f64>,
    pub angular_velocity: Vector3<f64>,
    pub angular_acceleration: Vector3<f64>,
}

/// A task-space trajectory.
pub trait TaskTrajectory {
    /// Duration, s.
    fn duration(&self) -> f64;
    /// The reference at time t, s.
    fn sample(&self, t: f64) -> TaskReference;
}

/// The built-in `whiteboard` writing task: the tool writes "MR" on a vertical board in front of its
/// start pose with constant orientation, stroke by stroke, each stroke a straight segment with
/// quintic timing (rest at every corner, so velocity and acceleration are continuous). The
/// letters are 8 cm high; the board plane is spanned by the world z axis and the horizontal
/// direction perpendicular to the start pose's x axis, through the start position.
#[derive(Clone, Debug, PartialEq)]
pub struct Whiteboard {
    start: Vector3<f64>,
    orientation: UnitQuaternion<f64>,
    /// In-plane axes (horizontal, vertical), unit vectors.
    axes: (Vector3<f64>, Vector3<f64>),
    /// Corner points in board coordinates (m).
    points: SMatrix<f64, 2, 16>,
    count: usize,
    stroke_time: f64,
}

impl Whiteboard {
    /// The task for a tool starting at `start` (world frame); `stroke_time` s per segment.
    pub fn new(start: &nalgebra::Isometry3<f64>, stroke_time: f64) -> Self {
        let x = start.rotation * Vector3::x();
        let vertical = Vector3::z();
        let mut horizontal = vertical.cross(&x);
        if horizontal.norm() < 1e-6 {
            horizontal = Vector3::y();
        }
        horizontal.normalize_mut();
        let h = 0.08;
        // "M" then "R", as a polyline starting and ending at the origin (the start pose).
        let pts: [(f64, f64); 13] = [
            (0.0, 0.0),
            (0.0, h),
            (0.025, h * 0.5),
            (0.05, h),
            (0.05, 0.0),
            (0.075, 0.0),
            (0.075, h),
            (0.11, h),
            (0.11, h * 0.5),
            (0.075, h * 0.5),
            (0.11, 0.0),
            (0.05, -0.02),
            (0.0, 0.0),
        ];
        let mut points = SMatrix::<f64, 2, 16>::zeros();
        for (k, (u, v)) in pts.iter().enumerate() {
            points[(0, k)] = *u;
            points[(1, k)] = *v;
        }
        Whiteboard {
            start: start.translation.vector,
            orientation: start.rotation,
            axes: (horizontal, vertical),
            points,
            count: pts.len(),
            stroke_time,
        }
    }
}

impl TaskTrajectory for Whiteboard {
    fn duration(&self) -> f64 {
        (self.count - 1) as f64 * self.stroke_time
    }
    fn sample(&self, t: f64) -> TaskReference {
        let segs = self.count - 1;
        let k = ((t / self.stroke_time).floor().max(0.0) as usize).min(segs - 1);
        let tau = (t - k as f64 * self.stroke_time) / self.stroke_time;
        let (s, sd, sdd) = quintic(tau);
        let (sd, sdd) = if (0.0..=1.0).contains(&tau) { (sd, sdd) } else { (0.0, 0.0) };
        let a = self.points.column(k).into_owned();
        let b = self.points.column(k + 1).into_owned();
        let d = b - a;
        let to_world = |u: f64, v: f64| self.axes.0 * u + self.axes.1 * v;
        let p = a + d * s;
        TaskReference {
            position: self.start + to_world(p[0], p[1]),
            velocity: to_world(d[0], d[1]) * (sd / self.stroke_time),
            acceleration: to_world(d[0], d[1]) * (sdd / (self.stroke_time * self.stroke_time)),
            orientation: self.orientation,
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        }
    }
}

/// Why a task CSV does not parse.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskFileError {
    #[error("line {line}: expected 8 columns t,x,y,z,qw,qx,qy,qz, found {found}")]
    Columns { line: usize, found: usize },
    #[error("line {line}, column {column} ({name}): `{text}` is not a finite number")]
    Number { line: usize, column: usize, name: &'static str, text: String },
    #[error("line {line}: t = {t} does not come after {prev}")]
    Time { line: usize, t: f64, prev: f64 },
    #[error("line {line}: quaternion ({qw}, {qx}, {qy}, {qz}) has norm {norm}, expected ≈ 1 (±1e-3)")]
    Quaternion { line: usize, qw: f64, qx: f64, qy: f64, qz: f64, norm: f64 },
    #[error("a task needs at least 2 poses, found {0}")]
    TooShort(usize),
}

/// A task-space via-point trajectory (the CLI's `--task FILE`): tool poses at knot times, rest to
/// rest between consecutive knots with quintic timing s(τ) — the position on the straight line,
/// the orientation by slerp (angular velocity ω = u·θ·ṡ, u θ the rotation from one knot to the
/// next), so velocity and acceleration are continuous and zero at every knot.
///
/// CSV: a header line, then `t,x,y,z,qw,qx,qy,qz` per knot (s, m, unit quaternion in the world
/// frame); `#` comments and blank lines are skipped.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskViaPoints {
    times: Vec<f64>,
    positions: Vec<Vector3<f64>>,
    orientations: Vec<UnitQuaternion<f64>>,
}

impl TaskViaPoints {
    /// Parses the CSV (see the type doc); errors name the line and column.
    pub fn from_csv(text: &str) -> Result<Self, TaskFileError> {
        const NAMES: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];
        let (mut times, mut positions, mut orientations) = (Vec::new(), Vec::new(), Vec::new());
        for (i, raw) in text.lines().enumerate().skip(1) {
            let line = i + 1;
            let l = raw.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = l.split(',').map(str::trim).collect();
            if cols.len() != 8 {
                return Err(TaskFileError::Columns { line, found: cols.len() });
            }
            let mut v = [0.0; 8];
            for (c, text) in cols.iter().enumerate() {
                v[c] = text.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| TaskFileError::Number {
                    line,
                    column: c + 1,
                    name: NAMES[c],
                    text: text.to_string(),
                })?;
            }
            if let Some(&prev) = times.last() {
                if v[0] <= prev {
                    return Err(TaskFileError::Time { line, t: v[0], prev });
                }
            }
            let q = nalgebra::Quaternion::new(v[4], v[5], v[6], v[7]);
            let norm = q.norm();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(TaskFileError::Quaternion { line, qw: v[4], qx: v[5], qy: v[6], qz: v[7], norm });
            }
            times.push(v[0]);
            positions.push(Vector3::new(v[1], v[2], v[3]));
            orientations.push(UnitQuaternion::from_quaternion(q));
        }
        if times.len() < 2 {
            return Err(TaskFileError::TooShort(times.len()));
        }
        Ok(TaskViaPoints { times, positions, orientations })
    }

    /// The first pose (where the tool must start).
    pub fn start(&self) -> nalgebra::Isometry3<f64> {
        nalgebra::Isometry3::from_parts(self.positions[0].into(), self.orientations[0])
    }
}

impl TaskTrajectory for TaskViaPoints {
    fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }
    fn sample(&self, t: f64) -> TaskReference {
        let t = t + self.times[0];
        let last = self.times.len() - 1;
        let k = self.times.partition_point(|&tk| tk <= t).clamp(1, last) - 1;
        let (ta, tb) = (self.times[k], self.times[k + 1]);
        let h = tb - ta;
        let tau = (t - ta) / h;
        let (s, sd, sdd) = quintic(tau);
        let (sd, sdd) = if (0.0..=1.0).contains(&tau) { (sd / h, sdd / (h * h)) } else { (0.0, 0.0) };
        let d = self.positions[k + 1] - self.positions[k];
        let rel = self.orientations[k].inverse() * self.orientations[k + 1];
        let axis_angle = self.orientations[k] * rel.scaled_axis(); // u θ in the world frame
        let orientation = self.orientations[k] * UnitQuaternion::from_scaled_axis(rel.scaled_axis() * s);
        TaskReference {
            position: self.positions[k] + d * s,
            velocity: d * sd,
            acceleration: d * sdd,
            orientation,
            angular_velocity: axis_angle * sd,
            angular_acceleration: axis_angle * sdd,
        }
    }
}
