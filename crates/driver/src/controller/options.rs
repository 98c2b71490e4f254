//! What the control loop runs with beyond the arm's config: [`ControllerOptions`], the checks
//! [`Controller::new`](super::Controller::new) makes of them, and the teach parameters a
//! config gives.

use std::time::Duration;

use arm_model::ArmConfig;
use canopen::id::NodeId;

use super::joints_from;
use crate::{DriverError, TeachParams};

/// Tuning of the control loop that is not in the arm's config. The defaults suit EPOS-class
/// drives at 250 Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerOptions {
    /// The master's own node id, for its heartbeat (0x700 + id) and the drives' 0x1016; in
    /// 1..=127 and no drive's id, else [`DriverError::MasterNode`].
    pub master_node: u8,
    /// How long the SDO client waits for each response during configuration. Positive, as
    /// are the four time-outs below ([`ControllerOptions::check`]).
    pub sdo_timeout: Duration,
    /// How long bring-up waits for every boot-up after NMT reset communication.
    pub boot_timeout: Duration,
    /// How long bring-up waits for every drive's first TPDOs after NMT start.
    pub first_data_timeout: Duration,
    /// How long `Enable` waits for every drive to reach Operation Enabled.
    pub enable_timeout: Duration,
    /// How long `FaultReset` waits for every drive to reach Switch On Disabled.
    pub reset_timeout: Duration,
    /// Consecutive cycles without a fresh TPDO1 and TPDO2 from a drive that stop the arm;
    /// at least 1.
    pub stale_cycles: u32,
    /// The drives' own following-error time out (0x6066, a u16 of milliseconds): whole
    /// milliseconds in 1..=65535.
    pub following_error_timeout: Duration,
    /// Speed (rad/s) over which the Coulomb friction compensation of teach mode reaches its
    /// full value, as `tanh(qd / smoothing)`: it keeps the compensation from chattering around
    /// rest, where the measured speed is mostly encoder noise. Positive and finite.
    pub friction_smoothing: f64,
    /// The tool-speed limit of teach mode (`[safety] tool_speed_max`): the resisting force
    /// per m/s of tool speed above the limit, N s/m. Finite and non-negative (0: no
    /// resistance, the stops alone).
    pub tool_speed_damping: f64,
    /// A tool speed this many times the limit quick-stops at once; finite and above 1.
    pub tool_speed_stop_ratio: f64,
    /// A tool speed above the limit for this long quick-stops; positive.
    pub tool_speed_stop_after: Duration,
}

impl Default for ControllerOptions {
    fn default() -> Self {
        ControllerOptions {
            master_node: 0x7F,
            sdo_timeout: Duration::from_millis(200),
            boot_timeout: Duration::from_secs(2),
            first_data_timeout: Duration::from_millis(500),
            enable_timeout: Duration::from_millis(500),
            reset_timeout: Duration::from_millis(500),
            stale_cycles: 5,
            following_error_timeout: Duration::from_millis(20),
            friction_smoothing: 0.05,
            tool_speed_damping: 150.0,
            tool_speed_stop_ratio: 1.6,
            tool_speed_stop_after: Duration::from_millis(500),
        }
    }
}

/// Control cycles a drive gets for each wait on its state machine or its first process
/// data, whatever the time-outs say. A drive answers a controlword two SYNCs later at the
/// earliest (applied at the next SYNC, its statusword sampled at the one after), and enabling
/// takes three transitions: six cycles with no slack. The time-outs in [`ControllerOptions`]
/// suit 250 Hz, where 500 ms is 125 cycles; at 25 Hz (a slow master or a slow drive, such as
/// one on python-canopen) they would be 12.5 cycles, and a correct drive a little late would
/// fail the bring-up.
pub const MIN_WAIT_CYCLES: u32 = 40;

impl ControllerOptions {
    /// These options with the first-data, enable and fault-reset time-outs raised to at least
    /// `MIN_WAIT_CYCLES` (40) control cycles of `period`.
    pub fn at_least_cycles(&self, period: Duration) -> ControllerOptions {
        let floor = period.saturating_mul(MIN_WAIT_CYCLES);
        ControllerOptions {
            first_data_timeout: self.first_data_timeout.max(floor),
            enable_timeout: self.enable_timeout.max(floor),
            reset_timeout: self.reset_timeout.max(floor),
            ..self.clone()
        }
    }

    /// Checks every field against the range its documentation gives, naming the first one
    /// out of range ([`DriverError::Option`], or [`DriverError::MasterNode`] for a
    /// `master_node` outside 1..=127). [`Controller::new`](super::Controller::new) calls it:
    /// a zero `friction_smoothing` would make teach mode's friction term NaN, which the torque
    /// clamp turns into 0 N m on every joint, dropping the gravity compensation of a floating
    /// arm.
    pub fn check(&self) -> Result<(), DriverError> {
        let bad = |option: &'static str, problem: String| DriverError::Option { option, problem };
        if NodeId::new(self.master_node).is_none() {
            return Err(DriverError::MasterNode {
                node: self.master_node,
                problem: "is not a node id in 1..=127",
            });
        }
        for (option, timeout) in [
            ("sdo_timeout", self.sdo_timeout),
            ("boot_timeout", self.boot_timeout),
            ("first_data_timeout", self.first_data_timeout),
            ("enable_timeout", self.enable_timeout),
            ("reset_timeout", self.reset_timeout),
            ("tool_speed_stop_after", self.tool_speed_stop_after),
        ] {
            if timeout.is_zero() {
                return Err(bad(option, "must be positive, got 0 s".to_owned()));
            }
        }
        if self.stale_cycles == 0 {
            return Err(bad(
                "stale_cycles",
                "must be at least 1 cycle, got 0".to_owned(),
            ));
        }
        let fe = self.following_error_timeout;
        if !fe.subsec_nanos().is_multiple_of(1_000_000)
            || !(1..=u128::from(u16::MAX)).contains(&fe.as_millis())
        {
            return Err(bad(
                "following_error_timeout",
                format!("must be whole milliseconds in 1..=65535 (0x6066 is a u16), got {fe:?}"),
            ));
        }
        let s = self.friction_smoothing;
        if !(s.is_finite() && s > 0.0) {
            return Err(bad(
                "friction_smoothing",
                format!("must be a positive, finite speed in rad/s, got {s}"),
            ));
        }
        let c = self.tool_speed_damping;
        if !(c.is_finite() && c >= 0.0) {
            return Err(bad(
                "tool_speed_damping",
                format!("must be a finite, non-negative damping in N s/m, got {c}"),
            ));
        }
        let r = self.tool_speed_stop_ratio;
        if !(r.is_finite() && r > 1.0) {
            return Err(bad(
                "tool_speed_stop_ratio",
                format!("must be a finite ratio above 1, got {r}"),
            ));
        }
        Ok(())
    }
}

/// Teach parameters from the arm's config (`[teach]`), for callers that have no others.
pub fn teach_params(config: &ArmConfig) -> TeachParams {
    TeachParams {
        damping: joints_from(|i| config.teach.damping.get(i).copied().unwrap_or(0.0)),
        friction_compensation: config.teach.friction_compensation,
        enabling_timeout: config.teach.enable_timeout,
    }
}
