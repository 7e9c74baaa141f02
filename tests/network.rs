//! The paper's linear-network calibration, measured against the geometric fit on the simulated
//! fluxgate.

use magcal_core::network::{self, NetworkOptions, Optimizer, Targets};
use magcal_core::simulation::full_sphere;
use magcal_core::{Calibration, Method, Options, calibrate};
use magcal_testsuite::{FIELD, fluxgate_run};

fn train(samples: &[[f64; 3]], o: &NetworkOptions) -> Calibration {
    network::calibrate(samples, o, &mut |_| {}).unwrap()
}

#[test]
fn default_mode_matches_the_geometric_spread_at_60_percent_and_more() {
    for (coverage, sigma, seed) in [(0.6, 0.3, 1), (0.8, 0.1, 2), (1.0, 0.3, 3), (1.0, 0.1, 4)] {
        let (sensor, sim) = fluxgate_run(seed, sigma, coverage, 20_000);
        let geo = calibrate(&sim.samples, &Options::default()).unwrap();
        let net = train(&sim.samples, &NetworkOptions::default());
        assert_eq!(net.method, Method::Network);
        let (g, n) = (geo.quality.unwrap().after.std, net.quality.unwrap().after.std);
        eprintln!(
            "coverage {coverage}, sigma {sigma}: std geometric {g:.4}, network {n:.4} nT; full-sphere PTP {:.3} vs {:.3} nT",
            full_sphere(&geo, &sensor, FIELD).ptp,
            full_sphere(&net, &sensor, FIELD).ptp
        );
        assert!(n < 1.1 * g, "coverage {coverage}: network std {n} against geometric {g}");
        // The network's map is a real calibration: the offset is found to a fraction of a nT.
        for k in 0..3 {
            assert!((net.offset[k] - sensor.offset[k]).abs() < 0.5, "{:?} vs {:?}", net.offset, sensor.offset);
        }
    }
}

#[test]
fn same_seed_same_bits_other_seed_other_bits() {
    let (_, sim) = fluxgate_run(5, 0.3, 0.7, 5_000);
    for targets in [Targets::Magnitude, Targets::Paper] {
        let o = NetworkOptions { targets, epochs: 60, seed: 42, ..NetworkOptions::default() };
        let a = train(&sim.samples, &o);
        let b = train(&sim.samples, &o);
        assert_eq!(a.matrix.map(|r| r.map(f64::to_bits)), b.matrix.map(|r| r.map(f64::to_bits)));
        assert_eq!(a.offset.map(f64::to_bits), b.offset.map(f64::to_bits));
        let c = train(&sim.samples, &NetworkOptions { seed: 43, ..o });
        assert_ne!(a.matrix, c.matrix);
    }
}

#[test]
fn paper_targets_keep_the_raw_direction_error_and_reprojection_removes_it() {
    // At full coverage the paper's eq. 3 targets leave hundreds of nT; re-projection converges
    // to the geometric optimum.
    let (_, sim) = fluxgate_run(1, 0.3, 1.0, 20_000);
    let geo = calibrate(&sim.samples, &Options::default()).unwrap().quality.unwrap().after.std;
    let paper = train(&sim.samples, &NetworkOptions { targets: Targets::Paper, ..NetworkOptions::default() });
    let reproj = train(&sim.samples, &NetworkOptions { targets: Targets::Reprojected, ..NetworkOptions::default() });
    let (p, r) = (paper.quality.unwrap().after, reproj.quality.unwrap().after);
    eprintln!(
        "full coverage: paper PTP {:.1} nT std {:.2}; reprojected PTP {:.2} std {:.4}; geometric std {geo:.4}",
        p.ptp, p.std, r.ptp, r.std
    );
    assert!(p.std > 100.0 * geo, "paper targets should not reach the geometric fit: {} vs {geo}", p.std);
    assert!(r.std < 1.1 * geo, "reprojected {} vs geometric {geo}", r.std);
}

