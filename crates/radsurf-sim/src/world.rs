//! The ground-truth world: point sources plus background (DESIGN.md "Detector and exposure").

use radsurf_math::exposure::segment_exposure;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Calibration, Point};

/// A ground-truth area of extended contamination: a convex polygon with a uniform surface
/// activity.
#[derive(Debug, Clone, PartialEq)]
pub struct Area {
    /// Where it is.
    pub polygon: ConvexPolygon,
    /// Surface activity, cps at 1 m per square metre.
    pub surface_activity: f64,
}

/// Side of the quadrature squares an area is integrated on, metres: each square's activity
/// sits at its centre. At the 0.5 m standoff a detector right over the area sees the squares'
/// centres no closer than the standoff, so the error stays at the percent level there and far
/// below it a few metres away.
pub const AREA_QUADRATURE_M: f64 = 0.125;

impl Area {
    /// Total activity, cps at 1 m.
    pub fn total(&self) -> f64 {
        self.surface_activity * self.polygon.area()
    }

    /// Quadrature points `(position, activity)` covering the polygon: squares of
    /// [`AREA_QUADRATURE_M`] whose centres lie inside it, rescaled so that they add up to the
    /// exact total.
    pub fn quadrature(&self) -> Vec<(Point, f64)> {
        let (lo, hi) = self.polygon.bounds();
        let h = AREA_QUADRATURE_M;
        let mut pts = Vec::new();
        let mut y = lo.y + h / 2.0;
        while y < hi.y {
            let mut x = lo.x + h / 2.0;
            while x < hi.x {
                let p = Point::new(x, y);
                if self.polygon.contains(p) {
                    pts.push(p);
                }
                x += h;
            }
            y += h;
        }
        let each = self.total() / pts.len().max(1) as f64;
        pts.into_iter().map(|p| (p, each)).collect()
    }
}

/// A ground-truth point source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Source {
    /// Position on the ground.
    pub position: Point,
    /// Activity, counts/s at 1 m for `chi = 1`.
    pub activity: f64,
}

/// When a source (or an area) is there and where (DESIGN.md's `appear_s`, `remove_s`,
/// `path`): present from `appear_s` (inclusive) until `remove_s` (exclusive); at its file
/// position until the path's first waypoint, then moving linearly from waypoint to waypoint,
/// and at the last one after it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Timeline {
    /// Absent before this simulated time, s (`None`: from the start).
    pub appear_s: Option<f64>,
    /// Absent from this simulated time on, s (`None`: never removed).
    pub remove_s: Option<f64>,
    /// Waypoints `(t, position)`, times strictly increasing (empty: it does not move).
    pub path: Vec<(f64, Point)>,
}

impl Timeline {
    /// Whether nothing about it changes in time.
    pub fn is_static(&self) -> bool {
        self.appear_s.is_none() && self.remove_s.is_none() && self.path.len() < 2
    }

    /// Whether it is there at time `t`.
    pub fn present(&self, t: f64) -> bool {
        self.appear_s.is_none_or(|a| t >= a) && self.remove_s.is_none_or(|r| t < r)
    }

    /// Where a source of this timeline whose file position is `home` is at time `t`.
    pub fn position(&self, home: Point, t: f64) -> Point {
        let Some(&(t0, p0)) = self.path.first() else {
            return home;
        };
        if t < t0 {
            return home;
        }
        for w in self.path.windows(2) {
            let ((ta, pa), (tb, pb)) = (w[0], w[1]);
            if t < tb {
                let f = (t - ta) / (tb - ta);
                return pa + (pb - pa) * f;
            }
        }
        self.path.last().map_or(p0, |w| w.1)
    }

    /// The times in `(t0, t1)` at which it appears, is removed or turns at a waypoint.
    fn breaks(&self, t0: f64, t1: f64) -> Vec<f64> {
        let mut out: Vec<f64> = self
            .appear_s
            .into_iter()
            .chain(self.remove_s)
            .chain(self.path.iter().map(|w| w.0))
            .filter(|&t| t > t0 && t < t1)
            .collect();
        out.sort_by(f64::total_cmp);
        out
    }

