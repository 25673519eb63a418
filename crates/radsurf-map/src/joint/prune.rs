//! Whether a held point source is a point: each is tried without, its counts left to the
//! cells and blocks around it, and goes where they explain the records better.
//!
//! The source fit models the records as point sources over the background and nothing else,
//! so it explains a strip of contaminated road as a row of points (eight, the most it
//! reports), and the second stage would hold them. Tried without one, a strip's blocks take
//! its counts and fit the records better than the point did (the counts over a strip are
//! flat, a point's peaked), and the prior charges less than it charged the point. A real
//! source seen from nearby is explained by no cell or block as well as by the point at its
//! fitted position (hundreds of nats for a 300 cps source); seen only from afar, a cell at
//! its place explains them about as well (by noise, better), and a point whose counts would
//! go to cells at its place stays ([`POINT_M`]): a lost source is worse than a false one on
//! contaminated ground. Where the fit's points on a patch explain the records better than
//! the blocks' solve from its map without points (patch_and_source, three runs of eight),
//! the group is also tried with a rectangle fitted in its place (module `patch`), which the
//! coordinate steps from that map do not reach.

use super::{prior_cost, JointConfig, Solver};
use radsurf_math::Point;

/// The unknowns this close to a point source (cell or block centre), metres, take its
/// counts when it is tried without: a point's counts belong to ground within its attribution
/// radius and a block's reach from it.
const RADIUS_M: f64 = 8.0;

/// How much better, nats of log posterior, the map must be without a point source for it to
/// go.
const MARGIN: f64 = 2.0;

/// Where what takes the points' counts lies within this of them on average, metres, they
/// stay whatever the posterior says: a cell at the point (within 0.71 m of anything in it)
/// or two beside it hold a point source as the point does, only less exactly (a cell off its
/// centre misstates the count rate above it). Seen only from lanes metres away, such a cell
/// can beat the point by noise (patch_and_source's 300 cps source, lawnmower seeds 1 and 3:
/// by 3-4 nats, its counts taken by cells at 0.23-0.26 m). What replaces a strip's or a
/// patch's points lies 1.1-2.6 m from them on average (on the shipped area scenarios).
const POINT_M: f64 = 1.0;

/// Most coordinate passes over those unknowns when a point is tried without (at the
/// prior's full strength, from the map without points), until a pass changes less than
/// the tolerance.
const PASSES: usize = 30;

/// Fewest such passes.
const MIN_PASSES: usize = 5;

/// Points this close to one another are first tried without together, metres: a patch of
/// ground that the fit took for several points is explained by blocks only once all of them
/// are gone (each alone leaves a point-shaped gap in what the others still explain).
const LINK_M: f64 = 2.0 * RADIUS_M;

/// A group of points along a slanted line (module `patch`'s `slant`) takes in the groups
/// whose points all lie within this of the line, metres (half the slanted rectangle's
/// margin across), and within [`LINE_REACH_M`] along it past the group's outermost points.
///
/// The fit names fewer points along a strip than over a patch of its area: slanted_spill
/// lawnmower seed 2's last point (221 cps), 16.3 m from the nearest other (over
/// [`LINK_M`]), held the strip's end on its own, and the rectangle fitted to the others
/// stopped short of it (count-rate error 0.138).
const LINE_CORRIDOR_M: f64 = 5.0;

/// See [`LINE_CORRIDOR_M`]; metres, half again [`LINK_M`].
const LINE_REACH_M: f64 = 1.5 * LINK_M;

/// Merges groups `a` and `b` (`group[p]` names point `p`'s group) under the lower name.
fn join(group: &mut [usize], a: usize, b: usize) {
    let (keep, drop) = (a.min(b), a.max(b));
    for g in group.iter_mut() {
        if *g == drop {
            *g = keep;
        }
    }
}

