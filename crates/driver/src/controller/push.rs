//! A push during tracking: the external torque estimate that tells one, and the yield that
//! follows (the arm gives way under gravity compensation with the teach damping until it has
//! come to rest, then holds where it was left). The thresholds are the arm description's
//! `[push]` table ([`arm_model::PushConfig`]).

use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, Joints, MANFRED_DOF};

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

/// Each joint's external torque, N m: the measured torque less what the model says the arm
/// needs at the measured pose and speed with the setpoints' acceleration `qdd` (inverse
/// dynamics, gravity included) and less the modelled friction (`smoothing`: the width of
/// the Coulomb term, rad/s).
pub(super) fn external_torque(
    model: &ArmModel,
    m: &Measurements,
    qdd: &Joints,
    push: &PushSettings,
    smoothing: f64,
) -> Joints {
    let needed = model
        .dynamics()
        .inverse_dynamics(&m.position, &m.velocity, qdd);
    let qd = m.velocity;
    let friction =
        joints_from(|i| push.viscous[i] * qd[i] + push.coulomb[i] * (qd[i] / smoothing).tanh());
    m.torque - needed - friction
}

/// The first joint whose external torque is above its threshold.
pub(super) fn pushed_joint(external: &Joints, push: &PushSettings) -> Option<usize> {
    (0..MANFRED_DOF).find(|&j| external[j].abs() > push.torque[j])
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
