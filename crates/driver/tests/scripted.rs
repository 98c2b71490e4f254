//! The controller against scripted drives (tests/support/scripted.rs) on simulated time: the
//! exact SDO configuration, the CiA 402 sequence, what each mode puts in the RPDOs, every
//! watchdog and limit with the cycle it fires in, and that running cycles never allocate.

// The allocation counter below is a `GlobalAlloc`, which is unsafe to implement.
#![allow(unsafe_code)]
#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use arm_model::{ArmModel, Joints};
use canopen::Clock;
use canopen::cia402::State;
use canopen::id::ObjectAddr;
use canopen::nmt::NmtState;
use canopen::sdo::AbortCode;
use driver::{
    ArmCommand, BusState, Controller, ControllerOptions, DriveState, Phase, SdoFailure, StopReason,
    TeachParams, Trajectory, TrajectoryPoint,
};
use support::scripted::{INCREMENTS_PER_RAD, ScriptedArm};
use support::{Drives, assert_enable_refused_on, config};

// ---- allocation counting (only on the thread that asks, only while it asks) ---------------

struct CountingAlloc;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

// ---- the rig ------------------------------------------------------------------------------

const HOME: [f64; 6] = [0.0, -1.2, 1.5, -1.9, -1.57, 0.3];

type Rig = support::Rig<ScriptedArm>;

impl Rig {
    /// The controller and six scripted drives at [`HOME`]. The yield to a push is off: the
    /// scripted drives follow each setpoint at once, with no dynamics behind their torque, so
    /// the external-torque estimate would read a ramp's start as a blow (the push is tested
    /// on the simulated arm, `tests/sim.rs`).
    fn new() -> Rig {
        let mut config = config();
        config.push.enabled = false;
        Rig::build(config, |_, _, period| ScriptedArm::new(HOME, period))
    }
}

fn joints(q: [f64; 6]) -> Joints {
    Joints::from_row_slice(&q)
}

fn ramp(from: Joints, joint: usize, step: f64, n: usize, period: Duration) -> Trajectory {
    let v = step / period.as_secs_f64();
    let points = (0..n)
        .map(|i| {
            let mut q = from;
            q[joint] += step * i as f64;
            let mut qd = Joints::zeros();
            qd[joint] = v;
            TrajectoryPoint {
                position: q,
                velocity: qd,
            }
        })
        .collect();
    Trajectory::new(period, points).unwrap()
}

fn u32_at(d: &support::scripted::ScriptedDrive, index: u16, sub: u8) -> u32 {
    let b = d
        .written(index, sub)
        .unwrap_or_else(|| panic!("{index:#06x}:{sub} not written"));
    let mut a = [0u8; 4];
    a[..b.len()].copy_from_slice(b);
    u32::from_le_bytes(a)
}

// ---- bring-up -----------------------------------------------------------------------------

#[test]
fn bring_up_writes_the_shared_conventions_to_every_drive() {
    let mut r = Rig::new();
    r.request(ArmCommand::BringUp);
    let cycles = r.run_until(200, "bring-up", |r| r.phase() == Phase::Disabled);
    // One SDO round trip per cycle: 1 upload + 4 PDOs (8 + 8 + 10 + 10 writes) + 15 settings
    // + 5 homing objects.
    assert!(cycles < 65, "bring-up took {cycles} cycles");
    let s = r.ctrl.state();
    assert_eq!(s.drives, [DriveState::SwitchOnDisabled; 6]);
    for (j, home) in HOME.iter().enumerate() {
        assert!(
            (s.position[j] - home).abs() <= 1.0 / INCREMENTS_PER_RAD,
            "q{}",
            j + 1
        );
    }
    let c = &r.config;
    for (j, d) in r.arm.drives.iter().enumerate() {
        let id = u32::from(d.node.get());
        // The first write disables RPDO1 for remapping (bit 31), as CiA 301 prescribes.
        assert_eq!(d.writes[0].0, ObjectAddr::new(0x1400, 1));
        assert_eq!(d.writes[0].1, (0x8000_0200 + id).to_le_bytes());
        let mapping = |index: u16| -> Vec<u32> {
            let n = d.written(index, 0).unwrap()[0];
            (1..=n).map(|s| u32_at(d, index, s)).collect()
        };
        assert_eq!(mapping(0x1600), [0x6040_0010, 0x6060_0008, 0x607A_0020]);
        assert_eq!(mapping(0x1601), [0x6071_0010, 0x60B2_0010, 0x60FF_0020]);
        assert_eq!(mapping(0x1A00), [0x6041_0010, 0x6061_0008, 0x6064_0020]);
        assert_eq!(mapping(0x1A01), [0x606C_0020, 0x6077_0010, 0x603F_0010]);
        for (comm, cob) in [
            (0x1400, 0x200),
            (0x1401, 0x300),
            (0x1800, 0x4000_0180),
            (0x1801, 0x4000_0280),
        ] {
            assert_eq!(u32_at(d, comm, 1), cob + id, "{comm:#06x} enabled last");
            assert_eq!(u32_at(d, comm, 2), 1, "{comm:#06x} on every SYNC");
        }
        assert_eq!(
            u32_at(d, 0x1016, 1),
            (0x7F << 16) | 150,
            "consumes the master at 150 ms"
        );
        assert_eq!(u32_at(d, 0x1017, 0), 20);
        assert_eq!(u32_at(d, 0x1029, 1), 0);
        assert_eq!(u32_at(d, 0x605A, 0), 6);
        let jc = &c.joints[j];
        let inc = |q: f64| (q * jc.increments_per_rad).round() as i32 as u32;
        assert_eq!(u32_at(d, 0x607D, 1), inc(jc.position_min));
        assert_eq!(u32_at(d, 0x607D, 2), inc(jc.position_max));
        assert_eq!(
            u32_at(d, 0x6072, 0),
            (jc.torque_max / jc.rated_torque * 1000.0).round() as u32
        );
        assert_eq!(u32_at(d, 0x6065, 0), 13_038, "0.05 rad");
        assert_eq!(u32_at(d, 0x6066, 0), 20);
        assert_eq!(u32_at(d, 0x6060, 0), 8, "CSP");
        assert_eq!(u32_at(d, 0x60C2, 1), 4);
        assert_eq!(d.written(0x60C2, 2), Some(&[(-3i8) as u8][..]));
        assert_eq!(d.nmt, support::scripted::Nmt::Operational);
    }
}

