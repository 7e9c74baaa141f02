//! Helpers shared by the end-to-end tests and the benchmarks.

use magcal_core::simulation::{Sensor, Settings, Simulation, Trajectory, earth_field, simulate};

/// A paper-typical fluxgate (seeded) in a 44,000 nT field, read in `n` directions spread
/// uniformly over `coverage` of the sphere, with noise σ (nT).
pub fn fluxgate_run(seed: u64, noise: f64, coverage: f64, n: usize) -> (Sensor, Simulation) {
    let settings = Settings {
        sensor: Sensor::fluxgate(seed, noise),
        field: earth_field(FIELD),
        trajectory: Trajectory::Coverage { coverage, samples: n },
        seed,
        ..Settings::default()
    };
    (settings.sensor, simulate(&settings).expect("valid settings"))
}

/// The Earth field of the paper's experiments, nT.
pub const FIELD: f64 = 44_000.0;

/// The real logs of `tests/data/real` (sources and licences in its README).
pub mod real {
    use std::path::PathBuf;

    /// One log: where its magnetometer columns are, and the cv (std/mean of |h_c|) a careful
    /// full fit reaches, or `None` for logs unfit for calibration.
    #[derive(Debug, Clone, Copy)]
    pub struct RealLog {
        /// Path under tests/data/real.
        pub file: &'static str,
        /// Lines before the first data row.
        pub skip: usize,
        /// 0-based magnetometer columns.
        pub columns: [usize; 3],
        /// The cv a careful fit reaches (from the data's README), or None: "refuse".
        pub cv_reference: Option<f64>,
    }

    /// Every real log.
    pub const LOGS: [RealLog; 7] = [
        RealLog {
            file: "qmc5883l-tomisuarez/filtered_raw_data.csv",
            skip: 3,
            columns: [0, 1, 2],
            cv_reference: Some(0.0280),
        },
        RealLog {
            file: "qmc5883l-tomisuarez/noisy_raw_data.csv",
            skip: 3,
            columns: [0, 1, 2],
            cv_reference: Some(0.0619),
        },
        RealLog { file: "ck-explorer/acc_mag_log.csv", skip: 1, columns: [3, 4, 5], cv_reference: Some(0.0126) },
        RealLog { file: "broad-03/slow_rotation_C.csv", skip: 1, columns: [1, 2, 3], cv_reference: Some(0.0168) },
        RealLog { file: "bazhin/mag_out.txt", skip: 0, columns: [0, 1, 2], cv_reference: Some(0.0206) },
        RealLog { file: "xio-fusion/sensor_data.csv", skip: 1, columns: [7, 8, 9], cv_reference: None },
        RealLog { file: "px4-stationary/vehicle_magnetometer_0.csv", skip: 1, columns: [1, 2, 3], cv_reference: None },
    ];

    impl RealLog {
        /// The samples, read with a minimal reader (commas or whitespace), independent of the
        /// CLI's.
        pub fn read(&self) -> Vec<[f64; 3]> {
            let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/real").join(self.file);
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            text.lines()
                .skip(self.skip)
                .filter(|l| !l.trim().is_empty())
                .map(|l| {
                    let f: Vec<f64> = l
                        .split(|c: char| c == ',' || c.is_whitespace())
                        .filter(|s| !s.is_empty())
                        .map(|s| s.parse().unwrap())
                        .collect();
                    self.columns.map(|c| f[c])
                })
                .collect()
        }
    }
}

/// The README's Rust snippets, compiled and run as doctests by `cargo test`.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeSnippets;
