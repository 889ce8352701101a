//! Awinda station emulator: N simulated MTws ([`MtwSimulator`]) behind a sans-IO station
//! state machine ([`StationDevice`]), served on a pseudo-terminal by [`StationEmulator`].
//!
//! Each MTw integrates a true angular-rate / specific-force motion at an internal rate well
//! above the update rate (strapdown: orientation and velocity integrals since the integrator
//! started, gyro bias and noise included), and sends the integrals as AwindaSnapshot (0xC810)
//! quantised exactly as xsens_awinda.md §4a describes (smallest-three at 2^-31 with 14 zero
//! bits, velocity at 2^-16 m/s with 4 zero bits wrapping mod 2^32, rotation-index and
//! MagIsNew/BaroIsNew status bits). Radio loss drops live slots; lost snapshots are
//! retransmitted 2–300 frames later with XDI 0xC811, or lost for good.
//!
//! The station control protocol is largely inferred; see [`StationDevice::handle`] and
//! docs/xsens.md.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::xbus::awinda::{self as aw, AwindaSnapshot, FrameRates, MasterSettings, status};
use protocol::xbus::config::{DeviceRecord, FirmwareRevision};
use protocol::xbus::mtdata2::xdi;
use protocol::xbus::{
    DataItem, DeviceConfiguration, ErrorCode, Frame, Framer, MasterIndication, MessageId, MtData2,
    OutputConfiguration,
};

use super::driver::max_update_rate;
use super::motion::{MotionSample, Noise, OrientationSource};
use super::pty::Pty;
use super::quat::{self, Quat, Vec3};

/// Sensor imperfections of a simulated MTw.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtwSensorModel {
    /// Internal integration rate (Hz), well above the update rate.
    pub internal_rate: f64,
    /// Constant gyro bias (rad/s).
    pub gyro_bias: Vec3,
    /// Gyro white noise per internal sample (rad/s, 1σ).
    pub gyro_noise: f64,
    /// Accelerometer white noise per internal sample (m/s², 1σ).
    pub acc_noise: f64,
    /// Magnetometer noise (counts, 1σ).
    pub mag_noise_counts: f64,
}

impl Default for MtwSensorModel {
    fn default() -> Self {
        Self {
            internal_rate: 1000.0,
            gyro_bias: [0.004, -0.003, 0.005],
            gyro_noise: 0.01,
            acc_noise: 0.05,
            mag_noise_counts: 8.0,
        }
    }
}

/// One simulated MTw: strapdown integrator and snapshot encoder.
pub struct MtwSimulator {
    device_id: u32,
    model: MtwSensorModel,
    source: Box<dyn OrientationSource>,
    noise: Noise,
    t: f64,
    q: Quat,
    v: Vec3,
    frame: u32,
    truth: MotionSample,
}

impl std::fmt::Debug for MtwSimulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MtwSimulator")
            .field("device_id", &self.device_id)
            .field("frame", &self.frame)
            .finish()
    }
}

impl MtwSimulator {
    /// A simulator whose first snapshot carries frame number `first_frame`.
    pub fn new(
        device_id: u32,
        model: MtwSensorModel,
        mut source: Box<dyn OrientationSource>,
        first_frame: u32,
        seed: u64,
    ) -> Self {
        let truth = source.sample(0.0);
        Self {
            device_id,
            model,
            source,
            noise: Noise::new(seed),
            t: 0.0,
            q: quat::IDENTITY,
            v: [0.0; 3],
            frame: first_frame.wrapping_sub(1),
            truth,
        }
    }

    /// The MTw's device id.
    pub fn device_id(&self) -> u32 {
        self.device_id
    }

    /// The true motion at the last snapshot's time.
    pub fn truth(&self) -> MotionSample {
        self.truth
    }

