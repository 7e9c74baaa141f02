//! The paths a user or a damaged file can take that once gave a wrong result, a crash or a hang:
//! each ends in a correct result or in one clear error line.

mod common;

use std::io::Write;
use std::process::{Command, Stdio};

use common::{assert_one_line_error, repo, run, scratch};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
}

/// Runs `calibrate` on `input` fed through standard input, with `args`.
fn calibrate_stdin(path_arg: &str, input: &[u8], args: &[&str]) -> std::process::Output {
    let mut child = cli()
        .args(["calibrate", path_arg, "-q"])
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let input = input.to_vec();
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&input);
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    out
}

#[test]
fn standard_input_and_pipes_give_the_file_s_calibration() {
    for sample in ["data/sample.csv", "data/sample.mcap"] {
        let path = repo().join(sample);
        let from_file = run(&["calibrate", path.to_str().unwrap(), "-q"]);
        assert!(from_file.status.success());
        let bytes = std::fs::read(&path).unwrap();
        for arg in ["-", "/dev/stdin"] {
            let piped = calibrate_stdin(arg, &bytes, &[]);
            assert!(piped.status.success(), "{sample} via {arg}: {}", String::from_utf8_lossy(&piped.stderr));
            // The same calibration: the same JSON (figures and all).
            assert_eq!(
                String::from_utf8_lossy(&piped.stdout),
                String::from_utf8_lossy(&from_file.stdout),
                "{sample} via {arg}"
            );
        }
    }
}

#[test]
fn a_fifo_reads_like_the_file() {
    let fifo = scratch("log.fifo");
    let _ = std::fs::remove_file(&fifo);
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let path = repo().join("data/sample.csv");
    let bytes = std::fs::read(&path).unwrap();
    let f = fifo.clone();
    let writer = std::thread::spawn(move || std::fs::write(f, bytes).unwrap());
    let out = run(&["calibrate", fifo.to_str().unwrap(), "-q"]);
    writer.join().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.stdout, run(&["calibrate", path.to_str().unwrap(), "-q"]).stdout);
}

#[test]
fn an_endless_source_is_refused_at_the_bound() {
    let out = run(&["calibrate", "/dev/zero", "-q"]);
    assert_one_line_error(&out, "more than 1024 MiB without an end");
}

#[test]
fn a_still_sensor_is_refused_by_every_fit_kind() {
    // Noise about one reading: a sphere fits it, and explains nothing.
    let mut text = String::from("x,y,z\n");
    let mut state = 12345u64;
    let mut noise = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0
    };
    for _ in 0..3000 {
        text += &format!("{},{},{}\n", 210.0 + noise(), -30.0 + noise(), 380.0 + noise());
    }
    let log = scratch("still.csv");
    std::fs::write(&log, text).unwrap();
    for fit in ["offset", "diagonal", "full"] {
        let out = run(&["calibrate", log.to_str().unwrap(), "-q", "--force", "--fit", fit]);
        assert_one_line_error(&out, "do not lie on an ellipsoid shell");
    }
}

#[test]
fn a_window_longer_than_the_log_says_so() {
    let log = repo().join("data/sample.csv");
    for (window, rate) in [("1000", "1e7"), ("1000", "50")] {
        let out = run(&["calibrate", log.to_str().unwrap(), "-q", "--window", window, "--rate", rate]);
        assert_one_line_error(&out, "is longer than the log's 22745 samples");
    }
}

