//! The tutorial's shell commands, run as the book writes them: every line of every `sh` block
//! of the C tutorial (book/src/plugin.md, its listings included from book/chapters.sh), in
//! order and in full (the book build runs them in its short mode), in a fresh folder that sees
//! the repository's `plugins/` (`cargo run --release --` is the binary cargo built for the
//! tests).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `sh` blocks' lines of the section of `page` that starts with `heading`, with mdbook's
/// `{{#include FILE:ANCHOR}}` (FILE relative to `page_dir`) replaced by the anchored lines,
/// comments left out.
fn shell_lines(page: &str, page_dir: &Path, heading: &str) -> Vec<String> {
    let section = page.split(heading).nth(1).unwrap_or_else(|| panic!("no section `{heading}`"));
    let section = section.split("\n## ").next().unwrap_or(section);
    let mut lines = vec![];
    let mut in_block = false;
    for line in section.lines() {
        match line.trim() {
            "```sh" => in_block = true,
            "```" => in_block = false,
            l if in_block && l.starts_with("{{#include ") => lines.extend(included(page_dir, l)),
            l if in_block && !l.is_empty() && !l.starts_with('#') => lines.push(l.to_string()),
            _ => {}
        }
    }
    lines
}

/// The non-empty, non-comment lines between `# ANCHOR: name` and `# ANCHOR_END: name` of the
/// file an `{{#include file:name}}` names.
fn included(page_dir: &Path, include: &str) -> Vec<String> {
    let target = include.trim_start_matches("{{#include ").trim_end_matches("}}");
    let (file, anchor) = target.split_once(':').unwrap_or_else(|| panic!("`{include}` names no anchor"));
    let text = std::fs::read_to_string(page_dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let start = format!("# ANCHOR: {anchor}");
    let body = text.split(&start).nth(1).unwrap_or_else(|| panic!("{file} has no anchor {anchor}"));
    let body = body.split(&format!("# ANCHOR_END: {anchor}")).next().unwrap();
    body.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(String::from).collect()
}

#[test]
fn the_c_tutorials_commands_run_as_written() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let page = std::fs::read_to_string(root.join("book/src/plugin.md")).unwrap();
    let lines = shell_lines(&page, &root.join("book/src"), "## Tutorial: a system written in C");
    assert!(lines.len() >= 4, "the tutorial's commands: {lines:?}");
    let dir = std::env::temp_dir().join(format!("mtpilco-book-commands-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(root.join("plugins"), dir.join("plugins")).unwrap();
    let bin = env!("CARGO_BIN_EXE_mtpilco");
    for line in &lines {
        let command = line.replace("cargo run --release --", bin);
        let out = Command::new("bash").arg("-c").arg(&command).current_dir(&dir).output().unwrap();
        assert!(
            out.status.success(),
            "`{line}` failed:\n{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // What the tutorial says is there afterwards.
    for file in ["libspring_mass.so", "runs/spring-mass/checkpoint.json"] {
        assert!(Path::new(&dir.join(file)).exists(), "{file} is missing");
    }
    std::fs::remove_dir_all(&dir).ok();
}
