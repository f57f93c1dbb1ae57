//! A small OMG CDR (XCDR1 and plain XCDR2) encoder and decoder for the ROS 2 message types of
//! this crate.
//!
//! Layout (OMG DDS-XTypes 1.3, section 7.4; what ROS 2's Fast DDS / Cyclone DDS put on the wire
//! and what `rosbag2` stores in MCAP):
//! - a 4-byte encapsulation header: `00 00` big-endian or `00 01` little-endian plain CDR
//!   (XCDR1), `00 06` / `00 07` plain XCDR2; then two option bytes (ignored on read, zero on
//!   write);
//! - every primitive is aligned to its own size, measured from the end of the header (offset 0
//!   is the first body byte); XCDR2 caps the alignment at 4 bytes;
//! - a string is a `u32` length that counts the terminating NUL, the bytes, then the NUL;
//! - a sequence is a `u32` element count followed by the elements; a fixed array has no count.
//!
//! The encoder always writes little-endian XCDR1 (`00 01 00 00`), the ROS 2 default.

use std::fmt;

/// Why a CDR buffer could not be decoded (wrapped into [`crate::Error::Cdr`] with the file and
/// topic by the caller).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError {
    /// Byte offset in the message (counting the 4-byte header) where decoding failed.
    pub offset: usize,
    /// What was wrong, e.g. "string length 4000 runs past the end of the message (120 bytes)".
    pub what: String,
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at byte {}: {}", self.offset, self.what)
    }
}

/// The result of a CDR decode step.
pub type CdrResult<T> = std::result::Result<T, CdrError>;

/// Byte order of a CDR body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Endian {
    Big,
    Little,
}

/// Length of the encapsulation header.
pub const HEADER_LEN: usize = 4;

/// Reads a CDR-encoded message.
#[derive(Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    endian: Endian,
    max_align: usize,
}

impl<'a> CdrReader<'a> {
    /// Parses the encapsulation header. Fails on a buffer shorter than 4 bytes or a
    /// representation other than plain CDR / plain XCDR2 (parameter lists and delimited XCDR2
    /// are not used by the fixed-layout `sensor_msgs` types).
    pub fn new(data: &'a [u8]) -> CdrResult<Self> {
        let header = data.get(..HEADER_LEN).ok_or_else(|| CdrError {
            offset: 0,
            what: format!(
                "message is {} bytes, shorter than the 4-byte CDR encapsulation header",
                data.len()
            ),
        })?;
        let (endian, max_align) = match (header[0], header[1]) {
            (0x00, 0x00) => (Endian::Big, 8),
            (0x00, 0x01) => (Endian::Little, 8),
            (0x00, 0x06) => (Endian::Big, 4),
            (0x00, 0x07) => (Endian::Little, 4),
            (a, b) => {
                return Err(CdrError {
                    offset: 0,
                    what: format!(
                        "unsupported CDR representation identifier 0x{a:02x}{b:02x} \
                         (expected plain CDR 0x0000/0x0001 or plain XCDR2 0x0006/0x0007)"
                    ),
                });
            }
        };
        Ok(Self {
            body: &data[HEADER_LEN..],
            pos: 0,
            endian,
            max_align,
        })
    }

    fn err(&self, what: impl Into<String>) -> CdrError {
        CdrError {
            offset: self.pos + HEADER_LEN,
            what: what.into(),
        }
    }

    fn align(&mut self, size: usize) -> CdrResult<()> {
        let a = size.min(self.max_align);
        let padded = self.pos.div_ceil(a) * a;
        if padded > self.body.len() {
            return Err(self.err(format!(
                "message ends inside the padding before a {size}-byte field"
            )));
        }
        self.pos = padded;
        Ok(())
    }

