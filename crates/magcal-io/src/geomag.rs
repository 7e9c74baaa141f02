//! B from a geomagnetic model for a place (`LAT,LON[,ALT]`) and a date (`YYYY-MM-DD`): the NOAA World Magnetic Model (WMM2025, valid 2025–2029, through the
//! `world_magnetic_model` crate), so that |h_c| is the total field a survey reports and an
//! autopilot's own model expects.

use crate::error::{Error, Result, Setting};
use crate::message;
use world_magnetic_model::GeomagneticField;
use world_magnetic_model::time::{Date, Month};
use world_magnetic_model::uom::si::angle::degree;
use world_magnetic_model::uom::si::f32::{Angle, Length};
use world_magnetic_model::uom::si::length::meter;
use world_magnetic_model::uom::si::magnetic_flux_density::nanotesla;

/// The model's total field at a place and date, and where it came from, in words.
pub struct ModelField {
    /// F, nT.
    pub nanotesla: f64,
    /// "WMM2025 at 48.8566°, 2.3522°, 35 m above the WGS 84 ellipsoid on 2026-12-15: F = 47,912 nT (±…)".
    pub source: String,
}

/// Parses `LAT,LON[,ALT]` (degrees, degrees, metres above the WGS 84 ellipsoid) and
/// `YYYY-MM-DD` (today, UTC, when `None`) and evaluates the model.
pub fn total_field(location: &str, date: Option<&str>) -> Result<ModelField> {
    let (lat, lon, alt) = parse_place(location)?;
    let date = match date {
        Some(text) => parse_date(text)?,
        None => today()?,
    };
    let field = evaluate(location, lat, lon, alt, date)?;
    let (f, sigma) = (field.f().get::<nanotesla>() as f64, field.f_uncertainty().get::<nanotesla>() as f64);
    Ok(ModelField {
        nanotesla: f,
        source: format!(
            "World Magnetic Model 2025 at {lat}°, {lon}°, {alt} m above the WGS 84 ellipsoid on {date}: F = {f:.0} nT (model uncertainty {sigma:.0} nT, 1 sigma)"
        ),
    })
}

/// `LAT,LON[,ALT]` as degrees, degrees and metres (0 when not given).
pub fn parse_place(location: &str) -> Result<(f64, f64, f64)> {
    let parts: Vec<&str> = location.split(',').map(str::trim).collect();
    let bad = |why: String| Error::Setting { setting: Setting::Location, message: message![Setting::Location, why] };
    let number = |s: &str, what: &str| -> Result<f64> {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| bad(format!(" {location}: {what} {s:?} is not a number")))
    };
    match parts.as_slice() {
        [lat, lon] => Ok((number(lat, "latitude")?, number(lon, "longitude")?, 0.0)),
        [lat, lon, alt] => Ok((number(lat, "latitude")?, number(lon, "longitude")?, number(alt, "altitude")?)),
        _ => Err(bad(format!(" {location}: expected LAT,LON or LAT,LON,ALT (degrees, degrees, metres)"))),
    }
}

/// The model at a place (`place` names it in messages) and date.
fn evaluate(place: &str, lat: f64, lon: f64, alt: f64, date: Date) -> Result<GeomagneticField> {
    GeomagneticField::new(
        Length::new::<meter>(alt as f32),
        Angle::new::<degree>(lat as f32),
        Angle::new::<degree>(lon as f32),
        date,
    )
    .map_err(|e| Error::Model {
        message: message![
            Setting::Location,
            format!(" {place} on {date}: the World Magnetic Model cannot be evaluated: {e}")
        ],
    })
}

/// The model's field vector at a place and date, in the local north-east-down frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelVector {
    /// North, east and down components, nT.
    pub ned: [f64; 3],
    /// Declination D, degrees east of true north.
    pub declination: f64,
    /// Inclination I, degrees below the horizontal.
    pub inclination: f64,
    /// Where it came from, in words (model, place, date, F and its 1σ).
    pub source: String,
    /// Said when the date lay outside the models bundled (2020–2029) and the nearest day of
    /// them was taken.
    pub warning: Option<String>,
}

/// The field vector at `lat`, `lon` (degrees), `alt` (metres above the WGS 84 ellipsoid) on
/// the day `days` after 1970-01-01; `place` says where these came from, for the words. A date
/// outside the bundled models is taken at their nearest day, with a warning: the field drifts
/// by about 0.1° and 0.1–0.3 % a year.
pub fn field_vector(lat: f64, lon: f64, alt: f64, days: i64, place: &str) -> Result<ModelVector> {
    let julian = |days: i64| Date::from_julian_day((2_440_588 + days).clamp(0, i32::MAX as i64) as i32);
    let asked = julian(days).map_err(|_| Error::Model {
        message: message![format!("{place}: day {days} after 1970-01-01 is no date the calendar has")],
    })?;
    let (field, date, warning) = match evaluate(place, lat, lon, alt, asked) {
        Ok(f) => (f, asked, None),
        Err(e) => {
            let day = |y, m, d| Date::from_calendar_date(y, m, d).ok();
            let (Some(first), Some(last)) = (day(2020, Month::January, 1), day(2029, Month::December, 31)) else {
                return Err(e);
            };
            let near = asked.clamp(first, last);
            match near == asked {
                true => return Err(e),
                false => (
                    evaluate(place, lat, lon, alt, near)?,
                    near,
                    Some(format!(
                        "the log's date, {asked}, is outside the World Magnetic Models bundled (2020 to 2029): the field \
                         of {near} was taken, which differs from that of {asked} by the field's drift (about 0.1 deg and \
                         0.1 to 0.3% a year)"
                    )),
                ),
            }
        }
    };
    let nt = |b: world_magnetic_model::uom::si::f32::MagneticFluxDensity| b.get::<nanotesla>() as f64;
    let (f, sigma) = (nt(field.f()), nt(field.f_uncertainty()));
    Ok(ModelVector {
        ned: [nt(field.x()), nt(field.y()), nt(field.z())],
        declination: field.declination().get::<degree>() as f64,
        inclination: field.inclination().get::<degree>() as f64,
        source: format!(
            "World Magnetic Model at {lat:.6}°, {lon:.6}°, {alt:.0} m ({place}) on {date}: F = {f:.0} nT (1 sigma {sigma:.0} nT)"
        ),
        warning,
    })
}

