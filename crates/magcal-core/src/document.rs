//! The calibration JSON: the contract between the CLI, Python and firmware.
//!
//! ```json
//! {"format": "magcal/1", "model": "h_c = M (h_r - b)", "matrix": [[..],[..],[..]],
//!  "offset": [..], "field": B, "units": null, "method": "ellipsoid", "fit": "full", ...}
//! ```
//! `matrix` is M row-major, applied to column vectors; `offset` is b, subtracted first.
//! The core only defines the document (serde); the front ends read and write it with serde_json.

use alloc::string::{String, ToString};
use alloc::vec::Vec;

use serde::{Deserialize, Serialize};

use crate::calibration::{Calibration, Method};
use crate::ellipsoid::FitKind;
use crate::metrics::Metrics;
use crate::Error;

/// Value of the `format` key.
pub const FORMAT: &str = "magcal/1";
/// Value of the `model` key.
pub const MODEL: &str = "h_c = M (h_r - b)";
/// Value of the `convention` key: the same in words.
pub const CONVENTION: &str = "column vectors; matrix is M, row-major; offset b is subtracted before M is applied";

/// One calibration as stored in JSON. Keys beyond the contract's are optional on reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationDocument {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`MODEL`].
    pub model: String,
    /// The convention in words.
    #[serde(default)]
    pub convention: Option<String>,
    /// M, row-major.
    pub matrix: [[f64; 3]; 3],
    /// b.
    pub offset: [f64; 3],
    /// B, in `units`.
    pub field: f64,
    /// Units of the samples, offset and field, when known (e.g. "uT", "nT", "counts").
    pub units: Option<String>,
    /// "ellipsoid".
    pub method: String,
    /// "offset", "diagonal" or "full".
    pub fit: String,
    /// Samples the calibration was computed from.
    #[serde(default)]
    pub samples: usize,
    /// Samples left out of the fit as repeats of the previous one.
    #[serde(default)]
    pub repeats: usize,
    /// Samples left out of the fit and of the figures as outliers.
    #[serde(default)]
    pub outliers: usize,
    /// Whether the algebraic fit was refined to the maximum-likelihood one.
    #[serde(default)]
    pub refined: bool,
    /// Coverage of the sphere of calibrated directions, 0..=1.
    #[serde(default)]
    pub coverage: Option<f64>,
    /// |h_r| before calibration.
    #[serde(default)]
    pub before: Option<Metrics>,
    /// |h_c| after calibration.
    #[serde(default)]
    pub after: Option<Metrics>,
    /// Why the calibration may not be trusted, in words.
    #[serde(default)]
    pub warnings: Vec<String>,
}

impl CalibrationDocument {
    /// The document of a calibration.
    pub fn new(cal: &Calibration, units: Option<String>) -> Self {
        let q = cal.quality.as_ref();
        Self {
            format: FORMAT.into(),
            model: MODEL.into(),
            convention: Some(CONVENTION.into()),
            matrix: cal.matrix,
            offset: cal.offset,
            field: cal.field,
            units,
            method: cal.method.name().into(),
            fit: cal.fit.name().into(),
            samples: q.map_or(0, |q| q.samples),
            repeats: q.map_or(0, |q| q.repeats),
            outliers: q.map_or(0, |q| q.outliers),
            refined: q.is_some_and(|q| q.refined),
            coverage: q.map(|q| q.coverage),
            before: q.map(|q| q.before),
            after: q.map(|q| q.after),
            warnings: q.map_or_else(Vec::new, |q| q.warnings.iter().map(|w| w.to_string()).collect()),
        }
    }

    /// The calibration model (M, b, B, method, fit) of this document, checked: the format is
    /// ours, every number finite, B > 0 and M invertible. Figures and warnings stay in the
    /// document.
    pub fn calibration(&self) -> Result<Calibration, Error> {
        if self.format != FORMAT {
            return Err(Error::InvalidOption { name: "format", expected: "\"magcal/1\"" });
        }
        let finite = self.matrix.iter().flatten().chain(self.offset.iter()).all(|v| v.is_finite());
        if !finite {
            return Err(Error::InvalidOption { name: "matrix/offset", expected: "finite numbers" });
        }
        if !(self.field.is_finite() && self.field > 0.0) {
            return Err(Error::InvalidOption { name: "field", expected: "a finite field magnitude > 0" });
        }
        let m = nalgebra::Matrix3::from_fn(|i, j| self.matrix[i][j]);
        if !(m.determinant().abs() > 0.0) {
            return Err(Error::InvalidOption { name: "matrix", expected: "an invertible 3x3 matrix" });
        }
        let method: Method = self.method.parse()?;
        let fit: FitKind = self.fit.parse()?;
        Ok(Calibration { matrix: self.matrix, offset: self.offset, field: self.field, method, fit, quality: None })
    }
}
