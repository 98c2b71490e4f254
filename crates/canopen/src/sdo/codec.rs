//! Byte layout of SDO frames (CiA 301 7.2.4.3): client requests and server responses, each
//! with an encoder and a decoder that rejects, never panics on, malformed bytes.
//!
//! Command byte: bits 7..5 the command specifier; for initiate frames bits 3..2 `n` (bytes
//! unused in an expedited payload), bit 1 `e` (expedited), bit 0 `s` (size indicated); for
//! segments bit 4 the toggle, bits 3..1 `n` (bytes unused of 7) and bit 0 `c` (last segment).
//!
//! Block transfers (CiA 301 7.2.4.3.9-7.2.4.3.16): the client's ccs 6 (download) and 5
//! (upload), the server's scs 5 (download) and 6 (upload), bit 2 `cc`/`sc` (CRC supported),
//! the subcommand in bit 0 (ccs 6, scs 6) or bits 1..0 (ccs 5, scs 5), and in the end frames
//! bits 4..2 `n` (bytes unused in the last segment). The segments of a sub-block carry no
//! command specifier (byte 0 is `c` and the sequence number): they are [`BlockSegment`]s,
//! decoded only where a block is due, never by [`SdoRequest::decode`] or
//! [`SdoResponse::decode`].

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
    /// Start a block download to `addr` (ccs 6, cs 0).
    BlockDownloadInit {
        /// Object written.
        addr: ObjectAddr,
        /// Total number of bytes, if indicated.
        size: Option<u32>,
        /// The client computes the CRC (`cc`).
        crc: bool,
    },
    /// End a block download (ccs 6, cs 1): how many bytes of the last segment are padding,
    /// and the CRC of all the data.
    BlockDownloadEnd {
        /// Bytes of the last segment that carry no data (0..=7).
        unused: u8,
        /// CRC-16 of the data ([`crc16`]); 0 when either side has no CRC.
        crc: u16,
    },
    /// Start a block upload of `addr` (ccs 5, cs 0).
    BlockUploadInit {
        /// Object read.
        addr: ObjectAddr,
        /// Segments per sub-block the client takes (1..=127).
        blksize: u8,
        /// Protocol switch threshold: 0, or the size up to which the server may answer with
        /// a plain upload instead.
        pst: u8,
        /// The client checks the CRC (`cc`).
        crc: bool,
    },
    /// The client is ready for the first sub-block (ccs 5, cs 3).
    BlockUploadStart,
    /// A sub-block received (ccs 5, cs 2): up to `ackseq` in order, and the next block size.
    BlockUploadAck {
        /// The last sequence number received in order (0: none).
        ackseq: u8,
        /// Segments in the next sub-block (1..=127).
        blksize: u8,
    },
    /// The client confirms the server's end frame (ccs 5, cs 1).
    BlockUploadEnd,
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
    /// Block download accepted (scs 5, ss 0): send sub-blocks of `blksize` segments.
    BlockDownloadInit {
        /// Object written.
        addr: ObjectAddr,
        /// Segments per sub-block the server takes (1..=127).
        blksize: u8,
        /// The server checks the CRC (`sc`).
        crc: bool,
    },
    /// A sub-block received (scs 5, ss 2): up to `ackseq` in order, and the next block size.
    BlockDownloadAck {
        /// The last sequence number received in order (0: none).
        ackseq: u8,
        /// Segments in the next sub-block (1..=127).
        blksize: u8,
    },
    /// Block download done (scs 5, ss 1): the data was written.
    BlockDownloadEnd,
    /// Block upload answer (scs 6, ss 0): the size; the client then sends
    /// [`SdoRequest::BlockUploadStart`].
    BlockUploadInit {
        /// Object read.
        addr: ObjectAddr,
        /// Total number of bytes, if indicated.
        size: Option<u32>,
        /// The server computes the CRC (`sc`).
        crc: bool,
    },
    /// End of a block upload (scs 6, ss 1): padding of the last segment and the CRC.
    BlockUploadEnd {
        /// Bytes of the last segment that carry no data (0..=7).
        unused: u8,
        /// CRC-16 of the data ([`crc16`]); 0 when either side has no CRC.
        crc: u16,
    },
}

/// The largest number of segments in one sub-block (CiA 301: 1..=127).
pub const MAX_BLKSIZE: u8 = 127;

/// One segment of a sub-block (both directions): byte 0 is `c` (bit 7, no more segments
/// follow in the whole transfer) and the sequence number 1..=127, then 7 data bytes, all of
/// them sent (how many of the last one count is said by the end frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockSegment {
    /// 1..=127, counted from 1 in each sub-block.
    pub seqno: u8,
    /// The last segment of the transfer.
    pub last: bool,
    /// The 7 data bytes.
    pub data: [u8; 7],
}

impl BlockSegment {
    /// The segment carrying `chunk` (at most 7 bytes; the rest is zero padding).
    pub fn new(seqno: u8, last: bool, chunk: &[u8]) -> BlockSegment {
        let mut data = [0u8; 7];
        let n = chunk.len().min(7);
        data[..n].copy_from_slice(&chunk[..n]);
        BlockSegment { seqno, last, data }
    }

