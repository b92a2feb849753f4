//! The module's non-volatile store: a power-loss-safe key-value map (`sequential-storage`) on an
//! `embedded-storage-async` NOR flash, with five keys: [`Key::Record`] (the encoded module
//! record, [`protocol::record`]), [`Key::Calibration`], [`Key::Serial`], [`Key::ModuleKey`] (the
//! module's secret service-mode key, [`protocol::auth`]) and [`Key::NonceCounter`] (the
//! challenge counter of the service-mode nonce).
//!
//! `sequential-storage` is async; the node has no executor, so every operation is driven to
//! completion by [`embassy_futures::block_on`] (a busy poll loop with a no-op waker). A flash
//! whose operations return `Pending` would spin here: boards give a flash that completes, or
//! accept the busy wait (record writes happen only in service mode, without torque).
//!
//! Power-loss safety comes from `sequential-storage`: an item is written with its header CRC and
//! data CRC, and an interrupted write leaves the previous value of the key readable
//! (`node::tests::flash_power_loss_sweep_leaves_old_or_new_record_never_corrupt` checks this at every
//! byte of a rewrite).

use core::ops::Range;
use embassy_futures::block_on;
use embedded_storage_async::nor_flash::NorFlash;
use sequential_storage::cache::{Cache, Uncached};
use sequential_storage::map::{MapConfig, MapStorage};

/// The keys of the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Key {
    /// The encoded [`protocol::ModuleRecord`] (header, postcard payload, CRC-32).
    Record = 1,
    /// [`Calibration`], 4 bytes.
    Calibration = 2,
    /// Factory serial number, u32 little endian (4 bytes).
    Serial = 3,
    /// The module key of the service-mode challenge–response ([`protocol::auth`]), 32 bytes.
    /// Written only by the factory / first-boot path ([`Store::set_module_key`]), never over the
    /// bus; never sent.
    ModuleKey = 4,
    /// The last challenge counter used in a service-mode nonce, u32 little endian (4 bytes);
    /// absent = 0. Incremented and written before each nonce is sent.
    NonceCounter = 5,
}

/// Bytes a data buffer needs beyond the value: the 1-byte key plus up to 31 bytes of rounding to
/// the flash word (`sequential-storage` allows words up to 32 bytes).
pub const BUFFER_SLACK: usize = 32;

/// A word-aligned byte buffer (flash drivers, and the mock flash, require aligned write buffers).
#[derive(Clone)]
#[repr(C, align(8))]
pub struct Aligned<const N: usize>(pub [u8; N]);

impl<const N: usize> Aligned<N> {
    /// All zero.
    pub const fn zeroed() -> Self {
        Aligned([0; N])
    }
}

/// Per-module calibration kept beside the record.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Calibration {
    /// Added to the link-side encoder position, rad (m).
    pub position_offset: f32,
}

impl Calibration {
    fn to_bytes(self) -> [u8; 4] {
        self.position_offset.to_le_bytes()
    }
    fn from_bytes(b: &[u8]) -> Option<Calibration> {
        let b: [u8; 4] = b.try_into().ok()?;
        let position_offset = f32::from_le_bytes(b);
        position_offset.is_finite().then_some(Calibration { position_offset })
    }
}

/// Why a store operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StoreError {
    /// The flash driver reported an error, or `sequential-storage` found the map corrupt.
    Flash,
    /// The value does not fit the buffer or the flash.
    TooBig,
}

type Map<F> = MapStorage<u8, F, Cache<Uncached, Uncached, Uncached, u8>>;

/// The key-value map on flash range `range` of `F`.
///
/// Every operation takes a scratch buffer (word-aligned, see [`Aligned`]) at least as large as the
/// **largest item in the map** plus [`BUFFER_SLACK`] — not just the item asked for: reads scan the
/// items of a page and writes may migrate them. The node passes its record-sized buffers.
pub struct Store<F: NorFlash> {
    map: Map<F>,
}

fn map_err<E>(e: sequential_storage::Error<E>) -> StoreError {
    match e {
        sequential_storage::Error::BufferTooSmall(_)
        | sequential_storage::Error::BufferTooBig
        | sequential_storage::Error::ItemTooBig
        | sequential_storage::Error::FullStorage => StoreError::TooBig,
        _ => StoreError::Flash,
    }
}

impl<F: NorFlash> Store<F> {
    /// A store on `range` (page-aligned, at least two erase pages, each large enough for the
    /// largest record plus headers). `Err` if the range is not usable.
    pub fn new(flash: F, range: Range<u32>) -> Result<Store<F>, StoreError> {
        let config = MapConfig::try_new(range).map_err(|_| StoreError::TooBig)?;
        Ok(Store { map: MapStorage::new(flash, config, Cache::new_uncached()) })
    }

