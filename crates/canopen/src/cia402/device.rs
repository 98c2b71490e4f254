//! The device side of CiA 402: the power state machine with every transition of the
//! standard (quick stop per 0x605A, fault reaction per 0x605E, fault reset on the rising
//! edge of controlword bit 7), the drive objects of canopen.md, and [`Drive402`], which runs
//! the machine on a node's dictionary.

use super::{Command, Mode, State, obj, sw};
use crate::od::{Entry, Object, ObjectDictionary, ObjectKind, Value};
use crate::sdo::AbortCode;

/// What 0x605A asks of a quick stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum QuickStopOption {
    /// 0: disable the drive function at once (switch on disabled).
    DisableDrive,
    /// 1..=4: slow down (1 slow-down ramp, 2 quick-stop ramp, 3 current limit, 4 voltage
    /// limit), then switch on disabled.
    RampThenDisable(u8),
    /// 5..=8: slow down as 1..=4, then stay in quick stop active.
    RampThenStay(u8),
}

impl QuickStopOption {
    /// From the 0x605A value; others (vendor codes) are `None`.
    pub const fn from_code(code: i16) -> Option<QuickStopOption> {
        Some(match code {
            0 => QuickStopOption::DisableDrive,
            1..=4 => QuickStopOption::RampThenDisable(code as u8),
            5..=8 => QuickStopOption::RampThenStay(code as u8 - 4),
            _ => return None,
        })
    }
    /// The 0x605A value.
    pub const fn code(self) -> i16 {
        match self {
            QuickStopOption::DisableDrive => 0,
            QuickStopOption::RampThenDisable(r) => r as i16,
            QuickStopOption::RampThenStay(r) => r as i16 + 4,
        }
    }
}

/// Which deceleration the application applies while stopping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopRamp {
    /// Power off at once (motor coasts).
    None,
    /// The slow-down ramp (profile deceleration).
    SlowDown,
    /// The quick-stop ramp (0x6085).
    QuickStop,
    /// At the current limit.
    CurrentLimit,
    /// At the voltage limit.
    VoltageLimit,
}

impl StopRamp {
    const fn from_option(r: u8) -> StopRamp {
        match r {
            1 => StopRamp::SlowDown,
            2 => StopRamp::QuickStop,
            3 => StopRamp::CurrentLimit,
            4 => StopRamp::VoltageLimit,
            _ => StopRamp::None,
        }
    }
}

/// One transition taken, numbered as in CiA 402 figure 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Transition {
    /// 1..=16.
    pub number: u8,
    /// State left.
    pub from: State,
    /// State entered.
    pub to: State,
}

/// The power state machine of one axis. The application reports what only it knows
/// (initialisation done, a fault, the end of a stopping ramp) and reads the state and the
/// statusword.
#[derive(Debug, Clone)]
pub struct PowerStateMachine {
    state: State,
    prev_cw: u16,
    quick_stop: QuickStopOption,
    /// 0x605E: 0 disables the drive at once, 1..=4 ramp as for quick stop.
    fault_reaction: i16,
    fault_present: bool,
    error_code: u16,
    extra: u16,
    /// In quick stop active with 0x605A 5..=8: the ramp has ended (statusword bit 10).
    halted: bool,
}

impl Default for PowerStateMachine {
    fn default() -> Self {
        PowerStateMachine::new()
    }
}

