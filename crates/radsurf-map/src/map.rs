//! The shared map: a grow-only set of records and the per-cell statistics derived from them
//! (DESIGN.md "Measurement update").
//!
//! Each record adds, to every cell within sensing range `R` of its segment, with weight
//! `w = f(distance)`, the exposure `w chi ∫ dt / (|q - p(t)|^2 + standoff^2)` and the signed
//! counts `w (k - background dt)`. Both are rounded to fixed point (2^-32 units) and summed
//! in 64-bit integers, so the map is a pure function of the *set* of records: any order, any
//! duplication, same bits. Cells live in 32 x 32 tiles allocated on first touch, so memory
//! follows the area measured, not the region's bounding box.
//!
//! Entropies are cached per cell in fixed point and refreshed lazily for the cells that
//! records touched, which keeps the fraction of the region at target and the mean entropy
//! exact integers sums, updated incrementally.

use crate::footprint::{fingerprint, Fingerprint, Footprint, FootprintCache, SCALE};
use crate::record::{Record, RecordError, RecordKey};
use radsurf_math::grid::Grid;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::{Point, Prior};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap};
use thiserror::Error;

/// Cells per tile side.
pub const TILE: usize = 32;
const TILE_CELLS: usize = TILE * TILE;

/// The map's fixed parameters.
#[derive(Debug, Clone)]
pub struct MapConfig {
    /// The region mapped; only cells whose centre lies in it are kept.
    pub region: ConvexPolygon,
    /// Cell side, metres.
    pub cell_size: f64,
    /// The activity prior.
    pub prior: Prior,
    /// The sensing range's performance function.
    pub performance: Performance,
    /// Target entropy, bits.
    pub target_bits: f64,
}

impl MapConfig {
    /// The cell grid over the region's bounding box, from its lower-left corner.
    pub fn grid(&self) -> Result<Grid, MapError> {
        let h = self.cell_size;
        if !(h.is_finite() && h > 0.0) {
            return Err(MapError::CellSize(h));
        }
        let (lo, hi) = self.region.bounds();
        let nx = ((hi.x - lo.x) / h).ceil().max(1.0) as usize;
        let ny = ((hi.y - lo.y) / h).ceil().max(1.0) as usize;
        Grid::new(lo, h, nx, ny).map_err(|_| MapError::CellSize(h))
    }
}

/// An invalid map configuration.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapError {
    /// The cell size is not a positive finite number.
    #[error("cell size must be finite and > 0, got {0}")]
    CellSize(f64),
    /// The target is not finite.
    #[error("target entropy must be finite, got {0}")]
    Target(f64),
}

/// How one merge went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Merged {
    /// New to this map.
    New,
    /// Already held, identical.
    Duplicate,
    /// A different record with the same key was held; the one with the smaller canonical
    /// bytes is kept (so every robot keeps the same one), and this one won.
    Replaced,
    /// A different record with the same key was held and was kept.
    Conflicting,
}

impl Merged {
    /// How record `r` merges into a set that holds `old` under its key: the rule every map
    /// keeps (of two different records under one key, the smaller canonical bytes stay,
    /// whatever the order they came in).
    pub fn of(old: Option<&Record>, r: &Record) -> Self {
        match old {
            None => Merged::New,
            Some(old) if old.canonical_bytes() == r.canonical_bytes() => Merged::Duplicate,
            Some(old) if r.canonical_bytes() < old.canonical_bytes() => Merged::Replaced,
            Some(_) => Merged::Conflicting,
        }
    }
}

#[derive(Debug, Clone)]
struct Tile {
    /// Σ w chi exposure, fixed point.
    exposure: Box<[i64; TILE_CELLS]>,
    /// Σ w (k - background dt), fixed point, signed.
    counts: Box<[i64; TILE_CELLS]>,
    /// Cached entropy (bits, fixed point) of each cell, valid unless dirty.
    entropy: Box<[i64; TILE_CELLS]>,
    /// Whether each cell's centre is in the region (fixed at creation).
    inside: Box<[bool; TILE_CELLS]>,
    /// Cells changed since their entropy was cached.
    dirty: Vec<u16>,
    /// Bit per cell: whether it is already in `dirty`.
    dirty_bits: Box<[u64; TILE_CELLS / 64]>,
}

