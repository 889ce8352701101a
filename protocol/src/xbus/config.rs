//! MTi configuration payloads: output configuration (0xC0), baud codes (0x18), option flags
//! (0x48), firmware/hardware versions, product code, alignment rotation, sync settings and the
//! legacy Configuration (0x0D) that also lists Awinda MTws.

use super::Error;
use super::wire::Reader;

/// Rate value meaning "every packet / maximum".
pub const RATE_MAX: u16 = 0xFFFF;

/// One output: an XDI (with precision/frame bits) and its rate in Hz.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OutputSetting {
    /// Data identifier.
    pub xdi: u16,
    /// Output rate in Hz; 0xFFFF = every packet / maximum.
    pub rate: u16,
}

/// Req/SetOutputConfiguration (0xC0) payload and its 0xC1 echo: N × {u16 XDI, u16 rate}.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OutputConfiguration(pub Vec<OutputSetting>);

impl OutputConfiguration {
    /// Decodes N × 4 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() % 4 != 0 {
            return Err(Error::PayloadLength {
                what: "OutputConfiguration",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        let mut v = Vec::with_capacity(payload.len() / 4);
        while r.remaining() > 0 {
            v.push(OutputSetting {
                xdi: r.u16()?,
                rate: r.u16()?,
            });
        }
        Ok(Self(v))
    }

    /// Encodes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(4 * self.0.len());
        for s in &self.0 {
            out.extend_from_slice(&s.xdi.to_be_bytes());
            out.extend_from_slice(&s.rate.to_be_bytes());
        }
        out
    }

    /// The Awinda "update rate" form seen as the station's 0xC1: AwindaSnapshot at `rate` Hz
    /// (`C8 10 00 64` for 100 Hz).
    pub fn awinda_snapshot(rate: u16) -> Self {
        Self(vec![OutputSetting {
            xdi: super::mtdata2::xdi::AWINDA_SNAPSHOT,
            rate,
        }])
    }
}

/// Baud-rate code (mtdef.py).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum BaudCode {
    /// 0x80: 921600.
    B921600,
    /// 0x0A: 921600 (alternative code).
    B921600Alt,
    /// 0x00: 460800.
    B460800,
    /// 0x01: 230400.
    B230400,
    /// 0x02: 115200.
    B115200,
    /// 0x03: 76800.
    B76800,
    /// 0x04: 57600.
    B57600,
    /// 0x05: 38400.
    B38400,
    /// 0x06: 28800.
    B28800,
    /// 0x07: 19200.
    B19200,
    /// 0x08: 14400.
    B14400,
    /// 0x09: 9600.
    B9600,
    /// 0x0B: 4800.
    B4800,
    /// 0x0C: 2000000.
    B2000000,
    /// 0x0D: listed by mtdef for both 3686400 and 4000000 (upstream mistake); baud unknown.
    Code0D,
}

impl BaudCode {
    const TABLE: [(BaudCode, u8, Option<u32>); 15] = [
        (BaudCode::B921600, 0x80, Some(921_600)),
        (BaudCode::B921600Alt, 0x0A, Some(921_600)),
        (BaudCode::B460800, 0x00, Some(460_800)),
        (BaudCode::B230400, 0x01, Some(230_400)),
        (BaudCode::B115200, 0x02, Some(115_200)),
        (BaudCode::B76800, 0x03, Some(76_800)),
        (BaudCode::B57600, 0x04, Some(57_600)),
        (BaudCode::B38400, 0x05, Some(38_400)),
        (BaudCode::B28800, 0x06, Some(28_800)),
        (BaudCode::B19200, 0x07, Some(19_200)),
        (BaudCode::B14400, 0x08, Some(14_400)),
        (BaudCode::B9600, 0x09, Some(9_600)),
        (BaudCode::B4800, 0x0B, Some(4_800)),
        (BaudCode::B2000000, 0x0C, Some(2_000_000)),
        (BaudCode::Code0D, 0x0D, None),
    ];

    /// Code for a wire byte; unknown codes are an error.
    pub fn from_raw(raw: u8) -> Result<Self, Error> {
        Self::TABLE
            .iter()
            .find(|(_, r, _)| *r == raw)
            .map(|(c, _, _)| *c)
            .ok_or(Error::InvalidValue {
                what: "baud code",
                value: u64::from(raw),
            })
    }
    /// The wire byte.
    pub fn raw(self) -> u8 {
        Self::TABLE
            .iter()
            .find(|(c, _, _)| *c == self)
            .map(|(_, r, _)| *r)
            .unwrap_or_default()
    }
    /// Baud rate, if unambiguous.
    pub fn baud(self) -> Option<u32> {
        Self::TABLE
            .iter()
            .find(|(c, _, _)| *c == self)
            .and_then(|(_, _, b)| *b)
    }
    /// The (primary) code for a baud rate.
    pub fn from_baud(baud: u32) -> Option<Self> {
        Self::TABLE
            .iter()
            .find(|(_, _, b)| *b == Some(baud))
            .map(|(c, _, _)| *c)
    }
}

