//! Plain entry points for the bridge's CLI (`bridge emulate mti|station`, `bridge read
//! mti|awinda`): option structs and async run functions; the bridge adds clap and printing.

use std::path::PathBuf;
use std::time::Duration;

use super::driver::{
    MtiDriver, MtiDriverConfig, MtiEvent, StationDriver, StationDriverConfig, StationEvent,
};
use super::emulator::{MtiEmulator, MtiEmulatorConfig, MtiProduct};
use super::motion::{HandMotion, OrientationSource};
use super::orientation::{AwindaPipeline, OrientationConfig, OrientationEstimate};
use super::quat;
use super::station_emulator::{RadioModel, StationEmulator, StationEmulatorConfig};

/// Options of `emulate mti`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EmulateMtiOptions {
    /// Stable symlink to the pty slave (e.g. /tmp/xsens-mti).
    pub link: Option<PathBuf>,
    /// Refuse the legacy ReqConfiguration (0x0C) with Error 4, as the Awinda station does.
    pub refuse_legacy_configuration: bool,
    /// Noise seed.
    pub seed: u64,
    /// Which product to be (e.g. `mti-300`, `mti-30`, `mti-3`, `mti-630`); the MTi-300 if
    /// `None`.
    #[serde(default)]
    pub product: Option<String>,
}

/// Options of `emulate station`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EmulateStationOptions {
    /// Stable symlink to the pty slave.
    pub link: Option<PathBuf>,
    /// Number of MTws (1–32).
    pub mtws: usize,
    /// Probability that a live slot is lost.
    pub loss: f64,
    /// Probability that a lost snapshot is never retransmitted.
    pub permanent_loss: f64,
    /// Emulate the USB dongle (AW-DNG2) instead of the station.
    pub dongle: bool,
    /// Noise seed.
    pub seed: u64,
}

/// Runs an MTi emulator until `stop` resolves (e.g. `tokio::signal::ctrl_c()`); `ready`
/// receives the slave path once the pty is open.
pub async fn emulate_mti(
    opts: EmulateMtiOptions,
    ready: impl FnOnce(&std::path::Path),
    stop: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    let base = match opts.product.as_deref() {
        None => MtiEmulatorConfig::default(),
        Some(name) => {
            MtiEmulatorConfig::for_product(MtiProduct::from_name(name).ok_or_else(|| {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    format!(
                        "unknown MTi product {name:?}: give e.g. mti-1/2/3/7/8, mti-10/20/30, \
                         mti-100/200/300, mti-610/620/630/670/680"
                    ),
                )
            })?)
        }
    };
    let cfg = MtiEmulatorConfig {
        answer_legacy_configuration: !opts.refuse_legacy_configuration,
        seed: opts.seed,
        ..base
    };
    let emu = MtiEmulator::spawn(cfg, Box::new(HandMotion::default()), opts.link.as_deref())?;
    ready(emu.slave_path());
    stop.await;
    Ok(())
}

fn station_setup(
    opts: &EmulateStationOptions,
) -> (StationEmulatorConfig, Vec<Box<dyn OrientationSource>>) {
    let n = opts.mtws.clamp(1, 32);
    let mut cfg = StationEmulatorConfig::with_mtws(n);
    cfg.seed = opts.seed;
    cfg.radio = RadioModel {
        loss: opts.loss.clamp(0.0, 1.0),
        permanent_loss: opts.permanent_loss.clamp(0.0, 1.0),
        ..Default::default()
    };
    if opts.dongle {
        cfg.device_id = 0x0121_0ABC;
        cfg.product_code = "AW-DNG2".into();
    }
    let sources = (0..n)
        .map(|i| {
            Box::new(HandMotion {
                phase: 0.7 * i as f64,
                base: quat::from_zyx(0.0, 0.0, 0.3 * i as f64),
                ..Default::default()
            }) as Box<dyn OrientationSource>
        })
        .collect();
    (cfg, sources)
}

/// The recording a station emulator with hand-motion MTws produces in `seconds` at `rate`
/// (one 0x98 log block per second), as `bridge emulate mtw --write-mtb` writes it.
pub fn synthesize_station_recording(
    opts: &EmulateStationOptions,
    rate: u16,
    seconds: f64,
) -> super::recording::Synthesized {
    let (cfg, sources) = station_setup(opts);
    let frames = (seconds.clamp(0.0, 86_400.0) * f64::from(rate)) as u32;
    super::recording::synthesize_station(cfg, sources, rate, frames, u32::from(rate.max(1)))
}

/// Runs a station emulator with hand-motion MTws until `stop` resolves.
pub async fn emulate_station(
    opts: EmulateStationOptions,
    ready: impl FnOnce(&std::path::Path),
    stop: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    let (cfg, sources) = station_setup(&opts);
    let emu = StationEmulator::spawn(cfg, sources, opts.link.as_deref())?;
    ready(emu.slave_path());
    stop.await;
    Ok(())
}

/// Reads an MTi, handing every event to `sink` until it returns `false` or `max_samples`
/// samples were delivered.
pub async fn read_mti(
    cfg: MtiDriverConfig,
    max_samples: Option<u64>,
    mut sink: impl FnMut(&MtiEvent) -> bool,
) {
    let mut d = MtiDriver::spawn(cfg);
    let mut n = 0u64;
    while let Some(e) = d.next().await {
        if matches!(e, MtiEvent::Sample(_)) {
            n += 1;
        }
        if !sink(&e) || max_samples.is_some_and(|m| n >= m) {
            break;
        }
    }
}

/// What `read awinda` reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum AwindaOutput {
    /// A station event other than data.
    Event(StationEvent),
    /// A live orientation estimate.
    Estimate(OrientationEstimate),
}

/// Reads an Awinda station and runs the orientation pipeline; calibrates (paper A eq. 18)
/// `calibrate_after` after measurement starts. Stops cleanly after `max_estimates`
/// estimates or when `sink` returns `false`.
pub async fn read_awinda(
    cfg: StationDriverConfig,
    orientation: OrientationConfig,
    calibrate_after: Option<Duration>,
    max_estimates: Option<u64>,
    mut sink: impl FnMut(&AwindaOutput) -> bool,
) {
    let mut d = StationDriver::spawn(cfg);
    let mut pipe: Option<AwindaPipeline> = None;
    let mut calibrate_at = None;
    let mut n = 0u64;
    let mut stopping = false;
    while let Some(e) = d.next().await {
        match e {
            StationEvent::Data(data) => {
                let Some(p) = pipe.as_mut() else { continue };
                if calibrate_at
                    .is_some_and(|t: tokio::time::Instant| t <= tokio::time::Instant::now())
                {
                    p.calibrate();
                    calibrate_at = None;
                }
                for est in p.push(&data) {
                    n += 1;
                    let more = sink(&AwindaOutput::Estimate(est));
                    if (!more || max_estimates.is_some_and(|m| n >= m)) && !stopping {
                        stopping = true;
                        d.stop();
                    }
                }
            }
            StationEvent::Measuring { update_rate } => {
                pipe = Some(AwindaPipeline::new(update_rate, orientation));
                calibrate_at = calibrate_after.map(|d| tokio::time::Instant::now() + d);
                sink(&AwindaOutput::Event(e));
            }
            StationEvent::Stopped => {
                sink(&AwindaOutput::Event(e));
                break;
            }
            other => {
                if !sink(&AwindaOutput::Event(other)) && !stopping {
                    stopping = true;
                    d.stop();
                }
            }
        }
    }
}