#[test]
fn progress_is_reported_every_epoch_and_sgd_also_trains() {
    let (_, sim) = fluxgate_run(6, 0.3, 1.0, 4_000);
    let mut seen = Vec::new();
    // 4,000 samples, 10 % held out: 4 steps per epoch, so 3,000 steps take 750 epochs.
    let o = NetworkOptions { epochs: 40, patience: 0, ..NetworkOptions::default() };
    let cal = network::calibrate(&sim.samples, &o, &mut |p| seen.push(p)).unwrap();
    assert_eq!(seen.len(), 750);
    assert!(seen.iter().enumerate().all(|(i, p)| p.epoch == i + 1 && p.epochs == 750 && p.loss.is_finite()));
    let raw = cal.quality.unwrap().before.std;
    let sgd = train(&sim.samples, &NetworkOptions { optimizer: Optimizer::Sgd, ..o });
    assert!(sgd.quality.unwrap().after.std < raw / 10.0, "SGD did not train: {:?}", sgd.quality.unwrap().after);
}

#[test]
fn the_papers_dropout_is_available_and_measured() {
    // Dropout on two neurons every 30 epochs trains, but costs accuracy at partial coverage
    // (the paper's hand rotation, 26 %).
    let (sensor, sim) = fluxgate_run(1, 0.3, 0.26, 5_200);
    let geo = calibrate(&sim.samples, &Options::default()).unwrap();
    let plain = train(&sim.samples, &NetworkOptions::default());
    let paper = train(&sim.samples, &NetworkOptions { dropout_count: 2, ..NetworkOptions::default() });
    let figures = |c: &Calibration| (c.quality.unwrap().after.std, full_sphere(c, &sensor, FIELD).ptp);
    let ((gs, gf), (ps, pf), (ds, df)) = (figures(&geo), figures(&plain), figures(&paper));
    eprintln!(
        "26 % coverage: std / full-sphere PTP: geometric {gs:.3} / {gf:.2} nT, network {ps:.3} / {pf:.2} nT, \
         network with the paper's dropout {ds:.3} / {df:.2} nT"
    );
    assert!(ps < 1.1 * gs, "without dropout the network matches the geometric spread: {ps} vs {gs}");
    assert!(ds >= ps * 0.999, "dropout did not cost accuracy here: {ds} vs {ps}");
}

#[test]
fn bad_options_and_data_are_refused() {
    let (_, sim) = fluxgate_run(7, 0.3, 1.0, 200);
    let e = network::calibrate(&sim.samples, &NetworkOptions { epochs: 0, ..NetworkOptions::default() }, &mut |_| {})
        .unwrap_err();
    assert!(e.to_string().contains("epochs"), "{e}");
    let e = network::calibrate(&sim.samples[..5], &NetworkOptions::default(), &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("too few samples"), "{e}");
    let mut bad = sim.samples.clone();
    bad[17][1] = f64::NAN;
    assert_eq!(
        network::calibrate(&bad, &NetworkOptions::default(), &mut |_| {}).unwrap_err().to_string(),
        "sample 17 is not finite (NaN or infinity)"
    );
}

#[test]
fn the_network_trains_without_the_outliers_the_geometric_method_finds() {
    let (sensor, sim) = fluxgate_run(6, 0.1, 1.0, 20_000);
    let mut samples = sim.samples.clone();
    samples[4_321] = [1e7, -1e7, 1e7];
    for i in (100..20_000).step_by(2_000) {
        samples[i] = [0.0; 3];
    }
    let kept = train(&samples, &NetworkOptions { reject_outliers: false, ..NetworkOptions::default() });
    assert!(kept.quality.unwrap().after.std > 10.0 * 0.1 || full_sphere(&kept, &sensor, FIELD).ptp > 1.0);
    let net = train(&samples, &NetworkOptions::default());
    let q = net.quality.unwrap();
    assert_eq!((q.outliers, q.samples), (11, 20_000));
    assert!(
        q.warnings.iter().any(|w| matches!(w, magcal_core::quality::Warning::Outliers { first: 100, .. })),
        "{:?}",
        q.warnings
    );
    assert!((q.after.std / 0.1 - 1.0).abs() < 0.05, "std {}", q.after.std);
    assert!(full_sphere(&net, &sensor, FIELD).ptp < 0.1);
}
