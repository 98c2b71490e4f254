//! CiA 306 electronic data sheets: writing the EDS of a node's dictionary, so standard
//! CANopen tools can load it, and reading one back (for tests and for configuring a master
//! from a vendor's file).
//!
//! Layout written: `[FileInfo]`, `[DeviceInfo]`, `[DummyUsage]`, `[Comments]`, then the
//! three object lists `[MandatoryObjects]` (0x1000, 0x1001, 0x1018), `[OptionalObjects]`
//! (the rest of 0x1000..=0x1FFF and 0x6000..=0xFFFF) and `[ManufacturerObjects]`
//! (0x2000..=0x5FFF), each followed by its objects' sections: `[1018]` with
//! `ParameterName`, `ObjectType`, `SubNumber`, then `[1018sub0]`.. with `ParameterName`,
//! `ObjectType`, `DataType`, `AccessType`, `DefaultValue`, `PDOMapping` (and
//! `LowLimit` / `HighLimit`); a VAR carries those keys in its own section.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::{Access, DataType, Entry, Object, ObjectDictionary, ObjectKind, Value};
use crate::id::NodeId;

/// The file and device description around the dictionary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdsInfo {
    /// `FileName`.
    pub file_name: String,
    /// `FileVersion`.
    pub file_version: u8,
    /// `FileRevision`.
    pub file_revision: u8,
    /// `Description`.
    pub description: String,
    /// `CreatedBy`.
    pub created_by: String,
    /// `CreationDate`, `mm-dd-yyyy` (passed in: the library reads no clock).
    pub creation_date: String,
    /// `CreationTime`, `hh:mm` followed by `AM` or `PM`.
    pub creation_time: String,
    /// `VendorName`.
    pub vendor_name: String,
    /// `ProductName`.
    pub product_name: String,
    /// `OrderCode`.
    pub order_code: String,
    /// Supported bit rates in kbit/s (of 10, 20, 50, 125, 250, 500, 800, 1000).
    pub baud_rates_kbit: Vec<u16>,
}

impl Default for EdsInfo {
    fn default() -> Self {
        EdsInfo {
            file_name: "device.eds".into(),
            file_version: 1,
            file_revision: 0,
            description: String::new(),
            created_by: "marcha canopen".into(),
            creation_date: "01-01-2025".into(),
            creation_time: "12:00PM".into(),
            vendor_name: String::new(),
            product_name: String::new(),
            order_code: String::new(),
            baud_rates_kbit: vec![125, 250, 500, 1000],
        }
    }
}

const BAUD_RATES: [u16; 8] = [10, 20, 50, 125, 250, 500, 800, 1000];
const MANDATORY: [u16; 3] = [0x1000, 0x1001, 0x1018];

fn is_manufacturer(index: u16) -> bool {
    (0x2000..=0x5FFF).contains(&index)
}

/// Formats a value as an EDS `DefaultValue` / limit.
fn format_value(v: &Value) -> String {
    match v {
        Value::Bool(b) => u8::from(*b).to_string(),
        Value::I8(_) | Value::I16(_) | Value::I32(_) | Value::I64(_) => {
            v.as_i128().unwrap_or(0).to_string()
        }
        Value::U8(_) | Value::U16(_) | Value::U32(_) | Value::U64(_) => {
            format!("0x{:X}", v.as_i128().unwrap_or(0))
        }
        Value::VisibleString(s) => s.replace(['\r', '\n'], " "),
        Value::OctetString(b) | Value::Domain(b) => b.iter().fold(String::new(), |mut s, x| {
            let _ = write!(s, "{x:02X}");
            s
        }),
    }
}

fn format_limit(dt: DataType, x: i128) -> String {
    if dt.is_signed() {
        x.to_string()
    } else {
        format!("0x{x:X}")
    }
}

fn write_entry(out: &mut String, header: &str, e: &Entry) {
    let _ = writeln!(out, "[{header}]");
    let _ = writeln!(out, "ParameterName={}", e.name);
    let _ = writeln!(out, "ObjectType=0x7");
    let _ = writeln!(out, "DataType=0x{:04X}", e.data_type().code());
    let _ = writeln!(out, "AccessType={}", e.access.eds_keyword());
    let default = match e.node_base {
        Some(base) => format!("$NODEID+0x{base:X}"),
        None => format_value(&e.default),
    };
    let _ = writeln!(out, "DefaultValue={default}");
    let _ = writeln!(out, "PDOMapping={}", u8::from(e.pdo_mappable));
    if let Some(l) = e.low {
        let _ = writeln!(out, "LowLimit={}", format_limit(e.data_type(), l));
    }
    if let Some(h) = e.high {
        let _ = writeln!(out, "HighLimit={}", format_limit(e.data_type(), h));
    }
    out.push('\n');
}

