//! The CiA 301 communication profile area (0x1000..=0x1FFF) of a device: identity, error
//! register, SYNC, EMCY, heartbeat, SDO server and PDO parameters, with their standard
//! names, types and defaults.

use super::{Entry, Object, ObjectDictionary, ObjectKind, Value};
use crate::id::{NodeId, ObjectAddr};

/// 0x1000 device type.
pub const DEVICE_TYPE: ObjectAddr = ObjectAddr::new(0x1000, 0);
/// 0x1001 error register.
pub const ERROR_REGISTER: ObjectAddr = ObjectAddr::new(0x1001, 0);
/// 0x1005 COB-ID SYNC.
pub const COB_ID_SYNC: ObjectAddr = ObjectAddr::new(0x1005, 0);
/// 0x1006 communication cycle period (µs).
pub const CYCLE_PERIOD: ObjectAddr = ObjectAddr::new(0x1006, 0);
/// 0x1008 manufacturer device name.
pub const DEVICE_NAME: ObjectAddr = ObjectAddr::new(0x1008, 0);
/// 0x1009 manufacturer hardware version.
pub const HARDWARE_VERSION: ObjectAddr = ObjectAddr::new(0x1009, 0);
/// 0x100A manufacturer software version.
pub const SOFTWARE_VERSION: ObjectAddr = ObjectAddr::new(0x100A, 0);
/// 0x1014 COB-ID EMCY.
pub const COB_ID_EMCY: ObjectAddr = ObjectAddr::new(0x1014, 0);
/// 0x1016 consumer heartbeat time (array; sub n = `0x00NNTTTT`).
pub const CONSUMER_HEARTBEAT: u16 = 0x1016;
/// 0x1017 producer heartbeat time (ms).
pub const PRODUCER_HEARTBEAT: ObjectAddr = ObjectAddr::new(0x1017, 0);
/// 0x1018 identity object.
pub const IDENTITY: u16 = 0x1018;
/// 0x1019 synchronous counter overflow value.
pub const SYNC_OVERFLOW: ObjectAddr = ObjectAddr::new(0x1019, 0);
/// 0x1029:01 error behaviour on communication error (0 pre-op, 1 no change, 2 stopped).
pub const ERROR_BEHAVIOUR: ObjectAddr = ObjectAddr::new(0x1029, 1);
/// 0x1200 SDO server parameter.
pub const SDO_SERVER: u16 = 0x1200;
/// First RPDO communication parameter (RPDO n at 0x1400 + n - 1).
pub const RPDO_COMM: u16 = 0x1400;
/// First RPDO mapping parameter.
pub const RPDO_MAP: u16 = 0x1600;
/// First TPDO communication parameter.
pub const TPDO_COMM: u16 = 0x1800;
/// First TPDO mapping parameter.
pub const TPDO_MAP: u16 = 0x1A00;

/// The 0x1018 identity of a device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Identity {
    /// CiA-assigned vendor id.
    pub vendor_id: u32,
    /// Product code.
    pub product_code: u32,
    /// Revision number.
    pub revision: u32,
    /// Serial number.
    pub serial: u32,
}

/// What a device's communication area needs to know about the device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommProfile {
    /// 0x1000: profile number in the low 16 bits (0x0192 = CiA 402), type bits above.
    pub device_type: u32,
    /// 0x1008.
    pub device_name: String,
    /// 0x1009.
    pub hardware_version: String,
    /// 0x100A.
    pub software_version: String,
    /// 0x1018.
    pub identity: Identity,
    /// 0x1017 default (ms, 0 = off).
    pub heartbeat_ms: u16,
    /// Entries of 0x1016.
    pub consumer_entries: u8,
    /// Number of RPDOs (0..=4 use the predefined identifiers).
    pub rpdos: u8,
    /// Number of TPDOs.
    pub tpdos: u8,
}

impl Default for CommProfile {
    fn default() -> Self {
        CommProfile {
            device_type: 0,
            device_name: String::new(),
            hardware_version: String::new(),
            software_version: String::new(),
            identity: Identity::default(),
            heartbeat_ms: 0,
            consumer_entries: 4,
            rpdos: 4,
            tpdos: 4,
        }
    }
}

