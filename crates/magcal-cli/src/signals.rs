//! What SIGINT and SIGTERM do: remove every output's temporary file and exit with 130, or, for
//! a command that finishes what it has ([`stop_on_first_signal`]), ask it to stop the first time.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by [`stop_on_first_signal`]: the first SIGINT or SIGTERM asks to stop instead of exiting.
static GRACEFUL: AtomicBool = AtomicBool::new(false);
/// Set when a signal has asked to stop (see [`interrupted`]).
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Makes the first SIGINT or SIGTERM only ask to stop ([`interrupted`] turns true), for a
/// command that then finishes what it has; a second one exits as usual.
pub fn stop_on_first_signal() {
    GRACEFUL.store(true, Ordering::SeqCst);
}

/// True once a signal has asked to stop (after [`stop_on_first_signal`]).
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Removes every uncommitted temporary file and exits with 130 on SIGINT or SIGTERM (the first
/// one only asks to stop after [`stop_on_first_signal`]).
pub fn remove_temporaries_on_signal() {
    let _ = ctrlc::set_handler(|| {
        if GRACEFUL.load(Ordering::SeqCst) && !INTERRUPTED.swap(true, Ordering::SeqCst) {
            return;
        }
        magcal_io::output::remove_temporaries();
        let _ = writeln!(std::io::stderr(), "magcal-cli: interrupted: no output written");
        std::process::exit(130);
    });
}
