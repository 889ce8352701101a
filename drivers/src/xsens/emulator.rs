//! MTi emulator: the Xbus configuration state machine of an MTi-class device (sans-IO
//! [`MtiDevice`]) and a runner that serves it on a pseudo-terminal ([`MtiEmulator`]).
//!
//! Modelled: WakeUp at power-up with the 500 ms answer window [INF], Config and Measurement
//! states, GoToConfig, GoToMeasurement, Reset (ack, then WakeUp again), ReqDID, product code,
//! hardware and firmware version, baud rate, period, error mode, option flags, location id,
//! Req/SetOutputConfiguration (echoed), legacy ReqConfiguration 0x0C (answered with 118 bytes
//! or refused with Error 4, by configuration), Error 4 for every other id. MTData2 at the
//! configured rates from an [`OrientationSource`] plus seeded noise. Requests are idempotent,
//! so clients that drain, repeat and retry (mtdevice.py: 30 tries, 0.2 s each) are served.
//! Not modelled: baud rate changes on the line, sync settings, filter profiles, legacy MTData.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::xbus::config::{DeviceRecord, FirmwareRevision};
use protocol::xbus::mtdata2::{RealFormat, xdi};
use protocol::xbus::{
    BaudCode, DataItem, DeviceConfiguration, ErrorCode, Frame, Framer, MessageId, MtData2,
    OutputConfiguration, OutputSetting,
};

use super::motion::{Noise, OrientationSource};
use super::pty::Pty;
use super::quat::{self, Quat, Vec3};

/// Configuration of an emulated MTi.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtiEmulatorConfig {
    /// Device id (0x0037xxxx = MTi-300 family... any 0x003/0x006/0x007 id).
    pub device_id: u32,
    /// Product code.
    pub product_code: String,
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
    /// Internal clock: output rates must divide it.
    pub max_rate: u16,
}

