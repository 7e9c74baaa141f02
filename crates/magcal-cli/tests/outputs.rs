//! Outputs never cost another file: not an input, not a device, not a link, not its
//! permissions; no temporary file left behind, even when the run is interrupted.

mod common;

use std::os::unix::fs::{PermissionsExt, symlink};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{assert_one_line_error, repo, run};

/// A fresh directory holding a copy of the sample log and of a calibration of it.
fn workspace(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("magcal-outputs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("log.csv");
    std::fs::copy(repo().join("data/sample.csv"), &log).unwrap();
    let cal = dir.join("cal.json");
    let out = run(&["calibrate", log.to_str().unwrap(), "-q", "-o", cal.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    (dir, log, cal)
}

fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let (dir, log, cal) = workspace("same");
    let before = std::fs::read(&log).unwrap();
    let (l, c) = (log.to_str().unwrap(), cal.to_str().unwrap());
    let link = dir.join("hard-link.csv");
    std::fs::hard_link(&log, &link).unwrap();
    let spelled = dir.join(".").join("log.csv");
    let page = dir.join("page.html");
    std::fs::copy(&log, &page).unwrap(); // an input that is also a valid report output name
    let p = page.to_str().unwrap();
    for args in [
        vec!["calibrate", l, "-q", "-o", l],
        vec!["calibrate", l, "-q", "-o", link.to_str().unwrap()],
        vec!["calibrate", l, "-q", "-o", spelled.to_str().unwrap()],
        vec!["apply", c, l, "-q", "-o", l],
        vec!["export", c, "--as", "json", "-o", c],
        vec!["report", p, c, "-o", p],
    ] {
        let out = run(&args);
        assert_one_line_error(&out, "is the input");
        assert_eq!(std::fs::read(&log).unwrap(), before, "{args:?}");
    }
    assert!(leftovers(&dir).is_empty());
}

#[test]
fn standard_input_redirected_from_a_file_is_that_input() {
    let (dir, log, cal) = workspace("stdin");
    let before = std::fs::read(&log).unwrap();
    let (l, c) = (log.to_str().unwrap(), cal.to_str().unwrap());
    for args in [vec!["apply", c, "-", "-q", "-o", l], vec!["calibrate", "-", "-q", "-o", l]] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
            .args(&args)
            .stdin(std::fs::File::open(&log).unwrap())
            .output()
            .unwrap();
        assert_one_line_error(&out, "is the input");
        assert_eq!(std::fs::read(&log).unwrap(), before, "{args:?}");
    }
    assert!(leftovers(&dir).is_empty());
}

#[test]
fn an_output_that_is_not_a_regular_file_is_refused() {
    let (dir, log, _) = workspace("special");
    let l = log.to_str().unwrap();
    let sub = dir.join("a-directory");
    std::fs::create_dir(&sub).unwrap();
    for target in [sub.to_str().unwrap(), "/dev/null"] {
        let out = run(&["calibrate", l, "-q", "-o", target]);
        assert_one_line_error(&out, "exists and is not a regular file");
    }
    assert!(!Path::new("/dev/null").metadata().unwrap().is_file(), "/dev/null is still a device");
    assert!(leftovers(&dir).is_empty() && leftovers(&sub).is_empty());
    let dangling = dir.join("dangling.json");
    symlink(dir.join("nowhere/at/all.json"), &dangling).unwrap();
    assert_one_line_error(
        &run(&["calibrate", l, "-q", "-o", dangling.to_str().unwrap()]),
        "symbolic link to a missing file",
    );
}

#[test]
fn a_link_is_followed_and_permissions_are_kept() {
    let (dir, log, _) = workspace("link");
    let l = log.to_str().unwrap();
    let real = dir.join("real.json");
    std::fs::write(&real, "old").unwrap();
    std::fs::set_permissions(&real, std::fs::Permissions::from_mode(0o600)).unwrap();
    let link = dir.join("link.json");
    symlink(&real, &link).unwrap();
    let out = run(&["calibrate", l, "-q", "-o", link.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link stays a link");
    assert!(std::fs::read_to_string(&real).unwrap().contains("\"format\": \"magcal/1\""));
    assert_eq!(std::fs::metadata(&real).unwrap().permissions().mode() & 0o777, 0o600);
    assert!(leftovers(&dir).is_empty());
}

#[test]
fn an_interrupted_apply_leaves_the_old_output_and_no_temporary_file() {
    let (dir, _, cal) = workspace("signal");
    // A log long enough that apply is still writing when the signal comes.
    let big = dir.join("big.csv");
    let sample = std::fs::read_to_string(repo().join("data/sample.csv")).unwrap();
    let rows: Vec<&str> = sample.lines().skip(3).collect();
    let mut text = String::from("x,y,z\n");
    while text.len() < 60_000_000 {
        for r in &rows {
            text += r;
            text.push('\n');
        }
    }
    std::fs::write(&big, text).unwrap();
    let output = dir.join("calibrated.csv");
    for signal in ["-INT", "-TERM"] {
        std::fs::write(&output, "the old output\n").unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
            .args(["apply", cal.to_str().unwrap(), big.to_str().unwrap(), "-q", "-o", output.to_str().unwrap()])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Wait until the temporary file is being written, then interrupt.
        let start = Instant::now();
        while leftovers(&dir).is_empty() {
            assert!(start.elapsed() < Duration::from_secs(60), "apply never started writing");
            std::thread::sleep(Duration::from_millis(5));
        }
        let status = Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap();
        assert!(status.success());
        let exit = child.wait().unwrap();
        assert_eq!(exit.code(), Some(130), "{signal}: {exit:?}");
        assert_eq!(std::fs::read_to_string(&output).unwrap(), "the old output\n", "{signal}");
        assert!(leftovers(&dir).is_empty(), "{signal}: {:?}", leftovers(&dir));
    }
}

/// A write that fails for want of room names the file it could not write, whichever writer (JSON,
/// CSV, MCAP, HTML, firmware text) hit it, and leaves neither the output nor a temporary file.
/// The shell's file-size limit (with SIGXFSZ ignored, so that the write fails instead of killing
/// the process) stands in for a full disk: the same failed write, without mounting anything.
#[test]
fn a_write_that_does_not_fit_names_the_file() {
    let (dir, log, cal) = workspace("full");
    let bin = env!("CARGO_BIN_EXE_magcal-cli");
    let (log, cal) = (log.to_str().unwrap(), cal.to_str().unwrap());
    let cases: [(&str, Vec<&str>); 7] = [
        ("out.json", vec!["calibrate", log, "--method", "network"]),
        ("out.csv", vec!["apply", cal, log]),
        ("out.mcap", vec!["apply", cal, log]),
        ("out.html", vec!["report", log]),
        ("sim.csv", vec!["simulate"]),
        ("sim.mcap", vec!["simulate"]),
        ("out.h", vec!["export", cal, "--as", "c-header"]),
    ];
    for (name, args) in cases {
        let out_path = dir.join(name);
        // 1 KiB blocks: every one of these outputs is larger than 1 KiB.
        let out = Command::new("sh")
            .arg("-c")
            .arg(r#"trap '' XFSZ; ulimit -f 1; exec "$@""#)
            .arg("sh")
            .arg(bin)
            .args(&args)
            .args(["-o", out_path.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("");
        assert_eq!(out.status.code(), Some(1), "{name}: {err}");
        assert!(last.starts_with("magcal-cli: error: cannot write "), "{name}: {err}");
        assert!(last.contains(out_path.to_str().unwrap()), "{name}: {err}");
        assert_eq!(err.matches("cannot write").count(), 1, "{name}: {err}");
        assert!(!out_path.exists(), "{name}: a partial output was left");
        assert!(leftovers(&dir).is_empty(), "{name}: {:?}", leftovers(&dir));
    }
}
