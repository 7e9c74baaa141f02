//! Python bindings of magcal-core: the same calibration code the CLI and the firmware run.
//!
//! This module is thin on purpose: the pure-Python layer (`python/magcal/__init__.py`) checks
//! shapes and converts dtypes; here arrays are copied while the GIL is held (another thread may
//! resize them once it is released), the GIL is released while the core works, core errors
//! become `magcal.CalibrationError`, and the log library's errors the exceptions Python users
//! expect (`log_err`), its settings named as keyword arguments.

use magcal_core::document::{self, CalibrationDocument};
use magcal_core::live::LiveCalibrator;
use magcal_core::metrics::COVERAGE_CELLS;
use magcal_core::simulation::{self, Scenario};
use magcal_core::{Calibration, CoverageMap, FitKind, MagnitudeStats, Method, Metrics, Options, filter};
use magcal_io::Setting;
use magcal_io::options::{Invalid, OPTIONS, Value};
use magcal_io::request::{self, Request, Settings};
use magcal_io::workflow::Input;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{
    PyFileNotFoundError, PyIsADirectoryError, PyMemoryError, PyOSError, PyPermissionError, PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pyo3::types::PyList;

create_exception!(
    magcal,
    CalibrationError,
    PyValueError,
    "Unfit or bad data, or an unusable calibration: the core's message."
);

create_exception!(
    magcal,
    LogError,
    CalibrationError,
    "A log that cannot be read as one: what, where in it, and what was expected."
);

fn core_err(e: magcal_core::Error) -> PyErr {
    CalibrationError::new_err(e.to_string())
}

/// A log library error as the exception a Python user expects: `FileNotFoundError`,
/// `PermissionError`, `IsADirectoryError` or another `OSError` for a file that cannot be read or
/// written; `ValueError` for a setting's value; `LogError` (a `CalibrationError`, so a
/// `ValueError`) for a file that is not a usable log. The words name keyword arguments.
fn log_err(e: magcal_io::Error) -> PyErr {
    let message = e.render(&Keywords);
    match (e.io_kind(), &e) {
        (Some(std::io::ErrorKind::NotFound), _) => PyFileNotFoundError::new_err(message),
        (Some(std::io::ErrorKind::PermissionDenied), _) => PyPermissionError::new_err(message),
        (Some(std::io::ErrorKind::IsADirectory), _) => PyIsADirectoryError::new_err(message),
        (Some(_), _) => PyOSError::new_err(message),
        (None, magcal_io::Error::Setting { .. } | magcal_io::Error::Model { .. }) => PyValueError::new_err(message),
        (None, magcal_io::Error::Fit { source, .. }) => CalibrationError::new_err(source.to_string()),
        (None, magcal_io::Error::Refused { .. }) => CalibrationError::new_err(message),
        (None, _) => LogError::new_err(message),
    }
}

/// The samples of an (N, 3) float64 array (any strides), copied while the GIL is held and
/// checked ([`first_out_of_range`]); as a flat slice (`as_chunks::<3>` makes it triples). The
/// work that follows runs without the GIL, when another thread may resize the array: numpy's
/// `resize(refcheck=False)` frees its buffer under any reader, a buffer export included, so only
/// a private copy is safe. A C-contiguous array is copied into a numpy array ([`numpy_copy`]),
/// read through a view nobody else can reach.
fn copied<'py>(samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Copied<'py>> {
    let shape = samples.shape();
    if shape[1] != 3 {
        return Err(PyValueError::new_err(format!("samples: expected shape (N, 3), got ({}, {})", shape[0], shape[1])));
    }
    // A view (np.broadcast_to) can stand for more rows than memory holds: refused before the copy.
    let copies = if samples.is_c_contiguous() { 1.0 } else { 2.0 };
    affordable("samples", shape[0] as f64 * 24.0 * copies)?;
    let copy = match numpy_copy(samples)? {
        Some(own) => Copied::Numpy(own.try_readonly()?),
        None => Copied::Rows(samples.to_owned_array().rows().into_iter().flat_map(|r| [r[0], r[1], r[2]]).collect()),
    };
    match first_out_of_range(&copy) {
        Some(i) => Err(out_of_range(i / 3, copy[i])),
        None => Ok(copy),
    }
}

/// A copy of a C-contiguous array in a new numpy array, made here while the GIL is held
/// (numpy's own copy may let the GIL go while it copies, when another thread can free the
/// buffer under it); `None` for another array. The buffer comes from numpy's allocator, which
/// asks for huge pages: a large buffer allocated here faults its pages in one by one, at about
/// four times the cost of the copy itself.
fn numpy_copy<'py>(samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    if !samples.is_c_contiguous() {
        return Ok(None);
    }
    let copy = PyArray2::<f64>::zeros(samples.py(), [samples.shape()[0], 3], false);
    // Allocating and registering a borrow can run Python code (a collection, an import), and with
    // it another thread: done before the source is read. From the source's view to the end of the
    // copy no Python code runs, so nothing can move its buffer meanwhile.
    let mut into = copy.try_readwrite()?;
    let source = samples.try_readonly()?;
    match source.as_slice() {
        // Resized (or made a view) while the copy was allocated: the caller copies it as it is now.
        Ok(from) if from.len() == into.len() => into.as_slice_mut()?.copy_from_slice(from),
        _ => return Ok(None),
    }
    drop((source, into));
    Ok(Some(copy))
}

