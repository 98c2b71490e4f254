//! CiA 402 (drives and motion control): the objects, controlword commands, statusword
//! states, modes of operation; the device-side power state machine ([`device`]), the
//! master-side bring-up helper ([`master`]) and the PDO mapping of the bus contract with its
//! payload codec ([`process_data`]).

pub mod device;
pub mod master;
pub mod process_data;

pub use process_data::typical_pdos;

use std::fmt;

/// The CiA 402 objects this bus uses (canopen.md), as dictionary addresses.
pub mod obj {
    use crate::id::ObjectAddr;

    /// 0x6007 abort connection option code (I16): what a lost master does to the drive.
    pub const ABORT_CONNECTION: ObjectAddr = ObjectAddr::new(0x6007, 0);
    /// 0x603F error code (U16, ro).
    pub const ERROR_CODE: ObjectAddr = ObjectAddr::new(0x603F, 0);
    /// 0x6040 controlword (U16, rw).
    pub const CONTROLWORD: ObjectAddr = ObjectAddr::new(0x6040, 0);
    /// 0x6041 statusword (U16, ro).
    pub const STATUSWORD: ObjectAddr = ObjectAddr::new(0x6041, 0);
    /// 0x605A quick stop option code (I16).
    pub const QUICK_STOP_OPTION: ObjectAddr = ObjectAddr::new(0x605A, 0);
    /// 0x605E fault reaction option code (I16).
    pub const FAULT_REACTION_OPTION: ObjectAddr = ObjectAddr::new(0x605E, 0);
    /// 0x6060 modes of operation (I8).
    pub const MODES_OF_OPERATION: ObjectAddr = ObjectAddr::new(0x6060, 0);
    /// 0x6061 modes of operation display (I8, ro).
    pub const MODES_DISPLAY: ObjectAddr = ObjectAddr::new(0x6061, 0);
    /// 0x6062 position demand value (I32, increments).
    pub const POSITION_DEMAND: ObjectAddr = ObjectAddr::new(0x6062, 0);
    /// 0x6064 position actual value (I32, encoder increments).
    pub const POSITION_ACTUAL: ObjectAddr = ObjectAddr::new(0x6064, 0);
    /// 0x6065 following error window (U32, increments; 0xFFFFFFFF = off).
    pub const FOLLOWING_ERROR_WINDOW: ObjectAddr = ObjectAddr::new(0x6065, 0);
    /// 0x6066 following error time out (U16, ms).
    pub const FOLLOWING_ERROR_TIMEOUT: ObjectAddr = ObjectAddr::new(0x6066, 0);
    /// 0x606C velocity actual value (I32, increments/s).
    pub const VELOCITY_ACTUAL: ObjectAddr = ObjectAddr::new(0x606C, 0);
    /// 0x6071 target torque (I16, per mille of rated torque).
    pub const TARGET_TORQUE: ObjectAddr = ObjectAddr::new(0x6071, 0);
    /// 0x6072 max torque (U16, per mille).
    pub const MAX_TORQUE: ObjectAddr = ObjectAddr::new(0x6072, 0);
    /// 0x6076 motor rated torque (U32, mN m at the joint).
    pub const RATED_TORQUE: ObjectAddr = ObjectAddr::new(0x6076, 0);
    /// 0x6077 torque actual value (I16, per mille).
    pub const TORQUE_ACTUAL: ObjectAddr = ObjectAddr::new(0x6077, 0);
    /// 0x607A target position (I32, increments).
    pub const TARGET_POSITION: ObjectAddr = ObjectAddr::new(0x607A, 0);
    /// 0x607D:01 software position limit, minimum (I32).
    pub const SOFTWARE_LIMIT_MIN: ObjectAddr = ObjectAddr::new(0x607D, 1);
    /// 0x607D:02 software position limit, maximum (I32).
    pub const SOFTWARE_LIMIT_MAX: ObjectAddr = ObjectAddr::new(0x607D, 2);
    /// 0x607F max profile velocity (U32, increments/s).
    pub const MAX_PROFILE_VELOCITY: ObjectAddr = ObjectAddr::new(0x607F, 0);
    /// 0x6080 max motor speed (U32, increments/s at the joint).
    pub const MAX_MOTOR_SPEED: ObjectAddr = ObjectAddr::new(0x6080, 0);
    /// 0x607C home offset (I32, increments): the position at the home position after homing.
    pub const HOME_OFFSET: ObjectAddr = ObjectAddr::new(0x607C, 0);
    /// 0x6098 homing method (I8).
    pub const HOMING_METHOD: ObjectAddr = ObjectAddr::new(0x6098, 0);
    /// 0x6099:01 homing speed during the search for a switch (U32, increments/s).
    pub const HOMING_SPEED_SWITCH: ObjectAddr = ObjectAddr::new(0x6099, 1);
    /// 0x6099:02 homing speed during the search for zero (U32, increments/s).
    pub const HOMING_SPEED_ZERO: ObjectAddr = ObjectAddr::new(0x6099, 2);
    /// 0x609A homing acceleration (U32, increments/s²).
    pub const HOMING_ACCELERATION: ObjectAddr = ObjectAddr::new(0x609A, 0);
    /// 0x6085 quick stop deceleration (U32, increments/s²).
    pub const QUICK_STOP_DECELERATION: ObjectAddr = ObjectAddr::new(0x6085, 0);
    /// 0x60B2 torque offset (I16, per mille; feed-forward in CSP).
    pub const TORQUE_OFFSET: ObjectAddr = ObjectAddr::new(0x60B2, 0);
    /// 0x60C2:01 interpolation time period value (U8).
    pub const INTERPOLATION_PERIOD: ObjectAddr = ObjectAddr::new(0x60C2, 1);
    /// 0x60C2:02 interpolation time index (I8, power of ten of seconds; -3 = ms).
    pub const INTERPOLATION_INDEX: ObjectAddr = ObjectAddr::new(0x60C2, 2);
    /// 0x60F4 following error actual value (I32, increments).
    pub const FOLLOWING_ERROR_ACTUAL: ObjectAddr = ObjectAddr::new(0x60F4, 0);
    /// 0x60FF target velocity (I32, increments/s).
    pub const TARGET_VELOCITY: ObjectAddr = ObjectAddr::new(0x60FF, 0);
    /// 0x6502 supported drive modes (U32, bit m-1 for mode m).
    pub const SUPPORTED_MODES: ObjectAddr = ObjectAddr::new(0x6502, 0);
}

