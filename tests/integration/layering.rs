//! The layering docs/architecture.md promises, checked on the source: the modules of `common`,
//! the learner and the lab import each other without cycles, the pure layers never reach for
//! transport, generated proto types stop at the learner's edge, and the crates link only
//! downwards (common ← actor; common ← learner ← lab ← cli). Comments and `#[cfg(test)]` tails
//! are not imports.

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

/// Panics if a module of `crate_name` reaches itself through its `crate::` imports.
fn assert_acyclic(crate_name: &str, mods: &BTreeMap<String, String>) -> BTreeMap<String, BTreeSet<String>> {
    let graph: BTreeMap<String, BTreeSet<String>> = mods
        .iter()
        .map(|(k, v)| (k.clone(), crate_refs(v).into_iter().filter(|d| d != k && mods.contains_key(d)).collect()))
        .collect();
    for start in graph.keys() {
        let mut seen = BTreeSet::new();
        let mut stack: Vec<&str> = graph[start].iter().map(String::as_str).collect();
        while let Some(m) = stack.pop() {
            assert_ne!(m, start, "{crate_name}::{start} reaches itself through its imports: {graph:?}");
            if seen.insert(m) {
                stack.extend(graph[m].iter().map(String::as_str));
            }
        }
    }
    graph
}

#[test]
fn modules_import_without_cycles() {
    let graph = assert_acyclic("common", &modules(&repo().join("common/src")));
    assert_acyclic("learner", &modules(&repo().join("learner/src")));
    assert_acyclic("lab", &modules(&repo().join("learner/lab/src")));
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
        ("common", &common, &["env", "walk", "robot", "policy", "trajectory"][..]),
        // (`tensorboard` encodes TensorBoard's event records with prost: a file format, not transport.)
        ("learner", &learner, &["ppo", "core", "metrics", "checkpoint", "runlog", "run_policy"][..]),
    ];
    for (krate, mods, names) in pure {
        for name in names {
            for t in transport {
                assert!(!mods[*name].contains(t), "{krate}::{name} uses {t}");
            }
        }
    }
}

/// Generated types stop at the learner's edge: `service` (the gRPC handlers), `server` (which
/// mounts them) and `wire` (the conversions). The trainer, shared state, sessions, metrics and
/// the lab (but its gRPC ingest benchmark) work on domain types.
#[test]
fn proto_types_stop_at_the_learners_edge() {
    let proto = ["pushback_common::proto", "proto::"];
    let edge = ["service", "server", "wire"];
    for (name, code) in modules(&repo().join("learner/src")) {
        if edge.contains(&name.as_str()) {
            continue;
        }
        for p in proto {
            assert!(!code.contains(p), "learner::{name} names generated proto types ({p}); convert in learner::wire");
        }
    }
    for (name, code) in modules(&repo().join("learner/lab/src")) {
        if name == "bench" {
            continue;
        }
        for p in proto {
            assert!(!code.contains(p), "lab::{name} names generated proto types ({p})");
        }
    }
}

/// Crates link downwards only: the learner never links the actor, the lab or the CLI; the lab
/// never links the CLI or the actor; the actor never links the learner side.
#[test]
fn crates_link_downwards() {
    let manifest = |p: &str| std::fs::read_to_string(repo().join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    let deps = |p: &str| -> Vec<String> {
        let text = manifest(p);
        let start = text.find("[dependencies]").expect("a [dependencies] table");
        let table = &text[start..];
        let end = table[1..].find("\n[").map_or(table.len(), |i| i + 1);
        table[..end].lines().filter_map(|l| l.split(['=', '.']).next()).map(|n| n.trim().to_string()).collect()
    };
    let rules = [
        ("learner/Cargo.toml", &["pushback-actor", "pushback-lab", "pushback-cli"][..]),
        ("learner/lab/Cargo.toml", &["pushback-actor", "pushback-cli"][..]),
        ("actor/Cargo.toml", &["pushback-learner", "pushback-lab", "pushback-cli"][..]),
        ("common/Cargo.toml", &["pushback-learner", "pushback-lab", "pushback-cli", "pushback-actor"][..]),
    ];
    for (file, forbidden) in rules {
        let d = deps(file);
        for f in forbidden {
            assert!(!d.iter().any(|x| x == f), "{file} depends on {f}");
        }
    }
    // The plotting stack is the lab's: the training server's image must not carry it.
    for heavy in ["plotters", "gif", "png", "dejavu", "ab_glyph"] {
        assert!(!deps("learner/Cargo.toml").iter().any(|x| x == heavy), "learner/Cargo.toml depends on {heavy}");
    }
}
