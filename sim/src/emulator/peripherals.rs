//! The emulated peripherals of the modules (see the module doc of [`super`], *One module*): the
//! world they share — the plant, every drive's torque and brake, the daisy-chain lines, the
//! encoders — and per module its chain port ([`EmuChain`]) and its joints ([`EmuJoints`]: encoder
//! readings, motor driver, brake, and the joint faults injected into them: [`JointFault`]).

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
    /// Every chain joint's injected faults (indexed like `tau`).
    pub(super) faults: Vec<InjectedFaults>,
    /// Virtual time of the nodes' polls in the current sub-step (its end), µs.
    pub(super) now_us: u64,
}

/// A fault of one joint's sensors or power stage that the emulator can inject
/// ([`super::Emulator::inject_joint_fault`]). Each is a lasting hardware condition: from its
/// instant on until [`super::Emulator::clear_joint_faults`], through power cycles and unplugging
/// (the module keeps its defect).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointFault {
    /// The joint's encoder fails: every [`JointIo::sample`] returns [`SensorFault`] (link and
    /// motor side alike).
    Sensor,
    /// The power stage reports over-temperature ([`JointIo::drive_fault`]).
    OverTemperature,
    /// The power stage reports over-current ([`JointIo::drive_fault`]).
    OverCurrent,
}

/// The faults injected into one chain joint: each the virtual time it starts at, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct InjectedFaults {
    pub(super) sensor_from_us: Option<u64>,
    /// Over-temperature or over-current; a later injection replaces an earlier one.
    pub(super) drive: Option<(DriveFault, u64)>,
}

impl InjectedFaults {
    pub(super) fn inject(&mut self, f: JointFault, at_us: u64) {
        match f {
            JointFault::Sensor => self.sensor_from_us = Some(at_us),
            JointFault::OverTemperature => self.drive = Some((DriveFault::OverTemperature, at_us)),
            JointFault::OverCurrent => self.drive = Some((DriveFault::OverCurrent, at_us)),
        }
    }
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
    /// The record's joint is elastic: the drive has a motor encoder as well.
    pub(super) elastic: bool,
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
    /// Noise of the motor encoders of elastic joints (its own stream: the link side reads the
    /// same with and without them).
    pub(super) motor_rng: Rng,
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

impl DriveSpec {
    /// Link-referred step of the motor encoder, given the link encoder's step: the same counts
    /// per motor revolution, i.e. `link_lsb / σ_r` (a gear ratio below 1 or not finite keeps the
    /// link step).
    pub(super) fn motor_lsb(&self, link_lsb: f64) -> f64 {
        if self.gear_ratio.is_finite() && self.gear_ratio >= 1.0 {
            link_lsb / self.gear_ratio
        } else {
            link_lsb
        }
    }
}

/// What an encoder of step `lsb` reports at position `x`, velocity `xd` when the drive does not
/// difference its samples ([`super::VelocitySensing::Plant`]): both rounded to whole steps, with
/// `noise` counts of noise (standard deviation) from `rng`.
fn ideal_reading(x: f64, xd: f64, lsb: f64, noise: f64, rng: &mut Rng) -> (f64, f64) {
    let (nx, nv) = if noise > 0.0 { (noise * rng.gauss(), noise * rng.gauss()) } else { (0.0, 0.0) };
    (((x / lsb).round() + nx.round()) * lsb, ((xd / lsb).round() + nv.round()) * lsb)
}

impl JointIo for EmuJoints {
    fn sample(&mut self, joint: u8) -> Result<JointSample, SensorFault> {
        let d = *self.drives.get(joint as usize).ok_or(SensorFault)?;
        let (q, qd, measured, theta, theta_d, measured_motor) = {
            let w = lock(&self.world);
            if w.faults.get(d.joint).and_then(|f| f.sensor_from_us).is_some_and(|t| w.now_us >= t) {
                return Err(SensorFault);
            }
            let p = w.plant.as_ref().filter(|p| d.joint < p.dof()).ok_or(SensorFault)?;
            let k = d.joint;
            (p.q()[k], p.qd()[k], w.encoders.read(k), p.theta()[k], p.theta_d()[k], w.encoders.read_motor(k))
        };
        let lsb = self.lsb(&d);
        let (position, velocity) = match measured {
            // The drive's own measurement (differenced velocity; noise added per sub-step).
            Some(m) => m,
            None => ideal_reading(q, qd, lsb, self.noise, &mut self.rng),
        };
        let velocity = velocity + if self.velocity_noise > 0.0 { self.velocity_noise * self.rng.gauss() } else { 0.0 };
        // The motor encoder of an elastic joint: θ, θ̇ (link-referred), σ_r times finer than the link side.
        let motor = d.elastic.then(|| {
            let (position, velocity) = measured_motor
                .unwrap_or_else(|| ideal_reading(theta, theta_d, d.motor_lsb(lsb), self.noise, &mut self.motor_rng));
            let noise = if self.velocity_noise > 0.0 { self.velocity_noise * self.motor_rng.gauss() } else { 0.0 };
            MotorSample { position: position as f32, velocity: (velocity + noise) as f32 }
        });
        Ok(JointSample { position: position as f32, velocity: velocity as f32, aux: Aux::None, motor })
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
    fn drive_fault(&mut self, joint: u8) -> Option<DriveFault> {
        let d = self.drives.get(joint as usize)?;
        let w = lock(&self.world);
        w.faults.get(d.joint)?.drive.filter(|&(_, t)| w.now_us >= t).map(|(f, _)| f)
    }
}
