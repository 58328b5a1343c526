//! Just enough little-endian CDR (XCDR1, as ROS 2 writes it) for the fixed
//! message types of the dump. Hand-written because decoding must borrow the
//! multi-megabyte `data` field in place rather than copy it element by element.

/// Encapsulation header: CDR, little-endian, no options.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends CDR-encoded values to a reused buffer.
pub struct CdrWriter<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// Clears `out` and writes the encapsulation header.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.extend_from_slice(&CDR_LE);
        CdrWriter { out }
    }

    fn align(&mut self, n: usize) {
        // Alignment is relative to the end of the 4-byte encapsulation header.
        while !(self.out.len() - 4).is_multiple_of(n) {
            self.out.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.out.push(v);
    }
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.out.extend_from_slice(b);
    }
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(*x);
        }
    }
}

/// Why a CDR message did not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("message ends at byte {at} while reading {what}")]
    Eof { at: usize, what: &'static str },
    #[error("unsupported CDR encapsulation {0:02X?} (need little-endian CDR)")]
    Encapsulation([u8; 4]),
    #[error("string at byte {at} is not NUL-terminated UTF-8")]
    BadString { at: usize },
}

/// Reads CDR values out of a borrowed message.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        let head: [u8; 4] = buf
            .get(..4)
            .and_then(|h| h.try_into().ok())
            .ok_or(CdrError::Eof { at: 0, what: "encapsulation header" })?;
        if head != CDR_LE {
            return Err(CdrError::Encapsulation(head));
        }
        Ok(CdrReader { buf, pos: 4 })
    }

    fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).ok_or(CdrError::Eof { at: self.pos, what })?;
        let s = self.buf.get(self.pos..end).ok_or(CdrError::Eof { at: self.pos, what })?;
        self.pos = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], CdrError> {
        let at = self.pos;
        self.take(N, what)?.try_into().map_err(|_| CdrError::Eof { at, what })
    }

    pub fn u8(&mut self, what: &'static str) -> Result<u8, CdrError> {
        Ok(self.array::<1>(what)?[0])
    }
    pub fn u16(&mut self, what: &'static str) -> Result<u16, CdrError> {
        self.align(2);
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    pub fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub fn i32(&mut self, what: &'static str) -> Result<i32, CdrError> {
        Ok(self.u32(what)? as i32)
    }
    pub fn u64(&mut self, what: &'static str) -> Result<u64, CdrError> {
        self.align(8);
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    pub fn f32(&mut self, what: &'static str) -> Result<f32, CdrError> {
        Ok(f32::from_bits(self.u32(what)?))
    }
    pub fn f64(&mut self, what: &'static str) -> Result<f64, CdrError> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    pub fn string(&mut self, what: &'static str) -> Result<&'a str, CdrError> {
        let len = self.u32(what)? as usize;
        let at = self.pos;
        let raw = self.take(len, what)?;
        match raw.split_last() {
            Some((0, s)) => std::str::from_utf8(s).map_err(|_| CdrError::BadString { at }),
            _ => Err(CdrError::BadString { at }),
        }
    }
    pub fn bytes(&mut self, what: &'static str) -> Result<&'a [u8], CdrError> {
        let len = self.u32(what)? as usize;
        self.take(len, what)
    }
    pub fn f64_seq(&mut self, what: &'static str, max: usize) -> Result<Vec<f64>, CdrError> {
        let len = (self.u32(what)? as usize).min(max);
        (0..len).map(|_| self.f64(what)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_alignment() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.u8(7);
        w.u64(1 << 40);
        w.string("mono8");
        w.u16(3);
        w.bytes(&[1, 2, 3]);
        w.f64(1.5);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u64("b").unwrap(), 1 << 40);
        assert_eq!(r.string("c").unwrap(), "mono8");
        assert_eq!(r.u16("d").unwrap(), 3);
        assert_eq!(r.bytes("e").unwrap(), &[1, 2, 3]);
        assert_eq!(r.f64("f").unwrap(), 1.5);
        assert!(matches!(r.u8("g"), Err(CdrError::Eof { .. })));
        // u64 after one byte is aligned to 8 relative to the payload start.
        assert_eq!(&buf[4..16], &[7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    }
}
