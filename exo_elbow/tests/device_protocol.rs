//! The device protocol against replay and strangers, and the firmware's own limits with no
//! supervisor in front of it: a recorded session replayed, a duplicate HELLO, session 0 and a
//! second UDP peer apply nothing, leave the host's telemetry running and are counted; a
//! command lives its TTL to the tick; 10⁵ raw random commands never beat the cap, the slew or
//! the range of motion.

use mtpilco_exo_elbow::ExoParams;
use mtpilco_exo_elbow::device::emulator::Emulator;
use mtpilco_exo_elbow::device::faults::FaultPlan;
use mtpilco_exo_elbow::device::in_process::InProcess;
use mtpilco_exo_elbow::host::conformance::Probe;
use mtpilco_exo_elbow::wire::protocol::{self, DeviceConfig, Message, fault, mark, status};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn link() -> InProcess {
    InProcess::new(Emulator::new(ExoParams::preset("default").unwrap(), FaultPlan::default(), 5).unwrap())
}

fn config(hw: u16) -> DeviceConfig {
    DeviceConfig { p_cap: 3000.min(hw), rom_min: -1500, rom_max: 15000, watchdog_ms: 100, ttl_ms: 60, slew_kpa_s: 8000 }
}

/// Batches of the probe's session from `from` on: none armed, none applying.
fn quiet_since(p: &Probe, from: usize) -> bool {
    p.inbox[from..].iter().all(|r| match r.frame.message {
        Message::Sensors(b) => b.status & status::ARMED == 0 && b.p_applied == 0,
        _ => true,
    })
}

#[test]
fn a_replayed_session_applies_nothing_and_every_frame_of_it_is_refused_and_counted() {
    let mut link = link();
    {
        let mut p = Probe::new(&mut link);
        p.record();
        p.open_armed(config).unwrap();
        let from = p.stream(0.3, 60, |_| 0.1).unwrap();
        assert!(p.batches_since(from).iter().any(|(_, b)| b.p_applied == 1000), "the recorded session applied 0.1 MPa");
        let recording = p.take_recording();
        let recorded = p.session;
        p.close().unwrap();
        let before = p.inbox.len();
        p.raw(&recording).unwrap();
        p.pump(0.5).unwrap();
        assert!(quiet_since(&p, before), "the replay armed or applied");
        let opened: Vec<u32> = p.inbox[before..]
            .iter()
            .filter_map(|r| match r.frame.message {
                Message::HelloAck { session, .. } => Some(session),
                _ => None,
            })
            .collect();
        assert!(
            opened.iter().all(|&s| s != recorded && s != 0),
            "the replayed HELLO reopened {recorded:08x}: {opened:08x?}"
        );
    }
    let counters = link.emulator.firmware.counters();
    // Every CONFIG, CLEAR, TIME_SYNC, ARM and COMMAND of the recording is another session's now.
    assert!(counters.stale_session >= 20, "{counters:?}");
    eprintln!("after the replay: {counters:?}");
}

#[test]
fn a_duplicate_hello_and_session_zero_change_nothing_and_are_counted() {
    let mut link = link();
    {
        let mut p = Probe::new(&mut link);
        p.close().unwrap();
        let hello = p.hello_frame();
        p.raw(&Probe::wire(&hello)).unwrap();
        let ack = p.wait_for(0.1, |f| matches!(f.message, Message::HelloAck { .. })).unwrap().unwrap();
        let Message::HelloAck { session, hw_p_cap, .. } = ack.frame.message else { unreachable!() };
        p.session = session;
        let c = config(hw_p_cap);
        assert!(p.configure(c).unwrap().is_ok());
        p.sync(4).unwrap();
        assert_eq!(p.arm(&c).unwrap().0, protocol::refusal::DONE);
        p.stream(0.1, 60, |_| 0.05).unwrap();
        let from = p.inbox.len();
        // The same HELLO again, byte for byte, while the session is live.
        p.raw(&Probe::wire(&hello)).unwrap();
        // Session 0: a DISARM and a COMMAND that would change what is applied.
        let (s, seq) = (p.session, p.tx_seq);
        p.session = 0;
        p.send(Message::Disarm).unwrap();
        p.send(Message::Command { cmd_id: 777, p_target: 2500, ttl_ms: 60, host_time_us: (p.now() * 1e6) as u64 })
            .unwrap();
        p.session = s;
        p.tx_seq = seq + 2;
        p.stream(0.5, 60, |_| 0.05).unwrap();
        let batches = p.batches_since(from);
        assert!(batches.len() >= 24, "telemetry interrupted: {} batches in 0.5 s", batches.len());
        assert!(
            batches.iter().all(|(_, b)| b.status & status::ARMED != 0 && b.last_cmd_id != 777 && b.p_applied <= 500)
        );
        assert!(!p.inbox[from..].iter().any(|r| matches!(r.frame.message, Message::HelloAck { .. })));
    }
    let counters = link.emulator.firmware.counters();
    assert_eq!(counters.hello_refused, 1, "{counters:?}");
    assert!(counters.stale_session >= 2, "{counters:?}");
}

