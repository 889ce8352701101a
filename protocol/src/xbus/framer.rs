//! Incremental framer for an Xbus byte stream: push bytes, pop frames.
//!
//! It hunts for 0xFA, reads the (extended) length, rejects lengths above its bound and frames
//! whose checksum fails. After any rejection of an ordinary candidate it skips only the one
//! preamble byte, so a valid frame that starts inside a corrupted one is still found. Its
//! buffer never holds more than twice the largest frame it accepts.
//!
//! The bounds depend on where the bytes come from ([`FramerLimits::for_source`]): a live port
//! carries messages of at most [`MAX_PAYLOAD_LEN`] bytes, while a file XDA/MT Manager wrote
//! (`.mtb`) also holds log blocks (MID [`LOG_BLOCK_MID`], 15 410 bytes seen). A declared log
//! block is one unit: its interior is never searched for frames, even when its checksum fails
//! (it is then skipped whole and counted), so a valid-looking frame inside a block is never
//! accepted.

use super::frame::{self, MAX_PAYLOAD_LEN, PREAMBLE, Scan, WIRE_MAX_PAYLOAD};
use super::{Error, Frame, FrameRef};

/// Message id of the large blocks in XDA log files (`.mtb`). Inferred: the id and the 15 410-B
/// size come from real Awinda recordings; no public document names or describes it.
pub const LOG_BLOCK_MID: u8 = 0x98;

/// Where the bytes come from; selects the framer's limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum FrameSource {
    /// A serial port (device or emulator): ordinary messages only.
    LivePort,
    /// A recording (MT Manager / XDA `.mtb`, or `bridge capture-serial` output): ordinary
    /// messages and log blocks.
    LogFile,
}

/// Length bounds of a framer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FramerLimits {
    /// Largest payload of an ordinary message.
    pub max_payload: usize,
    /// Message id of log blocks, if the source carries them.
    pub block_mid: Option<u8>,
    /// Largest payload of a log block.
    pub max_block_payload: usize,
}

impl FramerLimits {
    /// A live port: payloads up to [`MAX_PAYLOAD_LEN`], no log blocks.
    pub const LIVE_PORT: FramerLimits = FramerLimits {
        max_payload: MAX_PAYLOAD_LEN,
        block_mid: None,
        max_block_payload: 0,
    };
    /// A log file: ordinary payloads up to [`MAX_PAYLOAD_LEN`], log blocks (MID 0x98) up to
    /// the 65 535 bytes the extended length can express.
    pub const LOG_FILE: FramerLimits = FramerLimits {
        max_payload: MAX_PAYLOAD_LEN,
        block_mid: Some(LOG_BLOCK_MID),
        max_block_payload: WIRE_MAX_PAYLOAD,
    };

    /// The limits for a source.
    pub const fn for_source(source: FrameSource) -> Self {
        match source {
            FrameSource::LivePort => Self::LIVE_PORT,
            FrameSource::LogFile => Self::LOG_FILE,
        }
    }

    /// The payload bound of a message with id `mid`.
    pub fn max_payload_for(&self, mid: u8) -> usize {
        if self.block_mid == Some(mid) {
            self.max_block_payload.max(self.max_payload)
        } else {
            self.max_payload
        }
    }

    /// Whether `mid` is a log block here.
    pub fn is_block(&self, mid: u8) -> bool {
        self.block_mid == Some(mid)
    }

    /// Decodes one frame at the start of `bytes` like [`FrameRef::decode_prefix`], but refuses
    /// a declared length above these limits (`PayloadTooLong`) before looking further.
    pub fn decode_prefix<'a>(&self, bytes: &'a [u8]) -> Result<(FrameRef<'a>, usize), Error> {
        if let (Some(&PREAMBLE), Some(&mid), Some(&len)) =
            (bytes.first(), bytes.get(2), bytes.get(3))
        {
            let declared = if len == frame::EXTENDED_LENGTH {
                match (bytes.get(4), bytes.get(5)) {
                    (Some(&hi), Some(&lo)) => Some(usize::from(u16::from_be_bytes([hi, lo]))),
                    _ => None,
                }
            } else {
                Some(usize::from(len))
            };
            let max = self.max_payload_for(mid);
            if let Some(declared) = declared.filter(|d| *d > max) {
                return Err(Error::PayloadTooLong { len: declared, max });
            }
        }
        FrameRef::decode_prefix(bytes)
    }

    /// The largest payload any frame may have.
    pub fn largest(&self) -> usize {
        match self.block_mid {
            Some(_) => self.max_payload.max(self.max_block_payload),
            None => self.max_payload,
        }
        .min(WIRE_MAX_PAYLOAD)
    }
}

