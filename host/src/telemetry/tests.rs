//! Tests of telemetry: MCAP and CSV round trips, the bounded channel, schemas.

use super::*;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;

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
    let mut samples: Vec<Sample> = (0..1500).map(|k| sample(k, 4, k % 2 == 0)).collect();
    // Every third cycle also carries a motor side (an elastic arm's /joint_states/motor).
    for s in samples.iter_mut().filter(|s| s.cycle % 3 == 0) {
        let mut m = MotorState { theta: [0.0; MAX_DOF], theta_d: [0.0; MAX_DOF] };
        for i in 0..s.n {
            m.theta[i] = s.q[i] + 1e-3 * (i as f64 + 0.5);
            m.theta_d[i] = s.qd[i] - 0.25;
        }
        s.motor = Some(m);
    }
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
