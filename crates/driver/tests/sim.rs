//! The CANopen backend against the simulated arm (sim/) over the in-process bus, on simulated
//! time with the design note's co-simulation loop: the controller sees only CAN frames.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod support;

use std::time::Duration;

use arm_model::{ArmConfig, Joints};
use canopen::NodeId;
use canopen::{CanBus, CanFrame, Clock};
use driver::{
    ArmCommand, BusState, DriveState, Phase, StopReason, TeachParams, TrackPush, Trajectory,
    TrajectoryPoint,
};
use nalgebra::Vector3;
use sim::{Fault, HandTarget, PowerState, SimConfig, Simulator};
use support::{Drives, config};

type Rig = support::Rig<Simulator>;

impl Rig {
    fn new() -> Rig {
        Rig::with(|_| {}, |_| {})
    }

    /// A rig whose arm config and simulator config the test may adjust first.
    fn with(edit: impl FnOnce(&mut ArmConfig), edit_sim: impl FnOnce(&mut SimConfig)) -> Rig {
        let mut config = config();
        edit(&mut config);
        Rig::build(config, |config, model, _| {
            let mut sim_config = SimConfig::from_arm(config, model).unwrap();
            edit_sim(&mut sim_config);
            Simulator::new(sim_config, model).unwrap()
        })
    }

    fn q(&self) -> Joints {
        *self.arm.plant().q()
    }

    fn tool(&self) -> Vector3<f64> {
        self.arm.tool_position()
    }
}

fn max_abs(v: &Joints) -> f64 {
    v.amax()
}

// ---- bring-up and modes ---------------------------------------------------------------------

#[test]
fn brings_up_all_six_drives_and_reads_the_simulated_pose() {
    let mut r = Rig::new();
    r.request(ArmCommand::BringUp);
    let n = r.run_until(200, "bring-up", |r| r.phase() == Phase::Disabled);
    assert!(n <= 60, "{n} cycles");
    assert_eq!(r.ctrl.state().drives, [DriveState::SwitchOnDisabled; 6]);
    let resolution = 1.0 / r.config.joints[0].increments_per_rad;
    let err = r.ctrl.state().position - r.q();
    assert!(max_abs(&err) <= resolution, "driver vs sim: {err}");
    let home = Joints::from_row_slice(&r.config.home);
    assert!(
        max_abs(&(r.q() - home)) < 1e-9,
        "brakes held the arm at home"
    );
    r.request(ArmCommand::Enable);
    let n = r.run_until(100, "enable", |r| r.phase() == Phase::Holding);
    assert!(n <= 10, "{n} cycles to operation enabled");
    assert!(
        r.arm
            .snapshot()
            .drives
            .iter()
            .all(|d| d.state == PowerState::OperationEnabled)
    );
    let tool = r.ctrl.state().tool.translation.vector;
    assert!((tool - r.tool()).norm() < 1e-5, "tool pose from FK");
}

#[test]
fn hold_keeps_the_pose() {
    let mut r = Rig::new();
    r.holding();
    let q0 = r.q();
    let tool0 = r.tool();
    let mut worst: f64 = 0.0;
    let mut worst_tool: f64 = 0.0;
    for _ in 0..1250 {
        r.step();
        worst = worst.max(max_abs(&(r.q() - q0)));
        worst_tool = worst_tool.max((r.tool() - tool0).norm());
    }
    println!("hold: worst joint drift {worst:.3e} rad, tool {worst_tool:.3e} m over 5 s");
    // Measured: 1.9e-6 rad and 1.9e-6 m (the drives' position loops with g(q) feed-forward).
    assert!(worst < 1e-5, "joint drift {worst} rad");
    assert!(worst_tool < 1e-5, "tool drift {worst_tool} m");
    assert_eq!(r.phase(), Phase::Holding);
}

fn teach_params(r: &Rig) -> TeachParams {
    driver::teach_params(&r.config)
}

