//! Firmware nodes as threads: every emulated module runs the real [`firmware::Node`] against
//! emulated peripherals, on the virtual [`Bus`], bound to one shared physics [`Plant`].
//!
//! # One module
//!
//! * **CAN**: a [`Bus::endpoint`]; the node's clock is [`Bus::clock`] (virtual time).
//! * **Flash**: a [`Flash`] (RAM NOR flash) with a [`Store`] holding the module's record
//!   (the assembly's `ModuleData<f64>` converted to f32 and [`protocol::encode`]d, its
//!   `identity.serial` set to the assembly serial) and signed by the maker of
//!   [`EmulatorOptions::record_maker`] (default: the test maker of [`TEST_MAKER_KEY`],
//!   [`protocol::record::signature`]), the serial number and the module key of the
//!   service-mode challenge–response, derived from the built-in **test-only** maker key
//!   [`TEST_MAKER_KEY`] ([`protocol::auth::module_key`]). Its MCU unique id ([`emulated_uid`]) is
//!   derived from the serial. The flash survives unplugging and power cycles; the node's RAM state
//!   does not.
//! * **Daisy chain**: one enable-out per output connector of the record; module `k`'s enable-out
//!   on the connector the assembly names for it drives module `k + 1`'s enable-in and senses
//!   module `k + 1` there while it is plugged; module 0's enable-in is driven high by the host.
//! * **Joints** ([`JointIo`]): per joint unit, the plant joint of the same index in assembly
//!   order. Encoders quantize the plant's `q` to [`EmulatorOptions::encoder_counts`] per
//!   revolution (metre for prismatic joints) with optional Gaussian noise in counts from a
//!   PRNG seeded with [`EmulatorOptions::seed`] and the module index; the velocity is, per
//!   [`EmulatorOptions::velocity`], differenced from those samples at every sub-step and
//!   low-pass filtered as a drive does (`encoder.rs`), or — the idealization — the plant's true
//!   `q̇` rounded to the encoder step; [`EmulatorOptions::velocity_noise`] adds Gaussian noise
//!   (rad/s) to what is reported. An elastic joint's drive also has a motor encoder on the
//!   plant's θ, θ̇ (link-referred), reported as [`firmware::MotorSample`]: the same step, noise and
//!   velocity sensing as its link encoder, its own noise stream (`encoder.rs`); a rigid joint
//!   reports no motor side. The motor driver turns the
//!   node's command into a motor current (current mode: the command itself; torque mode: `τ /
//!   (σ_r σ_m)`), clamps it at the record's `current_max` and applies `σ_r σ_m i` to the joint
//!   (σ_m is the motor's torque constant, motor side, Tab. 2.2).
//!   An engaged brake holds its joint: after every sub-step its velocity is set to zero and
//!   its position kept (an ideal brake without a slip model; a stiff viscous brake torque would
//!   make the explicit 10 kHz integration unstable for light links). A joint whose record says it
//!   has no brake ([`protocol::Hold::Servo`]) has none here either: its brake line does nothing, so
//!   only the node's servo hold keeps it from falling after a stop.
//!
//! # Joint faults
//!
//! [`Emulator::inject_joint_fault`]`(k, j, fault, at_us)` gives joint `j` of module `k` a lasting
//! defect from virtual time `at_us` on ([`JointFault`]): a failed encoder (every sample is a
//! `SensorFault`), or a power stage reporting over-temperature or over-current
//! ([`JointIo::drive_fault`]); [`Emulator::clear_joint_faults`] repairs the module. The bus faults
//! (loss, corruption, delay, bus-off, babbling) are the [`crate::bus::fault::FaultInjector`]'s.
//!
//! # Time
//!
//! [`Emulator::advance`] runs in sub-steps of [`EmulatorOptions::substep_us`] (default 100 µs,
//! i.e. the plant at 10 kHz): step the plant over the sub-step with the torques held from the
//! last commands, advance the bus to the end of the sub-step (arbitration, delivery), then poll
//! the powered nodes that have something to do (below). Each module runs in its own thread; the
//! emulator hands each woken thread one poll (a `Job::Poll`, no allocation) and waits until all
//! have finished (a barrier), so all nodes act at the same virtual instant and the run is
//! deterministic: the bus orders their frames by identifier, and every thread touches only its own
//! node and its own joints' torques.
//!
//! **Wake-up rule.** A powered node is polled in a sub-step iff (a) its endpoint has a classic
//! frame (classic or FD) or an overrun error to receive ([`Bus::port_state`]), or (b) the sub-step's end time has
//! reached the node's [`Node::timer_deadline_us`] (`0` while upload segments wait to be queued,
//! else the earliest of its next heartbeat, its time-based command watchdog and its
//! stop-reaction tick), or (c) it has frames queued for the bus ([`Node::transmit_queued`]) and
//! its last poll did not leave them stalled behind full mailboxes — or the mailboxes changed since
//! (one of its frames won arbitration), or (d) its endpoint went bus-off or came back since its
//! last poll (the controller's status-change interrupt: the poll first calls
//! [`Node::bus_off`] on a change to bus-off, as a board loop does). The thread reports deadline and queue after every job. By
//! the invariants documented (and tested) on [`Node::next_deadline_us`] and
//! [`Node::transmit_queued`], every poll skipped would have done nothing, so a run gives the same frames and plant states as one polling every node every
//! sub-step ([`EmulatorOptions::poll_every_substep`], the reference the test
//! `skipping_idle_polls_changes_no_frame_and_no_plant_state` compares with). Each node's
//! endpoint also has an acceptance filter ([`firmware::node::accepts_id`]): other nodes'
//! feedback, heartbeats, emergencies, responses, upload segments and discovery replies, which a
//! node drops in every state, never reach its queue, so they do not wake it. A sub-step in which
//! no node is woken costs the plant step and the bus only.
//!
//! # Plugging
//!
//! [`Emulator::unplug`]`(k)` powers off modules `k..`: their endpoints [`Endpoint::detach`] (no
//! more frames to or from them), their enable lines fall and their drives output nothing; and the
//! plant is **re-assembled** without them (their bodies are no longer attached to the arm, so they
//! no longer load it: see *Re-assembly*). [`Emulator::plug`]`(k)` plugs modules `..=k` back: each
//! powers up with a new node reading its flash (boot, silent until its enable-in is asserted), and
//! the plant is re-assembled with them. [`Emulator::power_cycle`]`(k)` does both for module `k`
//! alone, without touching the plant (the module stays mounted).
//!
//! # Re-assembly
//!
//! Modules are always plugged as a prefix of the chain (`unplug(k)` takes `k..` away, `plug(k)`
//! brings `..=k` back), and the plant simulates exactly the plugged prefix: it is rebuilt with
//! [`Plant::from_modules`] from the plugged modules whenever the prefix changes (a payload of
//! [`PlantOptions::payload`] sits at the output of the last plugged module). The joints of the
//! modules that stay keep their state (link side q, q̇ and motor side θ, θ̇, and their torques and
//! brakes); joints that join the plant start at rest at q = 0 (a module being mounted is at its
//! zero position). Plant joint `j` is the `j`-th joint unit of the chain counting from the base, so
//! a prefix's joint indices never change. With no joint plugged there is no plant (an empty
//! [`Emulator::q`]).
//!
//! [`Emulator::reassemble`]`(k, tail)` replaces modules `k..` by `tail` (other modules, e.g. a link
//! module in place of a joint module, each with its own flash, serial and node thread): the old
//! modules `k..` are unplugged and dropped, the new ones are unplugged until [`Emulator::plug`].
//! The rebuilds happen at the virtual instant of the call, so runs stay deterministic.

