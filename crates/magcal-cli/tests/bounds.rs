//! Every read, decompression, session and simulation is bounded by what its input declares and by
//! a budget: a small or endless input cannot take the memory or the time of the machine.

mod common;

use std::io::Write;
use std::process::{Command, Output, Stdio};

use common::{assert_one_line_error, repo, run, scratch};

/// The sample log's rows (x,y,z), as text lines.
fn sample_rows() -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    text.lines().skip(3).map(str::to_owned).collect()
}

/// Runs magcal-cli with `args` under an address-space limit of `kib` KiB (`ulimit -v`): an
/// allocation beyond it fails at once, where the kernel would otherwise over-commit and a test
/// could not tell a bounded reader from one that merely got lucky. One malloc arena, so that the
/// address space is what the process allocates (glibc reserves 64 MiB per thread otherwise).
fn run_limited(kib: u64, args: &[&str]) -> Output {
    Command::new("sh")
        .env("MALLOC_ARENA_MAX", "1")
        .arg("-c")
        .arg(format!("ulimit -v {kib} && exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_magcal-cli"))
        .args(args)
        .output()
        .unwrap()
}

/// A table padded with 10⁸ blank lines reserves room for its rows, not for its lines (it once
/// asked for 24 bytes a line and aborted: "memory allocation of 25752072024 bytes failed").
#[test]
fn blank_lines_after_the_table_cost_nothing() {
    let path = scratch("padded.csv");
    let mut text = String::from("x,y,z\n");
    for row in sample_rows() {
        text += &row;
        text.push('\n');
    }
    text.extend(std::iter::repeat_n('\n', 100_000_000));
    std::fs::write(&path, text).unwrap();
    let out = run_limited(1_000_000, &["calibrate", path.to_str().unwrap(), "-q"]);
    assert!(out.status.success(), "{:?}: {}", out.status, String::from_utf8_lossy(&out.stderr));
    std::fs::remove_file(&path).unwrap();
}

/// Thousands of comment lines before the table: the layout is found in a prefix that grows, not
/// by splitting every line of the file at once (2,000,000 rows once took about 3 × the memory of
/// their samples and the text; the limit here is twice what the reader needs).
#[test]
fn a_long_preamble_does_not_hold_the_whole_file_split() {
    let path = scratch("preamble.csv");
    let rows = sample_rows();
    let mut text = "# a comment line before the table\n".repeat(5000) + "x,y,z\n";
    for row in rows.iter().cycle().take(2_000_000) {
        text += row;
        text.push('\n');
    }
    std::fs::write(&path, text).unwrap();
    let out = run_limited(200_000, &["calibrate", path.to_str().unwrap(), "-q", "--force"]);
    assert!(out.status.success(), "{:?}: {}", out.status, String::from_utf8_lossy(&out.stderr));
    std::fs::remove_file(&path).unwrap();
}

/// A header of a million columns is not a table of readings: refused at once, in a short line
/// (it once took 27 s and wrote an 8.9 MB error line).
#[test]
fn a_line_longer_than_a_row_of_readings_is_refused_at_once() {
    let path = scratch("wide.csv");
    let header: Vec<String> = (0..1_000_000).map(|i| format!("c{i}")).collect();
    let row = vec!["1"; 1_000_000];
    std::fs::write(&path, format!("{}\n{}\n", header.join(","), row.join(","))).unwrap();
    let out = run(&["calibrate", path.to_str().unwrap(), "-q"]);
    let expected = format!("line 1 is {} bytes long: expected lines of at most 65536 bytes", header.join(",").len());
    assert_one_line_error(&out, &expected);
    assert!(out.stderr.len() < 300, "{} bytes of error", out.stderr.len());
    // A wide but legal header that names no magnetometer lists some of its columns, not all.
    let names: Vec<String> = (0..5000).map(|i| format!("c{i}")).collect();
    let ones = vec!["1"; 5000].join(",");
    std::fs::write(&path, format!("{}\n{ones}\n{ones}\n{ones}\n{ones}\n", names.join(","))).unwrap();
    let out = run(&["calibrate", path.to_str().unwrap(), "-q"]);
    assert_one_line_error(&out, "and 4980 more");
    assert!(out.stderr.len() < 600, "{} bytes of error", out.stderr.len());
}

/// `yes 1.5,2.5,3.5 | magcal-cli live -` once grew by 120 MB/s until it aborted: the session
/// stops at calibrate's bound for a stream and says so (here the readings are all one, so the
/// calibration is then refused).
#[test]
fn an_endless_stream_ends_the_live_session_at_its_bound() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
        .args(["live", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        let block = "1.5,2.5,3.5\n".repeat(100_000);
        while stdin.write_all(block.as_bytes()).is_ok() {}
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the session reached its bound of readings") && err.contains("44739242 readings"), "{err}");
}

/// The simulated tumbling takes a step per 0.1° of rotation: a rotation faster than half a turn
/// per sample, or more steps than a minute's work, is refused instead of run.
#[test]
fn a_simulation_that_would_not_end_is_refused() {
    let out = scratch("fast.csv");
    let o = out.to_str().unwrap();
    assert_one_line_error(
        &run(&["simulate", "--duration", "1", "--rotation", "1e5", "-o", o]),
        "at most half a revolution per sample",
    );
    assert_one_line_error(
        &run(&["simulate", "--duration", "100000", "--rotation", "10", "-o", o]),
        "at most 1,000,000,000 steps",
    );
    assert!(!out.exists());
}
