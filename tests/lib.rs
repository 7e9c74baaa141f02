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

/// The real logs: those of `tests/data/real` (sources and licences in its README), and those
/// read from the shared data beside the repository (`../shared/data/real`, or the folder that
/// `MAGCAL_SHARED_DATA` names), whose licences forbid copying them here.
pub mod real {
    use std::path::PathBuf;

    /// Where a log is kept.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Source {
        /// In the repository, `tests/data/real`.
        Repo,
        /// Only in the shared data beside the repository (never copied into it).
        Shared,
    }

    /// One log: where its magnetometer columns are, and the cv (std/mean of |h_c|) a careful
    /// full fit reaches, or `None` for logs unfit for calibration.
    #[derive(Debug, Clone, Copy)]
    pub struct RealLog {
        /// Path under the source's folder.
        pub file: &'static str,
        /// Where the file is kept.
        pub source: Source,
        /// Lines before the first data row.
        pub skip: usize,
        /// 0-based magnetometer columns.
        pub columns: [usize; 3],
        /// The data rows used (0-based, end excluded), `None` for all: a segment of a longer
        /// recording.
        pub rows: Option<[usize; 2]>,
        /// The cv a careful fit reaches (from the data's README), or None: "refuse".
        pub cv_reference: Option<f64>,
    }

    const fn log(file: &'static str, skip: usize, columns: [usize; 3], cv_reference: Option<f64>) -> RealLog {
        RealLog { file, source: Source::Repo, skip, columns, rows: None, cv_reference }
    }

    const fn shared(file: &'static str, skip: usize, columns: [usize; 3], cv_reference: Option<f64>) -> RealLog {
        RealLog { source: Source::Shared, ..log(file, skip, columns, cv_reference) }
    }

    /// Every real log.
    pub const LOGS: [RealLog; 12] = [
        log("qmc5883l-tomisuarez/filtered_raw_data.csv", 3, [0, 1, 2], Some(0.0280)),
        log("qmc5883l-tomisuarez/noisy_raw_data.csv", 3, [0, 1, 2], Some(0.0619)),
        log("ck-explorer/acc_mag_log.csv", 1, [3, 4, 5], Some(0.0126)),
        log("broad-03/slow_rotation_C.csv", 1, [1, 2, 3], Some(0.0168)),
        log("bazhin/mag_out.txt", 0, [0, 1, 2], Some(0.0206)),
        log("wagonwheel_magcal/data.csv", 0, [1, 2, 3], Some(0.0240)),
        shared("freeimu_updates_gui/magn.txt", 0, [0, 1, 2], Some(0.0259)),
        shared("hightower70_magcal/mag.txt", 0, [0, 1, 2], Some(0.0175)),
        // The logger's clean hand tumble; the rest of the file mixes dwells and a distorted field.
        RealLog {
            rows: Some([16_000, 18_500]),
            ..shared("twlogger_lsm303/T1D0711-00.CSV", 1, [7, 8, 9], Some(0.0234))
        },
        log("xio-fusion/sensor_data.csv", 1, [7, 8, 9], None),
        log("px4-stationary/vehicle_magnetometer_0.csv", 1, [1, 2, 3], None),
        shared("freeimu_updates_tempdrift/Tempdata01-02-14.csv", 1, [6, 7, 8], None),
    ];

    /// The logs whose files are here: every repository log, and the shared ones when the shared
    /// data is beside the repository (each missing one is named on stderr).
    pub fn available() -> Vec<RealLog> {
        LOGS.iter()
            .copied()
            .filter(|l| {
                let here = l.path().is_file();
                if !here {
                    eprintln!("{}: not found at {} (shared data absent): left out", l.file, l.path().display());
                }
                here
            })
            .collect()
    }

    /// The folder of the shared logs.
    pub fn shared_folder() -> PathBuf {
        match std::env::var_os("MAGCAL_SHARED_DATA") {
            Some(dir) => PathBuf::from(dir),
            None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/real"),
        }
    }

    impl RealLog {
        /// The file's path.
        pub fn path(&self) -> PathBuf {
            match self.source {
                Source::Repo => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/real").join(self.file),
                Source::Shared => shared_folder().join(self.file),
            }
        }

        /// A short name: the folder.
        pub fn name(&self) -> &'static str {
            self.file.rsplit_once(".").map_or(self.file, |(stem, _)| stem)
        }

        /// The samples, read with a minimal reader (commas, or else whitespace), independent of
        /// the CLI's.
        pub fn read(&self) -> Vec<[f64; 3]> {
            let path = self.path();
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let rows = text.lines().skip(self.skip).filter(|l| !l.trim().is_empty());
            let [start, end] = self.rows.unwrap_or([0, usize::MAX]);
            rows.skip(start)
                .take(end - start)
                .map(|l| {
                    let fields: Vec<&str> =
                        if l.contains(',') { l.split(',').collect() } else { l.split_whitespace().collect() };
                    self.columns
                        .map(|c| fields[c].trim().parse().unwrap_or_else(|e| panic!("{}: {l:?}: {e}", self.file)))
                })
                .collect()
        }
    }
}