use crate::bus::{Bus, BusClock, BusTiming, CanFrame, Endpoint, Ideal, Medium, NodeIndex, PortState};
use crate::plant::{Plant, PlantError, PlantOptions};
use embedded_can::Frame as _;
pub use encoder::VelocitySensing;
use encoder::{Encoders, Rng};
use firmware::store::{Aligned, Key, BUFFER_SLACK};
use firmware::{
    Aux, ChainPort, Config, ControlMode, DriveFault, JointIo, JointSample, MotorSample, Node, RamFlash, SensorFault,
    Store,
};
use peripherals::{lock, DriveSpec, InjectedFaults, World};
pub use peripherals::{EmuChain, EmuJoints, JointFault};
use protocol::can::cyclic::DriveState;
use protocol::can::ids::NodeId;
use protocol::can::nmt::NmtState;
use protocol::{JointType, ModuleData, Unit, MAX_RECORD_LEN};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// Each module's flash: 4 pages of 4 KiB.
pub type Flash = RamFlash<4, 4096>;

/// An emulated module's firmware node on a bus over medium `M`.
pub type EmuNode<M = Ideal> = Node<Endpoint<M>, Flash, EmuChain, BusClock<M>, EmuJoints>;

/// Options of [`Emulator::new`].
#[derive(Clone, Debug)]
pub struct EmulatorOptions {
    /// Bus bit rates.
    pub timing: BusTiming,
    /// Every node's configuration.
    pub node: Config,
    /// Plant options (gravity, payload, parameter errors, friction).
    pub plant: PlantOptions,
    /// Plant integration step and node poll period, µs (default 100: 10 kHz). At most 100.
    pub substep_us: u64,
    /// Encoder counts per joint revolution (per metre for prismatic joints), link side.
    pub encoder_counts: f64,
    /// Standard deviation of the encoder noise, counts (0 = none).
    pub encoder_noise: f64,
    /// How the drives obtain the velocity they report ([`VelocitySensing`]; default
    /// [`VelocitySensing::Plant`], the idealization; [`crate::presets::control`] differences).
    pub velocity: VelocitySensing,
    /// Standard deviation of Gaussian noise on the reported velocity, rad/s (m/s) (0 = none).
    pub velocity_noise: f64,
    /// Seed of the encoder noise.
    pub seed: u64,
    /// Reference mode: poll every powered node at every sub-step and install no acceptance
    /// filters (the behaviour before the wake-up rule; slower, for equivalence tests).
    pub poll_every_substep: bool,
    /// The maker key whose record-signing key ([`protocol::auth::signing_seed`]) signs every
    /// emulated module's record ([`protocol::record::signature`]); `None`: the records are
    /// unsigned. Default [`TEST_MAKER_KEY`], the built-in test maker; tests of record
    /// authenticity set another maker or none (a forged module).
    pub record_maker: Option<protocol::auth::Key>,
}

