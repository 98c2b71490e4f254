//! The CAN frame this crate speaks: a classic data frame with an 11-bit identifier and 0..=8
//! data bytes. Remote, extended and error frames never reach protocol code; the transports
//! turn error frames into [`crate::bus::BusState`] instead.

use std::fmt;

use crate::id::CobId;

/// Maximum payload of a classic CAN frame.
pub const MAX_DATA: usize = 8;

/// A classic CAN data frame with a standard identifier. Always valid by construction: the
/// constructors reject identifiers above 0x7FF and more than 8 data bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CobId,
    len: u8,
    data: [u8; MAX_DATA],
}

/// A frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit in 11 bits.
    #[error("CAN identifier 0x{raw:X} does not fit in 11 bits")]
    IdOutOfRange {
        /// The identifier as given, above 0x7FF (29-bit identifiers are not CANopen's).
        raw: u32,
    },
    /// More than 8 data bytes.
    #[error("frame {id} has {len} data bytes, at most 8 fit")]
    TooLong {
        /// Identifier of the frame being built.
        id: CobId,
        /// Data bytes offered, more than 8.
        len: usize,
    },
}

impl CanFrame {
    /// A frame with identifier `id` and payload `data` (at most 8 bytes).
    pub fn new(id: CobId, data: &[u8]) -> Result<CanFrame, FrameError> {
        if data.len() > MAX_DATA {
            return Err(FrameError::TooLong {
                id,
                len: data.len(),
            });
        }
        let mut buf = [0u8; MAX_DATA];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            // Checked above: at most 8.
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A frame from a raw identifier, as it comes off a wire or a fuzzer.
    pub fn from_raw(raw_id: u32, data: &[u8]) -> Result<CanFrame, FrameError> {
        let id = u16::try_from(raw_id)
            .ok()
            .and_then(CobId::new)
            .ok_or(FrameError::IdOutOfRange { raw: raw_id })?;
        CanFrame::new(id, data)
    }

    /// A full 8-byte frame; infallible because the identifier is already valid.
    pub const fn new8(id: CobId, data: [u8; MAX_DATA]) -> CanFrame {
        CanFrame { id, len: 8, data }
    }

    /// A frame with a payload of fixed size `N` (checked at compile time to be at most 8).
    pub const fn with_data<const N: usize>(id: CobId, data: [u8; N]) -> CanFrame {
        const { assert!(N <= MAX_DATA, "a classic CAN frame carries at most 8 bytes") };
        let mut buf = [0u8; MAX_DATA];
        let mut i = 0;
        while i < N {
            buf[i] = data[i];
            i += 1;
        }
        CanFrame {
            id,
            len: N as u8,
            data: buf,
        }
    }

    /// The identifier.
    pub const fn id(&self) -> CobId {
        self.id
    }

    /// The payload (0..=8 bytes).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// Number of data bytes (the DLC).
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// True for a frame without payload (e.g. SYNC without counter).
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// candump style: `185#2137000000000000`, so a failing test shows the bytes.
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id.raw())?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_validate() {
        assert_eq!(
            CanFrame::from_raw(0x800, &[]),
            Err(FrameError::IdOutOfRange { raw: 0x800 })
        );
        let id = CobId::new(0x123).unwrap();
        assert_eq!(
            CanFrame::new(id, &[0; 9]),
            Err(FrameError::TooLong { id, len: 9 })
        );
        let f = CanFrame::from_raw(0x7FF, &[1, 2, 3]).unwrap();
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.len(), 3);
        assert_eq!(f.to_string(), "7FF#010203");
        assert!(CanFrame::new(id, &[]).unwrap().is_empty());
    }
}
