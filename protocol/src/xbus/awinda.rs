//! Awinda master (station / dongle) and MTw payloads: the 46-byte AwindaSnapshot, the 70-byte
//! FullSnapshot, MasterIndication (0x46), MasterSettings (0x8B) and the radio messages.
//!
//! Documented layouts follow xsens_awinda.md §3–§5. Items marked `Inferred:` are this
//! project's best guess; a serial capture of MT Manager talking to a station settles them.

use super::Error;
use super::wire::{Reader, Writer};

/// A unit quaternion in (w, x, y, z) order, Hamilton convention.
pub type Quaternion = [f64; 4];

/// Scale of the snapshot's quaternion components: 1.0 = 2^31.
pub const QUATERNION_SCALE: f64 = 2_147_483_648.0;
/// Scale of the snapshot's velocity integral: 1 m/s = 2^16.
pub const VELOCITY_SCALE: f64 = 65_536.0;
/// Inferred: magnetometer scale 2^-12 a.u. per count (0.01 µT per count is the alternative).
pub const MAG_SCALE_AU: f64 = 1.0 / 4096.0;
/// Low bits of each sent quaternion component that are always zero on the wire (18
/// significant bits were observed); the encoder quantises the same way.
pub const QUATERNION_ZERO_BITS: u32 = 14;
/// Low bits of each velocity component that are always zero on the wire.
pub const VELOCITY_ZERO_BITS: u32 = 4;

/// Status-word flags of a snapshot (xssnapshot.h).
pub mod status {
    /// Accelerometer clipping x, y, z.
    pub const ACC_CLIP_X: u16 = 0x0001;
    /// Accelerometer clipping y.
    pub const ACC_CLIP_Y: u16 = 0x0002;
    /// Accelerometer clipping z.
    pub const ACC_CLIP_Z: u16 = 0x0004;
    /// Gyroscope clipping x.
    pub const GYR_CLIP_X: u16 = 0x0008;
    /// Gyroscope clipping y.
    pub const GYR_CLIP_Y: u16 = 0x0010;
    /// Gyroscope clipping z.
    pub const GYR_CLIP_Z: u16 = 0x0020;
    /// Magnetometer clipping x.
    pub const MAG_CLIP_X: u16 = 0x0040;
    /// Magnetometer clipping y.
    pub const MAG_CLIP_Y: u16 = 0x0080;
    /// Magnetometer clipping z.
    pub const MAG_CLIP_Z: u16 = 0x0100;
    /// The magnetometer sample is new.
    pub const MAG_IS_NEW: u16 = 0x0200;
    /// The barometer sample is new (every second frame at 100 Hz).
    pub const BARO_IS_NEW: u16 = 0x0400;
    /// "Rotation": index (w=0, x=1, y=2, z=3) of the quaternion component left out.
    pub const ROTATION_MASK: u16 = 0x1800;
    /// Shift of the rotation field.
    pub const ROTATION_SHIFT: u16 = 11;
}

/// AwindaSnapshot (XDI 0xC810, retransmitted 0xC811): 46 bytes, big-endian. Cumulative
/// orientation and velocity integrals since the MTw's integrator started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AwindaSnapshot {
    /// Offset 0: the MTw's device id (0x00B4…).
    pub device_id: u32,
    /// Offset 4: update-rate frame counter (wraps at 2^32).
    pub frame_number: u32,
    /// Offset 8: the three quaternion components other than the largest, scale 2^-31, in the
    /// cyclic order after the omitted index (see [`AwindaSnapshot::rotation_index`]).
    pub iq: [i32; 3],
    /// Offset 20: velocity integral in the integrator's frame, 2^-16 m/s, wrapping mod 2^32.
    pub iv: [i32; 3],
    /// Offset 32: magnetic field, body frame, raw counts (scale unconfirmed).
    pub mag: [i16; 3],
    /// Offset 38: pressure in Pa [INF].
    pub baro: i32,
    /// Offset 42: status flags, see [`status`].
    pub status: u16,
    /// Offset 44: accelerometer clipping counter.
    pub acc_clipping: u8,
    /// Offset 45: gyroscope clipping counter.
    pub gyr_clipping: u8,
}