fn write_object(out: &mut String, index: u16, o: &Object) {
    match o.kind {
        ObjectKind::Var => {
            if let Some(e) = o.entries.get(&0) {
                let mut e = e.clone();
                e.name.clone_from(&o.name);
                write_entry(out, &format!("{index:04X}"), &e);
            }
        }
        ObjectKind::Array | ObjectKind::Record => {
            let _ = writeln!(out, "[{index:04X}]");
            let _ = writeln!(out, "ParameterName={}", o.name);
            let _ = writeln!(out, "ObjectType=0x{:X}", o.kind.code());
            let _ = writeln!(out, "SubNumber=0x{:X}", o.entries.len());
            out.push('\n');
            for (sub, e) in &o.entries {
                write_entry(out, &format!("{index:04X}sub{sub:X}"), e);
            }
        }
    }
}

fn write_list(out: &mut String, name: &str, objects: &[(u16, &Object)]) {
    let _ = writeln!(out, "[{name}]");
    let _ = writeln!(out, "SupportedObjects={}", objects.len());
    for (i, (index, _)) in objects.iter().enumerate() {
        let _ = writeln!(out, "{}=0x{index:04X}", i + 1);
    }
    out.push('\n');
    for (index, o) in objects {
        write_object(out, *index, o);
    }
}

/// The EDS text of `od`. Defaults marked node-relative are written as `$NODEID+0x..`, so
/// the file describes the device at any node id.
pub fn write(od: &ObjectDictionary, info: &EdsInfo) -> String {
    let mut out = String::new();
    let ident = |sub| {
        od.get::<u32>(crate::id::ObjectAddr::new(0x1018, sub))
            .unwrap_or(0)
    };
    let count = |range: std::ops::RangeInclusive<u16>| {
        od.objects().filter(|(i, _)| range.contains(i)).count()
    };
    let _ = writeln!(out, "[FileInfo]");
    let _ = writeln!(out, "FileName={}", info.file_name);
    let _ = writeln!(out, "FileVersion={}", info.file_version);
    let _ = writeln!(out, "FileRevision={}", info.file_revision);
    let _ = writeln!(out, "EDSVersion=4.0");
    let _ = writeln!(out, "Description={}", info.description);
    let _ = writeln!(out, "CreationTime={}", info.creation_time);
    let _ = writeln!(out, "CreationDate={}", info.creation_date);
    let _ = writeln!(out, "CreatedBy={}", info.created_by);
    let _ = writeln!(out, "ModificationTime={}", info.creation_time);
    let _ = writeln!(out, "ModificationDate={}", info.creation_date);
    let _ = writeln!(out, "ModifiedBy={}", info.created_by);
    out.push('\n');
    let _ = writeln!(out, "[DeviceInfo]");
    let _ = writeln!(out, "VendorName={}", info.vendor_name);
    let _ = writeln!(out, "VendorNumber=0x{:08X}", ident(1));
    let _ = writeln!(out, "ProductName={}", info.product_name);
    let _ = writeln!(out, "ProductNumber=0x{:08X}", ident(2));
    let _ = writeln!(out, "RevisionNumber=0x{:08X}", ident(3));
    let _ = writeln!(out, "OrderCode={}", info.order_code);
    for rate in BAUD_RATES {
        let _ = writeln!(
            out,
            "BaudRate_{rate}={}",
            u8::from(info.baud_rates_kbit.contains(&rate))
        );
    }
    let _ = writeln!(out, "SimpleBootUpMaster=0");
    let _ = writeln!(out, "SimpleBootUpSlave=1");
    let _ = writeln!(out, "Granularity=8");
    let _ = writeln!(out, "DynamicChannelsSupported=0");
    let _ = writeln!(out, "GroupMessaging=0");
    let _ = writeln!(out, "NrOfRXPDO={}", count(0x1400..=0x15FF));
    let _ = writeln!(out, "NrOfTXPDO={}", count(0x1800..=0x19FF));
    let _ = writeln!(out, "LSS_Supported=0");
    out.push('\n');
    let _ = writeln!(out, "[DummyUsage]");
    for d in 1..=7 {
        let _ = writeln!(out, "Dummy{d:04}=0");
    }
    out.push('\n');
    let _ = writeln!(out, "[Comments]");
    let _ = writeln!(out, "Lines=0");
    out.push('\n');
    let all: Vec<(u16, &Object)> = od.objects().collect();
    let pick = |f: &dyn Fn(u16) -> bool| -> Vec<(u16, &Object)> {
        all.iter().filter(|(i, _)| f(*i)).copied().collect()
    };
    write_list(
        &mut out,
        "MandatoryObjects",
        &pick(&|i| MANDATORY.contains(&i)),
    );
    write_list(
        &mut out,
        "OptionalObjects",
        &pick(&|i| !MANDATORY.contains(&i) && !is_manufacturer(i)),
    );
    write_list(
        &mut out,
        "ManufacturerObjects",
        &pick(&|i| is_manufacturer(i)),
    );
    out
}

