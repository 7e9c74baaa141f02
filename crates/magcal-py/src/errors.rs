//! The exceptions: the core's errors become `CalibrationError`, the log library's the
//! exceptions Python users expect, its settings spelled as this package's keyword arguments.

use magcal_io::Setting;
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyIsADirectoryError, PyOSError, PyPermissionError, PyValueError};
use pyo3::prelude::*;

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

pub(crate) fn core_err(e: magcal_core::Error) -> PyErr {
    CalibrationError::new_err(e.to_string())
}

/// A log library error as the exception a Python user expects: `FileNotFoundError`,
/// `PermissionError`, `IsADirectoryError` or another `OSError` for a file that cannot be read or
/// written; `ValueError` for a setting's value; `LogError` (a `CalibrationError`, so a
/// `ValueError`) for a file that is not a usable log. The words name keyword arguments.
pub(crate) fn log_err(e: magcal_io::Error) -> PyErr {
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

/// This package's spelling of the log library's settings: keyword arguments (`columns=`,
/// `method="network"`, `salvage=True`).
pub(crate) struct Keywords;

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
