//! ATI Net F/T over CAN (Net F/T manual §15) through SocketCAN on tokio: the bridge's polling
//! driver and a device emulator. The frames themselves are `protocol::netft::can` (sans-IO).
//!
//! The device answers each one-byte request on the base identifier: short data as two frames
//! on base+5 and base+6 (documented), long data on base+1..=base+4 (inferred, see
//! `docs/protocols/netft.md`). A new request aborts a reply still in progress, so the driver
//! sends one request at a time and waits for its reply or a timeout.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use protocol::netft::can::{CanAssembler, CanFrame, CanMessage, CanRequest, CanSample, ShortData};
use socketcan::tokio::CanSocket;
use socketcan::{EmbeddedFrame, ExtendedId, Id, SocketOptions, StandardId};
use tokio::sync::Mutex;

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
    /// Frames of earlier replies still queued when a new request went out (a reply that came
    /// after its timeout), discarded so that no later sample is read one reply behind.
    pub stale: AtomicU64,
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
    /// Receive time of the reply's last frame, monotonic ns ([`crate::netft::mono_ns`], the
    /// clock of the UDP driver too).
    pub mono_ns: u64,
    /// The raw sample (counts, status, sample number).
    pub sample: CanSample,
}

/// The bridge's side: polls the sensor with short-data (or long-data) requests.
#[derive(Debug)]
pub struct NetftCanDriver {
    socket: CanSocket,
    iface: String,
    base: u32,
    timeout: Duration,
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
        Ok(Self {
            socket: open(iface, base, 6)?,
            iface: iface.to_owned(),
            base,
            timeout,
            stats: Arc::default(),
            tap,
        })
    }

    /// The sensor's base identifier.
    pub fn base(&self) -> u32 {
        self.base
    }

    /// Counters.
    pub fn stats(&self) -> Arc<CanStats> {
        self.stats.clone()
    }

    async fn send(&self, request: CanRequest) -> Result<(), NetftCanError> {
        let ours = CanMessage::Request(request).encode(self.base)?;
        let frame =
            to_socketcan(&ours).ok_or(protocol::netft::NetftError::CanIdOutOfRange(self.base))?;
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
            .map_err(|source| NetftCanError::Io {
                iface: self.iface.clone(),
                source,
            })?;
        self.stats.sent.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// A received frame if it is in the sensor's id range: counted and tapped.
    fn ours(&self, frame: &socketcan::CanFrame) -> Option<CanFrame> {
        let frame = from_socketcan(frame).filter(|f| in_range(self.base, f.id()))?;
        self.stats.received.fetch_add(1, Ordering::Relaxed);
        tap_frame(
            self.tap.as_ref(),
            TapDirection::Rx,
            TapTransport::Can,
            None,
            &can_frame_bytes(&frame),
        );
        Some(frame)
    }

    /// Discards frames still queued from earlier replies: counted as stale (or as malformed
    /// when they do not decode).
    fn discard_queued(&self) {
        while let Ok(frame) = self.socket.try_read_frame() {
            let Some(frame) = self.ours(&frame) else {
                continue;
            };
            if CanMessage::decode(self.base, &frame).is_ok() {
                self.stats.stale.fetch_add(1, Ordering::Relaxed);
            } else {
                self.stats.malformed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Sends `request` and waits for the complete reply. A reply that arrives after its
    /// timeout would otherwise stay queued and be taken for the next one, and every timeout
    /// would leave the samples one more reply behind: queued frames are discarded first.
    pub async fn request(&self, request: CanRequest) -> Result<CanWrench, NetftCanError> {
        self.discard_queued();
        self.send(request).await?;
        let deadline = tokio::time::Instant::now() + self.timeout;
        let mut assembler = CanAssembler::new();
        loop {
            let read = tokio::time::timeout_at(deadline, self.socket.read_frame()).await;
            let frame = match read {
                Err(_) => {
                    self.stats.timeouts.fetch_add(1, Ordering::Relaxed);
                    return Err(NetftCanError::Timeout {
                        base: self.base,
                        timeout: self.timeout,
                    });
                }
                Ok(Err(source)) => {
                    return Err(NetftCanError::Io {
                        iface: self.iface.clone(),
                        source,
                    });
                }
                Ok(Ok(frame)) => frame,
            };
            let Some(frame) = self.ours(&frame) else {
                continue;
            };
            let message = match CanMessage::decode(self.base, &frame) {
                Ok(m) => m,
                Err(e) => {
                    self.stats.malformed.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(id = frame.id(), data = ?frame.data(), "malformed Net F/T CAN frame: {e}");
                    continue;
                }
            };
            if let Some(sample) = assembler.push(&message) {
                return Ok(CanWrench {
                    mono_ns: crate::netft::mono_ns(),
                    sample,
                });
            }
        }
    }

    /// Reads one short-data sample (16-bit counts).
    pub async fn read_short(&self) -> Result<CanWrench, NetftCanError> {
        self.request(CanRequest::ShortData).await
    }

    /// Biases (tares) the sensor. The device sends no reply.
    pub async fn bias(&self) -> Result<(), NetftCanError> {
        self.send(CanRequest::Bias).await
    }

    /// Inferred opcode: clears the threshold latch. The device sends no reply.
    pub async fn clear_latch(&self) -> Result<(), NetftCanError> {
        self.send(CanRequest::ClearLatch).await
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

/// The device's side: answers requests on `base` like the Net F/T's CAN interface.
#[derive(Debug)]
pub struct NetftCanEmulator {
    socket: CanSocket,
    iface: String,
    base: u32,
    stats: Arc<CanStats>,
    scale_factors: [u16; 6],
}

impl NetftCanEmulator {
    /// Opens `iface` and answers for base identifier `base`; short data carries the 32-bit
    /// counts unscaled (scale factors 1) until [`Self::with_scale_factors`].
    pub fn open(iface: &str, base: u32) -> Result<Self, NetftCanError> {
        let socket = open(iface, base, 0)?;
        Ok(Self {
            socket,
            iface: iface.to_owned(),
            base,
            stats: Arc::default(),
            scale_factors: [1; 6],
        })
    }

    /// Short data becomes counts / scale factor, as READFT's 16-bit counts (the calibration's
    /// `scale_factors`; applying them to CAN short data too is **inferred**).
    pub fn with_scale_factors(mut self, scale_factors: [u16; 6]) -> Self {
        self.scale_factors = scale_factors;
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
            base: self.base,
            stats: self.stats(),
            task: tokio::spawn(self.serve(source)),
        }
    }

    /// Serves requests until the socket fails; bias subtracts the counts at that moment.
    pub async fn serve(self, source: Arc<Mutex<dyn CanWrenchSource>>) -> Result<(), NetftCanError> {
        let mut bias = [0i32; 6];
        let mut sample: u32 = 0;
        loop {
            let frame = self
                .socket
                .read_frame()
                .await
                .map_err(|source| NetftCanError::Io {
                    iface: self.iface.clone(),
                    source,
                })?;
            let Some(frame) = from_socketcan(&frame) else {
                continue;
            };
            if frame.id() != self.base {
                continue;
            }
            self.stats.received.fetch_add(1, Ordering::Relaxed);
            let request = match CanMessage::decode(self.base, &frame) {
                Ok(CanMessage::Request(r)) => r,
                Ok(_) | Err(_) => {
                    self.stats.malformed.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
            };
            let raw = source.lock().await.counts();
            let counts: [i32; 6] = std::array::from_fn(|i| raw[i].wrapping_sub(bias[i]));
            let replies: Vec<CanMessage> = match request {
                CanRequest::Bias => {
                    bias = raw;
                    continue;
                }
                CanRequest::ClearLatch => continue,
                CanRequest::ShortData => {
                    sample = sample.wrapping_add(1);
                    let short = ShortData {
                        counts: protocol::netft::scaling::counts16(&counts, &self.scale_factors),
                        status: 0,
                        sample: sample as u16,
                    };
                    short.to_messages().to_vec()
                }
                CanRequest::LongData => {
                    sample = sample.wrapping_add(1);
                    long_replies(counts, 0, sample)
                }
            };
            for reply in replies {
                let frame = reply.encode(self.base)?;
                let Some(frame) = to_socketcan(&frame) else {
                    continue;
                };
                self.socket
                    .write_frame(frame)
                    .await
                    .map_err(|source| NetftCanError::Io {
                        iface: self.iface.clone(),
                        source,
                    })?;
                self.stats.sent.fetch_add(1, Ordering::Relaxed);
            }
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

/// Inferred layout: base+1 (Fx, Tx), base+2 (Fy, Ty), base+3 (Fz, Tz), base+4 (status, sample).
fn long_replies(c: [i32; 6], status: u32, sample: u32) -> Vec<CanMessage> {
    use protocol::netft::can::LongReply;
    vec![
        CanMessage::Long(LongReply {
            index: 0,
            first: c[0],
            second: c[3],
        }),
        CanMessage::Long(LongReply {
            index: 1,
            first: c[1],
            second: c[4],
        }),
        CanMessage::Long(LongReply {
            index: 2,
            first: c[2],
            second: c[5],
        }),
        CanMessage::Long(LongReply {
            index: 3,
            first: status as i32,
            second: sample as i32,
        }),
    ]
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
