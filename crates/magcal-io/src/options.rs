//! Every setting a user gives, defined once: the [`Setting`] vocabulary that errors name, the
//! [`Request`]'s fields, and for each calibration option its [`Spec`]: name, value kind, the
//! methods it applies to, its category, its short and long help and its default. The command
//! line builds its flags from [`OPTIONS`] (grouped by category), Python's keywords are checked
//! against it, the stubs too. Adding an option is one row of the table below and its
//! implementation (in [`Request::resolve`] or the core).

use magcal_core::network::{NetworkOptions, Optimizer, Targets};
use magcal_core::{Choice, FieldReference, FitChoice, MatrixForm, Method, Options, Refinement};

/// The groups the command line's help shows the options in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Category {
    /// Which method and which fit.
    Fit,
    /// The reference field B.
    Field,
    /// Which samples are fitted.
    Samples,
    /// The verdict: the tolerance, validation, overriding a refusal.
    Verdict,
    /// The network's training.
    Network,
    /// A vehicle log against the field it should have read.
    Reference,
}

impl Category {
    /// The heading of the group in a help text.
    pub fn heading(self) -> &'static str {
        match self {
            Category::Fit => "Fit",
            Category::Field => "Field",
            Category::Samples => "Samples",
            Category::Verdict => "Verdict",
            Category::Network => "Network",
            Category::Reference => "Reference field (vehicle logs)",
        }
    }
}

/// Which calibrations an option applies to (any of them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Applies {
    /// The geometric ellipsoid fit.
    pub ellipsoid: bool,
    /// The paper's linear network.
    pub network: bool,
    /// The fit to the field a vehicle log says it should have read.
    pub reference: bool,
}

impl Applies {
    /// Whether the option applies to `method`.
    pub fn to(self, method: Method) -> bool {
        match method {
            Method::Ellipsoid | Method::Truth => self.ellipsoid,
            Method::Network => self.network,
            Method::Reference => self.reference,
        }
    }
}

/// What an option's value is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// On when given (`--force`, `force=True`).
    Switch,
    /// One of some names.
    Choice(&'static [&'static str]),
    /// A number.
    Number,
    /// A whole number.
    Count,
    /// Words (a place, a date, a tolerance with its unit).
    Text,
    /// A number or one of some names.
    NumberOr(&'static [&'static str]),
}

/// A value as a front end has it, before it is an option's: a flag's text, a Python object.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `True`, `False`, a switch given.
    Bool(bool),
    /// A whole number.
    Integer(i64),
    /// A number.
    Number(f64),
    /// Words (every command-line value).
    Text(String),
}

/// Why a value cannot be an option's: of the wrong kind, or of the right kind and unusable.
#[derive(Debug, Clone, PartialEq)]
pub enum Invalid {
    /// Not of the option's kind: what was expected.
    Type(String),
    /// The right kind, not an allowed value: why.
    Value(String),
}

/// A type an option's value can be.
pub trait OptionValue: Sized {
    /// What kind of value it is.
    const KIND: Kind;
    /// The value from a front end's.
    fn from_value(value: Value) -> Result<Self, Invalid>;
}

impl OptionValue for bool {
    const KIND: Kind = Kind::Switch;
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match value {
            Value::Bool(b) => Ok(b),
            Value::Text(t) if t == "true" => Ok(true),
            Value::Text(t) if t == "false" => Ok(false),
            _ => Err(Invalid::Type("expected True or False".into())),
        }
    }
}

/// A number from a front end's value, any (the caller bounds it).
fn number(value: Value) -> Result<f64, Invalid> {
    match value {
        Value::Number(v) => Ok(v),
        Value::Integer(v) => Ok(v as f64),
        Value::Text(t) => t.trim().parse().map_err(|_| Invalid::Value(format!("{t:?} is not a number"))),
        Value::Bool(_) => Err(Invalid::Type("expected a number".into())),
    }
}

impl OptionValue for f64 {
    const KIND: Kind = Kind::Number;
    /// A finite number: "nan" and "inf" parse, and mean nothing as a setting.
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match number(value)? {
            v if v.is_finite() => Ok(v),
            v => Err(Invalid::Value(format!("{v} is not a finite number"))),
        }
    }
}

