//! The parts of `magcal-cli` that other programs test directly: reading logs ([`log`]) and
//! writing outputs without ever leaving a partial file ([`output`]). The fuzz targets in `fuzz/`
//! drive these; the commands themselves live in the binary.

pub mod log;
pub mod output;
