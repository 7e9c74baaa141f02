//! The time `magcal-cli calibrate` spends reading a log: its reader (`magcal_io::log::read`,
//! the whole file into memory, sniffed, parsed), for `benches/live_vs_calibrate.py`.
//!
//! `read-throughput LOG` reads it once, in a fresh process as `calibrate` does (a second read
//! in the same process pays for the first one's freed memory), and prints one JSON line:
//! samples and seconds.

use std::time::Instant;

use magcal_io::log::{self, Selection};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, path] = &args[..] else {
        eprintln!("usage: read-throughput LOG");
        std::process::exit(2);
    };
    let start = Instant::now();
    let log = log::read(path.as_ref(), &Selection::default()).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    println!("{{\"samples\": {}, \"seconds\": {seconds}}}", log.samples.len());
}
