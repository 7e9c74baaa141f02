//! Fleets: many logs calibrated at once on every core, one [`Row`] per log and magnetometer
//! (a log that fails gives a row with its reason and never stops the rest), and each device's
//! history judged against the calibrations' own uncertainty ([`history`]).
//!
//! A row is keyed by the log's path ([`row_path`], lossless), its content (a 128-bit XXH3 hash
//! of its bytes) and the options that made it, so a batch run again over the same table redoes
//! nothing ([`Batch::skip`]). The
//! device comes from the log (a vehicle log's device id) or from its path (a pattern with a
//! `device` group, e.g. the folder name); the time from the log (a vehicle log's GPS time, an
//! MCAP log's first message) or from the path (a `date` group).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use magcal_core::document::CalibrationDocument;
use rayon::prelude::*;

use crate::error::{Error, Part, Result, Setting, Spelling};
use crate::log::{self, Log, Selection};
use crate::message;
use crate::request::Request;
use crate::workflow::Input;

/// What a batch does to each log: the reader's selection, the calibration request, where the
/// device and the date come from when the log does not say.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// How the magnetometer is found in each log.
    pub selection: Selection,
    /// The calibration asked for.
    pub request: Request,
    /// A pattern over the path whose `device` group (else its whole match) names the device,
    /// and whose `date` group (`YYYY-MM-DD`, optionally `THH:MM:SS`) dates a log that does not.
    pub device_from: Option<regex::Regex>,
    /// The rows already done: their (path, hash, options) keys. A log is redone when any of
    /// them changed: its bytes, the options, or where it lies (a copy under another device's
    /// folder is another log).
    pub skip: HashSet<(String, String, String)>,
}

/// One log's magnetometer, calibrated or not.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Row {
    /// The log as given.
    pub path: String,
    /// XXH3-128 of its bytes, hex.
    pub hash: String,
    /// The options that made the row ([`Batch::options_key`]).
    pub options: String,
    /// The device: the log's own id, or the path's ([`Batch::device_from`]).
    pub device: Option<String>,
    /// Which magnetometer of a vehicle log.
    pub instance: Option<u32>,
    /// When the log was recorded, seconds since 1970-01-01 UTC, when known.
    pub time: Option<f64>,
    /// Where, degrees, when the log has a GPS fix.
    pub latitude: Option<f64>,
    /// Where, degrees.
    pub longitude: Option<f64>,
    /// Samples read.
    pub samples: usize,
    /// "accepted", "refused" (the calibration is in the row, its refusal in `reason`) or
    /// "failed" (no calibration: `reason` says why).
    pub status: String,
    /// The refusal or the failure, in one line.
    pub reason: Option<String>,
    /// The calibration; `None` for a failed log.
    pub calibration: Option<Fitted>,
    /// Its whole JSON, when the row was made here (not read from a table).
    pub document: Option<CalibrationDocument>,
}

/// A row's calibration, as the table holds it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fitted {
    /// "ellipsoid", "network", "reference".
    pub method: String,
    /// "offset", "diagonal", "full".
    pub fit: String,
    /// The log's units.
    pub units: Option<String>,
    /// M, row-major: h_c = M (h_r − b).
    pub matrix: [[f64; 3]; 3],
    /// b.
    pub offset: [f64; 3],
    /// B.
    pub field: f64,
    /// Predicted RMS error of |h_c| over the whole sphere, and its 90 % bound.
    pub predicted: Option<(f64, f64)>,
    /// 1σ of the offset, of the gains (relative) and of the axes' angles (radians).
    pub sigma: Option<[[f64; 3]; 3]>,
    /// Fraction of the sphere covered.
    pub coverage: Option<f64>,
    /// Reasons to distrust it.
    pub warnings: Vec<String>,
}

impl Fitted {
    /// The table's part of a calibration JSON.
    pub fn of(doc: &CalibrationDocument) -> Self {
        let u = doc.uncertainty.as_ref();
        Fitted {
            method: doc.method.clone(),
            fit: doc.fit.clone(),
            units: doc.units.clone(),
            matrix: doc.matrix,
            offset: doc.offset,
            field: doc.field,
            predicted: u.map(|u| (u.rms, u.upper)),
            sigma: u.map(|u| [u.offset, u.gains, u.nonorthogonality]),
            coverage: doc.coverage,
            warnings: doc.warnings.clone(),
        }
    }
}

