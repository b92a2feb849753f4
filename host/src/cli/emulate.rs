//! `modrob emulate`: the emulator as its own process on the wall clock (issue 11, item 5), so
//! that the shipped coordinator runs its SocketCAN path — the fixed-grid loop, sleep-and-spin
//! waits, transmit retries — against live timing: `modrob run --bus unix:PATH` connects to it
//! over a Unix `SOCK_SEQPACKET` socket carrying Linux CAN frame records
//! ([`crate::coordinator::bus::unix`]). The bus timing is still the emulator's model.
//!
//! The emulator cannot sleep its 100 µs sub-steps exactly on a loaded 2-core machine, so it
//! catches up in batches: each turn it takes what the coordinator sent — each frame at the
//! virtual time of its kernel receive timestamp, catching up to it first —, advances its virtual
//! clock to the wall clock (at most [`BATCH_US`] per batch, forwarding what the modules sent after
//! each), and records its **lateness** (wall time − virtual time after a batch). After the coordinator
//! disconnects (or is killed) it runs on for `--linger-ms`, and reports the time from the last
//! frame it received to every joint braked (held since without interruption) — what the modules'
//! command watchdog does for a real arm — and how many drives are still enabled at the end.

use super::emu_args::EmuArgs;
use super::CmdResult;
use crate::coordinator::bus::unix::{UnixCanError, UnixCanSocket};
use crate::coordinator::bus::{emulate, CanBus, EmuBus, Frame, RxTimestamp};
use crate::coordinator::grid::{Jitter, JitterSummary};
use crate::model::catalog;
use embedded_can::nb::Can;
use protocol::can::cyclic::DriveState;
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

/// Largest virtual-time step of one catch-up batch, µs.
pub const BATCH_US: u64 = 1000;

