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
    /// The product to emulate, with its family's limits: mti-1/2/3/7/8 (1-series), mti-10/20/30
    /// (10-series), mti-100/200/300 (100-series), mti-610/620/630/670/680 (600-series).
    #[arg(long, default_value = "mti-300")]
    pub product: String,
    /// Instead of serving a pty: write a recording (raw Xbus bytes as in an MT Manager `.mtb`,
    /// with a 0x98 log block every 1000 packets) of `--packets` packets to this file and exit.
    #[arg(long)]
    pub write_mtb: Option<PathBuf>,
    /// With `--write-mtb`: packets to record.
    #[arg(long, default_value_t = 2000)]
    pub packets: u32,
    /// With `--write-mtb`: the output configuration (syntax of `bridge read mti --output`).
    #[arg(long, default_value = "acc@2000,gyr@2000,quat@400")]
    pub output: String,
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
    /// Instead of serving a pty: write a recording (raw Xbus bytes as in an MT Manager `.mtb`,
    /// with a 0x98 log block every second) of `--seconds` to this file and exit.
    #[arg(long)]
    pub write_mtb: Option<PathBuf>,
    /// With `--write-mtb`: seconds to record.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// With `--write-mtb`: update rate (Hz).
    #[arg(long, default_value_t = 100)]
    pub rate: u16,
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

/// Runs `bridge emulate mti` until Ctrl-C (or writes a recording with `--write-mtb`).
pub fn run_emulate_mti(args: MtiEmulateArgs) -> anyhow::Result<()> {
    if let Some(path) = &args.write_mtb {
        let product = drivers::xsens::emulator::MtiProduct::from_name(&args.product)
            .ok_or_else(|| anyhow::anyhow!("unknown MTi product {:?}", args.product))?;
        let cfg = drivers::xsens::emulator::MtiEmulatorConfig {
            seed: args.seed,
            answer_legacy_configuration: !args.refuse_legacy_config,
            ..drivers::xsens::emulator::MtiEmulatorConfig::for_product(product)
        };
        let outputs = drivers::xsens::driver::parse_outputs(&args.output)
            .map_err(|e| anyhow::anyhow!("--output: {e}"))?;
        let rec = drivers::xsens::recording::synthesize_mti(
            cfg,
            Box::new(drivers::xsens::motion::HandMotion::default()),
            &outputs,
            args.packets,
            1000,
        );
        std::fs::write(path, &rec.bytes).with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "wrote {} ({} frames, {} bytes)",
            path.display(),
            rec.frames.len(),
            rec.bytes.len()
        );
        return Ok(());
    }
    let opts = EmulateMtiOptions {
        link: args.link.clone(),
        refuse_legacy_configuration: args.refuse_legacy_config,
        seed: args.seed,
        product: Some(args.product.clone()),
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

/// Runs `bridge emulate mtw` (an Awinda station or dongle with MTws) until Ctrl-C (or writes
/// a recording with `--write-mtb`).
pub fn run_emulate_mtw(args: MtwEmulateArgs) -> anyhow::Result<()> {
    if let Some(path) = &args.write_mtb {
        let rec = cli::synthesize_station_recording(
            &EmulateStationOptions {
                link: None,
                mtws: args.mtws,
                loss: args.loss,
                permanent_loss: args.permanent_loss,
                dongle: args.mode == MasterMode::Dongle,
                seed: args.seed,
            },
            args.rate,
            args.seconds,
        );
        std::fs::write(path, &rec.bytes).with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "wrote {} ({} frames, {} bytes)",
            path.display(),
            rec.frames.len(),
            rec.bytes.len()
        );
        return Ok(());
    }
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

/// Exit code of `bridge read` when the device never answered within `--start-timeout`.
pub const EXIT_START_TIMEOUT: u8 = 3;

/// Options of `bridge read`: a device (subcommand) or a recording (`--file`).
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_required = false)]
pub struct ReadArgs {
    /// A recording to stream instead of a device: an MT Manager / XDA `.mtb` file or raw
    /// Xbus bytes; one JSON line per message, counts on standard error.
    #[arg(long)]
    pub file: Option<PathBuf>,
    /// An MTi's serial port: the same as `bridge read mti --port P` (with `--output`,
    /// `--start-timeout`, `--count`).
    #[arg(long, conflicts_with = "file")]
    pub port: Option<String>,
    /// With `--port`: the outputs (syntax of `bridge read mti --output`).
    #[arg(long, requires = "port")]
    pub output: Option<String>,
    /// With `--port`: seconds to keep trying before giving up with exit code 3 (0: forever).
    #[arg(long, requires = "port", default_value_t = 10.0)]
    pub start_timeout: f64,
    /// Stop after this many messages (`--file`) or samples (`--port`).
    #[arg(long)]
    pub count: Option<u64>,
    /// The device to read.
    #[command(subcommand)]
    pub target: Option<ReadTarget>,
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
    /// Output rate in Hz of the default outputs (quaternion, Euler, acceleration, rate of
    /// turn, magnetic field); ignored with `--output`.
    #[arg(long, default_value_t = 100)]
    pub rate: u16,
    /// Outputs to configure instead: `NAME[:PRECISION][:FRAME][@RATE],…`, e.g.
    /// `acc@2000,gyr@2000,quat@400` or `quat:f64:ned@100,dv@400,baro@50`. Names: counter,
    /// stf, stc, utc, temp, quat, matrix, euler, baro, dv, acc, freeacc, acchr, gyr, dq, gyrhr,
    /// mag, statusbyte, status, deviceid, locationid; precision f32|fp1220|fp1632|f64; frame
    /// enu|ned|nwu; rate in Hz or max (default: every packet).
    #[arg(long)]
    pub output: Option<String>,
    /// Seconds to keep trying to open and configure the device before giving up with exit
    /// code 3 (0: retry forever).
    #[arg(long, default_value_t = 10.0)]
    pub start_timeout: f64,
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
    /// With `--output`: every item of the message (name, XDI, values, precision, frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub items: Option<Vec<serde_json::Value>>,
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
    /// The driver gave up at its start timeout (exit code 3).
    #[serde(default)]
    pub start_timeout: bool,
}

