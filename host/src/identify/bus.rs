//! Identification over the bus: run the excitation on the arm, identify, and write the identified
//! drive parameters back into the module's record (service mode).

// Index loops over parallel per-joint arrays read more clearly than zips; `!(x >= a)` is meant:
// it rejects NaN too.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::*;
use crate::control::trajectory::JointTrajectory;

/// Settings of [`run_identification`].
#[derive(Clone, Debug)]
pub struct BusOptions {
    /// Length of the excitation ([`excitation`]), s. Default 40.
    pub duration_s: f64,
    /// Controller tracking the excitation (built from the records, nominal friction). Default PB.
    pub controller: crate::control::factory::ControllerKind,
    /// Control rate, Hz. Default 1000.
    pub rate_hz: f64,
    /// Commands in CAN FD frames. Default true.
    pub fd: bool,
    /// Discovery options.
    pub discover: crate::coordinator::discovery::Options,
    /// Signal processing of the identification.
    pub identify: Options,
}

impl Default for BusOptions {
    fn default() -> Self {
        BusOptions {
            duration_s: 40.0,
            controller: crate::control::factory::ControllerKind::Pb,
            rate_hz: 1000.0,
            fd: true,
            discover: crate::coordinator::discovery::Options::default(),
            identify: Options::default(),
        }
    }
}

/// Result of [`run_identification`].
#[derive(Debug)]
pub struct BusIdentification {
    /// The estimate (joint index 0-based).
    pub identified: Identified,
    /// The drive of the joint in the module record the model was built from (before the run).
    pub record_drive: protocol::Drive<f64>,
    /// The discovery made before the run (modules, records, model).
    pub discovery: crate::coordinator::discovery::Discovery,
    /// The report of the excitation run.
    pub report: crate::coordinator::run::RunReport,
    /// Control cycles logged (samples given to [`identify_joint_with`]).
    pub samples: usize,
}

