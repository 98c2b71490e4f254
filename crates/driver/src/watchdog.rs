//! Watchdogs over what the drives report: each turns one kind of bad news into the
//! [`StopReason`] that quick-stops the arm. They own no I/O and allocate nothing; the
//! controller feeds them what it received and asks them once per cycle.
//!
//! - [`HeartbeatWatch`]: a drive's heartbeat (0x700 + id) missing for longer than the
//!   configured drive timeout.
//! - [`ProcessDataWatch`]: no fresh process data (TPDO1 and TPDO2) from a drive for N
//!   consecutive cycles (the drive is dead, stopped, or its PDOs were lost).
//! - [`FollowingErrorWatch`]: |demand - actual| above the joint's window in position modes,
//!   or the drive's own following-error bit (statusword bit 13).
//! - [`MotionWatch`]: measured speed above `v_max` in any powered mode, and the measured
//!   position outside the joint range while the arm floats in teach mode (where no position
//!   demand bounds it).

use std::time::Duration;

use arm_model::{Joints, MANFRED_DOF};

use crate::{JointIndex, StopReason};

/// Per-drive heartbeat deadlines.
#[derive(Debug, Clone)]
pub struct HeartbeatWatch {
    timeout: Duration,
    /// Last heartbeat, or the moment monitoring was armed; `None` = not monitored.
    last: [Option<Duration>; MANFRED_DOF],
}

impl HeartbeatWatch {
    /// A watch that reports a drive silent for longer than `timeout` (the config's
    /// `heartbeat.drive_timeout`); disarmed until [`HeartbeatWatch::arm`].
    pub fn new(timeout: Duration) -> Self {
        HeartbeatWatch {
            timeout,
            last: [None; MANFRED_DOF],
        }
    }

    /// Starts monitoring every drive at `now`: silence from now on counts, so a drive that
    /// never beats is reported too.
    pub fn arm(&mut self, now: Duration) {
        self.last = [Some(now); MANFRED_DOF];
    }

    /// Stops monitoring every drive (at the start of a bring-up, when no drive beats yet).
    pub fn disarm(&mut self) {
        self.last = [None; MANFRED_DOF];
    }

    /// A heartbeat from `joint`'s drive at `now`. Ignored while disarmed or for a joint
    /// index past the last drive.
    pub fn beat(&mut self, joint: JointIndex, now: Duration) {
        if let Some(last) = self.last.get_mut(joint)
            && last.is_some()
        {
            *last = Some(now);
        }
    }

    /// The first drive silent for longer than the timeout.
    pub fn check(&self, now: Duration) -> Option<StopReason> {
        self.last.iter().enumerate().find_map(|(joint, last)| {
            let silent_for = now.saturating_sub((*last)?);
            (silent_for > self.timeout).then_some(StopReason::HeartbeatLost { joint, silent_for })
        })
    }
}

/// Counts cycles without fresh process data per drive. The controller reports a drive as
/// received only when both its TPDOs came in the cycle: positions come from TPDO1, the
/// velocities teach mode damps with and the speed watchdog checks from TPDO2.
#[derive(Debug, Clone)]
pub struct ProcessDataWatch {
    limit: u32,
    missing: [u32; MANFRED_DOF],
    fresh: [bool; MANFRED_DOF],
    armed: bool,
}

impl ProcessDataWatch {
    /// Stop after `limit` consecutive cycles without fresh data (at least 1).
    pub fn new(limit: u32) -> Self {
        ProcessDataWatch {
            limit: limit.max(1),
            missing: [0; MANFRED_DOF],
            fresh: [false; MANFRED_DOF],
            armed: false,
        }
    }

    /// Starts counting (from the first SYNC on).
    pub fn arm(&mut self) {
        self.armed = true;
        self.missing = [0; MANFRED_DOF];
        self.fresh = [false; MANFRED_DOF];
    }

    /// Stops reporting, at the start of a bring-up; the next [`ProcessDataWatch::arm`] resets
    /// the counts.
    pub fn disarm(&mut self) {
        self.armed = false;
    }

    /// Marks `joint`'s drive as having sent fresh data this cycle; an index past the last
    /// drive is ignored.
    pub fn received(&mut self, joint: JointIndex) {
        if let Some(f) = self.fresh.get_mut(joint) {
            *f = true;
        }
    }

    /// Whether every drive sent data this cycle.
    pub fn all_fresh(&self) -> bool {
        self.fresh.iter().all(|&f| f)
    }

