//! How well a calibration does on its samples: the figures of |h| before and after, the
//! coverage of the sphere of directions, and the warnings (low coverage, a biased median field,
//! outliers left out). The assessment kernel that measures them in one pass lives here too.

use core::fmt;

use crate::block::{self, Block, Indexed, Source};
use crate::choice::FitKind;
use crate::executor::{self, Samples};
use crate::math;
use crate::metrics::{CoverageMap, MagnitudeStats, Metrics};
use crate::uncertainty::{Doubt, Uncertainty};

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
        /// The predicted RMS error over the whole sphere (sample units), when known.
        predicted: Option<f64>,
    },
    /// The median of the raw norms, used as B, differs from the ellipsoid's mean radius: the
    /// offset is not small, and the calibrated magnitude is scaled by that much.
    MedianFieldBiased {
        /// Median of |h_r|.
        median: f64,
        /// Geometric-mean radius of the fitted ellipsoid.
        mean_radius: f64,
    },
    /// The predicted error's upper bound over the whole sphere (`Uncertainty::upper`) exceeds
    /// the tolerance: the front ends refuse the calibration unless forced.
    AboveTolerance {
        /// Predicted RMS error of |h_c| over the whole sphere (sample units).
        predicted: f64,
        /// Its upper bound, judged against the tolerance (`Uncertainty::upper`).
        upper: f64,
        /// The tolerance (sample units).
        tolerance: f64,
        /// Coverage of the sphere, 0..=1 (for the advice).
        coverage: f64,
    },
    /// The predicted error cannot be trusted (see `uncertainty`): the front ends refuse the
    /// calibration unless forced, as an error that is unknown, not small.
    Uncertain {
        /// Why.
        doubt: Doubt,
        /// Coverage of the sphere, 0..=1 (for the advice).
        coverage: f64,
    },
    /// The automatic fit chose a poorer kind than full whose model the samples cannot check: it
    /// fits them as well as the full fit, but the full fit's prediction cannot be trusted, so
    /// whether the sensor really has (for offset) equal gains and orthogonal axes, or (for
    /// diagonal) orthogonal axes, is assumed, not shown. The front ends refuse it unless forced:
    /// its predicted error holds only if the assumption does.
    Unchecked {
        /// The kind chosen.
        fit: FitKind,
        /// Coverage of the sphere, 0..=1.
        coverage: f64,
    },
    /// Samples were left out as outliers (spikes, dropouts, a magnetic disturbance).
    Outliers {
        /// How many.
        count: usize,
        /// Out of how many samples.
        samples: usize,
        /// Index of the first (0-based, in the input).
        first: usize,
        /// Half-width of the band kept, in standard deviations (`outliers::sigmas`).
        sigmas: f64,
    },
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Warning::LowCoverage { coverage, threshold, fit, predicted } => {
                write!(
                    f,
                    "low coverage: the samples cover {:.0}% of the sphere of directions (a {fit} fit is usually checked \
                     on {:.0}% or more); ",
                    coverage * 100.0,
                    threshold * 100.0
                )?;
                match predicted {
                    Some(p) => write!(
                        f,
                        "in the orientations not visited it is only as good as its predicted error, {} RMS over the \
                         whole sphere (a first-order figure: more orientations would confirm it)",
                        Sig(p)
                    ),
                    None => f.write_str("the calibration may be wrong in the orientations not visited"),
                }
            }
            Warning::AboveTolerance { predicted, upper, tolerance, coverage } => write!(
                f,
                "predicted error too large: {} RMS over the whole sphere, {}{}, above the tolerance of \
                 {} (the samples cover {:.0}% of the sphere: rotate the sensor through the orientations not visited, \
                 record more samples, or fit fewer parameters)",
                Sig(predicted),
                if upper.is_finite() { "up to " } else { "its 90% bound " },
                Bound(upper),
                Sig(tolerance),
                coverage * 100.0
            ),
            Warning::Uncertain { doubt, coverage } => write!(
                f,
                "predicted error unknown: {doubt}; the samples cover {:.0}% of the sphere: rotate the sensor through \
                 the orientations not visited",
                coverage * 100.0
            ),
            Warning::MedianFieldBiased { median, mean_radius } => write!(
                f,
                "median field biased: the median of the raw norms ({median:.6}) differs from the fitted mean radius \
                 ({mean_radius:.6}) by {:.2}%; the offset is not small next to the field",
                (median / mean_radius - 1.0) * 100.0
            ),
            Warning::Unchecked { fit, coverage } => write!(
                f,
                "model unchecked: the {fit} fit was chosen because it fits the samples as well as the full fit, but on \
                 {:.0}% of the sphere the full fit cannot be trusted, so the {fit} fit's assumption ({}) is not checked; \
                 rotate the sensor through more orientations to check it",
                coverage * 100.0,
                match fit {
                    FitKind::Offset => "equal gains and orthogonal axes",
                    _ => "orthogonal axes",
                }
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

/// A number to four significant digits, in exponent notation when very small or large.
struct Sig(f64);

impl fmt::Display for Sig {
    /// A figure that is not finite (a bound of too few effective samples) is unknown, not "inf".
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.0.is_finite() {
            return f.write_str("unknown");
        }
        let a = self.0.abs();
        if a != 0.0 && !(1e-3..1e6).contains(&a) {
            write!(f, "{:.3e}", self.0)
        } else {
            let digits = if a == 0.0 { 0 } else { (3 - libm::floor(libm::log10(a)) as i32).max(0) as usize };
            write!(f, "{:.digits$}", self.0)
        }
    }
}

