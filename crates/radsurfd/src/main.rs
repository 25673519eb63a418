//! `radsurfd`: one robot's daemon. A tokio + zenoh shell around the sans-IO brain of
//! `radsurf-robot`, with the robot's simulated hardware from the scenario, a record journal
//! on disk, signed operator commands, and graceful shutdown on SIGINT or SIGTERM.

use radsurfd::daemon;

use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use tokio_util::sync::CancellationToken;

/// One radsurf robot.
#[derive(Debug, Parser)]
#[command(name = "radsurfd", version, about)]
struct Args {
    /// This robot's id (one of the scenario's, or beyond them with --robots).
    #[arg(long)]
    robot: u32,
    /// Scenario file (default: the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Number of robots of the swarm (as `radsurf sim --robots`).
    #[arg(long)]
    robots: Option<usize>,
    /// Swarm name: the key expression prefix `radsurf/<swarm>/`.
    #[arg(long, default_value = "local")]
    swarm: String,
    /// A Zenoh configuration file (JSON5); overrides --listen and --connect.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Endpoint to listen on.
    #[arg(long, default_value = "tcp/127.0.0.1:0")]
    listen: String,
    /// Endpoints to connect to.
    #[arg(long)]
    connect: Vec<String>,
    /// Where the record journal lives.
    #[arg(long, default_value = "radsurfd-data")]
    data_dir: PathBuf,
    /// The swarm key file (64 hex digits); commands are refused without one.
    #[arg(long)]
    key: Option<PathBuf>,
    /// Shared epoch of simulated time, Unix seconds (default: now).
    #[arg(long)]
    epoch: Option<f64>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let mut scenario = match &args.scenario {
        None => radsurf_sim::Scenario::default_scenario(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            radsurf_sim::Scenario::from_toml(&text)
                .with_context(|| format!("invalid scenario {}", p.display()))?
        }
    };
    if let Some(n) = args.robots {
        scenario = scenario.with_robot_count(n)?;
    }
    let key = match &args.key {
        Some(p) => Some(radsurf_proto::signing::SwarmKey::from_hex(
            &std::fs::read_to_string(p)
                .with_context(|| format!("cannot read key {}", p.display()))?,
        )?),
        None => None,
    };
    let epoch = args.epoch.unwrap_or_else(radsurfd::clock::unix_now);
    let config = daemon::Config {
        robot: args.robot,
        scenario,
        swarm: args.swarm,
        zenoh_config: args.zenoh_config,
        listen: args.listen,
        connect: args.connect,
        data_dir: args.data_dir,
        key,
        epoch,
    };
    // Zenoh needs the multi-thread runtime; two workers are plenty for one robot.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let shutdown = CancellationToken::new();
        let s = shutdown.clone();
        tokio::spawn(async move {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .expect("SIGTERM handler");
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            tracing::info!("shutdown requested");
            s.cancel();
        });
        daemon::run(config, shutdown).await
    })
}