/// An EDS file could not be read. Names the line or the section and key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EdsError {
    /// A line that is neither a section header, `key=value`, a comment nor empty.
    #[error("EDS line {line}: {what}")]
    Syntax {
        /// 1-based line in the EDS text (the caller knows the file's name; this reader is
        /// given text).
        line: usize,
        /// What is wrong with the line, quoting it.
        what: String,
    },
    /// A key is missing from a section, or a section that an object list names is missing
    /// altogether.
    #[error("EDS section [{section}]: missing {key}")]
    Missing {
        /// The section, as written in its header (or the missing section's name,
        /// e.g. `6041`).
        section: String,
        /// The key as the EDS spells it (`SupportedObjects`, `DataType`, ...), or a
        /// description of what is missing (`the object's section`).
        key: &'static str,
    },
    /// A key has a value that does not parse.
    #[error("EDS section [{section}] line {line}: {key}={value:?}: {what}")]
    Field {
        /// The section, as written in its header.
        section: String,
        /// 1-based line of the key.
        line: usize,
        /// The key as the EDS spells it.
        key: String,
        /// Its value as written (trimmed).
        value: String,
        /// What it should be: `not an integer`, `not an object index`, ...
        what: String,
    },
}

/// One `[section]` of an INI-style file: keys (lower-cased) with value and line.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Section {
    /// The name between the brackets, as written (lookups ignore case).
    pub name: String,
    /// 1-based line of the `[name]` header.
    pub line: usize,
    /// `key` (lower case) -> (value, line).
    pub keys: BTreeMap<String, (String, usize)>,
}

impl Section {
    /// The value of `key` (case-insensitive).
    pub fn get(&self, key: &str) -> Option<&str> {
        self.keys
            .get(&key.to_ascii_lowercase())
            .map(|(v, _)| v.as_str())
    }
}

/// Splits an EDS (INI) text into sections, keyed by upper-cased name.
pub fn parse_sections(text: &str) -> Result<BTreeMap<String, Section>, EdsError> {
    let mut sections: BTreeMap<String, Section> = BTreeMap::new();
    let mut current: Option<String> = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with(';') || l.starts_with('#') {
            continue;
        }
        if let Some(rest) = l.strip_prefix('[') {
            let name = rest.strip_suffix(']').ok_or_else(|| EdsError::Syntax {
                line,
                what: format!("section header {l:?} lacks ']'"),
            })?;
            let key = name.trim().to_ascii_uppercase();
            if sections.contains_key(&key) {
                return Err(EdsError::Syntax {
                    line,
                    what: format!("section [{name}] appears twice"),
                });
            }
            sections.insert(
                key.clone(),
                Section {
                    name: name.trim().to_owned(),
                    line,
                    keys: BTreeMap::new(),
                },
            );
            current = Some(key);
            continue;
        }
        let (k, v) = l.split_once('=').ok_or_else(|| EdsError::Syntax {
            line,
            what: format!("expected key=value, found {l:?}"),
        })?;
        let sec = current
            .as_ref()
            .and_then(|c| sections.get_mut(c))
            .ok_or_else(|| EdsError::Syntax {
                line,
                what: "key before the first section".into(),
            })?;
        sec.keys
            .insert(k.trim().to_ascii_lowercase(), (v.trim().to_owned(), line));
    }
    Ok(sections)
}

fn field_err(s: &Section, key: &str, what: impl Into<String>) -> EdsError {
    let (value, line) = s
        .keys
        .get(&key.to_ascii_lowercase())
        .cloned()
        .unwrap_or_default();
    EdsError::Field {
        section: s.name.clone(),
        line,
        key: key.to_owned(),
        value,
        what: what.into(),
    }
}

