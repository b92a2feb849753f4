//! The emulated peripherals of the modules (see the module doc of [`super`], *One module*): the
//! world they share — the plant, every drive's torque and brake, the daisy-chain lines, the
//! encoders — and per module its chain port ([`EmuChain`]) and its joints ([`EmuJoints`]: encoder
//! readings, motor driver, brake).

use super::*;

pub(super) struct World {
    /// The plant of the plugged prefix of the chain (`None`: no joint plugged).
    pub(super) plant: Option<Plant>,
    /// Joint torque of each drive of the whole chain (plugged or not, indexed like the plant), N·m.
    pub(super) tau: Vec<f64>,
    pub(super) brake: Vec<bool>,
    /// Module k is plugged into the chain (and powered).
    pub(super) plugged: Vec<bool>,
    /// Module k drives its enable-out on output `connector[k]`.
    pub(super) enable_out: Vec<bool>,
    pub(super) connector: Vec<usize>,
    /// Every chain joint's encoder and velocity estimate (indexed like `tau`).
    pub(super) encoders: Encoders,
}

pub(super) fn lock(w: &Mutex<World>) -> MutexGuard<'_, World> {
    w.lock().unwrap_or_else(|e| e.into_inner())
}

/// The daisy-chain port of module `k` (see the module doc).
pub struct EmuChain {
    pub(super) world: Arc<Mutex<World>>,
    pub(super) k: usize,
    pub(super) outputs: u8,
}

impl ChainPort for EmuChain {
    fn outputs(&self) -> u8 {
        self.outputs
    }
    fn enable_in(&mut self) -> bool {
        let w = lock(&self.world);
        w.plugged[self.k] && (self.k == 0 || (w.plugged[self.k - 1] && w.enable_out[self.k - 1]))
    }
    fn set_enable_out(&mut self, connector: u8, on: bool) {
        let mut w = lock(&self.world);
        if connector as usize == w.connector[self.k] {
            w.enable_out[self.k] = on;
        }
    }
    fn sensed(&mut self, connector: u8) -> bool {
        let w = lock(&self.world);
        connector as usize == w.connector[self.k] && w.plugged.get(self.k + 1).copied().unwrap_or(false)
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) struct DriveSpec {
    pub(super) joint: usize,
    pub(super) gear_ratio: f64,
    pub(super) torque_constant: f64,
    pub(super) current_max: f64,
    pub(super) prismatic: bool,
    /// The record gives the joint a holding brake (else `set_brake` does nothing).
    pub(super) has_brake: bool,
}

/// The joints of one module bound to the plant (see the module doc).
pub struct EmuJoints {
    pub(super) world: Arc<Mutex<World>>,
    pub(super) drives: Vec<DriveSpec>,
    pub(super) mode: ControlMode,
    pub(super) counts: f64,
    pub(super) noise: f64,
    pub(super) velocity_noise: f64,
    pub(super) rng: Rng,
}

impl EmuJoints {
    /// Encoder resolution of drive `d`, rad (m).
    pub(super) fn lsb(&self, d: &DriveSpec) -> f64 {
        if d.prismatic {
            1.0 / self.counts
        } else {
            2.0 * std::f64::consts::PI / self.counts
        }
    }
}

impl JointIo for EmuJoints {
    fn sample(&mut self, joint: u8) -> Result<JointSample, SensorFault> {
        let d = *self.drives.get(joint as usize).ok_or(SensorFault)?;
        let (q, qd, measured) = {
            let w = lock(&self.world);
            let p = w.plant.as_ref().filter(|p| d.joint < p.dof()).ok_or(SensorFault)?;
            (p.q()[d.joint], p.qd()[d.joint], w.encoders.read(d.joint))
        };
        let (position, velocity) = match measured {
            // The drive's own measurement (differenced velocity; noise added per sub-step).
            Some(m) => m,
            None => {
                let lsb = self.lsb(&d);
                let (nq, nv) = if self.noise > 0.0 {
                    (self.noise * self.rng.gauss(), self.noise * self.rng.gauss())
                } else {
                    (0.0, 0.0)
                };
                (((q / lsb).round() + nq.round()) * lsb, ((qd / lsb).round() + nv.round()) * lsb)
            }
        };
        let velocity = velocity + if self.velocity_noise > 0.0 { self.velocity_noise * self.rng.gauss() } else { 0.0 };
        Ok(JointSample { position: position as f32, velocity: velocity as f32, aux: Aux::None })
    }
    fn command(&mut self, joint: u8, value: f32) {
        let Some(d) = self.drives.get(joint as usize).copied() else { return };
        let current = match self.mode {
            ControlMode::Current => value as f64,
            ControlMode::Torque => value as f64 / (d.gear_ratio * d.torque_constant),
        };
        let current = current.clamp(-d.current_max, d.current_max);
        // Motor torque σ_m·i through the gear: σ_r σ_m i at the joint.
        lock(&self.world).tau[d.joint] = d.gear_ratio * d.torque_constant * current;
    }
    fn set_brake(&mut self, joint: u8, engaged: bool) {
        if let Some(d) = self.drives.get(joint as usize) {
            lock(&self.world).brake[d.joint] = engaged && d.has_brake;
        }
    }
}
