//! One sensing step, the same in every shell: the drive follows the command, and the
//! detector counts over each segment the drive reports.

use radsurf_math::{Reading, Segment};
use radsurf_sim::{Detector, DriveBase, DriveCommand};

/// What one sensing step produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sensed {
    /// One reading per segment of positive duration, as odometry reported it.
    pub readings: Vec<Reading>,
    /// The same segments as they really were (for scoring the distance driven).
    pub actual: Vec<Segment>,
}

/// Steps `drive` by `command` from `t` for `dt` seconds and has `detector` count over every
/// segment of positive duration.
pub fn sense<D: DriveBase + ?Sized, X: Detector + ?Sized>(
    drive: &mut D,
    detector: &mut X,
    command: DriveCommand,
    t: f64,
    dt: f64,
) -> Sensed {
    let motion = drive.step(command, t, dt);
    let mut out = Sensed::default();
    for (rep, act) in motion.reported.iter().zip(&motion.actual) {
        if rep.duration() <= 0.0 {
            continue;
        }
        out.readings.push(detector.integrate(*rep, *act));
        out.actual.push(*act);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use radsurf_math::polygon::ConvexPolygon;
    use radsurf_math::{Calibration, Point, Vector};
    use radsurf_sim::{DriveLimits, SimDetector, SimDrive, Source, World};

    #[test]
    fn a_turn_then_a_run_gives_two_readings_attributed_to_the_reported_segments() {
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(50.0, 50.0)).unwrap();
        let limits = DriveLimits {
            max_speed: 1.0,
            max_turn_rate: 1.5,
            odometry_noise: 0.0,
        };
        let mut drive = SimDrive::new(Point::new(10.0, 10.0), limits, region, 1, 1);
        let cal = Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        let world = World::new(
            vec![Source {
                position: Point::new(12.0, 12.0),
                activity: 400.0,
            }],
            2.0,
        );
        let mut det = SimDetector::new(world, cal, 1, 1);
        // Facing +x, commanded +y: a quarter turn in place, then a straight run.
        let up = DriveCommand {
            velocity: Vector::new(0.0, 1.0),
        };
        let s = sense(&mut drive, &mut det, up, 0.0, 2.0);
        assert_eq!(s.readings.len(), 2);
        assert_eq!(s.actual.len(), 2);
        let turn = s.readings[0].segment;
        assert_eq!(turn.length(), 0.0);
        assert!((turn.duration() - std::f64::consts::FRAC_PI_2 / 1.5).abs() < 1e-12);
        let run = s.readings[1].segment;
        assert!((run.t1 - 2.0).abs() < 1e-12 && (run.t0 - turn.t1).abs() < 1e-12);
        // Standing still for no time reports nothing.
        let none = sense(&mut drive, &mut det, DriveCommand::STOP, 2.0, 0.0);
        assert!(none.readings.is_empty());
    }
}
