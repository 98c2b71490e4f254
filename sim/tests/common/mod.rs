//! A minimal CANopen master for the simulator's tests, built from the canopen crate's
//! master-side pieces (NMT frames, the sans-IO SDO client, SYNC, heartbeat producer) and
//! raw RPDO frames, stepped together with the simulated arm on a `SimClock` and an
//! `InProcessBus` (the deterministic co-simulation loop of the design note).
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use arm_model::JointScale;
use arm_model::{ArmModel, Joints};
use canopen::nmt::{HeartbeatProducer, NmtCommand, NmtFrame, NmtState, NmtTarget};
use canopen::sdo::SdoStep;
use canopen::{
    CanBus, CanFrame, Clock, CobId, InProcessBus, InProcessEndpoint, NodeId, ObjectAddr, SdoClient,
    SdoError, SimClock,
};
use sim::{SimConfig, Simulator};

pub const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/arm/manfred.toml");
pub const TICK: Duration = Duration::from_millis(1);
pub const CYCLE: Duration = Duration::from_millis(4);

/// The shipped arm with absolute encoders: the tests of everything but homing read true
/// positions from power-up (`tests/homing.rs` runs the incremental ones).
pub fn config() -> (SimConfig, ArmModel) {
    let (mut config, model) = SimConfig::load(CONFIG).unwrap();
    for j in &mut config.joints {
        j.encoder = arm_model::Encoder::Absolute;
    }
    (config, model)
}

/// What the master sends one drive in a cycle, SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cmd {
    pub cw: u16,
    pub mode: i8,
    /// rad
    pub position: f64,
    /// N m
    pub torque: f64,
    /// N m
    pub offset: f64,
    /// rad/s
    pub velocity: f64,
}

/// What the master last heard from one drive's TPDOs, SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Feedback {
    pub statusword: u16,
    pub mode: i8,
    pub position: f64,
    pub velocity: f64,
    pub torque: f64,
    pub error: u16,
    pub tpdo1_seen: u64,
    pub tpdo2_seen: u64,
}

pub struct Rig {
    pub clock: SimClock,
    pub bus: InProcessBus,
    pub sim: Simulator,
    pub model: ArmModel,
    sim_ep: InProcessEndpoint,
    ep: InProcessEndpoint,
    pub nodes: Vec<NodeId>,
    pub scales: Vec<JointScale>,
    pub feedback: Vec<Feedback>,
    /// Every frame the master received, with the time.
    pub trace: Vec<(Duration, CanFrame)>,
    /// Frames received in the last tick (for SDO transfers).
    inbox: Vec<CanFrame>,
    heartbeat: Option<HeartbeatProducer>,
}

impl Rig {
    pub fn new() -> Rig {
        Rig::with(|_| {})
    }

    pub fn with(tune: impl FnOnce(&mut SimConfig)) -> Rig {
        let (mut config, model) = config();
        tune(&mut config);
        let nodes = config.joints.iter().map(|j| j.node_id).collect();
        let scales = config.joints.iter().map(|j| j.scale).collect();
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        let sim_ep = bus.endpoint().with_name("sim");
        let ep = bus.endpoint().with_name("master");
        let sim = Simulator::new(config, &model).unwrap();
        let mut rig = Rig {
            feedback: vec![Feedback::default(); 6],
            clock,
            bus,
            sim,
            model,
            sim_ep,
            ep,
            nodes,
            scales,
            trace: Vec::new(),
            inbox: Vec::new(),
            heartbeat: None,
        };
        rig.tick(); // boot
        rig
    }

    pub fn now(&self) -> Duration {
        self.clock.now()
    }

    pub fn send(&mut self, f: CanFrame) {
        self.ep.send(&f).unwrap();
    }

    /// One millisecond: the master's heartbeat, the simulator, the master's receive.
    pub fn tick(&mut self) {
        let now = self.clock.now();
        if let Some(hb) = self.heartbeat.as_mut()
            && let Some(f) = hb.poll(now, NmtState::Operational)
        {
            self.ep.send(&f).unwrap();
        }
        self.sim.step(&mut self.sim_ep, now).unwrap();
        self.inbox.clear();
        while let Some(f) = self.ep.recv(Duration::ZERO).unwrap() {
            self.observe(&f, now);
            self.inbox.push(f);
        }
        self.clock.advance(TICK);
    }

