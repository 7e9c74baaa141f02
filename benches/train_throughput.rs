//! Training throughput of the linear network on a CSV of samples and targets, for the
//! side-by-side comparison with scikit-learn in `benches/network_vs_sklearn.py`.
//!
//! `train-throughput DATA.csv EPOCHS BATCH` reads rows x,y,z (the paper's targets are built
//! from them, as scikit-learn gets them), trains exactly EPOCHS epochs with Adam (no validation
//! split, no early stopping, no dropout, no minimum step count) and prints one JSON line with the
//! training time and throughput in samples × epochs per second (median of 3 runs).

use std::time::Instant;

use magcal_core::network::{self, NetworkOptions, Targets};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, path, epochs, batch] = &args[..] else {
        eprintln!("usage: train-throughput DATA.csv EPOCHS BATCH");
        std::process::exit(2);
    };
    let (epochs, batch_size): (usize, usize) = (epochs.parse().unwrap(), batch.parse().unwrap());
    let text = std::fs::read_to_string(path).unwrap();
    let samples: Vec<[f64; 3]> = text
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|s| s.trim().parse().ok()).collect();
            (v.len() == 3).then(|| [v[0], v[1], v[2]])
        })
        .collect();
    let options = NetworkOptions {
        targets: Targets::Paper,
        epochs,
        batch_size,
        min_steps: 0,
        validation: 0.0,
        patience: 0,
        dropout_count: 0,
        ..NetworkOptions::default()
    };
    let mut times: Vec<f64> = (0..3)
        .map(|_| {
            let start = Instant::now();
            let mut trained = 0;
            network::calibrate(&samples, &options, &mut |p| trained = p.epoch).unwrap();
            assert_eq!(trained, epochs);
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let t = times[1];
    println!(
        "{{\"samples\": {}, \"epochs\": {epochs}, \"batch\": {batch_size}, \"seconds\": {t}, \"throughput\": {}}}",
        samples.len(),
        (samples.len() * epochs) as f64 / t
    );
}
