//! `protocol/modrob.dbc` against the Rust definitions: a small DBC reader (only `BO_`, `SG_` and
//! the `VFrameFormat` attribute) checks that every message of [`MESSAGES`] is in the file with the
//! same identifier, length, sender and signals, and nothing else is. The DBC is generated from the
//! same table by the ignored test `write_dbc` (`cargo test -p modrob-protocol write_dbc -- --ignored`).

use super::cyclic::{self, DriveState, Feedback};
use super::ids::MAX_NODES;
use super::messages::{MessageDef, Sender, MESSAGES};
use super::signal::{Mux, Signal};
use std::format;
use std::string::{String, ToString};
use std::vec::Vec;

const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/modrob.dbc");

/// (identifier, DBC name) of every concrete message.
fn expand(d: &MessageDef) -> Vec<(u16, String)> {
    if d.per_node {
        (1..=MAX_NODES as u16).map(|n| (d.id + n, format!("{}_N{n}", d.name))).collect()
    } else {
        std::vec![(d.id, d.name.to_string())]
    }
}

fn sender(s: Sender) -> &'static str {
    match s {
        Sender::Host => "Host",
        Sender::Module => "Module",
    }
}

fn value_tables(msg: &str, sig: &str) -> Option<&'static str> {
    match (msg, sig) {
        (_, "DriveState") => {
            Some(r#"0 "SwitchOnDisabled" 1 "ReadyToSwitchOn" 2 "OperationEnabled" 3 "QuickStopActive" 4 "Fault""#)
        }
        (m, "State") if m.starts_with("HEARTBEAT") => {
            Some(r#"0 "BootUp" 4 "Stopped" 5 "Operational" 127 "PreOperational""#)
        }
        (m, "Control") if m.starts_with("DRIVE") => Some(
            r#"0 "DisableVoltage" 1 "Shutdown" 2 "EnableOperation" 3 "DisableOperation" 4 "QuickStop" 5 "FaultReset""#,
        ),
        ("NMT", "Command") => {
            Some(r#"1 "Start" 2 "Stop" 128 "EnterPreOperational" 129 "ResetNode" 130 "ResetCommunication""#)
        }
        (m, "AuxKind") if m.starts_with("FEEDBACK") || m.starts_with("ELASTIC_FEEDBACK") => {
            Some(r#"0 "None" 1 "Torque" 2 "Deflection" 3 "Current""#)
        }
        _ => None,
    }
}

fn generate() -> String {
    let mut s = String::new();
    s += "VERSION \"modrob CAN protocol 1 (generated from protocol/src/can/messages.rs)\"\n\n";
    s += "NS_ :\n\tCM_\n\tBA_DEF_\n\tBA_\n\tVAL_\n\tBA_DEF_DEF_\n\nBS_:\n\nBU_: Host Module\n\n";
    let mut vals = String::new();
    let mut attrs = String::new();
    for d in MESSAGES {
        let receiver = if d.sender == Sender::Host { "Module" } else { "Host" };
        for (id, name) in expand(d) {
            s += &format!("BO_ {id} {name}: {} {}\n", d.len, sender(d.sender));
            for g in d.signals {
                let mux = match g.mux {
                    Mux::None => String::new(),
                    Mux::Switch => " M".to_string(),
                    Mux::Value(v) => format!(" m{v}"),
                };
                let (lo, hi) = g.raw_range();
                s += &format!(
                    " SG_ {}{mux} : {}|{}@1{} ({},0) [{}|{}] \"{}\" {receiver}\n",
                    g.name,
                    g.start,
                    g.len,
                    if g.signed { '-' } else { '+' },
                    g.factor,
                    lo as f64 * g.factor,
                    hi as f64 * g.factor,
                    g.unit
                );
                if let Some(t) = value_tables(&name, g.name) {
                    vals += &format!("VAL_ {id} {} {t} ;\n", g.name);
                }
            }
            s += "\n";
            if d.fd {
                attrs += &format!("BA_ \"VFrameFormat\" BO_ {id} 14;\n");
            }
        }
    }
    s += "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";\n";
    s += "BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";\n";
    s += &attrs;
    s += &vals;
    s
}

#[derive(Debug, PartialEq)]
struct DbcSignal {
    name: String,
    mux: Option<String>,
    start: u16,
    len: u8,
    intel: bool,
    signed: bool,
    factor: f64,
    unit: String,
}

#[derive(Debug)]
struct DbcMessage {
    id: u16,
    name: String,
    len: u8,
    sender: String,
    signals: Vec<DbcSignal>,
    fd: bool,
}

/// Reads the `BO_`/`SG_` lines and `VFrameFormat` attributes of a DBC text.
fn parse_dbc(text: &str) -> Result<Vec<DbcMessage>, String> {
    let mut out: Vec<DbcMessage> = Vec::new();
    for (no, line) in text.lines().enumerate() {
        let err = |what: &str| format!("line {}: {what}: {line}", no + 1);
        let t = line.trim();
        if let Some(rest) = t.strip_prefix("BO_ ") {
            // BO_ <id> <name>: <len> <sender>
            let (head, tail) = rest.split_once(':').ok_or_else(|| err("BO_ without ':'"))?;
            let mut h = head.split_whitespace();
            let id: u32 = h.next().and_then(|x| x.parse().ok()).ok_or_else(|| err("id"))?;
            let name = h.next().ok_or_else(|| err("name"))?.to_string();
            let mut tl = tail.split_whitespace();
            let len: u8 = tl.next().and_then(|x| x.parse().ok()).ok_or_else(|| err("length"))?;
            let sender = tl.next().ok_or_else(|| err("sender"))?.to_string();
            if id > 0x7FF {
                return Err(err("extended identifier"));
            }
            out.push(DbcMessage { id: id as u16, name, len, sender, signals: Vec::new(), fd: false });
        } else if let Some(rest) = t.strip_prefix("SG_ ") {
            // SG_ <name> [M|mN] : <start>|<len>@<order><sign> (<factor>,<offset>) [min|max] "unit" rx
            let msg = out.last_mut().ok_or_else(|| err("SG_ before BO_"))?;
            let (head, tail) = rest.split_once(" : ").ok_or_else(|| err("SG_ without ' : '"))?;
            let mut h = head.split_whitespace();
            let name = h.next().ok_or_else(|| err("signal name"))?.to_string();
            let mux = h.next().map(|m| m.to_string());
            let mut tl = tail.split_whitespace();
            let layout = tl.next().ok_or_else(|| err("layout"))?;
            let (start, rest) = layout.split_once('|').ok_or_else(|| err("layout |"))?;
            let (len, order) = rest.split_once('@').ok_or_else(|| err("layout @"))?;
            let scale = tl.next().ok_or_else(|| err("scale"))?;
            let factor = scale
                .trim_start_matches('(')
                .split(',')
                .next()
                .and_then(|f| f.parse().ok())
                .ok_or_else(|| err("factor"))?;
            let _range = tl.next();
            let unit = tl.next().ok_or_else(|| err("unit"))?.trim_matches('"').to_string();
            msg.signals.push(DbcSignal {
                name,
                mux,
                start: start.parse().map_err(|_| err("start"))?,
                len: len.parse().map_err(|_| err("len"))?,
                intel: order.starts_with('1'),
                signed: order.ends_with('-'),
                factor,
                unit,
            });
        } else if let Some(rest) = t.strip_prefix("BA_ \"VFrameFormat\" BO_ ") {
            let mut p = rest.trim_end_matches(';').split_whitespace();
            let id: u16 = p.next().and_then(|x| x.parse().ok()).ok_or_else(|| err("attr id"))?;
            let v: u8 = p.next().and_then(|x| x.parse().ok()).ok_or_else(|| err("attr value"))?;
            let m = out.iter_mut().find(|m| m.id == id).ok_or_else(|| err("attribute for unknown message"))?;
            m.fd = v == 14 || v == 15;
        }
    }
    Ok(out)
}

fn expected(g: &Signal) -> DbcSignal {
    DbcSignal {
        name: g.name.to_string(),
        mux: match g.mux {
            Mux::None => None,
            Mux::Switch => Some("M".to_string()),
            Mux::Value(v) => Some(format!("m{v}")),
        },
        start: g.start,
        len: g.len,
        intel: true,
        signed: g.signed,
        factor: g.factor,
        unit: g.unit.to_string(),
    }
}

fn dbc() -> Vec<DbcMessage> {
    let text = std::fs::read_to_string(DBC_PATH).expect("protocol/modrob.dbc missing: run write_dbc");
    parse_dbc(&text).unwrap()
}

#[test]
fn dbc_file_matches_the_rust_message_definitions() {
    let file = dbc();
    let mut expected_count = 0;
    for d in MESSAGES {
        for (id, name) in expand(d) {
            expected_count += 1;
            let m = file.iter().find(|m| m.id == id).unwrap_or_else(|| panic!("{name} ({id:#x}) missing from the DBC"));
            assert_eq!(m.name, name);
            assert_eq!(m.len, d.len, "{name} length");
            assert_eq!(m.sender, sender(d.sender), "{name} sender");
            assert_eq!(m.fd, d.fd, "{name} frame format");
            assert_eq!(m.signals.len(), d.signals.len(), "{name} signal count");
            for g in d.signals {
                let s =
                    m.signals.iter().find(|s| s.name == g.name).unwrap_or_else(|| panic!("{name}.{} missing", g.name));
                assert_eq!(*s, expected(g), "{name}.{}", g.name);
            }
        }
    }
    assert_eq!(file.len(), expected_count, "the DBC has messages the Rust side does not define");
    let mut ids: Vec<u16> = file.iter().map(|m| m.id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), file.len(), "duplicate identifiers in the DBC");
}

/// Decodes frames the Rust encoder produced with the DBC's own signal definitions and an
/// independent bit extractor — what a CAN tool would show.
#[test]
fn dbc_signals_decode_rust_encoded_frames() {
    fn extract(data: &[u8], s: &DbcSignal) -> f64 {
        let mut raw: u64 = 0;
        for b in 0..s.len as usize {
            let pos = s.start as usize + b;
            raw |= (((data[pos / 8] >> (pos % 8)) & 1) as u64) << b;
        }
        let v = if s.signed && raw >> (s.len - 1) & 1 == 1 { raw as i64 - (1i64 << s.len) } else { raw as i64 };
        v as f64 * s.factor
    }
    let file = dbc();
    let fb = Feedback {
        drive: DriveState::QuickStopActive,
        warning: false,
        aux_kind: cyclic::AuxKind::Torque,
        cycle_mod4: 2,
        position: Feedback::position_from_rad(-1.25),
        velocity: Feedback::velocity_from_rad_s(2.5),
        aux: -1234,
    };
    let mut buf = [0u8; 8];
    fb.emit(&mut buf).unwrap();
    let m = file.iter().find(|m| m.name == "FEEDBACK_N3").unwrap();
    let sig = |n: &str| m.signals.iter().find(|s| s.name == n).unwrap();
    assert_eq!(extract(&buf, sig("Position")), -1.25);
    assert_eq!(extract(&buf, sig("Velocity")), 2.5);
    assert_eq!(extract(&buf, sig("DriveState")), 3.0);
    assert_eq!(extract(&buf, sig("CycleMod4")), 2.0);
    assert_eq!(extract(&buf, sig("Aux")), -1234.0);

    let mf = cyclic::MotorFeedback {
        drive: DriveState::OperationEnabled,
        warning: true,
        cycle_mod4: 1,
        position: Feedback::position_from_rad(0.375),
        velocity: cyclic::MotorFeedback::velocity_from_rad_s(-7.5),
    };
    mf.emit(&mut buf).unwrap();
    let m = file.iter().find(|m| m.name == "MOTOR_FEEDBACK_N5").unwrap();
    assert_eq!(m.id, 0x285);
    let sig = |n: &str| m.signals.iter().find(|s| s.name == n).unwrap();
    assert_eq!(extract(&buf, sig("MotorPosition")), 0.375);
    assert_eq!(extract(&buf, sig("MotorVelocity")), -7.5);
    assert_eq!(extract(&buf, sig("DriveState")), 2.0);
    assert_eq!(extract(&buf, sig("Warning")), 1.0);
    assert_eq!(extract(&buf, sig("CycleMod4")), 1.0);

    let ef = cyclic::ElasticFeedback {
        link: fb,
        motor_position: Feedback::position_from_rad(-1.5),
        motor_velocity: cyclic::MotorFeedback::velocity_from_rad_s(0.125),
    };
    let mut buf16 = [0u8; 16];
    assert_eq!(ef.emit(&mut buf16), Ok(16));
    let m = file.iter().find(|m| m.name == "ELASTIC_FEEDBACK_N7").unwrap();
    assert_eq!((m.id, m.len, m.fd), (0x1C7, 16, true));
    let sig = |n: &str| m.signals.iter().find(|s| s.name == n).unwrap();
    assert_eq!(extract(&buf16, sig("Position")), -1.25);
    assert_eq!(extract(&buf16, sig("Velocity")), 2.5);
    assert_eq!(extract(&buf16, sig("DriveState")), 3.0);
    assert_eq!(extract(&buf16, sig("AuxKind")), 1.0);
    assert_eq!(extract(&buf16, sig("Aux")), -1234.0);
    assert_eq!(extract(&buf16, sig("MotorPosition")), -1.5);
    assert_eq!(extract(&buf16, sig("MotorVelocity")), 0.125);

    let cmd = cyclic::ClassicCommand { frame: 1, setpoints: heapless::Vec::from_slice(&[16384, -8192]).unwrap() };
    cmd.emit(&mut buf).unwrap();
    let m = file.iter().find(|m| m.name == "CMD1").unwrap();
    let tau5 = m.signals.iter().find(|s| s.name == "Tau05").unwrap();
    assert_eq!(extract(&buf, tau5), -0.25);
}

#[test]
fn dbc_reader_rejects_malformed_lines() {
    assert!(parse_dbc(" SG_ X : 0|8@1+ (1,0) [0|1] \"\" Host").is_err(), "signal before message");
    assert!(parse_dbc("BO_ 12 X 8 Host").is_err(), "no colon");
    assert!(parse_dbc("BO_ 4096 X: 8 Host").is_err(), "extended id");
    assert_eq!(
        parse_dbc("BO_ 1 A: 2 Host\n SG_ S : 3|4@1- (0.5,0) [0|1] \"m\" Module").unwrap()[0].signals[0].start,
        3
    );
}

#[test]
#[ignore = "regenerates protocol/modrob.dbc"]
fn write_dbc() {
    std::fs::write(DBC_PATH, generate()).unwrap();
}

#[test]
fn dbc_file_is_current() {
    // The committed file must be what the generator writes today (otherwise: run write_dbc).
    let text = std::fs::read_to_string(DBC_PATH).unwrap();
    assert!(text == generate(), "protocol/modrob.dbc is stale: cargo test -p modrob-protocol write_dbc -- --ignored");
}
