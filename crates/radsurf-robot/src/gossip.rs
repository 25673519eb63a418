//! Gossip and anti-entropy: states heard build the neighbour table; a peer whose digest
//! differs is asked for the ranges it holds and we lack; requests are served from any
//! origin's records, in batches, with their origins' signatures; records heard are merged
//! when their origin's signature holds (or, in an update from their origin, its seal); the
//! operator's plans spread.
//!
//! Every message passes the trust check first ([`Robot::on_message`]).

use crate::wire::from_wire;
use crate::{Destination, Neighbour, Outgoing, Robot};
use radsurf_map::Merged;
use radsurf_math::Point;
use radsurf_proto::trust::Refused;
use radsurf_proto::{Message, Range, Sealed, State, MAX_BATCH};

impl Robot {
    /// Handles a sealed message from a peer at `now`; returns replies. A message that fails
    /// the trust check (unknown sender, bad seal, stale, replayed, content in another
    /// robot's name), and every record in it without its origin's valid signature (or its
    /// origin's seal), changes nothing and is counted and kept for the log.
    pub fn on_message(&mut self, now: f64, sealed: &Sealed) -> Vec<Outgoing> {
        if sealed.sender == self.cfg.id {
            // Our own echo (only we hold our key); nothing to learn.
            return Vec::new();
        }
        if let Err(e) = self.gate.open(sealed, now) {
            self.keep(e);
            return Vec::new();
        }
        let sender = sealed.sender;
        let drafts = match &sealed.message {
            Message::State(s) | Message::Update { state: s, .. } if s.id != sender => {
                Err(Refused::Impersonation {
                    sender,
                    claimed: s.id,
                })
            }
            Message::Request { from, .. } if *from != sender => Err(Refused::Impersonation {
                sender,
                claimed: *from,
            }),
            Message::Stats(_) => Err(Refused::Unexpected("stats")),
            msg => Ok(self.on_trusted(now, sender, msg)),
        };
        match drafts {
            Ok(d) => d.into_iter().map(|(to, m)| self.seal(now, to, m)).collect(),
            Err(e) => {
                self.note(e);
                Vec::new()
            }
        }
    }

    /// Handles a message from `sender` that passed the trust check; returns the replies to
    /// seal.
    fn on_trusted(&mut self, now: f64, sender: u32, msg: &Message) -> Vec<(Destination, Message)> {
        match msg {
            Message::State(s) => self.on_state(now, s),
            Message::Update { state, records } => {
                // The records first: the state's digest and versions include them.
                self.on_records(records, Some(sender));
                self.on_state(now, state)
            }
            Message::Records(rs) => {
                self.on_records(rs, None);
                Vec::new()
            }
            Message::Request { from, to, ranges } => self.on_request(*from, *to, ranges),
            Message::Plan(p) => {
                // A refused plan is counted and kept by `on_plan`; an invalid one (signed by
                // the operator, but not a usable plan) changes nothing either.
                let _ = self.on_plan(now, p, false);
                Vec::new()
            }
            Message::Stats(_) => Vec::new(),
        }
    }

    /// A peer's state: the neighbour table, anti-entropy, a newer plan pushed back.
    fn on_state(&mut self, now: f64, s: &State) -> Vec<(Destination, Message)> {
        let mut out = Vec::new();
        let position = Point::new(s.position[0], s.position[1]);
        if !(position.x.is_finite() && position.y.is_finite()) {
            return out;
        }
        // A peer knows how far our own records went: never reuse those numbers.
        if let Some(&(_, p)) = s.versions.iter().find(|(o, _)| *o == self.cfg.id) {
            self.seq = self.seq.max(p);
        }
        self.resuming = false;
        let last_request = self
            .neighbours
            .get(&s.id)
            .map_or(f64::NEG_INFINITY, |n| n.last_request);
        let n = Neighbour {
            position,
            heard: s.t.min(now),
            mode: s.mode,
            plan_version: s.plan_version,
            digest: s.digest,
            versions: s.versions.clone(),
            last_request,
        };
        self.neighbours.insert(s.id, n);
        if s.digest != self.map.digest() && now - last_request >= self.cfg.timings.request_period_s
        {
            // The peer's own records came with this state (an update), so what is missing
            // is not on its way from it. (Asking only for what it held one state earlier
            // saved requests but made the default 4-robot mission 18% longer: records
            // reach robots out of each other's radio range by these requests.)
            let ranges = self.missing_from(&s.versions);
            if !ranges.is_empty() {
                if let Some(n) = self.neighbours.get_mut(&s.id) {
                    n.last_request = now;
                }
                out.push((
                    Destination::Peer(s.id),
                    Message::Request {
                        from: self.cfg.id,
                        to: s.id,
                        ranges,
                    },
                ));
            }
        }
        if s.plan_version < self.plan.version {
            if let Some(p) = self.signed_plan.clone() {
                out.push((Destination::Peer(s.id), Message::Plan(p)));
            }
        }
        out
    }

