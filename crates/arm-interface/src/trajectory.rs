//! A timed joint trajectory: what `Arm::track` streams, one setpoint per control cycle.

use std::time::Duration;

use arm_model::Joints;

use crate::JointIndex;

/// One setpoint: joint positions (rad) and the velocities (rad/s) the timing planned there,
/// which the backend may feed forward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// Joint positions, rad: the position target of that cycle. Finite.
    pub position: Joints,
    /// Joint velocities, rad/s: velocity feed-forward (0x60FF), clamped to each joint's
    /// `velocity_max` by the backend. Finite.
    pub velocity: Joints,
}

/// Why a list of setpoints cannot be streamed; each names the point and joint at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// No points: there would be no first setpoint to check against the current pose.
    #[error("a trajectory needs at least one point")]
    Empty,
    /// A zero period: the points would all fall at one instant.
    #[error("the setpoint period must be positive, got {period:?}")]
    ZeroPeriod {
        /// The period given (always zero; kept for the message).
        period: Duration,
    },
    /// `period * (points - 1)`, the time the trajectory spans, does not fit a [`Duration`]
    /// (or the count a `u32`): a period no control cycle has, from a unit mix-up upstream.
    #[error("{points} points {period:?} apart span more time than a Duration holds")]
    TooLong {
        /// The period given.
        period: Duration,
        /// The number of points given.
        points: usize,
    },
    /// `joint` counts from 0 like every [`crate::JointIndex`]; the message says `q1`..`q6`.
    #[error("point {index}, joint q{}: {what} is not finite", joint + 1)]
    NotFinite {
        /// 0-based index of the first point with a NaN or infinite value.
        index: usize,
        /// 0-based joint of that value.
        joint: JointIndex,
        /// `"position"` or `"velocity"` (positions are checked first).
        what: &'static str,
    },
}

/// Joint setpoints equally spaced in time by `period`, which must match the control cycle of
/// the arm that tracks it (the backend refuses a mismatch rather than resampling silently).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    period: Duration,
    /// `period * (points.len() - 1)`, checked to fit when built.
    duration: Duration,
    points: Vec<TrajectoryPoint>,
}

impl Trajectory {
    /// Checks what the control loop could not recover from mid-stream: a zero period, no
    /// points, a non-finite value (NaN would reach the drive as increment 0, infinity as the
    /// end of the encoder range), and a span `period * (len - 1)` that overflows.
    pub fn new(period: Duration, points: Vec<TrajectoryPoint>) -> Result<Self, TrajectoryError> {
        if period.is_zero() {
            return Err(TrajectoryError::ZeroPeriod { period });
        }
        if points.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        for (index, p) in points.iter().enumerate() {
            for (what, v) in [("position", &p.position), ("velocity", &p.velocity)] {
                if let Some(joint) = v.iter().position(|x| !x.is_finite()) {
                    return Err(TrajectoryError::NotFinite { index, joint, what });
                }
            }
        }
        let duration = u32::try_from(points.len() - 1)
            .ok()
            .and_then(|steps| period.checked_mul(steps))
            .ok_or(TrajectoryError::TooLong {
                period,
                points: points.len(),
            })?;
        Ok(Trajectory {
            period,
            duration,
            points,
        })
    }

    /// Time between consecutive setpoints; positive.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// The setpoints in the order they are streamed, one per period; never empty.
    pub fn points(&self) -> &[TrajectoryPoint] {
        &self.points
    }

    /// Number of setpoints, at least 1.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false ([`Trajectory::new`] refuses an empty list); here for the `len`
    /// convention.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Time from the first setpoint to the last: `period * (len - 1)`, zero for one point.
    pub fn duration(&self) -> Duration {
        self.duration
    }

    /// The first point (a trajectory is never empty).
    pub fn first(&self) -> &TrajectoryPoint {
        &self.points[0]
    }

    /// The last point: where the arm is left holding when tracking ends.
    pub fn last(&self) -> &TrajectoryPoint {
        &self.points[self.points.len() - 1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(q: f64) -> TrajectoryPoint {
        TrajectoryPoint {
            position: Joints::from_element(q),
            velocity: Joints::zeros(),
        }
    }

    #[test]
    fn rejects_what_cannot_be_streamed() {
        let ms = Duration::from_millis(4);
        assert_eq!(Trajectory::new(ms, vec![]), Err(TrajectoryError::Empty));
        assert_eq!(
            Trajectory::new(Duration::ZERO, vec![point(0.0)]),
            Err(TrajectoryError::ZeroPeriod {
                period: Duration::ZERO
            })
        );
        let mut bad = point(0.0);
        bad.velocity[2] = f64::NAN;
        assert_eq!(
            Trajectory::new(ms, vec![point(0.0), bad]),
            Err(TrajectoryError::NotFinite {
                index: 1,
                joint: 2,
                what: "velocity"
            })
        );
        assert_eq!(
            Trajectory::new(ms, vec![point(0.0), bad])
                .unwrap_err()
                .to_string(),
            "point 1, joint q3: velocity is not finite"
        );
    }

    #[test]
    fn a_span_that_overflows_is_an_error_not_a_panic() {
        let huge = Duration::MAX / 2;
        let e = Trajectory::new(huge, vec![point(0.0); 4]).unwrap_err();
        assert_eq!(
            e,
            TrajectoryError::TooLong {
                period: huge,
                points: 4
            }
        );
        // One point spans nothing, whatever the period; two span one period.
        assert_eq!(
            Trajectory::new(Duration::MAX, vec![point(0.0)])
                .unwrap()
                .duration(),
            Duration::ZERO
        );
        assert_eq!(
            Trajectory::new(huge, vec![point(0.0), point(0.0)])
                .unwrap()
                .duration(),
            huge
        );
    }

    #[test]
    fn duration_spans_first_to_last() {
        let t = Trajectory::new(
            Duration::from_millis(4),
            (0..251).map(|i| point(i as f64)).collect(),
        )
        .unwrap();
        assert_eq!(t.duration(), Duration::from_secs(1));
        assert_eq!(t.last().position[0], 250.0);
    }
}
