//! Gossip and anti-entropy: states heard build the neighbour table; a peer whose digest
//! differs is asked for the ranges it holds and we lack; requests are served from any
//! origin's records, in batches; records heard are merged; plans spread.

use crate::wire::{from_wire, to_wire};
use crate::{Destination, Neighbour, Outgoing, Robot};
use radsurf_math::Point;
use radsurf_proto::{Message, Range, State, MAX_BATCH};

impl Robot {
    /// Handles a message from a peer; returns replies.
    pub fn on_message(&mut self, now: f64, msg: &Message) -> Vec<Outgoing> {
        let mut out = Vec::new();
        match msg {
            Message::State(s) => {
                if s.id == self.cfg.id {
                    return out;
                }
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
                if s.digest != self.map.digest()
                    && now - last_request >= self.cfg.timings.request_period_s
                {
                    let ranges = self.missing_from(&s.versions);
                    if !ranges.is_empty() {
                        if let Some(n) = self.neighbours.get_mut(&s.id) {
                            n.last_request = now;
                        }
                        out.push(Outgoing {
                            to: Destination::Peer(s.id),
                            message: Message::Request {
                                from: self.cfg.id,
                                to: s.id,
                                ranges,
                            },
                        });
                    }
                }
                if s.plan_version < self.plan.version {
                    out.push(Outgoing {
                        to: Destination::Peer(s.id),
                        message: Message::Plan(self.plan.clone()),
                    });
                }
            }
            Message::Records(rs) => {
                for r in rs {
                    if self.absorb(&from_wire(r)).is_err() {
                        self.refused += 1;
                    }
                }
            }
            Message::Request { from, to, ranges } => {
                if *to != self.cfg.id {
                    return out;
                }
                let mut batch = Vec::new();
                let mut served = 0usize;
                'ranges: for rg in ranges {
                    for r in self.map.range(rg.origin, rg.from, rg.to) {
                        batch.push(to_wire(r));
                        served += 1;
                        if batch.len() == MAX_BATCH {
                            out.push(Outgoing {
                                to: Destination::Peer(*from),
                                message: Message::Records(std::mem::take(&mut batch)),
                            });
                        }
                        if served >= 4 * MAX_BATCH {
                            break 'ranges;
                        }
                    }
                }
                if !batch.is_empty() {
                    out.push(Outgoing {
                        to: Destination::Peer(*from),
                        message: Message::Records(batch),
                    });
                }
            }
            Message::Plan(p) => {
                // An invalid plan from a peer is ignored.
                let _ = self.adopt(p.clone());
            }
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
    fn anti_entropy_fills_the_gaps_of_a_peer() {
        let (mut a, mut b) = pair();
        a.on_tick(
            10.0,
            Point::new(10.0, 10.0),
            &park(Point::new(10.0, 10.0), 10, 0.0),
        );
        let state = Message::State(a.state(10.0));
        let replies = b.on_message(10.0, &state);
        let request = replies
            .iter()
            .find(|m| matches!(m.message, Message::Request { .. }))
            .expect("b asks for what it lacks");
        assert_eq!(request.to, Destination::Peer(1));
        let served = a.on_message(10.0, &request.message);
        for m in &served {
            b.on_message(10.0, &m.message);
        }
        assert_eq!(a.map().digest(), b.map().digest());
    }
}
