//! The SDO block transfer client (master side, CiA 301 7.2.4.3.9-7.2.4.3.16), for large
//! objects: sub-blocks of up to 127 segments with one acknowledgement each, and a CRC over
//! the data. Sans-IO like [`SdoClient`], with blocking wrappers on a [`CanBus`].
//!
//! Servers that do not speak block transfers are met where they stand: a block upload
//! answered with a plain upload response (a server may switch protocols, and python-canopen's
//! `LocalNode` always does) continues as that upload, and a block download refused with
//! 0x05040001 (unknown command) is done again as a segmented download.

use std::time::Duration;

use super::client::MAX_UPLOAD;
use super::codec::{BlockSegment, MAX_BLKSIZE, SdoRequest, SdoResponse, crc16, is_abort};
use super::{AbortCode, SdoClient, SdoError, SdoStep};
use crate::Clock;
use crate::bus::CanBus;
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};

/// What the caller does next.
#[derive(Debug)]
pub enum BlockStep {
    /// Nothing: the frame was not for this transfer, or a sub-block is still coming.
    Pending,
    /// Send these frames, in order (a whole sub-block at once), and keep feeding responses.
    Send(Vec<CanFrame>),
    /// The upload finished with `data`; `send`, when present, is the client's closing frame.
    Uploaded {
        /// The object's bytes.
        data: Vec<u8>,
        /// The block upload end confirmation, to send.
        send: Option<CanFrame>,
    },
    /// The download finished.
    Downloaded,
    /// The transfer failed. `abort`, when present, must be sent to tell the server.
    Failed {
        /// What went wrong, naming node and object.
        error: SdoError,
        /// The abort frame the client sends.
        abort: Option<CanFrame>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// The initiate frame is out.
    Init,
    /// Sub-blocks are moving.
    Blocks,
    /// The end frame is due (upload) or out (download).
    End,
}

#[derive(Debug)]
enum State {
    Idle,
    Download {
        addr: ObjectAddr,
        data: Vec<u8>,
        /// Both sides compute the CRC.
        crc: bool,
        blksize: u8,
        /// Segments acknowledged so far.
        acked: usize,
        /// Segments in the sub-block out.
        sent: u8,
        phase: Phase,
        last: Duration,
    },
    Upload {
        addr: ObjectAddr,
        buf: Vec<u8>,
        size: Option<u32>,
        crc: bool,
        /// The last sequence number received in order in this sub-block.
        ackseq: u8,
        /// A segment was lost in this sub-block: the rest is ignored until its end.
        broken: bool,
        phase: Phase,
        last: Duration,
    },
    /// The server switched protocols (upload) or refused blocks (download): a plain
    /// transfer runs instead.
    Plain(SdoClient),
}

/// Segments of 7 bytes `len` bytes take (at least one).
fn segments(len: usize) -> usize {
    len.div_ceil(7).max(1)
}

/// A block transfer client of one server node over its default channel.
#[derive(Debug)]
pub struct SdoBlockClient {
    server: NodeId,
    timeout: Duration,
    blksize: u8,
    state: State,
}

impl SdoBlockClient {
    /// A client of `server` with the default response timeout, taking sub-blocks of 127
    /// segments.
    pub fn new(server: NodeId) -> SdoBlockClient {
        SdoBlockClient {
            server,
            timeout: super::DEFAULT_CLIENT_TIMEOUT,
            blksize: MAX_BLKSIZE,
            state: State::Idle,
        }
    }

    /// Sets the response timeout (per frame or sub-block, not per transfer).
    pub fn with_timeout(mut self, timeout: Duration) -> SdoBlockClient {
        self.timeout = timeout;
        self
    }

    /// Sets the sub-block size the client asks for in uploads (clamped to 1..=127): a
    /// slow client takes smaller sub-blocks.
    pub fn with_block_size(mut self, blksize: u8) -> SdoBlockClient {
        self.blksize = blksize.clamp(1, MAX_BLKSIZE);
        self
    }

    /// The server node.
    pub fn server(&self) -> NodeId {
        self.server
    }

    /// True while a transfer is open.
    pub fn is_busy(&self) -> bool {
        match &self.state {
            State::Idle => false,
            State::Plain(c) => c.is_busy(),
            _ => true,
        }
    }

