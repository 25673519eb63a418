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
//! likelihood. Axis-aligned: on a strip at a slant (80 m x 4 m at 27 degrees, a test of
//! road_spill's), the rectangle lost to the cells and blocks and the maps were those
//! without it (IoU 0.70 and 0.75 for surf and the lawnmower, seed 1).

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
pub(super) fn fit(
    grid: &Grid,
    unknown_of: &[usize],
    cols: &Columns,
    k: &[f64],
    offset: &[f64],
    points: &[Point],
) -> Option<Vec<usize>> {
    if points.is_empty() {
        return None;
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in points {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let cols_range = grid.columns_in(x0 - MARGIN_M, x1 + MARGIN_M);
    let rows_range = grid.rows_in(y0 - MARGIN_M, y1 + MARGIN_M);
    let (w, h) = (cols_range.len(), rows_range.len());
    if w == 0 || h == 0 {
        return None;
    }
    // Records seeing the box, in record order, and each one's exposures per box cell.
    let nx = grid.nx();
    let mut local = vec![usize::MAX; k.len()];
    let mut seen: Vec<usize> = Vec::new();
    for j in rows_range.clone() {
        for i in cols_range.clone() {
            let u = unknown_of[j * nx + i];
            if u == usize::MAX {
                continue;
            }
            for &r in &cols.rows[cols.start[u]..cols.start[u + 1]] {
                if local[r as usize] == usize::MAX {
                    local[r as usize] = 0;
                    seen.push(r as usize);
                }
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
    // box's cells of columns `..=a` and rows `..=b`; the cells, how many are unknowns.
    let mut table = vec![0.0f64; seen.len() * stride];
    let mut count = vec![0usize; stride];
    for (b, j) in rows_range.clone().enumerate() {
        for (a, i) in cols_range.clone().enumerate() {
            let at = (b + 1) * (w + 1) + (a + 1);
            let u = unknown_of[j * nx + i];
            if u == usize::MAX {
                continue;
            }
            count[at] = 1;
            for e in cols.start[u]..cols.start[u + 1] {
                let l = local[cols.rows[e] as usize];
                table[l * stride + at] += f64::from(cols.vals[e]);
            }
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
    // Start from the points' own bounding box, a cell wider each way.
    let cell = |p: f64, origin: f64, first: usize, len: usize| -> usize {
        let c = ((p - origin) / grid.cell()).floor() as i64 - first as i64;
        c.clamp(0, len as i64 - 1) as usize
    };
    let (ox, oy) = (grid.origin().x, grid.origin().y);
    let mut best = Rect {
        i0: cell(x0, ox, cols_range.start, w).saturating_sub(1),
        i1: (cell(x1, ox, cols_range.start, w) + 1).min(w - 1),
        j0: cell(y0, oy, rows_range.start, h).saturating_sub(1),
        j1: (cell(y1, oy, rows_range.start, h) + 1).min(h - 1),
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
    let mut members = Vec::new();
    for j in rows_range.start + best.j0..=rows_range.start + best.j1 {
        for i in cols_range.start + best.i0..=cols_range.start + best.i1 {
            let u = unknown_of[j * nx + i];
            if u != usize::MAX {
                members.push(u);
            }
        }
    }
    members.sort_unstable();
    (members.len() >= 2).then_some(members)
}
