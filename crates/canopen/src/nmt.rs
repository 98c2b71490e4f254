//! NMT (network management, CiA 301 7.2.8): module control commands, node states, the
//! slave state machine a device runs, and heartbeat frames, producer and consumer.

use std::fmt;
use std::time::Duration;

use crate::decode::DecodeError;
use crate::frame::CanFrame;
use crate::id::{CobId, FunctionCode, NodeId};

/// An NMT module control command (byte 0 of a frame on COB-ID 0x000).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// 0x01: go to operational.
    Start,
    /// 0x02: go to stopped.
    Stop,
    /// 0x80: go to pre-operational.
    EnterPreOperational,
    /// 0x81: reset the application (whole dictionary) and boot again.
    ResetNode,
    /// 0x82: reset the communication objects (0x1000..=0x1FFF) and boot again.
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier byte.
    pub const fn code(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    /// The command for a specifier byte.
    pub const fn from_code(code: u8) -> Option<NmtCommand> {
        Some(match code {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            _ => return None,
        })
    }
}

/// Which nodes an NMT command addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtTarget {
    /// Node id 0 on the wire: every node.
    All,
    /// One node.
    Node(NodeId),
}

impl NmtTarget {
    /// Whether `node` must obey a command with this target.
    pub fn includes(self, node: NodeId) -> bool {
        match self {
            NmtTarget::All => true,
            NmtTarget::Node(n) => n == node,
        }
    }
}

/// An NMT module control frame: `000#<cmd><node>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmtFrame {
    /// What to do.
    pub command: NmtCommand,
    /// To whom.
    pub target: NmtTarget,
}

impl NmtFrame {
    /// The frame on the bus.
    pub fn to_frame(self) -> CanFrame {
        let node = match self.target {
            NmtTarget::All => 0,
            NmtTarget::Node(n) => n.get(),
        };
        CanFrame::with_data(CobId::NMT, [self.command.code(), node])
    }

    /// Parses an NMT frame (COB-ID 0x000, exactly 2 bytes).
    pub fn decode(frame: &CanFrame) -> Result<NmtFrame, DecodeError> {
        if frame.id() != CobId::NMT {
            return Err(DecodeError::WrongId {
                frame: *frame,
                what: "NMT command",
            });
        }
        let [cmd, node] = *frame.data() else {
            return Err(DecodeError::Length {
                frame: *frame,
                expected: "2",
            });
        };
        let command = NmtCommand::from_code(cmd).ok_or(DecodeError::Value {
            frame: *frame,
            what: "NMT command specifier",
            value: u32::from(cmd),
        })?;
        let target = match node {
            0 => NmtTarget::All,
            n => NmtTarget::Node(NodeId::new(n).ok_or(DecodeError::Value {
                frame: *frame,
                what: "NMT node id",
                value: u32::from(n),
            })?),
        };
        Ok(NmtFrame { command, target })
    }
}

/// NMT state of a node, as its heartbeat reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: initialising; the heartbeat with this value is the boot-up message.
    BootUp,
    /// 0x04.
    Stopped,
    /// 0x05: PDOs run.
    Operational,
    /// 0x7F: SDO works, PDOs do not.
    PreOperational,
}

