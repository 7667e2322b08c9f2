//! The bytes of a frame: postcard, the CRC-32 and COBS ([`encode`],
//! [`decode`]), and the [`Accumulator`] that finds frames in a byte stream.

use serde::{Deserialize, Serialize};

#[cfg(doc)]
use super::MAX_WIRE_FRAME;
use super::{Frame, MAX_COBS_FRAME, MAX_FRAME};

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// More than [`MAX_FRAME`] bytes once COBS is undone (more than
    /// [`MAX_COBS_FRAME`] before the delimiter); dropped.
    Oversized,
    /// Not valid COBS.
    Cobs,
    /// Shorter than a CRC.
    Short,
    /// The CRC does not match.
    Crc {
        /// CRC in the frame.
        found: u32,
        /// CRC of the bytes.
        computed: u32,
    },
    /// The bytes are not a message of the expected type.
    Decode,
    /// A valid message followed by more bytes.
    Trailing,
    /// The buffer for the encoded frame is too small.
    BufferFull,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Oversized => write!(f, "frame longer than {MAX_FRAME} bytes"),
            FrameError::Cobs => write!(f, "invalid COBS encoding"),
            FrameError::Short => write!(f, "frame shorter than its CRC"),
            FrameError::Crc { found, computed } => write!(
                f,
                "CRC mismatch: frame says {found:#010x}, bytes give {computed:#010x}"
            ),
            FrameError::Decode => write!(f, "not a valid message"),
            FrameError::Trailing => write!(f, "bytes after the end of the message"),
            FrameError::BufferFull => write!(f, "encode buffer too small"),
        }
    }
}

/// The checksum `TableBegin` announces for `image`: the CRC-32 (ISO-HDLC)
/// of every byte but the image's own trailing CRC, so the same number an
/// intact image ends with. A device checks the received bytes against it
/// *and* the image's own CRC against the bytes, so rewriting the image and
/// fixing up its inner CRC does not pass.
pub fn table_crc(image: &[u8]) -> u32 {
    CRC.checksum(&image[..image.len().saturating_sub(4)])
}

/// Encodes `frame` into `out` (at least [`MAX_WIRE_FRAME`] bytes), delimiter
/// included; returns the bytes used.
pub fn encode<T: Serialize>(frame: &Frame<T>, out: &mut [u8]) -> Result<usize, FrameError> {
    let mut raw = [0u8; MAX_FRAME];
    let n = postcard::to_slice(frame, &mut raw[..MAX_FRAME - 4])
        .map_err(|_| FrameError::BufferFull)?
        .len();
    let crc = CRC.checksum(&raw[..n]);
    raw[n..n + 4].copy_from_slice(&crc.to_le_bytes());
    let m = cobs::try_encode(&raw[..n + 4], out).map_err(|_| FrameError::BufferFull)?;
    if m >= out.len() {
        return Err(FrameError::BufferFull);
    }
    out[m] = 0;
    Ok(m + 1)
}

/// Decodes one frame's bytes (between delimiters, COBS-encoded) in place.
pub fn decode<'a, T: Deserialize<'a>>(wire: &'a mut [u8]) -> Result<Frame<T>, FrameError> {
    if wire.len() > MAX_COBS_FRAME {
        return Err(FrameError::Oversized);
    }
    let n = cobs::decode_in_place(wire).map_err(|_| FrameError::Cobs)?;
    if n > MAX_FRAME {
        return Err(FrameError::Oversized);
    }
    if n < 4 {
        return Err(FrameError::Short);
    }
    let (body, tail) = wire[..n].split_at(n - 4);
    let found = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let computed = CRC.checksum(body);
    if found != computed {
        return Err(FrameError::Crc { found, computed });
    }
    let body: &'a [u8] = &wire[..n - 4];
    match postcard::take_from_bytes(body) {
        Ok((frame, [])) => Ok(frame),
        Ok(_) => Err(FrameError::Trailing),
        Err(_) => Err(FrameError::Decode),
    }
}

/// Collects bytes from a stream into frames, resynchronizing at every
/// delimiter: garbage, a truncated frame or an oversized one costs at most
/// the frame it is in.
#[derive(Debug, Clone)]
pub struct Accumulator {
    buf: [u8; MAX_COBS_FRAME],
    len: usize,
    overflowed: bool,
}

impl Default for Accumulator {
    fn default() -> Self {
        Self::new()
    }
}

/// What one byte of input completed.
#[derive(Debug, PartialEq, Eq)]
pub enum Fed<'a> {
    /// Nothing yet.
    Pending,
    /// The bytes of one frame (COBS-encoded, without the delimiter), to
    /// [`decode`].
    Frame(&'a mut [u8]),
    /// A frame was too long and was dropped.
    Oversized,
}

impl Accumulator {
    /// An empty accumulator.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_COBS_FRAME],
            len: 0,
            overflowed: false,
        }
    }

    /// Feeds one byte.
    pub fn feed(&mut self, byte: u8) -> Fed<'_> {
        if byte == 0 {
            let (n, over) = (self.len, self.overflowed);
            self.len = 0;
            self.overflowed = false;
            if over {
                return Fed::Oversized;
            }
            if n == 0 {
                return Fed::Pending; // back-to-back delimiters
            }
            return Fed::Frame(&mut self.buf[..n]);
        }
        if self.overflowed {
            return Fed::Pending;
        }
        if self.len == self.buf.len() {
            self.overflowed = true;
            return Fed::Pending;
        }
        self.buf[self.len] = byte;
        self.len += 1;
        Fed::Pending
    }
}