/// The columns of a table, in order: the row's own, then M row-major (`m00` … `m22`), b, B, the
/// predicted error and the parameters' 1σ, the coverage, the warnings.
pub const COLUMNS: [&str; 39] = [
    "path",
    "hash",
    "options",
    "device",
    "instance",
    "time",
    "latitude",
    "longitude",
    "samples",
    "status",
    "reason",
    "method",
    "fit",
    "units",
    "m00",
    "m01",
    "m02",
    "m10",
    "m11",
    "m12",
    "m20",
    "m21",
    "m22",
    "b0",
    "b1",
    "b2",
    "field",
    "predicted_rms",
    "predicted_upper",
    "offset_sd0",
    "offset_sd1",
    "offset_sd2",
    "gains_sd0",
    "gains_sd1",
    "gains_sd2",
    "axes_sd0",
    "axes_sd1",
    "axes_sd2",
    "coverage",
];

/// A table cell.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    /// Text (empty: none).
    Text(Option<String>),
    /// A number (`None`: none).
    Number(Option<f64>),
}

impl Row {
    /// The row's cells in [`COLUMNS`] order, then its warnings joined by "; " (the last column,
    /// `warnings`).
    pub fn cells(&self) -> Vec<Cell> {
        let text = |s: Option<&str>| Cell::Text(s.map(str::to_owned));
        let number = Cell::Number;
        let c = self.calibration.as_ref();
        let sigma = c.and_then(|c| c.sigma);
        let mut cells = vec![
            text(Some(&self.path)),
            text(Some(&self.hash)),
            text(Some(&self.options)),
            text(self.device.as_deref()),
            number(self.instance.map(f64::from)),
            number(self.time),
            number(self.latitude),
            number(self.longitude),
            number(Some(self.samples as f64)),
            text(Some(&self.status)),
            text(self.reason.as_deref()),
            text(c.map(|c| c.method.as_str())),
            text(c.map(|c| c.fit.as_str())),
            text(c.and_then(|c| c.units.as_deref())),
        ];
        cells.extend((0..9).map(|k| number(c.map(|c| c.matrix[k / 3][k % 3]))));
        cells.extend((0..3).map(|k| number(c.map(|c| c.offset[k]))));
        cells.push(number(c.map(|c| c.field)));
        cells.push(number(c.and_then(|c| c.predicted).map(|p| p.0)));
        cells.push(number(c.and_then(|c| c.predicted).map(|p| p.1)));
        cells.extend((0..9).map(|k| number(sigma.map(|s| s[k / 3][k % 3]))));
        cells.push(number(c.and_then(|c| c.coverage)));
        let warnings = c.map(|c| c.warnings.join("; ")).filter(|w| !w.is_empty());
        cells.push(text(warnings.as_deref()));
        cells
    }

    /// A row from its cells in [`column_names`] order (as [`Row::cells`] gives them); `None`
    /// when there are not as many or a number is not where one belongs.
    pub fn from_cells(cells: &[Cell]) -> Option<Row> {
        if cells.len() != COLUMNS.len() + 1 {
            return None;
        }
        let text = |i: usize| match &cells[i] {
            Cell::Text(t) => Some(t.clone()),
            Cell::Number(n) => Some(n.map(|v| v.to_string())),
        };
        let number = |i: usize| match &cells[i] {
            Cell::Number(n) => Some(*n),
            Cell::Text(None) => Some(None),
            Cell::Text(Some(t)) => t.parse::<f64>().ok().map(Some),
        };
        let numbers = |from: usize, count: usize| -> Option<Vec<f64>> {
            (from..from + count).map(|i| number(i).flatten()).collect()
        };
        let calibration = match (text(11)?, numbers(14, 13)) {
            (Some(method), Some(v)) => Some(Fitted {
                method,
                fit: text(12)?.unwrap_or_default(),
                units: text(13)?,
                matrix: core::array::from_fn(|i| core::array::from_fn(|j| v[3 * i + j])),
                offset: [v[9], v[10], v[11]],
                field: v[12],
                predicted: number(27)?.zip(number(28)?),
                sigma: numbers(29, 9).map(|s| core::array::from_fn(|i| core::array::from_fn(|j| s[3 * i + j]))),
                coverage: number(38)?,
                warnings: text(39)?.map(|w| w.split("; ").map(str::to_owned).collect()).unwrap_or_default(),
            }),
            _ => None,
        };
        Some(Row {
            path: text(0)?.unwrap_or_default(),
            hash: text(1)?.unwrap_or_default(),
            options: text(2)?.unwrap_or_default(),
            device: text(3)?,
            instance: number(4)?.map(|v| v as u32),
            time: number(5)?,
            latitude: number(6)?,
            longitude: number(7)?,
            samples: number(8)?.unwrap_or(0.0) as usize,
            status: text(9)?.unwrap_or_default(),
            reason: text(10)?,
            calibration,
            document: None,
        })
    }
}

