//! The lockstep simulator: every robot's brain, simulated hardware and radio in one process
//! on a virtual clock, deterministic for a given scenario and seed.
//!
//! One step of `integration_s`: each live robot's drive follows its last command and its
//! detector integrates the segments; then each brain ticks with the new time, position and
//! readings; then the messages sent are delivered through the radio model (range, loss by a
//! pure hash of the seed and a message counter) and handled, their replies delivered the
//! same way within the step (latency is below one step).

use crate::config::{self, SimHardware};
use crate::HarnessError;
use radsurf_map::{
    score, ActivityField, FootprintCache, FoundSource, Map, RowCache, Score, Tracker,
};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Point, Reading, Strategy};
use radsurf_proto::trust::{plan_version, SignedPlan};
use radsurf_proto::{encode, Command, Mode};
use radsurf_robot::{Destination, Outgoing, Robot};
use radsurf_sim::{DriveBase, DriveCommand, MapModel, Radio, Scenario};

/// The lockstep simulator's swarm name (its signatures cover it).
pub const SIM_SWARM: &str = "sim";

/// Options beyond the scenario.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Remove this robot (power loss: no more ticks, no more messages) at this time.
    pub remove: Option<(u32, f64)>,
    /// Send this operator command to every robot at this time, signed by the simulated
    /// operator.
    pub retask: Option<(f64, Command)>,
    /// Sample the time series every this many simulated seconds (0: no series).
    pub series_every_s: f64,
    /// Look for the sources in the union map every this many simulated seconds, for
    /// `t_sources_s` (0: only at the end).
    pub sources_every_s: f64,
    /// Called after every step with (time, duration, fraction done) for progress display.
    pub progress: Option<fn(f64, f64, f64)>,
    /// Stop at the mission's end, without the settling that lets the maps agree (for speed
    /// measurements: the digests are then not compared).
    pub skip_settle: bool,
    /// With the first sample of the series at or after every this many simulated seconds,
    /// also score the first live robot's map against the truth (its count-rate error; not
    /// counted in the mission's wall time). 0: never.
    pub score_every_s: f64,
    /// With the first sample of the series at or after every this many simulated seconds,
    /// also solve the canonical joint map of every record so far (what a snapshot shows the
    /// operator) and score its count-rate error (not counted in the mission's wall time; a
    /// full solve each, so off unless asked). 0: never. Joint model only.
    pub snapshot_every_s: f64,
    /// Solve the canonical joint map of every record at the end even when the robots run
    /// the per-cell model (with the joint model it is always solved).
    pub joint: bool,
}

/// One point of the time series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Simulated time.
    pub t: f64,
    /// Fraction of the region at target (union of all records).
    pub fraction_at_target: f64,
    /// Mean entropy over the region, bits.
    pub mean_entropy_bits: f64,
    /// Fraction of the region the first live robot counts as done by its own model: at
    /// target (cell), cleared or explained (joint).
    pub fraction_done: f64,
    /// `count_rate_rel_rmse` of the first live robot's map (its per-cell means, or its joint
    /// map's estimates), on the samples [`Options::score_every_s`] asks for.
    pub count_rate_rel_rmse: Option<f64>,
    /// `count_rate_rel_rmse` of the canonical joint map of every record so far (a snapshot),
    /// on the samples [`Options::snapshot_every_s`] asks for.
    pub snapshot_count_rate_rel_rmse: Option<f64>,
}

