//! The bridge's Xbus drivers over tokio-serial: [`MtiDriver`] for MTi-class devices and
//! [`StationDriver`] for an Awinda station or dongle. Both open the port (a real `/dev/ttyUSBn`
//! or an emulator's pty), drain stale input, answer WakeUp, configure the device, stream, and
//! on any loss (port closed, read error, silence) reconnect with exponential backoff and
//! configure again. Garbage on the line is skipped by the framer and counted. Every
//! unexpected reply is logged verbatim in hex via `tracing`.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::xbus::awinda::{self as aw, AwindaSnapshot};
use protocol::xbus::config::FirmwareRevision;
use protocol::xbus::mtdata2::xdi;
use protocol::xbus::{
    DataItem, DeviceConfiguration, ErrorCode, Frame, Framer, MessageId, MtData2,
    OutputConfiguration, OutputSetting, Precision,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{mpsc, watch};
use tokio_serial::{SerialPort, SerialPortBuilderExt, SerialStream};

use super::quat::{Quat, Vec3};

/// Why a driver session ended.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// Opening or configuring the serial port failed.
    #[error("serial port: {0}")]
    Serial(String),
    /// Reading or writing failed.
    #[error("i/o: {0}")]
    Io(String),
    /// The port reported end of file (device unplugged, pty closed).
    #[error("port closed")]
    Closed,
    /// No reply to a request after all retries.
    #[error("no reply to {request} after {tries} tries")]
    Timeout {
        /// The request's name.
        request: &'static str,
        /// Tries made.
        tries: u32,
    },
    /// The device answered a request with Error (0x42).
    #[error("device refused {request}: error {code:?}")]
    Device {
        /// The request's name.
        request: &'static str,
        /// The device's error code.
        code: ErrorCode,
    },
    /// No data for longer than the data timeout while measuring.
    #[error("no data for {0:?}")]
    Silent(Duration),
    /// The device sent WakeUp while measuring (it was reset).
    #[error("device reset itself")]
    DeviceReset,
    /// A reply could not be decoded.
    #[error("bad reply to {request}: {error}")]
    BadReply {
        /// The request's name.
        request: &'static str,
        /// The decode error.
        error: String,
    },
    /// No MTw joined the station within the join timeout.
    #[error("no MTw joined within {0:?}")]
    NoMtws(Duration),
    /// The device was never configured within the start timeout: the driver gave up.
    #[error("gave up after the start timeout of {timeout:?}: {last}")]
    StartTimeout {
        /// The start timeout.
        timeout: Duration,
        /// The last session's error.
        last: String,
    },
}

/// Prefix of the `Disconnected` reason with which a driver gives up at its start timeout.
pub const START_TIMEOUT_REASON: &str = "gave up after the start timeout";

/// The one clear message for a port that cannot be opened: which port and what to check.
pub fn port_help(port: &str, error: &str) -> String {
    let missing = !std::path::Path::new(port).exists();
    let what = if missing {
        format!("serial port {port} does not exist")
    } else {
        format!("serial port {port} cannot be opened ({error})")
    };
    format!(
        "{what}. Check that the device is plugged in and powered, that {port} is its port \
         (`ls -l /dev/serial/by-id/ /dev/ttyUSB*`; Xsens USB devices are FTDI-based, \
         ftdi_sio), that your user may open it (group dialout), or give an emulator's link \
         (`bridge emulate mti --link PATH`, `bridge emulate mtw --link PATH`)"
    )
}

/// Link and stream counters of a driver (cumulative over reconnects).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkStats {
    /// Valid frames received.
    pub frames: u64,
    /// Bytes skipped while resynchronising (garbage, rejected candidates, stale input).
    pub garbage_bytes: u64,
    /// Candidate frames with a bad checksum.
    pub bad_checksums: u64,
    /// Candidate frames with an oversized length.
    pub oversized: u64,
    /// Replies that were not expected at that point (logged in hex).
    pub unexpected: u64,
    /// Error (0x42) messages from the device.
    pub device_errors: u64,
    /// MTData2 payloads that failed to decode (logged in hex).
    pub decode_errors: u64,
    /// Sessions that ended and were retried.
    pub reconnects: u64,
    /// Successful configurations (first connection included).
    pub connections: u64,
    /// Samples delivered.
    pub samples: u64,
    /// Packet-counter gaps seen (MTi).
    pub gaps: u64,
    /// Packets missing according to the packet counter (MTi).
    pub missed_packets: u64,
    /// Frames the tap channel had no room for.
    pub tap_dropped: u64,
}

/// Direction of a tapped frame, seen from the bridge (the drivers' common [`crate::tap`]).
pub use crate::tap::TapDirection as Direction;

/// One raw frame handed to capture: its wire bytes (preamble through checksum), direction and
/// CLOCK_MONOTONIC time ([`crate::tap::WireFrame`]; `peer` is `None` on a serial line).
pub use crate::tap::WireFrame as TappedFrame;

/// Where a driver copies every raw frame ([`crate::tap::wire_tap`]); a full ring drops frames
/// (counted in [`LinkStats::tap_dropped`] and by the tap) and never blocks the driver.
pub type Tap = crate::tap::WireTap;

/// Identity of the device at the other end.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeviceInfo {
    /// Device id.
    pub device_id: u32,
    /// Product code, if the device answered.
    pub product_code: Option<String>,
    /// Firmware revision, if the device answered.
    pub firmware: Option<FirmwareRevision>,
    /// The output configuration read back from the device after setting it (MTi).
    #[serde(default)]
    pub output_configuration: Option<OutputConfiguration>,
}

fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 3);
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        s.push_str(&format!("{b:02X}"));
    }
    s
}

fn frame_hex(f: &Frame) -> String {
    f.to_bytes().map(|b| hex(&b)).unwrap_or_default()
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Timing of requests, data supervision and reconnection.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LinkTiming {
    /// Wait per try for a reply (mtdevice.py uses 0.2 s).
    pub reply_timeout: Duration,
    /// Tries per request.
    pub retries: u32,
    /// Silence while measuring after which the device counts as lost.
    pub data_timeout: Duration,
    /// First reconnection delay.
    pub backoff_initial: Duration,
    /// Largest reconnection delay.
    pub backoff_max: Duration,
    /// Give up when no session was ever configured this long after the start (the driver
    /// reports [`DriverError::StartTimeout`] as its last `Disconnected` and ends); `None`
    /// retries forever. Reconnections after a first success are never given up.
    #[serde(default)]
    pub start_timeout: Option<Duration>,
}

impl Default for LinkTiming {
    fn default() -> Self {
        Self {
            reply_timeout: Duration::from_millis(200),
            retries: 5,
            data_timeout: Duration::from_secs(1),
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(2),
            start_timeout: None,
        }
    }
}

/// One open serial connection with its framer.
struct Link<'a> {
    port: SerialStream,
    framer: &'a mut Framer,
    stats: &'a Mutex<LinkStats>,
    timing: LinkTiming,
    /// Framer counters of earlier sessions (the framer restarts per session).
    base: LinkStats,
    tap: Option<Tap>,
}

fn open_port(path: &str, baud: u32, rts_cts: bool) -> Result<SerialStream, DriverError> {
    let flow = if rts_cts {
        tokio_serial::FlowControl::Hardware
    } else {
        tokio_serial::FlowControl::None
    };
    let port = tokio_serial::new(path, baud)
        .flow_control(flow)
        .open_native_async()
        .map_err(|e| DriverError::Serial(format!("{path}: {e}")))?;
    // Drain whatever the device sent before we listened.
    let _ = port.clear(tokio_serial::ClearBuffer::Input);
    Ok(port)
}

impl Link<'_> {
    fn sync_stats(&self) {
        let f = self.framer.stats();
        let mut s = lock(self.stats);
        s.frames = self.base.frames + f.frames;
        s.garbage_bytes = self.base.garbage_bytes + f.skipped_bytes;
        s.bad_checksums = self.base.bad_checksums + f.bad_checksums;
        s.oversized = self.base.oversized + f.oversized;
    }

    fn tap(&self, direction: Direction, f: &Frame) {
        if let Some(tap) = &self.tap {
            let bytes = f.to_bytes().unwrap_or_default();
            if !tap.record(direction, crate::tap::TapTransport::Serial, None, &bytes) {
                lock(self.stats).tap_dropped += 1;
            }
        }
    }

    async fn send(&mut self, frame: &Frame) -> Result<(), DriverError> {
        self.tap(Direction::Tx, frame);
        let bytes = frame
            .to_bytes()
            .map_err(|e| DriverError::Io(e.to_string()))?;
        self.port
            .write_all(&bytes)
            .await
            .map_err(|e| DriverError::Io(e.to_string()))
    }

    /// The next frame before `deadline`, or `None` at the deadline.
    async fn next_frame(
        &mut self,
        deadline: tokio::time::Instant,
    ) -> Result<Option<Frame>, DriverError> {
        let mut buf = [0u8; 2048];
        loop {
            if let Some(f) = self.framer.pop() {
                self.sync_stats();
                self.tap(Direction::Rx, &f);
                return Ok(Some(f));
            }
            let n = match tokio::time::timeout_at(deadline, self.port.read(&mut buf)).await {
                Err(_) => {
                    self.sync_stats();
                    return Ok(None);
                }
                Ok(Ok(0)) => return Err(DriverError::Closed),
                Ok(Ok(n)) => n,
                Ok(Err(e)) => return Err(DriverError::Io(e.to_string())),
            };
            let mut data = buf.get(..n).unwrap_or_default();
            while !data.is_empty() {
                let took = self.framer.push(data);
                data = data.get(took..).unwrap_or_default();
                if took == 0 {
                    // Full buffer without a frame cannot happen after pop() returned None;
                    // clear defensively so a read never spins.
                    self.framer.clear();
                }
            }
            self.sync_stats();
        }
    }

    fn unexpected(&self, context: &str, f: &Frame) {
        lock(self.stats).unexpected += 1;
        tracing::warn!(
            "xbus: unexpected {} (0x{:02X}) while {context}: {}",
            f.message_id.name(),
            f.message_id.raw(),
            frame_hex(f)
        );
    }

    /// Sends `id` with `payload` to `bus_id` and waits for its ack (id + 1), retrying.
    async fn transact(
        &mut self,
        bus_id: u8,
        id: MessageId,
        payload: Vec<u8>,
    ) -> Result<Frame, DriverError> {
        let request = Frame::new(bus_id, id, payload);
        let want = id.ack();
        for _ in 0..self.timing.retries.max(1) {
            self.send(&request).await?;
            let deadline = tokio::time::Instant::now() + self.timing.reply_timeout;
            while let Some(f) = self.next_frame(deadline).await? {
                match f.message_id {
                    m if m == want => return Ok(f),
                    MessageId::Error => {
                        lock(self.stats).device_errors += 1;
                        tracing::warn!("xbus: {} refused: {}", id.name(), frame_hex(&f));
                        let code = f
                            .payload
                            .first()
                            .map(|c| ErrorCode::from_raw(*c))
                            .unwrap_or(ErrorCode::Other(0));
                        return Err(DriverError::Device {
                            request: id.name(),
                            code,
                        });
                    }
                    MessageId::WakeUp => {
                        // Power-up or reset: keep the device in Config, then ask again.
                        self.send(&Frame::master(MessageId::WakeUpAck, Vec::new()))
                            .await?;
                        self.send(&request).await?;
                    }
                    // Data still streaming before GoToConfig took effect, station notices.
                    MessageId::MtData2 | MessageId::MasterIndication => {}
                    _ => self.unexpected(id.name(), &f),
                }
            }
        }
        Err(DriverError::Timeout {
            request: id.name(),
            tries: self.timing.retries.max(1),
        })
    }

    async fn device_info(&mut self) -> Result<DeviceInfo, DriverError> {
        let did = self.transact(0xFF, MessageId::ReqDid, Vec::new()).await?;
        let device_id = match did.payload.as_slice() {
            [a, b, c, d] => u32::from_be_bytes([*a, *b, *c, *d]),
            _ => {
                return Err(DriverError::BadReply {
                    request: "ReqDid",
                    error: hex(&did.payload),
                });
            }
        };
        let product_code = match self
            .transact(0xFF, MessageId::ReqProductCode, Vec::new())
            .await
        {
            Ok(f) => protocol::xbus::config::decode_product_code(&f.payload).ok(),
            Err(DriverError::Device { .. }) => None,
            Err(e) => return Err(e),
        };
        let firmware = match self
            .transact(0xFF, MessageId::ReqFirmwareRevision, Vec::new())
            .await
        {
            Ok(f) => FirmwareRevision::decode(&f.payload).ok(),
            Err(DriverError::Device { .. }) => None,
            Err(e) => return Err(e),
        };
        Ok(DeviceInfo {
            device_id,
            product_code,
            firmware,
            output_configuration: None,
        })
    }
}

