//! Consistent-overhead byte stuffing: a frame body is re-coded without zero bytes, so a 0x00
//! on the wire always ends a frame and a receiver resynchronises on the next one after any
//! corruption. Overhead: one byte per 254 bytes of body, plus the delimiter.

/// Encodes `body` into `out` (no delimiter) and returns the length written, or `None` when
/// `out` is too small (it needs `body.len() + body.len() / 254 + 1` bytes).
pub fn encode(body: &[u8], out: &mut [u8]) -> Option<usize> {
    if out.len() < max_encoded_len(body.len()) {
        return None;
    }
    let mut code_at = 0;
    let mut written = 1;
    let mut code: u8 = 1;
    for &b in body {
        if b == 0 {
            out[code_at] = code;
            code_at = written;
            written += 1;
            code = 1;
        } else {
            out[written] = b;
            written += 1;
            code += 1;
            if code == 0xFF {
                out[code_at] = code;
                code_at = written;
                written += 1;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    Some(written)
}

/// The largest encoding of a body of `n` bytes.
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// Why a received frame is not COBS.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CobsError {
    /// A zero byte inside the frame, or a code that points past its end.
    Malformed,
    /// The decoded body does not fit the buffer.
    TooLong,
}

/// Decodes one frame (without its delimiter) into `out`; returns the body length.
pub fn decode(frame: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    let mut read = 0;
    let mut written = 0;
    while read < frame.len() {
        let code = frame[read] as usize;
        if code == 0 || read + code > frame.len() {
            return Err(CobsError::Malformed);
        }
        read += 1;
        for _ in 1..code {
            let b = frame[read];
            if b == 0 {
                return Err(CobsError::Malformed);
            }
            *out.get_mut(written).ok_or(CobsError::TooLong)? = b;
            written += 1;
            read += 1;
        }
        if code != 0xFF && read < frame.len() {
            *out.get_mut(written).ok_or(CobsError::TooLong)? = 0;
            written += 1;
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(body: &[u8]) {
        let mut enc = vec![0u8; max_encoded_len(body.len())];
        let n = encode(body, &mut enc).unwrap();
        assert!(!enc[..n].contains(&0), "{body:?} encoded with a zero");
        let mut dec = vec![0u8; body.len()];
        assert_eq!(decode(&enc[..n], &mut dec), Ok(body.len()));
        assert_eq!(&dec, body);
    }

    #[test]
    fn the_published_examples_and_the_block_boundaries() {
        // Cheshire & Baker's examples.
        let mut enc = [0u8; 8];
        assert_eq!(encode(&[0x00], &mut enc), Some(2));
        assert_eq!(&enc[..2], &[0x01, 0x01]);
        assert_eq!(encode(&[0x11, 0x22, 0x00, 0x33], &mut enc), Some(5));
        assert_eq!(&enc[..5], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        for n in [0, 1, 253, 254, 255, 256, 508, 509] {
            roundtrip(&vec![7u8; n]);
            roundtrip(&(0..n).map(|i| (i % 3) as u8).collect::<Vec<_>>());
        }
    }

    #[test]
    fn rejects_what_no_encoder_writes() {
        let mut out = [0u8; 4];
        assert_eq!(decode(&[0x05, 1, 2], &mut out), Err(CobsError::Malformed));
        assert_eq!(decode(&[0x02, 0], &mut out), Err(CobsError::Malformed));
        assert_eq!(decode(&[0x00], &mut out), Err(CobsError::Malformed));
        assert_eq!(decode(&[0x06, 1, 2, 3, 4, 5], &mut out), Err(CobsError::TooLong));
    }
}
