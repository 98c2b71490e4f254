//! The SDO client state machine (master side) and its blocking wrappers.
//!
//! Sans-IO: [`SdoClient::start_upload`] / [`SdoClient::start_download`] give the first frame,
//! [`SdoClient::handle_frame`] and [`SdoClient::poll`] take what comes back and the time, and
//! return an [`SdoStep`]: a frame to send, a result, or a failure with the abort frame the
//! client owes the server. The blocking wrappers run that loop on a [`CanBus`].

use std::time::Duration;

use super::codec::{InitPayload, SdoRequest, SdoResponse, Segment};
use super::{AbortCode, SdoError};
use crate::Clock;
use crate::bus::CanBus;
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};
use crate::od::Primitive;

/// Default time the client waits for each response.
pub const DEFAULT_CLIENT_TIMEOUT: Duration = Duration::from_millis(500);

/// Largest upload the client accepts (larger ones abort with 0x05040005).
pub const MAX_UPLOAD: usize = 1024 * 1024;

/// What the caller does next.
#[derive(Debug)]
pub enum SdoStep {
    /// Nothing: the frame was not for this transfer, or the response is not due yet.
    Pending,
    /// Send this frame and keep feeding responses.
    Send(CanFrame),
    /// The upload finished with these bytes.
    Uploaded(Vec<u8>),
    /// The download finished.
    Downloaded,
    /// The transfer failed. `abort`, when present, must be sent to tell the server.
    Failed {
        /// What went wrong, naming node and object.
        error: SdoError,
        /// The abort frame the client sends (timeouts, toggle errors, bad responses).
        abort: Option<CanFrame>,
    },
}

#[derive(Debug)]
enum State {
    Idle,
    Download {
        addr: ObjectAddr,
        data: Vec<u8>,
        /// `None` until the initiate is acknowledged, then the bytes sent so far.
        pos: Option<usize>,
        toggle: bool,
        last: Duration,
    },
    Upload {
        addr: ObjectAddr,
        buf: Vec<u8>,
        size: Option<u32>,
        /// False until the initiate response came.
        segmented: bool,
        toggle: bool,
        last: Duration,
    },
}

/// An SDO client talking to one server node over its default channel.
#[derive(Debug)]
pub struct SdoClient {
    server: NodeId,
    timeout: Duration,
    state: State,
}

impl SdoClient {
    /// A client of the server `server` with the default response timeout.
    pub fn new(server: NodeId) -> SdoClient {
        SdoClient {
            server,
            timeout: DEFAULT_CLIENT_TIMEOUT,
            state: State::Idle,
        }
    }

    /// Sets the response timeout (per frame, not per transfer).
    pub fn with_timeout(mut self, timeout: Duration) -> SdoClient {
        self.timeout = timeout;
        self
    }

    /// The server node.
    pub fn server(&self) -> NodeId {
        self.server
    }

    /// True while a transfer is open.
    pub fn is_busy(&self) -> bool {
        !matches!(self.state, State::Idle)
    }

    fn busy(&self) -> Result<(), SdoError> {
        match &self.state {
            State::Idle => Ok(()),
            State::Download { addr, .. } | State::Upload { addr, .. } => Err(SdoError::Busy {
                node: self.server,
                addr: *addr,
            }),
        }
    }

    fn addr(&self) -> Option<ObjectAddr> {
        match &self.state {
            State::Idle => None,
            State::Download { addr, .. } | State::Upload { addr, .. } => Some(*addr),
        }
    }

    fn req(&self, r: SdoRequest) -> CanFrame {
        r.to_frame(self.server)
    }

    /// Starts reading `addr`; returns the frame to send.
    pub fn start_upload(&mut self, addr: ObjectAddr, now: Duration) -> Result<CanFrame, SdoError> {
        self.busy()?;
        self.state = State::Upload {
            addr,
            buf: Vec::new(),
            size: None,
            segmented: false,
            toggle: false,
            last: now,
        };
        Ok(self.req(SdoRequest::InitiateUpload { addr }))
    }

    /// Starts writing `data` to `addr` (expedited up to 4 bytes, segmented above); returns
    /// the frame to send.
    pub fn start_download(
        &mut self,
        addr: ObjectAddr,
        data: &[u8],
        now: Duration,
    ) -> Result<CanFrame, SdoError> {
        self.busy()?;
        if data.is_empty() {
            return Err(SdoError::EmptyDownload {
                node: self.server,
                addr,
            });
        }
        let size = u32::try_from(data.len()).map_err(|_| SdoError::TooLarge {
            node: self.server,
            addr,
            len: data.len(),
        })?;
        let payload =
            InitPayload::expedited(data).unwrap_or(InitPayload::Segmented { size: Some(size) });
        self.state = State::Download {
            addr,
            data: data.to_vec(),
            pos: None,
            toggle: false,
            last: now,
        };
        Ok(self.req(SdoRequest::InitiateDownload { addr, payload }))
    }

