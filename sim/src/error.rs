//! The simulator's one error type: every variant names the file, field, joint or interface
//! at fault.

use std::path::PathBuf;

/// Why the simulator cannot start or go on.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The arm's TOML could not be used.
    #[error(transparent)]
    ArmConfig(#[from] arm_model::ConfigError),
    /// The arm's URDF could not be used.
    #[error(transparent)]
    Urdf(#[from] arm_model::UrdfError),
    /// A simulator setting is out of range.
    #[error("simulator setting {field}: {message}")]
    Config {
        /// Path of the setting, like `joints[2].armature`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The plant's state left the domain of the dynamics (non-finite values).
    #[error("plant at t = {t_s:.6} s: {source}")]
    Dynamics {
        /// Simulated time, s.
        t_s: f64,
        /// From the arm model.
        #[source]
        source: arm_model::DynamicsError,
    },
    /// A payload was refused by the arm model.
    #[error("payload: {0}")]
    Payload(#[source] arm_model::DynamicsError),
    /// The bus failed in a way a drive cannot ride out (bus-off is ridden out).
    #[error("bus: {0}")]
    Bus(#[from] canopen::BusError),
    /// A demonstration file for the hand is not a regular file within its bound, or cannot
    /// be opened (the message names the path).
    #[error(transparent)]
    Input(fileio::InputFileError),
    /// A demonstration file for the hand could not be read.
    #[error("{}:{line}: {message}", path.display())]
    Script {
        /// The demonstration CSV (`<demonstration>` for one built in code).
        path: PathBuf,
        /// 1-based line, the header being line 1 (0 when the file could not be opened or
        /// the whole demonstration is at fault).
        line: u64,
        /// What is wrong with that line (missing column, not a number, time not increasing).
        message: String,
    },
    /// The EDS files could not be written (the output policy's error, naming the file or
    /// folder as given); none of them was replaced then.
    #[error(transparent)]
    WriteEds(#[from] fileio::OutputError),
    /// A joint or node the simulator does not have.
    #[error("no simulated drive is {what}")]
    NoSuchDrive {
        /// The joint index or node id asked for.
        what: String,
    },
    /// The simulator thread could not be started or has stopped.
    #[error("simulator thread: {message}")]
    Thread {
        /// Which: it could not be spawned, has stopped, stopped before answering, panicked,
        /// or was already joined.
        message: String,
    },
}
