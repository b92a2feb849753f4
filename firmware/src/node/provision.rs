//! Provisioning a module's persistent settings outside the bus protocol (factory or first-boot
//! tooling): calibration, module key, serial number. Each is refused while a drive is under torque.

use super::Node;
use crate::hal::{ChainPort, Clock, FdFrame, JointIo};
use crate::store::{Calibration, StoreError};
use embedded_can::nb::Can;
use embedded_storage_async::nor_flash::NorFlash;

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    /// Writes a new calibration to flash and uses it (factory or service tooling; refused under
    /// torque).
    pub fn set_calibration(&mut self, c: Calibration) -> Result<(), StoreError> {
        if self.under_torque() {
            return Err(StoreError::Flash);
        }
        self.download = None;
        self.staged = None;
        self.store.set_calibration(c, &mut self.stage.0)?;
        self.calibration = self.store.calibration(&mut self.stage.0);
        Ok(())
    }

    /// Writes the module key to flash and uses it: the factory / first-boot provisioning path
    /// (there is no bus command for it; refused under torque).
    pub fn set_module_key(&mut self, key: &protocol::auth::Key) -> Result<(), StoreError> {
        if self.under_torque() {
            return Err(StoreError::Flash);
        }
        self.lock_service();
        self.store.set_module_key(key, &mut self.stage.0)?;
        self.module_key = self.store.module_key(&mut self.stage.0);
        self.module_key.ok_or(StoreError::Flash).map(|_| ())
    }

    /// Writes the factory serial number to flash and uses it (refused under torque).
    pub fn set_serial(&mut self, serial: u32) -> Result<(), StoreError> {
        if self.under_torque() {
            return Err(StoreError::Flash);
        }
        self.download = None;
        self.staged = None;
        self.store.set_serial(serial, &mut self.stage.0)?;
        self.serial = self.store.serial(&mut self.stage.0).ok_or(StoreError::Flash)?;
        Ok(())
    }
}
