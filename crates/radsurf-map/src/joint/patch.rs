//! Patches: one rectangle of uniform activity fitted where the source fit named several
//! points close together, tried in their place.
//!
//! The source fit models the records as points over the background, so it explains a patch
//! of contaminated ground as a handful of points (patch_and_source: five to seven on its
//! 15 m x 12 m patch in three runs of eight). Tried without them, the cells and blocks around
//! are re-solved by coordinate steps from their map without points, and there they stop in
//! a worse optimum than the points' (by 5-22 nats, where the truth beats both by tens): the
//! sparsity prior makes each cell's and block's choice sticky, and no single step moves the
//! whole patch's activity at once. A rectangle of the grid's cells holding one activity
//! spread evenly is that step: one unknown (a block of the rectangle's cells, under a
//! block's prior), its edges chosen to explain the records with the points' counts taken
//! out. It competes with the points as the blocks do (module `prune`), so a real source,
//! whose peaked counts no rectangle explains, keeps its point.
//!
//! The fit: over the group's bounding box widened by [`MARGIN_M`], every record that sees a
//! cell of it gets a table of its exposures' two-dimensional prefix sums, so that the
//! exposure of any rectangle costs four lookups; the rectangle's activity is the
//! one-dimensional Poisson optimum given the rest of the map (background and the other
//! points), and its edges move one at a time by 1, 2 or 4 cells while that raises the
//! likelihood.
//!
//! Where the points lie along a line at a slant (module function `slant`), a rectangle
//! along that line is fitted too, on a lattice turned to it (and turned a few degrees
//! further while that fits better), and the one that raises the likelihood more is kept.
//! Along the axes alone, slanted_spill's 80 m x 4 m strip at 27 degrees was best held by a
//! rectangle of 1700-3000 cells around it, which lost to the cells and blocks: IoU
//! 0.68-0.75 over surf and lawnmower seeds 1-4. Along the line, turned: 0.79-0.97.

use super::Columns;
use radsurf_math::grid::Grid;
use radsurf_math::Point;

/// The group's bounding box is widened by this on each side for the rectangle's search,
/// metres: a patch's points lie inside it, up to a point's attribution radius from its
/// edges (road_spill's strip ended 7.4 and 8.6 m beyond its outermost points; with 5 m the
/// rectangle stopped at the box and one strong cell took the strip's last metres).
pub(super) const MARGIN_M: f64 = 10.0;

/// Most entries of the prefix-sum tables (records seeing the box times its cells), 96 MB:
/// a group spread wider than that over a large region is left to the cells and blocks.
const MAX_TABLE: usize = 12_000_000;

/// Most edge moves of the search.
const MAX_MOVES: usize = 400;

/// A rectangle of grid cells, columns `i0..=i1` and rows `j0..=j1`, relative to the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    i0: usize,
    i1: usize,
    j0: usize,
    j1: usize,
}

impl Rect {
    /// The rectangle with edge `edge` (0: `i0`, 1: `i1`, 2: `j0`, 3: `j1`) moved `step`
    /// cells outwards (`grow`) or inwards, if it stays within a box of `w x h` cells and
    /// keeps at least one column and row.
    fn moved(self, edge: usize, grow: bool, step: usize, (w, h): (usize, usize)) -> Option<Self> {
        let mut e = [self.i0, self.i1, self.j0, self.j1];
        let low = edge % 2 == 0;
        let v = if low == grow {
            e[edge].checked_sub(step)?
        } else {
            e[edge] + step
        };
        e[edge] = v;
        let (lo, hi, size) = if edge < 2 {
            (e[0], e[1], w)
        } else {
            (e[2], e[3], h)
        };
        (lo <= hi && hi < size).then_some(Self {
            i0: e[0],
            i1: e[1],
            j0: e[2],
            j1: e[3],
        })
    }
}