    /// Steps the simulator again at the time it reached (no physics substep runs), with
    /// whatever the bus holds; the master's side is not read.
    pub fn step_in_place(&mut self) {
        let t = self.sim.time();
        self.sim.step(&mut self.sim_ep, t).unwrap();
    }

    fn observe(&mut self, f: &CanFrame, now: Duration) {
        self.trace.push((now, *f));
        let id = f.id().raw();
        let d = f.data();
        for (i, n) in self.nodes.iter().enumerate() {
            let n = u16::from(n.get());
            let s = self.scales[i];
            if id == 0x180 + n && d.len() == 7 {
                let fb = &mut self.feedback[i];
                fb.statusword = u16::from_le_bytes([d[0], d[1]]);
                fb.mode = d[2] as i8;
                fb.position = s.position_from_drive(i32::from_le_bytes([d[3], d[4], d[5], d[6]]));
                fb.tpdo1_seen += 1;
            } else if id == 0x280 + n && d.len() == 8 {
                let fb = &mut self.feedback[i];
                fb.velocity = s.velocity_from_drive(i32::from_le_bytes([d[0], d[1], d[2], d[3]]));
                fb.torque = s.torque_from_drive(i16::from_le_bytes([d[4], d[5]]));
                fb.error = u16::from_le_bytes([d[6], d[7]]);
                fb.tpdo2_seen += 1;
            }
        }
    }

    pub fn run_for(&mut self, d: Duration) {
        let end = self.now() + d;
        while self.now() < end {
            self.tick();
        }
    }

    /// Produces the master's heartbeat (node 0x7F) every `period` from now on.
    pub fn start_heartbeat(&mut self, period: Duration) {
        let ms = period.as_millis() as u16;
        self.heartbeat = Some(HeartbeatProducer::new(
            NodeId::new(0x7F).unwrap(),
            ms,
            self.now(),
        ));
    }

    pub fn stop_heartbeat(&mut self) {
        self.heartbeat = None;
    }

    pub fn nmt(&mut self, command: NmtCommand, target: NmtTarget) {
        self.send(NmtFrame { command, target }.to_frame());
    }

    /// NMT start all, a few ms for it to take.
    pub fn start_all(&mut self) {
        self.nmt(NmtCommand::Start, NmtTarget::All);
        self.run_for(Duration::from_millis(2));
    }

    fn sdo(
        &mut self,
        node: NodeId,
        first: impl FnOnce(&mut SdoClient, Duration) -> CanFrame,
    ) -> Result<Vec<u8>, SdoError> {
        let mut client = SdoClient::new(node);
        let f = first(&mut client, self.now());
        self.send(f);
        for _ in 0..2000 {
            self.tick();
            let now = self.now();
            let frames = self.inbox.clone();
            for f in frames {
                match client.handle_frame(&f, now) {
                    SdoStep::Pending => {}
                    SdoStep::Send(f) => self.send(f),
                    SdoStep::Uploaded(d) => return Ok(d),
                    SdoStep::Downloaded => return Ok(Vec::new()),
                    SdoStep::Failed { error, abort } => {
                        if let Some(a) = abort {
                            self.send(a);
                        }
                        return Err(error);
                    }
                }
            }
            if let SdoStep::Failed { error, .. } = client.poll(now) {
                return Err(error);
            }
        }
        panic!("SDO transfer with {node} never ended");
    }

    pub fn upload(&mut self, node: NodeId, addr: ObjectAddr) -> Result<Vec<u8>, SdoError> {
        self.sdo(node, |c, now| c.start_upload(addr, now).unwrap())
    }

    pub fn download(
        &mut self,
        node: NodeId,
        addr: ObjectAddr,
        data: &[u8],
    ) -> Result<(), SdoError> {
        self.sdo(node, |c, now| c.start_download(addr, data, now).unwrap())
            .map(|_| ())
    }

    pub fn read_u16(&mut self, node: NodeId, addr: ObjectAddr) -> u16 {
        let b = self.upload(node, addr).unwrap();
        u16::from_le_bytes(b.try_into().unwrap())
    }

    pub fn read_u32(&mut self, node: NodeId, addr: ObjectAddr) -> u32 {
        let b = self.upload(node, addr).unwrap();
        u32::from_le_bytes(b.try_into().unwrap())
    }

