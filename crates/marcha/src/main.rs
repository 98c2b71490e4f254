//! `marcha`: the one user-facing binary. Each subcommand lives in `cmd/<name>.rs`, parses its
//! own arguments and calls into the library crates; this file only dispatches.

#![warn(missing_docs)]

mod cmd;
mod huge_pages;

use std::num::NonZeroUsize;

use anyhow::Context as _;
use clap::{Parser, Subcommand};

/// Teach a robot arm by hand, then have it replay, generalise and improve what it was shown.
///
/// Marcha implements "Kinesthetic Teaching via Fast Marching Square" (FM Learning): the
/// demonstrations you record bend the FM² velocity map, and gradient descent on the second
/// wave gives a smooth path that reaches the goal from any start.
///
/// Start with `marcha pendant`: it runs the teach pendant against a simulated arm inside the
/// same process, with no hardware and no root.
#[derive(Debug, Parser)]
#[command(
    name = "marcha",
    version,
    propagate_version = true,
    max_term_width = 100
)]
struct Cli {
    /// Threads for learning and the waves (default: every core, or `RAYON_NUM_THREADS`; the
    /// pendant leaves one core to the arm's control loop and simulator).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<NonZeroUsize>,
    #[command(subcommand)]
    command: Command,
}

/// Sizes the pool the fmm and planner crates share their work over, when there is a size to
/// set: `threads` when given, else one core less than all for the pendant (unless
/// `RAYON_NUM_THREADS` says otherwise). Every other command keeps rayon's default
/// (`RAYON_NUM_THREADS`, or every core), made on first use: `marcha sim` starts no idle
/// workers beside its real-time loop.
fn start_pool(threads: Option<NonZeroUsize>, command: &Command) -> anyhow::Result<()> {
    let n = match threads {
        Some(n) => n.get(),
        None if matches!(command, Command::Pendant(_))
            && std::env::var_os("RAYON_NUM_THREADS").is_none() =>
        {
            std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1).max(1))
        }
        None => return Ok(()),
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(|i| format!("marcha-work-{i}"))
        .build_global()
        .context("starting the worker threads (--threads)")
}

#[derive(Debug, Subcommand)]
enum Command {
    Pendant(cmd::pendant::Args),
    Sim(cmd::sim::Args),
    Learn(cmd::learn::Args),
    Plan(cmd::plan::Args),
    Replay(cmd::replay::Args),
    Solve(cmd::solve::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Command::Learn(_) | Command::Plan(_) | Command::Solve(_)
    ) {
        huge_pages::restart_with_huge_pages();
    }
    let result = start_pool(cli.threads, &cli.command).and_then(|()| match cli.command {
        Command::Pendant(args) => cmd::pendant::run(args),
        Command::Sim(args) => cmd::sim::run(args),
        Command::Learn(args) => cmd::learn::run(args),
        Command::Plan(args) => cmd::plan::run(args),
        Command::Replay(args) => cmd::replay::run(args),
        Command::Solve(args) => cmd::solve::run(args),
    });
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            // Each cause once: many errors already quote their source's text.
            let message = fileio::join_causes(err.chain().map(|e| e.to_string()));
            eprintln!("marcha: error: {message}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    #[test]
    fn cli_is_well_formed() {
        Cli::command().debug_assert();
    }

    #[test]
    fn help_lists_every_subcommand() {
        let help = Cli::command().render_long_help().to_string();
        for sub in ["pendant", "sim", "learn", "plan", "replay", "solve"] {
            assert!(
                help.contains(sub),
                "`marcha --help` does not list {sub}:\n{help}"
            );
        }
    }
}
