//! A record's footprint: the fixed-point exposure and counts it adds to each cell within
//! sensing range, grouped by tile, and a bounded memo of footprints that many maps in one
//! process share (the lockstep simulator runs dozens of robots whose maps all merge the same
//! records: the arctangents and the sensor weights are computed once per record, not once per
//! robot).
//!
//! A footprint is a pure function of the record, the cell grid and the sensor performance
//! function, so a map that uses a shared footprint holds exactly the bits it would have
//! computed itself.

use crate::record::{Record, RecordKey};
use radsurf_math::exposure::{distance_to_segment, segment_exposure};
use radsurf_math::grid::Grid;
use radsurf_math::sensor::Performance;
use radsurf_math::Point;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

/// Fixed-point scale of exposure and counts: 2^32 units per unit.
pub(crate) const SCALE: f64 = 4_294_967_296.0;

/// One tile's share of a footprint: `(cell index in the tile, exposure, counts)`.
pub(crate) type TileCells = Vec<(u16, i64, i64)>;

/// What a record adds to the cells, tile by tile.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Footprint {
    /// `(tile coordinate, cells)`, each tile once.
    pub(crate) tiles: Vec<((u32, u32), TileCells)>,
}

impl Footprint {
    /// Computes the footprint of `r` on `grid` with sensing weights from `perf`.
    pub fn compute(r: &Record, grid: &Grid, perf: &Performance, tile: usize) -> Self {
        let range = perf.range();
        let p0 = Point::new(r.p0[0], r.p0[1]);
        let p1 = Point::new(r.p1[0], r.p1[1]);
        let dt = r.duration();
        let net = r.counts as f64 - r.background_cps * dt;
        let (x0, x1) = (p0.x.min(p1.x) - range, p0.x.max(p1.x) + range);
        let (y0, y1) = (p0.y.min(p1.y) - range, p0.y.max(p1.y) + range);
        let cols = grid.columns_in(x0, x1);
        let rows = grid.rows_in(y0, y1);
        let r2 = range * range;
        let mut tiles: Vec<((u32, u32), TileCells)> = Vec::new();
        for j in rows.clone() {
            let y = grid.center_y(j);
            for i in cols.clone() {
                let q = Point::new(grid.center_x(i), y);
                let d = distance_to_segment(q, p0, p1);
                if d * d >= r2 {
                    continue;
                }
                let w = perf.f(d);
                if w <= 0.0 {
                    continue;
                }
                let e = w * r.chi * segment_exposure(q, p0, p1, dt, r.standoff_m);
                let de = (e * SCALE).round() as i64;
                let dn = (w * net * SCALE).round() as i64;
                let key = ((i / tile) as u32, (j / tile) as u32);
                let k = ((j % tile) * tile + (i % tile)) as u16;
                // A footprint spans a handful of tiles: a linear search beats hashing.
                match tiles.iter_mut().rev().find(|(t, _)| *t == key) {
                    Some((_, cells)) => cells.push((k, de, dn)),
                    None => {
                        // Room for the whole footprint in one tile: no regrowth.
                        let mut cells = Vec::with_capacity(cols.len() * rows.len());
                        cells.push((k, de, dn));
                        tiles.push((key, cells));
                    }
                }
            }
        }
        for (_, cells) in &mut tiles {
            cells.shrink_to_fit();
        }
        Self { tiles }
    }

    /// Cells touched.
    pub fn len(&self) -> usize {
        self.tiles.iter().map(|(_, c)| c.len()).sum()
    }

    /// Whether no cell is touched.
    pub fn is_empty(&self) -> bool {
        self.tiles.iter().all(|(_, c)| c.is_empty())
    }
}

/// What a footprint depends on besides the record: the grid and the sensing range, as bits.
pub(crate) type Fingerprint = [u64; 5];

pub(crate) fn fingerprint(grid: &Grid, perf: &Performance) -> Fingerprint {
    [
        grid.origin().x.to_bits(),
        grid.origin().y.to_bits(),
        grid.cell().to_bits(),
        grid.nx() as u64 ^ ((grid.ny() as u64) << 32),
        perf.range().to_bits(),
    ]
}

