//! `radsurf`: the operator and developer command line.

mod lockstep;
mod map_cmd;
mod math_cmd;
mod scenario_cmd;
mod sim_cmd;
mod survey;
mod swarm_cmd;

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
    /// A local swarm: one daemon process per robot.
    #[command(subcommand)]
    Swarm(SwarmCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Run a scenario's robots in one process on a virtual clock (deterministic).
    Sim(sim_cmd::SimArgs),
    /// Survey a scenario into a map, and benchmark merging.
    #[command(subcommand)]
    Map(map_cmd::MapCommand),
    /// Validate scenario files and show the embedded default.
    #[command(subcommand)]
    Scenario(scenario_cmd::ScenarioCommand),
}

#[derive(Debug, Subcommand)]
enum SwarmCommand {
    /// Start one radsurfd per robot on loopback, watch to a finished map, stop them, write the map.
    Run(swarm_cmd::RunArgs),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Every strategy on every shipped scenario: a Markdown table and fraction-at-target plots.
    Strategies(sim_cmd::StrategiesArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Math(cmd) => math_cmd::run(cmd),
        Command::Scenario(cmd) => scenario_cmd::run(cmd),
        Command::Map(cmd) => map_cmd::run(cmd),
        Command::Sim(a) => sim_cmd::run(a),
        Command::Bench(BenchCommand::Strategies(a)) => sim_cmd::strategies(a),
        Command::Swarm(SwarmCommand::Run(a)) => swarm_cmd::run(a),
    }
}