/// Run the emulator as a process in real time behind a Unix socket, for `modrob run --bus
/// unix:PATH` (one coordinator session), then report its lateness, the frames it carried and
/// the joints' state after the coordinator left. Exit code 0, or 2 on errors.
#[derive(Debug, Clone, clap::Args)]
pub struct EmulateArgs {
    /// Built-in assembly name or assembly file.
    #[arg(long, default_value = "lwa4p")]
    pub assembly: String,
    /// Path of the Unix socket to listen on (replaced if a socket file is there).
    #[arg(long)]
    pub socket: PathBuf,
    /// Control rate the nodes are configured for (their command watchdog scales with it), Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Classic CAN (1 Mbit/s) instead of CAN FD (1 / 5 Mbit/s).
    #[arg(long)]
    pub classic: bool,
    /// After the coordinator disconnects, keep the arm running this long before reporting, ms.
    #[arg(long, default_value_t = 500)]
    pub linger_ms: u64,
    /// Give up when no coordinator has connected after this long, s.
    #[arg(long, default_value_t = 60.0)]
    pub accept_timeout: f64,
    /// The nodes' command watchdog, control periods without a valid command before a drive
    /// faults (the firmware's default 5; at most 10 ms in all).
    #[arg(long, default_value_t = 5)]
    pub watchdog_cycles: u8,
    /// Run the emulator (its main and module threads) under SCHED_FIFO with locked memory, as
    /// `modrob run --rt` does for the coordinator.
    #[arg(long)]
    pub rt: bool,
    #[command(flatten)]
    pub emu: EmuArgs,
    /// Print the report as one JSON line on stdout: `{"assembly", "wall_s", "virtual_s",
    /// "lateness_us": {"p50", "p99", "max"}, "frames_in", "frames_out", "frames_dropped",
    /// "watchdog_us", "held_after_us", "brakes", "drives_enabled"}`.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &EmulateArgs) -> CmdResult {
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 10_000.0) {
        return Err(format!("--rate {}: must be in (0, 10000] Hz", args.rate).into());
    }
    if !(args.accept_timeout.is_finite() && args.accept_timeout > 0.0) {
        return Err(format!("--accept-timeout {}: must be a positive number of seconds", args.accept_timeout).into());
    }
    let loaded = catalog::load_assembly(&args.assembly, None)?;
    let mut options = args.emu.options(args.rate, !args.classic)?;
    if args.watchdog_cycles == 0 {
        return Err("--watchdog-cycles 0: must be at least 1".into());
    }
    options.node.watchdog_cycles = args.watchdog_cycles;
    let (_, watchdog_us) = sim::presets::watchdog(&options);
    if args.rt {
        // Before the module threads are spawned: they inherit the policy.
        crate::coordinator::realtime::enter()?;
    }
    let mut bus = emulate(&loaded.modules, options)?;
    let listener =
        UnixCanSocket::listen(&args.socket).map_err(|e| format!("--socket {}: {e}", args.socket.display()))?;
    listener.set_nonblocking(true)?;
    eprintln!(
        "modrob emulate: {} on {} ({}), waiting for a coordinator",
        loaded.name,
        args.socket.display(),
        args.emu.conditions()
    );
    let waited = Instant::now();
    let conn = loop {
        match listener.accept() {
            Ok((s, _)) => break s,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if waited.elapsed().as_secs_f64() > args.accept_timeout {
                    return Err(format!(
                        "no coordinator connected to {} within {} s",
                        args.socket.display(),
                        args.accept_timeout
                    )
                    .into());
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(e.into()),
        }
    };
    let mut peer = UnixCanSocket::from_socket(conn)?;
    let (wall0, sys0, v0) = (Instant::now(), SystemTime::now(), bus.now_us());
    let mut s = Session { lateness: Jitter::new(), frames_out: 0, dropped: 0, gone: false };
    let mut frames_in = 0u64;
    let mut last_rx = Instant::now();
    let mut gone_at: Option<Instant> = None;
    // Since when every joint's brake has been engaged without interruption.
    let mut braked_since: Option<Instant> = None;
    loop {
        // What the coordinator sent, each frame into the bus at the virtual time it arrived (the
        // kernel's receive timestamp; after a stall of this process the virtual clock first
        // catches up to it, so commands are never delivered early).
        while !s.gone {
            match peer.receive() {
                Ok(f) => {
                    frames_in += 1;
                    // When it arrived (the kernel's timestamp), else when it was read.
                    let since = peer.last_rx_time().and_then(|ts| ts.duration_since(sys0).ok());
                    last_rx = since.map_or_else(Instant::now, |d| wall0 + d);
                    if let Some(d) = since {
                        s.advance_to(&mut bus, &mut peer, v0 + d.as_micros() as u64, v0, wall0)?;
                    }
                    if let Some(fr) = crate::coordinator::bus::socket_frame(&f) {
                        if bus.send(&fr).is_err() {
                            s.dropped += 1;
                        }
                    }
                }
                Err(nb::Error::WouldBlock) => break,
                // A packet that is no CAN frame is dropped; the session goes on.
                Err(nb::Error::Other(UnixCanError::Packet(_))) => s.dropped += 1,
                Err(nb::Error::Other(_)) => {
                    s.gone = true;
                    gone_at = Some(Instant::now());
                }
            }
        }
        // Catch up with the wall clock.
        let target = v0 + wall0.elapsed().as_micros() as u64;
        if bus.now_us() < target {
            s.advance_to(&mut bus, &mut peer, target, v0, wall0)?;
        } else {
            std::thread::sleep(Duration::from_micros(50));
        }
        let emu = bus.emulator();
        let n = emu.plant_dof();
        if emu.brakes()[..n].iter().all(|b| *b) {
            braked_since.get_or_insert_with(Instant::now);
        } else {
            braked_since = None;
        }
        if gone_at.is_some_and(|t| t.elapsed() >= Duration::from_millis(args.linger_ms)) {
            break;
        }
    }
    let (frames_out, dropped, lateness) = (s.frames_out, s.dropped, s.lateness);
    let emu = bus.emulator();
    let n = emu.plant_dof();
    let brakes = emu.brakes()[..n].to_vec();
    let enabled = (0..emu.modules())
        .filter(|&k| emu.node_state(k).is_some_and(|(_, _, d)| d == DriveState::OperationEnabled))
        .count();
    let late: JitterSummary = lateness.summary();
    let virtual_s = (bus.now_us() - v0) as f64 * 1e-6;
    // From the coordinator's last frame to every joint braked (0: braked already when it fell
    // silent, e.g. after its own safe stop); `None` if some brake is still released.
    let held_us = braked_since.map(|t| t.saturating_duration_since(last_rx).as_micros() as u64);
    if args.json {
        println!(
            "{}",
            json!({
                "assembly": loaded.name, "wall_s": wall0.elapsed().as_secs_f64(), "virtual_s": virtual_s,
                "lateness_us": late, "frames_in": frames_in, "frames_out": frames_out,
                "frames_dropped": dropped, "watchdog_us": watchdog_us, "held_after_us": held_us,
                "brakes": brakes, "drives_enabled": enabled,
            })
        );
    } else {
        println!(
            "{}: {:.2} s wall, {virtual_s:.2} s virtual; lateness p50 {} µs, p99 {} µs, max {} µs; frames {frames_in} in, {frames_out} out, {dropped} dropped",
            loaded.name,
            wall0.elapsed().as_secs_f64(),
            late.p50,
            late.p99,
            late.max
        );
        match held_us {
            Some(us) => println!(
                "after the coordinator left: every joint braked {us} µs after its last frame (watchdog {watchdog_us} µs), {enabled} drive(s) enabled"
            ),
            None => println!(
                "after the coordinator left: NOT every joint braked within {} ms (brakes {brakes:?}, {enabled} drive(s) enabled)",
                args.linger_ms
            ),
        }
    }
    let _ = std::fs::remove_file(&args.socket);
    Ok(std::process::ExitCode::SUCCESS)
}

/// The counters of one coordinator session.
struct Session {
    /// Wall time − virtual time after each catch-up batch, µs.
    lateness: Jitter,
    frames_out: u64,
    dropped: u64,
    /// The coordinator closed its socket (or died).
    gone: bool,
}

impl Session {
    /// Advances the emulator to virtual time `target` in batches of at most [`BATCH_US`],
    /// forwarding what the modules send after each batch and recording the lateness.
    fn advance_to(
        &mut self,
        bus: &mut EmuBus,
        peer: &mut UnixCanSocket,
        target: u64,
        v0: u64,
        wall0: Instant,
    ) -> Result<(), Box<dyn std::error::Error>> {
        while bus.now_us() < target {
            bus.wait_us((target - bus.now_us()).min(BATCH_US));
            self.lateness.record((v0 + wall0.elapsed().as_micros() as u64).saturating_sub(bus.now_us()));
            while let Some(f) = bus.recv()? {
                if self.gone {
                    continue;
                }
                self.frames_out += 1;
                if !send_to(peer, &f) {
                    self.dropped += 1;
                }
            }
        }
        Ok(())
    }
}

/// Sends `f` to the coordinator; `false` if its socket would not take it.
fn send_to(peer: &mut UnixCanSocket, f: &Frame) -> bool {
    crate::coordinator::bus::any_frame(f).is_some_and(|g| peer.transmit(&g).is_ok())
}