#[test]
fn bring_up_writes_the_settings_in_this_order_after_the_mapping() {
    let mut r = Rig::new();
    r.up();
    let c = &r.config;
    for (j, d) in r.arm.drives.iter().enumerate() {
        let jc = &c.joints[j];
        let inc = |x: f64| (x * jc.increments_per_rad).round();
        let at = |index: u16, sub: u8| ObjectAddr::new(index, sub);
        let expected: Vec<(ObjectAddr, Vec<u8>)> = vec![
            (
                at(0x1016, 1),
                ((0x7Fu32 << 16) | 150).to_le_bytes().to_vec(),
            ),
            (at(0x1017, 0), 20u16.to_le_bytes().to_vec()),
            (at(0x1029, 1), vec![0]),
            (at(0x605A, 0), 6i16.to_le_bytes().to_vec()),
            // The description's quick-stop ramp, 10 rad/s² in increments/s².
            (at(0x6085, 0), 2_607_595u32.to_le_bytes().to_vec()),
            (
                at(0x607D, 1),
                (inc(jc.position_min) as i32).to_le_bytes().to_vec(),
            ),
            (
                at(0x607D, 2),
                (inc(jc.position_max) as i32).to_le_bytes().to_vec(),
            ),
            // velocity_max, pi rad/s, in increments/s.
            (at(0x607F, 0), 819_200u32.to_le_bytes().to_vec()),
            (at(0x6080, 0), 819_200u32.to_le_bytes().to_vec()),
            (
                at(0x6072, 0),
                ((jc.torque_max / jc.rated_torque * 1000.0).round() as u16)
                    .to_le_bytes()
                    .to_vec(),
            ),
            (at(0x6065, 0), 13_038u32.to_le_bytes().to_vec()),
            (at(0x6066, 0), 20u16.to_le_bytes().to_vec()),
            // The description's homing: method 34, 0.2 and 0.1 rad/s, 1 rad/s², the mark.
            (at(0x6098, 0), vec![34]),
            (at(0x6099, 1), (inc(0.2) as u32).to_le_bytes().to_vec()),
            (at(0x6099, 2), (inc(0.1) as u32).to_le_bytes().to_vec()),
            (at(0x609A, 0), (inc(1.0) as u32).to_le_bytes().to_vec()),
            (
                at(0x607C, 0),
                (inc(jc.homing.as_ref().unwrap().offset) as i32)
                    .to_le_bytes()
                    .to_vec(),
            ),
            (at(0x6060, 0), vec![8]),
            (at(0x60C2, 1), vec![4]),
            (at(0x60C2, 2), vec![(-3i8) as u8]),
        ];
        assert_eq!(inc(jc.quick_stop_deceleration()), 2_607_595.0);
        // The first 36 writes are the four PDOs' remapping (checked above).
        assert_eq!(d.writes.len(), 36 + expected.len(), "q{}", j + 1);
        assert_eq!(d.writes[36..], expected[..], "q{}", j + 1);
    }
}

#[test]
fn bring_up_failures_name_the_joint_and_the_object() {
    // A drive refusing a write.
    let mut r = Rig::new();
    r.arm.drives[2].abort_on = Some((ObjectAddr::new(0x6072, 0), AbortCode::ValueTooHigh));
    r.request(ArmCommand::BringUp);
    r.run_until(200, "failure", |r| r.stop_reason().is_some());
    r.assert_stopped(
        StopReason::Configuration {
            joint: 2,
            node: 3,
            index: 0x6072,
            sub: 0,
            failure: SdoFailure::Abort {
                code: 0x0609_0031,
                meaning: "value of parameter written too high (download only)",
            },
        },
        "q3 (node 3): configuration of object 0x6072:00 refused: abort 0x06090031 (value of \
         parameter written too high (download only))",
    );
    // A drive answering with a frame that is no SDO response: the master's abort is named.
    let mut r = Rig::new();
    r.arm.drives[1].garble_on = Some(ObjectAddr::new(0x6065, 0));
    r.request(ArmCommand::BringUp);
    r.run_until(200, "garbled", |r| r.stop_reason().is_some());
    r.assert_stopped(
        StopReason::Configuration {
            joint: 1,
            node: 2,
            index: 0x6065,
            sub: 0,
            failure: SdoFailure::Garbled {
                code: 0x0504_0001,
                meaning: "client/server command specifier not valid or unknown",
            },
        },
        "q2 (node 2): configuration of object 0x6065:00: the drive's answer broke the SDO \
         protocol; the master aborted with 0x05040001 (client/server command specifier not valid or unknown)",
    );
    // An optional object the drive lacks is skipped.
    let mut r = Rig::new();
    for d in &mut r.arm.drives {
        d.abort_on = Some((ObjectAddr::new(0x60C2, 1), AbortCode::NoObject));
    }
    r.up();
    // A node that never boots: named after the boot timeout (2 s), not before.
    let mut r = Rig::new();
    r.arm.drives[4].dead = true;
    r.request(ArmCommand::BringUp);
    let n = r.run_until(1000, "boot timeout", |r| r.stop_reason().is_some());
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::BringUp { step, joint: Some(4), drive: DriveState::Offline }) if step.contains("boot")
    ));
    assert!((500..=502).contains(&n), "{n} cycles");
    // Not a CiA 402 device.
    let mut r = Rig::new();
    r.arm.drives[0].device_type = 0x0000_0191;
    r.request(ArmCommand::BringUp);
    r.run_until(50, "device type", |r| r.stop_reason().is_some());
    r.assert_stopped(
        StopReason::NotADrive {
            joint: 0,
            node: 1,
            device_type: 0x191,
        },
        "q1 (node 1): device type 0x00000191 is not a CiA 402 drive",
    );
    // A drive that never answers one SDO: named with the object after the SDO timeout.
    let mut r = Rig::new();
    r.request(ArmCommand::BringUp);
    r.run_until(
        100,
        "configuring",
        |r| matches!(r.phase(), Phase::BringingUp { step, .. } if step.contains("config")),
    );
    r.arm.drives[5].dead = true;
    r.run_until(200, "sdo timeout", |r| r.stop_reason().is_some());
    match r.stop_reason() {
        Some(StopReason::Configuration {
            joint: 5,
            node: 6,
            failure: SdoFailure::NoAnswer,
            index,
            sub,
        }) => assert_eq!(
            r.stop_reason().unwrap().to_string(),
            format!("q6 (node 6): no answer to the configuration of object {index:#06X}:{sub:02X}")
        ),
        other => panic!("{other:?}"),
    }
    // A reset goes back offline, and bring-up can be tried again.
    r.request(ArmCommand::FaultReset);
    r.step();
    assert_eq!(r.phase(), Phase::Offline);
}

