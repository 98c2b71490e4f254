//! The tool's speed limit in hand guiding: while the arm floats in teach mode, the tool's
//! Cartesian speed (the linear rows of the Jacobian times the measured joint speeds) is held
//! to `[safety] tool_speed_max`, the reduced speed of ISO 10218-1 (250 mm/s) unless the arm
//! description or the command line raises it, as a replay's timing is.
//!
//! The reaction is graded, as a cobot's hand guiding is:
//!
//! - at or below the limit nothing is added: guiding feels as it did;
//! - above it the arm resists: a Cartesian damping force against the tool's motion,
//!   proportional to the excess (`tool_speed_damping` N s/m times speed minus limit), mapped
//!   to the joints through the Jacobian's transpose and added to the teach torque, so the
//!   faster the hand pulls the harder the arm pulls back;
//! - well above it (`tool_speed_stop_ratio` times the limit) at once, or above it for longer
//!   than `tool_speed_stop_after`, every drive quick-stops with [`StopReason::ToolSpeed`]:
//!   an arm that is being thrown or is falling is no longer being guided.
//!
//! Nothing here allocates: the Jacobian is a fixed-size matrix.

use std::time::Duration;

use arm_model::{ArmModel, Joints};
use nalgebra::Vector3;

use crate::StopReason;

/// The tool-speed watch of one teach session. The limit and the reaction's tuning are fixed
/// at construction; `over_since` is the only state.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ToolSpeedGuard {
    /// m/s
    limit: f64,
    /// N s/m of the resisting force per m/s above the limit.
    damping: f64,
    /// The speed, as a multiple of the limit, that stops at once.
    stop_ratio: f64,
    /// How long the speed may stay above the limit.
    stop_after: Duration,
    /// When the speed went above the limit, while it stays there.
    over_since: Option<Duration>,
}

/// What the guard makes of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Guarded {
    /// Joint torques to add to the teach torque (zero at or below the limit), N m.
    Resist(Joints),
    /// Quick-stop every drive.
    Stop(StopReason),
}

impl ToolSpeedGuard {
    pub(super) fn new(
        limit: f64,
        damping: f64,
        stop_ratio: f64,
        stop_after: Duration,
    ) -> ToolSpeedGuard {
        ToolSpeedGuard {
            limit,
            damping,
            stop_ratio,
            stop_after,
            over_since: None,
        }
    }

    /// The limit in force, m/s.
    pub(super) fn limit(&self) -> f64 {
        self.limit
    }

    /// The arm is not floating: the next float starts with a clean record.
    pub(super) fn reset(&mut self) {
        self.over_since = None;
    }

    /// The tool's linear velocity at `q`, `qd`, m/s in the base frame.
    #[cfg(test)]
    pub(super) fn tool_velocity(model: &ArmModel, q: &Joints, qd: &Joints) -> Vector3<f64> {
        let jacobian = model.dynamics().tool_jacobian(q);
        jacobian.fixed_rows::<3>(0) * qd
    }

    /// One floating cycle at `now`, with the measured joints.
    pub(super) fn check(
        &mut self,
        now: Duration,
        model: &ArmModel,
        q: &Joints,
        qd: &Joints,
    ) -> Guarded {
        let jacobian = model.dynamics().tool_jacobian(q);
        let linear = jacobian.fixed_rows::<3>(0);
        let v: Vector3<f64> = linear * qd;
        let speed = v.norm();
        // A NaN speed (a NaN joint speed) is not a reason to resist; the motion watchdog
        // stops on the joint that reports it.
        if speed.is_nan() || speed <= self.limit {
            self.over_since = None;
            return Guarded::Resist(Joints::zeros());
        }
        let since = *self.over_since.get_or_insert(now);
        let over_for = now.saturating_sub(since);
        if speed > self.stop_ratio * self.limit || over_for >= self.stop_after {
            return Guarded::Stop(StopReason::ToolSpeed {
                speed,
                limit: self.limit,
                over_for: over_for.as_secs_f64(),
            });
        }
        let force = v * (-self.damping * (speed - self.limit) / speed);
        Guarded::Resist(linear.transpose() * force)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> ArmModel {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.toml");
        let config = arm_model::ArmConfig::load(file).unwrap();
        ArmModel::from_config(&config).unwrap()
    }

    fn guard() -> ToolSpeedGuard {
        ToolSpeedGuard::new(0.25, 150.0, 1.6, Duration::from_millis(500))
    }

    const Q: [f64; 6] = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0];