/// What a run produced.
#[derive(Debug)]
pub struct Outcome {
    /// Scenario name.
    pub scenario: String,
    /// Strategy run.
    pub strategy: Strategy,
    /// Whether every live robot declared the mission complete before the time limit.
    pub complete: bool,
    /// When every live robot first counted its map complete (in persistent monitoring the
    /// mission goes on to the limit), simulated s.
    pub t_complete_s: Option<f64>,
    /// Simulated time at completion or at the limit.
    pub sim_time_s: f64,
    /// The union of every robot's records.
    pub union: Map,
    /// Sources found in the union map.
    pub found: Vec<FoundSource>,
    /// Their score against the truth (3 m radius).
    pub score: Score,
    /// Metres driven, all robots.
    pub distance_m: f64,
    /// Stagnation escapes, all robots.
    pub escapes: u64,
    /// Encoded bytes sent per robot per simulated second.
    pub bytes_per_robot_per_s: f64,
    /// Whether every live robot ends with the same map digest.
    pub digests_agree: bool,
    /// The live robots' final digests by id.
    pub digests: Vec<(u32, String)>,
    /// Tracks (true positions) of every robot.
    pub tracks: Vec<Vec<Point>>,
    /// The live robots' Voronoi cells when the mission ended (before they gathered at the
    /// rally point).
    pub cells: Vec<Vec<Point>>,
    /// Final positions of every robot (where a lost one was lost), as `tracks`.
    pub positions: Vec<Point>,
    /// Every robot's id, as `tracks`.
    pub ids: Vec<u32>,
    /// Time series.
    pub series: Vec<Sample>,
    /// Which live robots follow the retask's plan version (id, version).
    pub plan_versions: Vec<(u32, u64)>,
    /// Wall microseconds of each brain tick (merge of its readings, neighbours, Voronoi
    /// cell, entropy refresh, control): not deterministic, reported only.
    pub tick_us: Vec<f64>,
    /// Wall seconds of the mission itself (to completion or the limit), without the
    /// settling afterwards and the source fits: not deterministic, reported only.
    pub mission_wall_s: f64,
    /// The time after which every true source stayed found within 1 m with no false one
    /// (DESIGN.md's `t_sources_s`), from the looks every `sources_every_s` and the final
    /// fit; `None` if the final fit does not pass.
    pub t_sources_s: Option<f64>,
    /// The canonical joint map of the union's records, when the robots ran the joint model
    /// or [`Options::joint`] asked for it; the final source fit starts from its peaks.
    pub joint: Option<crate::joint::Canonical>,
    /// The world's changes and when the found sources showed them (empty for a world that
    /// does not change).
    pub events: Vec<Event>,
    /// The robots' change alarms, one per change seen (alarms of several robots, or of
    /// neighbouring blocks, for one epoch and place are one), oldest first.
    pub alarms: Vec<AlarmSeen>,
}

/// A change alarm of the robots' maps, as scored.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AlarmSeen {
    /// When the first robot raised it, simulated s.
    pub raised_s: f64,
    /// The epoch whose records disagreed with the older ones started here, simulated s.
    pub since_s: f64,
    /// Where its forgetting is centred, metres.
    pub at: [f64; 2],
    /// `rise` or `fall`.
    pub kind: &'static str,
    /// The first robot's test statistic and ratio ([`radsurf_map::Change`]).
    pub g: f64,
    /// See `g`.
    pub ratio: f64,
    /// The robots that raised it.
    pub robots: Vec<u32>,
    /// No change of the world lies within [`ALARM_MATCH_M`] of it, from an epoch before it
    /// on: a false alarm.
    pub false_alarm: bool,
}

/// An alarm within this distance of where the world changed (a source's place when it
/// appeared or went, or any point of its path), metres, and not before the change's epoch,
/// is that change's.
pub const ALARM_MATCH_M: f64 = 15.0;

/// The robots' alarms, merged and scored against the world's changes.
fn alarms_of(s: &Scenario, units: &[Unit]) -> Vec<AlarmSeen> {
    let epoch = radsurf_map::ChangeConfig::default().epoch_s;
    let forget = radsurf_map::ChangeConfig::default().forget_m;
    let mut all: Vec<(u32, radsurf_map::Alarm)> = units
        .iter()
        .filter_map(|u| u.brain.tracker().map(|t| (u.brain.id(), t)))
        .flat_map(|(id, t)| t.alarms().iter().map(move |a| (id, *a)))
        .collect();
    all.sort_by(|a, b| a.1.raised_s.total_cmp(&b.1.raised_s).then(a.0.cmp(&b.0)));
    let mut out: Vec<AlarmSeen> = Vec::new();
    for (id, a) in all {
        let at = [a.focus.x, a.focus.y];
        let near = |o: &AlarmSeen| {
            o.since_s == a.change.t_s && (Point::new(o.at[0], o.at[1]) - a.focus).norm() <= forget
        };
        if let Some(o) = out.iter_mut().find(|o| near(o)) {
            if !o.robots.contains(&id) {
                o.robots.push(id);
            }
            continue;
        }
        let explained = s.source_timelines.iter().enumerate().any(|(i, tl)| {
            let home = s.sources[i].position;
            let places: Vec<(f64, Point)> = tl
                .appear_s
                .iter()
                .map(|&t| (t, tl.position(home, t)))
                .chain(tl.remove_s.iter().map(|&t| (t, tl.position(home, t))))
                .chain(tl.path.iter().map(|&(t, p)| (t, p)))
                .collect();
            let on_path = tl.path.windows(2).any(|w| {
                radsurf_math::exposure::distance_to_segment(a.focus, w[0].1, w[1].1)
                    <= ALARM_MATCH_M
                    && a.change.t_s + epoch >= w[0].0
            });
            on_path
                || places.iter().any(|&(t, p)| {
                    (p - a.focus).norm() <= ALARM_MATCH_M && a.change.t_s + epoch >= t
                })
        });
        out.push(AlarmSeen {
            raised_s: a.raised_s,
            since_s: a.change.t_s,
            at,
            kind: a.change.kind.name(),
            g: a.change.g,
            ratio: a.change.ratio,
            robots: vec![id],
            false_alarm: !explained,
        });
    }
    out
}

