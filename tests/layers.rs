//! The crate's layers, declared once, and kept: a module may name (`crate::NAME`) only modules
//! of its own layer or below, and the modules' imports form no loop. The imports that ran
//! upward when this test was written are listed as debt (issue 25 removes them); a new one
//! fails here.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Bottom first; a module of `src/` is the first name under it (`src/agent/td3.rs`: `agent`).
const LAYERS: &[&[&str]] = &[
    &[
        "config",
        "streams",
        "metrics",
        "checkpoint",
        "memory",
        "suggest",
        "registry",
    ],
    &["env", "nn"],
    &["replay"],
    &["agent"],
    &["train", "catalog", "list_eval"],
    &["store"],
    &["sweep", "report"],
    &["cli"],
];

/// Imports allowed to run upward, by importing file and imported module: none now that the
/// catalog composes the registries' keys at the top (issue 25). An entry here is debt.
const KNOWN_UPWARD: &[(&str, &str)] = &[];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// (file relative to the crate, its module, the modules it names through `crate::`).
fn imports() -> Vec<(String, String, BTreeSet<String>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    common::files_under(&root.join("src"), "rs")
        .into_iter()
        .filter_map(|path| {
            let relative = path.strip_prefix(root).unwrap().display().to_string();
            let under = path.strip_prefix(root.join("src")).unwrap();
            let first = under.components().next()?.as_os_str().to_string_lossy();
            let module = first.trim_end_matches(".rs").to_string();
            // The crate roots, and the programs of `src/bin/`, which use the library as `savo::`.
            if module == "lib" || module == "main" || module == "bin" {
                return None;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            let mut named = BTreeSet::new();
            let mut rest = text.as_str();
            while let Some(i) = rest.find("crate::") {
                rest = &rest[i + "crate::".len()..];
                let name: String = rest
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() && name != module {
                    named.insert(name);
                }
            }
            Some((relative, module, named))
        })
        .collect()
}

#[test]
fn every_module_has_a_layer_and_no_import_runs_upward() {
    let mut upward = Vec::new();
    for (file, module, named) in imports() {
        let own = layer_of(&module).unwrap_or_else(|| panic!("{file}: declare `{module}`'s layer"));
        for target in named {
            let Some(theirs) = layer_of(&target) else {
                panic!("{file} names `crate::{target}`, which has no layer here");
            };
            if theirs > own && !KNOWN_UPWARD.contains(&(file.as_str(), target.as_str())) {
                upward.push(format!("{file} ({module}) -> {target}"));
            }
        }
    }
    assert!(
        upward.is_empty(),
        "imports that run upward:\n{}",
        upward.join("\n")
    );
}

#[test]
fn the_modules_imports_form_no_loop_but_the_known_debt() {
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (file, module, named) in imports() {
        for target in named {
            if !KNOWN_UPWARD.contains(&(file.as_str(), target.as_str())) {
                edges.entry(module.clone()).or_default().insert(target);
            }
        }
    }
    if let Some(cycle) = find_loop(&edges) {
        panic!("a loop of imports: {}", cycle.join(" -> "));
    }
}

/// The modules each module names, from the scan ([`imports`]).
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (_, module, named) in imports() {
        edges.entry(module).or_default().extend(named);
    }
    edges
}

/// The scan as `docs/architecture.md` shows it: the layers bottom up, each module with the
/// modules it names.
fn graph_table() -> String {
    let edges = graph();
    let mut table = String::from("| layer | module | names (`crate::`) |\n|---|---|---|\n");
    for (i, layer) in LAYERS.iter().enumerate() {
        for module in *layer {
            let names: Vec<String> = edges
                .get(*module)
                .into_iter()
                .flatten()
                .map(|n| format!("`{n}`"))
                .collect();
            let names = if names.is_empty() {
                "(none)".to_string()
            } else {
                names.join(", ")
            };
            table.push_str(&format!("| {i} | `{module}` | {names} |\n"));
        }
    }
    table
}

#[test]
fn architecture_md_shows_the_module_graph_this_scan_finds() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let page = std::fs::read_to_string(root.join("docs/architecture.md")).unwrap();
    let (open, close) = (
        "<!-- module graph: tests/layers.rs -->\n",
        "<!-- /module graph -->",
    );
    let region = page
        .split_once(open)
        .and_then(|(_, rest)| rest.split_once(close))
        .map(|(region, _)| region)
        .expect("docs/architecture.md has the module graph's region");
    let table = graph_table();
    assert_eq!(
        region.trim(),
        table.trim(),
        "docs/architecture.md's module graph differs from the scan; paste this between its markers:\n{table}"
    );
}

