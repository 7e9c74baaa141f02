//! `magcal-cli`: calibrate three-axis magnetometer logs.
//!
//! Every error ends the program with one line on stderr and exit status 1 (2 for usage errors).

mod apply;
mod export;
mod fleet;
mod live;
mod report;
mod signals;
mod simulate;
mod summary;
mod table;

use magcal_io::request::{Request, Resolved, Settings};
use magcal_io::{Setting, flight, log, output};

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use magcal_core::document::{CalibrationDocument, NetworkSettings};
use magcal_core::network::{self, NetworkOptions, Optimizer, Targets};
use magcal_core::{Calibration, Choice, FieldReference, FitChoice, MatrixForm, Method, Options, Refinement, Tolerance};

#[derive(Parser)]
#[command(name = "magcal-cli", version, about = "In-situ calibration of three-axis magnetometers: h_c = M (h_r - b)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit a calibration to a log of a sensor rotated in a constant field.
    ///
    /// Writes the calibration JSON (h_c = M (h_r - b), column vectors, M row-major) to stdout
    /// or to -o, and a short summary to stderr.
    Calibrate(Box<CalibrateArgs>),
    /// Calibrate while the sensor is turned: readings streamed in (standard input, a serial port,
    /// a file being written), coverage and the predicted error shown as they fill in, stopped
    /// when the predicted error over the whole sphere is within the tolerance.
    ///
    /// Writes the calibration JSON as calibrate does, with the same summary.
    Live(Box<live::LiveArgs>),
    /// Apply a calibration to a log: calibrated vectors and |h_c| as CSV or MCAP.
    Apply(apply::ApplyArgs),
    /// Draw a self-contained HTML report of a calibration on its log.
    Report(report::ReportArgs),
    /// Write a calibration in a firmware-ready form (C header, Rust, JSON, ArduPilot, PX4, MATLAB).
    Export(export::ExportArgs),
    /// Simulate a fluxgate turned in the Earth field: a log with its true calibration beside it.
    Simulate(simulate::SimulateArgs),
    /// A fleet's history: each device's calibrations in time order (from calibrate --table), and
    /// each change of offset, gains or axes beyond the two calibrations' combined uncertainty.
    History(fleet::HistoryArgs),
    /// Print the shell completions of magcal-cli (e.g. `magcal-cli completions bash >
    /// ~/.local/share/bash-completion/completions/magcal-cli`).
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
}

/// Options of `magcal-cli calibrate`.
#[derive(clap::Args)]
struct CalibrateArgs {
    /// The log: MCAP (ROS 2 MagneticField or JSON channels), PX4 ULog, ArduPilot DataFlash, or
    /// CSV, semicolon-, tab- or whitespace-separated text. Several, a directory or a glob with
    /// --table.
    #[arg(required = true)]
    log: Vec<PathBuf>,
    #[command(flatten)]
    fit: FitArgs,
    #[command(flatten)]
    reference: ReferenceArgs,
    #[command(flatten)]
    batch: BatchArgs,
}

/// Many logs into one table.
#[derive(clap::Args)]
struct BatchArgs {
    /// Calibrate every log given (several paths, directories walked for logs, glob patterns)
    /// on every core into one table, .csv or .parquet: a row per log and magnetometer with its
    /// device, time, place, fit, M (row-major), b, B, predicted error, 1-sigma, coverage,
    /// warnings, and for a log that fails its reason. Rows already in the table (the same file
    /// content and options) are kept, not redone.
    #[arg(long, value_name = "TABLE")]
    table: Option<PathBuf>,
    /// A regular expression over each log's path: its `device` group (else its whole match)
    /// names the device of a log that does not say its own, its `date` group
    /// (`YYYY-MM-DD`, optionally `THH:MM:SS`) dates it, e.g.
    /// `(?P<device>[^/]+)/(?P<date>\d{4}-\d{2}-\d{2})`.
    #[arg(long, value_name = "REGEX", requires = "table")]
    device_from: Option<String>,
    /// Logs calibrated at once (default: one per core).
    #[arg(long, requires = "table", value_parser = clap::value_parser!(u16).range(1..))]
    jobs: Option<u16>,
}