/// A private copy of an array's samples ([`copied`]), read as one flat slice.
enum Copied<'py> {
    /// numpy's copy of a C-contiguous array, through a read-only view.
    Numpy(numpy::PyReadonlyArray2<'py, f64>),
    /// The rows of any other array.
    Rows(Vec<f64>),
}

impl core::ops::Deref for Copied<'_> {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        match self {
            Copied::Numpy(view) => view.as_slice().expect("numpy_copy gives a C-contiguous array"),
            Copied::Rows(rows) => rows,
        }
    }
}

/// The largest value a sample may hold: 1e153, so that |h|² and its sums stay finite.
const LARGEST_VALUE: f64 = 1e153;

/// Where the first value of `flat` is not finite or beyond [`LARGEST_VALUE`] (the CLI refuses a
/// log with one): nothing computed from such a row would mean anything, and a NaN pushed into a
/// live session would spoil every later fit. A test of every value of a run at once (vector
/// code), then a search in the first run that fails.
fn first_out_of_range(flat: &[f64]) -> Option<usize> {
    let in_range = |v: &f64| v.abs() <= LARGEST_VALUE;
    let run = flat.chunks(4096).position(|run| !run.iter().fold(true, |ok, v| ok & in_range(v)))?;
    flat.iter().skip(run * 4096).position(|v| !in_range(v)).map(|i| run * 4096 + i)
}

/// [`CalibrationError`] (a `ValueError`) naming sample `row`, which holds `value`.
fn out_of_range(row: usize, value: f64) -> PyErr {
    CalibrationError::new_err(if value.is_finite() {
        format!(
            "sample {row} holds {value:e}: expected values of at most {LARGEST_VALUE:e} in magnitude (whose squares are finite)"
        )
    } else {
        format!("sample {row} is not finite ({value}): expected finite numbers")
    })
}

/// `MemoryError` when `bytes` are more than this process can have now, before they are asked for
/// (an allocation the system over-commits is not refused but killed later, without a word; one
/// beyond `ulimit -v` aborts). On Linux: the kernel's MemAvailable, and the address-space limit
/// less what the process maps; elsewhere no bound is known and none is applied.
fn affordable(what: &str, bytes: f64) -> PyResult<()> {
    let available = available_memory().unwrap_or(f64::INFINITY);
    if bytes > available {
        return Err(PyMemoryError::new_err(format!(
            "{what}: about {:.1} GB needed, {:.1} GB available: expected less data (fewer samples)",
            bytes / 1e9,
            available / 1e9
        )));
    }
    Ok(())
}

