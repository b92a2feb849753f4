//! The coordinator: everything that talks to the modules over the bus.
//!
//! - [`bus`] — the [`bus::CanBus`] back-ends: SocketCAN and, with the `emulator` feature, the
//!   in-process emulator; the `--bus` spec;
//! - [`link`] — a bus plus the coordinator's clock and receive queue, shared by everything below;
//! - [`discovery`] — discovery of the modules in chain order (protocol `can::discovery`), record
//!   upload and validation, synthesis of the model (Alg. 1);
//! - [`records`] — the block transfer of records in both directions: upload, and the service-mode
//!   download that rewrites a module's record;
//! - [`trust`] — record authenticity: the makers whose signatures are accepted;
//! - [`cyclic`] — the cyclic exchange (SYNC, feedback, commands), enabling the drives, supervision
//!   of heartbeats, emergencies and lost modules;
//! - [`grid`] — the fixed time grid of the cycles: absolute deadlines, overruns, period jitter;
//! - [`realtime`] — `--rt`: SCHED_FIFO and locked memory for the control loop;
//! - [`run`] — the run loop: enable → approach → track → safe stop, and its metrics;
//! - [`reassemble`] — re-assembly scripts that act on the emulator during a run.
//!
//! May use [`crate::model`], [`crate::dynamics`], [`crate::control`] and [`crate::telemetry`];
//! nothing here knows which controller it runs.

pub mod bus;
pub mod cyclic;
pub mod discovery;
pub mod grid;
pub mod link;
pub mod realtime;
#[cfg(feature = "emulator")]
pub mod reassemble;
pub mod records;
pub mod run;
pub mod trust;
