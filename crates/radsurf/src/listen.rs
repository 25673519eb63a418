//! What the operator's tools hear, verified as the robots verify it: a sample counts only
//! when it came on its sender's key, under a valid seal of a roster robot, fresh and not a
//! replay; a record only under its origin's signature; a plan only under the operator's.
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

    /// The records whose origin's signature holds (the others counted by kind).
    fn verified(&mut self, rs: Vec<SignedRecord>) -> Vec<SignedRecord> {
        let mut ok = Vec::with_capacity(rs.len());
        for r in rs {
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
        let on = match self.keys.parse(key)? {
            Key::Command | Key::Alive(_) => return None,
            k => k.robot()?,
        };
        self.open_reply(on, payload, now)
    }

    /// As [`Listener::open`], for a query's reply from robot `from`.
    pub fn open_reply(&mut self, from: u32, payload: &[u8], now: f64) -> Option<(u32, Message)> {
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
            Message::Records(rs) => Some((sender, Message::Records(self.verified(rs)))),
            Message::Update { state, records } => Some((
                sender,
                Message::Update {
                    state,
                    records: self.verified(records),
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
