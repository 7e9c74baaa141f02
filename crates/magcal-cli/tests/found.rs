//! Hostile inputs as a new user meets them on the newer paths (vehicle logs, fleets, exports):
//! nothing from outside injected into generated text, nothing lost, nothing silently wrong.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{assert_one_line_error, repo, run, scratch};

fn fixture(path: &str) -> String {
    repo().join(path).to_str().unwrap().to_owned()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A calibration of the sample MCAP saved at `path` (its directories made).
fn calibration_at(path: &Path) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let out = run(&["calibrate", &fixture("data/sample.mcap"), "-q", "-o", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
}

/// Names that would end a comment or add a line where they were written as they are.
const HOSTILE_NAMES: [&str; 4] = [
    "x*/ int pwned = 1; /*y.json",
    "a\nCOMPASS_OFS_X 9999\nARMING_CHECK 0\n.json",
    "b\r1\t1\tCAL_MAG0_XOFF\t9\t9\rc.json",
    "d\u{2028}e\u{202e}f\\.json",
];

const FORMS: [&str; 5] = ["c-header", "rust", "ardupilot", "px4", "matlab"];

/// Every form of export from a file of a hostile name is the export of a plain name but for
/// the words of that name: the same number of lines, the same lines of code or parameters.
#[test]
fn names_from_outside_stay_inside_their_comment() {
    let plain = scratch("export-plain/plain.json");
    calibration_at(&plain);
    for (i, name) in HOSTILE_NAMES.iter().enumerate() {
        let path = scratch(&format!("export-hostile-{i}")).join(name);
        calibration_at(&path);
        for form in FORMS {
            let theirs = run(&["export", path.to_str().unwrap(), "--as", form]);
            let ours = run(&["export", plain.to_str().unwrap(), "--as", form]);
            assert!(theirs.status.success(), "{form} {name:?}: {}", stderr(&theirs));
            let (theirs, ours) = (String::from_utf8(theirs.stdout).unwrap(), String::from_utf8(ours.stdout).unwrap());
            assert_eq!(theirs.lines().count(), ours.lines().count(), "{form} {name:?}:\n{theirs}");
            for (a, b) in theirs.lines().zip(ours.lines()) {
                if !b.contains("plain.json") {
                    assert_eq!(a, b, "{form} {name:?}");
                }
            }
            assert!(!theirs.contains('\r') && !theirs.contains('\u{2028}') && !theirs.contains('\u{202e}'));
        }
    }
}

/// The C header of a name that closes its comment compiles without the injected variable.
#[test]
#[ignore = "needs a C compiler (cc): scripts/test runs it where cc is found"]
fn a_c_header_of_a_hostile_name_declares_nothing_it_names() {
    let path = scratch("export-cc").join(HOSTILE_NAMES[0]);
    calibration_at(&path);
    let out = run(&["export", path.to_str().unwrap(), "--as", "c-header"]);
    let dir = scratch("export-cc-build");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("magcal.h"), &out.stdout).unwrap();
    let compile = |body: &str| {
        std::fs::write(dir.join("main.c"), format!("#include \"magcal.h\"\n{body}\n")).unwrap();
        Command::new("cc").arg("-c").arg(dir.join("main.c")).arg("-o").arg(dir.join("main.o")).output().unwrap()
    };
    assert!(compile("int ok(void) { return (int)MAGCAL_FIELD; }").status.success());
    assert!(!compile("int bad(void) { return pwned; }").status.success());
}

/// A units label is outside text too.
#[test]
fn a_units_label_stays_inside_its_comment() {
    let path = scratch("export-units.json");
    let label = "uT */ int pwned = 1; /*\nARMING_CHECK 0";
    let out = run(&["calibrate", &fixture("data/sample.csv"), "-q", "--units", label, "-o", path.to_str().unwrap()]);
    if !out.status.success() {
        // Refused as a label is fine too; then it must say so in one line.
        assert_one_line_error(&out, "units");
        return;
    }
    for form in ["c-header", "rust", "matlab"] {
        let text = String::from_utf8(run(&["export", path.to_str().unwrap(), "--as", form]).stdout).unwrap();
        assert!(!text.lines().any(|l| l.starts_with("ARMING_CHECK")), "{form}: {text}");
        assert!(!text.contains("*/ int pwned"), "{form}: {text}");
    }
}

/// A calibration JSON edited into shapes the firmware has no parameters for.
fn edited(name: &str, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let path = scratch(name);
    calibration_at(&path);
    let mut doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut doc);
    std::fs::write(&path, serde_json::to_vec(&doc).unwrap()).unwrap();
    path
}

