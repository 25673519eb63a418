//! The hardware a robot's shell talks to, behind two small traits that a real driver can
//! implement, and their simulated implementations.
//!
//! The brain (`radsurf-robot`) never calls hardware: the daemon or the lockstep simulator
//! steps a [`DriveBase`], hands each [`Segment`] it reports to a [`Detector`], and gives the
//! brain the resulting [`Reading`]. A real robot provides these two traits and nothing else.

use crate::world::World;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Point, Vector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal, Poisson};

/// A stretch of motion at constant velocity (zero for turning in place), as odometry reports
/// it: what the detector's counts are attributed to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start time, simulated seconds.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// Position at `t0`.
    pub p0: Point,
    /// Position at `t1`.
    pub p1: Point,
}

impl Segment {
    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.t1 - self.t0
    }
    /// Distance travelled.
    pub fn length(&self) -> f64 {
        (self.p1 - self.p0).norm()
    }
}

/// A detector's calibration, carried in every measurement record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Efficiency.
    pub chi: f64,
    /// Height over the ground.
    pub standoff_m: f64,
    /// Background count rate.
    pub background_cps: f64,
}

/// Counts over one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The segment as odometry reported it.
    pub segment: Segment,
    /// Counts registered during it.
    pub counts: u64,
}

/// A radiation counter.
pub trait Detector {
    /// Its calibration.
    fn calibration(&self) -> Calibration;
    /// Counts registered while the robot moved along `reported` (odometry) and, in truth,
    /// along `actual`. A real detector ignores both and returns what it counted.
    fn integrate(&mut self, reported: Segment, actual: Segment) -> Reading;
}

/// A drive command: the velocity the controller wants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// Desired velocity; its direction is the heading to take, its norm the speed (saturated
    /// by the drive).
    pub velocity: Vector,
}

impl DriveCommand {
    /// Stand still.
    pub const STOP: DriveCommand = DriveCommand {
        velocity: Vector::new(0.0, 0.0),
    };
}

/// What one drive step did: up to two segments (a turn in place, then a straight run), each
/// as odometry reports it and as it really was.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Motion {
    /// Segments as odometry reports them.
    pub reported: Vec<Segment>,
    /// The same segments as they really were (equal without odometry noise).
    pub actual: Vec<Segment>,
}

/// A non-holonomic drive base: turns in place, then drives.
pub trait DriveBase {
    /// Position as odometry believes it.
    fn position(&self) -> Point;
    /// Heading, radians.
    fn heading(&self) -> f64;
    /// Follows `command` from time `t` for `dt` seconds.
    fn step(&mut self, command: DriveCommand, t: f64, dt: f64) -> Motion;
}

/// A Poisson counter in a simulated [`World`], with its own seeded random stream.
#[derive(Debug, Clone)]
pub struct SimDetector {
    /// The ground truth it counts.
    world: World,
    /// Its calibration (the truth uses the same values).
    calibration: Calibration,
    /// Its random stream: seeded per robot so that runs repeat.
    rng: StdRng,
}

impl SimDetector {
    /// A detector for robot `robot` of a run seeded with `seed`.
    pub fn new(world: World, calibration: Calibration, seed: u64, robot: u32) -> Self {
        let rng = StdRng::seed_from_u64(
            seed ^ (u64::from(robot).wrapping_mul(0x9e37_79b9_7f4a_7c15)) ^ 0xd7,
        );
        Self {
            world,
            calibration,
            rng,
        }
    }
}

impl Detector for SimDetector {
    fn calibration(&self) -> Calibration {
        self.calibration
    }

    fn integrate(&mut self, reported: Segment, actual: Segment) -> Reading {
        let mean =
            self.world
                .expected_counts(actual.p0, actual.p1, actual.duration(), self.calibration);
        let counts = if mean > 0.0 {
            Poisson::new(mean)
                .map(|p| p.sample(&mut self.rng) as u64)
                .unwrap_or(0)
        } else {
            0
        };
        Reading {
            segment: reported,
            counts,
        }
    }
}

