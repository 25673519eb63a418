//! The conversion between the map's records and the wire's: the same fields, in two crates
//! because the map may not depend on the wire format.

use radsurf_map::Record;
use radsurf_proto::WireRecord;

/// A map record as a wire record (same fields).
pub fn to_wire(r: &Record) -> WireRecord {
    WireRecord {
        origin: r.origin,
        seq: r.seq,
        t0: r.t0,
        t1: r.t1,
        p0: r.p0,
        p1: r.p1,
        counts: r.counts,
        chi: r.chi,
        standoff_m: r.standoff_m,
        background_cps: r.background_cps,
    }
}

/// A wire record as a map record (same fields).
pub fn from_wire(r: &WireRecord) -> Record {
    Record {
        origin: r.origin,
        seq: r.seq,
        t0: r.t0,
        t1: r.t1,
        p0: r.p0,
        p1: r.p1,
        counts: r.counts,
        chi: r.chi,
        standoff_m: r.standoff_m,
        background_cps: r.background_cps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_cross_the_wire_unchanged() {
        let r = Record {
            origin: 3,
            seq: 17,
            t0: 1.5,
            t1: 2.5,
            p0: [1.0, 2.0],
            p1: [1.5, 2.25],
            counts: 42,
            chi: 0.8,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        assert_eq!(from_wire(&to_wire(&r)), r);
    }
}
