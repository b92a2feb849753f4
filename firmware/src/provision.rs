//! First boot from an image: a board that flashes a provisioning blob ([`protocol::provision`])
//! beside its firmware calls [`first_boot`] before building the [`crate::Node`]. A store without a
//! record takes the blob's record (and its serial) and keeps them from then on, power-loss safe
//! like any record write; a store that already holds a record ignores the blob, so a record
//! rewritten later in service mode is never overwritten by an old image. A corrupt blob is refused
//! and leaves the store as it was: the node stays unprovisioned ([`crate::RecordState::Missing`]):
//! it takes an address in discovery but reports `RECORD_INVALID`, refuses to enable, and having
//! no joints sends nothing on the cyclic identifiers.

use crate::store::{Key, Store, StoreError};
use embedded_storage_async::nor_flash::NorFlash;
use protocol::provision::{parse_blob, BlobError};

/// What [`first_boot`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FirstBoot {
    /// The store already holds a record; the blob (if any) was not looked at.
    AlreadyProvisioned,
    /// The blob's record (this many bytes) and serial were written into the store.
    Provisioned { len: usize, serial: u32 },
    /// Erased flash where the blob would be: nothing to do.
    NoBlob,
    /// The blob is not usable; the store is unchanged.
    Refused(BlobError),
}

/// Moves the record of the provisioning blob `blob` (the board's whole blob region) into `store`
/// if the store has none. `scratch` as for every [`Store`] operation (record-sized plus
/// [`crate::store::BUFFER_SLACK`]). `Err` only when the store itself fails.
pub fn first_boot<F: NorFlash>(store: &mut Store<F>, blob: &[u8], scratch: &mut [u8]) -> Result<FirstBoot, StoreError> {
    if store.read(Key::Record, scratch)?.is_some() {
        return Ok(FirstBoot::AlreadyProvisioned);
    }
    let b = match parse_blob(blob) {
        Ok(b) => b,
        Err(BlobError::Empty) => return Ok(FirstBoot::NoBlob),
        Err(e) => return Ok(FirstBoot::Refused(e)),
    };
    // Serial first: a power loss between the two writes leaves a serial and no record, and the
    // next boot provisions again.
    store.set_serial(b.serial, scratch)?;
    store.write(Key::Record, b.record, scratch)?;
    Ok(FirstBoot::Provisioned { len: b.record.len(), serial: b.serial })
}