/// A 90 % bound as the warnings say it: its figure and "(90% bound)", or "unknown".
struct Bound(f64);

impl fmt::Display for Bound {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0.is_finite() {
            true => write!(f, "{} (90% bound)", Sig(self.0)),
            false => f.write_str("unknown"),
        }
    }
}

/// A short fixed-capacity list of warnings (no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Warnings {
    items: [Option<Warning>; 6],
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
    /// The warning the front ends refuse a calibration for unless forced: its predicted error over
    /// the whole sphere is above the tolerance (its upper bound is), unknown, or rests on a model
    /// the samples cannot check.
    pub fn refusal(&self) -> Option<&Warning> {
        self.iter().find(|w| {
            matches!(w, Warning::AboveTolerance { .. } | Warning::Uncertain { .. } | Warning::Unchecked { .. })
        })
    }
    /// Every warning, changeable.
    pub(crate) fn iter_mut(&mut self) -> impl Iterator<Item = &mut Warning> {
        self.items.iter_mut().flatten()
    }
    /// True when the coverage was below the fit kind's usual threshold (a warning, not a refusal).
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
    /// Samples left out of the fit (the figures count them) to balance the directions: those of
    /// a cell of the coverage grid held far longer than the others (a sensor at rest; see
    /// `fit::BALANCE`).
    pub thinned: usize,
    /// Samples left out of the fit and of the figures as outliers (see `outliers`).
    pub outliers: usize,
    /// Whether the algebraic fit was refined to the maximum-likelihood one (see `refine`).
    pub refined: bool,
    /// Fraction of the sphere's area (0..=1) covered by the calibrated directions.
    pub coverage: f64,
    /// |h_r| of the raw samples (outliers left out).
    pub before: Metrics,
    /// |h_c| of the calibrated samples (outliers left out).
    pub after: Metrics,
    /// Reasons to distrust the calibration.
    pub warnings: Warnings,
    /// The predicted error over the whole sphere and the parameters' uncertainty; `None` when
    /// it could not be computed (a singular M).
    pub uncertainty: Option<Uncertainty>,
    /// How the automatic fit kind was chosen; `None` when a kind was asked for.
    pub selection: Option<FitSelection>,
    /// The tolerance on the predicted RMS error it was judged against (sample units); `None`
    /// when it was not judged (a calibration assessed on other samples).
    pub tolerance: Option<f64>,
}

/// The kinds the automatic fit compared (offset, diagonal, full; `None` where a kind did not
/// fit), and so why it chose the one it did.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FitSelection {
    /// Offset, diagonal and full, in that order.
    pub candidates: [Option<Candidate>; 3],
}

/// One kind the automatic fit considered. A poorer kind is not fitted in full when its
/// algebraic fit's departure from a trusted, unrefined full fit shows its lack of fit alone to
/// exceed the full fit's predicted error: its figures are then `None` (`null` in the JSON).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Candidate {
    /// The kind.
    pub fit: FitKind,
    /// Its predicted RMS error over the whole sphere (sample units): statistical and lack of fit.
    pub predicted: Option<f64>,
    /// The statistical part (`uncertainty`).
    pub statistical: Option<f64>,
    /// The lack of fit: its departure over the whole sphere from the richest trusted kind, beyond
    /// that kind's own error.
    pub lack_of_fit: Option<f64>,
    /// Whether its prediction can be trusted.
    pub trusted: bool,
}

/// Running figures of one pass: |h| before and after, coverage, outliers left out.
#[derive(Clone)]
pub(crate) struct Assessment {
    pub before: MagnitudeStats,
    pub after: MagnitudeStats,
    /// Every sample's cell (the balance of directions reads the counts).
    pub map: CoverageMap,
    /// Samples an outlier rule left out, the index of the first, and the rule's half-width in
    /// standard deviations.
    pub outliers: usize,
    pub first_outlier: Option<usize>,
    pub sigmas: f64,
}

impl Assessment {
    pub fn new() -> Self {
        Self {
            before: MagnitudeStats::new(),
            after: MagnitudeStats::new(),
            map: CoverageMap::new(),
            outliers: 0,
            first_outlier: None,
            sigmas: 0.0,
        }
    }

