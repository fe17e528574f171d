//! The tutorial's shell commands, run as the book writes them: every line of every `sh` block
//! of the C tutorial (book/src/plugin.md), in order, in a fresh folder that sees the
//! repository's `plugins/` (`cargo run --release --` is the binary cargo built for the tests).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `sh` blocks' lines of the section of `page` that starts with `heading`.
fn shell_lines(page: &str, heading: &str) -> Vec<String> {
    let section = page.split(heading).nth(1).unwrap_or_else(|| panic!("no section `{heading}`"));
    let section = section.split("\n## ").next().unwrap_or(section);
    let mut lines = vec![];
    let mut in_block = false;
    for line in section.lines() {
        match line.trim() {
            "```sh" => in_block = true,
            "```" => in_block = false,
            l if in_block && !l.is_empty() => lines.push(l.to_string()),
            _ => {}
        }
    }
    lines
}

#[test]
fn the_c_tutorials_commands_run_as_written() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let page = std::fs::read_to_string(root.join("book/src/plugin.md")).unwrap();
    let lines = shell_lines(&page, "## Tutorial: a system written in C");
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