/// The columns that hold whole numbers (written as integers, not floats, in Parquet and by
/// Python): which magnetometer, how many samples.
pub const INTEGER_COLUMNS: [&str; 2] = ["instance", "samples"];

/// The columns with the last, `warnings`.
pub fn column_names() -> Vec<&'static str> {
    COLUMNS.iter().copied().chain(["warnings"]).collect()
}

impl Batch {
    /// A batch of the reader's `selection` and the calibration `request`, the device and date
    /// from the path by the regular expression `device_from` (checked here), no row skipped.
    pub fn new(selection: Selection, request: Request, device_from: Option<&str>) -> Result<Batch> {
        let device_from = match device_from {
            Some(pattern) => Some(regex::Regex::new(pattern).map_err(|e| {
                // The regex crate draws the error over several lines; its last says what.
                let why = e.to_string();
                let why = why.lines().map(str::trim).rfind(|l| !l.is_empty()).unwrap_or("").to_owned();
                Error::Setting {
                    setting: Setting::DeviceFrom,
                    message: message![
                        Part::Given(Setting::DeviceFrom, pattern.to_owned()),
                        format!(": not a regular expression ({why})")
                    ],
                }
            })?),
            None => None,
        };
        Ok(Batch { selection, request, device_from, skip: HashSet::new() })
    }

    /// Skips the rows of `table` made with this batch's options (a rerun redoes only what
    /// changed).
    pub fn skip_done(&mut self, table: &[Row]) {
        let key = self.options_key();
        self.skip = table
            .iter()
            .filter(|r| r.options == key)
            .map(|r| (r.path.clone(), r.hash.clone(), r.options.clone()))
            .collect();
    }

    /// [`Batch::run`] on `jobs` threads (`None`: one per core).
    pub fn run_on(
        &self,
        jobs: Option<usize>,
        paths: &[PathBuf],
        spell: &(dyn Spelling + Sync),
        done: &(dyn Fn() + Sync),
    ) -> Result<(Vec<Row>, usize)> {
        let pool =
            rayon::ThreadPoolBuilder::new().num_threads(jobs.unwrap_or(0)).build().map_err(|e| Error::Setting {
                setting: Setting::Jobs,
                message: message![
                    Part::Given(Setting::Jobs, format!("{}", jobs.unwrap_or(0))),
                    format!(": cannot start the threads: {e}")
                ],
            })?;
        Ok(pool.install(|| self.run(paths, spell, done)))
    }

    /// The key of the options: what the rows were made with, so that a change of them redoes
    /// the logs (the library's version included).
    pub fn options_key(&self) -> String {
        let s = &self.selection;
        format!(
            "magcal {} {:?} columns={:?} topic={:?} json_pointers={:?} units={:?} salvage={} instance={:?} device_from={:?}",
            env!("CARGO_PKG_VERSION"),
            self.request,
            s.columns,
            s.topic,
            s.json_pointers,
            s.units,
            s.salvage,
            s.instance,
            self.device_from.as_ref().map(regex::Regex::as_str)
        )
    }

