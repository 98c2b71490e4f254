//! `marcha replay`: learn from a task, then bring the arm up and stream the reproduced path
//! into it from its current pose.

use std::io::{BufRead, IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use arm_model::{ArmCoordinates, ArmModel, Joints};
use canopen::Clock;
use driver::{Arm, ArmState, JointSet, Phase, home_if_needed, wait_until};
use planner::{Pacer, Planned, ReactiveEvent, ReactiveOptions, TimingLimits, stream};

use super::plan::{Progress, ms, print_path, print_task, timed};
use arm_stack::ArmStack;

/// Learn from the task, then stream the reproduced path into the arm in cyclic synchronous
/// position mode, from the arm's current pose, timed under its velocity, acceleration and
/// jerk limits.
///
/// Runs FM Learning on the task's demonstrations (plain FM² at `fm2.sat` when it has none),
/// brings the arm up and enables it, takes the tool's current position in the task's space as
/// the start, descends D to the goal, turns the path into joint positions (inverse kinematics
/// from the current configuration), times it and streams it, one setpoint per control cycle.
/// Prints the plan, the trajectory and how the replay went: its duration, the largest
/// following error, and where the tool ended against the goal. Ctrl-C quick-stops the arm.
///
/// The tool's Cartesian speed is held to 250 mm/s (the reduced speed of ISO 10218-1) unless
/// the arm description's `[safety] tool_speed_max` or `--tool-speed` allows more. When the
/// arm's pose lies outside the task's space, the arm first moves there in joint space at the
/// reduced speed (the task's `replay.approach`: the nearest free point, or the start of the
/// nearest demonstration). The tool holds the orientation it starts with, or with the task's
/// `replay.orientation = "demonstrated"` turns as the demonstrations did (their `ow,ox,oy,oz`
/// columns) by progress along the path, ending at their mean final orientation. Before
/// anything moves, the command says what it is about to do (start, approach, goal,
/// duration, the tool's orientation, peak tool speed) and asks y/N on stdin; `--yes` answers
/// for scripts. Refused, the arm keeps holding where it is and the command exits non-zero.
///
/// Joints with incremental encoders (the arm description's `encoder`, always the case on the
/// embedded simulated arm, which powers up with each run) are not referenced after bring-up,
/// and the path can only be planned from a referenced pose: the command homes them first,
/// before it plans and asks (each moves to its reference mark as its `[joints.homing]` says,
/// 0.05 rad on the shipped description), and says so in what it prints before asking.
///
/// The replay is reactive unless `--no-reactive`: when someone pushes the tool off the path
/// (the arm description's `[push]` table says what counts as a push), the arm gives way,
/// comes to rest, and the replay plans again from there (a new descent of D) and goes on to
/// the goal; each re-plan is printed. Faults still quick-stop.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task file (TOML).
    #[arg(value_name = "TASK.toml")]
    pub task: PathBuf,
    /// SocketCAN interface of the arm's bus. Without it, the embedded simulated arm.
    #[arg(long, value_name = "IFACE")]
    pub iface: Option<String>,
    /// Arm description (bus and drive settings; it names its URDF). Without it, the
    /// description built into the binary (config/arm/manfred.toml as shipped).
    #[arg(long, value_name = "FILE")]
    pub arm: Option<PathBuf>,
    /// Speed override in (0, 1]: velocity limits times F, acceleration times F², jerk F³.
    #[arg(long, value_name = "F", default_value_t = 0.5)]
    pub speed: f64,
    /// The tool's largest Cartesian speed in m/s, instead of the arm description's
    /// `[safety] tool_speed_max` (0.25, the reduced speed, unless it says otherwise). An
    /// approach into the task's space keeps to 0.25 whatever this says.
    #[arg(long, value_name = "M/S")]
    pub tool_speed: Option<f64>,
    /// Move without asking: the confirmation is answered yes (for scripts and tests).
    #[arg(long)]
    pub yes: bool,
    /// Read the demonstrations and images the task names even where they lie outside the
    /// task file's folder tree (by `..`, an absolute path or a symbolic link).
    #[arg(long)]
    pub allow_outside_task: bool,
    /// A push that moves the tool off the path ends the replay, the arm holding where it
    /// was left, instead of a re-plan from there (the default: reactive replay).
    #[arg(long)]
    pub no_reactive: bool,
}