impl AwindaSnapshot {
    /// Encoded size.
    pub const LEN: usize = 46;

    /// A snapshot of MTw `device_id` at `frame_number` with identity orientation, zero
    /// velocity and no flags (a starting point for emulators).
    pub fn new(device_id: u32, frame_number: u32) -> Self {
        Self {
            device_id,
            frame_number,
            iq: [0; 3],
            iv: [0; 3],
            mag: [0; 3],
            baro: 0,
            status: 0,
            acc_clipping: 0,
            gyr_clipping: 0,
        }
    }

    /// Decodes exactly 46 bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, Error> {
        if bytes.len() != Self::LEN {
            return Err(Error::PayloadLength {
                what: "AwindaSnapshot",
                got: bytes.len(),
            });
        }
        let mut r = Reader::new(bytes);
        Ok(Self {
            device_id: r.u32()?,
            frame_number: r.u32()?,
            iq: [r.i32()?, r.i32()?, r.i32()?],
            iv: [r.i32()?, r.i32()?, r.i32()?],
            mag: [r.i16()?, r.i16()?, r.i16()?],
            baro: r.i32()?,
            status: r.u16()?,
            acc_clipping: r.u8()?,
            gyr_clipping: r.u8()?,
        })
    }

    /// Encodes into 46 bytes.
    pub fn to_bytes(&self) -> [u8; 46] {
        let mut out = [0u8; 46];
        let mut w = Writer::new(&mut out);
        // The buffer is exactly the encoded size, so these writes cannot fail.
        let _ = (|| -> Result<(), Error> {
            w.u32(self.device_id)?;
            w.u32(self.frame_number)?;
            for v in self.iq {
                w.i32(v)?;
            }
            for v in self.iv {
                w.i32(v)?;
            }
            for v in self.mag {
                w.i16(v)?;
            }
            w.i32(self.baro)?;
            w.u16(self.status)?;
            w.u8(self.acc_clipping)?;
            w.u8(self.gyr_clipping)
        })();
        out
    }

    /// Index k (w=0, x=1, y=2, z=3) of the component left out of `iq` (status bits 11–12).
    pub fn rotation_index(&self) -> usize {
        usize::from((self.status & status::ROTATION_MASK) >> status::ROTATION_SHIFT)
    }

    /// Whether the magnetometer sample is new.
    pub fn mag_is_new(&self) -> bool {
        self.status & status::MAG_IS_NEW != 0
    }

    /// Whether the barometer sample is new.
    pub fn baro_is_new(&self) -> bool {
        self.status & status::BARO_IS_NEW != 0
    }

    /// The full unit quaternion (w, x, y, z): the sent components c at positions (k+1),
    /// (k+2), (k+3) mod 4 and the omitted one +√(1 − Σc²).
    pub fn quaternion(&self) -> Result<Quaternion, Error> {
        let k = self.rotation_index();
        let c = self.iq.map(|v| f64::from(v) / QUATERNION_SCALE);
        let sum_squares: f64 = c.iter().map(|v| v * v).sum();
        // Quantisation can push the sum a hair above 1 for a component near ±1.
        if sum_squares > 1.0 + 1e-6 {
            return Err(Error::QuaternionNorm { sum_squares });
        }
        let mut q = [0.0; 4];
        for (j, cj) in c.iter().enumerate() {
            if let Some(slot) = q.get_mut((k + 1 + j) % 4) {
                *slot = *cj;
            }
        }
        if let Some(slot) = q.get_mut(k) {
            *slot = (1.0 - sum_squares).max(0.0).sqrt();
        }
        Ok(q)
    }

    /// Sets `iq` and the rotation bits from a quaternion: normalise, pick the largest
    /// |component| as the omitted one (flipping the sign of q so it is positive), and
    /// quantise the other three at 2^-31 with the low 14 bits zero.
    pub fn set_quaternion(&mut self, q: Quaternion) -> Result<(), Error> {
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !norm.is_finite() || norm == 0.0 {
            return Err(Error::InvalidQuaternion);
        }
        let mut k = 0;
        for i in 1..4 {
            if q[i].abs() > q[k].abs() {
                k = i;
            }
        }
        let sign = if q[k] < 0.0 { -1.0 } else { 1.0 };
        let step = f64::from(1u32 << QUATERNION_ZERO_BITS);
        for j in 0..3 {
            let c = sign * q[(k + 1 + j) % 4] / norm;
            let units = (c * QUATERNION_SCALE / step).round();
            // |c| ≤ 1/√2 for the non-largest components, so this always fits.
            self.iq[j] = (units * step).clamp(-QUATERNION_SCALE, QUATERNION_SCALE - step) as i32;
        }
        self.status = (self.status & !status::ROTATION_MASK)
            | (((k as u16) << status::ROTATION_SHIFT) & status::ROTATION_MASK);
        Ok(())
    }

    /// The velocity integral in m/s (as sent: wraps at ±32768 m/s).
    pub fn velocity(&self) -> [f64; 3] {
        self.iv.map(|v| f64::from(v) / VELOCITY_SCALE)
    }

    /// Sets `iv` from a velocity integral in m/s, wrapping mod 2^32 and keeping the low 4 bits
    /// zero like the MTw.
    pub fn set_velocity(&mut self, v: [f64; 3]) -> Result<(), Error> {
        let step = f64::from(1u32 << VELOCITY_ZERO_BITS);
        for (slot, vi) in self.iv.iter_mut().zip(v) {
            if !vi.is_finite() {
                return Err(Error::InvalidValue {
                    what: "snapshot velocity",
                    value: vi.to_bits(),
                });
            }
            let units = (vi * VELOCITY_SCALE / step).round();
            // Wrap in integer arithmetic: rem_euclid keeps it in range before the cast.
            let wrapped = (units.rem_euclid(f64::from(1u32 << (32 - VELOCITY_ZERO_BITS)))) as u32;
            *slot = (wrapped << VELOCITY_ZERO_BITS) as i32;
        }
        Ok(())
    }

    /// Inferred: magnetic field in a.u. assuming 2^-12 per count.
    pub fn mag_au(&self) -> [f64; 3] {
        self.mag.map(|v| f64::from(v) * MAG_SCALE_AU)
    }

    /// Velocity increment between two snapshots in m/s: wrap32(iV_k − iV_{k−1}) · 2^-16
    /// (xsens_awinda.md §4b step 2), in the integrator's reference frame.
    pub fn velocity_increment(prev: &Self, cur: &Self) -> [f64; 3] {
        let mut dv = [0.0; 3];
        for ((d, a), b) in dv.iter_mut().zip(prev.iv).zip(cur.iv) {
            *d = f64::from(b.wrapping_sub(a)) / VELOCITY_SCALE;
        }
        dv
    }

    /// Orientation increment in the body frame: dq = conj(q_{k−1}) ⊗ q_k (§4b step 4).
    pub fn orientation_increment(prev: &Self, cur: &Self) -> Result<Quaternion, Error> {
        let a = prev.quaternion()?;
        let b = cur.quaternion()?;
        Ok(quat_mul([a[0], -a[1], -a[2], -a[3]], b))
    }
}

