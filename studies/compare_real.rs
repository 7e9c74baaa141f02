//! The geometric fit against the linear network (each target mode) on the real logs of
//! tests/data/real: cv (std/mean of |h_c|, in-sample) and, since real logs have no truth, a
//! two-fold cross-validation: fit on the even samples, measure on the odd ones and back.
//!
//! `cargo run --release -p magcal-studies --bin compare-real`

use magcal_core::metrics::MagnitudeStats;
use magcal_core::network::{self, NetworkOptions, Targets};
use magcal_core::{Calibration, Error, Options, calibrate};
use magcal_testsuite::real;

fn method(name: &str, samples: &[[f64; 3]]) -> Result<Calibration, Error> {
    let net = |targets, dropout_count| {
        network::calibrate(
            samples,
            &NetworkOptions { targets, dropout_count, ..NetworkOptions::default() },
            &mut |_| {},
        )
    };
    match name {
        "geometric" => calibrate(samples, &Options::default()),
        "network" => net(Targets::Magnitude, 0),
        "network, paper dropout" => net(Targets::Magnitude, 2),
        "network (paper targets)" => net(Targets::Paper, 0),
        "network (reprojected)" => net(Targets::Reprojected, 0),
        _ => unreachable!(),
    }
}

/// cv of |h_c| on `test` for a calibration fitted on `fit`.
fn held_out_cv(name: &str, fit: &[[f64; 3]], test: &[[f64; 3]]) -> Option<f64> {
    let cal = method(name, fit).ok()?;
    let mut s = MagnitudeStats::new();
    test.iter().for_each(|&x| s.push_vector(cal.apply(x)));
    Some(s.finish(cal.field).cv())
}

fn main() {
    let names = ["geometric", "network", "network, paper dropout", "network (paper targets)", "network (reprojected)"];
    println!("| log | reference cv | {} |", names.join(" | "));
    println!("|---|---|{}", "---|".repeat(names.len()));
    for log in real::available() {
        let samples = log.read();
        let even: Vec<[f64; 3]> = samples.iter().step_by(2).copied().collect();
        let odd: Vec<[f64; 3]> = samples.iter().skip(1).step_by(2).copied().collect();
        let cells: Vec<String> = names
            .iter()
            .map(|name| match method(name, &samples) {
                Ok(cal) => {
                    let cv = cal.quality.unwrap().after.cv();
                    let cross = match (held_out_cv(name, &even, &odd), held_out_cv(name, &odd, &even)) {
                        (Some(a), Some(b)) => format!("{:.3} %", 50.0 * (a + b)),
                        _ => "—".into(),
                    };
                    let warn = if cal.quality.unwrap().warnings.low_coverage() { " (low coverage)" } else { "" };
                    format!("{:.3} % / {cross}{warn}", 100.0 * cv)
                }
                Err(e) => format!("refused: {}", e.to_string().split(':').next().unwrap_or("")),
            })
            .collect();
        let reference = log.cv_reference.map_or("refuse".to_string(), |c| format!("{:.2} %", 100.0 * c));
        println!("| {} | {reference} | {} |", log.file, cells.join(" | "));
    }
    println!("\nEach cell: in-sample cv / two-fold cross-validated cv.");
}