impl Default for EmulatorOptions {
    fn default() -> Self {
        EmulatorOptions {
            timing: BusTiming::Classic { bitrate: 1_000_000 },
            node: Config::default(),
            plant: PlantOptions::default(),
            substep_us: 100,
            encoder_counts: 65_536.0,
            encoder_noise: 0.0,
            velocity: VelocitySensing::Plant,
            velocity_noise: 0.0,
            seed: 1,
            poll_every_substep: false,
            record_maker: Some(TEST_MAKER_KEY),
        }
    }
}

/// Why an emulator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    #[error("module {0}: record does not encode")]
    Encode(usize),
    #[error("module {0}: flash store: {1:?}")]
    Store(usize, firmware::StoreError),
    #[error("module {module}: connector {connector} out of range")]
    Connector { module: usize, connector: usize },
    #[error("substep_us must be 1..=100")]
    Substep,
    #[error("module {0}: no such position in the chain")]
    Module(usize),
    #[error("module {module}: no joint {joint}")]
    Joint { module: usize, joint: usize },
}

// ---------------------------------------------------------------------------------------------
// Module threads
// ---------------------------------------------------------------------------------------------

/// What a module thread holds: its node while powered, else its flash.
struct Slot<M: Medium> {
    node: Option<EmuNode<M>>,
    flash: Option<Flash>,
}

/// Work on a module's slot other than the poll.
type SlotFn<M> = Box<dyn FnOnce(&mut Slot<M>) + Send>;

/// One job for a module thread: the per-sub-step poll (no allocation), or anything else.
enum Job<M: Medium> {
    Poll,
    Run(SlotFn<M>),
}

/// `timer_deadline_us` of a node, `u64::MAX` for none (or no node); also "not stalled".
const NEVER: u64 = u64::MAX;

struct ModuleThread<M: Medium> {
    jobs: mpsc::Sender<Job<M>>,
    /// After every job: the node's [`Node::timer_deadline_us`] (`NEVER` for none) and
    /// [`Node::transmit_queued`].
    done: mpsc::Receiver<(u64, bool)>,
    thread: Option<JoinHandle<()>>,
    /// The last report of `done`.
    deadline: AtomicU64,
    tx_queued: AtomicBool,
    /// The endpoint's `tx_epoch` after the last poll if that poll left frames queued with every
    /// mailbox full (transmit stalled), else `NEVER`.
    stalled: AtomicU64,
    /// Bus index of the module's current endpoint.
    endpoint: NodeIndex,
    /// The bus-off state the node was last polled in (a change wakes it: the controller's
    /// status-change interrupt).
    bus_off: AtomicBool,
}

impl<M: Medium> ModuleThread<M> {
    fn report(&self, (deadline, tx_queued): (u64, bool)) {
        self.deadline.store(deadline, Ordering::Relaxed);
        self.tx_queued.store(tx_queued, Ordering::Relaxed);
    }
}

/// The acceptance filter of every node's endpoint: what [`firmware::node::accepts_id`] lets
/// through (standard data frames only, as [`Node::poll`] takes).
fn node_filter(f: &CanFrame) -> bool {
    !f.is_remote_frame() && f.standard_id().is_some_and(firmware::node::accepts_id)
}

/// The maker key the emulator provisions every emulated module's key from. **TEST ONLY**: it is
/// public (it is in the source), so anything keyed by it has no secret; a real maker keeps its own
/// key out of every repository. The coordinator falls back to it only for `sim:` buses.
pub const TEST_MAKER_KEY: protocol::auth::Key = *b"modrob TEST ONLY maker key, v1!!";

/// The 96-bit MCU unique id of the emulated module with `serial` (an emulated MCU has none):
/// `"EMU\0"` followed by the serial (u32 LE) and its complement.
pub fn emulated_uid(serial: u32) -> [u8; protocol::auth::UID_LEN] {
    let mut u = [0u8; protocol::auth::UID_LEN];
    u[..4].copy_from_slice(b"EMU\0");
    u[4..8].copy_from_slice(&serial.to_le_bytes());
    u[8..].copy_from_slice(&(!serial).to_le_bytes());
    u
}

/// Everything needed to power a module up.
#[derive(Clone)]
struct ModuleSpec {
    outputs: u8,
    drives: Vec<DriveSpec>,
    serial: u32,
    /// The module data and the output connector its successor hangs on (plant rebuilds).
    data: ModuleData<f64>,
    connector: usize,
}