#[test]
fn teach_floats_still_without_a_hand_and_follows_a_small_pull() {
    let mut r = Rig::new();
    r.holding();
    let params = teach_params(&r);
    r.request(ArmCommand::Teach(params));
    let tool0 = r.tool();
    let mut worst: f64 = 0.0;
    for i in 0..2500 {
        if i % 10 == 0 {
            r.request(ArmCommand::RefreshEnabling);
        }
        r.step();
        worst = worst.max((r.tool() - tool0).norm());
    }
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
    println!("teach without a hand: tool drift {worst:.3e} m over 10 s");
    // Measured: 0.09 mm (the model is exact; what is left is latency and quantisation).
    assert!(worst < 0.3e-3, "floating arm drifted {worst} m");

    // A hand pulls the tool 1 cm along +x (a spring: 15 N at first, less as it gets there).
    let target = tool0 + Vector3::new(0.01, 0.0, 0.0);
    r.arm.set_hand_target(HandTarget::Hold(target));
    for i in 0..500 {
        if i % 10 == 0 {
            r.request(ArmCommand::RefreshEnabling);
        }
        r.step();
    }
    let moved = r.tool() - tool0;
    println!("teach with a hand: moved {moved:?} in 2 s");
    // Measured: 8.7 mm of the 10 mm (the uncompensated fifth of the Coulomb friction holds
    // the rest against the weakening spring).
    assert!(
        moved.x > 0.007,
        "the hand moved the tool only {} m",
        moved.x
    );
    assert!(
        (r.tool() - target).norm() < 2.5e-3,
        "{}",
        (r.tool() - target).norm()
    );
    // Let go: the damped arm stays where it was left.
    r.arm.set_hand_target(HandTarget::Free);
    r.steps(50);
    let left = r.tool();
    for i in 0..500 {
        if i % 10 == 0 {
            r.request(ArmCommand::RefreshEnabling);
        }
        r.step();
    }
    println!("after letting go: {:.3e} m", (r.tool() - left).norm());
    assert!((r.tool() - left).norm() < 0.5e-3);
}

#[test]
fn without_the_enabling_signal_the_hand_cannot_move_the_arm() {
    let mut r = Rig::new();
    r.holding();
    r.request(ArmCommand::Teach(teach_params(&r)));
    r.step();
    let tool0 = r.tool();
    r.arm
        .set_hand_target(HandTarget::Hold(tool0 + Vector3::new(0.03, 0.0, 0.0)));
    r.steps(500);
    assert_eq!(r.phase(), Phase::Teaching { floating: false });
    let moved = (r.tool() - tool0).norm();
    println!("held against the hand: {moved:.3e} m");
    assert!(moved < 0.1e-3, "moved {moved} m while holding");
}

/// A smooth rest-to-rest move of joints 1..3: q(t) = q0 + a (1 - cos(pi t / T)) / 2.
fn smooth_move(q0: Joints, amplitude: Joints, duration: f64, period: Duration) -> Trajectory {
    let dt = period.as_secs_f64();
    let n = (duration / dt).round() as usize + 1;
    let points = (0..n)
        .map(|i| {
            let t = i as f64 * dt;
            let s = std::f64::consts::PI * t / duration;
            TrajectoryPoint {
                position: q0 + amplitude * (0.5 * (1.0 - s.cos())),
                velocity: amplitude * (0.5 * std::f64::consts::PI / duration * s.sin()),
            }
        })
        .collect();
    Trajectory::new(period, points).unwrap()
}

