//! The MCAP side of telemetry: one JSON channel per quantity with its JSON schema (table in
//! [`super`]), the file sink of the writer thread, and [`read_mcap`], which reassembles samples.

use super::{MotorState, Sample, TaskSample, TelemetryError};
use crate::model::MAX_DOF;
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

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
/// Topic of the motor side of arms with elastic joints (θ, θ̇ link-referred).
pub const TOPIC_MOTOR: &str = "/joint_states/motor";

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
        (
            TOPIC_MOTOR,
            "modrob.MotorState",
            schema(
                "modrob.MotorState",
                &[
                    t(),
                    c(),
                    ("position", arr("motor position theta per joint, link-referred (motor angle / gear ratio), rad (m); q for rigid joints")),
                    ("velocity", arr("motor velocity per joint, link-referred, rad/s (m/s); qd for rigid joints")),
                ],
            ),
        ),
    ]
}

pub(super) struct McapSink {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    /// Channel ids in the order of [`channel_defs`].
    ids: [u16; 7],
    seq: u32,
    buf: Vec<u8>,
}

impl McapSink {
    pub(super) fn create(path: &Path) -> Result<Self, TelemetryError> {
        let file = File::create(path).map_err(|source| TelemetryError::Io { path: path.into(), source })?;
        let me = |source| TelemetryError::Mcap { path: path.into(), source };
        let opts = mcap::WriteOptions::new().compression(None).profile("").library("modrob");
        let mut w = opts.create(BufWriter::new(file)).map_err(me)?;
        let mut ids = [0u16; 7];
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

    pub(super) fn write(&mut self, s: &Sample) -> Result<(), TelemetryError> {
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
        if let Some(m) = &s.motor {
            self.put(6, t, &ActualOut { t, cycle, position: &m.theta[..n], velocity: &m.theta_d[..n] })?;
        }
        Ok(())
    }

    pub(super) fn finish(mut self) -> Result<(), TelemetryError> {
        let me = |source| TelemetryError::Mcap { path: self.path.clone(), source };
        self.w.finish().map_err(me)?;
        let mut inner = self.w.into_inner();
        inner.flush().map_err(|source| TelemetryError::Io { path: self.path.clone(), source })
    }
}

/// Reads a telemetry MCAP file written by [`Recorder`](crate::telemetry::Recorder) back into samples, ordered by cycle.
///
/// Every cycle must have a message on each of the five joint/cycle channels; `/task` and
/// `/joint_states/motor` are optional. Errors name the file and what was wrong: unreadable file, malformed or truncated
/// MCAP, bad JSON on a telemetry channel, inconsistent joint counts, a cycle missing a channel,
/// or no samples at all.
pub fn read_mcap(path: &Path) -> Result<Vec<Sample>, TelemetryError> {
    let bytes = std::fs::read(path).map_err(|source| TelemetryError::Io { path: path.into(), source })?;
    // mcap 0.26 (the newest release) subtracts an untrusted chunk length without a check
    // (`sans_io/linear_reader.rs`, "attempt to subtract with overflow" in a debug build, a
    // wrapped count in a release one); host/tests/fuzz_inputs.rs found it. A malformed file must
    // be an error naming the file, not a crash: the reader runs under catch_unwind.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse_mcap(path, &bytes))) {
        Ok(r) => r,
        Err(panic) => {
            let why = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into());
            Err(TelemetryError::Format {
                path: path.into(),
                what: format!("malformed MCAP (the mcap reader failed: {why})"),
            })
        }
    }
}

fn parse_mcap(path: &Path, bytes: &[u8]) -> Result<Vec<Sample>, TelemetryError> {
    let fmt = |what: String| TelemetryError::Format { path: path.into(), what };
    let stream =
        mcap::MessageStream::new(bytes).map_err(|source| TelemetryError::Mcap { path: path.into(), source })?;

    /// The messages of one cycle: the four joint channels, /cycle, /task.
    #[derive(Default)]
    struct Parts {
        joints: [Option<JointsIn>; 4],
        cycle: Option<CycleMsg>,
        task: Option<TaskSample>,
        motor: Option<JointsIn>,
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
            None if topic == TOPIC_MOTOR => 6,
            None => continue,
        };
        if m.channel.message_encoding != "json" {
            return Err(fmt(format!("{topic}: message encoding {:?}, expected \"json\"", m.channel.message_encoding)));
        }
        let json = |e| TelemetryError::Json { path: path.into(), topic: topic.into(), sequence: m.sequence, source: e };
        let dup = |cycle: u64| fmt(format!("cycle {cycle}: two messages on {topic}"));
        match k {
            6 => {
                let j: JointsIn = serde_json::from_slice(&m.data).map_err(json)?;
                let p = parts.entry(j.cycle).or_default();
                if p.motor.is_some() {
                    return Err(dup(j.cycle));
                }
                p.motor = Some(j);
            }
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
        if let Some(m) = p.motor {
            if m.position.len() != n || m.velocity.len() != n {
                return Err(fmt(format!(
                    "cycle {cycle}: {TOPIC_MOTOR} has {}/{} entries, {TOPIC_DESIRED} position has {n}",
                    m.position.len(),
                    m.velocity.len()
                )));
            }
            let mut ms = MotorState { theta: [0.0; MAX_DOF], theta_d: [0.0; MAX_DOF] };
            ms.theta[..n].copy_from_slice(&m.position);
            ms.theta_d[..n].copy_from_slice(&m.velocity);
            s.motor = Some(ms);
        }
        out.push(s);
    }
    if out.is_empty() {
        return Err(fmt("no messages on /cycle or /joint_* channels: not a modrob telemetry log".into()));
    }
    Ok(out)
}
