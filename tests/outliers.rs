//! Outliers on synthetic truth: spikes far out, dropouts read as zeros, a burst of garbage, and
//! clean logs that must lose nothing. Fluxgate at 44,000 nT, σ = 0.1 nT.

use magcal_core::quality::Warning;
use magcal_core::simulation::full_sphere;
use magcal_core::{Calibration, Error, Options, calibrate, calibrate_iter};
use magcal_testsuite::{FIELD, fluxgate_run};

const SIGMA: f64 = 0.1;

fn outlier_warning(cal: &Calibration) -> Option<(usize, usize)> {
    cal.quality.unwrap().warnings.iter().find_map(|w| match *w {
        Warning::Outliers { count, first, .. } => Some((count, first)),
        _ => None,
    })
}

#[test]
fn clean_logs_lose_no_sample() {
    // Gaussian noise alone: the band is where noise does not go, so nothing is left out.
    for (seed, n) in [(1, 347), (2, 20_000), (3, 200_000), (4, 1_000_000)] {
        let samples = fluxgate_run(seed, SIGMA, 1.0, n).1.samples;
        let cal = calibrate(&samples, &Options::default()).unwrap();
        let q = cal.quality.unwrap();
        assert_eq!(q.outliers, 0, "seed {seed}, {n} samples");
        assert!(q.warnings.is_empty(), "{:?}", q.warnings);
        assert_eq!(cal, calibrate(&samples, &Options { reject_outliers: false, ..Options::default() }).unwrap());
    }
}

#[test]
fn a_single_spike_far_out_is_left_out_and_named() {
    let (sensor, sim) = fluxgate_run(5, SIGMA, 1.0, 20_000);
    let clean = calibrate(&sim.samples, &Options::default()).unwrap();
    for spike in [[32_767.0 * 10.0; 3], [0.0, 0.0, 1e7], [-4e5, 2e5, 9e4]] {
        let mut samples = sim.samples.clone();
        samples[12_345] = spike;
        // Without rejection the spike owns the fourth-power sums.
        let plain = calibrate(&samples, &Options { reject_outliers: false, ..Options::default() });
        assert!(plain.as_ref().map_or(true, |c| c.quality.unwrap().after.std > 10.0 * SIGMA), "{plain:?}");
        let cal = calibrate(&samples, &Options::default()).unwrap();
        assert_eq!(outlier_warning(&cal), Some((1, 12_345)));
        let q = cal.quality.unwrap();
        assert_eq!((q.outliers, q.samples, q.after.count), (1, 20_000, 19_999));
        assert!((q.after.std / SIGMA - 1.0).abs() < 0.02, "std {}", q.after.std);
        assert!(full_sphere(&cal, &sensor, FIELD).ptp < 0.05);
        for (a, b) in cal.offset.iter().zip(clean.offset) {
            assert!((a - b).abs() < 1e-3, "offset {a} vs {b} nT");
        }
    }
}

#[test]
fn dropouts_read_as_zeros_are_left_out() {
    let (sensor, sim) = fluxgate_run(6, SIGMA, 1.0, 50_000);
    let mut samples = sim.samples.clone();
    let dropped: Vec<usize> = (777..50_000).step_by(997).collect();
    for &i in &dropped {
        samples[i] = [0.0; 3];
    }
    let plain = calibrate(&samples, &Options { reject_outliers: false, ..Options::default() }).unwrap();
    assert!(plain.quality.unwrap().after.std > 10.0 * SIGMA);
    let cal = calibrate(&samples, &Options::default()).unwrap();
    assert_eq!(outlier_warning(&cal), Some((dropped.len(), 777)));
    assert!((cal.quality.unwrap().after.std / SIGMA - 1.0).abs() < 0.02);
    assert!(full_sphere(&cal, &sensor, FIELD).ptp < 0.05);
}

#[test]
fn a_burst_of_garbage_is_left_out() {
    // 0.5 % of the samples, in one burst, scattered five field radii about the origin: the first
    // fit fails, the gross screening sets the burst aside, the residual clipping confirms it.
    let (sensor, sim) = fluxgate_run(7, SIGMA, 1.0, 40_000);
    let mut samples = sim.samples.clone();
    let mut garbage = gaussian(0x2545_f491_4f6c_dd1d, 5.0 * FIELD);
    for s in &mut samples[30_000..30_200] {
        *s = [garbage(), garbage(), garbage()];
    }
    // Kept in, the burst bends the full quadric open; refined from a sphere the fit that results
    // is refused by default (its prediction is unknown), never accepted.
    let plain = calibrate(&samples, &Options { reject_outliers: false, ..Options::default() });
    match &plain {
        Err(e) => assert!(matches!(e, Error::NotAnEllipsoid { .. }), "{e}"),
        Ok(cal) => assert!(cal.quality.as_ref().unwrap().warnings.refusal().is_some(), "{plain:?}"),
    }
    let cal = calibrate(&samples, &Options::default()).unwrap();
    assert_eq!(outlier_warning(&cal), Some((200, 30_000)));
    assert!(full_sphere(&cal, &sensor, FIELD).ptp < 0.05);
}