#[test]
fn track_follows_a_trajectory_within_a_stated_error() {
    let mut r = Rig::new();
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let amplitude = Joints::from_row_slice(&[0.4, -0.3, 0.3, 0.5, -0.5, 0.6]);
    let t = smooth_move(q0, amplitude, 2.0, r.period);
    let points: Vec<Joints> = t.points().iter().map(|p| p.position).collect();
    r.request(ArmCommand::Track(t));
    let mut worst: f64 = 0.0;
    let mut k = 0usize;
    while r.phase() != Phase::Holding || k < 3 {
        r.step();
        // Setpoint k is sent in cycle k and applied at SYNC k + 1: compare the joint with it.
        if let Some(p) = r.ctrl.state().track
            && k >= 2
            && p.index >= 2
        {
            let applied = points[p.index - 1];
            worst = worst.max(max_abs(&(r.q() - applied)));
        }
        k += 1;
        assert!(k < 700, "tracking never ended");
    }
    r.steps(100);
    let final_error = max_abs(&(r.q() - points[points.len() - 1]));
    println!("track: worst error {worst:.3e} rad, final {final_error:.3e} rad");
    // Measured: 3.1e-3 rad worst (peak speed 0.47 rad/s), 0.6e-3 rad 0.4 s after the end.
    assert!(worst < 5e-3, "worst tracking error {worst} rad");
    assert!(final_error < 1e-3, "final error {final_error} rad");
    assert!(r.ctrl.state().track.unwrap().done());
    // A fast move's own dynamics are not taken for a push.
    assert_eq!(r.ctrl.state().track.unwrap().push, TrackPush::None);
}

/// Joint 1 (the vertical pan axis, no gravity torque) from rest to `speed` over `ramp_time`
/// (cosine velocity profile), then at `speed` for `cruise` seconds.
fn pan_at_speed(
    q0: Joints,
    speed: f64,
    ramp_time: f64,
    cruise: f64,
    period: Duration,
) -> Trajectory {
    let dt = period.as_secs_f64();
    let n = ((ramp_time + cruise) / dt).round() as usize + 1;
    let points = (0..n)
        .map(|i| {
            let t = i as f64 * dt;
            let (dq, v) = if t < ramp_time {
                let s = std::f64::consts::PI * t / ramp_time;
                (
                    0.5 * speed * (t - ramp_time / std::f64::consts::PI * s.sin()),
                    0.5 * speed * (1.0 - s.cos()),
                )
            } else {
                (0.5 * speed * ramp_time + speed * (t - ramp_time), speed)
            };
            let mut q = q0;
            q[0] += dq;
            let mut qd = Joints::zeros();
            qd[0] = v;
            TrajectoryPoint {
                position: q,
                velocity: qd,
            }
        })
        .collect();
    Trajectory::new(period, points).unwrap()
}

#[test]
fn a_quick_stop_from_speed_stops_within_the_distance_the_description_implies() {
    // Drives whose factory quick-stop ramp (50 rad/s²) is not the description's (10 rad/s²):
    // the stopping distance must be the description's all the same, as bring-up writes 0x6085.
    let mut r = Rig::with(
        |_| {},
        |s| {
            for j in &mut s.joints {
                j.quick_stop_deceleration = 50.0;
            }
        },
    );
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let t = pan_at_speed(q0, 1.5, 0.4, 1.0, r.period);
    r.request(ArmCommand::Track(t));
    r.steps(200); // 0.4 s ramp and 0.4 s at speed
    r.request(ArmCommand::QuickStop);
    // The drive starts its ramp at the SYNC after the cycle that sent the quick stop.
    r.run_until(3, "drives quick-stopped", |r| r.arm.all_quick_stopped());
    let (q_start, v_start) = (r.q()[0], r.arm.plant().qd()[0]);
    r.run_until(200, "the ramp's end", |r| {
        r.arm.plant().qd()[0].abs() < 1e-3
    });
    r.steps(50);
    let travelled = r.q()[0] - q_start;
    let expected = r.config.joints[0].stopping_distance(v_start);
    println!(
        "quick stop from {v_start:.3} rad/s: {:.1} mrad, v²/(2a) = {:.1} mrad at {} rad/s²",
        travelled * 1e3,
        expected * 1e3,
        r.config.joints[0].quick_stop_deceleration()
    );
    // The drive's position loop lags its ramp by a few mrad; the factory ramp would stop in
    // a fifth of the distance.
    assert!(
        (travelled - expected).abs() < 0.1 * expected,
        "stopped in {travelled} rad, the description implies {expected} rad"
    );
}

