//! The command line's definition: its commands and their flags (clap), apart from the work
//! each command does. The calibration options are not written here: they come from the log
//! library's table ([`magcal_io::options::OPTIONS`]), each with its help and its group
//! ([`RequestFlags`]).

use std::path::PathBuf;

use clap::builder::PossibleValuesParser;
use clap::{Arg, ArgAction, ArgMatches, Parser, Subcommand};
use magcal_io::options::{Category, Invalid, Kind, OPTIONS, Value};
use magcal_io::request::Request;
use magcal_io::{Setting, log};

#[derive(Parser)]
#[command(name = "magcal-cli", version, about = "In-situ calibration of three-axis magnetometers: h_c = M (h_r - b)")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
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
    Live(Box<crate::live::LiveArgs>),
    /// Apply a calibration to a log: calibrated vectors and |h_c| as CSV or MCAP.
    Apply(crate::apply::ApplyArgs),
    /// Draw a self-contained HTML report of a calibration on its log.
    Report(crate::report::ReportArgs),
    /// Write a calibration in a firmware-ready form (C header, Rust, JSON, ArduPilot, PX4, MATLAB).
    Export(crate::export::ExportArgs),
    /// Simulate a fluxgate turned in the Earth field: a log with its true calibration beside it.
    Simulate(crate::simulate::SimulateArgs),
    /// A fleet's history: each device's calibrations in time order (from calibrate --table), and
    /// each change of offset, gains or axes beyond the two calibrations' combined uncertainty.
    History(crate::fleet::HistoryArgs),
    /// Print the shell completions of magcal-cli (e.g. `magcal-cli completions bash >
    /// ~/.local/share/bash-completion/completions/magcal-cli`).
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
}

/// Options of `magcal-cli calibrate`.
#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// The log: MCAP (ROS 2 MagneticField or JSON channels), PX4 ULog, ArduPilot DataFlash, or
    /// CSV, semicolon-, tab- or whitespace-separated text. Several, a directory or a glob with
    /// --table.
    #[arg(required = true)]
    pub log: Vec<PathBuf>,
    #[command(flatten)]
    pub fit: FitArgs<true>,
    #[command(flatten)]
    pub batch: BatchArgs,
}

/// Many logs into one table.
#[derive(clap::Args)]
pub struct BatchArgs {
    /// Calibrate every log given (several paths, directories walked for logs, glob patterns)
    /// on every core into one table, .csv or .parquet: a row per log and magnetometer with its
    /// device, time, place, fit, M (row-major), b, B, predicted error, 1-sigma, coverage,
    /// warnings, and for a log that fails its reason. Rows already in the table (the same file
    /// content and options) are kept, not redone.
    #[arg(long, value_name = "TABLE")]
    pub table: Option<PathBuf>,
    /// A regular expression over each log's path: its `device` group (else its whole match)
    /// names the device of a log that does not say its own, its `date` group
    /// (`YYYY-MM-DD`, optionally `THH:MM:SS`) dates it, e.g.
    /// `(?P<device>[^/]+)/(?P<date>\d{4}-\d{2}-\d{2})`.
    #[arg(long, value_name = "REGEX", requires = "table")]
    pub device_from: Option<String>,
    /// Logs calibrated at once (default: one per core).
    #[arg(long, requires = "table", value_parser = clap::value_parser!(u16).range(1..))]
    pub jobs: Option<u16>,
}

/// How to calibrate and what to write, shared by `calibrate` and `live` (`REFERENCE`: with the
/// flags of the fit to a reference field, which only `calibrate` takes).
#[derive(clap::Args)]
pub struct FitArgs<const REFERENCE: bool> {
    #[command(flatten)]
    pub request: RequestFlags<REFERENCE>,
    #[command(flatten)]
    pub select: SelectArgs,
    /// Write the calibration JSON here instead of stdout.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// No summary on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// The calibration request's flags, one per row of the log library's table of options (the
/// reference fit's only with `REFERENCE`), grouped under its categories' headings: the short help
/// for `-h`, the long for `--help`, the core's default in both.
#[derive(Debug, Clone, Default)]
pub struct RequestFlags<const REFERENCE: bool>(pub Request);

impl<const REFERENCE: bool> RequestFlags<REFERENCE> {
    /// The rows this command takes.
    fn specs() -> impl Iterator<Item = &'static magcal_io::options::Spec> {
        OPTIONS.iter().filter(|s| REFERENCE || s.category != Category::Reference)
    }
}

/// The flag of a setting, without its dashes: its name in kebab case, or for one on by default
/// the flag that turns it off (`keep-outliers`).
pub fn flag_name(setting: Setting) -> String {
    match magcal_io::options::spec(setting).and_then(|s| s.off) {
        Some((off, _)) => off.to_owned(),
        None => setting.name().replace('_', "-"),
    }
}

