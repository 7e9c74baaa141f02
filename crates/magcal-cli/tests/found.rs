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
        assert_one_line_error(
            &run(&["export", twice.to_str().unwrap(), "--as", form]),
            "two calibrations of instance 0",
        );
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

/// A fleet folder: `n` copies of the sample CSV under `dir/dev*/`.
fn fleet(dir: &Path, n: usize) {
    let sample = std::fs::read(repo().join("data/sample.csv")).unwrap();
    for i in 0..n {
        let d = dir.join(format!("dev{i}"));
        std::fs::create_dir_all(&d).unwrap();
        // Each log's own bytes: a comment line naming it.
        let mut bytes = format!("# log {i}\n").into_bytes();
        bytes.extend_from_slice(&sample);
        std::fs::write(d.join("log.csv"), bytes).unwrap();
    }
}

fn table_rows(table: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_path(table).unwrap().records().map(Result::unwrap).collect()
}

fn parquet_rows(table: &Path) -> usize {
    let file = std::fs::File::open(table).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    reader.build().unwrap().map(|b| b.unwrap().num_rows()).sum()
}

fn batch(logs: &[&Path], table: &Path) -> std::process::Output {
    let mut args: Vec<&str> = vec!["calibrate", "-q", "--table", table.to_str().unwrap()];
    args.extend(logs.iter().map(|p| p.to_str().unwrap()));
    run(&args)
}

