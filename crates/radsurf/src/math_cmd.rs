//! `radsurf math ...`: the posterior, its throughput, and the partition benchmark.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use radsurf_math::grid::Grid;
use radsurf_math::partition::{partition_moments, Workspace};
use radsurf_math::{Point, Prior};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Poisson};
use std::hint::black_box;
use std::time::Instant;

/// Subcommands of `radsurf math`.
#[derive(Debug, Subcommand)]
pub enum MathCommand {
    /// Entropy, mean, standard deviation, credible interval and information of one cell.
    Posterior(PosteriorArgs),
    /// Entropy evaluations per second on one thread over the numpy peer's benchmark mix.
    Throughput(ThroughputArgs),
    /// Median time of one full-partition step (masses and centroids of all Voronoi cells).
    PartitionBench(PartitionArgs),
}

/// Arguments of `radsurf math posterior`.
#[derive(Debug, Args)]
pub struct PosteriorArgs {
    /// Attributed counts `c >= 0` (real).
    #[arg(long)]
    counts: f64,
    /// Exposure `lambda >= 0`.
    #[arg(long)]
    exposure: f64,
    /// Lower bound of the prior.
    #[arg(long, default_value_t = 1.0)]
    alpha_min: f64,
    /// Upper bound of the prior.
    #[arg(long, default_value_t = 1000.0)]
    alpha_max: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Arguments of `radsurf math throughput`.
#[derive(Debug, Args)]
pub struct ThroughputArgs {
    /// Cells in the workload.
    #[arg(long, default_value_t = 1_000_000)]
    cells: usize,
    /// Timed passes over the workload; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Seed of the workload.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Arguments of `radsurf math partition-bench`.
#[derive(Debug, Args)]
pub struct PartitionArgs {
    /// Grid side `L` (the grid is `L x L` unit cells).
    #[arg(long, default_value_t = 1024)]
    grid: usize,
    /// Number of robots.
    #[arg(long, default_value_t = 32)]
    robots: usize,
    /// Timed steps; the median is reported.
    #[arg(long, default_value_t = 31)]
    steps: usize,
    /// Seed of the density and the positions.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs a `radsurf math` subcommand.
pub fn run(cmd: MathCommand) -> Result<()> {
    match cmd {
        MathCommand::Posterior(a) => posterior(a),
        MathCommand::Throughput(a) => throughput(a),
        MathCommand::PartitionBench(a) => partition_bench(a),
    }
}

fn posterior(a: PosteriorArgs) -> Result<()> {
    let prior = Prior::new(a.alpha_min, a.alpha_max).context("invalid prior")?;
    let s = prior
        .summary(a.counts, a.exposure)
        .context("invalid posterior input")?;
    if a.json {
        let v = serde_json::json!({
            "counts": a.counts,
            "exposure": a.exposure,
            "alpha_min": a.alpha_min,
            "alpha_max": a.alpha_max,
            "entropy_bits": s.entropy_bits,
            "mean": s.mean,
            "std": s.std,
            "ci95_low": s.ci95_low,
            "ci95_high": s.ci95_high,
            "mutual_information_bits": s.mutual_information_bits,
        });
        println!("{v}");
    } else {
        println!(
            "activity {:.6} ± {:.6} (95% in [{:.6}, {:.6}]), entropy {:.6} bits, information {:.6} bits of {:.6}",
            s.mean,
            s.std,
            s.ci95_low,
            s.ci95_high,
            s.entropy_bits,
            s.mutual_information_bits,
            prior.max_entropy_bits()
        );
    }
    Ok(())
}

/// The numpy peer's `workload()`: exposure log-uniform in [1e-2, 1e5], activity uniform in
/// [1, 10], Poisson counts; the prior is [1, 10].
pub fn workload(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut c = Vec::with_capacity(n);
    let mut lam = Vec::with_capacity(n);
    for _ in 0..n {
        let l = 10f64.powf(rng.random_range(-2.0..5.0));
        let alpha: f64 = rng.random_range(1.0..10.0);
        let k = Poisson::new(l * alpha)
            .map(|p| p.sample(&mut rng))
            .unwrap_or(0.0);
        c.push(k);
        lam.push(l);
    }
    (c, lam)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn throughput(a: ThroughputArgs) -> Result<()> {
    anyhow::ensure!(
        a.cells > 0 && a.repeats > 0,
        "--cells and --repeats must be positive"
    );
    let prior = Prior::new(1.0, 10.0)?;
    let (c, lam) = workload(a.cells, a.seed);
    let mut rates = Vec::with_capacity(a.repeats);
    let mut checksum = 0.0;
    let mut out = vec![0.0; a.cells];
    for _ in 0..a.repeats {
        let t = Instant::now();
        prior.entropy_bits_batch(black_box(&c), black_box(&lam), &mut out);
        let dt = t.elapsed().as_secs_f64();
        checksum = black_box(&out).iter().sum::<f64>();
        rates.push(a.cells as f64 / dt);
    }
    let rate = median(rates);
    if a.json {
        println!(
            "{}",
            serde_json::json!({ "evals_per_sec": rate, "cells": a.cells, "mean_entropy_bits": checksum / a.cells as f64 })
        );
    } else {
        println!(
            "{rate:.0} evals/s  radsurf, one thread, {} cells (median of {})",
            a.cells, a.repeats
        );
    }
    Ok(())
}

/// A smooth random density: a floor plus a few Gaussian bumps.
fn smooth_density(grid: &Grid, rng: &mut StdRng) -> Vec<f64> {
    let side = grid.nx() as f64 * grid.cell();
    let bumps: Vec<(f64, f64, f64, f64)> = (0..8)
        .map(|_| {
            let s = side * rng.random_range(0.05..0.2);
            (
                rng.random_range(0.0..side),
                rng.random_range(0.0..side),
                1.0 / (2.0 * s * s),
                rng.random_range(0.5..2.0),
            )
        })
        .collect();
    let mut v = vec![0.0; grid.len()];
    for j in 0..grid.ny() {
        let y = grid.center_y(j);
        for i in 0..grid.nx() {
            let x = grid.center_x(i);
            v[j * grid.nx() + i] = 0.01
                + bumps
                    .iter()
                    .map(|&(bx, by, k, w)| w * (-k * ((x - bx).powi(2) + (y - by).powi(2))).exp())
                    .sum::<f64>();
        }
    }
    v
}

fn partition_bench(a: PartitionArgs) -> Result<()> {
    anyhow::ensure!(
        a.grid > 0 && a.robots > 0 && a.steps > 0,
        "--grid, --robots and --steps must be positive"
    );
    let grid = Grid::new(Point::origin(), 1.0, a.grid, a.grid)?;
    let mut rng = StdRng::seed_from_u64(a.seed);
    let phi = smooth_density(&grid, &mut rng);
    let side = a.grid as f64;
    let mut ws = Workspace::default();
    let mut times = Vec::with_capacity(a.steps);
    let mut check = 0.0;
    for _ in 0..a.steps {
        let sites: Vec<Point> = (0..a.robots)
            .map(|_| Point::new(rng.random_range(0.0..side), rng.random_range(0.0..side)))
            .collect();
        let t = Instant::now();
        let cells = partition_moments(&grid, black_box(&phi), black_box(&sites), &mut ws);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        check += cells.iter().map(|c| c.mass).sum::<f64>();
    }
    let ms = median(times);
    if a.json {
        println!(
            "{}",
            serde_json::json!({ "ms_per_step": ms, "grid": a.grid, "robots": a.robots, "steps": a.steps, "total_mass": check / a.steps as f64 })
        );
    } else {
        println!(
            "{ms:.3} ms per step  radsurf, one thread, {0}x{0} grid, {1} robots (median of {2})",
            a.grid, a.robots, a.steps
        );
    }
    Ok(())
}
