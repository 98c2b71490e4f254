//! Reactive replay on the simulated arm, on simulated time: the controller and the simulated
//! drives step together on one in-process bus (the driver sees only CAN frames), and the
//! scripted hand pushes the tool 50 mm off a replay of a learned task. The driver gives way
//! (`[push]` in the arm description), the replay plans again from where the tool rests, and
//! the arm reaches the goal, without a quick stop.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Duration;

use arm_model::{ArmConfig, ArmCoordinates, ArmModel, Joints};
use canopen::{Clock, InProcessBus, InProcessEndpoint, SimClock};
use driver::{
    Arm, ArmCommand, ArmError, ArmState, Controller, ControllerOptions, Phase, RequestId,
    StopReason,
};
use nalgebra::Vector3;
use planner::{
    Pacer, Plan, Planned, ReactiveError, ReactiveEvent, ReactiveOptions, StreamError, Task,
    TimingLimits, learn_task, replay_reactive, trajectory_from_path,
};
use sim::{HandTarget, SimConfig, Simulator};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn config() -> ArmConfig {
    ArmConfig::load(root().join("config/arm/manfred.toml")).unwrap()
}

/// The controller and the simulated arm on one bus, stepped together on simulated time.
struct Inner {
    ctrl: Controller,
    sim: Simulator,
    master: InProcessEndpoint,
    drives: InProcessEndpoint,
    clock: SimClock,
    /// Every state published, one per cycle.
    history: Vec<ArmState>,
    /// When (sim time) the hand pushes, by how much (m), perpendicular to the motion in
    /// x/z when `None`.
    push_at: Option<(Duration, Option<Vector3<f64>>)>,
    /// The push as given.
    pushed: Option<(Duration, Vector3<f64>)>,
    /// Speed overrides to send (sim time, rate), the earliest first, each once the arm tracks.
    overrides: Vec<(Duration, f64)>,
    /// Timing as in the emulated vcan guest, or lockstep (`None`).
    timing: Option<GuestTiming>,
}

/// The timing the vcan suite's QEMU guest gives the loop (tests/vcan), on simulated time.
/// There the SYNC period is off its 4 ms by a median 0.08 ms, p99 1-2 ms, at most 2.4 ms
/// (the bus test's figures), and `marcha sim` overran its loop about 3 times a second. Here:
/// each cycle starts off its 4 ms by up to `small` either way, and with `big_chance` by up
/// to `big`; each frame takes `latency` to reach the other end; the simulated arm handles its
/// frames when it gets to run (it ticks every `tick`, and with `stall_chance` a cycle has it
/// descheduled for up to `stall`); its physics runs at 500 Hz, as in the suite.
#[derive(Debug, Clone, Copy)]
struct GuestTiming {
    seed: u64,
    small: Duration,
    big: Duration,
    big_chance: f64,
    latency: Duration,
    tick: Duration,
    stall: Duration,
    stall_chance: f64,
}

impl GuestTiming {
    fn qemu() -> GuestTiming {
        GuestTiming {
            seed: 0x9e37_79b9_7f4a_7c15,
            small: Duration::from_micros(200),
            big: Duration::from_micros(2400),
            big_chance: 0.03,
            latency: Duration::from_micros(300),
            tick: Duration::from_micros(250),
            stall: Duration::from_micros(3000),
            stall_chance: 0.02,
        }
    }

    /// The guest on a loaded host (other builds on its two cores): the simulated arm is
    /// descheduled in one cycle of ten, for up to 12 ms, and a late cycle up to 6 ms off.
    fn loaded_qemu() -> GuestTiming {
        GuestTiming {
            big: Duration::from_micros(6000),
            big_chance: 0.05,
            stall: Duration::from_micros(12_000),
            stall_chance: 0.1,
            ..GuestTiming::qemu()
        }
    }

