//! Every frame decoder of the crate on arbitrary identifiers and payloads: none may panic.
#![no_main]

use canopen::cia402::process_data::{Rpdo1, Rpdo2, Tpdo1, Tpdo2};
use canopen::cia402::{Command, State};
use canopen::emcy::Emergency;
use canopen::nmt::{Heartbeat, NmtFrame};
use canopen::pdo::{MappingEntry, PdoMapping};
use canopen::sdo::{SdoRequest, SdoResponse};
use canopen::sync::Sync;
use canopen::{CanFrame, Message};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let id = u32::from(u16::from_le_bytes([data[0], data[1]]) & 0x7FF);
    let payload = &data[2..data.len().min(10)];
    let Ok(frame) = CanFrame::from_raw(id, payload) else {
        return;
    };
    let _ = Message::decode(&frame);
    let _ = NmtFrame::decode(&frame);
    let _ = Heartbeat::decode(&frame);
    let _ = Emergency::decode(&frame);
    let _ = Sync::decode(&frame);
    let _ = SdoRequest::decode(payload);
    let _ = SdoResponse::decode(payload);
    // The bus contract's payloads: a decoded payload re-encodes to the bytes it came from.
    fn round_trip<T>(
        payload: &[u8],
        decode: fn(&[u8]) -> Option<T>,
        encode: impl Fn(&T) -> CanFrame,
        len: usize,
    ) {
        match decode(payload) {
            Some(p) => {
                assert!(payload.len() >= len);
                assert_eq!(&encode(&p).data()[..len], &payload[..len]);
            }
            None => assert!(payload.len() < len),
        }
    }
    let node = canopen::NodeId::new(1).unwrap();
    round_trip(payload, Rpdo1::decode, |p| p.to_frame(node), Rpdo1::LEN);
    round_trip(payload, Rpdo2::decode, |p| p.to_frame(node), Rpdo2::LEN);
    round_trip(payload, Tpdo1::decode, |p| p.to_frame(node), Tpdo1::LEN);
    round_trip(payload, Tpdo2::decode, |p| p.to_frame(node), Tpdo2::LEN);
    // Mappings built from the tail bytes, unpacking the payload.
    let entries: Vec<MappingEntry> = data[data.len().min(10)..]
        .chunks_exact(4)
        .map(|c| MappingEntry::from_u32(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
        .collect();
    if let Ok(m) = PdoMapping::new(entries) {
        let _ = m.unpack(payload);
    }
    if let [a, b, c, d, ..] = *payload {
        let w = u16::from_le_bytes([a, b]);
        let _ = State::from_statusword(w);
        let _ = Command::decode(u16::from_le_bytes([c, d]), w);
    }
});