#[test]
fn apply_refuses_a_foreign_model_and_warns_when_the_calibration_does_not_fit() {
    let log = repo().join("data/sample.csv");
    let cal = scratch("apply-cal.json");
    assert!(run(&["calibrate", log.to_str().unwrap(), "-q", "-o", cal.to_str().unwrap()]).status.success());
    let text = std::fs::read_to_string(&cal).unwrap();
    let out_csv = scratch("apply-out.csv");
    let (c, l, o) = (cal.to_str().unwrap(), log.to_str().unwrap(), out_csv.to_str().unwrap());

    // A matching calibration: no warning.
    let fine = run(&["apply", c, l, "-o", o]);
    assert!(fine.status.success() && !String::from_utf8_lossy(&fine.stderr).contains("warning"));

    // A mistyped matrix (one entry ten times too large): applied, with a warning that says so.
    let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let m00 = doc["matrix"][0][0].as_f64().unwrap();
    doc["matrix"][0][0] = serde_json::json!(m00 * 10.0);
    let typo = scratch("apply-typo.json");
    std::fs::write(&typo, doc.to_string()).unwrap();
    let warned = run(&["apply", typo.to_str().unwrap(), l, "-o", o]);
    let err = String::from_utf8_lossy(&warned.stderr);
    assert!(warned.status.success() && err.contains("warning") && err.contains("does not belong to this log"), "{err}");

    // Another model or convention: refused.
    for (key, value) in [("model", "h_c = M h_r + b"), ("convention", "row vectors; offset added")] {
        let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        doc[key] = serde_json::json!(value);
        let foreign = scratch("apply-foreign.json");
        std::fs::write(&foreign, doc.to_string()).unwrap();
        assert_one_line_error(&run(&["apply", foreign.to_str().unwrap(), l, "-o", o]), &format!("\"{key}\" must be"));
    }
}

#[test]
fn export_json_keeps_every_field_and_warning() {
    let log = repo().join("tests/data/real/xio-fusion/sensor_data.csv");
    let cal = scratch("forced.json");
    assert!(
        run(&["calibrate", log.to_str().unwrap(), "-q", "--force", "--fit", "offset", "-o", cal.to_str().unwrap()])
            .status
            .success()
    );
    let out = run(&["export", cal.to_str().unwrap(), "--as", "json"]);
    assert!(out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stdout), std::fs::read_to_string(&cal).unwrap());
}

#[test]
fn a_glitch_too_large_to_draw_ends_the_report_with_a_message() {
    let sample = repo().join("data/sample.csv");
    let cal = scratch("glitch-cal.json");
    assert!(run(&["calibrate", sample.to_str().unwrap(), "-q", "-o", cal.to_str().unwrap()]).status.success());
    let text = std::fs::read_to_string(&sample).unwrap();
    let mut text: String = text.lines().skip(2).take(3001).collect::<Vec<_>>().join("\n");
    text += "\n1e200,0,0\n";
    let log = scratch("glitch.csv");
    std::fs::write(&log, text).unwrap();
    let html = scratch("glitch.html");
    let out = run(&["report", log.to_str().unwrap(), cal.to_str().unwrap(), "-o", html.to_str().unwrap()]);
    assert_one_line_error(&out, "sample 3000");
    assert!(!html.exists());
}

#[test]
fn two_axis_groups_in_a_header_are_refused_naming_both() {
    let sample = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    let mut text = String::from("t,x,y,z,x.1,y.1,z.1\n");
    // Past the first minute, in which the sensor rests.
    for (i, row) in sample.lines().skip(3 + 4000).take(8000).enumerate() {
        text += &format!("{},0.01,-0.02,0.98,{row}\n", i as f64 * 0.02);
    }
    let log = scratch("two-groups.csv");
    std::fs::write(&log, text).unwrap();
    let out = run(&["calibrate", log.to_str().unwrap(), "-q"]);
    assert_one_line_error(&out, "x: x or x.1; y: y or y.1; z: z or z.1");
    let chosen = run(&["calibrate", log.to_str().unwrap(), "-q", "--columns", "x.1,y.1,z.1"]);
    assert!(chosen.status.success(), "{}", String::from_utf8_lossy(&chosen.stderr));
}

