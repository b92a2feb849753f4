//! Re-assembly scripts for emulated runs (`modrob run --reassemble SCRIPT`): unplug, plug, power
//! cycle and swap modules of the [`sim::emulator::Emulator`] at given bus times, to exercise the
//! coordinator's re-assembly (thesis §2.1: the arm is re-configured and runs a controller
//! synthesized for the new assembly; [`crate::coordinator::run`]).
//!
//! # Grammar
//!
//! One event per line; a `#` at the start of a line or after whitespace starts a comment (to the
//! end of the line; a `#` inside a field is a serial, below); blank lines are ignored.
//! Fields are separated by whitespace:
//!
//! ```text
//! line   := TIME VERB ARGS
//! TIME   := bus time in seconds (decimal, finite, ≥ 0); times never decrease down the file
//! VERB ARGS :=
//!     unplug K              unplug module K (0-based chain index) and every module after it
//!   | plug K                plug modules ..=K back in (those unplugged power up afresh)
//!   | plug all              plug every module in
//!   | power-cycle K         power-cycle module K (reboots from flash; stays mounted)
//!   | swap K MOD            replace module K by MOD; the modules after K go back on behind it
//!                           (same types, connectors and serials); the new chain is plugged in
//!   | replace K MOD...      replace modules K.. by the list MOD... (at least one); plugged in
//! K      := decimal module index
//! MOD    := CATALOG:TYPE[@CONNECTOR][#SERIAL]
//!             CATALOG   a built-in catalog name (`kit`, `lwa4p`, …: `modrob assemblies`)
//!             TYPE      a module type name of that catalog (e.g. `kit-link-straight`)
//!             CONNECTOR the output connector its successor hangs on (default 0)
//!             SERIAL    its serial number, decimal or 0x-hex (default 0x5357_LLII: LL the
//!                       line number mod 256, II the module's position in the list)
//! ```
//!
//! For example, on `kit/V` (6 DOF):
//!
//! ```text
//! 2.0  unplug 6                        # the two-axis wrist and the gripper come off: 4 DOF
//! 4.0  plug all                        # and go back on: 6 DOF
//! 6.0  swap 2 kit:kit-link-straight    # the revolute joint 1 becomes a straight link: 5 DOF
//! ```
//!
//! A swap or replace is done in one instant: modules `K..` are taken off (the plant loses their
//! bodies), the new ones are mounted at rest at q = 0 and powered up (see
//! [`sim::emulator::Emulator::reassemble`]). An event whose module index is out of range for the
//! emulator at that time does nothing and is recorded as failed in [`Script::log`].
//!
//! Parsing ([`Script::parse`]) is total: any text gives a script or a [`ScriptError`] naming the
//! line, the field and the value.

use crate::coordinator::bus::EmuBus;
use crate::model::catalog::builtin_catalog;
use protocol::ModuleData;
use sim::bus::Medium;

/// What one event does (module indices are 0-based chain positions).
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// `unplug K`.
    Unplug(usize),
    /// `plug K` (`usize::MAX` for `plug all`).
    Plug(usize),
    /// `power-cycle K`.
    PowerCycle(usize),
    /// `swap K MOD`: module K replaced, the tail after it kept.
    Swap(usize, Box<NewModule>),
    /// `replace K MOD...`: modules K.. replaced by the list.
    Replace(usize, Vec<NewModule>),
}

/// A module named by a script (`CATALOG:TYPE[@CONNECTOR][#SERIAL]`), resolved from its catalog.
#[derive(Clone, Debug, PartialEq)]
pub struct NewModule {
    /// As written, e.g. `kit:kit-link-straight`.
    pub name: String,
    /// The catalog module's data, `identity.serial` set to `serial`.
    pub data: ModuleData<f64>,
    /// Output connector its successor hangs on.
    pub connector: usize,
    /// Serial number of the new physical module.
    pub serial: u32,
}

/// One scripted event.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptEvent {
    /// Bus time at which it happens, s.
    pub t_s: f64,
    /// 1-based line number in the script.
    pub line: usize,
    /// What happens.
    pub action: Action,
}

