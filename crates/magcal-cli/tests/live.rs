//! `magcal-cli live` end to end: a stream written slowly into standard input, a serial port
//! (a pseudo-terminal pair from socat) that vanishes, the terminal view in tmux at 80×24, and
//! files followed while another process writes them.
//!
//! socat and tmux come from Debian's packages (scripts/test installs them when it can); a test
//! whose tool is missing says so and checks nothing else.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{assert_one_line_error, repo, run, scratch};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
}

/// `magcal-cli ARGS` started with its standard input, output and error piped to this test.
fn piped(args: &[&str]) -> Child {
    cli().args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

/// A hand-like tumbling run of a simulated fluxgate (nT, 100 Hz, 1 nT noise): the header line
/// and the rows.
fn tumbling(name: &str, seconds: u32, seed: u32) -> (String, Vec<String>) {
    let path = scratch(&format!("{name}.csv"));
    let out = run(&[
        "simulate",
        "--duration",
        &seconds.to_string(),
        "--rate",
        "100",
        "--noise",
        "1",
        "--seed",
        &seed.to_string(),
        "-o",
        path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines().map(|l| format!("{l}\n"));
    (lines.next().unwrap(), lines.collect())
}

/// Waits for `child` to exit, at most `limit`; kills it and fails past that.
fn wait(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("magcal-cli live did not stop within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr_of(child: &mut Child) -> String {
    let mut s = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut s).unwrap();
    s
}

/// `calibrate RECORD` with `options`: its JSON.
fn calibrate(record: &Path, options: &[&str]) -> Vec<u8> {
    let mut args = vec!["calibrate", record.to_str().unwrap(), "-q"];
    args.extend_from_slice(options);
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out.stdout
}

fn rows(csv: &Path) -> usize {
    std::fs::read_to_string(csv).unwrap().lines().count() - 1
}

/// Fails, naming it, when `tool` cannot be run: the tests that need one are ignored by default
/// and run by scripts/test only where the tool is found.
fn need(tool: &str) {
    assert!(Command::new(tool).arg("-V").output().is_ok(), "{tool} is not installed: this test needs it");
}

#[test]
fn stops_by_itself_on_a_slow_stream_with_the_calibration_calibrate_gives_on_the_record() {
    let (header, lines) = tumbling("slow", 60, 3);
    let (record, cal) = (scratch("slow-raw.csv"), scratch("slow-cal.json"));
    let mut child = cli()
        .args(["live", "-", "--tolerance", "2nT", "--record", record.to_str().unwrap(), "-o", cal.to_str().unwrap()])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // 10 readings every 10 ms (ten times the sensor's rate), with a junk line now and then,
    // until live stops reading (a broken pipe) or the run is over.
    let writer = std::thread::spawn(move || {
        let mut written = 0;
        let _ = stdin.write_all(header.as_bytes());
        for (i, chunk) in lines.chunks(10).enumerate() {
            let junk = if i % 7 == 3 { "sensor says hello\n" } else { "" };
            if stdin.write_all((chunk.concat() + junk).as_bytes()).is_err() {
                break;
            }
            written += chunk.len();
            std::thread::sleep(Duration::from_millis(10));
        }
        written
    });
    let status = wait(&mut child, Duration::from_secs(60));
    let err = stderr_of(&mut child);
    let written = writer.join().unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("the predicted error is within the tolerance"), "{err}");
    assert!(err.contains(" bad lines (the first: line "), "{err}");
    // It stopped while the stream went on, on the readings it had.
    let n = rows(&record);
    assert!(n < 6000 && n <= written, "{n} readings recorded, {written} written");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&cal).unwrap()).unwrap();
    assert_eq!(doc["samples"].as_u64(), Some(n as u64));
    let predicted = doc["uncertainty"]["rms"].as_f64().unwrap();
    assert!(predicted <= 2.0 && doc["uncertainty"]["doubt"].is_null(), "{predicted}");
    assert!(doc["warnings"].as_array().unwrap().iter().all(|w| w["kind"] != "above_tolerance"), "{doc}");
    // calibrate on the record gives the same calibration, to the bit.
    assert_eq!(calibrate(&record, &["--tolerance", "2nT"]), std::fs::read(&cal).unwrap());
}