    /// Whether it moves at some time in `(t0, t1)`.
    fn moves_within(&self, t0: f64, t1: f64) -> bool {
        self.path
            .windows(2)
            .any(|w| w[0].0 < t1 && w[1].0 > t0 && w[0].1 != w[1].1)
    }
}

/// Pieces a record is cut into while a source moves across it, per second of record.
const MOVING_PIECES_PER_S: f64 = 8.0;

/// Point sources, areas of extended contamination and a uniform background.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The sources, and each area's quadrature points as sources.
    sources: Vec<Source>,
    /// Per entry of `sources` that changes in time: its index and timeline (the quadrature
    /// points of an area share the area's).
    timed: Vec<(usize, Timeline)>,
    /// How many of `sources` are true point sources (the rest are area quadrature).
    points: usize,
    /// The areas.
    areas: Vec<Area>,
    /// Background count rate seen by any detector, counts/s.
    background_cps: f64,
}

impl World {
    /// A world with these sources and background.
    pub fn new(sources: Vec<Source>, background_cps: f64) -> Self {
        Self::with_areas(sources, Vec::new(), background_cps)
    }

    /// A world with these sources, areas and background.
    pub fn with_areas(sources: Vec<Source>, areas: Vec<Area>, background_cps: f64) -> Self {
        let points = sources.len();
        let mut all = sources;
        for a in &areas {
            all.extend(
                a.quadrature()
                    .into_iter()
                    .map(|(position, activity)| Source { position, activity }),
            );
        }
        Self {
            sources: all,
            timed: Vec::new(),
            points,
            areas,
            background_cps,
        }
    }

    /// The world with timelines: `sources[i]` follows `sources[i]` of `source_timelines`,
    /// and every quadrature point of area `k` follows `area_timelines[k]` (missing entries
    /// and static timelines change nothing).
    pub fn with_timelines(
        mut self,
        source_timelines: &[Timeline],
        area_timelines: &[Timeline],
    ) -> Self {
        let mut timed = Vec::new();
        for (i, t) in source_timelines.iter().enumerate().take(self.points) {
            if !t.is_static() {
                timed.push((i, t.clone()));
            }
        }
        let mut at = self.points;
        for (k, a) in self.areas.iter().enumerate() {
            let n = a.quadrature().len();
            if let Some(t) = area_timelines.get(k).filter(|t| !t.is_static()) {
                // Areas do not move: only their presence changes.
                let t = Timeline {
                    path: Vec::new(),
                    ..t.clone()
                };
                timed.extend((at..at + n).map(|i| (i, t.clone())));
            }
            at += n;
        }
        self.timed = timed;
        self
    }

    /// Whether anything in it changes in time.
    pub fn changes(&self) -> bool {
        !self.timed.is_empty()
    }

    /// The point sources present at time `t`, where they are then.
    pub fn sources_at(&self, t: f64) -> Vec<Source> {
        (0..self.points)
            .filter_map(|i| {
                let s = self.sources[i];
                match self.timed.iter().find(|(j, _)| *j == i) {
                    None => Some(s),
                    Some((_, tl)) => tl.present(t).then(|| Source {
                        position: tl.position(s.position, t),
                        activity: s.activity,
                    }),
                }
            })
            .collect()
    }

    /// Expected count rate of a detector at rest at `p` at time `t`.
    pub fn rate_at(&self, p: Point, t: f64, cal: Calibration) -> f64 {
        if self.timed.is_empty() {
            return self.rate(p, cal);
        }
        let h2 = cal.standoff_m * cal.standoff_m;
        let mut timed = self.timed.iter().peekable();
        let mut sum = 0.0;
        for (i, s) in self.sources.iter().enumerate() {
            let (q, present) = match timed.peek() {
                Some((j, tl)) if *j == i => {
                    timed.next();
                    (tl.position(s.position, t), tl.present(t))
                }
                _ => (s.position, true),
            };
            if present {
                sum += s.activity / ((p - q).norm_squared() + h2);
            }
        }
        self.background_cps + cal.chi * sum
    }

