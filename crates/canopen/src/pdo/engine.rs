//! The device-side PDO engine: on SYNC it applies latched RPDOs and builds the TPDOs due
//! from the dictionary's mapping; on an RPDO it writes the mapped objects (at once for
//! event-driven RPDOs, at the next SYNC for synchronous ones); between SYNCs it sends
//! event-driven TPDOs on change and on their event timer.

use std::time::Duration;

use super::{
    MAX_ENTRIES, MappingEntry, Pdo, PdoCobId, PdoDirection, PdoError, PdoMapping, TransmissionType,
    sign_extend,
};
use crate::frame::CanFrame;
use crate::id::{CobId, ObjectAddr};
use crate::od::{DataType, ObjectDictionary, Value};

#[derive(Debug, Clone)]
struct Rx {
    pdo: Pdo,
    cob: CobId,
    transmission: TransmissionType,
    mapping: PdoMapping,
    latched: Option<CanFrame>,
}

#[derive(Debug, Clone)]
struct Tx {
    pdo: Pdo,
    cob: CobId,
    transmission: TransmissionType,
    mapping: PdoMapping,
    inhibit: Duration,
    event_timer: Option<Duration>,
    syncs: u32,
    last_data: Option<CanFrame>,
    last_sent: Option<Duration>,
}

/// What an RPDO frame did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RpdoOutcome {
    /// No valid RPDO uses this identifier.
    NotMine,
    /// Event-driven RPDO: these objects were written.
    Applied(Vec<ObjectAddr>),
    /// Synchronous RPDO: kept until the next SYNC.
    Latched,
    /// Too short for the mapping: not processed (a device answers with EMCY 0x8210).
    LengthError(PdoError),
}

/// What a SYNC did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SyncOutput {
    /// Objects written by RPDOs latched before this SYNC.
    pub applied: Vec<ObjectAddr>,
    /// TPDOs due at this SYNC, in PDO order.
    pub frames: Vec<CanFrame>,
}

/// The PDOs of one device as its dictionary configures them. Rebuild it with
/// [`PdoEngine::from_od`] after the PDO parameters change (the device node does this after
/// every SDO write to 0x1400..=0x1BFF).
#[derive(Debug, Clone, Default)]
pub struct PdoEngine {
    rx: Vec<Rx>,
    tx: Vec<Tx>,
    problems: Vec<PdoError>,
}

impl PdoEngine {
    /// Reads every valid PDO from `od`. A valid PDO whose parameters do not hold up is left
    /// out and reported in [`PdoEngine::problems`].
    pub fn from_od(od: &ObjectDictionary) -> PdoEngine {
        let mut engine = PdoEngine::default();
        let pdos: Vec<Pdo> = od
            .objects()
            .filter_map(|(i, _)| match Pdo::of_index(i) {
                Some((p, super::ParamKind::Communication)) => Some(p),
                _ => None,
            })
            .collect();
        for pdo in pdos {
            match Self::read(od, pdo) {
                Ok(None) => {}
                Ok(Some(p)) => match (pdo.direction, p) {
                    (
                        PdoDirection::Rx,
                        Parsed {
                            cob,
                            transmission,
                            mapping,
                            ..
                        },
                    ) => {
                        engine.rx.push(Rx {
                            pdo,
                            cob,
                            transmission,
                            mapping,
                            latched: None,
                        });
                    }
                    (PdoDirection::Tx, p) => engine.tx.push(Tx {
                        pdo,
                        cob: p.cob,
                        transmission: p.transmission,
                        mapping: p.mapping,
                        inhibit: p.inhibit,
                        event_timer: p.event_timer,
                        syncs: 0,
                        last_data: None,
                        last_sent: None,
                    }),
                },
                Err(e) => engine.problems.push(e),
            }
        }
        engine
    }

    fn read(od: &ObjectDictionary, pdo: Pdo) -> Result<Option<Parsed>, PdoError> {
        let idx = pdo.comm_index();
        let bad = |what: String| PdoError::BadParameter { pdo, what };
        let raw = od
            .get::<u32>(ObjectAddr::new(idx, 1))
            .map_err(|e| bad(e.to_string()))?;
        let cob = PdoCobId::from_u32(raw).ok_or_else(|| bad(format!("COB-ID {raw:#010x}")))?;
        if !cob.valid {
            return Ok(None);
        }
        let t = od
            .get::<u8>(ObjectAddr::new(idx, 2))
            .map_err(|e| bad(e.to_string()))?;
        let transmission =
            TransmissionType::from_code(t).ok_or_else(|| bad(format!("transmission type {t}")))?;
        let inhibit = od.get::<u16>(ObjectAddr::new(idx, 3)).unwrap_or(0);
        let timer = od.get::<u16>(ObjectAddr::new(idx, 5)).unwrap_or(0);
        Ok(Some(Parsed {
            cob: cob.id,
            transmission,
            mapping: PdoMapping::from_od(od, pdo)?,
            // Inhibit time counts in 100 µs.
            inhibit: Duration::from_micros(u64::from(inhibit) * 100),
            event_timer: (timer > 0).then(|| Duration::from_millis(u64::from(timer))),
        }))
    }

    /// Valid PDOs that were left out, with the reason.
    pub fn problems(&self) -> &[PdoError] {
        &self.problems
    }

