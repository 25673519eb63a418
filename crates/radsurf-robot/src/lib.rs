//! The robot's brain, sans-IO (DESIGN.md "Density, objective and control law").
//!
//! A [`Robot`] takes inputs — a tick with the time, its position and the detector's readings
//! since the last tick; messages from peers; operator commands — and returns actions: a
//! velocity for the drive and messages to send. It holds its own merged map, a table of the
//! neighbours it hears, computes its bounded Voronoi cell from them and steers by the
//! information-surfing law (or a baseline strategy). It touches no network, clock, disk or
//! thread: the daemon and the lockstep simulator drive the very same code.
#![deny(missing_docs)]

mod control;

use radsurf_map::{Map, MapConfig, Record};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::voronoi::{bounded_cell, Site};
use radsurf_math::{Point, Prior, Vector};
use radsurf_proto::{Command, Message, Mode, Plan, Range, State, WireRecord, MAX_BATCH};
use std::collections::BTreeMap;

pub use control::Strategy;

/// A robot's fixed parameters.
#[derive(Debug, Clone)]
pub struct RobotConfig {
    /// Unique id, > 0.
    pub id: u32,
    /// The initial plan's region.
    pub region: ConvexPolygon,
    /// Map cell side.
    pub cell_size: f64,
    /// Activity prior.
    pub prior: Prior,
    /// Sensing range `R`.
    pub range_m: f64,
    /// Initial target entropy, bits.
    pub target_bits: f64,
    /// Controller.
    pub strategy: Strategy,
    /// Gain of the gradient law, dimensionless: the velocity is `gain * max_speed` times
    /// `∂H/∂p` over the gradient on a sharp edge between unmeasured and finished ground.
    pub gain: f64,
    /// Drive top speed.
    pub max_speed: f64,
    /// Drive top turn rate, rad/s (the drive turns in place, then drives): an escape's
    /// nearest cell is the nearest in travel time.
    pub max_turn_rate: f64,
    /// Where to go when complete or recalled.
    pub rally: Point,
    /// Detector efficiency.
    pub chi: f64,
    /// Detector height.
    pub standoff_m: f64,
    /// Calibrated background.
    pub background_cps: f64,
    /// Radio range: neighbours farther than this are not used for the Voronoi cell.
    pub radio_range_m: f64,
    /// A neighbour not heard for this long is dropped.
    pub neighbour_timeout_s: f64,
    /// State is sent this often.
    pub state_period_s: f64,
    /// Anti-entropy requests to one neighbour at most this often.
    pub request_period_s: f64,
    /// Below this fraction of the top speed the gradient counts as stagnant (with gain 1:
    /// below this fraction of the gradient on a sharp edge of unmeasured ground).
    pub stagnation_fraction: f64,
    /// Seed of the random strategy.
    pub seed: u64,
}

/// Counts over one segment, as the shell hands them over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Start time.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// Position at `t0`.
    pub p0: Point,
    /// Position at `t1`.
    pub p1: Point,
    /// Counts.
    pub counts: u64,
}

/// Where a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Destination {
    /// Every robot in radio range.
    Broadcast,
    /// One robot.
    Peer(u32),
}

/// A message to send.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Destination.
    pub to: Destination,
    /// Content.
    pub message: Message,
}

/// What a tick asks of the shell.
#[derive(Debug, Clone, PartialEq)]
pub struct Actions {
    /// Velocity for the drive (already saturated and kept inside the region).
    pub velocity: Vector,
    /// Messages to send.
    pub messages: Vec<Outgoing>,
}

/// What the robot knows of a neighbour.
#[derive(Debug, Clone, PartialEq)]
pub struct Neighbour {
    /// Last reported position.
    pub position: Point,
    /// When it was last heard (its own timestamp).
    pub heard: f64,
    /// Its mode.
    pub mode: Mode,
    /// Its plan version.
    pub plan_version: u64,
    /// Its digest.
    pub digest: [u8; 32],
    /// Its version vector.
    pub versions: Vec<(u32, u64)>,
    /// When we last asked it for records.
    pub last_request: f64,
}

/// Errors building a robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotError(pub String);

impl std::fmt::Display for RobotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RobotError {}

