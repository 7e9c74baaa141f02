//! The calibration model h_c = M (h_r − b) and the geometric method that finds it.
//!
//! Conventions, everywhere a number leaves this crate: column vectors; `matrix` is M stored
//! row-major (`matrix[i][j]` multiplies component j of the input to give component i); the
//! offset b is subtracted before M is applied; all quantities are in the units of the samples.

use core::fmt;
use core::str::FromStr;

use nalgebra::{Matrix3, SymmetricEigen};

use crate::block::{self, Block};
use crate::outliers::{self, Rule};
use crate::refine::{self, Refinement};
use crate::ellipsoid::{Ellipsoid, EllipsoidAccumulator, FitKind};
use crate::metrics::{CoverageMap, MagnitudeStats, Metrics};
use crate::{Error, math};

/// How the calibration was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum Method {
    /// The geometric approach: algebraic ellipsoid fit, M and b from the ellipsoid.
    #[default]
    Ellipsoid,
    /// The paper's "AI" approach: a 3 → 3 → 3 → 3 linear network trained by gradient descent
    /// (see [`crate::network`]).
    Network,
    /// The true calibration of a simulated sensor.
    Truth,
}

impl Method {
    /// The name used in the JSON and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Method::Ellipsoid => "ellipsoid",
            Method::Network => "network",
            Method::Truth => "truth",
        }
    }
}

impl FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "ellipsoid" => Ok(Method::Ellipsoid),
            "network" => Ok(Method::Network),
            "truth" => Ok(Method::Truth),
            _ => Err(Error::InvalidOption { name: "method", expected: "ellipsoid, network or truth" }),
        }
    }
}

/// Which of the many matrices M with |M (h − b)| = B on the ellipsoid to return. They differ
/// only by a rotation of the output frame, so all give the same magnitudes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatrixForm {
    /// Upper-triangular M from the Cholesky factor of the ellipsoid's shape matrix. Keeps the
    /// sensor's x axis and the x-y plane. The default.
    #[default]
    Cholesky,
    /// Symmetric M = B A^½ (the paper's M = S⁻¹R′ with the smallest rotation).
    Symmetric,
}

impl MatrixForm {
    /// The name used in the JSON and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            MatrixForm::Cholesky => "cholesky",
            MatrixForm::Symmetric => "symmetric",
        }
    }
}

impl FromStr for MatrixForm {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "cholesky" => Ok(MatrixForm::Cholesky),
            "symmetric" => Ok(MatrixForm::Symmetric),
            _ => Err(Error::InvalidOption { name: "matrix", expected: "cholesky or symmetric" }),
        }
    }
}

/// The radius B of the sphere the calibration maps onto.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FieldReference {
    /// The fitted ellipsoid's geometric-mean radius: keeps the sensor's own average gain
    /// (det M = 1). The default.
    #[default]
    MeanRadius,
    /// The median of the raw norms |h_r| (the paper's choice). Right only when the offset is
    /// small next to the field; a warning says when it is not. Needs `alloc`.
    Median,
    /// A value the user knows (a scalar magnetometer, a geomagnetic model), in sample units.
    Value(f64),
}

impl FieldReference {
    /// The name used in the JSON.
    pub const fn name(self) -> &'static str {
        match self {
            FieldReference::MeanRadius => "mean-radius",
            FieldReference::Median => "median",
            FieldReference::Value(_) => "given",
        }
    }
}

/// Settings of the geometric calibration. `Options::default()` is a full fit with Cholesky M
/// onto the mean radius, no averaging, repeated samples skipped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Ellipsoid kind. Default [`FitKind::Full`].
    pub fit: FitKind,
    /// Form of M. Default [`MatrixForm::Cholesky`].
    pub matrix: MatrixForm,
    /// Reference field B. Default [`FieldReference::MeanRadius`].
    pub field: FieldReference,
    /// Moving-average window in samples applied before fitting; 0 or 1 = off. Default 0.
    /// Longer windows need `alloc`.
    pub window: usize,
    /// Leave out of the fit a sample bit-identical to the one before it (a log written faster
    /// than the sensor updates). Metrics still count every sample. Default true.
    pub skip_repeats: bool,
    /// Coverage (0..=1) below which a warning is raised; `None` = the fit kind's default
    /// ([`min_coverage`]).
    pub min_coverage: Option<f64>,
    /// Leave out of the fit and of the figures samples whose calibrated magnitude lies farther
    /// from the others' than Gaussian noise goes ([`outliers::sigmas`] standard deviations),
    /// refitting until the kept set settles (see [`crate::outliers`]); warned about. Default true.
    pub reject_outliers: bool,
    /// Refine the algebraic ellipsoid to the maximum-likelihood one under radial noise
    /// ([`crate::refine`]): `Auto` (default) when the coverage is below 1 or the cv of |h_c|
    /// exceeds 1/√n (see [`refine::worth_refining`]).
    pub refine: Refinement,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            fit: FitKind::Full,
            matrix: MatrixForm::Cholesky,
            field: FieldReference::MeanRadius,
            window: 0,
            skip_repeats: true,
            min_coverage: None,
            reject_outliers: true,
            refine: Refinement::Auto,
        }
    }
}

