//! `bridge emulate mti|mtw` and `bridge read mti|awinda`: clap front-ends of the Xsens
//! emulators and drivers in `drivers::xsens::cli`, printing one JSON line per sample on
//! standard output and the statistics on standard error at the end.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use drivers::xsens::cli::{self, AwindaOutput, EmulateMtiOptions, EmulateStationOptions};
use drivers::xsens::driver::{MtiDriverConfig, MtiEvent, StationDriverConfig};
use drivers::xsens::orientation::OrientationConfig;
use drivers::xsens::quat;

/// Options of `bridge emulate mti`.
#[derive(Debug, Args)]
pub struct MtiEmulateArgs {
    /// Stable symlink to the pty slave (e.g. /tmp/xsens-mti).
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Refuse the legacy ReqConfiguration (0x0C) with Error 4, as the Awinda station does.
    #[arg(long)]
    pub refuse_legacy_config: bool,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Which Awinda master `bridge emulate mtw` plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MasterMode {
    /// The Awinda station.
    Station,
    /// The Awinda USB dongle (AW-DNG2).
    Dongle,
}

/// Options of `bridge emulate mtw`.
#[derive(Debug, Args)]
pub struct MtwEmulateArgs {
    /// Station or dongle.
    #[arg(long, value_enum, default_value = "station")]
    pub mode: MasterMode,
    /// Number of MTws (1–32).
    #[arg(long, default_value_t = 1)]
    pub mtws: usize,
    /// Probability that a live slot is lost.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Probability that a lost snapshot is never retransmitted.
    #[arg(long, default_value_t = 0.0)]
    pub permanent_loss: f64,
    /// Stable symlink to the pty slave.
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn announce(what: &str, link: Option<&std::path::Path>, slave: &std::path::Path) {
    match link {
        Some(l) => eprintln!(
            "{what} emulator on {} (link {}); Ctrl-C stops it",
            slave.display(),
            l.display()
        ),
        None => eprintln!("{what} emulator on {}; Ctrl-C stops it", slave.display()),
    }
}

async fn ctrl_c() {
    if tokio::signal::ctrl_c().await.is_err() {
        // No signal handler: run until killed.
        std::future::pending::<()>().await;
    }
}

/// Runs `bridge emulate mti` until Ctrl-C.
pub fn run_emulate_mti(args: MtiEmulateArgs) -> anyhow::Result<()> {
    let opts = EmulateMtiOptions {
        link: args.link.clone(),
        refuse_legacy_configuration: args.refuse_legacy_config,
        seed: args.seed,
    };
    let link = args.link;
    tokio::runtime::Runtime::new()?
        .block_on(cli::emulate_mti(
            opts,
            |p| announce("MTi", link.as_deref(), p),
            ctrl_c(),
        ))
        .context("MTi emulator")?;
    eprintln!("MTi emulator: stopped");
    Ok(())
}

/// Runs `bridge emulate mtw` (an Awinda station or dongle with MTws) until Ctrl-C.
pub fn run_emulate_mtw(args: MtwEmulateArgs) -> anyhow::Result<()> {
    let opts = EmulateStationOptions {
        link: args.link.clone(),
        mtws: args.mtws,
        loss: args.loss,
        permanent_loss: args.permanent_loss,
        dongle: args.mode == MasterMode::Dongle,
        seed: args.seed,
    };
    let what = match args.mode {
        MasterMode::Station => format!("Awinda station ({} MTw)", args.mtws.clamp(1, 32)),
        MasterMode::Dongle => format!("Awinda dongle ({} MTw)", args.mtws.clamp(1, 32)),
    };
    let link = args.link;
    tokio::runtime::Runtime::new()?
        .block_on(cli::emulate_station(
            opts,
            |p| announce(&what, link.as_deref(), p),
            ctrl_c(),
        ))
        .context("Awinda emulator")?;
    eprintln!("Awinda emulator: stopped");
    Ok(())
}

/// What `bridge read` reads.
#[derive(Debug, Subcommand)]
pub enum ReadTarget {
    /// An MTi-class device (MTi-1/10/100/300/600) over Xbus serial.
    Mti(ReadMtiArgs),
    /// An Awinda station or dongle with MTws, through the orientation pipeline.
    Awinda(ReadAwindaArgs),
}

/// Options of `bridge read mti`.
#[derive(Debug, Args)]
pub struct ReadMtiArgs {
    /// Serial port (or emulator link).
    #[arg(long)]
    pub port: String,
    /// Baud rate.
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// Output rate in Hz (must divide the device clock, 400 Hz on MTi-100/300).
    #[arg(long, default_value_t = 100)]
    pub rate: u16,
    /// Stop after this many samples (default: until Ctrl-C).
    #[arg(long)]
    pub count: Option<u64>,
}

/// Options of `bridge read awinda`.
#[derive(Debug, Args)]
pub struct ReadAwindaArgs {
    /// Serial port (or emulator link).
    #[arg(long)]
    pub port: String,
    /// Baud rate.
    #[arg(long, default_value_t = 921_600)]
    pub baud: u32,
    /// Radio channel 11–25.
    #[arg(long, default_value_t = 19)]
    pub channel: u8,
    /// MTws to wait for.
    #[arg(long, default_value_t = 1)]
    pub mtws: usize,
    /// Requested update rate (Hz); default: the maximum for the MTws that joined.
    #[arg(long)]
    pub rate: Option<u16>,
    /// Calibrate (paper A eq. 18) this many seconds after measurement starts.
    #[arg(long)]
    pub calibrate_after: Option<f64>,
    /// Seconds to wait for the MTws to join.
    #[arg(long, default_value_t = 10.0)]
    pub join_timeout: f64,
    /// Stop after this many orientation estimates in total (default: until Ctrl-C).
    #[arg(long)]
    pub count: Option<u64>,
    /// Fuse the magnetometer.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub magnetometer: bool,
}

/// One `bridge read mti` output line.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtiLine {
    /// Host monotonic time, ns since the driver started.
    pub t_ns: u64,
    /// Packet counter, if sent.
    pub packet_counter: Option<u16>,
    /// Sensor to earth quaternion (w, x, y, z).
    pub quaternion: Option<[f64; 4]>,
    /// Paper A's (α, β, γ) in degrees with R = R_z(γ) R_y(β) R_x(α), from the quaternion.
    pub euler_deg: Option<[f64; 3]>,
    /// The device's own Euler output (degrees), if configured.
    pub device_euler_deg: Option<[f64; 3]>,
    /// Packets the driver saw missing before this one.
    pub missed_before: u32,
}

/// One `bridge read awinda` output line.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AwindaLine {
    /// MTw device id.
    pub device_id: u32,
    /// Extended frame number.
    pub frame: i64,
    /// Host reception time (ns).
    pub t_ns: u64,
    /// Sensor to earth quaternion (w, x, y, z) after heading reset.
    pub quaternion: [f64; 4],
    /// Absolute (α, β, γ) in degrees of `quaternion`, R = R_z(γ) R_y(β) R_x(α).
    pub euler_deg: [f64; 3],
    /// Paper A's o_h = (α, β, γ) in degrees relative to the calibration pose, once calibrated.
    pub relative_euler_deg: Option<[f64; 3]>,
}

