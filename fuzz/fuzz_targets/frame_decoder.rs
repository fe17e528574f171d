//! The frame decoder and the device's receiving side on arbitrary bytes: no panic, no
//! overrun, and every frame it yields re-encodes to bytes that decode to the same frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mtpilco_exo_elbow::safety::gate::SequenceGate;
use mtpilco_exo_elbow::wire::protocol::{Decoder, MAX_WIRE, encode};

fuzz_target!(|data: &[u8]| {
    let mut decoder = Decoder::default();
    let mut gate = SequenceGate::default();
    gate.open(0x1234_5678);
    // The first byte chooses the chunking, as reads from a port would split the stream.
    let chunk = 1 + data.first().copied().unwrap_or(0) as usize;
    for part in data.chunks(chunk) {
        decoder.feed(part, |r| match r {
            Ok(frame) => {
                let _ = gate.admit(&frame);
                let mut wire = [0u8; MAX_WIRE];
                let n = encode(&frame, &mut wire);
                let mut again = Decoder::default();
                let mut back = None;
                again.feed(&wire[..n], |r| back = Some(r));
                assert_eq!(back, Some(Ok(frame)));
            }
            Err(e) => gate.counters.count_error(e),
        });
    }
});