impl Options {
    /// Checks every setting; [`calibrate`] calls it first.
    pub fn validate(&self) -> Result<(), Error> {
        if let FieldReference::Value(b) = self.field
            && !(b.is_finite() && b > 0.0)
        {
            return Err(Error::InvalidOption { name: "field", expected: "a finite field magnitude > 0" });
        }
        if let Some(c) = self.min_coverage
            && !(0.0..=1.0).contains(&c)
        {
            return Err(Error::InvalidOption { name: "min_coverage", expected: "a fraction in 0..=1" });
        }
        #[cfg(not(feature = "alloc"))]
        {
            if self.window > 1 {
                return Err(Error::InvalidOption { name: "window", expected: "0 without alloc (use filter::MovingAverage)" });
            }
            if self.field == FieldReference::Median {
                return Err(Error::InvalidOption { name: "field", expected: "not median without alloc" });
            }
        }
        Ok(())
    }
}

/// Coverage below which a fit kind is not trusted, as a fraction of the sphere's area.
///
/// A full fit has 9 unknowns and needs directions on every side; a sphere has 4 and is held by
/// much less. These are the defaults, not laws: a calibration below them is usually right on the
/// samples and wrong elsewhere (see the simulator's full-sphere judge).
pub const fn min_coverage(fit: FitKind) -> f64 {
    match fit {
        FitKind::Full => 0.5,
        FitKind::Diagonal => 0.35,
        FitKind::Offset => 0.2,
    }
}

/// A reason to distrust a calibration that was nevertheless computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Warning {
    /// The calibrated directions cover less of the sphere than the fit kind needs.
    LowCoverage {
        /// Measured coverage, 0..=1.
        coverage: f64,
        /// The threshold it fell below.
        threshold: f64,
        /// The fit kind asked for.
        fit: FitKind,
    },
    /// The median of the raw norms, used as B, differs from the ellipsoid's mean radius: the
    /// offset is not small, and the calibrated magnitude is scaled by that much.
    MedianFieldBiased {
        /// Median of |h_r|.
        median: f64,
        /// Geometric-mean radius of the fitted ellipsoid.
        mean_radius: f64,
    },
    /// Samples were left out as outliers (spikes, dropouts, a magnetic disturbance).
    Outliers {
        /// How many.
        count: usize,
        /// Out of how many samples.
        samples: usize,
        /// Index of the first (0-based, in the input).
        first: usize,
        /// Half-width of the band kept, in standard deviations ([`outliers::sigmas`]).
        sigmas: f64,
    },
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Warning::LowCoverage { coverage, threshold, fit } => write!(
                f,
                "low coverage: the samples cover {:.0}% of the sphere of directions, the {fit} fit needs {:.0}%; \
                 the calibration may be wrong in the orientations not visited (rotate the sensor through more of them)",
                coverage * 100.0,
                threshold * 100.0
            ),
            Warning::MedianFieldBiased { median, mean_radius } => write!(
                f,
                "median field biased: the median of the raw norms ({median:.6}) differs from the fitted mean radius \
                 ({mean_radius:.6}) by {:.2}%; the offset is not small next to the field",
                (median / mean_radius - 1.0) * 100.0
            ),
            Warning::Outliers { count, samples, first, sigmas } => write!(
                f,
                "outliers: {count} of {samples} samples ({:.2}%) left out, their calibrated magnitude more than {sigmas:.1} \
                 standard deviations from the others' (spikes, dropouts or a magnetic disturbance); the first is sample {first}",
                count as f64 / samples.max(1) as f64 * 100.0
            ),
        }
    }
}