/// The drive's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLimits {
    /// Top speed, m/s.
    pub max_speed: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rate: f64,
    /// Odometry error standard deviation per metre driven.
    pub odometry_noise: f64,
}

/// A simulated differential drive inside a convex region.
#[derive(Debug, Clone)]
pub struct SimDrive {
    /// Where it really is.
    actual: Point,
    /// Where odometry believes it is.
    believed: Point,
    /// Heading, radians.
    heading: f64,
    /// Its limits.
    limits: DriveLimits,
    /// The region it must stay in.
    region: ConvexPolygon,
    /// Random stream of the odometry noise.
    rng: StdRng,
}

/// Headings closer than this to the commanded one count as aligned (no turn first).
const ALIGNED_RAD: f64 = 1e-9;

impl SimDrive {
    /// A drive at `start` facing +x.
    pub fn new(
        start: Point,
        limits: DriveLimits,
        region: ConvexPolygon,
        seed: u64,
        robot: u32,
    ) -> Self {
        let rng = StdRng::seed_from_u64(
            seed ^ (u64::from(robot).wrapping_mul(0xbf58_476d_1ce4_e5b9)) ^ 0x51,
        );
        Self {
            actual: start,
            believed: start,
            heading: 0.0,
            limits,
            region,
            rng,
        }
    }

    /// The true position (for ground-truth scoring and drawing).
    pub fn actual_position(&self) -> Point {
        self.actual
    }
}

impl DriveBase for SimDrive {
    fn position(&self) -> Point {
        self.believed
    }

    fn heading(&self) -> f64 {
        self.heading
    }

    fn step(&mut self, command: DriveCommand, t: f64, dt: f64) -> Motion {
        let mut motion = Motion::default();
        let speed = command.velocity.norm().min(self.limits.max_speed);
        if dt.is_nan() || dt <= 0.0 || !speed.is_finite() || speed <= 0.0 {
            let seg_r = Segment {
                t0: t,
                t1: t + dt.max(0.0),
                p0: self.believed,
                p1: self.believed,
            };
            let seg_a = Segment {
                t0: t,
                t1: t + dt.max(0.0),
                p0: self.actual,
                p1: self.actual,
            };
            motion.reported.push(seg_r);
            motion.actual.push(seg_a);
            return motion;
        }
        let want = command.velocity.y.atan2(command.velocity.x);
        let mut err = want - self.heading;
        err = (err + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let turn_time = (err.abs() / self.limits.max_turn_rate).min(dt);
        let mut now = t;
        if err.abs() > ALIGNED_RAD {
            self.heading += err.signum() * turn_time * self.limits.max_turn_rate;
            motion.reported.push(Segment {
                t0: now,
                t1: now + turn_time,
                p0: self.believed,
                p1: self.believed,
            });
            motion.actual.push(Segment {
                t0: now,
                t1: now + turn_time,
                p0: self.actual,
                p1: self.actual,
            });
            now += turn_time;
        }
        let drive_time = t + dt - now;
        if drive_time > 0.0 {
            self.heading = want;
            let dir = Vector::new(want.cos(), want.sin());
            // Stay inside the region: the region is convex and the robot inside, so the
            // segment to the projected end point is inside too.
            let target = self
                .region
                .project(self.actual + dir * (speed * drive_time));
            let a0 = self.actual;
            let b0 = self.believed;
            let moved = target - a0;
            let mut believed_end = b0 + moved;
            if self.limits.odometry_noise > 0.0 {
                let sd = self.limits.odometry_noise * moved.norm().sqrt();
                if let Ok(n) = Normal::new(0.0, sd) {
                    believed_end += Vector::new(n.sample(&mut self.rng), n.sample(&mut self.rng));
                }
            }
            self.actual = target;
            self.believed = believed_end;
            motion.reported.push(Segment {
                t0: now,
                t1: t + dt,
                p0: b0,
                p1: believed_end,
            });
            motion.actual.push(Segment {
                t0: now,
                t1: t + dt,
                p0: a0,
                p1: target,
            });
        }
        motion
    }
}

/// The radio between two robots: range, loss, latency. Pure: whether message `key` from `a`
/// to `b` arrives is a function of the run's seed, the key and the positions only, so the
/// lockstep simulator and simulated daemons decide alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Radio {
    /// Range within which two robots hear each other.
    pub range_m: f64,
    /// Loss probability within range.
    pub loss: f64,
    /// One-way latency, seconds.
    pub latency_s: f64,
    /// The run's seed.
    pub seed: u64,
}

