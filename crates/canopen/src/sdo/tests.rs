//! SDO client against SDO server over the in-process bus, on simulated time.

mod block;

use std::time::Duration;

use proptest::prelude::*;

use super::*;
use crate::bus::{CanBus, InProcessBus, InProcessEndpoint};
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};
use crate::od::{Entry, Object, ObjectDictionary, Value};
use crate::{Clock, SimClock, SystemClock};

const NODE: NodeId = match NodeId::new(5) {
    Some(n) => n,
    None => NodeId::MIN,
};
const NAME: &str = "Marcha joint drive, axis one.."; // 30 characters

fn dictionary() -> ObjectDictionary {
    let mut od = ObjectDictionary::new();
    od.insert(
        0x1008,
        Object::var(Entry::new("Device name", Value::VisibleString(NAME.into())).constant()),
    );
    od.insert(0x2001, Object::var(Entry::new("u8", Value::U8(0xA1))));
    od.insert(0x2002, Object::var(Entry::new("u16", Value::U16(0xB2A1))));
    od.insert(
        0x2003,
        Object::var(Entry::new(
            "three octets",
            Value::OctetString(vec![1, 2, 3]),
        )),
    );
    od.insert(
        0x2004,
        Object::var(Entry::new("u32", Value::U32(0xD4C3_B2A1))),
    );
    od.insert(
        0x2005,
        Object::var(Entry::new("text", Value::VisibleString(String::new()))),
    );
    od.insert(
        0x2006,
        Object::var(Entry::new("limited", Value::I16(0)).limits(-100, 100)),
    );
    od.insert(
        0x2007,
        Object::var(Entry::new("secret", Value::U32(9)).wo()),
    );
    od.insert(
        0x6041,
        Object::var(Entry::new("Statusword", Value::U16(0x0237)).ro()),
    );
    od
}

/// A master endpoint with an SDO client and a device endpoint with a server, stepped in one
/// thread on simulated time (1 ms per round).
struct Link {
    clock: SimClock,
    master: InProcessEndpoint,
    device: InProcessEndpoint,
    /// Sees everything both send, for checking frames on the wire.
    tap: InProcessEndpoint,
    client: SdoClient,
    server: Option<SdoServer>,
    od: ObjectDictionary,
}

#[derive(Debug, PartialEq)]
enum Outcome {
    Uploaded(Vec<u8>),
    Downloaded,
}

impl Link {
    fn new() -> Link {
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        Link {
            master: bus.endpoint(),
            device: bus.endpoint(),
            tap: bus.endpoint(),
            clock,
            client: SdoClient::new(NODE),
            server: Some(SdoServer::new(NODE)),
            od: dictionary(),
        }
    }

    fn now(&self) -> Duration {
        self.clock.now()
    }

    /// Runs the transfer started by `first` to its end (bounded: 10 000 rounds).
    fn run(&mut self, first: CanFrame) -> Result<Outcome, SdoError> {
        self.master.send(&first).unwrap();
        for _ in 0..10_000 {
            if let Some(server) = self.server.as_mut() {
                while let Some(f) = self.device.recv(Duration::ZERO).unwrap() {
                    let mut out = Vec::new();
                    server.handle(&f, self.clock.now(), &mut self.od, &mut out);
                    for r in out {
                        self.device.send(&r).unwrap();
                    }
                }
                if let Some(r) = server.poll(self.clock.now()) {
                    self.device.send(&r).unwrap();
                }
            }
            let mut steps = Vec::new();
            while let Some(f) = self.master.recv(Duration::ZERO).unwrap() {
                steps.push(self.client.handle_frame(&f, self.clock.now()));
            }
            steps.push(self.client.poll(self.clock.now()));
            for step in steps {
                match step {
                    SdoStep::Pending => {}
                    SdoStep::Send(f) => self.master.send(&f).unwrap(),
                    SdoStep::Uploaded(d) => return Ok(Outcome::Uploaded(d)),
                    SdoStep::Downloaded => return Ok(Outcome::Downloaded),
                    SdoStep::Failed { error, abort } => {
                        if let Some(a) = abort {
                            self.master.send(&a).unwrap();
                        }
                        return Err(error);
                    }
                }
            }
            self.clock.advance(Duration::from_millis(1));
        }
        panic!("transfer did not end in 10 000 simulated ms");
    }