impl Default for MtiEmulatorConfig {
    fn default() -> Self {
        Self {
            device_id: 0x0370_1234,
            product_code: "MTi-300-2A8G4".into(),
            firmware: [4, 6, 2],
            hardware: [2, 0],
            answer_legacy_configuration: true,
            seed: 1,
            orientation_noise_deg: 0.05,
            gyro_noise: 0.002,
            acc_noise: 0.01,
            mag_noise: 0.002,
            wakeup_window: Duration::from_millis(500),
            max_rate: 400,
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

/// The values one MTData2 message carried (before float quantisation).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SentSample {
    /// Packet counter.
    pub packet_counter: u16,
    /// Sample time fine (100 µs units).
    pub sample_time_fine: u32,
    /// Orientation quaternion (body to ENU).
    pub quaternion: Quat,
    /// Roll, pitch, yaw (degrees).
    pub euler_deg: Vec3,
    /// Acceleration (m/s²).
    pub acceleration: Vec3,
    /// Rate of turn (rad/s).
    pub rate_of_turn: Vec3,
    /// Magnetic field (a.u.).
    pub magnetic_field: Vec3,
}

/// The sans-IO MTi device.
pub struct MtiDevice {
    cfg: MtiEmulatorConfig,
    state: DeviceState,
    outputs: OutputConfiguration,
    baud: BaudCode,
    period: u16,
    error_mode: u16,
    option_flags: u32,
    location_id: u16,
    counter: u16,
    sample_index: u64,
    device_time: f64,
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

impl MtiDevice {
    /// A device in WakingUp state with the factory output configuration (packet counter,
    /// sample time fine, quaternion at 100 Hz).
    pub fn new(cfg: MtiEmulatorConfig, source: Box<dyn OrientationSource>) -> Self {
        let noise = Noise::new(cfg.seed);
        Self {
            cfg,
            state: DeviceState::WakingUp,
            outputs: OutputConfiguration(vec![
                OutputSetting {
                    xdi: xdi::PACKET_COUNTER,
                    rate: 0xFFFF,
                },
                OutputSetting {
                    xdi: xdi::SAMPLE_TIME_FINE,
                    rate: 0xFFFF,
                },
                OutputSetting {
                    xdi: xdi::QUATERNION,
                    rate: 100,
                },
            ]),
            baud: BaudCode::B115200,
            period: 1152,
            error_mode: 1,
            option_flags: 0,
            location_id: 0,
            counter: 0,
            sample_index: 0,
            device_time: 0.0,
            noise,
            source,
        }
    }

    /// Current state.
    pub fn state(&self) -> DeviceState {
        self.state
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

    /// Output rate (Hz) of the MTData2 stream: the highest configured item rate.
    pub fn output_rate(&self) -> u16 {
        self.outputs
            .0
            .iter()
            .filter(|s| s.rate != 0xFFFF)
            .map(|s| s.rate)
            .max()
            .unwrap_or(100)
    }

    fn validate(&self, c: &OutputConfiguration) -> Result<(), ErrorCode> {
        if c.0.is_empty() || c.0.len() > 32 {
            return Err(ErrorCode::InvalidParameter);
        }
        for s in &c.0 {
            let ty = s.xdi & xdi::TYPE_MASK;
            let real = matches!(
                ty,
                xdi::QUATERNION
                    | xdi::ROTATION_MATRIX
                    | xdi::EULER_ANGLES
                    | xdi::ACCELERATION
                    | xdi::RATE_OF_TURN
                    | xdi::MAGNETIC_FIELD
            );
            let plain = matches!(
                s.xdi,
                xdi::PACKET_COUNTER | xdi::SAMPLE_TIME_FINE | xdi::STATUS_WORD
            );
            // Real outputs: any precision, ENU frame only (the emulator models no NED/NWU).
            if !(plain || (real && s.xdi & 0x000C == 0)) {
                return Err(ErrorCode::InvalidParameter);
            }
            if s.rate != 0xFFFF
                && (s.rate == 0 || s.rate > self.cfg.max_rate || self.cfg.max_rate % s.rate != 0)
            {
                return Err(ErrorCode::InvalidParameter);
            }
        }
        Ok(())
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
                    self.option_flags = (self.option_flags | set) & !clear;
                    ack(id, self.option_flags.to_be_bytes().to_vec())
                }
                _ => vec![error_frame(ErrorCode::InvalidParameter)],
            },
            M::ReqConfiguration if self.cfg.answer_legacy_configuration => {
                let record = DeviceRecord {
                    device_id: self.cfg.device_id,
                    reserved: [0; 8],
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
                    Ok(c) => match self.validate(&c) {
                        Ok(()) => {
                            self.outputs = c;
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

    /// Produces the next MTData2 sample (call at [`MtiDevice::output_rate`] while measuring).
    /// Returns the frame and the values it carries.
    pub fn next_sample(&mut self) -> Option<(Frame, SentSample)> {
        if self.state != DeviceState::Measurement {
            return None;
        }
        let rate = self.output_rate();
        let truth = self.source.sample(self.device_time);
        let dq = quat::from_rotvec(
            self.noise
                .gaussian3(self.cfg.orientation_noise_deg.to_radians()),
        );
        let q = quat::normalize(quat::mul(truth.orientation, dq));
        let add = |a: Vec3, b: Vec3| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
        let gyro_n = self.noise.gaussian3(self.cfg.gyro_noise);
        let acc_n = self.noise.gaussian3(self.cfg.acc_noise);
        let mag_n = self.noise.gaussian3(self.cfg.mag_noise);
        let euler = quat::to_zyx(q).map(f64::to_degrees);
        let sent = SentSample {
            packet_counter: self.counter,
            sample_time_fine: (self
                .sample_index
                .wrapping_mul(10_000 / u64::from(rate.max(1))))
                as u32,
            quaternion: q,
            euler_deg: euler,
            acceleration: add(truth.specific_force, acc_n),
            rate_of_turn: add(truth.angular_rate, gyro_n),
            magnetic_field: add(truth.magnetic_field, mag_n),
        };
        let mut items = Vec::with_capacity(self.outputs.0.len());
        for s in &self.outputs.0 {
            let every = if s.rate == 0xFFFF || s.rate == 0 {
                1
            } else {
                u64::from((rate / s.rate).max(1))
            };
            if self.sample_index % every != 0 {
                continue;
            }
            let fmt = RealFormat::from_xdi(s.xdi).unwrap_or(RealFormat::FLOAT32_ENU);
            let item = match s.xdi & xdi::TYPE_MASK {
                xdi::PACKET_COUNTER => DataItem::PacketCounter(sent.packet_counter),
                xdi::SAMPLE_TIME_FINE => DataItem::SampleTimeFine(sent.sample_time_fine),
                xdi::STATUS_WORD => DataItem::StatusWord(0),
                xdi::QUATERNION => DataItem::Quaternion { q, format: fmt },
                xdi::EULER_ANGLES => DataItem::EulerAngles {
                    rpy: euler,
                    format: fmt,
                },
                xdi::ROTATION_MATRIX => {
                    let m = quat::to_matrix(q);
                    // Column-major a…i [INF].
                    let mut v = [0.0; 9];
                    for (k, slot) in v.iter_mut().enumerate() {
                        *slot = m[k % 3][k / 3];
                    }
                    DataItem::RotationMatrix { m: v, format: fmt }
                }
                xdi::ACCELERATION => DataItem::Acceleration {
                    v: sent.acceleration,
                    format: fmt,
                },
                xdi::RATE_OF_TURN => DataItem::RateOfTurn {
                    v: sent.rate_of_turn,
                    format: fmt,
                },
                xdi::MAGNETIC_FIELD => DataItem::MagneticField {
                    v: sent.magnetic_field,
                    format: fmt,
                },
                _ => continue,
            };
            items.push(item);
        }
        self.counter = self.counter.wrapping_add(1);
        self.sample_index += 1;
        self.device_time += 1.0 / f64::from(rate.max(1));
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

async fn run_mti(pty: Pty, mut device: MtiDevice, window: Duration, shared: Arc<Shared>) {
    let reply_patience = Duration::from_millis(100);
    let mut framer = Framer::new();
    let mut buf = [0u8; 1024];
    write_frame(&pty, &shared, &MtiDevice::wakeup_frame(), Duration::ZERO).await;
    let mut wakeup_deadline = Some(tokio::time::Instant::now() + window);
    let mut rate = device.output_rate();
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate)));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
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
                }
                if device.output_rate() != rate {
                    rate = device.output_rate();
                    ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate)));
                    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                }
            }
            _ = tokio::time::sleep_until(wakeup_deadline.unwrap_or(far)), if wakeup_deadline.is_some() => {
                wakeup_deadline = None;
                device.wakeup_expired();
            }
            _ = ticker.tick(), if device.state() == DeviceState::Measurement => {
                if std::mem::take(&mut lock(&shared.faults).power_cycle) {
                    device.power_cycle();
                    write_frame(&pty, &shared, &MtiDevice::wakeup_frame(), reply_patience).await;
                    wakeup_deadline = Some(tokio::time::Instant::now() + window);
                    continue;
                }
                if let Some((frame, sent)) = device.next_sample() {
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
                    } else {
                        // Short patience: a slow reader keeps whole frames; nobody reading
                        // costs at most this per tick.
                        write_frame(&pty, &shared, &frame, Duration::from_millis(20)).await;
                    }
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
            rate: 7,
        }]);
        let r = d.handle(&Frame::master(
            MessageId::SetOutputConfiguration,
            bad.to_bytes(),
        ));
        assert_eq!(r[0].payload, vec![ErrorCode::InvalidParameter.raw()]);
    }
}
