//! One simulated CiA 402 servo drive: a canopen [`DeviceNode`] (NMT, SDO server, PDOs on
//! SYNC, heartbeat producer and consumer, EMCY) with the power state machine and the drive's
//! own control loops on top: CSP (interpolated position demand, PID with anti-windup +
//! velocity feed-forward + 0x60B2 torque offset), CSV, CST, all saturated at 0x6072; quick
//! stop and fault reaction ramps; following error and software position limit monitoring;
//! the reaction to a lost master (0x6007).
//!
//! Bus units live here: the drive reads and writes increments and per mille in its
//! dictionary and hands the plant newton metres.

pub mod dictionary;
mod homing;
#[cfg(test)]
mod tests;

use std::time::Duration;

use canopen::cia402::device::{PowerStateMachine, Transition};
use canopen::emcy::{self, Emergency};
use canopen::od::Primitive;
use canopen::{
    AbortCode, CanFrame, DeviceNode, NmtState, NodeEvent, NodeId, ObjectAddr, ObjectDictionary,
    Outbox,
};

use crate::config::{JointSim, SimConfig};
/// The CiA 402 power states (the canopen crate's machine runs them).
pub use canopen::cia402::State as PowerState;
use dictionary::obj;

/// Whether the power stage drives the motor in `s` (and the brake is released).
const fn powered(s: PowerState) -> bool {
    matches!(
        s,
        PowerState::OperationEnabled
            | PowerState::QuickStopActive
            | PowerState::FaultReactionActive
    )
}

/// EMCY code 0x8100: communication, generic (CiA 301), for a master that took the node out
/// of operational while it was driving.
pub const EMCY_COMMUNICATION: u16 = 0x8100;

/// Statusword bits the application sets (beyond the state bits).
pub mod sw {
    pub use canopen::cia402::sw::{
        FOLLOWING_ERROR, FOLLOWS_COMMAND, HOMING_ATTAINED, HOMING_ERROR, INTERNAL_LIMIT, REMOTE,
        TARGET_REACHED,
    };
    /// Bit 8, manufacturer specific: an EPOS sets it once initialised (its bring-up trace
    /// 0x0740, 0x0721, 0x0723, 0x0737 carries it).
    pub const INITIALISED: u16 = canopen::cia402::sw::MANUFACTURER_8;
}

/// Mode codes (0x6060) the drives run.
pub mod mode {
    use canopen::cia402::Mode;
    /// No mode: an enabled drive holds the position it was enabled at.
    pub const NONE: i8 = 0;
    /// Cyclic synchronous position.
    pub const CSP: i8 = Mode::CyclicSyncPosition.code();
    /// Cyclic synchronous velocity.
    pub const CSV: i8 = Mode::CyclicSyncVelocity.code();
    /// Cyclic synchronous torque.
    pub const CST: i8 = Mode::CyclicSyncTorque.code();
    /// Homing.
    pub const HOMING: i8 = Mode::Homing.code();
}

fn mode_supported(m: i8) -> bool {
    matches!(
        m,
        mode::NONE | mode::CSP | mode::CSV | mode::CST | mode::HOMING
    )
}

/// What the drive's encoder tells it this substep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// Position, increments.
    pub increments: i32,
    /// The same in rad (quantised).
    pub q: f64,
    /// Velocity, increments/s.
    pub velocity_increments: i32,
    /// The same in rad/s.
    pub qd: f64,
}

/// The actual values [`Drive::write_actuals`] puts into the dictionary, in bus units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Actuals {
    position: i32,
    velocity: i32,
    torque: i16,
    demand: i32,
    following_error: i32,
    error_code: u16,
    mode: i8,
    statusword: u16,
}

/// The dictionary entries [`Actuals`] are written to.
const ACTUAL_ENTRIES: [ObjectAddr; 8] = [
    obj::POSITION_ACTUAL,
    obj::VELOCITY_ACTUAL,
    obj::TORQUE_ACTUAL,
    obj::POSITION_DEMAND,
    obj::FOLLOWING_ERROR_ACTUAL,
    obj::ERROR_CODE,
    obj::MODES_DISPLAY,
    obj::STATUSWORD,
];

/// The dictionary entries the control loop reads every substep, in bus units. A drive keeps
/// a copy that follows the dictionary (read again where the bus wrote, all of it after a
/// reset), so a substep looks nothing up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LoopEntries {
    /// 0x60B2, per mille.
    torque_offset: i16,
    /// 0x6072, per mille.
    max_torque: u16,
    /// 0x6071, per mille.
    target_torque: i16,
    /// 0x60FF, increments/s.
    target_velocity: i32,
    /// 0x6065, increments (`u32::MAX`: monitoring off).
    following_window: u32,
    /// 0x6066, ms.
    following_timeout: u16,
    /// 0x607D:01, increments.
    limit_min: i32,
    /// 0x607D:02, increments.
    limit_max: i32,
}

/// Entry `addr` of `od`, 0 if it is missing or of another type.
fn od_get<T: Primitive + Default>(od: &ObjectDictionary, addr: ObjectAddr) -> T {
    od.get::<T>(addr).unwrap_or_default()
}

