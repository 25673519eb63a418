//! A simulated radiation counter: Poisson counts of a [`World`]'s expected counts.

use crate::hardware::{Calibration, Detector, Reading, Segment};
use crate::world::World;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Poisson};

/// A Poisson counter in a simulated [`World`], with its own seeded random stream.
#[derive(Debug, Clone)]
pub struct SimDetector {
    /// The ground truth it counts.
    world: World,
    /// Its calibration (the truth uses the same values).
    calibration: Calibration,
    /// Its random stream: seeded per robot so that runs repeat.
    rng: StdRng,
}

impl SimDetector {
    /// A detector for robot `robot` of a run seeded with `seed`.
    pub fn new(world: World, calibration: Calibration, seed: u64, robot: u32) -> Self {
        let rng = StdRng::seed_from_u64(
            seed ^ (u64::from(robot).wrapping_mul(0x9e37_79b9_7f4a_7c15)) ^ 0xd7,
        );
        Self {
            world,
            calibration,
            rng,
        }
    }
}

impl Detector for SimDetector {
    fn calibration(&self) -> Calibration {
        self.calibration
    }

    fn integrate(&mut self, reported: Segment, actual: Segment) -> Reading {
        let mean = self.world.expected_counts_over(
            actual.p0,
            actual.p1,
            actual.t0,
            actual.t1,
            self.calibration,
        );
        let counts = if mean > 0.0 {
            Poisson::new(mean)
                .map(|p| p.sample(&mut self.rng) as u64)
                .unwrap_or(0)
        } else {
            0
        };
        Reading {
            segment: reported,
            counts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Source, World};
    use radsurf_math::Point;

    fn cal() -> Calibration {
        Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn counts_are_poisson_with_the_right_mean() {
        let world = World::new(
            vec![Source {
                position: Point::new(50.0, 50.0),
                activity: 400.0,
            }],
            2.0,
        );
        let mut det = SimDetector::new(world.clone(), cal(), 7, 1);
        let seg = Segment {
            t0: 0.0,
            t1: 1.0,
            p0: Point::new(45.0, 48.0),
            p1: Point::new(46.0, 48.0),
        };
        let mean = world.expected_counts(seg.p0, seg.p1, 1.0, cal());
        let n = 20_000;
        let xs: Vec<f64> = (0..n)
            .map(|_| det.integrate(seg, seg).counts as f64)
            .collect();
        let m = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
        // Standard error of the mean is sqrt(mean/n); allow 5 of them. The dispersion index
        // of a Poisson sample has standard error about sqrt(2/n).
        assert!(
            (m - mean).abs() < 5.0 * (mean / n as f64).sqrt(),
            "mean {m} vs {mean}"
        );
        assert!(
            (var / m - 1.0).abs() < 5.0 * (2.0 / n as f64).sqrt(),
            "dispersion {}",
            var / m
        );
        // Same seed and robot: same counts; another robot: another stream.
        let mut a = SimDetector::new(world.clone(), cal(), 7, 1);
        let mut b = SimDetector::new(world.clone(), cal(), 7, 1);
        let mut c = SimDetector::new(world, cal(), 7, 2);
        let ra: Vec<u64> = (0..50).map(|_| a.integrate(seg, seg).counts).collect();
        let rb: Vec<u64> = (0..50).map(|_| b.integrate(seg, seg).counts).collect();
        let rc: Vec<u64> = (0..50).map(|_| c.integrate(seg, seg).counts).collect();
        assert_eq!(ra, rb);
        assert_ne!(ra, rc);
    }
}
