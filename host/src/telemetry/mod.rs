//! Telemetry off the control path: the per-cycle sample, the recorder thread, MCAP and CSV files,
//! SVG plots. Uses only [`crate::model`]'s constants; the run loop pushes samples into it.
//!
//! Telemetry of a run: one [`Sample`] per control cycle (fixed size, `Copy`, so the cyclic path
//! hands it to the logger without allocating), and the logger itself, [`Recorder`], which writes
//! the samples off the real-time path to an MCAP file, a CSV file and/or keeps them in memory.
//!
//! Units: s, rad (m for prismatic joints), rad/s, rad/s², N·m (N).
//!
//! # The real-time side
//!
//! [`Recorder::new`] opens the files and starts a writer thread. The control loop calls
//! [`Recorder::push`] once per cycle: it copies the sample into a preallocated *bounded*
//! `crossbeam-channel` slot and returns — it never allocates, never blocks and never does I/O.
//! When the writer falls behind and the channel is full, the sample is dropped and counted
//! ([`Recorder::dropped`]). [`Recorder::finish`] closes the channel, waits for the writer to
//! drain it and returns a [`Recording`] (kept samples and counts).
//!
//! # MCAP channels
//!
//! Uncompressed MCAP (no zstd/lz4: only the Rust toolchain is needed), one channel per quantity,
//! `message_encoding = "json"`, each with a `jsonschema` schema. Every message carries `t` (s) and
//! `cycle`; `log_time` = `publish_time` = `t` in ns. Arrays have one entry per joint (`n`
//! entries, joint 1 first). Non-finite numbers are written as JSON `null` and read back as NaN.
//!
//! | topic | schema | fields |
//! | --- | --- | --- |
//! | `/joint_states/desired` | `modrob.JointStateDesired` | `t`, `cycle`, `position` (q_d, rad), `velocity` (q̇_d, rad/s), `acceleration` (q̈_d, rad/s²) |
//! | `/joint_states/actual` | `modrob.JointState` | `t`, `cycle`, `position` (q, rad), `velocity` (q̇, rad/s) |
//! | `/joint_commands` | `modrob.JointCommand` | `t`, `cycle`, `effort` (τ, N·m) |
//! | `/joint_errors` | `modrob.JointError` | `t`, `cycle`, `position` (e = q_d − q, rad), `norm` (‖e‖, rad) |
//! | `/cycle` | `modrob.Cycle` | `t`, `cycle`, `deadline_miss` (bool) |
//! | `/task` (CLIK runs only) | `modrob.TaskState` | `t`, `cycle`, `pos_d` (m), `quat_d` (`[w,x,y,z]`), `pos` (m), `quat`, `clik_pos_err` (m), `clik_ori_err` (rad) |
//! | `/joint_states/motor` (arms with elastic joints) | `modrob.MotorState` | `t`, `cycle`, `position` θ (rad, link-referred; q for rigid joints), `velocity` θ̇ (rad/s) |
//!
//! [`read_mcap`] reassembles [`Sample`]s from these channels (by `cycle`); other topics are
//! ignored.
//!
//! # CSV columns
//!
//! One header line, then one line per sample, comma-separated, numbers in Rust's shortest
//! round-trip form. Joints are numbered from 1 as in the thesis; `N` is the `n` of the first
//! sample, and the task columns are present when the first sample has task data (later samples
//! without it leave them empty).
//!
//! | column(s) | meaning | unit |
//! | --- | --- | --- |
//! | `t` | time since the start of the run | s |
//! | `cycle` | cycle number | – |
//! | `q_d1`..`q_dN` | desired position | rad (m) |
//! | `qd_d1`..`qd_dN` | desired velocity | rad/s (m/s) |
//! | `qdd_d1`..`qdd_dN` | desired acceleration | rad/s² (m/s²) |
//! | `q1`..`qN` | measured position | rad (m) |
//! | `qd1`..`qdN` | measured velocity | rad/s (m/s) |
//! | `tau1`..`tauN` | commanded torque | N·m (N) |
//! | `e1`..`eN` | tracking error q_d − q | rad (m) |
//! | `err_norm` | ‖e‖ | rad |
//! | `deadline_miss` | 1 if feedback missed the deadline, else 0 | – |
//! | `pos_d_x`,`pos_d_y`,`pos_d_z` | reference tool position | m |
//! | `quat_d_w`,`quat_d_x`,`quat_d_y`,`quat_d_z` | reference orientation | – |
//! | `pos_x`,`pos_y`,`pos_z` | actual tool position | m |
//! | `quat_w`,`quat_x`,`quat_y`,`quat_z` | actual orientation | – |
//! | `clik_pos_err` | CLIK position error | m |
//! | `clik_ori_err` | CLIK orientation error | rad |
//! | `tool_pos_err` | ‖pos_d − pos‖, actual tool position error | m |

mod csv_file;
pub mod enclosure;
mod mcap_file;
pub mod plot;

