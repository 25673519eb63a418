//! Plans and operator commands: a command becomes a new plan version; a newer plan, from
//! the operator or a peer, replaces the one in force (the map is rebuilt when the region or
//! the target changes).

use crate::{Robot, RobotError};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_proto::{Command, Plan};

impl Robot {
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
                ConvexPolygon::from_xy(v).map_err(RobotError::Region)?;
                plan.region = v.clone();
            }
            Command::SetFocus { polygon: v, weight } => {
                ConvexPolygon::from_xy(v).map_err(RobotError::Focus)?;
                if !(weight.is_finite() && *weight > 0.0) {
                    return Err(RobotError::FocusWeight(*weight));
                }
                plan.focus = Some((v.clone(), *weight));
            }
            Command::ClearFocus => plan.focus = None,
            Command::SetTarget(t) => {
                if !t.is_finite() {
                    return Err(RobotError::Target(*t));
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
    pub(crate) fn adopt(&mut self, plan: Plan) -> Result<bool, RobotError> {
        if plan.version <= self.plan.version {
            return Ok(false);
        }
        let region = ConvexPolygon::from_xy(&plan.region).map_err(RobotError::Region)?;
        let focus = match &plan.focus {
            Some((v, w)) => Some((ConvexPolygon::from_xy(v).map_err(RobotError::Focus)?, *w)),
            None => None,
        };
        if plan.region != self.plan.region || plan.target_bits != self.plan.target_bits {
            self.map = self.map.rebuilt(region.clone(), plan.target_bits)?;
            self.ctl.reset();
        }
        let moved = plan.region != self.plan.region;
        self.region = region;
        if moved {
            self.rebuild_tracker();
        }
        self.focus = focus;
        self.plan = plan;
        self.plan_dirty = true;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use crate::test_support::pair;
    use crate::Robot;
    use radsurf_math::{Point, Vector};
    use radsurf_proto::{Command, Message, Mode};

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
    fn bad_commands_are_typed_errors_and_change_nothing() {
        let (mut a, _) = pair();
        let square = vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        assert!(matches!(
            a.on_command(
                1,
                &Command::SetFocus {
                    polygon: square.clone(),
                    weight: 0.0
                }
            ),
            Err(crate::RobotError::FocusWeight(_))
        ));
        assert!(matches!(
            a.on_command(1, &Command::SetTarget(f64::NAN)),
            Err(crate::RobotError::Target(_))
        ));
        assert!(matches!(
            a.on_command(
                1,
                &Command::SetFocus {
                    polygon: vec![[0.0, 0.0]],
                    weight: 2.0
                }
            ),
            Err(crate::RobotError::Focus(_))
        ));
        assert_eq!(a.plan().version, 0);
        let _: &Robot = &a;
    }
}
