//! Times one solve on the benchmark grids of issue 3:
//! `cargo run --release -p fmm --example timing -- GRID ORDER SOLVER [REPEAT]`, GRID one of
//! `500`, `2000`, `500s`, `2000s` (smooth field), `Nc` (cube of side N, e.g. `200c`);
//! ORDER 1 or 2; SOLVER `fmm` or another name `Solver::from_str` knows.

use std::time::Instant;

use fmm::{Grid, Options, Order, Solver, Source, solve};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let grid = args.first().map_or("2000", String::as_str);
    let order = match args.get(1).map_or("1", String::as_str) {
        "2" => Order::Second,
        _ => Order::First,
    };
    let solver: Solver = args.get(2).map_or("fmm", String::as_str).parse()?;
    let repeat: usize = args.get(3).map_or(Ok(3), |s| s.parse())?;
    let (shape, smooth) = match grid {
        "500" => (vec![500, 500], false),
        "500s" => (vec![500, 500], true),
        "2000s" => (vec![2000, 2000], true),
        "2000" => (vec![2000, 2000], false),
        // `Nc`: a cube of side N.
        cube => match cube.strip_suffix('c').map(str::parse::<usize>) {
            Some(Ok(n)) => (vec![n, n, n], false),
            _ => return Err(format!("unknown grid {cube}").into()),
        },
    };
    let mut speed = Grid::new(&shape, &[1.0], 1.0)?;
    if smooth {
        let (nr, nc) = (shape[0], shape[1]);
        for r in 0..nr {
            for c in 0..nc {
                let x = c as f64 / (nc - 1) as f64;
                let y = r as f64 / (nr - 1) as f64;
                let f = 0.1
                    + 0.9
                        * ((7.0 * std::f64::consts::PI * x).sin()
                            * (5.0 * std::f64::consts::PI * y).sin()
                            + 0.3)
                            .abs();
                speed.data_mut()[r * nc + c] = f;
            }
        }
    }
    let centre: Vec<usize> = shape.iter().map(|n| n / 2).collect();
    let opts = Options { order, solver };
    let mut times = Vec::new();
    let mut cpu = Vec::new();
    let mut check = 0.0;
    for _ in 0..repeat {
        let start = Instant::now();
        let c0 = cpu_ns();
        let t = solve(&speed, &[Source::at(&centre)], &opts)?;
        cpu.push((cpu_ns() - c0) as f64 * 1e-6);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        check = t.data().iter().filter(|v| v.is_finite()).sum::<f64>() / t.len() as f64;
    }
    times.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    println!(
        "{grid} order {order:?} {solver:?}: median wall {:.1} ms, cpu {:.1} ms (wall runs {times:.1?}), mean T {check:.6}",
        times[times.len() / 2],
        cpu[cpu.len() / 2]
    );
    Ok(())
}

/// Time this thread has spent on a CPU (Linux), so runs on a shared machine compare fairly.
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}
