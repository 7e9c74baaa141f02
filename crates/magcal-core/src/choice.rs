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

/// Which of the many matrices M with |M (h − b)| = B on the ellipsoid to return. They differ
/// only by a rotation of the output frame, so all give the same magnitudes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatrixForm {
    /// Upper-triangular M from the Cholesky factor of the ellipsoid's shape matrix. Keeps the
    /// sensor's x axis and the x-y plane. The default.
    #[default]
    Cholesky,
    /// Symmetric M = B A^½ (the paper's M = S⁻¹R′ with the smallest rotation).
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
}

choice!(Method, "method", { Ellipsoid => "ellipsoid", Network => "network", Truth => "truth" });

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
        round_trip::<MatrixForm>();
        round_trip::<Method>();
        round_trip::<Refinement>();
        round_trip::<Targets>();
        round_trip::<Optimizer>();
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