/// Gaussian noise of deviation `sigma` from a seeded xorshift (Box–Muller).
fn gaussian(seed: u64, sigma: f64) -> impl FnMut() -> f64 {
    let mut state = seed | 1;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    move || sigma * (-2.0 * uniform().ln()).sqrt() * (2.0 * core::f64::consts::PI * uniform()).cos()
}

#[test]
fn a_short_rotation_after_a_long_rest_is_kept() {
    // Nine tenths of the log at one orientation, then a full rotation: all of it lies on the
    // shell, so none of it is an outlier however unevenly it is sampled.
    let (sensor, sim) = fluxgate_run(8, SIGMA, 1.0, 10_000);
    let rest = sim.samples[0];
    let log = |rest_sigma: f64| -> Vec<[f64; 3]> {
        let mut noise = gaussian(8, rest_sigma);
        (0..90_000)
            .map(|_| [rest[0] + noise(), rest[1] + noise(), rest[2] + noise()])
            .chain(sim.samples.iter().copied())
            .collect()
    };
    // The same sensor noise at rest and in motion: nothing is left out.
    let cal = calibrate(&log(SIGMA), &Options::default()).unwrap();
    assert_eq!(cal.quality.unwrap().outliers, 0);
    assert!(full_sphere(&cal, &sensor, FIELD).ptp < 0.1);
    // A rest five times quieter than the motion (the pooled deviation would cut the rotation's
    // tails; each block widens to its own): at most the few samples of the one block that
    // holds both, and the calibration stands.
    let cal = calibrate(&log(SIGMA / 5.0), &Options::default()).unwrap();
    let outliers = cal.quality.unwrap().outliers;
    eprintln!("quiet rest: {outliers} outliers");
    assert!(outliers <= 10, "{outliers} outliers");
    assert!(full_sphere(&cal, &sensor, FIELD).ptp < 0.1);
}

#[test]
fn outlier_rejection_gives_the_same_bits_on_threads_and_in_series() {
    let mut samples = fluxgate_run(9, SIGMA, 1.0, 200_000).1.samples;
    for i in (1_000..200_000).step_by(20_011) {
        samples[i] = [0.0; 3];
    }
    samples[150_000] = [1e6, -1e6, 1e6];
    let a = calibrate(&samples, &Options::default()).unwrap();
    let b = calibrate_iter(samples.iter().copied(), &Options::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.quality.unwrap().outliers, 11);
}

#[test]
fn refusals_stay_refusals() {
    // Half the log garbage is not a log with outliers: it is refused as before.
    let mut samples = fluxgate_run(10, SIGMA, 1.0, 2_000).1.samples;
    for (i, s) in samples.iter_mut().enumerate().skip(1_000) {
        let t = i as f64;
        *s = [1e6 * (t * 0.37).sin(), 1e6 * (t * 0.11).cos(), 3e5 * (t * 0.05).sin()];
    }
    match calibrate(&samples, &Options::default()) {
        Err(Error::NotAnEllipsoid { .. } | Error::Degenerate { .. }) => {}
        Ok(cal) => assert!(!cal.quality.unwrap().warnings.is_empty(), "calibrated half garbage without a word"),
        Err(e) => panic!("unexpected {e}"),
    }
}

#[test]
fn a_sensor_at_rest_is_refused_as_not_a_shell() {
    // Noise about one reading points every way from a sphere fit's centre: the coverage looks
    // complete, so the refusal must give the real reason.
    let mut noise = gaussian(11, SIGMA);
    let samples: Vec<[f64; 3]> =
        (0..5_000).map(|_| [21_000.0 + noise(), -3_000.0 + noise(), 38_000.0 + noise()]).collect();
    match calibrate(&samples, &Options::default()) {
        Err(e @ Error::NotAShell { coverage, spread }) => {
            assert!(coverage >= 0.5 && spread > 0.3, "{e}");
            assert!(e.to_string().contains("do not lie on an ellipsoid shell"), "{e}");
        }
        other => panic!("expected NotAShell, got {other:?}"),
    }
}

/// An iterator over a slice that counts how many of its clones were walked.
#[derive(Debug)]
struct Counted<'a> {
    samples: core::slice::Iter<'a, [f64; 3]>,
    walks: &'a core::cell::Cell<usize>,
    started: bool,
}