    /// Seconds since the integrator started.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Integrates one update period at `rate` Hz and returns the snapshot for it.
    pub fn next_snapshot(&mut self, rate: u16) -> AwindaSnapshot {
        let rate = f64::from(rate.max(1));
        let steps = (self.model.internal_rate / rate).ceil().max(1.0) as usize;
        let dt = 1.0 / (rate * steps as f64);
        for _ in 0..steps {
            let m = self.source.sample(self.t + dt / 2.0);
            let gn = self.noise.gaussian3(self.model.gyro_noise);
            let an = self.noise.gaussian3(self.model.acc_noise);
            let w: Vec3 =
                std::array::from_fn(|i| m.angular_rate[i] + self.model.gyro_bias[i] + gn[i]);
            let f: Vec3 = std::array::from_fn(|i| m.specific_force[i] + an[i]);
            let q_mid = quat::mul(self.q, quat::from_rotvec(w.map(|x| x * dt / 2.0)));
            let dv = quat::rotate(q_mid, f);
            for (v, d) in self.v.iter_mut().zip(dv) {
                *v += d * dt;
            }
            self.q = quat::normalize(quat::mul(self.q, quat::from_rotvec(w.map(|x| x * dt))));
            self.t += dt;
        }
        self.frame = self.frame.wrapping_add(1);
        self.truth = self.source.sample(self.t);
        let mag: [i16; 3] = std::array::from_fn(|i| {
            (self.truth.magnetic_field[i] / aw::MAG_SCALE_AU
                + self.model.mag_noise_counts * self.noise.gaussian())
            .round()
            .clamp(-32768.0, 32767.0) as i16
        });
        let baro_new = self.frame % 2 == 0;
        let mut s = AwindaSnapshot {
            device_id: self.device_id,
            frame_number: self.frame,
            iq: [0; 3],
            iv: [0; 3],
            mag,
            baro: (101_325.0 + 3.5 * self.noise.gaussian()).round() as i32,
            status: status::MAG_IS_NEW | if baro_new { status::BARO_IS_NEW } else { 0 },
            acc_clipping: 0,
            gyr_clipping: 0,
        };
        // The integrator state is always finite and non-zero, so these cannot fail.
        let _ = s.set_quaternion(self.q);
        let _ = s.set_velocity(self.v);
        s
    }
}

/// Radio behaviour of the emulated link.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RadioModel {
    /// Probability that a live slot is lost.
    pub loss: f64,
    /// Probability that a lost snapshot is never retransmitted.
    pub permanent_loss: f64,
    /// Retransmission delay range in frames (inclusive).
    pub retransmit_delay: (u32, u32),
    /// Mean RSSI (dBm).
    pub rssi_dbm: f64,
}

impl Default for RadioModel {
    fn default() -> Self {
        Self {
            loss: 0.0,
            permanent_loss: 0.0,
            retransmit_delay: (2, 300),
            rssi_dbm: -60.0,
        }
    }
}

/// Configuration of an emulated station.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StationEmulatorConfig {
    /// Station device id (Awinda2 station 0x0120xxxx, dongle 0x0121xxxx).
    pub device_id: u32,
    /// Product code ("AW-A2" station, "AW-DNG2" dongle).
    pub product_code: String,
    /// MTw device ids (0x00B4xxxx); they join in this order.
    pub mtw_ids: Vec<u32>,
    /// Seconds after radio-on until MTw i joins: `join_delay.0 + i · join_delay.1`.
    pub join_delay: (f64, f64),
    /// First snapshot frame number (set near 2^32 to exercise wrapping).
    pub first_frame: u32,
    /// Sensor model of every MTw.
    pub sensor: MtwSensorModel,
    /// Radio model.
    pub radio: RadioModel,
    /// Noise seed.
    pub seed: u64,
}

impl StationEmulatorConfig {
    /// A station with `n` MTws (ids 0x00B4_1000 + i).
    pub fn with_mtws(n: usize) -> Self {
        Self {
            device_id: 0x0120_0ABC,
            product_code: "AW-A2".into(),
            mtw_ids: (0..n as u32).map(|i| 0x00B4_1000 + i).collect(),
            join_delay: (0.2, 0.1),
            first_frame: 0xFFFF_FF00,
            sensor: MtwSensorModel::default(),
            radio: RadioModel::default(),
            seed: 7,
        }
    }
}

/// Station state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StationState {
    /// Config.
    Config,
    /// Measurement (streaming).
    Measurement,
}

/// What the station sent in one frame, for tests and capture.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SentSnapshot {
    /// Bus id.
    pub bus_id: u8,
    /// The snapshot.
    pub snapshot: AwindaSnapshot,
    /// Whether it went out as a retransmission.
    pub retransmitted: bool,
}

