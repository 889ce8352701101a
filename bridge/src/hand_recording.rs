//! A recorded hand drives the handover world: `bridge demo handover --hand-recording
//! REC.mcap [--hand-mtw ID]` loads one MTw's orientation from a capture written by `bridge
//! import` (`/xsens/mtw/<ID>/orientation`, `hrc.capture.v1.MtwOrientation`: VQF's sensor →
//! ENU quaternion) and the world's operator turns its hand as the recording did
//! ([`hil_tests::world::hand_replay`]): relative to the recording's first sample, which is the
//! calibration pose (R_h^b = R_calib · R(t₀)ᵀ R(t₀ + τ)), from the start of the operator's
//! script (τ = 0, when the bridge has calibrated), holding the last sample once the recording
//! ends. Reach, grasp and place positions keep the script.
//!
//! Sample times are the MTw frame numbers over the import's update rate (`/xsens/import_summary`),
//! which stay exact across radio gaps; without a summary the messages' log times. A file that
//! is not an MCAP capture, cannot be read to its end, has no orientation channel, lacks the
//! MTw asked for, or holds a sample that cannot be replayed is a [`HandRecordingError`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use hil_tests::plug::{HandoverTruth, HandoverWorldConfig};
use hil_tests::world::hand_replay::{HandOrientationReplay, ReplayError};
use prost::Message as _;
use serde::Serialize;

use crate::capture::pb;

/// Schema of the orientation channels `bridge import` writes.
pub const ORIENTATION_SCHEMA: &str = "hrc.capture.v1.MtwOrientation";

/// How the replay is aligned, as the report says it.
pub const ALIGNMENT: &str = "relative to the recording's first sample (= the calibration pose, \
     R_h^b = R_calib·R(t0)ᵀR(t0+τ)), from the script's start; the last sample is held after the end";

/// Why a recording cannot drive the world.
#[derive(Debug, thiserror::Error)]
pub enum HandRecordingError {
    /// The file could not be read.
    #[error("hand recording {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// No MCAP magic at the start (an `.mtb` needs `bridge import` first).
    #[error(
        "hand recording {path}: not an MCAP file (convert an .mtb with `bridge import REC.mtb --out REC.mcap`)"
    )]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP records are damaged or cut.
    #[error("hand recording {path}: malformed MCAP after {messages} message(s): {detail}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Messages read before the damage.
        messages: u64,
        /// What the reader said.
        detail: String,
    },
    /// No `/xsens/mtw/<ID>/orientation` channel.
    #[error(
        "hand recording {path}: no MTw orientation channel (/xsens/mtw/<ID>/orientation) among {messages} message(s); is it an Awinda import?"
    )]
    NoOrientation {
        /// The file.
        path: PathBuf,
        /// Messages in the file.
        messages: u64,
    },
    /// `--hand-mtw` is not a hexadecimal device id.
    #[error("--hand-mtw {0:?} is not an MTw device id (hexadecimal, e.g. 00B41000)")]
    BadMtwId(String),
    /// The MTw asked for is not in the recording.
    #[error("hand recording {path}: no MTw {wanted:08X}; it has {}", available.join(", "))]
    UnknownMtw {
        /// The file.
        path: PathBuf,
        /// The id asked for.
        wanted: u32,
        /// The ids it has (8 hex digits).
        available: Vec<String>,
    },
    /// A message that is not an `MtwOrientation`.
    #[error("hand recording {path}: {topic} message {index}: {detail}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// Index of the message on it.
        index: usize,
        /// The decode error.
        detail: String,
    },
    /// A sample that cannot be replayed (no quaternion, not unit, time not increasing).
    #[error("hand recording {path}: {topic}: {source}")]
    Sample {
        /// The file.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// Why.
        source: ReplayError,
    },
}

/// How the MTw was chosen.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MtwChoice {
    /// `--hand-mtw`.
    Asked,
    /// The recording has one MTw.
    Only,
    /// The lowest id of several (no `--hand-mtw`).
    FirstOf(usize),
}

/// One MTw's orientation from a recording, ready to drive the world.
#[derive(Debug, Clone)]
pub struct HandRecording {
    /// The file.
    pub path: PathBuf,
    /// The MTw used.
    pub mtw_id: u32,
    /// How it was chosen.
    pub choice: MtwChoice,
    /// Every MTw with an orientation channel (8 hex digits).
    pub available: Vec<String>,
    /// "frame numbers at N Hz" or "log times".
    pub time_base: String,
    /// The replay.
    pub replay: Arc<HandOrientationReplay>,
}

