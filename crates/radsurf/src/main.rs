//! `radsurf`: the operator and developer command line.

mod dashboard;
mod gis_cmd;
mod keys_cmd;
mod listen;
mod map_cmd;
mod math_cmd;
mod operator;
mod scenario_cmd;
mod sim_cmd;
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
    /// Serve the live picture of the running swarm to a browser, and its commands (with the
    /// token it prints; without it the page is read-only).
    Dashboard(dashboard::DashboardArgs),
    /// A table of the running swarm's robots.
    Status {
        #[command(flatten)]
        dir: operator::SwarmDir,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The status table, live.
    Watch {
        #[command(flatten)]
        dir: operator::SwarmDir,
        /// Stop after this many refreshes (default: until interrupted).
        #[arg(long)]
        updates: Option<u64>,
    },
    /// Send the running swarm a signed command and wait for the robots to adopt it.
    Retask {
        #[command(flatten)]
        dir: operator::SwarmDir,
        #[command(flatten)]
        wait: operator::RetaskWait,
        #[command(subcommand)]
        command: operator::Retask,
    },
    /// Fetch the merged map from a live robot and write its PNGs and JSON.
    Snapshot {
        #[command(flatten)]
        dir: operator::SwarmDir,
        /// Output directory.
        #[arg(long)]
        out: std::path::PathBuf,
        /// Also solve the joint (model-driven) map of the records and write its layers (always
        /// when the swarm maps with the joint model, the default).
        #[arg(long)]
        joint: bool,
    },
    /// Key pairs and rosters: enrol robots by hand.
    #[command(subcommand)]
    Keys(keys_cmd::KeysCommand),
    /// Run a scenario's robots in one process on a virtual clock (deterministic).
    Sim(sim_cmd::SimArgs),
    /// Survey a scenario into a map, and benchmark merging.
    #[command(subcommand)]
    Map(map_cmd::MapCommand),
    /// Files for other tools: GeoTIFF, GeoJSON and N42 of a run's records.
    #[command(subcommand)]
    Export(gis_cmd::ExportCommand),
    /// Read measurements from other tools' files into a map.
    #[command(subcommand)]
    Import(gis_cmd::ImportCommand),
    /// Validate scenario files and show the embedded default.
    #[command(subcommand)]
    Scenario(scenario_cmd::ScenarioCommand),
}

#[derive(Debug, Subcommand)]
enum SwarmCommand {
    /// Start one radsurfd per robot on loopback, watch to a finished map, stop them, write the map.
    Run(swarm_cmd::RunArgs),
    /// Start the daemons and leave them running (stop them with `swarm down`).
    Up(swarm_cmd::RunArgs),
    /// Stop the daemons that `swarm up` started.
    Down {
        /// The swarm's state directory.
        #[arg(long, default_value = "out/swarm/swarm")]
        swarm_dir: std::path::PathBuf,
    },
    /// Restart one robot's daemon of a `swarm up` swarm (it resumes from its journal; `swarm
    /// down` stops the new process).
    Restart {
        /// The swarm's state directory.
        #[arg(long, default_value = "out/swarm/swarm")]
        swarm_dir: std::path::PathBuf,
        /// The robot's id.
        #[arg(long)]
        robot: u32,
    },
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Every strategy on every shipped scenario: a Markdown table and fraction-at-target plots.
    Strategies(sim_cmd::StrategiesArgs),
    /// Lockstep speed on one thread: the default scenario, and a 1 km square with 64 robots.
    Speed(sim_cmd::SpeedArgs),
}

fn main() -> Result<()> {
    radsurfd::quiet_error_backtraces();
    let cli = Cli::parse();
    match cli.command {
        Command::Math(cmd) => math_cmd::run(cmd),
        Command::Keys(cmd) => keys_cmd::run(cmd),
        Command::Scenario(cmd) => scenario_cmd::run(cmd),
        Command::Map(cmd) => map_cmd::run(cmd),
        Command::Export(cmd) => gis_cmd::export(cmd),
        Command::Import(cmd) => gis_cmd::import(cmd),
        Command::Sim(a) => sim_cmd::run(a),
        Command::Bench(BenchCommand::Strategies(a)) => sim_cmd::strategies(a),
        Command::Bench(BenchCommand::Speed(a)) => sim_cmd::speed(a),
        Command::Swarm(SwarmCommand::Run(a)) => swarm_cmd::run(a),
        Command::Swarm(SwarmCommand::Up(a)) => swarm_cmd::up(a),
        Command::Swarm(SwarmCommand::Down { swarm_dir }) => swarm_cmd::down(&swarm_dir),
        Command::Swarm(SwarmCommand::Restart { swarm_dir, robot }) => {
            swarm_cmd::restart(&swarm_dir, robot)
        }
        Command::Dashboard(a) => dashboard::run(a),
        Command::Status { dir, json } => operator::status(dir, json),
        Command::Watch { dir, updates } => operator::watch(dir, updates),
        Command::Retask { dir, wait, command } => operator::retask(dir, wait, command),
        Command::Snapshot { dir, out, joint } => operator::snapshot(dir, out, joint),
    }
}
