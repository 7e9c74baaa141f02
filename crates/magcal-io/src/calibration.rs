//! Calibration files in: the JSON a calibration was written as (`magcal/1`), read with a bound
//! and checked, for the commands that use one (apply, export, report).

use std::io::Read;
use std::path::Path;

use magcal_core::Calibration;
use magcal_core::document::CalibrationDocument;

use crate::error::{Error, Result};

/// The most a calibration file may hold: 16 MiB (one is a few kilobytes; a device or a wrong
/// file given in its place would otherwise be read without end).
pub const MAX_CALIBRATION_BYTES: u64 = 16 << 20;

/// Reads and checks a calibration JSON file: the model, and the document it came from.
pub fn read(path: &Path) -> Result<(Calibration, CalibrationDocument)> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| Error::reading(&name, e))?;
    let mut bytes = Vec::new();
    file.take(MAX_CALIBRATION_BYTES + 1).read_to_end(&mut bytes).map_err(|e| Error::reading(&name, e))?;
    if bytes.len() as u64 > MAX_CALIBRATION_BYTES {
        return Err(Error::format(
            &name,
            format!(
                "more than {} MiB: expected a magcal calibration JSON (a few kilobytes)",
                MAX_CALIBRATION_BYTES >> 20
            ),
        ));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        Error::format(
            &name,
            format!("not a magcal calibration JSON (invalid UTF-8 at byte {})", e.utf8_error().valid_up_to()),
        )
    })?;
    // A byte-order mark (an editor on Windows may write one) is not JSON, and says nothing.
    let doc = CalibrationDocument::from_json(text.strip_prefix('\u{feff}').unwrap_or(&text))
        .map_err(|e| Error::format(&name, format!("not a magcal calibration JSON ({e})")))?;
    let cal = doc.calibration().map_err(|e| Error::format(&name, format!("unusable calibration: {e}")))?;
    Ok((cal, doc))
}

/// The calibration `cal`, in `cal_units`, for a log in `log_units`: the same when the units are
/// the same (µT and uT are) or either is unknown; converted exactly when both are field units
/// (b and B scale, M does not: h_c = M (h_r − b) holds in any unit), with a note saying so;
/// refused when one is a field unit and the other is not (counts against tesla).
pub fn in_log_units(
    cal: &Calibration,
    cal_units: Option<&str>,
    log_units: Option<&str>,
    cal_name: &str,
    log_name: &str,
) -> Result<(Calibration, Option<String>)> {
    let (Some(from), Some(to)) = (cal_units, log_units) else { return Ok((*cal, None)) };
    let tesla_per = magcal_core::choice::tesla_per;
    let same = |a: &str, b: &str| a == b || (tesla_per(a).is_some() && tesla_per(a) == tesla_per(b));
    if same(from, to) {
        return Ok((*cal, None));
    }
    let (Some(t_from), Some(t_to)) = (tesla_per(from), tesla_per(to)) else {
        return Err(Error::Model {
            message: format!(
                "{cal_name}: the calibration is in {from} but {log_name} is in {to}, and one is not a unit of field: \
                 expected a calibration of this log's units"
            )
            .into(),
        });
    };
    // A reading of k log units is k·t_to/t_from calibration units.
    let per = t_to / t_from;
    let mut converted = *cal;
    converted.offset = cal.offset.map(|b| b / per);
    converted.field = cal.field / per;
    let note = format!("the calibration is in {from} and the log in {to}: its offset and field converted to {to}");
    Ok((converted, Some(note)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_not_a_calibration_is_refused_saying_what_it_is() {
        let dir = std::env::temp_dir().join(format!("magcal-io-calibration-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("not.json");
        std::fs::write(&path, "{\"hello\": 1}").unwrap();
        assert!(read(&path).unwrap_err().to_string().contains("not a magcal calibration JSON"));
        let missing = read(&dir.join("missing.json")).unwrap_err();
        assert_eq!(missing.io_kind(), Some(std::io::ErrorKind::NotFound));
        // A device that never ends is read up to the bound, then refused.
        if Path::new("/dev/zero").exists() {
            let e = read(Path::new("/dev/zero")).unwrap_err().to_string();
            assert!(e.contains("more than 16 MiB"), "{e}");
        }
    }
}