    /// The valid RPDOs and TPDOs.
    pub fn pdos(&self) -> impl Iterator<Item = Pdo> + '_ {
        self.rx
            .iter()
            .map(|r| r.pdo)
            .chain(self.tx.iter().map(|t| t.pdo))
    }

    /// Feeds a received frame that may be an RPDO.
    pub fn on_rpdo(&mut self, frame: &CanFrame, od: &mut ObjectDictionary) -> RpdoOutcome {
        let Some(rx) = self.rx.iter_mut().find(|r| r.cob == frame.id()) else {
            return RpdoOutcome::NotMine;
        };
        if frame.len() < rx.mapping.len_bytes() {
            return RpdoOutcome::LengthError(PdoError::FrameTooShort {
                pdo: rx.pdo,
                frame: *frame,
                bits: rx.mapping.bits(),
            });
        }
        if rx.transmission.is_synchronous() {
            rx.latched = Some(*frame);
            return RpdoOutcome::Latched;
        }
        RpdoOutcome::Applied(apply(&rx.mapping, frame, od))
    }

    /// Processes a SYNC: applies latched RPDOs, then samples the TPDOs due.
    pub fn on_sync(&mut self, od: &mut ObjectDictionary, now: Duration) -> SyncOutput {
        let mut out = SyncOutput::default();
        for rx in &mut self.rx {
            if let Some(f) = rx.latched.take() {
                out.applied.extend(apply(&rx.mapping, &f, od));
            }
        }
        for tx in &mut self.tx {
            let due = match tx.transmission {
                TransmissionType::SyncCyclic(n) => {
                    tx.syncs += 1;
                    if tx.syncs >= u32::from(n) {
                        tx.syncs = 0;
                        true
                    } else {
                        false
                    }
                }
                TransmissionType::SyncAcyclic => {
                    let f = build(tx.cob, &tx.mapping, od);
                    tx.last_data != Some(f)
                }
                _ => false,
            };
            if due {
                let f = build(tx.cob, &tx.mapping, od);
                tx.last_data = Some(f);
                tx.last_sent = Some(now);
                out.frames.push(f);
            }
        }
        out
    }

    /// Event-driven TPDOs due at `now`: a mapped value changed (and the inhibit time has
    /// passed since the last transmission) or the event timer elapsed. The first poll after
    /// the engine is built sends each once.
    pub fn poll(&mut self, od: &ObjectDictionary, now: Duration) -> Vec<CanFrame> {
        let mut out = Vec::new();
        for tx in self
            .tx
            .iter_mut()
            .filter(|t| t.transmission.is_event_driven())
        {
            let f = build(tx.cob, &tx.mapping, od);
            let since = tx.last_sent.map(|t| now.saturating_sub(t));
            let changed = tx.last_data != Some(f);
            let inhibit_over = since.is_none_or(|s| s >= tx.inhibit);
            let timer_due = match (tx.event_timer, since) {
                (Some(period), Some(s)) => s >= period,
                _ => false,
            };
            if (changed && inhibit_over) || timer_due {
                tx.last_data = Some(f);
                tx.last_sent = Some(now);
                out.push(f);
            }
        }
        out
    }

    /// The frame TPDO `pdo` would carry now (for a manual trigger or a test).
    pub fn tpdo_frame(&self, od: &ObjectDictionary, pdo: Pdo) -> Option<CanFrame> {
        self.tx
            .iter()
            .find(|t| t.pdo == pdo)
            .map(|t| build(t.cob, &t.mapping, od))
    }
}

#[derive(Debug)]
struct Parsed {
    cob: CobId,
    transmission: TransmissionType,
    mapping: PdoMapping,
    inhibit: Duration,
    event_timer: Option<Duration>,
}

/// Raw field value of a mapped entry (two's complement in `bits` bits).
fn field(od: &ObjectDictionary, e: MappingEntry) -> u64 {
    if e.is_dummy() {
        return 0;
    }
    let v = od.value(e.addr).ok().and_then(Value::as_i128).unwrap_or(0);
    let bits = u32::from(e.bits.min(64));
    let m = if bits >= 64 {
        u64::MAX
    } else {
        (1u64 << bits) - 1
    };
    (v as u64) & m
}

fn build(cob: CobId, mapping: &PdoMapping, od: &ObjectDictionary) -> CanFrame {
    // A mapping has at most MAX_ENTRIES entries (PdoMapping::new): no allocation per TPDO.
    let mut values = [0u64; MAX_ENTRIES];
    let n = mapping.entries().len().min(MAX_ENTRIES);
    for (v, &e) in values.iter_mut().zip(mapping.entries()) {
        *v = field(od, e);
    }
    // Fields are masked to their widths, so packing cannot fail.
    let (bytes, len) = mapping.pack(&values[..n]).unwrap_or(([0; 8], 0));
    CanFrame::new(cob, &bytes[..len.min(8)]).unwrap_or(CanFrame::new8(cob, bytes))
}

fn apply(mapping: &PdoMapping, frame: &CanFrame, od: &mut ObjectDictionary) -> Vec<ObjectAddr> {
    let mut raw = [0u64; MAX_ENTRIES];
    let Some(n) = mapping.unpack_into(frame.data(), &mut raw) else {
        return Vec::new();
    };
    let raw = &raw[..n];
    let mut written = Vec::with_capacity(n);
    for (e, &r) in mapping.entries().iter().zip(raw) {
        if e.is_dummy() {
            continue;
        }
        let Ok(entry) = od.entry_mut(e.addr) else {
            continue;
        };
        let dt = entry.data_type();
        let v = if dt.is_signed() {
            i128::from(sign_extend(r, e.bits))
        } else if dt == DataType::Boolean {
            i128::from(r != 0)
        } else {
            i128::from(r)
        };
        // A value built for the entry's type: what `ObjectDictionary::set` would store,
        // with one lookup instead of two.
        if let Some(value) = Value::from_i128(dt, v) {
            entry.value = value;
            written.push(e.addr);
        }
    }
    written
}
