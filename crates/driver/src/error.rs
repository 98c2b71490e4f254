//! Errors of building the CANopen backend from an arm's config.

/// Why a [`crate::Controller`] or a [`crate::CanopenArm`] could not be built from an arm's
/// config. Each names the joint (`q1`..`q6`) and the config field at fault.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The config does not list exactly the six joints the backend is built for
    /// ([`arm_model::MANFRED_DOF`]).
    #[error("{file}: the CANopen backend drives {expected} joints, the config lists {found}")]
    JointCount {
        /// The arm config file ([`arm_model::ArmConfig::source`]).
        file: String,
        /// [`arm_model::MANFRED_DOF`].
        expected: usize,
        /// Entries in `joints`.
        found: usize,
    },
    /// One joint's table cannot be driven: a node id outside 1..=127, a scale factor
    /// (`increments_per_rad`, `rated_torque`) that is not positive and finite, or a limit the
    /// setpoint guards cannot take ([`crate::limits::BoundError`]).
    #[error("{file}: joints[{index}] (q{q}): {field}: {problem}", index = joint, q = joint + 1)]
    Joint {
        /// The arm config file.
        file: String,
        /// 0-based index into `joints` (the message also says `q1`..`q6`).
        joint: usize,
        /// The key in that joint's table: `node_id`, `increments_per_rad`, `rated_torque`,
        /// `position_min`, `position_max`, `velocity_max` or `torque_max`.
        field: &'static str,
        /// What is wrong, with the value.
        problem: String,
    },
    /// A setting outside the joint tables that gives no usable control loop; today only a
    /// `bus.cycle_rate` whose period rounds to zero.
    #[error("{file}: {field}: {problem}")]
    Config {
        /// The arm config file.
        file: String,
        /// Dotted key, e.g. `bus.cycle_rate`.
        field: &'static str,
        /// What is wrong, with the value.
        problem: String,
    },
    /// [`crate::ControllerOptions::master_node`] is not a CANopen node id (1..=127) or is
    /// also a drive's id; the master's heartbeat would be ambiguous.
    #[error("master node id {node}: {problem}")]
    MasterNode {
        /// The master node id given in the options.
        node: u8,
        /// Which rule it breaks.
        problem: &'static str,
    },
    /// A [`crate::ControllerOptions`] field the control loop cannot run with (see each
    /// field's documentation for its range).
    #[error("controller option {option}: {problem}")]
    Option {
        /// The field at fault, e.g. `friction_smoothing`.
        option: &'static str,
        /// What is wrong, with the value.
        problem: String,
    },
    /// The OS refused to spawn [`crate::CanopenArm`]'s control thread.
    #[error("cannot start the control thread: {0}")]
    Thread(#[source] std::io::Error),
}