    /// A uniform draw in [0, 1) (xorshift64*).
    fn draw(&mut self) -> f64 {
        self.seed ^= self.seed >> 12;
        self.seed ^= self.seed << 25;
        self.seed ^= self.seed >> 27;
        (self.seed.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Lockstep(Mutex<Inner>);

impl Arm for Lockstep {
    fn state(&self) -> ArmState {
        *self.0.lock().unwrap().ctrl.state()
    }
    fn request(&self, command: ArmCommand) -> Result<RequestId, ArmError> {
        self.0.lock().unwrap().ctrl.request(command)
    }
}

impl Lockstep {
    fn with_timing(config: &ArmConfig, timing: Option<GuestTiming>) -> Lockstep {
        let model = ArmModel::from_config(config).unwrap();
        let ctrl = Controller::new(config, model.clone(), ControllerOptions::default()).unwrap();
        let mut sim_config = SimConfig::from_arm(config, &model).unwrap();
        if timing.is_some() {
            sim_config.physics_period = Duration::from_millis(2);
        }
        let sim = Simulator::new(sim_config, &model).unwrap();
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        if let Some(t) = timing {
            bus.set_latency(t.latency);
        }
        Lockstep(Mutex::new(Inner {
            ctrl,
            sim,
            master: bus.endpoint(),
            drives: bus.endpoint(),
            clock,
            history: Vec::new(),
            push_at: None,
            pushed: None,
            overrides: Vec::new(),
            timing,
        }))
    }

    fn cycle(&self) {
        let mut g = self.0.lock().unwrap();
        let i = &mut *g;
        let now = i.clock.now();
        i.ctrl.cycle(&mut i.master, now);
        let period = i.ctrl.period();
        match &mut i.timing {
            None => {
                i.sim.step(&mut i.drives, now).unwrap();
                i.clock.advance(period);
            }
            Some(t) => {
                // The next cycle starts off its 4 ms by up to `jitter` either way; meanwhile
                // the simulated arm runs every `tick`, but not while it is descheduled.
                let most = if t.draw() < t.big_chance {
                    t.big
                } else {
                    t.small
                };
                let off = (2.0 * t.draw() - 1.0) * most.as_secs_f64();
                let next = now + Duration::from_secs_f64((period.as_secs_f64() + off).max(0.0005));
                let stalled_until = if t.draw() < t.stall_chance {
                    now + t.stall.mul_f64(t.draw())
                } else {
                    now
                };
                let tick = t.tick;
                while i.clock.now() + tick <= next {
                    i.clock.advance(tick);
                    if i.clock.now() >= stalled_until {
                        i.sim.step(&mut i.drives, i.clock.now()).unwrap();
                    }
                }
                i.clock.advance(next - i.clock.now());
            }
        }
        let s = *i.ctrl.state();
        if let Some((at, by)) = i.push_at
            && now >= at
            && s.phase == Phase::Tracking
        {
            let by = by.unwrap_or_else(|| {
                // Perpendicular to the tool's motion in the x/z plane, upwards.
                let v =
                    s.tool.translation.vector - i.history.last().unwrap().tool.translation.vector;
                let mut n = Vector3::new(-v.z, 0.0, v.x).normalize();
                if n.z < 0.0 {
                    n = -n;
                }
                n * 0.05
            });
            i.sim.set_hand_target(HandTarget::Push {
                by,
                over: Duration::from_millis(500),
            });
            i.pushed = Some((now, by));
            i.push_at = None;
        }
        if let Some(&(at, rate)) = i.overrides.first()
            && now >= at
            && s.phase == Phase::Tracking
        {
            i.ctrl.request(ArmCommand::SetOverride(rate)).unwrap();
            i.overrides.remove(0);
        }
        i.history.push(s);
    }

    fn run_until(&self, max: usize, what: &str, done: impl Fn(&ArmState) -> bool) {
        for _ in 0..max {
            self.cycle();
            if done(&self.state()) {
                return;
            }
        }
        panic!("{what}: not after {max} cycles, {}", self.state().phase);
    }
}

struct LockPacer<'a>(&'a Lockstep);

impl Pacer for LockPacer<'_> {
    fn now(&self) -> Duration {
        self.0.0.lock().unwrap().clock.now()
    }
    fn pause(&mut self, dt: Duration) {
        let period = self.0.0.lock().unwrap().ctrl.period();
        let n = (dt.as_secs_f64() / period.as_secs_f64()).round().max(1.0) as usize;
        for _ in 0..n {
            self.0.cycle();
        }
    }
}

/// The default task (x/z, the arm's workspace, one box) with one demonstration, the plain
/// FM² path from the tool at `home` over the box, learned; the path ends within 0.5 mm.
fn learned_task(model: &ArmModel, home: &Joints) -> (Task, Plan, Vec<[f64; 2]>, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("config/tasks/default.toml")).unwrap();
    let text = text
        .replace("demonstrations = []", "demonstrations = [\"demo.csv\"]")
        .replace("tolerance = 0.002", "tolerance = 0.0005");
    let file = dir.path().join("task.toml");
    let plain = Task::parse(
        &text.replace("demonstrations = [\"demo.csv\"]", "demonstrations = []"),
        &file,
        dir.path(),
    )
    .unwrap();
    let env = planner::Environment::from_task(&plain).unwrap();
    let fm2 = planner::plan_task(&plain, &env).unwrap();
    let tool = model.dynamics().tool_pose(home).translation.vector;
    let path = fm2.path_from(&[tool.x, tool.z], &plain.path).unwrap();
    let mut csv = String::from("t,x,z\n");
    let mut demo = Vec::new();
    for (k, p) in path.points().enumerate().step_by(5) {
        csv.push_str(&format!(
            "{:.3},{:.6},{:.6}\n",
            k as f64 * 0.004,
            p[0],
            p[1]
        ));
        demo.push([p[0], p[1]]);
    }
    std::fs::write(dir.path().join("demo.csv"), csv).unwrap();
    std::fs::write(&file, &text).unwrap();
    let task = Task::parse(&text, &file, dir.path()).unwrap();
    let env = planner::Environment::from_task(&task).unwrap();
    let (_, plan) = learn_task(&task, &env, &mut |_| {}).unwrap();
    (task, plan, demo, dir)
}

