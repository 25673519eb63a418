//! Work split over the machine's cores with the result in input order: the same bits as a
//! sequential map, whatever the thread count.

/// `items.iter().map(f).collect()`, the items split into contiguous runs, one a thread (at
/// most the available parallelism, and no more than the items ask for: `min_per_thread`
/// each at least).
pub(crate) fn map<T: Sync, R: Send>(
    items: &[T],
    min_per_thread: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let threads = cores.min(items.len() / min_per_thread.max(1)).max(1);
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let run = items.len().div_ceil(threads);
    let f = &f;
    std::thread::scope(|scope| {
        let mut parts = items.chunks(run);
        // This thread takes the first run while the others take theirs.
        let first = parts.next().unwrap_or(&[]);
        let handles: Vec<_> = parts
            .map(|part| scope.spawn(move || part.iter().map(f).collect::<Vec<R>>()))
            .collect();
        let mut out: Vec<R> = first.iter().map(f).collect();
        for h in handles {
            out.extend(
                h.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
            );
        }
        out
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_results_are_in_input_order_for_any_split() {
        for n in [0usize, 1, 2, 3, 7, 64, 101] {
            let items: Vec<u64> = (0..n as u64).collect();
            for min in [1usize, 2, 5, 1000] {
                let got = super::map(&items, min, |&x| x * x + 1);
                let want: Vec<u64> = items.iter().map(|&x| x * x + 1).collect();
                assert_eq!(got, want, "n {n} min {min}");
            }
        }
    }
}
