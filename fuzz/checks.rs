//! What each fuzz target asserts of one input. Shared by the fuzz targets (libFuzzer, nightly)
//! and by `crates/magcal-cli/tests/fuzz_replay.rs`, which replays the kept corpora and crash
//! reproducers on stable. Every check holds the project's promise for hostile input: an error
//! or a well-formed result, never a panic, an abort or a non-finite number passed on.

use magcal_core::document::CalibrationDocument;
use magcal_core::{FitChoice, FitKind, Options};
use magcal_io::log::{self, Log, Selection};

/// What every log a reader accepts must be: samples, all finite, times (if any) one per sample.
fn well_formed(log: &Log) {
    assert!(!log.samples.is_empty(), "a log with no samples was accepted");
    assert!(log.samples.iter().flatten().all(|v| v.is_finite()), "a non-finite reading was accepted");
    if let Some(t) = &log.time_ns {
        assert_eq!(t.len(), log.samples.len(), "times and samples differ in number");
    }
    for c in log.channels.iter() {
        assert_eq!(c.values.len(), c.time_ns.len() * c.columns.len(), "a channel's rows and times differ");
    }
}

/// The delimited-text reader, with column detection (and, when the input starts with a
/// `columns=` line, with that column choice).
pub fn text_log(data: &[u8]) {
    let (columns, body) = match data.strip_prefix(b"columns=").and_then(|rest| {
        let end = rest.iter().position(|&b| b == b'\n')?;
        Some((core::str::from_utf8(&rest[..end]).ok()?, &rest[end + 1..]))
    }) {
        Some((c, body)) => (Some(c), body),
        None => (None, data),
    };
    for salvage in [false, true] {
        let selection = Selection { columns: columns.map(str::to_owned), salvage, ..Selection::default() };
        if let Ok(log) = log::text::parse_bytes(body.to_vec(), "fuzz input", &selection) {
            well_formed(&log);
        }
    }
}

/// The MCAP reader and its CDR / JSON message decoders.
pub fn mcap_log(data: &[u8]) {
    for salvage in [false, true] {
        let selection = Selection { salvage, ..Selection::default() };
        if let Ok(log) = log::mcap::read_bytes(data, "fuzz input", &selection) {
            well_formed(&log);
        }
    }
}

/// The PX4 ULog reader: every instance it gives is well formed.
pub fn ulog_log(data: &[u8]) {
    vehicle_log(data, log::ulog::read_bytes);
    // Parsed as it is read, a few bytes a read, the log reads as it does whole (compared as
    // printed: a NaN channel value is not equal to itself).
    for salvage in [false, true] {
        let selection = Selection { salvage, ..Selection::default() };
        let whole = log::ulog::read_bytes(data, "fuzz input", &selection).map_err(|e| e.to_string());
        let trickle = Trickle { bytes: data, at: 0 };
        let streamed = log::ulog::read_from(trickle, "fuzz input", &selection).map_err(|e| e.to_string());
        assert_eq!(format!("{streamed:?}"), format!("{whole:?}"), "read as it arrives, the log reads otherwise");
    }
}

/// A reader that hands out a few bytes at a time (1 to 13, varying with the position).
struct Trickle<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl std::io::Read for Trickle<'_> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        let n = (1 + self.at % 13).min(out.len()).min(self.bytes.len() - self.at);
        out[..n].copy_from_slice(&self.bytes[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// The ArduPilot DataFlash reader: every compass it gives is well formed.
pub fn dataflash_log(data: &[u8]) {
    vehicle_log(data, log::dataflash::read_bytes);
}

/// A vehicle log reader, whole and salvaging: what it accepts holds a magnetometer at least,
/// each well formed.
fn vehicle_log(data: &[u8], read: fn(&[u8], &str, &Selection) -> magcal_io::Result<Vec<Log>>) {
    for salvage in [false, true] {
        let selection = Selection { salvage, ..Selection::default() };
        if let Ok(logs) = read(data, "fuzz input", &selection) {
            assert!(!logs.is_empty(), "a vehicle log with no magnetometer was accepted");
            logs.iter().for_each(well_formed);
        }
    }
}

/// The calibration JSON loader: a document that loads gives a finite, invertible model, and
/// writing it again and reading it back gives the same model to the bit.
pub fn calibration_json(data: &[u8]) {
    let Ok(text) = core::str::from_utf8(data) else { return };
    let Ok(doc) = CalibrationDocument::from_json(text) else { return };
    let Ok(cal) = doc.calibration() else { return };
    assert!(cal.matrix.iter().flatten().chain(&cal.offset).all(|v| v.is_finite()) && cal.field > 0.0);
    let again = doc.to_json().expect("a document whose model loads can be written");
    let back = CalibrationDocument::from_json(&again).expect("written JSON reads back").calibration();
    let back = back.expect("a written model loads");
    assert_eq!((back.matrix, back.offset, back.field), (cal.matrix, cal.offset, cal.field));
}

/// The fit on arbitrary finite samples: the input read as little-endian f64 triples (non-finite
/// triples skipped, at most 4,096), the first byte choosing the fit kind. A calibration that
/// comes back is finite with B > 0; anything else is an error.
pub fn fit(data: &[u8]) {
    let Some((&kind, rest)) = data.split_first() else { return };
    let samples: Vec<[f64; 3]> = rest
        .chunks_exact(24)
        .take(4096)
        .map(|c| core::array::from_fn(|k| f64::from_le_bytes(c[8 * k..8 * k + 8].try_into().expect("8 bytes"))))
        .filter(|v: &[f64; 3]| v.iter().all(|x| x.is_finite()))
        .collect();
    let fit = match kind % 4 {
        0 => FitChoice::Auto,
        1 => FitKind::Offset.into(),
        2 => FitKind::Diagonal.into(),
        _ => FitKind::Full.into(),
    };
    if let Ok(cal) = magcal_core::calibrate(&samples, &Options { fit, ..Options::default() }) {
        assert!(
            cal.matrix.iter().flatten().chain(&cal.offset).all(|v| v.is_finite()),
            "a non-finite calibration came back: {cal:?}"
        );
        assert!(cal.field.is_finite() && cal.field > 0.0, "field {}", cal.field);
    }
}