/// Runs `session` again and again with backoff until the event receiver is gone, or until
/// the start timeout passes without a first configured session. A port that cannot be opened
/// is explained once (naming the port and what to check), then retried quietly.
async fn supervise<E, F, Fut>(
    port: String,
    timing: LinkTiming,
    stats: Arc<Mutex<LinkStats>>,
    tx: mpsc::Sender<E>,
    disconnected: impl Fn(String) -> E,
    mut session: F,
) where
    F: FnMut(Arc<Mutex<LinkStats>>, mpsc::Sender<E>) -> Fut,
    Fut: std::future::Future<Output = (Result<(), DriverError>, bool)>,
{
    let started = tokio::time::Instant::now();
    let mut backoff = timing.backoff_initial;
    let mut ever_connected = false;
    let mut explained = false;
    loop {
        if tx.is_closed() {
            return;
        }
        let (result, was_connected) = session(stats.clone(), tx.clone()).await;
        ever_connected |= was_connected;
        match result {
            Ok(()) => return,
            Err(DriverError::Serial(e)) if !ever_connected => {
                if !explained {
                    let wait = timing.start_timeout.map_or_else(
                        || "retrying until it appears".to_owned(),
                        |t| format!("retrying for up to {t:?}"),
                    );
                    tracing::error!("xbus: {}; {wait}", port_help(&port, &e));
                    explained = true;
                } else {
                    tracing::debug!("xbus: {e}");
                }
                lock(&stats).reconnects += 1;
                if tx
                    .send(disconnected(DriverError::Serial(e.clone()).to_string()))
                    .await
                    .is_err()
                {
                    return;
                }
                if let Some(t) = timing.start_timeout
                    && started.elapsed() >= t
                {
                    let last = port_help(&port, &e);
                    let _ = tx
                        .send(disconnected(
                            DriverError::StartTimeout { timeout: t, last }.to_string(),
                        ))
                        .await;
                    return;
                }
            }
            Err(e) => {
                tracing::warn!("xbus: session ended: {e}; reconnecting in {backoff:?}");
                lock(&stats).reconnects += 1;
                if tx.send(disconnected(e.to_string())).await.is_err() {
                    return;
                }
                if let Some(t) = timing.start_timeout
                    && !ever_connected
                    && started.elapsed() >= t
                {
                    let _ = tx
                        .send(disconnected(
                            DriverError::StartTimeout {
                                timeout: t,
                                last: e.to_string(),
                            }
                            .to_string(),
                        ))
                        .await;
                    return;
                }
            }
        }
        if was_connected {
            backoff = timing.backoff_initial;
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(timing.backoff_max);
    }
}

// ---------------------------------------------------------------------------------------
// MTi

/// Which MTData2 outputs the MTi driver asks for (packet counter and sample time fine are
/// always on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MtiOutputs {
    /// Orientation quaternion (0x2010).
    pub quaternion: bool,
    /// Euler angles (0x2030).
    pub euler: bool,
    /// Acceleration (0x4020).
    pub acceleration: bool,
    /// Rate of turn (0x8020).
    pub rate_of_turn: bool,
    /// Magnetic field (0xC020).
    pub magnetic_field: bool,
    /// Status word (0xE020).
    pub status_word: bool,
}

impl Default for MtiOutputs {
    fn default() -> Self {
        Self {
            quaternion: true,
            euler: true,
            acceleration: true,
            rate_of_turn: true,
            magnetic_field: true,
            status_word: true,
        }
    }
}

