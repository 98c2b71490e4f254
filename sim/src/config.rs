//! What the simulator needs to know about each drive and the plant, derived from the arm's
//! TOML and URDF: scale factors (`arm_model::JointScale`, the conversions the driver uses
//! too), the drives' position-loop gains, the motors' reflected inertia,
//! friction, hard stops and the power-on values of the drive objects.

use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, JointScale, Joints, Payload};
use canopen::NodeId;

use crate::error::SimError;

/// Gains of a drive's internal position loop (CSP, CSV, holding during quick stop):
/// `tau = kp e + ki integral(e) + kd (qd_demand - qd) + torque offset`, with
/// `e = q_demand - q`; the integral (clamped so its torque stays within the torque limit)
/// removes the error friction would leave, as an EPOS's PID position loop does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionGains {
    /// N m / rad
    pub kp: f64,
    /// N m / (rad s)
    pub ki: f64,
    /// N m s / rad
    pub kd: f64,
}

/// One joint: its drive and its share of the plant.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSim {
    /// The URDF joint.
    pub name: String,
    /// The drive's node id.
    pub node_id: NodeId,
    /// Bus units.
    pub scale: JointScale,
    /// Peak torque the motor and gear can give, N m (saturates whatever 0x6072 says).
    pub torque_max: f64,
    /// Power-on software position limits 0x607D, rad.
    pub position_min: f64,
    /// See `position_min`.
    pub position_max: f64,
    /// Mechanical end stops, rad (the URDF's limits): the plant's hard stops.
    pub stop_lower: f64,
    /// See `stop_lower`.
    pub stop_upper: f64,
    /// Power-on following error window 0x6065, rad.
    pub following_error_window: f64,
    /// Power-on following error time out 0x6066.
    pub following_error_timeout: Duration,
    /// Power-on quick stop deceleration 0x6085, rad/s².
    pub quick_stop_deceleration: f64,
    /// Largest speed, rad/s (0x607F / 0x6080).
    pub velocity_max: f64,
    /// The motor's rotor inertia seen at the joint (rotor inertia x gear ratio²), kg m².
    pub armature: f64,
    /// The drive's position loop.
    pub gains: PositionGains,
    /// N m s/rad
    pub viscous_friction: f64,
    /// N m
    pub coulomb_friction: f64,
    /// The encoder: an incremental one reports positions from where the joint was at
    /// power-up until the drive has homed; an absolute one the joint's position.
    pub encoder: arm_model::Encoder,
    /// The joint angle, rad, of the reference mark (the encoder's index pulse, one per joint
    /// revolution, on the output side) the index homing methods find: where the arm
    /// description's home offset says it is (the simulated arm is calibrated as described).
    pub index_angle: f64,
}

/// Hand parameters: the spring-damper between the tool and the hand's target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandParams {
    /// N/m
    pub stiffness: f64,
    /// N s/m
    pub damping: f64,
    /// Largest force the hand applies, N (a person pulls an arm with some tens of newtons).
    pub max_force: f64,
}

impl Default for HandParams {
    fn default() -> Self {
        HandParams {
            stiffness: 1500.0,
            damping: 80.0,
            max_force: 150.0,
        }
    }
}

/// Everything the simulator runs on. Build it with [`SimConfig::from_arm`], then adjust
/// fields (a test may switch friction off, a fault test may change the seed).
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Physics and drive-loop period (the drives' position loop is sampled at this rate).
    pub physics_period: Duration,
    /// Joint positions at power-on, rad.
    pub start: Joints,
    /// The joints, root to tool.
    pub joints: Vec<JointSim>,
    /// The master whose heartbeat the drives consume by default (0x1016:01).
    pub master_node: NodeId,
    /// Power-on consumer time for the master's heartbeat (0x1016:01).
    pub master_timeout: Duration,
    /// Power-on producer heartbeat time of each drive (0x1017).
    pub drive_heartbeat: Duration,
    /// Power-on interpolation period 0x60C2 (the SYNC period the master uses).
    pub interpolation_period: Duration,
    /// The hand's spring-damper.
    pub hand: HandParams,
    /// Holding brakes: a joint whose power stage is off is locked, as on real arms. Off, an
    /// unpowered joint swings freely.
    pub brakes: bool,
    /// Multiplies every friction coefficient (1 = the config's, 0 = frictionless).
    pub friction_scale: f64,
    /// Width of the smooth Coulomb term, rad/s: `coulomb * tanh(qd / smoothing)`.
    pub friction_smoothing: f64,
    /// Seed of the fault injector's random numbers (frame loss, encoder noise).
    pub seed: u64,
    /// Longest stretch of time one `step` integrates; a caller that falls further behind (a
    /// stalled wall-clock thread) loses the rest instead of freezing in a catch-up spiral.
    pub max_catch_up: Duration,
    /// The load the simulated tool really carries (`None`: a bare flange). [`SimConfig::from_arm`]
    /// takes the arm description's `[payload]`, which the driver's g(q) counts too; set
    /// another (`marcha sim --payload-mass`) to give the driver a wrong payload, and teach
    /// mode drifts.
    pub payload: Option<Payload>,
}

