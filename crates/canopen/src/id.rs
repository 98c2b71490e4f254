//! Identifiers of the CANopen world: node ids, COB-IDs (11-bit CAN identifiers with their
//! function code) and object dictionary addresses.

use std::fmt;

/// A CANopen node id, 1..=127. Node 0 is not a node: on the NMT service it means "all nodes",
/// which [`crate::nmt::NmtTarget::All`] spells out instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

impl NodeId {
    /// Smallest valid node id.
    pub const MIN: NodeId = NodeId(1);
    /// Largest valid node id.
    pub const MAX: NodeId = NodeId(127);

    /// `None` outside 1..=127.
    pub const fn new(raw: u8) -> Option<NodeId> {
        if raw >= 1 && raw <= 127 {
            Some(NodeId(raw))
        } else {
            None
        }
    }

    /// The raw id, 1..=127.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}", self.0)
    }
}

impl TryFrom<u8> for NodeId {
    type Error = InvalidNodeId;
    fn try_from(raw: u8) -> Result<Self, Self::Error> {
        NodeId::new(raw).ok_or(InvalidNodeId { raw })
    }
}

/// A node id outside 1..=127 was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("node id {raw} is outside 1..=127")]
pub struct InvalidNodeId {
    /// The value given: 0 (NMT's "all nodes", never an id) or 128..=255.
    pub raw: u8,
}

/// The function code: the upper four bits of an 11-bit COB-ID in the predefined connection
/// set of CiA 301. The value is the COB-ID base (node id 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FunctionCode {
    /// 0x000: NMT module control.
    Nmt,
    /// 0x080: SYNC (node id 0) or EMCY (node id 1..=127).
    SyncEmcy,
    /// 0x100: TIME stamp.
    Time,
    /// 0x180 / 0x280 / 0x380 / 0x480: TPDO1..4.
    Tpdo(u8),
    /// 0x200 / 0x300 / 0x400 / 0x500: RPDO1..4.
    Rpdo(u8),
    /// 0x580: SDO server -> client.
    SdoTx,
    /// 0x600: SDO client -> server.
    SdoRx,
    /// 0x700: NMT error control (heartbeat, boot-up).
    Heartbeat,
}

impl FunctionCode {
    /// The COB-ID base of this function code. PDO numbers outside 1..=4 have no predefined
    /// base and give `None`.
    pub const fn base(self) -> Option<u16> {
        Some(match self {
            FunctionCode::Nmt => 0x000,
            FunctionCode::SyncEmcy => 0x080,
            FunctionCode::Time => 0x100,
            FunctionCode::Tpdo(n @ 1..=4) => 0x080 + 0x100 * n as u16,
            FunctionCode::Rpdo(n @ 1..=4) => 0x100 + 0x100 * n as u16,
            FunctionCode::Tpdo(_) | FunctionCode::Rpdo(_) => return None,
            FunctionCode::SdoTx => 0x580,
            FunctionCode::SdoRx => 0x600,
            FunctionCode::Heartbeat => 0x700,
        })
    }

    /// The function code of a COB-ID base (upper four bits), `None` for the unassigned
    /// codes 0xD and 0xF (0x680 and 0x780).
    pub const fn from_bits(code: u8) -> Option<FunctionCode> {
        Some(match code {
            0x0 => FunctionCode::Nmt,
            0x1 => FunctionCode::SyncEmcy,
            0x2 => FunctionCode::Time,
            0x3 => FunctionCode::Tpdo(1),
            0x4 => FunctionCode::Rpdo(1),
            0x5 => FunctionCode::Tpdo(2),
            0x6 => FunctionCode::Rpdo(2),
            0x7 => FunctionCode::Tpdo(3),
            0x8 => FunctionCode::Rpdo(3),
            0x9 => FunctionCode::Tpdo(4),
            0xA => FunctionCode::Rpdo(4),
            0xB => FunctionCode::SdoTx,
            0xC => FunctionCode::SdoRx,
            0xE => FunctionCode::Heartbeat,
            _ => return None,
        })
    }
}

/// An 11-bit CAN identifier (0..=0x7FF) as CANopen uses it: function code + node id.
/// Every CANopen frame on this bus uses standard identifiers; 29-bit ones are not modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CobId(u16);

impl CobId {
    /// The NMT command identifier.
    pub const NMT: CobId = CobId(0x000);
    /// The default SYNC identifier.
    pub const SYNC: CobId = CobId(0x080);
    /// Largest 11-bit identifier.
    pub const MAX_RAW: u16 = 0x7FF;

    /// `None` above 0x7FF.
    pub const fn new(raw: u16) -> Option<CobId> {
        if raw <= Self::MAX_RAW {
            Some(CobId(raw))
        } else {
            None
        }
    }

    /// The predefined-connection-set COB-ID of `code` for `node`; `None` for a PDO number
    /// without a predefined identifier.
    pub const fn of(code: FunctionCode, node: NodeId) -> Option<CobId> {
        match code.base() {
            Some(base) => Some(CobId(base + node.0 as u16)),
            None => None,
        }
    }

