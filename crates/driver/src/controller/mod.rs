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

mod bringup;

use std::collections::VecDeque;
use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, Joints, MANFRED_DOF};
use canopen::emcy::Emergency;
use canopen::id::{CobId, NodeId};
use canopen::nmt::{HeartbeatProducer, NmtState};
use canopen::sync::Sync;
use canopen::{BusError, CanBus, CanFrame};

use self::bringup::{BringUp, ConfigStep, Ready};
use crate::limits::{self, Demand, DemandMode, Limits, SetpointGuard};
use canopen::cia402::cw;
use canopen::cia402::master::{EnableError, EnableStep, Enabler};

use crate::admission::{self, Situation, Standing, Verdict};
use crate::process_data::{self, Rpdo1, Rpdo2, SW_FOLLOWING_ERROR, Tpdo1, Tpdo2, mode};
use crate::watchdog::{FollowingErrorWatch, HeartbeatWatch, MotionWatch, ProcessDataWatch};
use crate::{
    ArmCommand, ArmError, ArmState, BusState, DriveState, DriverError, Phase, Refusal, RequestId,
    StopReason, TeachParams, TrackProgress, Trajectory,
};
use arm_model::JointScale;

/// Tuning of the control loop that is not in the arm's config. The defaults suit EPOS-class
/// drives at 250 Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerOptions {
    /// The master's own node id, for its heartbeat (0x700 + id) and the drives' 0x1016; in
    /// 1..=127 and no drive's id, else [`DriverError::MasterNode`].
    pub master_node: u8,
    /// How long the SDO client waits for each response during configuration. Positive, as
    /// are the four time-outs below ([`ControllerOptions::check`]).
    pub sdo_timeout: Duration,
    /// How long bring-up waits for every boot-up after NMT reset communication.
    pub boot_timeout: Duration,
    /// How long bring-up waits for every drive's first TPDOs after NMT start.
    pub first_data_timeout: Duration,
    /// How long `Enable` waits for every drive to reach Operation Enabled.
    pub enable_timeout: Duration,
    /// How long `FaultReset` waits for every drive to reach Switch On Disabled.
    pub reset_timeout: Duration,
    /// Consecutive cycles without a fresh TPDO1 and TPDO2 from a drive that stop the arm;
    /// at least 1.
    pub stale_cycles: u32,
    /// The drives' own following-error time out (0x6066, a u16 of milliseconds): whole
    /// milliseconds in 1..=65535.
    pub following_error_timeout: Duration,
    /// Speed (rad/s) over which the Coulomb friction compensation of teach mode reaches its
    /// full value, as `tanh(qd / smoothing)`: it keeps the compensation from chattering around
    /// rest, where the measured speed is mostly encoder noise. Positive and finite.
    pub friction_smoothing: f64,
}

impl Default for ControllerOptions {
    fn default() -> Self {
        ControllerOptions {
            master_node: 0x7F,
            sdo_timeout: Duration::from_millis(200),
            boot_timeout: Duration::from_secs(2),
            first_data_timeout: Duration::from_millis(500),
            enable_timeout: Duration::from_millis(500),
            reset_timeout: Duration::from_millis(500),
            stale_cycles: 5,
            following_error_timeout: Duration::from_millis(20),
            friction_smoothing: 0.05,
        }
    }
}

/// Control cycles a drive gets for each wait on its state machine or its first process
/// data, whatever the time-outs say. A drive answers a controlword two SYNCs later at the
/// earliest (applied at the next SYNC, its statusword sampled at the one after), and enabling
/// takes three transitions: six cycles with no slack. The time-outs in [`ControllerOptions`]
/// suit 250 Hz, where 500 ms is 125 cycles; at 25 Hz (a slow master or a slow drive, such as
/// one on python-canopen) they would be 12.5 cycles, and a correct drive a little late would
/// fail the bring-up.
pub const MIN_WAIT_CYCLES: u32 = 40;

impl ControllerOptions {
    /// These options with the first-data, enable and fault-reset time-outs raised to at least
    /// `MIN_WAIT_CYCLES` (40) control cycles of `period`.
    pub fn at_least_cycles(&self, period: Duration) -> ControllerOptions {
        let floor = period.saturating_mul(MIN_WAIT_CYCLES);
        ControllerOptions {
            first_data_timeout: self.first_data_timeout.max(floor),
            enable_timeout: self.enable_timeout.max(floor),
            reset_timeout: self.reset_timeout.max(floor),
            ..self.clone()
        }
    }

