//! The one error type of the end-to-end helpers: each names the process, file or deadline.

use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum E2eError {
    #[error(
        "the `marcha` binary is not at {tried}: build it first (`cargo build -p marcha`, as \
         tests/run.sh does) or point MARCHA_BIN at it"
    )]
    NoBinary { tried: String },
    #[error("cannot start `{program}`: {source}")]
    Spawn {
        program: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{what}: not within {} ms; output of `{program}` so far:\n{output}", after.as_millis())]
    Timeout {
        what: String,
        program: String,
        after: Duration,
        output: String,
    },
    #[error("`{program}` exited ({status}) before {what}; its output:\n{output}")]
    Exited {
        program: String,
        status: String,
        what: String,
        output: String,
    },
    #[error("{}:{line}: {message}", path.display())]
    Log {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: {op}: {source}", path.display())]
    Io {
        path: PathBuf,
        op: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "the vcan tests need the CAN interface {iface:?} ({message}). Create it with `ip link \
         add dev {iface} type vcan && ip link set up {iface}` (a kernel with CAN), or run the \
         tests through sim/vcan/run-tests.sh, which boots a QEMU guest where the host has no \
         CAN. These tests never skip."
    )]
    NoInterface { iface: String, message: String },
    #[error("the bus on {iface}: {message}")]
    Bus { iface: String, message: String },
    #[error("the arm: {message}")]
    Arm { message: String },
}
