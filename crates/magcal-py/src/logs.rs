//! Logs read by the log library's readers, as Python values: each a dict whose keys are the
//! fields of `magcal.Log` (its channels those of `magcal.Channel`, and their name), so that the
//! pure-Python half builds them by name.

use numpy::IntoPyArray;
use numpy::ndarray::{Array1, Array2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::log_err;

/// Magnetometer logs read from a file by the log library's readers (see `magcal.read_log`): the
/// one the file holds, or with `all` every magnetometer of a vehicle log.
#[pyfunction]
#[pyo3(signature = (path, *, columns=None, topic=None, json_pointers=None, units=None, salvage=false, instance=None, all=false))]
// Python's keyword arguments, one for each of the reader's selection fields.
#[allow(clippy::too_many_arguments)]
pub(crate) fn _read_log<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    columns: Option<String>,
    topic: Option<String>,
    json_pointers: Option<String>,
    units: Option<String>,
    salvage: bool,
    instance: Option<u32>,
    all: bool,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let selection = magcal_io::log::Selection { columns, topic, json_pointers, units, salvage, instance };
    let logs = py
        .detach(|| match all {
            true => magcal_io::log::read_all(&path, &selection),
            false => magcal_io::log::read(&path, &selection).map(|l| vec![l]),
        })
        .map_err(log_err)?;
    logs.into_iter().map(|log| log_parts(py, log)).collect()
}

/// One log as `_read_log` returns it: samples (N, 3), time (N,) in seconds or None, units,
/// columns, topic, salvaged, declared_rate, assumed, device_id, instance, channels.
fn log_parts(py: Python<'_>, log: magcal_io::log::Log) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let flat: Vec<f64> = log.samples.into_flattened();
    d.set_item("samples", Array2::from_shape_vec((flat.len() / 3, 3), flat).expect("rows of 3").into_pyarray(py))?;
    d.set_item("time", log.time_ns.map(|t| Array1::from_vec(seconds(t)).into_pyarray(py)))?;
    d.set_item("units", log.units)?;
    d.set_item("columns", log.columns)?;
    d.set_item("topic", log.topic)?;
    d.set_item("salvaged", log.salvaged)?;
    d.set_item("declared_rate", log.declared_rate)?;
    d.set_item("assumed", log.assumed)?;
    d.set_item("device_id", log.device_id)?;
    d.set_item("instance", log.instance)?;
    let mut channels = Vec::with_capacity(log.channels.len());
    // The logs of one file share their channels: each is converted from the shared copy.
    for c in log.channels.iter() {
        let channel = PyDict::new(py);
        let (k, n) = (c.columns.len(), c.time_ns.len());
        let (names, units): (Vec<&str>, Vec<&str>) = c.columns.iter().map(|(n, u)| (n.as_str(), u.as_str())).unzip();
        channel.set_item("name", &c.name)?;
        channel.set_item("source", &c.source)?;
        channel.set_item("columns", names)?;
        channel.set_item("units", units)?;
        channel.set_item("time", Array1::from_iter(c.time_ns.iter().map(|&ns| ns as f64 * 1e-9)).into_pyarray(py))?;
        channel.set_item(
            "values",
            Array2::from_shape_vec((n, k), c.values.clone()).expect("rows of k").into_pyarray(py),
        )?;
        channels.push(channel);
    }
    d.set_item("channels", channels)?;
    Ok(d)
}

/// Nanoseconds as seconds, converted in place (a log's times are as long as its samples).
fn seconds(time_ns: Vec<i64>) -> Vec<f64> {
    time_ns.into_iter().map(|ns| ns as f64 * 1e-9).collect()
}
