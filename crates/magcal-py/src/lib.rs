//! Python bindings of magcal-core: the same calibration code the CLI and the firmware run.
//!
//! This module is thin on purpose: the pure-Python layer (`python/magcal/__init__.py`) checks
//! shapes and converts dtypes; here arrays are read without copying (C or Fortran order), the
//! GIL is released while the core works, and core errors become `magcal.CalibrationError`.

use magcal_core::document::CalibrationDocument;
use magcal_core::network::{self, NetworkOptions, Optimizer, Targets};
use magcal_core::simulation::{self, Sensor, Settings, Trajectory};
use magcal_core::{Calibration, FieldReference, FitKind, MagnitudeStats, MatrixForm, Metrics, Options, Refinement, Samples};
use numpy::ndarray::{Array1, Array2, ArrayView2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(magcal, CalibrationError, PyValueError, "Unfit or bad data, or an unusable calibration: the core's message.");

fn core_err(e: magcal_core::Error) -> PyErr {
    CalibrationError::new_err(e.to_string())
}

/// An (N, 3) float64 array read in place, whatever its strides.
struct View<'a>(ArrayView2<'a, f64>);

impl Samples for View<'_> {
    fn len(&self) -> usize {
        self.0.nrows()
    }
    fn get(&self, i: usize) -> [f64; 3] {
        let v = &self.0;
        [v[[i, 0]], v[[i, 1]], v[[i, 2]]]
    }
}

/// Runs `f` on the samples as a slice of triples when the array is C-contiguous (no copy), or
/// as a strided view.
fn with_samples<R>(view: ArrayView2<'_, f64>, f: impl FnOnce(&dyn SamplesDyn) -> R) -> R {
    match view.as_slice() {
        Some(flat) => f(&Slice(flat.as_chunks::<3>().0)),
        None => f(&View(view)),
    }
}

/// Object-safe access to both kinds of sample source.
trait SamplesDyn: Sync {
    fn calibrate(&self, o: &Options) -> Result<Calibration, magcal_core::Error>;
    fn assess(&self, cal: &Calibration) -> magcal_core::Quality;
    fn to_vec(&self) -> Vec<[f64; 3]>;
    fn each(&self, f: &mut dyn FnMut([f64; 3]));
}

struct Slice<'a>(&'a [[f64; 3]]);

impl SamplesDyn for Slice<'_> {
    fn calibrate(&self, o: &Options) -> Result<Calibration, magcal_core::Error> {
        magcal_core::calibrate_samples(self.0, o)
    }
    fn assess(&self, cal: &Calibration) -> magcal_core::Quality {
        cal.assess_samples(self.0, None)
    }
    fn to_vec(&self) -> Vec<[f64; 3]> {
        self.0.to_vec()
    }
    fn each(&self, f: &mut dyn FnMut([f64; 3])) {
        self.0.iter().for_each(|&x| f(x));
    }
}

impl SamplesDyn for View<'_> {
    fn calibrate(&self, o: &Options) -> Result<Calibration, magcal_core::Error> {
        magcal_core::calibrate_samples(self, o)
    }
    fn assess(&self, cal: &Calibration) -> magcal_core::Quality {
        cal.assess_samples(self, None)
    }
    fn to_vec(&self) -> Vec<[f64; 3]> {
        (0..Samples::len(self)).map(|i| self.get(i)).collect()
    }
    fn each(&self, f: &mut dyn FnMut([f64; 3])) {
        (0..Samples::len(self)).for_each(|i| f(self.get(i)));
    }
}

fn metrics_dict<'py>(py: Python<'py>, m: &Metrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("count", m.count)?;
    d.set_item("mean", m.mean)?;
    d.set_item("std", m.std)?;
    d.set_item("variance", m.variance)?;
    d.set_item("ptp", m.ptp)?;
    d.set_item("rms_error", m.rms_error)?;
    Ok(d)
}

/// A magnetometer calibration: h_c = M (h_r − b), column vectors, M row-major.
#[pyclass(name = "Calibration", module = "magcal._magcal", frozen)]
struct PyCalibration {
    cal: Calibration,
    doc: CalibrationDocument,
}

