//! CPU time of each stage of learn + plan on a task, for profiling (issue 20): the first
//! wave, each of FM Learning's steps, the second wave and the path, medians over runs.
//!
//! `cargo run --release -p planner --example stages -- TASK.toml [CELL|-] [RUNS] [METHOD]`:
//! the task's `space.cell` replaced by CELL and its `learning.method` by METHOD when given; the CPU time is the calling thread's (`/proc/thread-self/schedstat`), so a loaded
//! machine inflates it little. Prints the path length and the sum of the finite D too, to
//! check that a change kept the results.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

use planner::{Environment, Plan, Stage, Task};

fn cpu_ns() -> u64 {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap();
    text.split_whitespace().next().unwrap().parse().unwrap()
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
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut check = (0.0, 0.0);
    for _ in 0..runs {
        let t0 = cpu_ns();
        let env = Environment::from_task(&task).unwrap();
        let t1 = cpu_ns();
        let mut marks = [t1; 5];
        let learned = planner::learn_only(&task, &env, &mut |s| {
            let k = match s {
                Stage::Connect { .. } => return,
                Stage::Dilate => 0,
                Stage::Distance => 1,
                Stage::Combine => 2,
                Stage::Smooth => 3,
            };
            marks[k] = cpu_ns();
        })
        .unwrap();
        let t2 = cpu_ns();
        if marks[3] == t1 {
            marks[3] = t2;
        }
        marks[4] = t2;
        let goal = planner::task_goal(&task, &env).unwrap();
        let mut learned = learned;
        let plan = Plan::take_learned(&task.space, &mut learned, &goal).unwrap();
        let t3 = cpu_ns();
        let path = plan.path_from(&start, &task.path).unwrap();
        let t4 = cpu_ns();
        let ms = |a: u64, b: u64| (b - a) as f64 * 1e-6;
        let row = [
            ms(t0, t1),
            ms(t1, marks[0]),
            ms(marks[0], marks[1]),
            ms(marks[1], marks[2]),
            ms(marks[2], marks[3]),
            ms(marks[3], marks[4]),
            ms(t2, t3),
            ms(t3, t4),
            ms(t0, t4),
        ];
        for (s, v) in samples.iter_mut().zip(row) {
            s.push(v);
        }
        let sum_d: f64 = plan.d().data().iter().filter(|v| v.is_finite()).sum();
        check = (path.length(), sum_d);
    }
    println!(
        "{} cells {}, {runs} runs, CPU ms median:",
        file.display(),
        task.space.len()
    );
    for (n, s) in names.iter().zip(samples) {
        println!("  {n:<18} {:>9.1}", median(s));
    }
    println!("  path length {:.6}  sum D {:.9e}", check.0, check.1);
}
