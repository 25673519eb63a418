//! Records merged per second with `range_m = 10` and 1 m cells, and a refresh of the
//! entropies they touched.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use radsurf_map::{Map, MapConfig, Record};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::{Point, Prior};

fn config() -> MapConfig {
    MapConfig {
        region: ConvexPolygon::rectangle(Point::origin(), Point::new(400.0, 400.0)).unwrap(),
        cell_size: 1.0,
        prior: Prior::new(1.0, 1000.0).unwrap(),
        performance: Performance::new(10.0).unwrap(),
        target_bits: 3.0,
    }
}

/// A lawnmower track at 1 m/s, one record per second.
fn records(n: u64) -> Vec<Record> {
    (0..n)
        .map(|s| {
            let lane = (s / 300) as f64;
            let along = (s % 300) as f64;
            let y = 20.0 + 15.0 * lane;
            let (x0, x1) = if lane as u64 % 2 == 0 {
                (50.0 + along, 51.0 + along)
            } else {
                (350.0 - along, 349.0 - along)
            };
            Record {
                origin: 1,
                seq: s,
                t0: s as f64,
                t1: s as f64 + 1.0,
                p0: [x0, y],
                p1: [x1, y],
                counts: 3 + s % 7,
                chi: 1.0,
                standoff_m: 0.5,
                background_cps: 2.0,
            }
        })
        .collect()
}

fn merge(c: &mut Criterion) {
    let rs = records(2000);
    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    g.throughput(Throughput::Elements(rs.len() as u64));
    g.bench_function("merge_2000_records_r10", |b| {
        b.iter(|| {
            let mut m = Map::new(config()).unwrap();
            m.merge_all(&rs);
            m
        })
    });
    g.bench_function("merge_and_refresh_2000_records_r10", |b| {
        b.iter(|| {
            let mut m = Map::new(config()).unwrap();
            m.merge_all(&rs);
            m.stats()
        })
    });
    g.finish();
}

criterion_group!(benches, merge);
criterion_main!(benches);
