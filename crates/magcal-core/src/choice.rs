//! The choices a front end offers by name: the JSON, the command line and Python spell them the
//! same way, and only here.
//!
//! Every option enum implements [`Choice`]: its option's name, every value ([`Choice::ALL`]),
//! each value's name, and parsing ([`core::str::FromStr`], with [`UnknownName`] naming the
//! choices). The enums whose home is elsewhere ([`crate::refine::Refinement`],
//! [`crate::network::Targets`], [`crate::network::Optimizer`]) implement it with the same
//! macro. The defaults live in the option structs ([`crate::fit::Options`],
//! [`crate::network::NetworkOptions`]), nowhere else.

use core::fmt;
use core::str::FromStr;

/// A value of an option that a front end names: `fit=full`, `--matrix symmetric`.
pub trait Choice: Copy + PartialEq + FromStr<Err = UnknownName> + 'static {
    /// The option's name as the front ends spell it (`fit`, `matrix`, …).
    const OPTION: &'static str;
    /// Every value, in the order help texts list them.
    const ALL: &'static [Self];
    /// Every value's name, in the order of [`ALL`](Self::ALL).
    const NAMES: &'static [&'static str];
    /// This value's name.
    fn name(self) -> &'static str;
}

/// A name that is none of an option's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownName {
    /// The option's name.
    pub option: &'static str,
    /// The names it takes.
    pub names: &'static [&'static str],
}

impl fmt::Display for UnknownName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown {}: expected one of {}", self.option, NameList(self.names))
    }
}

/// Names joined by commas.
pub(crate) struct NameList(pub &'static [&'static str]);

impl fmt::Display for NameList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, name) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

impl core::error::Error for UnknownName {}

/// Implements [`Choice`], `FromStr`, `Display` and an inherent `const fn name` for a field-less
/// enum, from one table of its values and their names.
macro_rules! choice {
    ($ty:ident, $option:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// The name used in the JSON, on the command line and in Python.
            pub const fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }
        impl $crate::choice::Choice for $ty {
            const OPTION: &'static str = $option;
            const ALL: &'static [Self] = &[$($ty::$variant),+];
            const NAMES: &'static [&'static str] = &[$($name),+];
            fn name(self) -> &'static str {
                $ty::name(self)
            }
        }
        impl core::str::FromStr for $ty {
            type Err = $crate::choice::UnknownName;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                <$ty as $crate::choice::Choice>::ALL.iter().copied().find(|v| v.name() == s).ok_or(
                    $crate::choice::UnknownName {
                        option: $option,
                        names: <$ty as $crate::choice::Choice>::NAMES,
                    },
                )
            }
        }
        impl core::fmt::Display for $ty {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}
pub(crate) use choice;

/// Which ellipsoids the fit may return.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum FitKind {
    /// A sphere: offset and one gain (hard iron only). 4 unknowns.
    Offset,
    /// An axis-aligned ellipsoid: offset and three gains. 6 unknowns.
    Diagonal,
    /// A general ellipsoid: offset, gains and non-orthogonality (hard and soft iron). 9 unknowns.
    #[default]
    Full,
}

choice!(FitKind, "fit", { Offset => "offset", Diagonal => "diagonal", Full => "full" });

impl FitKind {
    /// Number of unknowns of the ellipsoid (its quadric up to scale).
    pub const fn unknowns(self) -> usize {
        match self {
            FitKind::Offset => 4,
            FitKind::Diagonal => 6,
            FitKind::Full => 9,
        }
    }
}

/// Which ellipsoid kind a calibration fits: one kind, or the best the data supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum FitChoice {
    /// Every kind is fitted and the one with the smallest predicted error over the whole sphere
    /// (statistical error and lack of fit, see `fit`) is kept. The default.
    #[default]
    Auto,
    /// [`FitKind::Offset`].
    Offset,
    /// [`FitKind::Diagonal`].
    Diagonal,
    /// [`FitKind::Full`].
    Full,
}

choice!(FitChoice, "fit", { Auto => "auto", Offset => "offset", Diagonal => "diagonal", Full => "full" });

impl FitChoice {
    /// The kind asked for; `None` for `auto`.
    pub const fn kind(self) -> Option<FitKind> {
        match self {
            FitChoice::Auto => None,
            FitChoice::Offset => Some(FitKind::Offset),
            FitChoice::Diagonal => Some(FitKind::Diagonal),
            FitChoice::Full => Some(FitKind::Full),
        }
    }
}

impl From<FitKind> for FitChoice {
    fn from(kind: FitKind) -> Self {
        match kind {
            FitKind::Offset => FitChoice::Offset,
            FitKind::Diagonal => FitChoice::Diagonal,
            FitKind::Full => FitChoice::Full,
        }
    }
}