/// Module `k`'s spec and freshly written flash; its joints are plant joints `first_joint..`.
fn prepare(
    k: usize,
    m: &ModuleData<f64>,
    connector: usize,
    serial: u32,
    first_joint: usize,
    maker: Option<&protocol::auth::Key>,
) -> Result<(ModuleSpec, Flash), EmulatorError> {
    if connector >= m.connector_count() {
        return Err(EmulatorError::Connector { module: k, connector });
    }
    let rec = m.record(serial);
    let mut buf = [0u8; MAX_RECORD_LEN];
    let mut len = protocol::encode(&rec, &mut buf).map_err(|_| EmulatorError::Encode(k))?;
    if let Some(maker) = maker {
        use protocol::record::signature;
        let block = signature::sign(&protocol::auth::signing_seed(maker), &buf[..len]);
        len = signature::append(&mut buf, len, &block).ok_or(EmulatorError::Encode(k))?;
    }
    let mut store = Store::new(Flash::new(), 0..Flash::CAPACITY as u32).map_err(|e| EmulatorError::Store(k, e))?;
    let mut scratch = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
    store.write(Key::Record, &buf[..len], &mut scratch.0).map_err(|e| EmulatorError::Store(k, e))?;
    store.set_serial(serial, &mut scratch.0).map_err(|e| EmulatorError::Store(k, e))?;
    let key = protocol::auth::module_key(&TEST_MAKER_KEY, serial);
    store.set_module_key(&key, &mut scratch.0).map_err(|e| EmulatorError::Store(k, e))?;
    let mut drives = Vec::new();
    for u in &m.units {
        if let Unit::Joint { unit, limits, stop, elastic, .. } = u {
            drives.push(DriveSpec {
                joint: first_joint + drives.len(),
                gear_ratio: unit.drive.gear_ratio,
                torque_constant: unit.drive.torque_constant,
                current_max: limits.current_max,
                prismatic: unit.joint_type == JointType::Prismatic,
                has_brake: stop.has_brake(),
                elastic: elastic.is_some(),
            });
        }
    }
    let spec = ModuleSpec { outputs: m.connector_count().min(8) as u8, drives, serial, data: m.clone(), connector };
    Ok((spec, store.into_flash()))
}

/// Starts module `k`'s thread holding `flash` (powered off).
fn spawn_module<M: Medium + 'static>(k: usize, flash: Flash) -> ModuleThread<M> {
    let (jobs, rx) = mpsc::channel::<Job<M>>();
    let (done_tx, done) = mpsc::channel::<(u64, bool)>();
    let thread = std::thread::Builder::new()
        .name(format!("module-{k}"))
        .spawn(move || {
            let mut slot = Slot { node: None, flash: Some(flash) };
            while let Ok(job) = rx.recv() {
                match job {
                    Job::Poll => {
                        if let Some(n) = slot.node.as_mut() {
                            // The CAN controller's status-change interrupt, as a board loop does.
                            if n.bus_mut().state_changed() == Some(crate::bus::NodeState::BusOff) {
                                n.bus_off();
                            }
                            n.poll();
                        }
                    }
                    Job::Run(f) => f(&mut slot),
                }
                let report = slot
                    .node
                    .as_ref()
                    .map_or((NEVER, false), |n| (n.timer_deadline_us().unwrap_or(NEVER), n.transmit_queued()));
                if done_tx.send(report).is_err() {
                    break;
                }
            }
        })
        .expect("spawn module thread");
    ModuleThread {
        jobs,
        done,
        thread: Some(thread),
        deadline: AtomicU64::new(NEVER),
        tx_queued: AtomicBool::new(false),
        stalled: AtomicU64::new(NEVER),
        endpoint: 0,
        bus_off: AtomicBool::new(false),
    }
}

/// Ends a module thread: closing its job channel ends it.
fn stop_module<M: Medium + 'static>(t: &mut ModuleThread<M>) {
    let (tx, _) = mpsc::channel();
    drop(std::mem::replace(&mut t.jobs, tx));
    if let Some(h) = t.thread.take() {
        let _ = h.join();
    }
}

/// The emulated assembly: bus, plant and one firmware node thread per module. `M` is the bus
/// medium ([`Ideal`], or a [`crate::bus::fault::FaultInjector`] / [`crate::bus::candump::Capture`]
/// around it: [`Emulator::with_medium`]).
pub struct Emulator<M: Medium + 'static = Ideal> {
    bus: Bus<M>,
    world: Arc<Mutex<World>>,
    threads: Vec<ModuleThread<M>>,
    specs: Vec<ModuleSpec>,
    options: EmulatorOptions,
    tau: Vec<f64>,
    /// Reused per sub-step: powered modules, their endpoints, receive-ready flags, woken modules.
    powered: Vec<usize>,
    endpoints: Vec<NodeIndex>,
    ports: Vec<PortState>,
    woken: Vec<usize>,
    /// Polls handed to module threads so far.
    polls: u64,
    /// Reused by the brake hold of `step_plant`: q before the step, q, q̇, θ, θ̇.
    brake_buf: [Vec<f64>; 5],
}

fn copy_flash(f: &Flash) -> Flash {
    let mut g = Flash::new();
    for i in 0..Flash::CAPACITY {
        *g.byte_mut(i) = f.byte(i);
    }
    g
}

impl Emulator<Ideal> {
    /// Builds the emulator from an assembly on an ideal bus: per module its data, the output
    /// connector its successor hangs on, and its serial number. Every module is plugged and
    /// powered at virtual time 0; nothing is discovered yet.
    pub fn new(
        assembly: &[(ModuleData<f64>, usize, u32)],
        options: EmulatorOptions,
    ) -> Result<Emulator, EmulatorError> {
        Emulator::with_medium(assembly, options, Ideal)
    }
}

