//! The ground-truth world: point sources plus background (DESIGN.md "Detector and exposure").

use radsurf_math::exposure::segment_exposure;
use radsurf_math::{Calibration, Point};

/// A ground-truth point source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Source {
    /// Position on the ground.
    pub position: Point,
    /// Activity, counts/s at 1 m for `chi = 1`.
    pub activity: f64,
}

/// Point sources and a uniform background.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The sources.
    sources: Vec<Source>,
    /// Background count rate seen by any detector, counts/s.
    background_cps: f64,
}

impl World {
    /// A world with these sources and background.
    pub fn new(sources: Vec<Source>, background_cps: f64) -> Self {
        Self {
            sources,
            background_cps,
        }
    }

    /// The sources.
    pub fn sources(&self) -> &[Source] {
        &self.sources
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