/// Statistics printed at the end of `bridge read`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReadStats {
    /// Samples (MTi) or estimates (Awinda) printed.
    pub samples: u64,
    /// Seconds from the first to the last sample.
    pub seconds: f64,
    /// Mean sample rate per device (Hz).
    pub rate_hz: f64,
    /// Packets reported missing (MTi packet counter gaps).
    pub missed: u64,
    /// Frame-number gaps per MTw (Awinda).
    pub frame_gaps: BTreeMap<u32, u64>,
    /// Samples per device id (Awinda).
    pub per_device: BTreeMap<u32, u64>,
    /// Disconnections seen.
    pub disconnects: u64,
}

fn deg(v: [f64; 3]) -> [f64; 3] {
    v.map(f64::to_degrees)
}

fn print_line<T: serde::Serialize>(line: &T) -> bool {
    match serde_json::to_string(line) {
        Ok(s) => {
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            writeln!(out, "{s}").and_then(|()| out.flush()).is_ok()
        }
        Err(_) => true,
    }
}

/// Runs `bridge read mti|awinda` until `--count` or Ctrl-C; returns the statistics.
pub fn run_read(target: ReadTarget) -> anyhow::Result<ReadStats> {
    let rt = tokio::runtime::Runtime::new()?;
    let stats = match target {
        ReadTarget::Mti(a) => rt.block_on(read_mti(a)),
        ReadTarget::Awinda(a) => rt.block_on(read_awinda(a)),
    };
    eprintln!("stats: {}", serde_json::to_string(&stats)?);
    Ok(stats)
}

