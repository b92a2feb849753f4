//! `--rt`: the calling thread asks for real-time scheduling (SCHED_FIFO, through
//! `thread-priority`) and the process locks its memory (`mlockall`, through `nix`), so that the
//! control loop of [`crate::coordinator::run`] is neither preempted by ordinary processes nor
//! stalled by page faults. Linux only; a refusal (no CAP_SYS_NICE / `rtprio` limit, no
//! CAP_IPC_LOCK / `memlock` limit) is an error that says so — a run that asked for real time
//! never silently runs without it.

use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, NormalThreadSchedulePolicy, RealtimeThreadSchedulePolicy,
    ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// SCHED_FIFO priority asked for: high, below the kernel's threaded interrupt handlers (50 by
/// default; the CAN interrupt must still preempt the loop) — hence 49.
pub const RT_PRIORITY: u8 = 49;

/// Why real-time scheduling could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error("--rt: SCHED_FIFO priority {RT_PRIORITY} refused ({0}); it needs CAP_SYS_NICE or an `rtprio` limit ≥ {RT_PRIORITY} (e.g. /etc/security/limits.conf), or run without --rt")]
    Scheduler(String),
    #[error("--rt: locking memory refused ({0}); it needs CAP_IPC_LOCK or a `memlock` limit of unlimited, or run without --rt")]
    Memory(nix::Error),
}

/// Puts the calling thread under SCHED_FIFO at [`RT_PRIORITY`] and locks all current and future
/// pages of the process.
pub fn enter() -> Result<(), RtError> {
    let value = ThreadPriorityValue::try_from(RT_PRIORITY).map_err(|e| RtError::Scheduler(e.to_string()))?;
    let priority = ThreadPriority::Crossplatform(value);
    let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    set_thread_priority_and_policy(thread_native_id(), priority, fifo)
        .map_err(|e| RtError::Scheduler(e.to_string()))?;
    use nix::sys::mman::{mlockall, MlockAllFlags};
    if let Err(e) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        leave();
        return Err(RtError::Memory(e));
    }
    Ok(())
}

/// Back to SCHED_OTHER and unlocked memory (after the run); failures are ignored (nothing to
/// undo then).
pub fn leave() {
    let normal = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other);
    let _ = set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(0u8.try_into().unwrap_or_default()),
        normal,
    );
    let _ = nix::sys::mman::munlockall();
}