/// The 0x1000 device type of a CiA 402 servo drive (profile 0x0192, servo type bits).
pub const DEVICE_TYPE_SERVO: u32 = 0x0002_0192;

/// Modes of operation (0x6060 / 0x6061).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// 1: profile position.
    ProfilePosition,
    /// 2: velocity (frequency converter).
    Velocity,
    /// 3: profile velocity.
    ProfileVelocity,
    /// 4: profile torque.
    ProfileTorque,
    /// 6: homing.
    Homing,
    /// 7: interpolated position.
    InterpolatedPosition,
    /// 8: cyclic synchronous position (CSP).
    CyclicSyncPosition,
    /// 9: cyclic synchronous velocity (CSV).
    CyclicSyncVelocity,
    /// 10: cyclic synchronous torque (CST).
    CyclicSyncTorque,
}

impl Mode {
    /// Every mode.
    pub const ALL: [Mode; 9] = [
        Mode::ProfilePosition,
        Mode::Velocity,
        Mode::ProfileVelocity,
        Mode::ProfileTorque,
        Mode::Homing,
        Mode::InterpolatedPosition,
        Mode::CyclicSyncPosition,
        Mode::CyclicSyncVelocity,
        Mode::CyclicSyncTorque,
    ];

    /// The 0x6060 value.
    pub const fn code(self) -> i8 {
        match self {
            Mode::ProfilePosition => 1,
            Mode::Velocity => 2,
            Mode::ProfileVelocity => 3,
            Mode::ProfileTorque => 4,
            Mode::Homing => 6,
            Mode::InterpolatedPosition => 7,
            Mode::CyclicSyncPosition => 8,
            Mode::CyclicSyncVelocity => 9,
            Mode::CyclicSyncTorque => 10,
        }
    }

    /// The mode for a 0x6060 value; 0 (no mode), 5 (reserved), negatives (vendor) and
    /// values above 10 give `None`.
    pub const fn from_code(code: i8) -> Option<Mode> {
        Some(match code {
            1 => Mode::ProfilePosition,
            2 => Mode::Velocity,
            3 => Mode::ProfileVelocity,
            4 => Mode::ProfileTorque,
            6 => Mode::Homing,
            7 => Mode::InterpolatedPosition,
            8 => Mode::CyclicSyncPosition,
            9 => Mode::CyclicSyncVelocity,
            10 => Mode::CyclicSyncTorque,
            _ => return None,
        })
    }

    /// The bit of this mode in 0x6502.
    pub const fn supported_bit(self) -> u32 {
        1 << (self.code() as u32 - 1)
    }
}

