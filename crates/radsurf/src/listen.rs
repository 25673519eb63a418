//! What the operator's tools hear, verified as the robots verify it: a sample counts only
//! when it came on its sender's key, under a valid seal of a roster robot, fresh and not a
//! replay; a record only under its origin's signature (or, in an update from its origin, that
//! update's seal, which covers it); a plan only under the operator's.
//! Everything else is counted by kind and shown, never believed.

use radsurf_proto::keys::{Key, Keys};
use radsurf_proto::trust::{Gate, Refused, SignedRoster, Windows};
use radsurf_proto::{decode, Message, Sealed, SignedRecord};
use std::collections::BTreeMap;

/// A verifying listener.
#[derive(Debug)]
pub struct Listener {
    /// The swarm's keys.
    keys: Keys,
    /// The trust check, with the robots' own tolerances.
    gate: Gate,
    /// Samples not believed, by kind.
    pub ignored: BTreeMap<&'static str, u64>,
}

impl Listener {
    /// A listener for the swarm of `roster`, whose simulated clock runs `time_scale` times
    /// the wall clock (the tolerances are the daemons' defaults, in wall seconds).
    pub fn new(keys: Keys, roster: SignedRoster, time_scale: f64) -> anyhow::Result<Self> {
        let gate = Gate::new(
            roster,
            Windows {
                max_age_s: 300.0 * time_scale,
                max_skew_s: 30.0 * time_scale,
            },
        )?;
        Ok(Self {
            keys,
            gate,
            ignored: BTreeMap::new(),
        })
    }

    /// The records whose origin's signature holds (the others counted by kind). Those of
    /// origin `sealed_by`, in whose valid seal they came, need no second check: the tools
    /// pass no record on. Those `held` says the caller already holds, the same bytes, are
    /// dropped unchecked: they would change nothing.
    fn verified(
        &mut self,
        rs: Vec<SignedRecord>,
        sealed_by: Option<u32>,
        held: &dyn Fn(&SignedRecord) -> bool,
    ) -> Vec<SignedRecord> {
        let mut ok = Vec::with_capacity(rs.len());
        for r in rs {
            if held(&r) {
                continue;
            }
            if sealed_by == Some(r.record.origin) {
                ok.push(r);
                continue;
            }
            match self.gate.check_record(&r) {
                Ok(()) => ok.push(r),
                Err(e) => {
                    *self.ignored.entry(e.kind()).or_default() += 1;
                }
            }
        }
        ok
    }

    fn ignore(&mut self, r: Refused) -> Option<(u32, Message)> {
        *self.ignored.entry(r.kind()).or_default() += 1;
        None
    }

    /// The sender and message of a sample on `key` at simulated time `now`, if it is to be
    /// believed; records inside without their origin's signature are removed.
    pub fn open(&mut self, key: &str, payload: &[u8], now: f64) -> Option<(u32, Message)> {
        self.open_skipping(key, payload, now, &|_| false)
    }

    /// [`open`](Self::open), with the records `held` says the caller already holds (the
    /// same bytes) dropped before their signatures are checked: a tool that merges every
    /// record hears most of them again in the robots' anti-entropy answers to each other.
    pub fn open_skipping(
        &mut self,
        key: &str,
        payload: &[u8],
        now: f64,
        held: &dyn Fn(&SignedRecord) -> bool,
    ) -> Option<(u32, Message)> {
        let on = match self.keys.parse(key)? {
            Key::Command | Key::Alive(_) => return None,
            k => k.robot()?,
        };
        self.open_reply_skipping(on, payload, now, held)
    }

    /// As [`Listener::open`], for a query's reply from robot `from`.
    pub fn open_reply(&mut self, from: u32, payload: &[u8], now: f64) -> Option<(u32, Message)> {
        self.open_reply_skipping(from, payload, now, &|_| false)
    }

