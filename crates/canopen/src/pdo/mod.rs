//! PDOs (CiA 301 7.2.2): communication and mapping parameters, transmission types, bit-exact
//! packing of mapped objects, the rules a device enforces when a master remaps it by SDO
//! ([`check_write`]), the device-side [`PdoEngine`] and the master-side configurator
//! ([`config`]).

pub mod config;
mod engine;

use std::fmt;

pub use crate::message::PdoDirection;
pub use engine::{PdoEngine, RpdoOutcome, SyncOutput};

use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};
use crate::od::comm::{PDO_INVALID, PDO_NO_RTR, RPDO_COMM, RPDO_MAP, TPDO_COMM, TPDO_MAP};
use crate::od::{DataType, ObjectDictionary};
use crate::sdo::AbortCode;

/// Most mapped objects per PDO.
pub const MAX_ENTRIES: usize = 8;

/// One PDO of a device: direction and number 1..=512.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Pdo {
    /// Rx (master -> device) or Tx.
    pub direction: PdoDirection,
    number: u16,
}

impl Pdo {
    /// RPDO `n` (1..=512).
    pub const fn rpdo(n: u16) -> Option<Pdo> {
        Pdo::new(PdoDirection::Rx, n)
    }
    /// TPDO `n` (1..=512).
    pub const fn tpdo(n: u16) -> Option<Pdo> {
        Pdo::new(PdoDirection::Tx, n)
    }
    const fn new(direction: PdoDirection, number: u16) -> Option<Pdo> {
        if number >= 1 && number <= 512 {
            Some(Pdo { direction, number })
        } else {
            None
        }
    }
    /// The PDO number, 1..=512.
    pub const fn number(self) -> u16 {
        self.number
    }
    /// Index of the communication parameter (0x1400.. / 0x1800..).
    pub const fn comm_index(self) -> u16 {
        match self.direction {
            PdoDirection::Rx => RPDO_COMM + self.number - 1,
            PdoDirection::Tx => TPDO_COMM + self.number - 1,
        }
    }
    /// Index of the mapping parameter (0x1600.. / 0x1A00..).
    pub const fn mapping_index(self) -> u16 {
        match self.direction {
            PdoDirection::Rx => RPDO_MAP + self.number - 1,
            PdoDirection::Tx => TPDO_MAP + self.number - 1,
        }
    }
    /// The predefined COB-ID for `node` (PDOs 1..=4 only).
    pub fn default_cob_id(self, node: NodeId) -> Option<CobId> {
        let code = match self.direction {
            PdoDirection::Rx => crate::id::FunctionCode::Rpdo(u8::try_from(self.number).ok()?),
            PdoDirection::Tx => crate::id::FunctionCode::Tpdo(u8::try_from(self.number).ok()?),
        };
        CobId::of(code, node)
    }
    /// The PDO whose communication or mapping parameter lives at `index`.
    pub fn of_index(index: u16) -> Option<(Pdo, ParamKind)> {
        let (dir, kind, base) = match index {
            0x1400..=0x15FF => (PdoDirection::Rx, ParamKind::Communication, RPDO_COMM),
            0x1600..=0x17FF => (PdoDirection::Rx, ParamKind::Mapping, RPDO_MAP),
            0x1800..=0x19FF => (PdoDirection::Tx, ParamKind::Communication, TPDO_COMM),
            0x1A00..=0x1BFF => (PdoDirection::Tx, ParamKind::Mapping, TPDO_MAP),
            _ => return None,
        };
        Some((Pdo::new(dir, index - base + 1)?, kind))
    }
}

impl fmt::Display for Pdo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = match self.direction {
            PdoDirection::Rx => "RPDO",
            PdoDirection::Tx => "TPDO",
        };
        write!(f, "{d}{}", self.number)
    }
}

/// Which parameter object of a PDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ParamKind {
    /// 0x1400.. / 0x1800..
    Communication,
    /// 0x1600.. / 0x1A00..
    Mapping,
}

/// When a PDO is sent (TPDO) or acted upon (RPDO): sub 2 of the communication parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransmissionType {
    /// 0: on SYNC, when the data changed (TPDO); applied at SYNC (RPDO).
    SyncAcyclic,
    /// 1..=240: every n-th SYNC (TPDO); applied at SYNC (RPDO).
    SyncCyclic(u8),
    /// 252: sampled at SYNC, sent on remote request (refused by this crate's devices).
    SyncRtr,
    /// 253: sent on remote request (refused by this crate's devices).
    EventRtr,
    /// 254: event-driven, manufacturer-specific events.
    EventManufacturer,
    /// 255: event-driven, device-profile events (change of a mapped value, event timer).
    EventProfile,
}