// ---- faults -----------------------------------------------------------------------------------

#[test]
fn a_silent_heartbeat_stops_the_arm_in_time() {
    let mut r = Rig::new();
    r.holding();
    r.arm
        .inject(Fault::HeartbeatSilent(NodeId::new(3).unwrap()))
        .unwrap_or_else(|e| panic!("{e}"));
    let n = r.run_until(40, "heartbeat lost", |r| r.stop_reason().is_some());
    match r.stop_reason() {
        Some(StopReason::HeartbeatLost {
            joint: 2,
            silent_for,
        }) => {
            assert!(silent_for > Duration::from_millis(60));
            assert!(silent_for <= Duration::from_millis(64), "{silent_for:?}");
        }
        other => panic!("{other:?}"),
    }
    assert!(n <= 21, "{n} cycles");
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn a_dead_node_stops_the_arm_after_five_stale_cycles() {
    let mut r = Rig::new();
    r.holding();
    r.arm
        .inject(Fault::NodeDead(NodeId::new(5).unwrap()))
        .unwrap_or_else(|e| panic!("{e}"));
    let n = r.run_until(20, "stale", |r| r.stop_reason().is_some());
    assert_eq!(
        r.stop_reason(),
        Some(StopReason::StaleProcessData {
            joint: 4,
            cycles: 5
        })
    );
    assert!(n <= 6, "{n}");
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn an_emergency_on_the_bus_stops_the_arm_in_the_next_cycle() {
    let mut r = Rig::new();
    r.holding();
    // A third node on the bus speaks for drive 5: the driver cannot tell it from the drive.
    let mut other = r.bus.endpoint();
    let emcy = CanFrame::from_raw(0x085, &[0x10, 0x42, 0x08, 0, 0, 0, 0, 0]).unwrap();
    other.send(&emcy).unwrap();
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
    // The quick-stopped arm stays where it was.
    let q = r.q();
    r.steps(250);
    assert!(max_abs(&(r.q() - q)) < 2e-3, "{}", max_abs(&(r.q() - q)));
}

#[test]
fn a_following_error_stops_the_arm() {
    // A tight window (1 mrad) and a hand pushing the held arm: the joint lags its demand.
    let mut r = Rig::with(
        |c| {
            for j in &mut c.joints {
                j.following_error_window = 0.001;
            }
        },
        |_| {},
    );
    r.holding();
    let tool = r.tool();
    r.arm
        .set_hand_target(HandTarget::Hold(tool + Vector3::new(0.0, 0.0, -0.1)));
    let n = r.run_until(100, "following error", |r| r.stop_reason().is_some());
    match r.stop_reason() {
        Some(StopReason::FollowingError { error, .. }) => {
            assert!(error.abs() > 0.001, "{error}");
        }
        other => panic!("{other:?} after {n} cycles"),
    }
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn bus_off_stops_the_arm() {
    let mut r = Rig::new();
    r.holding();
    r.bus.set_bus_off(true);
    r.step();
    assert_eq!(r.stop_reason(), Some(StopReason::BusOff));
    // The in-process bus goes off for every node: the simulated drives see it too and
    // take their own fault reaction. When it returns, the master keeps sending quick stop.
    r.bus.set_bus_off(false);
    let n = r.run_until(2, "drives stopped", |r| {
        r.arm
            .snapshot()
            .drives
            .iter()
            .all(|d| matches!(d.state, PowerState::QuickStopActive | PowerState::Fault))
    });
    assert!(n <= 2);
    assert_eq!(
        r.stop_reason(),
        Some(StopReason::BusOff),
        "the first cause stays"
    );
}

#[test]
fn error_passive_mid_track_stops_the_arm_and_it_is_enabled_again_once_active() {
    let mut r = Rig::new();
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let amplitude = Joints::from_row_slice(&[0.4, -0.3, 0.3, 0.5, -0.5, 0.6]);
    let t = smooth_move(q0, amplitude, 2.0, r.period);
    let end = t.points()[t.len() - 1].position;
    r.request(ArmCommand::Track(t));
    r.steps(250); // 1 s: half-way, at the peak speed
    assert_eq!(r.phase(), Phase::Tracking);
    let speed = max_abs(r.arm.plant().qd());
    let at_stop = r.q();
    r.bus.set_state(canopen::BusState::ErrorPassive);
    r.step();
    assert_eq!(r.stop_reason(), Some(StopReason::BusErrorPassive));
    assert_eq!(r.ctrl.state().bus, BusState::ErrorPassive);
    r.assert_quick_stop_within_two_cycles();
    r.steps(125);
    let coast = max_abs(&(r.q() - at_stop));
    let rest = max_abs(r.arm.plant().qd());
    println!(
        "error-passive at {speed:.3} rad/s: the arm coasted {coast:.4} rad, {rest:.1e} rad/s 0.5 s later"
    );
    assert!(speed > 0.4, "the stop came at speed: {speed} rad/s");
    // Measured: 0.016 rad of coasting, 1.9e-3 rad/s left of the 0.47 rad/s.
    assert!(rest < 1e-2, "still moving at {rest} rad/s");
    assert!(coast < 0.1, "coasted {coast} rad");
    assert!(
        max_abs(&(r.q() - end)) > 0.2,
        "the rest of the move never ran"
    );

    // Back to error-active: reset and enable as after any stop, holding where it stopped.
    r.bus.set_state(canopen::BusState::ErrorActive);
    r.step();
    assert_eq!(
        r.stop_reason(),
        Some(StopReason::BusErrorPassive),
        "latched"
    );
    let stopped_at = r.q();
    r.request(ArmCommand::FaultReset);
    r.run_until(50, "reset", |r| r.phase() == Phase::Disabled);
    r.request(ArmCommand::Enable);
    r.run_until(50, "enabled", |r| r.phase() == Phase::Holding);
    r.steps(50);
    assert!(
        r.arm
            .snapshot()
            .drives
            .iter()
            .all(|d| d.state == PowerState::OperationEnabled)
    );
    let moved = max_abs(&(r.q() - stopped_at));
    assert!(moved < 1e-2, "held where it stopped, moved {moved} rad");
}

#[test]
fn a_setpoint_jump_and_a_position_limit_stop_the_arm_before_the_drive_sees_them() {
    let mut r = Rig::new();
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let mut amplitude = Joints::zeros();
    amplitude[1] = 0.2;
    let mut points = smooth_move(q0, amplitude, 1.0, r.period).points().to_vec();
    for p in &mut points[100..] {
        p.position[1] += 0.03;
    }
    r.request(ArmCommand::Track(
        Trajectory::new(r.period, points).unwrap(),
    ));
    let n = r.run_until(200, "jump", |r| r.stop_reason().is_some());
    assert_eq!(n, 101);
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::LimitViolation {
            joint: 1,
            what: "position step per cycle",
            ..
        })
    ));
    r.assert_quick_stop_within_two_cycles();

    let mut r = Rig::new();
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let upper = r.config.joints[5].position_max;
    let mut amplitude = Joints::zeros();
    amplitude[5] = upper - q0[5] + 0.1;
    let t = smooth_move(q0, amplitude, 3.0, r.period);
    r.request(ArmCommand::Track(t));
    r.run_until(1000, "position limit", |r| r.stop_reason().is_some());
    assert!(matches!(
        r.stop_reason(),
        Some(StopReason::LimitViolation {
            joint: 5,
            what: "position",
            ..
        })
    ));
    // The last target sent is inside the range; the arm then stops on the drive's quick
    // stop ramp, within its stopping distance.
    assert!(r.ctrl.state().setpoint[5] <= upper);
    r.assert_quick_stop_within_two_cycles();
    let v = r.q()[5];
    r.steps(100);
    let overshoot = r.q()[5] - upper;
    println!("position limit: stopped {overshoot:.4} rad past the limit ({v:.4} when stopped)");
    assert!(overshoot < 0.03, "{} beyond {upper}", r.q()[5]);
}