/// The bytes this process may still allocate, where Linux says (see [`affordable`]).
fn available_memory() -> Option<f64> {
    // The first number after `key` on its line of `file`.
    let field = |file: &str, key: &str| -> Option<f64> {
        let text = std::fs::read_to_string(file).ok()?;
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse::<f64>().ok()
    };
    let system = field("/proc/meminfo", "MemAvailable:").map(|kib| kib * 1024.0);
    // "Max address space  LIMIT  HARD  bytes": a number, or "unlimited" (which does not parse).
    let limit = field("/proc/self/limits", "Max address space");
    let mapped = field("/proc/self/status", "VmSize:").map(|kib| kib * 1024.0);
    let process = limit.map(|l| l - mapped.unwrap_or(0.0));
    match (system, process) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// A value as Python objects, through its JSON form (the same numbers as the JSON, to the bit).
fn json_value<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// `units` spelled as the log readers spell them ("ut" and "microtesla" are uT).
fn spelled(units: Option<String>) -> Option<String> {
    magcal_io::log::units("the samples", None, units.as_deref()).ok().flatten()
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
    /// "ellipsoid", "network", "truth" or "reference".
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
    /// Samples left out of the fit (not of the figures) to balance the directions: those of a
    /// direction held far longer than the others (a sensor at rest).
    #[getter]
    fn thinned(&self) -> usize {
        self.doc.thinned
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

    /// The predicted error over the whole sphere and the parameters' uncertainty, as in the JSON.
    #[getter]
    fn uncertainty<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.doc.uncertainty.as_ref().map(|u| json_value(py, u)).transpose()
    }

    /// What to turn next, as in the JSON: a list of {advice, direction, predicted_after}.
    #[getter]
    fn guidance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &self.doc.guidance)
    }

    /// The cross-validation in time order, as in the JSON (`None` unless asked for).
    #[getter]
    fn validation<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.doc.validation.as_ref().map(|v| json_value(py, v)).transpose()
    }

    /// How the automatic fit kind was chosen, as in the JSON (`None` when a kind was asked for).
    #[getter]
    fn selection<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.doc.selection.as_ref().map(|s| json_value(py, s)).transpose()
    }

    /// For a calibration against a reference field (method "reference"): the reference, which
    /// yaw, the heading error before and after (degrees), inclination and total field against the
    /// model, the residual, as in the JSON; `None` otherwise.
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.doc.reference.as_ref().map(|r| json_value(py, r)).transpose()
    }

    /// Where the calibration's magnetometer came from in a vehicle log: its device id.
    #[getter]
    fn device_id(&self) -> Option<u32> {
        self.doc.device_id
    }

    /// The tolerance on the predicted RMS error it was judged against, in its units.
    #[getter]
    fn tolerance(&self) -> Option<f64> {
        self.doc.tolerance
    }

    /// Where B came from when a geomagnetic model gave it (`location=`): model, place, date, value.
    #[getter]
    fn field_source(&self) -> Option<String> {
        self.doc.field_source.clone()
    }

    /// h_c = M (h_r − b) for an (N, 3) float64 array; a new (N, 3) array.
    fn _apply<'py>(&self, py: Python<'py>, samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let copy = copied(samples)?;
        let (rows, cal) = (copy.as_chunks::<3>().0, self.cal);
        let flat: Vec<f64> = py.detach(|| rows.iter().flat_map(|&x| cal.apply(x)).collect());
        Ok(Array2::from_shape_vec((rows.len(), 3), flat).expect("rows of 3").into_pyarray(py))
    }

    /// The calibration JSON (the CLI's format, "magcal/1").
    fn to_json(&self) -> PyResult<String> {
        self.doc.to_json().map_err(core_err)
    }

    /// A calibration from the CLI's JSON.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let doc = CalibrationDocument::from_json(text)
            .map_err(|e| CalibrationError::new_err(format!("not a magcal calibration JSON ({e})")))?;
        let cal = doc.calibration().map_err(core_err)?;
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
            self.cal.offset[0],
            self.cal.offset[1],
            self.cal.offset[2],
            m[0][0],
            m[0][1],
            m[0][2],
            m[1][0],
            m[1][1],
            m[1][2],
            m[2][0],
            m[2][1],
            m[2][2],
        )
    }
}

/// This package's spelling of the log library's settings: keyword arguments (`columns=`,
/// `method="network"`, `salvage=True`).
struct Keywords;

impl magcal_io::error::Spelling for Keywords {
    fn setting(&self, setting: Setting) -> String {
        match setting {
            Setting::Salvage | Setting::Force | Setting::Validate => format!("{}=True", setting.name()),
            s => format!("{}=", s.name()),
        }
    }
    fn given(&self, setting: Setting, value: &str) -> String {
        format!("{}={value:?}", setting.name())
    }
}

