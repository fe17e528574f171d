//! The book's reference page of a session folder (book/src/reference-session.md) against a
//! session this test runs: every file the page names is there, and the keys of every JSON file
//! are exactly those its tables list (a key a table marks "absent when …" may be missing).

use mtpilco::core::learn::experiment::{Experiment, run_durable};
use mtpilco::core::learn::session::{Silent, file_safe};
use std::collections::BTreeSet;
use std::path::Path;

mod common;

/// A table of the page: the heading and paragraph before it, and per row the backticked names
/// of its first cell and whether the row says the key may be absent.
struct Table {
    context: String,
    rows: Vec<(Vec<String>, bool)>,
}

fn backticked(cell: &str) -> Vec<String> {
    cell.split('`').skip(1).step_by(2).map(str::to_string).collect()
}

fn tables(page: &str) -> Vec<Table> {
    let mut out = vec![];
    let mut context = String::new();
    let mut current: Option<Table> = None;
    for line in page.lines() {
        if line.starts_with('|') {
            let cells: Vec<&str> = line.trim_matches('|').split('|').collect();
            let table = current.get_or_insert_with(|| Table { context: context.clone(), rows: vec![] });
            let first = cells[0].trim();
            if first != "file" && first != "key" && !first.starts_with("---") {
                table.rows.push((backticked(first), line.contains("absent")));
            }
        } else {
            out.extend(current.take());
            if line.starts_with("## ") {
                context = line.to_string();
            } else if !line.trim().is_empty() {
                context = format!("{context}\n{line}");
            }
        }
    }
    out.extend(current);
    out
}

/// The table right under a heading or paragraph that starts with `context`.
fn table<'a>(all: &'a [Table], context: &str) -> &'a Table {
    all.iter()
        .find(|t| t.context.lines().last().is_some_and(|l| l.starts_with(context)))
        .unwrap_or_else(|| panic!("no table under `{context}`"))
}

/// The object's keys against the table's: none undocumented, none documented that is missing
/// unless the row allows it.
fn same_keys(what: &str, value: &serde_json::Value, table: &Table) {
    let keys: BTreeSet<String> =
        value.as_object().unwrap_or_else(|| panic!("{what} is not an object")).keys().cloned().collect();
    let documented: BTreeSet<String> = table.rows.iter().flat_map(|(k, _)| k.clone()).collect();
    let undocumented: Vec<&String> = keys.difference(&documented).collect();
    assert!(undocumented.is_empty(), "{what}: keys the page does not document: {undocumented:?}");
    for (names, optional) in &table.rows {
        for name in names {
            assert!(*optional || keys.contains(name), "{what}: the page documents `{name}`, the file has {keys:?}");
        }
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

#[test]
fn the_session_folder_is_what_the_reference_page_says() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let page = std::fs::read_to_string(root.join("book/src/reference-session.md")).unwrap();
    let all = tables(&page);
    let exp = Experiment::from_toml(&common::short_cartpole(20, 10), "cartpole, short").unwrap();
    let dir = std::env::temp_dir().join(format!("mtpilco-session-reference-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    run_durable(&exp, &dir, &mut Silent).unwrap();
    let plot = std::process::Command::new(env!("CARGO_BIN_EXE_mtpilco")).arg("plot").arg(&dir).output().unwrap();
    assert!(plot.status.success(), "{}", String::from_utf8_lossy(&plot.stderr));

    let checkpoint = json(&dir.join("checkpoint.json"));
    let task = checkpoint["tasks"][0]["name"].as_str().unwrap().to_string();
    let concrete = |name: &str| name.replace("<task>", &file_safe(&task)).replace("<index>", "0000");
    let files = table(&all, "## Files");
    assert!(files.rows.len() >= 8, "{} rows", files.rows.len());
    for (names, _) in &files.rows {
        for name in names {
            assert!(dir.join(concrete(name)).exists(), "the page names `{name}`; {} is missing", concrete(name));
        }
    }
    same_keys("a trial", &json(&dir.join("trials").join(concrete("<task>-<index>.json"))), table(&all, "## A trial"));
    let log = std::fs::read_to_string(dir.join("iterations.jsonl")).unwrap();
    let line: serde_json::Value = serde_json::from_str(log.lines().next().unwrap()).unwrap();
    same_keys("a line of iterations.jsonl", &line, table(&all, "## One line of `iterations.jsonl`"));
    same_keys("health", &line["health"], table(&all, "`health`:"));
    same_keys("checkpoint.json", &checkpoint, table(&all, "## `checkpoint.json`"));
    same_keys("a task of the checkpoint", &checkpoint["tasks"][0], table(&all, "A task of `tasks`:"));
    assert_eq!(json(&dir.join("policy.json"))["type"], "rbf");
    std::fs::remove_dir_all(&dir).ok();
}
