//! Teach mode against the simulated arm on simulated time: the payload the driver's g(q)
//! counts against the one the simulated tool really carries (a floating arm stays put with
//! the right one, drifts with a wrong one, `SetPayload` fixes it), and the tool-speed limit
//! of hand guiding (a yank is resisted and quick-stopped, a demonstration's pace is not).

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod support;

use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, Joints, Payload, PayloadConfig};
use canopen::{Clock, InProcessBus, SimClock};
use driver::{ArmCommand, Controller, ControllerOptions, Phase, StopReason};
use nalgebra::Vector3;
use sim::{HandTarget, SimConfig, Simulator};
use support::config;

type Rig = support::Rig<Simulator>;

/// The controller for the arm description with `described` as its `[payload]`, and the
/// simulated arm carrying `carried`, with `options`.
fn rig(described: Option<Payload>, carried: Option<Payload>, options: ControllerOptions) -> Rig {
    let mut config: ArmConfig = config();
    config.payload = described.map(|p| PayloadConfig {
        mass: p.mass,
        com: [p.com.x, p.com.y, p.com.z],
    });
    let model = ArmModel::from_config(&config).unwrap();
    let ctrl = Controller::new(&config, model.clone(), options).unwrap();
    let period = ctrl.period();
    let mut sim_config = SimConfig::from_arm(&config, &model).unwrap();
    sim_config.payload = carried;
    let arm = Simulator::new(sim_config, &model).unwrap();
    let clock = SimClock::new();
    let bus = InProcessBus::new(clock.clone());
    let master = bus.endpoint();
    let drives_end = bus.endpoint();
    Rig {
        clock,
        bus,
        master,
        drives_end,
        ctrl,
        arm,
        period,
        config,
    }
}

/// A tool: 1.5 kg, 6 cm out along the tool's z.
fn tool() -> Payload {
    Payload::point(1.5, Vector3::new(0.0, 0.0, 0.06))
}

fn teach(r: &mut Rig) {
    r.holding();
    r.request(ArmCommand::Teach(driver::teach_params(&r.config)));
}

/// Floats for `cycles`, the enabling key held; returns the tool's largest distance from
/// where it started, its displacement at the end (m, the simulator's ground truth), and the
/// largest tool speed the controller measured (m/s, from its published state).
fn float(r: &mut Rig, cycles: usize) -> (f64, Vector3<f64>, f64) {
    let start = r.arm.tool_position();
    let mut worst: f64 = 0.0;
    let mut fastest: f64 = 0.0;
    let mut last = (r.ctrl.state().time, r.ctrl.state().tool.translation.vector);
    for i in 0..cycles {
        if i % 10 == 0 {
            r.request(ArmCommand::RefreshEnabling);
        }
        r.step();
        worst = worst.max((r.arm.tool_position() - start).norm());
        let s = r.ctrl.state();
        let dt = s.time.saturating_sub(last.0).as_secs_f64();
        if dt > 0.0 {
            fastest = fastest.max((s.tool.translation.vector - last.1).norm() / dt);
        }
        last = (s.time, s.tool.translation.vector);
    }
    (worst, r.arm.tool_position() - start, fastest)
}

/// 2 s of simulated time at 250 Hz.
const TWO_SECONDS: usize = 500;

#[test]
fn the_right_payload_floats_still_a_wrong_one_drifts_and_set_payload_fixes_it() {
    // The description and the tool agree: g(q) is the simulated arm's own gravity torque.
    let mut r = rig(Some(tool()), Some(tool()), ControllerOptions::default());
    assert_eq!(r.ctrl.state().payload, tool(), "the description's payload");
    let q = Joints::from_row_slice(&r.config.home);
    let model_g = r.ctrl.model().dynamics().gravity_torques(&q);
    let true_g = r.arm.plant().dynamics().gravity_torques(&q);
    assert!((model_g - true_g).amax() < 1e-9, "{model_g} vs {true_g}");
    teach(&mut r);
    let (worst, _, _) = float(&mut r, TWO_SECONDS);
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
    println!(
        "right payload (1.5 kg): the tool moved {:.3} mm in 2 s",
        worst * 1e3
    );
    assert!(worst < 0.3e-3, "the floating arm drifted {worst} m");

    // The tool carries 0.5 kg more than the description says: the arm sinks.
    let heavier = Payload::point(2.0, tool().com);
    let mut r = rig(Some(tool()), Some(heavier), ControllerOptions::default());
    teach(&mut r);
    let (worst, moved, fastest) = float(&mut r, TWO_SECONDS / 2);
    println!(
        "wrong payload (1.5 kg described, 2.0 kg carried): the tool moved {:.1} mm in 1 s \
         (at most {:.0} mm/s), {moved:?}",
        worst * 1e3,
        fastest * 1e3
    );
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
    assert!(worst > 5e-3, "a wrong payload drifted only {worst} m");
    assert!(moved.z < -0.7 * moved.norm(), "it sinks: {moved:?}");

    // The operator lets go of the enabling key, sets the payload, floats again: still.
    r.request(ArmCommand::ReleaseEnabling);
    r.steps(50);
    assert_eq!(r.phase(), Phase::Teaching { floating: false });
    let id = r.ctrl.request(ArmCommand::SetPayload(heavier)).unwrap();
    r.steps(2);
    assert_eq!(r.ctrl.state().payload, heavier);
    assert_eq!(r.ctrl.state().request, Some(id));
    let model_g = r.ctrl.model().dynamics().gravity_torques(&q);
    assert!((model_g - r.arm.plant().dynamics().gravity_torques(&q)).amax() < 1e-9);
    r.steps(100);
    let (worst, _, _) = float(&mut r, TWO_SECONDS);
    println!(
        "after SetPayload: the tool moved {:.3} mm in 2 s",
        worst * 1e3
    );
    assert!(worst < 0.3e-3, "still drifting after SetPayload: {worst} m");
}

