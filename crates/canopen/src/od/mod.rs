//! The object dictionary: typed entries with access rights, PDO-mappable flags and value
//! limits; the [`ObjectAccess`] view an SDO server works through; the standard
//! communication objects ([`comm`]) and CiA 306 EDS files ([`eds`]).

pub mod comm;
pub mod eds;
mod value;

use std::collections::BTreeMap;
use std::fmt;

pub use value::{DataType, Primitive, Value};

use crate::id::ObjectAddr;
use crate::sdo::AbortCode;

/// Who may read and write an entry over the bus (SDO). Local (application) writes through
/// [`ObjectDictionary::set`] ignore it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// Read only: the device changes it, the bus reads it (e.g. statusword).
    Ro,
    /// Write only.
    Wo,
    /// Read and write.
    Rw,
    /// Constant: read only and never changes.
    Const,
}

impl Access {
    /// Readable over SDO.
    pub const fn readable(self) -> bool {
        !matches!(self, Access::Wo)
    }
    /// Writable over SDO.
    pub const fn writable(self) -> bool {
        matches!(self, Access::Wo | Access::Rw)
    }
    /// The EDS `AccessType` keyword.
    pub const fn eds_keyword(self) -> &'static str {
        match self {
            Access::Ro => "ro",
            Access::Wo => "wo",
            Access::Rw => "rw",
            Access::Const => "const",
        }
    }
}

/// One entry (index + subindex) of the dictionary.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Human-readable name (the EDS `ParameterName`).
    pub name: String,
    /// Current value; its variant fixes the data type.
    pub value: Value,
    /// Value after reset (the EDS `DefaultValue`).
    pub default: Value,
    /// Bus access rights.
    pub access: Access,
    /// May be mapped into a PDO.
    pub pdo_mappable: bool,
    /// Smallest value an SDO write may set (numeric types only).
    pub low: Option<i128>,
    /// Largest value an SDO write may set (numeric types only).
    pub high: Option<i128>,
    /// For a default that depends on the node id (COB-IDs): the default minus the node id,
    /// so an EDS can say `$NODEID+0x180` instead of one node's number.
    pub node_base: Option<u32>,
}

impl Entry {
    /// A read-write, unmapped entry holding `value` (also its default).
    pub fn new(name: impl Into<String>, value: Value) -> Entry {
        Entry {
            name: name.into(),
            default: value.clone(),
            value,
            access: Access::Rw,
            pdo_mappable: false,
            low: None,
            high: None,
            node_base: None,
        }
    }

    /// Sets the access rights.
    pub fn access(mut self, access: Access) -> Entry {
        self.access = access;
        self
    }
    /// Read only.
    pub fn ro(self) -> Entry {
        self.access(Access::Ro)
    }
    /// Write only.
    pub fn wo(self) -> Entry {
        self.access(Access::Wo)
    }
    /// Constant.
    pub fn constant(self) -> Entry {
        self.access(Access::Const)
    }
    /// May be mapped into PDOs.
    pub fn mappable(mut self) -> Entry {
        self.pdo_mappable = true;
        self
    }
    /// SDO writes outside `low..=high` are refused with 0x06090032 / 0x06090031.
    pub fn limits(mut self, low: i128, high: i128) -> Entry {
        self.low = Some(low);
        self.high = Some(high);
        self
    }
    /// Marks the default as `base + node id` (see [`Entry::node_base`]).
    pub fn node_relative(mut self, base: u32) -> Entry {
        self.node_base = Some(base);
        self
    }
    /// The data type (from the value).
    pub fn data_type(&self) -> DataType {
        self.value.data_type()
    }
}

/// How an object groups its entries (the EDS `ObjectType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    /// A single value at subindex 0 (0x7).
    Var,
    /// Sub 0 = count, subs 1.. of one type (0x8).
    Array,
    /// Sub 0 = highest subindex, subs of mixed types (0x9).
    Record,
}

