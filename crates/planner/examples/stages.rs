//! Wall and CPU time of each stage of learn + plan on a task, for profiling (issue 20): the
//! first wave, each of FM Learning's steps, the second wave and the path, medians over runs.
//!
//! `cargo run --release -p planner --example stages -- TASK.toml [CELL|-] [RUNS] [METHOD]`:
//! the task's `space.cell` replaced by CELL and its `learning.method` by METHOD when given.
//! Two columns per stage: wall time (`Instant`) and the process's CPU time, the sum over all
//! its threads of their time on a CPU (`/proc/self/task/*/schedstat`, nanoseconds), so the
//! work rayon's pool does counts too (its threads live as long as the process, none is
//! missed by having ended) and a loaded machine inflates it little. Threads: rayon's global
//! pool, `RAYON_NUM_THREADS` (all cores by default). Prints the path length and the sum of
//! the finite D too, to check that a change kept the results.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::time::Instant;

use planner::{Environment, Plan, Stage, Task};

/// The process's CPU time so far, ns: every thread's first `schedstat` field, summed.
fn cpu_ns() -> u64 {
    let mut sum = 0;
    for entry in std::fs::read_dir("/proc/self/task").unwrap() {
        let path = entry.unwrap().path().join("schedstat");
        // A thread that ended since the listing is skipped (none of rayon's pool ends).
        if let Ok(text) = std::fs::read_to_string(path) {
            sum += text
                .split_whitespace()
                .next()
                .unwrap()
                .parse::<u64>()
                .unwrap();
        }
    }
    sum
}

/// A point in time: wall (since `origin`) and process CPU, both ns.
#[derive(Clone, Copy)]
struct Mark {
    wall: u64,
    cpu: u64,
}

fn mark(origin: Instant) -> Mark {
    // CPU first: reading the task folder costs a few µs of wall time.
    let cpu = cpu_ns();
    Mark {
        wall: origin.elapsed().as_nanos() as u64,
        cpu,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let file = PathBuf::from(args.first().expect("TASK.toml"));
    let runs: usize = args.get(2).map_or(3, |r| r.parse().unwrap());
    let dir = file.parent().unwrap().to_path_buf();
    let mut text = std::fs::read_to_string(&file).unwrap();
    let cell = args.get(1).filter(|c| c.as_str() != "-");
    let method = args.get(3);
    text = text
        .lines()
        .filter(|l| method.is_none() || !l.starts_with("method = "))
        .map(|l| match (cell, method) {
            (Some(cell), _) if l.starts_with("cell = ") => format!("cell = {cell}\n"),
            (_, Some(m)) if l == "[learning]" => format!("[learning]\nmethod = \"{m}\"\n"),
            _ => format!("{l}\n"),
        })
        .collect();
    let task = Task::parse(&text, &file, &dir).unwrap();
    let start = task.demonstrations[0].first().to_vec();
    let names = [
        "first wave",
        "connect (step 1)",
        "dilate (step 2)",
        "distance (step 3)",
        "combine (4-5)",
        "smooth (6)",
        "second wave",
        "path",
        "total",
    ];
    let mut samples: Vec<Vec<(f64, f64)>> = vec![Vec::new(); names.len()];
    let mut check = (0.0, 0.0);
    let origin = Instant::now();
    // Start the pool before the first run's clock (its threads' start-up is not a stage's).
    let threads = rayon::current_num_threads();
    for _ in 0..runs {
        let t0 = mark(origin);
        let env = Environment::from_task(&task).unwrap();
        let t1 = mark(origin);
        // Each step as it starts, by its row in `names`: the learners take their steps in
        // their own orders (`flow` has no dilation and smooths before it combines).
        let mut starts: Vec<(usize, Mark)> = vec![(1, t1)];
        let learned = planner::learn_only(&task, &env, &mut |s| {
            let k = match s {
                Stage::Connect { .. } => return,
                Stage::Dilate => 2,
                Stage::Distance => 3,
                Stage::Combine => 4,
                Stage::Smooth => 5,
            };
            starts.push((k, mark(origin)));
        })
        .unwrap();
        let t2 = mark(origin);
        let goal = planner::task_goal(&task, &env).unwrap();
        let mut learned = learned;
        let plan = Plan::take_learned(&task.space, &mut learned, &goal).unwrap();
        let t3 = mark(origin);
        let path = plan.path_from(&start, &task.path).unwrap();
        let t4 = mark(origin);
        let ms = |a: Mark, b: Mark| {
            (
                (b.wall - a.wall) as f64 * 1e-6,
                (b.cpu - a.cpu) as f64 * 1e-6,
            )
        };
        let mut row = [(0.0, 0.0); 9];
        row[0] = ms(t0, t1);
        for (i, &(k, from)) in starts.iter().enumerate() {
            let to = starts.get(i + 1).map_or(t2, |s| s.1);
            let (wall, cpu) = ms(from, to);
            row[k].0 += wall;
            row[k].1 += cpu;
        }
        row[6] = ms(t2, t3);
        row[7] = ms(t3, t4);
        row[8] = ms(t0, t4);
        for (s, v) in samples.iter_mut().zip(row) {
            s.push(v);
        }
        let sum_d: f64 = plan.d().data().iter().filter(|v| v.is_finite()).sum();
        check = (path.length(), sum_d);
    }
    println!(
        "{} cells {}, {runs} runs, {threads} threads, ms median:",
        file.display(),
        task.space.len()
    );
    println!("  {:<18} {:>9} {:>9}", "", "wall", "CPU");
    for (n, s) in names.iter().zip(samples) {
        let wall = median(s.iter().map(|v| v.0).collect());
        let cpu = median(s.iter().map(|v| v.1).collect());
        println!("  {n:<18} {wall:>9.1} {cpu:>9.1}");
    }
    println!("  path length {:.6}  sum D {:.9e}", check.0, check.1);
}
