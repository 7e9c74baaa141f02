//! Calibration files in: the JSON a calibration was written as (`magcal/1`), read with a bound
//! and checked, for the commands that use one (apply, export, report).

use std::io::Read;
use std::path::Path;

use magcal_core::Calibration;
use magcal_core::document::CalibrationDocument;

use crate::error::{Error, Result, Setting};
use crate::message;

/// The most a calibration file may hold: 16 MiB (one is a few kilobytes; a device or a wrong
/// file given in its place would otherwise be read without end).
pub const MAX_CALIBRATION_BYTES: u64 = 16 << 20;

/// Reads and checks a calibration JSON file of one calibration: the model, and the document it
/// came from. A file of several (a vehicle log's magnetometers) is refused naming
/// [`Setting::Instance`]; [`read_all`] takes it.
pub fn read(path: &Path) -> Result<(Calibration, CalibrationDocument)> {
    of_instance(&path.display().to_string(), read_all(path)?, None)
}

/// The calibration of `instance` in `all` (as [`read_all`] gives them for the file `name`): the
/// one whose `instance` it is, or the only one of a file of one.
pub fn of_instance(
    name: &str,
    mut all: Vec<(Calibration, CalibrationDocument)>,
    instance: Option<u32>,
) -> Result<(Calibration, CalibrationDocument)> {
    if all.len() == 1 && (instance.is_none() || all[0].1.instance.is_none()) {
        return Ok(all.remove(0));
    }
    let held: Vec<String> = all.iter().map(|(_, d)| describe(d)).collect();
    let Some(wanted) = instance else {
        return Err(Error::format(
            name,
            message![
                format!("holds {} calibrations ({}); choose one with ", all.len(), held.join(", ")),
                Setting::Instance
            ],
        ));
    };
    let at = all.iter().position(|(_, d)| d.instance == Some(wanted)).ok_or_else(|| {
        Error::format(name, message![format!("holds no calibration of instance {wanted}, only {}", held.join(", "))])
    })?;
    Ok(all.swap_remove(at))
}

/// A calibration's magnetometer in a few words: "instance 1 (device 396321)".
fn describe(doc: &CalibrationDocument) -> String {
    let what = doc.instance.map_or("one magnetometer".to_string(), |i| format!("instance {i}"));
    match doc.device_id {
        Some(id) => format!("{what} (device {id})"),
        None => what,
    }
}

/// Reads and checks a calibration JSON file: one document, or an array of them (one per
/// magnetometer of a vehicle log), each with its model.
pub fn read_all(path: &Path) -> Result<Vec<(Calibration, CalibrationDocument)>> {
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
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let not = |e: serde_json::Error| Error::format(&name, format!("not a magcal calibration JSON ({e})"));
    let docs = match text.trim_start().starts_with('[') {
        true => serde_json::from_str::<Vec<CalibrationDocument>>(text).map_err(not)?,
        false => vec![CalibrationDocument::from_json(text).map_err(not)?],
    };
    if docs.is_empty() {
        return Err(Error::format(&name, "an empty array: expected one calibration or an array of them"));
    }
    let many = docs.len() > 1;
    docs.into_iter()
        .enumerate()
        .map(|(i, doc)| {
            let which = if many { format!(" (calibration {i} of the array)") } else { String::new() };
            let cal =
                doc.calibration().map_err(|e| Error::format(&name, format!("unusable calibration{which}: {e}")))?;
            Ok((cal, doc))
        })
        .collect()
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
    let tesla_per = magcal_core::tesla_per;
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
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
