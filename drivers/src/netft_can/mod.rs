//! ATI Net F/T over CAN (Net F/T manual §15) through SocketCAN on tokio: the bridge's polling
//! driver and a device emulator. The frames themselves are `protocol::netft::can` (sans-IO).
//!
//! The device answers each one-byte request on the base identifier: short data as two frames
//! on base+5 and base+6 (documented), long data on base+1..=base+4 (inferred, see
//! `docs/protocols/netft.md`). A new request aborts a reply still in progress, so the driver
//! keeps one request on the bus at a time ([`session`]).
//!
//! Both are thin shells over sans-IO state machines that the lock-step tests drive too: the
//! driver over [`session::NetftCanSession`] (which request a reply answers, timeouts, late
//! replies, the horizon), the emulator over [`core::NetftCanCore`] (in-order answers, bias, a
//! configurable per-request answer delay).

pub mod core;
pub mod session;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use protocol::netft::can::{CanFrame, CanRequest, CanSample};
use socketcan::tokio::CanSocket;
use socketcan::{EmbeddedFrame, ExtendedId, Id, SocketOptions, StandardId};
use tokio::sync::Mutex;

use self::core::{AnswerDelay, NetftCanCore};
use self::session::{CanEvent, CanSessionStats, NetftCanSession};

use crate::tap::{TapDirection, TapTransport, WireTap, tap_frame};

