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

/// Point sources, areas of extended contamination and a uniform background.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The sources, and each area's quadrature points as sources.
    sources: Vec<Source>,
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
            points,
            areas,
            background_cps,
        }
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