    /// Records heard: those not held exactly are checked against their origin's key, then
    /// merged. In an update from their origin (`sealed_by`), whose seal has just been checked
    /// over them, their own signatures are checked only before they are passed on
    /// ([`Robot::on_request`]): most records arrive that way, and a second check of what the
    /// origin's key already vouched for was half of what trust cost a daemon.
    fn on_records(&mut self, rs: &[radsurf_proto::SignedRecord], sealed_by: Option<u32>) {
        for r in rs {
            if self.holds(r) {
                continue;
            }
            let key = (r.record.origin, r.record.seq);
            let sealed = sealed_by == Some(r.record.origin);
            if !sealed {
                if let Err(e) = self.gate.check_record(r) {
                    self.note(e);
                    continue;
                }
            }
            match self.absorb(&from_wire(&r.record), r.sig) {
                Ok(Merged::New | Merged::Replaced) => {
                    if sealed {
                        self.unchecked.insert(key);
                    } else {
                        self.unchecked.remove(&key);
                    }
                }
                Ok(Merged::Duplicate | Merged::Conflicting) => {}
                Err(_) => self.refused += 1,
            }
        }
    }

    /// A request addressed to us: any origin's records we hold in the ranges asked for,
    /// with their signatures, in batches.
    fn on_request(&mut self, from: u32, to: u32, ranges: &[Range]) -> Vec<(Destination, Message)> {
        let mut out = Vec::new();
        if to != self.cfg.id {
            return out;
        }
        let mut batch = Vec::new();
        let mut served = 0usize;
        // Records taken on their origin's seal whose own signature does not hold.
        let mut bad = Vec::new();
        'ranges: for rg in ranges {
            for r in self.map.range(rg.origin, rg.from, rg.to) {
                let key = (r.origin, r.seq);
                let Some(&sig) = self.sigs.get(&key) else {
                    continue;
                };
                let sr = radsurf_proto::SignedRecord {
                    record: crate::to_wire(r),
                    sig,
                };
                // Taken on its origin's seal: its own signature is what the peer will check,
                // once. One that does not hold is the origin's fault: it is not passed on
                // (nor checked again).
                if self.unchecked.remove(&key) {
                    if let Err(e) = self.gate.check_record(&sr) {
                        self.sigs.remove(&key);
                        bad.push(e);
                        continue;
                    }
                }
                batch.push(sr);
                served += 1;
                if batch.len() == MAX_BATCH {
                    out.push((
                        Destination::Peer(from),
                        Message::Records(std::mem::take(&mut batch)),
                    ));
                }
                if served >= 4 * MAX_BATCH {
                    break 'ranges;
                }
            }
        }
        for e in bad {
            self.note(e);
        }
        if !batch.is_empty() {
            out.push((Destination::Peer(from), Message::Records(batch)));
        }
        out
    }

    /// Ranges a peer advertising `versions` holds and we lack, at most `4 * MAX_BATCH` records.
    fn missing_from(&self, versions: &[(u32, u64)]) -> Vec<Range> {
        let mut out = Vec::new();
        let mut budget = 4 * MAX_BATCH as u64;
        for &(origin, upto) in versions {
            for (from, to) in self.map.missing(origin, upto) {
                let to = to.min(from + budget);
                out.push(Range { origin, from, to });
                budget -= to - from;
                if budget == 0 {
                    return out;
                }
            }
        }
        out
    }

    /// Our state message.
    pub fn state(&mut self, now: f64) -> State {
        // As of the last refresh: the cells heard of since then are refreshed when the robot
        // looks there or when they could complete the region.
        let stats = self.map.stats_as_refreshed();
        State {
            id: self.cfg.id,
            t: now,
            position: [self.position.x, self.position.y],
            mode: self.mode,
            plan_version: self.plan.version,
            digest: self.map.digest(),
            versions: self.map.version_vector().into_iter().collect(),
            records: stats.records as u64,
            fraction_at_target: if self.tracker.is_some() {
                self.fraction_done()
            } else {
                stats.fraction_at_target
            },
            escapes: self.ctl.escapes,
            refused: self.refused(),
            equivocators: self.equivocators.iter().copied().collect(),
            refused_plan: self.refused_plan.clone(),
            alarms: self.tracker.as_ref().map_or(0, |t| t.alarms().len() as u64),
            changes: self.tracker.as_ref().map_or_else(Vec::new, |t| {
                let a = t.alarms();
                a[a.len().saturating_sub(radsurf_proto::CHANGES_IN_STATE)..]
                    .iter()
                    .map(|a| radsurf_proto::ChangeSeen {
                        raised_s: a.raised_s,
                        since_s: a.change.t_s,
                        at: [a.focus.x, a.focus.y],
                        rise: a.change.kind == radsurf_map::ChangeKind::Rise,
                    })
                    .collect()
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::test_support::{pair, park};
    use crate::Destination;
    use radsurf_math::Point;
    use radsurf_proto::Message;

    #[test]
    fn an_update_brings_a_peers_records_and_state_under_one_seal() {
        use crate::test_support::identity;
        use radsurf_proto::trust::Refused;
        use radsurf_proto::Sealed;
        let (mut a, mut b) = pair();
        let out = a.on_tick(
            10.0,
            Point::new(10.0, 10.0),
            &park(Point::new(10.0, 10.0), 10, 0.0),
        );
        assert_eq!(out.messages.len(), 1);
        let replies = b.on_message(10.0, &out.messages[0].sealed);
        assert!(replies.is_empty(), "{replies:?}");
        assert_eq!(b.map().digest(), a.map().digest());
        assert!(b.neighbours().contains_key(&1));
        // An update whose state names another robot is refused whole.
        let Message::Update { mut state, records } = out.messages[0].message().clone() else {
            panic!("not an update")
        };
        state.id = 1;
        let (_, mut c) = pair();
        let posing = Sealed::seal(
            Message::Update { state, records },
            3,
            10.0,
            0,
            "test",
            &identity(3),
        );
        c.on_message(10.0, &posing);
        assert!(c.map().is_empty());
        assert!(c.neighbours().is_empty());
        assert_eq!(
            c.take_refusals().0,
            vec![Refused::Impersonation {
                sender: 3,
                claimed: 1
            }]
        );
    }

    #[test]
    fn records_taken_on_their_origins_seal_are_checked_before_they_are_passed_on() {
        use crate::test_support::identity;
        use radsurf_proto::trust::Refused;
        use radsurf_proto::{Range, Sealed};
        let (mut a, mut b) = pair();
        let out = a.on_tick(
            10.0,
            Point::new(10.0, 10.0),
            &park(Point::new(10.0, 10.0), 10, 0.0),
        );
        let Message::Update { state, records } = out.messages[0].message().clone() else {
            panic!("not an update")
        };
        assert!(!records.is_empty());
        let checks = b.signature_counts().1;
        b.on_message(10.0, &out.messages[0].sealed);
        // The seal alone was checked: robot 1's key vouched for its own records in it.
        assert_eq!(b.signature_counts().1, checks + 1);
        assert_eq!(b.map().digest(), a.map().digest());
        // Asked for them, b checks each record's own signature once, then passes it on.
        let ask = |counter: u64| {
            Sealed::seal(
                Message::Request {
                    from: 3,
                    to: 2,
                    ranges: vec![Range {
                        origin: 1,
                        from: 0,
                        to: 100,
                    }],
                },
                3,
                11.0,
                counter,
                "test",
                &identity(3),
            )
        };
        let served = |replies: &[crate::Outgoing]| -> usize {
            replies
                .iter()
                .map(|o| o.message().records().len())
                .sum::<usize>()
        };
        let replies = b.on_message(11.0, &ask(0));
        assert_eq!(served(&replies), records.len());
        let after = b.signature_counts().1;
        assert_eq!(after, checks + 2 + records.len() as u64);
        let replies = b.on_message(11.0, &ask(1));
        assert_eq!(served(&replies), records.len());
        assert_eq!(b.signature_counts().1, after + 1, "checked again");
        // A record whose own signature does not hold, in its origin's valid update: merged on
        // the seal, but never passed on, and noted.
        let (_, mut c) = pair();
        let mut broken = records.clone();
        broken[0].sig.0[0] ^= 1;
        let update = Sealed::seal(
            Message::Update {
                state,
                records: broken,
            },
            1,
            10.0,
            0,
            "test",
            &identity(1),
        );
        c.on_message(10.0, &update);
        assert_eq!(c.map().digest(), a.map().digest());
        assert!(c.take_refusals().0.is_empty());
        let replies = c.on_message(11.0, &ask(0));
        assert_eq!(served(&replies), records.len() - 1);
        let origin = records[0].record.origin;
        let seq = records[0].record.seq;
        assert_eq!(
            c.take_refusals().0,
            vec![Refused::BadRecord { origin, seq }]
        );
        let replies = c.on_message(11.0, &ask(1));
        assert_eq!(served(&replies), records.len() - 1);
        assert!(c.take_refusals().0.is_empty(), "noted once");
    }

    #[test]
    fn anti_entropy_fills_the_gaps_of_a_peer() {
        let (mut a, mut b) = pair();
        a.on_tick(
            10.0,
            Point::new(10.0, 10.0),
            &park(Point::new(10.0, 10.0), 10, 0.0),
        );
        let state = a.state(10.0);
        let state = a.seal(10.0, Destination::Broadcast, Message::State(state));
        let replies = b.on_message(11.0, &state.sealed);
        let request = replies
            .iter()
            .find(|m| matches!(m.message(), Message::Request { .. }))
            .expect("b asks for what it lacks");
        assert_eq!(request.to, Destination::Peer(1));
        let served = a.on_message(11.0, &request.sealed);
        for m in &served {
            b.on_message(11.0, &m.sealed);
        }
        assert_eq!(a.map().digest(), b.map().digest());
        assert_eq!(b.refused(), 0);
    }

    #[test]
    fn forged_replayed_and_impersonating_messages_change_nothing() {
        use crate::test_support::identity;
        use radsurf_proto::trust::Refused;
        use radsurf_proto::{Sealed, SignedRecord, WireRecord};
        let (mut a, mut b) = pair();
        let rec = |seq, counts| WireRecord {
            origin: 1,
            seq,
            t0: 1.0,
            t1: 2.0,
            p0: [10.0, 10.0],
            p1: [11.0, 10.0],
            counts,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        let digest = b.map().digest();
        // Robot 1's record signed by robot 2, in robot 2's valid seal: dropped.
        let forged = SignedRecord::sign(rec(0, 500_000), "test", &identity(2));
        let s = Sealed::seal(
            Message::Records(vec![forged]),
            2,
            1.0,
            0,
            "test",
            &identity(2),
        );
        a.on_message(1.0, &s);
        // A ghost robot 7 (not in the roster), and robot 2 speaking as robot 1.
        let ghost = Sealed::seal(Message::Records(vec![]), 7, 1.0, 0, "test", &identity(7));
        b.on_message(1.0, &ghost);
        let st = a.state(1.0);
        let posing = Sealed::seal(Message::State(st), 3, 1.0, 1, "test", &identity(3));
        b.on_message(1.0, &posing);
        assert!(b.neighbours().is_empty());
        assert_eq!(b.map().digest(), digest);
        let kinds: Vec<&str> = b.take_refusals().0.iter().map(Refused::kind).collect();
        assert_eq!(kinds, ["unknown_sender", "impersonation"]);
        assert_eq!(
            a.take_refusals().0,
            vec![Refused::BadRecord { origin: 1, seq: 0 }]
        );
        // A real message passes once; the same bytes again are a replay.
        let real = SignedRecord::sign(rec(0, 3), "test", &identity(1));
        let s = Sealed::seal(
            Message::Records(vec![real]),
            1,
            2.0,
            0,
            "test",
            &identity(1),
        );
        b.on_message(2.0, &s);
        b.on_message(2.5, &s);
        assert_eq!(b.map().len(), 1);
        assert_eq!(b.take_refusals().0, vec![Refused::Replayed(1)]);
        // Robot 1 signs another record under the same number: it equivocates.
        let other = SignedRecord::sign(rec(0, 4), "test", &identity(1));
        let s = Sealed::seal(
            Message::Records(vec![other]),
            1,
            3.0,
            1,
            "test",
            &identity(1),
        );
        b.on_message(3.0, &s);
        assert_eq!(b.map().len(), 1);
        assert!(b.equivocators().contains(&1));
        assert_eq!(b.state(3.0).equivocators, vec![1]);
        // Whichever arrived first, the same record is kept (the map's fixed rule).
        let (_, mut c) = pair();
        let c_first = Sealed::seal(
            Message::Records(vec![other, real]),
            1,
            4.0,
            2,
            "test",
            &identity(1),
        );
        c.on_message(4.0, &c_first);
        assert_eq!(c.map().digest(), b.map().digest());
        // Robot 1 sends the record c holds again: nothing changes, nothing is refused;
        // a copy with its start moved under the held signature is a bad record.
        let held = c.signed_records().next().unwrap();
        let mut moved = held;
        moved.record.t0 -= 0.5;
        let relay = Sealed::seal(
            Message::Records(vec![held, moved]),
            1,
            5.0,
            3,
            "test",
            &identity(1),
        );
        let before = c.map().digest();
        c.take_refusals();
        c.on_message(5.0, &relay);
        assert_eq!(c.map().digest(), before);
        assert_eq!(
            c.take_refusals().0,
            vec![Refused::BadRecord { origin: 1, seq: 0 }]
        );
    }
}
