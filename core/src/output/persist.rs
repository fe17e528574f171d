//! Durable writes: every file a session or a report writes goes to a temporary file in the
//! same folder, is synced, renamed over the old one, and the folder is synced, so a crash or a
//! power cut leaves either the old file or the new one, never half of one.

use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` durably, creating its folder; errors name the file.
pub fn write_durably(path: &Path, bytes: &[u8]) -> Result<()> {
    write_durably_with(path, &mut |tmp| {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)
    })
}

/// Durably writes `path` with a writer that only knows how to write a whole file at a path
/// (a plotting backend, say): `write` makes a temporary file beside it (hidden, with the same
/// extension, so format detection still works), which is then synced and renamed over
/// `path`. Errors name the file.
pub fn write_durably_with(path: &Path, write: &mut dyn FnMut(&Path) -> std::io::Result<()>) -> Result<()> {
    let err = |e: std::io::Error| Error::Invalid {
        what: path.display().to_string(),
        reason: format!("could not be written: {e}"),
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(err)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{ext}"));
    write(&tmp).map_err(err)?;
    std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)?;
    // The rename itself is durable once the folder is synced.
    if let Ok(d) = std::fs::File::open(dir) {
        d.sync_all().map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_whole_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("mtpilco-persist-{}", std::process::id()));
        let path = dir.join("a/b.txt");
        write_durably(&path, b"first").unwrap();
        write_durably(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.join("a")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("b.txt")]);
        // A folder that is a file: the error names the path.
        let e = write_durably(&path.join("c"), b"x").unwrap_err().to_string();
        assert!(e.contains("b.txt/c"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
