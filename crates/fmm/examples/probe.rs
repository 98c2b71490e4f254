//! Times solvers side by side on a speed map read from a `.npy` file (e.g. a learned W
//! written by `marcha learn`), in rounds so that a change in the machine's load falls on
//! every solver alike; prints the median wall and CPU time (this thread's) of each solve
//! and the largest relative difference from the first solver:
//! `cargo run --release -p fmm --features npy --example probe -- W.npy CELL I,J[,K] SOLVERS [ROUNDS]`,
//! SOLVERS comma-separated names `Solver::from_str` knows, each optionally `@N` to run on a
//! pool of N threads (`blocks@1,blocks@2`: the block solver's thread scaling). CPU time is
//! the process's, all threads.

use std::time::Instant;

use fmm::{Options, Order, Solver, Source, solve};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: probe W.npy CELL I,J[,K] SOLVERS [ROUNDS]".into());
    }
    let cell: f64 = args[1].parse()?;
    let speed = fmm::npy::read_npy_with_cell(std::path::Path::new(&args[0]), &[cell])?;
    let source: Vec<usize> = args[2]
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let mut solvers: Vec<(Solver, usize)> = Vec::new();
    for spec in args[3].split(',') {
        let (name, threads) = spec.split_once('@').unwrap_or((spec, "0"));
        solvers.push((name.parse()?, threads.parse()?));
    }
    let pools = solvers
        .iter()
        .map(|&(_, n)| rayon::ThreadPoolBuilder::new().num_threads(n).build())
        .collect::<Result<Vec<_>, _>>()?;
    let rounds: usize = args.get(4).map_or(Ok(3), |s| s.parse())?;
    let sources = [Source::at(&source)];
    let mut wall = vec![Vec::new(); solvers.len()];
    let mut cpu = vec![Vec::new(); solvers.len()];
    let mut first: Option<fmm::Grid<f64>> = None;
    let mut diff = vec![0.0f64; solvers.len()];
    for _ in 0..rounds {
        for (k, &(solver, _)) in solvers.iter().enumerate() {
            let opts = Options {
                order: Order::First,
                solver,
            };
            let start = Instant::now();
            let c0 = cpu_ns();
            let t = pools[k].install(|| solve(&speed, &sources, &opts))?;
            cpu[k].push((cpu_ns() - c0) as f64 * 1e-6);
            wall[k].push(start.elapsed().as_secs_f64() * 1e3);
            match &first {
                None => first = Some(t),
                Some(a) => {
                    for (x, y) in a.data().iter().zip(t.data()) {
                        let d = if x.is_finite() || y.is_finite() {
                            (x - y).abs() / x.abs().max(1.0)
                        } else {
                            0.0
                        };
                        diff[k] = diff[k].max(d);
                    }
                }
            }
        }
    }
    for (k, (solver, _)) in solvers.iter().enumerate() {
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        println!(
            "{solver:?}@{}: median wall {:.1} ms, cpu {:.1} ms (cpu runs {:.1?}), max rel diff {:.1e}",
            pools[k].current_num_threads(),
            med(&mut wall[k]),
            med(&mut cpu[k]),
            cpu[k],
            diff[k]
        );
    }
    Ok(())
}

/// Time the process's threads have spent on a CPU (Linux), so runs on a shared machine
/// compare fairly.
fn cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    tasks
        .flatten()
        .filter_map(|task| std::fs::read_to_string(task.path().join("schedstat")).ok())
        .filter_map(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<u64>().ok())
        })
        .sum()
}
