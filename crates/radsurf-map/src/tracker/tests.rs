use super::*;
use crate::change::ChangeKind;
use crate::joint::Reconstruction;
use rand::{seq::SliceRandom, SeedableRng};
use rand_distr::Distribution;

fn square(side: f64) -> (Grid, ConvexPolygon) {
    let region = ConvexPolygon::rectangle(Point::origin(), Point::new(side, side)).unwrap();
    let n = side as usize;
    (Grid::new(Point::origin(), 1.0, n, n).unwrap(), region)
}

fn config(limit: f64) -> TrackerConfig {
    TrackerConfig {
        joint: JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap(),
        detection_limit: limit,
        position_sd_m: 0.5,
        activity_rel_sd: 0.1,
        work_per_step: 100_000,
        change: None,
        memory_s: None,
        visit_m: 10.0,
    }
}

/// Expected counts of a detector moving `p0 -> p1` in 1 s over point sources `truth`
/// (background 2 cps, chi 1, standoff 0.5 m).
fn expected(truth: &[(Point, f64)], p0: Point, p1: Point) -> f64 {
    2.0 + truth
        .iter()
        .map(|(q, a)| a * segment_exposure(*q, p0, p1, 1.0, 0.5))
        .sum::<f64>()
}

/// Noisy records of lanes `spacing` apart over a square of `side`, one per metre at 1 m/s.
fn lanes(side: f64, spacing: f64, truth: &[(Point, f64)], seed: u64) -> Vec<Record> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut out = Vec::new();
    let mut y = spacing / 2.0;
    let mut seq = 0u64;
    while y < side {
        for x in 0..side as usize {
            let (p0, p1) = (Point::new(x as f64, y), Point::new(x as f64 + 1.0, y));
            let mean = expected(truth, p0, p1);
            let counts = rand_distr::Poisson::new(mean).map_or(0, |p| p.sample(&mut rng) as u64);
            out.push(Record {
                origin: 1,
                seq,
                t0: seq as f64,
                t1: seq as f64 + 1.0,
                p0: [p0.x, p0.y],
                p1: [p1.x, p1.y],
                counts,
                chi: 1.0,
                standoff_m: 0.5,
                background_cps: 2.0,
            });
            seq += 1;
        }
        y += spacing;
    }
    out
}

#[test]
fn incremental_equals_the_canonical_solve_after_settling() {
    let (grid, region) = square(40.0);
    let truth = [
        (Point::new(12.5, 25.5), 300.0),
        (Point::new(28.5, 10.5), 120.0),
    ];
    let mut rs = lanes(40.0, 4.0, &truth, 7);
    let cfg = config(40.0);
    let canonical = Reconstruction::solve(&rs, &grid, &region, &cfg.joint, 40.0).unwrap();
    // The tracker hears the records in another order, with bounded work in between.
    rs.shuffle(&mut rand::rngs::StdRng::seed_from_u64(3));
    let mut t = Tracker::new(grid, region, cfg).unwrap();
    for r in &rs {
        t.add(r).unwrap();
        t.step();
    }
    t.settle(20);
    let field = canonical.field();
    for (p, a) in truth {
        let want = field.activity_within(p, 3.0);
        let got: f64 = t
            .activities()
            .filter(|&(i, j, _)| (grid.center(i, j) - p).norm() <= 3.0)
            .map(|(_, _, a)| a)
            .sum();
        assert!(
            (got - want).abs() <= 0.10 * want,
            "near {p:?} (true {a}): incremental {got}, canonical {want}"
        );
    }
    // The activity may sit in neighbouring cells of one source differently (the data can
    // hardly tell them apart), and a few weak cells far from the sources may differ (the
    // canonical solve starts the prior gently, the tracker cannot), but the radiation the two
    // maps predict is the same: the count rate at every cell centre agrees within 10%, and
    // within 1% at the median.
    let cal = radsurf_math::Calibration {
        chi: 1.0,
        standoff_m: 0.5,
        background_cps: 2.0,
    };
    let inc = crate::ActivityField::new(grid, t.activities(), cal, cfg.joint.reach_m);
    let phantom = |f: &crate::ActivityField| -> f64 {
        f.cells()
            .filter(|&(i, j, _)| {
                truth
                    .iter()
                    .all(|(p, _)| (grid.center(i, j) - *p).norm() > 3.0)
            })
            .map(|(_, _, a)| a)
            .sum()
    };
    assert!(
        phantom(&inc) <= 0.02 * inc.total(),
        "phantom {}",
        phantom(&inc)
    );
    let mut rel = Vec::new();
    for j in 0..grid.ny() {
        for i in 0..grid.nx() {
            let q = grid.center(i, j);
            let (want, got) = (field.count_rate(q), inc.count_rate(q));
            assert!(
                (got - want).abs() <= 0.10 * want,
                "count rate at {q:?}: incremental {got}, canonical {want}"
            );
            rel.push((got - want).abs() / want);
        }
    }
    rel.sort_by(f64::total_cmp);
    let median = rel[rel.len() / 2];
    assert!(
        median <= 0.01,
        "median relative difference {median}, largest {}",
        rel[rel.len() - 1]
    );
    let (ti, tc) = (inc.total(), canonical.total_activity());
    assert!((ti - tc).abs() <= 0.05 * tc, "total {ti} vs {tc}");
}