/// Reflected rotor inertia, kg m², of the stand-in drive train: an EC-class motor (about
/// 14 g cm² for the 150 N m joints, 2 g cm² for the wrists) behind a 100:1 harmonic drive.
/// Real arms have it; it also keeps the wrists' tiny link inertia from making the drive
/// loops needlessly stiff.
const ARMATURE_PER_GEAR2: [f64; 6] = [1.4e-5, 1.4e-5, 1.0e-5, 2.0e-6, 2.0e-6, 2.0e-6];

/// Closed-loop bandwidth of the drives' position loops, Hz, and their damping ratio.
const LOOP_BANDWIDTH_HZ: f64 = 15.0;
const LOOP_DAMPING: f64 = 1.0;
/// Corner of the integral action as a fraction of the bandwidth (well below it, so the
/// loop keeps its damping).
const LOOP_INTEGRAL_RATIO: f64 = 0.1;

/// The master's default node id (design note: 0x7F).
pub const DEFAULT_MASTER: u8 = 0x7F;

impl SimConfig {
    /// The simulated arm of `config` (whose URDF `model` was built from).
    ///
    /// Gains: each joint's loop is tuned for a 15 Hz (`LOOP_BANDWIDTH_HZ`) critically damped
    /// response on its inertia at the home pose (M_ii + armature), as a commissioning
    /// engineer would tune a drive on the assembled arm.
    pub fn from_arm(config: &ArmConfig, model: &ArmModel) -> Result<SimConfig, SimError> {
        if config.joints.len() != arm_model::MANFRED_DOF {
            return Err(SimError::Config {
                field: "joints".into(),
                message: format!(
                    "{} joints, the simulator models {}",
                    config.joints.len(),
                    arm_model::MANFRED_DOF
                ),
            });
        }
        if config.home.len() != arm_model::MANFRED_DOF {
            return Err(SimError::Config {
                field: "home".into(),
                message: format!(
                    "{} values for {} joints",
                    config.home.len(),
                    arm_model::MANFRED_DOF
                ),
            });
        }
        let start = Joints::from_iterator(config.home.iter().copied());
        let m = model.dynamics().mass_matrix(&start);
        let omega = 2.0 * std::f64::consts::PI * LOOP_BANDWIDTH_HZ;
        let mut joints = Vec::with_capacity(config.joints.len());
        for (i, j) in config.joints.iter().enumerate() {
            let node_id = NodeId::new(j.node_id).ok_or_else(|| SimError::Config {
                field: format!("joints[{i}].node_id"),
                message: format!("{} is not in 1..=127", j.node_id),
            })?;
            let urdf = model
                .description()
                .joints
                .get(i)
                .map(|d| d.limits)
                .ok_or_else(|| SimError::Config {
                    field: format!("joints[{i}]"),
                    message: "no such joint in the URDF".into(),
                })?;
            let armature = ARMATURE_PER_GEAR2[i] * j.gear_ratio * j.gear_ratio;
            let inertia = m[(i, i)] + armature;
            joints.push(JointSim {
                name: j.name.clone(),
                node_id,
                scale: JointScale::of(j).map_err(|e| SimError::Config {
                    field: format!("joints[{i}].{}", e.field),
                    message: e.to_string(),
                })?,
                torque_max: j.torque_max,
                position_min: j.position_min,
                position_max: j.position_max,
                stop_lower: urdf.lower,
                stop_upper: urdf.upper,
                following_error_window: j.following_error_window,
                following_error_timeout: Duration::from_millis(20),
                quick_stop_deceleration: j.quick_stop_deceleration(),
                velocity_max: j.velocity_max,
                armature,
                gains: PositionGains {
                    kp: inertia * omega * omega,
                    ki: inertia * omega * omega * omega * LOOP_INTEGRAL_RATIO,
                    kd: 2.0 * LOOP_DAMPING * inertia * omega,
                },
                viscous_friction: j.viscous_friction,
                coulomb_friction: j.coulomb_friction,
                encoder: j.encoder,
                index_angle: j.homing.as_ref().map_or(0.0, |h| h.offset),
            });
        }
        let master_node = NodeId::new(DEFAULT_MASTER).ok_or_else(|| SimError::Config {
            field: "master node".into(),
            message: "0x7F is not a node id".into(),
        })?;
        Ok(SimConfig {
            physics_period: Duration::from_millis(1),
            start,
            joints,
            master_node,
            master_timeout: config.heartbeat.master_timeout,
            drive_heartbeat: config.heartbeat.drive_producer,
            interpolation_period: config.cycle_period(),
            hand: HandParams::default(),
            brakes: true,
            friction_scale: 1.0,
            friction_smoothing: 1e-3,
            seed: 0x5EED_0FA7,
            max_catch_up: Duration::from_millis(100),
            payload: config.payload.map(|p| p.payload()),
        })
    }