impl Radio {
    /// Whether `a` and `b` are within range.
    pub fn in_range(&self, a: Point, b: Point) -> bool {
        (a - b).norm_squared() <= self.range_m * self.range_m
    }

    /// The delivery latency of message `key` from `a` to `b`, or `None` if it is not
    /// delivered (out of range or lost).
    pub fn deliver(&self, a: Point, b: Point, key: u64) -> Option<f64> {
        if !self.in_range(a, b) {
            return None;
        }
        if self.loss > 0.0 {
            let u = (splitmix(self.seed ^ splitmix(key)) >> 11) as f64 / (1u64 << 53) as f64;
            if u < self.loss {
                return None;
            }
        }
        Some(self.latency_s)
    }
}

/// SplitMix64: a fast, well-mixed hash of a 64-bit key.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A random number in [0, 1) from the radio hash, for callers that need one pure draw.
pub fn pure_uniform(seed: u64, key: u64) -> f64 {
    (splitmix(seed ^ splitmix(key)) >> 11) as f64 / (1u64 << 53) as f64
}

/// Draws from a seeded stream, for tests in other crates.
pub fn seeded(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// A uniform point in the region (rejection from the bounding box).
pub fn random_point(region: &ConvexPolygon, rng: &mut StdRng) -> Point {
    let (lo, hi) = region.bounds();
    loop {
        let p = Point::new(rng.random_range(lo.x..=hi.x), rng.random_range(lo.y..=hi.y));
        if region.contains(p) {
            return p;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;
    use approx::assert_relative_eq;

    fn square() -> ConvexPolygon {
        ConvexPolygon::rectangle(Point::origin(), Point::new(100.0, 100.0)).unwrap()
    }

    fn cal() -> Calibration {
        Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn counts_are_poisson_with_the_right_mean() {
        let world = World::new(
            vec![crate::scenario::Source {
                position: Point::new(50.0, 50.0),
                activity: 400.0,
            }],
            2.0,
        );
        let mut det = SimDetector::new(world.clone(), cal(), 7, 1);
        let seg = Segment {
            t0: 0.0,
            t1: 1.0,
            p0: Point::new(45.0, 48.0),
            p1: Point::new(46.0, 48.0),
        };
        let mean = world.expected_counts(seg.p0, seg.p1, 1.0, cal());
        let n = 20_000;
        let xs: Vec<f64> = (0..n)
            .map(|_| det.integrate(seg, seg).counts as f64)
            .collect();
        let m = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
        // Standard error of the mean is sqrt(mean/n); allow 5 of them. The dispersion index
        // of a Poisson sample has standard error about sqrt(2/n).
        assert!(
            (m - mean).abs() < 5.0 * (mean / n as f64).sqrt(),
            "mean {m} vs {mean}"
        );
        assert!(
            (var / m - 1.0).abs() < 5.0 * (2.0 / n as f64).sqrt(),
            "dispersion {}",
            var / m
        );
        // Same seed and robot: same counts; another robot: another stream.
        let mut a = SimDetector::new(world.clone(), cal(), 7, 1);
        let mut b = SimDetector::new(world.clone(), cal(), 7, 1);
        let mut c = SimDetector::new(world, cal(), 7, 2);
        let ra: Vec<u64> = (0..50).map(|_| a.integrate(seg, seg).counts).collect();
        let rb: Vec<u64> = (0..50).map(|_| b.integrate(seg, seg).counts).collect();
        let rc: Vec<u64> = (0..50).map(|_| c.integrate(seg, seg).counts).collect();
        assert_eq!(ra, rb);
        assert_ne!(ra, rc);
    }

    #[test]
    fn drive_turns_then_drives_within_limits() {
        let limits = DriveLimits {
            max_speed: 1.0,
            max_turn_rate: 1.5,
            odometry_noise: 0.0,
        };
        let mut d = SimDrive::new(Point::new(50.0, 50.0), limits, square(), 1, 1);
        // Facing +x, commanded +y at 5 m/s: turn π/2 at 1.5 rad/s, then drive at 1 m/s.
        let m = d.step(
            DriveCommand {
                velocity: Vector::new(0.0, 5.0),
            },
            0.0,
            2.0,
        );
        assert_eq!(m.reported.len(), 2);
        let turn = m.reported[0];
        assert_relative_eq!(
            turn.duration(),
            std::f64::consts::FRAC_PI_2 / 1.5,
            epsilon = 1e-12
        );
        assert_eq!(turn.length(), 0.0);
        let run = m.reported[1];
        assert_relative_eq!(run.length(), run.duration() * 1.0, epsilon = 1e-12);
        assert_relative_eq!(run.p1.x, 50.0, epsilon = 1e-12);
        assert_relative_eq!(d.heading(), std::f64::consts::FRAC_PI_2, epsilon = 1e-12);
        // Aligned: no turn segment.
        let m = d.step(
            DriveCommand {
                velocity: Vector::new(0.0, 0.5),
            },
            2.0,
            1.0,
        );
        assert_eq!(m.reported.len(), 1);
        assert_relative_eq!(m.reported[0].length(), 0.5, epsilon = 1e-12);
    }

    #[test]
    fn drive_stays_in_the_region() {
        let limits = DriveLimits {
            max_speed: 3.0,
            max_turn_rate: 10.0,
            odometry_noise: 0.0,
        };
        let region = square();
        let mut d = SimDrive::new(Point::new(1.0, 1.0), limits, region.clone(), 1, 1);
        let mut rng = StdRng::seed_from_u64(3);
        let mut t = 0.0;
        for _ in 0..2000 {
            let v = Vector::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
            let m = d.step(DriveCommand { velocity: v }, t, 1.0);
            t += 1.0;
            for s in &m.actual {
                assert!(region.contains(s.p0) && region.contains(s.p1));
                assert!(s.length() <= 3.0 * s.duration() + 1e-9);
            }
            let total: f64 = m.actual.iter().map(Segment::duration).sum();
            assert_relative_eq!(total, 1.0, epsilon = 1e-12);
        }
    }

    #[test]
    fn odometry_noise_separates_belief_from_truth() {
        let limits = DriveLimits {
            max_speed: 1.0,
            max_turn_rate: 1.5,
            odometry_noise: 0.05,
        };
        let mut d = SimDrive::new(Point::new(10.0, 10.0), limits, square(), 1, 1);
        for k in 0..100 {
            d.step(
                DriveCommand {
                    velocity: Vector::new(1.0, 0.0),
                },
                f64::from(k),
                1.0,
            );
        }
        let err = (d.position() - d.actual_position()).norm();
        assert!(err > 0.0 && err < 5.0, "odometry error {err}");
    }

    #[test]
    fn radio_is_pure_and_respects_range_and_loss() {
        let r = Radio {
            range_m: 30.0,
            loss: 0.25,
            latency_s: 0.02,
            seed: 9,
        };
        let (a, b, far) = (
            Point::new(0.0, 0.0),
            Point::new(20.0, 0.0),
            Point::new(31.0, 0.0),
        );
        assert_eq!(r.deliver(a, far, 1), None);
        let delivered = (0..10_000u64)
            .filter(|&k| r.deliver(a, b, k).is_some())
            .count();
        // Binomial(10000, 0.75): standard deviation about 43.
        assert!((delivered as f64 - 7500.0).abs() < 250.0, "{delivered}");
        for k in 0..100 {
            assert_eq!(r.deliver(a, b, k), r.deliver(a, b, k));
        }
        assert_eq!(Radio { loss: 0.0, ..r }.deliver(a, b, 5), Some(0.02));
    }
}
