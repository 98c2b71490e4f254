//! The one place where SI quantities meet the drives' units: encoder increments for positions
//! (0x6064 / 0x607A / 0x607D / 0x6065), increments per second for velocities (0x606C / 0x60FF,
//! the limits 0x607F / 0x6080), increments per second² for the quick-stop ramp (0x6085)
//! and per mille of the rated torque for torques (0x6071 / 0x6077 / 0x60B2 / 0x6072).
//!
//! The scale factors are the arm config's (`increments_per_rad` at the joint, after the gear,
//! and `rated_torque` at the joint = 1000 per mille). Only the two ends of the bus call these:
//! the CANopen backend (`driver`) and the simulated drives (`sim`). Conversions to the drive
//! round to the nearest unit and saturate at the field's range, so an absurd SI value can
//! never wrap around into a plausible one.

use crate::JointConfig;

/// How one joint's drive counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointScale {
    increments_per_rad: f64,
    /// N m at the joint that the drive calls 1000 per mille.
    rated_torque: f64,
}

/// A scale factor that is zero, negative or not finite.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{field} = {value}: a scale factor must be positive and finite")]
pub struct BadScale {
    /// The joint config key: `increments_per_rad` or `rated_torque`.
    pub field: &'static str,
    /// The value given.
    pub value: f64,
}

fn round_i32(x: f64) -> i32 {
    // `as` saturates at the range and maps NaN to 0, which is what a setpoint field wants.
    x.round() as i32
}

fn round_i16(x: f64) -> i16 {
    x.round() as i16
}

