//! Source finding on simulated surveys: a lawnmower track over a square with the simulated
//! Poisson detector of radsurf-sim.

use crate::locate::{locate, score, LocateConfig};
use crate::map::Map;
use crate::map_tests::config;
use crate::record::Record;
use radsurf_math::Point;
use radsurf_sim::{Calibration, Detector, Segment, SimDetector, Source, World};

/// The map of one-second records along the steps `(x0, x1, y)` (from `(x0, y)` to
/// `(x1, y)`) over a `side` square, the simulated detector of seed `seed` over `sources`.
fn drive(
    side: f64,
    sources: &[(f64, f64, f64)],
    seed: u64,
    steps: impl IntoIterator<Item = (f64, f64, f64)>,
) -> Map {
    let world = World::new(
        sources
            .iter()
            .map(|&(x, y, a)| Source {
                position: Point::new(x, y),
                activity: a,
            })
            .collect(),
        2.0,
    );
    let cal = Calibration {
        chi: 1.0,
        standoff_m: 0.5,
        background_cps: 2.0,
    };
    let mut det = SimDetector::new(world, cal, seed, 1);
    let mut map = Map::new(config(side)).unwrap();
    for (seq, (x0, x1, y)) in steps.into_iter().enumerate() {
        let (seq, t) = (seq as u64, seq as f64);
        let seg = Segment {
            t0: t,
            t1: t + 1.0,
            p0: Point::new(x0, y),
            p1: Point::new(x1, y),
        };
        let rd = det.integrate(seg, seg);
        map.merge(&Record {
            origin: 1,
            seq,
            t0: t,
            t1: t + 1.0,
            p0: [x0, y],
            p1: [x1, y],
            counts: rd.counts,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        })
        .unwrap();
    }
    map
}

/// A lawnmower over a `side` square, lanes `lane` apart, one record per metre.
fn survey(side: f64, sources: &[(f64, f64, f64)], lane: f64, seed: u64) -> Map {
    let lanes = (side / lane) as usize;
    let steps = (0..lanes).flat_map(|l| {
        let y = lane * (l as f64 + 0.5);
        (0..side as usize - 1).map(move |s| {
            if l % 2 == 0 {
                (0.5 + s as f64, 1.5 + s as f64, y)
            } else {
                (side - 0.5 - s as f64, side - 1.5 - s as f64, y)
            }
        })
    });
    drive(side, sources, seed, steps)
}

#[test]
fn one_source_is_found_within_a_metre() {
    let truth = [(23.3, 31.7, 400.0)];
    let mut map = survey(60.0, &truth, 5.0, 3);
    let found = locate(&mut map, &LocateConfig::default());
    let s = score(&found, &truth.map(|(x, y, a)| (Point::new(x, y), a)), 3.0);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(s.mean_position_error_m < 1.0, "{s:?}");
    assert!(s.mean_activity_error_pct < 20.0, "{s:?}");
    let f = found[0];
    assert!(
        f.position_sd[0] > 0.0 && f.position_sd[0] < 1.0 && f.activity_sd > 0.0,
        "{f:?}"
    );
}

#[test]
fn two_sources_a_few_metres_apart_stay_two() {
    let truth = [(28.0, 30.0, 300.0), (32.0, 30.0, 300.0)];
    let mut map = survey(60.0, &truth, 5.0, 5);
    let found = locate(&mut map, &LocateConfig::default());
    let s = score(&found, &truth.map(|(x, y, a)| (Point::new(x, y), a)), 2.0);
    assert_eq!(s.found, 2, "{found:?}");
    assert_eq!(s.recall, 1.0, "{s:?}");
    assert!(s.mean_position_error_m < 1.0, "{s:?}");
}

#[test]
fn background_alone_finds_nothing() {
    let mut map = survey(40.0, &[], 5.0, 7);
    let found = locate(&mut map, &LocateConfig::default());
    assert!(found.is_empty(), "{found:?}");
}

#[test]
fn scoring_matches_greedily() {
    let f = |x: f64, a: f64| crate::locate::FoundSource {
        position: [x, 0.0],
        activity: a,
        position_sd: [0.1; 2],
        activity_sd: 1.0,
    };
    let s = score(
        &[f(0.5, 110.0), f(10.0, 50.0)],
        &[(Point::new(0.0, 0.0), 100.0), (Point::new(30.0, 0.0), 10.0)],
        3.0,
    );
    assert_eq!((s.truth, s.found, s.matched), (2, 2, 1));
    assert_eq!(s.precision, 0.5);
    assert_eq!(s.recall, 0.5);
    assert!((s.mean_position_error_m - 0.5).abs() < 1e-12);
    assert!((s.mean_activity_error_pct - 10.0).abs() < 1e-9);
}

