//! The geometric calibration: its [`Options`] and the pipeline that [`calibrate`] runs.
//!
//! 1. optional moving average ([`Options::window`]);
//! 2. the power sums of every sample, repeats of the one before left out ([`EllipsoidAccumulator`]);
//! 3. the algebraic ellipsoid fit, M and b from it, B as asked;
//! 4. outliers left out and the ellipsoid refitted until the kept set settles ([`crate::outliers`]);
//! 5. the maximum-likelihood refinement when it can matter ([`crate::refine`]);
//! 6. the figures and warnings over every sample ([`crate::quality`]);
//! 7. the balance of directions: when a direction holds far more samples than the others (a
//!    rest), it is thinned and steps 2–6 are made again ([`BALANCE`]); the thinned fit is kept
//!    only when it departs from the fit of every sample by more than chance would.
//!
//! With `std` the passes over random-access samples run on all cores; the results are the same
//! to the bit as the serial passes over an iterator.

use crate::block::{Block, Indexed, Source};
use crate::choice::{FieldReference, FitChoice, FitKind, MatrixForm, Tolerance};
use crate::ellipsoid::{Ellipsoid, EllipsoidAccumulator};
use crate::error::Error;
use crate::executor::{self, ChunkIter, Samples};
use crate::metrics::{COVERAGE_CELLS, SphereGrid};
use crate::model::Calibration;
use crate::outliers::{self, Rule};
use crate::quality::{self, Assessment, Warning};
use crate::refine::{self, Refinement};
use crate::uncertainty::{self, Uncertainty};

/// Settings of the geometric calibration. `Options::default()` is the automatic fit kind with a
/// symmetric M (the sensor's frame kept) onto the mean radius, no averaging, repeats skipped, outliers left out, refinement when it
/// can matter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Ellipsoid kind, or the best the data supports. Default [`FitChoice::Auto`]: every kind is
    /// fitted and the one with the smallest predicted error over the whole sphere kept
    /// (its statistical error and lack of fit; [`quality::FitSelection`] keeps every kind's figures).
    pub fit: FitChoice,
    /// Form of M. Default [`MatrixForm::Symmetric`].
    pub matrix: MatrixForm,
    /// Reference field B. Default [`FieldReference::MeanRadius`].
    pub field: FieldReference,
    /// Moving-average window in samples applied before fitting; 0 or 1 = off. Default 0.
    /// Longer windows need `alloc`. [`crate::filter::window_samples`] turns seconds into samples.
    pub window: usize,
    /// Leave out of the fit a sample bit-identical to the one before it (a log written faster
    /// than the sensor updates). Metrics still count every sample. Default true.
    pub skip_repeats: bool,
    /// Coverage (0..=1) below which a warning is raised; `None` = the fit kind's default
    /// ([`quality::min_coverage`]: full 0.5, diagonal 0.35, offset 0.2). A warning only: the
    /// gate is the predicted error ([`Options::tolerance`]).
    pub min_coverage: Option<f64>,
    /// The predicted error over the whole sphere above which the calibration carries the
    /// [`Warning::AboveTolerance`] that the front ends refuse unless forced. Default
    /// [`Tolerance::DEFAULT`], 2 % of B, judged against the prediction's upper bound
    /// ([`Uncertainty::upper`]).
    pub tolerance: Tolerance,
    /// Leave out of the fit and of the figures samples whose calibrated magnitude lies farther
    /// from the others' than Gaussian noise goes (`outliers::sigmas` standard deviations),
    /// refitting until the kept set settles (see `crate::outliers`); warned about. Default true.
    pub reject_outliers: bool,
    /// Refine the algebraic ellipsoid to the maximum-likelihood one under radial noise
    /// (`crate::refine`). Default [`Refinement::Auto`]: when the coverage is below 1 or the
    /// cv of |h_c| exceeds 1/√n (see `refine::worth_refining`).
    pub refine: Refinement,
}

impl Default for Options {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl Options {
    /// The defaults, as a constant (the front ends show them in their help).
    pub const DEFAULT: Self = Self {
        fit: FitChoice::Auto,
        matrix: MatrixForm::Symmetric,
        field: FieldReference::MeanRadius,
        window: 0,
        skip_repeats: true,
        min_coverage: None,
        tolerance: Tolerance::DEFAULT,
        reject_outliers: true,
        refine: Refinement::Auto,
    };

