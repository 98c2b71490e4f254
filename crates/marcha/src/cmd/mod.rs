//! One module per subcommand, each with its `Args` (the `--help` text lives on the fields)
//! and a `run` that returns `anyhow::Result`.

pub mod builtin;
pub mod learn;
pub mod pendant;
pub mod plan;
pub mod replay;
pub mod sim;
pub mod solve;