/// How long bring-up may take before the command gives up.
const BRING_UP_TIMEOUT: Duration = Duration::from_secs(10);
/// How long enabling the drives may take before the command gives up.
const ENABLE_TIMEOUT: Duration = Duration::from_secs(5);
/// Beyond the longest `homing.timeout` of the description, how long homing may take (the
/// drives' enabling, the disabling after it) before the command gives up.
const HOMING_MARGIN: Duration = Duration::from_secs(5);
/// How often the command looks at the arm's state.
const POLL: Duration = Duration::from_millis(2);
/// After the last setpoint, how long the drives get to settle before the tool is measured.
const SETTLE: Duration = Duration::from_millis(500);

/// Learns (or plans) from the task, brings the arm up and enables it, replays from the
/// tool's current position and prints how it went; Ctrl-C quick-stops the arm.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.speed > 0.0 && args.speed <= 1.0) {
        anyhow::bail!("--speed {}: give a factor in (0, 1]", args.speed);
    }
    let task = planner::Task::load_with(
        &args.task,
        super::plan::containment(args.allow_outside_task),
    )?;
    if let Some(v) = args.tool_speed
        && !(v.is_finite() && v > 0.0)
    {
        anyhow::bail!("--tool-speed {v}: give a positive speed in m/s");
    }
    let config = super::builtin::arm(args.arm.as_deref())?;
    let model = ArmModel::from_config(&config).with_context(|| {
        format!(
            "cannot build the arm model of {}",
            config.source().display()
        )
    })?;
    let columns = task.space.columns();

    let progress = Progress::new();
    progress.stage("first wave (obstacles and walls)");
    let (env, t_first) = timed(|| planner::Environment::from_task(&task))?;
    let learn = task.learning.is_some() && !task.demonstrations.is_empty();
    let (learned, t_learn) = if learn {
        progress.stage("learning");
        let (learned, t) = timed(|| planner::learn_only(&task, &env, &mut |_| {}))?;
        (Some(learned), Some(t))
    } else {
        (None, None)
    };
    progress.stage("second wave (from the goal)");
    let goal = planner::task_goal(&task, &env)?;
    // The tool's orientation the replay follows (`replay.orientation`), checked before the
    // arm is brought up.
    let orientation = planner::OrientationModel::for_task(&task)?;
    let (plan, t_second) = timed(|| match &learned {
        Some(l) => planner::Plan::learned(&task.space, l, &goal),
        None => planner::Plan::new(&task.space, env.saturated(task.fm2.sat), &goal),
    })?;
    let plan = plan.with_orientation(orientation);

    progress.stage("bringing the arm up");
    let stack = ArmStack::start(args.iface.as_deref(), &config, &model)?;
    let arm = &stack.arm;
    let clock = &*stack.clock;
    arm.bring_up()?;
    let up = wait_for(arm, clock, BRING_UP_TIMEOUT, "bring-up", |s| {
        s.phase == Phase::Disabled
    })?;
    let homed = JointSet::where_flag(&up.referenced, false);
    if !homed.is_empty() {
        progress.stage("homing (incremental encoders)");
        let longest = config
            .joints
            .iter()
            .filter_map(|j| j.homing.as_ref().map(|h| h.timeout))
            .max()
            .unwrap_or_default();
        home_if_needed(arm, clock, longest + HOMING_MARGIN, POLL)?;
    }
    arm.enable()?;
    let held = wait_for(arm, clock, ENABLE_TIMEOUT, "enable", |s| {
        s.phase == Phase::Holding
    })?;
    progress.finish();

    // The start: where the arm holds now, in the task's space; outside it, the approach's end.
    let q_arm = held.setpoint;
    let space = ArmCoordinates::new(&model, &columns, &q_arm)
        .context("the arm's pose has no point in the task's space")?;
    let arm_point = space.to_space(&q_arm);
    let mut limits = TimingLimits::from_config(&config)?;
    if let Some(v) = args.tool_speed {
        limits.tool_speed = v;
    }
    let period = config.cycle_period();
    let approach = planner::approach(&task, &env, &model, &q_arm)
        .context("cannot approach the task's space from the arm's pose")?;
    let approach = match approach {
        Some(a) => {
            let t = a
                .trajectory(&model, &limits, period, args.speed)
                .context("cannot time the approach")?;
            Some((a, t))
        }
        None => None,
    };
    let (q0, start) = match &approach {
        Some((a, _)) => (a.end(), a.to.clone()),
        None => (q_arm, arm_point.clone()),
    };
    let ((path, escape), t_descent) = timed(|| planner::margin::path_from(&task, &plan, &start))
        .context("no path from the arm's current pose")?;
    let (trajectory, t_timing) = timed(|| {
        planner::trajectory_from_path(&model, &task.space, &path, &q0, &limits, period, args.speed)
    })?;
    let points = trajectory.len();
    let duration = trajectory.duration();
    let tool = planner::peak_tool_speed(&model, &trajectory);

    print_task(&task);
    match (t_learn, &task.learning) {
        (Some(t), Some(l)) => println!(
            "learning  {} ({} demonstrations, aoi {} {u}, sat {})",
            ms(t),
            task.demonstrations.len(),
            l.aoi,
            l.sat,
            u = task.space.unit()
        ),
        _ => println!(
            "learning      none (no demonstrations): plain FM², sat {}",
            task.fm2.sat
        ),
    }
    println!("first wave    {}", ms(t_first));
    println!("second wave   {}", ms(t_second));
    println!(
        "start         {} (the arm's pose)",
        coordinates(&columns, &arm_point)
    );
    println!("joints        {} rad", joints(&q_arm));
    if !homed.is_empty() {
        println!(
            "homed         {homed}: incremental encoders, moved to their reference marks before planning"
        );
    }
    if let Some((a, t)) = &approach {
        let (axis, value) = a.outside;
        let s = &task.space;
        println!(
            "approach      {} is outside the space (axis {axis} {}: {value:.4} not in [{}, {}]): first a joint move to {} ({}), {:.3} s, peak tool speed {:.0} mm/s",
            coordinates(&columns, &a.from),
            columns.get(axis).map_or("?", |c| c.as_str()),
            s.lower()[axis],
            s.upper()[axis],
            coordinates(&columns, &a.to),
            match a.kind {
                planner::Approach::NearestFree => "the nearest free point",
                planner::Approach::Demonstration => "the nearest demonstration's start",
            },
            t.duration().as_secs_f64(),
            planner::peak_tool_speed(&model, t).peak * 1e3
        );
    }
    if let Some(e) = &escape {
        super::plan::print_escape(e, &task);
    }
    print_path("path", &path, &task, t_descent);
    println!(
        "trajectory    {points} setpoints every {} ms, {:.3} s at {:.0} % speed, timing {}",
        period.as_millis(),
        duration.as_secs_f64(),
        args.speed * 100.0,
        ms(t_timing).trim()
    );
    let turn = {
        let first = trajectory
            .points()
            .first()
            .map(|p| model.tool_pose(&p.position));
        let last = model.tool_pose(&trajectory.last().position);
        first.map_or(0.0, |f| f.rotation.angle_to(&last.rotation).to_degrees())
    };
    match plan.orientation() {
        None => println!("orientation   held at the start (replay.orientation = \"hold\")"),
        Some(_) => println!(
            "orientation   demonstrated: the tool turns {turn:.1}° to the {}",
            match task.demonstrations.len() {
                1 => "demonstration's final orientation".to_owned(),
                n => format!("mean final orientation of {n} demonstrations"),
            }
        ),
    }
    println!(
        "tool speed    peak {:.0} mm/s at {:.3} s (limit {:.0} mm/s{})",
        tool.peak * 1e3,
        tool.at.as_secs_f64(),
        limits.tool_speed * 1e3,
        if args.tool_speed.is_some() {
            ", --tool-speed"
        } else if limits.tool_speed > arm_model::REDUCED_TOOL_SPEED {
            ", raised by [safety] tool_speed_max"
        } else {
            ", reduced speed"
        }
    );
    let approach_time = approach
        .as_ref()
        .map_or(Duration::ZERO, |(_, t)| t.duration());
    println!(
        "about to      move {} to the goal {} in {:.3} s{}",
        on_what(&stack, &args),
        coordinates(&columns, &goal),
        (approach_time + duration).as_secs_f64(),
        if approach.is_some() {
            " (the approach first)"
        } else {
            ""
        }
    );
    if !args.yes && !confirmed()? {
        if homed.is_empty() {
            anyhow::bail!(
                "replay not confirmed: the arm did not move and holds where it is (answer y, or pass --yes)"
            );
        }
        anyhow::bail!(
            "replay not confirmed: the arm did not replay (it only homed {homed}) and holds where it is (answer y, or pass --yes)"
        );
    }

    // Ctrl-C quick-stops the arm; streaming then ends with the stop named.
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&interrupted);
    // A second handler in one process (tests) is refused: Ctrl-C then ends the process, and
    // the drives stop on the master's lost heartbeat.
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    let approach_points = approach.as_ref().map_or(0, |(_, t)| t.len());
    let bar = if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new((approach_points + points) as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("replay [{bar:40}] {pos}/{len} setpoints {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut pacer = Interruptible {
        arm,
        clock,
        interrupted: &interrupted,
    };
    let mut tool_error: f64 = 0.0;
    if let Some((_, t)) = approach {
        let report = stream(arm, t, &mut pacer, POLL, &mut |p, _| {
            bar.set_position(p.index as u64 + 1);
        });
        report.context("the approach failed")?;
    }
    // A push re-plans from the pose the arm holds where the push left it.
    let mut replan = |state: &ArmState| -> Result<Planned, planner::ReplanError> {
        let q = state.setpoint;
        let here = ArmCoordinates::new(&model, &columns, &q)?.to_space(&q);
        let (path, _) = planner::margin::path_from(&task, &plan, &here)?;
        let trajectory = planner::trajectory_from_path(
            &model,
            &task.space,
            &path,
            &q,
            &limits,
            period,
            args.speed,
        )?;
        Ok(Planned {
            path_length: path.length(),
            trajectory,
        })
    };
    let options = ReactiveOptions {
        reactive: !args.no_reactive,
        ..ReactiveOptions::new(POLL)
    };
    let mut offset = approach_points;
    let report = planner::replay_reactive(
        arm,
        trajectory,
        &mut replan,
        &mut pacer,
        options,
        &mut |event| match event {
            ReactiveEvent::Progress(p, state) => {
                bar.set_position((offset + p.index) as u64 + 1);
                if p.push == driver::TrackPush::None {
                    let commanded = model.tool_position(&state.setpoint);
                    tool_error = tool_error.max((commanded - state.tool.translation.vector).norm());
                }
            }
            ReactiveEvent::Replanned(r) => {
                bar.suspend(|| {
                    println!(
                        "pushed        the tool was pushed {:.1} mm off the path; re-plan {}: {:.1} {} to the goal, {} setpoints",
                        r.pushed_by * 1e3,
                        r.count,
                        r.path_length * 1e3,
                        if task.space.unit() == planner::Unit::Metre { "mm" } else { "mrad" },
                        r.setpoints
                    )
                });
                offset = 0;
                bar.set_length(r.setpoints as u64);
                bar.set_position(0);
            }
        },
    );
    bar.finish_and_clear();
    let report = report.context("replay failed")?;

    std::thread::sleep(SETTLE);
    let end = arm.state();
    let tool = space.to_space(&end.position);
    let miss = distance(&tool, &goal);
    println!(
        "replayed      {:.3} s; following error max {:.2} mrad; tool tracking error max {:.2} mm",
        report.duration.as_secs_f64(),
        report.max_following_error * 1e3,
        tool_error * 1e3
    );
    if !report.replans.is_empty() {
        println!(
            "re-planned    {} time(s) after a push (reactive replay)",
            report.replans.len()
        );
    }
    println!(
        "goal          {}; tool at {}: {:.2} {} from the goal",
        coordinates(&columns, &goal),
        coordinates(&columns, &tool),
        miss * 1e3,
        if task.space.unit() == planner::Unit::Metre {
            "mm"
        } else {
            "mrad"
        }
    );
    if let Some(o) = plan.orientation() {
        println!(
            "tool turn     the tool ends {:.2}° from the demonstrated final orientation",
            end.tool.rotation.angle_to(&o.end()).to_degrees()
        );
    }
    println!("arm           {}, {}", on_what(&stack, &args), end.phase);
    Ok(())
}

