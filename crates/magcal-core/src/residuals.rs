//! The radial residuals of many samples at once: the block kernels that the refinement's steps
//! and the prediction's passes share.
//!
//! A pass gathers the samples it visits into [`Lanes`] of up to [`LANES`], one array per axis,
//! and evaluates each block as vector code: the radial residual e = |d| (1 − 1/|U d|), d = h − c
//! (see [`crate::refine`]), its gradient in the nine parameters, and the sums of the normal
//! equations. Every kernel adds its lanes in a fixed order, so the bits do not depend on how
//! the samples were split among the cores.

use nalgebra::Matrix3;

use crate::executor::Accumulate;
use crate::math;

/// Samples gathered for a block kernel: up to [`LANES`] at a time, one array per axis.
pub(crate) const LANES: usize = 256;

/// Up to [`LANES`] samples and their indices.
pub(crate) struct Lanes {
    pub(crate) len: usize,
    pub(crate) index: [usize; LANES],
    pub(crate) xyz: [[f64; LANES]; 3],
}

impl Lanes {
    pub(crate) fn new() -> Self {
        Self { len: 0, index: [0; LANES], xyz: [[0.0; LANES]; 3] }
    }
    /// Adds a sample; true when the block is full.
    pub(crate) fn push(&mut self, index: usize, h: [f64; 3]) -> bool {
        let l = self.len;
        self.index[l] = index;
        for k in 0..3 {
            self.xyz[k][l] = h[k];
        }
        self.len += 1;
        self.len == LANES
    }

    /// Adds the samples of a block from its sample `from` on (those `outliers` does not mark,
    /// numbered from `start`) until the lanes are full; returns where it stopped.
    fn take(&mut self, start: usize, xyz: [&[f64]; 3], outliers: Option<&[bool]>, from: usize) -> usize {
        let end = xyz[0].len();
        match outliers {
            None => {
                let (l, k) = (self.len, (LANES - self.len).min(end - from));
                for (lane, axis) in self.xyz.iter_mut().zip(xyz) {
                    lane[l..l + k].copy_from_slice(&axis[from..from + k]);
                }
                for (j, index) in self.index[l..l + k].iter_mut().enumerate() {
                    *index = start + from + j;
                }
                self.len += k;
                from + k
            }
            Some(out) => {
                let mut i = from;
                while i < end && self.len < LANES {
                    if !out[i] {
                        self.push(start + i, [xyz[0][i], xyz[1][i], xyz[2][i]]);
                    }
                    i += 1;
                }
                i
            }
        }
    }
}

/// [`Accumulate::push_block`] for a pass that gathers samples into [`Lanes`] and `flush`es them
/// when full.
pub(crate) fn push_block_into<A>(
    a: &mut A,
    lanes: impl Fn(&mut A) -> &mut Lanes,
    flush: impl Fn(&mut A),
    start: usize,
    xyz: [&[f64]; 3],
    outliers: Option<&[bool]>,
) {
    let mut i = 0;
    while i < xyz[0].len() {
        i = lanes(a).take(start, xyz, outliers, i);
        if lanes(a).len == LANES {
            flush(a);
        }
    }
}

/// What [`residual_block`] gives for a block of samples, lane by lane: kept by a pass between
/// its blocks (so that it is not cleared for each).
pub(crate) struct Residuals {
    pub(crate) r: [f64; LANES],
    pub(crate) j: [[f64; LANES]; 9],
    pub(crate) dist: [f64; LANES],
    /// y = U (h − c) and ρ = |y|: the sample's direction in the calibrated frame.
    pub(crate) y: [[f64; LANES]; 3],
    pub(crate) rho: [f64; LANES],
}

impl Residuals {
    pub(crate) fn new() -> Self {
        Self { r: [0.0; LANES], j: [[0.0; LANES]; 9], dist: [0.0; LANES], y: [[0.0; LANES]; 3], rho: [0.0; LANES] }
    }
}

/// The radial residuals (`refine::radial_residual`, with reciprocals of ρ and |d| multiplied
/// instead of divided by: a third faster here than sharing its divisions) of the first `n`
/// samples of `x` and their gradients and distances from the centre, and y and ρ, lane by lane
/// so that it runs as vector code; a sample at the centre gets r = 0, a zero gradient and
/// distance 0 (it carries no information).
pub(crate) fn residual_block(u: &[f64; 6], c: [f64; 3], x: &[[f64; LANES]; 3], n: usize, out: &mut Residuals) {
    let Residuals { r, j, dist, y, rho } = out;
    residual_lanes(u, c, x, n, r, j, dist, y, rho);
}