/// A finite number above 0 (a rate, a duration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Positive(pub f64);

impl OptionValue for Positive {
    const KIND: Kind = Kind::Number;
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match number(value)? {
            v if v.is_finite() && v > 0.0 => Ok(Positive(v)),
            v => Err(Invalid::Value(format!("{v} is not a finite number above 0"))),
        }
    }
}

/// A whole number from a front end's value.
fn whole(value: Value) -> Result<u64, Invalid> {
    match value {
        Value::Integer(v) => u64::try_from(v).map_err(|_| Invalid::Value(format!("{v} is below 0"))),
        Value::Text(t) => t.trim().parse().map_err(|_| Invalid::Value(format!("{t:?} is not a whole number"))),
        _ => Err(Invalid::Type("expected a whole number".into())),
    }
}

impl OptionValue for u64 {
    const KIND: Kind = Kind::Count;
    fn from_value(value: Value) -> Result<Self, Invalid> {
        whole(value)
    }
}

impl OptionValue for usize {
    const KIND: Kind = Kind::Count;
    fn from_value(value: Value) -> Result<Self, Invalid> {
        let v = whole(value)?;
        usize::try_from(v).map_err(|_| Invalid::Value(format!("{v} is too large")))
    }
}

impl OptionValue for String {
    const KIND: Kind = Kind::Text;
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match value {
            Value::Text(t) => Ok(t),
            _ => Err(Invalid::Type("expected a string".into())),
        }
    }
}

/// A tolerance as written: words (`1nT`, `0.5%`) or a number in the log's units.
#[derive(Debug, Clone, PartialEq)]
pub struct ToleranceText(pub String);

impl OptionValue for ToleranceText {
    const KIND: Kind = Kind::Text;
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match value {
            Value::Text(t) => Ok(ToleranceText(t)),
            Value::Number(v) => Ok(ToleranceText(format!("{v:e}"))),
            Value::Integer(v) => Ok(ToleranceText(format!("{:e}", v as f64))),
            Value::Bool(_) => Err(Invalid::Type("expected a number or a string such as \"0.5%\"".into())),
        }
    }
}

/// A value of a [`Choice`] by its name.
fn choice<T: Choice>(value: Value) -> Result<T, Invalid> {
    match value {
        Value::Text(name) => name.parse().map_err(|e: magcal_core::UnknownName| Invalid::Value(e.to_string())),
        _ => Err(Invalid::Type(format!("expected a string, one of {}", T::NAMES.join(", ")))),
    }
}

macro_rules! choices {
    ($($t:ty),*) => {$(
        impl OptionValue for $t {
            const KIND: Kind = Kind::Choice(<$t as Choice>::NAMES);
            fn from_value(value: Value) -> Result<Self, Invalid> {
                choice(value)
            }
        }
    )*};
}
choices!(FitChoice, MatrixForm, Targets, Optimizer);

impl OptionValue for Method {
    /// The methods that find a calibration; the other two are refused with their reason.
    const KIND: Kind = Kind::Choice(&["ellipsoid", "network"]);
    fn from_value(value: Value) -> Result<Self, Invalid> {
        choice(value)
    }
}

impl OptionValue for Refinement {
    const KIND: Kind = Kind::Choice(<Refinement as Choice>::NAMES);
    /// A name, or a bool (`True` always, `False` off).
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match value {
            Value::Bool(true) => Ok(Refinement::Always),
            Value::Bool(false) => Ok(Refinement::Off),
            other => choice(other),
        }
    }
}

impl OptionValue for FieldReference {
    const KIND: Kind = Kind::NumberOr(&["mean-radius", "median"]);
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match value {
            Value::Number(v) => Ok(FieldReference::Value(v)),
            Value::Integer(v) => Ok(FieldReference::Value(v as f64)),
            Value::Text(t) => t.parse().map_err(|e: magcal_core::UnknownName| Invalid::Value(e.to_string())),
            Value::Bool(_) => Err(Invalid::Type("expected a number, \"mean-radius\" or \"median\"".into())),
        }
    }
}