    fn addr(&self) -> Option<ObjectAddr> {
        match &self.state {
            State::Download { addr, .. } | State::Upload { addr, .. } => Some(*addr),
            State::Idle | State::Plain(_) => None,
        }
    }

    fn req(&self, r: SdoRequest) -> CanFrame {
        r.to_frame(self.server)
    }

    fn busy(&self, addr: ObjectAddr) -> Result<(), SdoError> {
        if self.is_busy() {
            return Err(SdoError::Busy {
                node: self.server,
                addr: self.addr().unwrap_or(addr),
            });
        }
        Ok(())
    }

    /// Starts a block upload of `addr`; returns the frame to send.
    pub fn start_upload(&mut self, addr: ObjectAddr, now: Duration) -> Result<CanFrame, SdoError> {
        self.busy(addr)?;
        self.state = State::Upload {
            addr,
            buf: Vec::new(),
            size: None,
            crc: false,
            ackseq: 0,
            broken: false,
            phase: Phase::Init,
            last: now,
        };
        Ok(self.req(SdoRequest::BlockUploadInit {
            addr,
            blksize: self.blksize,
            pst: 0,
            crc: true,
        }))
    }

    /// Starts a block download of `data` (any length, empty included) to `addr`; returns
    /// the frame to send.
    pub fn start_download(
        &mut self,
        addr: ObjectAddr,
        data: &[u8],
        now: Duration,
    ) -> Result<CanFrame, SdoError> {
        self.busy(addr)?;
        let size = u32::try_from(data.len()).map_err(|_| SdoError::TooLarge {
            node: self.server,
            addr,
            len: data.len(),
        })?;
        self.state = State::Download {
            addr,
            data: data.to_vec(),
            crc: false,
            blksize: 0,
            acked: 0,
            sent: 0,
            phase: Phase::Init,
            last: now,
        };
        Ok(self.req(SdoRequest::BlockDownloadInit {
            addr,
            size: Some(size),
            crc: true,
        }))
    }

    /// Gives up the open transfer, returning the abort frame to send (`None` when idle).
    pub fn abort(&mut self, code: AbortCode) -> Option<CanFrame> {
        if let State::Plain(c) = &mut self.state {
            let f = c.abort(code);
            self.state = State::Idle;
            return f;
        }
        let addr = self.addr()?;
        self.state = State::Idle;
        Some(self.req(SdoRequest::Abort { addr, code }))
    }

    fn fail(&mut self, addr: ObjectAddr, code: AbortCode, reason: String) -> BlockStep {
        self.state = State::Idle;
        BlockStep::Failed {
            error: SdoError::Protocol {
                node: self.server,
                addr,
                code,
                reason,
            },
            abort: Some(self.req(SdoRequest::Abort { addr, code })),
        }
    }

    /// A plain transfer's step as a block step; the plain client is dropped once it ends.
    fn plain(&mut self, step: SdoStep) -> BlockStep {
        let step = match step {
            SdoStep::Pending => return BlockStep::Pending,
            SdoStep::Send(f) => return BlockStep::Send(vec![f]),
            SdoStep::Uploaded(data) => BlockStep::Uploaded { data, send: None },
            SdoStep::Downloaded => BlockStep::Downloaded,
            SdoStep::Failed { error, abort } => BlockStep::Failed { error, abort },
        };
        self.state = State::Idle;
        step
    }

    /// Checks the response timeout: past it the transfer fails with
    /// [`SdoError::Timeout`] and abort 0x05040000 to send.
    pub fn poll(&mut self, now: Duration) -> BlockStep {
        let (addr, last) = match &mut self.state {
            State::Idle => return BlockStep::Pending,
            State::Plain(c) => {
                let step = c.poll(now);
                return self.plain(step);
            }
            State::Download { addr, last, .. } | State::Upload { addr, last, .. } => (*addr, *last),
        };
        if now.saturating_sub(last) < self.timeout {
            return BlockStep::Pending;
        }
        self.state = State::Idle;
        BlockStep::Failed {
            error: SdoError::Timeout {
                node: self.server,
                addr,
                timeout: self.timeout,
            },
            abort: Some(self.req(SdoRequest::Abort {
                addr,
                code: AbortCode::Timeout,
            })),
        }
    }

