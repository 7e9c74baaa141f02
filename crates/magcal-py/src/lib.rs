//! Python bindings of magcal-core. The full API arrives with the Python issue; for now the
//! module builds and reports its version.

use pyo3::prelude::*;

/// The `magcal._magcal` extension module.
#[pymodule]
fn _magcal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