/// The brain.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Fixed parameters.
    cfg: RobotConfig,
    /// The plan in force.
    plan: Plan,
    /// The plan's region as a polygon.
    region: ConvexPolygon,
    /// The plan's focus zone.
    focus: Option<(ConvexPolygon, f64)>,
    /// Performance function of the detector.
    perf: Performance,
    /// The merged map.
    map: Map,
    /// Own position (from odometry).
    position: Point,
    /// Direction of the last velocity asked of the drive, radians: where the robot faces.
    heading: Option<f64>,
    /// Mode.
    mode: Mode,
    /// Next own sequence number.
    seq: u64,
    /// Neighbours heard.
    neighbours: BTreeMap<u32, Neighbour>,
    /// Own records not yet broadcast.
    pending: Vec<WireRecord>,
    /// When state was last sent.
    last_state: f64,
    /// Controller state.
    ctl: control::ControlState,
    /// Records refused as invalid (from peers), for diagnostics.
    refused: u64,
    /// Plan messages must go out when a newer plan arrives.
    plan_dirty: bool,
    /// Time of the last tick.
    now: f64,
    /// Restarted from disk and not yet told by a peer how far its own sequence numbers went:
    /// it makes no records meanwhile, so that none reuses a number peers already hold.
    resuming: bool,
}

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

fn polygon(v: &[[f64; 2]]) -> Result<ConvexPolygon, RobotError> {
    let pts: Vec<Point> = v.iter().map(|p| Point::new(p[0], p[1])).collect();
    ConvexPolygon::new(&pts).map_err(|e| RobotError(format!("region: {e}")))
}

impl Robot {
    /// A robot at `start` with the scenario's initial plan (version 0).
    pub fn new(cfg: RobotConfig, start: Point) -> Result<Self, RobotError> {
        let perf = Performance::new(cfg.range_m).map_err(|e| RobotError(e.to_string()))?;
        let plan = Plan {
            version: 0,
            region: cfg.region.vertices().iter().map(|p| [p.x, p.y]).collect(),
            focus: None,
            target_bits: cfg.target_bits,
            paused: false,
            recalled: false,
        };
        let map = Map::new(MapConfig {
            region: cfg.region.clone(),
            cell_size: cfg.cell_size,
            prior: cfg.prior,
            performance: perf,
            target_bits: cfg.target_bits,
        })
        .map_err(|e| RobotError(e.to_string()))?;
        Ok(Self {
            region: cfg.region.clone(),
            focus: None,
            perf,
            map,
            position: start,
            heading: None,
            mode: Mode::Surveying,
            seq: 0,
            neighbours: BTreeMap::new(),
            pending: Vec::new(),
            last_state: f64::NEG_INFINITY,
            ctl: control::ControlState::new(cfg.seed, cfg.id),
            refused: 0,
            plan_dirty: false,
            now: 0.0,
            resuming: false,
            plan,
            cfg,
        })
    }

    /// Its id.
    pub fn id(&self) -> u32 {
        self.cfg.id
    }
    /// Its mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// The plan in force.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }
    /// Its map.
    pub fn map(&self) -> &Map {
        &self.map
    }
    /// Its map, for queries that refresh it.
    pub fn map_mut(&mut self) -> &mut Map {
        &mut self.map
    }
    /// Its position.
    pub fn position(&self) -> Point {
        self.position
    }
    /// Stagnation escapes so far.
    pub fn escapes(&self) -> u64 {
        self.ctl.escapes
    }
    /// Records from peers refused as invalid.
    pub fn refused(&self) -> u64 {
        self.refused
    }
    /// The neighbour table.
    pub fn neighbours(&self) -> &BTreeMap<u32, Neighbour> {
        &self.neighbours
    }

    /// Its current Voronoi cell (region clipped by the neighbours within radio range).
    pub fn cell(&self) -> Option<ConvexPolygon> {
        let me = Site {
            id: u64::from(self.cfg.id),
            pos: self.position,
        };
        let sites: Vec<Site> = self
            .neighbours
            .iter()
            .filter(|(_, n)| (n.position - self.position).norm() <= self.cfg.radio_range_m)
            .map(|(&id, n)| Site {
                id: u64::from(id),
                pos: n.position,
            })
            .collect();
        bounded_cell(&self.region, me, &sites)
    }

    /// Forgets a neighbour at once (its liveliness token vanished: the process died), so
    /// that its area goes to the others without waiting for the staleness timeout.
    pub fn forget(&mut self, id: u32) {
        self.neighbours.remove(&id);
    }

    /// Restores records from disk (a restart): merges them and continues this robot's own
    /// sequence numbers after the highest one held. Returns how many were new.
    pub fn restore(&mut self, records: &[WireRecord]) -> usize {
        let rs: Vec<Record> = records.iter().map(from_wire).collect();
        let (added, errors) = self.map.merge_all(&rs);
        self.refused += errors.len() as u64;
        let own_max = self
            .map
            .range(self.cfg.id, 0, u64::MAX)
            .map(|r| r.seq + 1)
            .max()
            .unwrap_or(0);
        self.seq = self.seq.max(own_max);
        self.resuming = own_max > 0;
        added
    }

