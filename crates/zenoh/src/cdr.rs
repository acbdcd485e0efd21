//! ROS 2's serialized form of a message: a 4-byte encapsulation header (CDR, little
//! endian) followed by the message in XCDR1, aligned from the end of the header. The
//! encoding itself is `cdr-encoding`'s (serde: fields in declaration order, sequences and
//! strings with a u32 length, `Option` as a u32 0/1 then the value, enums as a u32
//! variant index).

use byteorder::LittleEndian;
use serde::{Serialize, de::DeserializeOwned};

/// The encapsulation header of CDR, little endian (`CDR_LE`), options 0.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why bytes are not a message.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DecodeError {
    /// Fewer than 4 bytes.
    #[error("{0} bytes: too short for a CDR encapsulation header")]
    Short(usize),
    /// Another encoding than CDR little endian.
    #[error("encapsulation {0:02x?} is not CDR little endian (00 01)")]
    Encapsulation([u8; 2]),
    /// The body does not decode as the message.
    #[error("{0}")]
    Body(String),
}

/// `message` as ROS 2 serializes it (header then body).
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    let mut bytes = CDR_LE_HEADER.to_vec();
    // Writing to a Vec cannot fail, and every type encoded here has a known length.
    if let Err(e) = cdr_encoding::to_writer::<T, LittleEndian, _>(&mut bytes, message) {
        unreachable!("CDR encoding of an in-memory message failed: {e}");
    }
    bytes
}

/// The message in `bytes` (header then body). Trailing bytes are allowed, as ROS 2
/// pads messages to 4 bytes.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    if bytes.len() < 4 {
        return Err(DecodeError::Short(bytes.len()));
    }
    if bytes[..2] != CDR_LE_HEADER[..2] {
        return Err(DecodeError::Encapsulation([bytes[0], bytes[1]]));
    }
    cdr_encoding::from_bytes::<T, LittleEndian>(&bytes[4..])
        .map(|(message, _)| message)
        .map_err(|e| DecodeError::Body(e.to_string()))
}
