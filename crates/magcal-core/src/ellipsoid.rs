//! The ellipsoid that raw readings of a constant field lie on, fitted from streamed samples.
//!
//! # How the fit works
//! An [`EllipsoidAccumulator`] keeps the 35 power sums Σ y₁ᵃ y₂ᵇ y₃ᶜ (a + b + c ≤ 4) of the
//! samples taken relative to the first sample, y = x − x₀. That is all the algebraic fit needs,
//! in fixed memory, whatever the number of samples. Since x₀ lies on the data shell, |y| is at
//! most the shell's diameter, so readings far from the origin (offsets of 100 field radii, or
//! 50,000 nT fields) never put their raw fourth powers into the sums.
//!
//! To fit, the sums are moved exactly (binomial expansion) to the data mean and scaled by the
//! RMS spread, giving the moments of z = (x − mean) / spread, which are of order one. The
//! quadric zᵀQz + 2pᵀz + r = 0 is the unit vector v of its 10 coefficients that minimises
//! vᵀSv, S being the 10×10 scatter of the monomials (z₁², z₂², z₃², z₁z₂, z₁z₃, z₂z₃, z₁, z₂,
//! z₃, 1): its eigenvector of smallest eigenvalue. Unlike the 9-parameter "Dv = 1" form this
//! also holds when the origin lies inside the data shell. The `diagonal` and `offset` kinds
//! restrict v to axis-aligned ellipsoids and spheres.
//!
//! With an allocator the eigen-solve runs on faer; without one on nalgebra's fixed-size types.
//! Both are tested to agree.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::block::{self, Block};
use crate::choice::FitKind;
use crate::error::{Degeneracy, Error};
use crate::math;

/// A solver for the eigenvector of a symmetric 10×10 matrix with the smallest eigenvalue.
type SmallestEigenvector = fn(&[[f64; 10]; 10]) -> Result<[f64; 10], Error>;

/// The solid { x : (x − c)ᵀ A (x − c) = 1 }, A symmetric positive definite, in sample units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipsoid {
    /// Centre c: the hard-iron offset.
    pub center: [f64; 3],
    /// Shape matrix A (units⁻²), symmetric, row-major.
    pub shape: [[f64; 3]; 3],
}

impl Ellipsoid {
    /// Semi-axis lengths, ascending (sample units).
    pub fn radii(&self) -> [f64; 3] {
        let eig = SymmetricEigen::new(mat3(self.shape)).eigenvalues;
        let mut r = [1.0 / math::sqrt(eig[0]), 1.0 / math::sqrt(eig[1]), 1.0 / math::sqrt(eig[2])];
        r.sort_unstable_by(f64::total_cmp);
        r
    }

    /// Geometric mean of the semi-axes, det(A)^(−1/6): the radius of the sphere of equal volume.
    /// A is scaled to unit trace first: det(A) itself goes as radius⁻⁶ and falls into the
    /// subnormal range, losing digits, for radii beyond about 1e51 (or overflows below 1e-51).
    pub fn mean_radius(&self) -> f64 {
        let a = mat3(self.shape);
        let t = a.trace() / 3.0;
        1.0 / math::sqrt(t * math::cbrt((a / t).determinant()))
    }
}

// ---------------------------------------------------------------------------------------------
// Power sums

/// The RMS spread of samples (their units) the fit takes: its fourth powers, summed over up to
/// 10⁹ samples, stay normal f64 numbers with room to spare (1e±280 against 1e±308), so
/// the fit gives the same digits in any units inside this range (a test scales a log by 1e±60).
pub const SPREAD_RANGE: [f64; 2] = [1e-70, 1e70];

/// Number of monomials y₁ᵃ y₂ᵇ y₃ᶜ with a + b + c ≤ 4.
const MOMENTS: usize = 35;

/// Position of the monomial (a, b, c) in the power-sum array; `u8::MAX` where a + b + c > 4.
const INDEX: [[[u8; 5]; 5]; 5] = {
    let mut t = [[[u8::MAX; 5]; 5]; 5];
    let mut k = 0u8;
    let mut a = 0;
    while a < 5 {
        let mut b = 0;
        while a + b < 5 {
            let mut c = 0;
            while a + b + c < 5 {
                t[a][b][c] = k;
                k += 1;
                c += 1;
            }
            b += 1;
        }
        a += 1;
    }
    t
};

/// Exponents of each power sum, in `INDEX` order.
const EXPONENTS: [[u8; 3]; MOMENTS] = {
    let mut e = [[0u8; 3]; MOMENTS];
    let mut a = 0;
    while a < 5 {
        let mut b = 0;
        while a + b < 5 {
            let mut c = 0;
            while a + b + c < 5 {
                e[INDEX[a][b][c] as usize] = [a as u8, b as u8, c as u8];
                c += 1;
            }
            b += 1;
        }
        a += 1;
    }
    e
};

