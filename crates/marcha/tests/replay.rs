//! `marcha replay` on the embedded simulated arm: plan, time, stream, and the summary's numbers.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn marcha(args: &[&str]) -> Output {
    marcha_in(&root(), args)
}

fn marcha_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marcha"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

/// The line of `out` that starts with `key`.
fn line<'a>(out: &'a str, key: &str) -> &'a str {
    out.lines()
        .find(|l| l.starts_with(key))
        .unwrap_or_else(|| panic!("no `{key}` line in:\n{out}"))
}

/// The number just before `unit` in `text`.
fn number_before(text: &str, unit: &str) -> f64 {
    let head = &text[..text
        .find(unit)
        .unwrap_or_else(|| panic!("no `{unit}` in {text}"))];
    head.trim_end()
        .rsplit(|c: char| c.is_whitespace() || c == '(' || c == ',')
        .next()
        .unwrap()
        .parse()
        .unwrap_or_else(|e| panic!("{text}: {e}"))
}

/// Runs a replay and checks the summary; returns stdout.
fn replay_reaches_the_goal(task: &Path) -> String {
    replay_reaches_the_goal_from(&root(), task, 0.8)
}

/// Runs a replay in `dir` at `speed` and checks the summary; returns stdout.
fn replay_reaches_the_goal_from(dir: &Path, task: &Path, speed: f64) -> String {
    let speed_arg = speed.to_string();
    let out = marcha_in(
        dir,
        &[
            "replay",
            task.to_str().unwrap(),
            "--speed",
            &speed_arg,
            "--yes",
        ],
    );
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");

    let traj = line(&stdout, "trajectory");
    let points = number_before(traj, "setpoints");
    let planned = number_before(traj, &format!("s at {:.0} % speed", speed * 100.0));
    assert!(points > 100.0, "{traj}");
    // One setpoint per 4 ms cycle.
    assert!(((points - 1.0) * 0.004 - planned).abs() < 1e-3, "{traj}");

    let replayed = line(&stdout, "replayed");
    let took = number_before(replayed, "s;");
    // The control loop keeps a fixed schedule: a cycle that wakes late still ends the next one
    // on time, and a wake-up later than a whole cycle is an overrun that starts the schedule
    // afresh. So the cycle that takes the request may belong to a slot up to one cycle before
    // the request, and the replay may end up to one cycle (4 ms) sooner than "request +
    // planned" (seen once on a slowed host: 1.401 s for 1.404 s planned).
    assert!(
        took > planned - 0.004 && took < planned + 0.5,
        "{replayed} vs {planned} s"
    );
    let following = number_before(replayed, "mrad");
    assert!(following > 0.0 && following < 50.0, "{replayed}");

    let goal = line(&stdout, "goal");
    let unit = if goal.contains("mrad from the goal") {
        "mrad from the goal"
    } else {
        "mm from the goal"
    };
    let miss = number_before(goal, unit);
    assert!(miss < 3.0, "{goal}");
    // Reduced speed: the tool's peak by forward kinematics, segment by segment.
    let peak = number_before(line(&stdout, "tool speed"), "mm/s at");
    assert!(peak <= 250.0, "{stdout}");
    assert!(line(&stdout, "arm").ends_with("holding"), "{stdout}");
    stdout
}

#[test]
fn replay_of_the_default_task_reaches_its_goal_on_the_embedded_arm() {
    let stdout = replay_reaches_the_goal(&root().join("config/tasks/default.toml"));
    assert!(line(&stdout, "learning").contains("plain FM²"), "{stdout}");
    assert!(line(&stdout, "goal").starts_with("goal          x 0.6200, z 0.0800"));
}