/// A short fixed-capacity list of warnings (no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Warnings {
    items: [Option<Warning>; 4],
}

impl Warnings {
    /// Adds a warning (the list holds every kind once; extra ones are dropped).
    pub fn push(&mut self, w: Warning) {
        if let Some(slot) = self.items.iter_mut().find(|s| s.is_none()) {
            *slot = Some(w);
        }
    }
    /// The warnings, in the order raised.
    pub fn iter(&self) -> impl Iterator<Item = &Warning> {
        self.items.iter().flatten()
    }
    /// True when there is none.
    pub fn is_empty(&self) -> bool {
        self.items[0].is_none()
    }
    /// True when the coverage was too low for the fit kind.
    pub fn low_coverage(&self) -> bool {
        self.iter().any(|w| matches!(w, Warning::LowCoverage { .. }))
    }
}

/// How well a calibration does on a set of samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quality {
    /// Samples assessed, outliers included.
    pub samples: usize,
    /// Samples left out of the fit as repeats of the one before.
    pub repeats: usize,
    /// Samples left out of the fit and of the figures as outliers (see [`crate::outliers`]).
    pub outliers: usize,
    /// Whether the algebraic fit was refined to the maximum-likelihood one ([`crate::refine`]).
    pub refined: bool,
    /// Fraction of the sphere's area (0..=1) covered by the calibrated directions.
    pub coverage: f64,
    /// |h_r| of the raw samples (outliers left out).
    pub before: Metrics,
    /// |h_c| of the calibrated samples (outliers left out).
    pub after: Metrics,
    /// Reasons to distrust the calibration.
    pub warnings: Warnings,
}

/// A magnetometer calibration: h_c = M (h_r − b), with |h_c| = B in every orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// M, row-major, applied to column vectors.
    pub matrix: [[f64; 3]; 3],
    /// b, the hard-iron offset, subtracted before M (sample units).
    pub offset: [f64; 3],
    /// B, the field magnitude the calibrated vectors have (sample units).
    pub field: f64,
    /// How it was found.
    pub method: Method,
    /// The ellipsoid kind fitted.
    pub fit: FitKind,
    /// Figures on the calibration data; `None` when built from an accumulator alone.
    pub quality: Option<Quality>,
}

impl Calibration {
    /// The identity calibration (M = I, b = 0) for a field of magnitude `field`.
    pub fn identity(field: f64) -> Self {
        Self {
            matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            offset: [0.0; 3],
            field,
            method: Method::Ellipsoid,
            fit: FitKind::Full,
            quality: None,
        }
    }