impl TransmissionType {
    /// The sub 2 byte.
    pub const fn code(self) -> u8 {
        match self {
            TransmissionType::SyncAcyclic => 0,
            TransmissionType::SyncCyclic(n) => n,
            TransmissionType::SyncRtr => 252,
            TransmissionType::EventRtr => 253,
            TransmissionType::EventManufacturer => 254,
            TransmissionType::EventProfile => 255,
        }
    }
    /// The type for a sub 2 byte; 241..=251 are reserved.
    pub const fn from_code(code: u8) -> Option<TransmissionType> {
        Some(match code {
            0 => TransmissionType::SyncAcyclic,
            1..=240 => TransmissionType::SyncCyclic(code),
            252 => TransmissionType::SyncRtr,
            253 => TransmissionType::EventRtr,
            254 => TransmissionType::EventManufacturer,
            255 => TransmissionType::EventProfile,
            _ => return None,
        })
    }
    /// Synchronous (tied to SYNC).
    pub const fn is_synchronous(self) -> bool {
        matches!(
            self,
            TransmissionType::SyncAcyclic
                | TransmissionType::SyncCyclic(_)
                | TransmissionType::SyncRtr
        )
    }
    /// Event-driven (254 / 255).
    pub const fn is_event_driven(self) -> bool {
        matches!(
            self,
            TransmissionType::EventManufacturer | TransmissionType::EventProfile
        )
    }
}

/// Sub 1 of a PDO communication parameter: identifier, the valid bit and the RTR bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PdoCobId {
    /// The 11-bit identifier.
    pub id: CobId,
    /// Bit 31 clear: the PDO exists.
    pub valid: bool,
    /// Bit 30 set: no remote request (RTR) is answered on this PDO (CiA 301 7.5.2.35). It
    /// matters for TPDOs only; for RPDOs the bit is reserved.
    pub no_rtr: bool,
}

impl PdoCobId {
    /// The entry this crate writes for `pdo` with identifier `id`: TPDOs say "no RTR" (bit
    /// 30), since no device here answers remote frames (the SocketCAN transport drops
    /// them, and transmission types 252 and 253 are refused); RPDOs leave the reserved bit
    /// clear.
    pub const fn for_pdo(pdo: Pdo, id: CobId, valid: bool) -> PdoCobId {
        PdoCobId {
            id,
            valid,
            no_rtr: matches!(pdo.direction, PdoDirection::Tx),
        }
    }
    /// The u32 of sub 1: bit 31 set = not valid, bit 30 set = no RTR allowed, bit 29 clear
    /// = 11-bit identifier.
    pub const fn to_u32(self) -> u32 {
        let mut v = self.id.raw() as u32;
        if !self.valid {
            v |= PDO_INVALID;
        }
        if self.no_rtr {
            v |= PDO_NO_RTR;
        }
        v
    }
    /// Parses sub 1; 29-bit identifiers (bit 29) are not supported.
    pub fn from_u32(v: u32) -> Option<PdoCobId> {
        if v & 0x2000_0000 != 0 {
            return None;
        }
        let id = CobId::new(u16::try_from(v & 0x1FFF_FFFF).ok()?)?;
        Some(PdoCobId {
            id,
            valid: v & PDO_INVALID == 0,
            no_rtr: v & PDO_NO_RTR != 0,
        })
    }
}

/// One mapping entry `0xIIIISSLL`: object index, subindex, length in bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MappingEntry {
    /// Mapped object.
    pub addr: ObjectAddr,
    /// Length in bits (1..=64).
    pub bits: u8,
}

