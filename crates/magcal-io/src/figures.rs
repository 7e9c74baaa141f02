//! Figures as the front ends show them: in the log's units, tesla with the SI prefix that suits
//! the field, and the core's warnings with those units (the core knows none).

use magcal_core::quality::Warning;

/// How a front end writes a figure of a log: in its units, tesla with the SI prefix that suits
/// the field (a log in T shows 75.33589 nT, not 7.533589e-8 T); no unit word for a log that does
/// not say its units (the first line says so).
pub struct Unit {
    /// Log units per unit shown.
    factor: f64,
    /// The unit shown ("" when unknown).
    name: String,
}

impl Unit {
    /// The display for a log in `units` whose field is about `field` of them.
    pub fn of(units: Option<&str>, field: f64) -> Self {
        match units {
            Some("T") => {
                let prefixes = [(1.0, "T"), (1e-3, "mT"), (1e-6, "µT"), (1e-9, "nT"), (1e-12, "pT")];
                let (factor, name) = prefixes.into_iter().find(|(f, _)| field.abs() >= *f).unwrap_or((1e-12, "pT"));
                Self { factor, name: name.into() }
            }
            Some(u) => Self { factor: 1.0, name: u.into() },
            None => Self { factor: 1.0, name: String::new() },
        }
    }

    /// A figure in the unit shown.
    pub fn scaled(&self, v: f64) -> f64 {
        v / self.factor
    }

    /// A figure as a number in the unit shown, without the unit.
    pub fn number(&self, v: f64) -> String {
        sig(v / self.factor)
    }

    /// A figure with its unit.
    pub fn show(&self, v: f64) -> String {
        if self.name.is_empty() { self.number(v) } else { format!("{} {}", self.number(v), self.name) }
    }

    /// A variance (units squared) with its unit.
    pub fn variance(&self, v: f64) -> String {
        let number = format!("{:.4e}", v / (self.factor * self.factor));
        if self.name.is_empty() { number } else { format!("{number} {}²", self.name) }
    }

    /// " UNIT" after a list of numbers, or nothing.
    pub fn suffix(&self) -> String {
        if self.name.is_empty() { String::new() } else { format!(" {}", self.name) }
    }
}

/// Seven significant digits, in plain notation for ordinary sizes and exponent notation for
/// very small or large ones.
fn sig(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e7).contains(&a) {
        format!("{v:.6e}")
    } else {
        let digits = if a == 0.0 { 0 } else { (6 - a.log10().floor() as i32).max(0) as usize };
        format!("{v:.digits$}")
    }
}

/// A warning in words, its figures in the unit shown (the core's text has none: it does not know
/// the log's units).
pub fn warning(w: &Warning, unit: &Unit) -> String {
    match *w {
        Warning::AboveTolerance { predicted, upper, tolerance, coverage } => format!(
            "predicted error too large: {} RMS over the whole sphere, up to {} (90% bound), above the tolerance of {} \
             (the samples cover {:.0}% of the sphere: rotate the sensor through the orientations not visited, record \
             more samples, or fit fewer parameters)",
            unit.number(predicted),
            unit.number(upper),
            unit.show(tolerance),
            coverage * 100.0
        ),
        ref other => other.to_string(),
    }
}

/// The fraction (0..1) of the sphere of directions that `samples` cover: about `calibration`'s
/// offset, through its matrix; without one, about the centre of a sphere fitted to them.
pub fn coverage(
    samples: &[[f64; 3]],
    calibration: Option<&magcal_core::Calibration>,
) -> Result<f64, magcal_core::Error> {
    let sphere = magcal_core::Options {
        fit: magcal_core::FitKind::Offset.into(),
        min_coverage: Some(0.0),
        ..magcal_core::Options::default()
    };
    let cal = match calibration {
        Some(c) => *c,
        None => magcal_core::calibrate(samples, &sphere)?,
    };
    Ok(cal.assess_samples(samples, None).coverage)
}
