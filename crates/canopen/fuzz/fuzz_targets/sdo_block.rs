//! SDO block transfers between our client and our server through a channel the fuzzer
//! controls (each frame passed or lost, and at most one with a byte changed): never a panic,
//! every transfer ends, and a finished transfer delivers exactly the data (the CRC catches a
//! changed byte, the announced size a repeated or skipped segment).
#![no_main]

use std::time::Duration;

use canopen::od::{Entry, Object, ObjectDictionary, Value};
use canopen::sdo::{BlockStep, SdoBlockClient, SdoServer};
use canopen::{CanFrame, CobId, NodeId, ObjectAddr};
use libfuzzer_sys::fuzz_target;

const BLOB: ObjectAddr = ObjectAddr::new(0x2008, 0);

fuzz_target!(|input: &[u8]| {
    let Some(node) = NodeId::new(5) else { return };
    let [mode, len_lo, len_hi, rest @ ..] = input else { return };
    let len = usize::from(u16::from_le_bytes([*len_lo, *len_hi]) % 3000);
    let data: Vec<u8> = (0..len).map(|i| (i * 13 + 1) as u8).collect();
    let up = mode & 1 == 1;
    let mut od = ObjectDictionary::new();
    let start = if up { data.clone() } else { Vec::new() };
    od.insert(0x2008, Object::var(Entry::new("blob", Value::Domain(start))));
    let mut server = SdoServer::new(node);
    let mut client = SdoBlockClient::new(node).with_block_size(1 + mode / 2 % 127);
    let first = if up {
        client.start_upload(BLOB, Duration::ZERO)
    } else {
        client.start_download(BLOB, &data, Duration::ZERO)
    };
    let Ok(first) = first else { return };
    // One fuzz byte per frame: 0..=239 pass, 240..=247 lose, 248..=255 change byte (b & 7),
    // once per transfer (two changes can cancel in a CRC-16 by chance, one never does).
    let mut fate = rest.iter().copied().chain(std::iter::repeat(0));
    let mut changed = false;
    let mut channel = |f: &CanFrame| -> Option<CanFrame> {
        let b = fate.next().unwrap_or(0);
        match b {
            0..=239 => Some(*f),
            240..=247 => None,
            _ if changed => Some(*f),
            _ => {
                changed = true;
                let mut bytes: [u8; 8] = f.data().try_into().ok()?;
                bytes[usize::from(b & 7)] ^= 0x5A;
                Some(CanFrame::new8(f.id(), bytes))
            }
        }
    };
    let mut to_server = vec![first];
    let mut now = Duration::ZERO;
    for _ in 0..20_000 {
        let mut to_client = Vec::new();
        for f in std::mem::take(&mut to_server) {
            if let Some(f) = channel(&f) {
                server.handle(&f, now, &mut od, &mut to_client);
            }
        }
        to_client.extend(server.poll(now));
        let mut steps = Vec::new();
        for f in to_client {
            assert_eq!(f.id(), CobId::sdo_tx(node));
            if let Some(f) = channel(&f) {
                steps.push(client.handle_frame(&f, now));
            }
        }
        steps.push(client.poll(now));
        for step in steps {
            match step {
                BlockStep::Pending => {}
                BlockStep::Send(frames) => to_server.extend(frames),
                BlockStep::Uploaded { data: got, .. } => {
                    assert!(up);
                    assert_eq!(got, data, "a finished block upload delivers the data");
                    return;
                }
                BlockStep::Downloaded => {
                    assert!(!up);
                    assert_eq!(od.value(BLOB), Ok(&Value::Domain(data)));
                    return;
                }
                BlockStep::Failed { .. } => return,
            }
        }
        now += Duration::from_millis(1);
    }
    panic!("a block transfer did not end in 20 simulated seconds");
});