/// The best activity `a >= 0` of one unknown with exposures `e` over offsets `o` and
/// counts `k` (Newton on the concave Poisson log-likelihood), and the log-likelihood
/// `sum k ln(o + a e) - (o + a e)` there, over the rows given.
fn profile(rows: &[(f64, f64, f64)]) -> (f64, f64) {
    let ll = |a: f64| -> f64 {
        rows.iter()
            .map(|&(k, o, e)| {
                let m = o + a * e;
                if m > 0.0 {
                    k * m.ln() - m
                } else {
                    f64::NEG_INFINITY
                }
            })
            .sum()
    };
    let slope = |a: f64| -> (f64, f64) {
        let (mut g, mut h) = (0.0, 0.0);
        for &(k, o, e) in rows {
            let m = o + a * e;
            g += e * (k / m - 1.0);
            h -= k * e * e / (m * m);
        }
        (g, h)
    };
    if slope(0.0).0 <= 0.0 {
        return (0.0, ll(0.0));
    }
    // Bracket the root of the slope, then safeguarded Newton.
    let (mut lo, mut hi) = (0.0, 1.0);
    while slope(hi).0 > 0.0 && hi < 1e12 {
        lo = hi;
        hi *= 4.0;
    }
    let mut a = 0.5 * (lo + hi);
    for _ in 0..100 {
        let (g, h) = slope(a);
        if g > 0.0 {
            lo = a;
        } else {
            hi = a;
        }
        let newton = a - g / h;
        a = if h < 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if hi - lo <= 1e-10 * hi {
            break;
        }
    }
    (a, ll(a))
}

/// The rectangle of unknown cells that best explains the records where the points
/// `points` were, each record expecting `offset` counts besides it (the background and the
/// other sources), with counts `k`: the rectangle's cells as unknown indices, ascending,
/// or `None` where no rectangle of two or more cells holds activity. `unknown_of` maps a
/// grid index to its unknown cell (`usize::MAX` outside the region).
///
/// The rectangle is tried along the grid's axes and, where the points lie along a line at
/// a slant ([`slant`]), along that line; the one that raises the likelihood more is kept.
pub(super) fn fit(
    grid: &Grid,
    unknown_of: &[usize],
    cols: &Columns,
    k: &[f64],
    offset: &[f64],
    points: &[Point],
) -> Option<Vec<usize>> {
    let axes = fit_along(grid, unknown_of, cols, k, offset, points, None);
    let Some(angle) = slant(points) else {
        return axes.map(|(m, _)| m);
    };
    // The points' line is a few degrees off a long strip's (over 80 m, two degrees put its
    // ends three metres aside; slanted_spill surf seed 3's two groups of points fitted best
    // 4-6 degrees off their lines): the rectangle is fitted along the line, then turned by
    // [`SLANT_STEP_DEG`] each way while that raises the likelihood, at most
    // [`SLANT_MAX_DEG`] from the line.
    let fit_at = |turn: f64| {
        fit_along(
            grid,
            unknown_of,
            cols,
            k,
            offset,
            points,
            Some(angle + turn.to_radians()),
        )
    };
    let mut along = fit_at(0.0);
    if let Some(best) = along.as_mut() {
        for dir in [-1.0, 1.0] {
            let mut turned = false;
            let mut t = dir * SLANT_STEP_DEG;
            while t.abs() <= SLANT_MAX_DEG {
                match fit_at(t) {
                    Some(b) if b.1 > best.1 => {
                        *best = b;
                        turned = true;
                        t += dir * SLANT_STEP_DEG;
                    }
                    _ => break,
                }
            }
            if turned {
                break;
            }
        }
    }
    match (axes, along) {
        (Some(a), Some(b)) => Some(if b.1 > a.1 { b.0 } else { a.0 }),
        (a, b) => a.or(b).map(|(m, _)| m),
    }
}

/// The slanted rectangle's turns from the points' line, degrees.
const SLANT_STEP_DEG: f64 = 2.0;

/// The most the slanted rectangle turns from the points' line, degrees.
const SLANT_MAX_DEG: f64 = 10.0;

/// Points spread along a line this much more than across it (as variances) lie along it.
const LINE_RATIO: f64 = 16.0;

