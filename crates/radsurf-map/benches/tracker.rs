//! The joint robot's map per record and per tick: a tracker over a 100 m square (1 m cells,
//! the default scenario's prior and detector) adding a four-robot survey's records, with one
//! step of its bounded work after every second record (the robots' tick), and the joint
//! solve of the same records (its first stage, the cells alone). What a daemon and the
//! lockstep simulator spend most on.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use radsurf_map::{JointConfig, Reconstruction, Record, Tracker, TrackerConfig};
use radsurf_math::grid::Grid;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::Point;

/// Four robots on lanes 10 m apart across the square, one record a second at 1 m/s, with
/// background counts and a 400 cps source's.
fn records(per_robot: u64) -> Vec<Record> {
    let source = Point::new(30.0, 70.0);
    let mut out = Vec::new();
    for s in 0..per_robot {
        for robot in 0..4u32 {
            let lane = (s / 100) as f64;
            let along = (s % 100) as f64;
            let y = 5.0 + 10.0 * (lane + 2.5 * f64::from(robot)) % 100.0;
            let (x0, x1) = if (s / 100) % 2 == 0 {
                (along, along + 1.0)
            } else {
                (100.0 - along, 99.0 - along)
            };
            let (p0, p1) = (Point::new(x0, y), Point::new(x1, y));
            let mean =
                2.0 + 400.0 * radsurf_math::exposure::segment_exposure(source, p0, p1, 1.0, 0.5);
            out.push(Record {
                origin: robot + 1,
                seq: s,
                t0: s as f64,
                t1: s as f64 + 1.0,
                p0: [x0, y],
                p1: [x1, y],
                counts: mean.round() as u64,
                chi: 1.0,
                standoff_m: 0.5,
                background_cps: 2.0,
            });
        }
    }
    out
}

fn square() -> (Grid, ConvexPolygon) {
    (
        Grid::new(Point::origin(), 1.0, 100, 100).unwrap(),
        ConvexPolygon::rectangle(Point::origin(), Point::new(100.0, 100.0)).unwrap(),
    )
}

fn config() -> TrackerConfig {
    TrackerConfig {
        joint: JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap(),
        detection_limit: 40.0,
        position_sd_m: 0.5,
        activity_rel_sd: 0.1,
        work_per_step: 50_000,
        change: None,
        memory_s: None,
        visit_m: 10.0,
    }
}

fn tracker(c: &mut Criterion) {
    let rs = records(300);
    let (grid, region) = square();
    let mut g = c.benchmark_group("tracker");
    g.sample_size(10);
    g.throughput(Throughput::Elements(rs.len() as u64));
    g.bench_function("add_1200_records_100m", |b| {
        b.iter(|| {
            let mut t = Tracker::new(grid, region.clone(), config()).unwrap();
            for r in &rs {
                t.add(r).unwrap();
            }
            t
        })
    });
    g.bench_function("add_and_step_1200_records_100m", |b| {
        b.iter(|| {
            let mut t = Tracker::new(grid, region.clone(), config()).unwrap();
            for (i, r) in rs.iter().enumerate() {
                t.add(r).unwrap();
                if i % 2 == 1 {
                    t.step();
                }
            }
            t
        })
    });
    g.bench_function("joint_solve_cells_1200_records_100m", |b| {
        b.iter(|| Reconstruction::solve(&rs, &grid, &region, &config().joint, 40.0).unwrap())
    });
    g.finish();
}

criterion_group!(benches, tracker);
criterion_main!(benches);