fn finish_rate(stats: &mut ReadStats, first: Option<u64>, last: Option<u64>, devices: usize) {
    if let (Some(f), Some(l)) = (first, last) {
        stats.seconds = l.saturating_sub(f) as f64 * 1e-9;
        if stats.seconds > 0.0 && stats.samples > 1 {
            let per_device = stats.samples as f64 / devices.max(1) as f64;
            stats.rate_hz = (per_device - 1.0).max(0.0) / stats.seconds;
        }
    }
}

async fn read_mti(a: ReadMtiArgs) -> ReadStats {
    let mut cfg = MtiDriverConfig::new(a.port);
    cfg.baud = a.baud;
    cfg.rate_hz = a.rate;
    let mut stats = ReadStats::default();
    let (mut first, mut last) = (None, None);
    let started = Instant::now();
    let read = cli::read_mti(cfg, a.count, |e| match e {
        MtiEvent::Sample(s) => {
            stats.samples += 1;
            stats.missed += u64::from(s.missed_before);
            first.get_or_insert(s.t_ns);
            last = Some(s.t_ns);
            print_line(&MtiLine {
                t_ns: s.t_ns,
                packet_counter: s.packet_counter,
                quaternion: s.quaternion,
                euler_deg: s.quaternion.map(|q| deg(quat::to_zyx(q))),
                device_euler_deg: s.euler_deg,
                missed_before: s.missed_before,
            })
        }
        MtiEvent::Connected(info) => {
            eprintln!(
                "connected after {:.2} s: {}",
                started.elapsed().as_secs_f64(),
                serde_json::to_string(info).unwrap_or_default()
            );
            true
        }
        MtiEvent::Disconnected { reason } => {
            stats.disconnects += 1;
            eprintln!("disconnected: {reason}");
            true
        }
    });
    tokio::select! {
        () = read => {}
        () = ctrl_c() => {}
    }
    finish_rate(&mut stats, first, last, 1);
    stats
}

async fn read_awinda(a: ReadAwindaArgs) -> ReadStats {
    let mut cfg = StationDriverConfig::new(a.port);
    cfg.baud = a.baud;
    cfg.channel = a.channel;
    cfg.mtws = a.mtws;
    cfg.update_rate = a.rate;
    cfg.join_timeout = Duration::from_secs_f64(a.join_timeout.clamp(0.0, 3600.0));
    let orientation = OrientationConfig {
        use_magnetometer: a.magnetometer,
        ..OrientationConfig::default()
    };
    let calibrate_after = a
        .calibrate_after
        .map(|s| Duration::from_secs_f64(s.clamp(0.0, 1e6)));
    let mut stats = ReadStats::default();
    let (mut first, mut last) = (None, None);
    let mut last_frame: BTreeMap<u32, i64> = BTreeMap::new();
    let mut devices = 1usize;
    let read = cli::read_awinda(
        cfg,
        orientation,
        calibrate_after,
        a.count,
        |out| match out {
            AwindaOutput::Estimate(e) => {
                stats.samples += 1;
                *stats.per_device.entry(e.device_id).or_default() += 1;
                if let Some(prev) = last_frame.insert(e.device_id, e.frame)
                    && e.frame > prev + 1
                {
                    *stats.frame_gaps.entry(e.device_id).or_default() +=
                        (e.frame - prev - 1) as u64;
                }
                first.get_or_insert(e.t_ns);
                last = Some(e.t_ns);
                print_line(&AwindaLine {
                    device_id: e.device_id,
                    frame: e.frame,
                    t_ns: e.t_ns,
                    quaternion: e.quaternion,
                    euler_deg: deg(quat::to_zyx(e.quaternion)),
                    relative_euler_deg: e.euler_deg,
                })
            }
            AwindaOutput::Event(ev) => {
                if let drivers::xsens::driver::StationEvent::MtwsJoined(ids) = ev {
                    devices = ids.len().max(1);
                }
                if matches!(
                    ev,
                    drivers::xsens::driver::StationEvent::Disconnected { .. }
                ) {
                    stats.disconnects += 1;
                }
                eprintln!("{}", serde_json::to_string(ev).unwrap_or_default());
                true
            }
        },
    );
    tokio::select! {
        () = read => {}
        () = ctrl_c() => {}
    }
    finish_rate(&mut stats, first, last, devices);
    stats
}
