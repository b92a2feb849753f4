//! The coordinator's start-up: discovery in chain order, record upload, validation, synthesis.
//!
//! # Discovery (protocol `can::discovery`)
//!
//! Module 0's enable-in is driven by the host, so exactly one unaddressed module listens at a time.
//! The coordinator sends `Query`; the enabled module answers `Identify{serial, outputs}`; the
//! coordinator assigns it the next free address and the first joint slot (`Assign`), the module
//! acknowledges with its joint count `J` (it takes `J` consecutive addresses, at least one) and
//! boots up. Then `EnableSuccessor` on each output connector in turn, until one reports a module
//! present (`occupied`); that module is queried next. The chain ends at a module with no module
//! behind any connector. A module that is present behind an enabled connector but does not answer
//! within [`Options::timeout_us`] is *silent*.
//!
//! # Records
//!
//! Each record is uploaded over the block transfer (`can::transfer`), its CRC checked against
//! the module's `UploadEnd`, decoded, its serial compared with the discovered one, validated with
//! `protocol::validate`, and its joint count compared with the address acknowledgement. Then the
//! model is synthesized from the records in chain order.
//!
//! # Lost frames
//!
//! Every request is repeated up to [`Options::retries`] times when unanswered (all discovery and
//! transfer requests are idempotent). A block that stops short is acknowledged up to its last
//! in-order segment, so the module resends the rest; a failed upload or a CRC mismatch restarts
//! the upload. A lost address acknowledgement cannot be asked for again (an addressed module
//! ignores further assignments), so the chain is reset (`Reset`, sent twice) and walked again.

use crate::coordinator::bus::{BusError, CanBus};
use crate::coordinator::link::Link;
use crate::coordinator::records::{check_record, upload};
use crate::coordinator::trust::{Authenticity, Trust};
use crate::model::synthesis::{synthesize, Synthesis, SynthesisError};
use crate::model::ModuleInstance;
use protocol::can::discovery::{Command, Reply};
use protocol::can::ids::NodeId;
use protocol::can::transfer::transfer_crc;
use protocol::can::Message;
use protocol::{ModuleData, ModuleRecord};

/// Discovery options.
#[derive(Clone, Debug)]
pub struct Options {
    /// Number of modules expected in the chain, if known: fewer is [`DiscoverError::Missing`],
    /// more [`DiscoverError::Unexpected`].
    pub expected: Option<usize>,
    /// How long to wait for any one answer, µs.
    pub timeout_us: u64,
    /// Block size requested for record uploads.
    pub block_size: u8,
    /// Poll period while waiting, µs.
    pub poll_us: u64,
    /// How often an unanswered request is repeated (a frame may be lost on the bus); a record
    /// upload that fails is restarted as often.
    pub retries: u8,
    /// The maker key that the module keys of the service-mode challenge–response derive from
    /// ([`protocol::auth`]); `None`: record writes are refused
    /// ([`crate::coordinator::records::WriteError::NoMakerKey`]). Discovery and uploads need none.
    pub maker_key: Option<crate::coordinator::records::MakerKey>,
    /// Whose record signatures are accepted ([`crate::coordinator::trust`]); a record without a
    /// trusted signature is [`DiscoverError::Untrusted`]. Default: the built-in test maker on the
    /// in-process emulator only.
    pub trust: Trust,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            expected: None,
            timeout_us: 20_000,
            block_size: 32,
            poll_us: 100,
            retries: 2,
            maker_key: None,
            trust: Trust::default(),
        }
    }
}

/// One discovered module, in chain order.
#[derive(Clone, Debug, PartialEq)]
pub struct Discovered {
    /// Position in the chain (0-based).
    pub index: usize,
    /// First node address; the module occupies `joints.max(1)` consecutive addresses.
    pub address: NodeId,
    pub serial: u32,
    pub type_id: u16,
    /// Number of output connectors.
    pub outputs: u8,
    /// Output connector the next module hangs on (`None` for the last module).
    pub connector: Option<u8>,
    /// Joint count from the address acknowledgement.
    pub joints: u8,
    /// Index of its first joint in the arm.
    pub first_joint: u8,
    /// The record as uploaded (f32).
    pub record: ModuleRecord,
    /// Whose signature it carries ([`Trust::check`]).
    pub authenticity: Authenticity,
}

/// Everything discovery found.
#[derive(Clone, Debug)]
pub struct Discovery {
    pub modules: Vec<Discovered>,
    /// Synthesis input: the records as f64 with the connectors found.
    pub instances: Vec<ModuleInstance>,
    pub synthesis: Synthesis,
}

