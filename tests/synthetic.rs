//! Synthetic truth: a paper-typical fluxgate (44,000 nT field, < 1° non-orthogonality, < 0.5 %
//! gain errors, offsets of tens of nT, σ = 0.1 nT, 20,000 samples) at full coverage.

use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, full_sphere, simulate};
use magcal_core::{Choice, FieldReference, FitKind, MatrixForm, Options, calibrate};
use magcal_testsuite::{FIELD, fluxgate_run};

const SIGMA: f64 = 0.1;

#[test]
fn full_fit_reaches_the_noise_at_full_coverage() {
    for seed in 1..=5 {
        let (sensor, sim) = fluxgate_run(seed, SIGMA, 1.0, 20_000);
        let cal = calibrate(&sim.samples, &Options::default()).unwrap();
        let q = cal.quality.unwrap();
        let full = full_sphere(&cal, &sensor, FIELD).ptp;
        eprintln!(
            "seed {seed}: full-sphere PTP {full:.4} nT, in-sample std {:.4} nT, PTP {:.3} nT",
            q.after.std, q.after.ptp
        );
        assert!(full < 0.05, "seed {seed}: full-sphere PTP {full} nT");
        // In-sample: the spread of |h_c| is the radial noise, σ.
        assert!((q.after.std / SIGMA - 1.0).abs() < 0.02, "seed {seed}: std {} nT", q.after.std);
        assert!(q.coverage > 0.99, "coverage {}", q.coverage);
        assert!(q.warnings.is_empty());
        // Before calibration the offsets and gains spread |h| by hundreds of nT.
        assert!(q.before.ptp > 100.0 * q.after.ptp);
    }
}

#[test]
fn cholesky_and_symmetric_give_the_same_magnitudes() {
    let samples = fluxgate_run(7, SIGMA, 1.0, 5_000).1.samples;
    let a = calibrate(&samples, &Options { matrix: MatrixForm::Cholesky, ..Options::default() }).unwrap();
    let b = calibrate(&samples, &Options::default()).unwrap();
    assert_eq!(Options::default().matrix, MatrixForm::Symmetric, "the sensor's frame is kept by default");
    for x in samples.iter().step_by(97) {
        let (ha, hb) = (a.apply(*x), b.apply(*x));
        let (na, nb) = (ha.iter().map(|v| v * v).sum::<f64>().sqrt(), hb.iter().map(|v| v * v).sum::<f64>().sqrt());
        assert!((na - nb).abs() < 1e-9 * FIELD);
    }
    // Cholesky's M is upper triangular, the symmetric one symmetric to the bit.
    assert!(a.matrix[1][0] == 0.0 && a.matrix[2][0] == 0.0 && a.matrix[2][1] == 0.0);
    let m = b.matrix;
    assert!(m[0][1] == m[1][0] && m[0][2] == m[2][0] && m[1][2] == m[2][1], "{m:?}");
}

#[test]
fn reference_field_choices() {
    let samples = fluxgate_run(3, SIGMA, 1.0, 5_000).1.samples;
    let given = calibrate(&samples, &Options { field: FieldReference::Value(FIELD), ..Options::default() }).unwrap();
    assert_eq!(given.field, FIELD);
    assert!((given.quality.unwrap().after.mean - FIELD).abs() < 0.05);
    // Small offset: the median of raw norms is close to the mean radius, no warning.
    let median = calibrate(&samples, &Options { field: FieldReference::Median, ..Options::default() }).unwrap();
    assert!((median.field / FIELD - 1.0).abs() < 0.01);
    assert!(median.quality.unwrap().warnings.is_empty());
    // An offset of 3 field radii (a MEMS part): the median is far off, and the warning says so.
    let shifted: Vec<[f64; 3]> = samples.iter().map(|x| [x[0] + 3.0 * FIELD, x[1], x[2]]).collect();
    let biased = calibrate(&shifted, &Options { field: FieldReference::Median, ..Options::default() }).unwrap();
    let w = biased.quality.unwrap().warnings;
    assert!(w.iter().any(|w| w.to_string().starts_with("median field biased")), "{w:?}");
}

