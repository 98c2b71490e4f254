//! `marcha solve`: one eikonal solve from `.npy` to `.npy`, the scripting and benchmarking
//! face of the `fmm` crate.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use fmm::{Options, Order, Solver, Source};

/// Solve the eikonal equation `|grad T| F = 1` on a grid read from a NumPy file.
///
/// Reads the speed F (f64, C order, any dimension 1 to 6; F = 0 is impassable), propagates
/// from the sources and writes the arrival time T as a NumPy file. Prints `solve_ms <ms>` for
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
    /// Solver.
    #[arg(long, value_name = "NAME", default_value = "fmm")]
    pub solver: String,
    /// Cell size, the same on every axis.
    #[arg(long, value_name = "H", default_value_t = 1.0)]
    pub cell: f64,
    /// Where to write the arrival times T (`.npy`, f64).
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
    let speed =
        fmm::npy::read_npy_with_cell(&args.speed, &[args.cell]).context("reading the speed map")?;
    let opts = Options { order, solver };
    let start = Instant::now();
    let times = fmm::solve(&speed, &sources, &opts)
        .with_context(|| format!("solving on {}", args.speed.display()))?;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    // The speed map is no longer needed: free it before the output buffers grow.
    drop(speed);
    fmm::npy::write_npy(&args.out, &times).context("writing the arrival times")?;
    Ok(ms)
}
