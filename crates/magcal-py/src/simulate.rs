//! The simulated fluxgate.

use magcal_core::document::{self, CalibrationDocument};
use magcal_core::simulation::{self, Scenario};
use numpy::IntoPyArray;
use numpy::ndarray::{Array1, Array2};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::affordable;
use crate::calibration::PyCalibration;
use crate::errors::core_err;

/// A simulated fluxgate, as a dict of the fields of `magcal.Simulation`: time (N,), samples
/// (N, 3), directions (N, 3), truth. Settings left out take the core's defaults
/// (`Scenario::DEFAULT`).
#[pyfunction]
#[pyo3(signature = (**settings))]
pub(crate) fn _simulate<'py>(py: Python<'py>, settings: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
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
    let d = PyDict::new(py);
    d.set_item("time", Array1::from_vec(sim.time.clone()).into_pyarray(py))?;
    d.set_item("samples", rows(&sim.samples).into_pyarray(py))?;
    d.set_item("directions", rows(&sim.directions).into_pyarray(py))?;
    let doc = CalibrationDocument { simulation: Some(document::simulation_settings(&settings)), ..truth };
    d.set_item("truth", PyCalibration { cal: sim.truth, doc })?;
    Ok(d)
}
