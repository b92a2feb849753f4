//! # modrob-sim
//!
//! The emulator: a bit-timed virtual CAN bus with fault injection and capture, the real firmware
//! nodes running as threads, and a physics plant built straight from the module chain (never from
//! the host's DH synthesis, so that it can catch the host's modelling errors).
//!
//! * [`bus`]: the virtual CAN bus — identifier arbitration, every frame timed by
//!   [`protocol::can::timing`] on a virtual clock, `embedded-can` endpoints for the firmware
//!   nodes, and as wrappers around any bus medium a fault injector ([`bus::fault`]) and a candump
//!   capture writer/parser ([`bus::candump`]).
//! * [`plant`]: the physics plant — rigid bodies placed by chaining the module records' transforms,
//!   forward dynamics by Featherstone's articulated-body algorithm, inverse dynamics by RNEA,
//!   friction, rotor inertia, payload, parameter errors and elastic joints (eq. 4.1).
//!
//! * [`emulator`]: firmware nodes as threads — every module runs the real [`firmware::Node`] over
//!   a bus endpoint, with a RAM flash holding its record, daisy-chain enable lines in assembly
//!   order, and encoders, motor driver and brake bound to one shared [`plant::Plant`] stepped at
//!   10 kHz in lock-step with the bus clock; unplug, plug and power-cycle at run time.
//!
//! This crate depends only on
//! `modrob-protocol` and `modrob-firmware` — never on the host crate `modrob`.
#![forbid(unsafe_code)]

pub mod bus;
pub mod emulator;
pub mod noise;
pub mod plant;
pub mod presets;
pub mod reality;
