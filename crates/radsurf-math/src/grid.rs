//! A square-cell grid over the world frame with a value per cell, and the row spans of
//! convex polygons and disks over its cell centres.

use crate::polygon::ConvexPolygon;
use crate::Point;
use thiserror::Error;

/// An invalid grid.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GridError {
    /// The cell size must be finite and positive.
    #[error("cell size must be finite and > 0, got {0}")]
    CellSize(f64),
    /// The grid needs at least one cell each way.
    #[error("grid must have at least one cell each way, got {nx} x {ny}")]
    Empty {
        /// Columns.
        nx: usize,
        /// Rows.
        ny: usize,
    },
    /// The value array does not match the grid.
    #[error("expected {expected} values, got {got}")]
    Values {
        /// `nx * ny`.
        expected: usize,
        /// What was given.
        got: usize,
    },
    /// The origin must be finite.
    #[error("grid origin must be finite")]
    Origin,
}

/// Geometry of a grid: cell `(i, j)` has its centre at `origin + ((i + 1/2) h, (j + 1/2) h)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Lower-left corner of cell (0, 0).
    origin: Point,
    /// Cell side `h`, metres.
    cell: f64,
    /// Columns.
    nx: usize,
    /// Rows.
    ny: usize,
}

impl Grid {
    /// A grid of `nx` by `ny` cells of side `cell` from `origin`.
    pub fn new(origin: Point, cell: f64, nx: usize, ny: usize) -> Result<Self, GridError> {
        if !(cell.is_finite() && cell > 0.0) {
            return Err(GridError::CellSize(cell));
        }
        if nx == 0 || ny == 0 {
            return Err(GridError::Empty { nx, ny });
        }
        if !(origin.x.is_finite() && origin.y.is_finite()) {
            return Err(GridError::Origin);
        }
        Ok(Self {
            origin,
            cell,
            nx,
            ny,
        })
    }

    /// Lower-left corner.
    pub fn origin(&self) -> Point {
        self.origin
    }
    /// Cell side.
    pub fn cell(&self) -> f64 {
        self.cell
    }
    /// Columns.
    pub fn nx(&self) -> usize {
        self.nx
    }
    /// Rows.
    pub fn ny(&self) -> usize {
        self.ny
    }
    /// Cell area.
    pub fn cell_area(&self) -> f64 {
        self.cell * self.cell
    }
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }
    /// Never true: a grid has at least one cell.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Centre of cell `(i, j)`.
    #[inline]
    pub fn center(&self, i: usize, j: usize) -> Point {
        Point::new(self.center_x(i), self.center_y(j))
    }
    /// `x` of column `i`'s centres.
    #[inline]
    pub fn center_x(&self, i: usize) -> f64 {
        self.origin.x + (i as f64 + 0.5) * self.cell
    }
    /// `y` of row `j`'s centres.
    #[inline]
    pub fn center_y(&self, j: usize) -> f64 {
        self.origin.y + (j as f64 + 0.5) * self.cell
    }
    /// The cell containing `p`, if any.
    pub fn cell_of(&self, p: Point) -> Option<(usize, usize)> {
        let fx = ((p.x - self.origin.x) / self.cell).floor();
        let fy = ((p.y - self.origin.y) / self.cell).floor();
        (fx >= 0.0 && fy >= 0.0 && fx < self.nx as f64 && fy < self.ny as f64)
            .then_some((fx as usize, fy as usize))
    }

    /// Columns whose centres lie in `[x0, x1]`, as a half-open index range.
    #[inline]
    pub fn columns_in(&self, x0: f64, x1: f64) -> std::ops::Range<usize> {
        index_range(x0, x1, self.origin.x, self.cell, self.nx)
    }

    /// Rows whose centres lie in `[y0, y1]`.
    #[inline]
    pub fn rows_in(&self, y0: f64, y1: f64) -> std::ops::Range<usize> {
        index_range(y0, y1, self.origin.y, self.cell, self.ny)
    }

    /// Calls `visit(j, columns)` for every row of cell centres inside `poly` (boundary
    /// included), optionally intersected with the disk of radius `r` around `c`.
    pub fn for_each_span(
        &self,
        poly: &ConvexPolygon,
        disk: Option<(Point, f64)>,
        mut visit: impl FnMut(usize, std::ops::Range<usize>),
    ) {
        let (lo, hi) = poly.bounds();
        let (mut y0, mut y1) = (lo.y, hi.y);
        if let Some((c, r)) = disk {
            y0 = y0.max(c.y - r);
            y1 = y1.min(c.y + r);
        }
        for j in self.rows_in(y0, y1) {
            let y = self.center_y(j);
            let Some((mut x0, mut x1)) = poly.x_span(y) else {
                continue;
            };
            if let Some((c, r)) = disk {
                let dy = y - c.y;
                let w2 = r * r - dy * dy;
                if w2 < 0.0 {
                    continue;
                }
                let w = w2.sqrt();
                x0 = x0.max(c.x - w);
                x1 = x1.min(c.x + w);
            }
            let cols = self.columns_in(x0, x1);
            if !cols.is_empty() {
                visit(j, cols);
            }
        }
    }
}

fn index_range(a: f64, b: f64, origin: f64, cell: f64, n: usize) -> std::ops::Range<usize> {
    if a.is_nan() || b.is_nan() || a > b {
        return 0..0;
    }
    let first = ((a - origin) / cell - 0.5).ceil().max(0.0);
    let last = ((b - origin) / cell - 0.5).floor().min(n as f64 - 1.0);
    if last < first {
        0..0
    } else {
        first as usize..last as usize + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_grids() {
        assert!(Grid::new(Point::origin(), 0.0, 1, 1).is_err());
        assert!(Grid::new(Point::origin(), 1.0, 0, 1).is_err());
        assert!(Grid::new(Point::new(f64::NAN, 0.0), 1.0, 1, 1).is_err());
    }

    #[test]
    fn spans_count_the_centres_inside() {
        let g = Grid::new(Point::origin(), 1.0, 10, 10).unwrap();
        let sq = ConvexPolygon::rectangle(Point::new(2.0, 2.0), Point::new(5.0, 4.0)).unwrap();
        let mut n = 0;
        g.for_each_span(&sq, None, |_, c| n += c.len());
        assert_eq!(n, 6);
        let all = ConvexPolygon::rectangle(Point::new(-5.0, -5.0), Point::new(50.0, 50.0)).unwrap();
        let mut n = 0;
        g.for_each_span(&all, Some((Point::new(5.0, 5.0), 2.0)), |_, c| n += c.len());
        // centres within distance 2 of (5, 5): brute force
        let mut m = 0;
        for j in 0..10 {
            for i in 0..10 {
                if (g.center(i, j) - Point::new(5.0, 5.0)).norm() <= 2.0 {
                    m += 1;
                }
            }
        }
        assert_eq!(n, m);
        assert_eq!(g.cell_of(Point::new(9.5, 0.2)), Some((9, 0)));
        assert_eq!(g.cell_of(Point::new(10.0, 0.2)), None);
    }
}
