//! Benchmarks of the planner's two reference cases (`cargo bench -p planner`):
//!
//! - `paper_500x500/*`: the paper's maps (500 x 500 cells of 1 mm): FM Learning's six steps,
//!   the second wave and one path, from an environment whose first wave is done once (the
//!   paper: "this step have to be carried out only once for every environment"); the first
//!   wave alone is measured too. Goal: learning + D + path at most 30 ms.
//! - `fm2_2000x2000/both_waves_and_path`: plain FM² on 2000 x 2000 cells with walls and two
//!   inner walls with doors: rasterising, the first wave, the second wave and the path.
//!   Goal: at most 600 ms (the fast_methods library's FM² takes 5713 ms here).
//! - `fine/*`: the maps users make (issue 20): `fig10.toml` at 2000 x 2000 cells and
//!   `box3d.toml` at 200^3 (its cell overridden), each with both learning methods: learn +
//!   D + path, the first wave done once. The flow learner's 3-D wave takes tens of seconds,
//!   so its case runs at 100^3; heavy, so run it by name: `cargo bench -p planner --bench
//!   planner -- fine`.
//! - `paper_500x500_cpu/*`: the paper's learn+D+path again, timed by the benchmark thread's
//!   CPU time (Linux `/proc/thread-self/schedstat`) instead of the wall clock: on a machine
//!   shared with other work the wall time grows with the load, the CPU time much less, so
//!   this is the figure to compare side by side there.
//! - `relearn_cpu/*`: learning again after one more demonstration (with `learning.forget`
//!   0.5), as the pendant does it (the first wave kept from the last learn) beside from
//!   scratch (the first wave again), on `fig10.toml` and `box3d.toml`, in CPU time.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main};
use planner::task::Obstacle;
use planner::{Environment, PathParams, Plan, Space, Task};

fn task(name: &str) -> Task {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/tasks")
        .join(name);
    Task::load(&path).unwrap()
}

/// One paper case's learn + D + path, under whichever measurement the group times with.
fn learn_d_path<M: Measurement>(
    g: &mut BenchmarkGroup<'_, M>,
    name: &str,
    task: &Task,
    env: &Environment,
    start: &[f64],
) {
    g.bench_function(format!("{name}/learn+D+path"), |b| {
        b.iter(|| {
            let (_, plan) = planner::learn_task(task, env, &mut |_| {}).unwrap();
            black_box(plan.path_from(start, &task.path).unwrap().len())
        })
    });
}

