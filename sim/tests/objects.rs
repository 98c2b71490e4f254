//! The drives' object dictionaries over SDO (the objects issue 7 lists, with the values
//! the arm's config implies) and as EDS files read back by the canopen crate.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use canopen::sdo::AbortCode;
use canopen::{NodeId, ObjectAddr, SdoError};
use common::Rig;

fn a(index: u16, sub: u8) -> ObjectAddr {
    ObjectAddr::new(index, sub)
}

#[test]
fn sdo_reads_of_the_listed_objects() {
    let mut rig = Rig::new();
    let config = rig.sim.config().clone();
    for (i, j) in config.joints.iter().enumerate() {
        let n = j.node_id;
        let s = j.scale;
        let name = rig.upload(n, a(0x1008, 0)).unwrap(); // segmented transfer
        assert_eq!(
            String::from_utf8(name).unwrap(),
            "Marcha simulated servo drive"
        );
        let checks_u32: [(ObjectAddr, u32); 14] = [
            (a(0x1000, 0), 0x0002_0192),
            (a(0x1018, 2), 0x4D53_0402),
            (a(0x1018, 4), i as u32 + 1),
            (a(0x1016, 1), 0x007F_0000 | 150),
            (a(0x1400, 1), 0x200 + u32::from(n.get())),
            (a(0x1401, 1), 0x300 + u32::from(n.get())),
            (a(0x1800, 1), 0x4000_0180 + u32::from(n.get())),
            (a(0x1801, 1), 0x4000_0280 + u32::from(n.get())),
            (a(0x1600, 1), 0x6040_0010),
            (a(0x1600, 2), 0x6060_0008),
            (a(0x1600, 3), 0x607A_0020),
            (a(0x1A01, 3), 0x603F_0010),
            (a(0x6076, 0), (s.rated_torque() * 1000.0) as u32),
            (
                a(0x6065, 0),
                (j.following_error_window * s.increments_per_rad()).round() as u32,
            ),
        ];
        for (addr, v) in checks_u32 {
            assert_eq!(rig.read_u32(n, addr), v, "{n} {addr}");
        }
        assert_eq!(rig.read_u16(n, a(0x1017, 0)), 20, "{n} heartbeat ms");
        assert_eq!(
            rig.upload(n, a(0x1800, 2)).unwrap(),
            vec![1],
            "{n} TPDO1 every SYNC"
        );
        assert_eq!(
            rig.upload(n, a(0x1A00, 0)).unwrap(),
            vec![3],
            "{n} TPDO1 entries"
        );
        assert_eq!(rig.read_u16(n, a(0x6041, 0)), 0x0740, "{n}");
        assert_eq!(rig.upload(n, a(0x6060, 0)).unwrap(), vec![0], "{n}");
        assert_eq!(rig.upload(n, a(0x6061, 0)).unwrap(), vec![0], "{n}");
        let home = s.position_to_drive(config.start[i]);
        assert_eq!(rig.read_i32(n, a(0x6064, 0)), home, "{n} position actual");
        assert_eq!(rig.read_i32(n, a(0x607A, 0)), home, "{n} target position");
        assert_eq!(rig.read_i32(n, a(0x606C, 0)), 0, "{n}");
        assert_eq!(rig.read_u16(n, a(0x6071, 0)), 0, "{n}");
        assert_eq!(rig.read_u16(n, a(0x6077, 0)), 0, "{n}");
        assert_eq!(rig.read_u16(n, a(0x60B2, 0)), 0, "{n}");
        assert_eq!(rig.read_u16(n, a(0x605A, 0)), 2, "{n}");
        assert_eq!(rig.read_u16(n, a(0x6066, 0)), 20, "{n}");
        assert_eq!(
            rig.read_u16(n, a(0x6072, 0)),
            (j.torque_max / s.rated_torque() * 1000.0) as u16
        );
        assert_eq!(
            rig.read_i32(n, a(0x607D, 1)),
            s.position_to_drive(j.position_min),
            "{n}"
        );
        assert_eq!(
            rig.read_i32(n, a(0x607D, 2)),
            s.position_to_drive(j.position_max),
            "{n}"
        );
        assert_eq!(rig.read_u16(n, a(0x603F, 0)), 0, "{n}");
        assert_eq!(
            rig.read_u32(n, a(0x6502, 0)),
            0x3A0,
            "{n} homing, CSP, CSV, CST"
        );
    }
}

#[test]
fn sdo_refusals_carry_the_right_abort_codes() {
    let mut rig = Rig::new();
    let n = rig.nodes[0];
    let abort = |r: Result<(), SdoError>| match r {
        Err(SdoError::ServerAbort { code, .. }) => code,
        other => panic!("expected an abort, got {other:?}"),
    };
    assert_eq!(
        abort(rig.download(n, a(0x6041, 0), &[0, 0])),
        AbortCode::ReadOnly
    );
    assert_eq!(
        abort(rig.download(n, a(0x6060, 0), &[3])),
        AbortCode::InvalidValue
    );
    assert_eq!(
        abort(rig.download(n, a(0x6060, 0), &[1])),
        AbortCode::InvalidValue
    );
    assert_eq!(
        abort(rig.download(n, a(0x2000, 0), &[1])),
        AbortCode::NoObject
    );
    assert_eq!(
        abort(rig.download(n, a(0x607D, 3), &[0; 4])),
        AbortCode::NoSubIndex
    );
    assert_eq!(
        abort(rig.download(n, a(0x6040, 0), &[0; 4])),
        AbortCode::LengthMismatch
    );
    assert!(matches!(
        rig.upload(n, a(0x6083, 0)),
        Err(SdoError::ServerAbort {
            code: AbortCode::NoObject,
            ..
        })
    ));
    // A mapping cannot change while the PDO is valid (CiA 301 remapping rules).
    assert_eq!(
        abort(rig.download(n, a(0x1A00, 1), &0x6064_0020u32.to_le_bytes())),
        AbortCode::UnsupportedAccess
    );
    // Supported modes are accepted, and shown in 0x6061.
    rig.download(n, a(0x6060, 0), &[10]).unwrap();
    assert_eq!(rig.upload(n, a(0x6061, 0)).unwrap(), vec![10]);
}

#[test]
fn eds_files_are_written_and_read_back() {
    let (config, _) = common::config();
    let dir = tempfile::tempdir().unwrap();
    let files = sim::write_eds(dir.path(), &config, &[]).unwrap();
    assert_eq!(files.len(), 6);
    for (i, (path, j)) in files.iter().zip(&config.joints).enumerate() {
        assert_eq!(
            path.file_name().unwrap().to_str().unwrap(),
            format!("joint{}_{}.eds", i + 1, j.name)
        );
        let text = std::fs::read_to_string(path).unwrap();
        let back = canopen::od::eds::read(&text, j.node_id).unwrap();
        let built = sim::drive::dictionary::build(&config, j, i as u32 + 1);
        assert_eq!(back, built, "{}", path.display());
        // Read at another node id, the PDO identifiers follow it.
        let other = canopen::od::eds::read(&text, NodeId::new(42).unwrap()).unwrap();
        assert_eq!(other.get::<u32>(a(0x1800, 1)), Ok(0x4000_0180 + 42));
        assert_eq!(other.get::<u32>(a(0x6502, 0)), Ok(0x3A0));
    }
}