/// Joins one group to a group along a slanted line ([`LINE_CORRIDOR_M`]); whether it did.
/// `group[p]` is point `p`'s group, named by its first point.
fn along_line(positions: &[Point], group: &mut [usize]) -> bool {
    let n = positions.len();
    for first in 0..n {
        if group[first] != first {
            continue;
        }
        let members: Vec<Point> = (0..n)
            .filter(|&p| group[p] == first)
            .map(|p| positions[p])
            .collect();
        let Some(angle) = super::patch::slant(&members) else {
            continue;
        };
        let m = members.len() as f64;
        let c = members
            .iter()
            .fold(nalgebra::Vector2::zeros(), |s, p| s + p.coords / m);
        let (e1, e2) = (
            nalgebra::Vector2::new(angle.cos(), angle.sin()),
            nalgebra::Vector2::new(-angle.sin(), angle.cos()),
        );
        let along = |p: Point| (p.coords - c).dot(&e1);
        let (u0, u1) = members.iter().fold((f64::MAX, f64::MIN), |(a, b), &p| {
            (a.min(along(p)), b.max(along(p)))
        });
        // Another group joins when all its points lie in the corridor.
        for other in 0..n {
            if group[other] != other || other == first {
                continue;
            }
            let inside = (0..n).filter(|&p| group[p] == other).all(|p| {
                let (q, u) = (positions[p], along(positions[p]));
                (q.coords - c).dot(&e2).abs() <= LINE_CORRIDOR_M
                    && u >= u0 - LINE_REACH_M
                    && u <= u1 + LINE_REACH_M
            });
            if inside {
                join(group, first, other);
                return true;
            }
        }
    }
    false
}

/// The points in groups: linked where closer than [`LINK_M`] (transitively), and a group
/// along a slanted line joined by the groups on its line ([`LINE_CORRIDOR_M`]); each
/// group's points in index order, the groups by their total activity (weakest first, ties
/// by their first point).
pub(super) fn groups(points: &[(super::KnownSource, Vec<f64>)]) -> Vec<Vec<usize>> {
    let n = points.len();
    let mut group: Vec<usize> = (0..n).collect();
    for x in 0..n {
        for y in 0..x {
            if (points[x].0.position - points[y].0.position).norm() < LINK_M {
                let (gx, gy) = (group[x], group[y]);
                if gx != gy {
                    join(&mut group, gx, gy);
                }
            }
        }
    }
    let positions: Vec<Point> = points.iter().map(|p| p.0.position).collect();
    // Each join takes one group away: at most n - 1.
    while along_line(&positions, &mut group) {}
    let mut out: Vec<Vec<usize>> = Vec::new();
    for first in 0..n {
        if group[first] == first {
            out.push((0..n).filter(|&p| group[p] == first).collect());
        }
    }
    let total = |g: &[usize]| g.iter().map(|&p| points[p].0.activity).sum::<f64>();
    out.sort_by(|x, y| total(x).total_cmp(&total(y)).then(x[0].cmp(&y[0])));
    out
}

