//! # modrob (host)
//!
//! The coordinator side of modrob. From the module data that an assembled arm's modules carry, it
//! derives the arm's model automatically and runs centralized model-based control over CAN.
//! Data flows through the folders in this order:
//!
//! - [`coordinator`] — bus back-ends (SocketCAN, the emulator), discovery of the modules in chain
//!   order and the upload of their records, the cyclic SYNC/feedback/command exchange with its
//!   supervision, the run loop (enable → approach → track → safe stop) and re-assembly;
//! - [`model`] — module catalogs and assemblies (TOML), the synthesis of the D-H table and link
//!   dynamics from the module chain (Giusti 2018, Alg. 1 and eqs. 2.6–2.26), kinematics, URDF and
//!   the [`model::Model`] type;
//! - [`dynamics`] — the Newton-Euler recursion written once over its number type (NEA, NEA*,
//!   IANEA*, NEA′/NEA″/EJNEA), mass and Coriolis matrices, forward dynamics; the number types it
//!   runs on are [`scalar`] (`f64` and the Taylor jets) and [`interval`] (outward-rounded intervals);
//! - [`control`] — the joint-space controllers (inverse dynamics, passivity-based, adaptive
//!   friction compensation, decentralized PID), closed-loop inverse kinematics, saturation, gains
//!   files, reference trajectories, and the factory that builds a controller from a spec;
//! - [`identify`] — offline drive identification and the model check of §2.6.2–2.6.3;
//! - [`telemetry`] — MCAP and CSV recording off the control path, plots;
//! - [`cli`] — the `modrob` command line.
//!
//! Depends on `modrob-protocol` for the module data types and the frame layouts. It links the
//! emulator (`modrob-sim`, and through it the firmware) only with the default `emulator` feature.
#![forbid(unsafe_code)]

pub mod cli;
pub mod control;
pub mod coordinator;
pub mod dynamics;
#[cfg(feature = "emulator")]
pub mod faults;
pub mod identify;
pub mod interval;
pub mod model;
#[cfg(feature = "emulator")]
pub mod reproduce;
pub mod scalar;
#[cfg(feature = "emulator")]
pub mod scenario;
pub mod telemetry;