/// The true orientation of an MTw at a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TruthRecord {
    /// MTw device id.
    pub device_id: u32,
    /// Snapshot frame number.
    pub frame_number: u32,
    /// True motion at that frame.
    pub motion: MotionSample,
}

/// The sans-IO Awinda station.
pub struct StationDevice {
    cfg: StationEmulatorConfig,
    state: StationState,
    channel: Option<u8>,
    radio_on_at: f64,
    now: f64,
    rate: u16,
    mtws: Vec<MtwSimulator>,
    joined: usize,
    noise: Noise,
    retransmit: VecDeque<(u64, u8, AwindaSnapshot)>,
    tick: u64,
    /// Truth of the snapshots generated by the last [`StationDevice::next_frame`].
    pub last_truth: Vec<TruthRecord>,
}

impl std::fmt::Debug for StationDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StationDevice")
            .field("state", &self.state)
            .field("channel", &self.channel)
            .field("rate", &self.rate)
            .field("joined", &self.joined)
            .finish()
    }
}

fn err(code: ErrorCode) -> Vec<Frame> {
    vec![Frame::master(MessageId::Error, vec![code.raw()])]
}

impl StationDevice {
    /// A station in Config with the radio off; `sources` gives each MTw's motion.
    pub fn new(cfg: StationEmulatorConfig, sources: Vec<Box<dyn OrientationSource>>) -> Self {
        let mtws = cfg
            .mtw_ids
            .iter()
            .zip(sources)
            .enumerate()
            .map(|(i, (id, src))| {
                MtwSimulator::new(
                    *id,
                    cfg.sensor,
                    src,
                    cfg.first_frame,
                    cfg.seed + 1 + i as u64,
                )
            })
            .collect();
        let noise = Noise::new(cfg.seed);
        Self {
            cfg,
            state: StationState::Config,
            channel: None,
            radio_on_at: 0.0,
            now: 0.0,
            rate: 100,
            mtws,
            joined: 0,
            noise,
            retransmit: VecDeque::new(),
            tick: 0,
            last_truth: Vec::new(),
        }
    }

    /// Current state.
    pub fn state(&self) -> StationState {
        self.state
    }

    /// Update rate (Hz).
    pub fn update_rate(&self) -> u16 {
        self.rate
    }

    /// Radio channel, `None` when off.
    pub fn channel(&self) -> Option<u8> {
        self.channel
    }

    /// Advances the station clock (seconds); MTws join as their delay passes.
    pub fn set_time(&mut self, now: f64) {
        self.now = now;
        if self.channel.is_some() && self.state == StationState::Config {
            let since = now - self.radio_on_at;
            let (d0, d1) = self.cfg.join_delay;
            self.joined = (0..self.mtws.len())
                .take_while(|i| since >= d0 + d1 * *i as f64)
                .count();
        }
    }

    /// Number of MTws joined.
    pub fn joined(&self) -> usize {
        self.joined
    }

    fn configuration(&self) -> Vec<Frame> {
        let devices = self.mtws[..self.joined]
            .iter()
            .map(|m| DeviceRecord {
                device_id: m.device_id(),
                reserved: [0; 8],
                filter_profile: 46,
                firmware: [4, 0, 2],
                filter_type: 0,
                filter_version: [1, 0],
            })
            .collect();
        let c = DeviceConfiguration::new(self.cfg.device_id, 0x0480, devices);
        match c.to_bytes() {
            Ok(b) => vec![Frame::master(MessageId::Configuration, b)],
            Err(_) => err(ErrorCode::DeviceError),
        }
    }