impl ObjectKind {
    /// The EDS `ObjectType` code.
    pub const fn code(self) -> u8 {
        match self {
            ObjectKind::Var => 0x7,
            ObjectKind::Array => 0x8,
            ObjectKind::Record => 0x9,
        }
    }
}

/// One object (index) of the dictionary.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Object name (the EDS `ParameterName` of the object).
    pub name: String,
    /// Var, array or record.
    pub kind: ObjectKind,
    /// Entries by subindex.
    pub entries: BTreeMap<u8, Entry>,
}

impl Object {
    /// A single-value object; the entry lives at subindex 0 and takes the object's name.
    pub fn var(entry: Entry) -> Object {
        Object {
            name: entry.name.clone(),
            kind: ObjectKind::Var,
            entries: BTreeMap::from([(0, entry)]),
        }
    }

    /// A record (or array) with `subs` at subindex 1.. in order. Sub 0 ("Highest sub-index
    /// supported") is added as a read-only U8 holding the count.
    pub fn record(name: impl Into<String>, kind: ObjectKind, subs: Vec<Entry>) -> Object {
        let count = u8::try_from(subs.len()).unwrap_or(u8::MAX);
        let mut entries = BTreeMap::new();
        entries.insert(
            0,
            Entry::new("Highest sub-index supported", Value::U8(count)).ro(),
        );
        for (i, e) in (1..=u8::MAX).zip(subs) {
            entries.insert(i, e);
        }
        Object {
            name: name.into(),
            kind,
            entries,
        }
    }
}

impl Object {
    /// A record (or array) with entries at the given subindices (gaps allowed, as in PDO
    /// communication parameters). Sub 0 is added as a read-only U8 holding the highest
    /// subindex.
    pub fn record_at(name: impl Into<String>, kind: ObjectKind, subs: Vec<(u8, Entry)>) -> Object {
        let highest = subs.iter().map(|(s, _)| *s).max().unwrap_or(0);
        let mut entries = BTreeMap::new();
        entries.insert(
            0,
            Entry::new("Highest sub-index supported", Value::U8(highest)).ro(),
        );
        for (s, e) in subs.into_iter().filter(|(s, _)| *s != 0) {
            entries.insert(s, e);
        }
        Object {
            name: name.into(),
            kind,
            entries,
        }
    }
}

/// A local access to the dictionary failed. Names the entry.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OdError {
    /// No object at that index.
    #[error("object {addr} does not exist")]
    NoObject {
        /// The address asked for (its index is the one missing).
        addr: ObjectAddr,
    },
    /// The object has no such subindex.
    #[error("object {addr}: subindex does not exist")]
    NoSubIndex {
        /// The address asked for: the index exists, its subindex does not.
        addr: ObjectAddr,
    },
    /// The value has another type than the entry.
    #[error("object {addr} holds {expected:?}, not {got:?}")]
    TypeMismatch {
        /// The entry accessed.
        addr: ObjectAddr,
        /// The type the entry was declared with.
        expected: DataType,
        /// The type of the value written, or of the Rust type a typed read asked for.
        got: DataType,
    },
}

impl OdError {
    /// The SDO abort code for this error.
    pub fn abort_code(&self) -> AbortCode {
        match self {
            OdError::NoObject { .. } => AbortCode::NoObject,
            OdError::NoSubIndex { .. } => AbortCode::NoSubIndex,
            OdError::TypeMismatch { .. } => AbortCode::LengthMismatch,
        }
    }
}

/// What an SDO server needs from a device: read and write entries by address, answering
/// with the abort code CiA 301 prescribes. A device adds its own rules (PDO remapping,
/// state checks) by wrapping the dictionary in its own implementation.
pub trait ObjectAccess {
    /// Bytes of `addr` for an SDO upload.
    fn read(&mut self, addr: ObjectAddr) -> Result<Vec<u8>, AbortCode>;
    /// Stores an SDO download into `addr`.
    fn write(&mut self, addr: ObjectAddr, data: &[u8]) -> Result<(), AbortCode>;
    /// Size of a fixed-size entry, used when an expedited download does not indicate its
    /// size (all four bytes arrive and the entry's size says how many count).
    fn fixed_size(&self, addr: ObjectAddr) -> Option<usize> {
        let _ = addr;
        None
    }
}

