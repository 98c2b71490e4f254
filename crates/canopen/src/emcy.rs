//! EMCY (emergency, CiA 301 7.2.7): the 8-byte frame a device sends when an error appears or
//! goes, its error codes and error register bits.

use crate::decode::DecodeError;
use crate::frame::CanFrame;
use crate::id::{CobId, FunctionCode, NodeId};

/// Emergency error codes (CiA 301 table 21, CiA 402 additions) used on this bus.
pub mod code {
    /// Error reset or no error: the device sends it when an error has gone.
    pub const NO_ERROR: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Continuous over-current (device output side).
    pub const OVER_CURRENT: u16 = 0x2310;
    /// Over-voltage inside the device: the DC link, in CiA 402 (0x31xx would be the mains).
    pub const OVER_VOLTAGE: u16 = 0x3210;
    /// Under-voltage of the DC link (CiA 402).
    pub const UNDER_VOLTAGE: u16 = 0x3220;
    /// Excess temperature of the device (CiA 402; 0x41xx would be the ambient temperature).
    pub const OVER_TEMPERATURE: u16 = 0x4210;
    /// Device hardware.
    pub const HARDWARE: u16 = 0x5000;
    /// Device software.
    pub const SOFTWARE: u16 = 0x6000;
    /// CAN overrun (objects lost).
    pub const CAN_OVERRUN: u16 = 0x8110;
    /// CAN in error-passive mode.
    pub const CAN_ERROR_PASSIVE: u16 = 0x8120;
    /// Life guard or heartbeat error (a consumed heartbeat timed out).
    pub const HEARTBEAT: u16 = 0x8130;
    /// Recovered from bus-off.
    pub const BUS_OFF_RECOVERED: u16 = 0x8140;
    /// PDO not processed due to length error.
    pub const PDO_LENGTH: u16 = 0x8210;
    /// PDO length exceeded.
    pub const PDO_LENGTH_EXCEEDED: u16 = 0x8220;
    /// Following error (CiA 402).
    pub const FOLLOWING_ERROR: u16 = 0x8611;
    /// Software position limit reached (CiA 402 drive profile).
    pub const POSITION_LIMIT: u16 = 0xFF00;
}

/// What an error code means, for an operator reading a stop reason: the name of the codes in
/// [`code`], else the CiA 301 class its upper bits select (table 21), so that a vendor's
/// specific code still says where to look. The same codes fill 0x603F (CiA 402 error code).
pub fn meaning(error_code: u16) -> &'static str {
    match error_code {
        code::NO_ERROR => "no error",
        code::OVER_CURRENT => "continuous over-current",
        code::OVER_VOLTAGE => "DC link over-voltage",
        code::UNDER_VOLTAGE => "DC link under-voltage",
        code::OVER_TEMPERATURE => "excess temperature of the device",
        code::CAN_OVERRUN => "CAN overrun, messages lost",
        code::CAN_ERROR_PASSIVE => "CAN in error-passive mode",
        code::HEARTBEAT => "heartbeat or life guard error",
        code::BUS_OFF_RECOVERED => "recovered from bus-off",
        code::PDO_LENGTH => "PDO not processed due to length error",
        code::PDO_LENGTH_EXCEEDED => "PDO length exceeded",
        code::FOLLOWING_ERROR => "following error",
        _ => match error_code >> 8 {
            0x10 => "generic error",
            0x20..=0x2F => "current",
            0x30..=0x3F => "voltage",
            0x40..=0x4F => "temperature",
            0x50..=0x5F => "device hardware",
            0x60..=0x6F => "device software",
            0x70..=0x7F => "additional modules",
            0x80 => "monitoring",
            0x81 => "communication",
            0x82 => "protocol error",
            0x83..=0x8F => "monitoring",
            0x90..=0x9F => "external error",
            0xF0..=0xFE => "additional functions",
            0xFF => "device specific",
            _ => "reserved error code",
        },
    }
}

