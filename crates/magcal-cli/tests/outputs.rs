//! Outputs never cost another file: not an input, not a device, not a link, not its
//! permissions; no temporary file left behind, even when the run is interrupted.

mod common;

use std::os::unix::fs::{MetadataExt, PermissionsExt, symlink};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{assert_one_line_error, repo, run};

/// A fresh directory holding a copy of the sample log and of a calibration of it.
fn workspace(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("magcal-outputs-{}-{name}", std::process::id()));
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
    // SIGINT and SIGTERM, and the signals whose default would end the process without a word
    // (a timeout's SIGALRM, a CPU limit's SIGXCPU, a hang-up, a user's signal): 128 + the number.
    for (signal, code) in [("-INT", 130), ("-TERM", 143), ("-HUP", 129), ("-USR1", 138), ("-ALRM", 142), ("-XCPU", 152)]
    {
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
        assert_eq!(exit.code(), Some(code), "{signal}: {exit:?}");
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

/// Every output a command names is checked before it reads, fits or records anything: a run that
/// could not keep its result is refused at once, in one line, and writes nothing.
#[test]
fn every_output_is_checked_before_any_work() {
    let (dir, log, _) = workspace("claimed");
    let l = log.to_str().unwrap();
    let at = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    // live's --record is an output like -o: not the same file, not in a missing directory.
    let same = at("s.csv");
    assert_one_line_error(&run(&["live", l, "--record", &same, "-o", &same]), "is also the output");
    assert!(!Path::new(&same).exists());
    let start = Instant::now();
    assert_one_line_error(&run(&["live", l, "--record", &at("nodir/raw.csv"), "-o", &at("x.json")]), "nodir/raw.csv");
    assert!(start.elapsed() < Duration::from_secs(5), "refused only after the session");
    // Refused before the summary is printed: one line, no calibration on the way.
    assert_one_line_error(&run(&["calibrate", l, "-o", "/dev/null"]), "not a regular file");
    assert_one_line_error(&run(&["calibrate", l, "-o", l]), "is the input");
    assert_one_line_error(&run(&["calibrate", l, "-o", &at("missing/cal.json")]), "missing/cal.json");
    // simulate's truth is claimed with its log: neither is written when one cannot be.
    let truth = dir.join("sim.truth.json");
    std::fs::write(&truth, "kept").unwrap();
    std::fs::set_permissions(&truth, std::fs::Permissions::from_mode(0o444)).unwrap();
    assert_one_line_error(&run(&["simulate", "-o", &at("sim.csv")]), "read-only");
    assert!(!dir.join("sim.csv").exists(), "half an output: the log without its truth");
    assert!(leftovers(&dir).is_empty());
}

#[test]
fn live_from_standard_input_may_not_record_onto_it() {
    let (dir, log, _) = workspace("live-stdin");
    let before = std::fs::read(&log).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
        .args(["live", "-", "--record", log.to_str().unwrap(), "-q"])
        .stdin(std::fs::File::open(&log).unwrap())
        .output()
        .unwrap();
    assert_one_line_error(&out, "is the input");
    assert_eq!(std::fs::read(&log).unwrap(), before);
    assert!(leftovers(&dir).is_empty());
}

/// A read-only file is refused as the shell refuses it, for root too; a file this user may write
/// keeps its owner (root writing a user's output leaves it the user's).
#[test]
fn a_read_only_output_is_refused_and_an_owner_kept() {
    let (dir, log, _) = workspace("owner");
    let l = log.to_str().unwrap();
    let locked = dir.join("locked.json");
    std::fs::write(&locked, "kept").unwrap();
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o444)).unwrap();
    assert_one_line_error(&run(&["calibrate", l, "-q", "-o", locked.to_str().unwrap()]), "read-only");
    assert_eq!(std::fs::read_to_string(&locked).unwrap(), "kept");
    if std::fs::metadata(&log).unwrap().uid() == 0 {
        let theirs = dir.join("theirs.json");
        std::fs::write(&theirs, "old").unwrap();
        let chown = Command::new("chown").args(["65534:65534", theirs.to_str().unwrap()]).status().unwrap();
        assert!(chown.success());
        let out = run(&["calibrate", l, "-q", "-o", theirs.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let meta = std::fs::metadata(&theirs).unwrap();
        assert_eq!((meta.uid(), meta.gid()), (65534, 65534), "the output changed hands");
    }
}

/// The longest name a file system takes (255 bytes) is a legal output: the temporary name beside
/// it is shortened, not refused.
#[test]
fn an_output_with_the_longest_legal_name_is_written() {
    let (dir, log, _) = workspace("long-name");
    for name in ["a".repeat(250) + ".json", "é".repeat(125) + ".json"] {
        let path = dir.join(&name);
        let out = run(&["calibrate", log.to_str().unwrap(), "-q", "-o", path.to_str().unwrap()]);
        assert!(out.status.success(), "{} bytes: {}", name.len(), String::from_utf8_lossy(&out.stderr));
        assert!(std::fs::read_to_string(&path).unwrap().contains("magcal/1"));
    }
    assert!(leftovers(&dir).is_empty());
}

/// `-o -` is standard output where the result can go there (the calibration JSON, an export),
/// and refused where it cannot (a CSV or MCAP, a report, a record): never a file named `-`.
#[test]
fn a_dash_output_is_standard_output_or_refused() {
    let (dir, log, cal) = workspace("dash");
    let (l, c) = (log.to_str().unwrap(), cal.to_str().unwrap());
    let in_dir =
        |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_magcal-cli")).current_dir(&dir).args(args).output().unwrap();
    for args in [vec!["calibrate", l, "-q", "-o", "-"], vec!["export", c, "--as", "json", "-o", "-"]] {
        let out = in_dir(&args);
        assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("magcal/1"), "{args:?}");
    }
    for args in [
        vec!["apply", c, l, "-q", "-o", "-"],
        vec!["report", l, "-q", "-o", "-"],
        vec!["live", l, "-q", "--record", "-"],
    ] {
        assert_one_line_error(&in_dir(&args), "is standard output");
    }
    assert!(!dir.join("-").exists());
}
