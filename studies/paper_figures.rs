//! Regenerates the paper's simulation study (Figs. 7–8) and the trend of its Table I with the
//! project's simulator, for every calibration method the project has: the geometric fit and the
//! linear network with each of its target modes.
//!
//! `cargo run --release -p magcal-studies --bin paper-figures [-- OUT.svg]`
//!
//! Prints Markdown tables and writes the plot (default `docs/paper-figures.svg`).
//! - Figs. 7–8: a paper-typical fluxgate (44,000 nT, gains ±0.5 %, angles < 1°, offsets ±10 nT)
//!   read over a uniform cap of 10–100 % of the sphere, 20,000 samples per full sphere (the
//!   density is kept, so a 10 % cap holds 2,000), σ = 0.1 and 0.3 nT, three seeds each (one for
//!   the slow re-projection), mean figures.
//!   In-sample PTP and variance of |h_c|, and the same over the whole sphere (noise-free truth).
//! - Table I: two minutes of hand-like tumbling at 1 rev/s, σ = 0.1 nT, sensor bandwidth 5 Hz
//!   or 1 kHz, sampling 250 Hz or 3 kHz, with and without the 0.1 s moving average.

use std::time::Instant;

use magcal_core::network::{self, NetworkOptions, Targets};
use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, full_sphere, simulate};
use magcal_core::{Calibration, Error, Options, calibrate, filter};
use plotters::prelude::*;

const FIELD: f64 = 44_000.0;
const SEEDS: u64 = 3;

/// The calibration methods compared, by name.
const METHODS: [&str; 4] = ["geometric", "network (magnitude)", "network (paper)", "network (reprojected)"];

fn run_method(method: &str, samples: &[[f64; 3]]) -> Result<Calibration, Error> {
    let net =
        |targets| network::calibrate(samples, &NetworkOptions { targets, ..NetworkOptions::default() }, &mut |_| {});
    match method {
        "geometric" => calibrate(samples, &Options::default()),
        "network (magnitude)" => net(Targets::Magnitude),
        "network (paper)" => net(Targets::Paper),
        "network (reprojected)" => net(Targets::Reprojected),
        _ => unreachable!("unknown method"),
    }
}

/// Mean figures of one case over the seeds that calibrated.
#[derive(Default, Clone, Copy)]
struct Figures {
    ptp: f64,
    variance: f64,
    full_ptp: f64,
    full_variance: f64,
    ok: usize,
    failed: usize,
}

impl Figures {
    fn add(&mut self, ptp: f64, variance: f64, full_ptp: f64, full_variance: f64) {
        self.ptp += ptp;
        self.variance += variance;
        self.full_ptp += full_ptp;
        self.full_variance += full_variance;
        self.ok += 1;
    }
    fn mean(mut self) -> Self {
        let n = self.ok.max(1) as f64;
        self.ptp /= n;
        self.variance /= n;
        self.full_ptp /= n;
        self.full_variance /= n;
        self
    }
}

fn coverage_case(method: &str, coverage: f64, sigma: f64) -> Figures {
    let mut f = Figures::default();
    // Re-projection trains 20 rounds: one seed keeps the whole run under a minute.
    let seeds = if method == "network (reprojected)" { 1 } else { SEEDS };
    for seed in 1..=seeds {
        let settings = Settings {
            sensor: Sensor::fluxgate(seed, sigma),
            field: earth_field(FIELD),
            trajectory: Trajectory::Coverage { coverage, samples: (20_000.0 * coverage).round() as usize },
            rate: 250.0,
            seed,
        };
        let sim = simulate(&settings).unwrap();
        match run_method(method, &sim.samples) {
            Ok(cal) => {
                let q = cal.quality.unwrap();
                let full = full_sphere(&cal, &settings.sensor, FIELD);
                f.add(q.after.ptp, q.after.variance, full.ptp, full.variance);
            }
            Err(_) => f.failed += 1,
        }
    }
    f.mean()
}

fn fmt(v: f64, ok: usize) -> String {
    if ok == 0 {
        "—".into()
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.2}")
    } else if v >= 0.01 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

