//! The simulated arm as its own process (`marcha sim --iface vcan0`), seen on the wire by
//! `candump -L`: alone it boots and beats; with the driver as master (`driver::CanopenArm` on
//! `canopen::SocketCanBus`) the bus carries SYNC at the configured rate (250 Hz in
//! config/arm/manfred.toml) and, per SYNC, the RPDOs and TPDOs of the bus contract
//! (ARCHITECTURE.md). Prints the SYNC period's jitter and where it was measured.
//!
//! Needs a kernel vcan interface: run through sim/vcan/run-tests.sh (tests/run.sh does).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::time::Duration;

use driver::{Arm, Phase};
use e2e::buslog::{LoggedFrame, SYNC, intervals, sync_windows, times_of};
use e2e::candump::Candump;
use e2e::master::Master;
use e2e::process::SimProcess;
use e2e::stats::Summary;
use e2e::vcan;

const NODES: [u32; 6] = [1, 2, 3, 4, 5, 6];
const MASTER_HEARTBEAT: u32 = 0x77F;

fn ok<T>(r: Result<T, e2e::E2eError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

fn by_id(frames: &[LoggedFrame]) -> BTreeMap<u32, usize> {
    let mut m = BTreeMap::new();
    for f in frames {
        *m.entry(f.id).or_insert(0) += 1;
    }
    m
}

fn period_ms(frames: &[LoggedFrame], id: u32) -> Summary {
    let t = times_of(frames, id);
    Summary::of(&intervals(&t))
        .unwrap_or_else(|| panic!("fewer than two frames 0x{id:03X} in the log"))
        .scaled(1e3)
}

#[test]
fn sim_alone_boots_once_per_drive_and_beats_every_20_ms() {
    let _bus = vcan::serial();
    let dump = ok(Candump::start(Duration::from_secs(20)));
    let sim = ok(SimProcess::start(&[], Duration::from_secs(30)));
    println!("{}", sim.ready);
    std::thread::sleep(Duration::from_millis(1500));
    let out = ok(sim.stop(Duration::from_secs(20)));
    let frames = ok(dump.stop());
    let counts = by_id(&frames);
    println!("sim alone on {}: frames by id {counts:X?}", vcan::place());
    for n in NODES {
        let id = 0x700 + n;
        let mine: Vec<&LoggedFrame> = frames.iter().filter(|f| f.id == id).collect();
        assert!(
            !mine.is_empty(),
            "node {n}: nothing on 0x{id:03X}; sim said {out:?}"
        );
        // Boot-up (NMT state 0) first and once, then heartbeats in pre-operational (0x7F).
        assert_eq!(
            mine[0].data,
            vec![0x00],
            "node {n}: first frame is its boot-up"
        );
        assert_eq!(
            mine.iter().filter(|f| f.data == [0x00]).count(),
            1,
            "node {n}: one boot-up"
        );
        assert!(
            mine[1..].iter().all(|f| f.data == [0x7F]),
            "node {n}: heartbeats say pre-operational"
        );
        let p = period_ms(&frames, id);
        println!("  node {n} heartbeat period ms: {p}");
        assert!(
            mine.len() >= 30,
            "node {n}: {} heartbeats in 1.5 s",
            mine.len()
        );
        assert!(
            (p.median - 20.0).abs() < 2.0,
            "node {n}: heartbeat period median {} ms, configured 20 ms",
            p.median
        );
    }
    let others: Vec<&LoggedFrame> = frames
        .iter()
        .filter(|f| !(0x701..=0x706).contains(&f.id))
        .collect();
    assert!(
        others.is_empty(),
        "without a master the drives send only boot-ups and heartbeats; also {:X?}",
        &others[..others.len().min(10)]
    );
}

#[test]
fn driver_as_master_syncs_every_4_ms_and_each_sync_carries_the_contracted_pdos() {
    let _bus = vcan::serial();
    let sim = ok(SimProcess::start(&[], Duration::from_secs(30)));
    let master = ok(Master::start(e2e::master::Watchdogs::TOLERANT));
    let period = master.period();
    assert_eq!(period, Duration::from_millis(4), "manfred.toml: 250 Hz");
    ok(master.bring_up_and_hold(Duration::from_secs(20)));
    let dump = ok(Candump::start(Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(3));
    let frames = ok(dump.stop());
    let state = master.arm.state();
    assert_eq!(state.phase, Phase::Holding, "still holding after 3 s");
    drop(master);
    ok(sim.stop(Duration::from_secs(20)));

    let counts = by_id(&frames);
    let sync_t = times_of(&frames, SYNC);
    let periods: Vec<f64> = intervals(&sync_t);
    let p = Summary::of(&periods).expect("SYNC in the log").scaled(1e3);
    let jitter: Vec<f64> = periods.iter().map(|d| (d - 0.004).abs()).collect();
    let j = Summary::of(&jitter).unwrap().scaled(1e3);
    println!(
        "SYNC on {} over {:.2} s: {} frames; period ms: {p}",
        vcan::place(),
        sync_t.last().unwrap() - sync_t[0],
        sync_t.len()
    );
    println!(
        "SYNC jitter |period - 4 ms| ms: median {:.3}, p99 {:.3}, max {:.3}; control-loop overruns {}",
        j.median, j.p99, j.max, state.overruns
    );
    assert!(
        sync_t.len() >= 600,
        "{} SYNCs in 3 s at 250 Hz (750 expected)",
        sync_t.len()
    );
    assert!(
        (p.median - 4.0).abs() < 0.25,
        "SYNC period median {} ms, configured 4 ms",
        p.median
    );
    assert!(p.mean < 4.0 * 1.1, "SYNC period mean {} ms", p.mean);

    // The contract's PDOs: sizes and contents (holding: CSP, operation enabled).
    for f in &frames {
        let n = f.id & 0x7F;
        let expect = match f.id & !0x7F {
            0x180 | 0x200 => 7,
            0x280 | 0x300 => 8,
            _ => continue,
        };
        assert!(NODES.contains(&n), "PDO from an unknown node: {f:X?}");
        assert_eq!(f.data.len(), expect, "PDO 0x{:03X} size: {f:X?}", f.id);
        match f.id & !0x7F {
            0x180 => {
                let sw = u16::from_le_bytes([f.data[0], f.data[1]]);
                assert_eq!(
                    sw & 0x6F,
                    0x27,
                    "TPDO1 statusword operation enabled: {f:X?}"
                );
                assert_eq!(f.data[2], 8, "TPDO1 modes display CSP: {f:X?}");
            }
            0x200 => {
                let cw = u16::from_le_bytes([f.data[0], f.data[1]]);
                assert_eq!(
                    cw & 0x8F,
                    0x0F,
                    "RPDO1 controlword enable operation: {f:X?}"
                );
                assert_eq!(f.data[2], 8, "RPDO1 mode CSP: {f:X?}");
            }
            _ => {}
        }
    }
    // Per SYNC: every drive's RPDO1 and RPDO2 from the master, TPDO1 and TPDO2 back.
    let windows = sync_windows(&frames);
    let full = &windows[..windows.len() - 1];
    let complete = full
        .iter()
        .filter(|w| {
            NODES.iter().all(|n| {
                [0x180, 0x200, 0x280, 0x300]
                    .iter()
                    .all(|base| w.iter().filter(|f| f.id == base + n).count() == 1)
            })
        })
        .count();
    let fraction = complete as f64 / full.len() as f64;
    println!(
        "SYNC windows with exactly one RPDO1, RPDO2, TPDO1, TPDO2 per drive: {complete} of {} ({:.1} %)",
        full.len(),
        fraction * 100.0
    );
    for n in NODES {
        for base in [0x180, 0x200, 0x280, 0x300] {
            let c = counts.get(&(base + n)).copied().unwrap_or(0);
            assert!(
                c.abs_diff(sync_t.len()) <= 2,
                "0x{:03X}: {c} frames for {} SYNCs",
                base + n,
                sync_t.len()
            );
        }
        let hb = period_ms(&frames, 0x700 + n);
        assert!(
            (hb.median - 20.0).abs() < 2.0,
            "node {n} heartbeat period {hb}"
        );
    }
    assert!(
        fraction >= 0.9,
        "only {:.1} % complete cycles",
        fraction * 100.0
    );
    let mhb = period_ms(&frames, MASTER_HEARTBEAT);
    println!("master heartbeat period ms: {mhb}");
    assert!((mhb.median - 50.0).abs() < 2.0, "master heartbeat {mhb}");
    assert!(
        frames
            .iter()
            .filter(|f| f.id == MASTER_HEARTBEAT)
            .all(|f| f.data == [0x05]),
        "master heartbeat says operational"
    );
}
