//! A push during tracking: the external torque estimate that tells one, and the yield that
//! follows (the arm gives way under gravity compensation with the teach damping until it has
//! come to rest, then holds where it was left). The thresholds are the arm description's
//! `[push]` table ([`arm_model::PushConfig`]).

use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, Joints, MANFRED_DOF};
use nalgebra::Matrix6;

use super::joints_from;
use super::receive::Measurements;
use crate::{StopReason, TeachParams};

/// The `[push]` settings in the controller's units, with the friction model the estimate
/// subtracts.
#[derive(Debug, Clone)]
pub(super) struct PushSettings {
    pub(super) enabled: bool,
    /// Per joint, N m.
    pub(super) torque: Joints,
    pub(super) time: Duration,
    pub(super) rest_speed: f64,
    pub(super) rest_time: Duration,
    pub(super) max_time: Duration,
    pub(super) tool_speed_max: f64,
    pub(super) viscous: Joints,
    pub(super) coulomb: Joints,
    /// Damping and friction compensation while yielding: the teach mode's.
    pub(super) params: TeachParams,
}

impl PushSettings {
    pub(super) fn of(config: &ArmConfig) -> PushSettings {
        let p = &config.push;
        let jc = &config.joints;
        PushSettings {
            enabled: p.enabled,
            torque: joints_from(|i| p.torque.get(i).copied().unwrap_or(f64::INFINITY)),
            time: p.time,
            rest_speed: p.rest_speed,
            rest_time: p.rest_time,
            max_time: p.max_time,
            tool_speed_max: p.tool_speed_max,
            viscous: joints_from(|i| jc.get(i).map_or(0.0, |j| j.viscous_friction)),
            coulomb: joints_from(|i| jc.get(i).map_or(0.0, |j| j.coulomb_friction)),
            params: super::teach_params(config),
        }
    }
}

/// The momentum observer's gain, 1/s: its estimate follows the external torque as a first
/// order lag with a time constant of 1/gain (50 ms), which smooths the torque the drives
/// sample each SYNC without delaying a person's push (which builds up over 0.1 s or more).
const OBSERVER_GAIN: f64 = 20.0;
/// How far off the control period an interval between two samples may be for the observer
/// to integrate over it, as a fraction of the period. After one further off (a cycle without
/// fresh data, a late or an early cycle) it starts again from the measurement, its estimate
/// zero: the drives sample when a SYNC reaches them, which on a loaded machine (the emulated
/// vcan guest) is not when it went out, and their position loops jerk the arm when setpoints
/// come late, so such an interval's momentum change is not one the observer can account for.
const OBSERVER_TIMING_TOLERANCE: f64 = 0.4;
/// Width of the Coulomb term in the estimate's friction model, rad/s: the description's
/// `coulomb_friction` as it states it, a sign (teach mode's compensation is smoothed far more,
/// `ControllerOptions::friction_smoothing`, so that it cannot chatter; an estimate that
/// smoothed as much would read most of a slow joint's friction as a push).
const ESTIMATE_FRICTION_SMOOTHING: f64 = 1e-3;
/// Each joint's external torque, N m, estimated by a generalized-momentum observer (the
/// estimate collision detection on torque-sensing light-weight arms uses: De Luca and
/// Mattone, 2003). The arm's momentum is p = M(q) q̇, and without an external torque it
/// changes by ṗ = τ − C(q, q̇) q̇ − g(q) − friction + Ṁ(q) q̇; the observer integrates that
/// from the measured torque, pose and speed and feeds back the gap to the measured momentum.
/// It needs no acceleration: neither the setpoints' (which the drives follow with a lag that
/// the bus's timing changes) nor a differentiated velocity.
#[derive(Debug, Clone)]
pub(super) struct MomentumObserver {
    /// The control period the samples come at.
    period: Duration,
    /// When the SYNC of the previous cycle went out: when the drives sampled the
    /// measurement the next cycle drains.
    synced_at: Option<Duration>,
    last: Option<ObserverSample>,
    /// The momentum predicted without an external torque, plus the estimate's own share.
    predicted: Joints,
    estimate: Joints,
}

#[derive(Debug, Clone, Copy)]
struct ObserverSample {
    at: Duration,
    velocity: Joints,
    mass: Matrix6<f64>,
    /// C q̇ + g + friction at the sample: the torque the arm needs to keep its speed.
    model_torque: Joints,
}

impl MomentumObserver {
    /// An observer for samples every `period`.
    pub(super) fn new(period: Duration) -> MomentumObserver {
        MomentumObserver {
            period,
            synced_at: None,
            last: None,
            predicted: Joints::zeros(),
            estimate: Joints::zeros(),
        }
    }

    /// Whether an interval between two samples is close enough to the period to integrate.
    fn on_time(&self, interval: Duration) -> bool {
        let period = self.period.as_secs_f64();
        (interval.as_secs_f64() - period).abs() <= OBSERVER_TIMING_TOLERANCE * period
    }