    /// The calibration that maps `ellipsoid` onto the sphere of radius `field`.
    pub fn from_ellipsoid(ellipsoid: &Ellipsoid, fit: FitKind, form: MatrixForm, field: f64) -> Result<Self, Error> {
        let a = Matrix3::from_fn(|i, j| ellipsoid.shape[i][j]);
        let unit = match form {
            // With A = L Lᵀ, U = Lᵀ is upper triangular and |U y|² = yᵀ A y.
            MatrixForm::Cholesky => a
                .cholesky()
                .ok_or(Error::SolverFailed { step: "the Cholesky factor of the ellipsoid" })?
                .l()
                .transpose(),
            MatrixForm::Symmetric => {
                let eig = SymmetricEigen::new(a);
                let root = eig.eigenvalues.map(|l| math::sqrt(l.max(0.0)));
                eig.eigenvectors * Matrix3::from_diagonal(&root) * eig.eigenvectors.transpose()
            }
        };
        let m = unit * field;
        Ok(Self {
            matrix: core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)])),
            offset: ellipsoid.center,
            field,
            method: Method::Ellipsoid,
            fit,
            quality: None,
        })
    }

    /// h_c = M (h_r − b) for one sample.
    #[inline]
    pub fn apply(&self, raw: [f64; 3]) -> [f64; 3] {
        let y = [raw[0] - self.offset[0], raw[1] - self.offset[1], raw[2] - self.offset[2]];
        let m = &self.matrix;
        [
            m[0][0] * y[0] + m[0][1] * y[1] + m[0][2] * y[2],
            m[1][0] * y[0] + m[1][1] * y[1] + m[1][2] * y[2],
            m[2][0] * y[0] + m[2][1] * y[1] + m[2][2] * y[2],
        ]
    }

    /// Calibrates `raw` into `out` (which must be as long), without allocating.
    pub fn apply_to(&self, raw: &[[f64; 3]], out: &mut [[f64; 3]]) -> Result<(), Error> {
        if raw.len() != out.len() {
            return Err(Error::InvalidOption { name: "out", expected: "an output slice as long as the input" });
        }
        for (o, &r) in out.iter_mut().zip(raw) {
            *o = self.apply(r);
        }
        Ok(())
    }

    /// Calibrates every sample in place.
    pub fn apply_in_place(&self, samples: &mut [[f64; 3]]) {
        for s in samples {
            *s = self.apply(*s);
        }
    }

    /// Measures this calibration on `samples`: |h| before and after, coverage, and the
    /// coverage warning for the fit kind (threshold `min_coverage`, or the kind's default).
    pub fn assess<I: IntoIterator<Item = [f64; 3]>>(&self, samples: I, min_coverage: Option<f64>) -> Quality {
        self.quality(&self.assessment(samples, None), min_coverage)
    }

    /// [`assess`](Self::assess) on random-access samples, chunks on all cores with `std`; the
    /// same result to the bit.
    pub fn assess_samples<S: Samples + ?Sized>(&self, samples: &S, min_coverage: Option<f64>) -> Quality {
        self.quality(&self.assessment_samples(samples, None), min_coverage)
    }

    /// The running figures of every sample, or of those `rule` keeps (the others counted as
    /// outliers). In chunks, merged in order, exactly as `assessment_samples` does on threads.
    pub(crate) fn assessment<I: IntoIterator<Item = [f64; 3]>>(&self, samples: I, rule: Option<Rule>) -> Assessment {
        let mut total = Assessment::new();
        let mut samples = samples.into_iter().peekable();
        let mut start = 0;
        while samples.peek().is_some() {
            total.merge(&self.assess_chunk(samples.by_ref().take(CHUNK), start, rule));
            start += CHUNK;
        }
        total
    }

    fn assessment_samples<S: Samples + ?Sized>(&self, samples: &S, rule: Option<Rule>) -> Assessment {
        #[allow(unused_mut)] // mutable only without an allocator
        let mut parts = for_chunks(samples.len(), |start, end| self.assess_chunk((start..end).map(|i| samples.get(i)), start, rule));
        let mut total = Assessment::new();
        #[cfg(feature = "alloc")]
        parts.iter().for_each(|p| total.merge(p));
        #[cfg(not(feature = "alloc"))]
        parts.iter().for_each(|p| total.merge(&p));
        total
    }

    /// One chunk whose first sample is sample `start` of the input.
    fn assess_chunk<I: Iterator<Item = [f64; 3]>>(&self, mut samples: I, start: usize, rule: Option<Rule>) -> Assessment {
        let mut a = Assessment::new();
        let (mut block, mut scratch) = (Block::new(), Block::new());
        let mut index = start;
        while block.fill(&mut samples) > 0 {
            let read = block.len();
            if let Some(rule) = rule {
                // Outliers leave the block; the rest are assessed as usual.
                let (mut r, mut out) = ([0.0; block::LEN], [false; block::LEN]);
                rule.mark(self, &block, &mut r, &mut out);
                let mut kept = 0;
                for (i, &outlier) in out.iter().enumerate().take(read) {
                    if outlier {
                        a.outliers += 1;
                        a.first_outlier = a.first_outlier.or(Some(index + i));
                    } else {
                        (block.x[kept], block.y[kept], block.z[kept]) = (block.x[i], block.y[i], block.z[i]);
                        kept += 1;
                    }
                }
                block.truncate(kept);
            }
            assess_block(self.matrix, self.offset, &block, &mut scratch, &mut a);
            index += read;
        }
        a
    }

    pub(crate) fn quality(&self, a: &Assessment, min_coverage: Option<f64>) -> Quality {
        let coverage = a.map.fraction();
        let threshold = min_coverage.unwrap_or(self::min_coverage(self.fit));
        let mut warnings = Warnings::default();
        if coverage < threshold {
            warnings.push(Warning::LowCoverage { coverage, threshold, fit: self.fit });
        }
        if let Some(first) = a.first_outlier {
            let kept = a.before.finish(self.field).count;
            let sigmas = outliers::sigmas(kept + a.outliers);
            warnings.push(Warning::Outliers { count: a.outliers, samples: kept + a.outliers, first, sigmas });
        }
        Quality {
            samples: a.before.finish(self.field).count + a.outliers,
            repeats: 0,
            outliers: a.outliers,
            refined: false,
            coverage,
            before: a.before.finish(self.field),
            after: a.after.finish(self.field),
            warnings,
        }
    }
}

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
}