fn required<'a>(s: &'a Section, key: &'static str) -> Result<&'a str, EdsError> {
    s.get(key).ok_or_else(|| EdsError::Missing {
        section: s.name.clone(),
        key,
    })
}

/// Parses an EDS integer: decimal, `0x` hex, optionally `$NODEID+` / `+$NODEID`.
fn parse_int(text: &str, node: NodeId) -> Option<(i128, bool)> {
    let t = text.trim();
    let upper = t.to_ascii_uppercase();
    if upper.contains("$NODEID") {
        let rest = upper.replace("$NODEID", "");
        let rest = rest
            .trim()
            .trim_start_matches('+')
            .trim_end_matches('+')
            .trim();
        let base = if rest.is_empty() {
            0
        } else {
            parse_int(rest, node)?.0
        };
        return Some((base.checked_add(i128::from(node.get()))?, true));
    }
    let (neg, digits) = match t.strip_prefix('-') {
        Some(d) => (true, d),
        None => (false, t),
    };
    let v = if let Some(h) = digits
        .strip_prefix("0x")
        .or_else(|| digits.strip_prefix("0X"))
    {
        i128::from_str_radix(h, 16).ok()?
    } else {
        digits.parse::<i128>().ok()?
    };
    Some((if neg { v.checked_neg()? } else { v }, false))
}

fn parse_value(
    s: &Section,
    key: &'static str,
    dt: DataType,
    node: NodeId,
) -> Result<(Value, Option<u32>), EdsError> {
    let text = s.get(key).unwrap_or("");
    let bytes_of = |t: &str| -> Result<Vec<u8>, EdsError> {
        let t: String = t.chars().filter(|c| !c.is_whitespace()).collect();
        if !t.len().is_multiple_of(2) {
            return Err(field_err(s, key, "odd number of hex digits"));
        }
        (0..t.len())
            .step_by(2)
            .map(|i| {
                t.get(i..i + 2)
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(|| field_err(s, key, "not hex bytes"))
            })
            .collect()
    };
    Ok(match dt {
        DataType::VisibleString => (Value::VisibleString(text.to_owned()), None),
        DataType::OctetString => (Value::OctetString(bytes_of(text)?), None),
        DataType::Domain => (Value::Domain(bytes_of(text)?), None),
        _ => {
            if text.is_empty() {
                return Ok((Value::zero(dt), None));
            }
            let (v, relative) =
                parse_int(text, node).ok_or_else(|| field_err(s, key, "not an integer"))?;
            let value = Value::from_i128(dt, v)
                .ok_or_else(|| field_err(s, key, format!("out of range for {dt:?}")))?;
            let base = relative
                .then(|| u32::try_from(v - i128::from(node.get())).ok())
                .flatten();
            (value, base)
        }
    })
}

fn parse_entry(s: &Section, node: NodeId) -> Result<Entry, EdsError> {
    let name = required(s, "ParameterName")?.to_owned();
    let dt_text = required(s, "DataType")?;
    let dt = parse_int(dt_text, node)
        .and_then(|(v, _)| u16::try_from(v).ok())
        .and_then(DataType::from_code)
        .ok_or_else(|| field_err(s, "DataType", "unsupported data type"))?;
    let access = match required(s, "AccessType")?.to_ascii_lowercase().as_str() {
        "ro" => Access::Ro,
        "wo" => Access::Wo,
        // rwr / rww are rw with a PDO direction hint.
        "rw" | "rwr" | "rww" => Access::Rw,
        "const" => Access::Const,
        _ => {
            return Err(field_err(
                s,
                "AccessType",
                "not ro, wo, rw, rwr, rww or const",
            ));
        }
    };
    let (default, node_base) = parse_value(s, "DefaultValue", dt, node)?;
    let mappable = match s.get("PDOMapping").unwrap_or("0") {
        "0" => false,
        "1" => true,
        _ => return Err(field_err(s, "PDOMapping", "not 0 or 1")),
    };
    let limit = |key: &'static str| -> Result<Option<i128>, EdsError> {
        match s.get(key) {
            None | Some("") => Ok(None),
            Some(t) => parse_int(t, node)
                .map(|(v, _)| Some(v))
                .ok_or_else(|| field_err(s, key, "not an integer")),
        }
    };
    let mut e = Entry::new(name, default).access(access);
    e.pdo_mappable = mappable;
    e.low = limit("LowLimit")?;
    e.high = limit("HighLimit")?;
    e.node_base = node_base;
    Ok(e)
}