fn parse_mtw_id(text: &str) -> Result<u32, HandRecordingError> {
    let t = text.trim();
    let hex = t
        .strip_prefix("0x")
        .or_else(|| t.strip_prefix("0X"))
        .unwrap_or(t);
    u32::from_str_radix(hex, 16).map_err(|_| HandRecordingError::BadMtwId(text.to_owned()))
}

/// The MTw id of an orientation topic `/xsens/mtw/<8 hex>/orientation`.
fn topic_mtw(topic: &str) -> Option<u32> {
    let id = topic
        .strip_prefix("/xsens/mtw/")?
        .strip_suffix("/orientation")?;
    (id.len() == 8)
        .then(|| u32::from_str_radix(id, 16).ok())
        .flatten()
}

impl HandRecording {
    /// Loads the hand MTw's orientation of `path`: the MTw `mtw` (hexadecimal id), else the
    /// only one, else the lowest id.
    pub fn load(path: &Path, mtw: Option<&str>) -> Result<Self, HandRecordingError> {
        let wanted = mtw.map(parse_mtw_id).transpose()?;
        let bytes = std::fs::read(path).map_err(|source| HandRecordingError::Read {
            path: path.to_owned(),
            source,
        })?;
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(HandRecordingError::NotMcap {
                path: path.to_owned(),
            });
        }
        let malformed = |messages: u64, detail: String| HandRecordingError::Malformed {
            path: path.to_owned(),
            messages,
            detail,
        };
        let stream = mcap::MessageStream::new(&bytes).map_err(|e| malformed(0, e.to_string()))?;
        // Raw messages per MTw: (log time, payload); the import's update rate.
        let mut channels: BTreeMap<u32, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
        let mut rate_hz = 0u32;
        let mut messages = 0u64;
        for m in stream {
            let m = m.map_err(|e| malformed(messages, e.to_string()))?;
            messages += 1;
            let schema = m.channel.schema.as_ref().map(|s| s.name.as_str());
            if let Some(id) = topic_mtw(&m.channel.topic)
                && schema == Some(ORIENTATION_SCHEMA)
            {
                channels
                    .entry(id)
                    .or_default()
                    .push((m.log_time, m.data.to_vec()));
            } else if m.channel.topic == "/xsens/import_summary"
                && let Ok(s) = pb::XsensImportSummary::decode(&m.data[..])
            {
                rate_hz = s.update_rate_hz;
            }
        }
        let available: Vec<String> = channels.keys().map(|id| format!("{id:08X}")).collect();
        let (mtw_id, choice) = match (wanted, channels.len()) {
            (_, 0) => {
                return Err(HandRecordingError::NoOrientation {
                    path: path.to_owned(),
                    messages,
                });
            }
            (Some(id), _) if channels.contains_key(&id) => (id, MtwChoice::Asked),
            (Some(id), _) => {
                return Err(HandRecordingError::UnknownMtw {
                    path: path.to_owned(),
                    wanted: id,
                    available,
                });
            }
            (None, 1) => (*channels.keys().next().unwrap_or(&0), MtwChoice::Only),
            (None, n) => (*channels.keys().next().unwrap_or(&0), MtwChoice::FirstOf(n)),
        };
        let topic = format!("/xsens/mtw/{mtw_id:08X}/orientation");
        let raw = channels.remove(&mtw_id).unwrap_or_default();
        let mut samples = Vec::with_capacity(raw.len());
        // Times from the first sample, so that large frame numbers keep their precision.
        let mut first: Option<(i64, u64)> = None;
        for (index, (log_time, data)) in raw.iter().enumerate() {
            let o =
                pb::MtwOrientation::decode(&data[..]).map_err(|e| HandRecordingError::Decode {
                    path: path.to_owned(),
                    topic: topic.clone(),
                    index,
                    detail: e.to_string(),
                })?;
            let q: [f64; 4] = match o.quaternion.as_slice() {
                [w, x, y, z] => [*w, *x, *y, *z],
                other => {
                    return Err(HandRecordingError::Decode {
                        path: path.to_owned(),
                        topic: topic.clone(),
                        index,
                        detail: format!("{} quaternion components, not 4", other.len()),
                    });
                }
            };
            let (frame0, log0) = *first.get_or_insert((o.frame, *log_time));
            let t = if rate_hz > 0 {
                o.frame.wrapping_sub(frame0) as f64 / f64::from(rate_hz)
            } else {
                (*log_time as i128 - log0 as i128) as f64 * 1e-9
            };
            samples.push((t, q));
        }
        let replay = HandOrientationReplay::from_samples(&samples).map_err(|source| {
            HandRecordingError::Sample {
                path: path.to_owned(),
                topic: topic.clone(),
                source,
            }
        })?;
        Ok(Self {
            path: path.to_owned(),
            mtw_id,
            choice,
            available,
            time_base: if rate_hz > 0 {
                format!("frame numbers at {rate_hz} Hz")
            } else {
                "log times".to_owned()
            },
            replay: Arc::new(replay),
        })
    }

    /// One line for the operator: which MTw, how chosen, how long.
    pub fn describe(&self) -> String {
        let how = match self.choice {
            MtwChoice::Asked => "--hand-mtw".to_owned(),
            MtwChoice::Only => "the only MTw in it".to_owned(),
            MtwChoice::FirstOf(n) => format!(
                "the first of {n} MTws ({}); choose with --hand-mtw",
                self.available.join(", ")
            ),
        };
        format!(
            "hand recording {}: MTw {:08X} ({how}), {} samples over {:.2} s ({})",
            self.path.display(),
            self.mtw_id,
            self.replay.len(),
            self.replay.duration(),
            self.time_base
        )
    }

    /// `world` with its operator's hand turning as recorded.
    pub fn drive(&self, mut world: HandoverWorldConfig) -> HandoverWorldConfig {
        world.operator.hand_orientation = Some(Arc::clone(&self.replay));
        world
    }

    /// What the demo's report says about the recording, given the world's trace.
    pub fn report(&self, trace: &[HandoverTruth]) -> HandRecordingReport {
        let script_s = trace.last().map_or(0.0, |t| t.script_time);
        let duration = self.replay.duration();
        HandRecordingReport {
            file: self.path.clone(),
            mtw_id: format!("{:08X}", self.mtw_id),
            chosen: self.choice.clone(),
            available: self.available.clone(),
            samples: self.replay.len(),
            duration_s: duration,
            time_base: self.time_base.clone(),
            alignment: ALIGNMENT,
            replayed_s: script_s.min(duration),
            held_last_s: (script_s - duration).max(0.0),
        }
    }
}

