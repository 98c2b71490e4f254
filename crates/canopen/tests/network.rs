//! A master and a CiA 402 device node on the in-process bus, through the public API only:
//! on simulated time in one thread (the way the driver's tests run), and on the wall clock
//! with the device in its own thread (the way the blocking helpers are used).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use canopen::cia402::device::{self as drive, Drive402};
use canopen::cia402::master::{EnableError, EnableStep, Enabler, enable_operation};
use canopen::cia402::{self, Mode, State, obj};
use canopen::emcy::Emergency;
use canopen::nmt::{HeartbeatConsumer, HeartbeatEvent, NmtCommand, NmtFrame, NmtTarget};
use canopen::od::comm::{self, CommProfile, Identity};
use canopen::pdo::config::{BatchStep, SdoBatch, remap_writes};
use canopen::pdo::{PdoMapping, sign_extend};
use canopen::sync::SyncProducer;
use canopen::{
    CanBus, CanFrame, Clock, CobId, DeviceNode, InProcessBus, InProcessEndpoint, Message, NmtState,
    NodeEvent, NodeId, ObjectAddr, Outbox, SdoClient, SimClock, SystemClock,
};

const DRIVE: NodeId = match NodeId::new(3) {
    Some(n) => n,
    None => NodeId::MIN,
};
const MASTER: NodeId = match NodeId::new(1) {
    Some(n) => n,
    None => NodeId::MIN,
};
const NAME: &str = "Marcha simulated joint drive 3";

/// One simulated joint: a DeviceNode with the CiA 402 objects, its power state machine,
/// and "physics" that makes the position follow the CSP target.
struct Joint {
    node: DeviceNode,
    drive: Drive402,
    bus: InProcessEndpoint,
    out: Outbox,
    events: Vec<NodeEvent>,
}

impl Joint {
    fn new(bus: InProcessEndpoint) -> Joint {
        let mut od = comm::dictionary(
            DRIVE,
            &CommProfile {
                device_type: cia402::DEVICE_TYPE_SERVO,
                device_name: NAME.into(),
                identity: Identity {
                    vendor_id: 0xFB,
                    product_code: 0x6050,
                    revision: 1,
                    serial: 3,
                },
                heartbeat_ms: 100,
                ..CommProfile::default()
            },
        );
        drive::add_objects(
            &mut od,
            &[
                Mode::CyclicSyncPosition,
                Mode::CyclicSyncVelocity,
                Mode::CyclicSyncTorque,
            ],
            1500,
        );
        let mut node = DeviceNode::new(DRIVE, od);
        node.set_write_guard(drive::write_guard());
        let mut drive = Drive402::new();
        drive.machine().set_status_bits(0x0200, 0x0200); // remote
        Joint {
            node,
            drive,
            bus,
            out: Outbox::new(),
            events: Vec::new(),
        }
    }

    fn boot(&mut self, now: Duration) {
        self.node.start(now, &mut self.out);
        self.drive.machine().init_complete();
        self.drive.publish(self.node.od_mut());
        self.flush();
    }

    fn flush(&mut self) {
        for f in self.out.frames.drain(..) {
            self.bus.send(&f).unwrap();
        }
        self.events.append(&mut self.out.events);
    }

    /// Everything due at `now`: received frames, the state machine, physics, timers.
    fn step(&mut self, now: Duration) {
        while let Some(f) = self.bus.recv(Duration::ZERO).unwrap() {
            self.node.handle_frame(&f, now, &mut self.out);
        }
        // The controlword is a level: running the machine every step is enough.
        self.drive.update(self.node.od_mut());
        if self.drive.machine().drive_enabled()
            && self.drive.mode(self.node.od()) == Some(Mode::CyclicSyncPosition)
        {
            let target = self.node.od().get::<i32>(obj::TARGET_POSITION).unwrap();
            self.node
                .od_mut()
                .put(obj::POSITION_ACTUAL, target)
                .unwrap();
        }
        self.node.poll(now, &mut self.out);
        if self
            .out
            .events
            .iter()
            .any(|e| matches!(e, NodeEvent::HeartbeatLost { .. }))
        {
            // The application's reaction to a dead master: a fault (quick stop ramp).
            self.drive.machine().fault(canopen::emcy::code::HEARTBEAT);
            self.drive.publish(self.node.od_mut());
        }
        self.flush();
    }
}

