//! The tick: readings become own records, stale neighbours go, the mode follows the plan
//! and the map, and the controller asks for a velocity, saturated and kept in the region.

use crate::{control, Actions, Destination, Robot};
use radsurf_map::{Patrol, Record};
use radsurf_math::{Point, Reading, Vector};
use radsurf_proto::{Message, Mode, MAX_BATCH, UPDATE_RECORDS};

impl Robot {
    /// One control step at time `now`, at `position`, with the readings since the last tick.
    pub fn on_tick(&mut self, now: f64, position: Point, readings: &[Reading]) -> Actions {
        self.position = position;
        self.now = now;
        // A robot that finished and stands at the rally point measures no more, so that the
        // swarm's maps come to rest and agree.
        let resting = self.mode == Mode::Complete && (position - self.cfg.rally).norm() < 1.0;
        let readings = if resting || self.resuming {
            &[][..]
        } else {
            readings
        };
        for rd in readings {
            let r = Record::measured(self.cfg.id, self.seq, rd, self.cfg.calibration);
            let signed = self.sign(&r);
            if self.absorb(&r, signed.sig).is_ok() {
                self.seq += 1;
                self.pending.push(signed);
            }
        }
        if let Some(t) = self.tracker.as_mut() {
            t.step();
        }
        let timeout = self.cfg.timings.neighbour_timeout_s;
        self.neighbours.retain(|_, n| now - n.heard <= timeout);
        self.mode = if self.plan.recalled {
            Mode::Recalled
        } else if self.plan.paused {
            Mode::Paused
        } else if self.check_complete() {
            if self.plan.persistent && self.tracker.is_some() {
                Mode::Patrolling
            } else {
                Mode::Complete
            }
        } else {
            Mode::Surveying
        };
        // Persistent monitoring (joint model), once the map is complete: ground whose last
        // visit has aged comes back into the density, at the pace one pass of the robot's
        // cell takes. While work is left (first, or after a change uncleared ground), the
        // robot surveys as ever.
        let patrol = (self.mode == Mode::Patrolling).then(|| Patrol {
            now,
            revisit_s: self.revisit_s(),
        });
        if let Some(t) = self.tracker.as_mut() {
            t.set_patrol(patrol);
        }
        let velocity = match self.mode {
            Mode::Paused => Vector::zeros(),
            Mode::Recalled | Mode::Complete => self.towards(self.cfg.rally),
            Mode::Surveying | Mode::Patrolling => {
                let cell = self.cell();
                let v = control::velocity(self, cell.as_ref());
                self.keep_inside(v)
            }
        };
        if velocity.norm() > 1e-9 {
            self.heading = Some(velocity.y.atan2(velocity.x));
        }
        let mut messages = Vec::new();
        let state_due = now - self.last_state >= self.cfg.timings.state_period_s;
        if state_due && self.pending.len() <= UPDATE_RECORDS {
            // The usual announcement: state and the records made since the last one, under
            // one seal. Records wait for it (at most a state period) rather than going out
            // under seals of their own: each seal costs every peer a verification.
            self.last_state = now;
            let state = self.state(now);
            let records = std::mem::take(&mut self.pending);
            messages.push(self.seal(
                now,
                Destination::Broadcast,
                Message::Update { state, records },
            ));
        } else if self.pending.len() > UPDATE_RECORDS {
            // More than an update holds (a burst of readings): batches now, state when due.
            let pending = std::mem::take(&mut self.pending);
            for chunk in pending.chunks(MAX_BATCH) {
                messages.push(self.seal(
                    now,
                    Destination::Broadcast,
                    Message::Records(chunk.to_vec()),
                ));
            }
            if state_due {
                self.last_state = now;
                let s = self.state(now);
                messages.push(self.seal(now, Destination::Broadcast, Message::State(s)));
            }
        }
        if self.plan_dirty {
            self.plan_dirty = false;
            if let Some(p) = self.signed_plan.clone() {
                messages.push(self.seal(now, Destination::Broadcast, Message::Plan(p)));
            }
        }
        Actions { velocity, messages }
    }