/// The recording in the demo's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HandRecordingReport {
    /// The file.
    pub file: PathBuf,
    /// The MTw used (8 hex digits).
    pub mtw_id: String,
    /// How it was chosen.
    pub chosen: MtwChoice,
    /// Every MTw in the recording.
    pub available: Vec<String>,
    /// Orientation samples of that MTw.
    pub samples: usize,
    /// First to last sample (s).
    pub duration_s: f64,
    /// Where the sample times come from.
    pub time_base: String,
    /// How the recording maps onto the world's hand.
    pub alignment: &'static str,
    /// Script time the recording drove the hand (s).
    pub replayed_s: f64,
    /// Script time after its end, the hand holding the last sample (s).
    pub held_last_s: f64,
}

impl HandRecordingReport {
    /// The line in the demo's table.
    pub fn line(&self) -> String {
        let mut s = format!(
            "  hand: recording {}, MTw {} ({} samples, {:.2} s), replayed {:.1} s",
            self.file.display(),
            self.mtw_id,
            self.samples,
            self.duration_s,
            self.replayed_s
        );
        if self.held_last_s > 0.0 {
            s.push_str(&format!(
                ", then its last sample held for {:.1} s",
                self.held_last_s
            ));
        }
        s.push('\n');
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mtw_ids_and_topics() {
        assert_eq!(parse_mtw_id("00B41000").unwrap(), 0x00B4_1000);
        assert_eq!(parse_mtw_id("0x00b41001").unwrap(), 0x00B4_1001);
        assert!(matches!(
            parse_mtw_id("hand"),
            Err(HandRecordingError::BadMtwId(_))
        ));
        assert_eq!(
            topic_mtw("/xsens/mtw/00B41002/orientation"),
            Some(0x00B4_1002)
        );
        assert_eq!(topic_mtw("/xsens/mtw/00B41002/imu"), None);
        assert_eq!(topic_mtw("/xsens/mtw/B41002/orientation"), None);
    }
}