    /// Expected counts of a detector moving from `p0` at `t0` to `p1` at `t1` at constant
    /// speed: background plus each source's exposure while it is there. A source that
    /// appears, is removed or turns within the interval is integrated piecewise between
    /// those times, and one that moves, over pieces of at most 1/8 s with the source at each
    /// piece's midpoint position.
    pub fn expected_counts_over(
        &self,
        p0: Point,
        p1: Point,
        t0: f64,
        t1: f64,
        cal: Calibration,
    ) -> f64 {
        let dt = t1 - t0;
        if self.timed.is_empty() || dt <= 0.0 {
            return self.expected_counts(p0, p1, dt.max(0.0), cal);
        }
        let at = |t: f64| p0 + (p1 - p0) * ((t - t0) / dt);
        let mut timed = self.timed.iter().peekable();
        let mut sum = 0.0;
        for (i, s) in self.sources.iter().enumerate() {
            let tl = match timed.peek() {
                Some((j, tl)) if *j == i => {
                    timed.next();
                    tl
                }
                _ => {
                    sum += s.activity * segment_exposure(s.position, p0, p1, dt, cal.standoff_m);
                    continue;
                }
            };
            let mut cuts = vec![t0];
            cuts.extend(tl.breaks(t0, t1));
            cuts.push(t1);
            for w in cuts.windows(2) {
                let (a, b) = (w[0], w[1]);
                let mid = 0.5 * (a + b);
                if b <= a || !tl.present(mid) {
                    continue;
                }
                let pieces = if tl.moves_within(a, b) {
                    ((b - a) * MOVING_PIECES_PER_S).ceil().max(1.0) as usize
                } else {
                    1
                };
                let step = (b - a) / pieces as f64;
                for k in 0..pieces {
                    let (ta, tb) = (a + step * k as f64, a + step * (k + 1) as f64);
                    let q = tl.position(s.position, 0.5 * (ta + tb));
                    sum +=
                        s.activity * segment_exposure(q, at(ta), at(tb), tb - ta, cal.standoff_m);
                }
            }
        }
        self.background_cps * dt + cal.chi * sum
    }

    /// The areas.
    pub fn areas(&self) -> &[Area] {
        &self.areas
    }

    /// The point sources.
    pub fn sources(&self) -> &[Source] {
        &self.sources[..self.points]
    }

    /// Expected count rate of a detector at rest at `p`.
    pub fn rate(&self, p: Point, cal: Calibration) -> f64 {
        let h2 = cal.standoff_m * cal.standoff_m;
        self.background_cps
            + cal.chi
                * self
                    .sources
                    .iter()
                    .map(|s| s.activity / ((p - s.position).norm_squared() + h2))
                    .sum::<f64>()
    }

    /// Expected counts of a detector moving from `p0` to `p1` at constant speed over `dt`
    /// seconds: background plus each source's closed-form exposure.
    pub fn expected_counts(&self, p0: Point, p1: Point, dt: f64, cal: Calibration) -> f64 {
        self.background_cps * dt
            + cal.chi
                * self
                    .sources
                    .iter()
                    .map(|s| s.activity * segment_exposure(s.position, p0, p1, dt, cal.standoff_m))
                    .sum::<f64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn an_area_counts_as_its_integral() {
        // A 4 m x 2 m patch of 3 cps/m²: 24 cps in all. Far away it looks like a point
        // source of 24 cps at its centre; the rate right above its middle is the integral
        // of 3 / (r^2 + h^2) over the rectangle, computed here by a fine midpoint rule.
        let patch = Area {
            polygon: ConvexPolygon::rectangle(Point::new(10.0, 10.0), Point::new(14.0, 12.0))
                .unwrap(),
            surface_activity: 3.0,
        };
        assert_relative_eq!(patch.total(), 24.0, epsilon = 1e-12);
        let q: f64 = patch.quadrature().iter().map(|p| p.1).sum();
        assert_relative_eq!(q, 24.0, epsilon = 1e-9);
        let cal = Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 0.0,
        };
        let w = World::with_areas(Vec::new(), vec![patch], 0.0);
        assert!(w.sources().is_empty());
        let far = Point::new(112.0, 11.0);
        assert_relative_eq!(
            w.rate(far, cal),
            24.0 / (100.0f64.powi(2) + 0.25),
            max_relative = 1e-3
        );
        let n = 800;
        let mut exact = 0.0;
        for a in 0..n {
            for b in 0..n / 2 {
                let x = 10.0 + 4.0 * (a as f64 + 0.5) / n as f64;
                let y = 10.0 + 2.0 * (b as f64 + 0.5) / (n / 2) as f64;
                let d2 = (x - 12.0).powi(2) + (y - 11.0).powi(2);
                exact += 3.0 * (4.0 / n as f64) * (2.0 / (n / 2) as f64) / (d2 + 0.25);
            }
        }
        assert_relative_eq!(
            w.rate(Point::new(12.0, 11.0), cal),
            exact,
            max_relative = 0.01
        );
    }

