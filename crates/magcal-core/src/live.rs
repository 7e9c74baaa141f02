//! Calibration while the readings arrive: samples pushed in as a sensor is turned, re-fitted on
//! everything so far, and judged, so that the turning can stop as soon as the predicted error
//! over the whole sphere is within the tolerance (feature `alloc`).
//!
//! Every fit is the geometric calibration of all the samples pushed so far, run on the calling
//! thread alone ([`crate::fit::calibrate_iter`]: a session shares the machine with the source it
//! reads), which gives the same bits as [`crate::fit::calibrate`]: the calibration a session ends
//! with is, to the bit, the one a later `calibrate` of the same samples gives.
//! Re-fitting costs a pass over every sample; [`LiveCalibrator::push`] re-fits only when the
//! samples have grown by [`GROWTH`] since the last fit, which bounds the fitting to about nine
//! fits' worth of work per sample however the stream is cut into pushes. A front end that
//! re-fits on a clock instead calls [`LiveCalibrator::extend`] and [`LiveCalibrator::refit`], or,
//! fitting on another thread, keeps the samples itself and [`Verdict::record`]s each [`fit`].

use alloc::vec::Vec;

use crate::error::Error;
use crate::fit::{Options, calibrate_iter};
use crate::model::Calibration;
use crate::uncertainty::{Guidance, Uncertainty};

/// [`LiveCalibrator::push`] re-fits once the samples outnumber those of the last fit by this
/// fraction (1/8): the fits' sizes then grow geometrically, and their total is about 1/GROWTH + 1
/// = 9 times the final count.
pub const GROWTH: f64 = 0.125;

/// The fewest samples [`LiveCalibrator::push`] fits: 10, the parameters of the full ellipsoid.
pub const FIRST_FIT: usize = 10;

/// Successive fits, each on more samples than the one before, that must all be within the
/// tolerance for [`LiveCalibrator::done`]: 2. The predicted error of one fit is itself a draw,
/// and stopping at the first fit within the tolerance picks the draws that came out low. Measured
/// on 150 simulated tumbling runs each (1 nT noise, re-fitted every 25 samples, tolerance 0.5
/// and 1 nT): with one fit, 1–2 % of the sessions stopped with a true error over the whole sphere
/// above twice the tolerance (at most 2.9 times); with two, none (at most 1.9 times), for 25
/// samples more at the median.
pub const CONFIRMING_FITS: usize = 2;

/// The fit a session makes of its samples: the geometric calibration ([`calibrate_iter`], the
/// same bits as [`crate::fit::calibrate`]) on the calling thread alone, because a session shares
/// the machine with the source it reads.
pub fn fit(samples: &[[f64; 3]], options: &Options) -> Result<Calibration, Error> {
    calibrate_iter(samples.iter().copied(), options)
}

/// What the fits so far say: the latest, and how many in a row, on growing samples, were within
/// the tolerance. [`LiveCalibrator`] keeps one; a front end that fits elsewhere (on another
/// thread) keeps its own and [`record`](Self::record)s each fit.
#[derive(Debug, Clone, Default)]
pub struct Verdict {
    /// The last fit, on the first `fitted` samples.
    latest: Option<Result<Calibration, Error>>,
    fitted: usize,
    /// Successive fits on growing samples within the tolerance, up to the latest.
    within: usize,
}

impl Verdict {
    /// No fit yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes in a fit of the first `samples` samples of the session.
    pub fn record(&mut self, fit: Result<Calibration, Error>, samples: usize) {
        // The same samples again give the same fit: it confirms nothing.
        if self.latest.is_none() || samples > self.fitted {
            self.within = if accepted(&fit) { self.within + 1 } else { 0 };
        }
        self.fitted = samples;
        self.latest = Some(fit);
    }

    /// How many samples the latest fit used (the first ones of the session).
    pub fn fitted(&self) -> usize {
        self.fitted
    }

    /// The latest fit: `None` before the first, else the calibration or why there is none yet
    /// (too few samples, a plane, …).
    pub fn latest(&self) -> Option<Result<&Calibration, &Error>> {
        self.latest.as_ref().map(Result::as_ref)
    }

    /// The latest fit's predicted error over the whole sphere and the parameters' uncertainty.
    pub fn uncertainty(&self) -> Option<&Uncertainty> {
        self.latest.as_ref()?.as_ref().ok()?.quality.as_ref()?.uncertainty.as_ref()
    }

    /// What to turn next, by the latest fit (no turns before a fit).
    pub fn guidance(&self) -> Guidance {
        self.uncertainty().map(|u| u.guidance).unwrap_or_default()
    }

    /// True when the latest fit is one the front ends accept without `--force` (its predicted
    /// error over the whole sphere known and within the tolerance), and so were the fits before
    /// it, [`CONFIRMING_FITS`] in all, each on fewer samples.
    pub fn done(&self) -> bool {
        self.within >= CONFIRMING_FITS
    }

    /// True when the latest fit alone is within the tolerance (see [`done`](Self::done)).
    pub fn within_tolerance(&self) -> bool {
        self.within > 0
    }
}

/// A calibration session: the samples so far and the [`Verdict`] of the fits.
#[derive(Debug, Clone)]
pub struct LiveCalibrator {
    options: Options,
    samples: Vec<[f64; 3]>,
    verdict: Verdict,
}

