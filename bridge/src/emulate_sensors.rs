//! `bridge emulate netft` and `bridge emulate sawyer`: run a device emulator from
//! `drivers` until Ctrl-C (or `--duration`), then print its counters as JSON.
//!
//! Needs `tokio` (signal, time) in the bridge's dependencies and `pub mod emulate_sensors;` in
//! `lib.rs`; the `emulate` subcommand dispatches to [`run_netft`] and [`run_sawyer`].

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::Duration;

use anyhow::Context as _;
use drivers::netft::{
    ConstantWrench, FaultConfig, NetFtEmulator, NetFtEmulatorConfig, SensorModel,
};
use drivers::sawyer::{LagArm, LagArmParams, SawyerEmulator, SawyerEmulatorConfig};

/// Options of `bridge emulate netft`.
#[derive(Debug, Clone, clap::Args)]
pub struct NetftEmulateArgs {
    /// Address every service binds to.
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    pub bind: IpAddr,
    /// UDP RDT port (the device's is 49152; 0 = any).
    #[arg(long, default_value_t = 49152)]
    pub rdt_port: u16,
    /// TCP command port (the device's is 49151; 0 = any).
    #[arg(long, default_value_t = 49151)]
    pub tcp_port: u16,
    /// HTTP port (the device's is 80; 0 = any).
    #[arg(long, default_value_t = 80)]
    pub http_port: u16,
    /// RDT output rate in Hz (1..=7000).
    #[arg(long, default_value_t = 1000)]
    pub rate: u32,
    /// Records per datagram in buffered mode (1..=40).
    #[arg(long, default_value_t = 10)]
    pub buffer_size: u8,
    /// Constant wrench `Fx,Fy,Fz,Tx,Ty,Tz` in N and N·m.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0])]
    pub wrench: Vec<f64>,
    /// Noise standard deviation on the forces (N).
    #[arg(long, default_value_t = 0.0)]
    pub noise_force: f64,
    /// Noise standard deviation on the torques (N·m).
    #[arg(long, default_value_t = 0.0)]
    pub noise_torque: f64,
    /// First-order low-pass cutoff in Hz (0 = none; paper B: 73).
    #[arg(long, default_value_t = 73.0)]
    pub cutoff: f64,
    /// Counts per N (cfgcpf).
    #[arg(long, default_value_t = 1_000_000)]
    pub counts_per_force: u32,
    /// Counts per N·m (cfgcpt).
    #[arg(long, default_value_t = 1_000_000)]
    pub counts_per_torque: u32,
    /// Probability of dropping a datagram.
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Probability of duplicating a datagram.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Probability of a garbage datagram before a record.
    #[arg(long, default_value_t = 0.0)]
    pub garbage: f64,
    /// Seed of noise and faults.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

/// Options of `bridge emulate sawyer`.
#[derive(Debug, Clone, clap::Args)]
pub struct SawyerEmulateArgs {
    /// UDP address the robot listens on.
    #[arg(long, default_value = "127.0.0.1:45000")]
    pub bind: SocketAddr,
    /// JointState publish rate in Hz (1..=800).
    #[arg(long, default_value_t = 100)]
    pub rate: u32,
    /// Command timeout in s (clamped to [0, 1]).
    #[arg(long, default_value_t = 0.2)]
    pub timeout: f64,
    /// Velocity-loop bandwidth in Hz (paper B: 30).
    #[arg(long, default_value_t = 30.0)]
    pub bandwidth: f64,
    /// Start enabled (the real robot boots disabled).
    #[arg(long)]
    pub start_enabled: bool,
    /// Probability of dropping a datagram.
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Probability of a garbage datagram.
    #[arg(long, default_value_t = 0.0)]
    pub garbage: f64,
    /// Seed of the faults.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Be a ROS 1 node (Intera's topics) instead of the UDP interface (`--bind` unused).
    #[arg(long)]
    pub ros1: bool,
    /// With `--ros1`: the ROS master to register with.
    #[arg(long, default_value = "http://127.0.0.1:11311/")]
    pub master: String,
    /// With `--ros1`: the address other nodes reach this one at (ROS_IP).
    #[arg(long, default_value = "127.0.0.1")]
    pub ros_ip: String,
}

async fn wait(duration: Option<f64>) -> anyhow::Result<()> {
    match duration {
        Some(s) if s.is_finite() && s >= 0.0 => {
            tokio::select! {
                () = tokio::time::sleep(Duration::from_secs_f64(s)) => Ok(()),
                r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C"),
            }
        }
        Some(s) => anyhow::bail!("--duration must be a non-negative number, got {s}"),
        None => tokio::signal::ctrl_c().await.context("waiting for Ctrl-C"),
    }
}

/// Runs the Net F/T emulator until Ctrl-C or `--duration`; prints its counters as JSON.
pub async fn run_netft(args: NetftEmulateArgs) -> anyhow::Result<()> {
    let wrench: [f64; 6] = args
        .wrench
        .as_slice()
        .try_into()
        .context("--wrench needs six values")?;
    let config = NetFtEmulatorConfig {
        bind_ip: args.bind,
        rdt_port: args.rdt_port,
        tcp_port: args.tcp_port,
        http_port: args.http_port,
        rdt_rate_hz: args.rate,
        buffer_size: args.buffer_size,
        sensor: SensorModel {
            counts_per_force: args.counts_per_force,
            counts_per_torque: args.counts_per_torque,
            filter_cutoff_hz: args.cutoff,
            noise_std: [
                args.noise_force,
                args.noise_force,
                args.noise_force,
                args.noise_torque,
                args.noise_torque,
                args.noise_torque,
            ],
            seed: args.seed,
            ..SensorModel::default()
        },
        faults: FaultConfig {
            drop_probability: args.drop,
            duplicate_probability: args.duplicate,
            garbage_probability: args.garbage,
            seed: args.seed,
            ..FaultConfig::default()
        },
        ..NetFtEmulatorConfig::default()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(wrench)))
        .await
        .context("starting the Net F/T emulator")?;
    eprintln!(
        "netft emulator: RDT udp {}, TCP {}, HTTP {} (Ctrl-C to stop)",
        emu.rdt_addr(),
        emu.tcp_addr(),
        emu.http_addr()
    );
    wait(args.duration).await?;
    println!("{}", serde_json::to_string(&emu.stats())?);
    Ok(())
}

