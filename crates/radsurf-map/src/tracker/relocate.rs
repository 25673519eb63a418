//! A source's neighbourhood tried as one point elsewhere: the tracker's way out of a local
//! optimum that coordinate updates and one-cell moves cannot leave.
//!
//! A *group* is every cell holding activity within [`RELOCATE_REACH_M`] of a source cell (one
//! at or above the detection limit). Its activity is taken out of the records' expected
//! counts and put back as one cell anywhere within the same reach. The candidates are ranked
//! by the data term's second-order gain at zero, `G^2 / 2H`, and the best
//! [`RELOCATE_CANDIDATES`] get their activity by Newton on the log-posterior (data term and
//! the tracker's sparsity prior). The best of these is kept when it raises the log-posterior
//! by more than [`RELOCATE_NATS`]; the cells around are then refreshed and queued, and
//! coordinate updates take it from there.

use super::{wants_activity, Tracker, SOURCES_STALE_AFTER};
use crate::joint::Column;

/// A relocation is tried once every this many steps (for the next source cell in grid order).
/// Each costs a few hundred columns' worth of entries, charged to that step's budget.
pub const RELOCATE_EVERY_STEPS: u64 = 100;
/// The group's reach around its source cell, and the candidates' reach, metres. A robot's map
/// was seen holding a source as two cells 7 m from it and 8.6 m from each other (default seed
/// 23): each alone is better where it is, the pair together is not.
const RELOCATE_REACH_M: f64 = 12.0;
/// Candidates whose activity is fitted. The ranking at zero is only a guide: with 4, the truth
/// of default seed 23 was not among them; with 40 it was.
const RELOCATE_CANDIDATES: usize = 40;
/// A relocation is kept when it raises the log-posterior by more than this, nats.
pub(super) const RELOCATE_NATS: f64 = 2.0;
/// Newton iterations for a candidate's activity, at most.
const NEWTON_STEPS: usize = 15;

/// A relocation found: where to, with what activity, and its gain in nats.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Relocation {
    /// The cell the group's activity goes to.
    pub to: usize,
    /// Its activity there.
    pub activity: f64,
    /// The log-posterior's rise.
    pub gain: f64,
}

impl Tracker {
    /// Tries a relocation of the next source cell's group, from [`Tracker::relocate_at`] on in
    /// grid order; returns the entries read.
    pub(super) fn relocate_next(&mut self) -> usize {
        let n = self.a.len();
        let l = self.cfg.detection_limit;
        let Some(p) = (0..n)
            .map(|d| (self.relocate_at + d) % n)
            .find(|&g| self.a[g] >= l)
        else {
            return 0;
        };
        self.relocate_at = (p + 1) % n;
        let (found, spent) = self.best_relocation(p);
        match found {
            Some(r) if r.gain > RELOCATE_NATS => spent + self.apply_relocation(p, r),
            _ => spent,
        }
    }

    /// The cells within [`RELOCATE_REACH_M`] of cell `p` that some record sees.
    pub(super) fn relocation_cells(&self, p: usize) -> Vec<usize> {
        let nx = self.grid.nx();
        let cp = self.center_of(p);
        let r = (RELOCATE_REACH_M / self.grid.cell()).ceil() as usize;
        let (i, j) = (p % nx, p / nx);
        let mut out = Vec::new();
        for jj in j.saturating_sub(r)..(j + r + 1).min(self.grid.ny()) {
            for ii in i.saturating_sub(r)..(i + r + 1).min(nx) {
                let q = jj * nx + ii;
                if self.inside[q]
                    && !self.cols.is_empty(q)
                    && (self.center_of(q) - cp).norm() <= RELOCATE_REACH_M
                {
                    out.push(q);
                }
            }
        }
        out
    }