#[test]
fn replay_learns_from_the_demonstrations_first() {
    // The default task with one demonstration over the box, from above the start.
    let dir = tempfile::tempdir().unwrap();
    let task = std::fs::read_to_string(root().join("config/tasks/default.toml")).unwrap();
    let task = task.replace("demonstrations = []", "demonstrations = [\"demo.csv\"]");
    std::fs::write(dir.path().join("task.toml"), task).unwrap();
    let corners = [(0.30, 0.45), (0.43, 0.35), (0.55, 0.27), (0.62, 0.08)];
    let mut csv = String::from("t,x,z\n");
    let mut k = 0;
    for pair in corners.windows(2) {
        for j in 0..15 {
            let f = j as f64 / 15.0;
            let x = pair[0].0 + f * (pair[1].0 - pair[0].0);
            let z = pair[0].1 + f * (pair[1].1 - pair[0].1);
            csv.push_str(&format!("{:.2},{x:.5},{z:.5}\n", 0.1 * k as f64));
            k += 1;
        }
    }
    csv.push_str(&format!("{:.2},0.62000,0.08000\n", 0.1 * k as f64));
    std::fs::write(dir.path().join("demo.csv"), csv).unwrap();

    let stdout = replay_reaches_the_goal(&dir.path().join("task.toml"));
    assert!(
        line(&stdout, "learning").contains("(1 demonstrations"),
        "{stdout}"
    );
}

#[test]
fn replay_of_fig10_works_from_the_arms_home_pose() {
    // The home pose lies within robot.radius of the wall x = 0.5 (issue 18): the path first
    // leaves the margin along the first wave's gradient.
    let stdout = replay_reaches_the_goal(&root().join("config/tasks/fig10.toml"));
    let start = line(&stdout, "start");
    assert!(
        stdout.contains("left the margin along the first wave's gradient"),
        "{stdout}"
    );
    assert!(!start.contains("0000000"), "{start}");
}