    /// Checks every setting; [`calibrate`] calls it first.
    pub fn validate(&self) -> Result<(), Error> {
        validate_field(self.field)?;
        validate_tolerance(self.tolerance)?;
        validate_min_coverage(self.min_coverage)?;
        validate_window(self.window)
    }
}

/// Checks a reference field (shared with the network's options).
pub(crate) fn validate_field(field: FieldReference) -> Result<(), Error> {
    // |h_c|² must be representable for the figures: B between about 1e-154 and 1.3e154.
    if let FieldReference::Value(b) = field
        && !(b > 0.0 && (b * b).is_finite() && b * b >= f64::MIN_POSITIVE)
    {
        return Err(Error::InvalidOption {
            name: "field",
            expected: "a positive field magnitude whose square is a normal number (between 1e-154 and 1e154)",
        });
    }
    #[cfg(not(feature = "alloc"))]
    if field == FieldReference::Median {
        return Err(Error::InvalidOption { name: "field", expected: "not median without alloc" });
    }
    Ok(())
}

/// Checks a tolerance (shared with the network's options).
pub(crate) fn validate_tolerance(tolerance: Tolerance) -> Result<(), Error> {
    let (Tolerance::Absolute(t) | Tolerance::Relative(t)) = tolerance;
    if !(t.is_finite() && t > 0.0) {
        return Err(Error::InvalidOption { name: "tolerance", expected: "a finite tolerance > 0" });
    }
    Ok(())
}

/// Checks a coverage threshold (shared with the network's options).
pub(crate) fn validate_min_coverage(min_coverage: Option<f64>) -> Result<(), Error> {
    if let Some(c) = min_coverage
        && !(0.0..=1.0).contains(&c)
    {
        return Err(Error::InvalidOption { name: "min_coverage", expected: "a fraction in 0..=1" });
    }
    Ok(())
}

/// Checks a moving-average window (shared with the network's options).
pub(crate) fn validate_window(window: usize) -> Result<(), Error> {
    #[cfg(not(feature = "alloc"))]
    if window > 1 {
        return Err(Error::InvalidOption { name: "window", expected: "0 without alloc (use filter::MovingAverage)" });
    }
    let _ = window;
    Ok(())
}

/// Calibrates a slice of raw samples (sample units, any) by the geometric method:
///
/// 1. optional moving average ([`Options::window`]);
/// 2. the power sums of every sample, repeats of the one before left out
///    ([`EllipsoidAccumulator`]);
/// 3. the algebraic ellipsoid fit, M and b from it, B as asked;
/// 4. outliers left out and the ellipsoid refitted until the kept set settles
///    ([`Options::reject_outliers`]);
/// 5. the maximum-likelihood refinement when it can matter ([`Options::refine`]);
/// 6. the figures and warnings over every sample ([`crate::quality`]), with the predicted error
///    over the whole sphere ([`crate::uncertainty`]);
/// 7. the balance of directions: when a direction holds far more samples than the others (a
///    rest), it is thinned and steps 2–6 are made again; the thinned fit is kept only when it
///    departs from the fit of every sample by more than chance would.
///
/// With `std` the passes run on all cores; the result is the same to the bit as the serial
/// passes of [`calibrate_iter`].
pub fn calibrate(samples: &[[f64; 3]], options: &Options) -> Result<Calibration, Error> {
    calibrate_samples(samples, options)
}

/// Calibrates random-access samples by the geometric method (the steps of [`calibrate`]). With
/// `std` the passes run on all cores; the result is the same to the
/// bit as [`calibrate_iter`]'s.
pub fn calibrate_samples<S: Samples + ?Sized>(samples: &S, options: &Options) -> Result<Calibration, Error> {
    calibrate_with_outliers(samples, options).map(|(cal, _)| cal)
}

/// [`calibrate_samples`], with the outlier rule it settled on (`None` when it kept every
/// sample): the geometric pre-pass of a method that fits something else (the network trains on
/// the samples [`outliers::kept`] keeps under it). Without the moving average.
pub fn calibrate_with_outliers<S: Samples + ?Sized>(
    samples: &S,
    options: &Options,
) -> Result<(Calibration, Option<Rule>), Error> {
    options.validate()?;
    #[cfg(feature = "alloc")]
    if options.window > 1 {
        crate::filter::check_window(options.window, samples.len())?;
        return fit_smoothed((0..samples.len()).map(|i| samples.get(i)), options).map(|cal| (cal, None));
    }
    let (cal, rule_all, counts) = calibrate_all(samples, options)?;
    let plan = match counts {
        Some(counts) => Balance::from_counts(&cal, counts, samples.len() as u64),
        None => Balance::plan_indexed(&cal, samples),
    };
    let Some(plan) = plan else {
        return Ok((cal, rule_all));
    };
    #[cfg(feature = "alloc")]
    let (balanced, rule) = {
        let mut seen = [0u32; COVERAGE_CELLS];
        let index: alloc::vec::Vec<usize> =
            (0..samples.len()).filter(|&i| plan.keeps(&mut seen, samples.get(i))).collect();
        let (balanced, rule, _) = calibrate_all(&Subset { samples, index }, options)?;
        (balanced, rule)
    };
    #[cfg(not(feature = "alloc"))]
    let (balanced, rule) = {
        let thinned = Thinned { inner: (0..samples.len()).map(|i| samples.get(i)), plan, seen: [0; COVERAGE_CELLS] };
        calibrate_iter_all(thinned, options)?
    };
    if Balance::is_needless(&cal, &balanced) {
        return Ok((cal, rule_all));
    }
    let all =
        quality::assess_indexed(balanced.matrix, balanced.offset, samples, &outliers::drop_marked(&balanced, rule));
    Ok((Balance::figures(balanced, &all, options), rule))
}

/// [`calibrate_with_outliers`] on every sample as it comes, without the balance of directions;
/// with the counts of the calibration's cells over every sample when an assessment made them.
fn calibrate_all<S: Samples + ?Sized>(
    samples: &S,
    options: &Options,
) -> Result<(Calibration, Option<Rule>, Option<CellCounts>), Error> {
    let n = samples.len();
    let chunk = |start: usize, end| {
        let previous = (start > 0).then(|| samples.get(start - 1));
        accumulate_chunk(Indexed::new(samples, start, end), start, previous, options.skip_repeats)
    };
    let mut sums = Sums::default();
    executor::in_chunks(n, chunk, |part| {
        sums.merge(part);
    });
    let (acc, repeats) = sums.total()?;
    let counted = core::cell::RefCell::new(Counted::default());
    let assess = |cal: &Calibration, rule: Option<Rule>| {
        let a = quality::assess_indexed(cal.matrix, cal.offset, samples, &outliers::drop_marked(cal, rule));
        if rule.is_none() {
            counted.borrow_mut().record(cal, a.map.hits());
        }
        a
    };
    let (cal, rule) = finish(acc, repeats, options, || (0..n).map(|i| samples.get(i)), assess, &Random(samples))?;
    let counts = counted.borrow().find(&cal);
    Ok((cal, rule, counts))
}

/// The cells' counts of the last assessments of every sample (no outlier rule) by their
/// calibration's M and b: the balance of directions reads the chosen calibration's instead of
/// counting them again.
#[derive(Default)]
struct Counted {
    entries: [Option<Counts>; 8],
    next: usize,
}

/// Samples per cell of the coverage grid.
type CellCounts = [u32; COVERAGE_CELLS];

/// The counts of one assessment, by the M and b it was made with.
type Counts = ([[f64; 3]; 3], [f64; 3], CellCounts);

impl Counted {
    fn record(&mut self, cal: &Calibration, hits: &[u32; COVERAGE_CELLS]) {
        self.entries[self.next] = Some((cal.matrix, cal.offset, *hits));
        self.next = (self.next + 1) % self.entries.len();
    }

    fn find(&self, cal: &Calibration) -> Option<CellCounts> {
        let equal = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(x, y)| x.to_bits() == y.to_bits());
        let same = |m: &[[f64; 3]; 3], b: &[f64; 3]| {
            equal(m.as_flattened(), cal.matrix.as_flattened()) && equal(b, &cal.offset)
        };
        self.entries.iter().flatten().find(|(m, b, _)| same(m, b)).map(|(_, _, hits)| *hits)
    }
}

/// The samples that an outlier rule measured with a calibration keeps (all, without one), as the
/// passes of the refinement and the prediction visit them: the same samples in the same chunks
/// whether walked in order or by blocks on all cores, so the same bits.
trait KeptSamples {
    /// The samples `rule` measured with `selector` keeps, with their indices in the input.
    fn kept<'a>(&'a self, selector: &'a Calibration, rule: Option<&'a Rule>) -> impl executor::Visit + 'a;
}