/// The calibration request of `calibrate`'s and `LiveCalibrator`'s keyword arguments, the
/// options among them in `options` (by their names, the log library's table
/// [`magcal_io::options::OPTIONS`], each checked as the request takes it); the log library
/// resolves it, as it does the command line's.
fn request(
    method: Option<&Bound<'_, PyAny>>,
    options: Option<&Bound<'_, PyDict>>,
    force: bool,
    validate: bool,
    location: Option<String>,
    date: Option<String>,
) -> PyResult<Request> {
    let mut r = Request {
        force: force.then_some(true),
        validate: validate.then_some(true),
        location,
        date,
        ..Request::default()
    };
    if let Some(m) = method {
        set(&mut r, "method", m)?;
    }
    for (key, value) in options.into_iter().flat_map(|d| d.iter()) {
        let key: String = key.extract()?;
        set(&mut r, &key, &value)?;
    }
    Ok(r)
}

/// Sets the option called `name` of `request` to a Python value, checked as the table says.
fn set(request: &mut Request, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
    let Some(spec) = OPTIONS.iter().find(|s| s.setting.name() == name) else {
        let known: Vec<&str> = OPTIONS.iter().map(|s| s.setting.name()).collect();
        return Err(PyTypeError::new_err(format!(
            "calibrate() got an unknown option {name:?}; known: {}",
            known.join(", ")
        )));
    };
    // bool first: a Python bool is also an int.
    let given = if let Ok(b) = value.cast::<pyo3::types::PyBool>() {
        Value::Bool(b.is_true())
    } else if let Ok(i) = value.cast::<pyo3::types::PyInt>() {
        Value::Integer(i.extract()?)
    } else if let Ok(x) = value.extract::<f64>() {
        Value::Number(x)
    } else if let Ok(t) = value.extract::<String>() {
        Value::Text(t)
    } else {
        return Err(PyTypeError::new_err(format!("{name}: expected a bool, a number or a string")));
    };
    match request.set(spec.setting, given) {
        Ok(_) => Ok(()),
        Err(Invalid::Type(why)) => Err(PyTypeError::new_err(format!("{name}: {why}"))),
        Err(Invalid::Value(why)) => Err(PyValueError::new_err(format!("{name}={}: {why}", value.repr()?))),
    }
}

/// The names of the options of a calibration of samples (every row of the table that applies
/// to the ellipsoid fit or the network), or with `which="network"` of the network's only, or
/// with `which="reference"` of the fit to a reference field: what the tests check the
/// signatures against.
#[pyfunction]
#[pyo3(signature = (which=None))]
fn _request_options(which: Option<&str>) -> PyResult<Vec<&'static str>> {
    let list: Vec<Setting> = match which {
        None => OPTIONS.iter().filter(|s| s.applies.ellipsoid || s.applies.network).map(|s| s.setting).collect(),
        Some("network") => request::only_for(Method::Network).collect(),
        Some("reference") => OPTIONS.iter().filter(|s| s.applies.reference).map(|s| s.setting).collect(),
        Some(other) => {
            return Err(PyValueError::new_err(format!("which={other:?}: expected None, \"network\" or \"reference\"")));
        }
    };
    Ok(list.iter().map(|s| s.name()).collect())
}

/// The geometric or network calibration of an (N, 3) float64 array (see `magcal.calibrate`).
#[pyfunction]
#[pyo3(signature = (samples, method=None, options=None, units=None, force=false, validate=false, location=None, date=None))]
#[allow(clippy::too_many_arguments)]
fn _calibrate(
    py: Python<'_>,
    samples: &Bound<'_, PyArray2<f64>>,
    method: Option<&Bound<'_, PyAny>>,
    options: Option<&Bound<'_, PyDict>>,
    units: Option<String>,
    force: bool,
    validate: bool,
    location: Option<String>,
    date: Option<String>,
) -> PyResult<PyCalibration> {
    let request = request(method, options, force, validate, location, date)?;
    let units = spelled(units);
    let flat = copied(samples)?;
    let input = Input::samples(flat.as_chunks::<3>().0, units.as_deref());
    let done = py.detach(|| request.calibrate(&input, &mut |_| {})).and_then(|d| d.accepted()).map_err(log_err)?;
    Ok(PyCalibration { cal: done.calibration, doc: done.document })
}

