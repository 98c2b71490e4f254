//! Byte layout of SDO frames (CiA 301 7.2.4.3): client requests and server responses, each
//! with an encoder and a decoder that rejects, never panics on, malformed bytes.
//!
//! Command byte: bits 7..5 the command specifier; for initiate frames bits 3..2 `n` (bytes
//! unused in an expedited payload), bit 1 `e` (expedited), bit 0 `s` (size indicated); for
//! segments bit 4 the toggle, bits 3..1 `n` (bytes unused of 7) and bit 0 `c` (last segment).

use super::AbortCode;
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};

/// Payload of an initiate download request or initiate upload response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitPayload {
    /// Data in the frame itself. `len` is `None` when the size is not indicated (`e=1, s=0`):
    /// then all four bytes are sent and the server uses the object's own size.
    Expedited {
        /// Bytes 4..=7.
        data: [u8; 4],
        /// 1..=4 when indicated.
        len: Option<u8>,
    },
    /// Segments follow; `size` is the total when indicated.
    Segmented {
        /// Total number of bytes, if indicated.
        size: Option<u32>,
    },
}

impl InitPayload {
    /// Expedited payload of 1..=4 bytes (`None` for other lengths).
    pub fn expedited(bytes: &[u8]) -> Option<InitPayload> {
        if bytes.is_empty() || bytes.len() > 4 {
            return None;
        }
        let mut data = [0u8; 4];
        data[..bytes.len()].copy_from_slice(bytes);
        Some(InitPayload::Expedited {
            data,
            len: Some(bytes.len() as u8),
        })
    }

    fn encode(self, ccs: u8) -> (u8, [u8; 4]) {
        match self {
            InitPayload::Expedited {
                data,
                len: Some(n @ 1..=4),
            } => (ccs | ((4 - n) << 2) | 0b11, data),
            // Size not indicated (or an out-of-range length, which the constructors never
            // produce): send all four bytes.
            InitPayload::Expedited { data, len: _ } => (ccs | 0b10, data),
            InitPayload::Segmented { size: Some(s) } => (ccs | 0b01, s.to_le_bytes()),
            InitPayload::Segmented { size: None } => (ccs, [0; 4]),
        }
    }

    fn decode(cmd: u8, data: [u8; 4]) -> InitPayload {
        let n = (cmd >> 2) & 0b11;
        let expedited = cmd & 0b10 != 0;
        let sized = cmd & 0b01 != 0;
        match (expedited, sized) {
            (true, true) => InitPayload::Expedited {
                data,
                len: Some(4 - n),
            },
            (true, false) => InitPayload::Expedited { data, len: None },
            (false, true) => InitPayload::Segmented {
                size: Some(u32::from_le_bytes(data)),
            },
            (false, false) => InitPayload::Segmented { size: None },
        }
    }
}

/// Up to 7 bytes of one segment.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    bytes: [u8; 7],
    len: u8,
}

impl Segment {
    /// A segment of at most 7 bytes (`None` if longer).
    pub fn new(data: &[u8]) -> Option<Segment> {
        if data.len() > 7 {
            return None;
        }
        let mut bytes = [0u8; 7];
        bytes[..data.len()].copy_from_slice(data);
        Some(Segment {
            bytes,
            len: data.len() as u8,
        })
    }

    /// The first (at most) 7 bytes of `data`.
    pub fn truncated(data: &[u8]) -> Segment {
        let n = data.len().min(7);
        let mut bytes = [0u8; 7];
        bytes[..n].copy_from_slice(&data[..n]);
        Segment {
            bytes,
            len: n as u8,
        }
    }

    /// The payload bytes.
    pub fn data(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    fn encode(&self, cs: u8, toggle: bool, last: bool) -> [u8; 8] {
        let unused = 7 - self.len;
        let mut out = [0u8; 8];
        out[0] = cs | (u8::from(toggle) << 4) | (unused << 1) | u8::from(last);
        out[1..8].copy_from_slice(&self.bytes);
        out
    }

    fn decode(frame: &[u8; 8]) -> Segment {
        let unused = (frame[0] >> 1) & 0b111;
        let mut bytes = [0u8; 7];
        bytes.copy_from_slice(&frame[1..8]);
        // `unused` is at most 7, so len is 0..=7.
        let len = 7 - unused;
        bytes[usize::from(len)..].fill(0);
        Segment { bytes, len }
    }
}

impl std::fmt::Debug for Segment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Segment({:02X?})", self.data())
    }
}

