//! The trust figures on recordings nobody simulated (tests/lib.rs `holdout`): every whole-sphere
//! real log cut into caps of 60, 40, 26 and 15 % of the sphere, each calibrated alone with the
//! defaults and judged against the whole log's calibration. `cargo run --release -p magcal-studies
//! --bin holdout-table` prints the same study with the validation of each cap and the whole-log
//! verdicts (docs/trust.md's tables).

use magcal_testsuite::holdout::{self, HEADER};
use magcal_testsuite::real;

#[test]
fn the_prediction_and_acceptance_hold_on_real_recordings() {
    let logs: Vec<_> = real::available().into_iter().filter(|l| l.cv_reference.is_some()).collect();
    let mut rows = Vec::new();
    for log in &logs {
        rows.extend(holdout::caps(log, &magcal_core::Options::default(), &|_, _| None));
    }
    let s = holdout::summary(&rows);
    eprintln!("{HEADER}{}", holdout::line("all", &s));
    assert!(rows.len() >= 100, "{} caps", rows.len());
    // The prediction, against the whole sphere of the reference.
    assert!((0.7..=1.5).contains(&s.median_ratio), "median predicted/true {}", s.median_ratio);
    // No calibration is silent (no doubt, no warning) and more than 3× under.
    assert!(s.silent_under as f64 <= 0.03 * s.calibrated as f64, "{} silent under-predictions", s.silent_under);
    // Acceptance means within the tolerance: 90 % of the accepted are, and at most 5 % of them
    // are more than 3× their prediction.
    assert!(s.accepted >= 10, "{} accepted", s.accepted);
    assert!(s.accepted_within as f64 >= 0.9 * s.accepted as f64, "{} of {} within", s.accepted_within, s.accepted);
    assert!(s.accepted_under as f64 <= 0.05 * s.accepted as f64, "{} of {} under 3×", s.accepted_under, s.accepted);
    // A cap that an offset or diagonal fit calibrates always gets a calibration.
    assert_eq!(s.failed_with_poorer, 0);
    assert_eq!(s.calibrated, s.caps);
}

#[test]
fn every_whole_sphere_rotation_is_accepted_and_every_unfit_log_refused() {
    for log in real::available() {
        let w = holdout::whole(&log);
        eprintln!(
            "{}: {} (predicted {:.3} % of B, cv {:.3} %)",
            log.name(),
            w.verdict,
            100.0 * w.predicted,
            100.0 * w.cv
        );
        assert_eq!(w.accepted, log.cv_reference.is_some(), "{}: {}", log.name(), w.verdict);
    }
}