impl LoopEntries {
    fn read(od: &ObjectDictionary) -> LoopEntries {
        LoopEntries {
            torque_offset: od_get(od, obj::TORQUE_OFFSET),
            max_torque: od_get(od, obj::MAX_TORQUE),
            target_torque: od_get(od, obj::TARGET_TORQUE),
            target_velocity: od_get(od, obj::TARGET_VELOCITY),
            following_window: od_get(od, obj::FOLLOWING_ERROR_WINDOW),
            following_timeout: od_get(od, obj::FOLLOWING_ERROR_TIMEOUT),
            limit_min: od_get(od, obj::SOFTWARE_LIMIT_MIN),
            limit_max: od_get(od, obj::SOFTWARE_LIMIT_MAX),
        }
    }

    /// Reads entry `addr` again, if it is one of these.
    fn reread(&mut self, od: &ObjectDictionary, addr: ObjectAddr) {
        match addr {
            obj::TORQUE_OFFSET => self.torque_offset = od_get(od, addr),
            obj::MAX_TORQUE => self.max_torque = od_get(od, addr),
            obj::TARGET_TORQUE => self.target_torque = od_get(od, addr),
            obj::TARGET_VELOCITY => self.target_velocity = od_get(od, addr),
            obj::FOLLOWING_ERROR_WINDOW => self.following_window = od_get(od, addr),
            obj::FOLLOWING_ERROR_TIMEOUT => self.following_timeout = od_get(od, addr),
            obj::SOFTWARE_LIMIT_MIN => self.limit_min = od_get(od, addr),
            obj::SOFTWARE_LIMIT_MAX => self.limit_max = od_get(od, addr),
            _ => {}
        }
    }
}

/// A linear position demand segment (CSP interpolation between two targets).
#[derive(Debug, Clone, Copy)]
struct Segment {
    start: f64,
    end: f64,
    t0: Duration,
    period: f64,
}

impl Segment {
    fn hold(q: f64, now: Duration) -> Segment {
        Segment {
            start: q,
            end: q,
            t0: now,
            period: 0.0,
        }
    }
    /// Demand position and velocity at `t`.
    fn eval(&self, t: Duration) -> (f64, f64) {
        if self.period <= 0.0 {
            return (self.end, 0.0);
        }
        let s = t.saturating_sub(self.t0).as_secs_f64() / self.period;
        if s >= 1.0 {
            (self.end, 0.0)
        } else {
            let v = (self.end - self.start) / self.period;
            (self.start + (self.end - self.start) * s, v)
        }
    }
}

/// A deceleration ramp to standstill (quick stop, fault reaction).
#[derive(Debug, Clone, Copy)]
struct Ramp {
    q0: f64,
    v0: f64,
    decel: f64,
    t0: Duration,
}

impl Ramp {
    fn stop_time(&self) -> f64 {
        self.v0.abs() / self.decel
    }
    fn eval(&self, t: Duration) -> (f64, f64) {
        let s = t
            .saturating_sub(self.t0)
            .as_secs_f64()
            .min(self.stop_time());
        let a = -self.v0.signum() * self.decel;
        (self.q0 + self.v0 * s + 0.5 * a * s * s, self.v0 + a * s)
    }
    fn done(&self, t: Duration) -> bool {
        t.saturating_sub(self.t0).as_secs_f64() >= self.stop_time()
    }
}

/// One drive node.
pub struct Drive {
    params: JointSim,
    node: DeviceNode,
    out: Outbox,
    psm: PowerStateMachine,
    mode: i8,
    segment: Segment,
    /// CSV: the integrated velocity demand.
    csv_position: f64,
    ramp: Option<Ramp>,
    /// Torque the drive holds as bias during a ramp (the last commanded feed-forward).
    hold_bias: f64,
    following_since: Option<Duration>,
    following_error: bool,
    /// The position loop's error integral, rad s.
    integral: f64,
    limit_active: bool,
    torque: f64,
    /// The motor torque integrated since the last SYNC, N m s, over `torque_span` s: 0x6077
    /// reports its mean, as a drive's filtered current measurement does (a single substep's
    /// torque would alias the position loop's ripple between two SYNCs).
    torque_sum: f64,
    torque_span: f64,
    demand: f64,
    last_control: Option<Duration>,
    /// What the dictionary holds in [`ACTUAL_ENTRIES`], as last written; `None` when it may
    /// hold anything else (new drive, NMT reset, a write from the bus). The sim refreshes
    /// the actuals before every frame and poll, mostly with nothing changed: this lets a
    /// refresh put only the entries that did change.
    written: Option<Actuals>,
    /// The encoder reading the dictionary's actual values are current for, while nothing
    /// else changed the drive since: `Some` after [`Drive::write_actuals`], `None` once any
    /// other public `&mut` method runs (`handle_frame` and `poll`: once the node reports an
    /// event). A frame or poll that leaves the drive as it was (most frames are for another
    /// node) then needs no refresh.
    fresh: Option<Measured>,
    /// What the dictionary holds in the entries the loop reads; `None` reads the dictionary
    /// each time (the tests' reference). Only the node writes these entries, and each write
    /// raises an event ([`NodeEvent::Written`], or a reset), which updates the copy before
    /// anything reads it.
    entries: Option<LoopEntries>,
    /// The encoder's count, increments, at the drive's zero: 0x6064 = true - origin. The
    /// power-up position for an unhomed incremental encoder, 0 for an absolute one.
    origin: i32,
    /// Referenced: absolute, or homed since power-up.
    homed: bool,
    /// Homing mode's progress.
    homing: homing::Status,
    /// Controlword bit 4 as last written (homing starts on its rising edge).
    homing_bit: bool,
}

