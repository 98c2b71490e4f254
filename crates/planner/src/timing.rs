//! From a planned path to a trajectory the arm can stream: inverse kinematics of each path
//! point seeded with the previous configuration (from the current one), then time scaling
//! along the joint path under each joint's velocity, acceleration and jerk limits, sampled at
//! the arm's cycle period. [`crate::stream()`] sends the result into an arm.
//!
//! Time scaling runs in two stages.
//!
//! 1. The fastest rest-to-rest speed profile along the joint polyline under the velocity and
//!    acceleration limits: each segment bounds the path speed by `min_i vmax_i / |u_i|` and the
//!    path acceleration by `min_i amax_i / |u_i|` (u the segment's unit direction); a forward
//!    and a backward pass give the profile, constant path acceleration within a segment. Its
//!    acceleration jumps from 0 to the limit at the start and back at the end (and at every
//!    switch in between): an infinite jerk, a knock in the gearboxes at each end of a replay.
//! 2. The sampled joint positions of that profile go through two moving averages in time, of
//!    lengths `T1 = max_i 2 amax_i / jmax_i` and `T2 = T1 / 2` (the FIR form of a jerk-limited
//!    profile). An average of bounded values is bounded by the same bound, so the velocity
//!    stays within its limit; the acceleration of the averaged motion is the difference of two
//!    velocities `T1` apart over `T1`, within its limit; the jerk is the difference of two
//!    accelerations over `T1`, at most `2 amax / T1 = jmax` (at the ends, where the
//!    acceleration only rises from 0, half that). The motion still starts and ends at rest at
//!    the same configurations and lasts `T1 + T2` longer. The averaging also rounds the
//!    polyline's corners (the velocity kinks of stage 1) by a distance of order
//!    `curvature · (v T1)² / 24`; consecutive path points are one descent step apart, so the
//!    corners are slight.
//!
//! The sampled result is checked against the velocity and acceleration limits by finite
//! differences (what the drives see); where corners made it exceed them, the whole profile is
//! slowed and timed again.
//!
//! With the arm's kinematics ([`time_scale_on`], and so [`trajectory_from_path`]) the tool's
//! Cartesian speed is bounded too ([`TimingLimits::tool_speed`], the reduced speed of
//! ISO 10218-1 unless the arm description says otherwise): each piece of stage 1 gets the
//! path speed at which its tool displacement (forward kinematics of its two knots) per
//! joint-space length reaches the limit, so the profile slows only where the tool would be
//! fast; the final samples' tool positions are then differenced, segment by segment, and a
//! trajectory that still exceeds the limit is slowed there again or refused
//! ([`ReplayError::ToolSpeedUnmet`]).
//!
//! The error type keeps the name it had in the pendant, [`ReplayError`]: `TrajectoryError`
//! is the driver's error for a malformed [`Trajectory`], which this one wraps.

use std::path::PathBuf;
use std::time::Duration;

use arm_interface::{Trajectory, TrajectoryError, TrajectoryPoint};
use arm_model::{ArmCoordinates, ArmCoordinatesError, ArmModel, Joints, MANFRED_DOF};

use crate::path::Path;
use crate::space::Space;

/// Why a path cannot be turned into a trajectory.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// [`joint_path`] found no configuration for a path point.
    #[error("path point {index} ({point:?}) has no joint configuration: {source}")]
    Ik {
        /// 0-based index of the path point.
        index: usize,
        /// The point, in the task space's coordinates (m or rad).
        point: Vec<f64>,
        /// Why the arm model refused it.
        #[source]
        source: ArmCoordinatesError,
    },
    /// [`joint_path`] found no configuration within the joint limits for a path point with
    /// the tool turned to its demonstrated orientation (`replay.orientation =
    /// "demonstrated"`).
    #[error(
        "path point {index} ({point:?}) with the tool turned to its demonstrated orientation ({}) has no joint configuration: {source}",
        crate::orientation::describe(rotation)
    )]
    Orientation {
        /// 0-based index of the path point.
        index: usize,
        /// The point, in the task space's coordinates (m).
        point: Vec<f64>,
        /// The orientation asked for, the tool frame's in the root frame.
        rotation: Box<nalgebra::UnitQuaternion<f64>>,
        /// Why the arm model refused it.
        #[source]
        source: ArmCoordinatesError,
    },
    /// The start configuration given to [`joint_path`] (the arm's current pose) puts a joint
    /// outside the model's limits, so no task space can be built around it.
    #[error("the start configuration is outside the arm's limits: {source}")]
    StartOutsideLimits {
        /// The first joint outside, with its value and limits.
        #[source]
        source: arm_model::LimitViolation,
    },
    /// The task's columns make no task space of the arm (an unknown, repeated or mixed
    /// column).
    #[error("columns {columns:?} make no task space of the arm: {source}")]
    Columns {
        /// The columns as given to [`joint_path`].
        columns: Vec<String>,
        /// Why the arm model refused them.
        #[source]
        source: ArmCoordinatesError,
    },
    /// An arm config whose `joints` list has no entry for one of the arm's joints: its
    /// velocity and acceleration limits are unknown, and timing must not guess them.
    #[error(
        "{}: joints: joint {joint} (q{joint}) is not listed; timing needs its velocity_max and acceleration_max",
        file.display()
    )]
    MissingJoint {
        /// The arm config file.
        file: PathBuf,
        /// 1-based joint number, as in `q1`..`q6`.
        joint: usize,
    },
    /// An arm config whose `joints` list has more entries than the arm has joints.
    #[error(
        "{}: joints: `{name}` is joint {joint} but the arm has {dof} joints",
        file.display()
    )]
    ExtraJoint {
        /// The arm config file.
        file: PathBuf,
        /// The first entry past the arm's joints, by its `name`.
        name: String,
        /// Its 1-based position in the list.
        joint: usize,
        /// The arm's joint count, [`MANFRED_DOF`].
        dof: usize,
    },
    /// An empty path or no waypoints.
    #[error("the path is empty")]
    EmptyPath,
    /// A [`TimingLimits`] entry that is zero, negative or not finite.
    #[error("q{joint}: {what} limit {value} must be positive and finite")]
    BadLimit {
        /// 1-based joint number, as in `q1`..`q6`.
        joint: usize,
        /// `velocity`, `acceleration` or `jerk`.
        what: &'static str,
        /// The limit (rad/s, rad/s² or rad/s³).
        value: f64,
    },
    /// A [`TimingLimits::tool_speed`] that is zero, negative or NaN.
    #[error("tool speed limit {0} m/s must be positive")]
    BadToolSpeed(f64),
    /// After slowing the profile down a few times, a segment of the sampled trajectory still
    /// moves the tool faster than [`TimingLimits::tool_speed`].
    #[error(
        "the tool would move at {:.0} mm/s at t = {:.3} s, above its limit of {:.0} mm/s, after slowing down",
        peak * 1e3,
        at.as_secs_f64(),
        limit * 1e3
    )]
    ToolSpeedUnmet {
        /// The fastest segment's tool speed, m/s.
        peak: f64,
        /// When that segment starts in the trajectory.
        at: Duration,
        /// The limit, m/s.
        limit: f64,
    },
    /// A speed override outside (0, 1] (NaN included).
    #[error("speed override {0} must lie in (0, 1]")]
    BadSpeed(f64),
    /// The timed trajectory would exceed [`MAX_POINTS`] samples.
    #[error("the timed trajectory has {points} points, more than {max}")]
    TooLong {
        /// Samples it would have (`usize::MAX` when the duration is not finite).
        points: usize,
        /// [`MAX_POINTS`].
        max: usize,
    },
    /// After slowing the profile down a few times, the sampled trajectory still breaks a
    /// limit at the polyline's corners.
    #[error(
        "q{joint}: the timed trajectory still exceeds its {what} limit by a factor {ratio:.3} after slowing down"
    )]
    LimitUnmet {
        /// 1-based joint number of the worst excess.
        joint: usize,
        /// `velocity` or `acceleration`.
        what: &'static str,
        /// Finite-difference value over the limit (scaled by the speed override), > 1.
        ratio: f64,
    },
    /// The driver refused the trajectory (a zero period, a non-finite sample).
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
}