/// Whether `found` matches every true source within 1 m with no false one.
/// A change in the world (DESIGN.md's `events`), and when the found sources showed it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Event {
    /// `appear`, `move` or `remove`.
    pub kind: &'static str,
    /// Which of the scenario's sources.
    pub source: usize,
    /// When it happened in the world, simulated s.
    pub t_world_s: f64,
    /// How long after it the found sources first reflected it within 1 m (appear, move: a
    /// found source within 1 m of where the source then was; remove: none within 1 m of
    /// where it had been), from the looks every `sources_every_s` and the final fit; `None`
    /// if they never did.
    pub t_detect_s: Option<f64>,
    /// A move: at the looks while the source moved, the largest distance from where it was
    /// to the nearest found source, metres (infinite, `null` in JSON, when a look found
    /// none; `None` without a look during the move).
    pub moving_error_m: Option<f64>,
}

/// The events of the scenario's timelines, not yet detected.
fn events_of(s: &Scenario) -> Vec<Event> {
    let mut out = Vec::new();
    for (i, tl) in s.source_timelines.iter().enumerate() {
        let mut push = |kind, t| {
            out.push(Event {
                kind,
                source: i,
                t_world_s: t,
                t_detect_s: None,
                moving_error_m: None,
            })
        };
        if let Some(a) = tl.appear_s.filter(|&a| a > 0.0) {
            push("appear", a);
        }
        if let Some(w) = tl.path.windows(2).find(|w| w[0].1 != w[1].1) {
            push("move", w[0].0);
        }
        if let Some(r) = tl.remove_s {
            push("remove", r);
        }
    }
    out
}

/// Marks the events of `events` that `found` at time `t` reflects.
fn detect(events: &mut [Event], s: &Scenario, found: &[FoundSource], t: f64) {
    let near = |p: Point| {
        found
            .iter()
            .any(|f| (Point::new(f.position[0], f.position[1]) - p).norm() <= 1.0)
    };
    for e in events.iter_mut() {
        let home = s.sources[e.source].position;
        let tl = &s.source_timelines[e.source];
        if e.kind == "move" {
            let end = tl.path.last().map_or(e.t_world_s, |w| w.0);
            if t >= e.t_world_s && t <= end {
                let p = tl.position(home, t);
                let err = found
                    .iter()
                    .map(|f| (Point::new(f.position[0], f.position[1]) - p).norm())
                    .fold(f64::INFINITY, f64::min);
                e.moving_error_m = Some(e.moving_error_m.map_or(err, |m: f64| m.max(err)));
            }
        }
        if e.t_detect_s.is_some() || t < e.t_world_s {
            continue;
        }
        let now = tl.position(home, t);
        let seen = match e.kind {
            "remove" => !near(tl.position(home, e.t_world_s)),
            // Found where it is now, once it is more than a metre from where it set out.
            "move" => {
                let from = tl.position(home, e.t_world_s);
                tl.present(t) && (now - from).norm() > 1.0 && near(now)
            }
            _ => tl.present(t) && near(now),
        };
        if seen {
            e.t_detect_s = Some(t - e.t_world_s);
        }
    }
}

/// The true point sources at time `t`, as scoring wants them.
fn truth_at(world: &radsurf_sim::World, t: f64) -> Vec<(Point, f64)> {
    world
        .sources_at(t)
        .iter()
        .map(|x| (x.position, x.activity))
        .collect()
}

fn sources_right(found: &[FoundSource], truth: &[(Point, f64)]) -> bool {
    let sc = score(found, truth, 1.0);
    sc.matched == truth.len() && sc.found == truth.len()
}

/// One simulated robot: its brain and hardware, and what the run records of it.
struct Unit {
    /// The brain, the same code as in the daemon.
    brain: Robot,
    /// Its simulated drive and detector.
    hw: SimHardware,
    /// The velocity its last tick asked for, followed over the next step.
    command: DriveCommand,
    /// False once removed (power loss): no more ticks, no more messages.
    alive: bool,
    /// Encoded bytes it sent.
    bytes: u64,
    /// Its true positions, for drawing.
    track: Vec<Point>,
}

/// Delivers `outbox` through the radio, lets the receivers handle it, and delivers their
/// replies the same way (latency is below one step), up to eight rounds.
fn deliver(
    units: &mut [Unit],
    mut outbox: Vec<(usize, Outgoing)>,
    radio: &Radio,
    counter: &mut u64,
    t: f64,
) {
    let mut rounds = 0;
    while !outbox.is_empty() && rounds < 8 {
        rounds += 1;
        let mut replies = Vec::new();
        for (from, out) in outbox.drain(..) {
            units[from].bytes += encode(&out.sealed).len() as u64;
            let from_pos = units[from].hw.drive.actual_position();
            let targets: Vec<usize> = match out.to {
                Destination::Broadcast => (0..units.len()).filter(|&k| k != from).collect(),
                Destination::Peer(id) => units
                    .iter()
                    .position(|u| u.brain.id() == id)
                    .into_iter()
                    .collect(),
            };
            for k in targets {
                *counter += 1;
                if !units[k].alive
                    || radio
                        .deliver(from_pos, units[k].hw.drive.actual_position(), *counter)
                        .is_none()
                {
                    continue;
                }
                let rs = units[k].brain.on_message(t, &out.sealed);
                replies.extend(rs.into_iter().map(|m| (k, m)));
            }
        }
        outbox = replies;
    }
}

