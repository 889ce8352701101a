//! Xsens recordings as input: `bridge read --file REC.mtb` streams every message of a
//! recording as JSON lines (as `bridge read` does for a port), and `bridge import REC.mtb
//! --out REC.mcap` converts it into a capture: the raw frames, the decoded MTData2, and for
//! Awinda recordings each MTw's snapshots → IMU data → orientation through the project's
//! Awinda pipeline (`drivers::xsens::orientation`), retransmissions put back into frame order
//! and fed as live. Malformed bytes never stop either command: they are skipped and counted
//! (bad checksums, oversized or cut frames, bad log blocks, undecodable payloads).

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use drivers::xsens::orientation::{AwindaPipeline, OrientationConfig};
use drivers::xsens::recording::{self, MtwReorder, RecordedFrame, RecordingReader};
use protocol::xbus::mtdata2::DataItem;
use protocol::xbus::{FramerStats, MessageId, MtData2};

use crate::capture::{Capture, CaptureOptions, pb, wall_time};
use crate::decode::{frame_json, item_json};

/// Options of `bridge import`.
#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// The recording: an MT Manager / XDA `.mtb` file, or raw Xbus bytes (e.g. the device
    /// side of a `bridge capture-serial` session).
    pub file: PathBuf,
    /// The capture to write (default: the recording's name with `.mcap`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Awinda update rate (Hz) if the recording holds no 0xC1 output-configuration echo.
    #[arg(long)]
    pub rate: Option<u16>,
    /// Fuse the magnetometer in the MTw orientation filter.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub magnetometer: bool,
    /// No progress bar on standard error.
    #[arg(long)]
    pub no_progress: bool,
}

/// Per-MTw counts of an import.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MtwCounts {
    /// Live snapshots.
    pub live: u64,
    /// Retransmitted snapshots (XDI 0xC811).
    pub retransmissions: u64,
    /// Retransmissions that filled a frame the live stream missed.
    pub recovered: u64,
    /// Duplicate snapshots.
    pub duplicates: u64,
    /// Retransmissions beyond the reorder window.
    pub late: u64,
    /// Frames still missing after reordering.
    pub gaps: u64,
    /// IMU samples written.
    pub imu_samples: u64,
    /// Orientation estimates written.
    pub orientations: u64,
}

/// What an import or a file read found.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImportSummary {
    /// The recording.
    pub source: PathBuf,
    /// The capture written (imports).
    pub out: Option<PathBuf>,
    /// Bytes read.
    pub bytes: u64,
    /// Framing counters (frames, log blocks, bad checksums, skipped bytes, …).
    pub framing: FramerStats,
    /// Frames per message name.
    pub messages: BTreeMap<String, u64>,
    /// MTData2 messages decoded.
    pub mtdata2: u64,
    /// MTData2 payloads that did not decode.
    pub decode_errors: u64,
    /// Awinda update rate used (Hz), and where it came from.
    pub update_rate_hz: Option<u16>,
    /// "recording (0xC1)", "--rate" or "default".
    pub rate_source: Option<String>,
    /// Per MTw (device id as 8 hex digits).
    pub mtws: BTreeMap<String, MtwCounts>,
}

impl ImportSummary {
    /// The summary printed at the end.
    pub fn text(&self) -> String {
        let f = &self.framing;
        let mut s = format!(
            "{}: {} bytes, {} frames ({} log blocks), {} MTData2 ({} undecodable)\n  \
             bad checksums {}, bad log blocks {}, oversized {}, cut at the end {}, skipped bytes {}",
            self.source.display(),
            self.bytes,
            f.frames,
            f.blocks,
            self.mtdata2,
            self.decode_errors,
            f.bad_checksums,
            f.bad_blocks,
            f.oversized,
            f.truncated_frames,
            f.skipped_bytes,
        );
        if let Some(r) = self.update_rate_hz {
            s.push_str(&format!(
                "\n  Awinda update rate {r} Hz ({})",
                self.rate_source.as_deref().unwrap_or("?")
            ));
        }
        for (id, m) in &self.mtws {
            s.push_str(&format!(
                "\n  MTw {id}: live {}, retransmissions {} (recovered {}, late {}), duplicates {}, \
                 gaps {}, IMU samples {}, orientations {}",
                m.live,
                m.retransmissions,
                m.recovered,
                m.late,
                m.duplicates,
                m.gaps,
                m.imu_samples,
                m.orientations
            ));
        }
        if let Some(out) = &self.out {
            s.push_str(&format!("\n  capture {}", out.display()));
        }
        s
    }

