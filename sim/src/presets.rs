//! Emulator set-ups the coordinator uses (so that the host never names firmware types).

use crate::bus::BusTiming;
use crate::emulator::EmulatorOptions;

/// Emulator options for a control run at `rate_hz`: CAN FD 1 Mbit/s arbitration, 5 Mbit/s data
/// (or classic CAN at 1 Mbit/s when `fd` is false), every node told the SYNC period (so its
/// command watchdog is `watchdog_cycles` periods, at most 10 ms). What a joint does on a quick stop
/// or fault — brake, or servo hold without a brake — is its record's stop reaction, the firmware's
/// default.
pub fn control(rate_hz: f64, fd: bool) -> EmulatorOptions {
    let timing = if fd {
        BusTiming::Fd { nominal: 1_000_000, data: 5_000_000 }
    } else {
        BusTiming::Classic { bitrate: 1_000_000 }
    };
    let d = EmulatorOptions::default();
    let cycle_us = (1e6 / rate_hz.clamp(1.0, 10_000.0)).round() as u32;
    EmulatorOptions { timing, node: firmware::Config { cycle_us, fd, ..d.node }, ..d }
}

/// The nodes' command watchdog for these options: `(cycles, µs)`.
pub fn watchdog(o: &EmulatorOptions) -> (u8, u64) {
    o.node.watchdog()
}