const BINOMIAL: [[f64; 5]; 5] = [
    [1.0, 0.0, 0.0, 0.0, 0.0],
    [1.0, 1.0, 0.0, 0.0, 0.0],
    [1.0, 2.0, 1.0, 0.0, 0.0],
    [1.0, 3.0, 3.0, 1.0, 0.0],
    [1.0, 4.0, 6.0, 4.0, 1.0],
];

#[inline]
fn idx(a: u8, b: u8, c: u8) -> usize {
    INDEX[a as usize][b as usize][c as usize] as usize
}

/// Power sums of y about a new origin: y' = y + d. Exact up to rounding.
fn shift(m: &[f64; MOMENTS], d: [f64; 3]) -> [f64; MOMENTS] {
    let pow = |x: f64| [1.0, x, x * x, x * x * x, x * x * x * x];
    let (p0, p1, p2) = (pow(d[0]), pow(d[1]), pow(d[2]));
    let mut out = [0.0; MOMENTS];
    for (k, &[a, b, c]) in EXPONENTS.iter().enumerate() {
        let mut s = 0.0;
        for i in 0..=a {
            for j in 0..=b {
                for l in 0..=c {
                    s += BINOMIAL[a as usize][i as usize]
                        * BINOMIAL[b as usize][j as usize]
                        * BINOMIAL[c as usize][l as usize]
                        * p0[(a - i) as usize]
                        * p1[(b - j) as usize]
                        * p2[(c - l) as usize]
                        * m[idx(i, j, l)];
                }
            }
        }
        out[k] = s;
    }
    out
}

/// Streaming accumulator of everything the algebraic ellipsoid fit needs.
///
/// Fixed memory (about 300 bytes), no allocation, any number of samples, any units.
/// Two accumulators [`merge`](Self::merge) into the accumulator of both sample sets.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidAccumulator {
    /// Origin of the power sums: the first sample pushed.
    origin: [f64; 3],
    count: usize,
    sums: [f64; MOMENTS],
}

impl Default for EllipsoidAccumulator {
    fn default() -> Self {
        Self::new()
    }
}

/// Moments of the normalised samples z = (x − mean) / scale, divided by the sample count.
#[derive(Debug, Clone, Copy)]
struct Normalised {
    mean: [f64; 3],
    scale: f64,
    moments: [f64; MOMENTS],
}

/// The 10 monomials of the quadric, as exponents: z₁², z₂², z₃², z₁z₂, z₁z₃, z₂z₃, z₁, z₂, z₃, 1.
const QUADRIC_TERMS: [[u8; 3]; 10] =
    [[2, 0, 0], [0, 2, 0], [0, 0, 2], [1, 1, 0], [1, 0, 1], [0, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]];

/// 1, v, v², v³, v⁴ of four lanes (v³ = v²·v, v⁴ = v²·v², as `push` computes them).
#[inline(always)]
fn powers(v: [f64; 4]) -> [[f64; 4]; 5] {
    let v2: [f64; 4] = core::array::from_fn(|l| v[l] * v[l]);
    [[1.0; 4], v, v2, core::array::from_fn(|l| v2[l] * v[l]), core::array::from_fn(|l| v2[l] * v2[l])]
}

/// Adds the power sums of the first `quads` groups of four samples of `b`, relative to `o`, to
/// `lanes`. In groups of at most nine sums, so that each group's accumulators stay in
/// registers through the block (all 35 at once would spill to memory). Not inlined: inlined,
/// the compiler kept all groups' accumulators live through the caller and spilled them. Every
/// (k, a, b, c) of `EXPONENTS` is spelt out, so all indices are constants; `quads` is capped at
/// the block's length so that the loops carry no bounds checks.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn add_power_sums(lanes: &mut [[f64; 4]; MOMENTS], b: &Block, quads: usize, o: [f64; 3]) {
    let quad = |axis: &[f64; block::LEN], k: usize, q: usize| -> [f64; 4] {
        let v = Block::quad(axis, q);
        core::array::from_fn(|l| v[l] - o[k])
    };
    macro_rules! group {
        ($(($k:literal, $a:literal, $b:literal, $c:literal)),* $(,)?) => {{
            let ks = [$($k),*];
            let mut acc = ks.map(|k: usize| lanes[k]);
            for q in 0..quads.min(block::LEN / 4) {
                let (p0, p1, p2) = (powers(quad(&b.x, 0, q)), powers(quad(&b.y, 1, q)), powers(quad(&b.z, 2, q)));
                let terms = [$(core::array::from_fn::<f64, 4, _>(|l| p0[$a][l] * p1[$b][l] * p2[$c][l])),*];
                for (a, t) in acc.iter_mut().zip(terms.iter()) {
                    for l in 0..4 {
                        a[l] += t[l];
                    }
                }
            }
            for (&k, a) in ks.iter().zip(acc.iter()) {
                lanes[k] = *a;
            }
        }};
    }
    group!(
        (0, 0, 0, 0),
        (1, 0, 0, 1),
        (2, 0, 0, 2),
        (5, 0, 1, 0),
        (6, 0, 1, 1),
        (9, 0, 2, 0),
        (15, 1, 0, 0),
        (16, 1, 0, 1),
        (19, 1, 1, 0)
    );
    group!((25, 2, 0, 0), (3, 0, 0, 3), (7, 0, 1, 2), (10, 0, 2, 1), (12, 0, 3, 0));
    group!((17, 1, 0, 2), (20, 1, 1, 1), (22, 1, 2, 0), (26, 2, 0, 1), (28, 2, 1, 0), (31, 3, 0, 0));
    group!((4, 0, 0, 4), (8, 0, 1, 3), (11, 0, 2, 2), (13, 0, 3, 1), (14, 0, 4, 0), (18, 1, 0, 3), (21, 1, 1, 2));
    group!(
        (23, 1, 2, 1),
        (24, 1, 3, 0),
        (27, 2, 0, 2),
        (29, 2, 1, 1),
        (30, 2, 2, 0),
        (32, 3, 0, 1),
        (33, 3, 1, 0),
        (34, 4, 0, 0)
    );
}