    /// The raw 11-bit value.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// The function code (upper four bits), `None` for unassigned codes.
    pub const fn function_code(self) -> Option<FunctionCode> {
        FunctionCode::from_bits((self.0 >> 7) as u8)
    }

    /// The node id part (lower seven bits), `None` when it is 0.
    pub const fn node_id(self) -> Option<NodeId> {
        NodeId::new((self.0 & 0x7F) as u8)
    }

    /// EMCY of `node` (0x080 + id).
    pub const fn emcy(node: NodeId) -> CobId {
        CobId(0x080 + node.0 as u16)
    }
    /// SDO server -> client (0x580 + id).
    pub const fn sdo_tx(node: NodeId) -> CobId {
        CobId(0x580 + node.0 as u16)
    }
    /// SDO client -> server (0x600 + id).
    pub const fn sdo_rx(node: NodeId) -> CobId {
        CobId(0x600 + node.0 as u16)
    }
    /// Heartbeat / boot-up of `node` (0x700 + id).
    pub const fn heartbeat(node: NodeId) -> CobId {
        CobId(0x700 + node.0 as u16)
    }
}

impl fmt::Display for CobId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:03X}", self.0)
    }
}

/// An object dictionary index (16 bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Index(pub u16);

/// An object dictionary subindex (8 bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SubIndex(pub u8);

/// One entry of the object dictionary: index and subindex. Written `0x6041:00`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ObjectAddr {
    /// Object index.
    pub index: Index,
    /// Subindex within the object.
    pub sub: SubIndex,
}

impl ObjectAddr {
    /// The entry `index:sub`.
    pub const fn new(index: u16, sub: u8) -> ObjectAddr {
        ObjectAddr {
            index: Index(index),
            sub: SubIndex(sub),
        }
    }

    /// The same object's subindex `sub`.
    pub const fn with_sub(self, sub: u8) -> ObjectAddr {
        ObjectAddr::new(self.index.0, sub)
    }

    /// The three bytes an SDO frame carries after the command byte (index LE, subindex).
    pub const fn to_sdo_bytes(self) -> [u8; 3] {
        let i = self.index.0.to_le_bytes();
        [i[0], i[1], self.sub.0]
    }

    /// Reads bytes 1..=3 of an SDO frame.
    pub const fn from_sdo_bytes(b: [u8; 3]) -> ObjectAddr {
        ObjectAddr::new(u16::from_le_bytes([b[0], b[1]]), b[2])
    }
}

impl fmt::Display for ObjectAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index.0, self.sub.0)
    }
}

impl fmt::Display for Index {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_ids_are_validated() {
        assert_eq!(NodeId::new(0), None);
        assert_eq!(NodeId::new(128), None);
        assert_eq!(NodeId::new(1).map(NodeId::get), Some(1));
        assert_eq!(NodeId::new(127).map(NodeId::get), Some(127));
        assert_eq!(NodeId::try_from(200), Err(InvalidNodeId { raw: 200 }));
    }

    #[test]
    fn cob_ids_split_into_function_and_node() {
        let n5 = NodeId::new(5).unwrap();
        let check = |code: FunctionCode, raw: u16| {
            let id = CobId::of(code, n5).unwrap();
            assert_eq!(id.raw(), raw, "{code:?}");
            assert_eq!(id.node_id(), Some(n5));
            let back = id.function_code().unwrap();
            // 0x080 is shared by SYNC and EMCY; PDO numbers come back with their number.
            assert_eq!(back, code);
        };
        check(FunctionCode::SyncEmcy, 0x085);
        check(FunctionCode::Tpdo(1), 0x185);
        check(FunctionCode::Rpdo(1), 0x205);
        check(FunctionCode::Tpdo(2), 0x285);
        check(FunctionCode::Rpdo(2), 0x305);
        check(FunctionCode::Tpdo(3), 0x385);
        check(FunctionCode::Rpdo(3), 0x405);
        check(FunctionCode::Tpdo(4), 0x485);
        check(FunctionCode::Rpdo(4), 0x505);
        check(FunctionCode::SdoTx, 0x585);
        check(FunctionCode::SdoRx, 0x605);
        check(FunctionCode::Heartbeat, 0x705);
        assert_eq!(CobId::new(0x800), None);
        assert_eq!(CobId::of(FunctionCode::Tpdo(5), n5), None);
        assert_eq!(CobId::new(0x680).unwrap().function_code(), None);
    }

    #[test]
    fn object_addr_sdo_bytes_are_little_endian() {
        let a = ObjectAddr::new(0x6041, 0);
        assert_eq!(a.to_sdo_bytes(), [0x41, 0x60, 0x00]);
        assert_eq!(
            ObjectAddr::from_sdo_bytes([0x18, 0x10, 0x04]),
            ObjectAddr::new(0x1018, 4)
        );
        assert_eq!(ObjectAddr::new(0x1A00, 2).to_string(), "0x1A00:02");
    }
}
