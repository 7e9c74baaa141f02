//! The files a command reads and writes: claimed before any work, logs read with a spinner,
//! calibration files read and put in a log's units, the JSON written to `-o` or standard output.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use magcal_core::Calibration;
use magcal_core::document::CalibrationDocument;
use magcal_io::{log, output};

use crate::cli::SelectArgs;

/// The files a command reads and writes, known from its arguments before any work.
#[derive(Default)]
pub struct Files {
    pub inputs: Vec<PathBuf>,
    pub outputs: Vec<PathBuf>,
}

impl Files {
    /// Registers the inputs, then claims every output ([`output::claim_output`]): a run that
    /// could not write its result, or would replace what it reads, is refused before it starts.
    pub fn claim(&self) -> Result<()> {
        for input in &self.inputs {
            output::register_input(input);
        }
        for path in &self.outputs {
            output::claim_output(path)?;
        }
        Ok(())
    }
}

impl crate::cli::Command {
    /// The files this command reads and writes.
    pub fn files(&self) -> Files {
        use crate::cli::Command;
        match self {
            Command::Calibrate(args) => Files {
                inputs: args.log.clone(),
                outputs: json_output(&args.fit.output).chain(args.batch.table.clone()).collect(),
            },
            Command::History(args) => args.files(),
            Command::Live(args) => args.files(),
            Command::Apply(args) => args.files(),
            Command::Export(args) => args.files(),
            Command::Report(args) => args.files(),
            Command::Simulate(args) => args.files(),
            Command::Completions { .. } => Files::default(),
        }
    }
}

/// The file an `-o` that standard output may take names: none for standard output (no `-o`, or
/// `-o -`).
pub fn output_file(output: &Option<PathBuf>) -> Option<&Path> {
    output.as_deref().filter(|p| p.as_os_str() != "-")
}

/// The calibration JSON's output file ([`output_file`]).
pub fn json_output(output: &Option<PathBuf>) -> impl Iterator<Item = PathBuf> + '_ {
    output_file(output).map(Path::to_owned).into_iter()
}

/// The JSON to `-o` or standard output.
pub fn write_json(output: &Option<PathBuf>, json: &str) -> Result<()> {
    match output_file(output) {
        Some(path) => output::write_atomically(path, json.as_bytes())?,
        None => std::io::stdout().write_all(json.as_bytes())?,
    }
    Ok(())
}

impl SelectArgs {
    /// Reads `path` with this selection, registered as an input that no output may replace,
    /// with a spinner on a terminal unless quiet; what `--salvage` dropped is said on stderr
    /// unless quiet.
    pub fn read(&self, path: &Path, quiet: bool) -> Result<log::Log> {
        Ok(log::only_one(&path.display().to_string(), self.read_all(path, quiet)?)?)
    }

    /// Every magnetometer of the log at `path` (a vehicle log's instances), as [`Self::read`].
    pub fn read_all(&self, path: &Path, quiet: bool) -> Result<Vec<log::Log>> {
        output::register_input(path);
        let spinner = if quiet { ProgressBar::hidden() } else { ProgressBar::new_spinner() };
        spinner.set_style(ProgressStyle::with_template("reading {msg} [{elapsed}]").expect("valid template"));
        spinner.set_message(path.display().to_string());
        spinner.enable_steady_tick(std::time::Duration::from_millis(200));
        let logs = log::read_all(path, &self.selection());
        spinner.finish_and_clear();
        let logs = logs?;
        if !quiet {
            for log in &logs {
                let name = magnetometer_name(path, log, logs.len());
                for what in log.salvaged.iter().chain(&log.assumed) {
                    let _ = writeln!(std::io::stderr(), "magcal-cli: warning: {name}: {what}");
                }
            }
        }
        Ok(logs)
    }
}

/// Reads and checks a calibration JSON file (the log library's reader, for apply, export and
/// report), registered as an input that no output may replace: every calibration it holds (an
/// array holds one per magnetometer of a vehicle log).
pub fn read_calibrations(path: &Path) -> Result<Vec<(Calibration, CalibrationDocument)>> {
    output::register_input(path);
    Ok(magcal_io::calibration::read_all(path)?)
}

/// A calibration read from `cal_path` for the log read from `log_path`, in the log's units
/// ([`magcal_io::calibration::in_log_units`]); a conversion is said on stderr unless quiet.
pub fn in_log_units(
    cal: &Calibration,
    doc: &CalibrationDocument,
    cal_path: &Path,
    log_path: &Path,
    log: &log::Log,
    quiet: bool,
) -> Result<Calibration> {
    let (cal_name, log_name) = (cal_path.display().to_string(), log_path.display().to_string());
    let (cal, note) =
        magcal_io::calibration::in_log_units(cal, doc.units.as_deref(), log.units.as_deref(), &cal_name, &log_name)?;
    if let Some(note) = note
        && !quiet
    {
        let _ = writeln!(std::io::stderr(), "magcal-cli: {cal_name}: {note}");
    }
    Ok(cal)
}

/// How messages name one of the `of` magnetometers read from the log at `path`: the path, and
/// for one of several the magnetometer ("flight.bin [compass 1 (device 131594)]").
pub fn magnetometer_name(path: &Path, log: &log::Log, of: usize) -> String {
    match of > 1 {
        true => format!("{} [{}]", path.display(), log::describe(log)),
        false => path.display().to_string(),
    }
}