impl Samples for [[f64; 3]] {
    fn len(&self) -> usize {
        <[[f64; 3]]>::len(self)
    }
    fn get(&self, i: usize) -> [f64; 3] {
        self[i]
    }
}

/// Samples per chunk. Every pass over the samples works chunk by chunk and merges the chunks
/// in order, so serial (iterator, no_std) and threaded (`std`) runs give the same bits.
const CHUNK: usize = 1 << 16;

/// Runs `work(start, end)` on every chunk of `0..n`, on all cores with `std`, results in chunk
/// order. Each thread takes the next chunk not yet taken, so a core slowed by other work does
/// fewer chunks instead of holding up the rest.
#[cfg(feature = "std")]
fn for_chunks<T: Send>(n: usize, work: impl Fn(usize, usize) -> T + Sync) -> alloc::vec::Vec<T> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let chunks = n.div_ceil(CHUNK);
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).min(chunks).max(1);
    let run = |c: usize| work(c * CHUNK, ((c + 1) * CHUNK).min(n));
    if threads == 1 {
        return (0..chunks).map(run).collect();
    }
    let next = AtomicUsize::new(0);
    let take = || core::iter::from_fn(|| Some(next.fetch_add(1, Ordering::Relaxed)).filter(|&c| c < chunks));
    let mut out: alloc::vec::Vec<Option<T>> = (0..chunks).map(|_| None).collect();
    std::thread::scope(|scope| {
        let (run, take) = (&run, &take);
        let helpers: alloc::vec::Vec<_> =
            (1..threads).map(|_| scope.spawn(move || take().map(|c| (c, run(c))).collect::<alloc::vec::Vec<_>>())).collect();
        let mine: alloc::vec::Vec<_> = take().map(|c| (c, run(c))).collect();
        for (c, r) in helpers.into_iter().flat_map(|h| h.join().expect("a calibration worker panicked")).chain(mine) {
            out[c] = Some(r);
        }
    });
    out.into_iter().map(|r| r.expect("every chunk ran")).collect()
}

#[cfg(all(feature = "alloc", not(feature = "std")))]
fn for_chunks<T>(n: usize, work: impl Fn(usize, usize) -> T) -> alloc::vec::Vec<T> {
    (0..n.div_ceil(CHUNK)).map(|c| work(c * CHUNK, ((c + 1) * CHUNK).min(n))).collect()
}

#[cfg(not(feature = "alloc"))]
fn for_chunks<T>(n: usize, work: impl Fn(usize, usize) -> T) -> ChunkResults<T, impl Fn(usize, usize) -> T> {
    ChunkResults { n, next: 0, work }
}

/// Without an allocator, chunk results are produced one by one as they are merged.
#[cfg(not(feature = "alloc"))]
struct ChunkResults<T, F: Fn(usize, usize) -> T> {
    n: usize,
    next: usize,
    work: F,
}

#[cfg(not(feature = "alloc"))]
impl<T, F: Fn(usize, usize) -> T> ChunkResults<T, F> {
    fn iter(&mut self) -> impl Iterator<Item = T> + '_ {
        core::iter::from_fn(move || {
            (self.next < self.n).then(|| {
                let start = self.next;
                self.next = (start + CHUNK).min(self.n);
                (self.work)(start, self.next)
            })
        })
    }
}

/// Adds a block to the figures: |h| before and after h_c = M (h_r − b) (the arithmetic of
/// [`Calibration::apply`]), and the cells of the calibrated directions until every cell is
/// hit (from then on the coverage is 1 whatever follows, and the counts per cell are not part
/// of the result). `cal` is scratch space for the calibrated block.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn assess_block(m: [[f64; 3]; 3], b: [f64; 3], block: &Block, cal: &mut Block, a: &mut Assessment) {
    let n = block.len();
    let (x, y, z) = (&block.x[..n], &block.y[..n], &block.z[..n]);
    let (cx, cy, cz) = (&mut cal.x[..n], &mut cal.y[..n], &mut cal.z[..n]);
    let mut norms = [0.0; block::LEN];
    for i in 0..n {
        norms[i] = math::sqrt(x[i] * x[i] + y[i] * y[i] + z[i] * z[i]);
    }
    a.before.push_slice(&norms[..n]);
    for i in 0..n {
        let d = [x[i] - b[0], y[i] - b[1], z[i] - b[2]];
        cx[i] = m[0][0] * d[0] + m[0][1] * d[1] + m[0][2] * d[2];
        cy[i] = m[1][0] * d[0] + m[1][1] * d[1] + m[1][2] * d[2];
        cz[i] = m[2][0] * d[0] + m[2][1] * d[1] + m[2][2] * d[2];
        norms[i] = math::sqrt(cx[i] * cx[i] + cy[i] * cy[i] + cz[i] * cz[i]);
    }
    a.after.push_slice(&norms[..n]);
    if !a.full {
        for i in 0..n {
            a.map.push_with_norm([cx[i], cy[i], cz[i]], norms[i]);
        }
        a.full = a.map.is_full();
    }
}

