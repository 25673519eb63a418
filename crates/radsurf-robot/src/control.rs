//! The controllers: information surfing (DESIGN.md's law with the stagnation escape) and the
//! baselines `lawnmower`, `lloyd` and `random`.

use crate::{Robot, Strategy};
use radsurf_map::{CellCursor, Tracker};
use radsurf_math::control::sensing;
use radsurf_math::grid::Grid;
use radsurf_math::measurement::{splitmix64, unit_interval, SPLITMIX_GAMMA};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Point, Vector};

/// Window over which a surfing robot must reduce the information within reach.
const PROGRESS_WINDOW_S: f64 = 8.0;
/// An escape heads for the nearest unfinished cell among the least measured ones: those whose
/// exposure is at most this factor times the least exposure of an unfinished cell of the
/// robot's Voronoi cell, plus [`LEAST_MEASURED_SLACK`].
const LEAST_MEASURED_FACTOR: f64 = 2.0;
/// See [`LEAST_MEASURED_FACTOR`]; seconds per square metre.
const LEAST_MEASURED_SLACK: f64 = 1.0;
/// Length of a surfing step, as a fraction of the sensing range.
const STEP_FRACTION: f64 = 0.25;
/// A waypoint this close is reached, metres.
const ARRIVED_M: f64 = 0.25;
/// Before it surfs, a robot alone in its swarm (a roster of one) with the joint model drives
/// once round the region at this fraction of the detection-limit lane spacing inside its edge
/// (2.5 m on the shipped scenarios). The gradient leaves the edge strips and corners for the
/// end: half of a footprint there lies outside the region, and a nearly cleared cell's density
/// is under a bit. On default's one robot (48 seeds) offsets of 2, 2.5, 3, 4 and 5 m gave 1455,
/// 1395, 1411, 1432 and 1491 s against 1571 s without the lap. With two to four robots, laps of
/// each robot's part of the edge made every scenario tried later (close_pair 396 -> 549 s,
/// hexagon 640 -> 775, weak_strong 1158 -> 1415, road_spill 689 -> 747): a swarm does not lap
/// (docs/strategies.md, session 25).
const EDGE_LAP_FRACTION: f64 = 0.25;
/// An edge lap's waypoint this far outside the robot's current Voronoi cell is another
/// robot's: dropped, metres (waypoints on the cell's border are clipped onto it).
const EDGE_LAP_SLACK_M: f64 = 1.0;

/// What a controller remembers between ticks.
#[derive(Debug, Clone)]
pub(crate) struct ControlState {
    /// A committed waypoint (stagnation escape, lawnmower lane end, random target).
    waypoint: Option<Point>,
    /// The surfing step in progress: a point a fixed step along the last gradient.
    step: Option<Point>,
    /// Start of the progress window: time and objective then.
    progress: Option<(f64, f64)>,
    /// Lawnmower lanes still to drive.
    lanes: Vec<Point>,
    /// Whether lanes were planned since the last reset.
    planned: bool,
    /// The edge lap still to drive before surfing, popped from the back.
    edge_lap: Vec<Point>,
    /// Whether the edge lap was planned since the last reset.
    edge_planned: bool,
    /// Escapes so far.
    pub escapes: u64,
    /// SplitMix64 state of the random strategy.
    rng: u64,
}

impl ControlState {
    pub(crate) fn new(seed: u64, id: u32) -> Self {
        Self {
            waypoint: None,
            step: None,
            progress: None,
            lanes: Vec::new(),
            planned: false,
            edge_lap: Vec::new(),
            edge_planned: false,
            escapes: 0,
            rng: seed ^ (u64::from(id) << 32) ^ 0x2545_f491_4f6c_dd1d,
        }
    }

    /// Forgets plans that depended on the old region or target.
    pub(crate) fn reset(&mut self) {
        self.waypoint = None;
        self.step = None;
        self.progress = None;
        self.lanes.clear();
        self.planned = false;
        self.edge_lap.clear();
        self.edge_planned = false;
    }

    /// The next uniform number in `[0, 1)` of the random strategy's SplitMix64 stream.
    fn uniform(&mut self) -> f64 {
        self.rng = self.rng.wrapping_add(SPLITMIX_GAMMA);
        unit_interval(splitmix64(self.rng))
    }
}

