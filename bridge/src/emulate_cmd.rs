//! `bridge emulate franka|netft|sawyer`: runs one device emulator until Ctrl-C — the Franka
//! robot (arm on TCP 1337 + UDP, optionally the hand on TCP 1338), the ATI Net F/T, or the
//! Sawyer behind the project's UDP interface (`crate::emulate_sensors`).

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
    }
}