#[test]
fn a_config_the_backend_cannot_drive_is_refused_at_construction() {
    let config = config();
    let model = || ArmModel::from_config(&config).unwrap();
    let e = Controller::new(
        &config,
        model(),
        ControllerOptions {
            master_node: 3,
            ..ControllerOptions::default()
        },
    )
    .unwrap_err();
    assert_eq!(e.to_string(), "master node id 3: is also a drive's node id");
    let e = Controller::new(
        &config,
        model(),
        ControllerOptions {
            master_node: 0,
            ..ControllerOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("not a node id"), "{e}");
    let mut stopped = config.clone();
    stopped.bus.cycle_rate = 0.0;
    let e = Controller::new(&stopped, model(), ControllerOptions::default()).unwrap_err();
    assert!(
        e.to_string().ends_with(
            ": bus.cycle_rate: 0 Hz gives no control cycle: it must be a positive, finite rate"
        ),
        "{e}"
    );
    let mut five = config.clone();
    five.joints.pop();
    let e = Controller::new(&five, model(), ControllerOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .ends_with("the CANopen backend drives 6 joints, the config lists 5"),
        "{e}"
    );
}

// ---- modes --------------------------------------------------------------------------------

#[test]
fn enable_walks_the_power_state_machine_and_holds_the_pose_with_gravity_feed_forward() {
    let mut r = Rig::new();
    r.up();
    r.request(ArmCommand::Enable);
    let n = r.run_until(100, "enable", |r| r.phase() == Phase::Holding);
    assert!(n <= 8, "{n} cycles");
    for d in &r.arm.drives {
        assert_eq!(
            d.controlwords,
            [0x0000, 0x0006, 0x0007, 0x000F],
            "node {}",
            d.node
        );
    }
    for _ in 0..250 {
        r.step();
    }
    assert_eq!(r.phase(), Phase::Holding);
    let model = r.ctrl.model();
    let g = model.dynamics().gravity_torques(&joints(HOME));
    for (j, d) in r.arm.drives.iter().enumerate() {
        assert_eq!(d.state(), State::OperationEnabled);
        assert_eq!(d.applied1.mode, 8);
        assert!((d.position - HOME[j]).abs() <= 1.0 / INCREMENTS_PER_RAD);
        let rated = r.config.joints[j].rated_torque;
        assert_eq!(
            d.applied2.torque_offset,
            (g[j] / rated * 1000.0).round() as i16,
            "q{} feed-forward g(q)",
            j + 1
        );
        assert_eq!(d.applied2.target_torque, 0);
    }
}

#[test]
fn teach_streams_gravity_damping_and_friction_only_while_enabling_is_fresh() {
    let mut r = Rig::new();
    r.holding();
    let params = TeachParams {
        damping: Joints::from_element(2.0),
        friction_compensation: 0.5,
        enabling_timeout: Duration::from_millis(100),
    };
    r.request(ArmCommand::Teach(params.clone()));
    r.step();
    assert_eq!(r.phase(), Phase::Teaching { floating: false });
    r.arm.drives[0].hand_velocity = 0.2;
    r.request(ArmCommand::RefreshEnabling);
    r.step();
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
    let start = r.arm.drives[0].position;
    for i in 0..100 {
        if i % 10 == 0 {
            r.request(ArmCommand::RefreshEnabling);
        }
        r.step();
        assert_eq!(r.phase(), Phase::Teaching { floating: true }, "cycle {i}");
    }
    assert_eq!(r.arm.drives[0].applied1.mode, 10, "CST while floating");
    let moved = r.arm.drives[0].position - start;
    assert!(
        (moved - 0.2 * 0.4).abs() < 0.01,
        "moved {moved} rad in 0.4 s at 0.2 rad/s"
    );
    // The torque sent: g(q) - d qd + 0.5 * coulomb * tanh(qd / 0.05), at the measurement.
    let s = *r.ctrl.state();
    let g = r.ctrl.model().dynamics().gravity_torques(&s.position);
    let c = &r.config.joints[0];
    let qd = s.velocity[0];
    let expect = g[0] - 2.0 * qd + 0.5 * c.coulomb_friction * (qd / 0.05).tanh();
    assert!(
        (s.setpoint[0] - expect).abs() < 1e-9,
        "{} vs {expect}",
        s.setpoint[0]
    );
    assert!((qd - 0.2).abs() < 1e-3);
    let sent = f64::from(r.arm.drives[0].applied2.target_torque) * c.rated_torque / 1000.0;
    assert!((sent - expect).abs() < 0.2, "{sent} vs {expect}");
    // Stop refreshing: floating ends 100 ms after the last refresh, and the arm holds there.
    let n = r.run_until(40, "enabling stale", |r| {
        r.phase() == Phase::Teaching { floating: false }
    });
    assert!((15..=26).contains(&n), "{n} cycles");
    for _ in 0..5 {
        r.step();
    }
    assert_eq!(r.arm.drives[0].applied1.mode, 8, "CSP once stale");
    let held = r.arm.drives[0].position;
    for _ in 0..50 {
        r.step();
    }
    assert_eq!(r.arm.drives[0].position, held, "holds while stale");
    assert!(
        r.ctrl
            .request(ArmCommand::Teach(TeachParams {
                friction_compensation: 1.5,
                ..params
            }))
            .is_err()
    );
}

#[test]
fn an_enabling_timeout_of_any_length_floats_without_overflow() {
    let mut r = Rig::new();
    r.holding();
    r.request(ArmCommand::Teach(TeachParams {
        enabling_timeout: Duration::MAX,
        ..TeachParams::default()
    }));
    r.request(ArmCommand::RefreshEnabling);
    r.steps(20);
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
}

#[test]
fn track_sends_one_setpoint_per_cycle_in_order_then_holds_the_last() {
    let mut r = Rig::new();
    r.holding();
    let from = joints(HOME);
    let t = ramp(from, 3, 0.005, 200, r.period);
    let last = t.last().position;
    r.request(ArmCommand::Track(t.clone()));
    r.step();
    assert_eq!(r.phase(), Phase::Tracking);
    // Each SYNC applies the next point: the scripted joint sits exactly on it.
    let mut seen = Vec::new();
    let mut feed_forward = Vec::new();
    for _ in 0..205 {
        r.step();
        seen.push(r.arm.drives[3].position);
        feed_forward.push(r.arm.drives[3].applied2.target_velocity);
    }
    // The planned velocity went out as 0x60FF: 1.25 rad/s in increments/s.
    let v = (1.25 * INCREMENTS_PER_RAD).round() as i32;
    assert_eq!(feed_forward[100], v);
    let expected: Vec<f64> = t.points().iter().map(|p| p.position[3]).collect();
    let first = seen
        .iter()
        .position(|&q| (q - from[3]).abs() > 1e-4)
        .unwrap();
    for (k, q) in seen[first..first + 199].iter().enumerate() {
        assert!(
            (q - expected[k + 1]).abs() <= 1.0 / INCREMENTS_PER_RAD,
            "point {}",
            k + 1
        );
    }
    assert_eq!(r.phase(), Phase::Holding);
    let progress = r.ctrl.state().track.unwrap();
    assert!(progress.done() && progress.len == 200);
    assert!((r.arm.drives[3].position - last[3]).abs() <= 1.0 / INCREMENTS_PER_RAD);
    assert_eq!(
        r.arm.drives[3].applied2.target_velocity, 0,
        "zero once holding"
    );
}

#[test]
fn requests_that_cannot_be_carried_out_are_refused_with_a_reason() {
    let mut r = Rig::new();
    r.request(ArmCommand::Enable);
    r.step();
    assert_eq!(
        r.ctrl.state().last_refusal.unwrap().why,
        "the arm is not brought up"
    );
    r.holding();
    let from = joints(HOME);
    let wrong_period = ramp(from, 0, 0.001, 10, Duration::from_millis(5));
    r.request(ArmCommand::Track(wrong_period));
    r.step();
    assert_eq!(r.phase(), Phase::Holding);
    assert_eq!(
        r.ctrl.state().last_refusal.unwrap().why,
        "the trajectory's period is not the control cycle"
    );
    let mut far = from;
    far[1] += 0.05;
    r.request(ArmCommand::Track(ramp(far, 0, 0.001, 10, r.period)));
    r.step();
    assert_eq!(r.phase(), Phase::Holding);
    assert_eq!(
        r.ctrl.state().last_refusal.unwrap().why,
        "the trajectory does not start at the current pose"
    );
    r.request(ArmCommand::Disable);
    r.run_until(5, "disabled", |r| {
        r.ctrl.state().drives == [DriveState::SwitchOnDisabled; 6]
    });
    r.request(ArmCommand::Teach(TeachParams::default()));
    r.step();
    assert_eq!(r.ctrl.state().last_refusal.unwrap().command, "teach");
    r.arm.fault(1, 0x2310);
    r.step();
    r.step();
    r.request(ArmCommand::Enable);
    r.step();
    assert_eq!(
        r.ctrl.state().last_refusal.unwrap().why,
        "a drive is in fault: reset it first"
    );
}

// ---- stops --------------------------------------------------------------------------------

#[test]
fn an_emergency_stops_every_joint_in_the_next_cycle() {
    let mut r = Rig::new();
    r.holding();
    r.arm.emergency(4, 0x4210);
    r.arm.step(&mut r.drives_end, r.clock.now()); // the EMCY is on the bus now
    r.step();
    assert_eq!(
        r.stop_reason(),
        Some(StopReason::Emergency {
            joint: 4,
            code: 0x4210,
            meaning: canopen::emcy::meaning(0x4210),
        })
    );
    r.assert_quick_stop_within_two_cycles();
    // A reset brings every drive to switch on disabled and the arm to disabled.
    r.request(ArmCommand::FaultReset);
    r.run_until(10, "reset", |r| r.phase() == Phase::Disabled);
    assert!(
        r.arm
            .drives
            .iter()
            .all(|d| d.state() == State::SwitchOnDisabled)
    );
}

#[test]
fn a_lost_heartbeat_stops_the_arm_when_the_drive_timeout_expires() {
    let mut r = Rig::new();
    r.holding();
    r.arm.drives[3].silent = true;
    let silenced = r.clock.now();
    let n = r.run_until(50, "heartbeat lost", |r| r.stop_reason().is_some());
    let Some(StopReason::HeartbeatLost { joint, silent_for }) = r.stop_reason() else {
        panic!("{:?}", r.stop_reason())
    };
    assert_eq!(joint, 3);
    // 60 ms after the last beat (at most 20 ms before silencing), to the cycle.
    assert!(silent_for > Duration::from_millis(60));
    assert!(
        silent_for <= Duration::from_millis(60) + r.period,
        "{silent_for:?}"
    );
    assert!(
        r.clock.now() - silenced <= Duration::from_millis(80) + 2 * r.period,
        "{n}"
    );
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn a_dead_drive_stops_the_arm_after_the_stale_limit() {
    let mut r = Rig::new();
    r.holding();
    r.arm.drives[1].dead = true;
    let n = r.run_until(20, "stale", |r| r.stop_reason().is_some());
    assert_eq!(
        r.stop_reason(),
        Some(StopReason::StaleProcessData {
            joint: 1,
            cycles: 5
        })
    );
    assert!(n <= 6, "{n} cycles after the drive died");
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn the_drives_following_error_bit_and_a_lagging_joint_stop_the_arm() {
    let mut r = Rig::new();
    r.holding();
    r.arm.drives[5].following_error_bit = true;
    r.arm.step(&mut r.drives_end, r.clock.now());
    let n = r.run_until(5, "following error bit", |r| r.stop_reason().is_some());
    assert!(n <= 2);
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::FollowingError { joint: 5, .. })
    ));
    r.assert_quick_stop_within_two_cycles();

    // A joint that does not follow a ramp of 0.01 rad per cycle: stopped as soon as its
    // error passes the 0.05 rad window, at most one step later.
    let mut r = Rig::new();
    r.holding();
    r.arm.drives[2].stuck = true;
    let stuck_at = r.arm.drives[2].position;
    r.request(ArmCommand::Track(ramp(
        joints(HOME),
        2,
        0.01,
        100,
        r.period,
    )));
    let n = r.run_until(30, "following error", |r| r.stop_reason().is_some());
    match r.stop_reason() {
        Some(StopReason::FollowingError { joint: 2, error }) => {
            assert!((-0.06 - 1e-9..-0.05).contains(&error), "{error}");
        }
        other => panic!("{other:?}"),
    }
    // Demand k is judged at cycle k + 2: the sixth step (0.06 rad) at cycle 8.
    assert_eq!(n, 8);
    assert_eq!(r.arm.drives[2].position, stuck_at);
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn bus_off_stops_the_arm_at_once_and_the_stop_goes_out_when_the_bus_returns() {
    let mut r = Rig::new();
    r.holding();
    r.bus.set_bus_off(true);
    r.step();
    assert_eq!(r.stop_reason(), Some(StopReason::BusOff));
    assert_eq!(r.ctrl.state().bus, BusState::BusOff);
    assert_enable_refused_on(r.ctrl.request(ArmCommand::Enable), BusState::BusOff);
    r.bus.set_bus_off(false);
    r.assert_quick_stop_within_two_cycles();
}

/// The master's end of the bus, refusing every send of one COB-ID as the kernel does with
/// ENOBUFS when the interface's queue is full.
struct Refusing<'a> {
    inner: &'a mut canopen::InProcessEndpoint,
    id: u16,
}