/// Summary statistics of the map over the region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapStats {
    /// Cells whose centre lies in the region.
    pub region_cells: u64,
    /// Of those, cells at or below the target entropy.
    pub at_target: u64,
    /// `at_target / region_cells`.
    pub fraction_at_target: f64,
    /// Mean entropy over the region's cells, bits.
    pub mean_entropy_bits: f64,
    /// Records held.
    pub records: usize,
    /// Tiles allocated.
    pub tiles: usize,
}

/// Reads cells of a [`Map`], looking each tile up once while consecutive reads stay in it.
#[derive(Debug)]
pub struct CellCursor<'a> {
    map: &'a Map,
    key: Option<(u32, u32)>,
    tile: Option<&'a Tile>,
}

impl CellCursor<'_> {
    /// Same as [`Map::cell`].
    #[inline]
    pub fn get(&mut self, i: usize, j: usize) -> Option<CellState> {
        if i >= self.map.grid.nx() || j >= self.map.grid.ny() {
            return None;
        }
        let key = ((i / TILE) as u32, (j / TILE) as u32);
        if self.key != Some(key) {
            self.key = Some(key);
            self.tile = self.map.tiles.get(&key);
        }
        self.map.cell_in(self.tile, i, j)
    }
}

/// One cell's statistics and layers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellState {
    /// Exposure `lambda` (seconds per square metre times efficiency).
    pub exposure: f64,
    /// Signed attributed counts `n`; the posterior uses `max(0, n)`.
    pub counts: f64,
    /// Entropy, bits.
    pub entropy_bits: f64,
}

/// The shared map.
#[derive(Debug, Clone)]
pub struct Map {
    /// Fixed parameters.
    config: MapConfig,
    /// The cell grid (its origin is the region's lower-left corner, snapped to cells).
    grid: Grid,
    /// The grow-only record set.
    records: BTreeMap<RecordKey, Record>,
    /// Allocated tiles by tile coordinate.
    tiles: HashMap<(u32, u32), Tile>,
    /// Cells in the region.
    region_cells: u64,
    /// Region cells at or below target (refreshed cells only; untouched cells are at the prior).
    at_target: u64,
    /// Σ entropy over region cells, fixed point (untouched cells count at the prior's).
    entropy_sum: i128,
    /// The prior's entropy in fixed point.
    prior_entropy_q: i64,
    /// Target entropy in fixed point.
    target_q: i64,
    /// Whether untouched cells (at the prior) are at target.
    prior_at_target: bool,
    /// Order-independent sum of record hashes (4 x 64-bit lanes, wrapping).
    digest_acc: [u64; 4],
    /// Per origin, the contiguous prefix of sequence numbers held, kept as records arrive.
    prefix: BTreeMap<u32, u64>,
    /// Cells changed since their entropy was last computed (the sum of the tiles' `dirty`),
    /// which bounds how many cells a refresh could bring to target.
    dirty_cells: u64,
    /// What footprints depend on besides the record (grid and sensing range).
    fingerprint: Fingerprint,
    /// Footprints shared with other maps of this process, if any.
    footprints: Option<FootprintCache>,
    /// Whether the records' footprints go into the cells' statistics (the cell model's). A
    /// map without them ([`Map::records_only`]) is the record set alone: a joint robot's,
    /// whose map is its tracker, and whose cells nothing reads.
    cells: bool,
}

/// What refreshing some cells changed in the region statistics.
#[derive(Debug, Default, Clone, Copy)]
struct Refreshed {
    /// Cells refreshed.
    cells: u64,
    /// Change in the number of cells at target.
    at_target: i64,
    /// Change in the sum of entropies, fixed point.
    entropy_sum: i128,
}

impl Refreshed {
    fn add(&mut self, o: Refreshed) {
        self.cells += o.cells;
        self.at_target += o.at_target;
        self.entropy_sum += o.entropy_sum;
    }
}