/// A line within this of a grid axis is the axis for the rectangle, radians (5 degrees):
/// the axis-aligned rectangle is then nearly the same cells.
const AXIS_TOLERANCE: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// The direction of the line that `points` lie along, radians in `(-pi/2, pi/2]`, if they
/// are two or more, spread along it [`LINE_RATIO`] times more than across, and the line is
/// not within [`AXIS_TOLERANCE`] of a grid axis.
pub(super) fn slant(points: &[Point]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.x / n, y + p.y / n));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.x - mx, p.y - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    // The covariance's eigenvalues and its major axis's direction.
    let half_trace = 0.5 * (sxx + syy);
    let root = (0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy).sqrt();
    let (big, small) = (half_trace + root, half_trace - root);
    if big.is_nan() || big <= 0.0 || big < LINE_RATIO * small.max(0.0) {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let quarter = std::f64::consts::FRAC_PI_2;
    let off_axis = (angle / quarter - (angle / quarter).round()).abs() * quarter;
    (off_axis > AXIS_TOLERANCE).then_some(angle)
}

/// The smallest and largest of the first and of the second coordinates of `points`:
/// `(x0, x1, y0, y1)`.
fn bounds(points: impl IntoIterator<Item = (f64, f64)>) -> (f64, f64, f64, f64) {
    points.into_iter().fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(x0, x1, y0, y1), (x, y)| (x0.min(x), x1.max(x), y0.min(y), y1.max(y)),
    )
}