/// Counters a framer keeps for diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FramerStats {
    /// Bytes accepted by `push`.
    pub bytes_in: u64,
    /// Valid frames popped (log blocks included).
    pub frames: u64,
    /// Bytes discarded while hunting for a frame (garbage, rejected preambles, bad blocks,
    /// an unfinished frame at the end of a file).
    pub skipped_bytes: u64,
    /// Candidate frames rejected for a bad checksum (bad log blocks not included).
    pub bad_checksums: u64,
    /// Candidate frames rejected because their declared length exceeds the bound.
    pub oversized: u64,
    /// Valid log blocks popped (also counted in `frames`).
    #[serde(default)]
    pub blocks: u64,
    /// Log blocks with a bad checksum, skipped whole (never searched for frames).
    #[serde(default)]
    pub bad_blocks: u64,
    /// Frames still unfinished when [`Framer::finish`] declared the end of the input.
    #[serde(default)]
    pub truncated_frames: u64,
}

/// The incremental framer.
#[derive(Debug, Clone)]
pub struct Framer {
    buf: Vec<u8>,
    start: usize,
    limits: FramerLimits,
    capacity: usize,
    finished: bool,
    truncated_seen: bool,
    stats: FramerStats,
}

impl Default for Framer {
    fn default() -> Self {
        Self::new()
    }
}

impl Framer {
    /// A framer for a live port (payloads up to [`MAX_PAYLOAD_LEN`] bytes).
    pub fn new() -> Self {
        Self::with_limits(FramerLimits::LIVE_PORT)
    }

    /// A framer with the limits of `source`.
    pub fn for_source(source: FrameSource) -> Self {
        Self::with_limits(FramerLimits::for_source(source))
    }

    /// A framer accepting payloads up to `max_payload` bytes (at most 65535), no log blocks.
    pub fn with_max_payload(max_payload: usize) -> Self {
        Self::with_limits(FramerLimits {
            max_payload: max_payload.min(WIRE_MAX_PAYLOAD),
            block_mid: None,
            max_block_payload: 0,
        })
    }

    /// A framer with explicit limits.
    pub fn with_limits(limits: FramerLimits) -> Self {
        let limits = FramerLimits {
            max_payload: limits.max_payload.min(WIRE_MAX_PAYLOAD),
            max_block_payload: limits.max_block_payload.min(WIRE_MAX_PAYLOAD),
            ..limits
        };
        let capacity = Self::capacity_for(&limits);
        Self {
            buf: Vec::with_capacity(capacity),
            start: 0,
            limits,
            capacity,
            finished: false,
            truncated_seen: false,
            stats: FramerStats::default(),
        }
    }

    /// The buffer bound for `limits`: two largest frames (header 6, checksum 1), plus the
    /// one byte looked at after a bad log block when the source carries blocks.
    pub const fn capacity_for(limits: &FramerLimits) -> usize {
        match limits.block_mid {
            Some(_) if limits.max_block_payload > limits.max_payload => {
                2 * (limits.max_block_payload + 8)
            }
            Some(_) => 2 * (limits.max_payload + 8),
            None => 2 * (limits.max_payload + 7),
        }
    }

    /// The payload bound of ordinary messages.
    pub fn max_payload(&self) -> usize {
        self.limits.max_payload
    }

    /// The limits in force.
    pub fn limits(&self) -> FramerLimits {
        self.limits
    }

    /// The most bytes the framer ever buffers.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Statistics so far.
    pub fn stats(&self) -> FramerStats {
        self.stats
    }

    /// Bytes currently buffered (not yet part of a popped frame or discarded).
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Appends as many bytes of `data` as fit and returns how many were taken. After `pop`
    /// has returned `None` at least one maximum-size frame always fits, so a loop of
    /// `push` / drain-with-`pop` always makes progress.
    pub fn push(&mut self, data: &[u8]) -> usize {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        let room = self.capacity.saturating_sub(self.buf.len());
        let take = room.min(data.len());
        self.buf
            .extend_from_slice(data.get(..take).unwrap_or_default());
        self.stats.bytes_in += take as u64;
        take
    }

    /// Pushes all of `data`, calling `on_frame` for every frame completed on the way.
    pub fn push_all(&mut self, mut data: &[u8], mut on_frame: impl FnMut(Frame)) {
        loop {
            let n = self.push(data);
            data = data.get(n..).unwrap_or_default();
            while let Some(f) = self.pop() {
                on_frame(f);
            }
            if data.is_empty() {
                break;
            }
        }
    }