    /// The patrol's revisit period: the time one robot takes to pass within sensing range of
    /// every point of its Voronoi cell (lanes twice the sensing range apart at top speed),
    /// seconds.
    fn revisit_s(&self) -> f64 {
        let area = self.cell().map_or_else(|| self.region.area(), |c| c.area());
        area / (self.cfg.max_speed.max(1e-9) * 2.0 * self.cfg.range_m.max(1e-9))
    }

    /// Velocity to a point at top speed (slowing to arrive exactly).
    pub(crate) fn towards(&self, target: Point) -> Vector {
        let d = target - self.position;
        let n = d.norm();
        if n < 1e-9 {
            Vector::zeros()
        } else {
            d * (self.cfg.max_speed.min(n) / n)
        }
    }

    /// Saturates to the top speed and keeps one second of travel inside the region.
    fn keep_inside(&self, v: Vector) -> Vector {
        let n = v.norm();
        let v = if n > self.cfg.max_speed {
            v * (self.cfg.max_speed / n)
        } else {
            v
        };
        let end = self.region.project(self.position + v);
        end - self.position
    }
}

#[cfg(test)]
mod tests {
    use crate::test_support::{config, park};
    use crate::{Robot, Strategy};
    use radsurf_math::Point;
    use radsurf_proto::{Command, Message, Mode};

    #[test]
    fn surfing_moves_toward_the_information_left() {
        let mut r = Robot::new(config(Strategy::Surf), Point::new(30.0, 30.0)).unwrap();
        // Measure long enough west of the robot that the west is finished; the east is not.
        let mut rs = Vec::new();
        for (k, y) in [22.0, 26.0, 30.0, 34.0, 38.0].into_iter().enumerate() {
            rs.extend(park(Point::new(24.0, y), 30, 30.0 * k as f64));
        }
        let a = r.on_tick(200.0, Point::new(30.0, 30.0), &rs);
        assert!(
            a.velocity.x > 0.5 * a.velocity.norm(),
            "velocity {:?} does not point east",
            a.velocity
        );
        assert!(a.velocity.norm() <= 1.0 + 1e-12);
        // It announced its records and its state, under one seal.
        assert_eq!(a.messages.len(), 1);
        assert!(matches!(a.messages[0].message(), Message::Update { .. }));
        assert_eq!(a.messages[0].message().records().len(), rs.len());
        assert_eq!(a.messages[0].message().state().map(|s| s.id), Some(1));
        // Between states, new records wait for the next one rather than take seals of
        // their own.
        let between = park(Point::new(31.0, 30.0), 2, 198.0);
        let c = r.on_tick(200.5, Point::new(30.0, 30.0), &between);
        assert!(c.messages.is_empty(), "sent {} messages", c.messages.len());
        let d = r.on_tick(201.0, Point::new(30.0, 30.0), &[]);
        assert_eq!(d.messages.len(), 1);
        assert_eq!(d.messages[0].message().records().len(), between.len());
        assert!(d.messages[0].message().state().is_some());
        // More records than an update holds go as batches, and the state alone.
        let many: Vec<_> = (0..4)
            .flat_map(|k| {
                park(
                    Point::new(60.0, 20.0 + k as f64),
                    100,
                    300.0 + 100.0 * k as f64,
                )
            })
            .collect();
        let b = r.on_tick(700.0, Point::new(30.0, 30.0), &many);
        let kinds: Vec<&str> = b
            .messages
            .iter()
            .map(|m| match m.message() {
                Message::Records(_) => "records",
                Message::State(_) => "state",
                _ => "other",
            })
            .collect();
        assert_eq!(kinds, ["records", "records", "state"]);
        let sent: usize = b.messages.iter().map(|m| m.message().records().len()).sum();
        assert_eq!(sent, many.len());
    }

    #[test]
    fn recall_sends_the_robot_to_the_rally_point() {
        let mut r = Robot::new(config(Strategy::Lawnmower), Point::new(30.0, 30.0)).unwrap();
        assert!(r
            .on_plan(
                1.0,
                &crate::test_support::plan(&r, 1.0, Command::Recall),
                true
            )
            .unwrap());
        let a = r.on_tick(1.0, Point::new(30.0, 30.0), &[]);
        assert_eq!(r.mode(), Mode::Recalled);
        assert!(a.velocity.x < 0.0 && a.velocity.y < 0.0);
    }
}