/// Error register bits (object 0x1001, byte 2 of EMCY).
pub mod register {
    /// Generic error (set whenever any error is present).
    pub const GENERIC: u8 = 0x01;
    /// Current.
    pub const CURRENT: u8 = 0x02;
    /// Voltage.
    pub const VOLTAGE: u8 = 0x04;
    /// Temperature.
    pub const TEMPERATURE: u8 = 0x08;
    /// Communication error (overrun, error state).
    pub const COMMUNICATION: u8 = 0x10;
    /// Device profile specific.
    pub const PROFILE: u8 = 0x20;
    /// Manufacturer specific.
    pub const MANUFACTURER: u8 = 0x80;
}

/// An emergency message: `08x#<code LE><register><5 vendor bytes>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Emergency {
    /// Error code (see [`code`]); 0 means the error is gone.
    pub error_code: u16,
    /// Error register 0x1001 at the time (see [`register`]).
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

impl Emergency {
    /// An emergency with no vendor bytes.
    pub const fn new(error_code: u16, error_register: u8) -> Emergency {
        Emergency {
            error_code,
            error_register,
            vendor: [0; 5],
        }
    }

    /// The 8 data bytes.
    pub fn encode(&self) -> [u8; 8] {
        let c = self.error_code.to_le_bytes();
        let v = self.vendor;
        [
            c[0],
            c[1],
            self.error_register,
            v[0],
            v[1],
            v[2],
            v[3],
            v[4],
        ]
    }

    /// The frame `node` sends.
    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        CanFrame::new8(CobId::emcy(node), self.encode())
    }

    /// Parses an EMCY frame (COB-ID 0x081..=0x0FF, 8 bytes): the sender and its message.
    pub fn decode(frame: &CanFrame) -> Result<(NodeId, Emergency), DecodeError> {
        let node = match (frame.id().function_code(), frame.id().node_id()) {
            (Some(FunctionCode::SyncEmcy), Some(n)) => n,
            _ => {
                return Err(DecodeError::WrongId {
                    frame: *frame,
                    what: "EMCY",
                });
            }
        };
        let b: [u8; 8] = frame.data().try_into().map_err(|_| DecodeError::Length {
            frame: *frame,
            expected: "8",
        })?;
        Ok((
            node,
            Emergency {
                error_code: u16::from_le_bytes([b[0], b[1]]),
                error_register: b[2],
                vendor: [b[3], b[4], b[5], b[6], b[7]],
            },
        ))
    }

    /// True for the "error reset / no error" message.
    pub const fn is_reset(&self) -> bool {
        self.error_code == code::NO_ERROR
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_codes_are_named_by_code_then_by_class() {
        for (c, want) in [
            (code::OVER_TEMPERATURE, "excess temperature of the device"),
            (code::FOLLOWING_ERROR, "following error"),
            (0x2311, "current"),
            (0x4110, "temperature"),
            (0x8150, "communication"),
            (0x8250, "protocol error"),
            (0xFF01, "device specific"),
            (0x0100, "reserved error code"),
            (0xA000, "reserved error code"),
        ] {
            assert_eq!(meaning(c), want, "{c:#06x}");
        }
    }

    #[test]
    fn emcy_frames_are_byte_exact() {
        let n = NodeId::new(6).unwrap();
        let e = Emergency {
            error_code: code::FOLLOWING_ERROR,
            error_register: register::GENERIC | register::PROFILE,
            vendor: [1, 2, 3, 4, 5],
        };
        assert_eq!(e.to_frame(n).to_string(), "086#1186210102030405");
        assert_eq!(Emergency::decode(&e.to_frame(n)), Ok((n, e)));
        let reset = Emergency::new(code::NO_ERROR, 0);
        assert!(reset.is_reset());
        assert_eq!(reset.to_frame(n).to_string(), "086#0000000000000000");
        let short = CanFrame::from_raw(0x86, &[0x11, 0x86]).unwrap();
        assert!(matches!(
            Emergency::decode(&short),
            Err(DecodeError::Length { .. })
        ));
        let sync = CanFrame::from_raw(0x80, &[0; 8]).unwrap();
        assert!(matches!(
            Emergency::decode(&sync),
            Err(DecodeError::WrongId { .. })
        ));
    }
}
