//! Recordings of an Xbus session: MT Manager / XDA `.mtb` files (the device-to-host byte
//! stream, with XDA's 0x98 log blocks) and raw dumps. [`RecordingReader`] frames a file at
//! the log-file limits (`protocol::xbus::FrameSource::LogFile`) with each frame's byte
//! offset; [`MtwReorder`] puts Awinda snapshots back into frame order so that
//! retransmissions fill their gaps as if they had arrived live; [`synthesize_station`] and
//! [`synthesize_mti`] write recordings from the project's own emulators (sans-IO, no pty).
//!
//! Inferred: what XDA's log blocks contain (they are kept whole and never interpreted), and
//! that a recording holds nothing but frames (the two public recordings analysed had 0 bytes
//! between frames).

use std::collections::{BTreeMap, VecDeque};
use std::io::Read;

use protocol::xbus::mtdata2::xdi;
use protocol::xbus::{
    AwindaSnapshot, DataItem, Frame, FrameSource, Framer, FramerStats, LOG_BLOCK_MID, MessageId,
    MtData2, OutputConfiguration,
};

use super::driver::MtwData;
use super::emulator::{MtiDevice, MtiEmulatorConfig};
use super::motion::OrientationSource;
use super::station_emulator::{StationDevice, StationEmulatorConfig};

/// One frame of a recording and where it starts in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedFrame {
    /// Byte offset of the frame's preamble.
    pub offset: u64,
    /// The frame.
    pub frame: Frame,
}

/// Reads frames from a recording, a bounded chunk at a time (memory stays below the
/// framer's 131 kB bound plus one read buffer, whatever the file size).
pub struct RecordingReader<R> {
    inner: R,
    framer: Framer,
    buf: Vec<u8>,
    eof: bool,
}

impl<R: Read> std::fmt::Debug for RecordingReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingReader")
            .field("stats", &self.framer.stats())
            .field("eof", &self.eof)
            .finish()
    }
}

impl<R: Read> RecordingReader<R> {
    /// A reader of `inner` at the log-file framing limits.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            framer: Framer::for_source(FrameSource::LogFile),
            buf: vec![0u8; 64 * 1024],
            eof: false,
        }
    }

    /// The next frame, `None` at the end of the file. I/O errors are returned as they are;
    /// malformed bytes never are: they are skipped and counted in [`Self::stats`].
    pub fn next_frame(&mut self) -> std::io::Result<Option<RecordedFrame>> {
        loop {
            if let Some(frame) = self.framer.pop() {
                let end = self.framer.position();
                let offset = end.saturating_sub(frame.encoded_len() as u64);
                return Ok(Some(RecordedFrame { offset, frame }));
            }
            if self.eof {
                return Ok(None);
            }
            let room = self
                .framer
                .capacity()
                .saturating_sub(self.framer.buffered())
                .min(self.buf.len());
            let n = match self
                .inner
                .read(self.buf.get_mut(..room.max(1)).unwrap_or_default())
            {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if n == 0 {
                self.eof = true;
                self.framer.end_of_input();
                continue;
            }
            let mut data = self.buf.get(..n).unwrap_or_default();
            while !data.is_empty() {
                let took = self.framer.push(data);
                data = data.get(took..).unwrap_or_default();
                if took == 0 {
                    // Cannot happen after pop() returned None (one largest frame always
                    // fits); drop the buffer rather than spin.
                    self.framer.clear();
                }
            }
        }
    }

    /// Framing counters so far (frames, log blocks, bad checksums, skipped bytes, …).
    pub fn stats(&self) -> FramerStats {
        self.framer.stats()
    }

    /// Bytes read from the file so far.
    pub fn bytes_read(&self) -> u64 {
        self.framer.stats().bytes_in
    }
}

/// What the recording says about an Awinda session: the update rate from the station's
/// output-configuration echo `C1 [C8 10 00 rr]` (the form seen in real recordings).
pub fn awinda_update_rate(frame: &Frame) -> Option<u16> {
    if frame.message_id != MessageId::SetOutputConfigurationAck {
        return None;
    }
    let c = OutputConfiguration::decode(&frame.payload).ok()?;
    c.0.iter()
        .find(|s| s.xdi & !xdi::RETRANSMISSION_FLAG == xdi::AWINDA_SNAPSHOT)
        .map(|s| s.rate)
}

/// The per-MTw data of one MTData2 frame from an Awinda master (BID = MTw position).
pub fn mtw_data(frame: &Frame, m: &MtData2, t_ns: u64) -> Vec<MtwData> {
    let rssi = m.find(|i| match i {
        DataItem::Rssi(r) => Some(*r),
        _ => None,
    });
    m.items
        .iter()
        .filter_map(|i| match i {
            DataItem::AwindaSnapshot {
                snapshot,
                retransmitted,
            } => Some(MtwData {
                t_ns,
                bus_id: frame.bus_id,
                snapshot: *snapshot,
                retransmitted: *retransmitted,
                rssi,
            }),
            _ => None,
        })
        .collect()
}