/// Reads the objects of an EDS into a dictionary for node `node` (`$NODEID` resolves to
/// it). Objects are found through the three object lists.
pub fn read(text: &str, node: NodeId) -> Result<ObjectDictionary, EdsError> {
    let sections = parse_sections(text)?;
    let mut od = ObjectDictionary::new();
    for list in ["MANDATORYOBJECTS", "OPTIONALOBJECTS", "MANUFACTUREROBJECTS"] {
        let Some(l) = sections.get(list) else {
            continue;
        };
        let n = parse_int(required(l, "SupportedObjects")?, node)
            .map(|(v, _)| v)
            .ok_or_else(|| field_err(l, "SupportedObjects", "not an integer"))?;
        for k in 1..=n {
            let key = k.to_string();
            let text = l.get(&key).ok_or_else(|| EdsError::Missing {
                section: l.name.clone(),
                key: "an object number up to SupportedObjects",
            })?;
            let index = parse_int(text, node)
                .and_then(|(v, _)| u16::try_from(v).ok())
                .ok_or_else(|| field_err(l, &key, "not an object index"))?;
            let name = format!("{index:04X}");
            let s = sections.get(&name).ok_or_else(|| EdsError::Missing {
                section: name.clone(),
                key: "the object's section",
            })?;
            // A missing ObjectType means VAR (CiA 306); one that is written must parse.
            let object_type = match s.get("ObjectType") {
                None => None,
                Some(t) => Some(
                    parse_int(t, node)
                        .ok_or_else(|| field_err(s, "ObjectType", "not an integer"))?
                        .0,
                ),
            };
            let kind = match object_type {
                None | Some(7) => ObjectKind::Var,
                Some(8) => ObjectKind::Array,
                Some(9) => ObjectKind::Record,
                Some(_) => return Err(field_err(s, "ObjectType", "not 0x7, 0x8 or 0x9")),
            };
            let object = match kind {
                ObjectKind::Var => Object::var(parse_entry(s, node)?),
                ObjectKind::Array | ObjectKind::Record => {
                    let mut entries = BTreeMap::new();
                    for sub in 0..=u8::MAX {
                        if let Some(ss) = sections.get(&format!("{index:04X}SUB{sub:X}")) {
                            entries.insert(sub, parse_entry(ss, node)?);
                        }
                    }
                    Object {
                        name: required(s, "ParameterName")?.to_owned(),
                        kind,
                        entries,
                    }
                }
            };
            od.insert(index, object);
        }
    }
    Ok(od)
}

#[cfg(test)]
mod tests {
    use super::super::comm::{self, CommProfile, Identity};
    use super::*;
    use crate::id::ObjectAddr;

    fn sample(node: NodeId) -> ObjectDictionary {
        let mut od = comm::dictionary(
            node,
            &CommProfile {
                device_type: 0x0002_0192,
                device_name: "Marcha drive".into(),
                identity: Identity {
                    vendor_id: 0x0000_00FB,
                    product_code: 0x6050_0000,
                    revision: 0x0102_0000,
                    serial: 1234,
                },
                heartbeat_ms: 100,
                ..CommProfile::default()
            },
        );
        od.insert(
            0x2100,
            Object::var(Entry::new("Blob", Value::Domain(vec![0xDE, 0xAD]))),
        );
        od.insert(
            0x6060,
            Object::var(
                Entry::new("Modes of operation", Value::I8(8))
                    .mappable()
                    .limits(-1, 10),
            ),
        );
        od.insert(
            0x607A,
            Object::var(Entry::new("Target position", Value::I32(-5)).mappable()),
        );
        od
    }