    /// Declares the end of the input (end of a file): from now on `pop` releases a frame
    /// that was waiting for the byte after it, and treats an unfinished candidate as cut
    /// off: its preamble is skipped and the rest searched again, except a cut log block,
    /// which is dropped whole. [`FramerStats::truncated_frames`] counts the first unfinished
    /// candidate. [`Framer::clear`] ends this mode.
    pub fn end_of_input(&mut self) {
        self.finished = true;
    }

    /// [`Framer::end_of_input`], then pops every remaining frame; the framer is empty
    /// afterwards and takes new input again.
    pub fn finish(&mut self) -> Vec<Frame> {
        self.end_of_input();
        let mut out = Vec::new();
        while let Some(f) = self.pop() {
            out.push(f);
        }
        self.clear();
        out
    }

    /// Absolute stream offset of the byte after the last frame popped or byte discarded.
    pub fn position(&self) -> u64 {
        self.stats.bytes_in - self.buffered() as u64
    }

    /// Pops the next complete, valid frame, if any.
    pub fn pop(&mut self) -> Option<Frame> {
        self.pop_ref().map(|f| f.to_owned())
    }

    /// Pops the next frame as a view into the framer's buffer (no allocation).
    pub fn pop_ref(&mut self) -> Option<FrameRef<'_>> {
        let (begin, total) = self.next_frame()?;
        FrameRef::decode_prefix(self.buf.get(begin..begin + total)?)
            .ok()
            .map(|(f, _)| f)
    }

    /// Finds the next valid frame, advancing past it; returns its position and length.
    fn next_frame(&mut self) -> Option<(usize, usize)> {
        loop {
            let avail = self.buf.get(self.start..).unwrap_or_default();
            match avail.iter().position(|&b| b == PREAMBLE) {
                None => {
                    self.stats.skipped_bytes += avail.len() as u64;
                    self.buf.clear();
                    self.start = 0;
                    return None;
                }
                Some(i) => {
                    self.stats.skipped_bytes += i as u64;
                    self.start += i;
                }
            }
            let avail = self.buf.get(self.start..).unwrap_or_default();
            let mid = match avail.get(2) {
                Some(&m) => m,
                None if self.finished => {
                    if !self.truncated_seen {
                        self.stats.truncated_frames += 1;
                        self.truncated_seen = true;
                    }
                    self.skip_preamble();
                    continue;
                }
                None => return None,
            };
            let block = self.limits.is_block(mid);
            match frame::scan(avail, self.limits.max_payload_for(mid)) {
                Scan::Incomplete if !self.finished => return None,
                Scan::Incomplete => {
                    if !self.truncated_seen {
                        self.stats.truncated_frames += 1;
                        self.truncated_seen = true;
                    }
                    if block {
                        // A cut log block: dropped whole, never searched for frames.
                        self.stats.skipped_bytes += avail.len() as u64;
                        self.buf.clear();
                        self.start = 0;
                        return None;
                    }
                    self.skip_preamble();
                }
                Scan::Oversized(_) => {
                    self.stats.oversized += 1;
                    self.skip_preamble();
                }
                Scan::BadChecksum(total, _) if block => {
                    // A real block with a damaged byte is followed by the next frame's
                    // preamble (or the end of the file); a fake block header almost never is.
                    match avail.get(total) {
                        None if !self.finished => return None,
                        Some(&b) if b != PREAMBLE => {
                            self.stats.bad_checksums += 1;
                            self.skip_preamble();
                        }
                        _ => {
                            self.stats.bad_blocks += 1;
                            self.stats.skipped_bytes += total as u64;
                            self.start += total;
                        }
                    }
                }
                Scan::BadChecksum(..) => {
                    self.stats.bad_checksums += 1;
                    self.skip_preamble();
                }
                Scan::Frame(total) => {
                    let begin = self.start;
                    self.start += total;
                    self.stats.frames += 1;
                    if block {
                        self.stats.blocks += 1;
                    }
                    return Some((begin, total));
                }
            }
        }
    }

    fn skip_preamble(&mut self) {
        self.start += 1;
        self.stats.skipped_bytes += 1;
    }

    /// Discards everything buffered (e.g. after reopening the port) and ends the
    /// end-of-input mode; statistics are kept.
    pub fn clear(&mut self) {
        self.stats.skipped_bytes += self.buffered() as u64;
        self.buf.clear();
        self.start = 0;
        self.finished = false;
        self.truncated_seen = false;
    }
}
