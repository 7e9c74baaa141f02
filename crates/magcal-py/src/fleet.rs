//! Many logs into one table on Rust threads (the log library's [`magcal_io::fleet::Batch`]),
//! and each device's history in such a table.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::calibration::json_value;
use crate::errors::{Keywords, log_err};
use crate::request::request;
use crate::signals::interruptible;

/// Many logs calibrated on Rust threads without the GIL (see `magcal.calibrate_many`): the table
/// as columns, each a list (text or None, numbers or None) under its name, in
/// `fleet::column_names` order; the rows in path order.
#[pyfunction]
#[pyo3(signature = (paths, *, columns=None, topic=None, json_pointers=None, units=None, salvage=false, device_from=None, jobs=None, **options))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn _calibrate_many<'py>(
    py: Python<'py>,
    paths: Vec<std::path::PathBuf>,
    columns: Option<String>,
    topic: Option<String>,
    json_pointers: Option<String>,
    units: Option<String>,
    salvage: bool,
    device_from: Option<String>,
    jobs: Option<usize>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let selection = magcal_io::log::Selection { columns, topic, json_pointers, units, salvage, instance: None };
    let request = request("calibrate_many", options)?;
    let batch = magcal_io::fleet::Batch::new(selection, request, device_from.as_deref()).map_err(log_err)?;
    let (paths, others) = magcal_io::fleet::expand_said(&paths, &[]).map_err(log_err)?;
    if !others.is_empty() {
        let list: Vec<String> = others.iter().take(5).map(|p| p.display().to_string()).collect();
        let message = format!(
            "{} files of the walk left out, their names say accelerometer or gyroscope ({}): name one to calibrate it",
            others.len(),
            list.join(", ")
        );
        py.import("warnings")?.call_method1("warn", (message,))?;
    }
    let (rows, _) = interruptible(py, move || batch.run_on(jobs, &paths, &Keywords, &|| {}))?.map_err(log_err)?;
    let table = PyDict::new(py);
    let cells: Vec<Vec<magcal_io::fleet::Cell>> = rows.iter().map(magcal_io::fleet::Row::cells).collect();
    for (c, name) in magcal_io::fleet::column_names().into_iter().enumerate() {
        let column = PyList::empty(py);
        let whole = magcal_io::fleet::INTEGER_COLUMNS.contains(&name);
        for row in &cells {
            match &row[c] {
                magcal_io::fleet::Cell::Text(t) => column.append(t.as_deref())?,
                magcal_io::fleet::Cell::Number(n) if whole => column.append(n.map(|v| v as i64))?,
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
pub(crate) fn _expand_paths(paths: Vec<std::path::PathBuf>) -> PyResult<Vec<std::path::PathBuf>> {
    magcal_io::fleet::expand(&paths, &[]).map_err(log_err)
}

/// The history of a table given as columns (see `magcal.history`): the CLI's `history --json`.
#[pyfunction]
pub(crate) fn _history<'py>(py: Python<'py>, columns: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyAny>> {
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