/// A state of the power state machine (CiA 402 figure 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    /// Initialising; power stage may not be switched on.
    NotReadyToSwitchOn,
    /// Initialised; high voltage may be applied, drive function disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Power stage on, drive function disabled.
    SwitchedOn,
    /// Drive function enabled: the drive follows its setpoints.
    OperationEnabled,
    /// Quick stop ramp running (or done, with 0x605A 5..=8).
    QuickStopActive,
    /// A fault was detected; the fault reaction runs.
    FaultReactionActive,
    /// Fault; power stage off.
    Fault,
}

impl State {
    /// `(mask, value)` of the state in the statusword (canopen.md table).
    pub const fn pattern(self) -> (u16, u16) {
        match self {
            State::NotReadyToSwitchOn => (0x4F, 0x00),
            State::SwitchOnDisabled => (0x4F, 0x40),
            State::ReadyToSwitchOn => (0x6F, 0x21),
            State::SwitchedOn => (0x6F, 0x23),
            State::OperationEnabled => (0x6F, 0x27),
            State::QuickStopActive => (0x6F, 0x07),
            State::FaultReactionActive => (0x4F, 0x0F),
            State::Fault => (0x4F, 0x08),
        }
    }

    /// Every state, in the order of the statusword table.
    pub const ALL: [State; 8] = [
        State::NotReadyToSwitchOn,
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::FaultReactionActive,
        State::Fault,
    ];

    /// The state a statusword reports, `None` for a bit pattern no state has.
    pub fn from_statusword(sw: u16) -> Option<State> {
        State::ALL.into_iter().find(|s| {
            let (mask, value) = s.pattern();
            sw & mask == value
        })
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            State::NotReadyToSwitchOn => "not ready to switch on",
            State::SwitchOnDisabled => "switch on disabled",
            State::ReadyToSwitchOn => "ready to switch on",
            State::SwitchedOn => "switched on",
            State::OperationEnabled => "operation enabled",
            State::QuickStopActive => "quick stop active",
            State::FaultReactionActive => "fault reaction active",
            State::Fault => "fault",
        })
    }
}

/// Statusword bits (0x6041).
pub mod sw {
    /// Ready to switch on.
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    /// Switched on.
    pub const SWITCHED_ON: u16 = 1 << 1;
    /// Operation enabled.
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    /// Fault.
    pub const FAULT: u16 = 1 << 3;
    /// Voltage enabled (power stage on).
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Quick stop, active low: 0 while a quick stop runs.
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Switch on disabled.
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    /// Warning.
    pub const WARNING: u16 = 1 << 7;
    /// Manufacturer specific (EPOS: set in its bring-up trace).
    pub const MANUFACTURER_8: u16 = 1 << 8;
    /// Remote: the drive obeys the controlword.
    pub const REMOTE: u16 = 1 << 9;
    /// Target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// Mode specific: CSP/CSV/CST "drive follows the command value".
    pub const FOLLOWS_COMMAND: u16 = 1 << 12;
    /// Mode specific: following error (CSP).
    pub const FOLLOWING_ERROR: u16 = 1 << 13;
    /// Bit 12 in homing mode (6): homing attained.
    pub const HOMING_ATTAINED: u16 = 1 << 12;
    /// Bit 13 in homing mode (6): homing error.
    pub const HOMING_ERROR: u16 = 1 << 13;
    /// The bits the power state machine owns (0..=6); the rest are the application's.
    pub const STATE_BITS: u16 = 0x007F;
}

/// Controlword commands (0x6040), decoded per the CiA 402 command table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// `0 x 1 1 0`: transitions 2, 6, 8.
    Shutdown,
    /// `0 0 1 1 1`: switch on (3), or disable operation (5) from operation enabled.
    SwitchOn,
    /// `0 1 1 1 1`: enable operation (4, 16), or switch on + enable (3 + 4).
    EnableOperation,
    /// `0 x x 0 x`: transitions 7, 9, 10, 12.
    DisableVoltage,
    /// `0 x 0 1 x`: transitions 7, 10, 11.
    QuickStop,
    /// Rising edge of bit 7: transition 15.
    FaultReset,
}

/// Controlword values of the commands (the usual encodings).
pub mod cw {
    /// Shutdown.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on (also disable operation).
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation.
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage.
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop.
    pub const QUICK_STOP: u16 = 0x0002;
    /// Fault reset (rising edge of bit 7).
    pub const FAULT_RESET: u16 = 0x0080;
    /// Halt (bit 8).
    pub const HALT: u16 = 0x0100;
    /// Bit 4 in homing mode (6): homing operation start (a rising edge starts, 0 interrupts).
    pub const HOMING_START: u16 = 0x0010;
}