#[test]
fn empty_ground_measured_at_the_planned_spacing_clears() {
    let (grid, region) = square(40.0);
    let cfg = config(40.0);
    let spacing = cfg.lane_spacing(1.0, 0.5, 2.0, 1.0, 40.0);
    let rs = lanes(40.0, spacing, &[], 11);
    let mut t = Tracker::new(grid, region, cfg).unwrap();
    for r in &rs {
        t.add(r).unwrap();
    }
    t.settle(20);
    let (done, all) = t.progress();
    // One pass each way at the planned spacing: at least 95% of the cells between lanes
    // by design; the edges, seen from one side only, may not.
    let mut inner = (0, 0);
    for j in 0..grid.ny() {
        let y = grid.center_y(j);
        if y < spacing / 2.0 || y > 40.0 - spacing / 2.0 {
            continue;
        }
        for i in 8..32 {
            inner.1 += 1;
            if t.cell(i, j).is_some_and(|c| c.cleared) {
                inner.0 += 1;
            }
        }
    }
    assert!(
        inner.0 as f64 >= 0.95 * inner.1 as f64,
        "{} of {} inner cells cleared ({done} of {all} in all)",
        inner.0,
        inner.1
    );
    assert!(t.sources().is_empty(), "{:?}", t.sources());
}

#[test]
fn the_planned_spacing_gives_the_target_information() {
    // Independently of the closed form: sum A^2 / (b dt) over 1 ms records of two passes
    // at +-spacing/2, along a 2 km lane.
    let cfg = config(40.0);
    for (limit, speed) in [(40.0, 1.0), (150.0, 0.5), (400.0, 2.0)] {
        let cfg = TrackerConfig {
            detection_limit: limit,
            ..cfg
        };
        let w = cfg.lane_spacing(1.0, 0.5, 2.0, speed, 1e9);
        let q = Point::origin();
        let dt = 1e-3;
        let mut info = 0.0;
        for side in [-0.5 * w, 0.5 * w] {
            let mut x = -1000.0;
            while x < 1000.0 {
                let (p0, p1) = (Point::new(x, side), Point::new(x + speed * dt, side));
                let a = segment_exposure(q, p0, p1, dt, 0.5);
                info += a * a / (2.0 * dt);
                x += speed * dt;
            }
        }
        let want = cfg.target_information();
        assert!(
            (info - want).abs() <= 1e-3 * want,
            "limit {limit}, speed {speed}: spacing {w} gives {info}, want {want}"
        );
    }
}

#[test]
fn a_strong_source_is_found_and_localised_and_explains_its_cells() {
    let (grid, region) = square(40.0);
    let truth = [(Point::new(20.3, 21.6), 400.0)];
    let rs = lanes(40.0, 4.0, &truth, 5);
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    for r in &rs {
        t.add(r).unwrap();
        t.step();
    }
    t.settle(20);
    let found = t.sources().to_vec();
    assert_eq!(found.len(), 1, "{found:?}");
    let s = found[0];
    assert!((s.position - truth[0].0).norm() < 0.5, "{s:?}");
    assert!((s.activity - 400.0).abs() < 40.0, "{s:?}");
    assert!(s.localised, "{s:?}");
    // Its own cell holds activity (not cleared) and is explained.
    let (i, j) = grid.cell_of(truth[0].0).unwrap();
    let c = t.cell(i, j).unwrap();
    assert!(!c.cleared && c.explained, "{c:?}");
    assert_eq!(t.unfinished(i, j), Some((false, c.exposure)));
}

#[test]
fn an_unmeasured_cell_has_the_largest_density_and_a_cleared_one_none() {
    let (grid, region) = square(40.0);
    let rs = lanes(40.0, 4.0, &[], 2);
    let mut t = Tracker::new(grid, region.clone(), config(40.0)).unwrap();
    let before = t.density(0..40, 0..40, |_| 1.0);
    assert!(before.iter().all(|&v| (v - t.phi_max()).abs() < 1e-12));
    for r in &rs {
        t.add(r).unwrap();
    }
    t.settle(20);
    assert!(t.complete(), "{:?}", t.progress());
    // Complete: every cell of the region done, the 40 x 40 cells of the square.
    assert_eq!(t.region_cells(), 1600);
    assert_eq!(t.progress(), (1600, 1600));
    let after = t.density(0..40, 0..40, |_| 1.0);
    assert!(after.iter().all(|&v| v == 0.0));
}

