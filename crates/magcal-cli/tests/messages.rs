//! Messages that say what is wrong: the figure and the place, in the log's units, never a
//! neighbouring family's words ("no time column" for times that go back, "truncated" for two
//! recordings joined, "did not move" for samples too small to square).

mod common;

use common::{assert_one_line_error, repo, run, scratch};

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The sample's readings, in tesla.
fn sample_tesla() -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    text.lines()
        .skip(3)
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse::<f64>().unwrap() * 1e-9).collect();
            [c[0], c[1], c[2]]
        })
        .collect()
}

/// The sample's readings as an MCAP at the log times `stamp(i)`.
fn mcap_at(name: &str, stamp: impl Fn(usize) -> i64) -> String {
    let v = sample_tesla();
    let stamps: Vec<i64> = (0..v.len()).map(stamp).collect();
    let path = scratch(name);
    magcal_io::log::mcap::write(&path, &stamps, "imu", &v, "/imu/mag", None).unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn times_that_do_not_increase_are_named_as_such() {
    let still = mcap_at("still.mcap", |_| 5_000_000_000);
    assert_one_line_error(&run(&["calibrate", &still, "--window", "0.1"]), "its 22745 times are all 5000000000 ns");
    let back = mcap_at("back.mcap", |i| if i == 100 { 0 } else { 20_000_000 * i as i64 });
    assert_one_line_error(&run(&["calibrate", &back, "--window", "0.1"]), "its times go back at sample 100");
}

#[test]
fn joined_and_padded_mcaps_are_named_as_such() {
    let one = std::fs::read(repo().join("tests/data/mcap/zstd.mcap")).unwrap();
    let joined = scratch("joined.mcap");
    std::fs::write(&joined, [one.clone(), one.clone()].concat()).unwrap();
    assert_one_line_error(&run(&["calibrate", joined.to_str().unwrap(), "-q"]), "recordings joined?");
    let padded = scratch("padded.mcap");
    std::fs::write(&padded, [one.clone(), vec![0; 4096]].concat()).unwrap();
    assert_one_line_error(&run(&["calibrate", padded.to_str().unwrap(), "-q"]), "ends in 4096 zero bytes");
    let salvaged = run(&["calibrate", padded.to_str().unwrap(), "-q", "--salvage"]);
    assert!(salvaged.status.success(), "{}", stderr(&salvaged));
}

/// A writer that aligns the vector counting CDR's 4-byte encapsulation header puts it 4 bytes
/// off; read as CDR, the bytes once made "the sensor did not move".
#[test]
fn a_misaligned_cdr_vector_is_named_as_such() {
    use std::collections::BTreeMap;
    let path = scratch("misaligned.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap())).unwrap();
    let msgdef = magcal_io::log::mcap::MAGNETIC_FIELD_MSGDEF.as_bytes();
    let schema = w.add_schema("sensor_msgs/msg/MagneticField", "ros2msg", msgdef).unwrap();
    let channel = w.add_channel(schema, "/imu/mag", "cdr", &BTreeMap::new()).unwrap();
    for (i, v) in sample_tesla().into_iter().enumerate() {
        let mut m = vec![0, 1, 0, 0];
        m.extend_from_slice(&[0; 8]); // stamp
        m.extend_from_slice(&4u32.to_le_bytes());
        m.extend_from_slice(b"mag\0");
        m.extend_from_slice(&[0; 4]); // to 8 counting the header: CDR would not pad here
        for c in v.into_iter().chain([0.0; 9]) {
            m.extend_from_slice(&c.to_le_bytes());
        }
        let t = 20_000_000 * i as u64;
        let header =
            mcap::records::MessageHeader { channel_id: channel, sequence: i as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &m).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let out = run(&["calibrate", path.to_str().unwrap(), "-q"]);
    assert_one_line_error(&out, "4 bytes after where plain CDR puts it");
}

#[test]
fn sizes_beyond_f64_squares_are_named_as_such() {
    let tiny = scratch("tiny.csv");
    let text = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    let rows: Vec<String> = text
        .lines()
        .skip(3)
        .map(|l| {
            l.split(',').map(|x| format!("{:e}", x.parse::<f64>().unwrap() * 1e-200)).collect::<Vec<_>>().join(",")
        })
        .collect();
    std::fs::write(&tiny, format!("x,y,z\n{}\n", rows.join("\n"))).unwrap();
    let out = run(&["calibrate", tiny.to_str().unwrap(), "-q"]);
    assert_one_line_error(&out, "spread");
    assert!(!stderr(&out).contains("did not move"), "{}", stderr(&out));
    let sample = repo().join("data/sample.csv");
    let out = run(&["calibrate", sample.to_str().unwrap(), "-q", "--field", "1e-300"]);
    assert_one_line_error(&out, "whose square is a normal number");
}

/// A place south or west of Greenwich starts with a minus sign: a value, not a flag.
#[test]
fn a_southern_or_western_location_is_a_value() {
    let log = repo().join("data/sample.mcap");
    for place in ["-33.9,18.4", "40.7,-74.0", "-33.9,-70.6,500"] {
        let out =
            run(&["calibrate", log.to_str().unwrap(), "-q", "--force", "--location", place, "--date", "2026-06-01"]);
        assert!(out.status.success(), "{place}: {}", stderr(&out));
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(doc["field_source"].as_str().unwrap().contains(&place.split(',').next().unwrap().to_string()));
    }
}

/// Any option's value may start with a hyphen: it reaches that option's own check, which says
/// what is expected, instead of clap's "unexpected argument" with a tip that does not work.
#[test]
fn a_negative_value_reaches_its_options_check() {
    let log = repo().join("data/sample.csv");
    let l = log.to_str().unwrap();
    for (args, needle) in [
        (vec!["calibrate", l, "-q", "--field", "-5"], "expected a positive field magnitude"),
        (vec!["calibrate", l, "-q", "--tolerance", "-3nT"], "expected a tolerance > 0"),
        (vec!["simulate", "--noise", "-1", "-o", "unwritten.csv"], "expected a noise sigma >= 0"),
    ] {
        assert_one_line_error(&run(&args), needle);
    }
    for (args, needle) in [
        (vec!["calibrate", l, "-q", "--method", "network", "--epochs", "-3"], "invalid value '-3' for '--epochs"),
        (vec!["calibrate", l, "-q", "--rate", "-50"], "-50 is not a finite number above 0"),
    ] {
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(stderr(&out).contains(needle) && !stderr(&out).contains("tip:"), "{}", stderr(&out));
    }
}

/// A date of the right shape but not in the calendar names the part that is wrong.
#[test]
fn a_date_not_in_the_calendar_names_its_wrong_part() {
    let log = repo().join("data/sample.mcap");
    let l = log.to_str().unwrap();
    for (date, needle) in [
        ("2025-13-01", "month 13 is not one of 1 to 12"),
        ("2025-02-30", "day 30 is not a day of February 2025 (it has 28)"),
        ("2025-1", "expected YYYY-MM-DD"),
    ] {
        assert_one_line_error(&run(&["calibrate", l, "-q", "--location", "48.8,2.3", "--date", date]), needle);
    }
}

/// The summary ends with the verdict and the predicted error against the tolerance, with units
/// and SI prefixes (a log in tesla shows µT, not 4.4e-5 T); a refusal names the tolerance with
/// its unit; no turn is suggested that would gain less than the prediction's own margin.
#[test]
fn the_summary_states_its_verdict_in_units() {
    let log = repo().join("data/sample.mcap");
    let l = log.to_str().unwrap();
    let out = run(&["calibrate", l]);
    let err = stderr(&out);
    assert!(
        err.contains(
            "verdict: accepted: predicted error up to 0.1256055 µT (90% bound), within the tolerance of 0.8818401 µT"
        ),
        "{err}"
    );
    assert!(!err.contains("e-5 T") && !err.contains("e-8 T"), "{err}");
    assert!(!err.contains("next turn") && err.contains("turns: none would lower the predicted error"), "{err}");
    let refused = run(&["calibrate", l, "--tolerance", "1nT"]);
    let err = stderr(&refused);
    assert!(
        err.contains(
            "verdict: refused: predicted error up to 0.1256055 µT (90% bound), above the tolerance of 0.001000000 µT"
        ),
        "{err}"
    );
    assert!(err.lines().last().unwrap().contains("above the tolerance of 0.001000000 µT"), "{err}");
    // A log that does not say its units: no unit word, and the first line says so.
    let csv = repo().join("data/sample.csv");
    let err = stderr(&run(&["calibrate", csv.to_str().unwrap()]));
    assert!(err.contains("(units not given") && !err.contains(" units"), "{err}");
}

/// B from the model far from what the readings show (a wrong place, date or unit) is said, in
/// the summary and the JSON's warnings.
#[test]
fn a_model_field_far_from_the_readings_is_said() {
    let log = repo().join("data/sample.mcap");
    let out = run(&["calibrate", log.to_str().unwrap(), "--location", "0,-30", "--date", "2026-01-01"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("is 57% from the field the readings show"), "{}", stderr(&out));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(doc["warnings"].to_string().contains("check the location, the date and the log's units"));
    let near = run(&["calibrate", log.to_str().unwrap(), "--location", "48.8,2.3", "--date", "2026-01-01"]);
    assert!(!stderr(&near).contains("from the field the readings show"), "{}", stderr(&near));
}

/// A calibration saved with a byte-order mark reads (it once failed with "expected value at line
/// 1"); a date outside the geomagnetic model's years is refused naming them.
#[test]
fn a_marked_calibration_reads_and_a_date_outside_the_model_is_named() {
    let log = repo().join("data/sample.mcap");
    let l = log.to_str().unwrap();
    let out = run(&["calibrate", l, "-q"]);
    let marked = scratch("marked.json");
    std::fs::write(&marked, [b"\xef\xbb\xbf".as_slice(), &out.stdout].concat()).unwrap();
    let exported = run(&["export", marked.to_str().unwrap(), "--as", "json"]);
    assert!(exported.status.success(), "{}", stderr(&exported));
    assert_one_line_error(
        &run(&["calibrate", l, "-q", "--location", "48.8,2.3", "--date", "2040-01-01"]),
        "date outside of model validity range",
    );
}