impl Discovery {
    pub fn dof(&self) -> usize {
        self.modules.iter().map(|m| m.joints as usize).sum()
    }
}

/// Why discovery failed.
#[derive(Debug, thiserror::Error)]
pub enum DiscoverError {
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("no module answered the discovery query within {timeout_us} µs")]
    NoModule { timeout_us: u64 },
    #[error("missing module: the chain ends after {found} module(s), {expected} expected")]
    Missing { found: usize, expected: usize },
    #[error("unexpected module {} (serial {serial}): {expected} module(s) expected", .index + 1)]
    Unexpected { index: usize, serial: u32, expected: usize },
    #[error("duplicate serial {serial}: module {} has the serial of module {}", .index + 1, .first + 1)]
    Duplicate { index: usize, serial: u32, first: usize },
    #[error("silent module {}: present behind connector {connector} of module {} (serial {prev_serial}), enabled, but no {what} within {timeout_us} µs", .index + 1, .prev + 1)]
    Silent { index: usize, prev: usize, prev_serial: u32, connector: u8, what: &'static str, timeout_us: u64 },
    #[error("module {} (serial {serial}): no {what} within {timeout_us} µs", .index + 1)]
    NoAnswer { index: usize, serial: u32, what: &'static str, timeout_us: u64 },
    #[error("corrupt record of module {} (serial {serial}): {reason}", .index + 1)]
    Corrupt { index: usize, serial: u32, reason: String },
    #[error("untrusted record of module {} (serial {serial}): {reason}", .index + 1)]
    Untrusted { index: usize, serial: u32, reason: String },
    #[error("module {} (serial {serial}): upload aborted by the module with code {code:#010x}", .index + 1)]
    Aborted { index: usize, serial: u32, code: u32 },
    #[error("too many joints: module {} (serial {serial}) would need addresses beyond the node range", .index + 1)]
    Addresses { index: usize, serial: u32 },
    #[error("synthesis: {0}")]
    Synthesis(#[from] SynthesisError),
}

/// What the chain walk found per module before the upload.
struct Walked {
    address: NodeId,
    serial: u32,
    type_id: u16,
    outputs: u8,
    connector: Option<u8>,
    joints: u8,
    first_joint: u8,
}

fn walk<B: CanBus>(link: &mut Link<B>, opt: &Options) -> Result<Vec<Walked>, DiscoverError> {
    let (t, r) = (opt.timeout_us, opt.retries);
    let mut found: Vec<Walked> = Vec::new();
    let (mut address, mut first_joint) = (1usize, 0u8);
    loop {
        let index = found.len();
        let ident = link.ask(&Message::DiscoveryCommand(Command::Query), t, r, |m| match m {
            Message::DiscoveryReply(Reply::Identify { serial, type_id, outputs }) => {
                Some((*serial, *type_id, *outputs))
            }
            _ => None,
        })?;
        let Some((serial, type_id, outputs)) = ident else {
            return Err(match found.last() {
                None => DiscoverError::NoModule { timeout_us: t },
                Some(p) => DiscoverError::Silent {
                    index,
                    prev: index - 1,
                    prev_serial: p.serial,
                    connector: p.connector.unwrap_or(0),
                    what: "answer to the discovery query",
                    timeout_us: t,
                },
            });
        };
        if let Some(first) = found.iter().position(|f| f.serial == serial) {
            return Err(DiscoverError::Duplicate { index, serial, first });
        }
        if let Some(expected) = opt.expected {
            if index >= expected {
                return Err(DiscoverError::Unexpected { index, serial, expected });
            }
        }
        let node =
            u8::try_from(address).ok().and_then(NodeId::new).ok_or(DiscoverError::Addresses { index, serial })?;
        let joints = link
            .ask(
                &Message::DiscoveryCommand(Command::Assign { serial, address: node, first_joint }),
                t,
                r,
                |m| match m {
                    Message::DiscoveryReply(Reply::AddressAck { serial: s, address: a, joints })
                        if *s == serial && *a == node =>
                    {
                        Some(*joints)
                    }
                    _ => None,
                },
            )?
            .ok_or(DiscoverError::NoAnswer { index, serial, what: "address acknowledgement", timeout_us: t })?;
        let mut connector = None;
        for c in 0..outputs {
            let occupied = link
                .ask(&Message::DiscoveryCommand(Command::EnableSuccessor { address: node, connector: c }), t, r, |m| {
                    match m {
                        Message::DiscoveryReply(Reply::Successor { address: a, occupied, .. }) if *a == node => {
                            Some(*occupied)
                        }
                        _ => None,
                    }
                })?
                .ok_or(DiscoverError::NoAnswer { index, serial, what: "successor report", timeout_us: t })?;
            if occupied & (1 << c) != 0 {
                connector = Some(c);
                break;
            }
        }
        found.push(Walked { address: node, serial, type_id, outputs, connector, joints, first_joint });
        address += joints.max(1) as usize;
        first_joint = first_joint.saturating_add(joints);
        if connector.is_none() {
            break;
        }
    }
    if let Some(expected) = opt.expected {
        if found.len() < expected {
            return Err(DiscoverError::Missing { found: found.len(), expected });
        }
    }
    Ok(found)
}

/// How often [`reset_chain`] (and the run's re-assembly) sends each of its broadcasts: a lost
/// NMT frame leaves the modules operational, and operational modules ignore discovery, so one
/// loss would make the whole rediscovery fail (at 5 % frame loss: 1 in 20; sent three times:
/// 1 in 8000).
pub const RESET_REPEATS: usize = 3;

/// Makes every module forget its address so that the chain can be discovered again: NMT
/// enter-pre-operational to all (a module acts on discovery commands only when pre-operational,
/// e.g. not after a run), then discovery `Reset`, each sent [`RESET_REPEATS`] times, 2 and 5 ms
/// apart; drops what was received meanwhile. Call it with every drive disabled (a run's safe stop).
pub fn reset_chain<B: CanBus>(link: &mut Link<B>) -> Result<(), BusError> {
    use protocol::can::nmt::{NmtCommand, NmtCs};
    for _ in 0..RESET_REPEATS {
        link.send(&Message::Nmt(NmtCommand { cs: NmtCs::EnterPreOperational, node: None }))?;
        link.bus_mut().wait_us(2_000);
    }
    for _ in 0..RESET_REPEATS {
        link.send(&Message::DiscoveryCommand(Command::Reset))?;
        link.bus_mut().wait_us(5_000);
    }
    link.flush()
}

/// Discovers the chain on `link`, uploads and checks every record, synthesizes the model.
pub fn discover<B: CanBus>(link: &mut Link<B>, opt: &Options) -> Result<Discovery, DiscoverError> {
    // A lost address acknowledgement cannot be asked for again (an addressed module ignores
    // further assignments): reset the chain and walk it again.
    let mut attempt = 0;
    let walked = loop {
        match walk(link, opt) {
            Err(DiscoverError::NoAnswer { .. }) if attempt < opt.retries => {
                attempt += 1;
                for _ in 0..2 {
                    link.send(&Message::DiscoveryCommand(Command::Reset))?;
                    link.bus_mut().wait_us(opt.timeout_us.max(2_000) / 2);
                }
                link.flush()?;
            }
            r => break r?,
        }
    };
    let mut modules = Vec::new();
    for (index, w) in walked.into_iter().enumerate() {
        let mut attempt = 0;
        let (bytes, crc) = loop {
            let e = match upload(link, w.address, opt.block_size, opt.timeout_us, opt.retries)? {
                // A CRC mismatch may be a transfer hiccup: upload again; the last attempt's
                // mismatch is reported by `check_record`.
                Some(Ok((b, c))) if transfer_crc(&b) == c || attempt >= opt.retries => break (b, c),
                Some(Ok(_)) => DiscoverError::Corrupt { index, serial: w.serial, reason: "transfer CRC".into() },
                None => DiscoverError::NoAnswer {
                    index,
                    serial: w.serial,
                    what: "record upload",
                    timeout_us: opt.timeout_us,
                },
                Some(Err(code)) => DiscoverError::Aborted { index, serial: w.serial, code },
            };
            attempt += 1;
            if attempt > opt.retries {
                return Err(e);
            }
        };
        let record = check_record(index, w.serial, w.joints, &bytes, crc)?;
        let authenticity = opt
            .trust
            .check(&bytes, link.bus().in_process_emulator())
            .map_err(|reason| DiscoverError::Untrusted { index, serial: w.serial, reason })?;
        if let Some(c) = w.connector {
            let mut problems = Vec::new();
            protocol::validate::validate_connector(&record, c as usize, None, &mut |p| problems.push(p));
            if let Some(p) = problems.first() {
                return Err(DiscoverError::Corrupt {
                    index,
                    serial: w.serial,
                    reason: format!("successor on connector {c}: {p}"),
                });
            }
        }
        modules.push(Discovered {
            index,
            address: w.address,
            serial: w.serial,
            type_id: w.type_id,
            outputs: w.outputs,
            connector: w.connector,
            joints: w.joints,
            first_joint: w.first_joint,
            record,
            authenticity,
        });
    }
    let instances: Vec<ModuleInstance> = modules
        .iter()
        .map(|m| ModuleInstance {
            data: m.record.map(&|x: f32| x as f64) as ModuleData<f64>,
            connector: m.connector.unwrap_or(0) as usize,
        })
        .collect();
    let synthesis = synthesize(&instances)?;
    Ok(Discovery { modules, instances, synthesis })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::coordinator::bus::{emulate, sim_serial, EmuBus};
    use crate::model::catalog::load_assembly;
    use sim::bus::fault::{FaultInjector, Faults};
    use sim::emulator::{Emulator, EmulatorOptions};

    /// The modules of a built-in assembly (tests of the coordinator share it).
    pub(crate) fn asm(name: &str) -> Vec<ModuleInstance> {
        load_assembly(name, None).unwrap().modules
    }

    /// Discovery options with a 10 ms answer timeout and the emulator's test maker key.
    pub(crate) fn opts(expected: Option<usize>) -> Options {
        Options {
            expected,
            timeout_us: 10_000,
            maker_key: Some(crate::coordinator::records::MakerKey(sim::emulator::TEST_MAKER_KEY)),
            ..Options::default()
        }
    }

    /// A foreign or forged module answers discovery: its record is unsigned, or signed by a
    /// maker the coordinator does not trust. Discovery refuses it naming the module, unless
    /// `allow_unsigned`; a trusted-makers entry for that maker makes it acceptable.
    #[test]
    fn records_without_a_trusted_signature_are_refused_naming_the_module() {
        use crate::coordinator::trust::{Authenticity, Trust, TrustedMaker, TEST_MAKER_NAME};
        let m = asm("kit/II");
        let on = |record_maker: Option<protocol::auth::Key>, trust: Trust| {
            let o = EmulatorOptions { record_maker, ..EmulatorOptions::default() };
            let mut link = Link::new(emulate(&m, o).unwrap(), 100);
            discover(&mut link, &Options { trust, ..opts(Some(m.len())) })
        };
        let d = on(Some(sim::emulator::TEST_MAKER_KEY), Trust::default()).unwrap();
        assert!(d.modules.iter().all(|x| x.authenticity == Authenticity::Signed { maker: TEST_MAKER_NAME.into() }));
        let e = on(None, Trust::default()).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!(
                "untrusted record of module 1 (serial {}): the record is unsigned: refused",
                sim_serial(&m[0], 0)
            )),
            "{e}"
        );
        let rogue = [0x5a; 32];
        let e = on(Some(rogue), Trust::default()).unwrap_err().to_string();
        assert!(
            e.contains("untrusted record of module 1") && e.contains("signed by an untrusted maker key (id "),
            "{e}"
        );
        let lab = Trust { allow_unsigned: true, ..Trust::default() };
        let d = on(None, lab).unwrap();
        assert!(d.modules.iter().all(
            |x| matches!(&x.authenticity, Authenticity::Unverified { reason } if reason == "the record is unsigned")
        ));
        let rogue_pk = crate::coordinator::records::MakerKey(rogue).signing_public_key();
        let listed =
            Trust { makers: vec![TrustedMaker { name: "Rogue Inc".into(), public_key: rogue_pk }], ..Trust::default() };
        let d = on(Some(rogue), listed).unwrap();
        assert_eq!(d.modules[1].authenticity, Authenticity::Signed { maker: "Rogue Inc".into() });
    }

    #[test]
    fn discovers_kit_iv_in_chain_order_with_addresses_from_joint_counts() {
        let m = asm("kit/IV");
        let mut link = Link::new(emulate(&m, EmulatorOptions::default()).unwrap(), 100);
        let d = discover(&mut link, &opts(Some(m.len()))).unwrap();
        assert_eq!(d.modules.len(), m.len());
        assert_eq!(d.dof(), 5);
        assert_eq!(d.synthesis.model.dof(), 5);
        let mut addr = 1;
        for (k, f) in d.modules.iter().enumerate() {
            assert_eq!(f.serial, sim_serial(&m[k], k));
            assert_eq!(f.address.get() as usize, addr);
            assert_eq!(f.joints as usize, m[k].data.joint_count());
            addr += (f.joints as usize).max(1);
            let expect = if k + 1 < m.len() { Some(m[k].connector as u8) } else { None };
            assert_eq!(f.connector, expect);
        }
    }

    #[test]
    fn discovery_survives_frame_loss() {
        let m = asm("kit/IV");
        let a: Vec<_> = m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        // 3 % of all frames lost: repeated requests, partial block acknowledgements, repeated
        // uploads and a chain reset after a lost address acknowledgement recover (40 seeds
        // checked while writing this; four here).
        let faults = Faults { drop_prob: 0.03, ..Faults::default() };
        for seed in [7, 21, 24, 37] {
            let emu = Emulator::with_medium(
                &a,
                EmulatorOptions::default(),
                FaultInjector::new(sim::bus::Ideal, faults, seed),
            )
            .unwrap();
            let mut link = Link::new(EmuBus::new(emu), 100);
            let d = discover(&mut link, &Options { retries: 5, ..opts(Some(m.len())) })
                .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            assert_eq!(d.dof(), 5);
            for (f, c) in d.modules.iter().zip(&m) {
                assert_eq!(f.record, c.data.map(&|x: f64| x as f32));
            }
            let lost = link.bus().emulator().bus().with_medium(|f| f.stats());
            assert!(lost.dropped > 0, "{lost:?}");
        }
    }

    #[test]
    fn a_missing_module_is_reported_when_the_count_is_given() {
        let m = asm("kit/IV");
        let mut bus = emulate(&m, EmulatorOptions::default()).unwrap();
        bus.emulator_mut().unplug(m.len() - 2);
        let mut link = Link::new(bus, 100);
        let e = discover(&mut link, &opts(Some(m.len()))).unwrap_err();
        assert!(
            matches!(e, DiscoverError::Missing { found, expected } if found == m.len() - 2 && expected == m.len()),
            "{e}"
        );
        // Without an expected count, the shorter chain is what there is.
        let m2 = asm("kit/IV");
        let mut bus = emulate(&m2, EmulatorOptions::default()).unwrap();
        bus.emulator_mut().unplug(m2.len() - 1);
        let mut link = Link::new(bus, 100);
        let d = discover(&mut link, &opts(None)).unwrap();
        assert_eq!(d.modules.len(), m2.len() - 1);
        assert_eq!(d.modules.last().unwrap().connector, None);
    }

    #[test]
    fn a_duplicate_serial_names_both_modules() {
        let m = asm("kit/III");
        let mut a: Vec<_> =
            m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        a[2].2 = a[0].2;
        let mut link = Link::new(EmuBus::new(Emulator::new(&a, EmulatorOptions::default()).unwrap()), 100);
        let e = discover(&mut link, &opts(None)).unwrap_err();
        assert!(matches!(e, DiscoverError::Duplicate { index: 2, first: 0, .. }), "{e}");
        assert!(e.to_string().contains("module 3 has the serial of module 1"), "{e}");
    }

    #[test]
    fn a_silent_module_is_named() {
        let m = asm("kit/III");
        let a: Vec<_> = m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        let emu = Emulator::with_medium(
            &a,
            EmulatorOptions::default(),
            FaultInjector::new(sim::bus::Ideal, Faults::default(), 1),
        )
        .unwrap();
        // Module 1 (bus node 1) is bus-off from the start: plugged, enabled, but never heard.
        emu.bus().with_medium(|f| f.bus_off(1, 0));
        let mut link = Link::new(EmuBus::new(emu), 100);
        let e = discover(&mut link, &opts(None)).unwrap_err();
        assert!(matches!(e, DiscoverError::Silent { index: 1, prev: 0, .. }), "{e}");
        assert!(e.to_string().contains(&format!("serial {}", a[0].2)), "{e}");
    }

    #[test]
    fn a_corrupt_record_names_the_module_and_serial() {
        let m = asm("kit/III");
        let mut a: Vec<_> =
            m.iter().enumerate().map(|(k, i)| (i.data.clone(), i.connector, sim_serial(i, k))).collect();
        // Flash an invalid record into module 1 (the plant does not use the velocity limit; the
        // validation rejects a negative one).
        let protocol::Unit::Joint { limits, .. } =
            a[1].0.units.iter_mut().find(|u| matches!(u, protocol::Unit::Joint { .. })).unwrap()
        else {
            unreachable!()
        };
        limits.velocity_max = -1.0;
        let serial = a[1].2;
        let mut link = Link::new(EmuBus::new(Emulator::new(&a, EmulatorOptions::default()).unwrap()), 100);
        let e = discover(&mut link, &opts(None)).unwrap_err();
        assert!(
            matches!(&e, DiscoverError::Corrupt { index: 1, serial: s, reason } if *s == serial && reason.contains("invalid")),
            "{e}"
        );
        assert!(e.to_string().contains(&format!("module 2 (serial {serial})")), "{e}");
    }
}
