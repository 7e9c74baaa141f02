//! # magcal-core
//!
//! In-situ calibration of three-axis magnetometers. A sensor rotated in a constant field reads
//! points on an ellipsoid (offsets, unequal gains, non-orthogonal axes); the calibration
//!
//! ```text
//! h_c = M (h_r − b)        column vectors, M row-major, b subtracted first
//! ```
//!
//! maps them onto a sphere of radius B, so |h_c| = B whatever the orientation.
//!
//! ```
//! use magcal_core::{calibrate, Options};
//! # let samples: Vec<[f64; 3]> = (0..500).map(|i| {
//! #     let (z, t) = (1.0 - (2.0 * i as f64 + 1.0) / 500.0, i as f64 * 2.39996);
//! #     let r = (1.0 - z * z).sqrt();
//! #     [30.0 + 50.0 * r * t.cos(), -12.0 + 48.0 * r * t.sin(), 7.0 + 52.0 * z]
//! # }).collect();
//! let cal = calibrate(&samples, &Options::default())?;
//! let h = cal.apply(samples[0]);
//! assert!(((h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt() - cal.field).abs() < 1e-9);
//! # Ok::<(), magcal_core::Error>(())
//! ```
//!
//! ## Modules
//! Each is one concept; they import each other from their home modules, never through the
//! re-exports below, and without cycles (listed here from the bottom up).
//! - [`choice`]: the option enums and their names (fit kind, matrix form, field reference,
//!   tolerance, …).
//! - [`error`]: the one error type.
//! - [`metrics`]: |h| statistics (PTP, variance, …) and the coverage of the sphere.
//! - [`filter`]: the streaming moving average.
//! - [`executor`]: random-access samples, chunks, the passes on all cores.
//! - [`ellipsoid`]: the streaming accumulator and the algebraic fit (offset, diagonal, full).
//! - `residuals` (internal): the radial residuals of many samples at once, the block kernels
//!   that the refinement and the prediction share.
//! - [`refine`]: the maximum-likelihood refinement of the algebraic ellipsoid and its bias
//!   correction.
//! - [`uncertainty`]: the predicted error over the whole sphere, the parameters' uncertainty and
//!   what to turn next.
//! - [`quality`]: the figures and warnings of a calibration on its samples.
//! - [`model`]: the calibration h_c = M (h_r − b): construction, apply, assess.
//! - [`outliers`]: spikes, dropouts and bursts left out of the fit (residual clipping).
//! - [`fit`]: the geometric method: its options, the pipeline of `calibrate`, the automatic fit
//!   kind.
//! - [`validation`]: how a calibration does on samples it was not fitted on (in time order, by
//!   regions of directions).
//! - [`reference`](mod@reference): calibration against the field each reading should have read (a vehicle's
//!   attitude and a geomagnetic model): robust vector regression and its uncertainty.
//! - [`network`]: the paper's linear-network calibration (feature `alloc`).
//! - [`live`]: calibration while the readings arrive: re-fitted, judged, told when to stop
//!   (feature `alloc`).
//! - [`document`]: the calibration JSON and its writer (features `serde` + `alloc`).
//! - [`simulation`]: sensor model, trajectories and the truth-referenced judge (feature
//!   `simulation`).
//!
//! ## Features
//! - `std` (default): implies `alloc`, native float math.
//! - `alloc`: the 10×10 eigen-solve runs on faer; moving averages of any length; the median field;
//!   the network trainer.
//! - `serde`: serialisation of the figures and the option enums.
//! - `document`: the calibration JSON, its reader and its writer (implies `serde` and `alloc`).
//! - `simulation`: the ground-truth simulator (needs `alloc`; no std).
//!
//! Without `alloc` everything but the median field and heap buffers works, on nalgebra's
//! fixed-size matrices: accumulate, fit, reject outliers, refine, apply, assess, average.
//!
//! The passes over the samples work in blocks of 256, one array per axis, as vector code
//! compiled for the baseline CPU and for AVX2 and AVX-512 (picked at run time with `std`, by
//! the `multiversion` crate); every version gives the same bits.

#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![cfg_attr(docsrs, feature(doc_cfg))]

#[cfg(feature = "alloc")]
extern crate alloc;

mod block;
pub mod choice;
#[cfg(feature = "document")]
pub mod document;
pub mod ellipsoid;
pub mod error;
pub mod executor;
pub mod filter;
pub mod fit;
#[cfg(feature = "alloc")]
pub mod live;
mod math;
pub mod metrics;
pub mod model;
#[cfg(feature = "alloc")]
pub mod network;
pub mod outliers;
pub mod quality;
pub mod reference;
pub mod refine;
mod residuals;
#[cfg(feature = "simulation")]
pub mod simulation;
pub mod uncertainty;
pub mod validation;

pub use choice::{Choice, FieldReference, FitChoice, FitKind, MatrixForm, Method, Tolerance, UnknownName};
pub use ellipsoid::{Ellipsoid, EllipsoidAccumulator, EllipsoidAccumulatorF32};
pub use error::{Degeneracy, Error};
pub use executor::Samples;
pub use filter::MovingAverage;
pub use fit::{Options, calibrate, calibrate_iter, calibrate_samples};
pub use metrics::{CoverageMap, MagnitudeStats, Metrics};
pub use model::{Calibration, CalibrationF32};
pub use quality::{Quality, Warning, Warnings};
pub use refine::Refinement;
pub use uncertainty::Uncertainty;