/// Each joint's velocity (rad/s), acceleration (rad/s²) and jerk (rad/s³) limit for timing,
/// and the tool's Cartesian speed limit (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingLimits {
    /// rad/s per joint, > 0.
    pub velocity: Joints,
    /// rad/s² per joint, > 0.
    pub acceleration: Joints,
    /// rad/s³ per joint, > 0; sets the length of the smoothing averages.
    pub jerk: Joints,
    /// The tool's largest Cartesian speed, m/s, > 0 (`f64::INFINITY`: none). Kept by
    /// [`time_scale_on`] and [`trajectory_from_path`], which know the arm's kinematics; not by
    /// [`time_scale`], which sees joints only. A speed override does not scale it: it is a
    /// bound, not a pace.
    pub tool_speed: f64,
}

/// The jerk limit [`TimingLimits::from_config`] gives each joint, as the time its
/// acceleration takes to swing from `-amax` to `+amax`: the arm description names no jerk, and
/// 0.1 s keeps a replay's ends soft while adding only 0.15 s to it, and keeps the corner
/// rounding of the averages (see the module documentation) under a millimetre at the tool.
pub const DEFAULT_JERK_TIME: Duration = Duration::from_millis(100);

impl TimingLimits {
    /// The limits of an arm's drives; the jerk limit from [`DEFAULT_JERK_TIME`]; the tool's
    /// speed from the config's `[safety] tool_speed_max` (by default
    /// [`arm_model::REDUCED_TOOL_SPEED`]). The config
    /// must list exactly the arm's [`MANFRED_DOF`] joints ([`arm_model::ArmConfig::load`] checks its
    /// list against the URDF, which may have another count).
    pub fn from_config(config: &arm_model::ArmConfig) -> Result<TimingLimits, ReplayError> {
        let listed = config.joints.len();
        if listed < MANFRED_DOF {
            return Err(ReplayError::MissingJoint {
                file: config.source().to_path_buf(),
                joint: listed + 1,
            });
        }
        if let Some(extra) = config.joints.get(MANFRED_DOF) {
            return Err(ReplayError::ExtraJoint {
                file: config.source().to_path_buf(),
                name: extra.name.clone(),
                joint: MANFRED_DOF + 1,
                dof: MANFRED_DOF,
            });
        }
        let velocity = Joints::from_fn(|i, _| config.joints[i].velocity_max);
        let acceleration = Joints::from_fn(|i, _| config.joints[i].acceleration_max);
        let jerk = acceleration * (2.0 / DEFAULT_JERK_TIME.as_secs_f64());
        Ok(TimingLimits {
            velocity,
            acceleration,
            jerk,
            tool_speed: config.safety.tool_speed_max,
        })
    }

    fn check(&self) -> Result<(), ReplayError> {
        if self.tool_speed.is_nan() || self.tool_speed <= 0.0 {
            return Err(ReplayError::BadToolSpeed(self.tool_speed));
        }
        for i in 0..MANFRED_DOF {
            for (what, value) in [
                ("velocity", self.velocity[i]),
                ("acceleration", self.acceleration[i]),
                ("jerk", self.jerk[i]),
            ] {
                if !(value.is_finite() && value > 0.0) {
                    return Err(ReplayError::BadLimit {
                        joint: i + 1,
                        what,
                        value,
                    });
                }
            }
        }
        Ok(())
    }

    /// The limits at a speed override: velocity by `speed`, acceleration by `speed²`, jerk by
    /// `speed³`, so the profile keeps its shape and only time stretches.
    fn at_speed(&self, speed: f64) -> TimingLimits {
        TimingLimits {
            velocity: self.velocity * speed,
            acceleration: self.acceleration * (speed * speed),
            jerk: self.jerk * (speed * speed * speed),
            tool_speed: self.tool_speed,
        }
    }

    /// The length of the first moving average (the second is half of it): the longest
    /// `2 amax_i / jmax_i` over the joints.
    pub fn jerk_time(&self) -> Duration {
        let t = (0..MANFRED_DOF)
            .map(|i| 2.0 * self.acceleration[i] / self.jerk[i])
            .fold(0.0, f64::max);
        Duration::try_from_secs_f64(t).unwrap_or(Duration::ZERO)
    }
}