impl canopen::CanBus for Refusing<'_> {
    fn send(&mut self, frame: &canopen::CanFrame) -> Result<(), canopen::BusError> {
        if frame.id().raw() == self.id {
            return Err(canopen::BusError::Io {
                iface: "test".into(),
                op: "send",
                source: std::io::Error::from_raw_os_error(105), // ENOBUFS
            });
        }
        self.inner.send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<canopen::CanFrame>, canopen::BusError> {
        self.inner.recv(timeout)
    }
    fn set_filters(&mut self, filters: &[canopen::Filter]) -> Result<(), canopen::BusError> {
        self.inner.set_filters(filters)
    }
    fn state(&self) -> canopen::BusState {
        self.inner.state()
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

#[test]
fn refused_sends_are_counted_in_the_state_and_the_other_frames_still_go_out() {
    let mut r = Rig::new();
    r.holding();
    assert_eq!(r.ctrl.state().bus_errors, 0);
    let sent = r.bus.frames_sent();
    for _ in 0..3 {
        let now = r.clock.now();
        let mut bus = Refusing {
            inner: &mut r.master,
            id: 0x304,
        };
        r.ctrl.cycle(&mut bus, now);
        r.arm.cycle(&mut r.drives_end, now);
        r.clock.advance(r.period);
    }
    // Three cycles of SYNC and twelve RPDOs, one of them refused each time (the drives'
    // answers on top).
    assert_eq!(r.ctrl.state().bus_errors, 3);
    assert!(
        r.bus.frames_sent() - sent >= 3 * 12,
        "{}",
        r.bus.frames_sent() - sent
    );
    // One drive missing its RPDO2 for three cycles keeps its setpoint; the arm holds.
    r.steps(5);
    assert_eq!(r.phase(), Phase::Holding);
    assert_eq!(r.ctrl.state().bus_errors, 3);
}

// ---- the bus state ------------------------------------------------------------------------

const PASSIVE_STOP: Phase = Phase::QuickStopped {
    reason: StopReason::BusErrorPassive,
};

#[test]
fn error_passive_stops_a_powered_arm_in_the_cycle_it_is_seen_and_the_stop_goes_out() {
    for mode in MOVING {
        let mut r = Rig::moving(mode);
        let track_before = r.ctrl.state().track;
        r.bus.set_state(canopen::BusState::ErrorPassive);
        r.step();
        let s = *r.ctrl.state();
        assert_eq!(s.phase, PASSIVE_STOP, "{mode:?}");
        assert_eq!(s.bus, BusState::ErrorPassive);
        // The cycle that saw it sent quick stop to every drive; they apply it at the next
        // SYNC (the in-process bus still delivers while passive, as a real one mostly does).
        for d in &r.arm.drives {
            assert_eq!(
                d.controlwords.last(),
                Some(&0x000F),
                "{mode:?}: not yet applied"
            );
        }
        r.step();
        for d in &r.arm.drives {
            assert_eq!(
                d.controlwords.last(),
                Some(&0x0002),
                "{mode:?}: node {}",
                d.node
            );
            assert_eq!(d.state(), State::QuickStopActive, "{mode:?}");
        }
        // Nothing more of the trajectory is streamed.
        let positions = r.arm.positions();
        r.steps(10);
        assert_eq!(r.arm.positions(), positions, "{mode:?}");
        if let Moving::Track = mode {
            // The cycle that stopped sent no setpoint: the last one sent is still the last.
            assert_eq!(r.ctrl.state().track, track_before);
        }
        assert_eq!(r.phase(), PASSIVE_STOP, "{mode:?}: stays stopped");
    }
}

#[test]
fn error_passive_while_enabling_stops_and_while_disabled_refuses_enable_with_the_state() {
    let mut r = Rig::new();
    r.up();
    r.request(ArmCommand::Enable);
    r.steps(2);
    assert!(matches!(
        r.phase(),
        Phase::BringingUp {
            step: "enabling",
            ..
        }
    ));
    r.bus.set_state(canopen::BusState::ErrorPassive);
    r.step();
    assert_eq!(r.phase(), PASSIVE_STOP);
    // Quick stop reaches drives that are not enabled yet: they fall back to Switch On
    // Disabled (CiA 402 transitions 7 and 10) and none is ever powered.
    r.steps(5);
    for d in &r.arm.drives {
        assert_eq!(d.controlwords.last(), Some(&0x0002), "node {}", d.node);
        assert_eq!(d.state(), State::SwitchOnDisabled, "node {}", d.node);
        assert!(!d.controlwords.contains(&0x000F), "node {}", d.node);
    }

    // A fault reset powers nothing: allowed on a passive bus, the arm comes back disabled.
    r.request(ArmCommand::FaultReset);
    r.run_until(20, "reset", |r| r.phase() == Phase::Disabled);
    r.steps(5);
    assert_eq!(r.phase(), Phase::Disabled, "a disabled arm is not stopped");
    // Enable is refused at once, with the state...
    assert_enable_refused_on(r.ctrl.request(ArmCommand::Enable), BusState::ErrorPassive);
    // ... and in the cycle, when the bus degraded after the request was queued.
    r.bus.set_state(canopen::BusState::ErrorActive);
    r.step();
    r.request(ArmCommand::Enable);
    r.bus.set_state(canopen::BusState::ErrorPassive);
    r.steps(5);
    assert_eq!(r.phase(), Phase::Disabled);
    let refusal = r.ctrl.state().last_refusal.unwrap();
    assert_eq!(refusal.command, "enable");
    assert_eq!(refusal.bus, Some(BusState::ErrorPassive));
    for d in &r.arm.drives {
        assert_eq!(d.state(), State::SwitchOnDisabled, "never powered");
    }
}

#[test]
fn once_the_bus_is_error_active_again_reset_and_enable_work_as_after_any_stop() {
    let mut r = Rig::new();
    r.holding();
    r.bus.set_state(canopen::BusState::ErrorPassive);
    r.step();
    assert_eq!(r.phase(), PASSIVE_STOP);
    // Back to active: the stop stays latched (nothing is undone by itself).
    r.bus.set_state(canopen::BusState::ErrorActive);
    r.steps(10);
    assert_eq!(r.phase(), PASSIVE_STOP);
    assert_eq!(r.ctrl.state().bus, BusState::ErrorActive);
    r.assert_quick_stop_within_two_cycles();
    r.request(ArmCommand::Enable);
    r.step();
    assert_eq!(
        r.ctrl.state().last_refusal.unwrap().why,
        "reset the quick stop first"
    );
    r.request(ArmCommand::FaultReset);
    r.run_until(20, "reset", |r| r.phase() == Phase::Disabled);
    r.request(ArmCommand::Enable);
    r.run_until(20, "enabled again", |r| r.phase() == Phase::Holding);
    for d in &r.arm.drives {
        assert_eq!(d.state(), State::OperationEnabled);
    }
}

#[test]
fn error_warning_is_published_and_stops_nothing() {
    for mode in MOVING {
        let mut r = Rig::moving(mode);
        r.bus.set_state(canopen::BusState::ErrorWarning);
        r.steps(20);
        assert_eq!(r.ctrl.state().bus, BusState::ErrorWarning, "{mode:?}");
        assert_eq!(r.phase(), r.expected_phase(mode), "{mode:?}");
        for d in &r.arm.drives {
            assert_eq!(d.state(), State::OperationEnabled, "{mode:?}");
        }
        r.bus.set_state(canopen::BusState::ErrorActive);
        r.step();
        assert_eq!(r.ctrl.state().bus, BusState::ErrorActive);
    }
    // Enabling on a warning bus works.
    let mut r = Rig::new();
    r.up();
    r.bus.set_state(canopen::BusState::ErrorWarning);
    r.step();
    r.request(ArmCommand::Enable);
    r.run_until(20, "enabled on a warning bus", |r| {
        r.phase() == Phase::Holding
    });
}

#[test]
fn a_drive_fault_stops_every_other_joint() {
    let mut r = Rig::new();
    r.holding();
    r.arm.fault(1, 0x2310);
    let n = r.run_until(5, "drive fault", |r| r.stop_reason().is_some());
    assert!(n <= 2);
    assert_eq!(
        r.stop_reason(),
        Some(StopReason::DriveFault {
            joint: 1,
            code: 0x2310,
            meaning: canopen::emcy::meaning(0x2310),
        })
    );
    let n = r.run_until(2, "others stopped", |r| {
        r.arm
            .drives
            .iter()
            .enumerate()
            .all(|(j, d)| j == 1 || d.state() == State::QuickStopActive)
    });
    assert!(n <= 2);
}

#[test]
fn a_setpoint_jump_is_refused_and_never_reaches_the_drive() {
    let mut r = Rig::new();
    r.holding();
    let mut points: Vec<TrajectoryPoint> =
        ramp(joints(HOME), 0, 0.002, 60, r.period).points().to_vec();
    for p in &mut points[30..] {
        p.position[0] += 0.05; // 0.052 rad in one cycle; v_max * dt = 0.0126 rad
    }
    let before_jump = points[29].position[0];
    r.request(ArmCommand::Track(
        Trajectory::new(r.period, points).unwrap(),
    ));
    let n = r.run_until(40, "jump refused", |r| r.stop_reason().is_some());
    assert_eq!(n, 31, "stopped in the cycle point 30 was due");
    match r.stop_reason() {
        Some(StopReason::LimitViolation {
            joint: 0,
            what: "position step per cycle",
            value,
            limit,
        }) => {
            assert!((value - 0.052).abs() < 1e-9, "{value}");
            assert!((limit - std::f64::consts::PI * 0.004).abs() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
    r.assert_quick_stop_within_two_cycles();
    let applied = r.arm.drives[0].applied1.target_position;
    assert!(f64::from(applied) / INCREMENTS_PER_RAD <= before_jump + 1e-6);
}

#[test]
fn a_target_beyond_the_position_limit_is_refused() {
    let mut r = Rig::new();
    r.holding();
    let upper = r.config.joints[2].position_max;
    // From HOME (1.5 rad) in 0.01 rad steps: point 147 is the first beyond 2.967 rad.
    let t = ramp(joints(HOME), 2, 0.01, 200, r.period);
    let first_beyond = t
        .points()
        .iter()
        .position(|p| p.position[2] > upper)
        .unwrap();
    r.request(ArmCommand::Track(t));
    let n = r.run_until(300, "position limit", |r| r.stop_reason().is_some());
    assert_eq!(n, first_beyond + 1);
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::LimitViolation { joint: 2, what: "position", limit, .. }) if limit == upper
    ));
    r.assert_quick_stop_within_two_cycles();
    assert!(r.arm.drives[2].position <= upper);
}

#[test]
fn floating_beyond_the_speed_or_position_limit_stops_the_arm() {
    let mut r = Rig::new();
    r.holding();
    r.request(ArmCommand::Teach(TeachParams::default()));
    r.request(ArmCommand::RefreshEnabling);
    r.arm.drives[4].hand_velocity = 3.5; // beyond pi rad/s
    let n = r.run_until(10, "speed limit", |r| r.stop_reason().is_some());
    assert!(n <= 4, "{n}");
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::LimitViolation {
            joint: 4,
            what: "measured velocity",
            ..
        })
    ));
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn a_requested_quick_stop_is_always_accepted() {
    let mut r = Rig::new();
    r.holding();
    for _ in 0..driver::REQUEST_CAPACITY {
        let _ = r.ctrl.request(ArmCommand::Hold);
    }
    assert!(r.ctrl.request(ArmCommand::Hold).is_err(), "queue full");
    r.request(ArmCommand::QuickStop);
    r.step();
    assert_eq!(r.stop_reason(), Some(StopReason::Requested));
    r.assert_quick_stop_within_two_cycles();
    r.request(ArmCommand::Enable);
    r.step();
    assert_eq!(
        r.ctrl.state().last_refusal.unwrap().why,
        "reset the quick stop first"
    );
}