/// Distance from `p` to the polyline `line`, m.
fn to_polyline(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    line.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let d = [b[0] - a[0], b[1] - a[1]];
            let l2 = d[0] * d[0] + d[1] * d[1];
            let t = if l2 > 0.0 {
                (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
        })
        .fold(f64::INFINITY, f64::min)
}

struct Outcome {
    result: Result<planner::ReactiveReport, ReactiveError>,
    history: Vec<ArmState>,
    pushed: Option<(Duration, Vector3<f64>)>,
    goal: Vec<f64>,
    demo: Vec<[f64; 2]>,
    aoi: f64,
    final_tool: Vector3<f64>,
}

/// A replay of the learned task from home, pushed at `push_after` (a fraction of the first
/// trajectory's duration) into it (perpendicular to the motion, 50 mm, when `by` is `None`).
fn pushed_replay(
    config: &ArmConfig,
    push_after: Option<(f64, Option<Vector3<f64>>)>,
    reactive: bool,
) -> Outcome {
    replay_on_sim(config, push_after, &[], reactive)
}

/// As [`pushed_replay`], with speed overrides at these times into the replay.
fn replay_on_sim(
    config: &ArmConfig,
    push_after: Option<(f64, Option<Vector3<f64>>)>,
    overrides: &[(Duration, f64)],
    reactive: bool,
) -> Outcome {
    replay_timed(config, push_after, overrides, reactive, None)
}