/// Random-access input: visited by [`KeptBlocks`].
struct Random<'a, S: ?Sized>(&'a S);

impl<S: Samples + ?Sized> KeptSamples for Random<'_, S> {
    fn kept<'a>(&'a self, selector: &'a Calibration, rule: Option<&'a Rule>) -> impl executor::Visit + 'a {
        KeptBlocks { samples: self.0, selector, rule }
    }
}

/// An iterator's samples (cloned and walked once per pass, `outliers::kept_indexed`).
struct Walked<F>(F);

impl<F: Fn() -> I, I: Iterator<Item = [f64; 3]>> KeptSamples for Walked<F> {
    fn kept<'a>(&'a self, selector: &'a Calibration, rule: Option<&'a Rule>) -> impl executor::Visit + 'a {
        executor::Serial(move || outliers::kept_indexed((self.0)(), selector, rule))
    }
}

/// The samples of random-access input that an outlier rule measured with `selector` keeps
/// (all, without one), visited a block at a time, the chunks on all cores with `std`: the same
/// samples in the same order as [`outliers::kept_indexed`], so the same bits.
struct KeptBlocks<'a, S: ?Sized> {
    samples: &'a S,
    selector: &'a Calibration,
    rule: Option<&'a Rule>,
}

impl<S: Samples + ?Sized> executor::Visit for KeptBlocks<'_, S> {
    fn visit<A: executor::Accumulate>(&self, start: &(impl Fn() -> A + Sync)) -> A {
        executor::visit_chunks(self.samples.len(), start, |s, e, sums| {
            let (mut block, mut r, mut out) = (Block::new(), [0.0; crate::block::LEN], [false; crate::block::LEN]);
            let (mut chunk, mut index) = (Indexed::new(self.samples, s, e), s);
            while block.fill(&mut chunk) > 0 {
                let n = block.len();
                let marked = self.rule.map(|rule| {
                    rule.mark(self.selector, &block, &mut r, &mut out);
                    &out[..n]
                });
                sums.push_block(index, [&block.x[..n], &block.y[..n], &block.z[..n]], marked);
                index += n;
            }
        })
    }
}

/// Calibrates raw samples from an iterator; the same result to the bit as [`calibrate_samples`]
/// on the same samples. The iterator is cloned and walked once per pass: the accumulation, the
/// figures and the two passes of the uncertainty, and on top of those every outlier-clipping
/// round and refinement step, with the bias correction's one or two; all of it for each kind
/// the automatic fit kind tries; then one for the balance of directions, and all of it again
/// when that thins the samples (22 walks on a clean 60 % cap of 20,000 samples, where it tries
/// all three kinds; 66 with one spike, two of them the gross screening of the robust start:
/// tests/outliers.rs), so it must be cheap to clone and walk.
pub fn calibrate_iter<I>(samples: I, options: &Options) -> Result<Calibration, Error>
where
    I: IntoIterator<Item = [f64; 3]>,
    I::IntoIter: Clone,
{
    options.validate()?;
    let samples = samples.into_iter();
    #[cfg(feature = "alloc")]
    if options.window > 1 {
        crate::filter::check_window(options.window, samples.clone().count())?;
        return fit_smoothed(samples, options);
    }
    let (cal, _) = calibrate_iter_all(samples.clone(), options)?;
    let Some(plan) = Balance::plan(&cal, samples.clone()) else { return Ok(cal) };
    let thinned = Thinned { inner: samples.clone(), plan, seen: [0; COVERAGE_CELLS] };
    let (balanced, rule) = calibrate_iter_all(thinned, options)?;
    if Balance::is_needless(&cal, &balanced) {
        return Ok(cal);
    }
    let all = quality::assess_iter(balanced.matrix, balanced.offset, samples, &outliers::drop_marked(&balanced, rule));
    Ok(Balance::figures(balanced, &all, options))
}

/// [`calibrate_iter`] on every sample as it comes, without the balance of directions.
fn calibrate_iter_all<I: Iterator<Item = [f64; 3]> + Clone>(
    samples: I,
    options: &Options,
) -> Result<(Calibration, Option<Rule>), Error> {
    let (mut sums, mut previous) = (Sums::default(), None);
    executor::each_chunk(samples.clone(), |chunk: ChunkIter<'_, _>, start| {
        if sums.failed.is_some() {
            return chunk.for_each(drop);
        }
        previous = sums.merge(accumulate_chunk(chunk, start, previous, options.skip_repeats));
    });
    let (acc, repeats) = sums.total()?;
    let assess = |cal: &Calibration, rule: Option<Rule>| {
        quality::assess_iter(cal.matrix, cal.offset, samples.clone(), &outliers::drop_marked(cal, rule))
    };
    finish(acc, repeats, options, || samples.clone(), assess, &Walked(|| samples.clone()))
}

/// The balance of directions: how many times the mean count of the visited cells of the coverage
/// grid one cell may hold before it is thinned.
///
/// A least-squares fit weighs each direction by the time spent in it, but a sensor at rest, or
/// turned slowly through one region, adds samples without adding directions: real logs begin and
/// end with the sensor lying still, often where the field differs (a desk, a vehicle's frame), and
/// those rests pull the ellipsoid towards their one direction. So once a first calibration gives
/// the samples' directions, a cell holding more than `BALANCE` times the mean count of the visited
/// cells keeps only that many of its samples, evenly spaced in time, and the fit is made again on
/// the samples kept; the figures still count every sample (`Quality::thinned` says how many were
/// left out of the fit). The thinned fit is kept only when it departs from the fit of every
/// sample by more than chance would part a fit from one of its subsets (`Balance::is_needless`);
/// otherwise every sample stands. A log turned evenly is left as it is.
pub const BALANCE: f64 = 2.0;

/// The thinning that [`BALANCE`] calls for.
#[derive(Debug, Clone, Copy)]
struct Balance {
    matrix: [[f64; 3]; 3],
    offset: [f64; 3],
    grid: SphereGrid,
    /// Samples in each cell, and how many of them are kept.
    count: [u32; COVERAGE_CELLS],
    keep: [u32; COVERAGE_CELLS],
}

impl Balance {
    fn cell(&self, h: [f64; 3]) -> usize {
        let d = [h[0] - self.offset[0], h[1] - self.offset[1], h[2] - self.offset[2]];
        let m = &self.matrix;
        self.grid.cell(core::array::from_fn(|r| m[r][0] * d[0] + m[r][1] * d[1] + m[r][2] * d[2]))
    }