/// Largest trajectory [`time_scale`] produces (10 min at 250 Hz): a bound on memory for a
/// path that IK turned into something absurd.
pub const MAX_POINTS: usize = 150_000;

/// Longest joint-space distance between two knots of the speed profile, rad.
const MAX_KNOT_SPACING: f64 = 0.002;

/// Times [`time_scale`] slows a profile down that broke a limit at the polyline's corners.
const RETRIES: usize = 4;

/// The trajectory a replay streams: the joint path of `path` from the arm's pose `start`
/// ([`joint_path`], on the task's `space` columns) timed at `speed` ([`time_scale`]). The one
/// way from a planned path to the arm, so `marcha replay` and the pendant move alike.
pub fn trajectory_from_path(
    model: &ArmModel,
    space: &Space,
    path: &Path,
    start: &Joints,
    limits: &TimingLimits,
    period: Duration,
    speed: f64,
) -> Result<Trajectory, ReplayError> {
    let waypoints = joint_path(model, &space.columns(), path, start)?;
    time_scale_on(model, &waypoints, limits, period, speed)
}

/// Joint configurations along `path`, starting exactly at `start` (the arm's current pose),
/// each solved from the previous one so the joint path stays on one branch.
pub fn joint_path(
    model: &ArmModel,
    columns: &[String],
    path: &Path,
    start: &Joints,
) -> Result<Vec<Joints>, ReplayError> {
    if path.is_empty() {
        return Err(ReplayError::EmptyPath);
    }
    // The free coordinates (the other position axis, the orientation) stay where they are now.
    let space = ArmCoordinates::new(model, columns, start).map_err(|e| match e {
        ArmCoordinatesError::Reference(source) => ReplayError::StartOutsideLimits { source },
        source => ReplayError::Columns {
            columns: columns.to_vec(),
            source,
        },
    })?;
    // The demonstrated orientation, if the path carries one, from the arm's own.
    let rotations = path.orientations().map(|o| {
        crate::orientation::blend_from(
            &model.tool_pose(start).rotation,
            o,
            &crate::orientation::progress(path),
        )
    });
    let mut out = Vec::with_capacity(path.len() + 1);
    out.push(*start);
    let mut seed = *start;
    for (index, p) in path.points().enumerate() {
        let q = match rotations.as_ref().and_then(|r| r.get(index)) {
            Some(rotation) => space
                .from_space_oriented(p, rotation, &seed)
                .map_err(|source| ReplayError::Orientation {
                    index,
                    point: p.to_vec(),
                    rotation: Box::new(*rotation),
                    source,
                }),
            None => space
                .from_space(p, &seed)
                .map_err(|source| ReplayError::Ik {
                    index,
                    point: p.to_vec(),
                    source,
                }),
        }?;
        out.push(q);
        seed = q;
    }
    Ok(out)
}

/// The fastest jerk-limited rest-to-rest timing of `waypoints` under the joint limits of
/// `limits` scaled by `speed` (see the module documentation), sampled every `period`. The
/// first point is `waypoints[0]` and the last the last waypoint, exactly, both at zero
/// velocity. It knows no kinematics, so it does not keep [`TimingLimits::tool_speed`]: a
/// trajectory for the arm comes from [`time_scale_on`].
pub fn time_scale(
    waypoints: &[Joints],
    limits: &TimingLimits,
    period: Duration,
    speed: f64,
) -> Result<Trajectory, ReplayError> {
    time_scale_with(None, waypoints, limits, period, speed)
}

/// [`time_scale`] that also keeps the tool of `model` within [`TimingLimits::tool_speed`],
/// slowing the profile where the tool would be faster (see the module documentation), and
/// checks every segment of the result by forward kinematics.
pub fn time_scale_on(
    model: &ArmModel,
    waypoints: &[Joints],
    limits: &TimingLimits,
    period: Duration,
    speed: f64,
) -> Result<Trajectory, ReplayError> {
    time_scale_with(Some(model), waypoints, limits, period, speed)
}

/// The tool's fastest segment of a trajectory: its speed and when it starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolSpeed {
    /// m/s: the tool's displacement between two consecutive setpoints over the period.
    pub peak: f64,
    /// Time of the segment's first setpoint.
    pub at: Duration,
}

/// The tool's peak Cartesian speed along `trajectory` on `model`, segment by segment
/// (forward kinematics of consecutive setpoints), what a replay's confirmation shows.
pub fn peak_tool_speed(model: &ArmModel, trajectory: &Trajectory) -> ToolSpeed {
    peak_of(model, trajectory.points(), trajectory.period())
}

fn peak_of(model: &ArmModel, points: &[TrajectoryPoint], period: Duration) -> ToolSpeed {
    let dt = period.as_secs_f64();
    let mut best = ToolSpeed {
        peak: 0.0,
        at: Duration::ZERO,
    };
    let mut previous = points.first().map(|p| model.tool_position(&p.position));
    for (k, p) in points.iter().enumerate().skip(1) {
        let here = model.tool_position(&p.position);
        if let Some(before) = previous {
            let v = (here - before).norm() / dt;
            if v > best.peak {
                best = ToolSpeed {
                    peak: v,
                    at: period * (k as u32 - 1),
                };
            }
        }
        previous = Some(here);
    }
    best
}

