//! `magcal-cli simulate`: a seeded simulated rotation written as a log, with its truth beside it.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use magcal_core::document::{self, CalibrationDocument};
use magcal_core::simulation::{Scenario, simulate};

use crate::cli::help;
use magcal_io::output::{self, AtomicFile};

/// Options of `magcal-cli simulate`; every default is the core's (`Scenario::DEFAULT`).
#[derive(clap::Args)]
pub struct SimulateArgs {
    #[arg(long, conflicts_with = "duration", help = help("Fraction of the sphere's area covered uniformly (static orientations, low-discrepancy)", D.coverage))]
    coverage: Option<f64>,
    #[arg(long, conflicts_with = "duration", help = help("Number of samples of a coverage run", D.samples))]
    samples: Option<usize>,
    /// Duration in seconds of a hand-like tumbling run (instead of a coverage run).
    #[arg(long)]
    duration: Option<f64>,
    #[arg(long, requires = "duration", help = help("Angular speed of the tumbling, revolutions per second", D.rotation))]
    rotation: Option<f64>,
    #[arg(long, help = help("White noise sigma per axis, nT", D.noise))]
    noise: Option<f64>,
    #[arg(long, help = help("ADC sample rate, Hz", D.rate))]
    rate: Option<f64>,
    /// Sensor bandwidth (first-order), Hz; none by default.
    #[arg(long)]
    bandwidth: Option<f64>,
    /// Quantisation step, nT; none by default.
    #[arg(long)]
    lsb: Option<f64>,
    #[arg(long, help = help("Field magnitude |B|, nT (inclined 60 degrees down)", D.field))]
    field: Option<f64>,
    #[arg(long, help = help("Seed of the sensor's errors, the trajectory and the noise", D.seed))]
    seed: Option<u64>,
    /// Output log: FILE.csv (columns t_s,x_nT,y_nT,z_nT) or FILE.mcap (sensor_msgs/msg/MagneticField on
    /// /imu/mag, in tesla). The truth goes to FILE's stem + .truth.json.
    #[arg(short, long)]
    output: PathBuf,
}

const D: Scenario = Scenario::DEFAULT;

/// Runs the simulation and writes the log and its truth.
impl SimulateArgs {
    /// The log and its truth beside it: both claimed before either is written.
    pub(crate) fn files(&self) -> crate::files::Files {
        crate::files::Files { inputs: Vec::new(), outputs: vec![self.output.clone(), truth_path(&self.output)] }
    }
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    let ext = args.output.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "csv" && ext != "mcap" {
        bail!("{}: unsupported output format {ext:?}: expected a .csv or .mcap file", args.output.display());
    }
    let scenario = Scenario {
        coverage: args.coverage.unwrap_or(D.coverage),
        samples: args.samples.unwrap_or(D.samples),
        duration: args.duration.or(D.duration),
        rotation: args.rotation.unwrap_or(D.rotation),
        noise: args.noise.unwrap_or(D.noise),
        rate: args.rate.unwrap_or(D.rate),
        bandwidth: args.bandwidth.or(D.bandwidth),
        lsb: args.lsb.or(D.lsb),
        field: args.field.unwrap_or(D.field),
        seed: args.seed.unwrap_or(D.seed),
    };
    let settings = scenario.settings();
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
        magcal_io::log::mcap::write(&args.output, &stamps, "magcal_sim", &tesla, "/imu/mag", None)?;
    } else {
        let mut log = AtomicFile::create(&args.output)?;
        {
            let mut w = csv::Writer::from_writer(&mut log);
            w.write_record(["t_s", "x_nT", "y_nT", "z_nT"])?;
            for (t, x) in sim.time.iter().zip(&sim.samples) {
                w.serialize((t, x[0], x[1], x[2]))?;
            }
            w.flush()?;
        }
        log.flush()?;
        log.commit()?;
    }
    output::write_atomically(&truth_path, truth.to_json()?.as_bytes())?;
    let mut err = std::io::stderr().lock();
    let _ = writeln!(
        err,
        "{}: {} samples at {} Hz; truth in {}",
        args.output.display(),
        sim.samples.len(),
        settings.rate,
        truth_path.display()
    );
    Ok(())
}

/// FILE.csv → FILE.truth.json
fn truth_path(log: &Path) -> PathBuf {
    let stem = log.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    log.with_file_name(format!("{stem}.truth.json"))
}
