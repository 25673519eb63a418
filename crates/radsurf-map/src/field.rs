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
    /// Cells farther than this from the detector add nothing to its count rate, when the
    /// field holds more than [`EXACT_CELLS`] cells with activity (fewer are all summed).
    reach_m: f64,
    /// The cells holding activity, `(centre, activity)`, when there are at most
    /// [`EXACT_CELLS`] of them.
    sparse: Option<Vec<(Point, f64)>>,
}

/// Up to this many cells with activity, a count rate sums them all (no reach); beyond, the
/// cells within the reach (a sparse reconstruction has a few hundred, the per-cell model's
/// means fill the region).
pub const EXACT_CELLS: usize = 4096;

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
        let held = values.iter().filter(|a| **a > 0.0).count();
        let sparse = (held <= EXACT_CELLS).then(|| {
            values
                .iter()
                .enumerate()
                .filter(|(_, a)| **a > 0.0)
                .map(|(g, a)| (grid.center(g % grid.nx(), g / grid.nx()), *a))
                .collect()
        });
        Self {
            grid,
            values,
            cal,
            reach_m,
            sparse,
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
    /// background plus `chi a / (d^2 + standoff^2)` of every cell (within the reach when
    /// the field holds more than [`EXACT_CELLS`]).
    pub fn count_rate(&self, q: Point) -> f64 {
        let h2 = self.cal.standoff_m * self.cal.standoff_m;
        let from_cells: f64 = match &self.sparse {
            Some(cells) => cells
                .iter()
                .map(|(c, a)| a / ((c - q).norm_squared() + h2))
                .sum(),
            None => self
                .near(q, self.reach_m)
                .map(|(i, j, a)| a / ((self.grid.center(i, j) - q).norm_squared() + h2))
                .sum(),
        };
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
        // Right above the first cell: background + 0.5 * 100 / 0.25, and the other 14.1 m
        // away (a sparse field sums every cell).
        let q = Point::new(5.5, 5.5);
        let want = 2.0 + 200.0 + 0.5 * 40.0 / (200.0 + 0.25);
        assert!((f.count_rate(q) - want).abs() < 1e-12);
        // Between them, both within reach: 0.5 (100 / (d1^2 + h^2) + 40 / (d2^2 + h^2)).
        let q = Point::new(10.5, 10.5);
        let want = 2.0 + 0.5 * (100.0 / (50.0 + 0.25) + 40.0 / (50.0 + 0.25));
        assert!((f.count_rate(q) - want).abs() < 1e-12);
    }
}

#[cfg(test)]
mod dense_tests {
    use super::*;

    #[test]
    fn a_dense_field_sums_the_cells_within_reach() {
        let grid = Grid::new(Point::origin(), 1.0, 80, 80).unwrap();
        let cal = Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        let cells = (0..80).flat_map(|j| (0..80).map(move |i| (i, j, 1.0)));
        let f = ActivityField::new(grid, cells, cal, 5.0);
        let q = Point::new(40.5, 40.5);
        let mut want = 2.0;
        for j in 0..80 {
            for i in 0..80 {
                let d2 = (grid.center(i, j) - q).norm_squared();
                if d2 <= 25.0 {
                    want += 1.0 / (d2 + 0.25);
                }
            }
        }
        assert!((f.count_rate(q) - want).abs() < 1e-9);
    }
}
