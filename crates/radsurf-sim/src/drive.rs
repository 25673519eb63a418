//! A simulated drive base: turns in place, then drives, within speed and turn-rate limits,
//! with optional odometry noise, kept inside a convex region.

use crate::hardware::{DriveBase, DriveCommand, DriveLimits, Motion, Segment};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Point, Vector};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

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

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use rand::Rng;

    fn square() -> ConvexPolygon {
        ConvexPolygon::rectangle(Point::origin(), Point::new(100.0, 100.0)).unwrap()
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
}
