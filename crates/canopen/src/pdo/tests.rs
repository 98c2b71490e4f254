//! PDO parameters, packing, remapping rules and the engine.

use std::time::Duration;

use proptest::prelude::*;

use super::config::{PdoSetup, SdoWrite, remap_writes};
use super::*;
use crate::od::comm::{self, CommProfile};
use crate::od::{Entry, Object, Value};

const NODE: NodeId = match NodeId::new(3) {
    Some(n) => n,
    None => NodeId::MIN,
};
const CW: ObjectAddr = ObjectAddr::new(0x6040, 0);
const SW: ObjectAddr = ObjectAddr::new(0x6041, 0);
const POS: ObjectAddr = ObjectAddr::new(0x6064, 0);
const TARGET: ObjectAddr = ObjectAddr::new(0x607A, 0);

fn od() -> ObjectDictionary {
    let mut od = comm::dictionary(NODE, &CommProfile::default());
    let var = |od: &mut ObjectDictionary, a: ObjectAddr, e: Entry| {
        od.insert(a.index.0, Object::var(e));
    };
    var(
        &mut od,
        CW,
        Entry::new("Controlword", Value::U16(0)).mappable(),
    );
    var(
        &mut od,
        SW,
        Entry::new("Statusword", Value::U16(0)).ro().mappable(),
    );
    var(
        &mut od,
        POS,
        Entry::new("Position actual value", Value::I32(0))
            .ro()
            .mappable(),
    );
    var(
        &mut od,
        TARGET,
        Entry::new("Target position", Value::I32(0)).mappable(),
    );
    var(
        &mut od,
        ObjectAddr::new(0x2000, 0),
        Entry::new("Not mappable", Value::U32(0)),
    );
    od
}

/// An SDO write as the device node performs it: PDO rules, then the dictionary's own.
fn sdo(od: &mut ObjectDictionary, w: &SdoWrite) -> Result<(), AbortCode> {
    check_write(od, w.addr, &w.data)?;
    od.sdo_write(w.addr, &w.data)
}

fn setup(pdo: Pdo, transmission: TransmissionType, mapping: Vec<MappingEntry>) -> PdoSetup {
    PdoSetup {
        pdo,
        cob_id: None,
        transmission,
        inhibit_100us: 0,
        event_timer_ms: 0,
        mapping,
    }
}

fn rpdo1() -> PdoSetup {
    setup(
        Pdo::rpdo(1).unwrap(),
        TransmissionType::SyncCyclic(1),
        vec![MappingEntry::new(CW, 16), MappingEntry::new(TARGET, 32)],
    )
}

fn tpdo1(t: TransmissionType) -> PdoSetup {
    setup(
        Pdo::tpdo(1).unwrap(),
        t,
        vec![MappingEntry::new(SW, 16), MappingEntry::new(POS, 32)],
    )
}

fn configure(od: &mut ObjectDictionary, s: &PdoSetup) {
    for w in remap_writes(NODE, s).unwrap() {
        sdo(od, &w).unwrap_or_else(|e| panic!("{w:?}: {e}"));
    }
}

#[test]
fn mapping_entries_are_0xiiiissll() {
    assert_eq!(MappingEntry::new(CW, 16).to_u32(), 0x6040_0010);
    assert_eq!(MappingEntry::new(TARGET, 32).to_u32(), 0x607A_0020);
    assert_eq!(
        MappingEntry::from_u32(0x6064_0020),
        MappingEntry::new(POS, 32)
    );
    assert!(MappingEntry::from_u32(0x0005_0008).is_dummy());
    assert_eq!(MappingEntry::new(CW, 16).to_string(), "0x60400010");
}