/// The dictionary of one node: objects by index.
///
/// Stored as a vector sorted by index and searched by bisection: a device reads and writes
/// its process data every cycle, so lookups dominate (a simulated arm does thousands per
/// cycle), while objects are only added when the dictionary is built.
#[derive(Clone, Default, PartialEq)]
pub struct ObjectDictionary {
    /// Strictly ascending by index.
    objects: Vec<(u16, Object)>,
}

/// Shows the objects as a map by index (as the dictionary printed when it was one).
impl fmt::Debug for ObjectDictionary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        struct ByIndex<'a>(&'a ObjectDictionary);
        impl fmt::Debug for ByIndex<'_> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.debug_map().entries(self.0.objects()).finish()
            }
        }
        f.debug_struct("ObjectDictionary")
            .field("objects", &ByIndex(self))
            .finish()
    }
}

impl ObjectDictionary {
    /// An empty dictionary.
    pub fn new() -> ObjectDictionary {
        ObjectDictionary::default()
    }

    /// Where the object at `index` is (`Ok`) or would go (`Err`) in `objects`.
    fn position(&self, index: u16) -> Result<usize, usize> {
        self.objects.binary_search_by_key(&index, |(i, _)| *i)
    }

    /// Adds (or replaces) the object at `index`, returning the previous one.
    pub fn insert(&mut self, index: u16, object: Object) -> Option<Object> {
        match self.position(index) {
            Ok(at) => Some(std::mem::replace(&mut self.objects[at].1, object)),
            Err(at) => {
                self.objects.insert(at, (index, object));
                None
            }
        }
    }

    /// The object at `index`.
    pub fn object(&self, index: u16) -> Option<&Object> {
        self.position(index).ok().map(|at| &self.objects[at].1)
    }

    /// Every object, by ascending index.
    pub fn objects(&self) -> impl Iterator<Item = (u16, &Object)> {
        self.objects.iter().map(|(i, o)| (*i, o))
    }

    /// The entry at `addr`.
    pub fn entry(&self, addr: ObjectAddr) -> Result<&Entry, OdError> {
        self.object(addr.index.0)
            .ok_or(OdError::NoObject { addr })?
            .entries
            .get(&addr.sub.0)
            .ok_or(OdError::NoSubIndex { addr })
    }

    /// The entry at `addr`, to change (the crate's PDO engine writes mapped values with one
    /// lookup; a value stored here must keep the entry's type).
    pub(crate) fn entry_mut(&mut self, addr: ObjectAddr) -> Result<&mut Entry, OdError> {
        let at = self
            .position(addr.index.0)
            .map_err(|_| OdError::NoObject { addr })?;
        self.objects[at]
            .1
            .entries
            .get_mut(&addr.sub.0)
            .ok_or(OdError::NoSubIndex { addr })
    }

    /// The current value at `addr`.
    pub fn value(&self, addr: ObjectAddr) -> Result<&Value, OdError> {
        self.entry(addr).map(|e| &e.value)
    }

    /// The current value at `addr` as a Rust integer of exactly the entry's type.
    pub fn get<T: Primitive>(&self, addr: ObjectAddr) -> Result<T, OdError> {
        let v = self.value(addr)?;
        T::from_value(v).ok_or(OdError::TypeMismatch {
            addr,
            expected: v.data_type(),
            got: T::TYPE,
        })
    }

    /// Application-side write (ignores access rights and limits: the device itself sets
    /// read-only values such as the statusword). The type must match.
    pub fn set(&mut self, addr: ObjectAddr, value: Value) -> Result<(), OdError> {
        let e = self.entry_mut(addr)?;
        let expected = e.data_type();
        if value.data_type() != expected {
            return Err(OdError::TypeMismatch {
                addr,
                expected,
                got: value.data_type(),
            });
        }
        e.value = value;
        Ok(())
    }