#[test]
fn an_arm_that_falls_for_want_of_its_payload_is_quick_stopped_on_its_tool_speed() {
    // 3 kg the description does not know: the floating arm falls, and the tool-speed guard
    // stops it before it has fallen far.
    let mut r = rig(
        None,
        Some(Payload::point(3.0, tool().com)),
        ControllerOptions::default(),
    );
    teach(&mut r);
    let (worst, _, _) = float(&mut r, TWO_SECONDS);
    let reason = r.stop_reason();
    println!(
        "a 3 kg payload unknown to the driver: the tool fell {:.1} mm, {reason:?}",
        worst * 1e3
    );
    assert!(
        matches!(reason, Some(StopReason::ToolSpeed { limit: 0.25, .. })),
        "{reason:?}"
    );
    assert!(worst < 0.15, "fell {worst} m before the stop");
}

#[test]
fn a_payload_is_refused_while_the_arm_floats_and_the_torque_stays() {
    let mut r = rig(None, None, ControllerOptions::default());
    teach(&mut r);
    float(&mut r, 25);
    let before = r.ctrl.state().setpoint;
    let id = r.ctrl.request(ArmCommand::SetPayload(tool())).unwrap();
    float(&mut r, 2);
    let s = r.ctrl.state();
    assert_eq!(s.payload, Payload::default());
    let refusal = s.last_refusal.unwrap();
    assert_eq!(refusal.request, id);
    assert_eq!(
        refusal.to_string(),
        format!(
            "set payload refused: {}",
            driver::admission::PAYLOAD_WHILE_FLOATING
        )
    );
    assert!(
        (s.setpoint - before).amax() < 0.5,
        "the teach torque jumped"
    );
}

/// The hand grips the tool and moves at `speed` m/s along +x for `cycles`, the enabling key
/// held; returns the largest tool speed the simulator saw (m/s).
fn pull(r: &mut Rig, speed: f64, cycles: usize) -> f64 {
    r.arm
        .set_hand_target(HandTarget::Jog(Vector3::new(speed, 0.0, 0.0)));
    let mut fastest: f64 = 0.0;
    let mut last = r.arm.tool_position();
    for i in 0..cycles {
        if i % 10 == 0 {
            r.request(ArmCommand::RefreshEnabling);
        }
        r.step();
        let p = r.arm.tool_position();
        fastest = fastest.max((p - last).norm() / r.period.as_secs_f64());
        last = p;
        if matches!(r.phase(), Phase::QuickStopped { .. }) {
            break;
        }
    }
    fastest
}

#[test]
fn a_demonstration_at_100_mm_s_is_not_resisted() {
    let mut r = rig(None, None, ControllerOptions::default());
    teach(&mut r);
    float(&mut r, 25);
    let start = r.arm.tool_position();
    let fastest = pull(&mut r, 0.1, TWO_SECONDS);
    let moved = r.arm.tool_position() - start;
    println!(
        "a 100 mm/s pull: the tool moved {:.1} mm in 2 s, at most {:.0} mm/s",
        moved.x * 1e3,
        fastest * 1e3
    );
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
    assert!(moved.x > 0.15, "the hand moved the tool only {moved:?}");
    assert!(fastest < 0.2, "{fastest} m/s");
}