/// Recomputes the entropy of a tile's touched cells.
fn refresh_cells(t: &mut Tile, prior: &Prior, target_q: i64) -> Refreshed {
    let mut d = Refreshed {
        cells: t.dirty.len() as u64,
        ..Refreshed::default()
    };
    for k in t.dirty.drain(..) {
        let k = k as usize;
        t.dirty_bits[k / 64] &= !(1 << (k % 64));
        let lambda = t.exposure[k] as f64 / SCALE;
        let c = (t.counts[k] as f64 / SCALE).max(0.0);
        let h = quantize_bits(prior.entropy_bits_unchecked(c, lambda.max(0.0)));
        let old = t.entropy[k];
        d.at_target += i64::from(h <= target_q) - i64::from(old <= target_q);
        d.entropy_sum += i128::from(h) - i128::from(old);
        t.entropy[k] = h;
    }
    d
}

fn quantize_bits(h: f64) -> i64 {
    (h * SCALE).round() as i64
}

/// SHA-256 of a record's canonical bytes.
pub fn record_hash(r: &Record) -> [u8; 32] {
    Sha256::digest(r.canonical_bytes()).into()
}

impl Map {
    /// An empty map.
    pub fn new(config: MapConfig) -> Result<Self, MapError> {
        let grid = config.grid()?;
        if !config.target_bits.is_finite() {
            return Err(MapError::Target(config.target_bits));
        }
        let mut region_cells = 0u64;
        grid.for_each_span(&config.region, None, |_, cols| {
            region_cells += cols.len() as u64
        });
        let prior_h = config.prior.max_entropy_bits();
        let prior_entropy_q = quantize_bits(prior_h);
        let target_q = quantize_bits(config.target_bits);
        let prior_at_target = prior_entropy_q <= target_q;
        Ok(Self {
            grid,
            records: BTreeMap::new(),
            tiles: HashMap::new(),
            region_cells,
            at_target: if prior_at_target { region_cells } else { 0 },
            entropy_sum: i128::from(prior_entropy_q) * i128::from(region_cells),
            prior_entropy_q,
            target_q,
            prior_at_target,
            digest_acc: [0; 4],
            prefix: BTreeMap::new(),
            dirty_cells: 0,
            fingerprint: fingerprint(&grid, &config.performance),
            footprints: None,
            cells: true,
            config,
        })
    }

    /// An empty map of the records alone: merges, digests and ranges as [`Map::new`]'s, but
    /// no record reaches the cells' statistics, which read as never measured (every cell at
    /// the prior). For a robot on the joint model, whose map of the ground is its tracker:
    /// the footprints were a twentieth of a daemon's CPU.
    pub fn records_only(config: MapConfig) -> Result<Self, MapError> {
        Ok(Self {
            cells: false,
            ..Self::new(config)?
        })
    }

    /// Whether the records reach the cells' statistics (not a [`Map::records_only`] map).
    pub fn keeps_cells(&self) -> bool {
        self.cells
    }

    /// The configuration.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// The cell grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The records held, in key order.
    pub fn records(&self) -> impl Iterator<Item = &Record> {
        self.records.values()
    }

    /// Number of records held.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// Whether no record is held.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// Whether the record with this key is held.
    pub fn contains(&self, key: RecordKey) -> bool {
        self.records.contains_key(&key)
    }

    /// The record with this key.
    pub fn get(&self, key: RecordKey) -> Option<&Record> {
        self.records.get(&key)
    }

    /// Records of `origin` with sequence numbers in `[from, to)`, in order.
    pub fn range(&self, origin: u32, from: u64, to: u64) -> impl Iterator<Item = &Record> {
        self.records
            .range((origin, from)..(origin, to.max(from)))
            .map(|(_, r)| r)
    }

    /// Per origin, the length of the contiguous prefix of sequence numbers held (all of
    /// `0..v` are held): the version vector peers compare.
    pub fn version_vector(&self) -> BTreeMap<u32, u64> {
        self.prefix.clone()
    }

    /// The contiguous prefix held of `origin` (see [`Map::version_vector`]).
    pub fn prefix(&self, origin: u32) -> u64 {
        self.prefix.get(&origin).copied().unwrap_or(0)
    }

    /// Per origin, how many records are held and the highest sequence number.
    pub fn holdings(&self) -> BTreeMap<u32, (u64, u64)> {
        let mut h: BTreeMap<u32, (u64, u64)> = BTreeMap::new();
        for &(o, s) in self.records.keys() {
            let e = h.entry(o).or_insert((0, 0));
            e.0 += 1;
            e.1 = e.1.max(s);
        }
        h
    }