#[test]
fn pdo_indices_and_default_identifiers() {
    let r1 = Pdo::rpdo(1).unwrap();
    let t4 = Pdo::tpdo(4).unwrap();
    assert_eq!((r1.comm_index(), r1.mapping_index()), (0x1400, 0x1600));
    assert_eq!((t4.comm_index(), t4.mapping_index()), (0x1803, 0x1A03));
    assert_eq!(r1.default_cob_id(NODE).unwrap().raw(), 0x203);
    assert_eq!(t4.default_cob_id(NODE).unwrap().raw(), 0x483);
    assert_eq!(Pdo::tpdo(5).unwrap().default_cob_id(NODE), None);
    assert_eq!(Pdo::rpdo(0), None);
    assert_eq!(Pdo::rpdo(513), None);
    assert_eq!(
        Pdo::of_index(0x1A01),
        Some((Pdo::tpdo(2).unwrap(), ParamKind::Mapping))
    );
    assert_eq!(t4.to_string(), "TPDO4");
    assert_eq!(
        PdoCobId::from_u32(0x8000_0183),
        Some(PdoCobId {
            id: CobId::new(0x183).unwrap(),
            valid: false,
            no_rtr: false,
        })
    );
    // Bit 30 set means "no RTR allowed" (CiA 301 7.5.2.35), bit 31 set "not valid".
    let t1 = Pdo::tpdo(1).unwrap();
    let id = CobId::new(0x183).unwrap();
    assert_eq!(PdoCobId::for_pdo(t1, id, true).to_u32(), 0x4000_0183);
    assert_eq!(PdoCobId::for_pdo(t1, id, false).to_u32(), 0xC000_0183);
    assert_eq!(PdoCobId::for_pdo(r1, id, true).to_u32(), 0x0000_0183);
    assert_eq!(
        PdoCobId::from_u32(0x4000_0183),
        Some(PdoCobId::for_pdo(t1, id, true))
    );
    assert_eq!(
        PdoCobId::from_u32(0x2000_0183),
        None,
        "29-bit ids unsupported"
    );
}

#[test]
fn transmission_types() {
    for code in 0..=255u8 {
        match TransmissionType::from_code(code) {
            Some(t) => assert_eq!(t.code(), code),
            None => assert!((241..=251).contains(&code), "{code}"),
        }
    }
    assert!(TransmissionType::SyncCyclic(10).is_synchronous());
    assert!(TransmissionType::EventProfile.is_event_driven());
    assert!(!TransmissionType::SyncAcyclic.is_event_driven());
}

#[test]
fn packing_is_little_endian_lsb_first() {
    let m = PdoMapping::new(vec![
        MappingEntry::new(CW, 16),
        MappingEntry::new(TARGET, 32),
    ])
    .unwrap();
    let (bytes, len) = m.pack(&[0x000F, 0x0000_1000]).unwrap();
    assert_eq!(len, 6);
    assert_eq!(&bytes[..len], [0x0F, 0x00, 0x00, 0x10, 0x00, 0x00]);
    assert_eq!(m.unpack(&bytes[..6]), Some(vec![0x000F, 0x1000]));
    assert_eq!(m.unpack(&bytes[..5]), None);
    // Bit fields: 1 + 3 + 12 bits.
    let b = PdoMapping::new(vec![
        MappingEntry::new(ObjectAddr::new(0x2001, 0), 1),
        MappingEntry::new(ObjectAddr::new(0x2002, 0), 3),
        MappingEntry::new(ObjectAddr::new(0x2003, 0), 12),
    ])
    .unwrap();
    let (bytes, len) = b.pack(&[1, 0b101, 0xABC]).unwrap();
    assert_eq!(&bytes[..len], [0xCB, 0xAB]);
    assert!(matches!(
        b.pack(&[2, 0, 0]),
        Err(PdoError::ValueTooWide { .. })
    ));
    assert!(matches!(
        b.pack(&[1]),
        Err(PdoError::ValueCount {
            expected: 3,
            got: 1
        })
    ));
    assert_eq!(sign_extend(0xFFFF_FFFE, 32), -2);
    assert_eq!(sign_extend(0x7FFF, 16), 0x7FFF);
    assert!(matches!(
        PdoMapping::new(vec![MappingEntry::new(TARGET, 32); 3]),
        Err(PdoError::TooLong {
            bits: 96,
            entries: 3
        })
    ));
}