fn time_scale_with(
    model: Option<&ArmModel>,
    waypoints: &[Joints],
    limits: &TimingLimits,
    period: Duration,
    speed: f64,
) -> Result<Trajectory, ReplayError> {
    limits.check()?;
    if !(speed > 0.0 && speed <= 1.0) {
        return Err(ReplayError::BadSpeed(speed));
    }
    let Some(first) = waypoints.first() else {
        return Err(ReplayError::EmptyPath);
    };
    if period.is_zero() {
        return Err(TrajectoryError::ZeroPeriod { period }.into());
    }
    let profile = Profile::new(waypoints);
    if profile.lengths.is_empty() {
        return Ok(Trajectory::new(
            period,
            vec![TrajectoryPoint {
                position: *first,
                velocity: Joints::zeros(),
            }],
        )?);
    }
    let target = limits.at_speed(speed);
    let mut scale = speed;
    let mut worst = None;
    // Per piece: metres of tool travel per radian of joint path.
    let tool_per_rad = model.map(|m| profile.tool_per_rad(m));
    let mut tool_cap = limits.tool_speed;
    let mut tool_worst = None;
    for _ in 0..=RETRIES {
        let caps = tool_per_rad.as_deref().map(|r| (r, tool_cap));
        let points = profile.sample(&limits.at_speed(scale), caps, period)?;
        let check = check_limits(&points, &target, period);
        let tool = model
            .map(|m| peak_of(m, &points, period))
            .filter(|t| t.peak > limits.tool_speed * (1.0 + 1e-9));
        let joints_ok = check.ratio <= 1.0 + 1e-9;
        if joints_ok && tool.is_none() {
            return Ok(Trajectory::new(period, points)?);
        }
        if !joints_ok {
            // Velocity scales with the speed, acceleration with its square.
            let factor = if check.what == "velocity" {
                1.0 / check.ratio
            } else {
                1.0 / check.ratio.sqrt()
            };
            scale *= 0.99 * factor;
            worst = Some(check);
        } else {
            worst = None;
        }
        if let Some(t) = tool {
            tool_cap *= 0.99 * limits.tool_speed / t.peak;
        }
        tool_worst = tool;
    }
    if let (Some(t), None) = (tool_worst, worst) {
        return Err(ReplayError::ToolSpeedUnmet {
            peak: t.peak,
            at: t.at,
            limit: limits.tool_speed,
        });
    }
    let check = worst.unwrap_or(LimitCheck {
        joint: 0,
        what: "velocity",
        ratio: f64::INFINITY,
    });
    Err(ReplayError::LimitUnmet {
        joint: check.joint + 1,
        what: check.what,
        ratio: check.ratio,
    })
}

/// The joint polyline split into short pieces, with each piece's speed and acceleration bound
/// as a fraction of the limits (the direction's share of each joint).
struct Profile {
    knots: Vec<Joints>,
    lengths: Vec<f64>,
    /// Per piece: its unit direction in joint space.
    directions: Vec<Joints>,
    /// Per piece: the length of the waypoint segment it is part of.
    segments: Vec<f64>,
}

impl Profile {
    fn new(waypoints: &[Joints]) -> Profile {
        let mut knots: Vec<Joints> = waypoints.first().copied().into_iter().collect();
        let mut lengths = Vec::new();
        let mut directions = Vec::new();
        let mut segments = Vec::new();
        for q in waypoints.iter().skip(1) {
            let Some(last) = knots.last().copied() else {
                break;
            };
            let d = q - last;
            let len = d.norm();
            if len < 1e-12 {
                continue;
            }
            // Long segments are split so the speed profile can rise and fall inside them (the
            // passes set speeds at knots only).
            let pieces = (len / MAX_KNOT_SPACING).ceil().max(1.0) as usize;
            for p in 1..=pieces {
                knots.push(last + d * (p as f64 / pieces as f64));
                lengths.push(len / pieces as f64);
                directions.push(d / len);
                segments.push(len);
            }
        }
        Profile {
            knots,
            lengths,
            directions,
            segments,
        }
    }

    /// Per piece, the tool's displacement (forward kinematics of its two knots) over the
    /// piece's joint-space length, m/rad.
    fn tool_per_rad(&self, model: &ArmModel) -> Vec<f64> {
        let tool: Vec<_> = self.knots.iter().map(|q| model.tool_position(q)).collect();
        tool.windows(2)
            .zip(&self.lengths)
            .map(|(w, len)| (w[1] - w[0]).norm() / len)
            .collect()
    }

    /// Stage 1 sampled every `period`, then stage 2 (the two moving averages). `tool`, when
    /// given, is each piece's [`Profile::tool_per_rad`] and the tool speed it must keep to.
    fn sample(
        &self,
        limits: &TimingLimits,
        tool: Option<(&[f64], f64)>,
        period: Duration,
    ) -> Result<Vec<TrajectoryPoint>, ReplayError> {
        let n = self.knots.len();
        let (vmax, amax): (Vec<f64>, Vec<f64>) = self
            .directions
            .iter()
            .enumerate()
            .map(|(k, u)| {
                let mut v = f64::INFINITY;
                let mut a = f64::INFINITY;
                for i in 0..MANFRED_DOF {
                    let ui = u[i].abs();
                    if ui > 0.0 {
                        v = v.min(limits.velocity[i] / ui);
                        a = a.min(limits.acceleration[i] / ui);
                    }
                }
                if let Some((ratios, cap)) = tool
                    && let Some(&r) = ratios.get(k)
                    && r > 0.0
                {
                    v = v.min(cap / r);
                }
                (v, a)
            })
            .unzip();
        let dt = period.as_secs_f64();
        let jerk_time = limits.jerk_time().as_secs_f64();
        let m1 = ((jerk_time / dt).ceil() as usize).max(1);
        let m2 = ((0.5 * jerk_time / dt).ceil() as usize).max(1);
        // Speed at each knot: bounded by both adjacent pieces and by the corner there, 0 at
        // the ends.
        let mut v = vec![0.0; n];
        for k in 1..n - 1 {
            v[k] = vmax[k - 1]
                .min(vmax[k])
                .min(self.corner_speed(k, limits, m1 as f64 * dt));
        }
        for k in 0..n - 1 {
            v[k + 1] = v[k + 1].min((v[k] * v[k] + 2.0 * amax[k] * self.lengths[k]).sqrt());
        }
        for k in (0..n - 1).rev() {
            v[k] = v[k].min((v[k + 1] * v[k + 1] + 2.0 * amax[k] * self.lengths[k]).sqrt());
        }
        let mut t0 = vec![0.0; n];
        for k in 0..n - 1 {
            t0[k + 1] = t0[k] + 2.0 * self.lengths[k] / (v[k] + v[k + 1]);
        }
        let total = t0[n - 1];
        let samples = (total / dt).ceil() + (m1 + m2) as f64;
        if !(samples.is_finite() && samples < MAX_POINTS as f64) {
            return Err(ReplayError::TooLong {
                points: if samples.is_finite() {
                    samples as usize
                } else {
                    usize::MAX
                },
                max: MAX_POINTS,
            });
        }
        let raw_len = (total / dt).ceil() as usize + 1;
        // Positions relative to the start keep the running sums of the averages small.
        let origin = self.knots[0];
        let mut position = Vec::with_capacity(raw_len);
        let mut velocity = Vec::with_capacity(raw_len);
        let mut k = 0;
        for j in 0..raw_len {
            let t = (j as f64 * dt).min(total);
            while k + 1 < n - 1 && t >= t0[k + 1] {
                k += 1;
            }
            let tau = (t - t0[k]).max(0.0);
            let len = self.lengths[k];
            let acc = (v[k + 1] * v[k + 1] - v[k] * v[k]) / (2.0 * len);
            let s = (v[k] * tau + 0.5 * acc * tau * tau).clamp(0.0, len);
            let u = self.directions[k];
            if j + 1 == raw_len {
                position.push(self.knots[n - 1] - origin);
                velocity.push(Joints::zeros());
            } else {
                position.push(self.knots[k] - origin + u * s);
                velocity.push(u * (v[k] + acc * tau).max(0.0));
            }
        }
        let position = moving_average(&moving_average(&position, m1), m2);
        let velocity = moving_average(&moving_average(&velocity, m1), m2);
        let last = position.len() - 1;
        Ok(position
            .iter()
            .zip(&velocity)
            .enumerate()
            .map(|(j, (p, v))| {
                if j == 0 {
                    TrajectoryPoint {
                        position: origin,
                        velocity: Joints::zeros(),
                    }
                } else if j == last {
                    TrajectoryPoint {
                        position: self.knots[n - 1],
                        velocity: Joints::zeros(),
                    }
                } else {
                    TrajectoryPoint {
                        position: origin + p,
                        velocity: *v,
                    }
                }
            })
            .collect())
    }
}