impl PyCalibration {
    fn new(cal: Calibration, units: Option<String>) -> Self {
        let doc = CalibrationDocument::new(&cal, units);
        Self { cal, doc }
    }
}

#[pymethods]
impl PyCalibration {
    /// M, shape (3, 3): h_c = M (h_r − b).
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        Array2::from_shape_fn((3, 3), |(i, j)| self.cal.matrix[i][j]).into_pyarray(py)
    }
    /// b, shape (3,), in the samples' units; subtracted before M.
    #[getter]
    fn offset<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_vec(self.cal.offset.to_vec()).into_pyarray(py)
    }
    /// B, the magnitude |h_c| has in every orientation (samples' units).
    #[getter]
    fn field(&self) -> f64 {
        self.cal.field
    }
    /// "ellipsoid", "network" or "truth".
    #[getter]
    fn method(&self) -> &'static str {
        self.cal.method.name()
    }
    /// "offset", "diagonal" or "full".
    #[getter]
    fn fit(&self) -> &'static str {
        self.cal.fit.name()
    }
    /// Units of the samples, when known.
    #[getter]
    fn units(&self) -> Option<String> {
        self.doc.units.clone()
    }
    /// Fraction (0..1) of the sphere of directions covered by the calibrated samples.
    #[getter]
    fn coverage(&self) -> Option<f64> {
        self.doc.coverage
    }
    /// Samples the calibration was computed from (outliers included).
    #[getter]
    fn samples(&self) -> usize {
        self.doc.samples
    }
    /// Samples left out of the fit as repeats of the one before.
    #[getter]
    fn repeats(&self) -> usize {
        self.doc.repeats
    }
    /// Samples left out of the fit and of the figures as outliers.
    #[getter]
    fn outliers(&self) -> usize {
        self.doc.outliers
    }
    /// Whether the algebraic fit was refined to the maximum-likelihood one.
    #[getter]
    fn refined(&self) -> bool {
        self.doc.refined
    }
    /// Statistics of |h_r| of the calibration data: ptp, variance, std, mean, count, rms_error.
    #[getter]
    fn before<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.doc.before.as_ref().map(|m| metrics_dict(py, m)).transpose()
    }
    /// Statistics of |h_c| of the calibration data.
    #[getter]
    fn after<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.doc.after.as_ref().map(|m| metrics_dict(py, m)).transpose()
    }
    /// Reasons to distrust the calibration, in words.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.doc.warnings.clone()
    }

    /// h_c = M (h_r − b) for an (N, 3) float64 array; a new (N, 3) array.
    fn _apply<'py>(&self, py: Python<'py>, samples: PyReadonlyArray2<'py, f64>) -> Bound<'py, PyArray2<f64>> {
        let view = samples.as_array();
        let cal = self.cal;
        let out = py.detach(|| {
            let mut out = Array2::<f64>::zeros((view.nrows(), 3));
            for (i, mut row) in out.rows_mut().into_iter().enumerate() {
                let c = cal.apply([view[[i, 0]], view[[i, 1]], view[[i, 2]]]);
                row[0] = c[0];
                row[1] = c[1];
                row[2] = c[2];
            }
            out
        });
        out.into_pyarray(py)
    }

    /// The calibration JSON (the CLI's format, "magcal/1").
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string_pretty(&self.doc).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// A calibration from the CLI's JSON.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let doc: CalibrationDocument =
            serde_json::from_str(text).map_err(|e| CalibrationError::new_err(format!("not a magcal calibration JSON ({e})")))?;
        let mut cal = doc.calibration().map_err(core_err)?;
        cal.method = doc.method.parse().map_err(core_err)?;
        Ok(Self { cal, doc })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let from_json = slf.get_type().getattr("from_json")?;
        Ok((from_json, (slf.get().to_json()?,)))
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.doc == other.doc
    }

    fn __repr__(&self) -> String {
        let m = &self.cal.matrix;
        let after = self.doc.after.map(|a| format!(", std |h_c| = {:.6e}", a.std)).unwrap_or_default();
        format!(
            "Calibration(method={:?}, fit={:?}, field={:.6e}{after}, offset=[{:.6e}, {:.6e}, {:.6e}], matrix=[[{:.6e}, {:.6e}, {:.6e}], [{:.6e}, {:.6e}, {:.6e}], [{:.6e}, {:.6e}, {:.6e}]])  # h_c = M (h_r - b)",
            self.cal.method.name(),
            self.cal.fit.name(),
            self.cal.field,
            self.cal.offset[0], self.cal.offset[1], self.cal.offset[2],
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        )
    }
}

