//! No silent wrong turn: a unit, a time base or an MCAP channel's kind is either known or said to
//! be assumed; a calibration meets a log in the log's units; every value that leaves the program
//! is finite; a prediction carries the lack of fit a poorer model or an untrained network has.

mod common;

use std::process::Output;

use common::{assert_one_line_error, repo, run, scratch};

/// The sample log's rows (x,y,z text lines).
fn sample_rows() -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    text.lines().skip(3).map(str::to_owned).collect()
}

/// A CSV of the sample's rows under `header`, each row after `time(i),` when given.
fn table(name: &str, header: &str, time: Option<&dyn Fn(usize) -> String>) -> String {
    let mut text = format!("{header}\n");
    for (i, row) in sample_rows().iter().enumerate() {
        if let Some(t) = time {
            text += &t(i);
            text.push(',');
        }
        text += row;
        text.push('\n');
    }
    let path = scratch(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_owned()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Gauss written `G` (a lower-case `g` is an accelerometer's) in the usual spellings, and units in
/// a quoted name with a comma: the columns found, the unit kept, with `--columns` too.
#[test]
fn field_units_in_column_names_are_read() {
    for header in [
        "x (G),y (G),z (G)",
        "Magnetometer X (G),Magnetometer Y (G),Magnetometer Z (G)",
        "mag_x (G),mag_y (G),mag_z (G)",
        "x_G,y_G,z_G",
    ] {
        let log = table("gauss.csv", header, None);
        assert_eq!(json(&run(&["calibrate", &log, "-q"]))["units"], "G", "{header}");
        let columns = header.split(',').collect::<Vec<_>>().join(",");
        assert_eq!(json(&run(&["calibrate", &log, "-q", "--columns", &columns]))["units"], "G", "{header}");
    }
    let quoted = table(
        "quoted.csv",
        "\"Magnetometer X (uT, raw)\",\"Magnetometer Y (uT, raw)\",\"Magnetometer Z (uT, raw)\"",
        None,
    );
    assert_eq!(json(&run(&["calibrate", &quoted, "-q"]))["units"], "uT");
    let accelerometer = table("accel.csv", "Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)", None);
    assert_one_line_error(&run(&["calibrate", &accelerometer, "-q"]), "no magnetometer columns");
    // Columns in different units are not one field.
    let mixed = table("mixed.csv", "mx (uT),my (nT),mz (uT)", None);
    assert_one_line_error(&run(&["calibrate", &mixed, "-q"]), "are in different units");
}

/// `--units` is spelled as a header's unit: a lower-case or spelled-out field unit is that unit
/// (once a label, so `--location` and `--tolerance 1nT` then refused the log); another word is
/// the log's own label.
#[test]
fn declared_units_are_spelled_as_header_units() {
    let log = repo().join("data/sample.csv");
    let l = log.to_str().unwrap();
    for (given, units) in [("ut", "uT"), ("microtesla", "uT"), ("µT", "uT"), ("nanotesla", "nT"), ("gauss", "G")] {
        assert_eq!(json(&run(&["calibrate", l, "-q", "--units", given]))["units"], units, "{given}");
    }
    assert_eq!(json(&run(&["calibrate", l, "-q", "--units", "LSB"]))["units"], "counts");
    assert_eq!(json(&run(&["calibrate", l, "-q", "--units", "adc"]))["units"], "adc");
    let mcap = repo().join("data/sample.mcap");
    // The same unit as the log's own, spelled out, is no conflict.
    assert_eq!(json(&run(&["calibrate", mcap.to_str().unwrap(), "-q", "--units", "tesla"]))["units"], "T");
}

/// A time column without a unit is read in the unit its values allow and said so; a clock time
/// or an ISO 8601 time is read as one; a window of less than two samples is refused.
#[test]
fn time_columns_in_other_units_are_read_or_said_to_be_assumed() {
    // 50 Hz: a 0.1 s window is 5 samples, whatever the time column's unit.
    let five = "moving average over 5 samples";
    let epoch_ms =
        table("epoch_ms.csv", "timestamp,x,y,z", Some(&|i| (1_734_450_000_000u64 + 20 * i as u64).to_string()));
    let out = run(&["calibrate", &epoch_ms, "--window", "0.1", "--force"]);
    assert!(stderr(&out).contains("read as milliseconds") && stderr(&out).contains(five), "{}", stderr(&out));
    let epoch_ns = table(
        "epoch_ns.csv",
        "time,x,y,z",
        Some(&|i| (1_734_450_000_000_000_000u64 + 20_000_000 * i as u64).to_string()),
    );
    let out = run(&["calibrate", &epoch_ns, "--window", "0.1", "--force"]);
    assert!(stderr(&out).contains("read as nanoseconds") && stderr(&out).contains(five), "{}", stderr(&out));
    let named = table("named_ms.csv", "time (ms),x,y,z", Some(&|i| (20 * i).to_string()));
    let out = run(&["calibrate", &named, "--window", "0.1", "--force"]);
    assert!(!stderr(&out).contains("does not say its unit") && stderr(&out).contains(five), "{}", stderr(&out));
    // Arduino's millis() in a column called time: read as milliseconds (steps of 20 are 50 Hz
    // there, 0.05 Hz in seconds), and said so.
    let millis = table("millis.csv", "time,x,y,z", Some(&|i| (20 * i).to_string()));
    let out = run(&["calibrate", &millis, "--window", "0.1", "--force"]);
    let err = stderr(&out);
    assert!(err.contains("does not say its unit: read as milliseconds") && err.contains(five), "{err}");
    for (name, clock) in [
        (
            "clock.csv",
            &(|i: usize| format!("12:{:02}:{:06.3}", i * 20 / 60_000, (i * 20 % 60_000) as f64 / 1e3))
                as &dyn Fn(usize) -> String,
        ),
        ("iso.csv", &|i: usize| {
            format!("2024-12-31T23:{:02}:{:06.3}+01:00", 50 + i * 20 / 60_000, (i * 20 % 60_000) as f64 / 1e3)
        }),
    ] {
        let log = table(name, "time,x,y,z", Some(clock));
        let out = run(&["calibrate", &log, "--window", "0.1", "--force"]);
        assert!(stderr(&out).contains(five), "{name}: {}", stderr(&out));
    }
}

/// An MCAP channel of x, y, z that says it is another sensor's is never read as the
/// magnetometer, nor picked without a word beside one the reader cannot decode; one that says
/// nothing is read, with a warning.
#[test]
fn an_mcap_channel_is_read_as_the_magnetometer_only_when_it_may_be_one() {
    let fixture = |name: &str| repo().join("tests/data/mcap").join(name).to_str().unwrap().to_owned();
    for name in ["accel_json.mcap", "accel_beside_mag.mcap"] {
        assert_one_line_error(
            &run(&["calibrate", &fixture(name), "-q"]),
            "says it is another sensor's; choose it with --topic",
        );
    }
    let chosen = run(&["calibrate", &fixture("accel_json.mcap"), "-q", "--topic", "/imu/accel"]);
    assert_eq!(json(&chosen)["samples"], 400);
    let unsaid = run(&["calibrate", &fixture("unsaid_json.mcap")]);
    assert!(stderr(&unsaid).contains("/sensor/vector does not say what it carries: read as the magnetometer"));
    assert_eq!(json(&unsaid)["samples"], 400);
}

/// A calibration and a log in different spellings of one unit, or in units an exact factor
/// apart, meet in the log's units (apply and report alike); counts against tesla are refused.
#[test]
fn a_calibration_meets_its_log_in_the_logs_units() {
    let ut = table("ut.csv", "x (uT),y (uT),z (uT)", None);
    let cal = scratch("ut.json");
    assert!(run(&["calibrate", &ut, "-q", "-o", cal.to_str().unwrap()]).status.success());
    let micro = scratch("micro.json");
    std::fs::write(&micro, std::fs::read_to_string(&cal).unwrap().replace("\"units\": \"uT\"", "\"units\": \"µT\""))
        .unwrap();
    let rows = sample_rows();
    let tesla: Vec<String> = rows
        .iter()
        .map(|r| r.split(',').map(|v| format!("{:e}", v.parse::<f64>().unwrap() * 1e-6)).collect::<Vec<_>>().join(","))
        .collect();
    let t_log = scratch("t.csv");
    std::fs::write(&t_log, format!("x (T),y (T),z (T)\n{}\n", tesla.join("\n"))).unwrap();
    let (a, b) = (scratch("a.csv"), scratch("b.csv"));
    assert!(run(&["apply", micro.to_str().unwrap(), &ut, "-q", "-o", a.to_str().unwrap()]).status.success());
    let out = run(&["apply", micro.to_str().unwrap(), t_log.to_str().unwrap(), "-o", b.to_str().unwrap()]);
    assert!(stderr(&out).contains("its offset and field converted to T"), "{}", stderr(&out));
    let magnitude = |p: &std::path::Path| -> f64 {
        let text = std::fs::read_to_string(p).unwrap();
        text.lines().nth(1).unwrap().rsplit(',').next().unwrap().parse().unwrap()
    };
    assert!((magnitude(&b) / magnitude(&a) - 1e-6).abs() < 1e-12, "{} {}", magnitude(&a), magnitude(&b));
    // The report draws the field in the log's units: 1.0707 mT is 1,070,707 nT, not 1,070.7 nT.
    let nt: Vec<String> = rows
        .iter()
        .map(|r| r.split(',').map(|v| format!("{}", v.parse::<f64>().unwrap() * 1e3)).collect::<Vec<_>>().join(","))
        .collect();
    let nt_log = scratch("nt.csv");
    std::fs::write(&nt_log, format!("x (nT),y (nT),z (nT)\n{}\n", nt.join("\n"))).unwrap();
    let page = scratch("units.html");
    assert!(
        run(&["report", nt_log.to_str().unwrap(), cal.to_str().unwrap(), "-q", "-o", page.to_str().unwrap()])
            .status
            .success()
    );
    assert!(std::fs::read_to_string(&page).unwrap().contains("Field B:</b> 1.0709 mT"));
    let counts = table("counts.csv", "x (counts),y (counts),z (counts)", None);
    assert_one_line_error(
        &run(&["apply", cal.to_str().unwrap(), &counts, "-q", "-o", a.to_str().unwrap()]),
        "one is not a unit of field",
    );
}

/// A file that ends inside its last line is read, and said to be assumed whole (the number may be
/// cut and still parse; a real logger's file, hightower70's, ends so and is whole); salvaging
/// drops that line. One cut inside a UTF-8 character is refused, and salvaged like any cut line.
#[test]
fn a_text_log_cut_inside_its_last_line_is_said_to_be_read_whole() {
    let whole = std::fs::read(repo().join("data/sample.csv")).unwrap();
    let cut = scratch("cut.csv");
    std::fs::write(&cut, &whole[..whole.len() - 3]).unwrap();
    let out = run(&["calibrate", cut.to_str().unwrap()]);
    assert!(stderr(&out).contains("warning") && stderr(&out).contains("no line end after its"), "{}", stderr(&out));
    assert_eq!(json(&out)["samples"], 22745);
    let salvaged = run(&["calibrate", cut.to_str().unwrap(), "-q", "--salvage"]);
    assert_eq!(json(&salvaged)["samples"], 22744);
    let mut utf8 = whole.clone();
    utf8.extend_from_slice("µ".as_bytes());
    utf8.pop();
    std::fs::write(&cut, &utf8).unwrap();
    assert_one_line_error(&run(&["calibrate", cut.to_str().unwrap(), "-q"]), "ends inside a UTF-8 character");
    let salvaged = run(&["calibrate", cut.to_str().unwrap(), "-q", "--salvage"]);
    assert_eq!(json(&salvaged)["samples"], 22745);
}

/// Values that cannot leave finite or in their meaning are refused: a calibration whose |h_c|
/// overflows, an M that reflects (a mistyped sign, which ArduPilot's and PX4's parameters would
/// drop), a rate of infinity.
#[test]
fn every_value_that_leaves_is_finite_and_means_what_it_says() {
    let log = repo().join("data/sample.csv");
    let l = log.to_str().unwrap();
    let cal = scratch("finite.json");
    assert!(run(&["calibrate", l, "-q", "-o", cal.to_str().unwrap()]).status.success());
    let mut doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let out = scratch("finite.csv");
    let huge = scratch("huge.json");
    let mut big = doc.clone();
    big["matrix"] = serde_json::json!([[1e300, 0.0, 0.0], [0.0, 1e300, 0.0], [0.0, 0.0, 1e300]]);
    std::fs::write(&huge, big.to_string()).unwrap();
    assert_one_line_error(&run(&["apply", huge.to_str().unwrap(), l, "-q", "-o", out.to_str().unwrap()]), "not finite");
    assert!(!out.exists());
    doc["matrix"][0][0] = serde_json::json!(-doc["matrix"][0][0].as_f64().unwrap());
    let mirrored = scratch("mirrored.json");
    std::fs::write(&mirrored, doc.to_string()).unwrap();
    for form in ["ardupilot", "px4", "c-header"] {
        assert_one_line_error(&run(&["export", mirrored.to_str().unwrap(), "--as", form]), "positive determinant");
    }
    let mcap = scratch("rate.mcap");
    for rate in ["inf", "0", "nan", "-50"] {
        let e = run(&["apply", cal.to_str().unwrap(), l, "--rate", rate, "-q", "-o", mcap.to_str().unwrap()]);
        assert_eq!(e.status.code(), Some(2), "--rate {rate}: {}", stderr(&e));
        assert!(stderr(&e).contains("--rate"), "{}", stderr(&e));
    }
}

/// A poorer kind the user chose, or a network that diverged, is judged with its lack of fit: a
/// fluxgate with 0.5 % unequal gains fitted as a sphere leaves |h_c| spread by 250 nT, and its
/// prediction once said 3.6 nT and accepted it under a 220 nT tolerance.
#[test]
fn a_prediction_carries_the_lack_of_fit_of_a_chosen_kind_and_of_a_network() {
    let sim = scratch("lack.csv");
    assert!(run(&["simulate", "-o", sim.to_str().unwrap()]).status.success());
    let s = sim.to_str().unwrap();
    let out = run(&["calibrate", s, "--fit", "offset", "--tolerance", "0.5%"]);
    assert!(stderr(&out).contains("refused: predicted error too large"), "{}", stderr(&out));
    let forced = json(&run(&["calibrate", s, "--fit", "offset", "--force", "-q"]));
    let predicted = forced["uncertainty"]["rms"].as_f64().unwrap();
    assert!(predicted > 200.0, "predicted {predicted} nT for a sphere on unequal gains");
    let out = run(&["calibrate", s, "--method", "network", "--learning-rate", "10", "--tolerance", "0.5%"]);
    assert!(stderr(&out).contains("refused: predicted error too large"), "{}", stderr(&out));
}
