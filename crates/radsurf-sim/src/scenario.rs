//! The scenario file (DESIGN.md "The scenario file"): TOML with fixed field names, parsed into
//! plain data ([`ScenarioFile`]) and validated into a [`Scenario`] whose every field is known
//! to be usable. Errors name the field and what is wrong.

use crate::world::{Area, Source, Timeline};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Point, Prior, Strategy};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The scenario compiled into every binary: a 100 m square with one source and one robot.
pub const DEFAULT_SCENARIO: &str = include_str!("../../../deploy/scenarios/default.toml");

/// Why a scenario file cannot be used.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ScenarioError {
    /// Not valid TOML, an unknown field, or a value of the wrong type.
    #[error("scenario file: {0}")]
    Parse(String),
    /// A field has a value the simulation cannot use.
    #[error("scenario field `{field}`: {reason}")]
    Invalid {
        /// The TOML path of the field, e.g. `sources[1].position`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// The strategy as its name in the file (`surf`, `lawnmower`, `lloyd`, `random`).
mod strategy_name {
    use radsurf_math::Strategy;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(k: &Strategy, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(k.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Strategy, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// `[region]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// Convex polygon, either orientation, metres.
    pub vertices: Vec<[f64; 2]>,
    /// Side of a map cell.
    #[serde(default = "one")]
    pub cell_size_m: f64,
}

/// `[prior]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorSpec {
    /// Lower bound of a cell's activity, counts/s at 1 m for `chi = 1`.
    pub alpha_min: f64,
    /// Upper bound.
    pub alpha_max: f64,
}

/// `[target]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// The mission is complete when every cell of the region is at or below this entropy
    /// (the cell model).
    pub entropy_bits: f64,
    /// The joint model: ground is cleared where P(activity > this) < 5%, cps at 1 m.
    #[serde(default = "detection_limit")]
    pub detection_limit_cps: f64,
    /// The joint model: each found source localised to this standard deviation, metres.
    #[serde(default = "half")]
    pub position_sd_m: f64,
    /// The joint model: and its activity to this fraction.
    #[serde(default = "activity_rel_sd")]
    pub activity_rel_sd: f64,
}

/// `[sensor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Detector efficiency.
    #[serde(default = "one")]
    pub chi: f64,
    /// Height of the detector over the ground.
    #[serde(default = "half")]
    pub standoff_m: f64,
    /// Sensing range `R` of the performance function.
    #[serde(default = "ten")]
    pub range_m: f64,
    /// Calibrated background count rate.
    #[serde(default)]
    pub background_cps: f64,
    /// One measurement record per interval of this length.
    #[serde(default = "one")]
    pub integration_s: f64,
}

/// `[drive]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSpec {
    /// Top speed.
    #[serde(default = "one")]
    pub max_speed_mps: f64,
    /// Top turn rate, radians per second.
    #[serde(default = "turn_rate")]
    pub max_turn_rate_rps: f64,
    /// Standard deviation of the odometry error added per metre driven.
    #[serde(default)]
    pub odometry_noise_m: f64,
}

/// `[radio]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioSpec {
    /// Range within which two robots hear each other.
    #[serde(default = "radio_range")]
    pub range_m: f64,
    /// Probability that a message in range is lost.
    #[serde(default)]
    pub loss: f64,
    /// One-way delivery latency.
    #[serde(default = "latency")]
    pub latency_ms: f64,
}

/// `[control]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSpec {
    /// Which controller the robots run.
    #[serde(default = "surf", with = "strategy_name")]
    pub strategy: Strategy,
    /// Gain of the gradient law.
    #[serde(default = "one")]
    pub gain: f64,
    /// Where robots go when the mission is complete or they are recalled.
    #[serde(default)]
    pub rally: [f64; 2],
    /// Below this fraction of the top speed the surfing gradient counts as stagnant.
    #[serde(default = "stagnation_fraction")]
    pub stagnation_fraction: f64,
    /// A robot announces its state this often, simulated seconds.
    #[serde(default = "one")]
    pub state_period_s: f64,
    /// A neighbour not heard for this long is dropped from the Voronoi partition.
    #[serde(default = "neighbour_timeout")]
    pub neighbour_timeout_s: f64,
    /// A robot asks one neighbour for missing records at most this often.
    #[serde(default = "request_period")]
    pub request_period_s: f64,
    /// Persistent monitoring from the start: once complete, keep patrolling (ground not
    /// visited for a while comes back into the density) and re-survey where a change is
    /// detected.
    #[serde(default)]
    pub persistent: bool,
}