    fn open_reply_skipping(
        &mut self,
        from: u32,
        payload: &[u8],
        now: f64,
        held: &dyn Fn(&SignedRecord) -> bool,
    ) -> Option<(u32, Message)> {
        let sealed = match decode::<Sealed>(payload) {
            Ok(s) => s,
            Err(e) => return self.ignore(Refused::Undecodable(e.to_string())),
        };
        if sealed.sender != from {
            return self.ignore(Refused::WrongKey {
                key: from,
                sender: sealed.sender,
            });
        }
        if let Err(e) = self.gate.open(&sealed, now) {
            return self.ignore(e);
        }
        let sender = sealed.sender;
        match sealed.message {
            Message::State(s) | Message::Update { state: s, .. } if s.id != sender => {
                self.ignore(Refused::Impersonation {
                    sender,
                    claimed: s.id,
                })
            }
            Message::Records(rs) => Some((sender, Message::Records(self.verified(rs, None, held)))),
            Message::Update { state, records } => Some((
                sender,
                Message::Update {
                    state,
                    records: self.verified(records, Some(sender), held),
                },
            )),
            Message::Plan(p) => match self.gate.check_plan(&p, now, false) {
                Ok(()) => Some((sender, Message::Plan(p))),
                Err(e) => self.ignore(e),
            },
            m => Some((sender, m)),
        }
    }

    /// The swarm's keys.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// Samples not believed, in all.
    pub fn ignored_total(&self) -> u64 {
        self.ignored.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use radsurf_proto::trust::{Identity, Roster};
    use radsurf_proto::{encode, Mode, State, WireRecord};

    fn identity(id: u32) -> Identity {
        Identity::from_seed([id as u8; 32])
    }

    fn record(origin: u32, seq: u64) -> WireRecord {
        WireRecord {
            origin,
            seq,
            t0: seq as f64,
            t1: seq as f64 + 1.0,
            p0: [1.0, 1.0],
            p1: [2.0, 1.0],
            counts: 3,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    fn state(id: u32) -> State {
        State {
            id,
            t: 1.0,
            position: [1.0, 1.0],
            mode: Mode::Surveying,
            plan_version: 0,
            digest: [0; 32],
            versions: Vec::new(),
            records: 0,
            fraction_at_target: 0.0,
            escapes: 0,
            refused: 0,
            equivocators: Vec::new(),
            refused_plan: None,
            alarms: 0,
            changes: Vec::new(),
        }
    }

    #[test]
    fn records_in_their_origins_update_ride_its_seal_and_others_are_checked() {
        let operator = identity(100);
        let roster = Roster {
            swarm: "test".into(),
            operator: operator.public(),
            robots: [1, 2].iter().map(|&i| (i, identity(i).public())).collect(),
        }
        .sign(&operator)
        .unwrap();
        let keys = Keys::new("test").unwrap();
        let mut l = Listener::new(keys.clone(), roster, 1.0).unwrap();
        let good = |o: u32, s: u64| SignedRecord::sign(record(o, s), "test", &identity(o));
        let broken = |o: u32, s: u64| {
            let mut r = good(o, s);
            r.sig.0[0] ^= 1;
            r
        };
        // Robot 1's update: its own records pass on the seal (even one whose own signature
        // would not hold: robot 1's key vouched for it); robot 2's broken one does not.
        let update = Message::Update {
            state: state(1),
            records: vec![good(1, 0), broken(1, 1), good(2, 0), broken(2, 1)],
        };
        let sealed = Sealed::seal(update, 1, 1.0, 0, "test", &identity(1));
        let (_, m) = l.open_reply(1, &encode(&sealed), 1.0).unwrap();
        let kept: Vec<(u32, u64)> = m
            .records()
            .iter()
            .map(|r| (r.record.origin, r.record.seq))
            .collect();
        assert_eq!(kept, [(1, 0), (1, 1), (2, 0)]);
        assert_eq!(l.ignored_total(), 1);
        // A batch of records is checked record by record, whoever sends it.
        let batch = Message::Records(vec![good(1, 2), broken(1, 3)]);
        let sealed = Sealed::seal(batch, 1, 1.0, 1, "test", &identity(1));
        let (_, m) = l.open_reply(1, &encode(&sealed), 1.0).unwrap();
        assert_eq!(m.records().len(), 1);
        assert_eq!(l.ignored_total(), 2);
        // Records the caller holds are dropped unchecked (a broken copy of one is not even
        // counted: it would change nothing); the others are checked as ever.
        let batch = Message::Records(vec![good(1, 4), broken(1, 5), broken(2, 6)]);
        let sealed = Sealed::seal(batch, 1, 1.0, 2, "test", &identity(1));
        let held = |r: &SignedRecord| r.record.seq <= 5;
        let key = keys.records(1);
        let (_, m) = l.open_skipping(&key, &encode(&sealed), 1.0, &held).unwrap();
        assert!(m.records().is_empty(), "{m:?}");
        assert_eq!(l.ignored_total(), 3);
    }
}