    /// Feeds one received frame. Frames other than this server's SDO responses, and any
    /// frame while idle, give [`BlockStep::Pending`].
    pub fn handle_frame(&mut self, frame: &CanFrame, now: Duration) -> BlockStep {
        if frame.id() != CobId::sdo_tx(self.server) {
            return BlockStep::Pending;
        }
        if let State::Plain(c) = &mut self.state {
            let step = c.handle_frame(frame, now);
            return self.plain(step);
        }
        let Some(addr) = self.addr() else {
            return BlockStep::Pending;
        };
        if matches!(
            self.state,
            State::Upload {
                phase: Phase::Blocks,
                ..
            }
        ) && !is_abort(frame.data())
        {
            return self.upload_segment(addr, frame.data(), now);
        }
        let resp = match SdoResponse::decode(frame.data()) {
            Ok(r) => r,
            Err(e) => return self.fail(addr, AbortCode::UnknownCommand, e.to_string()),
        };
        if let SdoResponse::Abort { addr: a, code } = resp {
            if a != addr && a != ObjectAddr::new(0, 0) {
                return BlockStep::Pending;
            }
            return self.server_abort(addr, code, now);
        }
        match &self.state {
            State::Download { .. } => self.download_step(addr, resp, now),
            State::Upload { .. } => self.upload_step(addr, resp, frame, now),
            State::Idle | State::Plain(_) => BlockStep::Pending,
        }
    }

    /// The server aborted. A block download refused at its start with "unknown command"
    /// (a server without block transfers) is done again as a segmented download.
    fn server_abort(&mut self, addr: ObjectAddr, code: AbortCode, now: Duration) -> BlockStep {
        let state = std::mem::replace(&mut self.state, State::Idle);
        if let State::Download {
            data,
            phase: Phase::Init,
            ..
        } = &state
            && code == AbortCode::UnknownCommand
            && !data.is_empty()
        {
            let mut plain = SdoClient::new(self.server).with_timeout(self.timeout);
            if let Ok(first) = plain.start_download(addr, data, now) {
                self.state = State::Plain(plain);
                return BlockStep::Send(vec![first]);
            }
        }
        BlockStep::Failed {
            error: SdoError::ServerAbort {
                node: self.server,
                addr,
                code,
            },
            abort: None,
        }
    }

    fn download_step(&mut self, addr: ObjectAddr, resp: SdoResponse, now: Duration) -> BlockStep {
        let State::Download {
            data,
            crc,
            blksize,
            acked,
            sent,
            phase,
            last,
            ..
        } = &mut self.state
        else {
            return BlockStep::Pending;
        };
        match (resp, *phase) {
            (
                SdoResponse::BlockDownloadInit {
                    addr: a,
                    blksize: b,
                    crc: c,
                },
                Phase::Init,
            ) => {
                if a != addr {
                    return self.fail(
                        addr,
                        AbortCode::General,
                        format!("block download acknowledged for {a}"),
                    );
                }
                if !(1..=MAX_BLKSIZE).contains(&b) {
                    let reason = format!("server asked for sub-blocks of {b} segments");
                    return self.fail(addr, AbortCode::InvalidBlockSize, reason);
                }
                *crc = c;
                *blksize = b;
                *phase = Phase::Blocks;
            }
            (SdoResponse::BlockDownloadAck { ackseq, blksize: b }, Phase::Blocks) => {
                if ackseq > *sent {
                    let reason = format!("server acknowledged segment {ackseq} of {}", *sent);
                    return self.fail(addr, AbortCode::InvalidSequenceNumber, reason);
                }
                if !(1..=MAX_BLKSIZE).contains(&b) {
                    let reason = format!("server asked for sub-blocks of {b} segments");
                    return self.fail(addr, AbortCode::InvalidBlockSize, reason);
                }
                *acked += usize::from(ackseq);
                *blksize = b;
                *last = now;
                if *acked >= segments(data.len()) {
                    *phase = Phase::End;
                    // 7 * segments - len is 0..=7.
                    let unused = (7 * segments(data.len()) - data.len()) as u8;
                    let crc = if *crc { crc16(data) } else { 0 };
                    let end = SdoRequest::BlockDownloadEnd { unused, crc };
                    return BlockStep::Send(vec![end.to_frame(self.server)]);
                }
            }
            (SdoResponse::BlockDownloadEnd, Phase::End) => {
                self.state = State::Idle;
                return BlockStep::Downloaded;
            }
            (other, _) => {
                return self.fail(
                    addr,
                    AbortCode::UnknownCommand,
                    format!("unexpected response {other:?} during block download"),
                );
            }
        }
        // The next sub-block, from the first segment not acknowledged.
        *last = now;
        let total = segments(data.len());
        let n = (total - *acked).min(usize::from(*blksize));
        let mut frames = Vec::with_capacity(n);
        for k in 0..n {
            let seg = *acked + k;
            let chunk = data
                .get(seg * 7..((seg + 1) * 7).min(data.len()))
                .unwrap_or(&[]);
            // k < blksize <= 127.
            let s = BlockSegment::new((k + 1) as u8, seg + 1 == total, chunk);
            frames.push(CanFrame::new8(CobId::sdo_rx(self.server), s.encode()));
        }
        *sent = n as u8;
        BlockStep::Send(frames)
    }