#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
// The kernel's arrays one by one: a vector loop over lanes wants each its own slice.
#[allow(clippy::too_many_arguments)]
fn residual_lanes(
    u: &[f64; 6],
    c: [f64; 3],
    x: &[[f64; LANES]; 3],
    n: usize,
    r: &mut [f64; LANES],
    j: &mut [[f64; LANES]; 9],
    dist: &mut [f64; LANES],
    y_out: &mut [[f64; LANES]; 3],
    rho_out: &mut [f64; LANES],
) {
    let [u00, u01, u02, u11, u12, u22] = *u;
    for l in 0..n.min(LANES) {
        let (d, y, rho, len) = geometry(u, c, x, l);
        for k in 0..3 {
            y_out[k][l] = y[k];
        }
        rho_out[l] = rho;
        let ok = rho > 0.0 && len > 0.0;
        let (ir, il) = if ok { (1.0 / rho, 1.0 / len) } else { (0.0, 0.0) };
        let w = [y[0] * ir, y[1] * ir, y[2] * ir];
        let nn = [d[0] * il, d[1] * il, d[2] * il];
        let (g, f) = (len * ir * ir, 1.0 - ir);
        let utw = [u00 * w[0], u01 * w[0] + u11 * w[1], u02 * w[0] + u12 * w[1] + u22 * w[2]];
        r[l] = if ok { len - len * ir } else { 0.0 };
        dist[l] = if ok { len } else { 0.0 };
        let jl = radial_gradient(d, w, nn, g, f, utw);
        for a in 0..9 {
            j[a][l] = if ok { jl[a] } else { 0.0 };
        }
    }
}

/// The radial residual's gradient in the nine parameters (U's six entries, then c) from
/// d = h − c, w = U d/ρ, n = d/|d|, g = |d|/ρ², f = 1 − 1/ρ and Uᵀw: ∂e/∂U_jk = g w_j d_k
/// (j ≤ k), ∂e/∂c = −(f n + g Uᵀw). Shared by the scalar `refine::radial_residual` and the
/// lane kernel, each forming its inputs in its own arithmetic.
#[inline(always)]
pub(crate) fn radial_gradient(d: [f64; 3], w: [f64; 3], n: [f64; 3], g: f64, f: f64, utw: [f64; 3]) -> [f64; 9] {
    [
        g * w[0] * d[0],
        g * w[0] * d[1],
        g * w[0] * d[2],
        g * w[1] * d[1],
        g * w[1] * d[2],
        g * w[2] * d[2],
        -(f * n[0] + g * utw[0]),
        -(f * n[1] + g * utw[1]),
        -(f * n[2] + g * utw[2]),
    ]
}

/// Lane `l`'s d = h − c, y = U d, ρ = |y| and |d|: what both residual kernels start from.
#[inline(always)]
fn geometry(u: &[f64; 6], c: [f64; 3], x: &[[f64; LANES]; 3], l: usize) -> ([f64; 3], [f64; 3], f64, f64) {
    let [u00, u01, u02, u11, u12, u22] = *u;
    let d = [x[0][l] - c[0], x[1][l] - c[1], x[2][l] - c[2]];
    let y = [u00 * d[0] + u01 * d[1] + u02 * d[2], u11 * d[1] + u12 * d[2], u22 * d[2]];
    let rho = math::sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
    let len = math::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    (d, y, rho, len)
}

/// [`residual_lanes`]' radial residuals alone, in its arithmetic (so the same bits): what the
/// linearisation check's costs need.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
pub(crate) fn radial_lanes(u: &[f64; 6], c: [f64; 3], x: &[[f64; LANES]; 3], n: usize, r: &mut [f64; LANES]) {
    for l in 0..n.min(LANES) {
        let (_, _, rho, len) = geometry(u, c, x, l);
        let ok = rho > 0.0 && len > 0.0;
        let ir = if ok { 1.0 / rho } else { 0.0 };
        r[l] = if ok { len - len * ir } else { 0.0 };
    }
}