    /// Calibrates every log of `paths` not already done, on every core of the current rayon
    /// pool, calling `done` after each log; the rows in `paths`' order, the messages spelled by
    /// `spell`. The second figure is the number of logs skipped as already in the table.
    pub fn run(&self, paths: &[PathBuf], spell: &(dyn Spelling + Sync), done: &(dyn Fn() + Sync)) -> (Vec<Row>, usize) {
        let key = self.options_key();
        let rows: Vec<Option<Vec<Row>>> = paths
            .par_iter()
            .map(|path| {
                let rows = self.log_rows(path, &key, spell);
                done();
                rows
            })
            .collect();
        let skipped = rows.iter().filter(|r| r.is_none()).count();
        (rows.into_iter().flatten().flatten().collect(), skipped)
    }

    /// The rows of one log; `None` when it is already in the table.
    fn log_rows(&self, path: &Path, key: &str, spell: &dyn Spelling) -> Option<Vec<Row>> {
        let name = row_path(path);
        let base = Row { path: name.clone(), options: key.to_owned(), ..Row::default() };
        let failed = |base: Row, why: String| vec![Row { status: "failed".into(), reason: Some(why), ..base }];
        // A FIFO or a device named in a batch would be waited on, perhaps for ever: a batch
        // reads files.
        if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
            let why = format!("{name}: not a regular file (a FIFO, a device or a directory): a batch reads files only");
            return Some(failed(base, why));
        }
        // Read once: the hash, then the reader, from the same bytes.
        let (hash, bytes) = match log::read_source(path) {
            Ok((_, bytes)) => (format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes)), bytes),
            Err(e) => return Some(failed(base, e.render(spell))),
        };
        if self.skip.contains(&(name.clone(), hash.clone(), key.to_owned())) {
            return None;
        }
        let base = Row { hash, ..base };
        let (device, date) = self.path_gives(&name);
        let logs = match log::read_all_from(bytes, &name, &self.selection) {
            Ok(logs) => logs,
            Err(e) => return Some(failed(Row { device, time: date, ..base }, e.render(spell))),
        };
        let many = logs.len() > 1;
        Some(
            logs.iter()
                .map(|log| {
                    let label = if many { format!("{name} [{}]", log::describe(log)) } else { name.clone() };
                    let (lat, lon) = crate::flight::gps_median(log).map(|([lat, lon, _], _)| (lat, lon)).unzip();
                    let row = Row {
                        device: log.device_id.map(|d| d.to_string()).or(device.clone()),
                        instance: log.instance,
                        time: log_time(log).or(date),
                        latitude: lat,
                        longitude: lon,
                        samples: log.samples.len(),
                        ..base.clone()
                    };
                    match self.request.calibrate(&Input::log(log, &label), &mut |_| {}) {
                        Ok(done) => Row {
                            status: if done.refusal.is_some() { "refused" } else { "accepted" }.into(),
                            reason: done.refusal,
                            calibration: Some(Fitted::of(&done.document)),
                            document: Some(done.document),
                            ..row
                        },
                        Err(e) => Row { status: "failed".into(), reason: Some(e.render(spell)), ..row },
                    }
                })
                .collect(),
        )
    }

    /// The device and the date the path gives ([`Batch::device_from`]).
    fn path_gives(&self, path: &str) -> (Option<String>, Option<f64>) {
        let Some(pattern) = &self.device_from else { return (None, None) };
        let Some(found) = pattern.captures(path) else { return (None, None) };
        let device = found.name("device").or_else(|| found.get(0)).map(|m| m.as_str().to_owned());
        let date = found.name("date").and_then(|m| parse_time(m.as_str()));
        (device, date)
    }
}

/// When a log was recorded, seconds since 1970: a vehicle log's first GPS time, an MCAP log's
/// first message (its log times are the recorder's clock, nanoseconds since 1970).
fn log_time(log: &Log) -> Option<f64> {
    if let Some(&first) = crate::flight::gps_seconds(log).first() {
        return Some(first);
    }
    // A clock after 2001-09-09 (1e18 ns): the recorder's wall clock, not a time since boot.
    let first = *log.time_ns.as_ref()?.first()?;
    (log.topic.is_some() && log.channels.is_empty() && first >= 1_000_000_000_000_000_000)
        .then_some(first as f64 * 1e-9)
}

