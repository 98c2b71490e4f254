//! A CANopen device node, sans-IO: one object dictionary with the NMT slave, the SDO server,
//! the PDO engine, heartbeat producer and consumer and EMCY around it. The simulated drives
//! are built on it; feed it frames and the time, send what lands in the [`Outbox`], react to
//! its [`NodeEvent`]s.

use std::time::Duration;

use crate::emcy::{self, Emergency};
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};
use crate::nmt::{
    HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer, NmtEvent, NmtFrame, NmtSlave, NmtState,
};
use crate::od::comm::{
    COB_ID_EMCY, COB_ID_SYNC, CONSUMER_HEARTBEAT, ERROR_BEHAVIOUR, ERROR_REGISTER,
    PRODUCER_HEARTBEAT,
};
use crate::od::{ObjectAccess, ObjectDictionary, OdError, Primitive};
use crate::pdo::{self, PdoEngine, PdoError, RpdoOutcome};
use crate::sdo::{AbortCode, SdoServer};
use crate::sync::Sync;

/// Who wrote an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteSource {
    /// An SDO download.
    Sdo,
    /// An RPDO.
    Rpdo,
}

/// Something the application on top of the node must know.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NodeEvent {
    /// The NMT state changed.
    Nmt {
        /// The state before the command (or the boot).
        from: NmtState,
        /// The state now: PDOs run only in operational.
        to: NmtState,
    },
    /// NMT reset node: the whole dictionary went back to defaults and the node booted again.
    ResetApplication,
    /// NMT reset communication: 0x1000..=0x1FFF went back to defaults, node booted again.
    ResetCommunication,
    /// An object was written from the bus.
    Written {
        /// The entry written (one event per mapped entry for an RPDO).
        addr: ObjectAddr,
        /// Whether an SDO download or an RPDO wrote it.
        source: WriteSource,
    },
    /// A SYNC arrived (after latched RPDOs were applied and TPDOs sampled).
    Sync {
        /// Its counter, if any.
        counter: Option<u8>,
    },
    /// A consumed heartbeat timed out (EMCY 0x8130 was sent and 0x1029 applied).
    HeartbeatLost {
        /// The producer that fell silent (for a drive: the master, 0x7F here).
        node: NodeId,
    },
    /// A lost heartbeat came back (the node does not undo the 0x1029 reaction by itself).
    HeartbeatRecovered {
        /// The producer heard again.
        node: NodeId,
    },
    /// An RPDO was too short for its mapping (EMCY 0x8210 was sent).
    PdoLength(PdoError),
}

/// Frames to send and events to handle, filled by the node; the caller drains both.
#[derive(Debug, Default)]
pub struct Outbox {
    /// Frames for the bus, in order.
    pub frames: Vec<CanFrame>,
    /// Events for the application, in order.
    pub events: Vec<NodeEvent>,
}

impl Outbox {
    /// An empty outbox.
    pub fn new() -> Outbox {
        Outbox::default()
    }
    /// Empties both lists (keeping their memory).
    pub fn clear(&mut self) {
        self.frames.clear();
        self.events.clear();
    }
}

/// A check the application adds to SDO writes (e.g. refusing an unsupported mode of
/// operation, or writes in the wrong drive state with 0x08000022). Runs before the PDO
/// remapping rules and the dictionary's own checks.
pub type WriteGuard =
    Box<dyn Fn(&ObjectDictionary, ObjectAddr, &[u8]) -> Result<(), AbortCode> + Send>;

/// The SYNC COB-ID 0x1005 holds (bits 0..=10; the default 0x080 if it is missing or
/// malformed).
fn sync_cob(od: &ObjectDictionary) -> CobId {
    od.get::<u32>(COB_ID_SYNC)
        .ok()
        .and_then(|v| u16::try_from(v & 0x7FF).ok())
        .and_then(CobId::new)
        .unwrap_or(CobId::SYNC)
}

/// One device on the bus.
pub struct DeviceNode {
    id: NodeId,
    od: ObjectDictionary,
    nmt: NmtSlave,
    sdo: SdoServer,
    pdo: PdoEngine,
    heartbeat: HeartbeatProducer,
    consumer: HeartbeatConsumer,
    guard: Option<WriteGuard>,
    /// 0x1005 as [`DeviceNode::handle_frame`] matches it, read from the dictionary whenever
    /// it can have changed (boot and both NMT resets, an SDO or RPDO write to it, a local
    /// [`DeviceNode::put`] to it) instead of on every frame: every node sees every frame.
    sync_cob: CobId,
    /// Set by [`DeviceNode::od_mut`], whose writes the node does not see: the next frame
    /// reads the cached parameters again first.
    comm_stale: bool,
}