    /// Loads `config/arm/*.toml` and its URDF and derives the simulator's settings.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<(SimConfig, ArmModel), SimError> {
        let arm = ArmConfig::load(path)?;
        let model = ArmModel::from_config(&arm)?;
        let sim = SimConfig::from_arm(&arm, &model)?;
        Ok((sim, model))
    }

    /// Checks what the simulator relies on (a bad value would make it panic or blow up).
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: String, message: String| Err(SimError::Config { field, message });
        if self.joints.len() != arm_model::MANFRED_DOF {
            return bad("joints".into(), format!("{} joints", self.joints.len()));
        }
        let dt = self.physics_period.as_secs_f64();
        if !(1e-5..=2e-3).contains(&dt) {
            return bad(
                "physics_period".into(),
                format!("{dt} s: the plant runs at 500 Hz..100 kHz"),
            );
        }
        if !(self.friction_scale.is_finite() && self.friction_scale >= 0.0) {
            return bad("friction_scale".into(), "must be >= 0".into());
        }
        if !(self.friction_smoothing.is_finite() && self.friction_smoothing > 0.0) {
            return bad("friction_smoothing".into(), "must be > 0 rad/s".into());
        }
        let h = self.hand;
        if ![h.stiffness, h.damping, h.max_force]
            .iter()
            .all(|x| x.is_finite() && *x >= 0.0)
        {
            return bad("hand".into(), format!("{h:?}: every value must be >= 0"));
        }
        for (i, j) in self.joints.iter().enumerate() {
            let positive = [
                ("torque_max", j.torque_max),
                ("quick_stop_deceleration", j.quick_stop_deceleration),
                ("velocity_max", j.velocity_max),
            ];
            for (f, v) in positive {
                if !(v.is_finite() && v > 0.0) {
                    return bad(format!("joints[{i}].{f}"), format!("{v}: must be > 0"));
                }
            }
            let non_negative = [
                ("armature", j.armature),
                ("gains.kp", j.gains.kp),
                ("gains.kd", j.gains.kd),
                ("gains.ki", j.gains.ki),
                ("viscous_friction", j.viscous_friction),
                ("coulomb_friction", j.coulomb_friction),
                ("following_error_window", j.following_error_window),
            ];
            for (f, v) in non_negative {
                if !(v.is_finite() && v >= 0.0) {
                    return bad(format!("joints[{i}].{f}"), format!("{v}: must be >= 0"));
                }
            }
            if j.stop_lower.partial_cmp(&j.stop_upper) != Some(std::cmp::Ordering::Less) {
                return bad(
                    format!("joints[{i}].stop_lower"),
                    format!("[{}, {}] is empty", j.stop_lower, j.stop_upper),
                );
            }
            if j.position_min
                .partial_cmp(&j.position_max)
                .is_none_or(|o| o == std::cmp::Ordering::Greater)
            {
                return bad(
                    format!("joints[{i}].position_min"),
                    format!("[{}, {}] is empty", j.position_min, j.position_max),
                );
            }
            let q = self.start[i];
            if !(q.is_finite() && (j.stop_lower..=j.stop_upper).contains(&q)) {
                return bad(
                    format!("start[{i}]"),
                    format!("{q} rad is outside the end stops"),
                );
            }
        }
        Ok(())
    }
}
