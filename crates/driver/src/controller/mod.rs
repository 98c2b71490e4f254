//! The CANopen backend's control loop as a state machine stepped by time: [`Controller`].
//!
//! One call of [`Controller::cycle`] is one control cycle: drain what the bus received
//! (TPDOs, heartbeats, EMCY, SDO responses, boot-ups), carry out the requests queued since the
//! last cycle, advance bring-up or run the watchdogs and the current mode, then send SYNC, one
//! RPDO1 and one RPDO2 per drive, and the master's heartbeat. The same code runs on simulated
//! time in tests (the caller steps it) and on the wall clock in [`crate::CanopenArm`]'s thread.
//!
//! Timing on the wire: the RPDOs sent after SYNC k take effect at SYNC k+1; the TPDOs the
//! drives sample at SYNC k arrive before cycle k+1. A stop decided in a cycle is on the bus in
//! that same cycle and in force at the next SYNC.
//!
//! Bus state: read from [`CanBus::state`] after each cycle's drain, published as
//! [`ArmState::bus`], and acted on as [`BusState`] states the policy (a stop in the cycle it is
//! seen; `Enable` refused at the call on the published state, else in the cycle).
//!
//! Once running, a cycle allocates nothing (the transmit buffer and request queue are reserved
//! up front; a test counts allocations).
//!
//! One file per concern: `options` (what the loop runs with), `receive` (the drain and each
//! frame by its function code), `modes` (the running modes, one function each, and the
//! watchdogs), `transmit` (SYNC, RPDOs, heartbeat, flush), `publish` (the state a cycle ends
//! with) and `bringup`; this file holds the controller, its construction, the cycle and the
//! requests.

mod bringup;
mod homing;
mod modes;
mod options;
mod playback;
mod publish;
mod push;
mod receive;
mod teach_speed;
mod transmit;

use std::collections::VecDeque;
use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, JointScale, Joints, MANFRED_DOF};
use canopen::cia402::cw;
use canopen::cia402::master::Enabler;
use canopen::id::NodeId;
use canopen::nmt::HeartbeatProducer;
use canopen::{CanBus, CanFrame};

use self::bringup::{BringUp, ConfigStep, Ready};
use self::modes::Mode;
use self::playback::Playback;
use self::publish::published;
use self::push::PushSettings;
use self::receive::Measurements;
use self::teach_speed::ToolSpeedGuard;
use self::transmit::TX_CAPACITY;
use crate::admission::{self, Situation, Standing, Verdict};
use crate::limits::{self, Limits, SetpointGuard};
use crate::watchdog::{FollowingErrorWatch, HeartbeatWatch, MotionWatch, ProcessDataWatch};
use crate::{
    ArmCommand, ArmError, ArmState, BusState, DriveState, DriverError, JointSet, Refusal,
    RequestId, StopReason, TrackProgress,
};

pub use self::options::{ControllerOptions, teach_params};

/// Requests that may wait for the next cycle.
pub const REQUEST_CAPACITY: usize = 32;

/// Where the arm's life cycle stands, inside the controller.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one value, inside the controller; see `Mode`
enum Life {
    Offline,
    BringingUp(Box<BringUp>),
    Running(Mode),
    /// Bring-up failed or was stopped; `BringUp` tries again, `FaultReset` goes offline.
    Failed(StopReason),
}

/// The CANopen backend's control loop for one six-joint arm, as a state machine stepped by
/// time: each [`Controller::cycle`] drains the bus, applies the queued requests, runs
/// bring-up or the watchdogs and the current mode, and sends SYNC, every drive's RPDOs and
/// the master's heartbeat. It owns no thread and reads no clock: [`crate::CanopenArm`] runs it
/// on the wall clock, tests step it on simulated time.
///
/// Safety policy it enforces: every demand passes [`crate::limits::Limits`]; a rejection, a
/// watchdog, an EMCY, a drive fault or restart, and an error-passive (while powered) or
/// bus-off CAN controller each quick-stop every joint in the cycle they are seen, and the
/// stop stays latched until [`ArmCommand::FaultReset`]. Error-warning is published only.
/// Once running, a cycle allocates nothing.
#[derive(Debug)]
pub struct Controller {
    model: ArmModel,
    options: ControllerOptions,
    period: Duration,
    master: NodeId,
    master_producer_ms: u16,
    nodes: [NodeId; MANFRED_DOF],
    /// Node id -> joint, for the frames that come in.
    joint_of_node: [Option<u8>; 128],
    scales: [JointScale; MANFRED_DOF],
    coulomb: Joints,
    config_steps: [Vec<ConfigStep>; MANFRED_DOF],

