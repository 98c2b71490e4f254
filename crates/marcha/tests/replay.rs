//! `marcha replay` on the embedded simulated arm: plan, time, stream, and the summary's numbers.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn marcha(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marcha"))
        .current_dir(root())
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
    let out = marcha(&["replay", task.to_str().unwrap(), "--speed", "0.8"]);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");

    let traj = line(&stdout, "trajectory");
    let points = number_before(traj, "setpoints");
    let planned = number_before(traj, "s at 80 % speed");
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
    let miss = number_before(goal, "mm from the goal");
    assert!(miss < 3.0, "{goal}");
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
