//! `magcal-cli`: calibrate three-axis magnetometer logs.
//!
//! Every error ends the program with one line on stderr and exit status 1 (2 for usage errors).

mod apply;
mod export;
mod log;
mod output;
mod report;
mod simulate;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use magcal_core::document::CalibrationDocument;
use indicatif::{ProgressBar, ProgressStyle};
use magcal_core::network::{self, NetworkOptions, Optimizer, Targets};
use magcal_core::{Calibration, FieldReference, FitKind, MatrixForm, Options, Refinement, filter};

#[derive(Parser)]
#[command(name = "magcal-cli", version, about = "In-situ calibration of three-axis magnetometers: h_c = M (h_r - b)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit a calibration to a log of a sensor rotated in a constant field.
    ///
    /// Writes the calibration JSON (h_c = M (h_r - b), column vectors, M row-major) to stdout
    /// or to -o, and a short summary to stderr.
    Calibrate(CalibrateArgs),
    /// Apply a calibration to a log: calibrated vectors and |h_c| as CSV or MCAP.
    Apply(apply::ApplyArgs),
    /// Draw a self-contained HTML report of a calibration on its log.
    Report(report::ReportArgs),
    /// Write a calibration in a firmware-ready form (C header, Rust, JSON, ArduPilot, PX4, MATLAB).
    Export(export::ExportArgs),
    /// Simulate a fluxgate turned in the Earth field: a log with its true calibration beside it.
    Simulate(simulate::SimulateArgs),
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// The log: MCAP (ROS 2 MagneticField or JSON channels), or CSV, semicolon-, tab- or
    /// whitespace-separated text.
    log: PathBuf,
    /// Calibration method: the geometric ellipsoid fit, or the paper's linear network.
    #[arg(long, value_enum, default_value_t = MethodArg::Ellipsoid)]
    method: MethodArg,
    /// Ellipsoid kind: offset (sphere), diagonal (axis-aligned) or full.
    #[arg(long, value_enum, default_value_t = Fit::Full)]
    fit: Fit,
    /// Reference field B, in the log's units (a scalar magnetometer or geomagnetic model value).
    #[arg(long, conflicts_with = "field_from")]
    field: Option<f64>,
    /// Where B comes from when --field is not given: the fitted ellipsoid's mean radius, or the
    /// median of the raw norms (the paper's choice; right only for small offsets).
    #[arg(long, value_enum, default_value_t = FieldFrom::MeanRadius)]
    field_from: FieldFrom,
    /// Form of M: upper-triangular (Cholesky) or symmetric (minimal rotation).
    #[arg(long, value_enum, default_value_t = Form::Cholesky)]
    matrix: Form,
    /// Sample rate in Hz (default: from the log's time column or metadata).
    #[arg(long)]
    rate: Option<f64>,
    /// Moving-average window in seconds applied before fitting (the paper: 0.1). Needs a rate.
    #[arg(long)]
    window: Option<f64>,
    #[command(flatten)]
    select: SelectArgs,
    /// Calibrate even when the coverage is too low for the fit kind (a warning is kept in the JSON).
    #[arg(long)]
    force: bool,
    /// Keep every sample in the fit: no outlier rejection (by default samples whose calibrated
    /// |h| lies farther from the others' than Gaussian noise goes, about 5-7 standard
    /// deviations by the log's length, are left out, with a warning).
    #[arg(long)]
    keep_outliers: bool,
    /// Refine the algebraic fit to the maximum-likelihood one under radial noise: auto (when the
    /// cv of |h| after the fit exceeds 1/sqrt(N), where the algebraic fit's bias can exceed its
    /// statistical error), always, or off.
    #[arg(long, value_enum, default_value_t = RefineArg::Auto)]
    refine: RefineArg,
    /// Coverage (0..1) below which the calibration is refused; default per fit kind
    /// (full 0.5, diagonal 0.35, offset 0.2).
    #[arg(long)]
    min_coverage: Option<f64>,
    /// Network: what it is trained on (magnitude: loss (|y| - B)^2 from a sphere fit; paper: the
    /// paper's eq. 3 targets; reprojected: paper targets re-projected round after round).
    #[arg(long, value_enum, default_value_t = TargetsArg::Magnitude)]
    targets: TargetsArg,
    /// Network: epochs per round (extended to make at least 3000 gradient steps).
    #[arg(long, default_value_t = 300)]
    epochs: usize,
    /// Network: hidden neurons dropped every 30th epoch (the paper: 2); 0 = no dropout.
    #[arg(long, default_value_t = 0)]
    dropout: usize,
    /// Network: gradient step rule.
    #[arg(long, value_enum, default_value_t = OptimizerArg::Adam)]
    optimizer: OptimizerArg,
    /// Network: seed of the split, initial weights, batch order and dropout.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the calibration JSON here instead of stdout.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// No summary on stderr.
    #[arg(short, long)]
    quiet: bool,
}