    /// Whether the robot waits, after a restart, to hear from a peer before measuring.
    pub fn resuming(&self) -> bool {
        self.resuming
    }

    /// Stops waiting for peers after a restart (the shell calls this when none answered in
    /// time: the journal is then the best knowledge there is).
    pub fn end_resume(&mut self) {
        self.resuming = false;
    }

    /// Where this robot's last own record ended, if it has one (to resume after a restart).
    pub fn last_position(&self) -> Option<Point> {
        self.map
            .range(self.cfg.id, 0, u64::MAX)
            .max_by_key(|r| r.seq)
            .map(|r| Point::new(r.p1[0], r.p1[1]))
    }

    /// Applies an operator command as plan `version` (ignored unless newer than the plan in
    /// force). Returns whether it was adopted.
    pub fn on_command(&mut self, version: u64, cmd: &Command) -> Result<bool, RobotError> {
        if version <= self.plan.version {
            return Ok(false);
        }
        let mut plan = self.plan.clone();
        plan.version = version;
        match cmd {
            Command::SetRegion(v) => {
                polygon(v)?;
                plan.region = v.clone();
            }
            Command::SetFocus { polygon: v, weight } => {
                polygon(v)?;
                if !(weight.is_finite() && *weight > 0.0) {
                    return Err(RobotError(format!(
                        "focus weight must be > 0, got {weight}"
                    )));
                }
                plan.focus = Some((v.clone(), *weight));
            }
            Command::ClearFocus => plan.focus = None,
            Command::SetTarget(t) => {
                if !t.is_finite() {
                    return Err(RobotError("target must be finite".into()));
                }
                plan.target_bits = *t;
            }
            Command::Pause => plan.paused = true,
            Command::Resume => plan.paused = false,
            Command::Recall => plan.recalled = true,
            Command::Release => plan.recalled = false,
        }
        self.adopt(plan)
    }

