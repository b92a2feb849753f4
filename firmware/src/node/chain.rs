//! Discovery (the daisy chain) of a [`Node`] (protocol `can::discovery`): answering queries in chain order,
//! taking an address, driving the enable-out of the next module, and the record summary it
//! reports.

use super::*;

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    pub(super) fn on_discovery(&mut self, c: discovery::Command) {
        use discovery::{Command, Reply};
        match c {
            Command::Query => {
                if self.address.is_none() && self.chain.enable_in() {
                    let outputs = self.chain.outputs();
                    self.send(
                        &Message::DiscoveryReply(Reply::Identify {
                            serial: self.serial,
                            type_id: self.type_id,
                            outputs,
                        }),
                        false,
                    );
                }
            }
            Command::Assign { serial, address, first_joint } => {
                if self.address.is_none() && serial == self.serial && self.chain.enable_in() {
                    self.address = Some(address);
                    self.first_joint = first_joint;
                    let joints = self.joints.len() as u8;
                    self.send(&Message::DiscoveryReply(Reply::AddressAck { serial, address, joints }), false);
                    // Boot-up message now that the node has an identifier, then heartbeats.
                    self.heartbeat(NmtState::BootUp);
                    self.next_heartbeat_us = self.clock.now_us() + self.cfg.heartbeat_ms as u64 * 1000;
                    if self.record_state != RecordState::Valid {
                        self.emergency(ErrorCode::RECORD_INVALID, self.record_info());
                    }
                }
            }
            Command::EnableSuccessor { address, connector } => {
                if Some(address) == self.address && connector < self.chain.outputs() {
                    for c in 0..self.chain.outputs() {
                        self.chain.set_enable_out(c, c == connector);
                    }
                    let mut occupied = 0u8;
                    for c in 0..self.chain.outputs().min(8) {
                        if self.chain.sensed(c) {
                            occupied |= 1 << c;
                        }
                    }
                    self.send(
                        &Message::DiscoveryReply(Reply::Successor { address, enabled: connector, occupied }),
                        false,
                    );
                }
            }
            Command::Reset => {
                self.stop_motion();
                self.lock_service();
                self.upload = None;
                self.address = None;
                self.first_joint = NO_JOINT;
                for c in 0..self.chain.outputs() {
                    self.chain.set_enable_out(c, false);
                }
            }
        }
    }

    pub(super) fn record_info(&self) -> u32 {
        match self.record_state {
            RecordState::Valid => 0,
            RecordState::Missing => 1,
            RecordState::Unreadable => 2,
            RecordState::Bad(RecordFault::Decode(_)) => 3,
            RecordState::Bad(RecordFault::Invalid(p)) => 0x100 | p.unit.map_or(0xFF, |u| u.min(0xFE) as u32),
        }
    }
}
