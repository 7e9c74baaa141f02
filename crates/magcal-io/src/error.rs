//! What can go wrong reading a log, asking the field model or writing an output. Typed, so that
//! each front end maps an error its own way (Python to `FileNotFoundError`, `PermissionError` or
//! a `ValueError`) and names the settings in it in its own spelling ([`Error::render`]): the
//! library's words name no front end's flag or keyword.

use std::fmt;

/// A setting a user gives (a flag on the command line, a keyword argument in Python): those
/// of the readers, of the field model, and of a calibration request ([`crate::request`]). Each
/// front end spells them its own way ([`Spelling`]); [`Setting::name`] is the library's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Setting {
    /// The three magnetometer columns of a text log ([`crate::log::Selection::columns`]).
    Columns,
    /// The MCAP topic to read.
    Topic,
    /// The three JSON pointers of an MCAP JSON channel.
    JsonPointers,
    /// The units of a log that does not say them.
    Units,
    /// Reading the complete part of a file cut short.
    Salvage,
    /// The one magnetometer of a vehicle log to read.
    Instance,
    /// The place, for the geomagnetic model.
    Location,
    /// The date, for the geomagnetic model.
    Date,
    /// The field a vehicle's log says it should have read, to calibrate against (`wmm`).
    Reference,
    /// The vehicle's yaw, held still, for offsets against the geomagnetic model.
    Yaw,
    /// The calibration method.
    Method,
    /// The ellipsoid kind.
    Fit,
    /// The form of M.
    Matrix,
    /// The maximum-likelihood refinement.
    Refine,
    /// Validation in time order and by regions of directions.
    Validate,
    /// The reference field B.
    Field,
    /// The largest predicted error accepted.
    Tolerance,
    /// The moving-average window, seconds.
    Window,
    /// The sample rate, Hz.
    Rate,
    /// The coverage below which a warning is given.
    MinCoverage,
    /// Leaving outliers out of the fit.
    RejectOutliers,
    /// Leaving repeated samples out of the fit.
    SkipRepeats,
    /// Calibrating in spite of a refusal.
    Force,
    /// Network: what it is trained on.
    Targets,
    /// Network: epochs per round.
    Epochs,
    /// Network: neurons dropped per dropout epoch.
    Dropout,
    /// Network: the gradient step rule.
    Optimizer,
    /// Network: the seed.
    Seed,
    /// Network: samples per gradient step.
    BatchSize,
    /// Network: the initial step size.
    LearningRate,
    /// Network: the fraction held out for early stopping.
    Validation,
    /// Network: epochs without improvement before a round stops.
    Patience,
    /// Network: re-projection rounds.
    Rounds,
}

impl Setting {
    /// Every setting, in the order above.
    pub const ALL: [Setting; 33] = [
        Setting::Columns,
        Setting::Topic,
        Setting::JsonPointers,
        Setting::Units,
        Setting::Salvage,
        Setting::Instance,
        Setting::Location,
        Setting::Date,
        Setting::Reference,
        Setting::Yaw,
        Setting::Method,
        Setting::Fit,
        Setting::Matrix,
        Setting::Refine,
        Setting::Validate,
        Setting::Field,
        Setting::Tolerance,
        Setting::Window,
        Setting::Rate,
        Setting::MinCoverage,
        Setting::RejectOutliers,
        Setting::SkipRepeats,
        Setting::Force,
        Setting::Targets,
        Setting::Epochs,
        Setting::Dropout,
        Setting::Optimizer,
        Setting::Seed,
        Setting::BatchSize,
        Setting::LearningRate,
        Setting::Validation,
        Setting::Patience,
        Setting::Rounds,
    ];

