//! The Rust half of the LASA benchmark (`tests/lasa/run.sh`): FM Learning scored as the field
//! scores it, leave-one-out, plus the in-sample reproductions as a second, labelled line.
//!
//! `cargo run --release -p planner --example lasa -- DIR` where `DIR/shapes.txt` lists one
//! shape per line and `DIR/<shape>/task-<method>.toml` are its task files, one per learning
//! method (`paper`, `flow`; written by `tests/lasa/lasa.py`), each listing the shape's
//! demonstrations. For shape `s`, method `m` and demonstration `k` it writes
//!
//! - `DIR/<s>/loo-<m>-<k>.csv`: learned from every demonstration but `k`, reproduced from
//!   `k`'s first point (the held-out score);
//! - `DIR/<s>/ins-<m>-<k>.csv`: learned from all of them, reproduced from `k`'s first point
//!   (in-sample: the model has seen the demonstration it is scored against);
//!
//! each `x,y` (empty but for the header when the descent failed), and one line per method of
//! `DIR/fm_times.csv`. Failures are reported on stderr and counted in the `failed` column,
//! never silently dropped. Shapes run on every core (`MARCHA_LASA_THREADS` overrides).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error + Send + Sync>>;

const METHODS: [&str; 2] = ["paper", "flow"];

/// One method on one shape: the folds' and the in-sample run's time and failures.
struct Times {
    cells: usize,
    /// Learning, second wave and descent over the leave-one-out folds.
    loo: Duration,
    loo_failed: usize,
    /// The same for the one in-sample model and its descents.
    ins: Duration,
    ins_failed: usize,
}

fn write_path(
    file: &Path,
    path: &std::result::Result<planner::Path, planner::PlanError>,
) -> Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(file)?);
    writeln!(out, "x,y")?;
    if let Ok(path) = path {
        for p in path.points() {
            writeln!(out, "{:.9},{:.9}", p[0], p[1])?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Learns from `demos` and descends from each of `starts`; the paths and the time it took.
fn learn_and_reproduce(
    task: &planner::Task,
    env: &planner::Environment,
    demos: Vec<planner::Demonstration>,
    starts: &[Vec<f64>],
) -> Result<(
    Vec<std::result::Result<planner::Path, planner::PlanError>>,
    Duration,
)> {
    let mut t = task.clone();
    t.demonstrations = demos;
    let t0 = Instant::now();
    let learned = planner::learn_only(&t, env, &mut |_| {})?;
    let goal = planner::task_goal(&t, env)?;
    let plan = planner::Plan::learned(&t.space, &learned, &goal)?;
    let paths = starts.iter().map(|s| plan.path_from(s, &t.path)).collect();
    Ok((paths, t0.elapsed()))
}

fn method(dir: &Path, name: &str) -> Result<Times> {
    let task = planner::Task::load(&dir.join(format!("task-{name}.toml")))?;
    let env = planner::Environment::from_task(&task)?;
    let demos = &task.demonstrations;
    let mut times = Times {
        cells: task.space.len(),
        loo: Duration::ZERO,
        loo_failed: 0,
        ins: Duration::ZERO,
        ins_failed: 0,
    };
    for k in 0..demos.len() {
        let train: Vec<_> = (0..demos.len())
            .filter(|&j| j != k)
            .map(|j| demos[j].clone())
            .collect();
        let start = vec![demos[k].first().to_vec()];
        let (paths, t) = learn_and_reproduce(&task, &env, train, &start)?;
        times.loo += t;
        if let Err(e) = &paths[0] {
            times.loo_failed += 1;
            eprintln!("{}: {name}, held out {k}: {e}", dir.display());
        }
        write_path(&dir.join(format!("loo-{name}-{k}.csv")), &paths[0])?;
    }
    let starts: Vec<Vec<f64>> = demos.iter().map(|d| d.first().to_vec()).collect();
    let (paths, t) = learn_and_reproduce(&task, &env, demos.clone(), &starts)?;
    times.ins = t;
    for (k, p) in paths.iter().enumerate() {
        if let Err(e) = p {
            times.ins_failed += 1;
            eprintln!("{}: {name}, in-sample start {k}: {e}", dir.display());
        }
        write_path(&dir.join(format!("ins-{name}-{k}.csv")), p)?;
    }
    Ok(times)
}

fn main() -> Result<()> {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .ok_or("usage: lasa DIR (DIR/shapes.txt lists the shapes)")?;
    let list = dir.join("shapes.txt");
    let names = std::fs::read_to_string(&list).map_err(|e| format!("{}: {e}", list.display()))?;
    let names: Vec<&str> = names
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let threads = std::env::var("MARCHA_LASA_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()))
        .unwrap_or(1)
        .clamp(1, names.len().max(1));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<Vec<Times>>>>> =
        Mutex::new((0..names.len()).map(|_| None).collect());
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(name) = names.get(i) else { break };
                    let r = METHODS
                        .iter()
                        .map(|m| method(&dir.join(name), m))
                        .collect::<Result<Vec<_>>>();
                    if let Ok(t) = &r {
                        let ms = |d: Duration| 1e3 * d.as_secs_f64();
                        eprintln!(
                            "{name:<18} {} cells  paper {:.0} ms  flow {:.0} ms (7 folds + in-sample)",
                            t[0].cells,
                            ms(t[0].loo + t[0].ins),
                            ms(t[1].loo + t[1].ins)
                        );
                    }
                    if let Ok(mut all) = results.lock() {
                        all[i] = Some(r);
                    }
                }
            });
        }
    });
    let wall = t0.elapsed();
    let results = results.into_inner().map_err(|_| "a worker panicked")?;
    let times_file = dir.join("fm_times.csv");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&times_file)?);
    writeln!(out, "shape,method,cells,loo_s,loo_failed,ins_s,ins_failed")?;
    for (name, r) in names.iter().zip(results) {
        let r = r.ok_or_else(|| format!("{name}: not run"))?;
        let r = r.map_err(|e| format!("{name}: {e}"))?;
        for (m, t) in METHODS.iter().zip(r) {
            writeln!(
                out,
                "{name},{m},{},{:.6},{},{:.6},{}",
                t.cells,
                t.loo.as_secs_f64(),
                t.loo_failed,
                t.ins.as_secs_f64(),
                t.ins_failed
            )?;
        }
    }
    out.flush()?;
    eprintln!(
        "FM Learning: {} shapes x {} methods in {:.1} s wall on {threads} threads",
        names.len(),
        METHODS.len(),
        wall.as_secs_f64()
    );
    Ok(())
}