    /// The thinning `cal`'s directions call for, or `None` when no cell is over-full.
    fn plan(cal: &Calibration, samples: impl Iterator<Item = [f64; 3]>) -> Option<Self> {
        let mut plan = Self::counting(cal);
        let mut total = 0u64;
        for h in samples {
            let c = plan.cell(h);
            plan.count[c] = plan.count[c].saturating_add(1);
            total += 1;
        }
        plan.thinning(total)
    }

    /// [`plan`](Self::plan) of random-access samples, by blocks, on all cores with `std`: the
    /// same cells, so the same plan.
    fn plan_indexed<S: Samples + ?Sized>(cal: &Calibration, samples: &S) -> Option<Self> {
        let mut plan = Self::counting(cal);
        let chunk = |start: usize, end: usize| {
            let (mut count, mut block, mut cells) = ([0u32; COVERAGE_CELLS], Block::new(), [0u8; crate::block::LEN]);
            let mut chunk = Indexed::new(samples, start, end);
            while block.fill(&mut chunk) > 0 {
                plan.grid.cells_of_calibrated(&plan.matrix, plan.offset, &block, &mut cells);
                for &c in &cells[..block.len()] {
                    count[usize::from(c)] = count[usize::from(c)].saturating_add(1);
                }
            }
            count
        };
        let mut count = [0u32; COVERAGE_CELLS];
        executor::in_chunks(samples.len(), chunk, |part| {
            for (t, c) in count.iter_mut().zip(part) {
                *t = t.saturating_add(c);
            }
        });
        plan.count = count;
        plan.thinning(samples.len() as u64)
    }

    /// The plan for `cal` from its cells' counts over every sample (`total` of them).
    fn from_counts(cal: &Calibration, count: [u32; COVERAGE_CELLS], total: u64) -> Option<Self> {
        Self { count, ..Self::counting(cal) }.thinning(total)
    }

    /// A plan with no samples counted yet.
    fn counting(cal: &Calibration) -> Self {
        Self {
            matrix: cal.matrix,
            offset: cal.offset,
            grid: SphereGrid::new(),
            count: [0; COVERAGE_CELLS],
            keep: [0; COVERAGE_CELLS],
        }
    }

    /// The plan for the counts of `total` samples, or `None` when no cell is over-full.
    fn thinning(mut self, total: u64) -> Option<Self> {
        let visited = self.count.iter().filter(|&&c| c > 0).count().max(1);
        let most = libm::ceil(BALANCE * total as f64 / visited as f64) as u32;
        self.keep = self.count.map(|c| c.min(most));
        (self.keep != self.count).then_some(self)
    }

    /// Whether the thinning was needless: the calibration of every sample, `all`, and that of the
    /// kept ones, `balanced`, agree over the whole sphere within what chance alone would part
    /// them by, so the over-full cells pulled nothing and `all`, which has more samples, stands.
    ///
    /// A test in the manner of Hausman's: `all` is the efficient fit when the dense cells lie on
    /// the same shell as the rest, `balanced` is sound either way; when both hold, the kept
    /// samples being a subset, their difference varies as the difference of their variances. So
    /// the RMS departure of `balanced` from `all` over the sphere is set against
    /// √(rms²_balanced − rms²_all), scaled to its 90 % quantile by `balanced`'s own
    /// upper / rms. A departure beyond it is a pull the balance was right to remove; fits of
    /// different kinds, or a prediction that is not trusted, keep the balance.
    fn is_needless(all: &Calibration, balanced: &Calibration) -> bool {
        let predicted = |c: &Calibration| c.quality.and_then(|q| q.uncertainty).filter(|u| u.trusted());
        let (Some(a), Some(b)) = (predicted(all), predicted(balanced)) else { return false };
        if all.fit != balanced.fit || !(b.rms > 0.0) {
            return false;
        }
        let chance = crate::math::sqrt((b.rms * b.rms - a.rms * a.rms).max(0.0)) * (b.upper / b.rms);
        crate::uncertainty::sphere_difference(&balanced.affine(), &all.affine()) <= chance
    }

    /// Whether the next sample `h` is kept; `seen` counts the samples met in each cell so far.
    fn keeps(&self, seen: &mut [u32; COVERAGE_CELLS], h: [f64; 3]) -> bool {
        let c = self.cell(h);
        let (j, count, keep) = (u64::from(seen[c]), u64::from(self.count[c]), u64::from(self.keep[c]));
        seen[c] = seen[c].saturating_add(1);
        // The j-th of `count` samples is kept when it starts a new `count / keep` stretch: `keep`
        // of them, evenly spaced.
        keep == count || (j + 1) * keep / count > j * keep / count
    }

    /// The calibration fitted on the kept samples, with its figures (and their warnings)
    /// measured over every sample, `all`: the balance changes the fit, not what is reported of
    /// the log.
    fn figures(mut cal: Calibration, all: &Assessment, options: &Options) -> Calibration {
        if let Some(q) = cal.quality.as_mut() {
            let every = all.quality(cal.fit, cal.field, options.min_coverage);
            q.thinned = every.samples - q.samples;
            (q.samples, q.outliers, q.before, q.after) = (every.samples, every.outliers, every.before, every.after);
            for w in q.warnings.iter_mut() {
                if let (Warning::Outliers { .. }, Some(o)) =
                    (&w, every.warnings.iter().find(|w| matches!(w, Warning::Outliers { .. })))
                {
                    *w = *o;
                }
            }
        }
        cal
    }
}

/// A [`Balance`]'s samples kept from an iterator.
#[derive(Clone)]
struct Thinned<I> {
    inner: I,
    plan: Balance,
    seen: [u32; COVERAGE_CELLS],
}

impl<I: Iterator<Item = [f64; 3]>> Iterator for Thinned<I> {
    type Item = [f64; 3];
    fn next(&mut self) -> Option<[f64; 3]> {
        let (plan, seen) = (&self.plan, &mut self.seen);
        self.inner.find(|h| plan.keeps(seen, *h))
    }
}

/// Some of a slice's samples, by index.
#[cfg(feature = "alloc")]
pub(crate) struct Subset<'a, S: ?Sized> {
    pub(crate) samples: &'a S,
    pub(crate) index: alloc::vec::Vec<usize>,
}

#[cfg(feature = "alloc")]
impl<S: Samples + ?Sized> Samples for Subset<'_, S> {
    fn len(&self) -> usize {
        self.index.len()
    }
    fn get(&self, i: usize) -> [f64; 3] {
        self.samples.get(self.index[i])
    }
}