    limits: Limits,
    heartbeat: HeartbeatWatch,
    process_data: ProcessDataWatch,
    following: FollowingErrorWatch,
    motion: MotionWatch,
    /// The tool's speed while floating in teach mode (`[safety] tool_speed_max`).
    tool_speed: ToolSpeedGuard,
    /// The `[push]` thresholds and what yielding runs with.
    push: PushSettings,

    life: Life,
    requests: VecDeque<(RequestId, ArmCommand)>,
    /// The id given to the last request made through [`Controller::request`].
    last_id: RequestId,
    /// Each joint's velocity limit (rad/s), for where a trajectory may start.
    velocity_max: Joints,
    /// Each joint's acceleration limit (rad/s²), for the speed override's ramps.
    acceleration_max: Joints,
    master_heartbeat: Option<HeartbeatProducer>,
    tx: Vec<CanFrame>,
    measured: Measurements,
    /// Controlword sent last cycle, per drive (for the fault-reset edge).
    controlword: [u16; MANFRED_DOF],
    /// Controlword the current cycle sends, per drive.
    controlword_next: [u16; MANFRED_DOF],
    /// The drives the current cycle sends homing mode (6), per drive.
    homing_mode: [bool; MANFRED_DOF],
    /// The joints with an incremental encoder: unreferenced after each bring-up until homed.
    incremental: [bool; MANFRED_DOF],
    /// Each joint's homing timeout (the arm description's `homing.timeout`).
    homing_timeout: [Duration; MANFRED_DOF],
    /// A send failed with bus-off; raised at the next cycle.
    bus_off_pending: bool,
    /// The bus state read after this cycle's drain (the last cycle's between cycles).
    bus_state: BusState,
    /// The position demand sent last cycle, if the last cycle sent one.
    last_position_demand: Option<Joints>,
    /// A stop raised while draining (EMCY, boot-up, bus-off), applied by this cycle's logic.
    alarm: Option<StopReason>,
    state: ArmState,
    cycles: u64,
    bus_errors: u64,
    rejected_frames: u64,
}

fn joints_from(f: impl Fn(usize) -> f64) -> Joints {
    Joints::from_fn(|i, _| f(i))
}

