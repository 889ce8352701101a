//! Franka figures (not a test): `cargo run --release -p drivers --example franka_bench [-- --seconds 10]`.
//!
//! 1. **State → command latency and lost cycles**, measured identically for every client at the
//!    robot side: our emulator records, for each command that answered the state it sent last,
//!    the time from that state datagram's `send` to the command's kernel receive timestamp
//!    (`SIOCGSTAMPNS`), matched by `message_id`. A cycle without such a command counts as lost
//!    (the emulator's `commands_missed`). Clients, each for `--seconds` of zero-torque control at
//!    1 kHz: our client (v10 and v5), pylibfranka 0.21.3 (libfranka 0.21.3, v10,
//!    `readOnce`/`writeOnce` from Python) and panda-python 1.1.1 (libfranka 0.9.2, v5,
//!    `Robot::control` with a Python callback).
//! 2. **CPU time per simulated second** of the robot side: our emulator (this binary re-run as a
//!    server process) against franka-sim 1.1.7 (MuJoCo), each serving our v10 client for
//!    `--seconds`; utime + stime of the server process from `/proc/PID/stat` over the motion.
//!
//! A 2 s warm-up motion of our client, not reported, runs first.
//!
//! libfranka always connects to port 1337, so the whole run re-executes itself inside a private
//! network namespace (`unshare --net`, `lo` up) when it can, else it binds 127.0.0.77. Peers
//! whose venv is missing (`scripts/peers/franka/setup.sh`, `scripts/peers/franka-sim/setup.sh`)
//! are reported as skipped. Servers are stopped by PID with SIGKILL.

use std::io::{BufRead, BufReader};
use std::net::{IpAddr, Ipv4Addr};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../tests/common/mod.rs"]
mod common;

use common::{
    FRANKA_PEERS, FRANKA_SIM, PeerServer, in_netns, repo_root, run_peer, unshare_works, venv_python,
};
use drivers::franka::{
    AcceptVersion, Client, ClientConfig, Emulator, EmulatorConfig, EmulatorHandle, VersionChoice,
};

const NETNS_ENV: &str = "HRC_FRANKA_BENCH_NETNS";

/// Robot-side figures of one client's run.
#[derive(Debug, Default)]
struct Figures {
    name: String,
    cycles: u64,
    commands: usize,
    missed: u64,
    max_in_a_row: u32,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    note: String,
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * p).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i] as f64 / 1000.0
}

fn figures(name: &str, emu: &EmulatorHandle, note: String) -> Figures {
    let mut lat: Vec<u64> = emu
        .stats
        .received_commands()
        .iter()
        .map(|c| c.latency_ns)
        .collect();
    lat.sort_unstable();
    let m = *emu.stats.last_motion.lock().expect("stats lock");
    Figures {
        name: name.to_owned(),
        cycles: m.cycles,
        commands: lat.len(),
        missed: m.commands_missed,
        max_in_a_row: m.max_consecutive_missed,
        p50_us: percentile(&lat, 0.5),
        p99_us: percentile(&lat, 0.99),
        p999_us: percentile(&lat, 0.999),
        max_us: lat.last().map_or(f64::NAN, |v| *v as f64 / 1000.0),
        note,
    }
}

fn emulator(ip: IpAddr, cycles: usize) -> EmulatorHandle {
    Emulator::start(EmulatorConfig {
        bind: ip,
        port: 1337,
        accept: AcceptVersion::Any,
        record_commands: cycles + 1000,
        ..EmulatorConfig::default()
    })
    .expect("emulator binds 1337")
}

fn client_config(version: VersionChoice) -> ClientConfig {
    ClientConfig {
        version,
        tcp_timeout: Duration::from_secs(20),
        ..ClientConfig::default()
    }
}

/// Our client: `cycles` zero-torque cycles; returns a note with the client-side counters.
fn our_loop(ip: IpAddr, version: VersionChoice, cycles: usize) -> Result<String, String> {
    let mut c =
        Client::connect(&ip.to_string(), client_config(version)).map_err(|e| e.to_string())?;
    let mut ctl = c.start_torque_control().map_err(|e| e.to_string())?;
    for _ in 0..cycles {
        ctl.recv_state().map_err(|e| e.to_string())?;
        ctl.send_torques(&[0.0; 7]).map_err(|e| e.to_string())?;
    }
    ctl.recv_state().map_err(|e| e.to_string())?;
    ctl.finish().map_err(|e| e.to_string())?;
    let s = c.stats();
    Ok(format!(
        "client side: recv→send p50/p99 {}/{} µs, {} states lost, {} skipped",
        s.latency_percentile_us(0.5),
        s.latency_percentile_us(0.99),
        s.states_lost,
        s.states_skipped
    ))
}