#[test]
fn a_stream_that_ends_first_is_calibrated_or_refused_as_calibrate_would() {
    let (header, lines) = tumbling("ends", 20, 4);
    let input = header + &lines.concat();
    for (tolerance, accepted) in [("5nT", true), ("0.001nT", false)] {
        let record = scratch(&format!("ends-{tolerance}.mcap"));
        let mut child = piped(&["live", "-", "--tolerance", tolerance, "--record", record.to_str().unwrap()]);
        // Fast: the whole stream may come before the first fit.
        child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.success(), accepted, "{err}");
        let expected = run(&["calibrate", record.to_str().unwrap(), "-q", "--tolerance", tolerance]);
        assert_eq!(expected.status.success(), accepted);
        if accepted {
            // The MCAP record says its units, so calibrate needs no --units; the same JSON.
            assert_eq!(out.stdout, expected.stdout);
        } else {
            assert!(err.contains("the source ended"), "{err}");
            assert!(err.contains("refused: predicted error too large"), "{err}");
            assert!(out.stdout.is_empty());
        }
    }
}

#[test]
#[ignore = "needs socat: scripts/test runs it where socat is found"]
fn a_serial_port_read_through_socat_and_its_vanishing() {
    need("socat");
    let dir = scratch("serial");
    std::fs::create_dir_all(&dir).unwrap();
    let (port, board) = (dir.join("ttyACM0"), dir.join("board"));
    let mut socat = Command::new("socat")
        .arg(format!("pty,raw,echo=0,link={}", port.display()))
        .arg(format!("pty,raw,echo=0,link={}", board.display()))
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !(port.exists() && board.exists()) {
        assert!(start.elapsed() < Duration::from_secs(10), "socat made no pseudo-terminals");
        std::thread::sleep(Duration::from_millis(20));
    }
    let record = dir.join("raw.csv");
    // A tolerance no run of this length reaches: it reads until the port goes.
    let mut live = cli()
        .args(["live", "--serial", port.to_str().unwrap(), "--baud", "115200", "--tolerance", "1e-6nT", "-q"])
        .args(["--record", record.to_str().unwrap(), "-o", dir.join("cal.json").to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // The board speaks MotionCal's protocol: counts of 0.1 µT after six IMU values.
    let (_, lines) = tumbling("serial", 15, 5);
    let mut expected = Vec::new();
    {
        let mut tty = std::fs::OpenOptions::new().write(true).open(&board).unwrap();
        tty.write_all(b"MPU ready\n").unwrap();
        for chunk in lines.chunks(25) {
            let mut text = String::new();
            for line in chunk {
                let v: Vec<f64> = line.trim().split(',').skip(1).map(|c| c.parse().unwrap()).collect();
                // nT to counts of 0.1 µT (100 nT).
                let counts: Vec<i64> = v.iter().map(|x| (x / 100.0).round() as i64).collect();
                text += &format!("Raw:0,0,8192,0,0,0,{},{},{}\n", counts[0], counts[1], counts[2]);
                expected.push(counts.iter().map(|&c| c as f64 / 10.0).collect::<Vec<f64>>());
            }
            text += "Raw:garbage\n";
            tty.write_all(text.as_bytes()).unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    std::thread::sleep(Duration::from_millis(700));
    assert!(live.try_wait().unwrap().is_none(), "live stopped before the port vanished");
    socat.kill().unwrap();
    socat.wait().unwrap();
    let status = wait(&mut live, Duration::from_secs(20));
    let out = std::process::Output { status, stdout: Vec::new(), stderr: stderr_of(&mut live).into_bytes() };
    assert_one_line_error(&out, "vanished (unplugged?)");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{} readings read before, kept in", expected.len())), "{err}");
    // Every reading sent is in the record, in µT, and in order.
    let text = std::fs::read_to_string(&record).unwrap();
    let mut got = text.lines();
    assert_eq!(got.next(), Some("x (uT),y (uT),z (uT)"));
    let got: Vec<Vec<f64>> = got.map(|l| l.split(',').map(|c| c.parse().unwrap()).collect()).collect();
    assert_eq!(got, expected);
    assert!(!dir.join("cal.json").exists());
}

#[test]
fn follows_a_csv_that_another_process_appends_to() {
    let (header, lines) = tumbling("appended", 60, 6);
    let dir = scratch("appended");
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("log.csv");
    std::fs::write(&log, &header).unwrap();
    for (i, chunk) in lines.chunks(40).enumerate() {
        // Cut inside a line, as a writer flushes its buffer.
        std::fs::write(dir.join(format!("part{i:04}")), chunk.concat()).unwrap();
    }
    let writer = Command::new("sh")
        .arg("-c")
        .arg("for f in part*; do cat \"$f\" >> log.csv; sleep 0.02; done")
        .current_dir(&dir)
        .spawn()
        .unwrap();
    let record = dir.join("raw.csv");
    let out = cli()
        .args(["live", log.to_str().unwrap(), "--tolerance", "1nT", "--record", record.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    drop(writer);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(rows(&record) < lines.len());
    assert_eq!(calibrate(&record, &["--tolerance", "1nT"]), out.stdout);
}

#[test]
fn follows_an_mcap_file_to_its_footer() {
    let mcap = scratch("follow.mcap");
    assert!(run(&["simulate", "--samples", "3000", "--seed", "7", "-o", mcap.to_str().unwrap()]).status.success());
    let record = scratch("follow-raw.csv");
    let out = cli()
        .args(["live", mcap.to_str().unwrap(), "--tolerance", "1e-15", "--force", "--record", record.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("the source ended"), "{err}");
    assert_eq!(rows(&record), 3000);
    let whole = calibrate(&mcap, &["--tolerance", "1e-15", "--force"]);
    assert_eq!(out.stdout, whole);
}

#[test]
fn mcap_through_standard_input_and_a_choice_of_topic() {
    let fixtures = common::repo().join("tests/data/mcap");
    let two = fixtures.join("two_topics.mcap");
    let stdin = |path: &Path, args: &[&str]| {
        let mut all = vec!["live", "-", "--tolerance", "1e-15", "--force", "-q"];
        all.extend_from_slice(args);
        cli().args(all).stdin(std::fs::File::open(path).unwrap()).output().unwrap()
    };
    let out = stdin(&fixtures.join("zstd.mcap"), &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.stdout, calibrate(&fixtures.join("zstd.mcap"), &["--tolerance", "1e-15", "--force"]));
    assert_one_line_error(&stdin(&two, &[]), "several magnetometer channels: ");
    let out = stdin(&two, &["--topic", "/compass/mag"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.stdout, calibrate(&two, &["--topic", "/compass/mag", "--tolerance", "1e-15", "--force"]));
}

/// The screen of tmux session `session`.
fn screen(session: &str) -> String {
    let out = Command::new("tmux").args(["capture-pane", "-p", "-t", session]).output().unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
#[ignore = "needs tmux: scripts/test runs it where tmux is found"]
fn the_terminal_view_at_80_by_24_in_tmux() {
    need("tmux");
    let (header, lines) = tumbling("tmux", 60, 8);
    let dir = scratch("tmux");
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("log.csv");
    std::fs::write(&log, header).unwrap();
    let session = format!("magcal-live-{}", std::process::id());
    let bin = env!("CARGO_BIN_EXE_magcal-cli");
    let command = format!("{bin} live log.csv --tolerance 0.05nT -o cal.json; echo exit $? > done; sleep 60");
    let status = Command::new("tmux")
        .args(["-L", &session, "new-session", "-d", "-s", &session, "-x", "80", "-y", "24", "-c"])
        .arg(&dir)
        .arg(command)
        .status()
        .unwrap();
    assert!(status.success());
    let tmux = |args: &[&str]| {
        let mut all = vec!["-L", &session];
        all.extend_from_slice(args);
        Command::new("tmux").args(all).output().unwrap()
    };
    let capture = || String::from_utf8_lossy(&tmux(&["capture-pane", "-p", "-t", &session]).stdout).into_owned();
    let _ = screen; // the default server's panes are not ours
    let mut screens = Vec::new();
    let mut appended = 0;
    for (i, chunk) in lines.chunks(50).enumerate().take(12) {
        let mut f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
        f.write_all(chunk.concat().as_bytes()).unwrap();
        appended += chunk.len();
        std::thread::sleep(Duration::from_millis(400));
        if i % 4 == 3 {
            screens.push(capture());
        }
    }
    let _ = tmux(&["send-keys", "-t", &session, "q"]);
    std::thread::sleep(Duration::from_millis(500));
    let question = capture();
    let _ = tmux(&["send-keys", "-t", &session, "y"]);
    let start = Instant::now();
    while !dir.join("done").exists() && start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let after = String::from_utf8_lossy(&tmux(&["capture-pane", "-p", "-S", "-", "-t", &session]).stdout).into_owned();
    let _ = tmux(&["kill-server"]);
    std::fs::write(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("live-screen.txt"), &screens[1]).unwrap();

    for s in &screens {
        let rows: Vec<&str> = s.lines().collect();
        assert!(rows.len() <= 24 && rows.iter().all(|r| r.chars().count() <= 80), "{s}");
        assert!(s.contains("magcal live: "), "{s}");
        assert!(s.contains("coverage ") && s.contains("% of the sphere"), "{s}");
        assert!(s.contains("predicted error "), "{s}");
        assert!(s.contains("point the sensor"), "{s}");
        assert!(s.contains('█') && s.contains('·'), "{s}");
    }
    let readings = |s: &str| -> usize {
        let at = s.find("readings ").expect("a readings count") + "readings ".len();
        s[at..].split_whitespace().next().unwrap().parse().unwrap()
    };
    // Updating: more readings, more of the sphere filled.
    let counts: Vec<usize> = screens.iter().map(|s| readings(s)).collect();
    assert!(counts.windows(2).all(|w| w[0] < w[1]) && counts[2] <= appended, "{counts:?}");
    let filled: Vec<usize> = screens.iter().map(|s| s.matches('█').count()).collect();
    assert!(filled.windows(2).all(|w| w[0] <= w[1]) && filled[0] < filled[2], "{filled:?}");
    assert!(question.contains("Stop: keep the calibration"), "{question}");
    assert_eq!(std::fs::read_to_string(dir.join("done")).unwrap().trim(), "exit 0", "{after}");
    assert!(after.contains("stopped by a key, the calibration kept"), "{after}");
    assert!(dir.join("cal.json").exists());
}

#[test]
fn sigint_without_a_terminal_finishes_as_if_the_stream_had_ended() {
    let (header, lines) = tumbling("sigint", 20, 9);
    let mut child = piped(&["live", "-", "--tolerance", "1e-6nT", "--force"]);
    // The stream stays open: only the signal ends the session.
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all((header + &lines.concat()).as_bytes()).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    drop(stdin);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("magcal-cli live: interrupted after"), "{err}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["samples"].as_u64(), Some(lines.len() as u64));
}

#[test]
fn a_followed_file_that_shrinks_ends_the_session() {
    let (header, lines) = tumbling("shrinks", 10, 10);
    let log = scratch("shrinks.csv");
    std::fs::write(&log, header + &lines.concat()).unwrap();
    let mut child = cli()
        .args(["live", log.to_str().unwrap(), "--tolerance", "1e-6nT", "-q"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    std::fs::write(&log, "x,y,z\n").unwrap();
    let status = wait(&mut child, Duration::from_secs(20));
    let out = std::process::Output { status, stdout: Vec::new(), stderr: stderr_of(&mut child).into_bytes() };
    assert_one_line_error(&out, "while followed: expected a file that only grows");
}

#[test]
fn bad_sources_get_one_line() {
    assert_one_line_error(&run(&["live", "no-such-file.csv"]), "cannot read no-such-file.csv");
    assert_one_line_error(&run(&["live", "-", "--record", "raw.json"]), "expected a file name ending in .csv or .mcap");
    assert_one_line_error(&run(&["live", "-", "--salvage"]), "--salvage");
    assert_one_line_error(
        &run(&["live", "--serial", "/dev/no-such-port"]),
        "cannot open serial port /dev/no-such-port",
    );
    let out = cli().args(["live", "-"]).stdin(Stdio::null()).output().unwrap();
    assert_one_line_error(&out, "ended without any data");
    let junk = "no readings here\n".repeat(80);
    let mut child = piped(&["live", "-"]);
    child.stdin.take().unwrap().write_all(junk.as_bytes()).unwrap();
    assert_one_line_error(&child.wait_with_output().unwrap(), "lines hold no table of readings");
}

/// A complete file that does not grow: the session ends (3 of 10 runs once waited forever for a
/// second fit on more readings that could not come), with the calibration `calibrate` gives on
/// the whole file; where that fit is not within the tolerance, it says it is waiting.
#[test]
fn a_complete_file_ends_the_session_or_says_it_waits() {
    let sample = repo().join("data/sample.csv");
    // Read in several pieces: two fits on growing readings may end it first, or the quiet does.
    for _ in 0..3 {
        let out = scratch("settled.json");
        let mut child = piped(&["live", sample.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        let status = wait(&mut child, Duration::from_secs(60));
        let err = stderr_of(&mut child);
        assert!(status.success() && err.contains("and 22745 readings"), "{err}");
        assert_eq!(std::fs::read(&out).unwrap(), calibrate(&sample, &[]));
    }
    // Read in one piece: one fit of every reading, and then nothing more can come.
    let (header, lines) = tumbling("complete", 10, 12);
    let small = scratch("complete.csv");
    std::fs::write(&small, header + &lines.concat()).unwrap();
    let out = scratch("complete.json");
    let mut child = piped(&["live", small.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    let status = wait(&mut child, Duration::from_secs(60));
    let err = stderr_of(&mut child);
    assert!(status.success(), "{err}");
    assert!(err.contains("no reading for 2 s, and the fit of every reading is within the tolerance"), "{err}");
    assert_eq!(std::fs::read(&out).unwrap(), calibrate(&small, &[]));
    let mut child = piped(&["live", small.to_str().unwrap(), "--tolerance", "1e-6nT"]);
    let start = Instant::now();
    let mut seen = String::new();
    let mut err = child.stderr.take().unwrap();
    let mut buf = [0u8; 4096];
    // Read until the whole line has come (a read may end inside it).
    let needle = format!("the fit of all {} is not within the tolerance", lines.len());
    while !seen.contains(&needle) && start.elapsed() < Duration::from_secs(60) {
        let n = std::io::Read::read(&mut err, &mut buf).unwrap();
        if n == 0 {
            break;
        }
        seen += &String::from_utf8_lossy(&buf[..n]);
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(seen.contains("waiting: no reading for 2 s") && seen.contains(&needle), "{seen}");
}

/// A logger that rotates renames the file it writes and starts a new one: the session reads the
/// old file to its end and stops, instead of waiting on a file nobody writes.
#[test]
fn a_followed_file_renamed_and_replaced_ends_its_reading() {
    let (header, lines) = tumbling("rotated", 10, 11);
    let log = scratch("rotated.csv");
    std::fs::write(&log, header.clone() + &lines[..300].concat()).unwrap();
    let mut child = piped(&["live", log.to_str().unwrap(), "--tolerance", "1e-6nT", "--force", "-q"]);
    // Time for the session to open the file before the logger rotates it.
    std::thread::sleep(Duration::from_millis(1500));
    std::fs::rename(&log, scratch("rotated.1.csv")).unwrap();
    std::fs::write(&log, header).unwrap();
    let status = wait(&mut child, Duration::from_secs(30));
    let err = stderr_of(&mut child);
    assert!(status.success(), "{err}");
}

/// A board that prints a long banner before its table (100 lines: more than the 64 a stream's
/// layout was once looked for in) streams what `calibrate` reads from the same text.
#[test]
fn a_long_banner_before_the_readings_is_read_past() {
    let sample = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    let text = "board v1.2 starting, sensor ok\n".repeat(100) + &sample;
    let log = scratch("banner.csv");
    std::fs::write(&log, &text).unwrap();
    let mut child = piped(&["live", "-", "-q"]);
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(text.as_bytes()).unwrap();
    drop(stdin);
    let status = wait(&mut child, Duration::from_secs(60));
    let mut out = Vec::new();
    std::io::Read::read_to_end(child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert!(status.success(), "{}", stderr_of(&mut child));
    assert_eq!(out, calibrate(&log, &[]));
}

/// An MCAP stream cut inside a chunk: the chunk is dropped with its messages and counted as bad,
/// not read "with 0 bad messages"; one that ends between records (a crashed recording) is whole.
#[test]
fn an_mcap_stream_cut_inside_a_chunk_says_what_it_dropped() {
    let whole = std::fs::read(repo().join("data/sample.mcap")).unwrap();
    for (bytes, expect) in [(&whole[..1_000_000], Some("ends inside the chunk at byte")), (&whole[..], None)] {
        let mut child = piped(&["live", "-", "--force"]);
        let mut stdin = child.stdin.take().unwrap();
        stdin.write_all(bytes).unwrap();
        drop(stdin);
        let status = wait(&mut child, Duration::from_secs(60));
        let err = stderr_of(&mut child);
        assert!(status.success(), "{err}");
        match expect {
            Some(what) => assert!(err.contains("1 bad messages") && err.contains(what), "{err}"),
            None => assert!(err.contains("0 bad messages"), "{err}"),
        }
    }
}