/// The count-rate error of a robot's own map against the scenario's truth.
/// A tracker's (a robot's own joint map's) activities as a field.
fn tracker_field(s: &Scenario, t: &Tracker) -> ActivityField {
    ActivityField::new(
        *t.grid(),
        t.activities(),
        s.calibration(),
        t.config().joint.reach_m,
    )
}

fn robot_field_rmse(s: &Scenario, brain: &mut Robot, t: f64) -> Result<f64, HarnessError> {
    let field = match brain.tracker() {
        Some(t) => tracker_field(s, t),
        None => crate::joint::cell_field(s, brain.map_mut())?,
    };
    Ok(crate::joint::score_at(s, &field, t).count_rate_rel_rmse)
}

/// Runs the scenario to completion or its time limit.
pub fn run(s: &Scenario, opts: &Options) -> Result<Outcome, HarnessError> {
    let f = &s.file;
    let radio = config::radio(s);
    let mut units: Vec<Unit> = Vec::with_capacity(s.robots.len());
    let keys = config::SimKeys::new(s, SIM_SWARM)?;
    for r in &s.robots {
        let credentials = keys
            .credentials(r.id)
            .expect("every scenario robot has keys");
        units.push(Unit {
            brain: Robot::new(config::robot_config(s, r.id, credentials)?, r.start)
                .map_err(|source| HarnessError::Robot { id: r.id, source })?,
            hw: SimHardware::new(s, r.id, r.start, f.seed),
            command: DriveCommand::STOP,
            alive: true,
            bytes: 0,
            track: vec![r.start],
        });
    }
    // The robots' maps and the union merge the same records: their footprints are
    // computed once. Robots that meet exchange their histories, and pass them on at the next
    // meeting, so the memo keeps the last 512 records per robot (about 4 MB per robot; with a
    // few seconds' worth, 64 robots on 1 km² ran at 50 simulated s per wall s, with this 68).
    let footprints = FootprintCache::new(512 * units.len().max(1) + 1024);
    // Likewise the rows of the joint model (about 24 kB each on the default grid).
    let rows = RowCache::new(512 * units.len().max(1) + 1024);
    // And a signature is verified once per process, not once per receiver: one a robot made
    // is known good to the others without verifying it at all.
    let verified = radsurf_proto::trust::VerifyMemo::default();
    for u in units.iter_mut() {
        u.brain.share_verify_memo(verified.clone());
        u.brain.map_mut().share_footprints(footprints.clone());
        if let Some(t) = u.brain.tracker_mut() {
            t.share_rows(rows.clone());
        }
    }
    let mut union = Map::new(config::map_config(s)?)?;
    union.share_footprints(footprints.clone());
    let dt = f.sensor.integration_s;
    let mut t = 0.0;
    let mut distance = 0.0;
    let mut msg_counter: u64 = 0;
    let mut series = Vec::new();
    let mut next_sample = 0.0;
    let mut next_score = 0.0;
    let mut next_snapshot = 0.0;
    let mut retask = opts.retask.clone();
    let mut complete = false;
    let mut t_complete_s: Option<f64> = None;
    let mut tick_us: Vec<f64> = Vec::new();
    let world = s.world();
    let mut events = events_of(s);
    // Since when the sources have been right at every look (None: wrong at the last look).
    let mut right_since: Option<f64> = None;
    let mut next_look = opts.sources_every_s;
    // Wall seconds spent looking for sources (not part of the mission's own time).
    let mut look_wall = 0.0;
    let mission_clock = std::time::Instant::now();
    let steps = (f.duration_s / dt).ceil() as u64;
    for _ in 0..steps {
        // Hardware.
        let mut readings: Vec<Vec<Reading>> = Vec::with_capacity(units.len());
        for u in units.iter_mut() {
            let mut rs = Vec::new();
            if u.alive {
                let sensed = u.hw.sense(u.command, t, dt);
                for act in &sensed.actual {
                    distance += act.length();
                }
                rs = sensed.readings;
                u.track.push(u.hw.drive.actual_position());
            }
            readings.push(rs);
        }
        t += dt;
        if let Some((id, at)) = opts.remove {
            if t >= at {
                for u in units.iter_mut().filter(|u| u.brain.id() == id) {
                    u.alive = false;
                }
            }
        }
        if let Some((at, cmd)) = &retask {
            if t >= *at {
                // The operator's plan, made from the plan in force (every robot's: they all
                // follow the initial plan until now).
                let base = units[0].brain.plan();
                let mut plan = base.apply(cmd);
                plan.version = plan_version(t, base.version);
                let signed = SignedPlan::sign(plan, cmd.clone(), SIM_SWARM, &keys.operator);
                for u in units.iter_mut().filter(|u| u.alive) {
                    u.brain
                        .on_plan(t, &signed, true)
                        .map_err(HarnessError::Retask)?;
                }
                // The union map follows the new region too.
                if let Command::SetRegion(v) = cmd {
                    let target = union.config().target_bits;
                    union = union.rebuilt(ConvexPolygon::from_xy(v)?, target)?;
                }
                retask = None;
            }
        }
        // Brains.
        let mut outbox: Vec<(usize, Outgoing)> = Vec::new();
        for (k, u) in units.iter_mut().enumerate() {
            if !u.alive {
                continue;
            }
            let before = u.brain.map().prefix(u.brain.id());
            let clock = std::time::Instant::now();
            let actions = u.brain.on_tick(t, u.hw.drive.position(), &readings[k]);
            tick_us.push(clock.elapsed().as_secs_f64() * 1e6);
            u.command = DriveCommand {
                velocity: actions.velocity,
            };
            let id = u.brain.id();
            let fresh: Vec<_> = u.brain.map().range(id, before, u64::MAX).copied().collect();
            union.merge_all(&fresh);
            outbox.extend(actions.messages.into_iter().map(|m| (k, m)));
        }
        deliver(&mut units, outbox, &radio, &mut msg_counter, t);
        if opts.series_every_s > 0.0 && t + 1e-9 >= next_sample {
            let st = union.stats();
            let clock = std::time::Instant::now();
            let (fraction_done, count_rate_rel_rmse) = match units.iter_mut().find(|u| u.alive) {
                Some(u) => {
                    let done = u.brain.fraction_done();
                    let rmse = if opts.score_every_s > 0.0 && t + 1e-9 >= next_score {
                        next_score += opts.score_every_s;
                        Some(robot_field_rmse(s, &mut u.brain, t)?)
                    } else {
                        None
                    };
                    (done, rmse)
                }
                None => (0.0, None),
            };
            let snapshot_count_rate_rel_rmse = if opts.snapshot_every_s > 0.0
                && t + 1e-9 >= next_snapshot
                && f.map.model == MapModel::Joint
            {
                next_snapshot += opts.snapshot_every_s;
                let c = crate::joint::canonical(s, &mut union)?;
                Some(crate::joint::score_at(s, &c.map.field(), t).count_rate_rel_rmse)
            } else {
                None
            };
            look_wall += clock.elapsed().as_secs_f64();
            series.push(Sample {
                t,
                fraction_at_target: st.fraction_at_target,
                mean_entropy_bits: st.mean_entropy_bits,
                fraction_done,
                count_rate_rel_rmse,
                snapshot_count_rate_rel_rmse,
            });
            next_sample += opts.series_every_s;
        }
        if opts.sources_every_s > 0.0 && t + 1e-9 >= next_look {
            let clock = std::time::Instant::now();
            // Seeded by the first live robot's own joint map, if it keeps one.
            let field = units
                .iter()
                .find(|u| u.alive)
                .and_then(|u| u.brain.tracker())
                .map(|t| tracker_field(s, t));
            // Where the robots' maps raised change alarms, the look's source fit leaves out
            // the older records there, as the canonical map's does.
            let forget =
                crate::joint::SOURCE_FIT_FORGET * radsurf_map::ChangeConfig::default().forget_m;
            let discs: Vec<(f64, Point, f64)> = units
                .iter()
                .filter(|u| u.alive)
                .filter_map(|u| u.brain.tracker())
                .flat_map(|t| t.alarms().iter().map(|a| (a.change.t_s, a.focus, forget)))
                .collect();
            let found = if discs.is_empty() {
                crate::joint::find_sources(s, &mut union, field.as_ref())
            } else {
                let records: Vec<radsurf_map::Record> = union.records().copied().collect();
                let mut kept = Map::new(config::map_config(s)?)?;
                kept.share_footprints(footprints.clone());
                kept.merge_all(&crate::joint::not_forgotten(&records, &discs));
                crate::joint::find_sources(s, &mut kept, field.as_ref())
            };
            look_wall += clock.elapsed().as_secs_f64();
            detect(&mut events, s, &found, t);
            if sources_right(&found, &truth_at(&world, t)) {
                right_since.get_or_insert(t);
            } else {
                right_since = None;
            }
            next_look += opts.sources_every_s;
        }
        if let Some(p) = opts.progress {
            // The first live robot's own count of the region done (cheap: the joint map
            // recounts at most every ten simulated seconds).
            let done = units
                .iter_mut()
                .find(|u| u.alive)
                .map_or(0.0, |u| u.brain.fraction_done());
            p(t, f.duration_s, done);
        }
        let live: Vec<&Unit> = units.iter().filter(|u| u.alive).collect();
        if !live.is_empty() && live.iter().all(|u| u.brain.mode() == Mode::Complete) {
            complete = true;
            t_complete_s.get_or_insert(t);
            break;
        }
        // Persistent monitoring: complete is a moment, not the end.
        if !live.is_empty() && live.iter().all(|u| u.brain.mode() == Mode::Patrolling) {
            complete = true;
            t_complete_s.get_or_insert(t);
        }
    }
    // The mission is over: every robot heads for the rally point, measuring no more, and the
    // robots keep talking until their maps agree (records still in flight, or held by robots
    // that the radio range had kept apart, arrive hop by hop), for at most ten minutes.
    let mission_end = t;
    // The partition as the mission ended: once the robots gather at the rally point their
    // cells are thin rays out of it, which say nothing.
    let cells_at_end: Vec<Vec<Point>> = units
        .iter()
        .filter(|u| u.alive)
        .filter_map(|u| u.brain.cell())
        .map(|c| c.vertices().to_vec())
        .collect();
    let mission_wall_s = mission_clock.elapsed().as_secs_f64() - look_wall;
    let rally = s.rally;
    let settle_steps = if opts.skip_settle {
        0
    } else {
        (600.0 / dt).ceil() as u64
    };
    for _ in 0..settle_steps {
        let live: Vec<[u8; 32]> = units
            .iter()
            .filter(|u| u.alive)
            .map(|u| u.brain.map().digest())
            .collect();
        if live.windows(2).all(|w| w[0] == w[1]) {
            break;
        }
        let mut outbox: Vec<(usize, Outgoing)> = Vec::new();
        for (k, u) in units.iter_mut().enumerate() {
            if !u.alive {
                continue;
            }
            let to = rally - u.hw.drive.actual_position();
            let v = if to.norm() > f.drive.max_speed_mps {
                to * (f.drive.max_speed_mps / to.norm())
            } else {
                to
            };
            u.hw.drive.step(DriveCommand { velocity: v }, t, dt);
            u.track.push(u.hw.drive.actual_position());
            let actions = u.brain.on_tick(t + dt, u.hw.drive.position(), &[]);
            outbox.extend(actions.messages.into_iter().map(|m| (k, m)));
        }
        t += dt;
        deliver(&mut units, outbox, &radio, &mut msg_counter, t);
    }
    let t = mission_end;
    let joint = if opts.joint || f.map.model == MapModel::Joint {
        Some(crate::joint::canonical(s, &mut union)?)
    } else {
        None
    };
    let found = match &joint {
        Some(j) => j.found.clone(),
        None => crate::joint::find_sources(s, &mut union, None),
    };
    detect(&mut events, s, &found, t);
    let truth = truth_at(&world, t);
    let t_sources_s = if sources_right(&found, &truth) {
        Some(right_since.unwrap_or(t))
    } else {
        None
    };
    let score = score(&found, &truth, 3.0);
    let live: Vec<&Unit> = units.iter().filter(|u| u.alive).collect();
    let digests: Vec<(u32, String)> = live
        .iter()
        .map(|u| (u.brain.id(), u.brain.map().digest_short()))
        .collect();
    let digests_agree = digests.windows(2).all(|w| w[0].1 == w[1].1);
    let total_bytes: u64 = units.iter().map(|u| u.bytes).sum();
    let alarms = alarms_of(s, &units);
    Ok(Outcome {
        scenario: f.name.clone(),
        strategy: f.control.strategy,
        complete,
        t_complete_s,
        sim_time_s: t,
        found,
        score,
        distance_m: distance,
        escapes: units.iter().map(|u| u.brain.escapes()).sum(),
        bytes_per_robot_per_s: total_bytes as f64 / units.len() as f64 / t.max(dt),
        digests_agree,
        digests,
        tracks: units.iter().map(|u| u.track.clone()).collect(),
        cells: cells_at_end,
        positions: units.iter().map(|u| u.hw.drive.actual_position()).collect(),
        ids: units.iter().map(|u| u.brain.id()).collect(),
        series,
        plan_versions: live
            .iter()
            .map(|u| (u.brain.id(), u.brain.plan().version))
            .collect(),
        union,
        tick_us,
        mission_wall_s,
        t_sources_s,
        joint,
        events,
        alarms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(name: &str) -> Scenario {
        let path = format!(
            "{}/../../deploy/scenarios/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn default_scenario_with_four_robots_completes_and_finds_the_source() {
        let s = Scenario::default_scenario().with_robot_count(4).unwrap();
        let o = run(&s, &Options::default()).unwrap();
        assert!(o.complete, "not complete after {} s", o.sim_time_s);
        assert_eq!(o.score.recall, 1.0, "{:?}", o.score);
        assert!(o.score.mean_position_error_m < 1.0, "{:?}", o.score);
        assert!(o.digests_agree, "{:?}", o.digests);
    }

    #[test]
    fn a_weak_source_beside_a_strong_one_is_found_from_the_joint_maps_peaks() {
        // The lawnmower on weak_strong: the per-cell map smears the 1500 cps source over
        // tens of metres, and its local maxima gave the fit no candidate at the 40 cps one
        // (recall 0.5 with seed 1 before the fit took the joint map's peaks).
        let mut s = scenario("weak_strong").with_strategy(Strategy::Lawnmower);
        s.file.seed = 1;
        let o = run(&s, &Options::default()).unwrap();
        assert!(o.joint.is_some());
        let truth: Vec<(Point, f64)> = s.sources.iter().map(|x| (x.position, x.activity)).collect();
        let sc = score(&o.found, &truth, 1.0);
        assert_eq!((sc.recall, sc.precision), (1.0, 1.0), "{:?}", o.found);
        assert!(sc.mean_position_error_m < 0.5, "{sc:?}");
    }

    #[test]
    fn a_source_that_appears_mid_mission_is_an_event_the_looks_time() {
        let text = std::fs::read_to_string(format!(
            "{}/../../deploy/scenarios/quick.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
        .replacen(
            "[[robots]]",
            "[[sources]]\nposition = [10.5, 32.5]\nactivity = 200.0\nappear_s = 60.0\n\n[[robots]]",
            1,
        );
        let s = Scenario::from_toml(&text).unwrap();
        assert!(s.world().changes());
        let o = run(
            &s,
            &Options {
                sources_every_s: 30.0,
                ..Options::default()
            },
        )
        .unwrap();
        assert_eq!(o.events.len(), 1, "{:?}", o.events);
        let e = o.events[0];
        assert_eq!((e.kind, e.source, e.t_world_s), ("appear", 1, 60.0));
        let delay = e.t_detect_s.expect("the new source was found");
        // Found at a look, after it appeared: looks fall every 30 s.
        assert!(delay >= 0.0 && (e.t_world_s + delay) % 30.0 == 0.0, "{e:?}");
        assert!(o.complete, "{}", o.sim_time_s);
        assert_eq!((o.score.truth, o.score.recall), (2, 1.0), "{:?}", o.score);
    }

    /// The quick scenario in persistent monitoring for `duration` s, with `extra` TOML
    /// before its robot.
    fn persistent_quick(extra: &str, duration: f64) -> Scenario {
        let text = std::fs::read_to_string(format!(
            "{}/../../deploy/scenarios/quick.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
        .replacen(
            "rally = [0.0, 0.0]",
            "rally = [0.0, 0.0]\npersistent = true",
            1,
        )
        .replacen("[[robots]]", &format!("{extra}\n[[robots]]"), 1);
        let mut s = Scenario::from_toml(&text).unwrap();
        s.file.duration_s = duration;
        s
    }

    #[test]
    fn in_persistent_monitoring_a_source_appearing_on_cleared_ground_is_found_and_mapped() {
        // Quick completes in about 300 s; the source appears at 500 s on ground by then
        // cleared, and the robot patrols.
        let s = persistent_quick(
            "[[sources]]\nposition = [10.5, 32.5]\nactivity = 200.0\nappear_s = 500.0\n",
            1400.0,
        );
        let o = run(
            &s,
            &Options {
                sources_every_s: 30.0,
                ..Options::default()
            },
        )
        .unwrap();
        let t_complete = o.t_complete_s.expect("complete before the appearance");
        assert!(t_complete < 500.0, "{t_complete}");
        assert_eq!(o.sim_time_s, 1400.0, "persistent missions run to the limit");
        let e = o.events[0];
        let delay = e.t_detect_s.expect("the new source was found");
        assert!(delay <= 300.0, "{e:?}");
        assert!(
            !o.alarms.is_empty() && o.alarms.iter().all(|a| !a.false_alarm),
            "{:?}",
            o.alarms
        );
        assert!(o.alarms.iter().any(|a| a.kind == "rise"), "{:?}", o.alarms);
        // The canonical map forgot there too: the new source near its truth.
        let j = o.joint.as_ref().expect("joint model");
        assert!(!j.changes.is_empty());
        let new = o
            .found
            .iter()
            .find(|f| {
                (Point::new(f.position[0], f.position[1]) - Point::new(10.5, 32.5)).norm() < 1.0
            })
            .unwrap_or_else(|| panic!("{:?}", o.found));
        assert!((new.activity - 200.0).abs() < 0.2 * 200.0, "{new:?}");
    }

    #[test]
    fn persistent_monitoring_of_a_world_that_does_not_change_raises_no_alarm() {
        let s = persistent_quick("", 1800.0);
        let o = run(&s, &Options::default()).unwrap();
        assert!(o.t_complete_s.is_some());
        assert!(o.alarms.is_empty(), "{:?}", o.alarms);
        assert!(o.joint.as_ref().unwrap().changes.is_empty());
        assert_eq!(
            (o.score.recall, o.score.precision),
            (1.0, 1.0),
            "{:?}",
            o.score
        );
    }

    #[test]
    fn a_move_is_detected_where_the_source_went_not_where_it_set_out() {
        let text = std::fs::read_to_string(format!(
            "{}/../../deploy/scenarios/carried.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let s = Scenario::from_toml(&text).unwrap();
        let mut events = events_of(&s);
        assert_eq!(events.len(), 1);
        assert_eq!((events[0].kind, events[0].t_world_s), ("move", 600.0));
        let at = |x: f64, y: f64| FoundSource {
            position: [x, y],
            activity: 200.0,
            position_sd: [0.1; 2],
            activity_sd: 5.0,
        };
        // Before it moves, and at its start once it has gone: not detected.
        detect(&mut events, &s, &[at(10.0, 50.0)], 590.0);
        detect(&mut events, &s, &[at(10.0, 50.0)], 600.0);
        detect(&mut events, &s, &[at(10.0, 50.0)], 700.0);
        assert_eq!(events[0].t_detect_s, None);
        // Found within a metre of where it stopped (90, 50), 100 s after it set out.
        detect(&mut events, &s, &[at(89.5, 50.4)], 700.0);
        assert_eq!(events[0].t_detect_s, Some(100.0));
    }

    #[test]
    fn a_robot_removed_mid_run_leaves_its_area_to_the_others() {
        let mut s = Scenario::default_scenario().with_robot_count(4).unwrap();
        // Three robots need longer than the default hour for the whole square.
        s.file.duration_s = 7200.0;
        let o = run(
            &s,
            &Options {
                remove: Some((2, 400.0)),
                ..Options::default()
            },
        )
        .unwrap();
        assert!(o.complete, "not complete after {} s", o.sim_time_s);
        assert_eq!(o.digests.len(), 3);
        assert!(o.digests_agree, "{:?}", o.digests);
        // Every record robot 2 made before it died reached the survivors.
        assert!(o.union.range(2, 0, u64::MAX).count() > 300);
    }

    #[test]
    fn a_radio_shorter_than_the_region_still_ends_with_equal_digests() {
        let mut s = scenario("long_strip");
        s.file.duration_s = 900.0;
        let o = run(&s, &Options::default()).unwrap();
        // Robots spread out beyond radio range, then records travel hop by hop; within a
        // few state periods after the run every live robot holds the same set.
        assert!(o.digests_agree, "{:?}", o.digests);
    }

    #[test]
    fn a_region_retask_is_obeyed() {
        let mut s = Scenario::default_scenario().with_robot_count(3).unwrap();
        s.file.duration_s = 7200.0;
        let left = vec![[0.0, 0.0], [50.0, 0.0], [50.0, 100.0], [0.0, 100.0]];
        let o = run(
            &s,
            &Options {
                retask: Some((200.0, Command::SetRegion(left))),
                ..Options::default()
            },
        )
        .unwrap();
        // Every robot follows the operator's plan, issued at 200 s (its version: the issue
        // time in milliseconds).
        assert!(
            o.plan_versions.iter().all(|&(_, v)| v == 200_000),
            "{:?}",
            o.plan_versions
        );
        assert!(o.complete, "not complete after {} s", o.sim_time_s);
        // Cells of the new region are all at target; the union map was rebuilt on it.
        assert_eq!(o.union.config().region.area(), 5000.0);
        for p in &o.positions {
            // (No robot is lost in this run: every final position is a live robot's.)
            assert!(p.x <= 50.0 + 1e-6, "robot outside the new region at {p:?}");
        }
    }

    #[test]
    fn runs_are_deterministic() {
        let s = Scenario::default_scenario().with_robot_count(2).unwrap();
        let mut s = s;
        s.file.duration_s = 300.0;
        let opts = Options {
            series_every_s: 10.0,
            ..Options::default()
        };
        let mut a = run(&s, &opts).unwrap();
        let mut b = run(&s, &opts).unwrap();
        assert_eq!(a.union.digest(), b.union.digest());
        assert_eq!(a.series, b.series);
        assert_eq!(a.distance_m, b.distance_m);
        assert_eq!(a.union.stats(), b.union.stats());
        assert_eq!(a.digests, b.digests);
    }
}