#[test]
fn remap_writes_follow_the_cia301_sequence() {
    let w = remap_writes(NODE, &rpdo1()).unwrap();
    let got: Vec<String> = w
        .iter()
        .map(|w| format!("{} {:02X?}", w.addr, w.data))
        .collect();
    assert_eq!(
        got,
        [
            "0x1400:01 [03, 02, 00, 80]",
            "0x1600:00 [00]",
            "0x1600:01 [10, 00, 40, 60]",
            "0x1600:02 [20, 00, 7A, 60]",
            "0x1600:00 [02]",
            "0x1400:02 [01]",
            "0x1400:01 [03, 02, 00, 00]",
        ]
    );
    let t = remap_writes(NODE, &tpdo1(TransmissionType::SyncCyclic(1))).unwrap();
    assert_eq!(t.len(), 9, "TPDOs also get inhibit time and event timer");
    // A TPDO is disabled and enabled with bit 30 set: no RTR (the master sends none).
    assert_eq!(t[0].data, 0xC000_0183u32.to_le_bytes());
    assert_eq!(t[8].data, 0x4000_0183u32.to_le_bytes());
    let mut far = rpdo1();
    far.pdo = Pdo::rpdo(9).unwrap();
    assert!(remap_writes(NODE, &far).is_err());
}

#[test]
fn remapping_rules_answer_with_the_standard_abort_codes() {
    let mut od = od();
    configure(&mut od, &rpdo1());
    assert_eq!(od.get::<u32>(ObjectAddr::new(0x1400, 1)), Ok(0x203));
    let w = |a: ObjectAddr, d: &[u8]| SdoWrite {
        addr: a,
        data: d.to_vec(),
    };
    let map = |s| ObjectAddr::new(0x1600, s);
    let comm = |s| ObjectAddr::new(0x1400, s);
    // While valid: mapping is locked.
    assert_eq!(
        sdo(&mut od, &w(map(0), &[0])),
        Err(AbortCode::UnsupportedAccess)
    );
    assert_eq!(
        sdo(&mut od, &w(map(1), &0x6040_0010u32.to_le_bytes())),
        Err(AbortCode::UnsupportedAccess)
    );
    // A valid PDO keeps its identifier.
    assert_eq!(
        sdo(&mut od, &w(comm(1), &0x303u32.to_le_bytes())),
        Err(AbortCode::InvalidValue)
    );
    assert_eq!(
        sdo(&mut od, &w(comm(2), &[245])),
        Err(AbortCode::InvalidValue)
    );
    assert_eq!(
        sdo(&mut od, &w(comm(2), &[253])),
        Err(AbortCode::InvalidValue)
    );
    // Disable; entries stay locked until sub 0 = 0.
    sdo(&mut od, &w(comm(1), &0x8000_0203u32.to_le_bytes())).unwrap();
    assert_eq!(
        sdo(&mut od, &w(map(1), &0x6040_0010u32.to_le_bytes())),
        Err(AbortCode::UnsupportedAccess)
    );
    sdo(&mut od, &w(map(0), &[0])).unwrap();
    // Entry checks.
    assert_eq!(
        sdo(&mut od, &w(map(1), &0x2000_0020u32.to_le_bytes())),
        Err(AbortCode::NotMappable)
    );
    assert_eq!(
        sdo(&mut od, &w(map(1), &0x6041_0010u32.to_le_bytes())),
        Err(AbortCode::NotMappable),
        "a read-only statusword cannot be received"
    );
    assert_eq!(
        sdo(&mut od, &w(map(1), &0x3000_0020u32.to_le_bytes())),
        Err(AbortCode::NoObject)
    );
    assert_eq!(
        sdo(&mut od, &w(map(1), &0x6040_0020u32.to_le_bytes())),
        Err(AbortCode::ParameterIncompatible),
        "controlword is 16 bits"
    );
    // Three 32-bit objects exceed 64 bits when sub 0 = 3 is written.
    for s in 1..=3 {
        sdo(&mut od, &w(map(s), &0x607A_0020u32.to_le_bytes())).unwrap();
    }
    assert_eq!(
        sdo(&mut od, &w(map(0), &[3])),
        Err(AbortCode::PdoLengthExceeded)
    );
    assert_eq!(
        sdo(&mut od, &w(map(0), &[9])),
        Err(AbortCode::PdoLengthExceeded)
    );
    sdo(&mut od, &w(map(0), &[2])).unwrap();
    sdo(&mut od, &w(comm(1), &0x203u32.to_le_bytes())).unwrap();
    assert_eq!(
        PdoMapping::from_od(&od, Pdo::rpdo(1).unwrap())
            .unwrap()
            .bits(),
        64
    );
}

