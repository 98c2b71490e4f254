//! The SDO server state machine (device side): fed request frames and the time, answers
//! with response frames, reading and writing through an [`ObjectAccess`]. Expedited,
//! segmented and block transfers (with CRC), both directions.

use std::time::Duration;

use super::AbortCode;
use super::codec::{
    BlockSegment, InitPayload, MAX_BLKSIZE, SdoRequest, SdoResponse, Segment, crc16, is_abort,
};
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};
use crate::od::ObjectAccess;

/// Default time a server waits for the client's next segment before aborting.
pub const DEFAULT_SERVER_TIMEOUT: Duration = Duration::from_secs(1);

/// Largest segmented download the server buffers (larger ones abort with 0x05040005).
pub const MAX_DOWNLOAD: usize = 64 * 1024;

/// What a request gets back: one response, or the next sub-block of a block upload.
enum Answer {
    One(SdoResponse),
    SubBlock,
}

#[derive(Debug)]
enum State {
    Idle,
    Download {
        addr: ObjectAddr,
        toggle: bool,
        size: Option<u32>,
        buf: Vec<u8>,
        last: Duration,
    },
    Upload {
        addr: ObjectAddr,
        toggle: bool,
        data: Vec<u8>,
        pos: usize,
        last: Duration,
    },
    /// Receiving sub-blocks (`end` false), then waiting for the end frame (`end` true).
    BlockDownload {
        addr: ObjectAddr,
        size: Option<u32>,
        crc: bool,
        buf: Vec<u8>,
        /// The last sequence number received in order in this sub-block.
        ackseq: u8,
        /// A segment was lost in this sub-block: the rest is ignored until its end.
        broken: bool,
        end: bool,
        last: Duration,
    },
    /// Sending sub-blocks: `acked` bytes confirmed, the current sub-block started at
    /// `acked` with `sent` segments; `started` false until the client's start frame,
    /// `end` true once the end frame went out.
    BlockUpload {
        addr: ObjectAddr,
        crc: bool,
        data: Vec<u8>,
        blksize: u8,
        acked: usize,
        sent: u8,
        started: bool,
        end: bool,
        last: Duration,
    },
}

/// Segments of 7 bytes `len` bytes take in a block transfer (at least one: an empty
/// transfer sends one segment of padding).
fn block_segments(len: usize) -> usize {
    len.div_ceil(7).max(1)
}

/// Padding bytes in the last segment of a block transfer of `len` bytes.
fn block_unused(len: usize) -> u8 {
    // 7 * segments - len is 0..=7, so the cast is exact.
    (7 * block_segments(len) - len) as u8
}

/// One SDO server channel (the default one: requests on 0x600 + node, responses on
/// 0x580 + node). Handles expedited, segmented and block transfers in both directions. In
/// block transfers it always offers the CRC and sub-blocks of 127 segments, never switches a
/// block upload to a plain one, and after a lost segment acknowledges what came in order so
/// the client repeats the rest (CiA 301 7.2.4.3.9).
#[derive(Debug)]
pub struct SdoServer {
    node: NodeId,
    timeout: Duration,
    state: State,
}

impl SdoServer {
    /// The server of `node`.
    pub fn new(node: NodeId) -> SdoServer {
        SdoServer {
            node,
            timeout: DEFAULT_SERVER_TIMEOUT,
            state: State::Idle,
        }
    }

    /// Sets how long a segmented transfer may stall before the server aborts it.
    pub fn with_timeout(mut self, timeout: Duration) -> SdoServer {
        self.timeout = timeout;
        self
    }

    /// The node this server answers for.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// True while a segmented transfer is open.
    pub fn in_progress(&self) -> bool {
        !matches!(self.state, State::Idle)
    }

