//! How far to trust a calibration: the predicted error over the whole sphere against the true
//! one on simulated sensors (tests/lib.rs `trust`), acceptance by tolerance, the automatic fit
//! kind and the guidance. `cargo run --release -p magcal-studies --bin uncertainty-table` prints
//! the same table with one row per case.

use magcal_core::{FitKind, Options, calibrate};
use magcal_testsuite::trust::{Case, Kind, configurations, samples, study, table, true_error};

#[test]
fn the_prediction_holds_over_the_trust_study() {
    let rows = study(1, &Kind::HELD);
    eprintln!("{}", table(&rows));
    assert!(rows.len() >= 200, "{} calibrations", rows.len());
    let mut ratios: Vec<f64> = rows.iter().map(|r| r.predicted / r.true_rms).collect();
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    assert!((0.7..=1.5).contains(&median), "median predicted/true {median}");
    let unflagged: Vec<_> = rows.iter().filter(|r| r.trusted).collect();
    let under = unflagged.iter().filter(|r| r.true_rms > 3.0 * r.predicted).count();
    assert!((under as f64) < 0.05 * unflagged.len() as f64, "{under} of {} under-predicted 3×", unflagged.len());
    for r in &rows {
        assert!(
            r.true_rms <= 3.0 * r.tolerance || r.warned,
            "accepted without a warning: {:?}, true {} tolerance {}",
            r.case,
            r.true_rms,
            r.tolerance
        );
    }
    // The automatic kind, judged as an estimator (its expected error per configuration, over the
    // accepted draws): within 10 % of the best fixed kind everywhere, and a sphere where one is
    // the right model. Per draw it can lose to a richer kind that happened to be luckier on a
    // sensor that is a sphere; the table prints that count too.
    let groups = configurations(&rows);
    assert!(groups.len() >= 50, "{} configurations", groups.len());
    for g in &groups {
        assert!(g.versus_best() <= 1.1, "auto {:.3}× the best fixed kind: {g:?}", g.versus_best());
    }
    let spheres = rows.iter().filter(|r| r.case.kind == Kind::HardIron && r.chosen != FitKind::Full).count();
    assert!(spheres * 10 >= 9 * rows.iter().filter(|r| r.case.kind == Kind::HardIron).count(), "{spheres}");
}

/// The paper's situation: a survey fluxgate, 26 % of the sphere, 20,000 samples. The prediction
/// is an RMS over the noise (E[true²] = predicted²): one draw's true error scatters about it as
/// the norm of a few Gaussian modes, so the bracket is checked as the RMS over eight seeds.
#[test]
fn a_survey_fluxgate_at_26_percent_is_accepted_with_a_prediction_within_2x() {
    for noise in [0.1, 0.3] {
        let (mut predicted, mut truth) = (0.0, 0.0);
        for seed in 1..=8 {
            let case = Case { kind: Kind::Fluxgate, coverage: 0.26, samples: 20_000, noise, correlation: 0.0, seed };
            let (sensor, x) = samples(&case);
            let cal = calibrate(&x, &Options::default()).unwrap();
            let q = cal.quality.unwrap();
            assert!(q.warnings.refusal().is_none(), "{:?}", q.warnings);
            let (t, _) = true_error(&cal, &sensor, case.kind.field());
            let p = q.uncertainty.unwrap().rms;
            eprintln!("σ {noise} nT, seed {seed}: predicted {p:.4} nT, true {t:.4} nT");
            (predicted, truth) = (predicted + p * p / 8.0, truth + t * t / 8.0);
        }
        let (predicted, truth) = (predicted.sqrt(), truth.sqrt());
        eprintln!("σ {noise} nT: RMS over seeds predicted {predicted:.4} nT, true {truth:.4} nT");
        assert!(predicted / truth < 2.0 && truth / predicted < 2.0, "predicted {predicted}, true {truth}");
    }
}

#[test]
fn the_same_fluxgate_at_10_percent_with_300_samples_is_warned_naming_the_predicted_error() {
    let case = Case { kind: Kind::Fluxgate, coverage: 0.1, samples: 300, noise: 0.3, correlation: 0.0, seed: 2 };
    let (_, x) = samples(&case);
    let cal = calibrate(&x, &Options::default()).unwrap();
    let q = cal.quality.unwrap();
    let predicted = q.uncertainty.unwrap().rms;
    let words: Vec<String> = q.warnings.iter().map(|w| w.to_string()).collect();
    let named = format!("{predicted:.4}").trim_end_matches('0').to_string();
    assert!(
        words.iter().any(|w| w.contains("RMS over the whole sphere") && w.contains(&named[..named.len().min(4)])),
        "{words:?} (predicted {predicted})"
    );
}

/// Guidance: visiting the suggested orientations lowers the predicted error faster than visiting
/// random ones.
#[test]
fn the_suggested_orientations_lower_the_predicted_error_faster_than_random_ones() {
    use magcal_core::simulation::Sensor;
    let (mut suggested_wins, mut trials) = (0, 0);
    for seed in 1..=6 {
        let case = Case { kind: Kind::RawFluxgate, coverage: 0.3, samples: 3_000, noise: 3.0, correlation: 0.0, seed };
        let (sensor, x) = samples(&case);
        let options = Options { fit: FitKind::Full.into(), ..Options::default() };
        let cal = calibrate(&x, &options).unwrap();
        let turns = cal.quality.unwrap().uncertainty.unwrap().guidance.turns;
        let suggested: Vec<[f64; 3]> = turns.iter().flatten().map(|t| t.direction).collect();
        assert!(!suggested.is_empty());
        // 300 readings about each direction (within 10°), noisy like the log.
        let visit = |dirs: &[[f64; 3]], sensor: &Sensor, salt: u64| {
            let mut more = x.clone();
            let mut state = seed * 0x9e37_79b9 + salt;
            let mut uniform = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64
            };
            for d in dirs {
                for _ in 0..300 {
                    let jitter: [f64; 3] = core::array::from_fn(|_| (uniform() - 0.5) * 0.35);
                    let v: [f64; 3] = core::array::from_fn(|k| d[k] + jitter[k]);
                    let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    let reading = sensor.read(v.map(|c| c / norm * case.kind.field()));
                    more.push(core::array::from_fn(|k| {
                        reading[k] + 3.0 * (uniform() + uniform() + uniform() - 1.5) * 2.0
                    }));
                }
            }
            calibrate(&more, &options).unwrap().quality.unwrap().uncertainty.unwrap().rms
        };
        let after_suggested = visit(&suggested, &sensor, 1);
        for salt in 2..6 {
            let random: Vec<[f64; 3]> = (0..suggested.len())
                .map(|i| magcal_core::simulation::fibonacci_directions(97)[((seed + salt) as usize * 31 + i * 17) % 97])
                .collect();
            let after_random = visit(&random, &sensor, salt);
            trials += 1;
            suggested_wins += usize::from(after_suggested < after_random);
        }
    }
    assert!(suggested_wins * 10 >= 9 * trials, "suggested beat random in {suggested_wins} of {trials}");
}
