//! The arm's bus and drive settings (`config/arm/*.toml`): which URDF and tool frame, the CAN
//! bus and heartbeat timing, per joint the drive's node id, encoder and torque scaling, limits
//! and friction, and the defaults of teach mode and the recorder. Loading checks everything and
//! names the file, line and field of the first problem.
//!
//! Quantities are SI (rad, rad/s, N m, s); the scale factors the CANopen backend and the
//! simulator need to talk in increments and per-mille are given here as data and used only there.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Deserializer};
use toml::de::{DeTable, DeValue};

use nalgebra::Vector3;

use crate::description::{ChainDescription, UrdfError};
use crate::dynamics::{Dynamics, Payload};
use crate::homing::{Encoder, HomingConfig};
use crate::{JointLimits, JointVector, MANFRED_DOF};

/// A config that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file itself cannot be read (missing, not a regular file, over
    /// [`fileio::ReadLimit::TEXT`], not UTF-8); the message names the path.
    #[error("{source}")]
    Read {
        /// The config file, as given to [`ArmConfig::load`].
        path: PathBuf,
        /// What the input policy or the OS said.
        source: fileio::InputFileError,
    },
    /// A value is missing, malformed or out of range. `field` is a path like
    /// `joints[2].node_id`.
    #[error("{}:{line}: {field}: {message}", path.display())]
    Invalid {
        /// The config file.
        path: PathBuf,
        /// 1-based line of the offending value; a missing field is reported at the line of
        /// its table.
        line: usize,
        /// Dotted path of the field, `(document)` when the TOML parser names none.
        field: String,
        /// What is wrong, as the end of a sentence about `field`.
        message: String,
    },
    /// The URDF the config names cannot be read or is not a usable arm; `field` is `urdf`, or
    /// `tool_frame` when the chain to the tool frame is what fails.
    #[error("{}:{line}: {field}: {source}", path.display())]
    Urdf {
        /// The config file (the URDF's own path is in `source`).
        path: PathBuf,
        /// 1-based line of the `urdf` or `tool_frame` key in the config file.
        line: usize,
        /// `urdf` or `tool_frame`.
        field: &'static str,
        /// What is wrong with the URDF or its chain.
        #[source]
        source: Box<UrdfError>,
    },
}

/// Everything about one arm that is not in its URDF.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// The URDF, relative to the config file (absolute paths are taken as they are).
    pub urdf: PathBuf,
    /// URDF link whose frame is the tool (end-effector) frame.
    #[serde(default = "default_tool_frame")]
    pub tool_frame: String,
    /// A safe configuration inside the limits, rad: where the simulator starts and what a task
    /// space holds fixed by default.
    pub home: Vec<f64>,
    /// The `[bus]` table: interface, bit rate, SYNC rate.
    pub bus: BusConfig,
    /// The `[heartbeat]` table: producer and consumer times on both sides.
    pub heartbeat: HeartbeatConfig,
    /// The `[teach]` table: what the driver adds to gravity compensation in teach mode.
    pub teach: TeachConfig,
    /// The `[recorder]` table.
    pub recorder: RecorderConfig,
    /// The `[safety]` table: limits a replay keeps to (absent: the reduced-speed defaults).
    #[serde(default)]
    pub safety: SafetyConfig,
    /// The `[payload]` table: the load the tool carries, as the driver's g(q) counts it
    /// (absent: none).
    #[serde(default)]
    pub payload: Option<PayloadConfig>,
    /// The `[push]` table: when a replay yields to a person pushing the tool (absent: the
    /// defaults of [`PushConfig`]).
    #[serde(default)]
    pub push: PushConfig,
    /// The drives, root to tool, in the URDF's joint order.
    pub joints: Vec<JointConfig>,
    #[serde(skip)]
    source: PathBuf,
    /// The URDF's chain as checked at load, so the model is built from what was checked
    /// (and from the text given to [`ArmConfig::from_texts`], with no file to read).
    #[serde(skip)]
    chain: Option<ChainDescription>,
}

/// The tool's Cartesian speed limit a replay keeps to by default, m/s: the reduced speed of
/// ISO 10218-1 (250 mm/s), at which a person beside the arm can step aside.
pub const REDUCED_TOOL_SPEED: f64 = 0.25;

