//! The `[exploration]` table of an experiment: how the initial trials are driven when the
//! problem's own exploration is not wanted — uniform random controls (held for a few steps)
//! or controls prescribed step by step (a chirp, a recorded demonstration, a safe hand-made
//! excitation for hardware). The system still applies its own limits to whatever comes out.

use crate::error::{Error, Result};
use crate::system::{Controller, HeldRandomControls};
use nalgebra::DVector;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// Exploratory controls of the initial trials, named by `type` in `[exploration]`. Core has
/// `uniform` and `prescribed`; a plugin adds one with `#[typetag::serde(name = "…")]` (see
/// `examples/custom_exploration.rs`).
#[typetag::serde(tag = "type")]
pub trait Exploration: Send + Sync + std::fmt::Debug {
    /// Refuses settings that do not fit a system with `control_dim` controls; errors name the
    /// entry (`exploration.<field>`).
    fn validate(&self, control_dim: usize) -> Result<()>;
    /// The controller of initial trial `trial`; `rng` is the session's draw for that trial.
    fn controller(&self, trial: usize, rng: StdRng) -> Box<dyn Controller>;
}

/// `type = "uniform"`: uniform in [−u_max, u_max] per control, each draw held for `hold`
/// control steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Uniform {
    pub u_max: Vec<f64>,
    #[serde(default = "one")]
    pub hold: usize,
}

/// `type = "prescribed"`: `trials[j]` drives initial trial j of every task (the last list
/// drives any later trial): one row of controls per control step, the last row held to the
/// trial's end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prescribed {
    pub trials: Vec<Vec<Vec<f64>>>,
}

fn one() -> usize {
    1
}

fn invalid(what: String, reason: String) -> Error {
    Error::Invalid { what, reason }
}

#[typetag::serde(name = "uniform")]
impl Exploration for Uniform {
    fn validate(&self, control_dim: usize) -> Result<()> {
        let u_max = &self.u_max;
        if u_max.len() != control_dim {
            return Err(invalid(
                "exploration.u_max".into(),
                format!("has {} entries, the system takes {control_dim} controls", u_max.len()),
            ));
        }
        if let Some((i, u)) = u_max.iter().enumerate().find(|(_, u)| !(u.is_finite() && **u > 0.0)) {
            return Err(invalid(format!("exploration.u_max[{i}]"), format!("must be positive, got {u}")));
        }
        crate::error::counts_in_range(&[("exploration.hold", self.hold, 1, 100_000)])
    }

    fn controller(&self, _trial: usize, rng: StdRng) -> Box<dyn Controller> {
        Box::new(HeldRandomControls::new(DVector::from_column_slice(&self.u_max), self.hold, rng))
    }
}

#[typetag::serde(name = "prescribed")]
impl Exploration for Prescribed {
    fn validate(&self, control_dim: usize) -> Result<()> {
        if self.trials.is_empty() {
            return Err(invalid("exploration.trials".into(), "needs at least one trial of controls".into()));
        }
        for (j, rows) in self.trials.iter().enumerate() {
            if rows.is_empty() {
                return Err(invalid(format!("exploration.trials[{j}]"), "has no controls".into()));
            }
            for (k, row) in rows.iter().enumerate() {
                let what = || format!("exploration.trials[{j}][{k}]");
                if row.len() != control_dim {
                    return Err(invalid(what(), format!("has {} controls, the system takes {control_dim}", row.len())));
                }
                if let Some(u) = row.iter().find(|u| !u.is_finite()) {
                    return Err(invalid(what(), format!("is not a finite number ({u})")));
                }
            }
        }
        Ok(())
    }

    fn controller(&self, trial: usize, _rng: StdRng) -> Box<dyn Controller> {
        let rows = &self.trials[trial.min(self.trials.len() - 1)];
        Box::new(PrescribedControls { rows: rows.iter().map(|r| DVector::from_column_slice(r)).collect() })
    }
}

/// The `[exploration]` table of a TOML file (`origin` names it in errors), validated for a
/// system with `control_dim` controls.
pub fn from_toml(text: &str, origin: &str, control_dim: usize) -> Result<Box<dyn Exploration>> {
    #[derive(Deserialize)]
    struct File {
        exploration: Box<dyn Exploration>,
    }
    let file: File = toml::from_str(text).map_err(|e| invalid(origin.to_string(), e.to_string()))?;
    file.exploration.validate(control_dim)?;
    Ok(file.exploration)
}

/// Controls given step by step, the last held.
pub struct PrescribedControls {
    pub rows: Vec<DVector<f64>>,
}

impl Controller for PrescribedControls {
    fn control(&mut self, step: usize, _x: &DVector<f64>) -> DVector<f64> {
        self.rows[step.min(self.rows.len() - 1)].clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn prescribed_controls_follow_their_rows_and_hold_the_last() {
        let e = Prescribed { trials: vec![vec![vec![1.0], vec![-2.0]], vec![vec![5.0]]] };
        e.validate(1).unwrap();
        let x = DVector::zeros(2);
        let mut first = e.controller(0, StdRng::seed_from_u64(1));
        let got: Vec<f64> = (0..4).map(|s| first.control(s, &x)[0]).collect();
        assert_eq!(got, [1.0, -2.0, -2.0, -2.0]);
        // Trials past the list use its last entry.
        assert_eq!(e.controller(3, StdRng::seed_from_u64(1)).control(0, &x)[0], 5.0);
    }

    #[test]
    fn bad_explorations_name_the_entry() {
        let e = Prescribed { trials: vec![vec![vec![1.0, 0.0], vec![f64::NAN, 0.0]]] };
        let msg = e.validate(2).unwrap_err().to_string();
        assert!(msg.contains("exploration.trials[0][1]") && msg.contains("finite"), "{msg}");
        let msg = e.validate(1).unwrap_err().to_string();
        assert!(msg.contains("exploration.trials[0][0]") && msg.contains("the system takes 1"), "{msg}");
        let e = Uniform { u_max: vec![2.0, 0.0], hold: 1 };
        let msg = e.validate(2).unwrap_err().to_string();
        assert!(msg.contains("exploration.u_max[1]"), "{msg}");
        let msg = Uniform { u_max: vec![2.0], hold: 0 }.validate(1).unwrap_err().to_string();
        assert!(msg.contains("exploration.hold"), "{msg}");
        let msg = Prescribed { trials: vec![] }.validate(1).unwrap_err().to_string();
        assert!(msg.contains("exploration.trials"), "{msg}");
    }

    #[test]
    fn a_file_gives_its_table_checked_against_the_system() {
        let text = "[exploration]\ntype = \"uniform\"\nu_max = [10.0]\nhold = 4\n";
        let read = from_toml(text, "e.toml", 1).unwrap();
        assert_eq!(format!("{read:?}"), format!("{:?}", Uniform { u_max: vec![10.0], hold: 4 }));
        let msg = from_toml(text, "e.toml", 2).unwrap_err().to_string();
        assert!(msg.contains("exploration.u_max"), "{msg}");
        let msg = from_toml("[exploraton]\n", "e.toml", 1).unwrap_err().to_string();
        assert!(msg.contains("e.toml") && msg.contains("exploration"), "{msg}");
    }
}
