//! The conformance suite: every rule the hardware chapter states for a device, run against any
//! device on a link (the emulator, a lab's firmware), each with a pass or fail and the figure
//! it measured. Run it with nobody wearing the device: it arms it and pressurises the muscle.
//!
//! Rules whose cause is physical (an E-stop pressed, an encoder failing, the supply lost)
//! need the device to be made to have that cause: a [`DeviceLink`] says whether it can (the
//! in-process emulator injects it; an operator at the terminal can be asked), and a rule it
//! cannot run is reported as not run, never as passed.

mod probe;
mod rules;

pub use probe::Probe;
use serde::{Deserialize, Serialize};

use crate::host::transport::Transport;

/// A device under test: its link, and how (or whether) a fault's cause can be brought about.
pub trait DeviceLink {
    fn transport(&mut self) -> &mut dyn Transport;
    /// The link's clock (s).
    fn now(&self) -> f64;
    /// Brings about (`present`) or removes the cause of the fault bit `bit` (a
    /// [`crate::wire::protocol::fault`] bit); `Err` says what would have to be done by hand.
    /// The rule then watches the device for a while, so an operator has time to act.
    fn cause(&mut self, bit: u32, present: bool) -> Result<(), String>;
    /// The device's UDP address, when the link is UDP (for the second-peer rule).
    fn udp_address(&self) -> Option<std::net::SocketAddr> {
        None
    }
}

/// A device on a serial or UDP link. A physical cause is asked of the operator at the terminal
/// when there is one (the rule then watches for up to 10 s); without one, the rule is not run.
pub struct OnLink {
    pub transport: Box<dyn Transport>,
    pub operator: bool,
    pub udp: Option<std::net::SocketAddr>,
}

/// What an operator does to bring about (or remove) the cause of `bit`.
pub fn instruction(bit: u32, present: bool) -> Result<&'static str, String> {
    use crate::wire::protocol::fault;
    Ok(match (bit, present) {
        (fault::ESTOP, true) => "press the E-stop and keep it pressed",
        (fault::ESTOP, false) => "release the E-stop",
        (fault::OVER_PRESSURE, true) => {
            "raise the muscle's pressure more than 0.05 MPa above the configured 0.3 MPa (the regulator's bypass)"
        }
        (fault::OVER_PRESSURE, false) => "bring the pressure back below 0.3 MPa",
        (fault::ENCODER, true) => "unplug the joint encoder",
        (fault::ENCODER, false) => "plug the joint encoder back in",
        (fault::SUPPLY, true) => "close the supply valve",
        (fault::SUPPLY, false) => "open the supply valve",
        (fault::RESET, true) => "reset the device with its reset button (not its power)",
        (fault::RANGE_OF_MOTION, true) => "move the forearm more than 15° up from where it rests",
        (fault::RANGE_OF_MOTION, false) => "bring the forearm back to rest",
        (fault::RESET | fault::CONFIG, false) => "",
        (fault::CONFIG, true) => {
            return Err(
                "a corrupted configuration cannot be made by hand: the firmware's own tests must show it".into()
            );
        }
        (other, _) => return Err(format!("no known cause for fault bit 0x{other:x}")),
    })
}

impl DeviceLink for OnLink {
    fn transport(&mut self) -> &mut dyn Transport {
        self.transport.as_mut()
    }
    fn now(&self) -> f64 {
        self.transport.now()
    }
    fn cause(&mut self, bit: u32, present: bool) -> Result<(), String> {
        let what = instruction(bit, present)?;
        if what.is_empty() {
            return Ok(());
        }
        if !self.operator {
            return Err(format!("{what} (run with --operator)"));
        }
        eprintln!("operator: {what}");
        Ok(())
    }
    fn udp_address(&self) -> Option<std::net::SocketAddr> {
        self.udp
    }
}

/// What a rule came to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    Pass,
    Fail,
    /// The rule needs a cause this link cannot bring about, or an earlier rule's failure.
    NotRun,
    /// The rule is about another kind of link (UDP's peer binding on a serial line).
    NotApplicable,
}

/// One row of the table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RuleResult {
    pub rule: String,
    pub statement: String,
    pub outcome: Outcome,
    /// What was measured (or why it was not run).
    pub figure: String,
}

/// The suite's report.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    pub device: String,
    pub results: Vec<RuleResult>,
}

impl Report {
    /// Whether no rule failed.
    pub fn passed(&self) -> bool {
        self.results.iter().all(|r| r.outcome != Outcome::Fail)
    }

    /// The rules that failed.
    pub fn failed(&self) -> Vec<&str> {
        self.results.iter().filter(|r| r.outcome == Outcome::Fail).map(|r| r.rule.as_str()).collect()
    }

    /// The table: rule, outcome, figure.
    pub fn table(&self) -> String {
        let width = self.results.iter().map(|r| r.rule.len()).max().unwrap_or(4).max(4);
        let mut out = format!("conformance of {}\n{:<width$}  result          figure\n", self.device, "rule");
        for r in &self.results {
            let outcome = match r.outcome {
                Outcome::Pass => "pass",
                Outcome::Fail => "FAIL",
                Outcome::NotRun => "not run",
                Outcome::NotApplicable => "not applicable",
            };
            out.push_str(&format!("{:<width$}  {outcome:<14}  {}\n", r.rule, r.figure));
        }
        let count = |o: Outcome| self.results.iter().filter(|r| r.outcome == o).count();
        out.push_str(&format!(
            "{} rules: {} pass, {} fail, {} not run, {} not applicable\n",
            self.results.len(),
            count(Outcome::Pass),
            count(Outcome::Fail),
            count(Outcome::NotRun),
            count(Outcome::NotApplicable)
        ));
        out
    }
}

/// The rules, in the order they run: name and statement.
pub fn rules() -> Vec<(&'static str, &'static str)> {
    rules::RULES.iter().map(|r| (r.name, r.statement)).collect()
}

/// Runs every rule against `link` (called `device` in the report). A rule that leaves the device
/// faulted does not spoil the next: each starts a session of its own and clears what is latched.
pub fn run(link: &mut dyn DeviceLink, device: &str) -> Report {
    let mut probe = Probe::new(link);
    let mut results = vec![];
    for rule in rules::RULES {
        let (outcome, figure) = match (rule.check)(&mut probe) {
            Ok(rules::Verdict::Pass(f)) => (Outcome::Pass, f),
            Ok(rules::Verdict::Fail(f)) => (Outcome::Fail, f),
            Ok(rules::Verdict::NotRun(f)) => (Outcome::NotRun, f),
            Ok(rules::Verdict::NotApplicable(f)) => (Outcome::NotApplicable, f),
            Err(e) => (Outcome::Fail, e),
        };
        results.push(RuleResult { rule: rule.name.into(), statement: rule.statement.into(), outcome, figure });
        // Whatever the rule left: vented, and the session ended.
        let _ = probe.close();
    }
    Report { device: device.into(), results }
}
