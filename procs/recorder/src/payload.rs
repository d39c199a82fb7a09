//! A message's bytes in a record, and the message back from them.
//!
//! A record holds a message exactly as it lies in shared memory. Every monocatch message is
//! `#[repr(C)]`, has no implicit padding and only integer and float fields (no `bool`, no Rust
//! `enum`: an architecture invariant), so its bytes are fully initialised and every bit pattern
//! read back is a valid value. A frame record is its [`FrameHeader`] followed by the pixels.

use shared_types::bus::Message;
use shared_types::messages::FrameHeader;

/// The bytes of a message, as the bus carries them.
pub fn message_bytes<T: Message>(message: &T) -> &[u8] {
    // SAFETY: `T` is a plain `#[repr(C)]` message without padding (see the module comment), so
    // all `size_of::<T>()` bytes behind the reference are initialised and live as long as it.
    unsafe { core::slice::from_raw_parts((message as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A payload did not hold the message its service carries.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The payload is not the size of the message type.
    #[error("a {type_name} is {expected} bytes, the record holds {found}")]
    WrongSize {
        /// The message type.
        type_name: &'static str,
        /// Its size.
        expected: usize,
        /// The payload's size.
        found: usize,
    },
    /// A frame record's pixels are not as many as its header announces.
    #[error("frame {sequence} announces {expected} pixel bytes, the record holds {found}")]
    FramePixels {
        /// The frame's sequence number.
        sequence: u64,
        /// `stride_bytes · height` of the header.
        expected: usize,
        /// Bytes after the header.
        found: usize,
    },
}

/// The message of type `T` whose bytes are `payload`.
pub fn decode_message<T: Message>(payload: &[u8]) -> Result<T, DecodeError> {
    if payload.len() != size_of::<T>() {
        return Err(DecodeError::WrongSize {
            type_name: core::any::type_name::<T>(),
            expected: size_of::<T>(),
            found: payload.len(),
        });
    }
    // SAFETY: the length is `size_of::<T>()`, `read_unaligned` needs no alignment, and every
    // bit pattern is a valid `T` (integer and float fields only, see the module comment).
    Ok(unsafe { payload.as_ptr().cast::<T>().read_unaligned() })
}

/// The bytes of a frame header (the first part of a frame record).
pub fn frame_header_bytes(header: &FrameHeader) -> &[u8] {
    // SAFETY: `FrameHeader` is `#[repr(C)]` with integer fields and no padding ("keeps the layout
    // free of implicit padding"), so all its bytes are initialised.
    unsafe {
        core::slice::from_raw_parts(
            (header as *const FrameHeader).cast::<u8>(),
            size_of::<FrameHeader>(),
        )
    }
}

/// A frame record split into its header and its pixels.
pub fn decode_frame(payload: &[u8]) -> Result<(FrameHeader, &[u8]), DecodeError> {
    let header_len = size_of::<FrameHeader>();
    if payload.len() < header_len {
        return Err(DecodeError::WrongSize {
            type_name: "FrameHeader",
            expected: header_len,
            found: payload.len(),
        });
    }
    // SAFETY: at least `size_of::<FrameHeader>()` bytes, unaligned read, integer fields only.
    let header = unsafe { payload.as_ptr().cast::<FrameHeader>().read_unaligned() };
    let pixels = &payload[header_len..];
    if pixels.len() != header.pixel_bytes() {
        return Err(DecodeError::FramePixels {
            sequence: header.sequence,
            expected: header.pixel_bytes(),
            found: pixels.len(),
        });
    }
    Ok((header, pixels))
}
