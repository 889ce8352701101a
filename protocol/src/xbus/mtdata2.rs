//! MTData2 (0x36): a sequence of items `{u16 XDI, u8 size, size bytes}`, all big-endian.
//!
//! XDI bits: group `& 0xF800`, type `& 0xFFF0`, precision `& 0x0003` (float32, fixed 12.20,
//! fixed 16.32, float64) and coordinate frame `& 0x000C` (ENU, NED, NWU). A size of 255
//! continues in the next item with the same XDI. Unknown XDIs decode to [`DataItem::Raw`].

use super::awinda::{AwindaSnapshot, FullSnapshot};
use super::wire::{Reader, Writer, to_vec};
use super::{Error, Frame, MessageId};

/// Numeric format of real values, from XDI bits 0–1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Precision {
    /// 0: IEEE-754 single, 4 bytes.
    Float32,
    /// 1: fixed point 12.20: i32 / 2^20, 4 bytes.
    Fixed1220,
    /// 2: fixed point 16.32, 6 bytes: u32 fraction then i16 integer part (XDA's
    /// `XsMessage_setDataFP1632` writes the fraction first); value = (int·2^32 + frac) / 2^32.
    Fixed1632,
    /// 3: IEEE-754 double, 8 bytes.
    Float64,
}

impl Precision {
    /// Bytes per value.
    pub const fn size(self) -> usize {
        match self {
            Precision::Float32 | Precision::Fixed1220 => 4,
            Precision::Fixed1632 => 6,
            Precision::Float64 => 8,
        }
    }
    /// XDI bits.
    pub const fn bits(self) -> u16 {
        match self {
            Precision::Float32 => 0,
            Precision::Fixed1220 => 1,
            Precision::Fixed1632 => 2,
            Precision::Float64 => 3,
        }
    }
    /// From XDI bits 0–1.
    pub const fn from_xdi(xdi: u16) -> Self {
        match xdi & 0x3 {
            0 => Precision::Float32,
            1 => Precision::Fixed1220,
            2 => Precision::Fixed1632,
            _ => Precision::Float64,
        }
    }
}

/// Coordinate frame of vector and orientation outputs, from XDI bits 2–3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum CoordinateFrame {
    /// 0x0: East-North-Up (default).
    Enu,
    /// 0x4: North-East-Down.
    Ned,
    /// 0x8: North-West-Up.
    Nwu,
}

impl CoordinateFrame {
    /// XDI bits.
    pub const fn bits(self) -> u16 {
        match self {
            CoordinateFrame::Enu => 0x0,
            CoordinateFrame::Ned => 0x4,
            CoordinateFrame::Nwu => 0x8,
        }
    }
    /// From XDI bits 2–3; 0xC is undefined.
    pub const fn from_xdi(xdi: u16) -> Option<Self> {
        match xdi & 0xC {
            0x0 => Some(CoordinateFrame::Enu),
            0x4 => Some(CoordinateFrame::Ned),
            0x8 => Some(CoordinateFrame::Nwu),
            _ => None,
        }
    }
}

/// Precision and coordinate frame of a real-valued item (the XDI's low nibble).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct RealFormat {
    /// Number format.
    pub precision: Precision,
    /// Coordinate frame.
    pub frame: CoordinateFrame,
}

impl RealFormat {
    /// float32 in ENU, the device default.
    pub const FLOAT32_ENU: RealFormat = RealFormat {
        precision: Precision::Float32,
        frame: CoordinateFrame::Enu,
    };
    /// A format with the ENU frame.
    pub const fn enu(precision: Precision) -> Self {
        RealFormat {
            precision,
            frame: CoordinateFrame::Enu,
        }
    }
    /// The low nibble of the XDI.
    pub const fn bits(self) -> u16 {
        self.precision.bits() | self.frame.bits()
    }
    /// From an XDI's low nibble.
    pub const fn from_xdi(xdi: u16) -> Option<Self> {
        match CoordinateFrame::from_xdi(xdi) {
            Some(frame) => Some(RealFormat {
                precision: Precision::from_xdi(xdi),
                frame,
            }),
            None => None,
        }
    }
}

