//! `bridge`: the program deployed on the robot PC, and its tools.

use std::process::ExitCode;

use bridge::decode::{self, Direction, Options, Wire};
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "bridge",
    version,
    about = "Human-robot collaboration bridge: Franka/Sawyer, Xsens MTw, ATI Net F/T"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Decode one captured frame (hex) of a wire and print it as JSON.
    Decode {
        /// Which wire the bytes come from.
        #[arg(value_enum)]
        wire: Wire,
        /// The frame as hex (spaces, ':' and '0x' allowed); '-' reads it from standard input.
        hex: String,
        /// FCI research-interface version for `fci-tcp` (5 or 10).
        #[arg(long)]
        version: Option<u16>,
        /// Request or response, for TCP wires (default: guess from the size).
        #[arg(long, value_enum)]
        direction: Option<Direction>,
        /// CAN identifier of a `netft-can` frame (decimal or 0x hex).
        #[arg(long, value_parser = parse_u32)]
        can_id: Option<u32>,
        /// Framing limits of `xbus` bytes: `port` (payloads up to 2048 B) or `file` (a
        /// recording, whose 0x98 log blocks may be larger).
        #[arg(long, value_enum, default_value = "port")]
        xbus_source: decode::XbusSource,
    },
    /// Evaluate a robot model at one joint configuration (poses, Jacobians, M, g).
    Model(bridge::model_cmd::ModelArgs),
    /// Offline simulations of the papers' studies (paper B §6 DC motor).
    Sim {
        #[command(subcommand)]
        command: bridge::sim_cmd::SimCommand,
    },
    /// Run a device emulator until Ctrl-C.
    Emulate {
        #[command(subcommand)]
        target: bridge::emulate_cmd::EmulateTarget,
    },
    /// Read an Xsens device or recording and print one JSON line per sample or message
    /// (statistics on stderr; exit 0: data printed, 1: none, 3: device never answered within
    /// --start-timeout).
    Read(bridge::xsens_cmd::ReadArgs),
    /// Convert an Xsens recording (MT Manager .mtb, raw Xbus bytes) into an MCAP capture:
    /// raw frames, decoded MTData2, per-MTw IMU data and orientation, and a summary.
    Import(bridge::xsens_import::ImportArgs),
    /// Man-in-the-middle recorder of a serial line: forwards a real port to a pty and writes
    /// both directions into an MCAP capture.
    CaptureSerial(bridge::capture_serial::CaptureSerialArgs),
    /// Run a controller closed loop on real hardware or emulators (paper B transport on Sawyer, paper A handover on Franka).
    Run {
        /// The configuration file (TOML), e.g. configs/transport-sawyer-emulated.toml.
        #[arg(long)]
        config: std::path::PathBuf,
        /// Ramp down and stop after this many seconds (default: until Ctrl-C / SIGTERM).
        #[arg(long)]
        seconds: Option<f64>,
        /// Capture file (.mcap) or directory, instead of the configuration's `capture.path`.
        #[arg(long)]
        capture: Option<std::path::PathBuf>,
    },
    /// Recover a Franka from a reflex (AutomaticErrorRecovery) and report its robot mode
    /// (exit 0: idle without errors, 1: not recovered).
    Recover {
        /// The configuration file (TOML) with `[robot.franka]`.
        #[arg(long)]
        config: std::path::PathBuf,
    },
    /// Paper B's transport experiments or paper A's handover closed loop on localhost: world,
    /// emulators and the bridge in one process; exit 0 only if the run met the outcomes.
    Demo {
        #[command(subcommand)]
        scenario: DemoScenario,
    },
    /// Re-run the controller on a capture's recorded inputs and check every output bit for bit
    /// (exit 0: all match, 1: mismatch, 2: unreadable capture).
    Replay {
        /// The capture written by `bridge run`.
        file: std::path::PathBuf,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Summarise a capture: channels, rates, gaps, loop timing, drops, safety events, run info.
    Inspect {
        /// The capture (.mcap).
        file: std::path::PathBuf,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Draw PNG figures of a capture (paper B figs. 9–14 for transport, paper A figs. 4–5 for
    /// handover).
    Plot(bridge::plot::PlotArgs),
}

#[derive(Debug, Subcommand)]
enum DemoScenario {
    /// Ergonomic handover of four objects on the emulated Panda (paper A §VI).
    Handover {
        /// Longest run in s (it ends earlier once every object is back with the operator).
        #[arg(long, default_value_t = 150.0)]
        seconds: f64,
        /// Directory for the capture and the figures.
        #[arg(long, default_value = "target/demo")]
        out: std::path::PathBuf,
        /// A configuration instead of the built-in one (its addresses are replaced).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Seed of the operator's tremor and offer jitter.
        #[arg(long, default_value_t = 11)]
        seed: u64,
        /// Robot-state budget in cycles instead of the configuration's 3 (a shared VM that
        /// stalls threads for several ms needs more; the robot itself reflexes after 20).
        #[arg(long)]
        state_budget_cycles: Option<f64>,
        /// Print the report as JSON after the table.
        #[arg(long)]
        json: bool,
        /// `wall` (emulators and `bridge run` over loopback sockets) or `virtual` (the
        /// lock-step harness: deterministic, faster than real time).
        #[arg(long, value_enum, default_value_t = bridge::experiment::lockstep::ClockChoice::Wall)]
        clock: bridge::experiment::lockstep::ClockChoice,
        /// Turn the operator's hand as a recorded MTw did: an Awinda capture from `bridge
        /// import REC.mtb --out REC.mcap`, replayed relative to its first sample from the
        /// script's start, its last sample held after its end (docs/xsens.md).
        #[arg(long)]
        hand_recording: Option<std::path::PathBuf>,
        /// With --hand-recording: the MTw's id (hex, e.g. 00B41000); default: the only or the
        /// lowest one.
        #[arg(long, requires = "hand_recording")]
        hand_mtw: Option<String>,
    },
    /// Cooperative transport on the emulated Sawyer (paper B §8.3).
    Transport {
        /// Paper B experiment: 1 (roll 180°, pitch 0, yaw guided) or 2 (roll 210°, yaw 0).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
        experiment: u8,
        /// Duration of the operator's path in s (default 120, as in paper B Fig. 13).
        #[arg(long)]
        seconds: Option<f64>,
        /// Directory for the capture and the figures.
        #[arg(long, default_value = "target/demo")]
        out: std::path::PathBuf,
        /// A configuration instead of the built-in one (its addresses are replaced).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Seed of the operator's tremor and the sensor noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Read the Net F/T over CAN on this SocketCAN interface (e.g. vcan0) instead of UDP;
        /// the emulator answers on the same interface (needs SocketCAN: see docs/operations.md).
        #[arg(long, value_name = "IFACE")]
        netft_can: Option<String>,
        /// Input-age budget in ms for the F/T and the robot state instead of the
        /// configuration's 50/60 ms (a shared VM that stalls threads needs more).
        #[arg(long)]
        input_budget_ms: Option<f64>,
        /// Runs at most this many times: a run that failed because this host paused the
        /// bridge (stopped on a stale input, or missed an outcome after its RT loop missed
        /// periods or its inputs aged beyond 50 ms) is run again, loudly; its capture is kept
        /// as `NAME.attemptN.mcap`.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=10))]
        attempts: u32,
        /// The clock: `wall` (the emulators and `bridge run` over loopback sockets, in real
        /// time) or `virtual` (the lock-step harness: same codecs and cores, deterministic for
        /// a seed, faster than real time; never rerun).
        #[arg(long, value_enum, default_value_t = bridge::experiment::lockstep::ClockChoice::Wall)]
        clock: bridge::experiment::lockstep::ClockChoice,
        /// Print the report as JSON after the table.
        #[arg(long)]
        json: bool,
    },
}

/// Prints a demo's run summary and outcome table, then the whole report as JSON when asked.
fn print_demo<T: serde::Serialize>(
    summary: &str,
    table: &str,
    json: Option<&T>,
) -> anyhow::Result<()> {
    println!("{summary}\n{table}");
    if let Some(report) = json {
        println!("{}", serde_json::to_string_pretty(report)?);
    }
    Ok(())
}

/// The single place the demos' figures get drawn: `bridge plot`'s entry point, into
/// `OUT/figures`.
fn plot_into_figures(
    capture: &std::path::Path,
    out: &std::path::Path,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let figures = out.join("figures");
    Ok(bridge::plot::plot_file(capture, &figures)?
        .figures
        .into_iter()
        .map(|(path, _, _)| path)
        .collect())
}

fn parse_u32(s: &str) -> Result<u32, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", bridge::error_text::describe(&e));
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Decode {
            wire,
            hex,
            version,
            direction,
            can_id,
            xbus_source,
        } => {
            let text = if hex == "-" {
                std::io::read_to_string(std::io::stdin())?
            } else {
                hex
            };
            let bytes = decode::parse_hex(&text)?;
            let value = decode::decode(
                wire,
                &bytes,
                Options {
                    version,
                    direction,
                    can_id,
                    xbus_source,
                },
            )?;
            println!("{}", serde_json::to_string_pretty(&value)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Model(args) => {
            println!("{}", bridge::model_cmd::run(&args)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Sim { command } => {
            bridge::sim_cmd::run(&command)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Run {
            config,
            seconds,
            capture,
        } => {
            let opts = bridge::experiment::RunOptions {
                seconds,
                capture_path: capture,
                command_line: std::env::args().collect::<Vec<_>>().join(" "),
                ..bridge::experiment::RunOptions::default()
            };
            let report = bridge::experiment::run_file(&config, opts)?;
            println!("{}", report.summary_text());
            Ok(ExitCode::from(report.exit_code()))
        }
        Command::Demo {
            scenario:
                DemoScenario::Handover {
                    seconds,
                    out,
                    config,
                    seed,
                    state_budget_cycles,
                    json,
                    clock,
                    hand_recording,
                    hand_mtw,
                },
        } => {
            let hand_recording = match hand_recording {
                Some(path) => {
                    let r =
                        bridge::hand_recording::HandRecording::load(&path, hand_mtw.as_deref())?;
                    eprintln!("demo: {}", r.describe());
                    Some(std::sync::Arc::new(r))
                }
                None => None,
            };
            let report = bridge::experiment::handover::demo::handover(
                &bridge::experiment::handover::demo::HandoverDemoOptions {
                    config,
                    seconds,
                    out,
                    seed,
                    state_budget_cycles,
                    plot: Some(plot_into_figures),
                    clock,
                    hand_recording,
                    ..bridge::experiment::handover::demo::HandoverDemoOptions::default()
                },
            )?;
            print_demo(
                &report.run_summary,
                &report.table(),
                json.then_some(&report),
            )?;
            Ok(if report.passed() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Demo {
            scenario:
                DemoScenario::Transport {
                    experiment,
                    seconds,
                    out,
                    config,
                    seed,
                    netft_can,
                    input_budget_ms,
                    attempts,
                    clock,
                    json,
                },
        } => {
            let virtual_time =
                (clock == bridge::experiment::lockstep::ClockChoice::Virtual).then(|| {
                    bridge::experiment::transport::lockstep::VirtualTransportOptions {
                        seed,
                        ..Default::default()
                    }
                });
            // A virtual run is deterministic: running it again gives the same result.
            let attempts = if virtual_time.is_some() { 1 } else { attempts };
            let options = bridge::experiment::transport::demo::DemoOptions {
                experiment,
                config,
                seconds,
                out,
                seed,
                netft_can,
                stale_budget_ms: input_budget_ms,
                plot: Some(plot_into_figures),
                virtual_time,
                ..bridge::experiment::transport::demo::DemoOptions::default()
            };
            let mut attempt = 1;
            let report = loop {
                let report = bridge::experiment::transport::demo::transport(&options)?;
                print_demo(
                    &report.run_summary,
                    &report.table(),
                    json.then_some(&report),
                )?;
                let Some(why) = report.host_pause().filter(|_| attempt < attempts) else {
                    break report;
                };
                let kept = report
                    .capture
                    .with_extension(format!("attempt{attempt}.mcap"));
                std::fs::rename(&report.capture, &kept)?;
                eprintln!(
                    "HOST STALL: attempt {attempt} of {attempts} failed because this host paused \
                     the bridge: {why}. Its capture is {}. Running the experiment again \
                     (--attempts 1 stops at the first run; docs/operations.md tells how to give \
                     the RT loop a core of its own).",
                    kept.display()
                );
                attempt += 1;
            };
            Ok(if report.passed() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Recover { config } => {
            let loaded = bridge::config::load(&config)?;
            let report = bridge::recover_cmd::recover(&loaded.config)?;
            println!("{}", report.summary_text());
            Ok(if report.recovered() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Replay { file, json } => {
            let report = bridge::experiment::replay::replay_file(&file)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                println!("{}", report.summary_text());
            }
            Ok(ExitCode::from(report.exit_code()))
        }
        Command::Inspect { file, json } => {
            let report = bridge::inspect::inspect_file(&file)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.text());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Read(args) => {
            let stats = bridge::xsens_cmd::run_read(args)?;
            Ok(ExitCode::from(stats.exit_code()))
        }
        Command::Import(args) => {
            let summary = bridge::xsens_import::import(&args)?;
            println!("{}", summary.text());
            Ok(if summary.framing.frames > 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Plot(args) => {
            let report = bridge::plot::plot_file(&args.file, &args.out)?;
            print!("{}", report.text());
            Ok(if report.figures.is_empty() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            })
        }
        Command::CaptureSerial(args) => {
            bridge::capture_serial::run(args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Emulate { target } => {
            bridge::emulate_cmd::run(target)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}
