//! The README and docs/ stay true: every link resolves and every page is reachable from the
//! README, the Layout names the modules that exist, and the summary the README shows is what
//! the command prints.

mod common;

use common::{repo, scratch};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The README and every page of docs/.
fn pages() -> Vec<PathBuf> {
    let mut pages = vec![repo().join("README.md")];
    let docs = std::fs::read_dir(repo().join("docs")).unwrap();
    pages.extend(docs.map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "md")));
    pages.sort();
    pages
}

/// The targets of a page's relative Markdown links (`](target)`), without their anchors.
fn links(text: &str) -> Vec<String> {
    text.match_indices("](")
        .filter_map(|(i, _)| {
            let rest = &text[i + 2..];
            let target = &rest[..rest.find(')')?];
            let path = target.split('#').next().unwrap_or("");
            (!path.is_empty() && !target.contains("://")).then(|| path.to_string())
        })
        .collect()
}

fn canonical(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn every_link_resolves_and_every_page_is_linked() {
    let mut linked = BTreeSet::new();
    for page in pages() {
        let text = std::fs::read_to_string(&page).unwrap();
        for target in links(&text) {
            let path = page.parent().unwrap().join(&target);
            assert!(path.exists(), "{}: the link to {target} leads nowhere", page.display());
            linked.insert(canonical(&path));
        }
    }
    for page in pages().into_iter().filter(|p| !p.ends_with("README.md")) {
        assert!(linked.contains(&canonical(&page)), "{} is linked from no page", page.display());
    }
}

/// The modules of a crate: its `src` files and folders, but its root.
fn modules(krate: &str) -> BTreeSet<String> {
    let src = repo().join("crates").join(krate).join("src");
    std::fs::read_dir(src)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir() || p.extension().is_some_and(|e| e == "rs"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .filter(|m| m != "lib" && m != "main")
        .collect()
}

/// The words of the README's Layout line for `crates/NAME` (its continuation lines included).
fn layout_words(readme: &str, krate: &str) -> BTreeSet<String> {
    let layout = readme.split("## Layout").nth(1).expect("a Layout section");
    let block = layout.split("```").nth(1).expect("a Layout block");
    let mut words = BTreeSet::new();
    let mut inside = false;
    for line in block.lines() {
        if !line.starts_with(' ') {
            inside = line.starts_with(&format!("crates/{krate} "));
        }
        if inside {
            let text = if line.starts_with(' ') { line } else { &line[format!("crates/{krate}").len()..] };
            words.extend(text.split(|c: char| !c.is_alphanumeric() && c != '_').map(str::to_owned));
        }
    }
    words
}

#[test]
fn the_layout_names_every_module() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    for krate in ["magcal-core", "magcal-io", "magcal-cli"] {
        let words = layout_words(&readme, krate);
        for m in modules(krate) {
            assert!(words.contains(&m), "the README's Layout does not name {krate}'s module {m}");
        }
    }
    // The core's line lists its modules only.
    let words = layout_words(&readme, "magcal-core");
    let listed: BTreeSet<String> =
        words.into_iter().filter(|w| w.chars().all(|c| c.is_lowercase() || c == '_')).collect();
    let prose = ["the", "fitting", "math", "one", "concept", "per", "module", ""].map(String::from);
    let stray: Vec<&String> =
        listed.iter().filter(|w| !prose.contains(w) && !modules("magcal-core").contains(*w)).collect();
    assert!(stray.is_empty(), "the Layout names core modules that do not exist: {stray:?}");
}

#[test]
fn the_summary_the_readme_shows_is_what_the_command_prints() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let shown = readme
        .split("```text\n")
        .find(|b| b.starts_with("data/sample.mcap: "))
        .and_then(|b| b.split("```").next())
        .expect("the README shows the sample's summary");
    let out = scratch("readme-sample.json");
    // Run from the repository root, so that the log is named as the README names it.
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_magcal-cli"))
        .current_dir(repo())
        .args(["calibrate", "data/sample.mcap", "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(String::from_utf8_lossy(&r.stderr), shown, "the README's summary is not what calibrate prints");
}

/// The fuzz README names every target there is, and counts them right.
#[test]
fn the_fuzz_readme_names_every_target() {
    let readme = std::fs::read_to_string(repo().join("fuzz/README.md")).unwrap();
    let targets: Vec<String> = std::fs::read_dir(repo().join("fuzz/fuzz_targets"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "rs"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for t in &targets {
        assert!(readme.contains(&format!("| `{t}` |")), "fuzz/README.md has no row for the target {t}");
    }
    let words = ["One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine", "Ten"];
    let count = words.get(targets.len() - 1).expect("a count in words");
    assert!(readme.contains(&format!("{count} [cargo-fuzz]")), "fuzz/README.md does not say {count} targets");
}

/// A path a source comment names in backticks (under crates/, tests/, docs/, …) exists.
#[test]
fn paths_named_in_comments_exist() {
    let mut stale = Vec::new();
    let mut stack =
        vec![repo().join("crates"), repo().join("tests"), repo().join("firmware/src"), repo().join("benches")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                if !path.ends_with("data") && !path.ends_with("target") {
                    stack.push(path);
                }
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            for line in text.lines().filter(|l| l.trim_start().starts_with("//")) {
                for quoted in line.split('`').skip(1).step_by(2) {
                    let named = quoted.split_whitespace().next().unwrap_or("");
                    let rooted =
                        ["crates/", "tests/", "benches/", "studies/", "docs/", "python/", "scripts/", "firmware/"];
                    if rooted.iter().any(|r| named.starts_with(r))
                        && !named.contains(['*', '{', '<', '…'])
                        && named.rsplit('/').next().is_some_and(|f| f.contains('.'))
                        && !repo().join(named).exists()
                    {
                        stale.push(format!("{}: {named}", path.strip_prefix(repo()).unwrap().display()));
                    }
                }
            }
        }
    }
    assert!(stale.is_empty(), "comments name paths that do not exist: {stale:?}");
}

/// Each library's crate documentation names every public module it has.
#[test]
fn the_crate_docs_name_every_module() {
    for krate in ["magcal-core", "magcal-io"] {
        let lib = std::fs::read_to_string(repo().join("crates").join(krate).join("src/lib.rs")).unwrap();
        let docs: String = lib.lines().filter(|l| l.starts_with("//!")).collect::<Vec<_>>().join("\n");
        for line in lib.lines().filter(|l| l.starts_with("pub mod ")) {
            let module = line.trim_start_matches("pub mod ").trim_end_matches(';');
            assert!(docs.contains(&format!("[`{module}`]")), "{krate}'s lib.rs docs do not name its module {module}");
        }
    }
}