    /// The 8 data bytes of this segment.
    pub fn encode(&self) -> [u8; 8] {
        let mut out = [0u8; 8];
        out[0] = (u8::from(self.last) << 7) | (self.seqno & 0x7F);
        out[1..].copy_from_slice(&self.data);
        out
    }

    /// Reads a segment; the sequence number is not checked here (0 is not a segment but may
    /// be an abort: see [`is_abort`]).
    pub fn decode(data: &[u8]) -> Result<BlockSegment, SdoFrameError> {
        let b = eight(data)?;
        let mut d = [0u8; 7];
        d.copy_from_slice(&b[1..]);
        Ok(BlockSegment {
            seqno: b[0] & 0x7F,
            last: b[0] & 0x80 != 0,
            data: d,
        })
    }
}

/// Whether a frame in the middle of a sub-block is an abort rather than a segment: command
/// byte 0x80 would be segment 0 with `c`, and there is no segment 0.
pub fn is_abort(data: &[u8]) -> bool {
    data.len() == 8 && data.first() == Some(&0x80)
}

/// The CRC of block transfers (CiA 301 7.2.4.3.16): CRC-16-CCITT, polynomial
/// x^16 + x^12 + x^5 + 1 (0x1021), initial value 0, no reflection, over the data bytes only.
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in data {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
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
    /// A command specifier (or block subcommand) CiA 301 does not define.
    #[error("SDO command byte 0x{command:02X} has unsupported specifier {specifier}")]
    UnknownCommand {
        /// Byte 0 of the frame as received.
        command: u8,
        /// Its bits 7..5: the client or server command specifier (7 is undefined; 5 and 6
        /// with a subcommand that does not exist).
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

fn end_bytes(cmd: u8, unused: u8, crc: u16) -> [u8; 8] {
    let c = crc.to_le_bytes();
    [cmd | ((unused & 0b111) << 2), c[0], c[1], 0, 0, 0, 0, 0]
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
            SdoRequest::BlockDownloadInit { addr, size, crc } => {
                let cmd = 0xC0 | (u8::from(crc) << 2) | (u8::from(size.is_some()) << 1);
                with_addr(cmd, addr, size.unwrap_or(0).to_le_bytes())
            }
            SdoRequest::BlockDownloadEnd { unused, crc } => end_bytes(0xC1, unused, crc),
            SdoRequest::BlockUploadInit {
                addr,
                blksize,
                pst,
                crc,
            } => with_addr(0xA0 | (u8::from(crc) << 2), addr, [blksize, pst, 0, 0]),
            SdoRequest::BlockUploadStart => [0xA3, 0, 0, 0, 0, 0, 0, 0],
            SdoRequest::BlockUploadAck { ackseq, blksize } => {
                [0xA2, ackseq, blksize, 0, 0, 0, 0, 0]
            }
            SdoRequest::BlockUploadEnd => [0xA1, 0, 0, 0, 0, 0, 0, 0],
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
            5 => match cmd & 0b11 {
                0 => SdoRequest::BlockUploadInit {
                    addr: addr_of(b),
                    blksize: b[4],
                    pst: b[5],
                    crc: cmd & 0b100 != 0,
                },
                1 => SdoRequest::BlockUploadEnd,
                2 => SdoRequest::BlockUploadAck {
                    ackseq: b[1],
                    blksize: b[2],
                },
                _ => SdoRequest::BlockUploadStart,
            },
            6 if cmd & 1 == 0 => SdoRequest::BlockDownloadInit {
                addr: addr_of(b),
                size: (cmd & 0b10 != 0).then(|| u32::from_le_bytes(data4(b))),
                crc: cmd & 0b100 != 0,
            },
            6 => SdoRequest::BlockDownloadEnd {
                unused: (cmd >> 2) & 0b111,
                crc: u16::from_le_bytes([b[1], b[2]]),
            },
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
            SdoResponse::BlockDownloadInit { addr, blksize, crc } => {
                with_addr(0xA0 | (u8::from(crc) << 2), addr, [blksize, 0, 0, 0])
            }
            SdoResponse::BlockDownloadAck { ackseq, blksize } => {
                [0xA2, ackseq, blksize, 0, 0, 0, 0, 0]
            }
            SdoResponse::BlockDownloadEnd => [0xA1, 0, 0, 0, 0, 0, 0, 0],
            SdoResponse::BlockUploadInit { addr, size, crc } => {
                let cmd = 0xC0 | (u8::from(crc) << 2) | (u8::from(size.is_some()) << 1);
                with_addr(cmd, addr, size.unwrap_or(0).to_le_bytes())
            }
            SdoResponse::BlockUploadEnd { unused, crc } => end_bytes(0xC1, unused, crc),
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
            5 => match cmd & 0b11 {
                0 => SdoResponse::BlockDownloadInit {
                    addr: addr_of(b),
                    blksize: b[4],
                    crc: cmd & 0b100 != 0,
                },
                1 => SdoResponse::BlockDownloadEnd,
                2 => SdoResponse::BlockDownloadAck {
                    ackseq: b[1],
                    blksize: b[2],
                },
                _ => {
                    return Err(SdoFrameError::UnknownCommand {
                        command: cmd,
                        specifier: 5,
                    });
                }
            },
            6 if cmd & 1 == 0 => SdoResponse::BlockUploadInit {
                addr: addr_of(b),
                size: (cmd & 0b10 != 0).then(|| u32::from_le_bytes(data4(b))),
                crc: cmd & 0b100 != 0,
            },
            6 => SdoResponse::BlockUploadEnd {
                unused: (cmd >> 2) & 0b111,
                crc: u16::from_le_bytes([b[1], b[2]]),
            },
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
    fn block_frames_as_cia_301_lays_them_out() {
        let name = ObjectAddr::new(0x1008, 0);
        // Block download: initiate with CRC and size 30, the server's answer (blksize 127,
        // CRC), an ack of 127 segments, the end with 5 unused bytes and the CRC, done.
        req(
            SdoRequest::BlockDownloadInit {
                addr: name,
                size: Some(30),
                crc: true,
            },
            [0xC6, 0x08, 0x10, 0x00, 30, 0, 0, 0],
        );
        req(
            SdoRequest::BlockDownloadInit {
                addr: name,
                size: None,
                crc: false,
            },
            [0xC0, 0x08, 0x10, 0x00, 0, 0, 0, 0],
        );
        resp(
            SdoResponse::BlockDownloadInit {
                addr: name,
                blksize: 127,
                crc: true,
            },
            [0xA4, 0x08, 0x10, 0x00, 127, 0, 0, 0],
        );
        resp(
            SdoResponse::BlockDownloadAck {
                ackseq: 127,
                blksize: 64,
            },
            [0xA2, 127, 64, 0, 0, 0, 0, 0],
        );
        req(
            SdoRequest::BlockDownloadEnd {
                unused: 5,
                crc: 0x31C3,
            },
            [0xD5, 0xC3, 0x31, 0, 0, 0, 0, 0],
        );
        resp(SdoResponse::BlockDownloadEnd, [0xA1, 0, 0, 0, 0, 0, 0, 0]);
        // Block upload: initiate (blksize 127, no protocol switch), the size, start, ack,
        // the server's end, the client's end.
        req(
            SdoRequest::BlockUploadInit {
                addr: name,
                blksize: 127,
                pst: 0,
                crc: true,
            },
            [0xA4, 0x08, 0x10, 0x00, 127, 0, 0, 0],
        );
        resp(
            SdoResponse::BlockUploadInit {
                addr: name,
                size: Some(30),
                crc: true,
            },
            [0xC6, 0x08, 0x10, 0x00, 30, 0, 0, 0],
        );
        req(SdoRequest::BlockUploadStart, [0xA3, 0, 0, 0, 0, 0, 0, 0]);
        req(
            SdoRequest::BlockUploadAck {
                ackseq: 5,
                blksize: 127,
            },
            [0xA2, 5, 127, 0, 0, 0, 0, 0],
        );
        resp(
            SdoResponse::BlockUploadEnd {
                unused: 5,
                crc: 0xBEEF,
            },
            [0xD5, 0xEF, 0xBE, 0, 0, 0, 0, 0],
        );
        req(SdoRequest::BlockUploadEnd, [0xA1, 0, 0, 0, 0, 0, 0, 0]);
        // Segments: seqno in bits 6..0, c in bit 7; all 7 bytes sent.
        let s = BlockSegment::new(1, false, b"Marcha ");
        assert_eq!(s.encode(), [0x01, b'M', b'a', b'r', b'c', b'h', b'a', b' ']);
        let last = BlockSegment::new(5, true, b"j1");
        assert_eq!(last.encode(), [0x85, b'j', b'1', 0, 0, 0, 0, 0]);
        assert_eq!(BlockSegment::decode(&last.encode()), Ok(last));
        assert!(is_abort(&[0x80, 0x08, 0x10, 0, 0, 0, 4, 5]));
        assert!(!is_abort(&[0x81, 0, 0, 0, 0, 0, 0, 0]));
    }

    #[test]
    fn crc_is_ccitt_xmodem() {
        // The standard check value of CRC-16/XMODEM (poly 0x1021, init 0, no reflection).
        assert_eq!(crc16(b"123456789"), 0x31C3);
        assert_eq!(crc16(b""), 0);
        assert_eq!(crc16(&[0x00]), 0);
        assert_eq!(crc16(b"A"), 0x58E5);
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
        // ccs 7 is undefined; scs 5 has no subcommand 3.
        for cmd in [0xE0u8, 0xF3] {
            assert_eq!(
                SdoRequest::decode(&[cmd, 0, 0, 0, 0, 0, 0, 0]),
                Err(SdoFrameError::UnknownCommand {
                    command: cmd,
                    specifier: cmd >> 5
                })
            );
        }
        for cmd in [0xE0u8, 0xA3, 0xA7] {
            assert_eq!(
                SdoResponse::decode(&[cmd, 0, 0, 0, 0, 0, 0, 0]),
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
