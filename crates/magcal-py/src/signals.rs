//! Long calls that Ctrl-C interrupts: the work runs on a thread of its own while the calling
//! thread waits without the GIL and checks Python's signals every 50 ms, so `KeyboardInterrupt`
//! (or any signal handler's exception) is raised within that time, not when the work ends.

use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::Duration;

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

/// How often a waiting call checks Python's signals.
const CHECK_EVERY: Duration = Duration::from_millis(50);

/// The result of `work`, run on its own thread; an exception when a signal handler raises one
/// first. The work interrupted is not waited for: its thread finishes it, and its result is
/// dropped (the core has no point at which to stop a fit; it owns everything it uses).
pub(crate) fn interruptible<T: Send + 'static>(
    py: Python<'_>,
    work: impl FnOnce() -> T + Send + 'static,
) -> PyResult<T> {
    let (done, mut result) = channel();
    std::thread::Builder::new()
        .name("magcal-work".into())
        .spawn(move || {
            let _ = done.send(work());
        })
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start the calibration's thread: {e}")))?;
    loop {
        // The receiver goes with the wait and comes back (it is not shared between threads).
        let got;
        (got, result) = py.detach(move || (result.recv_timeout(CHECK_EVERY), result));
        match got {
            Ok(value) => return Ok(value),
            Err(RecvTimeoutError::Timeout) => py.check_signals()?,
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "the calibration's thread ended without a result (a bug: please report it)",
                ));
            }
        }
    }
}