    fn count(&mut self, f: &RecordedFrame) {
        let name = match f.frame.message_id {
            MessageId::Other(protocol::xbus::LOG_BLOCK_MID) => "LogBlock".to_owned(),
            MessageId::Other(v) => format!("0x{v:02X}"),
            m => m.name().to_owned(),
        };
        *self.messages.entry(name).or_default() += 1;
    }
}

fn open(path: &Path) -> Result<(RecordingReader<std::io::BufReader<std::fs::File>>, u64)> {
    let file = std::fs::File::open(path)
        .with_context(|| format!("opening recording {}", path.display()))?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    Ok((
        RecordingReader::new(std::io::BufReader::with_capacity(1 << 16, file)),
        len,
    ))
}

/// `bridge read --file`: one JSON line per frame on standard output (as `bridge decode xbus`
/// shows a frame), at most `count` frames; returns the counts.
pub fn read_file(path: &Path, count: Option<u64>) -> Result<ImportSummary> {
    let (mut reader, _) = open(path)?;
    let mut summary = ImportSummary {
        source: path.to_owned(),
        ..ImportSummary::default()
    };
    let mut out = std::io::stdout().lock();
    let mut n = 0u64;
    while let Some(f) = reader
        .next_frame()
        .with_context(|| format!("reading {}", path.display()))?
    {
        summary.count(&f);
        if f.frame.message_id == MessageId::MtData2 {
            match MtData2::decode(&f.frame.payload) {
                Ok(_) => summary.mtdata2 += 1,
                Err(_) => summary.decode_errors += 1,
            }
        }
        let v = frame_json(
            &f.frame.as_ref(),
            usize::try_from(f.offset).unwrap_or(usize::MAX),
            f.frame.encoded_len(),
        );
        if writeln!(out, "{v}").is_err() {
            break;
        }
        n += 1;
        if count.is_some_and(|c| n >= c) {
            break;
        }
    }
    summary.bytes = reader.bytes_read();
    summary.framing = reader.stats();
    Ok(summary)
}

/// The recording's clock for log times: device sample time (MTi SampleTimeFine, Awinda
/// frame number / rate), never going back.
#[derive(Debug, Default)]
struct RecordingClock {
    now_ns: u64,
    first_frame: Option<(u32, i64)>,
}

impl RecordingClock {
    fn observe(&mut self, m: &MtData2, rate: u16) {
        for item in &m.items {
            let t = match item {
                DataItem::SampleTimeFine(t) => Some(u64::from(*t) * 100_000),
                DataItem::AwindaSnapshot { snapshot, .. } => {
                    let raw = snapshot.frame_number;
                    let (base_raw, base_ext) = *self.first_frame.get_or_insert((raw, 0));
                    let ext = base_ext + i64::from(raw.wrapping_sub(base_raw) as i32);
                    self.first_frame = Some((raw, ext));
                    let ns = ext.max(0) as f64 / f64::from(rate.max(1)) * 1e9;
                    Some(ns as u64)
                }
                _ => None,
            };
            if let Some(t) = t {
                self.now_ns = self.now_ns.max(t);
            }
        }
    }
}

fn xsens_item(item: &DataItem) -> pb::XsensItem {
    let mut out = pb::XsensItem {
        xdi: u32::from(item.xdi()),
        name: item.name().to_owned(),
        ..pb::XsensItem::default()
    };
    match item.reals() {
        Some((_, values, format)) => {
            out.values = values.to_vec();
            out.precision = format!("{:?}", format.precision);
            out.frame = format!("{:?}", format.frame);
        }
        None => out.json = item_json(item).to_string(),
    }
    out
}

struct Progress {
    total: u64,
    shown: u64,
    enabled: bool,
    tty: bool,
}

impl Progress {
    fn new(total: u64, enabled: bool) -> Self {
        Self {
            total,
            shown: 0,
            enabled,
            tty: std::io::stderr().is_terminal(),
        }
    }