    pub fn read_i32(&mut self, node: NodeId, addr: ObjectAddr) -> i32 {
        let b = self.upload(node, addr).unwrap();
        i32::from_le_bytes(b.try_into().unwrap())
    }

    /// SYNC, then each drive's RPDO1 and RPDO2 carrying `cmds` (applied at the next SYNC).
    pub fn cycle(&mut self, cmds: &[Cmd]) {
        self.send(CanFrame::with_data(CobId::SYNC, []));
        for (i, c) in cmds.iter().enumerate() {
            let n = u16::from(self.nodes[i].get());
            let s = self.scales[i];
            let mut r1 = Vec::with_capacity(7);
            r1.extend_from_slice(&c.cw.to_le_bytes());
            r1.push(c.mode as u8);
            r1.extend_from_slice(&s.position_to_drive(c.position).to_le_bytes());
            self.send(CanFrame::new(CobId::new(0x200 + n).unwrap(), &r1).unwrap());
            let mut r2 = Vec::with_capacity(8);
            r2.extend_from_slice(&s.torque_to_drive(c.torque).to_le_bytes());
            r2.extend_from_slice(&s.torque_to_drive(c.offset).to_le_bytes());
            r2.extend_from_slice(&s.position_to_drive(c.velocity).to_le_bytes());
            self.send(CanFrame::new(CobId::new(0x300 + n).unwrap(), &r2).unwrap());
        }
    }

    /// Runs cycles for `d`: each cycle `f(rig time, feedback)` gives the commands.
    pub fn run_cycles(
        &mut self,
        d: Duration,
        mut f: impl FnMut(Duration, &[Feedback], &ArmModel) -> Vec<Cmd>,
    ) {
        let end = self.now() + d;
        while self.now() < end {
            let cmds = f(self.now(), &self.feedback, &self.model);
            self.cycle(&cmds);
            for _ in 0..(CYCLE.as_millis() / TICK.as_millis()) {
                self.tick();
            }
        }
    }

    /// Positions from the latest TPDOs.
    pub fn q_feedback(&self) -> Joints {
        Joints::from_fn(|i, _| self.feedback[i].position)
    }

    /// Brings every drive to operation enabled in `mode` through RPDOs, holding the
    /// current pose with gravity feed-forward (the driver's bring-up, minus the SDO part).
    pub fn enable_all(&mut self, mode: i8) {
        self.start_all();
        for cw in [0x06u16, 0x07, 0x0F] {
            self.run_cycles(CYCLE * 3, |_, fb, m| hold(fb, m, cw, mode));
        }
        for (i, fb) in self.feedback.iter().enumerate() {
            assert_eq!(
                fb.statusword & 0x6F,
                0x27,
                "joint {i} not enabled: {:#06x}",
                fb.statusword
            );
        }
    }
}

/// Commands that hold the measured pose: CSP at q with g(q) fed forward (CST: g(q)).
pub fn hold(fb: &[Feedback], model: &ArmModel, cw: u16, mode: i8) -> Vec<Cmd> {
    let q = Joints::from_fn(|i, _| fb[i].position);
    let g = model.dynamics().gravity_torques(&q);
    (0..6)
        .map(|i| Cmd {
            cw,
            mode,
            position: q[i],
            torque: if mode == 10 { g[i] } else { 0.0 },
            offset: if mode == 10 { 0.0 } else { g[i] },
            velocity: 0.0,
        })
        .collect()
}

/// Frames of one COB-ID in a trace.
pub fn frames_of(trace: &[(Duration, CanFrame)], id: u16) -> Vec<(Duration, CanFrame)> {
    trace
        .iter()
        .filter(|(_, f)| f.id().raw() == id)
        .copied()
        .collect()
}

/// Statuswords of `node` seen in TPDO1, consecutive repeats removed.
pub fn statusword_trace(trace: &[(Duration, CanFrame)], node: NodeId) -> Vec<u16> {
    let mut out: Vec<u16> = Vec::new();
    for (_, f) in frames_of(trace, 0x180 + u16::from(node.get())) {
        let d = f.data();
        let sw = u16::from_le_bytes([d[0], d[1]]);
        if out.last() != Some(&sw) {
            out.push(sw);
        }
    }
    out
}
