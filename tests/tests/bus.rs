//! The simulated arm as its own process (`marcha sim --iface vcan0`), seen on the wire by
//! `candump -L`: alone it boots and beats; with the driver as master (`driver::CanopenArm` on
//! `canopen::SocketCanBus`) the bus carries SYNC at the configured rate (250 Hz in
//! config/arm/manfred.toml) and, per SYNC, the RPDOs and TPDOs of the bus contract
//! (ARCHITECTURE.md), every frame accounted for. Prints the SYNC period's jitter, how soon the
//! drives answer, how much CPU the two processes got, and where it was measured.
//!
//! Needs a kernel vcan interface: run through tests/vcan/run-tests.sh (tests/run.sh does).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use canopen::cia402::{Command, State};
use driver::{Arm, Phase};
use e2e::buslog::{LoggedFrame, SYNC, answers, intervals, times_of};
use e2e::candump::Candump;
use e2e::master::Master;
use e2e::process::SimProcess;
use e2e::sched::SchedTimes;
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

/// The capture covers 3 s of holding, then the quick stop the drop of the arm sends, then
/// the master's silence: it ends 300 ms after the last SYNC, so every SYNC in it has been
/// answered and a missing answer is a lost one, not a late one. What the driver sends is
/// checked exactly (one SYNC, then every drive's RPDO1 and RPDO2, each cycle), and so are the
/// drives' answers (one TPDO1 and TPDO2 per drive per SYNC, in order, none lost); the timing
/// (period, how soon answers come) is checked with bounds a starved emulated guest meets and
/// printed beside the scheduler's figures for the two processes.
#[test]
fn driver_as_master_syncs_every_4_ms_and_each_sync_carries_the_contracted_pdos() {
    let _bus = vcan::serial();
    let sim = ok(SimProcess::start(&[], Duration::from_secs(30)));
    let master = ok(Master::start(e2e::master::Watchdogs::TOLERANT));
    let period = master.period();
    assert_eq!(period, Duration::from_millis(4), "manfred.toml: 250 Hz");
    ok(master.bring_up_and_hold(Duration::from_secs(20)));
    let sim_pid = sim.process.pid();
    let sched0 = (ok(SchedTimes::of(sim_pid)), ok(SchedTimes::of_self()));
    let errors_before = master.arm.state().bus_errors;
    let dump = ok(Candump::start(Duration::from_secs(20)));
    let dump_sched0 = ok(SchedTimes::of(dump.pid()));
    let began = Instant::now();
    std::thread::sleep(Duration::from_secs(3));
    let state = master.arm.state();
    // The drop quick-stops the drives (their TPDOs say so) and then the SYNCs end.
    drop(master);
    std::thread::sleep(Duration::from_millis(300));
    let sched1 = (ok(SchedTimes::of(sim_pid)), ok(SchedTimes::of_self()));
    let dump_sched = ok(SchedTimes::of(dump.pid())).since(&dump_sched0);
    let frames = ok(dump.stop());
    let span = began.elapsed();
    let out = ok(sim.stop(Duration::from_secs(20)));
    println!(
        "scheduling on {} over the capture ({:.2} s, {} CPUs): the sim {}; the driver (this \
         process, with the capture's reader) {}; candump {}",
        vcan::place(),
        span.as_secs_f64(),
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        sched1.0.since(&sched0.0).percent_of(span),
        sched1.1.since(&sched0.1).percent_of(span),
        dump_sched.percent_of(span),
    );
    if let Some(line) = out.iter().find(|l| l.contains("marcha sim: stopped")) {
        println!("{line}");
    }
    if state.phase != Phase::Holding {
        let gaps: Vec<String> = NODES
            .iter()
            .map(|n| {
                let t = times_of(&frames, 0x700 + n);
                let longest = intervals(&t).into_iter().fold(0.0, f64::max);
                format!("node {n} {:.1} ms", longest * 1e3)
            })
            .collect();
        panic!(
            "not holding 3 s after bring-up: {:?}; longest heartbeat gaps in the capture: {}; \
             the sim printed:\n{}",
            state.phase,
            gaps.join(", "),
            out.join("\n")
        );
    }

    let kept = keep(&frames, "bus-capture.txt");
    println!("the capture, in time-stamp order: {}", kept.display());

    let sync_t = times_of(&frames, SYNC);
    // The first cycle of the stop: the SYNC before the first RPDO1 that is not "enable
    // operation". The SYNCs before it are holding cycles.
    let stop_at = frames
        .iter()
        .find(|f| {
            f.id & !0x7F == 0x200
                && Command::decode(first_word(f), 0) != Some(Command::EnableOperation)
        })
        .map(|f| f.time)
        .expect("the quick stop of the drop in the capture");
    let stop = sync_t.iter().filter(|t| **t < stop_at).count() - 1;
    let hold = &sync_t[..=stop];
    let periods: Vec<f64> = intervals(hold);
    let p = Summary::of(&periods)
        .expect("SYNCs while holding")
        .scaled(1e3);
    let jitter: Vec<f64> = periods.iter().map(|d| (d - 0.004).abs()).collect();
    let j = Summary::of(&jitter).unwrap().scaled(1e3);
    println!(
        "SYNC while holding, over {:.2} s: {} frames; period ms: {p}",
        hold[stop] - hold[0],
        hold.len()
    );
    println!(
        "SYNC jitter |period - 4 ms| ms: median {:.3}, p99 {:.3}, max {:.3}; control-loop overruns {}",
        j.median, j.p99, j.max, state.overruns
    );

    // The master, exactly: each cycle it writes SYNC, then every drive's RPDO1 and RPDO2 in
    // joint order (crates/driver/src/controller: send_cycle), so its frames on the wire are
    // that sequence over and over, minus the frames the bus refused (ENOBUFS when the guest's
    // kernel queue is full), which the driver counts. Walk the holding cycles' frames along
    // the sequence: every frame skipped must be a refused one. (A cycle refused whole is not
    // seen; it counts like a cycle the loop lost to an overrun.)
    let refused = state.bus_errors - errors_before;
    let cycle: Vec<u32> = std::iter::once(SYNC)
        .chain(NODES.iter().flat_map(|n| [0x200 + n, 0x300 + n]))
        .collect();
    let master_frames: Vec<&LoggedFrame> = frames
        .iter()
        .filter(|f| cycle.contains(&f.id))
        .skip_while(|f| f.id != SYNC)
        .collect();
    let mut at = 0usize;
    let mut skipped = Vec::new();
    for f in master_frames.iter().take_while(|f| f.time < stop_at) {
        while cycle[at] != f.id {
            skipped.push((f.time, cycle[at]));
            at = (at + 1) % cycle.len();
        }
        at = (at + 1) % cycle.len();
    }
    println!(
        "master frames missing from the holding cycles: {}; sends the bus refused meanwhile \
         (driver's count): {refused}",
        skipped.len()
    );
    if let Some(&(t, id)) = skipped.get(refused as usize) {
        panic!(
            "{} master frames missing from holding cycles, {refused} sends refused: 0x{id:03X} \
             due before {t:.6} s was never sent; the capture there:\n{}",
            skipped.len(),
            around(&frames, t)
        );
    }
    // Contents: enable operation in CSP while holding (up to `stop_at` by its definition),
    // then only the quick stop.
    for f in &master_frames {
        let base = f.id & !0x7F;
        if base == 0x200 || base == 0x300 {
            assert_eq!(
                f.data.len(),
                if base == 0x200 { 7 } else { 8 },
                "size: {f:X?}"
            );
        }
        if base == 0x200 {
            assert_eq!(f.data[2], 8, "RPDO1 mode CSP: {f:X?}");
            if f.time >= stop_at {
                assert_eq!(
                    Command::decode(first_word(f), 0),
                    Some(Command::QuickStop),
                    "RPDO1 after the quick stop at {stop_at:.6} s: {f:X?}"
                );
            }
        }
    }

    // The drives, exactly: each SYNC answered by one TPDO1 and one TPDO2 per drive, in
    // order, none lost; operation enabled in CSP up to the stop's SYNC, stopped at the end.
    let mut latency = Vec::new();
    let mut within = 0usize;
    // Answers at the start to SYNCs from before the capture: how far behind the sim was.
    let mut behind = 0usize;
    for n in NODES {
        for base in [0x180, 0x280] {
            let id = base + n;
            let a = answers(&frames, id).unwrap_or_else(|e| panic!("{e}"));
            behind = behind.max(a.early);
            let mine: Vec<&LoggedFrame> = frames.iter().filter(|f| f.id == id).collect();
            for (k, f) in mine[a.early..].iter().enumerate() {
                assert_eq!(
                    f.data.len(),
                    if base == 0x180 { 7 } else { 8 },
                    "size: {f:X?}"
                );
                if base == 0x180 && k <= stop {
                    assert_eq!(
                        State::from_statusword(first_word(f)),
                        Some(State::OperationEnabled),
                        "TPDO1 answering SYNC #{k} (the stop from #{stop}): {f:X?}"
                    );
                    assert_eq!(f.data[2], 8, "TPDO1 modes display CSP: {f:X?}");
                }
            }
            if base == 0x180 {
                let last = mine.last().expect("answers");
                assert_ne!(
                    State::from_statusword(first_word(last)),
                    Some(State::OperationEnabled),
                    "node {n}'s last TPDO1, after the quick stop: {last:X?}"
                );
            }
            within += a
                .latency
                .iter()
                .zip(sync_t.iter().skip(1).chain([&f64::INFINITY]))
                .zip(&sync_t)
                .filter(|((l, next), s)| *s + *l < **next)
                .count();
            latency.extend(a.latency);
        }
    }
    let l = Summary::of(&latency).expect("answers").scaled(1e3);
    let within = within as f64 / latency.len() as f64;
    println!(
        "TPDO answers, SYNC to answer ms: {l}; answered before the next SYNC: {:.1} %; the sim \
         was {behind} SYNCs behind when the capture began",
        100.0 * within
    );

    // Timing: bounds a starved guest meets (the figures above say how starved). A late cycle
    // restarts the loop's schedule, so a starved guest loses cycles: mean periods of 4.02 to
    // 4.29 ms in CI-like runs, 5.85 ms with two builds running beside the guest. The median
    // says the configured rate (one cycle per period of a simulated clock is checked in
    // crates/driver/tests/threaded.rs).
    assert!(
        hold.len() >= 500,
        "{} SYNCs in 3 s at 250 Hz (750 expected)",
        hold.len()
    );
    assert!(
        (p.median - 4.0).abs() < 0.25,
        "SYNC period median {} ms, configured 4 ms",
        p.median
    );
    assert!(p.mean < 4.0 * 1.5, "SYNC period mean {} ms", p.mean);
    // The sim answers a SYNC as soon as it reads it: whenever it is not behind, within the
    // cycle (96 % of the answers in a guest run where the sim used 63 % of a CPU; 31 % in one
    // where it used 77 % and ran behind, 489 physics overruns in 5.7 s). A sim that answered
    // a cycle late would not.
    assert!(
        within >= 0.05,
        "only {:.1} % of the answers came before the next SYNC (SYNC to answer ms: {l})",
        100.0 * within
    );
    for n in NODES {
        let hb = period_ms(&frames, 0x700 + n);
        assert!(
            (hb.median - 20.0).abs() < 2.0,
            "node {n} heartbeat period {hb}"
        );
    }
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

/// Writes the capture to `name` in the tests' scratch directory (target/tmp), one
/// `time id#data` per line, for a look after a failure; returns the path.
fn keep(frames: &[LoggedFrame], name: &str) -> std::path::PathBuf {
    use std::io::Write;
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let mut out = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    for f in frames {
        writeln!(out, "{:.6} {:03X}#{:02X?}", f.time, f.id, f.data).unwrap();
    }
    out.flush().unwrap();
    path
}

/// The frames from 8 ms before `t` to 12 ms after it, one `time id#data` per line.
fn around(frames: &[LoggedFrame], t: f64) -> String {
    frames
        .iter()
        .filter(|f| (t - 0.008..t + 0.012).contains(&f.time))
        .map(|f| format!("  {:.6} {:03X}#{:02X?}", f.time, f.id, f.data))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The PDO's first word: RPDO1's controlword, TPDO1's statusword (the bus contract maps
/// them first).
fn first_word(f: &LoggedFrame) -> u16 {
    u16::from_le_bytes([f.data[0], f.data[1]])
}
