//! Playing a trajectory back at a speed override: the setpoint of each cycle is the
//! trajectory at a fractional index that advances by the playback rate (1 = as timed), and
//! the rate ramps to the override asked for ([`crate::ArmCommand::SetOverride`]; 0 pauses on
//! the path). Changing the rate suddenly would be a jump in every joint's velocity, so the
//! ramp is bounded: its own share of a joint's acceleration, `rate_dot * v`, stays within
//! half the joint's `acceleration_max` at the trajectory's peak speed of that joint.

use arm_model::{Joints, MANFRED_DOF};

use super::push::{MomentumObserver, Sustained};
use crate::Trajectory;

/// The fastest the rate changes, per second (a pause from full speed in 0.25 s at most).
const MAX_SLEW: f64 = 4.0;
/// The slowest it is allowed to change, per second (a pause within 20 s whatever the speed).
const MIN_SLEW: f64 = 0.05;

/// A trajectory being played back.
#[derive(Debug)]
pub(super) struct Playback {
    pub(super) trajectory: Trajectory,
    /// Setpoints played so far (fractional): the one sent next is at this index.
    time: f64,
    /// The rate in force, and the one it ramps to.
    rate: f64,
    target: f64,
    /// The largest rate change per cycle.
    slew: f64,
    /// The external torque estimate a push is told by.
    pub(super) observer: MomentumObserver,
    /// The estimate over the last `[push] time`.
    pub(super) sustained: Sustained,
}

/// One cycle's setpoint.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    /// The setpoint's index (the point at or before the fractional one).
    pub(super) index: usize,
    pub(super) position: Joints,
    pub(super) velocity: Joints,
    /// The last point has been sent.
    pub(super) done: bool,
}

impl Playback {
    /// A playback of `trajectory` at rate 1, its ramps bounded by each joint's
    /// `acceleration_max` (rad/s²).
    pub(super) fn new(trajectory: Trajectory, acceleration_max: &Joints) -> Playback {
        let period = trajectory.period();
        let dt = period.as_secs_f64();
        let mut peak = Joints::zeros();
        for p in trajectory.points() {
            peak = peak.zip_map(&p.velocity, |a, v| a.max(v.abs()));
        }
        let per_second = (0..MANFRED_DOF)
            .filter(|&j| peak[j] > 0.0)
            .map(|j| 0.5 * acceleration_max[j] / peak[j])
            .fold(MAX_SLEW, f64::min)
            .max(MIN_SLEW);
        Playback {
            trajectory,
            time: 0.0,
            rate: 1.0,
            target: 1.0,
            slew: per_second * dt,
            observer: MomentumObserver::new(period),
            sustained: Sustained::default(),
        }
    }

    /// The override to ramp to, in `0..=1` (checked by admission).
    pub(super) fn set_override(&mut self, rate: f64) {
        self.target = rate.clamp(0.0, 1.0);
    }

    /// The rate in force.
    pub(super) fn rate(&self) -> f64 {
        self.rate
    }

    /// The setpoint of this cycle; moves on by the rate, ramped towards the override.
    pub(super) fn advance(&mut self) -> Option<Sample> {
        let points = self.trajectory.points();
        let last = points.len().checked_sub(1)?;
        let i = (self.time.floor().max(0.0) as usize).min(last);
        let frac = (self.time - i as f64).clamp(0.0, 1.0);
        let a = points[i];
        let b = points[(i + 1).min(last)];
        let position = a.position + (b.position - a.position) * frac;
        let velocity = (a.velocity + (b.velocity - a.velocity) * frac) * self.rate;
        let done = i == last;
        self.rate += (self.target - self.rate).clamp(-self.slew, self.slew);
        self.time = (self.time + self.rate).min(last as f64);
        Some(Sample {
            index: i,
            position,
            velocity,
            done,
        })
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::TrajectoryPoint;

    fn ramp(n: usize, speed: f64) -> Trajectory {
        let points = (0..n)
            .map(|i| TrajectoryPoint {
                position: Joints::from_element(i as f64 * speed * 0.004),
                velocity: Joints::from_element(speed),
            })
            .collect();
        Trajectory::new(Duration::from_millis(4), points).unwrap()
    }

    #[test]
    fn at_rate_one_every_point_is_sent_once_in_order() {
        let mut p = Playback::new(ramp(5, 0.1), &Joints::from_element(1.0));
        let indices: Vec<(usize, bool)> = (0..5)
            .map(|_| {
                let s = p.advance().unwrap();
                (s.index, s.done)
            })
            .collect();
        assert_eq!(
            indices,
            vec![(0, false), (1, false), (2, false), (3, false), (4, true)]
        );
    }

    #[test]
    fn a_pause_ramps_the_rate_to_zero_within_the_acceleration_bound_and_resumes() {
        // 1 rad/s peak, 2 rad/s² limit: the rate changes by at most 1 per second.
        let mut p = Playback::new(ramp(2000, 1.0), &Joints::from_element(2.0));
        p.advance();
        p.set_override(0.0);
        let mut last_v = p.advance().unwrap().velocity[0];
        let mut cycles = 1;
        while p.rate() > 0.0 {
            let v = p.advance().unwrap().velocity[0];
            assert!(
                ((v - last_v) / 0.004).abs() <= 1.0 + 1e-9,
                "{v} after {last_v}"
            );
            last_v = v;
            cycles += 1;
            assert!(cycles < 1000);
        }
        assert!(
            (cycles as f64 * 0.004 - 1.0).abs() < 0.01,
            "{cycles} cycles to stop"
        );
        let held = p.advance().unwrap();
        assert_eq!(p.advance().unwrap().position, held.position, "paused");
        p.set_override(0.5);
        let s = (0..300).map(|_| p.advance().unwrap()).last().unwrap();
        assert!((p.rate() - 0.5).abs() < 1e-12);
        assert!((s.velocity[0] - 0.5).abs() < 1e-12);
    }
}
