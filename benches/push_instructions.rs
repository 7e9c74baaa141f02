//! The instructions one streaming `push` takes on the host, for `benches/push_instructions.sh`:
//! `push-instructions f64|f32 ROUNDS` pushes the same 10,000 simulated samples (a fluxgate turned
//! over the sphere) ROUNDS times into one accumulator and prints its count. Run under callgrind
//! with one round and with two, the difference over 10,000 is the cost of one push: the
//! samples' making and the process's start cancel. The accumulator is handed to `black_box`
//! after each push, so that its sums are in memory between pushes as between a driver's calls.

use magcal_core::simulation::{Scenario, simulate};
use magcal_core::{EllipsoidAccumulator, EllipsoidAccumulatorF32};

/// Samples pushed per round.
const SAMPLES: usize = 10_000;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (kind, rounds) = match &args[..] {
        [_, kind, rounds] => (kind.as_str(), rounds.parse::<usize>().ok()),
        _ => ("", None),
    };
    let Some(rounds) = rounds.filter(|_| kind == "f64" || kind == "f32") else {
        eprintln!("usage: push-instructions f64|f32 ROUNDS");
        std::process::exit(2);
    };
    let settings = Scenario { samples: SAMPLES, ..Scenario::DEFAULT }.settings();
    let samples = simulate(&settings).expect("the default simulation runs").samples;
    let pushed = match kind {
        "f64" => {
            let mut acc = EllipsoidAccumulator::new();
            for _ in 0..rounds {
                for &h in &samples {
                    acc.push(std::hint::black_box(h)).expect("finite samples");
                    // As a driver's callback would: the sums in memory after every push.
                    std::hint::black_box(&mut acc);
                }
            }
            acc.count()
        }
        _ => {
            let samples: Vec<[f32; 3]> = samples.iter().map(|h| h.map(|v| v as f32)).collect();
            let mut acc = EllipsoidAccumulatorF32::new();
            for _ in 0..rounds {
                for &h in &samples {
                    acc.push(std::hint::black_box(h)).expect("finite samples");
                    // As a driver's callback would: the sums in memory after every push.
                    std::hint::black_box(&mut acc);
                }
            }
            acc.count()
        }
    };
    println!("{pushed}");
}