/// Runs the Sawyer emulator until Ctrl-C or `--duration`; prints its counters as JSON.
pub async fn run_sawyer(args: SawyerEmulateArgs) -> anyhow::Result<()> {
    let config = SawyerEmulatorConfig {
        bind: args.bind,
        publish_rate_hz: args.rate,
        command_timeout_s: args.timeout,
        start_enabled: args.start_enabled,
        faults: FaultConfig {
            drop_probability: args.drop,
            garbage_probability: args.garbage,
            seed: args.seed,
            ..FaultConfig::default()
        },
        ..SawyerEmulatorConfig::default()
    };
    let physics = LagArm::new(LagArmParams {
        bandwidth_hz: args.bandwidth,
        ..LagArmParams::default()
    });
    if args.ros1 {
        let mut rcfg = drivers::sawyer::SawyerRos1EmulatorConfig::new(&args.master, &args.ros_ip);
        rcfg.robot = config;
        let mut emu = drivers::sawyer::SawyerRos1Emulator::start_with(rcfg, Box::new(physics))
            .await
            .with_context(|| format!("starting the ROS 1 Sawyer emulator on {}", args.master))?;
        eprintln!(
            "sawyer emulator: ROS 1 node {} on master {} (Ctrl-C to stop)",
            emu.api_uri(),
            args.master
        );
        wait(args.duration).await?;
        println!("{}", serde_json::to_string(&emu.stats())?);
        emu.shutdown().await;
        return Ok(());
    }
    let emu = SawyerEmulator::start_with(config, Box::new(physics))
        .await
        .context("starting the Sawyer emulator")?;
    eprintln!("sawyer emulator: udp {} (Ctrl-C to stop)", emu.addr());
    wait(args.duration).await?;
    println!("{}", serde_json::to_string(&emu.stats())?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(subcommand)]
        which: Which,
    }

    #[derive(Debug, clap::Subcommand)]
    enum Which {
        Netft(NetftEmulateArgs),
        Sawyer(SawyerEmulateArgs),
    }

    #[test]
    fn arguments_parse_with_device_defaults() {
        let cli = Cli::parse_from(["x", "netft", "--wrench", "1,2,3,0.1,0.2,0.3"]);
        let Which::Netft(a) = cli.which else {
            panic!("netft expected")
        };
        assert_eq!((a.rdt_port, a.tcp_port, a.http_port), (49152, 49151, 80));
        assert_eq!(a.wrench, vec![1.0, 2.0, 3.0, 0.1, 0.2, 0.3]);
        assert_eq!(a.cutoff, 73.0);
        let cli = Cli::parse_from(["x", "sawyer", "--rate", "800"]);
        let Which::Sawyer(a) = cli.which else {
            panic!("sawyer expected")
        };
        assert_eq!((a.rate, a.timeout, a.bandwidth), (800, 0.2, 30.0));
    }

    #[tokio::test]
    async fn netft_runs_for_a_duration_on_ephemeral_ports() {
        let cli = Cli::parse_from([
            "x",
            "netft",
            "--rdt-port",
            "0",
            "--tcp-port",
            "0",
            "--http-port",
            "0",
            "--duration",
            "0.05",
        ]);
        let Which::Netft(a) = cli.which else {
            panic!("netft expected")
        };
        run_netft(a).await.unwrap();
        let cli = Cli::parse_from(["x", "sawyer", "--bind", "127.0.0.1:0", "--duration", "0.05"]);
        let Which::Sawyer(a) = cli.which else {
            panic!("sawyer expected")
        };
        run_sawyer(a).await.unwrap();
    }
}
