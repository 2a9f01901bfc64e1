//! SIGINT and SIGTERM during a run: the first asks the run to stop (the blocks in flight
//! finish and their scenarios are kept); a second ends the process at once.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize};

use anyhow::{Context, Result};
use signal_hook::consts::{SIGINT, SIGTERM};

/// A flag that becomes the number of the first SIGINT or SIGTERM received.
pub fn watch() -> Result<Arc<AtomicUsize>> {
    let stop = Arc::new(AtomicUsize::new(0));
    let once = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // Registered first, so that it sees the flag as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, once.clone())
            .and_then(|_| signal_hook::flag::register(signal, once.clone()))
            .and_then(|_| signal_hook::flag::register_usize(signal, stop.clone(), signal as usize))
            .context("cannot watch for SIGINT and SIGTERM")?;
    }
    Ok(stop)
}
