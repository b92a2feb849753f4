//! Enabling the drives of one assembly (phase 2 of a run): NMT start, shutdown, enable operation,
//! holding the measured pose with gravity compensation meanwhile ([`Cyclic::enable`]).

use super::stop::Enabled;
use super::RunError;
use crate::coordinator::bus::CanBus;
use crate::coordinator::cyclic::Cyclic;
use crate::coordinator::link::Link;
use crate::dynamics::{gravity, DynModel};
use crate::model::MAX_DOF;

/// How long enabling may take before the run fails, µs of bus time.
const ENABLE_TIMEOUT_US: u64 = 200_000;

/// Enables every drive of `cyc` holding the measured q with the gravity torques of `dm`. The
/// guard is armed before the first enable command, so a failure stops the drives that did enable
/// (they are never left to their command watchdogs).
pub(super) fn enable<'a, B: CanBus>(
    link: &'a mut Link<B>,
    cyc: &'a mut Cyclic,
    dm: &DynModel,
) -> Result<Enabled<'a, B>, RunError> {
    let mut drives = Enabled::arm(link, cyc);
    let (link, cyc) = drives.parts();
    let mut g = [0.0; MAX_DOF];
    cyc.enable(link.bus_mut(), ENABLE_TIMEOUT_US, |q, _qd, tau| {
        gravity(dm, q, &mut g[..q.len()]);
        tau.copy_from_slice(&g[..q.len()]);
    })?;
    Ok(drives)
}