/// [`fit`] along the grid's axes (`angle` `None`: the rectangle's cells are whole columns
/// and rows of grid cells) or along the direction `angle` (the cells whose centres fall in
/// a rectangle of a lattice of half the grid's cell size turned by `angle`, about the
/// points' mean). Returns the rectangle's cells and the log-likelihood's rise from no rectangle to
/// it.
#[allow(clippy::too_many_arguments)]
fn fit_along(
    grid: &Grid,
    unknown_of: &[usize],
    cols: &Columns,
    k: &[f64],
    offset: &[f64],
    points: &[Point],
    angle: Option<f64>,
) -> Option<(Vec<usize>, f64)> {
    if points.is_empty() {
        return None;
    }
    let nx = grid.nx();
    // A bin's sides along and across, and the box's margins: along the axes a cell and
    // [`MARGIN_M`]. At a slant the bins' edges do not fall between cell centres, and
    // bins a cell wide miss a strip's long edges by up to half a cell each: half a cell
    // across (a strip's ends are two cells of its length, its edges most of its cells).
    // Points along a line lie on its middle, so half the margin across keeps the tables of
    // a long strip within [`MAX_TABLE`] (road_spill's 80 m strip at 27 degrees: 13.6
    // million entries with half-cell bins both ways and the whole margin, 6.2 with these).
    let (du, dv, margin_u, margin_v) = if angle.is_some() {
        (
            grid.cell(),
            0.5 * grid.cell(),
            1.5 * MARGIN_M,
            0.5 * MARGIN_M,
        )
    } else {
        (grid.cell(), grid.cell(), MARGIN_M, MARGIN_M)
    };
    // The frame: `(u, v)` of a point, along and across; the lattice's bins start at
    // `(u_lo, v_lo)`. Along the axes, the frame is the grid's own and a bin is a cell.
    let (c, e1) = match angle {
        None => (Point::origin(), nalgebra::Vector2::new(1.0, 0.0)),
        Some(t) => {
            let n = points.len() as f64;
            let m = points
                .iter()
                .fold(nalgebra::Vector2::zeros(), |m, p| m + p.coords / n);
            (Point::from(m), nalgebra::Vector2::new(t.cos(), t.sin()))
        }
    };
    let e2 = nalgebra::Vector2::new(-e1.y, e1.x);
    let frame = |p: Point| ((p - c).dot(&e1), (p - c).dot(&e2));
    let (u0, u1, v0, v1) = bounds(points.iter().map(|&p| frame(p)));
    // Each unknown cell of the search's box with its bin `(a, b)`, in grid order.
    let mut in_box: Vec<(usize, usize, usize)> = Vec::new();
    // The first bin along and across as `(origin, index)`: bin `a` covers `origin + (index
    // + a) cell` on.
    let (w, h, u_first, v_first);
    match angle {
        None => {
            let cols_range = grid.columns_in(u0 - margin_u, u1 + margin_u);
            let rows_range = grid.rows_in(v0 - margin_v, v1 + margin_v);
            (w, h) = (cols_range.len(), rows_range.len());
            u_first = (grid.origin().x, cols_range.start);
            v_first = (grid.origin().y, rows_range.start);
            for (b, j) in rows_range.clone().enumerate() {
                for (a, i) in cols_range.clone().enumerate() {
                    let u = unknown_of[j * nx + i];
                    if u != usize::MAX {
                        in_box.push((u, a, b));
                    }
                }
            }
        }
        Some(_) => {
            let (u_lo, v_lo) = (u0 - margin_u, v0 - margin_v);
            (u_first, v_first) = ((u_lo, 0), (v_lo, 0));
            let (u_hi, v_hi) = (u1 + margin_u, v1 + margin_v);
            w = ((u_hi - u_lo) / du).ceil() as usize;
            h = ((v_hi - v_lo) / dv).ceil() as usize;
            // The box's corners bound the grid cells to look at.
            let corners = [(u_lo, v_lo), (u_hi, v_lo), (u_lo, v_hi), (u_hi, v_hi)]
                .into_iter()
                .map(|(u, v)| {
                    let q = c + e1 * u + e2 * v;
                    (q.x, q.y)
                });
            let (x0, x1, y0, y1) = bounds(corners);
            for j in grid.rows_in(y0, y1) {
                for i in grid.columns_in(x0, x1) {
                    let u = unknown_of[j * nx + i];
                    if u == usize::MAX {
                        continue;
                    }
                    let (pu, pv) = frame(grid.center(i, j));
                    let (a, b) = (((pu - u_lo) / du).floor(), ((pv - v_lo) / dv).floor());
                    if a >= 0.0 && b >= 0.0 && (a as usize) < w && (b as usize) < h {
                        in_box.push((u, a as usize, b as usize));
                    }
                }
            }
        }
    }
    if w == 0 || h == 0 || in_box.is_empty() {
        return None;
    }
    // Records seeing the box, in record order, and each one's exposures per bin.
    let mut local = vec![usize::MAX; k.len()];
    let mut seen: Vec<usize> = Vec::new();
    for &(u, _, _) in &in_box {
        for &r in &cols.rows[cols.start[u]..cols.start[u + 1]] {
            if local[r as usize] == usize::MAX {
                local[r as usize] = 0;
                seen.push(r as usize);
            }
        }
    }
    if seen.is_empty() {
        return None;
    }
    seen.sort_unstable();
    let stride = (w + 1) * (h + 1);
    if seen.len().saturating_mul(stride) > MAX_TABLE {
        return None;
    }
    for (l, &r) in seen.iter().enumerate() {
        local[r] = l;
    }
    // Prefix sums: `table[l][(b + 1) * (w + 1) + (a + 1)]` is record `l`'s exposure to the
    // unknown cells of bins `..=a` along and `..=b` across; `count`, how many there are.
    let mut table = vec![0.0f64; seen.len() * stride];
    let mut count = vec![0usize; stride];
    for &(u, a, b) in &in_box {
        let at = (b + 1) * (w + 1) + (a + 1);
        count[at] += 1;
        for e in cols.start[u]..cols.start[u + 1] {
            let l = local[cols.rows[e] as usize];
            table[l * stride + at] += f64::from(cols.vals[e]);
        }
    }
    let integrate = |v: &mut [f64]| {
        for b in 1..=h {
            for a in 1..=w {
                let at = b * (w + 1) + a;
                v[at] += v[at - 1] + v[at - (w + 1)] - v[at - (w + 1) - 1];
            }
        }
    };
    let mut counts: Vec<f64> = count.iter().map(|&c| c as f64).collect();
    integrate(&mut counts);
    for l in 0..seen.len() {
        integrate(&mut table[l * stride..(l + 1) * stride]);
    }
    let sum = |v: &[f64], r: Rect| {
        let at = |a: usize, b: usize| v[b * (w + 1) + a];
        at(r.i1 + 1, r.j1 + 1) - at(r.i0, r.j1 + 1) - at(r.i1 + 1, r.j0) + at(r.i0, r.j0)
    };
    // The log-likelihood of a rectangle (its activity profiled), the records it does not
    // see being the same for every rectangle in the box.
    let mut rows = Vec::with_capacity(seen.len());
    let mut score = |r: Rect| -> Option<f64> {
        let n = sum(&counts, r);
        if n < 2.0 {
            return None;
        }
        rows.clear();
        for (l, &rec) in seen.iter().enumerate() {
            let e = sum(&table[l * stride..(l + 1) * stride], r) / n;
            rows.push((k[rec], offset[rec], e.max(0.0)));
        }
        let (a, ll) = profile(&rows);
        (a > 0.0 && ll.is_finite()).then_some(ll)
    };
    // Start from the points' own bounding box, a bin wider each way.
    let bin = |x: f64, (lo, first): (f64, usize), side: f64, len: usize| -> usize {
        let c = ((x - lo) / side).floor() as i64 - first as i64;
        c.clamp(0, len as i64 - 1) as usize
    };
    let mut best = Rect {
        i0: bin(u0, u_first, du, w).saturating_sub(1),
        i1: (bin(u1, u_first, du, w) + 1).min(w - 1),
        j0: bin(v0, v_first, dv, h).saturating_sub(1),
        j1: (bin(v1, v_first, dv, h) + 1).min(h - 1),
    };
    let mut best_ll = score(best)?;
    for _ in 0..MAX_MOVES {
        let mut next: Option<(Rect, f64)> = None;
        for step in [1usize, 2, 4] {
            for edge in 0..4 {
                for grow in [true, false] {
                    let Some(r) = best.moved(edge, grow, step, (w, h)) else {
                        continue;
                    };
                    if let Some(ll) = score(r) {
                        if ll > next.map_or(best_ll, |(_, v)| v) {
                            next = Some((r, ll));
                        }
                    }
                }
            }
        }
        match next {
            Some((r, ll)) if ll > best_ll + 1e-9 => {
                best = r;
                best_ll = ll;
            }
            _ => break,
        }
    }
    let mut members: Vec<usize> = in_box
        .iter()
        .filter(|&&(_, a, b)| (best.i0..=best.i1).contains(&a) && (best.j0..=best.j1).contains(&b))
        .map(|&(u, _, _)| u)
        .collect();
    members.sort_unstable();
    // The rise from no rectangle, over the records that see the box (the others see none).
    rows.clear();
    for &rec in &seen {
        rows.push((k[rec], offset[rec], 0.0));
    }
    let none = profile(&rows).1;
    (members.len() >= 2).then_some((members, best_ll - none))
}