/// A point cloud thinner than this fraction of its extent (in any direction) is planar.
pub const FLATNESS_LIMIT: f64 = 1e-2;

/// The streaming accumulator in single precision, for microcontrollers whose FPU is f32 only (a
/// Cortex-M4F emulates every f64 operation in software). As in [`EllipsoidAccumulator`], the
/// samples are taken relative to the first one. Each sample's power terms go into a short block
/// of plain f32 sums (`F32_BLOCK` samples), and each block into a compensated total: the exact
/// rounding error of that addition (Knuth's TwoSum) is carried in a second f32, so the total
/// keeps about twice f32's precision over any number of samples, while the block's and the
/// products' own roundings, unbiased, average out. The fit runs once, in f64, on
/// [`to_f64`](Self::to_f64). `tests/firmware.rs` checks it against the f64 accumulator on the
/// real logs and the simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidAccumulatorF32 {
    origin: [f32; 3],
    count: usize,
    sums: [f32; MOMENTS],
    carries: [f32; MOMENTS],
    block: [f32; MOMENTS],
}

/// Samples summed plainly in f32 before a block joins the compensated total: the compensation's
/// cost is paid once per block, and a block is short enough that its own rounding stays at the
/// level of the products'.
pub const F32_BLOCK: usize = 8;

impl Default for EllipsoidAccumulatorF32 {
    fn default() -> Self {
        Self::new()
    }
}

impl EllipsoidAccumulatorF32 {
    /// An empty accumulator.
    pub const fn new() -> Self {
        Self { origin: [0.0; 3], count: 0, sums: [0.0; MOMENTS], carries: [0.0; MOMENTS], block: [0.0; MOMENTS] }
    }

    /// Number of samples pushed.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Adds one sample (in the sensor's units). A non-finite sample is refused and leaves the
    /// accumulator unchanged.
    pub fn push(&mut self, x: [f32; 3]) -> Result<(), Error> {
        if !(x[0].is_finite() && x[1].is_finite() && x[2].is_finite()) {
            return Err(Error::NonFinite { index: self.count });
        }
        if self.count == 0 {
            self.origin = x;
        }
        let y = [x[0] - self.origin[0], x[1] - self.origin[1], x[2] - self.origin[2]];
        let pow = |v: f32| {
            let v2 = v * v;
            [1.0, v, v2, v2 * v, v2 * v2]
        };
        let (p0, p1, p2) = (pow(y[0]), pow(y[1]), pow(y[2]));
        // In `INDEX` order (a, then b, then c), each product built on the one before: 50
        // multiplications, fixed loop bounds the compiler unrolls.
        let mut k = 0;
        for a in 0..5 {
            for b in 0..5 - a {
                let pab = p0[a] * p1[b];
                for c in 0..5 - a - b {
                    self.block[k] += pab * p2[c];
                    k += 1;
                }
            }
        }
        self.count += 1;
        if self.count.is_multiple_of(F32_BLOCK) {
            for ((s, carry), term) in self.sums.iter_mut().zip(self.carries.iter_mut()).zip(self.block.iter_mut()) {
                // TwoSum: t + e = s + term exactly.
                let t = *s + *term;
                let back = t - *s;
                *carry += (*s - (t - back)) + (*term - back);
                *s = t;
                *term = 0.0;
            }
        }
        Ok(())
    }

    /// The same sums in f64 (each total, its carry and the open block), to fit.
    pub fn to_f64(&self) -> EllipsoidAccumulator {
        EllipsoidAccumulator {
            origin: self.origin.map(f64::from),
            count: self.count,
            sums: core::array::from_fn(|k| {
                f64::from(self.sums[k]) + f64::from(self.carries[k]) + f64::from(self.block[k])
            }),
        }
    }
}