/// Hamilton product a ⊗ b of (w, x, y, z) quaternions.
pub fn quat_mul(a: Quaternion, b: Quaternion) -> Quaternion {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// FullSnapshot (XDI 0xC820): 70 bytes, used by non-Awinda products; order per xssnapshot.h.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FullSnapshot {
    /// Frame number (u16).
    pub frame_number: u16,
    /// Timestamp (u64).
    pub timestamp: u64,
    /// Quaternion integral (4 × i32).
    pub iq: [i32; 4],
    /// Velocity integral (3 × i64).
    pub iv: [i64; 3],
    /// Magnetic field (3 × i32).
    pub mag: [i32; 3],
    /// Pressure.
    pub baro: i32,
    /// Accelerometer clipping counter.
    pub acc_clipping: u8,
    /// Gyroscope clipping counter.
    pub gyr_clipping: u8,
    /// Status flags.
    pub status: u16,
}

impl FullSnapshot {
    /// Encoded size.
    pub const LEN: usize = 70;

    /// Decodes exactly 70 bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, Error> {
        if bytes.len() != Self::LEN {
            return Err(Error::PayloadLength {
                what: "FullSnapshot",
                got: bytes.len(),
            });
        }
        let mut r = Reader::new(bytes);
        Ok(Self {
            frame_number: r.u16()?,
            timestamp: r.u64()?,
            iq: [r.i32()?, r.i32()?, r.i32()?, r.i32()?],
            iv: [r.i64()?, r.i64()?, r.i64()?],
            mag: [r.i32()?, r.i32()?, r.i32()?],
            baro: r.i32()?,
            acc_clipping: r.u8()?,
            gyr_clipping: r.u8()?,
            status: r.u16()?,
        })
    }

    /// Encodes into 70 bytes.
    pub fn to_bytes(&self) -> [u8; 70] {
        let mut out = [0u8; 70];
        let mut w = Writer::new(&mut out);
        let _ = (|| -> Result<(), Error> {
            w.u16(self.frame_number)?;
            w.u64(self.timestamp)?;
            for v in self.iq {
                w.i32(v)?;
            }
            for v in self.iv {
                w.i64(v)?;
            }
            for v in self.mag {
                w.i32(v)?;
            }
            w.i32(self.baro)?;
            w.u8(self.acc_clipping)?;
            w.u8(self.gyr_clipping)?;
            w.u16(self.status)
        })();
        out
    }
}

