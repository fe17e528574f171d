//! The book's reference pages are what the binary says about itself: the command line and
//! every configuration key.

use std::process::Command;

fn page_is_generated(what: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_mtpilco")).args(["reference", what]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let generated = String::from_utf8(out.stdout).unwrap();
    let page = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("book/src/reference-{what}.md"));
    let book = std::fs::read_to_string(&page).unwrap_or_default();
    assert!(
        generated == book,
        "{} is out of date: run `cargo run --release -- reference {what} > book/src/reference-{what}.md`",
        page.display()
    );
}

#[test]
fn the_books_cli_reference_is_the_binarys() {
    page_is_generated("cli");
}

#[test]
fn the_books_configuration_reference_is_the_binarys() {
    page_is_generated("config");
}