#[test]
fn simpler_kinds_fit_simpler_sensors() {
    // A sphere-shaped sensor (offset only): the offset fit recovers it to the noise.
    let sensor = Sensor { gains: [1.0; 3], angles: [0.0; 3], ..Sensor::fluxgate(11, SIGMA) };
    let settings =
        Settings { sensor, trajectory: Trajectory::Coverage { coverage: 1.0, samples: 10_000 }, ..Settings::default() };
    let samples = simulate(&settings).unwrap().samples;
    for &fit in FitKind::ALL {
        let cal = calibrate(&samples, &Options { fit: fit.into(), ..Options::default() }).unwrap();
        for i in 0..3 {
            assert!((cal.offset[i] - sensor.offset[i]).abs() < 0.05, "{fit}: {:?} vs {:?}", cal.offset, sensor.offset);
        }
    }
    // A full sensor is beyond the offset fit: its residual stays at the gain errors.
    let samples = fluxgate_run(12, SIGMA, 1.0, 10_000).1.samples;
    let off = calibrate(&samples, &Options { fit: FitKind::Offset.into(), ..Options::default() }).unwrap();
    let all = calibrate(&samples, &Options::default()).unwrap();
    assert!(off.quality.unwrap().after.ptp > 20.0 * all.quality.unwrap().after.ptp);
}

#[test]
fn partial_coverage_is_flagged() {
    // Directions on 12 % of the sphere.
    let samples = fluxgate_run(5, SIGMA, 0.12, 5_000).1.samples;
    match calibrate(&samples, &Options::default()) {
        Ok(cal) => {
            let q = cal.quality.unwrap();
            assert!(q.coverage < 0.2 && q.warnings.low_coverage(), "{q:?}");
        }
        Err(e) => assert!(e.to_string().contains("cover"), "{e}"),
    }
}

#[test]
fn moving_average_window_reduces_noise() {
    // A slow tumble sampled fast: averaging 9 samples cuts σ by about 3.
    let settings = Settings {
        sensor: Sensor::fluxgate(9, 0.3),
        field: earth_field(FIELD),
        trajectory: Trajectory::Tumble { rev_per_s: 0.2, duration: 200.0 },
        rate: 1000.0,
        seed: 9,
    };
    let samples = simulate(&settings).unwrap().samples;
    let raw = calibrate(&samples, &Options::default()).unwrap().quality.unwrap().after.std;
    let avg = calibrate(&samples, &Options { window: 9, ..Options::default() }).unwrap();
    let q = avg.quality.unwrap();
    assert_eq!(q.samples, 200_000 - 8);
    assert!(q.after.std < raw / 2.0, "{} vs {raw}", q.after.std);
}

#[test]
fn threaded_slices_and_serial_iterators_give_the_same_bits() {
    // 200,000 samples (four chunks) with repeats, so chunk edges meet repeated samples.
    let mut samples = fluxgate_run(13, SIGMA, 1.0, 200_000).1.samples;
    for i in (0..samples.len()).step_by(7) {
        samples[i] = samples[i.saturating_sub(1)];
    }
    samples[65_536] = samples[65_535];
    for options in [Options::default(), Options { field: FieldReference::Median, ..Options::default() }] {
        let a = calibrate(&samples, &options).unwrap();
        let b = magcal_core::calibrate_iter(samples.iter().copied(), &options).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.quality.unwrap().repeats, b.quality.unwrap().repeats);
        assert!(a.quality.unwrap().repeats > 28_000);
    }
}

#[test]
fn a_non_finite_sample_is_named_by_its_index_on_every_path() {
    let clean = fluxgate_run(14, SIGMA, 1.0, 140_000).1.samples;
    for (at, bad) in [
        (0, f64::NAN),
        (3, f64::INFINITY),
        (255, f64::NEG_INFINITY),
        (256, f64::NAN),
        (65_537, f64::NAN),
        (139_999, f64::INFINITY),
    ] {
        for axis in 0..3 {
            let mut samples = clean.clone();
            samples[at][axis] = bad;
            // A repeat just before it, so the repeat-skipping path meets it too.
            samples[at.saturating_sub(2)] = samples[at.saturating_sub(3)];
            for skip_repeats in [true, false] {
                let options = Options { skip_repeats, ..Options::default() };
                let want = Err(magcal_core::Error::NonFinite { index: at });
                assert_eq!(calibrate(&samples, &options).map(|_| ()), want, "at {at}, axis {axis}");
                assert_eq!(magcal_core::calibrate_iter(samples.iter().copied(), &options).map(|_| ()), want);
            }
            let mut acc = magcal_core::EllipsoidAccumulator::new();
            assert_eq!(acc.extend(&samples), Err(magcal_core::Error::NonFinite { index: at }));
            assert_eq!(acc.count(), at, "the samples before the bad one are kept");
        }
    }
}