/// As [`replay_on_sim`], with the loop's timing `timing` (lockstep when `None`).
fn replay_timed(
    config: &ArmConfig,
    push_after: Option<(f64, Option<Vector3<f64>>)>,
    overrides: &[(Duration, f64)],
    reactive: bool,
    timing: Option<GuestTiming>,
) -> Outcome {
    let model = ArmModel::from_config(config).unwrap();
    let arm = Lockstep::with_timing(config, timing);
    arm.request(ArmCommand::BringUp).unwrap();
    arm.run_until(500, "bring-up", |s| s.phase == Phase::Disabled);
    // The shipped arm's incremental joints home first.
    arm.request(ArmCommand::Home).unwrap();
    arm.run_until(5000, "homing", |s| {
        s.phase == Phase::Disabled && s.referenced.iter().all(|&r| r)
    });
    arm.request(ArmCommand::Enable).unwrap();
    arm.run_until(500, "enable", |s| s.phase == Phase::Holding);
    let home = arm.state().setpoint;
    let (task, plan, demo, _dir) = learned_task(&model, &home);
    let limits = TimingLimits::from_config(config).unwrap();
    let period = arm.0.lock().unwrap().ctrl.period();
    let columns: Vec<String> = task.space.axes().iter().map(|a| a.name.clone()).collect();
    let plan_from = |q: &Joints| -> Result<Planned, planner::ReplanError> {
        let space = ArmCoordinates::new(&model, &columns, q)?;
        let path = plan.path_from(&space.to_space(q), &task.path)?;
        let trajectory = trajectory_from_path(&model, &task.space, &path, q, &limits, period, 1.0)?;
        Ok(Planned {
            path_length: path.length(),
            trajectory,
        })
    };
    let first = plan_from(&home).unwrap();
    let now = arm.state().time;
    // The push starts at this fraction of the first trajectory's duration.
    let duration = first.trajectory.duration();
    arm.0.lock().unwrap().push_at = push_after.map(|(f, by)| (now + duration.mul_f64(f), by));
    arm.0.lock().unwrap().overrides = overrides.iter().map(|&(t, r)| (now + t, r)).collect();
    let mut options = ReactiveOptions::new(period);
    options.reactive = reactive;
    let result = replay_reactive(
        &arm,
        first.trajectory,
        &mut |s| plan_from(&s.setpoint),
        &mut LockPacer(&arm),
        options,
        &mut |e| {
            if let ReactiveEvent::Replanned(r) = e {
                println!(
                    "re-plan {}: pushed {:.1} mm, new path {:.1} mm, {} setpoints",
                    r.count,
                    r.pushed_by * 1e3,
                    r.path_length * 1e3,
                    r.setpoints
                );
            }
        },
    );
    // Let the drives settle on the last setpoint.
    for _ in 0..125 {
        arm.cycle();
    }
    let inner = arm.0.into_inner().unwrap();
    Outcome {
        result,
        final_tool: inner.ctrl.state().tool.translation.vector,
        history: inner.history,
        pushed: inner.pushed,
        goal: plan.goal().to_vec(),
        demo,
        aoi: task.learning.as_ref().unwrap().aoi,
    }
}

/// The largest external-torque estimate published, as a fraction of its threshold.
fn estimate_peak(history: &[ArmState]) -> f64 {
    history
        .iter()
        .filter_map(|s| s.track.map(|t| t.push_estimate_peak))
        .fold(0.0, f64::max)
}

fn quick_stops(history: &[ArmState]) -> Vec<StopReason> {
    history
        .iter()
        .filter_map(|s| match s.phase {
            Phase::QuickStopped { reason } => Some(reason),
            _ => None,
        })
        .take(1)
        .collect()
}

