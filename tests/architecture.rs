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