impl MappingEntry {
    /// Maps `addr` with `bits` bits.
    pub const fn new(addr: ObjectAddr, bits: u8) -> MappingEntry {
        MappingEntry { addr, bits }
    }
    /// The u32 stored in the mapping parameter.
    pub const fn to_u32(self) -> u32 {
        ((self.addr.index.0 as u32) << 16) | ((self.addr.sub.0 as u32) << 8) | self.bits as u32
    }
    /// Parses a mapping parameter entry.
    pub const fn from_u32(v: u32) -> MappingEntry {
        MappingEntry {
            addr: ObjectAddr::new((v >> 16) as u16, (v >> 8) as u8),
            bits: v as u8,
        }
    }
    /// Dummy entries (index 0x0001..=0x0007) reserve space without an object.
    pub const fn is_dummy(self) -> bool {
        self.addr.index.0 >= 1 && self.addr.index.0 <= 7
    }
}

impl fmt::Display for MappingEntry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:08X}", self.to_u32())
    }
}

/// A PDO-level failure. Names the PDO or entry at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PdoError {
    /// More than 64 bits or 8 entries: the mapping cannot fit one classic CAN frame.
    #[error("mapping of {bits} bits in {entries} entries exceeds 64 bits / 8 entries")]
    TooLong {
        /// Sum of the entry lengths, bits.
        bits: u32,
        /// Number of entries.
        entries: usize,
    },
    /// An entry with length 0 (the mapping would carry nothing for it).
    #[error("mapping entry {entry} has length 0")]
    ZeroLength {
        /// The first zero-length entry, as `0xIIIISSLL`.
        entry: MappingEntry,
    },
    /// A received RPDO frame shorter than its mapping (CiA 301 says: do not apply it; the
    /// device answers with EMCY 0x8210).
    #[error("frame {frame} is shorter than the {bits}-bit mapping of {pdo}")]
    FrameTooShort {
        /// The RPDO whose COB-ID the frame carries.
        pdo: Pdo,
        /// The frame as received.
        frame: CanFrame,
        /// Bits the mapping needs (the frame has fewer than `bits / 8` bytes, rounded up).
        bits: u32,
    },
    /// [`PdoMapping::pack`] was given a different number of values than the mapping has
    /// entries.
    #[error("mapping has {expected} entries, {got} values given")]
    ValueCount {
        /// Entries in the mapping.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A value given to [`PdoMapping::pack`] has bits set above its entry's length.
    #[error("value {value:#x} does not fit the {bits} bits of {entry}")]
    ValueTooWide {
        /// The entry it was packed for.
        entry: MappingEntry,
        /// The entry's length, bits.
        bits: u8,
        /// The raw value (an object's value as its unsigned bit pattern).
        value: u64,
    },
    /// The dictionary's communication or mapping parameter of the PDO is missing, has the
    /// wrong type, or describes an invalid mapping.
    #[error("{pdo}: {what}")]
    BadParameter {
        /// The PDO whose parameters were read.
        pdo: Pdo,
        /// The dictionary's or mapping's own error, as text (it names the object).
        what: String,
    },
}

/// The mapped objects of one PDO, in frame order (first entry in the lowest bits).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PdoMapping {
    entries: Vec<MappingEntry>,
}

impl PdoMapping {
    /// A mapping of at most 8 entries and 64 bits, none of length 0.
    pub fn new(entries: Vec<MappingEntry>) -> Result<PdoMapping, PdoError> {
        if let Some(&entry) = entries.iter().find(|e| e.bits == 0) {
            return Err(PdoError::ZeroLength { entry });
        }
        let bits: u32 = entries.iter().map(|e| u32::from(e.bits)).sum();
        if bits > 64 || entries.len() > MAX_ENTRIES {
            return Err(PdoError::TooLong {
                bits,
                entries: entries.len(),
            });
        }
        Ok(PdoMapping { entries })
    }

    /// The entries.
    pub fn entries(&self) -> &[MappingEntry] {
        &self.entries
    }

    /// Total mapped bits.
    pub fn bits(&self) -> u32 {
        self.entries.iter().map(|e| u32::from(e.bits)).sum()
    }

    /// Frame length in bytes.
    pub fn len_bytes(&self) -> usize {
        self.bits().div_ceil(8) as usize
    }