/// Names of [`parse_outputs`]: (name, XDI type, real-valued).
pub const OUTPUT_NAMES: [(&str, u16, bool); 21] = [
    ("counter", xdi::PACKET_COUNTER, false),
    ("stf", xdi::SAMPLE_TIME_FINE, false),
    ("stc", xdi::SAMPLE_TIME_COARSE, false),
    ("utc", xdi::UTC_TIME, false),
    ("temp", xdi::TEMPERATURE, true),
    ("quat", xdi::QUATERNION, true),
    ("matrix", xdi::ROTATION_MATRIX, true),
    ("euler", xdi::EULER_ANGLES, true),
    ("baro", xdi::BARO_PRESSURE, false),
    ("dv", xdi::DELTA_V, true),
    ("acc", xdi::ACCELERATION, true),
    ("freeacc", xdi::FREE_ACCELERATION, true),
    ("acchr", xdi::ACCELERATION_HR, true),
    ("gyr", xdi::RATE_OF_TURN, true),
    ("dq", xdi::DELTA_Q, true),
    ("gyrhr", xdi::RATE_OF_TURN_HR, true),
    ("mag", xdi::MAGNETIC_FIELD, true),
    ("statusbyte", xdi::STATUS_BYTE, false),
    ("status", xdi::STATUS_WORD, false),
    ("deviceid", xdi::DEVICE_ID, false),
    ("locationid", xdi::LOCATION_ID, false),
];

/// Parses an output list such as `acc@2000,gyr@2000,quat:f64:ned@400` into a
/// SetOutputConfiguration. Each entry is `NAME[:PRECISION][:FRAME][@RATE]`: a name of
/// [`OUTPUT_NAMES`], precision `f32` (default), `fp1220`, `fp1632` or `f64`, frame `enu`
/// (default), `ned` or `nwu` (real-valued outputs only), rate in Hz or `max` (default: with
/// every packet). The packet counter and sample time fine are added first unless listed.
pub fn parse_outputs(spec: &str) -> Result<OutputConfiguration, String> {
    use protocol::xbus::CoordinateFrame;
    let mut v: Vec<OutputSetting> = Vec::new();
    for entry in spec.split(',').map(str::trim).filter(|e| !e.is_empty()) {
        let (head, rate) = match entry.split_once('@') {
            Some((h, r)) => (h, Some(r.trim())),
            None => (entry, None),
        };
        let mut parts = head.split(':').map(str::trim);
        let name = parts.next().unwrap_or_default().to_ascii_lowercase();
        let Some(&(_, ty, real)) = OUTPUT_NAMES.iter().find(|(n, _, _)| *n == name) else {
            let names: Vec<&str> = OUTPUT_NAMES.iter().map(|(n, _, _)| *n).collect();
            return Err(format!(
                "unknown output {name:?} in {entry:?}; known: {}",
                names.join(", ")
            ));
        };
        let mut precision = Precision::Float32;
        let mut frame = CoordinateFrame::Enu;
        for opt in parts {
            match opt.to_ascii_lowercase().as_str() {
                "f32" => precision = Precision::Float32,
                "fp1220" => precision = Precision::Fixed1220,
                "fp1632" => precision = Precision::Fixed1632,
                "f64" => precision = Precision::Float64,
                "enu" => frame = CoordinateFrame::Enu,
                "ned" => frame = CoordinateFrame::Ned,
                "nwu" => frame = CoordinateFrame::Nwu,
                other => {
                    return Err(format!(
                        "unknown option {other:?} in {entry:?}: precision f32|fp1220|fp1632|f64, \
                         frame enu|ned|nwu"
                    ));
                }
            }
        }
        if !real && (precision != Precision::Float32 || frame != CoordinateFrame::Enu) {
            return Err(format!(
                "{name} is not real-valued: it takes no precision or frame"
            ));
        }
        let rate = match rate {
            None => protocol::xbus::config::RATE_MAX,
            Some(r) if r.eq_ignore_ascii_case("max") => protocol::xbus::config::RATE_MAX,
            Some(r) => match r.parse::<u16>() {
                Ok(n) if n > 0 && n != protocol::xbus::config::RATE_MAX => n,
                _ => return Err(format!("bad rate {r:?} in {entry:?}: 1..65534 Hz or max")),
            },
        };
        if v.iter().any(|s| s.xdi & xdi::TYPE_MASK == ty) {
            return Err(format!("{name} is listed twice"));
        }
        let bits = if real {
            precision.bits() | frame.bits()
        } else {
            0
        };
        v.push(OutputSetting {
            xdi: ty | bits,
            rate,
        });
    }
    if v.is_empty() {
        return Err("empty output list".into());
    }
    for ty in [xdi::SAMPLE_TIME_FINE, xdi::PACKET_COUNTER] {
        if !v.iter().any(|s| s.xdi == ty) {
            v.insert(
                0,
                OutputSetting {
                    xdi: ty,
                    rate: protocol::xbus::config::RATE_MAX,
                },
            );
        }
    }
    Ok(OutputConfiguration(v))
}

/// Configuration of the MTi driver.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtiDriverConfig {
    /// Serial port path.
    pub port: String,
    /// Baud rate (115200 is the MTi default).
    pub baud: u32,
    /// Output rate in Hz (must divide the device clock, 400 Hz on MTi-100/300).
    pub rate_hz: u16,
    /// Outputs.
    pub outputs: MtiOutputs,
    /// Precision of real values.
    pub precision: Precision,
    /// An explicit output list (any MTData2 type, precision, frame and rate; see
    /// [`parse_outputs`]) instead of `rate_hz`, `outputs` and `precision`.
    #[serde(default)]
    pub output: Option<OutputConfiguration>,
    /// Request and reconnection timing.
    pub timing: LinkTiming,
}