/// One record of the 0x18 indication: an MTw and (most likely) its packet error rate in %.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PacketErrorRate {
    /// MTw device id.
    pub device_id: u32,
    /// Inferred: packet error rate in percent.
    pub value: u8,
}

/// MasterIndication (0x46): asynchronous notices from the station; byte 0 is the code.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum MasterIndication {
    /// Code 0x11 (7 B): recording started. Inferred meaning of the fields.
    RecordingStarted {
        /// Inferred: station time in ms.
        station_time_ms: u32,
        /// Inferred: low 16 bits of the start frame.
        frame_low: u16,
    },
    /// Code 0x12 (7 B): recording stopped; same layout as 0x11.
    RecordingStopped {
        /// Inferred: station time in ms.
        station_time_ms: u32,
        /// Inferred: low 16 bits of the stop frame.
        frame_low: u16,
    },
    /// Code 0x18 (1 + 5·N B, N = 32 seen): per-slot MTw id and u8, in radio slot order,
    /// about once per second. Inferred: the u8 is the packet error rate in %.
    PacketErrorRates(Vec<PacketErrorRate>),
    /// Code 0x1A (6 B, BID = the MTw's): MTw id and a u8 (56–114 seen). Meaning unknown.
    Indication1A {
        /// MTw device id.
        device_id: u32,
        /// Unknown value.
        value: u8,
    },
    /// Any other code with its bytes after the code.
    Other {
        /// Indication code.
        code: u8,
        /// Remaining bytes.
        data: Vec<u8>,
    },
}