/// The master's side of the same bus, stepping on the same simulated clock.
struct Net {
    clock: SimClock,
    master: InProcessEndpoint,
    joint: Joint,
    tap: InProcessEndpoint,
}

impl Net {
    fn new() -> Net {
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        let master = bus.endpoint().with_name("master");
        let tap = bus.endpoint();
        let joint = Joint::new(bus.endpoint().with_name("joint3"));
        Net {
            clock,
            master,
            joint,
            tap,
        }
    }

    fn now(&self) -> Duration {
        self.clock.now()
    }

    /// Advances 1 ms and lets the device run; returns what the master received.
    fn tick(&mut self) -> Vec<CanFrame> {
        self.clock.advance(Duration::from_millis(1));
        let now = self.now();
        self.joint.step(now);
        let mut got = Vec::new();
        while let Some(f) = self.master.recv(Duration::ZERO).unwrap() {
            got.push(f);
        }
        got
    }

    fn send(&mut self, f: &CanFrame) {
        self.master.send(f).unwrap();
    }

    /// Runs an SDO batch to its end, sans-IO.
    fn batch(&mut self, batch: &mut SdoBatch) {
        let mut step = batch.start(self.now());
        for _ in 0..10_000 {
            match step {
                BatchStep::Done => return,
                BatchStep::Send(f) => self.send(&f),
                BatchStep::Pending => {}
                BatchStep::Failed { index, error, .. } => panic!("write #{index}: {error}"),
            }
            step = BatchStep::Pending;
            for f in self.tick() {
                match batch.handle_frame(&f, self.now()) {
                    BatchStep::Pending => {}
                    s => step = s,
                }
            }
            if matches!(step, BatchStep::Pending) {
                step = batch.poll(self.now());
            }
        }
        panic!("batch did not finish");
    }
}

