//! Grid integrals of the control law over a robot's cell (DESIGN.md "Density, objective and
//! control law", seed eqs. 13-15).
//!
//! With density `phi` given per grid cell and `A` the cell area:
//! - objective share `H_i = Σ_{q in V_i} f(|q - p|) phi(q) A`,
//! - gradient `∂H/∂p_i = Σ_{q in V_i} -f'(|q - p|) (q - p)/|q - p| phi(q) A` (the boundary
//!   terms of a moving cell cancel because `f` is equal on both sides of a bisector),
//! - mass `Σ_{q in V_i} phi A` and the `phi`-weighted centroid.

use crate::grid::Grid;
use crate::polygon::ConvexPolygon;
use crate::sensor::Performance;
use crate::{Point, Vector};

/// The sensing integrals of one robot over its cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensing {
    /// `H_i`: the information the robot's detector covers in its cell.
    pub objective: f64,
    /// `∂H/∂p_i`, unscaled by the gain.
    pub gradient: Vector,
    /// `Σ |f'(|q - p|)| phi(q) A`: the gradient's norm if all the information in the
    /// annulus lay in one direction. `|gradient| / scale` near zero means the information
    /// around the robot is balanced (a local maximum of `H`), however much of it there is.
    pub scale: f64,
}

/// Mass and weighted centroid of a density over a cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mass {
    /// `Σ phi A`.
    pub mass: f64,
    /// `Σ q phi A / mass`, or `None` when the mass is zero.
    pub centroid: Option<Point>,
}

/// Sensing objective and gradient of a robot at `p` over `cell`, for `phi` given per cell of
/// `grid` (row-major, `phi.len() == grid.len()`). Only cells within the sensing range count.
pub fn sensing(
    grid: &Grid,
    phi: &[f64],
    cell: &ConvexPolygon,
    p: Point,
    perf: &Performance,
) -> Sensing {
    assert_eq!(phi.len(), grid.len(), "density does not match the grid");
    let r = perf.range();
    let inner2 = 0.25 * r * r;
    let (mut h, mut gx, mut gy, mut sc) = (0.0, 0.0, 0.0, 0.0);
    grid.for_each_span(cell, Some((p, r)), |j, cols| {
        let dy = grid.center_y(j) - p.y;
        let row = &phi[j * grid.nx()..(j + 1) * grid.nx()];
        for i in cols {
            let v = row[i];
            if v == 0.0 {
                continue;
            }
            let dx = grid.center_x(i) - p.x;
            let d2 = dx * dx + dy * dy;
            if d2 <= inner2 {
                // f = 1 and f' = 0 in the inner disk.
                h += v;
                continue;
            }
            let d = d2.sqrt();
            h += perf.f(d) * v;
            let k = -perf.df(d) * v / d;
            gx += k * dx;
            gy += k * dy;
            sc += k * d;
        }
    });
    let a = grid.cell_area();
    Sensing {
        objective: h * a,
        gradient: Vector::new(gx * a, gy * a),
        scale: sc * a,
    }
}

