//! The safe stop (phase 5 of a run), enforced by construction: once any drive of an assembly may
//! be enabled, the cyclic exchange is reachable only through an [`Enabled`] guard, and dropping
//! the guard without [`Enabled::stop`] — an error returned with `?`, a panic unwinding out of a
//! controller — performs the safe stop (quick stop, brakes, disable voltage) on the way out.
//! Also the address reset that starts a rediscovery after a re-assembly.

use crate::coordinator::bus::{BusError, CanBus};
use crate::coordinator::cyclic::Cyclic;
use crate::coordinator::discovery::RESET_REPEATS;
use crate::coordinator::link::Link;
use protocol::can::discovery::Command;
use protocol::can::nmt::NmtCs;
use protocol::can::Message;

/// How long a safe stop on an unplanned exit (error, panic) waits for the drives to leave
/// operation before it disables voltage anyway, µs of bus time.
pub(super) const UNPLANNED_STOP_US: u64 = 200_000;

/// The drives of one assembly, possibly enabled: owns the link and the cyclic exchange for as long
/// as any drive may hold torque.
pub(super) struct Enabled<'a, B: CanBus> {
    link: &'a mut Link<B>,
    cyc: &'a mut Cyclic,
    armed: bool,
}

impl<'a, B: CanBus> Enabled<'a, B> {
    /// Takes charge of `cyc` on `link` before the first enable command is sent.
    pub(super) fn arm(link: &'a mut Link<B>, cyc: &'a mut Cyclic) -> Self {
        Enabled { link, cyc, armed: true }
    }

    /// The link and the cyclic exchange, for the cycles.
    pub(super) fn parts(&mut self) -> (&mut Link<B>, &mut Cyclic) {
        (self.link, self.cyc)
    }

    /// The planned safe stop ([`Cyclic::safe_stop`] with `timeout_us`); returns the bus time at
    /// which the quick stop was sent, µs. After it the guard no longer stops anything.
    pub(super) fn stop(mut self, timeout_us: u64) -> Result<u64, BusError> {
        self.armed = false;
        self.cyc.safe_stop(self.link.bus_mut(), timeout_us)
    }
}

impl<B: CanBus> Drop for Enabled<'_, B> {
    fn drop(&mut self) {
        if self.armed {
            // Best effort: the exit that got here already carries its own error.
            let _ = self.cyc.safe_stop(self.link.bus_mut(), UNPLANNED_STOP_US);
        }
    }
}

/// Makes every module forget its address so that the changed chain can be discovered again: let
/// the chain settle (a module being plugged boots), NMT enter-pre-operational to all (operational
/// modules ignore discovery commands, `nmt::accepts`), then discovery `Reset`, each
/// [`RESET_REPEATS`] times (a lost NMT frame would leave the modules deaf to discovery), 2 and
/// 5 ms apart; drops what arrived meanwhile. Call it after the safe stop.
pub(super) fn reset_addresses<B: CanBus>(link: &mut Link<B>, cyc: &mut Cyclic) -> Result<(), BusError> {
    link.bus_mut().wait_us(50_000);
    for _ in 0..RESET_REPEATS {
        cyc.nmt(link.bus_mut(), NmtCs::EnterPreOperational)?;
        link.bus_mut().wait_us(2_000);
    }
    link.bus_mut().wait_us(3_000);
    for _ in 0..RESET_REPEATS {
        link.send(&Message::DiscoveryCommand(Command::Reset))?;
        link.bus_mut().wait_us(5_000);
    }
    link.flush()
}
