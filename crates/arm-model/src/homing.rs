//! How a joint's drive knows where the joint is: its encoder (`encoder = "incremental" |
//! "absolute"` in a `[[joints]]` table) and, for an incremental one, the CiA 402 homing that
//! references it (the `[joints.homing]` table: method 0x6098, speeds 0x6099, acceleration
//! 0x609A, home offset 0x607C, and how long the driver waits for it).
//!
//! An absolute encoder reports the joint's position from power-up. An incremental one counts
//! from wherever the joint was at power-up until the drive has homed: until then its position
//! means nothing and the arm must not be enabled. A joint table without `encoder` is taken as
//! incremental, the kind that needs referencing, so that a description that does not say is
//! never trusted with an unreferenced position.
//!
//! Quantities are SI (rad, rad/s, rad/s², s); the CANopen backend converts them with
//! [`crate::JointScale`] when it writes the objects at bring-up.

use std::time::Duration;

use serde::Deserialize;

/// The encoder a joint's drive reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoder {
    /// Counts from the power-up position: the joint is unreferenced until it has homed. The
    /// default when `encoder` is absent.
    #[default]
    Incremental,
    /// Reports the joint's position from power-up: referenced once the drive is up.
    Absolute,
}

impl Encoder {
    /// Whether the joint needs homing before its position can be trusted.
    pub fn needs_homing(self) -> bool {
        self == Encoder::Incremental
    }
}

/// CiA 402 homing methods (0x6098) a description may name: 1..=35 and 37 (CiA 402-2; 36 is
/// reserved). Manufacturer methods (negative) are not accepted: their meaning is the drive's.
pub fn is_cia402_method(method: i8) -> bool {
    (1..=35).contains(&method) || method == 37
}

/// Methods 33 and 34: to the next index pulse in the negative / positive direction.
pub const INDEX_NEGATIVE: i8 = 33;
/// Method 34: to the next index pulse in the positive direction.
pub const INDEX_POSITIVE: i8 = 34;
/// Method 35 (the older number of 37): the current position is the home position.
pub const CURRENT_POSITION_35: i8 = 35;
/// Method 37: the current position is the home position.
pub const CURRENT_POSITION: i8 = 37;

/// A joint's homing settings (`[joints.homing]`), written to its drive at bring-up.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HomingConfig {
    /// 0x6098 homing method (CiA 402: 1..=35, 37), e.g. 34 (the next index pulse in the
    /// positive direction) or 37 (the current position is home).
    pub method: i8,
    /// 0x6099:01 speed during the search for a switch, rad/s (at most `velocity_max`).
    pub search_speed: f64,
    /// 0x6099:02 speed during the search for zero (the index pulse), rad/s (at most
    /// `velocity_max`).
    pub zero_speed: f64,
    /// 0x609A homing acceleration, rad/s².
    pub acceleration: f64,
    /// 0x607C home offset, rad: the joint's position at the home position the method finds
    /// (this bus contract's convention: after homing, 0x6064 at the home position equals
    /// 0x607C). Within the joint's limits; 0 when absent.
    #[serde(default)]
    pub offset: f64,
    /// How long the driver waits for the drive to report homing attained, s.
    #[serde(deserialize_with = "crate::config::seconds")]
    pub timeout: Duration,
}

/// What is wrong with a joint's encoder or homing settings: the field (under `homing.` where
/// it is in that table) and the end of a sentence about it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HomingProblem {
    pub(crate) field: &'static str,
    pub(crate) message: String,
}

/// Checks a joint's homing settings against its encoder and limits.
pub(crate) fn check(
    encoder: Encoder,
    homing: Option<&HomingConfig>,
    velocity_max: f64,
    limits: (f64, f64),
) -> Result<(), HomingProblem> {
    let problem = |field: &'static str, message: String| HomingProblem { field, message };
    let Some(h) = homing else {
        return if encoder.needs_homing() {
            Err(problem(
                "homing",
                "missing: an incremental encoder (the default when `encoder` is absent) needs \
                 its [joints.homing] table, or say encoder = \"absolute\""
                    .to_owned(),
            ))
        } else {
            Ok(())
        };
    };
    if !is_cia402_method(h.method) {
        return Err(problem(
            "method",
            format!(
                "{} is not a CiA 402 homing method (1..=35 or 37; 34: index pulse positive, \
                 37: current position)",
                h.method
            ),
        ));
    }
    for (field, v) in [
        ("search_speed", h.search_speed),
        ("zero_speed", h.zero_speed),
    ] {
        if !(v.is_finite() && v > 0.0 && v <= velocity_max) {
            return Err(problem(
                field,
                format!(
                    "{v}: must be a positive speed in rad/s, at most velocity_max ({velocity_max})"
                ),
            ));
        }
    }
    if !(h.acceleration.is_finite() && h.acceleration > 0.0) {
        return Err(problem(
            "acceleration",
            format!(
                "{}: must be a positive acceleration in rad/s²",
                h.acceleration
            ),
        ));
    }
    let (lo, hi) = limits;
    if !(h.offset.is_finite() && (lo..=hi).contains(&h.offset)) {
        return Err(problem(
            "offset",
            format!(
                "{} rad: the home position must lie within the joint's limits [{lo}, {hi}]",
                h.offset
            ),
        ));
    }
    if h.timeout.is_zero() {
        return Err(problem("timeout", "must be positive".to_owned()));
    }
    Ok(())
}
