//! MTi emulator: the Xbus configuration state machine of an MTi-class device (sans-IO
//! [`MtiDevice`]) and a runner that serves it on a pseudo-terminal ([`MtiEmulator`]).
//!
//! One device family per [`MtiProduct`] (MTi 1-, 10-, 100- and 600-series) with its output
//! limits: inertial data (ΔV, Δq, acceleration, rate of turn, their HR forms, counters and
//! time stamps) up to the family's internal clock (2000 Hz on the 10/100/600-series),
//! orientation and free acceleration up to 400 Hz. Every output runs on that clock: an
//! output at rate r is sent every round(clock / r) ticks, and SampleTimeFine counts the
//! clock in 100 µs units, so it is consistent at any rate mix. Every MTData2 type the codec
//! knows that an MTi offers, in all four precisions and the ENU, NED and NWU frames.
//!
//! Modelled messages: WakeUp at power-up with the 500 ms answer window [INF], Config and
//! Measurement states, GoToConfig, GoToMeasurement, Reset (ack, then WakeUp again), ReqDID,
//! product code, hardware and firmware version, baud rate, period, error mode, option flags,
//! location id, Req/SetOutputConfiguration (echoed), RestoreFactoryDefaults, SyncSettings,
//! AlignmentRotation (sensor and local), ResetOrientation, ReqData (polled MTData2), the
//! legacy ReqConfiguration 0x0C (118 bytes, or Error 4 by configuration), and Error 4 for
//! every other id; invalid parameters get Error 33. Requests are idempotent, so clients that
//! drain, repeat and retry (mtdevice.py: 30 tries, 0.2 s each) are served.
//!
//! Inferred (no public document gives them; see `docs/xsens.md`): the 1-series clock
//! (1000 Hz) and its 400 Hz orientation limit; rate 0 meaning "with every packet" like
//! 0xFFFF; a rate that does not divide the clock being served at the nearest divisor; the
//! BaroPressure (100 Hz) and magnetometer/temperature (400 Hz) limits; which products offer a
//! barometer or orientation; the ResetOrientation codes; the alignment composition
//! `q_out = q_local ⊗ q ⊗ q_sensor`; the SyncSettings record checks; the 1- and
//! 600-series device ids. Not modelled: baud rate changes on the line, the bandwidth limit of
//! the baud rate (Error 41), filter profiles, legacy MTData (0x32).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::xbus::config::{DeviceRecord, FirmwareRevision, RATE_MAX};
use protocol::xbus::mtdata2::{RealFormat, UtcTime, xdi};
use protocol::xbus::{
    BaudCode, CoordinateFrame, DataItem, DeviceConfiguration, ErrorCode, Frame, Framer, MessageId,
    MtData2, OutputConfiguration, OutputSetting,
};

use super::motion::{GRAVITY, Noise, OrientationSource};
use super::pty::Pty;
use super::quat::{self, Quat, Vec3};

/// Message id of ResetOrientation.
pub const RESET_ORIENTATION: u8 = 0xA4;

/// Legacy output mode bits (SetOutputMode 0xD0, mtdef.py `OutputMode`) the emulator offers.
pub mod legacy_mode {
    /// Temperature.
    pub const TEMPERATURE: u16 = 0x0001;
    /// Calibrated data (acceleration, rate of turn, magnetic field).
    pub const CALIBRATED: u16 = 0x0002;
    /// Orientation.
    pub const ORIENTATION: u16 = 0x0004;
    /// Status byte.
    pub const STATUS: u16 = 0x0800;
}

/// An MTi device family with its documented limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum MtiFamily {
    /// MTi 1-series (MTi-1/2/3/7/8 modules).
    Series1,
    /// MTi 10-series (MTi-10/20/30).
    Series10,
    /// MTi 100-series (MTi-100/200/300, MTi-G-710).
    Series100,
    /// MTi 600-series (MTi-610…680).
    Series600,
}

/// What a product computes on board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum MtiKind {
    /// Inertial data only (MTi-1, -10, -100, -610).
    Imu,
    /// Plus roll and pitch (MTi-2, -20, -200, -620).
    Vru,
    /// Plus heading (MTi-3, -30, -300, -630, and the GNSS/INS products).
    Ahrs,
}

/// An emulated MTi product: family, kind, identity and output limits.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtiProduct {
    /// Family.
    pub family: MtiFamily,
    /// IMU, VRU or AHRS.
    pub kind: MtiKind,
    /// Product code sent in 0x1D.
    pub product_code: String,
    /// Device id sent in 0x01.
    pub device_id: u32,
    /// Internal clock (Hz): the inertial-data limit; every output rate derives from it.
    pub clock_hz: u16,
    /// Limit of orientation outputs and free acceleration (Hz).
    pub orientation_max_hz: u16,
    /// Limit of magnetic field and temperature (Hz).
    pub mag_max_hz: u16,
    /// Limit of barometric pressure (Hz); `None`: no barometer.
    pub baro_max_hz: Option<u16>,
}

impl MtiProduct {
    /// The product for a name such as `mti-300`, `MTi-30`, `mti-3` or `mti-630` (the digits
    /// choose the family and the kind), or `None`.
    pub fn from_name(name: &str) -> Option<Self> {
        let lower = name.trim().to_ascii_lowercase();
        let rest = lower
            .strip_prefix("mti-")
            .or_else(|| lower.strip_prefix("mti"))?;
        let rest = rest.strip_prefix("g-").unwrap_or(rest);
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        let n: u32 = digits.parse().ok()?;
        let (family, model) = match digits.len() {
            1 => (MtiFamily::Series1, n),
            2 => (MtiFamily::Series10, n / 10),
            3 if digits.starts_with('6') => (MtiFamily::Series600, (n - 600) / 10),
            3 => (MtiFamily::Series100, n / 100),
            _ => return None,
        };
        let kind = match model {
            1 => MtiKind::Imu,
            2 => MtiKind::Vru,
            3 | 7 | 8 => MtiKind::Ahrs,
            _ => return None,
        };
        let (code, device_id, clock, baro) = match family {
            // Inferred: id pattern and limits of the 1-series.
            MtiFamily::Series1 => (format!("MTi-{n}-8A7G6"), 0x0C01_1234 | (n << 8), 1000, None),
            MtiFamily::Series10 => (
                format!("MTi-{n}-2A5G4"),
                0x0060_1234 | ((model & 0xF) << 24),
                2000,
                None,
            ),
            MtiFamily::Series100 => (
                format!("MTi-{n}-2A8G4"),
                0x0070_1234 | ((model & 0xF) << 24),
                2000,
                Some(100),
            ),
            // Inferred: 600-series id pattern.
            MtiFamily::Series600 => (
                format!("MTi-{n}-8A1G6"),
                0x0D06_1234 | (n << 8),
                2000,
                Some(100),
            ),
        };
        Some(Self {
            family,
            kind,
            product_code: code,
            device_id,
            clock_hz: clock,
            orientation_max_hz: 400,
            mag_max_hz: 400,
            baro_max_hz: baro,
        })
    }

