//! Stopping cleanly when a scheduler asks: Slurm sends SIGTERM at a job's time limit and on
//! preemption (then waits `KillWait`, 30 s by default, before SIGKILL), and SIGUSR1 when a job
//! asks for a warning with `--signal=USR1@SECONDS`. `train` and `bench` install [`install`]'s
//! handlers; the training loop checks [`requested`] after every update, writes a checkpoint and
//! stops with [`Preempted`], which the command turns into exit code [`EXIT_CODE`]. Rerunning the
//! same command resumes from that checkpoint and ends with an uninterrupted run's weights, bit
//! for bit (every batch is drawn from a seed of its step): a requeued job loses no more than the
//! update in flight. Only the logging interval the signal cut is logged as the mean over its
//! resumed part.

use std::sync::atomic::{AtomicI32, Ordering};

/// The exit code of a run stopped by a signal after writing its checkpoint: `EX_TEMPFAIL`
/// ("try again later"), distinct from a crash (1) or a kill (137), so a job script can requeue.
pub const EXIT_CODE: u8 = 75;

/// The signal received (0: none). A handler may only do async-signal-safe work: one store.
static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    RECEIVED.store(signal, Ordering::SeqCst);
}

/// Catches SIGTERM and SIGUSR1 from now on: they set [`requested`] instead of ending the
/// process.
pub fn install() {
    for signal in [libc::SIGTERM, libc::SIGUSR1] {
        // SAFETY: `on_signal` only stores to an atomic, which is async-signal-safe; the
        // sigaction struct is zeroed and then filled in before use.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// The signal that asked this process to stop, if one did.
pub fn requested() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        signal => Some(signal),
    }
}

/// The name of a signal this module catches.
pub fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGTERM => "SIGTERM",
        libc::SIGUSR1 => "SIGUSR1",
        _ => "a signal",
    }
}

/// A command that stopped on a signal, its work kept: a training run after writing its
/// checkpoint, a bench between cells.
#[derive(Debug)]
pub struct Preempted {
    pub signal: i32,
    /// Updates done and checkpointed, for a training run.
    pub step: Option<u64>,
}

impl std::fmt::Display for Preempted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let signal = signal_name(self.signal);
        match self.step {
            Some(step) => write!(f, "stopped by {signal} after {step} updates, checkpoint written: rerun the same command to resume"),
            None => write!(f, "stopped by {signal}, finished cells kept: rerun the same command to resume"),
        }
    }
}

/// Whether `error` (or an error it wraps) is a [`Preempted`].
pub fn is_preempted(error: &anyhow::Error) -> bool {
    error.chain().any(|e| e.is::<Preempted>())
}

impl std::error::Error for Preempted {}
