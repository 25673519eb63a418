//! `radsurfd`: one robot's daemon. A tokio + zenoh shell around the sans-IO brain of
//! `radsurf-robot`, with the robot's simulated hardware from the scenario, a record journal
//! on disk, its own key pair and the operator's roster (everything it sends is signed, and
//! only what roster members signed changes it), and graceful shutdown on SIGINT or SIGTERM.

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
    /// This robot's secret key file (64 hex digits; `radsurf keys new` makes one).
    #[arg(long)]
    identity: PathBuf,
    /// The swarm's roster, signed by the operator (`radsurf keys roster` makes one).
    #[arg(long)]
    roster: PathBuf,
    /// Messages and operator commands older than this are refused as stale, wall seconds.
    #[arg(long, default_value_t = 300.0)]
    max_age_s: f64,
    /// Messages and plans from further in the future than this are refused, wall seconds.
    #[arg(long, default_value_t = 30.0)]
    max_skew_s: f64,
    /// Shared epoch of simulated time, Unix seconds (default: now).
    #[arg(long)]
    epoch: Option<f64>,
}

fn main() -> Result<()> {
    radsurfd::quiet_error_backtraces();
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
    let identity = radsurf_proto::trust::Identity::from_hex(
        &std::fs::read_to_string(&args.identity)
            .with_context(|| format!("cannot read identity {}", args.identity.display()))?,
    )
    .with_context(|| format!("identity {}", args.identity.display()))?;
    let roster = radsurf_proto::trust::SignedRoster::from_toml(
        &std::fs::read_to_string(&args.roster)
            .with_context(|| format!("cannot read roster {}", args.roster.display()))?,
    )
    .with_context(|| format!("roster {}", args.roster.display()))?;
    let epoch = args.epoch.unwrap_or_else(radsurfd::clock::unix_now);
    let config = daemon::Config {
        robot: args.robot,
        scenario,
        swarm: args.swarm,
        zenoh_config: args.zenoh_config,
        listen: args.listen,
        connect: args.connect,
        data_dir: args.data_dir,
        identity,
        roster,
        max_age_wall_s: args.max_age_s,
        max_skew_wall_s: args.max_skew_s,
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