/// Smooths, then calibrates the smoothed series.
#[cfg(feature = "alloc")]
fn fit_smoothed<I: Iterator<Item = [f64; 3]>>(samples: I, options: &Options) -> Result<Calibration, Error> {
    let mut avg = crate::filter::MovingAverage::new(options.window)?;
    let mut smoothed = alloc::vec::Vec::new();
    for (i, x) in samples.enumerate() {
        if !crate::math::is_finite3(x) {
            return Err(Error::NonFinite { index: i });
        }
        smoothed.extend(avg.push(x));
    }
    calibrate_samples(&smoothed[..], &Options { window: 0, ..*options })
}

/// The chunks' power sums merged in order, with the repeats left out, up to the first error.
#[derive(Default)]
struct Sums {
    acc: EllipsoidAccumulator,
    repeats: usize,
    failed: Option<Error>,
}

impl Sums {
    /// Adds the next chunk's result (after an error, nothing); returns the chunk's last sample.
    fn merge(&mut self, part: Result<(EllipsoidAccumulator, usize, Option<[f64; 3]>), Error>) -> Option<[f64; 3]> {
        match part {
            Ok((a, r, last)) if self.failed.is_none() => {
                self.acc.merge(&a);
                self.repeats += r;
                last
            }
            Ok(_) => None,
            Err(e) => {
                self.failed = self.failed.or(Some(e));
                None
            }
        }
    }

    /// The sums and the repeats, or the first error.
    fn total(self) -> Result<(EllipsoidAccumulator, usize), Error> {
        match self.failed {
            Some(e) => Err(e),
            None => Ok((self.acc, self.repeats)),
        }
    }
}