/// Calibration of a vehicle log against the field the vehicle should have seen.
#[derive(clap::Args)]
struct ReferenceArgs {
    /// Calibrate against the field the magnetometer should have read: the log's attitude turning
    /// the World Magnetic Model's field at its GPS position and date (or --location, --date)
    /// into the body frame; M and b by robust vector regression, so that a flight with turns or
    /// a slow yaw on the ground suffices. The yaw is the GPS's where the log has one, else the
    /// autopilot's estimate (which used this magnetometer: the output says so).
    #[arg(long, value_parser = ["wmm"])]
    reference: Option<String>,
    /// The quick form: the vehicle held still at this yaw (degrees from true north), the log's
    /// roll and pitch (level without an attitude), the World Magnetic Model at the log's place
    /// (or --location); offsets only, as ArduPilot's and PX4's quick calibrations.
    #[arg(long, value_name = "DEG", value_parser = finite_number, conflicts_with = "reference")]
    yaw: Option<f64>,
}

/// A finite number.
fn finite_number(text: &str) -> std::result::Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number")),
        Err(_) => Err(format!("{text:?} is not a number")),
    }
}

/// How to calibrate and what to write, shared by `calibrate` and `live`. Every default is the
/// core's (`Options::default()`, `NetworkOptions::default()`), shown in the help from there.
#[derive(clap::Args)]
pub struct FitArgs {
    #[arg(long, value_parser = choice_of(&[Method::Ellipsoid, Method::Network]), help = help("Calibration method: the geometric ellipsoid fit or the paper's linear network", Method::default()))]
    method: Option<Method>,
    #[arg(long, value_parser = choice::<FitChoice>(), help = help("Ellipsoid kind: offset (sphere), diagonal (axis-aligned), full, or auto (each is fitted; the one with the smallest predicted error over the whole sphere is kept, and the JSON says why)", GEOMETRIC.fit))]
    fit: Option<FitChoice>,
    #[arg(long, help = help(&format!(
        "Largest predicted error of |h| over the whole sphere that is accepted (its 90% upper bound, over the calibrations such a recording would give): in the log's units (25), with a unit (1nT, 0.5uT, 2mG; the log's units must be known) or relative to B (0.5%). {} of B goes with a heading error of about {:.2} deg / cos(inclination), {:.1} deg at 60 deg",
        GEOMETRIC.tolerance, heading_degrees(GEOMETRIC.tolerance, 0.0), heading_degrees(GEOMETRIC.tolerance, 60.0)), GEOMETRIC.tolerance))]
    tolerance: Option<String>,
    #[arg(long, value_parser = |s: &str| s.parse::<FieldReference>(), help = help(
        "Reference field B: the fitted ellipsoid's mean radius (mean-radius), the median of the raw norms (median, the paper's choice; right only for small offsets), or a value in the log's units (a scalar magnetometer or a geomagnetic model)",
        GEOMETRIC.field.name()))]
    field: Option<FieldReference>,
    /// B from the World Magnetic Model (WMM2025) at this place: latitude and longitude in
    /// degrees, altitude in metres above the WGS 84 ellipsoid (default 0), so that |h| is the
    /// total field; needs the log's units (T, uT, nT, G, ...). Instead of --field.
    #[arg(long, value_name = "LAT,LON[,ALT]")]
    location: Option<String>,
    /// The date for --location, YYYY-MM-DD (default: today, UTC).
    #[arg(long, value_name = "YYYY-MM-DD", requires = "location")]
    date: Option<String>,
    #[arg(long, value_parser = choice::<MatrixForm>(), help = help("Form of M: symmetric (minimal rotation: the sensor's frame kept) or upper-triangular cholesky (turns the frame; the same |h_c|)", GEOMETRIC.matrix))]
    matrix: Option<MatrixForm>,
    /// Sample rate in Hz (default: from the log's time column or metadata).
    #[arg(long, value_parser = positive_number)]
    rate: Option<f64>,
    /// Moving-average window in seconds applied before fitting (the paper: 0.1), rounded to
    /// the nearest whole number of samples (at least 1). Needs a rate. Default: none.
    #[arg(long, value_parser = positive_number)]
    window: Option<f64>,
    #[command(flatten)]
    select: SelectArgs,
    /// Cross-validate in time order: cut the log into 5 contiguous blocks and judge each by the
    /// calibration fitted on the others (5 more calibrations; ellipsoid method). Reported in
    /// the summary and the JSON's `validation`, beside the in-sample figures.
    #[arg(long)]
    validate: bool,
    /// Calibrate even when the predicted error over the whole sphere is above the tolerance or
    /// unknown (the warning is kept in the JSON).
    #[arg(long)]
    force: bool,
    /// Keep every sample in the fit: no outlier rejection (by default samples whose calibrated
    /// |h| lies farther from the others' than Gaussian noise goes, about 5-7 standard
    /// deviations by the log's length, are left out, with a warning).
    #[arg(long)]
    keep_outliers: bool,
    /// Keep in the fit a sample equal to the one before it (by default such repeats, a log
    /// written faster than the sensor updates, are left out of the fit and counted).
    #[arg(long)]
    keep_repeats: bool,
    #[arg(long, value_parser = choice::<Refinement>(), help = help(
        "Refine the algebraic fit to the maximum-likelihood one under radial noise: auto (when the coverage is below 1 or the cv of |h| after the fit exceeds 1/sqrt(N), where the algebraic fit's bias can exceed its statistical error), always, or off",
        GEOMETRIC.refine))]
    refine: Option<Refinement>,
    /// Coverage (0..1) below which a low-coverage warning is given; default per fit kind (full
    /// 0.5, diagonal 0.35, offset 0.2). A warning only: the gate is --tolerance.
    #[arg(long)]
    min_coverage: Option<f64>,
    #[arg(long, value_parser = choice::<Targets>(), help = help(
        "Network: what it is trained on (magnitude: loss (|y| - B)^2 from a sphere fit; paper: the paper's eq. 3 targets; reprojected: paper targets re-projected round after round)",
        NETWORK.targets))]
    targets: Option<Targets>,
    #[arg(long, help = help(&format!("Network: epochs per round (extended to make at least {} gradient steps)", NETWORK.min_steps), NETWORK.epochs))]
    epochs: Option<usize>,
    #[arg(long, help = help("Network: hidden neurons dropped on every dropout epoch (the paper: 2); 0 = no dropout", NETWORK.dropout_count))]
    dropout: Option<usize>,
    #[arg(long, value_parser = choice::<Optimizer>(), help = help("Network: gradient step rule", NETWORK.optimizer))]
    optimizer: Option<Optimizer>,
    #[arg(long, help = help("Network: seed of the split, initial weights, batch order and dropout", NETWORK.seed))]
    seed: Option<u64>,
    #[arg(long, help = help("Network: samples per gradient step", NETWORK.batch_size))]
    batch_size: Option<usize>,
    /// Network: initial step size in normalised units (default: the optimiser's own).
    #[arg(long)]
    learning_rate: Option<f64>,
    #[arg(long, help = help("Network: fraction of the samples held out for validation and early stopping", NETWORK.validation))]
    validation: Option<f64>,
    #[arg(long, help = help("Network: epochs without a better validation loss before a round stops; 0 = never", NETWORK.patience))]
    patience: Option<usize>,
    #[arg(long, help = help("Network: re-projection rounds of --targets reprojected", NETWORK.rounds))]
    rounds: Option<usize>,
    /// Write the calibration JSON here instead of stdout.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// No summary on stderr.
    #[arg(short, long)]
    quiet: bool,
}

