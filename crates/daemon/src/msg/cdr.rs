//! A small, size-bounded CDR (XCDR1, little-endian) codec: exactly what ROS 2 puts on the wire.
//!
//! ROS 2 payloads (and therefore zenoh-bridge-ros2dds payloads) are the 4-byte encapsulation header
//! `00 01 00 00` (CDR, little-endian) followed by the message, every primitive aligned to its own size
//! relative to the first byte after the header. Strings are a `u32` length that counts the trailing NUL,
//! sequences a `u32` element count; fixed arrays have no prefix. The reader never allocates more than the
//! input could possibly hold, so a forged length cannot exhaust memory.

use thiserror::Error;

/// The encapsulation header ROS 2 writes for little-endian CDR.
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum CdrError {
    /// The payload ended before the message did (cut off in transit, or not this message type).
    #[error("truncated: needed {needed} more bytes at offset {offset}")]
    Truncated {
        /// Offset (after the header) at which more bytes were needed.
        offset: usize,
        /// How many bytes were missing.
        needed: usize,
    },
    /// The encapsulation header is missing or not little-endian CDR (`00 01 xx xx`).
    #[error("bad encapsulation header {0:02x?} (expected CDR little-endian 00 01 ..)")]
    BadHeader([u8; 4]),
    /// A sequence or string claims more elements than the remaining bytes could hold.
    #[error("absurd length {len} at offset {offset}: only {remaining} bytes remain")]
    AbsurdLength {
        /// The claimed element count.
        len: u32,
        /// Offset of the length field.
        offset: usize,
        /// Bytes left in the payload.
        remaining: usize,
    },
    /// A string is not NUL-terminated or not UTF-8.
    #[error("invalid string at offset {offset}")]
    InvalidString {
        /// Offset of the string's length field.
        offset: usize,
    },
    /// Bytes remain after the message beyond the at most 3 zero bytes of alignment padding ROS may add.
    #[error("{count} trailing bytes after the message")]
    TrailingBytes {
        /// How many bytes were left over.
        count: usize,
    },
    /// The payload exceeds the configured size bound.
    #[error("payload of {len} bytes exceeds the limit of {max} bytes")]
    TooLarge {
        /// Payload size.
        len: usize,
        /// The limit.
        max: usize,
    },
}

/// Appends CDR little-endian data after the encapsulation header.
#[derive(Debug)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A writer holding only the encapsulation header.
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        Self { buf }
    }

    /// The finished payload, header included.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, size: usize) {
        let offset = self.buf.len() - ENCAPSULATION_CDR_LE.len();
        let pad = (size - offset % size) % size;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes a primitive, aligned to its size.
    pub fn put<const N: usize>(&mut self, bytes: [u8; N]) {
        self.align(N);
        self.buf.extend_from_slice(&bytes);
    }

    /// Writes a sequence or string length prefix.
    pub fn put_len(&mut self, len: usize) {
        // Lengths beyond u32 cannot be expressed in CDR; messages this daemon writes are far smaller.
        self.put(u32::try_from(len).unwrap_or(u32::MAX).to_le_bytes());
    }

    /// Writes a CDR string: length including the NUL, the bytes, the NUL.
    pub fn put_str(&mut self, s: &str) {
        self.put_len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
}

/// Reads CDR little-endian data, bounds-checked against the payload.
#[derive(Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the size bound and the encapsulation header and positions the reader after it.
    ///
    /// # Errors
    /// [`CdrError::TooLarge`] if `payload` exceeds `max_len`, [`CdrError::Truncated`] or
    /// [`CdrError::BadHeader`] if the header is missing or not little-endian CDR.
    pub fn new(payload: &'a [u8], max_len: usize) -> Result<Self, CdrError> {
        if payload.len() > max_len {
            return Err(CdrError::TooLarge {
                len: payload.len(),
                max: max_len,
            });
        }
        let Some((header, body)) = payload.split_first_chunk::<4>() else {
            return Err(CdrError::Truncated {
                offset: 0,
                needed: 4 - payload.len(),
            });
        };
        // Bytes 2..4 are options (newer RMWs store the end padding there); only the representation matters.
        if header[..2] != ENCAPSULATION_CDR_LE[..2] {
            return Err(CdrError::BadHeader(*header));
        }
        Ok(Self { body, pos: 0 })
    }

    fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }

    fn align(&mut self, size: usize) -> Result<(), CdrError> {
        let pad = (size - self.pos % size) % size;
        self.take(pad).map(|_| ())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        if n > self.remaining() {
            return Err(CdrError::Truncated {
                offset: self.pos,
                needed: n - self.remaining(),
            });
        }
        let out = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    /// Reads a primitive, aligned to its size.
    ///
    /// # Errors
    /// [`CdrError::Truncated`] if the payload ends first.
    pub fn get<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N)?;
        let bytes = self.take(N)?;
        let mut out = [0; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// Reads a sequence length and checks that `len` elements of at least `min_element_size` bytes fit.
    ///
    /// # Errors
    /// [`CdrError::Truncated`], or [`CdrError::AbsurdLength`] for a length the payload cannot hold.
    pub fn get_len(&mut self, min_element_size: usize) -> Result<usize, CdrError> {
        let offset = self.pos;
        let len = u32::from_le_bytes(self.get()?);
        let fits = (len as usize)
            .checked_mul(min_element_size.max(1))
            .is_some_and(|n| n <= self.remaining());
        if fits {
            Ok(len as usize)
        } else {
            Err(CdrError::AbsurdLength {
                len,
                offset,
                remaining: self.remaining(),
            })
        }
    }

    /// Reads a CDR string.
    ///
    /// # Errors
    /// [`CdrError::Truncated`], [`CdrError::AbsurdLength`] or [`CdrError::InvalidString`].
    pub fn get_str(&mut self) -> Result<String, CdrError> {
        let offset = self.pos;
        let len = self.get_len(1)?;
        let bytes = self.take(len)?;
        // A zero length is not what the spec says, but some RMWs write it for the empty string.
        match bytes.split_last() {
            None => Ok(String::new()),
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_owned)
                .map_err(|_| CdrError::InvalidString { offset }),
            _ => Err(CdrError::InvalidString { offset }),
        }
    }

    /// Accepts the end of the payload: nothing left but at most 3 zero bytes of final alignment padding.
    ///
    /// # Errors
    /// [`CdrError::TrailingBytes`] otherwise.
    pub fn finish(self) -> Result<(), CdrError> {
        let rest = &self.body[self.pos..];
        if rest.len() <= 3 && rest.iter().all(|&b| b == 0) {
            Ok(())
        } else {
            Err(CdrError::TrailingBytes { count: rest.len() })
        }
    }
}