/// `YYYY-MM-DD` or `YYYY-MM-DDTHH:MM:SS` (UTC) as seconds since 1970.
pub fn parse_time(text: &str) -> Option<f64> {
    let (date, clock) = text.split_once(['T', ' ']).unwrap_or((text, ""));
    let days = crate::geomag::days_of(date).ok()?;
    let mut seconds = 0.0;
    if !clock.is_empty() {
        let parts: Vec<f64> = clock.split(':').map(|p| p.parse::<f64>().ok()).collect::<Option<_>>()?;
        for (p, scale) in parts.iter().zip([3600.0, 60.0, 1.0]) {
            seconds += p * scale;
        }
    }
    Some(days as f64 * 86_400.0 + seconds)
}

/// Every log a batch's arguments name: files as given, directories walked for the formats the
/// readers take (by extension: csv, txt, tsv, dat, log, mcap, ulg, bin), glob patterns
/// expanded; sorted. A walk and a pattern visit each file and directory once (by identity, so a
/// symbolic link loop or a second link to a file adds nothing), take regular files only (a FIFO
/// or a device would block or never end), and leave out the files of `own` (the batch's own
/// table, which is not a log).
pub fn expand(arguments: &[PathBuf], own: &[&Path]) -> Result<Vec<PathBuf>> {
    expand_said(arguments, own).map(|(paths, _)| paths)
}

/// [`expand`], and the files a directory walk left out as the logs of another sensor: a name
/// that says accelerometer or gyroscope (`acc.txt`, `imu_accel.csv`, `gyro.log`) and no
/// magnetometer (`acc_mag_log.csv` is read). Their readings would make an ellipsoid too (1 g
/// of gravity turned about), so only the name can tell; a file named as an argument is read.
pub fn expand_said(arguments: &[PathBuf], own: &[&Path]) -> Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    const EXTENSIONS: [&str; 8] = ["csv", "txt", "tsv", "dat", "log", "mcap", "ulg", "bin"];
    let mut seen = Seen::default();
    for p in own {
        if let Ok(meta) = std::fs::metadata(p) {
            seen.files.insert(identity(p, &meta));
        }
    }
    let mut out = Vec::new();
    for argument in arguments {
        let text = argument.to_string_lossy();
        if argument.is_dir() {
            walk(argument, &EXTENSIONS, &mut seen, &mut out)?;
        } else if !argument.exists() && text.contains(['*', '?', '[']) {
            let found = glob::glob(&text).map_err(|e| Error::Setting {
                setting: Setting::Columns,
                message: message![format!("{text}: not a glob pattern: {e}")],
            })?;
            let mut matched = false;
            for path in found.filter_map(std::result::Result::ok) {
                matched = true;
                if let Ok(meta) = std::fs::metadata(&path)
                    && meta.is_file()
                    && seen.files.insert(identity(&path, &meta))
                {
                    out.push(path);
                }
            }
            if !matched {
                return Err(Error::format(text.to_string(), message!["the pattern matches no file"]));
            }
        } else {
            // A file named as it is is the user's choice: read (a FIFO given so is read as a
            // stream), unless it is the table itself.
            let own = std::fs::metadata(argument).is_ok_and(|meta| {
                let id = identity(argument, &meta);
                own.iter().any(|p| std::fs::metadata(p).is_ok_and(|m| identity(p, &m) == id))
            });
            if !own {
                out.push(argument.clone());
            }
        }
    }
    out.sort();
    out.dedup();
    seen.other_sensors.sort();
    Ok((out, seen.other_sensors))
}