    /// The group of source cell `p` and its best relocation, if any candidate has a positive
    /// gradient at zero; with the entries read. Leaves the scratch zeroed.
    pub(super) fn best_relocation(&mut self, p: usize) -> (Option<Relocation>, usize) {
        let prior = self.prior();
        let (nu, eps, amax) = (prior.nu, prior.eps, prior.amax);
        let near = self.relocation_cells(p);
        let group: Vec<usize> = near.iter().copied().filter(|&c| self.a[c] > 0.0).collect();
        let total: f64 = group.iter().map(|&c| self.a[c]).sum();
        let mut spent = 0;
        // Each record's share of the group's activity, and the records touched, in order.
        let mut out = std::mem::take(&mut self.relocate_out);
        out.resize(self.mu.len(), 0.0);
        let mut touched = Vec::new();
        for &c in &group {
            let a = self.a[c];
            for (r, v) in self.cols.col(c).iter() {
                let r = r as usize;
                if out[r] == 0.0 {
                    touched.push(r);
                }
                out[r] += f64::from(v) * a;
            }
            spent += self.cols.len(c);
        }
        touched.sort_unstable();
        touched.dedup();
        // The log-posterior's change from taking the group out: the group's prior back, and
        // the data term of the records it touched at their expected counts without it.
        let (mu, k) = (&self.mu, &self.k);
        let without = |r: usize| (mu[r] - out[r]).max(f64::MIN_POSITIVE);
        let mut taken_out: f64 = group.iter().map(|&c| nu * (self.a[c] / eps).ln_1p()).sum();
        for &r in &touched {
            taken_out += k[r] * (without(r) / mu[r]).ln() + out[r];
        }
        let mut ranked: Vec<(f64, usize)> = Vec::new();
        for &q in &near {
            let (mut g, mut h) = (0.0, 0.0);
            self.cols.col(q).each(|r, v| {
                let b = without(r);
                g += v * (k[r] / b - 1.0);
                h += v * v * k[r] / (b * b);
            });
            spent += self.cols.len(q);
            if g > 0.0 && h > 0.0 {
                ranked.push((g * g / (2.0 * h), q));
            }
        }
        ranked.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
        let mut best: Option<Relocation> = None;
        for &(_, q) in ranked.iter().take(RELOCATE_CANDIDATES) {
            let col = self.cols.col(q);
            let mut alpha = total.clamp(eps, amax);
            for _ in 0..NEWTON_STEPS {
                let (mut d1, mut d2) = (-nu / (eps + alpha), nu / ((eps + alpha) * (eps + alpha)));
                col.each(|r, v| {
                    let m = without(r) + alpha * v;
                    d1 += v * (k[r] / m - 1.0);
                    d2 -= v * v * k[r] / (m * m);
                });
                spent += self.cols.len(q);
                if d2 >= 0.0 {
                    break;
                }
                let next = (alpha - d1 / d2).clamp(eps, amax);
                let done = (next - alpha).abs() <= 1e-6 * alpha;
                alpha = next;
                if done {
                    break;
                }
            }
            let mut gain = taken_out - nu * (alpha / eps).ln_1p();
            col.each(|r, v| gain += k[r] * (alpha * v / without(r)).ln_1p() - alpha * v);
            spent += self.cols.len(q);
            if best.is_none_or(|b| gain > b.gain) {
                best = Some(Relocation {
                    to: q,
                    activity: alpha,
                    gain,
                });
            }
        }
        for &r in &touched {
            out[r] = 0.0;
        }
        self.relocate_out = out;
        (best, spent)
    }

    /// Moves source cell `p`'s group to `r.to` with activity `r.activity`: the expected counts
    /// and ratios of every record touched, the cells around refreshed and queued. Returns the
    /// entries read.
    pub(super) fn apply_relocation(&mut self, p: usize, r: Relocation) -> usize {
        let prior = self.prior();
        let near = self.relocation_cells(p);
        let mut spent = 0;
        let mut touched = Vec::new();
        let group: Vec<usize> = near.iter().copied().filter(|&c| self.a[c] > 0.0).collect();
        for c in group {
            let a = self.a[c];
            for (rec, v) in self.cols.col(c).iter() {
                self.mu[rec as usize] -= f64::from(v) * a;
                touched.push(rec);
            }
            spent += self.cols.len(c);
            self.a[c] = 0.0;
        }
        for (rec, v) in self.cols.col(r.to).iter() {
            self.mu[rec as usize] += f64::from(v) * r.activity;
            touched.push(rec);
        }
        spent += self.cols.len(r.to);
        self.a[r.to] = r.activity;
        for rec in touched {
            let rec = rec as usize;
            self.ratio[rec] = self.k[rec] / self.mu[rec];
        }
        let mut around = near;
        around.extend(self.relocation_cells(r.to));
        around.sort_unstable();
        around.dedup();
        for q in around {
            spent += self.refresh_cell(q);
            if self.a[q] > 0.0 || wants_activity(self.g[q], self.h[q], &prior) {
                self.enqueue(q);
            }
        }
        self.sources_stale = SOURCES_STALE_AFTER;
        self.changes += 1;
        spent
    }
}