// ---- bad input on the bus, in every mode that moves the arm ------------------------------

/// The modes a fault can strike in.
#[derive(Debug, Clone, Copy)]
enum Moving {
    Hold,
    Teach,
    Track,
}

const MOVING: [Moving; 3] = [Moving::Hold, Moving::Teach, Moving::Track];

impl Rig {
    /// Holding, then in `mode` for a few cycles: floating in teach mode (the enabling signal
    /// refreshed for 10 s), or half-way into a 2 s ramp of q2.
    fn moving(mode: Moving) -> Rig {
        let mut r = Rig::new();
        r.holding();
        match mode {
            Moving::Hold => {}
            Moving::Teach => {
                r.request(ArmCommand::Teach(TeachParams {
                    enabling_timeout: Duration::from_secs(10),
                    ..TeachParams::default()
                }));
                r.request(ArmCommand::RefreshEnabling);
                r.arm.drives[0].hand_velocity = 0.1;
            }
            Moving::Track => {
                let t = ramp(joints(HOME), 1, 0.0005, 500, r.period);
                r.request(ArmCommand::Track(t));
            }
        }
        r.steps(3);
        assert_eq!(r.phase(), r.expected_phase(mode));
        r
    }

    fn expected_phase(&self, mode: Moving) -> Phase {
        match mode {
            Moving::Hold => Phase::Holding,
            Moving::Teach => Phase::Teaching { floating: true },
            Moving::Track => Phase::Tracking,
        }
    }