/// Whether a file's name says it is the log of an accelerometer or a gyroscope, not of a
/// magnetometer: a word of its stem (split at what is not a letter) is one of theirs and none
/// is a magnetometer's.
fn other_sensor(path: &Path) -> bool {
    let stem = path.file_stem().map(|s| s.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let words: Vec<&str> = stem.split(|c: char| !c.is_ascii_alphabetic()).filter(|w| !w.is_empty()).collect();
    let theirs = ["acc", "accel", "accelerometer", "acceleration", "gyr", "gyro", "gyroscope"];
    let ours = ["mag", "magn", "magnetometer", "compass", "field"];
    words.iter().any(|w| theirs.contains(w)) && !words.iter().any(|w| ours.contains(w))
}

/// What a walk has visited, by identity, and what it left out as another sensor's.
#[derive(Default)]
struct Seen {
    directories: HashSet<FileId>,
    files: HashSet<FileId>,
    other_sensors: Vec<PathBuf>,
}

/// (device, inode) on Unix; elsewhere the canonical path.
#[cfg(unix)]
type FileId = (u64, u64);
#[cfg(not(unix))]
type FileId = PathBuf;

#[cfg(unix)]
fn identity(_path: &Path, meta: &std::fs::Metadata) -> FileId {
    use std::os::unix::fs::MetadataExt;
    (meta.dev(), meta.ino())
}

#[cfg(not(unix))]
fn identity(path: &Path, _meta: &std::fs::Metadata) -> FileId {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned())
}

fn walk(dir: &Path, extensions: &[&str], seen: &mut Seen, out: &mut Vec<PathBuf>) -> Result<()> {
    let io = |e| Error::Io { name: dir.display().to_string(), access: crate::error::Access::Read, source: e };
    let meta = std::fs::metadata(dir).map_err(io)?;
    if !seen.directories.insert(identity(dir, &meta)) {
        return Ok(());
    }
    let mut entries =
        std::fs::read_dir(dir).map_err(io)?.map(|e| e.map(|e| e.path())).collect::<Result<Vec<_>, _>>().map_err(io)?;
    // Sorted, so that of two links to one file the first name is the one kept, run after run.
    entries.sort();
    for path in entries {
        // A link that leads nowhere (or a file that vanished) is no log.
        let Ok(meta) = std::fs::metadata(&path) else { continue };
        if meta.is_dir() {
            walk(&path, extensions, seen, out)?;
        } else if meta.is_file()
            && path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| extensions.contains(&e.to_ascii_lowercase().as_str()))
            && seen.files.insert(identity(&path, &meta))
        {
            if other_sensor(&path) {
                seen.other_sensors.push(path);
            } else {
                out.push(path);
            }
        }
    }
    Ok(())
}

/// A path as a row holds it: its text, lossless. On Unix a name may hold any bytes but `/` and
/// NUL: there `\` is written `\\` and each byte that is not UTF-8 `\xNN`, so that two names
/// never give one row path. Elsewhere the path as the system shows it.
pub fn row_path(path: &Path) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let mut out = String::new();
        for chunk in path.as_os_str().as_bytes().utf8_chunks() {
            out.push_str(&chunk.valid().replace('\\', "\\\\"));
            for byte in chunk.invalid() {
                out.push_str(&format!("\\x{byte:02x}"));
            }
        }
        out
    }
    #[cfg(not(unix))]
    {
        path.display().to_string()
    }
}

/// A change between two calibrations of one device, judged against their combined uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    /// The device and instance.
    pub device: String,
    /// Which magnetometer of the device's logs.
    pub instance: Option<u32>,
    /// The earlier and the later log.
    pub from: String,
    /// The later log.
    pub to: String,
    /// Their times, when known (seconds since 1970).
    pub times: (Option<f64>, Option<f64>),
    /// "offset", "gains" or "axes".
    pub what: &'static str,
    /// The change of each component (offset: sample units; gains: relative; axes: radians).
    pub delta: [f64; 3],
    /// Its 1σ, from the two calibrations' own.
    pub sigma: [f64; 3],
    /// Σ (delta / sigma)², against [`DRIFT_CHI2`].
    pub chi2: f64,
}

/// The 99.9th percentile of χ² with 3 degrees of freedom: a change of three components beyond it
/// is flagged (one comparison in a thousand of an unchanged sensor is).
pub const DRIFT_CHI2: f64 = 16.266;

