//! The trust study: predicted against true RMS error of |h_c| over the whole sphere on simulated
//! calibrations (three sensor kinds, coverage 10–100 %, 200–50,000 samples, white and correlated
//! noise). Prints one row per case with `--cases`, and the summary table.
//!
//! `cargo run --release -p magcal-bench --bin uncertainty-table [-- --seeds N] [--cases]`

use magcal_core::Options;
use magcal_testsuite::trust::{Kind, cases, run};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds = args.iter().position(|a| a == "--seeds").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(1);
    let show = args.iter().any(|a| a == "--cases");
    let mut rows = Vec::new();
    for case in cases(seeds) {
        let out = run(&case, &Options::default());
        let Ok(cal) = out.calibration else { continue };
        let Some(u) = cal.quality.and_then(|q| q.uncertainty) else { continue };
        let ratio = u.rms / out.true_rms;
        if show {
            println!(
                "{:?} cov {:.2} n {} σ {} corr {} | pred {:.4} true {:.4} ratio {:.2} neff {:.0} {}",
                case.kind,
                case.coverage,
                case.samples,
                case.noise,
                case.correlation,
                u.rms,
                out.true_rms,
                ratio,
                u.effective_samples,
                u.doubt.map(|d| d.to_string()).unwrap_or_default()
            );
        }
        rows.push((case, ratio, u.trusted()));
    }
    println!("| sensor | calibrations | flagged | median predicted/true | true > 3× predicted (unflagged) |");
    println!("|---|---|---|---|---|");
    let line = |name: &str, sel: &dyn Fn(Kind) -> bool| {
        let mut r: Vec<_> = rows.iter().filter(|(c, _, _)| sel(c.kind)).collect();
        let flagged = r.iter().filter(|(_, _, t)| !t).count();
        let mut ratios: Vec<f64> = r.iter().map(|(_, x, _)| *x).collect();
        ratios.sort_by(f64::total_cmp);
        let unflagged: Vec<_> = r.iter().filter(|(_, _, t)| *t).collect();
        let under = unflagged.iter().filter(|(_, x, _)| *x < 1.0 / 3.0).count();
        println!(
            "| {name} | {} | {flagged} | {:.2} | {:.1} % |",
            r.len(),
            ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN),
            100.0 * under as f64 / unflagged.len().max(1) as f64
        );
        r.clear();
    };
    for kind in Kind::ALL {
        line(&format!("{kind:?}"), &|k| k == kind);
    }
    line("all", &|_| true);
}
