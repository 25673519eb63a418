//! The full-partition step of coverage control: mass and `phi`-weighted centroid of every
//! robot's Voronoi cell over a density grid, all robots knowing each other, the region being
//! the grid's rectangle.
//!
//! Each grid cell belongs to the robot nearest its centre. Along one row of centres at height
//! `y`, `|q - p_k|^2 - x^2 = -2 x_k x + x_k^2 + (y - y_k)^2` is a line in `x`, so the
//! nearest robot along the row is given by the lower envelope of `n` lines: with the robots
//! sorted by `x` once, the envelope takes `O(n)` per row and the row splits into at most `n`
//! runs of columns, each summed in one pass. The grid is thereby tiled exactly (every cell
//! counted once, ties to the robot that comes first in `x` order), in `O(L n + L^2)`.

use crate::grid::Grid;
use crate::Point;

/// Mass and centroid of one robot's cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellMoments {
    /// `Σ phi A` over the cell.
    pub mass: f64,
    /// `Σ q phi A / mass`; `None` when the cell holds no mass.
    pub centroid: Option<Point>,
}

/// Reusable buffers for [`partition_moments`], so a control loop allocates nothing per step.
#[derive(Debug, Default, Clone)]
pub struct Workspace {
    /// Site indices sorted by `x`.
    order: Vec<usize>,
    /// Lower envelope of the current row: site indices.
    hull: Vec<usize>,
    /// Per-site running sums `(Σ phi, Σ phi x, Σ phi y)`.
    sums: Vec<[f64; 3]>,
    /// Column centres.
    xs: Vec<f64>,
}

/// Mass and centroid of every site's Voronoi cell of `phi` over `grid` (row-major values).
pub fn partition_moments(
    grid: &Grid,
    phi: &[f64],
    sites: &[Point],
    ws: &mut Workspace,
) -> Vec<CellMoments> {
    assert_eq!(phi.len(), grid.len(), "density does not match the grid");
    let n = sites.len();
    if n == 0 {
        return Vec::new();
    }
    ws.order.clear();
    ws.order.extend(0..n);
    ws.order
        .sort_by(|&a, &b| sites[a].x.total_cmp(&sites[b].x).then(a.cmp(&b)));
    ws.sums.clear();
    ws.sums.resize(n, [0.0; 3]);
    ws.xs.clear();
    ws.xs.extend((0..grid.nx()).map(|i| grid.center_x(i)));
    let (ox, h) = (grid.origin().x, grid.cell());
    let nx = grid.nx();

    for j in 0..grid.ny() {
        let y = grid.center_y(j);
        // Line k: slope m_k = -2 x_k, intercept c_k = x_k^2 + (y - y_k)^2. Slopes descend
        // along `order`; the envelope of a minimum keeps lines in that order.
        let line = |k: usize| {
            let p = sites[k];
            (-2.0 * p.x, p.x * p.x + (y - p.y) * (y - p.y))
        };
        ws.hull.clear();
        for &k in &ws.order {
            let (mk, ck) = line(k);
            if let Some(&last) = ws.hull.last() {
                let (ml, cl) = line(last);
                if ml == mk {
                    // Same column of robots: the lower intercept wins (first on ties).
                    if ck < cl {
                        ws.hull.pop();
                    } else {
                        continue;
                    }
                }
            }
            while ws.hull.len() >= 2 {
                let (m1, c1) = line(ws.hull[ws.hull.len() - 2]);
                let (m2, c2) = line(ws.hull[ws.hull.len() - 1]);
                // l2 is useless if l1 and l3 cross at or before l1 and l2 do.
                if (ck - c1) * (m1 - m2) <= (c2 - c1) * (m1 - mk) {
                    ws.hull.pop();
                } else {
                    break;
                }
            }
            ws.hull.push(k);
        }
        let row = &phi[j * nx..(j + 1) * nx];
        let mut start = 0usize;
        for (t, &k) in ws.hull.iter().enumerate() {
            let end = if t + 1 == ws.hull.len() {
                nx
            } else {
                let (m1, c1) = line(k);
                let (m2, c2) = line(ws.hull[t + 1]);
                // Columns with centre x < crossing belong to k.
                let cross = (c2 - c1) / (m1 - m2);
                let first_next = ((cross - ox) / h - 0.5).ceil();
                first_next.clamp(start as f64, nx as f64) as usize
            };
            if end > start {
                let (s0, s1) = sum_run(&row[start..end], &ws.xs[start..end]);
                let acc = &mut ws.sums[k];
                acc[0] += s0;
                acc[1] += s1;
                acc[2] += s0 * y;
            }
            start = end;
        }
    }
    let a = grid.cell_area();
    ws.sums
        .iter()
        .map(|s| CellMoments {
            mass: s[0] * a,
            centroid: (s[0] > 0.0).then(|| Point::new(s[1] / s[0], s[2] / s[0])),
        })
        .collect()
}

