//! Limits on what the control loop may send, as types that wrap one another: each guard checks
//! one kind of limit and passes the demand on to the guard it wraps, so the chain in force is
//! visible in one type ([`Limits`]) rather than buried in the loop.
//!
//! Policy per kind, and why:
//! - position targets outside the joint range are **rejected** ([`PositionLimit`]): a target
//!   out of range is a planning error, and clamping it would silently bend the path;
//! - position targets that move further than `v_max * dt` from the previous one are
//!   **rejected** ([`StepLimit`]): a jump means the stream is broken, and following it would
//!   slam the joint at full torque;
//! - velocity feed-forward (0x60FF) is **clamped** to `v_max` ([`VelocityClamp`]): it is a
//!   hint to the drive's loop, and the position steps already bound the real speed;
//! - torque (target torque in teach mode, torque offset in position modes) is **clamped** to
//!   the joint's `torque_max` ([`TorqueClamp`]): a gravity torque near the limit is legitimate
//!   and the drive saturates at 0x6072 anyway; the clamp keeps what the host records honest.
//!
//! A rejection stops the arm (the controller quick-stops every joint); a clamp does not.

use std::time::Duration;

use arm_model::{Joints, MANFRED_DOF};

use crate::JointIndex;

/// How the drives are asked to move in one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DemandMode {
    /// Cyclic synchronous position (hold, track).
    Position,
    /// Cyclic synchronous torque (teach).
    Torque,
}

/// One cycle's setpoints for every joint, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Demand {
    /// Which CiA 402 cyclic mode the drives run this cycle, and so which of the fields below
    /// is the command and which only feed-forward.
    pub mode: DemandMode,
    /// rad. In position mode the target; in torque mode the measured pose, which is what the
    /// drive holds if it falls back to position mode.
    pub position: Joints,
    /// rad/s, feed-forward (0x60FF).
    pub velocity: Joints,
    /// N m. The target torque in torque mode, the torque offset (0x60B2) in position mode.
    pub torque: Joints,
}

/// Why a rejecting guard refused a demand: the lowest-index joint at fault and the bound it
/// crossed. The controller turns it into [`crate::StopReason::LimitViolation`] and quick-stops.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("q{}: {what} {value:.6} beyond its limit {limit:.6}", joint + 1)]
pub struct Violation {
    /// 0-based joint (the message says `q1`..`q6`).
    pub joint: JointIndex,
    /// `"position"` ([`PositionLimit`]) or `"position step per cycle"` ([`StepLimit`]).
    pub what: &'static str,
    /// For `position` the target, rad (NaN for a NaN target); for a step its size
    /// `|target - previous|`, rad.
    pub value: f64,
    /// For `position` the bound crossed (the upper one for NaN), rad; for a step
    /// `v_max * dt`, rad, without the rounding slack the check allows.
    pub limit: f64,
}

/// Why a guard cannot be built: a bound that would make its check meaningless or panic
/// (`f64::clamp` panics on a negative or NaN bound). Named by the arm config's key, so the
/// controller can report the field of the joint table at fault.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("q{}: {bound} {value} {problem}", joint + 1)]
pub struct BoundError {
    /// 0-based joint (the message says `q1`..`q6`).
    pub joint: JointIndex,
    /// The bound, by its arm-config key: `position_min`, `position_max`, `velocity_max` or
    /// `torque_max`.
    pub bound: &'static str,
    /// The value given.
    pub value: f64,
    /// Which rule it breaks, the end of a sentence after the value.
    pub problem: &'static str,
}

/// Every joint's `bound` is non-negative and not NaN (infinite is allowed: no limit).
fn non_negative(values: &Joints, bound: &'static str) -> Result<(), BoundError> {
    match values.iter().position(|v| v.is_nan() || *v < 0.0) {
        Some(joint) => Err(BoundError {
            joint,
            bound,
            value: values[joint],
            problem: "is not a non-negative number",
        }),
        None => Ok(()),
    }
}

/// A stage of the setpoint chain.
pub trait SetpointGuard {
    /// Checks `demand` given the `measured` joint positions, adjusts it where this guard
    /// clamps, and passes it to the guard it wraps. `Err` means refused: nothing may be sent.
    fn check(&mut self, demand: Demand, measured: &Joints) -> Result<Demand, Violation>;

    /// The stream starts over (after a stop or a mode change): forget any history.
    fn restart(&mut self);
}

/// The end of every chain: accepts everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unguarded;

