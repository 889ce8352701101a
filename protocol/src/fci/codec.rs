//! Little-endian, packed field readers and writers shared by the FCI and gripper codecs.
//!
//! Every read is bounds-checked and returns [`FciError::Truncated`] instead of panicking.

use super::errors::FciError;

/// A cursor over untrusted input.
#[derive(Debug)]
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    /// Starts reading `buf`; `what` names the message in errors.
    pub(crate) fn new(buf: &'a [u8], what: &'static str) -> Self {
        Self { buf, pos: 0, what }
    }

    /// Bytes not yet read.
    pub(crate) fn remaining(&self) -> &'a [u8] {
        self.buf.get(self.pos..).unwrap_or(&[])
    }

    /// Takes `N` bytes.
    #[inline(always)]
    pub(crate) fn bytes<const N: usize>(&mut self) -> Result<[u8; N], FciError> {
        let end = self.pos + N;
        let slice = self.buf.get(self.pos..end).ok_or(FciError::Truncated {
            what: self.what,
            needed: end,
            actual: self.buf.len(),
        })?;
        let out = <[u8; N]>::try_from(slice).map_err(|_| FciError::Truncated {
            what: self.what,
            needed: end,
            actual: self.buf.len(),
        })?;
        self.pos = end;
        Ok(out)
    }

    #[inline(always)]
    pub(crate) fn u8(&mut self) -> Result<u8, FciError> {
        Ok(self.bytes::<1>()?[0])
    }

    #[inline(always)]
    pub(crate) fn u16(&mut self) -> Result<u16, FciError> {
        Ok(u16::from_le_bytes(self.bytes()?))
    }

    #[inline(always)]
    pub(crate) fn u32(&mut self) -> Result<u32, FciError> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }

    #[inline(always)]
    pub(crate) fn i32(&mut self) -> Result<i32, FciError> {
        Ok(i32::from_le_bytes(self.bytes()?))
    }

    #[inline(always)]
    pub(crate) fn u64(&mut self) -> Result<u64, FciError> {
        Ok(u64::from_le_bytes(self.bytes()?))
    }

    /// A bool byte; only 0 and 1 are accepted.
    #[inline(always)]
    pub(crate) fn bool(&mut self, field: &'static str) -> Result<bool, FciError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(FciError::InvalidBool { field, value }),
        }
    }

    /// A finite f64.
    #[inline(always)]
    pub(crate) fn f64(&mut self, field: &'static str) -> Result<f64, FciError> {
        finite(f64::from_le_bytes(self.bytes()?), field)
    }

    /// A finite f32, widened (exactly) to f64.
    #[inline(always)]
    pub(crate) fn f32(&mut self, field: &'static str) -> Result<f64, FciError> {
        finite(f64::from(f32::from_le_bytes(self.bytes()?)), field)
    }

    /// `N` finite floats in the given precision.
    #[inline(always)]
    pub(crate) fn floats<const N: usize>(
        &mut self,
        p: Precision,
        field: &'static str,
    ) -> Result<[f64; N], FciError> {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = match p {
                Precision::F64 => self.f64(field)?,
                Precision::F32 => self.f32(field)?,
            };
        }
        Ok(out)
    }

    /// `N` bools.
    pub(crate) fn bools<const N: usize>(
        &mut self,
        field: &'static str,
    ) -> Result<[bool; N], FciError> {
        let mut out = [false; N];
        for x in &mut out {
            *x = self.bool(field)?;
        }
        Ok(out)
    }
}

#[inline(always)]
fn finite(v: f64, field: &'static str) -> Result<f64, FciError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(FciError::NonFinite { field })
    }
}

/// Float width on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Precision {
    /// IEEE-754 binary64 (v5–v9 RobotState, every command).
    F64,
    /// IEEE-754 binary32 (v10 RobotState).
    F32,
}

