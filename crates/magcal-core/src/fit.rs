//! The geometric calibration: its [`Options`] and the pipeline that [`calibrate`] runs.
//!
//! 1. optional moving average ([`Options::window`]);
//! 2. the power sums of every sample, repeats of the one before left out ([`EllipsoidAccumulator`]);
//! 3. the algebraic ellipsoid fit, M and b from it, B as asked;
//! 4. outliers left out and the ellipsoid refitted until the kept set settles ([`crate::outliers`]);
//! 5. the maximum-likelihood refinement when it can matter ([`crate::refine`]);
//! 6. the figures and warnings over every sample ([`crate::quality`]).
//!
//! With `std` the passes over random-access samples run on all cores; the results are the same
//! to the bit as the serial passes over an iterator.

use crate::block::Block;
use crate::choice::{FieldReference, FitKind, MatrixForm};
use crate::ellipsoid::{Ellipsoid, EllipsoidAccumulator};
use crate::error::Error;
use crate::executor::{self, ChunkIter, Samples};
use crate::model::Calibration;
use crate::outliers::{self, Rule};
use crate::quality::{self, Assessment, Warning};
use crate::refine::{self, Refinement};

/// Settings of the geometric calibration. `Options::default()` is a full fit with Cholesky M
/// onto the mean radius, no averaging, repeats skipped, outliers left out, refinement when it
/// can matter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Ellipsoid kind. Default [`FitKind::Full`].
    pub fit: FitKind,
    /// Form of M. Default [`MatrixForm::Cholesky`].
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
    /// ([`quality::min_coverage`]: full 0.5, diagonal 0.35, offset 0.2).
    pub min_coverage: Option<f64>,
    /// Leave out of the fit and of the figures samples whose calibrated magnitude lies farther
    /// from the others' than Gaussian noise goes ([`outliers::sigmas`] standard deviations),
    /// refitting until the kept set settles (see [`crate::outliers`]); warned about. Default true.
    pub reject_outliers: bool,
    /// Refine the algebraic ellipsoid to the maximum-likelihood one under radial noise
    /// ([`crate::refine`]). Default [`Refinement::Auto`]: when the coverage is below 1 or the
    /// cv of |h_c| exceeds 1/√n (see [`refine::worth_refining`]).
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
        fit: FitKind::Full,
        matrix: MatrixForm::Cholesky,
        field: FieldReference::MeanRadius,
        window: 0,
        skip_repeats: true,
        min_coverage: None,
        reject_outliers: true,
        refine: Refinement::Auto,
    };

    /// Checks every setting; [`calibrate`] calls it first.
    pub fn validate(&self) -> Result<(), Error> {
        validate_field(self.field)?;
        validate_min_coverage(self.min_coverage)?;
        validate_window(self.window)
    }
}

