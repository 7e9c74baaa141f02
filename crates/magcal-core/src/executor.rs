//! How the passes over the samples run: samples read by index, cut into chunks of 65,536, the
//! chunks run on every core (with `std`) and their results merged in chunk order.
//!
//! Because every pass merges the same chunks in the same order, serial runs (an iterator,
//! no_std) and threaded runs give the same bits.

/// Samples read by index: slices, and in the Python bindings strided numpy arrays without a copy.
pub trait Samples: Sync {
    /// Number of samples.
    fn len(&self) -> usize;
    /// Sample `i` (`i < len()`).
    fn get(&self, i: usize) -> [f64; 3];
    /// True when there is none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Samples `start..start + n` into one array per axis (`n` the arrays' length, all three
    /// the same): [`get`](Self::get) of each, unless the samples can be read faster together.
    fn get_into(&self, start: usize, [x, y, z]: [&mut [f64]; 3]) {
        for (i, ((x, y), z)) in x.iter_mut().zip(y.iter_mut()).zip(z.iter_mut()).enumerate() {
            [*x, *y, *z] = self.get(start + i);
        }
    }
}

impl Samples for [[f64; 3]] {
    fn len(&self) -> usize {
        <[[f64; 3]]>::len(self)
    }
    fn get(&self, i: usize) -> [f64; 3] {
        self[i]
    }
    fn get_into(&self, start: usize, [x, y, z]: [&mut [f64]; 3]) {
        let rows = &self[start..start + x.len()];
        for (((h, x), y), z) in rows.iter().zip(x.iter_mut()).zip(y.iter_mut()).zip(z.iter_mut()) {
            [*x, *y, *z] = *h;
        }
    }
}

/// Samples per chunk.
pub(crate) const CHUNK: usize = 1 << 16;

/// Runs `work(start, end)` on every chunk of `0..n` and hands the results to `merge` in chunk
/// order. With `std` the chunks run on all cores, each thread taking the next chunk not yet
/// taken (a core slowed by other work does fewer chunks instead of holding up the rest);
/// without it they run one after the other, each merged as soon as it is done.
pub(crate) fn in_chunks<T: Send>(n: usize, work: impl Fn(usize, usize) -> T + Sync, mut merge: impl FnMut(T)) {
    let chunks = n.div_ceil(CHUNK);
    let run = |c: usize| work(c * CHUNK, ((c + 1) * CHUNK).min(n));
    #[cfg(feature = "std")]
    {
        let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).min(chunks);
        if threads > 1 {
            return on_threads(chunks, threads, &run).into_iter().for_each(merge);
        }
    }
    (0..chunks).map(run).for_each(&mut merge);
}

/// The results of `run(0..chunks)` on `threads` threads, in chunk order.
#[cfg(feature = "std")]
fn on_threads<T: Send>(chunks: usize, threads: usize, run: &(impl Fn(usize) -> T + Sync)) -> Vec<T> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::vec::Vec;
    let next = AtomicUsize::new(0);
    let take = || core::iter::from_fn(|| Some(next.fetch_add(1, Ordering::Relaxed)).filter(|&c| c < chunks));
    let mut out: Vec<Option<T>> = (0..chunks).map(|_| None).collect();
    std::thread::scope(|scope| {
        let take = &take;
        let helpers: Vec<_> =
            (1..threads).map(|_| scope.spawn(move || take().map(|c| (c, run(c))).collect::<Vec<_>>())).collect();
        let mine: Vec<_> = take().map(|c| (c, run(c))).collect();
        for (c, r) in helpers.into_iter().flat_map(|h| h.join().expect("a calibration worker panicked")).chain(mine) {
            out[c] = Some(r);
        }
    });
    out.into_iter().map(|r| r.expect("every chunk ran")).collect()
}