/// Which arm this is, for the summary.
fn on_what(stack: &ArmStack, args: &Args) -> String {
    match (&stack.sim, &args.iface) {
        (Some(_), _) => "the embedded simulated arm".to_owned(),
        (None, Some(iface)) => format!("the arm on {iface}"),
        (None, None) => "the arm".to_owned(),
    }
}

/// Asks `Move the arm? [y/N]` and reads one line of stdin: yes only for `y` or `yes`.
fn confirmed() -> anyhow::Result<bool> {
    print!("Move the arm? [y/N] ");
    std::io::stdout().flush().context("stdout")?;
    let mut answer = String::new();
    std::io::stdin()
        .lock()
        .read_line(&mut answer)
        .context("cannot read the answer from stdin")?;
    let answer = answer.trim().to_ascii_lowercase();
    println!();
    Ok(answer == "y" || answer == "yes")
}

/// `q1 0.0000, q2 -1.5708, ...` for a configuration.
fn joints(q: &Joints) -> String {
    q.iter()
        .enumerate()
        .map(|(i, v)| format!("q{} {v:.4}", i + 1))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `x 0.6200, z 0.0800` for a point of the task's space.
fn coordinates(columns: &[String], x: &[f64]) -> String {
    columns
        .iter()
        .zip(x)
        .map(|(c, v)| format!("{c} {v:.4}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Euclidean distance of two points of the task's space, in its unit.
fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Waits for the arm, naming the stop reason when the arm quick-stops on the way.
fn wait_for(
    arm: &dyn Arm,
    clock: &dyn Clock,
    timeout: Duration,
    what: &str,
    done: impl Fn(&ArmState) -> bool,
) -> anyhow::Result<ArmState> {
    let state = wait_until(arm, clock, timeout, POLL, what, |s| {
        done(s) || matches!(s.phase, Phase::QuickStopped { .. })
    })?;
    if let Phase::QuickStopped { reason } = state.phase {
        anyhow::bail!("{what} failed: the arm stopped: {reason}");
    }
    Ok(state)
}

/// The wall clock, with Ctrl-C turned into a quick stop.
struct Interruptible<'a> {
    /// The arm to quick-stop.
    arm: &'a dyn Arm,
    /// The arm's clock.
    clock: &'a dyn Clock,
    /// Set by the Ctrl-C handler, cleared when the quick stop is sent.
    interrupted: &'a AtomicBool,
}

impl Pacer for Interruptible<'_> {
    fn now(&self) -> Duration {
        self.clock.now()
    }
    fn pause(&mut self, dt: Duration) {
        if self.interrupted.swap(false, Ordering::SeqCst) {
            // Refused only when the control loop is gone, which streaming reports next.
            let _ = self.arm.quick_stop();
        }
        std::thread::sleep(dt);
    }
}
