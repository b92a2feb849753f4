//! # modrob-board-nucleo-g474re
//!
//! The module node ([`firmware::Node`]) on a NUCLEO-G474RE (STM32G474RE: Cortex-M4F at 160 MHz,
//! 512 KiB flash, 128 KiB RAM, FDCAN) over the embassy-stm32 HAL. The board is thin: all logic is
//! in the `modrob-firmware` library; this crate only binds it to peripherals:
//!
//! | node trait                      | peripheral                                                  | module          |
//! |---------------------------------|-------------------------------------------------------------|-----------------|
//! | `embedded_can::nb::Can` + `FdFrame` | FDCAN1 (PA11 RX, PA12 TX), 1 Mbit/s nominal, 5 Mbit/s data (FD + BRS) | [`can`] |
//! | `NorFlash` (async) for [`Store`] | the last 16 KiB of flash, `0x0807_C000..0x0808_0000`        | [`store_flash`] |
//! | [`firmware::ChainPort`]         | [`DaisyChain`] of GPIO: enable-in PB10, enable-out PB5, sense PA10 | here     |
//! | [`firmware::Clock`]             | embassy-time at 1 MHz (time driver on TIM4)                  | [`clock`]       |
//! | [`firmware::JointIo`]           | TIM2 encoder (PA0 A, PA1 B), DAC1 reference (PA4), enable PB0, brake release PC1 | [`joint`] |
//!
//! The user LED LD2 (PA5) is lit while the drive is in operation enabled. The power stage is out
//! of scope: the board outputs a torque/current *reference* and an enable line only ([`joint`]).
//!
//! Safety: the node supervises the coordinator itself (command watchdog ≤ 10 ms, stop reaction:
//! see `firmware::node`); in addition the independent watchdog (IWDG, [`IWDG_TIMEOUT_US`]) resets
//! the MCU if the main loop stops, and the panic handler drops the enable and brake-release lines
//! before waiting for that reset. After any reset every output is high-impedance until the node
//! has booted with torque off. The IWDG is deliberately not frozen while a debugger halts the
//! core: a halted node must not keep a motor energised.
//!
//! Build: `cargo build --release` here (target thumbv7em-none-eabihf, from .cargo/config.toml);
//! check the size budget: `bash ci.sh`; flash and run with a probe: `cargo run --release` (runs
//! `probe-rs run --chip STM32G474RETx`).
#![no_std]
#![no_main]

pub mod can;
pub mod clock;
pub mod joint;
pub mod store_flash;

use core::num::{NonZeroU16, NonZeroU8};
use cortex_m_rt::entry;
use embassy_embedded_hal::adapter::BlockingAsync;
use embassy_stm32::can::config::{
    DataBitTiming, FrameTransmissionConfig, GlobalFilter, NominalBitTiming, NonMatchingFilter,
};
use embassy_stm32::can::{CanConfigurator, OperatingMode};
use embassy_stm32::dac::DacChannel;
use embassy_stm32::flash::Flash;
use embassy_stm32::gpio::{Input, Level, Output, Pull, Speed};
use embassy_stm32::time::Hertz;
use embassy_stm32::timer::qei::Qei;
use embassy_stm32::wdg::IndependentWatchdog;
use embassy_stm32::{bind_interrupts, peripherals, rcc};
use firmware::{Config, DaisyChain, Node, Store};
use protocol::can::cyclic::DriveState;

bind_interrupts!(struct Irqs {
    FDCAN1_IT0 => embassy_stm32::can::IT0InterruptHandler<peripherals::FDCAN1>;
    FDCAN1_IT1 => embassy_stm32::can::IT1InterruptHandler<peripherals::FDCAN1>;
});

/// FDCAN kernel clock, Hz: PLL1 Q (24 MHz HSE / 6 × 80 / 4). 80 MHz is one of the CAN FD clocks
/// CiA 601-3 recommends: both bit rates below are whole numbers of time quanta.
pub const FDCAN_CLOCK_HZ: u32 = 80_000_000;
/// Nominal (arbitration) bit timing: 1 Mbit/s = 80 MHz / (1 × (1 + 63 + 16)) tq, sample point
/// 80 % ((1 + 63) / 80), SJW 16.
pub const NOMINAL_TIMING: NominalBitTiming = NominalBitTiming {
    prescaler: NonZeroU16::new(1).unwrap(),
    seg1: NonZeroU8::new(63).unwrap(),
    seg2: NonZeroU8::new(16).unwrap(),
    sync_jump_width: NonZeroU8::new(16).unwrap(),
};
/// Data-phase bit timing (FD frames with bit-rate switch): 5 Mbit/s = 80 MHz / (1 × (1 + 11 + 4))
/// tq, sample point 75 % ((1 + 11) / 16), SJW 4; with transceiver delay compensation
/// ([`TDC_OFFSET`]), which 5 Mbit/s needs (the transceiver's loop delay is a large part of the
/// 200 ns bit).
pub const DATA_TIMING: DataBitTiming = DataBitTiming {
    transceiver_delay_compensation: true,
    prescaler: NonZeroU16::new(1).unwrap(),
    seg1: NonZeroU8::new(11).unwrap(),
    seg2: NonZeroU8::new(4).unwrap(),
    sync_jump_width: NonZeroU8::new(4).unwrap(),
};
/// Transceiver delay compensation offset, FDCAN kernel clock periods: the data sample point,
/// `prescaler × (1 + seg1)` = 12 (the secondary sample point sits that far after the measured
/// transmitter delay).
pub const TDC_OFFSET: u8 = 12;
const _: () = assert!(FDCAN_CLOCK_HZ / (1 + 63 + 16) == 1_000_000 && FDCAN_CLOCK_HZ / (1 + 11 + 4) == 5_000_000);

