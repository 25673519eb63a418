//! The tracker's model matrix by cell, grown a record at a time.
//!
//! Each cell's column (`(record, A_rj)` in arrival order) lives in fixed chunks taken from
//! slabs that never move. A column held in a growing `Vec` is copied whenever it doubles and
//! holds a quarter of its capacity empty on average: with every record adding an entry to
//! about three thousand columns, those copies were a fifth of a daemon's CPU and the slack
//! about 20 MB of its memory. Here a push writes one entry in place, and a cell's empty tail
//! is less than one chunk.

use crate::joint::Column;

/// Entries per chunk (512 bytes).
const CHUNK: usize = 64;
/// Chunks per slab (512 KiB).
const SLAB_CHUNKS: usize = 1024;

/// One entry: the record's index and its exposure to the cell (`f32`: the model's own
/// accuracy is coarser).
type Entry = (u32, f32);

/// Every cell's column.
#[derive(Debug, Clone)]
pub(super) struct Columns {
    /// The storage: slabs of [`SLAB_CHUNKS`] chunks of [`CHUNK`] entries. A slab is never
    /// reallocated, so growing a column never copies it.
    slabs: Vec<Box<[Entry]>>,
    /// Chunks given back by [`Columns::retain`], handed out again before new ones.
    free: Vec<u32>,
    /// Chunks ever taken from the slabs (the next new chunk's id).
    next: u32,
    /// Per cell: its chunks, in order.
    chunks: Vec<Vec<u32>>,
    /// Per cell: how many entries its column holds.
    len: Vec<u32>,
    /// Per cell: its last chunk (where a push writes; beside its neighbours' in memory,
    /// unlike the chunk lists, so that a record's pushes over a row of cells read it in
    /// sequence).
    tail: Vec<u32>,
}

impl Columns {
    /// `cells` empty columns.
    pub(super) fn new(cells: usize) -> Self {
        Self {
            slabs: Vec::new(),
            free: Vec::new(),
            next: 0,
            chunks: vec![Vec::new(); cells],
            len: vec![0; cells],
            tail: vec![0; cells],
        }
    }

    /// Entries in cell `g`'s column.
    #[inline]
    pub(super) fn len(&self, g: usize) -> usize {
        self.len[g] as usize
    }

    /// Whether cell `g`'s column is empty.
    #[inline]
    pub(super) fn is_empty(&self, g: usize) -> bool {
        self.len[g] == 0
    }

    /// Entries in every column.
    pub(super) fn nonzeros(&self) -> usize {
        self.len.iter().map(|&n| n as usize).sum()
    }

    /// The entries of chunk `id`.
    #[inline]
    fn chunk(&self, id: u32) -> &[Entry] {
        let id = id as usize;
        let at = (id % SLAB_CHUNKS) * CHUNK;
        &self.slabs[id / SLAB_CHUNKS][at..at + CHUNK]
    }

    /// The entries of chunk `id`, to write.
    #[inline]
    fn chunk_mut(&mut self, id: u32) -> &mut [Entry] {
        let id = id as usize;
        let at = (id % SLAB_CHUNKS) * CHUNK;
        &mut self.slabs[id / SLAB_CHUNKS][at..at + CHUNK]
    }

    /// A chunk no column holds.
    fn take_chunk(&mut self) -> u32 {
        if let Some(id) = self.free.pop() {
            return id;
        }
        let id = self.next;
        if id as usize == self.slabs.len() * SLAB_CHUNKS {
            self.slabs
                .push(vec![(0, 0.0); SLAB_CHUNKS * CHUNK].into_boxed_slice());
        }
        self.next += 1;
        id
    }

    /// Appends `(r, v)` to cell `g`'s column.
    #[inline]
    pub(super) fn push(&mut self, g: usize, r: u32, v: f32) {
        let n = self.len[g] as usize;
        if n % CHUNK == 0 {
            let id = self.take_chunk();
            self.chunks[g].push(id);
            self.tail[g] = id;
        }
        let id = self.tail[g];
        self.chunk_mut(id)[n % CHUNK] = (r, v);
        self.len[g] += 1;
    }