impl SetpointGuard for Unguarded {
    fn check(&mut self, demand: Demand, _measured: &Joints) -> Result<Demand, Violation> {
        Ok(demand)
    }
    fn restart(&mut self) {}
}

/// Rejects position targets outside `[lower, upper]`.
#[derive(Debug, Clone)]
pub struct PositionLimit<G> {
    inner: G,
    lower: Joints,
    upper: Joints,
}

impl<G: SetpointGuard> PositionLimit<G> {
    /// Wraps `inner` with the joint range `lower..=upper`, rad (the config's `position_min`
    /// and `position_max`). Only position-mode targets are judged. Fails on a NaN bound or
    /// a `lower` above `upper`: no target could pass, or NaN would let every target pass.
    pub fn new(inner: G, lower: Joints, upper: Joints) -> Result<Self, BoundError> {
        for joint in 0..MANFRED_DOF {
            let (lo, hi) = (lower[joint], upper[joint]);
            let fault = if lo.is_nan() {
                Some(("position_min", lo, "is not a number"))
            } else if hi.is_nan() {
                Some(("position_max", hi, "is not a number"))
            } else if lo > hi {
                Some(("position_min", lo, "is above position_max"))
            } else {
                None
            };
            if let Some((bound, value, problem)) = fault {
                return Err(BoundError {
                    joint,
                    bound,
                    value,
                    problem,
                });
            }
        }
        Ok(PositionLimit {
            inner,
            lower,
            upper,
        })
    }
    /// The guard this one passes accepted demands to.
    pub fn inner(&self) -> &G {
        &self.inner
    }
}

impl<G: SetpointGuard> SetpointGuard for PositionLimit<G> {
    fn check(&mut self, demand: Demand, measured: &Joints) -> Result<Demand, Violation> {
        if demand.mode == DemandMode::Position {
            for j in 0..MANFRED_DOF {
                let q = demand.position[j];
                let limit = if q < self.lower[j] {
                    self.lower[j]
                } else if q > self.upper[j] || q.is_nan() {
                    self.upper[j]
                } else {
                    continue;
                };
                return Err(Violation {
                    joint: j,
                    what: "position",
                    value: q,
                    limit,
                });
            }
        }
        self.inner.check(demand, measured)
    }
    fn restart(&mut self) {
        self.inner.restart();
    }
}

/// Rejects a position target further than `v_max * dt` from the previous target (or, for the
/// first target of a stream, from the measured position).
#[derive(Debug, Clone)]
pub struct StepLimit<G> {
    inner: G,
    max_step: Joints,
    previous: Option<Joints>,
}

/// Slack on the step bound for rounding: one part in a million of it, so that a trajectory
/// timed exactly at `v_max` passes.
const STEP_SLACK: f64 = 1e-6;

impl<G: SetpointGuard> StepLimit<G> {
    /// Wraps `inner`; the largest step is `velocity_max` (rad/s) times `dt`, the control cycle.
    /// Fails on a negative or NaN `velocity_max` (a NaN bound would pass every step).
    pub fn new(inner: G, velocity_max: Joints, dt: Duration) -> Result<Self, BoundError> {
        non_negative(&velocity_max, "velocity_max")?;
        Ok(StepLimit {
            inner,
            max_step: velocity_max * dt.as_secs_f64(),
            previous: None,
        })
    }
    /// The guard this one passes accepted demands to.
    pub fn inner(&self) -> &G {
        &self.inner
    }
    /// The largest step per cycle, rad.
    pub fn max_step(&self) -> &Joints {
        &self.max_step
    }
}

impl<G: SetpointGuard> SetpointGuard for StepLimit<G> {
    fn check(&mut self, demand: Demand, measured: &Joints) -> Result<Demand, Violation> {
        if demand.mode != DemandMode::Position {
            self.previous = None;
            return self.inner.check(demand, measured);
        }
        let from = self.previous.unwrap_or(*measured);
        for j in 0..MANFRED_DOF {
            let step = (demand.position[j] - from[j]).abs();
            let limit = self.max_step[j] * (1.0 + STEP_SLACK);
            if step > limit || step.is_nan() {
                return Err(Violation {
                    joint: j,
                    what: "position step per cycle",
                    value: step,
                    limit: self.max_step[j],
                });
            }
        }
        let out = self.inner.check(demand, measured)?;
        self.previous = Some(out.position);
        Ok(out)
    }
    fn restart(&mut self) {
        self.previous = None;
        self.inner.restart();
    }
}

