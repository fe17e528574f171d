//! The book reads from a clone: every file a page includes and every picture it shows is in
//! the repository (the outputs and pictures `book/build.sh` makes are committed, so that
//! `book/build.sh --quick` serves the whole book from them in a minute).

use std::path::{Path, PathBuf};

/// What a page needs from other files: `{{#include FILE[:ANCHOR]}}` and `![...](FILE)`.
fn needs(page: &str) -> Vec<String> {
    let mut out = vec![];
    for part in page.split("{{#include ").skip(1) {
        let target = part.split("}}").next().unwrap_or("");
        out.push(target.split(':').next().unwrap_or("").trim().to_string());
    }
    for part in page.split("](").skip(1) {
        let target = part.split(')').next().unwrap_or("");
        let picture = [".png", ".svg", ".jpg"].iter().any(|e| target.ends_with(e));
        if picture && !target.contains("://") {
            out.push(target.to_string());
        }
    }
    out
}

#[test]
fn every_include_and_picture_of_the_book_is_committed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let src = root.join("book/src");
    let mut missing = vec![];
    let mut checked = 0;
    for entry in std::fs::read_dir(&src).unwrap() {
        let page = entry.unwrap().path();
        if page.extension().is_none_or(|e| e != "md") {
            continue;
        }
        for need in needs(&std::fs::read_to_string(&page).unwrap()) {
            let file: PathBuf = src.join(&need);
            checked += 1;
            let ignored = std::process::Command::new("git")
                .arg("-C")
                .arg(root)
                .args(["check-ignore", "-q"])
                .arg(&file)
                .status()
                .is_ok_and(|s| s.success());
            if !file.exists() || ignored {
                missing.push(format!(
                    "{}: {need}{}",
                    page.file_name().unwrap().to_string_lossy(),
                    if ignored { " (ignored by git)" } else { "" }
                ));
            }
        }
    }
    assert!(checked > 40, "only {checked} includes and pictures found");
    assert!(missing.is_empty(), "the book needs files a clone does not have:\n{}", missing.join("\n"));
}