#[test]
fn bad_settings_name_the_field() {
    let (grid, region) = square(10.0);
    let bad = TrackerConfig {
        position_sd_m: f64::NAN,
        ..config(40.0)
    };
    let e = Tracker::new(grid, region, bad).unwrap_err();
    assert!(e.to_string().contains("position_sd_m"), "{e}");
}

#[test]
fn a_parked_detector_learns_a_sources_distance_but_not_its_bearing() {
    // One lane 9 m off, then 3000 s parked on the cell centre beside a 150 cps source at a
    // cell corner. The exposure of a parked detector depends on the distance alone, so the
    // precision across the line to the detector stays poor however long it parks (why the
    // controller never parks an escape on a cell: see radsurf-robot's control).
    let (grid, region) = square(40.0);
    let truth = [(Point::new(25.0, 15.0), 150.0)];
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    let mut rs = lanes(40.0, 12.0, &truth, 3);
    rs.truncate(40);
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let p = Point::new(24.5, 15.5);
    let n0 = rs.len() as u64;
    for k in 0..3000u64 {
        let mean = expected(&truth, p, p);
        let counts = rand_distr::Poisson::new(mean).unwrap().sample(&mut rng) as u64;
        let s = n0 + k;
        rs.push(Record {
            origin: 1,
            seq: s,
            t0: s as f64,
            t1: s as f64 + 1.0,
            p0: [p.x, p.y],
            p1: [p.x, p.y],
            counts,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        });
    }
    for r in &rs {
        t.add(r).unwrap();
        t.step();
    }
    t.settle(20);
    t.refresh_sources();
    let s = t.sources();
    assert_eq!(s.len(), 1, "{s:?}");
    let s = s[0];
    // The found cluster lies on the detector's column: y is the radial direction.
    assert!((s.position.x - p.x).abs() < 1e-9, "{s:?}");
    assert!(s.position_sd[1] < 0.5, "radial {s:?}");
    assert!(s.position_sd[0] > 1.0, "tangential {s:?}");
    assert!(!s.localised);
}

/// Noisy records of lanes `spacing` apart from `y0` over a square of `side`, one per metre
/// at 1 m/s from time `t0`, over the sources `truth` present then; sequence numbers from
/// `seq0`.
fn lanes_at(
    side: f64,
    spacing: f64,
    y0: f64,
    truth: &[(Point, f64)],
    t0: f64,
    seq0: u64,
    seed: u64,
) -> Vec<Record> {
    let mut rs = lanes(side, spacing, truth, seed);
    let shift = y0 - spacing / 2.0;
    for r in rs.iter_mut() {
        r.seq += seq0;
        r.t0 += t0;
        r.t1 += t0;
        r.p0[1] += shift;
        r.p1[1] += shift;
        let (p0, p1) = (Point::new(r.p0[0], r.p0[1]), Point::new(r.p1[0], r.p1[1]));
        let mean = expected(truth, p0, p1);
        // Redraw for the shifted lane (the helper drew for the unshifted one).
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ r.seq);
        r.counts = rand_distr::Poisson::new(mean).map_or(0, |p| p.sample(&mut rng) as u64);
    }
    rs.retain(|r| r.p0[1] < side);
    rs
}

fn changing(change: bool) -> TrackerConfig {
    TrackerConfig {
        change: change.then(ChangeConfig::default),
        ..config(40.0)
    }
}

/// Adds records and works as a robot would.
fn feed(t: &mut Tracker, rs: &[Record]) {
    for r in rs {
        t.add(r).unwrap();
        t.step();
    }
}

