//! Interoperability with a third-party CANopen implementation, python-canopen (PyPI, pinned in
//! tests/interop/venv.sh), over real frames, both ways: its `BaseNode402` master drives
//! `marcha sim` (tests/interop/pycanopen_master.py says what it checks), and our driver brings
//! up and moves six CiA 402 drives built on its `LocalNode` (tests/interop/pycanopen_drive.py).
//! Prints every check and its figures, and where they were measured; fails on any miss, never
//! skips.
//!
//! Needs a kernel vcan interface and the venv: run through tests/run.sh (venv.sh, then
//! tests/vcan/run-tests.sh).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use arm_model::ArmConfig;
use canopen::sdo::SdoBlockClient;
use canopen::{NodeId, ObjectAddr, SystemClock};
use driver::{Arm, DriveState, Phase};
use e2e::master::{Master, Watchdogs, joint_move};
use e2e::process::SimProcess;
use e2e::{arm_config_path, interop, vcan};

fn ok<T>(r: Result<T, e2e::E2eError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

const DEVICE_NAME: ObjectAddr = ObjectAddr::new(0x1008, 0);
const PRODUCER_HEARTBEAT: ObjectAddr = ObjectAddr::new(0x1017, 0);

/// Our block client on the bus: node `node`'s device name by block upload, and its heartbeat
/// time written back unchanged by block download. Against a server without block transfers
/// (python-canopen's LocalNode) it falls back to plain ones.
fn block_transfers(node: u8, what: &str) -> String {
    let mut bus = ok(vcan::open());
    let clock = SystemClock::new();
    let node = NodeId::new(node).unwrap();
    let mut c = SdoBlockClient::new(node).with_timeout(Duration::from_secs(2));
    let t = Instant::now();
    let name = c
        .upload(&mut bus, &clock, DEVICE_NAME)
        .unwrap_or_else(|e| panic!("{what}: block upload of 0x1008: {e}"));
    let heartbeat = c
        .upload(&mut bus, &clock, PRODUCER_HEARTBEAT)
        .unwrap_or_else(|e| panic!("{what}: block upload of 0x1017: {e}"));
    c.download(&mut bus, &clock, PRODUCER_HEARTBEAT, &heartbeat)
        .unwrap_or_else(|e| panic!("{what}: block download of 0x1017: {e}"));
    let name = String::from_utf8_lossy(&name).into_owned();
    println!(
        "  our SdoBlockClient against {what}, {node}: 0x1008 {name:?}, 0x1017 {heartbeat:02X?} \
         read and written back, {:.0} ms",
        t.elapsed().as_secs_f64() * 1000.0
    );
    name
}

/// python-can's cyclic sends (python-canopen's SYNC producer, heartbeat, `PdoMap.start`) go
/// through the kernel's broadcast manager: the guest must have can-bcm loaded (issue 21).
#[test]
fn python_can_cyclic_sends_reach_the_bus() {
    let _bus = vcan::serial();
    let python = ok(interop::python());
    let p = ok(interop::spawn(
        &python,
        &interop::script("pycan_cyclic.py"),
        &["--iface".to_owned(), vcan::iface()],
    ));
    ok(interop::finish(p, Duration::from_secs(60)));
}

#[test]
fn a_third_party_master_drives_the_simulated_arm() {
    let _bus = vcan::serial();
    let python = ok(interop::python());
    let config = ArmConfig::load(arm_config_path()).unwrap();
    let eds = tempfile::tempdir().unwrap();
    let sim = ok(SimProcess::start(
        &["--eds".into(), eds.path().display().to_string()],
        Duration::from_secs(30),
    ));
    let mut args = vec![
        "--iface".to_owned(),
        vcan::iface(),
        "--increments-per-rad".to_owned(),
        config.joints[0].increments_per_rad.to_string(),
    ];
    for (i, j) in config.joints.iter().enumerate() {
        let file = eds.path().join(format!("joint{}_{}.eds", i + 1, j.name));
        assert!(
            file.is_file(),
            "marcha sim --eds wrote no {}",
            file.display()
        );
        args.push("--node".into());
        args.push(format!("{}={}", j.node_id, file.display()));
    }
    println!(
        "python-canopen master against marcha sim on {} ({})",
        vcan::place(),
        sim.ready
    );
    let t0 = Instant::now();
    let p = ok(interop::spawn(
        &python,
        &interop::script("pycanopen_master.py"),
        &args,
    ));
    let result = interop::finish(p, Duration::from_secs(300));
    let took = t0.elapsed();
    let name = block_transfers(
        config.joints[0].node_id,
        "marcha sim (block transfers with CRC)",
    );
    assert_eq!(name, "Marcha simulated servo drive");
    let sim_output = sim.stop(Duration::from_secs(20));
    println!("python-canopen master: {:.1} s", took.as_secs_f64());
    if let Ok(lines) = &sim_output {
        for l in lines
            .iter()
            .filter(|l| l.contains("stopped after") || l.contains("node"))
        {
            println!("  sim | {l}");
        }
    }
    ok(result);
    ok(sim_output);
}

/// Our driver's cycle against the Python drives: 25 Hz, not 250. Python on the emulated guest
/// handles about a thousand frames a second (issue 21); at 25 Hz the drives see a SYNC and
/// twelve RPDOs per cycle and send twelve TPDOs, about 630 frames a second.
const PEER_CYCLE_RATE: f64 = 25.0;

#[test]
fn our_driver_brings_up_and_moves_a_third_party_drive() {
    let _bus = vcan::serial();
    let python = ok(interop::python());
    let mut config = ArmConfig::load(arm_config_path()).unwrap();
    // EDS files for the Python drives: the simulated drives' (any CiA 402 EDS with the bus
    // contract's objects would do), written by `marcha sim --eds`.
    let eds = tempfile::tempdir().unwrap();
    let mut sim_eds = std::process::Command::new(ok(e2e::process::marcha_binary()));
    sim_eds
        .arg("sim")
        .arg("--arm")
        .arg(arm_config_path())
        .arg("--eds")
        .arg(eds.path());
    let mut p = ok(e2e::process::Process::spawn(sim_eds));
    let status = ok(p.wait(Duration::from_secs(60)));
    assert!(status.success(), "marcha sim --eds: {:?}", p.output());
    let mut args = vec!["--iface".to_owned(), vcan::iface()];
    for (i, j) in config.joints.iter().enumerate() {
        let file = eds.path().join(format!("joint{}_{}.eds", i + 1, j.name));
        args.push("--node".into());
        args.push(format!("{}={}", j.node_id, file.display()));
    }
    let mut drive = ok(interop::spawn(
        &python,
        &interop::script("pycanopen_drive.py"),
        &args,
    ));
    ok(drive.wait_for_line("pycanopen drive: ready", Duration::from_secs(60)));
    let name = block_transfers(
        config.joints[0].node_id,
        "a python-canopen LocalNode (no blocks)",
    );
    assert_eq!(name, "Marcha simulated servo drive");

    // python-canopen's LocalNode drives run no homing: their positions count as absolute.
    for j in &mut config.joints {
        j.encoder = arm_model::Encoder::Absolute;
    }
    config.bus.cycle_rate = PEER_CYCLE_RATE;
    config.recorder.sample_period = Duration::from_millis(40);
    config.heartbeat.drive_producer = Duration::from_millis(100);
    let t0 = Instant::now();
    let master = ok(Master::start_with(config, Watchdogs::TOLERANT));
    let hold = master.bring_up_and_hold(Duration::from_secs(60));
    let hold = match hold {
        Ok(s) => s,
        Err(e) => {
            let _ = drive.signal("TERM");
            let _ = drive.wait(Duration::from_secs(10));
            panic!(
                "{e}\nthe Python drives said:\n{}",
                drive.output().join("\n")
            );
        }
    };
    println!(
        "our driver against python-canopen LocalNode drives on {}: bring-up and enable in {:.1} s, \
         {} Hz cycle",
        vcan::place(),
        t0.elapsed().as_secs_f64(),
        PEER_CYCLE_RATE
    );
    assert!(
        hold.drives
            .iter()
            .all(|d| *d == DriveState::OperationEnabled),
        "{:?}",
        hold.drives
    );

    // Joint 1 by +0.1 rad in 2 s, streamed in CSP one setpoint per SYNC.
    let q0 = hold.position;
    let mut q1 = q0;
    q1[0] += 0.1;
    let trajectory = ok(joint_move(
        &q0,
        &q1,
        Duration::from_secs(2),
        master.period(),
    ));
    ok(master.track(trajectory, Duration::from_secs(60)));
    let settled = ok(
        master.wait("joint 1 at the target", Duration::from_secs(5), |s| {
            (s.position[0] - q1[0]).abs() < 1e-4
        }),
    );
    let error = (settled.position - q1).amax();
    println!(
        "  CSP move of joint 1 by +0.1 rad: ends {:.3} mrad from the target (all joints)",
        error * 1000.0
    );
    assert!(
        error < 1e-3,
        "moved to {:?}, wanted {:?}",
        settled.position,
        q1
    );

    // Quick stop: every drive to Quick Stop Active (0x605A = 6, written at bring-up).
    master.arm.quick_stop().unwrap();
    let stopped = ok(master.wait("quick stop", Duration::from_secs(10), |s| {
        matches!(s.phase, Phase::QuickStopped { .. })
            && s.drives.iter().all(|d| *d == DriveState::QuickStopActive)
    }));
    println!("  quick stop: {} ({:?})", stopped.phase, stopped.drives[0]);
    drop(master);

    ok(drive.signal("TERM"));
    ok(drive.wait(Duration::from_secs(20)));
    let out = drive.output();
    for l in out
        .iter()
        .filter(|l| l.contains("pycanopen drive") || l.contains("  node"))
    {
        println!("  | {l}");
    }
    assert!(
        out.iter()
            .filter(|l| l.contains("QUICK STOP ACTIVE, statusword 0x0617"))
            .count()
            == 6,
        "every Python drive halted in quick stop active with bit 10: {out:#?}"
    );
}