    /// Adopts `plan` if newer; rebuilds the map when the region or target changed.
    fn adopt(&mut self, plan: Plan) -> Result<bool, RobotError> {
        if plan.version <= self.plan.version {
            return Ok(false);
        }
        let region = polygon(&plan.region)?;
        let focus = match &plan.focus {
            Some((v, w)) => Some((polygon(v)?, *w)),
            None => None,
        };
        if plan.region != self.plan.region || plan.target_bits != self.plan.target_bits {
            let mut map = Map::new(MapConfig {
                region: region.clone(),
                cell_size: self.cfg.cell_size,
                prior: self.cfg.prior,
                performance: self.perf,
                target_bits: plan.target_bits,
            })
            .map_err(|e| RobotError(e.to_string()))?;
            if let Some(cache) = self.map.footprint_cache() {
                map.share_footprints(cache);
            }
            let records: Vec<Record> = self.map.records().copied().collect();
            map.merge_all(&records);
            self.map = map;
            self.ctl.reset();
        }
        self.region = region;
        self.focus = focus;
        self.plan = plan;
        self.plan_dirty = true;
        Ok(true)
    }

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
                if s.digest != self.map.digest() && now - last_request >= self.cfg.request_period_s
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
                    if self.map.merge(&from_wire(r)).is_err() {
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
            fraction_at_target: stats.fraction_at_target,
            escapes: self.ctl.escapes,
        }
    }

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
            let r = Record {
                origin: self.cfg.id,
                seq: self.seq,
                t0: rd.t0,
                t1: rd.t1,
                p0: [rd.p0.x, rd.p0.y],
                p1: [rd.p1.x, rd.p1.y],
                counts: rd.counts,
                chi: self.cfg.chi,
                standoff_m: self.cfg.standoff_m,
                background_cps: self.cfg.background_cps,
            };
            if self.map.merge(&r).is_ok() {
                self.seq += 1;
                self.pending.push(to_wire(&r));
            }
        }
        let timeout = self.cfg.neighbour_timeout_s;
        self.neighbours.retain(|_, n| now - n.heard <= timeout);
        self.mode = if self.plan.recalled {
            Mode::Recalled
        } else if self.plan.paused {
            Mode::Paused
        } else if self.map.complete() {
            Mode::Complete
        } else {
            Mode::Surveying
        };
        let velocity = match self.mode {
            Mode::Paused => Vector::zeros(),
            Mode::Recalled | Mode::Complete => self.towards(self.cfg.rally),
            Mode::Surveying => {
                let cell = self.cell();
                let v = control::velocity(self, cell.as_ref());
                self.keep_inside(v)
            }
        };
        if velocity.norm() > 1e-9 {
            self.heading = Some(velocity.y.atan2(velocity.x));
        }
        let mut messages = Vec::new();
        for chunk in self.pending.chunks(MAX_BATCH) {
            messages.push(Outgoing {
                to: Destination::Broadcast,
                message: Message::Records(chunk.to_vec()),
            });
        }
        self.pending.clear();
        if now - self.last_state >= self.cfg.state_period_s {
            self.last_state = now;
            let s = self.state(now);
            messages.push(Outgoing {
                to: Destination::Broadcast,
                message: Message::State(s),
            });
        }
        if self.plan_dirty {
            self.plan_dirty = false;
            messages.push(Outgoing {
                to: Destination::Broadcast,
                message: Message::Plan(self.plan.clone()),
            });
        }
        Actions { velocity, messages }
    }

    /// Velocity to a point at top speed (slowing to arrive exactly).
    fn towards(&self, target: Point) -> Vector {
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
    use super::*;

    pub(crate) fn config(strategy: Strategy) -> RobotConfig {
        RobotConfig {
            id: 1,
            region: ConvexPolygon::rectangle(Point::origin(), Point::new(60.0, 60.0)).unwrap(),
            cell_size: 1.0,
            prior: Prior::new(1.0, 1000.0).unwrap(),
            range_m: 10.0,
            target_bits: 3.0,
            strategy,
            gain: 1.0,
            max_speed: 1.0,
            max_turn_rate: 1.5,
            rally: Point::origin(),
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
            radio_range_m: 30.0,
            neighbour_timeout_s: 5.0,
            state_period_s: 1.0,
            request_period_s: 2.0,
            stagnation_fraction: 0.3,
            seed: 1,
        }
    }

    /// Readings of a detector parked at `p` for `n` seconds with background counts only.
    pub(crate) fn park(p: Point, n: usize, t0: f64) -> Vec<Reading> {
        (0..n)
            .map(|k| Reading {
                t0: t0 + k as f64,
                t1: t0 + k as f64 + 1.0,
                p0: p,
                p1: p,
                counts: 2,
            })
            .collect()
    }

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
        // It announced its records and its state.
        assert!(a
            .messages
            .iter()
            .any(|m| matches!(m.message, Message::Records(_))));
        assert!(a
            .messages
            .iter()
            .any(|m| matches!(m.message, Message::State(_))));
    }

    /// Two surfing robots, ids 1 and 2, 10 m apart.
    fn pair() -> (Robot, Robot) {
        let a = Robot::new(config(Strategy::Surf), Point::new(10.0, 10.0)).unwrap();
        let b = Robot::new(
            RobotConfig {
                id: 2,
                ..config(Strategy::Surf)
            },
            Point::new(20.0, 10.0),
        )
        .unwrap();
        (a, b)
    }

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

    #[test]
    fn newer_plans_replace_older_ones_and_spread() {
        let (mut a, mut b) = pair();
        assert!(a.on_command(3, &Command::Pause).unwrap());
        assert!(
            !a.on_command(2, &Command::Resume).unwrap(),
            "an older plan is ignored"
        );
        let act = a.on_tick(1.0, Point::new(10.0, 10.0), &[]);
        assert_eq!(a.mode(), Mode::Paused);
        assert_eq!(act.velocity, Vector::zeros());
        // b hears a's state, a sends its plan, b adopts it.
        let sb = Message::State(b.state(1.0));
        for m in a.on_message(1.0, &sb) {
            b.on_message(1.0, &m.message);
        }
        assert_eq!(b.plan().version, 3);
        assert!(b.plan().paused);
        // A bad region is refused and changes nothing.
        assert!(a
            .on_command(4, &Command::SetRegion(vec![[0.0, 0.0], [1.0, 1.0]]))
            .is_err());
        assert_eq!(a.plan().version, 3);
    }

    #[test]
    fn recall_sends_the_robot_to_the_rally_point() {
        let mut r = Robot::new(config(Strategy::Lawnmower), Point::new(30.0, 30.0)).unwrap();
        r.on_command(1, &Command::Recall).unwrap();
        let a = r.on_tick(1.0, Point::new(30.0, 30.0), &[]);
        assert_eq!(r.mode(), Mode::Recalled);
        assert!(a.velocity.x < 0.0 && a.velocity.y < 0.0);
    }
}