/// How to find the magnetometer in a log.
#[derive(clap::Args, Clone)]
pub struct SelectArgs {
    /// Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5".
    #[arg(long)]
    columns: Option<String>,
    /// MCAP logs: the topic to read (needed when several carry magnetometer messages).
    #[arg(long)]
    topic: Option<String>,
    /// MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…).
    #[arg(long)]
    json_pointers: Option<String>,
}

impl SelectArgs {
    /// The reader's selection, with a progress spinner unless quiet.
    pub fn selection(&self, quiet: bool) -> log::Selection {
        log::Selection {
            columns: self.columns.clone(),
            topic: self.topic.clone(),
            json_pointers: self.json_pointers.clone(),
            progress: !quiet,
        }
    }
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum MethodArg {
    Ellipsoid,
    Network,
}

#[derive(Clone, Copy, ValueEnum)]
enum TargetsArg {
    Magnitude,
    Paper,
    Reprojected,
}

#[derive(Clone, Copy, ValueEnum)]
enum OptimizerArg {
    Adam,
    Sgd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Fit {
    Offset,
    Diagonal,
    Full,
}

#[derive(Clone, Copy, ValueEnum)]
enum FieldFrom {
    MeanRadius,
    Median,
}

#[derive(Clone, Copy, ValueEnum)]
enum Form {
    Cholesky,
    Symmetric,
}

#[derive(Clone, Copy, ValueEnum)]
enum RefineArg {
    Auto,
    Always,
    Off,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(args) => calibrate(&args),
        Command::Apply(args) => apply::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Simulate(args) => simulate::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain, outermost first.
            let msg: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            let _ = writeln!(std::io::stderr(), "magcal-cli: error: {}", msg.join(": "));
            ExitCode::FAILURE
        }
    }
}

fn calibrate(args: &CalibrateArgs) -> Result<()> {
    let log = log::read(&args.log, &args.select.selection(args.quiet))?;
    let name = args.log.display().to_string();
    let window = match args.window {
        None => 0,
        Some(seconds) => {
            let rate = args.rate.or_else(|| log.rate()).with_context(|| {
                format!("{name}: --window needs a sample rate: the log has no time column, give --rate HZ")
            })?;
            filter::window_samples(seconds, rate)?
        }
    };
    let options = Options {
        fit: match args.fit {
            Fit::Offset => FitKind::Offset,
            Fit::Diagonal => FitKind::Diagonal,
            Fit::Full => FitKind::Full,
        },
        matrix: match args.matrix {
            Form::Cholesky => MatrixForm::Cholesky,
            Form::Symmetric => MatrixForm::Symmetric,
        },
        field: match (args.field, args.field_from) {
            (Some(b), _) => FieldReference::Value(b),
            (None, FieldFrom::MeanRadius) => FieldReference::MeanRadius,
            (None, FieldFrom::Median) => FieldReference::Median,
        },
        window,
        min_coverage: args.min_coverage,
        reject_outliers: !args.keep_outliers,
        refine: match args.refine {
            RefineArg::Auto => Refinement::Auto,
            RefineArg::Always => Refinement::Always,
            RefineArg::Off => Refinement::Off,
        },
        ..Options::default()
    };
    let network_options = NetworkOptions {
        targets: match args.targets {
            TargetsArg::Magnitude => Targets::Magnitude,
            TargetsArg::Paper => Targets::Paper,
            TargetsArg::Reprojected => Targets::Reprojected,
        },
        optimizer: match args.optimizer {
            OptimizerArg::Adam => Optimizer::Adam,
            OptimizerArg::Sgd => Optimizer::Sgd,
        },
        epochs: args.epochs,
        dropout_count: args.dropout,
        field: options.field,
        window,
        seed: args.seed,
        reject_outliers: !args.keep_outliers,
        ..NetworkOptions::default()
    };
    let cal = match args.method {
        MethodArg::Ellipsoid => magcal_core::calibrate(&log.samples, &options),
        MethodArg::Network => train_with_progress(&log.samples, &network_options, args.quiet),
    }
    .with_context(|| format!("{name}: cannot calibrate"))?;
    let quality = cal.quality.expect("calibrate() always measures quality");
    if !args.quiet {
        summary(&name, &log, &cal, window);
    }
    if quality.warnings.low_coverage() && !args.force {
        let w = quality.warnings.iter().find(|w| matches!(w, magcal_core::Warning::LowCoverage { .. })).unwrap();
        bail!("{name}: refused: {w} (--force calibrates anyway)");
    }
    let doc = CalibrationDocument::new(&cal, log.units.clone());
    let mut value = serde_json::to_value(&doc)?;
    if args.method == MethodArg::Network {
        let o = &network_options;
        value["network"] = serde_json::json!({
            "layers": "3-3-3-3, linear activations, biases",
            "targets": o.targets.name(),
            "optimizer": match o.optimizer { Optimizer::Adam => "adam", Optimizer::Sgd => "sgd" },
            "epochs": o.epochs, "batch_size": o.batch_size, "dropout": o.dropout_count,
            "dropout_period": o.dropout_period, "validation": o.validation, "seed": o.seed,
        });
    }
    let json = output::to_json(&value);
    match &args.output {
        Some(path) => output::write_atomically(path, json.as_bytes())?,
        None => std::io::stdout().write_all(json.as_bytes())?,
    }
    Ok(())
}