/// What a replay must keep to (`[safety]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// The tool's largest Cartesian speed in a replay, m/s; [`REDUCED_TOOL_SPEED`] unless the
    /// file says otherwise, so a faster arm is always someone's explicit choice.
    #[serde(default = "default_tool_speed")]
    pub tool_speed_max: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            tool_speed_max: REDUCED_TOOL_SPEED,
        }
    }
}

fn default_tool_speed() -> f64 {
    REDUCED_TOOL_SPEED
}

/// The load the tool carries (`[payload]`), a point mass: what the driver adds to the arm's
/// gravity torque g(q) in every mode, and what the simulated arm carries unless told otherwise.
/// The pendant can change it at run time (`ArmCommand::SetPayload`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadConfig {
    /// kg, finite and non-negative.
    pub mass: f64,
    /// Its centre of mass in the tool frame, m (`[x, y, z]`; absent: the tool frame's origin).
    #[serde(default)]
    pub com: [f64; 3],
}

impl PayloadConfig {
    /// The payload as the dynamics take it: a point mass at `com`.
    pub fn payload(&self) -> Payload {
        Payload::point(self.mass, Vector3::from(self.com))
    }
}

/// Farthest a payload's centre of mass may lie from the tool frame, m: beyond it the number
/// is a unit slip (mm for m), not a tool.
pub const PAYLOAD_COM_MAX: f64 = 1.0;

/// Most control cycles `[push] time` may span (0.25 s at the shipped 250 Hz): the driver
/// keeps that many estimates in a fixed ring, and a person's push is told well within it.
pub const PUSH_TIME_MAX_CYCLES: usize = 62;

/// When a tracking arm yields to a push (`[push]`): the driver estimates each joint's
/// external torque (a momentum observer: the measured torque against the arm model's
/// dynamics and the modelled friction) and, when one stays above its `torque` for `time`,
/// stops streaming, lets the arm give way under gravity compensation with the teach
/// damping, and ends the track once the arm has rested (every joint slower than
/// `rest_speed` for `rest_time`) or after `max_time`, holding where it was left.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushConfig {
    /// Off: a push is resisted by the drives' position loops as before.
    pub enabled: bool,
    /// Per joint, N m: the external torque estimate above which the arm yields.
    pub torque: Vec<f64>,
    /// How long the estimate must stay above `torque` (a spike is not a push), s.
    #[serde(deserialize_with = "seconds")]
    pub time: Duration,
    /// Every joint slower than this, rad/s, counts as at rest.
    pub rest_speed: f64,
    /// How long the arm must rest before the track ends, s.
    #[serde(deserialize_with = "seconds")]
    pub rest_time: Duration,
    /// The longest the arm yields, s; then it holds where it is.
    #[serde(deserialize_with = "seconds")]
    pub max_time: Duration,
    /// The tool's largest speed while yielding, m/s; faster quick-stops at once. Below it the
    /// teach mode's graded guard of `[safety] tool_speed_max` (250 mm/s unless raised) acts
    /// as in hand guiding: resisted above the limit, stopped well above it or for long.
    pub tool_speed_max: f64,
}

impl Default for PushConfig {
    fn default() -> Self {
        PushConfig {
            enabled: true,
            torque: vec![12.0, 12.0, 8.0, 2.5, 2.5, 2.5],
            time: Duration::from_millis(50),
            rest_speed: 0.02,
            rest_time: Duration::from_millis(300),
            max_time: Duration::from_secs(10),
            tool_speed_max: 1.0,
        }
    }
}

/// The CAN bus the drives sit on (`[bus]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// SocketCAN interface (overridden by `--iface` on the command line).
    #[serde(default = "default_interface")]
    pub interface: String,
    /// bit/s; one of the CiA 301 bit rates.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// SYNC rate, Hz: one setpoint per joint and one reading per joint per cycle.
    pub cycle_rate: f64,
}

