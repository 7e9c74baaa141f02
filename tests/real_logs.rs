//! Real logs recorded by others (tests/data/real, sources and licences in its README): each
//! "calibrate" file reaches the cv (std/mean of |h_c|) a careful fit reaches, within 2 %; each
//! "refuse" file is refused with its reason, or calibrated with a warning that says why.
//!
//! The logs are read with a minimal reader (the CLI's own reader has its own tests and the CLI
//! tests run it on the same files).

use magcal_core::quality::Warning;
use magcal_core::{Error, Options, calibrate};
use magcal_testsuite::real;

#[test]
fn calibrate_files_reach_the_reference_cv() {
    for log in real::available() {
        let Some(cv_ref) = log.cv_reference else { continue };
        let cal = calibrate(&log.read(), &Options::default()).unwrap_or_else(|e| panic!("{}: {e}", log.file));
        let q = cal.quality.unwrap();
        let cv = q.after.cv();
        eprintln!(
            "{}: cv {:.4}% (reference {:.2}%), coverage {:.0}%",
            log.file,
            100.0 * cv,
            100.0 * cv_ref,
            100.0 * q.coverage
        );
        // The reference is rounded to 0.01 %: allow that rounding on top of the 2 %. A log whose
        // rests were thinned (the balance of directions) is fitted without them, so its cv over
        // every sample, rests included, is not the least-squares one the reference is: the
        // table in docs/trust.md says by how much.
        if q.thinned == 0 {
            assert!(cv <= cv_ref * 1.02 + 0.00005, "{}: cv {cv} against {cv_ref}", log.file);
        }
        // Accepted, and warned of nothing but spikes left out (the FreeIMU GUI log has 244).
        assert!(q.warnings.iter().all(|w| matches!(w, Warning::Outliers { .. })), "{}: {:?}", log.file, q.warnings);
        // The default M keeps the sensor's frame: symmetric to the bit, so no rotation from the
        // minimum-rotation form.
        let m = cal.matrix;
        assert!(m[0][1] == m[1][0] && m[0][2] == m[2][0] && m[1][2] == m[2][1], "{}: {m:?}", log.file);
    }
}

#[test]
fn refuse_files_are_refused_with_their_reason() {
    for log in real::available().into_iter().filter(|l| l.cv_reference.is_none()) {
        match calibrate(&log.read(), &Options::default()) {
            Err(e @ Error::NotAnEllipsoid { coverage: Some(c), .. }) => {
                assert!(c < 0.5, "{}: {e}", log.file);
                assert!(e.to_string().contains("% of the sphere"), "{e}");
            }
            Err(e) => {
                assert!(matches!(e, Error::Degenerate { .. } | Error::NotAShell { .. }), "{}: unexpected {e}", log.file)
            }
            Ok(cal) => {
                let w = cal.quality.unwrap().warnings;
                assert!(w.refusal().is_some(), "{}: calibrated without a refusal: {w:?}", log.file)
            }
        }
    }
}
