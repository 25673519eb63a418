//! The robot's brain, sans-IO (DESIGN.md "Density, objective and control law").
//!
//! A [`Robot`] takes inputs — a tick with the time, its position and the detector's readings
//! since the last tick; messages from peers; operator commands — and returns actions: a
//! velocity for the drive and messages to send. It holds its own merged map, a table of the
//! neighbours it hears, computes its bounded Voronoi cell from them and steers by the
//! information-surfing law (or a baseline strategy). It touches no network, clock, disk or
//! thread: the daemon and the lockstep simulator drive the very same code.
//!
//! Trust is the brain's too (`radsurf-proto`'s `trust`): it seals what it sends and signs its
//! records with its own key, and every message it is given passes its [`Gate`] first: a
//! roster sender, a valid seal, fresh, not a replay; records carry their origin's signature;
//! plans are the operator's. What fails changes nothing, and is counted and kept for the
//! shell to log ([`Robot::take_refusals`]).
//!
//! One module per concern: [`tick`](crate::Robot::on_tick) (readings to records, mode,
//! control step), `gossip` (states, anti-entropy requests and their answers), `plans`
//! (the operator's signed plans and their adoption), `control` (the strategies), `wire`
//! (records to and from the wire, signing and sealing), `error`.
#![deny(missing_docs)]

mod control;
mod error;
mod gossip;
mod plans;
pub use plans::validate;
mod tick;
mod wire;

use radsurf_map::{Map, MapConfig, Merged, Record, RecordError, Tracker, TrackerConfig};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::voronoi::{bounded_cell, Site};
use radsurf_math::{Calibration, Point, Prior, Vector};
use radsurf_proto::trust::{Gate, Identity, Refused, Sig, SignedRoster, Windows};
use radsurf_proto::{Message, Mode, Plan, Sealed, SignedPlan, SignedRecord};
use std::collections::{BTreeMap, BTreeSet};

pub use error::RobotError;
pub use radsurf_math::{Reading, Strategy};
pub use wire::{from_wire, to_wire};

/// The joint map's progress (a count over every cell) is recounted at most this often for
/// the state message, simulated seconds.
pub const PROGRESS_PERIOD_S: f64 = 10.0;

/// Refusals kept for the shell to log between two [`Robot::take_refusals`]; more are only
/// counted.
pub const REFUSALS_KEPT: usize = 64;

/// The brain's clocks, simulated seconds (the scenario's `[control]` sets them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timings {
    /// State is sent this often.
    pub state_period_s: f64,
    /// A neighbour not heard for this long is dropped.
    pub neighbour_timeout_s: f64,
    /// Anti-entropy requests to one neighbour at most this often.
    pub request_period_s: f64,
}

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
    /// The detector's calibration, stamped on every record this robot makes.
    pub calibration: Calibration,
    /// Radio range: neighbours farther than this are not used for the Voronoi cell.
    pub radio_range_m: f64,
    /// How often the robot talks and how long it remembers.
    pub timings: Timings,
    /// Below this fraction of the top speed the gradient counts as stagnant (with gain 1:
    /// below this fraction of the gradient on a sharp edge of unmeasured ground).
    pub stagnation_fraction: f64,
    /// Seed of the random strategy.
    pub seed: u64,
    /// The joint model's settings when the robot maps with it (`map.model = "joint"`);
    /// `None` maps with the seed's per-cell model and its entropy target.
    pub joint: Option<TrackerConfig>,
    /// This robot's key pair: it signs its records and seals its messages.
    pub identity: Identity,
    /// The swarm's roster, signed by the operator: who may speak, and the operator's key.
    pub roster: SignedRoster,
    /// How old and how early a message may be, seconds of the swarm clock.
    pub windows: Windows,
    /// The initial plan's persistent monitoring (`[control] persistent`).
    pub persistent: bool,
}

/// Where a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Destination {
    /// Every robot in radio range.
    Broadcast,
    /// One robot.
    Peer(u32),
}

/// A message to send, sealed by this robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Destination.
    pub to: Destination,
    /// Content, under this robot's seal.
    pub sealed: Sealed,
}

