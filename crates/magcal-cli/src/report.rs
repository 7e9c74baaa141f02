//! `magcal-cli report`: one self-contained HTML page showing a calibration on its log: |h|
//! before and after over time, the three projections of the point cloud raw and calibrated, and
//! the coverage map of the sphere of directions.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use magcal_core::{Calibration, CoverageMap, Options, metrics::COVERAGE_CELLS};
use plotters::prelude::*;

use crate::log::{self, Log};

/// Options of `magcal-cli report`.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// The log (MCAP or text).
    log: PathBuf,
    /// A calibration JSON to show; without it the log is calibrated with the defaults.
    calibration: Option<PathBuf>,
    #[command(flatten)]
    select: crate::SelectArgs,
    /// Output HTML file.
    #[arg(short, long)]
    output: PathBuf,
    /// No messages on stderr.
    #[arg(short, long)]
    quiet: bool,
}

type Svg = Result<String, Box<dyn std::error::Error>>;

/// Most points drawn in a scatter plot or time series (evenly thinned beyond).
const MAX_POINTS: usize = 4000;

fn thin<T: Copy>(v: &[T]) -> Vec<T> {
    let step = v.len().div_ceil(MAX_POINTS).max(1);
    v.iter().step_by(step).copied().collect()
}

fn register_font() -> Result<()> {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *FONT.get_or_init(|| {
        plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../../assets/DejaVuSans.ttf"),
        )
        .is_ok()
    });
    if ok { Ok(()) } else { bail!("cannot load the embedded font") }
}