/// Reorder counters of one MTw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ReorderStats {
    /// Live snapshots.
    pub live: u64,
    /// Retransmitted snapshots.
    pub retransmissions: u64,
    /// Retransmissions that filled a frame the live stream missed.
    pub recovered: u64,
    /// Snapshots of a frame already held (duplicates).
    pub duplicates: u64,
    /// Snapshots older than what was already released (beyond the window).
    pub late: u64,
    /// Frames missing in the released sequence (never received).
    pub missing: u64,
    /// Snapshots released in frame order.
    pub released: u64,
}

#[derive(Debug, Default)]
struct MtwQueue {
    /// (raw frame number, extended frame number) of the newest snapshot.
    newest: Option<(u32, i64)>,
    /// Extended frame of the last released snapshot.
    released: Option<i64>,
    held: BTreeMap<i64, MtwData>,
    stats: ReorderStats,
}

/// Puts each MTw's snapshots (live and retransmitted) back into frame order, holding at
/// most `window` frames per MTw; released snapshots are marked live, so the Awinda pipeline
/// sees one gap-free stream wherever a retransmission recovered the frame.
#[derive(Debug)]
pub struct MtwReorder {
    window: i64,
    queues: BTreeMap<u32, MtwQueue>,
}

impl MtwReorder {
    /// Retransmissions were seen up to 306 frames late (about 3 s at 100 Hz); `window`
    /// frames of 512 cover that with margin.
    pub const DEFAULT_WINDOW: i64 = 512;

    /// A reorder buffer of `window` frames per MTw.
    pub fn new(window: i64) -> Self {
        Self {
            window: window.max(1),
            queues: BTreeMap::new(),
        }
    }

    /// Takes one snapshot; returns those now due, in frame order, marked live.
    pub fn push(&mut self, d: MtwData) -> Vec<MtwData> {
        let window = self.window;
        let q = self.queues.entry(d.snapshot.device_id).or_default();
        let raw = d.snapshot.frame_number;
        let ext = match q.newest {
            None => i64::from(raw),
            Some((last_raw, last_ext)) => last_ext + i64::from(raw.wrapping_sub(last_raw) as i32),
        };
        if d.retransmitted {
            q.stats.retransmissions += 1;
        } else {
            q.stats.live += 1;
        }
        if q.released.is_some_and(|r| ext <= r) {
            q.stats.late += 1;
            return Vec::new();
        }
        if q.held.contains_key(&ext) {
            q.stats.duplicates += 1;
            return Vec::new();
        }
        if d.retransmitted {
            q.stats.recovered += 1;
        }
        if q.newest.is_none_or(|(_, e)| ext > e) {
            q.newest = Some((raw, ext));
        }
        q.held.insert(
            ext,
            MtwData {
                retransmitted: false,
                ..d
            },
        );
        let Some((_, newest)) = q.newest else {
            return Vec::new();
        };
        let mut out = Vec::new();
        while let Some((&k, _)) = q.held.first_key_value() {
            if k > newest - window {
                break;
            }
            if let Some(v) = q.held.remove(&k) {
                Self::release(q, k, v, &mut out);
            }
        }
        out
    }

    fn release(q: &mut MtwQueue, k: i64, v: MtwData, out: &mut Vec<MtwData>) {
        if let Some(r) = q.released {
            q.stats.missing += (k - r - 1).max(0) as u64;
        }
        q.released = Some(k);
        q.stats.released += 1;
        out.push(v);
    }

    /// Releases everything still held (end of the recording), in frame order per MTw.
    pub fn flush(&mut self) -> Vec<MtwData> {
        let mut out = Vec::new();
        for q in self.queues.values_mut() {
            while let Some((k, v)) = q.held.pop_first() {
                Self::release(q, k, v, &mut out);
            }
        }
        out
    }

    /// Counters per MTw device id.
    pub fn stats(&self) -> BTreeMap<u32, ReorderStats> {
        self.queues.iter().map(|(k, q)| (*k, q.stats)).collect()
    }
}

/// A log block as XDA writes them (15 410 bytes seen); its content is opaque, so the
/// synthetic one holds a counter pattern and, on purpose, a valid-looking frame, which a
/// reader must never accept as a frame of its own.
pub fn synthetic_log_block(index: u32) -> Frame {
    let mut payload: Vec<u8> = (0..15_410u32)
        .map(|i| (i.wrapping_mul(37).wrapping_add(index) % 251) as u8)
        .collect();
    if let Ok(inner) = Frame::master(MessageId::GoToConfig, Vec::new()).to_bytes()
        && let Some(dst) = payload.get_mut(1000..1000 + inner.len())
    {
        dst.copy_from_slice(&inner);
    }
    Frame::new(0xFF, LOG_BLOCK_MID, payload)
}