/// A parse error: line (1-based), field and the offending value.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}, {field} `{value}`: {reason}")]
pub struct ScriptError {
    /// 1-based line number (0: the file could not be read).
    pub line: usize,
    /// `time`, `verb`, `module`, `module type`, `catalog`, `connector`, `serial` or `arguments`.
    pub field: &'static str,
    /// The offending value as written (empty when missing).
    pub value: String,
    /// What is wrong with it.
    pub reason: String,
}

/// A parsed re-assembly script and how far it has been applied.
#[derive(Clone, Debug, PartialEq)]
pub struct Script {
    /// The events, in file order (times non-decreasing).
    pub events: Vec<ScriptEvent>,
    /// Events applied so far.
    next: usize,
    /// Per applied event: bus time of application (s), line, and `Ok` or why it did nothing.
    pub log: Vec<(f64, usize, Result<(), String>)>,
}

fn err(line: usize, field: &'static str, value: &str, reason: impl Into<String>) -> ScriptError {
    ScriptError { line, field, value: value.to_string(), reason: reason.into() }
}

fn parse_index(line: usize, s: Option<&str>) -> Result<usize, ScriptError> {
    let s = s.ok_or_else(|| err(line, "module", "", "missing module index"))?;
    s.parse::<usize>().map_err(|_| err(line, "module", s, "not a module index (0, 1, 2, …)"))
}

fn parse_module(line: usize, pos: usize, s: &str) -> Result<NewModule, ScriptError> {
    let (rest, serial) = match s.split_once('#') {
        Some((r, v)) => {
            let parsed = match v.strip_prefix("0x").or_else(|| v.strip_prefix("0X")) {
                Some(h) => u32::from_str_radix(&h.replace('_', ""), 16).ok(),
                None => v.replace('_', "").parse::<u32>().ok(),
            };
            (r, Some(parsed.ok_or_else(|| err(line, "serial", v, "not a u32 (decimal or 0x-hex)"))?))
        }
        None => (s, None),
    };
    let (rest, connector) = match rest.split_once('@') {
        Some((r, c)) => (r, c.parse::<usize>().map_err(|_| err(line, "connector", c, "not a connector index"))?),
        None => (rest, 0),
    };
    let (cat, ty) = rest.split_once(':').ok_or_else(|| err(line, "module type", s, "expected CATALOG:TYPE"))?;
    let catalog = builtin_catalog(cat).ok_or_else(|| err(line, "catalog", cat, "no such built-in catalog"))?;
    let m = catalog
        .module(ty)
        .ok_or_else(|| err(line, "module type", ty, format!("no such module type in catalog `{cat}`")))?;
    if connector >= m.data.connector_count() {
        return Err(err(
            line,
            "connector",
            &connector.to_string(),
            format!("`{ty}` has {} output connector(s)", m.data.connector_count()),
        ));
    }
    let serial = serial.unwrap_or(0x5357_0000 | ((line as u32 & 0xFF) << 8) | (pos as u32 & 0xFF));
    let mut data = m.data.clone();
    data.identity.serial = serial;
    Ok(NewModule { name: s.to_string(), data, connector, serial })
}

