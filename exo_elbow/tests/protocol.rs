//! The wire protocol: every message survives encode → decode; the decoder and the sequence gate
//! apply no corrupted, repeated, reordered or foreign command over a million mangled frames,
//! count every one, and resynchronise after garbage and oversize frames.

use mtpilco_exo_elbow::safety::gate::SequenceGate;
use mtpilco_exo_elbow::wire::protocol::{
    self, BATCH_SAMPLES, Decoder, DeviceConfig, Frame, FrameError, MAX_WIRE, Message, SensorBatch,
};
use proptest::prelude::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::collections::HashMap;

/// A message of type `kind % 16` whose fields are taken from `v`.
fn message(kind: u8, v: [u64; 8]) -> Message {
    let w32 = |i: usize| v[i] as u32;
    let w16 = |i: usize| v[i] as u16;
    let config = DeviceConfig {
        p_cap: w16(0),
        rom_min: w32(1) as i32,
        rom_max: w32(2) as i32,
        watchdog_ms: w16(3),
        ttl_ms: w16(4),
        slew_kpa_s: w16(5),
    };
    match kind % 18 {
        0 => Message::Hello { nonce: w32(0) },
        1 => Message::Config(config),
        2 => Message::Arm { config_crc: w32(1) },
        3 => Message::Command { cmd_id: w32(0), p_target: w16(1), ttl_ms: w16(2), host_time_us: v[3] },
        4 => Message::Disarm,
        5 => Message::ClearFault { mask: w32(2) },
        6 => Message::SelfTest { kind: v[0] as u8 },
        7 => Message::TimeSync { t1: v[4] },
        8 => Message::Mark {
            kind: v[0] as u8,
            trial: w32(1),
            steps: w16(5),
            load_g: w16(2),
            amplitude_urad: w32(3),
            noise_seed: v[4],
        },
        9 => Message::Boot { boot_id: w32(0), fw_hash: w32(1) },
        10 => Message::HelloAck {
            nonce: w32(0),
            fw_version: w16(1),
            device_id: w32(2),
            hw_p_cap: w16(3),
            boot_id: w32(4),
            fw_hash: w32(5),
            session: w32(6),
        },
        11 => Message::ConfigAck { config, config_crc: w32(7) },
        12 => {
            let mut emg = [0i32; 2 * BATCH_SAMPLES];
            for (i, e) in emg.iter_mut().enumerate() {
                *e = (v[i % 8].rotate_left(7 * i as u32)) as i32;
            }
            Message::Sensors(SensorBatch {
                sample_counter: w32(0),
                device_time_us: v[1],
                emg_biceps: emg[..BATCH_SAMPLES].try_into().unwrap(),
                emg_triceps: emg[BATCH_SAMPLES..].try_into().unwrap(),
                angle: w32(2) as i32,
                velocity: w32(3) as i32,
                p_measured: w16(4),
                p_applied: w16(5),
                last_cmd_id: w32(6),
                status: w16(7),
                faults: (v[7] >> 32) as u32,
            })
        }
        13 => Message::Fault { code: w32(0), detail: w32(1) },
        14 => Message::SelfTestResult {
            kind: v[0] as u8,
            pass: v[1] & 1 == 1,
            values: [w32(2) as i32, w32(3) as i32, w32(4) as i32, w32(5) as i32],
        },
        15 => Message::TimeSyncReply { t1: v[0], t2: v[1], t3: v[2] },
        16 => Message::Close,
        _ => Message::Ack { kind: v[0] as u8, seq: w32(1), result: v[2] as u8, detail: w32(3) },
    }
}

fn wire(frame: &Frame) -> Vec<u8> {
    let mut out = [0u8; MAX_WIRE];
    let n = protocol::encode(frame, &mut out);
    out[..n].to_vec()
}

fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
    let mut d = Decoder::default();
    let mut out = Vec::new();
    d.feed(bytes, |r| out.push(r));
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    #[test]
    fn every_message_survives_encode_and_decode(kind in 0u8..18, v in any::<[u64; 8]>(), session in any::<u32>(), seq in any::<u32>()) {
        let frame = Frame { session, seq, message: message(kind, v) };
        let bytes = wire(&frame);
        prop_assert!(bytes.len() <= MAX_WIRE);
        prop_assert_eq!(bytes.iter().filter(|&&b| b == 0).count(), 1, "the delimiter is the only zero");
        prop_assert_eq!(decode_all(&bytes), vec![Ok(frame)]);
    }

    #[test]
    fn any_bytes_give_errors_never_a_panic_and_the_next_frame_decodes(garbage in proptest::collection::vec(any::<u8>(), 0..2000), split in 0usize..2000) {
        let frame = Frame { session: 7, seq: 9, message: Message::Disarm };
        let mut bytes = garbage.clone();
        bytes.push(0);
        bytes.extend(wire(&frame));
        // Any chunking of the stream gives the same frames.
        let split = split.min(bytes.len());
        let mut d = Decoder::default();
        let mut out = Vec::new();
        d.feed(&bytes[..split], |r| out.push(r));
        d.feed(&bytes[split..], |r| out.push(r));
        prop_assert_eq!(out.last(), Some(&Ok(frame)));
        prop_assert_eq!(out, decode_all(&bytes));
    }
}

