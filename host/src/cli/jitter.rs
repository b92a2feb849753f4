//! `modrob bench --jitter CYCLES`: how exactly the coordinator's loop keeps its time grid on this
//! machine's wall clock (issue 11, item 3). The loop of the deployed SocketCAN path —
//! [`SocketBus::wait_until_us`](crate::coordinator::bus::CanBus::wait_until_us) to the grid
//! point, the SYNC sent, [`Grid`] recording |send time − grid time| — runs against a socket that
//! accepts every frame and never receives one, so the figure is the host's own timing: the
//! scheduler's wake-up latency and the spin, without a bus. In the same process, as the
//! baseline, the loop the coordinator had before: a plain `sleep(T)` after each cycle start,
//! whose lateness accumulates (measured against the same grid).

use crate::coordinator::bus::{CanBus, Frame, SocketBus};
use crate::coordinator::grid::{Grid, JitterSummary};
use crate::coordinator::realtime;
use serde_json::json;

/// A socket that takes every frame and has nothing to receive.
struct NullSocket;

impl crate::coordinator::bus::RxTimestamp for NullSocket {}

impl embedded_can::nb::Can for NullSocket {
    type Frame = socketcan::CanFrame;
    type Error = embedded_can::ErrorKind;
    fn transmit(&mut self, _: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
        Ok(None)
    }
    fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
        Err(nb::Error::WouldBlock)
    }
}

/// What one loop measured.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct LoopJitter {
    pub cycles: u64,
    pub period_jitter_us: JitterSummary,
    pub overruns: u64,
    /// Time from the first SYNC to the last minus (cycles − 1)·T, µs: what the loop lost.
    pub drift_us: i64,
}

fn measure(cycles: u64, period_us: u64, grid_loop: bool) -> Result<LoopJitter, Box<dyn std::error::Error>> {
    let mut bus = SocketBus::new(NullSocket);
    let sync = Frame::new(protocol::can::ids::SYNC, &[0], false)?;
    let mut grid = Grid::new(period_us);
    let mut reference = Grid::new(period_us);
    let (mut first, mut last) = (0, 0);
    for k in 0..cycles {
        bus.send(&sync)?;
        let t = bus.now_us();
        if k == 0 {
            first = t;
        }
        last = t;
        if grid_loop {
            grid.synced(t);
            let due = grid.advance(bus.now_us());
            bus.wait_until_us(due);
        } else {
            // The old loop: sleep one period from the cycle's start (no absolute deadline).
            reference.synced(t);
            reference.advance(t);
            let next = t + period_us;
            bus.wait_us(next.saturating_sub(bus.now_us()));
        }
    }
    let g = if grid_loop { &grid } else { &reference };
    Ok(LoopJitter {
        cycles,
        period_jitter_us: g.jitter().summary(),
        overruns: g.overruns(),
        drift_us: last as i64 - first as i64 - (cycles.saturating_sub(1) * period_us) as i64,
    })
}

/// Runs the grid loop (under SCHED_FIFO with `rt`) and the sleep baseline for `cycles` cycles at
/// `rate_hz`, prints both.
pub fn run(cycles: u64, rate_hz: f64, rt: bool, json_out: bool) -> super::CmdResult {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 10_000.0) {
        return Err(format!("--rate {rate_hz}: must be in (0, 10000] Hz").into());
    }
    if cycles < 2 {
        return Err(format!("--jitter {cycles}: need at least 2 cycles").into());
    }
    let period_us = (1e6 / rate_hz).round().max(100.0) as u64;
    if rt {
        realtime::enter()?;
    }
    let result = measure(cycles, period_us, true).and_then(|g| Ok((g, measure(cycles, period_us, false)?)));
    if rt {
        realtime::leave();
    }
    let (grid, sleep) = result?;
    if json_out {
        println!("{}", json!({ "rate_hz": rate_hz, "rt": rt, "grid": grid, "sleep_baseline": sleep }));
    } else {
        for (name, r) in [("grid (sleep + spin to t0 + k·T)", grid), ("baseline (sleep T after each start)", sleep)] {
            let j = r.period_jitter_us;
            println!(
                "{name}: {} cycles at {rate_hz} Hz{}: jitter p50 {} µs, p99 {} µs, max {} µs; {} overrun(s); drift {} µs",
                r.cycles,
                if rt { " (SCHED_FIFO)" } else { "" },
                j.p50,
                j.p99,
                j.max,
                r.overruns,
                r.drift_us
            );
        }
    }
    Ok(std::process::ExitCode::SUCCESS)
}
