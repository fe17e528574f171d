//! `mtpilco sweep`: a plan run on this machine merges to what `exo reproduce --seeds` writes,
//! value for value; killed at random moments and restarted, to the same; on the one-node Slurm
//! cluster `.ci/slurm-up` starts, to the same again, one core per task, a failed array task
//! reported and resubmitted.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{bin, mtpilco, text};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mtpilco-sweep-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A summary without its wall times (the only figures that differ between machines and runs).
fn summary(path: &Path) -> serde_json::Value {
    fn strip(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(m) => {
                m.into_iter().filter(|(k, _)| k != "wall_s").map(|(k, v)| (k, strip(v))).collect()
            }
            serde_json::Value::Array(a) => a.into_iter().map(strip).collect(),
            other => other,
        }
    }
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    strip(serde_json::from_str(&text).unwrap())
}

/// Every merged summary under `dir/merged`, by its path below it.
fn merged(dir: &Path) -> Vec<(PathBuf, serde_json::Value)> {
    let mut out = vec![];
    for scenario in std::fs::read_dir(dir.join("merged")).unwrap() {
        for variant in std::fs::read_dir(scenario.unwrap().path()).unwrap() {
            let p = variant.unwrap().path();
            out.push((p.strip_prefix(dir).unwrap().to_path_buf(), summary(&p.join("summary.json"))));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn plan(dir: &Path, sweep: &str) {
    std::fs::write(dir.join("sweep.toml"), sweep).unwrap();
    let out = mtpilco(&[
        "sweep",
        "plan",
        dir.join("sweep.toml").to_str().unwrap(),
        "--out",
        dir.join("s").to_str().unwrap(),
        "--no-calibration",
    ]);
    assert!(out.status.success(), "{}", text(&out));
}

const SMALL: &str = "scenarios = [\"weights\", \"trajectories\"]\nsubjects = 2\nshort = true\n";

#[test]
fn a_local_sweep_merges_to_the_summary_of_exo_reproduce_seeds() {
    let dir = scratch("local");
    plan(&dir, SMALL);
    let s = dir.join("s");
    let out = mtpilco(&["sweep", "run", s.to_str().unwrap(), "--local"]);
    assert!(out.status.success(), "{}", text(&out));
    // Both from each scenario's own first seed (weights 1, trajectories 2).
    for scenario in ["weights", "trajectories"] {
        let config = mtpilco_exo_elbow::ScenarioConfig::bundled(scenario).unwrap().change(|c| c.shorten()).unwrap();
        let file = dir.join(format!("{scenario}.toml"));
        std::fs::write(&file, toml::to_string(&*config).unwrap()).unwrap();
        let seeds = dir.join(format!("seeds-{scenario}"));
        let out = mtpilco(&[
            "exo",
            "reproduce",
            "--config",
            file.to_str().unwrap(),
            "--seeds",
            "2",
            "--quiet",
            "--out",
            seeds.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", text(&out));
        assert_eq!(
            summary(&s.join("merged").join(scenario).join("default").join("summary.json")),
            summary(&seeds.join("summary.json")),
            "{scenario}: the merged sweep and exo reproduce --seeds differ"
        );
    }
    let status = mtpilco(&["sweep", "status", s.to_str().unwrap()]);
    assert!(text(&status).contains("4 runs: 4 done, 0 failed"), "{}", text(&status));
    // A run made by another plan, or by another version of mtpilco: the merge names it.
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.join("sweep.json")).unwrap()).unwrap();
    let done = s.join(plan["runs"][2]["folder"].as_str().unwrap()).join("run-done.json");
    let original = std::fs::read_to_string(&done).unwrap();
    for (field, value, named) in
        [("plan", "deadbeef", "was made by plan deadbeef"), ("version", "0.0.1", "was made by mtpilco 0.0.1")]
    {
        let mut mark: serde_json::Value = serde_json::from_str(&original).unwrap();
        mark[field] = value.into();
        std::fs::write(&done, mark.to_string()).unwrap();
        let out = mtpilco(&["sweep", "merge", s.to_str().unwrap()]);
        assert!(
            !out.status.success() && text(&out).contains("run 2 (") && text(&out).contains(named),
            "{}",
            text(&out)
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_local_sweep_killed_at_random_moments_and_restarted_merges_the_same() {
    use std::os::unix::process::CommandExt;
    let dir = scratch("killed");
    plan(&dir, "scenarios = [\"weights\"]\nsubjects = 3\nshort = true\n[variants]\ntest_repetitions = [1, 2]\n");
    let s = dir.join("s");
    // The same plan, uninterrupted, in another folder: the reference.
    let reference = scratch("killed-reference");
    plan(&reference, "scenarios = [\"weights\"]\nsubjects = 3\nshort = true\n[variants]\ntest_repetitions = [1, 2]\n");
    let out = mtpilco(&["sweep", "run", reference.join("s").to_str().unwrap(), "--local"]);
    assert!(out.status.success(), "{}", text(&out));
    // Killed (the whole process group, as Ctrl-C would) at moments drawn from a fixed seed.
    let mut kills = 0;
    for delay_ms in [250u64, 700, 400, 1100, 300] {
        let mut child = Command::new(bin())
            .args(["sweep", "run", s.to_str().unwrap(), "--local", "-j", "2"])
            .process_group(0)
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        if child.try_wait().unwrap().is_none() {
            // `--`: the negative number is the process group, not an option.
            Command::new("kill").args(["-KILL", "--", &format!("-{}", child.id())]).status().unwrap();
            kills += 1;
        }
        child.wait().ok();
    }
    let out = mtpilco(&["sweep", "run", s.to_str().unwrap(), "--local"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(kills >= 2, "the sweep finished before it could be killed ({kills} kills)");
    let (a, b) = (merged(&s), merged(&reference.join("s")));
    assert_eq!(a.len(), 2);
    assert_eq!(a, b, "killed {kills} times and restarted, the merged summaries differ");
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&reference).ok();
}

#[test]
fn a_sweep_on_slurm_merges_as_locally_with_one_core_per_task_and_a_failed_task_resubmitted() {
    assert!(
        Command::new("sbatch").arg("--version").output().is_ok_and(|o| o.status.success()),
        "this test needs a Slurm cluster: run .ci/slurm-up (root; Debian's slurm-wlm, one node on this machine)"
    );
    let sweep = "scenarios = [\"weights\", \"trajectories\"]\nsubjects = 4\nshort = true\n[variants]\ntest_repetitions = [1, 2]\n";
    let local = scratch("slurm-local");
    plan(&local, sweep);
    let out = mtpilco(&["sweep", "run", local.join("s").to_str().unwrap(), "--local"]);
    assert!(out.status.success(), "{}", text(&out));

    let dir = scratch("slurm");
    plan(&dir, sweep);
    let s = dir.join("s");
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(plan["runs"].as_array().unwrap().len(), 16);
    // Run 5 made to fail: its folder holds another experiment's config, which reproduce refuses.
    let broken = s.join(plan["runs"][5]["folder"].as_str().unwrap());
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("config.toml"), "another = \"experiment\"\n").unwrap();

    let dry = mtpilco(&["sweep", "run", s.to_str().unwrap(), "--slurm", "--dry-run", "--cpus-per-task", "1"]);
    assert!(text(&dry).contains("#SBATCH --array=0-15") && text(&dry).contains("RAYON_NUM_THREADS"), "{}", text(&dry));
    let first = mtpilco(&["sweep", "run", s.to_str().unwrap(), "--slurm", "--cpus-per-task", "1", "--wait"]);
    assert!(!first.status.success(), "{}", text(&first));
    assert!(text(&first).contains("1 runs failed: 5"), "{}", text(&first));
    let status = mtpilco(&["sweep", "status", s.to_str().unwrap()]);
    assert!(text(&status).contains("16 runs: 15 done, 1 failed"), "{}", text(&status));
    assert!(text(&status).contains("run    5 failed"), "{}", text(&status));

    std::fs::remove_file(broken.join("config.toml")).unwrap();
    let again =
        mtpilco(&["sweep", "run", s.to_str().unwrap(), "--slurm", "--failed", "--cpus-per-task", "1", "--wait"]);
    assert!(again.status.success(), "{}", text(&again));
    assert!(text(&again).contains("submitted 1 runs"), "{}", text(&again));
    assert_eq!(merged(&s), merged(&local.join("s")), "the merged summaries of Slurm and --local differ");
    // Inside each task, the process could run on one core.
    for run in plan["runs"].as_array().unwrap() {
        let done = s.join(run["folder"].as_str().unwrap()).join("run-done.json");
        let mark: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&done).unwrap()).unwrap();
        assert_eq!(mark["cores"], 1, "{}", done.display());
    }
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&local).ok();
}
