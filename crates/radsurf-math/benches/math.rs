//! Criterion benchmarks of the hot paths: posterior entropy over the numpy peer's mix and on
//! single regimes, the control-law integral of one robot, a bounded Voronoi cell, and the
//! full-partition step.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use radsurf_math::control::sensing;
use radsurf_math::grid::Grid;
use radsurf_math::partition::{partition_moments, Workspace};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::voronoi::{bounded_cell, Site};
use radsurf_math::{Point, Prior};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::hint::black_box;

/// The numpy peer's mix (Poisson counts by a normal approximation above mean 30, which does
/// not change the regimes the mix visits).
fn workload(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(1);
    let mut c = Vec::with_capacity(n);
    let mut l = Vec::with_capacity(n);
    for _ in 0..n {
        let lam = 10f64.powf(rng.random_range(-2.0..5.0));
        let mean = lam * rng.random_range(1.0..10.0);
        let k = if mean > 30.0 {
            let u: f64 = rng.random_range(1e-12..1.0);
            let v: f64 = rng.random_range(0.0..1.0);
            let z = (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos();
            (mean + mean.sqrt() * z).round().max(0.0)
        } else {
            // Knuth's method for small means.
            let limit = (-mean).exp();
            let mut k = 0.0;
            let mut p: f64 = rng.random_range(0.0..1.0);
            while p > limit {
                k += 1.0;
                p *= rng.random_range(0.0..1.0);
            }
            k
        };
        c.push(k);
        l.push(lam);
    }
    (c, l)
}

fn posterior(cr: &mut Criterion) {
    let prior = Prior::new(1.0, 10.0).unwrap();
    let (c, l) = workload(10_000);
    let mut out = vec![0.0; c.len()];
    let mut g = cr.benchmark_group("posterior");
    g.throughput(Throughput::Elements(c.len() as u64));
    g.bench_function("entropy_mix_10k", |b| {
        b.iter(|| prior.entropy_bits_batch(black_box(&c), black_box(&l), &mut out))
    });
    for (name, ci, li) in [
        ("closed_form", 5e4, 1e4),
        ("one_sided", 9.97e3, 1e3),
        ("two_sided", 50.0, 10.0),
        ("flat", 1.0, 0.1),
        ("piled_at_bound", 1e5, 10.0),
    ] {
        g.throughput(Throughput::Elements(1));
        g.bench_function(BenchmarkId::new("entropy", name), |b| {
            b.iter(|| prior.entropy_bits_unchecked(black_box(ci), black_box(li)))
        });
    }
    g.bench_function("summary_one_sided", |b| {
        b.iter(|| prior.summary(black_box(9.97e3), black_box(1e3)))
    });
    g.finish();
}

fn control(cr: &mut Criterion) {
    let grid = Grid::new(Point::origin(), 1.0, 100, 100).unwrap();
    let phi: Vec<f64> = (0..grid.len()).map(|k| 1.0 + (k % 7) as f64).collect();
    let region = ConvexPolygon::rectangle(Point::origin(), Point::new(100.0, 100.0)).unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    let sites: Vec<Site> = (0..8)
        .map(|i| Site {
            id: i,
            pos: Point::new(rng.random_range(0.0..100.0), rng.random_range(0.0..100.0)),
        })
        .collect();
    let perf = Performance::new(10.0).unwrap();
    let mut g = cr.benchmark_group("control");
    g.bench_function("voronoi_cell_8_robots", |b| {
        b.iter(|| bounded_cell(black_box(&region), sites[0], black_box(&sites)))
    });
    let cell = bounded_cell(&region, sites[0], &sites).unwrap();
    g.bench_function("sensing_integral_r10_1m_cells", |b| {
        b.iter(|| sensing(&grid, black_box(&phi), &cell, sites[0].pos, &perf))
    });
    g.finish();
}

fn partition(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("partition");
    g.sample_size(20);
    for (side, n) in [(512usize, 32usize), (1024, 32)] {
        let grid = Grid::new(Point::origin(), 1.0, side, side).unwrap();
        let phi: Vec<f64> = (0..grid.len())
            .map(|k| 1.0 + ((k * 7919) % 13) as f64)
            .collect();
        let mut rng = StdRng::seed_from_u64(5);
        let pts: Vec<Point> = (0..n)
            .map(|_| {
                Point::new(
                    rng.random_range(0.0..side as f64),
                    rng.random_range(0.0..side as f64),
                )
            })
            .collect();
        let mut ws = Workspace::default();
        g.bench_function(
            BenchmarkId::new("moments", format!("{side}x{side}_{n}")),
            |b| b.iter(|| partition_moments(&grid, black_box(&phi), black_box(&pts), &mut ws)),
        );
    }
    g.finish();
}

criterion_group!(benches, posterior, control, partition);
criterion_main!(benches);