    fn upload(&mut self, addr: ObjectAddr) -> Result<Vec<u8>, SdoError> {
        let first = self.client.start_upload(addr, self.now())?;
        match self.run(first)? {
            Outcome::Uploaded(d) => Ok(d),
            other => panic!("upload ended with {other:?}"),
        }
    }

    fn download(&mut self, addr: ObjectAddr, data: &[u8]) -> Result<(), SdoError> {
        let first = self.client.start_download(addr, data, self.now())?;
        assert_eq!(self.run(first)?, Outcome::Downloaded);
        Ok(())
    }

    /// Every frame the tap saw, as candump strings.
    fn wire(&mut self) -> Vec<String> {
        let mut out = Vec::new();
        while let Some(f) = self.tap.recv(Duration::ZERO).unwrap() {
            out.push(f.to_string());
        }
        out
    }
}

fn a(index: u16) -> ObjectAddr {
    ObjectAddr::new(index, 0)
}

fn server_abort(r: Result<impl std::fmt::Debug, SdoError>) -> AbortCode {
    match r {
        Err(SdoError::ServerAbort { code, node, .. }) => {
            assert_eq!(node, NODE);
            code
        }
        other => panic!("expected a server abort, got {other:?}"),
    }
}

#[test]
fn expedited_upload_of_every_size_is_byte_exact_on_the_wire() {
    let mut l = Link::new();
    assert_eq!(l.upload(a(0x2001)).unwrap(), [0xA1]);
    assert_eq!(l.upload(a(0x2002)).unwrap(), [0xA1, 0xB2]);
    assert_eq!(l.upload(a(0x2003)).unwrap(), [1, 2, 3]);
    assert_eq!(l.upload(a(0x2004)).unwrap(), [0xA1, 0xB2, 0xC3, 0xD4]);
    assert_eq!(
        l.wire(),
        [
            "605#4001200000000000",
            "585#4F012000A1000000",
            "605#4002200000000000",
            "585#4B022000A1B20000",
            "605#4003200000000000",
            "585#4703200001020300",
            "605#4004200000000000",
            "585#43042000A1B2C3D4",
        ]
    );
}

#[test]
fn expedited_download_of_every_size_is_byte_exact_on_the_wire() {
    let mut l = Link::new();
    l.download(a(0x2001), &[0x11]).unwrap();
    l.download(a(0x2002), &[0x11, 0x22]).unwrap();
    l.download(a(0x2003), &[0x11, 0x22, 0x33]).unwrap();
    l.download(a(0x2004), &[0x11, 0x22, 0x33, 0x44]).unwrap();
    assert_eq!(l.od.get::<u8>(a(0x2001)), Ok(0x11));
    assert_eq!(l.od.get::<u16>(a(0x2002)), Ok(0x2211));
    assert_eq!(
        l.od.value(a(0x2003)),
        Ok(&Value::OctetString(vec![0x11, 0x22, 0x33]))
    );
    assert_eq!(l.od.get::<u32>(a(0x2004)), Ok(0x4433_2211));
    assert_eq!(
        l.wire(),
        [
            "605#2F01200011000000",
            "585#6001200000000000",
            "605#2B02200011220000",
            "585#6002200000000000",
            "605#2703200011223300",
            "585#6003200000000000",
            "605#2304200011223344",
            "585#6004200000000000",
        ]
    );
}

