//! MCAP capture: raw frames per device and direction, decoded states and commands, controller
//! signals, RT timing, safety events, and the run's configuration — protobuf-encoded, chunked,
//! zstd-compressed and indexed, so that Foxglove and the `mcap` Python package read it.
//!
//! Every chunk is written to the file as soon as it is full (or on [`Capture::flush`]), so after
//! a crash every completed chunk stays readable; [`Capture::finish`] writes the summary.

mod schema;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub use schema::{foxglove, pb, wall_time};

use anyhow::{Context, Result};
use prost::Message;

/// Tuning of the MCAP writer.
#[derive(Debug, Clone)]
pub struct CaptureOptions {
    /// Target uncompressed chunk size in bytes: smaller loses less on a crash.
    pub chunk_size: u64,
    /// Compress chunks with zstd.
    pub compress: bool,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        Self {
            chunk_size: 1 << 20,
            compress: true,
        }
    }
}

/// A channel id in the capture, returned by [`Capture::channel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelId(u16);

/// Counts of what was written, reported at the end.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CaptureSummary {
    /// Messages written per topic.
    pub messages: BTreeMap<String, u64>,
    /// Bytes of the finished file.
    pub file_bytes: u64,
}

/// An open MCAP capture file.
pub struct Capture {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    schemas: BTreeMap<&'static str, u16>,
    topics: BTreeMap<u16, (String, u32)>,
    by_topic: BTreeMap<String, ChannelId>,
}

impl std::fmt::Debug for Capture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Capture")
            .field("path", &self.path)
            .field("topics", &self.topics)
            .finish()
    }
}

/// Topic of the raw-frame channel of `device` in direction `dir`.
pub fn raw_topic(device: &str, dir: pb::Direction) -> String {
    let d = match dir {
        pb::Direction::Rx => "rx",
        pb::Direction::Tx => "tx",
        pb::Direction::Unspecified => "unknown",
    };
    format!("/raw/{device}/{d}")
}

impl Capture {
    /// Creates `path` and writes the run information first (topic `/run_info`).
    pub fn create(path: &Path, options: &CaptureOptions, run_info: &pb::RunInfo) -> Result<Self> {
        let file =
            File::create(path).with_context(|| format!("creating capture {}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("hrc-bridge ", env!("CARGO_PKG_VERSION")))
            .compression(options.compress.then_some(mcap::Compression::Zstd))
            .chunk_size(Some(options.chunk_size))
            .create(BufWriter::new(file))
            .context("starting the MCAP writer")?;
        let mut capture = Self {
            writer,
            path: path.to_owned(),
            schemas: BTreeMap::new(),
            topics: BTreeMap::new(),
            by_topic: BTreeMap::new(),
        };
        let info = capture.channel::<pb::RunInfo>("/run_info")?;
        let now = wall_ns_of(run_info.wall_time.as_ref());
        capture.write(info, now, run_info)?;
        capture
            .writer
            .flush()
            .context("writing the run information")?;
        Ok(capture)
    }

    /// The channel for protobuf message type `M` on `topic`, created on first use.
    pub fn channel<M: schema::Named>(&mut self, topic: &str) -> Result<ChannelId> {
        if let Some(id) = self.by_topic.get(topic) {
            return Ok(*id);
        }
        let schema_id = match self.schemas.get(M::FULL_NAME) {
            Some(id) => *id,
            None => {
                let id = self
                    .writer
                    .add_schema(M::FULL_NAME, "protobuf", M::descriptor_set())
                    .with_context(|| format!("adding schema {}", M::FULL_NAME))?;
                self.schemas.insert(M::FULL_NAME, id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema_id, topic, "protobuf", &BTreeMap::new())
            .with_context(|| format!("adding channel {topic}"))?;
        self.topics.insert(id, (topic.to_owned(), 0));
        let id = ChannelId(id);
        self.by_topic.insert(topic.to_owned(), id);
        Ok(id)
    }

    /// Writes `msg` on `channel` with MCAP log time `log_time_ns` (wall clock, ns).
    pub fn write<M: Message>(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let data = msg.encode_to_vec();
        let Some((_, seq)) = self.topics.get_mut(&channel.0) else {
            anyhow::bail!("unknown capture channel {}", channel.0);
        };
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel.0,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .context("writing a capture message")
    }

    /// Records one raw frame on `/raw/<device>/<rx|tx>`.
    pub fn raw_frame(&mut self, frame: &pb::RawFrame) -> Result<()> {
        let topic = raw_topic(&frame.device, frame.direction());
        let channel = self.channel::<pb::RawFrame>(&topic)?;
        self.write(channel, wall_ns_of(frame.wall_time.as_ref()), frame)
    }

    /// Records one frame of a driver's wire tap on `/raw/<device>/<rx|tx>`.
    pub fn wire_frame(&mut self, device: &str, frame: &drivers::tap::WireFrame) -> Result<()> {
        self.raw_frame(&raw_frame_of(device, frame))
    }

    /// Records a safety event on `/safety`.
    pub fn safety_event(&mut self, event: &pb::SafetyEvent) -> Result<()> {
        let channel = self.channel::<pb::SafetyEvent>("/safety")?;
        self.write(channel, wall_ns_of(event.wall_time.as_ref()), event)
    }

    /// Closes the current chunk and flushes it to the file (everything so far survives a crash).
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush().context("flushing the capture")
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<CaptureSummary> {
        self.writer.finish().context("finishing the capture")?;
        let messages = self
            .topics
            .values()
            .map(|(t, n)| (t.clone(), u64::from(*n)))
            .collect();
        let file_bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(CaptureSummary {
            messages,
            file_bytes,
        })
    }
}

fn wall_ns_of(ts: Option<&prost_types::Timestamp>) -> u64 {
    ts.map(|t| (t.seconds.max(0) as u64) * 1_000_000_000 + t.nanos.max(0) as u64)
        .unwrap_or(0)
}

/// The `RawFrame` record of one tapped frame of `device`.
pub fn raw_frame_of(device: &str, frame: &drivers::tap::WireFrame) -> pb::RawFrame {
    use drivers::tap::TapDirection;
    let direction = match frame.direction {
        TapDirection::Rx => pb::Direction::Rx,
        TapDirection::Tx => pb::Direction::Tx,
    };
    pb::RawFrame {
        monotonic_ns: frame.mono_ns,
        wall_time: Some(wall_time(frame.wall_ns)),
        device: device.to_owned(),
        transport: frame.transport.as_str().to_owned(),
        direction: direction as i32,
        peer: frame.peer.map(|p| p.to_string()).unwrap_or_default(),
        data: frame.bytes.clone(),
    }
}
