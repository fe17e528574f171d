//! The book's command-line reference is what the binary says about itself.

use std::process::Command;

#[test]
fn the_books_cli_reference_is_the_binarys() {
    let out = Command::new(env!("CARGO_BIN_EXE_mtpilco")).args(["reference", "cli"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let generated = String::from_utf8(out.stdout).unwrap();
    let page = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("book/src/reference-cli.md");
    let book = std::fs::read_to_string(&page).unwrap_or_default();
    assert!(
        generated == book,
        "{} is out of date: run `cargo run --release -- reference cli > book/src/reference-cli.md`",
        page.display()
    );
}