/// Mass and centroid of `phi` over `cell` (the whole cell, not range-limited).
pub fn mass(grid: &Grid, phi: &[f64], cell: &ConvexPolygon) -> Mass {
    assert_eq!(phi.len(), grid.len(), "density does not match the grid");
    let (mut m, mut mx, mut my) = (0.0, 0.0, 0.0);
    grid.for_each_span(cell, None, |j, cols| {
        let row = &phi[j * grid.nx()..(j + 1) * grid.nx()];
        let (mut s0, mut s1) = (0.0, 0.0);
        for i in cols {
            s0 += row[i];
            s1 += row[i] * grid.center_x(i);
        }
        m += s0;
        mx += s1;
        my += s0 * grid.center_y(j);
    });
    let a = grid.cell_area();
    Mass {
        mass: m * a,
        centroid: (m > 0.0).then(|| Point::new(mx / m, my / m)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::voronoi::{bounded_cell, Site};
    use approx::assert_relative_eq;

    fn smooth_density(g: &Grid) -> Vec<f64> {
        let mut v = vec![0.0; g.len()];
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                let q = g.center(i, j);
                let a = (-((q.x - 12.0).powi(2) + (q.y - 7.0).powi(2)) / 30.0).exp();
                let b = 0.5 * (-((q.x - 4.0).powi(2) + (q.y - 15.0).powi(2)) / 10.0).exp();
                v[j * g.nx() + i] = a + b + 0.05;
            }
        }
        v
    }

    /// `H(P) = Σ_q max_i f(|q - p_i|) phi(q) A`: each cell counted once, by its nearest robot
    /// (f decreases with distance), computed without any polygon.
    fn objective(g: &Grid, phi: &[f64], perf: &Performance, ps: &[Point]) -> f64 {
        let mut h = 0.0;
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                let q = g.center(i, j);
                let best = ps
                    .iter()
                    .map(|p| perf.f((q - p).norm()))
                    .fold(0.0, f64::max);
                h += best * phi[j * g.nx() + i];
            }
        }
        h * g.cell_area()
    }

    #[test]
    fn gradient_matches_finite_differences_of_the_objective() {
        let g = Grid::new(Point::origin(), 0.05, 400, 400).unwrap();
        let phi = smooth_density(&g);
        let perf = Performance::new(6.0).unwrap();
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(20.0, 20.0)).unwrap();
        let ps = [
            Point::new(8.0, 9.0),
            Point::new(12.5, 11.0),
            Point::new(6.0, 14.0),
        ];
        let sites: Vec<Site> = ps
            .iter()
            .enumerate()
            .map(|(i, &pos)| Site { id: i as u64, pos })
            .collect();
        for (i, s) in sites.iter().enumerate() {
            let cell = bounded_cell(&region, *s, &sites).unwrap();
            let grad = sensing(&g, &phi, &cell, s.pos, &perf).gradient;
            let hstep = 1e-3;
            let mut fd = Vector::zeros();
            for k in 0..2 {
                let mut plus = ps;
                let mut minus = ps;
                plus[i][k] += hstep;
                minus[i][k] -= hstep;
                fd[k] = (objective(&g, &phi, &perf, &plus) - objective(&g, &phi, &perf, &minus))
                    / (2.0 * hstep);
            }
            assert!(
                (grad - fd).norm() <= 2e-3 * fd.norm().max(1e-3),
                "robot {i}: {grad:?} vs {fd:?}"
            );
        }
    }

    #[test]
    fn symmetric_density_gives_zero_gradient_and_centred_mass() {
        let g = Grid::new(Point::origin(), 0.1, 200, 200).unwrap();
        let mut phi = vec![0.0; g.len()];
        for j in 0..200 {
            for i in 0..200 {
                let q = g.center(i, j);
                phi[j * 200 + i] = (-((q.x - 10.0).powi(2) + (q.y - 10.0).powi(2)) / 8.0).exp();
            }
        }
        let perf = Performance::new(5.0).unwrap();
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(20.0, 20.0)).unwrap();
        let s = sensing(&g, &phi, &region, Point::new(10.0, 10.0), &perf);
        assert!(s.gradient.norm() < 1e-10);
        // Off the peak the gradient points back to it.
        let off = sensing(&g, &phi, &region, Point::new(13.0, 10.0), &perf);
        assert!(off.gradient.x < 0.0 && off.gradient.y.abs() < 1e-9);
        let m = mass(&g, &phi, &region);
        assert_relative_eq!(m.centroid.unwrap(), Point::new(10.0, 10.0), epsilon = 1e-9);
        // ∫ e^{-r^2/8} over the square is 8π erf(10/√8)^2 = 8π (1 - 1.2e-6); the midpoint
        // rule on 0.1 m cells is far more accurate than that for a Gaussian this wide.
        assert_relative_eq!(
            m.mass,
            8.0 * std::f64::consts::PI * (1.0 - 1.2e-6),
            max_relative = 1e-7
        );
    }

    #[test]
    fn zero_density_has_no_centroid() {
        let g = Grid::new(Point::origin(), 1.0, 5, 5).unwrap();
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(5.0, 5.0)).unwrap();
        let m = mass(&g, &[0.0; 25], &region);
        assert_eq!(m.mass, 0.0);
        assert!(m.centroid.is_none());
    }
}
