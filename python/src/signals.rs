//! Ctrl-C while pantilt works with the GIL released. Python runs signal handlers on its main
//! thread only, and the library checks its cancel token on whatever threads do the work (rayon's
//! workers, mostly), so the work runs on a thread of its own while the calling thread waits,
//! running the signal handlers every 20 ms. The `KeyboardInterrupt` one raises cancels the
//! token; the run ends at its next check, its partial output removed, and the exception is
//! what the call raises.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use pantilt::Cancel;
use pyo3::{PyErr, PyResult, Python};

use crate::errors::py_err;

/// How often the waiting thread takes the GIL to run the signal handlers.
const EVERY: Duration = Duration::from_millis(20);

/// A cancel token for one call, and the exception a signal handler raised, if any.
#[derive(Default)]
pub(crate) struct Interruptible {
    pub(crate) cancel: Cancel,
    raised: Mutex<Option<PyErr>>,
}

impl Interruptible {
    pub(crate) fn new() -> Interruptible {
        Interruptible::default()
    }

    /// Runs `work` with the GIL released, on a scoped thread, while this thread runs the
    /// signal handlers until it returns. A panic in `work` carries on here.
    pub(crate) fn detach<T: Send>(&self, py: Python<'_>, work: impl FnOnce() -> T + Send) -> T {
        py.detach(|| {
            let done = AtomicBool::new(false);
            let waiting = std::thread::current();
            std::thread::scope(|s| {
                let worker = s.spawn(|| {
                    // Says the work is over (returned or panicked) and wakes the waiting
                    // thread at once, not at its next poll. Not the thread's own end, which
                    // comes after: waiting for that, a quick call took a poll's 20 ms.
                    struct Over<'a>(&'a AtomicBool, std::thread::Thread);
                    impl Drop for Over<'_> {
                        fn drop(&mut self) {
                            self.0.store(true, Ordering::Release);
                            self.1.unpark();
                        }
                    }
                    let _over = Over(&done, waiting);
                    work()
                });
                while !done.load(Ordering::Acquire) {
                    std::thread::park_timeout(EVERY);
                    if done.load(Ordering::Acquire) || self.cancel.is_cancelled() {
                        continue;
                    }
                    // On a thread other than Python's main one this does nothing: a call made
                    // from a Python thread is interrupted only by cancelling it from the main one.
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        *self.raised.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                        self.cancel.cancel();
                    }
                }
                worker
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            })
        })
    }

    /// The call's result as Python's. A signal handler that raised wins over whatever the
    /// work gave: the work may have ended without looking at the token again (its result
    /// complete), and returning it would lose the `KeyboardInterrupt`.
    pub(crate) fn finish<T>(&self, result: pantilt::Result<T>) -> PyResult<T> {
        if let Some(raised) = self.raised.lock().unwrap_or_else(|e| e.into_inner()).take() {
            return Err(raised);
        }
        result.map_err(py_err)
    }
}
