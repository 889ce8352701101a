//! ROS 1 serialisation: little-endian fixed-size primitives; `string` and `T[]` as a `u32`
//! count then the elements; `time` as `u32 secs, u32 nsecs`; nested messages inline.
//!
//! [`Reader`] never allocates more than its input can hold: an array's count is checked
//! against the bytes left (times the element's smallest size) before anything is reserved.

use super::Ros1Error;

/// A ROS `time` (or `duration` bit pattern): seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Time {
    /// Seconds.
    pub secs: u32,
    /// Nanoseconds (0..1e9 when well formed; not enforced on decode).
    pub nsecs: u32,
}

impl Time {
    /// From nanoseconds since the epoch (saturating at u32 seconds).
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            secs: u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
            nsecs: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch.
    pub fn as_nanos(&self) -> u64 {
        u64::from(self.secs) * 1_000_000_000 + u64::from(self.nsecs)
    }
}

/// Appends ROS 1 serialised values to a buffer.
#[derive(Debug)]
pub struct Writer<'a> {
    buf: &'a mut Vec<u8>,
}

impl<'a> Writer<'a> {
    /// Writes at the end of `buf`.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        Self { buf }
    }
    /// `bool` as one byte.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }
    /// `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// `uint16`.
    pub fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// `int32`.
    pub fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// `time`.
    pub fn time(&mut self, t: Time) {
        self.u32(t.secs);
        self.u32(t.nsecs);
    }
    /// A length (saturating: a length over 4 GiB cannot be serialised by ROS 1 anyway).
    fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }
    /// `string`.
    pub fn string(&mut self, s: &str) {
        self.len(s.len());
        self.buf.extend_from_slice(s.as_bytes());
    }
    /// `string[]`.
    pub fn strings<S: AsRef<str>>(&mut self, v: &[S]) {
        self.len(v.len());
        for s in v {
            self.string(s.as_ref());
        }
    }
    /// `float64[]`.
    pub fn f64s(&mut self, v: &[f64]) {
        self.len(v.len());
        for x in v {
            self.f64(*x);
        }
    }
}

/// Reads ROS 1 serialised values from a byte slice.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    /// Reads `bytes` from the start.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }
    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.bytes.len()
    }
    /// Fails unless everything was read.
    pub fn finish(&self) -> Result<(), Ros1Error> {
        if self.bytes.is_empty() {
            Ok(())
        } else {
            Err(Ros1Error::Trailing(self.bytes.len()))
        }
    }
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], Ros1Error> {
        if self.bytes.len() < n {
            return Err(Ros1Error::Truncated {
                what,
                need: n - self.bytes.len(),
            });
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }
    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], Ros1Error> {
        let b = self.take(N, what)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }
    /// `bool` (any non-zero byte is true, as rospy reads it).
    pub fn bool(&mut self) -> Result<bool, Ros1Error> {
        Ok(self.u8()? != 0)
    }
    /// `uint8`.
    pub fn u8(&mut self) -> Result<u8, Ros1Error> {
        Ok(self.array::<1>("uint8")?[0])
    }
    /// `uint16`.
    pub fn u16(&mut self) -> Result<u16, Ros1Error> {
        Ok(u16::from_le_bytes(self.array("uint16")?))
    }
    /// `uint32`.
    pub fn u32(&mut self) -> Result<u32, Ros1Error> {
        Ok(u32::from_le_bytes(self.array("uint32")?))
    }
    /// `int32`.
    pub fn i32(&mut self) -> Result<i32, Ros1Error> {
        Ok(i32::from_le_bytes(self.array("int32")?))
    }
    /// `float64`.
    pub fn f64(&mut self) -> Result<f64, Ros1Error> {
        Ok(f64::from_le_bytes(self.array("float64")?))
    }
    /// `time`.
    pub fn time(&mut self) -> Result<Time, Ros1Error> {
        Ok(Time {
            secs: self.u32()?,
            nsecs: self.u32()?,
        })
    }
    /// An element count whose elements need at least `min_size` bytes each.
    fn count(&mut self, min_size: usize, what: &'static str) -> Result<usize, Ros1Error> {
        let n = self.u32()? as usize;
        let need = n.saturating_mul(min_size);
        if need > self.bytes.len() {
            return Err(Ros1Error::Truncated {
                what,
                need: need - self.bytes.len(),
            });
        }
        Ok(n)
    }
    /// `string` (must be UTF-8).
    pub fn string(&mut self) -> Result<String, Ros1Error> {
        let n = self.count(1, "string")?;
        let b = self.take(n, "string")?;
        std::str::from_utf8(b)
            .map(str::to_owned)
            .map_err(|_| Ros1Error::NotUtf8("string"))
    }
    /// `string[]`.
    pub fn strings(&mut self) -> Result<Vec<String>, Ros1Error> {
        let n = self.count(4, "string[]")?;
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(self.string()?);
        }
        Ok(v)
    }
    /// `float64[]`.
    pub fn f64s(&mut self) -> Result<Vec<f64>, Ros1Error> {
        let n = self.count(8, "float64[]")?;
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(self.f64()?);
        }
        Ok(v)
    }
}