    /// The MTi-300 (100-series AHRS), the emulator's default.
    pub fn mti_300() -> Self {
        Self {
            family: MtiFamily::Series100,
            kind: MtiKind::Ahrs,
            product_code: "MTi-300-2A8G4".into(),
            device_id: 0x0370_1234,
            clock_hz: 2000,
            orientation_max_hz: 400,
            mag_max_hz: 400,
            baro_max_hz: Some(100),
        }
    }

    /// The rate limit (Hz) of an output type (`xdi & 0xFFF0`), or `None` if this product
    /// does not offer it.
    pub fn limit(&self, ty: u16) -> Option<u16> {
        let clock = self.clock_hz;
        let orientation = (self.kind != MtiKind::Imu).then_some(self.orientation_max_hz);
        match ty {
            xdi::PACKET_COUNTER
            | xdi::PACKET_COUNTER8
            | xdi::SAMPLE_TIME_FINE
            | xdi::SAMPLE_TIME_COARSE
            | xdi::UTC_TIME
            | xdi::STATUS_BYTE
            | xdi::STATUS_WORD
            | xdi::DEVICE_ID
            | xdi::LOCATION_ID
            | xdi::DELTA_V
            | xdi::DELTA_Q
            | xdi::ACCELERATION
            | xdi::ACCELERATION_HR
            | xdi::RATE_OF_TURN
            | xdi::RATE_OF_TURN_HR => Some(clock),
            xdi::QUATERNION | xdi::ROTATION_MATRIX | xdi::EULER_ANGLES | xdi::FREE_ACCELERATION => {
                orientation
            }
            xdi::MAGNETIC_FIELD | xdi::TEMPERATURE => Some(self.mag_max_hz),
            xdi::BARO_PRESSURE => self.baro_max_hz,
            _ => None,
        }
    }
}

/// Configuration of an emulated MTi.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtiEmulatorConfig {
    /// Device id (0x0037xxxx = MTi-300 family... any 0x003/0x006/0x007 id).
    pub device_id: u32,
    /// Product code.
    pub product_code: String,
    /// Family, kind and limits (the id and code above are what the device reports).
    pub product: MtiProduct,
    /// Firmware (major, minor, revision).
    pub firmware: [u8; 3],
    /// Hardware version (major, minor).
    pub hardware: [u8; 2],
    /// Answer the legacy ReqConfiguration (0x0C) with 118 bytes; otherwise Error 4.
    pub answer_legacy_configuration: bool,
    /// Noise seed.
    pub seed: u64,
    /// Orientation noise (degrees, per axis, 1σ).
    pub orientation_noise_deg: f64,
    /// Gyro noise (rad/s, 1σ).
    pub gyro_noise: f64,
    /// Accelerometer noise (m/s², 1σ).
    pub acc_noise: f64,
    /// Magnetometer noise (a.u., 1σ).
    pub mag_noise: f64,
    /// How long the device waits for WakeUpAck before entering Measurement [INF 500 ms].
    pub wakeup_window: Duration,
}

impl Default for MtiEmulatorConfig {
    fn default() -> Self {
        Self::for_product(MtiProduct::mti_300())
    }
}

impl MtiEmulatorConfig {
    /// The defaults for `product` (its id and product code).
    pub fn for_product(product: MtiProduct) -> Self {
        Self {
            device_id: product.device_id,
            product_code: product.product_code.clone(),
            product,
            firmware: [4, 6, 2],
            hardware: [2, 0],
            answer_legacy_configuration: true,
            seed: 1,
            orientation_noise_deg: 0.05,
            gyro_noise: 0.002,
            acc_noise: 0.01,
            mag_noise: 0.002,
            wakeup_window: Duration::from_millis(500),
        }
    }
}

/// The device's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DeviceState {
    /// WakeUp sent, waiting for WakeUpAck.
    WakingUp,
    /// Config state.
    Config,
    /// Measurement state (streaming).
    Measurement,
}

/// The values one MTData2 message carried (before quantisation), in ENU and the sensor frame
/// after alignment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SentSample {
    /// Packet counter.
    pub packet_counter: u16,
    /// Sample time fine (100 µs units).
    pub sample_time_fine: u32,
    /// Tick of the internal clock.
    pub tick: u64,
    /// Orientation quaternion (object to ENU, after alignment).
    pub quaternion: Quat,
    /// Roll, pitch, yaw (degrees), ENU.
    pub euler_deg: Vec3,
    /// Acceleration (m/s²), object frame.
    pub acceleration: Vec3,
    /// Free acceleration (m/s², ENU, gravity removed).
    pub free_acceleration: Vec3,
    /// Rate of turn (rad/s), object frame.
    pub rate_of_turn: Vec3,
    /// Magnetic field (a.u.), object frame.
    pub magnetic_field: Vec3,
}

/// The rotation from ENU to `frame` (applied to earth-frame quantities).
pub fn frame_rotation(frame: CoordinateFrame) -> Quat {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    match frame {
        CoordinateFrame::Enu => quat::IDENTITY,
        // x north, y east, z down: 180° about (1, 1, 0)/√2.
        CoordinateFrame::Ned => [0.0, h, h, 0.0],
        // x north, y west, z up: −90° about z.
        CoordinateFrame::Nwu => [h, 0.0, 0.0, -h],
    }
}

/// One configured output with its decimation.
#[derive(Debug, Clone, Copy)]
struct Scheduled {
    setting: OutputSetting,
    /// Sent every `every` ticks; 0 = with every packet.
    every: u64,
}

/// The sans-IO MTi device.
pub struct MtiDevice {
    cfg: MtiEmulatorConfig,
    state: DeviceState,
    outputs: OutputConfiguration,
    schedule: Vec<Scheduled>,
    packet_every: u64,
    baud: BaudCode,
    period: u16,
    error_mode: u16,
    option_flags: u32,
    location_id: u16,
    sync_settings: Vec<u8>,
    /// Legacy output (MTData 0x32) selected by SetOutputMode/SetOutputSettings.
    legacy: bool,
    legacy_mode: u16,
    legacy_settings: u32,
    rot_sensor: Quat,
    rot_local: Quat,
    counter: u16,
    /// Next tick at which a packet is due.
    next_tick: u64,
    noise: Noise,
    source: Box<dyn OrientationSource>,
}