    fn upload_step(
        &mut self,
        addr: ObjectAddr,
        resp: SdoResponse,
        frame: &CanFrame,
        now: Duration,
    ) -> BlockStep {
        let State::Upload {
            buf,
            size,
            crc,
            phase,
            last,
            ..
        } = &mut self.state
        else {
            return BlockStep::Pending;
        };
        match (resp, *phase) {
            (
                SdoResponse::BlockUploadInit {
                    addr: a,
                    size: s,
                    crc: c,
                },
                Phase::Init,
            ) => {
                if a != addr {
                    return self.fail(
                        addr,
                        AbortCode::General,
                        format!("block upload answered for {a}"),
                    );
                }
                if s.is_some_and(|s| s as usize > MAX_UPLOAD) {
                    let reason = format!("server announced {} bytes", s.unwrap_or(0));
                    return self.fail(addr, AbortCode::OutOfMemory, reason);
                }
                *size = s;
                *crc = c;
                *phase = Phase::Blocks;
                *last = now;
                BlockStep::Send(vec![self.req(SdoRequest::BlockUploadStart)])
            }
            // The server switched to a plain upload (CiA 301 allows it; python-canopen's
            // LocalNode does it whatever the threshold): carry on as one.
            (SdoResponse::InitiateUpload { .. }, Phase::Init) => {
                let mut plain = SdoClient::new(self.server).with_timeout(self.timeout);
                if let Err(error) = plain.start_upload(addr, now) {
                    self.state = State::Idle;
                    return BlockStep::Failed { error, abort: None };
                }
                let step = plain.handle_frame(frame, now);
                self.state = State::Plain(plain);
                self.plain(step)
            }
            (
                SdoResponse::BlockUploadEnd {
                    unused,
                    crc: theirs,
                },
                Phase::End,
            ) => {
                let mut data = std::mem::take(buf);
                let Some(len) = data.len().checked_sub(usize::from(unused)) else {
                    let reason = format!("{unused} bytes unused of {}", data.len());
                    return self.fail(addr, AbortCode::LengthMismatch, reason);
                };
                data.truncate(len);
                if let Some(s) = *size
                    && s as usize != data.len()
                {
                    let reason = format!("server announced {s} bytes, sent {}", data.len());
                    return self.fail(addr, AbortCode::LengthMismatch, reason);
                }
                if *crc && crc16(&data) != theirs {
                    let reason = format!(
                        "CRC 0x{:04X} of the data, the server sent 0x{theirs:04X}",
                        crc16(&data)
                    );
                    return self.fail(addr, AbortCode::CrcError, reason);
                }
                self.state = State::Idle;
                BlockStep::Uploaded {
                    data,
                    send: Some(self.req(SdoRequest::BlockUploadEnd)),
                }
            }
            (other, _) => self.fail(
                addr,
                AbortCode::UnknownCommand,
                format!("unexpected response {other:?} during block upload"),
            ),
        }
    }