/// Cuts an iterator into chunks of [`CHUNK`] and hands each, with the index of its first
/// sample, to `f`: the serial form of [`in_chunks`] for samples that cannot be read by index.
pub(crate) fn each_chunk<I: Iterator<Item = [f64; 3]>>(samples: I, mut f: impl FnMut(ChunkIter<'_, I>, usize)) {
    let mut rest = samples.peekable();
    let mut start = 0;
    while rest.peek().is_some() {
        f(rest.by_ref().take(CHUNK), start);
        start += CHUNK;
    }
}

/// One chunk of an iterator (see [`each_chunk`]).
pub(crate) type ChunkIter<'a, I> = core::iter::Take<&'a mut core::iter::Peekable<I>>;

/// A pass's sums over one chunk of the samples, merged with the next chunk's in order.
pub trait Accumulate: Send {
    /// Adds sample `h`, number `index` in the input.
    fn push(&mut self, index: usize, h: [f64; 3]);
    /// Adds the samples of a block, one array per axis, the first number `start` in the input,
    /// except those `outliers` marks: the same as pushing them one by one, without the walk.
    fn push_block(&mut self, start: usize, xyz: [&[f64]; 3], outliers: Option<&[bool]>) {
        for i in 0..xyz[0].len() {
            if !outliers.is_some_and(|o| o[i]) {
                self.push(start + i, [xyz[0][i], xyz[1][i], xyz[2][i]]);
            }
        }
    }
    /// Adds the sums of the chunk after this one.
    fn merge(&mut self, next: Self);
}

/// How a pass visits the samples a calibration was fitted on (outliers left out, with their
/// indices in the input): in the chunks of this module, merged in order, so that a
/// serial walk and one on all cores give the same bits.
pub trait Visit {
    /// The merged sums of every chunk, each begun by `start`.
    fn visit<A: Accumulate>(&self, start: &(impl Fn() -> A + Sync)) -> A;
}

/// A [`Visit`] of an iterator, walked once per pass (serially).
pub struct Serial<F>(pub F);

impl<F: Fn() -> I, I: Iterator<Item = (usize, [f64; 3])>> Visit for Serial<F> {
    fn visit<A: Accumulate>(&self, start: &(impl Fn() -> A + Sync)) -> A {
        let (mut total, mut part, mut chunk) = (start(), start(), 0);
        for (i, h) in (self.0)() {
            // The chunks a threaded walk would make: merged whenever a sample starts a new one.
            while i / CHUNK > chunk {
                total.merge(core::mem::replace(&mut part, start()));
                chunk += 1;
            }
            part.push(i, h);
        }
        total.merge(part);
        total
    }
}

/// A [`Visit`] of random-access samples, chunk by chunk: `kept(start, end)` yields the samples
/// of `start..end` kept, with their indices in the input. With `std` on all cores.
pub struct Chunked<K> {
    /// Number of samples in the input.
    pub len: usize,
    /// The kept samples of a range of the input.
    pub kept: K,
}

impl<K: Fn(usize, usize) -> I + Sync, I: Iterator<Item = (usize, [f64; 3])>> Visit for Chunked<K> {
    fn visit<A: Accumulate>(&self, start: &(impl Fn() -> A + Sync)) -> A {
        visit_chunks(self.len, start, |s, e, a| (self.kept)(s, e).for_each(|(i, h)| a.push(i, h)))
    }
}

/// The sums of `len` samples by chunks, `add(start, end, sums)` adding the kept samples of
/// `start..end` to a chunk's sums, merged in order (with `std` on all cores): the merges of
/// [`Serial`]'s walk, so the same bits.
pub(crate) fn visit_chunks<A: Accumulate>(
    len: usize,
    start: &(impl Fn() -> A + Sync),
    add: impl Fn(usize, usize, &mut A) + Sync,
) -> A {
    let mut total = start();
    let mut chunk = 0;
    let work = |s: usize, e: usize| {
        let mut a = start();
        add(s, e, &mut a);
        (s / CHUNK, a)
    };
    in_chunks(len, work, |(c, a)| {
        // As the serial walk does: one merge per chunk up to this one, empty ones included.
        while chunk < c {
            total.merge(start());
            chunk += 1;
        }
        total.merge(a);
        chunk = c + 1;
    });
    total
}