impl MasterIndication {
    /// Decodes a 0x46 payload.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        let mut r = Reader::new(payload);
        let code = r.u8().map_err(|_| Error::PayloadLength {
            what: "MasterIndication",
            got: 0,
        })?;
        let len_err = Error::PayloadLength {
            what: "MasterIndication",
            got: payload.len(),
        };
        let out = match code {
            0x11 | 0x12 => {
                if payload.len() != 7 {
                    return Err(len_err);
                }
                let station_time_ms = r.u32()?;
                let frame_low = r.u16()?;
                if code == 0x11 {
                    MasterIndication::RecordingStarted {
                        station_time_ms,
                        frame_low,
                    }
                } else {
                    MasterIndication::RecordingStopped {
                        station_time_ms,
                        frame_low,
                    }
                }
            }
            0x18 => {
                if (payload.len() - 1) % 5 != 0 {
                    return Err(len_err);
                }
                let mut v = Vec::with_capacity((payload.len() - 1) / 5);
                while r.remaining() > 0 {
                    v.push(PacketErrorRate {
                        device_id: r.u32()?,
                        value: r.u8()?,
                    });
                }
                MasterIndication::PacketErrorRates(v)
            }
            0x1A => {
                if payload.len() != 6 {
                    return Err(len_err);
                }
                MasterIndication::Indication1A {
                    device_id: r.u32()?,
                    value: r.u8()?,
                }
            }
            _ => MasterIndication::Other {
                code,
                data: r.bytes(r.remaining())?.to_vec(),
            },
        };
        r.finish()?;
        Ok(out)
    }

    /// Encodes the 0x46 payload.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            MasterIndication::RecordingStarted {
                station_time_ms,
                frame_low,
            }
            | MasterIndication::RecordingStopped {
                station_time_ms,
                frame_low,
            } => {
                let code = if matches!(self, MasterIndication::RecordingStarted { .. }) {
                    0x11
                } else {
                    0x12
                };
                out.push(code);
                out.extend_from_slice(&station_time_ms.to_be_bytes());
                out.extend_from_slice(&frame_low.to_be_bytes());
            }
            MasterIndication::PacketErrorRates(v) => {
                out.push(0x18);
                for e in v {
                    out.extend_from_slice(&e.device_id.to_be_bytes());
                    out.push(e.value);
                }
            }
            MasterIndication::Indication1A { device_id, value } => {
                out.push(0x1A);
                out.extend_from_slice(&device_id.to_be_bytes());
                out.push(*value);
            }
            MasterIndication::Other { code, data } => {
                out.push(*code);
                out.extend_from_slice(data);
            }
        }
        out
    }
}

/// MasterSettings (0x8B), 147 bytes, partly decoded (§3b). Unknown regions are kept verbatim.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MasterSettings {
    /// Offset 0: master device id.
    pub device_id: u32,
    /// Offset 4–23: product code, space-padded ASCII (kept raw, 20 bytes).
    pub product_code: Vec<u8>,
    /// Offset 24–29: unknown (02 00 01 00 0C 00 seen).
    pub unknown_24: Vec<u8>,
    /// Offset 30: update rate in Hz (u16; "most likely").
    pub update_rate: u16,
    /// Offset 32–145: unknown (two blocks starting with 0x07, possibly sync/slot tables).
    pub unknown_32: Vec<u8>,
    /// Offset 146: radio channel.
    pub radio_channel: u8,
}

impl MasterSettings {
    /// Encoded size.
    pub const LEN: usize = 147;

    /// Inferred: settings with the unknown regions filled as in the public recordings
    /// (24: 02 00 01 00 0C 00; 32 and 89: 0x07 followed by 8-byte records 00 40 00 …).
    pub fn new(device_id: u32, product_code: &str, update_rate: u16, radio_channel: u8) -> Self {
        let mut code = product_code.as_bytes().to_vec();
        code.resize(20, b' ');
        let mut unknown_32 = vec![0u8; 114];
        let mut block = |start: usize, records: usize| {
            if let Some(b) = unknown_32.get_mut(start) {
                *b = 0x07;
            }
            for i in 0..records {
                if let Some(b) = unknown_32.get_mut(start + 2 + 8 * i) {
                    *b = 0x40;
                }
            }
        };
        block(0, 4);
        block(89 - 32, 5);
        Self {
            device_id,
            product_code: code,
            unknown_24: vec![0x02, 0x00, 0x01, 0x00, 0x0C, 0x00],
            update_rate,
            unknown_32,
            radio_channel,
        }
    }