/// The power sums of one chunk starting at sample `start` (for error positions), given the
/// sample before it (for repeats): the accumulator, how many repeats were left out, and the
/// chunk's last sample.
fn accumulate_chunk<I: Source>(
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

/// The steps after the accumulation ([`finish_from`]), from a robust start where a few samples
/// lie grossly far out: one spike at twenty times the field owns the fourth-power sums of the
/// algebraic fit and bends the first ellipsoid so that the residual clipping cannot find it.
/// Where the fit failed, left samples out or would be refused, the gross screening
/// ([`outliers::screen_gross`], two passes or a few more) looks for such samples; where it sets
/// some aside, the steps run again from the fit of the rest (the residual clipping then judges every sample
/// again, the set-aside ones included), and the calibration with the smaller predicted error
/// over the whole sphere is kept (an error, or a prediction that cannot be trusted, counts as
/// the largest; a tie keeps the plain start's).
fn finish<I: Iterator<Item = [f64; 3]>>(
    acc: EllipsoidAccumulator,
    repeats: usize,
    options: &Options,
    samples: impl Fn() -> I,
    assess: impl Fn(&Calibration, Option<Rule>) -> Assessment,
    kept: &impl KeptSamples,
) -> Result<(Calibration, Option<Rule>), Error> {
    let plain = finish_from(acc, repeats, options, &samples, &assess, kept);
    // Only a fit that failed, left samples out or would be refused can have been bent by a few:
    // a clean log costs nothing more.
    let doubtful = match &plain {
        Err(_) => true,
        Ok((cal, _)) => cal.quality.is_none_or(|q| q.outliers > 0 || q.warnings.refusal().is_some()),
    };
    if !(options.reject_outliers && doubtful) {
        return plain;
    }
    let Some(screened) = outliers::screen_gross(&samples, options.skip_repeats) else { return plain };
    let robust = finish_from(screened, repeats, options, &samples, &assess, kept);
    let predicted = |r: &Result<(Calibration, Option<Rule>), Error>| match r {
        Ok((cal, _)) => {
            cal.quality.and_then(|q| q.uncertainty).filter(|u| u.trusted()).map_or(f64::INFINITY, |u| u.upper)
        }
        Err(_) => f64::INFINITY,
    };
    match (&plain, &robust) {
        (Err(_), Ok(_)) => robust,
        (Ok(_), Ok(_)) if predicted(&robust) < predicted(&plain) => robust,
        _ => plain,
    }
}

/// The steps after the accumulation of `acc`: one kind, or every kind and the best
/// ([`choose_fit`]); then the warnings of the predicted error.
fn finish_from<I: Iterator<Item = [f64; 3]>>(
    acc: EllipsoidAccumulator,
    repeats: usize,
    options: &Options,
    samples: &impl Fn() -> I,
    assess: &impl Fn(&Calibration, Option<Rule>) -> Assessment,
    kept: &impl KeptSamples,
) -> Result<(Calibration, Option<Rule>), Error> {
    let (mut cal, rule) = match options.fit.kind() {
        Some(FitKind::Full) => finish_kind(acc, repeats, options, FitKind::Full, samples, assess, kept)?,
        // A poorer kind chosen by the user is judged as auto judges it: its prediction carries
        // its lack of fit against the full fit, which its statistical error alone leaves out.
        Some(kind) => {
            let chosen = finish_kind(acc.clone(), repeats, options, kind, samples, assess, kept);
            with_lack_of_fit(chosen?, finish_kind(acc, repeats, options, FitKind::Full, samples, assess, kept))
        }
        None => {
            let full = finish_kind(acc.clone(), repeats, options, FitKind::Full, samples, assess, kept);
            let fit = |kind| match &full {
                Ok((f, _)) if !needs_fitting(&acc, kind, f, options) => None,
                _ => Some(finish_kind(acc.clone(), repeats, options, kind, samples, assess, kept)),
            };
            let (offset, diagonal) = (fit(FitKind::Offset), fit(FitKind::Diagonal));
            choose_fit([offset, diagonal, Some(full)])?
        }
    };
    if let Some(q) = cal.quality.as_mut() {
        warn_of_predicted_error(q, options.tolerance.of(cal.field));
    }
    Ok((cal, rule))
}

/// Whether a poorer kind must be fitted in full to be compared with the `full` calibration. Not
/// when the full fit was trusted and needed no refinement (its algebraic fit was the answer,
/// as the poorer kind's would be) and the poorer kind's algebraic fit departs from it over the
/// whole sphere by more than the full fit's predicted error explains, by more than that error
/// again: its lack of fit alone would then exceed the full fit's whole predicted error.
fn needs_fitting(acc: &EllipsoidAccumulator, kind: FitKind, full: &Calibration, options: &Options) -> bool {
    let Some(q) = full.quality else { return true };
    let Some(u) = q.uncertainty.filter(|u| u.trusted()) else { return true };
    if q.refined {
        return true;
    }
    let poorer = acc.fit(kind).and_then(|e| {
        let field = match options.field {
            FieldReference::Value(b) => b,
            _ => full.field,
        };
        Calibration::from_ellipsoid(&e, kind, options.matrix, field)
    });
    let Ok(poorer) = poorer else { return true };
    let d = crate::uncertainty::sphere_difference(&poorer.affine(), &full.affine());
    !(d * d - u.rms * u.rms > u.rms * u.rms)
}

/// Adds the warnings the front ends refuse a calibration for: its predicted error over the whole
/// sphere unknown, or above `tolerance` (sample units).
pub(crate) fn warn_of_predicted_error(q: &mut quality::Quality, tolerance: f64) {
    q.tolerance = Some(tolerance);
    let known = q.uncertainty.filter(|u| u.trusted()).map(|u| u.rms);
    for w in q.warnings.iter_mut() {
        if let Warning::LowCoverage { predicted, .. } = w {
            *predicted = known;
        }
    }
    match q.uncertainty {
        Some(u) => match u.doubt {
            Some(doubt) => q.warnings.push(Warning::Uncertain { doubt, coverage: q.coverage }),
            None if !(u.upper <= tolerance) => q.warnings.push(Warning::AboveTolerance {
                predicted: u.rms,
                upper: u.upper,
                tolerance,
                coverage: q.coverage,
            }),
            None => {}
        },
        None => q.warnings.push(Warning::Uncertain {
            doubt: crate::uncertainty::Doubt::IllConditioned { condition: f64::INFINITY },
            coverage: q.coverage,
        }),
    }
}

/// A fitted kind as a candidate of the automatic choice, and how far it departs from the full
/// fit over the whole sphere. Its lack of fit is none when it fits its samples as well as the
/// full fit (the likelihood ratio), else its departure beyond the full fit's own error
/// (`reference`: the full fit and its RMS, when trusted), at least what its wider spread shows.
fn judge_kind(
    kind: FitKind,
    cal: &Calibration,
    u: &Uncertainty,
    full: &Calibration,
    reference: Option<&(Calibration, f64)>,
) -> (quality::Candidate, f64) {
    let predicted = |cal: &Calibration| cal.quality.and_then(|q| q.uncertainty);
    let adequate =
        predicted(full).is_some_and(|f| nested_fit_is_adequate(u, &f, kind.unknowns(), FitKind::Full.unknowns()));
    let departure = match reference {
        _ if kind == FitKind::Full => 0.0,
        Some((r, _)) => uncertainty::sphere_difference(&cal.affine(), &r.affine()),
        None => f64::INFINITY,
    };
    let lack = match reference {
        _ if kind == FitKind::Full || adequate => 0.0,
        Some((r, own)) => {
            let (q, rq) = (cal.quality.expect("measured"), r.quality.expect("measured"));
            let spread = q.after.std * q.after.std - rq.after.std * rq.after.std;
            crate::math::sqrt((departure * departure - own * own).max(spread).max(0.0))
        }
        None => f64::INFINITY,
    };
    let candidate = quality::Candidate {
        fit: kind,
        statistical: Some(u.rms),
        lack_of_fit: Some(lack),
        predicted: Some(crate::math::sqrt(u.rms * u.rms + lack * lack)),
        trusted: u.trusted(),
    };
    (candidate, departure)
}

/// The automatic fit kind: the full fit, or a poorer kind (offset, diagonal) whose predicted
/// error over the whole sphere is smaller.
///
/// A poorer kind's predicted error is its statistical error (`uncertainty`) and its lack of
/// fit. The lack of fit is zero when the poorer kind fits the samples as well as the full fit
/// (a likelihood-ratio test at 1 %, [`nested_fit_is_adequate`]). Otherwise it is how far, over
/// the whole sphere, the kind departs from the full fit beyond what the full fit's own error
/// explains (the RMS over the sphere of the difference of their |h_c|, squared, less the full
/// fit's predicted error squared), and at least its excess spread of |h_c| in-sample; that
/// needs a full fit whose prediction is trusted, and is infinite without one.
///
/// With a trusted full fit, the smallest trusted predicted error wins. Without one, the poorest
/// trusted kind that passes the test wins, with [`Warning::Unchecked`] (its model fits the
/// samples, but nothing shows it holds where they did not go); failing that, the full fit is
/// returned as it is, its prediction unknown (or its error, when it did not fit). A sphere thus
/// wins on a narrow cap where it fits as well as a full fit whose error is large, and loses to
/// the full fit on a sensor with unequal gains. The choice and every candidate's figures are
/// kept in [`quality::Quality::selection`].
///
/// `None` stands for a kind not fitted because [`needs_fitting`] ruled it out.
fn choose_fit(fits: [Option<Fitted>; 3]) -> Fitted {
    let [a, b, c] = fits;
    let full = match c.expect("the full fit is always made") {
        Ok(full) => full,
        // No full quadric is an ellipsoid (even from a poorer start): the richest poorer kind
        // that fits, with the warning that its model is not checked. Data unfit for any kind
        // (too few, flat, at rest) keeps its reason.
        Err(e @ (Error::NotAnEllipsoid { .. } | Error::SolverFailed { .. })) => {
            let Some((mut cal, rule)) = [b, a].into_iter().flatten().find_map(Result::ok) else { return Err(e) };
            if let Some(q) = cal.quality.as_mut() {
                q.warnings.push(Warning::Unchecked { fit: cal.fit, coverage: q.coverage });
            }
            return Ok((cal, rule));
        }
        Err(e) => return Err(e),
    };
    let predicted = |cal: &Calibration| cal.quality.and_then(|q| q.uncertainty);
    let kinds = [FitKind::Offset, FitKind::Diagonal, FitKind::Full];
    let mut candidates = [None; 3];
    // Per kind, how far it departs from the full fit over the whole sphere: its lack of fit may
    // be as large as that (when the full fit happens to be right), which the upper bound takes.
    let mut departures = [0.0f64; 3];
    let mut poorer = [a, b];
    let reference = predicted(&full.0).filter(|u| u.trusted()).map(|u| (full.0, u.rms));
    for (i, kind) in kinds.into_iter().enumerate() {
        let fitted = if i < 2 { poorer[i].as_ref().map(|f| f.as_ref().ok()) } else { Some(Some(&full)) };
        candidates[i] = match fitted {
            // Not fitted: its lack of fit alone exceeds the full fit's predicted error.
            None => Some(quality::Candidate {
                fit: kind,
                statistical: None,
                lack_of_fit: None,
                predicted: None,
                trusted: true,
            }),
            Some(None) => None,
            Some(Some((cal, _))) => predicted(cal).map(|u| {
                let (candidate, departure) = judge_kind(kind, cal, &u, &full.0, reference.as_ref());
                departures[i] = departure;
                candidate
            }),
        };
    }
    let mut unchecked = false;
    let best = match reference {
        Some(_) => (0..3)
            .filter_map(|i| candidates[i].filter(|c| c.trusted).and_then(|c| Some((i, c.predicted?))))
            .min_by(|(_, x), (_, y)| x.total_cmp(y))
            .map_or(2, |(i, _)| i),
        None => {
            let adequate = |i: usize| candidates[i].is_some_and(|c| c.trusted && c.lack_of_fit == Some(0.0));
            match (0..2).find(|&i| adequate(i)) {
                Some(i) => {
                    unchecked = true;
                    i
                }
                None => 2,
            }
        }
    };
    let chosen = candidates[best];
    let (mut cal, rule) = match best {
        2 => full,
        i => poorer[i].take().expect("a candidate was fitted")?,
    };
    if let Some(q) = cal.quality.as_mut() {
        q.selection = Some(quality::FitSelection { candidates });
        if unchecked {
            q.warnings.push(Warning::Unchecked { fit: cal.fit, coverage: q.coverage });
        }
        if let (Some(u), Some(c)) = (q.uncertainty.as_mut(), chosen) {
            include_lack_of_fit(u, &c, departures[best]);
        }
    }
    Ok((cal, rule))
}

/// Adds a candidate's lack of fit to its prediction ([`add_lack_of_fit`]).
fn include_lack_of_fit(u: &mut Uncertainty, c: &quality::Candidate, departure: f64) {
    if let (Some(lack), Some(_)) = (c.lack_of_fit, c.predicted) {
        add_lack_of_fit(u, lack, departure);
    }
}

/// Adds a lack of fit `lack` (sample units) to a prediction made of the statistical error alone:
/// to the RMS and the 95th percentile, and `lack` or the `departure` from the full fit, the
/// larger, to the upper bound.
pub(crate) fn add_lack_of_fit(u: &mut Uncertainty, lack: f64, departure: f64) {
    u.lack_of_fit = lack;
    u.rms = crate::math::sqrt(u.rms * u.rms + lack * lack);
    u.p95 = crate::math::sqrt(u.p95 * u.p95 + lack * lack);
    let bound = lack.max(departure);
    u.upper = crate::math::sqrt(u.upper * u.upper + bound * bound);
}

/// A poorer kind the user chose, its prediction with its lack of fit against the `full` fit
/// (when that fit's prediction is trusted; else as it is: nothing can show the lack).
fn with_lack_of_fit((mut cal, rule): (Calibration, Option<Rule>), full: Fitted) -> (Calibration, Option<Rule>) {
    let predicted = |c: &Calibration| c.quality.and_then(|q| q.uncertainty);
    let Ok((full, _)) = full else { return (cal, rule) };
    let (Some(u), Some(own)) = (predicted(&cal), predicted(&full).filter(|u| u.trusted())) else { return (cal, rule) };
    let (candidate, departure) = judge_kind(cal.fit, &cal, &u, &full, Some(&(full, own.rms)));
    if let Some(u) = cal.quality.as_mut().and_then(|q| q.uncertainty.as_mut()) {
        include_lack_of_fit(u, &candidate, departure);
    }
    (cal, rule)
}

/// Whether a kind with `p` unknowns fits its samples as well as a richer one with `q` does: the
/// likelihood ratio of the two, (RSSₚ − RSS_q) / σ², over the effective number of samples'
/// inflation τ, below the 99th percentile of χ² with q − p degrees of freedom (Wilson–Hilferty).
fn nested_fit_is_adequate(poorer: &Uncertainty, richer: &Uncertainty, p: usize, q: usize) -> bool {
    let n = richer.samples as f64;
    if !(n > q as f64) || q <= p {
        return false;
    }
    let (rss_p, rss_q) = (poorer.noise * poorer.noise * poorer.samples as f64, richer.noise * richer.noise * n);
    let variance = rss_q / (n - q as f64);
    let tau = (n / richer.effective_samples).max(1.0);
    let ratio = (rss_p - rss_q) / (variance * tau);
    let k = (q - p) as f64;
    let h = 2.0 / (9.0 * k);
    let critical = k * libm::pow(1.0 - h + 2.326_347_874 * crate::math::sqrt(h), 3.0);
    ratio < critical
}

/// A calibration and its outlier rule, or why there is none.
type Fitted = Result<(Calibration, Option<Rule>), Error>;

/// Refuses a calibration that the numbers cannot hold (M, b or B not finite, the figures
/// overflowing) or that explains nothing: whatever the fit kind, magnitudes that spread as much as
/// a solid ball's mean the samples fill a volume (a sensor at rest, noise about one reading).
fn check_representable(cal: &Calibration, q: &quality::Quality) -> Result<(), Error> {
    let model = cal.matrix.iter().flatten().chain(&cal.offset).chain([&cal.field]);
    if !model.copied().all(f64::is_finite) {
        return Err(Error::SolverFailed {
            step: "the calibration (M, b or B is not finite: the samples' magnitude is beyond what the fit represents; rescale them)",
        });
    }
    if !(q.after.mean.is_finite() && q.after.std.is_finite()) {
        return Err(Error::SolverFailed {
            step: "the figures (the calibrated magnitudes overflow: the samples or the field are too large; rescale them)",
        });
    }
    if !(q.after.cv() < SOLID_BALL_CV) {
        return Err(Error::NotAShell { coverage: q.coverage, spread: q.after.cv() });
    }
    Ok(())
}

/// B as `field` asks, for a calibration of `ellipsoid`: its mean radius, a value, or the median
/// of |h| over the samples that `kept` selects (a rule and the calibration it was measured with,
/// or all of them).
fn field_of<I: Iterator<Item = [f64; 3]>>(
    ellipsoid: &Ellipsoid,
    field: FieldReference,
    samples: &impl Fn() -> I,
    kept: Option<(Rule, &Calibration)>,
) -> f64 {
    match field {
        FieldReference::MeanRadius => ellipsoid.mean_radius(),
        FieldReference::Value(b) => b,
        #[cfg(feature = "alloc")]
        FieldReference::Median => match kept {
            Some((rule, selector)) => crate::metrics::median_norm(outliers::kept(samples(), selector, Some(&rule))),
            None => crate::metrics::median_norm(samples()),
        },
        #[cfg(not(feature = "alloc"))]
        FieldReference::Median => {
            let _ = (kept, samples);
            unreachable!("validate() refuses the median without alloc")
        }
    }
}

/// Fit of one kind, M, B, outliers, refinement, quality.
fn finish_kind<I: Iterator<Item = [f64; 3]>>(
    acc: EllipsoidAccumulator,
    repeats: usize,
    options: &Options,
    kind: FitKind,
    samples: &impl Fn() -> I,
    assess: &impl Fn(&Calibration, Option<Rule>) -> Assessment,
    kept: &impl KeptSamples,
) -> Result<(Calibration, Option<Rule>), Error> {
    // The calibration of an ellipsoid with B as asked (a median over the samples that `kept`
    // selects: a rule and the calibration it was measured with, or all), with the ellipsoid.
    let calibrate_from =
        |ellipsoid: Ellipsoid, kept: Option<(Rule, &Calibration)>| -> Result<(Calibration, Ellipsoid), Error> {
            let field = field_of(&ellipsoid, options.field, samples, kept);
            Ok((Calibration::from_ellipsoid(&ellipsoid, kind, options.matrix, field)?, ellipsoid))
        };
    let make = |acc: &EllipsoidAccumulator, kept: Option<(Rule, &Calibration)>| calibrate_from(acc.fit(kind)?, kept);
    let first = match make(&acc, None) {
        // A few samples far out can own the power sums (or overflow them): set them aside and
        // try again.
        Err(e @ (Error::NotAnEllipsoid { .. } | Error::Degenerate { .. } | Error::OutOfRange { .. }))
            if options.reject_outliers =>
        {
            outliers::screen_gross(&samples, options.skip_repeats)
                .and_then(|screened| make(&screened, None).ok())
                .ok_or(e)
        }
        other => other,
    };
    // When the kind's best-fitting quadric is not an ellipsoid (a partial cap whose noise bends
    // it open), a poorer kind's ellipsoid starts the refinement instead: the maximum-likelihood
    // fit needs a start, not an algebraic optimum.
    let mut from_poorer = false;
    let (mut cal, mut ellipsoid) = match first {
        Err(Error::NotAnEllipsoid { bad_axes, coverage: None }) if kind != FitKind::Offset => {
            let start = (options.refine != Refinement::Off)
                .then(|| poorer_kinds(kind).iter().find_map(|&k| calibrate_from(acc.fit(k).ok()?, None).ok()))
                .flatten();
            match start {
                Some(found) => {
                    from_poorer = true;
                    found
                }
                None => return Err(explain_not_an_ellipsoid(&acc, bad_axes, options, kind, assess)),
            }
        }
        other => other?,
    };
    let mut a = assess(&cal, None);
    let mut repeats = repeats;
    let mut rule = None;
    let after = a.after.finish(cal.field);
    if options.reject_outliers
        && after.count > 0
        && outliers::any_outside(after.count, after.mean, after.std, a.after.min(), a.after.max())
    {
        let refit = |acc: &EllipsoidAccumulator, rule: Rule, selector: &Calibration| make(acc, Some((rule, selector)));
        if let Some((found, found_rule, r)) =
            outliers::reject((cal, ellipsoid), after.count, repeats, &samples, options.skip_repeats, refit)
        {
            ((cal, ellipsoid), repeats, rule) = (found, r, Some(found_rule));
            a = assess(&cal, rule);
        }
    }
    let after = a.after.finish(cal.field);
    let refine = match options.refine {
        Refinement::Always => true,
        // A poorer kind's start is no optimum of this kind.
        Refinement::Auto if from_poorer => true,
        Refinement::Auto => refine::worth_refining(a.map.fraction(), after.std / after.mean, after.count),
        Refinement::Off => false,
    };
    if refine {
        let selector = cal;
        let refined = refine::refine(&ellipsoid, kind, &kept.kept(&selector, rule.as_ref()));
        (cal, ellipsoid) = calibrate_from(refined, rule.map(|r| (r, &selector)))?;
        // The outlier rule was measured in the old calibration's |h_c|: measure it again in the new one.
        if rule.is_some() {
            rule = Some(outliers::clip(&cal, after.count + a.outliers, &samples).0);
        }
        a = assess(&cal, rule);
    }
    let mean_radius = ellipsoid.mean_radius();
    let mut quality = a.quality(cal.fit, cal.field, options.min_coverage);
    check_representable(&cal, &quality)?;
    quality.repeats = repeats;
    quality.refined = refine;
    quality.uncertainty = cal.uncertainty_of(options.field, quality.coverage, &kept.kept(&cal, rule.as_ref())).ok();
    if options.field == FieldReference::Median && (cal.field / mean_radius - 1.0).abs() > 0.01 {
        quality.warnings.push(Warning::MedianFieldBiased { median: cal.field, mean_radius });
    }
    cal.quality = Some(quality);
    Ok((cal, rule))
}

/// The kinds with fewer parameters than `kind`, richest first.
fn poorer_kinds(kind: FitKind) -> &'static [FitKind] {
    match kind {
        FitKind::Full => &[FitKind::Diagonal, FitKind::Offset],
        FitKind::Diagonal => &[FitKind::Offset],
        FitKind::Offset => &[],
    }
}