impl LiveCalibrator {
    /// A session calibrating with `options` (checked here); the stop is
    /// [`Options::tolerance`].
    pub fn new(options: Options) -> Result<Self, Error> {
        options.validate()?;
        Ok(Self { options, samples: Vec::new(), verdict: Verdict::new() })
    }

    /// The options every fit uses.
    pub fn options(&self) -> &Options {
        &self.options
    }

    /// Adds raw samples (sample units) and re-fits when they have grown by [`GROWTH`] since the
    /// last fit (and number at least [`FIRST_FIT`]). Returns whether it re-fitted.
    pub fn push(&mut self, samples: &[[f64; 3]]) -> bool {
        self.extend(samples);
        let fitted = self.verdict.fitted();
        let due = (fitted as f64 * (1.0 + GROWTH)).max(FIRST_FIT as f64);
        let grown = self.samples.len() as f64 >= due && self.samples.len() > fitted;
        if grown {
            let _ = self.refit();
        }
        grown
    }

    /// Adds raw samples without fitting.
    pub fn extend(&mut self, samples: &[[f64; 3]]) {
        self.samples.extend_from_slice(samples);
    }

    /// Fits every sample so far (one [`fit`], on this thread) and keeps the result as the latest.
    pub fn refit(&mut self) -> Result<&Calibration, &Error> {
        self.verdict.record(fit(&self.samples, &self.options), self.samples.len());
        self.verdict.latest().expect("recorded above")
    }

    /// The samples pushed so far, in order.
    pub fn samples(&self) -> &[[f64; 3]] {
        &self.samples
    }

    /// What the fits so far say.
    pub fn verdict(&self) -> &Verdict {
        &self.verdict
    }

    /// How many samples the latest fit used (the first ones of [`samples`](Self::samples)).
    pub fn fitted(&self) -> usize {
        self.verdict.fitted()
    }

    /// The latest fit (see [`Verdict::latest`]).
    pub fn latest(&self) -> Option<Result<&Calibration, &Error>> {
        self.verdict.latest()
    }

    /// The latest fit's predicted error over the whole sphere and the parameters' uncertainty.
    pub fn uncertainty(&self) -> Option<&Uncertainty> {
        self.verdict.uncertainty()
    }

    /// What to turn next, by the latest fit (no turns before a fit).
    pub fn guidance(&self) -> Guidance {
        self.verdict.guidance()
    }

    /// See [`Verdict::done`].
    pub fn done(&self) -> bool {
        self.verdict.done()
    }

    /// See [`Verdict::within_tolerance`].
    pub fn within_tolerance(&self) -> bool {
        self.verdict.within_tolerance()
    }
}

/// A fit the front ends accept without `--force`.
fn accepted(fit: &Result<Calibration, Error>) -> bool {
    fit.as_ref().ok().and_then(|c| c.quality.as_ref()).is_some_and(|q| q.warnings.refusal().is_none())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::calibrate;

    /// A Fibonacci sphere of `n` points on an ellipsoid with an offset, and a small ripple of
    /// noise so that the predicted error is not zero.
    fn ellipsoid(n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let [x, y, z] = crate::metrics::fibonacci_direction(i, n);
                let noise = 0.01 * libm::sin(i as f64 * 12.9898);
                [30.0 + (50.0 + noise) * x, -12.0 + (48.0 + noise) * y, 7.0 + (52.0 + noise) * z]
            })
            .collect()
    }

    #[test]
    fn the_latest_fit_is_calibrate_on_the_samples_so_far() {
        let samples = ellipsoid(4000);
        let mut live = LiveCalibrator::new(Options::default()).unwrap();
        let mut fits = 0;
        for chunk in samples.chunks(7) {
            fits += usize::from(live.push(chunk));
        }
        let n = live.fitted();
        assert!(n > 4000 / 2 && n <= 4000, "{n}");
        let expected = calibrate(&samples[..n], &Options::default()).unwrap();
        assert_eq!(live.latest().unwrap().unwrap(), &expected);
        // Geometric growth: about log(4000 / 10) / log(1.125) fits, not one per push.
        assert!(fits <= 60, "{fits} fits");
        assert!(live.done());
        assert!(live.uncertainty().unwrap().rms < 0.25);
    }

    #[test]
    fn done_takes_two_fits_within_the_tolerance_on_growing_samples() {
        let samples = ellipsoid(4000);
        let mut live = LiveCalibrator::new(Options::default()).unwrap();
        live.extend(&samples[..2000]);
        live.refit().unwrap();
        assert!(live.within_tolerance() && !live.done());
        // The same samples again confirm nothing.
        live.refit().unwrap();
        assert!(!live.done());
        live.extend(&samples[2000..]);
        live.refit().unwrap();
        assert!(live.done());
    }

    #[test]
    fn too_few_samples_are_not_done() {
        let mut live = LiveCalibrator::new(Options::default()).unwrap();
        assert!(!live.push(&ellipsoid(5)));
        assert!(live.latest().is_none() && !live.done());
        assert!(live.refit().is_err());
        assert!(!live.done());
        assert!(live.guidance().turns.iter().all(Option::is_none));
    }
}
