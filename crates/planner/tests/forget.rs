//! Learning that keeps learning (issue 22, item 3): a task retaught by showing it again.
//! With `learning.forget` below 1 the newest demonstrations outweigh the old ones, so three
//! new demonstrations through a changed region take the path there; with every weight 1 the
//! old, shorter way wins.

// Tests fail by panicking.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::fmt::Write as _;
use std::path::Path as FsPath;

use planner::path::distance_to_polyline;
use planner::{Demonstration, Environment, Path, Task};

/// A polyline through `corners`, 2 cm apart points, shifted up by `dy`, as CSV text.
fn csv(corners: &[[f64; 2]], dy: f64) -> String {
    let mut text = String::from("t,x,y\n");
    let mut t = 0.0;
    for w in corners.windows(2) {
        let len = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        let steps = (len / 0.02).ceil() as usize;
        for s in 0..steps {
            let f = s as f64 / steps as f64;
            let x = w[0][0] + f * (w[1][0] - w[0][0]);
            let y = w[0][1] + f * (w[1][1] - w[0][1]) + dy;
            writeln!(text, "{t:.2},{x:.4},{y:.4}").unwrap();
            t += 0.02;
        }
    }
    let end = corners[corners.len() - 1];
    writeln!(text, "{t:.2},{:.4},{:.4}", end[0], end[1]).unwrap();
    text
}

/// The old way: straight across. The new way: up, across the top, and down.
const OLD: &[[f64; 2]] = &[[0.1, 0.5], [0.9, 0.5]];
const NEW: &[[f64; 2]] = &[[0.1, 0.5], [0.1, 0.8], [0.9, 0.8], [0.9, 0.5]];

/// Writes the task with three old and then three new demonstrations (in the order taught)
/// and loads it.
fn task(dir: &FsPath, forget: Option<f64>) -> Task {
    let mut names = Vec::new();
    for (k, (corners, dy)) in [
        (OLD, -0.01),
        (OLD, 0.0),
        (OLD, 0.01),
        (NEW, -0.01),
        (NEW, 0.0),
        (NEW, 0.01),
    ]
    .into_iter()
    .enumerate()
    {
        let name = format!("demo{k}.csv");
        std::fs::write(dir.join(&name), csv(corners, dy)).unwrap();
        names.push(format!("\"{name}\""));
    }
    let forget = forget.map_or(String::new(), |f| format!("forget = {f}\n"));
    let text = format!(
        "[space]\ncolumns = [\"x\", \"y\"]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\ncell = 0.01\n\n\
         [learning]\naoi = 0.03\nsat = 0.3\n{forget}demonstrations = [{}]\n",
        names.join(", ")
    );
    let file = dir.join("retaught.toml");
    std::fs::write(&file, text).unwrap();
    Task::load(&file).unwrap()
}

fn mean_distance(p: &Path, demo: &Demonstration) -> f64 {
    p.points()
        .map(|q| distance_to_polyline(q, demo.points()))
        .sum::<f64>()
        / p.len() as f64
}

/// The path from a start beside the demonstrations' start, and its mean distances to the
/// middle old and the middle new demonstration.
fn path_and_distances(task: &Task) -> (Path, f64, f64) {
    let env = Environment::from_task(task).unwrap();
    let (_, plan) = planner::learn_task(task, &env, &mut |_| {}).unwrap();
    let p = plan.path_from(&[0.12, 0.52], &task.path).unwrap();
    let old = mean_distance(&p, &task.demonstrations[1]);
    let new = mean_distance(&p, &task.demonstrations[4]);
    (p, old, new)
}

#[test]
fn after_three_new_demonstrations_the_path_follows_them_not_the_old_ones() {
    let dir = tempfile::tempdir().unwrap();
    let retaught = task(dir.path(), Some(0.3));
    let weights = retaught.learning.as_ref().unwrap().weights(6);
    eprintln!("weights {weights:?}");
    assert!((weights[5] - 1.0).abs() < 1e-12 && (weights[2] - 0.027).abs() < 1e-12);
    let (p, old, new) = path_and_distances(&retaught);
    eprintln!("forget 0.3: mean distance to the old way {old:.4} m, to the new way {new:.4} m");
    assert!(
        new < 0.03,
        "the path strays {new} m from the new demonstrations"
    );
    assert!(
        old > 0.1,
        "the path stays {old} m from the old demonstrations"
    );
    assert!(
        p.points().any(|q| q[1] > 0.75),
        "the path never goes over the top"
    );
    let last = p.points().last().unwrap();
    assert!((last[0] - 0.9).abs() < 0.02 && (last[1] - 0.5).abs() < 0.02);

    // Without forgetting, the same six demonstrations keep the old, shorter way: the test
    // above fails without `learning.forget`.
    let kept = task(dir.path(), None);
    assert_eq!(kept.learning.as_ref().unwrap().weights(6), vec![1.0; 6]);
    let (_, old, new) = path_and_distances(&kept);
    eprintln!("forget 1: mean distance to the old way {old:.4} m, to the new way {new:.4} m");
    assert!(old < 0.03 && new > 0.1, "old {old} new {new}");
}

#[test]
fn the_goal_moves_with_the_newer_demonstrations() {
    let dir = tempfile::tempdir().unwrap();
    let text = |end: f64| csv(&[[0.1, 0.5], [0.9, end]], 0.0);
    std::fs::write(dir.path().join("a.csv"), text(0.3)).unwrap();
    std::fs::write(dir.path().join("b.csv"), text(0.7)).unwrap();
    let file = dir.path().join("t.toml");
    let write = |forget: f64| {
        std::fs::write(
            &file,
            format!(
                "[space]\ncolumns = [\"x\", \"y\"]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\n\
                 cell = 0.05\n\n[learning]\naoi = 0.1\nforget = {forget}\n\
                 demonstrations = [\"a.csv\", \"b.csv\"]\n"
            ),
        )
        .unwrap();
        Task::load(&file).unwrap().goal().unwrap().0
    };
    let even = write(1.0);
    assert!((even[1] - 0.5).abs() < 1e-9, "{even:?}");
    // Weights 0.25 and 1: (0.25 * 0.3 + 0.7) / 1.25 = 0.62.
    let retaught = write(0.25);
    assert!((retaught[1] - 0.62).abs() < 1e-9, "{retaught:?}");
}