/// One device's calibrations in time order and the changes flagged between successive accepted
/// ones.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceHistory {
    /// The device.
    pub device: String,
    /// Which magnetometer.
    pub instance: Option<u32>,
    /// Its rows' indices in the table, in time order (then path order).
    pub rows: Vec<usize>,
    /// How many pairs of consecutive accepted calibrations were compared (none for a device
    /// with fewer than two: then nothing is known of a change).
    pub compared: usize,
    /// The changes beyond the uncertainty.
    pub changes: Vec<Change>,
}

impl DeviceHistory {
    /// The verdict in words: a change, none beyond the uncertainty, or nothing compared.
    pub fn verdict(&self) -> String {
        match (self.compared, self.changes.is_empty()) {
            (0, _) => "nothing compared (fewer than two accepted calibrations)".into(),
            (n, true) => format!("no change beyond the uncertainty ({n} comparisons)"),
            (_, false) => "CHANGED".into(),
        }
    }
}

/// The rows of `rows` that no history holds: those without a device (a log that carries none,
/// calibrated without a `device_from` pattern).
pub fn without_device(rows: &[Row]) -> usize {
    rows.iter().filter(|r| r.device.is_none()).count()
}

/// Every device's history: its accepted calibrations in time order, each compared with the one
/// before in offset, gains (U's diagonal, relative) and axes (U's off-diagonal over its row's
/// diagonal), each judged by χ² over its three components against the two calibrations' 1σ
/// combined; the drifted devices first. Rows without a device are left out.
pub fn history(rows: &[Row]) -> Vec<DeviceHistory> {
    let mut keys: Vec<(String, Option<u32>)> =
        rows.iter().filter_map(|r| Some((r.device.clone()?, r.instance))).collect();
    keys.sort();
    keys.dedup();
    let mut out: Vec<DeviceHistory> = keys
        .into_iter()
        .map(|(device, instance)| {
            let mut mine: Vec<usize> = (0..rows.len())
                .filter(|&i| rows[i].device.as_ref() == Some(&device) && rows[i].instance == instance)
                .collect();
            mine.sort_by(|&a, &b| {
                let t = |i: usize| rows[i].time.unwrap_or(f64::NEG_INFINITY);
                t(a).total_cmp(&t(b)).then_with(|| rows[a].path.cmp(&rows[b].path))
            });
            let accepted: Vec<usize> = mine.iter().copied().filter(|&i| rows[i].status == "accepted").collect();
            let changes =
                accepted.windows(2).flat_map(|w| compare(&rows[w[0]], &rows[w[1]], &device, instance)).collect();
            let compared = accepted.len().saturating_sub(1);
            DeviceHistory { device, instance, rows: mine, compared, changes }
        })
        .collect();
    out.sort_by_key(|h| h.changes.is_empty());
    out
}

