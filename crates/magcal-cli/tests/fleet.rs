//! Fleets: 1,000 simulated logs of 200 devices (five calibrations each, a month apart; drift
//! injected in 5 % of the devices; 300 to 200,000 samples; bad and cut logs among them) go into
//! one table, a row for every log; the history flags the drifted devices and few of the others;
//! a rerun does nothing; the Parquet and CSV tables hold the same values.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_one_line_error, run, scratch};
use magcal_core::simulation::{Sensor, Settings, Trajectory, earth_field, simulate};

const DEVICES: u64 = 200;
const LOGS_PER_DEVICE: u64 = 5;
/// |B|, uT.
const FIELD: f64 = 50.0;

/// A device's MEMS-like magnetometer: gains within ±5 %, axes within ±2°, offsets within ±30 uT,
/// noise 0.25 uT (0.5 % of B).
fn sensor(device: u64) -> Sensor {
    let mut s = Sensor::fluxgate(device, 0.25);
    let scale = |v: f64, from: f64, to: f64| v / from * to;
    s.gains = s.gains.map(|g| 1.0 + scale(g - 1.0, 0.005, 0.05));
    s.angles = s.angles.map(|a| a * 2.0);
    s.offset = s.offset.map(|b| scale(b, 10.0, 30.0));
    s
}

/// Drifted devices: one in twenty, their offset moved by 2 uT (4 % of B) from a calibration on.
fn drift(device: u64, log: u64) -> Option<[f64; 3]> {
    let from = 1 + device % 4;
    (device % 20 == 7 && log >= from).then(|| {
        let t = device as f64;
        let d = [t.cos(), t.sin(), 0.5];
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        d.map(|c| 2.0 * c / n)
    })
}

/// The size of log `i`: 300 to 3,000 samples, one log in fifty 3,000 to 200,000 (log-uniform).
fn size(i: u64) -> usize {
    let u = ((i.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 11) as f64) / (1u64 << 53) as f64;
    let (lo, hi): (f64, f64) = if i % 50 == 13 { (3_000.0, 200_000.0) } else { (300.0, 3_000.0) };
    (lo * (hi / lo).powf(u)) as usize
}

/// Writes the fleet under `dir` (dev017/2026-03-02.csv, …); the bad logs are the third of
/// twenty devices that did not drift. Returns the drifted devices and the bad logs.
fn write_fleet(dir: &Path) -> (Vec<String>, Vec<PathBuf>) {
    let (mut drifted, mut bad) = (Vec::new(), Vec::new());
    for device in 0..DEVICES {
        let name = format!("dev{device:03}");
        std::fs::create_dir_all(dir.join(&name)).unwrap();
        if drift(device, LOGS_PER_DEVICE).is_some() {
            drifted.push(name.clone());
        }
        for log in 0..LOGS_PER_DEVICE {
            let date = format!("2026-{:02}-01", 1 + log);
            let path = dir.join(&name).join(format!("{date}.csv"));
            let i = device * LOGS_PER_DEVICE + log;
            if log == 2 && device % 10 == 3 {
                write_bad(&path, device);
                bad.push(path);
                continue;
            }
            let mut s = sensor(device);
            if let Some(d) = drift(device, log) {
                s.offset = core::array::from_fn(|k| s.offset[k] + d[k]);
            }
            let n = size(i);
            let settings = Settings {
                sensor: s,
                field: earth_field(FIELD),
                trajectory: Trajectory::Tumble { rev_per_s: 0.5, duration: n as f64 / 50.0 },
                rate: 50.0,
                seed: 1000 + i,
            };
            let sim = simulate(&settings).unwrap();
            let mut text = String::from("mx (uT),my (uT),mz (uT)\n");
            for h in &sim.samples {
                text += &format!("{:.4},{:.4},{:.4}\n", h[0], h[1], h[2]);
            }
            std::fs::write(&path, text).unwrap();
        }
    }
    (drifted, bad)
}

/// A bad log: bytes that are no log, a log cut inside a line, or a sensor turned about one axis.
fn write_bad(path: &Path, device: u64) {
    let bytes: Vec<u8> = match device % 3 {
        0 => (0..5000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8).collect(),
        1 => b"mx (uT),my (uT),mz (uT)\n10.0,20.0,30.0\n11.0,21.0,3".to_vec(),
        _ => (0..2000)
            .map(|i| {
                let a = i as f64 * 0.01;
                format!("{:.4},{:.4},{:.4}\n", 30.0 * a.cos(), 30.0 * a.sin(), 5.0)
            })
            .collect::<String>()
            .into_bytes(),
    };
    std::fs::write(path, bytes).unwrap();
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let mut reader = csv::Reader::from_path(path).unwrap();
    reader.records().map(|r| r.unwrap().iter().map(str::to_owned).collect()).collect()
}