#[cfg(test)]
mod tests;

pub use self::csv_file::csv_header;
use self::csv_file::CsvSink;
use self::mcap_file::McapSink;
pub use self::mcap_file::{
    read_mcap, TOPIC_ACTUAL, TOPIC_COMMANDS, TOPIC_CYCLE, TOPIC_DESIRED, TOPIC_ERRORS, TOPIC_MOTOR, TOPIC_TASK,
};

use crate::control::PhiRecord;
use crate::model::MAX_DOF;
use crossbeam_channel::{Receiver, Sender, TrySendError};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Task-space part of a sample (CLIK runs, thesis §2.5.3): reference, CLIK output and the actual
/// tool pose from the measured q.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TaskSample {
    /// Reference tool position, m.
    pub pos_d: [f64; 3],
    /// Reference orientation, unit quaternion `[w, x, y, z]`.
    pub quat_d: [f64; 4],
    /// Actual tool position (forward kinematics of the measured q), m.
    pub pos: [f64; 3],
    /// Actual orientation `[w, x, y, z]`.
    pub quat: [f64; 4],
    /// ‖position error‖ of the CLIK solution (FK of q_d against the reference), m.
    pub clik_pos_err: f64,
    /// ‖orientation error‖ of the CLIK solution (eq. 2.42 vector part ×2), rad.
    pub clik_ori_err: f64,
}

impl TaskSample {
    /// ‖pos_d − pos‖: the actual tool position error, m.
    pub fn tool_pos_err(&self) -> f64 {
        (0..3).map(|k| (self.pos_d[k] - self.pos[k]).powi(2)).sum::<f64>().sqrt()
    }
}

/// One control cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time since the start of the run, s (the SYNC instant of the cycle).
    pub t: f64,
    /// Cycle number since the start of the run.
    pub cycle: u64,
    /// Number of joints; entries `n..` of the arrays are 0.
    pub n: usize,
    /// Desired position, rad (m).
    pub q_d: [f64; MAX_DOF],
    /// Desired velocity, rad/s (m/s).
    pub qd_d: [f64; MAX_DOF],
    /// Desired acceleration, rad/s² (m/s²).
    pub qdd_d: [f64; MAX_DOF],
    /// Measured position (feedback of this cycle's SYNC), rad (m).
    pub q: [f64; MAX_DOF],
    /// Measured velocity (feedback of this cycle's SYNC), rad/s (m/s).
    pub qd: [f64; MAX_DOF],
    /// Commanded joint torque after saturation, N·m (applied by the drives from the next SYNC).
    pub tau: [f64; MAX_DOF],
    /// Tracking error `q_d − q`, rad (m).
    pub e: [f64; MAX_DOF],
    /// Not all feedback of this cycle arrived before the deadline.
    pub deadline_miss: bool,
    /// Task-space data (CLIK runs only).
    pub task: Option<TaskSample>,
    /// Motor side of an arm with elastic joints (thesis eq. 4.1): θ and θ̇, link-referred, rad and
    /// rad/s (= q, q̇ for rigid joints). `None` on a rigid arm.
    pub motor: Option<MotorState>,
    /// The IA laws' interval bounds \[Φ\] of this cycle with their arguments (ch. 3; `None` for
    /// every other law): drawn by `--plot` and checked against the emulator's truth. Kept in
    /// memory only: the MCAP and CSV files do not carry it.
    pub phi: Option<PhiRecord>,
}

/// The motor side of one cycle (`/joint_states/motor`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorState {
    /// θ per joint, link-referred, rad (m).
    pub theta: [f64; MAX_DOF],
    /// θ̇ per joint, link-referred, rad/s (m/s).
    pub theta_d: [f64; MAX_DOF],
}

impl Sample {
    /// An all-zero sample for `n` joints.
    pub fn zero(n: usize) -> Self {
        let z = [0.0; MAX_DOF];
        Sample {
            t: 0.0,
            cycle: 0,
            n,
            q_d: z,
            qd_d: z,
            qdd_d: z,
            q: z,
            qd: z,
            tau: z,
            e: z,
            deadline_miss: false,
            task: None,
            motor: None,
            phi: None,
        }
    }
    /// ‖e‖ over the `n` joints, rad.
    pub fn err_norm(&self) -> f64 {
        self.e[..self.n].iter().map(|x| x * x).sum::<f64>().sqrt()
    }
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// What went wrong writing or reading a telemetry log.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// Creating, writing or reading a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library refused to write, or found the file malformed (bad magic, truncated,
    /// CRC mismatch, …).
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: mcap::McapError,
    },
    /// A message on one of the telemetry channels is not the JSON its schema describes.
    #[error("{}: message {sequence} on {topic}: bad JSON: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The message's sequence number within the file.
        sequence: u32,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// The file is readable MCAP, but not a consistent telemetry log (a cycle without one of
    /// the joint channels, arrays of different lengths, wrong message encoding, no samples …).
    #[error("{}: {what}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        what: String,
    },
    /// The writer thread panicked; the files are incomplete.
    #[error("telemetry writer thread panicked")]
    WriterPanicked,
}