/// `[[sources]]`: ground truth, used only by the simulator and for scoring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceSpec {
    /// Position on the ground (until the path's first waypoint, if it has a path).
    pub position: [f64; 2],
    /// Activity, counts/s at 1 m for `chi = 1`.
    pub activity: f64,
    /// Absent before this simulated time, s (default: there from the start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub appear_s: Option<f64>,
    /// Absent from this simulated time on, s (default: never removed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remove_s: Option<f64>,
    /// Timed waypoints `[t, x, y]`, times increasing, the first at `position`: the source
    /// moves linearly between them (default: it does not move).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub path: Vec<[f64; 3]>,
}

/// `[[areas]]`: ground truth of extended contamination.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaSpec {
    /// Convex polygon.
    pub vertices: Vec<[f64; 2]>,
    /// Surface activity, cps at 1 m per square metre.
    pub surface_activity: f64,
    /// Absent before this simulated time, s (default: there from the start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub appear_s: Option<f64>,
    /// Absent from this simulated time on, s (default: never removed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remove_s: Option<f64>,
}

/// Which map the robots build (`[map] model`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum MapModel {
    /// The seed's per-cell model, with its entropy target.
    Cell,
    /// The joint reconstruction of the activity field, cleared by the detection limit: the
    /// default, since it beat the cell model in `radsurf bench strategies` (docs/strategies.md).
    #[default]
    Joint,
}

impl MapModel {
    /// The name in scenario files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            MapModel::Cell => "cell",
            MapModel::Joint => "joint",
        }
    }
}

impl std::str::FromStr for MapModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cell" => Ok(MapModel::Cell),
            "joint" => Ok(MapModel::Joint),
            _ => Err(format!("unknown map model `{s}` (expected cell or joint)")),
        }
    }
}

/// `[map]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSpec {
    /// The map model.
    #[serde(default)]
    pub model: MapModel,
    /// Joint model: records that ended more than this long before the newest one count no
    /// more, seconds (default: evidence does not age).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_s: Option<f64>,
    /// Joint model: the change test (recent records against older ones, per neighbourhood;
    /// where they disagree the older ones lose their weight). Default on.
    #[serde(default = "yes")]
    pub change_test: bool,
}

fn yes() -> bool {
    true
}

impl Default for MapSpec {
    /// As a file without `[map]`: the default model, the change test on, no memory.
    fn default() -> Self {
        Self {
            model: MapModel::default(),
            memory_s: None,
            change_test: true,
        }
    }
}

/// `[geo]`: where the local frame lies on the Earth (optional). Positions stay local metres
/// inside the system; exports (GeoTIFF, GeoJSON, N42) and `retask --geo` use this.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeoSpec {
    /// WGS 84 latitude and longitude of the local point (0, 0), degrees.
    pub origin: Vec<f64>,
    /// Compass bearing (clockwise from true north) of the local +x axis, degrees; the +y axis
    /// points 90 degrees anticlockwise of it (90: x east, y north).
    #[serde(default = "east")]
    pub x_bearing_deg: f64,
    /// The UTC time of simulated time 0, RFC 3339 (`2026-12-14T09:00:00Z`), for formats that
    /// carry absolute times (N42). Default: 2000-01-01T00:00:00Z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_utc: Option<String>,
}

/// `[[robots]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Unique id, > 0.
    pub id: u32,
    /// Start position.
    pub start: [f64; 2],
}

/// A scenario file as written: every field of DESIGN.md, with its defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Name, shown in reports.
    pub name: String,
    /// Seed of every random draw in the simulation.
    #[serde(default)]
    pub seed: u64,
    /// Simulated seconds per wall second, for daemons.
    #[serde(default = "time_scale")]
    pub time_scale: f64,
    /// Give up after this much simulated time.
    #[serde(default = "duration")]
    pub duration_s: f64,
    /// The area to map.
    pub region: RegionSpec,
    /// The activity prior.
    pub prior: PriorSpec,
    /// The accuracy target.
    pub target: TargetSpec,
    /// The detector.
    pub sensor: SensorSpec,
    /// The drive base.
    pub drive: DriveSpec,
    /// The radio.
    pub radio: RadioSpec,
    /// The controller.
    pub control: ControlSpec,
    /// The map the robots build.
    #[serde(default)]
    pub map: MapSpec,
    /// Ground-truth sources.
    #[serde(default)]
    pub sources: Vec<SourceSpec>,
    /// Ground-truth areas of extended contamination.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub areas: Vec<AreaSpec>,
    /// The robots.
    #[serde(default)]
    pub robots: Vec<RobotSpec>,
    /// Where the local frame lies on the Earth, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geo: Option<GeoSpec>,
}