#[test]
fn tpdos_advertise_no_rtr_and_refuse_to_allow_it() {
    // No device here answers a remote request: its TPDOs say so from power-on (bit 30),
    // as python-canopen reads it (`rtr_allowed = cob_id & (1 << 30) == 0`).
    let mut od = od();
    let cob = |od: &ObjectDictionary, i| od.get::<u32>(ObjectAddr::new(i, 1)).unwrap();
    for i in 0x1800..=0x1803 {
        assert_ne!(
            cob(&od, i) & 0x4000_0000,
            0,
            "{i:#06x}: no RTR from power-on"
        );
    }
    assert_eq!(
        cob(&od, 0x1400) & 0x4000_0000,
        0,
        "RPDOs: reserved bit clear"
    );
    configure(&mut od, &tpdo1(TransmissionType::SyncCyclic(1)));
    assert_eq!(cob(&od, 0x1800), 0x4000_0183);
    let w = |d: u32| SdoWrite {
        addr: ObjectAddr::new(0x1800, 1),
        data: d.to_le_bytes().to_vec(),
    };
    sdo(&mut od, &w(0xC000_0183)).unwrap();
    assert_eq!(
        sdo(&mut od, &w(0x0000_0183)),
        Err(AbortCode::InvalidValue),
        "enabling a TPDO with RTR allowed is refused"
    );
    sdo(&mut od, &w(0x8000_0183)).expect("disabling with either bit 30 is accepted");
    sdo(&mut od, &w(0x4000_0183)).unwrap();
    let t = |code: u8| SdoWrite {
        addr: ObjectAddr::new(0x1800, 2),
        data: vec![code],
    };
    assert_eq!(sdo(&mut od, &t(252)), Err(AbortCode::InvalidValue));
    assert_eq!(sdo(&mut od, &t(253)), Err(AbortCode::InvalidValue));
    // RPDOs ignore the reserved bit.
    configure(&mut od, &rpdo1());
    let r = SdoWrite {
        addr: ObjectAddr::new(0x1400, 1),
        data: 0xC000_0203u32.to_le_bytes().to_vec(),
    };
    sdo(&mut od, &r).unwrap();
}

#[test]
fn tpdo_every_nth_sync_from_the_mapping() {
    let mut od = od();
    configure(&mut od, &tpdo1(TransmissionType::SyncCyclic(2)));
    let mut e = PdoEngine::from_od(&od);
    assert!(e.problems().is_empty());
    od.put(SW, 0x0637u16).unwrap();
    od.put(POS, -2i32).unwrap();
    let t = Duration::ZERO;
    assert!(e.on_sync(&mut od, t).frames.is_empty());
    let out = e.on_sync(&mut od, t);
    assert_eq!(out.frames.len(), 1);
    assert_eq!(out.frames[0].to_string(), "183#3706FEFFFFFF");
    assert!(e.on_sync(&mut od, t).frames.is_empty());
    assert_eq!(e.on_sync(&mut od, t).frames.len(), 1);
    // Event-driven TPDOs are not sent on SYNC.
    assert!(e.poll(&od, t).is_empty());
}

#[test]
fn sync_acyclic_tpdo_only_on_change() {
    let mut od = od();
    configure(&mut od, &tpdo1(TransmissionType::SyncAcyclic));
    let mut e = PdoEngine::from_od(&od);
    let t = Duration::ZERO;
    assert_eq!(e.on_sync(&mut od, t).frames.len(), 1, "first SYNC sends");
    assert!(e.on_sync(&mut od, t).frames.is_empty());
    od.put(POS, 5i32).unwrap();
    assert_eq!(e.on_sync(&mut od, t).frames.len(), 1);
}

