//! Homing mode (0x6060 = 6) of a simulated drive, and the position reference of its encoder.
//!
//! The encoder model: an incremental encoder counts from where the joint was at power-up
//! (and after an NMT reset node), so 0x6064 reads 0 there and the drive's software limits are
//! off (they mean nothing yet); an absolute encoder reports the joint's true position from
//! power-up. The plant keeps the true angle; only what the drive reports (and every position
//! it is commanded in) is shifted by its `origin`.
//!
//! The reference mark: one index pulse per joint revolution, on the output side, at the
//! joint angle [`crate::config::JointSim::index_angle`] (+ k 2 pi).
//!
//! Methods (0x6098), started by a rising edge of controlword bit 4 in Operation Enabled:
//! - 33 / 34: the joint moves at 0x6099:02 (the speed for zero search; there is no switch to
//!   search) in the negative / positive direction, ramping with 0x609A, until the true angle
//!   crosses a mark; there the position becomes 0x607C (home offset), and the joint
//!   decelerates to a stop (the home position lies behind it by v² / 2a). No mark within one
//!   revolution and a bit: homing error.
//! - 35 and 37: the current position is the home position: it becomes 0x607C at once.
//! - Any other method: homing error at the start.
//!
//! The statusword in mode 6 (CiA 402): bit 10 target reached, 12 homing attained, 13 homing
//! error; 10 alone: not started or interrupted; none: in progress; 12 + 10: attained.

use std::f64::consts::TAU;

/// Where homing stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Status {
    /// Not started (or interrupted: bit 4 cleared, another mode, the power stage off).
    Idle,
    /// Moving to the mark.
    Searching(Search),
    /// Homing attained; the joint holds where it stopped.
    Attained,
    /// Homing failed (unsupported method, no mark within reach).
    Error,
}

/// A search in progress, positions in the drive's frame (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Search {
    /// +1 or -1.
    pub(super) dir: f64,
    /// rad/s
    pub(super) speed: f64,
    /// rad/s²
    pub(super) accel: f64,
    /// The profile's position and velocity.
    pub(super) p: f64,
    pub(super) v: f64,
    /// True angle where the search started and where the joint was last substep, rad.
    pub(super) start_true: f64,
    pub(super) prev_true: f64,
    /// The mark was found: decelerating to a stop.
    pub(super) latched: bool,
}

impl Search {
    /// Advances the profile by `dt` s: toward `dir * speed`, or toward rest once latched.
    pub(super) fn advance(&mut self, dt: f64) {
        let target = if self.latched {
            0.0
        } else {
            self.dir * self.speed
        };
        let dv = (target - self.v).clamp(-self.accel * dt, self.accel * dt);
        let v0 = self.v;
        self.v += dv;
        self.p += 0.5 * (v0 + self.v) * dt;
    }

    /// The mark (true angle) crossed between `prev_true` and `now_true`, if one was, in the
    /// search direction; `index` is the mark's angle within a revolution.
    pub(super) fn crossed(&self, now_true: f64, index: f64) -> Option<f64> {
        let turn = |q: f64| ((q - index) / TAU).floor();
        let (a, b) = (turn(self.prev_true), turn(now_true));
        if self.dir > 0.0 && b > a {
            Some(index + b * TAU)
        } else if self.dir < 0.0 && b < a {
            Some(index + a * TAU)
        } else {
            None
        }
    }

    /// Whether the search has gone more than a revolution without a mark.
    pub(super) fn exhausted(&self, now_true: f64) -> bool {
        !self.latched && (now_true - self.start_true).abs() > TAU + 0.1
    }
}
