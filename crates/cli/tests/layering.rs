//! The workspace's structure as a contract: crates are layers (each depends only on the
//! layers below it), and inside every crate the modules import each other without circles.
//!
//! The layers, bottom up:
//!
//! ```text
//! units ← core ← gait ← { sim, dxl, logs } ← { lab, ros2 } ← cli
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The workspace crates each crate may depend on (its `[dependencies]`, not dev-dependencies).
fn allowed() -> BTreeMap<&'static str, Vec<&'static str>> {
    BTreeMap::from([
        ("units", vec![]),
        ("core", vec!["units"]),
        ("gait", vec!["units", "core"]),
        ("sim", vec!["units", "core", "gait"]),
        ("dxl", vec!["units", "core", "gait"]),
        ("logs", vec!["units", "core", "gait"]),
        ("lab", vec!["units", "core", "gait", "sim", "dxl", "logs"]),
        ("ros2", vec!["units", "core", "gait", "logs"]),
        (
            "cli",
            vec!["units", "core", "gait", "sim", "dxl", "logs", "lab", "ros2"],
        ),
    ])
}

/// The `terrastride-*` crates named in the `[dependencies]` table of a manifest.
fn workspace_dependencies(manifest: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut in_deps = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if in_deps && let Some(name) = line.strip_prefix("terrastride-") {
            let end = name
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(name.len());
            out.insert(name[..end].to_string());
        }
    }
    out
}

#[test]
fn every_crate_depends_only_on_the_layers_below_it() {
    for (krate, allowed) in allowed() {
        let path = workspace().join("crates").join(krate).join("Cargo.toml");
        let manifest = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        for dep in workspace_dependencies(&manifest) {
            assert!(
                allowed.contains(&dep.as_str()),
                "terrastride-{krate} depends on terrastride-{dep}, which is not below it"
            );
        }
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The crate's top-level module a source file belongs to (`lib` for `lib.rs`).
fn top_module(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

/// The top-level modules a file names through `crate::…`, comments left out.
fn crate_references(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            let end = rest
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            let name = &rest[..end];
            if name.starts_with(|c: char| c.is_ascii_lowercase()) {
                out.insert(name.to_string());
            }
        }
        // `use crate::{a::X, b::Y}` names several.
        if let Some(i) = code.find("crate::{") {
            for part in code[i + "crate::{".len()..].split(',') {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if name.starts_with(|c: char| c.is_ascii_lowercase()) {
                    out.insert(name);
                }
            }
        }
    }
    out
}

/// A circle in `graph`, as the modules on it, if there is one.
fn find_circle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|n| n == node) {
            return Some(path[i..].to_vec());
        }
        if done.contains(node) {
            return None;
        }
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            if let Some(c) = visit(next, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(node.to_string());
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|n| visit(n, graph, &mut Vec::new(), &mut done))
}

#[test]
fn no_crate_has_an_import_circle_between_its_modules() {
    for krate in allowed().keys() {
        let src = workspace().join("crates").join(krate).join("src");
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for f in &files {
            let from = top_module(&src, f);
            let text = std::fs::read_to_string(f).unwrap();
            let refs = crate_references(&text);
            let edges = graph.entry(from.clone()).or_default();
            // The crate root re-exports and declares everything; it is no module's peer.
            if from != "lib" && from != "main" {
                edges.extend(refs.into_iter().filter(|r| *r != from));
            }
        }
        graph.remove("lib");
        graph.remove("main");
        assert_eq!(
            find_circle(&graph),
            None,
            "terrastride-{krate}: modules import each other in a circle"
        );
    }
}

#[test]
fn the_circle_finder_finds_a_circle() {
    let graph = BTreeMap::from([
        ("a".to_string(), BTreeSet::from(["b".to_string()])),
        ("b".to_string(), BTreeSet::from(["c".to_string()])),
        ("c".to_string(), BTreeSet::from(["a".to_string()])),
        ("d".to_string(), BTreeSet::from(["a".to_string()])),
    ]);
    assert_eq!(
        find_circle(&graph).map(|c| c.len()),
        Some(3),
        "a → b → c → a"
    );
    assert_eq!(
        crate_references(
            "use crate::{adapt::X, trial::Y}; // crate::report\nfn f() { crate::fixed::g() }"
        ),
        BTreeSet::from(["adapt".into(), "fixed".into(), "trial".into()])
    );
}