#[test]
fn synchronous_rpdo_is_applied_at_the_next_sync() {
    let mut od = od();
    configure(&mut od, &rpdo1());
    let mut e = PdoEngine::from_od(&od);
    let f = CanFrame::from_raw(0x203, &[0x0F, 0x00, 0x00, 0x10, 0x00, 0x00]).unwrap();
    assert_eq!(e.on_rpdo(&f, &mut od), RpdoOutcome::Latched);
    assert_eq!(od.get::<u16>(CW), Ok(0));
    let out = e.on_sync(&mut od, Duration::ZERO);
    assert_eq!(out.applied, [CW, TARGET]);
    assert_eq!(od.get::<u16>(CW), Ok(0x000F));
    assert_eq!(od.get::<i32>(TARGET), Ok(0x1000));
    // Nothing latched: the next SYNC applies nothing.
    assert!(e.on_sync(&mut od, Duration::ZERO).applied.is_empty());
    let short = CanFrame::from_raw(0x203, &[0x0F, 0x00, 0x00]).unwrap();
    assert!(matches!(
        e.on_rpdo(&short, &mut od),
        RpdoOutcome::LengthError(_)
    ));
    let other = CanFrame::from_raw(0x204, &[0; 6]).unwrap();
    assert_eq!(e.on_rpdo(&other, &mut od), RpdoOutcome::NotMine);
}

#[test]
fn event_driven_rpdo_applies_at_once_with_sign() {
    let mut od = od();
    let mut s = rpdo1();
    s.transmission = TransmissionType::EventProfile;
    configure(&mut od, &s);
    let mut e = PdoEngine::from_od(&od);
    let f = CanFrame::from_raw(0x203, &[0x06, 0x00, 0xFE, 0xFF, 0xFF, 0xFF]).unwrap();
    assert_eq!(
        e.on_rpdo(&f, &mut od),
        RpdoOutcome::Applied(vec![CW, TARGET])
    );
    assert_eq!(od.get::<i32>(TARGET), Ok(-2));
}

#[test]
fn event_driven_tpdo_on_change_with_inhibit_and_timer() {
    let ms = Duration::from_millis;
    let mut od = od();
    let mut s = tpdo1(TransmissionType::EventProfile);
    s.inhibit_100us = 100; // 10 ms
    s.event_timer_ms = 50;
    configure(&mut od, &s);
    let mut e = PdoEngine::from_od(&od);
    assert_eq!(e.poll(&od, ms(0)).len(), 1, "initial transmission");
    assert!(e.poll(&od, ms(1)).is_empty());
    od.put(POS, 1i32).unwrap();
    assert!(e.poll(&od, ms(9)).is_empty(), "inhibited");
    assert_eq!(e.poll(&od, ms(10)).len(), 1);
    assert!(e.poll(&od, ms(59)).is_empty());
    assert_eq!(e.poll(&od, ms(60)).len(), 1, "event timer");
    assert_eq!(
        e.tpdo_frame(&od, Pdo::tpdo(1).unwrap())
            .unwrap()
            .to_string(),
        "183#000001000000"
    );
}

proptest! {
    #[test]
    fn pack_unpack_round_trip(
        widths in proptest::collection::vec(1u8..=32, 1..=8),
        seed in any::<u64>(),
    ) {
        let mut total = 0u32;
        let entries: Vec<MappingEntry> = widths
            .iter()
            .take_while(|w| { total += u32::from(**w); total <= 64 })
            .enumerate()
            .map(|(i, w)| MappingEntry::new(ObjectAddr::new(0x2000 + i as u16, 0), *w))
            .collect();
        let m = PdoMapping::new(entries.clone()).unwrap();
        let values: Vec<u64> = entries
            .iter()
            .enumerate()
            .map(|(i, e)| seed.rotate_left(i as u32 * 7) & super::mask(e.bits))
            .collect();
        let (bytes, len) = m.pack(&values).unwrap();
        let mut slots = [0u64; 8];
        prop_assert_eq!(m.unpack_into(&bytes[..len], &mut slots), Some(values.len()));
        prop_assert_eq!(&slots[..values.len()], &values[..]);
        prop_assert_eq!(m.unpack(&bytes[..len]), Some(values));
    }

    #[test]
    fn rpdo_with_any_payload_never_panics(data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let mut od = od();
        configure(&mut od, &rpdo1());
        let mut e = PdoEngine::from_od(&od);
        let f = CanFrame::from_raw(0x203, &data).unwrap();
        let _ = e.on_rpdo(&f, &mut od);
        let _ = e.on_sync(&mut od, Duration::ZERO);
    }

    #[test]
    fn check_write_takes_any_bytes(index in 0x1400u16..0x1C00, sub in 0u8..10, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let od = od();
        let _ = check_write(&od, ObjectAddr::new(index, sub), &data);
    }
}
