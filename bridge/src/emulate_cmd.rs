//! `bridge emulate franka|netft|sawyer`: runs one device emulator until Ctrl-C — the Franka
//! robot (arm on TCP 1337 + UDP, optionally the hand on TCP 1338), the ATI Net F/T, or the
//! Sawyer behind the project's UDP interface (`crate::emulate_sensors`).
//! `bridge emulate all --config FILE`: every emulator a `bridge run` configuration talks to, in
//! one process, on the emulated world (for transport: the Sawyer and the Net F/T on
//! `hil_tests::plug::TransportWorld`, see [`crate::experiment::transport::demo::start_transport_emulators`]; for the
//! handover: the Franka with its Hand and the Awinda station with the hand MTw on
//! `hil_tests::plug::HandoverWorld`, see [`crate::experiment::handover::demo::start_handover_emulators`]).

use std::net::IpAddr;

use clap::{Args, Subcommand};
use drivers::franka::faults::FaultConfig;
use drivers::franka::gripper_server::GripperServerConfig;
use drivers::franka::gripper_sim::HandConfig;
use drivers::franka::{AcceptVersion, EmulatorConfig};

/// Which device to emulate.
#[derive(Debug, Subcommand)]
pub enum EmulateTarget {
    /// Franka arm (FCI v5/v10) and, with --gripper, the Franka Hand.
    Franka(FrankaArgs),
    /// ATI Net F/T (UDP RDT, TCP 49151, HTTP).
    Netft(crate::emulate_sensors::NetftEmulateArgs),
    /// Rethink Sawyer behind the project's UDP interface.
    Sawyer(crate::emulate_sensors::SawyerEmulateArgs),
    /// Xsens MTi-class device on a pseudo-terminal (Xbus serial).
    Mti(crate::xsens_cmd::MtiEmulateArgs),
    /// Xsens Awinda station or dongle with MTws on a pseudo-terminal (Xbus serial).
    Mtw(crate::xsens_cmd::MtwEmulateArgs),
    /// Every device of a `bridge run` configuration, on the emulated world (transport: the
    /// Sawyer and the Net F/T, with the guiding hand; handover: the Franka with its Hand and
    /// the Awinda station, with the handover partner), at the configuration's addresses.
    All(AllArgs),
}

/// Options of `bridge emulate all`.
#[derive(Debug, Clone, Args)]
pub struct AllArgs {
    /// The `bridge run` configuration whose devices to emulate.
    #[arg(long)]
    pub config: std::path::PathBuf,
    /// Duration of the operator's path in s (default 120; the hand grips 1 s after the first
    /// velocity command).
    #[arg(long)]
    pub path_seconds: Option<f64>,
    /// Seed of the operator's tremor and the sensor noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

/// Runs the emulators of `args.config` until Ctrl-C or `--duration`; prints their counters and
/// the world's phase as JSON.
pub fn run_all(args: &AllArgs) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let loaded = crate::config::load(&args.config)?;
    let params = match loaded.experiment()? {
        crate::config::Experiment::Handover(h) => return run_all_handover(args, &loaded, h.params),
        crate::config::Experiment::Transport(t) => t.params,
    };
    let world = crate::experiment::transport::demo::transport_world_config(
        params,
        args.path_seconds,
        args.seed,
    )?;
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let emu = crate::experiment::transport::demo::start_transport_emulators(&loaded.config, world, false).await?;
        let mut netft = Vec::new();
        if let Some(n) = &emu.netft {
            netft.push(format!(
                "RDT udp {}, TCP {}, HTTP {}",
                n.rdt_addr(),
                n.tcp_addr(),
                n.http_addr()
            ));
        }
        if let Some(c) = &emu.netft_can {
            netft.push(format!("CAN {} base {:#x}", c.interface(), c.base()));
        }
        eprintln!(
            "emulate all ({}): Sawyer {}, Net F/T {}; the hand grips 1 s after the first velocity command (Ctrl-C to stop)",
            loaded.path,
            emu.sawyer.describe(),
            netft.join(" + "),
        );
        match args.duration {
            Some(s) if s.is_finite() && s >= 0.0 => {
                tokio::select! {
                    () = tokio::time::sleep(std::time::Duration::from_secs_f64(s)) => {}
                    r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C")?,
                }
            }
            Some(s) => anyhow::bail!("--duration must be a non-negative number, got {s}"),
            None => tokio::signal::ctrl_c().await.context("waiting for Ctrl-C")?,
        }
        let phase = emu.world.lock().world.phase();
        println!(
            "{}",
            serde_json::json!({
                "sawyer": emu.sawyer.stats(),
                "netft": emu.netft.as_ref().map(|n| n.stats()),
                "netft_can": emu.netft_can.as_ref().map(|c| {
                    use std::sync::atomic::Ordering::Relaxed;
                    let stats = c.stats();
                    serde_json::json!({
                        "requests": stats.received.load(Relaxed),
                        "frames_sent": stats.sent.load(Relaxed),
                        "malformed": stats.malformed.load(Relaxed),
                    })
                }),
                "world_phase": format!("{phase:?}"),
            })
        );
        Ok(())
    })
}