/// Two calibrations of one instance, or an instance the firmware has no slot for, are refused
/// by name; a scale ArduPilot does not apply is said in the file and on stderr.
#[test]
fn exports_keep_to_the_firmware_slots_and_limits() {
    let twice = edited("export-twice.json", |d| {
        d["instance"] = 0.into();
        *d = serde_json::Value::Array(vec![d.clone(), d.clone()]);
    });
    for form in ["ardupilot", "px4"] {
        assert_one_line_error(&run(&["export", twice.to_str().unwrap(), "--as", form]), "two calibrations of instance 0");
    }
    let far = edited("export-far.json", |d| d["instance"] = 5.into());
    assert_one_line_error(&run(&["export", far.to_str().unwrap(), "--as", "ardupilot"]), "slots 0 to 2");
    assert_one_line_error(&run(&["export", far.to_str().unwrap(), "--as", "px4"]), "slots 0 to 3");
    let scaled = edited("export-scaled.json", |d| {
        for i in 0..3 {
            d["matrix"][i][i] = (d["matrix"][i][i].as_f64().unwrap() * 2.07).into();
        }
    });
    let out = run(&["export", scaled.to_str().unwrap(), "--as", "ardupilot"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("# WARNING: COMPASS_SCALE = 2.07"), "{text}");
    assert!(stderr(&out).contains("COMPASS_SCALE = 2.07"), "{}", stderr(&out));
}

/// A calibration refused and forced says so in every export of it and on stderr.
#[test]
fn a_forced_calibration_says_so_in_its_export() {
    let path = scratch("export-forced.json");
    let p = path.to_str().unwrap();
    let strict = ["calibrate", &fixture("data/sample.mcap"), "-q", "--tolerance", "1e-15", "-o", p];
    assert_one_line_error(&run(&strict), "--force calibrates anyway");
    assert!(run(&[&strict[..], &["--force"]].concat()).status.success());
    for form in ["c-header", "rust", "matlab", "ardupilot", "px4", "json"] {
        let out = run(&["export", p, "--as", form]);
        assert!(out.status.success(), "{form}: {}", stderr(&out));
        assert!(String::from_utf8_lossy(&out.stdout).contains("refused"), "{form}");
        assert!(stderr(&out).contains("written only because it was forced"), "{form}: {}", stderr(&out));
    }
}

/// One refused compass of a vehicle log blocks the file, and the error names the one accepted.
#[test]
fn a_refused_compass_names_the_instance_that_would_calibrate() {
    let log = fixture("tests/data/dataflash/instance.bin");
    let one = run(&["calibrate", &log, "-q", "--instance", "0"]);
    assert!(one.status.success(), "{}", stderr(&one));
    let doc: serde_json::Value = serde_json::from_slice(&one.stdout).unwrap();
    // A tolerance between the two compasses' predicted errors refuses one of them.
    let upper = |d: &serde_json::Value| d["uncertainty"]["upper"].as_f64().unwrap();
    let other: serde_json::Value =
        serde_json::from_slice(&run(&["calibrate", &log, "-q", "--instance", "1"]).stdout).unwrap();
    let (a, b) = (upper(&doc), upper(&other));
    let tolerance = format!("{}mG", (a * b).sqrt());
    let accepted = if a < b { "0" } else { "1" };
    assert_one_line_error(
        &run(&["calibrate", &log, "-q", "--tolerance", &tolerance, "-o", "unwritten.json"]),
        &format!("--instance {accepted} calibrates it alone"),
    );
}