    /// Handles one frame from the host and returns the replies.
    ///
    /// Inferred: EnableMaster (0xB2) carries the channel as u16 `[00 ch]` (a bare `[ch]` is
    /// accepted too) and is acked with an echo; DisableMaster (0xB4) is empty and acked empty;
    /// MTws "join" by appearing in the Configuration (0x0D) list; the update rate is set with
    /// SetOutputConfiguration `[C8 10 00 rr]` and refused with Error 33 above the per-count
    /// limit; ReqFrameRates (0xCA) answers the XDI and u16 rates, descending; radio changes
    /// while measuring are refused with Error 4; GoToMeasurement without joined MTws is
    /// refused with Error 4.
    pub fn handle(&mut self, frame: &Frame) -> Vec<Frame> {
        use MessageId as M;
        let p = frame.payload.as_slice();
        let id = frame.message_id;
        let ack = |payload: Vec<u8>| vec![Frame::master(id.ack(), payload)];
        match id {
            M::WakeUpAck => Vec::new(),
            M::GoToConfig => {
                self.state = StationState::Config;
                ack(Vec::new())
            }
            M::GoToMeasurement => {
                if self.channel.is_none() || self.joined == 0 {
                    return err(ErrorCode::InvalidMessage);
                }
                self.state = StationState::Measurement;
                ack(Vec::new())
            }
            M::Reset => {
                self.state = StationState::Config;
                self.channel = None;
                self.joined = 0;
                vec![
                    Frame::master(M::ResetAck, Vec::new()),
                    Frame::master(M::WakeUp, Vec::new()),
                ]
            }
            M::ReqDid => ack(self.cfg.device_id.to_be_bytes().to_vec()),
            M::ReqProductCode => ack(self.cfg.product_code.as_bytes().to_vec()),
            M::ReqFirmwareRevision => ack(FirmwareRevision {
                major: 4,
                minor: 3,
                revision: 2,
                build: None,
            }
            .to_bytes()),
            M::ReqHardwareVersion => ack(vec![2, 3]),
            M::ReqConfiguration => self.configuration(),
            M::DisableMaster if self.state == StationState::Config => {
                self.channel = None;
                self.joined = 0;
                self.retransmit.clear();
                ack(Vec::new())
            }
            M::EnableMaster if self.state == StationState::Config => {
                match aw::decode_enable_master(p) {
                    Ok(ch) => {
                        self.channel = Some(ch);
                        self.radio_on_at = self.now;
                        self.joined = 0;
                        ack(p.to_vec())
                    }
                    Err(_) => err(ErrorCode::InvalidParameter),
                }
            }
            M::ReqRadioChannel => match aw::encode_radio_channel(self.channel) {
                Ok(b) => ack(b.to_vec()),
                Err(_) => err(ErrorCode::DeviceError),
            },
            M::SetOutputConfiguration if p.is_empty() => {
                ack(OutputConfiguration::awinda_snapshot(self.rate).to_bytes())
            }
            M::SetOutputConfiguration if self.state == StationState::Config => {
                match OutputConfiguration::decode(p) {
                    Ok(c) => match c.0.as_slice() {
                        [s] if s.xdi == xdi::AWINDA_SNAPSHOT => {
                            let max = max_update_rate(self.joined.max(1)).unwrap_or(40);
                            if s.rate == 0 || s.rate > max {
                                err(ErrorCode::InvalidParameter)
                            } else {
                                self.rate = s.rate;
                                ack(c.to_bytes())
                            }
                        }
                        // MTi-style output lists: the station has no configurable outputs.
                        _ => err(ErrorCode::InvalidMessage),
                    },
                    Err(_) => err(ErrorCode::InvalidParameter),
                }
            }
            M::ReqFrameRates => {
                let x = match p {
                    [a, b] => u16::from_be_bytes([*a, *b]),
                    _ => return err(ErrorCode::InvalidParameter),
                };
                let max = max_update_rate(self.joined.max(1)).unwrap_or(40);
                let rates = [120u16, 100, 80, 75, 60, 50, 40, 25, 20, 10]
                    .into_iter()
                    .filter(|r| *r <= max)
                    .collect();
                ack(FrameRates { xdi: x, rates }.to_bytes())
            }
            M::ReqMasterSettings => {
                let m = MasterSettings::new(
                    self.cfg.device_id,
                    &self.cfg.product_code,
                    self.rate,
                    self.channel.unwrap_or(0),
                );
                match m.to_bytes() {
                    Ok(b) => ack(b),
                    Err(_) => err(ErrorCode::DeviceError),
                }
            }
            _ => err(ErrorCode::InvalidMessage),
        }
    }