impl<M: Medium + 'static> Emulator<M> {
    /// As [`Emulator::new`], on a bus over `medium`.
    pub fn with_medium(
        assembly: &[(ModuleData<f64>, usize, u32)],
        options: EmulatorOptions,
        medium: M,
    ) -> Result<Emulator<M>, EmulatorError> {
        if !(1..=100).contains(&options.substep_us) {
            return Err(EmulatorError::Substep);
        }
        let modules: Vec<(ModuleData<f64>, usize)> = assembly.iter().map(|(m, c, _)| (m.clone(), *c)).collect();
        let plant = Plant::from_modules(&modules, options.plant.clone())?;
        let n = plant.dof();
        let bus = Bus::new(options.timing, medium);
        let world = Arc::new(Mutex::new(World {
            plant: Some(plant),
            tau: vec![0.0; n],
            brake: vec![false; n],
            plugged: vec![true; assembly.len()],
            enable_out: vec![false; assembly.len()],
            connector: assembly.iter().map(|(_, c, _)| *c).collect(),
            encoders: Encoders::new(Vec::new(), &[], 0.0, VelocitySensing::Plant, 0),
            faults: vec![InjectedFaults::default(); n],
            now_us: 0,
        }));
        let mut specs = Vec::new();
        let mut threads = Vec::new();
        let mut next_joint = 0;
        for (k, (m, connector, serial)) in assembly.iter().enumerate() {
            let (spec, flash) = prepare(k, m, *connector, *serial, next_joint, options.record_maker.as_ref())?;
            next_joint += spec.drives.len();
            specs.push(spec);
            threads.push(spawn_module::<M>(k, flash));
        }
        lock(&world).encoders = encoders(&specs, &options);
        let mut emu = Emulator {
            bus,
            world,
            threads,
            specs,
            options,
            tau: vec![0.0; n],
            powered: Vec::new(),
            endpoints: Vec::new(),
            ports: Vec::new(),
            woken: Vec::new(),
            polls: 0,
            brake_buf: Default::default(),
        };
        for k in 0..assembly.len() {
            emu.power_on(k);
        }
        Ok(emu)
    }

    /// Runs `f` on module `k`'s thread and waits for it.
    fn run_on<R: Send + 'static>(&self, k: usize, f: impl FnOnce(&mut Slot<M>) -> R + Send + 'static) -> R {
        let (tx, rx) = mpsc::channel();
        let t = &self.threads[k];
        t.jobs
            .send(Job::Run(Box::new(move |s: &mut Slot<M>| {
                let _ = tx.send(f(s));
            })))
            .expect("module thread alive");
        t.report(t.done.recv().expect("module thread alive"));
        t.stalled.store(NEVER, Ordering::Relaxed);
        rx.recv().expect("job ran")
    }

    fn power_on(&mut self, k: usize) {
        let spec = self.specs[k].clone();
        let mut ep = self.bus.endpoint();
        if !self.options.poll_every_substep {
            ep.set_acceptance_filter(Some(node_filter));
        }
        self.threads[k].endpoint = ep.index();
        let clock = self.bus.clock();
        let chain = EmuChain { world: self.world.clone(), k, outputs: spec.outputs };
        let joints = EmuJoints {
            world: self.world.clone(),
            drives: spec.drives.clone(),
            mode: self.options.node.control,
            counts: self.options.encoder_counts,
            noise: self.options.encoder_noise,
            velocity_noise: self.options.velocity_noise,
            rng: Rng(self.options.seed ^ (k as u64).wrapping_mul(0xA24B_AED4_963E_E407) ^ spec.serial as u64),
            motor_rng: Rng(self.options.seed ^ (k as u64).wrapping_mul(0x9FB2_1C65_1E98_DF25) ^ !(spec.serial as u64)),
        };
        let cfg = firmware::Config { uid: emulated_uid(spec.serial), ..self.options.node };
        self.run_on(k, move |s| {
            if s.node.is_none() {
                let flash = s.flash.take().expect("flash of a powered-off module");
                let store = Store::new(flash, 0..Flash::CAPACITY as u32).expect("flash range");
                s.node = Some(Node::new(ep, store, chain, clock, joints, cfg));
            }
        });
    }

    fn power_off(&mut self, k: usize) {
        self.run_on(k, |s| {
            if let Some(mut node) = s.node.take() {
                node.bus_mut().detach();
                s.flash = Some(copy_flash(node.store_mut().flash()));
            }
        });
        let mut w = lock(&self.world);
        w.enable_out[k] = false;
        for d in &self.specs[k].drives {
            w.tau[d.joint] = 0.0;
            w.brake[d.joint] = false;
        }
    }

    /// Rebuilds the plant from the plugged prefix of the chain, keeping the state of the joints
    /// both plants have and starting new ones at rest at 0 (module doc, *Re-assembly*).
    fn rebuild_plant(&mut self) {
        let mut w = lock(&self.world);
        let p = w.plugged.iter().take_while(|p| **p).count();
        let modules: Vec<(ModuleData<f64>, usize)> =
            self.specs[..p].iter().map(|s| (s.data.clone(), s.connector)).collect();
        let mut plant = match Plant::from_modules(&modules, self.options.plant.clone()) {
            Ok(plant) => plant,
            Err(PlantError::NoJoints) => {
                w.plant = None;
                return;
            }
            // Every prefix of a chain that built (checked by `new` and `reassemble`) builds too.
            Err(e) => panic!("plant of the plugged modules: {e}"),
        };
        if let Some(old) = w.plant.as_ref() {
            let n = plant.dof();
            let keep = old.dof().min(n);
            let pad = |v: &[f64]| -> Vec<f64> { (0..n).map(|j| if j < keep { v[j] } else { 0.0 }).collect() };
            let (q, qd, th, thd) = (pad(old.q()), pad(old.qd()), pad(old.theta()), pad(old.theta_d()));
            plant.set_state(&q, &qd);
            plant.set_motor_state(&th, &thd);
        }
        w.plant = Some(plant);
        w.encoders.reset();
    }

    /// Replaces modules `k..` by `new_tail` (per module its data, the output connector its
    /// successor hangs on, and its serial number; see the module doc, *Re-assembly*). The old
    /// modules `k..` are unplugged (powered off, their bodies taken off the plant) and dropped with
    /// their flash; the new modules are **unplugged** until [`Emulator::plug`] (each then boots
    /// from its own freshly written flash, like at [`Emulator::new`]). The plant of the plugged
    /// prefix `..k` keeps its state. `new_tail` may be empty (the chain just gets shorter).
    ///
    /// # Errors
    /// If `k > self.modules()`, or the new chain `..k` + `new_tail` would not build (a record
    /// does not encode, a connector is out of range, the plant fails, e.g. no joint at all);
    /// nothing is changed then.
    pub fn reassemble(&mut self, k: usize, new_tail: &[(ModuleData<f64>, usize, u32)]) -> Result<(), EmulatorError> {
        if k > self.specs.len() {
            return Err(EmulatorError::Module(k));
        }
        let mut chain: Vec<(ModuleData<f64>, usize)> =
            self.specs[..k].iter().map(|s| (s.data.clone(), s.connector)).collect();
        chain.extend(new_tail.iter().map(|(m, c, _)| (m.clone(), *c)));
        Plant::from_modules(&chain, self.options.plant.clone())?;
        let kept_joints: usize = self.specs[..k].iter().map(|s| s.drives.len()).sum();
        let mut next_joint = kept_joints;
        let mut prepared = Vec::new();
        for (i, (m, c, serial)) in new_tail.iter().enumerate() {
            let (spec, flash) = prepare(k + i, m, *c, *serial, next_joint, self.options.record_maker.as_ref())?;
            next_joint += spec.drives.len();
            prepared.push((spec, flash));
        }
        self.unplug(k);
        for mut t in self.threads.drain(k..) {
            stop_module(&mut t);
        }
        self.specs.truncate(k);
        for (i, (spec, flash)) in prepared.into_iter().enumerate() {
            self.specs.push(spec);
            self.threads.push(spawn_module::<M>(k + i, flash));
        }
        let len = self.specs.len();
        {
            let mut w = lock(&self.world);
            w.plugged.resize(len, false);
            w.enable_out.resize(len, false);
            w.connector = self.specs.iter().map(|s| s.connector).collect();
            w.tau.resize(next_joint, 0.0);
            w.brake.resize(next_joint, false);
            // The new modules' joints have no defect; the kept ones keep theirs.
            w.faults.truncate(kept_joints);
            w.faults.resize(next_joint, InjectedFaults::default());
            w.encoders = encoders(&self.specs, &self.options);
        }
        self.tau.resize(next_joint, 0.0);
        Ok(())
    }

    /// Joints of the plant (the joint units of the plugged prefix of the chain).
    pub fn plant_dof(&self) -> usize {
        lock(&self.world).plant.as_ref().map_or(0, |p| p.dof())
    }

    /// Module `k`'s data and the output connector its successor hangs on.
    pub fn module_data(&self, k: usize) -> (&ModuleData<f64>, usize) {
        (&self.specs[k].data, self.specs[k].connector)
    }

    /// Module `k`'s serial number.
    pub fn serial(&self, k: usize) -> u32 {
        self.specs[k].serial
    }

    /// Node polls handed to the module threads so far (a measure of the wake-up rule's effect).
    pub fn polls(&self) -> u64 {
        self.polls
    }

    /// Number of modules.
    pub fn modules(&self) -> usize {
        self.specs.len()
    }

    /// The bus (attach a host endpoint with [`Bus::endpoint`]).
    pub fn bus(&self) -> &Bus<M> {
        &self.bus
    }

    /// Virtual time, µs.
    pub fn now_us(&self) -> u64 {
        self.bus.now_us()
    }

    /// Advances the virtual time by `dt_us` in sub-steps (see the module doc).
    pub fn advance(&mut self, dt_us: u64) {
        let end = self.bus.now_us() + dt_us;
        let h = self.options.substep_us;
        while self.bus.now_us() < end {
            let step = h.min(end - self.bus.now_us());
            self.step_plant(step as f64 * 1e-6, self.bus.now_us() + step);
            self.bus.advance_to(self.bus.now_us() + step);
            self.poll_all();
        }
    }

    /// Steps the plant by `dt` s; the nodes then poll at `end_us` (the joint faults' clock).
    fn step_plant(&mut self, dt: f64, end_us: u64) {
        let mut w = lock(&self.world);
        w.now_us = end_us;
        self.tau.copy_from_slice(&w.tau);
        let World { plant, brake, encoders, .. } = &mut *w;
        let Some(plant) = plant.as_mut() else { return };
        let n = plant.dof();
        let brake = &brake[..n];
        let braked = brake.iter().any(|b| *b);
        let [q_before, q, qd, theta, theta_d] = &mut self.brake_buf;
        if braked {
            q_before.clear();
            q_before.extend_from_slice(plant.q());
        }
        plant.step(&self.tau[..n], dt);
        if braked {
            for (v, s) in [
                (&mut *q, plant.q()),
                (&mut *qd, plant.qd()),
                (&mut *theta, plant.theta()),
                (&mut *theta_d, plant.theta_d()),
            ] {
                v.clear();
                v.extend_from_slice(s);
            }
            for j in 0..q.len() {
                if brake[j] {
                    q[j] = q_before[j];
                    qd[j] = 0.0;
                }
            }
            // `set_state` also resets the motor side of elastic joints: put it back.
            plant.set_state(q, qd);
            plant.set_motor_state(theta, theta_d);
        }
        encoders.update(plant.q(), plant.qd(), plant.theta(), plant.theta_d(), dt);
    }

    /// Polls the powered nodes that have something to do at this instant (the wake-up rule of
    /// the module doc) and waits for them.
    fn poll_all(&mut self) {
        {
            let w = lock(&self.world);
            self.powered.clear();
            self.powered.extend((0..self.specs.len()).filter(|&k| w.plugged[k]));
        }
        self.woken.clear();
        if self.options.poll_every_substep {
            self.woken.extend_from_slice(&self.powered);
        } else {
            let now = self.bus.now_us();
            self.endpoints.clear();
            self.endpoints.extend(self.powered.iter().map(|&k| self.threads[k].endpoint));
            self.bus.port_state(&self.endpoints, &mut self.ports);
            for (i, &k) in self.powered.iter().enumerate() {
                let (t, p) = (&self.threads[k], self.ports[i]);
                let transmit = t.tx_queued.load(Ordering::Relaxed) && t.stalled.load(Ordering::Relaxed) != p.tx_epoch;
                let bus_off_changed = p.bus_off != t.bus_off.load(Ordering::Relaxed);
                if p.rx_ready || transmit || bus_off_changed || t.deadline.load(Ordering::Relaxed) <= now {
                    t.bus_off.store(p.bus_off, Ordering::Relaxed);
                    self.woken.push(k);
                }
            }
        }
        self.polls += self.woken.len() as u64;
        for &k in &self.woken {
            self.threads[k].jobs.send(Job::Poll).expect("module thread alive");
        }
        for &k in &self.woken {
            let t = &self.threads[k];
            t.report(t.done.recv().expect("module thread alive"));
        }
        // Transmit stalls: frames left queued behind full mailboxes wait for the mailboxes to
        // change (a frame of theirs wins arbitration) unless something else wakes the node.
        self.endpoints.clear();
        self.endpoints.extend(self.woken.iter().map(|&k| self.threads[k].endpoint));
        self.bus.port_state(&self.endpoints, &mut self.ports);
        for (i, &k) in self.woken.iter().enumerate() {
            let (t, p) = (&self.threads[k], self.ports[i]);
            let stalled = t.tx_queued.load(Ordering::Relaxed) && p.tx_full;
            t.stalled.store(if stalled { p.tx_epoch } else { NEVER }, Ordering::Relaxed);
        }
    }

    /// Unplugs module `k` and everything after it (see the module doc). No-op for modules already
    /// unplugged.
    /// The plant is rebuilt without their bodies (module doc, *Re-assembly*).
    pub fn unplug(&mut self, k: usize) {
        let mut changed = false;
        for m in k..self.specs.len() {
            if lock(&self.world).plugged[m] {
                self.power_off(m);
                lock(&self.world).plugged[m] = false;
                changed = true;
            }
        }
        if changed {
            self.rebuild_plant();
        }
    }

    /// Plugs modules `..=k` back in (those that were unplugged power up afresh); the plant is
    /// rebuilt with their bodies, their joints at rest at 0 (module doc, *Re-assembly*).
    pub fn plug(&mut self, k: usize) {
        if self.specs.is_empty() {
            return;
        }
        let mut changed = false;
        for m in 0..=k.min(self.specs.len() - 1) {
            if !lock(&self.world).plugged[m] {
                lock(&self.world).plugged[m] = true;
                self.power_on(m);
                changed = true;
            }
        }
        if changed {
            self.rebuild_plant();
        }
    }

    /// Power-cycles module `k` (if plugged): its node reboots from flash, silent until discovered.
    pub fn power_cycle(&mut self, k: usize) {
        if lock(&self.world).plugged[k] {
            self.power_off(k);
            self.power_on(k);
        }
    }

    /// Injects `fault` into joint `joint` (0-based among module `k`'s joint units, as the node
    /// addresses them) from virtual time `at_us` on (a past time: from the next sub-step); it
    /// lasts until [`Emulator::clear_joint_faults`] (see [`JointFault`]). The node notices at its
    /// next sample (SYNC): a sensor fault under torque and a drive fault in any state latch its
    /// drive fault (`firmware::node`, "Drive faults").
    ///
    /// # Errors
    /// [`EmulatorError::Module`] if there is no module `k`, [`EmulatorError::Joint`] if it has no
    /// joint `joint`.
    pub fn inject_joint_fault(
        &mut self,
        k: usize,
        joint: usize,
        fault: JointFault,
        at_us: u64,
    ) -> Result<(), EmulatorError> {
        let spec = self.specs.get(k).ok_or(EmulatorError::Module(k))?;
        let d = spec.drives.get(joint).ok_or(EmulatorError::Joint { module: k, joint })?;
        let mut w = lock(&self.world);
        if let Some(f) = w.faults.get_mut(d.joint) {
            f.inject(fault, at_us);
        }
        Ok(())
    }

    /// Repairs every joint of module `k`: no injected fault from now on (no-op for a module that
    /// is not there).
    pub fn clear_joint_faults(&mut self, k: usize) {
        let Some(spec) = self.specs.get(k) else { return };
        let mut w = lock(&self.world);
        for d in &spec.drives {
            if let Some(f) = w.faults.get_mut(d.joint) {
                *f = InjectedFaults::default();
            }
        }
    }

    /// Bus endpoint index of module `k`'s node (for [`crate::bus::fault::FaultInjector::bus_off`]):
    /// modules attach in chain order at construction (module k = endpoint k), a module powered up
    /// again gets a new endpoint.
    pub fn endpoint_index(&self, k: usize) -> NodeIndex {
        self.threads[k].endpoint
    }

    /// Whether module `k` is plugged in.
    pub fn is_plugged(&self, k: usize) -> bool {
        lock(&self.world).plugged[k]
    }

    /// Whether module `k`'s enable-in is asserted.
    pub fn enabled(&self, k: usize) -> bool {
        let w = lock(&self.world);
        w.plugged[k] && (k == 0 || (w.plugged[k - 1] && w.enable_out[k - 1]))
    }

    /// The plant's joint positions (one per joint of the plugged prefix, [`Emulator::plant_dof`]).
    pub fn q(&self) -> Vec<f64> {
        lock(&self.world).plant.as_ref().map_or(Vec::new(), |p| p.q().to_vec())
    }

    /// The plant's joint velocities.
    pub fn qd(&self) -> Vec<f64> {
        lock(&self.world).plant.as_ref().map_or(Vec::new(), |p| p.qd().to_vec())
    }

    /// The plant's motor-side positions θ, link-referred (`= q` for rigid joints).
    pub fn theta(&self) -> Vec<f64> {
        lock(&self.world).plant.as_ref().map_or(Vec::new(), |p| p.theta().to_vec())
    }

    /// The plant's motor-side velocities θ̇, link-referred (`= q̇` for rigid joints).
    pub fn theta_d(&self) -> Vec<f64> {
        lock(&self.world).plant.as_ref().map_or(Vec::new(), |p| p.theta_d().to_vec())
    }

    /// Sets the plant state (no-op without a plant).
    ///
    /// # Panics
    /// If a slice length differs from [`Emulator::plant_dof`].
    pub fn set_state(&mut self, q: &[f64], qd: &[f64]) {
        let mut w = lock(&self.world);
        if let Some(p) = w.plant.as_mut() {
            p.set_state(q, qd);
            w.encoders.reset();
        }
    }

    /// The drive torques of every joint of the chain (the plant receives those of its joints;
    /// without the brakes), N·m.
    pub fn drive_torque(&self) -> Vec<f64> {
        lock(&self.world).tau.clone()
    }

    /// Whether each joint's brake is engaged (every joint of the chain, plugged or not: an
    /// unplugged module's brakes read released, it has no power).
    pub fn brakes(&self) -> Vec<bool> {
        lock(&self.world).brake.clone()
    }

    /// Encoder resolution of plant joint `j`, rad (m).
    pub fn encoder_resolution(&self, j: usize) -> f64 {
        let prismatic =
            self.specs.iter().flat_map(|s| s.drives.iter()).find(|d| d.joint == j).is_some_and(|d| d.prismatic);
        if prismatic {
            1.0 / self.options.encoder_counts
        } else {
            2.0 * std::f64::consts::PI / self.options.encoder_counts
        }
    }

    /// Module `k`'s node state (`None` while unplugged): address, NMT state, drive state.
    pub fn node_state(&self, k: usize) -> Option<(Option<NodeId>, NmtState, DriveState)> {
        self.run_on(k, |s| s.node.as_ref().map(|n| (n.address(), n.nmt_state(), n.drive_state())))
    }

    /// The record bytes in module `k`'s flash (read by its node when powered).
    pub fn flashed_record(&self, k: usize) -> Option<Vec<u8>> {
        self.run_on(k, |s| {
            let mut buf = Aligned::<{ MAX_RECORD_LEN + BUFFER_SLACK }>::zeroed();
            let r = match (&mut s.node, &mut s.flash) {
                (Some(n), _) => n.store_mut().read(Key::Record, &mut buf.0),
                (None, Some(f)) => Store::new(copy_flash(f), 0..Flash::CAPACITY as u32)
                    .and_then(|mut st| st.read(Key::Record, &mut buf.0)),
                _ => return None,
            };
            r.ok().flatten().map(|range| buf.0[range].to_vec())
        })
    }
}

impl<M: Medium + 'static> Drop for Emulator<M> {
    fn drop(&mut self) {
        for t in &mut self.threads {
            stop_module(t);
        }
    }
}

#[cfg(test)]
mod tests;

mod encoder;
mod peripherals;

/// The encoders of the chain `specs` (one per drive, at its chain joint index).
fn encoders(specs: &[ModuleSpec], o: &EmulatorOptions) -> Encoders {
    let n = specs.iter().map(|s| s.drives.len()).sum();
    let mut lsb = vec![2.0 * std::f64::consts::PI / o.encoder_counts; n];
    let mut motor = vec![None; n];
    for d in specs.iter().flat_map(|s| s.drives.iter()) {
        if d.prismatic {
            lsb[d.joint] = 1.0 / o.encoder_counts;
        }
        motor[d.joint] = d.elastic.then(|| d.motor_lsb(lsb[d.joint]));
    }
    Encoders::new(lsb, &motor, o.encoder_noise, o.velocity, o.seed)
}