    /// Checks every field against the range its documentation gives, naming the first one
    /// out of range ([`DriverError::Option`], or [`DriverError::MasterNode`] for a
    /// `master_node` outside 1..=127). [`Controller::new`] calls it: a zero
    /// `friction_smoothing` would make teach mode's friction term NaN, which the torque clamp
    /// turns into 0 N m on every joint, dropping the gravity compensation of a floating arm.
    pub fn check(&self) -> Result<(), DriverError> {
        let bad = |option: &'static str, problem: String| DriverError::Option { option, problem };
        if NodeId::new(self.master_node).is_none() {
            return Err(DriverError::MasterNode {
                node: self.master_node,
                problem: "is not a node id in 1..=127",
            });
        }
        for (option, timeout) in [
            ("sdo_timeout", self.sdo_timeout),
            ("boot_timeout", self.boot_timeout),
            ("first_data_timeout", self.first_data_timeout),
            ("enable_timeout", self.enable_timeout),
            ("reset_timeout", self.reset_timeout),
        ] {
            if timeout.is_zero() {
                return Err(bad(option, "must be positive, got 0 s".to_owned()));
            }
        }
        if self.stale_cycles == 0 {
            return Err(bad(
                "stale_cycles",
                "must be at least 1 cycle, got 0".to_owned(),
            ));
        }
        let fe = self.following_error_timeout;
        if !fe.subsec_nanos().is_multiple_of(1_000_000)
            || !(1..=u128::from(u16::MAX)).contains(&fe.as_millis())
        {
            return Err(bad(
                "following_error_timeout",
                format!("must be whole milliseconds in 1..=65535 (0x6066 is a u16), got {fe:?}"),
            ));
        }
        let s = self.friction_smoothing;
        if !(s.is_finite() && s > 0.0) {
            return Err(bad(
                "friction_smoothing",
                format!("must be a positive, finite speed in rad/s, got {s}"),
            ));
        }
        Ok(())
    }
}

/// Most frames drained per cycle: a babbling node cannot keep the loop from its work.
const MAX_FRAMES_PER_CYCLE: usize = 512;
/// Frames one cycle may queue without the transmit buffer growing: a running cycle sends 14
/// (SYNC, 12 RPDOs, a heartbeat); bring-up adds one SDO frame and one NMT command per drive.
const TX_CAPACITY: usize = 64;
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

/// The running phase's modes. One lives inside the controller; the large variant is not
/// boxed so that changing mode never allocates.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
enum Mode {
    Disabled,
    /// The CiA 402 sequence to Operation Enabled, one canopen `Enabler` per drive; `target`
    /// follows the measured pose of each drive until it is enabled, then stays.
    Enabling {
        target: Joints,
        enablers: [Enabler; MANFRED_DOF],
    },
    Holding {
        hold: Joints,
    },
    /// `hold` is the pose held while the enabling signal is stale; `None` while floating.
    Teaching {
        params: TeachParams,
        enabled_until: Option<Duration>,
        hold: Option<Joints>,
    },
    Tracking {
        trajectory: Trajectory,
        index: usize,
    },
    QuickStopped {
        reason: StopReason,
    },
    /// After `FaultReset`: every drive to Switch On Disabled.
    Resetting {
        since: Duration,
    },
}

impl Mode {
    fn powered(&self) -> bool {
        matches!(
            self,
            Mode::Holding { .. } | Mode::Teaching { .. } | Mode::Tracking { .. }
        )
    }
}

/// What the drives last reported, in SI units.
#[derive(Debug, Clone, Copy)]
struct Measurements {
    position: Joints,
    velocity: Joints,
    torque: Joints,
    statusword: [u16; MANFRED_DOF],
    error_code: [u16; MANFRED_DOF],
    drives: [DriveState; MANFRED_DOF],
    /// TPDO1 received this cycle.
    fresh: [bool; MANFRED_DOF],
    /// TPDO2 received this cycle: the velocity that damping, friction compensation and the
    /// speed watchdog use comes only from it, so it must be fresh as well.
    fresh2: [bool; MANFRED_DOF],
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