    /// Cell `g`'s column, to read.
    #[inline]
    pub(super) fn col(&self, g: usize) -> Col<'_> {
        Col { cols: self, g }
    }

    /// Keeps the entries of cell `g`'s column whose record `keep` accepts, in their order;
    /// returns how many went.
    pub(super) fn retain(&mut self, g: usize, mut keep: impl FnMut(u32) -> bool) -> usize {
        let n = self.len[g] as usize;
        let mut w = 0;
        for i in 0..n {
            let e = self.chunk(self.chunks[g][i / CHUNK])[i % CHUNK];
            if keep(e.0) {
                if w != i {
                    let id = self.chunks[g][w / CHUNK];
                    self.chunk_mut(id)[w % CHUNK] = e;
                }
                w += 1;
            }
        }
        let freed = self.chunks[g].split_off(w.div_ceil(CHUNK));
        self.free.extend(freed);
        self.tail[g] = self.chunks[g].last().copied().unwrap_or(0);
        self.len[g] = w as u32;
        n - w
    }
}

/// One cell's column, read in order.
#[derive(Debug, Clone, Copy)]
pub(super) struct Col<'a> {
    /// The columns.
    cols: &'a Columns,
    /// The cell.
    g: usize,
}

impl<'a> Col<'a> {
    /// The column's entries, chunk by chunk.
    #[inline]
    pub(super) fn slices(self) -> impl Iterator<Item = &'a [Entry]> {
        let n = self.cols.len[self.g] as usize;
        let cols = self.cols;
        cols.chunks[self.g]
            .iter()
            .enumerate()
            .map(move |(c, &id)| &cols.chunk(id)[..(n - c * CHUNK).min(CHUNK)])
    }

    /// The column's entries.
    #[inline]
    pub(super) fn iter(self) -> impl Iterator<Item = Entry> + 'a {
        self.slices().flat_map(|s| s.iter().copied())
    }

    /// The column's exposure, the sum of its entries, in order.
    pub(super) fn sum(self) -> f64 {
        self.iter().map(|(_, v)| f64::from(v)).sum()
    }
}

impl Column for Col<'_> {
    #[inline]
    fn each(self, mut f: impl FnMut(usize, f64)) {
        for s in self.slices() {
            for &(r, v) in s {
                f(r as usize, f64::from(v));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Pushes and retains on a few columns read back as plain vectors doing the same.
        #[test]
        fn columns_match_vectors(
            ops in proptest::collection::vec((0usize..4, 0u32..1000, any::<bool>()), 0..2000),
        ) {
            let mut cols = Columns::new(4);
            let mut plain: Vec<Vec<Entry>> = vec![Vec::new(); 4];
            for (i, &(g, r, retain)) in ops.iter().enumerate() {
                if retain {
                    let gone = cols.retain(g, |r2| r2 % 3 != r % 3);
                    let before = plain[g].len();
                    plain[g].retain(|e| e.0 % 3 != r % 3);
                    prop_assert_eq!(gone, before - plain[g].len());
                } else {
                    let v = i as f32 * 0.5;
                    cols.push(g, r, v);
                    plain[g].push((r, v));
                }
            }
            for (g, p) in plain.iter().enumerate() {
                prop_assert_eq!(cols.len(g), p.len());
                prop_assert_eq!(cols.is_empty(g), p.is_empty());
                let got: Vec<Entry> = cols.col(g).iter().collect();
                prop_assert_eq!(&got, p);
                let mut each = Vec::new();
                cols.col(g).each(|r, v| each.push((r as u32, v as f32)));
                prop_assert_eq!(&each, p);
            }
            prop_assert_eq!(cols.nonzeros(), plain.iter().map(Vec::len).sum::<usize>());
        }
    }

    #[test]
    fn a_column_longer_than_a_slab_reads_back_in_order() {
        let mut cols = Columns::new(2);
        let n = SLAB_CHUNKS * CHUNK + 3 * CHUNK + 5;
        for r in 0..n as u32 {
            cols.push((r % 2) as usize, r, r as f32);
        }
        let odd: Vec<u32> = cols.col(1).iter().map(|e| e.0).collect();
        assert_eq!(
            odd,
            (0..n as u32).filter(|r| r % 2 == 1).collect::<Vec<_>>()
        );
        assert_eq!(cols.retain(0, |r| r >= 10), 5);
        assert_eq!(cols.col(0).iter().next(), Some((10, 10.0)));
        assert_eq!(cols.len(0) + cols.len(1), n - 5);
    }
}