    /// Feeds one received frame; the answers go to `out`, in order. Frames not addressed to
    /// this server are ignored. Every request gets one response or abort, except a client
    /// abort (which ends the transfer silently), a block segment that does not end its
    /// sub-block (no answer) and a block upload start or acknowledgement (a whole sub-block
    /// of up to 127 segments, or the end frame). Never panics, whatever the bytes.
    pub fn handle(
        &mut self,
        frame: &CanFrame,
        now: Duration,
        od: &mut dyn ObjectAccess,
        out: &mut Vec<CanFrame>,
    ) {
        if frame.id() != CobId::sdo_rx(self.node) {
            return;
        }
        if matches!(self.state, State::BlockDownload { end: false, .. }) && !is_abort(frame.data())
        {
            if let Some(r) = self.block_download_segment(frame.data(), now) {
                out.push(r.to_frame(self.node));
            }
            return;
        }
        match self.respond(frame.data(), now, od) {
            Some(Answer::One(r)) => out.push(r.to_frame(self.node)),
            Some(Answer::SubBlock) => self.send_sub_block(out),
            None => {}
        }
    }

    /// Aborts a stalled segmented transfer with 0x05040000 once its timeout has passed.
    pub fn poll(&mut self, now: Duration) -> Option<CanFrame> {
        let (addr, last) = match &self.state {
            State::Idle => return None,
            State::Download { addr, last, .. }
            | State::Upload { addr, last, .. }
            | State::BlockDownload { addr, last, .. }
            | State::BlockUpload { addr, last, .. } => (*addr, *last),
        };
        if now.saturating_sub(last) < self.timeout {
            return None;
        }
        self.state = State::Idle;
        Some(
            SdoResponse::Abort {
                addr,
                code: AbortCode::Timeout,
            }
            .to_frame(self.node),
        )
    }

    fn abort(&mut self, addr: ObjectAddr, code: AbortCode) -> Option<SdoResponse> {
        self.state = State::Idle;
        Some(SdoResponse::Abort { addr, code })
    }

    fn transfer_addr(&self) -> ObjectAddr {
        match &self.state {
            State::Download { addr, .. }
            | State::Upload { addr, .. }
            | State::BlockDownload { addr, .. }
            | State::BlockUpload { addr, .. } => *addr,
            State::Idle => ObjectAddr::new(0, 0),
        }
    }

    fn respond(&mut self, data: &[u8], now: Duration, od: &mut dyn ObjectAccess) -> Option<Answer> {
        let req = match SdoRequest::decode(data) {
            Ok(r) => r,
            Err(_) => {
                // Name the object the frame meant, if it got that far.
                let addr = match data {
                    [_, a, b, c, ..] if !self.in_progress() => {
                        ObjectAddr::from_sdo_bytes([*a, *b, *c])
                    }
                    _ => self.transfer_addr(),
                };
                return self.abort(addr, AbortCode::UnknownCommand).map(Answer::One);
            }
        };
        let one = match req {
            SdoRequest::Abort { .. } => {
                self.state = State::Idle;
                None
            }
            SdoRequest::InitiateDownload { addr, payload } => {
                self.state = State::Idle;
                self.initiate_download(addr, payload, now, od)
            }
            SdoRequest::DownloadSegment { toggle, last, data } => {
                self.download_segment(toggle, last, data, now, od)
            }
            SdoRequest::InitiateUpload { addr } => {
                self.state = State::Idle;
                self.initiate_upload(addr, now, od)
            }
            SdoRequest::UploadSegment { toggle } => self.upload_segment(toggle, now),
            SdoRequest::BlockDownloadInit { addr, size, crc } => {
                self.state = State::Idle;
                self.block_download_init(addr, size, crc, now)
            }
            SdoRequest::BlockDownloadEnd { unused, crc } => {
                self.block_download_end(unused, crc, od)
            }
            SdoRequest::BlockUploadInit {
                addr, blksize, crc, ..
            } => {
                self.state = State::Idle;
                self.block_upload_init(addr, blksize, crc, now, od)
            }
            SdoRequest::BlockUploadStart => return self.block_upload_start(now),
            SdoRequest::BlockUploadAck { ackseq, blksize } => {
                return self.block_upload_ack(ackseq, blksize, now);
            }
            SdoRequest::BlockUploadEnd => {
                if matches!(self.state, State::BlockUpload { end: true, .. }) {
                    self.state = State::Idle;
                    None
                } else {
                    let addr = self.transfer_addr();
                    self.abort(addr, AbortCode::UnknownCommand)
                }
            }
        };
        one.map(Answer::One)
    }

