//! The binary's signal handling: SIGINT, SIGTERM and SIGHUP set the stop
//! flag the library's runs watch, and the exit status then says which
//! signal it was. The library itself installs no handler.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, OnceLock};

use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};

/// The stop flag handed to the library; set by the handler.
static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// The signal that set the flag (0: none).
static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only atomic loads and stores: async-signal-safe. The flag exists:
    // it is created before the handler is installed.
    STOP_SIGNAL.store(sig, Ordering::SeqCst);
    if let Some(f) = STOP.get() {
        f.store(true, Ordering::SeqCst);
    }
}

/// Installs the handler (once) and returns the stop flag it sets.
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = STOP
        .get_or_init(|| Arc::new(AtomicBool::new(false)))
        .clone();
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::SA_RESTART,
        SigSet::empty(),
    );
    for sig in [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP] {
        // SAFETY: the handler only touches atomics (async-signal-safe).
        // Failing to install it leaves the default (the process ends).
        let _ = unsafe { sigaction(sig, &action) };
    }
    flag
}

/// The signal (SIGINT 2, SIGTERM 15, SIGHUP 1) that stopped the run.
pub fn stop_signal() -> Option<i32> {
    match STOP_SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The conventional name of a stop signal, e.g. `SIGINT`.
pub fn name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}

/// A closed pipe (`hil … | head`) ends the process quietly, as for any
/// Unix filter, instead of a panic in `println!`.
pub fn restore_sigpipe() {
    // SAFETY: restoring the default disposition at start-up, before any
    // thread exists.
    let _ = unsafe { nix::sys::signal::signal(Signal::SIGPIPE, SigHandler::SigDfl) };
}
