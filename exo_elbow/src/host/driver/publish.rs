//! The driver's telemetry: an event after every tick's exchange (what the pages draw), the
//! supervisor's latched fault the tick it latches, and the operator's stop heeded at every tick.
//! Nothing here waits: [`Telemetry::publish`] hands the event on and returns.

use super::*;
use crate::host::console::Operator;
use crate::host::telemetry::{Event, FaultEvent, Phase, PhaseEvent, Telemetry, TickEvent, wall_ms};
use crate::host::trial_loop::TickNote;
use crate::trial::reference::{Reference, reference};
use std::sync::Arc;

/// Who watches the driver, and what the trial loop told it of the tick running.
#[derive(Default)]
pub(super) struct Watch {
    telemetry: Option<Arc<Telemetry>>,
    operator: Option<Arc<dyn Operator>>,
    note: Option<TickNote>,
    trial: Option<TrialView>,
    published_fault: Option<String>,
}

/// The trial the ticks belong to: what the subject's reference is.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialView {
    pub task: String,
    pub trial: u32,
    /// The task's amplitude (rad): the reference rises by the display gain times it.
    pub amplitude: f64,
    pub reference: Reference,
}

impl Driver {
    /// Publishes every tick to `telemetry` from now on, and heeds `operator`'s stop at every
    /// tick.
    pub fn attach(&mut self, telemetry: Arc<Telemetry>, operator: Option<Arc<dyn Operator>>) {
        self.watch.telemetry = Some(telemetry);
        self.watch.operator = operator;
    }

    /// Publishes `event` if anybody watches.
    pub fn publish(&self, event: Event) {
        if let Some(t) = &self.watch.telemetry {
            t.publish(event);
        }
    }

    /// Publishes the wearer's phase of trial `trial` of `task`.
    pub fn publish_phase(&self, phase: Phase, task: &str, trial: u32, go_in: Option<f64>) {
        self.publish(Event::Phase(PhaseEvent {
            phase,
            task: task.into(),
            trial,
            go_in,
            host_time: self.transport.now(),
            wall_ms: wall_ms(),
        }));
    }

    /// The trial the next ticks belong to (none: between trials).
    pub fn show_trial(&mut self, view: Option<TrialView>) {
        self.watch.trial = view;
    }

    pub(super) fn note_tick(&mut self, note: TickNote) {
        self.watch.note = Some(note);
    }

    /// The operator's stop: the supervisor latches and vents (once; a fault already latched
    /// keeps the device vented). The fault, the tick it latches.
    pub(super) fn heed_operator(&mut self) -> Option<crate::safety::supervisor::Fault> {
        if self.watch.operator.as_ref().is_some_and(|o| o.stopping())
            && self.supervisor.state() != SupervisorState::FaultLatched
        {
            self.supervisor.operator_stop();
            return Some(crate::safety::supervisor::Fault::OperatorStop);
        }
        None
    }

    /// The tick's event (after its exchange), and the fault the supervisor latched or cleared.
    pub(super) fn publish_tick(&mut self, late: bool, clamped: f64) {
        let Some(telemetry) = self.watch.telemetry.clone() else { return };
        let now = self.transport.now();
        let wall = wall_ms();
        let latched = self.supervisor.latched().cloned();
        let cause = latched.as_ref().map(|f| f.to_string());
        if cause != self.watch.published_fault {
            match &latched {
                Some(f) => telemetry.publish(Event::Fault(FaultEvent {
                    cause: f.to_string(),
                    hard: f.is_hard(),
                    host_time: now,
                    wall_ms: wall,
                })),
                None => telemetry.publish(Event::Cleared { host_time: now, wall_ms: wall }),
            }
            self.watch.published_fault = cause;
        }
        let note = self.watch.note.take();
        let trial_time = note.map(|n| n.trial_time);
        let reference_deg = match (&self.watch.trial, trial_time) {
            (Some(v), Some(t)) => Some(reference(&v.reference, v.amplitude, t).0.to_degrees()),
            _ => None,
        };
        if let (Some(v), Some(t)) = (&self.watch.trial, trial_time)
            && (0.0..TICK - 1e-9).contains(&t)
        {
            self.publish_phase(Phase::Go, &v.task.clone(), v.trial, Some(0.0));
        }
        let (angle, velocity, p_applied, p_measured, status, faults, device_time_us) = match &self.latest {
            Some((b, _)) => (
                protocol::angle_from_wire(b.angle),
                protocol::angle_from_wire(b.velocity),
                protocol::pressure_from_wire(b.p_applied),
                protocol::pressure_from_wire(b.p_measured),
                b.status,
                b.faults,
                b.device_time_us,
            ),
            None => (0.0, 0.0, 0.0, 0.0, 0, 0, 0),
        };
        telemetry.publish(Event::Tick(TickEvent {
            host_time: now,
            wall_ms: wall,
            device_time_us,
            angle_deg: angle.to_degrees(),
            velocity_deg_s: velocity.to_degrees(),
            trial_time,
            reference_deg,
            p_commanded: note.and_then(|n| n.commanded),
            p_clamped: clamped,
            p_applied,
            p_measured,
            emg_pct: note.map(|n| n.emg_pct),
            emg_quality: self.supervisor.emg_quality(),
            supervisor: self.supervisor.state(),
            device_status: status,
            device_faults: if faults == 0 { String::new() } else { fault::names(faults) },
            late,
            late_ticks: self.timing.overruns,
            round_trip_ms: self.timing.command_to_apply.last().map(|s| s * 1e3),
            lost_last_second: self.lost_at.len() as u32,
        }));
    }
}