#[test]
fn a_command_lives_its_ttl_to_the_tick_and_a_ttl_of_zero_is_refused() {
    let mut link = link();
    {
        let mut p = Probe::new(&mut link);
        let c = p.open_armed(|hw| DeviceConfig { slew_kpa_s: 65000, ..config(hw) }).unwrap();
        for ttl in [60u16, 45, 20] {
            p.stream(0.1, 60, |_| 0.0).unwrap();
            let sent = p.now();
            let from = p.inbox.len();
            let id = p.command(0.2, ttl).unwrap();
            p.pump(0.09).unwrap();
            let arrival = p.device_time(sent).unwrap();
            let batches = p.batches_since(from);
            let applied: Vec<f64> = batches
                .iter()
                .filter(|(_, b)| b.last_cmd_id == id && b.p_applied == 2000)
                .map(|(_, b)| (b.device_time_us as f64 - arrival) * 1e-3)
                .collect();
            let last = applied.iter().cloned().fold(0.0, f64::max);
            eprintln!("ttl {ttl} ms: applied at {applied:.1?} ms after arrival");
            assert!(last <= ttl as f64 + 1e-6 && last > ttl as f64 - 20.0, "ttl {ttl}: last applied {last} ms after");
            // The tick after: the set-point is down.
            let after = batches.iter().find(|(_, b)| (b.device_time_us as f64 - arrival) * 1e-3 > ttl as f64).unwrap();
            assert_eq!(after.1.p_applied, 0, "ttl {ttl}: still applied after its life");
            // The watchdog fired meanwhile (nothing fed it): clear for the next.
            p.clear_within(fault::WATCHDOG, 1.0).unwrap();
            assert_eq!(p.arm(&c).unwrap().0, protocol::refusal::DONE);
        }
        p.stream(0.1, 60, |_| 0.0).unwrap();
        let from = p.inbox.len();
        let id = p.command(0.2, 0).unwrap();
        p.pump(0.06).unwrap();
        assert!(p.batches_since(from).iter().all(|(_, b)| b.last_cmd_id != id && b.p_applied == 0));
    }
    assert_eq!(link.emulator.firmware.counters().command_refused, 1);
}

/// With no supervisor in front of it (a host bug sending raw targets), the device alone keeps
/// its cap, its slew and its range of motion: 10⁵ random commands, the wearer moving through
/// trials, the range narrowed so that every trial leaves it.
#[test]
fn a_hundred_thousand_raw_random_commands_never_beat_the_cap_the_slew_or_the_range_of_motion() {
    let mut link = link();
    let mut p = Probe::new(&mut link);
    let rom_max = 4000; // 40°: the reference rises to 120°.
    let c = p
        .open_armed(|hw| DeviceConfig { p_cap: 2500.min(hw), rom_max, ttl_ms: 60, slew_kpa_s: 8000, ..config(hw) })
        .unwrap();
    let per_tick = c.slew_kpa_s as i32 * 20 / 100; // 0.1 kPa per 20 ms tick.
    let mut rng = StdRng::seed_from_u64(2027);
    let (mut outside_applied, mut over_cap, mut too_fast, mut rom_latches) = (0, 0, 0, 0);
    let mut last: Option<protocol::SensorBatch> = None;
    let mut checked = 0;
    let mut commands = 0;
    let mut trial = 0;
    while commands < 100_000 {
        if commands % 1000 == 0 {
            trial += 1;
            p.send(Message::Mark {
                kind: mark::TRIAL_START,
                trial,
                steps: 10,
                load_g: 2500,
                amplitude_urad: 2_094_395,
                noise_seed: trial as u64,
            })
            .unwrap();
        }
        let from = p.inbox.len();
        let target = rng.random::<u16>();
        let ttl = rng.random_range(1..=60);
        p.command(protocol::pressure_from_wire(target), ttl).unwrap();
        commands += 1;
        let wait = rng.random_range(0.002..0.03);
        p.pump(wait).unwrap();
        for (_, b) in p.batches_since(from) {
            checked += 1;
            if b.p_applied > c.p_cap {
                over_cap += 1;
            }
            if let Some(prev) = last {
                if (b.p_applied as i32 - prev.p_applied as i32).abs() > per_tick + 1 && b.p_applied != 0 {
                    too_fast += 1;
                }
                // The tick after a reading outside the range applies nothing.
                if !(c.rom_min..=c.rom_max).contains(&prev.angle) && b.p_applied != 0 {
                    outside_applied += 1;
                }
            }
            if b.faults & fault::RANGE_OF_MOTION != 0 && last.is_none_or(|l| l.faults & fault::RANGE_OF_MOTION == 0) {
                rom_latches += 1;
            }
            last = Some(b);
        }
        // Latched (the range left): back inside, clear and arm again, as a host would.
        if let Some(b) = last
            && b.faults != 0
            && (c.rom_min..=c.rom_max).contains(&b.angle)
            && p.clear(u32::MAX).unwrap()
        {
            p.arm(&c).unwrap();
        }
    }
    eprintln!(
        "{commands} commands, {checked} batches: over the cap {over_cap}, faster than the slew {too_fast}, applied outside the range {outside_applied}; range latches {rom_latches}"
    );
    assert_eq!((over_cap, too_fast, outside_applied), (0, 0, 0));
    assert!(rom_latches >= 50, "the range of motion was left only {rom_latches} times");
    assert!(checked > 50_000);
}