/// A cursor writing into a caller's buffer.
#[derive(Debug)]
pub(crate) struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Writer<'a> {
    /// Starts writing at the beginning of `buf`.
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Bytes written so far.
    pub(crate) fn position(&self) -> usize {
        self.pos
    }

    #[inline(always)]
    pub(crate) fn bytes(&mut self, data: &[u8]) -> Result<(), FciError> {
        let end = self.pos + data.len();
        let available = self.buf.len();
        let dst = self
            .buf
            .get_mut(self.pos..end)
            .ok_or(FciError::BufferTooSmall {
                needed: end,
                available,
            })?;
        dst.copy_from_slice(data);
        self.pos = end;
        Ok(())
    }

    #[inline(always)]
    pub(crate) fn u8(&mut self, v: u8) -> Result<(), FciError> {
        self.bytes(&[v])
    }

    #[inline(always)]
    pub(crate) fn u16(&mut self, v: u16) -> Result<(), FciError> {
        self.bytes(&v.to_le_bytes())
    }

    #[inline(always)]
    pub(crate) fn u32(&mut self, v: u32) -> Result<(), FciError> {
        self.bytes(&v.to_le_bytes())
    }

    #[inline(always)]
    pub(crate) fn i32(&mut self, v: i32) -> Result<(), FciError> {
        self.bytes(&v.to_le_bytes())
    }

    #[inline(always)]
    pub(crate) fn u64(&mut self, v: u64) -> Result<(), FciError> {
        self.bytes(&v.to_le_bytes())
    }

    #[inline(always)]
    pub(crate) fn bool(&mut self, v: bool) -> Result<(), FciError> {
        self.u8(u8::from(v))
    }

    /// A finite f64.
    #[inline(always)]
    pub(crate) fn f64(&mut self, v: f64, field: &'static str) -> Result<(), FciError> {
        self.bytes(&finite(v, field)?.to_le_bytes())
    }

    /// A finite f64 narrowed to f32 (round to nearest); overflow is an error.
    #[inline(always)]
    pub(crate) fn f32(&mut self, v: f64, field: &'static str) -> Result<(), FciError> {
        let narrow = finite(v, field)? as f32;
        if !narrow.is_finite() {
            return Err(FciError::NotRepresentable { field });
        }
        self.bytes(&narrow.to_le_bytes())
    }

    /// Floats in the given precision.
    #[inline(always)]
    pub(crate) fn floats(
        &mut self,
        values: &[f64],
        p: Precision,
        field: &'static str,
    ) -> Result<(), FciError> {
        for &v in values {
            match p {
                Precision::F64 => self.f64(v, field)?,
                Precision::F32 => self.f32(v, field)?,
            }
        }
        Ok(())
    }

    /// Bools as 0/1 bytes.
    pub(crate) fn bools(&mut self, values: &[bool]) -> Result<(), FciError> {
        for &v in values {
            self.bool(v)?;
        }
        Ok(())
    }
}

/// Fails with [`FciError::BufferTooSmall`] unless `buf` holds `needed` bytes.
#[inline(always)]
pub(crate) fn ensure_room(buf: &[u8], needed: usize) -> Result<(), FciError> {
    if buf.len() < needed {
        Err(FciError::BufferTooSmall {
            needed,
            available: buf.len(),
        })
    } else {
        Ok(())
    }
}

/// Reads a little-endian f64 at `off`; 0.0 if out of range (callers check sizes first).
#[inline(always)]
fn load_f64(buf: &[u8], off: usize) -> f64 {
    match buf
        .get(off..off + 8)
        .and_then(|s| <[u8; 8]>::try_from(s).ok())
    {
        Some(b) => f64::from_le_bytes(b),
        None => 0.0,
    }
}

/// Reads a little-endian f32 at `off`, widened; 0.0 if out of range.
#[inline(always)]
fn load_f32(buf: &[u8], off: usize) -> f64 {
    match buf
        .get(off..off + 4)
        .and_then(|s| <[u8; 4]>::try_from(s).ok())
    {
        Some(b) => f64::from(f32::from_le_bytes(b)),
        None => 0.0,
    }
}

/// Infallible cursor for the 1 kHz fast paths: the caller has checked the exact size, and
/// float validity is tracked in a flag instead of an early return per element.
#[derive(Debug)]
pub(crate) struct FastReader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Set when a float is non-finite or a bool byte is not 0/1.
    pub(crate) bad: bool,
}

