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
    let doc = CalibrationDocument::from_json(&text)
        .map_err(|e| Error::format(&name, format!("not a magcal calibration JSON ({e})")))?;
    let cal = doc.calibration().map_err(|e| Error::format(&name, format!("unusable calibration: {e}")))?;
    Ok((cal, doc))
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