/// Independent watchdog timeout, µs. The main loop pets it every pass (a pass takes
/// microseconds); the longest legitimate stall is a store write in service mode (no torque then),
/// which may erase a 4 KiB store unit (two pages, ≈ 50 ms) and rewrite items.
pub const IWDG_TIMEOUT_US: u32 = 250_000;

/// The node as this board instantiates it.
pub type BoardNode = Node<
    can::FdcanPort,
    BlockingAsync<store_flash::StorePages>,
    DaisyChain<Input<'static>, Output<'static>, Input<'static>, 1>,
    clock::EmbassyClock,
    joint::EncoderJoint,
>;

/// Clocks: HSE 24 MHz (the Nucleo's crystal X3) → PLL1 (÷6 × 80 = 320 MHz VCO) → R ÷2 = 160 MHz
/// SYSCLK (range-1 boost), Q ÷4 = 80 MHz FDCAN kernel clock. A crystal, not the ±1 % HSI: CAN
/// needs the bit rate within a few tenths of a percent.
fn clocks() -> embassy_stm32::Config {
    let mut c = embassy_stm32::Config::default();
    c.rcc.hse = Some(rcc::Hse { freq: Hertz(24_000_000), mode: rcc::HseMode::Oscillator });
    c.rcc.pll = Some(rcc::Pll {
        source: rcc::PllSource::HSE,
        prediv: rcc::PllPreDiv::DIV6,
        mul: rcc::PllMul::MUL80,
        divp: None,
        divq: Some(rcc::PllQDiv::DIV4),
        divr: Some(rcc::PllRDiv::DIV2),
    });
    c.rcc.sys = rcc::Sysclk::PLL1_R;
    c.rcc.boost = true;
    c.rcc.mux.fdcansel = rcc::mux::Fdcansel::PLL1_Q;
    c
}

/// Turns on transceiver delay compensation: embassy-stm32 0.6 writes the data bit timing without
/// the TDC bit and has no API for the TDC register, so the board re-enters configuration mode
/// once after start and sets both (RM0440 §44.3.3 "Transceiver delay compensation").
fn enable_tdc() {
    let r = embassy_stm32::pac::FDCAN1;
    r.cccr().modify(|w| w.set_init(true));
    while !r.cccr().read().init() {}
    r.cccr().modify(|w| w.set_cce(true));
    r.dbtp().modify(|w| w.set_tdc(true));
    r.tdcr().write(|w| {
        w.set_tdco(TDC_OFFSET);
        w.set_tdcf(0);
    });
    // Back to normal operation (CCE grants write access only while INIT is set).
    r.cccr().modify(|w| w.set_init(false));
    while r.cccr().read().init() {}
}

/// The factory serial of a board whose store has none: the XOR of the three 32-bit words of the
/// STM32's 96-bit unique device ID (wafer position, wafer and lot number), never 0 (0 means
/// "no serial"). Factory tooling may set another one ([`firmware::Node::set_serial`]).
pub fn serial_from_uid(uid: [u8; 12]) -> u32 {
    let word = |i: usize| u32::from_le_bytes([uid[i], uid[i + 1], uid[i + 2], uid[i + 3]]);
    match word(0) ^ word(4) ^ word(8) {
        0 => 1,
        s => s,
    }
}

/// Start of the provisioning-blob region: the 8 KiB of flash right below the store (memory.x ends
/// the program's FLASH below it). `probe-rs download --binary-format bin --base-address 0x0807A000
/// module.blob` puts a blob there.
pub const BLOB_START: u32 = 0x0807_A000;
const _: () = assert!(BLOB_START + 8 * 1024 == store_flash::STORE_START);
const _: () = assert!(protocol::provision::MAX_BLOB_LEN <= 8 * 1024);

