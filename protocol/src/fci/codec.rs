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
