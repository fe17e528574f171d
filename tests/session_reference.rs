//! The book's reference page of a session folder (book/src/reference-session.md) against a
//! session this test runs: every file the page names is there, and the keys of every JSON file
//! are exactly those its tables list (a key a table marks "absent when …" may be missing).

use common::reference_page::{files_exist, json, same_keys, table, tables};
use mtpilco::core::learn::experiment::{Experiment, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::learn::task::file_safe;
use std::path::Path;

mod common;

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
    // `plot` names every file it wrote: each figure as SVG and as PNG.
    let named: Vec<String> = String::from_utf8_lossy(&plot.stdout).lines().map(str::to_string).collect();
    for ext in ["svg", "png"] {
        assert!(named.iter().any(|f| f.ends_with(&format!("costs.{ext}"))), "{named:?}");
    }
    let on_disk = std::fs::read_dir(dir.join("plots")).unwrap().count();
    assert_eq!(named.len(), on_disk, "{named:?}");
    assert!(named.iter().all(|f| Path::new(f).exists()), "{named:?}");

    let checkpoint = json(&dir.join("checkpoint.json"));
    let task = checkpoint["tasks"][0]["name"].as_str().unwrap().to_string();
    let concrete = |name: &str| name.replace("<task>", &file_safe(&task)).replace("<index>", "0000");
    let files = table(&all, "## Files");
    assert!(files.rows.len() >= 8, "{} rows", files.rows.len());
    files_exist(&dir, files, &concrete);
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
