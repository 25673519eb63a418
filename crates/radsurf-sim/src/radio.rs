//! A simulated radio: range, loss and latency, decided by a pure hash so that the lockstep
//! simulator and simulated daemons decide alike.

use radsurf_math::measurement::{splitmix64, unit_interval, SPLITMIX_GAMMA};
use radsurf_math::Point;

/// The radio between two robots: range, loss, latency. Pure: whether message `key` from `a`
/// to `b` arrives is a function of the run's seed, the key and the positions only, so the
/// lockstep simulator and simulated daemons decide alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Radio {
    /// Range within which two robots hear each other.
    pub range_m: f64,
    /// Loss probability within range.
    pub loss: f64,
    /// One-way latency, seconds.
    pub latency_s: f64,
    /// The run's seed.
    pub seed: u64,
}

impl Radio {
    /// Whether `a` and `b` are within range.
    pub fn in_range(&self, a: Point, b: Point) -> bool {
        (a - b).norm_squared() <= self.range_m * self.range_m
    }

    /// The delivery latency of message `key` from `a` to `b`, or `None` if it is not
    /// delivered (out of range or lost).
    pub fn deliver(&self, a: Point, b: Point, key: u64) -> Option<f64> {
        if !self.in_range(a, b) {
            return None;
        }
        if self.loss > 0.0 {
            let u = unit_interval(mix(self.seed ^ mix(key)));
            if u < self.loss {
                return None;
            }
        }
        Some(self.latency_s)
    }
}

/// One SplitMix64 step from state `z`: advance by the gamma, then mix.
fn mix(z: u64) -> u64 {
    splitmix64(z.wrapping_add(SPLITMIX_GAMMA))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radio_is_pure_and_respects_range_and_loss() {
        let r = Radio {
            range_m: 30.0,
            loss: 0.25,
            latency_s: 0.02,
            seed: 9,
        };
        let (a, b, far) = (
            Point::new(0.0, 0.0),
            Point::new(20.0, 0.0),
            Point::new(31.0, 0.0),
        );
        assert_eq!(r.deliver(a, far, 1), None);
        let delivered = (0..10_000u64)
            .filter(|&k| r.deliver(a, b, k).is_some())
            .count();
        // Binomial(10000, 0.75): standard deviation about 43.
        assert!((delivered as f64 - 7500.0).abs() < 250.0, "{delivered}");
        for k in 0..100 {
            assert_eq!(r.deliver(a, b, k), r.deliver(a, b, k));
        }
        assert_eq!(Radio { loss: 0.0, ..r }.deliver(a, b, 5), Some(0.02));
    }
}