impl JointScale {
    /// The scale from `increments_per_rad` (encoder increments per radian at the joint, after
    /// the gear) and `rated_torque` (N m at the joint the drive calls 1000 per mille); both
    /// must be positive and finite.
    pub fn new(increments_per_rad: f64, rated_torque: f64) -> Result<JointScale, BadScale> {
        for (field, value) in [
            ("increments_per_rad", increments_per_rad),
            ("rated_torque", rated_torque),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(BadScale { field, value });
            }
        }
        Ok(JointScale {
            increments_per_rad,
            rated_torque,
        })
    }

    /// The scale of a configured joint (`ArmConfig::load` already checked both factors).
    pub fn of(joint: &JointConfig) -> Result<JointScale, BadScale> {
        JointScale::new(joint.increments_per_rad, joint.rated_torque)
    }

    /// rad -> increments (0x607A, 0x607D).
    pub fn position_to_drive(&self, q: f64) -> i32 {
        round_i32(q * self.increments_per_rad)
    }

    /// increments (0x6064) -> rad.
    pub fn position_from_drive(&self, increments: i32) -> f64 {
        f64::from(increments) / self.increments_per_rad
    }

    /// A non-negative distance in rad -> increments (0x6065 following error window).
    pub fn distance_to_drive(&self, d: f64) -> u32 {
        (d * self.increments_per_rad).round() as u32
    }

    /// A non-negative speed in rad/s -> increments/s (0x607F max profile velocity, 0x6080
    /// max motor speed).
    pub fn speed_limit_to_drive(&self, qd: f64) -> u32 {
        (qd * self.increments_per_rad).round() as u32
    }

    /// A non-negative acceleration in rad/s² -> increments/s² (0x6085 quick stop
    /// deceleration).
    pub fn acceleration_to_drive(&self, qdd: f64) -> u32 {
        (qdd * self.increments_per_rad).round() as u32
    }

    /// A non-negative quantity in increments (a window, a deceleration in increments/s²) ->
    /// the same in rad.
    pub fn distance_from_drive(&self, increments: u32) -> f64 {
        f64::from(increments) / self.increments_per_rad
    }

    /// rad/s -> increments/s (0x60FF).
    pub fn velocity_to_drive(&self, qd: f64) -> i32 {
        round_i32(qd * self.increments_per_rad)
    }

    /// increments/s (0x606C) -> rad/s.
    pub fn velocity_from_drive(&self, increments_per_s: i32) -> f64 {
        f64::from(increments_per_s) / self.increments_per_rad
    }

    /// N m -> per mille of the rated torque (0x6071, 0x60B2).
    pub fn torque_to_drive(&self, tau: f64) -> i16 {
        round_i16(tau / self.rated_torque * 1000.0)
    }

    /// A non-negative torque in N m -> per mille (0x6072 max torque).
    pub fn torque_limit_to_drive(&self, tau: f64) -> u16 {
        (tau / self.rated_torque * 1000.0).round() as u16
    }

    /// A torque limit in per mille (0x6072) -> N m.
    pub fn torque_limit_from_drive(&self, per_mille: u16) -> f64 {
        f64::from(per_mille) * self.rated_torque / 1000.0
    }

    /// per mille (0x6077) -> N m.
    pub fn torque_from_drive(&self, per_mille: i16) -> f64 {
        f64::from(per_mille) * self.rated_torque / 1000.0
    }

    /// Encoder increments per radian at the joint.
    pub fn increments_per_rad(&self) -> f64 {
        self.increments_per_rad
    }

    /// N m at the joint that the drive calls 1000 per mille.
    pub fn rated_torque(&self) -> f64 {
        self.rated_torque
    }

    /// One increment, rad: the resolution of every position the drive reports.
    pub fn position_resolution(&self) -> f64 {
        1.0 / self.increments_per_rad
    }

    /// One per mille, N m.
    pub fn torque_resolution(&self) -> f64 {
        self.rated_torque / 1000.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Manfred's drives: 16384 increments per motor turn, 100:1, so 1 638 400 per joint turn.
    fn manfred() -> JointScale {
        JointScale::new(1_638_400.0 / std::f64::consts::TAU, 100.0).unwrap()
    }

    #[test]
    fn positions_round_trip_within_one_increment() {
        let s = manfred();
        assert_eq!(s.position_to_drive(std::f64::consts::TAU), 1_638_400);
        assert_eq!(s.position_to_drive(-std::f64::consts::PI), -819_200);
        for q in [-3.0, -1.234_567, 0.0, 1e-7, 2.5] {
            let back = s.position_from_drive(s.position_to_drive(q));
            assert!(
                (back - q).abs() <= 0.5 * s.position_resolution() + 1e-15,
                "{q} -> {back}"
            );
        }
        assert_eq!(s.velocity_to_drive(1.0), 260_759);
        assert!((s.velocity_from_drive(260_759) - 1.0).abs() < 1e-5);
        assert_eq!(s.distance_to_drive(0.05), 13_038);
        assert_eq!(s.speed_limit_to_drive(std::f64::consts::PI), 819_200);
        assert_eq!(s.acceleration_to_drive(10.0), 2_607_595);
        assert_eq!(s.acceleration_to_drive(-1.0), 0);
    }

    #[test]
    fn torques_are_per_mille_of_the_rated_torque() {
        let s = manfred();
        assert_eq!(s.torque_to_drive(100.0), 1000);
        assert_eq!(s.torque_to_drive(-12.34), -123);
        assert_eq!(s.torque_from_drive(-123), -12.3);
        assert_eq!(s.torque_limit_to_drive(150.0), 1500);
        assert_eq!(s.torque_resolution(), 0.1);
    }

    #[test]
    fn absurd_values_saturate_instead_of_wrapping() {
        let s = manfred();
        assert_eq!(s.position_to_drive(1e12), i32::MAX);
        assert_eq!(s.position_to_drive(-1e12), i32::MIN);
        assert_eq!(s.position_to_drive(f64::NAN), 0);
        assert_eq!(s.torque_to_drive(1e9), i16::MAX);
        assert_eq!(s.torque_to_drive(-1e9), i16::MIN);
        assert_eq!(
            JointScale::new(0.0, 1.0),
            Err(BadScale {
                field: "increments_per_rad",
                value: 0.0
            })
        );
        assert!(JointScale::new(1.0, f64::NAN).is_err());
    }
}