impl Profile {
    /// The fastest speed through knot `k` at which its corner costs each joint at most half its
    /// acceleration limit once averaged over `window` (the first moving average): the
    /// direction change `du` makes the velocity jump by `v |du_i|`, which the average spreads
    /// over the window, `v |du_i| / window`; where corners come closer than `v window` their
    /// jumps add up, `v² |du_i| / spacing` (the centripetal acceleration of the curve).
    fn corner_speed(&self, k: usize, limits: &TimingLimits, window: f64) -> f64 {
        let du = self.directions[k] - self.directions[k - 1];
        let spacing = 0.5 * (self.segments[k - 1] + self.segments[k]);
        let mut cap = f64::INFINITY;
        for i in 0..MANFRED_DOF {
            let turn = du[i].abs();
            if turn > 1e-12 {
                let budget = 0.5 * limits.acceleration[i];
                cap = cap
                    .min(budget * window / turn)
                    .min((budget * spacing / turn).sqrt());
            }
        }
        cap
    }
}

/// The causal moving average of `x` over `m` samples, with `x` held at its first value before
/// it starts and at its last after it ends: `m - 1` samples longer than `x`.
fn moving_average(x: &[Joints], m: usize) -> Vec<Joints> {
    let (Some(first), Some(last)) = (x.first(), x.last()) else {
        return Vec::new();
    };
    if m <= 1 {
        return x.to_vec();
    }
    let at = |j: isize| -> Joints {
        if j < 0 {
            *first
        } else {
            x.get(j as usize).copied().unwrap_or(*last)
        }
    };
    let len = x.len() + m - 1;
    let mut out = Vec::with_capacity(len);
    let mut sum = *first * m as f64;
    let scale = 1.0 / m as f64;
    for j in 0..len as isize {
        sum += at(j) - at(j - m as isize);
        out.push(sum * scale);
    }
    out
}

/// The worst excess of a sampled trajectory over its velocity or acceleration limit.
#[derive(Debug, Clone, Copy)]
struct LimitCheck {
    joint: usize,
    what: &'static str,
    ratio: f64,
}

