//! A calibration request, resolved once for every front end. The command line, `live` and the
//! Python package each fill a [`Request`] from their own spelling (flags, keyword arguments) and
//! call [`Request::resolve`]: which options belong to which method, the field from a value or
//! from the World Magnetic Model in the log's units, the moving-average window in samples, the
//! tolerance in the log's units, the validation's folds and whether a refusal stands.
//!
//! [`OPTIONS`] lists every option a request takes; each front end's tests check that it offers
//! exactly these.

use magcal_core::network::{NetworkOptions, Optimizer, Targets};
use magcal_core::{FieldReference, FitChoice, MatrixForm, Method, Options, Refinement, Tolerance};

use crate::error::{Error, Message, Part, Result, Setting};
use crate::message;

/// What a user asks for; `None` (or `false`) takes the core's default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Request {
    /// The method (default: the ellipsoid fit).
    pub method: Option<Method>,
    /// Ellipsoid: the kind.
    pub fit: Option<FitChoice>,
    /// Ellipsoid: the form of M.
    pub matrix: Option<MatrixForm>,
    /// Ellipsoid: the maximum-likelihood refinement.
    pub refine: Option<Refinement>,
    /// Ellipsoid: validate in time order ([`FOLDS`] blocks) and by regions of directions.
    pub validate: bool,
    /// The reference field B.
    pub field: Option<FieldReference>,
    /// B from the World Magnetic Model at `LAT,LON[,ALT]` instead of `field`.
    pub location: Option<String>,
    /// The date for `location`, `YYYY-MM-DD` (default today, UTC).
    pub date: Option<String>,
    /// The largest predicted error accepted, as written: `25` (the log's units), `1nT`, `0.5%`.
    pub tolerance: Option<String>,
    /// The moving-average window, seconds.
    pub window: Option<f64>,
    /// The sample rate, Hz (default: the log's).
    pub rate: Option<f64>,
    /// The coverage below which a warning is given.
    pub min_coverage: Option<f64>,
    /// Leave outliers out of the fit (default: yes).
    pub reject_outliers: Option<bool>,
    /// Leave repeated samples out of the fit (default: yes).
    pub skip_repeats: Option<bool>,
    /// Calibrate in spite of a refusal.
    pub force: bool,
    /// Network: what it is trained on.
    pub targets: Option<Targets>,
    /// Network: epochs per round.
    pub epochs: Option<usize>,
    /// Network: hidden neurons dropped per dropout epoch.
    pub dropout: Option<usize>,
    /// Network: the gradient step rule.
    pub optimizer: Option<Optimizer>,
    /// Network: the seed.
    pub seed: Option<u64>,
    /// Network: samples per gradient step.
    pub batch_size: Option<usize>,
    /// Network: the initial step size.
    pub learning_rate: Option<f64>,
    /// Network: the fraction of the samples held out for early stopping.
    pub validation: Option<f64>,
    /// Network: epochs without a better validation loss before a round stops.
    pub patience: Option<usize>,
    /// Network: re-projection rounds.
    pub rounds: Option<usize>,
}

