//! # modrob (host)
//!
//! The coordinator side of modrob: from the module data that an assembled arm's modules carry, it
//! derives the arm's model automatically — Giusti (2018) Alg. 1 and eqs. 2.6–2.26 in
//! [`synthesis`] — and computes with it: kinematics ([`kinematics`]), dynamics ([`dynamics`]:
//! NEA, NEA*, IANEA*, NEA′/NEA″/EJNEA, mass matrix, forward dynamics), reference trajectories
//! ([`trajectory`]), closed-loop inverse kinematics ([`clik`]), joint-space control ([`control`]:
//! inverse dynamics, passivity-based, adaptive friction compensation and the decentralized PID
//! baseline), offline drive identification and the model check of §2.6.2–2.6.3 ([`identify`])
//! and URDF export ([`urdf`]). Number types: [`scalar`], [`interval`]. Module catalogs
//! and assemblies are TOML files ([`catalog`]); the `modrob` command line lives in [`cli`].
//!
//! Depends on `modrob-protocol` for the module data types; never on the firmware or the emulator.
#![forbid(unsafe_code)]

pub mod bus;
pub mod catalog;
pub mod cli;
pub mod clik;
pub mod control;
pub mod coordinator;
pub mod cyclic;
pub mod dynamics;
pub mod identify;
pub mod interval;
pub mod kinematics;
pub mod model;
pub mod plot;
pub mod reassemble;
pub mod run;
pub mod scalar;
pub mod synthesis;
pub mod telemetry;
pub mod trajectory;
pub mod urdf;