    fn take(&mut self, n: usize, what: &str) -> CdrResult<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.body.len());
        match end {
            Some(end) => {
                let s = &self.body[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(self.err(format!(
                "{what} of {n} bytes runs past the end of the message ({} bytes)",
                self.body.len() + HEADER_LEN
            ))),
        }
    }

    fn fixed<const N: usize>(&mut self, what: &str) -> CdrResult<[u8; N]> {
        self.align(N)?;
        let s = self.take(N, what)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        if self.endian == Endian::Big {
            out.reverse();
        }
        Ok(out)
    }

    /// Reads a `uint8` / `bool` byte.
    pub fn u8(&mut self) -> CdrResult<u8> {
        Ok(self.take(1, "uint8")?[0])
    }

    /// Reads a `bool` (any non-zero byte is true).
    pub fn bool(&mut self) -> CdrResult<bool> {
        Ok(self.u8()? != 0)
    }

    /// Reads a `uint32`.
    pub fn u32(&mut self) -> CdrResult<u32> {
        Ok(u32::from_le_bytes(self.fixed::<4>("uint32")?))
    }

    /// Reads an `int32`.
    pub fn i32(&mut self) -> CdrResult<i32> {
        Ok(i32::from_le_bytes(self.fixed::<4>("int32")?))
    }

    /// Reads a `float64`.
    pub fn f64(&mut self) -> CdrResult<f64> {
        Ok(f64::from_le_bytes(self.fixed::<8>("float64")?))
    }

    /// Reads a string (length with NUL, bytes, NUL). Fails on a zero length, a missing NUL or
    /// invalid UTF-8.
    pub fn string(&mut self) -> CdrResult<String> {
        let len = self.u32()? as usize;
        if len == 0 {
            // Some writers emit an empty string as length 0; accept it.
            return Ok(String::new());
        }
        let start = self.pos;
        let bytes = self.take(len, "string")?;
        let (last, text) = bytes
            .split_last()
            .ok_or_else(|| self.err("empty string body"))?;
        if *last != 0 {
            return Err(CdrError {
                offset: start + HEADER_LEN,
                what: "string is not NUL-terminated".into(),
            });
        }
        String::from_utf8(text.to_vec()).map_err(|_| CdrError {
            offset: start + HEADER_LEN,
            what: "string is not valid UTF-8".into(),
        })
    }

    /// Reads a `uint8[]` sequence, borrowing its bytes.
    pub fn byte_sequence(&mut self) -> CdrResult<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n, "uint8[] sequence")
    }

    /// Reads a `float64[]` sequence.
    pub fn f64_sequence(&mut self) -> CdrResult<Vec<f64>> {
        let n = self.u32()? as usize;
        // Bound the allocation by what the message can hold.
        if n > self.body.len().saturating_sub(self.pos) / 8 + 1 {
            return Err(self.err(format!(
                "float64[] sequence of {n} elements runs past the end of the message ({} bytes)",
                self.body.len() + HEADER_LEN
            )));
        }
        (0..n).map(|_| self.f64()).collect()
    }

    /// Reads a `string[]` sequence.
    pub fn string_sequence(&mut self) -> CdrResult<Vec<String>> {
        let n = self.u32()? as usize;
        // Every string takes at least its 4-byte length: bound the allocation by that.
        if n > self.body.len().saturating_sub(self.pos) / 4 + 1 {
            return Err(self.err(format!(
                "string[] sequence of {n} elements runs past the end of the message ({} bytes)",
                self.body.len() + HEADER_LEN
            )));
        }
        (0..n).map(|_| self.string()).collect()
    }

    /// Reads a fixed `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self) -> CdrResult<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// Bytes left after the current position (trailing bytes are allowed: CDR pads messages to
    /// a multiple of 4 and some writers add more).
    pub fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }
}

