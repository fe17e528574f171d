//! Trials as files Python users read directly: `.npy` arrays and CSV.

use crate::error::{Error, Result};
use crate::system::Trajectory;
use ndarray::Array2;
use ndarray_npy::write_npy;
use std::fmt::Write as _;
use std::path::Path;

fn io(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Invalid { what: format!("export to {}", path.display()), reason: e.to_string() }
}

fn matrix(rows: &[Vec<f64>], what: &str) -> Result<Array2<f64>> {
    let cols = rows.first().map_or(0, |r| r.len());
    if let Some(i) = rows.iter().position(|r| r.len() != cols) {
        return Err(Error::Dimension { what: format!("{what} row {i}"), expected: cols, got: rows[i].len() });
    }
    Array2::from_shape_vec((rows.len(), cols), rows.concat())
        .map_err(|e| Error::Invalid { what: what.into(), reason: e.to_string() })
}

/// Writes `<stem>_states.npy` ((T+1)×D) and `<stem>_controls.npy` (T×F) in `dir`, each
/// durably (a temporary beside it, synced, renamed): a process killed mid-write leaves the old
/// file or none, never a truncated one.
pub fn write_trial_npy(dir: &Path, stem: &str, trial: &Trajectory) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    for (name, rows) in [("states", &trial.states), ("controls", &trial.controls)] {
        let path = dir.join(format!("{stem}_{name}.npy"));
        let m = matrix(rows, name)?;
        crate::output::persist::write_durably_with(&path, &mut |tmp| {
            write_npy(tmp, &m).map_err(std::io::Error::other)
        })?;
    }
    Ok(())
}

/// Writes `<stem>.csv` with columns t, x0…, u0… (the last row has no control).
pub fn write_trial_csv(dir: &Path, stem: &str, trial: &Trajectory) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let d = trial.states.first().map_or(0, |s| s.len());
    let f = trial.controls.first().map_or(0, |u| u.len());
    let mut text = String::from("t");
    (0..d).for_each(|i| write!(text, ",x{i}").expect("writing to a string"));
    (0..f).for_each(|i| write!(text, ",u{i}").expect("writing to a string"));
    text.push('\n');
    for (t, x) in trial.states.iter().enumerate() {
        write!(text, "{}", t as f64 * trial.dt).expect("writing to a string");
        for v in x {
            write!(text, ",{v:?}").expect("writing to a string");
        }
        for i in 0..f {
            match trial.controls.get(t) {
                Some(u) => write!(text, ",{:?}", u[i]),
                None => write!(text, ","),
            }
            .expect("writing to a string");
        }
        text.push('\n');
    }
    crate::output::persist::write_durably(&dir.join(format!("{stem}.csv")), text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray_npy::read_npy;

    #[test]
    fn trials_round_trip_through_npy_and_csv() {
        let trial = Trajectory {
            states: vec![vec![0.1, -2.0], vec![0.3, 1.0 / 3.0], vec![1e-300, 5.5]],
            controls: vec![vec![0.25], vec![-1.5]],
            dt: 0.2,
        };
        let dir = std::env::temp_dir().join(format!("mtpilco-export-{}", std::process::id()));
        write_trial_npy(&dir, "task-0001", &trial).unwrap();
        write_trial_csv(&dir, "task-0001", &trial).unwrap();
        let s: Array2<f64> = read_npy(dir.join("task-0001_states.npy")).unwrap();
        let u: Array2<f64> = read_npy(dir.join("task-0001_controls.npy")).unwrap();
        assert_eq!(s.shape(), &[3, 2]);
        assert_eq!(u.shape(), &[2, 1]);
        assert_eq!(s[[1, 1]], 1.0 / 3.0);
        assert_eq!(u[[1, 0]], -1.5);
        let csv = std::fs::read_to_string(dir.join("task-0001.csv")).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "t,x0,x1,u0");
        assert_eq!(lines.len(), 4);
        let row: Vec<f64> = lines[2].split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(row, vec![0.2, 0.3, 1.0 / 3.0, -1.5]);
        assert!(lines[3].ends_with(','));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
