//! `Simulator`: the six drive nodes, the plant, the hand and the fault injector, stepped by
//! time. It sees the bus only through `CanBus`, as real drives do: frames in, frames out.
//!
//! Timing: [`Simulator::step`] first integrates the plant up to `now` in physics periods (the
//! drives' loops sampled at the start of each), then feeds every frame due at `now` to every
//! node (a SYNC samples the TPDOs from the state at `now`), then lets the nodes do their
//! time-driven work and sends what they produced.

use std::sync::Arc;
use std::time::Duration;

use arm_model::{ArmModel, Dynamics, Joints};
use canopen::{BusError, CanBus, CanFrame, CobId, NmtState, NodeId};
use nalgebra::Vector3;

use crate::config::SimConfig;
use crate::drive::{Drive, Measured, PowerState};
use crate::error::SimError;
use crate::faults::{Fault, NodeFaults, Rng};
use crate::hand::{Hand, HandTarget};
use crate::plant::{self, Plant, dynamics_error};

/// Consecutive failed sends (other than bus-off) after which `step` gives up on the bus.
const MAX_SEND_FAILURES: u32 = 100;

/// Counters since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimStats {
    /// Physics substeps integrated.
    pub substeps: u64,
    /// Frames received from the bus.
    pub frames_in: u64,
    /// Frames sent to the bus.
    pub frames_out: u64,
    /// Frames dropped by injected faults (dead node, silent heartbeat, loss).
    pub frames_dropped: u64,
    /// Sends that failed (bus-off or the interface).
    pub send_errors: u64,
    /// Simulated time skipped because a caller fell further behind than `max_catch_up`.
    pub skipped: Duration,
}

/// One drive as seen from outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveSnapshot {
    /// Node id.
    pub node_id: NodeId,
    /// NMT state.
    pub nmt: NmtState,
    /// CiA 402 power state.
    pub state: PowerState,
    /// Mode of operation in force.
    pub mode: i8,
    /// Statusword.
    pub statusword: u16,
    /// 0x603F.
    pub error_code: u16,
    /// Powered off by fault injection.
    pub dead: bool,
}

/// The simulated arm's state, the ground truth a test compares the driver's view with.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSnapshot {
    /// Simulated time of the plant.
    pub time: Duration,
    /// Joint positions, rad.
    pub q: Joints,
    /// Joint velocities, rad/s.
    pub qd: Joints,
    /// Motor torques applied, N m.
    pub motor_torque: Joints,
    /// Joint torques from the hand, N m.
    pub external_torque: Joints,
    /// Tool origin in the root frame, m.
    pub tool_position: Vector3<f64>,
    /// Where the hand pulls the tool, m (`None`: hand off).
    pub hand_target: Option<Vector3<f64>>,
    /// Force of the hand on the tool, N.
    pub hand_force: Vector3<f64>,
    /// Kinetic energy (rotors included), J.
    pub kinetic_energy: f64,
    /// Potential energy, J.
    pub potential_energy: f64,
    /// The drives, root to tool.
    pub drives: Vec<DriveSnapshot>,
    /// Counters.
    pub stats: SimStats,
}

/// A [`SimSnapshot`] before the parts computed from the arm model (tool position, energies):
/// what the wall-clock runner publishes every few milliseconds, cheap to take (a copy of the
/// state and of a handle on the model). Whoever reads it completes it, at its own rate.
#[derive(Debug, Clone)]
pub struct RawSnapshot {
    /// Everything but the model's parts, which are zero here.
    state: SimSnapshot,
    /// The model the plant ran on when it was taken (payload included).
    model: Arc<EnergyModel>,
}

/// What the parts of a snapshot computed from the model depend on besides the joints' state.
#[derive(Debug, Clone)]
struct EnergyModel {
    dynamics: Dynamics<6>,
    armature: Joints,
}

impl EnergyModel {
    fn of(plant: &Plant) -> EnergyModel {
        EnergyModel {
            dynamics: plant.dynamics().clone(),
            armature: *plant.armature(),
        }
    }
}