/// Well-known XDI values (type part; real-valued ones take precision/frame bits).
pub mod xdi {
    /// Temperature (°C), 1 real.
    pub const TEMPERATURE: u16 = 0x0810;
    /// UTC time (12 bytes).
    pub const UTC_TIME: u16 = 0x1010;
    /// Packet counter, u16.
    pub const PACKET_COUNTER: u16 = 0x1020;
    /// Sample time fine, u32.
    pub const SAMPLE_TIME_FINE: u16 = 0x1060;
    /// Sample time coarse, u32.
    pub const SAMPLE_TIME_COARSE: u16 = 0x1070;
    /// Frame range (start, end u16), MTw.
    pub const FRAME_RANGE: u16 = 0x1080;
    /// Packet counter, u8.
    pub const PACKET_COUNTER8: u16 = 0x1090;
    /// Orientation quaternion (w, x, y, z), 4 reals.
    pub const QUATERNION: u16 = 0x2010;
    /// Rotation matrix, 9 reals.
    pub const ROTATION_MATRIX: u16 = 0x2020;
    /// Euler angles roll, pitch, yaw in degrees, 3 reals.
    pub const EULER_ANGLES: u16 = 0x2030;
    /// Barometric pressure, u32 Pa.
    pub const BARO_PRESSURE: u16 = 0x3010;
    /// Velocity increment, 3 reals.
    pub const DELTA_V: u16 = 0x4010;
    /// Acceleration (m/s²), 3 reals.
    pub const ACCELERATION: u16 = 0x4020;
    /// Free acceleration, 3 reals.
    pub const FREE_ACCELERATION: u16 = 0x4030;
    /// High-rate acceleration, 3 reals.
    pub const ACCELERATION_HR: u16 = 0x4040;
    /// Trigger input 1 (line, polarity, timestamp, frame), MTw.
    pub const TRIGGER_IN1: u16 = 0x4810;
    /// Trigger input 2, MTw.
    pub const TRIGGER_IN2: u16 = 0x4820;
    /// Rate of turn (rad/s), 3 reals.
    pub const RATE_OF_TURN: u16 = 0x8020;
    /// Orientation increment quaternion, 4 reals.
    pub const DELTA_Q: u16 = 0x8030;
    /// High-rate rate of turn, 3 reals.
    pub const RATE_OF_TURN_HR: u16 = 0x8040;
    /// Magnetic field (a.u.), 3 reals.
    pub const MAGNETIC_FIELD: u16 = 0xC020;
    /// Awinda snapshot (46 bytes); 0xC811 = retransmitted.
    pub const AWINDA_SNAPSHOT: u16 = 0xC810;
    /// Retransmission flag of the snapshot XDI.
    pub const RETRANSMISSION_FLAG: u16 = 0x0001;
    /// Full snapshot (70 bytes, other products).
    pub const FULL_SNAPSHOT: u16 = 0xC820;
    /// Status byte, u8.
    pub const STATUS_BYTE: u16 = 0xE010;
    /// Status word, u32.
    pub const STATUS_WORD: u16 = 0xE020;
    /// RSSI, i8 dBm.
    pub const RSSI: u16 = 0xE040;
    /// Device id, u32.
    pub const DEVICE_ID: u16 = 0xE080;
    /// Location id, u16.
    pub const LOCATION_ID: u16 = 0xE090;
    /// Group mask as mtdevice.py uses it.
    pub const GROUP_MASK: u16 = 0xF800;
    /// Full type mask.
    pub const TYPE_MASK: u16 = 0xFFF0;
}

