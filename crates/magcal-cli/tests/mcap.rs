//! End-to-end runs on MCAP fixtures written by the official Python writers
//! (tests/data/mcap/make_fixtures.py), and of `apply`, `export` and `report`.

mod common;

use std::process::Output;

use common::{assert_one_line_error, repo, run, scratch};

fn fixture(name: &str) -> String {
    repo().join("tests/data/mcap").join(name).to_str().unwrap().to_owned()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn close(a: &serde_json::Value, b: &serde_json::Value, scale: f64, tol: f64) -> bool {
    let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
    (a - b * scale).abs() <= tol * (a.abs().max((b * scale).abs()))
}

#[test]
fn every_encoding_and_compression_gives_the_same_calibration() {
    // The same 400 readings, written as CDR little- and big-endian, zstd, lz4 and uncompressed,
    // as JSON (nested and flat), without a summary, and as a crashed recording (no footer).
    let reference = json(&run(&["calibrate", &fixture("zstd.mcap"), "-q"]));
    assert_eq!(reference["samples"], 400);
    assert_eq!(reference["units"], "T");
    for name in [
        "lz4.mcap",
        "uncompressed.mcap",
        "big_endian.mcap",
        "json.mcap",
        "json_flat.mcap",
        "no_summary.mcap",
        "crashed.mcap",
    ] {
        let doc = json(&run(&["calibrate", &fixture(name), "-q"]));
        assert_eq!(doc["samples"], 400, "{name}");
        for i in 0..3 {
            assert!(
                close(&doc["offset"][i], &reference["offset"][i], 1.0, 1e-12),
                "{name}: {} vs {}",
                doc["offset"],
                reference["offset"]
            );
        }
        assert!(close(&doc["field"], &reference["field"], 1.0, 1e-12), "{name}");
    }
}

#[test]
fn the_same_rotation_from_csv_and_mcap_gives_the_same_calibration() {
    // data/sample.mcap is tests/data/real/broad-03 (µT) converted to tesla.
    let mcap = json(&run(&["calibrate", repo().join("data/sample.mcap").to_str().unwrap(), "-q"]));
    let csv =
        json(&run(&["calibrate", repo().join("tests/data/real/broad-03/slow_rotation_C.csv").to_str().unwrap(), "-q"]));
    assert_eq!(mcap["samples"], csv["samples"]);
    let m_norm = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| csv["matrix"][i][j].as_f64().unwrap().powi(2))
        .sum::<f64>()
        .sqrt();
    for i in 0..3 {
        for j in 0..3 {
            let d = (mcap["matrix"][i][j].as_f64().unwrap() - csv["matrix"][i][j].as_f64().unwrap()).abs();
            assert!(d <= 1e-9 * m_norm, "matrix[{i}][{j}]: {d}");
        }
        assert!(close(&mcap["offset"][i], &csv["offset"][i], 1e-6, 1e-9), "offset {i}");
    }
    assert!(close(&mcap["field"], &csv["field"], 1e-6, 1e-9));
}

#[test]
fn topics_are_chosen_and_listed() {
    assert_one_line_error(
        &run(&["calibrate", &fixture("two_topics.mcap"), "-q"]),
        "several magnetometer channels: /compass/mag, /imu/mag; choose one with --topic",
    );
    assert_eq!(
        json(&run(&["calibrate", &fixture("two_topics.mcap"), "--topic", "/compass/mag", "-q"]))["samples"],
        400
    );
    assert_one_line_error(
        &run(&["calibrate", &fixture("two_topics.mcap"), "--topic", "/nope"]),
        "no topic /nope; the file has: /compass/mag (sensor_msgs/msg/MagneticField, cdr)",
    );
    assert_one_line_error(&run(&["calibrate", &fixture("imu_only.mcap")]), "no magnetometer channel");
    assert_one_line_error(
        &run(&["calibrate", &fixture("imu_only.mcap"), "--topic", "/imu/data"]),
        "topic /imu/data holds /imu/data (sensor_msgs/msg/Imu, cdr) messages",
    );
    let pointers = json(&run(&[
        "calibrate",
        &fixture("json.mcap"),
        "--json-pointers",
        "/magnetic_field/x,/magnetic_field/y,/magnetic_field/z",
        "--topic",
        "/mag_nested",
        "-q",
    ]));
    assert_eq!(pointers["samples"], 400);
}

