//! A CiA 402 device node (SDO server, PDO rules, NMT, PDO engine) fed arbitrary frame
//! sequences: it must never panic, every SDO answer must decode (as a response, or as a
//! segment of a block upload's sub-block), and constant objects must stay constant.
#![no_main]

use std::time::Duration;

use canopen::cia402::device::{self as drive, Drive402};
use canopen::cia402::{self, Mode};
use canopen::od::comm::{self, CommProfile};
use canopen::sdo::{BlockSegment, SdoResponse};
use canopen::{CanFrame, CobId, DeviceNode, NodeId, Outbox, Value};
use libfuzzer_sys::fuzz_target;

const NAME: &str = "fuzzed drive";

fn node() -> Option<DeviceNode> {
    let id = NodeId::new(5)?;
    let mut od = comm::dictionary(
        id,
        &CommProfile {
            device_type: cia402::DEVICE_TYPE_SERVO,
            device_name: NAME.into(),
            heartbeat_ms: 10,
            ..CommProfile::default()
        },
    );
    drive::add_objects(
        &mut od,
        &[Mode::CyclicSyncPosition, Mode::CyclicSyncTorque],
        1000,
    );
    let mut n = DeviceNode::new(id, od);
    n.set_write_guard(drive::write_guard());
    Some(n)
}

fuzz_target!(|data: &[u8]| {
    let Some(mut node) = node() else { return };
    let mut drive = Drive402::new();
    let mut out = Outbox::new();
    let mut now = Duration::ZERO;
    node.start(now, &mut out);
    drive.machine().init_complete();
    // Records of 10 bytes: selector, time step, then 8 data bytes (length from selector).
    for rec in data.chunks(10) {
        let [sel, dt, rest @ ..] = rec else { break };
        now += Duration::from_millis(u64::from(*dt));
        let id = match sel & 0x7 {
            0 => 0x000,     // NMT
            1 => 0x080,     // SYNC
            2..=4 => 0x605, // SDO request to us
            5 => 0x205,     // RPDO1
            6 => 0x701,     // somebody's heartbeat
            _ => 0x305,     // RPDO2
        };
        let len = usize::from(sel >> 4).min(8).min(rest.len());
        let Ok(f) = CanFrame::from_raw(id, &rest[..len]) else {
            continue;
        };
        out.clear();
        node.handle_frame(&f, now, &mut out);
        drive.update(node.od_mut());
        node.poll(now, &mut out);
        for r in &out.frames {
            if r.id() == CobId::new(0x585).unwrap_or(CobId::NMT) {
                let segment = BlockSegment::decode(r.data()).is_ok_and(|s| s.seqno != 0);
                assert!(
                    SdoResponse::decode(r.data()).is_ok() || segment,
                    "bad SDO answer {r}"
                );
            }
        }
    }
    assert_eq!(
        node.od().value(comm::DEVICE_NAME),
        Ok(&Value::VisibleString(NAME.into()))
    );
});
