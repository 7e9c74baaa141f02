//! The calibration against a reference field on simulated flights (`simulation::fly`): a slow
//! ground yaw and banked turns, a drone's hard and soft iron, an attitude with a wandering
//! error. The fit must recover M and b within their predicted uncertainty, and its predicted
//! error over the whole sphere must bracket the true one as the trust study's does
//! (tests/uncertainty.rs).

use magcal_core::quality::Warning;
use magcal_core::reference::{ReferenceFit, fit_reference};
use magcal_core::simulation::{Flight, FlightLog, fly};
use magcal_core::{Calibration, FitChoice, FitKind};
use magcal_testsuite::trust::true_error;

/// The field near Zurich (north, east, down; nT): 48,000 nT inclined 63° down.
const FIELD: [f64; 3] = [21_600.0, 560.0, 42_900.0];

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn fitted(flight: &Flight) -> (FlightLog, ReferenceFit) {
    let log = fly(flight).unwrap();
    let fit = fit_reference(&log.samples, &log.expected, FitChoice::Auto, 0.02 * norm(FIELD)).unwrap();
    (log, fit)
}

/// The true RMS over the whole sphere of the calibrated direction's error, radians.
fn true_direction_error(cal: &Calibration, flight: &Flight) -> f64 {
    let b = norm(FIELD);
    let dirs = magcal_core::simulation::fibonacci_directions(5_000);
    let sum: f64 = dirs
        .iter()
        .map(|d| {
            let h = cal.apply(flight.sensor.read(d.map(|c| c * b)));
            let cos = (h[0] * d[0] + h[1] * d[1] + h[2] * d[2]) / norm(h);
            let angle = cos.clamp(-1.0, 1.0).acos();
            angle * angle
        })
        .sum();
    (sum / dirs.len() as f64).sqrt()
}

#[test]
fn a_flight_recovers_m_and_b_within_their_predicted_uncertainty() {
    let (mut z2, mut count) = (0.0, 0);
    let mut ratios = Vec::new();
    let mut direction_ratios = Vec::new();
    let mut under = 0;
    let seeds = 1..=24u64;
    for seed in seeds.clone() {
        let flight = Flight::drone(FIELD, seed);
        let (log, fit) = fitted(&flight);
        let cal = fit.calibration;
        assert_eq!(cal.fit, FitKind::Full, "seed {seed}: the turns determine the full fit");
        let q = cal.quality.unwrap();
        let u = q.uncertainty.unwrap();
        assert!(u.trusted(), "seed {seed}: {:?}", u.doubt);
        for k in 0..3 {
            let z = (cal.offset[k] - log.truth.offset[k]) / u.offset[k];
            z2 += z * z;
            count += 1;
        }
        let (truth, _) = true_error(&cal, &flight.sensor, norm(FIELD));
        let direction = true_direction_error(&cal, &flight);
        eprintln!(
            "seed {seed}: |h| predicted {:.2} nT (90% {:.2}), true {truth:.2}; direction predicted {:.3}°, true {:.3}°; \
             b error {:?} nT, 1σ {:?}",
            u.rms,
            u.upper,
            fit.direction.to_degrees(),
            direction.to_degrees(),
            core::array::from_fn::<f64, 3, _>(|k| cal.offset[k] - log.truth.offset[k]),
            u.offset
        );
        ratios.push(u.rms / truth);
        direction_ratios.push(fit.direction / direction);
        if truth > 3.0 * u.rms {
            under += 1;
        }
        // The figures judged by acceptance are the regression's, not a coverage rule's.
        assert!(!q.warnings.iter().any(|w| matches!(w, Warning::LowCoverage { .. })), "{:?}", q.warnings);
    }
    let rms_z = (z2 / count as f64).sqrt();
    assert!((0.5..=2.0).contains(&rms_z), "offset errors over their predicted 1σ: RMS {rms_z}");
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (m, d) = (median(&mut ratios), median(&mut direction_ratios));
    eprintln!("median predicted/true: |h| {m:.2}, direction {d:.2}; offsets' RMS z {rms_z:.2}; {under} under 3×");
    assert!((0.7..=1.5).contains(&m), "median predicted/true of |h| {m}");
    assert!((0.7..=1.5).contains(&d), "median predicted/true of the direction {d}");
    assert!((under as f64) < 0.05 * seeds.count() as f64, "{under} under-predicted 3×");
}

/// A slow level yaw alone: the vertical gain and the vertical offset are one there, and the full
/// fit's predicted error says so (refused, far above the tolerance). (Offsets only, asked for,
/// are not checked here: over one minute of yaw the attitude's error, correlated over 5 s, is
/// longer than the batches the uncertainty is inflated by, and their predicted 1σ comes out
/// about four times too small: docs/vehicle.md.)
#[test]
fn a_ground_yaw_alone_is_refused_for_a_full_fit() {
    let (_, fit) = fitted(&Flight { turns: 0, ..Flight::drone(FIELD, 3) });
    assert_eq!(fit.calibration.fit, FitKind::Full);
    let q = fit.calibration.quality.unwrap();
    assert!(matches!(q.warnings.refusal(), Some(Warning::AboveTolerance { .. })), "{:?}", q.warnings);
}

#[test]
fn spikes_weigh_nothing() {
    let flight = Flight::drone(FIELD, 5);
    let mut log = fly(&flight).unwrap();
    let clean = fit_reference(&log.samples, &log.expected, FitChoice::Full, 1e9).unwrap();
    for i in (0..log.samples.len()).step_by(50) {
        log.samples[i][i % 3] += 0.5 * norm(FIELD);
    }
    let spiked = fit_reference(&log.samples, &log.expected, FitChoice::Full, 1e9).unwrap();
    let spikes = log.samples.len().div_ceil(50);
    assert!(spiked.outliers >= spikes, "{} outliers of {spikes} spikes", spiked.outliers);
    let sd = spiked.calibration.quality.unwrap().uncertainty.unwrap().offset;
    for (k, sd) in sd.iter().enumerate() {
        let moved = (spiked.calibration.offset[k] - clean.calibration.offset[k]).abs();
        assert!(moved < *sd, "offset {k} moved {moved} nT by the spikes (1σ {sd})");
    }
}
