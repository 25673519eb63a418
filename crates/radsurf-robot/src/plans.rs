//! Plans: the operator signs whole plans (`radsurf-proto`'s `SignedPlan`); a robot adopts a
//! valid one newer than the plan in force, from the operator directly or passed on by a peer,
//! and passes the operator's bytes on itself (it never mints a plan). The map is rebuilt
//! when the region or the target changes.

use crate::{Robot, RobotError};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_proto::{Plan, SignedPlan};

/// Checks a plan's content: a convex region, a convex focus zone with a weight > 0, a finite
/// target.
pub fn validate(plan: &Plan) -> Result<(), RobotError> {
    ConvexPolygon::from_xy(&plan.region).map_err(RobotError::Region)?;
    if let Some((v, w)) = &plan.focus {
        ConvexPolygon::from_xy(v).map_err(RobotError::Focus)?;
        if !(w.is_finite() && *w > 0.0) {
            return Err(RobotError::FocusWeight(*w));
        }
    }
    if !plan.target_bits.is_finite() {
        return Err(RobotError::Target(plan.target_bits));
    }
    Ok(())
}

impl Robot {
    /// Adopts the operator's signed plan `p` at `now` if it verifies and is newer than the
    /// plan in force; `direct` when it came as an operator command (then it must also be
    /// fresh), not passed on by a peer. Returns whether it was adopted; a refused or invalid
    /// plan changes nothing.
    pub fn on_plan(&mut self, now: f64, p: &SignedPlan, direct: bool) -> Result<bool, RobotError> {
        let r = self.try_plan(now, p, direct);
        if let (Err(e), true) = (&r, direct) {
            self.refused_plan = Some((p.plan.version, e.to_string()));
        }
        r
    }

    fn try_plan(&mut self, now: f64, p: &SignedPlan, direct: bool) -> Result<bool, RobotError> {
        if let Err(e) = self.gate.check_plan(p, now, direct) {
            self.keep(e.clone());
            return Err(e.into());
        }
        if p.plan.version <= self.plan.version {
            return Ok(false);
        }
        validate(&p.plan)?;
        self.adopt(p.plan.clone())?;
        self.signed_plan = Some(p.clone());
        Ok(true)
    }

    /// Adopts a validated `plan`; rebuilds the map when the region or target changed.
    fn adopt(&mut self, plan: Plan) -> Result<(), RobotError> {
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
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::test_support::{operator, pair, plan};
    use crate::RobotError;
    use radsurf_math::{Point, Vector};
    use radsurf_proto::trust::{plan_version, Refused, SignedPlan};
    use radsurf_proto::{Command, Message, Mode};

    #[test]
    fn newer_plans_replace_older_ones_and_spread() {
        let (mut a, mut b) = pair();
        let pause = plan(&a, 3.0, Command::Pause);
        let resume = plan(&a, 2.0, Command::Resume);
        assert!(a.on_plan(3.0, &pause, true).unwrap());
        assert!(
            !a.on_plan(3.0, &resume, true).unwrap(),
            "an older plan is ignored"
        );
        let act = a.on_tick(3.0, Point::new(10.0, 10.0), &[]);
        assert_eq!(a.mode(), Mode::Paused);
        assert_eq!(act.velocity, Vector::zeros());
        // a passes the operator's plan on; b adopts it as it is.
        let passed = act
            .messages
            .iter()
            .find(|m| matches!(m.message(), Message::Plan(_)))
            .expect("a announces the new plan");
        b.on_message(3.0, &passed.sealed);
        assert_eq!(b.plan().version, 3000);
        assert!(b.plan().paused);
        // A peer that was away hears it when its state shows an older plan.
        let (_, mut c) = pair();
        let sc = c.state(4.0);
        let sc = c.seal(4.0, crate::Destination::Broadcast, Message::State(sc));
        for m in a.on_message(4.0, &sc.sealed) {
            c.on_message(4.0, &m.sealed);
        }
        assert_eq!(c.plan().version, 3000);
        // A bad region is refused and changes nothing.
        let bad = plan(&a, 4.0, Command::SetRegion(vec![[0.0, 0.0], [1.0, 1.0]]));
        assert!(a.on_plan(4.0, &bad, true).is_err());
        assert_eq!(a.plan().version, 3000);
    }

    #[test]
    fn plans_not_signed_by_the_operator_or_from_the_future_change_nothing() {
        let (mut a, _) = pair();
        let base = a.plan().clone();
        let mut p = base.apply(&Command::Recall);
        p.version = 5000;
        let by_robot = SignedPlan::sign(
            p.clone(),
            Command::Recall,
            "test",
            &crate::test_support::identity(1),
        );
        assert!(matches!(
            a.on_plan(5.0, &by_robot, false),
            Err(RobotError::Refused(Refused::BadPlan(5000)))
        ));
        p.version = u64::MAX;
        let locked = SignedPlan::sign(p, Command::Recall, "test", &operator());
        assert!(matches!(
            a.on_plan(5.0, &locked, false),
            Err(RobotError::Refused(Refused::Future { .. }))
        ));
        assert_eq!(a.plan(), &base);
        assert_eq!(a.take_refusals().0.len(), 2);
        assert_eq!(plan_version(5.0, 0), 5000);
    }

    #[test]
    fn bad_plans_are_typed_errors_and_change_nothing() {
        let (mut a, _) = pair();
        let square = vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let focus = Command::SetFocus {
            polygon: square.clone(),
            weight: 0.0,
        };
        assert!(matches!(
            a.on_plan(1.0, &plan(&a, 1.0, focus), true),
            Err(RobotError::FocusWeight(_))
        ));
        assert!(matches!(
            a.on_plan(1.0, &plan(&a, 1.0, Command::SetTarget(f64::NAN)), true),
            Err(RobotError::Target(_))
        ));
        let point = Command::SetFocus {
            polygon: vec![[0.0, 0.0]],
            weight: 2.0,
        };
        assert!(matches!(
            a.on_plan(1.0, &plan(&a, 1.0, point), true),
            Err(RobotError::Focus(_))
        ));
        assert_eq!(a.plan().version, 0);
    }
}
