//! Block transfers: our block client against our server, frame for frame, through a channel
//! that can drop or change frames, and against servers without block transfers.

use std::time::Duration;

use proptest::prelude::*;

use super::{NAME, NODE, a, dictionary};
use crate::frame::CanFrame;
use crate::id::{CobId, ObjectAddr};
use crate::od::{Entry, Object, ObjectDictionary, Value};
use crate::sdo::*;

const BLOB: ObjectAddr = ObjectAddr::new(0x2008, 0);

fn od() -> ObjectDictionary {
    let mut od = dictionary();
    od.insert(
        0x2008,
        Object::var(Entry::new("blob", Value::Domain(Vec::new()))),
    );
    od
}

/// What a channel does with one frame: pass it, drop it, or pass another.
type Channel<'a> = dyn FnMut(&CanFrame) -> Option<CanFrame> + 'a;

/// A server as the test wants it: ours, or ours behind a wrapper.
type Serve<'a> =
    dyn FnMut(&mut SdoServer, &CanFrame, Duration, &mut ObjectDictionary, &mut Vec<CanFrame>) + 'a;

fn ours(
    s: &mut SdoServer,
    f: &CanFrame,
    t: Duration,
    od: &mut ObjectDictionary,
    out: &mut Vec<CanFrame>,
) {
    s.handle(f, t, od, out);
}

struct Run {
    result: Result<Vec<u8>, SdoError>,
    /// Every frame that reached the other side, as candump strings.
    wire: Vec<String>,
}

/// Runs the transfer `first` opened on `c` against `server` on simulated time (1 ms per
/// round, at most 10 s), every frame through `channel`.
fn run(
    c: &mut SdoBlockClient,
    first: CanFrame,
    od: &mut ObjectDictionary,
    serve: &mut Serve<'_>,
    channel: &mut Channel<'_>,
) -> Run {
    let mut server = SdoServer::new(NODE);
    let mut to_server = vec![first];
    let mut wire = Vec::new();
    let mut now = Duration::ZERO;
    for _ in 0..10_000 {
        let mut to_client = Vec::new();
        for f in std::mem::take(&mut to_server) {
            let Some(f) = channel(&f) else { continue };
            wire.push(f.to_string());
            serve(&mut server, &f, now, od, &mut to_client);
        }
        to_client.extend(server.poll(now));
        let mut steps = Vec::new();
        for f in to_client {
            let Some(f) = channel(&f) else { continue };
            wire.push(f.to_string());
            steps.push(c.handle_frame(&f, now));
        }
        steps.push(c.poll(now));
        for step in steps {
            match step {
                BlockStep::Pending => {}
                BlockStep::Send(frames) => to_server.extend(frames),
                BlockStep::Uploaded { data, send } => {
                    to_server.extend(send);
                    // Let the closing frame reach the server.
                    for f in to_server.drain(..) {
                        wire.push(f.to_string());
                        serve(&mut server, &f, now, od, &mut Vec::new());
                    }
                    assert!(!server.in_progress(), "the server closed the upload");
                    return Run {
                        result: Ok(data),
                        wire,
                    };
                }
                BlockStep::Downloaded => {
                    return Run {
                        result: Ok(Vec::new()),
                        wire,
                    };
                }
                BlockStep::Failed { error, abort } => {
                    if let Some(f) = abort {
                        wire.push(f.to_string());
                        serve(&mut server, &f, now, od, &mut Vec::new());
                    }
                    return Run {
                        result: Err(error),
                        wire,
                    };
                }
            }
        }
        now += Duration::from_millis(1);
    }
    panic!("block transfer did not end in 10 simulated seconds");
}

fn upload(od: &mut ObjectDictionary, addr: ObjectAddr, channel: &mut Channel<'_>) -> Run {
    let mut c = SdoBlockClient::new(NODE);
    let first = c.start_upload(addr, Duration::ZERO).unwrap();
    run(&mut c, first, od, &mut ours, channel)
}

fn download(
    od: &mut ObjectDictionary,
    addr: ObjectAddr,
    data: &[u8],
    channel: &mut Channel<'_>,
) -> Run {
    let mut c = SdoBlockClient::new(NODE);
    let first = c.start_download(addr, data, Duration::ZERO).unwrap();
    run(&mut c, first, od, &mut ours, channel)
}

