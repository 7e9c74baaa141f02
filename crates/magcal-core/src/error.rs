//! The one error type of the core. Every variant carries the numbers a user needs to act on it.

use core::fmt;

use crate::choice::{FitKind, NameList, UnknownName};

/// Why a calibration could not be computed.
///
/// Messages are written for the person holding the sensor: what was given, what was needed,
/// and which check failed by how much.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// Fewer (distinct) samples than the fit kind has unknowns.
    TooFewSamples {
        /// Samples given.
        got: usize,
        /// Samples the fit needs at least.
        need: usize,
        /// The fit kind asked for.
        fit: FitKind,
    },
    /// A sample holds NaN or an infinity.
    NonFinite {
        /// 0-based position of the sample in the input.
        index: usize,
    },
    /// The samples do not span the three dimensions the fit needs.
    Degenerate {
        /// What shape the samples have.
        shape: Degeneracy,
        /// The measured ratio that failed: thickness / extent of the point cloud
        /// (square root of the smallest to largest covariance eigenvalue).
        ratio: f64,
        /// The limit it had to exceed.
        limit: f64,
    },
    /// The best-fitting quadric is not an ellipsoid (a hyperboloid, a cylinder, or empty).
    NotAnEllipsoid {
        /// How many of the three principal axes have the wrong sign or are zero.
        bad_axes: u8,
        /// Coverage (0..=1) of the directions about the centre of a sphere fit to the same
        /// samples, when one could be made: the usual reason for a failed ellipsoid.
        coverage: Option<f64>,
    },
    /// The samples fill a volume instead of lying on a shell: what a sensor at rest reads (its
    /// noise around one point), which no ellipsoid explains. Either no ellipsoid fits although
    /// the directions about a sphere fit cover enough of the sphere, or the calibrated
    /// magnitudes spread at least as much as a solid ball's (`fit::SOLID_BALL_CV`).
    NotAShell {
        /// Coverage (0..=1) of the directions about the centre of the fit.
        coverage: f64,
        /// RMS deviation of the distance from that centre, relative to the mean distance.
        spread: f64,
    },
    /// The samples spread over more (or less) than the fit's fourth-power sums hold exactly in
    /// f64 ([`crate::ellipsoid::SPREAD_RANGE`]): their units are far from any sensor's.
    OutOfRange {
        /// RMS spread of the samples about their mean, in their units (infinite when the sums
        /// overflowed).
        spread: f64,
        /// The spreads the fit takes, [low, high].
        range: [f64; 2],
    },
    /// The numeric solver failed (should not happen on finite input; reported, never hidden).
    SolverFailed {
        /// Which step failed.
        step: &'static str,
    },
    /// An option is out of its range or not available in this build.
    InvalidOption {
        /// The option's name as the front ends spell it.
        name: &'static str,
        /// What is expected.
        expected: &'static str,
    },
    /// A moving-average window longer than the log it averages.
    WindowTooLong {
        /// The window, in samples.
        window: usize,
        /// The samples of the log.
        samples: usize,
    },
    /// A name that is none of an option's values (`fit=ful`).
    UnknownName(UnknownName),
    /// An output slice is not as long as the input slice.
    LengthMismatch {
        /// Samples in the input.
        input: usize,
        /// Room in the output.
        output: usize,
    },
    /// A calibration document (the JSON) that is not a usable calibration.
    InvalidDocument {
        /// The key that failed the check.
        key: &'static str,
        /// What it must hold.
        expected: &'static str,
    },
}

impl From<UnknownName> for Error {
    fn from(e: UnknownName) -> Self {
        Error::UnknownName(e)
    }
}

/// The shape of a point cloud too flat or too small to calibrate from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degeneracy {
    /// All samples (nearly) equal: the sensor did not move.
    Stationary,
    /// The samples lie on a line.
    Line,
    /// The samples lie in a plane (for example a rotation about one axis only).
    Plane,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::TooFewSamples { got, need, fit } => {
                write!(f, "too few samples: {got} distinct samples given, the {fit} fit needs at least {need}")
            }
            Error::NonFinite { index } => {
                write!(f, "sample {index} is not finite (NaN or infinity)")
            }
            Error::Degenerate { shape, ratio, limit } => {
                let what = match shape {
                    Degeneracy::Stationary => "the sensor did not move: all samples are equal",
                    Degeneracy::Line => "the samples lie on a line",
                    Degeneracy::Plane => "the samples lie in a plane (rotate the sensor about more than one axis)",
                };
                write!(f, "degenerate geometry: {what} (thickness/extent {ratio:.3e}, needs > {limit:.0e})")
            }
            Error::NotAnEllipsoid { bad_axes, coverage } => {
                write!(f, "the best-fitting quadric is not an ellipsoid ({bad_axes} of 3 axes have the wrong sign)")?;
                match coverage {
                    Some(c) => write!(
                        f,
                        ": about a sphere fit the samples cover only {:.0}% of the sphere of directions; \
                         rotate the sensor through more orientations",
                        c * 100.0
                    ),
                    None => f.write_str(": the samples cover too little of the sphere or hold outliers"),
                }
            }
            Error::NotAShell { coverage, spread } => write!(
                f,
                "the samples do not lie on an ellipsoid shell: about the fit their directions cover {:.0}% of the \
                 sphere, yet their distance from its centre varies by {:.0}% (RMS), as much as points filling a ball; \
                 a sensor at rest reads only its noise around one point: rotate it through many orientations",
                coverage * 100.0,
                spread * 100.0
            ),
            Error::OutOfRange { spread, range: [low, high] } => {
                write!(
                    f,
                    "the samples spread over {spread:.1e} units, outside the {low:.0e} to {high:.0e} the fit computes exactly: rescale them (to nT or uT, say)"
                )
            }
            Error::SolverFailed { step } => write!(f, "numerical failure in {step}"),
            Error::InvalidOption { name, expected } => {
                write!(f, "invalid option {name}: expected {expected}")
            }
            Error::WindowTooLong { window, samples } => write!(
                f,
                "the moving-average window of {window} samples is longer than the log's {samples} samples: expected a \
                 window of at most the log's length (check the window and the rate)"
            ),
            Error::UnknownName(e) => write!(f, "invalid option {}: expected one of {}", e.option, NameList(e.names)),
            Error::LengthMismatch { input, output } => {
                write!(f, "output has room for {output} samples, the input holds {input}: expected equal lengths")
            }
            Error::InvalidDocument { key, expected } => {
                write!(f, "not a usable calibration: \"{key}\" must be {expected}")
            }
        }
    }
}

impl core::error::Error for Error {}