/// Name of an XDI's type (precision/frame bits ignored for real-valued types), or "Unknown".
pub fn xdi_name(id: u16) -> &'static str {
    if let Some(kind) = RealKind::from_type(id & xdi::TYPE_MASK) {
        return kind.name();
    }
    match id {
        xdi::UTC_TIME => "UtcTime",
        xdi::PACKET_COUNTER => "PacketCounter",
        xdi::SAMPLE_TIME_FINE => "SampleTimeFine",
        xdi::SAMPLE_TIME_COARSE => "SampleTimeCoarse",
        xdi::FRAME_RANGE => "FrameRange",
        xdi::PACKET_COUNTER8 => "PacketCounter8",
        xdi::BARO_PRESSURE => "BaroPressure",
        xdi::TRIGGER_IN1 => "TriggerIn1",
        xdi::TRIGGER_IN2 => "TriggerIn2",
        0xC810 | 0xC811 => "AwindaSnapshot",
        xdi::FULL_SNAPSHOT => "FullSnapshot",
        xdi::STATUS_BYTE => "StatusByte",
        xdi::STATUS_WORD => "StatusWord",
        xdi::RSSI => "Rssi",
        xdi::DEVICE_ID => "DeviceId",
        xdi::LOCATION_ID => "LocationId",
        _ => "Unknown",
    }
}

/// UTC time item (0x1010), 12 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct UtcTime {
    /// Nanoseconds of the second.
    pub nanoseconds: u32,
    /// Year.
    pub year: u16,
    /// Month 1–12.
    pub month: u8,
    /// Day 1–31.
    pub day: u8,
    /// Hour.
    pub hour: u8,
    /// Minute.
    pub minute: u8,
    /// Second.
    pub second: u8,
    /// Validity flags.
    pub flags: u8,
}

/// Trigger-input item (0x4810 / 0x4820), 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TriggerData {
    /// Sync line.
    pub line: u8,
    /// Polarity.
    pub polarity: u8,
    /// Timestamp.
    pub timestamp: u32,
    /// Frame number.
    pub frame: u16,
}

/// Which real-valued quantity an item carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum RealKind {
    /// 0x0810, 1 value.
    Temperature,
    /// 0x2010, 4 values.
    Quaternion,
    /// 0x2020, 9 values.
    RotationMatrix,
    /// 0x2030, 3 values.
    EulerAngles,
    /// 0x4010, 3 values.
    DeltaV,
    /// 0x4020, 3 values.
    Acceleration,
    /// 0x4030, 3 values.
    FreeAcceleration,
    /// 0x4040, 3 values.
    AccelerationHr,
    /// 0x8020, 3 values.
    RateOfTurn,
    /// 0x8030, 4 values.
    DeltaQ,
    /// 0x8040, 3 values.
    RateOfTurnHr,
    /// 0xC020, 3 values.
    MagneticField,
}

impl RealKind {
    /// Kind for an XDI's type part.
    pub const fn from_type(t: u16) -> Option<Self> {
        use RealKind::*;
        Some(match t {
            xdi::TEMPERATURE => Temperature,
            xdi::QUATERNION => Quaternion,
            xdi::ROTATION_MATRIX => RotationMatrix,
            xdi::EULER_ANGLES => EulerAngles,
            xdi::DELTA_V => DeltaV,
            xdi::ACCELERATION => Acceleration,
            xdi::FREE_ACCELERATION => FreeAcceleration,
            xdi::ACCELERATION_HR => AccelerationHr,
            xdi::RATE_OF_TURN => RateOfTurn,
            xdi::DELTA_Q => DeltaQ,
            xdi::RATE_OF_TURN_HR => RateOfTurnHr,
            xdi::MAGNETIC_FIELD => MagneticField,
            _ => return None,
        })
    }
    /// XDI type part.
    pub const fn type_id(self) -> u16 {
        use RealKind::*;
        match self {
            Temperature => xdi::TEMPERATURE,
            Quaternion => xdi::QUATERNION,
            RotationMatrix => xdi::ROTATION_MATRIX,
            EulerAngles => xdi::EULER_ANGLES,
            DeltaV => xdi::DELTA_V,
            Acceleration => xdi::ACCELERATION,
            FreeAcceleration => xdi::FREE_ACCELERATION,
            AccelerationHr => xdi::ACCELERATION_HR,
            RateOfTurn => xdi::RATE_OF_TURN,
            DeltaQ => xdi::DELTA_Q,
            RateOfTurnHr => xdi::RATE_OF_TURN_HR,
            MagneticField => xdi::MAGNETIC_FIELD,
        }
    }
    /// Name as in the XDI table.
    pub const fn name(self) -> &'static str {
        use RealKind::*;
        match self {
            Temperature => "Temperature",
            Quaternion => "Quaternion",
            RotationMatrix => "RotationMatrix",
            EulerAngles => "EulerAngles",
            DeltaV => "DeltaV",
            Acceleration => "Acceleration",
            FreeAcceleration => "FreeAcceleration",
            AccelerationHr => "AccelerationHR",
            RateOfTurn => "RateOfTurn",
            DeltaQ => "DeltaQ",
            RateOfTurnHr => "RateOfTurnHR",
            MagneticField => "MagneticField",
        }
    }

    /// Number of values.
    pub const fn count(self) -> usize {
        use RealKind::*;
        match self {
            Temperature => 1,
            Quaternion | DeltaQ => 4,
            RotationMatrix => 9,
            _ => 3,
        }
    }
}