/// The blob region as bytes.
fn blob_region() -> &'static [u8] {
    // SAFETY: BLOB_START .. + MAX_BLOB_LEN is internal flash, memory-mapped and always readable;
    // the program never writes it (memory.x keeps code below it, the store starts above it).
    unsafe { core::slice::from_raw_parts(BLOB_START as *const u8, protocol::provision::MAX_BLOB_LEN) }
}

#[entry]
fn main() -> ! {
    let p = embassy_stm32::init(clocks());

    // Outputs first, in their safe state: power stage disabled, brake engaged, reference zero.
    let enable = Output::new(p.PB0, Level::Low, Speed::Low);
    let brake_release = Output::new(p.PC1, Level::Low, Speed::Low);
    let reference = DacChannel::new_blocking(p.DAC1, p.PA4);
    let encoder = Qei::new(p.TIM2, p.PA0, p.PA1, Default::default());
    let joint = joint::EncoderJoint::new(encoder, reference, enable, brake_release);
    // From here on any hang or panic ends in a reset (booting, including a fresh board's serial
    // write, takes well under the timeout).
    let mut wdg = IndependentWatchdog::new(p.IWDG, IWDG_TIMEOUT_US);
    wdg.unleash();
    let mut led = Output::new(p.PA5, Level::Low, Speed::Low);

    let chain = DaisyChain {
        enable_in: Input::new(p.PB10, Pull::Down),
        enable_out: [Output::new(p.PB5, Level::Low, Speed::Low)],
        sense: [Input::new(p.PA10, Pull::Down)],
    };

    let mut fdcan = CanConfigurator::new(p.FDCAN1, p.PA11, p.PA12, Irqs);
    let mut cfg = fdcan.config().set_nominal_bit_timing(NOMINAL_TIMING).set_data_bit_timing(DATA_TIMING);
    cfg.frame_transmit = FrameTransmissionConfig::AllowFdCanAndBRS;
    // The node only acts on standard data frames: the controller drops the rest.
    cfg.global_filter = GlobalFilter::default()
        .set_handle_extended_frames(NonMatchingFilter::Reject)
        .set_reject_remote_standard_frames(true)
        .set_reject_remote_extended_frames(true);
    cfg.automatic_bus_off_recovery = true;
    fdcan.set_config(cfg);
    let bus = can::FdcanPort::new(fdcan.start(OperatingMode::NormalOperationMode));
    enable_tdc();

    let flash = BlockingAsync::new(store_flash::StorePages::new(Flash::new_blocking(p.FLASH)));
    let Ok(mut store) = Store::new(flash, 0..store_flash::STORE_LEN) else {
        panic!("store range");
    };
    // First boot from an image: a provisioning blob flashed at BLOB_START (`modrob record encode
    // --blob`) becomes the record of an empty store; a store with a record ignores it, a corrupt
    // blob is refused (the node then boots unprovisioned). The buffer lives only for this call.
    {
        let mut scratch =
            firmware::store::Aligned::<{ protocol::MAX_RECORD_LEN + firmware::store::BUFFER_SLACK }>::zeroed();
        let _ = firmware::provision::first_boot(&mut store, blob_region(), &mut scratch.0);
    }

    // The UID is the second half of every service-mode nonce (protocol::auth::Nonce).
    let config = Config { fd: true, uid: embassy_stm32::uid::uid(), ..Config::default() };
    // In .bss, not on the stack: `ci.sh`'s static-RAM figure includes the node.
    let node: &'static mut BoardNode =
        cortex_m::singleton!(: BoardNode = Node::new(bus, store, chain, clock::EmbassyClock, joint, config)).unwrap();

    if node.serial() == 0 {
        // A fresh board (no serial in its store): its factory serial from the unique device ID.
        // Failing to write it leaves serial 0; the node still works and the write is retried at
        // the next boot.
        let _ = node.set_serial(serial_from_uid(embassy_stm32::uid::uid()));
    }

    let mut bus_off = false;
    loop {
        node.poll();
        let off = node.bus_mut().is_bus_off();
        if off && !bus_off {
            node.bus_off();
        }
        bus_off = off;
        led.set_level(Level::from(node.drive_state() == DriveState::OperationEnabled));
        wdg.pet();
    }
}

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    // Power stage off and brake engaged before anything else (register writes: the drivers'
    // owners are unreachable here), then wait for the watchdog's reset.
    embassy_stm32::pac::GPIOB.bsrr().write(|w| w.set_br(0, true)); // PB0 enable low
    embassy_stm32::pac::GPIOC.bsrr().write(|w| w.set_br(1, true)); // PC1 brake release low
    loop {
        cortex_m::asm::nop();
    }
}