impl std::fmt::Debug for Drive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Drive")
            .field("node", &self.params.node_id)
            .field("state", &self.psm.state())
            .field("mode", &self.mode)
            .field("error_code", &self.psm.error_code())
            .finish_non_exhaustive()
    }
}

impl Drive {
    /// The drive of `config.joints[joint]`, powered off (boot it with [`Drive::boot`]).
    pub fn new(config: &SimConfig, joint: usize) -> Option<Drive> {
        let params = config.joints.get(joint)?.clone();
        let params_absolute = !params.encoder.needs_homing();
        let od = dictionary::build(config, &params, joint as u32 + 1);
        let entries = Some(LoopEntries::read(&od));
        let mut node = DeviceNode::new(params.node_id, od);
        node.set_write_guard(Box::new(guard));
        Some(Drive {
            params,
            node,
            out: Outbox::new(),
            psm: PowerStateMachine::new(),
            mode: mode::NONE,
            segment: Segment::hold(config.start[joint], Duration::ZERO),
            csv_position: config.start[joint],
            ramp: None,
            hold_bias: 0.0,
            following_since: None,
            following_error: false,
            integral: 0.0,
            limit_active: false,
            torque: 0.0,
            torque_sum: 0.0,
            torque_span: 0.0,
            demand: config.start[joint],
            last_control: None,
            written: None,
            fresh: None,
            entries,
            origin: 0,
            homed: params_absolute,
            homing: homing::Status::Idle,
            homing_bit: false,
        })
    }