    /// Typed form of [`ObjectDictionary::set`].
    pub fn put<T: Primitive>(&mut self, addr: ObjectAddr, v: T) -> Result<(), OdError> {
        self.set(addr, v.into_value())
    }

    /// Every entry back to its default value, for the objects whose index is in `range`
    /// (NMT reset communication: 0x1000..=0x1FFF; reset node: everything).
    pub fn reset(&mut self, range: std::ops::RangeInclusive<u16>) {
        let (first, last) = (*range.start(), *range.end());
        let from = self.objects.partition_point(|(i, _)| *i < first);
        let to = self.objects.partition_point(|(i, _)| *i <= last);
        for (_, o) in self.objects.get_mut(from..to).unwrap_or_default() {
            for e in o.entries.values_mut() {
                e.value = e.default.clone();
            }
        }
    }

    /// SDO-side read: checks existence and access rights.
    pub fn sdo_read(&self, addr: ObjectAddr) -> Result<Vec<u8>, AbortCode> {
        let e = self.entry(addr).map_err(|e| e.abort_code())?;
        if !e.access.readable() {
            return Err(AbortCode::WriteOnly);
        }
        Ok(e.value.to_bytes())
    }

    /// SDO-side write: checks existence, access rights, length, type and limits.
    pub fn sdo_write(&mut self, addr: ObjectAddr, data: &[u8]) -> Result<(), AbortCode> {
        let e = self.entry_mut(addr).map_err(|e| e.abort_code())?;
        if !e.access.writable() {
            return Err(AbortCode::ReadOnly);
        }
        let v = Value::from_bytes(e.data_type(), data)?;
        if let Some(x) = v.as_i128() {
            if e.high.is_some_and(|h| x > h) {
                return Err(AbortCode::ValueTooHigh);
            }
            if e.low.is_some_and(|l| x < l) {
                return Err(AbortCode::ValueTooLow);
            }
        }
        e.value = v;
        Ok(())
    }
}

impl ObjectAccess for ObjectDictionary {
    fn read(&mut self, addr: ObjectAddr) -> Result<Vec<u8>, AbortCode> {
        self.sdo_read(addr)
    }
    fn write(&mut self, addr: ObjectAddr, data: &[u8]) -> Result<(), AbortCode> {
        self.sdo_write(addr, data)
    }
    fn fixed_size(&self, addr: ObjectAddr) -> Option<usize> {
        self.entry(addr).ok().and_then(|e| e.data_type().size())
    }
}