impl MtiDriverConfig {
    /// Defaults for a port: 115200 Bd, 100 Hz, all outputs, float32.
    pub fn new(port: impl Into<String>) -> Self {
        Self {
            port: port.into(),
            baud: 115_200,
            rate_hz: 100,
            outputs: MtiOutputs::default(),
            precision: Precision::Float32,
            output: None,
            timing: LinkTiming::default(),
        }
    }

    /// The SetOutputConfiguration (0xC0) list for this configuration.
    pub fn output_configuration(&self) -> OutputConfiguration {
        if let Some(c) = &self.output {
            return c.clone();
        }
        let p = self.precision.bits();
        let r = self.rate_hz;
        let o = self.outputs;
        let mut v = vec![
            OutputSetting {
                xdi: xdi::PACKET_COUNTER,
                rate: 0xFFFF,
            },
            OutputSetting {
                xdi: xdi::SAMPLE_TIME_FINE,
                rate: 0xFFFF,
            },
        ];
        for (on, x) in [
            (o.quaternion, xdi::QUATERNION | p),
            (o.euler, xdi::EULER_ANGLES | p),
            (o.acceleration, xdi::ACCELERATION | p),
            (o.rate_of_turn, xdi::RATE_OF_TURN | p),
            (o.magnetic_field, xdi::MAGNETIC_FIELD | p),
        ] {
            if on {
                v.push(OutputSetting { xdi: x, rate: r });
            }
        }
        if o.status_word {
            v.push(OutputSetting {
                xdi: xdi::STATUS_WORD,
                rate: 0xFFFF,
            });
        }
        OutputConfiguration(v)
    }
}

/// One MTi sample.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtiSample {
    /// Host monotonic time of reception, ns since the driver started.
    pub t_ns: u64,
    /// Packet counter.
    pub packet_counter: Option<u16>,
    /// Device sample time (100 µs units [INF]).
    pub sample_time_fine: Option<u32>,
    /// Orientation quaternion (w, x, y, z), body to ENU.
    pub quaternion: Option<Quat>,
    /// Roll, pitch, yaw in degrees.
    pub euler_deg: Option<Vec3>,
    /// Acceleration (m/s²).
    pub acceleration: Option<Vec3>,
    /// Rate of turn (rad/s).
    pub rate_of_turn: Option<Vec3>,
    /// Magnetic field (a.u.).
    pub magnetic_field: Option<Vec3>,
    /// Status word.
    pub status_word: Option<u32>,
    /// Packets missing between the previous sample and this one (packet-counter gap).
    pub missed_before: u32,
    /// Every item of the message, typed (all outputs, including those without a field above).
    #[serde(default)]
    pub items: Vec<DataItem>,
}

impl MtiSample {
    /// Fills a sample from an MTData2 message.
    pub fn from_mtdata2(m: &MtData2, t_ns: u64) -> Self {
        let mut s = MtiSample {
            t_ns,
            ..Default::default()
        };
        for item in &m.items {
            match item {
                DataItem::PacketCounter(c) => s.packet_counter = Some(*c),
                DataItem::SampleTimeFine(t) => s.sample_time_fine = Some(*t),
                DataItem::Quaternion { q, .. } => s.quaternion = Some(*q),
                DataItem::EulerAngles { rpy, .. } => s.euler_deg = Some(*rpy),
                DataItem::Acceleration { v, .. } => s.acceleration = Some(*v),
                DataItem::RateOfTurn { v, .. } => s.rate_of_turn = Some(*v),
                DataItem::MagneticField { v, .. } => s.magnetic_field = Some(*v),
                DataItem::StatusWord(w) => s.status_word = Some(*w),
                _ => {}
            }
        }
        s.items.clone_from(&m.items);
        s
    }
}

/// What the MTi driver reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum MtiEvent {
    /// Configured and measuring.
    Connected(DeviceInfo),
    /// A sample.
    Sample(MtiSample),
    /// The session ended; the driver reconnects.
    Disconnected {
        /// Why.
        reason: String,
    },
}

/// A running MTi driver task. Dropping it stops the task.
#[derive(Debug)]
pub struct MtiDriver {
    rx: mpsc::Receiver<MtiEvent>,
    stats: Arc<Mutex<LinkStats>>,
    task: tokio::task::JoinHandle<()>,
}

impl MtiDriver {
    /// Starts the driver.
    pub fn spawn(cfg: MtiDriverConfig) -> Self {
        Self::spawn_with_tap(cfg, None)
    }

    /// Starts the driver, copying every raw frame to `tap`.
    pub fn spawn_with_tap(cfg: MtiDriverConfig, tap: Option<Tap>) -> Self {
        let (tx, rx) = mpsc::channel(1024);
        let stats = Arc::new(Mutex::new(LinkStats::default()));
        let timing = cfg.timing;
        let task = tokio::spawn(supervise(
            cfg.port.clone(),
            timing,
            stats.clone(),
            tx,
            |reason| MtiEvent::Disconnected { reason },
            move |stats, tx| {
                let cfg = cfg.clone();
                let tap = tap.clone();
                async move { mti_session(&cfg, &stats, &tx, tap).await }
            },
        ));
        Self { rx, stats, task }
    }

    /// The next event (`None` once the task ended).
    pub async fn next(&mut self) -> Option<MtiEvent> {
        self.rx.recv().await
    }

