//! An activity field on the map's grid: what a map says is where, whichever model made it
//! (the joint reconstruction's estimates, or the per-cell model's posterior means), and what
//! follows from it: the count rate a detector at rest would read, the activity near a point.

use radsurf_math::grid::Grid;
use radsurf_math::{Calibration, Point};

/// Activity per cell (cps at 1 m), dense over the grid, with the detector that reads it.
#[derive(Debug, Clone)]
pub struct ActivityField {
    /// The cells.
    grid: Grid,
    /// Activity of cell `(i, j)` at `j * nx + i`; zero where nothing is estimated.
    values: Vec<f64>,
    /// The detector whose count rate [`ActivityField::count_rate`] predicts.
    cal: Calibration,
    /// Cells farther than this from the detector add nothing to its count rate.
    reach_m: f64,
}

impl ActivityField {
    /// A field of `cells` (`(i, j, activity)`; cells outside the grid and non-positive or
    /// non-finite activities are left out) read by detector `cal` out to `reach_m`.
    pub fn new(
        grid: Grid,
        cells: impl IntoIterator<Item = (usize, usize, f64)>,
        cal: Calibration,
        reach_m: f64,
    ) -> Self {
        let mut values = vec![0.0; grid.len()];
        for (i, j, a) in cells {
            if i < grid.nx() && j < grid.ny() && a.is_finite() && a > 0.0 {
                values[j * grid.nx() + i] = a;
            }
        }
        Self {
            grid,
            values,
            cal,
            reach_m,
        }
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Activity of cell `(i, j)` (zero outside the grid).
    pub fn at(&self, i: usize, j: usize) -> f64 {
        if i < self.grid.nx() && j < self.grid.ny() {
            self.values[j * self.grid.nx() + i]
        } else {
            0.0
        }
    }

    /// Every cell holding activity: `(i, j, activity)`, in grid order.
    pub fn cells(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let nx = self.grid.nx();
        self.values
            .iter()
            .enumerate()
            .filter(|(_, a)| **a > 0.0)
            .map(move |(g, a)| (g % nx, g / nx, *a))
    }

    /// Total activity.
    pub fn total(&self) -> f64 {
        self.values.iter().sum()
    }

    /// The cells within `radius` of `p`: `(i, j, activity)`.
    fn near(&self, p: Point, radius: f64) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let g = self.grid;
        let cols = g.columns_in(p.x - radius, p.x + radius);
        let rows = g.rows_in(p.y - radius, p.y + radius);
        let r2 = radius * radius;
        rows.flat_map(move |j| cols.clone().map(move |i| (i, j)))
            .filter(move |&(i, j)| (g.center(i, j) - p).norm_squared() <= r2)
            .map(|(i, j)| (i, j, self.at(i, j)))
            .filter(|c| c.2 > 0.0)
    }

    /// The estimated activity within `radius` metres of `p`.
    pub fn activity_within(&self, p: Point, radius: f64) -> f64 {
        self.near(p, radius).map(|c| c.2).sum()
    }

    /// The activity-weighted centroid of the cells within `radius` of `p`, if any holds
    /// activity.
    pub fn centroid_within(&self, p: Point, radius: f64) -> Option<Point> {
        let (mut w, mut x, mut y) = (0.0, 0.0, 0.0);
        for (i, j, a) in self.near(p, radius) {
            let q = self.grid.center(i, j);
            w += a;
            x += a * q.x;
            y += a * q.y;
        }
        (w > 0.0).then(|| Point::new(x / w, y / w))
    }

    /// The count rate the forward model predicts for the detector at rest at `q`: its
    /// background plus every cell within reach, `chi a / (d^2 + standoff^2)`.
    pub fn count_rate(&self, q: Point) -> f64 {
        let h2 = self.cal.standoff_m * self.cal.standoff_m;
        let from_cells: f64 = self
            .near(q, self.reach_m)
            .map(|(i, j, a)| a / ((self.grid.center(i, j) - q).norm_squared() + h2))
            .sum();
        self.cal.background_cps + self.cal.chi * from_cells
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_rates_and_neighbourhoods_follow_the_cells() {
        let grid = Grid::new(Point::origin(), 1.0, 20, 20).unwrap();
        let cal = Calibration {
            chi: 0.5,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        let f = ActivityField::new(
            grid,
            [(5, 5, 100.0), (6, 5, 0.0), (15, 15, 40.0), (30, 0, 9.0)],
            cal,
            8.0,
        );
        assert_eq!(f.cells().count(), 2);
        assert_eq!(f.total(), 140.0);
        assert_eq!(f.activity_within(Point::new(5.5, 5.5), 1.0), 100.0);
        assert_eq!(
            f.centroid_within(Point::new(6.0, 6.0), 2.0),
            Some(Point::new(5.5, 5.5))
        );
        // Right above the first cell: background + 0.5 * 100 / 0.25; the other is out of reach.
        let q = Point::new(5.5, 5.5);
        assert!((f.count_rate(q) - (2.0 + 200.0)).abs() < 1e-12);
        // Between them, both within reach: 0.5 (100 / (d1^2 + h^2) + 40 / (d2^2 + h^2)).
        let q = Point::new(10.5, 10.5);
        let want = 2.0 + 0.5 * (100.0 / (50.0 + 0.25) + 40.0 / (50.0 + 0.25));
        assert!((f.count_rate(q) - want).abs() < 1e-12);
    }
}