    #[test]
    fn a_timed_source_counts_only_while_it_is_there_and_where_it_is() {
        let cal = Calibration {
            chi: 0.8,
            standoff_m: 0.5,
            background_cps: 0.0,
        };
        let src = Source {
            position: Point::new(3.0, 4.0),
            activity: 100.0,
        };
        let tl = Timeline {
            appear_s: Some(10.3),
            remove_s: Some(40.0),
            path: vec![
                (12.0, Point::new(3.0, 4.0)),
                (20.0, Point::new(7.0, 0.0)),
                (30.0, Point::new(7.0, 6.0)),
            ],
        };
        assert!(!tl.present(10.0) && tl.present(10.3) && tl.present(39.9) && !tl.present(40.0));
        assert_eq!(tl.position(src.position, 5.0), Point::new(3.0, 4.0));
        assert_eq!(tl.position(src.position, 16.0), Point::new(5.0, 2.0));
        assert_eq!(tl.position(src.position, 25.0), Point::new(7.0, 3.0));
        assert_eq!(tl.position(src.position, 99.0), Point::new(7.0, 6.0));
        let w = World::new(vec![src], 2.0).with_timelines(&[tl], &[]);
        assert!(w.changes());
        assert!(w.sources_at(5.0).is_empty());
        assert_eq!(w.sources_at(16.0)[0].position, Point::new(5.0, 2.0));
        // A detector driving past while the source appears and moves: the counts are the
        // integral of the rate at each instant, by a fine midpoint rule over time.
        let (p0, p1, t0, t1) = (Point::new(0.0, 1.0), Point::new(9.0, 2.0), 9.0, 24.0);
        let n = 200_000;
        let mut want = 0.0;
        for k in 0..n {
            let t = t0 + (t1 - t0) * (k as f64 + 0.5) / n as f64;
            let p = p0 + (p1 - p0) * ((t - t0) / (t1 - t0));
            want += w.rate_at(p, t, cal) * (t1 - t0) / n as f64;
        }
        assert_relative_eq!(
            w.expected_counts_over(p0, p1, t0, t1, cal),
            want,
            max_relative = 2e-3
        );
        // A static world reads as before, to the bit.
        let still = World::new(vec![src], 2.0);
        assert_eq!(
            still.expected_counts_over(p0, p1, t0, t1, cal),
            still.expected_counts(p0, p1, t1 - t0, cal)
        );
    }

    #[test]
    fn expected_counts_agree_with_integrating_the_rate() {
        let w = World::new(
            vec![
                Source {
                    position: Point::new(3.0, 4.0),
                    activity: 100.0,
                },
                Source {
                    position: Point::new(-2.0, 1.0),
                    activity: 40.0,
                },
            ],
            2.0,
        );
        let cal = Calibration {
            chi: 0.8,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        let (p0, p1, dt) = (Point::new(0.0, 0.0), Point::new(4.0, 3.0), 5.0);
        let n = 100_000;
        let integral: f64 = (0..n)
            .map(|i| {
                let t = (f64::from(i) + 0.5) / f64::from(n);
                w.rate(p0 + (p1 - p0) * t, cal) * dt / f64::from(n)
            })
            .sum();
        assert_relative_eq!(
            w.expected_counts(p0, p1, dt, cal),
            integral,
            max_relative = 1e-7
        );
    }
}
