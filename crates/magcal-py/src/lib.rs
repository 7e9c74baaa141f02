//! Python bindings of magcal-core: the same calibration code the CLI and the firmware run.
//!
//! This module is thin on purpose: the pure-Python layer (`python/magcal/__init__.py`) checks
//! shapes and converts dtypes; here arrays are copied while the GIL is held (another thread may
//! resize them once it is released), the GIL is released while the core works, core errors
//! become `magcal.CalibrationError`, and the log library's errors the exceptions Python users
//! expect (`log_err`), its settings named as keyword arguments. A long calibration runs on a
//! thread of its own while the caller checks Python's signals (`signals`), so Ctrl-C stops the
//! wait at once.

mod arrays;
mod calibration;
mod errors;
mod fleet;
mod live;
mod logs;
mod metrics;
mod request;
mod signals;
mod simulate;

use pyo3::prelude::*;

/// The `magcal._magcal` extension module.
#[pymodule]
fn _magcal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("CalibrationError", m.py().get_type::<errors::CalibrationError>())?;
    m.add("LogError", m.py().get_type::<errors::LogError>())?;
    m.add_class::<calibration::PyCalibration>()?;
    m.add_class::<live::PyLiveCalibrator>()?;
    m.add_function(wrap_pyfunction!(request::_calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(request::_calibrate_flight, m)?)?;
    m.add_function(wrap_pyfunction!(request::_request_options, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::_calibrate_many, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::_history, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::_expand_paths, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::_coverage, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::_coverage_cells, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::_moving_average, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::_simulate, m)?)?;
    m.add_function(wrap_pyfunction!(logs::_read_log, m)?)?;
    Ok(())
}
