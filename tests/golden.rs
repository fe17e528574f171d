//! Every golden vector of the original PILCO, from the project's copy (`tests/golden/`) and
//! from every folder in `MTPILCO_GOLDEN_DIR` (colon-separated), must run and agree.

use mtpilco_golden::run_file;
use std::path::{Path, PathBuf};

fn folders() -> Vec<PathBuf> {
    let mut dirs = vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")];
    if let Ok(extra) = std::env::var("MTPILCO_GOLDEN_DIR") {
        dirs.extend(extra.split(':').filter(|s| !s.is_empty()).map(PathBuf::from));
    }
    dirs
}

#[test]
fn golden_vectors_agree_with_the_original() {
    let mut failures = Vec::new();
    let mut files = 0;
    for dir in folders() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("golden folder {}: {e}", dir.display()))
            .map(|e| e.expect("directory entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        entries.sort();
        assert!(!entries.is_empty(), "golden folder {} holds no JSON file", dir.display());
        for path in entries {
            files += 1;
            let shown = path.strip_prefix(env!("CARGO_MANIFEST_DIR")).unwrap_or(&path).display().to_string();
            match run_file(&path) {
                Ok(r) => {
                    println!("golden {shown}: {} cases, max rel err {:.3e}", r.cases, r.max_rel_err);
                    failures.extend(r.failures.into_iter().map(|f| format!("{shown}: {f}")));
                }
                Err(e) => failures.push(format!("{shown}: {e:#}")),
            }
        }
    }
    assert!(files >= 10, "expected the 10 golden files, found {files}");
    assert!(failures.is_empty(), "{} golden mismatches:\n{}", failures.len(), failures.join("\n"));
}