/// A shipped task with its cell size and learning method overridden (demonstrations read
/// from `config/tasks/demos/` as usual).
fn fine_task(name: &str, cell: f64, method: &str) -> Task {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks");
    let file = dir.join(name);
    let text = std::fs::read_to_string(&file).unwrap();
    let text: String = text
        .lines()
        .filter(|l| !l.starts_with("method = "))
        .map(|l| {
            if l.starts_with("cell = ") {
                format!("cell = {cell}\n")
            } else if l == "[learning]" {
                format!("[learning]\nmethod = \"{method}\"\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    Task::parse(&text, &file, &dir).unwrap()
}

fn fine(c: &mut Criterion) {
    let mut g = c.benchmark_group("fine");
    for (name, cell, method) in [
        ("fig10.toml", 0.00025, "paper"),
        ("fig10.toml", 0.00025, "flow"),
        ("box3d.toml", 0.002, "paper"),
        ("box3d.toml", 0.004, "flow"),
    ] {
        let task = fine_task(name, cell, method);
        let env = Environment::from_task(&task).unwrap();
        let start = task.demonstrations[0].first().to_vec();
        let cells = task.space.len();
        learn_d_path(
            &mut g,
            &format!("{name}-{cells}-{method}"),
            &task,
            &env,
            &start,
        );
    }
    g.finish();
}

fn paper(c: &mut Criterion) {
    let mut g = c.benchmark_group("paper_500x500");
    for name in ["fig10.toml", "fig7-aoi30.toml"] {
        let task = task(name);
        let env = Environment::from_task(&task).unwrap();
        let start = task.demonstrations[0].first().to_vec();
        learn_d_path(&mut g, name, &task, &env, &start);
        g.bench_function(format!("{name}/first_wave"), |b| {
            b.iter(|| black_box(Environment::from_task(&task).unwrap().w().len()))
        });
    }
    g.finish();
}

/// CPU time of the calling thread, in nanoseconds (the first field of its schedstat).
struct ThreadCpu;

fn thread_cpu_ns() -> u64 {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap();
    text.split_whitespace().next().unwrap().parse().unwrap()
}

impl Measurement for ThreadCpu {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns() - start
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuMillis
    }
}

/// Prints CPU nanoseconds as milliseconds.
struct CpuMillis;

impl ValueFormatter for CpuMillis {
    fn scale_values(&self, _typical: f64, values: &mut [f64]) -> &'static str {
        for v in values {
            *v *= 1e-6;
        }
        "ms CPU"
    }
    fn scale_throughputs(&self, _: f64, _: &Throughput, values: &mut [f64]) -> &'static str {
        for v in values {
            *v *= 1e-6;
        }
        "ms CPU"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns CPU"
    }
}

fn paper_cpu(c: &mut Criterion<ThreadCpu>) {
    let mut g = c.benchmark_group("paper_500x500_cpu");
    for name in ["fig10.toml", "fig7-aoi30.toml"] {
        let task = task(name);
        let env = Environment::from_task(&task).unwrap();
        let start = task.demonstrations[0].first().to_vec();
        learn_d_path(&mut g, name, &task, &env, &start);
    }
    g.finish();
}

fn relearn_cpu(c: &mut Criterion<ThreadCpu>) {
    let mut g = c.benchmark_group("relearn_cpu");
    for name in ["fig10.toml", "box3d.toml"] {
        let mut task = task(name);
        if let Some(l) = task.learning.as_mut() {
            l.forget = 0.5;
        }
        // One more demonstration: the last one shown again.
        let again = task.demonstrations[task.demonstrations.len() - 1].clone();
        task.demonstrations.push(again);
        let env = Environment::from_task(&task).unwrap();
        g.bench_function(format!("{name}/first_wave_kept"), |b| {
            b.iter(|| {
                black_box(
                    planner::learn_task(&task, &env, &mut |_| {})
                        .unwrap()
                        .1
                        .d()
                        .len(),
                )
            })
        });
        g.bench_function(format!("{name}/from_scratch"), |b| {
            b.iter(|| {
                let env = Environment::from_task(&task).unwrap();
                black_box(
                    planner::learn_task(&task, &env, &mut |_| {})
                        .unwrap()
                        .1
                        .d()
                        .len(),
                )
            })
        });
    }
    g.finish();
}

fn big(c: &mut Criterion) {
    let names = vec!["x".to_string(), "y".to_string()];
    let space = Space::new(&names, &[0.0, 0.0], &[2.0, 2.0], &[0.001]).unwrap();
    // Two inner walls, each with a door at the opposite end, so the path zig-zags.
    let obstacles = vec![
        Obstacle::Box {
            lower: vec![0.0, 0.64],
            upper: vec![1.6, 0.68],
        },
        Obstacle::Box {
            lower: vec![0.4, 1.32],
            upper: vec![2.0, 1.36],
        },
    ];
    let params = PathParams {
        step: 0.0005,
        tolerance: 0.001,
    };
    let mut g = c.benchmark_group("fm2_2000x2000");
    g.bench_function("both_waves_and_path", |b| {
        b.iter(|| {
            let env = Environment::new(&space, &obstacles, true, 0.02).unwrap();
            let plan = Plan::new(&space, env.w().clone(), &[1.8, 1.8]).unwrap();
            black_box(plan.path_from(&[0.2, 0.2], &params).unwrap().len())
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = paper, big
}
criterion_group! {
    name = fine_maps;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(1))
        .measurement_time(Duration::from_secs(1));
    targets = fine
}
criterion_group! {
    name = cpu;
    config = Criterion::default()
        .with_measurement(ThreadCpu)
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = paper_cpu, relearn_cpu
}
criterion_main!(benches, cpu, fine_maps);
