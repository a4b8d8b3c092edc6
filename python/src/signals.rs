//! Ctrl-C while pantilt works with the GIL released: the library's cancel token polls
//! Python's signal handlers (the GIL taken for a moment, at most every 20 ms), and the
//! `KeyboardInterrupt` they raise ends the run within that, its partial output removed.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use pantilt::Cancel;
use pyo3::{PyErr, Python};

use crate::errors::py_err;

/// How often the poll takes the GIL to run the signal handlers, milliseconds.
const EVERY_MS: u64 = 20;

/// A cancel token for one call, and the exception a signal handler raised, if any.
pub(crate) struct Interruptible {
    pub(crate) cancel: Cancel,
    raised: Arc<Mutex<Option<PyErr>>>,
}

impl Interruptible {
    pub(crate) fn new() -> Interruptible {
        let raised: Arc<Mutex<Option<PyErr>>> = Arc::default();
        let slot = raised.clone();
        let start = Instant::now();
        let last = AtomicU64::new(0);
        let poll = move || {
            let now = start.elapsed().as_millis() as u64;
            if now.saturating_sub(last.load(Ordering::Relaxed)) < EVERY_MS {
                return false;
            }
            last.store(now, Ordering::Relaxed);
            // Signal handlers run on the main thread only; elsewhere this returns Ok.
            match Python::attach(|py| py.check_signals()) {
                Ok(()) => false,
                Err(e) => {
                    *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                    true
                }
            }
        };
        Interruptible {
            cancel: Cancel::with_poll(Arc::new(poll)),
            raised,
        }
    }

    /// A library error as Python's: the exception the signal handler raised, for a run it
    /// stopped.
    pub(crate) fn err(&self, e: pantilt::Error) -> PyErr {
        if matches!(e, pantilt::Error::Interrupted) {
            if let Some(raised) = self.raised.lock().unwrap_or_else(|e| e.into_inner()).take() {
                return raised;
            }
        }
        py_err(e)
    }
}