/// Heartbeat timing (`[heartbeat]`), both directions: the drives watch the master and the
/// master watches the drives, so either side dying stops the arm.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeartbeatConfig {
    /// The master's heartbeat producer time (seconds in the file): the drives stop when the
    /// host dies.
    #[serde(deserialize_with = "seconds")]
    pub master_producer: Duration,
    /// Consumer time each drive applies to the master's heartbeat (0x1016).
    #[serde(deserialize_with = "seconds")]
    pub master_timeout: Duration,
    /// Each drive's heartbeat producer time (0x1017).
    #[serde(deserialize_with = "seconds")]
    pub drive_producer: Duration,
    /// How long the master waits for a drive's heartbeat before it declares the drive lost.
    #[serde(deserialize_with = "seconds")]
    pub drive_timeout: Duration,
}

/// Teach mode (`[teach]`): the arm floats under gravity compensation, and these settle how it
/// feels in the hand and when it stops floating.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeachConfig {
    /// Viscous damping added in teach mode, per joint, N m s/rad (0 = none): it calms the
    /// floating arm without hiding its weight.
    pub damping: Vec<f64>,
    /// Fraction (0..=1) of the modelled Coulomb friction fed forward in teach mode.
    pub friction_compensation: f64,
    /// The enabling signal must have been refreshed within this time (seconds in the file),
    /// else teach mode falls back to hold.
    #[serde(deserialize_with = "seconds")]
    pub enable_timeout: Duration,
}

/// The demonstration recorder (`[recorder]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderConfig {
    /// Period between recorded samples (seconds in the file), unless the task sets its own.
    #[serde(deserialize_with = "seconds")]
    pub sample_period: Duration,
}

/// One joint's drive.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// The URDF joint this drive moves.
    pub name: String,
    /// CANopen node id, 1..=127.
    pub node_id: u8,
    /// Position increments the drive reports per radian of the joint (encoder increments per
    /// motor revolution x gear ratio / 2 pi).
    pub increments_per_rad: f64,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// Joint torque, N m, that the drive's torque objects call 1000 per mille (the motor's rated
    /// torque, 0x6076, times the gear ratio).
    pub rated_torque: f64,
    /// rad
    pub position_min: f64,
    /// rad
    pub position_max: f64,
    /// rad/s
    pub velocity_max: f64,
    /// rad/s², for timing trajectories.
    pub acceleration_max: f64,
    /// rad/s², the drive's quick-stop ramp (0x6085, written at bring-up); absent, the
    /// joint stops at `acceleration_max`. From speed v the joint stops within v² / (2 a).
    #[serde(default)]
    pub quick_stop_deceleration: Option<f64>,
    /// N m
    pub torque_max: f64,
    /// Largest tolerated |position demand - actual|, rad (0x6065, converted by the backend).
    pub following_error_window: f64,
    /// N m s/rad
    pub viscous_friction: f64,
    /// N m
    pub coulomb_friction: f64,
    /// The encoder the drive reads: `"incremental"` (the default) or `"absolute"`.
    #[serde(default)]
    pub encoder: Encoder,
    /// The `[joints.homing]` table: required for an incremental encoder.
    #[serde(default)]
    pub homing: Option<HomingConfig>,
}

impl JointConfig {
    /// The limits this drive imposes, for the arm model.
    pub fn limits(&self) -> JointLimits {
        JointLimits {
            lower: self.position_min,
            upper: self.position_max,
            velocity: self.velocity_max,
            effort: self.torque_max,
        }
    }

    /// The quick-stop deceleration, rad/s²: `quick_stop_deceleration`, else
    /// `acceleration_max`.
    pub fn quick_stop_deceleration(&self) -> f64 {
        self.quick_stop_deceleration
            .unwrap_or(self.acceleration_max)
    }

    /// The distance, rad, the joint needs to stop from `speed` (rad/s) on its quick-stop
    /// ramp: v² / (2 a).
    pub fn stopping_distance(&self, speed: f64) -> f64 {
        speed * speed / (2.0 * self.quick_stop_deceleration())
    }

    /// Friction torque at joint speed `qd` (rad/s), N m, opposing the motion: viscous plus
    /// Coulomb, the Coulomb part smoothed as `tanh(qd / smoothing)` so that integrators and
    /// feed-forward stay continuous at rest (`smoothing` in rad/s; about 0.01 is typical).
    pub fn friction_torque(&self, qd: f64, smoothing: f64) -> f64 {
        let coulomb = if smoothing > 0.0 {
            (qd / smoothing).tanh()
        } else if qd == 0.0 {
            0.0
        } else {
            qd.signum()
        };
        self.viscous_friction * qd + self.coulomb_friction * coulomb
    }
}

