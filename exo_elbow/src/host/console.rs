//! The operator's side of a device session: who clears a latched fault, and the console's
//! actions (pause before the next trial, stop, clear, mark a trial disturbed). The page only
//! asks; the session decides on its own thread, with the same rules as at the terminal, and
//! the supervisor and the hardware e-stop stay the safety layer: a lost page changes nothing.

use crate::host::telemetry::{ActionEvent, Event, Telemetry, wall_ms};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// What the operator says of a latched fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Clear it (the wearer and the device were checked): then the self-test, then the arm.
    Clear,
    /// End the session.
    Stop,
    /// Not yet: ask again a moment later (the session keeps the link alive meanwhile).
    Wait,
}

/// Who clears a latched fault: a person who has checked the wearer and the device. A trial
/// that finds a fault latched asks before anything is armed; no operator, or no answer, is no.
pub trait Operator: Send + Sync {
    /// What to do with `fault` (what the supervisor latched), now.
    fn decide(&self, fault: &str) -> Decision;
    /// Hold the session before the next trial (the operator paused it).
    fn holding(&self) -> bool {
        false
    }
    /// Stop the session now: the supervisor vents and latches, nothing is armed again.
    fn stopping(&self) -> bool {
        false
    }
    /// A trial starts (`true`) or ended (`false`): marks apply to the trial running.
    fn trial_running(&self, _running: bool) {}
    /// Whether the operator marked the trial running as disturbed (asked once, at its end).
    fn take_disturbed(&self) -> bool {
        false
    }
    /// The session waits for a clear of `fault` (`None`: it no longer does).
    fn awaiting_clear(&self, _fault: Option<&str>) {}
}

/// The operator at the console's page: its actions are flags the session reads between ticks.
pub struct Console {
    telemetry: Arc<Telemetry>,
    paused: AtomicBool,
    stop: AtomicBool,
    clear: AtomicBool,
    awaiting_clear: AtomicBool,
    running: AtomicBool,
    disturbed: AtomicBool,
    /// A replay: there is no device to act on.
    replay: bool,
}

/// The console's actions, as the page names them.
pub const ACTIONS: [&str; 5] = ["pause", "resume", "stop", "clear", "disturbed"];

impl Console {
    pub fn new(telemetry: Arc<Telemetry>) -> Arc<Self> {
        Arc::new(Self::with(telemetry, false))
    }

    /// The console of a replay: every action refused.
    pub fn replay(telemetry: Arc<Telemetry>) -> Arc<Self> {
        Arc::new(Self::with(telemetry, true))
    }

    fn with(telemetry: Arc<Telemetry>, replay: bool) -> Self {
        Self {
            telemetry,
            paused: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            clear: AtomicBool::new(false),
            awaiting_clear: AtomicBool::new(false),
            running: AtomicBool::new(false),
            disturbed: AtomicBool::new(false),
            replay,
        }
    }

    /// The operator asks for `action`: whether it is taken, and what happens now (also
    /// published, so that every page sees it).
    pub fn act(&self, action: &str) -> (bool, String) {
        let (accepted, detail) = self.decide_action(action);
        self.report(action, accepted, &detail);
        (accepted, detail)
    }

    /// Publishes what became of an action (the session reports a clear it had to refuse).
    pub fn report(&self, action: &str, accepted: bool, detail: &str) {
        self.telemetry.publish(Event::Action(ActionEvent {
            action: action.into(),
            accepted,
            detail: detail.into(),
            wall_ms: wall_ms(),
        }));
    }

    fn decide_action(&self, action: &str) -> (bool, String) {
        if self.replay {
            return (false, "a replay: there is no device to act on".into());
        }
        if self.stop.load(Ordering::SeqCst) && action != "stop" {
            return (false, "the session is stopping".into());
        }
        match action {
            "pause" => {
                self.paused.store(true, Ordering::SeqCst);
                (true, "the session holds before the next trial (the trial running, if any, ends first)".into())
            }
            "resume" => {
                let was = self.paused.swap(false, Ordering::SeqCst);
                (was, if was { "the session goes on".into() } else { "the session was not paused".into() })
            }
            "stop" => {
                self.stop.store(true, Ordering::SeqCst);
                (true, "stopping: the supervisor vents and disarms, the session ends".into())
            }
            "clear" => {
                if !self.awaiting_clear.load(Ordering::SeqCst) {
                    return (false, "no latched fault is waiting for a clear".into());
                }
                self.clear.store(true, Ordering::SeqCst);
                (true, "clearing: the device's cause must be gone, then the self-test runs, then the ramp-in".into())
            }
            "disturbed" => {
                if !self.running.load(Ordering::SeqCst) {
                    return (false, "no trial is running".into());
                }
                self.disturbed.store(true, Ordering::SeqCst);
                (true, "the trial running is kept and flagged disturbed in its trial file".into())
            }
            other => (false, format!("{other}: not an action (one of {})", ACTIONS.join(", "))),
        }
    }
}

impl Operator for Console {
    fn decide(&self, _fault: &str) -> Decision {
        if self.stop.load(Ordering::SeqCst) {
            Decision::Stop
        } else if self.clear.swap(false, Ordering::SeqCst) {
            Decision::Clear
        } else {
            Decision::Wait
        }
    }
    fn holding(&self) -> bool {
        self.paused.load(Ordering::SeqCst)
    }
    fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
    fn trial_running(&self, running: bool) {
        if running {
            self.disturbed.store(false, Ordering::SeqCst);
        }
        self.running.store(running, Ordering::SeqCst);
    }
    fn take_disturbed(&self) -> bool {
        self.disturbed.swap(false, Ordering::SeqCst)
    }
    fn awaiting_clear(&self, fault: Option<&str>) {
        if fault.is_none() {
            self.clear.store(false, Ordering::SeqCst);
        }
        self.awaiting_clear.store(fault.is_some(), Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_follow_the_rules_and_are_published() {
        let telemetry = Telemetry::new();
        let seen = Arc::new(std::sync::Mutex::new(vec![]));
        let s = seen.clone();
        telemetry.watch(Box::new(move |e, _| s.lock().unwrap().push(e.clone())));
        let c = Console::new(telemetry);
        assert!(!c.act("clear").0, "nothing latched");
        assert!(!c.act("disturbed").0, "no trial");
        c.awaiting_clear(Some("EMG channel 0: flat line for 0.5 s"));
        assert_eq!(c.decide("x"), Decision::Wait);
        assert!(c.act("clear").0);
        assert_eq!(c.decide("x"), Decision::Clear);
        assert_eq!(c.decide("x"), Decision::Wait, "one clear, once");
        c.trial_running(true);
        assert!(c.act("disturbed").0);
        assert!(c.take_disturbed() && !c.take_disturbed());
        assert!(c.act("pause").0 && c.holding());
        assert!(c.act("resume").0 && !c.holding());
        assert!(!c.act("jump").0);
        assert!(c.act("stop").0 && c.stopping());
        assert_eq!(c.decide("x"), Decision::Stop);
        assert!(!c.act("pause").0, "nothing after a stop");
        assert_eq!(seen.lock().unwrap().len(), 9, "every action published");
        assert!(!Console::replay(Telemetry::new()).act("stop").0);
    }
}