    /// Produces one update period's messages while measuring: one MTData2 per MTw that got
    /// its live slot, due retransmissions, and once per second the 0x18 indication.
    pub fn next_frame(&mut self) -> Vec<Frame> {
        self.last_truth.clear();
        if self.state != StationState::Measurement {
            return Vec::new();
        }
        let mut out = Vec::new();
        let radio = self.cfg.radio;
        let rate = self.rate;
        for (i, mtw) in self.mtws[..self.joined].iter_mut().enumerate() {
            let bid = (i + 1) as u8;
            let snap = mtw.next_snapshot(rate);
            self.last_truth.push(TruthRecord {
                device_id: mtw.device_id(),
                frame_number: snap.frame_number,
                motion: mtw.truth(),
            });
            let rssi = (radio.rssi_dbm + 4.0 * self.noise.gaussian()).clamp(-100.0, -20.0) as i8;
            if self.noise.uniform() < radio.loss {
                if self.noise.uniform() >= radio.permanent_loss {
                    let (lo, hi) = radio.retransmit_delay;
                    let span = u64::from(hi.saturating_sub(lo)) + 1;
                    let delay = u64::from(lo) + self.noise.next_u64() % span;
                    self.retransmit.push_back((self.tick + delay, bid, snap));
                }
                continue;
            }
            out.extend(snapshot_frame(bid, snap, false, rssi));
        }
        // Due retransmissions, oldest first.
        let mut keep = VecDeque::with_capacity(self.retransmit.len());
        while let Some((due, bid, snap)) = self.retransmit.pop_front() {
            if due <= self.tick {
                let rssi = radio.rssi_dbm as i8;
                out.extend(snapshot_frame(bid, snap, true, rssi));
            } else {
                keep.push_back((due, bid, snap));
            }
        }
        self.retransmit = keep;
        if self.tick % u64::from(rate.max(1)) == 0 {
            let per = self.mtws[..self.joined]
                .iter()
                .map(|m| aw::PacketErrorRate {
                    device_id: m.device_id(),
                    value: (radio.loss * 100.0).round() as u8,
                })
                .collect();
            out.push(Frame::master(
                MessageId::MasterIndication,
                MasterIndication::PacketErrorRates(per).to_bytes(),
            ));
        }
        self.tick += 1;
        out
    }
}

fn snapshot_frame(
    bid: u8,
    snapshot: AwindaSnapshot,
    retransmitted: bool,
    rssi: i8,
) -> Option<Frame> {
    MtData2 {
        items: vec![
            DataItem::AwindaSnapshot {
                snapshot,
                retransmitted,
            },
            DataItem::Rssi(rssi),
        ],
    }
    .to_frame(bid)
    .ok()
}

#[derive(Debug, Default)]
struct Shared {
    sent: Mutex<VecDeque<SentSnapshot>>,
    truth: Mutex<VecDeque<TruthRecord>>,
    frames_out: Mutex<u64>,
    /// Garbage to write before the next frame, and the bytes of it written so far.
    garbage: Mutex<(Vec<u8>, u64)>,
}

const LOG_LEN: usize = 65536;