#[test]
fn a_source_that_appears_on_cleared_ground_is_an_alarm_and_mapped_from_the_new_records() {
    let (grid, region) = square(40.0);
    let new = (Point::new(20.0, 21.0), 300.0);
    let run = |change: bool| {
        let mut t = Tracker::new(grid, region.clone(), changing(change)).unwrap();
        // Cleared: lanes 4 m apart, twice over, with nothing there.
        feed(&mut t, &lanes_at(40.0, 4.0, 2.0, &[], 0.0, 0, 1));
        feed(&mut t, &lanes_at(40.0, 4.0, 0.0, &[], 500.0, 1000, 2));
        t.settle(10);
        let (i, j) = grid.cell_of(new.0).unwrap();
        assert!(t.cell(i, j).unwrap().cleared);
        // The source appears; one more pass: the alarm, and in its wake the cells around
        // the source the new records have not yet passed uncleared (a robot would come
        // back); a second pass (the re-survey), then a while for the last epoch to be judged.
        let pass = lanes_at(40.0, 4.0, 2.0, &[new], 1200.0, 2000, 3);
        let (a, b): (Vec<Record>, Vec<Record>) = pass.into_iter().partition(|r| r.t0 < 1400.0);
        feed(&mut t, &a);
        let uncleared = (0..40)
            .flat_map(|i| (0..40).map(move |j| (i, j)))
            .filter(|&(i, j)| (grid.center(i, j) - new.0).norm() <= 6.0)
            .filter(|&(i, j)| !t.cell(i, j).unwrap().cleared)
            .count();
        feed(&mut t, &b);
        feed(&mut t, &lanes_at(40.0, 4.0, 0.0, &[new], 1700.0, 3000, 4));
        let mut tail = lanes_at(40.0, 40.0, 39.0, &[new], 2300.0, 4000, 5);
        tail.truncate(20);
        feed(&mut t, &tail);
        t.settle(10);
        t.refresh_sources();
        let total: f64 = t
            .activities()
            .filter(|&(i, j, _)| (grid.center(i, j) - new.0).norm() <= 3.0)
            .map(|a| a.2)
            .sum();
        (t.alarms().to_vec(), total, t.sources().to_vec(), uncleared)
    };
    let (alarms, total, sources, uncleared) = run(true);
    assert_eq!(alarms.len(), 1, "{alarms:?}");
    let a = alarms[0];
    assert_eq!(a.change.kind, ChangeKind::Rise);
    assert!((a.change.center - new.0).norm() <= 5.0, "{a:?}");
    assert!(a.change.t_s >= 1200.0 && a.change.t_s < 1700.0, "{a:?}");
    assert!(a.masked > 100, "{a:?}");
    assert!((total - new.1).abs() < 0.15 * new.1, "activity {total}");
    assert!(
        sources.iter().any(|s| (s.position - new.0).norm() < 1.0),
        "{sources:?}"
    );
    // Right after the alarm, the ground around the new source was open again.
    assert!(uncleared > 30, "{uncleared} cells uncleared");
    // Without the test, the old records hold the estimate down.
    let (alarms, stale, _, _) = run(false);
    assert!(alarms.is_empty());
    assert!(stale < total, "{stale} vs {total}");
}

#[test]
fn a_source_that_appears_between_the_patrols_lanes_is_an_onset_and_opens_its_ground() {
    // appearing_patrol seed 2: after the source appeared, the patrol passed it only 5-10 m
    // off. The map then explained the new counts with faint cells along the new tracks,
    // each below what the older records cleared, and the block test's sums agreed (G 25):
    // the cells stayed cleared and no robot came back.
    let (grid, region) = square(40.0);
    let new = (Point::new(20.0, 22.0), 300.0);
    let run = |change: bool| {
        let mut t = Tracker::new(grid, region.clone(), changing(change)).unwrap();
        feed(&mut t, &lanes_at(40.0, 4.0, 2.0, &[], 0.0, 0, 1));
        t.settle(10);
        // Lanes 12 m apart, 6 m either side of the new source, then a while for the epochs
        // to be judged.
        feed(&mut t, &lanes_at(40.0, 12.0, 4.0, &[new], 600.0, 1000, 2));
        let mut tail = lanes_at(40.0, 40.0, 39.0, &[new], 900.0, 4000, 3);
        tail.truncate(20);
        feed(&mut t, &tail);
        let open = (0..40)
            .flat_map(|i| (0..40).map(move |j| (i, j)))
            .filter(|&(i, j)| (grid.center(i, j) - new.0).norm() <= 3.0)
            .filter(|&(i, j)| !t.cell(i, j).unwrap().cleared)
            .count();
        (t.alarms().to_vec(), open)
    };
    let (alarms, open) = run(true);
    assert_eq!(alarms.len(), 1, "{alarms:?}");
    let a = alarms[0].change;
    assert_eq!((a.kind, a.t_s), (ChangeKind::Rise, 600.0), "{a:?}");
    assert!((a.center - new.0).norm() <= 4.0, "{a:?}");
    assert!(open >= 20, "{open} cells within 3 m uncleared");
    let (alarms, open) = run(false);
    assert!(alarms.is_empty());
    assert_eq!(open, 0, "without the test the old records keep it cleared");
}

#[test]
fn passes_at_new_offsets_beside_a_strong_static_source_raise_no_alarm() {
    let (grid, region) = square(40.0);
    for (k, truth) in [
        vec![(Point::new(20.0, 20.0), 400.0)],
        vec![
            (Point::new(13.0, 27.0), 150.0),
            (Point::new(28.0, 12.0), 60.0),
        ],
    ]
    .into_iter()
    .enumerate()
    {
        let mut t = Tracker::new(grid, region.clone(), changing(true)).unwrap();
        let mut t0 = 0.0;
        for (n, (spacing, y0)) in [(8.0, 4.0), (8.0, 0.0), (4.0, 1.0), (6.0, 3.0), (5.0, 0.5)]
            .into_iter()
            .enumerate()
        {
            let rs = lanes_at(
                40.0,
                spacing,
                y0,
                &truth,
                t0,
                1000 * n as u64,
                10 + k as u64,
            );
            t0 += 100.0 * (rs.len() as f64 / 100.0).ceil() + 60.0;
            feed(&mut t, &rs);
        }
        let mut tail = lanes_at(40.0, 40.0, 39.0, &truth, t0 + 120.0, 9000, 5);
        tail.truncate(20);
        feed(&mut t, &tail);
        assert!(t.alarms().is_empty(), "{:?}", t.alarms());
        assert_eq!(t.weighted(), t.len());
    }
}