#[test]
fn a_point_source_is_a_point_and_a_strip_of_ground_is_not() {
    let truth = [(23.3, 31.7, 400.0)];
    let mut map = survey(60.0, &truth, 5.0, 3);
    let found = locate(&mut map, &LocateConfig::default());
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(crate::locate::diffuse(&map, &found, 6.0), [false]);
    // A strip 40 m x 4 m of 3 cps per square metre, as sources every half metre.
    let mut strip = Vec::new();
    for a in 0..80 {
        for b in 0..8 {
            strip.push((10.25 + 0.5 * f64::from(a), 28.25 + 0.5 * f64::from(b), 0.75));
        }
    }
    let mut map = survey(60.0, &strip, 5.0, 4);
    let found = locate(&mut map, &LocateConfig::default());
    // The fit takes the strip for a row of points about 9 m apart. With its neighbours held,
    // a point between two others is explained about as well by a square as by a point, so
    // the test catches only some of them (here one of five; on road_spill six of eight):
    // it is a guard against the plainest cases, not a model of areas.
    let flags = crate::locate::diffuse(&map, &found, 6.0);
    assert!(found.len() >= 3, "{found:?}");
    assert!(flags.iter().any(|&d| d), "{flags:?} of {found:?}");
}

#[test]
fn refining_seeds_a_metre_off_finds_what_the_search_finds() {
    let truth = [(23.3, 31.7, 400.0)];
    let mut map = survey(60.0, &truth, 5.0, 3);
    let searched = locate(&mut map, &LocateConfig::default());
    assert_eq!(searched.len(), 1, "{searched:?}");
    // A cluster of cells a metre off, its activity 30% high: what a robot's map may say.
    let seed = [(Point::new(24.0, 31.0), 520.0)];
    let region = map.config().region.clone();
    let refined = crate::locate::refine(map.records(), &seed, &region);
    assert_eq!(refined.len(), 1, "{refined:?}");
    let (a, b) = (refined[0], searched[0]);
    // The same likelihood's maximum: the same place and activity, well within their sd.
    assert!(
        (a.position[0] - b.position[0]).abs() < 0.2 * b.position_sd[0].max(0.01),
        "{a:?} vs {b:?}"
    );
    assert!(
        (a.position[1] - b.position[1]).abs() < 0.2 * b.position_sd[1].max(0.01),
        "{a:?} vs {b:?}"
    );
    assert!(
        (a.activity - b.activity).abs() < 0.2 * b.activity_sd,
        "{a:?} vs {b:?}"
    );
    // Nothing to refine, or no records: nothing.
    assert!(crate::locate::refine(map.records(), &[], &region).is_empty());
    assert!(crate::locate::refine(std::iter::empty(), &seed, &region).is_empty());
}

/// Straight lanes along x at heights `ys` over a `side` square, one record per metre, the
/// simulated detector over `sources`.
fn lanes(side: f64, ys: &[f64], sources: &[(f64, f64, f64)], seed: u64) -> Map {
    let steps = ys
        .iter()
        .flat_map(|&y| (0..side as usize - 1).map(move |s| (0.5 + s as f64, 1.5 + s as f64, y)));
    drive(side, sources, seed, steps)
}

#[test]
fn a_source_seen_from_one_straight_lane_has_its_mirror_image_as_a_second_mode() {
    // 300 cps 3 m from one lane at y = 10.5: the likelihood at its image across the lane,
    // (20, 7.5), is the same up to noise. From two lanes, one on each side, there is none.
    let source = [(20.0, 13.5, 300.0)];
    for seed in 1..4 {
        for (ys, line) in [(&[10.5][..], true), (&[10.5, 18.5][..], false)] {
            let map = lanes(40.0, ys, &source, seed);
            let obs: Vec<crate::locate::Obs> =
                map.records().map(crate::locate::Obs::from).collect();
            let start = vec![[20.0, 13.5, 300f64.ln()]];
            let (ps, v) = crate::locate::fit(&obs, start, 60);
            let (after, modes) = crate::locate::mirrored(&obs, &map.config().region, ps.clone(), v);
            if line {
                let (at, worse) = modes[0].expect("a second mode");
                // The fit stays where it was or moves to the image; the other is the mode.
                let other = if (after[0][1] - ps[0][1]).abs() < 1e-9 {
                    7.5
                } else {
                    13.5
                };
                assert!((at.y - other).abs() < 1.0, "seed {seed}: {at:?}");
                assert!((at.x - 20.0).abs() < 1.0, "seed {seed}: {at:?}");
                assert!(worse.abs() < 3.0, "seed {seed}: {worse}");
            } else {
                assert_eq!(modes, [None], "seed {seed}");
                assert_eq!(after, ps);
            }
        }
    }
}

