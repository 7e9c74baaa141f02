//! The parts of `magcal-cli` that other programs use: reading logs ([`log`]), writing outputs
//! without ever leaving a partial file ([`output`]) and B from a geomagnetic model
//! ([`geomag`]). The fuzz targets in `fuzz/` and the Python package (`magcal.read_log`,
//! `calibrate(location=…)`) call these; the commands themselves live in the binary.

pub mod geomag;
pub mod log;
pub mod output;