/// The CiA 301 bit rates, bit/s.
pub const CIA_BITRATES: [u32; 8] = [
    10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
];

/// Largest bus load `ArmConfig::load` accepts for the cyclic traffic.
pub const MAX_BUS_LOAD: f64 = 0.9;

fn default_tool_frame() -> String {
    "tool0".to_owned()
}

fn default_interface() -> String {
    "can0".to_owned()
}

fn default_bitrate() -> u32 {
    1_000_000
}

pub(crate) fn seconds<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
    let s = f64::deserialize(d)?;
    Duration::try_from_secs_f64(s).map_err(|_| {
        serde::de::Error::custom(format!(
            "{s} is not a duration: give a non-negative number of seconds"
        ))
    })
}

/// The size bound of an arm description (a few kB in practice).
const ARM_LIMIT: fileio::ReadLimit = fileio::ReadLimit {
    max_bytes: fileio::ReadLimit::TEXT.max_bytes,
    what: "an arm description",
};

impl ArmConfig {
    /// Reads and checks the config at `path`, and the URDF it names.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text =
            fileio::input::read_to_string(path, ARM_LIMIT).map_err(|source| ConfigError::Read {
                path: path.to_owned(),
                source,
            })?;
        Self::from_toml_str(&text, path)
    }

    /// As `load`, from text; `path` names it in errors and anchors the relative `urdf` path.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        Self::parse(text, path, None)
    }

    /// As `load`, from the config's text and its URDF's text, reading no file: for an arm
    /// description compiled into a binary. `path` names the config in errors (the URDF is
    /// named by the config's `urdf` key resolved against it, as if it lay beside it).
    pub fn from_texts(text: &str, path: &Path, urdf_text: &str) -> Result<Self, ConfigError> {
        Self::parse(text, path, Some(urdf_text))
    }

    fn parse(text: &str, path: &Path, urdf_text: Option<&str>) -> Result<Self, ConfigError> {
        let doc = Locator::new(text, path);
        let mut config: Self = toml::from_str(text).map_err(|e| doc.toml_error(&e))?;
        config.source = path.to_owned();
        config.chain = Some(config.validate(&doc, urdf_text)?);
        Ok(config)
    }

    /// The URDF's chain to the tool frame as checked at load; `None` for a config built in
    /// code rather than loaded (then [`crate::ArmModel::from_config`] reads [`Self::urdf_path`]).
    pub fn chain(&self) -> Option<&ChainDescription> {
        self.chain
            .as_ref()
            .filter(|c| c.tool_link == self.tool_frame)
    }

    /// The file this config was read from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// The URDF's path, resolved against the config file's folder.
    pub fn urdf_path(&self) -> PathBuf {
        match self.source.parent() {
            Some(dir) if self.urdf.is_relative() => dir.join(&self.urdf),
            _ => self.urdf.clone(),
        }
    }

    /// `home` as a joint vector, if the arm has `N` joints.
    pub fn home_position<const N: usize>(&self) -> Option<JointVector<N>> {
        (self.home.len() == N).then(|| JointVector::<N>::from_column_slice(&self.home))
    }

    /// One control cycle. [`ArmConfig::load`] checked the rate; a rate set in code to zero,
    /// a negative or a non-finite value gives a zero period instead of a panic, which the
    /// driver refuses.
    pub fn cycle_period(&self) -> Duration {
        Duration::try_from_secs_f64(1.0 / self.bus.cycle_rate).unwrap_or(Duration::ZERO)
    }

    /// Joint names, root to tool.
    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }

    /// Fraction of the bus the cyclic traffic takes: per cycle one SYNC and, per joint, one
    /// 8-byte RPDO and one 8-byte TPDO, at their worst-case stuffed lengths (55 and 135 bits).
    pub fn estimated_bus_load(&self) -> f64 {
        let bits_per_cycle = 55.0 + 2.0 * 135.0 * self.joints.len() as f64;
        self.bus.cycle_rate * bits_per_cycle / f64::from(self.bus.bitrate)
    }

    fn validate(
        &self,
        doc: &Locator<'_>,
        urdf_text: Option<&str>,
    ) -> Result<ChainDescription, ConfigError> {
        use Key::{F, I};
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        let n = self.joints.len();

        let urdf = match urdf_text {
            None => ChainDescription::from_file(&self.urdf_path(), &self.tool_frame),
            Some(text) => ChainDescription::from_str(
                text,
                &self.urdf_path().display().to_string(),
                &self.tool_frame,
            ),
        }
        .map_err(|source| {
            let field = match source {
                UrdfError::UnknownTool { .. }
                | UrdfError::NoJoints { .. }
                | UrdfError::MovingBranch { .. } => "tool_frame",
                _ => "urdf",
            };
            ConfigError::Urdf {
                path: doc.path.to_owned(),
                line: doc.line(&[F(field)]),
                field,
                source: Box::new(source),
            }
        })?;
        let urdf_names: Vec<&str> = urdf.joint_names().collect();
        if n != urdf_names.len() {
            return Err(doc.invalid(
                &[F("joints")],
                format!(
                    "{n} joints listed, {} has {} moving joints from its root to `{}`: {}",
                    self.urdf.display(),
                    urdf_names.len(),
                    self.tool_frame,
                    urdf_names.join(", ")
                ),
            ));
        }

        // Bus.
        if !CIA_BITRATES.contains(&self.bus.bitrate) {
            return Err(doc.invalid(
                &[F("bus"), F("bitrate")],
                format!(
                    "{} bit/s is not a CiA 301 bit rate {CIA_BITRATES:?}",
                    self.bus.bitrate
                ),
            ));
        }
        if !positive(self.bus.cycle_rate) {
            return Err(doc.invalid(
                &[F("bus"), F("cycle_rate")],
                "must be a positive rate in Hz",
            ));
        }
        let load = self.estimated_bus_load();
        if load > MAX_BUS_LOAD {
            return Err(doc.invalid(
                &[F("bus"), F("cycle_rate")],
                format!(
                    "{} Hz with {n} drives needs about {:.0} % of a {} bit/s bus; stay below {:.0} %",
                    self.bus.cycle_rate,
                    load * 100.0,
                    self.bus.bitrate,
                    MAX_BUS_LOAD * 100.0
                ),
            ));
        }

        // Heartbeats: whole milliseconds that fit 0x1016/0x1017 (u16 ms), consumers slower than
        // their producers.
        let hb = &self.heartbeat;
        for (field, d) in [
            ("master_producer", hb.master_producer),
            ("master_timeout", hb.master_timeout),
            ("drive_producer", hb.drive_producer),
            ("drive_timeout", hb.drive_timeout),
        ] {
            let ms = d.as_secs_f64() * 1000.0;
            if ms < 1.0 || ms > f64::from(u16::MAX) || (ms - ms.round()).abs() > 1e-6 {
                return Err(doc.invalid(
                    &[F("heartbeat"), F(field)],
                    format!(
                        "{} s: must be a whole number of milliseconds in 0.001..=65.535 s",
                        d.as_secs_f64()
                    ),
                ));
            }
        }
        for (timeout, producer, t, p) in [
            (
                "master_timeout",
                "master_producer",
                hb.master_timeout,
                hb.master_producer,
            ),
            (
                "drive_timeout",
                "drive_producer",
                hb.drive_timeout,
                hb.drive_producer,
            ),
        ] {
            if t <= p {
                return Err(doc.invalid(
                    &[F("heartbeat"), F(timeout)],
                    format!("must be longer than {producer}, or every heartbeat is late"),
                ));
            }
        }

        if !positive(self.safety.tool_speed_max) {
            return Err(doc.invalid(
                &[F("safety"), F("tool_speed_max")],
                format!(
                    "{}: must be a positive speed in m/s",
                    self.safety.tool_speed_max
                ),
            ));
        }

        let p = &self.push;
        if p.torque.len() != n {
            return Err(doc.invalid(
                &[F("push"), F("torque")],
                format!("{} values for {n} joints", p.torque.len()),
            ));
        }
        if let Some(bad) = p.torque.iter().find(|t| !positive(**t)) {
            return Err(doc.invalid(
                &[F("push"), F("torque")],
                format!("{bad}: each must be a positive torque in N m"),
            ));
        }
        for (field, v, unit) in [
            ("rest_speed", p.rest_speed, "speed in rad/s"),
            ("tool_speed_max", p.tool_speed_max, "speed in m/s"),
        ] {
            if !positive(v) {
                return Err(doc.invalid(
                    &[F("push"), F(field)],
                    format!("{v}: must be a positive {unit}"),
                ));
            }
        }
        for (field, d) in [
            ("time", p.time),
            ("rest_time", p.rest_time),
            ("max_time", p.max_time),
        ] {
            if d.is_zero() {
                return Err(doc.invalid(
                    &[F("push"), F(field)],
                    "must be a positive time in s".to_owned(),
                ));
            }
        }
        let cycles = p.time.as_secs_f64() * self.bus.cycle_rate;
        if cycles > PUSH_TIME_MAX_CYCLES as f64 {
            return Err(doc.invalid(
                &[F("push"), F("time")],
                format!(
                    "{} s is {cycles:.0} control cycles at {} Hz; at most {PUSH_TIME_MAX_CYCLES}",
                    p.time.as_secs_f64(),
                    self.bus.cycle_rate
                ),
            ));
        }

        // Teach and recorder.
        if let Some(p) = &self.payload {
            self.check_payload(doc, p, &urdf)?;
        }
        let t = &self.teach;
        if t.damping.len() != n {
            return Err(doc.invalid(
                &[F("teach"), F("damping")],
                format!("{} values for {n} joints", t.damping.len()),
            ));
        }
        if let Some(i) = t.damping.iter().position(|&d| !non_negative(d)) {
            return Err(doc.invalid(
                &[F("teach"), F("damping"), I(i)],
                "must be a non-negative damping in N m s/rad",
            ));
        }
        if !(0.0..=1.0).contains(&t.friction_compensation) {
            return Err(doc.invalid(
                &[F("teach"), F("friction_compensation")],
                "must be in 0..=1",
            ));
        }
        if t.enable_timeout.is_zero() {
            return Err(doc.invalid(&[F("teach"), F("enable_timeout")], "must be positive"));
        }
        if self.recorder.sample_period < self.cycle_period() {
            return Err(doc.invalid(
                &[F("recorder"), F("sample_period")],
                format!(
                    "{} s is shorter than the control cycle ({} s): there is nothing new to record",
                    self.recorder.sample_period.as_secs_f64(),
                    self.cycle_period().as_secs_f64()
                ),
            ));
        }

        // Joints.
        for (i, j) in self.joints.iter().enumerate() {
            let at = |field: &'static str| [F("joints"), I(i), F(field)];
            let u = &urdf.joints[i];
            if j.name != u.name {
                return Err(doc.invalid(
                    &at("name"),
                    format!(
                        "`{}` is not joint {} of {} (that is `{}`); list the joints root to tool",
                        j.name,
                        i + 1,
                        self.urdf.display(),
                        u.name
                    ),
                ));
            }
            if let Some(k) = self.joints[..i].iter().position(|o| o.node_id == j.node_id) {
                return Err(doc.invalid(
                    &at("node_id"),
                    format!(
                        "{} is already the node id of joints[{k}] (`{}`)",
                        j.node_id, self.joints[k].name
                    ),
                ));
            }
            if !(1..=127).contains(&j.node_id) {
                return Err(doc.invalid(&at("node_id"), format!("{} is not in 1..=127", j.node_id)));
            }
            for (field, v) in [
                ("increments_per_rad", j.increments_per_rad),
                ("gear_ratio", j.gear_ratio),
                ("rated_torque", j.rated_torque),
                ("velocity_max", j.velocity_max),
                ("acceleration_max", j.acceleration_max),
                ("quick_stop_deceleration", j.quick_stop_deceleration()),
                ("torque_max", j.torque_max),
                ("following_error_window", j.following_error_window),
            ] {
                if !positive(v) {
                    return Err(doc.invalid(&at(field), format!("{v}: must be positive")));
                }
            }
            for (field, v) in [
                ("viscous_friction", j.viscous_friction),
                ("coulomb_friction", j.coulomb_friction),
            ] {
                if !non_negative(v) {
                    return Err(doc.invalid(&at(field), format!("{v}: must be non-negative")));
                }
            }
            if !(j.position_min.is_finite() && j.position_max.is_finite())
                || j.position_min >= j.position_max
            {
                return Err(
                    doc.invalid(&at("position_min"), "must be finite and below position_max")
                );
            }
            let l = &u.limits;
            for (field, v, ok, urdf_field, urdf_v) in [
                (
                    "position_min",
                    j.position_min,
                    j.position_min >= l.lower,
                    "lower",
                    l.lower,
                ),
                (
                    "position_max",
                    j.position_max,
                    j.position_max <= l.upper,
                    "upper",
                    l.upper,
                ),
                (
                    "velocity_max",
                    j.velocity_max,
                    j.velocity_max <= l.velocity,
                    "velocity",
                    l.velocity,
                ),
                (
                    "torque_max",
                    j.torque_max,
                    j.torque_max <= l.effort,
                    "effort",
                    l.effort,
                ),
            ] {
                if !ok {
                    return Err(doc.invalid(
                        &at(field),
                        format!("{v} is beyond the URDF's limit {urdf_field} = {urdf_v}"),
                    ));
                }
            }
            if let Err(p) = crate::homing::check(
                j.encoder,
                j.homing.as_ref(),
                j.velocity_max,
                (j.position_min, j.position_max),
            ) {
                let path = if p.field == "homing" {
                    vec![F("joints"), I(i), F("homing")]
                } else {
                    vec![F("joints"), I(i), F("homing"), F(p.field)]
                };
                return Err(doc.invalid(&path, p.message));
            }
        }

        // Home inside the limits.
        if self.home.len() != n {
            return Err(doc.invalid(
                &[F("home")],
                format!("{} values for {n} joints", self.home.len()),
            ));
        }
        for (i, (&h, j)) in self.home.iter().zip(&self.joints).enumerate() {
            if !j.limits().contains(h) {
                return Err(doc.invalid(
                    &[F("home"), I(i)],
                    format!(
                        "{h} rad is outside `{}`'s limits [{}, {}]",
                        j.name, j.position_min, j.position_max
                    ),
                ));
            }
        }
        Ok(urdf)
    }
}

