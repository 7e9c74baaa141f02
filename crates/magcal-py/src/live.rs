//! `LiveCalibrator`'s compiled half: samples pushed in, re-fitted as they grow.

use magcal_core::Calibration;
use magcal_core::live::LiveCalibrator;
use magcal_io::request::{Resolved, Settings};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::copied;
use crate::calibration::PyCalibration;
use crate::errors::{CalibrationError, core_err, log_err};
use crate::request::{request, spelled};

/// Refused where the CLI refuses, in the words of the workflow's refusal: a predicted error
/// above the tolerance or unknown, unless forced; the refusal forced (for the document's
/// `refused`), else `None`.
pub(crate) fn refuse_unless(cal: &Calibration, force: bool, units: Option<&str>) -> PyResult<Option<String>> {
    match magcal_io::workflow::refusal(cal, units) {
        Some(why) if !force => {
            Err(log_err(magcal_io::Error::Refused { name: "the samples".into(), why, accepted: Vec::new() }))
        }
        forced => Ok(forced),
    }
}

/// A calibration session (see `magcal.LiveCalibrator`): samples pushed in, re-fitted as they grow.
#[pyclass(name = "_LiveCalibrator", module = "magcal._magcal")]
pub(crate) struct PyLiveCalibrator {
    session: LiveCalibrator,
    units: Option<String>,
    /// The request, resolved once: what documents each fit.
    resolved: Resolved,
}

impl PyLiveCalibrator {
    /// A fit of the session as the workflow documents one.
    fn document(&self, cal: &Calibration) -> PyCalibration {
        let (doc, _) = self.resolved.document(cal, self.units.as_deref());
        PyCalibration { cal: *cal, doc }
    }

    /// The latest fit as a Python calibration, refused or not; `None` before one succeeds.
    fn latest_document(&self) -> Option<PyCalibration> {
        match self.session.latest() {
            Some(Ok(cal)) => Some(self.document(cal)),
            _ => None,
        }
    }
}

#[pymethods]
impl PyLiveCalibrator {
    #[new]
    #[pyo3(signature = (*, units=None, **options))]
    fn new(units: Option<String>, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let units = spelled(units);
        let resolved = request("LiveCalibrator", options)?
            .resolve("the samples", units.as_deref(), || Err(magcal_io::request::NO_RATE.into()))
            .map_err(log_err)?;
        // A session fits the ellipsoid as samples come; the network trains once, on all of them.
        let Settings::Geometric(geo) = resolved.settings.clone() else {
            return Err(PyValueError::new_err("a live session fits the ellipsoid: expected no network option"));
        };
        Ok(Self { session: LiveCalibrator::new(geo).map_err(core_err)?, units, resolved })
    }

    /// Adds an (N, 3) float64 array; re-fits when the samples have grown by an eighth. Whether it did.
    fn _push(&mut self, py: Python<'_>, samples: &Bound<'_, PyArray2<f64>>) -> PyResult<bool> {
        let flat = copied(samples)?;
        let (session, rows) = (&mut self.session, flat.as_chunks::<3>().0);
        Ok(py.detach(|| session.push(rows)))
    }

    /// Fits every sample pushed so far.
    fn refit(&mut self, py: Python<'_>) {
        let session = &mut self.session;
        py.detach(|| {
            let _ = session.refit();
        });
    }

    /// The calibration of every sample pushed so far (re-fitted if samples came since the last
    /// fit): refused as `calibrate` refuses, unless `force`.
    #[pyo3(signature = (*, force=false))]
    fn calibration(&mut self, py: Python<'_>, force: bool) -> PyResult<PyCalibration> {
        if self.session.samples().len() > self.session.fitted() || self.session.latest().is_none() {
            self.refit(py);
        }
        match self.session.latest().expect("fitted above") {
            Ok(cal) => {
                let refused = refuse_unless(cal, force, self.units.as_deref())?;
                let mut calibration = self.document(cal);
                calibration.doc.refused = refused;
                Ok(calibration)
            }
            Err(e) => Err(CalibrationError::new_err(e.to_string())),
        }
    }

    /// The latest fit, whatever its verdict; `None` before one succeeds.
    #[getter]
    fn latest(&self) -> Option<PyCalibration> {
        self.latest_document()
    }

    /// Why the latest fit failed (too few samples, a plane, ...); `None` when it did not.
    #[getter]
    fn error(&self) -> Option<String> {
        match self.session.latest() {
            Some(Err(e)) => Some(e.to_string()),
            _ => None,
        }
    }

    /// The latest fit's predicted error over the whole sphere and the parameters' uncertainty.
    #[getter]
    fn uncertainty<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.latest_document().map_or(Ok(None), |c| c.uncertainty(py))
    }

    /// What to turn next by the latest fit (empty before one).
    #[getter]
    fn guidance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match self.latest_document() {
            Some(c) => c.guidance(py),
            None => Ok(pyo3::types::PyList::empty(py).into_any()),
        }
    }

    /// True when the latest two fits' predicted error is known and within the tolerance.
    #[getter]
    fn done(&self) -> bool {
        self.session.done()
    }

    /// True when the latest fit alone is within the tolerance.
    #[getter]
    fn within_tolerance(&self) -> bool {
        self.session.within_tolerance()
    }

    /// Samples the latest fit used (the first ones pushed).
    #[getter]
    fn fitted(&self) -> usize {
        self.session.fitted()
    }

    /// Every sample pushed so far, a new (N, 3) array.
    #[getter]
    fn samples<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let flat: Vec<f64> = self.session.samples().iter().flatten().copied().collect();
        Array2::from_shape_vec((flat.len() / 3, 3), flat).expect("rows of 3").into_pyarray(py)
    }

    fn __len__(&self) -> usize {
        self.session.samples().len()
    }
}
