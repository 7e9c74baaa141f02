//! The firmware path in single precision (`EllipsoidAccumulatorF32`, `CalibrationF32`) against
//! the f64 streaming fit: on every real log that calibrates and on simulated sensors (a 24-bit
//! survey fluxgate in nT, a MEMS part with an offset of five field radii), the cv of |h_c| of
//! the f32-accumulated fit is the f64 fit's to within 1 % of the noise (the f64 fit's std of
//! |h_c|), and f32 `apply` gives the f64 |h_c| to float32 precision.

use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, simulate};
use magcal_core::{Calibration, EllipsoidAccumulator, EllipsoidAccumulatorF32, FitKind, MatrixForm};
use magcal_testsuite::real::{LOGS, Source};

/// The algebraic full fit of the sums (what firmware fits once, after streaming).
fn fit(acc: &EllipsoidAccumulator) -> Calibration {
    let e = acc.fit(FitKind::Full).expect("an ellipsoid");
    Calibration::from_ellipsoid(&e, FitKind::Full, MatrixForm::Symmetric, e.mean_radius()).unwrap()
}

/// Std of |h_c| over the samples (computed in f64).
fn spread(cal: &Calibration, samples: &[[f64; 3]]) -> f64 {
    let n: Vec<f64> = samples.iter().map(|&x| cal.apply(x).iter().map(|v| v * v).sum::<f64>().sqrt()).collect();
    let mean = n.iter().sum::<f64>() / n.len() as f64;
    (n.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n.len() as f64).sqrt()
}

/// (f64 std, f32 std, largest |h_c| difference of f32 apply, over B) for one log.
fn compare(samples: &[[f64; 3]]) -> (f64, f64, f64) {
    let (mut a64, mut a32) = (EllipsoidAccumulator::new(), EllipsoidAccumulatorF32::new());
    for &x in samples {
        a64.push(x).unwrap();
        a32.push(x.map(|v| v as f32)).unwrap();
    }
    let (c64, c32) = (fit(&a64), fit(&a32.to_f64()));
    let f = c32.to_f32();
    let apply = samples
        .iter()
        .map(|&x| {
            let h = f.apply(x.map(|v| v as f32)).map(f64::from);
            let h64 = c32.apply(x);
            ((h.iter().map(|v| v * v).sum::<f64>()).sqrt() - (h64.iter().map(|v| v * v).sum::<f64>()).sqrt()).abs()
        })
        .fold(0.0, f64::max);
    (spread(&c64, samples), spread(&c32, samples), apply / c64.field)
}

fn simulated(sensor: Sensor, field: f64, seed: u64) -> Vec<[f64; 3]> {
    let settings = Settings {
        sensor,
        field: earth_field(field),
        trajectory: Trajectory::Coverage { coverage: 1.0, samples: 20_000 },
        seed,
        ..Settings::default()
    };
    simulate(&settings).unwrap().samples
}

#[test]
fn the_f32_path_gives_the_f64_cv_within_1_percent_of_the_noise() {
    let mut cases: Vec<(String, Vec<[f64; 3]>)> = LOGS
        .iter()
        .filter(|l| l.source == Source::Repo && l.cv_reference.is_some())
        .map(|l| (l.file.to_string(), l.read()))
        .collect();
    for seed in 1..=3 {
        // A survey fluxgate read through a 24-bit converter over ±100,000 nT (0.012 nT steps).
        let fluxgate = Sensor { lsb: 200_000.0 / f64::from(1u32 << 24), ..Sensor::fluxgate(seed, 0.1) };
        cases.push((format!("24-bit fluxgate, nT, seed {seed}"), simulated(fluxgate, 44_000.0, seed)));
        // A MEMS part in counts, offset five field radii from the origin.
        let mems = Sensor {
            gains: [1.1, 0.92, 1.03],
            angles: [0.03, -0.02, 0.04],
            offset: [1600.0, -1000.0, 800.0], // |b| = 2,040: five radii of 400
            noise: 1.0,
            lsb: 1.0,
            ..Sensor::ideal()
        };
        cases.push((format!("MEMS, counts, offset 5 radii, seed {seed}"), simulated(mems, 400.0, seed)));
    }
    for (name, samples) in &cases {
        let (s64, s32, apply) = compare(samples);
        eprintln!("| {name} | {s64:.6e} | {s32:.6e} | {:+.4} % | {apply:.1e} |", 100.0 * (s32 - s64) / s64);
        assert!((s32 - s64).abs() <= 0.01 * s64, "{name}: f32 std {s32} against f64 {s64}");
        assert!(apply < 1e-6, "{name}: f32 apply off by {apply} of B");
    }
}

/// Every number on the firmware's output line for the `name` path (M row-major, b, B).
fn printed(output: &str, name: &str) -> Vec<f64> {
    let line = output
        .lines()
        .find(|l| l.starts_with(&format!("{name} matrix ")))
        .unwrap_or_else(|| panic!("no {name} line in:\n{output}"));
    line.split_whitespace().filter_map(|w| w.parse::<f64>().ok()).collect()
}

/// The firmware example (`firmware/`, run by scripts/test under QEMU when it can be installed;
/// its output in `$MAGCAL_FIRMWARE_OUTPUT`) prints the host's calibrations of the same samples:
/// the f64 path to 1e-9, the f32 path to the bit-for-bit same f32 arithmetic, to 1e-9 too.
#[test]
#[ignore = "needs the firmware's output under QEMU: scripts/test runs it with --ignored"]
fn the_firmware_under_qemu_prints_the_host_calibration() {
    let path = std::env::var("MAGCAL_FIRMWARE_OUTPUT").expect("MAGCAL_FIRMWARE_OUTPUT: the firmware's output file");
    let output = std::fs::read_to_string(path).unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/sample.csv")).unwrap();
    let samples: Vec<[f32; 3]> = text
        .lines()
        .skip(3)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f32> = l.split(',').map(|s| s.trim().parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let (mut a64, mut a32) = (EllipsoidAccumulator::new(), EllipsoidAccumulatorF32::new());
    for &x in &samples {
        a64.push(x.map(f64::from)).unwrap();
        a32.push(x).unwrap();
    }
    for (name, cal) in [("f64", fit(&a64)), ("f32", fit(&a32.to_f64()))] {
        let want: Vec<f64> = cal.matrix.iter().flatten().chain(&cal.offset).chain([&cal.field]).copied().collect();
        let got = printed(&output, name);
        assert_eq!(got.len(), want.len(), "{name}: {got:?}");
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-9 * w.abs().max(1e-3 * cal.field), "{name}: firmware {g}, host {w}");
        }
    }
    assert!(output.contains("push f32") && output.contains("peak stack"), "{output}");
}