impl PowerStateMachine {
    /// A machine in "not ready to switch on" (transition 0 taken), quick stop option 2.
    pub fn new() -> PowerStateMachine {
        PowerStateMachine {
            state: State::NotReadyToSwitchOn,
            prev_cw: 0,
            quick_stop: QuickStopOption::RampThenDisable(2),
            fault_reaction: 2,
            fault_present: false,
            error_code: 0,
            extra: 0,
            halted: false,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The drive follows setpoints (operation enabled).
    pub fn drive_enabled(&self) -> bool {
        self.state == State::OperationEnabled
    }

    /// The power stage is on (operation enabled, quick stop active, fault reaction active).
    pub fn power_stage_on(&self) -> bool {
        matches!(
            self.state,
            State::OperationEnabled | State::QuickStopActive | State::FaultReactionActive
        )
    }

    /// The ramp the application must run now: during quick stop and fault reaction.
    pub fn stop_ramp(&self) -> Option<StopRamp> {
        match self.state {
            State::QuickStopActive => Some(match self.quick_stop {
                QuickStopOption::DisableDrive => StopRamp::None,
                QuickStopOption::RampThenDisable(r) | QuickStopOption::RampThenStay(r) => {
                    StopRamp::from_option(r)
                }
            }),
            State::FaultReactionActive => Some(StopRamp::from_option(
                u8::try_from(self.fault_reaction).unwrap_or(0),
            )),
            _ => None,
        }
    }

    /// Sets 0x605A; vendor codes are refused with 0x06090030.
    pub fn set_quick_stop_option(&mut self, code: i16) -> Result<(), AbortCode> {
        self.quick_stop = QuickStopOption::from_code(code).ok_or(AbortCode::InvalidValue)?;
        Ok(())
    }

    /// Sets 0x605E (0..=4); others are refused with 0x06090030.
    pub fn set_fault_reaction(&mut self, code: i16) -> Result<(), AbortCode> {
        if !(0..=4).contains(&code) {
            return Err(AbortCode::InvalidValue);
        }
        self.fault_reaction = code;
        Ok(())
    }

    /// Application bits of the statusword (7..=15: warning, remote, target reached, ...).
    /// Bits 0..=6 belong to the machine and are ignored here.
    pub fn set_status_bits(&mut self, mask: u16, value: u16) {
        let mask = mask & !sw::STATE_BITS;
        self.extra = (self.extra & !mask) | (value & mask);
    }

    /// In quick stop active with 0x605A 5..=8, the stopping ramp has ended
    /// ([`PowerStateMachine::quick_stop_complete`]): the drive holds at rest there.
    pub fn quick_stop_halted(&self) -> bool {
        self.state == State::QuickStopActive && self.halted
    }

    /// The statusword: the state's pattern, voltage enabled while the power stage is on,
    /// and the application's bits. In quick stop active the machine owns bit 10 (target
    /// reached): clear while the ramp runs, set once it has ended with 0x605A 5..=8
    /// (CiA 402 6.2), so a master can wait for "stop done".
    pub fn statusword(&self) -> u16 {
        let voltage = if self.power_stage_on() {
            sw::VOLTAGE_ENABLED
        } else {
            0
        };
        let mut word = self.state.pattern().1 | voltage | self.extra;
        if self.state == State::QuickStopActive {
            word &= !sw::TARGET_REACHED;
            if self.halted {
                word |= sw::TARGET_REACHED;
            }
        }
        word
    }

    /// The error code of the last fault (0x603F), 0 after a successful reset.
    pub fn error_code(&self) -> u16 {
        self.error_code
    }

    fn go(&mut self, number: u8, to: State, out: &mut Vec<Transition>) {
        out.push(Transition {
            number,
            from: self.state,
            to,
        });
        self.state = to;
        self.halted = false;
    }

    /// Transition 1: initialisation finished.
    pub fn init_complete(&mut self) -> Vec<Transition> {
        let mut out = Vec::new();
        if self.state == State::NotReadyToSwitchOn {
            self.go(1, State::SwitchOnDisabled, &mut out);
        }
        out
    }

    /// Feeds a controlword (0x6040). Commands the current state has no transition for
    /// leave it unchanged (empty result).
    pub fn controlword(&mut self, word: u16) -> Vec<Transition> {
        let cmd = Command::decode(word, self.prev_cw);
        self.prev_cw = word;
        let mut out = Vec::new();
        let Some(cmd) = cmd else { return out };
        use Command as C;
        use State as S;
        match (self.state, cmd) {
            (S::SwitchOnDisabled, C::Shutdown) => self.go(2, S::ReadyToSwitchOn, &mut out),
            (S::ReadyToSwitchOn, C::SwitchOn) => self.go(3, S::SwitchedOn, &mut out),
            (S::ReadyToSwitchOn, C::EnableOperation) => {
                self.go(3, S::SwitchedOn, &mut out);
                self.go(4, S::OperationEnabled, &mut out);
            }
            (S::SwitchedOn, C::EnableOperation) => self.go(4, S::OperationEnabled, &mut out),
            (S::OperationEnabled, C::SwitchOn) => self.go(5, S::SwitchedOn, &mut out),
            (S::SwitchedOn, C::Shutdown) => self.go(6, S::ReadyToSwitchOn, &mut out),
            (S::ReadyToSwitchOn, C::QuickStop | C::DisableVoltage) => {
                self.go(7, S::SwitchOnDisabled, &mut out);
            }
            (S::OperationEnabled, C::Shutdown) => self.go(8, S::ReadyToSwitchOn, &mut out),
            (S::OperationEnabled, C::DisableVoltage) => self.go(9, S::SwitchOnDisabled, &mut out),
            (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => {
                self.go(10, S::SwitchOnDisabled, &mut out);
            }
            (S::OperationEnabled, C::QuickStop) => {
                self.go(11, S::QuickStopActive, &mut out);
                if self.quick_stop == QuickStopOption::DisableDrive {
                    self.go(12, S::SwitchOnDisabled, &mut out);
                }
            }
            (S::QuickStopActive, C::DisableVoltage) => self.go(12, S::SwitchOnDisabled, &mut out),
            (S::QuickStopActive, C::EnableOperation)
                if matches!(self.quick_stop, QuickStopOption::RampThenStay(_)) =>
            {
                self.go(16, S::OperationEnabled, &mut out);
            }
            (S::Fault, C::FaultReset) if !self.fault_present => {
                self.error_code = 0;
                self.go(15, S::SwitchOnDisabled, &mut out);
            }
            _ => {}
        }
        out
    }

    /// The stopping ramp of a quick stop ended (motor at rest): transition 12 for 0x605A
    /// options 1..=4; options 5..=8 stay in quick stop active, halted (statusword bit 10).
    pub fn quick_stop_complete(&mut self) -> Vec<Transition> {
        let mut out = Vec::new();
        if self.state != State::QuickStopActive {
            return out;
        }
        match self.quick_stop {
            QuickStopOption::RampThenDisable(_) => self.go(12, State::SwitchOnDisabled, &mut out),
            QuickStopOption::RampThenStay(_) => self.halted = true,
            QuickStopOption::DisableDrive => {}
        }
        out
    }

    /// A fault occurred (transition 13 from any state but the fault ones); `code` goes to
    /// 0x603F. With fault reaction 0 the reaction completes at once (transition 14). The
    /// fault stays present, and fault reset refused, until [`PowerStateMachine::clear_fault`].
    pub fn fault(&mut self, code: u16) -> Vec<Transition> {
        let mut out = Vec::new();
        self.fault_present = true;
        if matches!(self.state, State::Fault | State::FaultReactionActive) {
            return out;
        }
        self.error_code = code;
        self.go(13, State::FaultReactionActive, &mut out);
        if self.fault_reaction == 0 {
            self.go(14, State::Fault, &mut out);
        }
        out
    }

    /// The cause of the fault is gone: a fault reset will now be accepted.
    pub fn clear_fault(&mut self) {
        self.fault_present = false;
    }

    /// The fault reaction (stopping ramp) ended: transition 14.
    pub fn fault_reaction_complete(&mut self) -> Vec<Transition> {
        let mut out = Vec::new();
        if self.state == State::FaultReactionActive {
            self.go(14, State::Fault, &mut out);
        }
        out
    }
}

/// Adds the CiA 402 objects of canopen.md to `od`, with the types, access rights and PDO
/// mappability of the standard. `supported` fills 0x6502; `rated_torque_mnm` is 0x6076.
pub fn add_objects(od: &mut ObjectDictionary, supported: &[Mode], rated_torque_mnm: u32) {
    let var = |od: &mut ObjectDictionary, a: crate::id::ObjectAddr, e: Entry| {
        od.insert(a.index.0, Object::var(e));
    };
    var(
        od,
        obj::ERROR_CODE,
        Entry::new("Error code", Value::U16(0)).ro().mappable(),
    );
    var(
        od,
        obj::CONTROLWORD,
        Entry::new("Controlword", Value::U16(0)).mappable(),
    );
    var(
        od,
        obj::STATUSWORD,
        Entry::new("Statusword", Value::U16(0)).ro().mappable(),
    );
    var(
        od,
        obj::QUICK_STOP_OPTION,
        Entry::new("Quick stop option code", Value::I16(2)).limits(0, 8),
    );
    var(
        od,
        obj::FAULT_REACTION_OPTION,
        Entry::new("Fault reaction option code", Value::I16(2)).limits(0, 4),
    );
    var(
        od,
        obj::MODES_OF_OPERATION,
        Entry::new("Modes of operation", Value::I8(0)).mappable(),
    );
    var(
        od,
        obj::MODES_DISPLAY,
        Entry::new("Modes of operation display", Value::I8(0))
            .ro()
            .mappable(),
    );
    var(
        od,
        obj::POSITION_ACTUAL,
        Entry::new("Position actual value", Value::I32(0))
            .ro()
            .mappable(),
    );
    var(
        od,
        obj::FOLLOWING_ERROR_WINDOW,
        Entry::new("Following error window", Value::U32(2000)),
    );
    var(
        od,
        obj::FOLLOWING_ERROR_TIMEOUT,
        Entry::new("Following error time out", Value::U16(10)),
    );
    var(
        od,
        obj::VELOCITY_ACTUAL,
        Entry::new("Velocity actual value", Value::I32(0))
            .ro()
            .mappable(),
    );
    var(
        od,
        obj::TARGET_TORQUE,
        Entry::new("Target torque", Value::I16(0)).mappable(),
    );
    var(
        od,
        obj::MAX_TORQUE,
        Entry::new("Max torque", Value::U16(1000)).mappable(),
    );
    var(
        od,
        obj::RATED_TORQUE,
        Entry::new("Motor rated torque", Value::U32(rated_torque_mnm)),
    );
    var(
        od,
        obj::TORQUE_ACTUAL,
        Entry::new("Torque actual value", Value::I16(0))
            .ro()
            .mappable(),
    );
    var(
        od,
        obj::TARGET_POSITION,
        Entry::new("Target position", Value::I32(0)).mappable(),
    );
    od.insert(
        obj::SOFTWARE_LIMIT_MIN.index.0,
        Object::record(
            "Software position limit",
            ObjectKind::Array,
            vec![
                Entry::new("Min position limit", Value::I32(i32::MIN)),
                Entry::new("Max position limit", Value::I32(i32::MAX)),
            ],
        ),
    );
    var(
        od,
        obj::MAX_PROFILE_VELOCITY,
        Entry::new("Max profile velocity", Value::U32(u32::MAX)).mappable(),
    );
    var(
        od,
        obj::MAX_MOTOR_SPEED,
        Entry::new("Max motor speed", Value::U32(u32::MAX)),
    );
    var(
        od,
        obj::QUICK_STOP_DECELERATION,
        Entry::new("Quick stop deceleration", Value::U32(10_000)),
    );
    var(
        od,
        obj::TORQUE_OFFSET,
        Entry::new("Torque offset", Value::I16(0)).mappable(),
    );
    od.insert(
        obj::INTERPOLATION_PERIOD.index.0,
        Object::record(
            "Interpolation time period",
            ObjectKind::Record,
            vec![
                Entry::new("Interpolation time period value", Value::U8(4)),
                Entry::new("Interpolation time index", Value::I8(-3)).limits(-128, 63),
            ],
        ),
    );
    var(
        od,
        obj::TARGET_VELOCITY,
        Entry::new("Target velocity", Value::I32(0)).mappable(),
    );
    let bits = supported.iter().fold(0u32, |b, m| b | m.supported_bit());
    var(
        od,
        obj::SUPPORTED_MODES,
        Entry::new("Supported drive modes", Value::U32(bits)).constant(),
    );
}

/// The whole dictionary of a CiA 402 drive at `node`: the communication area of `comm`
/// (device type forced to [`super::DEVICE_TYPE_SERVO`]) plus [`add_objects`].
pub fn dictionary(
    node: crate::id::NodeId,
    comm: &crate::od::comm::CommProfile,
    supported: &[Mode],
    rated_torque_mnm: u32,
) -> ObjectDictionary {
    let mut profile = comm.clone();
    profile.device_type = super::DEVICE_TYPE_SERVO;
    let mut od = crate::od::comm::dictionary(node, &profile);
    add_objects(&mut od, supported, rated_torque_mnm);
    od
}

/// A write guard for [`crate::node::DeviceNode::set_write_guard`]: 0x6060 accepts only the
/// modes in 0x6502 (else 0x06090030), 0x605A only 0..=8 and 0x605E only 0..=4 (the
/// dictionary's limits do that too). Mode changes are allowed in any state, as CiA 402
/// leaves it to the device.
pub fn write_guard() -> crate::node::WriteGuard {
    Box::new(|od, addr, data| {
        if addr == obj::MODES_OF_OPERATION {
            let supported = od.get::<u32>(obj::SUPPORTED_MODES).unwrap_or(0);
            let [code] = data else {
                return Err(AbortCode::LengthMismatch);
            };
            let ok =
                Mode::from_code(*code as i8).is_some_and(|m| supported & m.supported_bit() != 0);
            if !ok {
                return Err(AbortCode::InvalidValue);
            }
        }
        Ok(())
    })
}

/// Runs a [`PowerStateMachine`] on a node's dictionary: reads 0x6040, 0x605A, 0x605E and
/// 0x6060; writes 0x6041, 0x6061 and 0x603F. Call [`Drive402::update`] after every write
/// from the bus (SDO or RPDO), on every SYNC, and after the application changed something.
#[derive(Debug, Clone, Default)]
pub struct Drive402 {
    machine: PowerStateMachine,
}

impl Drive402 {
    /// A drive in "not ready to switch on".
    pub fn new() -> Drive402 {
        Drive402::default()
    }

    /// The state machine (to report faults, ramp ends and application bits).
    pub fn machine(&mut self) -> &mut PowerStateMachine {
        &mut self.machine
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.machine.state()
    }

    /// The active mode (0x6061), if valid.
    pub fn mode(&self, od: &ObjectDictionary) -> Option<Mode> {
        od.get::<i8>(obj::MODES_DISPLAY)
            .ok()
            .and_then(Mode::from_code)
    }

    /// Takes the bus's writes into the machine and publishes its outputs; returns the
    /// transitions taken.
    pub fn update(&mut self, od: &mut ObjectDictionary) -> Vec<Transition> {
        if let Ok(q) = od.get::<i16>(obj::QUICK_STOP_OPTION) {
            let _ = self.machine.set_quick_stop_option(q);
        }
        if let Ok(f) = od.get::<i16>(obj::FAULT_REACTION_OPTION) {
            let _ = self.machine.set_fault_reaction(f);
        }
        // The controlword is a level: a command whose state was reached later (e.g. a
        // shutdown written before initialisation ended) still takes effect. Only the fault
        // reset needs an edge, which the machine tracks itself.
        let out = match od.get::<u16>(obj::CONTROLWORD) {
            Ok(cw) => self.machine.controlword(cw),
            Err(_) => Vec::new(),
        };
        self.publish(od);
        out
    }

    /// Writes statusword, mode display and error code into `od`.
    pub fn publish(&self, od: &mut ObjectDictionary) {
        let _ = od.put(obj::STATUSWORD, self.machine.statusword());
        let _ = od.put(obj::ERROR_CODE, self.machine.error_code());
        if let Ok(m) = od.get::<i8>(obj::MODES_OF_OPERATION) {
            let supported = od.get::<u32>(obj::SUPPORTED_MODES).unwrap_or(0);
            if Mode::from_code(m).is_some_and(|m| supported & m.supported_bit() != 0) {
                let _ = od.put(obj::MODES_DISPLAY, m);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::cw;
    use super::*;
    use State as S;

    fn numbers(t: &[Transition]) -> Vec<u8> {
        t.iter().map(|t| t.number).collect()
    }

    fn ready() -> PowerStateMachine {
        let mut m = PowerStateMachine::new();
        assert_eq!(numbers(&m.init_complete()), [1]);
        m
    }

    fn enabled() -> PowerStateMachine {
        let mut m = ready();
        m.controlword(cw::SHUTDOWN);
        m.controlword(cw::SWITCH_ON);
        m.controlword(cw::ENABLE_OPERATION);
        assert_eq!(m.state(), S::OperationEnabled);
        m
    }

    #[test]
    fn the_epos_bring_up_trace_byte_exactly() {
        let mut m = ready();
        m.set_status_bits(sw::MANUFACTURER_8 | sw::REMOTE | sw::TARGET_REACHED, 0xFFFF);
        let mut trace = vec![m.statusword()];
        for w in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
            m.controlword(w);
            trace.push(m.statusword());
        }
        assert_eq!(trace, [0x0740, 0x0721, 0x0723, 0x0737]);
    }

    #[test]
    fn every_transition_of_the_standard() {
        // (setup, input, expected transitions, end state)
        let check = |mut m: PowerStateMachine, word: u16, want: &[u8], end: State| {
            let from = m.state();
            let got = m.controlword(word);
            assert_eq!(numbers(&got), want, "{from} + {word:#06x}");
            assert_eq!(m.state(), end, "{from} + {word:#06x}");
        };
        let rtso = || {
            let mut m = ready();
            m.controlword(cw::SHUTDOWN);
            m
        };
        let so = || {
            let mut m = rtso();
            m.controlword(cw::SWITCH_ON);
            m
        };
        check(ready(), cw::SHUTDOWN, &[2], S::ReadyToSwitchOn);
        check(rtso(), cw::SWITCH_ON, &[3], S::SwitchedOn);
        check(rtso(), cw::ENABLE_OPERATION, &[3, 4], S::OperationEnabled);
        check(so(), cw::ENABLE_OPERATION, &[4], S::OperationEnabled);
        check(enabled(), cw::SWITCH_ON, &[5], S::SwitchedOn);
        check(so(), cw::SHUTDOWN, &[6], S::ReadyToSwitchOn);
        check(rtso(), cw::QUICK_STOP, &[7], S::SwitchOnDisabled);
        check(rtso(), cw::DISABLE_VOLTAGE, &[7], S::SwitchOnDisabled);
        check(enabled(), cw::SHUTDOWN, &[8], S::ReadyToSwitchOn);
        check(enabled(), cw::DISABLE_VOLTAGE, &[9], S::SwitchOnDisabled);
        check(so(), cw::DISABLE_VOLTAGE, &[10], S::SwitchOnDisabled);
        check(so(), cw::QUICK_STOP, &[10], S::SwitchOnDisabled);
        check(enabled(), cw::QUICK_STOP, &[11], S::QuickStopActive);
        let qsa = || {
            let mut m = enabled();
            m.controlword(cw::QUICK_STOP);
            m
        };
        check(qsa(), cw::DISABLE_VOLTAGE, &[12], S::SwitchOnDisabled);
        // 13, 14: fault from any state.
        for mut m in [ready(), rtso(), so(), enabled(), qsa()] {
            let from = m.state();
            assert_eq!(numbers(&m.fault(0x2310)), [13], "{from}");
            assert_eq!(m.state(), S::FaultReactionActive);
            assert_eq!(m.stop_ramp(), Some(StopRamp::QuickStop), "0x605E = 2");
            assert_eq!(numbers(&m.fault_reaction_complete()), [14]);
            assert_eq!(m.statusword() & 0x4F, 0x08);
            assert_eq!(m.error_code(), 0x2310);
        }
        // 15: fault reset on the rising edge only, and only once the cause is gone.
        let mut f = enabled();
        f.fault(0x8611);
        f.fault_reaction_complete();
        assert!(
            f.controlword(cw::FAULT_RESET).is_empty(),
            "cause still present"
        );
        f.clear_fault();
        assert!(
            f.controlword(cw::FAULT_RESET).is_empty(),
            "bit 7 held: no edge"
        );
        f.controlword(0x0000);
        assert_eq!(numbers(&f.controlword(cw::FAULT_RESET)), [15]);
        assert_eq!(f.state(), S::SwitchOnDisabled);
        assert_eq!(f.error_code(), 0);
        // 16: back from quick stop with option 5..=8.
        let mut m = enabled();
        m.set_quick_stop_option(6).unwrap();
        m.controlword(cw::QUICK_STOP);
        assert_eq!(m.stop_ramp(), Some(StopRamp::QuickStop));
        assert!(
            m.quick_stop_complete().is_empty(),
            "option 6 stays in quick stop"
        );
        assert_eq!(m.state(), S::QuickStopActive);
        assert_eq!(numbers(&m.controlword(cw::ENABLE_OPERATION)), [16]);
        assert_eq!(m.state(), S::OperationEnabled);
    }

    #[test]
    fn quick_stop_options() {
        // Option 2: ramp, then switch on disabled when the ramp ends.
        let mut m = enabled();
        m.controlword(cw::QUICK_STOP);
        assert_eq!(m.statusword() & 0x6F, 0x07);
        assert_eq!(
            m.statusword() & sw::QUICK_STOP,
            0,
            "bit 5 low in quick stop"
        );
        assert_eq!(numbers(&m.quick_stop_complete()), [12]);
        assert_eq!(m.state(), S::SwitchOnDisabled);
        // Option 0: the drive is disabled at once.
        let mut m = enabled();
        m.set_quick_stop_option(0).unwrap();
        assert_eq!(numbers(&m.controlword(cw::QUICK_STOP)), [11, 12]);
        assert_eq!(m.state(), S::SwitchOnDisabled);
        // Option 2: enable operation does not leave quick stop.
        let mut m = enabled();
        m.controlword(cw::QUICK_STOP);
        assert!(m.controlword(cw::ENABLE_OPERATION).is_empty());
        assert_eq!(m.state(), S::QuickStopActive);
        assert_eq!(m.set_quick_stop_option(9), Err(AbortCode::InvalidValue));
        assert_eq!(
            QuickStopOption::from_code(7),
            Some(QuickStopOption::RampThenStay(3))
        );
        assert_eq!(QuickStopOption::RampThenStay(3).code(), 7);
        // Fault reaction 0: straight to fault.
        let mut m = enabled();
        m.set_fault_reaction(0).unwrap();
        assert_eq!(numbers(&m.fault(0x1000)), [13, 14]);
        assert_eq!(m.set_fault_reaction(5), Err(AbortCode::InvalidValue));
    }

    #[test]
    fn quick_stop_with_options_5_to_8_reports_the_halt_in_bit_10() {
        for option in 5..=8 {
            let mut m = enabled();
            m.set_status_bits(sw::TARGET_REACHED, sw::TARGET_REACHED);
            m.set_quick_stop_option(option).unwrap();
            m.controlword(cw::QUICK_STOP);
            assert_eq!(m.statusword() & 0x6F, 0x07, "{option}: quick stop active");
            assert_eq!(
                m.statusword() & sw::TARGET_REACHED,
                0,
                "{option}: ramp running"
            );
            assert!(!m.quick_stop_halted());
            assert!(m.quick_stop_complete().is_empty());
            assert!(m.quick_stop_halted());
            assert_eq!(
                m.statusword() & 0x046F,
                0x0407,
                "{option}: halted, bit 10 set in quick stop active"
            );
            // Back to operation enabled: the halt is over, the application's bit again.
            m.set_status_bits(sw::TARGET_REACHED, 0);
            m.controlword(cw::ENABLE_OPERATION);
            assert_eq!(m.state(), S::OperationEnabled);
            assert!(!m.quick_stop_halted());
            assert_eq!(m.statusword() & sw::TARGET_REACHED, 0);
            // A second quick stop starts with the ramp running again.
            m.controlword(cw::QUICK_STOP);
            assert_eq!(
                m.statusword() & sw::TARGET_REACHED,
                0,
                "{option}: ramp again"
            );
        }
    }

    #[test]
    fn illegal_commands_leave_the_state_unchanged() {
        let states: Vec<(State, PowerStateMachine)> = {
            let mut v = Vec::new();
            v.push((S::NotReadyToSwitchOn, PowerStateMachine::new()));
            v.push((S::SwitchOnDisabled, ready()));
            let mut f = enabled();
            f.fault(1);
            v.push((S::FaultReactionActive, f.clone()));
            f.fault_reaction_complete();
            v.push((S::Fault, f));
            v
        };
        for (state, m) in states {
            for w in [
                cw::SWITCH_ON,
                cw::ENABLE_OPERATION,
                cw::QUICK_STOP,
                cw::DISABLE_VOLTAGE,
            ] {
                let mut m = m.clone();
                assert!(m.controlword(w).is_empty(), "{state} + {w:#06x}");
                assert_eq!(m.state(), state);
            }
        }
        // Not ready: even shutdown is ignored until initialisation ends.
        let mut m = PowerStateMachine::new();
        assert!(m.controlword(cw::SHUTDOWN).is_empty());
        // A second fault during fault reaction changes nothing.
        let mut m = enabled();
        m.fault(1);
        assert!(m.fault(2).is_empty());
        assert_eq!(m.error_code(), 1);
    }

    #[test]
    fn drive_runs_on_the_dictionary() {
        let mut od = ObjectDictionary::new();
        add_objects(
            &mut od,
            &[Mode::CyclicSyncPosition, Mode::CyclicSyncTorque],
            1500,
        );
        let mut d = Drive402::new();
        d.machine().init_complete();
        d.publish(&mut od);
        assert_eq!(od.get::<u16>(obj::STATUSWORD), Ok(0x0040));
        od.put(obj::CONTROLWORD, cw::SHUTDOWN).unwrap();
        od.put(obj::MODES_OF_OPERATION, 10i8).unwrap();
        assert_eq!(numbers(&d.update(&mut od)), [2]);
        assert_eq!(od.get::<u16>(obj::STATUSWORD), Ok(0x0021));
        assert_eq!(d.mode(&od), Some(Mode::CyclicSyncTorque));
        // Unsupported mode: the display keeps the old one; the guard refuses it on SDO.
        od.put(obj::MODES_OF_OPERATION, 9i8).unwrap();
        d.update(&mut od);
        assert_eq!(d.mode(&od), Some(Mode::CyclicSyncTorque));
        let g = write_guard();
        assert_eq!(
            g(&od, obj::MODES_OF_OPERATION, &[9]),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(g(&od, obj::MODES_OF_OPERATION, &[8]), Ok(()));
        assert_eq!(od.get::<u32>(obj::SUPPORTED_MODES), Ok(0x280));
        // 0x605A from the dictionary reaches the machine.
        od.put(obj::QUICK_STOP_OPTION, 0i16).unwrap();
        od.put(obj::CONTROLWORD, cw::ENABLE_OPERATION).unwrap();
        assert_eq!(numbers(&d.update(&mut od)), [3, 4]);
        od.put(obj::CONTROLWORD, cw::QUICK_STOP).unwrap();
        assert_eq!(numbers(&d.update(&mut od)), [11, 12]);
        // Same controlword again: no new command.
        assert!(d.update(&mut od).is_empty());
    }
}