#[test]
fn a_push_mid_replay_is_yielded_to_and_the_replay_replans_to_the_goal() {
    let config = config();
    let o = pushed_replay(&config, Some((0.3, None)), true);
    let report = o.result.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(quick_stops(&o.history), vec![], "no quick stop");
    let (at, by) = o.pushed.expect("the hand pushed");
    assert!(!report.replans.is_empty(), "no re-plan");
    let pushed_by = report.replans[0].pushed_by;
    let miss = (o.final_tool.x - o.goal[0]).hypot(o.final_tool.z - o.goal[1]);
    // After the push: the tool's x/z distance to the demonstration, from where it rests on.
    let replanned_at = report.replans[0].at;
    let after: Vec<f64> = o
        .history
        .iter()
        .filter(|s| s.time >= replanned_at)
        .map(|s| {
            let t = s.tool.translation.vector;
            to_polyline([t.x, t.z], &o.demo)
        })
        .collect();
    let rejoined = after.iter().position(|&d| d <= o.aoi);
    let worst_after_rejoin = rejoined.map_or(f64::INFINITY, |k| {
        after[k..].iter().copied().fold(0.0, f64::max)
    });
    println!(
        "push at {at:?} by {by:?}: tool moved {:.1} mm, {} re-plan(s), start {:.1} mm from the \
         demonstration, back within aoi after {:?} cycles, then at most {:.1} mm from it \
         (aoi {:.0} mm); goal missed by {:.2} mm; replay {:?}",
        pushed_by * 1e3,
        report.replans.len(),
        after.first().copied().unwrap_or(f64::NAN) * 1e3,
        rejoined,
        worst_after_rejoin * 1e3,
        o.aoi * 1e3,
        miss * 1e3,
        report.duration,
    );
    assert!(pushed_by > 0.03, "the arm gave way by only {pushed_by} m");
    assert!(
        report.replans.len() <= 3,
        "{} re-plans",
        report.replans.len()
    );
    assert!(miss < 1e-3, "the tool ends {miss} m from the goal");
    assert!(
        rejoined.is_some(),
        "the path never came back to the demonstration"
    );
    assert!(
        worst_after_rejoin <= o.aoi,
        "{worst_after_rejoin} m from the demonstration"
    );
}

