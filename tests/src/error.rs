//! The one error type of the end-to-end helpers: each names the process, file or deadline.

use std::path::PathBuf;
use std::time::Duration;

/// Why an end-to-end helper gave up. Every variant carries what a person needs to act
/// without rerunning: the command line, the deadline, the child's output, the log line.
#[derive(Debug, thiserror::Error)]
pub enum E2eError {
    /// [`marcha_binary`](crate::process::marcha_binary) found no `marcha` executable.
    #[error(
        "the `marcha` binary is not at {tried}: build it first (`cargo build -p marcha`, as \
         tests/run.sh does) or point MARCHA_BIN at it"
    )]
    NoBinary {
        /// Where it looked and why there (`MARCHA_BIN`, or next to the test binary).
        tried: String,
    },
    /// The peer tools' venv is missing.
    #[error(
        "no python-canopen venv at {tried}: make it with tests/interop/venv.sh (tests/run.sh \
         does) or point MARCHA_INTEROP_PYTHON at a python that has canopen and python-can"
    )]
    NoPython {
        /// The path looked at.
        tried: String,
    },
    /// A child process (`marcha sim`, `candump`, `kill`) could not be started.
    #[error("cannot start `{program}`: {source}")]
    Spawn {
        /// The command line.
        program: String,
        /// What the OS said (usually: not installed).
        #[source]
        source: std::io::Error,
    },
    /// A child did not print the awaited line or did not exit before the deadline (a child
    /// that did not exit has been killed).
    #[error("{what}: not within {} ms; output of `{program}` so far:\n{output}", after.as_millis())]
    Timeout {
        /// What was awaited: a line with a given text, the child's exit, candump's marker.
        what: String,
        /// The child's command line.
        program: String,
        /// The deadline that passed, measured from the start of the wait.
        after: Duration,
        /// Everything the child printed, stderr lines prefixed `stderr: `.
        output: String,
    },
    /// A child exited (or `kill` failed) before doing what was awaited.
    #[error("`{program}` exited ({status}) before {what}; its output:\n{output}")]
    Exited {
        /// The child's command line.
        program: String,
        /// Its exit status as the OS prints it.
        status: String,
        /// What it should have done first.
        what: String,
        /// Everything it printed, stderr lines prefixed `stderr: `.
        output: String,
    },
    /// A line of a `candump -L` log that [`parse_candump`](crate::buslog::parse_candump)
    /// refuses.
    #[error("{}:{line}: {message}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// 1-based line in it.
        line: usize,
        /// What is wrong, ending with the line itself in backquotes.
        message: String,
    },
    /// A file or process operation failed.
    #[error("{}: {op}: {source}", path.display())]
    Io {
        /// The file, or the child's command line for an operation on a child.
        path: PathBuf,
        /// The operation, as the message's verb: `find the test binary`, `SIGKILL`, ...
        op: &'static str,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The vcan interface does not exist: the message says how to create it.
    #[error(
        "the vcan tests need the CAN interface {iface:?} ({message}). Create it with `ip link \
         add dev {iface} type vcan && ip link set up {iface}` (a kernel with CAN), or run the \
         tests through tests/vcan/run-tests.sh, which boots a QEMU guest where the host has no \
         CAN. These tests never skip."
    )]
    NoInterface {
        /// The interface (`MARCHA_VCAN_IFACE`, default `vcan0`).
        iface: String,
        /// The bus error that showed it missing.
        message: String,
    },
    /// Any other failure to open or use the interface.
    #[error("the bus on {iface}: {message}")]
    Bus {
        /// The interface.
        iface: String,
        /// The bus error, with what the helper was doing when there is more than one step.
        message: String,
    },
    /// The driver failed to start, or an awaited arm state did not come; the message ends
    /// with the drives' states and the driver's last refusal when there is one.
    #[error("the arm: {message}")]
    Arm {
        /// The driver's or config loader's error as text.
        message: String,
    },
}
