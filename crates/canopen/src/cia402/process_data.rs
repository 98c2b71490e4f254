//! The process data of a drive on this bus, the one definition of the bus contract's PDOs
//! (ARCHITECTURE.md, "The bus contract"): which objects each of the four PDOs carries, in
//! which order and with how many bits, the COB-ID per node, the transmission type, and the
//! allocation-free codec of their payloads in drive units (increments, per mille). The
//! master writes [`typical_pdos`] at bring-up and packs with these types; the simulated
//! drives power up with the same mapping. Unit conversions belong to the users.
//!
//! | PDO   | COB-ID      | bytes | content                                                          |
//! |-------|-------------|-------|------------------------------------------------------------------|
//! | RPDO1 | 0x200 + id  | 7     | 0x6040 controlword u16, 0x6060 mode i8, 0x607A target i32        |
//! | RPDO2 | 0x300 + id  | 8     | 0x6071 target torque i16, 0x60B2 offset i16, 0x60FF velocity i32 |
//! | TPDO1 | 0x180 + id  | 7     | 0x6041 statusword u16, 0x6061 mode i8, 0x6064 position i32       |
//! | TPDO2 | 0x280 + id  | 8     | 0x606C velocity i32, 0x6077 torque i16, 0x603F error code u16    |
//!
//! All four are synchronous, transmission type 1: TPDOs sample at every SYNC, RPDOs take
//! effect at the next SYNC.

use super::obj;
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId};
use crate::pdo::config::PdoSetup;
use crate::pdo::{MappingEntry, Pdo, TransmissionType};

/// How every PDO of the contract is sent: synchronous, on every SYNC.
pub const TRANSMISSION: TransmissionType = TransmissionType::SyncCyclic(1);

/// The identifier of `pdo` for `node`. PDOs 1..=4 of nodes 1..=127 always have a predefined
/// 11-bit one, so the fallback is never taken.
fn cob_id(pdo: Option<Pdo>, node: NodeId) -> CobId {
    pdo.and_then(|p| p.default_cob_id(node))
        .unwrap_or(CobId::SYNC)
}

