//! What a detector measures over a stretch of motion: the data that the hardware interfaces
//! (`radsurf-sim::hardware`), the brain (`radsurf-robot`) and the map's records share.
//!
//! They live here, in the one crate every other crate depends on, so that there is one
//! [`Reading`] type from the detector driver to the brain.

use crate::Point;

/// A stretch of motion at constant velocity (zero for turning in place), as odometry reports
/// it: what the detector's counts are attributed to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start time, simulated seconds.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// Position at `t0`.
    pub p0: Point,
    /// Position at `t1`.
    pub p1: Point,
}

impl Segment {
    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.t1 - self.t0
    }
    /// Distance travelled.
    pub fn length(&self) -> f64 {
        (self.p1 - self.p0).norm()
    }
}

/// Counts over one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The segment as odometry reported it.
    pub segment: Segment,
    /// Counts registered during it.
    pub counts: u64,
}

/// A detector's calibration, carried in every measurement record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Efficiency.
    pub chi: f64,
    /// Height over the ground.
    pub standoff_m: f64,
    /// Background count rate.
    pub background_cps: f64,
}

/// SplitMix64's output function: a fast, well-mixed, pure hash of a 64-bit word (Steele,
/// Lea and Flood 2014). The radio model hashes message keys with it and the random strategy
/// steps its state through it; it draws nothing by itself.
pub fn splitmix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The golden-ratio increment of SplitMix64's state.
pub const SPLITMIX_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// A uniform number in `[0, 1)` from the top 53 bits of a 64-bit word.
pub fn unit_interval(z: u64) -> f64 {
    (z >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // The reference generator (Vigna's splitmix64.c) seeded with 1234567: its first
        // outputs are the state advanced by the gamma, then mixed.
        let mut state: u64 = 1_234_567;
        let mut next = || {
            state = state.wrapping_add(SPLITMIX_GAMMA);
            splitmix64(state)
        };
        assert_eq!(next(), 6_457_827_717_110_365_317);
        assert_eq!(next(), 3_203_168_211_198_807_973);
        assert_eq!(next(), 9_817_491_932_198_370_423);
    }

    #[test]
    fn unit_interval_is_half_open() {
        assert_eq!(unit_interval(0), 0.0);
        assert!(unit_interval(u64::MAX) < 1.0);
    }

    #[test]
    fn segments_measure_time_and_distance() {
        let s = Segment {
            t0: 1.0,
            t1: 3.5,
            p0: Point::new(0.0, 0.0),
            p1: Point::new(3.0, 4.0),
        };
        assert_eq!(s.duration(), 2.5);
        assert_eq!(s.length(), 5.0);
    }
}