/// Bit 31 of a PDO COB-ID entry: the PDO is not valid (disabled).
pub const PDO_INVALID: u32 = 0x8000_0000;
/// Bit 30 of a TPDO COB-ID entry: no remote request (RTR) is answered on this PDO. Set in
/// every TPDO here: no device of this crate serves RTR.
pub const PDO_NO_RTR: u32 = 0x4000_0000;

/// A dictionary with the communication area of `profile` for node `node`. PDOs start
/// disabled (bit 31 set) with empty mappings, TPDOs with "no RTR" (bit 30); the device
/// profile maps and enables them.
pub fn dictionary(node: NodeId, profile: &CommProfile) -> ObjectDictionary {
    let mut od = ObjectDictionary::new();
    add(&mut od, node, profile);
    od
}

/// Adds the communication area of `profile` for node `node` to `od`.
pub fn add(od: &mut ObjectDictionary, node: NodeId, profile: &CommProfile) {
    let id = u32::from(node.get());
    let var = |od: &mut ObjectDictionary, addr: ObjectAddr, e: Entry| {
        od.insert(addr.index.0, Object::var(e));
    };
    var(
        od,
        DEVICE_TYPE,
        Entry::new("Device type", Value::U32(profile.device_type)).ro(),
    );
    var(
        od,
        ERROR_REGISTER,
        Entry::new("Error register", Value::U8(0)).ro().mappable(),
    );
    var(od, COB_ID_SYNC, Entry::new("COB-ID SYNC", Value::U32(0x80)));
    var(
        od,
        CYCLE_PERIOD,
        Entry::new("Communication cycle period", Value::U32(0)),
    );
    let text = |s: &str| Value::VisibleString(s.to_owned());
    var(
        od,
        DEVICE_NAME,
        Entry::new("Manufacturer device name", text(&profile.device_name)).constant(),
    );
    var(
        od,
        HARDWARE_VERSION,
        Entry::new(
            "Manufacturer hardware version",
            text(&profile.hardware_version),
        )
        .constant(),
    );
    var(
        od,
        SOFTWARE_VERSION,
        Entry::new(
            "Manufacturer software version",
            text(&profile.software_version),
        )
        .constant(),
    );
    var(
        od,
        COB_ID_EMCY,
        Entry::new("COB-ID EMCY", Value::U32(0x80 + id)).node_relative(0x80),
    );
    let consumers = (1..=profile.consumer_entries)
        .map(|_| Entry::new("Consumer heartbeat time", Value::U32(0)))
        .collect();
    od.insert(
        CONSUMER_HEARTBEAT,
        Object::record("Consumer heartbeat time", ObjectKind::Array, consumers),
    );
    var(
        od,
        PRODUCER_HEARTBEAT,
        Entry::new("Producer heartbeat time", Value::U16(profile.heartbeat_ms)),
    );
    let ident = profile.identity;
    od.insert(
        IDENTITY,
        Object::record(
            "Identity object",
            ObjectKind::Record,
            vec![
                Entry::new("Vendor-ID", Value::U32(ident.vendor_id)).ro(),
                Entry::new("Product code", Value::U32(ident.product_code)).ro(),
                Entry::new("Revision number", Value::U32(ident.revision)).ro(),
                Entry::new("Serial number", Value::U32(ident.serial)).ro(),
            ],
        ),
    );
    var(
        od,
        SYNC_OVERFLOW,
        Entry::new("Synchronous counter overflow value", Value::U8(0)).limits(0, 240),
    );
    od.insert(
        ERROR_BEHAVIOUR.index.0,
        Object::record(
            "Error behaviour",
            ObjectKind::Array,
            vec![Entry::new("Communication error", Value::U8(0)).limits(0, 2)],
        ),
    );
    od.insert(
        SDO_SERVER,
        Object::record(
            "SDO server parameter",
            ObjectKind::Record,
            vec![
                Entry::new("COB-ID client to server", Value::U32(0x600 + id))
                    .ro()
                    .node_relative(0x600),
                Entry::new("COB-ID server to client", Value::U32(0x580 + id))
                    .ro()
                    .node_relative(0x580),
            ],
        ),
    );
    for n in 0..profile.rpdos {
        add_pdo(od, node, false, n);
    }
    for n in 0..profile.tpdos {
        add_pdo(od, node, true, n);
    }
}

