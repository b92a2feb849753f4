//! Regression: a re-assembly during `modrob::coordinator::run::run` rediscovers the chain. The modules are
//! operational while tracking and act on discovery commands only when pre-operational, so the
//! discovery `Reset` before the rediscovery must follow an NMT enter-pre-operational (without it,
//! unplugging a module ended the run with `Discover(NoModule)`).

use modrob::coordinator::bus::{emulate, EmuBus};
use modrob::coordinator::link::Link;
use modrob::coordinator::run::{run, Hooks, RunSpec};
use modrob::model::catalog::load_assembly;

#[test]
fn unplugging_the_last_module_while_tracking_leads_to_a_reassembly_not_a_discovery_error() {
    let modules = load_assembly("kit/IV", None).unwrap().modules;
    let n = modules.len();
    let mut link = Link::new(emulate(&modules, sim::presets::control(1000.0, true)).unwrap(), 100);
    let mut done = false;
    let mut tick = |b: &mut EmuBus, t: f64| {
        if t > 1.5 && !done {
            done = true;
            b.emulator_mut().unplug(n - 1);
        }
    };
    let r = run(
        &mut link,
        &RunSpec { duration_s: Some(3.0), ..RunSpec::default() },
        &mut Hooks { tick: Some(&mut tick), ..Hooks::default() },
    )
    .unwrap();
    eprintln!("{:?}", r.reassemblies);
    assert_eq!(r.reassemblies.len(), 1, "{r:?}");
    assert_eq!(r.modules, n - 1);
    assert!((r.duration_s - 3.0).abs() < 1e-6 && r.unstable_at_s.is_none(), "{r:?}");
}
