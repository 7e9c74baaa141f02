//! The trust study: predicted against true RMS error of |h_c| over the whole sphere on simulated
//! calibrations (three sensor kinds, coverage 10–100 %, 200–50,000 samples, white and correlated
//! noise), with the automatic fit kind against each fixed kind. Prints one row per case with
//! `--cases`, and the summary table (docs/trust.md's).
//!
//! `cargo run --release -p magcal-studies --bin uncertainty-table [-- --seeds N] [--cases]`

use magcal_testsuite::trust::{study, table};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds = args.iter().position(|a| a == "--seeds").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(1);
    let rows = study(seeds, &magcal_testsuite::trust::Kind::ALL);
    if args.iter().any(|a| a == "--cases") {
        for r in &rows {
            let c = r.case;
            println!(
                "{:?} cov {:.2} n {} σ {} corr {} | pred {:.4} true {:.4} ratio {:.2} trusted {} refused {} chose {} fixed {:.4?}",
                c.kind,
                c.coverage,
                c.samples,
                c.noise,
                c.correlation,
                r.predicted,
                r.true_rms,
                r.predicted / r.true_rms,
                r.trusted,
                r.refused,
                r.chosen,
                r.fixed
            );
        }
    }
    print!("{}", table(&rows));
}