    /// Packs raw field values (one per entry, in entry order, low bits used) into the
    /// payload bytes, little-endian bit order as CiA 301 prescribes.
    pub fn pack(&self, values: &[u64]) -> Result<([u8; 8], usize), PdoError> {
        if values.len() != self.entries.len() {
            return Err(PdoError::ValueCount {
                expected: self.entries.len(),
                got: values.len(),
            });
        }
        let mut acc: u128 = 0;
        let mut off = 0u32;
        for (e, &v) in self.entries.iter().zip(values) {
            let mask = mask(e.bits);
            if v & !mask != 0 {
                return Err(PdoError::ValueTooWide {
                    entry: *e,
                    bits: e.bits,
                    value: v,
                });
            }
            acc |= u128::from(v) << off;
            off += u32::from(e.bits);
        }
        let bytes = acc.to_le_bytes();
        let mut out = [0u8; 8];
        out.copy_from_slice(&bytes[..8]);
        Ok((out, self.len_bytes()))
    }

    /// Unpacks the raw field values from a payload at least as long as the mapping.
    /// Longer payloads are accepted (trailing bytes ignored), as CiA 301 allows.
    pub fn unpack(&self, data: &[u8]) -> Option<Vec<u64>> {
        let mut out = vec![0u64; self.entries.len()];
        self.unpack_into(data, &mut out)?;
        Some(out)
    }

    /// [`PdoMapping::unpack`] without allocating (for the master's control loop): writes
    /// one value per entry into `out` and returns how many, `None` if the payload is short
    /// or `out` has fewer slots than the mapping has entries.
    pub fn unpack_into(&self, data: &[u8], out: &mut [u64]) -> Option<usize> {
        if data.len() < self.len_bytes() || out.len() < self.entries.len() {
            return None;
        }
        let mut buf = [0u8; 16];
        let n = data.len().min(8);
        buf[..n].copy_from_slice(&data[..n]);
        let acc = u128::from_le_bytes(buf);
        let mut off = 0u32;
        for (e, slot) in self.entries.iter().zip(out.iter_mut()) {
            *slot = ((acc >> off) as u64) & mask(e.bits);
            off += u32::from(e.bits);
        }
        Some(self.entries.len())
    }