/// A synthesised recording: the file bytes and the frames they hold, in order.
#[derive(Debug, Clone, Default)]
pub struct Synthesized {
    /// The recording's bytes.
    pub bytes: Vec<u8>,
    /// Every frame written (log blocks included), in order.
    pub frames: Vec<Frame>,
}

impl Synthesized {
    fn push(&mut self, f: Frame) {
        if let Ok(b) = f.to_bytes() {
            self.bytes.extend_from_slice(&b);
            self.frames.push(f);
        }
    }
}

/// Records a station emulator session offline: the station's replies to GoToConfig,
/// EnableMaster (channel 19), the configuration once the MTws joined, the update-rate echo
/// and GoToMeasurement, then `frames` update periods of per-MTw data (with the radio's
/// losses and retransmissions), and a log block every `block_every` periods (0: none).
pub fn synthesize_station(
    cfg: StationEmulatorConfig,
    sources: Vec<Box<dyn OrientationSource>>,
    rate: u16,
    frames: u32,
    block_every: u32,
) -> Synthesized {
    let n = cfg.mtw_ids.len();
    let (d0, d1) = cfg.join_delay;
    let mut dev = StationDevice::new(cfg, sources);
    let mut out = Synthesized::default();
    let send = |dev: &mut StationDevice, out: &mut Synthesized, id: MessageId, p: Vec<u8>| {
        for r in dev.handle(&Frame::master(id, p)) {
            out.push(r);
        }
    };
    send(&mut dev, &mut out, MessageId::GoToConfig, Vec::new());
    send(&mut dev, &mut out, MessageId::EnableMaster, vec![0, 19]);
    dev.set_time(d0 + d1 * n as f64 + 0.01);
    send(&mut dev, &mut out, MessageId::ReqConfiguration, Vec::new());
    let wanted = OutputConfiguration::awinda_snapshot(rate);
    send(
        &mut dev,
        &mut out,
        MessageId::SetOutputConfiguration,
        wanted.to_bytes(),
    );
    send(&mut dev, &mut out, MessageId::GoToMeasurement, Vec::new());
    let mut blocks = 0;
    for k in 0..frames {
        for f in dev.next_frame() {
            out.push(f);
        }
        if block_every > 0 && (k + 1) % block_every == 0 {
            out.push(synthetic_log_block(blocks));
            blocks += 1;
        }
    }
    out
}

/// Records an MTi emulator session offline: replies to GoToConfig, the output
/// configuration `outputs` (its echo, or the device's Error) and GoToMeasurement, then
/// `packets` MTData2 packets, and a log block every `block_every` packets (0: none).
pub fn synthesize_mti(
    cfg: MtiEmulatorConfig,
    source: Box<dyn OrientationSource>,
    outputs: &OutputConfiguration,
    packets: u32,
    block_every: u32,
) -> Synthesized {
    let mut dev = MtiDevice::new(cfg, source);
    let mut out = Synthesized::default();
    for (id, p) in [
        (MessageId::GoToConfig, Vec::new()),
        (MessageId::SetOutputConfiguration, outputs.to_bytes()),
        (MessageId::GoToMeasurement, Vec::new()),
    ] {
        for r in dev.handle(&Frame::master(id, p)) {
            out.push(r);
        }
    }
    let mut blocks = 0;
    for k in 0..packets {
        match dev.next_sample() {
            Some((f, _)) => out.push(f),
            None => break,
        }
        if block_every > 0 && (k + 1) % block_every == 0 {
            out.push(synthetic_log_block(blocks));
            blocks += 1;
        }
    }
    out
}

/// Reads every frame of `bytes` (a whole recording in memory).
pub fn read_all(bytes: &[u8]) -> (Vec<RecordedFrame>, FramerStats) {
    let mut r = RecordingReader::new(bytes);
    let mut v = Vec::new();
    // Reading from a slice cannot fail.
    while let Ok(Some(f)) = r.next_frame() {
        v.push(f);
    }
    (v, r.stats())
}

/// Keeps only what a snapshot decoder needs: a queue of `MtwData` for tests and tools.
pub fn station_data(frames: &[RecordedFrame]) -> VecDeque<MtwData> {
    let mut out = VecDeque::new();
    for (i, f) in frames.iter().enumerate() {
        if f.frame.message_id != MessageId::MtData2 {
            continue;
        }
        if let Ok(m) = MtData2::decode(&f.frame.payload) {
            out.extend(mtw_data(&f.frame, &m, i as u64));
        }
    }
    out
}

/// The snapshot of an item, if it is one (used by the importer's counts).
pub fn snapshot_of(item: &DataItem) -> Option<(&AwindaSnapshot, bool)> {
    match item {
        DataItem::AwindaSnapshot {
            snapshot,
            retransmitted,
        } => Some((snapshot, *retransmitted)),
        _ => None,
    }
}