#[test]
fn the_drives_stop_when_the_master_dies() {
    let mut r = Rig::new();
    r.holding();
    // The master stops cycling (its thread died): only the simulator runs on.
    let mut quick = None;
    for k in 0..100 {
        let now = r.clock.now();
        r.arm.step(&mut r.drives_end, now).unwrap();
        r.clock.advance(r.period);
        let snap = r.arm.snapshot();
        if quick.is_none()
            && snap
                .drives
                .iter()
                .all(|d| d.state != PowerState::OperationEnabled)
        {
            quick = Some(k);
        }
    }
    let k = quick.expect("the drives never reacted to the master's silence");
    println!(
        "drives left operation enabled {} ms after the master's last cycle",
        k * 4
    );
    // 0x1016 consumer time 150 ms after the last heartbeat (at most 50 ms before).
    assert!(k * 4 <= 150 + 8, "{k}");
}

// ---- a push while tracking ------------------------------------------------------------------

/// Holding, then tracking a slow 4 s move, then the hand pushing the tool 50 mm along +y
/// over 0.5 s from 1 s in; steps until the arm gives way. Returns the rig and the tool
/// position at the push.
fn pushed_while_tracking() -> (Rig, Vector3<f64>) {
    let mut r = Rig::new();
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let amplitude = Joints::from_row_slice(&[0.3, 0.1, -0.1, 0.0, 0.0, 0.0]);
    r.request(ArmCommand::Track(smooth_move(q0, amplitude, 4.0, r.period)));
    r.steps(250);
    assert_eq!(r.phase(), Phase::Tracking);
    assert_eq!(r.ctrl.state().track.unwrap().push, TrackPush::None);
    let tool = r.tool();
    r.arm.set_hand_target(HandTarget::Push {
        by: Vector3::new(0.0, 0.05, 0.0),
        over: Duration::from_millis(500),
    });
    r.run_until(100, "yielding", |r| {
        r.ctrl.state().track.unwrap().push == TrackPush::Yielding
    });
    assert_eq!(r.phase(), Phase::Tracking, "a push is no fault");
    (r, tool)
}