    /// Gives up the open transfer, returning the abort frame to send (`None` when idle).
    pub fn abort(&mut self, code: AbortCode) -> Option<CanFrame> {
        let addr = self.addr()?;
        self.state = State::Idle;
        Some(self.req(SdoRequest::Abort { addr, code }))
    }

    /// Fails the transfer from the client side: abort frame to the server.
    fn fail(&mut self, addr: ObjectAddr, code: AbortCode, reason: String) -> SdoStep {
        self.state = State::Idle;
        SdoStep::Failed {
            error: SdoError::Protocol {
                node: self.server,
                addr,
                code,
                reason,
            },
            abort: Some(self.req(SdoRequest::Abort { addr, code })),
        }
    }

    /// Checks the response timeout: past it the transfer fails with
    /// [`SdoError::Timeout`] and abort 0x05040000 to send.
    pub fn poll(&mut self, now: Duration) -> SdoStep {
        let (addr, last) = match &self.state {
            State::Idle => return SdoStep::Pending,
            State::Download { addr, last, .. } | State::Upload { addr, last, .. } => (*addr, *last),
        };
        if now.saturating_sub(last) < self.timeout {
            return SdoStep::Pending;
        }
        self.state = State::Idle;
        SdoStep::Failed {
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
    /// frame while idle, give [`SdoStep::Pending`].
    pub fn handle_frame(&mut self, frame: &CanFrame, now: Duration) -> SdoStep {
        if frame.id() != CobId::sdo_tx(self.server) {
            return SdoStep::Pending;
        }
        let Some(addr) = self.addr() else {
            return SdoStep::Pending;
        };
        let resp = match SdoResponse::decode(frame.data()) {
            Ok(r) => r,
            Err(e) => return self.fail(addr, AbortCode::UnknownCommand, e.to_string()),
        };
        if let SdoResponse::Abort { addr: a, code } = resp {
            // An abort for another object belongs to no transfer of ours... except that
            // servers answering a broken segment often send index 0; accept those too.
            if a != addr && a != ObjectAddr::new(0, 0) {
                return SdoStep::Pending;
            }
            self.state = State::Idle;
            return SdoStep::Failed {
                error: SdoError::ServerAbort {
                    node: self.server,
                    addr,
                    code,
                },
                abort: None,
            };
        }
        match &mut self.state {
            State::Idle => SdoStep::Pending,
            State::Download { .. } => self.download_step(addr, resp, now),
            State::Upload { .. } => self.upload_step(addr, resp, now),
        }
    }

    fn download_step(&mut self, addr: ObjectAddr, resp: SdoResponse, now: Duration) -> SdoStep {
        let State::Download {
            data,
            pos,
            toggle,
            last,
            ..
        } = &mut self.state
        else {
            return SdoStep::Pending;
        };
        match (resp, *pos) {
            (SdoResponse::InitiateDownloadAck { addr: a }, None) if a == addr => {
                if data.len() <= 4 {
                    self.state = State::Idle;
                    return SdoStep::Downloaded;
                }
                *pos = Some(0);
            }
            (SdoResponse::InitiateDownloadAck { addr: a }, None) => {
                return self.fail(
                    addr,
                    AbortCode::General,
                    format!("download acknowledged for {a}"),
                );
            }
            (SdoResponse::DownloadSegmentAck { toggle: t }, Some(p)) => {
                if t != *toggle {
                    let reason =
                        format!("segment ack toggle {} after sending {}", t as u8, !t as u8);
                    return self.fail(addr, AbortCode::ToggleBit, reason);
                }
                *toggle = !*toggle;
                let sent = (p + 7).min(data.len());
                if sent >= data.len() {
                    self.state = State::Idle;
                    return SdoStep::Downloaded;
                }
                *pos = Some(sent);
            }
            (other, _) => {
                return self.fail(
                    addr,
                    AbortCode::UnknownCommand,
                    format!("unexpected response {other:?} during download"),
                );
            }
        }
        // Send the next segment from `pos`.
        *last = now;
        let p = pos.unwrap_or(0);
        let end = (p + 7).min(data.len());
        let chunk = data.get(p..end).unwrap_or(&[]);
        let seg = Segment::truncated(chunk);
        let req = SdoRequest::DownloadSegment {
            toggle: *toggle,
            last: end >= data.len(),
            data: seg,
        };
        SdoStep::Send(req.to_frame(self.server))
    }

    fn upload_step(&mut self, addr: ObjectAddr, resp: SdoResponse, now: Duration) -> SdoStep {
        let State::Upload {
            buf,
            size,
            segmented,
            toggle,
            last,
            ..
        } = &mut self.state
        else {
            return SdoStep::Pending;
        };
        match resp {
            SdoResponse::InitiateUpload { addr: a, payload } if !*segmented => {
                if a != addr {
                    return self.fail(addr, AbortCode::General, format!("upload answered for {a}"));
                }
                match payload {
                    InitPayload::Expedited { data, len } => {
                        let n = usize::from(len.unwrap_or(4)).min(4);
                        self.state = State::Idle;
                        SdoStep::Uploaded(data[..n].to_vec())
                    }
                    InitPayload::Segmented { size: s } => {
                        if s.is_some_and(|s| s as usize > MAX_UPLOAD) {
                            return self.fail(
                                addr,
                                AbortCode::OutOfMemory,
                                format!("server announced {} bytes", s.unwrap_or(0)),
                            );
                        }
                        *size = s;
                        *segmented = true;
                        *last = now;
                        SdoStep::Send(self.req(SdoRequest::UploadSegment { toggle: false }))
                    }
                }
            }
            SdoResponse::UploadSegment {
                toggle: t,
                last: done,
                data,
            } if *segmented => {
                if t != *toggle {
                    let reason = format!("segment toggle {} where {} was due", t as u8, !t as u8);
                    return self.fail(addr, AbortCode::ToggleBit, reason);
                }
                if buf.len() + data.data().len() > MAX_UPLOAD {
                    return self.fail(addr, AbortCode::OutOfMemory, "upload too large".into());
                }
                buf.extend_from_slice(data.data());
                *toggle = !*toggle;
                *last = now;
                if !done {
                    let next = *toggle;
                    return SdoStep::Send(self.req(SdoRequest::UploadSegment { toggle: next }));
                }
                let got = std::mem::take(buf);
                let announced = *size;
                if let Some(s) = announced
                    && s as usize != got.len()
                {
                    return self.fail(
                        addr,
                        AbortCode::LengthMismatch,
                        format!("server announced {s} bytes, sent {}", got.len()),
                    );
                }
                self.state = State::Idle;
                SdoStep::Uploaded(got)
            }
            other => self.fail(
                addr,
                AbortCode::UnknownCommand,
                format!("unexpected response {other:?} during upload"),
            ),
        }
    }

    /// Blocking upload of `addr` over `bus`, waiting on `clock`.
    ///
    /// Frames that are not this transfer's responses are read and dropped, so use this
    /// during bring-up, not while other traffic matters. The clock must move on its own
    /// (the wall clock) or be advanced by another thread: on a simulated clock advanced by
    /// this thread, drive the sans-IO methods instead.
    pub fn upload(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
    ) -> Result<Vec<u8>, SdoError> {
        let first = self.start_upload(addr, clock.now())?;
        match self.run(bus, clock, addr, first)? {
            Done::Uploaded(d) => Ok(d),
            Done::Downloaded => Ok(Vec::new()),
        }
    }

    /// Blocking download of `data` to `addr`; see [`SdoClient::upload`] for the rules.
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

    /// Blocking typed read: the entry must have exactly `T`'s size.
    pub fn read<T: Primitive>(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
    ) -> Result<T, SdoError> {
        let bytes = self.upload(bus, clock, addr)?;
        crate::od::Value::from_bytes(T::TYPE, &bytes)
            .ok()
            .and_then(|v| T::from_value(&v))
            .ok_or(SdoError::WrongLength {
                node: self.server,
                addr,
                expected: T::TYPE.size().unwrap_or(0),
                got: bytes.len(),
            })
    }

    /// Blocking typed write.
    pub fn write<T: Primitive>(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
        value: T,
    ) -> Result<(), SdoError> {
        self.download(bus, clock, addr, &value.into_value().to_bytes())
    }

    /// Blocking read of a VISIBLE_STRING (non-ASCII bytes are replaced).
    pub fn read_string(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
    ) -> Result<String, SdoError> {
        let bytes = self.upload(bus, clock, addr)?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    fn run(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
        addr: ObjectAddr,
        first: CanFrame,
    ) -> Result<Done, SdoError> {
        let node = self.server;
        let bus_err = |source| SdoError::Bus { node, addr, source };
        if let Err(e) = bus.send(&first) {
            self.state = State::Idle;
            return Err(bus_err(e));
        }
        loop {
            let now = clock.now();
            let step = match self.poll(now) {
                SdoStep::Pending => {
                    let wait = self.remaining(now);
                    match bus.recv(wait) {
                        Ok(Some(f)) => self.handle_frame(&f, clock.now()),
                        Ok(None) => {
                            if clock.is_simulated() {
                                // Someone else advances this clock; give them the CPU.
                                std::thread::yield_now();
                            }
                            SdoStep::Pending
                        }
                        Err(e) => {
                            self.state = State::Idle;
                            return Err(bus_err(e));
                        }
                    }
                }
                other => other,
            };
            match step {
                SdoStep::Pending => {}
                SdoStep::Send(f) => bus.send(&f).map_err(|e| {
                    self.state = State::Idle;
                    bus_err(e)
                })?,
                SdoStep::Uploaded(d) => return Ok(Done::Uploaded(d)),
                SdoStep::Downloaded => return Ok(Done::Downloaded),
                SdoStep::Failed { error, abort } => {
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
            State::Idle => Duration::ZERO,
            State::Download { last, .. } | State::Upload { last, .. } => {
                last.saturating_add(self.timeout).saturating_sub(now)
            }
        }
    }
}

enum Done {
    Uploaded(Vec<u8>),
    Downloaded,
}
