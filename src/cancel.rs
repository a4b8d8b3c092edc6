//! A cancel token: set it from anywhere (a signal handler, another thread) and a long run stops
//! at its next chunk, removing its unfinished output. Runs check it on the threads that do the
//! work, every chunk and at least every 50 ms while one waits on its input; a binding whose
//! signals are seen on one thread only (Python's main thread) watches them there and cancels.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Shared among clones: cancelling one cancels them all.
#[derive(Clone, Default, Debug)]
pub struct Cancel {
    flag: Arc<AtomicBool>,
}

impl Cancel {
    /// A token not cancelled.
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// Asks every run holding this token (or a clone) to stop. Safe in a signal handler.
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::Relaxed);
    }

    /// Whether [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }

    /// `Err(Interrupted)` once cancelled.
    pub fn check(&self) -> crate::Result<()> {
        if self.is_cancelled() {
            Err(crate::Error::Interrupted)
        } else {
            Ok(())
        }
    }
}