/// The core's defaults, for the help texts.
const GEOMETRIC: Options = Options::DEFAULT;
const NETWORK: NetworkOptions = NetworkOptions::DEFAULT;

/// A help text with the core's default.
pub(crate) fn help(text: &str, default: impl std::fmt::Display) -> String {
    format!("{text} [default: {default}]")
}

/// Parses an option by the core's names, listing them in the help.
fn choice<T: Choice + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    choice_of(T::ALL)
}

/// [`choice`] restricted to some of the values.
fn choice_of<T: Choice + Send + Sync>(values: &[T]) -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(values.iter().map(|v| v.name())).try_map(|s| s.parse::<T>())
}

/// How to find the magnetometer in a log.
#[derive(clap::Args, Clone)]
pub struct SelectArgs {
    /// Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5".
    #[arg(long)]
    columns: Option<String>,
    /// MCAP logs: the topic to read (needed when several carry magnetometer messages).
    #[arg(long)]
    topic: Option<String>,
    /// MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…).
    #[arg(long)]
    json_pointers: Option<String>,
    /// The units of a log whose header does not say them (T, mT, uT, nT, G, mG, counts, …):
    /// recorded in the calibration and used by apply and export.
    #[arg(long)]
    units: Option<String>,
    /// A file cut short (a crashed recording): use its complete records (MCAP) or lines (text)
    /// and say what was dropped, instead of refusing it.
    #[arg(long)]
    salvage: bool,
    /// Vehicle logs (PX4 ULog): the one magnetometer instance to read, by its multi_id
    /// (default: every one).
    #[arg(long)]
    instance: Option<u32>,
}