fn check_limits(points: &[TrajectoryPoint], limits: &TimingLimits, period: Duration) -> LimitCheck {
    let dt = period.as_secs_f64();
    let mut worst = LimitCheck {
        joint: 0,
        what: "velocity",
        ratio: 0.0,
    };
    for pair in points.windows(2) {
        for i in 0..MANFRED_DOF {
            let r = (pair[1].position[i] - pair[0].position[i]).abs() / (dt * limits.velocity[i]);
            if r > worst.ratio {
                worst = LimitCheck {
                    joint: i,
                    what: "velocity",
                    ratio: r,
                };
            }
        }
    }
    for trio in points.windows(3) {
        for i in 0..MANFRED_DOF {
            let a = trio[2].position[i] - 2.0 * trio[1].position[i] + trio[0].position[i];
            let r = a.abs() / (dt * dt * limits.acceleration[i]);
            if r > worst.ratio {
                worst = LimitCheck {
                    joint: i,
                    what: "acceleration",
                    ratio: r,
                };
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> TimingLimits {
        TimingLimits {
            velocity: Joints::from_element(1.0),
            acceleration: Joints::from_element(2.0),
            jerk: Joints::from_element(20.0),
            tool_speed: f64::INFINITY,
        }
    }

    const T: Duration = Duration::from_millis(4);

    fn dt() -> f64 {
        T.as_secs_f64()
    }

    /// Velocity, acceleration and jerk of joint `i` by finite differences of the samples.
    fn differences(traj: &Trajectory, i: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        // The arm rests at the first point before and at the last point after: the drives see
        // the jump in acceleration where a trajectory starts or ends moving.
        let pts = traj.points();
        let rest = |p: &TrajectoryPoint| std::iter::repeat_n(p.position[i], 3);
        let q: Vec<f64> = rest(traj.first())
            .chain(pts.iter().map(|p| p.position[i]))
            .chain(rest(traj.last()))
            .collect();
        let d = |x: &[f64]| -> Vec<f64> { x.windows(2).map(|w| (w[1] - w[0]) / dt()).collect() };
        let v = d(&q);
        let a = d(&v);
        let j = d(&a);
        (v, a, j)
    }

    fn straight(rad: f64, joint: usize) -> Vec<Joints> {
        (0..=200)
            .map(|k| {
                let mut q = Joints::zeros();
                q[joint] = rad * k as f64 / 200.0;
                q
            })
            .collect()
    }

    #[test]
    fn a_long_straight_move_cruises_at_the_limit_and_ramps_at_the_jerk_limit() {
        // 2 rad on q1: the trapezoid takes 2.5 s (0.5 s up, 1.5 s cruise, 0.5 s down); the
        // averages (T1 = 2 * 2 / 20 = 0.2 s, T2 = 0.1 s) add 0.3 s.
        let traj = time_scale(&straight(2.0, 0), &limits(), T, 1.0).unwrap();
        let secs = traj.duration().as_secs_f64();
        assert!((secs - 2.8).abs() < 0.02, "{secs}");
        let (v, a, j) = differences(&traj, 0);
        let vpeak = v.iter().copied().fold(0.0, f64::max);
        assert!(vpeak <= 1.0 + 1e-9 && vpeak > 0.99, "velocity peak {vpeak}");
        let apeak = a.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(
            apeak <= 2.0 + 1e-6 && apeak > 1.95,
            "acceleration peak {apeak}"
        );
        // The acceleration swings from +2 to -2 nowhere here: the jerk stays at half its limit.
        let jpeak = j.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(jpeak <= 10.0 * 1.01 && jpeak > 9.0, "jerk peak {jpeak}");
        assert_eq!(traj.last().position[0], 2.0);
        assert_eq!(traj.first().position, Joints::zeros());
        assert_eq!(traj.first().velocity, Joints::zeros());
        assert_eq!(traj.last().velocity, Joints::zeros());
    }

    #[test]
    fn a_short_move_that_never_cruises_keeps_the_jerk_within_its_limit() {
        // 0.1 rad: accelerate then decelerate at once, the acceleration swings by 2 amax.
        let traj = time_scale(&straight(0.1, 2), &limits(), T, 1.0).unwrap();
        let (v, a, j) = differences(&traj, 2);
        assert!(v.iter().all(|x| x.abs() <= 1.0 + 1e-9));
        assert!(a.iter().all(|x| x.abs() <= 2.0 + 1e-6));
        let jpeak = j.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(jpeak <= 20.0 * 1.01, "jerk peak {jpeak}");
        assert!(jpeak > 12.0, "the limit is not far off either: {jpeak}");
        assert!((traj.last().position[2] - 0.1).abs() < 1e-15);
    }

    #[test]
    fn the_speed_override_stretches_time() {
        let mut end = Joints::zeros();
        end[2] = 1.0;
        let full = time_scale(&[Joints::zeros(), end], &limits(), T, 1.0).unwrap();
        let half = time_scale(&[Joints::zeros(), end], &limits(), T, 0.5).unwrap();
        let ratio = half.duration().as_secs_f64() / full.duration().as_secs_f64();
        assert!((ratio - 2.0).abs() < 0.01, "{ratio}");
        assert!(matches!(
            time_scale(&[end], &limits(), T, 1.5),
            Err(ReplayError::BadSpeed(_))
        ));
    }

    #[test]
    fn the_slowest_joint_sets_the_pace() {
        let mut l = limits();
        l.velocity[4] = 0.1;
        let mut end = Joints::zeros();
        end[0] = 1.0;
        end[4] = 1.0;
        let traj = time_scale(&[Joints::zeros(), end], &l, T, 1.0).unwrap();
        for pair in traj.points().windows(2) {
            let v = (pair[1].position[4] - pair[0].position[4]) / dt();
            assert!(v <= 0.1 + 1e-9, "{v}");
        }
        assert!(traj.duration().as_secs_f64() > 10.0);
    }

    #[test]
    fn bad_limits_are_named() {
        let mut l = limits();
        l.acceleration[3] = 0.0;
        let err = time_scale(&[Joints::zeros()], &l, T, 1.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "q4: acceleration limit 0 must be positive and finite"
        );
        let mut l = limits();
        l.jerk[5] = f64::NAN;
        let err = time_scale(&[Joints::zeros()], &l, T, 1.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "q6: jerk limit NaN must be positive and finite"
        );
    }

    fn manfred() -> (arm_model::ArmConfig, ArmModel) {
        let config = arm_model::ArmConfig::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/arm/manfred.toml"
        ))
        .unwrap();
        let model = ArmModel::from_config(&config).unwrap();
        (config, model)
    }

    /// A quarter circle of 0.12 m radius in the arm's XZ plane from the tool's position at
    /// `q0`, in 1 mm steps, as gradient descent would give it.
    fn arc_from(model: &ArmModel, q0: &Joints) -> Path {
        let p0 = model.tool_position(q0);
        let axes = ["x", "z"].map(|n| crate::space::Axis {
            name: n.to_owned(),
            unit: crate::space::Unit::Metre,
        });
        let mut path = Path::new(axes.to_vec());
        let r = 0.12;
        let steps = (0.5 * std::f64::consts::PI * r / 0.001).ceil() as usize;
        for k in 0..=steps {
            let phi = 0.5 * std::f64::consts::PI * k as f64 / steps as f64;
            // Centre at (x0 + r, z0): start at the tool, sweep forward and up.
            let x = p0.x + r - r * phi.cos();
            let z = p0.z + r * phi.sin();
            path.push(&[x, z], (steps - k) as f64);
        }
        path
    }

    #[test]
    fn a_path_with_orientations_turns_the_tool_within_the_joint_limits() {
        use nalgebra::{UnitQuaternion, Vector3};
        let (config, model) = manfred();
        let start = config.home_position().unwrap();
        let mut path = arc_from(&model, &start);
        let home = model.tool_pose(&start).rotation;
        let turn = |s: f64| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.5 * s) * home;
        let n = path.len();
        path.set_orientations(Some(
            (0..n).map(|k| turn(k as f64 / (n - 1) as f64)).collect(),
        ));
        let columns = ["x".to_owned(), "z".to_owned()];
        let waypoints = joint_path(&model, &columns, &path, &start).unwrap();
        assert_eq!(waypoints[0], start);
        for (k, q) in waypoints.iter().enumerate().skip(1) {
            model.check_limits(q).unwrap();
            let pose = model.tool_pose(q);
            // The arc is evenly stepped, so progress is the point's index over the count.
            let want = turn((k - 1) as f64 / (n - 1) as f64);
            assert!(pose.rotation.angle_to(&want) < 1e-6, "point {}", k - 1);
        }
    }

    #[test]
    fn an_ik_path_is_timed_within_the_limits_with_no_jerk_spike_at_the_ends() {
        let (config, model) = manfred();
        let start = config.home_position().unwrap();
        let path = arc_from(&model, &start);
        let columns = ["x".to_owned(), "z".to_owned()];
        let waypoints = joint_path(&model, &columns, &path, &start).unwrap();
        let limits = TimingLimits::from_config(&config).unwrap();
        let traj = time_scale(&waypoints, &limits, T, 1.0).unwrap();

        // Starts exactly at the arm's configuration, ends exactly at the IK of the last point.
        assert_eq!(traj.first().position, start);
        assert_eq!(traj.last().position, *waypoints.last().unwrap());
        let end = model.tool_position(&traj.last().position);
        let goal = path.last().unwrap();
        assert!(
            (end.x - goal[0]).hypot(end.z - goal[1]) < 1e-4,
            "{end:?} vs {goal:?}"
        );

        let ramp = (0.3 / dt()) as usize; // the first and last 0.3 s
        let mut moving = 0;
        for i in 0..MANFRED_DOF {
            let (v, a, j) = differences(&traj, i);
            let (vmax, amax, jmax) = (limits.velocity[i], limits.acceleration[i], limits.jerk[i]);
            for (k, x) in v.iter().enumerate() {
                assert!(x.abs() <= vmax * (1.0 + 1e-9), "q{}: v {x} at {k}", i + 1);
            }
            for (k, x) in a.iter().enumerate() {
                assert!(x.abs() <= amax * (1.0 + 1e-9), "q{}: a {x} at {k}", i + 1);
            }
            let ends = j[..ramp].iter().chain(&j[j.len() - ramp..]);
            let jend = ends.map(|x| x.abs()).fold(0.0, f64::max);
            let jall = j.iter().map(|x| x.abs()).fold(0.0, f64::max);
            println!(
                "q{}: jerk peak {jall:.2} overall, {jend:.2} at the ends",
                i + 1
            );
            assert!(jend <= jmax * 1.02, "q{}: jerk {jend} at the ends", i + 1);
            assert!(jall <= jmax * 1.05, "q{}: jerk {jall}", i + 1);
            if (waypoints.last().unwrap()[i] - start[i]).abs() > 0.05 {
                moving += 1;
                // The ramp is really used: the first sample's jerk is far below the limit.
                assert!(j[0].abs() < 0.1 * jmax, "q{}: first jerk {}", i + 1, j[0]);
            }
        }
        assert!(moving >= 2, "the arc moves at least two joints");

        // The smoothed motion stays on the planned path: the tool within 0.5 mm of the arc.
        let mut worst: f64 = 0.0;
        for p in traj.points() {
            let t = model.tool_position(&p.position);
            let d = crate::path::distance_to_polyline(&[t.x, t.z], path.points());
            worst = worst.max(d);
        }
        println!(
            "the tool strays at most {:.3} mm from the path",
            worst * 1e3
        );
        assert!(worst < 1e-3, "the tool strays {worst} m from the path");
    }

    #[test]
    fn a_path_becomes_the_trajectory_of_its_joint_path_on_the_spaces_columns() {
        let (config, model) = manfred();
        let start = config.home_position().unwrap();
        let path = arc_from(&model, &start);
        let limits = TimingLimits::from_config(&config).unwrap();
        let columns = ["x".to_owned(), "z".to_owned()];
        let space = Space::new(&columns, &[-1.0, -1.0], &[1.0, 1.0], &[0.01]).unwrap();
        let traj = trajectory_from_path(&model, &space, &path, &start, &limits, T, 0.5).unwrap();
        let waypoints = joint_path(&model, &columns, &path, &start).unwrap();
        let want = time_scale_on(&model, &waypoints, &limits, T, 0.5).unwrap();
        assert_eq!(traj.len(), want.len());
        assert_eq!(traj.points(), want.points());
        assert_eq!(traj.first().position, start);

        // Its errors are those of the stage that failed: IK, the speed, the path.
        let mut far = Path::new(path.axes().to_vec());
        far.push(&[5.0, 0.1], 1.0);
        far.push(&[5.1, 0.1], 0.0);
        let out = trajectory_from_path(&model, &space, &far, &start, &limits, T, 0.5);
        assert!(
            matches!(out, Err(ReplayError::Ik { index: 0, .. })),
            "{out:?}"
        );
        // With a demonstrated orientation, the error says so and names the point.
        let turned = model.tool_pose(&start).rotation;
        far.set_orientations(Some(vec![turned; 2]));
        let out = trajectory_from_path(&model, &space, &far, &start, &limits, T, 0.5);
        match out {
            Err(e @ ReplayError::Orientation { index: 0, .. }) => assert!(
                e.to_string().starts_with(
                    "path point 0 ([5.0, 0.1]) with the tool turned to its demonstrated orientation (180° about ("
                ),
                "{e}"
            ),
            other => panic!("{other:?}"),
        }
        let fast = trajectory_from_path(&model, &space, &path, &start, &limits, T, 1.5);
        assert!(
            matches!(fast, Err(ReplayError::BadSpeed(s)) if s == 1.5),
            "{fast:?}"
        );
        let empty = Path::new(path.axes().to_vec());
        let none = trajectory_from_path(&model, &space, &empty, &start, &limits, T, 0.5);
        assert!(matches!(none, Err(ReplayError::EmptyPath)), "{none:?}");
    }

    #[test]
    fn the_tool_keeps_to_the_reduced_speed_unless_the_limit_is_raised() {
        let (config, model) = manfred();
        let start = config.home_position().unwrap();
        let path = arc_from(&model, &start);
        let columns = ["x".to_owned(), "z".to_owned()];
        let space = Space::new(&columns, &[-1.0, -1.0], &[1.0, 1.0], &[0.01]).unwrap();
        let reduced = TimingLimits::from_config(&config).unwrap();
        assert_eq!(reduced.tool_speed, arm_model::REDUCED_TOOL_SPEED);
        let timed = |limits: &TimingLimits| {
            let traj = trajectory_from_path(&model, &space, &path, &start, limits, T, 1.0).unwrap();
            let peak = peak_tool_speed(&model, &traj);
            (traj, peak)
        };
        let (slow, at_reduced) = timed(&reduced);
        let fast_limits = TimingLimits {
            tool_speed: 1.0,
            ..reduced
        };
        let (fast, at_raised) = timed(&fast_limits);
        let joints_only = time_scale(
            &joint_path(&model, &columns, &path, &start).unwrap(),
            &reduced,
            T,
            1.0,
        )
        .unwrap();
        let unlimited = peak_tool_speed(&model, &joints_only);
        println!(
            "peak tool speed: {:.1} mm/s at the reduced limit ({:.3} s), {:.1} mm/s at 1 m/s ({:.3} s), {:.1} mm/s under the joint limits only",
            at_reduced.peak * 1e3,
            slow.duration().as_secs_f64(),
            at_raised.peak * 1e3,
            fast.duration().as_secs_f64(),
            unlimited.peak * 1e3
        );
        // Without the Cartesian limit the joints alone would take the tool past 250 mm/s.
        assert!(unlimited.peak > 0.3, "{unlimited:?}");
        assert!(at_reduced.peak <= 0.25 * (1.0 + 1e-9), "{at_reduced:?}");
        // The limit is used, not just kept far below.
        assert!(at_reduced.peak > 0.2, "{at_reduced:?}");
        assert!(at_raised.peak > 0.3, "{at_raised:?}");
        assert!(slow.duration() > fast.duration());
        // Both still end where the path does and keep the joint limits.
        assert_eq!(slow.last().position, fast.last().position);
        let check = check_limits(slow.points(), &reduced, T);
        assert!(check.ratio <= 1.0 + 1e-9, "{check:?}");

        // A limit no trajectory can meet is refused, naming the speeds.
        let absurd = TimingLimits {
            tool_speed: 0.0,
            ..reduced
        };
        let err = trajectory_from_path(&model, &space, &path, &start, &absurd, T, 1.0).unwrap_err();
        assert_eq!(err.to_string(), "tool speed limit 0 m/s must be positive");
    }

    #[test]
    fn the_refusal_of_a_tool_speed_names_the_speeds_and_when() {
        let err = ReplayError::ToolSpeedUnmet {
            peak: 0.3123,
            at: Duration::from_millis(1200),
            limit: 0.25,
        };
        assert_eq!(
            err.to_string(),
            "the tool would move at 312 mm/s at t = 1.200 s, above its limit of 250 mm/s, after slowing down"
        );
    }

    #[test]
    fn without_the_averages_the_ends_would_jerk() {
        // What the test above guards against: the bare trapezoid (a tiny jerk time) starts
        // with the full acceleration within one sample, a jerk of amax / dt.
        let mut l = limits();
        l.jerk = Joints::from_element(1e6);
        let traj = time_scale(&straight(2.0, 0), &l, T, 1.0).unwrap();
        let (_, _, j) = differences(&traj, 0);
        let jend = j[..10].iter().map(|x| x.abs()).fold(0.0, f64::max);
        // amax / (2 dt) = 250 rad/s³ (the first step is half a step of acceleration),
        // against the 10 rad/s³ of the averaged profile's ends.
        assert!(jend > 200.0, "{jend}");
    }

    #[test]
    fn a_single_waypoint_is_a_single_setpoint() {
        let traj = time_scale(&[Joints::from_element(0.3)], &limits(), T, 1.0).unwrap();
        assert_eq!(traj.len(), 1);
        assert_eq!(traj.first().position, Joints::from_element(0.3));
    }

    #[test]
    fn a_start_outside_the_limits_is_named_as_the_start_not_as_a_path_point() {
        let (config, model) = manfred();
        let mut start = config.home_position().unwrap();
        let path = arc_from(&model, &start);
        let upper = model.limits()[2].upper;
        start[2] = upper + 0.5;
        let columns = ["x".to_owned(), "z".to_owned()];
        let err = joint_path(&model, &columns, &path, &start).unwrap_err();
        let ReplayError::StartOutsideLimits { source } = &err else {
            panic!("{err:?}");
        };
        assert_eq!(source.joint, model.joint_names()[2]);
        assert_eq!(source.value, upper + 0.5);
        assert_eq!(source.upper, upper);
        assert!(
            err.to_string().starts_with(&format!(
                "the start configuration is outside the arm's limits: joint `{}` at {} rad",
                model.joint_names()[2],
                upper + 0.5
            )),
            "{err}"
        );
        // Columns the arm has no coordinate for are the columns' fault, not point 0's either.
        let start = config.home_position().unwrap();
        let err = joint_path(&model, &["x".to_owned(), "w".to_owned()], &path, &start).unwrap_err();
        assert!(
            matches!(&err, ReplayError::Columns { columns, source: ArmCoordinatesError::UnknownColumn { column, .. } }
                if columns == &["x", "w"] && column == "w"),
            "{err:?}"
        );
    }

    #[test]
    fn a_joint_the_arm_config_does_not_list_is_an_error_not_a_guess() {
        let (config, _) = manfred();
        let limits = TimingLimits::from_config(&config).unwrap();
        assert_eq!(limits.velocity[5], config.joints[5].velocity_max);
        assert_eq!(limits.acceleration[0], config.joints[0].acceleration_max);

        let mut short = config.clone();
        short.joints.truncate(4);
        let err = TimingLimits::from_config(&short).unwrap_err();
        assert!(
            matches!(err, ReplayError::MissingJoint { joint: 5, .. }),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            format!(
                "{}: joints: joint 5 (q5) is not listed; timing needs its velocity_max and acceleration_max",
                config.source().display()
            )
        );

        let mut long = config.clone();
        let mut extra = config.joints[5].clone();
        extra.name = "gripper_joint".to_owned();
        long.joints.push(extra);
        let err = TimingLimits::from_config(&long).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!(
                "{}: joints: `gripper_joint` is joint 7 but the arm has 6 joints",
                config.source().display()
            )
        );
    }
}