/// One decoded MTData2 item.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum DataItem {
    /// 0x1020 packet counter.
    PacketCounter(u16),
    /// 0x1090 8-bit packet counter.
    PacketCounter8(u8),
    /// 0x1060 sample time fine (units of 100 µs are [INF]).
    SampleTimeFine(u32),
    /// 0x1070 sample time coarse (seconds).
    SampleTimeCoarse(u32),
    /// 0x1010 UTC time.
    UtcTime(UtcTime),
    /// 0x1080 frame range (MTw).
    FrameRange {
        /// Start frame.
        start: u16,
        /// End frame.
        end: u16,
    },
    /// 0x0810 temperature (°C).
    Temperature {
        /// Value.
        value: f64,
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x2010 orientation quaternion (w, x, y, z).
    Quaternion {
        /// q0 (w), q1, q2, q3.
        q: [f64; 4],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x2020 rotation matrix a…i in wire order (column-major is [INF]).
    RotationMatrix {
        /// Elements in wire order.
        m: [f64; 9],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x2030 Euler angles roll, pitch, yaw (degrees).
    EulerAngles {
        /// Roll, pitch, yaw.
        rpy: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x4010 velocity increment.
    DeltaV {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x4020 acceleration (m/s²).
    Acceleration {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x4030 free acceleration (gravity removed).
    FreeAcceleration {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x4040 high-rate acceleration.
    AccelerationHr {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x8020 rate of turn (rad/s).
    RateOfTurn {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x8030 orientation increment quaternion.
    DeltaQ {
        /// w, x, y, z.
        q: [f64; 4],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x8040 high-rate rate of turn.
    RateOfTurnHr {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0xC020 magnetic field (arbitrary units).
    MagneticField {
        /// x, y, z.
        v: [f64; 3],
        /// Precision and frame bits.
        format: RealFormat,
    },
    /// 0x3010 barometric pressure (Pa).
    BaroPressure(u32),
    /// 0x4810 trigger input 1.
    TriggerIn1(TriggerData),
    /// 0x4820 trigger input 2.
    TriggerIn2(TriggerData),
    /// 0xC810 / 0xC811 Awinda snapshot.
    AwindaSnapshot {
        /// The snapshot.
        snapshot: AwindaSnapshot,
        /// XDI bit 0: sent again after missing its live slot.
        retransmitted: bool,
    },
    /// 0xC820 full snapshot.
    FullSnapshot(FullSnapshot),
    /// 0xE010 status byte.
    StatusByte(u8),
    /// 0xE020 status word.
    StatusWord(u32),
    /// 0xE040 RSSI (dBm).
    Rssi(i8),
    /// 0xE080 device id.
    DeviceId(u32),
    /// 0xE090 location id.
    LocationId(u16),
    /// Any XDI this codec does not type, with its bytes.
    Raw {
        /// The data identifier.
        xdi: u16,
        /// The item's bytes.
        data: Vec<u8>,
    },
}

fn fixed_len(xdi: u16, expected: usize, got: usize) -> Result<(), Error> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::ItemLength { xdi, expected, got })
    }
}

fn read_real(r: &mut Reader<'_>, xdi: u16, p: Precision) -> Result<f64, Error> {
    let v = match p {
        Precision::Float32 => f64::from(r.f32()?),
        Precision::Float64 => r.f64()?,
        Precision::Fixed1220 => f64::from(r.i32()?) / 1_048_576.0,
        Precision::Fixed1632 => {
            let frac = r.u32()?;
            let int = r.i16()?;
            let raw = (i64::from(int) << 32) | i64::from(frac);
            raw as f64 / 4_294_967_296.0
        }
    };
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::NonFinite { xdi })
    }
}

fn write_real(w: &mut Writer<'_>, xdi: u16, p: Precision, v: f64) -> Result<(), Error> {
    if !v.is_finite() {
        return Err(Error::NonFinite { xdi });
    }
    let out_of_range = Error::OutOfRange { xdi, value: v };
    match p {
        Precision::Float32 => {
            let f = v as f32;
            if !f.is_finite() {
                return Err(out_of_range);
            }
            w.put(&f.to_be_bytes())
        }
        Precision::Float64 => w.put(&v.to_be_bytes()),
        Precision::Fixed1220 => {
            let scaled = (v * 1_048_576.0).round();
            if !(-2_147_483_648.0..=2_147_483_647.0).contains(&scaled) {
                return Err(out_of_range);
            }
            w.i32(scaled as i32)
        }
        Precision::Fixed1632 => {
            let scaled = (v * 4_294_967_296.0).round();
            const LIMIT: f64 = 140_737_488_355_328.0; // 2^47
            if !(-LIMIT..LIMIT).contains(&scaled) {
                return Err(out_of_range);
            }
            let raw = scaled as i64;
            w.u32((raw & 0xFFFF_FFFF) as u32)?;
            w.i16((raw >> 32) as i16)
        }
    }
}

impl DataItem {
    /// Decodes one item from its XDI and (reassembled) data.
    pub fn decode(xdi: u16, data: &[u8]) -> Result<DataItem, Error> {
        let len = data.len();
        let mut r = Reader::new(data);
        let ty = xdi & xdi::TYPE_MASK;
        if let (Some(kind), Some(format)) = (RealKind::from_type(ty), RealFormat::from_xdi(xdi)) {
            let n = kind.count();
            fixed_len(xdi, n * format.precision.size(), len)?;
            let mut vals = [0.0f64; 9];
            for slot in vals.iter_mut().take(n) {
                *slot = read_real(&mut r, xdi, format.precision)?;
            }
            return Ok(Self::from_reals(kind, &vals, format));
        }
        let item = match xdi {
            xdi::PACKET_COUNTER => {
                fixed_len(xdi, 2, len)?;
                DataItem::PacketCounter(r.u16()?)
            }
            xdi::PACKET_COUNTER8 => {
                fixed_len(xdi, 1, len)?;
                DataItem::PacketCounter8(r.u8()?)
            }
            xdi::SAMPLE_TIME_FINE => {
                fixed_len(xdi, 4, len)?;
                DataItem::SampleTimeFine(r.u32()?)
            }
            xdi::SAMPLE_TIME_COARSE => {
                fixed_len(xdi, 4, len)?;
                DataItem::SampleTimeCoarse(r.u32()?)
            }
            xdi::UTC_TIME => {
                fixed_len(xdi, 12, len)?;
                DataItem::UtcTime(UtcTime {
                    nanoseconds: r.u32()?,
                    year: r.u16()?,
                    month: r.u8()?,
                    day: r.u8()?,
                    hour: r.u8()?,
                    minute: r.u8()?,
                    second: r.u8()?,
                    flags: r.u8()?,
                })
            }
            xdi::FRAME_RANGE => {
                fixed_len(xdi, 4, len)?;
                DataItem::FrameRange {
                    start: r.u16()?,
                    end: r.u16()?,
                }
            }
            xdi::BARO_PRESSURE => {
                fixed_len(xdi, 4, len)?;
                DataItem::BaroPressure(r.u32()?)
            }
            xdi::TRIGGER_IN1 | xdi::TRIGGER_IN2 => {
                fixed_len(xdi, 8, len)?;
                let t = TriggerData {
                    line: r.u8()?,
                    polarity: r.u8()?,
                    timestamp: r.u32()?,
                    frame: r.u16()?,
                };
                if xdi == xdi::TRIGGER_IN1 {
                    DataItem::TriggerIn1(t)
                } else {
                    DataItem::TriggerIn2(t)
                }
            }
            0xC810 | 0xC811 => {
                fixed_len(xdi, AwindaSnapshot::LEN, len)?;
                DataItem::AwindaSnapshot {
                    snapshot: AwindaSnapshot::decode(data)?,
                    retransmitted: xdi & xdi::RETRANSMISSION_FLAG != 0,
                }
            }
            xdi::FULL_SNAPSHOT => {
                fixed_len(xdi, FullSnapshot::LEN, len)?;
                DataItem::FullSnapshot(FullSnapshot::decode(data)?)
            }
            xdi::STATUS_BYTE => {
                fixed_len(xdi, 1, len)?;
                DataItem::StatusByte(r.u8()?)
            }
            xdi::STATUS_WORD => {
                fixed_len(xdi, 4, len)?;
                DataItem::StatusWord(r.u32()?)
            }
            xdi::RSSI => {
                fixed_len(xdi, 1, len)?;
                DataItem::Rssi(r.i8()?)
            }
            xdi::DEVICE_ID => {
                fixed_len(xdi, 4, len)?;
                DataItem::DeviceId(r.u32()?)
            }
            xdi::LOCATION_ID => {
                fixed_len(xdi, 2, len)?;
                DataItem::LocationId(r.u16()?)
            }
            _ => DataItem::Raw {
                xdi,
                data: data.to_vec(),
            },
        };
        Ok(item)
    }

    fn from_reals(kind: RealKind, v: &[f64; 9], format: RealFormat) -> DataItem {
        let v3 = [v[0], v[1], v[2]];
        let v4 = [v[0], v[1], v[2], v[3]];
        match kind {
            RealKind::Temperature => DataItem::Temperature {
                value: v[0],
                format,
            },
            RealKind::Quaternion => DataItem::Quaternion { q: v4, format },
            RealKind::RotationMatrix => DataItem::RotationMatrix { m: *v, format },
            RealKind::EulerAngles => DataItem::EulerAngles { rpy: v3, format },
            RealKind::DeltaV => DataItem::DeltaV { v: v3, format },
            RealKind::Acceleration => DataItem::Acceleration { v: v3, format },
            RealKind::FreeAcceleration => DataItem::FreeAcceleration { v: v3, format },
            RealKind::AccelerationHr => DataItem::AccelerationHr { v: v3, format },
            RealKind::RateOfTurn => DataItem::RateOfTurn { v: v3, format },
            RealKind::DeltaQ => DataItem::DeltaQ { q: v4, format },
            RealKind::RateOfTurnHr => DataItem::RateOfTurnHr { v: v3, format },
            RealKind::MagneticField => DataItem::MagneticField { v: v3, format },
        }
    }

    /// The real values of a real-valued item, with its kind and format.
    pub fn reals(&self) -> Option<(RealKind, &[f64], RealFormat)> {
        use DataItem::*;
        Some(match self {
            Temperature { value, format } => {
                (RealKind::Temperature, core::slice::from_ref(value), *format)
            }
            Quaternion { q, format } => (RealKind::Quaternion, &q[..], *format),
            RotationMatrix { m, format } => (RealKind::RotationMatrix, &m[..], *format),
            EulerAngles { rpy, format } => (RealKind::EulerAngles, &rpy[..], *format),
            DeltaV { v, format } => (RealKind::DeltaV, &v[..], *format),
            Acceleration { v, format } => (RealKind::Acceleration, &v[..], *format),
            FreeAcceleration { v, format } => (RealKind::FreeAcceleration, &v[..], *format),
            AccelerationHr { v, format } => (RealKind::AccelerationHr, &v[..], *format),
            RateOfTurn { v, format } => (RealKind::RateOfTurn, &v[..], *format),
            DeltaQ { q, format } => (RealKind::DeltaQ, &q[..], *format),
            RateOfTurnHr { v, format } => (RealKind::RateOfTurnHr, &v[..], *format),
            MagneticField { v, format } => (RealKind::MagneticField, &v[..], *format),
            _ => return None,
        })
    }

    /// The XDI this item is sent with.
    pub fn xdi(&self) -> u16 {
        if let Some((kind, _, format)) = self.reals() {
            return kind.type_id() | format.bits();
        }
        use DataItem::*;
        match self {
            PacketCounter(_) => xdi::PACKET_COUNTER,
            PacketCounter8(_) => xdi::PACKET_COUNTER8,
            SampleTimeFine(_) => xdi::SAMPLE_TIME_FINE,
            SampleTimeCoarse(_) => xdi::SAMPLE_TIME_COARSE,
            UtcTime(_) => xdi::UTC_TIME,
            FrameRange { .. } => xdi::FRAME_RANGE,
            BaroPressure(_) => xdi::BARO_PRESSURE,
            TriggerIn1(_) => xdi::TRIGGER_IN1,
            TriggerIn2(_) => xdi::TRIGGER_IN2,
            AwindaSnapshot { retransmitted, .. } => {
                xdi::AWINDA_SNAPSHOT | u16::from(*retransmitted)
            }
            FullSnapshot(_) => xdi::FULL_SNAPSHOT,
            StatusByte(_) => xdi::STATUS_BYTE,
            StatusWord(_) => xdi::STATUS_WORD,
            Rssi(_) => xdi::RSSI,
            DeviceId(_) => xdi::DEVICE_ID,
            LocationId(_) => xdi::LOCATION_ID,
            Raw { xdi, .. } => *xdi,
            _ => 0,
        }
    }

    /// A short name for the item, for logs and JSON.
    pub fn name(&self) -> &'static str {
        use DataItem::*;
        match self {
            PacketCounter(_) => "PacketCounter",
            PacketCounter8(_) => "PacketCounter8",
            SampleTimeFine(_) => "SampleTimeFine",
            SampleTimeCoarse(_) => "SampleTimeCoarse",
            UtcTime(_) => "UtcTime",
            FrameRange { .. } => "FrameRange",
            Temperature { .. } => "Temperature",
            Quaternion { .. } => "Quaternion",
            RotationMatrix { .. } => "RotationMatrix",
            EulerAngles { .. } => "EulerAngles",
            DeltaV { .. } => "DeltaV",
            Acceleration { .. } => "Acceleration",
            FreeAcceleration { .. } => "FreeAcceleration",
            AccelerationHr { .. } => "AccelerationHR",
            RateOfTurn { .. } => "RateOfTurn",
            DeltaQ { .. } => "DeltaQ",
            RateOfTurnHr { .. } => "RateOfTurnHR",
            MagneticField { .. } => "MagneticField",
            BaroPressure(_) => "BaroPressure",
            TriggerIn1(_) => "TriggerIn1",
            TriggerIn2(_) => "TriggerIn2",
            AwindaSnapshot { .. } => "AwindaSnapshot",
            FullSnapshot(_) => "FullSnapshot",
            StatusByte(_) => "StatusByte",
            StatusWord(_) => "StatusWord",
            Rssi(_) => "Rssi",
            DeviceId(_) => "DeviceId",
            LocationId(_) => "LocationId",
            Raw { .. } => "Raw",
        }
    }

    /// Writes the item's data (without the XDI/size header).
    fn encode_data(&self, w: &mut Writer<'_>) -> Result<(), Error> {
        let xdi = self.xdi();
        if let Some((_, values, format)) = self.reals() {
            for v in values {
                write_real(w, xdi, format.precision, *v)?;
            }
            return Ok(());
        }
        use DataItem::*;
        match self {
            PacketCounter(v) | LocationId(v) => w.u16(*v),
            PacketCounter8(v) | StatusByte(v) => w.u8(*v),
            SampleTimeFine(v) | SampleTimeCoarse(v) | BaroPressure(v) | StatusWord(v)
            | DeviceId(v) => w.u32(*v),
            UtcTime(t) => {
                w.u32(t.nanoseconds)?;
                w.u16(t.year)?;
                w.put(&[t.month, t.day, t.hour, t.minute, t.second, t.flags])
            }
            FrameRange { start, end } => {
                w.u16(*start)?;
                w.u16(*end)
            }
            TriggerIn1(t) | TriggerIn2(t) => {
                w.put(&[t.line, t.polarity])?;
                w.u32(t.timestamp)?;
                w.u16(t.frame)
            }
            AwindaSnapshot { snapshot, .. } => w.put(&snapshot.to_bytes()),
            FullSnapshot(s) => w.put(&s.to_bytes()),
            Rssi(v) => w.put(&v.to_be_bytes()),
            Raw { data, .. } => w.put(data),
            _ => Ok(()),
        }
    }

    /// Encodes the item with its header(s) into `w`; data of 255 bytes or more is split into
    /// 255-byte continuation items.
    fn encode(&self, w: &mut Writer<'_>) -> Result<(), Error> {
        let xdi = self.xdi();
        if let DataItem::Raw { data, .. } = self {
            let mut chunks = data.chunks(255);
            loop {
                let chunk = chunks.next().unwrap_or_default();
                w.u16(xdi)?;
                w.u8(chunk.len() as u8)?;
                w.put(chunk)?;
                if chunk.len() < 255 {
                    return Ok(());
                }
            }
        }
        w.u16(xdi)?;
        let size_at = w.position();
        w.u8(0)?;
        let start = w.position();
        self.encode_data(w)?;
        let size = w.position() - start;
        w.patch_u8(size_at, size as u8)
    }
}

/// A decoded MTData2 payload.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtData2 {
    /// Items in wire order.
    pub items: Vec<DataItem>,
}

/// Iterates the raw items of an MTData2 payload, joining 255-byte continuations.
fn for_each_raw(
    payload: &[u8],
    mut f: impl FnMut(u16, &[u8]) -> Result<(), Error>,
) -> Result<(), Error> {
    let mut r = Reader::new(payload);
    let mut joined: Vec<u8> = Vec::new();
    while r.remaining() > 0 {
        let header = |r: &mut Reader<'_>| -> Result<(u16, usize), Error> {
            let available = r.remaining();
            if available < 3 {
                return Err(Error::ItemHeaderTruncated { available });
            }
            Ok((r.u16()?, usize::from(r.u8()?)))
        };
        let (xdi, size) = header(&mut r)?;
        let available = r.remaining();
        let data = r.bytes(size).map_err(|_| Error::ItemTruncated {
            xdi,
            declared: size,
            available,
        })?;
        if size < 255 {
            f(xdi, data)?;
            continue;
        }
        joined.clear();
        joined.extend_from_slice(data);
        loop {
            if r.remaining() < 3 || r.peek_u16() != Some(xdi) {
                break;
            }
            let (_, size) = header(&mut r)?;
            let available = r.remaining();
            let data = r.bytes(size).map_err(|_| Error::ItemTruncated {
                xdi,
                declared: size,
                available,
            })?;
            joined.extend_from_slice(data);
            if size < 255 {
                break;
            }
        }
        f(xdi, &joined)?;
    }
    Ok(())
}

impl MtData2 {
    /// Decodes an MTData2 payload (the frame's data bytes).
    pub fn decode(payload: &[u8]) -> Result<MtData2, Error> {
        // Every item needs at least 3 bytes, so this never over-reserves much.
        let mut items = Vec::with_capacity((payload.len() / 3).min(32));
        for_each_raw(payload, |xdi, data| {
            items.push(DataItem::decode(xdi, data)?);
            Ok(())
        })?;
        Ok(MtData2 { items })
    }

    /// Encodes into `out`; returns bytes written.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, Error> {
        let mut w = Writer::new(out);
        for item in &self.items {
            item.encode(&mut w)?;
        }
        Ok(w.position())
    }

    /// Encodes into a new vector.
    pub fn to_bytes(&self) -> Result<Vec<u8>, Error> {
        to_vec(64 + 16 * self.items.len(), |out| self.encode(out))
    }

    /// Wraps the encoded payload in an MTData2 (0x36) frame with `bus_id`.
    pub fn to_frame(&self, bus_id: u8) -> Result<Frame, Error> {
        Ok(Frame::new(bus_id, MessageId::MtData2, self.to_bytes()?))
    }

    /// The first item for which `f` returns `Some`.
    pub fn find<'a, T>(&'a self, f: impl FnMut(&'a DataItem) -> Option<T>) -> Option<T> {
        self.items.iter().find_map(f)
    }
}