fn one() -> f64 {
    1.0
}
fn half() -> f64 {
    0.5
}
fn ten() -> f64 {
    10.0
}
fn turn_rate() -> f64 {
    1.5
}
fn radio_range() -> f64 {
    30.0
}
fn latency() -> f64 {
    20.0
}
fn detection_limit() -> f64 {
    40.0
}
fn activity_rel_sd() -> f64 {
    0.1
}
fn stagnation_fraction() -> f64 {
    0.3
}
fn neighbour_timeout() -> f64 {
    5.0
}
fn request_period() -> f64 {
    2.0
}
fn east() -> f64 {
    90.0
}
fn surf() -> Strategy {
    Strategy::Surf
}
fn time_scale() -> f64 {
    20.0
}
fn duration() -> f64 {
    3600.0
}

/// A robot of the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotStart {
    /// Unique id, > 0.
    pub id: u32,
    /// Start position, inside the region.
    pub start: Point,
}

/// A validated scenario: every field usable as it is.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file it came from (after defaults), for `scenario show` and reports.
    pub file: ScenarioFile,
    /// The region.
    pub region: ConvexPolygon,
    /// The prior.
    pub prior: Prior,
    /// Ground-truth sources.
    pub sources: Vec<Source>,
    /// Ground-truth areas.
    pub areas: Vec<Area>,
    /// When each of `sources` is there and where (static ones: the default timeline).
    pub source_timelines: Vec<Timeline>,
    /// When each of `areas` is there.
    pub area_timelines: Vec<Timeline>,
    /// The robots, in file order.
    pub robots: Vec<RobotStart>,
    /// The rally point, inside the region.
    pub rally: Point,
    /// Where the local frame lies on the Earth, validated.
    pub geo: Option<Geo>,
}

/// A validated `[geo]`: numbers in range, the start time parsed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geo {
    /// WGS 84 latitude of local (0, 0), degrees in (-90, 90).
    pub lat_deg: f64,
    /// WGS 84 longitude of local (0, 0), degrees in [-180, 180].
    pub lon_deg: f64,
    /// Compass bearing of local +x, degrees in [0, 360).
    pub x_bearing_deg: f64,
    /// Simulated time 0 as seconds since 1970-01-01T00:00:00Z (UTC, no leap seconds).
    pub start_unix_s: i64,
}

/// 2000-01-01T00:00:00Z, the start time when `[geo] start_utc` is not given.
pub const DEFAULT_START_UNIX_S: i64 = 946_684_800;

/// Parses a UTC time `YYYY-MM-DDTHH:MM:SSZ` (whole seconds; an offset is applied) into seconds
/// since 1970-01-01T00:00:00Z.
pub fn parse_utc(text: &str) -> Result<i64, String> {
    match radsurf_math::civil::parse_datetime(text)? {
        (s, 0.0) => Ok(s),
        _ => Err(format!(
            "`{text}` has a fraction of a second; give whole seconds"
        )),
    }
}

/// The presence of `what` (`sources[i]` or `areas[i]`): `appear_s` and `remove_s` finite,
/// at least 0, removal after appearance.
fn timing(
    what: &str,
    appear_s: Option<f64>,
    remove_s: Option<f64>,
) -> Result<Timeline, ScenarioError> {
    for (name, v) in [("appear_s", appear_s), ("remove_s", remove_s)] {
        if let Some(v) = v {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    format!("{what}.{name}"),
                    format!("must be a finite number of seconds >= 0, got {v}"),
                ));
            }
        }
    }
    if let (Some(a), Some(r)) = (appear_s, remove_s) {
        if r <= a {
            return Err(invalid(
                format!("{what}.remove_s"),
                format!("{r} s is not after appear_s ({a} s)"),
            ));
        }
    }
    Ok(Timeline {
        appear_s,
        remove_s,
        path: Vec::new(),
    })
}

fn validate_geo(g: &GeoSpec) -> Result<Geo, ScenarioError> {
    let [lat, lon] = g.origin[..] else {
        return Err(invalid(
            "geo.origin",
            format!(
                "must be a pair [latitude, longitude] in degrees, got {} number(s)",
                g.origin.len()
            ),
        ));
    };
    if !(lat.is_finite() && (-90.0..=90.0).contains(&lat)) {
        return Err(invalid(
            "geo.origin",
            format!("latitude {lat} is outside [-90, 90] degrees"),
        ));
    }
    if lat.abs() == 90.0 {
        return Err(invalid(
            "geo.origin",
            "latitude ±90 is a pole, where no compass bearing is defined",
        ));
    }
    if !(lon.is_finite() && (-180.0..=180.0).contains(&lon)) {
        return Err(invalid(
            "geo.origin",
            format!("longitude {lon} is outside [-180, 180] degrees"),
        ));
    }
    if !g.x_bearing_deg.is_finite() {
        return Err(invalid(
            "geo.x_bearing_deg",
            "must be a finite number of degrees",
        ));
    }
    let start_unix_s = match &g.start_utc {
        None => DEFAULT_START_UNIX_S,
        Some(t) => parse_utc(t).map_err(|e| invalid("geo.start_utc", e))?,
    };
    Ok(Geo {
        lat_deg: lat,
        lon_deg: lon,
        x_bearing_deg: g.x_bearing_deg.rem_euclid(360.0),
        start_unix_s,
    })
}

