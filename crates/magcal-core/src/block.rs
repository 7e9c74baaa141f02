//! Samples in blocks of 256, one array per axis: the layout the passes over the samples work
//! in. Four samples of an axis are one vector register, so the power sums and the quality
//! figures run as vector code, and the validity checks (finite, repeated) are vector code too.
//!
//! The kernels that read blocks are compiled for the baseline CPU and, through `multiversion`,
//! for AVX2 and AVX-512, chosen once at run time (with `std`). They never fuse a multiply and an
//! add, so every version gives the same bits.

use crate::executor::Samples;

/// Samples of a block.
pub(crate) const LEN: usize = 256;

/// Up to [`LEN`] samples, in their order, one array per axis.
#[derive(Clone)]
pub(crate) struct Block {
    len: usize,
    pub x: [f64; LEN],
    pub y: [f64; LEN],
    pub z: [f64; LEN],
}

impl Block {
    pub fn new() -> Self {
        Self { len: 0, x: [0.0; LEN], y: [0.0; LEN], z: [0.0; LEN] }
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Sample `i` (`i < len()`).
    #[inline]
    pub fn get(&self, i: usize) -> [f64; 3] {
        [self.x[i], self.y[i], self.z[i]]
    }

    /// Replaces the contents by the next (up to) [`LEN`] samples; returns how many were read.
    #[inline]
    pub fn fill(&mut self, samples: &mut impl Source) -> usize {
        samples.fill_block(self)
    }

    /// Index of the first sample with a NaN or infinite component.
    pub fn first_non_finite(&self) -> Option<usize> {
        // One vector test over the block (an and of comparisons), then a search only if it fails.
        let n = self.len;
        let all_finite = |a: &[f64; LEN]| a[..n].iter().fold(true, |ok, v| ok & v.is_finite());
        if all_finite(&self.x) & all_finite(&self.y) & all_finite(&self.z) {
            return None;
        }
        (0..n).find(|&i| !crate::math::is_finite3(self.get(i)))
    }

    /// Appends a sample (the block must not be full); true when the block is now full.
    #[inline]
    pub fn push(&mut self, s: [f64; 3]) -> bool {
        (self.x[self.len], self.y[self.len], self.z[self.len]) = (s[0], s[1], s[2]);
        self.len += 1;
        self.len == LEN
    }

    /// Keeps the first `n` samples.
    pub fn truncate(&mut self, n: usize) {
        self.len = self.len.min(n);
    }

    /// Number of samples equal to the one before them (`previous` before the first).
    pub fn repeats(&self, previous: Option<[f64; 3]>) -> usize {
        let n = self.len;
        let first = (n > 0 && previous == Some(self.get(0))) as usize;
        let same = |a: &[f64; LEN], i: usize| a[i] == a[i - 1];
        first + (1..n).map(|i| (same(&self.x, i) & same(&self.y, i) & same(&self.z, i)) as usize).sum::<usize>()
    }

    /// Drops every sample equal to the one before it in the input (`previous` before the first).
    pub fn remove_repeats(&mut self, mut previous: Option<[f64; 3]>) {
        let mut kept = 0;
        for i in 0..self.len {
            let s = self.get(i);
            if previous != Some(s) {
                (self.x[kept], self.y[kept], self.z[kept]) = (s[0], s[1], s[2]);
                kept += 1;
            }
            previous = Some(s);
        }
        self.len = kept;
    }

    /// The calibrated samples h_c = M (h − b) into `out` and their norms into `norms`, in
    /// `Calibration::apply`'s arithmetic; inlined into the vector kernels that call it.
    #[inline(always)]
    pub fn calibrate_into(&self, m: &[[f64; 3]; 3], b: [f64; 3], out: &mut Block, norms: &mut [f64; LEN]) {
        let n = self.len;
        let (x, y, z) = (&self.x[..n], &self.y[..n], &self.z[..n]);
        let (cx, cy, cz) = (&mut out.x[..n], &mut out.y[..n], &mut out.z[..n]);
        for i in 0..n {
            let d = [x[i] - b[0], y[i] - b[1], z[i] - b[2]];
            cx[i] = m[0][0] * d[0] + m[0][1] * d[1] + m[0][2] * d[2];
            cy[i] = m[1][0] * d[0] + m[1][1] * d[1] + m[1][2] * d[2];
            cz[i] = m[2][0] * d[0] + m[2][1] * d[1] + m[2][2] * d[2];
            norms[i] = crate::math::sqrt(cx[i] * cx[i] + cy[i] * cy[i] + cz[i] * cz[i]);
        }
        out.len = n;
    }

    /// Four samples of one axis, from sample `4 q`.
    #[inline(always)]
    pub fn quad(axis: &[f64; LEN], q: usize) -> [f64; 4] {
        core::array::from_fn(|l| axis[4 * q + l])
    }
}

/// Where a pass takes its blocks from: an iterator, or a range of random-access samples.
pub(crate) trait Source {
    /// Replaces `block`'s contents by the next (up to) [`LEN`] samples; returns how many.
    fn fill_block(&mut self, block: &mut Block) -> usize;
}

impl<I: Iterator<Item = [f64; 3]>> Source for I {
    #[inline]
    fn fill_block(&mut self, block: &mut Block) -> usize {
        let mut n = 0;
        for s in self.take(LEN) {
            (block.x[n], block.y[n], block.z[n]) = (s[0], s[1], s[2]);
            n += 1;
        }
        block.len = n;
        n
    }
}

/// Samples `start..end` of random-access input, read a block at a time
/// ([`Samples::get_into`], a straight copy for a slice).
pub(crate) struct Indexed<'a, S: ?Sized> {
    samples: &'a S,
    next: usize,
    end: usize,
}

impl<'a, S: Samples + ?Sized> Indexed<'a, S> {
    pub fn new(samples: &'a S, start: usize, end: usize) -> Self {
        Self { samples, next: start, end }
    }
}

impl<S: Samples + ?Sized> Source for Indexed<'_, S> {
    #[inline]
    fn fill_block(&mut self, block: &mut Block) -> usize {
        let n = (self.end - self.next).min(LEN);
        self.samples.get_into(self.next, [&mut block.x[..n], &mut block.y[..n], &mut block.z[..n]]);
        self.next += n;
        block.len = n;
        n
    }
}
