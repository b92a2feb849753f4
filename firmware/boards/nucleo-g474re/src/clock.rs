//! The node's µs clock ([`firmware::Clock`]) from embassy-time.
//!
//! embassy-time runs at 1 MHz (`tick-hz-1_000_000`) on embassy-stm32's time driver, here TIM4
//! (`time-driver-tim4`): a 16-bit counter extended to 64 bits by the driver's overflow interrupt,
//! so the clock never wraps.

/// [`embassy_time::Instant::now`] in µs.
pub struct EmbassyClock;

impl firmware::Clock for EmbassyClock {
    fn now_us(&mut self) -> u64 {
        embassy_time::Instant::now().as_micros()
    }
}