/// The calibration of a vehicle log's magnetometer against the field it should have read (see
/// `magcal.calibrate_flight`): the log read as `_read_log` reads one, then the log library's
/// reference fit, refused where the CLI refuses.
#[pyfunction]
#[pyo3(signature = (path, instance=None, salvage=false, units=None, yaw=None, location=None, date=None, options=None, force=false))]
#[allow(clippy::too_many_arguments)]
fn _calibrate_flight(
    py: Python<'_>,
    path: std::path::PathBuf,
    instance: Option<u32>,
    salvage: bool,
    units: Option<String>,
    yaw: Option<f64>,
    location: Option<String>,
    date: Option<String>,
    options: Option<&Bound<'_, PyDict>>,
    force: bool,
) -> PyResult<PyCalibration> {
    let selection = magcal_io::log::Selection { units, salvage, instance, ..Default::default() };
    let log = py.detach(|| magcal_io::log::read(&path, &selection)).map_err(log_err)?;
    let name = path.display().to_string();
    let mut request = request(None, options, force, false, location, date)?;
    request.reference = Some(magcal_io::options::ReferenceField::Wmm);
    request.yaw = yaw;
    let input = Input::log(&log, &name);
    let done = py.detach(|| request.calibrate(&input, &mut |_| {})).and_then(|d| d.accepted()).map_err(log_err)?;
    Ok(PyCalibration { cal: done.calibration, doc: done.document })
}

/// Many logs calibrated on Rust threads without the GIL (see `magcal.calibrate_many`): the table
/// as columns, each a list (text or None, numbers or None) under its name, in
/// `fleet::column_names` order; the rows in path order.
#[pyfunction]
#[pyo3(signature = (paths, columns=None, topic=None, json_pointers=None, units=None, salvage=false, options=None, force=false, validate=false, location=None, date=None, device_from=None, jobs=None))]
#[allow(clippy::too_many_arguments)]
fn _calibrate_many<'py>(
    py: Python<'py>,
    paths: Vec<std::path::PathBuf>,
    columns: Option<String>,
    topic: Option<String>,
    json_pointers: Option<String>,
    units: Option<String>,
    salvage: bool,
    options: Option<&Bound<'_, PyDict>>,
    force: bool,
    validate: bool,
    location: Option<String>,
    date: Option<String>,
    device_from: Option<String>,
    jobs: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let selection = magcal_io::log::Selection { columns, topic, json_pointers, units, salvage, instance: None };
    let request = request(None, options, force, validate, location, date)?;
    let batch = magcal_io::fleet::Batch::new(selection, request, device_from.as_deref()).map_err(log_err)?;
    let paths = magcal_io::fleet::expand(&paths).map_err(log_err)?;
    let (rows, _) = py.detach(|| batch.run_on(jobs, &paths, &Keywords, &|| {})).map_err(log_err)?;
    let table = PyDict::new(py);
    let cells: Vec<Vec<magcal_io::fleet::Cell>> = rows.iter().map(magcal_io::fleet::Row::cells).collect();
    for (c, name) in magcal_io::fleet::column_names().into_iter().enumerate() {
        let column = PyList::empty(py);
        for row in &cells {
            match &row[c] {
                magcal_io::fleet::Cell::Text(t) => column.append(t.as_deref())?,
                magcal_io::fleet::Cell::Number(n) => column.append(*n)?,
            }
        }
        table.set_item(name, column)?;
    }
    Ok(table)
}

/// The logs a batch's arguments name (`fleet::expand`: directories walked, globs expanded),
/// sorted: what `magcal.dask` cuts into tasks.
#[pyfunction]
fn _expand_paths(paths: Vec<std::path::PathBuf>) -> PyResult<Vec<std::path::PathBuf>> {
    magcal_io::fleet::expand(&paths).map_err(log_err)
}

