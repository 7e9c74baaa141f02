//! `magcal-cli calibrate LOG... --table TABLE` (many logs into one table, on every core,
//! resumable) and `magcal-cli history TABLE` (each device's calibrations and its changes beyond
//! their uncertainty). The work is the log library's ([`magcal_io::fleet`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use magcal_io::fleet::{Batch, DeviceHistory, Row, date_of};

use crate::cli::{CalibrateArgs, Flags};
use crate::table;

/// Calibrates every log `args` names into `table`, keeping the rows already there.
pub fn batch(args: &CalibrateArgs, table_path: &Path) -> Result<()> {
    let request = &args.fit.request.0;
    if request.against_reference() {
        bail!(
            "--table with --reference or --yaw: a batch against a reference is not built yet; calibrate each log alone"
        );
    }
    if args.fit.output.is_some() {
        bail!("--table writes the table: -o is for the JSON of one log");
    }
    table::check(table_path)?;
    let mut batch = Batch::new(args.fit.select.selection(), request.clone(), args.batch.device_from.as_deref())?;
    let (paths, others) = magcal_io::fleet::expand_said(&args.log, &[table_path])?;
    if !others.is_empty() && !args.fit.quiet {
        let list: Vec<String> = others.iter().take(5).map(|p| p.display().to_string()).collect();
        let _ = writeln!(
            std::io::stderr(),
            "magcal-cli: note: {} files of the walk left out, their names say accelerometer or gyroscope ({}{}): name \
             one as an argument to calibrate it",
            others.len(),
            list.join(", "),
            if others.len() > 5 { ", …" } else { "" }
        );
    }
    let old = table::read(table_path)?;
    batch.skip_done(&old);

    let bar = if args.fit.quiet { ProgressBar::hidden() } else { ProgressBar::new(paths.len() as u64) };
    bar.set_style(
        ProgressStyle::with_template("calibrating {bar:30} {pos}/{len} logs [{elapsed}]").expect("valid template"),
    );
    let jobs = args.batch.jobs.map(usize::from);
    let (new, skipped) = batch.run_on(jobs, &paths, &Flags, &|| bar.inc(1))?;
    bar.finish_and_clear();

    let count = |status: &str| new.iter().filter(|r| r.status == status).count();
    // A batch in which every log failed is an option or an input no log could take: said as an
    // error, no table of failed rows written.
    if !new.is_empty() && new.iter().all(|r| r.status == "failed") {
        let first = new[0].reason.as_deref().unwrap_or("no reason given");
        bail!(
            "{}: every one of the {} logs failed and the table is not written; the first: {first}",
            table_path.display(),
            paths.len() - skipped
        );
    }
    table::update(table_path, &new)?;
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
    /// Also write the fleet report here (.html): per device, the changed ones first, its offset
    /// over time with its 1-sigma and its changes in words.
    #[arg(long, value_name = "FILE.html")]
    report: Option<PathBuf>,
}

impl HistoryArgs {
    pub(crate) fn files(&self) -> crate::files::Files {
        crate::files::Files { inputs: vec![self.table.clone()], outputs: self.report.iter().cloned().collect() }
    }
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
    if let Some(page) = &args.report {
        if page.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() != Some("html") {
            bail!("{}: expected an .html report file", page.display());
        }
        let html = report(&args.table, &devices, &rows).map_err(|e| anyhow::anyhow!("cannot draw the report: {e}"))?;
        magcal_io::output::write_atomically(page, html.as_bytes())?;
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        let value = magcal_io::fleet::history_json(&devices, &rows);
        writeln!(out, "{}", magcal_core::document::to_json(&value))?;
        return Ok(());
    }
    let drifted = devices.iter().filter(|h| !h.changes.is_empty()).count();
    writeln!(out, "{} devices, {drifted} with a change beyond the uncertainty", devices.len())?;
    let orphans = magcal_io::fleet::without_device(&rows);
    if orphans > 0 {
        writeln!(
            out,
            "{orphans} of {} rows have no device and are in no history: their logs carry no device id (calibrate them \
             with --device-from REGEX, e.g. the folder's name)",
            rows.len()
        )?;
    }
    for h in &devices {
        let accepted = h.rows.iter().filter(|&&i| rows[i].status == "accepted").count();
        let span = match (h.rows.first().and_then(|&i| rows[i].time), h.rows.last().and_then(|&i| rows[i].time)) {
            (Some(a), Some(b)) => format!(", {} to {}", date_of(a), date_of(b)),
            _ => String::new(),
        };
        let instance = h.instance.map(|i| format!(" (magnetometer {i})")).unwrap_or_default();
        writeln!(
            out,
            "device {}{instance}: {} logs, {accepted} accepted{span}: {}",
            h.device,
            h.rows.len(),
            h.verdict()
        )?;
        let unit = h.rows.iter().find_map(|&i| rows[i].calibration.as_ref()?.units.clone()).unwrap_or_default();
        for c in &h.changes {
            writeln!(out, "  {}", c.describe(&unit))?;
        }
    }
    Ok(())
}

