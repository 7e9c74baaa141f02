//! Validation: how a calibration does on samples it was not fitted on. In time order
//! ([`cross_validate`]: a calibration that memorised its samples does worse on a block it did
//! not see) and by regions of directions ([`hold_out_regions`]: a fit that extrapolates worse
//! than it predicts misses the half of the directions held out). [`validate`] runs both;
//! [`Validation::warning`] is what they say of the calibration.

#[cfg(feature = "alloc")]
use crate::choice::{FitChoice, FitKind};
#[cfg(feature = "alloc")]
use crate::error::Error;
#[cfg(feature = "alloc")]
use crate::executor::Samples;
#[cfg(feature = "alloc")]
use crate::fit::{Options, Subset, calibrate_samples};
#[cfg(feature = "alloc")]
use crate::model::Calibration;
#[cfg(feature = "alloc")]
use crate::outliers;
use crate::quality::Warning;

/// How a calibration's predicted error fares where its samples did not go ([`hold_out_regions`]):
/// each half of the directions held out in turn, the other half calibrated alone, and its error
/// on the held-out samples set against what that calibration predicted there.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RegionCheck {
    /// Regions held out and judged.
    pub regions: usize,
    /// Held-out samples judged.
    pub samples: usize,
    /// RMS over the held-out samples of the error of |h_c| under the calibration fitted without
    /// their region, beyond the whole calibration's own residual there (sample units).
    pub observed: f64,
    /// RMS of the error those calibrations predicted for the same samples (sample units).
    pub predicted: f64,
    /// `observed` / `predicted`: above [`MISSED_BY`] the prediction is flagged as too low.
    pub ratio: f64,
}

/// How many times its prediction a held-out region's error may be before the prediction is
/// flagged as too low ([`RegionCheck::ratio`]).
pub const MISSED_BY: f64 = 2.0;

/// How a calibration does on samples it was not fitted on ([`cross_validate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Validation {
    /// Contiguous blocks the log was cut into.
    pub folds: usize,
    /// Blocks whose complement could be calibrated (the others are left out of the figures).
    pub fitted: usize,
    /// RMS over the held-out samples of |h_c| − B, each block under the calibration fitted on
    /// the other blocks (sample units; outliers left out, as in-sample).
    pub rms_error: f64,
    /// The same samples' cv of |h_c| (std / mean), pooled over the blocks.
    pub cv: f64,
    /// Held-out samples judged.
    pub samples: usize,
    /// The regions of directions held out ([`hold_out_regions`]); `None` when none could be.
    #[cfg_attr(feature = "serde", serde(default))]
    pub regions: Option<RegionCheck>,
}

/// Samples `0..start` and `end..` of a slice: a log with one block left out.
#[cfg(feature = "alloc")]
struct WithoutBlock<'a> {
    samples: &'a [[f64; 3]],
    start: usize,
    end: usize,
}

#[cfg(feature = "alloc")]
impl Samples for WithoutBlock<'_> {
    fn len(&self) -> usize {
        self.samples.len() - (self.end - self.start)
    }
    fn get(&self, i: usize) -> [f64; 3] {
        if i < self.start { self.samples[i] } else { self.samples[i + self.end - self.start] }
    }
}

/// Cross-validation in time order: the log cut into `folds` contiguous blocks, each judged by
/// the calibration `options` fits on the others. A calibration that only memorised its samples
/// (a narrow cap, a distortion that moves with time) does worse on the block it did not see than
/// in-sample. `folds` calibrations; blocks too short to judge (fewer than 10 samples) or whose
/// complement cannot be calibrated are left out (`fitted` says how many were not).
#[cfg(feature = "alloc")]
pub fn cross_validate(samples: &[[f64; 3]], options: &Options, folds: usize) -> Result<Validation, Error> {
    if folds < 2 {
        return Err(Error::InvalidOption { name: "folds", expected: "at least 2 blocks" });
    }
    let n = samples.len();
    let (mut fitted, mut count, mut square_error, mut square_cv) = (0, 0usize, 0.0, 0.0);
    let mut failure = None;
    for k in 0..folds {
        let (start, end) = (k * n / folds, (k + 1) * n / folds);
        if end - start < 10 {
            continue;
        }
        let rest = WithoutBlock { samples, start, end };
        let cal = match calibrate_samples(&rest, options) {
            Ok(cal) => cal,
            Err(e) => {
                failure = failure.or(Some(e));
                continue;
            }
        };
        let held_out = &samples[start..end];
        let q = outliers::assess_without_outliers(&cal, held_out, options.min_coverage).1;
        let m = q.after;
        if m.count == 0 {
            continue;
        }
        fitted += 1;
        count += m.count;
        square_error += m.count as f64 * m.rms_error * m.rms_error;
        square_cv += m.count as f64 * m.cv() * m.cv();
    }
    if count == 0 {
        return Err(failure.unwrap_or(Error::TooFewSamples { got: n, need: 10 * folds, fit: FitKind::Full }));
    }
    Ok(Validation {
        folds,
        fitted,
        rms_error: crate::math::sqrt(square_error / count as f64),
        cv: crate::math::sqrt(square_cv / count as f64),
        samples: count,
        regions: None,
    })
}

/// Fewest samples a region needs to be held out and judged.
pub const MIN_REGION_SAMPLES: usize = 10;