#[test]
fn an_oversize_frame_is_refused_and_the_stream_resynchronises_at_the_next_frame() {
    let good = Frame { session: 1, seq: 2, message: Message::TimeSync { t1: 5 } };
    for extra in [MAX_WIRE, MAX_WIRE + 1, 10 * MAX_WIRE, 100_000] {
        let mut bytes = vec![0x55u8; extra];
        bytes.push(0);
        bytes.extend(wire(&good));
        assert_eq!(decode_all(&bytes), vec![Err(FrameError::Oversize), Ok(good)], "{extra} bytes");
    }
    // A body longer than the protocol allows, correctly stuffed, is refused too.
    let mut body = vec![1u8; protocol::MAX_BODY + 10];
    body[0] = protocol::VERSION;
    let mut enc = vec![0u8; protocol::MAX_BODY + 20];
    let n = mtpilco_exo_elbow::wire::cobs::encode(&body, &mut enc).unwrap();
    enc.truncate(n);
    enc.push(0);
    assert_eq!(decode_all(&enc), vec![Err(FrameError::Oversize)]);
}

#[test]
fn a_wrong_version_length_or_type_is_named() {
    let frame = Frame { session: 1, seq: 1, message: Message::Hello { nonce: 3 } };
    let mut body = [0u8; protocol::MAX_BODY];
    let bytes = wire(&frame);
    let n = mtpilco_exo_elbow::wire::cobs::decode(&bytes[..bytes.len() - 1], &mut body).unwrap();
    let reseal = |mut b: Vec<u8>| {
        let l = b.len();
        let crc = mtpilco_exo_elbow::wire::crc32c::crc32c(&b[..l - 4]);
        b[l - 4..].copy_from_slice(&crc.to_le_bytes());
        protocol::parse_body(&b)
    };
    let mut v3 = body[..n].to_vec();
    v3[0] = 3;
    assert_eq!(reseal(v3), Err(FrameError::Version(3)));
    let mut v1 = body[..n].to_vec();
    v1[0] = 1;
    assert_eq!(reseal(v1), Err(FrameError::Version(1)));
    let mut unknown = body[..n].to_vec();
    unknown[1] = 0x40;
    assert_eq!(reseal(unknown), Err(FrameError::Payload(0x40)));
    let mut long = body[..n].to_vec();
    long[2] = 5;
    assert_eq!(reseal(long), Err(FrameError::Length));
    assert_eq!(protocol::parse_body(&body[..n - 1]), Err(FrameError::Crc));
}

/// What the channel did to one frame.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Fate {
    Intact,
    BitFlips,
    Truncated,
    Duplicated,
    SwappedWithNext,
    ForeignSessionBefore,
    GarbageBefore,
    OversizeBefore,
}

