//! The master's CAN controller state through the real SocketCAN error path: the simulated arm
//! as its own process (`marcha sim --iface vcan0`), the driver as master on
//! `canopen::SocketCanBus`, and controller error frames (linux/can/error.h) written onto vcan0
//! from another raw socket, as a CAN controller's kernel driver emits them. Error-passive
//! while tracking must be published, stop the arm (`StopReason::BusErrorPassive`) within the
//! cycle that reads it, put the quick-stop controlword on the wire (seen by `candump`, and the
//! drives' statuswords answering Quick Stop Active), and refuse `Enable` until the bus is
//! error-active again (then, after a fault reset, `Enable` is taken); bus-off while holding
//! stops with `StopReason::BusOff` and refuses `Enable` likewise. The cycle counts start at
//! the frame's delivery, which a second socket witnesses (errframe.rs: on a loaded guest the
//! kernel delivered it up to 400 ms after the write). Prints the delivery delay, the time and
//! the SYNC cycles from the delivery to the stop, and where they were measured.
//!
//! Needs a kernel vcan interface: run through tests/vcan/run-tests.sh (tests/run.sh does).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use canopen::Clock;
use driver::{Arm, ArmError, ArmState, BusState, Phase, StopReason};
use e2e::buslog::{LoggedFrame, SYNC};
use e2e::candump::Candump;
use e2e::errframe::{ControllerEvent, ErrorInjector, INJECTION_MARKER_ID};
use e2e::master::{Master, StateLog, Watchdogs, joint_move};
use e2e::process::SimProcess;
use e2e::vcan;

const NODES: [u32; 6] = [1, 2, 3, 4, 5, 6];
/// CiA 402 quick stop command (controlword bits 0..3 and 7: 0b0xxx_x01x).
const CW_QUICK_STOP: u16 = 0x0002;
/// Statusword Quick Stop Active: bits 0..3, 5, 6 = 0b0000_0111.
const SW_QUICK_STOP_ACTIVE: u16 = 0x0007;

/// The wall-clock bound on the decision, from the frame's delivery: a stalled guest delays the
/// cycle that reads the frame (36.9 ms once, with one overrun), so the few-cycles claim is
/// checked in cycles and this only catches a stop that did not come from the frame. The same
/// bound as the stop after a lost drive in tests/fault.rs.
const DECISION_LIMIT: Duration = Duration::from_millis(100);