/// A frame from an SDO client (COB-ID 0x600 + server node).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoRequest {
    /// Start writing `addr`.
    InitiateDownload {
        /// Object written.
        addr: ObjectAddr,
        /// Expedited data or the announced size.
        payload: InitPayload,
    },
    /// One segment of a segmented download.
    DownloadSegment {
        /// Toggle bit, 0 on the first segment.
        toggle: bool,
        /// No more segments follow.
        last: bool,
        /// Up to 7 data bytes (the frame's unused bytes are not part of it).
        data: Segment,
    },
    /// Start reading `addr`.
    InitiateUpload {
        /// Object read.
        addr: ObjectAddr,
    },
    /// Ask for the next upload segment.
    UploadSegment {
        /// Toggle bit, 0 on the first request.
        toggle: bool,
    },
    /// The client gives up the transfer.
    Abort {
        /// The object of the transfer being given up.
        addr: ObjectAddr,
        /// The client's reason (e.g. 0x05040000 on a timeout).
        code: AbortCode,
    },
}

/// A frame from an SDO server (COB-ID 0x580 + server node).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoResponse {
    /// Download accepted (expedited: done; segmented: send segments).
    InitiateDownloadAck {
        /// Object written.
        addr: ObjectAddr,
    },
    /// Segment accepted.
    DownloadSegmentAck {
        /// Toggle bit of the acknowledged segment.
        toggle: bool,
    },
    /// Upload answer: the data (expedited) or the size (segmented).
    InitiateUpload {
        /// Object read.
        addr: ObjectAddr,
        /// Data or size.
        payload: InitPayload,
    },
    /// One upload segment.
    UploadSegment {
        /// Toggle bit, equal to the request's.
        toggle: bool,
        /// No more segments follow.
        last: bool,
        /// Up to 7 data bytes (the frame's unused bytes are not part of it).
        data: Segment,
    },
    /// The server refuses or gives up.
    Abort {
        /// The object of the refused or interrupted transfer.
        addr: ObjectAddr,
        /// The server's reason (no object, read only, wrong length, ...).
        code: AbortCode,
    },
}

/// Bytes that are not an SDO frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SdoFrameError {
    /// SDO frames always carry 8 bytes.
    #[error("SDO frame has {len} bytes, expected 8")]
    Length {
        /// Data bytes in the frame received.
        len: usize,
    },
    /// A command specifier this implementation does not speak (block transfers, 7).
    #[error("SDO command byte 0x{command:02X} has unsupported specifier {specifier}")]
    UnknownCommand {
        /// Byte 0 of the frame as received.
        command: u8,
        /// Its bits 7..5: the client or server command specifier (5 and 6 are the block
        /// transfers, 7 is undefined).
        specifier: u8,
    },
}

fn addr_of(b: &[u8; 8]) -> ObjectAddr {
    ObjectAddr::from_sdo_bytes([b[1], b[2], b[3]])
}

fn with_addr(cmd: u8, addr: ObjectAddr, data: [u8; 4]) -> [u8; 8] {
    let a = addr.to_sdo_bytes();
    [cmd, a[0], a[1], a[2], data[0], data[1], data[2], data[3]]
}

fn eight(data: &[u8]) -> Result<&[u8; 8], SdoFrameError> {
    data.try_into()
        .map_err(|_| SdoFrameError::Length { len: data.len() })
}

fn abort_bytes(addr: ObjectAddr, code: AbortCode) -> [u8; 8] {
    with_addr(0x80, addr, code.code().to_le_bytes())
}

fn abort_of(b: &[u8; 8]) -> (ObjectAddr, AbortCode) {
    (
        addr_of(b),
        AbortCode::from_code(u32::from_le_bytes([b[4], b[5], b[6], b[7]])),
    )
}

