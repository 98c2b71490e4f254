//! `marcha solve`: one eikonal solve from `.npy` to `.npy`, the scripting and benchmarking
//! face of the `fmm` crate.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use fmm::{Options, Order, Solver, Source};

/// Solve the eikonal equation `|grad T| F = 1` on a grid read from a NumPy file.
///
/// Reads the speed F (f64, C order, any dimension 1 to 8; F = 0 is impassable), propagates
/// from the sources and writes the arrival time T as a NumPy file. The file's length must
/// be what its header says. T is written under a temporary name and renamed into place; it
/// is never written over the speed map, nor over anything but a regular file. Prints `solve_ms <ms>` for
/// the solve alone, for scripts and benchmarks.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Speed map F as a `.npy` file of f64 in C order.
    #[arg(long, value_name = "SPEED.npy")]
    pub speed: PathBuf,
    /// A source cell, as comma-separated indices (`I,J[,K...]`). Repeat for several.
    #[arg(long, value_name = "I,J[,K...]", required = true)]
    pub source: Vec<String>,
    /// Order of the upwind finite differences.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub order: u8,
    /// Solver: `auto` (the default: `blocks` at first order from 2 axes up, `sweep`
    /// otherwise, the fastest on the learned maps in tests/bench/), `blocks`, `sweep`, `untidy` or `fmm`. At
    /// first order all of them give Fast Marching's times within `1e-12 max(|T|, 1)` per
    /// cell (`fmm::Solver`). Fast Marching is the reference.
    #[arg(long, value_name = "NAME", default_value = "auto")]
    pub solver: String,
    /// Cell size, the same on every axis.
    #[arg(long, value_name = "H", default_value_t = 1.0)]
    pub cell: f64,
    /// Where to write the arrival times T (`.npy`, f64); its folder must exist.
    #[arg(long, value_name = "T.npy")]
    pub out: PathBuf,
}

/// Reads the speed map, solves, writes T and prints `solve_ms <ms>` (the solve alone).
pub fn run(args: Args) -> anyhow::Result<()> {
    let ms = solve_files(&args)?;
    println!("solve_ms {ms:.3}");
    Ok(())
}

/// Parses `I,J[,K...]` into cell indices, naming the argument at fault.
fn parse_source(text: &str) -> anyhow::Result<Source> {
    let cell = text
        .split(',')
        .map(|part| {
            part.trim().parse::<usize>().with_context(|| {
                format!("--source `{text}`: `{part}` is not a cell index (a whole number >= 0)")
            })
        })
        .collect::<anyhow::Result<Vec<usize>>>()?;
    Ok(Source::at(&cell))
}

/// Reads, solves, writes; returns the milliseconds spent in the solve alone.
fn solve_files(args: &Args) -> anyhow::Result<f64> {
    let order = match args.order {
        1 => Order::First,
        2 => Order::Second,
        other => bail!("--order {other}: expected 1 or 2"),
    };
    let solver: Solver = args.solver.parse().context("--solver")?;
    if !(args.cell.is_finite() && args.cell > 0.0) {
        bail!(
            "--cell {}: the cell size must be finite and positive",
            args.cell
        );
    }
    let sources = args
        .source
        .iter()
        .map(|s| parse_source(s))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let speed = fmm::npy::read_npy_with_cell(&args.speed, &[args.cell])?;
    // Checked before the solve, so a bad --out costs nothing; checked again at the rename.
    let mut out = fileio::OutputSet::new(fileio::FileId::of_path(&args.speed));
    out.check(&args.out)?;
    let opts = Options { order, solver };
    let start = Instant::now();
    let times = fmm::solve(&speed, &sources, &opts)
        .with_context(|| format!("solving on {}", args.speed.display()))?;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    all_infinite(&speed, &times, sources.len())
        .map_or(Ok(()), |smallest| {
            Err(anyhow::anyhow!(
                "{}: every cell but the sources has T = inf: the speeds (the smallest above 0 is {}) are too small for arrival times in f64",
                args.speed.display(),
                fileio::Num(smallest)
            ))
        })?;
    // The speed map is no longer needed: free it before the output buffers grow.
    drop(speed);
    out.write(&args.out, |w| fmm::npy::write_npy_to(w, &times))?;
    out.commit()?;
    Ok(ms)
}

/// When every passable cell but the sources got T = inf (speeds so small that 1/F
/// overflows, say), the smallest positive speed; `None` when some cell was reached or there
/// is no cell to reach.
fn all_infinite(speed: &fmm::Grid<f64>, times: &fmm::Grid<f64>, sources: usize) -> Option<f64> {
    let passable = speed.data().iter().filter(|&&f| f > 0.0).count();
    let reached = speed
        .data()
        .iter()
        .zip(times.data())
        .filter(|(f, t)| **f > 0.0 && t.is_finite())
        .count();
    (passable > sources && reached <= sources).then(|| {
        speed
            .data()
            .iter()
            .copied()
            .filter(|&f| f > 0.0)
            .fold(f64::INFINITY, f64::min)
    })
}
