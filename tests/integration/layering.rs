//! The layering docs/architecture.md promises, checked on the source: the modules of `common`
//! import each other without cycles, the pure layers never reach for transport, and the learner
//! does not link the actor crate. Comments and `#[cfg(test)]` tails are not imports.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the repository").to_path_buf()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.expect("a directory entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without comments and without its inline test module (`#[cfg(test)]`
/// then `mod … {`, at the end of a file by convention); test-only `mod x;` lines are dropped.
fn code(p: &Path) -> String {
    let text = std::fs::read_to_string(p).expect("a readable source file");
    let mut out = Vec::new();
    let mut lines = text.lines().map(|l| l.split("//").next().unwrap_or_default());
    while let Some(l) = lines.next() {
        if l.trim() == "#[cfg(test)]" {
            match lines.next() {
                Some(next) if next.trim_end().ends_with('{') => break,
                _ => continue,
            }
        }
        out.push(l);
    }
    out.join("\n")
}

/// Top-level module of `crate_src` → the source of every file in it.
fn modules(crate_src: &Path) -> BTreeMap<String, String> {
    let mut files = Vec::new();
    rust_files(crate_src, &mut files);
    let mut m: BTreeMap<String, String> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(crate_src).expect("under the crate");
        let top =
            rel.components().next().expect("a path").as_os_str().to_string_lossy().trim_end_matches(".rs").to_string();
        if top == "lib" || top == "main" {
            continue;
        }
        m.entry(top).or_default().push_str(&code(&f));
    }
    m
}

/// `crate::<name>` references of a module's code.
fn crate_refs(code: &str) -> BTreeSet<String> {
    code.match_indices("crate::")
        .map(|(i, _)| code[i + 7..].chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect::<String>())
        .filter(|n| !n.is_empty())
        .collect()
}

#[test]
fn common_modules_import_without_cycles() {
    let mods = modules(&repo().join("common/src"));
    let graph: BTreeMap<&str, BTreeSet<String>> = mods
        .iter()
        .map(|(k, v)| (k.as_str(), crate_refs(v).into_iter().filter(|d| d != k && mods.contains_key(d)).collect()))
        .collect();
    for start in graph.keys() {
        let mut seen = BTreeSet::new();
        let mut stack: Vec<&str> = graph[start].iter().map(String::as_str).collect();
        while let Some(m) = stack.pop() {
            assert_ne!(m, *start, "common::{start} reaches itself through its imports: {graph:?}");
            if seen.insert(m) {
                stack.extend(graph[m].iter().map(String::as_str));
            }
        }
    }
    for leaf in ["config", "walk", "robot", "task"] {
        assert!(!graph[leaf].contains("env"), "common::{leaf} imports env: {:?}", graph[leaf]);
    }
    for leaf in ["task", "ids", "robot", "spec", "tensors"] {
        assert!(graph[leaf].is_empty(), "common::{leaf} is a leaf but imports {:?}", graph[leaf]);
    }
}

#[test]
fn pure_layers_never_reach_for_transport() {
    let transport = [
        "tonic::",
        "tokio::",
        "prost::",
        "crate::proto",
        "crate::wire",
        "pushback_common::proto",
        "pushback_common::wire",
    ];
    let common = modules(&repo().join("common/src"));
    let learner = modules(&repo().join("learner/src"));
    let pure = [
        ("common::env", &common["env"]),
        ("common::walk", &common["walk"]),
        ("common::robot", &common["robot"]),
        ("common::policy", &common["policy"]),
        ("common::trajectory", &common["trajectory"]),
        ("learner::ppo", &learner["ppo"]),
        ("learner::core", &learner["core"]),
    ];
    for (name, code) in pure {
        for t in transport {
            assert!(!code.contains(t), "{name} uses {t}");
        }
    }
}

#[test]
fn the_learner_does_not_link_the_actor() {
    let manifest = std::fs::read_to_string(repo().join("learner/Cargo.toml")).expect("learner/Cargo.toml");
    assert!(!manifest.contains("pushback-actor"), "learner/Cargo.toml depends on pushback-actor");
}