impl Command {
    /// Decodes `word` given the previous controlword `prev` (for the bit 7 edge). While bit
    /// 7 stays high no command is given.
    pub const fn decode(word: u16, prev: u16) -> Option<Command> {
        if word & 0x80 != 0 {
            return if prev & 0x80 == 0 {
                Some(Command::FaultReset)
            } else {
                None
            };
        }
        Some(if word & 0x02 == 0 {
            Command::DisableVoltage
        } else if word & 0x04 == 0 {
            Command::QuickStop
        } else if word & 0x01 == 0 {
            Command::Shutdown
        } else if word & 0x08 == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        })
    }

    /// The usual controlword for the command.
    pub const fn word(self) -> u16 {
        match self {
            Command::Shutdown => cw::SHUTDOWN,
            Command::SwitchOn => cw::SWITCH_ON,
            Command::EnableOperation => cw::ENABLE_OPERATION,
            Command::DisableVoltage => cw::DISABLE_VOLTAGE,
            Command::QuickStop => cw::QUICK_STOP,
            Command::FaultReset => cw::FAULT_RESET,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statusword_table_decodes_every_state() {
        let check =
            |sw: u16, s: State| assert_eq!(State::from_statusword(sw), Some(s), "{sw:#06x}");
        check(0x0000, State::NotReadyToSwitchOn);
        check(0x0040, State::SwitchOnDisabled);
        check(0x0021, State::ReadyToSwitchOn);
        check(0x0023, State::SwitchedOn);
        check(0x0027, State::OperationEnabled);
        check(0x0007, State::QuickStopActive);
        check(0x000F, State::FaultReactionActive);
        check(0x0008, State::Fault);
        // The EPOS bring-up trace, with manufacturer / remote / target-reached bits.
        check(0x0740, State::SwitchOnDisabled);
        check(0x0721, State::ReadyToSwitchOn);
        check(0x0723, State::SwitchedOn);
        check(0x0737, State::OperationEnabled);
        // Bits 4 and 7+ never change the state.
        check(0xFFB7 & !0x0048, State::OperationEnabled);
        assert_eq!(State::from_statusword(0x0001), None);
        // Every 16-bit word maps to at most one state.
        for w in 0..=u16::MAX {
            let n = State::ALL
                .iter()
                .filter(|s| w & s.pattern().0 == s.pattern().1)
                .count();
            assert!(n <= 1, "{w:#06x} matches {n} states");
        }
    }

    #[test]
    fn controlword_commands_per_the_table() {
        let d = |w| Command::decode(w, 0);
        assert_eq!(d(0x06), Some(Command::Shutdown));
        assert_eq!(d(0x0E), Some(Command::Shutdown));
        assert_eq!(d(0x07), Some(Command::SwitchOn));
        assert_eq!(d(0x0F), Some(Command::EnableOperation));
        assert_eq!(d(0x00), Some(Command::DisableVoltage));
        assert_eq!(d(0x0D), Some(Command::DisableVoltage));
        assert_eq!(d(0x02), Some(Command::QuickStop));
        assert_eq!(d(0x0B), Some(Command::QuickStop));
        assert_eq!(d(0x80), Some(Command::FaultReset));
        assert_eq!(Command::decode(0x80, 0x80), None, "no edge, no reset");
        assert_eq!(Command::decode(0x8F, 0x0F), Some(Command::FaultReset));
        // Halt and mode bits do not change the command.
        assert_eq!(d(0x010F), Some(Command::EnableOperation));
        for c in [
            Command::Shutdown,
            Command::SwitchOn,
            Command::EnableOperation,
            Command::DisableVoltage,
            Command::QuickStop,
            Command::FaultReset,
        ] {
            assert_eq!(Command::decode(c.word(), 0), Some(c));
        }
    }

    #[test]
    fn modes_have_their_codes() {
        assert_eq!(Mode::CyclicSyncPosition.code(), 8);
        assert_eq!(Mode::CyclicSyncVelocity.code(), 9);
        assert_eq!(Mode::CyclicSyncTorque.code(), 10);
        for m in Mode::ALL {
            assert_eq!(Mode::from_code(m.code()), Some(m));
        }
        assert_eq!(Mode::from_code(0), None);
        assert_eq!(Mode::from_code(5), None);
        assert_eq!(Mode::from_code(-1), None);
        assert_eq!(Mode::CyclicSyncTorque.supported_bit(), 0x200);
    }
}