impl EllipsoidAccumulator {
    /// An empty accumulator.
    pub const fn new() -> Self {
        Self { origin: [0.0; 3], count: 0, sums: [0.0; MOMENTS] }
    }

    /// Number of samples pushed.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Adds one sample. A non-finite sample is refused and leaves the accumulator unchanged.
    pub fn push(&mut self, x: [f64; 3]) -> Result<(), Error> {
        if !math::is_finite3(x) {
            return Err(Error::NonFinite { index: self.count });
        }
        if self.count == 0 {
            self.origin = x;
        }
        let y = [x[0] - self.origin[0], x[1] - self.origin[1], x[2] - self.origin[2]];
        let pow = |v: f64| {
            let v2 = v * v;
            [1.0, v, v2, v2 * v, v2 * v2]
        };
        let (p0, p1, p2) = (pow(y[0]), pow(y[1]), pow(y[2]));
        // In `INDEX` order, each product (p0[a] p1[b]) p2[c] as the table of exponents would
        // give it, with the loop bounds fixed: unrolled, no table read or bounds check per term.
        let mut k = 0;
        for a in 0..5 {
            for b in 0..5 - a {
                let pab = p0[a] * p1[b];
                for c in 0..5 - a - b {
                    self.sums[k] += pab * p2[c];
                    k += 1;
                }
            }
        }
        self.count += 1;
        Ok(())
    }

    /// Adds every sample of a slice; stops at the first non-finite one and reports its index
    /// in the slice (the samples before it are kept). Vector code, in blocks of 256; the sums
    /// equal pushing one by one up to rounding.
    pub fn extend(&mut self, samples: &[[f64; 3]]) -> Result<(), Error> {
        let mut block = Block::new();
        let mut rest = samples.iter().copied();
        let mut start = 0;
        while block.fill(&mut rest) > 0 {
            if let Err(i) = self.add_block(&block) {
                block.truncate(i);
                let _ = self.add_block(&block);
                return Err(Error::NonFinite { index: start + i });
            }
            start += block.len();
        }
        Ok(())
    }

    /// Adds the samples of a block; if one is not finite, adds none and returns its index.
    ///
    /// Four lanes: lane l sums samples 4j + l of the block, and the lanes are added pairwise at
    /// the end; samples past the last group of four are pushed one by one. Every path (serial,
    /// threaded, any instruction set) keeps this order, so their bits agree.
    pub(crate) fn add_block(&mut self, block: &Block) -> Result<(), usize> {
        let n = block.len();
        if n == 0 {
            return Ok(());
        }
        let origin = if self.count == 0 { block.get(0) } else { self.origin };
        let quads = n / 4;
        let mut lanes = [[0.0f64; 4]; MOMENTS];
        add_power_sums(&mut lanes, block, quads, origin);
        // A NaN or infinity in a sample reaches the sums; only then are the samples searched.
        // Finite samples whose fourth powers overflow are taken (the fit then refuses the sums).
        let tail_finite = (4 * quads..n).all(|i| math::is_finite3(block.get(i)));
        if !(tail_finite && lanes.iter().flatten().all(|s| s.is_finite()))
            && let Some(i) = block.first_non_finite()
        {
            return Err(i);
        }
        self.origin = origin;
        for (s, l) in self.sums.iter_mut().zip(lanes.iter()) {
            *s += (l[0] + l[1]) + (l[2] + l[3]);
        }
        self.count += 4 * quads;
        for i in 4 * quads..n {
            let _ = self.push(block.get(i));
        }
        Ok(())
    }