/// Writes a little-endian XCDR1 message.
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
    /// Starts a message with the `00 01 00 00` header.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// Starts a message with room for `capacity` body bytes.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + HEADER_LEN);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self { buf }
    }

    fn align(&mut self, size: usize) {
        let pos = self.buf.len() - HEADER_LEN;
        let padded = pos.div_ceil(size) * size;
        self.buf.resize(padded + HEADER_LEN, 0);
    }

    /// Writes a `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// Writes a `bool`.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a string. Callers guarantee the length fits a `u32` (checked by the message
    /// encoders, which reject longer fields).
    pub fn string(&mut self, s: &str) {
        self.u32(u32::try_from(s.len() + 1).unwrap_or(u32::MAX));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes a `uint8[]` sequence.
    pub fn byte_sequence(&mut self, data: &[u8]) {
        self.u32(u32::try_from(data.len()).unwrap_or(u32::MAX));
        self.buf.extend_from_slice(data);
    }

    /// Writes a `float64[]` sequence.
    pub fn f64_sequence(&mut self, data: &[f64]) {
        self.u32(u32::try_from(data.len()).unwrap_or(u32::MAX));
        for &v in data {
            self.f64(v);
        }
    }

    /// Writes a `string[]` sequence (the same length guarantee as [`string`](Self::string)).
    pub fn string_sequence(&mut self, items: &[String]) {
        self.u32(u32::try_from(items.len()).unwrap_or(u32::MAX));
        for s in items {
            self.string(s);
        }
    }

    /// Writes a fixed `float64[N]` array.
    pub fn f64_array(&mut self, data: &[f64]) {
        for &v in data {
            self.f64(v);
        }
    }

    /// The finished message bytes.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_is_measured_from_the_body_start() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.5);
        w.u8(1);
        w.u32(9);
        let bytes = w.finish();
        // header 4 + u8 1 + pad 7 + f64 8 + u8 1 + pad 3 + u32 4 = 28
        assert_eq!(bytes.len(), 28);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(bytes[4], 7);
        assert_eq!(&bytes[5..12], &[0; 7]);
        assert_eq!(&bytes[12..20], &1.5f64.to_le_bytes());
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.u8().unwrap(), 1);
        assert_eq!(r.u32().unwrap(), 9);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn big_endian_and_xcdr2_read() {
        // Big-endian XCDR1: u8, pad to 8, f64.
        let mut be = vec![0x00, 0x00, 0x00, 0x00, 3, 0, 0, 0, 0, 0, 0, 0];
        be.extend_from_slice(&2.25f64.to_be_bytes());
        let mut r = CdrReader::new(&be).unwrap();
        assert_eq!(r.u8().unwrap(), 3);
        assert_eq!(r.f64().unwrap(), 2.25);
        // Little-endian XCDR2: f64 aligned to 4 only.
        let mut le2 = vec![0x00, 0x07, 0x00, 0x00, 3, 0, 0, 0];
        le2.extend_from_slice(&2.25f64.to_le_bytes());
        let mut r = CdrReader::new(&le2).unwrap();
        assert_eq!(r.u8().unwrap(), 3);
        assert_eq!(r.f64().unwrap(), 2.25);
    }

    #[test]
    fn strings_and_sequences_round_trip() {
        let mut w = CdrWriter::new();
        w.string("rgb8");
        w.u8(1);
        w.byte_sequence(&[1, 2, 3]);
        w.f64_sequence(&[0.5, -0.25]);
        w.string("");
        w.string_sequence(&["joint_1".into(), String::new(), "j".into()]);
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.string().unwrap(), "rgb8");
        assert!(r.bool().unwrap());
        assert_eq!(r.byte_sequence().unwrap(), &[1, 2, 3]);
        assert_eq!(r.f64_sequence().unwrap(), vec![0.5, -0.25]);
        assert_eq!(r.string().unwrap(), "");
        assert_eq!(r.string_sequence().unwrap(), vec!["joint_1", "", "j"]);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(CdrReader::new(&[0, 2, 0, 0]).is_err());
        // A string whose length runs past the end.
        let bytes = [0, 1, 0, 0, 100, 0, 0, 0, b'a'];
        let err = CdrReader::new(&bytes).unwrap().string().unwrap_err();
        assert_eq!(err.offset, 8);
        assert!(err.what.contains("runs past the end"), "{err}");
        // A string without its NUL.
        let bytes = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        assert!(CdrReader::new(&bytes).unwrap().string().is_err());
        // A huge float sequence count.
        let bytes = [0, 1, 0, 0, 255, 255, 255, 255];
        assert!(CdrReader::new(&bytes).unwrap().f64_sequence().is_err());
        assert!(CdrReader::new(&bytes).unwrap().string_sequence().is_err());
    }
}