    fn block_download_init(
        &mut self,
        addr: ObjectAddr,
        size: Option<u32>,
        crc: bool,
        now: Duration,
    ) -> Option<SdoResponse> {
        if size.is_some_and(|s| s as usize > MAX_DOWNLOAD) {
            return self.abort(addr, AbortCode::OutOfMemory);
        }
        self.state = State::BlockDownload {
            addr,
            size,
            crc,
            buf: Vec::new(),
            ackseq: 0,
            broken: false,
            end: false,
            last: now,
        };
        Some(SdoResponse::BlockDownloadInit {
            addr,
            blksize: MAX_BLKSIZE,
            crc: true,
        })
    }

    /// One frame of a sub-block. Segments in order are kept; after a gap the rest of the
    /// sub-block is ignored; its last segment (sequence number 127 or `c`) is answered
    /// with the last one kept in order, from which the client repeats.
    fn block_download_segment(&mut self, data: &[u8], now: Duration) -> Option<SdoResponse> {
        let State::BlockDownload {
            addr,
            buf,
            ackseq,
            broken,
            end,
            last,
            ..
        } = &mut self.state
        else {
            return None;
        };
        let addr = *addr;
        let Ok(seg) = BlockSegment::decode(data) else {
            return self.abort(addr, AbortCode::UnknownCommand);
        };
        if seg.seqno == 0 {
            return self.abort(addr, AbortCode::InvalidSequenceNumber);
        }
        *last = now;
        if !*broken && seg.seqno == *ackseq + 1 {
            if buf.len() >= MAX_DOWNLOAD {
                return self.abort(addr, AbortCode::OutOfMemory);
            }
            buf.extend_from_slice(&seg.data);
            *ackseq = seg.seqno;
        } else {
            *broken = true;
        }
        if seg.seqno < MAX_BLKSIZE && !seg.last {
            return None;
        }
        let acked = *ackseq;
        // The transfer's last segment arrived in order: only the end frame is due.
        if seg.last && !*broken && acked == seg.seqno {
            *end = true;
        }
        *ackseq = 0;
        *broken = false;
        Some(SdoResponse::BlockDownloadAck {
            ackseq: acked,
            blksize: MAX_BLKSIZE,
        })
    }

    fn block_download_end(
        &mut self,
        unused: u8,
        crc: u16,
        od: &mut dyn ObjectAccess,
    ) -> Option<SdoResponse> {
        let State::BlockDownload {
            addr,
            size,
            crc: client_crc,
            buf,
            end: true,
            ..
        } = &mut self.state
        else {
            let addr = self.transfer_addr();
            return self.abort(addr, AbortCode::UnknownCommand);
        };
        let (addr, size, client_crc) = (*addr, *size, *client_crc);
        let mut data = std::mem::take(buf);
        self.state = State::Idle;
        let Some(len) = data.len().checked_sub(usize::from(unused)) else {
            return self.abort(addr, AbortCode::LengthMismatch);
        };
        data.truncate(len);
        if size.is_some_and(|s| s as usize != data.len()) {
            return self.abort(addr, AbortCode::LengthMismatch);
        }
        if client_crc && crc16(&data) != crc {
            return self.abort(addr, AbortCode::CrcError);
        }
        match od.write(addr, &data) {
            Ok(()) => Some(SdoResponse::BlockDownloadEnd),
            Err(code) => self.abort(addr, code),
        }
    }