fn pass(f: &CanFrame) -> Option<CanFrame> {
    Some(*f)
}

fn bytes(n: usize) -> Vec<u8> {
    (0..n).map(|i| (i * 31 + 7) as u8).collect()
}

fn abort_code(r: &Result<Vec<u8>, SdoError>) -> Option<AbortCode> {
    r.as_ref().err().and_then(SdoError::abort_code)
}

#[test]
fn block_upload_of_the_device_name_frame_for_frame() {
    let mut od = od();
    let r = upload(&mut od, a(0x1008), &mut pass);
    assert_eq!(r.result.unwrap(), NAME.as_bytes());
    let crc = crc16(NAME.as_bytes()).to_le_bytes();
    let want = [
        // Initiate: CRC, 127 segments per sub-block, no protocol switch; 30 bytes, CRC.
        "605#A40810007F000000".to_owned(),
        "585#C60810001E000000".to_owned(),
        "605#A300000000000000".to_owned(),
        // One sub-block of five segments, the last with c and 5 bytes of padding.
        format!("585#01{}", hex(&NAME.as_bytes()[..7])),
        format!("585#02{}", hex(&NAME.as_bytes()[7..14])),
        format!("585#03{}", hex(&NAME.as_bytes()[14..21])),
        format!("585#04{}", hex(&NAME.as_bytes()[21..28])),
        format!("585#85{}0000000000", hex(&NAME.as_bytes()[28..30])),
        "605#A2057F0000000000".to_owned(),
        format!("585#D5{:02X}{:02X}0000000000", crc[0], crc[1]),
        "605#A100000000000000".to_owned(),
    ];
    assert_eq!(r.wire, want);
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02X}")).collect()
}

#[test]
fn block_download_and_read_back_for_every_length_up_to_40_and_over_two_sub_blocks() {
    for n in (0..=40).chain([127 * 7, 127 * 7 + 1, 2000]) {
        let mut od = od();
        let data = bytes(n);
        let r = download(&mut od, BLOB, &data, &mut pass);
        assert_eq!(r.result.unwrap(), Vec::<u8>::new(), "{n} bytes");
        assert_eq!(
            od.value(BLOB),
            Ok(&Value::Domain(data.clone())),
            "{n} bytes"
        );
        let back = upload(&mut od, BLOB, &mut pass);
        assert_eq!(back.result.unwrap(), data, "{n} bytes read back");
        // Sub-blocks of 127: one acknowledgement each, then the end.
        let acks = r.wire.iter().filter(|l| l.starts_with("585#A2")).count();
        assert_eq!(
            acks,
            (n.div_ceil(7).max(1)).div_ceil(127),
            "{n} bytes: {:?}",
            r.wire
        );
    }
    // 10 bytes: initiate with size, two segments, the end with 4 unused and the CRC.
    let mut od = od();
    let r = download(&mut od, BLOB, b"0123456789", &mut pass);
    let crc = crc16(b"0123456789").to_le_bytes();
    assert_eq!(
        r.wire,
        [
            "605#C60820000A000000".to_owned(),
            "585#A40820007F000000".to_owned(),
            "605#0130313233343536".to_owned(),
            "605#8237383900000000".to_owned(),
            "585#A2027F0000000000".to_owned(),
            format!("605#D1{:02X}{:02X}0000000000", crc[0], crc[1]),
            "585#A100000000000000".to_owned(),
        ]
    );
}