#[test]
fn a_removed_source_is_an_alarm_and_leaves_the_map() {
    let (grid, region) = square(40.0);
    let gone = (Point::new(20.0, 21.0), 300.0);
    let run = |change: bool| {
        let mut t = Tracker::new(grid, region.clone(), changing(change)).unwrap();
        feed(&mut t, &lanes_at(40.0, 4.0, 2.0, &[gone], 0.0, 0, 1));
        feed(&mut t, &lanes_at(40.0, 4.0, 0.0, &[gone], 500.0, 1000, 2));
        t.settle(10);
        t.refresh_sources();
        assert!(t
            .sources()
            .iter()
            .any(|s| (s.position - gone.0).norm() < 1.0));
        feed(&mut t, &lanes_at(40.0, 4.0, 2.0, &[], 1200.0, 2000, 3));
        feed(&mut t, &lanes_at(40.0, 4.0, 0.0, &[], 1700.0, 3000, 4));
        let mut tail = lanes_at(40.0, 40.0, 39.0, &[], 2300.0, 4000, 5);
        tail.truncate(20);
        feed(&mut t, &tail);
        t.settle(10);
        t.refresh_sources();
        let left: f64 = t
            .activities()
            .filter(|&(i, j, _)| (grid.center(i, j) - gone.0).norm() <= 3.0)
            .map(|a| a.2)
            .sum();
        (t.alarms().to_vec(), left)
    };
    let (alarms, left) = run(true);
    assert_eq!(alarms.len(), 1, "{alarms:?}");
    assert_eq!(alarms[0].change.kind, ChangeKind::Fall);
    assert!((alarms[0].focus - gone.0).norm() < 1.5, "{alarms:?}");
    assert!(left < 40.0, "{left} cps left where the source was");
    // Without the test, two passes over empty ground keep about half the source.
    let (_, stale) = run(false);
    assert!(stale > 100.0, "{stale}");
}

#[test]
fn with_a_memory_old_records_count_no_more_and_their_ground_opens_again() {
    let (grid, region) = square(40.0);
    let cfg = TrackerConfig {
        memory_s: Some(600.0),
        ..config(40.0)
    };
    let mut t = Tracker::new(grid, region, cfg).unwrap();
    // Cleared at the start; then, 2000 s later, a few records far from that ground.
    let early = lanes_at(40.0, 4.0, 2.0, &[], 0.0, 0, 1);
    feed(&mut t, &early);
    t.settle(5);
    let (i, j) = grid.cell_of(Point::new(20.0, 20.0)).unwrap();
    assert!(t.cell(i, j).unwrap().cleared);
    let mut late = lanes_at(40.0, 40.0, 39.0, &[], 2000.0, 5000, 2);
    late.truncate(40);
    late.extend(
        lanes_at(40.0, 40.0, 39.0, &[], 2100.0, 6000, 3)
            .into_iter()
            .take(40),
    );
    feed(&mut t, &late);
    t.settle(5);
    // Every early record ended more than 600 s before the newest one: none counts.
    assert_eq!(t.len(), early.len() + late.len());
    assert_eq!(t.weighted(), late.len());
    assert!(
        !t.cell(i, j).unwrap().cleared,
        "ground measured only long ago is open again"
    );
    assert!(t.alarms().is_empty());
}

proptest::proptest! {
    /// The clearing test's shortcut gives `p_above`'s answer, over cells of every kind:
    /// unmeasured, well measured around zero, holding activity, with a mean below zero.
    #[test]
    fn the_clearing_shortcut_agrees_with_p_above(
        a in proptest::prop_oneof![proptest::strategy::Just(0.0), 0.0f64..500.0],
        g in -50.0f64..50.0,
        log_h in -12.0f64..6.0,
        limit in 1.0f64..100.0,
    ) {
        let (grid, region) = square(4.0);
        let mut t = Tracker::new(grid, region, config(limit)).unwrap();
        t.a[5] = a;
        t.g[5] = g;
        t.h[5] = log_h.exp();
        proptest::prop_assert_eq!(t.cleared(5), t.p_above(5) < CLEARED_BELOW);
        t.h[5] = 0.0;
        proptest::prop_assert_eq!(t.cleared(5), t.p_above(5) < CLEARED_BELOW);
    }
}