impl Script {
    /// Parses a script (see the module doc for the grammar).
    pub fn parse(text: &str) -> Result<Script, ScriptError> {
        let mut events = Vec::new();
        let mut last_t = 0.0f64;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            // `#` also introduces a serial inside MOD: a comment starts at a `#` at the line start
            // or after whitespace.
            let cut = raw
                .char_indices()
                .find(|&(p, c)| c == '#' && raw[..p].chars().next_back().is_none_or(char::is_whitespace))
                .map_or(raw.len(), |(p, _)| p);
            let body = &raw[..cut];
            let mut f = body.split_whitespace();
            let Some(t) = f.next() else { continue };
            let t_s: f64 = t.parse().map_err(|_| err(line, "time", t, "not a number of seconds"))?;
            if !t_s.is_finite() || t_s < 0.0 {
                return Err(err(line, "time", t, "must be finite and ≥ 0"));
            }
            if t_s < last_t {
                return Err(err(line, "time", t, format!("before the previous event's {last_t} s")));
            }
            last_t = t_s;
            let verb = f
                .next()
                .ok_or_else(|| err(line, "verb", "", "missing verb (unplug, plug, power-cycle, swap, replace)"))?;
            let action = match verb {
                "unplug" => Action::Unplug(parse_index(line, f.next())?),
                "plug" => match f.next() {
                    Some("all") => Action::Plug(usize::MAX),
                    k => Action::Plug(parse_index(line, k)?),
                },
                "power-cycle" => Action::PowerCycle(parse_index(line, f.next())?),
                "swap" => {
                    let k = parse_index(line, f.next())?;
                    let m = f.next().ok_or_else(|| err(line, "module type", "", "missing CATALOG:TYPE"))?;
                    Action::Swap(k, Box::new(parse_module(line, 0, m)?))
                }
                "replace" => {
                    let k = parse_index(line, f.next())?;
                    let list =
                        f.by_ref().enumerate().map(|(p, m)| parse_module(line, p, m)).collect::<Result<Vec<_>, _>>()?;
                    if list.is_empty() {
                        return Err(err(
                            line,
                            "module type",
                            "",
                            "replace needs at least one CATALOG:TYPE (use unplug to shorten the chain)",
                        ));
                    }
                    Action::Replace(k, list)
                }
                v => return Err(err(line, "verb", v, "expected unplug, plug, power-cycle, swap or replace")),
            };
            let extra: Vec<&str> = f.collect();
            if !extra.is_empty() {
                return Err(err(line, "arguments", &extra.join(" "), format!("too many arguments for `{verb}`")));
            }
            events.push(ScriptEvent { t_s, line, action });
        }
        Ok(Script { events, next: 0, log: Vec::new() })
    }

    /// Reads and parses a script file (I/O errors as line 0).
    pub fn from_file(path: &std::path::Path) -> Result<Script, ScriptError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| err(0, "file", &path.display().to_string(), e.to_string()))?;
        Script::parse(&text)
    }

    /// Whether every event has been applied.
    pub fn finished(&self) -> bool {
        self.next >= self.events.len()
    }

    /// Applies the events whose time has come (`t_s` ≥ their time, bus time in s), in order; to
    /// be called once per control cycle (as [`crate::coordinator::run::Hooks::tick`]).
    pub fn tick<M: Medium + 'static>(&mut self, bus: &mut EmuBus<M>, t_s: f64) {
        while let Some(e) = self.events.get(self.next) {
            if e.t_s > t_s {
                break;
            }
            let r = apply(&e.action, bus.emulator_mut());
            self.log.push((t_s, e.line, r));
            self.next += 1;
        }
    }
}