#[test]
fn a_yank_beyond_the_tool_speed_limit_is_resisted_then_quick_stopped() {
    // With the guard's reaction off (no damping, a stop no pull reaches), the same yank
    // reaches this speed ...
    let unguarded = ControllerOptions {
        tool_speed_damping: 0.0,
        tool_speed_stop_ratio: 100.0,
        tool_speed_stop_after: Duration::from_secs(3600),
        ..ControllerOptions::default()
    };
    let mut r = rig(None, None, unguarded);
    teach(&mut r);
    float(&mut r, 25);
    let free = pull(&mut r, 0.6, 100);
    assert_eq!(r.phase(), Phase::Teaching { floating: true });

    // ... the arm's resistance alone (no stop) holds it lower ...
    let resisting = ControllerOptions {
        tool_speed_stop_ratio: 100.0,
        tool_speed_stop_after: Duration::from_secs(3600),
        ..ControllerOptions::default()
    };
    let mut r = rig(None, None, resisting);
    teach(&mut r);
    float(&mut r, 25);
    let resisted = pull(&mut r, 0.6, 100);
    println!(
        "a 600 mm/s yank for 0.4 s: {:.0} mm/s free, {:.0} mm/s resisted",
        free * 1e3,
        resisted * 1e3
    );
    assert!(free > 0.45, "the unguarded yank reached only {free} m/s");
    assert!(
        resisted < free - 0.05,
        "resisted {resisted} m/s vs free {free} m/s"
    );

    // ... and with the defaults it ends in a quick stop naming the tool's speed and the limit.
    let mut r = rig(None, None, ControllerOptions::default());
    teach(&mut r);
    float(&mut r, 25);
    let t0 = r.clock.now();
    pull(&mut r, 0.6, 250);
    let after = r.clock.now() - t0;
    let Some(reason @ StopReason::ToolSpeed { speed, limit, .. }) = r.stop_reason() else {
        panic!("not stopped for the tool speed: {}", r.phase());
    };
    println!("the yank stopped after {after:?}: {reason}");
    assert_eq!(limit, 0.25);
    assert!(speed > 0.25, "{speed}");
    assert!(after < Duration::from_millis(700), "{after:?}");
    assert!(reason.to_string().starts_with("tool speed "));
    r.arm.set_hand_target(HandTarget::Free);
    r.assert_quick_stop_within_two_cycles();
}

#[test]
fn a_higher_limit_by_explicit_choice_lets_the_same_yank_through() {
    let mut r = {
        let mut r = rig(None, None, ControllerOptions::default());
        r.config.safety.tool_speed_max = 1.0;
        let model = ArmModel::from_config(&r.config).unwrap();
        r.ctrl = Controller::new(&r.config, model, ControllerOptions::default()).unwrap();
        r
    };
    assert_eq!(r.ctrl.tool_speed_limit(), 1.0);
    teach(&mut r);
    float(&mut r, 25);
    let fastest = pull(&mut r, 0.6, 100);
    assert_eq!(r.phase(), Phase::Teaching { floating: true });
    assert!(fastest > 0.45, "{fastest}");
}

/// The shipped demonstrations with tool positions (`t,x,y,z`), as (name, times, points).
fn shipped_demonstrations() -> Vec<(String, Vec<f64>, Vec<Vector3<f64>>)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/tasks/demos");
    let mut out = Vec::new();
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| header.iter().position(|h| h.trim() == name);
        let (Some(t), Some(x), Some(y), Some(z)) = (col("t"), col("x"), col("y"), col("z")) else {
            continue; // a joint-space demonstration
        };
        let (mut times, mut points) = (Vec::new(), Vec::new());
        for line in lines.filter(|l| !l.trim().is_empty()) {
            let v: Vec<f64> = line.split(',').map(|s| s.trim().parse().unwrap()).collect();
            times.push(v[t]);
            points.push(Vector3::new(v[x], v[y], v[z]));
        }
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        out.push((name, times, points));
    }
    out
}

#[test]
fn the_shipped_demonstrations_pulled_by_the_hand_stay_within_the_tool_speed_limit() {
    let demos = shipped_demonstrations();
    assert!(demos.len() >= 8, "{} demonstrations", demos.len());
    for (name, times, points) in demos {
        let mut r = rig(None, None, ControllerOptions::default());
        teach(&mut r);
        float(&mut r, 25);
        // The demonstration's shape and pace, started where the tool is (the files are in
        // their tasks' coordinates).
        let offset = r.arm.tool_position() - points[0];
        let t0 = times[0];
        let demo = sim::Demonstration::new(
            times.iter().map(|t| t - t0).collect(),
            points.iter().map(|p| p + offset).collect(),
        )
        .unwrap();
        let cycles = (demo.duration() / r.period.as_secs_f64()) as usize + 50;
        r.arm.set_hand_target(HandTarget::Script(demo));
        let (_, _, fastest) = float(&mut r, cycles);
        println!("{name}: the tool at most {:.0} mm/s", fastest * 1e3);
        assert_eq!(
            r.phase(),
            Phase::Teaching { floating: true },
            "{name} tripped the teach-mode limit"
        );
        assert!(fastest < 0.25, "{name}: {fastest} m/s");
    }
}
