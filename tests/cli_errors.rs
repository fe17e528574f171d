//! A user's error on the command line is a message, not a crash: the error and its causes on
//! standard error, exit status 1, and no backtrace whatever `RUST_BACKTRACE` says.

mod common;

#[test]
fn a_config_error_prints_its_chain_and_no_backtrace() {
    let dir = std::env::temp_dir().join(format!("mtpilco-cli-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("bad.toml");
    std::fs::write(&config, "[problem]\ntype = \"no-such-problem\"\n").unwrap();
    let out = std::process::Command::new(common::bin())
        .arg("learn")
        .arg(&config)
        .arg("--out")
        .arg(dir.join("out"))
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.starts_with("Error: ") && err.contains("bad.toml") && err.contains("no-such-problem"), "{err}");
    assert!(!err.to_lowercase().contains("backtrace"), "a backtrace was printed:\n{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