#[test]
fn bad_input_is_named_and_fails() {
    let out = marcha(&["replay", "config/tasks/no-such-task.toml"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no-such-task.toml") && stderr.contains("No such file"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());

    let out = marcha(&["replay", "config/tasks/default.toml", "--speed", "1.5"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--speed 1.5: give a factor in (0, 1]"),
        "{stderr}"
    );

    let out = marcha(&[
        "replay",
        "config/tasks/default.toml",
        "--arm",
        "config/arm/missing.toml",
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(
            "marcha: error: cannot load the arm description: cannot read config/arm/missing.toml: No such file"
        ),
        "{stderr}"
    );
    // Each part of the message once (issue 18).
    assert_eq!(stderr.matches("missing.toml").count(), 1, "{stderr}");
    assert_eq!(stderr.matches("No such file").count(), 1, "{stderr}");
}

#[test]
fn every_shipped_task_replays_from_the_home_pose_in_an_empty_folder() {
    // The built-in arm (no config/ in the folder), the task by its absolute path. joint4
    // (q2 = -pi/2 outside [-1.5, 1.5]) and box3d (x 0.487 outside [0, 0.4]) approach their
    // space first; fig10 starts in the wall's margin and leaves it along the first wave.
    let dir = tempfile::tempdir().unwrap();
    let mut tasks: Vec<PathBuf> = std::fs::read_dir(root().join("config/tasks"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    tasks.sort();
    assert_eq!(tasks.len(), 7, "{tasks:?}");
    for task in &tasks {
        let task = task.canonicalize().unwrap();
        let started = std::time::Instant::now();
        let stdout = replay_reaches_the_goal_from(dir.path(), &task, 1.0);
        let name = task.file_name().unwrap().to_string_lossy().into_owned();
        let approach = stdout.lines().find(|l| l.starts_with("approach"));
        println!(
            "{name}: {:.1} s wall; {}; {}",
            started.elapsed().as_secs_f64(),
            line(&stdout, "tool speed"),
            approach.unwrap_or("no approach")
        );
        match name.as_str() {
            "joint4.toml" | "box3d.toml" => {
                let a = approach.unwrap_or_else(|| panic!("{name}: no approach:\n{stdout}"));
                assert!(a.contains("the nearest free point"), "{a}");
                let peak = number_before(a, "mm/s");
                assert!(peak > 0.0 && peak <= 250.0, "{a}");
            }
            "turn.toml" => {
                assert!(approach.is_none(), "{name}:\n{stdout}");
                let o = line(&stdout, "orientation");
                assert!(o.contains("demonstrated: the tool turns"), "{o}");
                let turn = number_before(o, "° to the demonstration's");
                assert!((turn - 60.0).abs() < 3.0, "{o}");
                let end = number_before(line(&stdout, "tool turn"), "° from the demonstrated");
                assert!(end < 3.0, "{stdout}");
            }
            _ => {
                assert!(approach.is_none(), "{name}:\n{stdout}");
                assert!(line(&stdout, "orientation").contains("held"), "{stdout}");
            }
        }
    }
    // Nothing written where it ran.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn the_tool_speed_is_reduced_by_default_and_raised_only_when_asked() {
    let task = root().join("config/tasks/default.toml");
    let peak = |extra: &[&str]| {
        let mut args = vec!["replay", task.to_str().unwrap(), "--speed", "0.8", "--yes"];
        args.extend_from_slice(extra);
        let out = marcha(&args);
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let l = line(&stdout, "tool speed").to_owned();
        (number_before(&l, "mm/s at"), l)
    };
    let (reduced, l) = peak(&[]);
    assert!(reduced <= 250.0 && reduced > 200.0, "{l}");
    assert!(l.contains("limit 250 mm/s, reduced speed"), "{l}");
    let (raised, l) = peak(&["--tool-speed", "1.0"]);
    assert!(raised > 260.0 && raised <= 1000.0, "{l}");
    assert!(l.contains("limit 1000 mm/s, --tool-speed"), "{l}");
    // The arm description's key does the same.
    let dir = tempfile::tempdir().unwrap();
    let arm = std::fs::read_to_string(root().join("config/arm/manfred.toml"))
        .unwrap()
        .replace("tool_speed_max = 0.25", "tool_speed_max = 1.0");
    std::fs::write(dir.path().join("manfred.toml"), arm).unwrap();
    std::fs::copy(
        root().join("config/arm/manfred.urdf"),
        dir.path().join("manfred.urdf"),
    )
    .unwrap();
    let arm = dir.path().join("manfred.toml");
    let (by_key, l) = peak(&["--arm", arm.to_str().unwrap()]);
    assert!(by_key > 260.0, "{l}");
    assert!(l.contains("raised by [safety] tool_speed_max"), "{l}");
    println!(
        "peak tool speed: {reduced} mm/s by default, {raised} with --tool-speed 1.0, {by_key} with tool_speed_max = 1.0"
    );

    let out = marcha(&["replay", task.to_str().unwrap(), "--tool-speed", "0"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--tool-speed 0: give a positive speed in m/s"),
        "{stderr}"
    );
}

#[test]
fn replay_says_what_it_will_do_and_a_refusal_leaves_the_arm_holding() {
    // box3d: the arm's home lies outside its space, so the approach is named too.
    let task = root().join("config/tasks/box3d.toml");
    for answer in ["n\n", "", "maybe\n"] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_marcha"))
            .current_dir(root())
            .args(["replay", task.to_str().unwrap()])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        {
            use std::io::Write;
            let mut stdin = child.stdin.take().unwrap();
            stdin.write_all(answer.as_bytes()).unwrap();
        }
        let out = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{answer:?}: {stdout}");
        for key in ["start", "joints", "approach", "trajectory", "tool speed"] {
            line(&stdout, key);
        }
        assert!(
            line(&stdout, "about to").contains("to the goal x 0.3500"),
            "{stdout}"
        );
        // The embedded arm's incremental joints homed first, to their marks 0.05 rad above
        // home, and the command said so before asking.
        let q2: f64 = line(&stdout, "joints")
            .split_whitespace()
            .skip_while(|w| *w != "q2")
            .nth(1)
            .and_then(|v| v.trim_end_matches(',').parse().ok())
            .unwrap_or_else(|| panic!("{stdout}"));
        // Past the mark at -1.5208 by the stop from 0.1 rad/s at 1 rad/s² (5 mrad).
        assert!((-1.5208..-1.51).contains(&q2), "{stdout}");
        assert!(
            line(&stdout, "homed").contains("q1, q2, q3, q4, q5, q6: incremental encoders"),
            "{stdout}"
        );
        assert!(stdout.contains("Move the arm? [y/N]"), "{stdout}");
        assert!(
            stderr.contains(
                "replay not confirmed: the arm did not replay (it only homed q1, q2, q3, q4, q5, q6) and holds where it is"
            ),
            "{stderr}"
        );
        // Nothing streamed.
        assert!(!stdout.contains("replayed"), "{stdout}");
    }
}