impl ReadStats {
    /// Exit code of `bridge read`: 0 when samples were printed, [`EXIT_START_TIMEOUT`] when the
    /// device never answered within the start timeout, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        if self.samples > 0 {
            0
        } else if self.start_timeout {
            EXIT_START_TIMEOUT
        } else {
            1
        }
    }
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

/// Runs `bridge read --file`, `bridge read mti|awinda` until `--count` or Ctrl-C; returns the
/// statistics.
pub fn run_read(args: ReadArgs) -> anyhow::Result<ReadStats> {
    if let Some(file) = &args.file {
        let summary = crate::xsens_import::read_file(file, args.count)?;
        eprintln!("{}", summary.text());
        eprintln!("stats: {}", serde_json::to_string(&summary)?);
        return Ok(ReadStats {
            samples: summary.framing.frames,
            ..ReadStats::default()
        });
    }
    let target = match (args.target, args.port) {
        (Some(t), _) => Some(t),
        (None, Some(port)) => Some(ReadTarget::Mti(ReadMtiArgs {
            port,
            baud: 115_200,
            rate: 100,
            output: args.output,
            start_timeout: args.start_timeout,
            count: args.count,
        })),
        (None, None) => None,
    };
    let Some(target) = target else {
        anyhow::bail!(
            "bridge read needs a device (`bridge read mti --port P`, `bridge read awinda --port P`) \
             or a recording (`bridge read --file REC.mtb`)"
        );
    };
    let rt = tokio::runtime::Runtime::new()?;
    let stats = match target {
        ReadTarget::Mti(a) => rt.block_on(read_mti(a))?,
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

async fn read_mti(a: ReadMtiArgs) -> anyhow::Result<ReadStats> {
    let mut cfg = MtiDriverConfig::new(a.port);
    cfg.baud = a.baud;
    cfg.rate_hz = a.rate;
    let explicit = a.output.is_some();
    if let Some(spec) = &a.output {
        cfg.output = Some(
            drivers::xsens::driver::parse_outputs(spec)
                .map_err(|e| anyhow::anyhow!("--output: {e}"))?,
        );
    }
    if a.start_timeout > 0.0 {
        cfg.timing.start_timeout = Some(Duration::from_secs_f64(a.start_timeout.min(1e6)));
    }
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
                items: explicit.then(|| s.items.iter().map(crate::decode::item_json).collect()),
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
            if reason.starts_with(drivers::xsens::driver::START_TIMEOUT_REASON) {
                stats.start_timeout = true;
                eprintln!("error: {reason}");
            } else if stats.disconnects == 1 || !reason.starts_with("serial port") {
                eprintln!("disconnected: {reason}");
            }
            true
        }
    });
    tokio::select! {
        () = read => {}
        () = ctrl_c() => {}
    }
    finish_rate(&mut stats, first, last, 1);
    Ok(stats)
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
