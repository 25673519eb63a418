//! Measurement records (DESIGN.md "Measurement update"): what one robot's detector counted
//! over one pose segment, with the calibration needed to interpret it.

use radsurf_math::{Calibration, Reading};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The key of a record in the grow-only set: origin robot and its sequence number.
pub type RecordKey = (u32, u64);

/// One measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Robot that measured.
    pub origin: u32,
    /// Its sequence number, from 0, one per record it makes.
    pub seq: u64,
    /// Start time, simulated seconds.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// Position at `t0`, metres.
    pub p0: [f64; 2],
    /// Position at `t1`.
    pub p1: [f64; 2],
    /// Counts.
    pub counts: u64,
    /// Detector efficiency.
    pub chi: f64,
    /// Detector height over the ground.
    pub standoff_m: f64,
    /// Calibrated background rate.
    pub background_cps: f64,
}

/// Why a record is refused (it is then not merged and the map is unchanged).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RecordError {
    /// A number is NaN or infinite.
    #[error("record {0:?}: non-finite field `{1}`")]
    NonFinite(RecordKey, &'static str),
    /// The interval is empty, reversed or implausibly long.
    #[error("record {0:?}: interval [{1}, {2}] must have 0 < t1 - t0 <= {MAX_DURATION_S} s")]
    Interval(RecordKey, f64, f64),
    /// Efficiency or standoff not positive, or a negative background.
    #[error("record {0:?}: calibration out of range (chi {1}, standoff {2}, background {3})")]
    Calibration(RecordKey, f64, f64, f64),
    /// Faster than any robot drives.
    #[error("record {0:?}: segment of {1:.1} m in {2} s is faster than {MAX_SPEED_MPS} m/s")]
    Speed(RecordKey, f64, f64),
    /// More counts than any detector registers.
    #[error("record {0:?}: {1} counts in {2} s exceeds {MAX_CPS} counts/s")]
    Counts(RecordKey, u64, f64),
}

/// Longest interval one record may cover.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Fastest plausible robot.
pub const MAX_SPEED_MPS: f64 = 100.0;
/// Highest plausible count rate.
pub const MAX_CPS: f64 = 1e9;

impl Record {
    /// The record robot `origin` makes, as its `seq`-th, of a detector's `reading` with
    /// calibration `cal`.
    pub fn measured(origin: u32, seq: u64, reading: &Reading, cal: Calibration) -> Self {
        let s = reading.segment;
        Self {
            origin,
            seq,
            t0: s.t0,
            t1: s.t1,
            p0: [s.p0.x, s.p0.y],
            p1: [s.p1.x, s.p1.y],
            counts: reading.counts,
            chi: cal.chi,
            standoff_m: cal.standoff_m,
            background_cps: cal.background_cps,
        }
    }

    /// The set key.
    pub fn key(&self) -> RecordKey {
        (self.origin, self.seq)
    }

    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.t1 - self.t0
    }

    /// Checks that the record can be merged without producing nonsense.
    pub fn validate(&self) -> Result<(), RecordError> {
        let k = self.key();
        for (name, v) in [
            ("t0", self.t0),
            ("t1", self.t1),
            ("p0.x", self.p0[0]),
            ("p0.y", self.p0[1]),
            ("p1.x", self.p1[0]),
            ("p1.y", self.p1[1]),
            ("chi", self.chi),
            ("standoff_m", self.standoff_m),
            ("background_cps", self.background_cps),
        ] {
            if !v.is_finite() {
                return Err(RecordError::NonFinite(k, name));
            }
        }
        let dt = self.duration();
        if !(dt > 0.0 && dt <= MAX_DURATION_S) {
            return Err(RecordError::Interval(k, self.t0, self.t1));
        }
        if !(self.chi > 0.0 && self.standoff_m > 0.0 && self.background_cps >= 0.0) {
            return Err(RecordError::Calibration(
                k,
                self.chi,
                self.standoff_m,
                self.background_cps,
            ));
        }
        let len = ((self.p1[0] - self.p0[0]).powi(2) + (self.p1[1] - self.p0[1]).powi(2)).sqrt();
        if len > MAX_SPEED_MPS * dt {
            return Err(RecordError::Speed(k, len, dt));
        }
        if self.counts as f64 > MAX_CPS * dt {
            return Err(RecordError::Counts(k, self.counts, dt));
        }
        Ok(())
    }

    /// The canonical bytes that identify a record's content: fixed little-endian layout,
    /// independent of any wire encoding. Two records are the same record exactly when these
    /// bytes are equal.
    pub fn canonical_bytes(&self) -> [u8; 92] {
        let mut b = [0u8; 92];
        b[0..4].copy_from_slice(&self.origin.to_le_bytes());
        b[4..12].copy_from_slice(&self.seq.to_le_bytes());
        let fields = [
            self.t0, self.t1, self.p0[0], self.p0[1], self.p1[0], self.p1[1],
        ];
        for (i, v) in fields.iter().enumerate() {
            b[12 + 8 * i..20 + 8 * i].copy_from_slice(&v.to_bits().to_le_bytes());
        }
        b[60..68].copy_from_slice(&self.counts.to_le_bytes());
        b[68..76].copy_from_slice(&self.chi.to_bits().to_le_bytes());
        b[76..84].copy_from_slice(&self.standoff_m.to_bits().to_le_bytes());
        b[84..92].copy_from_slice(&self.background_cps.to_bits().to_le_bytes());
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Record {
        Record {
            origin: 1,
            seq: 0,
            t0: 0.0,
            t1: 1.0,
            p0: [0.0, 0.0],
            p1: [1.0, 0.0],
            counts: 5,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn validation_refuses_nonsense() {
        assert!(sample().validate().is_ok());
        let bad = [
            Record {
                t1: f64::NAN,
                ..sample()
            },
            Record {
                t1: 0.0,
                ..sample()
            },
            Record {
                t1: -1.0,
                ..sample()
            },
            Record {
                chi: 0.0,
                ..sample()
            },
            Record {
                standoff_m: -1.0,
                ..sample()
            },
            Record {
                background_cps: -0.1,
                ..sample()
            },
            Record {
                p1: [1000.0, 0.0],
                ..sample()
            },
            Record {
                counts: u64::MAX,
                ..sample()
            },
            Record {
                p0: [f64::INFINITY, 0.0],
                ..sample()
            },
        ];
        for r in bad {
            assert!(r.validate().is_err(), "{r:?}");
        }
    }

    #[test]
    fn canonical_bytes_distinguish_content() {
        let a = sample();
        let b = Record {
            counts: 6,
            ..sample()
        };
        assert_ne!(a.canonical_bytes(), b.canonical_bytes());
        assert_eq!(a.canonical_bytes(), sample().canonical_bytes());
    }
}