    /// The library's own name of the setting, in snake case: `columns`, `json_pointers`,
    /// `min_coverage`, `reject_outliers`, …
    pub fn name(self) -> &'static str {
        match self {
            Setting::Columns => "columns",
            Setting::Topic => "topic",
            Setting::JsonPointers => "json_pointers",
            Setting::Units => "units",
            Setting::Salvage => "salvage",
            Setting::Instance => "instance",
            Setting::Location => "location",
            Setting::Date => "date",
            Setting::Reference => "reference",
            Setting::Yaw => "yaw",
            Setting::Method => "method",
            Setting::Fit => "fit",
            Setting::Matrix => "matrix",
            Setting::Refine => "refine",
            Setting::Validate => "validate",
            Setting::Field => "field",
            Setting::Tolerance => "tolerance",
            Setting::Window => "window",
            Setting::Rate => "rate",
            Setting::MinCoverage => "min_coverage",
            Setting::RejectOutliers => "reject_outliers",
            Setting::SkipRepeats => "skip_repeats",
            Setting::Force => "force",
            Setting::Targets => "targets",
            Setting::Epochs => "epochs",
            Setting::Dropout => "dropout",
            Setting::Optimizer => "optimizer",
            Setting::Seed => "seed",
            Setting::BatchSize => "batch_size",
            Setting::LearningRate => "learning_rate",
            Setting::Validation => "validation",
            Setting::Patience => "patience",
            Setting::Rounds => "rounds",
        }
    }
}

/// How a front end spells settings in the words of an error.
pub trait Spelling {
    /// A setting named alone: `--columns`, `columns=`.
    fn setting(&self, setting: Setting) -> String;
    /// A setting with the value it was given: `--method network`, `method="network"`.
    fn given(&self, setting: Setting, value: &str) -> String;
}

/// The library's own spelling: the names (`columns`, `method network`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Names;

impl Spelling for Names {
    fn setting(&self, setting: Setting) -> String {
        setting.name().to_owned()
    }
    fn given(&self, setting: Setting, value: &str) -> String {
        format!("{} {value}", setting.name())
    }
}

/// One piece of a [`Message`].
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// Words.
    Text(String),
    /// A setting, spelled by whoever renders the message.
    Setting(Setting),
    /// A setting with the value it was given.
    Given(Setting, String),
}

impl From<&str> for Part {
    fn from(text: &str) -> Self {
        Part::Text(text.to_owned())
    }
}

impl From<String> for Part {
    fn from(text: String) -> Self {
        Part::Text(text)
    }
}

impl From<Setting> for Part {
    fn from(setting: Setting) -> Self {
        Part::Setting(setting)
    }
}

/// Words that may name settings: rendered with a front end's spelling of each.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Message(pub Vec<Part>);

/// A [`Message`] from pieces: words (`&str`, `String`) and [`Setting`]s.
#[macro_export]
macro_rules! message {
    ($($part:expr),+ $(,)?) => {
        $crate::error::Message(vec![$($crate::error::Part::from($part)),+])
    };
}

impl Message {
    /// The words, each setting spelled by `spell`.
    pub fn render(&self, spell: &dyn Spelling) -> String {
        self.0
            .iter()
            .map(|p| match p {
                Part::Text(t) => t.clone(),
                Part::Setting(s) => spell.setting(*s),
                Part::Given(s, v) => spell.given(*s, v),
            })
            .collect()
    }

    /// The settings named.
    pub fn settings(&self) -> impl Iterator<Item = Setting> + '_ {
        self.0.iter().filter_map(|p| match p {
            Part::Setting(s) | Part::Given(s, _) => Some(*s),
            Part::Text(_) => None,
        })
    }
}

impl fmt::Display for Message {
    /// The library's own words: each setting by its [`Setting::name`].
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(&Names))
    }
}

impl From<String> for Message {
    fn from(text: String) -> Self {
        Message(vec![Part::Text(text)])
    }
}

impl From<&str> for Message {
    fn from(text: &str) -> Self {
        Message(vec![Part::Text(text.to_owned())])
    }
}

/// What was being done with a file when it failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Opening it (a device, a port).
    Open,
    /// Reading it.
    Read,
    /// Writing it.
    Write,
}

/// What went wrong. Every message says what, where (the file or stream, and the line, record
/// or message in it) and what was expected.
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// A file, stream or device could not be opened, read or written.
    Io {
        /// The file as the caller named it, or "standard input".
        name: String,
        /// What was being done.
        access: Access,
        /// The system's error.
        source: std::io::Error,
    },
    /// What was read is not a log that can be used: `name` the source, `message` where in it,
    /// what was found and what was expected.
    Format {
        /// The file or stream.
        name: String,
        /// What, where, what was expected.
        message: Message,
    },
    /// A setting's value cannot be used.
    Setting {
        /// Which setting.
        setting: Setting,
        /// Why, and what was expected (the message names the setting).
        message: Message,
    },
    /// An output cannot be written where it was asked for: it is an input, not a regular file,
    /// or a link to nothing.
    Output {
        /// The output as the caller named it.
        name: String,
        /// Why, and what was expected.
        message: Message,
    },
    /// The geomagnetic model cannot give the field for that place and date.
    Model {
        /// Why (the message names the settings).
        message: Message,
    },
}