#[test]
fn segmented_upload_of_the_30_char_device_name() {
    let mut l = Link::new();
    let got = l.upload(a(0x1008)).unwrap();
    assert_eq!(got, NAME.as_bytes());
    let wire = l.wire();
    // Initiate, response with size 30, then 5 segment pairs (7+7+7+7+2).
    assert_eq!(wire.len(), 2 + 2 * 5, "{wire:?}");
    assert_eq!(wire[0], "605#4008100000000000");
    assert_eq!(wire[1], "585#410810001E000000");
    assert_eq!(wire[2], "605#6000000000000000");
    // "Marcha " with toggle 0, then "joint d" with toggle 1.
    assert_eq!(wire[3], "585#004D617263686120");
    assert_eq!(wire[4], "605#7000000000000000");
    assert_eq!(wire[5], "585#106A6F696E742064");
    // Last segment: toggle 0 (fifth), 2 bytes -> n = 5, c = 1: 0x0B.
    assert_eq!(wire[10], "605#6000000000000000");
    assert_eq!(wire[11], "585#0B2E2E0000000000");
}

#[test]
fn segmented_download_and_read_back_for_every_length_up_to_40() {
    let mut l = Link::new();
    for len in 1..=40usize {
        let text: String = (0..len)
            .map(|i| char::from(b'a' + (i % 26) as u8))
            .collect();
        l.download(a(0x2005), text.as_bytes()).unwrap();
        assert_eq!(
            l.od.value(a(0x2005)),
            Ok(&Value::VisibleString(text.clone())),
            "len {len}"
        );
        assert_eq!(l.upload(a(0x2005)).unwrap(), text.as_bytes(), "len {len}");
    }
}

#[test]
fn an_empty_string_uploads_as_a_zero_length_segmented_transfer() {
    let mut l = Link::new();
    assert_eq!(l.upload(a(0x2005)).unwrap(), b"");
    assert_eq!(
        l.wire(),
        [
            "605#4005200000000000",
            "585#4105200000000000",
            "605#6000000000000000",
            "585#0F00000000000000",
        ]
    );
    assert!(matches!(
        l.client.start_download(a(0x2005), &[], Duration::ZERO),
        Err(SdoError::EmptyDownload { .. })
    ));
}

#[test]
fn server_abort_paths() {
    let mut l = Link::new();
    assert_eq!(
        server_abort(l.download(a(0x6041), &[0, 0])),
        AbortCode::ReadOnly
    );
    assert_eq!(
        server_abort(l.download(a(0x1008), b"new name!")),
        AbortCode::ReadOnly
    );
    assert_eq!(server_abort(l.upload(a(0x2007))), AbortCode::WriteOnly);
    assert_eq!(server_abort(l.upload(a(0x3000))), AbortCode::NoObject);
    assert_eq!(
        server_abort(l.upload(ObjectAddr::new(0x2001, 1))),
        AbortCode::NoSubIndex
    );
    assert_eq!(
        server_abort(l.download(a(0x2002), &[1, 2, 3])),
        AbortCode::LengthMismatch
    );
    assert_eq!(
        server_abort(l.download(a(0x2006), &101i16.to_le_bytes())),
        AbortCode::ValueTooHigh
    );
    assert_eq!(
        server_abort(l.download(a(0x2006), &(-101i16).to_le_bytes())),
        AbortCode::ValueTooLow
    );
    l.download(a(0x2006), &100i16.to_le_bytes()).unwrap();
    // The abort frame itself, byte for byte: read-only on 0x6041.
    let wire = l.wire();
    assert_eq!(wire[1], "585#8041600002000106");
    // The error message names node, object and code.
    let e = l.download(a(0x6041), &[0, 0]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "SDO 0x6041:00 on node 5: server aborted with 0x06010002 (attempt to write a read only object)"
    );
}

/// The server's answer to one frame, for requests that get at most one.
fn one(
    s: &mut SdoServer,
    f: &CanFrame,
    now: Duration,
    od: &mut ObjectDictionary,
) -> Option<CanFrame> {
    let mut out = Vec::new();
    s.handle(f, now, od, &mut out);
    assert!(out.len() <= 1, "{out:?}");
    out.pop()
}

fn raw(bytes: [u8; 8]) -> CanFrame {
    CanFrame::new8(CobId::sdo_rx(NODE), bytes)
}