impl std::fmt::Debug for MtiDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MtiDevice")
            .field("state", &self.state)
            .field("outputs", &self.outputs)
            .field("counter", &self.counter)
            .finish()
    }
}

fn error_frame(code: ErrorCode) -> Frame {
    Frame::master(MessageId::Error, vec![code.raw()])
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// The factory output configuration: packet counter, sample time fine, quaternion at 100 Hz
/// (inertial products: acceleration and rate of turn at 100 Hz instead).
fn factory_outputs(product: &MtiProduct) -> OutputConfiguration {
    let mut v = vec![
        OutputSetting {
            xdi: xdi::PACKET_COUNTER,
            rate: RATE_MAX,
        },
        OutputSetting {
            xdi: xdi::SAMPLE_TIME_FINE,
            rate: RATE_MAX,
        },
    ];
    if product.kind == MtiKind::Imu {
        v.push(OutputSetting {
            xdi: xdi::ACCELERATION,
            rate: 100,
        });
        v.push(OutputSetting {
            xdi: xdi::RATE_OF_TURN,
            rate: 100,
        });
    } else {
        v.push(OutputSetting {
            xdi: xdi::QUATERNION,
            rate: 100,
        });
    }
    OutputConfiguration(v)
}

impl MtiDevice {
    /// A device in WakingUp state with the factory output configuration (packet counter,
    /// sample time fine, quaternion at 100 Hz).
    pub fn new(cfg: MtiEmulatorConfig, source: Box<dyn OrientationSource>) -> Self {
        let noise = Noise::new(cfg.seed);
        let outputs = factory_outputs(&cfg.product);
        let mut d = Self {
            cfg,
            state: DeviceState::WakingUp,
            outputs: OutputConfiguration::default(),
            schedule: Vec::new(),
            packet_every: 1,
            baud: BaudCode::B115200,
            period: 1152,
            error_mode: 1,
            option_flags: 0,
            location_id: 0,
            sync_settings: Vec::new(),
            legacy: false,
            legacy_mode: legacy_mode::ORIENTATION,
            legacy_settings: 0x0000_0001,
            rot_sensor: quat::IDENTITY,
            rot_local: quat::IDENTITY,
            counter: 0,
            next_tick: 0,
            noise,
            source,
        };
        if let Ok(s) = d.plan(&outputs) {
            d.apply(outputs, s);
        }
        d
    }

    /// Current state.
    pub fn state(&self) -> DeviceState {
        self.state
    }

    /// The product emulated.
    pub fn product(&self) -> &MtiProduct {
        &self.cfg.product
    }

    /// The current output configuration.
    pub fn outputs(&self) -> &OutputConfiguration {
        &self.outputs
    }

    /// The internal clock (Hz).
    pub fn clock_hz(&self) -> u32 {
        u32::from(self.cfg.product.clock_hz.max(1))
    }

    /// The tick of the next packet.
    pub fn next_tick(&self) -> u64 {
        self.next_tick
    }

    /// Sensor (object) and local alignment rotations.
    pub fn alignment(&self) -> (Quat, Quat) {
        (self.rot_sensor, self.rot_local)
    }

    /// The WakeUp frame sent at power-up and after Reset.
    pub fn wakeup_frame() -> Frame {
        Frame::master(MessageId::WakeUp, Vec::new())
    }

    /// Power-up again: back to WakingUp (the output configuration is kept, as stored
    /// settings are).
    pub fn power_cycle(&mut self) {
        self.state = DeviceState::WakingUp;
    }

    /// Nobody answered WakeUp in time: start measuring with the stored configuration.
    pub fn wakeup_expired(&mut self) {
        if self.state == DeviceState::WakingUp {
            self.state = DeviceState::Measurement;
        }
    }

    /// Packet rate (Hz) of the MTData2 stream (rounded down).
    pub fn output_rate(&self) -> u16 {
        let r = u64::from(self.clock_hz()) / self.packet_every.max(1);
        u16::try_from(r).unwrap_or(u16::MAX)
    }

    /// Checks an output configuration against the product's limits and derives the schedule.
    fn plan(&self, c: &OutputConfiguration) -> Result<(Vec<Scheduled>, u64), ErrorCode> {
        if c.0.is_empty() || c.0.len() > 32 {
            return Err(ErrorCode::InvalidParameter);
        }
        let clock = u64::from(self.clock_hz());
        let mut schedule = Vec::with_capacity(c.0.len());
        let mut packet_every = 0u64;
        for (i, s) in c.0.iter().enumerate() {
            let ty = s.xdi & xdi::TYPE_MASK;
            if s.xdi == 0 {
                // XDI_None: a placeholder that selects nothing (a list of only these turns
                // the MTData2 output off) [INF].
                continue;
            }
            let Some(limit) = self.cfg.product.limit(ty) else {
                return Err(ErrorCode::InvalidParameter);
            };
            let real = protocol::xbus::mtdata2::RealKind::from_type(ty).is_some();
            // Real types take precision and frame bits (frame 0xC is undefined); others none.
            let low = s.xdi & 0x000F;
            if (real && low & 0xC == 0xC) || (!real && low != 0) {
                return Err(ErrorCode::InvalidParameter);
            }
            if c.0.iter().take(i).any(|o| o.xdi & xdi::TYPE_MASK == ty) {
                return Err(ErrorCode::InvalidParameter);
            }
            let every = match s.rate {
                RATE_MAX | 0 => 0,
                r if r > limit => return Err(ErrorCode::InvalidParameter),
                r => {
                    // The nearest whole number of ticks (exact when r divides the clock).
                    let r = u64::from(r);
                    ((clock + r / 2) / r).max(clock / u64::from(limit.max(1)))
                }
            };
            if every > 0 {
                packet_every = gcd(packet_every, every);
            }
            schedule.push(Scheduled { setting: *s, every });
        }
        if packet_every == 0 {
            // Only "every packet" outputs: the factory packet rate of 100 Hz [INF].
            packet_every = (clock / 100).max(1);
        }
        Ok((schedule, packet_every))
    }

    fn apply(&mut self, c: OutputConfiguration, plan: (Vec<Scheduled>, u64)) {
        self.outputs = c;
        self.legacy = false;
        self.schedule = plan.0;
        self.packet_every = plan.1;
        self.next_tick = self.next_tick.div_ceil(self.packet_every) * self.packet_every;
    }

    fn restore_factory_defaults(&mut self) {
        let outputs = factory_outputs(&self.cfg.product);
        if let Ok(p) = self.plan(&outputs) {
            self.apply(outputs, p);
        }
        self.baud = BaudCode::B115200;
        self.period = 1152;
        self.error_mode = 1;
        self.option_flags = 0;
        self.location_id = 0;
        self.sync_settings.clear();
        self.legacy = false;
        self.legacy_mode = legacy_mode::ORIENTATION;
        self.legacy_settings = 0x0000_0001;
        self.rot_sensor = quat::IDENTITY;
        self.rot_local = quat::IDENTITY;
    }

    /// Ticks between legacy MTData messages: the period (SetPeriod, units of 1/115200 s) on
    /// the internal clock.
    fn legacy_every(&self) -> u64 {
        let clock = u64::from(self.clock_hz());
        ((clock * u64::from(self.period.max(1)) + 57_600) / 115_200).max(1)
    }

    /// Bytes of one legacy MTData message for the current mode and settings.
    fn legacy_len(&self) -> usize {
        let (m, st) = (self.legacy_mode, self.legacy_settings);
        let mut n = 0;
        if m & legacy_mode::TEMPERATURE != 0 {
            n += 1;
        }
        if m & legacy_mode::CALIBRATED != 0 {
            n += 3 * (3 - (st >> 4 & 0x7).count_ones() as usize);
        }
        if m & legacy_mode::ORIENTATION != 0 {
            n += match st >> 2 & 0x3 {
                0 => 4,
                1 => 3,
                _ => 9,
            };
        }
        let mut bytes = n * 4;
        if m & legacy_mode::STATUS != 0 {
            bytes += 1;
        }
        if st & 0x3 == 1 {
            bytes += 2;
        }
        bytes
    }

    /// The current orientation output (object to local ENU) for the sensor's `q`.
    fn output_orientation(&self, q: Quat) -> Quat {
        quat::normalize(quat::mul(quat::mul(self.rot_local, q), self.rot_sensor))
    }

    fn reset_orientation(&mut self, code: u16) -> Result<(), ErrorCode> {
        let truth = self.source.sample(self.device_time());
        let q_out = self.output_orientation(truth.orientation);
        let yaw = quat::to_zyx(q_out)[2];
        match code {
            // Store the current settings: nothing to change here.
            0 => {}
            // Heading reset: the current heading becomes 0 (local frame turned).
            1 => {
                self.rot_local =
                    quat::normalize(quat::mul(quat::from_zyx(0.0, 0.0, -yaw), self.rot_local));
            }
            // Inclination (object) reset: roll and pitch become 0, heading kept.
            3 => {
                self.rot_sensor = quat::normalize(quat::mul(
                    quat::mul(self.rot_sensor, quat::conj(q_out)),
                    quat::from_zyx(0.0, 0.0, yaw),
                ));
            }
            // Alignment reset: the current orientation becomes the identity.
            4 => {
                self.rot_sensor = quat::normalize(quat::mul(self.rot_sensor, quat::conj(q_out)));
            }
            5 => self.rot_local = quat::IDENTITY,
            6 => self.rot_sensor = quat::IDENTITY,
            7 => {
                self.rot_local = quat::IDENTITY;
                self.rot_sensor = quat::IDENTITY;
            }
            _ => return Err(ErrorCode::InvalidParameter),
        }
        Ok(())
    }

    fn device_time(&self) -> f64 {
        self.next_tick as f64 / f64::from(self.clock_hz())
    }

    /// Handles one frame from the host and returns the replies.
    pub fn handle(&mut self, frame: &Frame) -> Vec<Frame> {
        use MessageId as M;
        let p = frame.payload.as_slice();
        let ack = |id: MessageId, payload: Vec<u8>| vec![Frame::master(id.ack(), payload)];
        let id = frame.message_id;
        if self.state == DeviceState::WakingUp && id != M::WakeUpAck && id != M::Reset {
            // Any host traffic during the window keeps the device in Config, like an ack.
            self.state = DeviceState::Config;
        }
        match id {
            M::WakeUpAck => {
                if self.state == DeviceState::WakingUp {
                    self.state = DeviceState::Config;
                }
                Vec::new()
            }
            M::GoToConfig => {
                self.state = DeviceState::Config;
                ack(id, Vec::new())
            }
            M::GoToMeasurement => {
                self.state = DeviceState::Measurement;
                ack(id, Vec::new())
            }
            M::Reset => {
                self.state = DeviceState::WakingUp;
                vec![Frame::master(M::ResetAck, Vec::new()), Self::wakeup_frame()]
            }
            M::ReqDid => ack(id, self.cfg.device_id.to_be_bytes().to_vec()),
            M::ReqProductCode => ack(id, self.cfg.product_code.as_bytes().to_vec()),
            M::ReqHardwareVersion => ack(id, self.cfg.hardware.to_vec()),
            M::ReqFirmwareRevision => ack(
                id,
                FirmwareRevision {
                    major: self.cfg.firmware[0],
                    minor: self.cfg.firmware[1],
                    revision: self.cfg.firmware[2],
                    build: None,
                }
                .to_bytes(),
            ),
            M::SetBaudrate => match p {
                [] => ack(id, vec![self.baud.raw()]),
                [c] => match BaudCode::from_raw(*c) {
                    Ok(b) => {
                        self.baud = b;
                        ack(id, Vec::new())
                    }
                    Err(_) => vec![error_frame(ErrorCode::BaudRateOutOfRange)],
                },
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            M::SetPeriod | M::SetErrorMode | M::SetLocationId => {
                let slot = match id {
                    M::SetPeriod => &mut self.period,
                    M::SetErrorMode => &mut self.error_mode,
                    _ => &mut self.location_id,
                };
                match p {
                    [] => ack(id, slot.to_be_bytes().to_vec()),
                    [a, b] => {
                        *slot = u16::from_be_bytes([*a, *b]);
                        ack(id, Vec::new())
                    }
                    _ => vec![error_frame(ErrorCode::InvalidParameter)],
                }
            }
            M::SetOptionFlags => match p {
                [] => ack(id, self.option_flags.to_be_bytes().to_vec()),
                [a, b, c, d, e, f, g, h] => {
                    let set = u32::from_be_bytes([*a, *b, *c, *d]);
                    let clear = u32::from_be_bytes([*e, *f, *g, *h]);
                    if set & clear != 0 {
                        // A flag both set and cleared [INF].
                        return vec![error_frame(ErrorCode::InvalidParameter)];
                    }
                    self.option_flags = (self.option_flags | set) & !clear;
                    ack(id, self.option_flags.to_be_bytes().to_vec())
                }
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            M::RestoreFactoryDefaults => {
                if !p.is_empty() {
                    return vec![error_frame(ErrorCode::InvalidParameter)];
                }
                self.restore_factory_defaults();
                ack(id, Vec::new())
            }
            M::SetSyncSettings => {
                if p.is_empty() {
                    return ack(id, self.sync_settings.clone());
                }
                // N × {function, line, polarity, trigger once u8; skip first, skip factor,
                // pulse width, delay u16} (mtdevice.py '!BBBBHHHH'); the checks are [INF].
                let ok = p.len() % 12 == 0
                    && p.chunks(12).all(
                        |r| matches!(r, [_, _, polarity, once, ..] if *polarity <= 3 && *once <= 1),
                    );
                if !ok {
                    return vec![error_frame(ErrorCode::InvalidParameter)];
                }
                self.sync_settings = p.to_vec();
                ack(id, Vec::new())
            }
            M::SetAlignmentRotation => match p {
                [] | [0 | 1] => {
                    // An empty query asks for the sensor alignment [INF].
                    let which = p.first().copied().unwrap_or(0);
                    let q = if which == 0 {
                        self.rot_sensor
                    } else {
                        self.rot_local
                    };
                    let mut out = vec![which];
                    for v in q {
                        out.extend_from_slice(&(v as f32).to_be_bytes());
                    }
                    ack(id, out)
                }
                _ if p.len() == 17 => match protocol::xbus::config::AlignmentRotation::decode(p) {
                    Ok(a) if a.frame <= 1 => {
                        let q = a.q.map(f64::from);
                        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                        if (n - 1.0).abs() > 1e-3 {
                            return vec![error_frame(ErrorCode::InvalidParameter)];
                        }
                        let q = quat::normalize(q);
                        if a.frame == 0 {
                            self.rot_sensor = q;
                        } else {
                            self.rot_local = q;
                        }
                        ack(id, Vec::new())
                    }
                    _ => vec![error_frame(ErrorCode::InvalidParameter)],
                },
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            M::ResetOrientation => match p {
                [a, b] => match self.reset_orientation(u16::from_be_bytes([*a, *b])) {
                    Ok(()) => vec![Frame::master(RESET_ORIENTATION + 1, Vec::new())],
                    Err(code) => vec![error_frame(code)],
                },
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            // The spec pairs ReqData 0x34 with 0x35; the reply carries an MTData2 payload of
            // every configured output [INF].
            M::ReqData => match self.sample_at(self.next_tick, true) {
                Some((frame, _)) => vec![Frame::master(M::ReqDataAck, frame.payload)],
                None => vec![error_frame(ErrorCode::DeviceError)],
            },
            // Legacy output (MT0100P; mode bits as mtdef.py): only what an MTi-300 computes.
            M::SetOutputMode => match p {
                [] => ack(id, self.legacy_mode.to_be_bytes().to_vec()),
                [a, b] => {
                    let mode = u16::from_be_bytes([*a, *b]);
                    let offered = legacy_mode::TEMPERATURE
                        | legacy_mode::CALIBRATED
                        | legacy_mode::ORIENTATION
                        | legacy_mode::STATUS;
                    let needs_orientation = mode & legacy_mode::ORIENTATION != 0
                        && self.cfg.product.kind == MtiKind::Imu;
                    if mode & !offered != 0 || needs_orientation {
                        return vec![error_frame(ErrorCode::InvalidParameter)];
                    }
                    self.legacy_mode = mode;
                    self.legacy = true;
                    ack(id, Vec::new())
                }
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            M::SetOutputSettings => match p {
                [] => ack(id, self.legacy_settings.to_be_bytes().to_vec()),
                [a, b, c, d] => {
                    let st = u32::from_be_bytes([*a, *b, *c, *d]);
                    // Timestamp 00/01, orientation 00/01/10, format 00 float / 01 fixed 12.20.
                    if st & 0x3 > 1 || st >> 2 & 0x3 == 3 || st >> 8 & 0x3 > 1 {
                        return vec![error_frame(ErrorCode::InvalidParameter)];
                    }
                    self.legacy_settings = st;
                    self.legacy = true;
                    ack(id, Vec::new())
                }
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            M::ReqConfiguration if self.cfg.answer_legacy_configuration => {
                // Record bytes 4..12 as mtdevice.py reads them: legacy data length, output
                // mode, output settings.
                let mut reserved = [0u8; 8];
                let len = u16::try_from(self.legacy_len()).unwrap_or(u16::MAX);
                reserved[..2].copy_from_slice(&len.to_be_bytes());
                reserved[2..4].copy_from_slice(&self.legacy_mode.to_be_bytes());
                reserved[4..].copy_from_slice(&self.legacy_settings.to_be_bytes());
                let record = DeviceRecord {
                    device_id: self.cfg.device_id,
                    reserved,
                    filter_profile: 0,
                    firmware: self.cfg.firmware,
                    filter_type: 0,
                    filter_version: [0, 0],
                };
                let c = DeviceConfiguration::new(self.cfg.device_id, self.period, vec![record]);
                match c.to_bytes() {
                    Ok(b) => ack(id, b),
                    Err(_) => vec![error_frame(ErrorCode::DeviceError)],
                }
            }
            M::SetOutputConfiguration => {
                if p.is_empty() {
                    return ack(id, self.outputs.to_bytes());
                }
                match OutputConfiguration::decode(p) {
                    Ok(c) => match self.plan(&c) {
                        Ok(plan) => {
                            self.apply(c, plan);
                            ack(id, self.outputs.to_bytes())
                        }
                        Err(code) => vec![error_frame(code)],
                    },
                    Err(_) => vec![error_frame(ErrorCode::InvalidParameter)],
                }
            }
            _ => vec![error_frame(ErrorCode::InvalidMessage)],
        }
    }

    /// Produces the next MTData2 packet (while measuring) and advances the clock to the one
    /// after. Returns the frame and the values it carries.
    pub fn next_sample(&mut self) -> Option<(Frame, SentSample)> {
        if self.state != DeviceState::Measurement {
            return None;
        }
        if self.legacy {
            let every = self.legacy_every();
            let tick = self.next_tick.div_ceil(every) * every;
            let (_, sent) = self.sample_at(tick, false)?;
            let frame = self.legacy_frame(&sent);
            self.counter = self.counter.wrapping_add(1);
            self.next_tick = tick + every;
            return Some((frame, sent));
        }
        if self.schedule.is_empty() {
            return None;
        }
        let tick = self.next_tick;
        let out = self.sample_at(tick, false)?;
        self.counter = self.counter.wrapping_add(1);
        self.next_tick = tick + self.packet_every.max(1);
        Some(out)
    }

    /// The legacy MTData (0x32) message of a sample: temperature, calibrated data (each
    /// unless disabled), orientation (quaternion, Euler or matrix, NWU as the MT0605P legacy
    /// table says), status byte, sample counter, in the MT0100P order; float32 or 12.20.
    fn legacy_frame(&self, sent: &SentSample) -> Frame {
        let (m, st) = (self.legacy_mode, self.legacy_settings);
        let fixed = st >> 8 & 0x3 == 1;
        let mut out = Vec::with_capacity(self.legacy_len());
        let mut put = |v: f64| {
            if fixed {
                let raw = (v * 1_048_576.0)
                    .round()
                    .clamp(-2_147_483_648.0, 2_147_483_647.0);
                out.extend_from_slice(&(raw as i32).to_be_bytes());
            } else {
                out.extend_from_slice(&(v as f32).to_be_bytes());
            }
        };
        if m & legacy_mode::TEMPERATURE != 0 {
            put(25.0);
        }
        if m & legacy_mode::CALIBRATED != 0 {
            for (bit, v) in [
                (0x10, sent.acceleration),
                (0x20, sent.rate_of_turn),
                (0x40, sent.magnetic_field),
            ] {
                if st & bit == 0 {
                    v.iter().for_each(|x| put(*x));
                }
            }
        }
        if m & legacy_mode::ORIENTATION != 0 {
            let q = quat::normalize(quat::mul(
                frame_rotation(CoordinateFrame::Nwu),
                sent.quaternion,
            ));
            match st >> 2 & 0x3 {
                0 => q.iter().for_each(|x| put(*x)),
                1 => quat::to_zyx(q).iter().for_each(|x| put(x.to_degrees())),
                _ => {
                    let r = quat::to_matrix(q);
                    for k in 0..9 {
                        put(r[k % 3][k / 3]);
                    }
                }
            }
        }
        if m & legacy_mode::STATUS != 0 {
            out.push(0x01);
        }
        if st & 0x3 == 1 {
            out.extend_from_slice(&sent.packet_counter.to_be_bytes());
        }
        Frame::master(MessageId::MtData, out)
    }

    /// Builds the packet of `tick`; `all` includes every output (a polled ReqData).
    fn sample_at(&mut self, tick: u64, all: bool) -> Option<(Frame, SentSample)> {
        let clock = f64::from(self.clock_hz());
        let t = tick as f64 / clock;
        let truth = self.source.sample(t);
        let dq = quat::from_rotvec(
            self.noise
                .gaussian3(self.cfg.orientation_noise_deg.to_radians()),
        );
        let q_sensor = quat::normalize(quat::mul(truth.orientation, dq));
        let q = self.output_orientation(q_sensor);
        let add = |a: Vec3, b: Vec3| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
        let gyro_n = self.noise.gaussian3(self.cfg.gyro_noise);
        let acc_n = self.noise.gaussian3(self.cfg.acc_noise);
        let mag_n = self.noise.gaussian3(self.cfg.mag_noise);
        // Sensor-frame vectors in the object frame (sensor alignment).
        let obj = |v: Vec3| quat::rotate_inv(self.rot_sensor, v);
        let acc = obj(add(truth.specific_force, acc_n));
        let gyr = obj(add(truth.angular_rate, gyro_n));
        let mag = obj(add(truth.magnetic_field, mag_n));
        let f = quat::rotate(q, acc);
        let free = [f[0], f[1], f[2] - GRAVITY];
        let sent = SentSample {
            packet_counter: self.counter,
            sample_time_fine: (tick.wrapping_mul(10_000) / u64::from(self.clock_hz())) as u32,
            tick,
            quaternion: q,
            euler_deg: quat::to_zyx(q).map(f64::to_degrees),
            acceleration: acc,
            free_acceleration: free,
            rate_of_turn: gyr,
            magnetic_field: mag,
        };
        let mut items = Vec::with_capacity(self.schedule.len());
        for s in &self.schedule {
            if !all && s.every > 0 && tick % s.every != 0 {
                continue;
            }
            let x = s.setting.xdi;
            let fmt = RealFormat::from_xdi(x).unwrap_or(RealFormat::FLOAT32_ENU);
            let ticks = if s.every > 0 {
                s.every
            } else {
                self.packet_every
            };
            let interval = ticks as f64 / clock;
            let r = frame_rotation(fmt.frame);
            let earth_q = match fmt.frame {
                CoordinateFrame::Enu => q,
                _ => quat::normalize(quat::mul(r, q)),
            };
            let seconds = tick / u64::from(self.clock_hz());
            let item = match x & xdi::TYPE_MASK {
                xdi::PACKET_COUNTER => DataItem::PacketCounter(sent.packet_counter),
                xdi::PACKET_COUNTER8 => DataItem::PacketCounter8(sent.packet_counter as u8),
                xdi::SAMPLE_TIME_FINE => DataItem::SampleTimeFine(sent.sample_time_fine),
                xdi::SAMPLE_TIME_COARSE => DataItem::SampleTimeCoarse(seconds as u32),
                xdi::UTC_TIME => {
                    // From 2026-01-01 00:00:00 UTC at power-up (day rolls not modelled).
                    let in_day = seconds % 86_400;
                    let frac = (tick % u64::from(self.clock_hz())) as f64 / clock;
                    DataItem::UtcTime(UtcTime {
                        nanoseconds: (frac * 1e9) as u32,
                        year: 2026,
                        month: 1,
                        day: 1,
                        hour: (in_day / 3600) as u8,
                        minute: (in_day / 60 % 60) as u8,
                        second: (in_day % 60) as u8,
                        flags: 0x04,
                    })
                }
                xdi::STATUS_BYTE => DataItem::StatusByte(0x03),
                xdi::STATUS_WORD => DataItem::StatusWord(0),
                xdi::DEVICE_ID => DataItem::DeviceId(self.cfg.device_id),
                xdi::LOCATION_ID => DataItem::LocationId(self.location_id),
                xdi::TEMPERATURE => DataItem::Temperature {
                    value: 25.0,
                    format: fmt,
                },
                xdi::BARO_PRESSURE => DataItem::BaroPressure(101_325),
                xdi::QUATERNION => DataItem::Quaternion {
                    q: earth_q,
                    format: fmt,
                },
                xdi::EULER_ANGLES => DataItem::EulerAngles {
                    rpy: quat::to_zyx(earth_q).map(f64::to_degrees),
                    format: fmt,
                },
                xdi::ROTATION_MATRIX => {
                    let m = quat::to_matrix(earth_q);
                    // Column-major a…i [INF].
                    let mut v = [0.0; 9];
                    for (k, slot) in v.iter_mut().enumerate() {
                        *slot = m[k % 3][k / 3];
                    }
                    DataItem::RotationMatrix { m: v, format: fmt }
                }
                xdi::FREE_ACCELERATION => DataItem::FreeAcceleration {
                    v: quat::rotate(r, free),
                    format: fmt,
                },
                xdi::ACCELERATION => DataItem::Acceleration {
                    v: acc,
                    format: fmt,
                },
                xdi::ACCELERATION_HR => DataItem::AccelerationHr {
                    v: acc,
                    format: fmt,
                },
                xdi::RATE_OF_TURN => DataItem::RateOfTurn {
                    v: gyr,
                    format: fmt,
                },
                xdi::RATE_OF_TURN_HR => DataItem::RateOfTurnHr {
                    v: gyr,
                    format: fmt,
                },
                xdi::MAGNETIC_FIELD => DataItem::MagneticField {
                    v: mag,
                    format: fmt,
                },
                xdi::DELTA_V => DataItem::DeltaV {
                    v: acc.map(|a| a * interval),
                    format: fmt,
                },
                xdi::DELTA_Q => DataItem::DeltaQ {
                    q: quat::from_rotvec(gyr.map(|w| w * interval)),
                    format: fmt,
                },
                _ => continue,
            };
            items.push(item);
        }
        let frame = MtData2 { items }.to_frame(0xFF).ok()?;
        Some((frame, sent))
    }
}

/// Faults a test or the CLI can inject into a running emulator.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Faults {
    /// Samples to generate but not send (packet counter gap).
    pub drop_next: u32,
    /// Bytes to write on the line before the next frame (garbage).
    pub garbage: Vec<u8>,
    /// Power-cycle the device now: it sends WakeUp and restarts its state machine.
    pub power_cycle: bool,
}

/// Counters of a running emulator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EmulatorStats {
    /// Frames received from the client.
    pub frames_in: u64,
    /// Frames written.
    pub frames_out: u64,
    /// Frames (partly) dropped because the client did not read.
    pub dropped_writes: u64,
    /// Error (0x42) replies sent.
    pub errors_sent: u64,
    /// Samples dropped on purpose ([`Faults::drop_next`]).
    pub dropped_samples: u64,
    /// Garbage bytes injected.
    pub garbage_bytes: u64,
}

#[derive(Debug, Default)]
struct Shared {
    faults: Mutex<Faults>,
    sent: Mutex<VecDeque<SentSample>>,
    stats: Mutex<EmulatorStats>,
}

const SENT_LOG: usize = 8192;

/// An MTi emulator serving a pseudo-terminal. Dropping it closes the pty (the client sees
/// the device disappear).
#[derive(Debug)]
pub struct MtiEmulator {
    slave_path: PathBuf,
    shared: Arc<Shared>,
    task: tokio::task::JoinHandle<()>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl MtiEmulator {
    /// Opens a pty (optionally symlinked at `link`) and starts the device: it sends WakeUp,
    /// and enters Measurement if no WakeUpAck arrives within the window.
    pub fn spawn(
        cfg: MtiEmulatorConfig,
        source: Box<dyn OrientationSource>,
        link: Option<&Path>,
    ) -> std::io::Result<Self> {
        let pty = Pty::open(link)?;
        let slave_path = pty.slave_path().to_path_buf();
        let shared = Arc::new(Shared::default());
        let window = cfg.wakeup_window;
        let device = MtiDevice::new(cfg, source);
        let task = tokio::spawn(run_mti(pty, device, window, shared.clone()));
        Ok(Self {
            slave_path,
            shared,
            task,
        })
    }

    /// The slave path clients open.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Generate the next `n` samples without sending them.
    pub fn drop_next(&self, n: u32) {
        lock(&self.shared.faults).drop_next += n;
    }

    /// Power-cycle the device: WakeUp, then Measurement with the stored configuration if
    /// nobody answers within the window.
    pub fn power_cycle(&self) {
        lock(&self.shared.faults).power_cycle = true;
    }

    /// Write `bytes` on the line before the next frame.
    pub fn inject_garbage(&self, bytes: &[u8]) {
        lock(&self.shared.faults).garbage.extend_from_slice(bytes);
    }

    /// The values sent with packet counter `counter` (most recent first among the last 8192).
    pub fn sent(&self, counter: u16) -> Option<SentSample> {
        lock(&self.shared.sent)
            .iter()
            .rev()
            .find(|s| s.packet_counter == counter)
            .copied()
    }

    /// Counters so far.
    pub fn stats(&self) -> EmulatorStats {
        *lock(&self.shared.stats)
    }
}

impl Drop for MtiEmulator {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn write_frame(pty: &Pty, shared: &Shared, frame: &Frame, patience: Duration) -> bool {
    let garbage = std::mem::take(&mut lock(&shared.faults).garbage);
    if !garbage.is_empty() {
        let _ = pty.write_within(&garbage, Duration::from_millis(50)).await;
        lock(&shared.stats).garbage_bytes += garbage.len() as u64;
    }
    let Ok(bytes) = frame.to_bytes() else {
        return false;
    };
    let ok = matches!(pty.write_within(&bytes, patience).await, Ok(true));
    let mut st = lock(&shared.stats);
    if ok {
        st.frames_out += 1;
        if frame.message_id == MessageId::Error {
            st.errors_sent += 1;
        }
    } else {
        st.dropped_writes += 1;
    }
    ok
}

/// Writes several data frames in one write; a reader that does not keep up loses the batch.
async fn write_batch(pty: &Pty, shared: &Shared, bytes: &[u8], frames: u64) -> bool {
    let garbage = std::mem::take(&mut lock(&shared.faults).garbage);
    if !garbage.is_empty() {
        let _ = pty.write_within(&garbage, Duration::from_millis(50)).await;
        lock(&shared.stats).garbage_bytes += garbage.len() as u64;
    }
    let ok = matches!(
        pty.write_within(bytes, Duration::from_millis(20)).await,
        Ok(true)
    );
    let mut st = lock(&shared.stats);
    if ok {
        st.frames_out += frames;
    } else {
        st.dropped_writes += frames;
    }
    ok
}

/// Most packets sent per wake-up (1 ms ticks; 2000 Hz needs 2, catching up needs more).
const MAX_BURST: usize = 64;

async fn run_mti(pty: Pty, mut device: MtiDevice, window: Duration, shared: Arc<Shared>) {
    let reply_patience = Duration::from_millis(100);
    let mut framer = Framer::new();
    let mut buf = [0u8; 1024];
    write_frame(&pty, &shared, &MtiDevice::wakeup_frame(), Duration::ZERO).await;
    let mut wakeup_deadline = Some(tokio::time::Instant::now() + window);
    // The device clock runs against the host clock from this (instant, tick) on.
    let mut epoch: Option<(tokio::time::Instant, u64)> = None;
    let mut ticker = tokio::time::interval(Duration::from_millis(1));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut batch: Vec<u8> = Vec::with_capacity(16 * 1024);
    loop {
        let far = tokio::time::Instant::now() + Duration::from_secs(3600);
        tokio::select! {
            r = pty.read(&mut buf) => {
                let n = match r { Ok(n) => n, Err(_) => { tokio::time::sleep(Duration::from_millis(10)).await; 0 } };
                let mut frames = Vec::new();
                framer.push_all(buf.get(..n).unwrap_or_default(), |f| frames.push(f));
                for f in frames {
                    lock(&shared.stats).frames_in += 1;
                    for reply in device.handle(&f) {
                        write_frame(&pty, &shared, &reply, reply_patience).await;
                    }
                    if device.state() == DeviceState::WakingUp {
                        wakeup_deadline = Some(tokio::time::Instant::now() + window);
                    } else {
                        wakeup_deadline = None;
                    }
                    if device.state() != DeviceState::Measurement {
                        epoch = None;
                    }
                }
            }
            _ = tokio::time::sleep_until(wakeup_deadline.unwrap_or(far)), if wakeup_deadline.is_some() => {
                wakeup_deadline = None;
                device.wakeup_expired();
            }
            _ = ticker.tick(), if device.state() == DeviceState::Measurement => {
                if std::mem::take(&mut lock(&shared.faults).power_cycle) {
                    device.power_cycle();
                    epoch = None;
                    write_frame(&pty, &shared, &MtiDevice::wakeup_frame(), reply_patience).await;
                    wakeup_deadline = Some(tokio::time::Instant::now() + window);
                    continue;
                }
                let now = tokio::time::Instant::now();
                let (t0, tick0) = *epoch.get_or_insert((now, device.next_tick()));
                let clock = f64::from(device.clock_hz());
                let target = tick0 + (now.duration_since(t0).as_secs_f64() * clock) as u64;
                batch.clear();
                let mut frames = 0u64;
                for _ in 0..MAX_BURST {
                    if device.next_tick() > target {
                        break;
                    }
                    let Some((frame, sent)) = device.next_sample() else { break };
                    {
                        let mut log = lock(&shared.sent);
                        if log.len() >= SENT_LOG { log.pop_front(); }
                        log.push_back(sent);
                    }
                    let drop_it = {
                        let mut f = lock(&shared.faults);
                        if f.drop_next > 0 { f.drop_next -= 1; true } else { false }
                    };
                    if drop_it {
                        lock(&shared.stats).dropped_samples += 1;
                    } else if let Ok(b) = frame.to_bytes() {
                        batch.extend_from_slice(&b);
                        frames += 1;
                    }
                }
                // Far behind (a stalled host or a reader that stopped): start again from now.
                let behind = target.saturating_sub(device.next_tick()) as f64;
                if behind > 0.5 * clock {
                    epoch = Some((now, device.next_tick()));
                }
                if frames > 0 {
                    // Short patience: a slow reader keeps whole frames; nobody reading costs
                    // at most this per wake-up.
                    write_batch(&pty, &shared, &batch, frames).await;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::xsens::motion::Stationary;
    use protocol::xbus::Precision;

    fn dev() -> MtiDevice {
        MtiDevice::new(
            MtiEmulatorConfig::default(),
            Box::new(Stationary(quat::IDENTITY)),
        )
    }

    #[test]
    fn config_state_machine() {
        let mut d = dev();
        assert_eq!(d.state(), DeviceState::WakingUp);
        assert!(
            d.handle(&Frame::master(MessageId::WakeUpAck, vec![]))
                .is_empty()
        );
        assert_eq!(d.state(), DeviceState::Config);
        let r = d.handle(&Frame::master(MessageId::ReqDid, vec![]));
        assert_eq!(r[0].message_id, MessageId::DeviceId);
        assert_eq!(r[0].payload, 0x0370_1234u32.to_be_bytes());
        let r = d.handle(&Frame::master(MessageId::Other(0x77), vec![]));
        assert_eq!(r[0].message_id, MessageId::Error);
        assert_eq!(r[0].payload, vec![4]);
        assert!(d.next_sample().is_none());
        let r = d.handle(&Frame::master(MessageId::GoToMeasurement, vec![]));
        assert_eq!(r[0].message_id, MessageId::GoToMeasurementAck);
        assert!(d.next_sample().is_some());
        let r = d.handle(&Frame::master(MessageId::Reset, vec![]));
        assert_eq!(r[1].message_id, MessageId::WakeUp);
        assert_eq!(d.state(), DeviceState::WakingUp);
        d.wakeup_expired();
        assert_eq!(d.state(), DeviceState::Measurement);
    }

    #[test]
    fn legacy_configuration_answered_or_refused() {
        let mut d = dev();
        let r = d.handle(&Frame::master(MessageId::ReqConfiguration, vec![]));
        assert_eq!(r[0].payload.len(), 118);
        let cfg = MtiEmulatorConfig {
            answer_legacy_configuration: false,
            ..Default::default()
        };
        let mut d = MtiDevice::new(cfg, Box::new(Stationary(quat::IDENTITY)));
        let r = d.handle(&Frame::master(MessageId::ReqConfiguration, vec![]));
        assert_eq!(r[0].message_id, MessageId::Error);
        assert_eq!(r[0].payload, vec![4]);
    }

    #[test]
    fn output_configuration_validated_and_echoed() {
        let mut d = dev();
        let c = OutputConfiguration(vec![
            OutputSetting {
                xdi: xdi::PACKET_COUNTER,
                rate: 0xFFFF,
            },
            OutputSetting {
                xdi: xdi::EULER_ANGLES | Precision::Float64.bits(),
                rate: 200,
            },
        ]);
        let r = d.handle(&Frame::master(
            MessageId::SetOutputConfiguration,
            c.to_bytes(),
        ));
        assert_eq!(r[0].payload, c.to_bytes());
        assert_eq!(d.output_rate(), 200);
        let bad = OutputConfiguration(vec![OutputSetting {
            xdi: xdi::QUATERNION,
            rate: 800,
        }]);
        let r = d.handle(&Frame::master(
            MessageId::SetOutputConfiguration,
            bad.to_bytes(),
        ));
        assert_eq!(r[0].payload, vec![ErrorCode::InvalidParameter.raw()]);
    }
}