/// Runs `report`.
pub fn run(args: &ReportArgs) -> Result<()> {
    if args.output.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() != Some("html") {
        bail!("{}: expected an .html output file", args.output.display());
    }
    let log = log::read(&args.log, &args.select.selection(args.quiet))?;
    let name = args.log.display().to_string();
    let (cal, source) = match &args.calibration {
        Some(p) => {
            let (mut cal, _) = crate::apply::read_calibration(p)?;
            cal.quality = Some(cal.assess(log.samples.iter().copied(), None));
            (cal, p.display().to_string())
        }
        None => (
            magcal_core::calibrate(&log.samples, &Options::default())
                .with_context(|| format!("{name}: cannot calibrate"))?,
            "the default geometric fit".into(),
        ),
    };
    // A plot's axes span its values: one that is not finite would never end the scale.
    let unbounded = |x: [f64; 3]| !norm(x).is_finite() || !norm(cal.apply(x)).is_finite();
    if let Some(i) = log.samples.iter().position(|&x| unbounded(x)) {
        bail!(
            "{name}: sample {i} ({:?}) has a raw or calibrated magnitude that is not finite: expected samples the report \
             can draw (leave this one out of the log)",
            log.samples[i]
        );
    }
    register_font()?;
    let html = page(&name, &source, &log, &cal).map_err(|e| anyhow::anyhow!("cannot draw the report: {e}"))?;
    crate::output::write_atomically(&args.output, html.as_bytes())
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

fn page(name: &str, source: &str, log: &Log, cal: &Calibration) -> Result<String, Box<dyn std::error::Error>> {
    let q = cal.quality.expect("assessed");
    let calibrated: Vec<[f64; 3]> = log.samples.iter().map(|&x| cal.apply(x)).collect();
    let units = log.units.clone().unwrap_or_else(|| "log units".into());
    let (time, time_label): (Vec<f64>, &str) = match (&log.time_ns, log.declared_rate) {
        (Some(t), _) => (t.iter().map(|&v| (v - t[0]) as f64 * 1e-9).collect(), "time (s)"),
        (None, Some(rate)) => ((0..log.samples.len()).map(|i| i as f64 / rate).collect(), "time (s)"),
        (None, None) => ((0..log.samples.len()).map(|i| i as f64).collect(), "sample"),
    };
    let raw_norm: Vec<(f64, f64)> = time.iter().zip(&log.samples).map(|(&t, &x)| (t, norm(x))).collect();
    let cal_norm: Vec<(f64, f64)> = time.iter().zip(&calibrated).map(|(&t, &x)| (t, norm(x))).collect();

    let mut h = String::new();
    write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>magcal report: {n}</title>\n<style>\
         body{{font-family:sans-serif;margin:2em;max-width:1250px;color:#222}} table{{border-collapse:collapse}} \
         td,th{{border:1px solid #bbb;padding:4px 10px;text-align:right}} th{{background:#eee}} .warn{{color:#a40000}} \
         code{{background:#f3f3f3;padding:1px 4px}}</style></head><body>\n\
         <h1>magcal report</h1>\n<p><b>Log:</b> {n} ({count} samples, {units})<br><b>Calibration:</b> {s} \
         (method {m}, fit {f})<br><b>Model:</b> <code>h_c = M (h_r − b)</code>, column vectors, M row-major, b subtracted first.</p>\n",
        n = escape(name),
        count = log.samples.len(),
        units = escape(&units),
        s = escape(source),
        m = cal.method.name(),
        f = cal.fit.name(),
    )?;
    h += "<table><tr><th></th><th>mean</th><th>std</th><th>PTP</th><th>variance</th><th>cv</th></tr>\n";
    for (label, m) in [("|h_r| before", &q.before), ("|h_c| after", &q.after)] {
        writeln!(
            h,
            "<tr><th>{label}</th><td>{:.6e}</td><td>{:.6e}</td><td>{:.6e}</td><td>{:.6e}</td><td>{:.3} %</td></tr>",
            m.mean,
            m.std,
            m.ptp,
            m.variance,
            100.0 * m.cv()
        )?;
    }
    writeln!(
        h,
        "</table>\n<p><b>Field B:</b> {:.6e} {}; <b>coverage:</b> {:.0} % of the sphere of directions.</p>",
        cal.field,
        escape(&units),
        100.0 * q.coverage
    )?;
    for w in q.warnings.iter() {
        writeln!(h, "<p class=\"warn\">warning: {}</p>", escape(&w.to_string()))?;
    }
    h += "<h2>|h| over time</h2>\n";
    h += &series(&format!("|h_r| raw ({units})"), time_label, &raw_norm, RGBColor(120, 120, 120))?;
    h += &series(&format!("|h_c| calibrated ({units})"), time_label, &cal_norm, RGBColor(31, 119, 180))?;
    h += "<h2>Point cloud: raw (top) and calibrated (bottom)</h2>\n";
    h += &projections(&log.samples, None, &units, RGBColor(120, 120, 120))?;
    h += &projections(&calibrated, Some(cal.field), &units, RGBColor(31, 119, 180))?;
    h += "<h2>Coverage of the sphere of directions</h2>\n<p>100 cells of equal area in the cylindrical equal-area \
          projection (azimuth atan2(y, x), z-component of the calibrated direction). Red cells hold no sample: \
          orientations the rotation missed.</p>\n";
    let mut map = CoverageMap::new();
    calibrated.iter().for_each(|&v| map.push(v));
    h += &coverage(&map)?;
    h += "</body></html>\n";
    Ok(h)
}

fn series(title: &str, xlabel: &str, points: &[(f64, f64)], colour: RGBColor) -> Svg {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 300)).into_drawing_area();
        root.fill(&WHITE)?;
        let pts = thin(points);
        let (x0, x1) = (
            pts.first().map_or(0.0, |p| p.0),
            pts.last().map_or(1.0, |p| p.0).max(pts.first().map_or(0.0, |p| p.0) + 1e-9),
        );
        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let pad = ((hi - lo) * 0.05).max(hi.abs() * 1e-9);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(90)
            .build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))?;
        chart.configure_mesh().x_desc(xlabel).y_label_formatter(&|v| format!("{v:.4e}")).draw()?;
        chart.draw_series(LineSeries::new(pts, colour.stroke_width(1)))?;
        root.present()?;
    }
    Ok(svg + "\n")
}

fn projections(points: &[[f64; 3]], radius: Option<f64>, units: &str, colour: RGBColor) -> Svg {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 400)).into_drawing_area();
        root.fill(&WHITE)?;
        let pts = thin(points);
        // One square scale for all three panels, centred on the cloud.
        let centre: [f64; 3] = core::array::from_fn(|k| {
            let (lo, hi) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[k]), b.max(p[k])));
            0.5 * (lo + hi)
        });
        let half = pts
            .iter()
            .flat_map(|p| (0..3).map(move |k| (p[k] - centre[k]).abs()))
            .fold(0.0, f64::max)
            .max(radius.unwrap_or(0.0))
            * 1.08;
        let half = if half > 0.0 { half } else { 1.0 };
        let (c, r) = if radius.is_some() { ([0.0; 3], half) } else { (centre, half) };
        for (panel, (a, b)) in root.split_evenly((1, 3)).iter().zip([(0usize, 1usize), (0, 2), (1, 2)]) {
            let axis = ["x", "y", "z"];
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{} – {} ({units})", axis[a], axis[b]), ("sans-serif", 15))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(75)
                .build_cartesian_2d((c[a] - r)..(c[a] + r), (c[b] - r)..(c[b] + r))?;
            chart
                .configure_mesh()
                .x_labels(5)
                .y_labels(5)
                .x_label_formatter(&|v| format!("{v:.3e}"))
                .y_label_formatter(&|v| format!("{v:.3e}"))
                .draw()?;
            chart.draw_series(pts.iter().map(|p| Circle::new((p[a], p[b]), 1, colour.mix(0.5).filled())))?;
            if let Some(radius) = radius {
                let circle: Vec<(f64, f64)> = (0..=180)
                    .map(|i| {
                        let t = i as f64 / 180.0 * std::f64::consts::TAU;
                        (radius * t.cos(), radius * t.sin())
                    })
                    .collect();
                chart.draw_series(LineSeries::new(circle, RED.stroke_width(1)))?;
            }
        }
        root.present()?;
    }
    Ok(svg + "\n")
}

fn coverage(map: &CoverageMap) -> Svg {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 420)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("coverage {:.0} %", 100.0 * map.fraction()), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(-180.0..180.0, -1.0..1.0)?;
        chart.configure_mesh().x_desc("azimuth (°)").y_desc("z").disable_mesh().draw()?;
        let most = map.hits().iter().copied().max().unwrap_or(1).max(1) as f64;
        chart.draw_series((0..COVERAGE_CELLS).map(|i| {
            let [z0, z1, a0, a1] = map.grid().bounds(i);
            let hits = map.hits()[i];
            let style = if hits == 0 {
                RGBColor(214, 39, 40).filled()
            } else {
                // Darker blue for more samples (log scale).
                let f = ((hits as f64).ln_1p() / most.ln_1p()).clamp(0.0, 1.0);
                RGBColor((200.0 - 170.0 * f) as u8, (220.0 - 100.0 * f) as u8, 255).filled()
            };
            Rectangle::new([(a0.to_degrees(), z0), (a1.to_degrees(), z1)], style)
        }))?;
        chart.draw_series((0..COVERAGE_CELLS).map(|i| {
            let [z0, z1, a0, a1] = map.grid().bounds(i);
            Rectangle::new([(a0.to_degrees(), z0), (a1.to_degrees(), z1)], BLACK.mix(0.4).stroke_width(1))
        }))?;
        root.present()?;
    }
    Ok(svg + "\n")
}
