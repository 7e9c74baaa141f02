//! The figures of samples: |h| statistics, coverage, the coverage map, the moving average.

use magcal_core::filter;
use magcal_core::metrics::COVERAGE_CELLS;
use magcal_core::metrics::{CoverageMap, MagnitudeStats};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::copied;
use crate::calibration::{PyCalibration, metrics_dict};
use crate::errors::core_err;

/// Statistics of |h| of an (N, 3) array: count, mean, std, variance, ptp, rms_error (about the mean).
#[pyfunction]
pub(crate) fn _metrics<'py>(py: Python<'py>, samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Bound<'py, PyDict>> {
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
#[pyo3(signature = (samples, *, calibration=None))]
pub(crate) fn _coverage(
    py: Python<'_>,
    samples: &Bound<'_, PyArray2<f64>>,
    calibration: Option<&PyCalibration>,
) -> PyResult<f64> {
    let flat = copied(samples)?;
    let samples = flat.as_chunks::<3>().0;
    let given = calibration.map(|c| c.cal);
    py.detach(|| magcal_io::figures::coverage(samples, given.as_ref())).map_err(core_err)
}

/// The report's coverage map of `samples` calibrated by `calibration`: the hits of each of the
/// 100 equal-area cells, and each cell's bounds `[z_low, z_high, azimuth_low, azimuth_high]`
/// (azimuth in radians).
#[pyfunction]
#[pyo3(signature = (samples, *, calibration))]
pub(crate) fn _coverage_cells(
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
#[pyo3(signature = (samples, *, window))]
pub(crate) fn _moving_average<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyArray2<f64>>,
    window: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    filter::check_window(window, samples.shape()[0]).map_err(core_err)?;
    let flat = copied(samples)?;
    let samples = flat.as_chunks::<3>().0;
    let out = py
        .detach(|| {
            let mut avg = magcal_core::filter::MovingAverage::new(window)?;
            let mut out = Vec::new();
            samples.iter().for_each(|&x| out.extend(avg.push(x)));
            Ok::<_, magcal_core::Error>(out)
        })
        .map_err(core_err)?;
    let flat: Vec<f64> = out.iter().flatten().copied().collect();
    Ok(Array2::from_shape_vec((out.len(), 3), flat).expect("rows of 3").into_pyarray(py))
}