    /// Adds the samples of `other`, as if they had been pushed here.
    pub fn merge(&mut self, other: &Self) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = other.clone();
            return;
        }
        let d = [other.origin[0] - self.origin[0], other.origin[1] - self.origin[1], other.origin[2] - self.origin[2]];
        let moved = shift(&other.sums, d);
        for (s, m) in self.sums.iter_mut().zip(moved.iter()) {
            *s += m;
        }
        self.count += other.count;
    }

    /// Mean of the samples.
    pub fn mean(&self) -> [f64; 3] {
        let n = self.count.max(1) as f64;
        core::array::from_fn(|k| {
            let e = [(k == 0) as u8, (k == 1) as u8, (k == 2) as u8];
            self.origin[k] + self.sums[idx(e[0], e[1], e[2])] / n
        })
    }

    /// Moves the sums to the mean, checks the cloud is three-dimensional, scales it to unit
    /// RMS spread.
    fn normalise(&self) -> Result<Normalised, Error> {
        let n = self.count as f64;
        if !self.sums.iter().all(|s| s.is_finite()) {
            return Err(Error::OutOfRange { spread: f64::INFINITY, range: SPREAD_RANGE });
        }
        let d = [self.sums[idx(1, 0, 0)] / n, self.sums[idx(0, 1, 0)] / n, self.sums[idx(0, 0, 1)] / n];
        let mut m = shift(&self.sums, [-d[0], -d[1], -d[2]]);
        let mean = [self.origin[0] + d[0], self.origin[1] + d[1], self.origin[2] + d[2]];

        let cov = Matrix3::new(
            m[idx(2, 0, 0)],
            m[idx(1, 1, 0)],
            m[idx(1, 0, 1)],
            m[idx(1, 1, 0)],
            m[idx(0, 2, 0)],
            m[idx(0, 1, 1)],
            m[idx(1, 0, 1)],
            m[idx(0, 1, 1)],
            m[idx(0, 0, 2)],
        ) / n;
        let mut spread = SymmetricEigen::new(cov).eigenvalues;
        spread.as_mut_slice().sort_unstable_by(f64::total_cmp);
        let largest = spread[2].max(0.0);
        let size = math::norm(mean).max(math::sqrt(largest));
        // Samples so small that their squares underflow look still: say what they are.
        // (Their largest component: the norm of such a vector underflows too.)
        let reach = mean.iter().fold(math::sqrt(largest), |m, c| m.max(c.abs()));
        if reach > 0.0 && reach < SPREAD_RANGE[0] {
            return Err(Error::OutOfRange { spread: reach, range: SPREAD_RANGE });
        }
        // Nothing but rounding noise around the mean: the sensor did not move.
        if !(largest > (size * 1e-12) * (size * 1e-12)) {
            return Err(Error::Degenerate { shape: Degeneracy::Stationary, ratio: 0.0, limit: FLATNESS_LIMIT });
        }
        let middle = math::sqrt(spread[1].max(0.0) / largest);
        if middle < FLATNESS_LIMIT {
            return Err(Error::Degenerate { shape: Degeneracy::Line, ratio: middle, limit: FLATNESS_LIMIT });
        }
        let thin = math::sqrt(spread[0].max(0.0) / largest);
        if thin < FLATNESS_LIMIT {
            return Err(Error::Degenerate { shape: Degeneracy::Plane, ratio: thin, limit: FLATNESS_LIMIT });
        }

        let scale = math::sqrt(cov.trace());
        if !(SPREAD_RANGE[0]..=SPREAD_RANGE[1]).contains(&scale) {
            return Err(Error::OutOfRange { spread: scale, range: SPREAD_RANGE });
        }
        let inv = [
            1.0,
            1.0 / scale,
            1.0 / (scale * scale),
            1.0 / (scale * scale * scale),
            1.0 / (scale * scale * scale * scale),
        ];
        for (s, &[a, b, c]) in m.iter_mut().zip(EXPONENTS.iter()) {
            *s *= inv[(a + b + c) as usize] / n;
        }
        Ok(Normalised { mean, scale, moments: m })
    }

    /// Fits an ellipsoid of the given kind.
    pub fn fit(&self, kind: FitKind) -> Result<Ellipsoid, Error> {
        #[cfg(feature = "alloc")]
        let solver = eigen::smallest_faer;
        #[cfg(not(feature = "alloc"))]
        let solver = eigen::smallest_jacobi;
        self.fit_with(kind, solver)
    }

    fn fit_with(&self, kind: FitKind, smallest: SmallestEigenvector) -> Result<Ellipsoid, Error> {
        let need = kind.unknowns();
        if self.count < need {
            return Err(Error::TooFewSamples { got: self.count, need, fit: kind });
        }
        let norm = self.normalise()?;
        let m = &norm.moments;
        let mut scatter = [[0.0; 10]; 10];
        for (i, ti) in QUADRIC_TERMS.iter().enumerate() {
            for (j, tj) in QUADRIC_TERMS.iter().enumerate() {
                scatter[i][j] = m[idx(ti[0] + tj[0], ti[1] + tj[1], ti[2] + tj[2])];
            }
        }
        // The kind's coefficients u map onto the 10 quadric coefficients by v = T u.
        let basis = Basis::of(kind);
        let reduced = basis.reduce(&scatter);
        let u = smallest(&reduced)?;
        let v = basis.expand(&u);
        quadric_to_ellipsoid(&v, &norm)
    }
}

/// The columns of T (v = T u) for a fit kind, as lists of (row, weight).
struct Basis {
    columns: &'static [&'static [usize]],
}

