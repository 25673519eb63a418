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
    /// Point sources beside the cells, `(position, activity)`: read at any distance.
    points: Vec<(Point, f64)>,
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
            points: Vec::new(),
        }
    }

    /// The field with point sources `points` (`(position, activity)`; non-finite or
    /// non-positive ones are left out) beside its cells.
    pub fn with_points(mut self, points: impl IntoIterator<Item = (Point, f64)>) -> Self {
        self.points = points
            .into_iter()
            .filter(|(p, a)| p.x.is_finite() && p.y.is_finite() && a.is_finite() && *a > 0.0)
            .collect();
        self
    }

    /// The point sources beside the cells.
    pub fn points(&self) -> &[(Point, f64)] {
        &self.points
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

    /// Total activity, cells and points.
    pub fn total(&self) -> f64 {
        self.values.iter().sum::<f64>() + self.points.iter().map(|p| p.1).sum::<f64>()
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

    /// The points within `radius` of `p`.
    fn points_near(&self, p: Point, radius: f64) -> impl Iterator<Item = (Point, f64)> + '_ {
        self.points
            .iter()
            .copied()
            .filter(move |(q, _)| (*q - p).norm_squared() <= radius * radius)
    }

    /// The estimated activity within `radius` metres of `p` (cells by their centres, and
    /// points).
    pub fn activity_within(&self, p: Point, radius: f64) -> f64 {
        self.near(p, radius).map(|c| c.2).sum::<f64>()
            + self.points_near(p, radius).map(|q| q.1).sum::<f64>()
    }

    /// The activity-weighted centroid of the cells and points within `radius` of `p`, if
    /// any holds activity.
    pub fn centroid_within(&self, p: Point, radius: f64) -> Option<Point> {
        let (mut w, mut x, mut y) = (0.0, 0.0, 0.0);
        let cells = self
            .near(p, radius)
            .map(|(i, j, a)| (self.grid.center(i, j), a));
        for (q, a) in cells.chain(self.points_near(p, radius)) {
            w += a;
            x += a * q.x;
            y += a * q.y;
        }
        (w > 0.0).then(|| Point::new(x / w, y / w))
    }

    /// The count rate the forward model predicts for the detector at rest at `q`: its
    /// background plus `chi a / (d^2 + standoff^2)` of every cell (within the reach when
    /// the field holds more than [`EXACT_CELLS`]) and of every point.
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
        let from_points: f64 = self
            .points
            .iter()
            .map(|(c, a)| a / ((c - q).norm_squared() + h2))
            .sum();
        self.cal.background_cps + self.cal.chi * (from_cells + from_points)
    }
}

/// A cluster of cells holding activity: what a point source would look like on the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Grid index (`j * nx + i`) of the cluster's strongest cell.
    pub seed: usize,
    /// Activity-weighted centroid of the cluster's cells.
    pub position: Point,
    /// Total activity of the cluster, cps at 1 m.
    pub activity: f64,
}

/// The clusters of `cells` (`(grid index, activity)`, activities positive): the strongest
/// cell not yet taken gathers every untaken cell whose centre lies within `radius` of its
/// own, strongest first (ties by index, so the result depends on the set of cells only).
/// Clusters of less than `min_total` are dropped; the rest come strongest seed first.
pub fn peaks(grid: &Grid, cells: &[(usize, f64)], radius: f64, min_total: f64) -> Vec<Peak> {
    let nx = grid.nx();
    let mut active: Vec<(usize, f64)> = cells.to_vec();
    active.sort_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
    let centre = |g: usize| grid.center(g % nx, g / nx);
    let mut taken = vec![false; active.len()];
    let mut out = Vec::new();
    let r2 = radius * radius;
    for s in 0..active.len() {
        if taken[s] {
            continue;
        }
        let ps = centre(active[s].0);
        let (mut total, mut cx, mut cy) = (0.0, 0.0, 0.0);
        for (t, &(g, a)) in active.iter().enumerate() {
            let q = centre(g);
            if !taken[t] && (q - ps).norm_squared() <= r2 {
                taken[t] = true;
                total += a;
                cx += a * q.x;
                cy += a * q.y;
            }
        }
        if total >= min_total && total > 0.0 {
            out.push(Peak {
                seed: active[s].0,
                position: Point::new(cx / total, cy / total),
                activity: total,
            });
        }
    }
    out
}

impl ActivityField {
    /// The field's [`peaks`]: its clusters within `radius` of at least `min_total`.
    pub fn peaks(&self, radius: f64, min_total: f64) -> Vec<Peak> {
        let cells: Vec<(usize, f64)> = self
            .values
            .iter()
            .enumerate()
            .filter(|(_, a)| **a > 0.0)
            .map(|(g, a)| (g, *a))
            .collect();
        peaks(&self.grid, &cells, radius, min_total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_gather_the_cells_around_each_maximum() {
        let grid = Grid::new(Point::origin(), 1.0, 30, 30).unwrap();
        let cal = Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        // A source split over two cells, a weak one 15 m away, and a speck below the floor.
        let f = ActivityField::new(
            grid,
            [(5, 5, 60.0), (6, 5, 20.0), (20, 5, 30.0), (25, 25, 1.0)],
            cal,
            8.0,
        );
        let p = f.peaks(3.0, 5.0);
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].seed, 5 * 30 + 5);
        assert_eq!(p[0].activity, 80.0);
        // Centroid: (60 * 5.5 + 20 * 6.5) / 80 = 5.75.
        assert!((p[0].position.x - 5.75).abs() < 1e-12);
        assert!((p[0].position.y - 5.5).abs() < 1e-12);
        assert_eq!(p[1].activity, 30.0);
        assert_eq!(p[1].position, Point::new(20.5, 5.5));
    }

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
