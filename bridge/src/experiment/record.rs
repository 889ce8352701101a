//! The capture thread's core shared by both experiments: the drivers' wire taps
//! (`/raw/<device>/<rx|tx>`, with per-device counts and drops on `/raw/taps`, always), the
//! periodic `/timing` record, Foxglove's pose messages and the `SafetyEvent` of a stop. Each
//! experiment's `record.rs` writes its own cycle channels over it.

use std::time::Duration;

use anyhow::Result;

use drivers::tap::{TapDirection, TapReader};

use crate::capture::{Capture, CaptureSummary, ChannelId, foxglove, pb, wall_time};
use crate::config::CaptureChannel;
use crate::rt::Percentiles;
use crate::safety::StopReason;

/// What the capture thread wrote.
#[derive(Debug, Clone, Default)]
pub struct RecorderReport {
    /// Cycle records written on `/transport/cycle` (or seen, when that channel is off).
    pub cycles: u64,
    /// Safety events written.
    pub safety_events: u64,
    /// Records the RT thread dropped because the ring was full.
    pub ring_drops: u64,
    /// Wire-tap counts per device.
    pub taps: Vec<TapReport>,
    /// The writer's summary.
    pub capture: CaptureSummary,
}

/// What one device's wire tap recorded.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TapReport {
    /// Device name (the `<device>` of `/raw/<device>/<rx|tx>`).
    pub device: String,
    /// Frames recorded device → bridge.
    pub rx_frames: u64,
    /// Frames recorded bridge → device.
    pub tx_frames: u64,
    /// Frames the tap dropped (its ring was full).
    pub dropped: u64,
    /// Frames recorded truncated (longer than `drivers::tap::MAX_FRAME_BYTES`).
    pub truncated: u64,
}

impl TapReport {
    /// The `/raw/taps` record of these counts at `monotonic_ns`.
    pub fn stats_message(&self, monotonic_ns: u64) -> pb::TapStats {
        pb::TapStats {
            monotonic_ns,
            device: self.device.clone(),
            rx_frames: self.rx_frames,
            tx_frames: self.tx_frames,
            dropped: self.dropped,
            truncated: self.truncated,
        }
    }
}

/// A tap being drained, with its counts.
struct TapSink {
    reader: TapReader,
    report: TapReport,
}

/// How long the capture keeps draining the taps after the RT thread ended, so that the last
/// command and the state answering it are recorded.
pub(crate) const TAP_GRACE: Duration = Duration::from_millis(40);

/// The drivers' wire taps a recorder drains into `/raw/<device>/<rx|tx>`, with their counts on
/// `/raw/taps`.
pub(crate) struct TapSet {
    sinks: Vec<TapSink>,
    stats_ch: ChannelId,
}

impl TapSet {
    /// Registers `/raw/taps` in `capture` for the taps read by `readers`.
    pub(crate) fn new(capture: &mut Capture, readers: Vec<TapReader>) -> Result<Self> {
        let stats_ch = capture.channel::<pb::TapStats>("/raw/taps")?;
        let sinks = readers
            .into_iter()
            .map(|reader| TapSink {
                report: TapReport {
                    device: reader.device().to_owned(),
                    ..TapReport::default()
                },
                reader,
            })
            .collect();
        Ok(Self { sinks, stats_ch })
    }

    /// Writes every frame waiting in the taps; true when there was any.
    pub(crate) fn drain(&mut self, capture: &mut Capture) -> Result<bool> {
        let mut any = false;
        for t in &mut self.sinks {
            while let Some(f) = t.reader.pop() {
                any = true;
                match f.direction {
                    TapDirection::Rx => t.report.rx_frames += 1,
                    TapDirection::Tx => t.report.tx_frames += 1,
                }
                if f.truncated() {
                    t.report.truncated += 1;
                }
                capture.wire_frame(t.reader.device(), &f)?;
            }
            t.report.dropped = t.reader.dropped();
        }
        Ok(any)
    }

    /// Writes each device's counts on `/raw/taps`.
    pub(crate) fn write_stats(&self, capture: &mut Capture, mono: u64, wall: u64) -> Result<()> {
        for t in &self.sinks {
            let r = &t.report;
            capture.write(self.stats_ch, wall, &r.stats_message(mono))?;
        }
        Ok(())
    }

    /// The final counts.
    pub(crate) fn into_reports(self) -> Vec<TapReport> {
        self.sinks.into_iter().map(|t| t.report).collect()
    }
}

/// Foxglove's pose of `child` in `parent` and the same pose as a transform (3D panel).
pub fn pose_messages(
    x: &nalgebra::Isometry3<f64>,
    parent: &str,
    child: &str,
    wall_ns: u64,
) -> (foxglove::PoseInFrame, foxglove::FrameTransform) {
    let p = x.translation.vector;
    let r = x.rotation.coords;
    let position = foxglove::Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    };
    // nalgebra stores a quaternion as (i, j, k, w).
    let orientation = foxglove::Quaternion {
        x: r[0],
        y: r[1],
        z: r[2],
        w: r[3],
    };
    let stamp = Some(wall_time(wall_ns));
    (
        foxglove::PoseInFrame {
            timestamp: stamp,
            frame_id: parent.into(),
            pose: Some(foxglove::Pose {
                position: Some(position),
                orientation: Some(orientation),
            }),
        },
        foxglove::FrameTransform {
            timestamp: stamp,
            parent_frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Some(position),
            rotation: Some(orientation),
        },
    )
}

/// Options of the capture thread.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Channels to write.
    pub channels: Vec<CaptureChannel>,
    /// Period of `/timing` records and of flushes (crash safety).
    pub timing_every: Duration,
    /// Wall time minus monotonic time at start (ns), for MCAP log times.
    pub wall_offset_ns: i128,
    /// Loop period (the timing statistics' budget).
    pub period_ns: u64,
}

/// The `/timing` record of a loop summary at `monotonic_ns`, with the log-ring drops so far.
pub(crate) fn loop_timing(
    s: &crate::rt::LoopSummary,
    monotonic_ns: u64,
    capture_drops: u64,
) -> pb::LoopTiming {
    pb::LoopTiming {
        monotonic_ns,
        cycles: s.cycles,
        deadline_misses: s.deadline_misses,
        missed_periods: s.missed_periods,
        lateness: Some(pct(s.lateness)),
        compute: Some(pct(s.compute)),
        input_age: Some(pct(s.input_age)),
        capture_drops,
    }
}

fn pct(p: Percentiles) -> pb::Percentiles {
    pb::Percentiles {
        p50_us: p.p50_us,
        p99_us: p.p99_us,
        p999_us: p.p999_us,
        max_us: p.max_us,
    }
}

/// The `SafetyEvent` of a stop triggered at `mono_ns`.
pub fn safety_event(
    reason: &StopReason,
    mono_ns: u64,
    wall_ns: u64,
    ramp_s: f64,
) -> pb::SafetyEvent {
    pb::SafetyEvent {
        monotonic_ns: mono_ns,
        wall_time: Some(wall_time(wall_ns)),
        reason: reason.code().to_owned(),
        detail: reason.to_string(),
        action: format!("ramp_to_zero_in_{ramp_s}s_then_hold"),
    }
}