    /// Closes a cycle: counts the drives that stayed silent and reports the first past the
    /// limit.
    pub fn end_cycle(&mut self) -> Option<StopReason> {
        let mut out = None;
        for joint in 0..MANFRED_DOF {
            if self.fresh[joint] {
                self.missing[joint] = 0;
            } else {
                self.missing[joint] = self.missing[joint].saturating_add(1);
            }
            self.fresh[joint] = false;
            if self.armed && out.is_none() && self.missing[joint] >= self.limit {
                out = Some(StopReason::StaleProcessData {
                    joint,
                    cycles: self.missing[joint],
                });
            }
        }
        out
    }
}

/// How many cycles lie between sending a position demand and the TPDO that measures the
/// joint under it: the demand sent after SYNC k takes effect at SYNC k+1, where the drive
/// samples its position and compares it with that demand; the sample arrives before cycle
/// k+2. So the measurement a cycle drains was judged by the drive against the demand sent
/// two cycles earlier.
pub const DEMAND_TO_MEASUREMENT_CYCLES: usize = 2;

/// Following error in position modes. Per cycle: [`FollowingErrorWatch::check`] the fresh
/// measurement first, then record what the cycle sends with [`FollowingErrorWatch::sent`].
#[derive(Debug, Clone)]
pub struct FollowingErrorWatch {
    window: Joints,
    /// The last position demands sent, newest at `head`; `None` for cycles without one.
    sent: [Option<Joints>; DEMAND_TO_MEASUREMENT_CYCLES],
    head: usize,
}

impl FollowingErrorWatch {
    /// A watch with each joint's following-error window, rad (the config's
    /// `following_error_window`, the same one written to the drives' 0x6065).
    pub fn new(window: Joints) -> Self {
        FollowingErrorWatch {
            window,
            sent: [None; DEMAND_TO_MEASUREMENT_CYCLES],
            head: 0,
        }
    }

    /// Records what this cycle sent: `Some(position)` in position mode, `None` otherwise.
    pub fn sent(&mut self, demand: Option<Joints>) {
        self.head = (self.head + 1) % DEMAND_TO_MEASUREMENT_CYCLES;
        self.sent[self.head] = demand;
    }

    /// Forgets the demands sent, so nothing is checked until position demands have been sent
    /// again for [`DEMAND_TO_MEASUREMENT_CYCLES`] cycles (at the start of a bring-up).
    pub fn clear(&mut self) {
        self.sent = [None; DEMAND_TO_MEASUREMENT_CYCLES];
    }

    /// The demand in force when the measurement drained this cycle was sampled (call before
    /// this cycle's [`FollowingErrorWatch::sent`]).
    pub fn demand_in_force(&self) -> Option<&Joints> {
        let oldest = (self.head + 1) % DEMAND_TO_MEASUREMENT_CYCLES;
        self.sent[oldest].as_ref()
    }

    /// Checks the latest measurement (`measured`, fresh this cycle) and the drives' own
    /// following-error bits.
    pub fn check(
        &self,
        measured: &Joints,
        drive_flags: &[bool; MANFRED_DOF],
    ) -> Option<StopReason> {
        let demand = self.demand_in_force()?;
        (0..MANFRED_DOF).find_map(|joint| {
            let error = measured[joint] - demand[joint];
            (error.abs() > self.window[joint] || drive_flags[joint])
                .then_some(StopReason::FollowingError { joint, error })
        })
    }
}

/// Measured speed and, while floating, the measured position.
#[derive(Debug, Clone)]
pub struct MotionWatch {
    lower: Joints,
    upper: Joints,
    velocity_max: Joints,
}

impl MotionWatch {
    /// A watch with each joint's range `lower..=upper` (rad) and `velocity_max` (rad/s), the
    /// config's limits.
    pub fn new(lower: Joints, upper: Joints, velocity_max: Joints) -> Self {
        MotionWatch {
            lower,
            upper,
            velocity_max,
        }
    }