/// Validates `cal` (fitted on `samples` under `options`) both ways: in time order
/// ([`cross_validate`], `folds` blocks) and by regions of directions ([`hold_out_regions`]).
/// What it says of the calibration is [`Validation::warning`].
#[cfg(feature = "alloc")]
pub fn validate(samples: &[[f64; 3]], options: &Options, folds: usize, cal: &Calibration) -> Result<Validation, Error> {
    let mut validation = cross_validate(samples, options, folds)?;
    validation.regions = hold_out_regions(samples, options, cal);
    Ok(validation)
}

impl Validation {
    /// The warning this validation gives a calibration covering `coverage` of the sphere: held-out
    /// regions that missed their predicted error by more than [`MISSED_BY`] make its prediction
    /// [`Warning::Uncertain`], which the front ends refuse unless forced; `None` otherwise.
    pub fn warning(&self, coverage: f64) -> Option<Warning> {
        let r = self.regions?;
        // A NaN ratio (nothing predicted) is a miss too.
        let missed = !(r.ratio <= MISSED_BY);
        missed.then_some(Warning::Uncertain {
            doubt: crate::uncertainty::Doubt::MissedHeldOut { ratio: r.ratio, regions: r.regions },
            coverage,
        })
    }
}

/// Regions of directions held out in turn. The calibrated directions of `cal` are cut in half
/// at the median along each principal axis of their scatter (for a cap, one axis is its centre):
/// six halves. Each half with at least [`MIN_REGION_SAMPLES`] samples is held out; the other half
/// is calibrated alone with `cal`'s fit kind, and on the held-out samples its |h_c| error beyond
/// `cal`'s own residual there is set against the error it predicted for their directions
/// ([`Uncertainty::error_at`](crate::uncertainty::Uncertainty::error_at)): a fit that extrapolates worse than it says misses its half by
/// more than its prediction. Six calibrations on half the samples. `None` when no half could be
/// judged.
///
/// What it cannot see: an error that comes from outside the samples (a field that differs
/// where the sensor was turned next, a rest in another place) shows in no half of them.
#[cfg(feature = "alloc")]
pub fn hold_out_regions(samples: &[[f64; 3]], options: &Options, cal: &Calibration) -> Option<RegionCheck> {
    use nalgebra::{Matrix3, SymmetricEigen, Vector3};
    let unit = |h: [f64; 3]| {
        let v = cal.apply(h);
        let r = crate::math::norm(v);
        (r > 0.0).then(|| [v[0] / r, v[1] / r, v[2] / r])
    };
    let directions: alloc::vec::Vec<Option<[f64; 3]>> = samples.iter().map(|&h| unit(h)).collect();
    let mut scatter = Matrix3::<f64>::zeros();
    for u in directions.iter().flatten() {
        let u = Vector3::from(*u);
        scatter += u * u.transpose();
    }
    let axes = SymmetricEigen::new(scatter).eigenvectors;
    // Each principal axis splits the directions at its median: six halves, each held out in turn.
    let coordinates: alloc::vec::Vec<Option<Vector3<f64>>> =
        directions.iter().map(|u| u.map(|u| axes.transpose() * Vector3::from(u))).collect();
    let medians: [f64; 3] = core::array::from_fn(|k| {
        let mut c: alloc::vec::Vec<f64> = coordinates.iter().flatten().map(|d| d[k]).collect();
        c.sort_unstable_by(f64::total_cmp);
        c.get(c.len() / 2).copied().unwrap_or(0.0)
    });
    let in_region =
        |i: usize, g: usize| coordinates[i].is_some_and(|d| (d[g / 2] >= medians[g / 2]) == g.is_multiple_of(2));
    // Samples far off the whole calibration's shell (spikes) are not judged: they say nothing
    // of the extrapolation.
    let noise = cal.quality.as_ref().map_or(f64::INFINITY, |q| q.after.rms_error);
    let options = Options { fit: FitChoice::from(cal.fit), ..*options };
    let (mut judged, mut fitted, mut observed, mut predicted) = (0usize, 0usize, 0.0, 0.0);
    for g in 0..6 {
        let inside: alloc::vec::Vec<usize> = (0..samples.len()).filter(|&i| in_region(i, g)).collect();
        if inside.len() < MIN_REGION_SAMPLES {
            continue;
        }
        let rest = Subset { samples, index: (0..samples.len()).filter(|&i| !in_region(i, g)).collect() };
        let Ok(other) = calibrate_samples(&rest, &options) else { continue };
        let Some(u) = other.quality.as_ref().and_then(|q| q.uncertainty) else { continue };
        let affine = other.affine();
        let (mut excess, mut expected, mut count) = (0.0, 0.0, 0usize);
        for &i in &inside {
            let h = samples[i];
            let own = crate::math::norm(cal.apply(h)) - cal.field;
            if !(own.abs() <= 6.0 * noise) {
                continue;
            }
            let e = crate::math::norm(other.apply(h)) - other.field;
            let v = other.apply(h);
            let r = crate::math::norm(v);
            let sd = if r > 0.0 { u.error_at(&affine, [v[0] / r, v[1] / r, v[2] / r]) } else { f64::NAN };
            if !sd.is_finite() {
                continue;
            }
            excess += e * e - own * own;
            expected += sd * sd;
            count += 1;
        }
        if count == 0 {
            continue;
        }
        fitted += 1;
        judged += count;
        observed += excess;
        predicted += expected;
    }
    if fitted == 0 {
        return None;
    }
    let observed = crate::math::sqrt(observed.max(0.0) / judged as f64);
    let predicted = crate::math::sqrt(predicted / judged as f64);
    Some(RegionCheck { regions: fitted, samples: judged, observed, predicted, ratio: observed / predicted })
}