fn ok<T>(r: Result<T, e2e::E2eError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

fn word(f: &LoggedFrame) -> u16 {
    u16::from_le_bytes([f.data[0], f.data[1]])
}

fn is_rpdo1(f: &LoggedFrame) -> bool {
    f.id & !0x7F == 0x200 && NODES.contains(&(f.id & 0x7F)) && f.data.len() >= 2
}

/// What `candump` saw around one injection, between the marker written before the error
/// frame (`tag`) and the first quick-stop RPDO1s, counted in SYNCs from the marker written once
/// the witness socket had the frame back (`tag | 0x80`): from there the master's socket holds
/// it, so a cycle that starts later stops.
struct WireStop {
    /// SYNCs after the delivery marker up to the first quick-stop RPDO1 (of any drive): 0 when
    /// the stopping cycle was logged before that marker, 1 when it was the next cycle, 2 when
    /// a cycle that had drained before the delivery sent its frames after the marker.
    syncs: usize,
    /// Kernel time from the marker before the error frame to that first quick-stop RPDO1, s:
    /// the kernel's delivery delay included.
    after: f64,
    /// SYNCs after the delivery marker until every drive had been sent a quick-stop RPDO1.
    /// Equal to `syncs` unless frames of that cycle were lost (a loaded guest can drop them:
    /// the master's send fails with ENOBUFS, or the kernel's backlog overflows).
    all_syncs: usize,
    /// Each drive's last RPDO1 controlword before the marker before the error frame.
    before: Vec<u16>,
    /// The frames from the first marker to the point every drive had its quick stop, for
    /// failure messages: `+ms ID#DATA`, kernel time from the first marker.
    trace: String,
}

fn wire_stop(frames: &[LoggedFrame], tag: u8) -> WireStop {
    let find = |tag: u8| {
        frames
            .iter()
            .position(|f| f.id == INJECTION_MARKER_ID && f.data == [tag])
            .unwrap_or_else(|| {
                panic!("no injection marker {INJECTION_MARKER_ID:03X}#{tag:02X} in the log")
            })
    };
    let at = find(tag);
    let delivered = find(tag | 0x80);
    let marked = frames[at].time;
    let before: Vec<u16> = NODES
        .iter()
        .map(|&n| {
            frames[..at]
                .iter()
                .rev()
                .find(|f| f.id == 0x200 + n && f.data.len() >= 2)
                .map(word)
                .unwrap_or_else(|| panic!("no RPDO1 of node {n} before the injection"))
        })
        .collect();
    let mut syncs_logged = 0;
    let mut syncs = 0;
    let mut first: Option<(usize, f64)> = None;
    let mut stopped: Vec<u32> = Vec::new();
    let mut trace = String::new();
    for (i, f) in frames.iter().enumerate().skip(at) {
        let hex: String = f.data.iter().map(|b| format!("{b:02X}")).collect();
        trace.push_str(&format!(
            "\n  +{:.3} ms {:03X}#{hex}",
            (f.time - marked) * 1e3,
            f.id
        ));
        if f.id == SYNC {
            syncs_logged += 1;
            if i > delivered {
                syncs += 1;
            }
        } else if syncs_logged > 0 && is_rpdo1(f) && word(f) & 0x8F == CW_QUICK_STOP {
            first.get_or_insert((syncs, f.time - marked));
            if !stopped.contains(&(f.id & 0x7F)) {
                stopped.push(f.id & 0x7F);
            }
            if let Some((first_syncs, after)) = first
                && stopped.len() == NODES.len()
            {
                return WireStop {
                    syncs: first_syncs,
                    after,
                    all_syncs: syncs,
                    before,
                    trace,
                };
            }
        }
    }
    panic!(
        "not every drive was sent a quick-stop RPDO1 (controlword {CW_QUICK_STOP:#06x}) after \
         the injection marker: only nodes {stopped:?}, {syncs_logged} SYNCs logged after it; \
         frames:{trace}"
    );
}

/// The first state of the run in the stopped phase that the state log caught (the arm was
/// not stopped before the injection): its time stamp is the cycle that decided the stop, or a
/// later one when the log's 1 ms poller was descheduled. With it, how many cycles began after
/// `delivered_at` (the clock read once the witness socket had the error frame, so the master's
/// socket had it too) and published a state still running: 0 when the first cycle that can
/// drain the frame stops.
fn first_stop(
    states: &[ArmState],
    fallback: ArmState,
    delivered_at: Duration,
) -> (ArmState, usize) {
    let first = states
        .iter()
        .find(|s| matches!(s.phase, Phase::QuickStopped { .. }))
        .copied()
        .unwrap_or(fallback);
    let running = states
        .iter()
        .filter(|s| s.time > delivered_at && s.time < first.time)
        .count();
    (first, running)
}

/// The states logged from the last one before the injection to the first stopped one, as
/// `+ms phase (bus, overruns)` with times from the injection, for failure messages.
fn state_trace(states: &[ArmState], injected_at: Duration) -> String {
    let from = states
        .iter()
        .rposition(|s| s.time <= injected_at)
        .unwrap_or(0);
    let mut out = String::new();
    for s in &states[from..] {
        let dt = s.time.as_secs_f64() - injected_at.as_secs_f64();
        out.push_str(&format!(
            "\n  {:+.3} ms {} ({}, overruns {})",
            dt * 1e3,
            s.phase,
            s.bus,
            s.overruns
        ));
        if matches!(s.phase, Phase::QuickStopped { .. }) {
            break;
        }
    }
    out
}

/// When an injected error frame was sent, written and delivered (master clock), and the first
/// stopped state the test's wait saw.
struct Injection {
    injected_at: Duration,
    written_at: Duration,
    delivered_at: Duration,
    stopped: ArmState,
}

/// Sends `event`'s error frame tagged `tag`, waits until the witness socket has it, marks the
/// capture with `tag | 0x80` (where the wire check starts counting), then waits for the stop.
fn inject_and_await_stop(
    master: &Master,
    injector: &ErrorInjector,
    event: ControllerEvent,
    tag: u8,
    what: &str,
) -> Injection {
    let injected_at = master.clock.now();
    ok(injector.send(event, tag));
    let written_at = master.clock.now();
    ok(injector.await_delivery(event, Duration::from_secs(5)));
    let delivered_at = master.clock.now();
    ok(injector.mark(tag | 0x80));
    let stopped = ok(master.wait(
        &format!("the stop after the {what} frame"),
        Duration::from_secs(5),
        |s| matches!(s.phase, Phase::QuickStopped { .. }),
    ));
    Injection {
        injected_at,
        written_at,
        delivered_at,
        stopped,
    }
}

#[test]
fn error_passive_on_vcan_stops_the_tracking_arm_and_enable_waits_for_error_active() {
    let _bus = vcan::serial();
    let sim = ok(SimProcess::start(&[], Duration::from_secs(30)));
    let master = ok(Master::start(Watchdogs::TOLERANT));
    let hold = ok(master.bring_up_and_hold(Duration::from_secs(20)));
    assert_eq!(hold.bus, BusState::ErrorActive, "bus before the injection");
    let injector = ok(ErrorInjector::open());
    let dump = ok(Candump::start(Duration::from_secs(20)));

    let q0 = hold.position;
    let mut q1 = q0;
    q1[0] += 0.4;
    q1[1] += 0.2;
    let trajectory = ok(joint_move(
        &q0,
        &q1,
        Duration::from_secs(4),
        master.period(),
    ));
    let log = StateLog::start(master.arm.clone());
    let mid = ok(master.track_until(trajectory, 0.1, Duration::from_secs(20)));
    assert_eq!(mid.phase, Phase::Tracking, "tracking before the injection");

    let overruns_before = master.arm.state().overruns;
    let Injection {
        injected_at,
        written_at,
        delivered_at,
        stopped,
    } = inject_and_await_stop(
        &master,
        &injector,
        ControllerEvent::ErrorPassive,
        1,
        "error-passive",
    );
    let seen = master.clock.now().saturating_sub(injected_at);
    // The drives answer the quick stop: Quick Stop Active in their TPDO1 statuswords.
    let quick_stop_active = ok(master.wait(
        "every drive in Quick Stop Active",
        Duration::from_secs(5),
        |s| {
            s.drives
                .iter()
                .all(|&d| d == driver::DriveState::QuickStopActive)
        },
    ));
    let states = log.finish();
    let (first, running_cycles) = first_stop(&states, stopped, delivered_at);
    let decided = first.time.saturating_sub(delivered_at);

    // Enable is refused at once on the published state.
    let refused = master.arm.enable();
    assert!(
        matches!(
            refused,
            Err(ArmError::BusDegraded {
                request: "enable",
                state: BusState::ErrorPassive
            })
        ),
        "enable on an error-passive bus: {refused:?}"
    );

    // Back to error-active: the stop stays latched until a fault reset, then enable works.
    ok(injector.send(ControllerEvent::ErrorActive, 2));
    let active = ok(master.wait(
        "the bus back to error-active",
        Duration::from_secs(5),
        |s| s.bus == BusState::ErrorActive,
    ));
    std::thread::sleep(master.period() * 5);
    let latched = master.arm.state();
    master.arm.fault_reset().unwrap();
    ok(master.wait(
        "disabled after the fault reset",
        Duration::from_secs(10),
        |s| s.phase == Phase::Disabled,
    ));
    // Enable is taken again: accepted at the call and in the cycle (no refusal for the bus
    // state). Whether the drives then reach Operation Enabled is bring-up's business, tested
    // by the other e2e tests; on a loaded guest it can time out.
    let accepted = master.arm.enable();
    let id = accepted.as_ref().ok().copied();
    let taken = ok(master.wait(
        "the enable taken (the phase leaves disabled)",
        Duration::from_secs(10),
        |s| s.phase != Phase::Disabled || s.last_refusal.is_some_and(|r| Some(r.request) == id),
    ));

    let frames = ok(dump.stop());
    ok(sim.stop(Duration::from_secs(20)));
    let wire = wire_stop(&frames, 1);
    let tpdo_qsa: Vec<u32> = NODES
        .iter()
        .copied()
        .filter(|&n| {
            frames.iter().any(|f| {
                f.id == 0x180 + n && f.data.len() >= 2 && word(f) & 0x6F == SW_QUICK_STOP_ACTIVE
            })
        })
        .collect();
    let Phase::QuickStopped { reason } = first.phase else {
        unreachable!()
    };
    println!(
        "error-passive frame at {:.1} % of the trajectory on {}: the kernel delivered it {:.1} ms \
         after the write returned; first stopped state logged {:.1} ms after the delivery (cycle \
         time stamp; period {:.1} ms; control-cycle overruns {}), seen by the test's wait \
         {:.1} ms after the write began; on the wire (kernel time stamps) the first quick-stop \
         RPDO1 followed SYNC #{} after the delivery, {:.1} ms after the write, every drive's by \
         SYNC #{}; reason: {reason}; published bus state {}",
        mid.track.unwrap().fraction() * 100.0,
        vcan::place(),
        delivered_at.saturating_sub(written_at).as_secs_f64() * 1e3,
        decided.as_secs_f64() * 1e3,
        master.period().as_secs_f64() * 1e3,
        first.overruns.saturating_sub(overruns_before),
        seen.as_secs_f64() * 1e3,
        wire.syncs,
        wire.after * 1e3,
        wire.all_syncs,
        first.bus,
    );
    assert_eq!(reason, StopReason::BusErrorPassive, "the stop's reason");
    assert_eq!(first.bus, BusState::ErrorPassive, "published with the stop");
    assert!(
        wire.before.iter().all(|&cw| cw & 0x8F == 0x0F),
        "enable operation on the wire before the frame: {:04X?}",
        wire.before
    );
    // Counted from the delivery marker: the first cycle that drains the frame stops (0 or 1
    // SYNC), 2 when a cycle that drained just before the delivery sent its SYNC after it.
    assert!(
        wire.syncs <= 2,
        "the quick stop went out {} SYNC cycles after the error frame was delivered (limit \
         2); states after the frame: {}; frames:{}",
        wire.syncs,
        state_trace(&states, injected_at),
        wire.trace
    );
    assert_eq!(
        running_cycles, 0,
        "cycles that started after the error frame was delivered and did not stop"
    );
    assert!(
        decided < DECISION_LIMIT,
        "stop logged {:.1} ms after the error frame was delivered",
        decided.as_secs_f64() * 1e3
    );
    assert_eq!(
        tpdo_qsa,
        NODES.to_vec(),
        "drives reporting Quick Stop Active on the wire"
    );
    assert!(
        quick_stop_active
            .drives
            .iter()
            .all(|&d| d == driver::DriveState::QuickStopActive)
    );
    assert_eq!(
        active.phase, stopped.phase,
        "error-active undoes nothing by itself"
    );
    assert_eq!(
        latched.phase, stopped.phase,
        "still stopped 5 cycles after error-active"
    );
    assert!(
        accepted.is_ok(),
        "enable after error-active and a fault reset: {accepted:?}"
    );
    assert!(
        taken.last_refusal.is_none_or(|r| r.bus.is_none()),
        "enable refused for the bus state after error-active: {:?}",
        taken.last_refusal
    );
    assert_ne!(taken.phase, Phase::Disabled, "enable taken");
}

#[test]
fn bus_off_on_vcan_stops_the_holding_arm_with_bus_off() {
    let _bus = vcan::serial();
    let sim = ok(SimProcess::start(&[], Duration::from_secs(30)));
    let master = ok(Master::start(Watchdogs::TOLERANT));
    ok(master.bring_up_and_hold(Duration::from_secs(20)));
    let injector = ok(ErrorInjector::open());
    let dump = ok(Candump::start(Duration::from_secs(20)));
    let log = StateLog::start(master.arm.clone());
    std::thread::sleep(master.period() * 10);

    let before = master.arm.state();
    assert_eq!(before.phase, Phase::Holding, "holding before the injection");
    let overruns_before = before.overruns;
    let Injection {
        injected_at,
        written_at,
        delivered_at,
        stopped,
    } = inject_and_await_stop(&master, &injector, ControllerEvent::BusOff, 3, "bus-off");
    std::thread::sleep(master.period() * 5);
    let states = log.finish();
    let (first, running_cycles) = first_stop(&states, stopped, delivered_at);
    let decided = first.time.saturating_sub(delivered_at);
    let refused = master.arm.enable();

    ok(injector.send(ControllerEvent::Restarted, 4));
    let restarted = ok(master.wait(
        "the bus back to error-active after the restart",
        Duration::from_secs(5),
        |s| s.bus == BusState::ErrorActive,
    ));
    let frames = ok(dump.stop());
    drop(sim);
    let wire = wire_stop(&frames, 3);
    let Phase::QuickStopped { reason } = first.phase else {
        unreachable!()
    };
    println!(
        "bus-off frame while holding on {}: the kernel delivered it {:.1} ms after the write \
         returned; first stopped state logged {:.1} ms after the delivery (cycle time stamp; \
         control-cycle overruns {}); on the wire (kernel time stamps) the first quick-stop RPDO1 \
         followed SYNC #{} after the delivery, {:.1} ms after the write, every drive's by SYNC \
         #{}; reason: {reason}; published bus state {}",
        vcan::place(),
        delivered_at.saturating_sub(written_at).as_secs_f64() * 1e3,
        decided.as_secs_f64() * 1e3,
        first.overruns.saturating_sub(overruns_before),
        wire.syncs,
        wire.after * 1e3,
        wire.all_syncs,
        first.bus,
    );
    assert_eq!(reason, StopReason::BusOff, "the stop's reason");
    assert_eq!(first.bus, BusState::BusOff, "published with the stop");
    assert!(
        matches!(
            refused,
            Err(ArmError::BusDegraded {
                request: "enable",
                state: BusState::BusOff
            })
        ),
        "enable on a bus-off bus: {refused:?}"
    );
    assert!(
        wire.syncs <= 2,
        "quick stop {} SYNC cycles after bus-off; states after the frame: {}; frames:{}",
        wire.syncs,
        state_trace(&states, injected_at),
        wire.trace
    );
    assert_eq!(
        running_cycles, 0,
        "cycles that started after the bus-off frame was delivered and did not stop"
    );
    assert!(
        decided < DECISION_LIMIT,
        "stop logged {:.1} ms after the bus-off frame was delivered",
        decided.as_secs_f64() * 1e3
    );
    assert!(
        matches!(
            restarted.phase,
            Phase::QuickStopped {
                reason: StopReason::BusOff
            }
        ),
        "the restart undoes nothing by itself: {}",
        restarted.phase
    );
}