/// The history of a table given as columns (see `magcal.history`): the CLI's `history --json`.
#[pyfunction]
fn _history<'py>(py: Python<'py>, columns: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyAny>> {
    use magcal_io::fleet::{Cell, Row};
    let names = magcal_io::fleet::column_names();
    let mut lists = Vec::with_capacity(names.len());
    for name in &names {
        let column = columns.get_item(name)?.ok_or_else(|| {
            PyValueError::new_err(format!("the table has no column {name:?}: expected calibrate_many's"))
        })?;
        lists.push(column.extract::<Vec<Bound<'py, PyAny>>>()?);
    }
    let n = lists.first().map_or(0, Vec::len);
    if lists.iter().any(|l| l.len() != n) {
        return Err(PyValueError::new_err("the table's columns are not all as long"));
    }
    let mut rows = Vec::with_capacity(n);
    for r in 0..n {
        let cells: Vec<Cell> = lists
            .iter()
            .map(|l| {
                let v = &l[r];
                if v.is_none() {
                    Ok(Cell::Text(None))
                } else if let Ok(x) = v.extract::<f64>() {
                    Ok(Cell::Number(Some(x)))
                } else {
                    v.extract::<String>().map(|t| Cell::Text(Some(t)))
                }
            })
            .collect::<PyResult<_>>()?;
        rows.push(
            Row::from_cells(&cells)
                .ok_or_else(|| PyValueError::new_err(format!("row {r} is not a row of the table")))?,
        );
    }
    let devices = magcal_io::fleet::history(&rows);
    json_value(py, &magcal_io::fleet::history_json(&devices, &rows))
}

/// Refused where the CLI refuses, in the words of the workflow's refusal: a predicted error
/// above the tolerance or unknown, unless forced.
fn refuse_unless(cal: &Calibration, force: bool, units: Option<&str>) -> PyResult<()> {
    match cal.quality.as_ref().and_then(|q| q.warnings.refusal()) {
        Some(w) if !force => {
            let why = magcal_io::figures::warning(w, &magcal_io::figures::Unit::of(units, cal.field));
            Err(log_err(magcal_io::Error::Refused { name: "the samples".into(), why }))
        }
        _ => Ok(()),
    }
}

/// A calibration session (see `magcal.LiveCalibrator`): samples pushed in, re-fitted as they grow.
#[pyclass(name = "_LiveCalibrator", module = "magcal._magcal")]
struct PyLiveCalibrator {
    session: LiveCalibrator,
    units: Option<String>,
    field_source: Option<String>,
}

impl PyLiveCalibrator {
    fn document(&self, cal: &Calibration) -> PyCalibration {
        let mut doc = CalibrationDocument::new(cal, self.units.clone());
        doc.field_source = self.field_source.clone();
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
    #[pyo3(signature = (options=None, units=None, location=None, date=None))]
    fn new(
        options: Option<&Bound<'_, PyDict>>,
        units: Option<String>,
        location: Option<String>,
        date: Option<String>,
    ) -> PyResult<Self> {
        let units = spelled(units);
        let resolved = request(None, options, false, false, location, date)?
            .resolve("the samples", units.as_deref(), || Err(magcal_io::request::NO_RATE.into()))
            .map_err(log_err)?;
        let Settings::Geometric(geo) = resolved.settings else {
            return Err(PyValueError::new_err("a live session fits the ellipsoid: expected no network option"));
        };
        let field_source = resolved.field_source;
        Ok(Self { session: LiveCalibrator::new(geo).map_err(core_err)?, units, field_source })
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
    #[pyo3(signature = (force=false))]
    fn calibration(&mut self, py: Python<'_>, force: bool) -> PyResult<PyCalibration> {
        if self.session.samples().len() > self.session.fitted() || self.session.latest().is_none() {
            self.refit(py);
        }
        match self.session.latest().expect("fitted above") {
            Ok(cal) => {
                refuse_unless(cal, force, self.units.as_deref())?;
                Ok(self.document(cal))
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

/// Statistics of |h| of an (N, 3) array: count, mean, std, variance, ptp, rms_error (about the mean).
#[pyfunction]
fn _metrics<'py>(py: Python<'py>, samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Bound<'py, PyDict>> {
    let flat = copied(samples)?;
    let samples = flat.as_chunks::<3>().0;
    let m = py.detach(|| {
        let mut s = MagnitudeStats::new();
        samples.iter().for_each(|&x| s.push_vector(x));
        let mean = s.finish(0.0).mean;
        s.finish(mean)
    });
    metrics_dict(py, &m)
}

/// Coverage of the sphere of directions: about `calibration`'s offset, through its matrix; or,
/// without one, about the centre of a sphere fit to the samples.
#[pyfunction]
#[pyo3(signature = (samples, calibration=None))]
fn _coverage(py: Python<'_>, samples: &Bound<'_, PyArray2<f64>>, calibration: Option<&PyCalibration>) -> PyResult<f64> {
    let flat = copied(samples)?;
    let samples = flat.as_chunks::<3>().0;
    let given = calibration.map(|c| c.cal);
    py.detach(|| {
        let cal = match given {
            Some(c) => c,
            None => magcal_core::calibrate(
                samples,
                &Options { fit: FitKind::Offset.into(), min_coverage: Some(0.0), ..Options::default() },
            )?,
        };
        Ok(cal.assess_samples(samples, None).coverage)
    })
    .map_err(core_err)
}

/// The report's coverage map of `samples` calibrated by `calibration`: the hits of each of the
/// 100 equal-area cells, and each cell's bounds `[z_low, z_high, azimuth_low, azimuth_high]`
/// (azimuth in radians).
#[pyfunction]
fn _coverage_cells(
    py: Python<'_>,
    samples: &Bound<'_, PyArray2<f64>>,
    calibration: &PyCalibration,
) -> PyResult<(Vec<u32>, Vec<[f64; 4]>)> {
    let flat = copied(samples)?;
    let samples = flat.as_chunks::<3>().0;
    let cal = calibration.cal;
    let map = py.detach(|| {
        let mut map = CoverageMap::new();
        samples.iter().for_each(|&x| map.push(cal.apply(x)));
        map
    });
    let bounds = (0..COVERAGE_CELLS).map(|i| map.grid().bounds(i)).collect();
    Ok((map.hits().to_vec(), bounds))
}

/// Moving average over `window` samples: (N − window + 1, 3).
#[pyfunction]
fn _moving_average<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyArray2<f64>>,
    window: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    filter::check_window(window, samples.shape()[0]).map_err(core_err)?;
    let flat = copied(samples)?;
    let samples = flat.as_chunks::<3>().0;
    let out = py
        .detach(|| {
            let mut avg = magcal_core::MovingAverage::new(window)?;
            let mut out = Vec::new();
            samples.iter().for_each(|&x| out.extend(avg.push(x)));
            Ok::<_, magcal_core::Error>(out)
        })
        .map_err(core_err)?;
    let flat: Vec<f64> = out.iter().flatten().copied().collect();
    Ok(Array2::from_shape_vec((out.len(), 3), flat).expect("rows of 3").into_pyarray(py))
}

/// What `_read_log` returns: samples (N, 3), times (N,) in seconds or None, units, the three
/// column or field names, the MCAP topic, what `salvage` dropped, the declared sample rate,
/// what the reader assumed that the file does not say, the device id, the vehicle log's instance,
/// the channels beside the field.
type LogParts<'py> = (
    Bound<'py, PyArray2<f64>>,
    Option<Bound<'py, PyArray1<f64>>>,
    Option<String>,
    [String; 3],
    Option<String>,
    Option<String>,
    Option<f64>,
    Option<String>,
    Option<u32>,
    Option<u32>,
    Vec<ChannelParts<'py>>,
);

/// One channel for Python: its name, source, column names, units, times (s) and rows (N, k).
type ChannelParts<'py> =
    (String, String, Vec<String>, Vec<String>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// Magnetometer logs read from a file by the log library's readers (see `magcal.read_log`): the
/// one the file holds, or with `all` every magnetometer of a vehicle log.
#[pyfunction]
#[pyo3(signature = (path, columns=None, topic=None, json_pointers=None, units=None, salvage=false, instance=None, all=false))]
// Python's keyword arguments, one for each of the reader's selection fields.
#[allow(clippy::too_many_arguments)]
fn _read_log<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    columns: Option<String>,
    topic: Option<String>,
    json_pointers: Option<String>,
    units: Option<String>,
    salvage: bool,
    instance: Option<u32>,
    all: bool,
) -> PyResult<Vec<LogParts<'py>>> {
    let selection = magcal_io::log::Selection { columns, topic, json_pointers, units, salvage, instance };
    let logs = py
        .detach(|| match all {
            true => magcal_io::log::read_all(&path, &selection),
            false => magcal_io::log::read(&path, &selection).map(|l| vec![l]),
        })
        .map_err(log_err)?;
    Ok(logs.into_iter().map(|log| log_parts(py, log)).collect())
}

/// One log as `_read_log` returns it.
fn log_parts(py: Python<'_>, log: magcal_io::log::Log) -> LogParts<'_> {
    let flat: Vec<f64> = log.samples.into_flattened();
    let samples = Array2::from_shape_vec((flat.len() / 3, 3), flat).expect("rows of 3").into_pyarray(py);
    let time = log.time_ns.map(|t| Array1::from_vec(seconds(t)).into_pyarray(py));
    let (units, columns, topic, salvaged, rate) = (log.units, log.columns, log.topic, log.salvaged, log.declared_rate);
    let channels = log
        .channels
        .into_iter()
        .map(|c| {
            let k = c.columns.len();
            let n = c.time_ns.len();
            let time = Array1::from_vec(seconds(c.time_ns)).into_pyarray(py);
            let rows = Array2::from_shape_vec((n, k), c.values).expect("rows of k").into_pyarray(py);
            let (names, units): (Vec<String>, Vec<String>) = c.columns.into_iter().unzip();
            (c.name, c.source, names, units, time, rows)
        })
        .collect();
    (samples, time, units, columns, topic, salvaged, rate, log.assumed, log.device_id, log.instance, channels)
}

/// Nanoseconds as seconds, converted in place (a log's times are as long as its samples).
fn seconds(time_ns: Vec<i64>) -> Vec<f64> {
    time_ns.into_iter().map(|ns| ns as f64 * 1e-9).collect()
}

/// A simulated fluxgate: (time (N,), samples (N, 3), directions (N, 3), truth Calibration).
/// Settings left out (or None) take the core's defaults (`Scenario::DEFAULT`).
#[pyfunction]
#[pyo3(signature = (settings=None))]
#[allow(clippy::type_complexity)]
fn _simulate<'py>(
    py: Python<'py>,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, PyCalibration)> {
    let mut s = Scenario::DEFAULT;
    for (key, value) in settings.into_iter().flat_map(|d| d.iter()) {
        let key: String = key.extract()?;
        match key.as_str() {
            "coverage" => s.coverage = value.extract()?,
            "samples" => s.samples = value.extract()?,
            "duration" => s.duration = Some(value.extract()?),
            "rotation" => s.rotation = value.extract()?,
            "noise" => s.noise = value.extract()?,
            "rate" => s.rate = value.extract()?,
            "bandwidth" => s.bandwidth = Some(value.extract()?),
            "lsb" => s.lsb = Some(value.extract()?),
            "field" => s.field = value.extract()?,
            "seed" => s.seed = value.extract()?,
            other => return Err(PyTypeError::new_err(format!("simulate() got an unknown setting {other:?}"))),
        }
    }
    let settings = s.settings();
    settings.validate().map_err(core_err)?;
    // Time, samples and directions, each made once in Rust and copied once into numpy.
    let n = match settings.trajectory {
        simulation::Trajectory::Coverage { samples, .. } => samples as f64,
        simulation::Trajectory::Tumble { duration, .. } => duration * settings.rate,
    };
    affordable("simulate", n * 2.0 * (8.0 + 24.0 + 24.0))?;
    let sim = py.detach(|| simulation::simulate(&settings)).map_err(core_err)?;
    let truth = CalibrationDocument::new(&sim.truth, Some("nT".into()));
    let rows = |v: &[[f64; 3]]| {
        Array2::from_shape_vec((v.len(), 3), v.iter().flatten().copied().collect()).expect("rows of 3")
    };
    Ok((
        Array1::from_vec(sim.time.clone()).into_pyarray(py),
        rows(&sim.samples).into_pyarray(py),
        rows(&sim.directions).into_pyarray(py),
        PyCalibration {
            cal: sim.truth,
            doc: CalibrationDocument { simulation: Some(document::simulation_settings(&settings)), ..truth },
        },
    ))
}

/// The `magcal._magcal` extension module.
#[pymodule]
fn _magcal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("CalibrationError", m.py().get_type::<CalibrationError>())?;
    m.add("LogError", m.py().get_type::<LogError>())?;
    m.add_class::<PyCalibration>()?;
    m.add_class::<PyLiveCalibrator>()?;
    m.add_function(wrap_pyfunction!(_calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(_calibrate_flight, m)?)?;
    m.add_function(wrap_pyfunction!(_calibrate_many, m)?)?;
    m.add_function(wrap_pyfunction!(_history, m)?)?;
    m.add_function(wrap_pyfunction!(_expand_paths, m)?)?;
    m.add_function(wrap_pyfunction!(_request_options, m)?)?;
    m.add_function(wrap_pyfunction!(_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(_coverage, m)?)?;
    m.add_function(wrap_pyfunction!(_coverage_cells, m)?)?;
    m.add_function(wrap_pyfunction!(_moving_average, m)?)?;
    m.add_function(wrap_pyfunction!(_simulate, m)?)?;
    m.add_function(wrap_pyfunction!(_read_log, m)?)?;
    Ok(())
}
