//! `magcal-cli calibrate LOG... --table TABLE` (many logs into one table, on every core,
//! resumable) and `magcal-cli history TABLE` (each device's calibrations and its changes beyond
//! their uncertainty). The work is the log library's ([`magcal_io::fleet`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use magcal_io::fleet::{Batch, Row, date_of};

use crate::{CalibrateArgs, Flags, table};

/// Calibrates every log `args` names into `table`, keeping the rows already there.
pub fn batch(args: &CalibrateArgs, table_path: &Path) -> Result<()> {
    if args.reference.reference.is_some() || args.reference.yaw.is_some() {
        bail!(
            "--table with --reference or --yaw: a batch against a reference is not built yet; calibrate each log alone"
        );
    }
    if args.fit.output.is_some() {
        bail!("--table writes the table: -o is for the JSON of one log");
    }
    table::check(table_path)?;
    let device_from = match &args.batch.device_from {
        Some(pattern) => Some(regex::Regex::new(pattern).map_err(|e| {
            // The regex crate draws the error over several lines; its last says what.
            let why = e.to_string();
            let why = why.lines().map(str::trim).rfind(|l| !l.is_empty()).unwrap_or("").to_owned();
            anyhow::anyhow!("--device-from {pattern}: not a regular expression ({why})")
        })?),
        None => None,
    };
    let paths = magcal_io::fleet::expand(&args.log)?;
    let old = table::read(table_path)?;
    let mut batch = Batch {
        selection: args.fit.select.selection(),
        request: args.fit.request(),
        device_from,
        skip: Default::default(),
    };
    let key = batch.options_key();
    batch.skip = old.iter().filter(|r| r.options == key).map(|r| (r.hash.clone(), r.options.clone())).collect();

    let bar = if args.fit.quiet { ProgressBar::hidden() } else { ProgressBar::new(paths.len() as u64) };
    bar.set_style(
        ProgressStyle::with_template("calibrating {bar:30} {pos}/{len} logs [{elapsed}]").expect("valid template"),
    );
    let jobs = args.batch.jobs.map_or(0, usize::from);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build().context("cannot start the batch's threads")?;
    let (new, skipped) = pool.install(|| batch.run(&paths, &Flags, &|| bar.inc(1)));
    bar.finish_and_clear();

    let count = |status: &str| new.iter().filter(|r| r.status == status).count();
    let redone: std::collections::HashSet<&str> = new.iter().map(|r| r.path.as_str()).collect();
    // A log calibrated again (its content or the options changed) replaces its old rows.
    let mut rows: Vec<Row> = old.into_iter().filter(|r| !redone.contains(r.path.as_str())).collect();
    rows.extend(new.iter().cloned());
    rows.sort_by(|a, b| a.path.cmp(&b.path).then(a.instance.cmp(&b.instance)));
    table::write(table_path, &rows)?;
    if !args.fit.quiet {
        let _ = writeln!(
            std::io::stderr(),
            "magcal-cli: {}: {} logs: {} calibrated ({} rows: {} accepted, {} refused, {} failed), {skipped} already in the table",
            table_path.display(),
            paths.len(),
            paths.len() - skipped,
            new.len(),
            count("accepted"),
            count("refused"),
            count("failed"),
        );
    }
    Ok(())
}

/// Options of `magcal-cli history`.
#[derive(clap::Args)]
pub struct HistoryArgs {
    /// The table `calibrate --table` wrote (.csv or .parquet).
    table: PathBuf,
    /// Only this device.
    #[arg(long)]
    device: Option<String>,
    /// JSON on stdout instead of words: per device its calibrations and its changes.
    #[arg(long)]
    json: bool,
}

/// Prints each device's history, the drifted ones first.
pub fn history(args: &HistoryArgs) -> Result<()> {
    table::check(&args.table)?;
    if !args.table.exists() {
        bail!("{}: no such table", args.table.display());
    }
    let rows = table::read(&args.table)?;
    let mut devices = magcal_io::fleet::history(&rows);
    if let Some(d) = &args.device {
        devices.retain(|h| &h.device == d);
        if devices.is_empty() {
            bail!("{}: no device {d} in the table", args.table.display());
        }
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        let value = magcal_io::fleet::history_json(&devices, &rows);
        writeln!(out, "{}", magcal_core::document::to_json(&value))?;
        return Ok(());
    }
    let drifted = devices.iter().filter(|h| !h.changes.is_empty()).count();
    writeln!(out, "{} devices, {drifted} with a change beyond the uncertainty", devices.len())?;
    for h in &devices {
        let accepted = h.rows.iter().filter(|&&i| rows[i].status == "accepted").count();
        let span = match (h.rows.first().and_then(|&i| rows[i].time), h.rows.last().and_then(|&i| rows[i].time)) {
            (Some(a), Some(b)) => format!(", {} to {}", date_of(a), date_of(b)),
            _ => String::new(),
        };
        let instance = h.instance.map(|i| format!(" (magnetometer {i})")).unwrap_or_default();
        let verdict = if h.changes.is_empty() { "no change beyond the uncertainty" } else { "CHANGED" };
        writeln!(out, "device {}{instance}: {} logs, {accepted} accepted{span}: {verdict}", h.device, h.rows.len())?;
        let unit = h.rows.iter().find_map(|&i| rows[i].calibration.as_ref()?.units.clone()).unwrap_or_default();
        for c in &h.changes {
            writeln!(out, "  {}", c.describe(&unit))?;
        }
    }
    Ok(())
}
