//! The simulator delivers what it is asked for, measured from the samples it returns (not read
//! back from the settings): coverage, noise, rate, bandwidth, quantisation and truth.

use magcal_core::metrics::{CoverageMap, MagnitudeStats};
use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, simulate};

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn coverage_settings(coverage: f64, samples: usize, noise: f64) -> Settings {
    Settings {
        sensor: Sensor::fluxgate(4, noise),
        trajectory: Trajectory::Coverage { coverage, samples },
        seed: 4,
        ..Settings::default()
    }
}

#[test]
fn coverage_is_the_fraction_asked_for() {
    for coverage in [0.1, 0.26, 0.6, 1.0] {
        let sim = simulate(&coverage_settings(coverage, 20_000, 0.0)).unwrap();
        // Directions recovered from the samples through the true calibration.
        let dirs: Vec<[f64; 3]> =
            sim.samples.iter().map(|&x| sim.truth.apply(x)).map(|h| h.map(|c| c / norm(h))).collect();
        // The cap's extent: area fraction (1 − min z) / 2.
        let min_z = dirs.iter().map(|d| d[2]).fold(f64::INFINITY, f64::min);
        let extent = (1.0 - min_z) / 2.0;
        assert!((extent - coverage).abs() < 0.002, "asked {coverage}, extent {extent}");
        // Uniform in area: the inner half of the cap's area holds half the samples.
        let half_z = 1.0 - coverage;
        let inner = dirs.iter().filter(|d| d[2] >= half_z).count() as f64 / dirs.len() as f64;
        assert!((inner - 0.5).abs() < 0.01, "asked {coverage}: {inner} of samples in the inner half");
        // The equal-area grid agrees to its resolution (cells cut by the cap's edge).
        let mut map = CoverageMap::new();
        dirs.iter().for_each(|d| map.push(*d));
        assert!((map.fraction() - coverage).abs() < 0.08, "asked {coverage}, grid {}", map.fraction());
    }
}

#[test]
fn noise_rate_and_truth_are_as_asked() {
    let clean = simulate(&coverage_settings(1.0, 20_000, 0.0)).unwrap();
    let noisy = simulate(&coverage_settings(1.0, 20_000, 0.3)).unwrap();
    for axis in 0..3 {
        let d: Vec<f64> = noisy.samples.iter().zip(&clean.samples).map(|(a, b)| a[axis] - b[axis]).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
        assert!((std / 0.3 - 1.0).abs() < 0.02 && mean.abs() < 0.01, "axis {axis}: std {std}, mean {mean}");
    }
    let t = &noisy.time;
    let rate = (t.len() - 1) as f64 / (t[t.len() - 1] - t[0]);
    assert!((rate - 250.0).abs() < 1e-9, "{rate}");
    // The truth maps noise-free readings onto the sphere of |B| exactly.
    for x in &clean.samples {
        assert!((norm(clean.truth.apply(*x)) - 44_000.0).abs() < 1e-8);
    }
    // The raw readings are far from it: offsets and gain errors.
    let mut raw = MagnitudeStats::new();
    clean.samples.iter().for_each(|x| raw.push_vector(*x));
    assert!(raw.finish(44_000.0).ptp > 50.0);
}

#[test]
fn tumbling_turns_at_the_rate_asked_and_the_bandwidth_lags() {
    let run = |bandwidth: f64| {
        simulate(&Settings {
            sensor: Sensor { bandwidth, ..Sensor::fluxgate(2, 0.0) },
            field: earth_field(44_000.0),
            trajectory: Trajectory::Tumble { rev_per_s: 1.0, duration: 60.0 },
            rate: 1000.0,
            seed: 2,
        })
        .unwrap()
    };
    let wide = run(f64::INFINITY);
    assert_eq!(wide.samples.len(), 60_000);
    // The field direction in the sensor frame turns at |ω × d|: on average (π/4)·ω for an axis
    // at a random angle to the field.
    let turned: f64 = wide
        .directions
        .windows(2)
        .map(|w| (w[0][0] * w[1][0] + w[0][1] * w[1][1] + w[0][2] * w[1][2]).min(1.0).acos())
        .sum();
    let rev_per_s = turned / 60.0 / (2.0 * std::f64::consts::PI) / (std::f64::consts::PI / 4.0);
    assert!((rev_per_s - 1.0).abs() < 0.1, "measured {rev_per_s} rev/s");
    // The directions visit most of the sphere in a minute.
    let mut map = CoverageMap::new();
    wide.directions.iter().for_each(|d| map.push(*d));
    assert!(map.fraction() > 0.9, "{}", map.fraction());
    // Without a filter the truth holds along the trajectory; a 5 Hz sensor lags and shrinks the
    // rotating field (1 rev/s is 0.2 of its cut-off), a 1 kHz one barely.
    let mean_after = |sim: &magcal_core::simulation::Simulation| {
        sim.samples.iter().map(|x| norm(sim.truth.apply(*x))).sum::<f64>() / sim.samples.len() as f64
    };
    assert!((mean_after(&wide) - 44_000.0).abs() < 1e-6);
    let slow = run(5.0);
    let fast = run(1000.0);
    assert!(44_000.0 - mean_after(&slow) > 100.0, "5 Hz: {}", mean_after(&slow));
    assert!((44_000.0 - mean_after(&fast)).abs() < 0.1, "1 kHz: {}", mean_after(&fast));
}

#[test]
fn quantisation_and_determinism() {
    let mut s = coverage_settings(0.5, 2_000, 0.1);
    s.sensor.lsb = 0.5;
    let a = simulate(&s).unwrap();
    assert!(a.samples.iter().flatten().all(|v| (v / 0.5 - (v / 0.5).round()).abs() < 1e-9));
    let b = simulate(&s).unwrap();
    assert_eq!(a, b);
    s.seed = 5;
    assert_ne!(simulate(&s).unwrap().samples, a.samples);
}

#[test]
fn bad_settings_are_refused() {
    let mut s = coverage_settings(1.5, 10, 0.1);
    assert!(simulate(&s).unwrap_err().to_string().contains("coverage"));
    s = coverage_settings(0.5, 10, -1.0);
    assert!(simulate(&s).unwrap_err().to_string().contains("noise"));
}