/// Waits for `--duration` or Ctrl-C.
async fn wait_for_end(duration: Option<f64>) -> anyhow::Result<()> {
    use anyhow::Context as _;
    match duration {
        Some(s) if s.is_finite() && s >= 0.0 => {
            tokio::select! {
                () = tokio::time::sleep(std::time::Duration::from_secs_f64(s)) => {}
                r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C")?,
            }
        }
        Some(s) => anyhow::bail!("--duration must be a non-negative number, got {s}"),
        None => tokio::signal::ctrl_c()
            .await
            .context("waiting for Ctrl-C")?,
    }
    Ok(())
}

/// `emulate all` for a handover configuration: the Franka (+ Hand) on the configuration's
/// address, the station on a pty linked at `sensors.mtw.port`, on the handover world (four
/// objects; the operator's script starts 0.5 s after the first commanded torque).
fn run_all_handover(
    args: &AllArgs,
    loaded: &crate::config::LoadedConfig,
    params: &controllers::handover::HandoverParams,
) -> anyhow::Result<()> {
    let world = crate::experiment::handover::demo::handover_world_config(params, 4, args.seed)?;
    let rt = tokio::runtime::Runtime::new()?;
    let emu = {
        let _guard = rt.enter();
        crate::experiment::handover::demo::start_handover_emulators(
            &loaded.config,
            world,
            FaultConfig::default(),
            false,
        )?
    };
    eprintln!(
        "emulate all ({}): Franka FCI {}, Hand {}, Awinda station {}; the operator starts 0.5 s after the first commanded torque (Ctrl-C to stop)",
        loaded.path,
        emu.franka.addr,
        emu.franka
            .gripper_addr
            .map_or_else(String::new, |a| a.to_string()),
        loaded
            .config
            .sensors
            .mtw
            .as_ref()
            .map_or_else(String::new, |m| m.port.clone()),
    );
    rt.block_on(wait_for_end(args.duration))?;
    let (phase, returned, events) = {
        let w = emu.world.lock();
        (
            w.operator().phase(),
            w.operator().returned().to_vec(),
            w.events().len(),
        )
    };
    println!(
        "{}",
        serde_json::json!({
            "franka": {
                "connections": emu.franka.stats.connections.load(std::sync::atomic::Ordering::Relaxed),
                "motions_started": emu.franka.stats.motions_started.load(std::sync::atomic::Ordering::Relaxed),
                "reflexes": emu.franka.stats.reflexes.load(std::sync::atomic::Ordering::Relaxed),
            },
            "station_frames": emu.station.sent().len(),
            "operator_phase": format!("{phase:?}"),
            "objects_returned": returned,
            "world_events": events,
        })
    );
    drop(emu);
    rt.shutdown_timeout(std::time::Duration::from_millis(200));
    Ok(())
}

