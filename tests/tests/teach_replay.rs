//! The whole loop end to end through real frames: the simulated arm as its own process
//! (`marcha sim --iface vcan0 --hand DEMO.csv`), the driver as master on SocketCAN. Bring-up;
//! teach mode with the scripted hand pulling the tool along a demonstration; the recorder
//! writes the CSV; FM Learning from config/tasks/default.toml with that recording; replay in
//! CSP from another start. The reproduced path must reach the goal within 5 mm and stay within
//! the task's aoi of the demonstration. Prints the end error, the distance to the
//! demonstration, the tracking error and where it was measured.
//!
//! Needs a kernel vcan interface: run through tests/vcan/run-tests.sh (tests/run.sh does).

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::io::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use arm_model::{ArmCoordinates, Joints};
use driver::{Arm, Phase};
use e2e::master::{Master, StateLog, joint_move};
use e2e::process::SimProcess;
use e2e::stats::Summary;
use e2e::{vcan, workspace_root};
use planner::path::distance_to_polyline;
use planner::recorder::{Recorder, Recording};
use planner::{Environment, Plan, TimingLimits, trajectory_from_path};

fn ok<T>(r: Result<T, e2e::E2eError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

/// How long the scripted hand takes over the demonstration, s.
const DEMO_SECONDS: f64 = 4.0;
/// Replay speed (fraction of the joints' velocity and acceleration limits).
const SPEED: f64 = 0.5;

#[test]
fn teach_learn_and_replay_through_real_frames() {
    let _bus = vcan::serial();
    let dir = tempfile::tempdir().unwrap();
    let task_file = workspace_root().join("config/tasks/default.toml");
    let mut task = planner::Task::load(&task_file).unwrap();
    let columns: Vec<String> = task.space.axes().iter().map(|a| a.name.clone()).collect();
    assert_eq!(columns, ["x", "z"], "default.toml plans in the XZ plane");
    let (goal, _) = task.goal().expect("default.toml names its goal");
    let aoi = task.learning.as_ref().expect("a [learning] table").aoi;

    // The scripted demonstration: from the tool where the homed arm holds it, over the
    // table's box, to the goal, in the XZ plane at that y (a quadratic Bezier, DEMO_SECONDS
    // long, 50 points/s). Homing (method 34) leaves each joint at its index mark plus the
    // stop from the zero-search speed, v² / 2a: the hand takes hold there, not at `home`,
    // or it would yank the tool and the teach mode's tool-speed guard would stop the arm.
    let config = arm_model::ArmConfig::load(e2e::arm_config_path()).unwrap();
    let model = arm_model::ArmModel::from_config(&config).unwrap();
    let homed = Joints::from_iterator(config.joints.iter().zip(&config.home).map(|(j, &h)| {
        j.homing.as_ref().map_or(h, |m| {
            m.offset + m.zero_speed * m.zero_speed / (2.0 * m.acceleration)
        })
    }));
    let p0 = model.tool_position(&homed);
    let p2 = nalgebra::Vector3::new(goal[0], p0.y, goal[1]);
    let p1 = nalgebra::Vector3::new(0.5 * (p0.x + p2.x), p0.y, p0.z.max(p2.z) + 0.05);
    let hand_csv = dir.path().join("hand.csv");
    let mut f = std::fs::File::create(&hand_csv).unwrap();
    writeln!(f, "t,x,y,z").unwrap();
    let n = (DEMO_SECONDS * 50.0) as usize;
    for k in 0..=n {
        let s = k as f64 / n as f64;
        // Smooth in time too (rest to rest), as a person's pull would be.
        let u = s * s * (3.0 - 2.0 * s);
        let p = p0 * (1.0 - u) * (1.0 - u) + p1 * 2.0 * u * (1.0 - u) + p2 * u * u;
        writeln!(f, "{},{},{},{}", s * DEMO_SECONDS, p.x, p.y, p.z).unwrap();
    }
    drop(f);

    let hand = hand_csv.to_string_lossy().into_owned();
    let mut sim = ok(SimProcess::start(
        &["--hand".into(), hand, "--hand-start".into(), "teach".into()],
        Duration::from_secs(30),
    ));
    let master_config = config.clone();
    let master = ok(Master::start_with(
        master_config,
        e2e::master::Watchdogs::TOLERANT,
    ));
    let arm = master.arm.clone();
    ok(master.bring_up_and_hold(Duration::from_secs(20)));

    // Teach: the recorder runs while the hand pulls; the enabling key is held throughout.
    let recorder = Recorder::create(dir.path(), "demo", config.recorder.sample_period).unwrap();
    // The operator's enabling key, held from the start of teaching to its end.
    let key_held = Arc::new(AtomicBool::new(true));
    let key = {
        let (arm, held) = (arm.clone(), Arc::clone(&key_held));
        std::thread::spawn(move || {
            while held.load(Ordering::Acquire) {
                let _ = arm.refresh_enabling();
                std::thread::sleep(Duration::from_millis(40));
            }
        })
    };
    arm.teach(driver::teach_params(&config)).unwrap();
    ok(master.wait("teach mode", Duration::from_secs(10), |s| {
        matches!(
            s.phase,
            Phase::Teaching { floating: true } | Phase::QuickStopped { .. }
        )
    }));
    let recording = Recording::start(arm.clone(), master.clock.clone(), recorder).unwrap();
    if let Err(e) = sim
        .process
        .wait_for_line("the hand took hold", Duration::from_secs(10))
    {
        let s = arm.state();
        panic!(
            "{e}\nthe arm meanwhile: {}, drives {:?}, overruns {}",
            s.phase, s.drives, s.overruns
        );
    }
    let until = Instant::now() + Duration::from_secs_f64(DEMO_SECONDS + 1.0);
    while Instant::now() < until {
        let phase = arm.state().phase;
        assert!(
            matches!(phase, Phase::Teaching { .. }),
            "teaching was interrupted: {phase}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    key_held.store(false, Ordering::Release);
    key.join().unwrap();
    let demo_csv = recording.finish().unwrap();
    arm.hold().unwrap();
    ok(
        master.wait("hold after teaching", Duration::from_secs(10), |s| {
            s.phase == Phase::Holding || matches!(s.phase, Phase::QuickStopped { .. })
        }),
    );
    ok(sim
        .process
        .wait_for_line("the hand let go", Duration::from_secs(10)));

    // The recording as the planner reads it, against the scripted path.
    let demo = planner::Demonstration::read(&demo_csv, &task.space).unwrap();
    let scripted: Vec<[f64; 2]> = std::fs::read_to_string(&hand_csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[1], v[3]]
        })
        .collect();
    let lag: Vec<f64> = demo
        .points()
        .map(|p| distance_to_polyline(p, scripted.iter().map(|q| &q[..])))
        .collect();
    let lag = Summary::of(&lag).unwrap().scaled(1e3);
    let demo_end = demo.last().to_vec();
    println!(
        "teach on {}: {} samples recorded ({}), tool to the scripted path mm: {lag}; \
         demonstration ends {:.1} mm from the goal",
        vcan::place(),
        demo.len(),
        demo_csv.display(),
        planner::path::distance(&demo_end, &goal) * 1e3
    );
    assert!(
        demo.len() as f64 >= DEMO_SECONDS * 40.0,
        "{} samples",
        demo.len()
    );
    assert!(
        demo.length() > 0.2,
        "the hand moved the tool along the demonstration ({:.3} m)",
        demo.length()
    );

    // Learn from the recording (default.toml with it as its one demonstration).
    let t = Instant::now();
    task.demonstrations = vec![demo.clone()];
    let env = Environment::from_task(&task).unwrap();
    let learned = planner::learn_only(&task, &env, &mut |_| {}).unwrap();
    let goal = planner::task_goal(&task, &env).unwrap();
    let plan = Plan::new(&task.space, learned.w, &goal).unwrap();
    println!("learned in {:.2} s", t.elapsed().as_secs_f64());

    // Another start: 2.5 cm off the demonstration's start (x + 2 cm, z - 1.5 cm).
    let held = master.arm.state();
    let ik = ArmCoordinates::new(&model, &columns, &homed).unwrap();
    let first = demo.first().to_vec();
    let other = [first[0] + 0.02, first[1] - 0.015];
    let q_other = ik.from_space(&other, &homed).unwrap();
    let to_start = ok(joint_move(
        &held.setpoint,
        &q_other,
        Duration::from_secs(3),
        master.period(),
    ));
    ok(master.track(to_start, Duration::from_secs(30)));
    std::thread::sleep(Duration::from_millis(300));

    // Replay from there: plan, IK, time scaling, CSP.
    let q0 = master.arm.state().setpoint;
    let space = ArmCoordinates::new(&model, &columns, &q0).unwrap();
    let start = space.to_space(&q0);
    let path = plan.path_from(&start, &task.path).unwrap();
    let limits = TimingLimits::from_config(&config).unwrap();
    let trajectory = trajectory_from_path(
        &model,
        &task.space,
        &path,
        &q0,
        &limits,
        master.period(),
        SPEED,
    )
    .unwrap();
    let duration = trajectory.duration();
    let log = StateLog::start(master.arm.clone());
    ok(master.track(trajectory, duration + Duration::from_secs(30)));
    std::thread::sleep(Duration::from_millis(500));
    let states = log.finish();
    let end = master.arm.state();
    assert_eq!(end.phase, Phase::Holding, "holding at the goal");
    // The push yield is on: how close the replay's own dynamics, over these frames and this
    // machine's timing, came to being taken for a push (1 = a push).
    let push_peak = end.track.map_or(0.0, |t| t.push_estimate_peak);
    drop(master);
    ok(sim.stop(Duration::from_secs(20)));

    let tracked: Vec<_> = states
        .iter()
        .filter(|s| s.phase == Phase::Tracking)
        .collect();
    assert!(
        tracked.len() as f64 >= 0.5 * duration.as_secs_f64() / 0.004,
        "{} tracking states logged for {:.2} s",
        tracked.len(),
        duration.as_secs_f64()
    );
    let end_x = space.to_space(&end.position);
    let end_error = planner::path::distance(&end_x, &goal);
    let to_demo: Vec<f64> = states
        .iter()
        .filter(|s| s.phase == Phase::Tracking)
        .map(|s| distance_to_polyline(&space.to_space(&s.position), demo.points()))
        .collect();
    let to_demo = Summary::of(&to_demo).unwrap();
    // Tracking error: the tool against the tool at the setpoint sent last (this includes the
    // one-to-two-cycle delay of the synchronous PDOs).
    let tracking: Vec<f64> = tracked
        .iter()
        .map(|s| (model.tool_position(&s.setpoint) - s.tool.translation.vector).norm())
        .collect();
    let tracking = Summary::of(&tracking).unwrap().scaled(1e3);
    println!(
        "replay on {}: {:.2} s from {:.1} mm off the demonstration's start; end error {:.2} mm \
         (limit 5 mm); distance to the demonstration max {:.1} mm (aoi {:.0} mm), median {:.1} mm; \
         tracking error mm: {tracking}; the external-torque estimate peaked at {:.0} % of the \
         push threshold",
        vcan::place(),
        duration.as_secs_f64(),
        planner::path::distance(&start, &first) * 1e3,
        end_error * 1e3,
        to_demo.max * 1e3,
        aoi * 1e3,
        to_demo.median * 1e3,
        push_peak * 1e2,
    );
    // Measured 36 % in the emulated guest on a quiet host (a push is 100 % for `[push]
    // time`; the estimate of the first version reached it here with nobody pushing).
    assert!(
        push_peak > 0.0 && push_peak < 0.9,
        "the external-torque estimate peaked at {:.0} % of the push threshold",
        push_peak * 1e2
    );
    assert!(end_error < 0.005, "end error {:.2} mm", end_error * 1e3);
    assert!(
        to_demo.max < aoi,
        "left the demonstration's area of influence: {:.1} mm > {:.0} mm",
        to_demo.max * 1e3,
        aoi * 1e3
    );
}