impl NmtState {
    /// The heartbeat byte.
    pub const fn code(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// The state for a heartbeat byte (bit 7, the node-guarding toggle, is ignored).
    pub const fn from_code(code: u8) -> Option<NmtState> {
        Some(match code & 0x7F {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }
}

impl NmtState {
    /// The state's name as CiA 301 writes it (`"pre-operational"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            NmtState::BootUp => "boot-up",
            NmtState::Stopped => "stopped",
            NmtState::Operational => "operational",
            NmtState::PreOperational => "pre-operational",
        }
    }
}

impl fmt::Display for NmtState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a slave must do after an NMT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtEvent {
    /// The state changed.
    StateChanged {
        /// Previous state.
        from: NmtState,
        /// New state.
        to: NmtState,
    },
    /// Reset the whole dictionary to defaults, then boot again.
    ResetNode,
    /// Reset the communication objects, then boot again.
    ResetCommunication,
}

/// The NMT state machine of a device. Starts initialising; [`NmtSlave::boot`] sends the
/// boot-up message and enters pre-operational (CiA 301 figure 48).
#[derive(Debug, Clone)]
pub struct NmtSlave {
    node: NodeId,
    state: NmtState,
}

impl NmtSlave {
    /// A slave for `node`, not yet booted.
    pub fn new(node: NodeId) -> NmtSlave {
        NmtSlave {
            node,
            state: NmtState::BootUp,
        }
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// The current state.
    pub fn state(&self) -> NmtState {
        self.state
    }

    /// Finishes initialisation: returns the boot-up frame and enters pre-operational.
    pub fn boot(&mut self) -> CanFrame {
        self.state = NmtState::PreOperational;
        Heartbeat {
            node: self.node,
            state: NmtState::BootUp,
        }
        .to_frame()
    }

    /// Applies an NMT command if it addresses this node. Commands before boot are ignored.
    pub fn handle(&mut self, cmd: NmtFrame) -> Option<NmtEvent> {
        if !cmd.target.includes(self.node) || self.state == NmtState::BootUp {
            return None;
        }
        let to = match cmd.command {
            NmtCommand::Start => NmtState::Operational,
            NmtCommand::Stop => NmtState::Stopped,
            NmtCommand::EnterPreOperational => NmtState::PreOperational,
            NmtCommand::ResetNode => {
                self.state = NmtState::BootUp;
                return Some(NmtEvent::ResetNode);
            }
            NmtCommand::ResetCommunication => {
                self.state = NmtState::BootUp;
                return Some(NmtEvent::ResetCommunication);
            }
        };
        let from = self.state;
        self.state = to;
        (from != to).then_some(NmtEvent::StateChanged { from, to })
    }
}

/// A heartbeat (or boot-up) frame: `7xx#<state>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// Producer.
    pub node: NodeId,
    /// Its NMT state.
    pub state: NmtState,
}

impl Heartbeat {
    /// The frame on the bus.
    pub fn to_frame(self) -> CanFrame {
        CanFrame::with_data(CobId::heartbeat(self.node), [self.state.code()])
    }

    /// Parses a heartbeat frame (COB-ID 0x701..=0x77F, one byte).
    pub fn decode(frame: &CanFrame) -> Result<Heartbeat, DecodeError> {
        let node = match (frame.id().function_code(), frame.id().node_id()) {
            (Some(FunctionCode::Heartbeat), Some(n)) => n,
            _ => {
                return Err(DecodeError::WrongId {
                    frame: *frame,
                    what: "heartbeat",
                });
            }
        };
        let [b] = *frame.data() else {
            return Err(DecodeError::Length {
                frame: *frame,
                expected: "1",
            });
        };
        let state = NmtState::from_code(b).ok_or(DecodeError::Value {
            frame: *frame,
            what: "NMT state",
            value: u32::from(b),
        })?;
        Ok(Heartbeat { node, state })
    }
}

/// Sends a node's heartbeat every producer heartbeat time (object 0x1017, ms; 0 = off).
#[derive(Debug, Clone)]
pub struct HeartbeatProducer {
    node: NodeId,
    period: Option<Duration>,
    next: Duration,
}

impl HeartbeatProducer {
    /// A producer for `node` with period `period_ms` (0 disables), first beat one period
    /// after `now`.
    pub fn new(node: NodeId, period_ms: u16, now: Duration) -> HeartbeatProducer {
        let mut p = HeartbeatProducer {
            node,
            period: None,
            next: now,
        };
        p.set_period(period_ms, now);
        p
    }

    /// Changes the period (a write to 0x1017 takes effect at once).
    pub fn set_period(&mut self, period_ms: u16, now: Duration) {
        self.period = (period_ms > 0).then(|| Duration::from_millis(u64::from(period_ms)));
        self.next = now + self.period.unwrap_or_default();
    }

    /// The heartbeat frame, when one is due at `now`.
    pub fn poll(&mut self, now: Duration, state: NmtState) -> Option<CanFrame> {
        let period = self.period?;
        if now < self.next {
            return None;
        }
        // Skip beats missed by a caller that polled late rather than bursting them.
        self.next = crate::sync::next_on_grid(self.next, period, now);
        Some(
            Heartbeat {
                node: self.node,
                state,
            }
            .to_frame(),
        )
    }
}

/// One entry of the consumer heartbeat time object 0x1016: `0x00NNTTTT` (node, ms).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConsumerEntry {
    /// Monitored producer.
    pub node: NodeId,
    /// Allowed time between its heartbeats (ms).
    pub timeout_ms: u16,
}