    #[test]
    fn written_eds_has_the_cia306_layout() {
        let node = NodeId::new(2).unwrap();
        let text = write(&sample(node), &EdsInfo::default());
        let s = parse_sections(&text).unwrap();
        for name in [
            "FILEINFO",
            "DEVICEINFO",
            "DUMMYUSAGE",
            "COMMENTS",
            "MANDATORYOBJECTS",
            "OPTIONALOBJECTS",
            "MANUFACTUREROBJECTS",
        ] {
            assert!(s.contains_key(name), "missing [{name}]");
        }
        assert_eq!(s["FILEINFO"].get("EDSVersion"), Some("4.0"));
        assert_eq!(s["DEVICEINFO"].get("VendorNumber"), Some("0x000000FB"));
        assert_eq!(s["DEVICEINFO"].get("NrOfRXPDO"), Some("4"));
        assert_eq!(s["DEVICEINFO"].get("BaudRate_1000"), Some("1"));
        assert_eq!(s["DEVICEINFO"].get("BaudRate_10"), Some("0"));
        let m = &s["MANDATORYOBJECTS"];
        assert_eq!(m.get("SupportedObjects"), Some("3"));
        assert_eq!(
            [m.get("1"), m.get("2"), m.get("3")],
            [Some("0x1000"), Some("0x1001"), Some("0x1018")]
        );
        assert_eq!(s["MANUFACTUREROBJECTS"].get("1"), Some("0x2100"));
        let dev = &s["1000"];
        assert_eq!(dev.get("ParameterName"), Some("Device type"));
        assert_eq!(dev.get("ObjectType"), Some("0x7"));
        assert_eq!(dev.get("DataType"), Some("0x0007"));
        assert_eq!(dev.get("AccessType"), Some("ro"));
        assert_eq!(dev.get("DefaultValue"), Some("0x20192"));
        assert_eq!(dev.get("PDOMapping"), Some("0"));
        let id = &s["1018"];
        assert_eq!(id.get("ObjectType"), Some("0x9"));
        assert_eq!(id.get("SubNumber"), Some("0x5"));
        assert_eq!(s["1018SUB4"].get("DefaultValue"), Some("0x4D2"));
        assert_eq!(
            s["1800SUB1"].get("DefaultValue"),
            Some("$NODEID+0xC0000180")
        );
        assert_eq!(s["1016"].get("ObjectType"), Some("0x8"));
        assert_eq!(s["6060"].get("DefaultValue"), Some("8"));
        assert_eq!(s["6060"].get("LowLimit"), Some("-1"));
        assert_eq!(s["6060"].get("HighLimit"), Some("10"));
        assert_eq!(s["6060"].get("PDOMapping"), Some("1"));
        assert_eq!(s["607A"].get("DefaultValue"), Some("-5"));
        assert_eq!(s["1008"].get("DefaultValue"), Some("Marcha drive"));
        assert_eq!(s["2100"].get("DefaultValue"), Some("DEAD"));
        assert_eq!(s["2100"].get("DataType"), Some("0x000F"));
    }

    #[test]
    fn eds_reads_back_to_the_same_dictionary_at_any_node() {
        let text = write(&sample(NodeId::new(2).unwrap()), &EdsInfo::default());
        let node = NodeId::new(9).unwrap();
        let back = read(&text, node).unwrap();
        assert_eq!(back, sample(node));
        assert_eq!(back.get::<u32>(ObjectAddr::new(0x1400, 1)), Ok(0x8000_0209));
    }

    #[test]
    fn bad_eds_errors_name_line_section_and_key() {
        let n = NodeId::new(1).unwrap();
        assert_eq!(
            read("[FileInfo]\nbroken line\n", n)
                .unwrap_err()
                .to_string(),
            "EDS line 2: expected key=value, found \"broken line\""
        );
        let text = "[OptionalObjects]\nSupportedObjects=1\n1=0x6060\n\n[6060]\nParameterName=M\nDataType=0x0002\nAccessType=rw\nDefaultValue=300\n";
        assert_eq!(
            read(text, n).unwrap_err().to_string(),
            "EDS section [6060] line 9: DefaultValue=\"300\": out of range for I8"
        );
        let text = "[OptionalObjects]\nSupportedObjects=1\n1=0x6060\n\n[6060]\nParameterName=M\nAccessType=rw\n";
        assert_eq!(
            read(text, n).unwrap_err().to_string(),
            "EDS section [6060]: missing DataType"
        );
        // An ObjectType that does not parse is reported, not taken as VAR.
        let text = "[OptionalObjects]\nSupportedObjects=1\n1=0x6060\n\n[6060]\nParameterName=M\nObjectType=0xZ\nDataType=0x0002\nAccessType=rw\nDefaultValue=3\n";
        assert_eq!(
            read(text, n).unwrap_err().to_string(),
            "EDS section [6060] line 7: ObjectType=\"0xZ\": not an integer"
        );
        // Missing, it is VAR.
        let text = "[OptionalObjects]\nSupportedObjects=1\n1=0x6060\n\n[6060]\nParameterName=M\nDataType=0x0002\nAccessType=rw\nDefaultValue=3\n";
        let od = read(text, n).unwrap();
        assert_eq!(od.get::<i8>(ObjectAddr::new(0x6060, 0)), Ok(3));
    }
}
