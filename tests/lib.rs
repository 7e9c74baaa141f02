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
