//! A calibration request, resolved once for every front end. The command line, `live` and the
//! Python package each fill a [`Request`] from their own spelling (flags, keyword arguments) and
//! call [`Request::resolve`]: which options belong to which method, the field from a value or
//! from the World Magnetic Model in the log's units, the moving-average window in samples, the
//! tolerance in the log's units, the validation's folds and whether a refusal stands.
//!
//! The options themselves, and the request's fields, are defined once in [`crate::options`];
//! each front end's tests check that it offers exactly these.

use magcal_core::network::NetworkOptions;
use magcal_core::{FieldReference, FitChoice, Method, Options, Tolerance};

use crate::error::{Error, Message, Part, Result, Setting};
use crate::message;
pub use crate::options::{OPTIONS, Positive, ReferenceField, Request, Spec, ToleranceText};

/// Blocks of the validation in time order.
pub const FOLDS: usize = 5;

/// The core's settings for one method.
#[derive(Debug, Clone, PartialEq)]
pub enum Settings {
    /// The geometric ellipsoid fit.
    Geometric(Options),
    /// The paper's linear network.
    Network(NetworkOptions),
    /// The fit to the field a vehicle log says it should have read.
    Reference(ReferenceSettings),
}

/// What the fit to a reference field is asked for.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReferenceSettings {
    /// The kind (auto, offset, diagonal, full).
    pub fit: FitChoice,
    /// The largest predicted error accepted.
    pub tolerance: Tolerance,
    /// `LAT,LON[,ALT]` instead of the log's GPS position.
    pub location: Option<String>,
    /// `YYYY-MM-DD` instead of the log's GPS date.
    pub date: Option<String>,
    /// The yaw the vehicle was held at (the quick form), degrees from true north.
    pub yaw: Option<f64>,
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

/// The options that apply to `method` only of the two fits to samples (the ellipsoid's, the
/// network's), in [`OPTIONS`] order.
pub fn only_for(method: Method) -> impl Iterator<Item = Setting> {
    OPTIONS.iter().filter(move |s| s.applies.to(method) && !s.applies.to(other_fit(method))).map(|s| s.setting)
}

/// The other of the two fits to samples.
fn other_fit(method: Method) -> Method {
    match method {
        Method::Network => Method::Ellipsoid,
        _ => Method::Network,
    }
}

impl Request {
    /// Whether the request is for the fit to a reference field (`reference` or `yaw` given).
    pub fn against_reference(&self) -> bool {
        self.reference.is_some() || self.yaw.is_some()
    }

