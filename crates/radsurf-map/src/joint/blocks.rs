//! Blocks: unknowns of uniform activity over a square of cells, beside the cells themselves
//! (a two-scale dictionary).
//!
//! Under the sparsity prior every cell that holds activity pays for it (the spike and the
//! `nu` term). Contaminated ground of a few cps per square metre is then cheaper as a few
//! strong cells with gaps between them than as what it is: 320 cells of 3 cps cost about
//! 4 300 nats, ten cells of 96 cps about 260. The data do not always overrule that (a strip
//! seen from lanes a few metres off hardly tells the two apart). A block is one unknown, one
//! activity spread evenly over its cells, under the same prior as a cell: a 4 m block of 3 cps
//! per cell costs 24 nats, so the same ground costs about 470 nats as blocks and the prior no
//! longer argues against the truth. A point source stays a cell (or a held point): a block
//! spread over 16 m² explains a point's peaked counts badly.
//!
//! A block's column is the mean of its cells' columns: its activity is the block's total,
//! `A_rb = (1/n) sum_{j in b} A_rj`, so that the prior weighs a block's total as it weighs a
//! cell's. The cells' map is each cell's own activity plus its share of its block's.

use super::{score_at, Columns, Solver};
use radsurf_math::grid::Grid;

/// The blocks of `side` cells aligned to `grid` (shifted by `offset` cells: the first
/// block column and row are `side - offset` cells wide), over the unknown cells `cells` (grid
/// indices in grid order), appended to `cols` as more unknowns after the cells: returns each
/// block's cells (unknown indices, ascending). A block needs at least two unknown cells (one
/// is that cell); `side < 2` gives none. `records` is the number of records (rows).
pub(super) fn add(
    grid: &Grid,
    cells: &[usize],
    cols: &mut Columns,
    side: usize,
    offset: (usize, usize),
    records: usize,
) -> Vec<Vec<usize>> {
    if side < 2 {
        return Vec::new();
    }
    let nx = grid.nx();
    let across = (nx + offset.0).div_ceil(side);
    let mut members = std::collections::BTreeMap::<usize, Vec<usize>>::new();
    for (u, &g) in cells.iter().enumerate() {
        let (i, j) = (g % nx + offset.0, g / nx + offset.1);
        members
            .entry((j / side) * across + i / side)
            .or_default()
            .push(u);
    }
    let mut acc = vec![0.0f64; records];
    let mut touched: Vec<u32> = Vec::new();
    let mut blocks = Vec::new();
    for (_, m) in members {
        if m.len() < 2 {
            continue;
        }
        append(cols, &m, &mut acc, &mut touched);
        blocks.push(m);
    }
    blocks
}

/// Appends the block of the unknown cells `m` to `cols` as the next unknown, its column the
/// mean of theirs. `acc` (one zero per record) and `touched` (empty) are scratch, left as
/// they were found.
fn append(cols: &mut Columns, m: &[usize], acc: &mut [f64], touched: &mut Vec<u32>) {
    for &u in m {
        for e in cols.start[u]..cols.start[u + 1] {
            let r = cols.rows[e];
            if acc[r as usize] == 0.0 {
                touched.push(r);
            }
            acc[r as usize] += f64::from(cols.vals[e]);
        }
    }
    touched.sort_unstable();
    let inv = 1.0 / m.len() as f64;
    for &r in touched.iter() {
        cols.rows.push(r);
        cols.vals.push((acc[r as usize] * inv) as f32);
        acc[r as usize] = 0.0;
    }
    touched.clear();
    cols.start.push(cols.rows.len());
}

/// Appends one more block, of the unknown cells `m` (ascending), to `cols` as the next
/// unknown: its column the mean of theirs, as [`add`] makes them. `records` is the number of
/// records (rows).
pub(super) fn push(cols: &mut Columns, m: &[usize], records: usize) {
    append(cols, m, &mut vec![0.0; records], &mut Vec::new());
}

