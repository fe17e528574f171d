//! What a receiver accepts: frames of its session with a sequence number newer than the last
//! (serial-number arithmetic, so the wrap at 2³² is seamless). Duplicates, reordered frames and
//! other sessions are refused and counted, never applied twice.

use crate::wire::protocol::{Frame, FrameError};
use serde::{Deserialize, Serialize};

/// Counters of a receiving side, written with every session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct LinkCounters {
    pub accepted: u64,
    pub oversize: u64,
    pub framing: u64,
    pub length: u64,
    pub crc: u64,
    pub version: u64,
    pub payload: u64,
    pub stale_session: u64,
    pub duplicate_or_old: u64,
    /// Frames skipped by sequence gaps (sent by the other side, never received).
    pub gaps: u64,
    /// HELLOs a device refused because a session was live (a duplicate, a replay, a second
    /// host).
    pub hello_refused: u64,
    /// COMMANDs of the session a device refused: a ttl of 0, or a host time stale or ahead.
    pub command_refused: u64,
    /// Datagrams from a peer that is not the live session's, dropped unread (UDP).
    pub foreign_peer: u64,
}

impl LinkCounters {
    /// Counts a frame the decoder refused.
    pub fn count_error(&mut self, e: FrameError) {
        match e {
            FrameError::Oversize => self.oversize += 1,
            FrameError::Framing => self.framing += 1,
            FrameError::Length => self.length += 1,
            FrameError::Crc => self.crc += 1,
            FrameError::Version(_) => self.version += 1,
            FrameError::Payload(_) => self.payload += 1,
        }
    }

    /// Everything refused.
    pub fn refused(&self) -> u64 {
        self.oversize
            + self.framing
            + self.length
            + self.crc
            + self.version
            + self.payload
            + self.stale_session
            + self.duplicate_or_old
            + self.hello_refused
            + self.command_refused
            + self.foreign_peer
    }
}

/// Why a well-formed frame was not accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateRefusal {
    StaleSession { got: u32, expected: u32 },
    DuplicateOrOld { seq: u32, last: u32 },
}

/// The session and sequence check of one direction.
#[derive(Clone, Debug, Default)]
pub struct SequenceGate {
    session: Option<u32>,
    last: Option<u32>,
    pub counters: LinkCounters,
}

impl SequenceGate {
    /// Accepts frames of `session` from now on, the next sequence number being anything.
    pub fn open(&mut self, session: u32) {
        self.session = Some(session);
        self.last = None;
    }

    /// Accepts frames of `session` newer than `seq` from now on (the frame that opened it).
    pub fn open_after(&mut self, session: u32, seq: u32) {
        self.session = Some(session);
        self.last = Some(seq);
    }

    /// Forgets the session (frames are refused until [`SequenceGate::open`]).
    pub fn close(&mut self) {
        self.session = None;
        self.last = None;
    }

    pub fn session(&self) -> Option<u32> {
        self.session
    }

    /// Whether `frame` is new in this session; counts it either way.
    pub fn admit(&mut self, frame: &Frame) -> Result<(), GateRefusal> {
        let expected = self.session.unwrap_or(!frame.session);
        if frame.session != expected || self.session.is_none() {
            self.counters.stale_session += 1;
            return Err(GateRefusal::StaleSession { got: frame.session, expected });
        }
        if let Some(last) = self.last {
            let ahead = frame.seq.wrapping_sub(last) as i32;
            if ahead <= 0 {
                self.counters.duplicate_or_old += 1;
                return Err(GateRefusal::DuplicateOrOld { seq: frame.seq, last });
            }
            self.counters.gaps += (ahead - 1) as u64;
        }
        self.last = Some(frame.seq);
        self.counters.accepted += 1;
        Ok(())
    }
}
