//! SIGINT and SIGTERM stop a run in two steps, so that it stops at a clean
//! point and still writes what it has:
//!
//! 1. the first sets the stop flag ([`stop_flag`]): loops finish the action
//!    in progress (on a device: at most the hold plus the reply timeout),
//!    set 0 V, and save what they have;
//! 2. the second sets the abort flag ([`abort_flag`]) as well: a device
//!    session cuts short what is in progress (a hold), sends `Stop` (0 V)
//!    and ends at once;
//! 3. a third exits the process at once with status 130 (the device's
//!    watchdog then sets 0 V if the host left a voltage on).
//!
//! The signals are counted by one thread, set up on first use.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

struct Flags {
    stop: Arc<AtomicBool>,
    abort: Arc<AtomicBool>,
}

fn flags() -> &'static Flags {
    static FLAGS: OnceLock<Flags> = OnceLock::new();
    FLAGS.get_or_init(|| {
        let flags = Flags {
            stop: Arc::new(AtomicBool::new(false)),
            abort: Arc::new(AtomicBool::new(false)),
        };
        let (stop, abort) = (flags.stop.clone(), flags.abort.clone());
        let signals = signal_hook::iterator::Signals::new([
            signal_hook::consts::SIGINT,
            signal_hook::consts::SIGTERM,
        ]);
        // Registration only fails for signals that cannot be caught; these can.
        if let Ok(mut signals) = signals {
            std::thread::spawn(move || {
                for (count, _) in signals.forever().enumerate() {
                    match count {
                        0 => stop.store(true, Ordering::SeqCst),
                        1 => abort.store(true, Ordering::SeqCst),
                        _ => std::process::exit(130),
                    }
                }
            });
        }
        flags
    })
}

/// A flag set by the first SIGINT or SIGTERM.
pub fn stop_flag() -> Arc<AtomicBool> {
    flags().stop.clone()
}

/// A flag set by the second SIGINT or SIGTERM.
pub fn abort_flag() -> Arc<AtomicBool> {
    flags().abort.clone()
}