#[test]
fn a_fleet_of_a_thousand_logs_goes_into_one_table_and_its_drift_is_found() {
    let dir = scratch("fleet");
    let (drifted, bad) = write_fleet(&dir);
    assert_eq!(drifted.len(), 10);
    let table = scratch("fleet.csv");
    let (dir_s, table_s) = (dir.to_str().unwrap(), table.to_str().unwrap());
    let pattern = r"(?P<device>dev\d+)/(?P<date>\d{4}-\d{2}-\d{2})";
    let args = ["calibrate", dir_s, "--table", table_s, "--device-from", pattern, "--units", "uT"];
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // A row for every log; the bad ones with their reason.
    let rows = csv_rows(&table);
    assert_eq!(rows.len(), (DEVICES * LOGS_PER_DEVICE) as usize);
    for path in &bad {
        let row = rows.iter().find(|r| Path::new(&r[0]) == path).unwrap_or_else(|| panic!("{path:?} has no row"));
        assert_ne!(row[9], "accepted", "{row:?}");
        assert!(!row[10].is_empty(), "a bad log without its reason: {row:?}");
    }
    let accepted = rows.iter().filter(|r| r[9] == "accepted").count();
    assert!(accepted >= rows.len() - bad.len() - 10, "{accepted} accepted");

    // The history: every drifted device flagged, at most 5 % of the others.
    let history = run(&["history", table_s, "--json"]);
    assert!(history.status.success(), "{}", String::from_utf8_lossy(&history.stderr));
    let devices: serde_json::Value = serde_json::from_slice(&history.stdout).unwrap();
    let devices = devices.as_array().unwrap();
    assert_eq!(devices.len(), DEVICES as usize);
    let changed: Vec<&str> =
        devices.iter().filter(|d| d["changed"] == true).map(|d| d["device"].as_str().unwrap()).collect();
    let found = drifted.iter().filter(|d| changed.contains(&d.as_str())).count();
    let false_alarms = changed.iter().filter(|d| !drifted.iter().any(|x| x == *d)).count();
    eprintln!("{found} of {} drifted devices flagged, {false_alarms} of {} others", drifted.len(), DEVICES - 10);
    assert!(found * 100 >= 95 * drifted.len(), "{found} of {} drifted devices flagged", drifted.len());
    assert!(false_alarms * 100 <= 5 * (DEVICES as usize - drifted.len()), "{false_alarms} false alarms: {changed:?}");
    let words = String::from_utf8_lossy(&run(&["history", table_s, "--device", &drifted[0]]).stdout).to_string();
    assert!(words.contains("offset moved") && words.contains("since 2026-"), "{words}");

    // The fleet report: a section per device, the changed ones first, each with its plot.
    let page = scratch("fleet.html");
    assert!(run(&["history", table_s, "--report", page.to_str().unwrap()]).status.success());
    let html = std::fs::read_to_string(&page).unwrap();
    assert_eq!(html.matches("<h2").count(), DEVICES as usize);
    let first = &html[html.find("<h2").unwrap()..];
    assert!(first.starts_with("<h2 class=\"changed\">"), "{}", &first[..80]);
    assert!(html.matches("<svg").count() >= DEVICES as usize - 1);

    // A rerun with nothing new calibrates nothing and leaves the table as it was.
    let before = std::fs::read(&table).unwrap();
    let again = run(&args);
    let said = String::from_utf8_lossy(&again.stderr);
    assert!(said.contains("0 calibrated") && said.contains("1000 already in the table"), "{said}");
    assert_eq!(std::fs::read(&table).unwrap(), before);
}

#[test]
fn parquet_holds_what_csv_holds_and_bad_arguments_are_one_line() {
    let dir = scratch("small-fleet");
    for device in 0..3u64 {
        std::fs::create_dir_all(dir.join(format!("dev{device}"))).unwrap();
        let settings = Settings {
            sensor: sensor(device),
            field: earth_field(FIELD),
            trajectory: Trajectory::Tumble { rev_per_s: 0.5, duration: 20.0 },
            rate: 50.0,
            seed: device,
        };
        let sim = simulate(&settings).unwrap();
        let text: String = sim.samples.iter().map(|h| format!("{},{},{}\n", h[0], h[1], h[2])).collect();
        std::fs::write(dir.join(format!("dev{device}/2026-01-01.csv")), format!("x,y,z\n{text}")).unwrap();
    }
    let dir_s = dir.to_str().unwrap();
    let (csv, parquet) = (scratch("small.csv"), scratch("small.parquet"));
    for t in [&csv, &parquet] {
        let out = run(&["calibrate", dir_s, "--table", t.to_str().unwrap(), "--units", "uT", "-q"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    // The Parquet table reads back to the CSV table's history, value for value.
    let h = |t: &PathBuf| run(&["history", t.to_str().unwrap(), "--json"]).stdout;
    assert_eq!(h(&csv), h(&parquet));
    assert_eq!(csv_rows(&csv).len(), 3);

    assert_one_line_error(&run(&["calibrate", dir_s, "--table", "t.xlsx"]), "expected a table ending .csv or .parquet");
    assert_one_line_error(&run(&["calibrate", dir_s, dir_s]), "2 logs given");
    let table = csv.to_str().unwrap();
    assert_one_line_error(
        &run(&["calibrate", dir_s, "--table", table, "--device-from", "("]),
        "not a regular expression",
    );
    assert_one_line_error(&run(&["history", table, "--device", "nobody"]), "no device nobody");
}