/// The library's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A file or stream that could not be read.
    pub fn reading(name: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io { name: name.into(), access: Access::Read, source }
    }

    /// A device or port that could not be opened.
    pub fn opening(name: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io { name: name.into(), access: Access::Open, source }
    }

    /// A file that could not be written.
    pub fn writing(name: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io { name: name.into(), access: Access::Write, source }
    }

    /// A source that is not a usable log.
    pub fn format(name: impl Into<String>, message: impl Into<Message>) -> Self {
        Error::Format { name: name.into(), message: message.into() }
    }

    /// The words of the error, each setting spelled by `spell` (`--columns` for a command line,
    /// `columns=` for Python).
    pub fn render(&self, spell: &dyn Spelling) -> String {
        match self {
            Error::Io { name, access, source } => {
                let verb = match access {
                    Access::Open => "open",
                    Access::Read => "read",
                    Access::Write => "write",
                };
                format!("cannot {verb} {name}: {source}")
            }
            Error::Format { name, message } | Error::Output { name, message } => {
                format!("{name}: {}", message.render(spell))
            }
            Error::Setting { message, .. } | Error::Model { message } => message.render(spell),
        }
    }

    /// The system's error kind, for an error of input or output.
    pub fn io_kind(&self) -> Option<std::io::ErrorKind> {
        match self {
            Error::Io { source, .. } => Some(source.kind()),
            _ => None,
        }
    }
}

impl fmt::Display for Error {
    /// The library's own words: each setting by its [`Setting::name`].
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(&Names))
    }
}

/// The system's error is part of the message ([`Error::render`]), so it is not given again as
/// the source (a chain of causes would say it twice); [`Error::io_kind`] tells its kind.
impl std::error::Error for Error {}

#[cfg(test)]
mod tests {
    use super::*;

    /// A command line's spelling, as the CLI's.
    struct Flags;
    impl Spelling for Flags {
        fn setting(&self, s: Setting) -> String {
            format!("--{}", s.name().replace('_', "-"))
        }
        fn given(&self, s: Setting, value: &str) -> String {
            format!("{} {value}", self.setting(s))
        }
    }

    #[test]
    fn a_message_names_each_setting_in_the_spelling_asked_for() {
        let e = Error::format("log.csv", message!["3 columns and no header: choose them with ", Setting::Columns]);
        assert_eq!(e.to_string(), "log.csv: 3 columns and no header: choose them with columns");
        assert_eq!(e.render(&Flags), "log.csv: 3 columns and no header: choose them with --columns");
        let pointers =
            Error::Setting { setting: Setting::JsonPointers, message: message![Setting::JsonPointers, " x"] };
        assert_eq!(pointers.render(&Flags), "--json-pointers x");
        assert_eq!(pointers.io_kind(), None);
        let given = Error::Setting {
            setting: Setting::Fit,
            message: message![Setting::Fit, " applies to ", Part::Given(Setting::Method, "ellipsoid".into())],
        };
        assert_eq!(given.render(&Flags), "--fit applies to --method ellipsoid");
        assert_eq!(given.to_string(), "fit applies to method ellipsoid");
    }

    #[test]
    fn an_io_error_says_what_was_done_to_which_file_and_keeps_its_kind() {
        let e = Error::reading("missing.csv", std::io::Error::from(std::io::ErrorKind::NotFound));
        assert_eq!(e.io_kind(), Some(std::io::ErrorKind::NotFound));
        assert!(e.to_string().starts_with("cannot read missing.csv: "), "{e}");
        // The system's error is in the message once, not again as a source.
        assert!(std::error::Error::source(&e).is_none());
    }

    #[test]
    fn every_setting_has_its_own_name() {
        let names: std::collections::BTreeSet<&str> = Setting::ALL.iter().map(|s| s.name()).collect();
        assert_eq!(names.len(), Setting::ALL.len());
    }
}