impl Outgoing {
    /// The message inside the seal.
    pub fn message(&self) -> &Message {
        &self.sealed.message
    }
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
    /// The merged map (the record set, and the per-cell model).
    map: Map,
    /// The joint map over the same records, when the robot maps with the joint model.
    tracker: Option<Tracker>,
    /// Cells of the region done (cleared or explained; at target for the cell model) and
    /// all of them, as of the last completion check.
    progress: (usize, usize),
    /// When the joint map's progress was last counted.
    progress_at: f64,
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
    /// Own records not yet broadcast: they go with the next state (or as batches when
    /// more than an update holds).
    pending: Vec<SignedRecord>,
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
    /// The trust check every message passes (roster, replay windows, refusal counts).
    gate: Gate,
    /// The origin's signature of every record the map holds, to pass records on verifiable.
    sigs: BTreeMap<(u32, u64), Sig>,
    /// Records taken in an update from their origin, on its seal, whose own signatures have
    /// not been checked yet: they are checked before they are passed on.
    unchecked: BTreeSet<(u32, u64)>,
    /// Counter of sealed messages (with the send time, what makes a copy a replay).
    counter: u64,
    /// Signatures made (seals and own records), for the cost of trust in telemetry.
    signatures: u64,
    /// The operator's signed plan in force (`None`: the scenario's initial plan).
    signed_plan: Option<SignedPlan>,
    /// Origins caught signing two different records under one sequence number.
    equivocators: BTreeSet<u32>,
    /// The last operator plan refused as a direct command, and why.
    refused_plan: Option<(u64, String)>,
    /// Refusals not yet taken by the shell (at most [`REFUSALS_KEPT`]).
    refusal_log: Vec<Refused>,
    /// Refusals not kept in `refusal_log` because it was full.
    refusals_dropped: u64,
}

