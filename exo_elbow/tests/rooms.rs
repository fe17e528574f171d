//! The crate's layout holds: no file imports (through `crate::` paths outside its tests) a file
//! that imports it back, and each room imports only the rooms ARCHITECTURE.md lists for it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Each room and the rooms it may import (ARCHITECTURE.md, "The exoskeleton plugin").
const ROOMS: [(&str, &[&str]); 11] = [
    ("wire", &[]),
    ("emg", &[]),
    ("trial", &["wire"]),
    ("safety", &["wire", "emg", "trial"]),
    ("host", &["wire", "emg", "trial", "safety"]),
    ("user", &["wire", "emg", "trial", "safety", "host"]),
    ("device", &["wire", "emg", "trial", "safety", "host", "user"]),
    ("display", &["host"]),
    ("scenarios", &["wire", "emg", "trial", "safety", "host", "user", "device", "reports"]),
    ("validation", &["wire", "emg", "trial", "safety", "host", "user", "device", "scenarios"]),
    ("reports", &["trial", "user", "scenarios"]),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The module path of a source file: `host/driver/mod.rs` → `host::driver`.
fn module_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let parts: Vec<&str> = parts.iter().map(String::as_str).filter(|p| *p != "mod" && *p != "lib").collect();
    parts.join("::")
}

/// The paths a source names after `crate::`, braces expanded (`crate::a::{b, c::d}` → `a::b`,
/// `a::c::d`), from the text before its `#[cfg(test)]` module.
fn crate_paths(text: &str) -> Vec<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let code: String = code.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n");
    let mut out = vec![];
    let mut rest = code.as_str();
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).unwrap_or(rest.len());
        let path = rest[..end].trim_end_matches(':');
        if rest[end..].starts_with('{') && rest[..end].ends_with("::") {
            let close = rest[end..].find('}').map_or(rest.len(), |j| end + j);
            for item in rest[end + 1..close].split([',', '{']) {
                let item = item.split_whitespace().next().unwrap_or("").trim_end_matches(':');
                if !item.is_empty() && item != "self" {
                    out.push(format!("{path}::{item}"));
                }
            }
        }
        out.push(path.to_string());
    }
    out
}

/// The file module a path lands in: its longest prefix that is a file's module.
fn resolve<'a>(path: &str, modules: &'a BTreeSet<String>) -> Option<&'a String> {
    let parts: Vec<&str> = path.split("::").collect();
    (1..=parts.len()).rev().find_map(|n| modules.get(&parts[..n].join("::")))
}

fn import_graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = vec![];
    rust_files(&src, &mut files);
    let modules: BTreeSet<String> = files.iter().map(|f| module_of(&src, f)).collect();
    let mut graph = BTreeMap::new();
    for f in &files {
        let me = module_of(&src, f);
        let text = std::fs::read_to_string(f).unwrap();
        let deps: BTreeSet<String> = crate_paths(&text)
            .iter()
            .filter_map(|p| resolve(p, &modules))
            .filter(|d| **d != me && !d.is_empty())
            .cloned()
            .collect();
        graph.insert(me, deps);
    }
    graph
}

/// A cycle through `start`, if there is one (depth-first, the path to the first revisit).
fn cycle_from(graph: &BTreeMap<String, BTreeSet<String>>, start: &str) -> Option<Vec<String>> {
    fn walk(
        g: &BTreeMap<String, BTreeSet<String>>,
        at: &str,
        start: &str,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        for next in g.get(at).into_iter().flatten() {
            if next == start {
                path.push(next.clone());
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if walk(g, next, start, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start.to_string()];
    walk(graph, start, start, &mut path, &mut BTreeSet::new()).then_some(path)
}

#[test]
fn no_file_imports_a_file_that_imports_it_back() {
    let graph = import_graph();
    assert!(graph.len() > 30, "found only {} files", graph.len());
    let cycles: Vec<String> = graph.keys().filter_map(|m| cycle_from(&graph, m)).map(|c| c.join(" → ")).collect();
    assert!(cycles.is_empty(), "import cycles:\n{}", cycles.join("\n"));
}

#[test]
fn each_room_imports_only_the_rooms_listed_for_it() {
    let allowed: BTreeMap<&str, &[&str]> = ROOMS.into_iter().collect();
    let room = |m: &str| m.split("::").next().unwrap_or("").to_string();
    let mut wrong = vec![];
    for (m, deps) in import_graph() {
        if m.is_empty() {
            continue; // lib.rs names every room
        }
        let r = room(&m);
        let Some(ok) = allowed.get(r.as_str()) else {
            wrong.push(format!("{m}: room `{r}` is not in the table"));
            continue;
        };
        for d in deps {
            let dr = room(&d);
            if dr != r && !ok.contains(&dr.as_str()) {
                wrong.push(format!("{m} imports {d}"));
            }
        }
    }
    assert!(wrong.is_empty(), "imports outside the rooms' rules:\n{}", wrong.join("\n"));
}

#[test]
fn the_checker_sees_paths_in_braces_and_inline() {
    let paths =
        crate_paths("use crate::a::{b, c::{d, e}};\nfn f() { crate::x::y::Z::new(); }\n#[cfg(test)]\nuse crate::t::u;");
    assert!(paths.contains(&"a::b".to_string()) && paths.contains(&"a::c".to_string()), "{paths:?}");
    assert!(paths.contains(&"x::y::Z::new".to_string()), "{paths:?}");
    assert!(!paths.iter().any(|p| p.starts_with("t::")), "{paths:?}");
}