/// Σ a_l b_l over the first `n` lanes, in four interleaved partial sums (vector code), the last
/// `n mod 4` lanes added after in order.
#[inline(always)]
pub(crate) fn dot(a: &[f64; LANES], b: &[f64; LANES], n: usize) -> f64 {
    let n = n.min(LANES);
    let (a, b) = (a[..n].chunks_exact(4), b[..n].chunks_exact(4));
    let (a_tail, b_tail) = (a.remainder(), b.remainder());
    let mut s = [0.0f64; 4];
    // Four lanes at a time as one array: one vector multiply and add each (written lane by
    // lane, the compiler splits it into pairs and shuffles them).
    for (a, b) in a.zip(b) {
        let (a, b): (&[f64; 4], &[f64; 4]) = (a.try_into().expect("4 lanes"), b.try_into().expect("4 lanes"));
        s = [s[0] + a[0] * b[0], s[1] + a[1] * b[1], s[2] + a[2] * b[2], s[3] + a[3] * b[3]];
    }
    let mut tail = 0.0;
    for (a, b) in a_tail.iter().zip(b_tail) {
        tail += a * b;
    }
    ((s[0] + s[1]) + (s[2] + s[3])) + tail
}

/// Adds a block's JᵀJ (upper triangle), Jᵀr and rᵀr.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
pub(crate) fn normal_block(
    j: &[[f64; LANES]; 9],
    r: &[f64; LANES],
    n: usize,
    jtj: &mut [[f64; 9]; 9],
    jtr: &mut [f64; 9],
    rss: &mut f64,
) {
    for a in 0..9 {
        jtr[a] += dot(&j[a], r, n);
        for b in a..9 {
            jtj[a][b] += dot(&j[a], &j[b], n);
        }
    }
    *rss += dot(r, r, n);
}

/// U's upper triangle as the kernel takes it.
pub(crate) fn triangle(u: &Matrix3<f64>) -> [f64; 6] {
    [u[(0, 0)], u[(0, 1)], u[(0, 2)], u[(1, 1)], u[(1, 2)], u[(2, 2)]]
}

/// Pass 1: the cost, JᵀJ, Jᵀr, the count and the largest distance from the centre.
pub(crate) struct Normal {
    pub(crate) u: [f64; 6],
    pub(crate) c: [f64; 3],
    pub(crate) lanes: Lanes,
    /// The last block's residuals.
    pub(crate) scratch: Residuals,
    pub(crate) jtj: [[f64; 9]; 9],
    pub(crate) jtr: [f64; 9],
    pub(crate) rss: f64,
    pub(crate) n: usize,
    pub(crate) extent: f64,
}

impl Normal {
    pub(crate) fn new(u: &Matrix3<f64>, c: [f64; 3]) -> Self {
        Self {
            u: triangle(u),
            c,
            lanes: Lanes::new(),
            scratch: Residuals::new(),
            jtj: [[0.0; 9]; 9],
            jtr: [0.0; 9],
            rss: 0.0,
            n: 0,
            extent: 0.0,
        }
    }

    pub(crate) fn flush(&mut self) {
        self.add_lanes();
        self.lanes.len = 0;
    }

    /// Adds the gathered samples, leaving them and their residuals (`scratch`) in place for a
    /// pass that needs more of them.
    pub(crate) fn add_lanes(&mut self) {
        let n = self.lanes.len;
        if n == 0 {
            return;
        }
        let out = &mut self.scratch;
        residual_block(&self.u, self.c, &self.lanes.xyz, n, out);
        normal_block(&out.j, &out.r, n, &mut self.jtj, &mut self.jtr, &mut self.rss);
        for &d in &out.dist[..n] {
            if d > 0.0 {
                self.n += 1;
                self.extent = self.extent.max(d);
            }
        }
    }

    /// Adds the sums of the chunk after this one (flushed).
    pub(crate) fn add_sums(&mut self, next: &Self) {
        for a in 0..9 {
            self.jtr[a] += next.jtr[a];
            for b in a..9 {
                self.jtj[a][b] += next.jtj[a][b];
            }
        }
        self.rss += next.rss;
        self.n += next.n;
        self.extent = self.extent.max(next.extent);
    }
}

impl Accumulate for Normal {
    fn push(&mut self, index: usize, h: [f64; 3]) {
        if self.lanes.push(index, h) {
            self.flush();
        }
    }
    fn push_block(&mut self, start: usize, xyz: [&[f64]; 3], outliers: Option<&[bool]>) {
        push_block_into(self, |a| &mut a.lanes, Self::flush, start, xyz, outliers);
    }
    fn merge(&mut self, mut next: Self) {
        next.flush();
        self.add_sums(&next);
    }
}