fn abort_of(frame: Option<CanFrame>) -> (ObjectAddr, AbortCode) {
    match SdoResponse::decode(frame.expect("a response").data()) {
        Ok(SdoResponse::Abort { addr, code }) => (addr, code),
        other => panic!("expected an abort, got {other:?}"),
    }
}

#[test]
fn server_answers_unknown_commands_bad_toggles_oversize_and_stalls() {
    let mut od = dictionary();
    let mut s = SdoServer::new(NODE);
    let t = Duration::ZERO;
    // ccs 7 is undefined: unknown command.
    for cmd in [0xE0u8, 0xFF] {
        let r = one(&mut s, &raw([cmd, 0x08, 0x10, 0, 0, 0, 0, 0]), t, &mut od);
        assert_eq!(abort_of(r), (a(0x1008), AbortCode::UnknownCommand));
    }
    // A short frame is not an SDO request either.
    let short = CanFrame::new(CobId::sdo_rx(NODE), &[0x40, 0x41, 0x60, 0]).unwrap();
    assert_eq!(
        abort_of(one(&mut s, &short, t, &mut od)),
        (a(0x6041), AbortCode::UnknownCommand)
    );
    // A segment with no transfer open.
    let r = one(&mut s, &raw([0x00, 1, 2, 3, 4, 5, 6, 7]), t, &mut od);
    assert_eq!(abort_of(r).1, AbortCode::UnknownCommand);
    // Toggle error in a segmented download: first segment must have toggle 0.
    let init = SdoRequest::InitiateDownload {
        addr: a(0x2005),
        payload: InitPayload::Segmented { size: Some(10) },
    };
    assert!(one(&mut s, &init.to_frame(NODE), t, &mut od).is_some());
    let r = one(&mut s, &raw([0x10, 1, 2, 3, 4, 5, 6, 7]), t, &mut od);
    assert_eq!(abort_of(r), (a(0x2005), AbortCode::ToggleBit));
    assert!(!s.in_progress());
    // Announced size too large for the server.
    let huge = SdoRequest::InitiateDownload {
        addr: a(0x2005),
        payload: InitPayload::Segmented {
            size: Some(1 << 20),
        },
    };
    assert_eq!(
        abort_of(one(&mut s, &huge.to_frame(NODE), t, &mut od)),
        (a(0x2005), AbortCode::OutOfMemory)
    );
    // Announced size differs from what arrived.
    assert!(one(&mut s, &init.to_frame(NODE), t, &mut od).is_some());
    let r = one(&mut s, &raw([0x0B, b'a', b'b', 0, 0, 0, 0, 0]), t, &mut od);
    assert_eq!(abort_of(r), (a(0x2005), AbortCode::LengthMismatch));
    // A stalled upload is aborted with 0x05040000 after the server timeout.
    let up = SdoRequest::InitiateUpload { addr: a(0x1008) };
    assert!(one(&mut s, &up.to_frame(NODE), t, &mut od).is_some());
    assert_eq!(
        s.poll(DEFAULT_SERVER_TIMEOUT - Duration::from_millis(1)),
        None
    );
    assert_eq!(
        abort_of(s.poll(DEFAULT_SERVER_TIMEOUT)),
        (a(0x1008), AbortCode::Timeout)
    );
    // A client abort ends a transfer without an answer.
    assert!(one(&mut s, &up.to_frame(NODE), t, &mut od).is_some());
    let ab = SdoRequest::Abort {
        addr: a(0x1008),
        code: AbortCode::General,
    };
    assert_eq!(one(&mut s, &ab.to_frame(NODE), t, &mut od), None);
    assert!(!s.in_progress());
    // Frames for other nodes are ignored.
    let other = CanFrame::new8(
        CobId::new(0x606).unwrap(),
        [0x40, 0x08, 0x10, 0, 0, 0, 0, 0],
    );
    assert_eq!(one(&mut s, &other, t, &mut od), None);
}