    /// Adds the assessment of the samples after these.
    pub fn merge(&mut self, other: &Self) {
        self.before.merge(&other.before);
        self.after.merge(&other.after);
        self.map.merge(&other.map);
        self.outliers += other.outliers;
        self.first_outlier = self.first_outlier.or(other.first_outlier);
        self.sigmas = self.sigmas.max(other.sigmas);
    }

    /// The figures and warnings of a calibration of kind `fit` onto `field` (the coverage
    /// threshold `min_coverage`, or the kind's default).
    pub fn quality(&self, fit: FitKind, field: f64, min_coverage: Option<f64>) -> Quality {
        let coverage = self.map.fraction();
        let threshold = min_coverage.unwrap_or(self::min_coverage(fit));
        let (before, after) = (self.before.finish(field), self.after.finish(field));
        let samples = before.count + self.outliers;
        let mut warnings = Warnings::default();
        if coverage < threshold {
            warnings.push(Warning::LowCoverage { coverage, threshold, fit, predicted: None });
        }
        if let Some(first) = self.first_outlier {
            warnings.push(Warning::Outliers { count: self.outliers, samples, first, sigmas: self.sigmas });
        }
        Quality {
            samples,
            repeats: 0,
            thinned: 0,
            outliers: self.outliers,
            refined: false,
            coverage,
            before,
            after,
            warnings,
            uncertainty: None,
            selection: None,
            tolerance: None,
        }
    }
}

/// Leaves a block's outliers out of an assessment: called with each block before it is
/// assessed and the index of its first sample in the input, it removes what it finds from the
/// block and counts it in the assessment. [`keep_all`] removes nothing.
pub(crate) trait DropOutliers: Fn(&mut Block, usize, &mut Assessment) + Sync {}
impl<F: Fn(&mut Block, usize, &mut Assessment) + Sync> DropOutliers for F {}

/// The [`DropOutliers`] that keeps every sample.
pub(crate) fn keep_all(_: &mut Block, _: usize, _: &mut Assessment) {}

/// The figures of `samples` under h_c = M (h_r − b), in chunks merged in order (the same bits
/// as [`assess_indexed`]).
pub(crate) fn assess_iter<I: Iterator<Item = [f64; 3]>>(
    m: [[f64; 3]; 3],
    b: [f64; 3],
    samples: I,
    drop: &impl DropOutliers,
) -> Assessment {
    let mut total = Assessment::new();
    executor::each_chunk(samples, |chunk, start| total.merge(&assess_chunk(m, b, chunk, start, drop)));
    total
}

/// The figures of random-access `samples`, chunks on all cores with `std`.
pub(crate) fn assess_indexed<S: Samples + ?Sized>(
    m: [[f64; 3]; 3],
    b: [f64; 3],
    samples: &S,
    drop: &impl DropOutliers,
) -> Assessment {
    let mut total = Assessment::new();
    let chunk = |start, end| assess_chunk(m, b, Indexed::new(samples, start, end), start, drop);
    executor::in_chunks(samples.len(), chunk, |a| total.merge(&a));
    total
}

/// One chunk whose first sample is sample `start` of the input.
fn assess_chunk<I: Source>(
    m: [[f64; 3]; 3],
    b: [f64; 3],
    mut samples: I,
    start: usize,
    drop: &impl DropOutliers,
) -> Assessment {
    let mut a = Assessment::new();
    let (mut block, mut scratch) = (Block::new(), Block::new());
    let mut index = start;
    while block.fill(&mut samples) > 0 {
        let read = block.len();
        drop(&mut block, index, &mut a);
        assess_block(m, b, &block, &mut scratch, &mut a);
        index += read;
    }
    a
}

/// Adds a block to the figures: |h| before and after h_c = M (h_r − b) (the arithmetic of
/// `Calibration::apply`), and the cells of the calibrated directions. `cal` is scratch space
/// for the calibrated block.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn assess_block(m: [[f64; 3]; 3], b: [f64; 3], block: &Block, cal: &mut Block, a: &mut Assessment) {
    let n = block.len();
    let (x, y, z) = (&block.x[..n], &block.y[..n], &block.z[..n]);
    let mut norms = [0.0; block::LEN];
    for i in 0..n {
        norms[i] = math::sqrt(x[i] * x[i] + y[i] * y[i] + z[i] * z[i]);
    }
    a.before.push_slice(&norms[..n]);
    block.calibrate_into(&m, b, cal, &mut norms);
    a.after.push_slice(&norms[..n]);
    let mut cells = [0u8; block::LEN];
    a.map.grid().cells_of([&cal.x, &cal.y, &cal.z], &norms, n, &mut cells);
    a.map.add_cells(&cells[..n]);
}