/// An Awinda station emulator on a pseudo-terminal. Dropping it closes the pty.
#[derive(Debug)]
pub struct StationEmulator {
    slave_path: PathBuf,
    shared: Arc<Shared>,
    task: tokio::task::JoinHandle<()>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl StationEmulator {
    /// Opens a pty (optionally symlinked at `link`) and serves a station on it.
    pub fn spawn(
        cfg: StationEmulatorConfig,
        sources: Vec<Box<dyn OrientationSource>>,
        link: Option<&Path>,
    ) -> std::io::Result<Self> {
        let pty = Pty::open(link)?;
        let slave_path = pty.slave_path().to_path_buf();
        let shared = Arc::new(Shared::default());
        let device = StationDevice::new(cfg, sources);
        let task = tokio::spawn(run_station(pty, device, shared.clone()));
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

    /// Snapshots sent so far (the last 65536).
    pub fn sent(&self) -> Vec<SentSnapshot> {
        lock(&self.shared.sent).iter().cloned().collect()
    }

    /// Writes `bytes` of line noise on the serial line before the next data frame (a client
    /// must resynchronise on the next preamble).
    pub fn inject_garbage(&self, bytes: &[u8]) {
        lock(&self.shared.garbage).0.extend_from_slice(bytes);
    }

    /// Garbage bytes written so far.
    pub fn garbage_sent(&self) -> u64 {
        lock(&self.shared.garbage).1
    }

    /// Ground truth of the snapshots generated so far (the last 65536).
    pub fn truth(&self) -> Vec<TruthRecord> {
        lock(&self.shared.truth).iter().copied().collect()
    }
}

impl Drop for StationEmulator {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn send(pty: &Pty, f: &Frame) -> std::io::Result<bool> {
    let bytes = f.to_bytes().unwrap_or_default();
    pty.write_within(&bytes, Duration::from_millis(50)).await
}

async fn run_station(pty: Pty, mut device: StationDevice, shared: Arc<Shared>) {
    let start = tokio::time::Instant::now();
    let mut framer = Framer::new();
    let mut buf = [0u8; 1024];
    let mut rate = device.update_rate();
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate)));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            r = pty.read(&mut buf) => {
                let n = match r { Ok(n) => n, Err(_) => { tokio::time::sleep(Duration::from_millis(10)).await; 0 } };
                let mut frames = Vec::new();
                framer.push_all(buf.get(..n).unwrap_or_default(), |f| frames.push(f));
                for f in frames {
                    device.set_time(start.elapsed().as_secs_f64());
                    for reply in device.handle(&f) {
                        let _ = send(&pty, &reply).await;
                    }
                }
                if device.update_rate() != rate {
                    rate = device.update_rate();
                    ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate)));
                    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                }
            }
            _ = ticker.tick() => {
                let noise = std::mem::take(&mut lock(&shared.garbage).0);
                if !noise.is_empty() && matches!(pty.write_within(&noise, Duration::from_millis(50)).await, Ok(true)) {
                    lock(&shared.garbage).1 += noise.len() as u64;
                }
                device.set_time(start.elapsed().as_secs_f64());
                let frames = device.next_frame();
                {
                    let mut t = lock(&shared.truth);
                    for r in &device.last_truth {
                        if t.len() >= LOG_LEN { t.pop_front(); }
                        t.push_back(*r);
                    }
                }
                for f in frames {
                    if f.message_id == MessageId::MtData2
                        && let Ok(m) = MtData2::decode(&f.payload)
                    {
                        for item in m.items {
                            if let DataItem::AwindaSnapshot { snapshot, retransmitted } = item {
                                let mut s = lock(&shared.sent);
                                if s.len() >= LOG_LEN { s.pop_front(); }
                                s.push_back(SentSnapshot { bus_id: f.bus_id, snapshot, retransmitted });
                            }
                        }
                    }
                    if matches!(send(&pty, &f).await, Ok(true)) {
                        *lock(&shared.frames_out) += 1;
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

    fn station(n: usize) -> StationDevice {
        let cfg = StationEmulatorConfig::with_mtws(n);
        let sources = (0..n)
            .map(|_| Box::new(Stationary(quat::IDENTITY)) as Box<dyn OrientationSource>)
            .collect();
        StationDevice::new(cfg, sources)
    }

    #[test]
    fn control_sequence_and_rate_limits() {
        let mut s = station(6);
        let r = s.handle(&Frame::master(MessageId::EnableMaster, vec![0, 26]));
        assert_eq!(r[0].payload, vec![ErrorCode::InvalidParameter.raw()]);
        let r = s.handle(&Frame::master(MessageId::EnableMaster, vec![0, 19]));
        assert_eq!(r[0].message_id, MessageId::EnableMasterAck);
        s.set_time(10.0);
        assert_eq!(s.joined(), 6);
        // 6 MTws: 120 Hz refused, 100 Hz accepted.
        let set = |r| {
            Frame::master(
                MessageId::SetOutputConfiguration,
                OutputConfiguration::awinda_snapshot(r).to_bytes(),
            )
        };
        assert_eq!(s.handle(&set(120))[0].message_id, MessageId::Error);
        assert_eq!(
            s.handle(&set(100))[0].message_id,
            MessageId::SetOutputConfigurationAck
        );
        assert!(s.next_frame().is_empty());
        s.handle(&Frame::master(MessageId::GoToMeasurement, vec![]));
        let frames = s.next_frame();
        let data: Vec<_> = frames
            .iter()
            .filter(|f| f.message_id == MessageId::MtData2)
            .collect();
        assert_eq!(data.len(), 6);
        assert_eq!(data[5].bus_id, 6);
        // Radio control is refused while measuring.
        let r = s.handle(&Frame::master(MessageId::DisableMaster, vec![]));
        assert_eq!(r[0].message_id, MessageId::Error);
    }
}
