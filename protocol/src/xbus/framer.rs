//! Incremental framer for an Xbus byte stream (serial port): push bytes, pop frames.
//!
//! It hunts for 0xFA, reads the (extended) length, rejects lengths above its bound and frames
//! whose checksum fails. After any rejection it skips only the one preamble byte, so a valid
//! frame that starts inside a corrupted one is still found. Its buffer never holds more than
//! twice the largest frame it accepts.

use super::frame::{self, MAX_PAYLOAD_LEN, PREAMBLE, Scan, WIRE_MAX_PAYLOAD};
use super::{Frame, FrameRef};

/// Counters a framer keeps for diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FramerStats {
    /// Bytes accepted by `push`.
    pub bytes_in: u64,
    /// Valid frames popped.
    pub frames: u64,
    /// Bytes discarded while hunting for a frame (garbage, rejected preambles).
    pub skipped_bytes: u64,
    /// Candidate frames rejected for a bad checksum.
    pub bad_checksums: u64,
    /// Candidate frames rejected because their declared length exceeds the bound.
    pub oversized: u64,
}

/// The incremental framer.
#[derive(Debug, Clone)]
pub struct Framer {
    buf: Vec<u8>,
    start: usize,
    max_payload: usize,
    capacity: usize,
    stats: FramerStats,
}

impl Default for Framer {
    fn default() -> Self {
        Self::new()
    }
}

impl Framer {
    /// A framer accepting payloads up to [`MAX_PAYLOAD_LEN`] bytes.
    pub fn new() -> Self {
        Self::with_max_payload(MAX_PAYLOAD_LEN)
    }

    /// A framer accepting payloads up to `max_payload` bytes (at most 65535).
    pub fn with_max_payload(max_payload: usize) -> Self {
        let max_payload = max_payload.min(WIRE_MAX_PAYLOAD);
        let capacity = 2 * (max_payload + 7);
        Self {
            buf: Vec::with_capacity(capacity),
            start: 0,
            max_payload,
            capacity,
            stats: FramerStats::default(),
        }
    }

    /// The payload bound.
    pub fn max_payload(&self) -> usize {
        self.max_payload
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
            match frame::scan(avail, self.max_payload) {
                Scan::Incomplete => return None,
                Scan::Oversized(_) => {
                    self.stats.oversized += 1;
                    self.skip_preamble();
                }
                Scan::BadChecksum(..) => {
                    self.stats.bad_checksums += 1;
                    self.skip_preamble();
                }
                Scan::Frame(total) => {
                    let begin = self.start;
                    self.start += total;
                    self.stats.frames += 1;
                    return Some((begin, total));
                }
            }
        }
    }

    fn skip_preamble(&mut self) {
        self.start += 1;
        self.stats.skipped_bytes += 1;
    }

    /// Discards everything buffered (e.g. after reopening the port); statistics are kept.
    pub fn clear(&mut self) {
        self.stats.skipped_bytes += self.buffered() as u64;
        self.buf.clear();
        self.start = 0;
    }
}