fn data4(b: &[u8; 8]) -> [u8; 4] {
    [b[4], b[5], b[6], b[7]]
}

impl SdoRequest {
    /// The 8 data bytes of this request.
    pub fn encode(&self) -> [u8; 8] {
        match *self {
            SdoRequest::InitiateDownload { addr, payload } => {
                let (cmd, data) = payload.encode(0x20);
                with_addr(cmd, addr, data)
            }
            SdoRequest::DownloadSegment { toggle, last, data } => data.encode(0x00, toggle, last),
            SdoRequest::InitiateUpload { addr } => with_addr(0x40, addr, [0; 4]),
            SdoRequest::UploadSegment { toggle } => {
                [0x60 | (u8::from(toggle) << 4), 0, 0, 0, 0, 0, 0, 0]
            }
            SdoRequest::Abort { addr, code } => abort_bytes(addr, code),
        }
    }

    /// Parses the data bytes of a frame sent to an SDO server.
    pub fn decode(data: &[u8]) -> Result<SdoRequest, SdoFrameError> {
        let b = eight(data)?;
        let cmd = b[0];
        Ok(match cmd >> 5 {
            0 => SdoRequest::DownloadSegment {
                toggle: cmd & 0x10 != 0,
                last: cmd & 0x01 != 0,
                data: Segment::decode(b),
            },
            1 => SdoRequest::InitiateDownload {
                addr: addr_of(b),
                payload: InitPayload::decode(cmd, data4(b)),
            },
            2 => SdoRequest::InitiateUpload { addr: addr_of(b) },
            3 => SdoRequest::UploadSegment {
                toggle: cmd & 0x10 != 0,
            },
            4 => {
                let (addr, code) = abort_of(b);
                SdoRequest::Abort { addr, code }
            }
            specifier => {
                return Err(SdoFrameError::UnknownCommand {
                    command: cmd,
                    specifier,
                });
            }
        })
    }

    /// This request as a frame to the server `node`.
    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        CanFrame::new8(CobId::sdo_rx(node), self.encode())
    }
}

impl SdoResponse {
    /// The 8 data bytes of this response.
    pub fn encode(&self) -> [u8; 8] {
        match *self {
            SdoResponse::InitiateDownloadAck { addr } => with_addr(0x60, addr, [0; 4]),
            SdoResponse::DownloadSegmentAck { toggle } => {
                [0x20 | (u8::from(toggle) << 4), 0, 0, 0, 0, 0, 0, 0]
            }
            SdoResponse::InitiateUpload { addr, payload } => {
                let (cmd, data) = payload.encode(0x40);
                with_addr(cmd, addr, data)
            }
            SdoResponse::UploadSegment { toggle, last, data } => data.encode(0x00, toggle, last),
            SdoResponse::Abort { addr, code } => abort_bytes(addr, code),
        }
    }

    /// Parses the data bytes of a frame sent by an SDO server.
    pub fn decode(data: &[u8]) -> Result<SdoResponse, SdoFrameError> {
        let b = eight(data)?;
        let cmd = b[0];
        Ok(match cmd >> 5 {
            0 => SdoResponse::UploadSegment {
                toggle: cmd & 0x10 != 0,
                last: cmd & 0x01 != 0,
                data: Segment::decode(b),
            },
            1 => SdoResponse::DownloadSegmentAck {
                toggle: cmd & 0x10 != 0,
            },
            2 => SdoResponse::InitiateUpload {
                addr: addr_of(b),
                payload: InitPayload::decode(cmd, data4(b)),
            },
            3 => SdoResponse::InitiateDownloadAck { addr: addr_of(b) },
            4 => {
                let (addr, code) = abort_of(b);
                SdoResponse::Abort { addr, code }
            }
            specifier => {
                return Err(SdoFrameError::UnknownCommand {
                    command: cmd,
                    specifier,
                });
            }
        })
    }