impl<'a> FastReader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self {
            buf,
            pos: 0,
            bad: false,
        }
    }

    #[inline(always)]
    pub(crate) fn u8(&mut self) -> u8 {
        let v = self.buf.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        v
    }

    #[inline(always)]
    pub(crate) fn u64(&mut self) -> u64 {
        let v = match self
            .buf
            .get(self.pos..self.pos + 8)
            .and_then(|s| <[u8; 8]>::try_from(s).ok())
        {
            Some(b) => u64::from_le_bytes(b),
            None => 0,
        };
        self.pos += 8;
        v
    }

    #[inline(always)]
    pub(crate) fn floats<const N: usize>(&mut self, p: Precision) -> [f64; N] {
        let mut out = [0.0; N];
        let mut finite = true;
        match p {
            Precision::F64 => {
                for (i, x) in out.iter_mut().enumerate() {
                    *x = load_f64(self.buf, self.pos + 8 * i);
                    finite &= x.is_finite();
                }
                self.pos += 8 * N;
            }
            Precision::F32 => {
                for (i, x) in out.iter_mut().enumerate() {
                    *x = load_f32(self.buf, self.pos + 4 * i);
                    finite &= x.is_finite();
                }
                self.pos += 4 * N;
            }
        }
        self.bad |= !finite;
        out
    }

    /// Fills `out` in place with f64 (`F32 = false`) or f32 (`F32 = true`) floats, without a
    /// finiteness check (the caller
    /// validated the region with [`all_finite`]).
    #[inline(always)]
    pub(crate) fn fill_raw<const F32: bool>(&mut self, out: &mut [f64]) {
        let width = if F32 { 4 } else { 8 };
        let n = out.len();
        let Some(src) = self.buf.get(self.pos..self.pos + width * n) else {
            self.bad = true;
            return;
        };
        self.pos += width * n;
        if F32 {
            for (x, c) in out.iter_mut().zip(src.chunks_exact(4)) {
                *x = f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
            }
        } else {
            for (x, c) in out.iter_mut().zip(src.chunks_exact(8)) {
                *x = f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
            }
        }
    }

    /// `N` bools packed as bits (bit i = byte i).
    #[inline(always)]
    pub(crate) fn bool_bits<const N: usize>(&mut self) -> u64 {
        let mut bits = 0u64;
        let mut invalid = 0u8;
        if let Some(s) = self.buf.get(self.pos..self.pos + N) {
            for (i, &b) in s.iter().enumerate() {
                invalid |= b & !1;
                bits |= u64::from(b & 1) << i;
            }
        } else {
            invalid = 1;
        }
        self.pos += N;
        self.bad |= invalid != 0;
        bits
    }

    #[inline(always)]
    pub(crate) fn bool(&mut self) -> bool {
        let b = self.u8();
        self.bad |= b > 1;
        b == 1
    }
}

/// Infallible writer for the fast paths: the caller has checked the buffer size; invalid
/// floats (non-finite, or overflowing f32) set `bad` instead of returning early.
#[derive(Debug)]
pub(crate) struct FastWriter<'a> {
    buf: &'a mut [u8],
    pos: usize,
    /// Set when a float could not be encoded faithfully.
    pub(crate) bad: bool,
}

impl<'a> FastWriter<'a> {
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        Self {
            buf,
            pos: 0,
            bad: false,
        }
    }

    #[inline(always)]
    pub(crate) fn bytes<const N: usize>(&mut self, b: [u8; N]) {
        if let Some(d) = self.buf.get_mut(self.pos..self.pos + N) {
            d.copy_from_slice(&b);
        }
        self.pos += N;
    }

    #[inline(always)]
    pub(crate) fn u8(&mut self, v: u8) {
        self.bytes([v]);
    }

    #[inline(always)]
    pub(crate) fn u64(&mut self, v: u64) {
        self.bytes(v.to_le_bytes());
    }

    #[inline(always)]
    pub(crate) fn floats(&mut self, values: &[f64], p: Precision) {
        let mut finite = true;
        match p {
            Precision::F64 => {
                for &v in values {
                    finite &= v.is_finite();
                    self.bytes(v.to_le_bytes());
                }
            }
            Precision::F32 => {
                for &v in values {
                    let n = v as f32;
                    finite &= n.is_finite();
                    self.bytes(n.to_le_bytes());
                }
            }
        }
        self.bad |= !finite;
    }

    #[inline(always)]
    pub(crate) fn bool_bits<const N: usize>(&mut self, bits: u64) {
        if let Some(d) = self.buf.get_mut(self.pos..self.pos + N) {
            for (i, b) in d.iter_mut().enumerate() {
                *b = ((bits >> i) & 1) as u8;
            }
        }
        self.pos += N;
    }
}

/// True if every little-endian f64 (`F32 = false`) or f32 (`F32 = true`) in `bytes` is finite
/// (exponent not all ones). One branch-free pass the compiler vectorises.
#[inline(always)]
pub(crate) fn all_finite<const F32: bool>(bytes: &[u8]) -> bool {
    let mut nonfinite = 0u32;
    if F32 {
        const EXP: u32 = 0x7f80_0000;
        for c in bytes.chunks_exact(4) {
            let w = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            nonfinite |= u32::from(w & EXP == EXP);
        }
    } else {
        const EXP: u64 = 0x7ff0_0000_0000_0000;
        for c in bytes.chunks_exact(8) {
            let w = u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
            nonfinite |= u32::from(w & EXP == EXP);
        }
    }
    nonfinite == 0
}
