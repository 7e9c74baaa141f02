//! Replays the fuzz corpora and crash reproducers kept under `fuzz/` on stable, through the same
//! checks the fuzz targets run (`fuzz/checks.rs`): every input that once crashed a reader, the
//! JSON loader or the fit stays fixed, and every input the fuzzer found interesting still holds
//! the contract (an error or a well-formed result).

#[path = "../../../fuzz/checks.rs"]
#[allow(dead_code)]
mod checks;

use std::path::Path;

/// Runs `check` on every file of `fuzz/corpus/TARGET` and `fuzz/artifacts/TARGET`; returns how many.
fn replay(target: &str, check: fn(&[u8])) -> usize {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut count = 0;
    for dir in ["corpus", "artifacts"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir).join(target)) else { continue };
        let mut paths: Vec<_> = entries.map(|e| e.expect("a directory entry").path()).collect();
        paths.sort();
        for path in paths {
            let data = match std::fs::read(&path) {
                Ok(data) => data,
                // A fuzzer running meanwhile replaces corpus files with smaller ones.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => panic!("{}: {e}", path.display()),
            };
            let outcome = std::panic::catch_unwind(|| check(&data));
            assert!(outcome.is_ok(), "{target}: {} breaks the contract", path.display());
            count += 1;
        }
    }
    count
}

#[test]
fn the_text_reader_corpus_replays() {
    assert!(replay("text_log", checks::text_log) >= 10);
}

#[test]
fn the_mcap_reader_corpus_replays() {
    assert!(replay("mcap_log", checks::mcap_log) >= 10);
}

#[test]
fn the_ulog_reader_corpus_replays() {
    assert!(replay("ulog_log", checks::ulog_log) >= 5);
}

#[test]
fn the_dataflash_reader_corpus_replays() {
    assert!(replay("dataflash_log", checks::dataflash_log) >= 5);
}

#[test]
fn the_calibration_json_corpus_replays() {
    assert!(replay("calibration_json", checks::calibration_json) >= 1);
}

#[test]
fn the_fit_corpus_replays() {
    assert!(replay("fit", checks::fit) >= 2);
}