impl Basis {
    fn of(kind: FitKind) -> Self {
        const FULL: [&[usize]; 10] = [&[0], &[1], &[2], &[3], &[4], &[5], &[6], &[7], &[8], &[9]];
        const DIAGONAL: [&[usize]; 7] = [&[0], &[1], &[2], &[6], &[7], &[8], &[9]];
        const SPHERE: [&[usize]; 5] = [&[0, 1, 2], &[6], &[7], &[8], &[9]];
        let columns: &'static [&'static [usize]] = match kind {
            FitKind::Full => &FULL,
            FitKind::Diagonal => &DIAGONAL,
            FitKind::Offset => &SPHERE,
        };
        Self { columns }
    }

    /// Tᵀ S T, padded to 10×10 with a diagonal larger than any of its eigenvalues, so that the
    /// smallest eigenvector of the padded matrix is the reduced problem's, extended by zeros.
    fn reduce(&self, s: &[[f64; 10]; 10]) -> [[f64; 10]; 10] {
        let k = self.columns.len();
        let mut r = [[0.0; 10]; 10];
        for a in 0..k {
            for b in 0..k {
                r[a][b] = self.columns[a].iter().flat_map(|&i| self.columns[b].iter().map(move |&j| s[i][j])).sum();
            }
        }
        let trace: f64 = (0..k).map(|a| r[a][a]).sum();
        for (a, row) in r.iter_mut().enumerate().skip(k) {
            row[a] = 2.0 * trace + 1.0;
        }
        r
    }

    fn expand(&self, u: &[f64; 10]) -> [f64; 10] {
        let mut v = [0.0; 10];
        for (a, col) in self.columns.iter().enumerate() {
            for &i in col.iter() {
                v[i] = u[a];
            }
        }
        v
    }
}