#[test]
fn a_lost_segment_is_sent_again_from_the_last_one_acknowledged() {
    let data = bytes(300); // 43 segments in one sub-block
    // Download: the client's segment 3 is lost once.
    let mut od = od();
    let mut dropped = false;
    let r = download(&mut od, BLOB, &data, &mut |f| {
        if !dropped && f.id() == CobId::sdo_rx(NODE) && f.data()[0] == 3 {
            dropped = true;
            return None;
        }
        Some(*f)
    });
    assert!(dropped);
    assert_eq!(r.result.unwrap(), Vec::<u8>::new());
    assert_eq!(od.value(BLOB), Ok(&Value::Domain(data.clone())));
    // The server acknowledged segment 2; the client sent the rest again from 1.
    assert!(
        r.wire.contains(&"585#A2027F0000000000".to_owned()),
        "{:?}",
        r.wire
    );
    // Upload: the server's segment 10 is lost once.
    let mut dropped = false;
    let r = upload(&mut od, BLOB, &mut |f| {
        if !dropped && f.id() == CobId::sdo_tx(NODE) && f.data()[0] == 10 {
            dropped = true;
            return None;
        }
        Some(*f)
    });
    assert!(dropped);
    assert_eq!(r.result.unwrap(), data);
    assert!(
        r.wire.contains(&"605#A2097F0000000000".to_owned()),
        "{:?}",
        r.wire
    );
}

#[test]
fn a_changed_byte_fails_the_crc_both_ways() {
    let data = bytes(100);
    let flip = |side: CobId| {
        move |f: &CanFrame| {
            let mut b: [u8; 8] = f.data().try_into().unwrap_or([0; 8]);
            if f.id() == side && f.data().len() == 8 && b[0] == 4 {
                b[3] ^= 0x10;
                return Some(CanFrame::new8(f.id(), b));
            }
            Some(*f)
        }
    };
    let mut od = od();
    let r = download(&mut od, BLOB, &data, &mut flip(CobId::sdo_rx(NODE)));
    assert_eq!(
        abort_code(&r.result),
        Some(AbortCode::CrcError),
        "{:?}",
        r.result
    );
    assert!(matches!(r.result, Err(SdoError::ServerAbort { .. })));
    assert_eq!(
        od.value(BLOB),
        Ok(&Value::Domain(Vec::new())),
        "nothing written"
    );
    od.insert(0x2008, Object::var(Entry::new("blob", Value::Domain(data))));
    let r = upload(&mut od, BLOB, &mut flip(CobId::sdo_tx(NODE)));
    assert_eq!(
        abort_code(&r.result),
        Some(AbortCode::CrcError),
        "{:?}",
        r.result
    );
    assert!(matches!(r.result, Err(SdoError::Protocol { .. })));
    assert_eq!(
        r.wire.last().map(String::as_str),
        Some("605#8008200004000405")
    );
}