/// The block side in cells for blocks of `side_m` metres on cells of `cell_m`: the nearest
/// whole number of cells, 0 (no blocks) for none or for blocks of less than two cells.
pub(super) fn side_cells(side_m: f64, cell_m: f64) -> usize {
    if !(side_m > 0.0 && cell_m > 0.0) {
        return 0;
    }
    let n = (side_m / cell_m).round();
    if (2.0..=1e6).contains(&n) {
        n as usize
    } else {
        0
    }
}

/// Each cell's activity: its own (`a[..cells]`) plus its share of its block's (`a[cells..]`,
/// block `b` holding `blocks[b]`).
pub(super) fn per_cell(a: &[f64], cells: usize, blocks: &[Vec<usize>]) -> Vec<f64> {
    let mut out = a[..cells].to_vec();
    for (b, m) in blocks.iter().enumerate() {
        let x = a[cells + b];
        if x > 0.0 {
            let share = x / m.len() as f64;
            for &u in m {
                out[u] += share;
            }
        }
    }
    out
}

impl Solver<'_> {
    /// One pass in `order` over the blocks holding activity: each, with the other blocks
    /// holding activity whose centres (`centres`) lie within `radius` of its own, tries
    /// giving their activity to their cells (the blocks emptied; twice the cells updated, the
    /// best explained first, and gathered over `neighbours`; then the blocks once more for
    /// what the cells leave), and keeps that where it raises the posterior (prior strength
    /// `nu`, spike `spike`). Blocks are visited before cells, so in the first sweeps,
    /// without the prior, blocks of the shifted grids around a point source take its counts
    /// together; coordinate steps hand them to the cell under it only slowly, and no one
    /// block alone gives them up (the others still hold the rest). Returns the groups
    /// dissolved.
    pub(super) fn dissolve_pass(
        &mut self,
        order: &[usize],
        neighbours: &[Vec<usize>],
        centres: &[radsurf_math::Point],
        radius: f64,
        nu: f64,
        spike: f64,
    ) -> usize {
        // The blocks holding activity as the pass starts (a dissolved one holds none after).
        let held: Vec<usize> = (self.n_cells..self.a.len())
            .filter(|&c| self.a[c] > 0.0)
            .collect();
        let mut dissolved = 0;
        for &b in order {
            if b < self.n_cells || self.a[b] <= 0.0 {
                continue;
            }
            let group: Vec<usize> = held
                .iter()
                .copied()
                .filter(|&c| self.a[c] > 0.0 && (centres[c] - centres[b]).norm() <= radius)
                .collect();
            let mut cells: Vec<usize> = group
                .iter()
                .flat_map(|&c| self.members[c - self.n_cells].iter().copied())
                .collect();
            cells.sort_unstable();
            cells.dedup();
            // The records any of them reach: the union of the blocks' columns.
            let mut rows: Vec<u32> = group
                .iter()
                .flat_map(|&c| self.col(c).0.iter().copied())
                .collect();
            rows.sort_unstable();
            rows.dedup();
            let saved_mu: Vec<f64> = rows.iter().map(|&r| self.mu[r as usize]).collect();
            let unknowns: Vec<usize> = group.iter().chain(&cells).copied().collect();
            let saved_a: Vec<f64> = unknowns.iter().map(|&u| self.a[u]).collect();
            let posterior = |me: &Self| {
                me.log_likelihood(rows.iter().map(|&r| r as usize))
                    + me.log_prior(&unknowns, nu, spike)
            };
            let before = posterior(self);
            for &c in &group {
                self.set(c, 0.0);
            }
            let mut by_score: Vec<(f64, usize)> = cells
                .iter()
                .map(|&u| (score_at(self.col(u), &self.mu, self.k, self.a[u]), u))
                .collect();
            by_score.sort_by(|p, q| q.0.total_cmp(&p.0).then(p.1.cmp(&q.1)));
            let cell_order: Vec<usize> = by_score.iter().map(|p| p.1).collect();
            for _ in 0..2 {
                for &u in &cell_order {
                    self.update(u, nu, spike);
                }
                // The cells may split the counts where one cell explains them (or take
                // them one cell off): gathers join them.
                self.gather_pass(&cell_order, neighbours, nu, spike);
            }
            for &c in &group {
                self.update(c, nu, spike);
            }
            if posterior(self) > before + 1e-9 {
                dissolved += 1;
                continue;
            }
            // Put everything back: the unknowns, and the expected counts of the blocks'
            // records (their cells' records are among them).
            for (&u, &a) in unknowns.iter().zip(&saved_a) {
                self.a[u] = a;
            }
            for (&r, &m) in rows.iter().zip(&saved_mu) {
                self.mu[r as usize] = m;
            }
        }
        dissolved
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use radsurf_math::Point;

    #[test]
    fn a_block_is_the_mean_of_its_cells_columns_and_shares_its_total_evenly() {
        // A 5 x 3 grid, every cell unknown; blocks of 2: columns 0-1, 2-3 and 4 (one cell
        // wide but two tall, so still a block) by rows 0-1 and 2.
        let grid = Grid::new(Point::origin(), 1.0, 5, 3).unwrap();
        let cells: Vec<usize> = (0..15).collect();
        // Cell g seen by record g % 4 with exposure g + 1, and by record 4 with 0.5.
        let mut cols = Columns {
            start: vec![0],
            rows: Vec::new(),
            vals: Vec::new(),
        };
        for g in 0..15u32 {
            let mut e = vec![(g % 4, (g + 1) as f32), (4, 0.5)];
            e.sort_by_key(|x| x.0);
            for (r, v) in e {
                cols.rows.push(r);
                cols.vals.push(v);
            }
            cols.start.push(cols.rows.len());
        }
        let blocks = add(&grid, &cells, &mut cols, 2, (0, 0), 5);
        // Row 2 of blocks has one cell row: blocks {10, 11}, {12, 13}, {14} (too small).
        assert_eq!(
            blocks,
            vec![
                vec![0, 1, 5, 6],
                vec![2, 3, 7, 8],
                vec![4, 9],
                vec![10, 11],
                vec![12, 13]
            ]
        );
        assert_eq!(cols.start.len(), 15 + blocks.len() + 1);
        for (b, m) in blocks.iter().enumerate() {
            let (s, e) = (cols.start[15 + b], cols.start[15 + b + 1]);
            let mut want = [0.0f64; 5];
            for &u in m {
                want[u % 4] += (u + 1) as f64 / m.len() as f64;
                want[4] += 0.5 / m.len() as f64;
            }
            let got: Vec<(u32, f64)> = (s..e)
                .map(|x| (cols.rows[x], f64::from(cols.vals[x])))
                .collect();
            let want: Vec<(u32, f64)> = (0..5u32)
                .filter(|&r| want[r as usize] > 0.0)
                .map(|r| (r, want[r as usize]))
                .collect();
            assert_eq!(got.len(), want.len(), "block {b}");
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(g.0, w.0);
                approx::assert_relative_eq!(g.1, w.1, max_relative = 1e-7);
            }
        }
        let mut a = vec![0.0; 15 + blocks.len()];
        a[3] = 1.0;
        a[15 + 1] = 8.0;
        let cells_a = per_cell(&a, 15, &blocks);
        assert_eq!(cells_a[3], 3.0);
        assert_eq!(cells_a[2], 2.0);
        assert_eq!(cells_a[8], 2.0);
        assert_eq!(cells_a.iter().sum::<f64>(), 9.0);
    }

    #[test]
    fn block_sides_round_to_whole_cells_and_vanish_below_two() {
        assert_eq!(side_cells(4.0, 1.0), 4);
        assert_eq!(side_cells(4.0, 1.5), 3);
        assert_eq!(side_cells(4.0, 2.5), 2);
        assert_eq!(side_cells(4.0, 3.0), 0);
        assert_eq!(side_cells(0.0, 1.0), 0);
        assert_eq!(side_cells(f64::NAN, 1.0), 0);
    }
}
