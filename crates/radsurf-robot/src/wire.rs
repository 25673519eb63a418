//! The conversion between the map's records and the wire's: the same fields, in two crates
//! because the map may not depend on the wire format.

use crate::{Destination, Outgoing, Robot};
use radsurf_map::Record;
use radsurf_proto::{Message, Sealed, SignedRecord, WireRecord};

impl Robot {
    /// Seals a message as this robot at `now`.
    pub(crate) fn seal(&mut self, now: f64, to: Destination, message: Message) -> Outgoing {
        let sealed = Sealed::seal(
            message,
            self.cfg.id,
            now,
            self.counter,
            self.gate.swarm(),
            &self.cfg.identity,
        );
        self.counter += 1;
        self.signatures += 1;
        Outgoing { to, sealed }
    }

    /// Seals a reply to a query (a snapshot chunk, telemetry) as this robot at `now`.
    pub fn seal_reply(&mut self, now: f64, message: Message) -> Sealed {
        self.seal(now, Destination::Broadcast, message).sealed
    }

    /// Signs one of this robot's own records.
    pub(crate) fn sign(&mut self, r: &Record) -> SignedRecord {
        self.signatures += 1;
        SignedRecord::sign(to_wire(r), self.gate.swarm(), &self.cfg.identity)
    }
}

/// A conversion between the two record types, from the one list of their shared fields (a
/// field added to one and not the other is a compile error here).
macro_rules! same_fields {
    ($(#[$doc:meta])* $name:ident: $from:ty => $to:ident) => {
        $(#[$doc])*
        pub fn $name(r: &$from) -> $to {
            $to {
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
    };
}

same_fields!(
    /// A map record as a wire record (same fields).
    to_wire: Record => WireRecord
);
same_fields!(
    /// A wire record as a map record (same fields).
    from_wire: WireRecord => Record
);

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
