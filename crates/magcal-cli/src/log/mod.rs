//! Magnetometer logs in: delimited text ([`text`]) and MCAP ([`mcap`]).

pub mod mcap;
pub mod text;

use std::path::Path;

use anyhow::Result;

/// A magnetometer log read from a file, whatever its format.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// Raw readings [x, y, z], in the file's units.
    pub samples: Vec<[f64; 3]>,
    /// Time of each sample in nanoseconds (MCAP log times; a text log's time column).
    pub time_ns: Option<Vec<i64>>,
    /// Sample rate (Hz) declared by a metadata line such as `Fs,50.00`.
    pub declared_rate: Option<f64>,
    /// Units of the readings when the file says (e.g. "uT"; "T" for ROS MagneticField).
    pub units: Option<String>,
    /// Where the three components came from: column names or numbers, or message fields.
    pub columns: [String; 3],
    /// The MCAP topic read.
    pub topic: Option<String>,
    /// The frame id of ROS messages, kept for the calibrated output.
    pub frame_id: Option<String>,
}

impl Log {
    /// Sample rate in Hz: samples − 1 over the time span, when times are known and increasing;
    /// else the declared rate.
    pub fn rate(&self) -> Option<f64> {
        if let Some(t) = &self.time_ns {
            let span = (t.last()? - t.first()?) as f64 * 1e-9;
            if t.len() > 1 && span > 0.0 && t.windows(2).all(|w| w[1] >= w[0]) {
                return Some((t.len() - 1) as f64 / span);
            }
        }
        self.declared_rate
    }
}

/// How to find the magnetometer in a log.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// Text logs: the three columns, by name or 0-based number ("mx,my,mz").
    pub columns: Option<String>,
    /// MCAP: the topic to read.
    pub topic: Option<String>,
    /// MCAP JSON channels: three JSON pointers ("/mag/x,/mag/y,/mag/z").
    pub json_pointers: Option<String>,
    /// Show a spinner on a terminal while reading.
    pub progress: bool,
}

/// Reads a log: MCAP when the file starts with the MCAP magic, else delimited text.
pub fn read(path: &Path, selection: &Selection) -> Result<Log> {
    if mcap::is_mcap(path) { mcap::read(path, selection) } else { text::read(path, selection.columns.as_deref()) }
}