proptest::proptest! {
    /// Near the thresholds the clearing test compares `z` with (the tail at the level and at
    /// half of it), it still gives `p_above`'s answer.
    #[test]
    fn the_clearing_shortcut_agrees_with_p_above_at_its_thresholds(
        half in proptest::bool::ANY,
        dz in -3e-6f64..3e-6,
        log_h in -8.0f64..2.0,
        limit in 1.0f64..100.0,
        below in 1e-4f64..3.0,
    ) {
        let (grid, region) = square(4.0);
        let mut t = Tracker::new(grid, region, config(limit)).unwrap();
        let z = if half { Z_AT_HALF_LEVEL } else { Z_AT_LEVEL } + dz;
        let h = log_h.exp();
        let m = limit - z / h.sqrt();
        t.h[5] = h;
        t.g[5] = m * h;
        proptest::prop_assert_eq!(t.cleared(5), t.p_above(5) < CLEARED_BELOW);
        // A mean below zero, the limit at that many sd: `P` is `2 Q(z)` at most.
        t.h[5] = (z / limit).powi(2);
        t.g[5] = -below * limit * t.h[5];
        proptest::prop_assert_eq!(t.cleared(5), t.p_above(5) < CLEARED_BELOW);
    }
}

#[test]
fn the_clearing_thresholds_are_the_tails_quantiles() {
    use radsurf_math::special::normal_upper_tail;
    assert!(normal_upper_tail(Z_AT_LEVEL - Z_MARGIN) > CLEARED_BELOW);
    assert!(normal_upper_tail(Z_AT_LEVEL + Z_MARGIN) < CLEARED_BELOW);
    assert!(normal_upper_tail(Z_AT_HALF_LEVEL - Z_MARGIN) > 0.5 * CLEARED_BELOW);
    assert!(normal_upper_tail(Z_AT_HALF_LEVEL + Z_MARGIN) < 0.5 * CLEARED_BELOW);
}

/// The truncated normal's 95% point by quadrature of its density (Simpson's rule on a fine
/// grid out to 12 sd), not by the tail functions the code uses.
fn upper_by_quadrature(m: f64, sd: f64, q: f64) -> f64 {
    let hi = m.max(0.0) + 12.0 * sd;
    let n = 200_000usize;
    let dx = hi / n as f64;
    let f = |x: f64| (-0.5 * ((x - m) / sd).powi(2)).exp();
    let mut cdf = vec![0.0; n + 1];
    for k in 1..=n {
        let (a, b) = ((k - 1) as f64 * dx, k as f64 * dx);
        cdf[k] = cdf[k - 1] + dx / 6.0 * (f(a) + 4.0 * f(0.5 * (a + b)) + f(b));
    }
    let target = (1.0 - q) * cdf[n];
    let k = cdf.iter().position(|&c| c >= target).unwrap();
    let t = (target - cdf[k - 1]) / (cdf[k] - cdf[k - 1]);
    (k as f64 - 1.0 + t) * dx
}

#[test]
fn the_upper_bound_puts_five_percent_of_the_truncated_normal_above_it() {
    for (m, sd) in [
        (50.0, 3.0),
        (0.0, 10.0),
        (-5.0, 10.0),
        (-30.0, 4.0),
        (2.0, 0.5),
    ] {
        let got = truncated_normal_upper(m, sd, 0.05);
        let want = upper_by_quadrature(m, sd, 0.05);
        assert!(
            (got - want).abs() <= 1e-4 * sd,
            "m {m} sd {sd}: {got} vs {want}"
        );
    }
    // Far below zero the truncated normal is exponential with rate -m / sd^2.
    let got = truncated_normal_upper(-1e4, 1.0, 0.05);
    assert!((got - 20f64.ln() / 1e4).abs() < 1e-9, "{got}");
}

#[test]
fn every_cell_of_the_picture_is_the_cell_asked_for_alone() {
    let (grid, region) = square(30.0);
    let truth = [(Point::new(15.3, 14.6), 300.0)];
    let rs = lanes(30.0, 4.0, &truth, 3);
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    // Before any record every cell knows only the prior.
    assert!(t
        .cells()
        .iter()
        .all(|c| c.is_some_and(|c| c.upper95 == 1000.0)));
    feed(&mut t, &rs[..rs.len() / 2]);
    let cells = t.cells();
    assert_eq!(cells.len(), grid.len());
    for j in 0..grid.ny() {
        for i in 0..grid.nx() {
            let c = cells[j * grid.nx() + i];
            assert_eq!(c, t.cell(i, j), "({i}, {j})");
            if let Some(c) = c {
                assert!(c.upper95 >= c.activity.min(1000.0) - 1e-9, "{c:?}");
                assert!(c.upper95 <= 1000.0, "{c:?}");
                // Cleared means less than 5% above the limit: the 95% bound is below it.
                if c.cleared {
                    assert!(c.upper95 < 40.0, "{c:?}");
                }
            }
        }
    }
}