/// Running figures of one pass: |h| before and after, coverage.
#[derive(Clone)]
pub(crate) struct Assessment {
    before: MagnitudeStats,
    after: MagnitudeStats,
    map: CoverageMap,
    /// Every cell hit: binning stops.
    full: bool,
    /// Samples the outlier rule left out, and the index of the first.
    outliers: usize,
    first_outlier: Option<usize>,
}

impl Assessment {
    fn new() -> Self {
        Self {
            before: MagnitudeStats::new(),
            after: MagnitudeStats::new(),
            map: CoverageMap::new(),
            full: false,
            outliers: 0,
            first_outlier: None,
        }
    }
    fn merge(&mut self, other: &Self) {
        self.before.merge(&other.before);
        self.after.merge(&other.after);
        self.map.merge(&other.map);
        self.full = self.map.is_full();
        self.outliers += other.outliers;
        self.first_outlier = self.first_outlier.or(other.first_outlier);
    }
}

/// Calibrates a slice of raw samples (sample units, any). See [`calibrate_samples`].
pub fn calibrate(samples: &[[f64; 3]], options: &Options) -> Result<Calibration, Error> {
    calibrate_samples(samples, options)
}

/// Calibrates random-access samples by the geometric method: optional moving average,
/// algebraic ellipsoid fit (repeats skipped), M and b from the ellipsoid, B from
/// `options.field`, then the quality figures and warnings over every sample. With `std` the
/// passes run on all cores; the result is the same to the bit as [`calibrate_iter`]'s.
pub fn calibrate_samples<S: Samples + ?Sized>(samples: &S, options: &Options) -> Result<Calibration, Error> {
    calibrate_samples_with_rule(samples, options).map(|(cal, _)| cal)
}

/// [`calibrate_samples`], with the outlier rule it settled on (for the network method).
pub(crate) fn calibrate_samples_with_rule<S: Samples + ?Sized>(samples: &S, options: &Options) -> Result<(Calibration, Option<Rule>), Error> {
    options.validate()?;
    #[cfg(feature = "alloc")]
    if options.window > 1 {
        return fit_smoothed((0..samples.len()).map(|i| samples.get(i)), options).map(|cal| (cal, None));
    }
    let n = samples.len();
    let parts = for_chunks(n, |start, end| {
        let previous = (start > 0).then(|| samples.get(start - 1));
        accumulate_chunk((start..end).map(|i| samples.get(i)), start, previous, options.skip_repeats)
    });
    let mut acc = EllipsoidAccumulator::new();
    let mut repeats = 0;
    #[cfg(feature = "alloc")]
    let parts = parts.into_iter();
    #[cfg(not(feature = "alloc"))]
    let mut parts = parts;
    #[cfg(not(feature = "alloc"))]
    let parts = parts.iter();
    for part in parts {
        let (a, r) = part?;
        acc.merge(&a);
        repeats += r;
    }
    finish(acc, repeats, options, || (0..n).map(|i| samples.get(i)), |cal, rule| cal.assessment_samples(samples, rule))
}