impl SelectArgs {
    /// The reader's selection.
    pub fn selection(&self) -> log::Selection {
        log::Selection {
            columns: self.columns.clone(),
            topic: self.topic.clone(),
            json_pointers: self.json_pointers.clone(),
            units: self.units.clone(),
            salvage: self.salvage,
            instance: self.instance,
        }
    }

    /// Reads `path` with this selection, registered as an input that no output may replace,
    /// with a spinner on a terminal unless quiet; what `--salvage` dropped is said on stderr
    /// unless quiet.
    pub fn read(&self, path: &std::path::Path, quiet: bool) -> Result<log::Log> {
        Ok(log::only_one(&path.display().to_string(), self.read_all(path, quiet)?)?)
    }

    /// Every magnetometer of the log at `path` (a vehicle log's instances), as [`Self::read`].
    pub fn read_all(&self, path: &std::path::Path, quiet: bool) -> Result<Vec<log::Log>> {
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

/// This command line's spelling of the log library's settings: each its name as a flag
/// (`json_pointers` is `--json-pointers`), the two the command line turns off by their flags
/// (`--keep-outliers`, `--keep-repeats`).
pub struct Flags;

impl magcal_io::error::Spelling for Flags {
    fn setting(&self, setting: Setting) -> String {
        match setting {
            Setting::RejectOutliers => "--keep-outliers".to_owned(),
            Setting::SkipRepeats => "--keep-repeats".to_owned(),
            s => format!("--{}", s.name().replace('_', "-")),
        }
    }
    fn given(&self, setting: Setting, value: &str) -> String {
        format!("{} {value}", self.setting(setting))
    }
}

/// The command line, each option's value being whatever follows it: `--field -5` or
/// `--location -33.9,18.4` reach the option's own check ("expected a positive number") instead
/// of clap taking them for flags, with a tip that does not apply.
fn command_line() -> clap::Command {
    fn values_may_start_with_a_hyphen(command: clap::Command) -> clap::Command {
        command
            .mut_args(
                |a| if a.get_action().takes_values() && !a.is_positional() { a.allow_hyphen_values(true) } else { a },
            )
            .mut_subcommands(values_may_start_with_a_hyphen)
    }
    values_may_start_with_a_hyphen(Cli::command())
}

fn main() -> ExitCode {
    let cli = match Cli::from_arg_matches_mut(&mut command_line().get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    signals::remove_temporaries_on_signal();
    let result = cli.command.files().claim().and_then(|()| match cli.command {
        Command::Calibrate(args) => calibrate(&args),
        Command::History(args) => fleet::history(&args),
        Command::Live(args) => live::run(&args),
        Command::Apply(args) => apply::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut command_line(), "magcal-cli", &mut std::io::stdout());
            Ok(())
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain, outermost first; the log library's settings as flags.
            let msg: Vec<String> = e
                .chain()
                .map(|c| c.downcast_ref::<magcal_io::Error>().map_or_else(|| c.to_string(), |io| io.render(&Flags)))
                .collect();
            let _ = writeln!(std::io::stderr(), "magcal-cli: error: {}", msg.join(": "));
            ExitCode::FAILURE
        }
    }
}

/// A flag's number that must be finite and above zero (a rate, a duration): refused by clap with
/// its flag named, instead of a time base of 0 or infinity.
pub fn positive_number(text: &str) -> std::result::Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number above 0")),
        Err(_) => Err(format!("{text:?} is not a number")),
    }
}