/// The predefined COB-ID base of PDO `n` (0-based) or `None` past the fourth.
fn pdo_base(tx: bool, n: u8) -> Option<u32> {
    (n < 4).then(|| u32::from(n) * 0x100 + if tx { 0x180 } else { 0x200 })
}

fn add_pdo(od: &mut ObjectDictionary, node: NodeId, tx: bool, n: u8) {
    let (comm, map, what) = if tx {
        (TPDO_COMM, TPDO_MAP, "TPDO")
    } else {
        (RPDO_COMM, RPDO_MAP, "RPDO")
    };
    let num = u16::from(n);
    let flags = PDO_INVALID | if tx { PDO_NO_RTR } else { 0 };
    let mut cob = Entry::new(
        "COB-ID used by PDO",
        Value::U32(flags | pdo_base(tx, n).map_or(0, |b| b + u32::from(node.get()))),
    );
    if let Some(b) = pdo_base(tx, n) {
        cob = cob.node_relative(flags | b);
    }
    let mut subs = vec![
        (1, cob),
        (2, Entry::new("Transmission type", Value::U8(0xFF))),
        (3, Entry::new("Inhibit time", Value::U16(0))),
        (5, Entry::new("Event timer", Value::U16(0))),
    ];
    if tx {
        subs.push((6, Entry::new("SYNC start value", Value::U8(0))));
    }
    od.insert(
        comm + num,
        Object::record_at(
            format!("{what}{} communication parameter", n + 1),
            ObjectKind::Record,
            subs,
        ),
    );
    let entries = (1..=8)
        .map(|i| Entry::new(format!("Application object {i}"), Value::U32(0)))
        .collect();
    let mut mapping = Object::record(
        format!("{what}{} mapping parameter", n + 1),
        ObjectKind::Record,
        entries,
    );
    // Sub 0 of a mapping is the number of mapped objects, written during remapping.
    if let Some(sub0) = mapping.entries.get_mut(&0) {
        *sub0 = Entry::new("Number of mapped application objects", Value::U8(0)).limits(0, 8);
    }
    od.insert(map + num, mapping);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn communication_area_has_standard_defaults() {
        let node = NodeId::new(3).unwrap();
        let od = dictionary(
            node,
            &CommProfile {
                device_type: 0x0002_0192,
                device_name: "Marcha drive".into(),
                heartbeat_ms: 100,
                ..CommProfile::default()
            },
        );
        assert_eq!(od.get::<u32>(DEVICE_TYPE), Ok(0x0002_0192));
        assert_eq!(od.get::<u32>(COB_ID_EMCY), Ok(0x83));
        assert_eq!(od.get::<u16>(PRODUCER_HEARTBEAT), Ok(100));
        assert_eq!(od.get::<u32>(ObjectAddr::new(0x1200, 1)), Ok(0x603));
        assert_eq!(od.get::<u32>(ObjectAddr::new(0x1200, 2)), Ok(0x583));
        assert_eq!(od.get::<u32>(ObjectAddr::new(0x1400, 1)), Ok(0x8000_0203));
        assert_eq!(od.get::<u32>(ObjectAddr::new(0x1403, 1)), Ok(0x8000_0503));
        assert_eq!(od.get::<u32>(ObjectAddr::new(0x1800, 1)), Ok(0xC000_0183));
        assert_eq!(od.get::<u32>(ObjectAddr::new(0x1803, 1)), Ok(0xC000_0483));
        assert_eq!(od.get::<u8>(ObjectAddr::new(0x1800, 0)), Ok(6));
        assert_eq!(od.get::<u8>(ObjectAddr::new(0x1400, 0)), Ok(5));
        assert_eq!(od.get::<u8>(ObjectAddr::new(0x1A00, 0)), Ok(0));
        assert!(
            od.entry(ObjectAddr::new(0x1A00, 0))
                .unwrap()
                .access
                .writable()
        );
        assert_eq!(od.get::<u8>(ObjectAddr::new(0x1016, 0)), Ok(4));
        assert_eq!(
            od.entry(ObjectAddr::new(0x1800, 1)).unwrap().node_base,
            Some(0xC000_0180)
        );
    }
}