fn apply<M: Medium + 'static>(a: &Action, emu: &mut sim::emulator::Emulator<M>) -> Result<(), String> {
    let n = emu.modules();
    let check = |k: usize| if k < n { Ok(()) } else { Err(format!("module {k}: the chain has {n} module(s)")) };
    match a {
        Action::Unplug(k) => {
            check(*k)?;
            emu.unplug(*k);
        }
        Action::Plug(k) => {
            if *k != usize::MAX {
                check(*k)?;
            }
            emu.plug((*k).min(n.saturating_sub(1)));
        }
        Action::PowerCycle(k) => {
            check(*k)?;
            emu.power_cycle(*k);
        }
        Action::Swap(k, m) => {
            check(*k)?;
            let mut tail = vec![(m.data.clone(), m.connector, m.serial)];
            for j in k + 1..n {
                let (d, c) = emu.module_data(j);
                tail.push((d.clone(), c, emu.serial(j)));
            }
            emu.reassemble(*k, &tail).map_err(|e| e.to_string())?;
            emu.plug(emu.modules() - 1);
        }
        Action::Replace(k, list) => {
            check(*k)?;
            let tail: Vec<_> = list.iter().map(|m| (m.data.clone(), m.connector, m.serial)).collect();
            emu.reassemble(*k, &tail).map_err(|e| e.to_string())?;
            emu.plug(emu.modules() - 1);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_verb_with_comments_and_module_references() {
        let s = Script::parse(
            "# a comment line\n\n2.0  unplug 3   # trailing comment\n2.5 plug 3\n2.5 plug all\n3 power-cycle 1\n4.0 swap 3 kit:kit-link-straight\n5 replace 2 kit:kit-joint1@0#0x10 kit:kit-gripper#77\n",
        )
        .unwrap();
        let a: Vec<_> = s.events.iter().map(|e| (e.t_s, e.line)).collect();
        assert_eq!(a, [(2.0, 3), (2.5, 4), (2.5, 5), (3.0, 6), (4.0, 7), (5.0, 8)]);
        assert_eq!(s.events[0].action, Action::Unplug(3));
        assert_eq!(s.events[2].action, Action::Plug(usize::MAX));
        assert_eq!(s.events[3].action, Action::PowerCycle(1));
        let Action::Swap(3, m) = &s.events[4].action else { panic!() };
        assert_eq!((m.data.identity.name.as_str(), m.connector, m.serial), ("kit-link-straight", 0, 0x5357_0700));
        let Action::Replace(2, l) = &s.events[5].action else { panic!() };
        assert_eq!(l.iter().map(|m| m.serial).collect::<Vec<_>>(), [0x10, 77]);
    }

    #[test]
    fn bad_input_names_line_field_and_value() {
        let e = |t: &str| Script::parse(t).unwrap_err();
        let cases: [(&str, usize, &str, &str); 12] = [
            ("abc unplug 1", 1, "time", "abc"),
            ("-1 unplug 1", 1, "time", "-1"),
            ("inf unplug 1", 1, "time", "inf"),
            ("2 plug 1\n1 plug 1", 2, "time", "1"),
            ("1", 1, "verb", ""),
            ("1 explode 2", 1, "verb", "explode"),
            ("1 unplug x", 1, "module", "x"),
            ("1 unplug", 1, "module", ""),
            ("1 unplug 1 2", 1, "arguments", "2"),
            ("1 swap 2 nocat:kit-joint1", 1, "catalog", "nocat"),
            ("\n1 swap 2 kit:no-such", 2, "module type", "no-such"),
            ("1 swap 2 kit:kit-joint1@7", 1, "connector", "7"),
        ];
        for (text, line, field, value) in cases {
            let x = e(text);
            assert_eq!((x.line, x.field, x.value.as_str()), (line, field, value), "{text:?}: {x}");
        }
        let x = e("1 swap 2 kit:kit-joint1#zz");
        assert_eq!((x.field, x.value.as_str()), ("serial", "zz"));
        assert_eq!(e("1 replace 2").field, "module type");
        assert_eq!(e("1 swap 2 kit").field, "module type");
        assert!(e("1 unplug x").to_string().starts_with("line 1, module `x`"));
        // Total: arbitrary bytes never panic.
        for t in [
            "\u{0}",
            "1e400 plug 1",
            "1 plug 99999999999999999999999",
            "# only\n#",
            "1 swap 1 :",
            "1 replace 0 kit:kit-base@#",
        ] {
            let _ = Script::parse(t);
        }
        assert!(Script::parse("# only\n   \n").unwrap().events.is_empty());
    }

    #[test]
    fn ticks_apply_events_in_time_order_on_the_emulator() {
        let m = crate::model::catalog::load_assembly("kit/V", None).unwrap().modules;
        let mut bus = crate::coordinator::bus::emulate(&m, sim::emulator::EmulatorOptions::default()).unwrap();
        let mut s =
            Script::parse("0.001 unplug 6\n0.002 plug all\n0.003 swap 2 kit:kit-link-straight\n0.004 unplug 42")
                .unwrap();
        assert_eq!(bus.emulator().plant_dof(), 6);
        s.tick(&mut bus, 0.0);
        assert!(s.log.is_empty());
        s.tick(&mut bus, 0.001);
        assert_eq!((bus.emulator().plant_dof(), bus.emulator().is_plugged(6)), (4, false));
        s.tick(&mut bus, 0.0025);
        assert_eq!(bus.emulator().plant_dof(), 6);
        s.tick(&mut bus, 0.01);
        assert_eq!((bus.emulator().plant_dof(), bus.emulator().modules()), (5, m.len()));
        assert_eq!(
            bus.emulator().serial(3),
            crate::coordinator::bus::sim_serial(&m[3], 3),
            "the tail keeps its serials"
        );
        assert!(s.finished());
        assert_eq!(s.log.len(), 4);
        assert!(s.log[3].2.is_err());
    }
}