/// Declares one PDO payload: the struct (fields in frame order), its mapping derived from
/// the fields (object, and the field's width as the length), and its codec. Declaring the
/// layout once keeps the mapping written by SDO and the bytes packed in the loop equal.
macro_rules! payload {
    (
        $(#[$meta:meta])*
        $name:ident = $ctor:ident($number:literal) {
            $( $(#[$fmeta:meta])* $field:ident: $ty:ty = $addr:expr, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )+
        }

        impl $name {
            /// The PDO that carries this payload.
            pub const PDO: Option<Pdo> = Pdo::$ctor($number);
            /// The mapped objects in frame order, with their lengths in bits.
            pub const MAPPING: &'static [MappingEntry] = &[
                $( MappingEntry::new($addr, (8 * size_of::<$ty>()) as u8), )+
            ];
            /// Payload length in bytes.
            pub const LEN: usize = 0 $( + size_of::<$ty>() )+;

            /// The frame of `node`'s PDO.
            pub fn to_frame(&self, node: NodeId) -> CanFrame {
                let mut data = [0u8; Self::LEN];
                let mut at = 0;
                $(
                    let bytes = self.$field.to_le_bytes();
                    if let Some(slot) = data.get_mut(at..at + bytes.len()) {
                        slot.copy_from_slice(&bytes);
                    }
                    at += bytes.len();
                )+
                debug_assert_eq!(at, Self::LEN);
                CanFrame::with_data(cob_id(Self::PDO, node), data)
            }

            /// Decodes a payload; `None` when it is shorter than the mapping (longer
            /// payloads are accepted, as CiA 301 allows).
            pub fn decode(data: &[u8]) -> Option<$name> {
                let data = data.get(..Self::LEN)?;
                let mut at = 0;
                $(
                    let width = size_of::<$ty>();
                    let $field = <$ty>::from_le_bytes(data.get(at..at + width)?.try_into().ok()?);
                    at += width;
                )+
                debug_assert_eq!(at, Self::LEN);
                Some($name { $( $field, )+ })
            }
        }
    };
}

payload! {
    /// RPDO1: what the master commands in the power state machine and in position mode.
    Rpdo1 = rpdo(1) {
        /// 0x6040: the power state machine's command bits (see [`cw`](super::cw)).
        controlword: u16 = obj::CONTROLWORD,
        /// 0x6060: the mode of operation the master asks for (8 = CSP, 10 = CST).
        mode: i8 = obj::MODES_OF_OPERATION,
        /// 0x607A, increments.
        target_position: i32 = obj::TARGET_POSITION,
    }
}

payload! {
    /// RPDO2: the torque setpoints and the velocity setpoint.
    Rpdo2 = rpdo(2) {
        /// 0x6071, per mille of the rated torque: the CST setpoint.
        target_torque: i16 = obj::TARGET_TORQUE,
        /// 0x60B2, per mille: feed-forward in CSP, added in CST.
        torque_offset: i16 = obj::TORQUE_OFFSET,
        /// 0x60FF, increments/s.
        target_velocity: i32 = obj::TARGET_VELOCITY,
    }
}

payload! {
    /// TPDO1: the drive's power state, mode and position.
    Tpdo1 = tpdo(1) {
        /// 0x6041: the power state and flags (see [`sw`](super::sw)).
        statusword: u16 = obj::STATUSWORD,
        /// 0x6061: the mode the drive reports being in; it confirms a change of 0x6060.
        mode: i8 = obj::MODES_DISPLAY,
        /// 0x6064, increments.
        position: i32 = obj::POSITION_ACTUAL,
    }
}

payload! {
    /// TPDO2: velocity, torque and the drive's error code.
    Tpdo2 = tpdo(2) {
        /// 0x606C, increments/s.
        velocity: i32 = obj::VELOCITY_ACTUAL,
        /// 0x6077, per mille of the rated torque.
        torque: i16 = obj::TORQUE_ACTUAL,
        /// 0x603F: the CiA 402 error code of the last fault, 0 when none.
        error_code: u16 = obj::ERROR_CODE,
    }
}

/// The four PDOs of the contract with their mappings, in the order the master remaps them.
pub const PDOS: [(Option<Pdo>, &[MappingEntry]); 4] = [
    (Rpdo1::PDO, Rpdo1::MAPPING),
    (Rpdo2::PDO, Rpdo2::MAPPING),
    (Tpdo1::PDO, Tpdo1::MAPPING),
    (Tpdo2::PDO, Tpdo2::MAPPING),
];

/// The contract as the CiA 301 remapping procedure writes it (RPDO1, RPDO2, TPDO1, TPDO2;
/// predefined COB-IDs, every SYNC, no inhibit time or event timer).
pub fn typical_pdos() -> Vec<PdoSetup> {
    PDOS.into_iter()
        .filter_map(|(pdo, mapping)| {
            pdo.map(|pdo| PdoSetup {
                pdo,
                cob_id: None,
                transmission: TRANSMISSION,
                inhibit_100us: 0,
                event_timer_ms: 0,
                mapping: mapping.to_vec(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pdo::{PdoDirection, PdoMapping};

    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    fn raw(mapping: &[MappingEntry]) -> Vec<(u16, u8, u8)> {
        mapping
            .iter()
            .map(|e| (e.addr.index.0, e.addr.sub.0, e.bits))
            .collect()
    }

    /// The mapping, object by object, as ARCHITECTURE.md's bus contract lists it.
    #[test]
    fn the_mapping_is_the_contract() {
        let setups = typical_pdos();
        let got: Vec<_> = setups
            .iter()
            .map(|s| {
                (
                    s.pdo.direction,
                    s.pdo.number(),
                    s.pdo.default_cob_id(n(5)).map(|c| c.raw()),
                    raw(&s.mapping),
                )
            })
            .collect();
        use PdoDirection::{Rx, Tx};
        assert_eq!(
            got,
            vec![
                (
                    Rx,
                    1,
                    Some(0x205),
                    vec![(0x6040, 0, 16), (0x6060, 0, 8), (0x607A, 0, 32)]
                ),
                (
                    Rx,
                    2,
                    Some(0x305),
                    vec![(0x6071, 0, 16), (0x60B2, 0, 16), (0x60FF, 0, 32)]
                ),
                (
                    Tx,
                    1,
                    Some(0x185),
                    vec![(0x6041, 0, 16), (0x6061, 0, 8), (0x6064, 0, 32)]
                ),
                (
                    Tx,
                    2,
                    Some(0x285),
                    vec![(0x606C, 0, 32), (0x6077, 0, 16), (0x603F, 0, 16)]
                ),
            ]
        );
        for s in &setups {
            assert_eq!(s.transmission, TransmissionType::SyncCyclic(1), "{}", s.pdo);
            assert_eq!((s.inhibit_100us, s.event_timer_ms, s.cob_id), (0, 0, None));
        }
        assert_eq!(
            [Rpdo1::LEN, Rpdo2::LEN, Tpdo1::LEN, Tpdo2::LEN],
            [7, 8, 7, 8]
        );
    }

    /// Known setpoints and actual values packed byte for byte as the contract lays them out
    /// (little-endian, first object in the first bytes), then decoded back.
    #[test]
    fn payloads_are_the_contract_bytes() {
        let r1 = Rpdo1 {
            controlword: 0x000F,
            mode: 8,
            target_position: -123_456, // 0xFFFE1DC0
        };
        let f = r1.to_frame(n(3));
        assert_eq!(f.to_string(), "203#0F0008C01DFEFF");
        assert_eq!(Rpdo1::decode(f.data()), Some(r1));

        let r2 = Rpdo2 {
            target_torque: -1500,     // 0xFA24
            torque_offset: 321,       // 0x0141
            target_velocity: 260_759, // 0x0003FA97
        };
        let f = r2.to_frame(n(3));
        assert_eq!(f.to_string(), "303#24FA410197FA0300");
        assert_eq!(Rpdo2::decode(f.data()), Some(r2));

        let t1 = Tpdo1 {
            statusword: 0x0637,
            mode: 10,
            position: 819_200, // 0x000C8000
        };
        let f = t1.to_frame(n(6));
        assert_eq!(f.to_string(), "186#37060A00800C00");
        assert_eq!(Tpdo1::decode(f.data()), Some(t1));

        let t2 = Tpdo2 {
            velocity: -2,
            torque: -1,
            error_code: 0x8611,
        };
        let f = t2.to_frame(n(6));
        assert_eq!(f.to_string(), "286#FEFFFFFFFFFF1186");
        assert_eq!(Tpdo2::decode(f.data()), Some(t2));
    }

    /// The typed codec packs exactly as the generic bit-exact packer does for the mapping
    /// written by SDO (what a device's PDO engine applies).
    #[test]
    fn codec_agrees_with_the_generic_packer() {
        let map = |m: &[MappingEntry]| PdoMapping::new(m.to_vec()).unwrap();
        let f = Rpdo1 {
            controlword: 0x0106,
            mode: -3,
            target_position: i32::MIN,
        }
        .to_frame(n(127));
        let (bytes, len) = map(Rpdo1::MAPPING)
            .pack(&[0x0106, 0xFD, 0x8000_0000])
            .unwrap();
        assert_eq!(f.data(), &bytes[..len]);
        assert_eq!(f.id().raw(), 0x27F);
        let f = Rpdo2 {
            target_torque: i16::MAX,
            torque_offset: -2,
            target_velocity: 1,
        }
        .to_frame(n(1));
        let (bytes, len) = map(Rpdo2::MAPPING).pack(&[0x7FFF, 0xFFFE, 1]).unwrap();
        assert_eq!(f.data(), &bytes[..len]);
        let f = Tpdo1 {
            statusword: 0x1237,
            mode: 8,
            position: -1,
        }
        .to_frame(n(2));
        assert_eq!(
            map(Tpdo1::MAPPING).unpack(f.data()).unwrap(),
            [0x1237, 8, 0xFFFF_FFFF]
        );
        let f = Tpdo2 {
            velocity: 70_000,
            torque: 1000,
            error_code: 0x5530,
        }
        .to_frame(n(2));
        assert_eq!(
            map(Tpdo2::MAPPING).unpack(f.data()).unwrap(),
            [70_000, 1000, 0x5530]
        );
    }

    #[test]
    fn short_payloads_are_refused_and_long_ones_read() {
        assert_eq!(Tpdo1::decode(&[0x37, 0x06, 8, 0, 0, 0]), None);
        assert_eq!(Tpdo2::decode(&[0; 7]), None);
        assert_eq!(Rpdo1::decode(&[]), None);
        assert_eq!(
            Tpdo1::decode(&[0x37, 0x06, 8, 1, 0, 0, 0, 0xAA]),
            Some(Tpdo1 {
                statusword: 0x0637,
                mode: 8,
                position: 1
            })
        );
    }
}