/// The changes from `a` to `b` beyond their uncertainty.
fn compare(a: &Row, b: &Row, device: &str, instance: Option<u32>) -> Vec<Change> {
    let (Some(ca), Some(cb)) = (&a.calibration, &b.calibration) else { return Vec::new() };
    // Calibrations in different units are not compared (their offsets are different numbers).
    if ca.units != cb.units {
        return Vec::new();
    }
    let (Some(ua), Some(ub)) = (ca.sigma, cb.sigma) else { return Vec::new() };
    let (Some(sa), Some(sb)) = (shape(ca), shape(cb)) else { return Vec::new() };
    // Each group: its name, its two values and their 1σ.
    let groups: [(&'static str, [[f64; 3]; 4]); 3] = [
        ("offset", [ca.offset, cb.offset, ua[0], ub[0]]),
        ("gains", [sa.0, sb.0, ua[1], ub[1]]),
        ("axes", [sa.1, sb.1, ua[2], ub[2]]),
    ];
    groups
        .into_iter()
        .filter_map(|(what, [x, y, sx, sy])| {
            // Gains compare relatively: their 1σ are relative.
            let delta: [f64; 3] =
                core::array::from_fn(|k| if what == "gains" { y[k] / x[k] - 1.0 } else { y[k] - x[k] });
            // A part one of the kinds does not fit (a sphere's gains) has no 1σ there: not judged.
            if sx.iter().chain(&sy).any(|s| !(*s > 0.0 && s.is_finite())) {
                return None;
            }
            let sigma: [f64; 3] = core::array::from_fn(|k| (sx[k] * sx[k] + sy[k] * sy[k]).sqrt());
            let chi2: f64 = (0..3).map(|k| (delta[k] / sigma[k]).powi(2)).sum();
            (chi2 > DRIFT_CHI2).then(|| Change {
                device: device.to_owned(),
                instance,
                from: a.path.clone(),
                to: b.path.clone(),
                times: (a.time, b.time),
                what,
                delta,
                sigma,
                chi2,
            })
        })
        .collect()
}

/// A calibration's shape as the uncertainty's parameters see it: U = chol(MᵀM / B²)ᵀ, its
/// diagonal (the gains) and off-diagonal over its row's diagonal (the axes: xy, xz, yz).
fn shape(doc: &Fitted) -> Option<([f64; 3], [f64; 3])> {
    let m = nalgebra::Matrix3::from_fn(|i, j| doc.matrix[i][j]) / doc.field;
    let u = (m.transpose() * m).cholesky()?.l().transpose();
    Some(([u[(0, 0)], u[(1, 1)], u[(2, 2)]], [u[(0, 1)] / u[(0, 0)], u[(0, 2)] / u[(0, 0)], u[(1, 2)] / u[(1, 1)]]))
}

impl Change {
    /// In words, `unit` the offset's: "offset moved (31.0, −2.1, 0.4) ± (4.0, 4.1, 3.9) mG since
    /// 2026-10-03 (a.csv → b.csv): re-calibrate or check the mounting".
    pub fn describe(&self, unit: &str) -> String {
        let three =
            |v: [f64; 3], scale: f64| format!("({:.3}, {:.3}, {:.3})", v[0] * scale, v[1] * scale, v[2] * scale);
        let (scale, unit) = match self.what {
            "offset" => (1.0, format!(" {unit}")),
            "gains" => (100.0, " %".to_string()),
            _ => (180.0 / core::f64::consts::PI, " deg".to_string()),
        };
        let since = match self.times.0 {
            Some(t) => format!(" since {}", date_of(t)),
            None => String::new(),
        };
        format!(
            "{} moved {} ± {}{unit}{since} ({} → {}; chi² {:.1} over 3 components, flagged above {DRIFT_CHI2}): \
             re-calibrate or check the mounting",
            self.what,
            three(self.delta, scale),
            three(self.sigma, scale),
            self.from,
            self.to,
            self.chi2
        )
    }
}

/// A time (seconds since 1970) as `YYYY-MM-DD`.
pub fn date_of(seconds: f64) -> String {
    let days = (seconds / 86_400.0).floor();
    // The Julian day number of 1970-01-01 is 2,440,588.
    match world_magnetic_model::time::Date::from_julian_day((2_440_588.0 + days).clamp(0.0, i32::MAX as f64) as i32) {
        Ok(date) => date.to_string(),
        Err(_) => format!("day {days} after 1970-01-01"),
    }
}

/// The histories as JSON (the CLI's `history --json`, Python's `magcal.history`): per device its
/// logs in time order and its changes, each with its words.
pub fn history_json(devices: &[DeviceHistory], rows: &[Row]) -> serde_json::Value {
    serde_json::Value::Array(devices.iter().map(|h| device_json(h, rows)).collect())
}

fn device_json(h: &DeviceHistory, rows: &[Row]) -> serde_json::Value {
    let unit = h.rows.iter().find_map(|&i| rows[i].calibration.as_ref()?.units.clone()).unwrap_or_default();
    serde_json::json!({
        "device": h.device,
        "instance": h.instance,
        "changed": !h.changes.is_empty(),
        "compared": h.compared,
        "logs": h.rows.iter().map(|&i| serde_json::json!({
            "path": rows[i].path,
            "time": rows[i].time,
            "status": rows[i].status,
        })).collect::<Vec<_>>(),
        "changes": h.changes.iter().map(|c| serde_json::json!({
            "what": c.what,
            "from": c.from,
            "to": c.to,
            "delta": c.delta,
            "sigma": c.sigma,
            "chi2": c.chi2,
            "message": c.describe(&unit),
        })).collect::<Vec<_>>(),
    })
}
