//! A cancel token: set it from anywhere (a signal handler, another thread) and a long run stops
//! at its next chunk, removing its unfinished output. A token may also carry a poll, asked at
//! each check whether to stop (Python's pending KeyboardInterrupt).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Whether a run should stop, asked at each [`Cancel::check`]: true stops it.
pub type Poll = Arc<dyn Fn() -> bool + Send + Sync>;

/// Shared among clones: cancelling one cancels them all.
#[derive(Clone, Default)]
pub struct Cancel {
    flag: Arc<AtomicBool>,
    poll: Option<Poll>,
}

impl std::fmt::Debug for Cancel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cancel")
            .field("cancelled", &self.is_cancelled())
            .field("poll", &self.poll.is_some())
            .finish()
    }
}

impl Cancel {
    /// A token not cancelled.
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// A token that also asks `poll` at each check whether to stop (a binding's signal
    /// check: Python's `PyErr_CheckSignals`). The poll is called from the threads that run
    /// the work, every chunk and at least every 50 ms while a run waits on its input.
    pub fn with_poll(poll: Poll) -> Cancel {
        Cancel {
            flag: Arc::default(),
            poll: Some(poll),
        }
    }

    /// Asks every run holding this token (or a clone) to stop. Safe in a signal handler.
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::Relaxed);
    }

    /// Whether [`Cancel::cancel`] was called (or the poll said to stop).
    pub fn is_cancelled(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }

    /// `Err(Interrupted)` once cancelled, or once the poll says to stop.
    pub fn check(&self) -> crate::Result<()> {
        if !self.is_cancelled() && self.poll.as_ref().is_some_and(|p| p()) {
            self.cancel();
        }
        if self.is_cancelled() {
            Err(crate::Error::Interrupted)
        } else {
            Ok(())
        }
    }
}