/// Why an identification over the bus or a write-back failed.
#[derive(Debug, thiserror::Error)]
pub enum BusIdentifyError {
    #[error("discovery: {0}")]
    Discover(#[from] crate::coordinator::discovery::DiscoverError),
    #[error("excitation run: {0}")]
    Run(#[from] crate::coordinator::run::RunError),
    #[error("{0}")]
    Identify(#[from] IdentifyError),
    #[error("excitation run stopped: ‖e‖ above the instability threshold at t = {0:.3} s")]
    Unstable(f64),
    #[error("record write: {0}")]
    Write(#[from] crate::coordinator::records::WriteError),
    #[error("bus: {0}")]
    Bus(#[from] crate::coordinator::bus::BusError),
}

/// Identifies joint `joint` (0-based) of the arm behind `link` through the real cyclic loop
/// (§2.6.2): resets the chain's addresses ([`crate::coordinator::discovery::reset_chain`]), discovers it and
/// synthesizes the model, resets it again and runs the [`excitation`] of that joint
/// (`options.duration_s`, the others held at 0) with [`crate::coordinator::run::run`] (approach, enable,
/// cyclic control, safe stop), logs every cycle's [`Sample`] through `Hooks::telemetry` and
/// fits [`identify_joint_with`] at the control period — for an elastic joint
/// [`identify_motor_friction`](super::identify_motor_friction) (§4.8.2: β_v, β_c of the motor
/// side; the rotor inertia stays the record's). An elastic assembly needs an elastic law in
/// `options.controller` (e.g. `ffwd-fbk`).
pub fn run_identification<B: crate::coordinator::bus::CanBus>(
    link: &mut crate::coordinator::link::Link<B>,
    joint: usize,
    options: &BusOptions,
) -> Result<BusIdentification, BusIdentifyError> {
    use crate::control::trajectory::spec::{CustomTrajectory, TrajectorySpec};
    use crate::coordinator::run::{run, Hooks, RunSpec};
    // The chain may have been discovered before (a run, an earlier identification): modules with
    // an address do not answer a discovery query.
    crate::coordinator::discovery::reset_chain(link)?;
    let discovery = crate::coordinator::discovery::discover(link, &options.discover)?;
    let model = discovery.synthesis.model.clone();
    let exc = excitation(&model, joint, options.duration_s)?;
    crate::coordinator::discovery::reset_chain(link)?;
    // Built once per assembly; `max_reassemblies: 0` makes a change of the chain end the run with
    // an error, so it is never built for another DOF.
    let build = move |_dof: usize| -> Box<dyn JointTrajectory + Send> { Box::new(exc.clone()) };
    let spec = RunSpec {
        controller: options.controller,
        trajectory: TrajectorySpec::Custom(CustomTrajectory(std::sync::Arc::new(build))),
        rate_hz: options.rate_hz,
        fd: options.fd,
        discover: options.discover.clone(),
        max_reassemblies: 0,
        ..RunSpec::default()
    };
    let mut samples: Vec<Sample> = Vec::with_capacity((options.duration_s * options.rate_hz) as usize + 1000);
    let mut sink = |s: &Sample| samples.push(*s);
    let report = run(link, &spec, &mut Hooks { telemetry: Some(&mut sink), ..Hooks::default() })?;
    if let Some(t) = report.unstable_at_s {
        return Err(BusIdentifyError::Unstable(t));
    }
    let dt = crate::coordinator::cyclic::CyclicOptions::for_rate(options.rate_hz, options.fd).period_us as f64 * 1e-6;
    // An elastic joint: its drive friction acts on the motor side (eq. 4.1b) and is fitted by the
    // §4.8.2 regression; its rotor inertia stays the record's (the regression needs it).
    let identified = match model.links.get(joint) {
        Some(l) if l.elastic.is_some() => {
            let f = super::identify_motor_friction(&model, &samples, joint, dt, &options.identify)?;
            let sigma2 = l.drive.gear_ratio * l.drive.gear_ratio;
            super::Identified {
                joint,
                rotor_inertia_eq: sigma2 * l.drive.rotor_inertia,
                rotor_inertia: l.drive.rotor_inertia,
                viscous: f.viscous,
                coulomb: f.coulomb,
                rms_residual: f.rms_residual,
                samples_used: f.samples,
            }
        }
        _ => identify_joint_with(&model, &samples, joint, dt, &options.identify)?,
    };
    Ok(BusIdentification {
        identified,
        record_drive: model.links[joint].drive,
        discovery,
        report,
        samples: samples.len(),
    })
}

/// The record of discovered module holding joint `joint` (0-based) with that joint's drive
/// replaced by `drive` (f32), the revision incremented, and — where the record carries Tab. 3.1
/// bounds that do not contain a new value — the bound widened to it. Returns the module index
/// and the new record.
pub fn record_with_drive(
    discovery: &crate::coordinator::discovery::Discovery,
    joint: usize,
    drive: &protocol::Drive<f64>,
) -> Result<(usize, protocol::ModuleRecord), IdentifyError> {
    let dof = discovery.dof();
    let m = discovery
        .modules
        .iter()
        .find(|m| (m.first_joint as usize..m.first_joint as usize + m.joints as usize).contains(&joint))
        .ok_or(IdentifyError::JointOutOfRange { joint, dof })?;
    let k = joint - m.first_joint as usize;
    let mut rec = m.record.clone();
    let unit = rec
        .units
        .iter_mut()
        .filter(|u| matches!(u, protocol::Unit::Joint { .. }))
        .nth(k)
        .ok_or(IdentifyError::JointOutOfRange { joint, dof })?;
    let protocol::Unit::Joint { unit, bounds, .. } = unit else { unreachable!() };
    let d = &mut unit.drive;
    d.rotor_inertia = drive.rotor_inertia as f32;
    d.viscous = drive.viscous as f32;
    d.coulomb = drive.coulomb as f32;
    if let Some(b) = bounds {
        let widen = |b: &mut protocol::Bound<f32>, v: f32| {
            b.lo = b.lo.min(v);
            b.hi = b.hi.max(v);
        };
        widen(&mut b.drive.rotor_inertia, d.rotor_inertia);
        widen(&mut b.drive.viscous, d.viscous);
        widen(&mut b.drive.coulomb, d.coulomb);
    }
    rec.identity.revision = rec.identity.revision.wrapping_add(1);
    Ok((m.index, rec))
}

/// Writes the identified I_m (= I_eq / σ_r²), β_v and β_c of `id.joint` into the record of the
/// module that holds it ([`record_with_drive`], [`crate::coordinator::records::write_record`]: service
/// mode, download, commit, read-back). Puts that module into NMT pre-operational first (service
/// mode is refused while operational; its drive must be disabled, as after a run's safe stop).
/// Returns the module index and the record read back.
pub fn write_identified<B: crate::coordinator::bus::CanBus>(
    link: &mut crate::coordinator::link::Link<B>,
    discovery: &crate::coordinator::discovery::Discovery,
    id: &Identified,
    options: &crate::coordinator::discovery::Options,
) -> Result<(usize, protocol::ModuleRecord), BusIdentifyError> {
    use protocol::can::nmt::{NmtCommand, NmtCs};
    use protocol::can::Message;
    let joint = id.joint;
    let drive = id.to_drive(
        discovery
            .synthesis
            .model
            .links
            .get(joint)
            .ok_or(IdentifyError::JointOutOfRange { joint, dof: discovery.dof() })?
            .drive,
    );
    let (k, rec) = record_with_drive(discovery, joint, &drive)?;
    let m = &discovery.modules[k];
    link.send(&Message::Nmt(NmtCommand { cs: NmtCs::EnterPreOperational, node: Some(m.address) }))?;
    link.bus_mut().wait_us(5_000);
    let back = crate::coordinator::records::write_record(link, m, &rec, options)?;
    Ok((k, back))
}