impl Solver<'_> {
    /// Tries `points` (each a held source and its expected counts per record, already in
    /// the expected counts) without: first each group of points near one another
    /// ([`LINK_M`]) together, then, where the group stays, each of its points alone, weakest
    /// first. Returns per point whether it stays (`Solver::try_without`).
    pub(super) fn prune(
        &mut self,
        points: &[(super::KnownSource, Vec<f64>)],
        patches: &[(Vec<usize>, usize)],
        centres: &[Point],
        order: &[usize],
        start: &[f64],
        cfg: &JointConfig,
    ) -> Vec<bool> {
        let mut kept = vec![true; points.len()];
        for g in groups(points) {
            let patch = patches.iter().find(|(of, _)| *of == g).map(|p| p.1);
            if g.len() > 1 && self.try_without(&g, patch, points, centres, order, start, cfg) {
                for &p in &g {
                    kept[p] = false;
                }
                continue;
            }
            let mut alone = g.clone();
            alone.sort_by(|&x, &y| {
                points[x]
                    .0
                    .activity
                    .total_cmp(&points[y].0.activity)
                    .then(x.cmp(&y))
            });
            for p in alone {
                if self.try_without(&[p], None, points, centres, order, start, cfg) {
                    kept[p] = false;
                }
            }
        }
        kept
    }

    /// Coordinate passes over `local` at the prior's full strength until a pass changes
    /// less than the tolerance ([`MIN_PASSES`] to [`PASSES`]).
    fn polish(&mut self, local: &[usize], cfg: &JointConfig) {
        for pass in 0..PASSES {
            let mut change = 0.0;
            for &u in local {
                change += self.update(u, cfg.nu, cfg.spike);
            }
            let total: f64 = local.iter().map(|&u| self.a[u]).sum();
            if pass + 1 >= MIN_PASSES && change <= cfg.tolerance * total.max(cfg.eps) {
                break;
            }
        }
    }

    /// Tries the map without the points `which` of `points`: the unknowns within
    /// [`RADIUS_M`] of any of them (`centres`, visited in `order`) re-solved with their
    /// counts gone. They go, their counts out of the expected counts for good, where that
    /// raises the log posterior (each point paying the prior a cell of its activity would)
    /// by more than [`MARGIN`] and what takes their counts lies [`POINT_M`] or more from
    /// them on average, or takes less than half of their activity (true); else everything is
    /// put back (false).
    ///
    /// With a `patch` (the unknown of the rectangle fitted in the points' place, module
    /// `patch`), the unknowns are also solved from a second start: all empty but the patch,
    /// which takes what it explains first; the better of the two is the map without them.
    #[allow(clippy::too_many_arguments)]
    fn try_without(
        &mut self,
        which: &[usize],
        patch: Option<usize>,
        points: &[(super::KnownSource, Vec<f64>)],
        centres: &[Point],
        order: &[usize],
        start: &[f64],
        cfg: &JointConfig,
    ) -> bool {
        let local: Vec<usize> = order
            .iter()
            .copied()
            .filter(|&u| {
                Some(u) == patch
                    || which
                        .iter()
                        .any(|&p| (centres[u] - points[p].0.position).norm() <= RADIUS_M)
            })
            .collect();
        let saved_a: Vec<f64> = local.iter().map(|&u| self.a[u]).collect();
        let saved_mu = self.mu.clone();
        let records = 0..self.mu.len();
        let before = self.log_likelihood(records.clone())
            + self.log_prior(&local, cfg.nu, cfg.spike)
            - which
                .iter()
                .map(|&p| prior_cost(points[p].0.activity, cfg.nu, cfg.eps, cfg.spike))
                .sum::<f64>();
        for &p in which {
            for (m, c) in self.mu.iter_mut().zip(&points[p].1) {
                *m -= c;
            }
        }
        // From the cells-and-blocks map there (solved without any point), polished.
        for &u in &local {
            self.set(u, start[u]);
        }
        self.polish(&local, cfg);
        let mut after =
            self.log_likelihood(records.clone()) + self.log_prior(&local, cfg.nu, cfg.spike);
        if let Some(q) = patch {
            // And from the patch alone.
            let first_a: Vec<f64> = local.iter().map(|&u| self.a[u]).collect();
            let first_mu = self.mu.clone();
            for &u in &local {
                self.set(u, 0.0);
            }
            self.update(q, cfg.nu, cfg.spike);
            self.polish(&local, cfg);
            let second =
                self.log_likelihood(records.clone()) + self.log_prior(&local, cfg.nu, cfg.spike);
            if second > after {
                after = second;
            } else {
                for (&u, &x) in local.iter().zip(&first_a) {
                    self.a[u] = x;
                }
                self.mu = first_mu;
            }
        }
        // Where their counts went: the activity the unknowns gained, weighted by its
        // distance to the nearest of the points.
        let (mut gained, mut moment) = (0.0, 0.0);
        let nearest = |q: Point| {
            which
                .iter()
                .map(|&p| (q - points[p].0.position).norm())
                .fold(f64::INFINITY, f64::min)
        };
        for (&u, &x) in local.iter().zip(&saved_a) {
            let d = self.a[u] - x;
            if d > 0.0 {
                // A patch's activity is spread over its cells: its centre can lie on one of
                // the points it replaces.
                let near = if Some(u) == patch {
                    let m = &self.members[u - self.n_cells];
                    m.iter().map(|&c| nearest(centres[c])).sum::<f64>() / m.len() as f64
                } else {
                    nearest(centres[u])
                };
                gained += d;
                moment += d * near;
            }
        }
        let spread = if gained > 0.0 { moment / gained } else { 0.0 };
        // A point whose counts nothing takes (half of its activity or less) was not there.
        let removed: f64 = which.iter().map(|&p| points[p].0.activity).sum();
        let point_like = spread < POINT_M && gained >= 0.5 * removed;
        if after > before + MARGIN && !point_like {
            return true;
        }
        for (&u, &x) in local.iter().zip(&saved_a) {
            self.a[u] = x;
        }
        self.mu = saved_mu;
        false
    }
}