/// `YYYY-MM-DD` as days after 1970-01-01.
pub fn days_of(text: &str) -> Result<i64> {
    // The Julian day number of 1970-01-01 is 2,440,588.
    Ok(parse_date(text)?.to_julian_day() as i64 - 2_440_588)
}

fn parse_date(text: &str) -> Result<Date> {
    let bad = |why: String| Error::Setting {
        setting: Setting::Date,
        message: message![Setting::Date, format!(" {text}: {why}")],
    };
    let shape = || bad("expected YYYY-MM-DD".into());
    let parts: Vec<&str> = text.trim().split('-').collect();
    let [y, m, d] = parts.as_slice() else { return Err(shape()) };
    let (y, m, d): (i32, u8, u8) =
        (y.parse().map_err(|_| shape())?, m.parse().map_err(|_| shape())?, d.parse().map_err(|_| shape())?);
    let month = Month::try_from(m).map_err(|_| bad(format!("month {m} is not one of 1 to 12")))?;
    Date::from_calendar_date(y, month, d).map_err(|_| {
        bad(format!(
            "day {d} is not a day of {month} {y} (it has {})",
            world_magnetic_model::time::util::days_in_month(month, y)
        ))
    })
}

fn today() -> Result<Date> {
    let clock = || Error::Model {
        message: message!["the system clock gives no date after 1970: expected one, or a ", Setting::Date, " given"],
    };
    let days =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_err(|_| clock())?.as_secs() / 86_400;
    // The Julian day number of 1970-01-01 is 2,440,588.
    Date::from_julian_day(2_440_588 + days as i32).map_err(|_| clock())
}

/// How far a model's B lies from the field the readings themselves show before it: more than
/// this fraction is said (a sensor's gains stray a few per cent; a wrong place, date or unit
/// moves B by tens).
pub const DISAGREEMENT: f64 = 0.10;

/// The factor beyond which the readings' own field and a model's cannot be the same field in the
/// same units: a magnetometer's gain is off by tens of percent at worst (MEMS parts ±15 %), a unit
/// mistaken by 10 or more (counts for µT, G for µT, nT for µT).
pub const IMPLAUSIBLE: f64 = 2.0;

/// The readings' own field: their ellipsoid's mean radius, B over the cube root of det M.
fn own_field(cal: &magcal_core::Calibration) -> f64 {
    let m = &cal.matrix;
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    cal.field / det.abs().cbrt()
}

/// Why the calibration `cal`, scaled to a model's B, is refused: the readings show a field more
/// than [`IMPLAUSIBLE`] times the model's, or less than its 1/[`IMPLAUSIBLE`], in the units
/// `units` (in words) the log declares. `None` when it is plausible.
pub fn implausible(cal: &magcal_core::Calibration, units: &str) -> Option<String> {
    let own = own_field(cal);
    let ratio = own / cal.field;
    (!(ratio > 1.0 / IMPLAUSIBLE && ratio < IMPLAUSIBLE)).then(|| {
        format!(
            "the readings show a field of {own:.4e} {units}, {ratio:.3} times the model's {:.4e} {units}: no magnetometer's gain \
             is that far off, so the log's units are not {units} (counts need the sensor's scale first; check --units)",
            cal.field
        )
    })
}

/// A warning when the calibration `cal`, scaled to a model's B, had to stretch the readings by
/// more than [`DISAGREEMENT`]: the readings' own field is their ellipsoid's mean radius, B over
/// the cube root of det M.
pub fn disagreement(cal: &magcal_core::Calibration) -> Option<String> {
    let own = own_field(cal);
    let off = own / cal.field - 1.0;
    (off.abs() > DISAGREEMENT).then(|| {
        format!(
            "the model's field B = {:.6e} is {:.0}% from the field the readings show ({:.6e}, their ellipsoid's mean \
             radius): check the location, the date and the log's units",
            cal.field,
            100.0 * off.abs(),
            own
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_gives_a_plausible_field_and_refuses_nonsense() {
        // Paris: about 48,000 nT.
        let paris = total_field("48.8566,2.3522,35", Some("2026-06-01")).unwrap();
        assert!((45_000.0..50_000.0).contains(&paris.nanotesla), "{}", paris.nanotesla);
        assert!(paris.source.contains("2026-06-01") && paris.source.contains("World Magnetic Model"));
        // The south Atlantic anomaly: much weaker.
        let weak = total_field("-25,-45", Some("2026-06-01")).unwrap();
        assert!(weak.nanotesla < 25_000.0, "{}", weak.nanotesla);
        assert!(total_field("91,0", Some("2026-06-01")).is_err());
        assert!(total_field("48.8,2.3", Some("2040-01-01")).is_err());
        assert!(total_field("48.8", None).is_err());
        assert!(total_field("48.8,2.3", Some("2026-13-01")).is_err());
        assert!(total_field("48.8,2.3", None).is_ok());
    }
}
