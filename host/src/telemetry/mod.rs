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

pub mod plot;

use crate::model::MAX_DOF;
use crossbeam_channel::{Receiver, Sender, TrySendError};
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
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

// ---------------------------------------------------------------------------------------------
// MCAP: messages and schemas
// ---------------------------------------------------------------------------------------------

/// Topic of the desired joint states.
pub const TOPIC_DESIRED: &str = "/joint_states/desired";
/// Topic of the measured joint states.
pub const TOPIC_ACTUAL: &str = "/joint_states/actual";
/// Topic of the commanded joint torques.
pub const TOPIC_COMMANDS: &str = "/joint_commands";
/// Topic of the tracking errors.
pub const TOPIC_ERRORS: &str = "/joint_errors";
/// Topic of the per-cycle status.
pub const TOPIC_CYCLE: &str = "/cycle";
/// Topic of the task-space data (CLIK runs).
pub const TOPIC_TASK: &str = "/task";

#[derive(Serialize)]
struct DesiredOut<'a> {
    t: f64,
    cycle: u64,
    position: &'a [f64],
    velocity: &'a [f64],
    acceleration: &'a [f64],
}
#[derive(Serialize)]
struct ActualOut<'a> {
    t: f64,
    cycle: u64,
    position: &'a [f64],
    velocity: &'a [f64],
}
#[derive(Serialize)]
struct CommandOut<'a> {
    t: f64,
    cycle: u64,
    effort: &'a [f64],
}
#[derive(Serialize)]
struct ErrorOut<'a> {
    t: f64,
    cycle: u64,
    position: &'a [f64],
    norm: f64,
}
#[derive(Serialize, Deserialize)]
struct CycleMsg {
    t: f64,
    cycle: u64,
    deadline_miss: bool,
}
#[derive(Serialize)]
struct TaskOut<'a> {
    t: f64,
    cycle: u64,
    pos_d: &'a [f64; 3],
    quat_d: &'a [f64; 4],
    pos: &'a [f64; 3],
    quat: &'a [f64; 4],
    clik_pos_err: f64,
    clik_ori_err: f64,
}

/// A number that was written as JSON `null` (non-finite) reads back as NaN.
fn de_num<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}
fn de_nums<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}
fn de_arr<'de, D: Deserializer<'de>, const K: usize>(d: D) -> Result<[f64; K], D::Error> {
    let v = de_nums(d)?;
    v.as_slice().try_into().map_err(|_| serde::de::Error::invalid_length(v.len(), &format!("{K} numbers").as_str()))
}

#[derive(Deserialize)]
struct JointsIn {
    cycle: u64,
    #[serde(default, deserialize_with = "de_nums")]
    position: Vec<f64>,
    #[serde(default, deserialize_with = "de_nums")]
    velocity: Vec<f64>,
    #[serde(default, deserialize_with = "de_nums")]
    acceleration: Vec<f64>,
    #[serde(default, deserialize_with = "de_nums")]
    effort: Vec<f64>,
}
#[derive(Deserialize)]
struct TaskIn {
    cycle: u64,
    #[serde(deserialize_with = "de_arr")]
    pos_d: [f64; 3],
    #[serde(deserialize_with = "de_arr")]
    quat_d: [f64; 4],
    #[serde(deserialize_with = "de_arr")]
    pos: [f64; 3],
    #[serde(deserialize_with = "de_arr")]
    quat: [f64; 4],
    #[serde(deserialize_with = "de_num")]
    clik_pos_err: f64,
    #[serde(deserialize_with = "de_num")]
    clik_ori_err: f64,
}

const NUM: &str = r#"{"type": ["number", "null"]}"#;

