//! The tick exchange: one valve command per 20 ms tick from the supervisor, the sensor
//! batches queued for the host, and the driver as the host loop's `TickDevice`.

use super::*;

/// EMG samples the driver holds for the host at most: the newest second.
pub(super) const EMG_BACKLOG: usize = 250;

/// An EMG sample waiting for the host, with the motion its batch reported: a state recorded at
/// that sample takes the angle measured with it, however late the batch came.
#[derive(Clone, Copy, Debug)]
pub(super) struct QueuedSample {
    /// Biceps, triceps (mV).
    pub(super) emg: [f64; 2],
    /// Angle (rad), velocity (rad/s).
    pub(super) motion: [f64; 2],
}

/// Sample `k` of a batch.
pub(super) fn batch_sample(b: &SensorBatch, k: usize) -> QueuedSample {
    QueuedSample {
        emg: [protocol::emg_from_wire(b.emg_biceps[k]), protocol::emg_from_wire(b.emg_triceps[k])],
        motion: [protocol::angle_from_wire(b.angle), protocol::angle_from_wire(b.velocity)],
    }
}

/// Ticks an arm first runs, reading what queued while the host was quiet (60 ms).
pub(super) const CATCH_UP_TICKS: usize = 3;

impl Driver {
    pub(super) fn on_batch(&mut self, b: SensorBatch, now: f64) {
        if let Some(expected) = self.expected_counter {
            let ahead = b.sample_counter.wrapping_sub(expected) as i32;
            if ahead > 0 {
                for _ in 0..(ahead as usize).div_ceil(BATCH_SAMPLES) {
                    self.lost_at.push_back(now);
                }
                // The samples keep their time: the lost ones' places are held by the last
                // batch's, repeated (the envelope hardly tells 20 ms repeated; without them every
                // later window, and the trial's last state, would end a batch late).
                if let Some((last, _)) = &self.latest {
                    let held: Vec<QueuedSample> = (0..BATCH_SAMPLES).map(|k| batch_sample(last, k)).collect();
                    self.samples.extend(held.iter().cycle().take((ahead as usize).min(EMG_BACKLOG)));
                }
            }
        }
        self.expected_counter = Some(b.sample_counter.wrapping_add(BATCH_SAMPLES as u32));
        self.samples.extend((0..BATCH_SAMPLES).map(|k| batch_sample(&b, k)));
        // Never let a backlog grow without bound: keep the newest second.
        while self.samples.len() > EMG_BACKLOG {
            self.samples.pop_front();
        }
        if b.last_cmd_id != self.last_applied_id {
            self.last_applied_id = b.last_cmd_id;
            if let Some(&(_, at)) = self.sent_at.iter().find(|(id, _)| *id == b.last_cmd_id) {
                self.timing.command_to_apply.push(now - at);
            }
        }
        if let Some((_, prev)) = self.latest {
            self.timing.batch_interval.push(now - prev);
        }
        if let Some(sampled) = self.clock.to_host(b.device_time_us) {
            self.timing.device_to_host.push(now - sampled);
        }
        if let Some(w) = &mut self.log {
            let emg: Vec<String> = b.emg_biceps.iter().chain(&b.emg_triceps).map(|v| v.to_string()).collect();
            let line = writeln!(
                w,
                "{now:.6},{},{},{},{},{},{},{},{},{},{}",
                b.sample_counter,
                b.device_time_us,
                b.angle,
                b.velocity,
                b.p_measured,
                b.p_applied,
                b.last_cmd_id,
                b.status,
                b.faults,
                emg.join(",")
            )
            .and_then(|_| w.flush());
            if let Err(e) = line {
                self.link_lost.get_or_insert(format!("cannot write the batch log: {e}"));
            }
        }
        self.latest = Some((b, now));
    }

    /// One tick with the supervisor deciding (no policy): vented or ramping down.
    pub(super) fn idle_tick(&mut self) -> Result<ValveCommand> {
        self.heed_operator();
        let input = self.tick_input(None);
        let v = self.supervisor.tick(&input);
        self.exchange_inner(v.command)?;
        Ok(v.command)
    }

    pub(super) fn tick_input(&mut self, policy: Option<crate::safety::supervisor::PolicyTarget>) -> TickInput {
        let now = self.transport.now();
        while self.lost_at.front().is_some_and(|&t| now - t > 1.0) {
            self.lost_at.pop_front();
        }
        let tick = self.device_tick(false);
        TickInput { now, policy, sensors: Some(tick.reading()), link: tick.link.clone(), late: tick.late }
    }