/// Runs `command` for at most `seconds`; false when it had to be killed.
fn finishes(mut command: Command, seconds: u64) -> bool {
    let mut child = command.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
    for _ in 0..seconds * 10 {
        if child.try_wait().unwrap().is_some() {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    child.kill().unwrap();
    false
}

/// Two batches on one table at once keep the rows of both (CSV and Parquet).
#[test]
fn two_batches_at_once_keep_both_batches_rows() {
    for ext in ["csv", "parquet"] {
        let dir = scratch(&format!("fleet-concurrent-{ext}"));
        let (a, b) = (dir.join("a"), dir.join("b"));
        fleet(&a, 4);
        fleet(&b, 4);
        let table = dir.join(format!("fleet.{ext}"));
        let start = |logs: &Path| {
            Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
                .args(["calibrate", "-q", "--table", table.to_str().unwrap(), logs.to_str().unwrap()])
                .spawn()
                .unwrap()
        };
        let (mut one, mut two) = (start(&a), start(&b));
        assert!(one.wait().unwrap().success() && two.wait().unwrap().success());
        let written = match ext {
            "csv" => table_rows(&table).len(),
            _ => parquet_rows(&table),
        };
        assert_eq!(written, 8, "{ext}");
    }
}

/// Names that are not UTF-8 are two rows, and a rerun keeps both.
#[test]
#[cfg(unix)]
fn names_that_are_not_utf8_keep_their_own_rows() {
    use std::os::unix::ffi::OsStrExt;
    let dir = scratch("fleet-bytes");
    std::fs::create_dir_all(&dir).unwrap();
    let sample = std::fs::read(repo().join("data/sample.csv")).unwrap();
    for (i, name) in [&b"a\xff.csv"[..], &b"a\xfe.csv"[..], &b"a\\xff.csv"[..]].iter().enumerate() {
        let mut bytes = format!("# {i}\n").into_bytes();
        bytes.extend_from_slice(&sample);
        std::fs::write(dir.join(std::ffi::OsStr::from_bytes(name)), bytes).unwrap();
    }
    let table = scratch("fleet-bytes.csv");
    for _ in 0..2 {
        assert!(batch(&[&dir], &table).status.success());
        let paths: std::collections::HashSet<String> = table_rows(&table).iter().map(|r| r[0].to_owned()).collect();
        assert_eq!(paths.len(), 3, "{paths:?}");
    }
}

/// A log copied under another device's folder is another row; a rerun adds nothing.
#[test]
fn a_copy_under_another_device_is_its_own_row() {
    let dir = scratch("fleet-copy");
    fleet(&dir, 2);
    let table = scratch("fleet-copy.csv");
    assert!(batch(&[&dir], &table).status.success());
    std::fs::create_dir_all(dir.join("dev9")).unwrap();
    std::fs::copy(dir.join("dev0/log.csv"), dir.join("dev9/log.csv")).unwrap();
    assert!(batch(&[&dir], &table).status.success());
    let rows = table_rows(&table);
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().any(|r| r[0].ends_with("dev9/log.csv")));
    assert!(batch(&[&dir], &table).status.success());
    assert_eq!(table_rows(&table).len(), 3);
}

/// Symbolic link loops, a second link to a log, a FIFO and the table itself inside the walked
/// folder: each log once, the batch ends, the table is not read as a log.
#[test]
#[cfg(unix)]
fn a_walk_visits_each_log_once_and_never_its_own_table() {
    let dir = scratch("fleet-walk");
    fleet(&dir, 6);
    std::os::unix::fs::symlink(&dir, dir.join("dev0/loop")).unwrap();
    std::os::unix::fs::symlink("..", dir.join("dev1/up")).unwrap();
    std::os::unix::fs::symlink(dir.join("dev2/log.csv"), dir.join("dev3/again.csv")).unwrap();
    let fifo = dir.join("pipe.csv");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let table = dir.join("fleet.csv");
    let mut command = Command::new(env!("CARGO_BIN_EXE_magcal-cli"));
    command.args(["calibrate", "-q", "--table", table.to_str().unwrap(), dir.to_str().unwrap()]);
    assert!(finishes(command, 60), "the batch did not end");
    assert_eq!(table_rows(&table).len(), 6);
    // A FIFO named as an argument is not waited on: its row says why.
    let named = scratch("fleet-walk-named.csv");
    let mut command = Command::new(env!("CARGO_BIN_EXE_magcal-cli"));
    let log = dir.join("dev0/log.csv");
    command.args([
        "calibrate",
        "-q",
        "--table",
        named.to_str().unwrap(),
        fifo.to_str().unwrap(),
        log.to_str().unwrap(),
    ]);
    assert!(finishes(command, 60), "a batch naming a FIFO did not end");
    let rows = table_rows(&named);
    assert!(
        rows.iter().any(|r| r[0].ends_with("pipe.csv") && r[9] == *"failed" && r[10].contains("not a regular file"))
    );
    assert!(batch(&[&dir], &table).status.success());
    let rows = table_rows(&table);
    assert_eq!(rows.len(), 6, "{:?}", rows.iter().map(|r| r[0].to_owned()).collect::<Vec<_>>());
}

/// A Parquet table as pyarrow writes it by default (Snappy) is read.
#[test]
fn a_snappy_parquet_table_is_read() {
    use parquet::arrow::ArrowWriter;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let dir = scratch("fleet-snappy");
    fleet(&dir, 2);
    let table = scratch("fleet-snappy.parquet");
    assert!(batch(&[&dir], &table).status.success());
    let reader = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&table).unwrap()).unwrap();
    let schema = reader.schema().clone();
    let batches: Vec<_> = reader.build().unwrap().map(Result::unwrap).collect();
    let props = parquet::file::properties::WriterProperties::builder()
        .set_compression(parquet::basic::Compression::SNAPPY)
        .build();
    let mut writer = ArrowWriter::try_new(std::fs::File::create(&table).unwrap(), schema, Some(props)).unwrap();
    for b in &batches {
        writer.write(b).unwrap();
    }
    writer.close().unwrap();
    let out = run(&["history", table.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
}

/// Directions spread over the whole sphere (a Fibonacci spiral), `n` of them.
fn sphere(n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f64 * 2.399_963_229_728_653;
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

/// A DataFlash log written from the format's description: FMT messages, then what `body` adds.
struct DataFlash(Vec<u8>);

impl DataFlash {
    fn new() -> Self {
        let mut log = DataFlash(Vec::new());
        log.fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns", None);
        log.fmt(64, "PARM", "QNf", "TimeUS,Name,Value", None);
        log
    }

    fn size(c: char) -> usize {
        match c {
            'b' | 'B' | 'M' => 1,
            'h' | 'H' | 'c' | 'C' => 2,
            'i' | 'I' | 'f' | 'e' | 'E' | 'L' | 'n' => 4,
            'd' | 'q' | 'Q' => 8,
            'N' => 16,
            _ => 64,
        }
    }

    /// An FMT of `kind`; `length` as declared (default: the fields' own).
    fn fmt(&mut self, kind: u8, name: &str, types: &str, columns: &str, length: Option<usize>) {
        let length = length.unwrap_or(3 + types.chars().map(Self::size).sum::<usize>());
        let mut m = vec![0xA3, 0x95, 128, kind, length as u8];
        let pad = |s: &str, n: usize| {
            let mut b = s.as_bytes().to_vec();
            b.resize(n, 0);
            b
        };
        m.extend(pad(name, 4));
        m.extend(pad(types, 16));
        m.extend(pad(columns, 64));
        self.0.extend(m);
    }

    fn message(&mut self, kind: u8, payload: &[u8]) {
        self.0.extend([0xA3, 0x95, kind]);
        self.0.extend_from_slice(payload);
    }

    fn parameter(&mut self, name: &str, value: f32) {
        let mut p = 1000u64.to_le_bytes().to_vec();
        let mut key = name.as_bytes().to_vec();
        key.resize(16, 0);
        p.extend(key);
        p.extend(value.to_le_bytes());
        self.message(64, &p);
    }
}

/// The modern compass message: TimeUS, I, MagX..Z, OfsX..Z, MOX..Z, Health, S.
const MAG_TYPES: &str = "QBhhhhhhhhhBI";
const MAG_COLUMNS: &str = "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S";

/// One MAG reading of compass `i` at `t` µs: the field (mG, no calibration applied), health.
fn mag(log: &mut DataFlash, t: u64, i: u8, field: [f64; 3], health: u8) {
    let mut p = t.to_le_bytes().to_vec();
    p.push(i);
    for v in field.iter().map(|v| v.round() as i16).chain([0i16; 6]) {
        p.extend(v.to_le_bytes());
    }
    p.push(health);
    p.extend(0u32.to_le_bytes());
    log.message(65, &p);
}

/// A tumble of `n` readings of compass `i`, |B| 450 mG around `hard` iron, from `t0` µs at 10 Hz.
fn tumble(log: &mut DataFlash, i: u8, hard: [f64; 3], n: usize, t0: u64) {
    for (k, d) in sphere(n).into_iter().enumerate() {
        mag(log, t0 + 100_000 * k as u64, i, core::array::from_fn(|a| 450.0 * d[a] + hard[a]), 1);
    }
}

fn write_log(name: &str, bytes: &[u8]) -> String {
    let path = scratch(name);
    std::fs::write(&path, bytes).unwrap();
    path.to_str().unwrap().to_owned()
}

fn calibrations(out: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(out.status.success(), "{}", stderr(out));
    match serde_json::from_slice(&out.stdout).unwrap() {
        serde_json::Value::Array(all) => all,
        one => vec![one],
    }
}

fn offset(doc: &serde_json::Value) -> [f64; 3] {
    core::array::from_fn(|k| doc["offset"][k].as_f64().unwrap())
}

fn near(a: [f64; 3], b: [f64; 3], within: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= within)
}

/// An FMT declaring MAG shorter than its fields is refused by name; an odd FMT of a message the
/// calibration does not read leaves that message out, said.
#[test]
fn dataflash_formats_that_contradict_themselves() {
    let mut short = DataFlash::new();
    short.fmt(65, "MAG", MAG_TYPES, MAG_COLUMNS, Some(30));
    tumble(&mut short, 0, [100.0, -50.0, 20.0], 400, 0);
    assert_one_line_error(&run(&["calibrate", &write_log("fmt-short.bin", &short.0), "-q"]), "FMT message at byte");
    let e = stderr(&run(&["calibrate", &write_log("fmt-short.bin", &short.0), "-q"]));
    assert!(e.contains("of MAG") && e.contains("declares 30 bytes"), "{e}");

    let mut odd = DataFlash::new();
    odd.fmt(70, "XKF1", "QBccCfffff", "TimeUS,C,Roll", None);
    odd.fmt(71, "XKF2", "Qy", "TimeUS,Weird", None);
    odd.fmt(65, "MAG", MAG_TYPES, MAG_COLUMNS, None);
    tumble(&mut odd, 0, [100.0, -50.0, 20.0], 400, 0);
    let out = run(&["calibrate", &write_log("fmt-odd.bin", &odd.0)]);
    let docs = calibrations(&out);
    assert!(near(offset(&docs[0]), [100.0, -50.0, 20.0], 2.0), "{}", docs[0]);
    assert!(stderr(&out).contains("the FMT of XKF1") && stderr(&out).contains("the FMT of XKF2"), "{}", stderr(&out));
}

/// Older firmware's MAG with TimeMS (ArduCopter before 3.3) reads; readings flagged unhealthy
/// (Health 0, zeros) are left out.
#[test]
fn dataflash_as_older_firmware_wrote_it_and_health_flags() {
    let mut old = DataFlash::new();
    old.fmt(65, "MAG", "Ihhhhhhhhh", "TimeMS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ", None);
    for (k, d) in sphere(400).into_iter().enumerate() {
        let mut p = (100 * k as u32).to_le_bytes().to_vec();
        for v in d.map(|v| (450.0 * v + 70.0).round() as i16).into_iter().chain([0; 6]) {
            p.extend(v.to_le_bytes());
        }
        old.message(65, &p);
    }
    let docs = calibrations(&run(&["calibrate", &write_log("old.bin", &old.0), "-q"]));
    assert!(near(offset(&docs[0]), [70.0; 3], 2.0), "{}", docs[0]);

    let mut sick = DataFlash::new();
    sick.fmt(65, "MAG", MAG_TYPES, MAG_COLUMNS, None);
    tumble(&mut sick, 0, [100.0, -50.0, 20.0], 400, 0);
    for k in 0..60 {
        mag(&mut sick, 50_000_000 + 100_000 * k, 0, [0.0; 3], 0);
    }
    let out = run(&["calibrate", &write_log("health.bin", &sick.0)]);
    let docs = calibrations(&out);
    assert!(near(offset(&docs[0]), [100.0, -50.0, 20.0], 2.0), "{}", docs[0]);
    assert!(stderr(&out).contains("60 readings flagged unhealthy"), "{}", stderr(&out));
}

/// A slot whose COMPASS_DEV_ID changes in the log gives a calibration per device.
#[test]
fn a_dataflash_device_change_splits_the_compass() {
    let mut log = DataFlash::new();
    log.fmt(65, "MAG", MAG_TYPES, MAG_COLUMNS, None);
    log.parameter("COMPASS_DEV_ID", 1111.0);
    tumble(&mut log, 0, [100.0, -50.0, 20.0], 400, 0);
    log.parameter("COMPASS_DEV_ID", 2222.0);
    tumble(&mut log, 0, [-80.0, 30.0, 60.0], 400, 60_000_000);
    let docs = calibrations(&run(&["calibrate", &write_log("swapped.bin", &log.0), "-q"]));
    assert_eq!(docs.len(), 2, "{docs:?}");
    assert_eq!((docs[0]["device_id"].as_u64(), docs[1]["device_id"].as_u64()), (Some(1111), Some(2222)));
    assert!(near(offset(&docs[0]), [100.0, -50.0, 20.0], 2.0) && near(offset(&docs[1]), [-80.0, 30.0, 60.0], 2.0));
}

/// A ULog written from the format's description: header, formats, subscriptions, parameters
/// and data of `vehicle_magnetometer` (PX4's calibration applied, gauss).
struct ULog(Vec<u8>);

impl ULog {
    fn new() -> Self {
        Self::of(b"vehicle_magnetometer:uint64_t timestamp;uint32_t device_id;float[3] magnetometer_ga")
    }

    /// A log of the topic that `format` describes (its three floats after the device id).
    fn of(format: &[u8]) -> Self {
        let mut log = ULog(b"ULog\x01\x12\x35\x01".to_vec());
        log.0.extend(0u64.to_le_bytes());
        log.message(b'F', format);
        log
    }

    fn message(&mut self, kind: u8, payload: &[u8]) {
        self.0.extend((payload.len() as u16).to_le_bytes());
        self.0.push(kind);
        self.0.extend_from_slice(payload);
    }

    fn subscribe(&mut self) {
        self.subscribe_to(b"vehicle_magnetometer");
    }

    fn subscribe_to(&mut self, topic: &[u8]) {
        let mut p = vec![0u8];
        p.extend(0u16.to_le_bytes());
        p.extend(topic);
        self.message(b'A', &p);
    }

    fn parameter(&mut self, name: &str, value: f32) {
        let key = format!("float {name}");
        let mut p = vec![key.len() as u8];
        p.extend(key.as_bytes());
        p.extend(value.to_le_bytes());
        self.message(b'P', &p);
    }

    fn reading(&mut self, t: u64, device: u32, c: [f64; 3]) {
        let mut p = 0u16.to_le_bytes().to_vec();
        p.extend(t.to_le_bytes());
        p.extend(device.to_le_bytes());
        for v in c {
            p.extend((v as f32).to_le_bytes());
        }
        self.message(b'D', &p);
    }
}

/// PX4's calibration of slot `n` for device `id`: offsets `o`, unit scales.
fn px4_slot(log: &mut ULog, n: u32, id: u32, o: [f64; 3]) {
    log.parameter(&format!("CAL_MAG{n}_ID"), id as f32);
    for (axis, v) in ["X", "Y", "Z"].iter().zip(o) {
        log.parameter(&format!("CAL_MAG{n}_{axis}OFF"), v as f32);
        log.parameter(&format!("CAL_MAG{n}_{axis}SCALE"), 1.0);
    }
}

/// A vehicle_magnetometer tumble: raw = 0.45 G along each direction + `hard`, logged as PX4
/// applies offsets `o` (c = r − o), from `t0` µs at 10 Hz.
fn ulog_tumble(log: &mut ULog, device: u32, hard: [f64; 3], o: [f64; 3], n: usize, t0: u64) {
    for (k, d) in sphere(n).into_iter().enumerate() {
        log.reading(t0 + 100_000 * k as u64, device, core::array::from_fn(|a| 0.45 * d[a] + hard[a] - o[a]));
    }
}

/// PX4 saves learned offsets at disarm: CAL_MAG0_XOFF changes in the data section, and each
/// reading is undone with the value in force when it was logged.
#[test]
fn px4_parameters_changed_in_the_log_are_undone_as_they_were_in_force() {
    let hard = [0.12, -0.05, 0.08];
    let mut log = ULog::new();
    px4_slot(&mut log, 0, 4242, [0.05, 0.0, 0.0]);
    log.subscribe();
    ulog_tumble(&mut log, 4242, hard, [0.05, 0.0, 0.0], 400, 0);
    log.parameter("CAL_MAG0_XOFF", 0.10);
    ulog_tumble(&mut log, 4242, hard, [0.10, 0.0, 0.0], 400, 60_000_000);
    let out = run(&["calibrate", &write_log("learned.ulg", &log.0)]);
    let docs = calibrations(&out);
    assert!(near(offset(&docs[0]), hard, 0.002), "{}", docs[0]);
    assert!(stderr(&out).contains("CAL_MAG0 changes during the log"), "{}", stderr(&out));
}

/// A device_id that changes in one instance of the raw `sensor_mag` gives a calibration per
/// device, as for the calibrated topic below.
#[test]
fn a_sensor_mag_device_change_splits_the_instance() {
    let mut log = ULog::of(b"sensor_mag:uint64_t timestamp;uint32_t device_id;float x;float y;float z");
    log.subscribe_to(b"sensor_mag");
    ulog_tumble(&mut log, 1111, [0.1, 0.0, 0.0], [0.0; 3], 400, 0);
    ulog_tumble(&mut log, 2222, [-0.1, 0.05, 0.0], [0.0; 3], 400, 60_000_000);
    calibrates_each_device_apart(&log, "swapped-raw.ulg");
}

/// A device_id that changes in one instance gives a calibration per device.
#[test]
fn a_ulog_device_change_splits_the_instance() {
    let mut log = ULog::new();
    px4_slot(&mut log, 0, 1111, [0.0; 3]);
    px4_slot(&mut log, 1, 2222, [0.0; 3]);
    log.subscribe();
    ulog_tumble(&mut log, 1111, [0.1, 0.0, 0.0], [0.0; 3], 400, 0);
    ulog_tumble(&mut log, 2222, [-0.1, 0.05, 0.0], [0.0; 3], 400, 60_000_000);
    calibrates_each_device_apart(&log, "swapped.ulg");
}

/// The log written by the two tests above, saved as `name`: one calibration per device, each
/// finding its own hard iron (device 1111 at [0.1, 0, 0] G, 2222 at [-0.1, 0.05, 0] G).
fn calibrates_each_device_apart(log: &ULog, name: &str) {
    let docs = calibrations(&run(&["calibrate", &write_log(name, &log.0), "-q"]));
    assert_eq!(docs.len(), 2);
    assert_eq!((docs[0]["device_id"].as_u64(), docs[1]["device_id"].as_u64()), (Some(1111), Some(2222)));
    assert!(near(offset(&docs[0]), [0.1, 0.0, 0.0], 0.002) && near(offset(&docs[1]), [-0.1, 0.05, 0.0], 0.002));
}

/// Raw counts declared µT (or nT) against a model's field are refused before the verdict, and
/// the summary's verdict says the same as the error.
#[test]
fn counts_declared_a_field_unit_are_refused_against_the_model() {
    for units in ["uT", "nT"] {
        let out = run(&[
            "calibrate",
            &fixture("data/sample.csv"),
            "--units",
            units,
            "--location",
            "48.85,2.35",
            "--date",
            "2026-06-01",
            "-o",
            "unwritten.json",
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains(&format!("the log's units are not {units}")), "{err}");
        let verdict = err.lines().find(|l| l.contains("verdict:")).unwrap();
        assert!(verdict.contains("refused"), "{verdict}");
        // The warning about the model comes before the verdict.
        let model = err.find("the model's field B").unwrap();
        assert!(model < err.find("verdict:").unwrap());
    }
    // Real units against the model: accepted as before.
    let mcap =
        run(&["calibrate", &fixture("data/sample.mcap"), "-q", "--location", "48.85,2.35", "--date", "2026-06-01"]);
    assert!(mcap.status.success(), "{}", stderr(&mcap));
}

/// A time column without a unit is read in the unit in which its steps are a rate magnetometers
/// are logged at, and the warning says which: Arduino's millis() at 50 Hz is milliseconds, not
/// 20 s between readings.
#[test]
fn a_unitless_time_column_takes_the_unit_its_rate_gives() {
    for (step, first, unit) in [
        (20.0, 1000.0, "milliseconds"),
        (0.02, 12.5, "seconds"),
        (10_000.0, 3.0e6, "microseconds"),
        (1.0e7, 0.0, "nanoseconds"),
    ] {
        let mut text = String::from("time,x,y,z\n");
        for (k, d) in sphere(400).into_iter().enumerate() {
            let t = first + step * k as f64;
            text += &format!("{t},{},{},{}\n", 40.0 * d[0] + 3.0, 40.0 * d[1] - 2.0, 40.0 * d[2] + 1.0);
        }
        let log = write_log(&format!("time-{unit}.csv"), text.as_bytes());
        let out = run(&["calibrate", &log, "-o", scratch(&format!("time-{unit}.json")).to_str().unwrap()]);
        let err = stderr(&out);
        assert!(out.status.success(), "{err}");
        assert!(err.contains(&format!("read as {unit}, in which its median step")), "{unit}: {err}");
    }
}

/// Output to a reader that has gone (`| head -1`) ends quietly: no panic, no "Broken pipe".
#[test]
fn a_closed_pipe_ends_the_output_quietly() {
    let table = scratch("pipe-table.csv");
    let dir = scratch("pipe-fleet");
    fleet(&dir, 3);
    assert!(
        run(&[
            "calibrate",
            "-q",
            "--table",
            table.to_str().unwrap(),
            "--device-from",
            "dev[0-9]",
            dir.to_str().unwrap()
        ])
        .status
        .success()
    );
    let cal = scratch("pipe-cal.json");
    calibration_at(&cal);
    let sample = fixture("data/sample.csv");
    let commands: [&[&str]; 6] = [
        &["completions", "bash"],
        &["completions", "zsh"],
        &["history", table.to_str().unwrap()],
        &["history", table.to_str().unwrap(), "--json"],
        &["calibrate", &sample, "-q"],
        &["export", cal.to_str().unwrap(), "--as", "c-header"],
    ];
    for args in commands {
        let mut child = Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = stderr(&out);
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {err}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
    }
}

/// Lines ended by CR alone read as lines; a saved MotionCal capture (which `live` reads)
/// calibrates.
#[test]
fn cr_line_ends_and_a_motioncal_capture_read() {
    let mut text = String::from("time,x,y,z\r");
    for (k, d) in sphere(400).into_iter().enumerate() {
        text += &format!("{},{},{},{}\r", 0.02 * k as f64, 40.0 * d[0] + 3.0, 40.0 * d[1] - 2.0, 40.0 * d[2] + 1.0);
    }
    let out = run(&["calibrate", &write_log("cr.csv", text.as_bytes())]);
    let docs = calibrations(&out);
    assert!(near(offset(&docs[0]), [3.0, -2.0, 1.0], 0.05), "{}", docs[0]);
    assert!(stderr(&out).contains("CR alone"), "{}", stderr(&out));

    let mut capture = String::from("MotionCal demo, hello\nCal1:0,0,0,0,0,0,0,0,0,0\n");
    for d in sphere(400) {
        let counts = d.map(|v| ((500.0 * v) + 120.0).round() as i64);
        capture += &format!("Raw:10,-20,4000,1,2,3,{},{},{}\n", counts[0], counts[1], counts[2]);
    }
    let out = run(&["calibrate", &write_log("motioncal.txt", capture.as_bytes())]);
    let docs = calibrations(&out);
    assert_eq!(docs[0]["units"], "uT");
    assert!(near(offset(&docs[0]), [12.0; 3], 0.1), "{}", docs[0]);
    assert!(stderr(&out).contains("2 lines of the protocol"), "{}", stderr(&out));
}

/// A report of a two-compass log draws each compass with its own calibration; it says the
/// verdict in the command line's words, the turns by the command line's rule, and the map's
/// scale reaches the tolerance.
#[test]
fn a_report_says_what_the_command_line_says() {
    let log = fixture("tests/data/dataflash/instance.bin");
    let cal = scratch("report-two.json");
    assert!(run(&["calibrate", &log, "-q", "-o", cal.to_str().unwrap()]).status.success());
    let page = scratch("report-two.html");
    let out = run(&["report", &log, cal.to_str().unwrap(), "-q", "-o", page.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("[compass 0 (device 97539)]") && html.contains("[compass 1 (device 131594)]"));
    assert_eq!(html.matches("<b>Verdict:</b> accepted").count(), 2);
    // One unit on the page: a log in mG is drawn in µT, and its verdict is said in µT too.
    assert!(html.contains("<b>Field B:</b> 45.000 µT"), "the field's unit");
    assert!(!html.contains(" mG"), "a figure in the log's mG among the page's µT");

    // The default fit of the sample: the verdict and the turns as the summary says them.
    let page = scratch("report-sample.html");
    let out = run(&["report", &fixture("data/sample.mcap"), "-o", page.to_str().unwrap()]);
    assert!(out.status.success());
    let html = std::fs::read_to_string(&page).unwrap();
    let summary = stderr(&run(&[
        "calibrate",
        &fixture("data/sample.mcap"),
        "-o",
        scratch("report-sample.json").to_str().unwrap(),
    ]));
    let verdict = summary.lines().find_map(|l| l.trim().strip_prefix("verdict: ")).unwrap();
    assert!(html.contains(&format!("<b>Verdict:</b> {}", verdict.replace('&', "&amp;"))), "{verdict}");
    if summary.contains("turns: none would lower") {
        assert!(html.contains("none would lower the predicted error") && !html.contains("<ol>"));
    }
    assert!(html.contains("The tolerance, "), "the error map names no tolerance");

    // A calibration refused by its own tolerance: the report says refused.
    let strict = scratch("report-strict.json");
    assert!(
        run(&[
            "calibrate",
            &fixture("data/sample.mcap"),
            "-q",
            "--tolerance",
            "1e-15",
            "--force",
            "-o",
            strict.to_str().unwrap()
        ])
        .status
        .success()
    );
    let page = scratch("report-strict.html");
    assert!(
        run(&["report", &fixture("data/sample.mcap"), strict.to_str().unwrap(), "-q", "-o", page.to_str().unwrap()])
            .status
            .success()
    );
    assert!(std::fs::read_to_string(&page).unwrap().contains("<b>Verdict:</b> refused"));
}

/// A figure that is not known is written "unknown", never "inf" or a number it is not: a 90 %
/// bound of too few effective samples, the heading error it would give.
#[test]
fn unknown_figures_are_said_to_be_unknown() {
    let log = fixture("tests/data/real/xio-fusion/sensor_data.csv");
    let out = run(&["calibrate", &log, "--columns", "7,8,9", "-o", "unwritten.json"]);
    let err = stderr(&out);
    assert!(err.contains("its 90% bound unknown") && err.contains("heading error unknown"), "{err}");
    assert!(!err.contains("inf") && !err.contains("NaN"), "{err}");
    let verdict = err.lines().find(|l| l.contains("verdict:")).unwrap();
    assert!(verdict.contains("refused") && verdict.contains("unknown"), "{verdict}");
    let page = scratch("unknown.html");
    assert!(run(&["report", &log, "--columns", "7,8,9", "-q", "-o", page.to_str().unwrap()]).status.success());
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(!html.contains(">inf") && !html.contains(" inf ") && !html.contains("NaN"));
}

/// The history says when it compared nothing, counts the rows it holds no device for, and a
/// walk leaves an accelerometer's log out, said; the fleet report dates its axis; `instance`
/// is an integer in a Parquet table.
#[test]
fn the_history_says_what_it_compared_and_left_out() {
    let dir = scratch("history-walk");
    fleet(&dir, 2);
    let sample = std::fs::read(repo().join("data/sample.csv")).unwrap();
    std::fs::write(dir.join("dev0/acc.txt"), &sample).unwrap();
    std::fs::write(dir.join("dev1/acc_mag_log.csv"), &sample).unwrap();
    let table = scratch("history-walk.csv");
    let out =
        run(&["calibrate", "--table", table.to_str().unwrap(), "--device-from", "dev[0-9]", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("1 files of the walk left out") && stderr(&out).contains("acc.txt"),
        "{}",
        stderr(&out)
    );
    let rows = table_rows(&table);
    assert_eq!(rows.len(), 3);
    assert!(!rows.iter().any(|r| r[0].ends_with("acc.txt")));
    let history = String::from_utf8(run(&["history", table.to_str().unwrap()]).stdout).unwrap();
    // dev1 has two logs (a comparison), dev0 one (nothing compared).
    assert!(history.contains("device dev0: 1 logs, 1 accepted: nothing compared"), "{history}");
    assert!(
        history.contains("device dev1: 2 logs, 2 accepted: no change beyond the uncertainty (1 comparisons)"),
        "{history}"
    );

    let orphan_table = scratch("history-orphans.csv");
    assert!(
        run(&["calibrate", "-q", "--table", orphan_table.to_str().unwrap(), dir.to_str().unwrap()]).status.success()
    );
    let history = String::from_utf8(run(&["history", orphan_table.to_str().unwrap()]).stdout).unwrap();
    assert!(history.contains("3 of 3 rows have no device"), "{history}");

    // Dated logs: the fleet report's axis shows dates.
    let dated = scratch("history-dated");
    for (i, day) in ["2026-01-05", "2026-02-05"].iter().enumerate() {
        let d = dated.join("dev7");
        std::fs::create_dir_all(&d).unwrap();
        let mut bytes = format!("# {i}\n").into_bytes();
        bytes.extend_from_slice(&sample);
        std::fs::write(d.join(format!("{day}.csv")), bytes).unwrap();
    }
    let parquet = scratch("history-dated.parquet");
    let pattern = "(?P<device>dev[0-9])/(?P<date>[0-9-]{10})";
    assert!(
        run(&[
            "calibrate",
            "-q",
            "--table",
            parquet.to_str().unwrap(),
            "--device-from",
            pattern,
            dated.to_str().unwrap()
        ])
        .status
        .success()
    );
    let page = scratch("history-dated.html");
    assert!(run(&["history", parquet.to_str().unwrap(), "--report", page.to_str().unwrap()]).status.success());
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("2026-01") && html.contains("date (UTC)"), "no dates on the axis");
    let file = std::fs::File::open(&parquet).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let schema = reader.schema().clone();
    assert_eq!(schema.field_with_name("instance").unwrap().data_type(), &arrow_schema::DataType::Int64);
    assert_eq!(schema.field_with_name("samples").unwrap().data_type(), &arrow_schema::DataType::Int64);
}

/// A batch whose every log fails (an option no log can take) is an error, and writes no table
/// of failed rows.
#[test]
fn a_batch_in_which_every_log_failed_is_an_error() {
    let table = scratch("all-failed.csv");
    let out =
        run(&["calibrate", &fixture("data/sample.csv"), "-q", "--table", table.to_str().unwrap(), "--instance", "3"]);
    assert_one_line_error(&out, "every one of the 1 logs failed and the table is not written");
    assert!(!table.exists());
}