    /// One segment of a sub-block from the server; the last of a sub-block (its block size
    /// or `c`) is acknowledged with the last one received in order.
    fn upload_segment(&mut self, addr: ObjectAddr, data: &[u8], now: Duration) -> BlockStep {
        let blksize = self.blksize;
        let State::Upload {
            buf,
            ackseq,
            broken,
            phase,
            last,
            ..
        } = &mut self.state
        else {
            return BlockStep::Pending;
        };
        let Ok(seg) = BlockSegment::decode(data) else {
            let reason = format!("segment of {} bytes", data.len());
            return self.fail(addr, AbortCode::UnknownCommand, reason);
        };
        if seg.seqno == 0 || seg.seqno > blksize {
            let reason = format!("segment {} in sub-blocks of {blksize}", seg.seqno);
            return self.fail(addr, AbortCode::InvalidSequenceNumber, reason);
        }
        *last = now;
        if !*broken && seg.seqno == *ackseq + 1 {
            if buf.len() >= MAX_UPLOAD {
                return self.fail(addr, AbortCode::OutOfMemory, "upload too large".into());
            }
            buf.extend_from_slice(&seg.data);
            *ackseq = seg.seqno;
        } else {
            *broken = true;
        }
        if seg.seqno < blksize && !seg.last {
            return BlockStep::Pending;
        }
        let acked = *ackseq;
        if seg.last && !*broken && acked == seg.seqno {
            *phase = Phase::End;
        }
        *ackseq = 0;
        *broken = false;
        BlockStep::Send(vec![self.req(SdoRequest::BlockUploadAck {
            ackseq: acked,
            blksize,
        })])
    }

    /// Blocking block upload of `addr` over `bus`, waiting on `clock`; the rules of
    /// [`SdoClient::upload`] apply (other frames are read and dropped).
    pub fn upload(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
    ) -> Result<Vec<u8>, SdoError> {
        let first = self.start_upload(addr, clock.now())?;
        self.run(bus, clock, addr, first)
    }

    /// Blocking block download of `data` to `addr`; see [`SdoBlockClient::upload`].
    pub fn download(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
        data: &[u8],
    ) -> Result<(), SdoError> {
        let first = self.start_download(addr, data, clock.now())?;
        self.run(bus, clock, addr, first).map(|_| ())
    }

    fn run(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
        first: CanFrame,
    ) -> Result<Vec<u8>, SdoError> {
        let node = self.server;
        let bus_err = |source| SdoError::Bus { node, addr, source };
        if let Err(e) = bus.send(&first) {
            self.state = State::Idle;
            return Err(bus_err(e));
        }
        loop {
            let now = clock.now();
            let step = match self.poll(now) {
                BlockStep::Pending => match bus.recv(self.remaining(now)) {
                    Ok(Some(f)) => self.handle_frame(&f, clock.now()),
                    Ok(None) => {
                        if clock.is_simulated() {
                            std::thread::yield_now();
                        }
                        BlockStep::Pending
                    }
                    Err(e) => {
                        self.state = State::Idle;
                        return Err(bus_err(e));
                    }
                },
                other => other,
            };
            match step {
                BlockStep::Pending => {}
                BlockStep::Send(frames) => {
                    for f in &frames {
                        if let Err(e) = bus.send(f) {
                            self.state = State::Idle;
                            return Err(bus_err(e));
                        }
                    }
                }
                BlockStep::Uploaded { data, send } => {
                    if let Some(f) = send {
                        bus.send(&f).map_err(bus_err)?;
                    }
                    return Ok(data);
                }
                BlockStep::Downloaded => return Ok(Vec::new()),
                BlockStep::Failed { error, abort } => {
                    if let Some(a) = abort {
                        // Best effort: the transfer already failed for another reason.
                        let _ = bus.send(&a);
                    }
                    return Err(error);
                }
            }
        }
    }

    fn remaining(&self, now: Duration) -> Duration {
        match &self.state {
            State::Idle | State::Plain(_) => Duration::from_millis(5),
            State::Download { last, .. } | State::Upload { last, .. } => {
                last.saturating_add(self.timeout).saturating_sub(now)
            }
        }
    }
}
