//! End-to-end runs of the `magcal-cli` binary: what users see on stdout, stderr and disk.

mod common;

use common::{assert_one_line_error, repo, run, scratch};

/// A unit sphere sampled on a spiral (no offset), written as CSV text.
fn sphere_csv(n: usize, keep: impl Fn([f64; 3]) -> bool) -> String {
    let mut s = String::from("x,y,z\n");
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..n {
        let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let v =
            [40.0 + 48.0 * r * (golden * i as f64).cos(), -7.0 + 50.0 * r * (golden * i as f64).sin(), 3.0 + 52.0 * z];
        if keep([r * (golden * i as f64).cos(), r * (golden * i as f64).sin(), z]) {
            s += &format!("{},{},{}\n", v[0], v[1], v[2]);
        }
    }
    s
}

#[test]
fn calibrates_the_sample_log_to_the_json_contract() {
    let sample = repo().join("data/sample.csv");
    let out = run(&["calibrate", sample.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["format"], "magcal/1");
    assert_eq!(doc["model"], "h_c = M (h_r - b)");
    assert_eq!(doc["method"], "ellipsoid");
    assert_eq!(doc["fit"], "full");
    assert_eq!(doc["samples"], 22745);
    assert!(doc["units"].is_null());
    let m = doc["matrix"].as_array().unwrap();
    assert!(m.len() == 3 && m.iter().all(|r| r.as_array().unwrap().len() == 3));
    assert_eq!(doc["offset"].as_array().unwrap().len(), 3);
    for side in ["before", "after"] {
        for k in ["ptp", "variance", "std", "mean"] {
            assert!(doc[side][k].as_f64().unwrap() > 0.0, "{side}.{k}");
        }
    }
    let after_cv = doc["after"]["std"].as_f64().unwrap() / doc["after"]["mean"].as_f64().unwrap();
    assert!(after_cv < 0.03, "{after_cv}");
    assert!(doc["coverage"].as_f64().unwrap() > 0.9);
    assert!(doc["warnings"].as_array().unwrap().is_empty());
    // The summary goes to stderr.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("|h| after") && err.contains("coverage"), "{err}");
}

#[test]
fn writes_the_file_given_by_o_and_nothing_to_stdout() {
    let sample = repo().join("data/sample.csv");
    let path = scratch("cal.json");
    let out = run(&["calibrate", sample.to_str().unwrap(), "-o", path.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success());
    assert!(out.stdout.is_empty() && out.stderr.is_empty());
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(doc["format"], "magcal/1");
}

#[test]
fn bad_input_ends_with_one_clear_line_and_no_output_file() {
    let cases: [(&str, String, &str); 6] = [
        ("empty.csv", String::new(), "the file is empty"),
        ("words.csv", "time,label\nnoon,north\n".into(), "no numeric rows"),
        ("nan.csv", "x,y,z\n1,2,3\n4,5,6\n7,8,9\n1,nan,2\n".into(), "line 5, column y"),
        ("cell.csv", "x,y,z\n1,2,3\n4,5,6\n7,8,9\n1,2,north\n".into(), "line 5, column z: \"north\" is not a number"),
        (
            "few.csv",
            "x,y,z\n1,2,3\n4,5,6\n7,8,9\n3,1,2\n0,0,1\n".into(),
            "too few samples: 5 distinct samples given, the full fit needs at least 9",
        ),
        (
            "planar.csv",
            (0..200).fold(String::from("x,y,z\n"), |s, i| {
                let t = i as f64 * 0.05;
                s + &format!("{},{},{}\n", 30.0 * t.cos(), 30.0 * t.sin(), 5.0)
            }),
            "the samples lie in a plane",
        ),
    ];
    for (name, text, needle) in cases {
        let input = scratch(name);
        std::fs::write(&input, text).unwrap();
        let output = scratch(&format!("{name}.json"));
        let out = run(&["calibrate", input.to_str().unwrap(), "-o", output.to_str().unwrap()]);
        assert_one_line_error(&out, needle);
        assert!(out.stderr.starts_with(format!("magcal-cli: error: {}", input.display()).as_bytes()), "names the file");
        assert!(!output.exists(), "{name}: partial output left behind");
    }
    let missing = run(&["calibrate", "no/such/log.csv"]);
    assert_one_line_error(&missing, "cannot read no/such/log.csv");
}

#[test]
fn a_predicted_error_above_the_tolerance_is_refused_unless_forced() {
    // A survey fluxgate on 10 % of the sphere, 300 samples: about 10 nT predicted over the
    // whole sphere, far within the default 2 % of B (880 nT) but not within 1 nT.
    let input = scratch("cap.csv");
    let sim =
        run(&["simulate", "--coverage", "0.1", "--samples", "300", "--noise", "0.3", "-o", input.to_str().unwrap()]);
    assert!(sim.status.success());
    let output = scratch("cap.json");
    let accepted = run(&["calibrate", input.to_str().unwrap(), "-o", output.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&accepted.stderr);
    assert!(accepted.status.success(), "{err}");
    assert!(err.contains("warning: low coverage") && err.contains("RMS over the whole sphere"), "{err}");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    let predicted = doc["uncertainty"]["rms"].as_f64().unwrap();
    assert!(predicted > 1.0 && predicted < 220.0, "{predicted}");
    assert_eq!(doc["tolerance"].as_f64(), Some(0.02 * doc["field"].as_f64().unwrap()));
    std::fs::remove_file(&output).unwrap();

    let strict = ["calibrate", input.to_str().unwrap(), "--tolerance", "1nT", "-o", output.to_str().unwrap()];
    let out = run(&strict);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    let last = err.lines().last().unwrap();
    assert!(last.contains("refused: predicted error too large") && last.contains("above the tolerance of 1"), "{err}");
    assert!(!output.exists());
    let forced = run(&[&strict[..], &["--force"]].concat());
    assert!(forced.status.success());
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    let warnings: Vec<&str> = doc["warnings"].as_array().unwrap().iter().map(|w| w.as_str().unwrap()).collect();
    assert!(warnings.iter().any(|w| w.starts_with("predicted error too large")), "{warnings:?}");
    assert_eq!(doc["tolerance"].as_f64(), Some(1.0));
    // A unit the log's units cannot be converted from is one clear error.
    let counts = run(&["calibrate", input.to_str().unwrap(), "--units", "counts", "--tolerance", "1nT"]);
    assert_eq!(counts.status.code(), Some(1));
}

#[test]
fn refuses_the_real_refuse_logs() {
    for file in ["xio-fusion/sensor_data.csv", "px4-stationary/vehicle_magnetometer_0.csv"] {
        let path = repo().join("tests/data/real").join(file);
        let out = run(&["calibrate", path.to_str().unwrap(), "-q"]);
        assert_one_line_error(&out, "% of the sphere");
    }
}

#[test]
fn options_field_window_and_columns() {
    let input = scratch("full.csv");
    std::fs::write(&input, sphere_csv(2000, |_| true)).unwrap();
    let p = input.to_str().unwrap();
    let given: serde_json::Value =
        serde_json::from_slice(&run(&["calibrate", p, "--field", "50", "-q"]).stdout).unwrap();
    assert_eq!(given["field"], 50.0);
    let no_rate = run(&["calibrate", p, "--window", "0.1"]);
    assert_one_line_error(&no_rate, "--window needs a sample rate");
    let windowed: serde_json::Value =
        serde_json::from_slice(&run(&["calibrate", p, "--window", "0.2", "--rate", "10", "-q"]).stdout).unwrap();
    assert_eq!(windowed["samples"], 1999, "a two-sample average of 2,000 samples");
    // A window of one sample averages nothing (a time column read in the wrong unit looks so).
    assert_one_line_error(&run(&["calibrate", p, "--window", "0.1", "--rate", "10"]), "at least two samples");
    let swapped: serde_json::Value =
        serde_json::from_slice(&run(&["calibrate", p, "--columns", "z,y,x", "-q"]).stdout).unwrap();
    assert!((swapped["offset"][0].as_f64().unwrap() - 3.0).abs() < 1e-6, "{}", swapped["offset"]);
}

#[test]
fn simulate_writes_a_log_and_its_truth_that_calibrate_recovers() {
    let log = scratch("sim.csv");
    let out = run(&[
        "simulate",
        "--coverage",
        "1",
        "--samples",
        "5000",
        "--noise",
        "0.1",
        "--seed",
        "3",
        "-o",
        log.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scratch("sim.truth.json")).unwrap()).unwrap();
    assert_eq!(truth["method"], "truth");
    assert_eq!(truth["simulation"]["trajectory"]["coverage"], 1.0);
    assert_eq!(truth["simulation"]["sensor"]["noise_sigma_nT"], 0.1);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.starts_with("t_s,x_nT,y_nT,z_nT\n"));
    assert_eq!(text.lines().count(), 5001);
    let cal: serde_json::Value = serde_json::from_slice(
        &run(&["calibrate", log.to_str().unwrap(), "--field", "44000", "--matrix", "symmetric", "-q"]).stdout,
    )
    .unwrap();
    // The fitted offset is the true one to well under a nT.
    for i in 0..3 {
        let (fit, t) = (cal["offset"][i].as_f64().unwrap(), truth["offset"][i].as_f64().unwrap());
        assert!((fit - t).abs() < 0.05, "offset {i}: {fit} vs {t}");
    }
    let bad = run(&["simulate", "-o", scratch("sim.txt").to_str().unwrap()]);
    assert_one_line_error(&bad, "expected a .csv or .mcap file");
    let bad = run(&["simulate", "--coverage", "2", "-o", log.to_str().unwrap()]);
    assert_one_line_error(&bad, "coverage");
}

#[test]
fn network_method_writes_the_same_contract() {
    let sample = repo().join("data/sample.csv");
    let out = run(&["calibrate", sample.to_str().unwrap(), "--method", "network", "--seed", "3", "-q"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["method"], "network");
    assert_eq!(doc["model"], "h_c = M (h_r - b)");
    assert_eq!(doc["network"]["targets"], "magnitude");
    assert_eq!(doc["network"]["seed"], 3);
    let cv = doc["after"]["std"].as_f64().unwrap() / doc["after"]["mean"].as_f64().unwrap();
    assert!(cv < 0.03, "{cv}");
    // Same seed, same calibration, to the last bit of the JSON.
    let again = run(&["calibrate", sample.to_str().unwrap(), "--method", "network", "--seed", "3", "-q"]);
    assert_eq!(out.stdout, again.stdout);
    let bad = run(&["calibrate", sample.to_str().unwrap(), "--method", "network", "--epochs", "0"]);
    assert_one_line_error(&bad, "invalid option epochs");
}

#[test]
fn a_spike_is_left_out_with_a_warning_unless_kept() {
    let mut csv = sphere_csv(2_000, |_| true);
    csv.insert_str(csv.find('\n').unwrap() + 1, "32767,32767,32767\n");
    let log = scratch("spike.csv");
    std::fs::write(&log, csv).unwrap();
    let out = run(&["calibrate", log.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("warning: outliers: 1 of 2001 samples") && err.contains("the first is sample 0"), "{err}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["outliers"], 1);
    assert_eq!(doc["samples"], 2001);
    assert!(doc["after"]["std"].as_f64().unwrap() < 1e-9, "{}", doc["after"]);
    // Kept, the spike owns the fit (its quadric is no ellipsoid; refined from a sphere, the fit
    // leaves its parameters undetermined): refused, the summary saying why.
    let kept = run(&["calibrate", log.to_str().unwrap(), "--keep-outliers"]);
    let err = String::from_utf8_lossy(&kept.stderr);
    assert_eq!(kept.status.code(), Some(1), "{err}");
    assert!(kept.stdout.is_empty());
    let last = err.lines().last().unwrap();
    assert!(last.starts_with("magcal-cli: error: ") && last.contains("refused: predicted error unknown"), "{err}");
}

#[test]
fn the_field_from_the_world_magnetic_model_is_the_total_field_in_the_logs_units() {
    let sample = repo().join("data/sample.mcap");
    let out = run(&["calibrate", sample.to_str().unwrap(), "-q", "--location", "52.2,0.12,20", "--date", "2026-12-15"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Cambridge, UK: about 49,300 nT, in tesla as the log.
    let b = doc["field"].as_f64().unwrap();
    assert!((4.85e-5..5.0e-5).contains(&b), "{b}");
    let source = doc["field_source"].as_str().unwrap();
    assert!(source.contains("World Magnetic Model") && source.contains("2026-12-15"), "{source}");
    // Not with --field, and not for a log without field units.
    assert_one_line_error(
        &run(&["calibrate", sample.to_str().unwrap(), "--location", "52.2,0.12", "--field", "5e-5"]),
        "both give B",
    );
    let counts = repo().join("data/sample.csv");
    assert_one_line_error(
        &run(&["calibrate", counts.to_str().unwrap(), "--location", "52.2,0.12"]),
        "not a field unit",
    );
    assert_one_line_error(&run(&["calibrate", sample.to_str().unwrap(), "--location", "52.2"]), "expected LAT,LON");
}
