//! SIGINT and SIGTERM set a flag that long runs poll, so that they stop at a
//! clean point and still write what they have.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag set by SIGINT or SIGTERM (registered once per call).
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registration only fails for signals that cannot be caught; these can.
        let _ = signal_hook::flag::register(signal, Arc::clone(&flag));
    }
    flag
}