#[test]
fn a_source_the_others_explain_once_refitted_is_dropped_and_real_ones_stay() {
    // One 300 cps source, fitted with a 12 cps companion 1.5 m off (what the greedy search
    // adds where the strong one was first placed wrong): the companion is dropped. A second
    // real source 15 m away stays.
    let cfg = LocateConfig::default();
    for seed in 1..4 {
        for (truth, want) in [
            (&[(20.0, 20.0, 300.0)][..], 1usize),
            (&[(20.0, 20.0, 300.0), (20.0, 35.0, 200.0)][..], 2),
        ] {
            let map = survey(40.0, truth, 6.0, seed);
            let obs: Vec<crate::locate::Obs> =
                map.records().map(crate::locate::Obs::from).collect();
            let mut start: Vec<[f64; 3]> = truth.iter().map(|&(x, y, a)| [x, y, a.ln()]).collect();
            start.push([21.5, 20.0, 12f64.ln()]);
            let (ps, v) = crate::locate::fit(&obs, start, 60);
            assert_eq!(ps.len(), want + 1);
            let (kept, w) = crate::locate::drop_unneeded(&obs, ps, v, cfg.min_lr);
            assert_eq!(kept.len(), want, "seed {seed}: {kept:?}");
            // What is kept is a fit of the rest: no better than with the companion, and
            // within the test's margin of it.
            assert!(
                w >= v - 1e-6 && 2.0 * (w - v) < cfg.min_lr,
                "seed {seed}: {v} {w}"
            );
            for &(x, y, _) in truth {
                assert!(
                    kept.iter().any(|p| (p[0] - x).hypot(p[1] - y) < 1.5),
                    "seed {seed}: {kept:?}"
                );
            }
        }
    }
}

#[test]
fn a_move_ranked_over_the_records_near_it_gains_what_it_gains_over_all() {
    // The ranking's gain of one source over the records within three sensing ranges of it,
    // against the NLL's fall over every record (computed here from two full fits): within
    // a few percent, and the same place to centimetres.
    for seed in 1..4 {
        let map = survey(60.0, &[(30.0, 30.0, 200.0)], 6.0, seed);
        let obs: Vec<crate::locate::Obs> = map.records().map(crate::locate::Obs::from).collect();
        let start = vec![[29.0, 31.0, 150f64.ln()]];
        let background = crate::locate::nll(&obs, &Vec::new());
        let (full, v) = crate::locate::fit(&obs, start.clone(), 60);
        let base: Vec<f64> = map
            .records()
            .map(|r| r.background_cps * r.duration())
            .collect();
        let reach = map.config().performance.range();
        let at = Point::new(29.0, 31.0);
        let (near, gain) = crate::locate::Near::new(&obs, &base, at, 3.0 * reach).fit(start, 60);
        let fall = v - background;
        assert!(fall < -100.0, "seed {seed}: {fall}");
        assert!(
            (gain - fall).abs() < 0.05 * fall.abs(),
            "seed {seed}: {gain} {fall}"
        );
        let d = (near[0][0] - full[0][0]).hypot(near[0][1] - full[0][1]);
        assert!(d < 0.05, "seed {seed}: {d}");
    }
}

/// Point sources `(x, y, activity)`.
type Sources = Vec<(f64, f64, f64)>;

#[test]
fn the_lazy_ranking_finds_what_fitting_every_proposal_every_round_finds() {
    // Surveys that make the search take several rounds: a strong source with a weak one
    // beside it, a close pair, and a line of points standing for spread ground, whose many
    // candidates keep their gains from round to round.
    let strip: Vec<(f64, f64, f64)> = (0..8)
        .map(|k| (12.0 + 4.0 * k as f64, 44.0, 40.0))
        .collect();
    // (sources, lane spacing, seed)
    let cases: [(Sources, f64, u64); 4] = [
        (vec![(20.0, 20.0, 600.0), (26.0, 22.0, 40.0)], 5.0, 11),
        (
            vec![
                (30.0, 30.0, 300.0),
                (33.0, 30.0, 300.0),
                (12.0, 48.0, 150.0),
            ],
            5.0,
            12,
        ),
        (strip.clone(), 5.0, 13),
        (
            [strip, vec![(45.0, 15.0, 500.0), (15.0, 15.0, 90.0)]].concat(),
            8.0,
            14,
        ),
    ];
    let mut found = 0;
    for (truth, lane, seed) in cases {
        let mut map = survey(60.0, &truth, lane, seed);
        let cfg = LocateConfig::default();
        let lazy = crate::locate::search(&mut map, &cfg, &[], true);
        let eager = crate::locate::search(&mut map, &cfg, &[], false);
        assert_eq!(lazy, eager, "seed {seed}: {truth:?}");
        found += lazy.len();
    }
    // Not a vacuous comparison: the searches found several sources in all.
    assert!(found >= 6, "{found}");
}