#[test]
fn a_million_mangled_commands_apply_none_corrupted_or_repeated_and_count_every_one() {
    const N: u32 = 1_000_000;
    const SESSION: u32 = 0xC0FF_EE00;
    let mut rng = StdRng::seed_from_u64(2026);
    // Sequence numbers start just below the wrap, so the wrap is crossed mid-stream.
    let first_seq = u32::MAX - 1000;
    let sent: Vec<Frame> = (0..N)
        .map(|i| Frame {
            session: SESSION,
            seq: first_seq.wrapping_add(i),
            message: Message::Command {
                cmd_id: i + 1,
                p_target: rng.random::<u16>() % 8001,
                ttl_ms: 60,
                host_time_us: 20_000 * i as u64,
            },
        })
        .collect();
    let mut fates = vec![Fate::Intact; N as usize];
    let mut stream = Vec::with_capacity(N as usize * 40);
    let mut i = 0usize;
    while i < N as usize {
        let r: f64 = rng.random();
        let fate = match r {
            // The last command arrives intact, so that every loss before it shows as a gap.
            _ if i + 1 == N as usize => Fate::Intact,
            r if r < 0.70 => Fate::Intact,
            r if r < 0.75 => Fate::BitFlips,
            r if r < 0.80 => Fate::Truncated,
            r if r < 0.85 => Fate::Duplicated,
            r if r < 0.90 && i + 1 < N as usize => Fate::SwappedWithNext,
            r if r < 0.95 => Fate::ForeignSessionBefore,
            r if r < 0.975 => Fate::GarbageBefore,
            _ => Fate::OversizeBefore,
        };
        let bytes = wire(&sent[i]);
        match fate {
            Fate::Intact => stream.extend(&bytes),
            Fate::BitFlips => {
                let mut b = bytes.clone();
                let content = b.len() - 1;
                // One to three flips at distinct places (two flips of one bit would undo each other).
                let flips = rng.random_range(1..=3);
                let start = rng.random_range(0..content);
                for k in 0..flips {
                    b[(start + 7 * k) % content] ^= 1 << rng.random_range(0..8);
                }
                stream.extend(&b);
            }
            Fate::Truncated => {
                let keep = rng.random_range(1..bytes.len() - 1);
                stream.extend(&bytes[..keep]);
                stream.push(0);
            }
            Fate::Duplicated => {
                stream.extend(&bytes);
                stream.extend(&bytes);
            }
            Fate::SwappedWithNext => {
                stream.extend(wire(&sent[i + 1]));
                stream.extend(&bytes);
                fates[i + 1] = Fate::Intact;
            }
            Fate::ForeignSessionBefore => {
                let mut foreign = sent[i];
                foreign.session ^= 0x5A5A;
                foreign.seq = foreign.seq.wrapping_add(10);
                stream.extend(wire(&foreign));
                stream.extend(&bytes);
            }
            Fate::GarbageBefore => {
                for _ in 0..rng.random_range(1..64) {
                    stream.push(rng.random_range(1..=255));
                }
                stream.push(0);
                stream.extend(&bytes);
            }
            Fate::OversizeBefore => {
                stream.extend(std::iter::repeat_n(0x33u8, MAX_WIRE + rng.random_range(1..500)));
                stream.push(0);
                stream.extend(&bytes);
            }
        }
        fates[i] = fate;
        i += if fate == Fate::SwappedWithNext { 2 } else { 1 };
    }

    let by_seq: HashMap<u32, (usize, Frame)> = sent.iter().enumerate().map(|(i, f)| (f.seq, (i, *f))).collect();
    let mut gate = SequenceGate::default();
    gate.open(SESSION);
    let mut decoder = Decoder::default();
    let mut applied = vec![false; N as usize];
    let mut last_applied: Option<usize> = None;
    let mut errors = 0u64;
    // Arbitrary chunks, as reads from a serial port return them.
    let mut at = 0;
    while at < stream.len() {
        let end = (at + rng.random_range(1..300)).min(stream.len());
        decoder.feed(&stream[at..end], |r| match r {
            Ok(frame) => {
                if gate.admit(&frame).is_ok() {
                    let (index, original) = by_seq[&frame.seq];
                    assert_eq!(frame, original, "an applied command differs from the one sent");
                    assert!(!applied[index], "command {index} applied twice");
                    assert!(last_applied.is_none_or(|l| index > l), "command {index} applied out of order");
                    applied[index] = true;
                    last_applied = Some(index);
                }
            }
            Err(e) => {
                errors += 1;
                gate.counters.count_error(e);
            }
        });
        at = end;
    }

    let count = |f: Fate| fates.iter().filter(|&&x| x == f).count() as u64;
    let c = gate.counters;
    for (i, fate) in fates.iter().enumerate() {
        let expect_applied = match fate {
            Fate::BitFlips | Fate::Truncated => false,
            // The earlier of a swapped pair arrives after the later one: refused as old.
            Fate::SwappedWithNext => false,
            _ => true,
        };
        assert_eq!(applied[i], expect_applied, "command {i} ({fate:?})");
    }
    let lost = applied.iter().filter(|a| !**a).count() as u64;
    assert_eq!(c.accepted, N as u64 - lost);
    assert_eq!(c.stale_session, count(Fate::ForeignSessionBefore));
    assert_eq!(c.duplicate_or_old, count(Fate::Duplicated) + count(Fate::SwappedWithNext));
    assert!(c.oversize >= count(Fate::OversizeBefore));
    assert!(
        errors
            >= count(Fate::BitFlips)
                + count(Fate::Truncated)
                + count(Fate::GarbageBefore)
                + count(Fate::OversizeBefore)
    );
    // Every command never applied shows as a gap in the sequence.
    assert_eq!(c.gaps, lost);
    eprintln!(
        "{N} commands: {} applied, {lost} lost; decoder errors {errors} (crc {}, framing {}, length {}, oversize {}, payload {}), stale sessions {}, duplicates or old {}, gaps {}",
        c.accepted, c.crc, c.framing, c.length, c.oversize, c.payload, c.stale_session, c.duplicate_or_old, c.gaps
    );
}