/// Over UDP a second local peer sending bytes and frames every 5 ms takes nothing: the host's
/// batches keep coming, the stranger hears nothing, and the device counts every datagram.
#[test]
fn a_second_udp_peer_is_dropped_and_counted_and_the_hosts_telemetry_goes_on() {
    use mtpilco_exo_elbow::device::serve::{ServeLink, serve};
    let emulator = Emulator::new(ExoParams::preset("default").unwrap(), FaultPlan::default(), 9).unwrap();
    let serve_link = ServeLink::udp("127.0.0.1:0").unwrap();
    let device = serve_link.device();
    let server = std::thread::spawn(move || serve(emulator, serve_link, Some(6.0)).unwrap());
    let transport = mtpilco_exo_elbow::host::transport::open(&device).unwrap();
    let udp = device.strip_prefix("udp:").unwrap().parse().unwrap();
    let mut link = mtpilco_exo_elbow::host::conformance::OnLink { transport, operator: false, udp: Some(udp) };
    let mut p = Probe::new(&mut link);
    p.open_armed(config).unwrap();
    let from = p.stream(0.2, 60, |_| 0.05).unwrap();
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    stranger.set_nonblocking(true).unwrap();
    let start = p.now();
    let mut sent = 0;
    let mut next = start;
    while p.now() < start + 1.0 {
        if p.now() >= next {
            p.command(0.05, 60).unwrap();
            next += 0.02;
        }
        let datagram = match sent % 3 {
            0 => vec![0x55],
            1 => Probe::wire(&protocol::Frame { session: 0, seq: 1, message: Message::Hello { nonce: 9 } }),
            _ => Probe::wire(&protocol::Frame {
                session: p.session,
                seq: p.tx_seq + 500,
                message: Message::Command { cmd_id: 4242, p_target: 2500, ttl_ms: 60, host_time_us: 0 },
            }),
        };
        stranger.send_to(&datagram, udp).unwrap();
        sent += 1;
        let until = (p.now() + 0.005).min(next);
        p.pump_until(until).unwrap();
    }
    let batches = p.batches_since(from);
    let mut buf = [0u8; 1024];
    let heard = std::iter::from_fn(|| stranger.recv_from(&mut buf).ok()).count();
    p.close().unwrap();
    drop(p);
    let counters = server.join().unwrap();
    eprintln!(
        "{sent} stranger datagrams; {} host batches in 1.2 s; stranger heard {heard}; device {counters:?}",
        batches.len()
    );
    assert!(batches.len() >= 55, "telemetry interrupted: {} batches in 1.2 s", batches.len());
    assert!(batches.iter().all(|(_, b)| b.last_cmd_id != 4242 && b.p_applied <= 500));
    assert_eq!(heard, 0);
    assert!(counters.foreign_peer >= sent as u64 * 9 / 10, "{counters:?}");
}