    life: Life,
    requests: VecDeque<(RequestId, ArmCommand)>,
    /// The id given to the last request made through [`Controller::request`].
    last_id: RequestId,
    /// Each joint's velocity limit (rad/s), for where a trajectory may start.
    velocity_max: Joints,
    master_heartbeat: Option<HeartbeatProducer>,
    tx: Vec<CanFrame>,
    measured: Measurements,
    /// Controlword sent last cycle, per drive (for the fault-reset edge).
    controlword: [u16; MANFRED_DOF],
    /// Controlword the current cycle sends, per drive.
    controlword_next: [u16; MANFRED_DOF],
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
            master_heartbeat: None,
            tx: Vec::with_capacity(TX_CAPACITY),
            measured: Measurements {
                position: Joints::zeros(),
                velocity: Joints::zeros(),
                torque: Joints::zeros(),
                statusword: [0; MANFRED_DOF],
                error_code: [0; MANFRED_DOF],
                drives: [DriveState::Offline; MANFRED_DOF],
                fresh: [false; MANFRED_DOF],
                fresh2: [false; MANFRED_DOF],
            },
            controlword: [cw::DISABLE_VOLTAGE; MANFRED_DOF],
            controlword_next: [cw::DISABLE_VOLTAGE; MANFRED_DOF],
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
    /// [`Trajectory`] to track must have this period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// The state published at the end of the last cycle.
    pub fn state(&self) -> &ArmState {
        &self.state
    }