fn schema(title: &str, props: &[(&str, String)]) -> String {
    let mut p = String::new();
    for (i, (k, v)) in props.iter().enumerate() {
        if i > 0 {
            p.push_str(", ");
        }
        p.push_str(&format!("\"{k}\": {v}"));
    }
    let req: Vec<String> = props.iter().map(|(k, _)| format!("\"{k}\"")).collect();
    format!(
        r#"{{"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "{title}", "type": "object", "properties": {{{p}}}, "required": [{}]}}"#,
        req.join(", ")
    )
}

fn arr(desc: &str) -> String {
    format!(r#"{{"type": "array", "items": {NUM}, "description": "{desc}"}}"#)
}
fn fixed(k: usize, desc: &str) -> String {
    format!(r#"{{"type": "array", "items": {NUM}, "minItems": {k}, "maxItems": {k}, "description": "{desc}"}}"#)
}
fn num(desc: &str) -> String {
    format!(r#"{{"type": ["number", "null"], "description": "{desc}"}}"#)
}

/// Topic, schema name and JSON schema of every channel, in channel-id order.
fn channel_defs() -> Vec<(&'static str, &'static str, String)> {
    let t = || ("t", num("time since the start of the run, s"));
    let c = || ("cycle", r#"{"type": "integer", "minimum": 0, "description": "cycle number"}"#.to_string());
    vec![
        (
            TOPIC_DESIRED,
            "modrob.JointStateDesired",
            schema(
                "modrob.JointStateDesired",
                &[
                    t(),
                    c(),
                    ("position", arr("desired joint position q_d per joint, rad (m)")),
                    ("velocity", arr("desired joint velocity per joint, rad/s (m/s)")),
                    ("acceleration", arr("desired joint acceleration per joint, rad/s^2 (m/s^2)")),
                ],
            ),
        ),
        (
            TOPIC_ACTUAL,
            "modrob.JointState",
            schema(
                "modrob.JointState",
                &[
                    t(),
                    c(),
                    ("position", arr("measured joint position q per joint, rad (m)")),
                    ("velocity", arr("measured joint velocity per joint, rad/s (m/s)")),
                ],
            ),
        ),
        (
            TOPIC_COMMANDS,
            "modrob.JointCommand",
            schema("modrob.JointCommand", &[t(), c(), ("effort", arr("commanded joint torque, N m (N)"))]),
        ),
        (
            TOPIC_ERRORS,
            "modrob.JointError",
            schema(
                "modrob.JointError",
                &[
                    t(),
                    c(),
                    ("position", arr("tracking error q_d - q per joint, rad (m)")),
                    ("norm", num("Euclidean norm of the tracking error, rad")),
                ],
            ),
        ),
        (
            TOPIC_CYCLE,
            "modrob.Cycle",
            schema(
                "modrob.Cycle",
                &[
                    t(),
                    c(),
                    (
                        "deadline_miss",
                        r#"{"type": "boolean", "description": "not all feedback arrived before the deadline"}"#
                            .to_string(),
                    ),
                ],
            ),
        ),
        (
            TOPIC_TASK,
            "modrob.TaskState",
            schema(
                "modrob.TaskState",
                &[
                    t(),
                    c(),
                    ("pos_d", fixed(3, "reference tool position, m")),
                    ("quat_d", fixed(4, "reference orientation, unit quaternion [w, x, y, z]")),
                    ("pos", fixed(3, "actual tool position, m")),
                    ("quat", fixed(4, "actual orientation [w, x, y, z]")),
                    ("clik_pos_err", num("CLIK position error norm, m")),
                    ("clik_ori_err", num("CLIK orientation error norm, rad")),
                ],
            ),
        ),
    ]
}

struct McapSink {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    /// Channel ids in the order of [`channel_defs`].
    ids: [u16; 6],
    seq: u32,
    buf: Vec<u8>,
}

impl McapSink {
    fn create(path: &Path) -> Result<Self, TelemetryError> {
        let file = File::create(path).map_err(|source| TelemetryError::Io { path: path.into(), source })?;
        let me = |source| TelemetryError::Mcap { path: path.into(), source };
        let opts = mcap::WriteOptions::new().compression(None).profile("").library("modrob");
        let mut w = opts.create(BufWriter::new(file)).map_err(me)?;
        let mut ids = [0u16; 6];
        for (i, (topic, name, sch)) in channel_defs().into_iter().enumerate() {
            let sid = w.add_schema(name, "jsonschema", sch.as_bytes()).map_err(me)?;
            ids[i] = w.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(me)?;
        }
        Ok(McapSink { path: path.into(), w, ids, seq: 0, buf: Vec::with_capacity(4096) })
    }

    fn put<T: Serialize>(&mut self, k: usize, t: f64, msg: &T) -> Result<(), TelemetryError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg)
            .map_err(|e| TelemetryError::Io { path: self.path.clone(), source: e.into() })?;
        let ns = if t.is_finite() && t > 0.0 { (t * 1e9).round() as u64 } else { 0 };
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[k],
            sequence: self.seq,
            log_time: ns,
            publish_time: ns,
        };
        self.seq = self.seq.wrapping_add(1);
        self.w
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| TelemetryError::Mcap { path: self.path.clone(), source })
    }

    fn write(&mut self, s: &Sample) -> Result<(), TelemetryError> {
        let n = s.n.min(MAX_DOF);
        let (t, cycle) = (s.t, s.cycle);
        self.put(
            0,
            t,
            &DesiredOut { t, cycle, position: &s.q_d[..n], velocity: &s.qd_d[..n], acceleration: &s.qdd_d[..n] },
        )?;
        self.put(1, t, &ActualOut { t, cycle, position: &s.q[..n], velocity: &s.qd[..n] })?;
        self.put(2, t, &CommandOut { t, cycle, effort: &s.tau[..n] })?;
        self.put(3, t, &ErrorOut { t, cycle, position: &s.e[..n], norm: s.err_norm() })?;
        self.put(4, t, &CycleMsg { t, cycle, deadline_miss: s.deadline_miss })?;
        if let Some(ts) = &s.task {
            self.put(
                5,
                t,
                &TaskOut {
                    t,
                    cycle,
                    pos_d: &ts.pos_d,
                    quat_d: &ts.quat_d,
                    pos: &ts.pos,
                    quat: &ts.quat,
                    clik_pos_err: ts.clik_pos_err,
                    clik_ori_err: ts.clik_ori_err,
                },
            )?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<(), TelemetryError> {
        let me = |source| TelemetryError::Mcap { path: self.path.clone(), source };
        self.w.finish().map_err(me)?;
        let mut inner = self.w.into_inner();
        inner.flush().map_err(|source| TelemetryError::Io { path: self.path.clone(), source })
    }
}

/// Reads a telemetry MCAP file written by [`Recorder`] back into samples, ordered by cycle.
///
/// Every cycle must have a message on each of the five joint/cycle channels; `/task` is
/// optional. Errors name the file and what was wrong: unreadable file, malformed or truncated
/// MCAP, bad JSON on a telemetry channel, inconsistent joint counts, a cycle missing a channel,
/// or no samples at all.
pub fn read_mcap(path: &Path) -> Result<Vec<Sample>, TelemetryError> {
    let bytes = std::fs::read(path).map_err(|source| TelemetryError::Io { path: path.into(), source })?;
    let fmt = |what: String| TelemetryError::Format { path: path.into(), what };
    let stream =
        mcap::MessageStream::new(&bytes).map_err(|source| TelemetryError::Mcap { path: path.into(), source })?;

    /// The messages of one cycle: the four joint channels, /cycle, /task.
    #[derive(Default)]
    struct Parts {
        joints: [Option<JointsIn>; 4],
        cycle: Option<CycleMsg>,
        task: Option<TaskSample>,
    }
    const JOINT_TOPICS: [&str; 4] = [TOPIC_DESIRED, TOPIC_ACTUAL, TOPIC_COMMANDS, TOPIC_ERRORS];
    let mut parts: BTreeMap<u64, Parts> = BTreeMap::new();

    for m in stream {
        let m = m.map_err(|source| TelemetryError::Mcap { path: path.into(), source })?;
        let topic = m.channel.topic.as_str();
        let k = match JOINT_TOPICS.iter().position(|&t| t == topic) {
            Some(k) => k,
            None if topic == TOPIC_CYCLE => 4,
            None if topic == TOPIC_TASK => 5,
            None => continue,
        };
        if m.channel.message_encoding != "json" {
            return Err(fmt(format!("{topic}: message encoding {:?}, expected \"json\"", m.channel.message_encoding)));
        }
        let json = |e| TelemetryError::Json { path: path.into(), topic: topic.into(), sequence: m.sequence, source: e };
        let dup = |cycle: u64| fmt(format!("cycle {cycle}: two messages on {topic}"));
        match k {
            5 => {
                let ti: TaskIn = serde_json::from_slice(&m.data).map_err(json)?;
                let p = parts.entry(ti.cycle).or_default();
                if p.task.is_some() {
                    return Err(dup(ti.cycle));
                }
                p.task = Some(TaskSample {
                    pos_d: ti.pos_d,
                    quat_d: ti.quat_d,
                    pos: ti.pos,
                    quat: ti.quat,
                    clik_pos_err: ti.clik_pos_err,
                    clik_ori_err: ti.clik_ori_err,
                });
            }
            4 => {
                let c: CycleMsg = serde_json::from_slice(&m.data).map_err(json)?;
                let p = parts.entry(c.cycle).or_default();
                if p.cycle.is_some() {
                    return Err(dup(c.cycle));
                }
                p.cycle = Some(c);
            }
            _ => {
                let j: JointsIn = serde_json::from_slice(&m.data).map_err(json)?;
                let cycle = j.cycle;
                let p = parts.entry(cycle).or_default();
                if p.joints[k].is_some() {
                    return Err(dup(cycle));
                }
                p.joints[k] = Some(j);
            }
        }
    }

    let mut out = Vec::with_capacity(parts.len());
    for (cycle, p) in parts {
        let missing = |topic: &str| fmt(format!("cycle {cycle}: no message on {topic}"));
        let c = p.cycle.ok_or_else(|| missing(TOPIC_CYCLE))?;
        let mut js = Vec::with_capacity(4);
        for (k, j) in p.joints.into_iter().enumerate() {
            js.push(j.ok_or_else(|| missing(JOINT_TOPICS[k]))?);
        }
        let n = js[0].position.len();
        if n > MAX_DOF {
            return Err(fmt(format!("cycle {cycle}: {n} joints, more than MAX_DOF = {MAX_DOF}")));
        }
        let fields: [(usize, &str, &Vec<f64>); 7] = [
            (0, "position", &js[0].position),
            (0, "velocity", &js[0].velocity),
            (0, "acceleration", &js[0].acceleration),
            (1, "position", &js[1].position),
            (1, "velocity", &js[1].velocity),
            (2, "effort", &js[2].effort),
            (3, "position", &js[3].position),
        ];
        let mut s = Sample::zero(n);
        s.t = c.t;
        s.cycle = cycle;
        s.deadline_miss = c.deadline_miss;
        s.task = p.task;
        for (i, (k, field, v)) in fields.into_iter().enumerate() {
            if v.len() != n {
                return Err(fmt(format!(
                    "cycle {cycle}: {} {field} has {} entries, {TOPIC_DESIRED} position has {n}",
                    JOINT_TOPICS[k],
                    v.len()
                )));
            }
            let dst = match i {
                0 => &mut s.q_d,
                1 => &mut s.qd_d,
                2 => &mut s.qdd_d,
                3 => &mut s.q,
                4 => &mut s.qd,
                5 => &mut s.tau,
                _ => &mut s.e,
            };
            dst[..n].copy_from_slice(v);
        }
        out.push(s);
    }
    if out.is_empty() {
        return Err(fmt("no messages on /cycle or /joint_* channels: not a modrob telemetry log".into()));
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// CSV
// ---------------------------------------------------------------------------------------------

struct CsvSink {
    path: PathBuf,
    w: BufWriter<File>,
    /// Joint count and task columns, fixed by the first sample.
    layout: Option<(usize, bool)>,
}

/// The CSV header for `n` joints, with or without the task columns (see the module doc).
pub fn csv_header(n: usize, task: bool) -> String {
    let mut h = String::from("t,cycle");
    for name in ["q_d", "qd_d", "qdd_d", "q", "qd", "tau", "e"] {
        for i in 1..=n {
            h.push_str(&format!(",{name}{i}"));
        }
    }
    h.push_str(",err_norm,deadline_miss");
    if task {
        h.push_str(
            ",pos_d_x,pos_d_y,pos_d_z,quat_d_w,quat_d_x,quat_d_y,quat_d_z,pos_x,pos_y,pos_z,\
             quat_w,quat_x,quat_y,quat_z,clik_pos_err,clik_ori_err,tool_pos_err",
        );
    }
    h
}

impl CsvSink {
    fn create(path: &Path) -> Result<Self, TelemetryError> {
        let f = File::create(path).map_err(|source| TelemetryError::Io { path: path.into(), source })?;
        Ok(CsvSink { path: path.into(), w: BufWriter::new(f), layout: None })
    }

    fn write(&mut self, s: &Sample) -> Result<(), TelemetryError> {
        self.write_inner(s).map_err(|source| TelemetryError::Io { path: self.path.clone(), source })
    }

    fn write_inner(&mut self, s: &Sample) -> std::io::Result<()> {
        let (n, task) = match self.layout {
            Some(l) => l,
            None => {
                let l = (s.n.min(MAX_DOF), s.task.is_some());
                writeln!(self.w, "{}", csv_header(l.0, l.1))?;
                self.layout = Some(l);
                l
            }
        };
        let w = &mut self.w;
        write!(w, "{},{}", s.t, s.cycle)?;
        for a in [&s.q_d, &s.qd_d, &s.qdd_d, &s.q, &s.qd, &s.tau, &s.e] {
            for x in &a[..n] {
                write!(w, ",{x}")?;
            }
        }
        write!(w, ",{},{}", s.err_norm(), u8::from(s.deadline_miss))?;
        if task {
            match &s.task {
                Some(ts) => {
                    for x in ts.pos_d.iter().chain(&ts.quat_d).chain(&ts.pos).chain(&ts.quat) {
                        write!(w, ",{x}")?;
                    }
                    write!(w, ",{},{},{}", ts.clik_pos_err, ts.clik_ori_err, ts.tool_pos_err())?;
                }
                None => w.write_all(&[b','; 17])?,
            }
        }
        writeln!(w)
    }

    fn finish(mut self) -> Result<(), TelemetryError> {
        self.w.flush().map_err(|source| TelemetryError::Io { path: self.path.clone(), source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("modrob-telemetry-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn sample(k: u64, n: usize, task: bool) -> Sample {
        let mut s = Sample::zero(n);
        s.t = k as f64 * 1e-3;
        s.cycle = k;
        for i in 0..n {
            let x = (k as f64 * 0.01 + i as f64).sin();
            s.q_d[i] = x;
            s.qd_d[i] = 0.1 * x + 1.0 / 3.0;
            s.qdd_d[i] = -x;
            s.q[i] = x - 1e-3 * (i as f64 + 1.0);
            s.qd[i] = 0.1 * x;
            s.tau[i] = 12.5 * x;
            s.e[i] = s.q_d[i] - s.q[i];
        }
        s.deadline_miss = k % 7 == 3;
        if task {
            s.task = Some(TaskSample {
                pos_d: [0.5, 0.1 * x_of(k), 0.3],
                quat_d: [1.0, 0.0, 0.0, 0.0],
                pos: [0.5, 0.1 * x_of(k) + 1e-4, 0.3],
                quat: [0.9999, 0.01, 0.0, 0.0],
                clik_pos_err: 1e-6,
                clik_ori_err: 2e-6,
            });
        }
        s
    }
    fn x_of(k: u64) -> f64 {
        (k as f64 * 0.01).cos()
    }

    fn write(dir: &Path, samples: &[Sample]) -> (PathBuf, PathBuf, Recording) {
        let (m, c) = (dir.join("run.mcap"), dir.join("run.csv"));
        let rec = Recorder::new(Some(&m), Some(&c), true).unwrap();
        for s in samples {
            // The writer is much faster than this loop needs; retry on the (unlikely) full channel
            // so that the round trip is exact.
            while !rec.push(s) {
                std::thread::yield_now();
            }
        }
        let r = rec.finish().unwrap();
        (m, c, r)
    }

    #[test]
    fn recorder_round_trips_through_mcap_and_memory() {
        let d = tmpdir("roundtrip");
        let samples: Vec<Sample> = (0..1500).map(|k| sample(k, 4, k % 2 == 0)).collect();
        let (m, _, r) = write(&d, &samples);
        assert_eq!(r.written, 1500);
        assert!(r.samples == samples, "kept samples differ");
        let back = read_mcap(&m).unwrap();
        assert_eq!(back.len(), samples.len());
        for (a, b) in back.iter().zip(&samples) {
            assert!(a == b, "cycle {}: read {a:?}\nwrote {b:?}", b.cycle);
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn mcap_has_one_json_channel_per_quantity_with_json_schemas_and_ns_times() {
        let d = tmpdir("channels");
        let samples: Vec<Sample> = (0..10).map(|k| sample(k, 2, true)).collect();
        let (m, _, _) = write(&d, &samples);
        let bytes = std::fs::read(&m).unwrap();
        let mut topics = std::collections::BTreeSet::new();
        for msg in mcap::MessageStream::new(&bytes).unwrap() {
            let msg = msg.unwrap();
            assert_eq!(msg.channel.message_encoding, "json");
            let sch = msg.channel.schema.as_ref().unwrap();
            assert_eq!(sch.encoding, "jsonschema");
            let v: serde_json::Value = serde_json::from_slice(&sch.data).unwrap();
            assert_eq!(v["type"], "object");
            let body: serde_json::Value = serde_json::from_slice(&msg.data).unwrap();
            for req in v["required"].as_array().unwrap() {
                assert!(body.get(req.as_str().unwrap()).is_some(), "{} lacks {req}", msg.channel.topic);
            }
            let t = body["t"].as_f64().unwrap();
            assert_eq!(msg.log_time, (t * 1e9).round() as u64);
            assert_eq!(msg.publish_time, msg.log_time);
            if msg.channel.topic == TOPIC_ERRORS {
                let n = body["norm"].as_f64().unwrap();
                assert!((n - samples[body["cycle"].as_u64().unwrap() as usize].err_norm()).abs() < 1e-15);
            }
            topics.insert(msg.channel.topic.clone());
        }
        let want = [TOPIC_DESIRED, TOPIC_ACTUAL, TOPIC_COMMANDS, TOPIC_ERRORS, TOPIC_CYCLE, TOPIC_TASK];
        assert_eq!(topics, want.iter().map(|s| s.to_string()).collect());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn non_finite_values_read_back_as_nan() {
        let d = tmpdir("nan");
        let mut s = sample(0, 2, false);
        s.tau[1] = f64::NAN;
        s.e[0] = f64::INFINITY;
        let (m, _, _) = write(&d, &[s]);
        let back = read_mcap(&m).unwrap();
        assert!(back[0].tau[1].is_nan() && back[0].e[0].is_nan());
        assert_eq!(back[0].tau[0], s.tau[0]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn csv_has_documented_header_and_one_line_per_sample() {
        let d = tmpdir("csv");
        let samples: Vec<Sample> = (0..20).map(|k| sample(k, 2, true)).collect();
        let (_, c, _) = write(&d, &samples);
        let text = std::fs::read_to_string(&c).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 21);
        assert_eq!(
            lines[0],
            "t,cycle,q_d1,q_d2,qd_d1,qd_d2,qdd_d1,qdd_d2,q1,q2,qd1,qd2,tau1,tau2,e1,e2,err_norm,deadline_miss,\
             pos_d_x,pos_d_y,pos_d_z,quat_d_w,quat_d_x,quat_d_y,quat_d_z,pos_x,pos_y,pos_z,\
             quat_w,quat_x,quat_y,quat_z,clik_pos_err,clik_ori_err,tool_pos_err"
        );
        assert_eq!(lines[0], csv_header(2, true));
        let cols = lines[0].split(',').count();
        for (k, l) in lines[1..].iter().enumerate() {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), cols);
            let s = &samples[k];
            assert_eq!((v[0], v[1], v[2], v[13]), (s.t, s.cycle as f64, s.q_d[0], s.tau[1]));
            assert_eq!(v[16], s.err_norm());
            assert_eq!(v[17], if s.deadline_miss { 1.0 } else { 0.0 });
            assert_eq!(v[34], s.task.unwrap().tool_pos_err());
        }
        assert_eq!(csv_header(1, false), "t,cycle,q_d1,qd_d1,qdd_d1,q1,qd1,tau1,e1,err_norm,deadline_miss");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn push_counts_drops_when_full_and_nothing_is_lost_silently() {
        let rec = Recorder::with_capacity(None, None, true, 2).unwrap();
        let mut ok = 0;
        for k in 0..20_000 {
            ok += u64::from(rec.push(&sample(k, 6, false)));
        }
        let r = rec.finish().unwrap();
        assert_eq!(r.written, ok);
        assert_eq!(r.written + r.dropped, 20_000);
        assert_eq!(r.samples.len() as u64, r.written);
        assert!(r.samples.windows(2).all(|w| w[0].cycle < w[1].cycle));
    }

    #[test]
    fn unwritable_path_fails_at_construction() {
        let e = Recorder::new(Some(Path::new("/nonexistent-dir/x.mcap")), None, false).err().unwrap();
        assert!(e.to_string().contains("/nonexistent-dir/x.mcap"), "{e}");
    }

    #[test]
    fn truncated_mcap_is_an_error_naming_the_file() {
        let d = tmpdir("trunc");
        let samples: Vec<Sample> = (0..200).map(|k| sample(k, 3, false)).collect();
        let (m, _, _) = write(&d, &samples);
        let bytes = std::fs::read(&m).unwrap();
        for cut in [bytes.len() - 1, bytes.len() / 2, 40, 5, 0] {
            let t = d.join(format!("cut{cut}.mcap"));
            std::fs::write(&t, &bytes[..cut]).unwrap();
            let e = read_mcap(&t).unwrap_err();
            assert!(matches!(e, TelemetryError::Mcap { .. }), "cut {cut}: {e}");
            assert!(e.to_string().contains(&format!("cut{cut}.mcap")), "{e}");
        }
        let e = read_mcap(&d.join("missing.mcap")).unwrap_err();
        assert!(matches!(e, TelemetryError::Io { .. }), "{e}");
        std::fs::write(d.join("text.mcap"), "t,cycle\n0,0\n").unwrap();
        let e = read_mcap(&d.join("text.mcap")).unwrap_err();
        assert!(e.to_string().contains("magic"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// An MCAP file with the given `(topic, encoding, data)` messages, all at cycle 0.
    fn handmade(path: &Path, msgs: &[(&str, &str, &str)]) {
        let f = BufWriter::new(File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new().compression(None).create(f).unwrap();
        for (i, (topic, enc, data)) in msgs.iter().enumerate() {
            let ch = w.add_channel(0, topic, enc, &BTreeMap::new()).unwrap();
            let h = mcap::records::MessageHeader { channel_id: ch, sequence: i as u32, log_time: 0, publish_time: 0 };
            w.write_to_known_channel(&h, data.as_bytes()).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn wrong_json_is_an_error_naming_the_topic() {
        let d = tmpdir("json");
        let p = d.join("bad.mcap");
        handmade(
            &p,
            &[
                (TOPIC_CYCLE, "json", r#"{"t": 0.0, "cycle": 0, "deadline_miss": false}"#),
                (TOPIC_ACTUAL, "json", "{not json"),
            ],
        );
        let e = read_mcap(&p).unwrap_err();
        assert!(matches!(&e, TelemetryError::Json { topic, .. } if topic == TOPIC_ACTUAL), "{e}");
        assert!(e.to_string().contains("bad.mcap") && e.to_string().contains(TOPIC_ACTUAL), "{e}");

        handmade(&p, &[(TOPIC_COMMANDS, "json", r#"{"t": 0.0, "cycle": 0, "effort": "high"}"#)]);
        let e = read_mcap(&p).unwrap_err();
        assert!(matches!(&e, TelemetryError::Json { topic, .. } if topic == TOPIC_COMMANDS), "{e}");

        handmade(
            &p,
            &[(
                TOPIC_TASK,
                "json",
                r#"{"t": 0.0, "cycle": 0, "pos_d": [1, 2], "quat_d": [1,0,0,0], "pos": [0,0,0], "quat": [1,0,0,0], "clik_pos_err": 0, "clik_ori_err": 0}"#,
            )],
        );
        let e = read_mcap(&p).unwrap_err();
        assert!(matches!(&e, TelemetryError::Json { topic, .. } if topic == TOPIC_TASK), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn inconsistent_logs_are_errors_saying_what_is_wrong() {
        let d = tmpdir("format");
        let p = d.join("f.mcap");
        handmade(&p, &[(TOPIC_CYCLE, "json", r#"{"t": 0.0, "cycle": 0, "deadline_miss": false}"#)]);
        let e = read_mcap(&p).unwrap_err().to_string();
        assert!(e.contains("cycle 0") && e.contains("no message on /joint_states/desired"), "{e}");

        handmade(&p, &[("/other", "json", "{}")]);
        let e = read_mcap(&p).unwrap_err().to_string();
        assert!(e.contains("not a modrob telemetry log"), "{e}");

        handmade(&p, &[(TOPIC_CYCLE, "cbor", "xx")]);
        let e = read_mcap(&p).unwrap_err().to_string();
        assert!(e.contains("encoding"), "{e}");

        let j = |body: &str| format!(r#"{{"t": 0.0, "cycle": 0, {body}}}"#);
        let msgs = [
            j(r#""position": [1, 2], "velocity": [0, 0], "acceleration": [0, 0]"#),
            j(r#""position": [1, 2], "velocity": [0, 0]"#),
            j(r#""effort": [1, 2, 3]"#),
            j(r#""position": [0, 0], "norm": 0"#),
            j(r#""deadline_miss": true"#),
        ];
        let topics = [TOPIC_DESIRED, TOPIC_ACTUAL, TOPIC_COMMANDS, TOPIC_ERRORS, TOPIC_CYCLE];
        let list: Vec<(&str, &str, &str)> = topics.iter().zip(&msgs).map(|(t, m)| (*t, "json", m.as_str())).collect();
        handmade(&p, &list);
        let e = read_mcap(&p).unwrap_err().to_string();
        assert!(e.contains("/joint_commands effort has 3 entries"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