fn finite_positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a finite number > 0, got {v}"),
        ))
    }
}

fn finite_non_negative(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

fn point_in(region: &ConvexPolygon, field: &str, p: [f64; 2]) -> Result<Point, ScenarioError> {
    if !(p[0].is_finite() && p[1].is_finite()) {
        return Err(invalid(field, "coordinates must be finite"));
    }
    let q = Point::new(p[0], p[1]);
    if region.contains(q) {
        Ok(q)
    } else {
        Err(invalid(
            field,
            format!("({}, {}) is outside the region", p[0], p[1]),
        ))
    }
}

/// Most cells a map may have; a region beyond this is almost certainly a unit mistake.
pub const MAX_CELLS: f64 = 4e8;

impl Scenario {
    /// Parses and validates a scenario from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| ScenarioError::Parse(e.to_string()))?;
        Self::validate(file)
    }

    /// The embedded default scenario.
    pub fn default_scenario() -> Self {
        Self::from_toml(DEFAULT_SCENARIO).expect("the embedded default scenario is valid")
    }

    /// Validates parsed data.
    pub fn validate(file: ScenarioFile) -> Result<Self, ScenarioError> {
        if file.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty"));
        }
        finite_positive("time_scale", file.time_scale)?;
        finite_positive("duration_s", file.duration_s)?;
        let region = ConvexPolygon::from_xy(&file.region.vertices)
            .map_err(|e| invalid("region.vertices", e.to_string()))?;
        finite_positive("region.cell_size_m", file.region.cell_size_m)?;
        let (lo, hi) = region.bounds();
        let cells = ((hi.x - lo.x) / file.region.cell_size_m).ceil()
            * ((hi.y - lo.y) / file.region.cell_size_m).ceil();
        if cells > MAX_CELLS {
            return Err(invalid("region.cell_size_m", format!("the region's bounding box would hold {cells:.3e} cells, more than {MAX_CELLS:.0e}")));
        }
        let prior = Prior::new(file.prior.alpha_min, file.prior.alpha_max)
            .map_err(|e| invalid("prior", e.to_string()))?;
        if !file.target.entropy_bits.is_finite() {
            return Err(invalid("target.entropy_bits", "must be finite"));
        }
        if file.target.entropy_bits >= prior.max_entropy_bits() {
            return Err(invalid(
                "target.entropy_bits",
                format!(
                    "{} bits is not below the prior's {:.3} bits: nothing would need measuring",
                    file.target.entropy_bits,
                    prior.max_entropy_bits()
                ),
            ));
        }
        let t = &file.target;
        finite_positive("target.detection_limit_cps", t.detection_limit_cps)?;
        finite_positive("target.position_sd_m", t.position_sd_m)?;
        finite_positive("target.activity_rel_sd", t.activity_rel_sd)?;
        let s = &file.sensor;
        finite_positive("sensor.chi", s.chi)?;
        finite_positive("sensor.standoff_m", s.standoff_m)?;
        finite_positive("sensor.range_m", s.range_m)?;
        finite_non_negative("sensor.background_cps", s.background_cps)?;
        finite_positive("sensor.integration_s", s.integration_s)?;
        let d = &file.drive;
        finite_positive("drive.max_speed_mps", d.max_speed_mps)?;
        finite_positive("drive.max_turn_rate_rps", d.max_turn_rate_rps)?;
        finite_non_negative("drive.odometry_noise_m", d.odometry_noise_m)?;
        let r = &file.radio;
        finite_positive("radio.range_m", r.range_m)?;
        if !(r.loss.is_finite() && (0.0..1.0).contains(&r.loss)) {
            return Err(invalid(
                "radio.loss",
                format!("must be a probability in [0, 1), got {}", r.loss),
            ));
        }
        finite_non_negative("radio.latency_ms", r.latency_ms)?;
        let c = &file.control;
        finite_positive("control.gain", c.gain)?;
        finite_non_negative("control.stagnation_fraction", c.stagnation_fraction)?;
        finite_positive("control.state_period_s", c.state_period_s)?;
        finite_positive("control.neighbour_timeout_s", c.neighbour_timeout_s)?;
        finite_positive("control.request_period_s", c.request_period_s)?;
        if let Some(m) = file.map.memory_s {
            finite_positive("map.memory_s", m)?;
        }
        let rally = point_in(&region, "control.rally", file.control.rally)?;
        let mut sources = Vec::with_capacity(file.sources.len());
        let mut source_timelines = Vec::with_capacity(file.sources.len());
        for (i, src) in file.sources.iter().enumerate() {
            let position = point_in(&region, &format!("sources[{i}].position"), src.position)?;
            finite_positive(&format!("sources[{i}].activity"), src.activity)?;
            let mut tl = timing(&format!("sources[{i}]"), src.appear_s, src.remove_s)?;
            let field = format!("sources[{i}].path");
            for (k, w) in src.path.iter().enumerate() {
                let [t, x, y] = *w;
                if !(t.is_finite() && t >= 0.0) {
                    return Err(invalid(
                        &field,
                        format!("waypoint {k}: time {t} must be a finite number of seconds >= 0"),
                    ));
                }
                if let Some(&(prev, _)) = tl.path.last() {
                    if t <= prev {
                        return Err(invalid(&field, format!("waypoint {k}: time {t} s is not after the previous waypoint's {prev} s")));
                    }
                }
                let p = point_in(&region, &format!("{field}[{k}]"), [x, y])?;
                if k == 0 && (p - position).norm() > 1e-9 {
                    return Err(invalid(&field, format!("the first waypoint ({x}, {y}) must be the source's position ({}, {}): a source does not jump", position.x, position.y)));
                }
                tl.path.push((t, p));
            }
            sources.push(Source {
                position,
                activity: src.activity,
            });
            source_timelines.push(tl);
        }
        let mut areas = Vec::with_capacity(file.areas.len());
        let mut area_timelines = Vec::with_capacity(file.areas.len());
        for (i, a) in file.areas.iter().enumerate() {
            let polygon = ConvexPolygon::from_xy(&a.vertices)
                .map_err(|e| invalid(format!("areas[{i}].vertices"), e.to_string()))?;
            finite_positive(&format!("areas[{i}].surface_activity"), a.surface_activity)?;
            area_timelines.push(timing(&format!("areas[{i}]"), a.appear_s, a.remove_s)?);
            areas.push(Area {
                polygon,
                surface_activity: a.surface_activity,
            });
        }
        if file.robots.is_empty() {
            return Err(invalid("robots", "at least one robot is needed"));
        }
        let mut robots = Vec::with_capacity(file.robots.len());
        for (i, rb) in file.robots.iter().enumerate() {
            if rb.id == 0 {
                return Err(invalid(format!("robots[{i}].id"), "must be > 0"));
            }
            if let Some(j) = file.robots[..i].iter().position(|o| o.id == rb.id) {
                return Err(invalid(
                    format!("robots[{i}].id"),
                    format!("id {} is already used by robots[{j}]", rb.id),
                ));
            }
            let start = point_in(&region, &format!("robots[{i}].start"), rb.start)?;
            robots.push(RobotStart { id: rb.id, start });
        }
        let geo = file.geo.as_ref().map(validate_geo).transpose()?;
        Ok(Self {
            file,
            region,
            prior,
            sources,
            areas,
            source_timelines,
            area_timelines,
            robots,
            rally,
            geo,
        })
    }

    /// The scenario with `n` robots: the file's robots first, then more with fresh ids,
    /// spread evenly along the region's boundary just inside it (deterministically).
    pub fn with_robot_count(mut self, n: usize) -> Result<Self, ScenarioError> {
        if n == 0 {
            return Err(invalid("robots", "at least one robot is needed"));
        }
        self.robots.truncate(n);
        let c = self.region.centroid();
        let v = self.region.vertices().to_vec();
        let perimeter: f64 = (0..v.len())
            .map(|i| (v[(i + 1) % v.len()] - v[i]).norm())
            .sum();
        let first_id = self.robots.iter().map(|r| r.id).max().unwrap_or(0) + 1;
        let extra = n - self.robots.len();
        for (k, next_id) in (0..extra).zip(first_id..) {
            // Walk the perimeter to the k-th of `extra` evenly spaced points, then pull it 5%
            // of the way toward the centroid so that it is strictly inside.
            let mut t = perimeter * (k as f64 + 0.5) / extra as f64;
            let mut p = v[0];
            for i in 0..v.len() {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                let len = (b - a).norm();
                if t <= len {
                    p = a + (b - a) * (t / len);
                    break;
                }
                t -= len;
            }
            let start = p + (c - p) * 0.05;
            self.robots.push(RobotStart { id: next_id, start });
            self.file.robots.push(RobotSpec {
                id: next_id,
                start: [start.x, start.y],
            });
        }
        self.file.robots.truncate(n);
        Ok(self)
    }

    /// The strategy of the file, replaced.
    pub fn with_strategy(mut self, strategy: Strategy) -> Self {
        self.file.control.strategy = strategy;
        self
    }

    /// The detectors' calibration.
    pub fn calibration(&self) -> crate::Calibration {
        let s = &self.file.sensor;
        crate::Calibration {
            chi: s.chi,
            standoff_m: s.standoff_m,
            background_cps: s.background_cps,
        }
    }

    /// The drive bases' limits.
    pub fn drive_limits(&self) -> crate::DriveLimits {
        let d = &self.file.drive;
        crate::DriveLimits {
            max_speed: d.max_speed_mps,
            max_turn_rate: d.max_turn_rate_rps,
            odometry_noise: d.odometry_noise_m,
        }
    }

    /// The ground truth.
    pub fn world(&self) -> crate::World {
        crate::World::with_areas(
            self.sources.clone(),
            self.areas.clone(),
            self.file.sensor.background_cps,
        )
        .with_timelines(&self.source_timelines, &self.area_timelines)
    }

    /// The scenario written back as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.file).expect("scenario data serialises")
    }

    /// A short summary: region area, cells, robots, sources.
    pub fn summary(&self) -> String {
        let h = self.file.region.cell_size_m;
        let cells = (self.region.area() / (h * h)).round();
        format!(
            "scenario `{}`: region {:.1} m² ({} vertices), {} cells of {} m, {} robot(s), {} source(s), strategy {}, target {} bits (prior {:.3} bits)",
            self.file.name,
            self.region.area(),
            self.region.vertices().len(),
            cells,
            h,
            self.robots.len(),
            self.sources.len(),
            self.file.control.strategy.name(),
            self.file.target.entropy_bits,
            self.prior.max_entropy_bits()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(edit: impl FnOnce(&mut String)) -> Result<Scenario, ScenarioError> {
        let mut text = DEFAULT_SCENARIO.to_string();
        edit(&mut text);
        Scenario::from_toml(&text)
    }

    fn field_of(r: Result<Scenario, ScenarioError>) -> String {
        match r {
            Err(ScenarioError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        }
    }

    #[test]
    fn timed_sources_and_areas_are_validated_by_name() {
        let timed = |extra: &'static str| {
            with(move |t: &mut String| {
                *t = t.replacen(
                    "activity = 400.0\n",
                    &format!("activity = 400.0\n{extra}\n"),
                    1,
                );
            })
        };
        let ok = timed("appear_s = 1200.0\nremove_s = 3000.0\npath = [[1200.0, 30.0, 70.0], [2400.0, 80.0, 70.0]]").unwrap();
        let tl = &ok.source_timelines[0];
        assert_eq!((tl.appear_s, tl.remove_s), (Some(1200.0), Some(3000.0)));
        assert_eq!(
            tl.path,
            [
                (1200.0, Point::new(30.0, 70.0)),
                (2400.0, Point::new(80.0, 70.0))
            ]
        );
        assert!(ok.world().changes());
        assert!(!Scenario::default_scenario().world().changes());
        for (extra, field) in [
            ("appear_s = -1.0", "sources[0].appear_s"),
            ("remove_s = nan", "sources[0].remove_s"),
            ("appear_s = 100.0\nremove_s = 100.0", "sources[0].remove_s"),
            (
                "path = [[10.0, 30.0, 70.0], [5.0, 40.0, 70.0]]",
                "sources[0].path",
            ),
            (
                "path = [[10.0, 31.0, 70.0], [20.0, 40.0, 70.0]]",
                "sources[0].path",
            ),
            (
                "path = [[10.0, 30.0, 70.0], [20.0, 140.0, 70.0]]",
                "sources[0].path[1]",
            ),
            ("path = [[-3.0, 30.0, 70.0]]", "sources[0].path"),
        ] {
            assert_eq!(field_of(timed(extra)), field, "{extra}");
        }
        let area = |extra: &'static str| {
            with(move |t: &mut String| {
                t.push_str(&format!("\n[[areas]]\nvertices = [[10.0, 10.0], [20.0, 10.0], [20.0, 14.0], [10.0, 14.0]]\nsurface_activity = 2.0\n{extra}\n"));
            })
        };
        assert_eq!(
            area("remove_s = 600.0").unwrap().area_timelines[0].remove_s,
            Some(600.0)
        );
        assert_eq!(
            field_of(area("appear_s = 50.0\nremove_s = 10.0")),
            "areas[0].remove_s"
        );
        // An area has no path.
        assert!(area("path = [[1.0, 10.0, 10.0]]").is_err());
    }

    #[test]
    fn the_geo_section_is_validated_by_name() {
        let geo = |body: &str| {
            let body = body.to_string();
            with(move |t: &mut String| {
                let at = t.find("[geo]").expect("the default scenario has [geo]");
                t.truncate(at);
                t.push_str(&body);
            })
        };
        let ok = geo("[geo]\norigin = [35.0, -106.5]\n").unwrap();
        let g = ok.geo.unwrap();
        assert_eq!(
            (g.lat_deg, g.lon_deg, g.x_bearing_deg),
            (35.0, -106.5, 90.0)
        );
        assert_eq!(g.start_unix_s, DEFAULT_START_UNIX_S);
        let d = Scenario::default_scenario().geo.unwrap();
        // 2026-12-14T09:00:00Z: 20 801 days after 1970-01-01 (Python's datetime).
        assert_eq!(d.start_unix_s, 20_801 * 86_400 + 9 * 3600);
        for (body, field) in [
            ("[geo]\norigin = [91.0, 0.0]\n", "geo.origin"),
            ("[geo]\norigin = [-90.5, 0.0]\n", "geo.origin"),
            ("[geo]\norigin = [90.0, 0.0]\n", "geo.origin"),
            ("[geo]\norigin = [35.0]\n", "geo.origin"),
            ("[geo]\norigin = [35.0, 181.0]\n", "geo.origin"),
            ("[geo]\norigin = [35.0, nan]\n", "geo.origin"),
            (
                "[geo]\norigin = [35.0, 1.0]\nx_bearing_deg = inf\n",
                "geo.x_bearing_deg",
            ),
            (
                "[geo]\norigin = [35.0, 1.0]\nstart_utc = \"yesterday\"\n",
                "geo.start_utc",
            ),
            (
                "[geo]\norigin = [35.0, 1.0]\nstart_utc = \"2026-02-30T00:00:00Z\"\n",
                "geo.start_utc",
            ),
        ] {
            assert_eq!(field_of(geo(body)), field, "{body}");
        }
        let missing = geo("[geo]\nx_bearing_deg = 0.0\n").unwrap_err().to_string();
        assert!(missing.contains("origin"), "{missing}");
        assert_eq!(
            geo("[geo]\norigin = [0.0, 0.0]\nx_bearing_deg = -90.0\n")
                .unwrap()
                .geo
                .unwrap()
                .x_bearing_deg,
            270.0
        );
        assert!(geo("").unwrap().geo.is_none());
    }

    #[test]
    fn the_joint_models_fields_are_validated_by_name() {
        let edit = |from: &'static str, to: &'static str| {
            move |t: &mut String| *t = t.replacen(from, to, 1)
        };
        let r = with(edit(
            "detection_limit_cps = 40.0",
            "detection_limit_cps = 0.0",
        ));
        assert_eq!(field_of(r), "target.detection_limit_cps");
        let r = with(edit(
            "entropy_bits = 3.0",
            "entropy_bits = 3.0\nposition_sd_m = -1.0",
        ));
        assert_eq!(field_of(r), "target.position_sd_m");
        let r = with(edit(
            "entropy_bits = 3.0",
            "entropy_bits = 3.0\nactivity_rel_sd = nan",
        ));
        assert_eq!(field_of(r), "target.activity_rel_sd");
        let bowtie = "\n[[areas]]\nvertices = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]]\nsurface_activity = 2.0\n";
        let r = with(|t| t.push_str(bowtie));
        assert_eq!(field_of(r), "areas[0].vertices");
        let neg = "\n[[areas]]\nvertices = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]\nsurface_activity = -2.0\n";
        let r = with(|t| t.push_str(neg));
        assert_eq!(field_of(r), "areas[0].surface_activity");
        let ok = "\n[map]\nmodel = \"joint\"\n[[areas]]\nvertices = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]\nsurface_activity = 2.0\n";
        let s = with(|t| t.push_str(ok)).unwrap();
        assert_eq!(s.file.map.model, MapModel::Joint);
        assert_eq!(s.areas.len(), 1);
        assert_eq!(s.file.target.detection_limit_cps, 40.0);
        // And back through TOML.
        let again = Scenario::from_toml(&s.to_toml()).unwrap();
        assert_eq!(again.file, s.file);
        let r = with(|t| t.push_str("\n[map]\nmodel = \"voxel\"\n"));
        assert!(
            matches!(&r, Err(ScenarioError::Parse(m)) if m.contains("voxel")),
            "{r:?}"
        );
    }

    #[test]
    fn the_brains_clocks_are_validated_by_name() {
        for (field, value) in [
            ("state_period_s", "0.0"),
            ("neighbour_timeout_s", "-1.0"),
            ("request_period_s", "inf"),
            ("stagnation_fraction", "nan"),
        ] {
            let r = with(|t| {
                *t = t.replacen(
                    "rally = [0.0, 0.0]",
                    &format!("rally = [0.0, 0.0]\n{field} = {value}"),
                    1,
                )
            });
            assert_eq!(field_of(r), format!("control.{field}"));
        }
        let s = with(|t| {
            *t = t.replacen(
                "rally = [0.0, 0.0]",
                "rally = [0.0, 0.0]\nrequest_period_s = 4.0",
                1,
            )
        })
        .unwrap();
        assert_eq!(s.file.control.request_period_s, 4.0);
        assert_eq!(s.file.control.state_period_s, 1.0);
        // A strategy that does not exist is refused by name.
        let r = with(|t| *t = t.replacen("strategy = \"surf\"", "strategy = \"sweep\"", 1));
        assert!(
            matches!(&r, Err(ScenarioError::Parse(m)) if m.contains("sweep")),
            "{r:?}"
        );
    }

    #[test]
    fn default_scenario_is_valid_and_round_trips() {
        let s = Scenario::default_scenario();
        assert_eq!(s.file.name, "default");
        assert_eq!(s.robots.len(), 1);
        assert_eq!(s.sources.len(), 1);
        assert_eq!(s.file.control.strategy, Strategy::Surf);
        let again = Scenario::from_toml(&s.to_toml()).unwrap();
        assert_eq!(again.file, s.file);
        assert!(s.summary().contains("10000.0 m²"));
    }

    #[test]
    fn bad_fields_are_named() {
        let r = with(|t| {
            *t = t.replace(
                "[[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]",
                "[[0.0, 0.0], [100.0, 0.0], [50.0, 10.0], [100.0, 100.0], [0.0, 100.0]]",
            )
        });
        assert_eq!(field_of(r), "region.vertices");
        let r = with(|t| {
            *t = t.replace(
                "[[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]",
                "[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]",
            )
        });
        assert_eq!(field_of(r), "region.vertices");
        let r = with(|t| *t = t.replace("position = [30.0, 70.0]", "position = [130.0, 70.0]"));
        assert_eq!(field_of(r), "sources[0].position");
        let r = with(|t| *t = t.replace("activity = 400.0", "activity = -4.0"));
        assert_eq!(field_of(r), "sources[0].activity");
        let r = with(|t| *t = t.replace("start = [5.0, 5.0]", "start = [-5.0, 5.0]"));
        assert_eq!(field_of(r), "robots[0].start");
        let r = with(|t| t.push_str("\n[[robots]]\nid = 1\nstart = [6.0, 6.0]\n"));
        assert_eq!(field_of(r), "robots[1].id");
        let r = with(|t| *t = t.replace("alpha_max = 1000.0", "alpha_max = 0.5"));
        assert_eq!(field_of(r), "prior");
        let r = with(|t| *t = t.replace("background_cps = 2.0", "background_cps = -2.0"));
        assert_eq!(field_of(r), "sensor.background_cps");
        let r = with(|t| *t = t.replace("loss = 0.0", "loss = 1.5"));
        assert_eq!(field_of(r), "radio.loss");
        let r = with(|t| *t = t.replace("entropy_bits = 3.0", "entropy_bits = 30.0"));
        assert_eq!(field_of(r), "target.entropy_bits");
    }

    #[test]
    fn parse_errors_name_the_problem() {
        let e =
            with(|t| *t = t.replace("strategy = \"surf\"", "strategy = \"teleport\"")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("teleport") && msg.contains("strategy"),
            "{msg}"
        );
        let e = with(|t| *t = t.replace("seed = 7", "seed = 7\nsede = 8")).unwrap_err();
        assert!(e.to_string().contains("sede"), "{e}");
        let e = Scenario::from_toml("name = [").unwrap_err();
        assert!(matches!(e, ScenarioError::Parse(_)));
        let e = with(|t| *t = t.replace("range_m = 10.0", "range_m = \"far\"")).unwrap_err();
        assert!(e.to_string().contains("range_m"), "{e}");
    }

    #[test]
    fn robot_count_adds_robots_inside() {
        let s = Scenario::default_scenario().with_robot_count(6).unwrap();
        assert_eq!(s.robots.len(), 6);
        let mut ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
        ids.dedup();
        assert_eq!(ids.len(), 6);
        assert!(s.robots.iter().all(|r| s.region.contains(r.start)));
        assert_eq!(s.with_robot_count(1).unwrap().robots.len(), 1);
    }
}

#[cfg(test)]
mod shipped {
    use super::*;

    #[test]
    fn every_shipped_scenario_is_valid() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).expect("deploy/scenarios") {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let s = Scenario::from_toml(&text)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                // Something to find: a point source or an area of contamination.
                assert!(
                    !s.sources.is_empty() || !s.areas.is_empty(),
                    "{}",
                    path.display()
                );
                n += 1;
            }
        }
        assert!(
            n >= 5,
            "expected the default and at least four more scenarios, found {n}"
        );
    }
}