impl std::fmt::Debug for DeviceNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceNode")
            .field("id", &self.id)
            .field("nmt", &self.nmt.state())
            .finish_non_exhaustive()
    }
}

/// The dictionary as the SDO server sees it: NMT state, guard, PDO rules, dictionary
/// checks, and a record of what was written.
struct NodeAccess<'a> {
    od: &'a mut ObjectDictionary,
    guard: Option<&'a WriteGuard>,
    operational: bool,
    written: Vec<ObjectAddr>,
}

impl ObjectAccess for NodeAccess<'_> {
    fn read(&mut self, addr: ObjectAddr) -> Result<Vec<u8>, AbortCode> {
        self.od.sdo_read(addr)
    }
    fn write(&mut self, addr: ObjectAddr, data: &[u8]) -> Result<(), AbortCode> {
        // Remapping happens in pre-operational (canopen.md, as EPOS drives require):
        // mapping parameters refuse writes while PDOs run.
        let mapping = matches!(addr.index.0, 0x1600..=0x17FF | 0x1A00..=0x1BFF);
        if self.operational && mapping {
            return Err(AbortCode::DeviceState);
        }
        if let Some(g) = self.guard {
            g(self.od, addr, data)?;
        }
        pdo::check_write(self.od, addr, data)?;
        self.od.sdo_write(addr, data)?;
        self.written.push(addr);
        Ok(())
    }
    fn fixed_size(&self, addr: ObjectAddr) -> Option<usize> {
        self.od.fixed_size(addr)
    }
}

impl DeviceNode {
    /// A node `id` with dictionary `od` (built with [`crate::od::comm`] plus the device
    /// profile). Not on the bus until [`DeviceNode::start`].
    pub fn new(id: NodeId, od: ObjectDictionary) -> DeviceNode {
        DeviceNode {
            id,
            nmt: NmtSlave::new(id),
            sdo: SdoServer::new(id),
            pdo: PdoEngine::default(),
            heartbeat: HeartbeatProducer::new(id, 0, Duration::ZERO),
            consumer: HeartbeatConsumer::new(),
            guard: None,
            sync_cob: sync_cob(&od),
            comm_stale: false,
            od,
        }
    }

    /// Adds the application's write check.
    pub fn set_write_guard(&mut self, guard: WriteGuard) {
        self.guard = Some(guard);
    }

    /// The node id.
    pub fn id(&self) -> NodeId {
        self.id
    }

    /// The dictionary (the application reads setpoints here).
    pub fn od(&self) -> &ObjectDictionary {
        &self.od
    }

    /// The dictionary, to change anything in it. The node cannot see which entries change
    /// here, so the next frame reads the communication parameters it caches (0x1005) again;
    /// [`DeviceNode::put`] writes one entry without that.
    pub fn od_mut(&mut self) -> &mut ObjectDictionary {
        self.comm_stale = true;
        &mut self.od
    }

    /// Application-side write of one entry (as [`ObjectDictionary::put`]: actual values,
    /// the statusword; TPDOs sample them at SYNC). The node follows a write to a
    /// communication parameter it caches at once.
    pub fn put<T: Primitive>(&mut self, addr: ObjectAddr, v: T) -> Result<(), OdError> {
        self.od.put(addr, v)?;
        self.follow_write(addr);
        Ok(())
    }

    /// Keeps the cached communication parameters current after a write to `addr`.
    fn follow_write(&mut self, addr: ObjectAddr) {
        if addr == COB_ID_SYNC {
            self.sync_cob = sync_cob(&self.od);
        }
    }

    /// Reads every cached communication parameter again.
    fn reload_comm(&mut self) {
        self.sync_cob = sync_cob(&self.od);
        self.comm_stale = false;
    }