#[test]
fn bring_up_remap_enable_and_stream_csp_on_simulated_time() {
    let mut net = Net::new();
    let mut hb = HeartbeatConsumer::new();
    hb.watch_from(DRIVE, Duration::from_millis(250), net.now());
    net.joint.boot(net.now());

    // Boot-up, then heartbeats every 100 ms in pre-operational.
    let mut events = Vec::new();
    for _ in 0..250 {
        for f in net.tick() {
            events.extend(hb.handle_frame(&f, net.now()));
        }
        events.extend(hb.poll(net.now()));
    }
    assert_eq!(
        events,
        [
            HeartbeatEvent::BootUp { node: DRIVE },
            HeartbeatEvent::StateChanged {
                node: DRIVE,
                from: Some(NmtState::BootUp),
                to: NmtState::PreOperational
            }
        ]
    );
    let wire: Vec<String> = std::iter::from_fn(|| net.tap.recv(Duration::ZERO).unwrap())
        .map(|f| f.to_string())
        .collect();
    assert_eq!(wire, ["703#00", "703#7F", "703#7F"]);

    // Remap the typical CSP/CST PDOs by SDO, set CSP, make the drive watch our heartbeat.
    let mut writes = Vec::new();
    for setup in cia402::typical_pdos() {
        writes.extend(remap_writes(DRIVE, &setup).unwrap());
    }
    let mut batch = SdoBatch::new(SdoClient::new(DRIVE), writes);
    net.batch(&mut batch);
    // Per PDO: disable, sub0 = 0, the entries, sub0 = N, type, enable (+ inhibit and
    // timer for TPDOs): 3 entries each -> 8 + 8 + 10 + 10.
    assert_eq!(batch.completed(), 36);
    let client = batch.into_client();
    let hb_entry = canopen::nmt::ConsumerEntry {
        node: MASTER,
        timeout_ms: 50,
    };
    let mut batch = SdoBatch::new(
        client,
        vec![
            canopen::pdo::config::SdoWrite {
                addr: obj::MODES_OF_OPERATION,
                data: vec![8],
            },
            canopen::pdo::config::SdoWrite {
                addr: ObjectAddr::new(0x1016, 1),
                data: hb_entry.to_u32().to_le_bytes().to_vec(),
            },
        ],
    );
    net.batch(&mut batch);

    // Start the node, then run 4 ms SYNC cycles: TPDO1 carries statusword + position, the
    // enabler answers with controlwords in RPDO1, then stream a CSP ramp.
    net.send(
        &NmtFrame {
            command: NmtCommand::Start,
            target: NmtTarget::Node(DRIVE),
        }
        .to_frame(),
    );
    let tpdo1 = PdoMapping::new(cia402::typical_pdos()[2].mapping.clone()).unwrap();
    let rpdo1 = PdoMapping::new(cia402::typical_pdos()[0].mapping.clone()).unwrap();
    let mut sync = SyncProducer::new(Duration::from_millis(4), net.now());
    let mut master_hb = canopen::nmt::HeartbeatProducer::new(MASTER, 20, net.now());
    let mut enabler = Enabler::new(DRIVE, Duration::from_millis(200));
    let mut controlword = 0u16;
    let mut target: i32 = 0;
    let mut trace: Vec<u16> = Vec::new();
    let mut positions = Vec::new();
    let mut enabled_at = None;
    for _ in 0..400 {
        let mut frames = net.tick();
        let now = net.now();
        // Our own heartbeat, which the drive now consumes.
        if let Some(h) = master_hb.poll(now, NmtState::Operational) {
            net.send(&h);
        }
        if let Some(s) = sync.poll(now) {
            net.send(&s);
            frames.extend(net.tick());
            let mut statusword = None;
            for f in &frames {
                if let Ok(Message::Pdo {
                    number: 1,
                    node,
                    frame,
                    ..
                }) = Message::decode(f)
                    && node == DRIVE
                    && frame.id() == CobId::new(0x183).unwrap()
                {
                    let v = tpdo1.unpack(frame.data()).unwrap();
                    statusword = Some(v[0] as u16);
                    positions.push(sign_extend(v[2], 32) as i32);
                    if trace.last() != Some(&(v[0] as u16)) {
                        trace.push(v[0] as u16);
                    }
                }
            }
            if enabled_at.is_none() {
                match enabler.step(statusword, net.now()).unwrap() {
                    EnableStep::Send(w) => controlword = w,
                    EnableStep::Wait => {}
                    EnableStep::Done => enabled_at = Some(positions.len()),
                }
            } else {
                target += 100;
            }
            let (bytes, len) = rpdo1
                .pack(&[u64::from(controlword), 8, u64::from(target as u32)])
                .unwrap();
            net.send(&CanFrame::new(CobId::new(0x203).unwrap(), &bytes[..len]).unwrap());
        }
    }
    // The statusword went through the EPOS-like states (remote bit set by the drive).
    assert_eq!(trace, [0x0240, 0x0221, 0x0223, 0x0237]);
    assert!(enabled_at.is_some());
    // The position followed the streamed targets, one SYNC behind (RPDOs apply at SYNC).
    let last = *positions.last().unwrap();
    assert!(last > 5_000, "{last}");
    let steps = positions.windows(2).filter(|w| w[1] - w[0] == 100).count();
    assert!(steps > 50, "{steps} steps of 100 increments");
    assert_eq!(net.joint.node.od().get::<i8>(obj::MODES_DISPLAY), Ok(8));

    // The master dies (no more heartbeats): the drive sends EMCY 0x8130, goes
    // pre-operational (0x1029 = 0) and faults.
    let _ = std::iter::from_fn(|| net.tap.recv(Duration::ZERO).unwrap()).count();
    for _ in 0..200 {
        net.tick();
    }
    let wire: Vec<CanFrame> =
        std::iter::from_fn(|| net.tap.recv(Duration::ZERO).unwrap()).collect();
    let emcy: Vec<Emergency> = wire
        .iter()
        .filter_map(|f| match Message::decode(f) {
            Ok(Message::Emcy { node, emcy }) if node == DRIVE => Some(emcy),
            _ => None,
        })
        .collect();
    assert_eq!(emcy.len(), 1);
    assert_eq!(emcy[0].error_code, 0x8130);
    assert_eq!(net.joint.node.nmt_state(), NmtState::PreOperational);
    assert_eq!(net.joint.drive.state(), State::FaultReactionActive);
    assert!(wire.iter().any(|f| f.to_string() == "703#7F"));
}

