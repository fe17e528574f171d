//! The conformance suite against the emulator: every rule passes; against the emulator built to
//! break one rule, exactly that rule fails (so each check can fail).

use mtpilco_exo_elbow::ExoParams;
use mtpilco_exo_elbow::device::emulator::Emulator;
use mtpilco_exo_elbow::device::faults::FaultPlan;
use mtpilco_exo_elbow::device::firmware::Broken;
use mtpilco_exo_elbow::device::in_process::InProcess;
use mtpilco_exo_elbow::host::conformance::{self, Outcome, Report};

fn run(broken: Option<Broken>) -> Report {
    let mut emulator = Emulator::new(ExoParams::preset("default").unwrap(), FaultPlan::default(), 11).unwrap();
    if let Some(b) = broken {
        emulator = emulator.with_broken(b);
    }
    let mut link = InProcess::new(emulator);
    conformance::run(
        &mut link,
        &format!("in-process emulator{}", broken.map(|b| format!(", broken {b:?}")).unwrap_or_default()),
    )
}

#[test]
fn every_rule_passes_on_the_emulator() {
    let report = run(None);
    eprintln!("{}", report.table());
    for r in &report.results {
        let expected = if r.rule == "udp-peer" { Outcome::NotApplicable } else { Outcome::Pass };
        assert_eq!(r.outcome, expected, "{}: {}", r.rule, r.figure);
    }
    assert_eq!(report.results.len(), conformance::rules().len());
}

/// Each broken mode and the one rule it breaks.
const BROKEN: &[(Broken, &str)] = &[
    (Broken::HostChoosesSession, "session-replay"),
    (Broken::HelloWhileLive, "hello-while-live"),
    (Broken::SessionZero, "session-zero"),
    (Broken::SessionNotForgotten, "session-fresh"),
    (Broken::Sequence, "sequence"),
    (Broken::TtlOneTick, "ttl"),
    (Broken::TtlZero, "ttl-zero"),
    (Broken::HostTime, "host-time"),
    (Broken::Cap, "cap"),
    (Broken::Slew, "slew"),
    (Broken::RangeOfMotion, "range-of-motion"),
    (Broken::WatchdogOnlyArmed, "watchdog-start"),
    (Broken::WatchdogLate, "watchdog-latch"),
    (Broken::ConfigValidity, "config-validity"),
    (Broken::Ack, "acknowledgements"),
    (Broken::ArmChecks, "arm-checks"),
    (Broken::ClearWithCause, "clear-with-cause"),
    (Broken::FaultEstop, "fault-estop"),
    (Broken::FaultOverPressure, "fault-over-pressure"),
    (Broken::FaultEncoder, "fault-encoder"),
    (Broken::FaultSupply, "fault-supply"),
    (Broken::FaultReset, "fault-reset"),
    (Broken::FaultConfig, "fault-config"),
    (Broken::Crc, "malformed-crc"),
    (Broken::Version, "malformed-version"),
    (Broken::Length, "malformed-length"),
    (Broken::UnknownType, "malformed-type"),
    (Broken::Resync, "malformed-framing"),
];

#[test]
fn each_broken_mode_fails_exactly_the_rule_it_breaks() {
    let mut wrong = vec![];
    for &(broken, rule) in BROKEN {
        let report = run(Some(broken));
        let failed = report.failed();
        eprintln!("{broken:?}: failed {failed:?}");
        if failed != [rule] {
            wrong.push(format!("{broken:?}: failed {failed:?}, expected [{rule}]\n{}", report.table()));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn every_rule_has_a_broken_mode() {
    let named: Vec<&str> = BROKEN.iter().map(|b| b.1).collect();
    for (rule, _) in conformance::rules() {
        // The peer binding is a UDP rule: its broken mode is tested over UDP.
        assert!(rule == "udp-peer" || named.contains(&rule), "{rule} has no broken mode");
    }
}