impl Robot {
    /// A robot at `start` with the scenario's initial plan (version 0).
    pub fn new(cfg: RobotConfig, start: Point) -> Result<Self, RobotError> {
        let perf = Performance::new(cfg.range_m)?;
        let plan = Plan {
            version: 0,
            region: cfg.region.to_xy(),
            focus: None,
            target_bits: cfg.target_bits,
            paused: false,
            recalled: false,
            persistent: cfg.persistent,
        };
        let map_config = MapConfig {
            region: cfg.region.clone(),
            cell_size: cfg.cell_size,
            prior: cfg.prior,
            performance: perf,
            target_bits: cfg.target_bits,
        };
        // On the joint model the tracker is the robot's map of the ground: the record set
        // needs no cell statistics beside it.
        let map = if cfg.joint.is_some() {
            Map::records_only(map_config)?
        } else {
            Map::new(map_config)?
        };
        let gate = Gate::new(cfg.roster.clone(), cfg.windows)?;
        if !gate.is_member(cfg.id)
            || gate
                .roster()
                .roster
                .robots
                .iter()
                .find(|(i, _)| *i == cfg.id)
                .map(|(_, k)| *k)
                != Some(cfg.identity.public())
        {
            return Err(RobotError::NotEnrolled(cfg.id));
        }
        let tracker = match cfg.joint {
            Some(tc) => Some(Tracker::new(*map.grid(), cfg.region.clone(), tc)?),
            None => None,
        };
        Ok(Self {
            region: cfg.region.clone(),
            tracker,
            progress: (0, 1),
            progress_at: f64::NEG_INFINITY,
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
            gate,
            sigs: BTreeMap::new(),
            unchecked: BTreeSet::new(),
            counter: 0,
            signatures: 0,
            signed_plan: None,
            equivocators: BTreeSet::new(),
            refused_plan: None,
            refusal_log: Vec::new(),
            refusals_dropped: 0,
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
    /// Its joint map, when it maps with the joint model.
    pub fn tracker(&self) -> Option<&Tracker> {
        self.tracker.as_ref()
    }
    /// Its joint map, for queries that update its caches.
    pub fn tracker_mut(&mut self) -> Option<&mut Tracker> {
        self.tracker.as_mut()
    }

    /// Merges a record, whose origin's signature `sig` has been checked, into the map, and
    /// into the joint map when it is new there (a record that replaced a conflicting one
    /// rebuilds the joint map: rare, and the only exact way to take a record back out of
    /// it). Two different records under one key, both validly signed, mean their origin
    /// equivocates: one is kept by the map's fixed rule, and the origin is flagged.
    pub(crate) fn absorb(&mut self, r: &Record, sig: Sig) -> Result<Merged, RecordError> {
        let m = self.map.merge(r)?;
        match m {
            Merged::New | Merged::Replaced => {
                self.sigs.insert((r.origin, r.seq), sig);
            }
            Merged::Duplicate | Merged::Conflicting => {}
        }
        if matches!(m, Merged::Replaced | Merged::Conflicting) && self.equivocators.insert(r.origin)
        {
            self.note(Refused::Equivocation {
                origin: r.origin,
                seq: r.seq,
            });
        }
        let added = match (m, self.tracker.as_mut()) {
            (Merged::New, Some(t)) => t.add(r).is_ok(),
            (Merged::Replaced, Some(_)) => {
                self.rebuild_tracker();
                true
            }
            _ => true,
        };
        if !added {
            self.refused += 1;
        }
        Ok(m)
    }

    /// Rebuilds the joint map from the map's records over the plan's region.
    pub(crate) fn rebuild_tracker(&mut self) {
        let Some(old) = self.tracker.as_ref() else {
            return;
        };
        let cfg = *old.config();
        let memo = old.rows_memo();
        if let Ok(mut t) = Tracker::new(*self.map.grid(), self.region.clone(), cfg) {
            if let Some(m) = memo {
                t.share_rows(m);
            }
            for r in self.map.records() {
                let _ = t.add(r);
            }
            self.tracker = Some(t);
        }
    }

    /// Whether this robot's work is done: every cell of the region at target (cell model),
    /// or cleared or explained by a found source (joint model). Records the progress.
    pub(crate) fn check_complete(&mut self) -> bool {
        match self.tracker.as_mut() {
            Some(t) => {
                let done = t.complete();
                if done {
                    // Every cell is done (what `progress` would count again, each tick once
                    // complete).
                    self.progress = (t.region_cells(), t.region_cells());
                }
                done
            }
            None => {
                let done = self.map.complete();
                let s = self.map.stats_as_refreshed();
                self.progress = (s.at_target as usize, s.region_cells as usize);
                done
            }
        }
    }

    /// The fraction of the region done: as of the last completion check for the cell
    /// model; for the joint model counted afresh at most every [`PROGRESS_PERIOD_S`].
    pub fn fraction_done(&mut self) -> f64 {
        if let Some(t) = self.tracker.as_mut() {
            if self.now - self.progress_at >= PROGRESS_PERIOD_S || self.progress_at > self.now {
                self.progress = t.progress();
                self.progress_at = self.now;
            }
        }
        self.progress.0 as f64 / self.progress.1.max(1) as f64
    }
    /// Its position.
    pub fn position(&self) -> Point {
        self.position
    }
    /// Stagnation escapes so far.
    pub fn escapes(&self) -> u64 {
        self.ctl.escapes
    }
    /// Records from peers refused as invalid, and messages refused by the trust check.
    pub fn refused(&self) -> u64 {
        self.refused + self.gate.refusals().values().sum::<u64>()
    }

    /// Signatures made and checked since start (what trust costs this robot).
    pub fn signature_counts(&self) -> (u64, u64) {
        (self.signatures, self.gate.signature_checks())
    }

    /// Refusals by kind (the trust check's; `invalid_record` for records that pass it and
    /// that the map refuses).
    pub fn refusals(&self) -> BTreeMap<&'static str, u64> {
        let mut m = self.gate.refusals().clone();
        if self.refused > 0 {
            m.insert("invalid_record", self.refused);
        }
        m
    }

    /// The refusals since the last call (at most [`REFUSALS_KEPT`]) and how many more there
    /// were, for the shell to log.
    pub fn take_refusals(&mut self) -> (Vec<Refused>, u64) {
        let dropped = std::mem::take(&mut self.refusals_dropped);
        (std::mem::take(&mut self.refusal_log), dropped)
    }

    /// Counts a refusal the shell found (a message on the wrong key, say) and keeps it for
    /// the log.
    pub fn note_refusal(&mut self, r: Refused) {
        let r = self.gate.refuse(r);
        self.keep(r);
    }

    /// Counts (through the gate) and keeps a refusal.
    pub(crate) fn note(&mut self, r: Refused) {
        self.note_refusal(r);
    }

    /// Keeps a refusal that was already counted.
    pub(crate) fn keep(&mut self, r: Refused) {
        if self.refusal_log.len() < REFUSALS_KEPT {
            self.refusal_log.push(r);
        } else {
            self.refusals_dropped += 1;
        }
    }

    /// Origins caught equivocating.
    pub fn equivocators(&self) -> &BTreeSet<u32> {
        &self.equivocators
    }

    /// The trust check (its roster, replay windows and counts).
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Shares signature verifications with the other robots of this process (the lockstep
    /// simulator): a signature this robot makes is known good to them, and one verified by
    /// any of them is not verified again.
    pub fn share_verify_memo(&mut self, memo: radsurf_proto::trust::VerifyMemo) {
        self.cfg.identity.vouch_into(memo.clone());
        self.gate.share_memo(memo);
    }

    /// Whether exactly this signed record is already held (a replay or a relay of what we
    /// have): nothing to verify and nothing to change.
    fn holds(&self, r: &radsurf_proto::SignedRecord) -> bool {
        let key = (r.record.origin, r.record.seq);
        self.sigs.get(&key) == Some(&r.sig)
            && self
                .map
                .get(key)
                .is_some_and(|held| *held == crate::wire::from_wire(&r.record))
    }

    /// Restores persisted replay windows (a restart).
    pub fn restore_replay(&mut self, state: BTreeMap<u32, radsurf_proto::trust::Replay>) {
        self.gate.restore_replay(state);
    }

    /// The operator's signed plan in force, if the operator has issued one.
    pub fn signed_plan(&self) -> Option<&SignedPlan> {
        self.signed_plan.as_ref()
    }

    /// Every record held, with its origin's signature, in the map's order.
    pub fn signed_records(&self) -> impl Iterator<Item = SignedRecord> + '_ {
        self.map.records().filter_map(|r| {
            self.sigs.get(&(r.origin, r.seq)).map(|sig| SignedRecord {
                record: to_wire(r),
                sig: *sig,
            })
        })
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

    /// Restores records from disk (a restart): merges those that carry their origin's
    /// signature and continues this robot's own sequence numbers after the highest one
    /// held. Returns how many were new.
    pub fn restore(&mut self, records: &[SignedRecord]) -> usize {
        let mut added = 0;
        for sr in records {
            if let Err(e) = self.gate.check_record(sr) {
                self.note(e);
                continue;
            }
            match self.absorb(&from_wire(&sr.record), sr.sig) {
                Ok(Merged::New | Merged::Replaced) => added += 1,
                Ok(_) => {}
                Err(_) => self.refused += 1,
            }
        }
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
}

#[cfg(test)]
pub(crate) mod test_support {
    use super::*;
    use radsurf_proto::trust::{plan_version, Roster};
    use radsurf_proto::Command;

    /// Robot `id`'s key pair in the tests.
    pub(crate) fn identity(id: u32) -> Identity {
        Identity::from_seed([id as u8; 32])
    }
    /// The operator's key pair in the tests.
    pub(crate) fn operator() -> Identity {
        Identity::from_seed([100; 32])
    }
    /// Swarm `test` with robots 1 to 4.
    pub(crate) fn roster() -> SignedRoster {
        roster_of(4)
    }
    /// The roster of robots `1..=n`.
    pub(crate) fn roster_of(n: u32) -> SignedRoster {
        Roster {
            swarm: "test".into(),
            operator: operator().public(),
            robots: (1..=n).map(|i| (i, identity(i).public())).collect(),
        }
        .sign(&operator())
        .unwrap()
    }
    /// The operator's plan made of `r`'s plan in force by `command`, issued at `t`.
    pub(crate) fn plan(r: &Robot, t: f64, command: Command) -> SignedPlan {
        let mut p = r.plan().apply(&command);
        p.version = plan_version(t, r.plan().version);
        SignedPlan::sign(p, command, "test", &operator())
    }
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
            calibration: Calibration {
                chi: 1.0,
                standoff_m: 0.5,
                background_cps: 2.0,
            },
            radio_range_m: 30.0,
            timings: Timings {
                state_period_s: 1.0,
                neighbour_timeout_s: 5.0,
                request_period_s: 2.0,
            },
            stagnation_fraction: 0.3,
            seed: 1,
            joint: None,
            identity: identity(1),
            roster: roster(),
            windows: Windows {
                max_age_s: 60.0,
                max_skew_s: 5.0,
            },
            persistent: false,
        }
    }

    /// Readings of a detector parked at `p` for `n` seconds with background counts only.
    pub(crate) fn park(p: Point, n: usize, t0: f64) -> Vec<Reading> {
        (0..n)
            .map(|k| Reading {
                segment: radsurf_math::Segment {
                    t0: t0 + k as f64,
                    t1: t0 + k as f64 + 1.0,
                    p0: p,
                    p1: p,
                },
                counts: 2,
            })
            .collect()
    }

    /// Two surfing robots, ids 1 and 2, 10 m apart.
    pub(crate) fn pair() -> (Robot, Robot) {
        let a = Robot::new(config(Strategy::Surf), Point::new(10.0, 10.0)).unwrap();
        let b = Robot::new(
            RobotConfig {
                id: 2,
                identity: identity(2),
                ..config(Strategy::Surf)
            },
            Point::new(20.0, 10.0),
        )
        .unwrap();
        (a, b)
    }
}