    /// Reads `key` into `buf` (see [`Store`] for its size); returns the byte range of the value inside `buf`, `None` if the
    /// key was never written.
    pub fn read(&mut self, key: Key, buf: &mut [u8]) -> Result<Option<Range<usize>>, StoreError> {
        let base = buf.as_ptr() as usize;
        let v: Option<&[u8]> = block_on(self.map.fetch_item(buf, &(key as u8))).map_err(map_err)?;
        Ok(v.map(|s| {
            let start = s.as_ptr() as usize - base;
            start..start + s.len()
        }))
    }

    /// Writes `value` under `key`, using `scratch` (at least `value.len() + BUFFER_SLACK` bytes,
    /// word-aligned) as the serialisation buffer.
    pub fn write(&mut self, key: Key, value: &[u8], scratch: &mut [u8]) -> Result<(), StoreError> {
        if scratch.len() < value.len() + BUFFER_SLACK {
            return Err(StoreError::TooBig);
        }
        block_on(self.map.store_item(scratch, &(key as u8), &value)).map_err(map_err)
    }

    /// Reads the calibration (default if absent or unreadable). `scratch`: see [`Store`].
    pub fn calibration(&mut self, scratch: &mut [u8]) -> Calibration {
        match self.read(Key::Calibration, scratch) {
            Ok(Some(r)) => Calibration::from_bytes(&scratch[r]).unwrap_or_default(),
            _ => Calibration::default(),
        }
    }

    /// Writes the calibration. `scratch`: see [`Store`].
    pub fn set_calibration(&mut self, c: Calibration, scratch: &mut [u8]) -> Result<(), StoreError> {
        self.write(Key::Calibration, &c.to_bytes(), scratch)
    }

    /// Reads the factory serial number, if one was written. `scratch`: see [`Store`].
    pub fn serial(&mut self, scratch: &mut [u8]) -> Option<u32> {
        let r = self.read(Key::Serial, scratch).ok()??;
        let b: [u8; 4] = scratch[r].try_into().ok()?;
        Some(u32::from_le_bytes(b))
    }

    /// Writes the factory serial number. `scratch`: see [`Store`].
    pub fn set_serial(&mut self, serial: u32, scratch: &mut [u8]) -> Result<(), StoreError> {
        self.write(Key::Serial, &serial.to_le_bytes(), scratch)
    }

    /// Reads the module key, if one was provisioned. `scratch`: see [`Store`].
    pub fn module_key(&mut self, scratch: &mut [u8]) -> Option<protocol::auth::Key> {
        let r = self.read(Key::ModuleKey, scratch).ok()??;
        scratch[r].try_into().ok()
    }

    /// Writes the module key (factory / first-boot provisioning only). `scratch`: see [`Store`].
    pub fn set_module_key(&mut self, key: &protocol::auth::Key, scratch: &mut [u8]) -> Result<(), StoreError> {
        self.write(Key::ModuleKey, key, scratch)
    }

    /// The last challenge counter used (0 if none was ever written); `Err` if the flash cannot be
    /// read or the value is malformed — the node then sends no nonce. `scratch`: see [`Store`].
    pub fn nonce_counter(&mut self, scratch: &mut [u8]) -> Result<u32, StoreError> {
        match self.read(Key::NonceCounter, scratch)? {
            None => Ok(0),
            Some(r) => {
                let b: [u8; 4] = scratch[r].try_into().map_err(|_| StoreError::Flash)?;
                Ok(u32::from_le_bytes(b))
            }
        }
    }

    /// Takes the next challenge counter: reads the last one, writes last + 1 and reads it back,
    /// and only then returns it (power-loss safe: an interrupted write leaves the old value, and
    /// a counter is returned only once it is in flash, so no nonce is ever used twice). `Err` at
    /// `u32::MAX` (the counter never wraps) or on a flash error. `scratch`: see [`Store`].
    pub fn next_nonce_counter(&mut self, scratch: &mut [u8]) -> Result<u32, StoreError> {
        let next = self.nonce_counter(scratch)?.checked_add(1).ok_or(StoreError::TooBig)?;
        self.write(Key::NonceCounter, &next.to_le_bytes(), scratch)?;
        if self.nonce_counter(scratch)? != next {
            return Err(StoreError::Flash);
        }
        Ok(next)
    }

    /// The flash (tests inspect or corrupt it).
    pub fn flash(&mut self) -> &mut F {
        self.map.flash()
    }

    /// Gives the flash back.
    pub fn into_flash(self) -> F {
        self.map.destroy().0
    }
}