/// The device in its own thread on the wall clock; the master uses the blocking helpers.
fn spawn_joint(bus: &InProcessBus, fault: bool) -> (Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let mut joint = Joint::new(bus.endpoint());
    let handle = std::thread::spawn(move || {
        let clock = SystemClock::new();
        joint.boot(clock.now());
        if fault {
            joint.drive.machine().fault(0x2310);
            joint.drive.machine().fault_reaction_complete();
            joint.drive.publish(joint.node.od_mut());
        }
        while !stop2.load(Ordering::Acquire) {
            // Block briefly for a frame, then do the step.
            if let Ok(Some(f)) = joint.bus.recv(Duration::from_millis(2)) {
                joint.node.handle_frame(&f, clock.now(), &mut joint.out);
            }
            joint.step(clock.now());
        }
    });
    (stop, handle)
}

#[test]
fn blocking_sdo_and_enable_against_a_device_thread() {
    let bus = InProcessBus::new(SystemClock::new());
    let mut master = bus.endpoint();
    let (stop, handle) = spawn_joint(&bus, false);
    let clock = SystemClock::new();
    let mut sdo = SdoClient::new(DRIVE);
    assert_eq!(
        sdo.read_string(&mut master, &clock, comm::DEVICE_NAME)
            .unwrap(),
        NAME
    );
    assert_eq!(
        sdo.read::<u32>(&mut master, &clock, comm::DEVICE_TYPE)
            .unwrap(),
        0x0002_0192
    );
    // Unsupported mode: refused by the drive's guard.
    let e = sdo
        .write(&mut master, &clock, obj::MODES_OF_OPERATION, 4i8)
        .unwrap_err();
    assert_eq!(e.abort_code(), Some(canopen::AbortCode::InvalidValue));
    sdo.write(&mut master, &clock, obj::MODES_OF_OPERATION, 10i8)
        .unwrap();
    enable_operation(&mut master, &clock, &mut sdo, Duration::from_secs(2)).unwrap();
    assert_eq!(
        sdo.read::<u16>(&mut master, &clock, obj::STATUSWORD)
            .unwrap(),
        0x0237
    );
    stop.store(true, Ordering::Release);
    handle.join().unwrap();
}

#[test]
fn enable_reports_the_node_and_the_state_where_it_stuck() {
    let bus = InProcessBus::new(SystemClock::new());
    let mut master = bus.endpoint();
    let (stop, handle) = spawn_joint(&bus, true);
    let clock = SystemClock::new();
    let mut sdo = SdoClient::new(DRIVE);
    let e =
        enable_operation(&mut master, &clock, &mut sdo, Duration::from_millis(100)).unwrap_err();
    assert!(
        matches!(e, EnableError::Stuck { node, state: Some(State::Fault), error_code: Some(0x2310), .. } if node == DRIVE),
        "{e}"
    );
    assert!(
        e.to_string().starts_with(
            "node 3 did not reach operation enabled within 100ms: stuck in fault (statusword 0x02"
        ),
        "{e}"
    );
    stop.store(true, Ordering::Release);
    handle.join().unwrap();
}