    /// The NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt.state()
    }

    /// PDOs the dictionary enables but that do not hold up (after the last reload).
    pub fn pdo_problems(&self) -> &[PdoError] {
        self.pdo.problems()
    }

    /// Boots: sends the boot-up message and enters pre-operational.
    pub fn start(&mut self, now: Duration, out: &mut Outbox) {
        self.sdo = SdoServer::new(self.id);
        self.reload_comm();
        self.reload_heartbeat(now);
        self.reload_consumer();
        self.pdo = PdoEngine::default();
        out.frames.push(self.nmt.boot());
    }

    fn reload_heartbeat(&mut self, now: Duration) {
        let ms = self.od.get::<u16>(PRODUCER_HEARTBEAT).unwrap_or(0);
        self.heartbeat.set_period(ms, now);
    }

    fn reload_consumer(&mut self) {
        let entries: Vec<u32> = self
            .od
            .object(CONSUMER_HEARTBEAT)
            .map(|o| {
                o.entries
                    .iter()
                    .filter(|(s, _)| **s > 0)
                    .filter_map(|(_, e)| match e.value {
                        crate::od::Value::U32(v) => Some(v),
                        _ => None,
                    })
                    .collect()
            })
            .unwrap_or_default();
        self.consumer.configure(entries);
    }

    fn emcy_cob(&self) -> Option<CobId> {
        let v = self
            .od
            .get::<u32>(COB_ID_EMCY)
            .unwrap_or(0x80 + u32::from(self.id.get()));
        if v & 0x8000_0000 != 0 {
            return None;
        }
        u16::try_from(v & 0x7FF).ok().and_then(CobId::new)
    }

    /// Sends an emergency: updates the error register 0x1001 and queues the EMCY frame
    /// (in every state but stopped, as CiA 301 allows).
    pub fn emergency(&mut self, e: Emergency, out: &mut Outbox) {
        let _ = self.od.put(ERROR_REGISTER, e.error_register);
        if self.nmt.state() == NmtState::Stopped {
            return;
        }
        if let Some(cob) = self.emcy_cob() {
            out.frames.push(CanFrame::new8(cob, e.encode()));
        }
    }

    fn set_state(&mut self, to: NmtState, out: &mut Outbox) {
        let from = self.nmt.state();
        let cmd = match to {
            NmtState::Operational => crate::nmt::NmtCommand::Start,
            NmtState::Stopped => crate::nmt::NmtCommand::Stop,
            NmtState::PreOperational => crate::nmt::NmtCommand::EnterPreOperational,
            NmtState::BootUp => return,
        };
        let ev = self.nmt.handle(NmtFrame {
            command: cmd,
            target: crate::nmt::NmtTarget::Node(self.id),
        });
        if let Some(NmtEvent::StateChanged { .. }) = ev {
            self.entered(from, to, out);
        }
    }

    fn entered(&mut self, from: NmtState, to: NmtState, out: &mut Outbox) {
        if to == NmtState::Operational {
            self.pdo = PdoEngine::from_od(&self.od);
        }
        out.events.push(NodeEvent::Nmt { from, to });
    }

    /// Feeds one received frame.
    pub fn handle_frame(&mut self, frame: &CanFrame, now: Duration, out: &mut Outbox) {
        let state = self.nmt.state();
        if state == NmtState::BootUp {
            return;
        }
        let id = frame.id();
        if id == CobId::NMT {
            if let Ok(cmd) = NmtFrame::decode(frame) {
                self.nmt_command(cmd, now, out);
            }
            return;
        }
        for ev in self.consumer.handle_frame(frame, now) {
            if let HeartbeatEvent::Recovered { node } = ev {
                out.events.push(NodeEvent::HeartbeatRecovered { node });
            }
        }
        if state == NmtState::Stopped {
            return;
        }
        if id == CobId::sdo_rx(self.id) {
            self.sdo_request(frame, now, out);
            return;
        }
        if self.comm_stale {
            self.reload_comm();
        }
        if id == self.sync_cob {
            if let Ok(sync) = Sync::decode(frame) {
                self.sync(sync, now, out);
            }
            return;
        }
        if state == NmtState::Operational {
            match self.pdo.on_rpdo(frame, &mut self.od) {
                RpdoOutcome::NotMine | RpdoOutcome::Latched => {}
                RpdoOutcome::Applied(addrs) => {
                    for addr in addrs {
                        self.follow_write(addr);
                        out.events.push(NodeEvent::Written {
                            addr,
                            source: WriteSource::Rpdo,
                        });
                    }
                }
                RpdoOutcome::LengthError(e) => {
                    self.emergency(
                        Emergency::new(
                            emcy::code::PDO_LENGTH,
                            emcy::register::GENERIC | emcy::register::COMMUNICATION,
                        ),
                        out,
                    );
                    out.events.push(NodeEvent::PdoLength(e));
                }
            }
        }
    }

    fn nmt_command(&mut self, cmd: NmtFrame, now: Duration, out: &mut Outbox) {
        let from = self.nmt.state();
        // Both resets restore defaults (reset node the whole dictionary, reset communication
        // 0x1000..=0x1FFF) and boot again.
        let (range, event) = match self.nmt.handle(cmd) {
            None => return,
            Some(NmtEvent::StateChanged { from, to }) => return self.entered(from, to, out),
            Some(NmtEvent::ResetNode) => (0x0000..=0xFFFF, NodeEvent::ResetApplication),
            Some(NmtEvent::ResetCommunication) => (0x1000..=0x1FFF, NodeEvent::ResetCommunication),
        };
        self.od.reset(range);
        out.events.push(event);
        self.start(now, out);
        out.events.push(NodeEvent::Nmt {
            from,
            to: NmtState::PreOperational,
        });
    }

    fn sdo_request(&mut self, frame: &CanFrame, now: Duration, out: &mut Outbox) {
        let mut access = NodeAccess {
            od: &mut self.od,
            guard: self.guard.as_ref(),
            operational: self.nmt.state() == NmtState::Operational,
            written: Vec::new(),
        };
        self.sdo.handle(frame, now, &mut access, &mut out.frames);
        let written = access.written;
        for addr in written {
            self.follow_write(addr);
            let index = addr.index.0;
            if index == PRODUCER_HEARTBEAT.index.0 {
                self.reload_heartbeat(now);
            } else if index == CONSUMER_HEARTBEAT {
                self.reload_consumer();
            } else if (0x1400..=0x1BFF).contains(&index)
                && self.nmt.state() == NmtState::Operational
            {
                self.pdo = PdoEngine::from_od(&self.od);
            }
            out.events.push(NodeEvent::Written {
                addr,
                source: WriteSource::Sdo,
            });
        }
    }

    fn sync(&mut self, sync: Sync, now: Duration, out: &mut Outbox) {
        if self.nmt.state() == NmtState::Operational {
            let r = self.pdo.on_sync(&mut self.od, now);
            for addr in r.applied {
                self.follow_write(addr);
                out.events.push(NodeEvent::Written {
                    addr,
                    source: WriteSource::Rpdo,
                });
            }
            out.frames.extend(r.frames);
        }
        out.events.push(NodeEvent::Sync {
            counter: sync.counter,
        });
    }

    /// Time-driven work due at `now`: heartbeat, event-driven TPDOs, SDO server timeout,
    /// consumed heartbeats (a loss sends EMCY 0x8130 and applies 0x1029).
    pub fn poll(&mut self, now: Duration, out: &mut Outbox) {
        let state = self.nmt.state();
        if state == NmtState::BootUp {
            return;
        }
        if let Some(f) = self.heartbeat.poll(now, state) {
            out.frames.push(f);
        }
        if let Some(f) = self.sdo.poll(now) {
            out.frames.push(f);
        }
        if state == NmtState::Operational {
            out.frames.extend(self.pdo.poll(&self.od, now));
        }
        for ev in self.consumer.poll(now) {
            if let HeartbeatEvent::Lost { node, .. } = ev {
                self.emergency(
                    Emergency::new(
                        emcy::code::HEARTBEAT,
                        emcy::register::GENERIC | emcy::register::COMMUNICATION,
                    ),
                    out,
                );
                match self.od.get::<u8>(ERROR_BEHAVIOUR).unwrap_or(0) {
                    0 if self.nmt.state() == NmtState::Operational => {
                        self.set_state(NmtState::PreOperational, out);
                    }
                    2 => self.set_state(NmtState::Stopped, out),
                    _ => {}
                }
                out.events.push(NodeEvent::HeartbeatLost { node });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::{CanBus, InProcessBus, InProcessEndpoint};
    use crate::cia402::{Mode, device as drive};
    use crate::nmt::{NmtCommand, NmtTarget};
    use crate::od::comm::CommProfile;
    use crate::pdo::config::{SdoBatch, remap_writes};
    use crate::sdo::{SdoClient, SdoError, SdoStep};
    use crate::{Clock, SimClock};

    const ID: NodeId = match NodeId::new(5) {
        Some(n) => n,
        None => NodeId::MIN,
    };

    /// A device node and an SDO client on the in-process bus, stepped 1 ms at a time.
    struct Rig {
        clock: SimClock,
        master: InProcessEndpoint,
        dev: InProcessEndpoint,
        tap: InProcessEndpoint,
        node: DeviceNode,
        out: Outbox,
        events: Vec<NodeEvent>,
        client: SdoClient,
    }

    impl Rig {
        fn new() -> Rig {
            let clock = SimClock::new();
            let bus = InProcessBus::new(clock.clone());
            let od = drive::dictionary(
                ID,
                &CommProfile::default(),
                &[Mode::CyclicSyncPosition, Mode::CyclicSyncTorque],
                1000,
            );
            let mut node = DeviceNode::new(ID, od);
            node.set_write_guard(drive::write_guard());
            let mut r = Rig {
                master: bus.endpoint(),
                dev: bus.endpoint(),
                tap: bus.endpoint(),
                clock,
                node,
                out: Outbox::new(),
                events: Vec::new(),
                client: SdoClient::new(ID),
            };
            r.node.start(r.clock.now(), &mut r.out);
            r.flush();
            r
        }

        fn flush(&mut self) {
            for f in self.out.frames.drain(..) {
                self.dev.send(&f).unwrap();
            }
            self.events.append(&mut self.out.events);
        }

        fn pump(&mut self) -> Vec<CanFrame> {
            self.clock.advance(Duration::from_millis(1));
            let now = self.clock.now();
            while let Some(f) = self.dev.recv(Duration::ZERO).unwrap() {
                self.node.handle_frame(&f, now, &mut self.out);
            }
            self.node.poll(now, &mut self.out);
            self.flush();
            std::iter::from_fn(|| self.master.recv(Duration::ZERO).unwrap()).collect()
        }

        fn nmt(&mut self, command: NmtCommand) {
            let f = NmtFrame {
                command,
                target: NmtTarget::Node(ID),
            }
            .to_frame();
            self.master.send(&f).unwrap();
            self.pump();
        }

        fn run(&mut self, first: CanFrame) -> Result<Vec<u8>, SdoError> {
            self.master.send(&first).unwrap();
            loop {
                let mut steps: Vec<SdoStep> = self
                    .pump()
                    .iter()
                    .map(|f| self.client.handle_frame(f, self.clock.now()))
                    .collect();
                steps.push(self.client.poll(self.clock.now()));
                for s in steps {
                    match s {
                        SdoStep::Pending => {}
                        SdoStep::Send(f) => self.master.send(&f).unwrap(),
                        SdoStep::Uploaded(d) => return Ok(d),
                        SdoStep::Downloaded => return Ok(Vec::new()),
                        SdoStep::Failed { error, abort } => {
                            if let Some(a) = abort {
                                self.master.send(&a).unwrap();
                            }
                            return Err(error);
                        }
                    }
                }
            }
        }

        fn write(&mut self, addr: ObjectAddr, data: &[u8]) -> Result<(), SdoError> {
            let f = self.client.start_download(addr, data, self.clock.now())?;
            self.run(f).map(|_| ())
        }

        fn read(&mut self, addr: ObjectAddr) -> Result<Vec<u8>, SdoError> {
            let f = self.client.start_upload(addr, self.clock.now())?;
            self.run(f)
        }

        fn abort_of(&mut self, addr: ObjectAddr, data: &[u8]) -> AbortCode {
            match self.write(addr, data) {
                Err(SdoError::ServerAbort { code, .. }) => code,
                other => panic!("{addr}: expected an abort, got {other:?}"),
            }
        }

        fn wire(&mut self) -> Vec<String> {
            std::iter::from_fn(|| self.tap.recv(Duration::ZERO).unwrap())
                .map(|f| f.to_string())
                .collect()
        }
    }

    #[test]
    fn boot_up_then_heartbeat_at_the_period_written_to_0x1017() {
        let mut r = Rig::new();
        assert_eq!(r.wire(), ["705#00"]);
        r.write(PRODUCER_HEARTBEAT, &50u16.to_le_bytes()).unwrap();
        r.wire();
        for _ in 0..120 {
            r.pump();
        }
        assert_eq!(r.wire(), ["705#7F", "705#7F"]);
    }

    #[test]
    fn nmt_states_gate_sdo_and_heartbeat_reports_them() {
        let mut r = Rig::new();
        r.write(PRODUCER_HEARTBEAT, &10u16.to_le_bytes()).unwrap();
        r.nmt(NmtCommand::Stop);
        assert_eq!(r.node.nmt_state(), NmtState::Stopped);
        // Stopped: no SDO answer, the client times out.
        assert!(matches!(
            r.read(DEVICE_TYPE_ADDR),
            Err(SdoError::Timeout { .. })
        ));
        assert!(r.wire().iter().any(|f| f == "705#04"));
        r.nmt(NmtCommand::EnterPreOperational);
        assert_eq!(
            r.read(DEVICE_TYPE_ADDR).unwrap(),
            0x0002_0192u32.to_le_bytes()
        );
        r.nmt(NmtCommand::Start);
        assert_eq!(r.node.nmt_state(), NmtState::Operational);
        assert!(r.events.contains(&NodeEvent::Nmt {
            from: NmtState::PreOperational,
            to: NmtState::Operational
        }));
    }

    const DEVICE_TYPE_ADDR: ObjectAddr = crate::od::comm::DEVICE_TYPE;

    #[test]
    fn remapping_abort_paths_through_the_node() {
        let mut r = Rig::new();
        let map = |s| ObjectAddr::new(0x1600, s);
        let comm = |s| ObjectAddr::new(0x1400, s);
        // Entries only after sub 0 = 0 (it is 0 by default) and with the PDO disabled.
        r.write(comm(1), &0x205u32.to_le_bytes()).unwrap();
        assert_eq!(
            r.abort_of(map(1), &0x6040_0010u32.to_le_bytes()),
            AbortCode::UnsupportedAccess
        );
        r.write(comm(1), &0x8000_0205u32.to_le_bytes()).unwrap();
        assert_eq!(
            r.abort_of(map(1), &0x6041_0010u32.to_le_bytes()),
            AbortCode::NotMappable
        );
        assert_eq!(
            r.abort_of(map(1), &0x6040_0020u32.to_le_bytes()),
            AbortCode::ParameterIncompatible
        );
        assert_eq!(
            r.abort_of(map(1), &0x2222_0010u32.to_le_bytes()),
            AbortCode::NoObject
        );
        for s in 1..=3 {
            r.write(map(s), &0x607A_0020u32.to_le_bytes()).unwrap();
        }
        assert_eq!(r.abort_of(map(0), &[3]), AbortCode::PdoLengthExceeded);
        assert_eq!(r.abort_of(comm(2), &[241]), AbortCode::InvalidValue);
        assert_eq!(
            r.abort_of(crate::cia402::obj::MODES_OF_OPERATION, &[4]),
            AbortCode::InvalidValue
        );
        assert_eq!(
            r.abort_of(ObjectAddr::new(0x1018, 1), &1u32.to_le_bytes()),
            AbortCode::ReadOnly
        );
        // In operational, mapping parameters refuse writes: wrong device state.
        r.nmt(NmtCommand::Start);
        assert_eq!(r.abort_of(map(0), &[0]), AbortCode::DeviceState);
        assert_eq!(
            r.abort_of(ObjectAddr::new(0x1A00, 1), &0x6041_0010u32.to_le_bytes()),
            AbortCode::DeviceState
        );
    }

    #[test]
    fn reset_communication_restores_defaults_and_boots_again() {
        let mut r = Rig::new();
        r.write(PRODUCER_HEARTBEAT, &50u16.to_le_bytes()).unwrap();
        r.write(crate::cia402::obj::TARGET_POSITION, &7i32.to_le_bytes())
            .unwrap();
        r.nmt(NmtCommand::Start);
        r.wire();
        r.events.clear();
        r.nmt(NmtCommand::ResetCommunication);
        assert_eq!(r.wire(), ["000#8205", "705#00"]);
        assert_eq!(r.node.od().get::<u16>(PRODUCER_HEARTBEAT), Ok(0));
        assert_eq!(
            r.node.od().get::<i32>(crate::cia402::obj::TARGET_POSITION),
            Ok(7),
            "application area kept"
        );
        assert_eq!(r.node.nmt_state(), NmtState::PreOperational);
        assert_eq!(
            r.events,
            [
                NodeEvent::ResetCommunication,
                NodeEvent::Nmt {
                    from: NmtState::Operational,
                    to: NmtState::PreOperational
                }
            ]
        );
        r.nmt(NmtCommand::ResetNode);
        assert_eq!(
            r.node.od().get::<i32>(crate::cia402::obj::TARGET_POSITION),
            Ok(0)
        );
        assert!(r.events.contains(&NodeEvent::ResetApplication));
    }

    impl Rig {
        /// Whether the node takes a frame with no data on COB-ID `raw` for a SYNC.
        fn syncs_on(&mut self, raw: u32) -> bool {
            self.events.clear();
            self.master
                .send(&CanFrame::from_raw(raw, &[]).unwrap())
                .unwrap();
            self.pump();
            self.events
                .iter()
                .any(|e| matches!(e, NodeEvent::Sync { .. }))
        }
    }

    #[test]
    fn the_node_follows_every_write_to_the_sync_cob_id() {
        let mut r = Rig::new();
        assert!(r.syncs_on(0x080));
        assert!(!r.syncs_on(0x081));
        // An SDO download (bit 30 set, as a SYNC producer would have it: bits 0..=10 count).
        r.write(COB_ID_SYNC, &0x4000_0081u32.to_le_bytes()).unwrap();
        assert!(!r.syncs_on(0x080), "old COB-ID still taken for SYNC");
        assert!(r.syncs_on(0x081));
        // Reset communication puts 0x1005 back to its default.
        r.nmt(NmtCommand::ResetCommunication);
        assert_eq!(r.node.od().get::<u32>(COB_ID_SYNC), Ok(0x80));
        assert!(r.syncs_on(0x080));
        assert!(!r.syncs_on(0x081));
        // Local writes: through the node, and straight into the dictionary.
        r.node.put(COB_ID_SYNC, 0x082u32).unwrap();
        assert!(r.syncs_on(0x082));
        assert!(!r.syncs_on(0x080));
        r.node.od_mut().put(COB_ID_SYNC, 0x083u32).unwrap();
        assert!(r.syncs_on(0x083));
        assert!(!r.syncs_on(0x082));
        // Reset node too, from operational (where the SYNC also samples the TPDOs).
        r.write(COB_ID_SYNC, &0x084u32.to_le_bytes()).unwrap();
        r.nmt(NmtCommand::Start);
        assert!(r.syncs_on(0x084));
        r.nmt(NmtCommand::ResetNode);
        assert!(r.syncs_on(0x080));
        assert!(!r.syncs_on(0x084));
        // A put of the wrong type is refused and changes nothing.
        assert!(r.node.put(COB_ID_SYNC, 0x85u16).is_err());
        assert!(r.syncs_on(0x080));
    }

    #[test]
    fn a_short_rpdo_is_not_processed_and_sends_emcy_8210() {
        let mut r = Rig::new();
        let setup = &crate::cia402::typical_pdos()[0];
        let mut batch = SdoBatch::new(SdoClient::new(ID), remap_writes(ID, setup).unwrap());
        let mut step = batch.start(r.clock.now());
        loop {
            match step {
                crate::pdo::config::BatchStep::Done => break,
                crate::pdo::config::BatchStep::Send(f) => r.master.send(&f).unwrap(),
                crate::pdo::config::BatchStep::Pending => {}
                crate::pdo::config::BatchStep::Failed { error, .. } => panic!("{error}"),
            }
            step = crate::pdo::config::BatchStep::Pending;
            for f in r.pump() {
                let s = batch.handle_frame(&f, r.clock.now());
                if !matches!(s, crate::pdo::config::BatchStep::Pending) {
                    step = s;
                }
            }
        }
        r.nmt(NmtCommand::Start);
        r.wire();
        r.master
            .send(&CanFrame::from_raw(0x205, &[0x0F, 0x00]).unwrap())
            .unwrap();
        r.pump();
        assert_eq!(r.wire(), ["205#0F00", "085#1082110000000000"]);
        assert!(matches!(r.events.last(), Some(NodeEvent::PdoLength(_))));
        assert_eq!(r.node.od().get::<u8>(ERROR_REGISTER), Ok(0x11));
    }
}