/// Reads, cell by cell, whether work is left there (entropy above target for the cell
/// model; neither cleared nor explained for the joint model) and the cell's exposure.
enum Cells<'a> {
    /// The per-cell model, with the target entropy.
    Cell(CellCursor<'a>, f64),
    /// The joint model (its found sources computed beforehand).
    Joint(&'a Tracker),
}

impl Cells<'_> {
    /// `(unfinished, exposure)` of cell `(i, j)`, `None` outside the region.
    fn get(&mut self, i: usize, j: usize) -> Option<(bool, f64)> {
        match self {
            Cells::Cell(cursor, target) => cursor
                .get(i, j)
                .map(|c| (c.entropy_bits > *target, c.exposure)),
            Cells::Joint(t) => t.unfinished_cached(i, j),
        }
    }

    /// Whether cell `(i, j)` is unfinished with its exposure, if it is in the region and its
    /// exposure passes `wanted`; `Some((false, exposure))` when it does not. For the joint
    /// map the exposure is read first, and the test for work left (the clearing's tail
    /// probabilities, the found sources) made only where it would matter: the scans below
    /// look for the least or a bounded exposure over a whole Voronoi cell.
    fn get_if(&mut self, i: usize, j: usize, wanted: impl Fn(f64) -> bool) -> Option<(bool, f64)> {
        match self {
            Cells::Joint(t) => {
                let e = t.exposure(i, j)?;
                if wanted(e) {
                    t.unfinished_cached(i, j)
                } else {
                    Some((false, e))
                }
            }
            cells => cells.get(i, j),
        }
    }
}

impl Robot {
    /// Brings the map the controller reads up to date: every entropy (cell model), or the
    /// found sources (joint model).
    fn refresh_for_search(&mut self) {
        match self.tracker.as_mut() {
            Some(t) => {
                t.sources();
            }
            None => self.map.refresh(),
        }
    }

    /// A reader of the map the controller steers by; call
    /// [`refresh_for_search`](Self::refresh_for_search) first.
    fn cells(&self) -> Cells<'_> {
        match self.tracker.as_ref() {
            Some(t) => Cells::Joint(t),
            None => Cells::Cell(self.map.cursor(), self.map.config().target_bits),
        }
    }
}

/// Whether the map cell containing `q` still holds work.
fn unfinished(robot: &mut Robot, q: Point) -> bool {
    let g = *robot.map.grid();
    match g.cell_of(q) {
        Some((i, j)) => {
            if let Some(t) = robot.tracker.as_mut() {
                return t.unfinished(i, j).is_some_and(|c| c.0);
            }
            robot.map.refresh_window(i..i + 1, j..j + 1);
            robot
                .map
                .cell(i, j)
                .is_some_and(|c| c.entropy_bits > robot.map.config().target_bits)
        }
        None => false,
    }
}

/// The least exposure of an unfinished cell inside `poly`, if any is unfinished. Stops at
/// the first unmeasured one (exposure zero).
fn min_unfinished_exposure(robot: &Robot, poly: &ConvexPolygon) -> Option<f64> {
    let g = *robot.map.grid();
    let mut best: Option<f64> = None;
    let mut cells = robot.cells();
    g.for_each_span(poly, None, |j, cols| {
        if best == Some(0.0) {
            return;
        }
        for i in cols {
            let lower = |e: f64| best.is_none_or(|b| e < b);
            if let Some((open, exposure)) = cells.get_if(i, j, lower) {
                if open && best.is_none_or(|b| exposure < b) {
                    best = Some(exposure);
                    if exposure <= 0.0 {
                        return;
                    }
                }
            }
        }
    });
    best
}

