//! The real-log hold-out study (tests/lib.rs `holdout`): every whole-sphere real log cut into
//! caps, each calibrated alone and judged against the whole log's calibration. Prints the
//! summary per log, per cap size and overall (docs/trust.md's table), and one row per cap with
//! `--caps`.
//!
//! `cargo run --release -p magcal-studies --bin holdout-table [-- --caps]`

use magcal_core::Options;
use magcal_testsuite::holdout::{self, CapRow, FRACTIONS, HEADER, Verdict};
use magcal_testsuite::real;

fn main() {
    let show = std::env::args().any(|a| a == "--caps");
    let mut rows: Vec<CapRow> = Vec::new();
    let only = std::env::args().skip_while(|a| a != "--log").nth(1);
    let logs: Vec<_> = real::available()
        .into_iter()
        .filter(|l| l.cv_reference.is_some() && only.as_ref().is_none_or(|o| l.file.contains(o.as_str())))
        .collect();
    for log in &logs {
        rows.extend(holdout::caps(log, &Options::default(), &holdout::validate));
    }
    if show {
        for r in &rows {
            let verdict = match &r.verdict {
                Verdict::Accepted => "accepted".to_string(),
                Verdict::Refused(w) => format!("refused: {}", w.chars().take(60).collect::<String>()),
                Verdict::Failed(e) => format!("failed: {}", e.chars().take(60).collect::<String>()),
            };
            println!(
                "{} c{} {:.2} n {} | fit {:?} cov {:.2} pred {:.4e} upper {:.4e} true {:.4e} level {:+.2e} out {:.4e} ratio {:.2} trusted {} tol {:.3e} held out {:?} | {verdict}",
                r.log,
                r.centre,
                r.fraction,
                r.samples,
                r.fit,
                r.coverage,
                r.predicted,
                r.upper,
                r.true_sphere,
                r.true_level,
                r.true_outside,
                r.ratio(),
                r.trusted,
                r.tolerance,
                r.held_out
            );
        }
    }
    print!("{HEADER}");
    for log in &logs {
        print!("{}", holdout::line(log.name(), &holdout::summary(rows.iter().filter(|r| r.log == log.name()))));
    }
    for f in FRACTIONS {
        let name = format!("caps of {:.0} %", 100.0 * f);
        print!("{}", holdout::line(&name, &holdout::summary(rows.iter().filter(|r| r.fraction == f))));
    }
    print!("{}", holdout::line("all", &holdout::summary(&rows)));
    let (threshold, flagged, low) = holdout::validation_reach(&rows);
    println!(
        "\nThe validation at best: a threshold of {threshold:.2} on its score (now {:.1}) flags 20 % of the caps \
         within 1.5× their prediction and {flagged} of the {low} above 2×.",
        magcal_core::validation::MISSED_BY
    );
    println!("\n| whole log | verdict | predicted RMS / B | cv | reference cv |\n|---|---|---|---|---|");
    for log in real::available().into_iter().filter(|l| only.as_ref().is_none_or(|o| l.file.contains(o.as_str()))) {
        let row = holdout::whole(&log);
        println!(
            "| {} | {} | {:.3} % | {:.3} % | {} |",
            log.name(),
            row.verdict,
            100.0 * row.predicted,
            100.0 * row.cv,
            log.cv_reference.map_or("refuse".into(), |c| format!("{:.2} %", 100.0 * c)),
        );
    }
}
