//! The report of a refused log: the refusal at the top, the coverage map, the predicted-error
//! map and the 3-D view; then opened in headless Chromium, the page's script run without errors
//! (a test ignored by default, run by scripts/test where Chromium is found).

mod common;

use common::{repo, run, scratch};
use std::process::Command;

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| Command::new(b).arg("--version").output().is_ok_and(|o| o.status.success()))
}

/// The report of x-io's Fusion log, written to `name` in the scratch folder. The log covers
/// about a sixth of the sphere: no full fit there can be trusted, and the sphere that fits it
/// as well is an assumption the samples cannot check.
fn refused_report(name: &str) -> std::path::PathBuf {
    let log = repo().join("tests/data/real/xio-fusion/sensor_data.csv");
    let out = scratch(name);
    let r = run(&["report", log.to_str().unwrap(), "--columns", "7,8,9", "-o", out.to_str().unwrap(), "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("<p class=\"refused\">Refused: model unchecked"), "the refusal at the top");
    for part in
        ["Coverage of the sphere of directions", "Predicted error over the sphere", "What to turn next", "3-D view"]
    {
        assert!(html.contains(part), "{part}");
    }
    assert!(html.contains("(µT)") && !html.contains("e-17"), "SI-prefixed axes");
    assert!(!html.contains("src=\"http") && !html.contains("<script src"), "self-contained");
    out
}

#[test]
fn the_report_of_a_refused_log_has_its_refusal_maps_and_3d_view() {
    refused_report("refused.html");
}

#[test]
#[ignore = "needs Chromium: scripts/test runs it where chromium is found"]
fn the_report_opens_in_a_browser_and_draws_its_3d_view() {
    let out = refused_report("refused-browser.html");
    let browser = chromium().expect("chromium, chromium-browser or google-chrome on the PATH");
    let headless = |extra: &[&str]| {
        Command::new(browser)
            .args(["--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1300,4300"])
            .args(extra)
            .arg(format!("file://{}", out.display()))
            .output()
            .unwrap()
    };
    let dom = String::from_utf8_lossy(&headless(&["--dump-dom"]).stdout).to_string();
    let body = dom.lines().find(|l| l.contains("<body")).unwrap_or("");
    assert!(body.contains("data-view3d=\"drawn\""), "the 3-D view was not drawn: {body}");
    assert!(!dom.contains("data-script-error"), "the page's script failed: {body}");
    let shot = scratch("refused.png");
    headless(&[&format!("--screenshot={}", shot.display())]);
    let png = std::fs::read(&shot).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 50_000, "screenshot of {} bytes", png.len());
    if std::env::var_os("MAGCAL_BLESS").is_some() {
        std::fs::write(repo().join("docs/report-refused.png"), &png).unwrap();
    }
}