#[test]
fn the_live_picture_shows_the_trackers_cells_and_its_progress() {
    let (grid, region) = square(40.0);
    let truth = [(Point::new(20.3, 21.6), 400.0)];
    let rs = lanes(40.0, 4.0, &truth, 5);
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    feed(&mut t, &rs);
    t.settle(20);
    let cal = radsurf_math::Calibration {
        chi: 1.0,
        background_cps: 2.0,
        standoff_m: 0.5,
    };
    let snap = crate::JointSnapshot::from_tracker("test", &mut t, cal);
    let (done, all) = t.progress();
    assert!(
        (snap.cleared_fraction - done as f64 / all as f64).abs() < 1e-12,
        "{} vs {done}/{all}",
        snap.cleared_fraction
    );
    // The source's cells are explained, not cleared; the rest of the square is cleared.
    assert!(snap.explained_fraction > 0.0 && snap.cleared_fraction == 1.0);
    let cells = t.cells();
    for (k, c) in cells.iter().enumerate() {
        assert_eq!(snap.activity[k], c.map(|c| c.activity));
        assert_eq!(snap.activity_upper95[k], c.map(|c| c.upper95));
    }
    // The count rate five metres from the source within 15% of the truth's (the map's estimate
    // of it), and at the far corner too.
    let exact = |q: Point| 2.0 + 400.0 / ((q - truth[0].0).norm_squared() + 0.25);
    let (i, j) = grid.cell_of(Point::new(25.3, 21.6)).unwrap();
    let near = snap.count_rate[j * 40 + i].unwrap();
    let q = grid.center(i, j);
    assert!(
        (near / exact(q) - 1.0).abs() < 0.15,
        "{near} vs {}",
        exact(q)
    );
    let far = snap.count_rate[0].unwrap();
    assert!((far / exact(grid.center(0, 0)) - 1.0).abs() < 0.05, "{far}");
    // The same tracker draws the same bits.
    assert_eq!(
        crate::JointSnapshot::from_tracker("test", &mut t, cal).digest,
        snap.digest
    );
}

#[test]
fn a_pass_within_the_visit_distance_is_a_visit_of_the_ground_and_one_beyond_is_not() {
    let (grid, region) = square(40.0);
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    // One lane along y = 20.5 at 1 m/s from t = 100 s; the visit distance is 10 m.
    for x in 0..40u64 {
        let (p0, p1) = (Point::new(x as f64, 20.5), Point::new(x as f64 + 1.0, 20.5));
        t.add(&Record {
            origin: 1,
            seq: x,
            t0: 100.0 + x as f64,
            t1: 101.0 + x as f64,
            p0: [p0.x, p0.y],
            p1: [p1.x, p1.y],
            counts: 2,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        })
        .unwrap();
    }
    // Cell rows 12 and 28 are 8 m from the lane (cell centres at y = 12.5 and 28.5), rows 8
    // and 32 are 12 m from it.
    for j in [12, 28] {
        let seen = t.last_visit(20, j).expect("a visit");
        assert!((100.0..=140.0).contains(&seen), "row {j}: {seen}");
    }
    for j in [8, 32] {
        assert_eq!(t.last_visit(20, j), None, "row {j}");
    }
}

/// The Poisson log-likelihood of the records `rs` (held by `t`, in the order added) under
/// activities `a`, from scratch:
/// each record's expected counts summed over its row, in another order than the tracker's
/// incremental ones.
fn log_likelihood_from_scratch(t: &Tracker, rs: &[Record], a: &[f64]) -> f64 {
    let mut mu: Vec<f64> = rs
        .iter()
        .map(|r| crate::joint::expected_background(r).unwrap())
        .collect();
    for (g, &ag) in a.iter().enumerate() {
        if ag != 0.0 {
            for (r, v) in t.cols.col(g).iter() {
                mu[r as usize] += f64::from(v) * ag;
            }
        }
    }
    mu.iter().zip(&t.k).map(|(m, k)| k * m.ln() - m).sum()
}

/// A tracker on a 40 m square holding lanes 4 m apart over `truth` (noise seed `seed`),
/// settled; with its records and the cell holding the most activity.
fn settled_over(truth: &[(Point, f64)], seed: u64) -> (Tracker, Vec<Record>, usize) {
    let (grid, region) = square(40.0);
    let rs = lanes(40.0, 4.0, truth, seed);
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    for r in &rs {
        t.add(r).unwrap();
    }
    t.settle(20);
    let g = (0..t.a.len())
        .max_by(|&x, &y| t.a[x].total_cmp(&t.a[y]))
        .unwrap();
    (t, rs, g)
}

/// Asserts that every record's kept ratio is its `k / mu`, to the bit.
fn assert_ratio_kept(t: &Tracker) {
    for r in 0..t.len() {
        assert_eq!(
            t.ratio[r].to_bits(),
            (t.k[r] / t.mu[r]).to_bits(),
            "record {r}"
        );
    }
}