    fn update(&mut self, done: u64, frames: u64) {
        if !self.enabled || self.total == 0 {
            return;
        }
        // A terminal gets a redrawn bar every 1 %, a log a line every 25 %.
        let step = if self.tty { 100 } else { 4 };
        let level = done.saturating_mul(step) / self.total;
        if level <= self.shown && done < self.total {
            return;
        }
        self.shown = level;
        let pct = done.saturating_mul(100) / self.total.max(1);
        let width = 30u64;
        let filled = (pct * width / 100) as usize;
        let bar = format!(
            "[{}{}] {pct:>3}% {done}/{} bytes, {frames} frames",
            "#".repeat(filled),
            " ".repeat(width as usize - filled),
            self.total
        );
        if self.tty {
            eprint!("\r{bar}");
        } else {
            eprintln!("{bar}");
        }
    }

    fn done(&self) {
        if self.enabled && self.tty {
            eprintln!();
        }
    }
}

/// `bridge import`: converts a recording into an MCAP capture; returns its summary (also
/// written as the last record, on `/xsens/import_summary`).
pub fn import(args: &ImportArgs) -> Result<ImportSummary> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.file.with_extension("mcap"));
    let (mut reader, total) = open(&args.file)?;
    let run_info = pb::RunInfo {
        wall_time: Some(wall_time(0)),
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        config_path: args.file.display().to_string(),
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
        ..pb::RunInfo::default()
    };
    let mut cap = Capture::create(&out, &CaptureOptions::default(), &run_info)?;
    let mut summary = ImportSummary {
        source: args.file.clone(),
        out: Some(out.clone()),
        ..ImportSummary::default()
    };
    let orientation = OrientationConfig {
        use_magnetometer: args.magnetometer,
        ..OrientationConfig::default()
    };
    let peer = args.file.display().to_string();
    let mut clock = RecordingClock::default();
    let mut rate: Option<u16> = None;
    let mut pipe: Option<AwindaPipeline> = None;
    let mut reorder = MtwReorder::new(MtwReorder::DEFAULT_WINDOW);
    let mut imu_counts: BTreeMap<u32, (u64, u64)> = BTreeMap::new();
    let mut progress = Progress::new(total, !args.no_progress);
    let raw =
        cap.channel::<pb::RawFrame>(&crate::capture::raw_topic("xsens", pb::Direction::Rx))?;
    let data_ch = cap.channel::<pb::XsensData>("/xsens/mtdata2")?;
    while let Some(f) = reader
        .next_frame()
        .with_context(|| format!("reading {}", args.file.display()))?
    {
        summary.count(&f);
        if rate.is_none()
            && let Some(r) = recording::awinda_update_rate(&f.frame)
        {
            rate = Some(r);
            summary.rate_source = Some("recording (0xC1)".into());
        }
        let decoded =
            (f.frame.message_id == MessageId::MtData2).then(|| MtData2::decode(&f.frame.payload));
        if let Some(Ok(m)) = &decoded {
            clock.observe(m, rate.or(args.rate).unwrap_or(100));
        }
        let t = clock.now_ns;
        let bytes = f.frame.to_bytes().unwrap_or_default();
        cap.write(
            raw,
            t,
            &pb::RawFrame {
                monotonic_ns: t,
                wall_time: Some(wall_time(t)),
                device: "xsens".into(),
                transport: "file".into(),
                direction: pb::Direction::Rx as i32,
                peer: format!("{peer}@{}", f.offset),
                data: bytes,
            },
        )?;
        match decoded {
            None => {}
            Some(Err(e)) => {
                summary.decode_errors += 1;
                tracing::debug!("MTData2 at offset {} does not decode: {e}", f.offset);
            }
            Some(Ok(m)) => {
                summary.mtdata2 += 1;
                cap.write(
                    data_ch,
                    t,
                    &pb::XsensData {
                        monotonic_ns: t,
                        offset: f.offset,
                        bus_id: u32::from(f.frame.bus_id),
                        items: m.items.iter().map(xsens_item).collect(),
                    },
                )?;
                for d in recording::mtw_data(&f.frame, &m, t) {
                    for live in reorder.push(d) {
                        feed(
                            &mut cap,
                            &mut pipe,
                            &mut rate,
                            args.rate,
                            &mut summary,
                            orientation,
                            &mut imu_counts,
                            &live,
                        )?;
                    }
                }
            }
        }
        progress.update(reader.bytes_read(), reader.stats().frames);
    }
    for live in reorder.flush() {
        feed(
            &mut cap,
            &mut pipe,
            &mut rate,
            args.rate,
            &mut summary,
            orientation,
            &mut imu_counts,
            &live,
        )?;
    }
    progress.update(total, reader.stats().frames);
    progress.done();
    summary.bytes = reader.bytes_read();
    summary.framing = reader.stats();
    summary.update_rate_hz = pipe.as_ref().and(rate);
    for (id, s) in reorder.stats() {
        let (imu, est) = imu_counts.get(&id).copied().unwrap_or_default();
        summary.mtws.insert(
            format!("{id:08X}"),
            MtwCounts {
                live: s.live,
                retransmissions: s.retransmissions,
                recovered: s.recovered,
                duplicates: s.duplicates,
                late: s.late,
                gaps: s.missing,
                imu_samples: imu,
                orientations: est,
            },
        );
    }
    let ch = cap.channel::<pb::XsensImportSummary>("/xsens/import_summary")?;
    let f = &summary.framing;
    let record = pb::XsensImportSummary {
        source: peer,
        bytes: summary.bytes,
        frames: f.frames,
        log_blocks: f.blocks,
        bad_log_blocks: f.bad_blocks,
        bad_checksums: f.bad_checksums,
        oversized: f.oversized,
        skipped_bytes: f.skipped_bytes,
        truncated_frames: f.truncated_frames,
        decode_errors: summary.decode_errors,
        messages: summary
            .messages
            .iter()
            .map(|(k, v)| (k.clone(), *v))
            .collect(),
        mtws: summary
            .mtws
            .iter()
            .map(|(id, m)| pb::MtwImportCounts {
                device_id: u32::from_str_radix(id, 16).unwrap_or_default(),
                live: m.live,
                retransmissions: m.retransmissions,
                recovered: m.recovered,
                duplicates: m.duplicates,
                late: m.late,
                gaps: m.gaps,
                imu_samples: m.imu_samples,
                orientations: m.orientations,
            })
            .collect(),
        update_rate_hz: u32::from(summary.update_rate_hz.unwrap_or(0)),
    };
    cap.write(ch, clock.now_ns, &record)?;
    cap.finish()?;
    Ok(summary)
}

