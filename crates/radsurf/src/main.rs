//! `radsurf`: the operator and developer command line.

mod math_cmd;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// radsurf: radiation mapping with a team of mobile robots by information surfing.
#[derive(Debug, Parser)]
#[command(name = "radsurf", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect and benchmark the mathematics.
    #[command(subcommand)]
    Math(math_cmd::MathCommand),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Math(cmd) => math_cmd::run(cmd),
    }
}