/// SetOptionFlags (0x48) payload: flags to set and flags to clear.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OptionFlags {
    /// Set mask.
    pub set: u32,
    /// Clear mask.
    pub clear: u32,
}

impl OptionFlags {
    /// Decodes 8 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() != 8 {
            return Err(Error::PayloadLength {
                what: "OptionFlags",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        Ok(Self {
            set: r.u32()?,
            clear: r.u32()?,
        })
    }
    /// Encodes 8 bytes.
    pub fn to_bytes(&self) -> [u8; 8] {
        let mut out = [0u8; 8];
        out[..4].copy_from_slice(&self.set.to_be_bytes());
        out[4..].copy_from_slice(&self.clear.to_be_bytes());
        out
    }
}

/// Firmware revision (0x13): 3 bytes, or 11 with build number and svn revision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FirmwareRevision {
    /// Major.
    pub major: u8,
    /// Minor.
    pub minor: u8,
    /// Revision.
    pub revision: u8,
    /// Build number and svn revision, when the 11-byte form is used.
    pub build: Option<(u32, u32)>,
}

impl FirmwareRevision {
    /// Decodes 3 or 11 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        let mut r = Reader::new(payload);
        match payload.len() {
            3 | 11 => {
                let (major, minor, revision) = (r.u8()?, r.u8()?, r.u8()?);
                let build = if payload.len() == 11 {
                    Some((r.u32()?, r.u32()?))
                } else {
                    None
                };
                Ok(Self {
                    major,
                    minor,
                    revision,
                    build,
                })
            }
            n => Err(Error::PayloadLength {
                what: "FirmwareRevision",
                got: n,
            }),
        }
    }
    /// Encodes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = vec![self.major, self.minor, self.revision];
        if let Some((b, s)) = self.build {
            out.extend_from_slice(&b.to_be_bytes());
            out.extend_from_slice(&s.to_be_bytes());
        }
        out
    }
}

/// Hardware version (0x1F): major, minor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct HardwareVersion {
    /// Major.
    pub major: u8,
    /// Minor.
    pub minor: u8,
}

impl HardwareVersion {
    /// Decodes 2 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        match payload {
            [major, minor] => Ok(Self {
                major: *major,
                minor: *minor,
            }),
            _ => Err(Error::PayloadLength {
                what: "HardwareVersion",
                got: payload.len(),
            }),
        }
    }
}

/// Maximum product code length.
pub const PRODUCT_CODE_MAX: usize = 20;

/// Decodes a product code (0x1D): printable ASCII, up to 20 bytes, padding (spaces, NULs)
/// removed.
pub fn decode_product_code(payload: &[u8]) -> Result<String, Error> {
    Ok(product_code_exact(payload)?
        .trim_end_matches([' ', '\0'])
        .to_string())
}

/// Validates a product code payload and returns it as text with any padding kept.
pub fn product_code_exact(payload: &[u8]) -> Result<String, Error> {
    if payload.len() > PRODUCT_CODE_MAX {
        return Err(Error::PayloadLength {
            what: "ProductCode",
            got: payload.len(),
        });
    }
    if let Some(bad) = payload
        .iter()
        .find(|b| !(b.is_ascii_graphic() || **b == b' ' || **b == 0))
    {
        return Err(Error::InvalidValue {
            what: "product code byte",
            value: u64::from(*bad),
        });
    }
    Ok(String::from_utf8_lossy(payload).into_owned())
}

/// Encodes a product code (at most 20 ASCII bytes, not padded).
pub fn encode_product_code(code: &str) -> Result<Vec<u8>, Error> {
    if code.len() > PRODUCT_CODE_MAX || !code.is_ascii() {
        return Err(Error::PayloadLength {
            what: "ProductCode",
            got: code.len(),
        });
    }
    Ok(code.as_bytes().to_vec())
}

/// Alignment rotation (0xEC): u8 frame selector and a float32 quaternion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AlignmentRotation {
    /// 0 = sensor alignment, 1 = local alignment.
    pub frame: u8,
    /// Quaternion (w, x, y, z).
    pub q: [f32; 4],
}

impl AlignmentRotation {
    /// Decodes 17 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() != 17 {
            return Err(Error::PayloadLength {
                what: "AlignmentRotation",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        let frame = r.u8()?;
        let q = [r.f32()?, r.f32()?, r.f32()?, r.f32()?];
        if q.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite { xdi: 0 });
        }
        Ok(Self { frame, q })
    }
    /// Encodes 17 bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = vec![self.frame];
        for v in self.q {
            out.extend_from_slice(&v.to_be_bytes());
        }
        out
    }
}

/// One 12-byte sync setting record (kept raw; the field layout is not in the spec).
pub type SyncSetting = [u8; 12];