#[test]
fn block_aborts_with_the_standard_codes() {
    let t = Duration::ZERO;
    let mut od = od();
    let mut s = SdoServer::new(NODE);
    let answer = |s: &mut SdoServer, od: &mut ObjectDictionary, r: SdoRequest| {
        let mut out = Vec::new();
        s.handle(&r.to_frame(NODE), t, od, &mut out);
        out.iter()
            .map(|f| SdoResponse::decode(f.data()))
            .collect::<Vec<_>>()
    };
    let abort = |addr, code| vec![Ok(SdoResponse::Abort { addr, code })];
    // Block sizes 0 and 128 do not exist.
    for blksize in [0, 128] {
        let r = SdoRequest::BlockUploadInit {
            addr: a(0x1008),
            blksize,
            pst: 0,
            crc: true,
        };
        assert_eq!(
            answer(&mut s, &mut od, r),
            abort(a(0x1008), AbortCode::InvalidBlockSize)
        );
    }
    // A missing object, a write-only one, a read-only one (at the end of the download).
    let r = SdoRequest::BlockUploadInit {
        addr: a(0x2FFF),
        blksize: 4,
        pst: 0,
        crc: true,
    };
    assert_eq!(
        answer(&mut s, &mut od, r),
        abort(a(0x2FFF), AbortCode::NoObject)
    );
    let ro = download(&mut od, a(0x6041), &[1, 2], &mut pass);
    assert_eq!(abort_code(&ro.result), Some(AbortCode::ReadOnly));
    // Too large to buffer.
    let r = SdoRequest::BlockDownloadInit {
        addr: BLOB,
        size: Some(1 << 20),
        crc: true,
    };
    assert_eq!(
        answer(&mut s, &mut od, r),
        abort(BLOB, AbortCode::OutOfMemory)
    );
    // An announced size that the data does not meet.
    let r = SdoRequest::BlockDownloadInit {
        addr: BLOB,
        size: Some(9),
        crc: false,
    };
    assert_eq!(answer(&mut s, &mut od, r).len(), 1);
    let seg = BlockSegment::new(1, true, b"abc");
    let mut out = Vec::new();
    s.handle(
        &CanFrame::new8(CobId::sdo_rx(NODE), seg.encode()),
        t,
        &mut od,
        &mut out,
    );
    assert_eq!(
        SdoResponse::decode(out[0].data()),
        Ok(SdoResponse::BlockDownloadAck {
            ackseq: 1,
            blksize: 127
        })
    );
    let end = SdoRequest::BlockDownloadEnd { unused: 4, crc: 0 };
    assert_eq!(
        answer(&mut s, &mut od, end),
        abort(BLOB, AbortCode::LengthMismatch)
    );
    // Segment 0 is no segment.
    let r = SdoRequest::BlockDownloadInit {
        addr: BLOB,
        size: None,
        crc: false,
    };
    assert_eq!(answer(&mut s, &mut od, r).len(), 1);
    let mut out = Vec::new();
    s.handle(
        &CanFrame::new8(CobId::sdo_rx(NODE), [0; 8]),
        t,
        &mut od,
        &mut out,
    );
    assert_eq!(
        SdoResponse::decode(out[0].data()),
        Ok(SdoResponse::Abort {
            addr: BLOB,
            code: AbortCode::InvalidSequenceNumber
        })
    );
    // An acknowledgement of more segments than were sent.
    let r = SdoRequest::BlockUploadInit {
        addr: a(0x1008),
        blksize: 2,
        pst: 0,
        crc: true,
    };
    assert_eq!(answer(&mut s, &mut od, r).len(), 1);
    assert_eq!(
        answer(&mut s, &mut od, SdoRequest::BlockUploadStart).len(),
        2
    );
    let ack = SdoRequest::BlockUploadAck {
        ackseq: 3,
        blksize: 2,
    };
    assert_eq!(
        answer(&mut s, &mut od, ack),
        abort(a(0x1008), AbortCode::InvalidSequenceNumber)
    );
    // Start and end frames outside a transfer.
    assert_eq!(
        answer(&mut s, &mut od, SdoRequest::BlockUploadStart),
        abort(ObjectAddr::new(0, 0), AbortCode::UnknownCommand)
    );
    // A client abort in the middle of a sub-block ends the transfer silently.
    let r = SdoRequest::BlockDownloadInit {
        addr: BLOB,
        size: None,
        crc: true,
    };
    assert_eq!(answer(&mut s, &mut od, r).len(), 1);
    let ab = SdoRequest::Abort {
        addr: BLOB,
        code: AbortCode::General,
    };
    assert_eq!(answer(&mut s, &mut od, ab), vec![]);
    assert!(!s.in_progress());
}

#[test]
fn a_stalled_block_transfer_times_out_on_both_sides() {
    // The server is gone after the initiate: the client aborts with 0x05040000.
    let mut od = od();
    let mut answered = 0;
    let r = download(&mut od, BLOB, &bytes(50), &mut |f| {
        if f.id() == CobId::sdo_tx(NODE) {
            answered += 1;
            if answered > 1 {
                return None;
            }
        }
        Some(*f)
    });
    assert!(
        matches!(r.result, Err(SdoError::Timeout { .. })),
        "{:?}",
        r.result
    );
    // The client is gone in the middle of a sub-block: the server aborts after its timeout.
    let mut s = SdoServer::new(NODE);
    let mut out = Vec::new();
    let init = SdoRequest::BlockDownloadInit {
        addr: BLOB,
        size: None,
        crc: true,
    };
    s.handle(&init.to_frame(NODE), Duration::ZERO, &mut od, &mut out);
    let seg = BlockSegment::new(1, false, b"abcdefg");
    s.handle(
        &CanFrame::new8(CobId::sdo_rx(NODE), seg.encode()),
        Duration::ZERO,
        &mut od,
        &mut out,
    );
    assert_eq!(s.poll(Duration::from_millis(999)), None);
    let f = s.poll(Duration::from_secs(1)).unwrap();
    assert_eq!(f.to_string(), "585#8008200000000405");
}