/// The files a command reads and writes, known from its arguments before any work.
#[derive(Default)]
struct Files {
    inputs: Vec<PathBuf>,
    outputs: Vec<PathBuf>,
}

impl Files {
    /// Registers the inputs, then claims every output ([`output::claim_output`]): a run that
    /// could not write its result, or would replace what it reads, is refused before it starts.
    fn claim(&self) -> Result<()> {
        for input in &self.inputs {
            output::register_input(input);
        }
        for path in &self.outputs {
            output::claim_output(path)?;
        }
        Ok(())
    }
}

impl Command {
    fn files(&self) -> Files {
        match self {
            Command::Calibrate(args) => Files {
                inputs: args.log.clone(),
                outputs: args.fit.json_output().chain(args.batch.table.clone()).collect(),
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
fn output_file(output: &Option<PathBuf>) -> Option<&std::path::Path> {
    output.as_deref().filter(|p| p.as_os_str() != "-")
}

impl FitArgs {
    /// The calibration JSON's output file ([`output_file`]).
    fn json_output(&self) -> impl Iterator<Item = PathBuf> + '_ {
        output_file(&self.output).map(std::path::Path::to_owned).into_iter()
    }

    /// The calibration request these flags make; the log library resolves it
    /// ([`Request::resolve`]), as it does Python's.
    fn request(&self) -> Request {
        Request {
            method: self.method,
            fit: self.fit,
            matrix: self.matrix,
            refine: self.refine,
            validate: self.validate,
            field: self.field,
            location: self.location.clone(),
            date: self.date.clone(),
            tolerance: self.tolerance.clone(),
            window: self.window,
            rate: self.rate,
            min_coverage: self.min_coverage,
            reject_outliers: self.keep_outliers.then_some(false),
            skip_repeats: self.keep_repeats.then_some(false),
            force: self.force,
            targets: self.targets,
            epochs: self.epochs,
            dropout: self.dropout,
            optimizer: self.optimizer,
            seed: self.seed,
            batch_size: self.batch_size,
            learning_rate: self.learning_rate,
            validation: self.validation,
            patience: self.patience,
            rounds: self.rounds,
        }
    }

    /// The request resolved for a log called `name` in `units`, whose sample rate `rate` gives,
    /// or why it has none (asked for only when `--window` needs one and `--rate` does not give it).
    fn resolve(&self, name: &str, units: Option<&str>, rate: impl FnOnce() -> Result<f64, String>) -> Result<Resolved> {
        Ok(self.request().resolve(name, units, rate)?)
    }
}

/// Reads and checks a calibration JSON file (the log library's reader, for apply, export and
/// report), registered as an input that no output may replace: every calibration it holds (an
/// array holds one per magnetometer of a vehicle log).
fn read_calibrations(path: &std::path::Path) -> Result<Vec<(Calibration, CalibrationDocument)>> {
    output::register_input(path);
    Ok(magcal_io::calibration::read_all(path)?)
}

/// A calibration read from `cal_path` for the log read from `log_path`, in the log's units
/// ([`magcal_io::calibration::in_log_units`]); a conversion is said on stderr unless quiet.
fn in_log_units(
    cal: &Calibration,
    doc: &CalibrationDocument,
    cal_path: &std::path::Path,
    log_path: &std::path::Path,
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

/// Calibrates every magnetometer of the log: one JSON document, or for a vehicle log of several
/// an array of them in instance order, written only when every one is calibrated.
fn calibrate(args: &CalibrateArgs) -> Result<()> {
    if let Some(table) = &args.batch.table {
        return fleet::batch(args, table);
    }
    let [path] = args.log.as_slice() else {
        bail!("{} logs given: calibrate takes one, or many with --table TABLE.csv|TABLE.parquet", args.log.len());
    };
    let logs = args.fit.select.read_all(path, args.fit.quiet)?;
    let docs = logs
        .iter()
        .map(|log| {
            let name = magnetometer_name(path, log, logs.len());
            match args.reference.reference.is_some() || args.reference.yaw.is_some() {
                true => reference_document(args, &name, log),
                false => calibration_document(&args.fit, &name, log, args.fit.force),
            }
        })
        .collect::<Result<Vec<_>>>()?;
    let json = match docs.as_slice() {
        [one] => one.to_json().map_err(anyhow::Error::from),
        many => many
            .iter()
            .map(|d| d.to_value().map_err(anyhow::Error::from))
            .collect::<Result<Vec<_>>>()
            .map(|v| magcal_core::document::to_json(&serde_json::Value::Array(v))),
    }
    .with_context(|| format!("{}: cannot write the calibration", path.display()))?;
    write_json(&args.fit, &json)
}

/// How messages name one of the `of` magnetometers read from the log at `path`: the path, and
/// for one of several the magnetometer ("flight.bin [compass 1 (device 131594)]").
fn magnetometer_name(path: &std::path::Path, log: &log::Log, of: usize) -> String {
    match of > 1 {
        true => format!("{} [{}]", path.display(), log::describe(log)),
        false => path.display().to_string(),
    }
}

/// The JSON to `-o` or standard output.
fn write_json(args: &FitArgs, json: &str) -> Result<()> {
    match output_file(&args.output) {
        Some(path) => output::write_atomically(path, json.as_bytes())?,
        None => std::io::stdout().write_all(json.as_bytes())?,
    }
    Ok(())
}

/// Calibrates a log recorded by `live` (`name` for messages), as [`calibrate`] one log.
fn calibrate_log(args: &FitArgs, name: &str, log: &log::Log, force: bool) -> Result<()> {
    let doc = calibration_document(args, name, log, force)?;
    let json = doc.to_json().with_context(|| format!("{name}: cannot write the calibration"))?;
    write_json(args, &json)
}

/// The calibration of one magnetometer's log (`name` for messages), with the summary on stderr;
/// refused when its predicted error is above the tolerance or unknown, unless `force`.
fn calibration_document(args: &FitArgs, name: &str, log: &log::Log, force: bool) -> Result<CalibrationDocument> {
    let Resolved { settings, field_source, window, folds, .. } =
        args.resolve(name, log.units.as_deref(), || log.rate_or_why())?;
    let mut cal = match &settings {
        Settings::Geometric(o) => magcal_core::calibrate(&log.samples, o),
        Settings::Network(o) => train_with_progress(&log.samples, o, args.quiet),
    }
    .with_context(|| format!("{name}: cannot calibrate"))?;
    // The validation can add the refusal that regions held out and missed give.
    let validation = match &settings {
        Settings::Geometric(o) if let Some(folds) = folds => Some(
            magcal_core::fit::validate(&log.samples, o, folds, &mut cal)
                .with_context(|| format!("{name}: cannot cross-validate"))?,
        ),
        _ => None,
    };
    let quality = cal.quality.expect("calibrate() always measures quality");
    let unit = magcal_io::figures::Unit::of(log.units.as_deref(), cal.field);
    if !args.quiet {
        summary::print(name, log, &cal, window, validation.as_ref(), force);
    }
    if let Some(w) = quality.warnings.refusal()
        && !force
    {
        bail!("{name}: refused: {} (--force calibrates anyway)", magcal_io::figures::warning(w, &unit));
    }
    let mut doc = CalibrationDocument::new(&cal, log.units.clone());
    doc.warnings.extend(log.salvaged.clone());
    if field_source.is_some()
        && let Some(w) = magcal_io::geomag::disagreement(&cal)
    {
        if !args.quiet {
            let _ = writeln!(std::io::stderr(), "magcal-cli: warning: {name}: {w}");
        }
        doc.warnings.push(w);
    }
    doc.validation = validation;
    doc.field_source = field_source;
    (doc.device_id, doc.instance) = (log.device_id, log.instance);
    if let Settings::Network(o) = &settings {
        doc.network = Some(NetworkSettings::new(o));
    }
    Ok(doc)
}

/// The calibration of one magnetometer of a vehicle log against the field it should have read
/// (`--reference wmm`, or `--yaw` for offsets only), with the summary on stderr; refused as
/// [`calibration_document`]'s is.
fn reference_document(args: &CalibrateArgs, name: &str, log: &log::Log) -> Result<CalibrationDocument> {
    let fit = &args.fit;
    let foreign = [
        (fit.method.is_some(), "--method"),
        (fit.window.is_some(), "--window"),
        (fit.validate, "--validate"),
        (fit.field.is_some(), "--field"),
        (fit.matrix.is_some(), "--matrix"),
        (fit.refine.is_some(), "--refine"),
        (fit.min_coverage.is_some(), "--min-coverage"),
    ];
    if let Some((_, option)) = foreign.iter().find(|(given, _)| *given) {
        bail!(
            "{name}: {option} does not apply to a calibration against a reference (--reference, --yaw): expected \
             --fit, --tolerance, --location, --date, --force"
        );
    }
    let (kind, tolerance) = match fit.resolve(name, log.units.as_deref(), || log.rate_or_why())?.settings {
        Settings::Geometric(o) => (o.fit, o.tolerance),
        Settings::Network(_) => bail!("{name}: the reference fit is not the network's"),
    };
    let given = flight::Given { location: fit.location.as_deref(), date: fit.date.as_deref(), yaw: args.reference.yaw };
    let done = flight::calibrate(log, name, &given, kind, tolerance)?;
    let cal = &done.calibration;
    let unit = magcal_io::figures::Unit::of(log.units.as_deref(), cal.field);
    if !fit.quiet {
        summary::print(name, log, cal, 0, None, fit.force);
        summary::reference(&done.figures, &done.warnings, &unit);
    }
    if let Some(w) = cal.quality.as_ref().and_then(|q| q.warnings.refusal())
        && !fit.force
    {
        bail!("{name}: refused: {} (--force calibrates anyway)", magcal_io::figures::warning(w, &unit));
    }
    Ok(done.document(log))
}

/// The heading error, in degrees, that goes with a relative error `tolerance` of |h| at an
/// inclination of `inclination` degrees (the horizontal field is B cos I).
fn heading_degrees(tolerance: Tolerance, inclination: f64) -> f64 {
    tolerance.of(1.0).to_degrees() / inclination.to_radians().cos()
}

/// Trains the network with a progress bar on stderr when it is a terminal (indicatif draws
/// nothing otherwise).
fn train_with_progress(
    samples: &[[f64; 3]],
    o: &NetworkOptions,
    quiet: bool,
) -> Result<Calibration, magcal_core::Error> {
    let rounds = if o.targets == Targets::Reprojected { o.rounds } else { 1 };
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new((rounds * o.epochs) as u64) };
    let mut length = 0;
    bar.set_style(
        ProgressStyle::with_template("training {bar:30} {pos}/{len} epochs, loss {msg} [{elapsed}]")
            .expect("valid template"),
    );
    let result = network::calibrate(samples, o, &mut |p| {
        if length != rounds * p.epochs {
            // min_steps may lengthen the rounds
            length = rounds * p.epochs;
            bar.set_length(length as u64);
        }
        bar.set_position(((p.round - 1) * p.epochs + p.epoch) as u64);
        bar.set_message(format!("{:.3e}", p.validation_loss));
    });
    bar.finish_and_clear();
    result
}

#[cfg(test)]
mod generated {
    //! The man pages and completions in the repository (docs/man, docs/completions) are generated
    //! from the CLI's definition; this test fails when they are stale. `MAGCAL_BLESS=1 cargo test
    //! -p magcal-cli generated` rewrites them.

    use super::*;
    use std::path::Path;

    fn check_or_write(path: &Path, text: &[u8], stale: &mut Vec<String>) {
        if std::env::var_os("MAGCAL_BLESS").is_some() {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, text).unwrap();
        } else if std::fs::read(path).ok().as_deref() != Some(text) {
            stale.push(path.display().to_string());
        }
    }

    #[test]
    fn man_pages_and_completions_are_current() {
        let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs");
        let mut stale = Vec::new();
        let cli = Cli::command();
        let mut pages = vec![("magcal-cli".to_string(), cli.clone())];
        for sub in cli.get_subcommands().filter(|s| s.get_name() != "help") {
            // A page is named after its command line ("magcal-cli calibrate"); clap wants a
            // 'static name for it, and a test may leak a few bytes.
            let title: &'static str = Box::leak(format!("magcal-cli {}", sub.get_name()).into_boxed_str());
            pages.push((format!("magcal-cli-{}", sub.get_name()), sub.clone().name(title)));
        }
        for (name, command) in pages {
            let mut page = Vec::new();
            clap_mangen::Man::new(command).title(name.to_uppercase()).render(&mut page).unwrap();
            check_or_write(&docs.join("man").join(format!("{name}.1")), &page, &mut stale);
        }
        for (shell, file) in [
            (clap_complete::Shell::Bash, "magcal-cli.bash"),
            (clap_complete::Shell::Zsh, "_magcal-cli"),
            (clap_complete::Shell::Fish, "magcal-cli.fish"),
        ] {
            let mut script = Vec::new();
            clap_complete::generate(shell, &mut Cli::command(), "magcal-cli", &mut script);
            check_or_write(&docs.join("completions").join(file), &script, &mut stale);
        }
        assert!(
            stale.is_empty(),
            "stale generated files (run MAGCAL_BLESS=1 cargo test -p magcal-cli generated): {stale:?}"
        );
    }
}

#[cfg(test)]
mod options {
    //! The command line offers every option of a calibration request, and no other calibration
    //! option: the list is the log library's (`request::OPTIONS`), which Python is checked
    //! against too (python/tests/test_option_list.py).

    use super::*;
    use magcal_io::error::Spelling;
    use std::collections::BTreeSet;

    fn flags(command: &str) -> BTreeSet<String> {
        let cli = Cli::command();
        let sub = cli.find_subcommand(command).expect("the command exists");
        sub.get_arguments().filter_map(|a| a.get_long().map(|l| format!("--{l}"))).collect()
    }

    #[test]
    fn calibrate_and_live_take_every_option_of_a_request() {
        for command in ["calibrate", "live"] {
            let flags = flags(command);
            for setting in magcal_io::request::OPTIONS {
                let flag = Flags.setting(setting);
                assert!(flags.contains(&flag), "`{command}` has no {flag} for the request's {}", setting.name());
            }
        }
    }

    #[test]
    fn calibrate_has_no_option_that_the_request_lacks() {
        let request: BTreeSet<String> = magcal_io::request::OPTIONS.iter().map(|&s| Flags.setting(s)).collect();
        // Which magnetometer of the log, and where the JSON goes: the reader's and the command's own.
        let reader = [Setting::Columns, Setting::Topic, Setting::JsonPointers, Setting::Salvage, Setting::Instance]
            .map(|s| Flags.setting(s));
        // The fit to a reference field needs a vehicle log's channels: calibrate's own.
        let own =
            ["--output", "--quiet", "--reference", "--yaw", "--table", "--device-from", "--jobs"].map(String::from);
        let extra: Vec<String> = flags("calibrate")
            .into_iter()
            .filter(|f| !request.contains(f) && !reader.contains(f) && !own.contains(f))
            .collect();
        assert!(extra.is_empty(), "calibrate options outside the request (add them to request::OPTIONS): {extra:?}");
    }
}