    /// The method asked for, refused where it cannot find a calibration or where an option that
    /// does not apply to it was given.
    fn checked_method(&self, name: &str) -> Result<Method> {
        if self.against_reference() {
            let expected: Vec<Part> = OPTIONS
                .iter()
                .filter(|s| s.applies.reference && !matches!(s.setting, Setting::Reference | Setting::Yaw))
                .enumerate()
                .flat_map(|(i, s)| [Part::from(if i == 0 { "" } else { ", " }), Part::Setting(s.setting)])
                .collect();
            if let Some(spec) = OPTIONS.iter().find(|s| !s.applies.reference && self.given(s.setting)) {
                let mut parts = vec![
                    Part::from(format!("{name}: ")),
                    Part::Setting(spec.setting),
                    Part::from(" does not apply to a calibration against a reference ("),
                    Part::Setting(Setting::Reference),
                    Part::from(", "),
                    Part::Setting(Setting::Yaw),
                    Part::from("): expected "),
                ];
                parts.extend(expected);
                return Err(Error::Setting { setting: spec.setting, message: Message(parts) });
            }
            return Ok(Method::Reference);
        }
        let method = self.method.unwrap_or_default();
        match method {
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
                        " is the fit to the field a vehicle's log says it should have read, asked for by ",
                        Setting::Reference,
                        " or ",
                        Setting::Yaw,
                        ": expected ellipsoid or network"
                    ],
                });
            }
            Method::Ellipsoid | Method::Network => {}
        }
        let other = other_fit(method);
        match only_for(other).find(|&s| self.given(s)) {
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
        let Some(Positive(seconds)) = self.window else { return Ok(0) };
        let rate = match self.rate {
            Some(Positive(rate)) => rate,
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
        let tesla = units.and_then(magcal_core::tesla_per).ok_or_else(|| {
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
        let method = self.checked_method(name)?;
        let tolerance = match &self.tolerance {
            Some(ToleranceText(t)) => Tolerance::parse(t, units).map_err(|e| Error::Setting {
                setting: Setting::Tolerance,
                message: message![Part::Given(Setting::Tolerance, t.clone()), format!(": {e}")],
            })?,
            None => Options::DEFAULT.tolerance,
        };
        let force = self.force.unwrap_or(false);
        if method == Method::Reference {
            let reference = ReferenceSettings {
                fit: self.fit.unwrap_or_default(),
                tolerance,
                location: self.location.clone(),
                date: self.date.clone(),
                yaw: self.yaw,
            };
            return Ok(Resolved {
                settings: Settings::Reference(reference),
                field_source: None,
                window: 0,
                folds: None,
                force,
            });
        }
        let window = self.window_samples(name, log_rate)?;
        let model = self.model_field(name, units)?;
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
            folds: self.validate.unwrap_or(false).then_some(FOLDS),
            force,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_method_only_option_is_refused_with_the_other_method() {
        let ellipsoid: Vec<Setting> = only_for(Method::Ellipsoid).collect();
        let network: Vec<Setting> = only_for(Method::Network).collect();
        assert_eq!(ellipsoid, [Setting::Fit, Setting::Matrix, Setting::Refine, Setting::Validate]);
        assert_eq!(network.len(), 10);
        for (method, foreign) in [(Method::Network, &ellipsoid), (Method::Ellipsoid, &network)] {
            for &setting in foreign.iter() {
                let mut r = Request { method: Some(method), ..Request::default() };
                let spec = crate::options::spec(setting).unwrap();
                let value = match spec.kind {
                    crate::options::Kind::Switch => crate::options::Value::Bool(true),
                    crate::options::Kind::Choice(n) => crate::options::Value::Text(n[0].into()),
                    _ => crate::options::Value::Integer(1),
                };
                r.set(setting, value).unwrap();
                let e = r.resolve("log", None, || Err(NO_RATE.into())).unwrap_err();
                assert!(e.to_string().starts_with(&format!("{} applies to method", setting.name())), "{e}");
            }
        }
    }

    #[test]
    fn an_option_that_does_not_apply_to_a_reference_fit_is_refused_naming_those_that_do() {
        let r = Request {
            reference: Some(ReferenceField::Wmm),
            matrix: Some(magcal_core::MatrixForm::Symmetric),
            ..Request::default()
        };
        let e = r.resolve("log", Some("G"), || Err(NO_RATE.into())).unwrap_err();
        assert_eq!(
            e.to_string(),
            "log: matrix does not apply to a calibration against a reference (reference, yaw): expected fit, \
             location, date, tolerance, rate, reject_outliers, skip_repeats, force"
        );
        let ok = Request { yaw: Some(10.0), fit: Some(FitChoice::Offset), ..Request::default() };
        let resolved = ok.resolve("log", Some("G"), || Err(NO_RATE.into())).unwrap();
        assert!(matches!(resolved.settings, Settings::Reference(ReferenceSettings { yaw: Some(10.0), .. })));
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
        let r = Request { window: Some(Positive(0.1)), ..Request::default() };
        assert_eq!(r.resolve("log", None, || Ok(50.0)).unwrap().window, 5);
        let given = Request { rate: Some(Positive(100.0)), ..r.clone() };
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
        let r = Request { validate: Some(true), ..Request::default() };
        assert_eq!(r.resolve("log", None, || Err(NO_RATE.into())).unwrap().folds, Some(FOLDS));
        let bad = Request { tolerance: Some(ToleranceText("lots".into())), ..Request::default() };
        assert!(
            bad.resolve("log", None, || Err(NO_RATE.into())).unwrap_err().to_string().starts_with("tolerance lots: ")
        );
    }
}