#[test]
fn units_can_be_declared_for_a_log_that_has_none() {
    let log = repo().join("data/sample.csv");
    let out = run(&["calibrate", log.to_str().unwrap(), "-q", "--units", "counts"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["units"], "counts");
    let broad = repo().join("tests/data/real/broad-03/slow_rotation_C.csv");
    assert_one_line_error(
        &run(&["calibrate", broad.to_str().unwrap(), "-q", "--units", "nT"]),
        "the log says its units are uT, --units says nT",
    );
}

#[test]
fn no_single_byte_flip_of_the_sample_mcap_crashes_the_reader() {
    // Once about 5 % of these aborted on a huge allocation or panicked inside the mcap crate.
    // Every position is equally likely to be hit: a seeded sweep over the whole file, denser over
    // the first and last kilobytes where the headers, the summary and the footer live.
    let original = std::fs::read(repo().join("data/sample.mcap")).unwrap();
    let n = original.len();
    let mut state = 2024u64;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 33) as usize
    };
    let mut positions: Vec<usize> = (0..160).map(|_| next() % n).collect();
    positions.extend((0..60).map(|_| next() % 1024));
    positions.extend((0..60).map(|_| n - 1 - next() % 1024));
    let path = scratch("flipped.mcap");
    let mut refused = 0;
    for &at in &positions {
        let mut bytes = original.clone();
        bytes[at] ^= 1 << (next() % 8);
        std::fs::write(&path, &bytes).unwrap();
        let out = run(&["calibrate", path.to_str().unwrap(), "-q", "--force"]);
        let err = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => {}
            Some(1) => {
                refused += 1;
                assert_eq!(err.lines().count(), 1, "byte {at}: {err}");
                assert!(err.starts_with("magcal-cli: error: "), "byte {at}: {err}");
            }
            other => panic!("byte {at}: exit {other:?} (a crash): {err}"),
        }
    }
    assert!(refused > 0, "no flip was detected at all: the checks are not running");
}