/// Every option of a [`Request`], as the settings that name them, with the log's `units` (the
/// request's companion, read from the log or given).
pub const OPTIONS: [Setting; 26] = [
    Setting::Method,
    Setting::Fit,
    Setting::Matrix,
    Setting::Refine,
    Setting::Validate,
    Setting::Field,
    Setting::Location,
    Setting::Date,
    Setting::Tolerance,
    Setting::Window,
    Setting::Rate,
    Setting::MinCoverage,
    Setting::RejectOutliers,
    Setting::SkipRepeats,
    Setting::Force,
    Setting::Units,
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

/// The options of the ellipsoid fit only ([`OPTIONS`]).
pub const ELLIPSOID_OPTIONS: [Setting; 4] = [Setting::Fit, Setting::Matrix, Setting::Refine, Setting::Validate];

/// The options of the network only ([`OPTIONS`]).
pub const NETWORK_OPTIONS: [Setting; 10] = [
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

/// Blocks of the validation in time order.
pub const FOLDS: usize = 5;

/// The core's settings for one method.
#[derive(Debug, Clone, PartialEq)]
pub enum Settings {
    /// The geometric ellipsoid fit.
    Geometric(Options),
    /// The paper's linear network.
    Network(NetworkOptions),
}

/// A request resolved for one log.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    /// What the core is asked to do.
    pub settings: Settings,
    /// Where B came from, when from the geomagnetic model (its words, for the JSON's
    /// `field_source`).
    pub field_source: Option<String>,
    /// The moving-average window, samples (0: none).
    pub window: usize,
    /// Validation blocks, when asked for.
    pub folds: Option<usize>,
    /// Whether a refusal gives way.
    pub force: bool,
}

/// Why samples without times give no rate, for front ends whose samples never carry them.
pub const NO_RATE: &str = "the samples carry no times";

impl Request {
    /// Whether the option `setting` of one method only was given ([`ELLIPSOID_OPTIONS`],
    /// [`NETWORK_OPTIONS`]); false for the shared ones.
    fn given(&self, setting: Setting) -> bool {
        match setting {
            Setting::Fit => self.fit.is_some(),
            Setting::Matrix => self.matrix.is_some(),
            Setting::Refine => self.refine.is_some(),
            Setting::Validate => self.validate,
            Setting::Targets => self.targets.is_some(),
            Setting::Epochs => self.epochs.is_some(),
            Setting::Dropout => self.dropout.is_some(),
            Setting::Optimizer => self.optimizer.is_some(),
            Setting::Seed => self.seed.is_some(),
            Setting::BatchSize => self.batch_size.is_some(),
            Setting::LearningRate => self.learning_rate.is_some(),
            Setting::Validation => self.validation.is_some(),
            Setting::Patience => self.patience.is_some(),
            Setting::Rounds => self.rounds.is_some(),
            _ => false,
        }
    }

    /// The method asked for, refused where it cannot find a calibration or where an option of
    /// the other method was given.
    fn checked_method(&self) -> Result<Method> {
        let method = self.method.unwrap_or_default();
        let first_given = |list: &[Setting]| list.iter().copied().find(|&s| self.given(s));
        let (foreign, other) = match method {
            Method::Ellipsoid => (first_given(&NETWORK_OPTIONS), Method::Network),
            Method::Network => (first_given(&ELLIPSOID_OPTIONS), Method::Ellipsoid),
            Method::Truth => {
                return Err(Error::Setting {
                    setting: Setting::Method,
                    message: message![
                        Part::Given(Setting::Method, "truth".into()),
                        " is the true calibration of a simulated sensor, not a way to find one: expected ellipsoid or network"
                    ],
                });
            }
            Method::Reference => {
                return Err(Error::Setting {
                    setting: Setting::Method,
                    message: message![
                        Part::Given(Setting::Method, "reference".into()),
                        " is the fit to the field a vehicle's log says it should have read, asked for by the reference \
                         itself (the command line's --reference wmm or --yaw): expected ellipsoid or network"
                    ],
                });
            }
        };
        match foreign {
            Some(setting) => Err(Error::Setting {
                setting,
                message: message![
                    setting,
                    " applies to ",
                    Part::Given(Setting::Method, other.name().into()),
                    " only, not to ",
                    Part::Given(Setting::Method, method.name().into())
                ],
            }),
            None => Ok(method),
        }
    }

    /// The moving-average window in samples: `window` seconds at the given rate, else at the
    /// log's (`log_rate`, asked for only then: the rate, or why the log has none).
    fn window_samples(&self, name: &str, log_rate: impl FnOnce() -> Result<f64, String>) -> Result<usize> {
        let Some(seconds) = self.window else { return Ok(0) };
        let rate = match self.rate {
            Some(rate) => rate,
            None => log_rate().map_err(|why| Error::Setting {
                setting: Setting::Window,
                message: message![
                    format!("{name}: "),
                    Setting::Window,
                    format!(" needs a sample rate, and {why}: give "),
                    Setting::Rate
                ],
            })?,
        };
        magcal_core::filter::window_samples(seconds, rate).map_err(|e| Error::Setting {
            setting: Setting::Window,
            message: message![Setting::Window, format!(" {seconds} s at {rate:.4} Hz: {e}")],
        })
    }

    /// B from the geomagnetic model in the log's `units`, with its source; `None` without a
    /// location.
    fn model_field(&self, name: &str, units: Option<&str>) -> Result<Option<(f64, String)>> {
        let setting = |setting, message: Message| Error::Setting { setting, message };
        let Some(location) = &self.location else {
            return match self.date {
                Some(_) => Err(setting(
                    Setting::Date,
                    message![
                        Setting::Date,
                        " is the date for ",
                        Setting::Location,
                        ": give ",
                        Setting::Location,
                        " too"
                    ],
                )),
                None => Ok(None),
            };
        };
        if self.field.is_some() {
            return Err(setting(
                Setting::Field,
                message![Setting::Field, " and ", Setting::Location, " both give B: expected one of them"],
            ));
        }
        let m = crate::geomag::total_field(location, self.date.as_deref())?;
        let tesla = units.and_then(magcal_core::choice::tesla_per).ok_or_else(|| {
            setting(
                Setting::Units,
                message![
                    format!("{name}: "),
                    Setting::Location,
                    format!(
                        " gives B in nT, but the log's units ({}) are not a field unit: give ",
                        units.unwrap_or("not declared")
                    ),
                    Setting::Units
                ],
            )
        })?;
        Ok(Some((m.nanotesla * 1e-9 / tesla, m.source)))
    }

    /// The request resolved for a log called `name` (for messages) in `units`, whose sample
    /// rate `log_rate` gives, or why the log has none (asked for only when the window needs
    /// it; the reason ends "… needs a sample rate, and {reason}: give rate").
    pub fn resolve(
        &self,
        name: &str,
        units: Option<&str>,
        log_rate: impl FnOnce() -> Result<f64, String>,
    ) -> Result<Resolved> {
        let method = self.checked_method()?;
        let window = self.window_samples(name, log_rate)?;
        let model = self.model_field(name, units)?;
        let tolerance = match &self.tolerance {
            Some(t) => Tolerance::parse(t, units).map_err(|e| Error::Setting {
                setting: Setting::Tolerance,
                message: message![Part::Given(Setting::Tolerance, t.clone()), format!(": {e}")],
            })?,
            None => Options::DEFAULT.tolerance,
        };
        let field = model.as_ref().map(|m| FieldReference::Value(m.0)).or(self.field);
        let settings = match method {
            Method::Network => {
                let d = NetworkOptions::DEFAULT;
                Settings::Network(NetworkOptions {
                    targets: self.targets.unwrap_or(d.targets),
                    optimizer: self.optimizer.unwrap_or(d.optimizer),
                    epochs: self.epochs.unwrap_or(d.epochs),
                    batch_size: self.batch_size.unwrap_or(d.batch_size),
                    learning_rate: self.learning_rate.or(d.learning_rate),
                    dropout_count: self.dropout.unwrap_or(d.dropout_count),
                    validation: self.validation.unwrap_or(d.validation),
                    patience: self.patience.unwrap_or(d.patience),
                    rounds: self.rounds.unwrap_or(d.rounds),
                    field: field.unwrap_or(d.field),
                    window,
                    seed: self.seed.unwrap_or(d.seed),
                    reject_outliers: self.reject_outliers.unwrap_or(d.reject_outliers),
                    skip_repeats: self.skip_repeats.unwrap_or(d.skip_repeats),
                    min_coverage: self.min_coverage.or(d.min_coverage),
                    tolerance,
                    ..d
                })
            }
            _ => {
                let d = Options::DEFAULT;
                Settings::Geometric(Options {
                    fit: self.fit.unwrap_or(d.fit),
                    matrix: self.matrix.unwrap_or(d.matrix),
                    field: field.unwrap_or(d.field),
                    window,
                    skip_repeats: self.skip_repeats.unwrap_or(d.skip_repeats),
                    min_coverage: self.min_coverage.or(d.min_coverage),
                    tolerance,
                    reject_outliers: self.reject_outliers.unwrap_or(d.reject_outliers),
                    refine: self.refine.unwrap_or(d.refine),
                })
            }
        };
        Ok(Resolved {
            settings,
            field_source: model.map(|m| m.1),
            window,
            folds: self.validate.then_some(FOLDS),
            force: self.force,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_method_only_option_is_one_of_the_requests_and_given_when_set() {
        assert!(ELLIPSOID_OPTIONS.iter().chain(&NETWORK_OPTIONS).all(|s| OPTIONS.contains(s)));
        let none = Request::default();
        assert!(ELLIPSOID_OPTIONS.iter().chain(&NETWORK_OPTIONS).all(|&s| !none.given(s)));
        let all = Request {
            fit: Some(FitChoice::Auto),
            matrix: Some(MatrixForm::Symmetric),
            refine: Some(Refinement::Auto),
            validate: true,
            targets: Some(Targets::Magnitude),
            epochs: Some(1),
            dropout: Some(0),
            optimizer: Some(Optimizer::Adam),
            seed: Some(1),
            batch_size: Some(1),
            learning_rate: Some(0.1),
            validation: Some(0.1),
            patience: Some(1),
            rounds: Some(1),
            ..Request::default()
        };
        assert!(ELLIPSOID_OPTIONS.iter().chain(&NETWORK_OPTIONS).all(|&s| all.given(s)));
    }

    #[test]
    fn defaults_are_the_cores() {
        let r = Request::default().resolve("log", None, || Err(NO_RATE.into())).unwrap();
        assert_eq!(r.settings, Settings::Geometric(Options::DEFAULT));
        assert_eq!((r.window, r.folds, r.force, r.field_source), (0, None, false, None));
    }

    #[test]
    fn an_option_of_the_other_method_is_refused_naming_both() {
        let r = Request { method: Some(Method::Network), fit: Some(FitChoice::Auto), ..Request::default() };
        let e = r.resolve("log", None, || Err(NO_RATE.into())).unwrap_err();
        assert_eq!(e.to_string(), "fit applies to method ellipsoid only, not to method network");
        let r = Request { epochs: Some(3), ..Request::default() };
        assert!(
            r.resolve("log", None, || Err(NO_RATE.into()))
                .unwrap_err()
                .to_string()
                .starts_with("epochs applies to method network")
        );
    }

    #[test]
    fn the_window_is_in_samples_at_the_rate_given_or_the_logs() {
        let r = Request { window: Some(0.1), ..Request::default() };
        assert_eq!(r.resolve("log", None, || Ok(50.0)).unwrap().window, 5);
        let given = Request { rate: Some(100.0), ..r.clone() };
        assert_eq!(given.resolve("log", None, || panic!("the given rate is used")).unwrap().window, 10);
        assert!(
            r.resolve("log", None, || Err(NO_RATE.into()))
                .unwrap_err()
                .to_string()
                .contains("window needs a sample rate")
        );
    }

    #[test]
    fn the_field_comes_from_the_model_in_the_logs_units() {
        let r =
            Request { location: Some("48.8566,2.3522".into()), date: Some("2026-06-01".into()), ..Request::default() };
        let resolved = r.resolve("log", Some("uT"), || Err(NO_RATE.into())).unwrap();
        let Settings::Geometric(o) = resolved.settings else { panic!("geometric") };
        let FieldReference::Value(b) = o.field else { panic!("a value") };
        assert!((45.0..50.0).contains(&b), "{b} uT");
        assert!(resolved.field_source.unwrap().contains("World Magnetic Model"));
        assert!(r.resolve("log", None, || Err(NO_RATE.into())).unwrap_err().to_string().contains("not a field unit"));
        let both = Request { field: Some(FieldReference::Value(1.0)), ..r };
        assert!(both.resolve("log", Some("uT"), || Err(NO_RATE.into())).is_err());
    }

    #[test]
    fn validation_has_its_folds_and_a_bad_tolerance_names_itself() {
        let r = Request { validate: true, ..Request::default() };
        assert_eq!(r.resolve("log", None, || Err(NO_RATE.into())).unwrap().folds, Some(FOLDS));
        let bad = Request { tolerance: Some("lots".into()), ..Request::default() };
        assert!(
            bad.resolve("log", None, || Err(NO_RATE.into())).unwrap_err().to_string().starts_with("tolerance lots: ")
        );
    }
}
