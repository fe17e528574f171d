//! A disk that fills up mid-session: the session stops with an error naming the file it could
//! not write, leaves every file whole, and once there is space again the same command
//! continues to exactly the policy and trials of a run that never ran short.
//!
//! The small disk is a tmpfs in a mount namespace of the test's own (`unshare -m`, as CI runs
//! as root), grown in place with `mount -o remount` so that the session's files stay.

use std::path::{Path, PathBuf};
use std::process::Command;

fn files(dir: &Path, base: &Path, out: &mut std::collections::BTreeMap<PathBuf, Vec<u8>>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.file_name().unwrap().to_string_lossy().starts_with('.') {
            continue;
        }
        if path.is_dir() {
            files(&path, base, out);
        } else {
            out.insert(path.strip_prefix(base).unwrap().to_path_buf(), std::fs::read(&path).unwrap());
        }
    }
}

fn tree(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = Default::default();
    files(dir, dir, &mut out);
    out
}

#[test]
fn a_full_disk_stops_the_session_naming_the_file_and_it_resumes_losing_nothing() {
    let root = std::env::temp_dir().join(format!("mtpilco-disk-full-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("disk")).unwrap();
    let config = root.join("cartpole.toml");
    let text = mtpilco::registry().config("cartpole").unwrap().1.replace("iterations = 15", "iterations = 4");
    std::fs::write(&config, text.replace("max_iters = 300", "max_iters = 30")).unwrap();
    let bin = env!("CARGO_BIN_EXE_mtpilco");
    let reference = root.join("reference");
    let out = Command::new(bin).arg("learn").arg(&config).args(["--quiet", "--out"]).arg(&reference).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A disk of half what the whole session writes (in 4 KiB pages).
    let total: usize = tree(&reference).values().map(|b| b.len().div_ceil(4096) * 4096 + 4096).sum();
    let small = (total / 2).div_ceil(4096) * 4096;
    let script = r#"
set -u
mount -t tmpfs -o size="$SMALL" tmpfs "$DISK" || exit 90
"$BIN" learn "$CONFIG" --quiet --out "$DISK/s" 2> "$ROOT/first.err"; echo $? > "$ROOT/first.rc"
cp -r "$DISK/s" "$ROOT/at-full"
mount -o remount,size=64m "$DISK" || exit 91
"$BIN" learn "$CONFIG" --quiet --out "$DISK/s" 2> "$ROOT/second.err"; echo $? > "$ROOT/second.rc"
cp -r "$DISK/s" "$ROOT/after"
"#;
    let status = Command::new("unshare")
        .args(["-m", "sh", "-c", script])
        .env("SMALL", small.to_string())
        .env("DISK", root.join("disk"))
        .env("BIN", bin)
        .env("CONFIG", &config)
        .env("ROOT", &root)
        .status()
        .expect("unshare runs (util-linux)");
    assert!(status.success(), "the tmpfs could not be mounted or grown: {status}");
    let read = |name: &str| std::fs::read_to_string(root.join(name)).unwrap();
    // The first run stopped with an error naming a file of the session folder.
    assert_ne!(read("first.rc").trim(), "0", "a session on a {small}-byte disk did not run short");
    let err = read("first.err");
    assert!(err.contains("/disk/s/") && err.contains("No space left on device"), "{err}");
    // What it left is whole and agrees with the reference, file for file.
    let (at_full, reference_files) = (tree(&root.join("at-full")), tree(&reference));
    for (name, bytes) in &at_full {
        let kept = name.starts_with("trials") || name.ends_with("experiment.toml");
        if kept {
            assert!(reference_files.get(name) == Some(bytes), "{} differs from the reference", name.display());
        }
    }
    assert!(at_full.keys().any(|n| n.starts_with("trials")), "no trial was on disk when it ran short");
    // With space again, the same command ends where the reference ended.
    assert_eq!(read("second.rc").trim(), "0", "{}", read("second.err"));
    let after = tree(&root.join("after"));
    for file in ["policy.json", "checkpoint.json"] {
        let name = PathBuf::from(file);
        assert!(after.get(&name) == reference_files.get(&name), "{file} differs after the disk was full");
    }
    // The iteration the disk ran short in is logged again when it is done again.
    let log = |d: &Path| serde_json::to_value(mtpilco::core::learn::experiment::read_log(d).unwrap()).unwrap();
    assert_eq!(log(&root.join("after")), log(&reference));
    let trials = |t: &std::collections::BTreeMap<PathBuf, Vec<u8>>| {
        t.iter().filter(|(n, _)| n.starts_with("trials")).map(|(n, b)| (n.clone(), b.clone())).collect::<Vec<_>>()
    };
    assert!(trials(&after) == trials(&reference_files), "the trials differ after the disk was full");
    eprintln!(
        "disk of {small} B ran short after {} trials: {}",
        trials(&at_full).len(),
        err.lines().find(|l| l.contains("No space")).unwrap_or_default()
    );
    std::fs::remove_dir_all(&root).ok();
}
