//! Fitting 2,000,000 samples: the streaming accumulator alone, the whole `calibrate` (fit,
//! M, metrics and coverage over every sample), and, as a reference in the same run, the
//! textbook batch route: the N×10 design matrix and its SVD. Throughput in samples per second;
//! the ratio is what to compare across machines (these are shared and noisy).
//!
//! `cargo bench -p magcal-bench --bench fit`

use std::hint::black_box;
use std::time::Instant;

use magcal_core::{EllipsoidAccumulator, FitKind, Options, Refinement, calibrate};
use magcal_testsuite::fluxgate_run;
use nalgebra::DMatrix;

const N: usize = 2_000_000;

/// Median wall time of `runs` calls, in seconds.
fn time<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            black_box(f());
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn design_matrix_svd(samples: &[[f64; 3]]) -> f64 {
    let n = samples.len() as f64;
    let mean: [f64; 3] = core::array::from_fn(|k| samples.iter().map(|x| x[k]).sum::<f64>() / n);
    let d = DMatrix::from_fn(samples.len(), 10, |r, c| {
        let z: [f64; 3] = core::array::from_fn(|k| (samples[r][k] - mean[k]) / 44_000.0);
        [z[0] * z[0], z[1] * z[1], z[2] * z[2], z[0] * z[1], z[0] * z[2], z[1] * z[2], z[0], z[1], z[2], 1.0][c]
    });
    let svd = d.svd(false, true);
    svd.singular_values.min()
}

fn main() {
    let samples = fluxgate_run(1, 0.1, 1.0, N).1.samples;
    let mbytes = (N * 24) as f64 / 1e6;
    println!("fit {N} samples ({mbytes:.0} MB of f64 triples), median of 5 runs");

    let acc = time(5, || {
        let mut a = EllipsoidAccumulator::new();
        a.extend(&samples).unwrap();
        a.fit(FitKind::Full).unwrap()
    });
    let full = time(5, || calibrate(&samples, &Options::default()).unwrap());
    let fixed = time(5, || calibrate(&samples, &Options { fit: FitKind::Full.into(), ..Options::default() }).unwrap());
    let cal = calibrate(&samples, &Options::default()).unwrap();
    let quality = time(5, || cal.assess_samples(&samples[..], None));
    let reference = time(3, || design_matrix_svd(&samples));
    for (name, t) in [
        ("accumulate + fit", acc),
        ("calibrate (fit auto, metrics, coverage,", full),
        ("  uncertainty); with --fit full", fixed),
        ("  of which the quality pass (all cores)", quality),
        ("reference: N x 10 design matrix + SVD", reference),
    ] {
        println!("  {name:<40} {:>8.1} ms   {:>7.1} M samples/s", t * 1e3, N as f64 / t / 1e6);
    }
    println!("  calibrate is {:.1}x the reference's throughput", reference / full);

    // On a partial sphere the default refines (a pass per step, on all cores): what that costs.
    let half = fluxgate_run(1, 0.1, 0.5, N).1.samples;
    let refined = time(3, || calibrate(&half, &Options::default()).unwrap());
    let algebraic = time(3, || calibrate(&half, &Options { refine: Refinement::Off, ..Options::default() }).unwrap());
    println!("half the sphere, {N} samples, median of 3 runs");
    println!("  {:<40} {:>8.1} ms", "calibrate (refined, the default)", refined * 1e3);
    println!("  {:<40} {:>8.1} ms", "  with --refine off", algebraic * 1e3);
}