/// The cv of the distance from the centre of points filling a ball uniformly: the distance r has
/// density 3r² on [0, 1], mean 3/4 and variance 3/80, so cv = √(3/80) / (3/4) ≈ 0.258. Samples on
/// a shell spread far less about their radius, points filling a volume at least as much (a
/// Gaussian blob: 0.42), so a calibration with |h_c| spread this much is refused, as not a shell.
pub const SOLID_BALL_CV: f64 = 0.258_198_889_747_161_1;

/// Why no ellipsoid fits: a sphere holds on far less coverage, so the coverage about a sphere
/// fit is the usual reason. If that coverage is enough, it is not the reason: the samples do
/// not lie on a shell (a sensor at rest).
fn explain_not_an_ellipsoid(
    acc: &EllipsoidAccumulator,
    bad_axes: u8,
    options: &Options,
    kind: FitKind,
    assess: &impl Fn(&Calibration, Option<Rule>) -> Assessment,
) -> Error {
    let sphere = acc
        .fit(FitKind::Offset)
        .and_then(|s| Calibration::from_ellipsoid(&s, FitKind::Offset, MatrixForm::Cholesky, 1.0));
    let Ok(sphere) = sphere else { return Error::NotAnEllipsoid { bad_axes, coverage: None } };
    let a = assess(&sphere, None);
    let (coverage, about) = (a.map.fraction(), a.after.finish(1.0));
    if coverage >= options.min_coverage.unwrap_or(quality::min_coverage(kind)) {
        return Error::NotAShell { coverage, spread: about.std / about.mean };
    }
    Error::NotAnEllipsoid { bad_axes, coverage: Some(coverage) }
}