    /// This response as a frame from the server `node`.
    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        CanFrame::new8(CobId::sdo_tx(node), self.encode())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: ObjectAddr = ObjectAddr::new(0x6040, 0x00);

    fn req(r: SdoRequest, bytes: [u8; 8]) {
        assert_eq!(r.encode(), bytes, "{r:?}");
        assert_eq!(SdoRequest::decode(&bytes), Ok(r));
    }
    fn resp(r: SdoResponse, bytes: [u8; 8]) {
        assert_eq!(r.encode(), bytes, "{r:?}");
        assert_eq!(SdoResponse::decode(&bytes), Ok(r));
    }

    #[test]
    fn expedited_download_commands_from_canopen_md() {
        let dl = |b: &[u8]| SdoRequest::InitiateDownload {
            addr: A,
            payload: InitPayload::expedited(b).unwrap(),
        };
        req(dl(&[0x0F]), [0x2F, 0x40, 0x60, 0x00, 0x0F, 0, 0, 0]);
        req(dl(&[0x0F, 0x00]), [0x2B, 0x40, 0x60, 0x00, 0x0F, 0, 0, 0]);
        req(dl(&[1, 2, 3]), [0x27, 0x40, 0x60, 0x00, 1, 2, 3, 0]);
        req(
            dl(&[0x10, 0x00, 0x7A, 0x60]),
            [0x23, 0x40, 0x60, 0x00, 0x10, 0x00, 0x7A, 0x60],
        );
        resp(
            SdoResponse::InitiateDownloadAck { addr: A },
            [0x60, 0x40, 0x60, 0x00, 0, 0, 0, 0],
        );
    }

    #[test]
    fn expedited_upload_commands_from_canopen_md() {
        let sw = ObjectAddr::new(0x6041, 0);
        req(
            SdoRequest::InitiateUpload { addr: sw },
            [0x40, 0x41, 0x60, 0x00, 0, 0, 0, 0],
        );
        let up = |b: &[u8]| SdoResponse::InitiateUpload {
            addr: sw,
            payload: InitPayload::expedited(b).unwrap(),
        };
        resp(up(&[0x08]), [0x4F, 0x41, 0x60, 0x00, 0x08, 0, 0, 0]);
        resp(
            up(&[0x37, 0x02]),
            [0x4B, 0x41, 0x60, 0x00, 0x37, 0x02, 0, 0],
        );
        resp(up(&[1, 2, 3]), [0x47, 0x41, 0x60, 0x00, 1, 2, 3, 0]);
        resp(up(&[1, 2, 3, 4]), [0x43, 0x41, 0x60, 0x00, 1, 2, 3, 4]);
    }

    #[test]
    fn abort_frames_carry_the_code_little_endian() {
        let a = ObjectAddr::new(0x1018, 0x05);
        let bytes = [0x80, 0x18, 0x10, 0x05, 0x11, 0x00, 0x09, 0x06];
        let code = AbortCode::NoSubIndex;
        req(SdoRequest::Abort { addr: a, code }, bytes);
        resp(SdoResponse::Abort { addr: a, code }, bytes);
        resp(
            SdoResponse::Abort {
                addr: A,
                code: AbortCode::Timeout,
            },
            [0x80, 0x40, 0x60, 0x00, 0x00, 0x00, 0x04, 0x05],
        );
        // Every code from canopen.md, byte for byte.
        for (code, le) in [
            (AbortCode::Timeout, [0x00, 0x00, 0x04, 0x05]),
            (AbortCode::UnknownCommand, [0x01, 0x00, 0x04, 0x05]),
            (AbortCode::ReadOnly, [0x02, 0x00, 0x01, 0x06]),
            (AbortCode::NoObject, [0x00, 0x00, 0x02, 0x06]),
            (AbortCode::NotMappable, [0x41, 0x00, 0x04, 0x06]),
            (AbortCode::LengthMismatch, [0x10, 0x00, 0x07, 0x06]),
            (AbortCode::NoSubIndex, [0x11, 0x00, 0x09, 0x06]),
            (AbortCode::ValueTooHigh, [0x31, 0x00, 0x09, 0x06]),
            (AbortCode::ValueTooLow, [0x32, 0x00, 0x09, 0x06]),
            (AbortCode::DeviceState, [0x22, 0x00, 0x00, 0x08]),
        ] {
            let b = SdoResponse::Abort { addr: A, code }.encode();
            assert_eq!(b[..4], [0x80, 0x40, 0x60, 0x00]);
            assert_eq!(b[4..], le, "{code}");
        }
    }