/// Errors of the CAN driver and emulator.
#[derive(Debug, thiserror::Error)]
pub enum NetftCanError {
    /// The SocketCAN interface could not be opened or used.
    #[error("CAN interface {iface}: {source}")]
    Io {
        /// Interface name.
        iface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// No complete reply arrived in time.
    #[error("no reply from the Net F/T on CAN base id {base:#x} within {timeout:?}")]
    Timeout {
        /// Base identifier.
        base: u32,
        /// The timeout.
        timeout: Duration,
    },
    /// A frame could not be built.
    #[error("CAN frame: {0}")]
    Frame(#[from] protocol::netft::NetftError),
}

/// Counters of a CAN endpoint.
#[derive(Debug, Default)]
pub struct CanStats {
    /// Frames sent.
    pub sent: AtomicU64,
    /// Frames received that belonged to this sensor.
    pub received: AtomicU64,
    /// Frames in the sensor's id range that did not decode (counted, skipped).
    pub malformed: AtomicU64,
    /// Requests that timed out.
    pub timeouts: AtomicU64,
    /// Frames of late replies (after their request's timeout; still that request's sample,
    /// [`session`]).
    pub late: AtomicU64,
    /// Requests given up past the horizon ([`session`]).
    pub expired: AtomicU64,
    /// Requests held back until the one before was answered or given up ([`session`]).
    pub held: AtomicU64,
    /// Replies the device abandoned half way.
    pub incomplete: AtomicU64,
    /// The driver's session counters, all of them ([`Self::session`]).
    session: std::sync::Mutex<CanSessionStats>,
}

impl CanStats {
    /// A copy of the driver's session counters (largest gap between samples, hold times,
    /// ...); all zero for an emulator.
    pub fn session(&self) -> CanSessionStats {
        *self.session.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn mirror_session(&self, s: &CanSessionStats) {
        *self.session.lock().unwrap_or_else(|e| e.into_inner()) = *s;
        self.sent.store(s.sent, Ordering::Relaxed);
        self.received.store(s.received, Ordering::Relaxed);
        self.malformed.store(s.malformed, Ordering::Relaxed);
        self.timeouts.store(s.timeouts, Ordering::Relaxed);
        self.late.store(s.late, Ordering::Relaxed);
        self.expired.store(s.expired, Ordering::Relaxed);
        self.held.store(s.held, Ordering::Relaxed);
        self.incomplete.store(s.incomplete, Ordering::Relaxed);
    }

    fn mirror_core(&self, s: &self::core::CanCoreStats) {
        self.sent.store(s.sent, Ordering::Relaxed);
        self.received.store(s.received, Ordering::Relaxed);
        self.malformed.store(s.malformed, Ordering::Relaxed);
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    let id: Id = if frame.id() <= 0x7FF {
        Id::Standard(StandardId::new(frame.id() as u16)?)
    } else {
        Id::Extended(ExtendedId::new(frame.id())?)
    };
    socketcan::CanFrame::new(id, frame.data())
}

fn from_socketcan(frame: &socketcan::CanFrame) -> Option<CanFrame> {
    if !matches!(frame, socketcan::CanFrame::Data(_)) {
        return None;
    }
    let id = match frame.id() {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    };
    CanFrame::new(id, frame.data()).ok()
}

/// A frame as Linux's 16-byte `struct can_frame`, the layout candump and Wireshark read: the id
/// (bit 31 set for a 29-bit id) as u32 little-endian, the length, three zero bytes, eight data
/// bytes. This is what the wire tap records.
pub fn can_frame_bytes(frame: &CanFrame) -> [u8; 16] {
    const CAN_EFF_FLAG: u32 = 0x8000_0000;
    let id = if frame.id() <= 0x7FF {
        frame.id()
    } else {
        frame.id() | CAN_EFF_FLAG
    };
    let mut b = [0u8; 16];
    b[0..4].copy_from_slice(&id.to_le_bytes());
    b[4] = frame.data().len() as u8;
    b[8..8 + frame.data().len()].copy_from_slice(frame.data());
    b
}

/// The frame in a [`can_frame_bytes`] layout; `None` for a length above 8.
pub fn can_frame_from_bytes(bytes: &[u8; 16]) -> Option<CanFrame> {
    let mut id = [0u8; 4];
    id.copy_from_slice(&bytes[0..4]);
    let id = u32::from_le_bytes(id) & 0x1FFF_FFFF;
    let len = usize::from(bytes[4]);
    CanFrame::new(id, bytes.get(8..8 + len)?).ok()
}

/// Opens `iface` receiving only identifiers `base..=base + last_offset`.
fn open(iface: &str, base: u32, last_offset: u32) -> Result<CanSocket, NetftCanError> {
    let io = |source| NetftCanError::Io {
        iface: iface.to_owned(),
        source,
    };
    let socket = CanSocket::open(iface).map_err(io)?;
    let filters: Vec<socketcan::CanFilter> = (0..=last_offset)
        .map(|o| socketcan::CanFilter::new(base + o, 0x1FFF_FFFF))
        .collect();
    socket.set_filters(&filters).map_err(io)?;
    drain(&socket);
    Ok(socket)
}

/// Discards frames queued before the filter took effect (the socket accepts everything between
/// `open` and `set_filters`).
fn drain(socket: &CanSocket) {
    while socket.try_read_frame().is_ok() {}
}

/// True when `id` is one of the seven identifiers of the sensor at `base`.
fn in_range(base: u32, id: u32) -> bool {
    id.checked_sub(base).is_some_and(|offset| offset <= 6)
}

/// A force/torque sample read over CAN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanWrench {
    /// The driver's number of the request it answers (from 1).
    pub request: u64,
    /// When that request was sent, monotonic ns ([`crate::netft::mono_ns`], the clock of the
    /// UDP driver too): the device copies its data at the request, so the data are no older.
    /// Count the sample's age from here.
    pub requested_ns: u64,
    /// Receive time of the reply's last frame (same clock).
    pub mono_ns: u64,
    /// The reply came after the reply timeout.
    pub late: bool,
    /// The raw sample (counts, status, sample number).
    pub sample: CanSample,
}

/// The bridge's side: polls the sensor with short-data (or long-data) requests, a shell over
/// [`NetftCanSession`].
#[derive(Debug)]
pub struct NetftCanDriver {
    socket: CanSocket,
    iface: String,
    base: u32,
    timeout: Duration,
    session: std::sync::Mutex<NetftCanSession>,
    stats: Arc<CanStats>,
    tap: Option<WireTap>,
}

impl NetftCanDriver {
    /// Opens `iface` for the sensor whose DIP switches set base identifier `base`.
    pub fn open(iface: &str, base: u32, timeout: Duration) -> Result<Self, NetftCanError> {
        Self::open_with_tap(iface, base, timeout, None)
    }

    /// [`Self::open`], recording every request sent and every frame received in the sensor's
    /// id range on `tap` (as [`can_frame_bytes`]).
    pub fn open_with_tap(
        iface: &str,
        base: u32,
        timeout: Duration,
        tap: Option<WireTap>,
    ) -> Result<Self, NetftCanError> {
        let timeout_ns = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
        Ok(Self {
            socket: open(iface, base, 6)?,
            iface: iface.to_owned(),
            base,
            timeout,
            session: std::sync::Mutex::new(NetftCanSession::new(
                base,
                timeout_ns,
                crate::netft::mono_ns(),
            )),
            stats: Arc::default(),
            tap,
        })
    }

    /// Sets the horizon: a request unanswered for longer is taken as lost (default
    /// [`session::DEFAULT_HORIZON_TIMEOUTS`] timeouts; see [`session`]).
    pub fn with_horizon(self, horizon: Duration) -> Self {
        let timeout_ns = u64::try_from(self.timeout.as_nanos()).unwrap_or(u64::MAX);
        let horizon_ns = u64::try_from(horizon.as_nanos()).unwrap_or(u64::MAX);
        let session = NetftCanSession::with_horizon(
            self.base,
            timeout_ns,
            horizon_ns,
            crate::netft::mono_ns(),
        );
        Self {
            session: std::sync::Mutex::new(session),
            ..self
        }
    }

    /// The sensor's base identifier.
    pub fn base(&self) -> u32 {
        self.base
    }

    /// Counters.
    pub fn stats(&self) -> Arc<CanStats> {
        self.stats.clone()
    }

    /// The session's counters (a copy).
    pub fn session_stats(&self) -> CanSessionStats {
        self.session().stats()
    }

    fn session(&self) -> std::sync::MutexGuard<'_, NetftCanSession> {
        self.session.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn io(&self, source: std::io::Error) -> NetftCanError {
        NetftCanError::Io {
            iface: self.iface.clone(),
            source,
        }
    }

    /// Sends what the session has queued.
    async fn flush(&self) -> Result<(), NetftCanError> {
        loop {
            let next = self.session().poll_transmit();
            let Some(ours) = next else {
                return Ok(());
            };
            let frame = to_socketcan(&ours)
                .ok_or(protocol::netft::NetftError::CanIdOutOfRange(self.base))?;
            tap_frame(
                self.tap.as_ref(),
                TapDirection::Tx,
                TapTransport::Can,
                None,
                &can_frame_bytes(&ours),
            );
            self.socket
                .write_frame(frame)
                .await
                .map_err(|e| self.io(e))?;
        }
    }

    /// A received frame if it is in the sensor's id range: tapped.
    fn ours(&self, frame: &socketcan::CanFrame) -> Option<CanFrame> {
        let frame = from_socketcan(frame).filter(|f| in_range(self.base, f.id()))?;
        tap_frame(
            self.tap.as_ref(),
            TapDirection::Rx,
            TapTransport::Can,
            None,
            &can_frame_bytes(&frame),
        );
        Some(frame)
    }

    fn timeout_error(&self) -> NetftCanError {
        NetftCanError::Timeout {
            base: self.base,
            timeout: self.timeout,
        }
    }

    /// Asks for `request` and returns the next sample: the reply to this request, or a late
    /// reply to an earlier one (which the session attributes to its own request and stamps
    /// with that request's send time, [`CanWrench::requested_ns`]), the newest if several came
    /// at once. While an earlier request is unanswered this one is held back (one request on
    /// the bus at a time); while a request is still within its timeout the call waits for it
    /// instead of sending another ([`session`]). [`NetftCanError::Timeout`] when the request
    /// got nothing within the reply timeout. Bias and clear-latch have no reply: they are sent
    /// and answered with [`NetftCanError::Timeout`].
    pub async fn request(&self, request: CanRequest) -> Result<CanWrench, NetftCanError> {
        let number = self.session().request(crate::netft::mono_ns(), request);
        let result = self.wait(number).await;
        self.stats.mirror_session(&self.session().stats());
        result
    }

    /// Takes the session's events: the newest sample, and whether request `number` timed out.
    fn take_events(&self, number: u64, newest: &mut Option<CanWrench>) -> bool {
        let mut s = self.session();
        let mut timed_out = false;
        while let Some(event) = s.poll_event() {
            match event {
                CanEvent::Sample {
                    request,
                    requested_ns,
                    mono_ns,
                    late,
                    sample,
                } => {
                    *newest = Some(CanWrench {
                        request,
                        requested_ns,
                        mono_ns,
                        late,
                        sample,
                    });
                }
                CanEvent::Timeout { request } => timed_out |= request == number,
            }
        }
        timed_out
    }

    async fn wait(&self, number: Option<u64>) -> Result<CanWrench, NetftCanError> {
        self.flush().await?;
        let Some(number) = number else {
            return Err(self.timeout_error());
        };
        let mut newest = None;
        loop {
            let timed_out = self.take_events(number, &mut newest);
            if newest.is_some() {
                // Frames already queued may hold a newer reply: read them first.
                while let Ok(frame) = self.socket.try_read_frame() {
                    if let Some(frame) = self.ours(&frame) {
                        self.session().handle_frame(crate::netft::mono_ns(), &frame);
                    }
                }
                self.take_events(number, &mut newest);
                // Then a request held back behind the answered one goes out.
                self.session().handle_timeout(crate::netft::mono_ns());
            }
            self.flush().await?;
            if let Some(w) = newest {
                return Ok(w);
            }
            if timed_out {
                return Err(self.timeout_error());
            }
            let deadline = self.session().poll_timeout();
            let wait = deadline.map_or(self.timeout, |d| {
                Duration::from_nanos(d.saturating_sub(crate::netft::mono_ns()))
            });
            let read = tokio::time::timeout(wait, self.socket.read_frame()).await;
            match read {
                Err(_) => self.session().handle_timeout(crate::netft::mono_ns()),
                Ok(Err(source)) => return Err(self.io(source)),
                Ok(Ok(frame)) => {
                    if let Some(frame) = self.ours(&frame) {
                        self.session().handle_frame(crate::netft::mono_ns(), &frame);
                    }
                }
            }
            self.stats.mirror_session(&self.session().stats());
        }
    }

    /// Reads one short-data sample (16-bit counts).
    pub async fn read_short(&self) -> Result<CanWrench, NetftCanError> {
        self.request(CanRequest::ShortData).await
    }

    /// Biases (tares) the sensor. The device sends no reply.
    pub async fn bias(&self) -> Result<(), NetftCanError> {
        self.send_only(CanRequest::Bias).await
    }

    /// Inferred opcode: clears the threshold latch. The device sends no reply.
    pub async fn clear_latch(&self) -> Result<(), NetftCanError> {
        self.send_only(CanRequest::ClearLatch).await
    }

    async fn send_only(&self, request: CanRequest) -> Result<(), NetftCanError> {
        self.session().request(crate::netft::mono_ns(), request);
        let result = self.flush().await;
        self.stats.mirror_session(&self.session().stats());
        result
    }
}

/// Where the emulator's forces come from: counts at the time of a request.
pub trait CanWrenchSource: Send {
    /// The current Fx, Fy, Fz, Tx, Ty, Tz in 32-bit counts.
    fn counts(&mut self) -> [i32; 6];
}

impl<F: FnMut() -> [i32; 6] + Send> CanWrenchSource for F {
    fn counts(&mut self) -> [i32; 6] {
        self()
    }
}

/// The device's side: answers requests on `base` like the Net F/T's CAN interface, a shell
/// over [`NetftCanCore`].
#[derive(Debug)]
pub struct NetftCanEmulator {
    socket: CanSocket,
    iface: String,
    stats: Arc<CanStats>,
    core: NetftCanCore,
}

impl NetftCanEmulator {
    /// Opens `iface` and answers for base identifier `base`; short data carries the 32-bit
    /// counts unscaled (scale factors 1) until [`Self::with_scale_factors`].
    pub fn open(iface: &str, base: u32) -> Result<Self, NetftCanError> {
        let socket = open(iface, base, 0)?;
        Ok(Self {
            socket,
            iface: iface.to_owned(),
            stats: Arc::default(),
            core: NetftCanCore::new(base),
        })
    }

    /// Short data becomes counts / scale factor, as READFT's 16-bit counts (the calibration's
    /// `scale_factors`; applying them to CAN short data too is **inferred**).
    pub fn with_scale_factors(mut self, scale_factors: [u16; 6]) -> Self {
        self.core.set_scale_factors(scale_factors);
        self
    }

    /// Data request `n` (from 1) is answered `delay(n)` ns after the device gets to it, or
    /// never for `None` ([`core`]); requests are answered in order.
    pub fn with_answer_delay(mut self, delay: AnswerDelay) -> Self {
        self.core.set_answer_delay(delay);
        self
    }

    /// Counters.
    pub fn stats(&self) -> Arc<CanStats> {
        self.stats.clone()
    }

    /// Serves requests on a tokio task (call inside a runtime) until the handle is shut down
    /// or dropped.
    pub fn start(self, source: Arc<Mutex<dyn CanWrenchSource>>) -> RunningNetftCanEmulator {
        RunningNetftCanEmulator {
            interface: self.iface.clone(),
            base: self.core.base(),
            stats: self.stats(),
            task: tokio::spawn(self.serve(source)),
        }
    }

    /// Serves requests until the socket fails; bias subtracts the counts at that moment.
    pub async fn serve(
        mut self,
        source: Arc<Mutex<dyn CanWrenchSource>>,
    ) -> Result<(), NetftCanError> {
        let io = |iface: &str, source| NetftCanError::Io {
            iface: iface.to_owned(),
            source,
        };
        loop {
            let read = match self.core.poll_timeout() {
                None => Ok(self.socket.read_frame().await),
                Some(due) => {
                    let wait = Duration::from_nanos(due.saturating_sub(crate::netft::mono_ns()));
                    tokio::time::timeout(wait, self.socket.read_frame()).await
                }
            };
            match read {
                Err(_) => {}
                Ok(Err(source)) => return Err(io(&self.iface, source)),
                Ok(Ok(frame)) => {
                    if let Some(frame) = from_socketcan(&frame)
                        && frame.id() == self.core.base()
                    {
                        let mut source = source.lock().await;
                        self.core
                            .handle_frame(crate::netft::mono_ns(), &frame, &mut *source);
                    }
                }
            }
            while let Some(reply) = self.core.poll_transmit(crate::netft::mono_ns()) {
                let Some(frame) = to_socketcan(&reply) else {
                    continue;
                };
                self.socket
                    .write_frame(frame)
                    .await
                    .map_err(|e| io(&self.iface, e))?;
            }
            self.stats.mirror_core(&self.core.stats());
        }
    }
}

/// A [`NetftCanEmulator`] serving on its task ([`NetftCanEmulator::start`]).
#[derive(Debug)]
pub struct RunningNetftCanEmulator {
    interface: String,
    base: u32,
    stats: Arc<CanStats>,
    task: tokio::task::JoinHandle<Result<(), NetftCanError>>,
}

impl RunningNetftCanEmulator {
    /// The interface it answers on.
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// The base identifier it answers for.
    pub fn base(&self) -> u32 {
        self.base
    }

    /// Counters (requests received, frames sent, malformed).
    pub fn stats(&self) -> Arc<CanStats> {
        self.stats.clone()
    }

    /// Stops answering: the sensor goes silent on the bus.
    pub fn shutdown(&self) {
        self.task.abort();
    }
}

impl Drop for RunningNetftCanEmulator {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tapped_frames_use_the_linux_can_frame_layout() {
        let short = CanFrame::new(0x105, &[0x64, 0, 0x38, 0xff, 0x2c, 1, 0x70, 0xfe]).unwrap();
        assert_eq!(
            can_frame_bytes(&short),
            [
                0x05, 0x01, 0, 0, 8, 0, 0, 0, 0x64, 0, 0x38, 0xff, 0x2c, 1, 0x70, 0xfe
            ]
        );
        let extended = CanFrame::new(0x1234_5678, &[0x02]).unwrap();
        assert_eq!(
            can_frame_bytes(&extended),
            [0x78, 0x56, 0x34, 0x92, 1, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0]
        );
    }

    #[test]
    fn only_the_seven_ids_of_the_sensor_are_in_range() {
        assert!(in_range(0x100, 0x100) && in_range(0x100, 0x106));
        assert!(!in_range(0x100, 0x0FF) && !in_range(0x100, 0x107));
    }
}
