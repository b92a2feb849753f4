//! The stop reaction and the drive outputs of a [`Node`] (see the module doc of [`super`],
//! *Stop reaction*): sampling the joints, starting and advancing each joint's decelerate and hold
//! phases, and turning set-points or stop phases into motor commands and brake lines.

use super::*;

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    /// Samples every joint (calibration offset added to q and θ); a failed sample keeps the last one and
    /// clears the joint's bit in `sensor_ok`.
    pub(super) fn sample_joints(&mut self) {
        self.sensor_ok = 0;
        for j in 0..self.joints.len() {
            if let Ok(mut s) = self.joint.sample(j as u8) {
                s.position += self.calibration.position_offset;
                if let Some(m) = s.motor.as_mut() {
                    m.position += self.calibration.position_offset;
                }
                self.last_sample[j] = s;
                self.sensor_ok |= 1 << j;
            }
        }
    }

    pub(super) fn sensor_works(&self, j: usize) -> bool {
        self.sensor_ok & (1 << j) != 0
    }

    /// The drive is leaving operation enabled (call before changing `drive`): start the stop
    /// reaction of every joint. A reaction already running goes on unchanged.
    pub(super) fn begin_stop(&mut self) {
        if self.drive != DriveState::OperationEnabled || self.stop.is_some() || self.joints.is_empty() {
            return;
        }
        let now = self.clock.now_us();
        let mut run = StopRun { t0_us: now, ff: [0.0; MAX_UNITS], phase: [Phase::Braked; MAX_UNITS] };
        for (j, d) in self.joints.iter().enumerate() {
            run.ff[j] = match self.cfg.control {
                ControlMode::Torque => self.last_output[j],
                ControlMode::Current => self.last_output[j] * d.torque_constant,
            };
            run.phase[j] = if d.stop.decelerate_ms > 0 && self.sensor_works(j) {
                Phase::Decelerate
            } else {
                self.hold_phase(j, now)
            };
        }
        self.stop = Some(run);
    }

    /// The phase after joint `j`'s deceleration, entered at `now`.
    pub(super) fn hold_phase(&self, j: usize, now: u64) -> Phase {
        match self.joints.get(j).map(|d| d.stop.hold) {
            Some(Hold::Servo { .. }) => Phase::Holding { q: self.last_sample[j].position, since_us: now },
            _ => Phase::Braked,
        }
    }

    /// Moves every joint's stop reaction on to `now` (after a sample); ends the reaction when every
    /// joint is braked or released, and a quick stop when no joint decelerates any more.
    pub(super) fn advance_stop(&mut self, now: u64) {
        let Some(mut run) = self.stop else {
            if self.drive == DriveState::QuickStopActive {
                self.drive = DriveState::SwitchOnDisabled;
            }
            return;
        };
        for j in 0..self.joints.len() {
            let d = self.joints[j];
            let s = self.last_sample[j];
            match run.phase[j] {
                Phase::Decelerate => {
                    let window_over = now.saturating_sub(run.t0_us) >= d.stop.decelerate_ms as u64 * 1000;
                    // Written so that a NaN speed ends the deceleration.
                    let moving = libm::fabsf(s.velocity) > self.cfg.standstill_velocity;
                    if window_over || !moving || !self.sensor_works(j) {
                        run.phase[j] = self.hold_phase(j, now);
                    }
                }
                Phase::Holding { since_us, .. } => {
                    let limit_us = match d.stop.hold {
                        Hold::Servo { time_ms, .. } => time_ms as u64 * 1000,
                        Hold::Brake => 0,
                    };
                    if now.saturating_sub(since_us) >= limit_us {
                        run.phase[j] = Phase::Released;
                        let info = (j as u32) << 24 | (position_counts(s.position) as u32 & 0x00FF_FFFF);
                        self.emergency(ErrorCode::HOLD_EXPIRED, info);
                    }
                }
                Phase::Braked | Phase::Released => {}
            }
        }
        let phases = &run.phase[..self.joints.len()];
        if self.drive == DriveState::QuickStopActive && !phases.contains(&Phase::Decelerate) {
            self.drive = DriveState::SwitchOnDisabled;
        }
        let done = phases.iter().all(|p| matches!(p, Phase::Braked | Phase::Released));
        self.stop = if done { None } else { Some(run) };
    }

    /// Torque off without a fault: enabled or stopping drives go to switch-on disabled (a latched
    /// fault stays); the joints run their stop reaction.
    pub(super) fn stop_motion(&mut self) {
        self.begin_stop();
        if self.drive != DriveState::Fault {
            self.drive = DriveState::SwitchOnDisabled;
        }
        self.write_outputs();
    }

    pub(super) fn quick_stop_if_moving(&mut self) {
        if self.drive == DriveState::OperationEnabled {
            self.begin_stop();
            self.drive = DriveState::QuickStopActive;
            self.write_outputs();
        }
    }

    /// Largest output magnitude of a joint: torque N·m or current A.
    pub(super) fn saturation(&self, j: &JointData) -> f32 {
        match self.cfg.control {
            ControlMode::Torque => j.torque_max.min(j.current_max * j.torque_constant),
            ControlMode::Current => j.current_max.min(j.torque_max / j.torque_constant),
        }
    }

    /// The output of joint `k` for the present drive state and stop reaction, saturated with that
    /// joint's data: `(value, brake, saturated)`.
    pub(super) fn output(&self, k: usize) -> (f32, bool, bool) {
        let Some(j) = self.joints.get(k) else { return (0.0, true, false) };
        let limit = self.saturation(j);
        // A joint torque, N·m (N), as a saturated output in the control unit.
        let torque_out = |tau: f32| {
            let v = match self.cfg.control {
                ControlMode::Torque => tau,
                ControlMode::Current => tau / j.torque_constant,
            };
            if v.is_finite() {
                v.clamp(-limit, limit)
            } else {
                0.0
            }
        };
        if self.drive == DriveState::OperationEnabled {
            let full = match self.cfg.control {
                ControlMode::Torque => j.torque_max,
                ControlMode::Current => j.current_max,
            };
            let want = self.active[k].map_or(0.0, |v| q15(v) * full);
            let out = want.clamp(-limit, limit);
            return (out, false, out != want);
        }
        let Some(run) = &self.stop else { return (0.0, true, false) };
        let s = self.last_sample[k];
        let ff = run.ff[k];
        match run.phase[k] {
            Phase::Decelerate => (torque_out(ff - j.stop.damping * s.velocity), false, false),
            Phase::Holding { q, .. } => {
                let pd = match j.stop.hold {
                    Hold::Servo { kp, kd, .. } if self.sensor_works(k) => kp * (q - s.position) - kd * s.velocity,
                    _ => 0.0,
                };
                (torque_out(ff + pd), false, false)
            }
            Phase::Braked | Phase::Released => (0.0, true, false),
        }
    }

    /// Writes every joint's output (brake, then power stage).
    /// Without a valid record the joint count is unknown: joint 0 is still held safe (zero output,
    /// brake engaged); the power stages of further joints must be off at reset by hardware.
    pub(super) fn write_outputs(&mut self) {
        self.saturated = 0;
        for k in 0..self.joints.len().max(1) {
            let (cmd, brake, sat) = self.output(k);
            self.saturated |= (sat as u8) << k;
            if self.drive == DriveState::OperationEnabled {
                self.last_output[k] = cmd;
            }
            self.joint.set_brake(k as u8, brake);
            self.joint.command(k as u8, cmd);
        }
    }
}
