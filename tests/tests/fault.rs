//! A fault through real frames: the simulated arm's process (`marcha sim --iface vcan0`) is
//! killed with SIGKILL in the middle of a replay streamed in CSP; the driver must report the
//! lost drives (heartbeat or process data) and stop within 100 ms. Prints the time from the
//! kill to the stop and where it was measured, and any attempt a stalled guest spoiled before
//! the kill (see [`ATTEMPTS`]).
//!
//! Needs a kernel vcan interface: run through tests/vcan/run-tests.sh (tests/run.sh does).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use canopen::Clock;
use driver::{Arm, Phase, StopReason};
use e2e::master::{Master, StateLog, joint_move};
use e2e::process::SimProcess;
use e2e::vcan;

fn ok<T>(r: Result<T, e2e::E2eError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

/// Attempts at most. The watchdogs are tight (15 cycles, 80 ms), so a guest the host stalls
/// for longer than 60 ms stops the arm before the kill (or fails its bring-up), and that stop,
/// the watchdog doing its job, says nothing about the kill: such an attempt is reported and
/// made again with a fresh simulator and driver. Any failure after the kill fails at once, and
/// the last attempt fails on anything.
const ATTEMPTS: u32 = 3;

#[test]
fn killing_the_sim_mid_replay_stops_the_arm_within_100_ms() {
    let _bus = vcan::serial();
    for attempt in 1..=ATTEMPTS {
        if kill_mid_replay(attempt) {
            return;
        }
    }
}

/// One attempt: `false` when bring-up failed or the arm stopped on a watchdog before the kill
/// and attempts are left.
fn kill_mid_replay(attempt: u32) -> bool {
    let mut sim = ok(SimProcess::start(&[], Duration::from_secs(30)));
    let master = ok(Master::start(e2e::master::Watchdogs::FAULT_DETECTION));
    let hold = match master.bring_up_and_hold(Duration::from_secs(20)) {
        Ok(hold) => hold,
        Err(e) if attempt < ATTEMPTS => {
            println!(
                "attempt {attempt} of {ATTEMPTS} on {}: bring-up failed ({e}; control-loop \
                 overruns {}): again",
                vcan::place(),
                master.arm.state().overruns
            );
            drop(master);
            ok(sim.stop(Duration::from_secs(20)));
            return false;
        }
        Err(e) => panic!("{e}"),
    };
    // A 4 s move of the first three joints, the kind of CSP stream a replay is.
    let q0 = hold.position;
    let mut q1 = q0;
    q1[0] += 0.5;
    q1[1] += 0.2;
    q1[2] -= 0.3;
    let trajectory = ok(joint_move(
        &q0,
        &q1,
        Duration::from_secs(4),
        master.period(),
    ));
    let log = StateLog::start(master.arm.clone());
    let mid = ok(master.track_until(trajectory, 0.25, Duration::from_secs(20)));
    if let Phase::QuickStopped {
        reason: reason @ (StopReason::HeartbeatLost { .. } | StopReason::StaleProcessData { .. }),
    } = mid.phase
        && attempt < ATTEMPTS
    {
        println!(
            "attempt {attempt} of {ATTEMPTS} on {}: the arm stopped before the kill ({reason}; \
             control-loop overruns {}): the guest stalled; again",
            vcan::place(),
            mid.overruns
        );
        drop(log);
        drop(master);
        ok(sim.stop(Duration::from_secs(20)));
        return false;
    }
    assert_eq!(
        mid.phase,
        Phase::Tracking,
        "tracking before the kill: {}",
        mid.phase
    );

    let killed_at = master.clock.now();
    ok(sim.process.kill());
    let stopped = ok(
        master.wait("the stop after the kill", Duration::from_secs(5), |s| {
            matches!(s.phase, Phase::QuickStopped { .. })
        }),
    );
    let observed = master.clock.now().saturating_sub(killed_at);
    let states = log.finish();
    // The first published state in the stopped phase: its time stamp is the cycle that
    // decided the stop (on the master's clock, the same the kill time was read from).
    let first = states
        .iter()
        .find(|s| s.time >= killed_at && matches!(s.phase, Phase::QuickStopped { .. }))
        .copied()
        .unwrap_or(stopped);
    let Phase::QuickStopped { reason } = first.phase else {
        unreachable!()
    };
    let decided = first.time.saturating_sub(killed_at);
    let tracking_until = states
        .iter()
        .filter(|s| s.phase == Phase::Tracking)
        .map(|s| s.time)
        .max()
        .unwrap_or_default();
    println!(
        "sim killed at {:.1} % of the replay on {}: stop decided {:.1} ms after the kill \
         (cycle time stamp), seen by the test after {:.1} ms; reason: {reason}; last tracking \
         cycle {:.1} ms after the kill",
        mid.track.unwrap().fraction() * 100.0,
        vcan::place(),
        decided.as_secs_f64() * 1e3,
        observed.as_secs_f64() * 1e3,
        tracking_until.saturating_sub(killed_at).as_secs_f64() * 1e3,
    );
    assert!(
        matches!(
            reason,
            StopReason::HeartbeatLost { .. } | StopReason::StaleProcessData { .. }
        ),
        "the driver reports lost drives, not: {reason}"
    );
    assert!(
        decided < Duration::from_millis(100),
        "stopped {} ms after the kill (limit 100 ms)",
        decided.as_millis()
    );
    // The stop holds: nothing restarts the stream.
    std::thread::sleep(Duration::from_millis(200));
    assert!(matches!(
        master.arm.state().phase,
        Phase::QuickStopped { .. }
    ));
    true
}