fn parse<T: std::str::FromStr<Err = magcal_core::Error>>(s: &str) -> PyResult<T> {
    s.parse().map_err(|e: magcal_core::Error| PyValueError::new_err(e.to_string()))
}

/// The geometric or network calibration of an (N, 3) float64 array (see `magcal.calibrate`).
#[pyfunction]
#[pyo3(signature = (samples, method, fit, field, field_from, window, matrix, min_coverage, skip_repeats, reject_outliers,
                    refine, epochs, seed, targets, dropout, optimizer, batch_size, learning_rate, validation, patience, rounds, units))]
#[allow(clippy::too_many_arguments)]
fn _calibrate(
    py: Python<'_>,
    samples: PyReadonlyArray2<'_, f64>,
    method: &str,
    fit: &str,
    field: Option<f64>,
    field_from: &str,
    window: usize,
    matrix: &str,
    min_coverage: Option<f64>,
    skip_repeats: bool,
    reject_outliers: bool,
    refine: &str,
    epochs: usize,
    seed: u64,
    targets: &str,
    dropout: usize,
    optimizer: &str,
    batch_size: usize,
    learning_rate: Option<f64>,
    validation: f64,
    patience: usize,
    rounds: usize,
    units: Option<String>,
) -> PyResult<PyCalibration> {
    let reference = match (field, field_from) {
        (Some(b), _) => FieldReference::Value(b),
        (None, "mean-radius") => FieldReference::MeanRadius,
        (None, "median") => FieldReference::Median,
        (None, other) => return Err(PyValueError::new_err(format!("field={other:?}: expected a number, \"mean-radius\" or \"median\""))),
    };
    let view = samples.as_array();
    let cal = match method {
        "ellipsoid" => {
            let o = Options {
                fit: parse::<FitKind>(fit)?,
                matrix: parse::<MatrixForm>(matrix)?,
                field: reference,
                window,
                skip_repeats,
                min_coverage,
                reject_outliers,
                refine: parse::<Refinement>(refine)?,
            };
            py.detach(|| with_samples(view, |s| s.calibrate(&o))).map_err(core_err)?
        }
        "network" => {
            let o = NetworkOptions {
                targets: parse::<Targets>(targets)?,
                optimizer: match optimizer {
                    "adam" => Optimizer::Adam,
                    "sgd" => Optimizer::Sgd,
                    other => return Err(PyValueError::new_err(format!("optimizer={other:?}: expected \"adam\" or \"sgd\""))),
                },
                epochs,
                batch_size,
                learning_rate,
                dropout_count: dropout,
                validation,
                patience,
                rounds,
                field: reference,
                window,
                seed,
                reject_outliers,
                ..NetworkOptions::default()
            };
            py.detach(|| {
                let owned;
                let slice: &[[f64; 3]] = match view.as_slice() {
                    Some(flat) => flat.as_chunks::<3>().0,
                    None => {
                        owned = View(view).to_vec();
                        &owned
                    }
                };
                network::calibrate(slice, &o, &mut |_| {})
            })
            .map_err(core_err)?
        }
        other => return Err(PyValueError::new_err(format!("method={other:?}: expected \"ellipsoid\" or \"network\""))),
    };
    Ok(PyCalibration::new(cal, units))
}