fn version_arg(v: VersionChoice) -> &'static str {
    match v {
        VersionChoice::V5 => "5",
        _ => "10",
    }
}

/// utime + stime of `pid` (all threads), seconds.
fn cpu_seconds(pid: u32) -> f64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    // SAFETY: sysconf has no memory effects.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz
}

/// Starts `cmd` and waits for a stdout line starting with "listening".
fn spawn_server(mut cmd: Command) -> Result<PeerServer, String> {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| e.to_string())?;
    let stdout = child.stdout.take().ok_or("no stdout")?;
    let server = PeerServer { child };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.starts_with("listening") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .map_err(|_| "server did not start within 60 s".to_owned())?;
    Ok(server)
}

/// CPU seconds the server spent per second of our client's `cycles`-cycle zero-torque motion.
fn server_cpu(server: &PeerServer, ip: IpAddr, cycles: usize) -> Result<(f64, f64, f64), String> {
    let pid = server.pid();
    let idle0 = cpu_seconds(pid);
    std::thread::sleep(Duration::from_secs(2));
    let idle_per_s = (cpu_seconds(pid) - idle0) / 2.0;
    let mut c = Client::connect(&ip.to_string(), client_config(VersionChoice::V10))
        .map_err(|e| e.to_string())?;
    let mut ctl = c.start_torque_control().map_err(|e| e.to_string())?;
    let (cpu0, t0) = (cpu_seconds(pid), Instant::now());
    for _ in 0..cycles {
        ctl.recv_state().map_err(|e| e.to_string())?;
        ctl.send_torques(&[0.0; 7]).map_err(|e| e.to_string())?;
    }
    let (cpu1, wall) = (cpu_seconds(pid), t0.elapsed().as_secs_f64());
    ctl.recv_state().map_err(|e| e.to_string())?;
    ctl.finish().map_err(|e| e.to_string())?;
    let simulated = cycles as f64 / 1000.0;
    Ok(((cpu1 - cpu0) / simulated, wall, idle_per_s))
}

fn print_latency(rows: &[Figures]) {
    println!(
        "\n| client | cycles | commands | lost cycles (max in a row) | p50 | p99 | p99.9 | max (µs) | notes |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        println!(
            "| {} | {} | {} | {} ({}) | {:.1} | {:.1} | {:.1} | {:.0} | {} |",
            r.name,
            r.cycles,
            r.commands,
            r.missed,
            r.max_in_a_row,
            r.p50_us,
            r.p99_us,
            r.p999_us,
            r.max_us,
            r.note
        );
    }
}

