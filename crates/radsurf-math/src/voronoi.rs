//! Bounded Voronoi cells: the region clipped by the bisector half-planes of the neighbours a
//! robot has heard (DESIGN.md "Density, objective and control law").
//!
//! Coincident robots are separated by a symbolic perturbation: robot `id` is treated as
//! displaced by an infinitesimal step in the direction `id * golden angle`. All those points
//! lie on one infinitesimal circle around the common position, so every bisector between
//! them passes through it and the coincident robots share the neighbourhood as sectors. The
//! cells of any layout therefore tile the region, and each contains its robot.

use crate::polygon::ConvexPolygon;
use crate::Point;
use nalgebra::Vector2;

/// A robot's identity and position, as the partition needs them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Site {
    /// Unique robot id: breaks ties between coincident robots.
    pub id: u64,
    /// Position in the world frame.
    pub pos: Point,
}

/// The symbolic perturbation direction of robot `id`.
fn perturbation(id: u64) -> Vector2<f64> {
    // The golden angle: irrational, so distinct ids never share a direction.
    const GOLDEN: f64 = 2.399_963_229_728_653;
    let t = (id % (1 << 40)) as f64 * GOLDEN;
    Vector2::new(t.cos(), t.sin())
}

/// The cell of `me` in `region` given the neighbours it knows of (radio range limits the
/// list; with range at least twice the sensing range the sensing integral over this cell is
/// exact). A neighbour with the same id as `me` is ignored. Returns `None` if nothing of the
/// region is closer to `me` than to a neighbour (for example, `me` outside the region).
pub fn bounded_cell(
    region: &ConvexPolygon,
    me: Site,
    neighbours: &[Site],
) -> Option<ConvexPolygon> {
    let mut cell = region.clone();
    for n in neighbours {
        if n.id == me.id {
            continue;
        }
        let d = n.pos - me.pos;
        let (normal, offset) = if d.norm_squared() > 0.0 {
            // Keep x with (x - midpoint) · d <= 0.
            let mid = me.pos.coords + d * 0.5;
            (d, d.dot(&mid))
        } else {
            let e = perturbation(n.id) - perturbation(me.id);
            (e, e.dot(&me.pos.coords))
        };
        cell = cell.clip(normal, offset)?;
    }
    Some(cell)
}

/// The cells of all `sites` in `region`, each robot knowing every other (full partition).
pub fn partition(region: &ConvexPolygon, sites: &[Site]) -> Vec<Option<ConvexPolygon>> {
    sites
        .iter()
        .map(|&s| bounded_cell(region, s, sites))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn square() -> ConvexPolygon {
        ConvexPolygon::rectangle(Point::new(0.0, 0.0), Point::new(10.0, 10.0)).unwrap()
    }

    fn site(id: u64, x: f64, y: f64) -> Site {
        Site {
            id,
            pos: Point::new(x, y),
        }
    }

    #[test]
    fn two_robots_split_the_square() {
        let sites = [site(1, 2.5, 5.0), site(2, 7.5, 5.0)];
        let cells = partition(&square(), &sites);
        let c0 = cells[0].as_ref().unwrap();
        assert_relative_eq!(c0.area(), 50.0, epsilon = 1e-9);
        assert_relative_eq!(c0.centroid(), Point::new(2.5, 5.0), epsilon = 1e-9);
    }

    #[test]
    fn coincident_and_collinear_layouts() {
        let sites = [site(1, 5.0, 5.0), site(2, 5.0, 5.0), site(3, 5.0, 5.0)];
        let cells = partition(&square(), &sites);
        let total: f64 = cells.iter().flatten().map(ConvexPolygon::area).sum();
        assert_relative_eq!(total, 100.0, epsilon = 1e-9);
        for (c, s) in cells.iter().zip(&sites) {
            assert!(c.as_ref().unwrap().contains(s.pos));
        }
        let line: Vec<Site> = (0..6)
            .map(|i| site(i, 1.0 + 1.5 * i as f64, 1.0 + 1.5 * i as f64))
            .collect();
        let total: f64 = partition(&square(), &line)
            .iter()
            .flatten()
            .map(ConvexPolygon::area)
            .sum();
        assert_relative_eq!(total, 100.0, epsilon = 1e-9);
    }

    #[test]
    fn outside_robot_may_get_nothing() {
        let sites = [site(1, 5.0, 5.0), site(2, 50.0, 5.0)];
        assert!(bounded_cell(&square(), sites[1], &sites).is_none());
        assert_relative_eq!(
            bounded_cell(&square(), sites[0], &sites).unwrap().area(),
            100.0
        );
    }

    #[test]
    fn limited_neighbours_give_larger_cells() {
        let sites = [site(1, 1.0, 1.0), site(2, 2.0, 1.0), site(3, 9.0, 9.0)];
        let all = bounded_cell(&square(), sites[0], &sites).unwrap().area();
        let near = bounded_cell(&square(), sites[0], &sites[..2])
            .unwrap()
            .area();
        assert!(near > all);
    }

    fn layout() -> impl Strategy<Value = Vec<Site>> {
        // Positions on a coarse lattice too, so that coincident and collinear robots occur.
        prop::collection::vec(
            (0u64..1000, 0.0f64..10.0, 0.0f64..10.0, any::<bool>()),
            1..25,
        )
        .prop_map(|v| {
            v.into_iter()
                .enumerate()
                .map(|(i, (_, x, y, snap))| {
                    let (x, y) = if snap {
                        (x.round(), (y / 2.5).round() * 2.5)
                    } else {
                        (x, y)
                    };
                    site(i as u64 + 1, x, y)
                })
                .collect()
        })
    }

    proptest! {
        #[test]
        fn cells_tile_the_region_and_contain_their_robot(sites in layout()) {
            let region = ConvexPolygon::new(&[
                Point::new(0.0, 0.0), Point::new(10.0, 0.0), Point::new(10.0, 7.0), Point::new(4.0, 10.0), Point::new(0.0, 8.0),
            ]).unwrap();
            let cells = partition(&region, &sites);
            let mut total = 0.0;
            for (c, s) in cells.iter().zip(&sites) {
                if let Some(c) = c {
                    total += c.area();
                    prop_assert!(c.contains(s.pos) || !region.contains(s.pos));
                } else {
                    prop_assert!(!region.contains(s.pos) || sites.iter().any(|o| o.id != s.id && o.pos == s.pos));
                }
            }
            prop_assert!((total - region.area()).abs() < 1e-8 * region.area());
        }
    }
}