#[test]
fn a_byte_order_mark_is_not_part_of_the_first_field() {
    let sample = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    let rows: Vec<&str> = sample.lines().skip(3).collect();
    let plain = scratch("plain.csv");
    let body = rows.join("\n") + "\n";
    std::fs::write(&plain, &body).unwrap();
    for text in [format!("\u{feff}{body}"), format!("\u{feff}mx,my,mz\n{body}")] {
        let marked = scratch("bom.csv");
        std::fs::write(&marked, text).unwrap();
        let out = run(&["calibrate", marked.to_str().unwrap(), "-q"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let reference: serde_json::Value =
            serde_json::from_slice(&run(&["calibrate", plain.to_str().unwrap(), "-q"]).stdout).unwrap();
        assert_eq!(doc["matrix"], reference["matrix"]);
    }
}

#[test]
fn a_field_too_large_for_its_square_is_refused_as_such() {
    let log = repo().join("data/sample.csv");
    assert_one_line_error(
        &run(&["calibrate", log.to_str().unwrap(), "-q", "--field", "1e308"]),
        "whose square is a normal number",
    );
    let fine = run(&["calibrate", log.to_str().unwrap(), "-q", "--field", "1e150"]);
    assert!(fine.status.success(), "{}", String::from_utf8_lossy(&fine.stderr));
}

/// An MCAP file cut short by another process while it is read: a clean error or the calibration
/// of what was there, never SIGBUS (a mapped reader dies when the pages behind its map vanish).
#[test]
fn an_mcap_that_shrinks_while_it_is_read_never_kills_the_reader() {
    use std::os::unix::process::ExitStatusExt;
    let original = std::fs::read(repo().join("data/sample.mcap")).unwrap();
    let path = scratch("shrinking.mcap");
    for round in 0..12 {
        std::fs::write(&path, &original).unwrap();
        let child = cli()
            .args(["calibrate", path.to_str().unwrap(), "-q"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Cut the file at a different moment and length each round, while the reader runs.
        std::thread::sleep(std::time::Duration::from_micros(500 * round));
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len((original.len() / (round as usize + 2)) as u64).unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(out.status.signal().is_none(), "round {round}: killed by signal {:?}", out.status.signal());
        assert!(matches!(out.status.code(), Some(0 | 1)), "round {round}: {:?}", out.status);
        if !out.status.success() {
            assert_one_line_error(&out, "");
        }
    }
}

/// The JSON of `calibrate FILE` with `args`, and its stderr.
fn calibrate_json(path: &std::path::Path, args: &[&str]) -> (serde_json::Value, String) {
    let out = cli().arg("calibrate").arg(path).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{}: {err}", path.display());
    (serde_json::from_slice(&out.stdout).unwrap(), err)
}

/// A recording cut mid-line (text) or mid-record (MCAP) is refused, naming --salvage; with it,
/// the complete lines or records give the calibration of the file cut cleanly before the damage,
/// and the warning (on stderr and in the JSON) says what was dropped.
#[test]
fn salvage_uses_the_complete_part_of_a_cut_file() {
    let csv = std::fs::read(repo().join("data/sample.csv")).unwrap();
    let mcap = std::fs::read(repo().join("data/sample.mcap")).unwrap();
    // Cut points inside a line / inside a record, at several places. A line cut inside its last
    // number still reads as a line (a file may lawfully end without a line end), so only
    // --salvage, which drops whatever follows the last line end, is safe from it.
    let cases: Vec<(&str, &[u8], usize, bool)> = vec![
        ("csv", &csv, 200_003, true),
        ("csv", &csv, 150_004, true),
        ("csv", &csv, csv.len() - 2, false),
        ("mcap", &mcap, 900_000, true),
        ("mcap", &mcap, 1_500_000, true),
        ("mcap", &mcap, mcap.len() - 5, true),
    ];
    for (i, (ext, bytes, cut, refused)) in cases.into_iter().enumerate() {
        let path = scratch(&format!("cut{i}.{ext}"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        if refused {
            assert_one_line_error(&cli().arg("calibrate").arg(&path).arg("-q").output().unwrap(), "--salvage");
        }
        let (salvaged, err) = calibrate_json(&path, &["--salvage"]);
        let warning = err.lines().find(|l| l.contains("salvaged:")).unwrap_or_else(|| panic!("{err}"));
        assert!(warning.starts_with("magcal-cli: warning: "), "{warning}");
        let warnings = salvaged["warnings"].as_array().unwrap();
        assert!(
            warnings.iter().any(|w| w.as_str().unwrap().starts_with("salvaged: the file ends inside")),
            "{warnings:?}"
        );
        // The file cut at the last complete line / record reads without --salvage, to the same calibration.
        let clean_end = match ext {
            "csv" => bytes[..cut].iter().rposition(|&b| b == b'\n').unwrap() + 1,
            _ => {
                let at: usize = warning.split(" at byte ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
                at
            }
        };
        let clean = scratch(&format!("clean{i}.{ext}"));
        std::fs::write(&clean, &bytes[..clean_end]).unwrap();
        let (whole, _) = calibrate_json(&clean, &["-q"]);
        for key in ["matrix", "offset", "field", "samples", "after"] {
            assert_eq!(salvaged[key], whole[key], "{ext} cut at {cut}: {key}");
        }
    }
    // Nothing complete to salvage: one line without a line end.
    let path = scratch("one-line.csv");
    std::fs::write(&path, b"1,2,3").unwrap();
    assert_one_line_error(&cli().arg("calibrate").arg(&path).arg("--salvage").output().unwrap(), "nothing complete");
}

#[test]
fn a_calibration_file_that_never_ends_is_refused_at_its_bound() {
    // A device given where the calibration JSON goes is read up to 16 MiB, then refused.
    for command in
        [&["export", "/dev/zero", "--as", "json"][..], &["apply", "/dev/zero", "data/sample.csv", "-o", "x.csv"]]
    {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
            .current_dir(repo())
            .args(command)
            .output()
            .unwrap();
        assert_one_line_error(&out, "/dev/zero: more than 16 MiB: expected a magcal calibration JSON");
    }
}
