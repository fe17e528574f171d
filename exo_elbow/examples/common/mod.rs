//! What the diagnostics share: the folder of `exo reproduce` they read, the method an argument
//! names.
#![allow(dead_code, reason = "each example compiles this module and uses part of it")]

use mtpilco_exo_elbow::{Method, ScenarioConfig};
use std::path::{Path, PathBuf};

/// The method an argument names: `0` or `1` the single-task method on that training task,
/// anything else (`m`) the multi-task one.
pub fn method_arg(arg: Option<&str>) -> Method {
    match arg {
        Some("0") => Method::SingleTask(0),
        Some("1") => Method::SingleTask(1),
        _ => Method::MultiTask,
    }
}

/// The scenario a folder of `exo reproduce` (one seed's) was made with: its `config.toml`.
pub fn config_of(dir: &Path) -> mtpilco_core::Result<mtpilco_core::error::Checked<ScenarioConfig>> {
    ScenarioConfig::bundled_or_file(&dir.join("config.toml").display().to_string())
}

/// A folder of `exo reproduce` and the arguments after it. `--short SCENARIO` (a bundled name
/// or a file) instead reproduces that scenario on the CI budget ([`ScenarioConfig::shorten`])
/// in a fresh temporary folder, which [`Folder`] removes when dropped.
pub fn results_folder(tool: &str) -> mtpilco_core::Result<(Folder, Vec<String>)> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--short") {
        let name = args.get(1).cloned().unwrap_or_else(|| "trajectories".into());
        let config = ScenarioConfig::bundled_or_file(&name)?.change(ScenarioConfig::shorten)?;
        let path = std::env::temp_dir().join(format!("mtpilco-{tool}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        mtpilco_exo_elbow::reproduce(&config, &path, &mut |_| {})?;
        return Ok((Folder { path, temporary: true }, args.split_off(2)));
    }
    let path = PathBuf::from(if args.is_empty() { "results".into() } else { args.remove(0) });
    Ok((Folder { path, temporary: false }, args))
}

/// The folder read, and whether it was made for this run.
pub struct Folder {
    pub path: PathBuf,
    temporary: bool,
}

impl Drop for Folder {
    fn drop(&mut self) {
        if self.temporary {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}