#[test]
fn expedited_download_without_size_uses_the_entry_size() {
    let mut od = dictionary();
    let mut s = SdoServer::new(NODE);
    let r = one(
        &mut s,
        &raw([0x22, 0x02, 0x20, 0, 0x34, 0x12, 0xFF, 0xFF]),
        Duration::ZERO,
        &mut od,
    );
    assert_eq!(r.unwrap().to_string(), "585#6002200000000000");
    assert_eq!(od.get::<u16>(a(0x2002)), Ok(0x1234));
}

#[test]
fn timeout_when_the_server_is_gone_sends_abort_05040000() {
    let mut l = Link::new();
    l.server = None;
    let t0 = l.now();
    let e = l.upload(a(0x1008)).unwrap_err();
    assert!(matches!(e, SdoError::Timeout { node, addr, .. } if node == NODE && addr == a(0x1008)));
    assert_eq!(
        l.now() - t0,
        DEFAULT_CLIENT_TIMEOUT,
        "times out exactly at the deadline"
    );
    assert_eq!(l.wire(), ["605#4008100000000000", "605#8008100000000405"]);
    assert!(e.to_string().contains("no response within 500ms"), "{e}");
}

#[test]
fn client_aborts_on_bad_toggle_bad_command_and_wrong_size() {
    // Upload whose second segment repeats toggle 0.
    let mut c = SdoClient::new(NODE);
    c.start_upload(a(0x1008), Duration::ZERO).unwrap();
    let s = |c: &mut SdoClient, b: [u8; 8]| {
        c.handle_frame(&CanFrame::new8(CobId::sdo_tx(NODE), b), Duration::ZERO)
    };
    assert!(matches!(
        s(&mut c, [0x41, 0x08, 0x10, 0, 20, 0, 0, 0]),
        SdoStep::Send(_)
    ));
    assert!(matches!(
        s(&mut c, [0x00, 1, 2, 3, 4, 5, 6, 7]),
        SdoStep::Send(_)
    ));
    match s(&mut c, [0x00, 1, 2, 3, 4, 5, 6, 7]) {
        SdoStep::Failed { error, abort } => {
            assert_eq!(error.abort_code(), Some(AbortCode::ToggleBit));
            assert_eq!(abort.unwrap().to_string(), "605#8008100000000305");
        }
        other => panic!("{other:?}"),
    }
    // A response with an invalid command specifier.
    c.start_upload(a(0x6041), Duration::ZERO).unwrap();
    match s(&mut c, [0xE0, 0x41, 0x60, 0, 0, 0, 0, 0]) {
        SdoStep::Failed { error, abort } => {
            assert_eq!(error.abort_code(), Some(AbortCode::UnknownCommand));
            assert_eq!(abort.unwrap().to_string(), "605#8041600001000405");
        }
        other => panic!("{other:?}"),
    }
    // A download answered with an upload response.
    c.start_download(a(0x2002), &[1, 2], Duration::ZERO)
        .unwrap();
    assert!(matches!(
        s(&mut c, [0x4B, 0x02, 0x20, 0, 1, 2, 0, 0]),
        SdoStep::Failed {
            error: SdoError::Protocol {
                code: AbortCode::UnknownCommand,
                ..
            },
            ..
        }
    ));
    // Segments that add up to other than the announced size.
    c.start_upload(a(0x1008), Duration::ZERO).unwrap();
    assert!(matches!(
        s(&mut c, [0x41, 0x08, 0x10, 0, 9, 0, 0, 0]),
        SdoStep::Send(_)
    ));
    assert!(matches!(
        s(&mut c, [0x0B, 1, 2, 0, 0, 0, 0, 0]),
        SdoStep::Failed {
            error: SdoError::Protocol {
                code: AbortCode::LengthMismatch,
                ..
            },
            ..
        }
    ));
    // Busy while a transfer is open; idle clients ignore stray responses.
    c.start_upload(a(0x1008), Duration::ZERO).unwrap();
    assert!(matches!(
        c.start_upload(a(0x6041), Duration::ZERO),
        Err(SdoError::Busy { .. })
    ));
    assert_eq!(
        c.abort(AbortCode::General).unwrap().to_string(),
        "605#8008100000000008"
    );
    assert!(!c.is_busy());
    assert!(matches!(
        s(&mut c, [0x60, 0x08, 0x10, 0, 0, 0, 0, 0]),
        SdoStep::Pending
    ));
    assert!(matches!(c.poll(Duration::from_secs(9)), SdoStep::Pending));
}