    /// Counters so far.
    pub fn stats(&self) -> LinkStats {
        *lock(&self.stats)
    }
}

impl Drop for MtiDriver {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn mti_session(
    cfg: &MtiDriverConfig,
    stats: &Mutex<LinkStats>,
    tx: &mpsc::Sender<MtiEvent>,
    tap: Option<Tap>,
) -> (Result<(), DriverError>, bool) {
    let mut framer = Framer::new();
    let port = match open_port(&cfg.port, cfg.baud, false) {
        Ok(p) => p,
        Err(e) => return (Err(e), false),
    };
    // Keep the cumulative framer counters: start from what earlier sessions saw.
    let before = *lock(stats);
    let mut link = Link {
        port,
        framer: &mut framer,
        stats,
        timing: cfg.timing,
        base: before,
        tap,
    };
    let r = mti_configure_and_stream(&mut link, cfg, tx).await;
    let connected = lock(stats).connections > before.connections;
    (r, connected)
}

async fn mti_configure_and_stream(
    link: &mut Link<'_>,
    cfg: &MtiDriverConfig,
    tx: &mpsc::Sender<MtiEvent>,
) -> Result<(), DriverError> {
    link.transact(0xFF, MessageId::GoToConfig, Vec::new())
        .await?;
    let info = link.device_info().await?;
    let wanted = cfg.output_configuration();
    let echo = link
        .transact(0xFF, MessageId::SetOutputConfiguration, wanted.to_bytes())
        .await?;
    if echo.payload != wanted.to_bytes() {
        tracing::warn!(
            "xbus: output configuration echo differs from the request: {}",
            hex(&echo.payload)
        );
    }
    // Read it back (an empty 0xC0 is the query).
    let back = link
        .transact(0xFF, MessageId::SetOutputConfiguration, Vec::new())
        .await?;
    let mut info = info;
    match OutputConfiguration::decode(&back.payload) {
        Ok(c) => {
            if c != wanted {
                lock(link.stats).unexpected += 1;
                tracing::warn!(
                    "xbus: output configuration read back differs from the request: {}",
                    frame_hex(&back)
                );
            }
            info.output_configuration = Some(c);
        }
        Err(e) => {
            lock(link.stats).unexpected += 1;
            tracing::warn!(
                "xbus: undecodable output configuration ({e}): {}",
                frame_hex(&back)
            );
        }
    }
    link.transact(0xFF, MessageId::GoToMeasurement, Vec::new())
        .await?;
    lock(link.stats).connections += 1;
    if tx.send(MtiEvent::Connected(info)).await.is_err() {
        return Ok(());
    }
    let mut last_counter: Option<u16> = None;
    loop {
        let deadline = tokio::time::Instant::now() + cfg.timing.data_timeout;
        let Some(f) = link.next_frame(deadline).await? else {
            return Err(DriverError::Silent(cfg.timing.data_timeout));
        };
        match f.message_id {
            MessageId::MtData2 => {
                let m = match MtData2::decode(&f.payload) {
                    Ok(m) => m,
                    Err(e) => {
                        lock(link.stats).decode_errors += 1;
                        tracing::warn!("xbus: undecodable MTData2 ({e}): {}", frame_hex(&f));
                        continue;
                    }
                };
                let t_ns = crate::clock::monotonic_ns();
                let mut s = MtiSample::from_mtdata2(&m, t_ns);
                if let (Some(c), Some(prev)) = (s.packet_counter, last_counter) {
                    let gap = c.wrapping_sub(prev).wrapping_sub(1);
                    // A jump "backwards" (gap near 2^16) is a duplicate or a restart.
                    if gap != 0 && gap < 0x8000 {
                        s.missed_before = u32::from(gap);
                        let mut st = lock(link.stats);
                        st.gaps += 1;
                        st.missed_packets += u64::from(gap);
                    }
                }
                if s.packet_counter.is_some() {
                    last_counter = s.packet_counter;
                }
                lock(link.stats).samples += 1;
                if tx.send(MtiEvent::Sample(s)).await.is_err() {
                    return Ok(());
                }
            }
            MessageId::WakeUp => {
                link.send(&Frame::master(MessageId::WakeUpAck, Vec::new()))
                    .await?;
                return Err(DriverError::DeviceReset);
            }
            MessageId::Error => {
                lock(link.stats).device_errors += 1;
                tracing::warn!("xbus: device error while measuring: {}", frame_hex(&f));
            }
            _ => link.unexpected("measuring", &f),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Awinda station

/// Highest update rate (Hz) the Awinda system supports for `mtws` MTws (1–5 → 120, 6–9 →
/// 100, 10 → 80, 11–20 → 60, 21–32 → 40); `None` outside 1–32.
pub fn max_update_rate(mtws: usize) -> Option<u16> {
    match mtws {
        1..=5 => Some(120),
        6..=9 => Some(100),
        10 => Some(80),
        11..=20 => Some(60),
        21..=32 => Some(40),
        _ => None,
    }
}

/// Configuration of the station driver.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StationDriverConfig {
    /// Serial port path.
    pub port: String,
    /// Baud rate (the station default is unknown; probe it on real hardware).
    pub baud: u32,
    /// Radio channel 11–25.
    pub channel: u8,
    /// MTws to wait for.
    pub mtws: usize,
    /// How long to wait for them (then go on with those that joined, if any).
    pub join_timeout: Duration,
    /// Requested update rate; capped by [`max_update_rate`] for the MTws that joined.
    pub update_rate: Option<u16>,
    /// RTS/CTS hardware flow control (XDA enables it for Awinda2 stations with firmware
    /// ≥ 4.2.1 and dongles ≥ 4.3.2 / hardware ≥ 2.3).
    pub hardware_flow_control: bool,
    /// Request and reconnection timing.
    pub timing: LinkTiming,
}

impl StationDriverConfig {
    /// Defaults: 921600 Bd, channel 19 (Xsens's example), 1 MTw, 10 s join window, max rate.
    pub fn new(port: impl Into<String>) -> Self {
        Self {
            port: port.into(),
            baud: 921_600,
            channel: 19,
            mtws: 1,
            join_timeout: Duration::from_secs(10),
            update_rate: None,
            hardware_flow_control: false,
            timing: LinkTiming::default(),
        }
    }
}

/// One MTw data message from the station.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtwData {
    /// Host monotonic time of reception, ns since the driver started.
    pub t_ns: u64,
    /// Bus id (1-based position in the Configuration list).
    pub bus_id: u8,
    /// The snapshot.
    pub snapshot: AwindaSnapshot,
    /// XDI 0xC811: a retransmission of a frame that missed its live slot.
    pub retransmitted: bool,
    /// RSSI (dBm) of the message, if present.
    pub rssi: Option<i8>,
}

/// What the station driver reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum StationEvent {
    /// The station answered and is in Config.
    Connected(DeviceInfo),
    /// The radio is on and these MTws (by bus id order) joined.
    MtwsJoined(Vec<u32>),
    /// Measuring at this update rate.
    Measuring {
        /// Update rate (Hz).
        update_rate: u16,
    },
    /// MTw data.
    Data(MtwData),
    /// Stopped on request (Config, radio off).
    Stopped,
    /// The session ended; the driver reconnects.
    Disconnected {
        /// Why.
        reason: String,
    },
}

/// A running station driver. Dropping it aborts the task; [`StationDriver::stop`] ends it
/// cleanly (GoToConfig, radio off).
///
/// Session: GoToConfig, ReqDID, ReqProductCode, ReqFWRev, DisableMaster, EnableMaster,
/// ReqConfiguration polled until the MTws joined, SetOutputConfiguration, GoToMeasurement,
/// then per-MTw MTData2 (BID = position in the Configuration list).
/// Inferred: EnableMaster's payload `[00 ch]`; that joined MTws are listed by the 0x0D
/// Configuration (documented for the data path, not for joining); that the update rate is set
/// with SetOutputConfiguration `[C8 10 00 rr]` (the station's 0xC1 in recordings) and that
/// this also makes the station operational; that DisableMaster is empty.
#[derive(Debug)]
pub struct StationDriver {
    rx: mpsc::Receiver<StationEvent>,
    stats: Arc<Mutex<LinkStats>>,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl StationDriver {
    /// Starts the driver.
    pub fn spawn(cfg: StationDriverConfig) -> Self {
        Self::spawn_with_tap(cfg, None)
    }

    /// Starts the driver, copying every raw frame to `tap`.
    pub fn spawn_with_tap(cfg: StationDriverConfig, tap: Option<Tap>) -> Self {
        let (tx, rx) = mpsc::channel(4096);
        let stats = Arc::new(Mutex::new(LinkStats::default()));
        let (stop, stop_rx) = watch::channel(false);
        let timing = cfg.timing;
        let task = tokio::spawn(supervise(
            cfg.port.clone(),
            timing,
            stats.clone(),
            tx,
            |reason| StationEvent::Disconnected { reason },
            move |stats, tx| {
                let cfg = cfg.clone();
                let stop_rx = stop_rx.clone();
                let tap = tap.clone();
                async move { station_session(&cfg, &stats, &tx, stop_rx, tap).await }
            },
        ));
        Self {
            rx,
            stats,
            stop,
            task,
        }
    }

    /// The next event.
    pub async fn next(&mut self) -> Option<StationEvent> {
        self.rx.recv().await
    }

    /// Asks the driver to stop cleanly; it reports [`StationEvent::Stopped`] and ends.
    pub fn stop(&self) {
        let _ = self.stop.send(true);
    }

    /// Counters so far.
    pub fn stats(&self) -> LinkStats {
        *lock(&self.stats)
    }
}

impl Drop for StationDriver {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn station_session(
    cfg: &StationDriverConfig,
    stats: &Mutex<LinkStats>,
    tx: &mpsc::Sender<StationEvent>,
    stop: watch::Receiver<bool>,
    tap: Option<Tap>,
) -> (Result<(), DriverError>, bool) {
    let mut framer = Framer::new();
    let port = match open_port(&cfg.port, cfg.baud, cfg.hardware_flow_control) {
        Ok(p) => p,
        Err(e) => return (Err(e), false),
    };
    let before = *lock(stats);
    let mut link = Link {
        port,
        framer: &mut framer,
        stats,
        timing: cfg.timing,
        base: before,
        tap,
    };
    let r = station_run(&mut link, cfg, tx, stop).await;
    let connected = lock(stats).connections > before.connections;
    (r, connected)
}

async fn station_stop(link: &mut Link<'_>) -> Result<(), DriverError> {
    link.transact(0xFF, MessageId::GoToConfig, Vec::new())
        .await?;
    link.transact(0xFF, MessageId::DisableMaster, Vec::new())
        .await?;
    Ok(())
}

async fn station_run(
    link: &mut Link<'_>,
    cfg: &StationDriverConfig,
    tx: &mpsc::Sender<StationEvent>,
    mut stop: watch::Receiver<bool>,
) -> Result<(), DriverError> {
    link.transact(0xFF, MessageId::GoToConfig, Vec::new())
        .await?;
    let info = link.device_info().await?;
    if tx.send(StationEvent::Connected(info)).await.is_err() {
        return Ok(());
    }
    // Radio off (resets children), then on on the chosen channel.
    link.transact(0xFF, MessageId::DisableMaster, Vec::new())
        .await?;
    let enable = aw::encode_enable_master(cfg.channel).map_err(|e| DriverError::BadReply {
        request: "EnableMaster",
        error: e.to_string(),
    })?;
    link.transact(0xFF, MessageId::EnableMaster, enable.to_vec())
        .await?;
    // Wait for MTws: poll the Configuration (0x0D), which lists connected MTws in BID order.
    let join_deadline = tokio::time::Instant::now() + cfg.join_timeout;
    let mut mtws: Vec<u32>;
    loop {
        let f = link
            .transact(0xFF, MessageId::ReqConfiguration, Vec::new())
            .await?;
        let c = DeviceConfiguration::decode(&f.payload).map_err(|e| DriverError::BadReply {
            request: "ReqConfiguration",
            error: e.to_string(),
        })?;
        mtws = c.devices.iter().map(|d| d.device_id).collect();
        if mtws.len() >= cfg.mtws || tokio::time::Instant::now() >= join_deadline {
            break;
        }
        if *stop.borrow() {
            station_stop(link).await?;
            let _ = tx.send(StationEvent::Stopped).await;
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let Some(max_rate) = max_update_rate(mtws.len()) else {
        return Err(DriverError::NoMtws(cfg.join_timeout));
    };
    let rate = cfg.update_rate.unwrap_or(max_rate).min(max_rate).max(1);
    if tx.send(StationEvent::MtwsJoined(mtws)).await.is_err() {
        return Ok(());
    }
    // Inferred: the update rate travels as an output configuration of the snapshot.
    let wanted = OutputConfiguration::awinda_snapshot(rate);
    link.transact(0xFF, MessageId::SetOutputConfiguration, wanted.to_bytes())
        .await?;
    link.transact(0xFF, MessageId::GoToMeasurement, Vec::new())
        .await?;
    lock(link.stats).connections += 1;
    if tx
        .send(StationEvent::Measuring { update_rate: rate })
        .await
        .is_err()
    {
        return Ok(());
    }
    loop {
        if *stop.borrow() {
            station_stop(link).await?;
            let _ = tx.send(StationEvent::Stopped).await;
            return Ok(());
        }
        let deadline = tokio::time::Instant::now() + cfg.timing.data_timeout;
        let frame = tokio::select! {
            f = link.next_frame(deadline) => f?,
            changed = stop.changed() => {
                if changed.is_err() {
                    // The handle is gone: nobody to report to.
                    return Ok(());
                }
                continue;
            }
        };
        let Some(f) = frame else {
            return Err(DriverError::Silent(cfg.timing.data_timeout));
        };
        match f.message_id {
            MessageId::MtData2 => {
                let m = match MtData2::decode(&f.payload) {
                    Ok(m) => m,
                    Err(e) => {
                        lock(link.stats).decode_errors += 1;
                        tracing::warn!("xbus: undecodable MTw data ({e}): {}", frame_hex(&f));
                        continue;
                    }
                };
                let rssi = m.find(|i| match i {
                    DataItem::Rssi(r) => Some(*r),
                    _ => None,
                });
                let t_ns = crate::clock::monotonic_ns();
                for item in &m.items {
                    if let DataItem::AwindaSnapshot {
                        snapshot,
                        retransmitted,
                    } = item
                    {
                        lock(link.stats).samples += 1;
                        let d = MtwData {
                            t_ns,
                            bus_id: f.bus_id,
                            snapshot: *snapshot,
                            retransmitted: *retransmitted,
                            rssi,
                        };
                        if tx.send(StationEvent::Data(d)).await.is_err() {
                            return Ok(());
                        }
                    }
                }
            }
            MessageId::MasterIndication => {
                tracing::debug!("xbus: master indication {}", frame_hex(&f));
            }
            MessageId::WakeUp => {
                link.send(&Frame::master(MessageId::WakeUpAck, Vec::new()))
                    .await?;
                return Err(DriverError::DeviceReset);
            }
            MessageId::Error => {
                lock(link.stats).device_errors += 1;
                tracing::warn!("xbus: station error while measuring: {}", frame_hex(&f));
            }
            _ => link.unexpected("measuring", &f),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_rate_limits() {
        assert_eq!(max_update_rate(0), None);
        assert_eq!(max_update_rate(1), Some(120));
        assert_eq!(max_update_rate(5), Some(120));
        assert_eq!(max_update_rate(6), Some(100));
        assert_eq!(max_update_rate(9), Some(100));
        assert_eq!(max_update_rate(10), Some(80));
        assert_eq!(max_update_rate(11), Some(60));
        assert_eq!(max_update_rate(20), Some(60));
        assert_eq!(max_update_rate(21), Some(40));
        assert_eq!(max_update_rate(32), Some(40));
        assert_eq!(max_update_rate(33), None);
    }

    #[test]
    fn mti_output_configuration() {
        let c = MtiDriverConfig::new("/dev/null").output_configuration();
        assert_eq!(c.0.len(), 8);
        assert_eq!(c.0[2].xdi, xdi::QUATERNION);
        assert_eq!(c.0[2].rate, 100);
    }
}