#[cfg(test)]
mod tests {
    use super::slant;
    use approx::assert_relative_eq;
    use radsurf_math::Point;

    #[test]
    fn points_along_a_slanted_line_have_its_direction_and_others_have_none() {
        let along = |deg: f64| -> Vec<Point> {
            let t = deg.to_radians();
            [-9.0, -3.0, 2.0, 8.0]
                .iter()
                .zip([0.3, -0.4, 0.2, -0.1])
                .map(|(&u, v)| {
                    Point::new(
                        20.0 + u * t.cos() - v * t.sin(),
                        20.0 + u * t.sin() + v * t.cos(),
                    )
                })
                .collect()
        };
        for deg in [27.0f64, -40.0, 60.0, 80.0] {
            let got = slant(&along(deg)).expect("a slant").to_degrees();
            assert_relative_eq!(got, deg, epsilon = 3.0);
        }
        // Along an axis (within five degrees) or not along a line at all: none.
        assert_eq!(slant(&along(2.0)), None);
        assert_eq!(slant(&along(91.0)), None);
        let blob = [(0.0, 0.0), (3.0, 0.5), (1.0, 3.0), (2.5, 2.5)].map(|(x, y)| Point::new(x, y));
        assert_eq!(slant(&blob), None);
        assert_eq!(slant(&[Point::new(1.0, 1.0)]), None);
    }
}