impl RawSnapshot {
    /// The whole snapshot: the tool position and the energies for the joints' state, on
    /// the model in force when it was taken (the values [`Simulator::snapshot`] gives then).
    pub fn complete(&self) -> SimSnapshot {
        let mut snap = self.state.clone();
        derive(&mut snap, &self.model.dynamics, &self.model.armature);
        snap
    }

    /// Simulated time it was taken at.
    pub fn time(&self) -> Duration {
        self.state.time
    }
}

/// Fills in the parts of `snap` computed from the model (`dynamics`, the rotors' `armature`),
/// for `snap.q` and `snap.qd`.
fn derive(snap: &mut SimSnapshot, dynamics: &Dynamics<6>, armature: &Joints) {
    snap.tool_position = dynamics.tool_pose(&snap.q).translation.vector;
    snap.kinetic_energy = plant::kinetic_energy(dynamics, armature, &snap.q, &snap.qd);
    snap.potential_energy = dynamics.potential_energy(&snap.q);
}

/// The simulated arm.
#[derive(Debug)]
pub struct Simulator {
    config: SimConfig,
    plant: Plant,
    drives: Vec<Drive>,
    faults: Vec<NodeFaults>,
    hand: Hand,
    rng: Rng,
    t: Option<Duration>,
    pending: Vec<(Duration, CanFrame)>,
    meas: Vec<Measured>,
    tau_motor: Joints,
    tau_ext: Joints,
    stats: SimStats,
    send_failures: u32,
    bus_off: bool,
    /// `meas` is what the encoders read now and every drive's dictionary holds its actual
    /// values for it: cleared by whatever moves the plant or changes a drive without the
    /// drive refreshing them itself, so `advance` re-measures only then.
    actuals_current: bool,
    /// The plant's model, shared with raw snapshots: replaced whenever the plant's changes
    /// (a payload on or off).
    shared_model: Arc<EnergyModel>,
}