/// Checks a reference field (shared with the network's options).
pub(crate) fn validate_field(field: FieldReference) -> Result<(), Error> {
    // |h_c|² must be representable for the figures: B below about 1.3e154.
    if let FieldReference::Value(b) = field
        && !(b > 0.0 && (b * b).is_finite())
    {
        return Err(Error::InvalidOption {
            name: "field",
            expected: "a field magnitude > 0 whose square is finite (below 1e154)",
        });
    }
    #[cfg(not(feature = "alloc"))]
    if field == FieldReference::Median {
        return Err(Error::InvalidOption { name: "field", expected: "not median without alloc" });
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

/// Calibrates a slice of raw samples (sample units, any). See [`calibrate_samples`].
pub fn calibrate(samples: &[[f64; 3]], options: &Options) -> Result<Calibration, Error> {
    calibrate_samples(samples, options)
}

/// Calibrates random-access samples by the geometric method (the steps in the [module
/// documentation](self)). With `std` the passes run on all cores; the result is the same to the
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
    let n = samples.len();
    let chunk = |start: usize, end| {
        let previous = (start > 0).then(|| samples.get(start - 1));
        accumulate_chunk((start..end).map(|i| samples.get(i)), start, previous, options.skip_repeats)
    };
    let mut sums = Sums::default();
    executor::in_chunks(n, chunk, |part| {
        sums.merge(part);
    });
    let (acc, repeats) = sums.total()?;
    let assess = |cal: &Calibration, rule: Option<Rule>| {
        quality::assess_indexed(cal.matrix, cal.offset, samples, &outliers::drop_marked(cal, rule))
    };
    finish(acc, repeats, options, || (0..n).map(|i| samples.get(i)), assess)
}

/// Calibrates raw samples from an iterator; the same result to the bit as [`calibrate_samples`]
/// on the same samples. The iterator is cloned and walked once per pass: the accumulation, the
/// figures and the two passes of the uncertainty, and on top of those every outlier-clipping
/// round and refinement step, with the bias correction's one or two (9 walks on a clean 60 %
/// cap of 20,000 samples, 23 with one spike:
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
    finish(acc, repeats, options, || samples.clone(), assess).map(|(cal, _)| cal)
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
fn accumulate_chunk<I: Iterator<Item = [f64; 3]>>(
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

/// Fit, M, B, outliers, refinement, quality: the steps after the accumulation.
fn finish<I: Iterator<Item = [f64; 3]>>(
    acc: EllipsoidAccumulator,
    repeats: usize,
    options: &Options,
    samples: impl Fn() -> I,
    assess: impl Fn(&Calibration, Option<Rule>) -> Assessment,
) -> Result<(Calibration, Option<Rule>), Error> {
    // The calibration of an ellipsoid with B as asked (a median over the samples that `kept`
    // selects: a rule and the calibration it was measured with, or all), with the ellipsoid.
    let calibrate_from = |ellipsoid: Ellipsoid,
                          kept: Option<(Rule, &Calibration)>|
     -> Result<(Calibration, Ellipsoid), Error> {
        let field = match options.field {
            FieldReference::MeanRadius => ellipsoid.mean_radius(),
            FieldReference::Value(b) => b,
            #[cfg(feature = "alloc")]
            FieldReference::Median => match kept {
                Some((rule, selector)) => crate::metrics::median_norm(outliers::kept(samples(), selector, Some(&rule))),
                None => crate::metrics::median_norm(samples()),
            },
            #[cfg(not(feature = "alloc"))]
            FieldReference::Median => {
                let _ = kept;
                unreachable!("validate() refuses the median without alloc")
            }
        };
        Ok((Calibration::from_ellipsoid(&ellipsoid, options.fit, options.matrix, field)?, ellipsoid))
    };
    let make =
        |acc: &EllipsoidAccumulator, kept: Option<(Rule, &Calibration)>| calibrate_from(acc.fit(options.fit)?, kept);
    let first = match make(&acc, None) {
        // A few samples far out can own the power sums: set them aside and try again.
        Err(e @ (Error::NotAnEllipsoid { .. } | Error::Degenerate { .. })) if options.reject_outliers => {
            outliers::screen_gross(&samples, options.skip_repeats)
                .and_then(|screened| make(&screened, None).ok())
                .ok_or(e)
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
        Refinement::Auto => refine::worth_refining(a.map.fraction(), after.std / after.mean, after.count),
        Refinement::Off => false,
    };
    if refine {
        let selector = cal;
        let refined = refine::refine(&ellipsoid, options.fit, || outliers::kept(samples(), &selector, rule.as_ref()));
        (cal, ellipsoid) = calibrate_from(refined, rule.map(|r| (r, &selector)))?;
        // The outlier rule was measured in the old calibration's |h_c|: measure it again in the new one.
        if rule.is_some() {
            rule = Some(outliers::clip(&cal, after.count + a.outliers, &samples).0);
        }
        a = assess(&cal, rule);
    }
    let mean_radius = ellipsoid.mean_radius();
    let mut quality = a.quality(cal.fit, cal.field, options.min_coverage);
    let model = cal.matrix.iter().flatten().chain(&cal.offset).chain([&cal.field]);
    if !model.copied().all(f64::is_finite) {
        return Err(Error::SolverFailed {
            step: "the calibration (M, b or B is not finite: the samples' magnitude is beyond what the fit represents; rescale them)",
        });
    }
    if !(quality.after.mean.is_finite() && quality.after.std.is_finite()) {
        return Err(Error::SolverFailed {
            step: "the figures (the calibrated magnitudes overflow: the samples or the field are too large; rescale them)",
        });
    }
    // Whatever the fit kind, a calibration whose magnitudes spread as much as a solid ball's
    // explains nothing: the samples fill a volume (a sensor at rest, noise about one reading).
    if !(quality.after.cv() < SOLID_BALL_CV) {
        return Err(Error::NotAShell { coverage: quality.coverage, spread: quality.after.cv() });
    }
    quality.repeats = repeats;
    quality.refined = refine;
    quality.uncertainty =
        cal.uncertainty(options.field, || outliers::kept_indexed(samples(), &cal, rule.as_ref())).ok();
    if options.field == FieldReference::Median && (cal.field / mean_radius - 1.0).abs() > 0.01 {
        quality.warnings.push(Warning::MedianFieldBiased { median: cal.field, mean_radius });
    }
    cal.quality = Some(quality);
    Ok((cal, rule))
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
    assess: &impl Fn(&Calibration, Option<Rule>) -> Assessment,
) -> Error {
    let sphere = acc
        .fit(FitKind::Offset)
        .and_then(|s| Calibration::from_ellipsoid(&s, FitKind::Offset, MatrixForm::Cholesky, 1.0));
    let Ok(sphere) = sphere else { return Error::NotAnEllipsoid { bad_axes, coverage: None } };
    let a = assess(&sphere, None);
    let (coverage, about) = (a.map.fraction(), a.after.finish(1.0));
    if coverage >= options.min_coverage.unwrap_or(quality::min_coverage(options.fit)) {
        return Error::NotAShell { coverage, spread: about.std / about.mean };
    }
    Error::NotAnEllipsoid { bad_axes, coverage: Some(coverage) }
}
