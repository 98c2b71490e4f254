//! The decode error every frame decoder of this crate returns. It has a module of its own so
//! the decoders (NMT, SYNC, EMCY) and the classifier in [`crate::message`], which calls them,
//! all depend on it one way.

use crate::frame::CanFrame;
use crate::sdo::SdoFrameError;

/// A frame could not be decoded as what its identifier says. Names the frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Wrong number of data bytes.
    #[error("frame {frame}: expected {expected} data bytes, got {}", frame.len())]
    Length {
        /// The offending frame as received (its display shows identifier and data).
        frame: CanFrame,
        /// Allowed lengths, e.g. `"8"` or `"0 or 1"`.
        expected: &'static str,
    },
    /// A field holds a value the protocol does not define.
    #[error("frame {frame}: {what} 0x{value:02X} is not valid")]
    Value {
        /// The offending frame as received.
        frame: CanFrame,
        /// The field in CiA 301's words: `NMT command specifier`, `NMT node id`, `NMT
        /// state`, `SYNC counter`.
        what: &'static str,
        /// The undefined value found in that field.
        value: u32,
    },
    /// The identifier does not belong to this kind of frame.
    #[error("frame {frame} is not a {what} frame")]
    WrongId {
        /// The frame as received.
        frame: CanFrame,
        /// The kind the decoder was asked for: `NMT command`, `heartbeat`, `EMCY`, ...
        what: &'static str,
    },
    /// The SDO layer rejected the bytes.
    #[error("frame {frame}: {source}")]
    Sdo {
        /// The SDO frame as received.
        frame: CanFrame,
        /// What is wrong with its 8 bytes (command specifier, length, toggle).
        #[source]
        source: SdoFrameError,
    },
}