impl Simulator {
    /// The arm of `config`, moving the bodies of `model`, at rest at `config.start` with its
    /// brakes on. The nodes boot at the first [`Simulator::step`].
    pub fn new(config: SimConfig, model: &ArmModel) -> Result<Simulator, SimError> {
        config.validate()?;
        let mut dynamics = model.dynamics().clone();
        dynamics
            .set_payload(config.payload)
            .map_err(SimError::Payload)?;
        let plant = Plant::new(dynamics, &config);
        let shared_model = Arc::new(EnergyModel::of(&plant));
        let drives = (0..config.joints.len())
            .map(|i| {
                Drive::new(&config, i).ok_or_else(|| SimError::NoSuchDrive {
                    what: format!("joint {i}"),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let n = drives.len();
        let mut sim = Simulator {
            hand: Hand::new(config.hand),
            rng: Rng::new(config.seed),
            plant,
            drives,
            faults: vec![NodeFaults::default(); n],
            t: None,
            pending: Vec::new(),
            meas: Vec::with_capacity(n),
            tau_motor: Joints::zeros(),
            tau_ext: Joints::zeros(),
            stats: SimStats::default(),
            send_failures: 0,
            bus_off: false,
            actuals_current: false,
            shared_model,
            config,
        };
        sim.measure();
        Ok(sim)
    }

    /// Loads `config/arm/*.toml`, its URDF, and builds the arm with default settings.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Simulator, SimError> {
        let (config, model) = SimConfig::load(path)?;
        Simulator::new(config, &model)
    }

    /// The settings it runs on.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The plant (ground truth: positions, energies, the dynamics with any payload).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The drive with node id `node`.
    pub fn drive(&self, node: NodeId) -> Option<&Drive> {
        self.drives.iter().find(|d| d.node_id() == node)
    }

    /// The drives, root to tool.
    pub fn drives(&self) -> &[Drive] {
        &self.drives
    }

    /// Simulated time reached (zero before the first step).
    pub fn time(&self) -> Duration {
        self.t.unwrap_or_default()
    }

    /// Counters.
    pub fn stats(&self) -> SimStats {
        self.stats
    }

    /// Tool origin now, m.
    pub fn tool_position(&self) -> Vector3<f64> {
        self.plant
            .dynamics()
            .tool_pose(self.plant.q())
            .translation
            .vector
    }

    /// Runs the arm up to `now`: integrates the plant, handles every frame due on `bus`,
    /// does the nodes' time-driven work and sends their frames.
    pub fn step(&mut self, bus: &mut dyn CanBus, now: Duration) -> Result<(), SimError> {
        self.advance(now)?;
        loop {
            match bus.recv(Duration::ZERO) {
                Ok(Some(f)) => self.deliver(&f, now),
                Ok(None) => break,
                Err(BusError::BusOff { .. }) => {
                    self.on_bus_off(now);
                    break;
                }
                Err(e) => return Err(e.into()),
            }
        }
        self.poll(now);
        self.flush(bus, now)
    }

    /// Handles one frame received at `now` (for a caller that blocks on the bus itself, as
    /// the wall-clock runner does), integrating the plant up to `now` first.
    pub fn handle(
        &mut self,
        bus: &mut dyn CanBus,
        frame: &CanFrame,
        now: Duration,
    ) -> Result<(), SimError> {
        self.advance(now)?;
        self.deliver(frame, now);
        self.flush(bus, now)
    }

    fn boot(&mut self, now: Duration) {
        self.t = Some(now);
        for i in 0..self.drives.len() {
            if !self.faults[i].dead {
                self.drives[i].boot(now, &self.meas[i]);
            }
        }
        self.collect(now);
    }

    /// Integrates the plant up to `now` (whole physics periods).
    fn advance(&mut self, now: Duration) -> Result<(), SimError> {
        let Some(mut t) = self.t else {
            self.boot(now);
            return Ok(());
        };
        let dt = self.config.physics_period;
        if now > t + self.config.max_catch_up {
            let skip = now - self.config.max_catch_up - t;
            self.stats.skipped += skip;
            t += skip;
        }
        while t + dt <= now {
            self.substep(t, dt)?;
            t += dt;
        }
        self.t = Some(t);
        // A noisy encoder reads anew each time (and draws from the shared generator).
        let noisy = self.faults.iter().any(|f| f.encoder_sigma > 0.0);
        if self.actuals_current && !noisy {
            return Ok(());
        }
        self.measure();
        for (d, m) in self.drives.iter_mut().zip(&self.meas) {
            d.write_actuals(m);
        }
        self.actuals_current = true;
        Ok(())
    }

    /// What each encoder reads now.
    fn measure(&mut self) {
        self.meas.clear();
        let (q, qd) = (*self.plant.q(), *self.plant.qd());
        for (i, j) in self.config.joints.iter().enumerate() {
            let sigma = self.faults.get(i).map_or(0.0, |f| f.encoder_sigma);
            let noise = if sigma > 0.0 {
                self.rng.normal() * sigma
            } else {
                0.0
            };
            let inc = j.scale.position_to_drive(q[i] + noise);
            let vel = j.scale.position_to_drive(qd[i]);
            self.meas.push(Measured {
                increments: inc,
                q: j.scale.position_from_drive(inc),
                velocity_increments: vel,
                qd: j.scale.velocity_from_drive(vel),
            });
        }
    }

    fn substep(&mut self, t: Duration, dt: Duration) -> Result<(), SimError> {
        self.actuals_current = false;
        self.measure();
        let mut locked = [false; 6];
        for (i, lock) in locked.iter_mut().enumerate() {
            let alive = !self.faults[i].dead;
            self.tau_motor[i] = if alive {
                self.drives[i].control(t, &self.meas[i])
            } else {
                0.0
            };
            let powered = alive && self.drives[i].powered();
            *lock = self.config.brakes && !powered;
        }
        let h = dt.as_secs_f64();
        for (d, f) in self.drives.iter_mut().zip(&self.faults) {
            // A dead node's dictionary stands still, its last reading with it.
            if !f.dead {
                d.integrate_torque(h);
            }
        }
        self.tau_ext = Joints::zeros();
        if self.hand.is_engaged() {
            let q = *self.plant.q();
            let d = self.plant.dynamics();
            let p = d.tool_pose(&q).translation.vector;
            let jac = d.tool_jacobian(&q);
            let lin = jac.fixed_rows::<3>(0);
            let v = lin * self.plant.qd();
            let f = self.hand.force_at(t, &p, &v);
            self.tau_ext = lin.transpose() * f;
            self.hand.advance(h);
        }
        let tau = self.tau_motor + self.tau_ext;
        self.plant
            .step(h, &tau, &locked)
            .map_err(|e| dynamics_error(t.as_secs_f64(), e))?;
        self.stats.substeps += 1;
        Ok(())
    }

    fn deliver(&mut self, frame: &CanFrame, now: Duration) {
        self.stats.frames_in += 1;
        for i in 0..self.drives.len() {
            if !self.faults[i].dead {
                self.drives[i].handle_frame(frame, now, &self.meas[i]);
            }
        }
        self.collect(now);
    }

    fn poll(&mut self, now: Duration) {
        for i in 0..self.drives.len() {
            if !self.faults[i].dead {
                self.drives[i].poll(now, &self.meas[i]);
                self.drives[i].write_actuals(&self.meas[i]);
            }
        }
        self.collect(now);
    }

    fn on_bus_off(&mut self, now: Duration) {
        if self.bus_off {
            return;
        }
        self.bus_off = true;
        self.actuals_current = false;
        for i in 0..self.drives.len() {
            if !self.faults[i].dead {
                self.drives[i].bus_off(now, &self.meas[i]);
            }
        }
    }

    /// Moves the nodes' frames into the send queue through the injected faults.
    fn collect(&mut self, now: Duration) {
        for i in 0..self.drives.len() {
            let f = self.faults[i];
            let heartbeat = CobId::heartbeat(self.drives[i].node_id());
            for frame in self.drives[i].drain_frames() {
                let drop = f.dead
                    || (f.heartbeat_silent && frame.id() == heartbeat)
                    || (f.loss > 0.0 && self.rng.unit() < f.loss);
                if drop {
                    self.stats.frames_dropped += 1;
                } else {
                    self.pending.push((now + f.delay, frame));
                }
            }
        }
    }

    fn flush(&mut self, bus: &mut dyn CanBus, now: Duration) -> Result<(), SimError> {
        let mut i = 0;
        while i < self.pending.len() {
            if self.pending[i].0 > now {
                i += 1;
                continue;
            }
            let (_, frame) = self.pending.remove(i);
            match bus.send(&frame) {
                Ok(()) => {
                    self.stats.frames_out += 1;
                    self.send_failures = 0;
                    self.bus_off = false;
                }
                Err(BusError::BusOff { .. }) => {
                    self.stats.send_errors += 1;
                    self.on_bus_off(now);
                }
                Err(e) => {
                    self.stats.send_errors += 1;
                    self.send_failures += 1;
                    if self.send_failures >= MAX_SEND_FAILURES {
                        return Err(e.into());
                    }
                }
            }
        }
        Ok(())
    }

    /// Sets what the hand does, from now on.
    pub fn set_hand_target(&mut self, target: HandTarget) {
        let tool = self.tool_position();
        self.hand.set(target, self.time(), tool);
    }

    /// Jogs the hand at `velocity` m/s (grabbing the tool where it is if the hand was not
    /// jogging); zero stops the target and keeps holding.
    pub fn jog(&mut self, velocity: Vector3<f64>) {
        self.set_hand_target(HandTarget::Jog(velocity));
    }

    /// Lets go of the arm.
    pub fn release_hand(&mut self) {
        self.set_hand_target(HandTarget::Free);
    }

    fn joint_of(&self, node: NodeId) -> Result<usize, SimError> {
        self.drives
            .iter()
            .position(|d| d.node_id() == node)
            .ok_or_else(|| SimError::NoSuchDrive {
                what: node.to_string(),
            })
    }

    fn joints_of(&self, node: Option<NodeId>) -> Result<Vec<usize>, SimError> {
        match node {
            None => Ok((0..self.drives.len()).collect()),
            Some(n) => self.joint_of(n).map(|i| vec![i]),
        }
    }

    /// Switches a fault on.
    pub fn inject(&mut self, fault: Fault) -> Result<(), SimError> {
        self.actuals_current = false;
        match fault {
            Fault::NodeDead(node) => {
                let i = self.joint_of(node)?;
                self.faults[i].dead = true;
                self.drives[i].power_loss();
            }
            Fault::HeartbeatSilent(node) => {
                let i = self.joint_of(node)?;
                self.faults[i].heartbeat_silent = true;
            }
            Fault::DelayFrames { node, delay } => {
                for i in self.joints_of(node)? {
                    self.faults[i].delay = delay;
                }
            }
            Fault::LoseFrames { node, probability } => {
                let p = if probability.is_nan() {
                    0.0
                } else {
                    probability.clamp(0.0, 1.0)
                };
                for i in self.joints_of(node)? {
                    self.faults[i].loss = p;
                }
            }
            Fault::EncoderNoise { node, sigma } => {
                if !(sigma.is_finite() && sigma >= 0.0) {
                    return Err(SimError::Config {
                        field: "encoder noise".into(),
                        message: format!("sigma {sigma} rad must be >= 0"),
                    });
                }
                for i in self.joints_of(node)? {
                    self.faults[i].encoder_sigma = sigma;
                }
            }
            Fault::Payload(p) => {
                self.plant
                    .dynamics_mut()
                    .set_payload(Some(p))
                    .map_err(SimError::Payload)?;
                self.shared_model = Arc::new(EnergyModel::of(&self.plant));
            }
        }
        Ok(())
    }

    /// Clears every fault: dead nodes power up again (and boot), an injected payload gives
    /// way to the configured one ([`SimConfig::payload`]).
    pub fn clear_faults(&mut self) -> Result<(), SimError> {
        self.actuals_current = false;
        let now = self.time();
        for i in 0..self.drives.len() {
            if self.faults[i].dead {
                let mut d = Drive::new(&self.config, i).ok_or_else(|| SimError::NoSuchDrive {
                    what: format!("joint {i}"),
                })?;
                if self.t.is_some() {
                    d.boot(now, &self.meas[i]);
                }
                self.drives[i] = d;
            }
            self.faults[i] = NodeFaults::default();
        }
        self.collect(now);
        let cleared = self
            .plant
            .dynamics_mut()
            .set_payload(self.config.payload)
            .map_err(SimError::Payload);
        self.shared_model = Arc::new(EnergyModel::of(&self.plant));
        cleared
    }

    /// The faults in force on each node, root to tool.
    pub fn faults(&self) -> &[NodeFaults] {
        &self.faults
    }

    /// The state now.
    pub fn snapshot(&self) -> SimSnapshot {
        let mut snap = self.state();
        derive(&mut snap, self.plant.dynamics(), self.plant.armature());
        snap
    }

    /// The state now, the model's parts left for the reader to compute (see
    /// [`RawSnapshot`]).
    pub fn raw_snapshot(&self) -> RawSnapshot {
        RawSnapshot {
            state: self.state(),
            model: Arc::clone(&self.shared_model),
        }
    }

    /// The state now, with zeros for the parts computed from the model.
    fn state(&self) -> SimSnapshot {
        SimSnapshot {
            time: self.time(),
            q: *self.plant.q(),
            qd: *self.plant.qd(),
            motor_torque: self.tau_motor,
            external_torque: self.tau_ext,
            tool_position: Vector3::zeros(),
            hand_target: self.hand.target().map(|t| t.0),
            hand_force: self.hand.force(),
            kinetic_energy: 0.0,
            potential_energy: 0.0,
            drives: self
                .drives
                .iter()
                .zip(&self.faults)
                .map(|(d, f)| DriveSnapshot {
                    node_id: d.node_id(),
                    nmt: d.nmt_state(),
                    state: d.state(),
                    mode: d.mode(),
                    statusword: d.statusword(),
                    error_code: d.error_code(),
                    dead: f.dead,
                })
                .collect(),
            stats: self.stats,
        }
    }
}