    /// Joint speeds that move the tool at `speed` m/s along the elbow's motion.
    fn moving(model: &ArmModel, speed: f64) -> (Joints, Joints) {
        let q = Joints::from_column_slice(&Q);
        let dir = Joints::from_column_slice(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let unit = ToolSpeedGuard::tool_velocity(model, &q, &dir).norm();
        (q, dir * (speed / unit))
    }

    #[test]
    fn below_the_limit_nothing_is_added_above_it_the_arm_resists_in_proportion() {
        let model = model();
        let mut g = guard();
        let t = Duration::from_secs(1);
        for speed in [0.0, 0.1, 0.249] {
            let (q, qd) = moving(&model, speed);
            assert_eq!(
                g.check(t, &model, &q, &qd),
                Guarded::Resist(Joints::zeros())
            );
        }
        let power = |speed: f64, g: &mut ToolSpeedGuard| {
            let (q, qd) = moving(&model, speed);
            match g.check(t, &model, &q, &qd) {
                // The power the resisting torque takes out: -F . v = c (s - limit) s.
                Guarded::Resist(tau) => -tau.dot(&qd),
                other => panic!("{other:?}"),
            }
        };
        let p30 = power(0.30, &mut g);
        let p35 = power(0.35, &mut g);
        assert!((p30 - 150.0 * 0.05 * 0.30).abs() < 1e-9, "{p30}");
        assert!((p35 - 150.0 * 0.10 * 0.35).abs() < 1e-9, "{p35}");
    }

    #[test]
    fn well_above_the_limit_or_above_it_for_long_it_stops_naming_speed_and_limit() {
        let model = model();
        let mut g = guard();
        let (q, fast) = moving(&model, 0.41);
        match g.check(Duration::ZERO, &model, &q, &fast) {
            Guarded::Stop(StopReason::ToolSpeed {
                speed,
                limit,
                over_for,
            }) => {
                assert!((speed - 0.41).abs() < 1e-9);
                assert_eq!((limit, over_for), (0.25, 0.0));
            }
            other => panic!("{other:?}"),
        }
        // Just above, sustained: resisted for 0.5 s, then stopped.
        let mut g = guard();
        let (q, over) = moving(&model, 0.30);
        let ms = Duration::from_millis;
        assert!(matches!(
            g.check(ms(0), &model, &q, &over),
            Guarded::Resist(_)
        ));
        assert!(matches!(
            g.check(ms(496), &model, &q, &over),
            Guarded::Resist(_)
        ));
        let stop = g.check(ms(500), &model, &q, &over);
        assert!(
            matches!(stop, Guarded::Stop(StopReason::ToolSpeed { over_for, .. }) if over_for == 0.5),
            "{stop:?}"
        );
        assert_eq!(
            match stop {
                Guarded::Stop(r) => r.to_string(),
                _ => String::new(),
            },
            "tool speed 300 mm/s in hand guiding, beyond the limit 250 mm/s for 0.50 s"
        );
        // Dropping below the limit forgets the excess.
        let mut g = guard();
        let (_, slow) = moving(&model, 0.2);
        g.check(ms(0), &model, &q, &over);
        g.check(ms(400), &model, &q, &slow);
        assert!(matches!(
            g.check(ms(800), &model, &q, &over),
            Guarded::Resist(_)
        ));
    }
}
