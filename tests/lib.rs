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

/// The trust study: simulated calibrations whose predicted error over the whole sphere is
/// compared with the true one (tests/uncertainty.rs and `cargo run -p magcal-bench --bin
/// uncertainty-table`).
pub mod trust {
    use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, fibonacci_directions, simulate};
    use magcal_core::{Calibration, Error, Options, calibrate};
    use rand::{RngExt, SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};

    /// The kinds of sensor simulated.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub enum Kind {
        /// A paper-typical survey fluxgate in nT (gains ±0.5 %, < 1°, offsets ±10 nT).
        Fluxgate,
        /// A raw fluxgate chain in nT: gains ±5 %, non-orthogonality up to 3°, offsets ±2,000 nT.
        RawFluxgate,
        /// A MEMS part in counts: a 400-count field, gains ±15 %, non-orthogonality up to 4°,
        /// offsets of up to two field radii, one-count quantisation.
        Mems,
        /// A factory-trimmed MEMS part in counts with hard iron only: equal gains, orthogonal
        /// axes, offsets of up to two field radii (a sphere is the right model).
        HardIron,
    }

    impl Kind {
        /// Every kind.
        pub const ALL: [Kind; 4] = [Kind::Fluxgate, Kind::RawFluxgate, Kind::Mems, Kind::HardIron];

        /// The field magnitude in the sensor's units.
        pub fn field(self) -> f64 {
            match self {
                Kind::Fluxgate | Kind::RawFluxgate => 44_000.0,
                Kind::Mems | Kind::HardIron => 400.0,
            }
        }

        /// A sensor of this kind drawn from `seed`, with white noise σ `noise` (its units).
        pub fn sensor(self, seed: u64, noise: f64) -> Sensor {
            let mut rng = StdRng::seed_from_u64(seed ^ 0x5e45_0a11);
            let mut u = |a: f64| a * (2.0 * rng.random::<f64>() - 1.0);
            match self {
                Kind::Fluxgate => Sensor::fluxgate(seed, noise),
                Kind::RawFluxgate => Sensor {
                    gains: [1.0 + u(0.05), 1.0 + u(0.05), 1.0 + u(0.05)],
                    angles: [u(3.0).to_radians(), u(3.0).to_radians(), u(3.0).to_radians()],
                    offset: [u(2000.0), u(2000.0), u(2000.0)],
                    noise,
                    ..Sensor::ideal()
                },
                Kind::Mems => Sensor {
                    gains: [1.0 + u(0.15), 1.0 + u(0.15), 1.0 + u(0.15)],
                    angles: [u(4.0).to_radians(), u(4.0).to_radians(), u(4.0).to_radians()],
                    offset: [u(800.0), u(800.0), u(800.0)],
                    noise,
                    lsb: 1.0,
                    ..Sensor::ideal()
                },
                Kind::HardIron => Sensor { offset: [u(800.0), u(800.0), u(800.0)], noise, lsb: 1.0, ..Sensor::ideal() },
            }
        }
    }

    /// One simulated calibration problem.
    #[derive(Debug, Clone, Copy)]
    pub struct Case {
        /// Sensor kind.
        pub kind: Kind,
        /// Fraction of the sphere covered (a uniform cap).
        pub coverage: f64,
        /// Samples.
        pub samples: usize,
        /// Noise σ in the sensor's units.
        pub noise: f64,
        /// Correlation length of the noise in samples (first-order low-pass; 0 = white).
        pub correlation: f64,
        /// Seed.
        pub seed: u64,
    }

    /// What a case gives.
    #[derive(Debug, Clone, Copy)]
    pub struct Outcome {
        /// The calibration (or the error it gave).
        pub calibration: Result<Calibration, Error>,
        /// True RMS error of |h_c| − B over the whole sphere (noise-free readings).
        pub true_rms: f64,
        /// The sensor's truth-referenced 95th percentile of |h_c| − B over the whole sphere.
        pub true_p95: f64,
    }

    /// Noise-free readings of `sensor` over `coverage` of the sphere, with noise of σ `sigma` and
    /// correlation length `correlation` samples added in sample order.
    pub fn samples(case: &Case) -> (Sensor, Vec<[f64; 3]>) {
        let b = case.kind.field();
        let sensor = case.kind.sensor(case.seed, 0.0);
        let settings = Settings {
            sensor,
            field: earth_field(b),
            trajectory: Trajectory::Coverage { coverage: case.coverage, samples: case.samples },
            seed: case.seed,
            ..Settings::default()
        };
        let sim = simulate(&settings).expect("valid settings");
        let sigma = case.noise;
        let mut rng = StdRng::seed_from_u64(case.seed ^ 0xc0ff_ee00);
        let normal = Normal::new(0.0, 1.0).expect("unit normal");
        // AR(1) with unit variance: x ← a x + √(1 − a²) ε.
        let a = if case.correlation > 0.0 { (-1.0 / case.correlation).exp() } else { 0.0 };
        let mut state = [0.0f64; 3].map(|_| normal.sample(&mut rng));
        let quantise = matches!(case.kind, Kind::Mems | Kind::HardIron);
        let out = sim
            .samples
            .iter()
            .map(|h| {
                core::array::from_fn(|k| {
                    state[k] = a * state[k] + (1.0 - a * a).sqrt() * normal.sample(&mut rng);
                    let v = h[k] + sigma * state[k];
                    if quantise { v.round() } else { v }
                })
            })
            .collect();
        (sensor, out)
    }

    /// The truth-referenced error of `cal` over 20,000 directions of the whole sphere: RMS and
    /// 95th percentile of |h_c| − B for the noise-free readings of `sensor`.
    pub fn true_error(cal: &Calibration, sensor: &Sensor, field: f64) -> (f64, f64) {
        let mut errors: Vec<f64> = fibonacci_directions(20_000)
            .into_iter()
            .map(|d| {
                let h = cal.apply(sensor.read(d.map(|c| c * field)));
                (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt() - cal.field
            })
            .collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        errors.iter_mut().for_each(|e| *e = e.abs());
        errors.sort_by(f64::total_cmp);
        (rms, errors[errors.len() * 95 / 100])
    }

    /// Runs a case under `options`.
    pub fn run(case: &Case, options: &Options) -> Outcome {
        let (sensor, samples) = samples(case);
        let calibration = calibrate(&samples, options);
        let (true_rms, true_p95) =
            calibration.as_ref().map_or((f64::NAN, f64::NAN), |c| true_error(c, &sensor, case.kind.field()));
        Outcome { calibration, true_rms, true_p95 }
    }

    /// The noise levels of a kind (σ in its units, correlation length in samples): three white,
    /// two correlated.
    pub fn noises(kind: Kind) -> [(f64, f64); 5] {
        let [lo, mid, hi] = match kind {
            Kind::Fluxgate => [0.1, 0.3, 1.0],
            Kind::RawFluxgate => [0.3, 3.0, 30.0],
            Kind::Mems | Kind::HardIron => [1.0, 3.0, 8.0],
        };
        [(lo, 0.0), (mid, 0.0), (hi, 0.0), (mid, 5.0), (mid, 30.0)]
    }

    /// The study's cases: every kind, coverage 10–100 %, 200–50,000 samples, three white noise
    /// levels and two correlated ones ([`noises`]); `per_cell` seeds each.
    pub fn cases(per_cell: u64) -> Vec<Case> {
        let mut out = Vec::new();
        for kind in Kind::ALL {
            for coverage in [0.1, 0.18, 0.26, 0.4, 0.6, 1.0] {
                for samples in [200, 2_000, 50_000] {
                    for (noise, correlation) in noises(kind) {
                        for s in 0..per_cell {
                            let seed = 1 + s + 1000 * out.len() as u64;
                            out.push(Case { kind, coverage, samples, noise, correlation, seed });
                        }
                    }
                }
            }
        }
        out
    }

    /// One case of the study, run with the automatic fit kind and with each fixed kind.
    #[derive(Debug, Clone, Copy)]
    pub struct Row {
        /// The case.
        pub case: Case,
        /// The automatic fit's true RMS error over the whole sphere.
        pub true_rms: f64,
        /// Its predicted RMS error.
        pub predicted: f64,
        /// Whether the prediction was trusted.
        pub trusted: bool,
        /// Whether it carries a warning (any), and a refusal (above tolerance or unknown).
        pub warned: bool,
        /// Refused unless forced.
        pub refused: bool,
        /// The tolerance it was judged against.
        pub tolerance: f64,
        /// The kind auto chose.
        pub chosen: magcal_core::FitKind,
        /// True RMS error of each fixed kind (offset, diagonal, full); NaN where it did not fit.
        pub fixed: [f64; 3],
    }

    /// Runs every case of [`cases`]`(per_cell)`; cases that do not calibrate are left out.
    pub fn study(per_cell: u64) -> Vec<Row> {
        use magcal_core::{FitChoice, FitKind};
        let mut rows = Vec::new();
        for case in cases(per_cell) {
            let (sensor, x) = samples(&case);
            let field = case.kind.field();
            let Ok(cal) = calibrate(&x, &Options::default()) else { continue };
            let Some(q) = cal.quality else { continue };
            let Some(u) = q.uncertainty else { continue };
            let fixed = [FitKind::Offset, FitKind::Diagonal, FitKind::Full].map(|k| {
                calibrate(&x, &Options { fit: FitChoice::from(k), ..Options::default() })
                    .map_or(f64::NAN, |c| true_error(&c, &sensor, field).0)
            });
            rows.push(Row {
                case,
                true_rms: true_error(&cal, &sensor, field).0,
                predicted: u.rms,
                trusted: u.trusted(),
                warned: !q.warnings.is_empty(),
                refused: q.warnings.refusal().is_some(),
                tolerance: q.tolerance.unwrap_or(f64::NAN),
                chosen: cal.fit,
                fixed,
            });
        }
        rows
    }

    /// One configuration of the study (a sensor kind, coverage and length; its noise levels and
    /// seeds pooled): the expected error of the automatic kind against each fixed kind.
    #[derive(Debug, Clone, Copy)]
    pub struct Configuration {
        /// Sensor kind.
        pub kind: Kind,
        /// Fraction of the sphere covered.
        pub coverage: f64,
        /// Samples.
        pub samples: usize,
        /// Accepted draws pooled.
        pub draws: usize,
        /// RMS over those draws of the automatic kind's true error, in units of each draw's σ.
        pub auto: f64,
        /// The same for each fixed kind (offset, diagonal, full); infinite if one did not fit.
        pub fixed: [f64; 3],
    }

    impl Configuration {
        /// The automatic kind's expected error over the best fixed kind's.
        pub fn versus_best(&self) -> f64 {
            self.auto / self.fixed.iter().copied().fold(f64::INFINITY, f64::min)
        }
    }

    /// The study's accepted draws grouped by configuration. A selection rule is judged by its
    /// expected error, not per draw: on one draw a richer kind than the sensor's can be luckier
    /// than the right one, which no rule that picks the right kind can match.
    pub fn configurations(rows: &[Row]) -> Vec<Configuration> {
        let mut out: Vec<Configuration> = Vec::new();
        for r in rows.iter().filter(|r| !r.refused) {
            let c = r.case;
            let i =
                match out.iter().position(|g| g.kind == c.kind && g.coverage == c.coverage && g.samples == c.samples) {
                    Some(i) => i,
                    None => {
                        out.push(Configuration {
                            kind: c.kind,
                            coverage: c.coverage,
                            samples: c.samples,
                            draws: 0,
                            auto: 0.0,
                            fixed: [0.0; 3],
                        });
                        out.len() - 1
                    }
                };
            let g = &mut out[i];
            g.draws += 1;
            g.auto += (r.true_rms / c.noise).powi(2);
            for (sum, e) in g.fixed.iter_mut().zip(r.fixed) {
                *sum += if e.is_finite() { (e / c.noise).powi(2) } else { f64::INFINITY };
            }
        }
        for g in &mut out {
            g.auto = (g.auto / g.draws as f64).sqrt();
            g.fixed = g.fixed.map(|s| (s / g.draws as f64).sqrt());
        }
        out
    }

    /// The study's summary table (markdown), per sensor kind and overall.
    pub fn table(rows: &[Row]) -> String {
        let mut out = String::from(
            "| sensor | calibrations | flagged uncertain | median predicted / true | true > 3× predicted, of the unflagged | accepted | true > 3× tolerance, accepted without a warning | auto > 1.1× the best fixed kind, of the accepted | configurations where auto's expected error > 1.1× the best fixed kind's | median auto / best fixed | auto chose offset or diagonal |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        let mut line = |name: &str, sel: &dyn Fn(&Row) -> bool| {
            let r: Vec<&Row> = rows.iter().filter(|r| sel(r)).collect();
            let median = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
            };
            let best = |r: &Row| r.fixed.iter().copied().filter(|x| x.is_finite()).fold(f64::INFINITY, f64::min);
            let unflagged: Vec<_> = r.iter().filter(|r| r.trusted).collect();
            let under = unflagged.iter().filter(|r| r.true_rms > 3.0 * r.predicted).count();
            let silent = r.iter().filter(|r| r.true_rms > 3.0 * r.tolerance && !r.warned).count();
            let accepted: Vec<_> = r.iter().filter(|r| !r.refused).collect();
            let worse = accepted.iter().filter(|r| r.true_rms > 1.1 * best(r)).count();
            let poorer = r.iter().filter(|r| r.chosen != magcal_core::FitKind::Full).count();
            let own: Vec<Row> = r.iter().map(|r| **r).collect();
            let groups = configurations(&own);
            let worse_groups = groups.iter().filter(|g| g.versus_best() > 1.1).count();
            out += &format!(
                "| {name} | {} | {} | {:.2} | {:.1} % | {} | {silent} | {worse} | {worse_groups} of {} | {:.2} | {poorer} |\n",
                r.len(),
                r.len() - unflagged.len(),
                median(r.iter().map(|r| r.predicted / r.true_rms).collect()),
                100.0 * under as f64 / unflagged.len().max(1) as f64,
                accepted.len(),
                groups.len(),
                median(r.iter().map(|r| r.true_rms / best(r)).collect()),
            );
        };
        for kind in Kind::ALL {
            line(&format!("{kind:?}"), &|r| r.case.kind == kind);
        }
        line("all", &|_| true);
        out
    }
}