    /// The product code without padding.
    pub fn product_code_str(&self) -> String {
        String::from_utf8_lossy(&self.product_code)
            .trim_end_matches([' ', '\0'])
            .to_string()
    }

    /// Decodes exactly 147 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() != Self::LEN {
            return Err(Error::PayloadLength {
                what: "MasterSettings",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        Ok(Self {
            device_id: r.u32()?,
            product_code: r.bytes(20)?.to_vec(),
            unknown_24: r.bytes(6)?.to_vec(),
            update_rate: r.u16()?,
            unknown_32: r.bytes(114)?.to_vec(),
            radio_channel: r.u8()?,
        })
    }

    /// Encodes; the raw regions must have their documented lengths (20, 6, 114).
    pub fn to_bytes(&self) -> Result<Vec<u8>, Error> {
        for (what, v, n) in [
            ("MasterSettings product code", &self.product_code, 20),
            ("MasterSettings bytes 24-29", &self.unknown_24, 6),
            ("MasterSettings bytes 32-145", &self.unknown_32, 114),
        ] {
            if v.len() != n {
                return Err(Error::PayloadLength { what, got: v.len() });
            }
        }
        let mut out = Vec::with_capacity(Self::LEN);
        out.extend_from_slice(&self.device_id.to_be_bytes());
        out.extend_from_slice(&self.product_code);
        out.extend_from_slice(&self.unknown_24);
        out.extend_from_slice(&self.update_rate.to_be_bytes());
        out.extend_from_slice(&self.unknown_32);
        out.push(self.radio_channel);
        Ok(out)
    }
}

/// Lowest IEEE 802.15.4 channel the Awinda radio uses.
pub const MIN_RADIO_CHANNEL: u8 = 11;
/// Highest channel.
pub const MAX_RADIO_CHANNEL: u8 = 25;

fn check_channel(ch: u16) -> Result<u8, Error> {
    match u8::try_from(ch) {
        Ok(c) if (MIN_RADIO_CHANNEL..=MAX_RADIO_CHANNEL).contains(&c) => Ok(c),
        _ => Err(Error::InvalidValue {
            what: "radio channel (11..=25)",
            value: u64::from(ch),
        }),
    }
}

/// Inferred: EnableMaster (0xB2) payload = the channel as a big-endian u16 `[00 ch]`.
pub fn encode_enable_master(channel: u8) -> Result<[u8; 2], Error> {
    let c = check_channel(u16::from(channel))?;
    Ok([0, c])
}

/// Inferred: decodes an EnableMaster payload; accepts the u16 form `[00 ch]` and a bare `[ch]`.
pub fn decode_enable_master(payload: &[u8]) -> Result<u8, Error> {
    match payload {
        [c] => check_channel(u16::from(*c)),
        [hi, lo] => check_channel(u16::from_be_bytes([*hi, *lo])),
        _ => Err(Error::PayloadLength {
            what: "EnableMaster",
            got: payload.len(),
        }),
    }
}

/// Inferred: ReqRadioChannel reply (0xB7) = i16 channel, −1 when the radio is off. A single
/// byte (0xFF = off) is accepted too. `None` means off.
pub fn decode_radio_channel(payload: &[u8]) -> Result<Option<u8>, Error> {
    let raw: i16 = match payload {
        [c] => i16::from(*c as i8),
        [hi, lo] => i16::from_be_bytes([*hi, *lo]),
        _ => {
            return Err(Error::PayloadLength {
                what: "RadioChannel",
                got: payload.len(),
            });
        }
    };
    if raw == -1 {
        return Ok(None);
    }
    let ch = u16::try_from(raw).map_err(|_| Error::InvalidValue {
        what: "radio channel (11..=25)",
        value: u64::from(raw as u16),
    })?;
    check_channel(ch).map(Some)
}

/// Inferred: encodes a ReqRadioChannel reply as i16 (−1 = off).
pub fn encode_radio_channel(channel: Option<u8>) -> Result<[u8; 2], Error> {
    match channel {
        None => Ok((-1i16).to_be_bytes()),
        Some(c) => encode_enable_master(c),
    }
}

/// What an InfoRequest (0xC8) asks for (xsinforequest.h).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum InfoRequest {
    /// 0: battery level.
    BatteryLevel,
    /// 1: GNSS satellite info.
    GnssSvInfo,
}