#[derive(Debug)]
struct Inner<V> {
    /// Values by map configuration and record key, with the record they belong to (two
    /// records may share a key).
    entries: HashMap<(Fingerprint, RecordKey), (Record, Arc<V>)>,
    /// Insertion order, for evicting the oldest first.
    order: VecDeque<(Fingerprint, RecordKey)>,
    /// Most entries held.
    capacity: usize,
    /// Lookups answered from the memo.
    hits: u64,
    /// Lookups that computed.
    misses: u64,
}

/// A bounded memo of what maps compute from one record alone (a footprint, a row of the
/// joint model), shared by the maps of one process. Cloning shares it.
#[derive(Debug)]
pub struct Memo<V>(Arc<Mutex<Inner<V>>>);

impl<V> Clone for Memo<V> {
    fn clone(&self) -> Self {
        Self(Arc::clone(&self.0))
    }
}

/// The memo of the per-cell model's footprints.
pub type FootprintCache = Memo<Footprint>;

impl<V> Memo<V> {
    /// A memo holding at most `capacity` footprints (oldest evicted first). Records are
    /// merged by the maps that hear them within moments of their making, so a few seconds'
    /// worth of the swarm's records is enough.
    pub fn new(capacity: usize) -> Self {
        Self(Arc::new(Mutex::new(Inner {
            entries: HashMap::new(),
            order: VecDeque::new(),
            capacity: capacity.max(1),
            hits: 0,
            misses: 0,
        })))
    }

    /// `(hits, misses)` so far.
    pub fn counts(&self) -> (u64, u64) {
        let g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        (g.hits, g.misses)
    }

    /// The value of `r` for a map with `fp`, computed by `make` on a miss.
    pub(crate) fn get_or_insert(
        &self,
        fp: Fingerprint,
        r: &Record,
        make: impl FnOnce() -> V,
    ) -> Arc<V> {
        let key = (fp, r.key());
        {
            let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
            let hit = g
                .entries
                .get(&key)
                .filter(|(held, _)| held == r)
                .map(|(_, f)| Arc::clone(f));
            if let Some(f) = hit {
                g.hits += 1;
                return f;
            }
            g.misses += 1;
        }
        // Computed outside the lock.
        let f = Arc::new(make());
        let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if g.entries.insert(key, (*r, Arc::clone(&f))).is_none() {
            g.order.push_back(key);
        }
        while g.entries.len() > g.capacity {
            match g.order.pop_front() {
                Some(old) => {
                    g.entries.remove(&old);
                }
                None => break,
            }
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(seq: u64, x: f64) -> Record {
        Record {
            origin: 1,
            seq,
            t0: seq as f64,
            t1: seq as f64 + 1.0,
            p0: [x, 20.0],
            p1: [x + 1.0, 20.0],
            counts: 7,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn the_memo_returns_what_it_would_compute_and_stays_bounded() {
        let grid = Grid::new(Point::new(0.0, 0.0), 1.0, 64, 64).expect("grid");
        let perf = Performance::new(10.0).expect("perf");
        let fp = fingerprint(&grid, &perf);
        let cache = FootprintCache::new(2);
        let a = record(0, 20.0);
        let direct = Footprint::compute(&a, &grid, &perf, 32);
        assert!(direct.len() > 300, "a 10 m range covers about 330 cells");
        let first = cache.get_or_insert(fp, &a, || Footprint::compute(&a, &grid, &perf, 32));
        let again = cache.get_or_insert(fp, &a, || unreachable!("held"));
        assert_eq!(*first, direct);
        assert!(Arc::ptr_eq(&first, &again));
        // A different record under the same key is not served the held footprint.
        let mut b = a;
        b.counts = 9;
        let fb = cache.get_or_insert(fp, &b, || Footprint::compute(&b, &grid, &perf, 32));
        assert_ne!(*fb, direct);
        for s in 1..5 {
            let r = record(s, 10.0 + s as f64);
            cache.get_or_insert(fp, &r, || Footprint::compute(&r, &grid, &perf, 32));
        }
        let g = cache.0.lock().expect("lock");
        assert_eq!(g.entries.len(), 2);
        assert_eq!(g.order.len(), 2);
    }
}