    /// Takes in this cycle's measurement, when fresh (sampled at the previous cycle's SYNC),
    /// and returns the estimate, or `None` before there is one.
    pub(super) fn update(
        &mut self,
        now: Duration,
        model: &ArmModel,
        m: &Measurements,
        push: &PushSettings,
    ) -> Option<Joints> {
        let sampled_at = self.synced_at.replace(now)?;
        if !m.fresh.iter().chain(&m.fresh2).all(|&f| f) {
            // Missing data: the next interval is off time, and starts the observer again.
            return None;
        }
        let (mass, bias) = model
            .dynamics()
            .mass_matrix_and_bias_torques(&m.position, &m.velocity);
        let qd = m.velocity;
        let friction = joints_from(|i| {
            push.viscous[i] * qd[i] + push.coulomb[i] * (qd[i] / ESTIMATE_FRICTION_SMOOTHING).tanh()
        });
        let model_torque = bias + friction;
        let momentum = mass * qd;
        let sample = ObserverSample {
            at: sampled_at,
            velocity: qd,
            mass,
            model_torque,
        };
        let previous = self.last.replace(sample);
        match previous {
            Some(last) if self.on_time(sampled_at - last.at) => {
                let dt = (sampled_at - last.at).as_secs_f64();
                // The torque read is its mean over the interval; the model's terms and Ṁ q̇
                // are taken as the mean of their values at its ends.
                self.predicted += (m.torque - (last.model_torque + model_torque) * 0.5) * dt
                    + (mass - last.mass) * ((last.velocity + qd) * 0.5)
                    + self.estimate * dt;
                self.estimate = (momentum - self.predicted) * OBSERVER_GAIN;
                Some(self.estimate)
            }
            _ => {
                self.predicted = momentum;
                self.estimate = Joints::zeros();
                None
            }
        }
    }
}

/// The largest of the joints' external torques as a fraction of each one's threshold.
pub(super) fn push_ratio(external: &Joints, push: &PushSettings) -> f64 {
    (0..MANFRED_DOF)
        .map(|j| external[j].abs() / push.torque[j])
        .fold(0.0, f64::max)
}

/// Most estimates [`Sustained`] keeps: `[push] time` spans at most
/// [`arm_model::PUSH_TIME_MAX_CYCLES`] control cycles (checked at load), and a few more
/// fit in case of jitter. A fixed ring: the control loop never allocates.
const SUSTAINED_CAPACITY: usize = arm_model::PUSH_TIME_MAX_CYCLES + 6;

/// The estimate over the last `[push] time`: a push is an estimate at or above its
/// threshold (a ratio of 1) for all of that time.
#[derive(Debug, Clone)]
pub(super) struct Sustained {
    /// The recent estimates' times and ratios, a ring of `len` from `head`, oldest first,
    /// back to the last one at or before `time` ago.
    ring: [(Duration, f64); SUSTAINED_CAPACITY],
    head: usize,
    len: usize,
}

impl Default for Sustained {
    fn default() -> Sustained {
        Sustained {
            ring: [(Duration::ZERO, 0.0); SUSTAINED_CAPACITY],
            head: 0,
            len: 0,
        }
    }
}

impl Sustained {
    fn at(&self, k: usize) -> (Duration, f64) {
        self.ring[(self.head + k) % SUSTAINED_CAPACITY]
    }

    /// Takes in the ratio estimated at `now`; returns the lowest ratio over the last `time`,
    /// once the estimates reach back that far.
    pub(super) fn update(&mut self, now: Duration, ratio: f64, time: Duration) -> Option<f64> {
        if self.len == SUSTAINED_CAPACITY {
            self.head = (self.head + 1) % SUSTAINED_CAPACITY;
            self.len -= 1;
        }
        self.ring[(self.head + self.len) % SUSTAINED_CAPACITY] = (now, ratio);
        self.len += 1;
        while self.len > 1 && now.saturating_sub(self.at(1).0) >= time {
            self.head = (self.head + 1) % SUSTAINED_CAPACITY;
            self.len -= 1;
        }
        (now.saturating_sub(self.at(0).0) >= time).then(|| {
            (0..self.len)
                .map(|k| self.at(k).1)
                .fold(f64::INFINITY, f64::min)
        })
    }
}

/// Where a yield stands.
#[derive(Debug, Clone, Copy)]
pub(super) struct Yield {
    pub(super) since: Duration,
    /// Since when every joint has been slower than the rest speed.
    pub(super) rest_since: Option<Duration>,
}

/// What one cycle of yielding decides.
pub(super) enum YieldStep {
    /// Go on giving way.
    Give,
    /// At rest (or yielded for the longest allowed): hold here and end the track.
    Hold,
    /// The tool moves faster than a yield allows.
    Stop(StopReason),
}

impl Yield {
    pub(super) fn step(
        &mut self,
        now: Duration,
        model: &ArmModel,
        m: &Measurements,
        push: &PushSettings,
    ) -> YieldStep {
        let jacobian = model.dynamics().tool_jacobian(&m.position);
        let twist = jacobian * m.velocity;
        let tool_speed = twist.fixed_rows::<3>(0).norm();
        if tool_speed > push.tool_speed_max {
            let joint = m.velocity.iamax();
            return YieldStep::Stop(StopReason::LimitViolation {
                joint,
                what: "tool speed (m/s) while yielding to a push",
                value: tool_speed,
                limit: push.tool_speed_max,
            });
        }
        if m.velocity.amax() < push.rest_speed {
            let since = *self.rest_since.get_or_insert(now);
            if now.saturating_sub(since) >= push.rest_time {
                return YieldStep::Hold;
            }
        } else {
            self.rest_since = None;
        }
        if now.saturating_sub(self.since) >= push.max_time {
            return YieldStep::Hold;
        }
        YieldStep::Give
    }
}
