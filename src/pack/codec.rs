//! The one place that encodes and decodes `light.bin` (bincode 2 today; a
//! bincode-compatible successor can replace it here without touching any other module).
//!
//! Layout: a fixed 24-byte little-endian header, then the bincode payload.
//!
//! | bytes  | field                                           |
//! |--------|-------------------------------------------------|
//! | 0..8   | magic `RBLIGHT\0`                               |
//! | 8..12  | format version (u32)                            |
//! | 12..20 | payload length in bytes (u64)                   |
//! | 20..24 | CRC-32 (IEEE) of the payload                    |
//! | 24..   | payload: [`LightData`] in bincode's standard config |
//!
//! The header is checked before the payload is touched, and the payload is decoded with a
//! byte limit, so no field of an untrusted file can make the decoder allocate more than
//! the file itself could hold.

use crate::light::LightData;

pub const MAGIC: [u8; 8] = *b"RBLIGHT\0";
pub const LIGHT_FORMAT_VERSION: u32 = 1;
pub const HEADER_LEN: usize = 24;
/// Largest payload accepted (a 256² table with 8 bands is about 100 MiB).
pub const MAX_PAYLOAD: u64 = 256 << 20;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LightError {
    #[error("file is {0} bytes, shorter than the {HEADER_LEN}-byte header (truncated?)")]
    TooShort(usize),
    #[error("wrong magic bytes (not a rainbake light.bin)")]
    BadMagic,
    #[error(
        "format version {found} is not supported (this rainbake reads version {LIGHT_FORMAT_VERSION})"
    )]
    Version { found: u32 },
    #[error(
        "header says the payload is {declared} bytes but the file holds {actual} (truncated or padded)"
    )]
    Length { declared: u64, actual: u64 },
    #[error("payload of {0} bytes is above the {MAX_PAYLOAD}-byte limit")]
    TooLarge(u64),
    #[error(
        "checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is damaged"
    )]
    Checksum { stored: u32, computed: u32 },
    #[error("payload does not decode: {0}")]
    Decode(String),
    #[error("payload has {0} trailing bytes after the data")]
    Trailing(usize),
    #[error("encoding failed: {0}")]
    Encode(String),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ MAX_PAYLOAD as usize }>()
}

/// Encodes light data with its header.
pub fn encode_light(light: &LightData) -> Result<Vec<u8>, LightError> {
    let payload = bincode::serde::encode_to_vec(light, config())
        .map_err(|e| LightError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&LIGHT_FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Decodes and checks a `light.bin`. Structural checks only; [`crate::pack`] checks that
/// the contents agree with the manifest.
pub fn decode_light(bytes: &[u8]) -> Result<LightData, LightError> {
    if bytes.len() < HEADER_LEN {
        return Err(LightError::TooShort(bytes.len()));
    }
    if bytes[0..8] != MAGIC {
        return Err(LightError::BadMagic);
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let version = u32_at(8);
    if version != LIGHT_FORMAT_VERSION {
        return Err(LightError::Version { found: version });
    }
    let declared = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let actual = (bytes.len() - HEADER_LEN) as u64;
    if declared > MAX_PAYLOAD {
        return Err(LightError::TooLarge(declared));
    }
    if declared != actual {
        return Err(LightError::Length { declared, actual });
    }
    let payload = &bytes[HEADER_LEN..];
    let stored = u32_at(20);
    let computed = crc32fast::hash(payload);
    if stored != computed {
        return Err(LightError::Checksum { stored, computed });
    }
    let (light, used): (LightData, usize) = bincode::serde::decode_from_slice(payload, config())
        .map_err(|e| LightError::Decode(e.to_string()))?;
    if used != payload.len() {
        return Err(LightError::Trailing(payload.len() - used));
    }
    Ok(light)
}