fn bench(ip: IpAddr, seconds: usize) {
    let cycles = seconds * 1000;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "franka_bench: {seconds} s per run at 1 kHz on {ip}; load average {}",
        load.trim()
    );
    let mut rows = Vec::new();
    let cycles_arg = cycles.to_string();

    // Warm-up, not reported: the first run of a sequence lost 3-6x more cycles than the same
    // run later, whichever client went first.
    {
        let _emu = emulator(ip, 2000);
        let warm = Command::new(std::env::current_exe().expect("own path"))
            .args(["--run-client", &ip.to_string(), "10", "2000"])
            .output();
        if !warm.is_ok_and(|o| o.status.success()) {
            println!("warm-up run failed");
        }
    }

    for (name, version) in [
        ("ours, v10", VersionChoice::V10),
        ("ours, v5", VersionChoice::V5),
    ] {
        // Our client runs in a process of its own, as the Python peers do.
        let emu = emulator(ip, cycles);
        let out = Command::new(std::env::current_exe().expect("own path"))
            .args([
                "--run-client",
                &ip.to_string(),
                version_arg(version),
                &cycles_arg,
            ])
            .output();
        match out {
            Ok(o) if o.status.success() => {
                let note = String::from_utf8_lossy(&o.stdout).trim().to_owned();
                rows.push(figures(name, &emu, note));
            }
            Ok(o) => println!("{name}: failed: {}", String::from_utf8_lossy(&o.stdout)),
            Err(e) => println!("{name}: failed: {e}"),
        }
    }
    for (name, module, script) in [
        (
            "pylibfranka 0.21.3, v10 (readOnce/writeOnce)",
            "pylibfranka",
            "pylibfranka_torque.py",
        ),
        (
            "panda-python 1.1.1 = libfranka 0.9.2, v5 (control callback)",
            "panda_py",
            "panda_py_torque.py",
        ),
    ] {
        let py = match venv_python(FRANKA_PEERS, module) {
            Ok(p) => p,
            Err(e) => {
                println!("{name}: skipped: {e} (run scripts/peers/franka/setup.sh)");
                continue;
            }
        };
        let emu = emulator(ip, cycles);
        match run_peer(&py, script, &[&ip.to_string(), "--cycles", &cycles_arg]) {
            (true, _, _) => rows.push(figures(name, &emu, String::new())),
            (false, json, err) => println!("{name}: failed: {json} {err}"),
        }
    }
    print_latency(&rows);

    println!(
        "\n| robot side serving our v10 client | CPU s per simulated s | idle CPU s per s | wall s for {seconds} s of cycles |"
    );
    println!("|---|---|---|---|");
    let exe = std::env::current_exe().expect("own path");
    let mut ours = Command::new(&exe);
    ours.args(["--serve-emulator", &ip.to_string()]);
    let our_cpu = spawn_server(ours).and_then(|s| server_cpu(&s, ip, cycles));
    match &our_cpu {
        Ok((cpu, wall, idle)) => println!("| our emulator | {cpu:.4} | {idle:.4} | {wall:.2} |"),
        Err(e) => println!("| our emulator | failed: {e} | | |"),
    }
    match venv_python(FRANKA_SIM, "franka_sim") {
        Ok(py) => {
            let mut sim = Command::new(py);
            sim.arg(repo_root().join("scripts/peers/franka-sim/serve.py"))
                .arg(ip.to_string())
                .arg("--no-gripper");
            match spawn_server(sim).and_then(|s| server_cpu(&s, ip, cycles)) {
                Ok((cpu, wall, idle)) => {
                    println!("| franka-sim 1.1.7 (MuJoCo) | {cpu:.4} | {idle:.4} | {wall:.2} |");
                    if let Ok((ours, _, _)) = our_cpu {
                        println!(
                            "\nfranka-sim / our emulator CPU per simulated second: {:.1}x",
                            cpu / ours
                        );
                    }
                }
                Err(e) => println!("| franka-sim 1.1.7 | failed: {e} | | |"),
            }
        }
        Err(e) => println!("franka-sim: skipped: {e} (run scripts/peers/franka-sim/setup.sh)"),
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("\nload average at the end {}", load.trim());
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--serve-emulator") {
        // Server mode for the CPU comparison: our emulator alone in this process.
        let ip: IpAddr = args
            .get(i + 1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(IpAddr::V4(Ipv4Addr::LOCALHOST));
        let emu = emulator(ip, 0);
        println!("listening {}", emu.addr);
        // Runs until the bench kills this process by its PID.
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }
    if let Some(i) = args.iter().position(|a| a == "--run-client") {
        // Client mode: our client's zero-torque loop in a process of its own.
        let ip: IpAddr = args
            .get(i + 1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(IpAddr::V4(Ipv4Addr::LOCALHOST));
        let version = if args.get(i + 2).map(String::as_str) == Some("5") {
            VersionChoice::V5
        } else {
            VersionChoice::V10
        };
        let cycles = args
            .get(i + 3)
            .and_then(|s| s.parse().ok())
            .unwrap_or(10_000);
        match our_loop(ip, version, cycles) {
            Ok(note) => println!("{note}"),
            Err(e) => {
                println!("{e}");
                std::process::exit(1);
            }
        }
        return;
    }
    let seconds = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(10usize);
    if std::env::var(NETNS_ENV).as_deref() == Ok("1") {
        bench(IpAddr::V4(Ipv4Addr::LOCALHOST), seconds);
        return;
    }
    if unshare_works() {
        let status = in_netns(&std::env::current_exe().expect("own path"))
            .args(&args[1..])
            .env(NETNS_ENV, "1")
            .status()
            .expect("run in a network namespace");
        std::process::exit(status.code().unwrap_or(1));
    }
    println!("note: unshare --net unavailable; binding 127.0.0.77 on the host loopback");
    bench(IpAddr::V4(Ipv4Addr::new(127, 0, 0, 77)), seconds);
}