/// Options of `bridge emulate franka`.
#[derive(Debug, Args)]
pub struct FrankaArgs {
    /// Address to bind (loopback by default; the robot's address on a test network).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// FCI TCP port.
    #[arg(long, default_value_t = 1337)]
    pub port: u16,
    /// Accepted research-interface version: 5, 10 or any.
    #[arg(long, default_value = "any")]
    pub version: AcceptVersion,
    /// Also run the gripper server.
    #[arg(long)]
    pub gripper: bool,
    /// Gripper TCP port.
    #[arg(long, default_value_t = 1338)]
    pub gripper_port: u16,
    /// Width of an object between the fingers, m.
    #[arg(long)]
    pub gripper_object: Option<f64>,
    /// Probability of dropping each state datagram during a motion.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Probability of duplicating a state datagram.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate_rate: f64,
    /// Probability of reordering a state datagram.
    #[arg(long, default_value_t = 0.0)]
    pub reorder_rate: f64,
    /// Extra delay of every state datagram, ms.
    #[arg(long, default_value_t = 0)]
    pub delay_ms: u32,
    /// Stall the state stream after this many ms of motion...
    #[arg(long, default_value_t = 0)]
    pub stall_after_ms: u64,
    /// ...for this many ms.
    #[arg(long, default_value_t = 0)]
    pub stall_ms: u64,
    /// Reset the connection this many ms after Connect (0 = never).
    #[arg(long, default_value_t = 0)]
    pub reset_after_ms: u64,
    /// Seed of the fault generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl FrankaArgs {
    /// The emulator configuration these options describe.
    pub fn config(&self) -> EmulatorConfig {
        EmulatorConfig {
            bind: self.bind,
            port: self.port,
            accept: self.version,
            faults: FaultConfig {
                seed: self.seed,
                drop_rate: self.drop_rate,
                duplicate_rate: self.duplicate_rate,
                reorder_rate: self.reorder_rate,
                delay_ms: self.delay_ms,
                stall_after_ms: self.stall_after_ms,
                stall_ms: self.stall_ms,
                reset_after_ms: self.reset_after_ms,
                only_in_motion: true,
            },
            gripper: self.gripper.then(|| GripperServerConfig {
                port: self.gripper_port,
                hand: HandConfig {
                    object_width: self.gripper_object,
                    ..HandConfig::default()
                },
                ..GripperServerConfig::default()
            }),
            ..EmulatorConfig::default()
        }
    }
}

/// Runs the chosen emulator until Ctrl-C.
pub fn run(target: EmulateTarget) -> anyhow::Result<()> {
    match target {
        EmulateTarget::Franka(args) => {
            eprintln!(
                "franka emulator on {}:{} (versions: {:?}){}; Ctrl-C stops it",
                args.bind,
                args.port,
                args.version,
                if args.gripper {
                    format!(", gripper on port {}", args.gripper_port)
                } else {
                    String::new()
                }
            );
            drivers::franka::emulator::run_until_ctrl_c(args.config())?;
            eprintln!("franka emulator: stopped");
            Ok(())
        }
        EmulateTarget::Netft(args) => {
            tokio::runtime::Runtime::new()?.block_on(crate::emulate_sensors::run_netft(args))
        }
        EmulateTarget::Sawyer(args) => {
            tokio::runtime::Runtime::new()?.block_on(crate::emulate_sensors::run_sawyer(args))
        }
        EmulateTarget::Mti(args) => crate::xsens_cmd::run_emulate_mti(args),
        EmulateTarget::Mtw(args) => crate::xsens_cmd::run_emulate_mtw(args),
        EmulateTarget::All(args) => run_all(&args),
    }
}