    /// Puts a raw frame on the bus now, so the controller's next cycle drains it.
    fn inject(&mut self, raw_id: u32, data: &[u8]) {
        self.arm.inject(raw_id, data);
        self.arm.step(&mut self.drives_end, self.clock.now());
    }
}

#[test]
fn frames_for_no_configured_drive_are_ignored_in_every_mode() {
    for mode in MOVING {
        let mut r = Rig::moving(mode);
        let q = r.ctrl.state().position;
        let frames: [(u32, &[u8]); 8] = [
            (0x123, &[0xDE, 0xAD]),                                  // no CANopen object
            (0x7FF, &[]),                                            // highest id, empty
            (0x1A0, &[0x37, 0x06, 8, 0, 0, 0, 0]),                   // TPDO1 of node 32, not ours
            (0x0A0, &[0x10]),                                        // EMCY of node 32, short
            (0x720, &[]),                                            // heartbeat of node 32, empty
            (0x583, &[0x60, 0x40, 0x60, 0, 0, 0, 0, 0]), // SDO response nobody asked for
            (0x5FF, &[0xFF; 8]),                         // SDO response of node 127 (the master)
            (0x183, &[0x37, 0x06, 8, 0x12, 0x34, 0x56, 0x78, 0x9A]), // TPDO1 one byte long
        ];
        for _ in 0..20 {
            for (id, data) in frames {
                if id == 0x183 {
                    // CiA 301: a PDO longer than its mapping is used, the rest ignored.
                    let mut t = r.arm.drives[2].position * INCREMENTS_PER_RAD;
                    t = t.round();
                    let mut d = data.to_vec();
                    d[3..7].copy_from_slice(&(t as i32).to_le_bytes());
                    r.inject(id, &d);
                } else {
                    r.inject(id, data);
                }
            }
            r.step();
        }
        assert_eq!(r.phase(), r.expected_phase(mode), "{mode:?}");
        assert_eq!(r.ctrl.rejected_frames(), 0, "{mode:?}");
        let moved = r.ctrl.state().position - q;
        match mode {
            Moving::Hold => assert!(moved.amax() < 1e-6, "{mode:?}: {moved}"),
            // 20 cycles at 0.1 rad/s, and 20 points of 0.0005 rad.
            Moving::Teach => assert!((moved[0] - 0.008).abs() < 1e-3, "{moved}"),
            Moving::Track => assert!((moved[1] - 0.01).abs() < 1e-3, "{moved}"),
        }
    }
}