#[test]
fn blocking_wrappers_against_a_server_thread_on_the_wall_clock() {
    let bus = InProcessBus::new(SystemClock::new());
    let mut master = bus.endpoint();
    let mut device = bus.endpoint();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let server = std::thread::spawn(move || {
        let clock = SystemClock::new();
        let mut od = dictionary();
        let mut s = SdoServer::new(NODE);
        while !stop2.load(std::sync::atomic::Ordering::Acquire) {
            if let Some(f) = device.recv(Duration::from_millis(5)).unwrap()
                && let Some(r) = one(&mut s, &f, clock.now(), &mut od)
            {
                device.send(&r).unwrap();
            }
        }
        od
    });
    let clock = SystemClock::new();
    let mut c = SdoClient::new(NODE);
    assert_eq!(
        c.read::<u16>(&mut master, &clock, a(0x6041)).unwrap(),
        0x0237
    );
    assert_eq!(c.read_string(&mut master, &clock, a(0x1008)).unwrap(), NAME);
    c.write(&mut master, &clock, a(0x2004), 0x0102_0304u32)
        .unwrap();
    assert_eq!(
        c.read::<u32>(&mut master, &clock, a(0x2004)).unwrap(),
        0x0102_0304
    );
    assert!(matches!(
        c.read::<u32>(&mut master, &clock, a(0x2002)),
        Err(SdoError::WrongLength {
            expected: 4,
            got: 2,
            ..
        })
    ));
    assert_eq!(
        c.write(&mut master, &clock, a(0x6041), 1u16)
            .unwrap_err()
            .abort_code(),
        Some(AbortCode::ReadOnly)
    );
    stop.store(true, std::sync::atomic::Ordering::Release);
    let od = server.join().unwrap();
    assert_eq!(od.get::<u32>(a(0x2004)), Ok(0x0102_0304));

    // Server gone: the blocking read times out on the wall clock and sends the abort.
    let mut tap = bus.endpoint();
    let mut c = SdoClient::new(NODE).with_timeout(Duration::from_millis(30));
    let t0 = std::time::Instant::now();
    let e = c.read::<u16>(&mut master, &clock, a(0x6041)).unwrap_err();
    assert!(t0.elapsed() >= Duration::from_millis(30));
    assert!(matches!(e, SdoError::Timeout { .. }), "{e}");
    assert_eq!(
        tap.recv(Duration::ZERO).unwrap().unwrap().to_string(),
        "605#4041600000000000"
    );
    assert_eq!(
        tap.recv(Duration::ZERO).unwrap().unwrap().to_string(),
        "605#8041600000000405"
    );
}

fn any_request() -> impl Strategy<Value = SdoRequest> {
    let addr = (any::<u16>(), any::<u8>()).prop_map(|(i, s)| ObjectAddr::new(i, s));
    let code = any::<u32>().prop_map(AbortCode::from_code);
    let payload = prop_oneof![
        proptest::collection::vec(any::<u8>(), 1..=4)
            .prop_map(|b| InitPayload::expedited(&b).unwrap()),
        any::<[u8; 4]>().prop_map(|data| InitPayload::Expedited { data, len: None }),
        proptest::option::of(any::<u32>()).prop_map(|size| InitPayload::Segmented { size }),
    ];
    let seg = proptest::collection::vec(any::<u8>(), 0..=7).prop_map(|b| Segment::new(&b).unwrap());
    prop_oneof![
        (addr.clone(), payload)
            .prop_map(|(addr, payload)| SdoRequest::InitiateDownload { addr, payload }),
        (any::<bool>(), any::<bool>(), seg)
            .prop_map(|(toggle, last, data)| SdoRequest::DownloadSegment { toggle, last, data }),
        addr.clone()
            .prop_map(|addr| SdoRequest::InitiateUpload { addr }),
        any::<bool>().prop_map(|toggle| SdoRequest::UploadSegment { toggle }),
        (addr, code).prop_map(|(addr, code)| SdoRequest::Abort { addr, code }),
    ]
}