/// `(Σ v, Σ v x)` over a run, with four independent accumulators so the adds pipeline.
#[inline]
fn sum_run(v: &[f64], x: &[f64]) -> (f64, f64) {
    let mut a = [0.0f64; 4];
    let mut b = [0.0f64; 4];
    let chunks = v.len() / 4;
    for c in 0..chunks {
        for l in 0..4 {
            let i = 4 * c + l;
            a[l] += v[i];
            b[l] += v[i] * x[i];
        }
    }
    for i in 4 * chunks..v.len() {
        a[0] += v[i];
        b[0] += v[i] * x[i];
    }
    (a[0] + a[1] + a[2] + a[3], b[0] + b[1] + b[2] + b[3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::polygon::ConvexPolygon;
    use crate::voronoi::{bounded_cell, Site};
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn density(g: &Grid) -> Vec<f64> {
        (0..g.len())
            .map(|k| {
                let q = g.center(k % g.nx(), k / g.nx());
                1.0 + (q.x * 0.3).sin() * (q.y * 0.2).cos()
            })
            .collect()
    }

    /// Every cell to its nearest site by direct distance comparison.
    fn brute(g: &Grid, phi: &[f64], sites: &[Point]) -> Vec<(f64, f64, f64)> {
        let mut out = vec![(0.0, 0.0, 0.0); sites.len()];
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                let q = g.center(i, j);
                let k = (0..sites.len())
                    .min_by(|&a, &b| {
                        (q - sites[a])
                            .norm_squared()
                            .total_cmp(&(q - sites[b]).norm_squared())
                    })
                    .unwrap();
                let v = phi[j * g.nx() + i];
                out[k].0 += v;
                out[k].1 += v * q.x;
                out[k].2 += v * q.y;
            }
        }
        out
    }

    proptest! {
        #[test]
        fn matches_brute_force_assignment(pts in prop::collection::vec((0.0f64..30.0, 0.0f64..20.0), 1..12)) {
            let g = Grid::new(Point::new(0.0, 0.0), 0.5, 60, 40).unwrap();
            let phi = density(&g);
            let sites: Vec<Point> = pts.iter().map(|&(x, y)| Point::new(x, y)).collect();
            let got = partition_moments(&g, &phi, &sites, &mut Workspace::default());
            let want = brute(&g, &phi, &sites);
            let total: f64 = phi.iter().sum::<f64>() * g.cell_area();
            let got_total: f64 = got.iter().map(|c| c.mass).sum();
            prop_assert!((got_total - total).abs() < 1e-9 * total);
            for (c, w) in got.iter().zip(&want) {
                // A grid cell at an exact tie may go either way; random sites make that rare,
                // so allow at most one cell's worth of difference.
                prop_assert!((c.mass - w.0 * g.cell_area()).abs() <= 2.0 * g.cell_area() + 1e-9);
            }
        }
    }

    #[test]
    fn agrees_with_polygon_cells() {
        let g = Grid::new(Point::new(0.0, 0.0), 0.1, 300, 300).unwrap();
        let phi = density(&g);
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(30.0, 30.0)).unwrap();
        let pts = [
            Point::new(5.3, 7.1),
            Point::new(21.7, 3.3),
            Point::new(14.2, 25.9),
            Point::new(27.1, 18.4),
        ];
        let sites: Vec<Site> = pts
            .iter()
            .enumerate()
            .map(|(i, &pos)| Site { id: i as u64, pos })
            .collect();
        let got = partition_moments(&g, &phi, &pts, &mut Workspace::default());
        for (s, c) in sites.iter().zip(&got) {
            let cell = bounded_cell(&region, *s, &sites).unwrap();
            let m = crate::control::mass(&g, &phi, &cell);
            // Boundary cells may be counted by both polygons; the difference is a thin strip.
            assert_relative_eq!(c.mass, m.mass, max_relative = 0.02);
            assert_relative_eq!(c.centroid.unwrap(), m.centroid.unwrap(), epsilon = 0.05);
        }
    }
}
