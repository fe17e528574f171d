//! Holding a book reference page to the files it documents: the page's tables of files and of
//! JSON keys, read back and compared with what a run wrote, in both directions.

use std::collections::BTreeSet;
use std::path::Path;

/// A table of a page: the heading and paragraphs before it, and per row the backticked names
/// of its first cell and whether the row says the key may be absent.
pub struct Table {
    pub context: String,
    pub rows: Vec<(Vec<String>, bool)>,
}

fn backticked(cell: &str) -> Vec<String> {
    cell.split('`').skip(1).step_by(2).map(str::to_string).collect()
}

/// Every table of `page`, without its header and separator rows.
pub fn tables(page: &str) -> Vec<Table> {
    let mut out = vec![];
    let mut context = String::new();
    let mut current: Option<Table> = None;
    let mut header = true;
    for line in page.lines() {
        if line.starts_with('|') {
            let table = current.get_or_insert_with(|| {
                header = true;
                Table { context: context.clone(), rows: vec![] }
            });
            let first = line.trim_matches('|').split('|').next().unwrap_or("").trim();
            if !header && !first.starts_with("---") {
                table.rows.push((backticked(first), line.contains("absent")));
            }
            header = false;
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
pub fn table<'a>(all: &'a [Table], context: &str) -> &'a Table {
    all.iter()
        .find(|t| t.context.lines().last().is_some_and(|l| l.starts_with(context)))
        .unwrap_or_else(|| panic!("no table under `{context}`"))
}

/// Every name the table's rows document.
pub fn names(table: &Table) -> BTreeSet<String> {
    table.rows.iter().flat_map(|(k, _)| k.clone()).collect()
}

/// The object's keys against the table's: none undocumented, none documented that is missing
/// unless the row allows it.
pub fn same_keys(what: &str, value: &serde_json::Value, table: &Table) {
    let keys: BTreeSet<String> =
        value.as_object().unwrap_or_else(|| panic!("{what} is not an object")).keys().cloned().collect();
    let documented = names(table);
    let undocumented: Vec<&String> = keys.difference(&documented).collect();
    assert!(undocumented.is_empty(), "{what}: keys the page does not document: {undocumented:?}");
    for (names, optional) in &table.rows {
        for name in names {
            assert!(*optional || keys.contains(name), "{what}: the page documents `{name}`, the file has {keys:?}");
        }
    }
}

/// Every file the table names exists under `dir`, once `concrete` has replaced its
/// placeholders.
pub fn files_exist(dir: &Path, table: &Table, concrete: &dyn Fn(&str) -> String) {
    for (names, _) in &table.rows {
        for name in names {
            let path = dir.join(concrete(name));
            assert!(path.exists(), "the page names `{name}`; {} is missing", path.display());
        }
    }
}

pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