    /// Reads the mapping parameter of `pdo` from a dictionary.
    pub fn from_od(od: &ObjectDictionary, pdo: Pdo) -> Result<PdoMapping, PdoError> {
        let idx = pdo.mapping_index();
        let bad = |what: String| PdoError::BadParameter { pdo, what };
        let n = od
            .get::<u8>(ObjectAddr::new(idx, 0))
            .map_err(|e| bad(e.to_string()))?;
        let entries = (1..=n)
            .map(|s| {
                od.get::<u32>(ObjectAddr::new(idx, s))
                    .map(MappingEntry::from_u32)
                    .map_err(|e| bad(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        PdoMapping::new(entries).map_err(|e| bad(e.to_string()))
    }
}

fn mask(bits: u8) -> u64 {
    if bits >= 64 {
        u64::MAX
    } else {
        (1u64 << bits) - 1
    }
}

/// Sign-extends the low `bits` bits of `raw` (a signed field from [`PdoMapping::unpack`]).
pub fn sign_extend(raw: u64, bits: u8) -> i64 {
    if bits == 0 || bits >= 64 {
        return raw as i64;
    }
    let shift = 64 - u32::from(bits);
    ((raw << shift) as i64) >> shift
}

/// The data type `entry` must have for its length to be right, `None` if no integer type
/// has that length (booleans may be mapped as 1 or 8 bits).
fn length_fits(dt: DataType, bits: u8) -> bool {
    match dt {
        DataType::Boolean => bits == 1 || bits == 8,
        _ => dt.size().is_some_and(|s| s * 8 == usize::from(bits)),
    }
}

fn pdo_valid(od: &ObjectDictionary, pdo: Pdo) -> bool {
    od.get::<u32>(ObjectAddr::new(pdo.comm_index(), 1))
        .is_ok_and(|v| v & PDO_INVALID == 0)
}

/// Checks one mapping entry against the dictionary (for mapping writes and enabling).
fn check_entry(od: &ObjectDictionary, pdo: Pdo, entry: MappingEntry) -> Result<(), AbortCode> {
    if entry.is_dummy() {
        return if entry.bits > 0 {
            Ok(())
        } else {
            Err(AbortCode::ParameterIncompatible)
        };
    }
    let e = od.entry(entry.addr).map_err(|_| AbortCode::NoObject)?;
    let direction_ok = match pdo.direction {
        PdoDirection::Rx => e.access.writable(),
        PdoDirection::Tx => e.access.readable(),
    };
    if !e.pdo_mappable || !direction_ok {
        return Err(AbortCode::NotMappable);
    }
    if !length_fits(e.data_type(), entry.bits) {
        return Err(AbortCode::ParameterIncompatible);
    }
    Ok(())
}

/// The remapping rules a device applies to an SDO write of `data` into `addr` before
/// storing it (CiA 301 7.5.2.35..7.5.2.38): mappings change only while the PDO is disabled
/// (bit 31) and sub 0 is 0 (else 0x06010000); entries must exist (0x06020000), be mappable
/// in that direction (0x06040041) and have their object's length (0x06040043); sub 0 = N
/// checks the N entries and 64 bits (0x06040042); a valid PDO keeps its identifier
/// (0x06090030); reserved transmission types are refused (0x06090030). Remote requests are
/// not served, so a valid TPDO COB-ID with bit 30 clear ("RTR allowed") and the RTR
/// transmission types 252 and 253 are refused (0x06090030). Writes outside the PDO parameters pass.
pub fn check_write(od: &ObjectDictionary, addr: ObjectAddr, data: &[u8]) -> Result<(), AbortCode> {
    let Some((pdo, kind)) = Pdo::of_index(addr.index.0) else {
        return Ok(());
    };
    let valid = pdo_valid(od, pdo);
    let u32_of = |d: &[u8]| -> Result<u32, AbortCode> {
        d.try_into()
            .map(u32::from_le_bytes)
            .map_err(|_| AbortCode::LengthMismatch)
    };
    match (kind, addr.sub.0) {
        (ParamKind::Communication, 1) => {
            let new = u32_of(data)?;
            let parsed = PdoCobId::from_u32(new).ok_or(AbortCode::InvalidValue)?;
            // A valid TPDO must say "no RTR": these devices answer no remote request.
            if pdo.direction == PdoDirection::Tx && parsed.valid && !parsed.no_rtr {
                return Err(AbortCode::InvalidValue);
            }
            let old = od.get::<u32>(addr).ok().and_then(PdoCobId::from_u32);
            if valid && parsed.valid && old.is_some_and(|o| o.id != parsed.id) {
                return Err(AbortCode::InvalidValue);
            }
            if parsed.valid && !valid {
                // Enabling: the mapping must hold up.
                let mapping =
                    PdoMapping::from_od(od, pdo).map_err(|_| AbortCode::PdoLengthExceeded)?;
                for &e in mapping.entries() {
                    check_entry(od, pdo, e)?;
                }
            }
            Ok(())
        }
        (ParamKind::Communication, 2) => {
            let [t] = data else {
                return Err(AbortCode::LengthMismatch);
            };
            match TransmissionType::from_code(*t) {
                None => Err(AbortCode::InvalidValue),
                Some(TransmissionType::SyncRtr | TransmissionType::EventRtr) => {
                    Err(AbortCode::InvalidValue)
                }
                Some(_) => Ok(()),
            }
        }
        (ParamKind::Communication, 3) if valid && pdo.direction == PdoDirection::Tx => {
            Err(AbortCode::InvalidValue)
        }
        (ParamKind::Communication, _) => Ok(()),
        (ParamKind::Mapping, 0) => {
            if valid {
                return Err(AbortCode::UnsupportedAccess);
            }
            let [n] = data else {
                return Err(AbortCode::LengthMismatch);
            };
            if usize::from(*n) > MAX_ENTRIES {
                return Err(AbortCode::PdoLengthExceeded);
            }
            let mut bits = 0u32;
            for s in 1..=*n {
                let raw = od
                    .get::<u32>(ObjectAddr::new(addr.index.0, s))
                    .map_err(|_| AbortCode::NoSubIndex)?;
                let e = MappingEntry::from_u32(raw);
                check_entry(od, pdo, e)?;
                bits += u32::from(e.bits);
            }
            if bits > 64 {
                return Err(AbortCode::PdoLengthExceeded);
            }
            Ok(())
        }
        (ParamKind::Mapping, _) => {
            let count = od.get::<u8>(ObjectAddr::new(addr.index.0, 0)).unwrap_or(0);
            if valid || count != 0 {
                return Err(AbortCode::UnsupportedAccess);
            }
            let e = MappingEntry::from_u32(u32_of(data)?);
            if e.to_u32() == 0 {
                return Ok(());
            }
            check_entry(od, pdo, e)
        }
    }
}

#[cfg(test)]
mod tests;