#[test]
fn a_frame_too_short_for_its_layout_stops_the_arm_and_names_the_frame() {
    // (drive, COB-ID, bytes, what, the layout's length)
    let cases: [(usize, u32, &[u8], &str, u8); 4] = [
        (2, 0x183, &[0x37, 0x06, 8, 0, 0], "TPDO1", 7),
        (4, 0x285, &[0, 0, 0, 0], "TPDO2", 8),
        (0, 0x081, &[0x10, 0x42], "EMCY", 8),
        (5, 0x706, &[], "heartbeat", 1),
    ];
    for mode in MOVING {
        for (joint, id, data, what, expected) in cases {
            let mut r = Rig::moving(mode);
            r.inject(id, data);
            r.step();
            let reason = StopReason::BadFrame {
                joint,
                what,
                cob_id: id as u16,
                len: data.len() as u8,
                expected,
            };
            assert_eq!(r.stop_reason(), Some(reason), "{mode:?} {what}");
            assert_eq!(r.ctrl.rejected_frames(), 1);
            r.assert_quick_stop_within_two_cycles();
        }
    }
    let mut r = Rig::moving(Moving::Hold);
    r.inject(0x183, &[0x37, 0x06, 8, 0, 0]);
    r.step();
    assert_eq!(
        r.stop_reason().unwrap().to_string(),
        "q3: TPDO1 frame 0x183 has 5 data bytes, its layout needs 7; the drive's mapping does \
         not match the bus contract"
    );
}

#[test]
fn a_heartbeat_out_of_operational_stops_the_arm_and_an_undefined_one_is_not_a_beat() {
    for mode in MOVING {
        for (byte, state) in [(0x7F, NmtState::PreOperational), (0x04, NmtState::Stopped)] {
            let mut r = Rig::moving(mode);
            r.inject(0x704, &[byte]);
            r.step();
            assert_eq!(
                r.stop_reason(),
                Some(StopReason::LeftOperational {
                    joint: 3,
                    state: state.name()
                }),
                "{mode:?}"
            );
            r.assert_quick_stop_within_two_cycles();
        }
    }
    let mut r = Rig::moving(Moving::Hold);
    r.inject(0x704, &[0x7F]);
    r.step();
    assert_eq!(
        r.stop_reason().unwrap().to_string(),
        "q4: the drive left NMT operational (its heartbeat says pre-operational)"
    );
    // Bytes CiA 301 gives no state: counted, no stop, and not taken as a sign of life.
    let mut r = Rig::moving(Moving::Hold);
    r.arm.drives[3].silent = true;
    // The last real beat: how long ago depends on the heartbeat's phase at this point.
    let last_beat = r.arm.drives[3].next_heartbeat - r.arm.heartbeat;
    let mut n = 0;
    while r.stop_reason().is_none() && n < 50 {
        r.arm.inject(0x704, &[0x33]);
        r.step();
        n += 1;
    }
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::HeartbeatLost { joint: 3, .. })
    ));
    // Stopped in the first cycle past the drive timeout (60 ms) after the last real beat
    // reached the controller (in the cycle after the drive sent it).
    let detected = r.clock.now() - r.period - (last_beat + r.period);
    assert!(
        detected > Duration::from_millis(60) && detected <= Duration::from_millis(60) + r.period,
        "stopped {detected:?} after the last beat, {n} cycles"
    );
    // Every undefined byte injected before the stop was counted.
    assert!(
        r.ctrl.rejected_frames() + 1 >= n,
        "{} of {n}",
        r.ctrl.rejected_frames()
    );
}

#[test]
fn an_emergency_during_bring_up_fails_it_with_the_code() {
    let mut r = Rig::new();
    r.request(ArmCommand::BringUp);
    r.run_until(
        100,
        "configuring",
        |r| matches!(r.phase(), Phase::BringingUp { step, .. } if step.contains("config")),
    );
    r.arm.emergency(5, 0x3210);
    r.arm.step(&mut r.drives_end, r.clock.now());
    r.step();
    r.assert_stopped(
        StopReason::Emergency {
            joint: 5,
            code: 0x3210,
            meaning: canopen::emcy::meaning(0x3210),
        },
        "q6: emergency message, error code 0x3210 (DC link over-voltage)",
    );
    // An error reset (code 0) is not an emergency.
    let mut r = Rig::new();
    r.holding();
    r.arm.emergency(5, 0);
    r.steps(5);
    assert_eq!(r.phase(), Phase::Holding);
}

#[test]
fn bad_frames_during_bring_up_are_counted_not_fatal() {
    // A drive may still send with its own mapping until the NMT reset reaches it.
    let mut r = Rig::new();
    r.request(ArmCommand::BringUp);
    r.step();
    r.inject(0x181, &[0x40, 0x02]);
    r.up();
    assert_eq!(r.ctrl.rejected_frames(), 1);
    assert_eq!(r.phase(), Phase::Disabled);
}