fn main() {
    let start = Instant::now();
    let out = std::env::args().nth(1).unwrap_or_else(|| "docs/paper-figures.svg".into());
    // 10–100 % and the paper's hand rotation, 26 %.
    let mut coverages: Vec<f64> = (1..=10).map(|i| i as f64 / 10.0).collect();
    coverages.insert(2, 0.26);
    let sigmas = [0.1, 0.3];
    let mut grid = Vec::new();
    println!("### Figs. 7–8: every method against coverage (mean of {SEEDS} seeds)\n");
    println!(
        "| method | coverage | σ nT | in-sample PTP nT | in-sample variance nT² | full-sphere PTP nT | full-sphere variance nT² | failed |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for method in METHODS {
        for &sigma in &sigmas {
            let mut row = Vec::new();
            for &c in &coverages {
                let f = coverage_case(method, c, sigma);
                println!(
                    "| {method} | {:.0} % | {sigma} | {} | {} | {} | {} | {}/{} |",
                    c * 100.0,
                    fmt(f.ptp, f.ok),
                    fmt(f.variance, f.ok),
                    fmt(f.full_ptp, f.ok),
                    fmt(f.full_variance, f.ok),
                    f.failed,
                    f.ok + f.failed
                );
                row.push((c, f));
            }
            grid.push((method, sigma, row));
        }
    }

    println!("\n### Table I trend: two minutes of tumbling at 1 rev/s, σ = 0.1 nT (seed 1)\n");
    println!(
        "| bandwidth | sampling | 0.1 s average | in-sample PTP nT | in-sample variance nT² | full-sphere PTP nT | samples |"
    );
    println!("|---|---|---|---|---|---|---|");
    for bandwidth in [5.0, 1000.0] {
        for rate in [250.0, 3000.0] {
            let settings = Settings {
                sensor: Sensor { bandwidth, ..Sensor::fluxgate(1, 0.1) },
                field: earth_field(FIELD),
                trajectory: Trajectory::Tumble { rev_per_s: 1.0, duration: 120.0 },
                rate,
                seed: 1,
            };
            let sim = simulate(&settings).unwrap();
            for average in [false, true] {
                let window = if average { filter::window_samples(0.1, rate).unwrap() } else { 0 };
                let opts = Options { window, ..Options::default() };
                let row = match calibrate(&sim.samples, &opts) {
                    Ok(cal) => {
                        let q = cal.quality.unwrap();
                        let full = full_sphere(&cal, &settings.sensor, FIELD);
                        format!(
                            "{} | {} | {} | {}",
                            fmt(q.after.ptp, 1),
                            fmt(q.after.variance, 1),
                            fmt(full.ptp, 1),
                            q.samples
                        )
                    }
                    Err(e) => format!("failed: {e} | | | "),
                };
                println!("| {bandwidth} Hz | {rate} Hz | {} | {row} |", if average { "yes" } else { "no" });
            }
        }
    }

    println!("\n### When the 0.1 s average pays off: 1 kHz sensor sampled at 3 kHz, two minutes (seed 1)\n");
    println!(
        "| rotation | σ per sample nT | 0.1 s average | in-sample PTP nT | in-sample variance nT² | full-sphere PTP nT |"
    );
    println!("|---|---|---|---|---|---|");
    for rev_per_s in [1.0, 0.1] {
        for sigma in [0.1, 3.0] {
            let settings = Settings {
                sensor: Sensor { bandwidth: 1000.0, ..Sensor::fluxgate(1, sigma) },
                field: earth_field(FIELD),
                trajectory: Trajectory::Tumble { rev_per_s, duration: 120.0 },
                rate: 3000.0,
                seed: 1,
            };
            let sim = simulate(&settings).unwrap();
            for window in [0, 300] {
                let cal = calibrate(&sim.samples, &Options { window, ..Options::default() }).unwrap();
                let q = cal.quality.unwrap();
                let full = full_sphere(&cal, &settings.sensor, FIELD);
                println!(
                    "| {rev_per_s} rev/s | {sigma} | {} | {} | {} | {} |",
                    if window > 0 { "yes" } else { "no" },
                    fmt(q.after.ptp, 1),
                    fmt(q.after.variance, 1),
                    fmt(full.ptp, 1)
                );
            }
        }
    }
    plot(&out, &grid).unwrap();
    eprintln!("plot written to {out}; {:.1} s in all", start.elapsed().as_secs_f64());
}

/// Two panels (PTP, variance); for each method at σ = 0.3 nT, in-sample (thick) and full-sphere
/// (thin, triangles).
/// One method at one noise level: its name, σ, and the figures per coverage.
type Series = (&'static str, f64, Vec<(f64, Figures)>);

fn plot(path: &str, grid: &[Series]) -> Result<(), Box<dyn std::error::Error>> {
    let grid: Vec<&Series> = grid.iter().filter(|(_, s, _)| *s == 0.3).collect();
    plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        include_bytes!("../crates/magcal-cli/assets/DejaVuSans.ttf"),
    )
    .map_err(|_| "cannot load the embedded font")?;
    if let Some(dir) = std::path::Path::new(path).parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = SVGBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    let colours = [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];
    for (panel, (title, pick)) in panels.iter().zip([
        ("PTP of |h_c| (nT)", (|f: &Figures| (f.ptp, f.full_ptp)) as fn(&Figures) -> (f64, f64)),
        ("variance of |h_c| (nT²)", |f: &Figures| (f.variance, f.full_variance)),
    ]) {
        let values: Vec<f64> = grid
            .iter()
            .flat_map(|(_, _, r)| r.iter().filter(|(_, f)| f.ok > 0).flat_map(|(_, f)| [pick(f).0, pick(f).1]))
            .collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min).max(1e-6) / 2.0;
        // Headroom above the data for the legend.
        let hi = values.iter().copied().fold(0.0, f64::max) * 50.0;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{title}, σ = 0.3 nT"), ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(5.0..105.0, (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("coverage of the sphere (%)")
            .y_label_formatter(&|v| format!("{v:.2e}"))
            .draw()?;
        for ((method, _, row), colour) in grid.iter().map(|g| (g.0, g.1, &g.2)).zip(colours) {
            let ok: Vec<&(f64, Figures)> = row.iter().filter(|(_, f)| f.ok > 0).collect();
            let sample: Vec<(f64, f64)> = ok.iter().map(|(c, f)| (c * 100.0, pick(f).0)).collect();
            let full: Vec<(f64, f64)> = ok.iter().map(|(c, f)| (c * 100.0, pick(f).1)).collect();
            chart
                .draw_series(LineSeries::new(sample.clone(), colour.stroke_width(2)))?
                .label(format!("{method}, in-sample"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
            chart.draw_series(sample.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
            chart
                .draw_series(LineSeries::new(full.clone(), colour.mix(0.6).stroke_width(1)))?
                .label(format!("{method}, full sphere"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.mix(0.6).stroke_width(1)));
            chart.draw_series(full.iter().map(|&p| TriangleMarker::new(p, 4, colour.mix(0.6).filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