/// The nearest centre of an unfinished cell inside `poly` with exposure at most
/// `max_exposure`, at least `min_dist` away. Nearest in travel time: the drive turns in place before
/// it drives, so a cell straight ahead is nearer than one as far behind (without this, the
/// cleanup of a patch of unfinished cells turned around at every cell).
fn nearest_unfinished(
    robot: &Robot,
    poly: &ConvexPolygon,
    min_dist: f64,
    max_exposure: f64,
) -> Option<Point> {
    let min2 = min_dist * min_dist;
    let g = *robot.map.grid();
    let p = robot.position;
    let speed = robot.cfg.max_speed.max(1e-9);
    let turn_rate = robot.cfg.max_turn_rate.max(1e-9);
    let heading = robot.heading;
    let cost = |dx: f64, dy: f64, d: f64| {
        let turn = heading.map_or(0.0, |h| {
            let e = dy.atan2(dx) - h;
            ((e + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI)
                .abs()
        });
        d / speed + turn / turn_rate
    };
    // Rows nearest the robot first, and in each row outward from its column, so that the
    // search stops as soon as the distance alone costs more than the best found.
    let mut rows = Vec::new();
    g.for_each_span(poly, None, |j, cols| rows.push((j, cols)));
    rows.sort_by(|a, b| {
        (g.center_y(a.0) - p.y)
            .abs()
            .total_cmp(&(g.center_y(b.0) - p.y).abs())
    });
    let mut best: Option<(f64, Point)> = None;
    let mut cells = robot.cells();
    let mut unfinished_at = |i: usize, j: usize| {
        cells
            .get_if(i, j, |e| e <= max_exposure)
            .is_some_and(|(open, exposure)| open && exposure <= max_exposure)
    };
    for (j, cols) in rows {
        let y = g.center_y(j);
        let dy = y - p.y;
        if best.is_some_and(|b| dy.abs() / speed >= b.0) {
            break;
        }
        let start = (((p.x - g.origin().x) / g.cell() - 0.5).round().max(0.0) as usize)
            .clamp(cols.start, cols.end - 1);
        let mut scan = |it: &mut dyn Iterator<Item = usize>| {
            for i in it {
                let x = g.center_x(i);
                let dx = x - p.x;
                let d2 = dx * dx + dy * dy;
                let d = d2.sqrt();
                if best.is_some_and(|b| d / speed >= b.0) {
                    break;
                }
                if d2 >= min2 && unfinished_at(i, j) {
                    let c = cost(dx, dy, d);
                    if best.is_none_or(|b| c < b.0) {
                        best = Some((c, Point::new(x, y)));
                    }
                }
            }
        };
        scan(&mut (start..cols.end));
        scan(&mut (cols.start..start).rev());
    }
    best.map(|b| b.1)
}

/// The information-surfing gradient `gain * ∂H/∂p` over the cell, and the objective `H_i`.
fn surf_gradient(robot: &mut Robot, cell: &ConvexPolygon) -> (Vector, f64) {
    let p = robot.position;
    let r = robot.cfg.range_m;
    let g = *robot.map.grid();
    let cols = g.columns_in(p.x - r, p.x + r);
    let rows = g.rows_in(p.y - r, p.y + r);
    if cols.is_empty() || rows.is_empty() {
        return (Vector::zeros(), 0.0);
    }
    let focus = robot.focus.clone();
    let weight = move |q: Point| match &focus {
        Some((poly, w)) if poly.contains(q) => *w,
        _ => 1.0,
    };
    let phi = match robot.tracker.as_mut() {
        Some(t) => t.density(cols.clone(), rows.clone(), weight),
        None => robot.map.density(cols.clone(), rows.clone(), weight),
    };
    let origin = Point::new(
        g.origin().x + cols.start as f64 * g.cell(),
        g.origin().y + rows.start as f64 * g.cell(),
    );
    let Ok(sub) = Grid::new(origin, g.cell(), cols.len(), rows.len()) else {
        return (Vector::zeros(), 0.0);
    };
    let s = sensing(&sub, &phi, cell, p, &robot.perf);
    (
        s.gradient * (robot.cfg.gain * robot.cfg.max_speed / frontier_gradient(robot)),
        s.objective,
    )
}

/// The gradient `∂H/∂p` of a robot on a straight edge between unmeasured ground and ground at
/// target: `2 ∫ |f'(r)| r dr (h_prior - h_target) = 1.5 R (h_prior - h_target)` (bits times
/// metres). The law's velocity is `gain * max_speed * ∂H/∂p` over this, so that the gain is
/// dimensionless (with gain 1 such an edge drives at top speed) and the stagnation threshold,
/// a fraction of the top speed, means the same for any range, prior and target.
fn frontier_gradient(robot: &Robot) -> f64 {
    let drop = match robot.tracker.as_ref() {
        // The joint model's density on unmeasured ground, to none on cleared ground.
        Some(t) => t.phi_max(),
        None => {
            let c = robot.map.config();
            c.prior.max_entropy_bits() - c.target_bits
        }
    };
    1.5 * robot.cfg.range_m * drop.max(1e-9)
}

/// Heads for the committed escape waypoint while its map cell is unfinished and inside the
/// robot's Voronoi cell, until within [`ARRIVED_M`] of it; otherwise drops it.
///
/// Arrival ends the escape even if the cell is still unfinished: a cell beside an unlocalised
/// source stays unfinished while a detector parks on it, since a parked detector learns only
/// the source's distance, never its bearing (the exposure depends on `|q - p|` alone). Kept
/// until finished, such a waypoint held a robot on a source's cell for good.
fn follow_escape(robot: &mut Robot, cell: Option<&ConvexPolygon>) -> Option<Vector> {
    let w = robot.ctl.waypoint?;
    let keep = (w - robot.position).norm() > ARRIVED_M
        && cell.is_none_or(|c| c.contains(w))
        && unfinished(robot, w);
    follow_if(robot, w, keep)
}

/// Heads for the committed waypoint (a lane end, a random target) until within
/// [`ARRIVED_M`] of it; then drops it.
fn follow_until_reached(robot: &mut Robot) -> Option<Vector> {
    let w = robot.ctl.waypoint?;
    let keep = (w - robot.position).norm() > ARRIVED_M;
    follow_if(robot, w, keep)
}

/// Heads for `w` if `keep`, else forgets the waypoint.
fn follow_if(robot: &mut Robot, w: Point, keep: bool) -> Option<Vector> {
    if keep {
        Some(robot.towards(w))
    } else {
        robot.ctl.waypoint = None;
        None
    }
}

/// Commits to the nearest unfinished cell of `cell` among the least measured ones (see
/// [`LEAST_MEASURED_FACTOR`]), else to the nearest unfinished cell of `cell` at least
/// `min_dist` away, else of the whole region (which moves this robot toward the work left and shares
/// it), and counts an escape.
fn escape(robot: &mut Robot, cell: Option<&ConvexPolygon>, min_dist: f64) -> Vector {
    // The search looks at the whole cell: bring it up to date.
    robot.refresh_for_search();
    // Never the cell the robot stands on: an escape moves (see `follow_escape`).
    let min_dist = min_dist.max(robot.map.grid().cell());
    let least = |robot: &Robot, poly: &ConvexPolygon| {
        min_unfinished_exposure(robot, poly).map_or(f64::INFINITY, |e| {
            LEAST_MEASURED_FACTOR * e + LEAST_MEASURED_SLACK
        })
    };
    let any = f64::INFINITY;
    let target = cell
        .and_then(|c| nearest_unfinished(robot, c, min_dist, least(robot, c)))
        .or_else(|| cell.and_then(|c| nearest_unfinished(robot, c, min_dist, any)))
        .or_else(|| {
            let region = robot.region.clone();
            nearest_unfinished(robot, &region, min_dist, any)
        })
        .or_else(|| cell.and_then(|c| nearest_unfinished(robot, c, robot.map.grid().cell(), any)));
    match target {
        Some(t) => {
            robot.ctl.waypoint = Some(t);
            robot.ctl.escapes += 1;
            robot.towards(t)
        }
        None => Vector::zeros(),
    }
}

/// The joint model's lane spacing for this robot: the widest at which one pass each way
/// clears empty ground at the detection limit, at most the sensing range; `None` for the cell
/// model.
fn joint_lane_spacing(robot: &Robot) -> Option<f64> {
    let t = robot.tracker.as_ref()?;
    let c = robot.cfg.calibration;
    Some(t.config().lane_spacing(
        c.chi,
        c.standoff_m,
        c.background_cps,
        robot.cfg.max_speed,
        robot.cfg.range_m,
    ))
}

/// Lanes over `cell`, boustrophedon, starting at the end nearest the robot: half a sensing
/// range apart for the cell model (whose target a cell reaches only close to a lane); for
/// the joint model, the widest spacing at which one pass clears empty ground at the detection
/// limit, at most the sensing range (as a survey planner sets it).
fn plan_lanes(robot: &Robot, cell: &ConvexPolygon) -> Vec<Point> {
    let spacing = joint_lane_spacing(robot).unwrap_or(robot.cfg.range_m / 2.0);
    let (lo, hi) = cell.bounds();
    let mut lanes = Vec::new();
    let mut y = lo.y + spacing / 2.0;
    let mut flip = false;
    while y < hi.y {
        if let Some((a, b)) = cell.x_span(y) {
            let (a, b) = (Point::new(a, y), Point::new(b, y));
            if flip {
                lanes.push(b);
                lanes.push(a);
            } else {
                lanes.push(a);
                lanes.push(b);
            }
            flip = !flip;
        }
        y += spacing;
    }
    if let (Some(first), Some(last)) = (lanes.first(), lanes.last()) {
        if (*last - robot.position).norm() < (*first - robot.position).norm() {
            lanes.reverse();
        }
    }
    lanes.reverse(); // popped from the back
    lanes
}

/// The edge lap of `cell`: the region inset by [`EDGE_LAP_FRACTION`] of the lane spacing,
/// its part inside `cell` (all of it for a robot alone), from the end nearest the robot (a
/// closed loop from its vertex nearest the robot); reversed, to be popped from the back.
/// Empty for the cell model, or where the inset leaves nothing.
fn plan_edge_lap(robot: &Robot, cell: &ConvexPolygon) -> Vec<Point> {
    let Some(spacing) = joint_lane_spacing(robot) else {
        return Vec::new();
    };
    let Some(inner) = robot.region.inset(EDGE_LAP_FRACTION * spacing) else {
        return Vec::new();
    };
    let v = inner.vertices();
    let n = v.len();
    // From a vertex outside the cell, so that an arc of the loop does not wrap round.
    let outside = (0..n).find(|&k| !cell.contains(v[k]));
    let start = outside.unwrap_or(0);
    let mut path: Vec<Point> = Vec::new();
    for e in 0..n {
        let (a, b) = (v[(start + e) % n], v[(start + e + 1) % n]);
        if let Some((p, q)) = cell.clip_segment(a, b) {
            if path.last().is_none_or(|l| (*l - p).norm() > 1e-9) {
                path.push(p);
            }
            path.push(q);
        }
    }
    let p = robot.position;
    if outside.is_none() && path.len() > 1 {
        // The whole loop: from its vertex nearest the robot, and back to it.
        path.pop();
        let k = (0..path.len())
            .min_by(|&x, &y| (path[x] - p).norm().total_cmp(&(path[y] - p).norm()))
            .unwrap_or(0);
        path.rotate_left(k);
        path.push(path[0]);
    } else if let (Some(first), Some(last)) = (path.first(), path.last()) {
        if (*last - p).norm() < (*first - p).norm() {
            path.reverse();
        }
    }
    path.reverse();
    path
}

/// Drives the edge lap: the next waypoint while it is in (or on) the robot's Voronoi cell,
/// dropping those reached or another robot's.
fn follow_edge_lap(robot: &mut Robot, cell: Option<&ConvexPolygon>) -> Option<Vector> {
    while let Some(&w) = robot.ctl.edge_lap.last() {
        let mine = cell.is_none_or(|c| (c.project(w) - w).norm() <= EDGE_LAP_SLACK_M);
        if mine && (w - robot.position).norm() > ARRIVED_M {
            return Some(robot.towards(w));
        }
        robot.ctl.edge_lap.pop();
    }
    None
}

/// The velocity the strategy asks for (before saturation and region keeping).
pub(crate) fn velocity(robot: &mut Robot, cell: Option<&ConvexPolygon>) -> Vector {
    match robot.cfg.strategy {
        Strategy::Surf => {
            if !robot.ctl.edge_planned && robot.cfg.roster.roster.robots.len() == 1 {
                if let Some(c) = cell {
                    robot.ctl.edge_lap = plan_edge_lap(robot, c);
                    robot.ctl.edge_planned = true;
                }
            }
            if let Some(v) = follow_edge_lap(robot, cell) {
                return v;
            }
            if let Some(v) = follow_escape(robot, cell) {
                return v;
            }
            // Finish the step in progress before looking at the gradient again: the drive
            // turns in place, so re-aiming every second on a gradient that jitters from
            // cell to cell spends the time turning. But not its last second of travel: the
            // robot would slow to arrive exactly, and the next step starts from here as well.
            if let Some(target) = robot.ctl.step {
                if (target - robot.position).norm() > robot.cfg.max_speed
                    && cell.is_none_or(|c| c.contains(target))
                {
                    return robot.towards(target);
                }
                robot.ctl.step = None;
            }
            let (u, objective) = match cell {
                Some(c) => surf_gradient(robot, c),
                None => (Vector::zeros(), 0.0),
            };
            let n = u.norm();
            // No progress: the information within reach has not shrunk by a tenth over the
            // last window. Near a source the per-cell model makes the robot's own approach
            // raise its neighbours' entropies, so the gradient stays strong while nothing
            // gets finished; leave for the nearest unfinished cell beyond sensing range.
            let now = robot.now;
            let mut stuck = false;
            match robot.ctl.progress {
                None => robot.ctl.progress = Some((now, objective)),
                Some((t0, h0)) if now - t0 >= PROGRESS_WINDOW_S => {
                    stuck = objective > 0.9 * h0;
                    robot.ctl.progress = Some((now, objective));
                }
                Some(_) => {}
            }
            if stuck {
                robot.ctl.progress = None;
                escape(robot, cell, robot.cfg.range_m)
            } else if n < robot.cfg.stagnation_fraction * robot.cfg.max_speed {
                escape(robot, cell, 0.0)
            } else {
                // Saturated ascent: a step of a quarter of the sensing range at top speed
                // along the gradient. The exposure a robot gathers per second does not
                // depend on its speed, so creeping where the gradient is weak only spends
                // the time on fewer cells.
                let target = robot
                    .region
                    .project(robot.position + u * (robot.cfg.range_m * STEP_FRACTION / n));
                robot.ctl.step = Some(target);
                robot.towards(target)
            }
        }
        Strategy::Lawnmower => {
            if let Some(v) = follow_until_reached(robot) {
                return v;
            }
            if !robot.ctl.planned {
                if let Some(c) = cell {
                    robot.ctl.lanes = plan_lanes(robot, c);
                    robot.ctl.planned = true;
                }
            }
            if let Some(next) = robot.ctl.lanes.pop() {
                robot.ctl.waypoint = Some(next);
                return robot.towards(next);
            }
            // Lanes done: clean up what is left, nearest first.
            if robot.ctl.waypoint.is_none() {
                return escape(robot, cell, 0.0);
            }
            Vector::zeros()
        }
        Strategy::Lloyd => match cell {
            Some(c) => robot.towards(c.centroid()),
            None => Vector::zeros(),
        },
        Strategy::Random => {
            if let Some(v) = follow_until_reached(robot) {
                return v;
            }
            let (lo, hi) = robot.region.bounds();
            for _ in 0..1000 {
                let q = Point::new(
                    lo.x + (hi.x - lo.x) * robot.ctl.uniform(),
                    lo.y + (hi.y - lo.y) * robot.ctl.uniform(),
                );
                if robot.region.contains(q) {
                    robot.ctl.waypoint = Some(q);
                    return robot.towards(q);
                }
            }
            Vector::zeros()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{config, park, roster_of};
    use crate::Reading;

    /// A surfing robot on the test square (60 m), alone in its swarm or one of four; of the
    /// joint model (detection limit 40 cps) or the cell model.
    fn surfer(at: Point, lone: bool, joint: bool) -> Robot {
        let joint = joint.then(|| radsurf_map::TrackerConfig {
            joint: radsurf_map::JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap(),
            detection_limit: 40.0,
            position_sd_m: 0.5,
            activity_rel_sd: 0.1,
            work_per_step: 50_000,
            change: None,
            memory_s: None,
            visit_m: 10.0,
        });
        let base = config(Strategy::Surf);
        Robot::new(
            crate::RobotConfig {
                joint,
                roster: if lone {
                    roster_of(1)
                } else {
                    base.roster.clone()
                },
                ..base
            },
            at,
        )
        .unwrap()
    }

    /// The distance from `q` to the test square's nearest edge.
    fn to_edge(q: Point) -> f64 {
        q.x.min(q.y).min(60.0 - q.x).min(60.0 - q.y)
    }

    /// The edge lap's offset for `r`.
    fn lap_offset(r: &Robot) -> f64 {
        EDGE_LAP_FRACTION * joint_lane_spacing(r).expect("the joint model")
    }

    #[test]
    fn a_robot_alone_laps_the_region_inside_its_edge_before_it_surfs() {
        let mut r = surfer(Point::new(20.0, 3.0), true, true);
        let region = r.region.clone();
        let d = lap_offset(&r);
        assert!(d > 1.0 && d < r.cfg.range_m, "offset {d}");
        let v = velocity(&mut r, Some(&region));
        // The whole loop: the inset's four corners, from the one nearest the robot, and back.
        let lap: Vec<Point> = r.ctl.edge_lap.iter().rev().copied().collect();
        assert_eq!(lap.len(), 5, "{lap:?}");
        assert_eq!(lap.first(), lap.last());
        for q in &lap {
            assert!((to_edge(*q) - d).abs() < 1e-9, "{q:?} is not {d} m inside");
        }
        assert!((lap[0] - Point::new(d, d)).norm() < 1e-9, "{:?}", lap[0]);
        let want = (lap[0] - r.position) / (lap[0] - r.position).norm();
        assert!((v / v.norm() - want).norm() < 1e-9, "{v:?}");
        // A waypoint reached is dropped and the next one taken; the lap done, surfing.
        r.position = lap[0];
        velocity(&mut r, Some(&region));
        assert_eq!(r.ctl.edge_lap.len(), 4);
        r.ctl.edge_lap.clear();
        velocity(&mut r, Some(&region));
        assert!(r.ctl.edge_lap.is_empty() && r.ctl.edge_planned);
        // A new plan (a reset) plans it again.
        r.ctl.reset();
        assert!(r.ctl.edge_lap.is_empty() && !r.ctl.edge_planned);
    }

    #[test]
    fn an_edge_lap_keeps_to_the_cell_it_is_planned_for_and_drops_ground_outside_it() {
        let mut r = surfer(Point::new(10.0, 30.0), true, true);
        let west = ConvexPolygon::rectangle(Point::origin(), Point::new(30.0, 60.0)).unwrap();
        r.ctl.edge_lap = plan_edge_lap(&r, &west);
        let lap: Vec<Point> = r.ctl.edge_lap.iter().rev().copied().collect();
        // Its part of the loop: from the cell's border, round the west side, back to it.
        assert_eq!(lap.len(), 4, "{lap:?}");
        assert!(
            (lap[0].x - 30.0).abs() < 1e-9 && (lap[3].x - 30.0).abs() < 1e-9,
            "{lap:?}"
        );
        for q in &lap {
            assert!(q.x <= 30.0 + 1e-9, "{q:?} is outside the cell");
        }
        // In a narrower cell the waypoints outside it go as their turn comes.
        let narrower = ConvexPolygon::rectangle(Point::origin(), Point::new(20.0, 60.0)).unwrap();
        assert!(follow_edge_lap(&mut r, Some(&narrower)).is_some());
        let left: Vec<Point> = r.ctl.edge_lap.iter().rev().copied().collect();
        assert_eq!(left, lap[1..].to_vec(), "only the waypoint due was dropped");
        for q in &lap[1..3] {
            r.position = *q;
            follow_edge_lap(&mut r, Some(&narrower));
        }
        assert!(r.ctl.edge_lap.is_empty(), "{:?}", r.ctl.edge_lap);
    }

    #[test]
    fn a_swarm_and_the_cell_model_do_not_lap() {
        for (lone, joint) in [(false, true), (true, false)] {
            let mut r = surfer(Point::new(20.0, 3.0), lone, joint);
            let region = r.region.clone();
            velocity(&mut r, Some(&region));
            assert!(r.ctl.edge_lap.is_empty(), "alone {lone}, joint {joint}");
        }
    }

    #[test]
    fn the_nearest_cell_is_the_nearest_in_travel_time() {
        let mut r = Robot::new(config(Strategy::Surf), Point::new(30.5, 30.5)).unwrap();
        let region = r.region.clone();
        // Nothing measured: cells 5 m away lie all around; the one straight ahead wins.
        for (heading, east) in [(0.0, true), (std::f64::consts::PI, false)] {
            r.heading = Some(heading);
            let q = nearest_unfinished(&r, &region, 5.0, f64::INFINITY).expect("unfinished cells");
            assert!((q - r.position).norm() >= 5.0);
            assert!(
                (q - r.position).norm() < 5.8,
                "{q:?} is not among the nearest"
            );
            assert_eq!(q.x > r.position.x, east, "heading {heading}: {q:?}");
            assert!((q.y - r.position.y).abs() < 1.0, "{q:?} is not ahead");
        }
    }

    #[test]
    fn the_last_second_of_a_gradient_step_is_not_driven_at_reduced_speed() {
        // A step 0.6 m from its end: the robot does not slow to arrive exactly there (on a
        // 2.5 m step, a third of its time at 0.6 of the speed); the next move starts here.
        let p = Point::new(30.5, 30.5);
        let mut r = Robot::new(config(Strategy::Surf), p).unwrap();
        let cell = r.region.clone();
        let near = Point::new(31.1, 30.5);
        r.ctl.step = Some(near);
        let v = velocity(&mut r, Some(&cell));
        assert!((v.norm() - r.cfg.max_speed).abs() < 1e-9, "{v:?}");
        assert_ne!(r.ctl.step, Some(near));
        // Farther than a second of travel, the step in progress is followed, at top speed.
        let far = Point::new(33.0, 30.5);
        r.ctl.step = Some(far);
        r.ctl.waypoint = None;
        let v = velocity(&mut r, Some(&cell));
        let want = (far - p) * (r.cfg.max_speed / (far - p).norm());
        assert!((v - want).norm() < 1e-9, "{v:?}");
        assert_eq!(r.ctl.step, Some(far));
    }

    #[test]
    fn an_escape_ends_on_arrival_and_the_next_one_moves_on() {
        // Work is left only where the robot stands and around it (nothing measured). An
        // escape waypoint reached is dropped although its cell is unfinished, and a new
        // escape never picks the cell underfoot: a robot parked on an unlocalised source's
        // cell learned only the distance to it and stayed for good (a livelock seen in the
        // daemons' system test).
        let p = Point::new(30.5, 30.5);
        let mut r = Robot::new(config(Strategy::Surf), p).unwrap();
        r.ctl.waypoint = Some(p);
        let cell = r.region.clone();
        assert!(unfinished(&mut r, p));
        assert!(follow_escape(&mut r, Some(&cell)).is_none());
        assert_eq!(r.ctl.waypoint, None);
        let v = escape(&mut r, Some(&cell), 0.0);
        let w = r.ctl.waypoint.expect("a waypoint");
        assert!((w - p).norm() >= 1.0 - 1e-9, "{w:?} is underfoot");
        assert!(v.norm() > 0.5, "{v:?}");
    }

    #[test]
    fn escapes_go_to_the_least_measured_part_of_the_cell_first() {
        let mut r = Robot::new(config(Strategy::Surf), Point::new(30.5, 30.5)).unwrap();
        // Thirty seconds parked where the counts are high (as beside a source): the cells a
        // few metres away are well exposed yet unfinished, those beyond hardly measured.
        let readings: Vec<Reading> = park(Point::new(30.5, 30.5), 30, 0.0)
            .into_iter()
            .map(|rd| Reading { counts: 34, ..rd })
            .collect();
        r.on_tick(30.0, Point::new(30.5, 30.5), &readings);
        r.map.refresh();
        let near = r.map.grid().cell_of(Point::new(32.5, 30.5)).unwrap();
        let near = r.map.cell(near.0, near.1).unwrap();
        assert!(
            near.entropy_bits > 3.0 && near.exposure > 2.0 * LEAST_MEASURED_SLACK,
            "{near:?}"
        );
        let cell = r.region.clone();
        let before = r.ctl.escapes;
        escape(&mut r, Some(&cell), 0.0);
        let w = r.ctl.waypoint.expect("a waypoint");
        let (i, j) = r.map.grid().cell_of(w).unwrap();
        let at = r.map.cell(i, j).unwrap();
        assert!(at.entropy_bits > 3.0, "{at:?}");
        assert!(at.exposure <= LEAST_MEASURED_SLACK, "went to {w:?}: {at:?}");
        assert!((w - r.position).norm() > 2.0, "{w:?}");
        assert_eq!(r.ctl.escapes, before + 1);
    }
}