/// Seven significant digits, in plain notation for ordinary sizes and exponent notation for
/// very small or large ones (tesla, counts and nT all read well).
fn sig(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e7).contains(&a) {
        format!("{v:.6e}")
    } else {
        let digits = if a == 0.0 { 0 } else { (6 - a.log10().floor() as i32).max(0) as usize };
        format!("{v:.digits$}")
    }
}

/// Trains the network with a progress bar on stderr when it is a terminal (indicatif draws
/// nothing otherwise).
fn train_with_progress(samples: &[[f64; 3]], o: &NetworkOptions, quiet: bool) -> Result<Calibration, magcal_core::Error> {
    let rounds = if o.targets == Targets::Reprojected { o.rounds } else { 1 };
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new((rounds * o.epochs) as u64) };
    let mut length = 0;
    bar.set_style(
        ProgressStyle::with_template("training {bar:30} {pos}/{len} epochs, loss {msg} [{elapsed}]")
            .expect("valid template"),
    );
    let result = network::calibrate(samples, o, &mut |p| {
        if length != rounds * p.epochs {
            // min_steps may lengthen the rounds
            length = rounds * p.epochs;
            bar.set_length(length as u64);
        }
        bar.set_position(((p.round - 1) * p.epochs + p.epoch) as u64);
        bar.set_message(format!("{:.3e}", p.validation_loss));
    });
    bar.finish_and_clear();
    result
}

fn summary(name: &str, log: &log::Log, cal: &Calibration, window: usize) {
    let q = cal.quality.as_ref().unwrap();
    let units = log.units.as_deref().unwrap_or("units");
    let mut err = std::io::stderr().lock();
    let source = match &log.topic {
        Some(t) => format!("topic {t}, fields {}", log.columns.join(",")),
        None => format!("columns {}", log.columns.join(",")),
    };
    let _ = writeln!(
        err,
        "{name}: {} samples, {source}{}; {}",
        log.samples.len(),
        if window > 1 { format!(", moving average over {window} samples") } else { String::new() },
        match cal.method {
            magcal_core::Method::Network => "linear network".to_string(),
            _ => format!(
                "{} ellipsoid fit{}, {} repeated samples{} left out of the fit",
                cal.fit,
                if q.refined { " (maximum-likelihood refined)" } else { "" },
                q.repeats,
                if q.outliers > 0 { format!(" and {} outliers", q.outliers) } else { String::new() }
            ),
        }
    );
    for (label, m) in [("before", &q.before), ("after ", &q.after)] {
        let _ = writeln!(
            err,
            "  |h| {label}: mean {} {units}, PTP {}, variance {:.4e}, std {} (cv {:.3}%)",
            sig(m.mean),
            sig(m.ptp),
            m.variance,
            sig(m.std),
            100.0 * m.cv()
        );
    }
    let _ = writeln!(err, "  field B = {} {units}; coverage {:.0}% of the sphere", sig(cal.field), 100.0 * q.coverage);
    for w in q.warnings.iter() {
        let _ = writeln!(err, "  warning: {w}");
    }
}