impl Controller {
    /// A controller for the arm `config` describes, with `model` built from it (for g(q) and
    /// the tool pose). Offline until [`ArmCommand::BringUp`].
    pub fn new(
        config: &ArmConfig,
        model: ArmModel,
        options: ControllerOptions,
    ) -> Result<Controller, DriverError> {
        let file = config.source().display().to_string();
        if config.joints.len() != MANFRED_DOF {
            return Err(DriverError::JointCount {
                file,
                expected: MANFRED_DOF,
                found: config.joints.len(),
            });
        }
        let bad = |joint: usize, field: &'static str, problem: String| DriverError::Joint {
            file: file.clone(),
            joint,
            field,
            problem,
        };
        options.check()?;
        let master = NodeId::new(options.master_node).ok_or(DriverError::MasterNode {
            node: options.master_node,
            problem: "is not a node id in 1..=127",
        })?;
        let mut nodes = [master; MANFRED_DOF];
        let mut scales = Vec::with_capacity(MANFRED_DOF);
        let mut joint_of_node = [None; 128];
        for (j, jc) in config.joints.iter().enumerate() {
            let node = NodeId::new(jc.node_id)
                .ok_or_else(|| bad(j, "node_id", format!("{} is not in 1..=127", jc.node_id)))?;
            if node == master {
                return Err(DriverError::MasterNode {
                    node: options.master_node,
                    problem: "is also a drive's node id",
                });
            }
            nodes[j] = node;
            joint_of_node[usize::from(node.get())] = Some(j as u8);
            scales.push(JointScale::of(jc).map_err(|e| bad(j, e.field, e.to_string()))?);
        }
        let scales: [JointScale; MANFRED_DOF] =
            scales
                .try_into()
                .map_err(|s: Vec<JointScale>| DriverError::JointCount {
                    file: file.clone(),
                    expected: MANFRED_DOF,
                    found: s.len(),
                })?;
        let period = config.cycle_period();
        if period.is_zero() {
            return Err(DriverError::Config {
                file,
                field: "bus.cycle_rate",
                problem: format!(
                    "{} Hz gives no control cycle: it must be a positive, finite rate",
                    config.bus.cycle_rate
                ),
            });
        }
        let options = options.at_least_cycles(period);
        let jc = &config.joints;
        let lower = joints_from(|i| jc[i].position_min);
        let upper = joints_from(|i| jc[i].position_max);
        let vmax = joints_from(|i| jc[i].velocity_max);
        let tmax = joints_from(|i| jc[i].torque_max);
        let window = joints_from(|i| jc[i].following_error_window);
        let config_steps = std::array::from_fn(|j| {
            bringup::config_steps(config, &jc[j], nodes[j], &scales[j], master, &options)
        });
        let master_producer_ms =
            u16::try_from(config.heartbeat.master_producer.as_millis()).unwrap_or(u16::MAX);
        let mut state = ArmState::default();
        state.tool = model.dynamics().tool_pose(&state.position);
        state.payload = model.dynamics().payload().copied().unwrap_or_default();
        if !(config.safety.tool_speed_max.is_finite() && config.safety.tool_speed_max > 0.0) {
            return Err(DriverError::Config {
                file,
                field: "safety.tool_speed_max",
                problem: format!(
                    "{} m/s: the tool's speed limit must be a positive, finite speed",
                    config.safety.tool_speed_max
                ),
            });
        }
        // Absolute joints are referenced once up; incremental ones after `Home` (each
        // bring-up forgets it: the drives may have lost power since).
        let incremental: [bool; MANFRED_DOF] =
            std::array::from_fn(|j| jc[j].encoder.needs_homing());
        state.referenced = incremental.map(|i| !i);
        let homing_timeout =
            std::array::from_fn(|j| jc[j].homing.as_ref().map_or(Duration::ZERO, |h| h.timeout));
        if let Some(j) = (0..MANFRED_DOF).find(|&j| incremental[j] && jc[j].homing.is_none()) {
            return Err(bad(
                j,
                "homing",
                "an incremental encoder needs its homing settings".to_owned(),
            ));
        }
        let limits =
            limits::limits(lower, upper, vmax, tmax, period).map_err(|e| DriverError::Joint {
                file: file.clone(),
                joint: e.joint,
                field: e.bound,
                problem: format!("{} {}", e.value, e.problem),
            })?;
        Ok(Controller {
            limits,
            heartbeat: HeartbeatWatch::new(config.heartbeat.drive_timeout),
            process_data: ProcessDataWatch::new(options.stale_cycles),
            following: FollowingErrorWatch::new(window),
            motion: MotionWatch::new(lower, upper, vmax),
            tool_speed: ToolSpeedGuard::new(
                config.safety.tool_speed_max,
                options.tool_speed_damping,
                options.tool_speed_stop_ratio,
                options.tool_speed_stop_after,
            ),
            push: PushSettings::of(config),
            coulomb: joints_from(|i| jc[i].coulomb_friction),
            model,
            options,
            period,
            master,
            master_producer_ms,
            nodes,
            joint_of_node,
            scales,
            config_steps,
            life: Life::Offline,
            requests: VecDeque::with_capacity(REQUEST_CAPACITY),
            last_id: RequestId::default(),
            velocity_max: vmax,
            acceleration_max: joints_from(|i| jc[i].acceleration_max),
            master_heartbeat: None,
            tx: Vec::with_capacity(TX_CAPACITY),
            measured: Measurements::none(),
            controlword: [cw::DISABLE_VOLTAGE; MANFRED_DOF],
            controlword_next: [cw::DISABLE_VOLTAGE; MANFRED_DOF],
            homing_mode: [false; MANFRED_DOF],
            incremental,
            homing_timeout,
            bus_off_pending: false,
            bus_state: BusState::ErrorActive,
            last_position_demand: None,
            alarm: None,
            state,
            cycles: 0,
            bus_errors: 0,
            rejected_frames: 0,
        })
    }

    /// The control cycle (the SYNC period): `1 / bus.cycle_rate` from the config. A
    /// [`Trajectory`](crate::Trajectory) to track must have this period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// The state published at the end of the last cycle.
    pub fn state(&self) -> &ArmState {
        &self.state
    }

    /// The arm model the controller computes g(q) and the tool pose with (the payload in
    /// effect included).
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// The tool's Cartesian speed limit in teach mode, m/s (`[safety] tool_speed_max`).
    pub fn tool_speed_limit(&self) -> f64 {
        self.tool_speed.limit()
    }

    /// Cycles run so far.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Send and receive errors of the bus other than bus-off, since start.
    pub fn bus_errors(&self) -> u64 {
        self.bus_errors
    }

    /// Frames from a drive that did not have the layout of their COB-ID (a TPDO shorter than
    /// its mapping, an EMCY that is not 8 bytes, a heartbeat that is not 1 byte or reports no
    /// NMT state), since start.
    /// Frames on COB-IDs of no configured drive are not counted: they are other nodes' traffic.
    pub fn rejected_frames(&self) -> u64 {
        self.rejected_frames
    }

    /// Records the overrun count of the thread that runs the controller; published as
    /// [`ArmState::overruns`] from the next cycle on.
    pub fn set_overruns(&mut self, overruns: u64) {
        self.state.overruns = overruns;
    }

    /// Queues `command` for the next cycle under the next id. Fails only when
    /// [`admission::check`] does (with the bus state seen last cycle) or the queue is full; a
    /// quick stop always finds room (it replaces the queue).
    pub fn request(&mut self, command: ArmCommand) -> Result<RequestId, ArmError> {
        let id = self.last_id.next();
        self.request_as(id, command)?;
        self.last_id = id;
        Ok(id)
    }

    /// As [`Controller::request`], under an id the caller gave (the [`crate::CanopenArm`]
    /// handle numbers requests as they are made, before its thread hands them over).
    pub fn request_as(&mut self, id: RequestId, command: ArmCommand) -> Result<(), ArmError> {
        admission::check(&command, self.bus_state)?;
        if matches!(command, ArmCommand::QuickStop) {
            self.requests.clear();
        } else if self.requests.len() >= REQUEST_CAPACITY {
            return Err(ArmError::QueueFull {
                capacity: REQUEST_CAPACITY,
            });
        }
        self.requests.push_back((id, command));
        Ok(())
    }

    /// One control cycle at time `now` (see the module documentation).
    pub fn cycle(&mut self, bus: &mut dyn CanBus, now: Duration) {
        self.cycles += 1;
        self.alarm = None;
        self.measured.fresh = [false; MANFRED_DOF];
        self.measured.fresh2 = [false; MANFRED_DOF];
        self.tx.clear();

        self.drain(bus, now);
        for joint in 0..MANFRED_DOF {
            if self.measured.fresh[joint] && self.measured.fresh2[joint] {
                self.process_data.received(joint);
            }
        }
        self.bus_state = published(bus.state());
        if std::mem::take(&mut self.bus_off_pending) || self.bus_state == BusState::BusOff {
            self.raise(StopReason::BusOff);
        } else if self.bus_state == BusState::ErrorPassive && self.under_power() {
            self.raise(StopReason::BusErrorPassive);
        }
        while let Some((id, command)) = self.requests.pop_front() {
            self.apply(id, command, now);
        }

        match &mut self.life {
            Life::Offline | Life::Failed(_) => {}
            Life::BringingUp(_) => self.bring_up_cycle(now),
            Life::Running(_) => self.run_cycle(now),
        }

        self.send_heartbeat(now);
        self.flush(bus);
        self.publish(now);
    }

    fn raise(&mut self, reason: StopReason) {
        if self.alarm.is_none() {
            self.alarm = Some(reason);
        }
    }

    /// The drives are powered or being powered: what a degraded bus must stop.
    fn under_power(&self) -> bool {
        matches!(&self.life, Life::Running(m) if m.powered() || matches!(m, Mode::Enabling { .. } | Mode::Homing { .. }))
    }

    /// Records, as [`ArmState::last_refusal`], request `id` that [`Controller::request_as`]
    /// rejected with `error` after the caller of an [`crate::Arm`] had already been given its
    /// id ([`crate::CanopenArm`] checks on the last published state, its thread hands the
    /// request over a cycle later): the published state is then the only place it can show.
    pub(crate) fn refuse_queued(
        &mut self,
        id: RequestId,
        command: &'static str,
        error: &ArmError,
        now: Duration,
    ) {
        let refused = match error {
            ArmError::BusDegraded { state, .. } => admission::bus_refusal(*state),
            _ => None,
        };
        let (why, bus) = match (refused, error) {
            (Some(r), _) => (r.why, r.bus),
            (None, ArmError::QueueFull { .. }) => (
                "more requests arrived in one cycle than the control loop queues",
                None,
            ),
            (None, ArmError::TeachParams { .. }) => ("the teach parameters are out of range", None),
            (None, ArmError::Payload { .. }) => ("the payload is out of range", None),
            (None, _) => ("the control loop could not take it", None),
        };
        self.state.last_refusal = Some(Refusal {
            at: now,
            request: id,
            command,
            why,
            bus,
            joints: JointSet::EMPTY,
        });
    }

    /// Where the controller stands, for the admission policy.
    fn situation(&self) -> Situation {
        let standing = match &self.life {
            Life::Offline => Standing::Offline,
            Life::BringingUp(_) => Standing::BringingUp,
            Life::Failed(_) => Standing::Failed,
            Life::Running(mode) => match mode {
                Mode::Disabled => Standing::Disabled,
                Mode::Enabling { .. } => Standing::Enabling,
                Mode::Holding { .. } => Standing::Holding,
                Mode::Teaching { .. } => Standing::Teaching,
                Mode::Tracking { .. } | Mode::Yielding { .. } => Standing::Tracking,
                Mode::QuickStopped { .. } => Standing::QuickStopped,
                Mode::Resetting { .. } => Standing::Resetting,
                Mode::Homing { .. } => Standing::Homing,
            },
        };
        Situation {
            standing,
            bus: self.bus_state,
            drive_fault: self.measured.drives.contains(&DriveState::Fault),
            cycle: Some(self.period),
            position: self.position_reference(),
            velocity_max: self.velocity_max,
            unreferenced: JointSet::where_flag(&self.state.referenced, false),
            floating: matches!(&self.life, Life::Running(Mode::Teaching { hold: None, .. })),
        }
    }

    // ---- requests ----------------------------------------------------------------------

    fn apply(&mut self, id: RequestId, command: ArmCommand, now: Duration) {
        match admission::admit(&command, &self.situation()) {
            Verdict::Moot => return,
            Verdict::Refuse(refused) => {
                self.state.last_refusal = Some(Refusal {
                    at: now,
                    request: id,
                    command: admission::name(&command),
                    why: refused.why,
                    bus: refused.bus,
                    joints: refused.joints,
                });
                return;
            }
            Verdict::Admit => {}
        }
        if !matches!(
            command,
            ArmCommand::RefreshEnabling | ArmCommand::ReleaseEnabling | ArmCommand::SetOverride(_)
        ) {
            self.state.request = Some(id);
        }
        match command {
            ArmCommand::QuickStop => match &self.life {
                Life::Running(_) => self.raise(StopReason::Requested),
                Life::Offline | Life::BringingUp(_) | Life::Failed(_) => {
                    self.life = Life::Failed(StopReason::Requested)
                }
            },
            ArmCommand::BringUp => self.start_bring_up(now),
            ArmCommand::Enable => {
                let timeout = self.options.enable_timeout;
                let enablers = self.nodes.map(|n| Enabler::new(n, timeout));
                self.set_mode(Mode::Enabling {
                    target: self.measured.position,
                    enablers,
                });
            }
            ArmCommand::Home => {
                let joints: [bool; MANFRED_DOF] =
                    std::array::from_fn(|j| self.incremental[j] && !self.state.referenced[j]);
                if joints.contains(&true) {
                    let timeout = self.options.enable_timeout;
                    let enablers = self.nodes.map(|n| Enabler::new(n, timeout));
                    let run =
                        homing::HomingRun::new(joints, enablers, self.homing_timeout, timeout, now);
                    self.set_mode(Mode::Homing { run });
                }
            }
            ArmCommand::Disable => self.set_mode(Mode::Disabled),
            ArmCommand::Hold => {
                let hold = self.position_reference();
                self.set_mode(Mode::Holding { hold });
            }
            ArmCommand::Teach(params) => {
                let hold = Some(self.position_reference());
                self.set_mode(Mode::Teaching {
                    params,
                    enabled_until: None,
                    hold,
                });
            }
            ArmCommand::RefreshEnabling => {
                if let Life::Running(Mode::Teaching {
                    params,
                    enabled_until,
                    ..
                }) = &mut self.life
                {
                    *enabled_until = Some(now.saturating_add(params.enabling_timeout));
                }
            }
            ArmCommand::ReleaseEnabling => {
                if let Life::Running(Mode::Teaching { enabled_until, .. }) = &mut self.life {
                    *enabled_until = None;
                }
            }
            ArmCommand::Track(trajectory) => {
                self.state.track = Some(TrackProgress::new(id, 0, trajectory.len()));
                let playback = Playback::new(trajectory, &self.acceleration_max);
                self.set_mode(Mode::Tracking { playback });
            }
            ArmCommand::SetOverride(rate) => {
                if let Life::Running(Mode::Tracking { playback }) = &mut self.life {
                    playback.set_override(rate);
                }
                // While giving way to a push there is nothing to scale: moot.
            }
            ArmCommand::FaultReset => match &self.life {
                Life::Failed(_) => self.life = Life::Offline,
                _ => self.set_mode(Mode::Resetting { since: now }),
            },
            // `admission::check` took every payload the dynamics would refuse; should one
            // still be refused, the old one stays and the state keeps saying so.
            ArmCommand::SetPayload(payload) => {
                if self.model.dynamics_mut().set_payload(Some(payload)).is_ok() {
                    self.state.payload = payload;
                }
            }
        }
    }

    /// Where a new position stream must start: the position demand in force, or the
    /// measured pose when none is.
    fn position_reference(&self) -> Joints {
        self.last_position_demand.unwrap_or(self.measured.position)
    }

    fn set_mode(&mut self, mode: Mode) {
        self.life = Life::Running(mode);
    }

    fn start_bring_up(&mut self, now: Duration) {
        self.tx.clear();
        let b = BringUp::start(&self.nodes, now, &mut self.tx);
        self.life = Life::BringingUp(Box::new(b));
        self.heartbeat.disarm();
        self.process_data.disarm();
        self.following.clear();
        self.limits.restart();
        self.last_position_demand = None;
        self.measured.drives = [DriveState::Offline; MANFRED_DOF];
        self.state.referenced = self.incremental.map(|i| !i);
        if self.master_heartbeat.is_none() {
            self.master_heartbeat = Some(HeartbeatProducer::new(
                self.master,
                self.master_producer_ms,
                now,
            ));
        }
    }

    /// One cycle of bring-up; the cycle it completes in already runs the disabled mode.
    fn bring_up_cycle(&mut self, now: Duration) {
        if let Some(reason) = self.alarm.take() {
            self.life = Life::Failed(reason);
            return;
        }
        let Life::BringingUp(b) = &mut self.life else {
            return;
        };
        let result = b.step(
            &self.nodes,
            &self.config_steps,
            &self.options,
            &self.measured.drives,
            now,
            &mut self.tx,
        );
        let operational = b.is_operational();
        match result {
            Err(reason) => self.life = Life::Failed(reason),
            Ok(Some(Ready)) => {
                self.heartbeat.arm(now);
                self.process_data.arm();
                self.set_mode(Mode::Disabled);
                self.run_cycle(now);
            }
            Ok(None) => {
                if operational {
                    self.send_disabled_cycle();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> ArmConfig {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.toml");
        ArmConfig::load(file).unwrap()
    }

    fn build(options: ControllerOptions) -> Result<Controller, DriverError> {
        let config = config();
        let model = ArmModel::from_config(&config).unwrap();
        Controller::new(&config, model, options)
    }

    #[test]
    fn state_machine_waits_last_at_least_40_cycles_at_any_rate() {
        // 250 Hz: the defaults (500 ms = 125 cycles) stand.
        let d = ControllerOptions::default();
        assert_eq!(d.at_least_cycles(Duration::from_millis(4)), d);
        // 25 Hz (a python-canopen drive): 40 cycles of 40 ms, not 12.5.
        let slow = d.at_least_cycles(Duration::from_millis(40));
        assert_eq!(slow.enable_timeout, Duration::from_millis(1600));
        assert_eq!(slow.reset_timeout, Duration::from_millis(1600));
        assert_eq!(slow.first_data_timeout, Duration::from_millis(1600));
        assert_eq!(slow.sdo_timeout, d.sdo_timeout);
        assert_eq!(slow.boot_timeout, d.boot_timeout);
        // The controller applies it.
        let mut config = config();
        config.bus.cycle_rate = 25.0;
        let model = ArmModel::from_config(&config).unwrap();
        let c = Controller::new(&config, model, d).unwrap();
        assert_eq!(c.options.enable_timeout, Duration::from_millis(1600));
    }

    fn option_at_fault(options: ControllerOptions) -> &'static str {
        match build(options) {
            Err(DriverError::Option { option, .. }) => option,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn options_the_loop_cannot_run_with_are_refused_by_name() {
        let d = ControllerOptions::default;
        assert!(build(d()).is_ok());
        for smoothing in [0.0, -0.05, f64::NAN, f64::INFINITY] {
            let o = ControllerOptions {
                friction_smoothing: smoothing,
                ..d()
            };
            assert_eq!(option_at_fault(o), "friction_smoothing", "{smoothing}");
        }
        let e = build(ControllerOptions {
            friction_smoothing: 0.0,
            ..d()
        })
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "controller option friction_smoothing: must be a positive, finite speed in rad/s, got 0"
        );
        let zero = Duration::ZERO;
        let cases = [
            (
                ControllerOptions {
                    sdo_timeout: zero,
                    ..d()
                },
                "sdo_timeout",
            ),
            (
                ControllerOptions {
                    boot_timeout: zero,
                    ..d()
                },
                "boot_timeout",
            ),
            (
                ControllerOptions {
                    first_data_timeout: zero,
                    ..d()
                },
                "first_data_timeout",
            ),
            (
                ControllerOptions {
                    enable_timeout: zero,
                    ..d()
                },
                "enable_timeout",
            ),
            (
                ControllerOptions {
                    reset_timeout: zero,
                    ..d()
                },
                "reset_timeout",
            ),
            (
                ControllerOptions {
                    stale_cycles: 0,
                    ..d()
                },
                "stale_cycles",
            ),
            (
                ControllerOptions {
                    following_error_timeout: zero,
                    ..d()
                },
                "following_error_timeout",
            ),
            (
                ControllerOptions {
                    following_error_timeout: Duration::from_micros(20_500),
                    ..d()
                },
                "following_error_timeout",
            ),
            (
                ControllerOptions {
                    following_error_timeout: Duration::from_secs(66),
                    ..d()
                },
                "following_error_timeout",
            ),
        ];
        for (options, field) in cases {
            assert_eq!(option_at_fault(options), field);
        }
        // The teach-mode tool-speed reaction.
        for c in [-1.0, f64::NAN, f64::INFINITY] {
            let o = ControllerOptions {
                tool_speed_damping: c,
                ..d()
            };
            assert_eq!(option_at_fault(o), "tool_speed_damping", "{c}");
        }
        for r in [1.0, 0.5, f64::NAN] {
            let o = ControllerOptions {
                tool_speed_stop_ratio: r,
                ..d()
            };
            assert_eq!(option_at_fault(o), "tool_speed_stop_ratio", "{r}");
        }
        let o = ControllerOptions {
            tool_speed_stop_after: zero,
            ..d()
        };
        assert_eq!(option_at_fault(o), "tool_speed_stop_after");
        // The limit comes from the arm description, checked again here for a config built
        // in code.
        let mut config = config();
        assert_eq!(
            Controller::new(&config, ArmModel::from_config(&config).unwrap(), d())
                .unwrap()
                .tool_speed_limit(),
            0.25
        );
        config.safety.tool_speed_max = f64::NAN;
        let model = ArmModel::from_config(&config).unwrap();
        assert!(matches!(
            Controller::new(&config, model, d()),
            Err(DriverError::Config {
                field: "safety.tool_speed_max",
                ..
            })
        ));
        assert!(matches!(
            build(ControllerOptions {
                master_node: 0,
                ..d()
            }),
            Err(DriverError::MasterNode { node: 0, .. })
        ));
    }

    #[test]
    fn a_joint_limit_the_guards_cannot_take_names_the_joint_and_key() {
        let mut config = config();
        config.joints[3].torque_max = -1.0;
        let model = ArmModel::from_config(&config).unwrap_or_else(|_| {
            // The model may refuse the limit itself; the controller must too.
            ArmModel::from_config(&self::tests::config()).unwrap()
        });
        match Controller::new(&config, model, ControllerOptions::default()) {
            Err(DriverError::Joint { joint, field, .. }) => {
                assert_eq!((joint, field), (3, "torque_max"))
            }
            other => panic!("{other:?}"),
        }
    }
}
