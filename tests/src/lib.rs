//! Helpers shared by the end-to-end tests in `tests/tests/` (they run over a real kernel vcan
//! interface, through `tests/vcan/run-tests.sh`): the simulated arm as its own `marcha sim`
//! process, a `candump` capture and its parsing, the driver on SocketCAN, controller error
//! frames written onto the bus, state logging, the statistics the tests print and the
//! scheduler times that say whether a slow run was starved.
//!
//! Everything here waits with a deadline and fails with a message that says what did not
//! happen and what the processes printed; nothing skips when vcan is missing.

#![warn(missing_docs)]

pub mod buslog;
pub mod candump;
pub mod errframe;
pub mod error;
pub mod interop;
pub mod master;
pub mod process;
pub mod sched;
pub mod stats;
pub mod vcan;

pub use error::E2eError;

use std::path::PathBuf;

/// The workspace root (the guest sees the host's files at the same paths).
pub fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map_or(manifest.clone(), PathBuf::from)
}

/// The arm description every test uses.
pub fn arm_config_path() -> PathBuf {
    workspace_root().join("config/arm/manfred.toml")
}