#[test]
fn a_drive_that_stops_answering_stops_the_others_in_every_mode() {
    for mode in MOVING {
        // Dead: no TPDO, no heartbeat.
        let mut r = Rig::moving(mode);
        r.arm.drives[3].dead = true;
        let n = r.run_until(10, "stale", |r| r.stop_reason().is_some());
        assert!(n <= 6, "{mode:?}: {n} cycles");
        assert_eq!(
            r.stop_reason(),
            Some(StopReason::StaleProcessData {
                joint: 3,
                cycles: 5
            }),
            "{mode:?}"
        );
        r.assert_quick_stop_within_two_cycles();
        // Only TPDO2 missing: the velocity that damping and the speed watchdog use is stale.
        let mut r = Rig::moving(mode);
        r.arm.drives[1].tpdo2_off = true;
        let n = r.run_until(10, "stale TPDO2", |r| r.stop_reason().is_some());
        assert!(n <= 6, "{mode:?}: {n} cycles");
        assert_eq!(
            r.stop_reason(),
            Some(StopReason::StaleProcessData {
                joint: 1,
                cycles: 5
            }),
            "{mode:?}"
        );
        r.assert_quick_stop_within_two_cycles();
    }
}

#[test]
fn an_emergency_stops_the_arm_in_every_mode_and_names_the_code() {
    for mode in MOVING {
        let mut r = Rig::moving(mode);
        r.arm.emergency(1, 0x2310);
        r.arm.step(&mut r.drives_end, r.clock.now());
        r.step();
        assert_eq!(
            r.stop_reason(),
            Some(StopReason::Emergency {
                joint: 1,
                code: 0x2310,
                meaning: canopen::emcy::meaning(0x2310),
            }),
            "{mode:?}"
        );
        r.assert_quick_stop_within_two_cycles();
        assert_eq!(
            r.stop_reason().unwrap().to_string(),
            "q2: emergency message, error code 0x2310 (continuous over-current)"
        );
    }
}

/// Random frames (any identifier, any length, drives' COB-IDs favoured) into a running
/// controller: it never panics, keeps cycling, counts exactly the frames on a drive's COB-IDs
/// that are too short (or, for EMCY and heartbeat, of the wrong length), and whatever stop the
/// frames cause leaves every live drive quick-stopped.
#[test]
fn random_frames_never_panic_and_every_malformed_one_is_counted() {
    let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        // xorshift64*: deterministic, no dependency.
        seed ^= seed >> 12;
        seed ^= seed << 25;
        seed ^= seed >> 27;
        seed.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    for mode in MOVING {
        let mut r = Rig::moving(mode);
        let mut malformed = 0u64;
        for cycle in 0..200 {
            // The drives put this cycle's frames on the bus after the controller's cycle:
            // it drains them in the next one.
            let drained = malformed;
            for _ in 0..next() % 4 {
                let x = next();
                let node = 1 + (x % 6) as u32;
                let id = match (x >> 8) % 6 {
                    0 => 0x180 + node,
                    1 => 0x280 + node,
                    2 => 0x080 + node,
                    3 => 0x700 + node,
                    4 => 0x580 + node,
                    _ => (x >> 16) as u32 & 0x7FF,
                };
                let len = ((x >> 32) % 9) as usize;
                let data: Vec<u8> = (0..len).map(|i| (x >> (40 + i * 3)) as u8).collect();
                let data = &data[..];
                let needs = match id & 0x780 {
                    _ if !(1..=6).contains(&(id & 0x7F)) => None,
                    0x180 => Some(len < 7),
                    0x280 => Some(len < 8),
                    0x080 => Some(len != 8),
                    0x700 => Some(len != 1 || NmtState::from_code(data[0]).is_none()),
                    _ => None,
                };
                if needs == Some(true) {
                    malformed += 1;
                }
                r.arm.inject(id, data);
            }
            r.step();
            assert_eq!(r.ctrl.rejected_frames(), drained, "{mode:?} cycle {cycle}");
        }
        assert!(
            malformed > 20,
            "the sweep exercised the rejection ({malformed})"
        );
        assert!(r.stop_reason().is_some(), "{mode:?}: {}", r.phase());
        let t = r.ctrl.state().time;
        r.steps(3);
        assert!(r.ctrl.state().time > t, "still cycling");
        assert!(support::Drives::all_quick_stopped(&r.arm), "{mode:?}");
    }
}

// ---- allocation -------------------------------------------------------------------------------

#[test]
fn running_cycles_never_allocate() {
    let mut r = Rig::new();
    r.holding();
    let t = ramp(joints(HOME), 1, 0.004, 300, r.period);
    let count = |r: &mut Rig, cycles: usize| -> u64 {
        let mut total = 0;
        for _ in 0..cycles {
            let now = r.clock.now();
            ALLOCATIONS.store(0, Ordering::Relaxed);
            COUNTING.with(|c| c.set(true));
            r.ctrl.cycle(&mut r.master, now);
            COUNTING.with(|c| c.set(false));
            total += ALLOCATIONS.load(Ordering::Relaxed);
            r.arm.step(&mut r.drives_end, now);
            r.clock.advance(r.period);
        }
        total
    };
    assert_eq!(count(&mut r, 100), 0, "holding");
    let tool = arm_model::Payload::point(1.0, nalgebra::Vector3::new(0.0, 0.0, 0.05));
    r.request(ArmCommand::SetPayload(tool));
    assert_eq!(count(&mut r, 2), 0, "setting the payload");
    assert_eq!(r.ctrl.state().payload, tool);
    r.request(ArmCommand::Track(t));
    assert_eq!(count(&mut r, 320), 0, "tracking");
    r.request(ArmCommand::Teach(TeachParams::default()));
    r.request(ArmCommand::RefreshEnabling);
    assert_eq!(count(&mut r, 100), 0, "teaching");
    r.request(ArmCommand::QuickStop);
    assert_eq!(count(&mut r, 20), 0, "quick stop");
    assert!(matches!(r.phase(), Phase::QuickStopped { .. }));
    // The counter works: a cycle that starts bring-up allocates.
    r.request(ArmCommand::FaultReset);
    count(&mut r, 10);
    r.request(ArmCommand::BringUp);
    assert!(count(&mut r, 5) > 0);
}

#[test]
fn homing_cycles_never_allocate() {
    // The shipped description (incremental encoders) on scripted drives, which enable but run
    // no homing: the run stays in progress, sending mode 6 and bit 4, until its timeout.
    let mut r = Rig::build(support::shipped_config(), |_, _, period| {
        ScriptedArm::new(HOME, period)
    });
    r.up();
    r.request(ArmCommand::Home);
    let mut total = 0;
    for _ in 0..200 {
        let now = r.clock.now();
        ALLOCATIONS.store(0, Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        r.ctrl.cycle(&mut r.master, now);
        COUNTING.with(|c| c.set(false));
        total += ALLOCATIONS.load(Ordering::Relaxed);
        r.arm.step(&mut r.drives_end, now);
        r.clock.advance(r.period);
    }
    assert!(
        matches!(r.phase(), Phase::BringingUp { step: "homing", .. }),
        "{}",
        r.phase()
    );
    assert_eq!(total, 0, "homing");
    // The drives were enabled in homing mode with homing operation start.
    let d = &r.arm.drives[0];
    assert_eq!(d.applied1.mode, 6);
    assert_eq!(d.applied1.controlword, 0x1F);
}
