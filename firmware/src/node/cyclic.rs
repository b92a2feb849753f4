//! The cyclic exchange of a [`Node`] (protocol `can::cyclic`): set-points from the command
//! frames, and at each SYNC the joints sampled, the feedback sent, the command watchdog and the
//! limits supervised, the outputs written.

use super::*;

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    /// A set-point for the node's joint `j`; once every joint has one, the command set of the cycle
    /// is complete (this restarts the time-based watchdog).
    pub(super) fn on_setpoint(&mut self, j: usize, v: i16) {
        if v != SETPOINT_NONE {
            self.pending[j] = Some(v);
            if self.pending[..self.joints.len()].iter().all(Option::is_some) {
                self.last_valid_us = self.clock.now_us();
            }
        }
    }

    pub(super) fn on_sync(&mut self, counter: u8) {
        let nj = self.joints.len();
        // 1. The set-points of the previous cycle become active; a missing one is a missed cycle.
        let mut complete = nj > 0;
        for j in 0..nj {
            match self.pending[j].take() {
                Some(v) => self.active[j] = Some(v),
                None => complete = false,
            }
        }
        if complete {
            self.missed = 0;
        } else if self.drive == DriveState::OperationEnabled {
            self.missed = self.missed.saturating_add(1);
        }
        // 2. Sample every joint.
        let now = self.clock.now_us();
        self.last_tick_us = now;
        self.sample_joints();
        let sensor_ok = self.sensor_ok;
        let driving = self.under_torque() || self.drive == DriveState::QuickStopActive;
        if sensor_ok != (1u8 << nj) - 1 && driving && self.drive != DriveState::Fault {
            // The first joint whose sample failed, in bits 24–31.
            let j = (!sensor_ok).trailing_zeros();
            self.fault(ErrorCode::ENCODER, j << 24);
        }
        // Power-stage faults (over-temperature, over-current) latch in every drive state: a drive
        // that is hot or tripped must not be enabled either. Only the first joint's is reported.
        if self.drive != DriveState::Fault {
            if let Some((j, f)) = (0..nj).find_map(|j| self.joint.drive_fault(j as u8).map(|f| (j, f))) {
                self.fault(f.code(), (j as u32) << 24);
            }
        }
        // Limits of any joint → quick stop of the module. Written so that NaN counts as outside.
        if self.drive == DriveState::OperationEnabled {
            for (j, (d, s)) in self.joints.iter().zip(self.last_sample.iter()).enumerate() {
                let inside = s.position >= d.position_min
                    && s.position <= d.position_max
                    && libm::fabsf(s.velocity) <= d.velocity_max;
                if !inside {
                    let info = (j as u32) << 24 | (position_counts(s.position) as u32 & 0x00FF_FFFF);
                    self.begin_stop();
                    self.drive = DriveState::QuickStopActive;
                    self.emergency(ErrorCode::LIMIT, info);
                    break;
                }
            }
        }
        // 3. Command watchdog.
        let (w, _) = self.cfg.watchdog();
        if self.drive == DriveState::OperationEnabled && self.missed >= w {
            self.fault(ErrorCode::COMMAND_TIMEOUT, self.missed as u32);
        }
        self.advance_stop(now);
        // 4. Output.
        self.write_outputs();
        // 5. One feedback frame per joint, joint 0 first (urgent frames go to the queue's head, so
        //    the joints go in reverse and a joint's motor frame before its feedback frame). An
        //    elastic joint sends both sides in one 16-byte frame when its frames go out as CAN FD.
        let Some(address) = self.address else { return };
        let fd = self.cfg.fd && B::Frame::new_fd(StandardId::ZERO, &[]).is_some();
        for j in (0..nj).rev() {
            let Some(id) = NodeId::new(address.get().saturating_add(j as u8)) else { continue };
            let (d, s) = (self.joints[j], self.last_sample[j]);
            let (aux_kind, aux) = match s.aux {
                Aux::None => (AuxKind::None, 0),
                Aux::Torque(t) => (AuxKind::Torque, to_q15(t / d.torque_max)),
                Aux::Current(i) => (AuxKind::Current, to_q15(i / d.current_max)),
                Aux::MotorPosition(theta) => {
                    let x = (theta / d.gear_ratio - s.position) / DEFLECTION_LSB as f32;
                    (
                        AuxKind::Deflection,
                        if x.is_finite() { libm::roundf(x).clamp(-32768.0, 32767.0) as i16 } else { 0 },
                    )
                }
            };
            let motor = if d.elastic { s.motor } else { None };
            // An elastic joint sampled without its motor side: no motor side on the bus, a warning.
            let warning = (d.elastic && motor.is_none())
                || self.saturated & (1 << j) != 0
                || sensor_ok & (1 << j) == 0
                || self.record_state != RecordState::Valid;
            let link = Feedback {
                drive: self.drive,
                warning,
                aux_kind,
                cycle_mod4: counter % 4,
                position: position_counts(s.position),
                velocity: velocity_counts(s.velocity),
                aux,
            };
            let Some(MotorSample { position, velocity }) = motor else {
                self.send(&Message::Feedback(id, link), true);
                continue;
            };
            let ef = ElasticFeedback {
                link,
                motor_position: position_counts(position),
                motor_velocity: motor_velocity_counts(velocity),
            };
            if fd {
                self.send(&Message::ElasticFeedback(id, ef), true);
            } else {
                self.send(&Message::MotorFeedback(id, ef.motor()), true);
                self.send(&Message::Feedback(id, link), true);
            }
        }
    }
}