#[test]
fn damaged_files_end_with_one_clear_line_and_no_output() {
    for (name, needle) in [
        ("truncated.mcap", "the file is truncated (it ends inside a record)"),
        ("corrupt.mcap", "a chunk is corrupt (Chunk CRC failed"),
        ("xcdr2.mcap", "message 1 on /imu/mag: CDR encapsulation 00 07 is not supported"),
    ] {
        let out_path = scratch(&format!("{name}.json"));
        let out = run(&["calibrate", &fixture(name), "-o", out_path.to_str().unwrap()]);
        assert_one_line_error(&out, needle);
        assert!(out.stderr.starts_with(format!("magcal-cli: error: {}", fixture(name)).as_bytes()));
        assert!(!out_path.exists());
    }
}

#[test]
fn apply_writes_csv_and_mcap_that_read_back() {
    let cal = scratch("cal.json");
    assert!(run(&["calibrate", &fixture("zstd.mcap"), "-q", "-o", cal.to_str().unwrap()]).status.success());
    let csv_out = scratch("applied.csv");
    let out = run(&["apply", cal.to_str().unwrap(), &fixture("zstd.mcap"), "-o", csv_out.to_str().unwrap(), "-q"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv_out).unwrap();
    assert!(text.starts_with("t,x,y,z,magnitude\n0.000000000,"));
    assert_eq!(text.lines().count(), 401);
    let field = json(&run(&["calibrate", &fixture("zstd.mcap"), "-q"]))["field"].as_f64().unwrap();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|s| s.parse().unwrap()).collect();
        assert!((v[4] - (v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt()).abs() < 1e-18);
        assert!((v[4] / field - 1.0).abs() < 0.05);
    }
    // MCAP out, read back by our own reader: the calibrated topic is a sphere of radius B.
    let mcap_out = scratch("applied.mcap");
    assert!(
        run(&["apply", cal.to_str().unwrap(), &fixture("zstd.mcap"), "-o", mcap_out.to_str().unwrap(), "-q"])
            .status
            .success()
    );
    let again = json(&run(&["calibrate", mcap_out.to_str().unwrap(), "--topic", "/magcal/magnetic_field", "-q"]));
    assert!(close(&again["before"]["mean"], &serde_json::json!(field), 1.0, 0.01));
    assert!(again["offset"][0].as_f64().unwrap().abs() < 1e-3 * field);
    // Bad calibration files: one line, no output.
    let broken = scratch("broken.json");
    std::fs::write(&broken, "{\"format\": \"magcal/1\"}").unwrap();
    let bad_out = scratch("never.csv");
    assert_one_line_error(
        &run(&["apply", broken.to_str().unwrap(), &fixture("zstd.mcap"), "-o", bad_out.to_str().unwrap()]),
        "not a magcal calibration JSON (missing field",
    );
    assert!(!bad_out.exists());
    assert_one_line_error(
        &run(&["apply", "no/such.json", &fixture("zstd.mcap"), "-o", bad_out.to_str().unwrap()]),
        "cannot read no/such.json",
    );
    // A calibration in other field units than the log is converted to the log's (exactly: b and
    // B scale); one mislabelled so is then far from the log's field, and said to be.
    let ut = scratch("ut.json");
    std::fs::write(&ut, std::fs::read_to_string(&cal).unwrap().replace("\"units\": \"T\"", "\"units\": \"uT\""))
        .unwrap();
    let out = run(&["apply", ut.to_str().unwrap(), &fixture("zstd.mcap"), "-o", bad_out.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the calibration is in uT and the log in T: its offset and field converted to T"), "{err}");
    assert!(err.contains("does not belong to this log"), "{err}");
}

#[test]
fn export_states_its_convention_in_every_form() {
    let cal = scratch("cal-export.json");
    assert!(run(&["calibrate", &fixture("zstd.mcap"), "-q", "-o", cal.to_str().unwrap()]).status.success());
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    for (form, needles) in [
        ("c-header", vec!["h_c = M (h_r - b)", "MAGCAL_MATRIX[3][3]", "magcal_apply"]),
        ("rust", vec!["pub const MATRIX", "pub fn apply", "h_c = M (h_r - b)"]),
        ("json", vec!["\"format\": \"magcal/1\""]),
        ("ardupilot", vec!["ADDS its offsets", "COMPASS_OFS_X", "COMPASS_ODI_Z", "COMPASS_SCALE"]),
        ("px4", vec!["SUBTRACTS its offsets", "CAL_MAG0_XOFF", "CAL_MAG0_ZODIAG"]),
        ("matlab", vec!["C = (D - b) * A", "A = M'"]),
    ] {
        let out = run(&["export", cal.to_str().unwrap(), "--as", form]);
        assert!(out.status.success(), "{form}: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        for n in needles {
            assert!(text.contains(n), "{form} lacks {n:?}:\n{text}");
        }
    }
    // ArduPilot adds its offsets, in milligauss: OFS = -b · 1e7 for a calibration in tesla.
    let ardu = String::from_utf8(run(&["export", cal.to_str().unwrap(), "--as", "ardupilot"]).stdout).unwrap();
    let ofs_x: f64 =
        ardu.lines().find(|l| l.starts_with("COMPASS_OFS_X")).unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    assert!((ofs_x + doc["offset"][0].as_f64().unwrap() * 1e7).abs() < 1e-9 * ofs_x.abs().max(1.0));
    // MATLAB's A is M transposed.
    let m = String::from_utf8(run(&["export", cal.to_str().unwrap(), "--as", "matlab"]).stdout).unwrap();
    let a_line = m.lines().find(|l| l.starts_with("A = [")).unwrap();
    let first_row: Vec<f64> =
        a_line[5..].split(';').next().unwrap().split(',').map(|s| s.trim().parse().unwrap()).collect();
    for j in 0..3 {
        assert!((first_row[j] - doc["matrix"][j][0].as_f64().unwrap()).abs() < 1e-15);
    }
    // Counts cannot become gauss.
    let counts = scratch("counts.json");
    std::fs::write(&counts, std::fs::read_to_string(&cal).unwrap().replace("\"units\": \"T\"", "\"units\": null"))
        .unwrap();
    assert_one_line_error(&run(&["export", counts.to_str().unwrap(), "--as", "px4"]), "cannot be converted to gauss");
}

#[test]
fn report_is_one_self_contained_html_page() {
    let out = scratch("report.html");
    let r = run(&["report", &fixture("zstd.mcap"), "-o", out.to_str().unwrap(), "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.trim_end().ends_with("</html>"));
    assert_eq!(
        html.matches("<svg").count(),
        6,
        "two time series, two projection rows, the coverage map, the predicted-error map"
    );
    assert!(html.contains("<canvas id=\"raw3d\"") && html.contains("<script>"), "the 3-D view");
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"), "no external resources");
    assert!(html.contains("coverage 100 %"));
    assert_one_line_error(
        &run(&["report", &fixture("zstd.mcap"), "-o", scratch("r.pdf").to_str().unwrap()]),
        "expected an .html output file",
    );
}

#[test]
fn simulate_writes_mcap_in_tesla_with_its_truth() {
    let out = scratch("sim.mcap");
    assert!(run(&["simulate", "--samples", "3000", "--seed", "2", "-o", out.to_str().unwrap()]).status.success());
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scratch("sim.truth.json")).unwrap()).unwrap();
    assert_eq!(truth["units"], "T");
    let cal = json(&run(&["calibrate", out.to_str().unwrap(), "-q", "--field", "4.4e-5"]));
    assert_eq!(cal["units"], "T");
    for i in 0..3 {
        let (fit, t) = (cal["offset"][i].as_f64().unwrap(), truth["offset"][i].as_f64().unwrap());
        assert!((fit - t).abs() < 1e-10, "offset {i}: {fit} vs {t}");
    }
}