/// Statistics of |h| of an (N, 3) array: count, mean, std, variance, ptp, rms_error (about the mean).
#[pyfunction]
fn _metrics<'py>(py: Python<'py>, samples: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyDict>> {
    let view = samples.as_array();
    let m = py.detach(|| {
        let mut s = MagnitudeStats::new();
        with_samples(view, |src| src.each(&mut |x| s.push_vector(x)));
        let mean = s.finish(0.0).mean;
        s.finish(mean)
    });
    metrics_dict(py, &m)
}

/// Coverage of the sphere of directions: about `calibration`'s offset, through its matrix; or,
/// without one, about the centre of a sphere fit to the samples.
#[pyfunction]
#[pyo3(signature = (samples, calibration=None))]
fn _coverage(py: Python<'_>, samples: PyReadonlyArray2<'_, f64>, calibration: Option<&PyCalibration>) -> PyResult<f64> {
    let view = samples.as_array();
    let given = calibration.map(|c| c.cal);
    py.detach(|| {
        with_samples(view, |src| {
            let cal = match given {
                Some(c) => c,
                None => src.calibrate(&Options { fit: FitKind::Offset, min_coverage: Some(0.0), ..Options::default() })?,
            };
            Ok(src.assess(&cal).coverage)
        })
    })
    .map_err(core_err)
}

/// Moving average over `window` samples: (N − window + 1, 3).
#[pyfunction]
fn _moving_average<'py>(py: Python<'py>, samples: PyReadonlyArray2<'py, f64>, window: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let view = samples.as_array();
    let out = py
        .detach(|| {
            let mut avg = magcal_core::MovingAverage::new(window)?;
            let mut out = Vec::new();
            with_samples(view, |src| src.each(&mut |x| out.extend(avg.push(x))));
            Ok::<_, magcal_core::Error>(out)
        })
        .map_err(core_err)?;
    let flat: Vec<f64> = out.iter().flatten().copied().collect();
    Ok(Array2::from_shape_vec((out.len(), 3), flat).expect("rows of 3").into_pyarray(py))
}

/// A simulated fluxgate: (time (N,), samples (N, 3), directions (N, 3), truth Calibration).
#[pyfunction]
#[pyo3(signature = (coverage, samples, duration, rotation, noise, rate, bandwidth, lsb, field, seed))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn _simulate<'py>(
    py: Python<'py>,
    coverage: f64,
    samples: usize,
    duration: Option<f64>,
    rotation: f64,
    noise: f64,
    rate: f64,
    bandwidth: Option<f64>,
    lsb: Option<f64>,
    field: f64,
    seed: u64,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, PyCalibration)> {
    let settings = Settings {
        sensor: Sensor { bandwidth: bandwidth.unwrap_or(f64::INFINITY), lsb: lsb.unwrap_or(0.0), ..Sensor::fluxgate(seed, noise) },
        field: simulation::earth_field(field),
        trajectory: match duration {
            Some(duration) => Trajectory::Tumble { rev_per_s: rotation, duration },
            None => Trajectory::Coverage { coverage, samples },
        },
        rate,
        seed,
    };
    let sim = py.detach(|| simulation::simulate(&settings)).map_err(core_err)?;
    let rows = |v: &[[f64; 3]]| Array2::from_shape_vec((v.len(), 3), v.iter().flatten().copied().collect()).expect("rows of 3");
    Ok((
        Array1::from_vec(sim.time.clone()).into_pyarray(py),
        rows(&sim.samples).into_pyarray(py),
        rows(&sim.directions).into_pyarray(py),
        PyCalibration::new(sim.truth, None),
    ))
}

/// The `magcal._magcal` extension module.
#[pymodule]
fn _magcal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("CalibrationError", m.py().get_type::<CalibrationError>())?;
    m.add_class::<PyCalibration>()?;
    m.add_function(wrap_pyfunction!(_calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(_coverage, m)?)?;
    m.add_function(wrap_pyfunction!(_moving_average, m)?)?;
    m.add_function(wrap_pyfunction!(_simulate, m)?)?;
    Ok(())
}
