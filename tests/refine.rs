//! Maximum-likelihood refinement on synthetic truth: where the algebraic fit's bias shows (noise
//! of a few percent of the field, as MEMS parts have), and where it does not (a fluxgate).

use magcal_core::simulation::full_sphere;
use magcal_core::{FitKind, Options, Refinement, calibrate, calibrate_iter};
use magcal_testsuite::{FIELD, fluxgate_run};

fn with(refine: Refinement) -> Options {
    Options { refine, ..Options::default() }
}

#[test]
fn refinement_rescues_partial_coverage() {
    // Mean full-sphere RMS error of |h_c| − B over four seeds, algebraic against refined.
    eprintln!("coverage  samples  noise/B  algebraic nT  refined nT");
    for (coverage, n, noise) in
        [(1.0, 50_000, 0.03), (0.6, 50_000, 0.03), (0.4, 2_000, 0.01), (0.25, 2_000, 0.01), (0.25, 50_000, 0.03)]
    {
        let (mut algebraic, mut refined) = (0.0, 0.0);
        for seed in 1..=4 {
            let (sensor, sim) = fluxgate_run(seed, noise * FIELD, coverage, n);
            let loose = Options { fit: FitKind::Full.into(), min_coverage: Some(0.0), ..Options::default() };
            let a = calibrate(&sim.samples, &Options { refine: Refinement::Off, ..loose }).unwrap();
            let r = calibrate(&sim.samples, &loose).unwrap();
            assert!(r.quality.unwrap().refined, "auto refines here");
            // In-sample, the refined fit's spread is the noise itself, to four standard errors of
            // a deviation estimated from n samples (1/√(2n) each).
            let tolerance = 4.0 / (2.0 * n as f64).sqrt();
            assert!(
                (r.quality.unwrap().after.cv() / noise - 1.0).abs() < tolerance,
                "cv {}",
                r.quality.unwrap().after.cv()
            );
            algebraic += full_sphere(&a, &sensor, FIELD).rms_error / 4.0;
            refined += full_sphere(&r, &sensor, FIELD).rms_error / 4.0;
        }
        eprintln!("{:>7.0} % {n:>8} {:>6.0} % {algebraic:>13.0} {refined:>11.0}", coverage * 100.0, noise * 100.0);
        // Never worse; on a quarter of the sphere several times better.
        assert!(refined <= algebraic * 1.01, "{refined} vs {algebraic}");
        if coverage <= 0.25 {
            assert!(refined < 0.5 * algebraic, "{refined} vs {algebraic}");
        }
    }
}

#[test]
fn a_fluxgate_is_not_refined_and_would_not_change() {
    let (sensor, sim) = fluxgate_run(4, 0.1, 1.0, 20_000);
    let auto = calibrate(&sim.samples, &Options::default()).unwrap();
    assert!(!auto.quality.unwrap().refined);
    let always = calibrate(&sim.samples, &with(Refinement::Always)).unwrap();
    assert!(always.quality.unwrap().refined);
    let (a, b) = (full_sphere(&auto, &sensor, FIELD).ptp, full_sphere(&always, &sensor, FIELD).ptp);
    assert!(a < 0.05 && b < 0.05, "{a} {b}");
    for (x, y) in auto.offset.iter().zip(always.offset) {
        assert!((x - y).abs() < 0.01, "offset {x} vs {y} nT");
    }
}

#[test]
fn refinement_keeps_the_fit_kind_and_the_same_bits_on_every_path() {
    let sim = fluxgate_run(5, 0.02 * FIELD, 1.0, 100_000).1;
    for fit in [FitKind::Offset, FitKind::Diagonal, FitKind::Full] {
        let options = Options { fit: fit.into(), ..Options::default() };
        let a = calibrate(&sim.samples, &options).unwrap();
        assert!(a.quality.unwrap().refined);
        assert_eq!(a, calibrate_iter(sim.samples.iter().copied(), &options).unwrap());
        let m = a.matrix;
        match fit {
            FitKind::Offset => {
                assert!(m[0][1] == 0.0 && m[0][2] == 0.0 && m[1][2] == 0.0 && m[0][0] == m[1][1] && m[1][1] == m[2][2])
            }
            FitKind::Diagonal => assert!(m[0][1] == 0.0 && m[0][2] == 0.0 && m[1][2] == 0.0),
            // The default form: symmetric (the sensor's frame kept).
            FitKind::Full => assert!(m[0][1] == m[1][0] && m[0][2] == m[2][0] && m[1][2] == m[2][1], "{m:?}"),
        }
    }
}