impl<const REFERENCE: bool> clap::Args for RequestFlags<REFERENCE> {
    fn augment_args(mut command: clap::Command) -> clap::Command {
        for spec in Self::specs() {
            let setting = spec.setting;
            let mut arg = Arg::new(setting.name()).long(flag_name(setting)).help_heading(spec.category.heading());
            arg = match (spec.kind, spec.off) {
                (Kind::Switch, Some((_, help))) => arg.action(ArgAction::SetTrue).help(help.to_owned()),
                (Kind::Switch, None) => arg.action(ArgAction::SetTrue).help(spec.help).long_help(spec.long()),
                (kind, _) => {
                    let arg = arg
                        .action(ArgAction::Set)
                        .value_name(value_name(setting))
                        .help(spec.short())
                        .long_help(spec.long());
                    match kind {
                        Kind::Choice(names) => arg.value_parser(PossibleValuesParser::new(names)),
                        _ => arg.value_parser(move |text: &str| checked(setting, text)),
                    }
                }
            };
            command = command.arg(arg);
        }
        command
    }

    fn augment_args_for_update(command: clap::Command) -> clap::Command {
        Self::augment_args(command)
    }
}

/// What a flag's value is called in help texts: its form where it has one, else its name.
fn value_name(setting: Setting) -> String {
    match setting {
        Setting::Location => "LAT,LON[,ALT]".to_owned(),
        Setting::Date => "YYYY-MM-DD".to_owned(),
        _ => setting.name().to_ascii_uppercase(),
    }
}

/// A flag's value, checked as the request takes it.
fn checked(setting: Setting, text: &str) -> Result<String, String> {
    match Request::default().set(setting, Value::Text(text.to_owned())) {
        Ok(_) => Ok(text.to_owned()),
        Err(Invalid::Type(why) | Invalid::Value(why)) => Err(why),
    }
}

impl<const REFERENCE: bool> clap::FromArgMatches for RequestFlags<REFERENCE> {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        let mut flags = Self::default();
        flags.update_from_arg_matches(matches)?;
        Ok(flags)
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        for spec in Self::specs() {
            let id = spec.setting.name();
            let value = match spec.kind {
                Kind::Switch if matches.get_flag(id) => Value::Bool(spec.off.is_none()),
                Kind::Switch => continue,
                _ => match matches.get_one::<String>(id) {
                    Some(text) => Value::Text(text.clone()),
                    None => continue,
                },
            };
            self.0.set(spec.setting, value).map_err(|e| {
                let why = match e {
                    Invalid::Type(w) | Invalid::Value(w) => w,
                };
                clap::Error::raw(
                    clap::error::ErrorKind::ValueValidation,
                    format!("--{}: {why}\n", flag_name(spec.setting)),
                )
            })?;
        }
        Ok(())
    }
}

/// How to find the magnetometer in a log.
#[derive(clap::Args, Clone)]
pub struct SelectArgs {
    /// Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5".
    #[arg(long)]
    pub columns: Option<String>,
    /// MCAP logs: the topic to read (needed when several carry magnetometer messages).
    #[arg(long)]
    pub topic: Option<String>,
    /// MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…).
    #[arg(long)]
    pub json_pointers: Option<String>,
    /// The units of a log whose header does not say them (T, mT, uT, nT, G, mG, counts, …):
    /// recorded in the calibration and used by apply and export.
    #[arg(long)]
    pub units: Option<String>,
    /// A file cut short (a crashed recording): use its complete records (MCAP) or lines (text)
    /// and say what was dropped, instead of refusing it.
    #[arg(long)]
    pub salvage: bool,
    /// Vehicle logs (PX4 ULog): the one magnetometer instance to read, by its multi_id
    /// (default: every one).
    #[arg(long)]
    pub instance: Option<u32>,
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
}

/// This command line's spelling of the log library's settings: each its name as a flag
/// (`json_pointers` is `--json-pointers`), the two the command line turns off by their flags
/// (`--keep-outliers`, `--keep-repeats`).
pub struct Flags;

impl magcal_io::error::Spelling for Flags {
    fn setting(&self, setting: Setting) -> String {
        format!("--{}", flag_name(setting))
    }
    fn given(&self, setting: Setting, value: &str) -> String {
        format!("{} {value}", self.setting(setting))
    }
}

/// The command line, each option's value being whatever follows it: `--field -5` or
/// `--location -33.9,18.4` reach the option's own check ("expected a positive number") instead
/// of clap taking them for flags, with a tip that does not apply.
pub fn command_line() -> clap::Command {
    fn values_may_start_with_a_hyphen(command: clap::Command) -> clap::Command {
        command
            .mut_args(
                |a| if a.get_action().takes_values() && !a.is_positional() { a.allow_hyphen_values(true) } else { a },
            )
            .mut_subcommands(values_may_start_with_a_hyphen)
    }
    values_may_start_with_a_hyphen(<Cli as clap::CommandFactory>::command())
}

/// A help text with the core's default.
pub fn help(text: &str, default: impl std::fmt::Display) -> String {
    format!("{text} [default: {default}]")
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