#[cfg(test)]
mod tests {
    use super::{groups, LINK_M};
    use crate::joint::KnownSource;
    use radsurf_math::Point;

    fn held(at: &[(f64, f64)]) -> Vec<(KnownSource, Vec<f64>)> {
        at.iter()
            .map(|&(x, y)| {
                (
                    KnownSource {
                        position: Point::new(x, y),
                        activity: 100.0,
                        activity_sd: 10.0,
                    },
                    Vec::new(),
                )
            })
            .collect()
    }

    /// `n` points along a line from `(x0, y0)` at `deg` degrees, `step` metres apart.
    fn line(x0: f64, y0: f64, deg: f64, step: f64, n: usize) -> Vec<(f64, f64)> {
        let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
        (0..n)
            .map(|k| (x0 + k as f64 * step * c, y0 + k as f64 * step * s))
            .collect()
    }

    fn sorted(mut g: Vec<Vec<usize>>) -> Vec<Vec<usize>> {
        g.sort();
        g
    }

    #[test]
    fn a_point_on_a_slanted_groups_line_past_the_link_joins_it() {
        // Four points 8 m apart at 27 degrees, and a fifth on the line 16.5 m past the last:
        // farther than the link, but on the strip.
        let mut at = line(10.0, 10.0, 27.0, 8.0, 4);
        let t = 27f64.to_radians();
        let far = 24.0 + 16.5;
        const { assert!(16.5 > LINK_M) };
        at.push((10.0 + far * t.cos(), 10.0 + far * t.sin()));
        assert_eq!(sorted(groups(&held(&at))), vec![vec![0, 1, 2, 3, 4]]);
    }

    #[test]
    fn points_off_the_line_or_past_its_reach_stay_apart() {
        let t = 27f64.to_radians();
        let (c, s) = (t.cos(), t.sin());
        let mut at = line(10.0, 10.0, 27.0, 8.0, 4);
        // 16.5 m past the last point but 7 m across the line: outside the corridor.
        let far = 24.0 + 16.5;
        at.push((10.0 + far * c - 7.0 * s, 10.0 + far * s + 7.0 * c));
        // On the line but 40 m past the last point: beyond the reach along.
        let farther = 24.0 + 40.0;
        at.push((10.0 + farther * c, 10.0 + farther * s));
        assert_eq!(
            sorted(groups(&held(&at))),
            vec![vec![0, 1, 2, 3], vec![4], vec![5]]
        );
    }

    #[test]
    fn a_group_along_an_axis_or_a_blob_takes_in_no_one() {
        // Along the x axis (the axis-aligned rectangle's case), then a blob.
        let mut at = line(10.0, 10.0, 0.0, 8.0, 4);
        at.push((10.0 + 24.0 + 16.5, 10.0));
        assert_eq!(sorted(groups(&held(&at))), vec![vec![0, 1, 2, 3], vec![4]]);
        let blob = [(50.0, 50.0), (54.0, 51.0), (51.0, 55.0), (72.0, 52.0)];
        assert_eq!(sorted(groups(&held(&blob))), vec![vec![0, 1, 2], vec![3]]);
    }
}