impl ArmConfig {
    /// `[payload]`: finite, non-negative, its centre of mass within [`PAYLOAD_COM_MAX`] of the
    /// tool frame, and (for a six-joint arm) light enough that holding it, at the home pose
    /// and at the zero pose (for a UR-like arm the reach stretched out level), stays within
    /// every joint's `torque_max`.
    fn check_payload(
        &self,
        doc: &Locator<'_>,
        p: &PayloadConfig,
        urdf: &ChainDescription,
    ) -> Result<(), ConfigError> {
        use Key::{F, I};
        if !(p.mass.is_finite() && p.mass >= 0.0) {
            return Err(doc.invalid(
                &[F("payload"), F("mass")],
                format!("{}: must be a finite, non-negative mass in kg", p.mass),
            ));
        }
        if let Some(i) = p.com.iter().position(|c| !c.is_finite()) {
            return Err(doc.invalid(
                &[F("payload"), F("com"), I(i)],
                format!("{}: must be a finite distance in m", p.com[i]),
            ));
        }
        let reach = Vector3::from(p.com).norm();
        if reach > PAYLOAD_COM_MAX {
            return Err(doc.invalid(
                &[F("payload"), F("com")],
                format!(
                    "{reach:.4} m from the tool frame: beyond {PAYLOAD_COM_MAX} m (metres, not mm?)"
                ),
            ));
        }
        if self.joints.len() != MANFRED_DOF || p.mass == 0.0 {
            return Ok(());
        }
        // A chain the dynamics cannot take is reported where the model is built.
        let Ok(mut dynamics) = Dynamics::<MANFRED_DOF>::new(urdf) else {
            return Ok(());
        };
        if dynamics.set_payload(Some(p.payload())).is_err() {
            return Ok(());
        }
        let home =
            JointVector::<MANFRED_DOF>::from_fn(|i, _| self.home.get(i).copied().unwrap_or(0.0));
        for (pose, q) in [("home", home), ("zero", JointVector::zeros())] {
            let tau = dynamics.gravity_torques(&q);
            if let Some(i) = (0..MANFRED_DOF).find(|&i| tau[i].abs() > self.joints[i].torque_max) {
                return Err(doc.invalid(
                    &[F("payload"), F("mass")],
                    format!(
                        "{} kg: holding it at the {pose} pose takes {:.1} N m at `{}`, beyond its torque_max {} N m",
                        p.mass,
                        tau[i].abs(),
                        self.joints[i].name,
                        self.joints[i].torque_max
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// A step in a path to a value: a table key or an array index.
#[derive(Debug, Clone, Copy)]
enum Key {
    F(&'static str),
    I(usize),
}

/// Maps paths like `joints[2].node_id` to lines of the file, through the TOML document's spans.
struct Locator<'t> {
    text: &'t str,
    path: &'t Path,
    doc: Option<toml::Spanned<DeTable<'t>>>,
}

impl<'t> Locator<'t> {
    fn new(text: &'t str, path: &'t Path) -> Self {
        Self {
            text,
            path,
            doc: DeTable::parse(text).ok(),
        }
    }

    /// The line of the value at `path`, or of the deepest part of it that exists (a missing
    /// field is reported at its table).
    fn line(&self, path: &[Key]) -> usize {
        let Some(doc) = &self.doc else { return 1 };
        let mut span = doc.span();
        let mut table = Some(doc.get_ref());
        let mut array: Option<&[toml::Spanned<DeValue<'t>>]> = None;
        for key in path {
            let next = match (key, table, array) {
                (Key::F(name), Some(t), _) => t.get(*name),
                (Key::I(i), _, Some(a)) => a.get(*i),
                _ => None,
            };
            let Some(value) = next else { break };
            span = value.span();
            (table, array) = match value.get_ref() {
                DeValue::Table(t) => (Some(t), None),
                DeValue::Array(a) => (None, Some(&a[..])),
                _ => (None, None),
            };
        }
        fileio::line_at(self.text, span.start)
    }

    fn invalid(&self, path: &[Key], message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.to_owned(),
            line: self.line(path),
            field: field_name(path),
            message: message.into(),
        }
    }

    /// A deserialisation error, with the field recovered from its span.
    fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        let start = e.span().map_or(0, |s| s.start);
        let mut field = self.field_at(start);
        let message = e.message().trim().to_owned();
        // "missing field `x`" points at the table; name the field itself.
        if let Some(missing) = message
            .strip_prefix("missing field `")
            .and_then(|rest| rest.split('`').next())
        {
            field = if field.is_empty() {
                missing.to_owned()
            } else {
                format!("{field}.{missing}")
            };
        }
        ConfigError::Invalid {
            path: self.path.to_owned(),
            line: fileio::line_at(self.text, start),
            field: if field.is_empty() {
                "(document)".to_owned()
            } else {
                field
            },
            message,
        }
    }

    /// The dotted path of the innermost key or value whose span holds `offset`. Tables' spans
    /// cover only their headers, so the whole tree is searched, not just the enclosing spans.
    fn field_at(&self, offset: usize) -> String {
        fn walk(
            value: &DeValue<'_>,
            offset: usize,
            path: &mut Vec<String>,
            best: &mut Vec<String>,
        ) {
            let mut visit = |segment: String, hit: bool, child: &DeValue<'_>| {
                path.push(segment);
                if hit && path.len() > best.len() {
                    best.clone_from(path);
                }
                walk(child, offset, path, best);
                path.pop();
            };
            match value {
                DeValue::Table(t) => {
                    for (k, v) in t.iter() {
                        let hit = k.span().contains(&offset) || v.span().contains(&offset);
                        visit(format!(".{}", k.get_ref()), hit, v.get_ref());
                    }
                }
                DeValue::Array(a) => {
                    for (i, v) in a.iter().enumerate() {
                        visit(format!("[{i}]"), v.span().contains(&offset), v.get_ref());
                    }
                }
                _ => {}
            }
        }
        let Some(doc) = &self.doc else {
            return String::new();
        };
        let mut best = Vec::new();
        let root = DeValue::Table(doc.get_ref().clone());
        walk(&root, offset, &mut Vec::new(), &mut best);
        let joined = best.concat();
        joined.strip_prefix('.').unwrap_or(&joined).to_owned()
    }
}

fn field_name(path: &[Key]) -> String {
    let mut out = String::new();
    for key in path {
        match key {
            Key::F(name) if out.is_empty() => out.push_str(name),
            Key::F(name) => {
                out.push('.');
                out.push_str(name);
            }
            Key::I(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}