#[test]
fn a_moves_gain_is_the_likelihoods_change_computed_from_scratch() {
    let (t, rs, g) = settled_over(&[(Point::new(20.3, 20.6), 300.0)], 11);
    let grid = *t.grid();
    assert!(t.a[g] > 100.0, "{}", t.a[g]);
    let before = log_likelihood_from_scratch(&t, &rs, &t.a);
    let nx = grid.nx();
    let mut checked = 0;
    for q in [g - 1, g + 1, g - nx, g + nx] {
        if t.a[q] != 0.0 {
            continue;
        }
        let gain = t.move_gain(g, q, t.a[g]);
        let mut moved = t.a.clone();
        moved[q] = moved[g];
        moved[g] = 0.0;
        let after = log_likelihood_from_scratch(&t, &rs, &moved);
        let tolerance = 1e-9 * before.abs();
        assert!(
            (gain - (after - before)).abs() <= tolerance,
            "{gain} vs {}",
            after - before
        );
        checked += 1;
    }
    assert!(checked >= 2, "only {checked} neighbours were empty");
}

#[test]
fn the_kept_ratio_is_k_over_mu_to_the_bit_after_updates_moves_and_forgetting() {
    // A source on a cell's corner (its cell moves as lanes pass on either side), then
    // removed: the alarm forgets the older records around it.
    let (grid, region) = square(40.0);
    let gone = (Point::new(20.0, 21.0), 300.0);
    let mut t = Tracker::new(grid, region, changing(true)).unwrap();
    feed(&mut t, &lanes_at(40.0, 4.0, 2.0, &[gone], 0.0, 0, 1));
    feed(&mut t, &lanes_at(40.0, 4.0, 0.0, &[gone], 500.0, 1000, 2));
    feed(&mut t, &lanes_at(40.0, 4.0, 2.0, &[], 1200.0, 2000, 3));
    feed(&mut t, &lanes_at(40.0, 4.0, 0.0, &[], 1700.0, 3000, 4));
    t.settle(10);
    assert_eq!(t.alarms().len(), 1, "{:?}", t.alarms());
    assert_ratio_kept(&t);
}

#[test]
fn a_source_put_a_cell_off_moves_back_and_the_ratio_follows() {
    let (mut t, _, g) = settled_over(&[(Point::new(20.5, 20.5), 300.0)], 3);
    let nx = t.grid().nx();
    let q = [g + 1, g - 1, g + nx, g - nx]
        .into_iter()
        .find(|&q| t.a[q] == 0.0)
        .expect("an empty neighbour");
    assert!(t.a[g] > 40.0, "{}", t.a[g]);
    // The source's activity put one cell off by hand, the model kept consistent.
    let a = std::mem::replace(&mut t.a[g], 0.0);
    for (r, v) in t.cols.col(g).iter() {
        t.mu[r as usize] -= f64::from(v) * a;
    }
    for (r, v) in t.cols.col(q).iter() {
        t.mu[r as usize] += f64::from(v) * a;
    }
    t.a[q] = a;
    t.rerate(g);
    t.rerate(q);
    t.refresh_cell(q);
    t.try_moves(q);
    assert_eq!(t.a[q], 0.0, "the activity stayed a cell off");
    assert!(t.a.iter().filter(|&&x| x == a).count() == 1);
    assert_ratio_kept(&t);
}

#[test]
fn a_moves_gain_is_at_most_its_first_order_change() {
    // Every neighbour of every cell holding activity, in two maps: settled, and part way.
    let (grid, region) = square(40.0);
    let truth = [
        (Point::new(20.3, 20.6), 300.0),
        (Point::new(9.0, 30.0), 120.0),
    ];
    let rs = lanes(40.0, 4.0, &truth, 9);
    let mut t = Tracker::new(grid, region, config(40.0)).unwrap();
    let nx = grid.nx();
    let mut checked = 0;
    for (n, r) in rs.iter().enumerate() {
        t.add(r).unwrap();
        t.step();
        if n + 1 == rs.len() / 2 || n + 1 == rs.len() {
            if n + 1 == rs.len() {
                t.settle(20);
            }
            for g in 0..t.a.len() {
                if t.a[g] == 0.0 {
                    continue;
                }
                let (i, j) = (g % nx, g / nx);
                for q in [(i > 0).then(|| g - 1), (i + 1 < nx).then(|| g + 1)]
                    .into_iter()
                    .chain([(j > 0).then(|| g - nx), (j + 1 < 40).then(|| g + nx)])
                    .flatten()
                {
                    if t.a[q] != 0.0 {
                        continue;
                    }
                    let a = t.a[g];
                    let gain = t.move_gain(g, q, a);
                    let first = a * (t.gradient(q) - t.gradient(g));
                    assert!(
                        gain <= first + 1e-9 * first.abs().max(1.0),
                        "{gain} > {first}"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 20, "only {checked} moves checked");
}