    fn block_upload_init(
        &mut self,
        addr: ObjectAddr,
        blksize: u8,
        crc: bool,
        now: Duration,
        od: &mut dyn ObjectAccess,
    ) -> Option<SdoResponse> {
        if !(1..=MAX_BLKSIZE).contains(&blksize) {
            return self.abort(addr, AbortCode::InvalidBlockSize);
        }
        let data = match od.read(addr) {
            Ok(d) => d,
            Err(code) => return self.abort(addr, code),
        };
        let Ok(size) = u32::try_from(data.len()) else {
            return self.abort(addr, AbortCode::OutOfMemory);
        };
        self.state = State::BlockUpload {
            addr,
            crc,
            data,
            blksize,
            acked: 0,
            sent: 0,
            started: false,
            end: false,
            last: now,
        };
        Some(SdoResponse::BlockUploadInit {
            addr,
            size: Some(size),
            crc: true,
        })
    }

    fn block_upload_start(&mut self, now: Duration) -> Option<Answer> {
        let State::BlockUpload { started, last, .. } = &mut self.state else {
            let addr = self.transfer_addr();
            return self.abort(addr, AbortCode::UnknownCommand).map(Answer::One);
        };
        if *started {
            let addr = self.transfer_addr();
            return self.abort(addr, AbortCode::UnknownCommand).map(Answer::One);
        }
        *started = true;
        *last = now;
        Some(Answer::SubBlock)
    }

    fn block_upload_ack(&mut self, ackseq: u8, blksize: u8, now: Duration) -> Option<Answer> {
        let State::BlockUpload {
            addr,
            crc,
            data,
            blksize: size,
            acked,
            sent,
            started: true,
            end: false,
            last,
        } = &mut self.state
        else {
            let addr = self.transfer_addr();
            return self.abort(addr, AbortCode::UnknownCommand).map(Answer::One);
        };
        let addr = *addr;
        if ackseq > *sent {
            return self
                .abort(addr, AbortCode::InvalidSequenceNumber)
                .map(Answer::One);
        }
        if !(1..=MAX_BLKSIZE).contains(&blksize) {
            return self
                .abort(addr, AbortCode::InvalidBlockSize)
                .map(Answer::One);
        }
        *last = now;
        *size = blksize;
        let done_segments = *acked / 7 + usize::from(ackseq);
        *acked = (done_segments * 7).min(data.len());
        if done_segments >= block_segments(data.len()) {
            let unused = block_unused(data.len());
            let crc = if *crc { crc16(data) } else { 0 };
            if let State::BlockUpload { end, .. } = &mut self.state {
                *end = true;
            }
            return Some(Answer::One(SdoResponse::BlockUploadEnd { unused, crc }));
        }
        Some(Answer::SubBlock)
    }

    /// The next sub-block of a block upload, from the first byte not acknowledged.
    fn send_sub_block(&mut self, out: &mut Vec<CanFrame>) {
        let State::BlockUpload {
            data,
            blksize,
            acked,
            sent,
            ..
        } = &mut self.state
        else {
            return;
        };
        let total = block_segments(data.len());
        let first = *acked / 7;
        let n = (total - first).min(usize::from(*blksize));
        for k in 0..n {
            let seg = first + k;
            let chunk = data
                .get(seg * 7..((seg + 1) * 7).min(data.len()))
                .unwrap_or(&[]);
            // k < blksize <= 127, so the sequence number fits.
            let seqno = (k + 1) as u8;
            let frame = BlockSegment::new(seqno, seg + 1 == total, chunk).encode();
            out.push(CanFrame::new8(CobId::sdo_tx(self.node), frame));
        }
        *sent = n as u8;
    }

