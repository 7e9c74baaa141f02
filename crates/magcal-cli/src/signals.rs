//! What a signal that would end the process does: remove every output's temporary file first
//! and exit with 128 + the signal's number (130 for SIGINT), or, for a command that finishes what
//! it has ([`stop_on_first_signal`]), ask it to stop the first time SIGINT or SIGTERM comes.
//!
//! On Unix every signal whose default is to terminate is caught (SIGHUP, SIGQUIT, SIGALRM,
//! SIGUSR1, SIGUSR2, SIGXCPU, SIGVTALRM and SIGPROF beside SIGINT and SIGTERM), except SIGXFSZ:
//! that one is absorbed, so that a write past `ulimit -f` fails with "File too large" and the
//! output's error path removes its temporary file and says which file. Elsewhere Ctrl-C and
//! termination are.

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

/// What a caught signal does: nothing more than note it (the first stop request of a graceful
/// command), or remove the temporaries and exit with `code`.
fn on_signal(stop_request: bool, code: i32) {
    if stop_request && GRACEFUL.load(Ordering::SeqCst) && !INTERRUPTED.swap(true, Ordering::SeqCst) {
        return;
    }
    magcal_io::output::remove_temporaries();
    let _ = writeln!(std::io::stderr(), "magcal-cli: interrupted: no output written");
    std::process::exit(code);
}

/// Installs the handling the module documentation describes.
#[cfg(unix)]
pub fn remove_temporaries_on_signal() {
    use signal_hook::consts::signal::*;
    let _ = signal_hook::flag::register(SIGXFSZ, std::sync::Arc::new(AtomicBool::new(false)));
    let ending = [SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGALRM, SIGUSR1, SIGUSR2, SIGXCPU, SIGVTALRM, SIGPROF];
    let Ok(mut signals) = signal_hook::iterator::Signals::new(ending) else { return };
    std::thread::spawn(move || {
        for signal in signals.forever() {
            on_signal(signal == SIGINT || signal == SIGTERM, 128 + signal);
        }
    });
}

/// Installs the handling the module documentation describes.
#[cfg(not(unix))]
pub fn remove_temporaries_on_signal() {
    let _ = ctrlc::set_handler(|| on_signal(true, 130));
}