/// The field a vehicle log is calibrated against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceField {
    /// The World Magnetic Model turned into the body frame by the log's attitude.
    Wmm,
}

impl OptionValue for ReferenceField {
    const KIND: Kind = Kind::Choice(&["wmm"]);
    fn from_value(value: Value) -> Result<Self, Invalid> {
        match value {
            Value::Text(t) if t == "wmm" => Ok(ReferenceField::Wmm),
            Value::Text(t) => Err(Invalid::Value(format!("unknown reference {t:?}: expected wmm"))),
            _ => Err(Invalid::Type("expected the string \"wmm\"".into())),
        }
    }
}

/// One calibration option of the table.
#[derive(Debug, Clone, Copy)]
pub struct Spec {
    /// The setting it is.
    pub setting: Setting,
    /// What its value is.
    pub kind: Kind,
    /// The calibrations it applies to.
    pub applies: Applies,
    /// Its group in help texts.
    pub category: Category,
    /// One line.
    pub help: &'static str,
    /// More, where one line does not say it all (the command line's `--help`).
    pub long_help: &'static [&'static str],
    /// Its default in words, where it has one (the core's).
    pub default: Option<fn() -> String>,
    /// For a setting on by default, the command line's flag turning it off and its help.
    pub off: Option<(&'static str, &'static str)>,
}

impl Spec {
    /// The short help with the default.
    pub fn short(&self) -> String {
        match self.default {
            Some(default) => format!("{} [default: {}]", self.help, default()),
            None => self.help.to_owned(),
        }
    }

    /// The short help, then the long text, with the default.
    pub fn long(&self) -> String {
        let mut text = self.help.to_owned();
        if !self.long_help.is_empty() {
            text.push_str("\n\n");
            text.push_str(&self.long_help.iter().map(|l| l.trim()).collect::<Vec<_>>().join(" "));
        }
        if let Some(default) = self.default {
            text.push_str(&format!("\n\n[default: {}]", default()));
        }
        text
    }
}

/// The option of a setting, when it is one of a request's.
pub fn spec(setting: Setting) -> Option<&'static Spec> {
    OPTIONS.iter().find(|s| s.setting == setting)
}

const fn applies(ellipsoid: bool, network: bool, reference: bool) -> Applies {
    Applies { ellipsoid, network, reference }
}
/// Every calibration, the reference fit included.
const ANY: Applies = applies(true, true, true);
/// The ellipsoid fit and the network: the fits to samples alone.
const FITS: Applies = applies(true, true, false);
const ELLIPSOID: Applies = applies(true, false, false);
const NETWORK: Applies = applies(false, true, false);
const ELLIPSOID_OR_REFERENCE: Applies = applies(true, false, true);
const REFERENCE: Applies = applies(false, false, true);

const GEOMETRIC_DEFAULT: Options = Options::DEFAULT;
const NETWORK_DEFAULT: NetworkOptions = NetworkOptions::DEFAULT;