    /// Sequence numbers of `origin` below `upto` that are not held, as half-open ranges.
    pub fn missing(&self, origin: u32, upto: u64) -> Vec<(u64, u64)> {
        let mut out = Vec::new();
        // Everything below the contiguous prefix is held: look only above it.
        let mut next = self.prefix(origin).min(upto);
        for &(_, s) in self
            .records
            .range((origin, next)..(origin, upto))
            .map(|(k, _)| k)
        {
            if s > next {
                out.push((next, s));
            }
            next = s + 1;
        }
        if next < upto {
            out.push((next, upto));
        }
        out
    }

    /// Merges one record. Invalid records are refused and change nothing.
    pub fn merge(&mut self, r: &Record) -> Result<Merged, RecordError> {
        r.validate()?;
        let old = self.records.get(&r.key()).copied();
        match Merged::of(old.as_ref(), r) {
            Merged::New => {}
            Merged::Replaced => {
                // Integer sums make taking the old one back exact.
                let old = old.expect("a replaced record was held");
                self.apply(&old, -1);
                self.digest_add(&old, false);
                self.apply(r, 1);
                self.digest_add(r, true);
                self.records.insert(r.key(), *r);
                return Ok(Merged::Replaced);
            }
            m => return Ok(m),
        }
        self.apply(r, 1);
        self.digest_add(r, true);
        self.records.insert(r.key(), *r);
        let p = self.prefix.entry(r.origin).or_insert(0);
        while self.records.contains_key(&(r.origin, *p)) {
            *p += 1;
        }
        Ok(Merged::New)
    }

