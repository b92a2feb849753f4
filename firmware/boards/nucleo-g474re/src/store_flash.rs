//! The module store's flash: the last 16 KiB of the STM32G474RE's flash, through embassy-stm32's
//! blocking flash driver.
//!
//! Layout (dual-bank mode, the G474RE's factory option bytes: two banks of 256 KiB, 2 KiB pages):
//! the store is bank 2 pages 120..=127, addresses `0x0807_C000..0x0808_0000`
//! ([`STORE_START`]..[`STORE_END`]). memory.x ends FLASH at `0x0807_C000`, so the linker can never
//! place code or constants there; `ci.sh` checks the binary against that reduced budget.
//!
//! Why this adapter exists: the node's [`firmware::Store`] runs `sequential-storage` on an
//! `embedded_storage_async::nor_flash::NorFlash`; embassy's G4 flash driver is blocking (its
//! async mode needs an executor to be worth anything). [`StorePages`] is the blocking view of the
//! store area — offsets relative to [`STORE_START`], erase unit two physical pages — and
//! `embassy_embedded_hal::adapter::BlockingAsync` lifts it to the async trait (its futures
//! complete on the first poll, so the store's `block_on` never spins).
//!
//! Why two physical pages per erase unit: `sequential-storage` keeps every item inside one erase
//! page, and the largest module record is [`protocol::MAX_RECORD_LEN`] = 2048 bytes plus item
//! and page headers — more than one 2 KiB page. With 4 KiB units the store has 4 of them.
//! Erasing a unit erases its two pages (about 2 × 22 ms, well inside the watchdog's 250 ms).
//!
//! Timing: embassy erases each page inside a critical section (≈ 22 ms with interrupts off;
//! embassy-time's TIM4 driver tolerates up to half its 65.5 ms overflow period) and the node
//! stands still meanwhile, so CAN frames arriving then may overflow the FDCAN's 3-element receive
//! FIFO. Store writes happen only in service mode (no torque) or at a fresh board's first boot
//! (its serial), and the host waits for the commit's response, so nothing of the cyclic path is
//! lost.

use embassy_stm32::flash::{Blocking, Error, Flash, FLASH_BASE};
use embedded_storage::nor_flash::{ErrorType, NorFlash, ReadNorFlash};

/// First byte of the store (absolute address).
pub const STORE_START: u32 = 0x0807_C000;
/// One past the last byte of the store (the end of the 512 KiB flash).
pub const STORE_END: u32 = 0x0808_0000;
/// Size of the store, bytes (16 KiB).
pub const STORE_LEN: u32 = STORE_END - STORE_START;
/// Physical flash page in dual-bank mode, bytes.
pub const PHYSICAL_PAGE: u32 = 2048;
/// The store's erase unit: two physical pages, bytes.
pub const STORE_PAGE: u32 = 2 * PHYSICAL_PAGE;

const _: () = assert!(
    STORE_START.is_multiple_of(STORE_PAGE) && STORE_LEN.is_multiple_of(STORE_PAGE) && STORE_LEN / STORE_PAGE >= 2
);
// The largest record, its item header and the page's header fit one erase unit.
const _: () = assert!(protocol::MAX_RECORD_LEN + firmware::store::BUFFER_SLACK + 64 <= STORE_PAGE as usize);
const _: () = assert!(STORE_END == FLASH_BASE as u32 + embassy_stm32::flash::FLASH_SIZE as u32);

/// The store area of the flash as a blocking NOR flash: offset 0 is [`STORE_START`],
/// capacity [`STORE_LEN`], erase size [`STORE_PAGE`], write size 8 bytes (the G4 programs
/// double words).
pub struct StorePages {
    flash: Flash<'static, Blocking>,
}

impl StorePages {
    /// Takes the flash driver.
    pub fn new(flash: Flash<'static, Blocking>) -> Self {
        StorePages { flash }
    }

    /// The driver's offset (from the flash base) of store offset `offset`.
    fn at(offset: u32) -> u32 {
        STORE_START - FLASH_BASE as u32 + offset
    }

    fn check(offset: u32, len: usize) -> Result<(), Error> {
        match offset.checked_add(len as u32) {
            Some(end) if end <= STORE_LEN => Ok(()),
            _ => Err(Error::Size),
        }
    }
}

impl ErrorType for StorePages {
    type Error = Error;
}

impl ReadNorFlash for StorePages {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Error> {
        Self::check(offset, bytes.len())?;
        self.flash.blocking_read(Self::at(offset), bytes)
    }

    fn capacity(&self) -> usize {
        STORE_LEN as usize
    }
}

impl NorFlash for StorePages {
    const WRITE_SIZE: usize = embassy_stm32::flash::WRITE_SIZE;
    const ERASE_SIZE: usize = STORE_PAGE as usize;

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Error> {
        Self::check(offset, bytes.len())?;
        self.flash.blocking_write(Self::at(offset), bytes)
    }

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Error> {
        if from > to {
            return Err(Error::Size);
        }
        Self::check(from, (to - from) as usize)?;
        self.flash.blocking_erase(Self::at(from), Self::at(to))
    }
}
