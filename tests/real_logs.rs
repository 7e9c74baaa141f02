//! Real logs recorded by others (tests/data/real, sources and licences in its README): each
//! "calibrate" file reaches the cv (std/mean of |h_c|) a careful fit reaches, within 2 %; each
//! "refuse" file is refused with its reason, or calibrated with a warning that says why.
//!
//! The logs are read here with a minimal reader (the CLI's own reader has its own tests and the
//! CLI tests run it on the same files).

use std::path::PathBuf;

use magcal_core::{Error, Options, calibrate};

fn data(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/real").join(path)
}

/// Rows of numbers after `skip` lines, columns `cols`, separated by commas or whitespace.
fn read(path: &str, skip: usize, cols: [usize; 3]) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(data(path)).unwrap();
    text.lines()
        .skip(skip)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split(|c: char| c == ',' || c.is_whitespace()).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect();
            cols.map(|c| f[c])
        })
        .collect()
}

/// (file, lines before the data, magnetometer columns, the cv a careful fit reaches).
const CALIBRATE: [(&str, usize, [usize; 3], f64); 5] = [
    ("qmc5883l-tomisuarez/filtered_raw_data.csv", 3, [0, 1, 2], 0.0280),
    ("qmc5883l-tomisuarez/noisy_raw_data.csv", 3, [0, 1, 2], 0.0619),
    ("ck-explorer/acc_mag_log.csv", 1, [3, 4, 5], 0.0126),
    ("broad-03/slow_rotation_C.csv", 1, [1, 2, 3], 0.0168),
    ("bazhin/mag_out.txt", 0, [0, 1, 2], 0.0206),
];

#[test]
fn calibrate_files_reach_the_reference_cv() {
    for (file, skip, cols, cv_ref) in CALIBRATE {
        let samples = read(file, skip, cols);
        let cal = calibrate(&samples, &Options::default()).unwrap_or_else(|e| panic!("{file}: {e}"));
        let q = cal.quality.unwrap();
        let cv = q.after.cv();
        eprintln!("{file}: cv {:.4}% (reference {:.2}%), coverage {:.0}%", 100.0 * cv, 100.0 * cv_ref, 100.0 * q.coverage);
        // The reference is rounded to 0.01 %: allow that rounding on top of the 2 %.
        assert!(cv <= cv_ref * 1.02 + 0.00005, "{file}: cv {cv} against {cv_ref}");
        assert!(q.warnings.is_empty(), "{file}: {:?}", q.warnings);
    }
}

#[test]
fn refuse_files_are_refused_with_their_reason() {
    for (file, skip, cols) in [
        ("xio-fusion/sensor_data.csv", 1, [7, 8, 9]),
        ("px4-stationary/vehicle_magnetometer_0.csv", 1, [1, 2, 3]),
    ] {
        let samples = read(file, skip, cols);
        match calibrate(&samples, &Options::default()) {
            Err(e @ Error::NotAnEllipsoid { coverage: Some(c), .. }) => {
                assert!(c < 0.5, "{file}: {e}");
                assert!(e.to_string().contains("% of the sphere"), "{e}");
            }
            Err(e) => assert!(matches!(e, Error::Degenerate { .. }), "{file}: unexpected {e}"),
            Ok(cal) => assert!(cal.quality.unwrap().warnings.low_coverage(), "{file}: calibrated without a warning"),
        }
    }
}