/// A value with a CDR representation.
pub trait Cdr: Sized {
    /// The fewest bytes one value can occupy (bounds the element count a sequence may claim).
    const MIN_SIZE: usize;
    /// Appends the value.
    fn write(&self, w: &mut CdrWriter);
    /// Reads one value.
    ///
    /// # Errors
    /// Any [`CdrError`] for malformed input.
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;
}

macro_rules! cdr_primitive {
    ($($t:ty),*) => {$(
        impl Cdr for $t {
            const MIN_SIZE: usize = size_of::<$t>();
            fn write(&self, w: &mut CdrWriter) {
                w.put(self.to_le_bytes());
            }
            fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                r.get().map(<$t>::from_le_bytes)
            }
        }
    )*};
}
cdr_primitive!(i32, u32, f32, f64);

impl Cdr for String {
    const MIN_SIZE: usize = 5;
    fn write(&self, w: &mut CdrWriter) {
        w.put_str(self);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        r.get_str()
    }
}

impl<T: Cdr> Cdr for Vec<T> {
    const MIN_SIZE: usize = 4;
    fn write(&self, w: &mut CdrWriter) {
        w.put_len(self.len());
        self.iter().for_each(|v| v.write(w));
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let len = r.get_len(T::MIN_SIZE)?;
        (0..len).map(|_| T::read(r)).collect()
    }
}

impl<T: Cdr + Copy + Default, const N: usize> Cdr for [T; N] {
    const MIN_SIZE: usize = N * T::MIN_SIZE;
    fn write(&self, w: &mut CdrWriter) {
        self.iter().for_each(|v| v.write(w));
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let mut out = [T::default(); N];
        for v in &mut out {
            *v = T::read(r)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(body: &[u8]) -> Vec<u8> {
        let mut payload = ENCAPSULATION_CDR_LE.to_vec();
        payload.extend_from_slice(body);
        payload
    }

    #[test]
    fn doubles_align_to_eight_after_the_header() {
        let mut w = CdrWriter::new();
        1u32.write(&mut w);
        2.0f64.write(&mut w);
        let bytes = w.into_bytes();
        assert_eq!(bytes.len(), 4 + 8 + 8);
        let mut r = CdrReader::new(&bytes, 1024).unwrap();
        assert_eq!(u32::read(&mut r).unwrap(), 1);
        assert_eq!(f64::read(&mut r).unwrap(), 2.0);
        r.finish().unwrap();
    }

    #[test]
    fn forged_sequence_length_is_rejected_before_allocating() {
        let payload = reader(&[0xff, 0xff, 0xff, 0x7f]);
        let mut r = CdrReader::new(&payload, 1024).unwrap();
        assert!(matches!(
            Vec::<f64>::read(&mut r),
            Err(CdrError::AbsurdLength {
                len: 0x7fff_ffff,
                ..
            })
        ));
    }

    #[test]
    fn header_size_and_trailing_policy() {
        assert_eq!(
            CdrReader::new(&[0, 1], 10).unwrap_err(),
            CdrError::Truncated {
                offset: 0,
                needed: 2
            }
        );
        assert_eq!(
            CdrReader::new(&[0, 0, 0, 0], 10).unwrap_err(),
            CdrError::BadHeader([0, 0, 0, 0])
        );
        assert_eq!(
            CdrReader::new(&[0; 11], 10).unwrap_err(),
            CdrError::TooLarge { len: 11, max: 10 }
        );
        let padded = reader(&[0, 0, 0]);
        assert!(CdrReader::new(&padded, 10).unwrap().finish().is_ok());
        let garbage = reader(&[0, 0, 1]);
        assert_eq!(
            CdrReader::new(&garbage, 10).unwrap().finish(),
            Err(CdrError::TrailingBytes { count: 3 })
        );
    }

    #[test]
    fn strings_need_their_nul_and_utf8() {
        let no_nul = reader(&[2, 0, 0, 0, b'a', b'b']);
        assert!(matches!(
            CdrReader::new(&no_nul, 64).unwrap().get_str(),
            Err(CdrError::InvalidString { .. })
        ));
        let zero_len = reader(&[0, 0, 0, 0]);
        assert_eq!(
            CdrReader::new(&zero_len, 64).unwrap().get_str(),
            Ok(String::new())
        );
        let bad_utf8 = reader(&[2, 0, 0, 0, 0xff, 0]);
        assert!(matches!(
            CdrReader::new(&bad_utf8, 64).unwrap().get_str(),
            Err(CdrError::InvalidString { .. })
        ));
    }
}