    /// The first joint (lowest index) whose measured `|velocity|` exceeds `velocity_max`, or,
    /// when `floating`, whose measured `position` is outside its range; the speed of a joint
    /// is checked before its position. Reported as [`StopReason::LimitViolation`] with `what`
    /// `"measured velocity"` or `"measured position"`.
    pub fn check(
        &self,
        position: &Joints,
        velocity: &Joints,
        floating: bool,
    ) -> Option<StopReason> {
        for joint in 0..MANFRED_DOF {
            let v = velocity[joint];
            if v.abs() > self.velocity_max[joint] {
                return Some(StopReason::LimitViolation {
                    joint,
                    what: "measured velocity",
                    value: v,
                    limit: self.velocity_max[joint].copysign(v),
                });
            }
            let q = position[joint];
            if floating && !(self.lower[joint]..=self.upper[joint]).contains(&q) {
                let limit = if q < self.lower[joint] {
                    self.lower[joint]
                } else {
                    self.upper[joint]
                };
                return Some(StopReason::LimitViolation {
                    joint,
                    what: "measured position",
                    value: q,
                    limit,
                });
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn heartbeat_loss_is_reported_after_the_timeout_and_names_the_drive() {
        let mut w = HeartbeatWatch::new(60 * MS);
        assert_eq!(w.check(Duration::from_secs(10)), None, "not armed");
        w.arm(100 * MS);
        for t in (120..=400).step_by(20) {
            for j in 0..MANFRED_DOF {
                if j != 2 || t <= 200 {
                    w.beat(j, t * MS);
                }
            }
            let silent = (t * MS).saturating_sub(200 * MS);
            let expect = (silent > 60 * MS).then_some(StopReason::HeartbeatLost {
                joint: 2,
                silent_for: silent,
            });
            assert_eq!(w.check(t * MS), expect, "at {t} ms");
        }
        // A drive that never beats counts from the arming.
        let mut w = HeartbeatWatch::new(60 * MS);
        w.arm(Duration::ZERO);
        assert_eq!(w.check(60 * MS), None);
        assert!(matches!(
            w.check(61 * MS),
            Some(StopReason::HeartbeatLost { joint: 0, .. })
        ));
    }

    #[test]
    fn stale_process_data_after_n_silent_cycles() {
        let mut w = ProcessDataWatch::new(3);
        w.arm();
        for cycle in 1..=6u32 {
            for j in 0..MANFRED_DOF {
                if j != 4 || cycle < 3 {
                    w.received(j);
                }
            }
            // Joint 5 (index 4) is silent from cycle 3 on: the third silent cycle is cycle 5.
            let got = w.end_cycle();
            if cycle < 5 {
                assert_eq!(got, None, "cycle {cycle}");
            } else {
                assert_eq!(
                    got,
                    Some(StopReason::StaleProcessData {
                        joint: 4,
                        cycles: cycle - 2
                    })
                );
            }
        }
        w.disarm();
        assert_eq!(w.end_cycle(), None);
    }

    #[test]
    fn following_error_compares_with_the_demand_in_force_at_sampling() {
        let window = Joints::from_element(0.05);
        let mut w = FollowingErrorWatch::new(window);
        let flags = [false; MANFRED_DOF];
        // A ramp of 0.04 rad per cycle, measured exactly at the demand sent two cycles
        // before: no error, although the newest demand is 0.08 rad ahead.
        for k in 0..10 {
            let measured = Joints::from_element(0.04 * (k as f64 - 2.0).max(0.0));
            if k >= 2 {
                assert_eq!(w.check(&measured, &flags), None, "cycle {k}");
            }
            w.sent(Some(Joints::from_element(0.04 * k as f64)));
        }
        // Cycle 10 judges against the demand of cycle 8 (0.32 rad): joint 3 lags by 0.06.
        let mut m = Joints::from_element(0.32);
        m[3] -= 0.06;
        match w.check(&m, &flags) {
            Some(StopReason::FollowingError { joint: 3, error }) => {
                assert!((error + 0.06).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
        // The drive's own bit counts even inside the window.
        let mut flags = [false; MANFRED_DOF];
        flags[1] = true;
        assert!(matches!(
            w.check(&Joints::from_element(0.32), &flags),
            Some(StopReason::FollowingError { joint: 1, .. })
        ));
        // No demand in force (teach mode): nothing to judge.
        w.sent(None);
        w.sent(None);
        assert_eq!(w.check(&Joints::from_element(9.0), &flags), None);
    }

    #[test]
    fn motion_watch_checks_speed_always_and_position_while_floating() {
        let w = MotionWatch::new(
            Joints::from_element(-1.0),
            Joints::from_element(1.0),
            Joints::from_element(3.0),
        );
        let mut v = Joints::zeros();
        let q = Joints::from_element(1.2);
        assert_eq!(w.check(&q, &v, false), None);
        assert!(matches!(
            w.check(&q, &v, true),
            Some(StopReason::LimitViolation { joint: 0, what: "measured position", limit, .. }) if limit == 1.0
        ));
        v[5] = -3.1;
        assert!(matches!(
            w.check(&Joints::zeros(), &v, false),
            Some(StopReason::LimitViolation { joint: 5, what: "measured velocity", limit, .. }) if limit == -3.0
        ));
    }
}