/// Defines the settings: the readers' (named only), then a request's options (each a field of
/// [`Request`] and a row of [`OPTIONS`]). A row: its doc comment (the first line the short
/// help, the rest the long), `name: Type => Variant, Category, applies`, then optionally
/// `default EXPR` (the core's, shown in help) and `off "flag" "help"`.
macro_rules! settings {
    (
        others { $( $( #[doc = $odoc:literal] )+ $ovariant:ident $oname:ident; )* }
        request { $(
            #[doc = $help:literal] $( #[doc = $long:literal] )*
            $field:ident : $ty:ty => $variant:ident, $category:ident, $applies:ident
            $(, default $default:expr)? $(, off $off_flag:literal $off_help:literal)? ;
        )* }
    ) => {
        /// A setting a user gives (a flag on the command line, a keyword argument in Python):
        /// the readers', the fleet batch's and a calibration request's. Each front end spells
        /// them its own way ([`crate::error::Spelling`]); [`Setting::name`] is the library's name.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[non_exhaustive]
        pub enum Setting {
            $( $( #[doc = $odoc] )+ $ovariant, )*
            $( #[doc = $help] $variant, )*
        }

        impl Setting {
            /// Every setting, the readers' first, then a request's in [`OPTIONS`] order.
            pub const ALL: &'static [Setting] = &[$(Setting::$ovariant,)* $(Setting::$variant,)*];

            /// The library's own name of the setting, in snake case: `columns`,
            /// `json_pointers`, `min_coverage`, `reject_outliers`, …
            pub fn name(self) -> &'static str {
                match self {
                    $( Setting::$ovariant => stringify!($oname), )*
                    $( Setting::$variant => stringify!($field), )*
                }
            }
        }

        /// What a user asks for; `None` takes the core's default. Built by each front end from
        /// its own spelling ([`Request::set`] takes any option by its setting) and resolved
        /// once for every one of them ([`Request::resolve`]).
        #[derive(Debug, Clone, Default, PartialEq)]
        pub struct Request {
            $( #[doc = $help] pub $field: Option<$ty>, )*
        }

        /// Every option of a calibration request, in the order of help texts.
        pub const OPTIONS: &[Spec] = &[$(
            Spec {
                setting: Setting::$variant,
                kind: <$ty as OptionValue>::KIND,
                applies: $applies,
                category: Category::$category,
                help: $help.trim_ascii(),
                long_help: &[$($long),*],
                default: settings!(@default $($default)?),
                off: settings!(@off $($off_flag $off_help)?),
            },
        )*];

        impl Request {
            /// Whether the option `setting` was given.
            pub fn given(&self, setting: Setting) -> bool {
                match setting {
                    $( Setting::$variant => self.$field.is_some(), )*
                    _ => false,
                }
            }

            /// Sets the option `setting` from a front end's value; `Ok(false)` when the setting
            /// is not an option of a request.
            pub fn set(&mut self, setting: Setting, value: Value) -> Result<bool, Invalid> {
                match setting {
                    $( Setting::$variant => self.$field = Some(<$ty as OptionValue>::from_value(value)?), )*
                    _ => return Ok(false),
                }
                Ok(true)
            }
        }
    };
    (@default) => { None };
    (@default $default:expr) => { Some(|| $default.to_string()) };
    (@off) => { None };
    (@off $flag:literal $help:literal) => { Some(($flag, $help)) };
}

settings! {
    others {
        /// The three magnetometer columns of a text log ([`crate::log::Selection::columns`]).
        Columns columns;
        /// The MCAP topic to read.
        Topic topic;
        /// The three JSON pointers of an MCAP JSON channel.
        JsonPointers json_pointers;
        /// Reading the complete part of a file cut short.
        Salvage salvage;
        /// The one magnetometer of a vehicle log to read.
        Instance instance;
        /// The units of a log that does not say them (a request's companion, read from the log
        /// or given).
        Units units;
        /// The pattern over a log's path that gives its device and date (fleet batches).
        DeviceFrom device_from;
        /// Logs calibrated at once (fleet batches).
        Jobs jobs;
    }
    request {
        /// Calibration method: the geometric ellipsoid fit or the paper's linear network
        method: Method => Method, Fit, FITS, default Method::default();
        /// Ellipsoid kind: offset (sphere), diagonal (axis-aligned), full, or auto
        ///
        /// auto fits each kind and keeps the one with the smallest predicted error over the
        /// whole sphere; the JSON says why.
        fit: FitChoice => Fit, Fit, ELLIPSOID_OR_REFERENCE, default GEOMETRIC_DEFAULT.fit;
        /// Form of M: symmetric (the sensor's frame kept) or upper-triangular cholesky
        ///
        /// symmetric is the minimal rotation; cholesky turns the frame; both give the same |h_c|.
        matrix: MatrixForm => Matrix, Fit, ELLIPSOID, default GEOMETRIC_DEFAULT.matrix;
        /// Refine the algebraic fit to the maximum-likelihood one under radial noise
        ///
        /// auto refines when the coverage is below 1 or the cv of |h| after the fit exceeds
        /// 1/sqrt(N), where the algebraic fit's bias can exceed its statistical error; always;
        /// or off.
        refine: Refinement => Refine, Fit, ELLIPSOID, default GEOMETRIC_DEFAULT.refine;
        /// Reference field B: mean-radius, median, or a value in the log's units
        ///
        /// mean-radius is the fitted ellipsoid's mean radius; median the median of the raw norms
        /// (the paper's choice, right only for small offsets); a value comes from a scalar
        /// magnetometer or a geomagnetic model.
        field: FieldReference => Field, Field, FITS, default GEOMETRIC_DEFAULT.field.name();
        /// B from the World Magnetic Model (WMM2025) at this place, instead of a given field
        ///
        /// Latitude and longitude in degrees, altitude in metres above the WGS 84 ellipsoid
        /// (default 0), so that |h| is the total field; needs the log's units (T, uT, nT, G, ...).
        /// With a reference, the place instead of the log's GPS.
        location: String => Location, Field, ANY;
        /// The date of the place's field, YYYY-MM-DD (default: today, UTC)
        date: String => Date, Field, ANY;
        /// Largest predicted error of |h| over the whole sphere that is accepted (90% bound)
        ///
        /// In the log's units (25), with a unit (1nT, 0.5uT, 2mG; the log's units must be known)
        /// or relative to B (0.5%): the 90% upper bound over the calibrations such a recording
        /// would give. The summary gives the heading error that goes with it.
        tolerance: ToleranceText => Tolerance, Verdict, ANY, default GEOMETRIC_DEFAULT.tolerance;
        /// Moving-average window in seconds applied before fitting (the paper: 0.1)
        ///
        /// Rounded to the nearest whole number of samples (at least 1); needs a rate. Default: none.
        window: Positive => Window, Samples, FITS;
        /// Sample rate in Hz (default: from the log's time column or metadata)
        rate: Positive => Rate, Samples, ANY;
        /// Coverage (0..1) below which a low-coverage warning is given
        ///
        /// Default per fit kind (full 0.5, diagonal 0.35, offset 0.2). A warning only: the gate
        /// is the tolerance.
        min_coverage: f64 => MinCoverage, Samples, FITS;
        /// Leave outliers out of the fit (default: yes)
        ///
        /// Samples whose calibrated |h| lies farther from the others' than Gaussian noise goes
        /// (about 5-7 standard deviations by the log's length) are left out, with a warning.
        reject_outliers: bool => RejectOutliers, Samples, ANY,
            off "keep-outliers" "Keep every sample in the fit: no outlier rejection";
        /// Leave a sample equal to the one before it out of the fit (default: yes)
        ///
        /// Such repeats come from a log written faster than the sensor updates; they are counted.
        skip_repeats: bool => SkipRepeats, Samples, ANY,
            off "keep-repeats" "Keep in the fit a sample equal to the one before it";
        /// Cross-validate in time order: 5 contiguous blocks, each judged by the others' fit
        ///
        /// 5 more calibrations (ellipsoid method), reported in the summary and the JSON's
        /// `validation`, beside the in-sample figures.
        validate: bool => Validate, Verdict, ELLIPSOID;
        /// Calibrate even when the predicted error is above the tolerance or unknown
        ///
        /// The warning is kept in the JSON.
        force: bool => Force, Verdict, ANY;
        /// Calibrate against the field the magnetometer should have read (wmm)
        ///
        /// The log's attitude turns the World Magnetic Model's field at its GPS position and
        /// date (or location, date) into the body frame; M and b by robust vector regression, so
        /// that a flight with turns or a slow yaw on the ground suffices. The yaw is the GPS's
        /// where the log has one, else the autopilot's estimate (which used this magnetometer:
        /// the output says so).
        reference: ReferenceField => Reference, Reference, REFERENCE;
        /// The quick form: the vehicle held still at this yaw, degrees from true north
        ///
        /// The log's roll and pitch (level without an attitude), the World Magnetic Model at the
        /// log's place (or location); offsets only, as ArduPilot's and PX4's quick calibrations.
        yaw: f64 => Yaw, Reference, REFERENCE;
        /// Network: what it is trained on (magnitude, paper, reprojected)
        ///
        /// magnitude: loss (|y| - B)^2 from a sphere fit; paper: the paper's eq. 3 targets;
        /// reprojected: paper targets re-projected round after round.
        targets: Targets => Targets, Network, NETWORK, default NETWORK_DEFAULT.targets;
        /// Network: epochs per round (extended to make enough gradient steps)
        epochs: usize => Epochs, Network, NETWORK, default NETWORK_DEFAULT.epochs;
        /// Network: hidden neurons dropped on every dropout epoch (the paper: 2); 0 = none
        dropout: usize => Dropout, Network, NETWORK, default NETWORK_DEFAULT.dropout_count;
        /// Network: gradient step rule
        optimizer: Optimizer => Optimizer, Network, NETWORK, default NETWORK_DEFAULT.optimizer;
        /// Network: seed of the split, initial weights, batch order and dropout
        seed: u64 => Seed, Network, NETWORK, default NETWORK_DEFAULT.seed;
        /// Network: samples per gradient step
        batch_size: usize => BatchSize, Network, NETWORK, default NETWORK_DEFAULT.batch_size;
        /// Network: initial step size in normalised units (default: the optimiser's own)
        learning_rate: f64 => LearningRate, Network, NETWORK;
        /// Network: fraction of the samples held out for validation and early stopping
        validation: f64 => Validation, Network, NETWORK, default NETWORK_DEFAULT.validation;
        /// Network: epochs without a better validation loss before a round stops; 0 = never
        patience: usize => Patience, Network, NETWORK, default NETWORK_DEFAULT.patience;
        /// Network: re-projection rounds of targets reprojected
        rounds: usize => Rounds, Network, NETWORK, default NETWORK_DEFAULT.rounds;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_setting_has_its_own_name_and_every_option_its_help() {
        let names: std::collections::BTreeSet<&str> = Setting::ALL.iter().map(|s| s.name()).collect();
        assert_eq!(names.len(), Setting::ALL.len());
        for spec in OPTIONS {
            assert!(!spec.help.is_empty() && !spec.help.ends_with('.'), "{}: {:?}", spec.setting.name(), spec.help);
            assert!(spec.short().len() <= 110, "{}: the short help is a line: {}", spec.setting.name(), spec.short());
        }
    }

    #[test]
    fn set_and_given_agree_for_every_option() {
        let mut r = Request::default();
        for spec in OPTIONS {
            assert!(!r.given(spec.setting));
            let value = match spec.kind {
                Kind::Switch => Value::Bool(true),
                Kind::Choice(names) => Value::Text(names[0].into()),
                Kind::Number | Kind::NumberOr(_) => Value::Number(1.5),
                Kind::Count => Value::Integer(3),
                Kind::Text => Value::Text("1nT".into()),
            };
            assert_eq!(r.set(spec.setting, value), Ok(true), "{}", spec.setting.name());
            assert!(r.given(spec.setting), "{}", spec.setting.name());
        }
        assert_eq!(r.set(Setting::Columns, Value::Text("a,b,c".into())), Ok(false));
    }

    #[test]
    fn a_value_of_the_wrong_kind_or_an_unknown_name_is_invalid_and_says_what_was_expected() {
        let mut r = Request::default();
        assert!(matches!(r.set(Setting::Fit, Value::Integer(1)), Err(Invalid::Type(t)) if t.contains("offset")));
        assert!(matches!(r.set(Setting::Fit, Value::Text("round".into())), Err(Invalid::Value(_))));
        assert!(matches!(r.set(Setting::Epochs, Value::Integer(-1)), Err(Invalid::Value(_))));
        assert_eq!(r.set(Setting::Refine, Value::Bool(false)), Ok(true));
        assert_eq!(r.refine, Some(Refinement::Off));
        r.set(Setting::Tolerance, Value::Number(25.0)).unwrap();
        assert_eq!(r.tolerance, Some(ToleranceText("2.5e1".into())));
    }
}