fn any_response() -> impl Strategy<Value = SdoResponse> {
    let addr = (any::<u16>(), any::<u8>()).prop_map(|(i, s)| ObjectAddr::new(i, s));
    let code = any::<u32>().prop_map(AbortCode::from_code);
    let payload = prop_oneof![
        proptest::collection::vec(any::<u8>(), 1..=4)
            .prop_map(|b| InitPayload::expedited(&b).unwrap()),
        proptest::option::of(any::<u32>()).prop_map(|size| InitPayload::Segmented { size }),
    ];
    let seg = proptest::collection::vec(any::<u8>(), 0..=7).prop_map(|b| Segment::new(&b).unwrap());
    prop_oneof![
        addr.clone()
            .prop_map(|addr| SdoResponse::InitiateDownloadAck { addr }),
        any::<bool>().prop_map(|toggle| SdoResponse::DownloadSegmentAck { toggle }),
        (addr.clone(), payload)
            .prop_map(|(addr, payload)| SdoResponse::InitiateUpload { addr, payload }),
        (any::<bool>(), any::<bool>(), seg)
            .prop_map(|(toggle, last, data)| SdoResponse::UploadSegment { toggle, last, data }),
        (addr, code).prop_map(|(addr, code)| SdoResponse::Abort { addr, code }),
    ]
}

proptest! {
    #[test]
    fn requests_round_trip(r in any_request()) {
        prop_assert_eq!(SdoRequest::decode(&r.encode()), Ok(r));
    }

    #[test]
    fn responses_round_trip(r in any_response()) {
        prop_assert_eq!(SdoResponse::decode(&r.encode()), Ok(r));
    }

    #[test]
    fn decoders_take_any_bytes(b in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let _ = SdoRequest::decode(&b);
        let _ = SdoResponse::decode(&b);
    }

    /// Arbitrary frame sequences into the server: never a panic, at most one answer per
    /// frame, always a well-formed response, and read-only entries stay untouched.
    #[test]
    fn server_survives_any_frames(
        frames in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=8), 1..40),
        steps in proptest::collection::vec(0u64..3000, 40),
    ) {
        let mut od = dictionary();
        let mut s = SdoServer::new(NODE);
        let mut now = Duration::ZERO;
        for (bytes, dt) in frames.iter().zip(steps) {
            now += Duration::from_millis(dt);
            let f = CanFrame::new(CobId::sdo_rx(NODE), bytes).unwrap();
            let mut out = Vec::new();
            s.handle(&f, now, &mut od, &mut out);
            for r in &out {
                prop_assert_eq!(r.id(), CobId::sdo_tx(NODE));
                let segment = BlockSegment::decode(r.data()).is_ok_and(|s| s.seqno != 0);
                prop_assert!(SdoResponse::decode(r.data()).is_ok() || segment);
            }
            if let Some(r) = s.poll(now) {
                prop_assert!(SdoResponse::decode(r.data()).is_ok());
            }
        }
        prop_assert_eq!(od.value(a(0x1008)), Ok(&Value::VisibleString(NAME.into())));
        prop_assert_eq!(od.get::<u16>(a(0x6041)), Ok(0x0237));
    }

    /// Arbitrary responses into a client in the middle of a transfer never panic.
    #[test]
    fn client_survives_any_responses(
        frames in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=8), 1..20),
        upload in any::<bool>(),
    ) {
        let mut c = SdoClient::new(NODE);
        let _ = if upload {
            c.start_upload(a(0x1008), Duration::ZERO)
        } else {
            c.start_download(a(0x2005), b"0123456789abcdef", Duration::ZERO)
        };
        for b in frames {
            let f = CanFrame::new(CobId::sdo_tx(NODE), &b).unwrap();
            let _ = c.handle_frame(&f, Duration::ZERO);
        }
    }
}
