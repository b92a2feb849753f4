//! Real-time factor of the whole emulator: the 6-axis LWA-4P-like arm of `plant::arms` with one
//! firmware node per module (threads), the virtual bus and the plant at 10 kHz, idle (no host
//! traffic beyond the nodes' own). Prints wall time and real-time factor.
//!
//! `cargo run --release -p modrob-sim --example emulator_rtf`

use modrob_sim::emulator::{Emulator, EmulatorOptions};
use modrob_sim::plant::arms::lwa4p_like;
use std::time::Instant;

fn main() {
    let asm: Vec<_> = lwa4p_like().into_iter().enumerate().map(|(k, (m, c))| (m, c, 100 + k as u32)).collect();
    let mut emu = Emulator::new(&asm, EmulatorOptions::default()).expect("valid modules");
    let sim_s = 2.0;
    let start = Instant::now();
    emu.advance((sim_s * 1e6) as u64);
    let wall = start.elapsed().as_secs_f64();
    println!("{} modules, plant 10 kHz, {sim_s} s simulated: wall {wall:.3} s, real-time factor {:.1}x", emu.modules(), sim_s / wall);
}
