//! The wire format between host and device, shared by both sides and using neither: COBS
//! framing, CRC-32C, and the protocol's headers, payloads and units (`protocol`).

pub mod cobs;
pub mod crc32c;
pub mod protocol;
