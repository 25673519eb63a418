//! Tests of the map's merge semantics.

use crate::map::{Map, MapConfig, Merged};
use crate::record::Record;
use proptest::prelude::*;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::{Point, Prior};

pub(crate) fn config(side: f64) -> MapConfig {
    MapConfig {
        region: ConvexPolygon::rectangle(Point::origin(), Point::new(side, side)).unwrap(),
        cell_size: 1.0,
        prior: Prior::new(1.0, 1000.0).unwrap(),
        performance: Performance::new(10.0).unwrap(),
        target_bits: 3.0,
    }
}

pub(crate) fn track(
    origin: u32,
    n: u64,
    start: (f64, f64),
    counts: impl Fn(u64) -> u64,
) -> Vec<Record> {
    (0..n)
        .map(|s| {
            let x = start.0 + s as f64 * 0.7;
            Record {
                origin,
                seq: s,
                t0: s as f64,
                t1: s as f64 + 1.0,
                p0: [x, start.1],
                p1: [x + 0.7, start.1 + 0.1],
                counts: counts(s),
                chi: 1.0,
                standoff_m: 0.5,
                background_cps: 2.0,
            }
        })
        .collect()
}

#[test]
fn merge_is_idempotent_and_counts_new_records() {
    let mut m = Map::new(config(60.0)).unwrap();
    let rs = track(1, 20, (5.0, 20.0), |s| 3 + s % 5);
    assert_eq!(m.merge(&rs[0]).unwrap(), Merged::New);
    assert_eq!(m.merge(&rs[0]).unwrap(), Merged::Duplicate);
    let (added, errs) = m.merge_all(&rs);
    assert_eq!((added, errs.len()), (19, 0));
    assert_eq!(m.len(), 20);
    assert_eq!(m.version_vector()[&1], 20);
    let bad = Record { t1: -1.0, ..rs[3] };
    let before = m.cells_digest();
    assert!(m.merge(&Record { seq: 99, ..bad }).is_err());
    assert_eq!(m.cells_digest(), before, "a refused record changes nothing");
}

#[test]
fn exposure_and_counts_land_near_the_track() {
    let mut m = Map::new(config(60.0)).unwrap();
    m.merge_all(&track(1, 10, (10.0, 30.0), |_| 50));
    let s = m.stats();
    assert!(s.at_target < s.region_cells);
    assert!(s.mean_entropy_bits < Prior::new(1.0, 1000.0).unwrap().max_entropy_bits());
    let on = m.cell(12, 30).unwrap();
    let far = m.cell(50, 50).unwrap();
    assert!(on.exposure > 0.0 && on.counts > 0.0 && on.entropy_bits < far.entropy_bits);
    assert_eq!(far.exposure, 0.0);
    assert!(m.cell(100, 0).is_none());
}

#[test]
fn conflicting_records_resolve_the_same_way_in_any_order() {
    let a = track(1, 1, (10.0, 10.0), |_| 5)[0];
    let b = Record { counts: 9, ..a };
    let mut m1 = Map::new(config(40.0)).unwrap();
    let mut m2 = Map::new(config(40.0)).unwrap();
    m1.merge(&a).unwrap();
    m1.merge(&b).unwrap();
    m2.merge(&b).unwrap();
    m2.merge(&a).unwrap();
    assert_eq!(m1.digest(), m2.digest());
    assert_eq!(m1.cells_digest(), m2.cells_digest());
}

#[test]
fn version_vector_and_missing_ranges() {
    let mut m = Map::new(config(40.0)).unwrap();
    let rs = track(3, 10, (5.0, 5.0), |_| 1);
    for r in rs.iter().filter(|r| ![2, 3, 7].contains(&r.seq)) {
        m.merge(r).unwrap();
    }
    assert_eq!(m.version_vector()[&3], 2);
    assert_eq!(m.missing(3, 10), vec![(2, 4), (7, 8)]);
    assert_eq!(m.missing(3, 12), vec![(2, 4), (7, 8), (10, 12)]);
    assert_eq!(
        m.range(3, 4, 7).map(|r| r.seq).collect::<Vec<_>>(),
        vec![4, 5, 6]
    );
    assert_eq!(m.missing(9, 2), vec![(0, 2)]);
}