// ---------------------------------------------------------------------------------------------
// Recorder
// ---------------------------------------------------------------------------------------------

/// Default capacity of the channel between [`Recorder::push`] and the writer thread, samples
/// (≈ 4 s at 1 kHz).
pub const DEFAULT_CAPACITY: usize = 4096;

/// The result of a finished recording.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The samples, in push order, if the recorder was asked to keep them; empty otherwise.
    pub samples: Vec<Sample>,
    /// Samples that reached the writer thread (and were written to every configured file).
    pub written: u64,
    /// Samples dropped by [`Recorder::push`] because the channel was full.
    pub dropped: u64,
}

/// Telemetry logger off the real-time path: a writer thread fed through a bounded channel.
///
/// See the [module documentation](self) for the file formats.
pub struct Recorder {
    tx: Option<Sender<Sample>>,
    handle: Option<JoinHandle<Result<Recording, TelemetryError>>>,
    dropped: Arc<AtomicU64>,
}

impl Recorder {
    /// Creates the files (MCAP at `mcap`, CSV at `csv`, each optional), starts the writer thread
    /// and a channel of [`DEFAULT_CAPACITY`] samples. With `keep`, the samples are also kept in
    /// memory and returned by [`finish`](Self::finish).
    ///
    /// Errors: a file cannot be created, or the MCAP header cannot be written.
    pub fn new(mcap: Option<&Path>, csv: Option<&Path>, keep: bool) -> Result<Self, TelemetryError> {
        Self::with_capacity(mcap, csv, keep, DEFAULT_CAPACITY)
    }

    /// As [`new`](Self::new) with a channel of `capacity` samples (at least 1). All of it is
    /// allocated here, so that [`push`](Self::push) never allocates.
    pub fn with_capacity(
        mcap: Option<&Path>,
        csv: Option<&Path>,
        keep: bool,
        capacity: usize,
    ) -> Result<Self, TelemetryError> {
        let mcap = match mcap {
            Some(p) => Some(McapSink::create(p)?),
            None => None,
        };
        let csv = match csv {
            Some(p) => Some(CsvSink::create(p)?),
            None => None,
        };
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        let handle = std::thread::Builder::new()
            .name("modrob-telemetry".into())
            .spawn(move || writer_thread(rx, mcap, csv, keep))
            .map_err(|source| TelemetryError::Io { path: PathBuf::from("<telemetry thread>"), source })?;
        Ok(Recorder { tx: Some(tx), handle: Some(handle), dropped })
    }

    /// Hands one sample to the writer thread. Real-time safe: copies the sample into a
    /// preallocated slot, never allocates, never blocks. Returns `false` (and counts the sample
    /// as dropped) when the channel is full.
    pub fn push(&self, s: &Sample) -> bool {
        let ok = match &self.tx {
            Some(tx) => match tx.try_send(*s) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            },
            None => false,
        };
        if !ok {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }

    /// Samples dropped so far because the channel was full (or the writer had stopped).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Closes the channel, waits for the writer thread to write everything still queued, closes
    /// the files (MCAP summary and footer) and returns the kept samples and the counts.
    ///
    /// Errors: the first write error of the writer thread (after one it stops writing but keeps
    /// draining the channel, so `push` never blocks; the files are then incomplete), or a panic
    /// of the thread.
    pub fn finish(mut self) -> Result<Recording, TelemetryError> {
        drop(self.tx.take());
        let handle = self.handle.take().expect("finish is called once");
        let mut rec = handle.join().map_err(|_| TelemetryError::WriterPanicked)??;
        rec.dropped = self.dropped();
        Ok(rec)
    }
}

impl Drop for Recorder {
    /// Without [`finish`](Recorder::finish): closes the channel and waits for the writer, ignoring
    /// its errors.
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn writer_thread(
    rx: Receiver<Sample>,
    mut mcap: Option<McapSink>,
    mut csv: Option<CsvSink>,
    keep: bool,
) -> Result<Recording, TelemetryError> {
    let mut rec = Recording::default();
    let mut first_err: Option<TelemetryError> = None;
    for s in rx.iter() {
        if first_err.is_none() {
            let r = (|| {
                if let Some(m) = mcap.as_mut() {
                    m.write(&s)?;
                }
                if let Some(c) = csv.as_mut() {
                    c.write(&s)?;
                }
                Ok::<(), TelemetryError>(())
            })();
            if let Err(e) = r {
                first_err = Some(e);
            }
        }
        if keep {
            rec.samples.push(s);
        }
        rec.written += 1;
    }
    if let Some(e) = first_err {
        return Err(e);
    }
    if let Some(m) = mcap {
        m.finish()?;
    }
    if let Some(c) = csv {
        c.finish()?;
    }
    Ok(rec)
}