impl Clone for Counted<'_> {
    fn clone(&self) -> Self {
        Self { samples: self.samples.clone(), walks: self.walks, started: false }
    }
}

impl Iterator for Counted<'_> {
    type Item = [f64; 3];
    fn next(&mut self) -> Option<[f64; 3]> {
        if !self.started {
            self.started = true;
            self.walks.set(self.walks.get() + 1);
        }
        self.samples.next().copied()
    }
}

#[test]
fn calibrate_iter_walks_the_samples_as_often_as_its_documentation_says() {
    // The doc of calibrate_iter: "22 walks on a clean 60 % cap of 20,000 samples, 66 with one spike".
    let cap = fluxgate_run(5, SIGMA, 0.6, 20_000).1.samples;
    let mut spiked = cap.clone();
    spiked[7_000] = spiked[7_000].map(|v| v * 3.0);
    let mut walks = Vec::new();
    for samples in [&cap, &spiked] {
        let count = core::cell::Cell::new(0);
        let cal =
            calibrate_iter(Counted { samples: samples.iter(), walks: &count, started: false }, &Options::default());
        assert_eq!(cal.unwrap(), calibrate(samples, &Options::default()).unwrap());
        walks.push(count.get());
    }
    eprintln!("calibrate_iter walks: clean 60 % cap {}, with one spike {}", walks[0], walks[1]);
    assert_eq!(walks, [22, 66], "update calibrate_iter's documentation");
}

#[test]
fn a_sensor_at_rest_is_refused_by_every_fit_kind() {
    // A sphere or an axis-aligned ellipsoid always fits a blob of noise; what it explains is
    // nothing, and each kind must refuse with the reason the full fit gives.
    let mut noise = gaussian(12, SIGMA);
    let samples: Vec<[f64; 3]> =
        (0..5_000).map(|_| [21_000.0 + noise(), -3_000.0 + noise(), 38_000.0 + noise()]).collect();
    for fit in [magcal_core::FitKind::Offset, magcal_core::FitKind::Diagonal, magcal_core::FitKind::Full] {
        match calibrate(&samples, &Options { fit: fit.into(), ..Options::default() }) {
            Err(e @ Error::NotAShell { spread, .. }) => assert!(spread > 0.3, "{fit}: {e}"),
            other => panic!("{fit}: expected NotAShell, got {other:?}"),
        }
    }
}

#[test]
fn a_spike_too_large_to_square_is_an_outlier_not_a_still_sensor() {
    // 1e200 overflows every square: once it made the log read as "the sensor did not move".
    let clean = fluxgate_run(13, SIGMA, 1.0, 3_000).1.samples;
    let mut spiked = clean.clone();
    spiked.insert(1_234, [1e200, 0.0, 0.0]);
    let cal = calibrate(&spiked, &Options::default()).unwrap();
    assert_eq!(outlier_warning(&cal), Some((1, 1_234)));
    let reference = calibrate(&clean, &Options::default()).unwrap();
    for (a, b) in cal.offset.iter().zip(&reference.offset) {
        assert!((a - b).abs() < 1e-6 * FIELD, "{:?} vs {:?}", cal.offset, reference.offset);
    }
    assert!((cal.field / reference.field - 1.0).abs() < 1e-9);
}

/// One spike at 5 to 100 times the field in a clean whole-sphere tumble of 2,000 samples is left
/// out, whatever its size: the robust start (the gross screening) keeps it from bending the first
/// ellipsoid, where the spike alone used to decide the shell test ("not an ellipsoid shell") or
/// the fit kind.
#[test]
fn one_spike_of_any_size_never_decides_the_shell_test() {
    for seed in 0..6u64 {
        let (_, sim) = fluxgate_run(100 + seed, SIGMA, 1.0, 2_000);
        let clean = calibrate(&sim.samples, &Options::default()).unwrap();
        for times in [5.0, 8.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 60.0, 100.0] {
            let mut samples = sim.samples.clone();
            let at = (seed as usize * 331 + 17) % samples.len();
            samples[at] = samples[at].map(|v| v * times);
            let cal =
                calibrate(&samples, &Options::default()).unwrap_or_else(|e| panic!("seed {seed}, spike {times}x: {e}"));
            let q = cal.quality.unwrap();
            assert_eq!(q.outliers, 1, "seed {seed}, spike {times}x");
            assert!(q.warnings.refusal().is_none(), "seed {seed}, spike {times}x: {:?}", q.warnings);
            let d = (0..3).map(|k| (cal.offset[k] - clean.offset[k]).abs()).fold(0.0, f64::max);
            assert!(d < 0.05, "seed {seed}, spike {times}x: offset moved {d} nT");
        }
    }
}