/// python-canopen's LocalNode: a block upload gets a plain upload response, a block download
/// is refused with 0x05040001.
fn without_blocks(
    s: &mut SdoServer,
    f: &CanFrame,
    t: Duration,
    od: &mut ObjectDictionary,
    out: &mut Vec<CanFrame>,
) {
    match SdoRequest::decode(f.data()) {
        Ok(SdoRequest::BlockUploadInit { addr, .. }) => s.handle(
            &SdoRequest::InitiateUpload { addr }.to_frame(NODE),
            t,
            od,
            out,
        ),
        Ok(SdoRequest::BlockDownloadInit { addr, .. }) => out.push(
            SdoResponse::Abort {
                addr,
                code: AbortCode::UnknownCommand,
            }
            .to_frame(NODE),
        ),
        _ => s.handle(f, t, od, out),
    }
}

#[test]
fn servers_without_block_transfers_get_plain_ones() {
    let mut od = od();
    for (addr, want) in [
        (a(0x1008), NAME.as_bytes().to_vec()),
        (a(0x2002), vec![0xA1, 0xB2]),
    ] {
        let mut c = SdoBlockClient::new(NODE);
        let first = c.start_upload(addr, Duration::ZERO).unwrap();
        let r = run(&mut c, first, &mut od, &mut without_blocks, &mut pass);
        assert_eq!(r.result.unwrap(), want);
        assert!(!c.is_busy());
    }
    let data = bytes(20);
    let mut c = SdoBlockClient::new(NODE);
    let first = c.start_download(BLOB, &data, Duration::ZERO).unwrap();
    let r = run(&mut c, first, &mut od, &mut without_blocks, &mut pass);
    assert_eq!(r.result.unwrap(), Vec::<u8>::new());
    assert_eq!(od.value(BLOB), Ok(&Value::Domain(data)));
    // Refused block download, then a segmented one: initiate with size 20, three segments.
    assert_eq!(r.wire[1], "585#8008200001000405");
    assert_eq!(r.wire[2], "605#2108200014000000");
    assert_eq!(r.wire.len(), 2 + 2 * 4, "{:?}", r.wire);
}

proptest! {
    /// Any length through a channel that loses frames at random: the transfer ends with the
    /// data exactly or with an error, never with other bytes.
    #[test]
    fn lossy_block_transfers_never_deliver_wrong_data(
        n in 0usize..1200,
        losses in proptest::collection::vec(0u32..40, 1..8),
        up in any::<bool>(),
    ) {
        let data = bytes(n);
        let mut od = od();
        let mut k = 0u32;
        let mut lose = |f: &CanFrame| {
            k += 1;
            if losses.contains(&k) { None } else { Some(*f) }
        };
        if up {
            od.insert(0x2008, Object::var(Entry::new("blob", Value::Domain(data.clone()))));
            if let Ok(got) = upload(&mut od, BLOB, &mut lose).result {
                prop_assert_eq!(got, data);
            }
        } else if download(&mut od, BLOB, &data, &mut lose).result.is_ok() {
            prop_assert_eq!(od.value(BLOB), Ok(&Value::Domain(data)));
        } else {
            // Failed: nothing written, or everything (the server's last answer was lost).
            let v = od.value(BLOB);
            prop_assert!(v == Ok(&Value::Domain(Vec::new())) || v == Ok(&Value::Domain(data)));
        }
    }

    /// Arbitrary responses into a block client in the middle of a transfer never panic.
    #[test]
    fn block_client_survives_any_responses(
        frames in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=8), 1..30),
        up in any::<bool>(),
    ) {
        let mut c = SdoBlockClient::new(NODE).with_block_size(4);
        let _ = if up {
            c.start_upload(a(0x1008), Duration::ZERO)
        } else {
            c.start_download(BLOB, &bytes(100), Duration::ZERO)
        };
        for b in frames {
            let f = CanFrame::new(CobId::sdo_tx(NODE), &b).unwrap();
            let _ = c.handle_frame(&f, Duration::ZERO);
            let _ = c.poll(Duration::from_millis(1));
        }
    }
}