#[test]
fn memory_follows_the_area_measured() {
    // A 1 km square region; one short track touches a handful of tiles only.
    let mut m = Map::new(config(1000.0)).unwrap();
    m.merge_all(&track(1, 100, (100.0, 500.0), |_| 2));
    let s = m.stats();
    assert_eq!(s.region_cells, 1_000_000);
    assert!(s.tiles <= 12, "{} tiles for a 70 m track", s.tiles);
    assert!(m.tile_bytes() < 400_000);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn merge_order_and_duplication_do_not_matter(
        seed in 0u64..1000,
        order in prop::collection::vec(0usize..60, 60..150),
    ) {
        let mut rs = track(1, 30, (5.0, 10.0 + (seed % 20) as f64), |s| (s * 7 + seed) % 40);
        rs.extend(track(2, 30, (8.0, 30.0), |s| (s * 3 + seed) % 11));
        let mut a = Map::new(config(50.0)).unwrap();
        a.merge_all(&rs);
        let mut b = Map::new(config(50.0)).unwrap();
        // Any order, with repeats, then everything once more so that b holds all records.
        for &i in &order {
            b.merge(&rs[i % rs.len()]).unwrap();
        }
        for r in rs.iter().rev() {
            b.merge(r).unwrap();
        }
        prop_assert_eq!(a.digest(), b.digest());
        prop_assert_eq!(a.cells_digest(), b.cells_digest());
        prop_assert_eq!(a.stats(), b.stats());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Refreshing some windows between merges (as a robot does around itself), sharing
    /// footprints with another map, and checking completion lazily change nothing: the
    /// statistics, cells and completion equal those of a map refreshed only at the end.
    #[test]
    fn partial_refreshes_and_shared_footprints_change_nothing(
        seed in 0u64..1000,
        windows in prop::collection::vec((0usize..50, 0usize..50, 1usize..40), 0..40),
    ) {
        let mut rs = track(1, 30, (5.0, 10.0 + (seed % 20) as f64), |s| (s * 7 + seed) % 40);
        rs.extend(track(2, 30, (8.0, 30.0), |s| (s * 3 + seed) % 11));
        let mut plain = Map::new(config(50.0)).unwrap();
        plain.merge_all(&rs);
        let cache = crate::FootprintCache::new(8);
        let mut other = Map::new(config(50.0)).unwrap();
        other.share_footprints(cache.clone());
        let mut lazy = Map::new(config(50.0)).unwrap();
        lazy.share_footprints(cache.clone());
        for (k, r) in rs.iter().enumerate() {
            other.merge(r).unwrap();
            lazy.merge(r).unwrap();
            if let Some(&(i, j, w)) = windows.get(k) {
                lazy.refresh_window(i..(i + w).min(50), j..(j + w).min(50));
                prop_assert!(!lazy.complete());
            }
        }
        let (hits, _) = cache.counts();
        prop_assert!(hits > 0, "the second map reuses the first one's footprints");
        prop_assert_eq!(plain.cells_digest(), lazy.cells_digest());
        prop_assert_eq!(plain.cells_digest(), other.cells_digest());
        prop_assert_eq!(plain.stats(), lazy.stats());
        prop_assert_eq!(plain.stats(), lazy.stats_as_refreshed());
        for j in 0..50 {
            for i in 0..50 {
                prop_assert_eq!(plain.cell(i, j), lazy.cell(i, j));
            }
        }
    }
}

#[test]
fn completion_is_noticed_without_a_refresh_in_between() {
    // A tiny region finished by a record that sits on it: `complete` must notice even though
    // nothing refreshed the map since the merge.
    let mut m = Map::new(config(2.0)).unwrap();
    // Parked over the middle for 200 s, background counts only.
    let r = Record {
        t1: 200.0,
        p0: [1.0, 1.0],
        p1: [1.0, 1.0],
        counts: 400,
        ..track(1, 1, (1.0, 1.0), |_| 0)[0]
    };
    assert!(!m.complete());
    m.merge(&r).unwrap();
    assert!(m.complete(), "{:?}", m.stats());
}

#[test]
fn a_records_only_map_holds_the_same_records_and_no_cell_statistics() {
    let rs = track(1, 30, (5.0, 20.0), |s| 40 + s % 5);
    let (mut full, mut bare) = (
        Map::new(config(60.0)).unwrap(),
        Map::records_only(config(60.0)).unwrap(),
    );
    assert_eq!(full.merge_all(&rs).0, bare.merge_all(&rs).0);
    // A conflicting version of a record replaces it in both the same way.
    let other = Record {
        counts: rs[4].counts + 9,
        ..rs[4]
    };
    assert_eq!(full.merge(&other).unwrap(), bare.merge(&other).unwrap());
    assert_eq!(full.digest(), bare.digest());
    assert_eq!(full.len(), bare.len());
    assert_eq!(full.version_vector(), bare.version_vector());
    assert!(full.keeps_cells() && !bare.keeps_cells());
    // The full map's cells along the track were measured; the bare map's read as the prior's.
    let never = Map::new(config(60.0)).unwrap();
    assert_ne!(full.cells_digest(), never.cells_digest());
    assert_eq!(bare.cells_digest(), never.cells_digest());
    let (b, n) = (bare.stats(), Map::new(config(60.0)).unwrap().stats());
    assert_eq!(
        (b.at_target, b.mean_entropy_bits, b.tiles),
        (n.at_target, n.mean_entropy_bits, 0)
    );
    assert_eq!(b.records, 30);
    // A retask keeps it records-only.
    let region = ConvexPolygon::rectangle(Point::origin(), Point::new(40.0, 40.0)).unwrap();
    let moved = bare.rebuilt(region, 3.0).unwrap();
    assert!(!moved.keeps_cells());
    assert_eq!(moved.len(), bare.len());
}