    /// The node id.
    pub fn node_id(&self) -> NodeId {
        self.params.node_id
    }
    /// The power state.
    pub fn state(&self) -> PowerState {
        self.psm.state()
    }
    /// The NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.node.nmt_state()
    }
    /// The mode of operation in force (0x6061).
    pub fn mode(&self) -> i8 {
        self.mode
    }
    /// 0x603F.
    pub fn error_code(&self) -> u16 {
        self.psm.error_code()
    }
    /// Motor torque applied in the last substep, N m.
    pub fn torque(&self) -> f64 {
        self.torque
    }
    /// Counts the last substep's motor torque, applied for `h` s, into the mean 0x6077
    /// reports at the next SYNC.
    pub fn integrate_torque(&mut self, h: f64) {
        self.torque_sum += self.torque * h;
        self.torque_span += h;
    }

    /// The motor torque's mean since the last SYNC (the last substep's before any), N m:
    /// what 0x6077 reports.
    pub fn torque_actual(&self) -> f64 {
        if self.torque_span > 0.0 {
            self.torque_sum / self.torque_span
        } else {
            self.torque
        }
    }

    /// Position demand of the last substep, rad.
    pub fn demand(&self) -> f64 {
        self.demand
    }
    /// Whether the drive's position is referenced: an absolute encoder, or an incremental
    /// one that has homed since power-up.
    pub fn homed(&self) -> bool {
        self.homed
    }
    /// What the drive adds to the encoder's true reading to report 0x6064, rad (0 for an
    /// absolute encoder, and for an incremental one homed where the arm description says
    /// its mark is).
    pub fn position_shift(&self) -> f64 {
        -self.params.scale.position_from_drive(self.origin)
    }
    /// Whether the power stage drives the motor (brake released).
    pub fn powered(&self) -> bool {
        self.psm.power_stage_on()
    }
    /// The dictionary.
    pub fn dictionary(&self) -> &ObjectDictionary {
        self.node.od()
    }
    /// The statusword the drive shows now.
    pub fn statusword(&self) -> u16 {
        self.compose_statusword()
    }

    /// Frames the node wants on the bus, in order.
    pub fn drain_frames(&mut self) -> std::vec::Drain<'_, CanFrame> {
        self.out.frames.drain(..)
    }

    /// Power-on: boot-up message, pre-operational, then switch on disabled (transition 1).
    pub fn boot(&mut self, now: Duration, raw: &Measured) {
        self.fresh = None;
        self.power_up_reference(raw);
        let m = &self.local(raw);
        self.segment = Segment::hold(m.q, now);
        self.csv_position = m.q;
        self.demand = m.q;
        self.node.start(now, &mut self.out);
        self.psm.init_complete();
        self.process_events(now, m);
        self.write_local(m);
    }

    /// Feeds one received frame.
    pub fn handle_frame(&mut self, frame: &CanFrame, now: Duration, raw: &Measured) {
        let m = &self.local(raw);
        self.node.handle_frame(frame, now, &mut self.out);
        // No event: the node changed nothing the drive or its actual values depend on (an
        // RPDO it latched, another node's frame).
        if self.out.events.is_empty() && self.fresh == Some(*m) {
            return;
        }
        self.fresh = None;
        self.process_events(now, m);
        self.write_local(m);
    }

    /// Time-driven work: heartbeat, SDO timeout, the master's heartbeat.
    pub fn poll(&mut self, now: Duration, raw: &Measured) {
        let m = &self.local(raw);
        self.node.poll(now, &mut self.out);
        // Heartbeats and timers alone change nothing the actual values depend on.
        if !self.out.events.is_empty() {
            self.fresh = None;
        }
        self.process_events(now, m);
    }

    fn process_events(&mut self, now: Duration, m: &Measured) {
        if self.out.events.is_empty() {
            return;
        }
        let mut events = std::mem::take(&mut self.out.events);
        // What the node changed in the dictionary, first: the handlers below read it.
        for ev in &events {
            match ev {
                // A reset put the dictionary back to defaults: the next refresh writes every
                // actual value again.
                NodeEvent::ResetApplication | NodeEvent::ResetCommunication => {
                    self.written = None;
                    if self.entries.is_some() {
                        self.entries = Some(LoopEntries::read(self.node.od()));
                    }
                }
                NodeEvent::Written { addr, .. } => {
                    // The bus wrote an actual value: the next refresh writes them all.
                    if ACTUAL_ENTRIES.contains(addr) {
                        self.written = None;
                    }
                    if let Some(e) = &mut self.entries {
                        e.reread(self.node.od(), *addr);
                    }
                }
                _ => {}
            }
        }
        let mut lost: Option<u16> = None;
        for ev in &events {
            match ev {
                NodeEvent::Written { addr, .. } if *addr == obj::CONTROLWORD => {
                    self.on_controlword(now, m);
                }
                NodeEvent::Written { addr, .. } if *addr == obj::MODES_OF_OPERATION => {
                    self.on_mode(now, m);
                }
                NodeEvent::Written { addr, .. } if *addr == obj::TARGET_POSITION => {
                    self.on_target(now);
                }
                NodeEvent::Nmt { from, to }
                    if *from == NmtState::Operational && *to != NmtState::Operational =>
                {
                    lost.get_or_insert(EMCY_COMMUNICATION);
                }
                // The TPDOs of this SYNC have been sampled: the torque's mean starts anew.
                NodeEvent::Sync { .. } => {
                    self.torque_sum = 0.0;
                    self.torque_span = 0.0;
                }
                NodeEvent::HeartbeatLost { .. } => lost = Some(emcy::code::HEARTBEAT),
                NodeEvent::ResetApplication => self.reset_application(now, m),
                _ => {}
            }
        }
        if let Some(code) = lost {
            self.connection_lost(code, now, m);
        }
        events.clear();
        self.out.events = events;
    }

    /// NMT reset node: the application restarts as at power-on.
    fn reset_application(&mut self, now: Duration, m: &Measured) {
        // As at power-up: an incremental encoder counts from here again.
        let m = &if self.params.encoder.needs_homing() {
            self.origin = self.origin.saturating_add(m.increments);
            self.homed = false;
            Measured {
                increments: 0,
                q: 0.0,
                ..*m
            }
        } else {
            *m
        };
        self.homing = homing::Status::Idle;
        self.psm = PowerStateMachine::new();
        self.psm.init_complete();
        self.mode = mode::NONE;
        self.ramp = None;
        self.following_since = None;
        self.following_error = false;
        self.segment = Segment::hold(m.q, now);
        self.torque = 0.0;
    }

    /// The entries the loop reads, as the dictionary holds them.
    fn entries(&self) -> LoopEntries {
        self.entries
            .unwrap_or_else(|| LoopEntries::read(self.node.od()))
    }

    fn od_i16(&self, addr: ObjectAddr) -> i16 {
        self.node.od().get::<i16>(addr).unwrap_or(0)
    }
    fn od_u16(&self, addr: ObjectAddr) -> u16 {
        self.node.od().get::<u16>(addr).unwrap_or(0)
    }
    fn od_u32(&self, addr: ObjectAddr) -> u32 {
        self.node.od().get::<u32>(addr).unwrap_or(0)
    }
    fn od_i32(&self, addr: ObjectAddr) -> i32 {
        self.node.od().get::<i32>(addr).unwrap_or(0)
    }

    fn on_controlword(&mut self, now: Duration, m: &Measured) {
        let cw = self.od_u16(obj::CONTROLWORD);
        self.sync_options();
        let taken = self.psm.controlword(cw);
        self.apply(&taken, now, m);
        let bit = cw & canopen::cia402::cw::HOMING_START != 0;
        let rising = bit && !self.homing_bit;
        self.homing_bit = bit;
        if self.mode != mode::HOMING || self.psm.state() != PowerState::OperationEnabled {
            return;
        }
        if rising {
            self.start_homing(now, m);
        } else if !bit && let homing::Status::Searching(search) = self.homing {
            // Bit 4 cleared: homing interrupted, the joint holds where the profile is.
            self.homing = homing::Status::Idle;
            self.segment = Segment::hold(search.p, now);
        }
    }

    /// The reference at power-up (and power restored): an incremental encoder counts from
    /// the joint's position now, an absolute one reports it.
    fn power_up_reference(&mut self, raw: &Measured) {
        if self.params.encoder.needs_homing() {
            self.origin = raw.increments;
            self.homed = false;
        } else {
            self.origin = 0;
            self.homed = true;
        }
        self.homing = homing::Status::Idle;
    }

    /// The encoder's reading in the drive's frame (0x6064).
    fn local(&self, raw: &Measured) -> Measured {
        let increments = raw.increments.saturating_sub(self.origin);
        Measured {
            increments,
            q: self.params.scale.position_from_drive(increments),
            ..*raw
        }
    }

    /// Rising edge of controlword bit 4 in homing mode: starts method 0x6098.
    fn start_homing(&mut self, now: Duration, m: &Measured) {
        let s = self.params.scale;
        let method = self.node.od().get::<i8>(obj::HOMING_METHOD).unwrap_or(0);
        let offset = self.od_i32(obj::HOME_OFFSET);
        let true_q = s.position_from_drive(m.increments.saturating_add(self.origin));
        self.homing = match method {
            arm_model::homing::CURRENT_POSITION | arm_model::homing::CURRENT_POSITION_35 => {
                // Here is home: the position becomes the home offset.
                self.origin = m
                    .increments
                    .saturating_add(self.origin)
                    .saturating_sub(offset);
                self.homed = true;
                let q = s.position_from_drive(offset);
                self.segment = Segment::hold(q, now);
                self.demand = q;
                homing::Status::Attained
            }
            arm_model::homing::INDEX_NEGATIVE | arm_model::homing::INDEX_POSITIVE => {
                let speed = s.distance_from_drive(self.od_u32(obj::HOMING_SPEED_ZERO));
                let accel = s.distance_from_drive(self.od_u32(obj::HOMING_ACCELERATION));
                if speed > 0.0 && accel > 0.0 {
                    let (p, _) = self.segment.eval(now);
                    homing::Status::Searching(homing::Search {
                        dir: if method == arm_model::homing::INDEX_POSITIVE {
                            1.0
                        } else {
                            -1.0
                        },
                        speed,
                        accel,
                        p,
                        v: 0.0,
                        start_true: true_q,
                        prev_true: true_q,
                        latched: false,
                    })
                } else {
                    homing::Status::Error
                }
            }
            _ => homing::Status::Error,
        };
    }

    /// One substep of a search: the profile's demand (p, v) in the drive's frame, after the
    /// mark (found at true angle `true_q`) moved the frame.
    fn homing_step(&mut self, now: Duration, dt: f64, true_q: f64) -> (f64, f64) {
        let homing::Status::Searching(mut search) = self.homing else {
            return self.segment.eval(now);
        };
        search.advance(dt);
        if !search.latched {
            if let Some(mark) = search.crossed(true_q, self.params.index_angle) {
                let s = self.params.scale;
                let offset = self.od_i32(obj::HOME_OFFSET);
                let origin = s.position_to_drive(mark).saturating_sub(offset);
                search.p += s.position_from_drive(self.origin.saturating_sub(origin));
                self.origin = origin;
                self.homed = true;
                search.latched = true;
            } else if search.exhausted(true_q) {
                self.homing = homing::Status::Error;
                self.segment = Segment::hold(search.p, now);
                return (search.p, 0.0);
            }
        }
        search.prev_true = true_q;
        if search.latched && search.v == 0.0 {
            self.homing = homing::Status::Attained;
            self.segment = Segment::hold(search.p, now);
        } else {
            self.homing = homing::Status::Searching(search);
        }
        (search.p, search.v)
    }

    /// 0x605A and 0x605E as the machine must see them (SDO may have changed them).
    fn sync_options(&mut self) {
        let _ = self
            .psm
            .set_quick_stop_option(self.od_i16(obj::QUICK_STOP_OPTION));
        let _ = self
            .psm
            .set_fault_reaction(self.od_i16(obj::FAULT_REACTION_OPTION));
    }

    /// The drive's side of the transitions the machine took.
    fn apply(&mut self, taken: &[Transition], now: Duration, m: &Measured) {
        let mut reaction_done = false;
        for t in taken {
            match t.to {
                PowerState::OperationEnabled => {
                    // Start from where the joint is: a stale 0x607A never makes it jump.
                    self.segment = Segment::hold(m.q, now);
                    self.csv_position = m.q;
                    self.demand = m.q;
                    self.ramp = None;
                    self.following_since = None;
                    self.following_error = false;
                    self.integral = 0.0;
                }
                PowerState::QuickStopActive => {
                    self.hold_bias = self.feed_forward();
                    self.start_ramp(now, m);
                }
                PowerState::FaultReactionActive => {
                    self.hold_bias = if powered(t.from) {
                        self.feed_forward()
                    } else {
                        0.0
                    };
                    self.start_ramp(now, m);
                    // A drive whose power stage was off has nothing to stop.
                    reaction_done = !powered(t.from);
                }
                PowerState::Fault => {
                    // The causes this drive detects are latched events: once reacted to,
                    // a fault reset may clear them.
                    self.psm.clear_fault();
                }
                PowerState::SwitchOnDisabled if t.number == 15 => {
                    self.node
                        .emergency(Emergency::new(emcy::code::NO_ERROR, 0), &mut self.out);
                }
                _ => {}
            }
        }
        if reaction_done {
            let more = self.psm.fault_reaction_complete();
            self.apply(&more, now, m);
        }
        if !self.psm.power_stage_on() {
            self.torque = 0.0;
            self.ramp = None;
        }
    }

    /// The torque feed-forward of the current mode, N m (what a ramp keeps holding).
    fn feed_forward(&self) -> f64 {
        let s = &self.params.scale;
        let e = self.entries();
        let offset = s.torque_from_drive(e.torque_offset);
        match self.mode {
            mode::CST => offset + s.torque_from_drive(e.target_torque),
            _ => offset,
        }
    }

    fn start_ramp(&mut self, now: Duration, m: &Measured) {
        let decel = self
            .params
            .scale
            .distance_from_drive(self.od_u32(obj::QUICK_STOP_DECELERATION).max(1));
        self.ramp = Some(Ramp {
            q0: m.q,
            v0: m.qd,
            decel,
            t0: now,
        });
    }

    fn on_mode(&mut self, now: Duration, m: &Measured) {
        let new = self
            .node
            .od()
            .get::<i8>(obj::MODES_OF_OPERATION)
            .unwrap_or(0);
        if new == self.mode || !mode_supported(new) {
            return;
        }
        self.mode = new;
        self.homing = homing::Status::Idle;
        self.segment = Segment::hold(m.q, now);
        self.csv_position = m.q;
        self.following_since = None;
        self.integral = 0.0;
    }

    fn software_limits(&self) -> Option<(i32, i32)> {
        let e = self.entries();
        // An unreferenced position says nothing about where the limits are.
        (self.homed && e.limit_min < e.limit_max).then_some((e.limit_min, e.limit_max))
    }

    fn on_target(&mut self, now: Duration) {
        if self.psm.state() != PowerState::OperationEnabled || self.mode != mode::CSP {
            return;
        }
        let mut target = self.od_i32(obj::TARGET_POSITION);
        self.limit_active = false;
        if let Some((lo, hi)) = self.software_limits() {
            let clamped = target.clamp(lo, hi);
            self.limit_active = clamped != target;
            target = clamped;
        }
        let (p, _) = self.segment.eval(now);
        self.segment = Segment {
            start: p,
            end: self.params.scale.position_from_drive(target),
            t0: now,
            period: self.interpolation_period(),
        };
    }

    /// 0x60C2 in seconds.
    fn interpolation_period(&self) -> f64 {
        let od = self.node.od();
        let value = od.get::<u8>(obj::INTERPOLATION_PERIOD).unwrap_or(0);
        let index = od.get::<i8>(obj::INTERPOLATION_INDEX).unwrap_or(-3);
        f64::from(value) * 10f64.powi(i32::from(index))
    }

    /// The master (or the bus) is gone: 0x6007 decides.
    fn connection_lost(&mut self, code: u16, now: Duration, m: &Measured) {
        if !matches!(
            self.psm.state(),
            PowerState::OperationEnabled | PowerState::QuickStopActive
        ) {
            return;
        }
        self.sync_options();
        // Options 2 and 3 act as the controlword commands disable voltage and quick stop.
        let taken = match self.od_i16(obj::ABORT_CONNECTION) {
            1 => return self.fault(code, now, m, code != emcy::code::HEARTBEAT),
            2 => self.psm.controlword(0x0000),
            3 => self.psm.controlword(0x0002),
            _ => return,
        };
        self.apply(&taken, now, m);
    }

    /// Enters the fault reaction with error `code` (sending EMCY when `send_emcy`).
    fn fault(&mut self, code: u16, now: Duration, m: &Measured, send_emcy: bool) {
        if matches!(
            self.psm.state(),
            PowerState::Fault | PowerState::FaultReactionActive
        ) {
            return;
        }
        if send_emcy {
            let register = emcy::register::GENERIC | emcy::register::PROFILE;
            self.node
                .emergency(Emergency::new(code, register), &mut self.out);
        }
        self.sync_options();
        let taken = self.psm.fault(code);
        self.apply(&taken, now, m);
    }

    /// The bus went off (or came back): a drive that was driving reacts as to a lost master.
    pub fn bus_off(&mut self, now: Duration, raw: &Measured) {
        let m = &self.local(raw);
        self.fresh = None;
        self.connection_lost(EMCY_COMMUNICATION, now, m);
    }

    /// The node loses power: everything off (a dead node).
    pub fn power_loss(&mut self) {
        self.fresh = None;
        self.psm = PowerStateMachine::new();
        self.torque = 0.0;
        self.ramp = None;
        self.out.clear();
    }

    /// The drive's control law for the substep starting at `now`: the motor torque, N m
    /// (0 when the power stage is off). Runs the monitoring and the automatic transitions.
    pub fn control(&mut self, now: Duration, raw: &Measured) -> f64 {
        self.fresh = None;
        let dt = self
            .last_control
            .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
        self.last_control = Some(now);
        let enabled = self.psm.state() == PowerState::OperationEnabled;
        let homing = if enabled && self.mode == mode::HOMING {
            Some(self.homing_step(now, dt, raw.q))
        } else {
            if let homing::Status::Searching(_) = self.homing {
                self.homing = homing::Status::Idle;
            }
            None
        };
        // After the step: a mark found moves the drive's frame.
        let m = &self.local(raw);
        let s = self.params.scale;
        let entries = self.entries();
        let offset = s.torque_from_drive(entries.torque_offset);
        let limit = s
            .torque_limit_from_drive(entries.max_torque)
            .min(self.params.torque_max);
        // What the loop does this substep: a torque straight through (CST), or a position
        // demand (p, v) followed by the PID with a torque bias.
        enum Law {
            Torque(f64),
            Position { p: f64, v: f64, bias: f64 },
        }
        let state = self.psm.state();
        let law = match state {
            PowerState::OperationEnabled => match self.mode {
                mode::CST => {
                    let target = s.torque_from_drive(entries.target_torque);
                    Law::Torque(target + offset)
                }
                mode::HOMING => {
                    let (p, v) = homing.unwrap_or_else(|| self.segment.eval(now));
                    Law::Position { p, v, bias: offset }
                }
                mode::CSV => {
                    let v = s.velocity_from_drive(entries.target_velocity);
                    self.csv_position += v * dt;
                    Law::Position {
                        p: self.csv_position,
                        v,
                        bias: offset,
                    }
                }
                _ => {
                    let (p, v) = self.segment.eval(now);
                    Law::Position { p, v, bias: offset }
                }
            },
            PowerState::QuickStopActive | PowerState::FaultReactionActive => {
                let Some(ramp) = self.ramp else {
                    self.torque = 0.0;
                    return 0.0;
                };
                let (p, v) = ramp.eval(now);
                if ramp.done(now) {
                    let taken = if state == PowerState::FaultReactionActive {
                        self.psm.fault_reaction_complete()
                    } else {
                        self.psm.quick_stop_complete()
                    };
                    self.apply(&taken, now, m);
                }
                Law::Position {
                    p,
                    v,
                    bias: self.hold_bias,
                }
            }
            _ => {
                self.torque = 0.0;
                return 0.0;
            }
        };
        if !self.psm.power_stage_on() {
            self.torque = 0.0;
            return 0.0;
        }
        let (tau, demand) = match law {
            Law::Torque(t) => (t, m.q),
            Law::Position { p, v, bias } => {
                let g = self.params.gains;
                let e = p - m.q;
                let before = self.integral;
                if g.ki > 0.0 {
                    let bound = limit / g.ki;
                    self.integral = (self.integral + e * dt).clamp(-bound, bound);
                }
                let tau = g.kp * e + g.ki * self.integral + g.kd * (v - m.qd) + bias;
                // Anti-windup: no integration while the output saturates the same way.
                if tau.abs() > limit && e * tau > 0.0 {
                    self.integral = before;
                }
                (tau, p)
            }
        };
        self.demand = demand;
        self.monitor(now, m, demand);
        if !self.psm.power_stage_on() {
            self.torque = 0.0;
            return 0.0;
        }
        let tau_sat = tau.clamp(-limit, limit);
        let clamped_target = self.limit_active && self.mode == mode::CSP;
        self.limit_active = clamped_target || tau_sat != tau;
        self.torque = tau_sat;
        tau_sat
    }

    /// Following error (CSP) and software position limits.
    fn monitor(&mut self, now: Duration, m: &Measured, demand: f64) {
        if self.psm.state() != PowerState::OperationEnabled {
            self.following_error = false;
            return;
        }
        let s = self.params.scale;
        let entries = self.entries();
        let window_inc = entries.following_window;
        let window = s.distance_from_drive(window_inc);
        if self.mode == mode::CSP && window_inc != u32::MAX {
            if (demand - m.q).abs() > window {
                let since = *self.following_since.get_or_insert(now);
                self.following_error = true;
                let timeout = Duration::from_millis(u64::from(entries.following_timeout));
                if now.saturating_sub(since) >= timeout {
                    self.fault(emcy::code::FOLLOWING_ERROR, now, m, true);
                    return;
                }
            } else {
                self.following_since = None;
                self.following_error = false;
            }
        } else {
            self.following_error = false;
        }
        if let Some((lo, hi)) = self.software_limits() {
            let margin = if self.mode == mode::CSP && window_inc != u32::MAX {
                i64::from(window_inc)
            } else {
                0
            };
            let p = i64::from(m.increments);
            if p < i64::from(lo) - margin || p > i64::from(hi) + margin {
                self.fault(emcy::code::POSITION_LIMIT, now, m, true);
            }
        }
    }

    /// The application's statusword bits (8..=13) for the state and loop now, with the
    /// joint at `q` rad (0x6064, the position the drive reports).
    fn application_bits(&self, q: f64) -> u16 {
        let state = self.psm.state();
        if state == PowerState::NotReadyToSwitchOn {
            return 0;
        }
        let mut word = sw::INITIALISED | sw::REMOTE;
        let enabled = state == PowerState::OperationEnabled;
        if enabled && self.mode == mode::HOMING {
            word |= match self.homing {
                homing::Status::Idle => sw::TARGET_REACHED,
                homing::Status::Searching(_) => 0,
                homing::Status::Attained => sw::TARGET_REACHED | sw::HOMING_ATTAINED,
                homing::Status::Error => sw::TARGET_REACHED | sw::HOMING_ERROR,
            };
            return word;
        }
        let reached = match state {
            PowerState::OperationEnabled => match self.mode {
                mode::CST => true,
                _ => {
                    let tol = (self.params.following_error_window * 0.1).max(1e-4);
                    (self.segment.end - self.demand).abs() < 1e-12 && (self.demand - q).abs() <= tol
                }
            },
            // CiA 402: bit 10 in quick stop active says the ramp has ended (0x605A 5..=8).
            PowerState::QuickStopActive => self.psm.quick_stop_halted(),
            PowerState::FaultReactionActive => false,
            _ => true,
        };
        if reached {
            word |= sw::TARGET_REACHED;
        }
        if self.limit_active && enabled {
            word |= sw::INTERNAL_LIMIT;
        }
        if enabled && matches!(self.mode, mode::CSP | mode::CSV | mode::CST) {
            word |= sw::FOLLOWS_COMMAND;
        }
        if self.following_error && enabled {
            word |= sw::FOLLOWING_ERROR;
        }
        word
    }

    fn compose_statusword(&self) -> u16 {
        self.statusword_at(self.last_q())
    }

    /// The statusword with the joint at `q` rad (0x6064).
    fn statusword_at(&self, q: f64) -> u16 {
        // The machine owns bits 0..=6 (bit 4 while the power stage is on, as an EPOS
        // shows: 0x0740, 0x0721, 0x0723, 0x0737); the application the rest.
        (self.psm.statusword() & 0x007F) | self.application_bits(q)
    }

    fn last_q(&self) -> f64 {
        self.params
            .scale
            .position_from_drive(self.od_i32(obj::POSITION_ACTUAL))
    }

    /// Writes the actual values into the dictionary (TPDOs sample them at SYNC, SDO reads
    /// see them).
    ///
    /// Only the entries whose value changed since the last call are written (all of them
    /// after a reset or a bus write to one of them), so the dictionary ends up as if all
    /// were.
    pub fn write_actuals(&mut self, raw: &Measured) {
        let m = &self.local(raw);
        self.write_local(m);
    }

    /// As [`Drive::write_actuals`], with the reading already in the drive's frame.
    fn write_local(&mut self, m: &Measured) {
        if self.fresh == Some(*m) {
            return;
        }
        let s = self.params.scale;
        let demand = s.position_to_drive(self.demand);
        let new = Actuals {
            position: m.increments,
            velocity: m.velocity_increments,
            torque: s.torque_to_drive(self.torque_actual()),
            demand,
            following_error: demand.saturating_sub(m.increments),
            error_code: self.psm.error_code(),
            mode: self.mode,
            // The statusword reports against the position written with it.
            statusword: self.statusword_at(s.position_from_drive(m.increments)),
        };
        self.fresh = Some(*m);
        let old = self.written.replace(new);
        if old == Some(new) {
            return;
        }
        let changed = |f: fn(&Actuals) -> i64| old.is_none_or(|o| f(&o) != f(&new));
        // The entries exist with these types (dictionary::build), so the puts cannot fail.
        if changed(|a| a.position.into()) {
            let _ = self.node.put(obj::POSITION_ACTUAL, new.position);
        }
        if changed(|a| a.velocity.into()) {
            let _ = self.node.put(obj::VELOCITY_ACTUAL, new.velocity);
        }
        if changed(|a| a.torque.into()) {
            let _ = self.node.put(obj::TORQUE_ACTUAL, new.torque);
        }
        if changed(|a| a.demand.into()) {
            let _ = self.node.put(obj::POSITION_DEMAND, new.demand);
        }
        if changed(|a| a.following_error.into()) {
            let _ = self
                .node
                .put(obj::FOLLOWING_ERROR_ACTUAL, new.following_error);
        }
        if changed(|a| a.error_code.into()) {
            let _ = self.node.put(obj::ERROR_CODE, new.error_code);
        }
        if changed(|a| a.mode.into()) {
            let _ = self.node.put(obj::MODES_DISPLAY, new.mode);
        }
        if changed(|a| a.statusword.into()) {
            let _ = self.node.put(obj::STATUSWORD, new.statusword);
        }
    }
}

/// SDO writes the drive refuses beyond the dictionary's own rules: modes it does not run.
fn guard(_od: &ObjectDictionary, addr: ObjectAddr, data: &[u8]) -> Result<(), AbortCode> {
    if addr == obj::MODES_OF_OPERATION {
        let [m] = data else {
            return Err(AbortCode::LengthMismatch);
        };
        if !mode_supported(*m as i8) {
            return Err(AbortCode::InvalidValue);
        }
    }
    Ok(())
}
