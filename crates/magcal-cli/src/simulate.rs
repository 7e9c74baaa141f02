//! `magcal-cli simulate`: a seeded simulated rotation written as a log, with its truth beside it.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use magcal_core::document::{self, CalibrationDocument};
use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, simulate};

use crate::output::{self, AtomicFile};

/// Options of `magcal-cli simulate`.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Fraction of the sphere's area covered uniformly (static orientations, low-discrepancy).
    #[arg(long, conflicts_with = "duration")]
    coverage: Option<f64>,
    /// Number of samples of a coverage run.
    #[arg(long, default_value_t = 20_000, conflicts_with = "duration")]
    samples: usize,
    /// Duration in seconds of a hand-like tumbling run (instead of a coverage run).
    #[arg(long)]
    duration: Option<f64>,
    /// Angular speed of the tumbling, revolutions per second.
    #[arg(long, default_value_t = 1.0, requires = "duration")]
    rotation: f64,
    /// White noise σ per axis, nT.
    #[arg(long, default_value_t = 0.1)]
    noise: f64,
    /// ADC sample rate, Hz.
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    /// Sensor bandwidth (first-order), Hz; none by default.
    #[arg(long)]
    bandwidth: Option<f64>,
    /// Quantisation step, nT; none by default.
    #[arg(long)]
    lsb: Option<f64>,
    /// Field magnitude |B|, nT (inclined 60° down).
    #[arg(long, default_value_t = 44_000.0)]
    field: f64,
    /// Seed of the sensor's errors, the trajectory and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output log: FILE.csv (columns t,x,y,z, nT) or FILE.mcap (sensor_msgs/msg/MagneticField on
    /// /imu/mag, in tesla). The truth goes to FILE's stem + .truth.json.
    #[arg(short, long)]
    output: PathBuf,
}

/// Runs the simulation and writes the log and its truth.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let ext = args.output.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "csv" && ext != "mcap" {
        bail!("{}: unsupported output format {ext:?}: expected a .csv or .mcap file", args.output.display());
    }
    let sensor = Sensor {
        bandwidth: args.bandwidth.unwrap_or(f64::INFINITY),
        lsb: args.lsb.unwrap_or(0.0),
        ..Sensor::fluxgate(args.seed, args.noise)
    };
    let trajectory = match args.duration {
        Some(duration) => Trajectory::Tumble { rev_per_s: args.rotation, duration },
        None => Trajectory::Coverage { coverage: args.coverage.unwrap_or(1.0), samples: args.samples },
    };
    let settings = Settings { sensor, field: earth_field(args.field), trajectory, rate: args.rate, seed: args.seed };
    let sim = simulate(&settings).context("cannot simulate")?;

    let truth_path = truth_path(&args.output);
    // The truth is in the log's units: nT in CSV, tesla in MCAP (ROS MagneticField).
    let mut truth_cal = sim.truth;
    let units = if ext == "mcap" {
        truth_cal.offset = truth_cal.offset.map(|b| b * 1e-9);
        truth_cal.field *= 1e-9;
        "T"
    } else {
        "nT"
    };
    let mut truth = CalibrationDocument::new(&truth_cal, Some(units.into()));
    truth.simulation = Some(document::simulation_settings(&settings));
    if ext == "mcap" {
        let stamps: Vec<i64> = sim.time.iter().map(|t| (t * 1e9).round() as i64).collect();
        let tesla: Vec<[f64; 3]> = sim.samples.iter().map(|v| v.map(|c| c * 1e-9)).collect();
        crate::log::mcap::write(&args.output, &stamps, "magcal_sim", &tesla, "/imu/mag", None)?;
    } else {
        let mut log = AtomicFile::create(&args.output)?;
        {
            let mut w = csv::Writer::from_writer(&mut log);
            w.write_record(["t", "x", "y", "z"])?;
            for (t, x) in sim.time.iter().zip(&sim.samples) {
                w.serialize((t, x[0], x[1], x[2]))?;
            }
            w.flush()?;
        }
        log.flush()?;
        log.commit()?;
    }
    output::write_atomically(&truth_path, truth.to_json().as_bytes())?;
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "{}: {} samples at {} Hz; truth in {}", args.output.display(), sim.samples.len(), args.rate, truth_path.display());
    Ok(())
}

/// FILE.csv → FILE.truth.json
fn truth_path(log: &Path) -> PathBuf {
    let stem = log.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    log.with_file_name(format!("{stem}.truth.json"))
}