#[test]
fn without_reactive_replay_the_push_ends_the_replay_holding() {
    let config = config();
    let o = pushed_replay(&config, Some((0.3, None)), false);
    match o.result {
        Err(ReactiveError::Stream(StreamError::Pushed { index, len, .. })) => {
            assert!(index < len)
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(quick_stops(&o.history), vec![]);
}

#[test]
fn with_the_yield_off_the_drives_resist_the_push_and_no_replan_happens() {
    let mut config = config();
    config.push.enabled = false;
    let o = pushed_replay(&config, Some((0.3, None)), true);
    let report = o.result.unwrap_or_else(|e| panic!("{e}"));
    assert!(report.replans.is_empty());
    let worst = o
        .history
        .iter()
        .filter(|s| s.phase == Phase::Tracking)
        .map(|s| {
            let t = s.tool.translation.vector;
            to_polyline([t.x, t.z], &o.demo)
        })
        .fold(0.0, f64::max);
    println!(
        "yield off: the tool stays within {:.1} mm of the demonstration",
        worst * 1e3
    );
    assert!(worst < 0.01, "{worst}");
}

#[test]
fn a_replay_at_half_override_takes_twice_as_long() {
    let config = config();
    let full = replay_on_sim(&config, None, &[], true);
    let half = replay_on_sim(&config, None, &[(Duration::ZERO, 0.5)], true);
    // On the in-process bus, in lockstep, the estimate stays far below a push.
    let peak = estimate_peak(&full.history);
    println!(
        "lockstep: the external torque estimate peaked at {:.0} % of its threshold",
        peak * 1e2
    );
    assert!(peak > 0.0 && peak < 0.5, "{peak}");
    let (full, half) = (full.result.unwrap(), half.result.unwrap());
    let ratio = half.duration.as_secs_f64() / full.duration.as_secs_f64();
    println!(
        "override: {:?} at 100 %, {:?} at 50 %: ratio {ratio:.3}",
        full.duration, half.duration
    );
    assert!((ratio - 2.0).abs() < 0.2, "ratio {ratio}");
    assert_eq!(half.last.track.map(|p| p.rate), Some(0.5));
}

#[test]
fn a_pause_stops_the_arm_on_its_path_and_the_resume_reaches_the_goal() {
    let config = config();
    let s = Duration::from_secs_f64;
    let o = replay_on_sim(&config, None, &[(s(1.0), 0.0), (s(3.0), 1.0)], true);
    let report = o.result.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(quick_stops(&o.history), vec![]);
    let start = o
        .history
        .iter()
        .find(|s| s.phase == Phase::Tracking)
        .unwrap()
        .time;
    // Paused from 1 s in (the ramp takes at most 0.25 s) until the resume at 3 s.
    let paused: Vec<&ArmState> = o
        .history
        .iter()
        .filter(|x| x.time >= start + s(1.5) && x.time < start + s(3.0))
        .collect();
    let speed = paused.iter().map(|x| x.velocity.amax()).fold(0.0, f64::max);
    let off_path = paused
        .iter()
        .map(|x| {
            let t = x.tool.translation.vector;
            to_polyline([t.x, t.z], &o.demo)
        })
        .fold(0.0, f64::max);
    let miss = (o.final_tool.x - o.goal[0]).hypot(o.final_tool.z - o.goal[1]);
    println!(
        "pause: joints at most {:.2} mrad/s while paused, {:.1} mm from the demonstration; \
         replay {:?}; goal missed by {:.2} mm",
        speed * 1e3,
        off_path * 1e3,
        report.duration,
        miss * 1e3
    );
    assert!(paused.iter().all(|x| x.phase == Phase::Tracking));
    assert!(speed < 0.01, "{speed} rad/s while paused");
    assert!(off_path < 0.01, "{off_path} m off the path while paused");
    assert!(miss < 1e-3, "{miss}");
    assert!(
        report.duration > s(2.0),
        "the pause took time: {:?}",
        report.duration
    );
}

#[test]
fn under_the_emulated_guests_timing_a_replay_is_not_taken_for_a_push() {
    let config = config();
    let o = replay_timed(&config, None, &[], true, Some(GuestTiming::qemu()));
    let report = o.result.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(quick_stops(&o.history), vec![], "no quick stop");
    let miss = (o.final_tool.x - o.goal[0]).hypot(o.final_tool.z - o.goal[1]);
    let peak = estimate_peak(&o.history);
    println!(
        "guest timing: {} re-plan(s), goal missed by {:.2} mm, replay {:?}; the external \
         torque estimate peaked at {:.0} % of its threshold",
        report.replans.len(),
        miss * 1e3,
        report.duration,
        peak * 1e2
    );
    assert!(
        report.replans.is_empty(),
        "{} re-plans",
        report.replans.len()
    );
    // The highest estimate that lasted `[push] time`: measured 3 %. (The first version of
    // the estimate, inverse dynamics with the setpoints' acceleration, re-planned 3 times
    // here without a push.)
    assert!(peak > 0.0 && peak < 0.5, "{peak}");
    assert!(miss < 1e-3, "the tool ends {miss} m from the goal");
}

#[test]
fn on_a_loaded_emulated_guest_a_replay_is_not_taken_for_a_push() {
    let config = config();
    let o = replay_timed(&config, None, &[], true, Some(GuestTiming::loaded_qemu()));
    let report = o.result.unwrap_or_else(|e| panic!("{e}"));
    let peak = estimate_peak(&o.history);
    println!(
        "loaded guest timing: {} re-plan(s), quick stops {:?}; the external torque estimate \
         peaked at {:.0} % of its threshold",
        report.replans.len(),
        quick_stops(&o.history),
        peak * 1e2
    );
    assert!(
        report.replans.is_empty(),
        "{} re-plans",
        report.replans.len()
    );
    // Measured: 34 % (199 % with the observer integrating over every interval however
    // mistimed, and 20 ms for `[push] time`).
    assert!(peak < 0.7, "{peak}");
}

#[test]
fn under_the_emulated_guests_timing_a_push_is_still_given_way_to() {
    let config = config();
    let o = replay_timed(
        &config,
        Some((0.3, None)),
        &[],
        true,
        Some(GuestTiming::qemu()),
    );
    let report = o.result.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(quick_stops(&o.history), vec![], "no quick stop");
    let miss = (o.final_tool.x - o.goal[0]).hypot(o.final_tool.z - o.goal[1]);
    println!(
        "guest timing, pushed: {} re-plan(s), pushed by {:.1} mm, goal missed by {:.2} mm",
        report.replans.len(),
        report.replans.first().map_or(0.0, |r| r.pushed_by) * 1e3,
        miss * 1e3,
    );
    assert!(!report.replans.is_empty(), "no re-plan");
    assert!(report.replans[0].pushed_by > 0.03);
    assert!(miss < 1e-3, "the tool ends {miss} m from the goal");
}