/// A loop in `edges`, by depth-first search for a back edge.
fn find_loop(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == node) {
            let mut cycle = path[i..].to_vec();
            cycle.push(node.to_string());
            return Some(cycle);
        }
        if done.contains(node) {
            return None;
        }
        path.push(node.to_string());
        for next in edges.get(node).into_iter().flatten() {
            if let Some(cycle) = visit(next, edges, path, done) {
                return Some(cycle);
            }
        }
        path.pop();
        done.insert(node.to_string());
        None
    }
    let mut done = BTreeSet::new();
    edges
        .keys()
        .find_map(|node| visit(node, edges, &mut Vec::new(), &mut done))
}

/// The module path of a file under `src/` (`agent/savo/mod.rs`: `agent::savo`).
fn module_path(under_src: &Path) -> Vec<String> {
    let mut path: Vec<String> = under_src
        .iter()
        .map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if path.last().is_some_and(|l| l == "mod") {
        path.pop();
    }
    path
}

/// The paths a `use` tree or an expression names from `text` on (after `super::` or
/// `crate::`): `a::{b, c::d}` gives a::b and a::c::d.
fn paths(text: &str) -> Vec<Vec<String>> {
    let text = text.trim_start();
    if let Some(inner) = text.strip_prefix('{') {
        let (mut depth, mut out, mut start) = (0, Vec::new(), 0);
        for (i, c) in inner.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => {
                    out.extend(paths(&inner[start..i]));
                    break;
                }
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    out.extend(paths(&inner[start..i]));
                    start = i + 1;
                }
                _ => {}
            }
        }
        return out;
    }
    let name: String = text
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    match text[name.len()..].strip_prefix("::") {
        Some(rest) if !name.is_empty() => paths(rest)
            .into_iter()
            .map(|mut p| {
                p.insert(0, name.clone());
                p
            })
            .collect(),
        _ => vec![vec![name]],
    }
}

/// Within every folder of `src/`, the files and subfolders import each other without a loop
/// (the folder's own `mod.rs`, which declares them, aside): no two methods of `src/agent/`
/// lean on each other, as `td3.rs` and `savo/` once did (the base they share is `td3_base.rs`).
#[test]
fn the_files_of_a_folder_import_each_other_without_a_loop() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let files: Vec<(Vec<String>, String)> = common::files_under(&root, "rs")
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (module_path(p.strip_prefix(&root).unwrap()), text)
        })
        .collect();
    let is_module = |m: &[String]| files.iter().any(|(f, _)| f.starts_with(m));
    // Per folder, which of its children (files or subfolders) name which others.
    let mut edges: BTreeMap<Vec<String>, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for (module, text) in &files {
        for (at, _) in text
            .match_indices("super::")
            .chain(text.match_indices("crate::"))
        {
            if at >= 7 && text[..at].ends_with("super::") {
                continue; // the tail of a `super::super::` chain
            }
            let mut rest = &text[at..];
            let mut base = match rest.strip_prefix("crate::") {
                Some(after) => {
                    rest = after;
                    Vec::new()
                }
                None => {
                    rest = &rest["super::".len()..];
                    module[..module.len() - 1].to_vec()
                }
            };
            while let Some(more) = rest.strip_prefix("super::") {
                base.pop();
                rest = more;
            }
            for tail in paths(rest) {
                let named: Vec<String> = base.iter().cloned().chain(tail).collect();
                let common = module
                    .iter()
                    .zip(&named)
                    .take_while(|(a, b)| a == b)
                    .count();
                let (Some(from), Some(to)) = (module.get(common), named.get(common)) else {
                    continue;
                };
                if is_module(&named[..=common]) {
                    let folder = edges.entry(module[..common].to_vec()).or_default();
                    folder.entry(from.clone()).or_default().insert(to.clone());
                }
            }
        }
    }
    let agent = &edges[&vec!["agent".to_string()]];
    assert!(
        agent["savo"].contains("td3_base") && agent["td3"].contains("discrete"),
        "the scan sees the agent folder's imports: {agent:?}"
    );
    // The crate's own folder is the modules' test's, with its known debt.
    for (folder, edges) in edges.iter().filter(|(folder, _)| !folder.is_empty()) {
        if let Some(cycle) = find_loop(edges) {
            panic!(
                "src/{}: a loop of imports: {}",
                folder.join("/"),
                cycle.join(" -> ")
            );
        }
    }
}

/// Only the store speaks SQL: no file outside `src/store/` names rusqlite, so every query
/// returns the store's named rows (issue 25).
#[test]
fn only_the_store_speaks_sql() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut speaking: Vec<String> = common::files_under(&root.join("src"), "rs")
        .into_iter()
        .filter(|p| !p.starts_with(root.join("src/store")))
        .filter(|p| std::fs::read_to_string(p).unwrap().contains("rusqlite"))
        .map(|p| p.strip_prefix(root).unwrap().display().to_string())
        .collect();
    speaking.sort();
    assert!(speaking.is_empty(), "SQL outside src/store/: {speaking:?}");
}
