//! `cargo bench -p fmm`: the solvers on the benchmark maps of issue 3, at sizes that keep the
//! whole run to a few minutes (the full-size, side-by-side comparison with scikit-fmm is
//! `tests/bench/fmm-vs-scikit-fmm.sh`).

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use fmm::{DistanceMethod, Grid, Options, Order, Solver, Source, distance, solve};

/// `F = 0.1 + 0.9 |sin(7 pi x) sin(5 pi y) + 0.3|`, x along columns, y along rows, in [0, 1].
fn smooth(n: usize) -> Grid<f64> {
    let mut g = Grid::new(&[n, n], &[1.0], 1.0).unwrap_or_else(|e| unreachable_grid(&e));
    let d = (n - 1) as f64;
    for r in 0..n {
        for c in 0..n {
            let (x, y) = (c as f64 / d, r as f64 / d);
            g.data_mut()[r * n + c] = 0.1
                + 0.9
                    * ((7.0 * std::f64::consts::PI * x).sin()
                        * (5.0 * std::f64::consts::PI * y).sin()
                        + 0.3)
                        .abs();
        }
    }
    g
}

fn unreachable_grid(e: &fmm::GridError) -> ! {
    eprintln!("benchmark grid: {e}");
    std::process::exit(1)
}

fn ones(shape: &[usize]) -> Grid<f64> {
    Grid::new(shape, &[1.0], 1.0).unwrap_or_else(|e| unreachable_grid(&e))
}

fn bench_solvers(c: &mut Criterion) {
    let mut group = c.benchmark_group("solve");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    let maps = [
        ("500x500 speed 1", ones(&[500, 500])),
        ("500x500 smooth", smooth(500)),
        ("1000x1000 smooth", smooth(1000)),
        ("100^3 speed 1", ones(&[100, 100, 100])),
    ];
    let configs = [
        ("fmm order 1", Order::First, Solver::FastMarching),
        ("untidy order 1", Order::First, Solver::Untidy),
        ("sweep order 1", Order::First, Solver::Sweep),
        ("blocks order 1", Order::First, Solver::Blocks),
        ("fmm order 2", Order::Second, Solver::FastMarching),
        ("sweep order 2", Order::Second, Solver::Sweep),
    ];
    for (name, speed) in &maps {
        let centre: Vec<usize> = speed.shape().iter().map(|n| n / 2).collect();
        let sources = [Source::at(&centre)];
        for (label, order, solver) in configs {
            let opts = Options { order, solver };
            group.bench_function(format!("{name} / {label}"), |b| {
                b.iter(|| solve(black_box(speed), &sources, &opts))
            });
        }
    }
    group.finish();
}

fn bench_distance(c: &mut Criterion) {
    let mut group = c.benchmark_group("distance");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    // An FM²-like obstacle map: a border and a few blocks on a 1000x1000 grid.
    let n = 1000;
    let mut mask = Grid::new(&[n, n], &[0.01], false).unwrap_or_else(|e| unreachable_grid(&e));
    for r in 0..n {
        for col in 0..n {
            let edge = r == 0 || col == 0 || r == n - 1 || col == n - 1;
            let block = (200..300).contains(&r) && (100..700).contains(&col)
                || (600..900).contains(&r) && (400..450).contains(&col);
            mask.data_mut()[r * n + col] = edge || block;
        }
    }
    for (label, method) in [
        ("fast marching", DistanceMethod::FastMarching),
        ("exact edt", DistanceMethod::ExactEdt),
    ] {
        group.bench_function(format!("1000x1000 obstacles / {label}"), |b| {
            b.iter(|| distance(black_box(&mask), method))
        });
    }
    group.finish();
}

/// A map like the planner's learned W of `box3d.toml` (`method = "paper"`), at 100^3: a
/// ball and a post (blocked, grown by the robot's radius), the speed the distance to them
/// saturated (FM²'s first wave), 0.012 at the obstacles' skin up to 0.89.
fn learned_like(n: usize) -> Grid<f64> {
    let h = 0.4 / n as f64;
    let mut mask = Grid::new(&[n, n, n], &[h], false).unwrap_or_else(|e| unreachable_grid(&e));
    let mut blocked = vec![false; n * n * n];
    for (i, m) in mask.data_mut().iter_mut().enumerate() {
        let (x, y, z) = (
            (i / (n * n)) as f64 * h,
            (i / n % n) as f64 * h,
            (i % n) as f64 * h,
        );
        let r: f64 = 0.01;
        let ball = (x - 0.2).powi(2) + (y - 0.2).powi(2) + (z - 0.2).powi(2) < (0.07 + r).powi(2);
        let post =
            (0.30 - r..0.35 + r).contains(&x) && (0.05 - r..0.10 + r).contains(&y) && z < 0.30 + r;
        let edge = [x, y, z].iter().any(|&c| c < r || c > 0.4 - r - h);
        *m = ball || post;
        blocked[i] = ball || post || edge;
    }
    let d = distance(&mask, DistanceMethod::ExactEdt).unwrap_or_else(|e| {
        eprintln!("benchmark map: {e}");
        std::process::exit(1)
    });
    let mut w = d.map(|&d| (0.012 + 0.878 * (d / 0.1).min(1.0)).min(0.89));
    for (v, &b) in w.data_mut().iter_mut().zip(&blocked) {
        if b {
            *v = 0.0;
        }
    }
    w
}

fn bench_learned(c: &mut Criterion) {
    let mut group = c.benchmark_group("learned");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    let speed = learned_like(100);
    // From the goal of `box3d.toml`, (0.35, 0.35, 0.35).
    let sources = [Source::at(&[87, 87, 87])];
    for (label, solver) in [
        ("untidy", Solver::Untidy),
        ("sweep", Solver::Sweep),
        ("blocks", Solver::Blocks),
    ] {
        let opts = Options {
            order: Order::First,
            solver,
        };
        group.bench_function(format!("100^3 learned-like / {label} order 1"), |b| {
            b.iter(|| solve(black_box(&speed), &sources, &opts))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_solvers, bench_distance, bench_learned);
criterion_main!(benches);