/// The README's Rust snippets, compiled and run as doctests by `cargo test`.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeSnippets;

/// The Rust snippets of docs/rust.md, likewise.
#[doc = include_str!("../docs/rust.md")]
#[cfg(doctest)]
pub struct RustPageSnippets;

/// The trust study: simulated calibrations whose predicted error over the whole sphere is
/// compared with the true one (tests/uncertainty.rs and `cargo run -p magcal-studies --bin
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
        /// The MEMS part with what the real logs showed ([`REAL_MISFIT`], [`REST`]): a smooth
        /// misfit of spherical-harmonic degrees 3–4 no ellipsoid follows, and a rest at the
        /// start, in one orientation, where the field is weaker.
        RealMems,
    }

    /// The RMS over the sphere of [`Kind::RealMems`]'s radial misfit, as a fraction of B: the
    /// degree 3–4 part of the real logs' residuals after a full fit is 0.3–1.5 % of B (broad-03
    /// 0.43 %, ck-explorer 0.33 %, the noisy QMC5883L 0.63 %, hightower70 0.86 %, WagonWheel
    /// 1.46 %); the middle of that range.
    pub const REAL_MISFIT: f64 = 0.006;

    /// [`Kind::RealMems`]'s rest: the fraction of its samples, first, read in the first
    /// orientation, and how much weaker the field is there (WagonWheel's robot rests for a third
    /// of its log where the field is 1.4 % weaker; broad-03 rests for 41 % of its samples).
    pub const REST: (f64, f64) = (0.25, 0.015);

    impl Kind {
        /// Every kind.
        pub const ALL: [Kind; 5] = [Kind::Fluxgate, Kind::RawFluxgate, Kind::Mems, Kind::HardIron, Kind::RealMems];
        /// The kinds whose figures tests/uncertainty.rs holds: the prediction does not yet hold
        /// on [`Kind::RealMems`] (docs/trust.md's table says by how much).
        pub const HELD: [Kind; 4] = [Kind::Fluxgate, Kind::RawFluxgate, Kind::Mems, Kind::HardIron];

        /// The field magnitude in the sensor's units.
        pub fn field(self) -> f64 {
            match self {
                Kind::Fluxgate | Kind::RawFluxgate => 44_000.0,
                Kind::Mems | Kind::HardIron | Kind::RealMems => 400.0,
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
                Kind::Mems | Kind::RealMems => Sensor {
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
        let quantise = matches!(case.kind, Kind::Mems | Kind::HardIron | Kind::RealMems);
        let mut raw = sim.samples.clone();
        if case.kind == Kind::RealMems {
            real_effects(&mut raw, &sensor, b, case.seed);
        }
        let out = raw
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

    /// [`Kind::RealMems`]'s effects on its noise-free readings: the field along each reading's
    /// direction u scaled by 1 + m(u) (m a random combination of the spherical harmonics of
    /// degrees 3 and 4, `magcal_core::uncertainty::harmonics`, whose RMS over the sphere is
    /// [`REAL_MISFIT`]), then the first [`REST`] share of the samples replaced by the
    /// first orientation's reading in a weaker field.
    fn real_effects(raw: &mut [[f64; 3]], sensor: &Sensor, field: f64, seed: u64) {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x0d15_7a11);
        let normal = Normal::new(0.0, 1.0).expect("unit normal");
        let c: Vec<f64> = (0..16).map(|_| normal.sample(&mut rng)).collect();
        let m = |u: [f64; 3]| magcal_core::uncertainty::harmonics(u).iter().zip(&c).map(|(h, c)| h * c).sum::<f64>();
        let lattice = fibonacci_directions(4_000);
        let rms = (lattice.iter().map(|&u| m(u).powi(2)).sum::<f64>() / lattice.len() as f64).sqrt();
        let truth = sensor.truth(field).expect("an invertible sensor");
        let b = sensor.offset;
        for h in raw.iter_mut() {
            let v = truth.apply(*h);
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let scale = 1.0 + REAL_MISFIT * m(v.map(|x| x / n)) / rms;
            *h = core::array::from_fn(|k| b[k] + (h[k] - b[k]) * scale);
        }
        let rest = (REST.0 * raw.len() as f64) as usize;
        let first = raw[0];
        for h in raw.iter_mut().take(rest) {
            *h = core::array::from_fn(|k| b[k] + (first[k] - b[k]) * (1.0 - REST.1));
        }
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
            Kind::Mems | Kind::HardIron | Kind::RealMems => [1.0, 3.0, 8.0],
        };
        [(lo, 0.0), (mid, 0.0), (hi, 0.0), (mid, 5.0), (mid, 30.0)]
    }

    /// The study's cases: each of `kinds`, coverage 10–100 %, 200–50,000 samples, three white
    /// noise levels and two correlated ones ([`noises`]); `per_cell` seeds each.
    pub fn cases(per_cell: u64, kinds: &[Kind]) -> Vec<Case> {
        let mut out = Vec::new();
        for &kind in kinds {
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

    /// Runs every case of [`cases`]`(per_cell, kinds)`; cases that do not calibrate are left out.
    pub fn study(per_cell: u64, kinds: &[Kind]) -> Vec<Row> {
        use magcal_core::{FitChoice, FitKind};
        let mut rows = Vec::new();
        for case in cases(per_cell, kinds) {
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
        for kind in Kind::ALL.into_iter().filter(|&k| rows.iter().any(|r| r.case.kind == k)) {
            line(&format!("{kind:?}"), &|r| r.case.kind == kind);
        }
        line("all held (every kind but RealMems)", &|r| Kind::HELD.contains(&r.case.kind));
        out
    }
}

/// The real-log hold-out study: how far the trust figures hold on recordings nobody simulated.
/// Each whole-sphere log of [`real`] is calibrated whole (the reference, a full fit); its
/// samples are cut into spherical caps in the reference's calibrated directions (centres ±x, ±y,
/// ±z; caps of 60, 40, 26 and 15 % of the sphere) and each cap is calibrated alone with the
/// defaults. A cap's true error is that of its calibration over the whole sphere against the
/// reference (readings made from the reference at 5,000 directions; |h_c| − B with the cap's own
/// B), and, from the real samples, the excess residual of those outside the cap over the
/// reference's own residual there. tests/holdout.rs holds its figures; `cargo run --release -p
/// magcal-studies --bin holdout-table` prints them.
pub mod holdout {
    use magcal_core::simulation::fibonacci_directions;
    use magcal_core::{Calibration, FitChoice, FitKind, Options, calibrate};

    use crate::real::RealLog;

    /// Cap sizes, as fractions of the sphere.
    pub const FRACTIONS: [f64; 4] = [0.60, 0.40, 0.26, 0.15];
    /// Cap centres in the reference's calibrated frame.
    pub const CENTRES: [[f64; 3]; 6] =
        [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]];
    /// Directions of the whole sphere the true error is measured over.
    pub const JUDGE_DIRECTIONS: usize = 5_000;
    /// Fewest samples a cap needs to be calibrated.
    pub const MIN_CAP_SAMPLES: usize = 30;

    /// A validation of a cap's calibration (the cap's samples, the calibration): its score, the
    /// calibration flagged when it is above `validation::MISSED_BY`; `None` for no verdict.
    pub type Validator = dyn Fn(&[[f64; 3]], &Calibration) -> Option<f64>;

    /// What the defaults did with a cap.
    #[derive(Debug, Clone, PartialEq)]
    pub enum Verdict {
        /// Calibrated without a refusal.
        Accepted,
        /// Calibrated with a refusal (what `--force` would override): its words.
        Refused(String),
        /// No calibration even with `--force`: the error's words.
        Failed(String),
    }

    /// One cap of one log.
    #[derive(Debug, Clone)]
    pub struct CapRow {
        /// The log's short name.
        pub log: &'static str,
        /// Index into [`CENTRES`].
        pub centre: usize,
        /// Cap size (fraction of the sphere).
        pub fraction: f64,
        /// Samples in the cap.
        pub samples: usize,
        /// What the defaults did.
        pub verdict: Verdict,
        /// Predicted RMS error over the whole sphere (NaN when there is none).
        pub predicted: f64,
        /// Its upper bound, what acceptance is judged by (NaN when there is none).
        pub upper: f64,
        /// The prediction carries no doubt.
        pub trusted: bool,
        /// Any warning at all (low coverage, doubt, tolerance, …).
        pub warned: bool,
        /// The tolerance it was judged against (sample units).
        pub tolerance: f64,
        /// The kind auto chose.
        pub fit: Option<FitKind>,
        /// The coverage the calibration reported.
        pub coverage: f64,
        /// True error over the whole sphere against the reference.
        pub true_sphere: f64,
        /// Excess RMS residual of the real samples outside the cap.
        pub true_outside: f64,
        /// The mean of the error over the whole sphere (its level).
        pub true_level: f64,
        /// The validation's score (None: not run or not possible).
        pub held_out: Option<f64>,
        /// Whether an offset or diagonal fit calibrates a cap that failed.
        pub poorer_fits: bool,
    }

    impl CapRow {
        /// Predicted over true error (over the whole sphere).
        pub fn ratio(&self) -> f64 {
            self.predicted / self.true_sphere
        }
        /// Accepted without `--force`.
        pub fn accepted(&self) -> bool {
            self.verdict == Verdict::Accepted
        }
        /// Whether the validation flagged the calibration (None: not run or not possible).
        pub fn flagged(&self) -> Option<bool> {
            self.held_out.map(|r| r > magcal_core::validation::MISSED_BY)
        }
    }

    /// |h_c| − B of `cal` for raw reading `h`.
    fn residual(cal: &Calibration, h: [f64; 3]) -> f64 {
        let v = cal.apply(h);
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() - cal.field
    }

    /// The RMS over the whole sphere of |h_c| − B under `cal` for the readings that `reference`
    /// maps onto its sphere.
    pub fn sphere_error(cal: &Calibration, reference: &Calibration) -> f64 {
        sphere_errors(cal, reference).0
    }

    /// [`sphere_error`] and the mean of |h_c| − B over the sphere (the level).
    pub fn sphere_errors(cal: &Calibration, reference: &Calibration) -> (f64, f64) {
        let m = reference.matrix;
        let inv = invert(m);
        let sum = fibonacci_directions(JUDGE_DIRECTIONS)
            .into_iter()
            .map(|u| {
                let w = u.map(|c| c * reference.field);
                let h: [f64; 3] = core::array::from_fn(|r| {
                    inv[r][0] * w[0] + inv[r][1] * w[1] + inv[r][2] * w[2] + reference.offset[r]
                });
                let e = residual(cal, h);
                [e * e, e]
            })
            .fold([0.0, 0.0], |a, b| [a[0] + b[0], a[1] + b[1]]);
        ((sum[0] / JUDGE_DIRECTIONS as f64).sqrt(), sum[1] / JUDGE_DIRECTIONS as f64)
    }

    fn invert(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
        let c = |r: usize, k: usize| {
            let (r1, r2, k1, k2) = ((r + 1) % 3, (r + 2) % 3, (k + 1) % 3, (k + 2) % 3);
            m[r1][k1] * m[r2][k2] - m[r1][k2] * m[r2][k1]
        };
        let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
        core::array::from_fn(|r| core::array::from_fn(|k| c(k, r) / det))
    }

    /// The reference calibration of a whole log: a full fit, its samples' calibrated directions.
    pub fn reference(samples: &[[f64; 3]]) -> Calibration {
        calibrate(samples, &Options { fit: FitChoice::from(FitKind::Full), ..Options::default() })
            .expect("a whole-sphere log calibrates")
    }

    /// Every cap of one log, each calibrated under `options`, validated by `validate`.
    pub fn caps(log: &RealLog, options: &Options, validate: &Validator) -> Vec<CapRow> {
        let samples = log.read();
        let reference = reference(&samples);
        let directions: Vec<[f64; 3]> = samples
            .iter()
            .map(|&h| {
                let v = reference.apply(h);
                let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                v.map(|c| c / n)
            })
            .collect();
        let mut rows = Vec::new();
        for &fraction in &FRACTIONS {
            // A cap of fraction f of the sphere: the directions within angle θ of its centre,
            // (1 − cos θ) / 2 = f.
            let min_cos = 1.0 - 2.0 * fraction;
            for (centre, c) in CENTRES.iter().enumerate() {
                let inside = |d: &[f64; 3]| d[0] * c[0] + d[1] * c[1] + d[2] * c[2] >= min_cos;
                let cap: Vec<[f64; 3]> =
                    samples.iter().zip(&directions).filter(|(_, d)| inside(d)).map(|(h, _)| *h).collect();
                if cap.len() < MIN_CAP_SAMPLES {
                    continue;
                }
                let outside: Vec<[f64; 3]> =
                    samples.iter().zip(&directions).filter(|(_, d)| !inside(d)).map(|(h, _)| *h).collect();
                rows.push(judge(log.name(), centre, fraction, &cap, &outside, &reference, options, validate));
            }
        }
        rows
    }

    #[allow(clippy::too_many_arguments)]
    fn judge(
        log: &'static str,
        centre: usize,
        fraction: f64,
        cap: &[[f64; 3]],
        outside: &[[f64; 3]],
        reference: &Calibration,
        options: &Options,
        validate: &Validator,
    ) -> CapRow {
        let mut row = CapRow {
            log,
            centre,
            fraction,
            samples: cap.len(),
            verdict: Verdict::Accepted,
            predicted: f64::NAN,
            upper: f64::NAN,
            trusted: false,
            warned: true,
            tolerance: f64::NAN,
            fit: None,
            coverage: f64::NAN,
            true_sphere: f64::NAN,
            true_outside: f64::NAN,
            true_level: f64::NAN,
            held_out: None,
            poorer_fits: false,
        };
        let cal = match calibrate(cap, options) {
            Ok(cal) => cal,
            Err(e) => {
                row.verdict = Verdict::Failed(e.to_string());
                row.poorer_fits = [FitKind::Offset, FitKind::Diagonal]
                    .iter()
                    .any(|&k| calibrate(cap, &Options { fit: FitChoice::from(k), ..*options }).is_ok());
                return row;
            }
        };
        let q = cal.quality.as_ref().expect("measured");
        if let Some(w) = q.warnings.refusal() {
            row.verdict = Verdict::Refused(w.to_string());
        }
        if let Some(u) = q.uncertainty {
            row.predicted = u.rms;
            row.upper = u.upper;
            row.trusted = u.trusted();
        }
        row.warned = !q.warnings.is_empty();
        row.tolerance = q.tolerance.unwrap_or(f64::NAN);
        row.fit = Some(cal.fit);
        row.coverage = q.coverage;
        (row.true_sphere, row.true_level) = sphere_errors(&cal, reference);
        let mean_square = |c: &Calibration| outside.iter().map(|&h| residual(c, h).powi(2)).sum::<f64>();
        let n = outside.len().max(1) as f64;
        row.true_outside = ((mean_square(&cal) - mean_square(reference)) / n).max(0.0).sqrt();
        row.held_out = validate(cap, &cal);
        row
    }

    /// The validation's score of a cap's calibration: how many times their predicted error the
    /// regions held out missed by (`RegionCheck::ratio`; 0 when none can be held out, which is no
    /// evidence against the prediction).
    pub fn validate(cap: &[[f64; 3]], cal: &Calibration) -> Option<f64> {
        let check = magcal_core::validation::hold_out_regions(cap, &Options::default(), cal);
        Some(check.map_or(0.0, |r| r.ratio))
    }

    /// What the validation's score could do at best: over the validated caps, the threshold that
    /// flags at most 20 % of those whose true error is within 1.5× the prediction, and how many
    /// of those above 2× it would then flag: (threshold, flagged, of how many). Any threshold
    /// flags no more of them at that false-alarm rate.
    pub fn validation_reach(rows: &[CapRow]) -> (f64, usize, usize) {
        let known: Vec<&CapRow> = rows.iter().filter(|r| r.predicted.is_finite() && r.held_out.is_some()).collect();
        let score = |r: &&CapRow| r.held_out.unwrap_or(0.0);
        let mut fair: Vec<f64> = known.iter().filter(|r| r.true_sphere <= 1.5 * r.predicted).map(score).collect();
        fair.sort_by(f64::total_cmp);
        // Flagging is "above the threshold": the fair score at rank ⌈0.8 n⌉ lets at most 20 % pass.
        let threshold = fair.get((0.8 * fair.len() as f64).ceil() as usize - 1).copied().unwrap_or(0.0);
        let low: Vec<f64> = known.iter().filter(|r| r.true_sphere > 2.0 * r.predicted).map(score).collect();
        (threshold, low.iter().filter(|&&s| s > threshold).count(), low.len())
    }

    /// What the defaults do with a whole log.
    #[derive(Debug, Clone)]
    pub struct WholeLog {
        /// "accepted", "refused: …" or "failed: …".
        pub verdict: String,
        /// Predicted RMS error over the whole sphere over B (NaN without one).
        pub predicted: f64,
        /// cv of |h_c| in-sample (NaN without a calibration).
        pub cv: f64,
        /// Accepted without `--force`.
        pub accepted: bool,
    }

    /// A whole log calibrated with the defaults.
    pub fn whole(log: &RealLog) -> WholeLog {
        match calibrate(&log.read(), &Options::default()) {
            Err(e) => WholeLog { verdict: format!("failed: {e}"), predicted: f64::NAN, cv: f64::NAN, accepted: false },
            Ok(cal) => {
                let q = cal.quality.expect("measured");
                let refusal = q.warnings.refusal().map(|w| w.to_string());
                WholeLog {
                    accepted: refusal.is_none(),
                    verdict: refusal.map_or("accepted".into(), |w| format!("refused: {w}")),
                    predicted: q.uncertainty.map_or(f64::NAN, |u| u.rms / cal.field),
                    cv: q.after.cv(),
                }
            }
        }
    }

    /// The study's figures over a set of caps.
    #[derive(Debug, Clone, Copy, Default)]
    pub struct Summary {
        /// Caps cut.
        pub caps: usize,
        /// Caps calibrated (with `--force`).
        pub calibrated: usize,
        /// Median predicted / true over the calibrated caps with a prediction.
        pub median_ratio: f64,
        /// Median predicted / true from the samples outside the cap.
        pub median_ratio_outside: f64,
        /// Calibrated with no doubt and no warning, and true > 3× predicted.
        pub silent_under: usize,
        /// Accepted without `--force`.
        pub accepted: usize,
        /// Of those, true error within the tolerance.
        pub accepted_within: usize,
        /// Of those, true > 3× predicted.
        pub accepted_under: usize,
        /// Caps whose true error is above 2× the prediction.
        pub low: usize,
        /// Of those, flagged by the validation.
        pub low_flagged: usize,
        /// Caps whose true error is within 1.5× the prediction.
        pub fair: usize,
        /// Of those, flagged by the validation (false alarms).
        pub fair_flagged: usize,
        /// Caps with no calibration although an offset or diagonal fit calibrates them.
        pub failed_with_poorer: usize,
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.retain(|x| !x.is_nan());
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    }

    /// The figures of `rows`.
    pub fn summary<'a>(rows: impl IntoIterator<Item = &'a CapRow>) -> Summary {
        let rows: Vec<&CapRow> = rows.into_iter().collect();
        let fitted: Vec<&&CapRow> = rows.iter().filter(|r| !matches!(r.verdict, Verdict::Failed(_))).collect();
        let known: Vec<&&&CapRow> = fitted.iter().filter(|r| r.predicted.is_finite()).collect();
        let accepted: Vec<&&&CapRow> = fitted.iter().filter(|r| r.accepted()).collect();
        let validated: Vec<&&&CapRow> = known.iter().copied().filter(|r| r.held_out.is_some()).collect();
        let low: Vec<_> = validated.iter().filter(|r| r.true_sphere > 2.0 * r.predicted).collect();
        let fair: Vec<_> = validated.iter().filter(|r| r.true_sphere <= 1.5 * r.predicted).collect();
        Summary {
            caps: rows.len(),
            calibrated: fitted.len(),
            median_ratio: median(known.iter().map(|r| r.ratio()).collect()),
            median_ratio_outside: median(known.iter().map(|r| r.predicted / r.true_outside).collect()),
            silent_under: fitted.iter().filter(|r| !r.warned && r.true_sphere > 3.0 * r.predicted).count(),
            accepted: accepted.len(),
            accepted_within: accepted.iter().filter(|r| r.true_sphere <= r.tolerance).count(),
            accepted_under: accepted.iter().filter(|r| r.true_sphere > 3.0 * r.predicted).count(),
            low: low.len(),
            low_flagged: low.iter().filter(|r| r.flagged() == Some(true)).count(),
            fair: fair.len(),
            fair_flagged: fair.iter().filter(|r| r.flagged() == Some(true)).count(),
            failed_with_poorer: rows.iter().filter(|r| r.poorer_fits).count(),
        }
    }

    /// `part` of `whole` as a percentage, "—" of nothing.
    fn percent(part: usize, whole: usize) -> String {
        if whole == 0 { "—".into() } else { format!("{:.0} %", 100.0 * part as f64 / whole as f64) }
    }

    /// One markdown table row of a summary.
    pub fn line(name: &str, s: &Summary) -> String {
        format!(
            "| {name} | {} / {} | {:.2} | {:.2} | {} | {} | {} | {} | {} of {} | {} of {} | {} |\n",
            s.calibrated,
            s.caps,
            s.median_ratio,
            s.median_ratio_outside,
            percent(s.silent_under, s.calibrated),
            s.accepted,
            percent(s.accepted_within, s.accepted),
            percent(s.accepted_under, s.accepted),
            s.low_flagged,
            s.low,
            s.fair_flagged,
            s.fair,
            s.failed_with_poorer,
        )
    }

    /// The table header of [`line()`].
    pub const HEADER: &str = "| caps | calibrated / cut | median predicted / true | the same, true from the samples outside | silent true > 3× predicted | accepted | of those, true within the tolerance | of those, true > 3× predicted | validation flagged, of true > 2× predicted | validation flagged, of true ≤ 1.5× predicted (false alarms) | no calibration though offset or diagonal fits |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
}