impl InfoRequest {
    /// Decodes the 1-byte request code.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        match payload {
            [0] => Ok(InfoRequest::BatteryLevel),
            [1] => Ok(InfoRequest::GnssSvInfo),
            [v] => Err(Error::InvalidValue {
                what: "InfoRequest code",
                value: u64::from(*v),
            }),
            _ => Err(Error::PayloadLength {
                what: "InfoRequest",
                got: payload.len(),
            }),
        }
    }
    /// The code byte.
    pub fn code(self) -> u8 {
        match self {
            InfoRequest::BatteryLevel => 0,
            InfoRequest::GnssSvInfo => 1,
        }
    }
}

/// ReqFrameRates reply (0xCB): the XDI the request named, then the supported rates.
/// Inferred: the rates are a list of big-endian u16 in Hz (sorted descending by XDA).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrameRates {
    /// The XDI echoed from the request (documented).
    pub xdi: u16,
    /// Inferred: supported update rates in Hz.
    pub rates: Vec<u16>,
}

impl FrameRates {
    /// Decodes the reply.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() < 2 || payload.len() % 2 != 0 {
            return Err(Error::PayloadLength {
                what: "FrameRates",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        let xdi = r.u16()?;
        let mut rates = Vec::with_capacity(r.remaining() / 2);
        while r.remaining() > 0 {
            rates.push(r.u16()?);
        }
        Ok(Self { xdi, rates })
    }
    /// Encodes the reply.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = self.xdi.to_be_bytes().to_vec();
        for r in &self.rates {
            out.extend_from_slice(&r.to_be_bytes());
        }
        out
    }
}

/// Inferred: wireless configuration (0xBA) carrying the four device parameters XDA sets
/// before the radio is on, in this order: PacketErrorRate report (u8 bool), ExtendedBuffer
/// (u8 bool), UplinkTimeout (u16 s), SyncLossTimeout (u16 s).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WirelessConfig {
    /// Report the packet error rate per child.
    pub packet_error_rate: bool,
    /// Extended retransmission buffer.
    pub extended_buffer: bool,
    /// Station-side uplink timeout (s).
    pub uplink_timeout_s: u16,
    /// MTw-side sync loss timeout (s).
    pub sync_loss_timeout_s: u16,
}

impl WirelessConfig {
    /// Encoded size.
    pub const LEN: usize = 6;
    /// Decodes 6 bytes.
    pub fn decode(payload: &[u8]) -> Result<Self, Error> {
        if payload.len() != Self::LEN {
            return Err(Error::PayloadLength {
                what: "WirelessConfig",
                got: payload.len(),
            });
        }
        let mut r = Reader::new(payload);
        let b = |v: u8, what| match v {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(Error::InvalidValue {
                what,
                value: u64::from(v),
            }),
        };
        Ok(Self {
            packet_error_rate: b(r.u8()?, "WirelessConfig packet error rate flag")?,
            extended_buffer: b(r.u8()?, "WirelessConfig extended buffer flag")?,
            uplink_timeout_s: r.u16()?,
            sync_loss_timeout_s: r.u16()?,
        })
    }
    /// Encodes 6 bytes.
    pub fn to_bytes(&self) -> [u8; 6] {
        let u = self.uplink_timeout_s.to_be_bytes();
        let s = self.sync_loss_timeout_s.to_be_bytes();
        [
            u8::from(self.packet_error_rate),
            u8::from(self.extended_buffer),
            u[0],
            u[1],
            s[0],
            s[1],
        ]
    }
}