/// Clamps the velocity feed-forward to `±velocity_max`.
#[derive(Debug, Clone)]
pub struct VelocityClamp<G> {
    inner: G,
    max: Joints,
}

impl<G: SetpointGuard> VelocityClamp<G> {
    /// Wraps `inner`, clamping to `velocity_max` (rad/s) per joint; a NaN feed-forward becomes
    /// 0. Fails on a bound that is negative or NaN, which `f64::clamp` cannot take.
    pub fn new(inner: G, velocity_max: Joints) -> Result<Self, BoundError> {
        non_negative(&velocity_max, "velocity_max")?;
        Ok(VelocityClamp {
            inner,
            max: velocity_max,
        })
    }
    /// The guard this one passes clamped demands to.
    pub fn inner(&self) -> &G {
        &self.inner
    }
}

impl<G: SetpointGuard> SetpointGuard for VelocityClamp<G> {
    fn check(&mut self, mut demand: Demand, measured: &Joints) -> Result<Demand, Violation> {
        for j in 0..MANFRED_DOF {
            let v = demand.velocity[j];
            demand.velocity[j] = if v.is_nan() {
                0.0
            } else {
                v.clamp(-self.max[j], self.max[j])
            };
        }
        self.inner.check(demand, measured)
    }
    fn restart(&mut self) {
        self.inner.restart();
    }
}

/// Clamps torques to `±torque_max`.
#[derive(Debug, Clone)]
pub struct TorqueClamp<G> {
    inner: G,
    max: Joints,
    clamped: [bool; MANFRED_DOF],
}

impl<G: SetpointGuard> TorqueClamp<G> {
    /// Wraps `inner`, clamping to `torque_max` (N m at the joint) per joint; a NaN torque
    /// becomes 0. Fails on a bound that is negative or NaN, which `f64::clamp` cannot take.
    pub fn new(inner: G, torque_max: Joints) -> Result<Self, BoundError> {
        non_negative(&torque_max, "torque_max")?;
        Ok(TorqueClamp {
            inner,
            max: torque_max,
            clamped: [false; MANFRED_DOF],
        })
    }
    /// The guard this one passes clamped demands to.
    pub fn inner(&self) -> &G {
        &self.inner
    }
    /// Which joints the last demand clamped (a NaN replaced by 0 counts as clamped); all false
    /// after [`SetpointGuard::restart`].
    pub fn clamped(&self) -> [bool; MANFRED_DOF] {
        self.clamped
    }
}

impl<G: SetpointGuard> SetpointGuard for TorqueClamp<G> {
    fn check(&mut self, mut demand: Demand, measured: &Joints) -> Result<Demand, Violation> {
        for j in 0..MANFRED_DOF {
            let t = demand.torque[j];
            let c = if t.is_nan() {
                0.0
            } else {
                t.clamp(-self.max[j], self.max[j])
            };
            self.clamped[j] = c != t;
            demand.torque[j] = c;
        }
        self.inner.check(demand, measured)
    }
    fn restart(&mut self) {
        self.clamped = [false; MANFRED_DOF];
        self.inner.restart();
    }
}

/// The chain the CANopen backend applies to every demand, outermost first.
pub type Limits = PositionLimit<StepLimit<VelocityClamp<TorqueClamp<Unguarded>>>>;