fn mat3(a: [[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| a[i][j])
}

/// Centre and shape of the quadric v (in normalised coordinates), back in sample units.
fn quadric_to_ellipsoid(v: &[f64; 10], norm: &Normalised) -> Result<Ellipsoid, Error> {
    let mut q = Matrix3::new(v[0], v[3] / 2.0, v[4] / 2.0, v[3] / 2.0, v[1], v[5] / 2.0, v[4] / 2.0, v[5] / 2.0, v[2]);
    let mut p = Vector3::new(v[6], v[7], v[8]) / 2.0;
    let mut r = v[9];
    // The eigenvector's sign is arbitrary: make Q's trace positive.
    if q.trace() < 0.0 {
        q = -q;
        p = -p;
        r = -r;
    }
    let eig = SymmetricEigen::new(q).eigenvalues;
    let top = eig.amax();
    let bad = eig.iter().filter(|&&l| !(l > 1e-12 * top)).count() as u8;
    if bad > 0 {
        return Err(Error::NotAnEllipsoid { bad_axes: bad, coverage: None });
    }
    let chol = q.cholesky().ok_or(Error::NotAnEllipsoid { bad_axes: 1, coverage: None })?;
    let zc = -chol.solve(&p);
    // (z − zc)ᵀ Q (z − zc) = pᵀ Q⁻¹ p − r = k
    let k = -p.dot(&zc) - r;
    if !(k > 0.0) {
        // Every axis has the wrong sign against the constant term: an empty (imaginary) ellipsoid.
        return Err(Error::NotAnEllipsoid { bad_axes: 3, coverage: None });
    }
    let s = norm.scale;
    let a = q / (k * s * s);
    let center = core::array::from_fn(|i| norm.mean[i] + s * zc[i]);
    let shape = core::array::from_fn(|i| core::array::from_fn(|j| a[(i, j)]));
    Ok(Ellipsoid { center, shape })
}

/// Smallest eigenvector of a symmetric 10×10 matrix, on each backend.
mod eigen {
    use super::*;

    /// The eigenvector of the smallest eigenvalue, by cyclic Jacobi rotations in place: the
    /// no-allocation path. Its state is the matrix and the rotations (1.6 KB); nalgebra's
    /// decomposition kept several 10×10 copies live, 9.4 KB of stack for the whole fit on a
    /// Cortex-M4F. Jacobi also finds small eigenvalues to high relative accuracy.
    #[cfg_attr(feature = "alloc", allow(dead_code))] // kept in tests for the agreement check
    pub(super) fn smallest_jacobi(s: &[[f64; 10]; 10]) -> Result<[f64; 10], Error> {
        const N: usize = 10;
        let failed = Error::SolverFailed { step: "the 10x10 eigen-decomposition" };
        if !s.iter().flatten().all(|v| v.is_finite()) {
            return Err(failed);
        }
        let mut a = *s;
        let mut v = [[0.0; N]; N];
        for (i, row) in v.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let off = |a: &[[f64; N]; N]| {
            (0..N).flat_map(|i| (i + 1..N).map(move |j| (i, j))).map(|(i, j)| a[i][j] * a[i][j]).sum::<f64>()
        };
        let diagonal = |a: &[[f64; N]; N]| (0..N).map(|i| a[i][i] * a[i][i]).sum::<f64>();
        let mut converged = false;
        // Quadratic convergence: a handful of sweeps; 50 is a bound, not a budget.
        for _ in 0..50 {
            if off(&a) <= (f64::EPSILON * f64::EPSILON) * diagonal(&a) {
                converged = true;
                break;
            }
            for p in 0..N {
                for q in p + 1..N {
                    let apq = a[p][q];
                    if apq == 0.0 {
                        continue;
                    }
                    // The rotation that zeroes a[p][q] (the smaller of the two angles).
                    let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
                    let t = if theta.abs() > 1e150 {
                        0.5 / theta
                    } else {
                        let sign = if theta < 0.0 { -1.0 } else { 1.0 };
                        sign / (theta.abs() + math::sqrt(theta * theta + 1.0))
                    };
                    let c = 1.0 / math::sqrt(t * t + 1.0);
                    let s = t * c;
                    for k in 0..N {
                        let (kp, kq) = (a[k][p], a[k][q]);
                        a[k][p] = c * kp - s * kq;
                        a[k][q] = s * kp + c * kq;
                    }
                    for k in 0..N {
                        let (pk, qk) = (a[p][k], a[q][k]);
                        a[p][k] = c * pk - s * qk;
                        a[q][k] = s * pk + c * qk;
                    }
                    for row in v.iter_mut() {
                        let (kp, kq) = (row[p], row[q]);
                        row[p] = c * kp - s * kq;
                        row[q] = s * kp + c * kq;
                    }
                }
            }
        }
        if !converged {
            return Err(failed);
        }
        let k = (0..N).min_by(|&i, &j| a[i][i].total_cmp(&a[j][j])).ok_or(failed)?;
        Ok(core::array::from_fn(|i| v[i][k]))
    }

    #[cfg(feature = "alloc")]
    pub(super) fn smallest_faer(s: &[[f64; 10]; 10]) -> Result<[f64; 10], Error> {
        let m = faer::Mat::<f64>::from_fn(10, 10, |i, j| s[i][j]);
        let evd = m
            .self_adjoint_eigen(faer::Side::Lower)
            .map_err(|_| Error::SolverFailed { step: "the 10x10 eigen-decomposition" })?;
        // faer sorts eigenvalues ascending.
        let u = evd.U();
        Ok(core::array::from_fn(|i| u[(i, 0)]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on an ellipsoid by a deterministic spiral (no rand in unit tests).
    fn shell(center: [f64; 3], m_inv: [[f64; 3]; 3], n: usize) -> impl Iterator<Item = [f64; 3]> {
        let golden = core::f64::consts::PI * (3.0 - libm::sqrt(5.0));
        (0..n).map(move |i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = libm::sqrt(1.0 - z * z);
            let u = [r * libm::cos(golden * i as f64), r * libm::sin(golden * i as f64), z];
            core::array::from_fn(|a| center[a] + (0..3).map(|b| m_inv[a][b] * u[b]).sum::<f64>())
        })
    }

    const SKEW: [[f64; 3]; 3] = [[1.3, 0.1, -0.05], [0.0, 0.8, 0.2], [0.0, 0.0, 1.1]];

    #[test]
    fn four_at_a_time_equals_one_by_one() {
        let pts: Vec<[f64; 3]> = shell([3.0, -1.0, 2.0], SKEW, 103).collect();
        let mut fast = EllipsoidAccumulator::new();
        fast.extend(&pts).unwrap();
        let mut slow = EllipsoidAccumulator::new();
        pts.iter().for_each(|&x| slow.push(x).unwrap());
        assert_eq!(fast.count, slow.count);
        for (a, b) in fast.sums.iter().zip(slow.sums.iter()) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn vector_kernel_keeps_the_documented_order_to_the_bit() {
        // The order `add_block` documents, written as plain scalar loops: whichever instruction
        // set the kernel was dispatched to on this machine must give exactly these bits.
        let pts: Vec<[f64; 3]> = shell([310.0, -120.0, 45.0], SKEW, 1003).collect();
        let o = pts[0];
        let mut sums = [0.0; MOMENTS];
        for block in pts.chunks(block::LEN) {
            let quads = block.len() / 4;
            let mut lanes = [[0.0f64; 4]; MOMENTS];
            for (i, x) in block.iter().enumerate() {
                let pow = |v: f64| [1.0, v, v * v, v * v * v, (v * v) * (v * v)];
                let (p0, p1, p2) = (pow(x[0] - o[0]), pow(x[1] - o[1]), pow(x[2] - o[2]));
                for (k, &[a, b, c]) in EXPONENTS.iter().enumerate() {
                    let term = p0[a as usize] * p1[b as usize] * p2[c as usize];
                    if i < 4 * quads {
                        lanes[k][i % 4] += term;
                    } else {
                        sums[k] += term; // pushed one by one, after the lanes
                    }
                }
                if i + 1 == 4 * quads || (quads == 0 && i == 0) {
                    for (s, l) in sums.iter_mut().zip(lanes.iter()) {
                        *s += (l[0] + l[1]) + (l[2] + l[3]);
                    }
                }
            }
        }
        let mut fast = EllipsoidAccumulator::new();
        fast.extend(&pts).unwrap();
        assert_eq!(fast.count, pts.len());
        assert_eq!(fast.sums, sums);
    }

    #[test]
    fn index_tables_are_consistent() {
        assert_eq!(EXPONENTS.len(), 35);
        for (k, e) in EXPONENTS.iter().enumerate() {
            assert_eq!(idx(e[0], e[1], e[2]), k);
        }
    }

    #[test]
    fn recovers_the_centre_of_an_exact_ellipsoid() {
        let c = [310.0, -120.0, 45.0];
        let mut acc = EllipsoidAccumulator::new();
        shell(c, SKEW, 500).for_each(|x| acc.push(x).unwrap());
        let e = acc.fit(FitKind::Full).unwrap();
        for i in 0..3 {
            assert!((e.center[i] - c[i]).abs() < 1e-9, "{:?}", e.center);
        }
        // Every point satisfies the fitted equation.
        for x in shell(c, SKEW, 97) {
            let y = Vector3::from_fn(|i, _| x[i] - e.center[i]);
            let q = (y.transpose() * mat3(e.shape) * y)[0];
            assert!((q - 1.0).abs() < 1e-10);
        }
    }

    #[test]
    fn holds_when_the_origin_is_inside_the_shell() {
        // Centred at the origin: the 9-parameter Dv = 1 form is singular here.
        let mut acc = EllipsoidAccumulator::new();
        shell([0.0; 3], SKEW, 400).for_each(|x| acc.push(x).unwrap());
        let e = acc.fit(FitKind::Full).unwrap();
        assert!(e.center.iter().all(|c| c.abs() < 1e-9));
    }

    #[test]
    fn faer_and_jacobi_agree() {
        let mut acc = EllipsoidAccumulator::new();
        shell([3e4, -2e4, 1e4], SKEW, 300).for_each(|x| acc.push([x[0] * 1e3, x[1] * 1e3, x[2] * 1e3]).unwrap());
        // Noise from a deterministic wobble, so the smallest eigenvalue is not zero.
        for i in 0..300 {
            let w = libm::sin(i as f64 * 0.7) * 0.5;
            acc.push([3e7 + 1300.0 + w, -2e7 + w, 1e7 - w]).unwrap();
        }
        for &kind in <FitKind as crate::choice::Choice>::ALL {
            let a = acc.fit_with(kind, eigen::smallest_jacobi).unwrap();
            #[cfg(feature = "alloc")]
            {
                let b = acc.fit_with(kind, eigen::smallest_faer).unwrap();
                for i in 0..3 {
                    assert!((a.center[i] - b.center[i]).abs() <= 1e-9 * 3e7, "{kind}: {:?} {:?}", a.center, b.center);
                    for j in 0..3 {
                        assert!((a.shape[i][j] - b.shape[i][j]).abs() <= 1e-9 * a.shape[i][i].abs());
                    }
                }
            }
        }
    }

    #[test]
    fn refuses_planar_and_stationary_samples() {
        let mut plane = EllipsoidAccumulator::new();
        for i in 0..100 {
            let t = i as f64 * 0.1;
            plane.push([libm::cos(t), libm::sin(t), 0.5]).unwrap();
        }
        assert!(matches!(plane.fit(FitKind::Offset), Err(Error::Degenerate { shape: Degeneracy::Plane, .. })));
        let mut still = EllipsoidAccumulator::new();
        (0..50).for_each(|_| still.push([2.0, 3.0, 4.0]).unwrap());
        assert!(matches!(still.fit(FitKind::Full), Err(Error::Degenerate { shape: Degeneracy::Stationary, .. })));
    }

    #[test]
    fn refuses_too_few_and_non_finite() {
        let mut acc = EllipsoidAccumulator::new();
        shell([0.0; 3], SKEW, 8).for_each(|x| acc.push(x).unwrap());
        assert_eq!(acc.fit(FitKind::Full), Err(Error::TooFewSamples { got: 8, need: 9, fit: FitKind::Full }));
        assert_eq!(acc.push([f64::NAN, 0.0, 0.0]), Err(Error::NonFinite { index: 8 }));
        assert_eq!(acc.count(), 8);
    }

    #[test]
    fn a_hyperboloid_is_not_an_ellipsoid() {
        // x² + y² − z² = 1
        let mut acc = EllipsoidAccumulator::new();
        for i in 0..40 {
            for j in 0..10 {
                let t = i as f64 * 0.157;
                let z = -1.0 + j as f64 * 0.2;
                let r = libm::sqrt(1.0 + z * z);
                acc.push([r * libm::cos(t), r * libm::sin(t), z]).unwrap();
            }
        }
        assert!(matches!(acc.fit(FitKind::Full), Err(Error::NotAnEllipsoid { .. })));
    }
}