/// The predicted error over the whole sphere a calibration may have and still be accepted.
///
/// Parsed by [`Tolerance::parse`] from a number in the log's units (`25`), a number with a unit
/// (`1nT`, `0.5uT`, `2mG`: converted to the log's units, which must then be known) or a
/// fraction of B (`0.5%`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tolerance {
    /// In the units of the samples.
    Absolute(f64),
    /// A fraction of B (0.005 = 0.5 %).
    Relative(f64),
}

impl Tolerance {
    /// The default, 2 % of B, judged against the predicted error's 90 % upper bound
    /// (`Uncertainty::upper`). For heading use, an error of e in |h| goes with errors of the same
    /// order across the field, so a heading error of about e/B_h radians (B_h = B cos I, the
    /// horizontal field): 1.1°/cos I, 2.3° at an inclination of 60°, what a compass that is
    /// trusted to a degree or two needs. A careful whole-sphere hand rotation of a MEMS part
    /// reaches it (tests/holdout.rs); a survey's nanotesla needs `--tolerance 1nT`. ArduPilot
    /// accepts an in-sample fit residual of up to 16 mG (COMPASS_CAL_FIT, about 3 % of a 500 mG
    /// field), PX4 any fit that converges; neither says what happens where the samples did not go.
    pub const DEFAULT: Self = Tolerance::Relative(0.02);

    /// The tolerance in sample units for a field of magnitude `field`.
    pub fn of(self, field: f64) -> f64 {
        match self {
            Tolerance::Absolute(t) => t,
            Tolerance::Relative(f) => f * field,
        }
    }

    /// Parses `25`, `1nT`, `0.5uT`, `2mG` or `0.5%`; a unit needs the log's `units` (T, mT, uT,
    /// nT, G, mG) to convert to. The value must be finite and > 0.
    pub fn parse(text: &str, units: Option<&str>) -> Result<Self, InvalidTolerance> {
        let bad = |expected| InvalidTolerance { expected };
        let text = text.trim();
        let split = text
            .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-')))
            .unwrap_or(text.len());
        let (number, unit) = text.split_at(split);
        let value: f64 = number
            .parse()
            .map_err(|_| bad("a number, a number with a unit (1nT, 0.5uT) or a percentage of B (0.5%)"))?;
        if !(value.is_finite() && value > 0.0) {
            return Err(bad("a tolerance > 0"));
        }
        match unit.trim() {
            "" => Ok(Tolerance::Absolute(value)),
            "%" => Ok(Tolerance::Relative(value / 100.0)),
            unit => {
                let given = decade(unit).ok_or(bad("a unit among T, mT, uT, nT, G, mG, or %"))?;
                let log = units.and_then(decade).ok_or(bad(
                    "a tolerance without a unit, or relative (0.5%): the log's units are not a known field unit",
                ))?;
                // Powers of ten, so that 0.5uT in nT is 500 exactly.
                let exponent = given - log;
                Ok(Tolerance::Absolute(if exponent >= 0 { value * pow10(exponent) } else { value / pow10(-exponent) }))
            }
        }
    }
}

/// A tolerance that [`Tolerance::parse`] cannot read: what it expected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidTolerance {
    /// What a tolerance must be.
    pub expected: &'static str,
}

impl fmt::Display for InvalidTolerance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid tolerance: expected {}", self.expected)
    }
}

impl core::error::Error for InvalidTolerance {}

impl Default for Tolerance {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl fmt::Display for Tolerance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Tolerance::Absolute(t) => write!(f, "{t}"),
            Tolerance::Relative(r) => write!(f, "{}%", r * 100.0),
        }
    }
}

/// Tesla per unit of the field units a log may declare (T, mT, uT or µT, nT, G, mG); `None` for
/// others (counts, unknown).
pub fn tesla_per(units: &str) -> Option<f64> {
    decade(units).map(|d| if d >= 0 { pow10(d) } else { 1.0 / pow10(-d) })
}

/// 10ᵉ for e ≥ 0, exact while it fits in the mantissa.
fn pow10(e: i32) -> f64 {
    (0..e).fold(1.0, |x, _| x * 10.0)
}

/// The unit as a power of ten of a tesla.
fn decade(units: &str) -> Option<i32> {
    Some(match units {
        "T" => 0,
        "mT" => -3,
        "uT" | "µT" => -6,
        "nT" => -9,
        "G" => -4,
        "mG" => -7,
        _ => return None,
    })
}

/// Which of the many matrices M with |M (h − b)| = B on the ellipsoid to return. They differ
/// only by a rotation of the output frame, so all give the same magnitudes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatrixForm {
    /// Upper-triangular M from the Cholesky factor of the ellipsoid's shape matrix. Keeps the
    /// sensor's x axis and the x-y plane, but turns the other axes by the soft iron's skew (2.5°
    /// on the shipped sample): the same |h_c|, fine for a scalar survey, not for a heading.
    Cholesky,
    /// Symmetric M = B A^½ (the paper's M = S⁻¹R′ with the smallest rotation): the calibrated
    /// vectors stay in the sensor's frame, as ArduPilot, PX4, MATLAB's `magcal` and Fusion
    /// expect. The default.
    #[default]
    Symmetric,
}