/// Builds [`Limits`] from per-joint bounds; fails on the first bound a guard cannot take
/// (see each guard's `new`).
pub fn limits(
    lower: Joints,
    upper: Joints,
    velocity_max: Joints,
    torque_max: Joints,
    dt: Duration,
) -> Result<Limits, BoundError> {
    let torque = TorqueClamp::new(Unguarded, torque_max)?;
    let velocity = VelocityClamp::new(torque, velocity_max)?;
    PositionLimit::new(StepLimit::new(velocity, velocity_max, dt)?, lower, upper)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: Duration = Duration::from_millis(4);

    fn chain() -> Limits {
        limits(
            Joints::from_element(-1.0),
            Joints::from_element(1.0),
            Joints::from_element(2.5),
            Joints::from_element(10.0),
            DT,
        )
        .unwrap()
    }

    #[test]
    fn bounds_a_guard_cannot_take_are_refused_at_construction() {
        let ok = Joints::from_element(1.0);
        let mut negative = ok;
        negative[2] = -1.0;
        assert_eq!(
            limits(-ok, ok, ok, negative, DT).unwrap_err(),
            BoundError {
                joint: 2,
                bound: "torque_max",
                value: -1.0,
                problem: "is not a non-negative number",
            }
        );
        let mut nan = ok;
        nan[5] = f64::NAN;
        let e = limits(-ok, ok, nan, ok, DT).unwrap_err();
        assert_eq!((e.joint, e.bound), (5, "velocity_max"));
        assert!(e.value.is_nan());
        assert_eq!(
            e.to_string(),
            "q6: velocity_max NaN is not a non-negative number"
        );
        let e = limits(ok, -ok, ok, ok, DT).unwrap_err();
        assert_eq!((e.joint, e.bound, e.value), (0, "position_min", 1.0));
        let e = limits(-ok, nan, ok, ok, DT).unwrap_err();
        assert_eq!((e.joint, e.bound), (5, "position_max"));
        assert!(VelocityClamp::new(Unguarded, negative).is_err());
        assert!(StepLimit::new(Unguarded, nan, DT).is_err());
        // Infinite bounds mean no limit and are accepted.
        let inf = Joints::from_element(f64::INFINITY);
        let mut g = limits(-inf, inf, inf, inf, DT).unwrap();
        let mut d = at(0.0);
        d.torque[0] = 1e9;
        assert_eq!(g.check(d, &Joints::zeros()).unwrap().torque[0], 1e9);
    }

    fn at(q: f64) -> Demand {
        Demand {
            mode: DemandMode::Position,
            position: Joints::from_element(q),
            velocity: Joints::zeros(),
            torque: Joints::zeros(),
        }
    }

    #[test]
    fn position_targets_outside_the_range_are_rejected() {
        let mut g = chain();
        let m = Joints::from_element(0.999);
        assert!(g.check(at(0.9995), &m).is_ok());
        let mut d = at(0.9995);
        d.position[4] = 1.001;
        assert_eq!(
            g.check(d, &m),
            Err(Violation {
                joint: 4,
                what: "position",
                value: 1.001,
                limit: 1.0
            })
        );
        d.position[4] = f64::NAN;
        assert!(g.check(d, &m).is_err(), "NaN never passes");
        // Torque mode carries the measured pose, which the position limit does not judge.
        let mut t = at(5.0);
        t.mode = DemandMode::Torque;
        assert!(g.check(t, &Joints::from_element(5.0)).is_ok());
    }

    #[test]
    fn a_step_beyond_v_max_dt_is_rejected_and_the_bound_is_exact() {
        let mut g = chain();
        let step = 2.5 * 0.004; // 0.01 rad per cycle
        let m = Joints::zeros();
        // The first target of a stream is judged against the measured pose.
        assert!(g.check(at(step * 1.5), &m).is_err());
        assert!(g.check(at(step), &m).is_ok());
        assert!(g.check(at(2.0 * step), &m).is_ok(), "exactly v_max passes");
        let e = g.check(at(3.0 * step + 1e-4), &m).unwrap_err();
        assert_eq!(e.joint, 0);
        assert_eq!(e.what, "position step per cycle");
        assert!((e.value - (step + 1e-4)).abs() < 1e-12);
        assert!((e.limit - step).abs() < 1e-15);
        // A rejected target does not become the reference.
        assert!(g.check(at(3.0 * step), &m).is_ok());
        // After a torque-mode cycle, the stream restarts from the measured pose.
        let mut t = at(0.0);
        t.mode = DemandMode::Torque;
        g.check(t, &m).unwrap();
        assert!(g.check(at(3.0 * step), &m).is_err());
        g.restart();
        assert!(g.check(at(0.5 * step), &m).is_ok());
    }

    #[test]
    fn velocity_and_torque_are_clamped_not_rejected() {
        let mut g = chain();
        let mut d = at(0.0);
        d.velocity[1] = 7.0;
        d.velocity[2] = -7.0;
        d.velocity[3] = f64::NAN;
        d.torque[0] = 12.0;
        d.torque[5] = -10.5;
        let out = g.check(d, &Joints::zeros()).unwrap();
        assert_eq!(out.velocity[1], 2.5);
        assert_eq!(out.velocity[2], -2.5);
        assert_eq!(out.velocity[3], 0.0);
        assert_eq!(out.torque[0], 10.0);
        assert_eq!(out.torque[5], -10.0);
        assert_eq!(out.torque[1], 0.0);
        let clamped = g.inner().inner().inner().clamped();
        assert_eq!(clamped, [true, false, false, false, false, true]);
    }
}
