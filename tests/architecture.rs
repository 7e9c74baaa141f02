//! The core's modules import one another from their home modules (`use crate::model::Calibration`,
//! never through the root's re-exports) and without cycles: what a newcomer reads top-down.

use std::collections::{BTreeMap, BTreeSet};

fn core_modules() -> BTreeMap<String, String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates/magcal-core/src");
    std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "rs") && !p.ends_with("lib.rs"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            // The code only: comments (doc links) and the unit tests are not the structure.
            let code = text.split("#[cfg(test)]\nmod tests").next().unwrap();
            let code: Vec<&str> = code.lines().filter(|l| !l.trim_start().starts_with("//")).collect();
            (p.file_stem().unwrap().to_string_lossy().into_owned(), code.join("\n"))
        })
        .collect()
}

/// `crate::NAME` paths in `code`: the module or item named right after `crate::`.
fn crate_paths(code: &str) -> BTreeSet<String> {
    code.match_indices("crate::")
        .map(|(i, _)| code[i + 7..].chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect())
        .collect()
}

#[test]
fn modules_import_from_home_modules_without_cycles() {
    let modules = core_modules();
    let mut graph: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for (name, code) in &modules {
        let mut deps = BTreeSet::new();
        for path in crate_paths(code) {
            // An item through the root (`crate::Calibration`) hides where it lives.
            assert!(
                !path.starts_with(char::is_uppercase),
                "{name}.rs: `crate::{path}`: import it from its home module"
            );
            if let Some((m, _)) = modules.get_key_value(&path)
                && m != name
            {
                deps.insert(m.as_str());
            }
        }
        graph.insert(name, deps);
    }
    // Depth-first search for a back edge.
    fn visit<'a>(
        m: &'a str,
        graph: &BTreeMap<&'a str, BTreeSet<&'a str>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) {
        if let Some(i) = path.iter().position(|&p| p == m) {
            panic!("import cycle: {}", [&path[i..], &[m]].concat().join(" -> "));
        }
        if done.contains(m) {
            return;
        }
        path.push(m);
        for &d in &graph[m] {
            visit(d, graph, path, done);
        }
        path.pop();
        done.insert(m);
    }
    let mut done = BTreeSet::new();
    for &m in graph.keys() {
        visit(m, &graph, &mut Vec::new(), &mut done);
    }
    // The pipeline sits above the model, not the other way round.
    assert!(
        !graph["model"].contains("fit") && !graph["quality"].contains("model") && !graph["error"].contains("ellipsoid")
    );
}

/// The Rust sources under `dir` (a path from the repository's root), each with its code only
/// (comment lines left out), by its path.
fn sources(dir: &str) -> BTreeMap<String, String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut found = BTreeMap::new();
    let mut stack = vec![root.join(dir)];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).unwrap();
                let code: Vec<&str> = text.lines().filter(|l| !l.trim_start().starts_with("//")).collect();
                found.insert(path.strip_prefix(&root).unwrap().display().to_string(), code.join("\n"));
            }
        }
    }
    found
}

/// The rule of docs/architecture.md: a front end (the CLI, the Python binding) calibrates only
/// through the application layer (`magcal_io::workflow`, `fleet::Batch`); the steps the
/// workflow puts together (the fits, the validation, the model's disagreement) are
/// called from nowhere else, so that there is one workflow to read and to change.
#[test]
fn front_ends_calibrate_only_through_the_application_layer() {
    let steps = [
        "magcal_core::calibrate(",
        "validation::validate(",
        "network::calibrate(",
        "flight::calibrate(",
        "geomag::disagreement(",
    ];
    let front_ends: BTreeMap<String, String> =
        sources("crates/magcal-cli/src").into_iter().chain(sources("crates/magcal-py/src")).collect();
    assert!(front_ends.len() > 10, "the front ends' sources are found");
    for (path, code) in &front_ends {
        for step in steps {
            assert!(!code.contains(step), "{path} calls `{step}`: calibrate through magcal_io::workflow instead");
        }
    }
    // And the application layer is where they are put together.
    let workflow = &sources("crates/magcal-io/src")["crates/magcal-io/src/workflow.rs"];
    for step in ["magcal_core::calibrate(", "validation::validate(", "network::calibrate(", "flight::calibrate("] {
        assert!(workflow.contains(step), "the workflow puts `{step}` together");
    }
}