choice!(MatrixForm, "matrix", { Cholesky => "cholesky", Symmetric => "symmetric" });

/// How a calibration was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum Method {
    /// The geometric approach: algebraic ellipsoid fit, M and b from the ellipsoid.
    #[default]
    Ellipsoid,
    /// The paper's "AI" approach: a 3 → 3 → 3 → 3 linear network trained by gradient descent
    /// (see `network`).
    Network,
    /// The true calibration of a simulated sensor.
    Truth,
    /// A vector regression on the field each reading should have read (see `reference`): a
    /// vehicle's attitude and a geomagnetic model.
    Reference,
}

choice!(Method, "method", { Ellipsoid => "ellipsoid", Network => "network", Truth => "truth", Reference => "reference" });

/// The radius B of the sphere the calibration maps onto.
///
/// Parsed from `"mean-radius"`, `"median"` or a number (a field in sample units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FieldReference {
    /// The fitted ellipsoid's geometric-mean radius: keeps the sensor's own average gain
    /// (det M = 1). The default.
    #[default]
    MeanRadius,
    /// The median of the raw norms |h_r| (the paper's choice). Right only when the offset is
    /// small next to the field; a warning says when it is not. Needs `alloc`.
    Median,
    /// A value the user knows (a scalar magnetometer, a geomagnetic model), in sample units.
    Value(f64),
}

impl FieldReference {
    /// The name used in the JSON: `mean-radius`, `median` or `given`.
    pub const fn name(self) -> &'static str {
        match self {
            FieldReference::MeanRadius => "mean-radius",
            FieldReference::Median => "median",
            FieldReference::Value(_) => "given",
        }
    }
}

impl FromStr for FieldReference {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        match s {
            "mean-radius" => Ok(FieldReference::MeanRadius),
            "median" => Ok(FieldReference::Median),
            _ => s
                .parse::<f64>()
                .map(FieldReference::Value)
                .map_err(|_| UnknownName { option: "field", names: &["mean-radius", "median", "a number"] }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::{Optimizer, Targets};
    use crate::refine::Refinement;

    fn round_trip<T: Choice + fmt::Debug>() {
        assert_eq!(T::ALL.len(), T::NAMES.len());
        for (&v, &name) in T::ALL.iter().zip(T::NAMES) {
            assert_eq!(v.name(), name);
            assert_eq!(name.parse::<T>(), Ok(v));
        }
        let e = "nonsense".parse::<T>().unwrap_err();
        assert_eq!(e.option, T::OPTION);
        assert_eq!(e.names, T::NAMES);
    }

    #[test]
    fn every_choice_parses_its_own_names_and_refuses_others() {
        round_trip::<FitKind>();
        round_trip::<FitChoice>();
        round_trip::<MatrixForm>();
        round_trip::<Method>();
        round_trip::<Refinement>();
        round_trip::<Targets>();
        round_trip::<Optimizer>();
    }

    #[test]
    fn tolerance_parses_numbers_units_and_percentages() {
        assert_eq!(Tolerance::parse("25", None), Ok(Tolerance::Absolute(25.0)));
        assert_eq!(Tolerance::parse("0.5%", None), Ok(Tolerance::Relative(0.005)));
        assert_eq!(Tolerance::parse("1nT", Some("uT")), Ok(Tolerance::Absolute(1e-3)));
        assert_eq!(Tolerance::parse("0.5uT", Some("nT")), Ok(Tolerance::Absolute(500.0)));
        assert_eq!(Tolerance::parse("2 mG", Some("G")), Ok(Tolerance::Absolute(0.002)));
        assert!(Tolerance::parse("1nT", None).is_err());
        assert!(Tolerance::parse("1nT", Some("counts")).is_err());
        assert!(Tolerance::parse("0", None).is_err());
        assert!(Tolerance::parse("-1%", None).is_err());
        assert!(Tolerance::parse("inf", None).is_err());
        assert!(Tolerance::parse("1 parsec", Some("nT")).is_err());
        assert_eq!(Tolerance::Relative(0.005).of(48.0), 0.24);
    }

    #[test]
    fn field_reference_parses_names_and_numbers() {
        assert_eq!("median".parse(), Ok(FieldReference::Median));
        assert_eq!("mean-radius".parse(), Ok(FieldReference::MeanRadius));
        assert_eq!("48.5".parse(), Ok(FieldReference::Value(48.5)));
        let e = "big".parse::<FieldReference>().unwrap_err();
        extern crate std;
        assert_eq!(std::format!("{e}"), "unknown field: expected one of mean-radius, median, a number");
    }
}