/// Calibrates raw samples from an iterator (walked two or three times, so it must be cheap
/// to clone); the same result to the bit as [`calibrate_samples`] on the same samples.
pub fn calibrate_iter<I>(samples: I, options: &Options) -> Result<Calibration, Error>
where
    I: IntoIterator<Item = [f64; 3]>,
    I::IntoIter: Clone,
{
    options.validate()?;
    let samples = samples.into_iter();
    #[cfg(feature = "alloc")]
    if options.window > 1 {
        return fit_smoothed(samples, options);
    }
    let mut acc = EllipsoidAccumulator::new();
    let mut repeats = 0;
    let mut rest = samples.clone().peekable();
    let (mut start, mut previous) = (0, None);
    while rest.peek().is_some() {
        let chunk: ChunkIter<'_, _> = rest.by_ref().take(CHUNK);
        let (a, r, last) = accumulate_chunk_tracking(chunk, start, previous, options.skip_repeats)?;
        acc.merge(&a);
        repeats += r;
        start += CHUNK;
        previous = last;
    }
    finish(acc, repeats, options, || samples.clone(), |cal, rule| cal.assessment(samples.clone(), rule)).map(|(cal, _)| cal)
}

type ChunkIter<'a, I> = core::iter::Take<&'a mut core::iter::Peekable<I>>;

/// Smooths, then calibrates the smoothed series.
#[cfg(feature = "alloc")]
fn fit_smoothed<I: Iterator<Item = [f64; 3]>>(samples: I, options: &Options) -> Result<Calibration, Error> {
    let mut avg = crate::filter::MovingAverage::new(options.window)?;
    let mut smoothed = alloc::vec::Vec::new();
    for (i, x) in samples.enumerate() {
        if !math::is_finite3(x) {
            return Err(Error::NonFinite { index: i });
        }
        smoothed.extend(avg.push(x));
    }
    calibrate_samples(&smoothed[..], &Options { window: 0, ..*options })
}

/// The accumulator of one chunk starting at sample `start` (for error positions), the sample
/// before it (for repeats), and how many repeats were left out.
fn accumulate_chunk<I: Iterator<Item = [f64; 3]>>(samples: I, start: usize, previous: Option<[f64; 3]>, skip_repeats: bool) -> Result<(EllipsoidAccumulator, usize), Error> {
    accumulate_chunk_tracking(samples, start, previous, skip_repeats).map(|(a, r, _)| (a, r))
}

fn accumulate_chunk_tracking<I: Iterator<Item = [f64; 3]>>(
    mut samples: I,
    start: usize,
    mut previous: Option<[f64; 3]>,
    skip_repeats: bool,
) -> Result<(EllipsoidAccumulator, usize, Option<[f64; 3]>), Error> {
    let mut acc = EllipsoidAccumulator::new();
    let mut repeats = 0;
    let mut block = Block::new();
    let mut index = start;
    while block.fill(&mut samples) > 0 {
        let (read, last) = (block.len(), block.get(block.len() - 1));
        let r = block.repeats(previous);
        if skip_repeats && r > 0 {
            // Non-finite samples first: an error must name the sample's index in the input.
            if let Some(i) = block.first_non_finite() {
                return Err(Error::NonFinite { index: index + i });
            }
            block.remove_repeats(previous);
            repeats += r;
        }
        acc.add_block(&block).map_err(|i| Error::NonFinite { index: index + i })?;
        index += read;
        previous = Some(last);
    }
    Ok((acc, repeats, previous))
}