    /// Merges many records; returns how many were new (or replaced) and the refused ones.
    pub fn merge_all<'a>(
        &mut self,
        rs: impl IntoIterator<Item = &'a Record>,
    ) -> (usize, Vec<RecordError>) {
        let mut added = 0;
        let mut errors = Vec::new();
        for r in rs {
            match self.merge(r) {
                Ok(Merged::New | Merged::Replaced) => added += 1,
                Ok(_) => {}
                Err(e) => errors.push(e),
            }
        }
        (added, errors)
    }

    fn digest_add(&mut self, r: &Record, add: bool) {
        let h = record_hash(r);
        for (i, lane) in self.digest_acc.iter_mut().enumerate() {
            let v = u64::from_le_bytes(h[8 * i..8 * i + 8].try_into().expect("8 bytes"));
            *lane = if add {
                lane.wrapping_add(v)
            } else {
                lane.wrapping_sub(v)
            };
        }
    }

    /// The map digest: a hash of the set of records held, independent of the order they
    /// came in. Two maps with equal digests hold the same records, hence the same bits.
    pub fn digest(&self) -> [u8; 32] {
        let mut h = Sha256::new();
        for lane in self.digest_acc {
            h.update(lane.to_le_bytes());
        }
        h.update((self.records.len() as u64).to_le_bytes());
        h.finalize().into()
    }

    /// The digest as 16 hex digits (its first 8 bytes), for people.
    pub fn digest_short(&self) -> String {
        self.digest()[..8]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    /// A hash of the per-cell statistics themselves (tiles in order), for checking that equal
    /// record sets really give equal maps.
    pub fn cells_digest(&self) -> [u8; 32] {
        let mut keys: Vec<_> = self.tiles.keys().copied().collect();
        keys.sort_unstable();
        let mut h = Sha256::new();
        for k in keys {
            let t = &self.tiles[&k];
            h.update(k.0.to_le_bytes());
            h.update(k.1.to_le_bytes());
            for i in 0..TILE_CELLS {
                h.update(t.exposure[i].to_le_bytes());
                h.update(t.counts[i].to_le_bytes());
            }
        }
        h.finalize().into()
    }

    /// Shares record footprints with the other maps that hold `cache` (same bits, computed
    /// once per record for all of them).
    pub fn share_footprints(&mut self, cache: FootprintCache) {
        self.footprints = Some(cache);
    }

    /// The footprint memo this map shares, if any (to hand on to a map that replaces it).
    pub fn footprint_cache(&self) -> Option<FootprintCache> {
        self.footprints.clone()
    }

    /// A map of the same records over another region and target (a retask), sharing this
    /// map's footprints; the cell size, prior and sensing range stay.
    pub fn rebuilt(&self, region: ConvexPolygon, target_bits: f64) -> Result<Map, MapError> {
        let mut map = Map::new(MapConfig {
            region,
            target_bits,
            ..self.config.clone()
        })?;
        map.cells = self.cells;
        if let Some(cache) = self.footprint_cache() {
            map.share_footprints(cache);
        }
        let records: Vec<Record> = self.records().copied().collect();
        map.merge_all(&records);
        Ok(map)
    }

    /// Adds (`sign = 1`) or removes (`-1`) a record's contribution to the cells.
    fn apply(&mut self, r: &Record, sign: i64) {
        if !self.cells {
            return;
        }
        let (grid, perf) = (self.grid, self.config.performance);
        let make = || Footprint::compute(r, &grid, &perf, TILE);
        match self.footprints.clone() {
            Some(cache) => {
                let f = cache.get_or_insert(self.fingerprint, r, make);
                self.add_footprint(&f, sign);
            }
            None => self.add_footprint(&make(), sign),
        }
    }

    fn add_footprint(&mut self, f: &Footprint, sign: i64) {
        let mut newly_dirty = 0u64;
        for (key, cells) in &f.tiles {
            let t = self.tile_of(key.0, key.1);
            for &(k, de, dn) in cells {
                let k = k as usize;
                if !t.inside[k] {
                    continue;
                }
                t.exposure[k] = t.exposure[k].wrapping_add(de * sign);
                t.counts[k] = t.counts[k].wrapping_add(dn * sign);
                if t.dirty_bits[k / 64] & (1 << (k % 64)) == 0 {
                    t.dirty_bits[k / 64] |= 1 << (k % 64);
                    t.dirty.push(k as u16);
                    newly_dirty += 1;
                }
            }
        }
        self.dirty_cells += newly_dirty;
    }

    fn tile_of(&mut self, tx: u32, ty: u32) -> &mut Tile {
        let grid = self.grid;
        let region = &self.config.region;
        let prior_q = self.prior_entropy_q;
        self.tiles.entry((tx, ty)).or_insert_with(|| {
            let mut inside = Box::new([false; TILE_CELLS]);
            for cj in 0..TILE {
                for ci in 0..TILE {
                    let (i, j) = (tx as usize * TILE + ci, ty as usize * TILE + cj);
                    if i < grid.nx() && j < grid.ny() {
                        inside[cj * TILE + ci] = region.contains(grid.center(i, j));
                    }
                }
            }
            Tile {
                exposure: Box::new([0; TILE_CELLS]),
                counts: Box::new([0; TILE_CELLS]),
                entropy: Box::new([prior_q; TILE_CELLS]),
                inside,
                dirty: Vec::new(),
                dirty_bits: Box::new([0; TILE_CELLS / 64]),
            }
        })
    }

    /// Recomputes the entropy of every cell touched since the last refresh and updates the
    /// region statistics. Cheap when little changed; called by every query below.
    pub fn refresh(&mut self) {
        if self.dirty_cells == 0 {
            return;
        }
        let (prior, target_q) = (self.config.prior, self.target_q);
        let mut d = Refreshed::default();
        for t in self.tiles.values_mut() {
            d.add(refresh_cells(t, &prior, target_q));
        }
        self.apply_refreshed(d);
    }

    /// Recomputes the entropy of the touched cells of the tiles that overlap a window of
    /// cells, leaving the rest for later (a robot needs the entropies around itself every
    /// tick, those of records heard from afar only when it looks there).
    pub fn refresh_window(&mut self, cols: std::ops::Range<usize>, rows: std::ops::Range<usize>) {
        if self.dirty_cells == 0 || cols.is_empty() || rows.is_empty() {
            return;
        }
        let (prior, target_q) = (self.config.prior, self.target_q);
        let mut d = Refreshed::default();
        for ty in rows.start / TILE..=(rows.end - 1) / TILE {
            for tx in cols.start / TILE..=(cols.end - 1) / TILE {
                if let Some(t) = self.tiles.get_mut(&(tx as u32, ty as u32)) {
                    d.add(refresh_cells(t, &prior, target_q));
                }
            }
        }
        self.apply_refreshed(d);
    }

    fn apply_refreshed(&mut self, d: Refreshed) {
        self.dirty_cells -= d.cells;
        self.at_target = (self.at_target as i64 + d.at_target) as u64;
        self.entropy_sum += d.entropy_sum;
    }

    /// Region statistics as of the last refresh: cells changed since then count with their
    /// old entropy. For reports that may lag a little; [`Map::stats`] is exact.
    pub fn stats_as_refreshed(&self) -> MapStats {
        let n = self.region_cells.max(1);
        MapStats {
            region_cells: self.region_cells,
            at_target: self.at_target,
            fraction_at_target: self.at_target as f64 / n as f64,
            mean_entropy_bits: self.entropy_sum as f64 / SCALE / n as f64,
            records: self.records.len(),
            tiles: self.tiles.len(),
        }
    }

    /// Region statistics (refreshing first).
    pub fn stats(&mut self) -> MapStats {
        self.refresh();
        self.stats_as_refreshed()
    }

    /// Whether every cell of the region is at or below the target. Refreshes only when the
    /// cells changed since the last refresh could complete the region.
    pub fn complete(&mut self) -> bool {
        // At most the changed cells can join those at target.
        if self.at_target + self.dirty_cells < self.region_cells {
            return false;
        }
        let s = self.stats();
        s.at_target == s.region_cells
    }

    /// The state of cell `(i, j)`: `None` outside the region; the prior's for an untouched
    /// cell. Call [`Map::refresh`] first for up-to-date entropies.
    pub fn cell(&self, i: usize, j: usize) -> Option<CellState> {
        if i >= self.grid.nx() || j >= self.grid.ny() {
            return None;
        }
        let (tx, ty) = ((i / TILE) as u32, (j / TILE) as u32);
        self.cell_in(self.tiles.get(&(tx, ty)), i, j)
    }

    /// A reader of cells that remembers the last tile it looked up: scans of neighbouring
    /// cells (a row, a window) look each tile up once, not once per cell.
    pub fn cursor(&self) -> CellCursor<'_> {
        CellCursor {
            map: self,
            key: None,
            tile: None,
        }
    }

    fn cell_in(&self, tile: Option<&Tile>, i: usize, j: usize) -> Option<CellState> {
        let k = (j % TILE) * TILE + (i % TILE);
        match tile {
            Some(t) => {
                if !t.inside[k] {
                    return None;
                }
                Some(CellState {
                    exposure: t.exposure[k] as f64 / SCALE,
                    counts: t.counts[k] as f64 / SCALE,
                    entropy_bits: t.entropy[k] as f64 / SCALE,
                })
            }
            None => self
                .config
                .region
                .contains(self.grid.center(i, j))
                .then_some(CellState {
                    exposure: 0.0,
                    counts: 0.0,
                    entropy_bits: self.prior_entropy_q as f64 / SCALE,
                }),
        }
    }

    /// The information density `phi = weight * max(0, h - target)` over a window of cells,
    /// row-major, `0` outside the region; `weight(q)` is the operator's focus weight.
    pub fn density(
        &mut self,
        cols: std::ops::Range<usize>,
        rows: std::ops::Range<usize>,
        weight: impl Fn(Point) -> f64,
    ) -> Vec<f64> {
        self.refresh_window(cols.clone(), rows.clone());
        let target = self.config.target_bits;
        let mut out = Vec::with_capacity(cols.len() * rows.len());
        let mut cells = self.cursor();
        for j in rows {
            for i in cols.clone() {
                let v = match cells.get(i, j) {
                    Some(c) => (c.entropy_bits - target).max(0.0) * weight(self.grid.center(i, j)),
                    None => 0.0,
                };
                out.push(v);
            }
        }
        out
    }

    /// Bytes of memory held by tiles (the part that grows with the area measured).
    pub fn tile_bytes(&self) -> usize {
        self.tiles.len() * (TILE_CELLS * (8 + 8 + 8 + 1) + TILE_CELLS / 8)
    }

    /// Whether the untouched cells (at the prior) count as at target.
    pub fn prior_at_target(&self) -> bool {
        self.prior_at_target
    }
}