/// Feeds one reordered snapshot through the Awinda pipeline and writes what it yields.
#[allow(clippy::too_many_arguments)]
fn feed(
    cap: &mut Capture,
    pipe: &mut Option<AwindaPipeline>,
    rate: &mut Option<u16>,
    rate_arg: Option<u16>,
    summary: &mut ImportSummary,
    orientation: OrientationConfig,
    counts: &mut BTreeMap<u32, (u64, u64)>,
    d: &drivers::xsens::driver::MtwData,
) -> Result<()> {
    if pipe.is_none() {
        let r = match (*rate, rate_arg) {
            (Some(r), _) => r,
            (None, Some(r)) => {
                summary.rate_source = Some("--rate".into());
                r
            }
            (None, None) => {
                summary.rate_source = Some("default (no 0xC1 in the recording)".into());
                100
            }
        };
        *rate = Some(r);
        *pipe = Some(AwindaPipeline::new(r, orientation));
    }
    let Some(p) = pipe.as_mut() else {
        return Ok(());
    };
    let (estimates, samples) = p.push_snapshot(d);
    for s in samples {
        let id = s.device_id;
        let ch = cap.channel::<pb::MtwImu>(&format!("/xsens/mtw/{id:08X}/imu"))?;
        cap.write(
            ch,
            d.t_ns,
            &pb::MtwImu {
                monotonic_ns: d.t_ns,
                device_id: id,
                frame: s.frame,
                frames: s.frames,
                dt: s.dt,
                angular_rate: s.angular_rate.to_vec(),
                specific_force: s.specific_force.to_vec(),
                delta_q: s.delta_q.to_vec(),
                delta_v: s.delta_v.to_vec(),
                magnetic_field: s.magnetic_field.map(|m| m.to_vec()).unwrap_or_default(),
                pressure_pa: s.pressure.unwrap_or(0.0),
            },
        )?;
        counts.entry(id).or_default().0 += 1;
    }
    for e in estimates {
        let id = e.device_id;
        let ch = cap.channel::<pb::MtwOrientation>(&format!("/xsens/mtw/{id:08X}/orientation"))?;
        cap.write(
            ch,
            d.t_ns,
            &pb::MtwOrientation {
                device_id: id,
                frame: e.frame,
                age_ns: 0,
                quaternion: e.quaternion.to_vec(),
                euler_rad: e
                    .euler_deg
                    .map(|v| v.map(f64::to_radians).to_vec())
                    .unwrap_or_default(),
                hand: false,
            },
        )?;
        counts.entry(id).or_default().1 += 1;
    }
    Ok(())
}