/// The fleet report: a section per device, the changed ones first, with its offset's three
/// components over its logs (±1σ) and its changes in words.
fn report(table: &Path, devices: &[DeviceHistory], rows: &[Row]) -> Result<String, Box<dyn std::error::Error>> {
    use std::fmt::Write as _;
    crate::report::register_font()?;
    let escape = crate::report::escape;
    let changed = devices.iter().filter(|h| !h.changes.is_empty()).count();
    let mut h = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>magcal fleet: {t}</title>\n<style>\
         body{{font-family:sans-serif;margin:2em;max-width:1000px;color:#222}} .changed{{color:#a40000}}</style></head>\
         <body>\n<h1>magcal fleet report</h1>\n<p>{t}: {n} devices, {changed} with a change beyond the uncertainty \
         (χ² over three components above 16.27, the 99.9th percentile). Model: <code>h_c = M (h_r − b)</code>.</p>\n",
        t = escape(&table.display().to_string()),
        n = devices.len(),
    );
    let orphans = magcal_io::fleet::without_device(rows);
    if orphans > 0 {
        writeln!(h, "<p class=\"changed\">{orphans} of {} rows have no device and are in no history.</p>", rows.len())?;
    }
    for d in devices {
        let unit = d.rows.iter().find_map(|&i| rows[i].calibration.as_ref()?.units.clone()).unwrap_or_default();
        let instance = d.instance.map(|i| format!(" (magnetometer {i})")).unwrap_or_default();
        let class = if d.changes.is_empty() { "" } else { " class=\"changed\"" };
        writeln!(h, "<h2{class}>device {}{}</h2>", escape(&d.device), escape(&instance))?;
        writeln!(h, "<p>{}</p>", escape(&d.verdict()))?;
        for c in &d.changes {
            writeln!(h, "<p class=\"changed\">{}</p>", escape(&c.describe(&unit)))?;
        }
        let accepted: Vec<&Row> = d.rows.iter().map(|&i| &rows[i]).filter(|r| r.status == "accepted").collect();
        if accepted.is_empty() {
            writeln!(h, "<p>No accepted calibration.</p>")?;
            continue;
        }
        h += &offsets(&accepted, &unit)?;
    }
    h += "</body></html>\n";
    Ok(h)
}

/// One device's offset over its accepted calibrations, each component with its ±1σ bar.
fn offsets(rows: &[&Row], unit: &str) -> Result<String, Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    // Along time where every calibration is dated, else in order (1, 2, …).
    let dated = rows.iter().all(|r| r.time.is_some_and(f64::is_finite));
    let points: Vec<(f64, [f64; 3], [f64; 3])> = rows
        .iter()
        .enumerate()
        .filter_map(|(i, r)| {
            let c = r.calibration.as_ref()?;
            let x = if dated { r.time.unwrap_or_default() } else { i as f64 + 1.0 };
            Some((x, c.offset, c.sigma.map_or([0.0; 3], |s| s[0])))
        })
        .collect();
    let (first, last) = (points.first().map_or(0.0, |p| p.0), points.last().map_or(1.0, |p| p.0));
    let half = if dated { ((last - first) * 0.05).max(43_200.0) } else { 0.5 };
    let label = |v: &f64| if dated { date_of(*v) } else { format!("{}", v.round() as i64) };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 220)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((1, 3));
        let colours = [RGBColor(200, 30, 30), RGBColor(30, 140, 30), RGBColor(30, 60, 200)];
        for (k, area) in areas.iter().enumerate() {
            let lo = points.iter().map(|p| p.1[k] - p.2[k]).fold(f64::INFINITY, f64::min);
            let hi = points.iter().map(|p| p.1[k] + p.2[k]).fold(f64::NEG_INFINITY, f64::max);
            let pad = ((hi - lo) * 0.1).max(hi.abs().max(lo.abs()) * 1e-6).max(1e-12);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("b{k} ({unit})"), ("sans-serif", 14))
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(60)
                .build_cartesian_2d((first - half)..(last + half), (lo - pad)..(hi + pad))?;
            chart
                .configure_mesh()
                .x_desc(if dated { "date (UTC)" } else { "calibration" })
                .x_labels(points.len().clamp(2, if dated { 4 } else { 10 }))
                .x_label_formatter(&label)
                .draw()?;
            let colour = colours[k];
            chart.draw_series(
                points.iter().map(|p| PathElement::new(vec![(p.0, p.1[k] - p.2[k]), (p.0, p.1[k] + p.2[k])], colour)),
            )?;
            chart.draw_series(points.iter().map(|p| Circle::new((p.0, p.1[k]), 3, colour.filled())))?;
            chart.draw_series(LineSeries::new(points.iter().map(|p| (p.0, p.1[k])), colour.stroke_width(1)))?;
        }
        root.present()?;
    }
    Ok(svg + "\n")
}