    fn initiate_download(
        &mut self,
        addr: ObjectAddr,
        payload: InitPayload,
        now: Duration,
        od: &mut dyn ObjectAccess,
    ) -> Option<SdoResponse> {
        match payload {
            InitPayload::Expedited { data, len } => {
                let n = len
                    .map(usize::from)
                    .or_else(|| od.fixed_size(addr))
                    .unwrap_or(4)
                    .min(4);
                match od.write(addr, &data[..n]) {
                    Ok(()) => Some(SdoResponse::InitiateDownloadAck { addr }),
                    Err(code) => self.abort(addr, code),
                }
            }
            InitPayload::Segmented { size } => {
                if size.is_some_and(|s| s as usize > MAX_DOWNLOAD) {
                    return self.abort(addr, AbortCode::OutOfMemory);
                }
                self.state = State::Download {
                    addr,
                    toggle: false,
                    size,
                    buf: Vec::new(),
                    last: now,
                };
                Some(SdoResponse::InitiateDownloadAck { addr })
            }
        }
    }

    fn download_segment(
        &mut self,
        toggle: bool,
        last_segment: bool,
        seg: Segment,
        now: Duration,
        od: &mut dyn ObjectAccess,
    ) -> Option<SdoResponse> {
        let State::Download {
            addr,
            toggle: expected,
            size,
            buf,
            last,
        } = &mut self.state
        else {
            let addr = self.transfer_addr();
            return self.abort(addr, AbortCode::UnknownCommand);
        };
        let addr = *addr;
        if toggle != *expected {
            return self.abort(addr, AbortCode::ToggleBit);
        }
        if buf.len() + seg.data().len() > MAX_DOWNLOAD {
            return self.abort(addr, AbortCode::OutOfMemory);
        }
        buf.extend_from_slice(seg.data());
        *expected = !*expected;
        *last = now;
        if !last_segment {
            return Some(SdoResponse::DownloadSegmentAck { toggle });
        }
        let size = *size;
        let data = std::mem::take(buf);
        self.state = State::Idle;
        if size.is_some_and(|s| s as usize != data.len()) {
            return self.abort(addr, AbortCode::LengthMismatch);
        }
        match od.write(addr, &data) {
            Ok(()) => Some(SdoResponse::DownloadSegmentAck { toggle }),
            Err(code) => self.abort(addr, code),
        }
    }

    fn initiate_upload(
        &mut self,
        addr: ObjectAddr,
        now: Duration,
        od: &mut dyn ObjectAccess,
    ) -> Option<SdoResponse> {
        let data = match od.read(addr) {
            Ok(d) => d,
            Err(code) => return self.abort(addr, code),
        };
        if let Some(payload) = InitPayload::expedited(&data) {
            return Some(SdoResponse::InitiateUpload { addr, payload });
        }
        let Ok(size) = u32::try_from(data.len()) else {
            return self.abort(addr, AbortCode::OutOfMemory);
        };
        self.state = State::Upload {
            addr,
            toggle: false,
            data,
            pos: 0,
            last: now,
        };
        Some(SdoResponse::InitiateUpload {
            addr,
            payload: InitPayload::Segmented { size: Some(size) },
        })
    }

    fn upload_segment(&mut self, toggle: bool, now: Duration) -> Option<SdoResponse> {
        let State::Upload {
            addr,
            toggle: expected,
            data,
            pos,
            last,
        } = &mut self.state
        else {
            let addr = self.transfer_addr();
            return self.abort(addr, AbortCode::UnknownCommand);
        };
        let addr = *addr;
        if toggle != *expected {
            return self.abort(addr, AbortCode::ToggleBit);
        }
        let end = (*pos + 7).min(data.len());
        let chunk = data.get(*pos..end).unwrap_or(&[]);
        let seg = Segment::truncated(chunk);
        *pos = end;
        *expected = !*expected;
        *last = now;
        let done = end >= data.len();
        if done {
            self.state = State::Idle;
        }
        Some(SdoResponse::UploadSegment {
            toggle,
            last: done,
            data: seg,
        })
    }
}
