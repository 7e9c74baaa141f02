use magcal_core::network::{self, NetworkOptions, Optimizer};
use magcal_testsuite::fluxgate_run;
fn main() {
    let (_, sim) = fluxgate_run(6, 0.3, 1.0, 4_000);
    for drop in [0, 2] {
        for lr in [0.03, 0.05, 0.1] {
            let o = NetworkOptions { epochs: 100, patience: 0, optimizer: Optimizer::Sgd, dropout_count: drop, learning_rate: Some(lr), ..NetworkOptions::default() };
            let mut v = vec![];
            let c = network::calibrate(&sim.samples, &o, &mut |p| v.push(p.validation_loss)).unwrap();
            let q = c.quality.unwrap();
            println!("drop {drop} lr {lr}: before {:.2} after {:.4} val first {:.3e} last {:.3e} max {:.3e}", q.before.std, q.after.std, v[0], v[v.len()-1], v.iter().cloned().fold(0./0., f64::max));
        }
    }
}