impl fmt::Display for ObjectDictionary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, o) in self.objects() {
            for (s, e) in &o.entries {
                writeln!(
                    f,
                    "{} {:<40} {:?} {} = {}",
                    ObjectAddr::new(i, *s),
                    e.name,
                    e.data_type(),
                    e.access.eds_keyword(),
                    e.value
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn od() -> ObjectDictionary {
        let mut od = ObjectDictionary::new();
        od.insert(
            0x6041,
            Object::var(Entry::new("Statusword", Value::U16(0)).ro().mappable()),
        );
        od.insert(
            0x6060,
            Object::var(Entry::new("Modes of operation", Value::I8(0)).limits(-1, 10)),
        );
        od.insert(
            0x2000,
            Object::var(Entry::new("Secret", Value::U32(7)).wo()),
        );
        od
    }

    #[test]
    fn sdo_access_follows_rights_types_and_limits() {
        let mut od = od();
        let sw = ObjectAddr::new(0x6041, 0);
        let mode = ObjectAddr::new(0x6060, 0);
        assert_eq!(od.sdo_write(sw, &[0, 0]), Err(AbortCode::ReadOnly));
        assert_eq!(
            od.sdo_read(ObjectAddr::new(0x2000, 0)),
            Err(AbortCode::WriteOnly)
        );
        assert_eq!(
            od.sdo_read(ObjectAddr::new(0x1234, 0)),
            Err(AbortCode::NoObject)
        );
        assert_eq!(od.sdo_read(sw.with_sub(1)), Err(AbortCode::NoSubIndex));
        assert_eq!(od.sdo_write(mode, &[8, 0]), Err(AbortCode::LengthMismatch));
        assert_eq!(od.sdo_write(mode, &[11]), Err(AbortCode::ValueTooHigh));
        assert_eq!(od.sdo_write(mode, &[0xFE]), Err(AbortCode::ValueTooLow));
        od.sdo_write(mode, &[8]).unwrap();
        assert_eq!(od.get::<i8>(mode), Ok(8));
        // The device itself may set read-only entries.
        od.put(sw, 0x0637u16).unwrap();
        assert_eq!(od.sdo_read(sw), Ok(vec![0x37, 0x06]));
        assert_eq!(
            od.put(sw, 1u32),
            Err(OdError::TypeMismatch {
                addr: sw,
                expected: DataType::U16,
                got: DataType::U32
            })
        );
        assert_eq!(
            od.get::<u32>(sw).unwrap_err().to_string(),
            "object 0x6041:00 holds U16, not U32"
        );
        od.reset(0x6000..=0x6FFF);
        assert_eq!(od.get::<u16>(sw), Ok(0));
        assert_eq!(od.get::<i8>(mode), Ok(0));
    }

    #[test]
    fn records_get_a_sub0_count() {
        let o = Object::record(
            "Identity",
            ObjectKind::Record,
            vec![
                Entry::new("Vendor-ID", Value::U32(1)).ro(),
                Entry::new("Product code", Value::U32(2)).ro(),
            ],
        );
        assert_eq!(o.entries[&0].value, Value::U8(2));
        assert_eq!(o.entries[&2].name, "Product code");
    }

    #[test]
    fn objects_stay_sorted_insert_replaces_and_reset_covers_its_range() {
        let mut od = ObjectDictionary::new();
        for i in [0x6041u16, 0x1000, 0x2000, 0x1018] {
            let o = Object::var(Entry::new(format!("o{i:04X}"), Value::U16(i)));
            assert!(od.insert(i, o).is_none());
        }
        let before = od.insert(0x2000, Object::var(Entry::new("new", Value::U16(1))));
        assert_eq!(before.map(|o| o.name), Some("o2000".to_string()));
        let order: Vec<u16> = od.objects().map(|(i, _)| i).collect();
        assert_eq!(order, [0x1000, 0x1018, 0x2000, 0x6041]);
        assert_eq!(od.object(0x2000).map(|o| o.name.as_str()), Some("new"));
        assert_eq!(od.get::<u16>(ObjectAddr::new(0x1018, 0)), Ok(0x1018));
        for (i, addr) in [0x0FFF, 0x1001, 0x6042, 0xFFFF]
            .into_iter()
            .map(|i| (i, ObjectAddr::new(i, 0)))
        {
            assert_eq!(od.entry(addr), Err(OdError::NoObject { addr }), "{i:#x}");
        }
        let sub = ObjectAddr::new(0x1018, 1);
        assert_eq!(od.put(sub, 0u16), Err(OdError::NoSubIndex { addr: sub }));
        for i in &order {
            od.put(ObjectAddr::new(*i, 0), 0xFFFFu16).unwrap();
        }
        // Both ends of the range are reset, nothing outside it.
        od.reset(0x1018..=0x2000);
        let values: Vec<u16> = order
            .iter()
            .map(|i| od.get::<u16>(ObjectAddr::new(*i, 0)).unwrap())
            .collect();
        assert_eq!(values, [0xFFFF, 0x1018, 1, 0xFFFF]);
        // Debug shows the objects as a map by index.
        let text = format!("{od:?}");
        assert!(
            text.starts_with("ObjectDictionary { objects: {4096: Object { name: \"o1000\""),
            "{text}"
        );
    }
}