    /// Sends `command` (or nothing while the watchdog proof starves the device) and waits
    /// until the next absolute tick deadline, reading what arrives.
    pub(super) fn exchange_inner(&mut self, command: ValveCommand) -> Result<bool> {
        if self.feeding {
            self.cmd_id = self.cmd_id.wrapping_add(1);
            let now = self.transport.now();
            let p_target = if command.vent() { 0 } else { protocol::pressure_to_wire(command.mpa()) };
            let msg = Message::Command {
                cmd_id: self.cmd_id,
                p_target,
                ttl_ms: self.config.ttl_ms,
                host_time_us: (now * 1e6) as u64,
            };
            self.send(msg)?;
            // The device slews a falling target as a rising one; a vent is at once.
            if command.vent()
                && self.latest.as_ref().is_some_and(|(b, _)| b.status & status::ARMED != 0 && b.p_applied > 0)
            {
                self.send(Message::Disarm)?;
            }
            self.sent_at.push_back((self.cmd_id, now));
            while self.sent_at.len() > 64 {
                self.sent_at.pop_front();
            }
        }
        let start = self.transport.now();
        if self.feeding && start - self.last_sync >= SYNC_PERIOD {
            self.last_sync = start;
            self.send_time_sync((start * 1e6) as u64, false)?;
        }
        // Absolute deadlines: a late tick does not push the schedule back.
        self.next_tick += TICK;
        if self.next_tick < start - 5.0 * TICK {
            self.next_tick = start + TICK;
        }
        let late = start > self.next_tick;
        self.pump(self.next_tick);
        if self.link_lost.is_some() {
            // A gone link answers at once: the tick still takes its time.
            self.transport.wait_until(self.next_tick);
        }
        let end = self.transport.now();
        self.timing.tick_period.push(end - self.timing.last_tick_end.unwrap_or(end - TICK));
        self.timing.last_tick_end = Some(end);
        if late {
            self.timing.overruns += 1;
        }
        self.publish_tick(late, if command.vent() { 0.0 } else { command.mpa() });
        Ok(late)
    }

    pub(super) fn device_tick(&self, late: bool) -> DeviceTick {
        let mut sample = TickSample::at(0.0, 0.0, 0.0);
        let (mut received_at, mut faults) = (f64::NEG_INFINITY, 0);
        if let Some((b, at)) = &self.latest {
            sample.angle = protocol::angle_from_wire(b.angle);
            sample.velocity = protocol::angle_from_wire(b.velocity);
            sample.pressure = protocol::pressure_from_wire(b.p_measured);
            received_at = *at;
            faults = b.faults;
            if b.status & status::ESTOP != 0 {
                faults |= fault::ESTOP;
            }
        }
        DeviceTick {
            sample,
            received_at,
            device_faults: faults,
            link: LinkHealth { lost: self.link_lost.clone(), lost_last_second: self.lost_at.len() as u32 },
            late,
        }
    }
}

impl TickDevice for Driver {
    fn now(&self) -> f64 {
        self.transport.now()
    }
    fn pre_roll_ticks(&self) -> usize {
        crate::trial::pre_roll_ticks()
    }
    fn latest(&self) -> DeviceTick {
        self.device_tick(false)
    }
    fn supervisor(&mut self) -> &mut SafetySupervisor {
        &mut self.supervisor
    }
    fn policy_answered(&mut self, seconds: f64) {
        self.timing.policy_time.push(seconds);
        // The command of this tick is due before the tick's deadline.
        if self.transport.now() > self.next_tick + TICK {
            self.timing.missed_policy_deadlines += 1;
        }
    }
    fn note(&mut self, note: crate::host::trial_loop::TickNote) {
        self.note_tick(note);
    }
    fn heed_operator(&mut self) -> Option<crate::safety::supervisor::Fault> {
        Driver::heed_operator(self)
    }
    fn exchange(&mut self, command: ValveCommand) -> Result<DeviceTick> {
        let late = self.exchange_inner(command)?;
        let mut t = self.device_tick(late);
        // All that came, up to what a tick carries: a late batch's samples are taken up now.
        let n = self.samples.len().min(TICK_EMG_CAPACITY);
        for s in self.samples.drain(..n) {
            t.sample.push_emg(s.emg, s.motion);
        }
        if let Some((b, at)) = &self.latest {
            let sampled = self.clock.to_host(b.device_time_us).unwrap_or(*at);
            self.timing.sensor_age.push(self.transport.now() - sampled);
        }
        Ok(t)
    }
}