impl ConsumerEntry {
    /// The 0x1016 sub-entry value.
    pub const fn to_u32(self) -> u32 {
        ((self.node.get() as u32) << 16) | self.timeout_ms as u32
    }

    /// Parses a 0x1016 sub-entry; `None` when unused (node 0, time 0, or bad node id).
    pub fn from_u32(v: u32) -> Option<ConsumerEntry> {
        let node = NodeId::new(((v >> 16) & 0xFF) as u8)?;
        let timeout_ms = (v & 0xFFFF) as u16;
        (timeout_ms > 0).then_some(ConsumerEntry { node, timeout_ms })
    }
}

/// What the heartbeat consumer noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatEvent {
    /// A boot-up message: the node (re)started.
    BootUp {
        /// Producer.
        node: NodeId,
    },
    /// A heartbeat with a new state (the first heartbeat of a node counts as new).
    StateChanged {
        /// Producer.
        node: NodeId,
        /// Previous state, `None` for the first heartbeat seen.
        from: Option<NmtState>,
        /// Reported state.
        to: NmtState,
    },
    /// No heartbeat within the timeout: the producer is presumed dead (reported once).
    Lost {
        /// Producer.
        node: NodeId,
        /// When it was last heard, `None` when never.
        last_seen: Option<Duration>,
    },
    /// A lost producer beats again.
    Recovered {
        /// Producer.
        node: NodeId,
    },
}

#[derive(Debug, Clone)]
struct Watched {
    node: NodeId,
    timeout: Duration,
    last_seen: Option<Duration>,
    armed_at: Option<Duration>,
    state: Option<NmtState>,
    lost: bool,
}

/// Watches heartbeats of several producers (the master's view of the drives, or a drive's
/// view of the master through 0x1016).
#[derive(Debug, Clone, Default)]
pub struct HeartbeatConsumer {
    watched: Vec<Watched>,
}

impl HeartbeatConsumer {
    /// No producers watched.
    pub fn new() -> HeartbeatConsumer {
        HeartbeatConsumer::default()
    }

    /// Watches `node`; as CiA 301 says, monitoring starts with its first heartbeat.
    pub fn watch(&mut self, node: NodeId, timeout: Duration) {
        self.unwatch(node);
        self.watched.push(Watched {
            node,
            timeout,
            last_seen: None,
            armed_at: None,
            state: None,
            lost: false,
        });
    }

    /// Watches `node` with monitoring armed at `now`: silence from now on counts, so a
    /// node that never appears is reported lost too (what a master wants at bring-up).
    pub fn watch_from(&mut self, node: NodeId, timeout: Duration, now: Duration) {
        self.watch(node, timeout);
        if let Some(w) = self.watched.last_mut() {
            w.armed_at = Some(now);
        }
    }

    /// Stops watching `node`.
    pub fn unwatch(&mut self, node: NodeId) {
        self.watched.retain(|w| w.node != node);
    }

    /// Replaces the watch list from 0x1016 sub-entries (unused entries skipped).
    pub fn configure(&mut self, entries: impl IntoIterator<Item = u32>) {
        self.watched.clear();
        for e in entries.into_iter().filter_map(ConsumerEntry::from_u32) {
            self.watch(e.node, Duration::from_millis(u64::from(e.timeout_ms)));
        }
    }

    /// The last state reported by `node`.
    pub fn state_of(&self, node: NodeId) -> Option<NmtState> {
        self.watched
            .iter()
            .find(|w| w.node == node)
            .and_then(|w| w.state)
    }

    /// Whether `node` is currently considered lost.
    pub fn is_lost(&self, node: NodeId) -> bool {
        self.watched.iter().any(|w| w.node == node && w.lost)
    }

    /// Feeds a received frame; non-heartbeat frames and unwatched nodes give nothing.
    /// At most two events (recovered + state change) come from one frame.
    pub fn handle_frame(&mut self, frame: &CanFrame, now: Duration) -> Vec<HeartbeatEvent> {
        let mut out = Vec::new();
        let Ok(hb) = Heartbeat::decode(frame) else {
            return out;
        };
        let Some(w) = self.watched.iter_mut().find(|w| w.node == hb.node) else {
            return out;
        };
        w.last_seen = Some(now);
        w.armed_at = Some(now);
        if w.lost {
            w.lost = false;
            out.push(HeartbeatEvent::Recovered { node: hb.node });
        }
        if hb.state == NmtState::BootUp {
            w.state = Some(NmtState::BootUp);
            out.push(HeartbeatEvent::BootUp { node: hb.node });
        } else if w.state != Some(hb.state) {
            out.push(HeartbeatEvent::StateChanged {
                node: hb.node,
                from: w.state,
                to: hb.state,
            });
            w.state = Some(hb.state);
        }
        out
    }