    /// The arm model the controller computes g(q) and the tool pose with.
    pub fn model(&self) -> &ArmModel {
        &self.model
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

        if let Some(producer) = &mut self.master_heartbeat
            && let Some(frame) = producer.poll(now, NmtState::Operational)
        {
            self.tx.push(frame);
        }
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
        matches!(&self.life, Life::Running(m) if m.powered() || matches!(m, Mode::Enabling { .. }))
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
            (None, _) => ("the control loop could not take it", None),
        };
        self.state.last_refusal = Some(Refusal {
            at: now,
            request: id,
            command,
            why,
            bus,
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
                Mode::Tracking { .. } => Standing::Tracking,
                Mode::QuickStopped { .. } => Standing::QuickStopped,
                Mode::Resetting { .. } => Standing::Resetting,
            },
        };
        Situation {
            standing,
            bus: self.bus_state,
            drive_fault: self.measured.drives.contains(&DriveState::Fault),
            cycle: Some(self.period),
            position: self.position_reference(),
            velocity_max: self.velocity_max,
        }
    }

    // ---- receiving -------------------------------------------------------------------

    fn drain(&mut self, bus: &mut dyn CanBus, now: Duration) {
        for _ in 0..MAX_FRAMES_PER_CYCLE {
            match bus.recv(Duration::ZERO) {
                Ok(Some(frame)) => self.receive(&frame, now),
                Ok(None) => break,
                Err(BusError::BusOff { .. }) => {
                    self.raise(StopReason::BusOff);
                    break;
                }
                Err(_) => {
                    self.bus_errors += 1;
                    break;
                }
            }
        }
    }

    fn receive(&mut self, frame: &CanFrame, now: Duration) {
        let raw = frame.id().raw();
        let function = raw & 0x780;
        let Some(joint) = self.joint_of_node[usize::from(raw & 0x7F)] else {
            return;
        };
        let joint = usize::from(joint);
        match function {
            0x180 => {
                if let Some(t) = Tpdo1::decode(frame.data()) {
                    let m = &mut self.measured;
                    m.position[joint] = self.scales[joint].position_from_drive(t.position);
                    m.statusword[joint] = t.statusword;
                    m.drives[joint] = process_data::drive_state(t.statusword);
                    m.fresh[joint] = true;
                    if let Life::BringingUp(b) = &mut self.life {
                        b.process_data(joint, 1);
                    }
                } else {
                    self.reject(joint, frame, "TPDO1", Tpdo1::LEN);
                }
            }
            0x280 => {
                if let Some(t) = Tpdo2::decode(frame.data()) {
                    let m = &mut self.measured;
                    m.velocity[joint] = self.scales[joint].velocity_from_drive(t.velocity);
                    m.torque[joint] = self.scales[joint].torque_from_drive(t.torque);
                    m.error_code[joint] = t.error_code;
                    m.fresh2[joint] = true;
                    if let Life::BringingUp(b) = &mut self.life {
                        b.process_data(joint, 2);
                    }
                } else {
                    self.reject(joint, frame, "TPDO2", Tpdo2::LEN);
                }
            }
            0x700 => {
                // CiA 301: one byte, the NMT state. Anything else is not a sign of life.
                let &[byte] = frame.data() else {
                    self.reject(joint, frame, "heartbeat", 1);
                    return;
                };
                let Some(state) = NmtState::from_code(byte) else {
                    // A state CiA 301 does not define: counted, and not taken as a beat, so
                    // a drive that only sends such bytes is reported by the heartbeat watch.
                    self.rejected_frames += 1;
                    return;
                };
                match (&mut self.life, state) {
                    (Life::BringingUp(b), NmtState::BootUp) => b.boot_up(joint),
                    (Life::Running(_), NmtState::BootUp) => {
                        self.raise(StopReason::DriveRestarted { joint })
                    }
                    // Its PDOs have stopped (its own consumer of the master's heartbeat, or
                    // another master): stop now rather than after the stale-data limit.
                    (Life::Running(_), NmtState::Stopped | NmtState::PreOperational) => {
                        self.raise(StopReason::LeftOperational {
                            joint,
                            state: state.name(),
                        })
                    }
                    _ => {}
                }
                self.heartbeat.beat(joint, now);
            }
            0x080 => match Emergency::decode(frame) {
                Ok((_, emcy))
                    if !emcy.is_reset()
                        && matches!(self.life, Life::BringingUp(_) | Life::Running(_)) =>
                {
                    self.raise(StopReason::Emergency {
                        joint,
                        code: emcy.error_code,
                        meaning: canopen::emcy::meaning(emcy.error_code),
                    });
                }
                Ok(_) => {}
                Err(_) => self.reject(joint, frame, "EMCY", 8),
            },
            0x580 => {
                if let Life::BringingUp(b) = &mut self.life
                    && let Err(reason) =
                        b.sdo_response(joint, frame, &self.config_steps, now, &mut self.tx)
                {
                    self.life = Life::Failed(reason);
                }
            }
            _ => {}
        }
    }

    /// A frame from drive `joint` on one of its COB-IDs that does not have the layout the
    /// master needs (`expected` bytes). It is counted; while running it also stops the arm:
    /// CAN frames are CRC-checked, so a wrong length is a drive configured against another
    /// mapping, not noise, and that drive's data cannot be trusted. During bring-up it is only
    /// counted: a drive may still send with its own default mapping until the NMT reset
    /// reaches it, and bring-up's own time-outs catch a drive whose data never comes right.
    fn reject(&mut self, joint: usize, frame: &CanFrame, what: &'static str, expected: usize) {
        self.rejected_frames += 1;
        if matches!(self.life, Life::Running(_)) {
            self.raise(StopReason::BadFrame {
                joint,
                what,
                cob_id: frame.id().raw(),
                len: u8::try_from(frame.data().len()).unwrap_or(u8::MAX),
                expected: u8::try_from(expected).unwrap_or(u8::MAX),
            });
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
                });
                return;
            }
            Verdict::Admit => {}
        }
        if command != ArmCommand::RefreshEnabling {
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
            ArmCommand::Track(trajectory) => {
                self.state.track = Some(TrackProgress {
                    request: id,
                    index: 0,
                    len: trajectory.len(),
                });
                self.set_mode(Mode::Tracking {
                    trajectory,
                    index: 0,
                });
            }
            ArmCommand::FaultReset => match &self.life {
                Life::Failed(_) => self.life = Life::Offline,
                _ => self.set_mode(Mode::Resetting { since: now }),
            },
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
        if self.master_heartbeat.is_none() {
            self.master_heartbeat = Some(HeartbeatProducer::new(
                self.master,
                self.master_producer_ms,
                now,
            ));
        }
    }

    // ---- bring-up ------------------------------------------------------------------------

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

    /// SYNC and RPDOs that keep every drive powerless, while bring-up waits for data.
    fn send_disabled_cycle(&mut self) {
        self.tx.push(Sync { counter: None }.to_frame(CobId::SYNC));
        for j in 0..MANFRED_DOF {
            let rpdo1 = Rpdo1 {
                controlword: cw::DISABLE_VOLTAGE,
                mode: mode::CSP,
                target_position: self.scales[j].position_to_drive(self.measured.position[j]),
            };
            self.tx.push(rpdo1.to_frame(self.nodes[j]));
            self.tx.push(Rpdo2::default().to_frame(self.nodes[j]));
            self.controlword[j] = cw::DISABLE_VOLTAGE;
        }
    }

    // ---- running -----------------------------------------------------------------------

    fn watchdogs(&mut self, now: Duration) {
        let stale = self.process_data.end_cycle();
        let Life::Running(mode) = &self.life else {
            return;
        };
        if matches!(mode, Mode::QuickStopped { .. }) {
            return;
        }
        let powered = mode.powered();
        let moving = powered || matches!(mode, Mode::Enabling { .. });
        let floating = matches!(mode, Mode::Teaching { hold: None, .. });
        if let Some(r) = self.heartbeat.check(now) {
            self.raise(r);
        }
        if let Some(r) = stale {
            self.raise(r);
        }
        let m = self.measured;
        if powered {
            for joint in 0..MANFRED_DOF {
                match m.drives[joint] {
                    DriveState::OperationEnabled => {}
                    DriveState::Fault | DriveState::FaultReactionActive => {
                        self.raise(StopReason::DriveFault {
                            joint,
                            code: m.error_code[joint],
                            meaning: canopen::emcy::meaning(m.error_code[joint]),
                        })
                    }
                    drive => self.raise(StopReason::DriveDisabled { joint, drive }),
                }
            }
        }
        if moving && m.fresh.iter().all(|&f| f) {
            let flags = m.statusword.map(|sw| sw & SW_FOLLOWING_ERROR != 0);
            let following = self.following.check(&m.position, &flags);
            let motion = self.motion.check(&m.position, &m.velocity, floating);
            if let Some(r) = following.or(motion) {
                self.raise(r);
            }
        }
    }

    fn run_cycle(&mut self, now: Duration) {
        self.watchdogs(now);
        if let Some(reason) = self.alarm.take() {
            self.quick_stop(reason);
        }
        let demand = self.mode_step(now);
        let checked = match demand {
            Some(d) => match self.limits.check(d, &self.measured.position) {
                Ok(d) => Some(d),
                Err(v) => {
                    self.quick_stop(StopReason::LimitViolation {
                        joint: v.joint,
                        what: v.what,
                        value: v.value,
                        limit: v.limit,
                    });
                    self.mode_step(now)
                }
            },
            None => None,
        };
        self.send_cycle(checked);
    }

    fn quick_stop(&mut self, reason: StopReason) {
        if let Life::Running(Mode::QuickStopped { .. }) = self.life {
            return;
        }
        self.set_mode(Mode::QuickStopped { reason });
        self.limits.restart();
    }

    /// Advances the mode by one cycle: sets each drive's controlword and returns the motion
    /// demand, if the mode has one.
    fn mode_step(&mut self, now: Duration) -> Option<Demand> {
        let m = self.measured;
        let Life::Running(mode) = &mut self.life else {
            return None;
        };
        let gravity = |q: &Joints| self.model.dynamics().gravity_torques(q);
        let position_demand = |q: Joints, velocity: Joints| Demand {
            mode: DemandMode::Position,
            position: q,
            velocity,
            torque: gravity(&q),
        };
        let mut next: Option<Mode> = None;
        let mut word = [cw::ENABLE_OPERATION; MANFRED_DOF];
        let demand = match mode {
            Mode::Disabled => {
                word = [cw::DISABLE_VOLTAGE; MANFRED_DOF];
                None
            }
            Mode::QuickStopped { .. } => {
                word = [cw::QUICK_STOP; MANFRED_DOF];
                None
            }
            Mode::Resetting { since } => {
                for ((w, drive), last) in word.iter_mut().zip(m.drives).zip(self.controlword) {
                    // Fault reset acts on the rising edge of bit 7: alternate with 0.
                    *w = match drive {
                        DriveState::Fault if last & cw::FAULT_RESET == 0 => cw::FAULT_RESET,
                        _ => cw::DISABLE_VOLTAGE,
                    };
                }
                if m.drives.iter().all(|&d| d == DriveState::SwitchOnDisabled) {
                    next = Some(Mode::Disabled);
                } else if now.saturating_sub(*since) > self.options.reset_timeout {
                    let joint = m
                        .drives
                        .iter()
                        .position(|&d| d != DriveState::SwitchOnDisabled)
                        .unwrap_or(0);
                    next = Some(Mode::QuickStopped {
                        reason: StopReason::BringUp {
                            step: "fault reset",
                            joint: Some(joint),
                            drive: m.drives[joint],
                        },
                    });
                    word = [cw::QUICK_STOP; MANFRED_DOF];
                }
                None
            }
            Mode::Enabling { target, enablers } => {
                let mut stuck = None;
                let mut all_enabled = true;
                for (j, enabler) in enablers.iter_mut().enumerate() {
                    if m.drives[j] != DriveState::OperationEnabled {
                        target[j] = m.position[j];
                    }
                    let statusword = m.fresh[j].then_some(m.statusword[j]);
                    word[j] = match enabler.step(statusword, now) {
                        Ok(EnableStep::Send(w)) => {
                            all_enabled = false;
                            w
                        }
                        Ok(EnableStep::Wait) => {
                            all_enabled = false;
                            cw::DISABLE_VOLTAGE
                        }
                        Ok(EnableStep::Done) => cw::ENABLE_OPERATION,
                        Err(EnableError::Stuck { .. } | EnableError::Sdo { .. }) => {
                            all_enabled = false;
                            stuck.get_or_insert(j);
                            cw::DISABLE_VOLTAGE
                        }
                    };
                }
                let target = *target;
                let fault = m.drives.iter().position(|&d| d == DriveState::Fault);
                if let Some(joint) = fault {
                    // A drive that faults while being enabled stops everything; the
                    // enabler would reset it, but a fault needs the operator's reset.
                    next = Some(Mode::QuickStopped {
                        reason: StopReason::DriveFault {
                            joint,
                            code: m.error_code[joint],
                            meaning: canopen::emcy::meaning(m.error_code[joint]),
                        },
                    });
                    word = [cw::QUICK_STOP; MANFRED_DOF];
                    None
                } else if let Some(joint) = stuck {
                    next = Some(Mode::QuickStopped {
                        reason: StopReason::BringUp {
                            step: "enable (CiA 402 power state machine)",
                            joint: Some(joint),
                            drive: m.drives[joint],
                        },
                    });
                    word = [cw::QUICK_STOP; MANFRED_DOF];
                    None
                } else {
                    if all_enabled {
                        next = Some(Mode::Holding { hold: target });
                    }
                    Some(position_demand(target, Joints::zeros()))
                }
            }
            Mode::Holding { hold } => Some(position_demand(*hold, Joints::zeros())),
            Mode::Teaching {
                params,
                enabled_until,
                hold,
            } => {
                let floating = enabled_until.is_some_and(|t| now < t);
                match (floating, *hold) {
                    (true, _) => {
                        *hold = None;
                        let smoothing = self.options.friction_smoothing;
                        let qd = m.velocity;
                        let friction = joints_from(|i| {
                            params.friction_compensation
                                * self.coulomb[i]
                                * (qd[i] / smoothing).tanh()
                        });
                        let tau =
                            gravity(&m.position) - params.damping.component_mul(&qd) + friction;
                        Some(Demand {
                            mode: DemandMode::Torque,
                            position: m.position,
                            velocity: Joints::zeros(),
                            torque: tau,
                        })
                    }
                    (false, Some(q)) => Some(position_demand(q, Joints::zeros())),
                    (false, None) => {
                        // The enabling signal just went stale: hold where the arm is.
                        *hold = Some(m.position);
                        Some(position_demand(m.position, Joints::zeros()))
                    }
                }
            }
            Mode::Tracking { trajectory, index } => {
                let points = trajectory.points();
                let i = (*index).min(points.len().saturating_sub(1));
                let point = points.get(i).copied();
                if let Some(track) = &mut self.state.track {
                    track.index = i;
                }
                *index = i + 1;
                match point {
                    Some(p) => {
                        if *index >= points.len() {
                            next = Some(Mode::Holding { hold: p.position });
                        }
                        Some(position_demand(p.position, p.velocity))
                    }
                    None => {
                        next = Some(Mode::Holding {
                            hold: self.last_position_demand.unwrap_or(m.position),
                        });
                        None
                    }
                }
            }
        };
        if let Some(n) = next {
            *mode = n;
        }
        self.controlword_next = word;
        demand
    }

    /// Encodes and queues SYNC and every drive's RPDOs.
    fn send_cycle(&mut self, demand: Option<Demand>) {
        self.tx.push(Sync { counter: None }.to_frame(CobId::SYNC));
        let m = &self.measured;
        let fallback_torque = self.model.dynamics().gravity_torques(&m.position);
        for j in 0..MANFRED_DOF {
            let s = &self.scales[j];
            let word = self.controlword_next[j];
            let (rpdo1, rpdo2) = match &demand {
                Some(d) => {
                    let (op_mode, target_torque, torque_offset) = match d.mode {
                        DemandMode::Position => (mode::CSP, 0, s.torque_to_drive(d.torque[j])),
                        DemandMode::Torque => (mode::CST, s.torque_to_drive(d.torque[j]), 0),
                    };
                    (
                        Rpdo1 {
                            controlword: word,
                            mode: op_mode,
                            target_position: s.position_to_drive(d.position[j]),
                        },
                        Rpdo2 {
                            target_torque,
                            torque_offset,
                            target_velocity: s.velocity_to_drive(d.velocity[j]),
                        },
                    )
                }
                // No motion demand (disabled, stopping, resetting): position mode at the
                // measured pose with gravity feed-forward, so that a drive holding still
                // (quick stop, option 6) holds without a jump.
                None => (
                    Rpdo1 {
                        controlword: word,
                        mode: mode::CSP,
                        target_position: s.position_to_drive(m.position[j]),
                    },
                    Rpdo2 {
                        target_torque: 0,
                        torque_offset: s.torque_to_drive(fallback_torque[j]),
                        target_velocity: 0,
                    },
                ),
            };
            self.tx.push(rpdo1.to_frame(self.nodes[j]));
            self.tx.push(rpdo2.to_frame(self.nodes[j]));
            self.controlword[j] = word;
        }
        let position = demand
            .filter(|d| d.mode == DemandMode::Position)
            .map(|d| d.position);
        self.following.sent(position);
        self.last_position_demand = position;
        self.state.setpoint = match demand {
            Some(d) if d.mode == DemandMode::Torque => d.torque,
            Some(d) => d.position,
            None => self.state.setpoint,
        };
    }

    fn flush(&mut self, bus: &mut dyn CanBus) {
        for frame in &self.tx {
            match bus.send(frame) {
                Ok(()) => {}
                Err(BusError::BusOff { .. }) => {
                    // Nothing more goes out now; the next cycle stops the arm.
                    self.bus_off_pending = true;
                    break;
                }
                Err(_) => self.bus_errors += 1,
            }
        }
        self.tx.clear();
    }

    fn publish(&mut self, now: Duration) {
        let m = &self.measured;
        let s = &mut self.state;
        s.time = now;
        s.bus_errors = self.bus_errors;
        s.phase = match &self.life {
            Life::Offline => Phase::Offline,
            Life::BringingUp(b) => b.phase(),
            Life::Failed(reason) => Phase::QuickStopped { reason: *reason },
            Life::Running(mode) => match mode {
                Mode::Disabled => Phase::Disabled,
                Mode::Enabling { .. } => Phase::BringingUp {
                    step: "enabling",
                    joint: m
                        .drives
                        .iter()
                        .position(|&d| d != DriveState::OperationEnabled),
                },
                Mode::Holding { .. } => Phase::Holding,
                Mode::Teaching { hold, .. } => Phase::Teaching {
                    floating: hold.is_none(),
                },
                Mode::Tracking { .. } => Phase::Tracking,
                Mode::QuickStopped { reason } => Phase::QuickStopped { reason: *reason },
                Mode::Resetting { .. } => Phase::BringingUp {
                    step: "fault reset",
                    joint: m
                        .drives
                        .iter()
                        .position(|&d| d != DriveState::SwitchOnDisabled),
                },
            },
        };
        s.position = m.position;
        s.velocity = m.velocity;
        s.torque = m.torque;
        s.drives = m.drives;
        s.bus = self.bus_state;
        s.tool = self.model.dynamics().tool_pose(&m.position);
    }
}

/// The transport's CAN controller state as the arm publishes it.
fn published(state: canopen::BusState) -> BusState {
    match state {
        canopen::BusState::ErrorActive => BusState::ErrorActive,
        canopen::BusState::ErrorWarning => BusState::ErrorWarning,
        canopen::BusState::ErrorPassive => BusState::ErrorPassive,
        canopen::BusState::BusOff => BusState::BusOff,
    }
}

/// Teach parameters from the arm's config (`[teach]`), for callers that have no others.
pub fn teach_params(config: &ArmConfig) -> TeachParams {
    TeachParams {
        damping: joints_from(|i| config.teach.damping.get(i).copied().unwrap_or(0.0)),
        friction_compensation: config.teach.friction_compensation,
        enabling_timeout: config.teach.enable_timeout,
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