#[test]
fn a_push_while_tracking_is_given_way_to_and_the_arm_holds_where_it_rests() {
    let (mut r, tool) = pushed_while_tracking();
    let n = r.run_until(1000, "the end of the yield", |r| {
        r.phase() != Phase::Tracking
    });
    let s = *r.ctrl.state();
    let track = s.track.unwrap();
    assert_eq!(s.phase, Phase::Holding, "{:?}", r.stop_reason());
    assert_eq!(track.push, TrackPush::Yielded);
    assert!(!track.done(), "{track:?}");
    let moved = r.tool() - tool;
    println!(
        "yield: gave way {:.1} mm (y {:.1} mm) and rested after {:.2} s",
        moved.norm() * 1e3,
        moved.y * 1e3,
        n as f64 * r.period.as_secs_f64()
    );
    assert!(moved.y > 0.03, "the arm gave way by {moved:?}");
    // And it holds there.
    let held = r.tool();
    r.steps(250);
    assert!((r.tool() - held).norm() < 1e-3);
    assert_eq!(r.phase(), Phase::Holding);
}

#[test]
fn a_yield_holds_after_its_longest_time_even_while_the_hand_still_pushes() {
    let mut r = Rig::with(|c| c.push.max_time = Duration::from_millis(100), |_| {});
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let amplitude = Joints::from_row_slice(&[0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
    r.request(ArmCommand::Track(smooth_move(q0, amplitude, 4.0, r.period)));
    r.steps(250);
    let tool = r.tool();
    // A hand that pushes 50 mm over half a second, still pushing when the yield's 0.1 s are
    // over (a yank would be stopped by the tool-speed guard, as in hand guiding).
    let _ = tool;
    r.arm.set_hand_target(HandTarget::Push {
        by: Vector3::new(0.0, 0.05, 0.0),
        over: Duration::from_millis(500),
    });
    r.run_until(100, "yielding", |r| {
        r.ctrl.state().track.unwrap().push == TrackPush::Yielding
    });
    let n = r.run_until(100, "the end of the yield", |r| {
        r.phase() != Phase::Tracking
    });
    assert_eq!(r.phase(), Phase::Holding, "{:?}", r.stop_reason());
    assert_eq!(r.ctrl.state().track.unwrap().push, TrackPush::Yielded);
    let secs = n as f64 * r.period.as_secs_f64();
    assert!((0.09..=0.11).contains(&secs), "held after {secs} s");
}

#[test]
fn a_yank_while_giving_way_is_stopped_by_the_hand_guiding_speed_limit() {
    // Giving way to a push is hand guiding: the teach mode's tool-speed guard holds. A hand
    // that jumps 80 mm away pulls the tool faster than 1.6 times the 250 mm/s limit but
    // below the yield's own 1 m/s cap (a 50 mm jump reached 389 mm/s, just short).
    let mut r = Rig::new();

    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let amplitude = Joints::from_row_slice(&[0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
    r.request(ArmCommand::Track(smooth_move(q0, amplitude, 4.0, r.period)));
    r.steps(250);
    let tool = r.tool();
    r.arm
        .set_hand_target(HandTarget::Hold(tool + Vector3::new(0.0, 0.08, 0.0)));
    let mut fastest: f64 = 0.0;
    let mut last = r.tool();
    for _ in 0..300 {
        r.step();
        fastest = fastest.max((r.tool() - last).norm() / r.period.as_secs_f64());
        last = r.tool();
        if r.phase() != Phase::Tracking {
            break;
        }
    }
    match r.stop_reason() {
        Some(StopReason::ToolSpeed { speed, limit, .. }) => {
            assert!((limit - 0.25).abs() < 1e-12);
            assert!(speed > 1.6 * limit && speed < 1.0, "{speed}");
        }
        other => panic!(
            "{other:?}: {:?}, the tool at most {fastest:.3} m/s",
            r.ctrl.state().track
        ),
    }
}

#[test]
fn a_fault_while_giving_way_to_a_push_still_quick_stops() {
    let (mut r, _) = pushed_while_tracking();
    r.steps(25);
    assert_eq!(r.ctrl.state().track.unwrap().push, TrackPush::Yielding);
    let node = NodeId::new(r.config.joints[2].node_id).unwrap();
    r.arm.inject(Fault::NodeDead(node)).unwrap();
    r.run_until(50, "stop", |r| r.stop_reason().is_some());
    assert!(
        matches!(
            r.stop_reason(),
            Some(
                StopReason::StaleProcessData { joint: 2, .. }
                    | StopReason::HeartbeatLost { joint: 2, .. }
            )
        ),
        "{:?}",
        r.stop_reason()
    );
}

#[test]
fn a_tool_faster_than_a_yield_allows_quick_stops() {
    let mut r = Rig::with(|c| c.push.tool_speed_max = 0.02, |_| {});
    r.holding();
    let q0 = r.ctrl.state().setpoint;
    let amplitude = Joints::from_row_slice(&[0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
    r.request(ArmCommand::Track(smooth_move(q0, amplitude, 4.0, r.period)));
    r.steps(250);
    r.arm.set_hand_target(HandTarget::Push {
        by: Vector3::new(0.0, 0.05, 0.0),
        over: Duration::from_millis(500),
    });
    r.run_until(200, "stop", |r| r.stop_reason().is_some());
    match r.stop_reason() {
        Some(StopReason::LimitViolation { what, value, .. }) => {
            assert!(what.contains("yielding"), "{what}");
            assert!(value > 0.02);
        }
        other => panic!("{other:?}"),
    }
}