    #[test]
    fn segmented_frames() {
        let name = ObjectAddr::new(0x1008, 0);
        // Initiate upload response, size indicated (30 bytes).
        resp(
            SdoResponse::InitiateUpload {
                addr: name,
                payload: InitPayload::Segmented { size: Some(30) },
            },
            [0x41, 0x08, 0x10, 0x00, 30, 0, 0, 0],
        );
        req(
            SdoRequest::UploadSegment { toggle: false },
            [0x60, 0, 0, 0, 0, 0, 0, 0],
        );
        req(
            SdoRequest::UploadSegment { toggle: true },
            [0x70, 0, 0, 0, 0, 0, 0, 0],
        );
        // Full segment, toggle 0, not last.
        resp(
            SdoResponse::UploadSegment {
                toggle: false,
                last: false,
                data: Segment::new(b"Marcha ").unwrap(),
            },
            [0x00, b'M', b'a', b'r', b'c', b'h', b'a', b' '],
        );
        // Last segment with 2 bytes, toggle 1: n = 5 -> 0x1B.
        resp(
            SdoResponse::UploadSegment {
                toggle: true,
                last: true,
                data: Segment::new(b"j1").unwrap(),
            },
            [0x1B, b'j', b'1', 0, 0, 0, 0, 0],
        );
        // Segmented download: initiate with size, segments, acks.
        req(
            SdoRequest::InitiateDownload {
                addr: name,
                payload: InitPayload::Segmented { size: Some(9) },
            },
            [0x21, 0x08, 0x10, 0x00, 9, 0, 0, 0],
        );
        req(
            SdoRequest::DownloadSegment {
                toggle: false,
                last: false,
                data: Segment::new(b"1234567").unwrap(),
            },
            [0x00, b'1', b'2', b'3', b'4', b'5', b'6', b'7'],
        );
        // Last, 2 bytes, toggle 1: 0x10 | 5 << 1 | 1 = 0x1B.
        req(
            SdoRequest::DownloadSegment {
                toggle: true,
                last: true,
                data: Segment::new(b"89").unwrap(),
            },
            [0x1B, b'8', b'9', 0, 0, 0, 0, 0],
        );
        resp(
            SdoResponse::DownloadSegmentAck { toggle: false },
            [0x20, 0, 0, 0, 0, 0, 0, 0],
        );
        resp(
            SdoResponse::DownloadSegmentAck { toggle: true },
            [0x30, 0, 0, 0, 0, 0, 0, 0],
        );
    }

    #[test]
    fn malformed_frames_are_errors() {
        assert_eq!(
            SdoRequest::decode(&[0x40, 0x41, 0x60]),
            Err(SdoFrameError::Length { len: 3 })
        );
        assert_eq!(
            SdoResponse::decode(&[0; 9]),
            Err(SdoFrameError::Length { len: 9 })
        );
        // Block download (ccs 6), block upload (ccs 5), ccs 7.
        for cmd in [0xC0u8, 0xA0, 0xE0] {
            assert_eq!(
                SdoRequest::decode(&[cmd, 0, 0, 0, 0, 0, 0, 0]),
                Err(SdoFrameError::UnknownCommand {
                    command: cmd,
                    specifier: cmd >> 5
                })
            );
        }
        // Expedited without size indicated: all four bytes, size unknown.
        assert_eq!(
            SdoRequest::decode(&[0x22, 0x40, 0x60, 0, 6, 0, 0, 0]),
            Ok(SdoRequest::InitiateDownload {
                addr: A,
                payload: InitPayload::Expedited {
                    data: [6, 0, 0, 0],
                    len: None
                }
            })
        );
    }
}