/// Fit, M, B, outliers, quality: the steps after the accumulation.
fn finish<I: Iterator<Item = [f64; 3]>>(
    acc: EllipsoidAccumulator,
    repeats: usize,
    options: &Options,
    samples: impl Fn() -> I,
    assess: impl Fn(&Calibration, Option<Rule>) -> Assessment,
) -> Result<(Calibration, Option<Rule>), Error> {
    // The calibration of an ellipsoid with B as asked (a median over the samples that `kept`
    // selects: a rule and the calibration it was measured with, or all), with the ellipsoid.
    let calibrate_from = |ellipsoid: Ellipsoid, kept: Option<(Rule, &Calibration)>| -> Result<(Calibration, Ellipsoid), Error> {
        let field = match options.field {
            FieldReference::MeanRadius => ellipsoid.mean_radius(),
            FieldReference::Value(b) => b,
            #[cfg(feature = "alloc")]
            FieldReference::Median => match kept {
                Some((rule, selector)) => median_norm(outliers::kept_iter(samples(), selector, Some(&rule))),
                None => median_norm(samples()),
            },
            #[cfg(not(feature = "alloc"))]
            FieldReference::Median => {
                let _ = kept;
                unreachable!("validate() refuses the median without alloc")
            }
        };
        Ok((Calibration::from_ellipsoid(&ellipsoid, options.fit, options.matrix, field)?, ellipsoid))
    };
    let make = |acc: &EllipsoidAccumulator, kept: Option<(Rule, &Calibration)>| calibrate_from(acc.fit(options.fit)?, kept);
    let first = match make(&acc, None) {
        // A few samples far out can own the power sums: set them aside and try again.
        Err(e @ (Error::NotAnEllipsoid { .. } | Error::Degenerate { .. })) if options.reject_outliers => {
            outliers::screen_gross(&samples, options.skip_repeats).and_then(|screened| make(&screened, None).ok()).ok_or(e)
        }
        other => other,
    };
    let (mut cal, mut ellipsoid) = match first {
        Err(Error::NotAnEllipsoid { bad_axes, coverage: None }) if options.fit != FitKind::Offset => {
            return Err(explain_not_an_ellipsoid(&acc, bad_axes, options, &assess));
        }
        other => other?,
    };
    let mut a = assess(&cal, None);
    let mut repeats = repeats;
    let mut rule = None;
    let after = a.after.finish(cal.field);
    if options.reject_outliers && after.count > 0 && outliers::any_outside(after.count, after.mean, after.std, a.after.min(), a.after.max()) {
        let refit = |acc: &EllipsoidAccumulator, rule: Rule, selector: &Calibration| make(acc, Some((rule, selector)));
        if let Some((found, found_rule, r)) = outliers::reject((cal, ellipsoid), after.count, repeats, &samples, options.skip_repeats, refit) {
            ((cal, ellipsoid), repeats, rule) = (found, r, Some(found_rule));
            a = assess(&cal, rule);
        }
    }
    let after = a.after.finish(cal.field);
    let refine = match options.refine {
        Refinement::Always => true,
        Refinement::Auto => refine::worth_refining(a.map.fraction(), after.std / after.mean, after.count),
        Refinement::Off => false,
    };
    if refine {
        let selector = cal;
        let refined = refine::refine(&ellipsoid, options.fit, || outliers::kept_iter(samples(), &selector, rule.as_ref()));
        (cal, ellipsoid) = calibrate_from(refined, rule.map(|r| (r, &selector)))?;
        // The outlier rule was measured in the old calibration's |h_c|: measure it again in the new one.
        if rule.is_some() {
            rule = Some(outliers::clip(&cal, after.count + a.outliers, &samples).0);
        }
        a = assess(&cal, rule);
    }
    let mean_radius = ellipsoid.mean_radius();
    let mut quality = cal.quality(&a, options.min_coverage);
    quality.repeats = repeats;
    quality.refined = refine;
    if options.field == FieldReference::Median && (cal.field / mean_radius - 1.0).abs() > 0.01 {
        quality.warnings.push(Warning::MedianFieldBiased { median: cal.field, mean_radius });
    }
    cal.quality = Some(quality);
    Ok((cal, rule))
}

/// Why no ellipsoid fits: a sphere holds on far less coverage, so the coverage about a sphere
/// fit is the usual reason. If that coverage is enough, it is not the reason: the samples do
/// not lie on a shell (a sensor at rest).
fn explain_not_an_ellipsoid(
    acc: &EllipsoidAccumulator,
    bad_axes: u8,
    options: &Options,
    assess: &impl Fn(&Calibration, Option<Rule>) -> Assessment,
) -> Error {
    let sphere = acc.fit(FitKind::Offset).and_then(|s| Calibration::from_ellipsoid(&s, FitKind::Offset, MatrixForm::Cholesky, 1.0));
    let Ok(sphere) = sphere else { return Error::NotAnEllipsoid { bad_axes, coverage: None } };
    let a = assess(&sphere, None);
    let (coverage, about) = (a.map.fraction(), a.after.finish(1.0));
    if coverage >= options.min_coverage.unwrap_or(min_coverage(options.fit)) {
        return Error::NotAShell { coverage, spread: about.std / about.mean };
    }
    Error::NotAnEllipsoid { bad_axes, coverage: Some(coverage) }
}

/// Median of |h| (the mean of the two middle values for an even count).
#[cfg(feature = "alloc")]
pub fn median_norm<I: Iterator<Item = [f64; 3]>>(samples: I) -> f64 {
    let mut norms: alloc::vec::Vec<f64> = samples.map(math::norm).collect();
    let n = norms.len();
    if n == 0 {
        return f64::NAN;
    }
    let (_, &mut upper, _) = norms.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        upper
    } else {
        let lower = norms[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lower + upper)
    }
}