    /// Reports producers silent for longer than their timeout (once per loss).
    pub fn poll(&mut self, now: Duration) -> Vec<HeartbeatEvent> {
        let mut out = Vec::new();
        for w in &mut self.watched {
            let Some(since) = w.armed_at else { continue };
            if !w.lost && now.saturating_sub(since) > w.timeout {
                w.lost = true;
                out.push(HeartbeatEvent::Lost {
                    node: w.node,
                    last_seen: w.last_seen,
                });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    #[test]
    fn nmt_frames_are_byte_exact() {
        let check = |command, target, s: &str| {
            let f = NmtFrame { command, target };
            assert_eq!(f.to_frame().to_string(), s);
            assert_eq!(NmtFrame::decode(&f.to_frame()), Ok(f));
        };
        check(NmtCommand::Start, NmtTarget::All, "000#0100");
        check(NmtCommand::Start, NmtTarget::Node(n(3)), "000#0103");
        check(NmtCommand::Stop, NmtTarget::Node(n(127)), "000#027F");
        check(NmtCommand::EnterPreOperational, NmtTarget::All, "000#8000");
        check(NmtCommand::ResetNode, NmtTarget::Node(n(1)), "000#8101");
        check(NmtCommand::ResetCommunication, NmtTarget::All, "000#8200");
        let bad = |id: u16, d: &[u8]| NmtFrame::decode(&CanFrame::from_raw(id.into(), d).unwrap());
        assert!(matches!(bad(0, &[0x03, 0]), Err(DecodeError::Value { .. })));
        assert!(matches!(
            bad(0, &[0x01, 0x80]),
            Err(DecodeError::Value { .. })
        ));
        assert!(matches!(bad(0, &[0x01]), Err(DecodeError::Length { .. })));
        assert!(matches!(
            bad(1, &[0x01, 0]),
            Err(DecodeError::WrongId { .. })
        ));
        assert_eq!(
            bad(0, &[0x03, 0]).unwrap_err().to_string(),
            "frame 000#0300: NMT command specifier 0x03 is not valid"
        );
    }

    #[test]
    fn heartbeat_frames_are_byte_exact() {
        let check = |state, s: &str| {
            let h = Heartbeat { node: n(5), state };
            assert_eq!(h.to_frame().to_string(), s);
            assert_eq!(Heartbeat::decode(&h.to_frame()), Ok(h));
        };
        check(NmtState::BootUp, "705#00");
        check(NmtState::Stopped, "705#04");
        check(NmtState::Operational, "705#05");
        check(NmtState::PreOperational, "705#7F");
        let f = CanFrame::from_raw(0x705, &[0x06]).unwrap();
        assert!(matches!(
            Heartbeat::decode(&f),
            Err(DecodeError::Value { .. })
        ));
        let f = CanFrame::from_raw(0x700, &[0x05]).unwrap();
        assert!(matches!(
            Heartbeat::decode(&f),
            Err(DecodeError::WrongId { .. })
        ));
        let f = CanFrame::from_raw(0x705, &[0x05, 0]).unwrap();
        assert!(matches!(
            Heartbeat::decode(&f),
            Err(DecodeError::Length { .. })
        ));
    }

    #[test]
    fn slave_follows_nmt_commands() {
        let mut s = NmtSlave::new(n(4));
        let cmd = |command, target| NmtFrame { command, target };
        // Before boot, commands are ignored.
        assert_eq!(s.handle(cmd(NmtCommand::Start, NmtTarget::All)), None);
        assert_eq!(s.boot().to_string(), "704#00");
        assert_eq!(s.state(), NmtState::PreOperational);
        assert_eq!(
            s.handle(cmd(NmtCommand::Start, NmtTarget::Node(n(4)))),
            Some(NmtEvent::StateChanged {
                from: NmtState::PreOperational,
                to: NmtState::Operational
            })
        );
        // Another node's command does nothing.
        assert_eq!(s.handle(cmd(NmtCommand::Stop, NmtTarget::Node(n(5)))), None);
        assert_eq!(
            s.handle(cmd(NmtCommand::Stop, NmtTarget::All)),
            Some(NmtEvent::StateChanged {
                from: NmtState::Operational,
                to: NmtState::Stopped
            })
        );
        assert_eq!(s.handle(cmd(NmtCommand::Stop, NmtTarget::All)), None);
        assert_eq!(
            s.handle(cmd(NmtCommand::EnterPreOperational, NmtTarget::All)),
            Some(NmtEvent::StateChanged {
                from: NmtState::Stopped,
                to: NmtState::PreOperational
            })
        );
        assert_eq!(
            s.handle(cmd(NmtCommand::ResetCommunication, NmtTarget::All)),
            Some(NmtEvent::ResetCommunication)
        );
        assert_eq!(s.state(), NmtState::BootUp);
        s.boot();
        assert_eq!(
            s.handle(cmd(NmtCommand::ResetNode, NmtTarget::Node(n(4)))),
            Some(NmtEvent::ResetNode)
        );
    }

    #[test]
    fn producer_beats_every_period() {
        let ms = Duration::from_millis;
        let mut p = HeartbeatProducer::new(n(2), 100, ms(0));
        assert_eq!(p.poll(ms(99), NmtState::Operational), None);
        assert_eq!(
            p.poll(ms(100), NmtState::Operational).unwrap().to_string(),
            "702#05"
        );
        assert_eq!(p.poll(ms(150), NmtState::Operational), None);
        // Late poll: one beat, not a burst.
        assert!(p.poll(ms(450), NmtState::PreOperational).is_some());
        assert_eq!(p.poll(ms(499), NmtState::Operational), None);
        assert!(p.poll(ms(500), NmtState::Operational).is_some());
        p.set_period(0, ms(500));
        assert_eq!(p.poll(ms(10_000), NmtState::Operational), None);
    }

    #[test]
    fn consumer_reports_boot_state_loss_and_recovery() {
        let ms = Duration::from_millis;
        let mut c = HeartbeatConsumer::new();
        c.configure([ConsumerEntry {
            node: n(3),
            timeout_ms: 150,
        }
        .to_u32()]);
        assert_eq!(
            ConsumerEntry::from_u32(0x0003_0096).unwrap().timeout_ms,
            150
        );
        assert_eq!(ConsumerEntry::from_u32(0), None);
        // Not armed before the first heartbeat.
        assert!(c.poll(ms(10_000)).is_empty());
        let hb = |s| {
            Heartbeat {
                node: n(3),
                state: s,
            }
            .to_frame()
        };
        assert_eq!(
            c.handle_frame(&hb(NmtState::BootUp), ms(10_000)),
            [HeartbeatEvent::BootUp { node: n(3) }]
        );
        assert_eq!(
            c.handle_frame(&hb(NmtState::PreOperational), ms(10_100)),
            [HeartbeatEvent::StateChanged {
                node: n(3),
                from: Some(NmtState::BootUp),
                to: NmtState::PreOperational
            }]
        );
        assert!(
            c.handle_frame(&hb(NmtState::PreOperational), ms(10_200))
                .is_empty()
        );
        assert!(c.poll(ms(10_350)).is_empty());
        assert_eq!(
            c.poll(ms(10_351)),
            [HeartbeatEvent::Lost {
                node: n(3),
                last_seen: Some(ms(10_200))
            }]
        );
        assert!(c.is_lost(n(3)));
        assert!(c.poll(ms(20_000)).is_empty(), "reported once");
        assert_eq!(
            c.handle_frame(&hb(NmtState::Operational), ms(20_001)),
            [
                HeartbeatEvent::Recovered { node: n(3) },
                HeartbeatEvent::StateChanged {
                    node: n(3),
                    from: Some(NmtState::PreOperational),
                    to: NmtState::Operational
                }
            ]
        );
        assert_eq!(c.state_of(n(3)), Some(NmtState::Operational));
        // Armed at once: a node that never appears is lost too.
        c.watch_from(n(9), ms(100), ms(30_000));
        assert_eq!(
            c.poll(ms(30_101)),
            [
                HeartbeatEvent::Lost {
                    node: n(3),
                    last_seen: Some(ms(20_001))
                },
                HeartbeatEvent::Lost {
                    node: n(9),
                    last_seen: None
                }
            ]
        );
    }
}
