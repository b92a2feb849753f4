//! # modrob-protocol
//!
//! What travels between a modrob module and the coordinator, and what a module keeps in flash:
//! the module data of Giusti (2018) Tab. 2.1, 2.2 and 3.1 ([`module_data`]; the Steiner shift of
//! Tab. 3.1 inertia bounds between frame origin and centre of mass with directed rounding in
//! `steiner.rs`), their record encoding with version and CRC ([`record`]), their validation
//! ([`validate`]), and the CAN protocol —
//! identifiers, NMT, discovery, record transfer, cyclic frames, drive states and the bus-timing
//! model ([`can`]).
//!
//! `no_std`, no allocation, every decoder total (returns `Err`, never panics). This crate depends on
//! nothing else of modrob; firmware, host and emulator all depend on it.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(any(test, feature = "proptest"))]
extern crate std;

pub mod auth;
pub mod can;
pub mod module_data;
pub mod provision;
pub mod record;
mod steiner;
#[cfg(feature = "proptest")]
pub mod strategies;
pub mod validate;

pub use heapless;
pub use module_data::*;
pub use record::{decode, encode, DecodeError, EncodeError, MAX_RECORD_LEN, RECORD_VERSION};