/// Decodes sync settings (0x2C/0x2D): N × 12 bytes.
pub fn decode_sync_settings(payload: &[u8]) -> Result<Vec<SyncSetting>, Error> {
    if payload.len() % 12 != 0 {
        return Err(Error::PayloadLength {
            what: "SyncSettings",
            got: payload.len(),
        });
    }
    let mut r = Reader::new(payload);
    let mut v = Vec::with_capacity(payload.len() / 12);
    while r.remaining() > 0 {
        v.push(r.array::<12>()?);
    }
    Ok(v)
}

/// One device record of a Configuration (20 bytes).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DeviceRecord {
    /// Record offset 0: device id.
    pub device_id: u32,
    /// Record offset 4: 8 reserved bytes.
    pub reserved: [u8; 8],
    /// Record offset 12: filter profile.
    pub filter_profile: u16,
    /// Record offset 14: firmware version (major, minor, revision).
    pub firmware: [u8; 3],
    /// Record offset 17: filter type.
    pub filter_type: u8,
    /// Record offset 18: filter version (major, minor).
    pub filter_version: [u8; 2],
}

/// Configuration (0x0D): a 98-byte master section and one 20-byte record per device
/// (118 bytes for an MTi; the Awinda station lists every connected MTw in BID order).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DeviceConfiguration {
    /// Offset 0: master device id.
    pub master_device_id: u32,
    /// Offset 4: sampling period (0x0480 seen).
    pub sampling_period: u16,
    /// Offset 6: skip factor.
    pub skip_factor: u16,
    /// Offset 8–15: not described (kept raw, 8 bytes).
    pub unknown_8: [u8; 8],
    /// Offset 16–31: date and time, ASCII (kept raw, 16 bytes).
    pub date_time: [u8; 16],
    /// Offset 32–95: reserved / opaque (kept raw, 64 bytes).
    pub reserved_32: Vec<u8>,
    /// Device records (count at offset 96).
    pub devices: Vec<DeviceRecord>,
}

impl DeviceConfiguration {
    /// Size of the master section.
    pub const MASTER_LEN: usize = 98;
    /// Size of a device record.
    pub const RECORD_LEN: usize = 20;

    /// A configuration with zeroed opaque regions.
    pub fn new(master_device_id: u32, sampling_period: u16, devices: Vec<DeviceRecord>) -> Self {
        Self {
            master_device_id,
            sampling_period,
            skip_factor: 0,
            unknown_8: [0; 8],
            date_time: [b'0'; 16],
            reserved_32: vec![0; 64],
            devices,
        }
    }

    /// Decodes; the device count must match the records present.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() < Self::MASTER_LEN
            || (payload.len() - Self::MASTER_LEN) % Self::RECORD_LEN != 0
        {
            return Err(Error::PayloadLength {
                what: "Configuration",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        let master_device_id = r.u32()?;
        let sampling_period = r.u16()?;
        let skip_factor = r.u16()?;
        let unknown_8 = r.array::<8>()?;
        let date_time = r.array::<16>()?;
        let reserved_32 = r.bytes(64)?.to_vec();
        let declared = usize::from(r.u16()?);
        let records = r.remaining() / Self::RECORD_LEN;
        if declared != records {
            return Err(Error::DeviceCount { declared, records });
        }
        let mut devices = Vec::with_capacity(records);
        for _ in 0..records {
            devices.push(DeviceRecord {
                device_id: r.u32()?,
                reserved: r.array::<8>()?,
                filter_profile: r.u16()?,
                firmware: r.array::<3>()?,
                filter_type: r.u8()?,
                filter_version: r.array::<2>()?,
            });
        }
        Ok(Self {
            master_device_id,
            sampling_period,
            skip_factor,
            unknown_8,
            date_time,
            reserved_32,
            devices,
        })
    }

    /// Encodes; `reserved_32` must be 64 bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, Error> {
        if self.reserved_32.len() != 64 {
            return Err(Error::PayloadLength {
                what: "Configuration bytes 32-95",
                got: self.reserved_32.len(),
            });
        }
        let count = u16::try_from(self.devices.len()).map_err(|_| Error::PayloadTooLong {
            len: self.devices.len(),
            max: usize::from(u16::MAX),
        })?;
        let mut out = Vec::with_capacity(Self::MASTER_LEN + Self::RECORD_LEN * self.devices.len());
        out.extend_from_slice(&self.master_device_id.to_be_bytes());
        out.extend_from_slice(&self.sampling_period.to_be_bytes());
        out.extend_from_slice(&self.skip_factor.to_be_bytes());
        out.extend_from_slice(&self.unknown_8);
        out.extend_from_slice(&self.date_time);
        out.extend_from_slice(&self.reserved_32);
        out.extend_from_slice(&count.to_be_bytes());
        for d in &self.devices {
            out.extend_from_slice(&d.device_id.to_be_bytes());
            out.extend_from_slice(&d.reserved);
            out.extend_from_slice(&d.filter_profile.to_be_bytes());
            out.extend_from_slice(&d.firmware);
            out.push(d.filter_type);
            out.extend_from_slice(&d.filter_version);
        }
        Ok(out)
    }
}
